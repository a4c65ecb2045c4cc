"""``lsn_ros.data.synth``: the synthetic sensor: deterministic by seed, stable class table, bags
usable by BagDataset, and hard in the intended way (a count-based linear model fails on order
pairs and on slip where temporal features succeed)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from lsn_ros.data import bags, synth
from lsn_ros.data.binning import bin_events
from lsn_ros.data.dataset import BagDataset, stratified_splits

PAIR = synth.ObjectsSpec(n_classes=2, n_order_pairs=1, per_class=30)


def _ridge_cv(F, y, lam=10.0):
    """Mean 5-fold accuracy of a linear least-squares (ridge) classifier."""
    accs = []
    K = y.max() + 1
    for tr, te in stratified_splits(y, 5, 0.2, seed=0):
        mu, sd = F[tr].mean(0), F[tr].std(0) + 1e-6
        A = np.c_[(F[tr] - mu) / sd, np.ones(len(tr))]
        Y = np.eye(K)[y[tr]]
        W = A.T @ np.linalg.solve(A @ A.T + lam * np.eye(A.shape[0]), Y)  # dual form
        pred = (np.c_[(F[te] - mu) / sd, np.ones(len(te))] @ W).argmax(1)
        accs.append(float((pred == y[te]).mean()))
    return float(np.mean(accs))


def _features(grasps, cfg, classes):
    x = np.stack([bin_events(g.events, cfg, 0) for g in grasps])
    y = np.array([classes.index(g.label) for g in grasps])
    N, L, C, T = x.shape
    counts = x.sum(3).reshape(N, -1)
    coarse = x.reshape(N, L, C, 10, T // 10).sum(4).reshape(N, -1)
    per_bin = x.sum((1, 2))
    return counts, coarse, per_bin, y


@pytest.fixture(scope='module')
def pair_grasps():
    return synth.generate_objects(PAIR, seed=1)


def test_deterministic_and_class_table_independent_of_seed():
    small = synth.ObjectsSpec(n_classes=3, n_order_pairs=1, per_class=2)
    one, again = synth.generate_objects(small, seed=1), synth.generate_objects(small, seed=1)
    assert all(np.array_equal(a.events, b.events) and a.label == b.label
               for a, b in zip(one, again))
    other = synth.generate_objects(small, seed=2)
    assert not np.array_equal(other[0].events, one[0].events)
    assert synth.object_classes(PAIR) == synth.object_classes(PAIR)
    names = [c.name for c in synth.object_classes(synth.ObjectsSpec())]
    assert len(names) == len(set(names)) == 10
    assert names[:2] == ['bottle-a', 'bottle-b']


def test_events_are_plausible(pair_grasps):
    ev = pair_grasps[0].events
    window = PAIR.n_bins * PAIR.bin_ns
    assert ev.shape[0] > 2000
    assert np.all(np.diff(ev['t']) >= 0) and ev['t'].min() >= 0 and ev['t'].max() < window
    assert ev['taxel'].max() < 78 and set(np.unique(ev['polarity'])) == {0, 1}
    # both fingers touched; ON and OFF roughly balanced (press, then release)
    assert (ev['taxel'] < 39).any() and (ev['taxel'] >= 39).any()
    on = (ev['polarity'] == 1).sum()
    assert 0.35 < on / ev.shape[0] < 0.65


def test_order_pair_defeats_counts_but_not_time(pair_grasps):
    cfg = synth.binning_for('objects', PAIR)
    counts, coarse, _, y = _features(pair_grasps, cfg, [c.name for c in
                                                        synth.object_classes(PAIR)])
    acc_counts, acc_time = _ridge_cv(counts, y), _ridge_cv(coarse, y)
    assert acc_counts < 0.75, acc_counts      # chance is 0.5
    assert acc_time > 0.85, acc_time


# ------------------------------------------------------------------ slip episodes
SLIP = synth.SlipSpec(per_class=40)
SMALL = synth.SlipSpec(per_class=6)


@pytest.fixture(scope='module')
def slip_episodes():
    return synth.generate_slip(SLIP, seed=3)


def _post_window(e, spec):
    """Raw event counts ``(L, C, T)`` of the T bins after the episode's event time."""
    ev = e.events
    s = ev[(ev['t'] >= e.event_ns) & (ev['t'] < e.event_ns + spec.n_bins * spec.bin_ns)]
    b = ((s['t'] - e.event_ns) // spec.bin_ns).astype(np.int64)
    x = np.zeros((78, 2, spec.n_bins))
    np.add.at(x, (s['taxel'].astype(np.int64), s['polarity'].astype(np.int64), b), 1)
    return x


def test_slip_episodes_deterministic_and_well_formed():
    one, again = synth.generate_slip(SMALL, seed=5), synth.generate_slip(SMALL, seed=5)
    assert all(np.array_equal(a.events, b.events) and a.label == b.label and
               a.kind == b.kind and a.event_ns == b.event_ns for a, b in zip(one, again))
    other = synth.generate_slip(SMALL, seed=6)
    assert not np.array_equal(other[0].events, one[0].events)
    assert sorted(e.label for e in one) == ['slip'] * 6 + ['stable'] * 6
    lo, hi = SMALL.episode_s
    for e in one:
        ev = e.events
        assert lo * 1e9 - 1 <= e.duration_ns <= hi * 1e9 + 1
        assert SMALL.margin_s * 1e9 - 1 <= e.event_ns <= e.duration_ns - SMALL.margin_s * 1e9
        assert np.all(np.diff(ev['t']) >= 0) and ev['t'].min() >= 0
        assert ev['t'].max() < e.duration_ns and ev['taxel'].max() < 78
        assert e.onset_ns == (e.event_ns if e.label == 'slip' else None)
        assert (e.kind in synth.SLIP_KINDS) == (e.label == 'slip')


def test_slip_kinds_speeds_grasps_all_present(slip_episodes):
    seen = {(e.label, e.kind, e.speed, e.grasp) for e in slip_episodes}
    want = {('slip', k, s, g) for k in synth.SLIP_KINDS for s in synth.SPEEDS
            for g in synth.GRASPS} | {('stable', k, s, g) for k in synth.STABLE_KINDS
                                      for s in synth.SPEEDS for g in synth.GRASPS}
    assert seen == want


def test_slip_and_stable_have_the_same_event_rate_and_counting_fails(slip_episodes):
    """The documented parity: after the event time, slip and the stable disturbances emit
    the same number of events (per window and per bin), far more than the quiet hold
    before it; a count-only linear model is at chance, while a simple statistic of
    synchrony (active taxels per bin, sorted) is not: the set is hard, not random."""
    X = np.stack([_post_window(e, SLIP) for e in slip_episodes])
    y = np.array([int(e.label == 'slip') for e in slip_episodes])
    total = X.sum((1, 2, 3))
    m_slip, m_stable = total[y == 1].mean(), total[y == 0].mean()
    assert abs(m_slip - m_stable) / m_stable < 0.1, (m_slip, m_stable)
    for k in synth.SLIP_KINDS + synth.STABLE_KINDS:   # every kind near the common mean
        tk = total[[e.kind == k for e in slip_episodes]]
        assert abs(tk.mean() - total.mean()) / total.mean() < 0.2, (k, tk.mean())
    W = SLIP.n_bins * SLIP.bin_ns
    hold = np.array([(e.events['t'] < W).sum() for e in slip_episodes])
    assert hold.mean() < 0.4 * total.mean()
    # polarity: in a travelling wave some taxels rise while others fall, in a stable
    # disturbance they move together (both fingers in step)
    on, off = X[:, :, 1].sum(1), X[:, :, 0].sum(1)
    mix = (np.minimum(on, off) / np.maximum(on + off, 1)).mean(1)
    assert mix[y == 1].min() > mix[y == 0].max(), (mix[y == 1].min(), mix[y == 0].max())
    N = len(y)
    assert _ridge_cv(total[:, None], y) < 0.65
    assert _ridge_cv(X.sum((1, 2)), y) < 0.65                 # counts per bin
    assert _ridge_cv(X.sum(3).reshape(N, -1), y) < 0.68       # counts per taxel
    active = np.sort((X.sum(2) > 0).sum(1), axis=1)           # (N, T)
    assert _ridge_cv(active, y) > 0.9


@pytest.mark.parametrize('storage', bags.STORAGES)
def test_slip_onsets_round_trip_through_bags(tmp_path, storage):
    eps = synth.generate_slip(SMALL, seed=8)
    path = synth.write_slip_bag(tmp_path / 'slip', eps, storage=storage,
                                gap_ns=synth.S // 2)
    recs = synth.episode_records(eps, gap_ns=synth.S // 2)
    got = bags.read_episodes(path)
    assert len(got) == len(eps)
    for e, r, g in zip(eps, recs, got):
        assert (g.start_ns, g.end_ns, g.label, g.kind) == (r['start_ns'], r['end_ns'],
                                                           e.label, e.kind)
        assert g.onset_ns == r['onset_ns']
        assert g.onset_ns == (None if e.label == 'stable' else r['start_ns'] + e.event_ns)
        assert g.info['speed'] == e.speed and g.info['grasp'] == e.grasp
        # two label windows per episode; the second starts at the event time
        assert [w.label for w in g.windows] == ['stable', e.label]
        assert g.windows[1].start_ns == r['event_ns'] == g.windows[0].end_ns
    # training windows: T = 150 bins from each label; the slip window starts at the onset
    cfg = synth.binning_for('slip', SMALL)
    ds = BagDataset([path], cfg)
    assert ds.report == [] and len(ds) == 2 * len(eps) and ds.classes == ['slip', 'stable']
    slip_starts = sorted(w.start_ns for w in ds.windows if w.label == 'slip')
    assert slip_starts == sorted(r['onset_ns'] for r in recs if r['onset_ns'] is not None)
    k = next(i for i, w in enumerate(ds.windows) if w.label == 'slip')
    e = next(e for e, r in zip(eps, recs) if r['onset_ns'] == ds.windows[k].start_ns)
    ref = bin_events(e.events, cfg, e.event_ns)
    np.testing.assert_array_equal(ds.x[k].numpy(), ref)


def test_cli_writes_a_labelled_slip_bag(tmp_path):
    from lsn_ros.cli import main
    assert main(['synth', '--task', 'slip', '--out', str(tmp_path), '--seed', '4',
                 '--per-class', '3', '--storage', 'sqlite3']) == 0
    path = tmp_path / 'slip'
    meta = json.loads(bags.read_custom_data(path)[synth.SYNTH_KEY])
    assert meta['seed'] == 4 and meta['classes'] == ['stable', 'slip']
    assert meta['binning']['n_bins'] == 150
    eps = bags.read_episodes(path)
    assert [e.label for e in eps] == [e.label for e in synth.generate_slip(
        synth.SlipSpec(per_class=3), seed=4)]
    assert sum(e.onset_ns is not None for e in eps) == 3
