r"""Validation-only recipe comparison (issue 12 item 3): never touches a test split.

Round 0 of the 5-round stratified 80/20 protocol (seed 0) gives a training part; it is
carved 80/20 (stratified, :func:`lsn_ros.datasets.carve_validation`, seed 0) into a
fitting part and a validation part. The model is trained on the fitting part with the
recipe overrides given, and the validation accuracy is logged every epoch. The test part
of round 0 is never loaded into the run.

    python scripts/validate_recipe.py --tactilesgnet DIR --model hybrid_lif_gnn \
        --tag dropout0.2 --dropout 0.2 --epochs 15 [--class-subset 0 1 ...] \
        --json docs/results/validation/<dataset>_<model>_<tag>.json

The flags after the data ones are ``lsn-ros train``'s recipe flags (``--dropout``,
``--ema``, ``--label-smoothing``, ``--loss-scale``, ``--spike-drop``, ...).

``--ensemble-seeds 0 1 ...`` judges a small ensemble instead: one model per seed (its own
initialisation and shuffle order), each trained on the same fitting part with the same
recipe; the ensemble's decision is the mean of the members' scores, and its validation
curve (epoch e: the members' epoch-e weights together) is the record's curve. Each
member's own curve is kept beside it (``members``), which also shows how far one seed
moves a single model.

``--select val`` judges model selection on a validation split as the default (what
``lsn-ros crossval --select val`` does to a round's training part): the fitting part is
carved again (``--inner-val-frac``, crossval's default 0.1, seed as above) into an inner
fit / inner validation part; the model trains on the inner fit part and keeps the weights
of its best inner-validation epoch. The outer validation part only judges: its accuracy of
the selected model (fp32, one pass after training) is the record's ``val_acc_final`` and
``val_acc_last5_mean`` alike (one selected model, no last epochs to average), so the rule
asks it to beat both the baseline's final model and the mean of its last 5 epochs. The
outer validation accuracy of every epoch is logged as ``val_curve`` (at the training
precision: fit's test log), never used to select.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import torch

from lsn_ros.datasets import (build_for, carve_validation, load_tactilesgnet,
                              restrict_classes, stratified_splits)
from lsn_ros.recipe import add_recipe_flags, recipe_flags
from lsn_ros.train import parse_model_args
from lsn_ros.validation import (ensemble_on_validation, fit_on_validation,
                                select_on_validation)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--tactilesgnet', required=True, metavar='DIR')
    ap.add_argument('--class-subset', type=int, nargs='+', default=None)
    ap.add_argument('--dataset', required=True, help='label, e.g. Objects-v0')
    ap.add_argument('--model', required=True)
    ap.add_argument('--tag', required=True, help='what this run varies, e.g. dropout0.2')
    ap.add_argument('--baseline', default='base',
                    help='tag of the run this one is judged against (same model, dataset '
                         'and epochs; default base, the current default recipe)')
    ap.add_argument('--epochs', type=int, default=None)
    ap.add_argument('--lr', type=float, default=None)
    ap.add_argument('--weight-decay', type=float, default=None)
    ap.add_argument('--val-frac', type=float, default=0.2)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--threads', type=int, default=1)
    ap.add_argument('--json', required=True)
    ap.add_argument('--ensemble-seeds', type=int, nargs='+', default=None, metavar='SEED',
                    help='judge an ensemble of one model per seed (mean of their scores) '
                         'instead of one model of --seed')
    ap.add_argument('--select', choices=('final', 'val'), default='final',
                    help='val: judge model selection on an inner validation split of the '
                         'fitting part (crossval --select val) instead of the final model')
    ap.add_argument('--inner-val-frac', type=float, default=0.1,
                    help='with --select val: the inner validation fraction (crossval '
                         '--val-frac default)')
    ap.add_argument('--model-arg', action='append', default=[], metavar='KEY=VALUE',
                    help='model hyper-parameter, as for lsn-ros train (e.g. hidden=128)')
    add_recipe_flags(ap)
    a = ap.parse_args(argv)
    if a.select == 'val' and a.ensemble_seeds:
        ap.error('--select val and --ensemble-seeds are separate levers: give one')
    torch.set_num_threads(a.threads)
    ds = load_tactilesgnet(a.tactilesgnet)
    if a.class_subset:
        ds = restrict_classes(ds, a.class_subset)
    tr_idx, _ = stratified_splits(ds.labels, n_splits=5, test_frac=0.2, seed=a.seed)[0]
    train = ds.subset(tr_idx)
    del ds  # the test part of round 0 goes no further
    fit_idx, val_idx = carve_validation(train.labels, a.val_frac, a.seed)
    fit_set, val_set = train.subset(fit_idx), train.subset(val_idx)
    recipe = {'epochs': a.epochs, 'lr': a.lr, 'weight_decay': a.weight_decay,
              **recipe_flags(a)}
    recipe = {k: v for k, v in recipe.items() if v is not None}
    kwargs = parse_model_args(a.model_arg)
    out = {'kind': 'validation-only', 'dataset': a.dataset, 'class_subset': a.class_subset,
           'model': a.model, 'tag': a.tag, 'baseline': a.baseline, 'overrides': recipe,
           'model_kwargs': kwargs,
           'protocol': (f'round 0 training part of the 5-round stratified 80/20 split (seed '
                        f'{a.seed}), carved {1 - a.val_frac:.0%}/{a.val_frac:.0%} into fit / '
                        'validation; the test part is never used'),
           **(ensemble_on_validation(lambda seed: build_for(a.model, train, kwargs or None,
                                                            seed),
                                     fit_set, val_set, recipe, a.ensemble_seeds, a.tag)
              if a.ensemble_seeds else
              select_on_validation(build_for(a.model, train, kwargs or None, a.seed),
                                   fit_set, val_set, recipe, a.seed, a.inner_val_frac, a.tag)
              if a.select == 'val' else
              fit_on_validation(build_for(a.model, train, kwargs or None, a.seed), fit_set,
                                val_set, recipe, a.seed, a.tag))}
    p = Path(a.json)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=1))
    print(f'{a.dataset} {a.model} {a.tag}: val final {out["val_acc_final"]:.4f} best '
          f'{out["val_acc_best"]:.4f} '
          f'(epoch {out["val_acc_best_epoch"]}), train {out["train_acc_final"]:.3f}; '
          f'{out["wall_time_s"]:.0f} s -> {p}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
