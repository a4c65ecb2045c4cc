"""``classifier``: grasped-object recognition from tactile event packets.

Topics (relative names, remap the ROS way, e.g. ``--ros-args -r tactile/events:=/hand/events``):

* in ``tactile/events`` (``sensor_msgs/PointCloud2``) or ``tactile/frames``
  (``std_msgs/Float32MultiArray``, ``input_type:=frames``)
* in ``grasp_active`` (``std_msgs/Bool``, ``grasp_mode:=topic``): True opens a window at the
  next packet, False closes it with a final decision
* out ``~/object_class`` (``std_msgs/String``): the running decision, every
  ``publish_every`` bins, during the grasp, and the final one
* out ``~/class_scores`` (``std_msgs/Float32MultiArray``, dimension label = class names)
* out ``~/final_class`` (``std_msgs/String``): only the decision at window end
* out ``~/final_class_stamped`` (``diagnostic_msgs/DiagnosticArray``): the same final
  decision with the window's sensor-time stamps: header = window end + input frame, one
  status (message = label, level OK for a complete window of T bins, WARN for a partial
  one) with KeyValues ``window_start``, ``window_end``, ``n_bins``, ``window_bins``,
  ``complete``, ``score.<class>`` (``msg_adapters.outputs``)
* out ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``): WARN "no input" when a
  window is open and no packet arrived for ``stale_after_s``
* service ``~/reset`` (``std_srvs/Trigger``): close the open window (final decision),
  start a new one at the next packet, restart the latency statistics and the
  diagnostics period
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, TYPE_CHECKING

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from std_msgs.msg import Bool, Float32MultiArray, Header, MultiArrayDimension, String
from std_srvs.srv import Trigger

from lsn_ros import engine as eng
from lsn_ros.serving import default_lag_ns, describe, load_for_sensor, resolve_checkpoint
from lsn_ros.nodes.common import EventNode, Param, StartupError, config_from, main_for, \
    output_qos, sensor_params

if TYPE_CHECKING:
    from lsn_ros.data.layout import SensorLayout

PARAMS = (
    *sensor_params('objects.pt', 'object-classifier'),
    Param('grasp_mode', 'auto', 'how grasp windows start and end: "topic" (std_msgs/Bool '
          'on grasp_active) or "auto" (event activity); ~/reset works in both',
          read_only=True, choices=('topic', 'auto')),
    Param('publish_every', 1, 'publish a running decision every this many bins',
          lo=1, hi=100000),
    Param('auto_min_events', 5, 'auto mode: events in one packet that open a window',
          lo=1, hi=10**9),
    Param('auto_idle_s', 0.3, 'auto mode: this long without events ends the window and '
          're-arms the trigger (stream time, or wall time when no packet arrives)',
          lo=0.001, hi=3600.0),
    Param('grasp_sync_s', 0.2, 'topic mode: a grasp_active message takes effect in '
          'publish order with the event packets (DDS source timestamps, one host clock): '
          'it waits at most this long for the packets published before it, so a release '
          'that overtook the grasp\'s last packets does not cut the window short '
          '(0 = act on receipt)', read_only=True, lo=0.0, hi=10.0),
)


@dataclass(frozen=True)
class ClassifierConfig:
    """The classifier's parameters, read once (rebuilt only by a validated update)."""

    checkpoint: str
    sensor_fingers: int
    bin_duration_s: float
    lag_s: float
    grasp_mode: str
    publish_every: int
    auto_min_events: int
    auto_idle_s: float


class ClassifierNode(EventNode):
    """The classifier node: :meth:`~lsn_ros.nodes.common.EventNode.bring_up` at
    construction (the managed variant runs the same steps per lifecycle transition)."""

    task = 'objects'
    NODE_NAME = 'classifier'
    PARAMS = PARAMS

    def __init__(self, **kwargs: Any):
        super().__init__(self.NODE_NAME, self.PARAMS, **kwargs)
        self.bring_up()

    def load_model(self) -> SensorLayout | None:
        """Load and check the checkpoint and build the engine; return the sensor layout.

        Raises:
            StartupError: the checkpoint is missing, of the other task or does not fit
                the configured sensor (one line).
        """
        self.config = config_from(ClassifierConfig, self.values)
        path = resolve_checkpoint(self.config.checkpoint, 'objects')
        try:
            ck = load_for_sensor(path, fingers=self.config.sensor_fingers,
                                 bin_duration_s=self.config.bin_duration_s, task='objects')
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        layout = self.sensor_layout(ck.layout, path)
        import torch
        torch.set_num_threads(self.values['num_threads'])
        self.classes = list(ck.classes)
        self.binning = ck.binning
        self.engine = eng.ClassifierEngine(ck.model, self.classes, ck.binning,
                                           publish_every=self.config.publish_every,
                                           lag_ns=default_lag_ns(ck.layout, self.config.lag_s,
                                                                 ck.binning))
        self.gate = eng.ActivityGate(self.config.auto_min_events, self.config.auto_idle_s)
        self.model_name = describe(ck.model)
        self.checkpoint_path = path
        self.windows = 0
        self.finals_complete = 0
        self.finals_partial = 0
        self._pending_start = False
        self._grasp = False
        self._last_rx = time.monotonic()
        return layout

    def create_outputs(self) -> None:
        """Publishers, the ``grasp_active`` subscription (topic mode) and ``~/reset``."""
        qos = output_qos(10)
        self.pub_class = self.make_publisher(String, '~/object_class', qos)
        self.pub_scores = self.make_publisher(Float32MultiArray, '~/class_scores', qos)
        self.pub_final = self.make_publisher(String, '~/final_class', qos)
        self.pub_final_stamped = self.make_publisher(DiagnosticArray,
                                                     '~/final_class_stamped', qos)
        if self.config.grasp_mode == 'topic':
            self.control_sync_s = float(self.values['grasp_sync_s'])
            self.create_subscription(Bool, 'grasp_active', self._on_grasp, qos)
        self.create_service(Trigger, '~/reset', self._on_reset)

    def announce(self) -> None:
        self.get_logger().info(
            f'{self.model_name} from {self.checkpoint_path}: {len(self.classes)} classes, '
            f'{self.binning.bin_duration_s * 1e3:g} ms bins x {self.engine.n_steps}, '
            f'grasp_mode={self.config.grasp_mode}')

    # ---- executor callbacks
    def _on_grasp(self, msg: Bool, info: dict) -> None:
        self.enqueue_control(('grasp', bool(msg.data)),
                             int(info.get('source_timestamp') or 0))

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        del request
        self.enqueue_control(('reset', None))
        response.success = True
        response.message = 'window closed; a new one starts at the next packet'
        return response

    # ---- worker
    def control(self, what: Any, t_rx: float) -> None:
        kind, value = what
        if kind == 'grasp':
            if value and not self._grasp:
                self._pending_start = True
            elif not value and self._grasp:
                self._pending_start = False
                self._finish(t_rx)
            self._grasp = bool(value)
        elif kind == 'reset':
            self._finish(t_rx)
            self.latency.clear()
            self.compute.clear()
            self.restart_health_period()
            self.gate.armed = True
            self._pending_start = self.config.grasp_mode == 'auto' or self._grasp

    def process(self, events: np.ndarray, stamp_ns: int | None, t_rx: float) -> None:
        self._last_rx = time.monotonic()
        if self.config.grasp_mode == 'auto':
            end, start = self.gate.observe(events)
            if not len(events) and stamp_ns is not None:  # sensor time passes, no events
                end = self.gate.idle(stamp_ns)
            if end and self.engine.active:
                self._finish(t_rx)
            if start or (self._pending_start and len(events)):
                self._open(events, stamp_ns)
        elif self._pending_start and len(events):
            self._open(events, stamp_ns)
        if self.engine.active:
            self._publish(self.engine_push(events), t_rx)

    def _open(self, events: np.ndarray, stamp_ns: int | None) -> None:
        t0 = int(events['t'][0]) if stamp_ns is None else min(stamp_ns, int(events['t'][0]))
        if self.engine.active:
            self._finish(time.perf_counter())
        self.engine.start(t0)
        self._pending_start = False
        self.windows += 1

    def _finish(self, t_rx: float) -> None:
        dec = self.engine.stop()
        if dec is not None:
            self._publish([dec], t_rx)

    def idle(self) -> None:
        # auto windows end on sensor time (process); wall clock only when no packet comes
        # at all, counted while the worker was awake (quiet_s): a stalled process (load)
        # then receiving a backlog of the same grasp does not split the window.
        if self.config.grasp_mode == 'auto' and self.engine.active and \
                self.quiet_s > self.config.auto_idle_s:
            self.gate.armed = True
            self._finish(time.perf_counter())

    def _publish(self, decisions: list[eng.ClassDecision], t_rx: float) -> None:
        from msg_adapters.outputs import label_to_string_msg, scores_to_multiarray_msg
        for dec in decisions:
            self.pub_scores.publish(scores_to_multiarray_msg(
                dec.scores, self.classes, Float32MultiArray, MultiArrayDimension))
            label = label_to_string_msg(dec.label, String)
            self.pub_class.publish(label)
            if dec.final:
                self.pub_final.publish(label)
                self._publish_final_stamped(dec)
                self.get_logger().info(f'grasp {self.windows}: {dec.label} after '
                                       f'{dec.n_bins} bins')
            self.record_latency(t_rx)

    def _publish_final_stamped(self, dec: eng.ClassDecision) -> None:
        """The final decision with its window's sensor time (start of the first bin, end
        of the last) and whether it saw all T bins."""
        from builtin_interfaces.msg import Time
        from msg_adapters.outputs import final_class_to_diagnostic_array
        complete = dec.n_bins == self.engine.n_steps
        self.finals_complete += int(complete)
        self.finals_partial += int(not complete)
        self.pub_final_stamped.publish(final_class_to_diagnostic_array(
            dec.label, dec.scores, self.classes, t_start_ns=self.engine.t0_ns,
            t_end_ns=dec.t_ns, n_bins=dec.n_bins, window_bins=self.engine.n_steps,
            frame_id=self.output_frame_id(), name=f'{self.get_name()}: final class',
            hardware_id=self.hardware_id(), DiagnosticArray=DiagnosticArray,
            DiagnosticStatus=DiagnosticStatus, KeyValue=KeyValue, Header=Header, Time=Time))

    def active_state(self) -> str:
        return f'grasp window {self.windows} is open' if self.engine.active else ''

    # ---- parameters
    def validate_update(self, new: dict[str, Any]) -> str | None:
        return None

    def apply_update(self, new: dict[str, Any]) -> None:
        self.config = config_from(ClassifierConfig, new)
        self.engine.publish_every = self.config.publish_every
        self.gate.min_events = self.config.auto_min_events
        self.gate.idle_ns = int(self.config.auto_idle_s * 1e9)

    def diagnostic_values(self) -> list[tuple[str, str]]:
        return [('grasp_mode', self.config.grasp_mode), ('windows', str(self.windows)),
                ('window_open', str(self.engine.active)),
                ('finals_complete', str(self.finals_complete)),
                ('finals_partial', str(self.finals_partial)),
                ('late_events', str(self.engine.late_events)),
                ('classes', ','.join(self.classes))]


def main(args: list[str] | None = None) -> int:
    return main_for(ClassifierNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
