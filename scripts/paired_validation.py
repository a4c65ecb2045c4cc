#!/usr/bin/env python3
r"""Judge levers on validation only: paired per-round validation accuracies.

Reads ``lsn-ros crossval --select val --val-frac F`` records (one per setting of a lever,
the same rounds) and the anchor's crossval record(s) of the same split seed. In round r of
split seed s both carve the round's training part with
:func:`lsn_ros.datasets.carve_validation` ``(labels, F, s + r)``, so the model's
validation samples are the anchor's (checked: the same split identity, validation
fraction and validation size). Per round it takes the model's validation accuracy of the
**final** epoch and the mean of its last 5 epochs (``histories[i][e]['val_acc']``, fp32
passes), and the anchor's validation accuracy at its chosen grid point
(``rounds[i]['anchor']['val_accuracy']``: chosen on this very split, so optimistic for
the anchor). The test accuracies in the records are not read.

For every setting it reports the paired differences (points) against the anchor and
against the first record (the baseline setting), each with its mean, a 95 % paired t
interval and a 95 % paired bootstrap interval (:func:`lsn_ros.compare.t_interval`,
:func:`lsn_ros.compare.bootstrap_interval`, 10 000 resamples, seed 0).

    python scripts/paired_validation.py BASE.json LEVER.json ... \
        --anchor docs/results/crossval_anchor.json [--json OUT] [--markdown]

A record of a ``--swa N`` run holds three settings of one training trajectory:
``FILE:val_acc_live`` (the live weights: what the run without averaging logs, a
baseline), ``FILE`` (the weight average) and ``FILE:val_acc_snapshots`` (the snapshot
ensemble of the averaged epochs).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from lsn_ros.compare import bootstrap_interval, split_identity, t_interval  # noqa: E402
from lsn_ros.recipe import TRAIN_OPTIONS  # noqa: E402


def model_rounds(rec: dict[str, Any], name: str, field: str = 'val_acc'
                 ) -> dict[tuple[int, int], dict[str, Any]]:
    """``{(split seed, round): {'n_val', 'final', 'last5'}}`` of a ``--select val``
    crossval record (accuracies in percent) from the epochs' ``field``: ``val_acc``, or
    with ``--swa`` also ``val_acc_live`` (the run's live weights) or
    ``val_acc_snapshots`` (the snapshot ensemble of the averaged epochs).

    Raises:
        ValueError: the record has no validation split (not ``--select val``), or its
            last 5 epochs lack ``field``.
    """
    if rec.get('select') != 'val' or not rec.get('val_frac'):
        raise ValueError(f'{name}: not a crossval --select val record')
    out = {}
    for rnd, hist in zip(rec['rounds'], rec['histories']):
        if any(field not in e for e in hist[-5:]):
            raise ValueError(f'{name}: its last 5 epochs do not all log {field!r} '
                             '(val_acc_live / val_acc_snapshots need --swa 5 or more)')
        val = [100.0 * e.get(field, e['val_acc']) for e in hist]
        out[(int(rec['seed']), int(rnd['round']))] = {
            'n_val': int(rnd['n_val']), 'final': val[-1],
            'last5': float(np.mean(val[-5:]))}
    return out


def anchor_rounds(recs: Sequence[tuple[str, dict[str, Any]]]
                  ) -> dict[tuple[int, int], dict[str, Any]]:
    """``{(split seed, round): {'n_val', 'val', 'chosen', 'val_frac', 'ident'}}`` of the
    anchor's crossval records (validation accuracy in percent)."""
    out = {}
    for _, rec in recs:
        for rnd in rec['rounds']:
            a = rnd['anchor']
            out[(int(rec['seed']), int(rnd['round']))] = {
                'n_val': int(a['n_val']), 'val': 100.0 * a['val_accuracy'],
                'chosen': a['chosen'], 'val_frac': rec['val_frac'],
                'ident': split_identity(rec)}
    return out


def _field(name: str) -> tuple[str, str]:
    """``(name, field)`` of a record named ``FILE`` or ``FILE:FIELD``."""
    return name, name.partition(':')[2] or 'val_acc'


def paired(d: Sequence[float]) -> dict[str, Any]:
    """Mean, 95 % t and bootstrap intervals and wins / ties / losses of differences."""
    t = t_interval(d)
    b = bootstrap_interval(d, n_boot=10_000, seed=0)
    return {'diffs': [round(x, 4) for x in d], 'n': len(d), 'mean': float(np.mean(d)),
            't_low': t[1] if t else None, 't_high': t[2] if t else None,
            'boot_low': b[0] if b else None, 'boot_high': b[1] if b else None,
            'wins': sum(x > 1e-9 for x in d), 'ties': sum(abs(x) <= 1e-9 for x in d),
            'losses': sum(x < -1e-9 for x in d)}


def summarise(models: Sequence[tuple[str, dict[str, Any]]],
              anchors: Sequence[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The comparison of the module docstring (``models[0]`` is the baseline setting).

    Raises:
        ValueError: a round without its anchor round, or one that does not pair.
    """
    anc = anchor_rounds(anchors)
    base = model_rounds(models[0][1], *_field(models[0][0]))
    settings = []
    for name, rec in models:
        rows = model_rounds(rec, *_field(name))
        keys = sorted(rows)
        for k in keys:
            a = anc.get(k)
            if a is None or a['ident'] != split_identity(rec) or \
                    a['val_frac'] != rec['val_frac'] or a['n_val'] != rows[k]['n_val']:
                raise ValueError(f'{name}: round {k} has no anchor round on the same '
                                 'validation carve')
            if k not in base:
                raise ValueError(f'{name}: round {k} is not in the baseline {models[0][0]}')
        s = {'file': name, 'field': _field(name)[1], 'model': rec['model'],
             'merge_bins': rec.get('merge_bins', 1), 'swa': (rec.get('recipe') or {}).get('swa'),
             'model_kwargs': rec.get('model_kwargs') or {}, 'epochs': rec['epochs'],
             'train_options': _train_options(rec.get('recipe') or {}),
             'precision': (rec.get('recipe') or {}).get('precision') or 'fp32',
             'rounds': [{'seed': k[0], 'round': k[1], **rows[k],
                         'anchor': anc[k]['val'], 'anchor_chosen': anc[k]['chosen']}
                        for k in keys],
             'wall_time_s': rec.get('wall_time_s'),
             'split_wall_time_s': rec.get('split_wall_time_s'),
             'machine': rec.get('machine')}
        for col in ('final', 'last5'):
            s[f'{col}_mean'] = float(np.mean([rows[k][col] for k in keys]))
            s[f'{col}_vs_anchor'] = paired([rows[k][col] - anc[k]['val'] for k in keys])
            s[f'{col}_vs_baseline'] = paired([rows[k][col] - base[k][col] for k in keys])
        settings.append(s)
    return {'kind': 'validation-only paired', 'baseline': models[0][0],
            'anchor_files': [n for n, _ in anchors],
            'protocol': __doc__.split('\n\n')[1].replace('\n', ' '),
            'settings': settings}


def _train_options(recipe: dict[str, Any]) -> dict[str, Any]:
    """The recipe's training-time model options (``lsn_ros.recipe.TRAIN_OPTIONS``:
    dropout, label smoothing, loss scale, step loss) that differ from their defaults, and
    the augmentations that are on (spike drop, time shift, mixup)."""
    out = {k: recipe[k] for k, (_, default, _) in TRAIN_OPTIONS.items()
           if recipe.get(k) not in (None, default)}
    out.update({k: recipe[k] for k in ('spike_drop', 'time_shift', 'mixup') if recipe.get(k)})
    return out


def _iv(p: dict[str, Any]) -> str:
    if p['t_low'] is None:
        return f"{p['mean']:+.2f}"
    return (f"{p['mean']:+.2f} [t {p['t_low']:+.2f}, {p['t_high']:+.2f}; boot "
            f"{p['boot_low']:+.2f}, {p['boot_high']:+.2f}]")


def markdown(summary: dict[str, Any]) -> list[str]:
    """A table: one row per setting, validation accuracy and the paired differences."""
    lines = ['| model | setting | rounds | epochs | val. final % (mean) | − anchor, final '
             '(points, 95 % t; bootstrap) | − baseline, final | val. last-5 % (mean) | '
             '− anchor, last-5 | − baseline, last-5 |',
             '|---|---|---|---|---|---|---|---|---|---|']
    for s in summary['settings']:
        setting = f"merge_bins={s['merge_bins']}" + ''.join(
            f', {k}={v}' for k, v in {**s['model_kwargs'],
                                      **s.get('train_options', {})}.items())
        if s.get('swa'):
            setting += f", swa={s['swa']} ({s['field']})"
        lines.append(f"| {s['model']} | {setting} | {len(s['rounds'])} | {s['epochs']} | "
                     f"{s['final_mean']:.2f} | {_iv(s['final_vs_anchor'])} | "
                     f"{_iv(s['final_vs_baseline'])} | {s['last5_mean']:.2f} | "
                     f"{_iv(s['last5_vs_anchor'])} | {_iv(s['last5_vs_baseline'])} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('records', nargs='+',
                    help='crossval --select val records, FILE or FILE:FIELD (FIELD: '
                         'val_acc, the default, or with --swa val_acc_live / '
                         'val_acc_snapshots); the first is the baseline setting')
    ap.add_argument('--anchor', nargs='+', required=True,
                    help="the anchor's crossval records of the same split seed(s)")
    ap.add_argument('--json', default=None, help='write the summary here')
    ap.add_argument('--markdown', action='store_true', help='print the markdown table')
    a = ap.parse_args(argv)
    load = []
    for spec in a.records:     # FILE or FILE:FIELD (the epochs' field to read)
        path, _, field = spec.partition(':')
        load.append((Path(path).name + (f':{field}' if field else ''),
                     json.loads(Path(path).read_text())))
    anchors = [(Path(p).name, json.loads(Path(p).read_text())) for p in a.anchor]
    try:
        summary = summarise(load, anchors)
    except ValueError as exc:
        print(f'paired_validation: error: {exc}', file=sys.stderr)
        return 2
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(summary, indent=1))
    for line in markdown(summary) if a.markdown else []:
        print(line)
    for s in summary['settings']:
        print(f"{s['file']}: val final {s['final_mean']:.2f} %, vs anchor "
              f"{_iv(s['final_vs_anchor'])}, vs baseline {_iv(s['final_vs_baseline'])}",
              file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
