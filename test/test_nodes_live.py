"""The live nodes on a real ROS graph: separate node processes, real Fast DDS on loopback,
this test session's own domain id (test/conftest.py). No mocks.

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

pytestmark = pytest.mark.ros

OBJ_NS, SLIP_NS = 'objects', 'slip'


@dataclass
class Graph:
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
        assert ok, f'{node} diagnostics never satisfied the condition: {d}'
        return d


def _rss_kb(pid: int) -> int:
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1])
    raise AssertionError('no VmRSS')


@pytest.fixture(scope='module')
def graph(domain_id, tmp_path_factory):
    from lsn_ros.nodes.probe import Probe, start_node, stop_node
    logdir = tmp_path_factory.mktemp('node_logs')
    env = rosenv.loopback_env(domain_id)
    specs = {
        'classifier': ['-p', 'grasp_mode:=topic', '-p', 'diagnostics_period_s:=0.2',
                       '-p', 'publish_every:=5',
                       '-r', f'tactile/events:={OBJ_NS}/tactile/events',
                       '-r', f'grasp_active:={OBJ_NS}/grasp_active'],
        'slip_detector': ['-p', 'diagnostics_period_s:=0.2', '-p', 'max_queue_packets:=64',
                          '-p', 'input_depth:=50', '-p', 'stride:=5',
                          '-r', f'tactile/events:={SLIP_NS}/tactile/events'],
    }
    procs, logs, files = {}, {}, []
    for name, args in specs.items():
        logs[name] = logdir / f'{name}.log'
        f = open(logs[name], 'w')
        files.append(f)
        procs[name] = start_node(name, *args, env=env, log=f)
    probe = Probe('test_nodes_probe', domain_id)
    g = Graph(probe, procs, logs, env, domain_id)
    try:
        up = probe.wait_for(lambda: all(n in probe.diagnostics for n in specs), 90.0)
        if not up:
            pytest.fail('nodes did not start: ' + ' | '.join(
                f'{n} rc={p.poll()}: {logs[n].read_text()[-1500:]}' for n, p in procs.items()))
        yield g
    finally:
        probe.close()
        codes = {n: stop_node(p) for n, p in procs.items()}
        for f in files:
            f.close()
    # clean Ctrl-C: exit code 0, no traceback
    for n, rc in codes.items():
        text = logs[n].read_text()
        assert rc == 0, f'{n} exited {rc} on SIGINT:\n{text[-2000:]}'
        assert 'Traceback' not in text, text[-2000:]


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
    for _, msg in bad:
        pub.publish(msg)
    d = graph.wait_diag('slip_detector', lambda d: all(
        int(d.get(f'invalid.{r}', 0)) > int(before.get(f'invalid.{r}', 0)) for r, _ in bad))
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
    import rclpy
    cli = probe.node.create_client(SetParameters, f'/{node}/set_parameters')
    assert cli.wait_for_service(timeout_sec=20.0)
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
    fut = cli.call_async(req)
    deadline = time.monotonic() + 20.0
    while not fut.done() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert fut.done(), 'set_parameters timed out'
    probe.node.destroy_client(cli)
    del rclpy
    return fut.result().results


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
    (res,) = _set_params(graph.probe, 'slip_detector', stride=5)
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
    for k in range(200):                              # warm up at a normal pace
        pub.publish(_packet(t, 30, rng))
        t += 1_000_000
    time.sleep(1.0)
    rss0 = _rss_kb(pid)
    before = graph.diag('slip_detector')
    msgs = [_packet(t + k * 10_000_000, 3000, rng, period_ns=10_000_000)
            for k in range(3000)]                     # 9 M events, 30 s of stream
    t += 3000 * 10_000_000
    t_send = time.perf_counter()
    for m in msgs:
        pub.publish(m)
    send_s = time.perf_counter() - t_send
    del msgs
    d = graph.wait_diag('slip_detector', lambda d: int(d['queue_depth']) == 0 and
                        int(d['packets_received']) > int(before['packets_received']) + 100,
                        timeout=60.0)
    dropped = int(d['packets_dropped_queue_full']) - int(before['packets_dropped_queue_full'])
    assert dropped > 0, f'a {send_s:.1f} s burst of 3000 x 3000 events was never dropped: {d}'
    assert int(d['queue_high_water']) <= 64, 'the queue exceeded max_queue_packets'
    rss1 = _rss_kb(pid)
    assert rss1 - rss0 < 150_000, f'RSS grew {rss1 - rss0} kB during the burst'
    # recovers: a normal stream afterwards is decided again
    n0 = len(probs)
    for k in range(300):
        pub.publish(_packet(t + k * 1_000_000, 30, rng))
        time.sleep(0.0005)
    assert probe.wait_for(lambda: len(probs) > n0 + 10, 30.0), 'no decisions after the burst'


def test_checkpoint_that_does_not_fit_the_sensor_refuses_at_startup(graph):
    """The default models serve one 39-taxel finger; a 2-finger sensor must refuse."""
    from lsn_ros import resources
    from lsn_ros.checkpoint import read_raw
    from lsn_ros.nodes.probe import node_command
    fingers = {}
    for name, node in (('objects.pt', 'classifier'), ('slip.pt', 'slip_detector')):
        L = read_raw(resources.default_model(name))['model']['kwargs']['n_locations']
        fingers[node] = 1 if L == 78 else 2
    procs = {n: subprocess.Popen(node_command(n, '-p', f'sensor_fingers:={f}'),
                                 env=graph.env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
             for n, f in fingers.items()}
    for n, p in procs.items():
        out, err = p.communicate(timeout=90)
        assert p.returncode == 2, (out, err)
        assert f'{n}: cannot start' in err and 'taxels' in err and 'does not match' in err
        assert 'Traceback' not in err
    # a window that does not fit the slip checkpoint
    p = subprocess.run(node_command('slip_detector', '-p', 'window_bins:=77'),
                       env=graph.env, capture_output=True, text=True, timeout=90)
    assert p.returncode == 2 and 'window_bins' in p.stderr and 'Traceback' not in p.stderr
    assert graph.procs['classifier'].poll() is None


def test_diagnostics_name_the_model_and_report_latency(graph):
    d = graph.wait_diag('slip_detector', lambda d: int(d['decisions']) > 0, timeout=30.0)
    assert d['model'].startswith(os.path.basename('')) and d['model'] != '?'
    assert float(d['decision_latency_p99_ms']) >= float(d['decision_latency_p50_ms']) > 0
    assert float(d['event_rate_per_s']) >= 0
