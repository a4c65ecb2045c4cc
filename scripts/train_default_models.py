#!/usr/bin/env python
"""Regenerate the shipped default models ``models/objects.pt`` and ``models/slip.pt``.

Both are trained on the synthetic NeuTouch-like sensor (``lsn_ros.data.synth``, two
fingers = 78 taxels) with fixed seeds: training bags from one sample seed, held-out bags
from another (the class definitions are shared through ``class_seed``), so anyone gets the
same files back (CPU, deterministic). Each model gets a model card ``models/<task>.md``.

    python scripts/train_default_models.py                  # both tasks
    python scripts/train_default_models.py --tasks slip     # slip only (streaming-matched)
    python scripts/train_default_models.py --out /tmp/models --epochs-objects 2 \
        --epochs-slip 1 --slip-per-class 6                  # smoke

objects = ``hybrid_srm_fc`` (the paper's Hybrid_SRM_FC). slip (default,
``--slip-windows stream``, :func:`train_slip_stream`): ``hybrid_srm_fc`` trained on
windows as the streaming SlipEngine decides on them (``dataset.onset_windows``: the last
a = W/2..W bins, zero-padded, ending before or d ms after the slip onset / the stable
disturbance); the slip_detector parameters and the model (this one or the previously
shipped one) are picked on a validation stream (20 % of the training seed's episodes
replayed through the engine, judged from the true onsets), the held-out seed replayed
once at the end. ``--slip-windows episode`` (:func:`train_slip`): every candidate hybrid
(``hybrid_srm_fc``, ``hybrid_lif_gnn``) and the reference ``tactile_snn`` are trained on
the same training seeds; a stratified validation split carved from them picks each
model's epoch (best validation accuracy) and then the shipped model: the most accurate
candidate on validation among those whose live decision (two staggered streamers, the
running output every ``stride`` bins, ``lsn_ros.bench.models.slip_stream_cost``) costs
under ``--max-decision-ms`` at p50 in process, ties to the cheaper one. A logistic
regression on spike counts in time chunks (chunks and C picked on the same validation
split) is the baseline beside them. The held-out seed is only evaluated, never used to
choose.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
import time

import torch

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

#: Hybrid_SRM_FC's default recipe augments (spike drop, time shift; issue 12): the shipped
#: models' recipes say explicitly whether they augment, so they train as they were trained
NO_AUG = {'spike_drop': 0.0, 'time_shift': 0}

TASKS = {
    'objects': {'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 32},
                'train_seed': 1, 'test_seed': 2, 'train_per_class': 16, 'test_per_class': 6,
                'epochs': 12, 'recipe': {'lr': 1e-2, 'weight_decay': 0.0, **NO_AUG}},
}

#: the slip task: candidates (the shipped model is one of them), references trained and
#: reported beside them. SRM targets 80 / 5 spikes at T = 150 bins: VT-SNN's and
#: TactileLocNeurons' slip configuration (issue 11); psi 2: TactileLocNeurons'
#: ``TIME_CONSTANT`` for slip (``snn_timestep.py``, see ``srm_fc.time_weight``).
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


def _checkpoint_meta(task: str, ck, path: Path) -> dict:
    """What every model card states about the checkpoint itself (model, classes,
    binning, sensor)."""
    b = ck.binning
    return {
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
    }


def _card(task: str, spec: dict, ck, acc: float, n_train: int, n_test: int,
          wall_s: float, path: Path) -> str:
    from lsn_ros.serving import describe
    b = ck.binning
    meta = {
        **_checkpoint_meta(task, ck, path),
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
    from lsn_ros import datasets, train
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
    test_ds = datasets.open_bags([te], task=task, binning=binning)
    train_ds = datasets.open_bags([tr], task=task, binning=binning)
    acc = train.accuracy(ck.model, test_ds)
    card = out_dir / f'{task}.md'
    card.write_text(_card(task, spec, ck, acc, len(train_ds), len(test_ds), wall, out))
    print(f'{task}: {spec["model"]} -> {out} ({out.stat().st_size / 1e3:.0f} kB), held-out '
          f'synthetic accuracy {acc * 100:.1f} % ({len(test_ds)} samples), {wall:.0f} s')
    return {'task': task, 'accuracy': acc, 'path': str(out), 'wall_s': wall}


def make_portable(path: Path) -> None:
    """Rewrite a shipped checkpoint's provenance without this machine's temporary paths:
    its training bags are named by what generated them (``synthetic/<bag name>``; the
    sha256 stays), the command by the script's name. Weights, config and hash unchanged
    otherwise (re-saved through ``save_checkpoint``)."""
    import re
    from lsn_ros.checkpoint import load_checkpoint, save_checkpoint
    ck = load_checkpoint(path)
    prov = dict(ck.provenance)
    prov['sources'] = [{**src, 'path': f"synthetic/{Path(src['path']).name}"}
                       for src in prov.get('sources') or []]
    prov['command'] = re.sub(r'(?:/tmp|/root|/home)/\S*', '<tmp>', prov.get('command', ''))
    prov.pop('host', None)
    save_checkpoint(path, model=ck.model, classes=ck.classes, binning=ck.binning,
                    layout=ck.layout, location_order=ck.location_order, provenance=prov)


# --------------------------------------------------------------------------- objects
#: the objects task picked on validation (issue 12): each candidate hybrid is trained on
#: the training seed's bag with a stratified validation split carved from it; the best
#: validation epoch's weights are kept, the candidate with the best validation accuracy
#: (among those whose per-bin live step costs under ``max_step_ms`` at p50) is shipped.
#: The held-out seed is only evaluated, once, after the pick; the linear anchor
#: (``lsn_ros.anchor``, chunks / log / C picked on the same validation split) is reported
#: beside the candidates on the same splits.
OBJECTS_SELECT: dict = {
    'train_seed': 1, 'test_seed': 2, 'train_per_class': 100, 'test_per_class': 10,
    'val_frac': 0.2, 'seed': 0, 'max_step_ms': 2.0,
    # candidates: Hybrid_SRM_FC's default recipe (the reference's RMSProp lr 1e-3, L2 0.5,
    # 500 epochs, plus the augmentation and the hidden width 128 chosen on real-data
    # validation), the same with the previous default width 32, and a fast recipe (lr 1e-2,
    # no L2, 60 epochs) with issue 12's levers on it; Hybrid_LIF_GNN's default recipe on
    # both finger layouts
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
        # its per-bin live step is 1.0-1.7 ms at p50 (quiet machine), under max_step_ms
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


def _step_cost_ms(model, reps: int = 200) -> list[float]:
    """p50 / p99 ms of one live per-bin streamer step (batch 1, zero frames)."""
    import numpy as np
    L, C = model.n_locations, model.n_channels
    st = model.streamer(1)
    frame = torch.zeros(1, L, C)
    ts = []
    with torch.no_grad():
        for _ in range(reps):
            t = time.perf_counter()
            st.step(frame)
            ts.append((time.perf_counter() - t) * 1e3)
    return [round(float(np.percentile(ts, q)), 4) for q in (50, 99)]


def train_objects_select(out_dir: Path, work: Path, *, epochs: int | None = None,
                         per_class: int | None = None, models: list[str] | None = None,
                         progress: bool = True, keep_dir: Path | None = None,
                         merge: list[Path] | None = None) -> dict:
    """Train the objects candidates, pick on validation, write ``objects.pt`` + card.

    ``models``: train only these candidates (names or registry names); ``[]`` trains
    none (with ``merge``: only pick among kept rows). ``keep_dir``: also keep every
    trained candidate's checkpoint there (``objects_candidates/``) and the summary.
    ``merge``: kept ``objects_summary.json`` files; their rows for candidates not trained
    in this call join the pick (same data, splits and seed), marked with the time they
    were trained. A kept row can be shipped when its kept checkpoint still exists (or it
    is that run's shipped model, still in ``out_dir/objects.pt``). Parallel runs of
    disjoint candidate sets, merged by a last run that trains none, give the table of one
    run.
    """
    import shutil
    from lsn_ros import datasets as ds_mod, train
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.data import synth
    spec = OBJECTS_SELECT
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
    classes = list(full.classes)
    a, b = ds_mod.carve_validation(full.labels, spec['val_frac'], spec['seed'])
    tr_part, va_part = full.subset(a), full.subset(b)
    rows: dict[str, dict] = {}
    for i, (name, cfg) in enumerate(spec['candidates'].items()):
        if models is not None and name not in models and cfg['model'] not in models:
            continue
        ep = epochs or cfg['epochs']
        out = work / f'objects_{i}.pt'
        t1 = time.time()
        train.train_from_bags([tr_bag], model=cfg['model'], out=out, task='objects',
                              binning=binning, model_kwargs=cfg['model_kwargs'],
                              seed=spec['seed'], epochs=ep, recipe=cfg['recipe'] or None,
                              val_frac=spec['val_frac'], device='cpu', progress=progress,
                              dataset=tr_ds)
        wall = time.time() - t1
        if keep_dir is not None:
            kept_ck = keep_dir / 'objects_candidates' / f'objects_{i}.pt'
            kept_ck.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(out, kept_ck)
            out = kept_ck
        ck = load_checkpoint(out)
        acc = {k: float((_predict(ck.model, d.x) == d.labels).mean())
               for k, d in (('train', tr_part), ('val', va_part), ('heldout', test))}
        rows[name] = {'model': name, 'registry_name': cfg['model'], 'epochs': ep,
                      'best_val_epoch': ck.provenance.get('best_val_epoch'),
                      'model_kwargs': cfg['model_kwargs'],
                      'recipe': ck.provenance.get('recipe') or cfg['recipe'],
                      'parameters': sum(p.numel() for p in ck.model.parameters()),
                      'train_accuracy': acc['train'], 'val_accuracy': acc['val'],
                      'heldout_accuracy': acc['heldout'],
                      'step_ms': _step_cost_ms(ck.model), 'train_wall_s': round(wall, 1),
                      'path': str(out)}
        print(f"objects {name}: train {acc['train'] * 100:.1f} %, val "
              f"{acc['val'] * 100:.1f} % (epoch {rows[name]['best_val_epoch']}), "
              f"step p50 {rows[name]['step_ms'][0]:.3f} ms, {wall:.0f} s", flush=True)
    kept: dict[str, dict] = {}
    prev_picks = set()
    for summary in merge or []:
        prev = json.loads(Path(summary).read_text())
        if any(prev['data'].get(k) != v for k, v in (
                ('train_windows', len(tr_part)), ('val_windows', len(va_part)),
                ('test_windows', len(test)), ('train_seed', spec['train_seed']),
                ('test_seed', spec['test_seed']))):
            raise SystemExit(f'{summary}: trained on other data; rerun every candidate')
        when = prev.get('trained_at', 'an earlier run')
        prev_picks.add(prev['pick'])
        kept.update({k: {**r, 'kept_from': r.get('kept_from', when)}
                     for k, r in prev['rows'].items() if k not in rows and k not in kept})
    for r in kept.values():
        # live step costs of all rows measured in this one process (the merged runs may
        # have trained side by side, sharing the cores): the tie-break compares like
        # with like
        if Path(r['path']).is_file():
            r['step_ms'] = _step_cost_ms(load_checkpoint(r['path']).model)
    order = list(spec['candidates'])
    rows = dict(sorted({**kept, **rows}.items(),
                       key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
    if not rows:
        raise SystemExit('no objects candidate trained or kept: name --objects-models, or '
                         'give --objects-merge summaries')
    from lsn_ros.anchor import fit_anchor
    # the same validation split (same carve, same seed) picks the anchor's configuration;
    # it is then refitted on training + validation, as `lsn-ros crossval --model anchor`
    lin, fit = fit_anchor(full, n_classes=len(classes), val_frac=spec['val_frac'],
                          seed=spec['seed'])
    anchor = {'model': 'anchor', 'chosen': fit.chosen, 'val_accuracy': fit.val_accuracy,
              'train_accuracy': float((_predict(lin, tr_part.x) == tr_part.labels).mean()),
              'heldout_accuracy': float((_predict(lin, test.x) == test.labels).mean())}
    live = [r for r in rows.values() if r['step_ms'][0] < spec['max_step_ms']] or \
        list(rows.values())
    pick = max(live, key=lambda r: (r['val_accuracy'], -r['step_ms'][0]))
    dst = out_dir / 'objects.pt'
    if pick['model'] in kept and not Path(pick['path']).is_file():
        if pick['model'] not in prev_picks or not dst.exists():
            raise SystemExit(f"the pick {pick['model']!r} is a kept row whose checkpoint "
                             'was not kept; rerun it (--objects-models)')
        # the shipped file is that row's checkpoint: keep it as it is
    else:
        shutil.copyfile(pick['path'], dst)
        make_portable(dst)
    info = {'rows': rows, 'anchor': anchor, 'pick': pick['model'],
            'max_step_ms': spec['max_step_ms'], 'val_frac': spec['val_frac'],
            'data': {'generator': 'lsn_ros.data.synth', 'train_seed': spec['train_seed'],
                     'test_seed': spec['test_seed'], 'train_per_class': ntr,
                     'test_per_class': nte, 'train_windows': len(tr_part),
                     'val_windows': len(va_part), 'test_windows': len(test)},
            'threads': torch.get_num_threads(),
            'load_average': [round(v, 2) for v in os.getloadavg()],
            'trained_at': time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}
    (out_dir / 'objects.md').write_text(_objects_card(info, load_checkpoint(dst), dst))
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        (keep_dir / 'objects_summary.json').write_text(json.dumps(info, indent=2,
                                                                  default=str))
    print(f"objects: shipped {pick['model']} -> {dst}; anchor held-out "
          f"{anchor['heldout_accuracy'] * 100:.1f} %", flush=True)
    return info


def _versus_anchor(pick: dict, anchor: dict) -> str:
    """The card's sentence comparing the shipped model with the linear anchor on the
    held-out seed (issue 12's goal: at least the anchor's accuracy)."""
    gap = round((anchor['heldout_accuracy'] - pick['heldout_accuracy']) * 100, 1)
    fit = f"The shipped model fits its training windows to {pick['train_accuracy'] * 100:.0f} %"
    if gap > 0:
        return (f'{fit} and is {gap:g} points below the linear anchor on the held-out seed: '
                'on this synthetic sensor the hybrids do not yet reach the anchor (issue 12).')
    return (f"{fit} and {'matches' if gap == 0 else 'beats'} the linear anchor on the "
            f"held-out seed ({pick['heldout_accuracy'] * 100:.1f} vs "
            f"{anchor['heldout_accuracy'] * 100:.1f} %; issue 12 asks for at least the "
            'anchor).')


def _objects_card(info: dict, ck, path: Path) -> str:
    from lsn_ros.serving import describe
    b, d, pick = ck.binning, info['data'], info['rows'][info['pick']]
    meta = {
        **_checkpoint_meta('objects', ck, path),
        'data': {'generator': d['generator'], 'train_seed': d['train_seed'],
                 'test_seed': d['test_seed'], 'train_samples': d['train_windows'],
                 'val_samples': d['val_windows'], 'test_samples': d['test_windows']},
        'training': {'epochs': pick['epochs'], 'best_val_epoch': pick['best_val_epoch'],
                     'recipe': pick['recipe'], 'seed': 0, 'selected_on': 'validation',
                     'wall_time_s': pick['train_wall_s'], 'threads': info['threads']},
        'heldout_synthetic_accuracy': round(pick['heldout_accuracy'], 4),
        'anchor_heldout_accuracy': round(info['anchor']['heldout_accuracy'], 4),
        'size_bytes': path.stat().st_size,
    }
    when = {r['kept_from'] for r in info['rows'].values() if r.get('kept_from')}
    rows = ['| model | params | train | validation (picks) | held-out | live step p50 / p99 |',
            '|---|---|---|---|---|---|']
    for r in info['rows'].values():
        mark = ' **(shipped)**' if r['model'] == info['pick'] else ''
        mark += ' †' if r.get('kept_from') else ''
        rows.append(f"| `{r['model']}`{mark} | {r['parameters']} | "
                    f"{r['train_accuracy'] * 100:.1f} % | {r['val_accuracy'] * 100:.1f} % "
                    f"(epoch {r['best_val_epoch']} of {r['epochs']}) | "
                    f"{r['heldout_accuracy'] * 100:.1f} % | {r['step_ms'][0]:.3f} / "
                    f"{r['step_ms'][1]:.3f} ms |")
    an = info['anchor']
    rows.append(f"| `anchor` (linear; {an['chosen']}) | - | {an['train_accuracy'] * 100:.1f} % "
                f"| {an['val_accuracy'] * 100:.1f} % | {an['heldout_accuracy'] * 100:.1f} % "
                f"| - |")
    text = ['---', json.dumps(meta, indent=2), '---', '',
            f'# Default objects model: `{path.name}`', '',
            '- **Task**: grasped-object recognition on the synthetic NeuTouch-like sensor '
            f'({ck.layout.fingers} fingers, {ck.layout.n_locations} taxels, 2 polarities).',
            f'- **Model**: `{ck.model.config["name"]}` — {describe(ck.model)}.',
            f'- **Classes** ({len(ck.classes)}): {", ".join(ck.classes)}.',
            f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps} '
            f'(window {b.bin_duration_s * ck.model.n_steps:g} s), a channel fires when its '
            f'event count in a bin exceeds {b.threshold}.',
            f"- **How it was picked**: every candidate trained on {d['train_windows']} "
            f"windows of sample seed {d['train_seed']}; a stratified validation split of "
            f"{d['val_windows']} windows carved from the same seed picks each candidate's "
            f"epoch and then the shipped model (best validation accuracy among those whose "
            f"live per-bin step costs under {info['max_step_ms']:g} ms at p50). The "
            f"held-out seed {d['test_seed']} ({d['test_windows']} windows) was evaluated "
            f"once, after the pick. The linear anchor (`lsn_ros.anchor`, its chunks / log "
            f"/ C picked on the same validation split) is shown beside them.", '',
            *rows, '',
            *([f"† trained in another run of this script on the same data and splits "
               f"({', '.join(sorted(when))}), merged into this table (`--objects-merge`).", '']
              if when else []),
            _versus_anchor(pick, an), '',
            f"Machine: {info['threads']} torch thread(s), load average "
            f"{info['load_average']} at the end of the run that wrote this card, which "
            'measured every live step cost above in one process (a shared machine: step '
            'costs are indicative; `lsn-ros bench live` measures the node).', '',
            '- **Not** a model of real NeuTouch data: train your own with '
            '`lsn-ros train --bags ...` on recorded bags (README).',
            '- Regenerate: `python scripts/train_default_models.py --tasks objects`.', '']
    return '\n'.join(text)


# --------------------------------------------------------------------------- slip
def _window_kinds(ds, bag: Path) -> list[str]:
    """Per window of ``ds``: ``'hold'`` (the quiet grasp before an episode's event) or the
    episode's kind (``rotational`` ... ``regrasp``), from the bag's episode records."""
    from lsn_ros.data import bags
    eps = bags.read_episodes(bag)
    out = []
    for w in ds.windows:
        ep = next((e for e in eps if e.start_ns <= w.start_ns < e.end_ns), None)
        if ep is None:
            out.append('?')
        else:
            out.append('hold' if w.start_ns == ep.start_ns else ep.kind or '?')
    return out


def _metrics(pred, y, classes: list[str], kinds: list[str] | None = None) -> dict:
    import numpy as np
    pred, y = np.asarray(pred), np.asarray(y)
    si = classes.index('slip')
    slip, stable = y == si, y != si
    out = {'accuracy': float((pred == y).mean()),
           'slip_recall': float((pred[slip] == si).mean()) if slip.any() else None,
           'stable_false_alarm_rate': float((pred[stable] == si).mean())
           if stable.any() else None,
           'n': int(len(y)), 'n_slip': int(slip.sum())}
    if kinds is not None:
        ks = np.asarray(kinds)
        out['accuracy_by_kind'] = {k: round(float((pred[ks == k] == y[ks == k]).mean()), 4)
                                   for k in sorted(set(kinds))}
    return out


def _predict(model, x, batch: int = 64):
    import torch
    model.eval()
    out = []
    with torch.no_grad():
        for s in range(0, len(x), batch):
            out.append(model(x[s:s + batch].float()).scores.argmax(-1))
    return torch.cat(out).numpy()


def _chunk_features(x, k: int):
    """``(S, L·C·k)`` log1p spike counts per (taxel, polarity) in k equal time chunks."""
    import numpy as np
    T = x.shape[-1]
    edges = np.linspace(0, T, k + 1).round().astype(int)
    xf = x.float().numpy()
    f = np.stack([xf[..., a:b].sum(-1) for a, b in zip(edges[:-1], edges[1:])], -1)
    return np.log1p(f.reshape(len(x), -1))


def logreg_baseline(tr, va, te, classes, te_kinds) -> dict:
    """Logistic regression on chunked counts: chunks k and C picked on validation
    (standardised with the training part), evaluated on the held-out set."""
    import warnings
    from sklearn.linear_model import LogisticRegression
    best = None
    for k in (1, 5, 10, 25):
        ftr, fva = _chunk_features(tr.x, k), _chunk_features(va.x, k)
        mu, sd = ftr.mean(0), ftr.std(0)
        sd[sd <= 0] = 1.0
        for c in (0.01, 0.1, 1.0, 10.0):
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                clf = LogisticRegression(C=c, max_iter=5000).fit((ftr - mu) / sd,
                                                                 tr.labels)
            acc = float((clf.predict((fva - mu) / sd) == va.labels).mean())
            if best is None or acc > best[0]:
                best = (acc, k, c, clf, mu, sd)
    acc, k, c, clf, mu, sd = best
    pred = clf.predict((_chunk_features(te.x, k) - mu) / sd)
    return {'model': 'logreg (chunked counts)', 'chosen': {'chunks': k, 'C': c},
            'val_accuracy': acc, 'heldout': _metrics(pred, te.labels, classes, te_kinds)}


def train_slip(out_dir: Path, work: Path, *, epochs: int | None = None,
               per_class: int | None = None, models: list[str] | None = None,
               max_decision_ms: float = 1.0, progress: bool = True,
               keep_dir: Path | None = None) -> dict:
    """Train the slip candidates and references, pick and write ``slip.pt`` + card."""
    import shutil
    from lsn_ros import datasets, train
    from lsn_ros.bench.models import slip_stream_cost
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.datasets import carve_validation
    from lsn_ros.data import synth
    spec = SLIP
    ntr = per_class or spec['train_per_class']
    nte = per_class or spec['test_per_class']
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
    classes = list(full.classes)
    a, b = carve_validation(full.labels, spec['val_frac'], spec['seed'])
    tr_part, va_part = full.subset(a), full.subset(b)
    te_kinds = _window_kinds(te_ds, te_bag)
    rate = float(test.x.float().mean())
    rows: dict[str, dict] = {}
    todo = {**{k: (v, True) for k, v in spec['candidates'].items()},
            **{k: (v, False) for k, v in spec['references'].items()}}
    for name, (cfg, candidate) in todo.items():
        if models and name not in models:
            continue
        ep = epochs or cfg['epochs']
        out = work / f'slip_{name}.pt'
        t1 = time.time()
        train.train_from_bags([tr_bag], model=name, out=out, task='slip', binning=binning,
                              model_kwargs=cfg['model_kwargs'], seed=spec['seed'],
                              epochs=ep, recipe=cfg['recipe'] or None,
                              val_frac=spec['val_frac'], device='cpu', progress=progress,
                              dataset=tr_ds)
        wall = time.time() - t1
        ck = load_checkpoint(out)
        cost = slip_stream_cost(ck.model, rate=rate, windows=4, stride=spec['stride'])
        row = {'model': name, 'candidate': candidate, 'epochs': ep,
               'best_val_epoch': ck.provenance.get('best_val_epoch'),
               'model_kwargs': cfg['model_kwargs'], 'recipe': cfg['recipe'],
               'parameters': sum(p.numel() for p in ck.model.parameters()),
               'val_accuracy': _metrics(_predict(ck.model, va_part.x), va_part.labels,
                                        classes)['accuracy'],
               'heldout': _metrics(_predict(ck.model, test.x), test.labels, classes,
                                   te_kinds),
               'cost_ms': {k: [round(v, 4) for v in cost[k]]
                           for k in ('bin', 'decision', 'engine', 'eager_bin')},
               'train_wall_s': round(wall, 1), 'path': str(out)}
        rows[name] = row
        print(f"slip {name}: val {row['val_accuracy'] * 100:.1f} %, held-out "
              f"{row['heldout']['accuracy'] * 100:.1f} %, decision p99 "
              f"{row['cost_ms']['decision'][1]:.3f} ms, {wall:.0f} s", flush=True)
    base = logreg_baseline(tr_part, va_part, test, classes, te_kinds)
    print(f"slip logreg: val {base['val_accuracy'] * 100:.1f} %, held-out "
          f"{base['heldout']['accuracy'] * 100:.1f} %", flush=True)
    cands = [r for r in rows.values() if r['candidate']]
    # p50: a load spike from other jobs on a shared machine must not pick the model
    live = [r for r in cands if r['cost_ms']['decision'][0] < max_decision_ms] or cands
    pick = max(live, key=lambda r: (r['val_accuracy'], -r['cost_ms']['decision'][0]))
    dst = out_dir / 'slip.pt'
    shutil.copyfile(pick['path'], dst)
    make_portable(dst)
    info = {'rows': rows, 'baseline': base, 'pick': pick['model'],
            'max_decision_ms': max_decision_ms, 'rate': rate,
            'data': {'generator': 'lsn_ros.data.synth (slip)', 'train_seed':
                     spec['train_seed'], 'test_seed': spec['test_seed'],
                     'train_episodes_per_class': ntr, 'test_episodes_per_class': nte,
                     'train_windows': len(tr_part), 'val_windows': len(va_part),
                     'test_windows': len(test),
                     'train_slip_windows': int((tr_part.labels == classes.index('slip'))
                                               .sum()),
                     'kinds': {'slip': list(synth.SLIP_KINDS),
                               'stable': list(synth.STABLE_KINDS),
                               'speeds': list(synth.SPEEDS), 'grasps': list(synth.GRASPS)}},
            'val_frac': spec['val_frac'], 'threads': torch.get_num_threads(),
            'load_average': [round(v, 2) for v in os.getloadavg()]}
    (out_dir / 'slip.md').write_text(_slip_card(info, load_checkpoint(dst), dst))
    (work / 'slip_summary.json').write_text(json.dumps(info, indent=2, default=str))
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        (keep_dir / 'slip_summary.json').write_text(json.dumps(info, indent=2, default=str))
        for r in rows.values():
            shutil.copyfile(r['path'], keep_dir / Path(r['path']).name)
    print(f"slip: shipped {pick['model']} -> {dst}", flush=True)
    return info


# --------------------------------------------------------------------------- slip (stream)
#: streaming-matched slip training (issue 11: fast from the TRUE onset, judged only by the
#: streaming eval): windows as the SlipEngine's staggered streamers see them at a decision
#: (``lsn_ros.data.dataset.onset_windows``); validation = 20 % of the training seed's
#: episodes (stratified), written to their own bag and replayed through the engine; the
#: alarm policy is picked on that validation stream; the held-out seed is judged once.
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
SLIP_GOAL = {'recall': 0.98, 'false_alarms_per_stable_window': 0.01, 'p50': 30.0,
             'p99': 60.0}


def _episode_frames(ep, binning):
    """``(L, C, T_ep)`` uint8: a synthetic episode binned from its start."""
    import numpy as np
    from lsn_ros.data.binning import bin_events
    n = int(np.ceil(ep.duration_ns / binning.bin_ns))
    return bin_events(ep.events, binning, 0, n_bins=n).astype(np.uint8)


def onset_window_set(episodes, binning, classes: list[str], *, n_bins: int, seed: int,
                     n_before: int, n_after: int, d_min: int, d_early: int,
                     min_age: int | None = None):
    """A ``TensorSet`` of :func:`~lsn_ros.data.dataset.onset_windows` over ``episodes``:
    before the event ``stable``; after it the episode's label (slip: ``d >= d_min``);
    ``min_age`` as in ``onset_windows`` (None: half a window)."""
    import numpy as np
    from lsn_ros import datasets
    from lsn_ros.data.dataset import onset_windows
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    si, st = classes.index('slip'), classes.index('stable')
    for ep in episodes:
        x = _episode_frames(ep, binning)
        slip = ep.label == 'slip'
        xw, after, _ = onset_windows(x, ep.event_ns // binning.bin_ns, n_bins=n_bins,
                                     rng=rng, n_before=n_before, n_after=n_after,
                                     d_min=d_min if slip else 0, d_early=d_early,
                                     min_age=min_age)
        xs.append(xw)
        ys.append(np.where(after & slip, si, st))
    return datasets.TensorSet(torch.from_numpy(np.concatenate(xs)),
                              torch.from_numpy(np.concatenate(ys)), classes=classes,
                              binning=binning)


def _stream_eval(ckpt: Path, bag: Path, policy: dict) -> dict:
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.evaluate import evaluate_slip_stream
    r = evaluate_slip_stream(load_checkpoint(ckpt), [bag], **policy)
    keep = ('n_slip', 'detected', 'recall', 'latency_ms', 'stable_windows', 'false_alarms',
            'false_alarms_per_stable_window', 'false_alarms_per_minute', 're_alarms')
    out = {k: r[k] for k in keep}
    out['per_kind'] = {k: {kk: v[kk] for kk in keep} for k, v in r['per_kind'].items()}
    out['policy'] = dict(policy)
    return out


def _meets(r: dict) -> bool:
    lat = r['latency_ms']
    return (r['recall'] is not None and r['recall'] >= SLIP_GOAL['recall'] and
            (r['false_alarms_per_stable_window'] or 0.0) <=
            SLIP_GOAL['false_alarms_per_stable_window'] and lat['p50'] is not None and
            lat['p50'] <= SLIP_GOAL['p50'] and lat['p99'] <= SLIP_GOAL['p99'])


def _policy_key(r: dict) -> tuple:
    """Order of validation results: goals met first, then fewest errors (missed slips +
    false alarms), then the latency p99 and p50, then fewer decisions (larger stride)."""
    lat = r['latency_ms']
    errors = (r['n_slip'] - r['detected']) + r['false_alarms']
    return (not _meets(r), errors, lat['p99'] if lat['p99'] is not None else 1e9,
            lat['p50'] if lat['p50'] is not None else 1e9, -r['policy']['stride'])


def train_slip_stream(out_dir: Path, work: Path, *, epochs: int | None = None,
                      per_class: int | None = None, progress: bool = True,
                      keep_dir: Path | None = None, previous: Path | None = None) -> dict:
    """Train the streaming-matched Hybrid_SRM_FC, pick the alarm policy on validation,
    compare with ``previous`` (the shipped model) on the same validation stream, and ship
    the better one with its card; held-out numbers once, at the end."""
    import dataclasses
    import shutil
    import numpy as np
    from lsn_ros import datasets, train
    from lsn_ros.bench.models import slip_stream_cost
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.datasets import carve_validation
    from lsn_ros.data import synth
    from lsn_ros.data.layout import neutouch
    spec = SLIP_STREAM
    ntr = per_class or spec['train_per_class']
    nte = per_class or spec['test_per_class']
    sspec = synth.SlipSpec(per_class=ntr)
    layout = neutouch(2)
    binning = dataclasses.replace(datasets.binning_for('slip'), n_taxels=layout.n_locations)
    classes = ['slip', 'stable']
    t0 = time.time()
    eps = synth.generate_slip(sspec, spec['train_seed'])
    labels = np.array([classes.index(e.label) for e in eps])
    a, b = carve_validation(labels, spec['val_frac'], spec['seed'])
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
    ep = epochs or spec['epochs']
    out = work / 'slip_stream.pt'
    t1 = time.time()
    train.train_from_bags([], model=spec['model'], out=out, task='slip', binning=binning,
                          model_kwargs=spec['model_kwargs'], seed=spec['seed'], epochs=ep,
                          recipe=spec['recipe'], val_frac=0.0, device='cpu',
                          progress=progress, dataset=tr_set)
    wall = time.time() - t1
    print(f'slip stream training: {wall:.0f} s', flush=True)
    cands = {'onset-windows (new)': out}
    if previous is not None and previous.is_file():
        prev = work / 'slip_previous.pt'
        shutil.copyfile(previous, prev)
        cands['episode-windows (previous)'] = prev
    val: dict[str, list[dict]] = {}
    for name, path in cands.items():
        val[name] = [_stream_eval(path, va_bag, pol) for pol in spec['policies']]
        best = min(val[name], key=_policy_key)
        print(f"slip val {name}: default {_brief(val[name][0])}; best {_brief(best)}",
              flush=True)
    best_of = {n: min(v, key=_policy_key) for n, v in val.items()}
    pick = min(best_of, key=lambda n: _policy_key(best_of[n]))
    policy = best_of[pick]['policy']
    # held out, once: the pick at its policy, every candidate at the node's defaults
    held = {n: {'default': _stream_eval(p, te_bag, spec['policies'][0])}
            for n, p in cands.items()}
    held[pick]['picked'] = _stream_eval(cands[pick], te_bag, policy)
    for n in held:
        print(f"slip held-out {n}: {', '.join(f'{k} {_brief(v)}' for k, v in held[n].items())}",
              flush=True)
    # window level: onset windows of validation, the episode windows of the held-out bag
    te_ds = datasets.open_bags([te_bag], task='slip', binning=binning)
    test = datasets.as_tensor_set(te_ds)
    te_kinds = _window_kinds(te_ds, te_bag)
    win = {}
    for n, p in cands.items():
        m = load_checkpoint(p).model
        win[n] = {'val_onset_windows': _metrics(_predict(m, va_set.x), va_set.labels,
                                                classes),
                  'heldout_episode_windows': _metrics(_predict(m, test.x), test.labels,
                                                      classes, te_kinds)}
    base = logreg_baseline(tr_set, va_set, test, classes, te_kinds)
    ck = load_checkpoint(cands[pick])
    cost = slip_stream_cost(ck.model, rate=float(test.x.float().mean()), windows=8,
                            stride=policy['stride'])
    dst = out_dir / 'slip.pt'
    new = pick == 'onset-windows (new)'
    if new:
        shutil.copyfile(cands[pick], dst)
        make_portable(dst)
    info = {'pick': pick, 'policy': policy, 'validation': val, 'heldout': held,
            'windows': win, 'baseline': base,
            'cost_ms': {k: [round(v, 4) for v in cost[k]]
                        for k in ('bin', 'decision', 'engine', 'eager_bin')},
            'spec': {k: v for k, v in spec.items() if k != 'policies'},
            'n_policies': len(spec['policies']), 'goal': SLIP_GOAL,
            'data': {'train_windows': len(tr_set), 'val_windows': len(va_set),
                     'train_episodes': len(tr_eps), 'val_episodes': len(va_eps),
                     'test_episodes': 2 * nte, 'test_windows': len(test),
                     'train_per_class': ntr,
                     'train_slip_windows': int((tr_set.labels == 0).sum())},
            'epochs': ep, 'train_wall_s': round(wall, 1), 'threads': torch.get_num_threads(),
            'load_average': [round(v, 2) for v in os.getloadavg()]}
    (work / 'slip_stream_summary.json').write_text(json.dumps(info, indent=2, default=str))
    if new:
        (out_dir / 'slip.md').write_text(_slip_stream_card(info, load_checkpoint(dst), dst))
    elif (out_dir / 'slip.md').is_file():  # the kept model: its card + the stream tables
        card = (out_dir / 'slip.md').read_text()
        card = card.split(STREAM_SECTION)[0].rstrip('\n') + '\n\n'
        (out_dir / 'slip.md').write_text(card + _stream_section(info))
    if keep_dir is not None:
        keep_dir.mkdir(parents=True, exist_ok=True)
        (keep_dir / 'slip_stream_summary.json').write_text(json.dumps(info, indent=2,
                                                                      default=str))
        for p in cands.values():
            shutil.copyfile(p, keep_dir / p.name)
    print(f"slip: {'shipped' if new else 'kept'} {pick} with {policy} -> {dst}", flush=True)
    return info


def _brief(r: dict) -> str:
    lat, p = r['latency_ms'], r['policy']
    txt = (f"[stride {p['stride']} on {p['on_threshold']} deb {p['debounce']}] recall "
           f"{r['detected']}/{r['n_slip']}, FA {r['false_alarms']}/{r['stable_windows']}")
    if lat['p50'] is not None:
        txt += f", lat p50 {lat['p50']:.0f} p99 {lat['p99']:.0f} ms"
    return txt


def recard_slip(out_dir: Path, summary: Path) -> None:
    """Rewrite ``slip.md`` from a kept summary; the shipped model's cost measured now."""
    from lsn_ros.bench.models import slip_stream_cost
    from lsn_ros.checkpoint import load_checkpoint
    info = json.loads(summary.read_text())
    dst = out_dir / 'slip.pt'
    ck = load_checkpoint(dst)
    cost = slip_stream_cost(ck.model, rate=info['rate'], windows=8,
                            stride=SLIP['stride'])
    info['rows'][info['pick']]['cost_ms'] = {
        k: [round(v, 4) for v in cost[k]] for k in ('bin', 'decision', 'engine',
                                                    'eager_bin')}
    info['cost_load_average'] = [round(v, 2) for v in os.getloadavg()]
    (out_dir / 'slip.md').write_text(_slip_card(info, ck, dst))
    print(f"{out_dir / 'slip.md'}: cost {info['rows'][info['pick']]['cost_ms']}, load "
          f"{info['cost_load_average']}")


def _pct(v) -> str:
    return '-' if v is None else f'{v * 100:.1f} %'


def _slip_card(info: dict, ck, path: Path) -> str:
    from lsn_ros.serving import describe
    pick = info['rows'][info['pick']]
    b = ck.binning
    d = info['data']
    meta = {
        **_checkpoint_meta('slip', ck, path), 'parameters': pick['parameters'],
        'data': d,
        'training': {'epochs': pick['epochs'], 'best_val_epoch': pick['best_val_epoch'],
                     'recipe': pick['recipe'], 'seed': 0, 'val_frac': info['val_frac'],
                     'wall_time_s': pick['train_wall_s'], 'threads': info['threads']},
        'validation_accuracy': round(pick['val_accuracy'], 4),
        'heldout_synthetic_accuracy': round(pick['heldout']['accuracy'], 4),
        'heldout': pick['heldout'],
        'cost_ms_p50_p99': pick['cost_ms'],
        'size_bytes': path.stat().st_size,
    }
    rows = list(info['rows'].values())
    table = ['| model | role | val acc | held-out acc | slip recall | stable windows '
             'called slip | bin ms p50/p99 | decision ms p50/p99 | epochs (best val) |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        h = r['heldout']
        role = ('**shipped**' if r['model'] == info['pick'] else
                'candidate' if r['candidate'] else 'reference')
        c = r['cost_ms']
        table.append(f"| `{r['model']}` | {role} | {_pct(r['val_accuracy'])} | "
                     f"{_pct(h['accuracy'])} | {_pct(h['slip_recall'])} | "
                     f"{_pct(h['stable_false_alarm_rate'])} | {c['bin'][0]:.3f}/"
                     f"{c['bin'][1]:.3f} | {c['decision'][0]:.3f}/{c['decision'][1]:.3f} | "
                     f"{r['epochs']} ({r['best_val_epoch']}) |")
    bl = info['baseline']
    h = bl['heldout']
    table.append(f"| logreg, chunked counts ({bl['chosen']['chunks']} chunks, C "
                 f"{bl['chosen']['C']:g}) | baseline | {_pct(bl['val_accuracy'])} | "
                 f"{_pct(h['accuracy'])} | {_pct(h['slip_recall'])} | "
                 f"{_pct(h['stable_false_alarm_rate'])} | - | - | - |")
    kinds = pick['heldout'].get('accuracy_by_kind', {})
    kb = bl['heldout'].get('accuracy_by_kind', {})
    by_kind = ', '.join(f'{k} {v * 100:.0f} % (logreg {kb.get(k, 0) * 100:.0f} %)'
                        for k, v in kinds.items())
    why = (f"`{info['pick']}` has the best validation accuracy among the candidates whose "
           f"live decision costs under {info['max_decision_ms']:g} ms at p50 in process "
           '(ties to the cheaper one).')
    slow = [r['model'] for r in rows if r['candidate'] and
            r['cost_ms']['decision'][0] >= info['max_decision_ms']]
    if slow:
        why += (' Not live at 1 ms bins: ' + ', '.join(f'`{m}`' for m in slow) +
                ' (its per-bin update alone costs more than a bin on this CPU, two '
                'streamers per bin).')
    load, when = info['load_average'][0], 'at the end of training'
    if info.get('cost_load_average'):
        load, when = info['cost_load_average'][0], 'when measured again for this card'
    refs = [r for r in rows if not r['candidate'] and
            r['val_accuracy'] >= pick['val_accuracy']]
    if refs:
        why += (' ' + ', '.join(f"`{r['model']}`" for r in refs) + ' (reference: the time '
                'branch alone) scores as well on these windows; the shipped model is a '
                'hybrid because the package runs location neurons for slip too, and its '
                'decision stays within the live budget.')
    for r in rows:
        if r['candidate'] and r['val_accuracy'] <= 0.76:
            why += (f" `{r['model']}` learned only the majority class in its {r['epochs']} "
                    'epochs (what the time allowed here; its own default is 50).')
    text = ['---', json.dumps(meta, indent=2), '---', '',
            f'# Default slip model: `{path.name}`', '',
            '- **Task**: slip detection on the synthetic NeuTouch-like sensor '
            f'({ck.layout.fingers} fingers, {ck.layout.n_locations} taxels, 2 polarities): '
            'is the object slipping in this 150 ms window?',
            f'- **Model**: `{ck.model.config["name"]}` — {describe(ck.model)}.',
            f'- **Classes** ({len(ck.classes)}): {", ".join(ck.classes)}.',
            f"- **Trained on**: synthetic slip episodes (`lsn_ros.data.synth`, "
            f"docs/synthetic_sensor.md): slip kinds {', '.join(d['kinds']['slip'])}; "
            f"stable kinds at the same event rate {', '.join(d['kinds']['stable'])}; "
            f"speeds {', '.join(d['kinds']['speeds'])}; grasps "
            f"{', '.join(d['kinds']['grasps'])}. Each episode gives a `stable` hold window "
            'from its start and a window from its event time (slip onset or '
            f"disturbance): {d['train_windows']} training + {d['val_windows']} validation "
            f"windows (sample seed {d['train_seed']}, {d['train_episodes_per_class']} "
            f"episodes per class), {d['test_windows']} held-out windows (seed "
            f"{d['test_seed']}).",
            f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps}, a '
            f'channel fires when its event count in a bin exceeds {b.threshold}.',
            f'- **Why this model**: {why}',
            f"- **Cost** (this CPU, 1 torch thread, wall clock, shared 2-core machine, load "
            f"average {load:g} {when}): per bin "
            f"{pick['cost_ms']['bin'][0]:.3f} / {pick['cost_ms']['bin'][1]:.3f} ms p50 / p99 "
            f"per streamer; per decision (both streamers fed + the running output) "
            f"{pick['cost_ms']['decision'][0]:.3f} / {pick['cost_ms']['decision'][1]:.3f} "
            f"ms; SlipEngine packet → decision {pick['cost_ms']['engine'][0]:.3f} / "
            f"{pick['cost_ms']['engine'][1]:.3f} ms (`lsn-ros bench models --slip-only`).",
            '', '## Validation and held-out windows', '',
            *table, '',
            f'Held-out accuracy by window kind: {by_kind}.', '',
            'Window-level numbers; onset → alarm latency and false alarms per stable '
            'window through the live node are `lsn-ros eval` / the demo\'s job.', '',
            '- **Not** a model of real NeuTouch data: train your own with '
            '`lsn-ros train --bags ...` on recorded bags (README).',
            '- Made by: `python scripts/train_default_models.py --tasks slip --keep DIR` '
            f"(CPU, {info['threads']} torch thread; the other rows' costs were measured "
            'during training), then `--card-from DIR/slip_summary.json` (the shipped '
            "model's cost, measured again).", '']
    return '\n'.join(text)


def _stream_row(name: str, r: dict) -> str:
    lat, p = r['latency_ms'], r['policy']
    fa = r['false_alarms_per_stable_window']
    fpm = r['false_alarms_per_minute']
    lat_s = '-' if lat['p50'] is None else f"{lat['p50']:.0f} / {lat['p99']:.0f}"
    return (f"| {name} | {p['stride']} / {p['on_threshold']:g} / {p['off_threshold']:g} / "
            f"{p['debounce']} | {_pct(r['recall'])} ({r['detected']}/{r['n_slip']}) | "
            f"{r['false_alarms']} / {r['stable_windows']} | "
            f"{'-' if fa is None else f'{100 * fa:.1f}'} | "
            f"{'-' if fpm is None else f'{fpm:.2f}'} | {lat_s} |")


STREAM_SECTION = '## Streaming evaluation from the true onset (issue 11)'


def _stream_section(info: dict) -> str:
    """The validation / held-out stream tables when the shipped model was kept."""
    pick, sp, w = info['pick'], info['spec'], info['spec']['windows']
    held = info['heldout'][pick].get('picked', info['heldout'][pick]['default'])
    head = ['| model | stride / on / off / debounce | slip recall | false alarms / stable '
            'windows | per 100 stable windows | per min | onset → alarm ms p50 / p99 |',
            '|---|---|---|---|---|---|---|']
    names = [pick, *[n for n in info['validation'] if n != pick]]
    val, ho = [*head], [*head]
    for n in names:
        rs = info['validation'][n]
        val.append(_stream_row(f'{n}, node defaults', rs[0]))
        best = min(rs, key=_policy_key)
        if best['policy'] != rs[0]['policy']:
            val.append(_stream_row(f'{n}, best on validation', best))
        hs = info['heldout'][n]
        if 'picked' in hs:
            ho.append(_stream_row(f'{n}, picked parameters', hs['picked']))
        ho.append(_stream_row(f'{n}, node defaults', hs['default']))
    kind_rows = [_stream_row(k or '?', {**v, 'policy': held['policy']})
                 for k, v in held['per_kind'].items()]
    lat = held['latency_ms']
    d = info['data']
    return '\n'.join([
        STREAM_SECTION, '',
        f"Kept: **{pick}** (this model). Tried: the same `{sp['model']}` trained on "
        f"windows as the streaming engine sees them (`lsn_ros.data.dataset.onset_windows`:"
        f" age W/2..W, zero-padded; {w['n_before']} before the event, {w['n_after']} after "
        f"it, slip from d ≥ {w['d_min']} ms; {sp['train_per_class']} episodes per class of "
        f"seed {sp['train_seed']}, {d['train_windows']} windows, {info['epochs']} epochs); "
        f"not better on the validation stream ({d['val_episodes']} episodes carved from the "
        f"training seed, {info['n_policies']} slip_detector parameter sets tried). Goal "
        f"(recall ≥ 98 %, ≤ 1 false alarm per 100 stable windows, onset → alarm p50 "
        f"≤ 30 ms, p99 ≤ 60 ms) {'met' if _meets(held) else '**missed**'} on the held-out "
        f"seed: recall {_pct(held['recall'])}, p50 {_ms(lat['p50'])}, p99 {_ms(lat['p99'])}.", '',
        '### Validation stream', '', *val, '',
        f"### Held-out stream (seed {sp['test_seed']}, once)", '', *ho, '',
        'Per kind (kept model, picked parameters):', '',
        head[0].replace('| model |', '| kind |', 1), head[1], *kind_rows, '',
        '### Window accuracy (beside a simple baseline)', '', *_window_table(info, names),
        '',
        'Made by `python scripts/train_default_models.py --tasks slip` (`--slip-windows '
        'stream`, the default).', ''])


def _window_table(info: dict, names: list[str]) -> list[str]:
    wt = ['| model | onset windows, validation | episode windows, held-out | held-out slip '
          'recall | held-out stable windows called slip |', '|---|---|---|---|---|']
    for n in names:
        v = info['windows'][n]
        h = v['heldout_episode_windows']
        wt.append(f"| {n} | {_pct(v['val_onset_windows']['accuracy'])} | "
                  f"{_pct(h['accuracy'])} | {_pct(h['slip_recall'])} | "
                  f"{_pct(h['stable_false_alarm_rate'])} |")
    bl = info['baseline']
    h = bl['heldout']
    wt.append(f"| logreg, chunked counts ({bl['chosen']['chunks']} chunks, C "
              f"{bl['chosen']['C']:g}), trained on the onset windows | "
              f"{_pct(bl['val_accuracy'])} | {_pct(h['accuracy'])} | {_pct(h['slip_recall'])} "
              f"| {_pct(h['stable_false_alarm_rate'])} |")
    return wt


def _ms(v) -> str:
    return '-' if v is None else f'{v:.0f} ms'


def _slip_stream_card(info: dict, ck, path: Path) -> str:
    """``slip.md`` for a model picked by :func:`train_slip_stream`."""
    from lsn_ros.data import synth
    from lsn_ros.serving import describe
    pick, pol, sp = info['pick'], info['policy'], info['spec']
    b, d, w = ck.binning, info['data'], sp['windows']
    other = [n for n in info['validation'] if n != pick]
    held = info['heldout'][pick].get('picked', info['heldout'][pick]['default'])
    hw = info['windows'][pick]['heldout_episode_windows']
    kinds = {'slip': list(synth.SLIP_KINDS), 'stable': list(synth.STABLE_KINDS),
             'speeds': list(synth.SPEEDS), 'grasps': list(synth.GRASPS)}
    meta = {
        **_checkpoint_meta('slip', ck, path),
        'data': {'generator': 'lsn_ros.data.synth (slip)', 'train_seed': sp['train_seed'],
                 'test_seed': sp['test_seed'], **d, 'windows': w, 'kinds': kinds},
        'training': {'epochs': info['epochs'], 'recipe': sp['recipe'], 'seed': sp['seed'],
                     'wall_time_s': info['train_wall_s'], 'threads': info['threads']},
        'slip_detector_parameters': pol,
        'validation_stream': min(info['validation'][pick], key=_policy_key),
        'heldout_stream': held,
        'heldout_synthetic_accuracy': round(hw['accuracy'], 4),
        'heldout': hw,
        'cost_ms_p50_p99': info['cost_ms'],
        'size_bytes': path.stat().st_size,
    }
    head = ['| model | stride / on / off / debounce | slip recall | false alarms / stable '
            'windows | per 100 stable windows | per min | onset → alarm ms p50 / p99 |',
            '|---|---|---|---|---|---|---|']
    val = [*head]
    for n in [pick, *other]:
        rs = info['validation'][n]
        tag = f'**{n}** (shipped)' if n == pick else n
        val.append(_stream_row(f'{tag}, node defaults', rs[0]))
        best = min(rs, key=_policy_key)
        if best is not rs[0] and best['policy'] != rs[0]['policy']:
            val.append(_stream_row(f'{tag}, best on validation', best))
    ho = [*head]
    for n in [pick, *other]:
        tag = f'**{n}** (shipped)' if n == pick else n
        hs = info['heldout'][n]
        if 'picked' in hs:
            ho.append(_stream_row(f'{tag}, picked parameters', hs['picked']))
        ho.append(_stream_row(f'{tag}, node defaults', hs['default']))
    kind_rows = [_stream_row(k or '?', {**v, 'policy': held['policy']})
                 for k, v in held['per_kind'].items()]
    wt = _window_table(info, [pick, *other])
    g = info['goal']
    met = _meets(held)
    lat = held['latency_ms']
    verdict = ('**met**' if met else '**missed**') + (
        f" on the held-out seed: recall {_pct(held['recall'])}, "
        f"{100 * (held['false_alarms_per_stable_window'] or 0):.1f} false alarms per 100 "
        f"stable windows, onset → alarm p50 {_ms(lat['p50'])}, p99 {_ms(lat['p99'])} "
        f"(goal: recall ≥ {100 * g['recall']:g} %, ≤ "
        f"{100 * g['false_alarms_per_stable_window']:g} per 100 stable windows, p50 ≤ "
        f"{g['p50']:g} ms, p99 ≤ {g['p99']:g} ms)")
    c = info['cost_ms']
    pol_s = (f"stride {pol['stride']}, on_threshold {pol['on_threshold']:g}, off_threshold "
             f"{pol['off_threshold']:g}, debounce {pol['debounce']}")
    text = ['---', json.dumps(meta, indent=2), '---', '',
            f'# Default slip model: `{path.name}`', '',
            '- **Task**: streaming slip detection on the synthetic NeuTouch-like sensor '
            f'({ck.layout.fingers} fingers, {ck.layout.n_locations} taxels, 2 polarities): '
            'the slip_detector decides every `stride` bins on its staggered streamers '
            f'(windows of {ck.model.n_steps} bins); judged by the alarm from the TRUE onset.',
            f'- **Model**: `{ck.model.config["name"]}` — {describe(ck.model)}.',
            f'- **Classes** ({len(ck.classes)}): {", ".join(ck.classes)}.',
            f"- **Trained on** windows as the streaming engine sees them at a decision "
            f"(`lsn_ros.data.dataset.onset_windows`): a streamer of age a (uniform in "
            f"[{ck.model.n_steps // 2}, {ck.model.n_steps}] bins) has seen the last a bins, "
            f"the rest of its window is empty, so a training window is those a bins "
            f"zero-padded. Per episode {w['n_before']} windows ending before the event "
            f"(`stable`) and {w['n_after']} ending d bins after it (half with d < "
            f"{w['d_early']}, half up to the episode's end): `slip` in slip episodes "
            f"(d ≥ {w['d_min']}: the first {w['d_min']} ms after an onset get no window), "
            f"`stable` after a same-rate disturbance. Synthetic episodes (`lsn_ros.data."
            f"synth`, docs/synthetic_sensor.md): slip {', '.join(kinds['slip'])}; stable "
            f"{', '.join(kinds['stable'])}; speeds {', '.join(kinds['speeds'])}; grasps "
            f"{', '.join(kinds['grasps'])}. Seed {sp['train_seed']}, "
            f"{d['train_per_class']} episodes per class: {d['train_episodes']} episodes "
            f"({d['train_windows']} windows) train, {d['val_episodes']} (stratified, "
            f"{d['val_windows']} windows) validation; held out: seed {sp['test_seed']}, "
            f"{d['test_episodes']} episodes.",
            f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps}, a '
            f'channel fires when its event count in a bin exceeds {b.threshold}.',
            f"- **slip_detector parameters** picked on validation ({info['n_policies']} "
            f"tried; goals met first, then fewest missed slips + false alarms, then latency "
            f"p99): {pol_s}.",
            f"- **Goal** (issue 11) {verdict}.",
            f"- **Cost** (this CPU, 1 torch thread, wall clock, shared 2-core machine, load "
            f"average {info['load_average'][0]:g} at the end of the run): per bin "
            f"{c['bin'][0]:.3f} / {c['bin'][1]:.3f} ms p50 / p99 per streamer; per decision "
            f"(both streamers fed + the running output) {c['decision'][0]:.3f} / "
            f"{c['decision'][1]:.3f} ms; SlipEngine packet → decision {c['engine'][0]:.3f} / "
            f"{c['engine'][1]:.3f} ms (`lsn-ros bench models --slip-only`). Same model "
            'size as before: the cost per decision does not depend on the training.', '',
            '## Validation stream (picks the model and the parameters)', '',
            f"{d['val_episodes']} episodes of the training seed replayed through the "
            'SlipEngine (`lsn_ros.evaluate.evaluate_slip_stream`, as `lsn-ros eval`):', '',
            *val, '',
            f"## Held-out stream (seed {sp['test_seed']}, evaluated once, at the end)", '',
            *ho, '', 'Per kind (shipped model, picked parameters):', '',
            head[0].replace('| model |', '| kind |', 1), head[1], *kind_rows, '',
            '## Window accuracy', '', *wt, '',
            '- **Not** a model of real NeuTouch data: train your own with '
            '`lsn-ros train --bags ...` on recorded bags (README).',
            '- Made by: `python scripts/train_default_models.py --tasks slip --keep DIR` '
            f"(CPU, {info['threads']} torch thread, {info['train_wall_s']:.0f} s of "
            'training on the shared machine); the previous shipped model is compared on '
            'the same validation stream and kept if it is better.', '']
    return '\n'.join(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--out', default=str(ROOT / 'models'), help='output folder (models/)')
    p.add_argument('--tasks', nargs='+', default=['objects', 'slip'],
                   choices=['objects', 'slip'])
    p.add_argument('--epochs-objects', type=int, default=None)
    p.add_argument('--epochs-slip', type=int, default=None)
    p.add_argument('--objects-per-class', type=int, default=None,
                   help='objects grasps per class in the training bag (held-out: 1/4)')
    p.add_argument('--objects-models', nargs='*', default=None,
                   help='train only these objects candidates')
    p.add_argument('--objects-merge', nargs='+', default=None, metavar='SUMMARY_JSON',
                   help='keep the other candidates\' rows from these kept '
                        'objects_summary.json files (same data and splits) in the pick; '
                        'with an empty --objects-models, only merge and pick')
    p.add_argument('--objects-simple', action='store_true',
                   help='the previous objects path: one hybrid_srm_fc, final weights')
    p.add_argument('--slip-per-class', type=int, default=None,
                   help='slip episodes per class in the training and held-out bags')
    p.add_argument('--slip-windows', default='stream', choices=('stream', 'episode'),
                   help='stream: the shipped Hybrid_SRM_FC trained on onset-relative '
                        'windows as the streaming SlipEngine sees them, parameters and '
                        'model picked on the validation stream (train_slip_stream); '
                        'episode: the candidates on hold / event windows (train_slip)')
    p.add_argument('--slip-models', nargs='*', default=None,
                   help='train only these slip candidates / references')
    p.add_argument('--max-decision-ms', type=float, default=1.0,
                   help='a slip candidate is live when its decision costs less than '
                        'this at p50 (in process)')
    p.add_argument('--card-from', default=None, metavar='SUMMARY_JSON',
                   help='only rewrite OUT/slip.md from a kept slip_summary.json, with the '
                        "shipped model's streaming cost measured again now (on a quieter "
                        'machine than during training)')
    p.add_argument('--keep', default=None,
                   help='also keep every trained slip checkpoint and a JSON summary here')
    p.add_argument('--threads', type=int, default=1,
                   help='torch threads (1: on a shared 2-core machine more threads slow '
                        'the small per-step ops)')
    p.add_argument('--no-progress', action='store_true')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.card_from:
        summary = Path(args.card_from)
        if 'validation' in json.loads(summary.read_text()):
            from lsn_ros.checkpoint import load_checkpoint
            dst = out_dir / 'slip.pt'
            info = json.loads(summary.read_text())
            (out_dir / 'slip.md').write_text(_slip_stream_card(info, load_checkpoint(dst),
                                                               dst))
        else:
            recard_slip(out_dir, summary)
        return 0
    with tempfile.TemporaryDirectory(prefix='lsn_default_models_') as work:
        for task in args.tasks:
            if task == 'slip' and args.slip_windows == 'stream':
                train_slip_stream(out_dir, Path(work), epochs=args.epochs_slip,
                                  per_class=args.slip_per_class,
                                  progress=not args.no_progress,
                                  keep_dir=Path(args.keep) if args.keep else None,
                                  previous=out_dir / 'slip.pt')
                continue
            if task == 'slip':
                train_slip(out_dir, Path(work), epochs=args.epochs_slip,
                           per_class=args.slip_per_class, models=args.slip_models,
                           max_decision_ms=args.max_decision_ms,
                           progress=not args.no_progress,
                           keep_dir=Path(args.keep) if args.keep else None)
                continue
            if args.objects_simple:
                train_task(task, out_dir, Path(work), epochs=args.epochs_objects,
                           progress=not args.no_progress)
                continue
            train_objects_select(out_dir, Path(work), epochs=args.epochs_objects,
                                 per_class=args.objects_per_class,
                                 models=args.objects_models, progress=not args.no_progress,
                                 keep_dir=Path(args.keep) if args.keep else None,
                                 merge=[Path(m) for m in args.objects_merge or []])
    total = sum(f.stat().st_size for f in out_dir.iterdir() if f.is_file())
    print(f'{out_dir}: {total / 1e6:.2f} MB in total')
    return 0


if __name__ == '__main__':
    sys.exit(main())
