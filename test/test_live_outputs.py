"""Live graph: the nodes' OUTPUT side on a real ROS graph (separate node processes, Fast DDS on
loopback, this session's domain): stamped decisions, the latched alarm, health in
/diagnostics, and start-up refusals. No mocks.

Reference decisions come from the same engine run offline on the same bag
(``lsn_ros.engine.SlipEngine`` over ``lsn_ros.data.bags.iter_event_packets``): the live
graph must stamp exactly the bins the offline run decides on.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
import subprocess
import time
from typing import Any

import numpy as np
import pytest

from lsn_ros import rosenv
from helpers.nodegraph import running_nodes  # noqa: I100 - test helper

pytestmark = pytest.mark.ros

NS = '/h2out'
STALE_S = 0.5
SLIP_SEED = 22
# The sensor dies 15 ms after the end of the bin whose decision turned the alarm on: the
# onset decision needs the stream 10 ms (lag, 2 fingers) past that bin, the next decision
# (stride 10 bins of 1 ms) 20 ms, so the stream ends with the alarm ON whatever the model.
CUT_AFTER_ONSET_NS = 15_000_000


# --------------------------------------------------------------------------- offline
def _slip_engine(policy: tuple[float, float, int]):
    from lsn_ros import engine as eng
    from lsn_ros import serving
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'), task='slip')
    e = eng.SlipEngine(ck.model, ck.classes, ck.binning, stride=10, decision='stream',
                       lag_ns=serving.default_lag_ns(ck.layout, -1.0), gap_reset_s=0.2,
                       policy=eng.SlipPolicy(*policy))
    return e, ck.layout


def _offline_slip(bag: Path, policy: tuple[float, float, int]) -> dict[str, Any]:
    """Every decision of the node's engine (the node's parameters) on the bag's packets."""
    from lsn_ros.data.bags import iter_event_packets
    engine, layout = _slip_engine(policy)
    decisions, packets = [], []
    for p in iter_event_packets(bag, layout=layout):
        packets.append(p)
        decisions += engine.push(p.events, p.stamp_ns)
    return {'decisions': decisions, 'packets': packets,
            'onsets': [d.t_ns for d in decisions if d.changed and d.alarm],
            'alarm_at_end': engine.policy.alarm}


@pytest.fixture(scope='module')
def slip_bag(tmp_path_factory):
    """Synthetic slip episodes, cut 15 ms after the first alarm onset: the sensor stops
    mid-slip. The alarm policy is chosen from the shipped model's own probabilities on
    these episodes (on_threshold just under their maximum, debounce 1, off_threshold 0),
    so the test needs an onset from whatever model is shipped, not a given accuracy.
    Returns the bag, the policy and the offline decisions on the cut bag."""
    from lsn_ros.data import synth
    d = tmp_path_factory.mktemp('outputs_bags')
    episodes = synth.generate_slip(synth.SlipSpec(per_class=2), SLIP_SEED)
    full_bag = synth.write_slip_bag(d / 'full', episodes)
    probs = [x.probability for x in _offline_slip(full_bag, (0.6, 0.4, 2))['decisions']]
    assert probs, 'no decision at all on the episodes'
    policy = (max(probs) * 0.999, 0.0, 1)
    full = _offline_slip(full_bag, policy)
    t_on = full['onsets'][0]
    recs = synth.episode_records(episodes)
    i = next(i for i, r in enumerate(recs) if t_on <= r['end_ns'] + 10**8)
    cut = t_on + CUT_AFTER_ONSET_NS - recs[i]['start_ns']
    last = episodes[i]
    ev = last.events[last.events['t'] < cut]
    eps = episodes[:i] + [dataclasses.replace(last, events=ev, duration_ns=int(cut),
                                              event_ns=min(last.event_ns, int(cut) - 1))]
    bag = synth.write_slip_bag(d / 'slip_cut', eps)
    ref = _offline_slip(bag, policy)
    assert ref['onsets'] and ref['onsets'][0] == t_on, 'cutting the bag changed the onset'
    assert ref['alarm_at_end'], 'the bag must end with the alarm ON (mid-slip)'
    return bag, policy, ref


@pytest.fixture(scope='module')
def objects_bag(tmp_path_factory):
    """One synthetic grasp 10 bins longer than the default model's window of T bins (the
    window opens at the grasp's first packet, so a grasp of exactly T bins would leave
    its last bin partly empty)."""
    from lsn_ros import resources
    from lsn_ros.checkpoint import read_raw
    from lsn_ros.data import synth
    T = read_raw(resources.default_model('objects.pt'))['binning']['n_bins']
    d = tmp_path_factory.mktemp('outputs_obj')
    spec = synth.ObjectsSpec(per_class=1, n_bins=T + 10)
    grasp = synth.generate_objects(spec, 30)[0]
    bag = synth.write_bag(d / 'objects', [grasp], window_ns=spec.n_bins * spec.bin_ns)
    return bag, T, spec.bin_ns


# --------------------------------------------------------------------------- graph
@pytest.fixture(scope='module')
def graph(domain_id, tmp_path_factory, slip_bag):
    from lsn_ros.nodes.probe import Probe
    logdir = tmp_path_factory.mktemp('outputs_logs')
    env = rosenv.loopback_env(domain_id)
    on, off, debounce = slip_bag[1]
    # RELIABLE inputs: these tests compare live outputs with offline decisions on every
    # packet, so the (best-effort by default) input must not lose any under load; input
    # QoS and loss counting are tested in test_live_faults.py
    common = ['-r', f'__ns:={NS}', '-p', 'diagnostics_period_s:=0.2',
              '-p', f'stale_after_s:={STALE_S}', '-p', 'input_reliable:=true']
    specs = {
        'classifier': [*common, '-p', 'grasp_mode:=topic', '-p', 'hardware_id:=left_hand'],
        'slip_detector': [*common, '-p', 'heartbeat_s:=3600.0',
                          '-p', f'on_threshold:={on!r}', '-p', f'off_threshold:={off!r}',
                          '-p', f'debounce:={debounce}',
                          '-p', 'max_queue_packets:=20000', '-p', 'input_depth:=2000'],
    }
    probe = Probe('test_outputs_probe', domain_id)
    with running_nodes(specs, env, logdir, probe) as (procs, logs):
        yield {'probe': probe, 'procs': procs, 'logs': logs, 'env': env, 'logdir': logdir}


def _wait_diag(g, node: str, pred, timeout: float = 20.0) -> dict[str, str]:
    probe = g['probe']
    ok = probe.wait_for(lambda: bool(probe.diagnostics.get(node)) and
                        pred(probe.diagnostics[node]), timeout)
    d = probe.diag(node)
    assert ok, f'{node} diagnostics never satisfied the condition: {d}'
    return d


def _replay(g, bag: Path, ns: str, rate: float, grasp: bool = False) -> int:
    from lsn_ros.nodes.probe import start_node
    # both nodes of the graph subscribe to the events: wait for both (a loaded machine
    # discovers the second one late, and a volatile publisher's packets do not wait)
    with open(g['logdir'] / f'replay_{ns}.log', 'w') as log:
        p = start_node('replay', '-r', f'__node:=replay_{ns}', '-p', f'bag:={bag}',
                       '-p', f'rate:={rate}', '-p', 'wait_subscribers:=2',
                       '-p', f'wait_grasp_subscribers:={int(grasp)}',
                       '-p', 'start_delay_s:=0.5', '-p', 'linger_s:=10.0',
                       '-r', f'tactile/events:={NS}/tactile/events',
                       '-r', f'tactile/label:={NS}/{ns}/tactile/label',
                       '-r', f'grasp_active:={NS}/grasp_active', env=g['env'], log=log)
        return p.wait(timeout=120)


def _packet(t_ns: int, n: int, rng, frame_id: str, n_taxels: int = 39,
            period_ns: int = 10_000_000):
    """A packet whose first event lies exactly at its stamp."""
    from lsn_ros.nodes.probe import events_msg
    from msg_adapters.events import make_events
    t = t_ns + np.sort(rng.integers(0, period_ns, n))
    t[0] = t_ns
    return events_msg(make_events(t, rng.integers(0, n_taxels, n), rng.integers(0, 2, n)),
                      t_ns, frame_id=frame_id)


# --------------------------------------------------------------------------- slip
def test_slip_onset_is_stamped_with_the_deciding_bin_and_alarm_latches_one_state(
        graph, slip_bag):
    """replay -> slip_detector: one ~/slip_onset per onset, stamped with the sensor time
    of the bin whose decision turned the alarm on (as the offline engine decides),
    frame_id = the input frame; a late TRANSIENT_LOCAL subscriber gets exactly one
    ~/slip_alarm message: the current state."""
    from msg_adapters.outputs import time_msg_to_ns
    from std_msgs.msg import Bool, Header
    bag, _, ref = slip_bag
    probe = graph['probe']
    d0 = _wait_diag(graph, 'slip_detector', lambda d: True)
    assert d0['input'] == 'none yet' and d0['_level'] == '0'
    assert d0['_hardware_id'] == f'{NS}/slip_detector', 'node name until a packet arrived'
    onsets = probe.subscribe(f'{NS}/slip_detector/slip_onset', Header)
    early = probe.subscribe(f'{NS}/slip_detector/slip_alarm', Bool, latched=True)
    assert probe.wait_for(lambda: len(early) == 1, 20.0) and early[0][1].data is False
    assert _replay(graph, bag, 'slip', rate=0.5) == 0
    d = _wait_diag(graph, 'slip_detector', lambda d: int(d['packets_processed']) ==
                   len(ref['packets']) and int(d['queue_depth']) == 0, timeout=60.0)
    assert int(d['decisions']) == len(ref['decisions']), 'live and offline decide alike'
    assert probe.wait_for(lambda: len(onsets) >= len(ref['onsets']), 10.0)
    with probe.lock:
        got = [(time_msg_to_ns(m.stamp), m.frame_id) for _, m in onsets]
    first_frame = ref['packets'][0].frame_id
    assert got == [(t, first_frame) for t in ref['onsets']]
    assert d['_hardware_id'] == first_frame, 'hardware_id = first input frame id'
    assert d['alarm'] == 'True' and d['last_onset_stamp_ns'] == str(ref['onsets'][-1])
    # the alarm changed at least twice (False at start-up, True at the onset) ...
    assert probe.wait_for(lambda: early[-1][1].data is True, 10.0)
    assert len(early) >= 2
    # ... a late joiner (a new reader) receives exactly one message: the current state
    late = probe.subscribe(f'{NS}/slip_detector/slip_alarm', Bool, latched=True, depth=100)
    assert probe.wait_for(lambda: len(late) >= 1, 10.0), 'late joiner got nothing'
    time.sleep(1.0)
    with probe.lock:
        assert [m.data for _, m in late] == [True]


def test_dead_sensor_mid_slip_holds_the_alarm_warns_and_recovers(graph, slip_bag):
    """The bag ended 15 ms after an onset: the alarm stays ON (held, not turned off by
    wall-clock silence) and /diagnostics says WARN "no input"; input that resumes after
    a sensor-time gap turns it off on evidence and the status returns to OK."""
    from sensor_msgs.msg import PointCloud2
    _, _, ref = slip_bag
    probe = graph['probe']
    d = _wait_diag(graph, 'slip_detector', lambda d: d['_level'] == '1' and
                   'no input' in d['_message'], timeout=20.0)
    assert d['alarm'] == 'True' and d['input'] == 'stale' and 'alarm ON' in d['_message']
    alarms = probe.received[f'{NS}/slip_detector/slip_alarm']
    with probe.lock:
        assert alarms[-1][1].data is True, 'the alarm is held ON while stale'
    # the sensor comes back, 0.5 s of sensor time later (> quiet_reset_s)
    pub = probe.publisher(f'{NS}/tactile/events', PointCloud2)
    assert probe.wait_for(lambda: pub.get_subscription_count() >= 1, 20.0)
    t = max(int(p.events['t'][-1]) for p in ref['packets'] if len(p.events)) + 500_000_000
    rng = np.random.default_rng(3)
    n_alarms = len(alarms)
    for k in range(20):
        pub.publish(_packet(t + k * 2_000_000, 3, rng, 'finger0', period_ns=2_000_000))
    assert probe.wait_for(lambda: len(alarms) > n_alarms, 20.0)
    with probe.lock:
        assert [m.data for _, m in alarms[n_alarms:]] == [False]
    d = _wait_diag(graph, 'slip_detector', lambda d: d['_level'] == '0', timeout=20.0)
    assert d['alarm'] == 'False' and d['_message'].startswith('ok')
    # silence with the alarm OFF is idle, not a warning
    time.sleep(STALE_S + 0.5)
    d = _wait_diag(graph, 'slip_detector', lambda d: d['input'] == 'idle')
    assert d['_level'] == '0', d


# --------------------------------------------------------------------------- classifier
def test_final_class_stamped_full_window(graph, objects_bag):
    """replay (grasp_active from the bag) -> classifier: the stamped final class carries
    the window's sensor-time start/end, T bins and complete=true (level OK)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from lsn_ros.data.bags import iter_event_packets, read_windows
    from msg_adapters.outputs import diagnostic_array_to_final_class, time_msg_to_ns
    from std_msgs.msg import String
    bag, T, bin_ns = objects_bag
    probe = graph['probe']
    stamped = probe.subscribe(f'{NS}/classifier/final_class_stamped', DiagnosticArray)
    final = probe.subscribe(f'{NS}/classifier/final_class', String)
    assert _replay(graph, bag, 'objects', rate=4.0, grasp=True) == 0
    assert probe.wait_for(lambda: len(stamped) >= 1 and len(final) >= 1, 30.0)
    with probe.lock:
        msg = stamped[0][1]
        label = final[0][1].data
    fc = diagnostic_array_to_final_class(msg)
    (win,) = read_windows(bag)
    first_event = min(int(p.events['t'][0]) for p in iter_event_packets(bag) if len(p.events))
    assert fc.label == label and fc.complete and fc.level == 0
    assert fc.n_bins == fc.window_bins == T
    assert win.start_ns <= fc.t_start_ns <= first_event
    assert fc.t_end_ns - fc.t_start_ns == T * bin_ns
    assert time_msg_to_ns(msg.header.stamp) == fc.t_end_ns
    assert msg.status[0].hardware_id == 'left_hand' and fc.frame_id in ('finger0', 'finger1')
    assert set(fc.scores) >= {label} and max(fc.scores, key=fc.scores.get) == label


def test_classifier_stale_mid_grasp_then_resume_then_reset_flags_a_partial_window(graph):
    """grasp_active True, the sensor stops mid-grasp: WARN "no input" while the window
    is open; input resumes: OK; stops again: WARN; ~/reset closes the window with a
    stamped final class flagged partial (complete=false, WARN) and the status is OK."""
    from diagnostic_msgs.msg import DiagnosticArray
    from msg_adapters.outputs import diagnostic_array_to_final_class
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Bool
    from std_srvs.srv import Trigger
    probe = graph['probe']
    stamped = probe.received.get(f'{NS}/classifier/final_class_stamped') or \
        probe.subscribe(f'{NS}/classifier/final_class_stamped', DiagnosticArray)
    n0 = len(stamped)
    events = probe.publisher(f'{NS}/tactile/events', PointCloud2)
    grasp = probe.publisher(f'{NS}/grasp_active', Bool)
    assert probe.wait_for(lambda: events.get_subscription_count() >= 2 and
                          grasp.get_subscription_count() >= 1, 20.0)
    grasp.publish(Bool(data=True))
    time.sleep(0.5)
    rng = np.random.default_rng(5)
    t0 = 500 * 10**9
    for k in range(25):
        events.publish(_packet(t0 + k * 10_000_000, 40, rng, 'finger0'))
    d = _wait_diag(graph, 'classifier', lambda d: d['_level'] == '1' and
                   'no input' in d['_message'])
    assert d['window_open'] == 'True' and d['input'] == 'stale'
    for k in range(25, 50):
        events.publish(_packet(t0 + k * 10_000_000, 40, rng, 'finger0'))
    _wait_diag(graph, 'classifier', lambda d: d['_level'] == '0' and d['input'] == 'ok')
    _wait_diag(graph, 'classifier', lambda d: d['_level'] == '1')
    assert len(stamped) == n0, 'no final while the grasp is held'
    assert probe.call(Trigger, f'{NS}/classifier/reset', Trigger.Request()).success
    assert probe.wait_for(lambda: len(stamped) > n0, 20.0)
    with probe.lock:
        fc = diagnostic_array_to_final_class(stamped[n0][1])
    last_t = t0 + 49 * 10_000_000   # last packet's stamp; its events end < +10 ms
    bin_ns = 20_000_000
    assert not fc.complete and fc.level == 1 and fc.window_bins == 200
    assert fc.t_start_ns == t0
    assert fc.n_bins == (last_t + 10_000_000 - 1 - t0) // bin_ns + 1 == 25
    assert fc.t_end_ns == t0 + fc.n_bins * bin_ns
    d = _wait_diag(graph, 'classifier', lambda d: d['_level'] == '0' and
                   d['window_open'] == 'False')
    assert int(d['finals_partial']) >= 1
    grasp.publish(Bool(data=False))


# --------------------------------------------------------------------------- start-up
STARTUP_CASES = {
    'bin_duration': ('classifier', ['-p', 'bin_duration_s:=0.001'], 'bin duration'),
    'slip_ckpt_in_classifier': ('classifier', ['-p', 'checkpoint:={models}/slip.pt'],
                                'task: checkpoint has slip'),
    'objects_ckpt_in_slip': ('slip_detector', ['-p', 'checkpoint:={models}/objects.pt'],
                             'task: checkpoint has objects'),
    'missing_file': ('classifier', ['-p', 'checkpoint:=/nonexistent/model.pt'],
                     'not found'),
    'wrong_sensor': ('slip_detector', ['-p', 'sensor_fingers:=1'], 'taxels'),
    'wrong_window': ('slip_detector', ['-p', 'window_bins:=77'], 'window_bins'),
    'not_a_checkpoint': ('classifier', ['-p', 'checkpoint:={junk}'],
                         'not a readable lsn_ros checkpoint'),
    'bad_range': ('slip_detector', ['-p', 'stride:=0'], 'stride'),
}


def test_each_startup_mismatch_exits_2_with_one_line(graph, tmp_path):
    """Every mismatch: exit code 2, exactly one stderr line naming what differs, no
    traceback (all cases start in parallel)."""
    from lsn_ros import resources
    from lsn_ros.nodes.probe import node_command
    junk = tmp_path / 'junk.pt'
    junk.write_bytes(b'not a checkpoint')
    models = resources.models_dir()
    procs = {}
    for case, (node, args, _) in STARTUP_CASES.items():
        args = [a.format(models=models, junk=junk) for a in args]
        procs[case] = subprocess.Popen(node_command(node, *args), env=graph['env'],
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    for case, p in procs.items():
        node, _, what = STARTUP_CASES[case]
        out, err = p.communicate(timeout=120)
        assert p.returncode == 2, (case, p.returncode, err[-2000:])
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1, (case, err)
        assert lines[0].startswith(f'{node}: cannot start: ') and what in lines[0], \
            (case, lines[0])
        assert 'Traceback' not in err + out, (case, err)
