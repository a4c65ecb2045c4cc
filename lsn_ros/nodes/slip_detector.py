"""``slip_detector``: rotational-slip alarm from tactile event packets.

A sliding window of W bins (the checkpoint's T: 150 bins of 1 ms by default) over the
continuous stream, one model decision every ``stride`` bins (``decision``: staggered
bin-by-bin streamers or an exact window re-run, see :class:`lsn_ros.engine.SlipEngine`),
and an alarm policy before the alarm changes: hysteresis + debounce
(:class:`lsn_ros.engine.SlipPolicy`) or evidence accumulation over decisions
(:class:`lsn_ros.engine.CusumPolicy`); ``lsn-ros eval --curve`` picks one on validation.

Topics (relative names, remappable):

* in ``tactile/events`` (``sensor_msgs/PointCloud2``) or ``tactile/frames``
* out ``~/slip_alarm`` (``std_msgs/Bool``): the current alarm state, published on every
  change and every ``heartbeat_s``; RELIABLE + TRANSIENT_LOCAL, KEEP_LAST 1: a late
  subscriber receives exactly one message, the current state
* out ``~/slip_onset`` (``std_msgs/Header``): one message per OFF -> ON change; stamp =
  sensor time of the end of the bin whose decision turned the alarm on, frame_id = the
  input frame (``output_frame_id``); RELIABLE, KEEP_LAST 10, volatile
* out ``~/slip_probability`` (``std_msgs/Float32``): every decision
* out ``/diagnostics``: WARN "no input" when the alarm is ON and no packet arrived for
  ``stale_after_s`` (the alarm is held ON, never turned off by wall-clock silence)
* service ``~/reset`` (``std_srvs/Trigger``): forget the stream, alarm off, restart the
  latency statistics and the diagnostics period

The alarm turns off only on evidence: ``debounce`` decisions at or below
``off_threshold``, a packet whose events start more than ``quiet_reset_s`` (sensor time)
after the stream's last bin, or ``~/reset``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import time
from typing import Any, TYPE_CHECKING

import numpy as np
from std_msgs.msg import Bool, Float32, Header
from std_srvs.srv import Trigger

from lsn_ros import engine as eng
from lsn_ros.serving import default_lag_ns, describe, load_for_sensor, resolve_checkpoint
from lsn_ros.slip_curve import OperatingPoint, checkpoint_point
from lsn_ros.nodes.common import EventNode, Param, StartupError, config_from, \
    latched_qos, main_for, output_qos, sensor_params

if TYPE_CHECKING:
    from lsn_ros.checkpoint import Checkpoint
    from lsn_ros.data.layout import SensorLayout

PARAMS = (
    *sensor_params('slip.pt', 'slip'),
    Param('window_bins', 0, 'sliding window length in bins; must equal the checkpoint\'s '
          'T (0 = take it from the checkpoint, 150 for the default model)',
          read_only=True, lo=0, hi=100000),
    Param('decision', 'stream', '"stream": two staggered bin-by-bin streamers, decision '
          'cost = one bin (timestep-wise inference, time-weighted output); "window": the '
          'model re-runs on the last window_bins bins at every decision (exact, slower)',
          read_only=True, choices=('stream', 'window')),
    Param('stride', 10, 'one decision every this many bins', lo=1, hi=100000),
    Param('on_threshold', 0.6, 'slip probability at or above which a decision votes '
          'for alarm ON', lo=0.0, hi=1.0),
    Param('off_threshold', 0.4, 'slip probability at or below which a decision votes '
          'for alarm OFF (must be <= on_threshold)', lo=0.0, hi=1.0),
    Param('debounce', 2, 'consecutive votes needed to change the alarm (policy '
          '"debounce"); consecutive OFF votes that clear it (both policies)', lo=1, hi=1000),
    Param('policy', 'debounce', '"debounce": debounce votes at or above on_threshold raise '
          'the alarm; "cusum": evidence accumulation, the clipped log-odds of the '
          'decisions minus cusum_drift summed (never below 0) until cusum_threshold',
          choices=('debounce', 'cusum')),
    Param('cusum_drift', 0.0, 'policy "cusum": log-odds a decision must exceed to add '
          'evidence (0 = even odds)', lo=-10.0, hi=10.0),
    Param('cusum_threshold', 4.0, 'policy "cusum": evidence (nats) that raises the alarm',
          lo=0.01, hi=1000.0),
    Param('operating_point', 'checkpoint', '"checkpoint": the decision policy the checkpoint '
          'records (decision, stride, policy and thresholds picked on validation by '
          'scripts/train_slip_early.py) when it records one and all of decision, stride, '
          'policy, on_threshold, off_threshold, debounce, cusum_drift and cusum_threshold '
          'are at their defaults (setting one, at start or at run time, hands the policy to '
          'the parameters); "parameters": always those parameters',
          read_only=True, choices=('checkpoint', 'parameters')),
    Param('heartbeat_s', 0.5, 'republish the current alarm state this often',
          lo=0.01, hi=3600.0),
    Param('slip_class', '', 'the checkpoint class that means slip (empty = "slip" or '
          '"rotate", whichever the checkpoint has)', read_only=True),
    Param('quiet_reset_s', 0.2, 'a packet whose events start this long (sensor time) '
          'after the stream\'s last bin restarts the window and turns the alarm off: the '
          'sensor sensed nothing in between. The first packet after input silence this '
          'long (wall clock, the node awake) starts a new stream as on a fresh node '
          'unless its stamp continues the stream (not behind it, at most this long past '
          'it: a delayed packet). Wall-clock silence alone never turns the alarm off',
          read_only=True, lo=0.001, hi=3600.0),
)


@dataclass(frozen=True)
class SlipConfig:
    """The slip detector's parameters, read once (rebuilt only by a validated update)."""

    checkpoint: str
    sensor_fingers: int
    bin_duration_s: float
    lag_s: float
    window_bins: int
    decision: str
    stride: int
    on_threshold: float
    off_threshold: float
    debounce: int
    policy: str
    cusum_drift: float
    cusum_threshold: float
    operating_point: str
    heartbeat_s: float
    slip_class: str
    quiet_reset_s: float


def operating_point(cfg: SlipConfig) -> OperatingPoint:
    """The decision policy the parameters ``cfg`` name."""
    return OperatingPoint.of(cfg)


class SlipDetectorNode(EventNode):
    """The slip detector node: :meth:`~lsn_ros.nodes.common.EventNode.bring_up` at
    construction (the managed variant runs the same steps per lifecycle transition)."""

    task = 'slip'
    MERGE_EMPTY_PACKETS = True   # its bins close on stream time (RunBuilder)
    NODE_NAME = 'slip_detector'
    PARAMS = PARAMS

    def __init__(self, **kwargs: Any):
        super().__init__(self.NODE_NAME, self.PARAMS, **kwargs)
        self.bring_up()

    def load_model(self) -> SensorLayout | None:
        """Check the decision parameters, load and check the checkpoint and build the
        engine; return the sensor layout.

        Raises:
            StartupError: an invalid policy, or a checkpoint that is missing, of the
                other task or does not fit the sensor / ``window_bins`` (one line).
        """
        self.config = config_from(SlipConfig, self.values)
        why = self.validate_update(self.values)
        if why:
            raise StartupError(why)
        path = resolve_checkpoint(self.config.checkpoint, 'slip')
        try:
            ck = load_for_sensor(path, fingers=self.config.sensor_fingers,
                                 bin_duration_s=self.config.bin_duration_s, task='slip')
        except ValueError as exc:
            raise StartupError(str(exc)) from exc
        layout = self.sensor_layout(ck.layout, path)
        if self.config.window_bins and self.config.window_bins != ck.model.n_steps:
            raise StartupError(
                f'checkpoint {path} was trained on windows of {ck.model.n_steps} bins, '
                f'window_bins is {self.config.window_bins}: retrain or set window_bins:=0')
        self._use_recorded_point(ck, path)
        import torch
        torch.set_num_threads(self.values['num_threads'])
        self.classes = list(ck.classes)
        try:
            self.engine = eng.SlipEngine(
                ck.model, self.classes, ck.binning, stride=self.config.stride,
                slip_class=self.config.slip_class, decision=self.config.decision,
                lag_ns=default_lag_ns(ck.layout, self.config.lag_s, ck.binning),
                gap_reset_s=self.config.quiet_reset_s,
                policy=operating_point(self.config).make_policy())
        except ValueError as exc:
            raise StartupError(f'checkpoint {path}: {exc}') from exc
        self.model_name = describe(ck.model)
        self.checkpoint_path = path
        self.alarms = 0
        self.last_onset_ns: int | None = None
        self._last_rx = time.monotonic()
        self.bin_duration_s = ck.binning.bin_duration_s
        return layout

    #: the parameters a recorded operating point replaces
    POINT_PARAMS = ('decision', 'stride', 'policy', 'on_threshold', 'off_threshold',
                    'debounce', 'cusum_drift', 'cusum_threshold')

    def _use_recorded_point(self, ck: Checkpoint, path: str) -> None:
        """With ``operating_point:=checkpoint``, take the checkpoint's recorded decision
        policy (if any) instead of the parameters of :data:`POINT_PARAMS`, unless one of
        those is set to other than its default (the user chose a policy)."""
        self.recorded_point = False
        self._policy_values = {k: self.values[k] for k in self.POINT_PARAMS}
        if self.config.operating_point != 'checkpoint':
            return
        default = {p.name: p.default for p in self.PARAMS}
        chosen = [k for k in self.POINT_PARAMS if self.values[k] != default[k]]
        if chosen:
            self.get_logger().info(f'{", ".join(chosen)} set: the decision policy comes '
                                   'from the parameters, not from the checkpoint')
            return
        try:
            rec = checkpoint_point(ck.provenance)
        except ValueError as exc:
            raise StartupError(f'checkpoint {path}: {exc}') from exc
        if rec is None:
            return
        decision, pt = rec
        self.config = replace(self.config, decision=decision, **pt.as_dict())
        self.recorded_point = True
        self.get_logger().info(f'operating point recorded in {path}: {decision} decisions, '
                               f'{pt.label()} (setting any of {", ".join(self.POINT_PARAMS)} '
                               'or operating_point:=parameters uses the parameters)')

    def create_outputs(self) -> None:
        """Publishers, ``~/reset`` and the alarm heartbeat."""
        self.pub_alarm = self.make_publisher(Bool, '~/slip_alarm', latched_qos(1))
        self.pub_onset = self.make_publisher(Header, '~/slip_onset', output_qos(10))
        self.pub_prob = self.make_publisher(Float32, '~/slip_probability', output_qos(10))
        self.create_service(Trigger, '~/reset', self._on_reset)
        self._heartbeat = self.create_timer(self.config.heartbeat_s, self._beat)

    def announce(self) -> None:
        """Publish the initial alarm state (off) and log what is served."""
        self._publish_alarm(False)
        self.get_logger().info(
            f'{self.model_name} from {self.checkpoint_path}: window {self.engine.window} x '
            f'{self.bin_duration_s * 1e3:g} ms, stride {self.config.stride}')

    def _publish_alarm(self, flag: bool) -> None:
        from msg_adapters.outputs import slip_to_bool_msg
        self.pub_alarm.publish(slip_to_bool_msg(flag, Bool))

    def _beat(self) -> None:
        self._publish_alarm(self.engine.policy.alarm)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        del request
        self.enqueue_control('reset')
        response.success = True
        response.message = 'stream, alarm and latency statistics reset'
        return response

    def control(self, what: Any, t_rx: float) -> None:
        if what == 'reset':
            was = self.engine.policy.alarm
            self.engine.reset()
            self.latency.clear()
            self.compute.clear()
            self.restart_health_period()
            if was:
                self._publish_alarm(False)

    # No wall-clock idle rule: silence (a dead sensor or an untouched one) keeps the
    # alarm as it is; /diagnostics says "no input" while it is held ON.

    def process(self, events: np.ndarray, stamp_ns: int | None, t_rx: float) -> None:
        self._last_rx = time.monotonic()
        for dec in self.engine_push(events, stamp_ns):
            if dec.changed:
                if dec.alarm:
                    self._publish_onset(dec.t_ns)
                self._publish_alarm(dec.alarm)
                self.alarms += int(dec.alarm)
            self.pub_prob.publish(Float32(data=float(dec.probability)))
            self.record_latency(t_rx)

    def _publish_onset(self, t_ns: int) -> None:
        from msg_adapters.outputs import stamp_to_header_msg
        from builtin_interfaces.msg import Time
        self.last_onset_ns = int(t_ns)
        self.pub_onset.publish(stamp_to_header_msg(t_ns, self.output_frame_id(), Header,
                                                   Time))

    def active_state(self) -> str:
        return 'slip alarm ON (held)' if self.engine.policy.alarm else ''

    # ---- parameters
    def validate_update(self, new: dict[str, Any]) -> str | None:
        try:
            operating_point(config_from(SlipConfig, new)).make_policy()
        except ValueError as exc:
            return str(exc)
        return None

    def apply_update(self, new: dict[str, Any]) -> None:
        """A changed policy parameter replaces the policy (a recorded operating point too:
        from then on the parameters decide); the read-only ``decision`` stays as built."""
        old = self.config
        changed = [k for k in self.POINT_PARAMS if new[k] != self._policy_values[k]]
        self._policy_values = {k: new[k] for k in self.POINT_PARAMS}
        cfg = config_from(SlipConfig, new)
        if self.recorded_point and not changed:   # the recorded policy stays
            cfg = replace(cfg, **{k: getattr(old, k) for k in self.POINT_PARAMS})
        cfg = replace(cfg, decision=old.decision)
        self.config = cfg
        if changed:
            if self.recorded_point:
                self.recorded_point = False
                self.get_logger().warn(f'{", ".join(changed)} set: the recorded operating '
                                       'point is replaced by the parameters')
            pol = operating_point(self.config).make_policy()
            if self.engine.policy.alarm:   # the alarm stays as it is under the new policy
                pol.alarm = True
            self.engine.policy = pol
            self.engine.stride = self.config.stride
        if self.config.heartbeat_s != old.heartbeat_s:
            self._heartbeat.cancel()
            self.destroy_timer(self._heartbeat)
            self._heartbeat = self.create_timer(self.config.heartbeat_s, self._beat)

    def diagnostic_values(self) -> list[tuple[str, str]]:
        return [('alarm', str(self.engine.policy.alarm)),
                ('last_onset_stamp_ns', str(self.last_onset_ns or '')),
                ('slip_class', self.engine.classes[self.engine.slip_index]),
                ('alarms_raised', str(self.alarms)),
                ('window_bins', str(self.engine.window)), ('stride', str(self.engine.stride)),
                ('decision', self.engine.decision), ('policy', self.config.policy),
                ('operating_point', 'checkpoint' if self.recorded_point else 'parameters'),
                ('late_events', str(self.engine.late_events))]


def main(args: list[str] | None = None) -> int:
    return main_for(SlipDetectorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
