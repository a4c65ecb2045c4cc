"""The paper's evaluation protocol, reported honestly.

``k`` rounds; in each, a stratified 80/20 train/test split (an equal class distribution,
as in the paper's Sec. 4) and a model trained **from scratch** on the 80 %. Reported:

* ``accuracy_*`` — the honest number: test accuracy of the **final** model of each round
  (``--select final``, default), or of the epoch picked on a validation split carved out
  of the round's training part (``--select val``); the test split decides nothing.
* ``best_epoch_accuracy_*`` — *the paper's optimistic protocol*: the best test accuracy
  over all epochs (test accuracy logged each epoch and maximised after the fact). Shown
  only to compare with the published tables; it over-states generalisation.

Data: ``--bags BAG...`` (the product path: bags recorded with ``ros2 bag record`` or made
with ``lsn-ros convert``), or ``--tactilesgnet DIR`` for a TactileSGNet release folder
(``sample_<i>_label_<k>.npy``, e.g. the unzipped Objects-v0 ``Ev-Objects``; its
``train/`` and ``test/`` are pooled before splitting, as the paper re-splits).

The JSON (``--json OUT``) is rewritten after every round, so a long run that is stopped
still leaves the rounds it finished (``completed_splits``).

``--jobs J`` runs the rounds in J worker processes (:func:`job_plan`): J streams of whole
rounds, one core each, then the rounds left over (5 rounds on 2 jobs: one) side by side
with the freed cores as torch threads, so no core idles while the last round trains. The
parts are merged (:func:`merge_reports`) into the same report a serial run writes, with
``parallel_plan`` saying which round ran where and with how many threads.

The linear anchor (``--model anchor``, :mod:`lsn_ros.anchor`) runs through the same
protocol: per round, its chunk count k, log-or-not and C are picked on a validation split
carved from the round's training part (``--anchor-val-frac``, 0.2) and it is refitted on
the whole training part (no epochs); ``rounds[i]['anchor']`` records the grid and the choice.

Derived datasets (reproducible): ``--class-subset 3 5 ...`` keeps only
those label ids (relabelled 0..k-1 in the given order, before the splits are drawn);
``--train-per-class N`` keeps N (seeded, stratified) samples per class of each round's
training part (the test part is unchanged).
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import time
from typing import Any, Sequence, TYPE_CHECKING

import numpy as np
import torch

from .datasets import (TensorSet, add_bag_flags, as_tensor_set, bag_flags, binning_for, build_for,
                       carve_validation, dataset_meta, load_tactilesgnet, open_bags,
                       per_class_subset, restrict_classes, stratified_splits,
                       MERGE_BINS_HELP, merge_time_bins)
from .distributed import resolve_device
from .provenance import machine, provenance, versions
from .cliconfig import add_config_flags
from .recipe import resolve_precision, resolve_recipe
from .runlog import plot_curves, write_metrics_csv
from .train import (add_run_flags, add_training_flags, fit, import_plugins, parse_model_args,
                    predict_tensor_set, print_config, recipe_from_args, write_config)

if TYPE_CHECKING:
    from .data.binning import BinningConfig

#: keys every crossval JSON has (the records' contract; make_results reads them)
REQUIRED_KEYS = ('model', 'accuracy_mean', 'accuracy_std', 'accuracy_per_split',
                 'best_epoch_accuracy_mean', 'epochs', 'wall_time_s')


def _std(v: Sequence[float]) -> float:
    return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def crossval(ds: Any, model: str, *, splits: int = 5, test_frac: float = 0.2,
             epochs: int | None = None, seed: int = 0, select: str = 'final',
             val_frac: float = 0.1, model_kwargs: dict[str, Any] | None = None,
             recipe: dict[str, Any] | None = None, device: str = 'cpu',
             progress: bool = False, json_out: str | os.PathLike | None = None,
             dataset_name: str | None = None, save_ckpt: str | os.PathLike | None = None,
             log: Any = None, rounds: Sequence[int] | None = None,
             train_per_class: int | None = None, anchor_val_frac: float = 0.2,
             anchor_grid: dict[str, Sequence[Any]] | None = None,
             log_dir: str | os.PathLike | None = None,
             merge_bins: int = 1) -> dict[str, Any]:
    """Run the protocol (module docstring) and return the report dict.

    Args:
        ds: a dataset of ``(x (L, C, T), y)`` with ``.classes`` (and ``.layout``,
            ``.binning``, ``.sources`` for the report), e.g. ``BagDataset``.
        model: registry name.
        splits: number of rounds k.
        test_frac: test fraction of each stratified split (0.2).
        epochs: epochs per round (default: the model's recipe).
        seed: split seed; round r initialises the model with ``seed + r``.
        select: ``'final'`` (honest: last epoch) or ``'val'`` (best epoch on a validation
            split of ``val_frac`` carved out of the round's training part).
        model_kwargs, recipe: model hyper-parameters and recipe overrides.
        json_out: write the report here after every round.
        dataset_name: label for the report (default: from the dataset's sources).
        save_ckpt: write the last round's model as a checkpoint (for eval/energy).
        rounds: run only these round indices (0-based) of the k splits.
        train_per_class: keep only this many samples per class of each training part.
        anchor_val_frac, anchor_grid: validation fraction and grid of the closed-form
            ``anchor`` model (:func:`lsn_ros.anchor.fit_anchor`).
        log_dir: write ``metrics.csv`` (a row per round and epoch) after every epoch and
            ``curves.png`` after every round here (:mod:`lsn_ros.runlog`).
        log: a text stream for progress lines (the precision, each round and epoch).
        merge_bins: every model (the anchor too) sees ``ds`` with this many consecutive
            time bins merged into one (:func:`lsn_ros.datasets.merge_time_bins`; 1: as
            is); the report records it (``merge_bins``, ``binning``) when above 1.

    Returns:
        The report (``REQUIRED_KEYS`` and more: per-split histories, best epochs, ...).
    """
    t_start = time.perf_counter()
    full = merge_time_bins(as_tensor_set(ds), merge_bins)
    meta = dataset_meta(full if full.classes is not None else ds)
    split_list = stratified_splits(full.labels, n_splits=splits, test_frac=test_frac,
                                   seed=seed)
    todo = list(range(splits)) if rounds is None else list(rounds)
    probe = build_for(model, full, model_kwargs, seed)
    closed = bool(getattr(probe, 'CLOSED_FORM', False))
    rec, choice = resolve_precision(
        resolve_recipe(probe, {**(recipe or {}), 'epochs': 0 if closed else epochs}),
        resolve_device(device))
    if log is not None and not closed:
        print(f'[crossval {model}] precision {choice.precision}: {choice.reason}', file=log,
              flush=True)
    report = _new_report(model, full, meta, rec, closed=closed, splits=splits,
                         test_frac=test_frac, seed=seed, select=select, val_frac=val_frac,
                         model_kwargs=model_kwargs, device=device, dataset_name=dataset_name,
                         train_per_class=train_per_class, anchor_val_frac=anchor_val_frac)
    if merge_bins > 1:
        report.update(merge_bins=int(merge_bins), binning=_plain_binning(full.binning))
    # the hyper-parameters the rounds ran with, defaults resolved (what model_kwargs left
    # out can change with a release: the table must say what it measured)
    report['model_config'] = {k: v for k, v in probe.config['kwargs'].items()
                              if k != 'coords'}
    report['n_parameters'] = sum(q.numel() for q in probe.parameters())
    report['precision_choice'] = choice.to_dict()
    del probe
    if closed:
        grid = dict(anchor_grid or {})
        for k in ('n_chunks', 'log'):  # a --model-arg pins that axis of the grid
            if k in (model_kwargs or {}):
                grid[k] = [(model_kwargs or {})[k]]
    for r in todo:
        tr_idx, te_idx = split_list[r]
        t0 = time.perf_counter()
        tr, te = full.subset(tr_idx), full.subset(te_idx)
        if train_per_class:
            tr = tr.subset(per_class_subset(tr.labels, train_per_class, seed + r))
        if closed:
            net, hist, extra, msg = _anchor_round(report, r, tr, te, seed=seed, grid=grid,
                                                  val_frac=anchor_val_frac, t0=t0)
        else:
            net, hist, extra, msg = _epoch_round(
                report, r, tr, te, full, model=model, model_kwargs=model_kwargs, recipe=rec,
                seed=seed, select=select, val_frac=val_frac, device=device,
                progress=progress, log=log, t0=t0, log_dir=log_dir)
        _emit(report, t_start, json_out)
        if log is not None:
            print(f'[crossval {model}] {msg}', file=log, flush=True)
        if save_ckpt is not None and r == todo[-1]:
            _save_round(save_ckpt, net, meta, seed=seed, r=r, te_idx=te_idx, recipe=rec,
                        hist=hist, extra=extra)
    _emit(report, t_start, json_out)
    return report


def _new_report(model: str, full: TensorSet, meta: dict[str, Any], rec: dict[str, Any], *,
                closed: bool, splits: int, test_frac: float, seed: int, select: str,
                val_frac: float, model_kwargs: dict[str, Any] | None, device: str,
                dataset_name: str | None, train_per_class: int | None,
                anchor_val_frac: float) -> dict[str, Any]:
    """The report before the first round: the protocol, the recipe, empty per-split lists."""
    report: dict[str, Any] = {
        'model': model, 'dataset': dataset_name or _name_of(meta['sources']),
        'n_samples': len(full), 'n_classes': len(meta['classes']),
        'input_shape': list(full.x.shape[1:]),
        'protocol': (f'{splits} rounds of a stratified {1 - test_frac:.0%}/{test_frac:.0%} '
                     'split, each trained from scratch; accuracy_* = test accuracy of the '
                     + ('final model' if select == 'final' else
                        f'epoch picked on a {val_frac:.0%} validation split carved out of '
                        'the training part') +
                     "; best_epoch_accuracy_* = the paper's optimistic protocol (best test "
                     'accuracy over epochs)'),
        'select': select, 'val_frac': val_frac if select == 'val' else 0.0,
        'splits': splits, 'test_frac': test_frac, 'seed': seed, 'epochs': int(rec['epochs']),
        'recipe': rec, 'model_kwargs': model_kwargs or {}, 'device': str(device),
        'accuracy_per_split': [], 'best_epoch_accuracy_per_split': [],
        'best_epoch_per_split': [], 'final_epoch_test_accuracy_per_split': [],
        'split_wall_time_s': [], 'rounds': [], 'histories': [],
        'completed_splits': 0, 'versions': versions(), 'machine': machine(),
        'train_per_class': train_per_class,
        'class_subset': (meta['sources'] or {}).get('class_subset')
        if isinstance(meta['sources'], dict) else None,
    }
    if closed:
        report['protocol'] = (
            f'{splits} rounds of a stratified {1 - test_frac:.0%}/{test_frac:.0%} split; in '
            f'each, chunks k, log-or-not and C picked on a {anchor_val_frac:.0%} validation '
            'split carved out of the training part, then refitted (L-BFGS, to convergence) '
            'on the whole training part; accuracy_* = test accuracy of that model (no '
            'epochs: best_epoch_accuracy_* = accuracy_*)')
        report.update(select='val', val_frac=anchor_val_frac, fit='closed-form L-BFGS',
                      chosen_per_split=[], fit_time_s_per_split=[])
    return report


def _plain_binning(binning: BinningConfig | dict[str, Any] | None) -> dict[str, Any] | None:
    """A binning as a JSON-ready dict (``None`` stays ``None``)."""
    if binning is None or isinstance(binning, dict):
        return binning
    return binning.to_dict()


def _emit(report: dict[str, Any], t_start: float,
          json_out: str | os.PathLike | None) -> None:
    """Update the summary numbers and rewrite ``json_out`` (atomically) if given."""
    acc = report['accuracy_per_split']
    best = report['best_epoch_accuracy_per_split']
    report.update(
        accuracy_mean=float(np.mean(acc)) if acc else None,
        accuracy_std=_std(acc) if acc else None,
        best_epoch_accuracy_mean=float(np.mean(best)) if best else None,
        best_epoch_accuracy_std=_std(best) if best else None,
        std_ddof=1, completed_splits=len(acc),
        wall_time_s=time.perf_counter() - t_start, machine=machine())
    if json_out is not None:
        p = Path(json_out)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + '.tmp')
        tmp.write_text(json.dumps(report, indent=1))
        os.replace(tmp, p)


def _anchor_round(report: dict[str, Any], r: int, tr: TensorSet, te: TensorSet, *,
                  seed: int, grid: dict[str, Sequence[Any]], val_frac: float,
                  t0: float) -> tuple[Any, None, dict[str, Any], str]:
    """Round ``r`` of the closed-form anchor: fit (grid on a carved validation split),
    test, append to ``report``. Returns ``(model, None, checkpoint extra, log line)``."""
    from .anchor import fit_anchor
    net, af = fit_anchor(tr, n_classes=report['n_classes'], val_frac=val_frac,
                         seed=seed + r, grid=grid, threads=torch.get_num_threads())
    c, n = predict_tensor_set(net, te, device='cpu')
    acc = c / n
    for key in ('accuracy_per_split', 'best_epoch_accuracy_per_split',
                'final_epoch_test_accuracy_per_split'):
        report[key].append(acc)
    report['best_epoch_per_split'].append(0)
    report['split_wall_time_s'].append(time.perf_counter() - t0)
    report['chosen_per_split'].append(af.chosen)
    report['fit_time_s_per_split'].append(af.fit_time_s)
    report['rounds'].append({'round': r, 'n_train': len(tr), 'n_test': len(te),
                             'n_val': af.n_val, 'selected_epoch': None,
                             'anchor': af.to_dict()})
    report['histories'].append([])
    msg = (f'round {r} ({r + 1} of {report["splits"]}): test acc {acc:.4f} (chosen {af.chosen}, '
           f'val {af.val_accuracy:.4f}, fit {af.fit_time_s:.1f} s)')
    return net, None, {'anchor': af.to_dict()}, msg


def _epoch_round(report: dict[str, Any], r: int, tr: TensorSet, te: TensorSet,
                 full: TensorSet, *, model: str, model_kwargs: dict[str, Any] | None,
                 recipe: dict[str, Any], seed: int, select: str, val_frac: float,
                 device: str, progress: bool, log: Any, t0: float,
                 log_dir: str | os.PathLike | None = None
                 ) -> tuple[Any, Any, dict[str, Any], str]:
    """Round ``r`` trained from scratch with :func:`lsn_ros.train.fit` (test accuracy
    logged per epoch, never used to select), appended to ``report``. Returns ``(model,
    History, checkpoint extra, log line)``."""
    va = None
    if select == 'val':
        a, b = carve_validation(tr.labels, val_frac, seed + r)
        tr, va = tr.subset(a), tr.subset(b)
    net = build_for(model, full, model_kwargs, seed + r)

    def epoch_log(h: Any) -> None:
        if log_dir is not None:
            _write_log(report, h.epochs, r, log_dir)
        if log is not None:
            e = h.epochs[-1]
            print(f'[crossval {model}] round {r} epoch {e["epoch"]}: loss '
                  f'{e["loss"]:.4f} train {e["train_acc"]:.3f}'
                  + (f' val {e["val_acc"]:.3f}' if 'val_acc' in e else '')
                  + f' (test logged {e["test_acc"]:.3f}) {e["time_s"]:.0f} s',
                  file=log, flush=True)
    hist = fit(net, tr, val_ds=va, test_ds=te, recipe=recipe, seed=seed + r, device=device,
               select=select, progress=progress, on_epoch_end=epoch_log)
    c, n = predict_tensor_set(net, te, device=resolve_device(device))
    acc = c / n
    test_curve = [e['test_acc'] for e in hist.epochs]
    best_i = int(np.argmax(test_curve)) if test_curve else -1
    report['accuracy_per_split'].append(acc)
    report['best_epoch_accuracy_per_split'].append(
        float(test_curve[best_i]) if test_curve else acc)
    report['best_epoch_per_split'].append(best_i + 1)
    report['final_epoch_test_accuracy_per_split'].append(
        float(test_curve[-1]) if test_curve else acc)
    report['split_wall_time_s'].append(time.perf_counter() - t0)
    report['rounds'].append({'round': r, 'n_train': len(tr), 'n_test': len(te),
                             'n_val': len(va) if va is not None else 0,
                             'selected_epoch': hist.best_val_epoch if select == 'val'
                             else len(hist.epochs)})
    report['histories'].append(hist.epochs)
    if log_dir is not None:
        _write_log(report, [], r, log_dir, plot=True)
    msg = (f'round {r} ({r + 1} of {report["splits"]}): test acc {acc:.4f} (best epoch '
           f'{best_i + 1}: '
           f'{report["best_epoch_accuracy_per_split"][-1]:.4f}) in '
           f'{report["split_wall_time_s"][-1]:.0f} s')
    return net, hist, {'n_samples': len(full)}, msg


def _write_log(report: dict[str, Any], current: Sequence[dict[str, Any]], r: int,
               log_dir: str | os.PathLike, plot: bool = False) -> None:
    """``metrics.csv`` of the finished rounds' histories plus round ``r``'s epochs so far
    (``current``); with ``plot``, ``curves.png`` too."""
    rows = [{'round': rnd['round'], **e}
            for rnd, hist in zip(report['rounds'], report['histories']) for e in hist]
    rows += [{'round': r, **e} for e in current]
    write_metrics_csv(rows, Path(log_dir) / 'metrics.csv', lead=('round',))
    if plot:
        plot_curves(rows, Path(log_dir) / 'curves.png', group='round',
                    title=f"crossval {report['model']} "
                          f"({(report['recipe'].get('precision') or 'fp32')})")


def _save_round(path: str | os.PathLike, net: Any, meta: dict[str, Any], *, seed: int, r: int,
                te_idx: Any, recipe: Any, hist: Any, extra: dict[str, Any]) -> None:
    """The last round's model as a self-describing checkpoint (``--checkpoint``)."""
    from .checkpoint import save_checkpoint
    save_checkpoint(path, model=net, classes=meta['classes'],
                    binning=meta['binning'], layout=meta['layout'],
                    provenance=provenance(
                        sources=meta['sources'], seed=seed + r, recipe=recipe,
                        history=hist,
                        extra={'crossval_round': r, **extra,
                               'precision_choice': (hist.precision_choice
                                                    if hist is not None else None),
                               'test_indices': [int(i) for i in te_idx],
                               'crossval_split_seed': seed}))


def merge_reports(reports: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Combine reports of the same protocol run as separate ``--rounds`` (e.g. two
    processes in parallel) into one, as if one run had done every round.

    ``wall_time_s`` of the result is the longest part (the parts ran concurrently);
    ``wall_time_serial_s`` the sum.

    Raises:
        ValueError: if the parts differ in model, recipe, splits or seed, or overlap.
    """
    if not reports:
        raise ValueError('nothing to merge')
    same = ('model', 'splits', 'test_frac', 'seed', 'epochs', 'recipe', 'select',
            'model_kwargs', 'n_samples', 'dataset')
    base = reports[0]
    for r in reports[1:]:
        diff = [k for k in same if r.get(k) != base.get(k)]
        if diff:
            raise ValueError(f'cannot merge crossval reports that differ in {diff}')
    rows = []
    for rep in reports:
        for i, rnd in enumerate(rep['rounds']):
            rows.append((rnd['round'], rep, i))
    seen = [r for r, _, _ in rows]
    if len(set(seen)) != len(seen):
        raise ValueError(f'rounds overlap between the parts: {sorted(seen)}')
    rows.sort(key=lambda t: t[0])
    out = {k: v for k, v in base.items()}
    per = ('accuracy_per_split', 'best_epoch_accuracy_per_split', 'best_epoch_per_split',
           'final_epoch_test_accuracy_per_split', 'split_wall_time_s', 'rounds', 'histories')
    for k in per + ('chosen_per_split', 'fit_time_s_per_split'):
        if all(k in rep for _, rep, _ in rows):
            out[k] = [rep[k][i] for _, rep, i in rows]
    acc, best = out['accuracy_per_split'], out['best_epoch_accuracy_per_split']
    out.update(accuracy_mean=float(np.mean(acc)), accuracy_std=_std(acc),
               best_epoch_accuracy_mean=float(np.mean(best)),
               best_epoch_accuracy_std=_std(best), completed_splits=len(acc),
               wall_time_s=max(r['wall_time_s'] for r in reports),
               wall_time_serial_s=sum(r['wall_time_s'] for r in reports),
               parallel_parts=len(reports),
               machine_parts=[r.get('machine') for r in reports])
    return out


def job_plan(rounds: Sequence[int], jobs: int, cpus: int) -> list[list[dict[str, Any]]]:
    """Phases of ``--jobs``: each phase is parts run concurrently, each part
    ``{'rounds': [...], 'threads': t}``. Phase 1: ``jobs`` streams over the first
    ``len(rounds) // jobs * jobs`` rounds (round-robin), ``cpus // jobs`` threads each;
    phase 2: the remaining rounds one per part, sharing all ``cpus``.

    >>> job_plan([0, 1, 2, 3, 4], 2, 2)  # doctest: +NORMALIZE_WHITESPACE
    [[{'rounds': [0, 2], 'threads': 1}, {'rounds': [1, 3], 'threads': 1}],
     [{'rounds': [4], 'threads': 2}]]
    """
    rounds, jobs, cpus = list(rounds), max(1, int(jobs)), max(1, int(cpus))
    n_full = len(rounds) // jobs * jobs
    phases = []
    if n_full:
        phases.append([{'rounds': rounds[j:n_full:jobs], 'threads': max(1, cpus // jobs)}
                       for j in range(jobs)])
    tail = rounds[n_full:]
    if tail:
        phases.append([{'rounds': [r], 'threads': max(1, cpus // len(tail))} for r in tail])
    return phases


def _job(ns: argparse.Namespace) -> None:
    """One ``--jobs`` worker (a spawned process): this part's rounds as a plain run."""
    rc = run(ns)
    if rc:
        raise SystemExit(rc)


def _run_jobs(args: argparse.Namespace) -> int:
    """``--jobs``: the plan's phases of worker processes, then one merged report."""
    import multiprocessing as mp
    rounds = list(range(args.splits)) if args.rounds is None else list(args.rounds)
    if not rounds:
        print('lsn-ros crossval: error: no rounds to run', file=sys.stderr)
        return 2
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    phases = job_plan(rounds, args.jobs, cpus)
    ctx = mp.get_context('spawn')
    t0 = time.perf_counter()
    parts: list[Path] = []
    plan_rec = []
    for ph, phase in enumerate(phases):
        procs = []
        for part in phase:
            out = Path(f'{args.json}.part{len(parts)}.json')
            parts.append(out)
            plan_rec.append({**part, 'phase': ph + 1})
            ns = argparse.Namespace(**{**vars(args), 'jobs': 1, 'rounds': part['rounds'],
                                       'log_dir': None,
                                       'compare_to': None,
                                       'threads': part['threads'], 'json': str(out),
                                       'checkpoint': args.checkpoint if rounds[-1] in
                                       part['rounds'] else None})
            proc = ctx.Process(target=_job, args=(ns,), name=f'crossval-part{len(parts)}')
            proc.start()
            procs.append((proc, part))
        try:
            for proc, _ in procs:
                proc.join()
        except BaseException:
            for proc, _ in procs:
                proc.terminate()
            raise
        failed = [part['rounds'] for proc, part in procs if proc.exitcode != 0]
        if failed:
            print(f'lsn-ros crossval: error: the worker(s) for rounds {failed} failed (see '
                  f'above); the finished parts are in {args.json}.part*.json', file=sys.stderr)
            return 2
    rep = merge_reports([json.loads(p.read_text()) for p in parts])
    rep.update(wall_time_s=time.perf_counter() - t0, parallel_plan=plan_rec, jobs=args.jobs)
    Path(args.json).write_text(json.dumps(rep, indent=1))
    if getattr(args, 'log_dir', None):
        _write_log(rep, [], rep['rounds'][-1]['round'], args.log_dir, plot=True)
    for p in parts:
        p.unlink()
    print(f"{rep['model']}: accuracy {rep['accuracy_mean']:.4f} ± {rep['accuracy_std']:.4f} "
          f"(honest, {rep['select']}); best-epoch-on-test (paper's optimistic protocol) "
          f"{rep['best_epoch_accuracy_mean']:.4f}; {rep['wall_time_s']:.0f} s on "
          f"{args.jobs} jobs -> {args.json}")
    return 0


def _name_of(sources: Any) -> str:
    if isinstance(sources, dict) and 'class_subset' in sources:
        return f"{_name_of(sources.get('parent'))} classes {sources['class_subset']}"
    if isinstance(sources, dict) and 'tactilesgnet_folder' in sources:
        return Path(sources['tactilesgnet_folder']).name
    if isinstance(sources, (list, tuple)) and sources:
        first = sources[0]
        p = first.get('path') if isinstance(first, dict) else first
        return f'{len(sources)} bag(s) from {Path(str(p)).parent}'
    return 'dataset'


def _add_data_flags(p: argparse.ArgumentParser) -> None:
    """The data options: the source (``--bags`` | ``--tactilesgnet`` | ``--merge``), task,
    topic, bag flags, layout and binning."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument('--bags', nargs='+', metavar='BAG', help='labelled rosbag2 bags')
    src.add_argument('--tactilesgnet', metavar='DIR',
                     help='a TactileSGNet release folder (sample_<i>_label_<k>.npy)')
    src.add_argument('--merge', nargs='+', metavar='JSON',
                     help='merge reports of runs over disjoint --rounds into --json')
    p.add_argument('--task', choices=['objects', 'slip'], default='objects',
                   help='objects (20 ms bins) or slip (1 ms bins); sets binning defaults')
    p.add_argument('--topic', default=None,
                   help="event topic in the bags (default: the bags' event topic)")
    add_bag_flags(p)
    from .data.layout import LAYOUT_HELP
    p.add_argument('--layout', default=None, metavar='NAME|YAML',
                   help=LAYOUT_HELP + ' (default: the layout stored in the bags)')
    p.add_argument('--bin-duration', type=float, default=None, metavar='S',
                   help='bin duration in seconds (default: task default)')
    p.add_argument('--threshold', type=int, default=None,
                   help='events per bin a channel must exceed (0 for converted 0/1 data; '
                        'default: task default)')
    p.add_argument('--n-bins', type=int, default=None, metavar='T',
                   help='bins per window (default: task default)')


#: ``lsn-ros`` reads ``--config`` before parsing (:func:`lsn_ros.cliconfig.parse_with_config`)
CONFIG_FILE = True


def add_arguments(p: argparse.ArgumentParser) -> None:
    _add_data_flags(p)
    p.add_argument('--model', help='registry name (required unless --merge)')
    p.add_argument('--model-arg', action='append', default=[], metavar='KEY=VALUE',
                   help='model hyper-parameter (value parsed as JSON if possible); repeat')
    p.add_argument('--splits', type=int, default=5,
                   help='rounds k: k stratified train/test splits, a model trained from '
                        'scratch on each')
    p.add_argument('--test-frac', type=float, default=0.2,
                   help='test fraction of each stratified split')
    p.add_argument('--rounds', type=int, nargs='+', default=None,
                   help='run only these 0-based rounds of the k splits (default: all)')
    add_training_flags(p)
    p.add_argument('--select', choices=['final', 'val'], default='final',
                   help='final: last epoch; val: best epoch on a validation split carved '
                        'out of the training part (never the test split)')
    p.add_argument('--val-frac', type=float, default=0.1,
                   help="with --select val: the validation fraction carved out of each "
                        "round's training part")
    p.add_argument('--class-subset', type=int, nargs='+', default=None, metavar='ID',
                   help='derived dataset: keep only these label ids (relabelled 0..k-1)')
    p.add_argument('--train-per-class', type=int, default=None, metavar='N',
                   help='derived dataset: keep N samples per class of each training part')
    p.add_argument('--anchor-val-frac', type=float, default=0.2,
                   help='anchor model: validation fraction carved from each training part')
    p.add_argument('--merge-bins', type=int, default=1, metavar='K', help=MERGE_BINS_HELP)
    add_run_flags(p, progress_default=False)
    p.add_argument('--jobs', type=int, default=1, metavar='J',
                   help='run the rounds in J processes (J streams of rounds on a core each, '
                        'then the leftover rounds with the freed cores as threads; one '
                        'merged report)')
    p.add_argument('--json', required=True, metavar='OUT',
                   help='the report (JSON), rewritten after every round')
    p.add_argument('--compare-to', nargs='+', default=None, metavar='BASELINE.json',
                   help='at the end, print the paired comparison against these crossval '
                        'records of the same rounds, e.g. the anchor (lsn-ros compare)')
    p.add_argument('--checkpoint', '--save-ckpt', dest='checkpoint', default=None,
                   metavar='CKPT', help="also save the last round's model (for eval / "
                                        'energy; --save-ckpt: the same)')
    p.add_argument('--name', default=None,
                   help='dataset label in the report (default: from the data sources)')
    p.add_argument('--cache-dir', default=None,
                   help='binning cache folder (default: no cache)')
    p.add_argument('--log-dir', default=None, metavar='DIR',
                   help='write metrics.csv (a row per round and epoch), curves.png and '
                        'config.yaml here')
    add_config_flags(p, 'crossval')


def build_parser() -> argparse.ArgumentParser:
    """The ``lsn-ros crossval`` parser."""
    from .cliconfig import DefaultsHelpFormatter
    p = argparse.ArgumentParser(prog='lsn-ros crossval', description=__doc__.split('\n')[0],
                                formatter_class=DefaultsHelpFormatter)
    add_arguments(p)
    return p


def run(args: argparse.Namespace) -> int:
    if getattr(args, 'print_config', False):
        return print_config(args, build_parser(), 'crossval')
    if args.threads:
        torch.set_num_threads(args.threads)
    import_plugins(args.plugin)
    if getattr(args, 'log_dir', None) and not args.merge:
        write_config(args, build_parser(), args.log_dir, 'crossval')
    if getattr(args, 'compare_to', None):
        from .compare import PairingError, precheck_against
        try:  # a wrong baseline is refused now, not after the training
            precheck_against(args.compare_to, **({} if args.merge else {
                'seed': args.seed, 'splits': args.splits, 'test_frac': args.test_frac}))
        except PairingError as exc:
            print(f'lsn-ros crossval: error: --compare-to: {exc}', file=sys.stderr)
            return 2
    if args.merge:
        try:
            rep = merge_reports([json.loads(Path(f).read_text()) for f in args.merge])
        except (ValueError, OSError, KeyError) as exc:
            print(f'lsn-ros crossval: error: cannot merge: {exc}', file=sys.stderr)
            return 2
        Path(args.json).write_text(json.dumps(rep, indent=1))
        print(f"merged {len(args.merge)} parts: {rep['model']} accuracy "
              f"{rep['accuracy_mean']:.4f} ± {rep['accuracy_std']:.4f} over "
              f"{rep['completed_splits']} rounds -> {args.json}")
        return _compared(args, rep)
    if not args.model:
        print('lsn-ros crossval: error: --model is required', file=sys.stderr)
        return 2
    if getattr(args, 'jobs', 1) > 1:
        rc = _run_jobs(args)
        return rc or _compared(args, json.loads(Path(args.json).read_text()))
    try:
        rep = crossval(_open_data(args), args.model, splits=args.splits, test_frac=args.test_frac,
                       epochs=args.epochs, seed=args.seed, select=args.select,
                       val_frac=args.val_frac, model_kwargs=parse_model_args(args.model_arg),
                       recipe=recipe_from_args(args),
                       device=args.device, progress=args.progress, json_out=args.json,
                       dataset_name=args.name, save_ckpt=args.checkpoint, log=sys.stderr,
                       rounds=args.rounds, train_per_class=args.train_per_class,
                       anchor_val_frac=args.anchor_val_frac,
                       log_dir=getattr(args, 'log_dir', None),
                       merge_bins=getattr(args, 'merge_bins', 1))
    except (ValueError, FileNotFoundError) as exc:
        print(f'lsn-ros crossval: error: {exc}', file=sys.stderr)
        return 2
    print(f"{rep['model']}: accuracy {rep['accuracy_mean']:.4f} ± {rep['accuracy_std']:.4f} "
          f"(honest, {rep['select']}); best-epoch-on-test (paper's optimistic protocol) "
          f"{rep['best_epoch_accuracy_mean']:.4f}; {rep['wall_time_s']:.0f} s -> {args.json}")
    return _compared(args, rep)


def _open_data(args: argparse.Namespace) -> Any:
    """The dataset the command line names (``--tactilesgnet`` or ``--bags`` with the
    binning options, then ``--class-subset``).

    Raises:
        ValueError, FileNotFoundError: bad data or options.
    """
    from .data.layout import resolve_layout
    layout = resolve_layout(args.layout)
    if args.tactilesgnet:
        ds = load_tactilesgnet(args.tactilesgnet, layout=layout)
    else:
        ds = open_bags(args.bags, task=args.task, topic=args.topic,
                       cache_dir=args.cache_dir, **bag_flags(args), layout=layout,
                       binning=binning_for(args.task, bin_duration_s=args.bin_duration,
                                           threshold=args.threshold, n_bins=args.n_bins))
    if args.class_subset:
        ds = restrict_classes(as_tensor_set(ds), args.class_subset)
    return ds


def _compared(args: argparse.Namespace, rep: dict[str, Any]) -> int:
    """0, after printing the paired comparison against ``--compare-to`` if given (2 with
    a one-line error if the rounds do not pair)."""
    if not getattr(args, 'compare_to', None):
        return 0
    from .compare import report_against
    return report_against(Path(args.json).name, rep, args.compare_to)
