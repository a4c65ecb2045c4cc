#!/usr/bin/env python3
"""Train the shipped early slip detector (``models/slip.pt``) and write its card.

A Hybrid_SRM_FC on short windows (``--window`` bins of 1 ms) trained on the randomised
synthetic sensor (``lsn_ros.data.synth.RANDOMISED``), as the streaming SlipEngine sees
them: windows ending before the event (stable), after a stable disturbance from its very
start (hard negatives) and after a slip onset from ``--d-min`` bins on (slip). The alarm
policy (stride, debounce or CUSUM, thresholds) is picked on validation streams carved from
the training seed (nominal and randomised sensors, :mod:`lsn_ros.slip_curve`) at a budget
of 1 false alarm per 100 stable windows; the held-out seed is judged once at the end, on
the nominal sensor and at every robustness corner.

Usage: ``python scripts/train_slip_early.py [--out models] [--keep DIR]``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
from pathlib import Path
import platform
import shutil
import sys
import tempfile
import time

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'scripts'))

RECIPE = {
    'train_seed': 1, 'val_seed': 3, 'test_seed': 2, 'per_class': 400, 'val_frac': 0.1,
    'val_nominal_per_class': 30, 'test_per_class': 50, 'robust_per_class': 20, 'seed': 0,
    'window': 40, 'decision': 'window', 'epochs': 20, 'ranges': 'RANDOMISED',
    'model': 'hybrid_srm_fc',
    'model_kwargs': {'hidden': 32, 'target_true': 80, 'target_false': 5, 'psi': 2.0},
    'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'spike_drop': 0.0, 'time_shift': 0},
    'windows': {'n_before': 3, 'n_after': 8, 'd_min': 3, 'd_early': 25},
    'strides': [1, 2, 5],
}
GOAL = {'recall': 0.99, 'false_alarms_per_100_windows': 1.0, 'p50': 30.0, 'p99': 60.0,
        'robust_recall': 0.97, 'robust_false_alarms_per_100_windows': 2.0}


def window_set(episodes, binning, *, window: int, min_age: int, seed: int, n_before: int,
               n_after: int, d_min: int, d_early: int):
    """Training windows of ``episodes`` (:func:`lsn_ros.data.dataset.onset_windows`):
    ``slip`` after a slip onset (``d >= d_min``), ``stable`` before any event and after a
    stable disturbance (from ``d = 0``: its first bins are the hard negatives)."""
    from train_default_models import onset_window_set
    return onset_window_set(episodes, binning, ['slip', 'stable'], n_bins=window, seed=seed,
                            n_before=n_before, n_after=n_after, d_min=d_min,
                            d_early=d_early, min_age=min_age)


def _bag(path: Path, episodes, spec) -> Path:
    from lsn_ros.data import synth
    return synth.write_slip_bag(path, episodes, gap_ns=int(spec.gap_s * 1e9),
                                packet_ns=2 * spec.bin_ns)


def make_data(r: dict, work: Path):
    """Training windows, the validation bags and the held-out nominal bag."""
    from lsn_ros import datasets
    from lsn_ros.data import synth
    from lsn_ros.data.layout import neutouch
    from lsn_ros.datasets import carve_validation
    spec = synth.SlipSpec(per_class=r['per_class'], sensor=getattr(synth, r['ranges']))
    binning = dataclasses.replace(datasets.binning_for('slip'), n_taxels=78,
                                  n_bins=r['window'])
    eps = synth.generate_slip(spec, r['train_seed'])
    labels = np.array([0 if e.label == 'slip' else 1 for e in eps])
    a, b = carve_validation(labels, r['val_frac'], r['seed'])
    min_age = r['window'] if r['decision'] == 'window' else r['window'] // 2
    tr = window_set([eps[i] for i in a], binning, window=r['window'], min_age=min_age,
                    seed=r['seed'], **r['windows'])
    tr.layout = neutouch(2)
    tr.sources = [{'generator': 'lsn_ros.data.synth.generate_slip (RANDOMISED)',
                   'seed': r['train_seed'], 'per_class': r['per_class'],
                   'episodes': [int(i) for i in a]}]
    nominal = synth.SlipSpec(per_class=r['val_nominal_per_class'])
    val = [_bag(work / 'val_randomised', [eps[i] for i in b], spec),
           _bag(work / 'val_nominal', synth.generate_slip(nominal, r['val_seed']), nominal)]
    test_spec = synth.SlipSpec(per_class=r['test_per_class'])
    test = _bag(work / 'test_nominal', synth.generate_slip(test_spec, r['test_seed']),
                test_spec)
    return tr, binning, val, test


def portable(path: Path) -> None:
    """Drop this machine's host name and temporary paths from the checkpoint's
    provenance (weights, config and the rest unchanged; re-saved atomically)."""
    import re
    from lsn_ros.checkpoint import load_checkpoint, save_checkpoint
    ck = load_checkpoint(path)
    prov = dict(ck.provenance)
    prov['command'] = re.sub(r'(?:/tmp|/root|/home)/\S*', '<tmp>', prov.get('command', ''))
    prov.pop('host', None)
    save_checkpoint(path, model=ck.model, classes=ck.classes, binning=ck.binning,
                    layout=ck.layout, location_order=ck.location_order, provenance=prov)


def _brief(row: dict) -> dict:
    keep = ('label', 'point', 'recall', 'detected', 'n_slip', 'false_alarms',
            'stable_windows', 'false_alarms_per_stable_window', 'latency_ms')
    return {k: row[k] for k in keep if k in row}


def run(out_dir: Path, work: Path, r: dict, keep: Path | None,
        trained: Path | None = None) -> dict:
    from lsn_ros import slip_curve as sc, train
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.evaluate import evaluate_slip_stream
    t0 = time.time()
    tr, binning, val, test = make_data(r, work)
    print(f'slip data: {len(tr)} training windows, {time.time() - t0:.0f} s', flush=True)
    ckpt = work / 'slip.pt'
    t1 = time.time()
    if trained is not None:   # the same recipe, trained by an earlier run (--keep)
        shutil.copyfile(trained, ckpt)
    else:
        train.train_from_bags([], model=r['model'], out=ckpt, task='slip', binning=binning,
                              model_kwargs=r['model_kwargs'], seed=r['seed'],
                              epochs=r['epochs'], recipe=r['recipe'], val_frac=0.0,
                              device='cpu', progress=False, dataset=tr)
    wall = time.time() - t1 if trained is None else \
        load_checkpoint(ckpt).provenance.get('wall_time_s', 0.0)
    print(f'slip training: {wall:.0f} s', flush=True)
    ck = load_checkpoint(ckpt)
    rows = sc.operating_curve(ck, val, sc.default_grid(r['strides']), decision=r['decision'])
    pick = sc.pick_operating_point(rows, budget=GOAL['false_alarms_per_100_windows'] / 100,
                                   min_recall=GOAL['recall'])
    if pick is None:
        pick = sc.pick_operating_point(rows, budget=1.0, min_recall=0.0)
    point = sc.OperatingPoint(**pick['point'])
    print('validation curve:\n' + '\n'.join(sc.format_curve(rows, pick)), flush=True)
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(ckpt, keep / 'slip.pt')
        (keep / 'curve.json').write_text(json.dumps(rows, default=str))
    for bag in val:   # the pick on each validation bag alone
        v = evaluate_slip_stream(ck, [bag], stride=point.stride, decision=r['decision'],
                                 policy=point.make_policy())
        print(f"  {bag.name}: recall {v['detected']}/{v['n_slip']}, false alarms "
              f"{v['false_alarms']}/{v['stable_windows']}, p50/p99 "
              f"{v['latency_ms']['p50']}/{v['latency_ms']['p99']}", flush=True)
    held = evaluate_slip_stream(ck, [test], stride=point.stride, decision=r['decision'],
                                policy=point.make_policy())
    print(f"held-out nominal: recall {held['detected']}/{held['n_slip']}, false alarms "
          f"{held['false_alarms']}/{held['stable_windows']}, p50/p99 "
          f"{held['latency_ms']['p50']}/{held['latency_ms']['p99']}", flush=True)
    from lsn_ros.data import synth
    robust = sc.robustness_table(ck, point, per_class=r['robust_per_class'],
                                 corners=sc.robustness_corners(getattr(synth, r['ranges'])),
                                 seed=r['test_seed'], decision=r['decision'], work=work)
    print('robustness (held-out seed):\n' + '\n'.join(sc.format_robustness(robust)),
          flush=True)
    dst = out_dir / 'slip.pt'
    shutil.copyfile(ckpt, dst)
    sc.record_point(dst, r['decision'], point)
    portable(dst)
    plot = sc.plot_curve(rows, ROOT / 'docs' / 'plots' / 'slip_curve.png', picked=pick,
                         title='slip.pt on validation streams')
    info = {'recipe': r, 'goal': GOAL, 'pick': _brief(pick),
            'validation_front': [_brief(x) for x in sc.pareto_front(rows)],
            'n_points': len(rows),
            'heldout_nominal': {k: held[k] for k in (
                'recall', 'detected', 'n_slip', 'false_alarms', 'stable_windows',
                'false_alarms_per_stable_window', 'latency_ms', 'per_kind')},
            'robustness': robust,
            'training_ranges': {'name': r['ranges'],
                                **dataclasses.asdict(getattr(synth, r['ranges']))},
            'train_windows': len(tr), 'train_wall_s': round(wall, 1),
            'machine': {'cpu': platform.processor() or platform.machine(),
                        'threads': torch.get_num_threads(),
                        'load_average': [round(v, 2) for v in os.getloadavg()]},
            'plot': str(plot.relative_to(ROOT))}
    (ROOT / 'docs' / 'results' / 'slip_early.json').write_text(
        json.dumps(info, indent=1, default=str))
    (out_dir / 'slip.md').write_text(card(info, load_checkpoint(dst), dst))
    print(f"slip: shipped {dst} with {point.label()}", flush=True)
    return info


def _ms(v) -> str:
    return '-' if v is None else f'{v:.0f}'


def _pct(v) -> str:
    return '-' if v is None else f'{100 * v:.1f} %'


def _row(name: str, r: dict) -> str:
    lat = r['latency_ms']
    fa = r.get('false_alarms_per_stable_window')
    fa100 = r.get('false_alarms_per_100_windows', None if fa is None else 100 * fa)
    return (f"| {name} | {_pct(r['recall'])} ({r['detected']}/{r['n_slip']}) | "
            f"{r['false_alarms']} / {r['stable_windows']} ({fa100 or 0:.2f}) | "
            f"{_ms(lat['p50'])} / {_ms(lat['p99'])} |")


def _verdicts(info: dict) -> tuple[list[str], list[str]]:
    g, h = info['goal'], info['heldout_nominal']
    lat = h['latency_ms']
    rows = [('held-out nominal: recall', _pct(h['recall']), f"≥ {100 * g['recall']:g} %",
             (h['recall'] or 0) >= g['recall']),
            ('held-out nominal: false alarms per 100 stable windows',
             f"{100 * (h['false_alarms_per_stable_window'] or 0):.2f}",
             f"≤ {g['false_alarms_per_100_windows']:g}",
             100 * (h['false_alarms_per_stable_window'] or 0) <=
             g['false_alarms_per_100_windows']),
            ('held-out nominal: onset → alarm p50 (ms)', _ms(lat['p50']), f"≤ {g['p50']:g}",
             lat['p50'] is not None and lat['p50'] <= g['p50']),
            ('held-out nominal: onset → alarm p99 (ms)', _ms(lat['p99']), f"≤ {g['p99']:g}",
             lat['p99'] is not None and lat['p99'] <= g['p99'])]
    bad = [r['corner'] for r in info['robustness']
           if (r['recall'] is not None and r['recall'] < g['robust_recall']) or
           (r['false_alarms_per_100_windows'] or 0) > g['robust_false_alarms_per_100_windows']]
    rows.append(('every robustness corner: recall ≥ 97 %, ≤ 2 false alarms per 100',
                 f"{len(info['robustness']) - len(bad)} of {len(info['robustness'])} corners",
                 'all', not bad))
    return ([f'| {a} | {b} | {c} | {"met" if ok else "**missed**"} |'
             for a, b, c, ok in rows], bad)


def heldout_windows(ck, r: dict) -> dict:
    """Window accuracy of ``ck`` on training-style windows of the held-out nominal seed
    (the model card's ``heldout_synthetic_accuracy``)."""
    from lsn_ros.data import synth
    eps = synth.generate_slip(synth.SlipSpec(per_class=r['test_per_class']), r['test_seed'])
    min_age = r['window'] if r['decision'] == 'window' else r['window'] // 2
    ds = window_set(eps, ck.binning, window=r['window'], min_age=min_age, seed=r['seed'] + 7,
                    **r['windows'])
    with torch.no_grad():
        out = ck.model.running_output(ck.model(ds.x.float()), r['window'])
        pred = out.scores.argmax(1)
    slip = ds.y == 0
    return {'accuracy': float((pred == ds.y).float().mean()), 'n': int(len(ds.y)),
            'slip_recall': float((pred[slip] == 0).float().mean()),
            'stable_called_slip': float((pred[~slip] == 0).float().mean())}


def card(info: dict, ck, path: Path) -> str:
    """``models/slip.md``: what the model is, its training ranges, operating point,
    curve, held-out and robustness numbers, and where it stops working."""
    r, pick = info['recipe'], info['pick']
    win = heldout_windows(ck, r)
    meta = {'task': 'slip', 'file': path.name, 'model': ck.model.config['name'],
            'model_kwargs': ck.model.config['kwargs'], 'classes': list(ck.classes),
            'binning': {'bin_duration_s': ck.binning.bin_duration_s,
                        'n_bins': ck.model.n_steps},
            'data': {'generator': 'lsn_ros.data.synth (slip, randomised sensor)',
                     'train_seed': r['train_seed'], 'val_seed': r['val_seed'],
                     'test_seed': r['test_seed'], 'per_class': r['per_class'],
                     'train_windows': info['train_windows'],
                     'training_ranges': info['training_ranges']},
            'operating_point': pick['point'], 'decision': r['decision'],
            'heldout_synthetic_accuracy': round(win['accuracy'], 4), 'heldout_windows': win,
            'size_bytes': path.stat().st_size}
    rng = {k: v for k, v in info['training_ranges'].items() if k != 'name'}
    goals, bad = _verdicts(info)
    lines = [
        '---', json.dumps(meta, indent=2), '---', '',
        '# Default slip model: `slip.pt`', '',
        f"- **Task**: is the grasped object slipping? A `{r['model']}` "
        f"(hidden {r['model_kwargs']['hidden']}, {sum(p.numel() for p in ck.model.parameters())}"
        f" parameters) on the last {r['window']} bins of 1 ms (window decisions: the model "
        'runs on the last window at every decision), classes slip / stable.',
        '- **Trained on synthetic data only** (`lsn_ros.data.synth`, docs/synthetic_sensor.md):'
        f" {info['train_windows']} windows of {r['per_class']} slip and {r['per_class']} stable "
        f"episodes (seed {r['train_seed']}), the sensor randomised per episode over the "
        f"`{info['training_ranges']['name']}` ranges below. Not a model of a real sensor: "
        'train your own on recorded bags (README).',
        '- **Windows**: before the event (stable), after a stable disturbance from its first '
        f"bin (hard negatives), after a slip onset from {r['windows']['d_min']} bins on (slip); "
        f"half of the post-event windows end within {r['windows']['d_early']} bins of it.",
        f"- **Operating point** (recorded in the checkpoint; the slip_detector serves it with "
        f"`operating_point:=checkpoint`, the default): {pick['label']}, picked on validation "
        'streams (episodes carved from the training seed, randomised sensor, plus a nominal '
        f"stream of seed {r['val_seed']}) as the lowest p99 latency with recall ≥ "
        f"{100 * info['goal']['recall']:g} % and "
        f"≤ {info['goal']['false_alarms_per_100_windows']:g} "
        'false alarm per 100 stable windows.',
        f"- **Windows of the held-out seed**: accuracy {_pct(win['accuracy'])} of {win['n']}, "
        f"slip recall {_pct(win['slip_recall'])}, stable windows called slip "
        f"{_pct(win['stable_called_slip'])} (the alarm is judged on streams below).",
        f"- Made by `python scripts/train_slip_early.py --hidden "
        f"{r['model_kwargs']['hidden']} --epochs {r['epochs']} --ranges "
        f"{info['training_ranges']['name']}` ({info['train_wall_s']:.0f} s of "
        f"training, {info['machine']['threads']} torch thread).", '',
        '## Training ranges (per episode, uniform)', '',
        '| characteristic | range |', '|---|---|',
        *[f'| {k} | {lo:g} – {hi:g} |' for k, (lo, hi) in rng.items()], '',
        '## Goals', '', '| figure | measured | goal | status |', '|---|---|---|---|', *goals, '',
        '## Validation: latency ↔ false-alarm front', '',
        f"{info['n_points']} operating points judged on the validation streams "
        '(`lsn-ros eval --curve` does the same on any bags); the front of the best recall:', '',
        '| operating point | recall | false alarms / stable windows (per 100) | '
        'onset → alarm ms p50 / p99 |', '|---|---|---|---|',
        *[_row(('**' + x['label'] + '** (picked)') if x['label'] == pick['label']
               else x['label'], x) for x in info['validation_front']], '',
        f"![curve](../{info['plot']})", '',
        '## Held-out nominal stream (seed 2, once)', '',
        '| stream | recall | false alarms / stable windows (per 100) | '
        'onset → alarm ms p50 / p99 |', '|---|---|---|---|',
        _row('all', info['heldout_nominal']),
        *[_row(k, v) for k, v in info['heldout_nominal'].get('per_kind', {}).items()
          if v['n_slip']], '',
        '## Robustness: held-out streams at the corners of the ranges and beyond', '',
        f"{r['robust_per_class']} slip + {r['robust_per_class']} stable episodes of seed "
        f"{r['test_seed']} per sensor; each characteristic at the ends of its training range and "
        'half the range past them, the others nominal (`lsn-ros eval --robustness`).', '',
        '| sensor | recall | false alarms / stable windows (per 100) | '
        'onset → alarm ms p50 / p99 |', '|---|---|---|---|',
        *[_row(x['corner'], x) for x in info['robustness']], '',
        '**Where it stops working** (recall < 97 % or > 2 false alarms per 100 stable '
        'windows): ' + (', '.join(bad) if bad else 'none of these corners') + '.', '']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument('--out', default=str(ROOT / 'models'), help='output folder')
    p.add_argument('--keep', default=None, help='also keep the checkpoint and curve here')
    p.add_argument('--per-class', type=int, default=RECIPE['per_class'],
                   help='training episodes per class (randomised sensor)')
    p.add_argument('--epochs', type=int, default=RECIPE['epochs'], help='training epochs')
    p.add_argument('--window', type=int, default=RECIPE['window'], help='window in bins')
    p.add_argument('--decision', default=RECIPE['decision'], choices=('stream', 'window'),
                   help='the SlipEngine decision the model is trained and judged for')
    p.add_argument('--ranges', default=RECIPE['ranges'], choices=('RANDOMISED', 'MODERATE'),
                   help='the sensor ranges of lsn_ros.data.synth to train on')
    p.add_argument('--hidden', type=int, default=RECIPE['model_kwargs']['hidden'],
                   help='hidden neurons of the Hybrid_SRM_FC')
    p.add_argument('--trained', default=None, metavar='CKPT',
                   help='skip training: judge and ship this checkpoint of the same recipe '
                        '(an earlier run\'s --keep DIR/slip.pt)')
    p.add_argument('--card-only', action='store_true',
                   help='only rewrite OUT/slip.md from OUT/slip.pt and '
                        'docs/results/slip_early.json')
    p.add_argument('--threads', type=int, default=1, help='torch threads')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.card_only:
        from lsn_ros.checkpoint import load_checkpoint
        info = json.loads((ROOT / 'docs' / 'results' / 'slip_early.json').read_text())
        dst = Path(args.out) / 'slip.pt'
        (Path(args.out) / 'slip.md').write_text(card(info, load_checkpoint(dst), dst))
        return 0
    r = {**RECIPE, 'per_class': args.per_class, 'epochs': args.epochs,
         'window': args.window, 'decision': args.decision, 'ranges': args.ranges,
         'model_kwargs': {**RECIPE['model_kwargs'], 'hidden': args.hidden}}
    with tempfile.TemporaryDirectory(prefix='lsn_slip_early_') as work:
        run(Path(args.out), Path(work), r, Path(args.keep) if args.keep else None,
            Path(args.trained) if args.trained else None)
    return 0


if __name__ == '__main__':
    sys.exit(main())
