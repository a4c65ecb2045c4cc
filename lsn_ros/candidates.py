"""Candidates for a shipped default model: training one, its typed row, and the pick.

Every candidate is trained on the same training data with a stratified validation split
carved from it; its row (:class:`ObjectsCandidate`, :class:`SlipCandidate`) holds what
the pick and the model card read. :func:`pick_live` picks the most accurate candidate on
validation among those whose live cost stays under a limit (ties to the cheaper one);
rows trained by earlier runs on the same data join the pick through
:func:`load_kept_rows`. A row's :meth:`~ObjectsCandidate.record` is its JSON form (the
keys of the summary files); ``from_record`` reads it back.

Streaming slip candidates are judged on a replayed validation stream instead
(:func:`stream_eval`), ordered by :func:`policy_key` against :data:`SLIP_GOAL`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
from pathlib import Path
import shutil
import time
from typing import Any, Callable, Iterable, Sequence, TYPE_CHECKING, TypeVar

import numpy as np
import torch

if TYPE_CHECKING:
    from .data.binning import BinningConfig

__all__ = ['CandidateError', 'ObjectsCandidate', 'SlipCandidate', 'pick_live',
           'load_kept_rows', 'predict', 'step_cost_ms', 'window_metrics', 'window_kinds',
           'chunk_features', 'logreg_baseline', 'COST_KEYS', 'rounded_costs',
           'train_objects_candidate',
           'train_slip_candidate', 'SLIP_GOAL', 'stream_eval', 'meets', 'policy_key']


class CandidateError(ValueError):
    """No pick can be made: no row, kept rows of other data, or a kept pick whose
    checkpoint is gone."""


@dataclass(frozen=True)
class ObjectsCandidate:
    """One trained objects candidate.

    Attributes:
        model: the candidate's name (a key of the spec's ``candidates``).
        registry_name: the registry model it trains.
        epochs: epochs trained; ``best_val_epoch`` the epoch whose weights were kept.
        model_kwargs, recipe: what it was trained with (``recipe``: the checkpoint's).
        parameters: trainable parameter count.
        train_accuracy, val_accuracy, heldout_accuracy: window accuracy (0..1) on the
            training part, the validation split and the held-out seed.
        step_ms: ``[p50, p99]`` ms of one live per-bin streamer step (batch 1).
        train_wall_s: training wall time (s, one decimal).
        path: its checkpoint.
        kept_from: when another run trained it (a row kept through ``--objects-merge``);
            None for a row of this run (the record then has no such key).
    """

    model: str
    registry_name: str
    epochs: int
    best_val_epoch: int | None
    model_kwargs: dict[str, Any]
    recipe: dict[str, Any]
    parameters: int
    train_accuracy: float
    val_accuracy: float
    heldout_accuracy: float
    step_ms: list[float]
    train_wall_s: float
    path: str
    kept_from: str | None = None

    @property
    def cost_ms(self) -> float:
        """The live cost the pick compares: the step's p50 (ms)."""
        return self.step_ms[0]

    def record(self) -> dict[str, Any]:
        """The JSON form: the fields in order, ``kept_from`` only when set."""
        out = dataclasses.asdict(self)
        if self.kept_from is None:
            del out['kept_from']
        return out

    @classmethod
    def from_record(cls, r: dict[str, Any]) -> 'ObjectsCandidate':
        """The row of a :meth:`record` (raises ``TypeError`` on a missing or an unknown
        key)."""
        return cls(**r)


@dataclass(frozen=True)
class SlipCandidate:
    """One trained slip model (a candidate, or a reference reported beside them).

    Attributes:
        model: the registry name.
        candidate: whether it may be shipped (False: a reference).
        epochs, best_val_epoch, model_kwargs, recipe, parameters: as
            :class:`ObjectsCandidate`.
        val_accuracy: window accuracy on the validation split.
        heldout: :func:`window_metrics` on the held-out seed (with ``accuracy_by_kind``).
        cost_ms: ``{'bin', 'decision', 'engine', 'eager_bin'}`` each ``[p50, p99]`` ms
            (``lsn_ros.bench.models.slip_stream_cost``).
        train_wall_s, path: as :class:`ObjectsCandidate`.
    """

    model: str
    candidate: bool
    epochs: int
    best_val_epoch: int | None
    model_kwargs: dict[str, Any]
    recipe: dict[str, Any]
    parameters: int
    val_accuracy: float
    heldout: dict[str, Any]
    cost_ms: dict[str, list[float]]
    train_wall_s: float
    path: str

    @property
    def decision_ms(self) -> float:
        """The live cost the pick compares: a decision's p50 (ms)."""
        return self.cost_ms['decision'][0]

    def record(self) -> dict[str, Any]:
        """The JSON form: the fields in order."""
        return dataclasses.asdict(self)

    @classmethod
    def from_record(cls, r: dict[str, Any]) -> 'SlipCandidate':
        """The row of a :meth:`record`."""
        return cls(**r)


Row = TypeVar('Row', ObjectsCandidate, SlipCandidate)


def pick_live(rows: Sequence[Row], cost: Callable[[Row], float], limit: float) -> Row:
    """The row of best ``val_accuracy`` among those with ``cost(row) < limit`` (all rows
    when none is under it), ties to the lower cost, then to the earlier row.

    Raises:
        ValueError: ``rows`` is empty.
    """
    live = [r for r in rows if cost(r) < limit] or list(rows)
    return max(live, key=lambda r: (r.val_accuracy, -cost(r)))


def load_kept_rows(summaries: Iterable[str | Path], data: dict[str, Any],
                   skip: Iterable[str]) -> tuple[dict[str, ObjectsCandidate], set[str]]:
    """The rows of kept ``objects_summary.json`` files, for a pick among them.

    Args:
        summaries: the files, in order; of two rows of one name the first is kept.
        data: ``{key: value}`` each summary's ``data`` must hold (same data and splits).
        skip: names not to keep (trained again in this run).

    Returns:
        ``(rows by name, the summaries' own picks)``; each row's ``kept_from`` is its
        own, else its summary's ``trained_at`` (else ``'an earlier run'``).

    Raises:
        CandidateError: a summary of other data.
    """
    skip = set(skip)
    kept: dict[str, ObjectsCandidate] = {}
    picks: set[str] = set()
    for summary in summaries:
        prev = json.loads(Path(summary).read_text())
        if any(prev['data'].get(k) != v for k, v in data.items()):
            raise CandidateError(f'{summary}: trained on other data; rerun every candidate')
        when = prev.get('trained_at', 'an earlier run')
        picks.add(prev['pick'])
        for k, r in prev['rows'].items():
            if k not in skip and k not in kept:
                kept[k] = dataclasses.replace(ObjectsCandidate.from_record(r),
                                              kept_from=r.get('kept_from', when))
    return kept, picks


def predict(model: Any, x: torch.Tensor, batch: int = 64) -> np.ndarray:
    """``(S,)`` class indices (argmax of the scores) of ``model`` on ``x (S, L, C, T)``,
    in eval mode, ``batch`` samples at a time."""
    model.eval()
    out = []
    with torch.no_grad():
        for s in range(0, len(x), batch):
            out.append(model(x[s:s + batch].float()).scores.argmax(-1))
    return torch.cat(out).numpy()


def step_cost_ms(model: Any, reps: int = 200) -> list[float]:
    """``[p50, p99]`` ms (4 decimals) of one live per-bin streamer step (batch 1, zero
    frames), over ``reps`` steps."""
    L, C = model.n_locations, model.n_channels
    st = model.streamer(1)
    frame = torch.zeros(1, L, C)
    ts = []
    with torch.no_grad():
        for _ in range(reps):
            t = time.perf_counter()
            st.step(frame)
            ts.append((time.perf_counter() - t) * 1e3)
    return [round(float(np.percentile(ts, q)), 4) for q in (50, 99)]


def window_metrics(pred: Any, y: Any, classes: Sequence[str],
                   kinds: Sequence[str] | None = None) -> dict[str, Any]:
    """Window-level slip measures of predictions ``pred`` against labels ``y``.

    Returns:
        ``accuracy``, ``slip_recall`` (None without slip windows),
        ``stable_false_alarm_rate`` (stable windows called slip; None without any),
        ``n``, ``n_slip``, and with ``kinds`` (one per window) ``accuracy_by_kind``
        (sorted by kind, 4 decimals).
    """
    pred, y = np.asarray(pred), np.asarray(y)
    si = list(classes).index('slip')
    slip, stable = y == si, y != si
    out = {'accuracy': float((pred == y).mean()),
           'slip_recall': float((pred[slip] == si).mean()) if slip.any() else None,
           'stable_false_alarm_rate': float((pred[stable] == si).mean())
           if stable.any() else None,
           'n': int(len(y)), 'n_slip': int(slip.sum())}
    if kinds is not None:
        ks = np.asarray(kinds)
        out['accuracy_by_kind'] = {k: round(float((pred[ks == k] == y[ks == k]).mean()), 4)
                                   for k in sorted(set(kinds))}
    return out


def window_kinds(ds: Any, bag: str | Path) -> list[str]:
    """Per window of ``ds`` (``.windows``, each ``start_ns``): ``'hold'`` (the quiet grasp
    at an episode's start) or the episode's kind (``rotational`` ... ``regrasp``), from
    the bag's episode records; ``'?'`` outside every episode or without a kind."""
    from .data import bags
    eps = bags.read_episodes(bag)
    out = []
    for w in ds.windows:
        ep = next((e for e in eps if e.start_ns <= w.start_ns < e.end_ns), None)
        if ep is None:
            out.append('?')
        else:
            out.append('hold' if w.start_ns == ep.start_ns else ep.kind or '?')
    return out


def chunk_features(x: torch.Tensor, k: int) -> np.ndarray:
    """``(S, L·C·k)`` log1p spike counts per (taxel, polarity) in k equal time chunks of
    ``x (S, L, C, T)``."""
    T = x.shape[-1]
    edges = np.linspace(0, T, k + 1).round().astype(int)
    xf = x.float().numpy()
    f = np.stack([xf[..., a:b].sum(-1) for a, b in zip(edges[:-1], edges[1:])], -1)
    return np.log1p(f.reshape(len(x), -1))


def logreg_baseline(tr: Any, va: Any, te: Any, classes: Sequence[str],
                    te_kinds: Sequence[str] | None) -> dict[str, Any]:
    """Logistic regression on :func:`chunk_features`: chunks k in (1, 5, 10, 25) and C in
    (0.01, 0.1, 1, 10) picked on ``va`` (first best), features standardised with ``tr``'s
    mean / std; evaluated on ``te`` (:func:`window_metrics` with ``te_kinds``)."""
    import warnings

    from sklearn.linear_model import LogisticRegression
    best = None
    for k in (1, 5, 10, 25):
        ftr, fva = chunk_features(tr.x, k), chunk_features(va.x, k)
        mu, sd = ftr.mean(0), ftr.std(0)
        sd[sd <= 0] = 1.0
        for c in (0.01, 0.1, 1.0, 10.0):
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                clf = LogisticRegression(C=c, max_iter=5000).fit((ftr - mu) / sd,
                                                                 tr.labels)
            acc = float((clf.predict((fva - mu) / sd) == va.labels).mean())
            if best is None or acc > best[0]:
                best = (acc, k, c, clf, mu, sd)
    acc, k, c, clf, mu, sd = best
    pred = clf.predict((chunk_features(te.x, k) - mu) / sd)
    return {'model': 'logreg (chunked counts)', 'chosen': {'chunks': k, 'C': c},
            'val_accuracy': acc, 'heldout': window_metrics(pred, te.labels, classes, te_kinds)}


#: the live costs a slip row holds (``lsn_ros.bench.models.slip_stream_cost`` keys)
COST_KEYS = ('bin', 'decision', 'engine', 'eager_bin')


def rounded_costs(cost: dict[str, Any]) -> dict[str, list[float]]:
    """``slip_stream_cost``'s ``bin``, ``decision``, ``engine``, ``eager_bin`` p50 / p99,
    each rounded to 4 decimals."""
    return {k: [round(v, 4) for v in cost[k]] for k in COST_KEYS}


def _train(bag: Path, name: str, cfg: dict[str, Any], out: Path, *, task: str,
           binning: BinningConfig, seed: int, epochs: int, val_frac: float, dataset: Any,
           progress: bool) -> float:
    """Train one candidate into ``out`` (CPU); its wall time (s)."""
    from . import train
    t1 = time.time()
    train.train_from_bags([bag], model=name, out=out, task=task, binning=binning,
                          model_kwargs=cfg['model_kwargs'], seed=seed, epochs=epochs,
                          recipe=cfg['recipe'] or None, val_frac=val_frac, device='cpu',
                          progress=progress, dataset=dataset)
    return time.time() - t1


def train_objects_candidate(index: int, name: str, cfg: dict[str, Any], *, bag: Path,
                            dataset: Any, binning: BinningConfig, parts: dict[str, Any],
                            seed: int, val_frac: float, epochs: int | None, work: Path,
                            keep_dir: Path | None, progress: bool) -> ObjectsCandidate:
    """Train objects candidate ``name`` (spec ``cfg``: ``model``, ``model_kwargs``,
    ``epochs``, ``recipe``) on ``dataset`` (read from ``bag``), the best validation
    epoch's weights kept; its row.

    Args:
        index: its position in the spec (names the checkpoint ``objects_<index>.pt``).
        parts: ``{'train', 'val', 'heldout'}`` tensor sets the accuracies are taken on.
        seed, val_frac: the training seed and the validation carve (as ``parts``).
        epochs: overrides ``cfg['epochs']`` when given.
        work: where the checkpoint is written; with ``keep_dir`` it is copied to
            ``keep_dir/objects_candidates/`` and the row names that copy.
    """
    from .checkpoint import load_checkpoint
    ep = epochs or cfg['epochs']
    out = work / f'objects_{index}.pt'
    wall = _train(bag, cfg['model'], cfg, out, task='objects', binning=binning, seed=seed,
                  epochs=ep, val_frac=val_frac, dataset=dataset, progress=progress)
    if keep_dir is not None:
        kept_ck = keep_dir / 'objects_candidates' / f'objects_{index}.pt'
        kept_ck.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(out, kept_ck)
        out = kept_ck
    ck = load_checkpoint(out)
    acc = {k: float((predict(ck.model, d.x) == d.labels).mean()) for k, d in parts.items()}
    row = ObjectsCandidate(
        model=name, registry_name=cfg['model'], epochs=ep,
        best_val_epoch=ck.provenance.get('best_val_epoch'), model_kwargs=cfg['model_kwargs'],
        recipe=ck.provenance.get('recipe') or cfg['recipe'],
        parameters=sum(p.numel() for p in ck.model.parameters()),
        train_accuracy=acc['train'], val_accuracy=acc['val'], heldout_accuracy=acc['heldout'],
        step_ms=step_cost_ms(ck.model), train_wall_s=round(wall, 1), path=str(out))
    print(f"objects {name}: train {acc['train'] * 100:.1f} %, val "
          f"{acc['val'] * 100:.1f} % (epoch {row.best_val_epoch}), "
          f"step p50 {row.step_ms[0]:.3f} ms, {wall:.0f} s", flush=True)
    return row


def train_slip_candidate(name: str, cfg: dict[str, Any], candidate: bool, *, bag: Path,
                         dataset: Any, binning: BinningConfig, val: Any, test: Any,
                         classes: Sequence[str], te_kinds: Sequence[str], rate: float,
                         stride: int, seed: int, val_frac: float, epochs: int | None,
                         work: Path, progress: bool) -> SlipCandidate:
    """Train slip model ``name`` (spec ``cfg``: ``model_kwargs``, ``epochs``, ``recipe``)
    on ``dataset`` (read from ``bag``) into ``work/slip_<name>.pt``; its row: window
    accuracy on ``val``, :func:`window_metrics` on ``test`` (``te_kinds``), the live
    cost at event ``rate`` and ``stride`` (4 windows)."""
    from .bench.models import slip_stream_cost
    from .checkpoint import load_checkpoint
    ep = epochs or cfg['epochs']
    out = work / f'slip_{name}.pt'
    wall = _train(bag, name, cfg, out, task='slip', binning=binning, seed=seed, epochs=ep,
                  val_frac=val_frac, dataset=dataset, progress=progress)
    ck = load_checkpoint(out)
    cost = slip_stream_cost(ck.model, rate=rate, windows=4, stride=stride)
    row = SlipCandidate(
        model=name, candidate=candidate, epochs=ep,
        best_val_epoch=ck.provenance.get('best_val_epoch'), model_kwargs=cfg['model_kwargs'],
        recipe=cfg['recipe'], parameters=sum(p.numel() for p in ck.model.parameters()),
        val_accuracy=window_metrics(predict(ck.model, val.x), val.labels,
                                    classes)['accuracy'],
        heldout=window_metrics(predict(ck.model, test.x), test.labels, classes, te_kinds),
        cost_ms=rounded_costs(cost), train_wall_s=round(wall, 1), path=str(out))
    print(f"slip {name}: val {row.val_accuracy * 100:.1f} %, held-out "
          f"{row.heldout['accuracy'] * 100:.1f} %, decision p99 "
          f"{row.cost_ms['decision'][1]:.3f} ms, {wall:.0f} s", flush=True)
    return row


# --------------------------------------------------------------------------- streaming
#: the goal of a streaming slip detector on a replayed stream: recall, false alarms per
#: stable window, onset -> alarm latency p50 / p99 (ms)
SLIP_GOAL = {'recall': 0.98, 'false_alarms_per_stable_window': 0.01, 'p50': 30.0,
             'p99': 60.0}
#: the keys :func:`stream_eval` keeps of ``evaluate_slip_stream`` (also per kind)
STREAM_KEYS = ('n_slip', 'detected', 'recall', 'latency_ms', 'stable_windows',
               'false_alarms', 'false_alarms_per_stable_window', 'false_alarms_per_minute',
               're_alarms')


def stream_eval(ckpt: str | Path, bag: str | Path, policy: dict[str, Any]) -> dict[str, Any]:
    """Checkpoint ``ckpt`` replayed on ``bag`` through the SlipEngine at ``policy``
    (``evaluate_slip_stream`` keyword arguments): its :data:`STREAM_KEYS`, the same per
    kind (``per_kind``), and ``policy``."""
    from .checkpoint import load_checkpoint
    from .evaluate import evaluate_slip_stream
    r = evaluate_slip_stream(load_checkpoint(ckpt), [bag], **policy)
    out = {k: r[k] for k in STREAM_KEYS}
    out['per_kind'] = {k: {kk: v[kk] for kk in STREAM_KEYS} for k, v in r['per_kind'].items()}
    out['policy'] = dict(policy)
    return out


def meets(r: dict[str, Any]) -> bool:
    """Whether stream result ``r`` (:func:`stream_eval`) meets every :data:`SLIP_GOAL`."""
    lat = r['latency_ms']
    return (r['recall'] is not None and r['recall'] >= SLIP_GOAL['recall'] and
            (r['false_alarms_per_stable_window'] or 0.0) <=
            SLIP_GOAL['false_alarms_per_stable_window'] and lat['p50'] is not None and
            lat['p50'] <= SLIP_GOAL['p50'] and lat['p99'] <= SLIP_GOAL['p99'])


def policy_key(r: dict[str, Any]) -> tuple:
    """Order of stream results (smallest first): goals met first, then fewest errors
    (missed slips + false alarms), then the latency p99 and p50, then fewer decisions
    (larger stride)."""
    lat = r['latency_ms']
    errors = (r['n_slip'] - r['detected']) + r['false_alarms']
    return (not meets(r), errors, lat['p99'] if lat['p99'] is not None else 1e9,
            lat['p50'] if lat['p50'] is not None else 1e9, -r['policy']['stride'])
