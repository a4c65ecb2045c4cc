r"""Paired comparison of a model against a baseline (the linear anchor) on the same rounds.

``lsn-ros crossval`` records (``crossval_*.json``) name the split that each round tested on
by the dataset, its size and class subset, the number of rounds, the test fraction, the
split seed and the round index (:func:`lsn_ros.datasets.stratified_splits` is a function
of these). Two records' rounds *pair* when all of these agree and the round's test part has
the same size: then the model and the baseline were scored on the very same test samples,
and the per-round difference cancels the round-to-round spread of the split.

For the paired differences :math:`d_i` (model − baseline, percentage points) of
:math:`n` rounds:

.. math::

    \bar d \pm t_{1 - \alpha/2,\, n-1} \, s_d / \sqrt{n}

is the paired t interval (:math:`s_d` the sample standard deviation, ddof 1), and the
paired bootstrap interval is the :math:`\alpha/2` and :math:`1 - \alpha/2` quantiles of
the mean over ``n_boot`` resamples of the rounds with replacement (seeded, so the same
records give the same interval).

    lsn-ros compare MODEL.json [MODEL_SEED1.json ...] --against ANCHOR.json [...] [--json OUT]
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
import json
import math
from pathlib import Path
import sys
from typing import Any, NamedTuple, Sequence, TextIO

import numpy as np

#: rounds the evidence rule asks of a paired comparison (two split seeds × 5 rounds)
MIN_ROUNDS = 10
#: record keys that together name the splits a crossval run drew
SPLIT_KEYS = ('dataset', 'n_samples', 'n_classes', 'class_subset', 'train_per_class',
              'splits', 'test_frac', 'seed')
#: a per-round difference smaller than this (points) is a tie
TIE_POINTS = 1e-9


class PairingError(ValueError):
    """Records whose rounds do not pair (other splits, missing rounds, mixed models)."""


class PairedRound(NamedTuple):
    """One round scored by both records.

    Attributes:
        seed: split seed of the round's crossval run.
        round: 0-based round index within that run.
        n_test: test samples of the round (one sample = ``100 / n_test`` points).
        model: the model's test accuracy, percent.
        baseline: the baseline's test accuracy on the same test part, percent.
        diff: ``model - baseline``, percentage points.
    """

    seed: int
    round: int
    n_test: int
    model: float
    baseline: float
    diff: float


@dataclass(frozen=True)
class PairedComparison:
    """The paired comparison of :func:`compare_records` (all numbers in percent/points).

    ``t_low``/``t_high`` and ``boot_low``/``boot_high`` are ``None`` with fewer than two
    rounds. ``meets_round_rule`` says whether there are at least :data:`MIN_ROUNDS`.
    """

    model: str
    baseline: str
    dataset: str
    model_files: tuple[str, ...]
    baseline_files: tuple[str, ...]
    rounds: tuple[PairedRound, ...]
    n: int
    mean: float
    sd: float
    confidence: float
    t_crit: float | None
    t_low: float | None
    t_high: float | None
    n_boot: int
    boot_seed: int
    boot_low: float | None
    boot_high: float | None
    wins: int
    ties: int
    losses: int
    meets_round_rule: bool

    @property
    def seeds(self) -> list[int]:
        """The split seeds the rounds come from, sorted."""
        return sorted({r.seed for r in self.rounds})

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (rounds as dicts, plus ``seeds`` and ``min_rounds``)."""
        d = asdict(self)
        d['rounds'] = [r._asdict() for r in self.rounds]
        d.update(seeds=self.seeds, min_rounds=MIN_ROUNDS, units='percent / points')
        return d


def split_identity(rep: dict[str, Any]) -> tuple[Any, ...]:
    """The values of :data:`SPLIT_KEYS` in a crossval record as a hashable tuple of JSON
    strings (a missing key reads as ``null``); equal tuples mean the same splits."""
    return tuple(json.dumps(rep.get(k), sort_keys=True) for k in SPLIT_KEYS)


def _describe(rep: dict[str, Any]) -> str:
    return (f'{rep.get("dataset")}, {rep.get("n_samples")} samples, {rep.get("splits")} '
            f'rounds of test fraction {rep.get("test_frac")}, split seed {rep.get("seed")}')


def _rounds_of(name: str, rep: dict[str, Any]) -> dict[int, tuple[float, int]]:
    """``{round index: (test accuracy fraction, n_test)}`` of a record.

    Raises:
        PairingError: if the record's per-round lists disagree or repeat a round.
    """
    acc, rnds = rep.get('accuracy_per_split') or [], rep.get('rounds') or []
    if len(acc) != len(rnds):
        raise PairingError(f'{name}: {len(acc)} accuracies but {len(rnds)} rounds; not a '
                           'complete crossval record (rerun or --merge its parts)')
    out = {int(r['round']): (float(a), int(r['n_test'])) for r, a in zip(rnds, acc)}
    if len(out) != len(rnds):
        raise PairingError(f'{name}: a round appears twice; merge parts with crossval --merge')
    return out


def pair_rounds(models: Sequence[tuple[str, dict[str, Any]]],
                baselines: Sequence[tuple[str, dict[str, Any]]]) -> list[PairedRound]:
    """Pair every round of the model records with the baseline's round on the same split.

    Args:
        models: ``(name, crossval record)`` of one model, e.g. one per split seed.
        baselines: ``(name, crossval record)`` of the baseline; each model record needs one
            with the same :func:`split_identity` that holds all of its rounds (extra
            baseline rounds are unused).

    Returns:
        The paired rounds, ordered by (seed, round).

    Raises:
        PairingError: with one line saying what does not pair and what to give instead.
    """
    if not models or not baselines:
        raise PairingError('give at least one model record and one --against record')
    for side in (models, baselines):
        names = {rep.get('model') for _, rep in side}
        if len(names) > 1:
            raise PairingError(f'records of different models on one side: {sorted(names)}; '
                               'compare one model against one baseline')
    datasets = {rep.get('dataset') for _, rep in models}
    if len(datasets) > 1:
        raise PairingError(f'model records on different datasets {sorted(datasets)}; '
                           'compare one dataset at a time')
    by_split: dict[tuple[Any, ...], tuple[str, dict[int, tuple[float, int]]]] = {}
    for name, rep in baselines:
        key = split_identity(rep)
        if key in by_split:
            raise PairingError(f'{by_split[key][0]} and {name} cover the same splits; give '
                               'one baseline record per split seed')
        by_split[key] = (name, _rounds_of(name, rep))
    out, seen = [], set()
    for name, rep in models:
        key = split_identity(rep)
        if key not in by_split:
            raise PairingError(f'{name} ({_describe(rep)}) has no --against record on the '
                               'same splits; give the baseline run with the same dataset '
                               'and --seed')
        bname, base = by_split[key]
        for r, (acc, n_test) in sorted(_rounds_of(name, rep).items()):
            if (rep['seed'], r) in seen:
                raise PairingError(f'{name}: split seed {rep["seed"]} round {r} is given '
                                   'twice')
            seen.add((rep['seed'], r))
            if r not in base:
                raise PairingError(f'{name} round {r} (split seed {rep["seed"]}) is missing '
                                   f'from {bname}; run those rounds of the baseline')
            if base[r][1] != n_test:
                raise PairingError(f'{name} round {r} tests {n_test} samples but {bname} '
                                   f'{base[r][1]}; not the same test part')
            out.append(PairedRound(int(rep['seed']), r, n_test, 100 * acc, 100 * base[r][0],
                                   100 * (acc - base[r][0])))
    return sorted(out, key=lambda p: (p.seed, p.round))


def t_interval(d: Sequence[float], confidence: float = 0.95
               ) -> tuple[float, float, float] | None:
    """Paired t interval of the mean of ``d``: ``(t_crit, low, high)``; ``None`` if
    fewer than two values."""
    from scipy import stats
    d = np.asarray(d, dtype=np.float64)
    if d.size < 2:
        return None
    t_crit = float(stats.t.ppf(0.5 + confidence / 2, d.size - 1))
    half = t_crit * float(np.std(d, ddof=1)) / math.sqrt(d.size)
    m = float(d.mean())
    return t_crit, m - half, m + half


def bootstrap_interval(d: Sequence[float], *, n_boot: int = 10_000, seed: int = 0,
                       confidence: float = 0.95) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the mean of ``d`` (``n_boot`` resamples of the
    rounds with replacement, ``numpy.random.default_rng(seed)``); ``None`` if fewer than
    two values."""
    d = np.asarray(d, dtype=np.float64)
    if d.size < 2:
        return None
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(int(n_boot), d.size))].mean(axis=1)
    lo, hi = np.quantile(means, [0.5 - confidence / 2, 0.5 + confidence / 2])
    return float(lo), float(hi)


def compare_records(models: Sequence[tuple[str, dict[str, Any]]],
                    baselines: Sequence[tuple[str, dict[str, Any]]], *,
                    confidence: float = 0.95, n_boot: int = 10_000,
                    boot_seed: int = 0) -> PairedComparison:
    """The paired comparison of a model's crossval records against a baseline's.

    Args:
        models, baselines: ``(name, record)`` pairs, as :func:`pair_rounds` takes them.
        confidence: level of both intervals (0.95).
        n_boot: bootstrap resamples; boot_seed: their generator's seed.

    Raises:
        PairingError: if the rounds do not pair (:func:`pair_rounds`).
    """
    rounds = pair_rounds(models, baselines)
    d = [r.diff for r in rounds]
    t = t_interval(d, confidence)
    b = bootstrap_interval(d, n_boot=n_boot, seed=boot_seed, confidence=confidence)
    return PairedComparison(
        model=str(models[0][1].get('model')), baseline=str(baselines[0][1].get('model')),
        dataset=str(models[0][1].get('dataset')),
        model_files=tuple(n for n, _ in models), baseline_files=tuple(n for n, _ in baselines),
        rounds=tuple(rounds), n=len(d), mean=float(np.mean(d)),
        sd=float(np.std(d, ddof=1)) if len(d) > 1 else 0.0, confidence=confidence,
        t_crit=t[0] if t else None, t_low=t[1] if t else None, t_high=t[2] if t else None,
        n_boot=int(n_boot), boot_seed=int(boot_seed),
        boot_low=b[0] if b else None, boot_high=b[1] if b else None,
        wins=sum(x > TIE_POINTS for x in d), ties=sum(abs(x) <= TIE_POINTS for x in d),
        losses=sum(x < -TIE_POINTS for x in d), meets_round_rule=len(d) >= MIN_ROUNDS)


def load_records(paths: Sequence[str | Path]) -> list[tuple[str, dict[str, Any]]]:
    """``(file name, record)`` of each crossval JSON.

    Raises:
        PairingError: if a file is missing, not JSON, or not a crossval record.
    """
    out = []
    for p in paths:
        try:
            rep = json.loads(Path(p).read_text())
        except (OSError, ValueError) as exc:
            raise PairingError(f'cannot read {p}: {exc}') from None
        if not isinstance(rep, dict) or 'accuracy_per_split' not in rep or 'rounds' not in rep:
            raise PairingError(f'{p} is not a crossval record (lsn-ros crossval --json)')
        out.append((Path(p).name, rep))
    return out


def precheck_against(paths: Sequence[str | Path], **split: Any) -> None:
    """Refuse baseline records before a run whose rounds they cannot pair.

    Args:
        paths: the baseline's crossval JSON files.
        **split: the split keys the coming run is known to have (e.g. ``seed``,
            ``splits``, ``test_frac``); one record must agree on all of them.

    Raises:
        PairingError: if a file is unreadable or no record has those split keys.
    """
    recs = load_records(paths)
    if split and not any(all(rep.get(k) == v for k, v in split.items()) for _, rep in recs):
        want = ', '.join(f'{k} {v}' for k, v in split.items())
        raise PairingError(f'none of {[n for n, _ in recs]} has {want}; give the baseline '
                           'run on the same splits')


def _iv(lo: float | None, hi: float | None) -> str:
    return 'n/a (one round)' if lo is None else f'[{lo:+.2f}, {hi:+.2f}]'


def format_table(c: PairedComparison) -> str:
    """The comparison as a Markdown table of the rounds plus a summary line."""
    pct = round(100 * c.confidence)
    seeds = ', '.join(str(s) for s in c.seeds)
    lines = [f'{c.model} − {c.baseline} on {c.dataset}: {c.n} paired round'
             + 's' * (c.n != 1) + ' (split seeds '
             f'{seeds})' + ('' if c.meets_round_rule else
                            f'; fewer than the {MIN_ROUNDS} the evidence rule asks'),
             '', f'| split seed | round | n_test | {c.model} % | {c.baseline} % | '
             'difference (points) |', '|---|---|---|---|---|---|']
    lines += [f'| {r.seed} | {r.round} | {r.n_test} | {r.model:.2f} | {r.baseline:.2f} | '
              f'{r.diff:+.2f} |' for r in c.rounds]
    t = ('' if c.t_crit is None else f', t_{{{0.5 + c.confidence / 2:g},{c.n - 1}}} = '
         f'{c.t_crit:.3f}')
    lines += ['', f'mean {c.mean:+.2f} points (sd {c.sd:.2f}{t}); {pct} % paired t interval '
              f'{_iv(c.t_low, c.t_high)}; {pct} % paired bootstrap interval '
              f'{_iv(c.boot_low, c.boot_high)} ({c.n_boot} resamples, seed {c.boot_seed}); '
              f'wins / ties / losses {c.wins} / {c.ties} / {c.losses}']
    return '\n'.join(lines)


def report_against(name: str, rep: dict[str, Any], against: Sequence[str | Path], *,
                   out: TextIO | None = None, prog: str = 'lsn-ros crossval') -> int:
    """Print the paired comparison of one fresh record against ``against`` to ``out``
    (default stdout). Returns the exit code: 0, or 2 after a one-line error on stderr if
    they do not pair."""
    try:
        c = compare_records([(name, rep)], load_records(against))
    except PairingError as exc:
        print(f'{prog}: error: no paired comparison: {exc}', file=sys.stderr)
        return 2
    print(format_table(c), file=out or sys.stdout)
    return 0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument('models', nargs='+', metavar='MODEL.json',
                   help='crossval records of the model (e.g. one per split seed)')
    p.add_argument('--against', nargs='+', required=True, metavar='BASELINE.json',
                   help='crossval records of the baseline on the same splits')
    p.add_argument('--bootstrap', type=int, default=10_000, metavar='B',
                   help='bootstrap resamples (10000)')
    p.add_argument('--boot-seed', type=int, default=0, help='bootstrap seed (0)')
    p.add_argument('--confidence', type=float, default=0.95, help='interval level (0.95)')
    p.add_argument('--json', default=None, metavar='OUT', help='also write the comparison')


def run(args: argparse.Namespace) -> int:
    if not 0 < args.confidence < 1 or args.bootstrap < 1:
        print('lsn-ros compare: error: --confidence must be in (0, 1) and --bootstrap >= 1',
              file=sys.stderr)
        return 2
    try:
        c = compare_records(load_records(args.models), load_records(args.against),
                            confidence=args.confidence, n_boot=args.bootstrap,
                            boot_seed=args.boot_seed)
    except PairingError as exc:
        print(f'lsn-ros compare: error: {exc}', file=sys.stderr)
        return 2
    print(format_table(c))
    if args.json:
        Path(args.json).write_text(json.dumps(c.to_dict(), indent=1))
        print(f'-> {args.json}')
    return 0
