"""Regenerate the shipped default models ``models/objects.pt`` and ``models/slip.pt``.

Both are trained on the synthetic NeuTouch-like sensor (``lsn_ros.data.synth``, two
fingers = 78 taxels) with fixed seeds: training data from one sample seed, held-out data
from another (the class definitions are shared through ``class_seed``), on the CPU, so a
run gives the same files back. Each model gets a model card ``<task>.md``
(:mod:`lsn_ros.modelcard`) beside it.

* :func:`train_objects_select`: the objects candidates of :data:`OBJECTS_SELECT`, picked
  on a validation split (:mod:`lsn_ros.candidates`), the linear anchor beside them;
  :func:`train_task`: one model of :data:`TASKS`, no selection.
* :func:`train_slip`: the slip candidates of :data:`SLIP` on hold / event windows,
  picked on validation under a live decision cost.
* :func:`train_slip_stream`: :data:`SLIP_STREAM`, a model trained on windows as the
  streaming engine sees them (:func:`onset_window_set`), its alarm policy and the model
  (it or the previous shipped one) picked on a replayed validation stream.

The held-out seed is only evaluated, never used to choose. Nothing here needs rclpy.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import json
import os
from pathlib import Path
import re
import shutil
import time
from typing import Any, Sequence, TYPE_CHECKING

import numpy as np
import torch

from . import modelcard
from .candidates import (CandidateError, load_kept_rows, logreg_baseline, ObjectsCandidate,
                         pick_live, policy_key, predict, rounded_costs, SLIP_GOAL,
                         SlipCandidate, step_cost_ms, stream_eval, train_objects_candidate,
                         train_slip_candidate, window_kinds, window_metrics)
from .data.onset import onset_prefix_window_arrays, onset_window_arrays

if TYPE_CHECKING:
    from .data.binning import BinningConfig

#: Hybrid_SRM_FC's default recipe augments (spike drop, time shift): the shipped models'
#: recipes say explicitly whether they augment, so they train as they were trained
NO_AUG = {'spike_drop': 0.0, 'time_shift': 0}

TASKS = {
    'objects': {'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32},
                'train_seed': 1, 'test_seed': 2, 'train_per_class': 16, 'test_per_class': 6,
                'epochs': 12, 'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG}},
}

#: the slip task: candidates (the shipped model is one of them), references trained and
#: reported beside them. SRM targets 80 / 5 spikes at T = 150 bins: VT-SNN's and
#: TactileLocNeurons' slip configuration; psi 2: TactileLocNeurons' ``TIME_CONSTANT`` for
#: slip (``snn_timestep.py``, see ``srm_fc.time_weight``).
SRM_SLIP = {'hidden': 32, 'target_true': 80, 'target_false': 5}
SLIP: dict = {
    'train_seed': 1, 'test_seed': 2, 'train_per_class': 200, 'test_per_class': 50,
    'val_frac': 0.2, 'seed': 0, 'stride': 10,
    'candidates': {
        'hybrid_srm_fc': {'model_kwargs': {**SRM_SLIP, 'psi': 2.0}, 'epochs': 60,
                          'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG}},
        'hybrid_lif_gnn': {'model_kwargs': {}, 'epochs': 12, 'recipe': {}},
    },
    'references': {
        'tactile_snn': {'model_kwargs': dict(SRM_SLIP), 'epochs': 60,
                        'recipe': {'lr': 1e-2, 'weight_decay': 0.0}},
    },
}

#: the objects task picked on validation: each candidate is trained on the training
#: seed's bag with a stratified validation split carved from it; the best validation
#: epoch's weights are kept, the candidate with the best validation accuracy (among those
#: whose per-bin live step costs under ``max_step_ms`` at p50) is shipped. The held-out
#: seed is only evaluated, once, after the pick; the linear anchor (``lsn_ros.anchor``,
#: chunks / log / C picked on the same validation split) is reported beside them.
OBJECTS_SELECT: dict = {
    'train_seed': 1, 'test_seed': 2, 'train_per_class': 100, 'test_per_class': 10,
    'val_frac': 0.2, 'seed': 0, 'max_step_ms': 2.0,
    # candidates: Hybrid_SRM_FC's default recipe (the reference's RMSProp lr 1e-3, L2 0.5,
    # 500 epochs, plus the augmentation and the hidden width 128 chosen on real-data
    # validation), the same with the previous default width 32, and a fast recipe (lr 1e-2,
    # no L2, 60 epochs) with the recipe levers (dropout, augmentation, width) on it;
    # Hybrid_LIF_GNN's default recipe on both finger layouts
    'candidates': {
        'hybrid_srm_fc, default recipe': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {}, 'epochs': 500, 'recipe': {}},
        'hybrid_srm_fc, default recipe, hidden 32 (the previous default)': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32}, 'epochs': 500,
            'recipe': {}},
        'hybrid_srm_fc, fast': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG}},
        'hybrid_srm_fc, fast + dropout 0.2': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'dropout': 0.2, **NO_AUG}},
        'hybrid_srm_fc, fast + spike drop 0.1, shift 5': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'spike_drop': 0.1,
                       'time_shift': 5}},
        'hybrid_srm_fc, fast + dropout 0.2, spike drop 0.1, shift 5': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'dropout': 0.2, 'spike_drop': 0.1,
                       'time_shift': 5}},
        'hybrid_srm_fc, fast, hidden 128': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 128}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG}},
        'hybrid_srm_fc, fast, hidden 128 + spike drop 0.1, shift 5': {
            'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 128}, 'epochs': 60,
            'recipe': {'lr': 1e-2, 'weight_decay': 0.0, 'spike_drop': 0.1,
                       'time_shift': 5}},
        # Hybrid_LIF_GNN with its full default recipe (Adam amsgrad lr 1e-3, 50 epochs);
        # its per-bin live step stays under max_step_ms (models/objects.md lists it)
        'hybrid_lif_gnn, default recipe': {
            'model': 'hybrid_lif_gnn', 'model_kwargs': {}, 'epochs': 50, 'recipe': {}},
        'hybrid_lif_gnn, default recipe, stacked fingers': {
            'model': 'hybrid_lif_gnn', 'model_kwargs': {'finger_layout': 'stacked'},
            'epochs': 50, 'recipe': {}},
        'hybrid_lif_gnn, default recipe, stacked fingers, conv 32, FC 64/128': {
            'model': 'hybrid_lif_gnn', 'model_kwargs': {
                'finger_layout': 'stacked', 'conv_channels': 32, 'hidden': [64, 128]},
            'epochs': 50, 'recipe': {}},
    },
}

#: streaming-matched slip training (fast from the TRUE onset, judged only by the streaming
#: eval): windows as the SlipEngine's staggered streamers see them at a decision
#: (``lsn_ros.data.dataset.onset_windows``); validation = ``val_frac`` of the training
#: seed's episodes (stratified), written to their own bag and replayed through the engine;
#: the alarm policy is picked on that validation stream; the held-out seed is judged once.
SLIP_STREAM: dict = {
    'train_seed': 1, 'test_seed': 2, 'train_per_class': 600, 'test_per_class': 50,
    'val_frac': 0.1, 'seed': 0, 'model': 'hybrid_srm_fc',
    'model_kwargs': {**SRM_SLIP, 'psi': 2.0}, 'epochs': 15,
    'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG},
    # per episode: windows ending before the event; after it, d >= d_min bins (slip label
    # in slip episodes; stable episodes from d = 0), half of them within d_early bins
    'windows': {'n_before': 1, 'n_after': 4, 'd_min': 8, 'd_early': 40},
    # node parameters tried on validation (the node's defaults first)
    'policies': [dict(stride=s, on_threshold=on, off_threshold=round(on - 0.2, 2),
                      debounce=db)
                 for s, on, db in ((10, 0.6, 2), (10, 0.7, 2), (10, 0.8, 2), (10, 0.8, 3),
                                   (5, 0.7, 2), (5, 0.8, 3), (5, 0.8, 4))],
}
#: the name of the model trained by :func:`train_slip_stream` / of the previous one
NEW, PREVIOUS = 'onset-windows (new)', 'episode-windows (previous)'


def make_portable(path: Path, *, rename_sources: bool = True) -> None:
    """Rewrite a shipped checkpoint's provenance without this machine's temporary paths:
    the command's ``/tmp``, ``/root``, ``/home`` paths become ``<tmp>``, the host is
    dropped and, with ``rename_sources``, the training bags are named by what generated
    them (``synthetic/<bag name>``; the sha256 stays; a source without a ``path``, such as
    a generated window set, stays as it is). Weights, config and the rest unchanged
    (re-saved through ``save_checkpoint``).
    """
    from .checkpoint import load_checkpoint, save_checkpoint
    ck = load_checkpoint(path)
    prov = dict(ck.provenance)
    if rename_sources:
        prov['sources'] = [{**src, 'path': f"synthetic/{Path(src['path']).name}"}
                           if 'path' in src else src for src in prov.get('sources') or []]
    prov['command'] = re.sub(r'(?:/tmp|/root|/home)/\S*', '<tmp>', prov.get('command', ''))
    prov.pop('host', None)
    save_checkpoint(path, model=ck.model, classes=ck.classes, binning=ck.binning,
                    layout=ck.layout, location_order=ck.location_order, provenance=prov)


def _load_average() -> list[float]:
    return [round(v, 2) for v in os.getloadavg()]


def _dump(path: Path, info: dict[str, Any]) -> None:
    path.write_text(json.dumps(info, indent=2, default=str))


# --------------------------------------------------------------------------- objects
def train_task(task: str, out_dir: Path, work: Path, *, epochs: int | None = None,
               progress: bool = True) -> dict:
    """Train :data:`TASKS` ``[task]`` (final weights, no selection) into
    ``out_dir/<task>.pt`` with its card; ``{'task', 'accuracy', 'path', 'wall_s'}``."""
    from . import datasets, train
    from .checkpoint import load_checkpoint
    from .data import synth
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
    test_ds = datasets.open_bags([te], task=task, binning=binning)
    train_ds = datasets.open_bags([tr], task=task, binning=binning)
    acc = train.accuracy(ck.model, test_ds)
    card = out_dir / f'{task}.md'
    card.write_text(modelcard.task_card(task, spec, ck, acc, len(train_ds), len(test_ds),
                                        wall, out, torch.get_num_threads()))
    print(f'{task}: {spec["model"]} -> {out} ({out.stat().st_size / 1e3:.0f} kB), held-out '
          f'synthetic accuracy {acc * 100:.1f} % ({len(test_ds)} samples), {wall:.0f} s')
    return {'task': task, 'accuracy': acc, 'path': str(out), 'wall_s': wall}


@dataclass(frozen=True)
class _ObjectsData:
    """The objects bags and splits every candidate of one run shares."""

    binning: BinningConfig
    bag: Path
    dataset: Any
    full: Any
    train: Any
    val: Any
    test: Any
    per_class: tuple[int, int]

    def record(self, spec: dict[str, Any]) -> dict[str, Any]:
        """The summary's ``data``."""
        return {'generator': 'lsn_ros.data.synth', 'train_seed': spec['train_seed'],
                'test_seed': spec['test_seed'], 'train_per_class': self.per_class[0],
                'test_per_class': self.per_class[1], 'train_windows': len(self.train),
                'val_windows': len(self.val), 'test_windows': len(self.test)}

    def merge_key(self, spec: dict[str, Any]) -> dict[str, Any]:
        """What a kept summary's ``data`` must hold to join the pick."""
        return {'train_windows': len(self.train), 'val_windows': len(self.val),
                'test_windows': len(self.test), 'train_seed': spec['train_seed'],
                'test_seed': spec['test_seed']}


def _objects_data(spec: dict[str, Any], work: Path, per_class: int | None) -> _ObjectsData:
    """The training / held-out bags of ``spec`` (``per_class`` grasps per class, the
    held-out bag a quarter of it, else the spec's), read and carved."""
    from . import datasets as ds_mod
    from .data import synth
    ntr = per_class or spec['train_per_class']
    nte = spec['test_per_class'] if per_class is None else max(2, per_class // 4)
    binning = synth.binning_for('objects')
    tr_bag = synth.make('objects', work, seed=spec['train_seed'], per_class=ntr,
                        name='objects_train')
    te_bag = synth.make('objects', work, seed=spec['test_seed'], per_class=nte,
                        name='objects_test')
    tr_ds = ds_mod.open_bags([tr_bag], task='objects', binning=binning)
    te_ds = ds_mod.open_bags([te_bag], task='objects', binning=binning)
    full, test = ds_mod.as_tensor_set(tr_ds), ds_mod.as_tensor_set(te_ds)
    a, b = ds_mod.carve_validation(full.labels, spec['val_frac'], spec['seed'])
    return _ObjectsData(binning, tr_bag, tr_ds, full, full.subset(a), full.subset(b), test,
                        (ntr, nte))


def _objects_rows(spec: dict[str, Any], data: _ObjectsData, work: Path, *,
                  epochs: int | None, models: list[str] | None, progress: bool,
                  keep_dir: Path | None) -> dict[str, ObjectsCandidate]:
    """Train the spec's candidates (those named in ``models``, by name or registry name,
    when given)."""
    rows: dict[str, ObjectsCandidate] = {}
    parts = {'train': data.train, 'val': data.val, 'heldout': data.test}
    for i, (name, cfg) in enumerate(spec['candidates'].items()):
        if models is not None and name not in models and cfg['model'] not in models:
            continue
        rows[name] = train_objects_candidate(
            i, name, cfg, bag=data.bag, dataset=data.dataset, binning=data.binning,
            parts=parts, seed=spec['seed'], val_frac=spec['val_frac'], epochs=epochs,
            work=work, keep_dir=keep_dir, progress=progress)
    return rows


def _with_kept(spec: dict[str, Any], rows: dict[str, ObjectsCandidate],
               kept: dict[str, ObjectsCandidate]) -> dict[str, ObjectsCandidate]:
    """Trained and kept rows in the spec's order (unknown names last). A kept row whose
    checkpoint exists gets its live step measured again, in this process (merged runs
    may have trained side by side, sharing the cores: the tie-break compares like with
    like)."""
    from .checkpoint import load_checkpoint
    kept = {k: dataclasses.replace(r, step_ms=step_cost_ms(load_checkpoint(r.path).model))
            if Path(r.path).is_file() else r for k, r in kept.items()}
    order = list(spec['candidates'])
    rows = dict(sorted({**kept, **rows}.items(),
                       key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
    if not rows:
        raise CandidateError('no objects candidate trained or kept: name --objects-models, '
                             'or give --objects-merge summaries')
    return rows


def _objects_anchor(spec: dict[str, Any], data: _ObjectsData) -> dict[str, Any]:
    """The linear anchor, its configuration picked on the same validation split (same
    carve, same seed), then refitted on training + validation, as ``lsn-ros crossval
    --model anchor``."""
    from .anchor import fit_anchor
    lin, fit = fit_anchor(data.full, n_classes=len(data.full.classes),
                          val_frac=spec['val_frac'], seed=spec['seed'])
    return {'model': 'anchor', 'chosen': fit.chosen, 'val_accuracy': fit.val_accuracy,
            'train_accuracy': float((predict(lin, data.train.x) == data.train.labels).mean()),
            'heldout_accuracy': float((predict(lin, data.test.x) == data.test.labels).mean())}


def _ship_objects(pick: ObjectsCandidate, kept: set[str], prev_picks: set[str],
                  dst: Path) -> None:
    """Copy the pick's checkpoint to ``dst`` (made portable); a pick among the ``kept``
    rows whose checkpoint was not kept must be a kept run's own pick, still in ``dst``.

    Raises:
        CandidateError: a kept pick whose checkpoint is gone.
    """
    if pick.model in kept and not Path(pick.path).is_file():
        if pick.model not in prev_picks or not dst.exists():
            raise CandidateError(f"the pick {pick.model!r} is a kept row whose checkpoint "
                                 'was not kept; rerun it (--objects-models)')
        return  # the shipped file is that row's checkpoint: keep it as it is
    shutil.copyfile(pick.path, dst)
    make_portable(dst)


def train_objects_select(out_dir: Path, work: Path, *, goal_ref: str,
                         epochs: int | None = None, per_class: int | None = None,
                         models: list[str] | None = None, progress: bool = True,
                         keep_dir: Path | None = None, merge: list[Path] | None = None,
                         spec: dict[str, Any] = OBJECTS_SELECT) -> dict:
    """Train the objects candidates, pick on validation, write ``objects.pt`` + card.

    ``models``: train only these candidates (names or registry names); ``[]`` trains
    none (with ``merge``: only pick among kept rows). ``keep_dir``: also keep every
    trained candidate's checkpoint there (``objects_candidates/``) and the summary.
    ``merge``: kept ``objects_summary.json`` files; their rows for candidates not trained
    in this call join the pick (same data, splits and seed), marked with the time they
    were trained. A kept row can be shipped when its kept checkpoint still exists (or it
    is that run's shipped model, still in ``out_dir/objects.pt``). Parallel runs of
    disjoint candidate sets, merged by a last run that trains none, give the table of one
    run. ``goal_ref``: where the card's goal against the anchor is stated.

    Returns:
        The run's record (also ``keep_dir/objects_summary.json``): ``rows`` (name ->
        :meth:`~lsn_ros.candidates.ObjectsCandidate.record`), ``anchor``, ``pick``,
        ``max_step_ms``, ``val_frac``, ``data``, ``threads``, ``load_average``,
        ``trained_at``.

    Raises:
        CandidateError: no row to pick from, a summary of other data, or a kept pick
            whose checkpoint is gone.
    """
    from .checkpoint import load_checkpoint
    data = _objects_data(spec, work, per_class)
    rows = _objects_rows(spec, data, work, epochs=epochs, models=models, progress=progress,
                         keep_dir=keep_dir)
    kept, prev_picks = load_kept_rows(merge or [], data.merge_key(spec), rows)
    rows = _with_kept(spec, rows, kept)
    anchor = _objects_anchor(spec, data)
    pick = pick_live(list(rows.values()), lambda r: r.cost_ms, spec['max_step_ms'])
    dst = out_dir / 'objects.pt'
    _ship_objects(pick, set(kept), prev_picks, dst)
    info = {'rows': {k: r.record() for k, r in rows.items()}, 'anchor': anchor,
            'pick': pick.model, 'max_step_ms': spec['max_step_ms'],
            'val_frac': spec['val_frac'], 'data': data.record(spec),
            'threads': torch.get_num_threads(), 'load_average': _load_average(),
            'trained_at': time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}
    (out_dir / 'objects.md').write_text(modelcard.objects_card(info, load_checkpoint(dst), dst,
                                                               goal_ref=goal_ref))
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        _dump(keep_dir / 'objects_summary.json', info)
    print(f"objects: shipped {pick.model} -> {dst}; anchor held-out "
          f"{anchor['heldout_accuracy'] * 100:.1f} %", flush=True)
    return info


# --------------------------------------------------------------------------- slip
@dataclass(frozen=True)
class _SlipData:
    """The slip bags and window splits every candidate of one run shares."""

    binning: BinningConfig
    bag: Path
    dataset: Any
    train: Any
    val: Any
    test: Any
    classes: list[str]
    te_kinds: list[str]


def _slip_data(spec: dict[str, Any], work: Path, ntr: int, nte: int) -> _SlipData:
    from . import datasets
    from .data import synth
    binning = datasets.binning_for('slip')
    t0 = time.time()
    tr_bag = synth.make('slip', work, seed=spec['train_seed'], per_class=ntr,
                        name='slip_train')
    te_bag = synth.make('slip', work, seed=spec['test_seed'], per_class=nte,
                        name='slip_test')
    print(f'slip data: {time.time() - t0:.0f} s', flush=True)
    tr_ds = datasets.open_bags([tr_bag], task='slip', binning=binning)
    te_ds = datasets.open_bags([te_bag], task='slip', binning=binning)
    full, test = datasets.as_tensor_set(tr_ds), datasets.as_tensor_set(te_ds)
    a, b = datasets.carve_validation(full.labels, spec['val_frac'], spec['seed'])
    return _SlipData(binning, tr_bag, tr_ds, full.subset(a), full.subset(b), test,
                     list(full.classes), window_kinds(te_ds, te_bag))


def _slip_data_record(spec: dict[str, Any], data: _SlipData, ntr: int,
                      nte: int) -> dict[str, Any]:
    from .data import synth
    return {'generator': 'lsn_ros.data.synth (slip)', 'train_seed': spec['train_seed'],
            'test_seed': spec['test_seed'], 'train_episodes_per_class': ntr,
            'test_episodes_per_class': nte, 'train_windows': len(data.train),
            'val_windows': len(data.val), 'test_windows': len(data.test),
            'train_slip_windows': int((data.train.labels == data.classes.index('slip'))
                                      .sum()),
            'kinds': {'slip': list(synth.SLIP_KINDS), 'stable': list(synth.STABLE_KINDS),
                      'speeds': list(synth.SPEEDS), 'grasps': list(synth.GRASPS)}}


def _slip_rows(spec: dict[str, Any], data: _SlipData, rate: float, work: Path, *,
               epochs: int | None, models: list[str] | None,
               progress: bool) -> dict[str, SlipCandidate]:
    """Train the spec's candidates, then its references (only those in ``models`` when
    it is non-empty)."""
    rows: dict[str, SlipCandidate] = {}
    todo = {**{k: (v, True) for k, v in spec['candidates'].items()},
            **{k: (v, False) for k, v in spec['references'].items()}}
    for name, (cfg, candidate) in todo.items():
        if models and name not in models:
            continue
        rows[name] = train_slip_candidate(
            name, cfg, candidate, bag=data.bag, dataset=data.dataset, binning=data.binning,
            val=data.val, test=data.test, classes=data.classes, te_kinds=data.te_kinds,
            rate=rate, stride=spec['stride'], seed=spec['seed'], val_frac=spec['val_frac'],
            epochs=epochs, work=work, progress=progress)
    return rows


def train_slip(out_dir: Path, work: Path, *, epochs: int | None = None,
               per_class: int | None = None, models: list[str] | None = None,
               max_decision_ms: float = 1.0, progress: bool = True,
               keep_dir: Path | None = None, spec: dict[str, Any] = SLIP) -> dict:
    """Train the slip candidates and references, pick and write ``slip.pt`` + card.

    The most accurate candidate on validation among those whose live decision costs under
    ``max_decision_ms`` at p50 (a load spike on a shared machine must not pick the
    model), ties to the cheaper one; a logistic regression on chunked counts beside them.
    The record is written to ``work/slip_summary.json`` (and ``keep_dir``, with every
    trained checkpoint).

    Raises:
        ValueError: no candidate trained (``models`` names only references).
    """
    from .checkpoint import load_checkpoint
    ntr = per_class or spec['train_per_class']
    nte = per_class or spec['test_per_class']
    data = _slip_data(spec, work, ntr, nte)
    rate = float(data.test.x.float().mean())
    rows = _slip_rows(spec, data, rate, work, epochs=epochs, models=models,
                      progress=progress)
    base = logreg_baseline(data.train, data.val, data.test, data.classes, data.te_kinds)
    print(f"slip logreg: val {base['val_accuracy'] * 100:.1f} %, held-out "
          f"{base['heldout']['accuracy'] * 100:.1f} %", flush=True)
    pick = pick_live([r for r in rows.values() if r.candidate], lambda r: r.decision_ms,
                     max_decision_ms)
    dst = out_dir / 'slip.pt'
    shutil.copyfile(pick.path, dst)
    make_portable(dst)
    info = {'rows': {k: r.record() for k, r in rows.items()}, 'baseline': base,
            'pick': pick.model, 'max_decision_ms': max_decision_ms, 'rate': rate,
            'data': _slip_data_record(spec, data, ntr, nte), 'val_frac': spec['val_frac'],
            'threads': torch.get_num_threads(), 'load_average': _load_average()}
    (out_dir / 'slip.md').write_text(modelcard.slip_card(info, load_checkpoint(dst), dst))
    _dump(work / 'slip_summary.json', info)
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        _dump(keep_dir / 'slip_summary.json', info)
        for r in rows.values():
            shutil.copyfile(r.path, keep_dir / Path(r.path).name)
    print(f"slip: shipped {pick.model} -> {dst}", flush=True)
    return info


def recard_slip(out_dir: Path, summary: Path, *, spec: dict[str, Any] = SLIP) -> None:
    """Rewrite ``slip.md`` from a kept :func:`train_slip` summary; the shipped model's
    cost measured now."""
    from .bench.models import slip_stream_cost
    from .checkpoint import load_checkpoint
    info = json.loads(summary.read_text())
    dst = out_dir / 'slip.pt'
    ck = load_checkpoint(dst)
    cost = slip_stream_cost(ck.model, rate=info['rate'], windows=8, stride=spec['stride'])
    info['rows'][info['pick']]['cost_ms'] = rounded_costs(cost)
    info['cost_load_average'] = _load_average()
    (out_dir / 'slip.md').write_text(modelcard.slip_card(info, ck, dst))
    print(f"{out_dir / 'slip.md'}: cost {info['rows'][info['pick']]['cost_ms']}, load "
          f"{info['cost_load_average']}")


def card_from_summary(out_dir: Path, summary: Path, *, goal_ref: str) -> None:
    """Rewrite ``out_dir/slip.md`` from a kept summary: of :func:`train_slip_stream`
    (it has ``validation``) as it is, of :func:`train_slip` through :func:`recard_slip`.
    ``goal_ref``: where the streaming goal is stated."""
    from .checkpoint import load_checkpoint
    info = json.loads(summary.read_text())
    if 'validation' not in info:
        recard_slip(out_dir, summary)
        return
    dst = out_dir / 'slip.pt'
    (out_dir / 'slip.md').write_text(modelcard.slip_stream_card(info, load_checkpoint(dst),
                                                                dst, goal_ref=goal_ref))


# --------------------------------------------------------------------------- slip (stream)
def onset_window_set(episodes: Sequence[Any], binning: BinningConfig, classes: list[str], *,
                     n_bins: int, seed: int, n_before: int, n_after: int, d_min: int,
                     d_early: int, min_age: int | None = None,
                     prefixes: Sequence[int] | None = None) -> Any:
    """A ``TensorSet`` (``classes``, ``binning``) of
    :func:`lsn_ros.data.onset.onset_window_arrays` over ``episodes``: before the event
    ``stable``; after it the episode's label (slip: ``d >= d_min``); ``min_age`` as in
    ``onset_windows`` (None: half a window). With ``prefixes`` (prefix lengths, bins):
    whole windows with the label after each of them as ``y_steps``
    (:func:`lsn_ros.data.onset.onset_prefix_window_arrays`; ``min_age`` unused)."""
    from . import datasets
    if prefixes is not None:
        x, y, ys = onset_prefix_window_arrays(
            episodes, binning, classes, n_bins=n_bins, seed=seed, n_before=n_before,
            n_after=n_after, d_min=d_min, d_early=d_early, prefixes=prefixes)
        return datasets.TensorSet(torch.from_numpy(x), torch.from_numpy(y),
                                  classes=classes, binning=binning,
                                  y_steps=torch.from_numpy(ys))
    x, y = onset_window_arrays(episodes, binning, classes, n_bins=n_bins, seed=seed,
                               n_before=n_before, n_after=n_after, d_min=d_min,
                               d_early=d_early, min_age=min_age)
    return datasets.TensorSet(torch.from_numpy(x), torch.from_numpy(y), classes=classes,
                              binning=binning)


@dataclass(frozen=True)
class _StreamData:
    """The episodes, bags and onset windows of one streaming run."""

    binning: BinningConfig
    classes: list[str]
    n_train_eps: int
    n_val_eps: int
    val_bag: Path
    test_bag: Path
    train: Any
    val: Any


def _stream_data(spec: dict[str, Any], work: Path, ntr: int, nte: int) -> _StreamData:
    """Episodes of the training seed carved (stratified) into training / validation, the
    validation ones written to a bag, the held-out seed's bag, the onset windows."""
    from . import datasets
    from .data import synth
    from .data.layout import neutouch
    sspec = synth.SlipSpec(per_class=ntr)
    layout = neutouch(2)
    binning = dataclasses.replace(datasets.binning_for('slip'), n_taxels=layout.n_locations)
    classes = ['slip', 'stable']
    t0 = time.time()
    eps = synth.generate_slip(sspec, spec['train_seed'])
    labels = np.array([classes.index(e.label) for e in eps])
    a, b = datasets.carve_validation(labels, spec['val_frac'], spec['seed'])
    tr_eps, va_eps = [eps[i] for i in a], [eps[i] for i in b]
    meta = {'task': 'slip', 'seed': spec['train_seed'], 'validation_of_seed': True,
            'episodes': [int(i) for i in b]}
    va_bag = synth.write_slip_bag(work / 'slip_val', va_eps, gap_ns=int(sspec.gap_s * 1e9),
                                  meta=meta, packet_ns=2 * sspec.bin_ns)
    te_bag = synth.make('slip', work, seed=spec['test_seed'], per_class=nte,
                        name='slip_test')
    w = spec['windows']
    tr_set = onset_window_set(tr_eps, binning, classes, n_bins=sspec.n_bins,
                              seed=spec['seed'], **w)
    va_set = onset_window_set(va_eps, binning, classes, n_bins=sspec.n_bins,
                              seed=spec['seed'] + 1, **w)
    tr_set.layout = va_set.layout = layout
    tr_set.sources = [{'generator': 'lsn_ros.data.synth.generate_slip',
                       'seed': spec['train_seed'], 'per_class': ntr,
                       'episodes': [int(i) for i in a]}]
    print(f'slip stream data: {len(tr_set)} train / {len(va_set)} val windows, '
          f'{time.time() - t0:.0f} s', flush=True)
    return _StreamData(binning, classes, len(tr_eps), len(va_eps), va_bag, te_bag, tr_set,
                       va_set)


def _brief(r: dict[str, Any]) -> str:
    """One log line of a stream result."""
    lat, p = r['latency_ms'], r['policy']
    txt = (f"[stride {p['stride']} on {p['on_threshold']} deb {p['debounce']}] recall "
           f"{r['detected']}/{r['n_slip']}, FA {r['false_alarms']}/{r['stable_windows']}")
    if lat['p50'] is not None:
        txt += f", lat p50 {lat['p50']:.0f} p99 {lat['p99']:.0f} ms"
    return txt


def _stream_pick(spec: dict[str, Any], cands: dict[str, Path], data: _StreamData
                 ) -> tuple[dict[str, list[dict]], str, dict[str, Any], dict[str, Any]]:
    """Every candidate at every policy on the validation stream; the best (candidate,
    policy) by :func:`~lsn_ros.candidates.policy_key`; held out, once: the pick at its
    policy, every candidate at the node's defaults. ``(val, pick, policy, held)``."""
    val: dict[str, list[dict]] = {}
    for name, path in cands.items():
        val[name] = [stream_eval(path, data.val_bag, pol) for pol in spec['policies']]
        best = min(val[name], key=policy_key)
        print(f"slip val {name}: default {_brief(val[name][0])}; best {_brief(best)}",
              flush=True)
    best_of = {n: min(v, key=policy_key) for n, v in val.items()}
    pick = min(best_of, key=lambda n: policy_key(best_of[n]))
    policy = best_of[pick]['policy']
    held = {n: {'default': stream_eval(p, data.test_bag, spec['policies'][0])}
            for n, p in cands.items()}
    held[pick]['picked'] = stream_eval(cands[pick], data.test_bag, policy)
    for n in held:
        print(f"slip held-out {n}: {', '.join(f'{k} {_brief(v)}' for k, v in held[n].items())}",
              flush=True)
    return val, pick, policy, held


def _stream_windows(cands: dict[str, Path], data: _StreamData
                    ) -> tuple[dict[str, Any], dict[str, Any], Any]:
    """Window level: each candidate on the validation onset windows and on the episode
    windows of the held-out bag; the baseline trained on the onset windows.
    ``(windows, baseline, held-out tensor set)``."""
    from . import datasets
    from .checkpoint import load_checkpoint
    te_ds = datasets.open_bags([data.test_bag], task='slip', binning=data.binning)
    test = datasets.as_tensor_set(te_ds)
    te_kinds = window_kinds(te_ds, data.test_bag)
    win = {}
    for n, p in cands.items():
        m = load_checkpoint(p).model
        win[n] = {'val_onset_windows': window_metrics(predict(m, data.val.x), data.val.labels,
                                                      data.classes),
                  'heldout_episode_windows': window_metrics(predict(m, test.x), test.labels,
                                                            data.classes, te_kinds)}
    base = logreg_baseline(data.train, data.val, test, data.classes, te_kinds)
    return win, base, test


def _stream_record(spec: dict[str, Any], data: _StreamData, test: Any, ntr: int,
                   nte: int) -> dict[str, Any]:
    return {'train_windows': len(data.train), 'val_windows': len(data.val),
            'train_episodes': data.n_train_eps, 'val_episodes': data.n_val_eps,
            'test_episodes': 2 * nte, 'test_windows': len(test), 'train_per_class': ntr,
            'train_slip_windows': int((data.train.labels == 0).sum())}


def _write_stream(out_dir: Path, work: Path, info: dict[str, Any], new: bool,
                  cands: dict[str, Path], keep_dir: Path | None, goal_ref: str) -> None:
    """The record, and the card: the new model's, or the kept model's card with the
    stream tables (re)placed at its end."""
    from .checkpoint import load_checkpoint
    dst = out_dir / 'slip.pt'
    _dump(work / 'slip_stream_summary.json', info)
    if new:
        (out_dir / 'slip.md').write_text(modelcard.slip_stream_card(
            info, load_checkpoint(dst), dst, goal_ref=goal_ref))
    elif (out_dir / 'slip.md').is_file():
        card = (out_dir / 'slip.md').read_text()
        card = card.split(modelcard.stream_title(goal_ref))[0].rstrip('\n') + '\n\n'
        (out_dir / 'slip.md').write_text(card + modelcard.stream_section(info,
                                                                         goal_ref=goal_ref))
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        _dump(keep_dir / 'slip_stream_summary.json', info)
        for p in cands.values():
            shutil.copyfile(p, keep_dir / p.name)


def train_slip_stream(out_dir: Path, work: Path, *, goal_ref: str,
                      epochs: int | None = None, per_class: int | None = None,
                      progress: bool = True, keep_dir: Path | None = None,
                      previous: Path | None = None,
                      spec: dict[str, Any] = SLIP_STREAM) -> dict:
    """Train the streaming-matched Hybrid_SRM_FC, pick the alarm policy on validation,
    compare with ``previous`` (the shipped model) on the same validation stream, and ship
    the better one with its card; held-out numbers once, at the end. ``goal_ref``: where
    the streaming goal is stated. The record goes to ``work/slip_stream_summary.json``
    (and ``keep_dir``, with both checkpoints)."""
    from . import train
    from .bench.models import slip_stream_cost
    from .checkpoint import load_checkpoint
    ntr = per_class or spec['train_per_class']
    nte = per_class or spec['test_per_class']
    data = _stream_data(spec, work, ntr, nte)
    ep = epochs or spec['epochs']
    out = work / 'slip_stream.pt'
    t1 = time.time()
    train.train_from_bags([], model=spec['model'], out=out, task='slip', binning=data.binning,
                          model_kwargs=spec['model_kwargs'], seed=spec['seed'], epochs=ep,
                          recipe=spec['recipe'], val_frac=0.0, device='cpu',
                          progress=progress, dataset=data.train)
    wall = time.time() - t1
    print(f'slip stream training: {wall:.0f} s', flush=True)
    cands = {NEW: out}
    if previous is not None and previous.is_file():
        cands[PREVIOUS] = work / 'slip_previous.pt'
        shutil.copyfile(previous, cands[PREVIOUS])
    val, pick, policy, held = _stream_pick(spec, cands, data)
    win, base, test = _stream_windows(cands, data)
    cost = slip_stream_cost(load_checkpoint(cands[pick]).model,
                            rate=float(test.x.float().mean()), windows=8,
                            stride=policy['stride'])
    new = pick == NEW
    if new:
        shutil.copyfile(cands[pick], out_dir / 'slip.pt')
        make_portable(out_dir / 'slip.pt')
    info = {'pick': pick, 'policy': policy, 'validation': val, 'heldout': held,
            'windows': win, 'baseline': base, 'cost_ms': rounded_costs(cost),
            'spec': {k: v for k, v in spec.items() if k != 'policies'},
            'n_policies': len(spec['policies']), 'goal': SLIP_GOAL,
            'data': _stream_record(spec, data, test, ntr, nte),
            'epochs': ep, 'train_wall_s': round(wall, 1), 'threads': torch.get_num_threads(),
            'load_average': _load_average()}
    _write_stream(out_dir, work, info, new, cands, keep_dir, goal_ref)
    print(f"slip: {'shipped' if new else 'kept'} {pick} with {policy} -> "
          f"{out_dir / 'slip.pt'}", flush=True)
    return info
