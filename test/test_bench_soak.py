"""``lsn_ros.bench.soak``: ``lsn-ros bench soak``: its accounting pieces checked against the
real engine, and its ``--short`` mode run end to end on a real Fast DDS graph (both nodes as
processes).

The short run checks accounting, not timing: every packet sent is processed, nothing
is lost without a counter, and the decisions the nodes report equal the decisions
computed from the fed data.
"""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from lsn_ros.bench import soak

S = 1_000_000_000


def test_expected_slip_decisions_matches_the_engine():
    """The decision schedule the bench expects is the one SlipEngine follows, in both
    decision modes, on a continuous stream of packets with empty ones in between."""
    from msg_adapters.events import make_events

    from lsn_ros import engine as eng
    from lsn_ros import serving
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'))
    bin_ns = int(round(ck.binning.bin_duration_s * S))
    rng = np.random.default_rng(3)
    n_taxels = int(ck.model.config['kwargs']['n_locations'])
    for decision, n_packets in (('stream', 420), ('window', 260)):
        lag_ns = 10_000_000
        e = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=7,
                           decision=decision, lag_ns=lag_ns)
        t, made, t0, high = 5_000_123, 0, None, None
        for i in range(n_packets):
            if i % 5 == 4:  # an empty packet: only its stamp moves the stream
                made += len(e.push(make_events([], [], []), t))
                high = max(high, t)
            else:
                ts = t + np.sort(rng.integers(0, 2 * bin_ns, 20))
                ev = make_events(ts, rng.integers(0, n_taxels, 20), rng.integers(0, 2, 20))
                made += len(e.push(ev, t))
                t0 = min(t, int(ts[0])) if t0 is None else t0
                high = int(ts[-1]) if high is None else max(high, int(ts[-1]))
            t += 2 * bin_ns
        n_bins = (high - lag_ns - t0) // bin_ns
        assert e.n_bins == n_bins
        assert made > 10
        assert made == soak.expected_slip_decisions(n_bins, e.window, 7, decision)
    assert soak.expected_slip_decisions(100, 150, 10, 'some_new_mode') is None


def test_losses_accounting_tolerates_unknown_keys():
    d = {'packets_received': '1000', 'packets_processed': '990',
         'packets_dropped_queue_full': '4', 'packets_lost_before_node': '5',
         'invalid_packets': '2', 'invalid.bad_stamp': '2', 'late_events': '7',
         'model': 'tactile_snn (5056 params)', 'decision_latency_p99_ms': '1.000',
         'some_future_counter': '3', 'stage.decode_p50_ms': '0.010', '_level': '1',
         'nonsense': 'n/a'}
    acc = soak.losses(d, sent=1000)
    assert acc['unexplained'] == 1000 - 990 - 4 - 5 == 1
    assert acc['invalid_by_reason'] == {'bad_stamp': 2}
    assert acc['counters']['some_future_counter'] == 3
    assert 'decision_latency_p99_ms' not in acc['counters']
    # a node that reports neither lost packets nor a processed count
    acc = soak.losses({'packets_received': '10'}, sent=12)
    assert acc['lost_before_node'] is None and acc['unexplained'] is None
    # another name for packets lost before the node still counts
    acc = soak.losses({'packets_processed': '8', 'input_lost_seq_gap': '4'}, sent=12)
    assert acc['lost_before_node'] == 4 and acc['unexplained'] == 0


def test_rss_summary_first_vs_last_minute():
    flat = [(t, t * 4.0, 250.0) for t in range(0, 160)]   # 636 s of sensor time
    assert soak.rss_summary(flat)['growth_pct'] == pytest.approx(0.0)
    leak = [(t, t * 4.0, 250.0 + 0.5 * t) for t in range(0, 160)]
    r = soak.rss_summary(leak)
    assert r['window_s'] == 60.0
    # median of the first minute (t <= 15) vs the last one (t >= 144)
    assert r['growth_pct'] == pytest.approx(100 * (0.5 * 152 - 0.5 * 7.5) / 253.75, rel=0.01)
    short = soak.rss_summary([(0.0, 0.0, 100.0), (1.0, 4.0, 110.0)])
    assert short['window_s'] == 1.0 and short['growth_pct'] == pytest.approx(10.0)


def test_restamp_moves_every_event():
    from msg_adapters.cdr import pointcloud2_from_cdr, pointcloud2_to_cdr
    from msg_adapters.events import make_events
    from msg_adapters.pointcloud import pointcloud2_to_events
    ev = make_events([1_000_000_500, 1_000_700_000], [3, 5], [0, 1])
    raw = pointcloud2_to_cdr(ev, frame_id='finger1', stamp_ns=1_000_000_000)
    moved = soak._restamp(raw, 1_700_000_123_456_789_000)
    back = pointcloud2_to_events(pointcloud2_from_cdr(moved))
    assert back['t'].tolist() == [1_700_000_123_456_789_500, 1_700_000_123_457_489_000]
    assert back['taxel'].tolist() == [3, 5]
    assert pointcloud2_from_cdr(moved).header.frame_id == 'finger1'


def test_slip_feed_is_one_continuous_stream(tmp_path):
    from lsn_ros.data import synth
    bag = synth.make('slip', tmp_path, seed=1, per_class=1)
    feed = soak.SlipFeed(bag, sensor_s=3.0, slot_ns=2_000_000, tail_ns=13_000_000)
    items = list(feed.items())
    t = [it[0] for it in items]
    assert all(b >= a for a, b in zip(t, t[1:])), 'stamps go back'
    assert max(b - a for a, b in zip(t, t[1:])) <= 2 * feed.slot_ns, 'a silent gap'
    assert t[-1] - t[0] >= 3.0 * S
    assert sum(it[2].n_events for it in items) > 0
    assert feed.period_ns < 3.0 * S, 'the bag should loop at least once in 3 s'
    first = [it for it in items if it[2].n_events][0]
    again = [it for it in items if it[2] is first[2]]
    assert len(again) >= 2 and again[1][0] - again[0][0] == feed.period_ns


def test_soak_short_accounting(tmp_path, domain_id, capsys):
    """Both nodes, a few seconds of sensor time: decisions made == expected, every
    packet processed, no loss without a counter, RSS sampled."""
    del domain_id  # the session's isolated domain (conftest), used by the bench
    p = argparse.ArgumentParser()
    soak.add_arguments(p)
    out = tmp_path / 'soak.json'
    rc = soak.run(p.parse_args(['--short', '--json', str(out), '--log-dir',
                                str(tmp_path / 'logs'), '--sample-s', '0.5']))
    printed = capsys.readouterr().out
    assert rc == 0, printed
    assert 'decisions' in printed and 'goals:' in printed
    res = json.loads(out.read_text())
    for name in ('classifier', 'slip_detector'):
        r = res[name]
        ls, dc = r['losses'], r['decisions']
        assert ls['sent'] > 0
        assert ls['processed'] == ls['sent'], (name, ls)
        assert ls['dropped_queue'] == 0 and ls['missing_before_node'] == 0, (name, ls)
        # nothing went missing, so the node's own loss counter must say 0 too (one
        # publisher sends finger0 and finger1 packets, as replay of a synthetic bag does)
        assert ls['lost_before_node'] in (0, None), \
            f'{name} reports {ls["lost_before_node"]} packets lost before it; none was'
        assert ls['unexplained'] == 0, (name, ls)
        assert ls['invalid'] == 0, (name, ls)
        assert dc['expected'] and dc['made'] == dc['expected'], \
            f'{name}: {dc["made"]} decisions, {dc["expected"]} expected from the fed data ({dc})'
        assert r['rss']['samples'] >= 3 and r['rss']['start_mb'] > 50, r['rss']
        assert r['rss']['growth_pct'] is not None
        assert r['memory_end'].get('uss_mb', 0) > 0
    c = res['classifier']['decisions']
    assert c['windows_fed'] >= 1 and c['finals_made'] == c['finals_expected'] == c['windows_fed']
    assert c['outputs_received']['object_class'] == c['made']
    s = res['slip_detector']
    assert s['decisions']['outputs_received']['slip_probability'] == s['decisions']['made']
    # the slip stream is continuous: about one bin per ms of sensor time
    assert abs(s['decisions']['bins_closed'] - s['sensor_s_fed'] * 1e3) <= 20


def test_bench_live_stage_keys_and_overall():
    """bench live reads stage.* keys of any stage name, skips NaN / foreign keys, and
    its overall row is the median p50 and the worst p99 / p99.9 of the runs."""
    from lsn_ros.bench import live
    d = {'stage.engine_p50_ms': '0.300', 'stage.engine_p99_ms': 'nan',
         'stage.dds_wait_p999_ms': '2.000', 'stage.odd': '1', 'decision_latency_p50_ms': '1'}
    assert live.stages(d) == {'engine': {'p50': 0.3}, 'dds_wait': {'p999': 2.0}}
    runs = [{'latency': {'p50_ms': p50, 'p99_ms': p99, 'p999_ms': p999,
                         'compute_p50_ms': 0.1, 'compute_p99_ms': 0.2, 'decisions': 10,
                         'stages': {'engine': {'p50': p50, 'p99': p99, 'p999': p999}}}}
            for p50, p99, p999 in ((1.0, 3.0, 9.0), (2.0, 30.0, 40.0), (5.0, 4.0, None))]
    o = live.overall(runs)
    assert (o['p50_ms'], o['p99_ms'], o['p999_ms'], o['decisions']) == (2.0, 30.0, 40.0, 30)
    assert o['stages']['engine'] == {'p50': 2.0, 'p99': 30.0, 'p999': 40.0}
