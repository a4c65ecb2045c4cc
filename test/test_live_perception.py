"""Live graph: the one-process ``perception`` executable against the two separate node processes
on ONE replay (real Fast DDS on loopback, this session's domain): both see the same event
packets and must decide the same: every slip probability and alarm change, and the classifier's
grasp windows (class, window stamps, bins) that end on sensor time."""
from __future__ import annotations

import time

import numpy as np
import pytest

from lsn_ros import rosenv
from helpers.nodegraph import running_nodes  # noqa: I100 - test helper

pytestmark = pytest.mark.ros

EVENTS = '/shared/tactile/events'
KEYS = ('packets_received', 'packets_processed', 'queue_depth',
        'packets_lost_before_node', 'packets_dropped_queue_full', 'invalid_packets')
# Auto grasp windows that end on SENSOR time: replayed at x1.5, the bag's 1 s gaps between
# episodes pass in 0.67 s, before auto_idle_s (0.8) of wall-clock silence could end a
# window, so a window ends at the first packet after the gap, in both sets alike. Only
# the last window ends on wall-clock silence. 10 ms packets: 150 packets/s.
RATE = 1.5
PACKET_S = 0.01
COMMON = ['-p', 'diagnostics_period_s:=0.2', '-p', 'auto_idle_s:=0.8',
          '-r', f'tactile/events:={EVENTS}']


def _replay(bag, env, log) -> int:
    from lsn_ros.nodes.probe import start_node
    # every input reader matched (perception's two, the separate pair's two): one that
    # matches after the start misses the first packets, and the sets would differ
    p = start_node('replay', '-p', f'bag:={bag}', '-p', f'rate:={RATE}',
                   '-p', 'wait_subscribers:=4', '-p', 'start_delay_s:=0.5',
                   '-p', 'linger_s:=10.0', '-r', f'tactile/events:={EVENTS}', env=env,
                   log=log)
    return p.wait(timeout=120)


def _value(msg):
    """A message's comparable content: ``data``, or a stamped final's window."""
    if hasattr(msg, 'data'):
        return msg.data
    from lsn_ros.nodes.common import diagnostics_dict
    d = diagnostics_dict(msg.status[0])
    return msg.status[0].message, d['window_start'], d['window_end'], d['n_bins']


def _subscribe_outputs(probe, classifier: str, slip: str) -> dict[str, list]:
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Bool, Float32, String
    return {'final': probe.subscribe(f'/{classifier}/final_class', String),
            'stamped': probe.subscribe(f'/{classifier}/final_class_stamped',
                                       DiagnosticArray),
            'prob': probe.subscribe(f'/{slip}/slip_probability', Float32, depth=5000),
            'alarm': probe.subscribe(f'/{slip}/slip_alarm', Bool, latched=True, depth=1000)}


def test_perception_decides_as_the_two_separate_nodes(domain_id, tmp_path):
    from lsn_ros.data import synth
    from lsn_ros.nodes.probe import Probe
    episodes = synth.generate_slip(synth.SlipSpec(per_class=2), 22)
    bag = synth.write_slip_bag(tmp_path / 'slip', episodes, gap_ns=10**9,
                               packet_ns=int(PACKET_S * 1e9))
    env = rosenv.loopback_env(domain_id)
    # 'classifier' is the perception process (its classifier's diagnostics name); the
    # separate nodes run renamed, so both sets live side by side on one graph
    specs = {'classifier': [*COMMON, '-p', 'classifier:publish_every:=2'],
             'ref_classifier': [*COMMON, '-p', 'publish_every:=2',
                                '-r', '__node:=ref_classifier'],
             'ref_slip_detector': [*COMMON, '-r', '__node:=ref_slip_detector']}
    exes = {'classifier': 'perception', 'ref_classifier': 'classifier',
            'ref_slip_detector': 'slip_detector'}
    probe = Probe('perception_probe', domain_id)
    sets = {'one': ('classifier', 'slip_detector'),
            'two': ('ref_classifier', 'ref_slip_detector')}
    got = {k: _subscribe_outputs(probe, c, s) for k, (c, s) in sets.items()}
    with running_nodes(specs, env, tmp_path, probe, executables=exes) as (procs, logs):
        assert probe.wait_for(lambda: 'slip_detector' in probe.diagnostics, 60.0), \
            'the perception process publishes no slip_detector diagnostics'
        with open(tmp_path / 'replay.log', 'w') as log:
            assert _replay(bag, env, log) == 0, (tmp_path / 'replay.log').read_text()[-2000:]
        names = [n for pair in sets.values() for n in pair]

        def settled() -> bool:
            d = [probe.diagnostics.get(n, {}) for n in names]
            return len({x.get('packets_processed') for x in d}) == 1 and \
                all(x.get('queue_depth') == '0' for x in d)
        assert probe.wait_for(settled, 60.0), {n: {k: probe.diag(n).get(k) for k in KEYS}
                                               for n in names}
        time.sleep(1.0)   # the last window ends after auto_idle_s of silence
        diags = {n: probe.diag(n) for n in names}
        assert procs['classifier'].poll() is None, logs['classifier'].read_text()[-2000:]
    for n, d in diags.items():
        for k in ('packets_lost_before_node', 'packets_dropped_queue_full',
                  'invalid_packets'):
            assert d[k] == '0', f'{n}: {k} {d[k]}: the two sets saw different input'
    with probe.lock:
        res = {k: {name: [_value(m) for _, m in rows] for name, rows in v.items()}
               for k, v in got.items()}
    one, two = res['one'], res['two']
    assert len(one['stamped']) >= 3 and one['prob'], one['stamped']
    # windows that ended on sensor time: same class and bins, starting within one packet
    # (an auto window opened inside a batch of queued packets starts at the batch's
    # first stamp; the last window ends on wall-clock silence, wherever each process was)
    assert len(one['stamped']) == len(two['stamped'])
    assert [(w[0], w[3]) for w in one['stamped'][:-1]] == \
        [(w[0], w[3]) for w in two['stamped'][:-1]]
    starts = [abs(float(a[1]) - float(b[1])) for a, b in zip(one['stamped'], two['stamped'])]
    assert max(starts) <= PACKET_S, starts
    assert one['final'][:-1] == two['final'][:-1]
    assert len(res['one']['prob']) == len(res['two']['prob'])
    np.testing.assert_allclose(res['one']['prob'], res['two']['prob'], atol=1e-6)

    def changes(states: list[bool]) -> list[bool]:
        return [b for a, b in zip(states, states[1:]) if a != b]
    assert changes(res['one']['alarm']) == changes(res['two']['alarm'])


def test_perception_refuses_in_one_line_naming_the_node(domain_id):
    """A parameter only one node refuses (``-p slip_detector:window_bins:=7``, a window
    the checkpoint was not trained on) stops the whole process at start: exit 2, one
    stderr line (beside the ROS log lines) naming that node, no traceback."""
    import subprocess

    from lsn_ros.nodes.probe import node_command
    out = subprocess.run(node_command('perception', '-p', 'slip_detector:window_bins:=7'),
                         env=rosenv.loopback_env(domain_id), capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip() and not ln.startswith('[')]
    assert lines == [lines[0]] and lines[0].startswith(
        'perception: cannot start: slip_detector: ') and 'window_bins' in lines[0], lines
    assert 'Traceback' not in out.stderr
