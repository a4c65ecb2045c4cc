r"""Validation-only comparison of Hybrid_LIF_GNN's finger layouts on two-finger data
(issue 12: ``finger_layout='nodes'`` (78 nodes x 2 features, one MST per pad, today's
default) vs ``'stacked'`` (the reference's 39 nodes x 4 features, one MST)).

Objects-v0 is one finger (39 taxels), so the data are the synthetic two-finger NeuTouch
sensor (``lsn_ros.data.synth``, 2 x 39 taxels): one seeded set of grasps written as a
rosbag2 bag, read back through ``BagDataset`` (the product path), carved 80/20
(stratified, :func:`lsn_ros.datasets.carve_validation`) into fit / validation. There is no
test split: nothing here is held out for a final number, and the validation accuracy
decides nothing by itself (a default changes only with evidence on real data too).

    nice -n 10 python scripts/validate_finger_layout.py --epochs 15 \
        --json-dir docs/results/validation

writes ``synth2f_hybrid_lif_gnn_<tag>.json`` per layout (tag ``base`` = 'nodes', the
default; ``stacked``) in the schema of ``scripts/validate_recipe.py``.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile

import torch

from lsn_ros.data import synth
from lsn_ros.datasets import as_tensor_set, build_for, carve_validation, open_bags
from lsn_ros.validation import fit_on_validation


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--epochs', type=int, default=15)
    ap.add_argument('--per-class', type=int, default=20)
    ap.add_argument('--classes', type=int, default=10)
    ap.add_argument('--n-bins', type=int, default=200,
                    help='T of the synthetic windows (20 ms bins)')
    ap.add_argument('--precision', default='bf16')
    ap.add_argument('--val-frac', type=float, default=0.2)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--layouts', nargs='+', default=['nodes', 'stacked'])
    ap.add_argument('--json-dir', required=True)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    dataset = f'synthetic-2f ({a.classes} classes, {a.per_class}/class, T={a.n_bins})'
    with tempfile.TemporaryDirectory(prefix='lsn_ros_fl_') as tmp:
        bag = synth.make('objects', tmp, seed=a.seed, per_class=a.per_class,
                         n_classes=a.classes, n_bins=a.n_bins, name='grasps',
                         order_pairs=min(3, a.classes // 2))
        ds = as_tensor_set(open_bags([bag], binning=synth.binning_for(
            'objects', synth.ObjectsSpec(n_bins=a.n_bins))))
    assert ds.x.shape[1] == 78, f'expected two fingers (78 taxels), got {ds.x.shape}'
    fit_idx, val_idx = carve_validation(ds.labels, a.val_frac, a.seed)
    fit_set, val_set = ds.subset(fit_idx), ds.subset(val_idx)
    out_dir = Path(a.json_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for layout in a.layouts:
        tag = 'base' if layout == 'nodes' else layout
        net = build_for('hybrid_lif_gnn', ds, {'finger_layout': layout}, a.seed)
        recipe = {'epochs': a.epochs, 'precision': a.precision}
        res = {
            'kind': 'validation-only', 'dataset': 'synthetic-2f', 'dataset_detail': dataset,
            'class_subset': None, 'model': 'hybrid_lif_gnn', 'tag': tag,
            'overrides': {'finger_layout': layout, **recipe},
            'protocol': (f'synthetic two-finger grasps (seed {a.seed}) carved '
                         f'{1 - a.val_frac:.0%}/{a.val_frac:.0%} into fit / validation; no '
                         'test split exists'),
            **fit_on_validation(net, fit_set, val_set, recipe, a.seed, tag)}
        p = out_dir / f'synth2f_hybrid_lif_gnn_{tag}.json'
        p.write_text(json.dumps(res, indent=1))
        print(f'{dataset} {layout}: val final {res["val_acc_final"]:.4f} best '
              f'{res["val_acc_best"]:.4f} (epoch '
              f'{res["val_acc_best_epoch"]}), train {res["train_acc_final"]:.3f}; '
              f'{res["wall_time_s"]:.0f} s -> {p.name}', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
