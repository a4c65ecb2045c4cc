"""What every lsn_ros node shares: declared parameters, the input path (PointCloud2 events
or send-on-delta frames -> drop-oldest queue -> worker thread), ``/diagnostics`` and a
``main`` that shuts down cleanly on Ctrl-C (ros2/demos style).

The subscription callback stamps the receipt time and, unless it can decide a packet at
once (nothing queued), enqueues it (a bounded, drop-oldest
:class:`~lsn_ros.plumbing.DropOldestQueue`, cf. ros-perception's ``BufferQueue``), together
with the serialized messages already waiting in the subscription; one worker thread
decodes, runs the engine and publishes, deciding a backlog in runs, so a burst far above
capacity costs a counter, not memory, and the executor keeps serving parameters,
services and timers.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, fields
import faulthandler
import gc
import os
import sys
import threading
import time
from typing import Any, Callable, NamedTuple, Sequence, TYPE_CHECKING, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from msg_adapters.events import empty_events
import numpy as np
import rclpy
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.task import Future
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_policy_name_from_kind)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float32MultiArray

from lsn_ros.ingest import (Intake, RunBuilder, SequenceTracker, StampGuard,
                            pointcloud2_reader, serialized_size)
from lsn_ros.nodes.pump import OwnThreadGroup, SubscriptionPump
from lsn_ros.plumbing import DropOldestQueue, EngineError, LatencyStats

if TYPE_CHECKING:
    from lsn_ros.data.layout import SensorLayout

# No torch here (test/test_plumbing.py): the model nodes import lsn_ros.engine
# themselves, so that replay, which shares this module, starts without torch.

# --------------------------------------------------------------------------- parameters


@dataclass(frozen=True)
class Param:
    """One declared parameter: its default, description and constraints.

    ``choices`` are checked in the on-set callback (ROS has no enum descriptor);
    ``lo``/``hi`` become an ``integer_range`` or ``floating_point_range``.
    """

    name: str
    default: Any
    description: str
    read_only: bool = False
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()

    def descriptor(self) -> ParameterDescriptor:
        desc = self.description
        if self.choices:
            desc += f' (one of: {", ".join(self.choices)})'
        d = ParameterDescriptor(name=self.name, description=desc, read_only=self.read_only)
        if self.lo is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.lo),
                                                to_value=int(self.hi), step=1)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=float(self.lo), to_value=float(self.hi), step=0.0)]
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        return d

    def check(self, value: Any) -> str | None:
        """Return why ``value`` is invalid, or None."""
        if isinstance(self.default, bool) != isinstance(value, bool) or \
                (isinstance(self.default, float) and not isinstance(value, (int, float))) or \
                (isinstance(self.default, int) and not isinstance(self.default, bool)
                 and not isinstance(value, int)) or \
                (isinstance(self.default, str) and not isinstance(value, str)):
            return f'{self.name}: expected {type(self.default).__name__}, got {value!r}'
        if self.lo is not None and not isinstance(value, (bool, str)) and \
                not (self.lo <= value <= self.hi):
            return f'{self.name}: {value} outside [{self.lo}, {self.hi}]'
        if self.choices and value not in self.choices:
            return f'{self.name}: {value!r} is not one of {", ".join(self.choices)}'
        return None


COMMON_PARAMS: tuple[Param, ...] = (
    Param('input_type', 'events', 'input message: PointCloud2 event packets on '
          '"tactile/events" or dense Float32MultiArray frames on "tactile/frames" turned '
          'into events by send-on-delta', read_only=True, choices=('events', 'frames')),
    Param('frame_delta', 0.05, 'send-on-delta threshold for dense frames: an event '
          'fires when a taxel moved by more than this since its last event',
          read_only=True, lo=1e-9, hi=1e9),
    Param('input_reliable', False, 'input subscription reliability. False (default): '
          'BEST_EFFORT, which connects to BEST_EFFORT (REP 2003 sensor-data) and RELIABLE '
          'publishers alike; True: RELIABLE, which gets nothing from a BEST_EFFORT driver. '
          'qos_overrides.<topic>.subscription.* parameters override it', read_only=True),
    Param('input_thread', True, 'take input messages on a thread of their own, which waits '
          'on the input subscription alone (lsn_ros.nodes.pump); False: the executor takes '
          'them, rebuilding its wait set over all the node\'s entities for each',
          read_only=True),
    Param('input_depth', 1000, 'input subscription history depth (KEEP_LAST messages): '
          '1000 absorbs a 1 s stall at 1 kHz packets; samples DDS overwrites anyway are '
          'counted as packets_lost_before_node', read_only=True, lo=1, hi=100000),
    Param('max_stamp_jump_s', 1.0, 'a packet whose stream time (stamp + event offsets) '
          'lies more than this ahead of the stream (beyond the wall time since the last '
          'packet and the usual span of the packets its publisher skipped just before it, '
          'by sequence numbers), or wholly behind it beyond the lag, is held: rejected as '
          'bad_stamp '
          'when the stream goes on, or, after clock_jump_packets consistent packets at '
          'the new time, the stream re-anchors there (clock_jumps, WARN)',
          read_only=True, lo=1e-3, hi=1e6),
    Param('clock_jump_packets', 5, 'consistent packets at a new stream time that '
          'confirm a sensor clock jump (see max_stamp_jump_s)', read_only=True,
          lo=1, hi=10000),
    Param('inline_decisions', True, 'decide in the subscription callback when nothing is '
          'queued and the executor is not behind (no thread hand-off on the fast path); '
          'bursts still go through the bounded queue and the worker thread. False: every '
          'packet through the queue (always so for the classifier in grasp_mode:=topic, '
          'whose grasp_active must stay in order with the packets)', read_only=True),
    Param('inline_max_behind_s', 0.005, 'decide inline only while the executor takes each '
          'packet at most this long after DDS received it; further behind, packets go '
          'through the queue, where the worker decides them in batches',
          read_only=True, lo=0.0, hi=10.0),
    Param('finger_frames', ['finger0', 'finger1'], 'multi-finger sensors: the '
          'header.frame_id of each finger\'s packets (per-finger taxels), in finger order; '
          'packets of any other frame than these and "tactile" (global locations) are '
          'invalid (unknown_frame). Left at this default, the layout\'s frame_ids are '
          'used (NeuTouch: finger0, finger1). A 1-finger sensor ignores frame ids',
          read_only=True),
    Param('global_frames', ['tactile'], 'multi-finger sensors: the header.frame_id(s) '
          'whose packets carry global taxel indices 0..L-1 (all fingers in one packet, '
          'e.g. a driver publishing in its TF frame tactile_sensor_link); the same as '
          'lsn-ros train --global-frames. Left at this default, the layout\'s '
          'global_frames are used (the checkpoint\'s, i.e. those it was trained with; '
          'else tactile)', read_only=True),
    Param('max_queue_packets', 2000, 'bounded input queue: packets waiting for the '
          'engine; when full the oldest is dropped and counted', read_only=True,
          lo=1, hi=1000000),
    Param('max_packet_bytes', 4 * 1024 * 1024, 'largest input packet taken, in '
          'serialized bytes (an event costs 8 B on the wire: 4 MiB is about 520 000 '
          'events); a larger one is received and refused unread, counted as '
          'invalid.oversized, so one huge packet cannot stall the decisions or hold '
          'memory in the queue', read_only=True, lo=1024, hi=2**31 - 1),
    Param('diagnostics_period_s', 1.0, 'period of the /diagnostics status', read_only=True,
          lo=0.05, hi=3600.0),
    Param('exit_after_s', 0.0, 'shut down cleanly after this many seconds (0 = run '
          'until Ctrl-C); for smoke tests and scripted runs', read_only=True,
          lo=0.0, hi=1e9),
    Param('num_threads', 1, 'torch intra-op threads for the model (1 is fastest for '
          'one small model on a shared CPU)', read_only=True, lo=1, hi=256),
    # ---- health and output stamps (H2)
    Param('stale_after_s', 1.0, 'no input packet for this long while a grasp window is '
          'open or the slip alarm is ON makes /diagnostics WARN "no input" (the window '
          'stays open, the alarm is held, neither is turned off by wall-clock silence)',
          lo=0.01, hi=3600.0),
    Param('hardware_id', '', '/diagnostics hardware_id; empty = the header.frame_id of '
          'the first input packet (the node name until one arrived)', read_only=True),
    Param('output_frame_id', '', 'header.frame_id of the stamped outputs (slip_onset, '
          'final_class_stamped); empty = the header.frame_id of the first input packet',
          read_only=True),
)


def sensor_params(task_file: str, what: str) -> tuple[Param, ...]:
    """The checkpoint and sensor parameters every model node declares (read-only: the
    engine is built from them once). ``task_file`` is the shipped default model."""
    return (
        Param('checkpoint', '', f'{what} checkpoint (.pt); empty = the shipped default '
              f'models/{task_file}', read_only=True),
        Param('sensor_fingers', 0, 'configured sensor: 1 finger (39 taxels) or 2 (78); '
              '0 = take the checkpoint\'s layout. A checkpoint that does not fit refuses '
              'to start', read_only=True, lo=0, hi=2),
        Param('layout', '', 'configured sensor layout: a built-in name (neutouch, '
              'neutouch2, grid-<R>x<C>) or a layout YAML file (taxels, fingers, '
              'coordinates, frame_ids); empty = the checkpoint\'s layout. One that differs '
              'from the checkpoint\'s (taxels, fingers, coordinates) refuses to start; its '
              'frame_ids name the fingers\' packets', read_only=True),
        Param('bin_duration_s', 0.0, 'expected bin duration (s); 0 = the checkpoint\'s',
              read_only=True, lo=0.0, hi=10.0),
        Param('lag_s', -1.0, 'how late (s) a packet may arrive after its bin ended '
              '(fingers publish separate packets); -1 = automatic: for multi-finger '
              'sensors 0.01 or one bin, whichever is longer, else 0', read_only=True,
              lo=-1.0, hi=10.0),
    )


def declare(node: Node, params: Sequence[Param]) -> dict[str, Any]:
    """Declare ``params`` with descriptors and return their (start-up) values.

    Raises:
        ValueError: a start-up value that breaks a range or choice (clear message).
    """
    values = {}
    for p in params:
        value = node.declare_parameter(p.name, p.default, p.descriptor()).value
        why = p.check(value)
        if why:
            raise ValueError(f'invalid parameter {why}')
        values[p.name] = value
    return values


_Config = TypeVar('_Config')


def config_from(cls: type[_Config], values: dict[str, Any]) -> _Config:
    """Build the frozen config dataclass ``cls`` from parameter values (same names)."""
    return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})


# --------------------------------------------------------------------------- QoS
def input_qos(reliable: bool, depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable
                      else ReliabilityPolicy.BEST_EFFORT)


def output_qos(depth: int = 10) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE)


def latched_qos(depth: int) -> QoSProfile:
    """Reliable + transient-local: a late subscriber gets the latest ``depth`` states."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


# --------------------------------------------------------------------------- queue records
_CONTROL = 'control'
_PACKET = 'packet'


class QueueItem(NamedTuple):
    """One item of a node's input queue (packets and controls in arrival order).

    Attributes:
        kind: ``_PACKET`` (an input message) or ``_CONTROL`` (:meth:`EventNode.enqueue_control`).
        t_rx: receipt time (``time.perf_counter`` s).
        payload: a packet's message (serialized bytes or a message; ``(message, receipt
            ns)`` for dense frames) or the control item.
        src_ns: the DDS source timestamp of its message in ns (0: none).
        seq: an event packet's publication sequence number (None: none, or a control).
    """

    kind: str
    t_rx: float
    payload: Any
    src_ns: int
    seq: int | None


class RawPacket(NamedTuple):
    """One received, not yet decoded packet handed to :meth:`EventNode._process_packets`.

    Attributes:
        t_rx: receipt time (``time.perf_counter`` s).
        msg: the message as :class:`QueueItem` ``payload`` carries it.
        seq: its publication sequence number (None: none).
    """

    t_rx: float
    msg: Any
    seq: int | None


class HeldControl(NamedTuple):
    """A control waiting for the packets published before it (``control_sync_s``).

    Attributes:
        t_rx: receipt time (``time.perf_counter`` s).
        what: the control item, passed to :meth:`EventNode.control`.
        src_ns: the DDS source timestamp of its message in ns.
    """

    t_rx: float
    what: Any
    src_ns: int


# --------------------------------------------------------------------------- base node


class EventNode(Node):
    """Base of the classifier and slip detector: parameters, input, queue, worker,
    diagnostics. Subclasses implement :meth:`load_model` (setting ``engine``),
    :meth:`process` (pushing through :meth:`engine_push`) and :meth:`control`,
    :meth:`idle`.

    Args:
        name: node name.
        params: node-specific :class:`Param` s (declared after :data:`COMMON_PARAMS`).
        kwargs: passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``).

    Every attribute exists once the constructor returns; :meth:`prepare_input` renews
    the input path's parts that depend on the engine (see :meth:`_reset_input_path`).
    ``task`` is a word for /diagnostics ('objects', 'slip'); ``n_taxels`` the configured
    sensor's taxels (0 until :meth:`prepare_input`).
    """

    def __init__(self, name: str, params: Sequence[Param], **kwargs: Any):
        super().__init__(name, **kwargs)
        self._param_specs = {p.name: p for p in (*COMMON_PARAMS, *params)}
        self.values = declare(self, tuple(self._param_specs.values()))
        # ---- what is served (load_model)
        self.engine: Any = None
        self.model_name = '?'
        self.checkpoint_path = ''
        self.n_taxels = 0
        # ---- counters and latencies for /diagnostics
        self.invalid: Counter[str] = Counter()
        self.latency = LatencyStats()
        self.compute = LatencyStats()   # dequeue -> publish: the engine's own share
        self._t_work = 0.0
        self._engine_s = 0.0            # engine_push time of the run being decided
        self.packets = 0
        self.events_total = 0
        self.decisions = 0
        self._events_window = 0
        self._window_t = time.monotonic()
        self._rate = 0.0
        self._health_prev: dict[str, int] = {}   # counters at the diagnostics period start
        # ---- input: subscription, decoder, timing (subscribe_input, note_input)
        self._input_sub: Any = None
        self._pump: SubscriptionPump | None = None
        self._decode: Callable[[Any], np.ndarray] = _no_decoder
        self._diag_pub: Any = None
        self._last_input: float | None = None    # monotonic time of the last packet taken
        self._last_taken_rx: float | None = None  # receipt time of the last packet decided
        self.first_frame_id = ''
        self._reset_input_path(behind_ns=0)
        # A node driven by a control topic (classifier, grasp_mode:=topic) keeps packets
        # and grasp_active in ONE queue: deciding inline slows the executor's intake, and
        # a grasp_active False taken before the last packets of its grasp would cut the
        # window short (the grasp's last decisions would be lost).
        self._inline = bool(self.values['inline_decisions']) and \
            self.values.get('grasp_mode') != 'topic'
        self._inline_max_behind = float(self.values['inline_max_behind_s'])
        # ---- queue and worker
        self._engine_lock = threading.Lock()   # one decider at a time: callback or worker
        self._kick = threading.Event()         # something was queued for the worker
        self._stop = threading.Event()
        self._queue: DropOldestQueue[QueueItem] = DropOldestQueue(
            self.values['max_queue_packets'], droppable=lambda item: item.kind == _PACKET)
        self._held_controls: list[HeldControl] = []  # see enqueue_control
        self._worker: threading.Thread | None = None
        self.exit_code = 0
        self.done = Future()
        if self.values['exit_after_s'] > 0:
            self._exit_timer = self.create_timer(self.values['exit_after_s'],
                                                 lambda: self.done.set_result(True))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def sensor_layout(self, ck_layout: SensorLayout | None, path: str
                      ) -> SensorLayout | None:
        """The sensor layout to serve: the ``layout`` parameter's, or, when it is empty,
        the checkpoint's.

        Raises:
            StartupError: the parameter names no valid layout, or one that differs from
                the checkpoint's in taxels, fingers or coordinates (one line).
        """
        from lsn_ros.data.layout import (check_same_layout, LayoutError, resolve_layout,
                                         served_layout)
        spec = str(self.values.get('layout', '') or '')
        try:
            want = resolve_layout(spec)
            if want is None:
                return ck_layout
            check_same_layout(ck_layout, want, have_what=f"checkpoint {path}'s layout",
                              want_what=f'layout:={spec}',
                              advice="set layout:='' to serve the checkpoint's layout, or "
                                     'load a checkpoint trained for this sensor')
        except LayoutError as exc:
            raise StartupError(str(exc)) from exc
        return served_layout(ck_layout, want)

    # ---- construction-time steps (the managed variant runs them per transition)
    def bring_up(self) -> None:
        """Serve now: :meth:`load_model`, :meth:`create_outputs`, :meth:`start_io`,
        :meth:`track_input`, :meth:`announce` (the plain nodes call it at construction).

        Raises:
            StartupError: the checkpoint or the sensor configuration is refused.
        """
        layout = self.load_model()
        self.create_outputs()
        self.start_io(layout)
        self.track_input()
        self.announce()
        freeze_startup_heap()

    def load_model(self) -> SensorLayout | None:
        """Subclasses: load and check the checkpoint, build ``self.engine``; return the
        sensor layout. Raises :class:`StartupError` (one line) when it is refused."""
        raise NotImplementedError  # pragma: no cover

    def create_outputs(self) -> None:
        """Subclasses: their publishers (:meth:`make_publisher`), services, timers and
        control subscriptions."""

    def announce(self) -> None:
        """Subclasses: log what is served, publish an initial state."""

    # ---- to be called by subclasses once their engine exists
    def start_io(self, layout: SensorLayout) -> None:
        """Create the input subscription, diagnostics and the worker thread
        (:meth:`prepare_input`, :meth:`subscribe_input`, :meth:`start_diagnostics`,
        :meth:`start_worker`).

        Args:
            layout: the sensor's :class:`~lsn_ros.data.layout.SensorLayout`: packets whose
                ``header.frame_id`` is one of its ``frame_ids`` carry per-finger taxels
                (moved to ``finger * taxels_per_finger + taxel``, README "Bags"); other
                frames carry global location indices.
        """
        self.prepare_input(layout)
        self.subscribe_input(layout)
        self.start_diagnostics()
        self.start_worker()

    def prepare_input(self, layout: SensorLayout) -> None:
        """The input path's state for ``self.engine`` and the sensor ``layout``: a fresh
        :meth:`_reset_input_path` whose stamp check allows the engine's lag plus one bin
        behind the stream (no ROS entity)."""
        self.n_taxels = int(layout.n_locations)
        binner = getattr(self.engine, '_binner', None)
        self._reset_input_path(int(getattr(binner, 'lag_ns', 0))
                               + int(getattr(self.engine, 'bin_ns', 0)))

    def _reset_input_path(self, behind_ns: int) -> None:
        """A fresh stamp check (``behind_ns``: how far behind the stream a packet may lie,
        :class:`~lsn_ros.ingest.StampGuard`), sequence trackers, intake, stage timers and
        the input path's counters (``qos_incompatible``, ``inline_packets``, ``quiet_s``)."""
        self._guard = StampGuard(int(self.values['max_stamp_jump_s'] * 1e9), behind_ns,
                                 self.values['clock_jump_packets'])
        self._seq = SequenceTracker()
        # the same numbers seen where packets are decided: a gap there is every packet of
        # the publisher skipped before this one (lost in DDS or dropped by a full queue),
        # which the stamp check must not take for a jump (StampGuard.admit, skipped)
        self._seq_taken = SequenceTracker()
        self.qos_incompatible = 0
        self._intake = Intake(lambda m: self._decode(m), self._guard, self.invalid)
        self.quiet_s = 0.0           # time the worker was awake and saw no input
        self._t_decided = 0.0        # monotonic end of the last _process_packets
        self.stages = {name: LatencyStats() for name in self.STAGES}
        self.inline_packets = 0

    def engine_push(self, *args: Any, **kwargs: Any) -> Any:
        """``self.engine.push(*args, **kwargs)``, its time counted in the ``engine`` stage
        of the run being decided (:meth:`process` pushes through it)."""
        t = time.perf_counter()
        try:
            return self.engine.push(*args, **kwargs)
        finally:
            self._engine_s += time.perf_counter() - t

    def subscribe_input(self, layout: SensorLayout) -> None:
        """Create the input subscription (``tactile/events`` or ``tactile/frames``, by
        ``input_type``) and its decoder; packets flow from here on."""
        qos = input_qos(self.values['input_reliable'], self.values['input_depth'])
        own = bool(self.values['input_thread'])
        sub_opts = {'qos_overriding_options': QoSOverridingOptions.with_default_policies(),
                    'event_callbacks': SubscriptionEventCallbacks(
                        incompatible_qos=self._on_incompatible_qos),
                    'callback_group': OwnThreadGroup() if own else None}
        if self.values['input_type'] == 'events':
            frames = list(self.values['finger_frames'])
            if frames == list(self._param_specs['finger_frames'].default) and \
                    getattr(layout, 'frame_ids', ()):
                frames = list(layout.frame_ids)   # a custom layout names its fingers
            glob = list(self.values['global_frames'])
            if glob == list(self._param_specs['global_frames'].default):
                glob = list(getattr(layout, 'global_frames', None) or glob)
            self._decode = warn_unknown_frames(make_event_decoder(layout, frames, glob),
                                               self.get_logger())
            # serialized messages: the size check comes before any parsing, and a
            # PointCloud2 is read as a view of its CDR bytes (lsn_ros.ingest)
            self._intake.parse = pointcloud2_reader(
                lambda raw: deserialize_message(raw, PointCloud2))
            self._input_sub = self.create_subscription(
                PointCloud2, 'tactile/events', self._on_packet, qos, raw=True, **sub_opts)
            take: Callable[[Any, dict], None] = self._take_packet
        else:
            from msg_adapters.frames import SendOnDeltaEncoder, multiarray_to_frame
            enc = SendOnDeltaEncoder(self.n_taxels, self.values['frame_delta'])
            clock = self.get_clock()

            def decode(item: tuple[Float32MultiArray, int]) -> np.ndarray:
                msg, t_ns = item  # frames carry no stamp: their receipt time is theirs
                frame = multiarray_to_frame(msg, n_taxels=self.n_taxels)
                return enc.encode(frame, t_ns)

            def on_frame(msg: Float32MultiArray, info: dict) -> None:
                self._queue.put(QueueItem(_PACKET, time.perf_counter(),
                                          (msg, clock.now().nanoseconds),
                                          int(info.get('source_timestamp') or 0), None))
                self._kick.set()
                self._seq.observe('frames', info.get('publication_sequence_number'))
                self._note_dds(info, time.time_ns())
            self._decode = decode
            self._input_sub = self.create_subscription(
                Float32MultiArray, 'tactile/frames', on_frame, qos, **sub_opts)
            take = on_frame
        if own:
            self._pump = SubscriptionPump(self._input_sub, self.context, take,
                                          self._on_input_error, f'{self.get_name()}_input')

    def start_diagnostics(self) -> None:
        """The ``/diagnostics`` publisher and its timer (``diagnostics_period_s``)."""
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(self.values['diagnostics_period_s'], self.publish_diagnostics)

    def start_worker(self) -> None:
        """Start the worker thread that decides queued packets."""
        # The executor thread (message intake) and the worker share the GIL; at Python's
        # default 5 ms switch interval a worker that wakes for a packet waits up to 5 ms
        # per hand-off behind the executor, and while the worker decides a backlog the
        # executor takes each message only as fast as the GIL comes back to it (several
        # hand-offs per message): 0.1 ms keeps both near their compute time.
        sys.setswitchinterval(min(sys.getswitchinterval(), self.GIL_SWITCH_S))
        self._worker = threading.Thread(target=self._work, name=f'{self.get_name()}_engine',
                                        daemon=True)
        self._worker.start()
        if self._pump is not None:
            self._pump.start()

    def stop_input(self) -> None:
        """Stop taking input: the pump thread (``input_thread``) ends; call before the
        input subscription is destroyed."""
        if self._pump is not None:
            self._pump.stop()
            self._pump = None

    def _on_input_error(self, exc: BaseException) -> None:
        """An input callback raised on the pump thread: counted, logged, input goes on."""
        self.invalid['internal_error'] += 1
        self.get_logger().error(f'input error (skipped): {exc!r}')

    # ---- executor-side callbacks (cheap)
    #: stages of a packet's way, timed for /diagnostics (``stage.<name>_p50_ms`` ...):
    #: dds (publish -> DDS reception, source/received timestamps), executor (DDS
    #: reception -> callback), queue (callback -> processing starts; 0 inline), decode,
    #: guard (stamp check), engine (engine_push), publish (the rest of process():
    #: output messages, publish, bookkeeping). Per packet up to guard, per decided run after.
    STAGES = ('dds', 'executor', 'queue', 'decode', 'guard', 'engine', 'publish')
    #: messages the input callback takes from its subscription itself, after the one
    #: the executor handed it, before it returns to the executor
    DRAIN_MAX = 64

    def _on_packet(self, msg: Any, info: dict) -> None:
        """The input subscription's callback: take this packet, then up to
        :attr:`DRAIN_MAX` more that already wait in the subscription. The executor pays
        a wait-set rebuild over all the node's entities per message it hands out; taken
        here, a message costs one ``take_message``, so a backlog leaves DDS's history
        before it overflows (counted as ``packets_lost_before_node``)."""
        self._take_packet(msg, info)
        sub = self._input_sub
        try:
            for _ in range(self.DRAIN_MAX):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    return
                self._take_packet(*got)
        except InvalidHandle:   # the node is being destroyed
            return

    def _take_packet(self, msg: Any, info: dict) -> None:
        """One input packet (serialized bytes, or a message): decided inline when
        nothing waits, else queued; one above ``max_packet_bytes`` is refused unread."""
        t_rx = time.perf_counter()
        # rclpy 7.1.6 message info has no publisher GID: publishers are told apart by
        # their sequence numbers (lsn_ros.ingest.SequenceTracker); one key for the topic,
        # since one publisher may send several frames (fingers)
        seq = info.get('publication_sequence_number')
        self._seq.observe('events', seq)
        behind = self._note_dds(info, time.time_ns())
        if self._oversized(msg, seq):
            return
        if self._inline and behind <= self._inline_max_behind and not len(self._queue) \
                and not self._held_controls and self._engine_lock.acquire(blocking=False):
            try:
                if not len(self._queue):  # nothing older waits: decide here, now
                    self.inline_packets += 1
                    try:
                        self._process_packets([RawPacket(t_rx, msg, seq)])
                    except Exception as exc:  # noqa: BLE001 - log, count, keep serving
                        self.invalid['internal_error'] += 1
                        self.get_logger().error(f'engine error (skipped): {exc!r}')
                    return
            finally:
                self._engine_lock.release()
        self._queue.put(QueueItem(_PACKET, t_rx, msg, int(info.get('source_timestamp') or 0),
                                  seq))
        self._kick.set()

    def _oversized(self, msg: Any, seq: int | None) -> bool:
        """Refuse (count as received, processed and ``invalid.oversized``) a packet larger
        than ``max_packet_bytes``; True when refused."""
        if serialized_size(msg) <= self.values['max_packet_bytes']:
            return False
        del seq   # the worker sees it skipped: slack for the stamp check, no loss
        with self._engine_lock:   # the worker counts packets under it too
            self.packets += 1
            self.invalid['oversized'] += 1
        return True

    def _note_dds(self, info: dict, now_ns: int) -> float:
        """Time the DDS and executor stages of one sample; return how far (s) the
        executor is behind DDS (0 when the RMW gives no reception time)."""
        rcv = int(info.get('received_timestamp') or 0)
        if rcv <= 0:
            return 0.0
        src = int(info.get('source_timestamp') or 0)
        if src > 0:
            self.stages['dds'].add((rcv - src) * 1e-9)
        behind = (now_ns - rcv) * 1e-9
        self.stages['executor'].add(behind)
        return behind

    def _on_incompatible_qos(self, info: Any) -> None:
        self.qos_incompatible += int(info.total_count_change)
        self.get_logger().warn(
            f'{info.total_count_change} endpoint(s) with incompatible QoS on an input or '
            f'output of this node (last policy: {qos_policy_name_from_kind(info.last_policy_kind)}'
            f'); they exchange nothing with it. Counted as qos_incompatible in /diagnostics')

    def make_publisher(self, msg_type: Any, topic: str, qos: QoSProfile) -> Any:
        """``create_publisher`` with ``qos_overrides.<topic>.publisher.*`` parameters
        (history, depth, reliability; ``QoSOverridingOptions``) and incompatible-QoS
        events counted as ``qos_incompatible``. For the nodes' outputs."""
        return self.create_publisher(
            msg_type, topic, qos,
            qos_overriding_options=QoSOverridingOptions.with_default_policies(),
            event_callbacks=PublisherEventCallbacks(
                incompatible_qos=self._on_incompatible_qos))

    @property
    def packets_lost_before_node(self) -> int:
        """Samples the publishers sent that never reached the node's callback (DDS
        history overwritten, best-effort losses): gaps in publication sequence numbers."""
        return int(self._seq.lost)

    @property
    def clock_jumps(self) -> int:
        """Confirmed sensor clock jumps (the stream re-anchored)."""
        return int(self._guard.clock_jumps)

    def input_diagnostic_values(self) -> list[tuple[str, str]]:
        """The input path's state for /diagnostics (its fault counters come through
        :meth:`health_counters`)."""
        sub = self._input_sub
        if sub is None:
            return []
        q = sub.qos_profile
        kv = []
        for name, st in self.stages.items():
            for tag, v in zip(('p50', 'p99', 'p999'), st.percentiles_ms((50, 99, 99.9))):
                kv.append((f'stage.{name}_{tag}_ms', f'{v:.3f}'))
        return kv + [('inline_packets', str(self.inline_packets)),
                     ('input_thread', 'own' if self._pump is not None else 'executor'),
                     ('input_qos', f'{q.reliability.name} {q.history.name} {q.depth}'),
                     ('input_publishers_seen', str(self._seq.tracks_opened)),
                     ('packets_held_stamp_check', str(self._guard.held)),
                     ('last_clock_jump_s', f'{self._guard.last_jump_ns / 1e9:.6f}')]

    def _on_clock_jump(self, first: Any) -> None:
        """A confirmed clock jump; ``first`` is the first packet on the new clock."""
        g = self._guard
        self.get_logger().warn(
            f'sensor clock jumped {g.last_jump_ns / 1e9:+.6f} s (confirmed by '
            f'{g.confirm_packets} consistent packets): the stream goes on at the new time '
            f'({g.clock_jumps} clock jumps so far)')
        for part in (self.engine, getattr(self, 'gate', None)):
            if hasattr(part, 're_anchor'):
                part.re_anchor(first.t_first if first.stamp_ns is None
                               else min(first.stamp_ns, first.t_first))

    def enqueue_control(self, what: Any, source_ns: int = 0) -> None:
        """Queue a control item (grasp start/stop, reset) in order with the packets; a
        full queue drops packets, never controls.

        Args:
            what: passed to :meth:`control`.
            source_ns: the DDS source timestamp of the message that carried it (0: none,
                e.g. a service call). With :attr:`control_sync_s` > 0 such a control takes
                effect in PUBLISH order with the event packets: it waits (at most
                ``control_sync_s``) until a packet published after it is taken, so a
                ``grasp_active`` False that overtook the last packets of its grasp on
                another topic does not cut the window short.
        """
        self._queue.put(QueueItem(_CONTROL, time.perf_counter(), what, int(source_ns), None))
        self._kick.set()

    #: how long (s) a control with a source timestamp waits for the packets published
    #: before it (0 = controls act when taken); subclasses set it from a parameter
    control_sync_s = 0.0

    def _release_controls(self, pending: list[RawPacket], src_ns: int | None, now: float
                          ) -> list[RawPacket]:
        """Apply the held controls that are due before a packet published at ``src_ns``
        (None: the hold timed out at ``now`` for those older than ``control_sync_s``);
        ``pending`` packets, all published before them, are decided first."""
        held = self._held_controls
        while held and ((src_ns is not None and (src_ns <= 0 or src_ns >= held[0].src_ns))
                        or (src_ns is None and now - held[0].t_rx >= self.control_sync_s)):
            self._process_packets(pending)
            pending = []
            ctl = held.pop(0)
            self.control(ctl.what, ctl.t_rx)
        return pending

    # ---- worker
    #: the process's GIL switch interval (s) once the worker runs (see start_worker)
    GIL_SWITCH_S = 0.0001
    #: at most this many queued packets are decided together when the worker is behind
    MAX_BATCH = 128
    #: ... and never across a silence longer than this (grasp boundaries stay visible)
    BATCH_GAP_NS = 50_000_000

    #: wall-clock tick of the worker while idle; a longer tick (the process was not
    #: scheduled) adds at most this much to :attr:`quiet_s`
    IDLE_TICK_S = 0.05
    #: packets held by the stamp check are rejected after this long without input
    HOLD_S = 0.5

    def _work(self) -> None:
        last_tick = time.monotonic()
        while not self._stop.is_set():
            self._kick.wait(self.IDLE_TICK_S)
            self._kick.clear()
            # pop and decide under the engine lock: the callback's inline path never
            # overtakes packets the worker has taken
            with self._engine_lock:
                items = self._queue.get_batch(self.MAX_BATCH, timeout=0)
                now = time.monotonic()
                # quiet_s: input silence the worker was awake to see. A stall of the whole
                # process (a loaded machine) adds at most two ticks, so it cannot pass
                # for a pause of the sensor (auto grasp windows are not split by it).
                # Packets (inline or queued) reset it in _process_packets.
                # Time spent deciding (inline, or a caller's) is no silence either.
                if not items:
                    since = max(last_tick, self._t_decided)
                    self.quiet_s += min(max(now - since, 0.0), 2 * self.IDLE_TICK_S)
                last_tick = now
                try:
                    if not items:
                        self._intake.expire(time.perf_counter(), self.HOLD_S)
                        self._release_controls([], None, time.perf_counter())
                        self.idle()
                        continue
                    self._decide_items(items)
                except Exception as exc:  # noqa: BLE001 - log, count, keep serving
                    if self._stop.is_set():
                        break
                    self.invalid['internal_error'] += 1
                    self.get_logger().error(f'engine error (skipped): {exc!r}')
            if len(self._queue):
                self._kick.set()

    def _decide_items(self, items: list[QueueItem]) -> None:
        """Decide a batch taken from the queue, in order: consecutive packets together
        (:meth:`_process_packets`), each control between them (:meth:`control`; held
        until the packets published before it are taken when it has a source timestamp
        and :attr:`control_sync_s` > 0)."""
        pending: list[RawPacket] = []
        for it in items:
            if it.kind == _CONTROL:
                if self.control_sync_s > 0 and (it.src_ns > 0 or self._held_controls):
                    # acts in publish order (enqueue_control)
                    self._held_controls.append(HeldControl(it.t_rx, it.payload, it.src_ns))
                    continue
                self._process_packets(pending)
                pending = []
                self.control(it.payload, it.t_rx)
            else:
                if self._held_controls:
                    pending = self._release_controls(pending, it.src_ns, 0.0)
                pending.append(RawPacket(it.t_rx, it.payload, it.seq))
        self._process_packets(pending)
        self._release_controls([], None, time.perf_counter())

    def _process_packets(self, packets: list[RawPacket]) -> None:
        """Decode and stamp-check packets (:class:`lsn_ros.ingest.Intake`: bad ones
        counted by reason, outliers held until the stream shows whether they are bad
        stamps or a clock jump) and hand runs of good ones to :meth:`process`. Packets
        that queued up while the engine was busy are merged into runs
        (:class:`lsn_ros.ingest.RunBuilder`): one push each, the decisions of pushing
        them one by one; their latency is counted from a run's OLDEST packet's receipt.
        The first packet after more than ``quiet_reset_s`` of input silence starts a
        new stream (:meth:`restart_after_quiet`) unless its stamp continues the old one
        (:meth:`lsn_ros.ingest.Intake.continues`)."""
        stages = self.stages
        if packets:
            limit = self.values.get('quiet_reset_s')
            last, self._last_taken_rx = self._last_taken_rx, packets[-1].t_rx
            # silent both by receipt times and while the worker was awake: a stall of the
            # whole process (load) delays receipts but is no silence of the sensor; nor
            # is a packet that continues the stream's sensor time (a transport stall: a
            # RELIABLE repair, a starved publisher)
            if limit is not None and last is not None and self.quiet_s > float(limit) \
                    and packets[0].t_rx - last > float(limit) \
                    and not self._intake.continues(packets[0].msg, int(float(limit) * 1e9)):
                self.restart_after_quiet()
            self.quiet_s = 0.0
        runs = RunBuilder(self._batch_gap_ns(), self.MERGE_EMPTY_PACKETS)
        t_start = time.perf_counter()
        for pk in packets:
            self.packets += 1
            stages['queue'].add(max(t_start - pk.t_rx, 0.0))
            skipped = self._seq_taken.observe('events', pk.seq)  # 0 without a number
            ready, jumped = self._intake.take(pk.msg, pk.t_rx, skipped)  # decode + stamp check
            stages['decode'].add(self._intake.decode_s)
            stages['guard'].add(self._intake.guard_s)
            if jumped:
                self._decide_runs(runs.finish())
                self._on_clock_jump(ready[0])
            for pkt in ready:
                self.events_total += len(pkt.events)
                self._events_window += len(pkt.events)
                self._decide_runs(runs.add(pkt))
        self._decide_runs(runs.finish())
        self._t_decided = time.monotonic()

    #: empty packets inside a backlog only move the stream time of the run they follow
    #: (exact for an engine whose bins close on stream time; see RunBuilder)
    MERGE_EMPTY_PACKETS = False

    def _batch_gap_ns(self) -> int:
        """The widest event gap a run may span: :attr:`BATCH_GAP_NS`, and below the
        engine's stream restart gap minus its lag (so every restart is seen)."""
        reset_ns = getattr(self.engine, 'gap_reset_ns', None)
        if reset_ns is None:
            return self.BATCH_GAP_NS
        lag_ns = int(getattr(getattr(self.engine, '_binner', None), 'lag_ns', 0))
        return max(0, min(self.BATCH_GAP_NS, int(reset_ns) - lag_ns))

    def _decide_runs(self, runs: list) -> None:
        """Push each :class:`lsn_ros.ingest.Run` through :meth:`process` (then its
        trailing empty stamp), timing the engine and publish stages."""
        for run in runs:
            self._t_work = t = time.perf_counter()
            self._engine_s = 0.0
            try:
                self.process(run.events, run.stamp_ns, run.t_rx)
                if run.advance_ns is not None:
                    self.process(empty_events(), run.advance_ns, run.t_rx)
            except EngineError as exc:
                self.invalid[exc.reason] += 1
            dt = time.perf_counter() - t
            self.stages['engine'].add(self._engine_s)
            self.stages['publish'].add(max(dt - self._engine_s, 0.0))

    def restart_after_quiet(self) -> None:
        """Input was silent for longer than ``quiet_reset_s`` (wall clock, while the
        worker was awake) and the next packet does not continue the stream's sensor time
        (behind it, or more than ``quiet_reset_s`` past it): that packet starts a new
        stream, as on a fresh node. The
        stamp check forgets the old stream (held packets are rejected and counted) and an
        engine with ``new_stream`` starts afresh at the next packet."""
        self._intake.reset()
        new_stream = getattr(self.engine, 'new_stream', None)
        if new_stream is not None:
            new_stream()

    def record_latency(self, t_rx: float) -> None:
        """One decision published: latency from packet receipt to now."""
        now = time.perf_counter()
        self.latency.add(now - t_rx)
        if self._t_work:
            self.compute.add(now - self._t_work)
        self.decisions += 1

    def process(self, events: np.ndarray, stamp_ns: int | None, t_rx: float) -> None:
        raise NotImplementedError  # pragma: no cover

    def control(self, what: Any, t_rx: float) -> None:
        del what, t_rx

    def idle(self) -> None:
        """Called by the worker when no input arrived for 50 ms."""

    # ---- parameters
    def validate_update(self, new: dict[str, Any]) -> str | None:
        """Subclasses: cross-field checks on the would-be values; return a reason."""
        del new
        return None

    def apply_update(self, new: dict[str, Any]) -> None:
        """Subclasses: take validated values (rebuild their frozen config)."""

    def _on_set_parameters(self, parameters: list) -> SetParametersResult:
        new = dict(self.values)
        for prm in parameters:
            spec = self._param_specs.get(prm.name)
            if spec is None:
                continue
            why = spec.check(prm.value)
            if why:
                return SetParametersResult(successful=False, reason=why)
            new[prm.name] = prm.value
        why = self.validate_update(new)
        if why:
            return SetParametersResult(successful=False, reason=why)
        self.values = new
        self.apply_update(new)
        return SetParametersResult(successful=True)

    # ---- health and /diagnostics (H2)
    def diagnostic_values(self) -> list[tuple[str, str]]:
        """Subclasses add their own key/values."""
        return []

    def active_state(self) -> str:
        """Subclasses: what is active that needs input (``'grasp window open'``,
        ``'slip alarm ON'``), or ``''``. No input for ``stale_after_s`` while something
        is active makes the status WARN "no input"."""
        return ''

    def note_input(self, frame_id: str | None = None) -> None:
        """One input packet taken (worker side): its receipt time and frame id (the first
        frame id seen is the default ``hardware_id`` and ``output_frame_id``)."""
        self._last_input = time.monotonic()
        if frame_id and not self.first_frame_id:
            self.first_frame_id = str(frame_id)

    def track_input(self) -> None:
        """Make every decoded packet call :meth:`note_input` with its
        ``header.frame_id`` (call once, after :meth:`start_io`)."""
        decode = self._decode

        def tracked(msg: Any) -> np.ndarray:
            h = getattr(msg, 'header', None)
            self.note_input(h.frame_id if h is not None else None)
            return decode(msg)
        self._decode = tracked

    def input_age_s(self) -> float | None:
        """Seconds since the last input packet (None: none yet)."""
        t = self._last_input
        return None if t is None else time.monotonic() - t

    def input_stale(self) -> str:
        """``'no input for X s while <active>'`` when stale, else ``''``."""
        active = self.active_state()
        age = self.input_age_s()
        if not active or age is None or age <= self.values['stale_after_s']:
            return ''
        return f'no input for {age:.1f} s while {active}'

    def output_frame_id(self) -> str:
        """``header.frame_id`` of the stamped outputs."""
        return self.values['output_frame_id'] or self.first_frame_id

    def hardware_id(self) -> str:
        return (self.values['hardware_id'] or self.first_frame_id
                or self.get_fully_qualified_name())

    def health_counters(self) -> dict[str, int]:
        """Cumulative fault counters; an increase within a diagnostics period makes that
        period WARN. The input path's counters are included when it has them (attributes
        ``packets_lost_before_node``, ``qos_incompatible``, ``clock_jumps`` or a dict
        ``input_counters``)."""
        c = {'packets_dropped_queue_full': int(self._queue.dropped),
             'invalid_packets': int(sum(self.invalid.values()))}
        for name in ('packets_lost_before_node', 'qos_incompatible', 'clock_jumps'):
            v = getattr(self, name, None)
            if isinstance(v, (int, np.integer)):
                c[name] = int(v)
        # decisions the engine refused (NaN/Inf scores: no class, no alarm change)
        for k, v in getattr(self.engine, 'invalid', {}).items():
            c[f'decisions_refused.{k}'] = int(v)
        extra = getattr(self, 'input_counters', None)
        if isinstance(extra, dict):
            c.update({str(k): int(v) for k, v in extra.items()
                      if isinstance(v, (int, np.integer))})
        return c

    def restart_health_period(self) -> None:
        """Start a new diagnostics period now (``~/reset``): faults before it no longer
        make the status WARN; the counters stay cumulative."""
        self._health_prev = self.health_counters()

    def health(self, counters: dict[str, int] | None = None
               ) -> tuple[int, str, dict[str, int]]:
        """``(level, message, faults of this period)`` for the period since the last call
        (or :meth:`restart_health_period`): WARN when input went stale while something
        is active, or a fault counter grew in the period; else OK. Only the
        diagnostics timer should call it (it ends the period). ``counters``: the
        :meth:`health_counters` snapshot the caller also publishes (default: taken now)."""
        counters = self.health_counters() if counters is None else counters
        prev = self._health_prev
        self._health_prev = counters
        faults = {k: v - prev.get(k, 0) for k, v in counters.items() if v > prev.get(k, 0)}
        problems = []
        if self._pump is not None and self._pump.ended:
            problems.append(f'input thread ended ({self._pump.ended}): no input is taken, '
                            'restart the node')
        stale = self.input_stale()
        if stale:
            problems.append(stale)
        if faults:
            problems.append(', '.join(f'{v} {k}' for k, v in faults.items())
                            + ' in the last period')
        if problems:
            return 1, '; '.join(problems), faults   # DiagnosticStatus.WARN
        age = self.input_age_s()
        if age is None:
            msg = 'ok, no input yet'
        elif age > self.values['stale_after_s']:
            msg = f'ok, idle (no input for {age:.1f} s)'
        else:
            msg = 'ok'
        return 0, msg, faults

    def input_state(self) -> str:
        """``none yet`` | ``ok`` | ``idle`` (no input, nothing active) | ``stale``."""
        age = self.input_age_s()
        if age is None:
            return 'none yet'
        if age <= self.values['stale_after_s']:
            return 'ok'
        return 'stale' if self.active_state() else 'idle'

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        dt = max(now - self._window_t, 1e-9)
        self._rate = self._events_window / dt
        self._events_window, self._window_t = 0, now
        p50, p99 = self.latency.percentiles_ms()
        # one snapshot for the level and the published counters: a fault counted between
        # two snapshots would show in this row's values under an OK level (and WARN only
        # one period later)
        counters = self.health_counters()
        level, message, _ = self.health(counters)
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: tactile {self.task}'
        st.hardware_id = self.hardware_id()
        st.level = DiagnosticStatus.WARN if level else DiagnosticStatus.OK
        st.message = message
        age = self.input_age_s()
        kv = [('model', self.model_name), ('checkpoint', self.checkpoint_path),
              ('input', self.input_state()),
              ('last_input_age_s', 'none' if age is None else f'{age:.3f}'),
              ('frame_id', self.first_frame_id),
              ('event_rate_per_s', f'{self._rate:.1f}'),
              ('events_total', str(self.events_total)),
              ('packets_received', str(self.packets + len(self._queue) + self._queue.dropped)),
              ('packets_processed', str(self.packets)),
              ('packets_dropped_queue_full', str(counters['packets_dropped_queue_full'])),
              ('queue_depth', str(len(self._queue))),
              ('queue_high_water', str(self._queue.high_water)),
              ('invalid_packets', str(counters['invalid_packets']))]
        kv += [(k, str(v)) for k, v in counters.items()
               if k not in ('packets_dropped_queue_full', 'invalid_packets')]
        kv += self.input_diagnostic_values()
        kv += [(f'invalid.{k}', str(v)) for k, v in sorted(self.invalid.items())]
        kv += [('decisions', str(self.decisions)),
               ('decision_latency_p50_ms', f'{p50:.3f}'),
               ('decision_latency_p99_ms', f'{p99:.3f}')]
        kv += [('decision_latency_p999_ms', f'{self.latency.percentiles_ms((99.9,))[0]:.3f}')]
        c50, c99 = self.compute.percentiles_ms()
        kv += [('compute_latency_p50_ms', f'{c50:.3f}'), ('compute_latency_p99_ms', f'{c99:.3f}')]
        kv += self.diagnostic_values()
        st.values = [KeyValue(key=k, value=v) for k, v in kv]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    task = 'events'

    def shutdown(self) -> None:
        """Stop the input pump and the worker (:meth:`destroy_node` calls it too)."""
        self.stop_input()
        self._stop.set()
        self._queue.close()
        if self._worker is not None:
            self._worker.join(timeout=2.0)

    def destroy_node(self) -> None:
        """Stop the input thread and the worker (:meth:`shutdown`), then destroy the
        node: a pump thread left waiting on a destroyed subscription would abort the
        process at exit."""
        self.shutdown()
        super().destroy_node()


def freeze_startup_heap() -> None:
    """Move every object alive now (torch, rclpy, the model) out of the cyclic garbage
    collector's reach (``gc.collect(); gc.freeze()``).

    A full (generation 2) collection walks every tracked object; after ``import torch``
    and a model load that is ~170 000 objects and took 86-93 ms here, a stall that lands
    in the middle of a decision and queues every packet behind it. Frozen, the
    collections the live path still triggers see only its own young objects. Objects of
    the frozen heap are still freed by reference counting; :func:`thaw_heap` gives the
    collector back a frozen heap before a managed node drops its model.
    """
    gc.collect()
    gc.freeze()


def thaw_heap() -> None:
    """Undo :func:`freeze_startup_heap` and collect (cycles of a dropped model)."""
    gc.unfreeze()
    gc.collect()


def _no_decoder(msg: Any) -> np.ndarray:
    """The decoder until :meth:`EventNode.subscribe_input` sets one: refuses every
    message (there is no input subscription to deliver one yet)."""
    raise RuntimeError('no input subscription')


def make_event_decoder(layout: SensorLayout | None, finger_frames: Sequence[str] | None = None,
                       global_frames: Sequence[str] | None = None
                       ) -> Callable[[Any], np.ndarray]:
    """PointCloud2 -> events in the layout's global locations: the offline reader's rule
    (:func:`lsn_ros.data.bags.event_decoder`, one function for both), so live == offline.

    Multi-finger packets of a frame in ``finger_frames`` (default the layout's
    ``frame_ids``) carry per-finger taxels, moved to ``finger * taxels_per_finger +
    taxel``; a frame in ``global_frames`` (default the layout's, ``["tactile"]``) carries
    global locations; any other frame is ``unknown_frame``. A 1-finger sensor takes any
    frame id.
    """
    from lsn_ros.data.bags import event_decoder
    return event_decoder(layout, finger_frames, global_frames)


def warn_unknown_frames(decode: Callable[[Any], np.ndarray], logger: Any
                        ) -> Callable[[Any], np.ndarray]:
    """``decode`` that logs (WARN, once per frame id) why a packet's frame is refused
    (``unknown_frame``: the message names ``global_frames`` / ``finger_frames``), then
    raises as ``decode`` does; the caller still counts every such packet."""
    warned: set[str] = set()

    def checked(msg: Any) -> np.ndarray:
        try:
            return decode(msg)
        except Exception as exc:
            fid = getattr(getattr(msg, 'header', None), 'frame_id', '')
            if getattr(exc, 'reason', None) == 'unknown_frame' and fid not in warned:
                warned.add(fid)
                logger.warn(f'{exc} (every such packet is counted as '
                            'invalid.unknown_frame; logged once per frame id)')
            raise
    return checked


def _stamp_ns(msg: Any) -> int | None:
    h = getattr(msg, 'header', None)
    if h is None:
        return None
    return int(h.stamp.sec) * 1_000_000_000 + int(h.stamp.nanosec)


def diagnostics_dict(status: DiagnosticStatus) -> dict[str, str]:
    """KeyValues of one status as a dict (tests, bench, demo)."""
    return {kv.key: kv.value for kv in status.values}


# --------------------------------------------------------------------------- main
class StartupError(RuntimeError):
    """A node cannot start (bad checkpoint, mismatched sensor, bad parameter)."""


#: start-up failures that are the user's configuration, not a bug: one line, exit 2
STARTUP_ERRORS: tuple[type[BaseException], ...] = (
    StartupError, ValueError, FileNotFoundError, ParameterException)


def one_line(exc: BaseException) -> str:
    """An exception's message as one line (multi-line checkpoint mismatches joined by
    ``'; '``), e.g. ``checkpoint x.pt does not match ...: taxels: checkpoint has 78,
    requested 39; Train a model ...``."""
    parts = [ln.strip().lstrip('-').strip() for ln in str(exc).splitlines()]
    parts = [p for p in parts if p]
    if not parts:
        return type(exc).__name__
    head, rest = parts[0], parts[1:]
    return head + (' ' + '; '.join(rest) if rest else '')


def spin_until_done(executor: Any, future: Future, poll_s: float = 0.1) -> None:
    """Spin ``executor`` until ``future`` is done (or the context shuts down).

    Not ``executor.spin_until_future_complete``: rclpy 7.1.6 adds a done callback to the
    future on every ``spin_once_until_future_complete``, i.e. one per executed callback,
    never removed - a node taking 1 kHz packets grew ~0.3 MB/s (``bench soak``).

    A callback that fails because the context shut down under it (SIGINT while a timer
    publishes: ``RCLError: publisher's context is invalid``) ends the spin like the
    shutdown itself; an error raised while the context is still valid propagates.
    """
    while not future.done() and executor.context.ok():
        try:
            executor.spin_once(timeout_sec=poll_s)
        except Exception:  # noqa: BLE001 - re-raised unless the context is gone
            if executor.context.ok():
                raise
            return


def main_for(factory: Callable[[], Node | Sequence[Node]], args: list[str] | None = None,
             *, hard_exit: bool = True) -> int:
    """``rclpy.init`` → build the node → spin → clean shutdown (no traceback on Ctrl-C).

    ``factory`` may return several nodes (one process, one executor): the process runs
    until the first of them is done and exits with the highest ``exit_code``.

    A start-up failure that is a configuration problem (checkpoint missing, unreadable,
    of the other task or not fitting the sensor / binning / window; an invalid parameter
    or ROS argument) prints ONE line ``<node>: cannot start: <what differs>`` to stderr
    and returns 2, without a traceback. Anything else raised while building the node is
    a bug and keeps its traceback (exit 1).

    With ``hard_exit`` (the node executables), once the node is destroyed and rclpy shut
    down the process ends with ``os._exit(code)`` after flushing stdout/stderr: nothing
    is left to do, and interpreter teardown (a daemon thread frozen inside a torch or
    DDS call, DDS destructors at exit) can then never keep a stopped node's process
    alive. ``hard_exit=False`` returns the code instead (in-process use).
    """
    code = _run_node(factory, args)
    if hard_exit:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)
    return code


def _any_done(futures: Sequence[Future]) -> Future:
    """A future done as soon as one of ``futures`` is."""
    if len(futures) == 1:
        return futures[0]
    any_done = Future()
    for f in futures:
        f.add_done_callback(lambda _: any_done.done() or any_done.set_result(True))
    return any_done


def _run_node(factory: Callable[[], Node | Sequence[Node]], args: list[str] | None) -> int:
    prog = (sys.argv[0] if sys.argv else 'node').rsplit('/', 1)[-1]
    try:
        rclpy.init(args=args)
    except Exception as exc:  # noqa: BLE001 - e.g. a malformed --ros-args rule
        print(f'{prog}: cannot start: {one_line(exc)}', file=sys.stderr, flush=True)
        return 2
    nodes: list[Node] = []
    try:
        try:
            built = factory()
        except STARTUP_ERRORS as exc:
            print(f'{prog}: cannot start: {one_line(exc)}', file=sys.stderr, flush=True)
            return 2
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        executor = SingleThreadedExecutor()
        for node in nodes:
            executor.add_node(node)
        exit_after = max(float(getattr(n, 'values', {}).get('exit_after_s', 0) or 0)
                         for n in nodes)
        if exit_after > 0:
            # a timed run (tests, demo, scripts) that does not stop 30 s after its time
            # prints every thread's stack and exits, instead of hanging its caller
            faulthandler.dump_traceback_later(exit_after + 30.0, exit=True)
        futures = [n.done for n in nodes if hasattr(n, 'done')]
        try:
            spin_until_done(executor, _any_done(futures) if futures else Future())
        finally:
            executor.shutdown(timeout_sec=0.1)
        return max(int(getattr(n, 'exit_code', 0)) for n in nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for node in nodes:
            if hasattr(node, 'shutdown'):
                node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
