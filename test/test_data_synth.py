"""The synthetic sensor: deterministic by seed, stable class table, bags usable by
BagDataset, and hard in the intended way (a count-based linear model fails on order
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


def test_slip_needs_temporal_structure():
    spec = synth.SlipSpec(per_class=30)
    grasps = synth.generate_slip(spec, seed=3)
    counts, _, per_bin, y = _features(grasps, synth.binning_for('slip', spec),
                                      list(synth.SLIP_CLASSES))
    acc_counts, acc_time = _ridge_cv(counts, y), _ridge_cv(per_bin, y)
    assert acc_counts < 0.8, acc_counts
    assert acc_time > acc_counts + 0.1, (acc_time, acc_counts)


def test_cli_writes_a_labelled_bag(tmp_path):
    from lsn_ros.cli import main
    assert main(['synth', '--task', 'slip', '--out', str(tmp_path), '--seed', '4',
                 '--per-class', '4', '--storage', 'sqlite3']) == 0
    path = tmp_path / 'slip'
    meta = json.loads(bags.read_custom_data(path)[synth.SYNTH_KEY])
    assert meta['seed'] == 4 and meta['classes'] == ['stable', 'rotate']
    ds = BagDataset([path], synth.binning_for('slip'))
    assert len(ds) == 8 and ds.classes == ['rotate', 'stable']
    assert ds[0][0].shape == (78, 2, 150) and ds.report == []
    again = synth.generate_slip(synth.SlipSpec(per_class=4), seed=4)
    ref = bin_events(again[0].events, ds.binning, 0)
    np.testing.assert_array_equal(ds[0][0].numpy(), ref)
    assert {w.end_ns - w.start_ns for w in bags.read_windows(path)} == {150_000_000}
