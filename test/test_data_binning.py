"""``lsn_ros.data.binning``: the VT-SNN rule worked by hand, batch == per-event reference,
streaming == batch on random streams split at random packet boundaries (hypothesis)."""
from __future__ import annotations

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from lsn_ros.data.binning import (bin_counts, bin_events, bin_events_naive, BinningConfig,
                                  BinningError, StreamBinner)
from msg_adapters.events import make_events

MS = 1_000_000


def test_rule_by_hand():
    """Δ = 10 ms, θ = 1: a channel needs ≥ 2 events in a bin; edges are half-open."""
    cfg = BinningConfig(0.01, threshold=1, n_bins=3, n_taxels=2)
    t0 = 1000 * MS
    ev = make_events([t0, t0 + 9 * MS,            # taxel 0 ON, bin 0: 2 events -> fires
                      t0 + 10 * MS,                # exactly on edge: bin 1 (1 event)
                      t0 + 15 * MS, t0 + 19 * MS,  # taxel 1 OFF bin 1: 2 -> fires
                      t0 + 29 * MS, t0 + 30 * MS,  # second is outside the window
                      t0 - 1],                     # before the window
                     [0, 0, 0, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 1, 1, 1])
    counts = bin_counts(ev, cfg, t0)
    assert counts[0, 1].tolist() == [2, 1, 1]
    assert counts[1, 0].tolist() == [0, 2, 0]
    x = bin_events(ev, cfg, t0)
    assert x.shape == (2, 2, 3) and x.dtype == np.float32
    assert x[0, 1].tolist() == [1, 0, 0] and x[1, 0].tolist() == [0, 1, 0]
    assert x.sum() == 2
    x0 = bin_events(ev, BinningConfig(0.01, threshold=0, n_bins=3, n_taxels=2), t0)
    assert x0[0, 1].tolist() == [1, 1, 1]


def test_for_window_matches_vtsnn_bin_number():
    assert BinningConfig.for_window(6.5, 0.02).n_bins == 325
    assert BinningConfig.for_window(0.15, 0.001).n_bins == 150
    cfg = BinningConfig(0.02, threshold=1, n_bins=250)
    assert BinningConfig.from_dict(cfg.to_dict()) == cfg


def test_bad_channels_raise():
    cfg = BinningConfig(0.01, n_bins=2, n_taxels=39)
    with pytest.raises(BinningError, match='taxel 39 >= n_taxels 39'):
        bin_events(make_events([0], [39], [0]), cfg, 0)
    with pytest.raises(BinningError, match='polarity 2'):
        bin_events(make_events([0], [0], [2]), cfg, 0)
    with pytest.raises(ValueError, match='bin_duration_s must be positive'):
        BinningConfig(0.0)


def _random_events(rng, n, span_ns, L):
    return make_events(np.sort(rng.integers(0, span_ns, n)), rng.integers(0, L, n),
                       rng.integers(0, 2, n))


def test_batch_equals_naive():
    rng = np.random.default_rng(1)
    cfg = BinningConfig(0.003, threshold=1, n_bins=40, n_taxels=7)
    ev = _random_events(rng, 3000, 130 * MS, 7)
    np.testing.assert_array_equal(bin_events(ev, cfg, 5 * MS), bin_events_naive(ev, cfg, 5 * MS))


def _stream(ev, cuts, cfg, lag_ns=0, t0=0, advance=()):
    sb = StreamBinner(cfg, lag_ns=lag_ns)
    sb.reset(t0)
    out = []
    for a, b in zip((0, *cuts), (*cuts, len(ev))):
        out.append(sb.push(ev[a:b]))
    out.append(sb.flush())
    return np.concatenate(out), sb


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(0, 400),
       n_cuts=st.integers(0, 30), bin_ms=st.sampled_from([1, 2, 7, 20]),
       threshold=st.integers(0, 2), lag_ms=st.sampled_from([0, 1, 5, 45]))
def test_streaming_equals_batch(seed, n, n_cuts, bin_ms, threshold, lag_ms):
    rng = np.random.default_rng(seed)
    L = 5
    cfg = BinningConfig(bin_ms / 1000, threshold=threshold, n_taxels=L)
    span = int(rng.integers(1, 300)) * MS
    ev = _random_events(rng, n, span, L)
    cuts = np.sort(rng.integers(0, n + 1, n_cuts)).tolist()
    got, sb = _stream(ev, cuts, cfg, lag_ns=lag_ms * MS)
    T = got.shape[0]
    want = bin_events(ev, cfg, 0, n_bins=T) if T else np.zeros((L, 2, 0), np.float32)
    np.testing.assert_array_equal(got.transpose(1, 2, 0), want)
    if n:
        assert T == int(ev['t'][-1]) // cfg.bin_ns + 1
    assert sb.stats['late'] == 0 and sb.stats['events'] == n


def test_streaming_emits_as_time_advances_and_bounds_memory():
    cfg = BinningConfig(0.01, threshold=0, n_taxels=3)
    sb = StreamBinner(cfg)
    sb.reset(0)
    assert sb.push(make_events([1 * MS, 5 * MS], [0, 1], [1, 1])).shape == (0, 3, 2)
    out = sb.push(make_events([12 * MS], [2], [0]))   # bin 0 completes
    assert out.shape == (1, 3, 2) and out[0, :, 1].tolist() == [1, 1, 0]
    out = sb.advance_to(45 * MS)                        # bins 1, 2, 3 complete
    assert out.shape == (3, 3, 2) and out[0, 2, 0] == 1 and out[1:].sum() == 0
    # a packet straddling many bins, then a late event: counted, not binned
    out = sb.push(make_events([46 * MS, 71 * MS, 95 * MS], [0, 0, 0], [0, 0, 0]))
    assert out.shape == (5, 3, 2) and out[:, 0, 0].tolist() == [1, 0, 0, 1, 0]
    assert sb.push(make_events([3 * MS], [0], [0])).shape[0] == 0
    assert sb.stats['late'] == 1
    assert sb._ring.shape[0] == 2  # bounded: lag 0 -> 2 pending bins, however long the stream
    sb2 = StreamBinner(cfg, max_emit_bins=100)
    sb2.reset(0)
    with pytest.raises(BinningError, match='reset'):
        sb2.advance_to(10**12)


def test_streaming_with_lag_accepts_out_of_order_sources():
    """Two fingers' packets interleaved up to 12 ms out of order: with lag 12 ms the stream
    equals batch binning; with lag 0 some events are reported late (never silently lost)."""
    rng = np.random.default_rng(3)
    cfg = BinningConfig(0.005, threshold=0, n_taxels=78)
    a = _random_events(rng, 500, 200 * MS, 39)
    b = _random_events(rng, 500, 200 * MS, 39)
    b['taxel'] += 39
    packets = []
    for k in range(0, 200, 4):   # finger0 packets on time, finger1 packets 8 ms late
        packets.append(a[(a['t'] >= k * MS) & (a['t'] < (k + 4) * MS)])
        packets.append(b[(b['t'] >= (k - 8) * MS) & (b['t'] < (k - 4) * MS)])
    packets.append(b[b['t'] >= 192 * MS])
    for lag, expect_late in ((12 * MS, False), (0, True)):
        sb = StreamBinner(cfg, lag_ns=lag)
        sb.reset(0)
        got = np.concatenate([sb.push(p) for p in packets] + [sb.flush()])
        if not expect_late:
            allev = np.sort(np.concatenate([a, b]), order='t')
            want = bin_events(allev, cfg, 0, n_bins=got.shape[0])
            np.testing.assert_array_equal(got.transpose(1, 2, 0), want)
            assert sb.stats['late'] == 0
        else:
            assert sb.stats['late'] > 0
            assert sb.stats['events'] == 1000


def test_bench_binning_runs_and_checks_equality(capsys):
    import argparse
    from lsn_ros.bench import binning as bench
    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    assert bench.run(p.parse_args(['--events', '20000', '--seconds', '2', '--naive-events',
                                   '5000', '--repeat', '1'])) == 0
    out = capsys.readouterr().out
    assert 'results equal' in out and 'batch bin_events' in out
