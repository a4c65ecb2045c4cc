"""Slip operating points: the latency ↔ false-alarm curve of a slip model.

A slip alarm is judged on how soon after the true onset it rises at a given false-alarm
budget, not on window accuracy. The model's slip probability at every bin of a stream
does not depend on the alarm policy, so one replay at ``stride = 1`` records it
(:func:`decision_traces`) and every operating point (stride, policy and its thresholds,
:class:`OperatingPoint`) is then simulated on those traces (:func:`simulate_rises`),
exactly as the live :class:`~lsn_ros.engine.SlipEngine` would decide: the same
probabilities at the same bins, the same policy objects. :func:`operating_curve` judges
each point from the true onsets (:func:`lsn_ros.slip_metrics.slip_stream_metrics`) and
:func:`pick_operating_point` chooses one on validation streams.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
import os
from pathlib import Path
from typing import Any, Iterable, Sequence, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .checkpoint import Checkpoint
    from .data.layout import SensorLayout
    from .engine import SlipEngine

#: the default false-alarm budget: false alarms per stable window
FALSE_ALARM_BUDGET = 0.01
#: the default recall a picked operating point must reach
MIN_RECALL = 0.99


@dataclass(frozen=True)
class OperatingPoint:
    """A slip detector's decision policy (the slip_detector node's parameters of the same
    names): one decision every ``stride`` bins, then ``policy`` ``'debounce'``
    (:class:`~lsn_ros.engine.SlipPolicy`: ``on_threshold``, ``off_threshold``,
    ``debounce``) or ``'cusum'`` (:class:`~lsn_ros.engine.CusumPolicy`: ``cusum_drift``,
    ``cusum_threshold``, and ``off_threshold`` / ``debounce`` to clear)."""

    stride: int = 10
    policy: str = 'debounce'
    on_threshold: float = 0.6
    off_threshold: float = 0.4
    debounce: int = 2
    cusum_drift: float = 0.0
    cusum_threshold: float = 4.0

    def make_policy(self) -> Any:
        """A fresh policy object of this point (raises ValueError for bad values)."""
        from .engine import CusumPolicy, SlipPolicy
        if self.policy == 'cusum':
            return CusumPolicy(self.cusum_drift, self.cusum_threshold, self.off_threshold,
                               self.debounce)
        if self.policy == 'debounce':
            return SlipPolicy(self.on_threshold, self.off_threshold, self.debounce)
        raise ValueError(f"policy must be 'debounce' or 'cusum', got {self.policy!r}")

    def label(self) -> str:
        """A short printable name."""
        if self.policy == 'cusum':
            return (f'stride {self.stride} cusum k {self.cusum_drift:g} '
                    f'h {self.cusum_threshold:g}')
        return (f'stride {self.stride} on {self.on_threshold:g} off {self.off_threshold:g} '
                f'debounce {self.debounce}')

    def as_dict(self) -> dict[str, Any]:
        """The point's fields by name (the parameter names of the slip_detector)."""
        return asdict(self)

    @classmethod
    def of(cls, obj: Any) -> 'OperatingPoint':
        """The point named by ``obj``'s attributes of the same names (a node config, a
        command line's options)."""
        return cls(**{f.name: getattr(obj, f.name) for f in fields(cls)})


def default_grid(strides: Sequence[int] = (1, 2, 5)) -> list[OperatingPoint]:
    """The operating points :func:`operating_curve` tries by default: debounce policies
    over on-thresholds 0.5–0.95 and debounces 1–4, CUSUM over drifts 0–2 and thresholds
    2–16 nats, at each stride."""
    pts = []
    for s in strides:
        for on in (0.5, 0.6, 0.7, 0.8, 0.9, 0.95):
            for db in (1, 2, 3, 4):
                pts.append(OperatingPoint(s, 'debounce', on, round(min(on, 0.4), 2), db))
        for k in (0.0, 0.5, 1.0, 2.0):
            for h in (2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0):
                pts.append(OperatingPoint(s, 'cusum', off_threshold=0.4, debounce=2,
                                          cusum_drift=k, cusum_threshold=h))
    return pts


@dataclass
class Trace:
    """The slip probability at every decision bin of one continuous stream.

    Attributes:
        n_bins: ``(D,)`` bins since the stream started, at each decision.
        t_ns: ``(D,)`` sensor time of the end of each decision's last bin.
        p: ``(D,)`` slip probability of each decision.
    """

    n_bins: np.ndarray
    t_ns: np.ndarray
    p: np.ndarray


class _NeverAlarm:
    """A policy that never alarms: the engine's decisions are recorded from ``push``."""

    alarm = False

    def update(self, p: float) -> bool:
        return False

    def reset(self) -> None:
        pass


def decision_traces(ck: Checkpoint, bag: str | os.PathLike, *, decision: str = 'stream',
                    lag_s: float = -1.0, gap_reset_s: float = 0.2, slip_class: str = '',
                    topic: str | None = None, layout: SensorLayout | None = None,
                    group: int = 64) -> list[Trace]:
    """Replay ``bag`` through a :class:`~lsn_ros.engine.SlipEngine` deciding at every bin
    and return one :class:`Trace` per continuous stream (a stream restarts after a gap
    longer than ``gap_reset_s``), in time order.

    Up to ``group`` consecutive packets of events are pushed at once (window decisions
    then share one forward pass); a packet without events, or one that starts after a
    gap longer than ``gap_reset_s``, is pushed on its own, so the engine sees the
    restarts and bin closings it would see packet by packet."""
    from . import engine as eng
    from . import serving
    from .data import bags as bagmod
    e = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=1,
                       policy=_NeverAlarm(), slip_class=slip_class, decision=decision,
                       gap_reset_s=gap_reset_s,
                       lag_ns=serving.default_lag_ns(ck.layout, lag_s, ck.binning))
    rows: list[tuple[int, int, float]] = []

    def push(events: np.ndarray, stamp_ns: int | None) -> None:
        for d in e.push(events, stamp_ns):   # one stream per push
            rows.append(((int(d.t_ns) - e.stream_start_ns) // e.bin_ns, int(d.t_ns),
                         d.probability))
    gap_ns = int(gap_reset_s * 1e9)
    pending: list[Any] = []

    def flush() -> None:
        if pending:
            push(np.concatenate([pk.events for pk in pending]), pending[0].stamp_ns)
            pending.clear()
    kw = {'topic': topic} if topic else {}
    for pk in bagmod.iter_event_packets(bag, layout=layout if layout is not None
                                        else ck.layout, **kw):
        if not len(pk.events):
            flush()
            push(pk.events, pk.stamp_ns)
            continue
        if pending and int(pk.events['t'][0]) - int(pending[-1].events['t'][-1]) > gap_ns:
            flush()
        pending.append(pk)
        if len(pending) >= group:
            flush()
    flush()
    return _split_streams(rows)


def _split_streams(rows: list[tuple[int, int, float]]) -> list[Trace]:
    """Cut ``(n_bins, t_ns, p)`` rows into streams where the bin count starts again."""
    out, start = [], 0
    for i in range(1, len(rows) + 1):
        if i == len(rows) or rows[i][0] <= rows[i - 1][0]:
            n, t, p = zip(*rows[start:i])
            out.append(Trace(np.array(n, np.int64), np.array(t, np.int64),
                             np.array(p, np.float64)))
            start = i
    return out


def simulate_rises(traces: Iterable[Trace], point: OperatingPoint, *, window: int,
                   decision: str = 'stream') -> list[int]:
    """Alarm turn-on times (ns) of ``point`` on recorded traces: the decisions a live
    engine at ``point.stride`` makes (``'stream'``: bins that are multiples of the stride;
    ``'window'``: ``window``, ``window + stride``, ...), fed to a fresh policy per
    stream."""
    rises: list[int] = []
    s = int(point.stride)
    for tr in traces:
        keep = tr.n_bins % s == 0 if decision == 'stream' else (tr.n_bins - window) % s == 0
        pol = point.make_policy()
        for t, p in zip(tr.t_ns[keep], tr.p[keep]):
            if pol.update(float(p)) and pol.alarm:
                rises.append(int(t))
    return rises


def operating_curve(ck: Checkpoint, bags: Sequence[str | os.PathLike],
                    points: Sequence[OperatingPoint] | None = None, *,
                    decision: str = 'stream', lag_s: float = -1.0, gap_reset_s: float = 0.2,
                    topic: str | None = None, label_topic: str | None = None,
                    layout: SensorLayout | None = None) -> list[dict[str, Any]]:
    """Judge every operating point on ``bags`` (episode bags, README "Bags").

    Returns:
        One row per point: ``point`` (its dict), ``label``, ``recall``, ``detected``,
        ``n_slip``, ``false_alarms``, ``stable_windows``,
        ``false_alarms_per_stable_window``, ``latency_ms`` (p50/p99/mean/max), in the
        order of ``points``.

    Raises:
        ValueError: a bag without labelled episodes.
    """
    from .data.bags import find_bags
    from .slip_metrics import _shifted_episode, bag_episodes, slip_stream_metrics
    points = list(points) if points is not None else default_grid()
    eps_all, traces_all = [], []
    for p, eps, shift in bag_episodes(find_bags([str(b) for b in bags]),
                                      label_topic=label_topic):
        if not eps:
            raise ValueError(f'no labelled episodes in {p} (README "Bags")')
        tr = decision_traces(ck, p, decision=decision, lag_s=lag_s,
                             gap_reset_s=gap_reset_s, topic=topic, layout=layout)
        eps_all += [_shifted_episode(x, shift) for x in eps]
        traces_all += [Trace(t.n_bins, t.t_ns + shift, t.p) for t in tr]
    window = int(ck.model.n_steps)
    rows = []
    keep = ('recall', 'detected', 'n_slip', 'false_alarms', 'stable_windows',
            'false_alarms_per_stable_window', 'latency_ms', 'per_kind')
    for pt in points:
        m = slip_stream_metrics(eps_all, simulate_rises(traces_all, pt, window=window,
                                                        decision=decision))
        rows.append({'point': pt.as_dict(), 'label': pt.label(),
                     **{k: m[k] for k in keep if k in m}})
    return rows


def _latency_key(row: dict[str, Any]) -> tuple[float, float, float]:
    lat = row['latency_ms']
    big = float('inf')
    return (lat['p99'] if lat['p99'] is not None else big,
            lat['p50'] if lat['p50'] is not None else big,
            row['false_alarms_per_stable_window'] or 0.0)


def pick_operating_point(rows: Sequence[dict[str, Any]], *,
                         budget: float = FALSE_ALARM_BUDGET,
                         min_recall: float = MIN_RECALL) -> dict[str, Any] | None:
    """The row with the lowest p99 onset → alarm latency (then p50, then fewer false
    alarms) among those within ``budget`` false alarms per stable window and at least
    ``min_recall``; None when no row qualifies."""
    ok = [r for r in rows if r['recall'] is not None and r['recall'] >= min_recall
          and (r['false_alarms_per_stable_window'] or 0.0) <= budget]
    return min(ok, key=_latency_key) if ok else None


def pareto_front(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows of the best recall that no other such row beats on both false alarms
    per stable window and p99 latency, sorted by false alarms."""
    best = max((r['detected'] for r in rows), default=0)
    cand = [r for r in rows if r['detected'] >= best and r['latency_ms']['p99']
            is not None]
    cand.sort(key=lambda r: (r['false_alarms_per_stable_window'] or 0.0,
                             r['latency_ms']['p99']))
    front, best_lat = [], float('inf')
    for r in cand:
        if r['latency_ms']['p99'] < best_lat:
            front.append(r)
            best_lat = r['latency_ms']['p99']
    return front


def format_curve(rows: Sequence[dict[str, Any]], picked: dict[str, Any] | None = None
                 ) -> list[str]:
    """Printable lines: the Pareto front of ``rows`` (false alarms per 100 stable windows,
    recall, latency p50 / p99) and the picked point."""
    out = ['latency <-> false-alarm curve (Pareto front of '
           f'{len(rows)} operating points):',
           f"  {'operating point':<40} {'FA/100 win':>10} {'recall':>8} "
           f"{'p50 ms':>7} {'p99 ms':>7}"]
    for r in pareto_front(rows):
        fa = 100 * (r['false_alarms_per_stable_window'] or 0.0)
        lat = r['latency_ms']
        mark = '  <- picked' if picked is not None and r['label'] == picked['label'] else ''
        out.append(f"  {r['label']:<40} {fa:>10.2f} {100 * r['recall']:>7.1f}% "
                   f"{lat['p50']:>7.0f} {lat['p99']:>7.0f}{mark}")
    if picked is not None and picked not in pareto_front(rows):
        lat = picked['latency_ms']
        out.append(f"  picked: {picked['label']} (p50 {lat['p50']:.0f}, "
                   f"p99 {lat['p99']:.0f} ms)")
    return out


def plot_curve(rows: Sequence[dict[str, Any]], path: str | os.PathLike, *,
               picked: dict[str, Any] | None = None, title: str = '') -> Path:
    """Scatter of every operating point (false alarms per 100 stable windows against
    onset → alarm latency p50 and p99), the Pareto front joined; written to ``path``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    from .runlog import save_figure
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ok = [r for r in rows if r['latency_ms']['p99'] is not None]
    fa = [100 * (r['false_alarms_per_stable_window'] or 0.0) for r in ok]
    ax.scatter(fa, [r['latency_ms']['p99'] for r in ok], s=8, alpha=0.35, label='p99')
    ax.scatter(fa, [r['latency_ms']['p50'] for r in ok], s=8, alpha=0.35, label='p50')
    front = pareto_front(rows)
    ax.plot([100 * (r['false_alarms_per_stable_window'] or 0.0) for r in front],
            [r['latency_ms']['p99'] for r in front], '-', lw=1, label='front (p99)')
    if picked is not None:
        ax.plot([100 * (picked['false_alarms_per_stable_window'] or 0.0)],
                [picked['latency_ms']['p99']], 'r*', ms=12, label='picked')
    ax.set_xlabel('false alarms per 100 stable windows')
    ax.set_ylabel('onset → alarm latency (ms)')
    ax.set_xscale('symlog', linthresh=1.0)
    ax.legend(fontsize=8)
    ax.set_title(title or 'slip operating points')
    return save_figure(fig, path)


def robustness_corners(ranges: Any = None, beyond: float = 0.5) -> dict[str, Any]:
    """Sensors to judge a slip model on: each characteristic of ``ranges`` (default
    :data:`lsn_ros.data.synth.RANDOMISED`) at both ends of its range and ``beyond`` of the
    range's width past each end (clipped at 0), the others nominal; plus the worst
    case the issue's sensors showed (slow, few events, noisy) at the range's ends and
    beyond. Keys are printable names, values :class:`~lsn_ros.data.synth.SensorRanges`.
    """
    from dataclasses import fields as dc_fields
    from lsn_ros.data import synth
    ranges = ranges or synth.RANDOMISED
    nominal = synth.NOMINAL
    out: dict[str, Any] = {'nominal': nominal}
    for f in dc_fields(ranges):
        lo, hi = getattr(ranges, f.name)
        if lo == hi:
            continue
        w = (hi - lo) * beyond
        # past the low end: a scale shrinks by that share of its value; a rate, share or
        # spread whose range starts at 0 has nothing below it
        for tag, v in (('low', lo), ('high', hi), ('below', lo * (1.0 - beyond)),
                       ('above', hi + w)):
            if tag == 'below' and lo <= 0.0:
                continue
            out[f'{f.name} {tag} ({v:g})'] = nominal.corner(**{f.name: v})
    worst = ('rate_scale', 'freq_scale', 'noise_hz')
    at_end = {k: getattr(ranges, k)[1 if k == 'noise_hz' else 0] for k in worst}
    out['slow+few+noisy (range end)'] = nominal.corner(**at_end)
    past = {k: (v * (1 + beyond) if k == 'noise_hz' else v * (1 - beyond / 2))
            for k, v in at_end.items()}
    out['slow+few+noisy (beyond)'] = nominal.corner(**past)
    return out


def robustness_table(ck: Checkpoint, point: OperatingPoint, *,
                     corners: dict[str, Any] | None = None,
                     per_class: int = 20, seed: int = 2, decision: str = 'stream',
                     work: str | os.PathLike | None = None) -> list[dict[str, Any]]:
    """The model at ``point`` on synthetic held-out streams of each sensor of ``corners``
    (default :func:`robustness_corners`): ``per_class`` slip and stable episodes each,
    generated from ``seed`` and written as bags under ``work`` (a temporary folder when
    None), judged by :func:`operating_curve` (the live engine's alarms).

    Returns:
        One row per corner: ``corner``, ``sensor`` (its ranges), ``recall``,
        ``detected``, ``n_slip``, ``false_alarms``, ``stable_windows``,
        ``false_alarms_per_100_windows``, ``latency_ms``, ``per_kind`` (recall and latency
        by slip kind).
    """
    import tempfile
    from dataclasses import asdict as dc_asdict
    from lsn_ros.data import synth
    corners = corners if corners is not None else robustness_corners()
    rows = []
    with tempfile.TemporaryDirectory(dir=work) as tmp:
        for i, (name, sensor) in enumerate(corners.items()):
            spec = synth.SlipSpec(per_class=per_class, sensor=sensor)
            eps = synth.generate_slip(spec, seed)
            bag = synth.write_slip_bag(Path(tmp) / f'corner{i}', eps,
                                       gap_ns=int(spec.gap_s * 1e9),
                                       packet_ns=2 * spec.bin_ns)
            r = operating_curve(ck, [bag], [point], decision=decision)[0]
            fa = r['false_alarms_per_stable_window']
            rows.append({'corner': name, 'sensor': dc_asdict(sensor),
                         'recall': r['recall'], 'detected': r['detected'],
                         'n_slip': r['n_slip'], 'false_alarms': r['false_alarms'],
                         'stable_windows': r['stable_windows'],
                         'false_alarms_per_100_windows': None if fa is None else 100 * fa,
                         'latency_ms': r['latency_ms'],
                         'per_kind': {k: {'recall': v['recall'],
                                          'latency_ms': v['latency_ms']}
                                      for k, v in r.get('per_kind', {}).items()
                                      if v['n_slip']}})
    return rows


def format_robustness(rows: Sequence[dict[str, Any]], *, min_recall: float = 0.97,
                      max_fa_per_100: float = 2.0) -> list[str]:
    """Printable lines of :func:`robustness_table`, each row marked ``ok`` or ``MISSED``
    against ``min_recall`` and ``max_fa_per_100``."""
    out = [f"  {'sensor':<34} {'recall':>8} {'FA/100 win':>10} {'p50 ms':>7} {'p99 ms':>7}"
           "  verdict"]
    for r in rows:
        lat = r['latency_ms']
        rec = '-' if r['recall'] is None else f"{100 * r['recall']:.1f}%"
        fa = r['false_alarms_per_100_windows']
        ok = (r['recall'] is None or r['recall'] >= min_recall) and (fa or 0) <= max_fa_per_100
        p50 = '-' if lat['p50'] is None else f"{lat['p50']:.0f}"
        p99 = '-' if lat['p99'] is None else f"{lat['p99']:.0f}"
        out.append(f"  {r['corner']:<34} {rec:>8} {fa or 0:>10.2f} {p50:>7} {p99:>7}  "
                   f"{'ok' if ok else 'MISSED'}")
    return out


#: the checkpoint provenance key of a recorded operating point
CHECKPOINT_KEY = 'slip_operating_point'


def checkpoint_point(provenance: dict[str, Any] | None) -> tuple[str, OperatingPoint] | None:
    """The ``(decision, OperatingPoint)`` a checkpoint records under
    :data:`CHECKPOINT_KEY` (picked on validation when it was trained), or None.

    Raises:
        ValueError: a recorded point with unknown keys or invalid values (one line).
    """
    rec = (provenance or {}).get(CHECKPOINT_KEY)
    if not rec:
        return None
    rec = dict(rec)
    decision = rec.pop('decision', 'stream')
    try:
        point = OperatingPoint(**rec)
        point.make_policy()
    except (TypeError, ValueError) as exc:
        raise ValueError(f'the checkpoint\'s recorded {CHECKPOINT_KEY} is invalid ({exc}): '
                         'set operating_point:=parameters') from exc
    if decision not in ('stream', 'window') or int(point.stride) < 1:
        raise ValueError(f'the checkpoint\'s recorded {CHECKPOINT_KEY} names decision '
                         f'{decision!r}, stride {point.stride}: set '
                         'operating_point:=parameters')
    return decision, point


def record_point(path: str | os.PathLike, decision: str, point: OperatingPoint) -> None:
    """Store ``(decision, point)`` in the checkpoint at ``path`` (re-saved atomically with
    a new integrity hash; weights, config and the rest of the provenance unchanged)."""
    from .checkpoint import load_checkpoint, save_checkpoint
    ck = load_checkpoint(path)
    prov = {**ck.provenance, CHECKPOINT_KEY: {'decision': decision, **point.as_dict()}}
    save_checkpoint(path, model=ck.model, classes=ck.classes, binning=ck.binning,
                    layout=ck.layout, location_order=ck.location_order, provenance=prov)


def served_engine(ck: Checkpoint, *, lag_s: float = -1.0, gap_reset_s: float = 0.2
                  ) -> SlipEngine:
    """The :class:`~lsn_ros.engine.SlipEngine` a slip_detector with default parameters
    serves ``ck`` with: its recorded operating point (:func:`checkpoint_point`), else
    stream decisions at the parameters' defaults (stride 10, debounce policy)."""
    from . import engine as eng
    from . import serving
    decision, point = checkpoint_point(ck.provenance) or ('stream', OperatingPoint())
    return eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=point.stride,
                          decision=decision, policy=point.make_policy(),
                          gap_reset_s=gap_reset_s,
                          lag_ns=serving.default_lag_ns(ck.layout, lag_s, ck.binning))
