"""``scripts/train_default_models.py``: ``--tasks objects``: candidate sets trained in parallel
runs and merged by a run that trains none give one table and ship the validation pick
(its kept checkpoint), and summaries of other data are refused."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from helpers.scripts import load_script

FAST = 'hybrid_srm_fc, fast'
FAST_DROP = 'hybrid_srm_fc, fast + dropout 0.2'


@pytest.fixture(autouse=True)
def one_anchor_config(monkeypatch):
    # the anchor's 32-point grid to convergence dominates a run on 40 windows; one point
    # keeps what is tested (the anchor row, the same on every run) at a fraction of it
    from lsn_ros import anchor
    monkeypatch.setattr(anchor, 'DEFAULT_GRID', {'n_chunks': (5,), 'C': (1.0,),
                                                 'log': (True,)})


@pytest.fixture(scope='module')
def script():
    return load_script('train_default_models')


def _run(script, tmp: Path, tag: str, models, merge=None, per_class: int = 4) -> dict:
    out, keep = tmp / f'out_{tag}', tmp / f'keep_{tag}'
    out.mkdir()
    return script.train_objects_select(out, tmp / f'work_{tag}', epochs=1,
                                       per_class=per_class, models=models,
                                       progress=False, keep_dir=keep, merge=merge)


def test_parallel_candidate_runs_merge_into_one_pick(script, tmp_path):
    torch.set_num_threads(1)
    a = _run(script, tmp_path, 'a', [FAST])
    b = _run(script, tmp_path, 'b', [FAST_DROP])
    assert list(a['rows']) == [FAST] and list(b['rows']) == [FAST_DROP]
    summaries = [tmp_path / f'keep_{t}' / 'objects_summary.json' for t in 'ab']
    merged = _run(script, tmp_path, 'm', [], merge=summaries)
    rows = merged['rows']
    assert set(rows) == {FAST, FAST_DROP}
    assert all(r.get('kept_from') for r in rows.values())
    # the rule of one run: best validation accuracy, ties to the cheaper live step
    want = max(rows.values(), key=lambda r: (r['val_accuracy'], -r['step_ms'][0]))
    assert merged['pick'] == want['model']
    shipped = torch.load(tmp_path / 'out_m' / 'objects.pt', weights_only=True)
    kept = torch.load(want['path'], weights_only=True)
    for k, v in kept['state_dict'].items():
        assert torch.equal(shipped['state_dict'][k], v), k
    card = (tmp_path / 'out_m' / 'objects.md').read_text()
    assert f'`{FAST}`' in card and f'`{FAST_DROP}`' in card and '†' in card
    assert merged['anchor']['heldout_accuracy'] == a['anchor']['heldout_accuracy']


def test_merge_refuses_other_data_and_an_empty_pick(script, tmp_path):
    _run(script, tmp_path, 'a', [FAST])
    summary = tmp_path / 'keep_a' / 'objects_summary.json'
    with pytest.raises(SystemExit, match='trained on other data'):
        _run(script, tmp_path, 'x', [], merge=[summary], per_class=6)
    with pytest.raises(SystemExit, match='no objects candidate'):
        _run(script, tmp_path, 'y', [])
    info = json.loads(summary.read_text())
    assert Path(info['rows'][FAST]['path']).is_file()


def test_the_slip_task_makes_the_shipped_early_detector(script, tmp_path, monkeypatch):
    """``--tasks slip`` (and the default of both tasks) runs the shipped early detector's
    pipeline with its recipe, the epochs and episodes flags overriding the recipe's, as
    ``scripts/train_slip_early.py`` would (the run itself is that script's; here only
    what is passed to it is recorded)."""
    from lsn_ros import slip_early
    calls = []
    monkeypatch.setattr(slip_early, 'run',
                        lambda out, work, r, keep, **kw: calls.append((out, r, keep, kw)))
    assert script.main(['--tasks', 'slip', '--out', str(tmp_path / 'm'), '--epochs-slip', '3',
                        '--slip-per-class', '7', '--keep', str(tmp_path / 'k')]) == 0
    (out, r, keep, kw), = calls
    assert out == tmp_path / 'm' and keep == tmp_path / 'k'
    assert r == {**slip_early.RECIPE, 'epochs': 3, 'per_class': 7}
    assert kw == {'root': script.ROOT}
    assert script.main(['--tasks', 'slip', '--out', str(tmp_path / 'm2')]) == 0
    assert calls[1][1] == slip_early.RECIPE and calls[1][2] is None
