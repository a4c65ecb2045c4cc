"""Streaming inference: binner + model streamer + decision policy (no rclpy).

The live nodes (``lsn_ros/nodes``), ``lsn-ros bench live`` and ``lsn-ros demo`` share these
plain classes; a node callback is ``adapter -> engine.push -> adapter -> publish``.

* :class:`ClassifierEngine` - one grasp window at a time: events are binned by a
  :class:`lsn_ros.data.binning.StreamBinner`, every completed bin ``(L, C)`` is fed to the
  model's bin-by-bin :meth:`~lsn_ros.snn.base.TactileModel.streamer`, whose running output
  is the time-weighted decision (paper eqs. 20, 21 for the hybrids) so an early answer is
  available after the first bin; the window ends after ``T`` bins or when the caller stops
  it (grasp released, reset service) and the last running decision is the final one.
* :class:`SlipEngine` - a sliding window of ``W`` bins (default 150 bins of 1 ms) over the
  continuous stream, one model decision every ``stride`` bins, and a
  :class:`SlipPolicy` (hysteresis + debounce) that turns slip probabilities into an alarm
  that changes only on evidence.
* :class:`ActivityGate` - grasp windows started and ended by event activity (auto mode).

Input an engine cannot place in its stream raises :class:`~lsn_ros.plumbing.EngineError`.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from lsn_ros.data.binning import BinningConfig, StreamBinner
from lsn_ros.plumbing import EngineError

if TYPE_CHECKING:
    from lsn_ros.snn.base import TactileModel

__all__ = [
    'ActivityGate', 'ClassDecision', 'ClassifierEngine', 'EngineError', 'SlipDecision',
    'SlipEngine', 'SlipPolicy', 'slip_probability',
]


# --------------------------------------------------------------------------- decisions
@dataclass(frozen=True)
class ClassDecision:
    """A running or final object decision.

    Attributes:
        scores: ``(K,)`` time-weighted decision vector after ``n_bins`` bins.
        index: ``scores.argmax()``.
        label: ``classes[index]``.
        n_bins: bins of the window seen so far (1..T).
        t_ns: stream time (ns) at the end of the last bin used.
        final: True for the decision at the end of the window.
    """

    scores: np.ndarray
    index: int
    label: str
    n_bins: int
    t_ns: int
    final: bool


@dataclass(frozen=True)
class SlipDecision:
    """One sliding-window slip decision.

    Attributes:
        probability: slip share of the decision vector in [0, 1] (:func:`slip_probability`).
        alarm: alarm state after the policy (hysteresis + debounce).
        changed: True when this decision flipped the alarm.
        t_ns: stream time (ns) at the end of the window's last bin.
    """

    probability: float
    alarm: bool
    changed: bool
    t_ns: int


def slip_probability(scores: np.ndarray, slip_index: int) -> float:
    """Share of the slip class in a decision vector ``scores: (K,)``.

    Spike rates and spike counts are non-negative: the share is ``s_slip / sum(s)`` (0.5
    when nothing fired); vectors with negative entries (ANN logits) go through a softmax.
    Either way ``> 0.5`` for two classes is exactly ``argmax == slip``.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.min() < 0.0:
        e = np.exp(s - s.max())
        return float(e[slip_index] / e.sum())
    total = s.sum()
    if total <= 0.0:
        return 1.0 / len(s)
    return float(s[slip_index] / total)


# --------------------------------------------------------------------------- helpers
def _to_frame_tensor(frame: np.ndarray) -> torch.Tensor:
    """``(L, C)`` numpy bin -> ``(1, L, C)`` float32 tensor (no copy when possible)."""
    return torch.from_numpy(np.ascontiguousarray(frame, dtype=np.float32))[None]


def _event_times(events: np.ndarray) -> tuple[int, int] | None:
    if len(events) == 0:
        return None
    return int(events['t'][0]), int(events['t'][-1])


# --------------------------------------------------------------------------- classifier
class ClassifierEngine:
    """Grasp-window object classification on a live event stream.

    Args:
        model: a :class:`~lsn_ros.snn.base.TactileModel` (any registry model); its
            ``n_steps`` is the window length T in bins.
        classes: the K class names.
        binning: the checkpoint's :class:`BinningConfig` (bin duration, threshold).
        publish_every: emit a running decision every this many bins (the final one is
            always emitted).
        lag_ns: how late a packet may arrive after its bin ended and still count (two
            fingers publish separate packets of the same time span); a bin is decided only
            once the stream is ``lag_ns`` past its end.

    A window starts with :meth:`start` (``t0_ns`` = its first bin's start) and ends after
    T bins, or at :meth:`stop`. Events outside a window are ignored.
    """

    def __init__(self, model: 'TactileModel', classes: list[str], binning: BinningConfig,
                 *, publish_every: int = 1, lag_ns: int = 0):
        if len(classes) != model.n_classes:
            raise ValueError(f'{len(classes)} class names for a model with '
                             f'{model.n_classes} outputs')
        self.model = model.eval()
        self.classes = list(classes)
        self.binning = binning
        self.n_steps = int(model.n_steps)
        self.publish_every = int(publish_every)
        self.bin_ns = int(round(binning.bin_duration_s * 1e9))
        self._binner = StreamBinner(binning, lag_ns=int(lag_ns))
        self._streamer = model.streamer(1)
        #: decisions refused, by reason (``non_finite_scores``: NaN/Inf scores)
        self.invalid: Counter[str] = Counter()
        self.active = False
        self.n_bins = 0
        self.t0_ns = 0
        self._last: ClassDecision | None = None
        self._rebase_pending = False
        self._rebase_t: int | None = None
        self.warmup()

    def warmup(self) -> None:
        """Run one bin on zeros (torch's first call is slow) and forget it."""
        kw = self.model.config['kwargs']
        self._streamer.step(torch.zeros(1, kw['n_locations'], kw['n_channels']))
        self._streamer.reset()

    # ---- window control
    def start(self, t0_ns: int) -> None:
        """Open a new window whose first bin starts at ``t0_ns`` (discarding any open
        one without a decision: call :meth:`stop` first to get its final decision)."""
        self._binner.reset(int(t0_ns))
        self._streamer.reset()
        self.t0_ns = int(t0_ns)
        self.n_bins = 0
        self._last = None
        self._rebase_pending = False
        self.active = True

    def re_anchor(self, t_ns: int | None = None) -> None:
        """The sensor clock jumped (confirmed by :class:`lsn_ros.ingest.StampGuard`): the
        open window goes on, its bin grid continues at ``t_ns`` on the new clock (the
        first packet's stamp; None: the next packet's first event). The next
        :meth:`push` first closes the bins pending before the jump, then rebases."""
        self._rebase_pending = self.active
        self._rebase_t = t_ns

    def _rebase(self, t_ns: int) -> list[ClassDecision]:
        out = self._feed(self._binner.flush())
        self._rebase_pending = False
        if self.active:
            self._binner.reset(int(t_ns))
            self.t0_ns = int(t_ns) - self.n_bins * self.bin_ns
        return out

    def stop(self) -> ClassDecision | None:
        """Close the window: bin the partial last bin and return the final decision
        (None if no bin was seen or no window is open)."""
        if not self.active:
            return None
        out: list[ClassDecision] = []
        if self.n_bins < self.n_steps:
            rest = self._binner.flush()
            out = self._feed(rest, emit_all=False)
        self.active = False
        if out and out[-1].final:
            return out[-1]
        if self._last is None:
            return None
        last = self._last
        return ClassDecision(last.scores, last.index, last.label, last.n_bins, last.t_ns,
                             final=True)

    # ---- streaming
    def push(self, events: np.ndarray) -> list[ClassDecision]:
        """Bin a packet of events (``EVENT_DTYPE``, sorted by ``t``) into the open window.

        Returns:
            The decisions this packet produced (running ones every ``publish_every``
            bins, plus the final one when the window reaches T bins).

        Raises:
            EngineError: events the binner refuses (its ``reason``: taxel out of range,
                a time jump); events older than the current bin are only counted
                (``late_events``).
        """
        if not self.active or len(events) == 0:
            return []
        out = self._rebase(int(events['t'][0]) if self._rebase_t is None else
                           min(int(self._rebase_t), int(events['t'][0]))) \
            if self._rebase_pending else []
        if not self.active:
            return out
        try:
            frames = self._binner.push(events)
        except ValueError as exc:  # BinningError: taxel out of range, time jump
            raise EngineError(getattr(exc, 'reason', 'bad_time'), str(exc)) from exc
        return out + self._feed(frames)

    @property
    def late_events(self) -> int:
        """Events that arrived after their bin was emitted (counted, not binned)."""
        return int(self._binner.stats['late'] + self._binner.stats['before_start'])

    def advance_to(self, t_ns: int) -> list[ClassDecision]:
        """Close every bin that ends at or before ``t_ns`` (time passes without events)."""
        if not self.active:
            return []
        return self._feed(self._binner.advance_to(int(t_ns)))

    def _feed(self, frames: np.ndarray, emit_all: bool = True) -> list[ClassDecision]:
        out: list[ClassDecision] = []
        k = min(len(frames), self.n_steps - self.n_bins)
        for i in range(k):
            res = self._streamer.step(_to_frame_tensor(frames[i]))
            self.n_bins += 1
            final = self.n_bins == self.n_steps
            if final or (emit_all and self.n_bins % self.publish_every == 0) or \
                    (not emit_all and i == k - 1):
                scores = res.scores[0].detach().cpu().numpy().astype(np.float32)
                if not np.isfinite(scores).all():
                    # NaN/Inf scores name no class (argmax would say class 0): refused,
                    # counted, and no earlier running decision stands in as the final
                    self.invalid['non_finite_scores'] += 1
                    self._last = None
                    continue
                idx = int(scores.argmax())
                dec = ClassDecision(scores, idx, self.classes[idx], self.n_bins,
                                    self.t0_ns + self.n_bins * self.bin_ns, final)
                self._last = dec
                out.append(dec)
        if self.n_bins == self.n_steps:
            self.active = False
        return out


class ActivityGate:
    """Auto grasp windows from event activity.

    A window opens at the first packet with at least ``min_events`` events while the gate
    is armed; it re-arms only after ``idle_s`` without events (so a long grasp does not
    open a second window right after the first ends). ``idle_s`` without events inside an
    open window also ends it.
    """

    def __init__(self, min_events: int = 5, idle_s: float = 0.3):
        self.min_events = int(min_events)
        self.idle_ns = int(idle_s * 1e9)
        self.armed = True
        self.last_event_ns: int | None = None

    def observe(self, events: np.ndarray) -> tuple[bool, bool]:
        """Look at one packet; return ``(end_open_window, open_new_window)``."""
        span = _event_times(events)
        end = False
        if span is not None and self.last_event_ns is not None and \
                span[0] - self.last_event_ns > self.idle_ns:
            self.armed = True
            end = True
        start = False
        if span is not None:
            if self.armed and len(events) >= self.min_events:
                start = True
                self.armed = False
            self.last_event_ns = span[1]
        return end, start

    def re_anchor(self, t_ns: int | None = None) -> None:
        """The sensor clock jumped: the time of the last event says nothing about the
        next one (an open window neither ends nor splits because of the jump)."""
        del t_ns
        self.last_event_ns = None

    def idle(self, now_ns: int) -> bool:
        """True when ``now_ns`` is ``idle_s`` past the last event (re-arms the gate)."""
        if self.last_event_ns is not None and now_ns - self.last_event_ns > self.idle_ns:
            self.armed = True
            return True
        return False


# --------------------------------------------------------------------------- slip
@dataclass
class SlipPolicy:
    """Alarm hysteresis + debounce.

    The alarm turns on after ``debounce`` consecutive decisions with
    ``p >= on_threshold`` and off after ``debounce`` consecutive decisions with
    ``p <= off_threshold`` (``off_threshold <= on_threshold``); values in between keep
    the state and reset both streaks.
    """

    on_threshold: float = 0.6
    off_threshold: float = 0.4
    debounce: int = 2
    alarm: bool = False
    _on_streak: int = field(default=0, repr=False)
    _off_streak: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.validate(self.on_threshold, self.off_threshold, self.debounce)

    @staticmethod
    def validate(on_threshold: float, off_threshold: float, debounce: int) -> None:
        """Raise ValueError for thresholds outside [0, 1], off > on, or debounce < 1."""
        if not (0.0 <= off_threshold <= on_threshold <= 1.0):
            raise ValueError('need 0 <= off_threshold <= on_threshold <= 1, got '
                             f'off={off_threshold}, on={on_threshold}')
        if debounce < 1:
            raise ValueError(f'debounce must be >= 1, got {debounce}')

    def update(self, p: float) -> bool:
        """Feed one probability; return True if the alarm state changed."""
        if p >= self.on_threshold and not (p <= self.off_threshold and self.alarm):
            self._on_streak += 1
            self._off_streak = 0
        elif p <= self.off_threshold:
            self._off_streak += 1
            self._on_streak = 0
        else:
            self._on_streak = self._off_streak = 0
        if not self.alarm and self._on_streak >= self.debounce:
            self.alarm, self._on_streak = True, 0
            return True
        if self.alarm and self._off_streak >= self.debounce:
            self.alarm, self._off_streak = False, 0
            return True
        return False

    def reset(self) -> None:
        self.alarm = False
        self._on_streak = self._off_streak = 0


@dataclass
class CusumPolicy:
    """Evidence accumulation over decisions: a one-sided CUSUM (Page, 1954) on the
    decisions' log-odds, instead of a fixed debounce.

    Each decision adds its clipped log-odds minus a drift to a running sum that never
    goes below zero, ``S ← max(0, S + clip(log(p / (1 - p)), ±clip) - drift)``; the alarm
    turns on when ``S >= threshold`` (one very confident decision, or several moderate
    ones in a row). It turns off after ``debounce`` consecutive decisions with
    ``p <= off_threshold``, and ``S`` restarts from zero at every change.

    Args:
        drift: log-odds a decision must exceed to add evidence (``k``; 0 = odds of 1:1).
        threshold: evidence that raises the alarm (``h``, in nats).
        off_threshold: slip probability at or below which a decision votes for OFF.
        debounce: consecutive OFF votes that clear the alarm.
        clip: bound of one decision's log-odds (a probability of exactly 0 or 1 adds at
            most this much).
    """

    drift: float = 0.0
    threshold: float = 4.0
    off_threshold: float = 0.4
    debounce: int = 2
    clip: float = 6.0
    alarm: bool = False
    evidence: float = field(default=0.0, repr=False)
    _off_streak: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        self.validate(self.drift, self.threshold, self.off_threshold, self.debounce)

    @staticmethod
    def validate(drift: float, threshold: float, off_threshold: float,
                 debounce: int) -> None:
        """Raise ValueError for a threshold <= 0, an off_threshold outside [0, 1], a
        debounce < 1 or a non-finite drift."""
        if not (threshold > 0.0 and math.isfinite(threshold) and math.isfinite(drift)):
            raise ValueError(f'cusum threshold must be > 0 and drift finite, got '
                             f'threshold={threshold}, drift={drift}')
        if not 0.0 <= off_threshold <= 1.0:
            raise ValueError(f'off_threshold must be in [0, 1], got {off_threshold}')
        if debounce < 1:
            raise ValueError(f'debounce must be >= 1, got {debounce}')

    def update(self, p: float) -> bool:
        """Feed one probability; return True if the alarm state changed."""
        if self.alarm:
            self._off_streak = self._off_streak + 1 if p <= self.off_threshold else 0
            if self._off_streak >= self.debounce:
                self.reset()
                return True
            return False
        q = min(max(float(p), 1e-12), 1.0 - 1e-12)
        llr = min(max(math.log(q / (1.0 - q)), -self.clip), self.clip)
        self.evidence = max(0.0, self.evidence + llr - self.drift)
        if self.evidence >= self.threshold:
            self.alarm, self.evidence, self._off_streak = True, 0.0, 0
            return True
        return False

    def reset(self) -> None:
        self.alarm = False
        self.evidence = 0.0
        self._off_streak = 0


#: alarm policies by name (the slip_detector's ``policy`` parameter)
SLIP_POLICIES = {'debounce': SlipPolicy, 'cusum': CusumPolicy}


#: class names that mean slip, in order of preference (the synthetic sensor says 'rotate')
SLIP_CLASS_NAMES = ('slip', 'rotate', 'rotational_slip')


class SlipEngine:
    """Sliding-window slip detection over a continuous event stream.

    Args:
        model: a two-class (or more) model whose ``n_steps`` is the window ``W`` in bins.
        classes: class names; the alarm class is ``slip_class``.
        binning: the checkpoint's binning (1 ms bins for the slip task).
        stride: one decision every ``stride`` completed bins.
        policy: the alarm hysteresis/debounce.
        slip_class: name of the class that means slip ('' = the first of
            :data:`SLIP_CLASS_NAMES` among ``classes``).
        decision: ``'stream'`` or ``'window'`` (below).
        gap_reset_s: a gap in the stream longer than this restarts the windows (the
            empty bins in between carry no information and would cost time) and turns
            an alarm off: nothing sensed, nothing slipping.
        lag_ns: see :class:`ClassifierEngine`.

    Two ways to decide, same alarm policy:

    * ``'window'`` - exact sliding window: every ``stride`` bins (once ``W`` bins are
      seen) the model runs on the last ``W`` bins ``(1, L, C, W)`` held in a ring buffer,
      the input it was trained on, through its ``window_scorer`` (for Hybrid_SRM_FC one
      native call; the windows due in one push share it). Cost per decision: one
      whole-window pass.
    * ``'stream'`` (default) - timestep-wise inference (Alg. 1/2): two bin-by-bin
      streamers run windows of ``W`` bins staggered by ``W/2``; every ``stride`` bins the
      one that has seen more of its window (between ``W/2`` and ``W`` bins) gives its
      time-weighted running output (eqs. 20, 21), which equals the full-window output
      whenever a window completes. Cost: two streamer updates per bin and one running
      output per decision; lazy streamers (SRM FC, LIF-GNN) compute that output, e.g. the
      location scan, only then, so a decision costs two bin updates plus one scan.
    """

    DECISIONS = ('stream', 'window')

    def __init__(self, model: 'TactileModel', classes: list[str], binning: BinningConfig,
                 *, stride: int = 10, policy: SlipPolicy | None = None,
                 slip_class: str = '', decision: str = 'stream',
                 gap_reset_s: float = 0.2, lag_ns: int = 0):
        if not slip_class:
            slip_class = next((c for c in SLIP_CLASS_NAMES if c in classes), '')
        if slip_class not in classes:
            raise ValueError(f'slip model classes {classes} have no '
                             f'{slip_class or " or ".join(SLIP_CLASS_NAMES)!r} class')
        if len(classes) != model.n_classes:
            raise ValueError(f'{len(classes)} class names for a model with '
                             f'{model.n_classes} outputs')
        if decision not in self.DECISIONS:
            raise ValueError(f'decision must be one of {self.DECISIONS}, got {decision!r}')
        self.model = model.eval()
        self.classes = list(classes)
        self.slip_index = classes.index(slip_class)
        self.window = int(model.n_steps)
        self.stride = int(stride)
        self.decision = decision
        self.policy = policy or SlipPolicy()
        self.binning = binning
        self.bin_ns = int(round(binning.bin_duration_s * 1e9))
        self.gap_reset_ns = int(gap_reset_s * 1e9)
        self._binner = StreamBinner(binning, lag_ns=int(lag_ns))
        #: decisions refused, by reason (``non_finite_scores``: NaN/Inf scores)
        self.invalid: Counter[str] = Counter()
        kw = model.config['kwargs']
        self._buf = torch.zeros(1, kw['n_locations'], kw['n_channels'], 2 * self.window)
        if decision == 'stream':
            self._streamers = [model.streamer(1), model.streamer(1)]
        else:   # the model's whole-window decision (its fastest inference path)
            self._score = model.window_scorer()
        self.started = False
        self._rebase_pending = False
        self._rebase_t: int | None = None
        self._new_stream = False
        self._t0 = 0             # the current stream's first bin start (ns)
        self.reset()
        self.warmup()

    @torch.no_grad()
    def warmup(self) -> None:
        """One decision's worth of work on zeros (torch's first call is slow)."""
        frame = torch.zeros(1, *self._buf.shape[1:3])
        if self.decision == 'stream':
            self._streamers[0].step(frame)
            self._streamers[0].reset()
        else:
            self._score(self._buf[..., :self.window].contiguous())

    def reset(self) -> None:
        """Forget the stream and the alarm (the next packet starts a new stream)."""
        self.started = False
        self.n_bins = 0          # bins since the stream (re)started
        self._fill = 0           # valid bins in the buffer (<= 2W, last W used)
        self._buf.zero_()
        self.policy.reset()
        self._t_end = 0
        self._rebase_pending = False

    def re_anchor(self, t_ns: int | None = None) -> None:
        """The sensor clock jumped (confirmed by :class:`lsn_ros.ingest.StampGuard`): the
        stream goes on - windows, streamers and alarm state are kept - with its bin grid
        continued at ``t_ns`` on the new clock (None: the next packet's stamp or first
        event), so the detector keeps deciding at its stride as if the clock had not
        jumped. The next :meth:`push` first closes the bins pending before the jump, then
        rebases."""
        self._rebase_pending = self.started
        self._rebase_t = t_ns

    def _rebase(self, t_ns: int) -> list[SlipDecision]:
        out = self._feed(self._binner.flush())
        self._rebase_pending = False
        self._binner.reset(int(t_ns))
        self._t0 = int(t_ns) - self.n_bins * self.bin_ns
        self._t_end = int(t_ns)
        return out

    def _restart_stream(self, t0_ns: int) -> None:
        self._binner.reset(int(t0_ns))
        self._rebase_pending = False
        self.started = True
        self.n_bins = self._fill = 0
        self._t0 = self._t_end = int(t0_ns)
        if self.decision == 'stream':
            for st in self._streamers:
                st.reset()
            # streamer j starts at bin j * W/2 and restarts every W bins
            self._age = [0, -(self.window // 2)]
            self._last_out: list[Any] = [None, None]

    def push(self, events: np.ndarray, stamp_ns: int | None = None) -> list[SlipDecision]:
        """Bin one packet (``EVENT_DTYPE``) and decide every ``stride`` bins.

        Args:
            events: the packet's events, sorted by ``t``.
            stamp_ns: the packet's header stamp: the first packet's stamp (or first event
                time) starts the stream's bin grid.

        Raises:
            EngineError: events the binner refuses (see :meth:`ClassifierEngine.push`).
        """
        if self._new_stream:   # the first packet after new_stream(): a fresh start
            self._new_stream = False
            out = [self.quiet()] if self.started and self.policy.alarm else []
            self.started = False
            self.policy.reset()
            return out + self.push(events, stamp_ns)
        span = _event_times(events)
        if self._rebase_pending and (span is not None or stamp_ns is not None):
            starts = [int(v) for v in (self._rebase_t, stamp_ns, span and span[0])
                      if v is not None]
            out = self._rebase(min(starts))
            return out + self.push(events, stamp_ns)
        if span is None:
            return [] if stamp_ns is None or not self.started else \
                self.advance_to(int(stamp_ns))
        out: list[SlipDecision] = []
        if not self.started or span[0] - self._t_end > self.gap_reset_ns + self.bin_ns:
            t0 = span[0] if stamp_ns is None else min(int(stamp_ns), span[0])
            if self.started and self.policy.alarm:
                out.append(self.quiet())
            self._restart_stream(t0)
        try:
            frames = self._binner.push(events)
        except ValueError as exc:  # BinningError: taxel out of range, time jump
            raise EngineError(getattr(exc, 'reason', 'bad_time'), str(exc)) from exc
        return out + self._feed(frames)

    @property
    def stream_start_ns(self) -> int:
        """Sensor time (ns) of the current stream's first bin start (after a clock jump:
        on the new clock, as if the stream had always run on it); a decision's bin count
        in its stream is ``(t_ns - stream_start_ns) // bin_ns``."""
        return self._t0

    def new_stream(self) -> None:
        """The input went silent (the node's ``quiet_reset_s``): the next :meth:`push`
        starts a new stream exactly as a fresh engine would (bin grid, windows, policy;
        an alarm that is on goes off with a decision first), whatever its stamps."""
        self._new_stream = True
        self._rebase_pending = False

    def quiet(self) -> SlipDecision:
        """No events for longer than ``gap_reset_s``: the alarm goes off (a decision with
        ``changed`` set if it was on) and the next packet starts a fresh stream."""
        changed = self.policy.alarm
        self.policy.reset()
        self.started = False
        return SlipDecision(0.0, False, changed, self._t_end)

    @property
    def late_events(self) -> int:
        """Events older than the current bin (counted, not binned) in this stream."""
        return int(self._binner.stats['late'] + self._binner.stats['before_start'])

    def advance_to(self, t_ns: int) -> list[SlipDecision]:
        """Close the bins ending at or before ``t_ns`` (time passes without events)."""
        if not self.started:
            return []
        return self._feed(self._binner.advance_to(int(t_ns)))

    def _finite(self, scores: np.ndarray) -> bool:
        """False (and counted) for NaN/Inf scores: no probability, no policy update."""
        if np.isfinite(scores).all():
            return True
        self.invalid['non_finite_scores'] += 1
        return False

    @torch.no_grad()
    def _decide_batch(self, windows: list[torch.Tensor], t_ends: list[int]
                      ) -> list[SlipDecision]:
        """The decisions on ``windows`` (each ``(1, L, C, W)``), one forward pass for all
        of them, fed to the policy in order; ``t_ends`` are their bins' end times. A
        sample's output does not depend on the others in its batch for the shipped
        models (tested bitwise), so any split of a stream into pushes decides alike."""
        if not windows:
            return []
        scores_all = self._score(torch.cat(windows))
        out = []
        for scores, t_end in zip(scores_all.detach().cpu().numpy(), t_ends):
            if not self._finite(scores):
                continue
            p = slip_probability(scores, self.slip_index)
            changed = self.policy.update(p)
            out.append(SlipDecision(p, self.policy.alarm, changed, int(t_end)))
        return out

    #: window decisions computed in one forward pass at most (bounds the memory of a
    #: long catch-up push)
    DECISION_BATCH = 64

    @torch.no_grad()
    def _feed(self, frames: np.ndarray) -> list[SlipDecision]:
        if self.decision == 'stream':
            return self._feed_stream(frames)
        out: list[SlipDecision] = []
        n = len(frames)
        if n == 0:
            return out
        w, cap = self.window, self._buf.shape[-1]
        src = torch.from_numpy(np.ascontiguousarray(frames, dtype=np.float32))  # (k, L, C)
        windows: list[torch.Tensor] = []
        t_ends: list[int] = []
        i = 0
        while i < n:
            # decisions fall on bin counts W, W + stride, W + 2 stride, ...
            if self.n_bins < w:
                next_dec = w
            else:
                next_dec = self.n_bins + self.stride - (self.n_bins - w) % self.stride
            take = min(next_dec - self.n_bins, n - i)
            if take > w:  # only the last W bins before a decision matter
                skip = take - w
                i += skip
                self.n_bins += skip
                take, self._fill = w, 0
            elif self._fill + take > cap:  # slide: keep the last W bins at the front
                self._buf[..., :w] = self._buf[..., self._fill - w:self._fill].clone()
                self._fill = w
            self._buf[0, :, :, self._fill:self._fill + take] = \
                src[i:i + take].permute(1, 2, 0)
            self._fill += take
            self.n_bins += take
            i += take
            self._t_end = self._t0 + self.n_bins * self.bin_ns
            if self.n_bins >= w and (self.n_bins - w) % self.stride == 0:
                windows.append(self._buf[..., self._fill - w:self._fill].clone())
                t_ends.append(self._t_end)
                if len(windows) >= self.DECISION_BATCH:
                    out += self._decide_batch(windows, t_ends)
                    windows, t_ends = [], []
        return out + self._decide_batch(windows, t_ends)

    @torch.no_grad()
    def _feed_stream(self, frames: np.ndarray) -> list[SlipDecision]:
        """Feed closed bins to the staggered streamers and decide every ``stride`` bins.

        The bins go in runs that end at the next decision, a streamer's window end or
        its start: within a run every bin updates the same streamers, so a run is one
        :meth:`~lsn_ros.snn.base.Streamer.update_seq` per streamer, with the state,
        decisions and alarm of bin-by-bin updates (any split of the stream into packets
        or batches gives the same runs' end points)."""
        out: list[SlipDecision] = []
        n = len(frames)
        if n == 0:
            return out
        src = torch.from_numpy(np.ascontiguousarray(frames, dtype=np.float32))  # (k, L, C)
        i = 0
        while i < n:
            take = min(n - i, self._run_length())
            self._update_run(src[i:i + take].unsqueeze(1))
            i += take
            dec = self._stream_decision()
            if dec is not None:
                out.append(dec)
        return out

    def _run_length(self) -> int:
        """Bins until the next decision point, streamer start or window end."""
        to_decision = self.stride - self.n_bins % self.stride
        to_change = [-a if a < 0 else self.window - a for a in self._age]
        return max(1, min(to_decision, *to_change))

    def _update_run(self, x_seq: torch.Tensor) -> None:
        """Feed the run ``x_seq: (k, 1, L, C)`` to every started streamer."""
        k = int(x_seq.shape[0])
        for j, st in enumerate(self._streamers):
            if self._age[j] < 0:
                self._age[j] += k
                continue
            seq = getattr(st, 'update_seq', None)
            if seq is not None:
                seq(x_seq)
            else:
                for frame in x_seq:
                    st.update(frame)
            self._age[j] += k
        self.n_bins += k
        self._t_end = self._t0 + self.n_bins * self.bin_ns

    def _stream_decision(self) -> SlipDecision | None:
        """After a run: the decision due at this bin (None: none due, or refused), then
        restart the streamers whose window is full."""
        w, half = self.window, self.window // 2
        fed = [j for j, a in enumerate(self._age) if a > 0]   # updated in the run
        best = max(fed, key=lambda j: self._age[j], default=None)
        res = None
        if self.n_bins % self.stride == 0 and best is not None and self._age[best] >= half:
            res = self._streamers[best].output()
        for j, st in enumerate(self._streamers):
            if self._age[j] == w:
                st.reset()
                self._age[j] = 0
        if res is None or not self._finite(scores := res.scores[0].detach().cpu().numpy()):
            return None
        p = slip_probability(scores, self.slip_index)
        changed = self.policy.update(p)
        return SlipDecision(p, self.policy.alarm, changed, self._t_end)
