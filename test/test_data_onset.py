"""``lsn_ros.data.onset``: the onset-relative windows of a list of episodes are each
episode's ``onset_windows`` drawn from one generator, labelled slip only after a slip
onset; ``default_models.onset_window_set`` holds them as a ``TensorSet``."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from lsn_ros.data.binning import BinningConfig
from lsn_ros.data.dataset import onset_windows
from lsn_ros.data.onset import episode_frames, onset_window_arrays
from msg_adapters.events import EVENT_DTYPE

BIN_NS = 1_000_000
CFG = BinningConfig(0.001, threshold=0, n_bins=20, n_taxels=3)
WIN = {'n_before': 2, 'n_after': 4, 'd_min': 5, 'd_early': 12}


def _episode(label, n_bins, event_bin, seed):
    rng = np.random.default_rng(seed)
    n = 4 * n_bins
    ev = np.zeros(n, EVENT_DTYPE)
    ev['t'] = np.sort(rng.integers(0, n_bins * BIN_NS, n))
    ev['taxel'] = rng.integers(0, 3, n)
    ev['polarity'] = rng.integers(0, 2, n)
    return SimpleNamespace(events=ev, label=label, duration_ns=n_bins * BIN_NS - BIN_NS // 2,
                           event_ns=event_bin * BIN_NS + 300)


EPISODES = [_episode('slip', 60, 30, 1), _episode('stable', 50, 25, 2),
            _episode('slip', 70, 40, 3)]


def test_episode_frames_bin_the_whole_episode_from_its_start():
    ep = EPISODES[0]
    x = episode_frames(ep, CFG)
    assert x.shape == (3, 2, 60) and x.dtype == np.uint8   # ceil(59.5 bins)
    t = ep.events['t'] // BIN_NS
    assert x[ep.events['taxel'][0], ep.events['polarity'][0], t[0]] == 1
    assert int(x.sum()) == len({(a, b, c) for a, b, c in zip(
        ep.events['taxel'], ep.events['polarity'], t)})


def test_windows_are_each_episodes_onset_windows_from_one_generator():
    x, y = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4, **WIN)
    assert x.shape == (18, 3, 2, 20) and x.dtype == np.uint8 and y.dtype == np.int64
    rng = np.random.default_rng(4)
    want_x, want_y = [], []
    for ep in EPISODES:
        slip = ep.label == 'slip'
        xw, after, d = onset_windows(episode_frames(ep, CFG), ep.event_ns // BIN_NS,
                                     n_bins=20, rng=rng, n_before=2, n_after=4,
                                     d_min=5 if slip else 0, d_early=12)
        assert (d[after] >= (5 if slip else 0)).all()
        want_x.append(xw)
        want_y.append(np.where(after & slip, 0, 1))
    np.testing.assert_array_equal(x, np.concatenate(want_x))
    np.testing.assert_array_equal(y, np.concatenate(want_y))
    # slip only after a slip onset: [2 stable, 4 slip] per slip episode, all stable else
    assert y.tolist() == [1, 1, 0, 0, 0, 0] + [1] * 6 + [1, 1, 0, 0, 0, 0]
    # the class order given decides the indices
    _, y2 = onset_window_arrays(EPISODES, CFG, ['stable', 'slip'], n_bins=20, seed=4, **WIN)
    np.testing.assert_array_equal(y2, 1 - y)


def test_the_seed_decides_the_draws_and_short_episodes_are_refused():
    a, _ = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4, **WIN)
    b, _ = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4, **WIN)
    c, _ = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=5, **WIN)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    with pytest.raises(ValueError):
        onset_window_arrays([_episode('slip', 30, 10, 0)], CFG, ['slip', 'stable'],
                            n_bins=20, seed=0, **WIN)


def test_onset_window_set_is_a_tensor_set_of_the_arrays():
    from lsn_ros.default_models import onset_window_set
    ds = onset_window_set(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4, **WIN)
    x, y = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4, **WIN)
    assert ds.classes == ['slip', 'stable'] and ds.binning is CFG and len(ds) == 18
    np.testing.assert_array_equal(ds.x.numpy(), x)
    np.testing.assert_array_equal(ds.labels, y)


def test_prefix_labels_follow_where_each_prefix_ends():
    """Prefix t of a window ending d bins after its event ends d - W + t after it: slip
    from d_min on (for a slip episode), no loss in the ambiguous first d_min bins,
    stable before the event and all through a stable disturbance; other columns -1."""
    from lsn_ros.data.onset import prefix_labels
    d = np.array([0, 8, 30, 10])
    slip = np.array([True, True, True, False])
    ys = prefix_labels(d, slip, n_bins=20, prefixes=[10, 15, 20], d_min=5, slip_index=0,
                       stable_index=1)
    assert ys.shape == (4, 20) and ys.dtype == np.int64
    assert (np.delete(ys, [9, 14, 19], axis=1) == -1).all()
    # d_t for t = 10, 15, 20:  -10 -5 0 | -2 3 8 | 20 25 30 | (stable) -10 -5 0
    assert ys[:, [9, 14, 19]].tolist() == [[1, 1, 1], [1, -1, 0], [0, 0, 0], [1, 1, 1]]
    for bad in ([0, 20], [21]):
        with pytest.raises(ValueError, match='prefixes must be in 1..20'):
            prefix_labels(d, slip, n_bins=20, prefixes=bad, d_min=5, slip_index=0,
                          stable_index=1)


def test_prefix_windows_are_whole_onset_windows_labelled_after_each_prefix():
    """The prefix set's windows are the whole-window (age W) draws of the same generator,
    the window label is the label after the last prefix, and the onset_window_set keeps
    the per-prefix labels through a subset."""
    from lsn_ros.data.onset import onset_prefix_window_arrays, prefix_labels
    from lsn_ros.default_models import onset_window_set
    x, y, ys = onset_prefix_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20,
                                          seed=4, prefixes=[10, 15, 20], **WIN)
    wx, wy = onset_window_arrays(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4,
                                 min_age=20, **WIN)
    np.testing.assert_array_equal(x, wx)
    np.testing.assert_array_equal(y, wy)
    np.testing.assert_array_equal(ys[:, 19], y)
    rng = np.random.default_rng(4)
    d, slip = [], []
    for ep in EPISODES:
        _, _, de = onset_windows(episode_frames(ep, CFG), ep.event_ns // BIN_NS, n_bins=20,
                                 rng=rng, n_before=2, n_after=4,
                                 d_min=5 if ep.label == 'slip' else 0, d_early=12,
                                 min_age=20)
        d.append(de)
        slip.append(np.full(len(de), ep.label == 'slip'))
    np.testing.assert_array_equal(ys, prefix_labels(
        np.concatenate(d), np.concatenate(slip), n_bins=20, prefixes=[10, 15, 20], d_min=5,
        slip_index=0, stable_index=1))
    # windows whose slip onset lies inside them: stable (or unlabelled) early, slip late
    assert [r for r in ys[:, [9, 14, 19]].tolist() if r[0] != r[2]] == \
        [[-1, 0, 0], [-1, 0, 0], [1, -1, 0], [1, 0, 0]]
    ds = onset_window_set(EPISODES, CFG, ['slip', 'stable'], n_bins=20, seed=4,
                          prefixes=[10, 15, 20], **WIN)
    np.testing.assert_array_equal(ds.y_steps.numpy(), ys)
    np.testing.assert_array_equal(ds.subset([3, 1]).y_steps.numpy(), ys[[3, 1]])
