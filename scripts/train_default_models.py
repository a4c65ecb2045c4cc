#!/usr/bin/env python
"""Regenerate the shipped default models ``models/objects.pt`` and ``models/slip.pt``.

Both are trained on the synthetic NeuTouch-like sensor (``lsn_ros.data.synth``, two
fingers = 78 taxels) with fixed seeds: training bags from one sample seed, held-out bags
from another (the class definitions are shared through ``class_seed``), so anyone gets the
same files back (CPU, deterministic). Each model gets a model card ``models/<task>.md``
(task, model, classes, binning, held-out synthetic accuracy, how it was made).

    python scripts/train_default_models.py            # ~2-4 min on 2 cores
    python scripts/train_default_models.py --out /tmp/models --epochs-objects 2  # smoke

Model choice (see the cards): objects = ``hybrid_srm_fc`` (the paper's Hybrid_SRM_FC,
location spiking neurons; its streamer costs a few ms per 20 ms bin live); slip =
``tactile_snn`` (the TSRM branch alone): a live slip decision every 1 ms bin must cost well
under a millisecond, and the location branch re-scans all 78 locations at every bin.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
import time

import torch

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TASKS = {
    'objects': {'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32},
                'train_seed': 1, 'test_seed': 2, 'train_per_class': 16, 'test_per_class': 6,
                'epochs': 12, 'recipe': {'lr': 1e-2, 'weight_decay': 0.0}},
    'slip': {'model': 'tactile_snn', 'model_kwargs': {'hidden': 32},
             'train_seed': 1, 'test_seed': 2, 'train_per_class': 100, 'test_per_class': 40,
             'epochs': 12, 'recipe': {'lr': 1e-2, 'weight_decay': 0.0}},
}


def _card(task: str, spec: dict, ck, acc: float, n_train: int, n_test: int,
          wall_s: float, path: Path) -> str:
    from lsn_ros.engine import describe
    b = ck.binning
    meta = {
        'task': task, 'file': path.name, 'model': ck.model.config['name'],
        'model_kwargs': {k: v for k, v in ck.model.config['kwargs'].items()
                         if not isinstance(v, list)},
        'parameters': sum(p.numel() for p in ck.model.parameters()),
        'classes': list(ck.classes),
        'binning': {'bin_duration_s': b.bin_duration_s, 'threshold': b.threshold,
                    'n_bins': ck.model.n_steps, 'n_taxels': b.n_taxels,
                    'n_polarities': b.n_polarities},
        'sensor': {'layout': ck.layout.name, 'fingers': ck.layout.fingers,
                   'taxels': ck.layout.n_locations},
        'data': {'generator': 'lsn_ros.data.synth', 'train_seed': spec['train_seed'],
                 'test_seed': spec['test_seed'], 'train_samples': n_train,
                 'test_samples': n_test},
        'training': {'epochs': spec['epochs'], 'recipe': spec['recipe'], 'seed': 0,
                     'wall_time_s': round(wall_s, 1), 'threads': torch.get_num_threads()},
        'heldout_synthetic_accuracy': round(acc, 4),
        'size_bytes': path.stat().st_size,
    }
    what = 'grasped-object recognition' if task == 'objects' else 'rotational slip detection'
    text = ['---', json.dumps(meta, indent=2), '---', '',
            f'# Default {task} model: `{path.name}`', '',
            f'- **Task**: {what} on the synthetic NeuTouch-like sensor '
            f'({ck.layout.fingers} fingers, {ck.layout.n_locations} taxels, 2 polarities).',
            f'- **Model**: `{ck.model.config["name"]}` — {describe(ck.model)}.',
            f'- **Classes** ({len(ck.classes)}): {", ".join(ck.classes)}.',
            f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps} '
            f'(window {b.bin_duration_s * ck.model.n_steps:g} s), a channel fires when its '
            f'event count in a bin exceeds {b.threshold}.',
            f'- **Held-out synthetic accuracy**: {acc * 100:.1f} % on {n_test} samples '
            f'(sample seed {spec["test_seed"]}; trained on {n_train} samples of seed '
            f'{spec["train_seed"]}, {spec["epochs"]} epochs, {wall_s:.0f} s on CPU).',
            '- **Not** a model of real NeuTouch data: train your own with '
            '`lsn-ros train --bags ...` on recorded bags (README).',
            '- Regenerate: `python scripts/train_default_models.py`.', '']
    return '\n'.join(text)


def train_task(task: str, out_dir: Path, work: Path, *, epochs: int | None = None,
               progress: bool = True) -> dict:
    from lsn_ros import train
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.data import synth
    spec = dict(TASKS[task])
    if epochs is not None:
        spec['epochs'] = epochs
    binning = synth.binning_for(task)
    tr = synth.make(task, work, seed=spec['train_seed'], per_class=spec['train_per_class'],
                    name=f'{task}_train')
    te = synth.make(task, work, seed=spec['test_seed'], per_class=spec['test_per_class'],
                    name=f'{task}_test')
    out = out_dir / f'{task}.pt'
    t0 = time.time()
    train.train_from_bags([tr], model=spec['model'], out=out, task=task, binning=binning,
                          model_kwargs=spec['model_kwargs'], seed=0, epochs=spec['epochs'],
                          recipe=spec['recipe'], device='cpu', progress=progress)
    wall = time.time() - t0
    ck = load_checkpoint(out)
    test_ds = train.open_bags([te], task=task, binning=binning)
    train_ds = train.open_bags([tr], task=task, binning=binning)
    acc = train.accuracy(ck.model, test_ds)
    card = out_dir / f'{task}.md'
    card.write_text(_card(task, spec, ck, acc, len(train_ds), len(test_ds), wall, out))
    print(f'{task}: {spec["model"]} -> {out} ({out.stat().st_size / 1e3:.0f} kB), held-out '
          f'synthetic accuracy {acc * 100:.1f} % ({len(test_ds)} samples), {wall:.0f} s')
    return {'task': task, 'accuracy': acc, 'path': str(out), 'wall_s': wall}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--out', default=str(ROOT / 'models'), help='output folder (models/)')
    p.add_argument('--tasks', nargs='+', default=list(TASKS), choices=list(TASKS))
    p.add_argument('--epochs-objects', type=int, default=None)
    p.add_argument('--epochs-slip', type=int, default=None)
    p.add_argument('--threads', type=int, default=2, help='torch threads')
    p.add_argument('--no-progress', action='store_true')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix='lsn_default_models_') as work:
        for task in args.tasks:
            train_task(task, out_dir, Path(work),
                       epochs={'objects': args.epochs_objects,
                               'slip': args.epochs_slip}[task],
                       progress=not args.no_progress)
    total = sum(f.stat().st_size for f in out_dir.iterdir() if f.is_file())
    print(f'{out_dir}: {total / 1e6:.2f} MB in total')
    return 0


if __name__ == '__main__':
    sys.exit(main())
