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
