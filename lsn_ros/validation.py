"""Validation-only recipe runs: train on a fitting part, judge on a validation part.

The test part of a protocol never reaches these functions: each takes the fitting and the
validation part of a training part and returns the fields of a validation record (the
schema of ``docs/results/validation/*.json``, read by ``scripts/make_results.py``):

* :func:`fit_on_validation`: one model, final weights, the validation accuracy of every
  epoch;
* :func:`select_on_validation`: the weights of the best epoch on an inner validation carve
  of the fitting part, judged once on the validation part;
* :func:`ensemble_on_validation`: one model per seed, the mean of their scores judged.

Each logs an epoch line to stderr (tagged ``[tag]``).
"""
from __future__ import annotations

import os
import sys
import time
from typing import Any, Callable

import torch

from .datasets import carve_validation
from .provenance import machine, versions
from .train import fit, predict_tensor_set

__all__ = ['run_fields', 'fit_on_validation', 'select_on_validation',
           'ensemble_on_validation']


def run_fields(net: torch.nn.Module, hist: Any, t0: float) -> dict[str, Any]:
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


def fit_on_validation(net: torch.nn.Module, fit_set: Any, val_set: Any, recipe: dict,
                      seed: int, tag: str,
                      on_epoch_end: Callable[[Any], None] | None = None) -> dict[str, Any]:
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
        **run_fields(net, hist, t0), 'n_fit': len(fit_set), 'n_val': len(val_set),
        'val_acc_final': val[-1], 'val_acc_best': max(val),
        'val_acc_best_epoch': val.index(max(val)) + 1,
        'val_acc_last5_mean': sum(val[-5:]) / len(val[-5:]),
        'train_acc_final': hist.epochs[-1]['train_acc'], 'val_curve': val,
    }


def select_on_validation(net: torch.nn.Module, fit_set: Any, val_set: Any, recipe: dict,
                         seed: int, inner_frac: float, tag: str) -> dict[str, Any]:
    """``--select val``: carve ``fit_set`` into inner fit / inner validation, train with
    ``select='val'`` on the inner part, judge the selected weights on ``val_set``."""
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
        **run_fields(net, hist, t0), 'n_fit': len(inner_fit),
        'n_inner_val': len(inner_val), 'n_val': len(val_set), 'select': 'val',
        'inner_val_frac': inner_frac, 'selected_epoch': hist.best_val_epoch,
        'val_acc_final': acc, 'val_acc_last5_mean': acc,
        'val_acc_best': max(outer), 'val_acc_best_epoch': outer.index(max(outer)) + 1,
        'train_acc_final': hist.epochs[hist.best_val_epoch - 1]['train_acc'],
        'val_curve': outer, 'inner_val_curve': [e['val_acc'] for e in hist.epochs],
    }


def ensemble_on_validation(build: Callable[[int], torch.nn.Module], fit_set: Any,
                           val_set: Any, recipe: dict, seeds: list[int],
                           tag: str) -> dict[str, Any]:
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
