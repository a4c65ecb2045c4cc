r"""Events → spike tensors, exactly as the NeuTouch preprocessing published with VT-SNN.

Rule (clear-nus/VT_SNN ``vtsnn/preprocess.py``, ``TactileData.binarize``): the window
``[t0, t0 + T·Δ)`` is cut into T bins of duration Δ (``bin_duration_s``; 0.02 s for the
object tasks, 0.001 s for slip), ``T = floor(window / Δ)``; channel (l, c) fires in bin k
when its number of events in that bin *exceeds* ``threshold``:

.. math::
    x_{l,c,k} = \mathbb{1}\big[\#\{e : l_e = l,\ p_e = c,\
                t_0 + k\Delta \le t_e < t_0 + (k+1)\Delta\} > \theta\big]

VT-SNN uses θ = 1 on the raw NeuTouch stream (a cell needs ≥ 2 events in a bin). A 0/1
dataset converted to one event per active cell (``lsn-ros convert tactilesgnet``) is
binned back exactly with θ = 0.

Bin-edge convention: bins are half-open ``[start, end)`` — an event exactly on an edge
belongs to the later bin (VT-SNN: ``timestamp >= start_t & timestamp < end_t``); events
before ``t0`` or at/after ``t0 + T·Δ`` are outside the window and not counted. All edge
arithmetic is in integer nanoseconds (``Δ_ns = round(Δ · 1e9)``), so no float drift over
long windows (VT-SNN accumulates float edges).

Channel index = polarity: 0 = OFF / pressure down, 1 = ON / up (``docs/interfaces.md``).
(Note: VT-SNN's own arrays store ON in channel 0; ``convert tactpt`` maps them.)
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from msg_adapters.errors import AdapterError
from msg_adapters.events import EVENT_DTYPE

__all__ = ['BinningConfig', 'BinningError', 'bin_events', 'bin_counts', 'bin_events_naive',
           'StreamBinner', 'OBJECTS_BINNING', 'SLIP_BINNING']


class BinningError(AdapterError):
    """Events that do not fit the binning config (taxel or polarity out of range, a time
    jump beyond ``max_emit_bins``)."""

    reason = 'taxel_out_of_range'


@dataclass(frozen=True)
class BinningConfig:
    """How events become spike tensors.

    Attributes:
        bin_duration_s: Δ, seconds per bin.
        threshold: θ; a channel fires when its count in a bin exceeds θ.
        n_bins: T for a window (None: batch binning covers up to the last event).
        n_taxels: L (all fingers; 78 for two NeuTouch fingers).
        n_polarities: C.
    """

    bin_duration_s: float
    threshold: int = 1
    n_bins: int | None = None
    n_taxels: int = 39
    n_polarities: int = 2

    def __post_init__(self) -> None:
        if not (self.bin_duration_s > 0 and np.isfinite(self.bin_duration_s)):
            raise ValueError(f'bin_duration_s must be positive, got {self.bin_duration_s}')
        if self.bin_ns <= 0:
            raise ValueError(f'bin_duration_s {self.bin_duration_s} is below 1 ns')
        if self.threshold < 0:
            raise ValueError(f'threshold must be >= 0, got {self.threshold}')
        if self.n_bins is not None and self.n_bins <= 0:
            raise ValueError(f'n_bins must be positive, got {self.n_bins}')
        if self.n_taxels <= 0 or self.n_polarities <= 0:
            raise ValueError('n_taxels and n_polarities must be positive')

    @property
    def bin_ns(self) -> int:
        """Δ in integer nanoseconds."""
        return int(round(self.bin_duration_s * 1e9))

    @property
    def window_ns(self) -> int | None:
        """T·Δ in ns (None when ``n_bins`` is None)."""
        return None if self.n_bins is None else self.n_bins * self.bin_ns

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> 'BinningConfig':
        known = {k: d[k] for k in ('bin_duration_s', 'threshold', 'n_bins', 'n_taxels',
                                   'n_polarities') if k in d}
        return cls(**known)

    @classmethod
    def for_window(cls, window_s: float, bin_duration_s: float, **kw) -> 'BinningConfig':
        """T = floor(window / Δ), as VT-SNN (``int(np.floor(T / bin_duration))``), computed
        in integer ns."""
        bin_ns = int(round(bin_duration_s * 1e9))
        return cls(bin_duration_s, n_bins=int(round(window_s * 1e9)) // bin_ns, **kw)


# Published selections: objects = grasp-lift-hold 6.5 s at 20 ms (T = 325 in VT-SNN;
# the Ev-Objects release uses T = 250); slip = 0.15 s at 1 ms (T = 150).
OBJECTS_BINNING = BinningConfig(0.02, threshold=1, n_bins=325, n_taxels=78)
SLIP_BINNING = BinningConfig(0.001, threshold=1, n_bins=150, n_taxels=78)


def _check_channels(events: np.ndarray, cfg: BinningConfig) -> None:
    if events.shape[0] == 0:
        return
    tmax = int(events['taxel'].max())
    if tmax >= cfg.n_taxels:
        raise BinningError(f'taxel {tmax} >= n_taxels {cfg.n_taxels} of the binning config',
                           'taxel_out_of_range')
    pmax = int(events['polarity'].max())
    if pmax >= cfg.n_polarities:
        raise BinningError(f'polarity {pmax} >= n_polarities {cfg.n_polarities}',
                           'bad_polarity')


def bin_counts(events: np.ndarray, cfg: BinningConfig, t0_ns: int,
               n_bins: int | None = None) -> np.ndarray:
    """Event counts per (taxel, polarity, bin), vectorised (one ``np.bincount``).

    Args:
        events: (E,) ``EVENT_DTYPE`` (any order).
        cfg: binning config.
        t0_ns: window start (absolute ns).
        n_bins: T; default ``cfg.n_bins``, else up to the last event.

    Returns:
        counts: (L, C, T) int64.
    """
    _check_channels(events, cfg)
    bin_ns = cfg.bin_ns
    L, C = cfg.n_taxels, cfg.n_polarities
    T = n_bins if n_bins is not None else cfg.n_bins
    rel = events['t'] - np.int64(t0_ns)
    if T is None:
        T = int(rel.max()) // bin_ns + 1 if rel.shape[0] and rel.max() >= 0 else 0
    k = rel // bin_ns  # floor division: half-open bins, negative times -> k < 0
    keep = (rel >= 0) & (k < T)
    if not keep.all():
        k = k[keep]
        taxel = events['taxel'][keep]
        pol = events['polarity'][keep]
    else:
        taxel, pol = events['taxel'], events['polarity']
    flat = (taxel.astype(np.int64) * C + pol) * T + k
    return np.bincount(flat, minlength=L * C * T).reshape(L, C, T)


def bin_events(events: np.ndarray, cfg: BinningConfig, t0_ns: int,
               n_bins: int | None = None) -> np.ndarray:
    """Batch binning of one window (a whole grasp) with the VT-SNN rule.

    Args:
        events: (E,) ``EVENT_DTYPE``.
        cfg: binning config (Δ, θ, T, L, C).
        t0_ns: window start, absolute ns.
        n_bins: override T.

    Returns:
        x: (L, C, T) float32 0/1, ``x = counts > threshold``.

    Raises:
        BinningError: taxel >= L or polarity >= C.
    """
    return (bin_counts(events, cfg, t0_ns, n_bins) > cfg.threshold).astype(np.float32)


def bin_events_naive(events: np.ndarray, cfg: BinningConfig, t0_ns: int,
                     n_bins: int | None = None) -> np.ndarray:
    """Per-event Python loop; the reference for tests and ``lsn-ros bench binning``."""
    T = n_bins if n_bins is not None else cfg.n_bins
    bin_ns = cfg.bin_ns
    if T is None:
        T = max(((int(e['t']) - t0_ns) // bin_ns + 1 for e in events), default=0)
    counts = np.zeros((cfg.n_taxels, cfg.n_polarities, T), np.int64)
    for t, taxel, pol in zip(events['t'].tolist(), events['taxel'].tolist(),
                             events['polarity'].tolist()):
        d = t - t0_ns
        if d < 0:
            continue
        k = d // bin_ns
        if k < T:
            counts[taxel, pol, k] += 1
    return (counts > cfg.threshold).astype(np.float32)


class StreamBinner:
    """Live binning: events arrive in packets, completed bins come out as time advances.

    A bin ``[t0 + kΔ, t0 + (k+1)Δ)`` is *complete* once the stream's time (the latest
    event or ``advance_to`` time, minus ``lag_ns``) reaches its end; ``push`` returns
    every bin it completed, in order, thresholded with the same rule as
    :func:`bin_events` (so streaming == batch, tested with random packet splits).
    Packets may straddle any number of bins. Bins not yet complete live in a ring buffer
    of ``ceil(lag_ns / Δ) + 2`` bins, so memory is bounded whatever the stream length;
    ``lag_ns`` tolerates packets of several sources (two fingers) arriving slightly out
    of order. Events older than the last emitted bin are *late*: not binned, but counted
    in ``stats['late']``; events before ``t0`` in ``stats['before_start']``.

    Args:
        cfg: binning config (``n_bins`` is ignored: the stream is unbounded).
        lag_ns: how long after a bin's end its events may still arrive.
        max_emit_bins: refuse (``BinningError``, reason ``bad_time``) a time jump that
            would emit more bins than this at once; call ``reset`` instead.
    """

    def __init__(self, cfg: BinningConfig, *, lag_ns: int = 0, max_emit_bins: int = 100_000):
        if lag_ns < 0:
            raise ValueError(f'lag_ns must be >= 0, got {lag_ns}')
        self.cfg = cfg
        self.lag_ns = int(lag_ns)
        self.max_emit_bins = int(max_emit_bins)
        self.ring_bins = -(-self.lag_ns // cfg.bin_ns) + 2
        self._ring = np.zeros((self.ring_bins, cfg.n_taxels, cfg.n_polarities), np.int64)
        self.reset()

    def reset(self, t0_ns: int | None = None) -> None:
        """Start a new stream at ``t0_ns`` (None: at the first event's time)."""
        self.t0_ns = None if t0_ns is None else int(t0_ns)
        self.next_bin = 0          # first bin not yet emitted (absolute index)
        self.high_ns: int | None = None  # stream time seen so far
        self._ring[:] = 0
        self.stats = {'events': 0, 'late': 0, 'before_start': 0, 'bins': 0}

    @property
    def _shape(self) -> tuple[int, int]:
        return self.cfg.n_taxels, self.cfg.n_polarities

    def _empty(self) -> np.ndarray:
        return np.zeros((0, *self._shape), np.float32)

    def push(self, events: np.ndarray) -> np.ndarray:
        """Add a packet; return the bins it completed.

        Args:
            events: (E,) ``EVENT_DTYPE`` (a packet; need not be sorted).

        Returns:
            (k, L, C) float32 0/1, k >= 0 completed bins in time order.
        """
        events = np.asarray(events)
        if events.dtype != EVENT_DTYPE:
            raise TypeError(f'events must be EVENT_DTYPE, got {events.dtype}')
        if events.shape[0] == 0:
            return self._empty()
        _check_channels(events, self.cfg)
        t = events['t']
        if self.t0_ns is None:
            self.t0_ns = int(t.min())
        self.stats['events'] += int(t.shape[0])
        bin_ns = self.cfg.bin_ns
        rel = t - np.int64(self.t0_ns)
        k = rel // bin_ns
        ok = (rel >= 0) & (k >= self.next_bin)
        if not ok.all():
            self.stats['before_start'] += int(np.sum(rel < 0))
            self.stats['late'] += int(np.sum((rel >= 0) & (k < self.next_bin)))
        tmax = int(t.max())
        self.high_ns = tmax if self.high_ns is None else max(self.high_ns, tmax)
        return self._accumulate_and_emit(k[ok], events['taxel'][ok], events['polarity'][ok])

    def advance_to(self, t_ns: int) -> np.ndarray:
        """Tell the binner that stream time reached ``t_ns`` (no events until then);
        returns the bins that completed."""
        if self.t0_ns is None:
            self.t0_ns = int(t_ns)
        self.high_ns = int(t_ns) if self.high_ns is None else max(self.high_ns, int(t_ns))
        return self._accumulate_and_emit(np.zeros(0, np.int64), np.zeros(0, np.uint16),
                                         np.zeros(0, np.uint8))

    def flush(self) -> np.ndarray:
        """Emit every pending bin up to the one holding the stream's latest time (the
        partial last bin included); the stream continues after it."""
        if self.high_ns is None or self.t0_ns is None:
            return self._empty()
        last = (self.high_ns - self.t0_ns) // self.cfg.bin_ns
        if last < self.next_bin:
            return self._empty()
        return self._emit_until(last + 1)

    # -- internals ------------------------------------------------------------------
    def _complete_until(self) -> int:
        """Index one past the last complete bin."""
        done = (self.high_ns - self.lag_ns - self.t0_ns) // self.cfg.bin_ns
        return max(int(done), self.next_bin)

    def _accumulate_and_emit(self, k: np.ndarray, taxel: np.ndarray,
                             pol: np.ndarray) -> np.ndarray:
        L, C = self._shape
        R = self.ring_bins
        end = self._complete_until()
        if end - self.next_bin > self.max_emit_bins:
            raise BinningError(f'time jumped {end - self.next_bin} bins '
                               f'(> max_emit_bins {self.max_emit_bins}); reset() the stream',
                               'bad_time')
        kmax = int(k.max()) if k.shape[0] else self.next_bin - 1
        if kmax < self.next_bin + R and end - self.next_bin <= R:
            # fast path: everything fits the ring
            if k.shape[0]:
                flat = ((k % R) * L + taxel.astype(np.int64)) * C + pol
                self._ring += np.bincount(flat, minlength=R * L * C).reshape(R, L, C)
            return self._emit_until(end)
        # general path: a temporary span [next_bin, span_end) holds ring + packet
        span_end = max(kmax + 1, end, self.next_bin + R)
        S = span_end - self.next_bin
        tmp = np.zeros((S, L, C), np.int64)
        idx = np.arange(self.next_bin, self.next_bin + R)
        tmp[:R] = self._ring[idx % R]
        if k.shape[0]:
            flat = (((k - self.next_bin) * L) + taxel.astype(np.int64)) * C + pol
            tmp += np.bincount(flat, minlength=S * L * C).reshape(S, L, C)
        n_emit = end - self.next_bin
        out = (tmp[:n_emit] > self.cfg.threshold).astype(np.float32)
        rest = tmp[n_emit:]
        if rest.shape[0] > R and rest[R:].any():
            raise BinningError('internal: pending bins exceed the ring', 'bad_time')
        self._ring[:] = 0
        self.next_bin = end
        n_keep = min(rest.shape[0], R)
        self._ring[np.arange(end, end + n_keep) % R] = rest[:n_keep]
        self.stats['bins'] += n_emit
        return out

    def _emit_until(self, end: int) -> np.ndarray:
        n = end - self.next_bin
        if n <= 0:
            return self._empty()
        R = self.ring_bins
        if n > self.max_emit_bins:
            raise BinningError(f'time jumped {n} bins (> max_emit_bins '
                               f'{self.max_emit_bins}); reset() the stream', 'bad_time')
        out = np.zeros((n, *self._shape), np.float32)
        m = min(n, R)
        slots = np.arange(self.next_bin, self.next_bin + m) % R
        out[:m] = self._ring[slots] > self.cfg.threshold
        self._ring[slots] = 0
        self.next_bin = end
        self.stats['bins'] += n
        return out
