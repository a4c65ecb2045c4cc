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
import os
from pathlib import Path
import sys
import time

import torch

from lsn_ros.datasets import (build_for, carve_validation, load_tactilesgnet,
                              restrict_classes, stratified_splits)
from lsn_ros.provenance import machine, versions
from lsn_ros.recipe import add_recipe_flags, recipe_flags
from lsn_ros.train import fit, parse_model_args


def _run_fields(net: torch.nn.Module, hist, t0: float) -> dict:
    """The fields every record has, whatever it judges: recipe, epochs, training curves,
    size of the model, wall time since ``t0``, priority, machine, versions."""
    return {
        'recipe': hist.recipe, 'epochs': len(hist.epochs),
        'train_curve': [e['train_acc'] for e in hist.epochs],
        'loss_curve': [e['loss'] for e in hist.epochs],
        'n_parameters': sum(q.numel() for q in net.parameters()),
        'wall_time_s': time.perf_counter() - t0, 'nice': os.nice(0),
        'machine': machine(), 'versions': versions(),
    }


def fit_on_validation(net: torch.nn.Module, fit_set, val_set, recipe: dict, seed: int,
                      tag: str, on_epoch_end=None) -> dict:
    """Train ``net`` on ``fit_set`` with ``recipe`` (final weights), logging the validation
    accuracy every epoch; return the record's training fields (recipe, sizes, curves, the
    final / best / last-5 validation accuracies, wall time, machine, versions).
    ``on_epoch_end(history)`` is called after each epoch's log line."""
    t0 = time.perf_counter()

    def log(h):
        e = h.epochs[-1]
        print(f'[{tag}] epoch {e["epoch"]}: loss {e["loss"]:.4f} train {e["train_acc"]:.3f}'
              f' val {e["val_acc"]:.3f} {e["time_s"]:.0f} s', file=sys.stderr, flush=True)
        if on_epoch_end is not None:
            on_epoch_end(h)
    hist = fit(net, fit_set, val_ds=val_set, recipe=recipe, seed=seed, select='final',
               on_epoch_end=log)
    val = [e['val_acc'] for e in hist.epochs]
    return {
        **_run_fields(net, hist, t0), 'n_fit': len(fit_set), 'n_val': len(val_set),
        'val_acc_final': val[-1], 'val_acc_best': max(val),
        'val_acc_best_epoch': val.index(max(val)) + 1,
        'val_acc_last5_mean': sum(val[-5:]) / len(val[-5:]),
        'train_acc_final': hist.epochs[-1]['train_acc'], 'val_curve': val,
    }


def select_on_validation(net: torch.nn.Module, fit_set, val_set, recipe: dict, seed: int,
                         inner_frac: float, tag: str) -> dict:
    """``--select val``: carve ``fit_set`` into inner fit / inner validation, train with
    ``select='val'`` on the inner part, judge the selected weights on ``val_set``."""
    from lsn_ros.train import predict_tensor_set
    t0 = time.perf_counter()
    a, b = carve_validation(fit_set.labels, inner_frac, seed)
    inner_fit, inner_val = fit_set.subset(a), fit_set.subset(b)

    def log(h):
        e = h.epochs[-1]
        print(f'[{tag}] epoch {e["epoch"]}: loss {e["loss"]:.4f} train {e["train_acc"]:.3f}'
              f' inner val {e["val_acc"]:.3f} (outer val logged {e["test_acc"]:.3f}) '
              f'{e["time_s"]:.0f} s', file=sys.stderr, flush=True)
    hist = fit(net, inner_fit, val_ds=inner_val, test_ds=val_set, recipe=recipe, seed=seed,
               select='val', on_epoch_end=log)
    c, n = predict_tensor_set(net, val_set)
    acc = c / n
    outer = [e['test_acc'] for e in hist.epochs]
    return {
        **_run_fields(net, hist, t0), 'n_fit': len(inner_fit),
        'n_inner_val': len(inner_val), 'n_val': len(val_set), 'select': 'val',
        'inner_val_frac': inner_frac, 'selected_epoch': hist.best_val_epoch,
        'val_acc_final': acc, 'val_acc_last5_mean': acc,
        'val_acc_best': max(outer), 'val_acc_best_epoch': outer.index(max(outer)) + 1,
        'train_acc_final': hist.epochs[hist.best_val_epoch - 1]['train_acc'],
        'val_curve': outer, 'inner_val_curve': [e['val_acc'] for e in hist.epochs],
    }


def ensemble_on_validation(build, fit_set, val_set, recipe: dict, seeds: list[int],
                           tag: str) -> dict:
    """Train one member per seed (``build(seed)`` builds it) on ``fit_set``; return the
    record's training fields for the ensemble (mean of the members' scores, every epoch)
    and each member's own fields under ``members``."""
    t0 = time.perf_counter()
    vx, vy = val_set.x.float(), val_set.y
    members, scores = [], []
    for seed in seeds:
        net, per_epoch = build(seed), []
        bs = net.EVAL_BATCH_SIZE   # the batches of fit's own validation pass

        def keep(h, net=net, per_epoch=per_epoch, bs=bs):
            was = net.training
            net.eval()
            with torch.no_grad():
                per_epoch.append(torch.cat([net(vx[i:i + bs]).scores.float()
                                            for i in range(0, len(vx), bs)]))
            net.train(was)
        rec = fit_on_validation(net, fit_set, val_set, recipe, seed, f'{tag} seed {seed}',
                                on_epoch_end=keep)
        members.append({'seed': seed, **{k: rec[k] for k in (
            'val_acc_final', 'val_acc_best', 'val_acc_best_epoch', 'val_acc_last5_mean',
            'train_acc_final', 'val_curve', 'train_curve', 'wall_time_s')}})
        scores.append(torch.stack(per_epoch))
    mean = torch.stack(scores).mean(0)  # (epochs, n_val, K)
    val = (mean.argmax(-1) == vy).double().mean(-1).tolist()
    return {
        **{k: v for k, v in rec.items() if k not in ('val_curve', 'train_curve')},
        'ensemble_seeds': list(seeds), 'members': members,
        'val_acc_final': val[-1], 'val_acc_best': max(val),
        'val_acc_best_epoch': val.index(max(val)) + 1,
        'val_acc_last5_mean': sum(val[-5:]) / len(val[-5:]),
        'train_acc_final': sum(m['train_acc_final'] for m in members) / len(members),
        'val_curve': val,
        'n_parameters': rec['n_parameters'] * len(seeds),
        'wall_time_s': time.perf_counter() - t0,
    }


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
