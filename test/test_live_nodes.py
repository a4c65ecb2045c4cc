"""Live graph: the live nodes on a real ROS graph: separate node processes, real Fast DDS on
loopback, this test session's own domain id (test/conftest.py). No mocks.

One classifier (grasp windows from a ``grasp_active`` topic) and one slip detector (a small
input queue) run for the whole module; replay processes feed them synthetic bags.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from lsn_ros import rosenv
from helpers.nodegraph import running_nodes  # noqa: I100 - test helper

pytestmark = pytest.mark.ros

OBJ_NS, SLIP_NS = 'objects', 'slip'


@dataclass
class Graph:
    """A running node graph: the probe node, node processes and their logs by name."""

    probe: Any
    procs: dict[str, subprocess.Popen]
    logs: dict[str, Path]
    env: dict[str, str]
    domain_id: int

    def diag(self, node: str) -> dict[str, str]:
        return self.probe.diag(node)

    def wait_diag(self, node: str, pred, timeout: float = 20.0) -> dict[str, str]:
        ok = self.probe.wait_for(lambda: bool(self.probe.diagnostics.get(node)) and
                                 pred(self.probe.diagnostics[node]), timeout)
        d = self.diag(node)
        age = time.perf_counter() - float(d.get('_t', 0))
        assert ok, (f'{node} diagnostics (received {age:.1f} s ago; node alive: '
                    f'{self.procs[node].poll() is None}) never satisfied the condition: {d}')
        return d


def _rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError('no VmRSS')


@pytest.fixture(scope='module')
def graph(domain_id, tmp_path_factory):
    from lsn_ros.nodes.probe import Probe
    logdir = tmp_path_factory.mktemp('node_logs')
    env = rosenv.loopback_env(domain_id)
    specs = {
        'classifier': ['-p', 'grasp_mode:=topic', '-p', 'diagnostics_period_s:=0.2',
                       '-p', 'publish_every:=5',
                       '-r', f'tactile/events:={OBJ_NS}/tactile/events',
                       '-r', f'grasp_active:={OBJ_NS}/grasp_active'],
        'slip_detector': ['-p', 'diagnostics_period_s:=0.2', '-p', 'max_queue_packets:=64',
                          '-p', 'input_depth:=1000', '-p', 'stride:=10',
                          '-r', f'tactile/events:={SLIP_NS}/tactile/events'],
    }
    probe = Probe('test_nodes_probe', domain_id)
    with running_nodes(specs, env, logdir, probe) as (procs, logs):
        yield Graph(probe, procs, logs, env, domain_id)


# Synthetic bags with a fixed sample seed the default models never saw. Objects: classes
# that are not "order pairs" (clearly separable); slip: 3 stable + 3 rotate windows.
OBJ_SEED, OBJ_CLASSES, SLIP_SEED = 30, ('ball', 'sponge', 'cup', 'tube'), 22


@pytest.fixture(scope='module')
def synth_bags(tmp_path_factory):
    from lsn_ros.data import synth
    d = tmp_path_factory.mktemp('synth_bags')
    spec = synth.ObjectsSpec(per_class=1)
    grasps = [g for g in synth.generate_objects(spec, OBJ_SEED) if g.label in OBJ_CLASSES]
    obj = synth.write_bag(d / 'objects', grasps, window_ns=spec.n_bins * spec.bin_ns)
    episodes = synth.generate_slip(synth.SlipSpec(per_class=1), SLIP_SEED)
    slip = synth.write_slip_bag(d / 'slip', episodes)
    return {'objects': (obj, [g.label for g in grasps]),
            'slip': (slip, [e.label for e in episodes])}


def _replay(graph, bag, ns: str, rate: float) -> int:
    from lsn_ros.nodes.probe import start_node
    log = open(graph.logs['classifier'].parent / f'replay_{ns}.log', 'w')
    p = start_node('replay', '-r', f'__node:=replay_{ns}', '-p', f'bag:={bag}',
                   '-p', f'rate:={rate}', '-p', 'wait_subscribers:=1',
                   '-p', f'wait_label_subscribers:={1 if ns == OBJ_NS else 0}',
                   '-p', f'wait_grasp_subscribers:={1 if ns == OBJ_NS else 0}',
                   '-p', 'start_delay_s:=0.5', '-p', 'linger_s:=10.0',
                   '-r', f'tactile/events:={ns}/tactile/events',
                   '-r', f'tactile/label:={ns}/tactile/label',
                   '-r', f'grasp_active:={ns}/grasp_active', env=graph.env, log=log)
    try:
        return p.wait(timeout=90)
    finally:
        log.close()


def test_replayed_bag_is_classified_right(graph, synth_bags):
    """replay (a bag, x4) -> classifier (grasp windows from replay's grasp_active): one
    final decision per grasp, the right class, running decisions during each grasp."""
    from msg_adapters.outputs import multiarray_msg_to_scores
    from std_msgs.msg import Float32MultiArray, String
    bag, truth = synth_bags['objects']
    probe = graph.probe
    final = probe.subscribe('/classifier/final_class', String)
    running = probe.subscribe('/classifier/object_class', String, depth=1000)
    scores = probe.subscribe('/classifier/class_scores', Float32MultiArray, depth=1000)
    labels = probe.subscribe(f'/{OBJ_NS}/tactile/label', String)
    assert _replay(graph, bag, OBJ_NS, rate=4.0) == 0
    assert probe.wait_for(lambda: len(final) >= len(truth), 60.0), \
        f'{len(final)} final decisions for {len(truth)} grasps: {graph.diag("classifier")}'
    assert [m.data for _, m in labels] == truth, 'replay publishes the labels'
    assert [m.data for _, m in final] == truth, graph.diag('classifier')
    # running decisions (publish_every 5 bins of a 200-bin window) and labelled scores
    # a window cut short (grasp_active False taken before the tail of its event packets,
    # which travel on another topic) publishes fewer running decisions: a real race
    d = graph.diag('classifier')
    assert len(running) >= len(truth) * (200 // 5), (len(running), {k: d.get(k) for k in (
        'decisions', 'packets_lost_before_node', 'packets_processed', 'windows',
        'finals_partial', 'finals_complete', 'late_events', 'invalid_packets')})
    vec, names = multiarray_msg_to_scores(scores[-1][1])
    assert set(truth) <= set(names) and vec.shape == (len(names),)


def _offline_alarm_changes(bag) -> list[bool]:
    """The alarm changes the node's engine (default parameters) makes on the bag."""
    from lsn_ros import engine as eng
    from lsn_ros import serving
    from lsn_ros.data.bags import iter_event_packets
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'), task='slip')
    e = eng.SlipEngine(ck.model, ck.classes, ck.binning, stride=10,
                       lag_ns=serving.default_lag_ns(ck.layout, -1.0), gap_reset_s=0.2)
    return [d.alarm for p in iter_event_packets(bag, layout=ck.layout)
            for d in e.push(p.events, p.stamp_ns) if d.changed]


def test_replayed_slip_bag_alarm_follows_the_engine_and_clears_at_gaps(graph, synth_bags):
    """replay (slip episodes 0.5 s apart) -> slip_detector: the alarm changes exactly as
    the same engine decides offline on the same bag (whatever the shipped model's
    accuracy); an alarm ON at an episode's end is turned off by the sensor-time gap
    before the next episode (quiet_reset_s), not by wall-clock silence."""
    from std_msgs.msg import Bool
    bag, _ = synth_bags['slip']
    probe = graph.probe
    alarms = probe.subscribe('/slip_detector/slip_alarm', Bool, latched=True, depth=1000)
    assert probe.wait_for(lambda: len(alarms) >= 1, 20.0)
    before = graph.diag('slip_detector')
    expected = _offline_alarm_changes(bag)
    assert _replay(graph, bag, SLIP_NS, rate=0.25) == 0  # headroom: 1 ms bins, queue 64
    d = graph.wait_diag('slip_detector', lambda d: int(d['queue_depth']) == 0 and
                        int(d['packets_processed']) > int(before['packets_processed']))
    assert d['packets_dropped_queue_full'] == before['packets_dropped_queue_full'], \
        'packets dropped: live decisions cannot match the offline run'
    time.sleep(0.5)
    with probe.lock:
        states = [m.data for _, m in alarms]
    changes = [b for a, b in zip(states, states[1:]) if a != b]
    assert states[0] is False and changes == expected, (changes, expected)


def _packet(t_ns: int, n: int, rng, n_taxels: int = 39, period_ns: int = 1_000_000):
    from lsn_ros.nodes.probe import events_msg
    from msg_adapters.events import make_events
    t = t_ns + np.sort(rng.integers(0, period_ns, n))
    return events_msg(make_events(t, rng.integers(0, n_taxels, n), rng.integers(0, 2, n)),
                      t_ns, frame_id='tactile')


def test_malformed_packets_are_counted_by_reason_and_node_keeps_serving(graph):
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32
    probe = graph.probe
    pub = probe.publisher(f'{SLIP_NS}/tactile/events', PointCloud2)
    probs = probe.subscribe('/slip_detector/slip_probability', Float32)
    assert probe.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
    rng = np.random.default_rng(0)
    t = 50 * 10**9
    before = graph.diag('slip_detector')
    bad = []
    m = _packet(t, 20, rng)
    m.data = bytes(m.data)[:-3]                      # data shorter than width * point_step
    bad.append(('size_mismatch', m))
    m = _packet(t, 20, rng)
    m.fields = [f for f in m.fields if f.name != 'polarity']
    bad.append(('missing_field', m))
    m = _packet(t, 20, rng, n_taxels=500)            # taxels beyond the 39 of the sensor
    bad.append(('taxel_out_of_range', m))
    m = _packet(t, 20, rng)
    raw = np.frombuffer(bytes(m.data), np.uint8).copy().view(
        np.dtype({'names': ['t'], 'formats': ['<u4'], 'offsets': [0], 'itemsize': 8}))
    raw['t'] = raw['t'][::-1].copy()                 # times going backwards
    m.data = raw.view(np.uint8).tobytes()
    bad.append(('non_monotonic', m))

    def counted(d):
        return all(int(d.get(f'invalid.{r}', 0)) > int(before.get(f'invalid.{r}', 0))
                   for r, _ in bad)

    # Best-effort input: a reader that has not matched this new writer yet drops its
    # samples, so the batch is sent again until the node's counters show it.
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        for _, msg in bad:
            pub.publish(msg)
        if probe.wait_for(lambda: counted(probe.diagnostics.get('slip_detector', {})), 1.5):
            break
    d = graph.wait_diag('slip_detector', counted)
    assert d['_message'] != 'ok' and d['_level'] == '1', 'WARN once packets were invalid'
    # ... and it keeps serving: good packets after the bad ones produce decisions
    n0 = len(probs)
    for k in range(300):
        pub.publish(_packet(t + k * 1_000_000, 30, rng))
        time.sleep(0.0005)
    assert probe.wait_for(lambda: len(probs) > n0 + 10, 30.0), 'no decisions after bad input'
    assert graph.procs['slip_detector'].poll() is None


def _set_params(probe, node: str, **values):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    req = SetParameters.Request()
    for name, v in values.items():
        pv = ParameterValue()
        if isinstance(v, bool):
            pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, v
        elif isinstance(v, int):
            pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, v
        elif isinstance(v, float):
            pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, v
        else:
            pv.type, pv.string_value = ParameterType.PARAMETER_STRING, v
        req.parameters.append(Parameter(name=name, value=pv))
    return probe.call(SetParameters, f'/{node}/set_parameters', req).results


@pytest.mark.parametrize('values, why', [
    ({'on_threshold': 0.3}, 'off_threshold <= on_threshold'),   # cross-field check
    ({'stride': 0}, ''),                                          # outside the range
    ({'debounce': 'two'}, ''),                                    # wrong type
    ({'checkpoint': '/tmp/other.pt'}, ''),                        # read-only
])
def test_parameter_updates_are_validated(graph, values, why):
    (res,) = _set_params(graph.probe, 'slip_detector', **values)
    assert not res.successful
    assert why in res.reason


def test_valid_parameter_update_takes_effect(graph):
    (res,) = _set_params(graph.probe, 'slip_detector', stride=7)
    assert res.successful, res.reason
    graph.wait_diag('slip_detector', lambda d: d.get('stride') == '7')
    (res,) = _set_params(graph.probe, 'slip_detector', stride=10)
    assert res.successful


def test_burst_far_above_capacity_keeps_memory_bounded_and_recovers(graph):
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32
    probe = graph.probe
    pub = probe.publisher(f'{SLIP_NS}/tactile/events', PointCloud2, depth=5000)
    probs = probe.subscribe('/slip_detector/slip_probability', Float32)
    assert probe.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
    pid = graph.procs['slip_detector'].pid
    rng = np.random.default_rng(1)
    t = 100 * 10**9
    start = int(graph.diag('slip_detector')['packets_received'])
    for k in range(200):                              # warm up at a normal pace
        pub.publish(_packet(t, 30, rng))
        t += 1_000_000
    graph.wait_diag('slip_detector', lambda d: int(d['packets_received']) >= start + 150 and
                    int(d['queue_depth']) == 0, timeout=30.0)
    rss0 = _rss_kb(pid)
    before = graph.diag('slip_detector')
    msgs = [_packet(t + k * 10_000_000, 2000, rng, period_ns=10_000_000)
            for k in range(2000)]                     # 4 M events, 20 s of stream
    t += 2000 * 10_000_000
    t_send = time.perf_counter()
    for m in msgs:
        pub.publish(m)
    send_s = time.perf_counter() - t_send
    del msgs
    d = graph.wait_diag('slip_detector', lambda d: int(d['queue_depth']) == 0 and
                        int(d['packets_received']) > int(before['packets_received']) + 100,
                        timeout=60.0)
    dropped = int(d['packets_dropped_queue_full']) - int(before['packets_dropped_queue_full'])
    assert dropped > 0, f'a {send_s:.1f} s burst of 2000 x 2000 events was never dropped: {d}'
    assert int(d['queue_high_water']) <= 64, 'the queue exceeded max_queue_packets'
    rss1 = _rss_kb(pid)
    assert rss1 - rss0 < 150_000, f'RSS grew {rss1 - rss0} kB during the burst'
    # recovers: a normal stream afterwards is decided again
    n0 = len(probs)
    for k in range(300):
        pub.publish(_packet(t + k * 1_000_000, 30, rng))
        time.sleep(0.0005)
    assert probe.wait_for(lambda: len(probs) > n0 + 10, 30.0), 'no decisions after the burst'


def test_diagnostics_name_the_model_and_report_latency(graph):
    d = graph.wait_diag('slip_detector', lambda d: int(d['decisions']) > 0, timeout=30.0)
    assert d['model'].startswith(os.path.basename('')) and d['model'] != '?'
    assert float(d['decision_latency_p99_ms']) >= float(d['decision_latency_p50_ms']) > 0
    assert float(d['event_rate_per_s']) >= 0
