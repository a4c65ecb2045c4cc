"""The shipped early slip detector (``models/slip.pt``): training, operating point, card.

A Hybrid_SRM_FC on short windows (``window`` bins of 1 ms) trained on the randomised
synthetic sensor (``lsn_ros.data.synth.MODERATE`` ranges; ``RANDOMISED`` is the wider
set), as the streaming SlipEngine sees
them (:func:`window_set`): windows ending before the event (stable), after a stable
disturbance from its very start (hard negatives) and after a slip onset from ``d_min``
bins on (slip). The alarm policy (stride, debounce or CUSUM, thresholds) is picked on
validation streams carved from the training seed (nominal and randomised sensors,
:mod:`lsn_ros.slip_curve`) at a budget of :data:`GOAL`'s false alarms per 100 stable
windows; the held-out seed is judged once at the end, on the nominal sensor and at every
robustness corner. :func:`run` does it all; :func:`write_card` writes the card again from
the run's record.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
import platform
import shutil
import time
from typing import Any, Sequence, TYPE_CHECKING

import numpy as np
import torch

from . import slip_curve as sc
from .default_models import make_portable, onset_window_set
from .modelcard import slip_early_card

if TYPE_CHECKING:
    from .checkpoint import Checkpoint
    from .data.binning import BinningConfig

#: the recipe of the shipped detector (the script's defaults)
RECIPE = {
    'train_seed': 1, 'val_seed': 3, 'test_seed': 2, 'per_class': 400, 'val_frac': 0.1,
    'val_nominal_per_class': 30, 'test_per_class': 50, 'robust_per_class': 20, 'seed': 0,
    'window': 40, 'decision': 'window', 'epochs': 50, 'ranges': 'MODERATE',
    'model': 'hybrid_srm_fc',
    'model_kwargs': {'hidden': 64, 'target_true': 80, 'target_false': 5, 'psi': 2.0},
    'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'spike_drop': 0.0, 'time_shift': 0},
    'windows': {'n_before': 3, 'n_after': 8, 'd_min': 3, 'd_early': 25},
    'strides': [1, 2, 5],
}
#: its goals: recall and false alarms per 100 stable windows (held-out nominal stream,
#: and at every robustness corner), onset -> alarm latency p50 / p99 (ms)
GOAL = {'recall': 0.99, 'false_alarms_per_100_windows': 1.0, 'p50': 30.0, 'p99': 60.0,
        'robust_recall': 0.97, 'robust_false_alarms_per_100_windows': 2.0}
#: the keys of a curve row the record keeps (:func:`brief`)
BRIEF_KEYS = ('label', 'point', 'recall', 'detected', 'n_slip', 'false_alarms',
              'stable_windows', 'false_alarms_per_stable_window', 'latency_ms')


def window_set(episodes: Sequence[Any], binning: BinningConfig, *, window: int, min_age: int,
               seed: int, n_before: int, n_after: int, d_min: int, d_early: int,
               prefixes: Sequence[int] | None = None) -> Any:
    """Training windows of ``episodes`` (:func:`lsn_ros.data.dataset.onset_windows`),
    classes ``['slip', 'stable']``: ``slip`` after a slip onset (``d >= d_min``),
    ``stable`` before any event and after a stable disturbance (from ``d = 0``: its first
    bins are the hard negatives). With ``prefixes``: whole windows labelled after each
    of those prefix lengths too (``y_steps``, for ``step_loss='prefix'``)."""
    return onset_window_set(episodes, binning, ['slip', 'stable'], n_bins=window, seed=seed,
                            n_before=n_before, n_after=n_after, d_min=d_min,
                            d_early=d_early, min_age=min_age, prefixes=prefixes)


def _min_age(r: dict[str, Any]) -> int:
    return r['window'] if r['decision'] == 'window' else r['window'] // 2


def prefixes(r: dict[str, Any]) -> list[int] | None:
    """The prefix lengths recipe ``r`` takes a loss after (``prefix_every``: every that
    many bins of the ages a ``'stream'`` decision is made at, ``W/2 .. W``, ``W``
    included), or None (the loss on whole windows).

    Raises:
        ValueError: ``prefix_every`` with ``decision='window'`` (which decides on whole
            windows only), or below 1.
    """
    k = r.get('prefix_every')
    if not k:
        return None
    if r['decision'] != 'stream' or int(k) < 1:
        raise ValueError(f"prefix_every {k} needs decision 'stream' and a step >= 1 (got "
                         f"decision {r['decision']!r})")
    w = r['window']
    return sorted(set(range(w, _min_age(r) - 1, -int(k))))


def _train_recipe(r: dict[str, Any]) -> dict[str, Any]:
    return {**r['recipe'], 'step_loss': 'prefix'} if prefixes(r) else dict(r['recipe'])


def _bag(path: Path, episodes: Sequence[Any], spec: Any) -> Path:
    from .data import synth
    return synth.write_slip_bag(path, episodes, gap_ns=int(spec.gap_s * 1e9),
                                packet_ns=2 * spec.bin_ns)


def make_data(r: dict[str, Any], work: Path) -> tuple[Any, Any, list[Path], Path]:
    """``(training windows, binning, validation bags [randomised, nominal], held-out
    nominal bag)`` of recipe ``r``; bags written under ``work``. The randomised
    validation episodes are the training seed's carved-out ones, drawn over
    ``r['val_ranges']`` when it names other ranges than ``r['ranges']`` (training wider
    than the sensors the operating point is picked for)."""
    from . import datasets
    from .data import synth
    from .data.layout import neutouch
    spec = synth.SlipSpec(per_class=r['per_class'], sensor=getattr(synth, r['ranges']))
    binning = dataclasses.replace(datasets.binning_for('slip'), n_taxels=78,
                                  n_bins=r['window'])
    eps = synth.generate_slip(spec, r['train_seed'])
    labels = np.array([0 if e.label == 'slip' else 1 for e in eps])
    a, b = datasets.carve_validation(labels, r['val_frac'], r['seed'])
    val_eps, val_spec = eps, spec
    if r.get('val_ranges') not in (None, r['ranges']):
        # the same seed and carve, the episodes drawn over the validation ranges instead
        val_spec = dataclasses.replace(spec, sensor=getattr(synth, r['val_ranges']))
        val_eps = synth.generate_slip(val_spec, r['train_seed'])
    tr = window_set([eps[i] for i in a], binning, window=r['window'], min_age=_min_age(r),
                    seed=r['seed'], prefixes=prefixes(r), **r['windows'])
    tr.layout = neutouch(2)
    tr.sources = [{'generator': f"lsn_ros.data.synth.generate_slip ({r['ranges']})",
                   'seed': r['train_seed'], 'per_class': r['per_class'],
                   'episodes': [int(i) for i in a]}]
    nominal = synth.SlipSpec(per_class=r['val_nominal_per_class'])
    val = [_bag(work / 'val_randomised', [val_eps[i] for i in b], val_spec),
           _bag(work / 'val_nominal', synth.generate_slip(nominal, r['val_seed']), nominal)]
    test_spec = synth.SlipSpec(per_class=r['test_per_class'])
    test = _bag(work / 'test_nominal', synth.generate_slip(test_spec, r['test_seed']),
                test_spec)
    return tr, binning, val, test


def is_default(r: dict[str, Any]) -> bool:
    """Whether recipe ``r`` is :data:`RECIPE` (options left unset count as their
    defaults: no ``val_ranges``, ``prefix_every`` or ``init_seed``)."""
    unset = {'val_ranges': None, 'prefix_every': None, 'init_seed': None}
    return {**unset, **RECIPE} == {**unset, **r}


def brief(row: dict[str, Any]) -> dict[str, Any]:
    """The :data:`BRIEF_KEYS` a curve row has."""
    return {k: row[k] for k in BRIEF_KEYS if k in row}


def heldout_windows(ck: Checkpoint, r: dict[str, Any]) -> dict[str, Any]:
    """Window accuracy of ``ck`` on training-style windows of the held-out nominal seed
    (the card's ``heldout_synthetic_accuracy``): ``accuracy``, ``n``, ``slip_recall``,
    ``stable_called_slip``."""
    from .data import synth
    eps = synth.generate_slip(synth.SlipSpec(per_class=r['test_per_class']), r['test_seed'])
    ds = window_set(eps, ck.binning, window=r['window'], min_age=_min_age(r),
                    seed=r['seed'] + 7, **r['windows'])
    with torch.no_grad():
        out = ck.model.running_output(ck.model(ds.x.float()), r['window'])
        pred = out.scores.argmax(1)
    slip = ds.y == 0
    return {'accuracy': float((pred == ds.y).float().mean()), 'n': int(len(ds.y)),
            'slip_recall': float((pred[slip] == 0).float().mean()),
            'stable_called_slip': float((pred[~slip] == 0).float().mean())}


def write_card(out_dir: Path, info: dict[str, Any]) -> None:
    """``out_dir/slip.md`` from the run's record ``info`` and ``out_dir/slip.pt``."""
    from .checkpoint import load_checkpoint
    dst = out_dir / 'slip.pt'
    ck = load_checkpoint(dst)
    (out_dir / 'slip.md').write_text(slip_early_card(info, ck, dst,
                                                     heldout_windows(ck, info['recipe'])))


def _train(r: dict[str, Any], tr: Any, binning: BinningConfig, ckpt: Path,
           trained: Path | None) -> float:
    """Train recipe ``r`` on ``tr`` into ``ckpt`` (or copy ``trained``, a checkpoint of
    the same recipe); the training wall time (s; ``trained``'s recorded one)."""
    from . import train
    from .checkpoint import load_checkpoint
    t1 = time.time()
    if trained is not None:
        shutil.copyfile(trained, ckpt)
        return load_checkpoint(ckpt).provenance.get('wall_time_s', 0.0)
    train.train_from_bags([], model=r['model'], out=ckpt, task='slip', binning=binning,
                          model_kwargs=r['model_kwargs'], seed=r.get('init_seed', r['seed']),
                          epochs=r['epochs'], recipe=_train_recipe(r), val_frac=0.0,
                          device='cpu', progress=False, dataset=tr)
    return time.time() - t1


def _pick(ck: Checkpoint, val: list[Path], r: dict[str, Any]
          ) -> tuple[list[dict[str, Any]], dict[str, Any], Any]:
    """The operating curve on the validation bags and its pick within :data:`GOAL`
    (else the best recall at any false-alarm rate): ``(rows, pick, point)``."""
    rows = sc.operating_curve(ck, val, sc.default_grid(r['strides']), decision=r['decision'])
    pick = sc.pick_operating_point(rows, budget=GOAL['false_alarms_per_100_windows'] / 100,
                                   min_recall=GOAL['recall'])
    if pick is None:
        pick = sc.pick_operating_point(rows, budget=1.0, min_recall=0.0)
    print('validation curve:\n' + '\n'.join(sc.format_curve(rows, pick)), flush=True)
    return rows, pick, sc.OperatingPoint(**pick['point'])


def _stream_line(v: dict[str, Any]) -> str:
    return (f"recall {v['detected']}/{v['n_slip']}, false alarms "
            f"{v['false_alarms']}/{v['stable_windows']}, p50/p99 "
            f"{v['latency_ms']['p50']}/{v['latency_ms']['p99']}")


def _judge(ck: Checkpoint, point: Any, val: list[Path], test: Path, r: dict[str, Any],
           work: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The pick on each validation bag alone (logged), on the held-out nominal bag and
    at every robustness corner of the held-out seed: ``(held, robust)``."""
    from .data import synth
    from .evaluate import evaluate_slip_stream
    for bag in val:
        v = evaluate_slip_stream(ck, [bag], stride=point.stride, decision=r['decision'],
                                 policy=point.make_policy())
        print(f"  {bag.name}: {_stream_line(v)}", flush=True)
    held = evaluate_slip_stream(ck, [test], stride=point.stride, decision=r['decision'],
                                policy=point.make_policy())
    print(f"held-out nominal: {_stream_line(held)}", flush=True)
    robust = sc.robustness_table(ck, point, per_class=r['robust_per_class'],
                                 corners=sc.robustness_corners(getattr(synth, r['ranges'])),
                                 seed=r['test_seed'], decision=r['decision'], work=work)
    print('robustness (held-out seed):\n' + '\n'.join(sc.format_robustness(robust)),
          flush=True)
    return held, robust


def _record(r: dict[str, Any], rows: list[dict[str, Any]], pick: dict[str, Any],
            held: dict[str, Any], robust: list[dict[str, Any]], n_windows: int,
            wall: float, plot: str) -> dict[str, Any]:
    """The run's record (``docs/results/slip_early.json``)."""
    from .data import synth
    return {'recipe': r, 'script_defaults': is_default(r), 'goal': GOAL, 'pick': brief(pick),
            'validation_front': [brief(x) for x in sc.pareto_front(rows)],
            'n_points': len(rows),
            'heldout_nominal': {k: held[k] for k in (
                'recall', 'detected', 'n_slip', 'false_alarms', 'stable_windows',
                'false_alarms_per_stable_window', 'latency_ms', 'per_kind')},
            'robustness': robust,
            'training_ranges': {'name': r['ranges'],
                                **dataclasses.asdict(getattr(synth, r['ranges']))},
            'train_windows': n_windows, 'train_wall_s': round(wall, 1),
            'machine': {'cpu': platform.processor() or platform.machine(),
                        'threads': torch.get_num_threads(),
                        'load_average': [round(v, 2) for v in os.getloadavg()]},
            'plot': plot}


def run(out_dir: Path, work: Path, r: dict[str, Any], keep: Path | None,
        trained: Path | None = None, *, root: Path) -> dict[str, Any]:
    """Train recipe ``r`` (or take ``trained``), pick its operating point, judge it, and
    ship ``out_dir/slip.pt`` (the point recorded, provenance portable) with its card.

    Args:
        work: a scratch folder for the bags and the checkpoint.
        keep: also keep the checkpoint and the curve (``curve.json``) here.
        root: the project root: the curve plot goes to ``root/docs/plots/slip_curve.png``
            and the record to ``root/docs/results/slip_early.json``.

    Returns:
        The record.
    """
    from .checkpoint import load_checkpoint
    t0 = time.time()
    tr, binning, val, test = make_data(r, work)
    print(f'slip data: {len(tr)} training windows, {time.time() - t0:.0f} s', flush=True)
    ckpt = work / 'slip.pt'
    wall = _train(r, tr, binning, ckpt, trained)
    print(f'slip training: {wall:.0f} s', flush=True)
    ck = load_checkpoint(ckpt)
    rows, pick, point = _pick(ck, val, r)
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ckpt, keep / 'slip.pt')
        (keep / 'curve.json').write_text(json.dumps(rows, default=str))
    held, robust = _judge(ck, point, val, test, r, work)
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / 'slip.pt'
    shutil.copyfile(ckpt, dst)
    sc.record_point(dst, r['decision'], point)
    make_portable(dst, rename_sources=False)
    plot = sc.plot_curve(rows, root / 'docs' / 'plots' / 'slip_curve.png', picked=pick,
                         title='slip.pt on validation streams')
    info = _record(r, rows, pick, held, robust, len(tr), wall, str(plot.relative_to(root)))
    (root / 'docs' / 'results' / 'slip_early.json').write_text(
        json.dumps(info, indent=1, default=str))
    write_card(out_dir, info)
    print(f"slip: shipped {dst} with {point.label()}", flush=True)
    return info
