"""Onset-relative slip training windows of whole synthetic episodes.

:func:`~lsn_ros.data.dataset.onset_windows` cuts one binned episode into the windows a
streaming ``SlipEngine`` decides on; :func:`onset_window_arrays` does it for a list of
episodes (:class:`lsn_ros.data.synth.SlipEpisode`) with one random generator, and labels
each window: ``stable`` before the event, the episode's own label after it;
:func:`prefix_labels` labels every prefix of a window the same way, for a loss after
every prefix (``step_loss='prefix'``).
"""
from __future__ import annotations

from typing import Sequence, TYPE_CHECKING

import numpy as np

from .binning import bin_events, BinningConfig
from .dataset import onset_windows

if TYPE_CHECKING:
    from .synth import SlipEpisode

__all__ = ['episode_frames', 'onset_prefix_window_arrays', 'onset_window_arrays', 'prefix_labels']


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
    x, y, _, _ = _windows(episodes, binning, classes, n_bins=n_bins, seed=seed,
                          n_before=n_before, n_after=n_after, d_min=d_min,
                          d_early=d_early, min_age=min_age)
    return x, y


def _windows(episodes: Sequence[SlipEpisode], binning: BinningConfig,
             classes: Sequence[str], *, n_bins: int, seed: int, n_before: int,
             n_after: int, d_min: int, d_early: int, min_age: int | None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`onset_window_arrays` plus ``d (k,)``, each window's end relative to its
    event (bins), and ``slip (k,)``, whether its episode slips."""
    rng = np.random.default_rng(seed)
    xs, ys, ends, slips = [], [], [], []
    si, st = classes.index('slip'), classes.index('stable')
    for ep in episodes:
        x = episode_frames(ep, binning)
        slip = ep.label == 'slip'
        xw, after, d = onset_windows(x, ep.event_ns // binning.bin_ns, n_bins=n_bins,
                                     rng=rng, n_before=n_before, n_after=n_after,
                                     d_min=d_min if slip else 0, d_early=d_early,
                                     min_age=min_age)
        xs.append(xw)
        ys.append(np.where(after & slip, si, st))
        ends.append(d)
        slips.append(np.full(len(d), slip))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(ends), np.concatenate(slips)


def prefix_labels(d: np.ndarray, slip: np.ndarray, *, n_bins: int, prefixes: Sequence[int],
                  d_min: int, slip_index: int, stable_index: int) -> np.ndarray:
    """The class after each prefix of whole windows (a streamer that has seen ``t`` of
    the window's ``n_bins`` bins), as :func:`onset_window_arrays` labels whole windows.

    Prefix ``t`` of a window ending ``d`` bins after its episode's event ends
    ``d_t = d - n_bins + t`` bins after it: ``slip`` when the episode slips and
    ``d_t >= d_min``, no loss (``-1``) for the ambiguous ``0 < d_t < d_min`` of a slip,
    ``stable`` otherwise (before any event, and after a stable disturbance).

    Args:
        d: ``(k,)`` each window's end relative to the event (bins).
        slip: ``(k,)`` bool, the window's episode slips.
        n_bins: window length ``W``.
        prefixes: the labelled prefix lengths, each in ``1..W``; the others get ``-1``.
        d_min: as in :func:`onset_window_arrays`.
        slip_index, stable_index: the class indices.

    Returns:
        ``(k, W)`` int64: column ``t - 1`` is the label after ``t`` bins.

    Raises:
        ValueError: a prefix outside ``1..W``.
    """
    ts = np.asarray(sorted(set(int(t) for t in prefixes)), np.int64)
    if not len(ts) or ts[0] < 1 or ts[-1] > n_bins:
        raise ValueError(f'prefixes must be in 1..{n_bins}, got {list(prefixes)}')
    d_t = np.asarray(d, np.int64)[:, None] - n_bins + ts[None, :]            # (k, P)
    sl = np.asarray(slip, bool)[:, None]
    lab = np.where(sl & (d_t >= d_min), slip_index, stable_index)
    lab = np.where(sl & (d_t > 0) & (d_t < d_min), -1, lab)
    out = np.full((len(d_t), n_bins), -1, np.int64)
    out[:, ts - 1] = lab
    return out


def onset_prefix_window_arrays(episodes: Sequence[SlipEpisode], binning: BinningConfig,
                               classes: Sequence[str], *, n_bins: int, seed: int,
                               n_before: int, n_after: int, d_min: int, d_early: int,
                               prefixes: Sequence[int]
                               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Whole windows (age ``n_bins``) of :func:`onset_window_arrays` with the label after
    each of ``prefixes`` (:func:`prefix_labels`).

    Returns:
        ``(x (k, L, C, W) uint8, y (k,) int64, y_steps (k, W) int64)``: ``y`` labels the
        whole window (``y_steps[:, W - 1]`` where ``W`` is labelled).
    """
    x, y, d, slip = _windows(episodes, binning, classes, n_bins=n_bins, seed=seed,
                             n_before=n_before, n_after=n_after, d_min=d_min,
                             d_early=d_early, min_age=n_bins)
    ys = prefix_labels(d, slip, n_bins=n_bins, prefixes=prefixes, d_min=d_min,
                       slip_index=classes.index('slip'), stable_index=classes.index('stable'))
    return x, y, ys
