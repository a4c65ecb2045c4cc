"""Model cards of the shipped default models (``models/<task>.md``).

A card is a JSON front matter (what the checkpoint is, its data, training and held-out
numbers) between ``---`` lines, then Markdown for a reader. Every writer here is a pure
function of a checkpoint (``lsn_ros.checkpoint.Checkpoint``), its path (name and size)
and the record of the run that made it (the dict its summary JSON holds), so a card can
be written again from a kept record without training:

* :func:`task_card`: one model trained on a task, no selection;
* :func:`objects_card`: the objects model picked among candidates on validation;
* :func:`slip_card`: the slip model picked among window-level candidates;
* :func:`slip_stream_card` / :func:`stream_section`: the streaming-matched slip model
  (picked, or its stream tables appended to the card of the model that was kept);
* :func:`slip_early_card`: the early slip detector and its operating point.

``goal_ref`` arguments name where a card's goal is stated (written into the text as
given).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Sequence, TYPE_CHECKING

from .candidates import meets, ObjectsCandidate, policy_key, SlipCandidate
from .serving import describe

if TYPE_CHECKING:
    from .checkpoint import Checkpoint

__all__ = ['checkpoint_meta', 'task_card', 'versus_anchor', 'objects_card', 'slip_card',
           'stream_row', 'window_table', 'slip_stream_card', 'stream_title',
           'stream_section', 'slip_early_card']

#: the last bullet of every card but the early slip detector's
NOT_REAL = ('- **Not** a model of real NeuTouch data: train your own with '
            '`lsn-ros train --bags ...` on recorded bags (README).')


def checkpoint_meta(task: str, ck: Checkpoint, path: Path) -> dict[str, Any]:
    """What every card's front matter states about the checkpoint itself: task, file,
    model and its scalar kwargs, parameters, classes, binning, sensor."""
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


def _front(meta: dict[str, Any]) -> list[str]:
    return ['---', json.dumps(meta, indent=2), '---', '']


def _model_lines(ck: Checkpoint) -> list[str]:
    """The ``Model`` and ``Classes`` bullets."""
    return [f'- **Model**: `{ck.model.config["name"]}` — {describe(ck.model)}.',
            f'- **Classes** ({len(ck.classes)}): {", ".join(ck.classes)}.']


def _sensor(ck: Checkpoint) -> str:
    return f'({ck.layout.fingers} fingers, {ck.layout.n_locations} taxels, 2 polarities)'


def _binning_line(ck: Checkpoint, window: bool) -> str:
    """The ``Binning`` bullet; with ``window`` the window length in seconds too."""
    b = ck.binning
    if not window:
        return (f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps}'
                f', a channel fires when its event count in a bin exceeds {b.threshold}.')
    return (f'- **Binning**: {b.bin_duration_s * 1e3:g} ms bins × T = {ck.model.n_steps} '
            f'(window {b.bin_duration_s * ck.model.n_steps:g} s), a channel fires when its '
            f'event count in a bin exceeds {b.threshold}.')


def _pct(v: float | None) -> str:
    return '-' if v is None else f'{v * 100:.1f} %'


def _window_cells(h: dict[str, Any]) -> str:
    """``accuracy | slip recall | stable windows called slip`` of window metrics ``h``."""
    return (f"{_pct(h['accuracy'])} | {_pct(h['slip_recall'])} | "
            f"{_pct(h['stable_false_alarm_rate'])}")


def _baseline_name(bl: dict[str, Any]) -> str:
    """The chunked-count logistic baseline as a table names it."""
    return f"logreg, chunked counts ({bl['chosen']['chunks']} chunks, C {bl['chosen']['C']:g})"


def _ms(v: float | None) -> str:
    return '-' if v is None else f'{v:.0f} ms'


# --------------------------------------------------------------------------- objects
def task_card(task: str, spec: dict[str, Any], ck: Checkpoint, acc: float, n_train: int,
              n_test: int, wall_s: float, path: Path, threads: int) -> str:
    """The card of one model trained on ``task`` without selection.

    Args:
        spec: ``train_seed``, ``test_seed``, ``epochs``, ``recipe`` of the run.
        acc: held-out accuracy (0..1) on ``n_test`` samples; ``n_train`` trained on.
        wall_s: training wall time (s); ``threads`` the torch threads it ran on.
    """
    meta = {
        **checkpoint_meta(task, ck, path),
        'data': {'generator': 'lsn_ros.data.synth', 'train_seed': spec['train_seed'],
                 'test_seed': spec['test_seed'], 'train_samples': n_train,
                 'test_samples': n_test},
        'training': {'epochs': spec['epochs'], 'recipe': spec['recipe'], 'seed': 0,
                     'wall_time_s': round(wall_s, 1), 'threads': threads},
        'heldout_synthetic_accuracy': round(acc, 4),
        'size_bytes': path.stat().st_size,
    }
    what = 'grasped-object recognition' if task == 'objects' else 'rotational slip detection'
    text = [*_front(meta),
            f'# Default {task} model: `{path.name}`', '',
            f'- **Task**: {what} on the synthetic NeuTouch-like sensor {_sensor(ck)}.',
            *_model_lines(ck), _binning_line(ck, window=True),
            f'- **Held-out synthetic accuracy**: {acc * 100:.1f} % on {n_test} samples '
            f'(sample seed {spec["test_seed"]}; trained on {n_train} samples of seed '
            f'{spec["train_seed"]}, {spec["epochs"]} epochs, {wall_s:.0f} s on CPU).',
            NOT_REAL, '- Regenerate: `python scripts/train_default_models.py`.', '']
    return '\n'.join(text)


def versus_anchor(pick: ObjectsCandidate, anchor: dict[str, Any], goal_ref: str) -> str:
    """The sentence comparing the shipped model with the linear anchor on the held-out
    seed (the goal, stated in ``goal_ref``: at least the anchor's accuracy)."""
    gap = round((anchor['heldout_accuracy'] - pick.heldout_accuracy) * 100, 1)
    fit = f"The shipped model fits its training windows to {pick.train_accuracy * 100:.0f} %"
    if gap > 0:
        return (f'{fit} and is {gap:g} points below the linear anchor on the held-out seed: '
                f'on this synthetic sensor the hybrids do not yet reach the anchor '
                f'({goal_ref}).')
    return (f"{fit} and {'matches' if gap == 0 else 'beats'} the linear anchor on the "
            f"held-out seed ({pick.heldout_accuracy * 100:.1f} vs "
            f"{anchor['heldout_accuracy'] * 100:.1f} %; {goal_ref} asks for at least the "
            'anchor).')


def _objects_meta(info: dict[str, Any], ck: Checkpoint, path: Path,
                  pick: ObjectsCandidate) -> dict[str, Any]:
    d = info['data']
    return {
        **checkpoint_meta('objects', ck, path),
        'data': {'generator': d['generator'], 'train_seed': d['train_seed'],
                 'test_seed': d['test_seed'], 'train_samples': d['train_windows'],
                 'val_samples': d['val_windows'], 'test_samples': d['test_windows']},
        'training': {'epochs': pick.epochs, 'best_val_epoch': pick.best_val_epoch,
                     'recipe': pick.recipe, 'seed': 0, 'selected_on': 'validation',
                     'wall_time_s': pick.train_wall_s, 'threads': info['threads']},
        'heldout_synthetic_accuracy': round(pick.heldout_accuracy, 4),
        'anchor_heldout_accuracy': round(info['anchor']['heldout_accuracy'], 4),
        'size_bytes': path.stat().st_size,
    }


def _objects_table(rows: Sequence[ObjectsCandidate], pick: str,
                   an: dict[str, Any]) -> list[str]:
    """One row per candidate (shipped and kept ones marked), then the anchor's."""
    out = ['| model | params | train | validation (picks) | held-out | live step p50 / p99 |',
           '|---|---|---|---|---|---|']
    for r in rows:
        mark = ' **(shipped)**' if r.model == pick else ''
        mark += ' †' if r.kept_from else ''
        out.append(f"| `{r.model}`{mark} | {r.parameters} | "
                   f"{r.train_accuracy * 100:.1f} % | {r.val_accuracy * 100:.1f} % "
                   f"(epoch {r.best_val_epoch} of {r.epochs}) | "
                   f"{r.heldout_accuracy * 100:.1f} % | {r.step_ms[0]:.3f} / "
                   f"{r.step_ms[1]:.3f} ms |")
    out.append(f"| `anchor` (linear; {an['chosen']}) | - | {an['train_accuracy'] * 100:.1f} % "
               f"| {an['val_accuracy'] * 100:.1f} % | {an['heldout_accuracy'] * 100:.1f} % "
               f"| - |")
    return out


def objects_card(info: dict[str, Any], ck: Checkpoint, path: Path, *, goal_ref: str) -> str:
    """The card of the objects model picked on validation.

    Args:
        info: the run's record (``objects_summary.json``): ``rows`` (name ->
            :meth:`ObjectsCandidate.record`), ``anchor``, ``pick``, ``max_step_ms``,
            ``data``, ``threads``, ``load_average``.
        ck, path: the shipped checkpoint and its file.
        goal_ref: where the goal against the anchor is stated.
    """
    rows = [ObjectsCandidate.from_record(r) for r in info['rows'].values()]
    d, pick = info['data'], next(r for r in rows if r.model == info['pick'])
    when = {r.kept_from for r in rows if r.kept_from}
    text = [*_front(_objects_meta(info, ck, path, pick)),
            f'# Default objects model: `{path.name}`', '',
            '- **Task**: grasped-object recognition on the synthetic NeuTouch-like sensor '
            f'{_sensor(ck)}.', *_model_lines(ck), _binning_line(ck, window=True),
            f"- **How it was picked**: every candidate trained on {d['train_windows']} "
            f"windows of sample seed {d['train_seed']}; a stratified validation split of "
            f"{d['val_windows']} windows carved from the same seed picks each candidate's "
            f"epoch and then the shipped model (best validation accuracy among those whose "
            f"live per-bin step costs under {info['max_step_ms']:g} ms at p50). The "
            f"held-out seed {d['test_seed']} ({d['test_windows']} windows) was evaluated "
            f"once, after the pick. The linear anchor (`lsn_ros.anchor`, its chunks / log "
            f"/ C picked on the same validation split) is shown beside them.", '',
            *_objects_table(rows, info['pick'], info['anchor']), '',
            *([f"† trained in another run of this script on the same data and splits "
               f"({', '.join(sorted(when))}), merged into this table (`--objects-merge`).", '']
              if when else []),
            versus_anchor(pick, info['anchor'], goal_ref), '',
            f"Machine: {info['threads']} torch thread(s), load average "
            f"{info['load_average']} at the end of the run that wrote this card, which "
            'measured every live step cost above in one process (a shared machine: step '
            'costs are indicative; `lsn-ros bench live` measures the node).', '',
            NOT_REAL,
            '- Regenerate: `python scripts/train_default_models.py --tasks objects`.', '']
    return '\n'.join(text)


# --------------------------------------------------------------------------- slip
def _slip_meta(info: dict[str, Any], ck: Checkpoint, path: Path,
               pick: SlipCandidate) -> dict[str, Any]:
    return {
        **checkpoint_meta('slip', ck, path), 'parameters': pick.parameters,
        'data': info['data'],
        'training': {'epochs': pick.epochs, 'best_val_epoch': pick.best_val_epoch,
                     'recipe': pick.recipe, 'seed': 0, 'val_frac': info['val_frac'],
                     'wall_time_s': pick.train_wall_s, 'threads': info['threads']},
        'validation_accuracy': round(pick.val_accuracy, 4),
        'heldout_synthetic_accuracy': round(pick.heldout['accuracy'], 4),
        'heldout': pick.heldout,
        'cost_ms_p50_p99': pick.cost_ms,
        'size_bytes': path.stat().st_size,
    }


def _slip_table(rows: Sequence[SlipCandidate], pick: str, bl: dict[str, Any]) -> list[str]:
    """One row per model (shipped / candidate / reference), then the baseline's."""
    table = ['| model | role | val acc | held-out acc | slip recall | stable windows '
             'called slip | bin ms p50/p99 | decision ms p50/p99 | epochs (best val) |',
             '|---|---|---|---|---|---|---|---|---|']
    for r in rows:
        h = r.heldout
        role = ('**shipped**' if r.model == pick else
                'candidate' if r.candidate else 'reference')
        c = r.cost_ms
        table.append(f"| `{r.model}` | {role} | {_pct(r.val_accuracy)} | "
                     f"{_window_cells(h)} | {c['bin'][0]:.3f}/"
                     f"{c['bin'][1]:.3f} | {c['decision'][0]:.3f}/{c['decision'][1]:.3f} | "
                     f"{r.epochs} ({r.best_val_epoch}) |")
    table.append(f"| {_baseline_name(bl)} | baseline | {_pct(bl['val_accuracy'])} | "
                 f"{_window_cells(bl['heldout'])} | - | - | - |")
    return table


def _slip_why(info: dict[str, Any], rows: Sequence[SlipCandidate],
              pick: SlipCandidate) -> str:
    """Why the shipped model: the rule, the candidates too slow to be live, references
    as good, candidates that learned only the majority class."""
    why = (f"`{info['pick']}` has the best validation accuracy among the candidates whose "
           f"live decision costs under {info['max_decision_ms']:g} ms at p50 in process "
           '(ties to the cheaper one).')
    slow = [r.model for r in rows if r.candidate and
            r.cost_ms['decision'][0] >= info['max_decision_ms']]
    if slow:
        why += (' Not live at 1 ms bins: ' + ', '.join(f'`{m}`' for m in slow) +
                ' (its per-bin update alone costs more than a bin on this CPU, two '
                'streamers per bin).')
    refs = [r for r in rows if not r.candidate and r.val_accuracy >= pick.val_accuracy]
    if refs:
        why += (' ' + ', '.join(f"`{r.model}`" for r in refs) + ' (reference: the time '
                'branch alone) scores as well on these windows; the shipped model is a '
                'hybrid because the package runs location neurons for slip too, and its '
                'decision stays within the live budget.')
    for r in rows:
        if r.candidate and r.val_accuracy <= 0.76:
            why += (f" `{r.model}` learned only the majority class in its {r.epochs} "
                    'epochs (what the time allowed here; its own default is 50).')
    return why


def _slip_cost_line(info: dict[str, Any], pick: SlipCandidate) -> str:
    load, when = info['load_average'][0], 'at the end of training'
    if info.get('cost_load_average'):
        load, when = info['cost_load_average'][0], 'when measured again for this card'
    c = pick.cost_ms
    return (f"- **Cost** (this CPU, 1 torch thread, wall clock, shared 2-core machine, load "
            f"average {load:g} {when}): per bin "
            f"{c['bin'][0]:.3f} / {c['bin'][1]:.3f} ms p50 / p99 "
            f"per streamer; per decision (both streamers fed + the running output) "
            f"{c['decision'][0]:.3f} / {c['decision'][1]:.3f} "
            f"ms; SlipEngine packet → decision {c['engine'][0]:.3f} / "
            f"{c['engine'][1]:.3f} ms (`lsn-ros bench models --slip-only`).")


def slip_card(info: dict[str, Any], ck: Checkpoint, path: Path) -> str:
    """The card of the slip model picked among window-level candidates.

    ``info``: the run's record (``slip_summary.json``): ``rows`` (name ->
    :meth:`SlipCandidate.record`), ``baseline``, ``pick``, ``max_decision_ms``, ``data``,
    ``val_frac``, ``threads``, ``load_average`` (``cost_load_average`` when the shipped
    model's cost was measured again).
    """
    rows = [SlipCandidate.from_record(r) for r in info['rows'].values()]
    pick, d = next(r for r in rows if r.model == info['pick']), info['data']
    kinds = pick.heldout.get('accuracy_by_kind', {})
    kb = info['baseline']['heldout'].get('accuracy_by_kind', {})
    by_kind = ', '.join(f'{k} {v * 100:.0f} % (logreg {kb.get(k, 0) * 100:.0f} %)'
                        for k, v in kinds.items())
    text = [*_front(_slip_meta(info, ck, path, pick)),
            f'# Default slip model: `{path.name}`', '',
            f'- **Task**: slip detection on the synthetic NeuTouch-like sensor {_sensor(ck)}: '
            'is the object slipping in this 150 ms window?', *_model_lines(ck),
            f"- **Trained on**: synthetic slip episodes (`lsn_ros.data.synth`, "
            f"docs/synthetic_sensor.md): slip kinds {', '.join(d['kinds']['slip'])}; "
            f"stable kinds at the same event rate {', '.join(d['kinds']['stable'])}; "
            f"speeds {', '.join(d['kinds']['speeds'])}; grasps "
            f"{', '.join(d['kinds']['grasps'])}. Each episode gives a `stable` hold window "
            'from its start and a window from its event time (slip onset or '
            f"disturbance): {d['train_windows']} training + {d['val_windows']} validation "
            f"windows (sample seed {d['train_seed']}, {d['train_episodes_per_class']} "
            f"episodes per class), {d['test_windows']} held-out windows (seed "
            f"{d['test_seed']}).", _binning_line(ck, window=False),
            f'- **Why this model**: {_slip_why(info, rows, pick)}',
            _slip_cost_line(info, pick), '', '## Validation and held-out windows', '',
            *_slip_table(rows, info['pick'], info['baseline']), '',
            f'Held-out accuracy by window kind: {by_kind}.', '',
            'Window-level numbers; onset → alarm latency and false alarms per stable '
            'window through the live node are `lsn-ros eval` / the demo\'s job.', '',
            NOT_REAL,
            '- Made by: `python scripts/train_default_models.py --tasks slip '
            '--slip-windows episode --keep DIR` '
            f"(CPU, {info['threads']} torch thread; the other rows' costs were measured "
            'during training), then `--card-from DIR/slip_summary.json` (the shipped '
            "model's cost, measured again).", '']
    return '\n'.join(text)


# --------------------------------------------------------------------------- slip (stream)
def stream_row(name: str, r: dict[str, Any]) -> str:
    """One table row of a stream result (:func:`lsn_ros.candidates.stream_eval`):
    policy, recall, false alarms (count, per 100 stable windows, per minute), latency."""
    lat, p = r['latency_ms'], r['policy']
    fa = r['false_alarms_per_stable_window']
    fpm = r['false_alarms_per_minute']
    lat_s = '-' if lat['p50'] is None else f"{lat['p50']:.0f} / {lat['p99']:.0f}"
    return (f"| {name} | {p['stride']} / {p['on_threshold']:g} / {p['off_threshold']:g} / "
            f"{p['debounce']} | {_pct(r['recall'])} ({r['detected']}/{r['n_slip']}) | "
            f"{r['false_alarms']} / {r['stable_windows']} | "
            f"{'-' if fa is None else f'{100 * fa:.1f}'} | "
            f"{'-' if fpm is None else f'{fpm:.2f}'} | {lat_s} |")


#: the head of every stream table
STREAM_HEAD = ('| model | stride / on / off / debounce | slip recall | false alarms / stable '
               'windows | per 100 stable windows | per min | onset → alarm ms p50 / p99 |',
               '|---|---|---|---|---|---|---|')


def window_table(info: dict[str, Any], names: Sequence[str]) -> list[str]:
    """Window accuracy of each model in ``names`` (validation onset windows, held-out
    episode windows), then the logistic-regression baseline's."""
    wt = ['| model | onset windows, validation | episode windows, held-out | held-out slip '
          'recall | held-out stable windows called slip |', '|---|---|---|---|---|']
    for n in names:
        v = info['windows'][n]
        wt.append(f"| {n} | {_pct(v['val_onset_windows']['accuracy'])} | "
                  f"{_window_cells(v['heldout_episode_windows'])} |")
    bl = info['baseline']
    wt.append(f"| {_baseline_name(bl)}, trained on the onset windows | "
              f"{_pct(bl['val_accuracy'])} | {_window_cells(bl['heldout'])} |")
    return wt


def _stream_tables(info: dict[str, Any], names: Sequence[str],
                   tag: Callable[[str], str]) -> tuple[list[str], list[str], list[str]]:
    """(validation, held-out, per-kind) stream table rows of ``names``, labelled by
    ``tag(name)``: on validation the node defaults and, when another policy is best,
    that one; held out the picked policy (where evaluated) and the defaults; per kind
    the pick's held-out result at its policy."""
    val, ho = [*STREAM_HEAD], [*STREAM_HEAD]
    for n in names:
        rs = info['validation'][n]
        val.append(stream_row(f'{tag(n)}, node defaults', rs[0]))
        best = min(rs, key=policy_key)
        if best['policy'] != rs[0]['policy']:
            val.append(stream_row(f'{tag(n)}, best on validation', best))
    for n in names:
        hs = info['heldout'][n]
        if 'picked' in hs:
            ho.append(stream_row(f'{tag(n)}, picked parameters', hs['picked']))
        ho.append(stream_row(f'{tag(n)}, node defaults', hs['default']))
    held = _held(info)
    kinds = [STREAM_HEAD[0].replace('| model |', '| kind |', 1), STREAM_HEAD[1],
             *[stream_row(k or '?', {**v, 'policy': held['policy']})
               for k, v in held['per_kind'].items()]]
    return val, ho, kinds


def _held(info: dict[str, Any]) -> dict[str, Any]:
    """The pick's held-out result: at its picked policy, else at the node defaults."""
    h = info['heldout'][info['pick']]
    return h.get('picked', h['default'])


def _names(info: dict[str, Any]) -> list[str]:
    """The pick, then the other validated models in order."""
    return [info['pick'], *[n for n in info['validation'] if n != info['pick']]]


def _stream_meta(info: dict[str, Any], ck: Checkpoint, path: Path) -> dict[str, Any]:
    from .data import synth
    pick, sp = info['pick'], info['spec']
    hw = info['windows'][pick]['heldout_episode_windows']
    kinds = {'slip': list(synth.SLIP_KINDS), 'stable': list(synth.STABLE_KINDS),
             'speeds': list(synth.SPEEDS), 'grasps': list(synth.GRASPS)}
    return {
        **checkpoint_meta('slip', ck, path),
        'data': {'generator': 'lsn_ros.data.synth (slip)', 'train_seed': sp['train_seed'],
                 'test_seed': sp['test_seed'], **info['data'], 'windows': sp['windows'],
                 'kinds': kinds},
        'training': {'epochs': info['epochs'], 'recipe': sp['recipe'], 'seed': sp['seed'],
                     'wall_time_s': info['train_wall_s'], 'threads': info['threads']},
        'slip_detector_parameters': info['policy'],
        'validation_stream': min(info['validation'][pick], key=policy_key),
        'heldout_stream': _held(info),
        'heldout_synthetic_accuracy': round(hw['accuracy'], 4),
        'heldout': hw,
        'cost_ms_p50_p99': info['cost_ms'],
        'size_bytes': path.stat().st_size,
    }


def _stream_verdict(info: dict[str, Any]) -> str:
    held, g = _held(info), info['goal']
    lat = held['latency_ms']
    return ('**met**' if meets(held) else '**missed**') + (
        f" on the held-out seed: recall {_pct(held['recall'])}, "
        f"{100 * (held['false_alarms_per_stable_window'] or 0):.1f} false alarms per 100 "
        f"stable windows, onset → alarm p50 {_ms(lat['p50'])}, p99 {_ms(lat['p99'])} "
        f"(goal: recall ≥ {100 * g['recall']:g} %, ≤ "
        f"{100 * g['false_alarms_per_stable_window']:g} per 100 stable windows, p50 ≤ "
        f"{g['p50']:g} ms, p99 ≤ {g['p99']:g} ms)")


def _stream_trained_on(info: dict[str, Any], ck: Checkpoint) -> str:
    from .data import synth
    sp, d = info['spec'], info['data']
    w = sp['windows']
    return (f"- **Trained on** windows as the streaming engine sees them at a decision "
            f"(`lsn_ros.data.dataset.onset_windows`): a streamer of age a (uniform in "
            f"[{ck.model.n_steps // 2}, {ck.model.n_steps}] bins) has seen the last a bins, "
            f"the rest of its window is empty, so a training window is those a bins "
            f"zero-padded. Per episode {w['n_before']} windows ending before the event "
            f"(`stable`) and {w['n_after']} ending d bins after it (half with d < "
            f"{w['d_early']}, half up to the episode's end): `slip` in slip episodes "
            f"(d ≥ {w['d_min']}: the first {w['d_min']} ms after an onset get no window), "
            f"`stable` after a same-rate disturbance. Synthetic episodes (`lsn_ros.data."
            f"synth`, docs/synthetic_sensor.md): slip {', '.join(synth.SLIP_KINDS)}; stable "
            f"{', '.join(synth.STABLE_KINDS)}; speeds {', '.join(synth.SPEEDS)}; grasps "
            f"{', '.join(synth.GRASPS)}. Seed {sp['train_seed']}, "
            f"{d['train_per_class']} episodes per class: {d['train_episodes']} episodes "
            f"({d['train_windows']} windows) train, {d['val_episodes']} (stratified, "
            f"{d['val_windows']} windows) validation; held out: seed {sp['test_seed']}, "
            f"{d['test_episodes']} episodes.")


def _policy_line(info: dict[str, Any]) -> str:
    pol = info['policy']
    pol_s = (f"stride {pol['stride']}, on_threshold {pol['on_threshold']:g}, off_threshold "
             f"{pol['off_threshold']:g}, debounce {pol['debounce']}")
    return (f"- **slip_detector parameters** picked on validation ({info['n_policies']} "
            f"tried; goals met first, then fewest missed slips + false alarms, then latency "
            f"p99): {pol_s}.")


def _stream_cost_line(info: dict[str, Any]) -> str:
    c = info['cost_ms']
    return (f"- **Cost** (this CPU, 1 torch thread, wall clock, shared 2-core machine, load "
            f"average {info['load_average'][0]:g} at the end of the run): per bin "
            f"{c['bin'][0]:.3f} / {c['bin'][1]:.3f} ms p50 / p99 per streamer; per decision "
            f"(both streamers fed + the running output) {c['decision'][0]:.3f} / "
            f"{c['decision'][1]:.3f} ms; SlipEngine packet → decision {c['engine'][0]:.3f} / "
            f"{c['engine'][1]:.3f} ms (`lsn-ros bench models --slip-only`). Same model "
            'size as before: the cost per decision does not depend on the training.')


def slip_stream_card(info: dict[str, Any], ck: Checkpoint, path: Path, *, goal_ref: str) -> str:
    """The card of the streaming-matched slip model, picked on the validation stream.

    Args:
        info: the run's record (``slip_stream_summary.json``): ``pick``, ``policy``,
            ``validation`` / ``heldout`` (name -> stream results), ``windows``,
            ``baseline``, ``cost_ms``, ``spec``, ``n_policies``, ``goal``, ``data``,
            ``epochs``, ``train_wall_s``, ``threads``, ``load_average``.
        goal_ref: where the streaming goal is stated.
    """
    pick, sp, d = info['pick'], info['spec'], info['data']
    val, ho, kinds = _stream_tables(info, _names(info),
                                    lambda n: f'**{n}** (shipped)' if n == pick else n)
    text = [*_front(_stream_meta(info, ck, path)),
            f'# Default slip model: `{path.name}`', '',
            '- **Task**: streaming slip detection on the synthetic NeuTouch-like sensor '
            f'{_sensor(ck)}: '
            'the slip_detector decides every `stride` bins on its staggered streamers '
            f'(windows of {ck.model.n_steps} bins); judged by the alarm from the TRUE onset.',
            *_model_lines(ck), _stream_trained_on(info, ck), _binning_line(ck, window=False),
            _policy_line(info), f"- **Goal** ({goal_ref}) {_stream_verdict(info)}.",
            _stream_cost_line(info), '',
            '## Validation stream (picks the model and the parameters)', '',
            f"{d['val_episodes']} episodes of the training seed replayed through the "
            'SlipEngine (`lsn_ros.evaluate.evaluate_slip_stream`, as `lsn-ros eval`):', '',
            *val, '',
            f"## Held-out stream (seed {sp['test_seed']}, evaluated once, at the end)", '',
            *ho, '', 'Per kind (shipped model, picked parameters):', '', *kinds, '',
            '## Window accuracy', '', *window_table(info, _names(info)), '',
            NOT_REAL,
            '- Made by: `python scripts/train_default_models.py --tasks slip '
            '--slip-windows stream --keep DIR` '
            f"(CPU, {info['threads']} torch thread, {info['train_wall_s']:.0f} s of "
            'training on the shared machine); the previous shipped model is compared on '
            'the same validation stream and kept if it is better.', '']
    return '\n'.join(text)


def stream_title(goal_ref: str) -> str:
    """The heading :func:`stream_section` starts with (a card is cut there before the
    section is appended again)."""
    return f'## Streaming evaluation from the true onset ({goal_ref})'


def stream_section(info: dict[str, Any], *, goal_ref: str) -> str:
    """The validation / held-out stream tables, for the card of a shipped model that was
    kept (better on the validation stream than the model trained in this run);
    ``info`` as :func:`slip_stream_card`."""
    pick, sp, w = info['pick'], info['spec'], info['spec']['windows']
    held = _held(info)
    names = _names(info)
    val, ho, kinds = _stream_tables(info, names, lambda n: n)
    lat = held['latency_ms']
    d = info['data']
    return '\n'.join([
        stream_title(goal_ref), '',
        f"Kept: **{pick}** (this model). Tried: the same `{sp['model']}` trained on "
        f"windows as the streaming engine sees them (`lsn_ros.data.dataset.onset_windows`:"
        f" age W/2..W, zero-padded; {w['n_before']} before the event, {w['n_after']} after "
        f"it, slip from d ≥ {w['d_min']} ms; {sp['train_per_class']} episodes per class of "
        f"seed {sp['train_seed']}, {d['train_windows']} windows, {info['epochs']} epochs); "
        f"not better on the validation stream ({d['val_episodes']} episodes carved from the "
        f"training seed, {info['n_policies']} slip_detector parameter sets tried). Goal "
        f"(recall ≥ 98 %, ≤ 1 false alarm per 100 stable windows, onset → alarm p50 "
        f"≤ 30 ms, p99 ≤ 60 ms) {'met' if meets(held) else '**missed**'} on the held-out "
        f"seed: recall {_pct(held['recall'])}, p50 {_ms(lat['p50'])}, p99 {_ms(lat['p99'])}.", '',
        '### Validation stream', '', *val, '',
        f"### Held-out stream (seed {sp['test_seed']}, once)", '', *ho, '',
        'Per kind (kept model, picked parameters):', '', *kinds, '',
        '### Window accuracy (beside a simple baseline)', '', *window_table(info, names),
        '',
        'Made by `python scripts/train_default_models.py --tasks slip --slip-windows '
        'stream`.', ''])


# --------------------------------------------------------------------------- slip (early)
def _early_ms(v: float | None) -> str:
    return '-' if v is None else f'{v:.0f}'


def _early_row(name: str, r: dict[str, Any]) -> str:
    """One table row of an operating point / stream: recall, false alarms, latency."""
    lat = r['latency_ms']
    fa = r.get('false_alarms_per_stable_window')
    fa100 = r.get('false_alarms_per_100_windows', None if fa is None else 100 * fa)
    return (f"| {name} | {_pct(r['recall'])} ({r['detected']}/{r['n_slip']}) | "
            f"{r['false_alarms']} / {r['stable_windows']} ({fa100 or 0:.2f}) | "
            f"{_early_ms(lat['p50'])} / {_early_ms(lat['p99'])} |")


def early_verdicts(info: dict[str, Any]) -> tuple[list[str], list[str]]:
    """(the goal table's rows, the robustness corners that miss the robust goal)."""
    g, h = info['goal'], info['heldout_nominal']
    lat = h['latency_ms']
    fa100 = 100 * (h['false_alarms_per_stable_window'] or 0)
    rows = [('held-out nominal: recall', _pct(h['recall']), f"≥ {100 * g['recall']:g} %",
             (h['recall'] or 0) >= g['recall']),
            ('held-out nominal: false alarms per 100 stable windows', f"{fa100:.2f}",
             f"≤ {g['false_alarms_per_100_windows']:g}",
             fa100 <= g['false_alarms_per_100_windows']),
            ('held-out nominal: onset → alarm p50 (ms)', _early_ms(lat['p50']),
             f"≤ {g['p50']:g}", lat['p50'] is not None and lat['p50'] <= g['p50']),
            ('held-out nominal: onset → alarm p99 (ms)', _early_ms(lat['p99']),
             f"≤ {g['p99']:g}", lat['p99'] is not None and lat['p99'] <= g['p99'])]
    bad = [r['corner'] for r in info['robustness']
           if (r['recall'] is not None and r['recall'] < g['robust_recall']) or
           (r['false_alarms_per_100_windows'] or 0) > g['robust_false_alarms_per_100_windows']]
    rows.append(('every robustness corner: recall ≥ 97 %, ≤ 2 false alarms per 100',
                 f"{len(info['robustness']) - len(bad)} of {len(info['robustness'])} corners",
                 'all', not bad))
    return ([f'| {a} | {b} | {c} | {"met" if ok else "**missed**"} |'
             for a, b, c, ok in rows], bad)


def _early_meta(info: dict[str, Any], ck: Checkpoint, path: Path,
                win: dict[str, Any]) -> dict[str, Any]:
    r = info['recipe']
    return {'task': 'slip', 'file': path.name, 'model': ck.model.config['name'],
            'model_kwargs': ck.model.config['kwargs'], 'classes': list(ck.classes),
            'binning': {'bin_duration_s': ck.binning.bin_duration_s,
                        'n_bins': ck.model.n_steps},
            'data': {'generator': 'lsn_ros.data.synth (slip, randomised sensor)',
                     'train_seed': r['train_seed'], 'val_seed': r['val_seed'],
                     'test_seed': r['test_seed'], 'per_class': r['per_class'],
                     'train_windows': info['train_windows'],
                     'training_ranges': info['training_ranges']},
            'operating_point': info['pick']['point'], 'decision': r['decision'],
            'heldout_synthetic_accuracy': round(win['accuracy'], 4), 'heldout_windows': win,
            'size_bytes': path.stat().st_size}


def _early_bullets(info: dict[str, Any], ck: Checkpoint, win: dict[str, Any]) -> list[str]:
    r, pick = info['recipe'], info['pick']
    train_ranges = info['training_ranges']['name']
    val_ranges = r.get('val_ranges') or train_ranges
    val_flag = f' --val-ranges {val_ranges}' if val_ranges != train_ranges else ''
    decision = ('window decisions: the model runs on the last window at every decision'
                if r['decision'] == 'window' else
                'stream decisions: two streamers staggered by half a window, the older one '
                'decides from its running output')
    loss = (f"; trained with the loss after every {r['prefix_every']}th prefix from half a "
            'window on' if r.get('prefix_every') else '')
    defaults = "the script's defaults; " if info.get('script_defaults') else ''
    return [
        f"- **Task**: is the grasped object slipping? A `{r['model']}` "
        f"(hidden {r['model_kwargs']['hidden']}, {sum(p.numel() for p in ck.model.parameters())}"
        f" parameters) on the last {r['window']} bins of 1 ms ({decision}{loss}), classes "
        'slip / stable.',
        '- **Trained on synthetic data only** (`lsn_ros.data.synth`, docs/synthetic_sensor.md):'
        f" {info['train_windows']} windows of {r['per_class']} slip and {r['per_class']} stable "
        f"episodes (seed {r['train_seed']}), the sensor randomised per episode over the "
        f"`{info['training_ranges']['name']}` ranges below. Not a model of a real sensor: "
        'train your own on recorded bags (README).',
        '- **Windows**: before the event (stable), after a stable disturbance from its first '
        f"bin (hard negatives), after a slip onset from {r['windows']['d_min']} bins on (slip); "
        f"half of the post-event windows end within {r['windows']['d_early']} bins of it.",
        f"- **Operating point** (recorded in the checkpoint; the slip_detector serves it with "
        f"`operating_point:=checkpoint`, the default): {pick['label']}, picked on validation "
        'streams (episodes carved from the training seed, the sensor randomised over the '
        f"`{val_ranges}` ranges, plus a nominal stream of seed {r['val_seed']}) as the "
        "lowest p99 latency with recall ≥ "
        f"{100 * info['goal']['recall']:g} % and "
        f"≤ {info['goal']['false_alarms_per_100_windows']:g} "
        'false alarm per 100 stable windows.',
        f"- **Windows of the held-out seed**: accuracy {_pct(win['accuracy'])} of {win['n']}, "
        f"slip recall {_pct(win['slip_recall'])}, stable windows called slip "
        f"{_pct(win['stable_called_slip'])} (the alarm is judged on streams below).",
        f"- Made by `python scripts/train_slip_early.py {_early_flags(r, train_ranges)}"
        f"{val_flag}` ({defaults}"
        f"{info['train_wall_s']:.0f} s of training, {info['machine']['threads']} torch "
        f"thread).", '']


def _early_flags(r: dict[str, Any], train_ranges: str) -> str:
    """The ``train_slip_early.py`` flags that make recipe ``r``."""
    flags = [f"--window {r['window']}", f"--hidden {r['model_kwargs']['hidden']}",
             f"--epochs {r['epochs']}", f'--ranges {train_ranges}']
    if r['decision'] != 'window':
        flags.append(f"--decision {r['decision']}")
    if r.get('prefix_every'):
        flags.append(f"--prefix-every {r['prefix_every']}")
    if r.get('init_seed') is not None:
        flags.append(f"--init-seed {r['init_seed']}")
    return ' '.join(flags)


#: the head of the early detector's stream tables (after the first column's name)
_EARLY_HEAD = ('| recall | false alarms / stable windows (per 100) | '
               'onset → alarm ms p50 / p99 |', '|---|---|---|---|')


def _early_tables(info: dict[str, Any]) -> list[str]:
    """The validation front, the held-out nominal stream and the robustness corners."""
    r, pick, h = info['recipe'], info['pick'], info['heldout_nominal']
    goals, bad = early_verdicts(info)
    return [
        '## Goals', '', '| figure | measured | goal | status |', '|---|---|---|---|', *goals, '',
        '## Validation: latency ↔ false-alarm front', '',
        f"{info['n_points']} operating points judged on the validation streams "
        '(`lsn-ros eval --curve` does the same on any bags); the front of the best recall:', '',
        '| operating point ' + _EARLY_HEAD[0], _EARLY_HEAD[1],
        *[_early_row(('**' + x['label'] + '** (picked)') if x['label'] == pick['label']
                     else x['label'], x) for x in info['validation_front']], '',
        f"![curve](../{info['plot']})", '',
        '## Held-out nominal stream (seed 2, once)', '',
        '| stream ' + _EARLY_HEAD[0], _EARLY_HEAD[1], _early_row('all', h),
        *[_early_row(k, v) for k, v in h.get('per_kind', {}).items() if v['n_slip']], '',
        '## Robustness: held-out streams at the corners of the ranges and beyond', '',
        f"{r['robust_per_class']} slip + {r['robust_per_class']} stable episodes of seed "
        f"{r['test_seed']} per sensor; each characteristic at the ends of its training range and "
        'half the range past them, the others nominal (`lsn-ros eval --robustness`).', '',
        '| sensor ' + _EARLY_HEAD[0], _EARLY_HEAD[1],
        *[_early_row(x['corner'], x) for x in info['robustness']], '',
        '**Where it stops working** (recall < 97 % or > 2 false alarms per 100 stable '
        'windows): ' + (', '.join(bad) if bad else 'none of these corners') + '.', '']


def slip_early_card(info: dict[str, Any], ck: Checkpoint, path: Path, win: dict[str, Any]) -> str:
    """The card of the early slip detector: what the model is, its training ranges,
    operating point, validation front, held-out and robustness numbers, and where it
    stops working.

    Args:
        info: the run's record (``docs/results/slip_early.json``): ``recipe``, ``goal``,
            ``pick``, ``validation_front``, ``n_points``, ``heldout_nominal``,
            ``robustness``, ``training_ranges``, ``train_windows``, ``train_wall_s``,
            ``machine``, ``plot``.
        win: the window accuracy on the held-out seed: ``accuracy``, ``n``,
            ``slip_recall``, ``stable_called_slip``.
    """
    rng = {k: v for k, v in info['training_ranges'].items() if k != 'name'}
    lines = [
        *_front(_early_meta(info, ck, path, win)),
        '# Default slip model: `slip.pt`', '', *_early_bullets(info, ck, win),
        '## Training ranges (per episode, uniform)', '',
        '| characteristic | range |', '|---|---|',
        *[f'| {k} | {lo:g} – {hi:g} |' for k, (lo, hi) in rng.items()], '',
        *_early_tables(info)]
    return '\n'.join(lines)
