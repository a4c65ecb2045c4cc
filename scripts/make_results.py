#!/usr/bin/env python3
"""Generate docs/results.md from the JSON outputs of crossval / eval / energy runs.

Nothing in docs/results.md is typed by hand: every number comes from a JSON file under
``docs/results/`` (written by ``lsn-ros crossval --json``, ``lsn-ros eval --json``,
``lsn-ros energy --json``) or from the paper constants below (cited by table).

    python scripts/make_results.py [--results docs/results] [--out docs/results.md]

Files read (any may be missing; the table then says "not run"):
  ``crossval_<row>.json``  honest k-round protocol, one per comparison row (ROWS below)
  ``crossval_<row>_hard18.json``  the same on the second dataset (SECOND below)
  ``validation/*.json``    validation-only recipe runs (scripts/validate_recipe.py)
  ``eval_<row>.json``      timestep-wise accuracies of one checkpoint (per-timestep plot)
  ``energy_<row>.json``    SynOps / energy table of one checkpoint
  ``runs.json``            optional notes about the runs (commands, machine, contention)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

#: (row id, label, type, paper Objects-v0 % (Kang et al. Table 5 / "tab1"),
#:  paper Objects-v1 accuracy (Tables 2/3; a different dataset, shown for reference))
ROWS: list[tuple[str, str, str, float | None, str | None]] = [
    ('hybrid_lif_gnn', 'Hybrid_LIF_GNN (sparse, mean, loop)', 'SNN', 93.33, '0.96'),
    ('hybrid_srm_fc', 'Hybrid_SRM_FC', 'SNN', None, '0.91'),
    ('tactile_sgnet', 'TactileSGNet (TAGConv) = spatial branch', 'SNN', 89.44, '0.79'),
    ('tactile_sgnet_mlp', 'TactileSGNet-MLP', 'SNN', 85.97, None),
    ('temporal_sgnn', 'temporal spiking GNN (LLIF branch alone)', 'SNN', None, None),
    ('recurrent_gnn_linear', 'Recurrent GNN-linear', 'GNN', 92.36, None),
    ('recurrent_gnn_elu', 'Recurrent GNN-elu', 'GNN', 91.11, None),
    ('recurrent_gnn_leaky_relu', 'Recurrent GNN-LeakyReLU', 'GNN', 89.31, None),
    ('tactile_snn', 'Tactile-SNN (TSRM branch alone)', 'SNN', None, '0.75'),
    ('location_tactile_snn', 'Location Tactile-SNN (LSRM branch alone)', 'SNN', None, '0.89'),
    ('gru_mlp', 'GRU-MLP', 'ANN', None, '0.72'),
    ('cnn3d', 'CNN-3D', 'ANN', None, '0.90'),
    ('anchor', '**strong linear anchor**: standardised (log-)counts in k chunks, L-BFGS '
     'logistic regression, k / log / C picked on validation', 'linear', None, None),
]
#: the second dataset (issue 12 item 2): Objects-v0 restricted to its harder half of
#: classes (scripts/derive_hard_classes.py, docs/results/objects_v0_hard_classes.json);
#: its crossval JSON is ``crossval_<row>_<SECOND>.json``
SECOND = 'hard18'
SECOND_LABEL = 'Objects-v0-hard18 (second dataset: 18 hardest classes)'
#: goals of issue 12 on every other dataset: hybrid ≥ anchor + margin (points)
ANCHOR_MARGIN = {'hybrid_lif_gnn': 0.03, 'hybrid_srm_fc': 0.02}
#: wall-time goal of the 5-split Hybrid_LIF_GNN protocol (issue 5), seconds
WALL_GOAL_S = 3600
#: issue 12's speed goals: a training step >= 20x the reference code's, and the 5-round
#: default Hybrid_LIF_GNN protocol within 15 min
STEP_GOAL = 20.0
PROTOCOL_GOAL_S = 900

#: goals of issue 5 (honest protocol, Objects-v0)
GOALS = {'hybrid_lif_gnn': 0.96, 'hybrid_srm_fc': 0.94}

#: paper Table 6 (Objects-v0, Hybrid_LIF_GNN, #op ×1e8, benefit GNN/SNN at 45 nm)
PAPER_T6 = [('Recurrent GNNs (ANN counterpart)', 1.7188, None),
            ('spatial spiking GNN', 0.1132, 77.44), ('temporal spiking GNN', 0.0297, 295.15),
            ('Hybrid_LIF_GNN', 0.1429, 61.34)]
#: paper Table 4 (Objects-v1, Hybrid_SRM_FC, #op ×1e6)
PAPER_T4 = [('GRU-MLP (ANN)', 5.89, None), ('CNN-3D (ANN)', 4.17, None),
            ('SNN with TSRM neurons', 0.31, '68.60~96.90'),
            ('SNN with LSRM neurons', 0.29, '73.33~103.58'),
            ('Hybrid_SRM_FC', 0.60, '35.45~50.07')]


def _load(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _pct(v: float | None, std: float | None = None) -> str:
    if v is None:
        return '—'
    return f'{100 * v:.2f}' + (f' ± {100 * std:.2f}' if std is not None else '')


def accuracy_table(res: Path) -> tuple[list[str], list[str]]:
    lines = ['| model | type | **honest: final-model test acc. %** (mean ± std) | '
             "best epoch on test % (paper's optimistic protocol) | splits × epochs | "
             'wall time | paper Objects-v0 % (best epoch) | paper Objects-v1 (other '
             f'dataset) | {SECOND_LABEL}: honest % |', '|---|---|---|---|---|---|---|---|---|']
    notes: list[str] = []
    for row, label, kind, p0, p1 in ROWS:
        rep = _load(res / f'crossval_{row}.json')
        if rep is None or not rep.get('accuracy_per_split'):
            lines.append(f'| {label} | {kind} | not run in time | — | — | — | '
                         f'{p0 if p0 else "—"} | {p1 if p1 else "—"} | {_second(res, row)} |')
            continue
        done, k = rep.get('completed_splits', len(rep['accuracy_per_split'])), rep['splits']
        cfg = rep.get('model_config') or {}
        if 'hidden' in cfg and row in ('hybrid_srm_fc', 'tactile_snn', 'location_tactile_snn'):
            label = f'{label} (H = {cfg["hidden"]})'
        sel = rep.get('select', 'final')
        acc = _pct(rep['accuracy_mean'], rep['accuracy_std'])
        closed = bool(rep.get('fit'))
        if closed:
            acc += ' (k / log / C picked on validation)'
        elif sel == 'val':
            acc += ' (val-picked epoch)'
        goal = GOALS.get(row)
        if goal is not None:
            acc += (' ✅' if rep['accuracy_mean'] >= goal else ' ❌') + f' (goal ≥ {goal:.0%})'
        splits = f'{done}/{k} × ' + (rep['fit'] if closed else str(rep['epochs']))
        full = _recipe_epochs(rep['model'])
        if full is not None and full != rep['epochs'] and not closed:
            splits += f' (recipe: {full})'
        wall = f'{rep["wall_time_s"] / 60:.1f} min'
        if rep.get('parallel_parts', 1) > 1:
            wall += f' ({_parallel(rep)}; {rep["wall_time_serial_s"] / 60:.0f} min summed)'
        lines.append(f'| {label} | {kind} | {acc} | '
                     f'{_pct(rep["best_epoch_accuracy_mean"], rep.get("best_epoch_accuracy_std"))}'
                     f' | {splits} | {wall} | {p0 if p0 else "—"} | '
                     f'{p1 if p1 else "—"} | {_second(res, row)} |')
        if done < k:
            notes.append(f'- {label}: only {done} of {k} rounds finished in time.')
    return lines, notes


def _second(res: Path, row: str) -> str:
    rep = _load(res / f'crossval_{row}_{SECOND}.json')
    if rep is None or not rep.get('accuracy_per_split'):
        return 'not run'
    return (f'{_pct(rep["accuracy_mean"], rep["accuracy_std"])} '
            f'({rep["completed_splits"]}/{rep["splits"]} × '
            f'{rep.get("fit") or rep["epochs"]})')


def anchor_notes(res: Path) -> list[str]:
    """What the anchor chose per round, on each dataset."""
    out = []
    for suffix, name in (('', 'Objects-v0'), (f'_{SECOND}', SECOND_LABEL)):
        rep = _load(res / f'crossval_anchor{suffix}.json')
        if not rep or not rep.get('chosen_per_split'):
            continue
        ch = '; '.join(f'k={c["n_chunks"]}, {"log" if c["log"] else "raw"}, C={c["C"]:g}'
                       for c in rep['chosen_per_split'])
        ft = rep.get('fit_time_s_per_split') or []
        out.append(f'- anchor on {name}: per round {ch} (grid k ∈ {{1, 5, 10, 25}} × log/raw '
                   f'× C ∈ {{0.01, 0.1, 1, 10}} on a {rep["val_frac"]:.0%} validation carve of '
                   f'the training part); per-round test accuracy ' +
                   ', '.join(f'{100 * a:.2f}' for a in rep['accuracy_per_split']) +
                   (f'; selection + refit {min(ft):.0f}–{max(ft):.0f} s per round on the '
                    'shared 2-core CPU' if ft else '') + '.')
    return out


def seed_notes(res: Path) -> list[str]:
    """A second split seed (``crossval --seed 1``: other splits, other initialisations)
    for the rows that have one (``crossval_<row>_seed1.json``), beside the anchor's on the
    same splits: a report, not a decision (no default was chosen on it)."""
    anc = _load(res / 'crossval_anchor_seed1.json')
    out = []
    for row, label, *_ in ROWS:
        if row == 'anchor':
            continue
        rep = _load(res / f'crossval_{row}_seed1.json')
        if not rep or not rep.get('accuracy_per_split'):
            continue
        line = (f'- {label}, second split seed (`crossval --seed 1`: other rounds, other '
                f'initialisations; a report, nothing was chosen on it): '
                f'{_pct(rep["accuracy_mean"], rep["accuracy_std"])} % (per round ' +
                ', '.join(f'{100 * a:.2f}' for a in rep['accuracy_per_split']) + ')')
        if anc and anc.get('accuracy_per_split'):
            d = [100 * (a - b) for a, b in zip(rep['accuracy_per_split'],
                                               anc['accuracy_per_split'])]
            pa = _pct(anc['accuracy_mean'], anc['accuracy_std'])
            line += (f'; the anchor on the same rounds {pa} % (per round ' +
                     ', '.join(f'{100 * a:.2f}' for a in anc['accuracy_per_split']) +
                     f'), so {rep["model"]} − anchor per round ' +
                     ', '.join(f'{x:+.2f}' for x in d) + ' points')
        out.append(line + '.')
    return out


def anchor_goals(res: Path) -> list[str]:
    """Issue 12's goals against the anchor, on the second dataset."""
    out = []
    anc = _load(res / f'crossval_anchor_{SECOND}.json')
    for row, margin in ANCHOR_MARGIN.items():
        label = next(lab for r, lab, *_ in ROWS if r == row)
        rep = _load(res / f'crossval_{row}_{SECOND}.json')
        if anc is None or rep is None or not rep.get('accuracy_per_split'):
            out.append(f'- {label} ≥ anchor + {100 * margin:.0f} points on {SECOND_LABEL}: '
                       '**not run** (no 5-round crossval of it on this dataset yet'
                       + (f'; the anchor scores {_pct(anc["accuracy_mean"], anc["accuracy_std"])}'
                          ' %' if anc else '') + ').')
            continue
        ok = rep['accuracy_mean'] >= anc['accuracy_mean'] + margin
        out.append(f'- {label} ≥ anchor + {100 * margin:.0f} points on {SECOND_LABEL}: '
                   f'**{"met" if ok else "not met"}** — '
                   f'{_pct(rep["accuracy_mean"], rep["accuracy_std"])} % vs the anchor\'s '
                   f'{_pct(anc["accuracy_mean"], anc["accuracy_std"])} %.')
    for name, _ in PYG_RUNS[:2]:
        d = _load(res / f'{name}.json')
        ref = [r for r in (d or {}).get('rows', []) if r['variant'].startswith('reference')]
        if ref:
            x = ref[0]['ratio']
            out.append(f'- a Hybrid_LIF_GNN training step ≥ {STEP_GOAL:.0f}× the reference '
                       f'code\'s ({d["settings"]["precision"]}, batch 8, Objects-v0 '
                       'shape): '
                       f'**{"met" if x >= STEP_GOAL else "not met"}** — {x:.1f}× '
                       f'({ref[0]["p50_s"] * 1e3:.0f} vs {d["rows"][0]["p50_s"] * 1e3:.0f} ms '
                       'per step at p50, "Training speed" below).')
    rep = _load(res / 'crossval_hybrid_lif_gnn.json')
    if rep and rep.get('accuracy_per_split'):
        w = rep['wall_time_s']
        ok = w <= PROTOCOL_GOAL_S and rep['completed_splits'] == 5
        prec = (rep.get('recipe') or {}).get('precision') or 'fp32'
        out.append(f'- the 5-round default Hybrid_LIF_GNN protocol ≤ {PROTOCOL_GOAL_S // 60} '
                   f'min on the 2-core CPU: **{"met" if ok else "not met"}** — '
                   f'{w / 60:.1f} min wall ({_parallel(rep)}, {prec}).')
    return out


def _parallel(rep: dict) -> str:
    """How a report's rounds ran: ``lsn-ros crossval --jobs`` (its plan's phases) or parts
    merged by hand (``--merge``)."""
    plan = rep.get('parallel_plan')
    if not plan:
        n = rep.get('parallel_parts', 1)
        return f'{n} processes in parallel' if n > 1 else '1 process'
    phases = []
    for ph in sorted({p['phase'] for p in plan}):
        parts = [p for p in plan if p['phase'] == ph]
        rounds = ' ‖ '.join('{' + ','.join(str(r) for r in p['rounds']) + '}' for p in parts)
        th = sorted({p['threads'] for p in parts})
        phases.append(f'{rounds} on {"/".join(map(str, th))} thread'
                      + ('s' if th != [1] else '') + ' each' * (len(parts) > 1))
    return f'--jobs {rep.get("jobs", len(plan))}: ' + ', then '.join(phases)


#: a lever replaces a default only if, on EVERY dataset, its final-epoch and last-5-epoch
#: mean validation accuracy beat the baseline's by at least this many validation samples
MIN_GAIN_SAMPLES = 2


def validation_section(res: Path) -> list[str]:
    """Validation-only evidence (docs/results/validation/*.json) and the decisions."""
    runs = [r for r in (_load(f) for f in sorted((res / 'validation').glob('*.json'))) if r]
    if not runs:
        return ['No validation runs recorded.', '']
    lines = ['Every run: round 0\'s training part of the 5-round split, carved 80/20 into '
             'fit / validation (`scripts/validate_recipe.py`; the test part is never '
             'loaded). One seed, one run per setting, run under `nice -n ' +
             '/'.join(str(v) for v in sorted({r.get('nice', 0) for r in runs})) +
             '` (each record keeps its value) on the shared 2-core CPU, so a difference of '
             'one or two validation samples is noise. '
             'Runs: ' + ', '.join(
                 f'{r["model"]} {r["epochs"]} epochs on {r["dataset"]} '
                 f'({(r.get("recipe") or {}).get("precision") or "fp32"})' for r in
                 {(r['model'], r['dataset'], r['epochs']): r for r in runs}.values()) +
             ' (recipes: ' + ', '.join(f'{m} {_recipe_epochs(m)}' for m in
                                       sorted({r['model'] for r in runs})) +
             ' epochs; the LIF-GNN lr step at 40 is reached only by the 50-epoch runs). A '
             'lever is judged against the run of its `baseline` tag (default `base`, the '
             'default recipe when it ran; the Hybrid_SRM_FC runs after its recipe gained '
             'augmentation are judged against `aug`).', '',
             '| dataset | model | setting | epochs | val. acc. final % | best % (epoch) | '
             'mean of last 5 % | train acc. final % | wall |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in sorted(runs, key=lambda r: (r['dataset'], r['model'], r['epochs'],
                                         r['tag'] != 'base', r['tag'])):
        lines.append(f'| {r["dataset"]} (n_val {r["n_val"]}) | {r["model"]} | {r["tag"]} | '
                     f'{r["epochs"]} | {100 * r["val_acc_final"]:.2f} | '
                     f'{100 * r["val_acc_best"]:.2f} ({r["val_acc_best_epoch"]}) | '
                     f'{100 * r["val_acc_last5_mean"]:.2f} | '
                     f'{100 * r["train_acc_final"]:.1f} | {r["wall_time_s"] / 60:.1f} min |')
    for ds, suffix in (('Objects-v0', ''), ('Objects-v0-hard18', f'_{SECOND}')):
        anc = _load(res / f'crossval_anchor{suffix}.json')
        r0 = next((r for r in (anc or {}).get('rounds', []) if r.get('round') == 0), None)
        if r0 and r0.get('anchor') and any(r['dataset'] == ds for r in runs):
            a0 = r0['anchor']
            lines.append(f'| {ds} (n_val {a0["n_val"]}) | anchor (reference) | chosen '
                         f'k={a0["chosen"]["n_chunks"]}, C={a0["chosen"]["C"]:g} | — | '
                         f'{100 * a0["val_accuracy"]:.2f} | — | — | — | '
                         f'{a0["fit_time_s"] / 60:.1f} min |')
    lines.append('')
    for r in runs:
        if r.get('members'):
            n = r['n_val']
            own = ', '.join(f"seed {m['seed']} {round(m['val_acc_final'] * n)} / "
                            f"{m['val_acc_last5_mean'] * n:.1f}" for m in r['members'])
            lines.append(f"Ensemble `{r['tag']}` ({r['dataset']}, {r['model']}): the mean of "
                         f"{len(r['members'])} members' scores, one per seed (own "
                         'initialisation and shuffle order, same fitting part and recipe); '
                         f"validation samples right, final / last-5 mean, of {n}: {own}; "
                         f"the ensemble {round(r['val_acc_final'] * n)} / "
                         f"{r['val_acc_last5_mean'] * n:.1f}. The members' spread is what "
                         'one seed alone moves a single model.')
            lines.append('')
    for r in runs:
        if r.get('select') == 'val':
            n = r['n_val']
            lines.append(f"Selection `{r['tag']}` ({r['dataset']}, {r['model']}): "
                         '`crossval --select val` on the fitting part: trained on '
                         f"{r['n_fit']} samples, the weights of the best of {r['epochs']} "
                         f"epochs on an inner validation carve of {r['n_inner_val']} "
                         f"(epoch {r['selected_epoch']}, latest among ties) kept; that "
                         f"model scored {round(r['val_acc_final'] * n)} of {n} on the "
                         'outer validation part, which decided nothing. Its final and '
                         'last-5 columns are that one number, so the rule asks it to beat '
                         "both the baseline's final model and the mean of its last 5 "
                         'epochs; the best-epoch column is the outer log at the training '
                         'precision.')
            lines.append('')
    lines.append('The anchor rows are the same validation split (round 0, carve seed 0) as '
                 'seen by `fit_anchor` inside `crossval --model anchor`; its number is '
                 'that of the grid point chosen on this very split, so it is optimistic by '
                 'the selection (the hybrids\' best-epoch column likewise).')
    lines.append('')
    lines.append('**What was tried, what was chosen, why** (rule: a lever becomes a default '
                 f'only if it beats the baseline by ≥ {MIN_GAIN_SAMPLES} validation samples in '
                 'both the final and the last-5 mean, on every dataset):')
    lines.append('')
    tagged = {(r['model'], r['dataset'], r['epochs'], r['tag']): r for r in runs}
    by: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in runs:
        if r['tag'] != 'base':
            by.setdefault((r['model'], r['tag']), []).append(r)
    for (model, tag), rs in sorted(by.items()):
        verdicts, wins = [], []
        for r in sorted(rs, key=lambda r: (r['dataset'], r['epochs'])):
            b = tagged.get((model, r['dataset'], r['epochs'], r.get('baseline') or 'base'))
            where = f'{r["dataset"]}, {r["epochs"]} epochs'
            if b is None:
                verdicts.append(f'{where}: ' + ('a baseline only' if r.get('note') else
                                                'no matching baseline'))
                wins.append(False)
                continue
            step = 1.0 / r['n_val']
            d_fin = r['val_acc_final'] - b['val_acc_final']
            d_l5 = r['val_acc_last5_mean'] - b['val_acc_last5_mean']
            wins.append(d_fin >= MIN_GAIN_SAMPLES * step - 1e-9 and
                        d_l5 >= MIN_GAIN_SAMPLES * step - 1e-9)
            verdicts.append(f'{where}: final {100 * d_fin:+.2f}, last-5 mean '
                            f'{100 * d_l5:+.2f} points')
        datasets = {r['dataset'] for r in runs if r['model'] == model}
        chosen = all(wins) and {r['dataset'] for r in rs} == datasets and len(datasets) > 1
        base_tag = rs[0].get('baseline') or 'base'
        note = next((r['note'] for r in rs if r.get('note')), None)
        lines.append(f'- {model} `{tag}` vs `{base_tag}` — ' + (f'({note}) ' if note else '')
                     + '; '.join(verdicts) + '.' + ('' if note else ' ' + (
                         'Better on every dataset by the rule: it became the default recipe '
                         '(the 5-round rows above run it; chosen on validation, not on them).'
                         if chosen else 'Not enough evidence: default unchanged.')))
    lines.append('')
    return lines


#: the hybrids and datasets of the paired comparison against the anchor; a dataset's
#: records are ``crossval_<row><suffix>.json`` (split seed 0) and
#: ``crossval_<row><suffix>_seed<S>.json`` (other split seeds), the anchor's likewise
PAIRED_ROWS = ('hybrid_lif_gnn', 'hybrid_srm_fc')
PAIRED_DATASETS = (('', 'Objects-v0'), (f'_{SECOND}', 'Objects-v0-hard18'))
#: goals on the paired mean (points) and whether the interval must be above 0, per
#: (row, dataset suffix)
PAIRED_GOALS = {('hybrid_lif_gnn', ''): (3.0, True), ('hybrid_srm_fc', ''): (1.0, False),
                ('hybrid_lif_gnn', f'_{SECOND}'): (3.0, True),
                ('hybrid_srm_fc', f'_{SECOND}'): (1.0, True)}
#: honest accuracy goal of Hybrid_LIF_GNN on Objects-v0 (percent), speed goals (× the
#: reference loop's step: bf16 / fp32 on a CPU with native bf16; the default precision on
#: one without) and the 10-round paired protocol's wall-time goal (minutes)
LIF_ACC_GOAL = 96.0
STEP_GOALS = {'bf16': 20.0, 'fp32': 10.0}
DEFAULT_STEP_GOAL = 10.0
PAIRED_PROTOCOL_GOAL_MIN = 20.0


def _seed_records(res: Path, stem: str) -> list[tuple[str, dict[str, Any]]]:
    """``(file name, record)`` of ``crossval_<stem>.json`` and ``crossval_<stem>_seed*.json``
    that hold at least one round."""
    paths = [res / f'crossval_{stem}.json', *sorted(res.glob(f'crossval_{stem}_seed*.json'))]
    recs = [(p.name, _load(p)) for p in paths]
    return [(n, r) for n, r in recs if r and r.get('accuracy_per_split')]


def paired_comparison(res: Path, row: str, suffix: str) -> tuple[Any, list[str]]:
    """The paired comparison of ``row`` against the anchor on one dataset, over every
    split seed both have, and the model records left out for want of an anchor record on
    their splits. ``(None, [...])`` if nothing pairs."""
    sys.path.insert(0, str(ROOT))
    from lsn_ros.compare import compare_records, split_identity
    anchors = _seed_records(res, f'anchor{suffix}')
    ids = {split_identity(r) for _, r in anchors}
    models = _seed_records(res, f'{row}{suffix}')
    keep = [(n, r) for n, r in models if split_identity(r) in ids]
    left = [n for n, r in models if split_identity(r) not in ids]
    used = {split_identity(r) for _, r in keep}
    anchors = [(n, r) for n, r in anchors if split_identity(r) in used]
    return (compare_records(keep, anchors) if keep else None), left


def _iv(lo: float | None, hi: float | None) -> str:
    return '—' if lo is None else f'[{lo:+.2f}, {hi:+.2f}]'


def _compare_cmd(c: Any, res: Path) -> str:
    rel = Path('docs') / 'results'
    return ('`lsn-ros compare ' + ' '.join(str(rel / n) for n in c.model_files) +
            ' --against ' + ' '.join(str(rel / n) for n in c.baseline_files) + '`')


def paired_section(res: Path) -> tuple[list[str], dict[tuple[str, str], Any]]:
    """The paired table (every hybrid on both datasets) and the comparisons by
    (row, suffix) for the goals table."""
    from lsn_ros.compare import MIN_ROUNDS
    lines = [
        'Each hybrid against the linear anchor **on the same rounds** (same dataset, split '
        'seed and round index, so the same test samples): the per-round difference model − '
        'anchor in points, its mean, a 95 % paired t interval and a 95 % paired bootstrap '
        'interval (10 000 resamples of the rounds, seed 0), and wins / ties / losses. The '
        f'evidence rule wants ≥ {MIN_ROUNDS} paired rounds (two split seeds × 5); rows with '
        'fewer are marked. One test sample is 0.69 points on Objects-v0 (144 per round) and '
        '1.39 points on Objects-v0-hard18 (72). Generated by `lsn_ros.compare` from the '
        'crossval records; each row\'s command is in the goals table below or reads '
        '`lsn-ros compare MODEL.json [MODEL_SEED1.json] --against ANCHOR.json '
        '[ANCHOR_SEED1.json]`.', '',
        '| model | dataset | paired rounds (split seeds) | model − anchor per round (points) '
        '| mean | 95 % t interval | 95 % bootstrap interval | wins / ties / losses | '
        f'≥ {MIN_ROUNDS} rounds |', '|---|---|---|---|---|---|---|---|---|']
    found: dict[tuple[str, str], Any] = {}
    for row in PAIRED_ROWS:
        label = next(lab for r, lab, *_ in ROWS if r == row)
        for suffix, ds in PAIRED_DATASETS:
            c, left = paired_comparison(res, row, suffix)
            if c is None:
                lines.append(f'| {label} | {ds} | no record pairs with the anchor | — | — | '
                             '— | — | — | — |')
                continue
            found[(row, suffix)] = c
            seeds = ', '.join(str(s) for s in c.seeds)
            per = '; '.join(f'seed {s}: ' + ', '.join(f'{r.diff:+.2f}' for r in c.rounds
                                                      if r.seed == s) for s in c.seeds)
            rule = ('yes' if c.meets_round_rule else
                    f'**no**: only split seed{"s" * (len(c.seeds) > 1)} {seeds}, {c.n} '
                    'rounds')
            if left:
                rule += f' ({", ".join(left)}: no anchor record on its splits)'
            lines.append(f'| {label} | {ds} | {c.n} ({seeds}) | {per} | {c.mean:+.2f} | '
                         f'{_iv(c.t_low, c.t_high)} | {_iv(c.boot_low, c.boot_high)} | '
                         f'{c.wins} / {c.ties} / {c.losses} | {rule} |')
    return lines + [''], found


def _machines(reps: list[dict[str, Any]]) -> str:
    """Host, cores and CPU of the records (the first one's) and each record's end load."""
    m = reps[0].get('machine') or {}
    loads = [((r.get('machine') or {}).get('loadavg_at_end') or [None])[0] for r in reps]
    return (f'{m.get("cpu_count", "?")}-core `{m.get("host", "?")}`, CPU '
            f'{m.get("processor") or "model not recorded"}; 1-min load at the end '
            + ' / '.join('?' if v is None else f'{v:.1f}' for v in loads))


def _paired_goal_row(res: Path, found: dict[tuple[str, str], Any], row: str,
                     suffix: str) -> str:
    label = next(lab for r, lab, *_ in ROWS if r == row).split(' (')[0]
    ds = dict(PAIRED_DATASETS)[suffix]
    want, above = PAIRED_GOALS[(row, suffix)]
    goal = (f'≥ {want:+.0f} point' + 's' * (want != 1) +
            (', interval above 0' if above else ''))
    c = found.get((row, suffix))
    if c is None:
        return f'| {label} − anchor, {ds} | no paired record | {goal} | **missed** | — | — |'
    ok = c.mean >= want and (not above or (c.t_low is not None and c.t_low > 0
                                           and c.boot_low > 0))
    status = ('**missed**' if not ok else '**met**' if c.meets_round_rule else
              f'**not judged** ({c.n} of the ≥ 10 rounds)')
    recs = [_load(res / n) for n in c.model_files]
    return (f'| {label} − anchor, {ds}, {c.n} paired rounds | {c.mean:+.2f} points, t '
            f'{_iv(c.t_low, c.t_high)}, bootstrap {_iv(c.boot_low, c.boot_high)} | {goal} | '
            f'{status} | {_compare_cmd(c, res)} | {_machines([r for r in recs if r])} |')


def _bench_ratio(d: dict[str, Any] | None) -> float | None:
    ref = [r for r in (d or {}).get('rows', []) if r['variant'].startswith('reference')]
    return ref[0]['ratio'] if ref else None


def _bench_cmd(d: dict[str, Any]) -> str:
    s = d['settings']
    auto = (d.get('precision_choice') or {}).get('requested') == 'auto'
    return (f'`lsn-ros bench models --pyg-only --threads {s["threads"]} --clock {s["clock"]} '
            f'--pyg-reps {s["pyg_reps"]} --naive-reps {s["naive_reps"]}'
            + ('' if auto else f' --precision {s["precision"]}') + '`')


def _bench_machine(d: dict[str, Any]) -> str:
    pc = d.get('precision_choice')
    feats = '' if pc is None else '; native bf16: ' + (', '.join(pc.get('features') or [])
                                                       or 'none')
    la = d.get('load_average_end')
    return (f'{d.get("cpu_count", "?")}-core {d.get("cpu")}{feats}, {d.get("time_utc", "?")} '
            'UTC' + (f', 1-min load {la[0]:.1f} at end' if la else ''))


def _default_precision_bench(res: Path) -> list[dict[str, Any]]:
    """The PyG bench records of the Objects-v0 shape run with the default precision
    (``auto``) on a CPU without native bf16 features, process-CPU clock first, then newest
    first."""
    recs = [d for p in sorted(res.glob('bench_pyg_*.json')) if (d := _load(p))]
    recs = [d for d in recs if (d.get('precision_choice') or {}).get('requested') == 'auto'
            and not d['precision_choice'].get('features')
            and d['settings'].get('locations') == 39 and not d['settings'].get('model_arg')
            and _bench_ratio(d) is not None]
    recs.sort(key=lambda d: d.get('time_utc', ''), reverse=True)
    return sorted(recs, key=lambda d: d['settings'].get('clock') != 'cpu')


def _speed_goal_rows(res: Path) -> list[str]:
    b16, f32 = _load(res / 'bench_pyg_bf16.json'), _load(res / 'bench_pyg_fp32.json')
    out = []
    if b16 and f32:
        r16, r32 = _bench_ratio(b16), _bench_ratio(f32)
        ok = r16 >= STEP_GOALS['bf16'] and r32 >= STEP_GOALS['fp32']
        out.append('| training step vs the reference code, bf16 / fp32 (a CPU with native '
                   f'bf16) | {r16:.1f}× / {r32:.1f}× | ≥ {STEP_GOALS["bf16"]:.0f}× / '
                   f'≥ {STEP_GOALS["fp32"]:.0f}× | **{"met" if ok else "missed"}** | '
                   f'{_bench_cmd(b16)}; the same with `--precision fp32` | '
                   f'{_bench_machine(b16)}' + ('' if b16.get('precision_choice') else
                                               ' (the record names no CPU model; issue 24 '
                                               'says an Intel Xeon)') + ' |')
    recs = _default_precision_bench(res)
    if recs:
        d, x = recs[0], _bench_ratio(recs[0])
        verdict = 'met' if x >= DEFAULT_STEP_GOAL else 'missed'
        also = ''.join(f'; {_bench_ratio(o):.2f}× by {o["settings"]["clock"]} clock '
                       f'({o.get("time_utc")} UTC)' for o in recs[1:])
        out.append('| training step vs the reference code with the default precision, a CPU '
                   f'without native bf16 | {x:.2f}× ({d["settings"]["precision"]}, '
                   f'{d["settings"]["clock"]} clock{also}) | '
                   f'≥ {DEFAULT_STEP_GOAL:.0f}× | **{verdict}** | {_bench_cmd(d)} | '
                   f'{_bench_machine(d)} |')
    else:
        out.append('| training step vs the reference code with the default precision, a CPU '
                   'without native bf16 | no record here (issue 24: 0.45×, then a bf16 '
                   'default, 2-core AMD EPYC) | ≥ 10× | **missed** (as reported; no '
                   '`bench_pyg_*.json` of the default precision on such a CPU) | '
                   '`lsn-ros bench models --pyg-only --threads 1 --clock wall` | — |')
    return out


def issue24_goals(res: Path, found: dict[tuple[str, str], Any]) -> list[str]:
    """The goals table: today's numbers from the records, missed goals marked missed."""
    lines = ['| figure | today (from the records) | goal | status | command | machine |',
             '|---|---|---|---|---|---|']
    for row, suffix in PAIRED_GOALS:
        lines.append(_paired_goal_row(res, found, row, suffix))
    lif = _seed_records(res, 'hybrid_lif_gnn')
    if lif:
        accs = [100 * a for _, r in lif for a in r['accuracy_per_split']]
        s0 = lif[0][1]
        ok = min(100 * s0['accuracy_mean'], float(sum(accs) / len(accs))) >= LIF_ACC_GOAL
        lines.append(f'| Hybrid_LIF_GNN honest accuracy, Objects-v0 | '
                     f'{_pct(s0["accuracy_mean"], s0["accuracy_std"])} % (split seed 0); '
                     f'{sum(accs) / len(accs):.2f} % over all {len(accs)} rounds | '
                     f'≥ {LIF_ACC_GOAL:.0f} % | **{"met" if ok else "missed"}** | '
                     '`lsn-ros crossval --model hybrid_lif_gnn ...` (scripts/run_objects_v0.sh; '
                     f'`--seed 1` for the second record) | {_machines([r for _, r in lif])} |')
    lines.append('| the same defaults on a dataset this repository does not hold | no record '
                 'here (issue 24: −1.3 points, Hybrid_LIF_GNN) | ≥ anchor + 2 points | '
                 '**missed** (as reported; judged outside the repository) | — | — |')
    lines += _speed_goal_rows(res)
    if lif:
        walls = [r['wall_time_s'] / 60 for _, r in lif]
        anc = _seed_records(res, 'anchor')
        ok = len(lif) >= 2 and sum(walls) <= PAIRED_PROTOCOL_GOAL_MIN
        lines.append(f'| {5 * len(lif)}-round paired protocol, Hybrid_LIF_GNN, the 2-core CPU | '
                     f'{sum(walls):.1f} min (' + ' + '.join(f'{w:.1f}' for w in walls) +
                     ' min wall, one per split seed' + (
                         f'; the anchor on the same rounds another '
                         f'{sum(r["wall_time_s"] for _, r in anc) / 60:.1f} min' if anc else '')
                     + f') | ≤ {PAIRED_PROTOCOL_GOAL_MIN:.0f} min | '
                     f'**{"met" if ok else "missed"}** | `lsn-ros crossval --model '
                     f'hybrid_lif_gnn --jobs {lif[0][1].get("jobs", 1)} --precision '
                     f'{(lif[0][1].get("recipe") or {}).get("precision") or "fp32"} '
                     '[--seed 1] ...` | '
                     f'{_machines([r for _, r in lif])} |')
    return lines + ['']


def goals(res: Path) -> list[str]:
    """The issue's goals, checked against the JSON."""
    out = []
    for row, goal in GOALS.items():
        rep = _load(res / f'crossval_{row}.json')
        label = next(lab for r, lab, *_ in ROWS if r == row)
        if rep is None or not rep.get('accuracy_per_split'):
            out.append(f'- {label} ≥ {goal:.0%} (honest): **not run**.')
            continue
        ok = rep['accuracy_mean'] >= goal
        out.append(f'- {label} ≥ {goal:.0%} (honest): **{"met" if ok else "not met"}** — '
                   f'{_pct(rep["accuracy_mean"], rep["accuracy_std"])} % over '
                   f'{rep["completed_splits"]} rounds of {rep["epochs"]} epochs '
                   '(per round: ' +
                   ', '.join(f'{100 * a:.2f}' for a in rep['accuracy_per_split']) + ').')
    rep = _load(res / 'crossval_hybrid_lif_gnn.json')
    if rep and rep.get('accuracy_per_split'):
        w = rep['wall_time_s']
        full = _recipe_epochs('hybrid_lif_gnn')
        ok = w <= WALL_GOAL_S and rep['completed_splits'] == 5
        short = full is not None and rep['epochs'] < full
        verdict = ('met' if ok and not short else
                   f'met only for the shortened run ({rep["epochs"]} of the recipe\'s {full} '
                   'epochs)' if ok else 'not met')
        par = (f', {_parallel(rep)}, {rep["wall_time_serial_s"] / 60:.0f} min summed' if
               rep.get('parallel_parts', 1) > 1 else '')
        prec = (rep.get('recipe') or {}).get('precision')
        if prec and prec != 'fp32':
            par += f', --precision {prec}'
        out.append(f'- 5-split Hybrid_LIF_GNN protocol ≤ {WALL_GOAL_S // 60} min on the 2-core '
                   f'CPU: **{verdict}** — {w / 60:.1f} min wall for {rep["completed_splits"]} '
                   f'rounds × {rep["epochs"]} epochs{par} (recorded in the JSON as '
                   'wall_time_s; the machine\'s load during the runs: "Runs" below).')
    return out


def _recipe_epochs(model: str) -> int | None:
    """The epoch count of a model's TRAIN_DEFAULTS (None if the model is not importable)."""
    try:
        sys.path.insert(0, str(ROOT))
        from lsn_ros.snn.registry import model_class
        return int(model_class(model).TRAIN_DEFAULTS['epochs'])
    except Exception:  # noqa: BLE001 - the doc is still generated without it
        return None


def timestep_plot(res: Path, out_dir: Path) -> list[str]:
    """Per-timestep accuracy figure from every eval_<row>.json that has one."""
    evals = [(row, label, _load(res / f'eval_{row}.json')) for row, label, *_ in ROWS]
    evals = [(r, lab, e) for r, lab, e in evals if e and e.get('timestep_accuracy')]
    if not evals:
        return ['No timestep-wise evaluation was run (`lsn-ros eval --json` missing).']
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    sys.path.insert(0, str(ROOT))
    from lsn_ros.runlog import save_figure
    lines = []
    for row, label, e in evals:
        fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=110)
        bd = e.get('bin_duration_s') or 1.0
        steps = np.asarray(e.get('timesteps') or
                           range(1, len(next(iter(e['timestep_accuracy'].values()))) + 1))
        for name, acc in e['timestep_accuracy'].items():
            t = steps * bd
            style = {'time_weighted': dict(color='tab:red', lw=2),
                     'hybrid': dict(color='black', lw=2)}.get(name, dict(lw=1.2))
            ax.plot(t, 100 * np.asarray(acc), label=name.replace('_', '-'), **style)
        ax.set_xlabel('time [s]' if e.get('bin_duration_s') else 'time bin')
        ax.set_ylabel('accuracy [%] (ties split)')
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(loc='lower right')
        ax.set_title(f'{label}: timestep-wise inference (Objects-v0)', fontsize=9)
        png = save_figure(fig, out_dir / f'timesteps_{row}.png')
        lines.append(f'![timestep-wise accuracy, {label}]({png.relative_to(out_dir.parent)})')
        lines.append('')
        lines.append(f'{label}, checkpoint `{Path(str(e.get("checkpoint", "?"))).name}` on '
                     f'{e["n_samples"]} held-out samples; final accuracy per decision: ' +
                     ', '.join(f'{k} {100 * v[-1]:.2f} %'
                               for k, v in e['timestep_accuracy'].items()) + '.')
        lines.append('')
    return lines


def energy_tables(res: Path) -> list[str]:
    lines: list[str] = []
    for row, label, *_ in ROWS:
        e = _load(res / f'energy_{row}.json')
        if not e or not e.get('rows'):
            continue
        keys = [k for k in ('layer', 'rate', 'F', 'synops', 'ann_ops', 'energy_pJ',
                            'ann_energy_pJ', 'ratio') if k in e['rows'][0]]
        hidden = (e.get('model_config') or {}).get('hidden')
        if row == 'hybrid_srm_fc' and hidden is not None:
            label = f'{label} (H = {hidden}; the paper\'s Table 4 model has H = 32)'
        lines.append(f'**{label}** (measured spike rates on {e["n_samples"]} held-out samples; '
                     'per sample; F = mean presynaptic rate, F1 over time / F2 over '
                     'locations; ratio = ANN energy / SNN energy):')
        lines.append('')
        lines.append('| ' + ' | '.join(keys) + ' |')
        lines.append('|' + '---|' * len(keys))
        for r in e['rows']:
            lines.append('| ' + ' | '.join(
                (f'{r[k]:.4g}' if isinstance(r.get(k), float) else
                 ('' if r.get(k) is None else str(r[k]))) for k in keys) + ' |')
        lines.append('')
    if not lines:
        lines = ['No energy table was measured (`lsn-ros energy --json` missing).', '']
    lines.append("Paper Table 6 (Objects-v0, Hybrid_LIF_GNN; #op ×10⁸; benefit = GNN energy "
                 "/ SNN energy at 45 nm):")
    lines.append('')
    lines.append('| network | #op ×10⁸ | compute-energy benefit |')
    lines.append('|---|---|---|')
    for n, op, b in PAPER_T6:
        lines.append(f'| {n} | {op} | {f"{b}×" if b else "—"} |')
    lines.append('')
    lines.append('Paper Table 4 (Objects-v1, Hybrid_SRM_FC; #op ×10⁶):')
    lines.append('')
    lines.append('| network | #op ×10⁶ | compute-energy benefit |')
    lines.append('|---|---|---|')
    for n, op, b in PAPER_T4:
        lines.append(f'| {n} | {op} | {f"{b}×" if b else "—"} |')
    lines.append('')
    return lines


def run_notes(res: Path) -> list[str]:
    notes = _load(res / 'runs.json')
    lines: list[str] = []
    reps = [(row, _load(res / f'crossval_{row}.json')) for row, *_ in ROWS]
    reps = [(r, p) for r, p in reps if p]
    if reps:
        m = reps[0][1].get('machine', {})
        lines.append(f'Machine: {m.get("cpu_count")} CPU cores ({m.get("processor") or "?"}), '
                     f'torch threads {m.get("torch_threads")}, CUDA {m.get("cuda")}; versions '
                     + ', '.join(f'{k} {v}' for k, v in reps[0][1].get('versions', {}).items())
                     + '.')
        lines.append('')
        lines.append('| row | recipe | load average at end (1/5/15 min) | seed |')
        lines.append('|---|---|---|---|')
        for r, p in reps:
            rec = p.get('recipe', {})
            rs = ', '.join(f'{k}={v}' for k, v in rec.items() if v not in (None, 0, 0.0))
            if p.get('fit'):
                rs = f'fit={p["fit"]}'
            la = p.get('machine', {}).get('loadavg_at_end')
            las = '/'.join(f'{v:.1f}' for v in la) if la else '?'
            lines.append(f'| {r} | {rs} | {las} | {p.get("seed")} |')
        lines.append('')
    if notes:
        for n in notes.get('notes', []):
            lines.append(f'- {n}')
        for c in notes.get('commands', []):
            lines.append(f'    {c}')
        lines.append('')
    return lines


#: the hand-written explanation of the finger-layout option (numbers: the synth2f rows of
#: the validation table above, generated from docs/results/validation/synth2f_*.json)
FINGER_LAYOUT_TEXT = (
    'Objects-v0 has one finger (39 taxels), so the layout only matters for two-finger '
    'data. The reference code (TactileLSN `HybridLIFGNN`) stacks the two fingers: '
    '`torch.cat((x[:, :39], x[:, 39:]), dim=-1)` gives 39 nodes × 4 features (both '
    "fingers' polarities of taxel p) and one MST over a pad. Today's default `nodes` has "
    '78 nodes × 2 features and one MST per pad. `stacked` is an option (`--model-arg '
    'finger_layout=stacked`); the default stays `nodes`. The synthetic-2f rows above come'
    ' from `scripts/validate_finger_layout.py`: 200 synthetic two-finger grasps (10 '
    'classes, seed 0, T = 200 bins of 20 ms) written as a bag, read through `BagDataset`,'
    ' and carved 80/20 into fit / validation. There is no test split, and only one seed '
    'was run. The two layouts tie within one or two validation samples (65.0 / 67.5 % '
    'final; 72.5 % best for both), and both memorise the fit part (train 97–99 %). The '
    'wall times differ mainly because of machine load: the `nodes` run overlapped a load '
    'average of up to 20 on the 2 CPU cores. A quiet-machine comparison of the training '
    'step is in the next section (stacked 1.9× cheaper per step). Judging this on the '
    'real two-finger dataset is still to do.')


def finger_layout_section() -> list[str]:
    return ['### Finger layout on two-finger data (`finger_layout`)', '', FINGER_LAYOUT_TEXT,
            '']


#: (JSON name, how the setting row reads) of the PyG side-by-side runs
PYG_RUNS = (('bench_pyg_fp32', 'Objects-v0 shape (L = 39, T = 250, K = 36), fp32'),
            ('bench_pyg_bf16', 'same, bf16 (ours and PyG variant)'),
            ('bench_pyg_2f_nodes', 'two fingers (L = 78, T = 250, K = 20), `nodes`, fp32'),
            ('bench_pyg_2f_stacked', 'two fingers, `stacked` (39 × 4), fp32'))
PYG_INTRO = (
    '`lsn-ros bench models --pyg-only --clock cpu --pyg-reps 20 --naive-reps 3 '
    '[--precision bf16 --breakdown 12] [--locations 78 --classes 20 --model-arg '
    'finger_layout=...] '
    '--json ...` (JSON in `docs/results/bench_pyg_*.json`). Each run is one Adam training'
    ' step of Hybrid_LIF_GNN (forward + MSE loss + backward), batch 8, random 0/1 input '
    "at rate 0.05, one thread, process CPU time. Before timing, every variant's outputs "
    'are checked equal to ours in float64. The rows are:\n'
    '\n'
    '- ours;\n'
    '- the same model with both TAGConv layers replaced by `torch_geometric.nn.TAGConv` '
    '(2.8.1) on a batched disjoint graph;\n'
    "- the reference code's structure: a Python loop over T and L with one PyG TAGConv "
    'call per step (always fp32), with torch\'s default Adam (ours: lsn_ros\'s optimizer, '
    'fused Adam).')
PYG_TAIL = (
    "The dense TAGConv is only 1.5–1.8× faster than PyG's: the graph convolution is not "
    'where the time goes. Where it goes is in the breakdown below (`--breakdown 12`, '
    'torch.profiler self CPU time of the profiled steps, so its total is above the timed '
    'p50). The big items each stream a tensor of ~5 M values per layer through memory '
    '(T·N·L·64 for the spatial conv layer, L·N·T·64 for the temporal one): the LIF '
    'recurrences forward and backward, the FC1 products and the conv weight gradients. '
    'Earlier on 16 Dec the LIF kernels came to read bf16 currents and visit the LLIF order'
    ' in place (no cast or permuted copies), the optimizer was fused, glibc came to keep '
    "freed step memory (no page faults per step), the C kernels were compiled for this CPU's"
    ' vector units (`-march=native`, bitwise the portable build, tested) and the TAGConv '
    'bias became one more weight column on an input feature of ones (bf16 77.5 → 64 ms, '
    'fp32 172 → 130 ms on the Objects-v0 shape). Since then:\n'
    '\n'
    '- **checkpointed BPTT in the LIF kernels**: the training forward no longer writes every'
    ' potential. It keeps the potential of every 15th visited step and the 16-bit currents;'
    ' the backward recomputes each segment of 15 steps, 4096 columns at a time, in a '
    'scratch that stays in L2, bitwise the forward\'s potentials (tested across segment '
    'and block boundaries). Each conv layer\'s LIF forward moves 4 instead of 8 bytes per '
    'value under bf16 and went from 4.1 to 2.1 ms; the backward stayed at 4.4 ms (it reads '
    'currents instead of potentials, but recomputes them). bf16 step 68.7 → 64.8 ms at p50 '
    'of 41 interleaved steps each, the weights bitwise equal after them.\n'
    '- **the per-epoch test log runs at the training precision** (it is only logged, never '
    'a decision; validation and the final evaluation stay fp32): a bf16 pass over 144 '
    'samples takes 0.39 s instead of 0.96 s, because the fp32 FC1 products run at only '
    '~55 GFLOP/s against the bf16 matrix units. Not a step change, but ~10 % of an epoch.\n'
    '\n'
    'Together they took the 5-round protocol from 16.8 to 12.7 min wall (above). The table '
    'shows the middle of three back-to-back runs of each precision (quiet machine, right '
    'after the protocol run): the reference loop was 12.8×, 13.2× and 13.4× our bf16 step (ours '
    '60.5–64.1 ms) and 6.05×, 6.2× and 7.1× our fp32 step (ours 130–140 ms); the literal loop '
    'itself ranged 752–972 ms. Before this change the same command gave 12.0–13.2× and '
    '6.0–8.0×: the step gain is within the run-to-run spread of the ratio. The two-finger '
    '`nodes` row (twice the tensors of the one-finger model; 375–495 ms per step earlier) '
    'is the least certain row. The fp32 breakdown is left out: in two runs its profiled '
    'steps summed to ~4× the timed step (the profiler, not the step; we did not chase it).\n'
    '\n'
    'The issue suspected the dense FC1 products on mostly-zero spikes (2–7 % ones on '
    'Objects-v0). A CSR kernel that skips the zeros was measured on this CPU and '
    'rejected. At those densities its forward was 1.3× faster than MKL on the spatial FC1'
    ' (2000 × 2496 → 128) and 1.8–2.3× slower on the temporal FC1 (312 × 16000 → 128): the '
    'weight rows it gathers are memory-bound, while MKL\'s dense GEMM runs at ~64 GMAC/s. '
    'The input gradient stays dense either way, because the surrogate is non-zero at '
    '40–60 % of the entries.')


def _breakdown_rows(d: dict[str, Any]) -> list[str]:
    rows = []
    for b in d['rows'][0].get('breakdown', []):
        shapes = ' × '.join('(' + ', '.join(str(v) for v in sh) + ')' for sh in b['shapes'][:3])
        calls = '' if b['calls_per_step'] is None else f"{b['calls_per_step']:g}"
        rows.append(f"| `{b['op']}` | {shapes} | {calls} | {b['ms_per_step']:.1f} | "
                    f"{100 * b['share']:.1f} |")
    return rows


def pyg_section(res: Path) -> list[str]:
    """The training-step table against PyTorch Geometric (docs/results/bench_pyg_*.json)."""
    runs = [(label, d) for name, label in PYG_RUNS if (d := _load(res / f'{name}.json'))]
    if not runs:
        return []
    rows = []
    for label, d in runs:
        cells = [label]
        for r in d['rows']:
            ms = f"{r['p50_s'] * 1e3:.1f} / {r['p99_s'] * 1e3:.1f}"
            cells.append(ms if r['ratio'] == 1.0 else f"{ms} ({r['ratio']:.2f}×)")
        rows.append('| ' + ' | '.join(cells) + ' |')
    when = sorted(d['time_utc'] for _, d in runs)
    loads = [d['load_average_end'][0] for _, d in runs]
    reps = runs[0][1]['settings']
    out = ['## Training speed side by side with PyTorch Geometric (issue 12 item 4)', '',
           PYG_INTRO, '',
           f'Runs: {when[0]} – {when[-1]} UTC on the 2-core CPU, 1-min load average at their '
           f'ends {min(loads):.1f}–{max(loads):.1f}. n = {reps["pyg_reps"]} steps per variant '
           f'({reps["naive_reps"]} for the literal loop), so p99 is close to the maximum.', '',
           '| setting | ours p50 / p99 ms | PyG TAGConv p50 / p99 ms (× ours) | '
           'reference per-step loop p50 / p99 ms (× ours) |', '|---|---|---|---|',
           *rows, '', PYG_TAIL, '']
    for label, d in runs:
        if d['rows'][0].get('breakdown'):
            out += [f'Where our step goes — {label}:', '',
                    '| op | input shapes | calls / step | ms / step | share % |',
                    '|---|---|---|---|---|', *_breakdown_rows(d), '']
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--results', default=str(ROOT / 'docs' / 'results'))
    ap.add_argument('--out', default=str(ROOT / 'docs' / 'results.md'))
    a = ap.parse_args(argv)
    res, out = Path(a.results), Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plots = out.parent / 'plots'
    plots.mkdir(parents=True, exist_ok=True)
    table, notes = accuracy_table(res)
    paired, found = paired_section(res)
    lines = [
        '# Results on real NeuTouch data (Objects-v0)', '',
        '<!-- generated by scripts/make_results.py from docs/results/*.json; do not edit -->',
        '',
        'Data: the TactileSGNet release of NeuTouch **Objects-v0** (`Ev-Objects.zip`, '
        '`lsn-ros data fetch ev-objects`: 720 grasps, 36 objects, 39 taxels × 2 '
        'polarities × 250 bins of 20 ms), pooled and re-split as the paper does.',
        '',
        '**Protocol (honest):** k rounds of a stratified 80/20 split (`lsn-ros crossval`), '
        'each model trained from scratch with its default recipe; the reported accuracy is '
        'that of the **final** model on the round\'s test split (mean ± sample std over '
        'rounds). The test split decides nothing. For comparison with the published tables, '
        "the best test accuracy over epochs (the paper's optimistic protocol, which selects on "
        'the test set) is shown beside it, clearly labelled. That per-epoch test log runs at '
        'the training precision (bf16 for Hybrid_LIF_GNN; the final model is evaluated in '
        'fp32).', '',
        *table, '',
        *anchor_notes(res), *seed_notes(res), '',
        '**Goals of issue 5:**', '', *goals(res), '',
        '**Goals of issue 12 (same defaults on a second dataset):**', '',
        *anchor_goals(res), '',
        'Paper columns: Objects-v0 numbers are Kang et al. Table 5 (TactileSGNet rows quoted '
        'there from Gu et al.); they report the best epoch on the test split. Objects-v1 '
        'numbers (Tables 2, 3, 7) are on a *different* dataset and are shown only as '
        'reference.', '',
        *notes, '',
        '## Paired comparison against the anchor (issue 24)', '',
        *paired,
        '**Goals of issue 24** (honest protocol; missed goals stay marked missed; '
        'the interval goals are judged on both intervals):', '',
        *issue24_goals(res, found),
        '## Validation evidence for the recipes (issue 12)', '',
        *validation_section(res),
        'Input, readout, loss and averaging levers judged paired on validation (merged '
        'bins, count readout, SWA, snapshot ensembles, per-step loss), and the live cost of '
        'seed ensembles: [levers.md](levers.md), written from '
        '`results/validation/paired/` and `results/live_ensemble_cost.json`.', '',
        *finger_layout_section(),
        *pyg_section(res),
        '## Timestep-wise inference (Alg. 1/2, eqs. 20/21)', '',
        *timestep_plot(res, plots),
        '## Energy (SynOps, paper Tables 4 and 6)', '',
        *energy_tables(res),
        '## Runs', '',
        *run_notes(res),
    ]
    out.write_text('\n'.join(lines).rstrip() + '\n')
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
