"""Onset-relative slip training windows of whole synthetic episodes.

:func:`~lsn_ros.data.dataset.onset_windows` cuts one binned episode into the windows a
streaming ``SlipEngine`` decides on; :func:`onset_window_arrays` does it for a list of
episodes (:class:`lsn_ros.data.synth.SlipEpisode`) with one random generator, and labels
each window: ``stable`` before the event, the episode's own label after it.
"""
from __future__ import annotations

from typing import Sequence, TYPE_CHECKING

import numpy as np

from .binning import bin_events, BinningConfig
from .dataset import onset_windows

if TYPE_CHECKING:
    from .synth import SlipEpisode

__all__ = ['episode_frames', 'onset_window_arrays']


def episode_frames(ep: SlipEpisode, binning: BinningConfig) -> np.ndarray:
    """``(L, C, T_ep)`` uint8: episode ``ep`` (``events``, ``duration_ns``) binned from its
    start, ``T_ep = ceil(duration_ns / bin_ns)``."""
    n = int(np.ceil(ep.duration_ns / binning.bin_ns))
    return bin_events(ep.events, binning, 0, n_bins=n).astype(np.uint8)


def onset_window_arrays(episodes: Sequence[SlipEpisode], binning: BinningConfig,
                        classes: Sequence[str], *,
                        n_bins: int, seed: int, n_before: int, n_after: int, d_min: int,
                        d_early: int, min_age: int | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """The :func:`~lsn_ros.data.dataset.onset_windows` of every episode, in order.

    Args:
        episodes: slip episodes (``label`` ``'slip'`` or ``'stable'``, ``event_ns`` from
            the episode's start, ``events``, ``duration_ns``).
        binning: the :class:`~lsn_ros.data.binning.BinningConfig` (``bin_ns``).
        classes: the class names; must hold ``'slip'`` and ``'stable'``.
        n_bins: window length ``W``.
        seed: seeds the one ``numpy`` generator that draws every episode's ages and ends.
        n_before, n_after, d_early, min_age: as in ``onset_windows``.
        d_min: the earliest end after a slip onset (bins); stable episodes use 0, so a
            stable disturbance's first bins are windows too.

    Returns:
        ``(x (k, L, C, W) uint8, y (k,) int64)``: ``y`` is ``classes.index('slip')`` for a
        window ending after a slip episode's onset, ``classes.index('stable')`` otherwise.

    Raises:
        ValueError: an episode too short for its windows (``onset_windows``).
    """
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    si, st = classes.index('slip'), classes.index('stable')
    for ep in episodes:
        x = episode_frames(ep, binning)
        slip = ep.label == 'slip'
        xw, after, _ = onset_windows(x, ep.event_ns // binning.bin_ns, n_bins=n_bins,
                                     rng=rng, n_before=n_before, n_after=n_after,
                                     d_min=d_min if slip else 0, d_early=d_early,
                                     min_age=min_age)
        xs.append(xw)
        ys.append(np.where(after & slip, si, st))
    return np.concatenate(xs), np.concatenate(ys)
