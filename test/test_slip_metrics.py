"""``lsn_ros.slip_metrics``: slip quality judged from the true onset: the metric code
against numbers worked out by hand, the decision policy fed a known probability sequence,
and ``lsn-ros eval`` on a slip bag of episodes replayed through the streaming SlipEngine."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lsn_ros.data import synth
from lsn_ros.data.bags import Episode, read_episodes, Window
from lsn_ros.engine import SlipPolicy
from lsn_ros.evaluate import slip_stream_metrics

MS = 1_000_000


def _ep(start, end, onset=None, kind='', label_after='stable'):
    """An episode in ms: stable from start, slip (or a stable disturbance) from onset."""
    cut = onset if onset is not None else (start + end) // 2
    after = 'slip' if onset is not None else label_after
    ws = (Window('b', start * MS, 'stable', end_ns=cut * MS),
          Window('b', cut * MS, after, end_ns=end * MS))
    return Episode('b', start * MS, end * MS, None if onset is None else onset * MS,
                   'slip' if onset is not None else 'stable', ws, {'kind': kind})


EPISODES = [_ep(0, 700, 300, 'rotational'),        # A
            _ep(1200, 1800, None, 'vibration'),     # B: stable windows [1200,1500) [1500,1800)
            _ep(2300, 3000, 2600, 'translational'),  # C
            _ep(3500, 4200, 3800, 'rotational')]    # D: missed


def test_metrics_on_a_hand_made_stream():
    # A: false alarm at 100 (before its onset 300), detection at 320, re-alarm at 400;
    # B: false alarm at 1600 (its second stable window); C: detection at 2650; D: none
    rises = [100, 400, 320, 1600, 2650]     # any order: judged in time order
    r = slip_stream_metrics(EPISODES, [t * MS for t in rises],
                            ready_ns=[(t + 11) * MS for t in rises])
    assert (r['n_episodes'], r['n_slip'], r['detected']) == (4, 3, 2)
    assert r['recall'] == pytest.approx(2 / 3)
    lat = r['latency_ms']                                # latencies 20 and 50 ms
    assert lat['p50'] == pytest.approx(35.0) and lat['p99'] == pytest.approx(49.7)
    assert lat['max'] == pytest.approx(50.0) and lat['mean'] == pytest.approx(35.0)
    assert r['ready_latency_ms']['p50'] == pytest.approx(46.0)
    # stable windows: A 1, B 2, C 1, D 1; stable time 300 + 600 + 300 + 300 ms
    assert (r['stable_windows'], r['false_alarms'], r['false_alarm_windows']) == (5, 2, 2)
    assert r['false_alarms_per_stable_window'] == pytest.approx(0.4)
    assert r['stable_minutes'] == pytest.approx(1.5 / 60)
    assert r['false_alarms_per_minute'] == pytest.approx(80.0)
    assert r['re_alarms'] == 1
    rot, vib, tra = (r['per_kind'][k] for k in ('rotational', 'vibration', 'translational'))
    assert (rot['n_slip'], rot['detected'], rot['false_alarms']) == (2, 1, 1)
    assert rot['latency_ms']['p50'] == pytest.approx(20.0)
    assert rot['false_alarms_per_minute'] == pytest.approx(100.0)   # 1 in 600 ms
    assert vib['recall'] is None and vib['false_alarms_per_minute'] == pytest.approx(100.0)
    assert vib['stable_windows'] == 2 and vib['false_alarm_windows'] == 1
    assert tra['recall'] == 1.0 and tra['latency_ms']['p99'] == pytest.approx(50.0)


def test_alarm_on_at_the_onset_does_not_detect_and_late_alarms_count():
    # a false alarm at 250 that never cleared is not a detection of A's slip at 300;
    # an alarm in the silence after B (before C starts) is B's false alarm
    r = slip_stream_metrics(EPISODES[:3], [250 * MS, 1900 * MS])
    assert r['detected'] == 0 and r['false_alarms'] == 2 and r['false_alarm_windows'] == 2
    assert r['latency_ms']['p50'] is None


def test_policy_fed_a_known_probability_sequence():
    """Decisions every 10 ms from 100 ms in one slip episode (onset 300 ms, end 600):
    with debounce 2 the alarm turns on at the second of two decisions >= 0.6."""
    p = {200: 0.7, 210: 0.2, 220: 0.7, 230: 0.65,   # on at 230 ms: a false alarm
         240: 0.3, 250: 0.35,                        # off at 250 ms
         310: 0.8, 320: 0.5, 330: 0.9, 340: 0.95,    # 320 breaks the streak: on at 340
         350: 0.1, 360: 0.1, 370: 0.61, 380: 0.62}   # off at 360, on again at 380
    policy = SlipPolicy(on_threshold=0.6, off_threshold=0.4, debounce=2)
    rises = []
    for t in range(100, 600, 10):
        if policy.update(p.get(t, 0.5 if t < 200 else 0.45)) and policy.alarm:
            rises.append(t * MS)
    assert rises == [230 * MS, 340 * MS, 380 * MS]
    r = slip_stream_metrics([_ep(0, 600, 300, 'rotational')], rises)
    assert r['recall'] == 1.0 and r['latency_ms']['p50'] == pytest.approx(40.0)
    assert r['false_alarms'] == 1 and r['re_alarms'] == 1
    assert r['false_alarms_per_minute'] == pytest.approx(1 / (0.3 / 60))


def test_eval_replays_slip_episodes_through_the_streaming_engine(tmp_path):
    from lsn_ros import train
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.cli import main
    from lsn_ros.evaluate import evaluate_slip_stream
    assert main(['synth', '--task', 'slip', '--out', str(tmp_path / 'tr'), '--seed', '1',
                 '--per-class', '6']) == 0
    assert main(['synth', '--task', 'slip', '--out', str(tmp_path / 'te'), '--seed', '2',
                 '--per-class', '4', '--storage', 'sqlite3']) == 0
    ckpt = train.train_from_bags([tmp_path / 'tr' / 'slip'], model='logreg', task='slip',
                                 out=tmp_path / 'slip.pt', epochs=2)
    out = tmp_path / 'eval.json'
    bag = tmp_path / 'te' / 'slip'
    assert main(['eval', '--ckpt', str(ckpt), '--bags', str(bag), '--no-timesteps',
                 '--json', str(out)]) == 0
    res = json.loads(out.read_text())
    s = res['slip_stream']
    eps = read_episodes(bag)
    assert s['n_episodes'] == len(eps) == 8 and s['n_slip'] == 4
    assert s['stable_windows'] == 4 + 2 * 4     # pre-onset parts + 2 per stable episode
    assert 0 <= s['detected'] <= 4 and s['n_decisions'] > 0
    assert set(s['per_kind']) <= set(synth.SLIP_KINDS + synth.STABLE_KINDS)
    assert s['engine']['slip_class'] == 'slip' and s['engine']['lag_ns'] == 10 * MS
    total_minutes = sum(((e.onset_ns or e.end_ns) - e.start_ns) for e in eps) / 60e9
    assert s['stable_minutes'] == pytest.approx(total_minutes)
    # the same engine over the same bag from Python gives the same judgement
    ck = load_checkpoint(str(ckpt))
    again = evaluate_slip_stream(ck, [bag])
    assert {k: again[k] for k in ('detected', 'false_alarms', 'latency_ms')} == \
        {k: s[k] for k in ('detected', 'false_alarms', 'latency_ms')}
    assert np.isfinite(s['false_alarms_per_minute'])


def test_read_episodes_of_a_recorded_bag_without_metadata(tmp_path):
    """Any bag that follows the label convention has episodes (kinds unknown)."""
    from lsn_ros.data.bags import write_event_bag
    from msg_adapters.events import make_events
    t = np.arange(0, 1_600, 5) * MS
    ev = make_events(t, np.arange(t.size) % 78, np.arange(t.size) % 2)
    path = write_event_bag(tmp_path / 'rec', ev, storage='sqlite3', labels=[
        (0, 'stable'), (300 * MS, 'slip'), (700 * MS, ''), (1000 * MS, 'stable'),
        (1500 * MS, '')])
    eps = read_episodes(path)
    assert [(e.start_ns, e.end_ns, e.onset_ns, e.label, e.kind) for e in eps] == [
        (0, 700 * MS, 300 * MS, 'slip', ''), (1000 * MS, 1500 * MS, None, 'stable', '')]
    r = slip_stream_metrics(eps, [320 * MS, 1200 * MS])
    assert r['recall'] == 1.0 and r['false_alarms'] == 1 and 'per_kind' not in r
    assert r['stable_minutes'] == pytest.approx(0.8 / 60)


def test_demo_reports_alarm_latency_from_the_true_onset(capsys):
    """The demo's monitor (no ROS): a slip episode's labels are `stable` at its start and
    `slip` at the onset, so an alarm 30 ms after the `slip` label is 30 ms after the
    onset; an alarm in a hold window is a false alarm, not a latency."""
    from types import SimpleNamespace as Msg

    from lsn_ros.demo import _Monitor
    mon = _Monitor(1.0, 0.001, 0.15, 0)
    mon.on_slip_label(10.0, Msg(data='stable'))
    mon.on_slip_label(10.3, Msg(data='slip'))
    mon.on_alarm(10.33, Msg(data=True))
    mon.on_alarm(10.5, Msg(data=False))
    mon.on_slip_label(11.5, Msg(data='stable'))
    mon.on_alarm(11.6, Msg(data=True))
    mon.finish()
    out = capsys.readouterr().out
    assert '30 ms after the true slip onset' in out and 'FALSE ALARM' in out
    assert mon.latencies_ms == pytest.approx([30.0])
    text, _ = mon.summary()
    assert 'slip 1/1 detected, 1/2 false alarms' in text
    assert 'onset -> alarm latency p50 30 ms' in text


def test_demo_refuses_a_missing_or_damaged_checkpoint_in_one_line(tmp_path, capsys):
    """``lsn-ros demo --objects-ckpt`` / ``--slip-ckpt`` naming a missing or damaged file:
    exit 2 with one line naming it, before any node or bag exists (no traceback)."""
    from lsn_ros import cli
    bad = tmp_path / 'damaged.pt'
    bad.write_bytes(b'not a checkpoint')
    for flag, path in (('--objects-ckpt', tmp_path / 'missing.pt'), ('--slip-ckpt', bad)):
        assert cli.main(['demo', flag, str(path), '--no-cache']) == 2
        out = capsys.readouterr().out.strip().splitlines()
        assert len(out) == 1 and str(path) in out[0] and out[0].startswith('lsn-ros demo:')
