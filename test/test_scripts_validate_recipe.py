"""``scripts/validate_recipe.py``: ``--select val``: model selection on an inner validation
carve of the fitting part, judged once on the outer validation part (which decides nothing)."""
from __future__ import annotations

import json

import pytest
import torch

from helpers.scripts import load_script
from helpers.train_tiny_model import make_tensor_set, write_tsg


@pytest.fixture(scope='module')
def script():
    return load_script('validate_recipe')


def test_select_val_keeps_the_inner_pick_and_scores_it_on_the_outer_part(script, tmp_path):
    ds = make_tensor_set(n_per_class=25, n_classes=3, seed=4)
    g = torch.Generator().manual_seed(0)
    flip = torch.rand(len(ds), generator=g) < 0.35      # label noise: curves that move
    ds.y[flip] = torch.randint(0, 3, (int(flip.sum()),), generator=g)
    folder = write_tsg(tmp_path / 'tsg', ds)
    out = tmp_path / 'rec.json'
    assert script.main(['--tactilesgnet', str(folder), '--dataset', 'tiny', '--model',
                        'test_tiny', '--tag', 'selectval', '--select', 'val', '--epochs', '12',
                        '--lr', '0.3', '--inner-val-frac', '0.2', '--json', str(out)]) == 0
    r = json.loads(out.read_text())
    # round 0's training part (60 of 75) = inner fit + inner validation + outer validation
    assert r['n_fit'] + r['n_inner_val'] + r['n_val'] == 60 and r['n_inner_val'] >= 3
    inner = r['inner_val_curve']
    best = max(inner)
    assert r['selected_epoch'] == max(i + 1 for i, v in enumerate(inner) if v == best)
    assert r['selected_epoch'] < r['epochs'], 'the test needs a pick before the last epoch'
    # the judged number is the selected weights' outer accuracy, not the last epoch's
    assert r['val_acc_final'] == r['val_acc_last5_mean'] == pytest.approx(
        r['val_curve'][r['selected_epoch'] - 1])
    assert r['select'] == 'val' and r['kind'] == 'validation-only'


def test_select_val_and_an_ensemble_are_refused_together(script, tmp_path):
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    with pytest.raises(SystemExit) as e:
        script.main(['--tactilesgnet', str(folder), '--dataset', 'tiny', '--model',
                     'test_tiny', '--tag', 'x', '--select', 'val', '--ensemble-seeds', '0',
                     '1', '--json', str(tmp_path / 'r.json')])
    assert e.value.code == 2
