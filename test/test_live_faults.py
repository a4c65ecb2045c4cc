"""Live graph: the live input path under faults, on a real graph: node processes over Fast DDS
on loopback (this session's own domain), fed by this test process.

Three node processes run for the module:

* ``classifier`` and ``slip_detector`` with the default input QoS (BEST_EFFORT, depth
  1000): a BEST_EFFORT (REP 2003 sensor-data) and a RELIABLE publisher both deliver;
  faulty packets (far-future stamp, a clock jump back, an overflowing FLOAT64 offset, an
  unknown frame id) are counted under their reason and the slip decisions on the valid data
  equal those of a clean run of the same data through the same engine in this process;
* ``slip_tuned``: a slip detector whose input QoS comes from a params file
  (``qos_overrides``: RELIABLE, depth 200): a BEST_EFFORT publisher is refused and counted
  (``qos_incompatible``, WARN).

A flood beyond the default input's depth and queue loses nothing without a counter.

Each scenario's stream starts 0.5 s of sensor time after the previous one ended, so the
slip engine starts a fresh stream for it (its quiet gap is 0.2 s), exactly like a clean run.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from lsn_ros import rosenv
from helpers.nodegraph import running_nodes, spinning, wait_until  # noqa: I100 - test helper

pytestmark = pytest.mark.ros

MS = 1_000_000
S = 1_000_000_000
SLIP, TUNED, OBJ = 'slip', 'tuned', 'objects'


@dataclass
class Graph:
    """A running node graph: the probe node, node processes and their logs by name."""

    probe: Any
    procs: dict[str, subprocess.Popen]
    logs: dict[str, Path]
    diag_rows: list
    t_next: int = 1_700_000_000 * S

    def diag(self, node: str) -> dict[str, str]:
        return self.probe.diag(node)

    def wait_diag(self, node: str, pred, timeout: float = 30.0) -> dict[str, str]:
        ok = self.probe.wait_for(lambda: bool(self.probe.diagnostics.get(node)) and
                                 pred(self.probe.diagnostics[node]), timeout)
        d = self.diag(node)
        assert ok, (f'{node} (alive: {self.procs[node].poll() is None}) diagnostics never '
                    f'satisfied the condition: {d}')
        return d


@pytest.fixture(scope='module')
def graph(domain_id, tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray

    from lsn_ros.nodes.probe import Probe
    logdir = tmp_path_factory.mktemp('fault_logs')
    params = logdir / 'slip_tuned.yaml'
    params.write_text(
        '/**:\n'
        '  ros__parameters:\n'
        '    max_queue_packets: 50\n'
        '    on_threshold: 0.999\n'
        '    off_threshold: 0.0\n'
        '    debounce: 1000\n'
        '    diagnostics_period_s: 0.2\n'
        '    qos_overrides:\n'
        f'      /{TUNED}/tactile/events:\n'
        '        subscription:\n'
        '          reliability: reliable\n'
        '          depth: 200\n')
    env = rosenv.loopback_env(domain_id)
    specs = {
        'classifier': ['-p', 'grasp_mode:=topic', '-p', 'diagnostics_period_s:=0.2',
                       '-r', f'tactile/events:={OBJ}/tactile/events',
                       '-r', f'grasp_active:={OBJ}/grasp_active'],
        # an alarm out of reach (1000 votes at p >= 0.999): a stream's decisions are
        # exactly its probabilities (no alarm-off decision when the next stream starts)
        'slip_detector': ['-p', 'diagnostics_period_s:=0.2', '-p', 'on_threshold:=0.999',
                          '-p', 'off_threshold:=0.0', '-p', 'debounce:=1000',
                          '-r', f'tactile/events:={SLIP}/tactile/events'],
        'slip_tuned': ['--params-file', str(params), '-r', '__node:=slip_tuned',
                       '-r', f'tactile/events:={TUNED}/tactile/events'],
    }
    probe = Probe('test_faults_probe', domain_id)
    rows = probe.subscribe('/diagnostics', DiagnosticArray, depth=1000)
    with running_nodes(specs, env, logdir, probe, 120.0,
                       executables={'slip_tuned': 'slip_detector'}) as (procs, logs):
        yield Graph(probe, procs, logs, rows)


@pytest.fixture(scope='module')
def slip_ck():
    from lsn_ros import serving
    return serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'))


# --------------------------------------------------------------------------- helpers
def _events(t0: int, k: int, n_taxels: int, seed: int):
    rng = np.random.default_rng([seed, k])
    n = int(rng.integers(20, 100))
    from msg_adapters.events import make_events
    return make_events(np.sort(t0 + k * MS + rng.integers(0, MS, n)),
                       rng.integers(0, n_taxels, n), rng.integers(0, 2, n))


def _stream(t0: int, n: int, n_taxels: int, seed: int, frame_id: str = 'tactile',
            time_encoding: str = 'uint32_ns') -> list:
    """``n`` 1 ms rclpy PointCloud2 packets from ``t0`` (global taxels, frame 'tactile')."""
    from msg_adapters.pointcloud import events_to_pointcloud2
    from msg_adapters.types import rclpy_types
    types = rclpy_types()
    return [events_to_pointcloud2(_events(t0, k, n_taxels, seed), types, frame_id=frame_id,
                                  stamp_ns=t0 + k * MS, time_encoding=time_encoding)
            for k in range(n)]


def _reference(ck, msgs) -> list[float]:
    """Slip probabilities of a clean run: the same engine, in this process."""
    from lsn_ros import engine as eng
    from lsn_ros import serving
    from msg_adapters.pointcloud import pointcloud2_to_events
    engine = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=10,
                            lag_ns=serving.default_lag_ns(ck.layout, -1.0))
    out = []
    for m in msgs:
        ev = pointcloud2_to_events(m, n_taxels=int(ck.layout.n_locations))
        stamp = m.header.stamp.sec * S + m.header.stamp.nanosec
        out += [float(np.float32(d.probability)) for d in engine.push(ev, stamp)]
    return out


def _publish(pub, msgs, pause_s: float = 0.0007) -> None:
    for m in msgs:
        pub.publish(m)
        time.sleep(pause_s)


def _best_effort_publisher(probe, topic: str):
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    return probe.node.create_publisher(PointCloud2, topic, qos_profile_sensor_data)


def _level(st) -> int:
    return st.level if isinstance(st.level, int) else int.from_bytes(st.level, 'little')


def _n(d: dict[str, str], key: str) -> int:
    return int(d.get(key, 0))


class SlipRun:
    """Publish one scenario to the default slip detector and collect its decisions."""

    def __init__(self, graph, ck, pub):
        from std_msgs.msg import Float32
        self.g, self.ck, self.pub = graph, ck, pub
        self.n_taxels = int(ck.layout.n_locations)
        if not hasattr(graph, 'slip_probs'):
            graph.slip_probs = graph.probe.subscribe('/slip_detector/slip_probability',
                                                     Float32, depth=5000)
        self.probs = graph.slip_probs

    def stream(self, n: int, seed: int, **kw) -> list:
        msgs = _stream(self.g.t_next, n, self.n_taxels, seed, **kw)
        self.g.t_next += n * MS + S // 2
        return msgs

    def run(self, sent: list, expected: list[float], timeout: float = 60.0,
            pub: Any = None) -> list[float]:
        n0 = len(self.probs)
        _publish(pub or self.pub, sent)
        ok = self.g.probe.wait_for(lambda: len(self.probs) >= n0 + len(expected), timeout)
        time.sleep(0.3)  # nothing more may come
        with self.g.probe.lock:
            got = [float(m.data) for _, m in self.probs[n0:]]
        assert ok, (f'{len(got)} of {len(expected)} decisions: '
                    f'{self.g.diag("slip_detector")}')
        return got


@pytest.fixture(scope='module')
def slip(graph, slip_ck):
    from sensor_msgs.msg import PointCloud2
    pub = graph.probe.publisher(f'{SLIP}/tactile/events', PointCloud2)
    assert graph.probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0)
    return SlipRun(graph, slip_ck, pub)


# --------------------------------------------------------------------------- QoS
def test_best_effort_and_reliable_publishers_both_deliver_to_each_node(graph, slip):
    """The default input (BEST_EFFORT) takes a REP 2003 sensor-data publisher and a
    RELIABLE one: every packet arrives (exact counts) and the slip decisions equal a
    clean run's."""
    from sensor_msgs.msg import PointCloud2
    probe = graph.probe
    # classifier: exact packet counts from each publisher
    rel = probe.publisher(f'{OBJ}/tactile/events', PointCloud2)
    be = _best_effort_publisher(probe, f'{OBJ}/tactile/events')
    for pub in (rel, be):
        assert probe.wait_for(lambda: pub.get_subscription_count() >= 1, 30.0)
    base = graph.t_next
    for i, pub in enumerate((rel, be)):
        before = _n(graph.diag('classifier'), 'packets_processed')
        msgs = _stream(base + i * (40 * MS + S // 2), 40, 39, seed=i)
        _publish(pub, msgs, 0.002)
        graph.wait_diag('classifier', lambda d: _n(d, 'packets_processed') == before + 40)
    d = graph.diag('classifier')
    assert d['input_qos'] == 'BEST_EFFORT KEEP_LAST 1000'
    assert _n(d, 'invalid_packets') == 0 and _n(d, 'packets_lost_before_node') == 0
    # slip detector: decisions through each publisher equal the clean run
    be_slip = _best_effort_publisher(probe, f'{SLIP}/tactile/events')
    assert probe.wait_for(lambda: be_slip.get_subscription_count() >= 1, 30.0)
    for pub in (slip.pub, be_slip):
        msgs = slip.stream(300, seed=11)
        ref = _reference(slip.ck, msgs)
        assert len(ref) >= 20
        assert slip.run(msgs, ref, pub=pub) == ref
    d = graph.diag('slip_detector')
    assert _n(d, 'qos_incompatible') == 0 and _n(d, 'packets_lost_before_node') == 0


def test_qos_overrides_from_a_params_file_take_effect_and_mismatches_are_counted(graph):
    """slip_tuned's input is RELIABLE depth 200 by qos_overrides in its params file: a
    BEST_EFFORT publisher cannot connect; the node says so (qos_incompatible, WARN)."""
    probe = graph.probe
    d = graph.wait_diag('slip_tuned', lambda d: 'input_qos' in d)
    assert d['input_qos'] == 'RELIABLE KEEP_LAST 200'
    be = _best_effort_publisher(probe, f'{TUNED}/tactile/events')
    d = graph.wait_diag('slip_tuned', lambda d: _n(d, 'qos_incompatible') >= 1)
    assert be.get_subscription_count() == 0

    def warned():   # the rows come on their own subscription: wait for them too
        with probe.lock:
            return [st for _, arr in graph.diag_rows for st in arr.status
                    if st.name.startswith('slip_tuned') and
                    any(kv.key == 'qos_incompatible' and kv.value != '0' for kv in st.values)
                    and _level(st) == 1]
    assert wait_until(warned, 10.0), 'no WARN status when the incompatible publisher appeared'
    _publish(be, _stream(graph.t_next, 20, 39, seed=3))
    time.sleep(0.5)
    assert _n(graph.diag('slip_tuned'), 'packets_processed') == 0, 'nothing came through'


# --------------------------------------------------------------------------- faults
def test_one_far_future_packet_is_a_bad_stamp_and_changes_no_decision(graph, slip):
    msgs = slip.stream(400, seed=21)
    ref = _reference(slip.ck, msgs)
    far = _stream(msgs[200].header.stamp.sec * S + 3600 * S, 1, slip.n_taxels, seed=22)
    before = graph.diag('slip_detector')
    got = slip.run(msgs[:200] + far + msgs[200:], ref)
    assert got == ref
    graph.wait_diag('slip_detector', lambda d: _n(d, 'invalid.bad_stamp') ==
                    _n(before, 'invalid.bad_stamp') + 1)


def test_an_overflowing_float_offset_is_bad_time_and_changes_no_decision(graph, slip):
    msgs = slip.stream(300, seed=31, time_encoding='float64_s')
    ref = _reference(slip.ck, msgs)
    bad = _stream(graph.t_next - S, 1, slip.n_taxels, seed=32, time_encoding='float64_s')[0]
    raw = np.frombuffer(bytes(bad.data), np.uint8).copy()
    raw.view(np.dtype({'names': ['t'], 'formats': ['<f8'], 'offsets': [0],
                       'itemsize': 16}))['t'][-1] = 1e10
    bad.data = raw.tobytes()
    before = graph.diag('slip_detector')
    assert slip.run(msgs[:150] + [bad] + msgs[150:], ref) == ref
    graph.wait_diag('slip_detector', lambda d: _n(d, 'invalid.bad_time') ==
                    _n(before, 'invalid.bad_time') + 1)


def test_unknown_frame_ids_are_counted_and_change_no_decision(graph, slip):
    assert int(slip.ck.layout.fingers) == 2, 'the default slip model is a two-finger one'
    msgs = slip.stream(300, seed=41)
    ref = _reference(slip.ck, msgs)
    typo = _stream(graph.t_next - S, 2, 39, seed=42, frame_id='finger_1')  # not finger1
    tf = _stream(graph.t_next - S, 1, 39, seed=43, frame_id='left_fingertip_link')
    before = graph.diag('slip_detector')
    assert slip.run(msgs[:100] + typo + msgs[100:200] + tf + msgs[200:], ref) == ref
    graph.wait_diag('slip_detector', lambda d: _n(d, 'invalid.unknown_frame') ==
                    _n(before, 'invalid.unknown_frame') + 3)


def test_a_clock_jump_back_re_anchors_and_the_detector_keeps_deciding(graph, slip):
    """The sensor clock jumps back 10 s mid-stream while the data go on: after a few
    confirming packets the stream continues on the new clock and every decision equals
    the one of the same data without the jump; the jump is counted."""
    clean = slip.stream(500, seed=51)
    ref = _reference(slip.ck, clean)
    t0 = clean[0].header.stamp.sec * S + clean[0].header.stamp.nanosec
    jumped = clean[:250] + _stream(t0 - 10 * S, 500, slip.n_taxels, seed=51)[250:]
    before = graph.diag('slip_detector')
    assert slip.run(jumped, ref) == ref
    d = graph.wait_diag('slip_detector', lambda d: _n(d, 'clock_jumps') ==
                        _n(before, 'clock_jumps') + 1)
    assert _n(d, 'invalid.bad_stamp') == _n(before, 'invalid.bad_stamp'), 'none lost'
    assert float(d['last_clock_jump_s']) == pytest.approx(-10.0, abs=0.01)
    graph.t_next = t0 - 10 * S + 500 * MS + S // 2   # the stream now lives on the new clock
    assert 'sensor clock jumped' in graph.logs['slip_detector'].read_text()


def test_a_flood_beyond_depth_and_queue_loses_nothing_without_a_counter(graph, slip):
    """10000 packets as fast as the publisher can, into the default input (BEST_EFFORT,
    depth 1000, queue 2000): every packet sent is processed, dropped by the queue, or
    counted lost before the node, exactly; the gaps they leave in the stream time are no
    clock jump; then a clean stream decides like a clean run.
    (A RELIABLE reader can instead hold the flood's tail in DDS for a long time, neither
    delivered nor provably lost: the default BEST_EFFORT input never does.)"""
    before = graph.diag('slip_detector')
    keys = ('packets_processed', 'packets_dropped_queue_full', 'packets_lost_before_node',
            'packets_received')
    flood = slip.stream(10000, seed=61)
    tail = slip.stream(20, seed=62)          # shows a loss at the flood's very end
    for m in flood:
        slip.pub.publish(m)
    _publish(slip.pub, tail, 0.005)
    sent = len(flood) + len(tail)

    def delta(d):
        return {k: _n(d, k) - _n(before, k) for k in keys}

    def settled(d):
        x = delta(d)
        return (x['packets_processed'] + x['packets_dropped_queue_full'] +
                x['packets_lost_before_node'] == sent and _n(d, 'queue_depth') == 0)
    d = graph.wait_diag('slip_detector', settled, timeout=90.0)
    x = delta(d)
    assert x['packets_dropped_queue_full'] + x['packets_lost_before_node'] > 0, x
    assert x['packets_received'] == sent - x['packets_lost_before_node'], x
    # packets lost on the way (DDS, the full queue) are skipped by sequence number, not a
    # jump of the sensor clock: none is taken for one, none refused as a bad stamp
    assert _n(d, 'clock_jumps') == _n(before, 'clock_jumps'), x
    assert _n(d, 'invalid_packets') == _n(before, 'invalid_packets'), (
        'invalid during the flood: ' + str({k: (before.get(k, '0'), v) for k, v in d.items()
                                            if k.startswith(('invalid', 'clock_jump'))}))
    # the valid data after the flood decide exactly like a clean run
    time.sleep(0.5)
    msgs = slip.stream(300, seed=63)
    ref = _reference(slip.ck, msgs)
    lost0 = _n(graph.diag('slip_detector'), 'packets_lost_before_node')
    assert slip.run(msgs, ref) == ref
    assert _n(graph.diag('slip_detector'), 'packets_lost_before_node') == lost0


# --------------------------------------------------------------------------- fast path
def test_inline_fast_path_and_queued_path_decide_the_same(rclpy_context, slip_ck):
    """Two slip detectors in this process, one deciding in its subscription callback
    (inline_decisions, the default), one through the queue and worker thread: the same
    packets over DDS give the same decisions, equal to a clean run's; the stage timings
    appear in /diagnostics' keys."""
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32

    from lsn_ros.nodes.common import output_qos
    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    nodes = {ns: SlipDetectorNode(context=rclpy_context, namespace=ns, parameter_overrides=[
        Parameter('inline_decisions', value=inline), Parameter('on_threshold', value=0.999),
        Parameter('inline_max_behind_s', value=10.0),  # inline even on a loaded machine
        Parameter('off_threshold', value=0.0), Parameter('debounce', value=1000)])
        for ns, inline in (('inline_a', True), ('queued_b', False))}
    driver = rclpy.create_node('fast_path_driver', context=rclpy_context)
    got = {ns: [] for ns in nodes}
    pubs = {}
    for ns in nodes:
        driver.create_subscription(Float32, f'/{ns}/slip_detector/slip_probability',
                                   lambda m, ns=ns: got[ns].append(float(m.data)),
                                   output_qos(1000))
        pubs[ns] = driver.create_publisher(PointCloud2, f'/{ns}/tactile/events',
                                           output_qos(1000))
    with spinning(rclpy_context, *nodes.values(), driver, threads=3):
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not all(
                p.get_subscription_count() >= 1 for p in pubs.values()):
            time.sleep(0.05)
        msgs = _stream(1_800_000_000 * S, 400, int(slip_ck.layout.n_locations), seed=71)
        ref = _reference(slip_ck, msgs)
        for m in msgs:
            for p in pubs.values():
                p.publish(m)
            time.sleep(0.001)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and min(len(v) for v in got.values()) < len(ref):
            time.sleep(0.05)
        time.sleep(0.2)
        assert got['inline_a'] == ref and got['queued_b'] == ref
        a, b = nodes['inline_a'], nodes['queued_b']
        assert a.inline_packets > 0 and b.inline_packets == 0
        assert a.packets == b.packets == len(msgs)
        keys = dict(a.input_diagnostic_values())
        for stage in ('dds', 'executor', 'queue', 'decode', 'guard', 'engine', 'publish'):
            assert float(keys[f'stage.{stage}_p99_ms']) >= 0.0, stage
        assert float(keys['stage.engine_p50_ms']) > 0.0


def test_a_queued_batch_with_empty_packets_closes_the_same_bins(rclpy_context, slip_ck):
    """Empty packets carry stream time (their stamp closes bins). When the worker takes a
    backlog as one batch, each empty packet still advances the stream, so the batch
    gives as many decisions as the same packets one by one (the inline path) and a clean
    run: a batch that passed only its first packet's stamp closed fewer bins."""
    from rclpy.parameter import Parameter

    from lsn_ros.nodes.common import RawPacket
    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    from msg_adapters.pointcloud import events_to_pointcloud2
    from msg_adapters.types import rclpy_types
    msgs = _stream(1_900_000_000 * S, 120, int(slip_ck.layout.n_locations), seed=5)
    t_end = 1_900_000_000 * S + 120 * MS
    empty = _events(t_end, 0, 1, 0)[:0]
    msgs += [events_to_pointcloud2(empty, rclpy_types(), frame_id='tactile',
                                   stamp_ns=t_end + k * MS) for k in range(1, 61)]
    ref = _reference(slip_ck, msgs)
    counts = []
    for ns, batch in (('one_by_one', 1), ('batched', len(msgs))):
        node = SlipDetectorNode(context=rclpy_context, namespace=ns, parameter_overrides=[
            Parameter('inline_decisions', value=False),
            Parameter('operating_point', value='parameters')])   # as _reference decides
        try:
            t = time.perf_counter()
            for i in range(0, len(msgs), batch):
                node._process_packets([RawPacket(t, m, None) for m in msgs[i:i + batch]])
            counts.append(node.decisions)
        finally:
            node.shutdown()
            node.destroy_node()
    assert counts == [len(ref), len(ref)], (counts, len(ref))
    # the trailing empty packets closed bins of their own
    assert len(ref) > len(_reference(slip_ck, msgs[:120]))


def test_a_release_that_overtook_its_grasp_packets_waits_for_them(rclpy_context):
    """grasp_active travels on its own topic, so under load a release can be taken
    before the last event packets of its grasp. In topic mode a grasp_active message
    takes effect in PUBLISH order (DDS source timestamps): the window still gets every
    packet published before the release, as if nothing had overtaken; with
    ``grasp_sync_s:=0`` (act on receipt) the same order cuts the window short."""
    from rclpy.parameter import Parameter

    from lsn_ros import serving
    from lsn_ros.nodes.classifier import ClassifierNode
    from lsn_ros.nodes.common import _PACKET, QueueItem
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'objects'))
    n_loc = int(ck.layout.n_locations)
    msgs = _stream(1_950_000_000 * S, 200, n_loc, seed=13)  # 200 ms of 1 ms packets
    later = _stream(1_950_000_000 * S + 300 * MS, 1, n_loc, seed=14)[0]
    finals = {}
    for sync in (0.2, 0.0):
        node = ClassifierNode(context=rclpy_context, namespace=f'sync_{int(sync * 10)}',
                              parameter_overrides=[
                                  Parameter('grasp_mode', value='topic'),
                                  Parameter('grasp_sync_s', value=sync)])
        got = []
        publish = node._publish
        node._publish = lambda decs, t_rx, got=got, publish=publish: (
            got.extend(d for d in decs if d.final), publish(decs, t_rx))
        try:
            src = 10**18  # DDS source timestamps: press, 200 packets, release
            node.enqueue_control(('grasp', True), src)
            t = time.perf_counter()
            for k, m in enumerate(msgs[:100]):
                node._queue.put(QueueItem(_PACKET, t, m, src + 1 + k, None))
            node.enqueue_control(('grasp', False), src + 500)  # overtook 100 packets
            for k, m in enumerate(msgs[100:], start=100):
                node._queue.put(QueueItem(_PACKET, t, m, src + 1 + k, None))
            # published after the release: it lets the release act, and is not in the window
            node._queue.put(QueueItem(_PACKET, t, later, src + 600, None))
            node._kick.set()
            deadline = time.monotonic() + 20
            while not got and time.monotonic() < deadline:
                time.sleep(0.02)
            assert len(got) == 1, got
            finals[sync] = got[0].n_bins
        finally:
            node.shutdown()
            node.destroy_node()
    bin_ms = ck.binning.bin_duration_s * 1e3
    assert finals[0.2] == int(np.ceil(200 / bin_ms)), finals  # every packet's bins
    assert finals[0.0] < finals[0.2], finals


# --------------------------------------------------------------------------- recovery
def _settled(graph, before: dict[str, str], sent: int, timeout: float = 90.0):
    """Wait until every packet sent since ``before`` is processed, dropped by the queue
    or counted lost before the node; return the diagnostics then."""
    keys = ('packets_processed', 'packets_dropped_queue_full', 'packets_lost_before_node')
    return graph.wait_diag('slip_detector', lambda d: sum(
        _n(d, k) - _n(before, k) for k in keys) == sent and _n(d, 'queue_depth') == 0,
        timeout=timeout)


def _big_packet(t0: int, n_events: int):
    """One valid packet of ``n_events`` events spread over 1 ms (global taxels)."""
    from msg_adapters.events import make_events
    from msg_adapters.pointcloud import events_to_pointcloud2
    from msg_adapters.types import rclpy_types
    k = np.arange(n_events)
    ev = make_events(t0 + k * MS // n_events, k % 78, k % 2)
    return events_to_pointcloud2(ev, rclpy_types(), frame_id='tactile', stamp_ns=t0)


def test_a_stream_after_silence_starts_clean_after_a_jump_a_flood_or_a_huge_packet(
        graph, slip):
    """A confirmed clock jump, a flood beyond depth and queue, and one valid packet of
    1 M events (8 MiB) each leave the node in some state; after a silence longer than
    quiet_reset_s (0.2 s) the same stream - its stamps behind everything sent before -
    decides every time exactly as on a fresh node. The huge packet is counted: refused
    as oversized (max_packet_bytes 4 MiB) when DDS delivers it, else lost before the
    node (Fast DDS's default transports here do not deliver it to another process)."""
    t_same = 1_600_000_000 * S          # behind every stream this module sends
    same = _stream(t_same, 300, slip.n_taxels, seed=81)
    ref = _reference(slip.ck, same)
    assert len(ref) >= 20
    for fault in ('clock_jump', 'flood', 'oversized'):
        before = graph.diag('slip_detector')
        if fault == 'clock_jump':
            clean = slip.stream(300, seed=82)
            t0 = clean[0].header.stamp.sec * S + clean[0].header.stamp.nanosec
            sent = clean[:150] + _stream(t0 + 50 * S, 300, slip.n_taxels, seed=82)[150:]
            _publish(slip.pub, sent)
            graph.t_next = t0 + 50 * S + 300 * MS + S // 2
        elif fault == 'flood':
            flood = slip.stream(3000, seed=83)
            tail = slip.stream(20, seed=84)      # shows a loss at the flood's very end
            for m in flood:
                slip.pub.publish(m)
            _publish(slip.pub, tail, 0.005)
            sent = flood + tail
        else:   # a valid packet after it shows it lost when DDS never delivers it
            sent = [_big_packet(graph.t_next, 1_000_000)] + slip.stream(1, seed=85)
            for m in sent:
                slip.pub.publish(m)
                time.sleep(0.05)
        d = _settled(graph, before, len(sent))
        if fault == 'clock_jump':
            assert _n(d, 'clock_jumps') == _n(before, 'clock_jumps') + 1, d
        if fault == 'oversized':
            # refused unread by the node (above max_packet_bytes), or lost in DDS (over
            # the transport's limits) and counted at the next packet: never silent
            refused = _n(d, 'invalid.oversized') - _n(before, 'invalid.oversized')
            lost = _n(d, 'packets_lost_before_node') - _n(before, 'packets_lost_before_node')
            assert (refused, lost) in ((1, 0), (0, 1)), d
            assert _n(d, 'packets_received') - _n(before, 'packets_received') == 2 - lost
        time.sleep(1.5)                  # silence > quiet_reset_s, with room for load
        assert slip.run(same, ref) == ref, fault
