"""``lsn_ros.validation``: a validation-only run returns the record's fields, its final,
best and last-5 numbers read off the validation curve it logged; an ensemble's curve is
that of the mean of its members' scores."""
from __future__ import annotations

import pytest
import torch

from lsn_ros.datasets import build_for, carve_validation
from lsn_ros.validation import ensemble_on_validation, fit_on_validation
from helpers.train_tiny_model import make_tensor_set

RECIPE = {'epochs': 7, 'lr': 0.3}


def _parts():
    ds = make_tensor_set(n_per_class=20, n_classes=3, seed=2)
    g = torch.Generator().manual_seed(1)
    flip = torch.rand(len(ds), generator=g) < 0.3          # label noise: curves that move
    ds.y[flip] = torch.randint(0, 3, (int(flip.sum()),), generator=g)
    a, b = carve_validation(ds.labels, 0.25, 0)
    return ds, ds.subset(a), ds.subset(b)


def test_fit_on_validation_reads_its_numbers_off_the_curve():
    torch.set_num_threads(1)
    ds, fit_set, val_set = _parts()
    seen = []
    rec = fit_on_validation(build_for('test_tiny', ds, None, 0), fit_set, val_set, RECIPE, 0,
                            'tiny', on_epoch_end=lambda h: seen.append(len(h.epochs)))
    val = rec['val_curve']
    assert seen == list(range(1, 8)) and rec['epochs'] == 7 and len(val) == 7
    assert rec['val_acc_final'] == val[-1] and rec['val_acc_best'] == max(val)
    assert val[rec['val_acc_best_epoch'] - 1] == max(val)
    assert rec['val_acc_last5_mean'] == pytest.approx(sum(val[-5:]) / 5)
    assert (rec['n_fit'], rec['n_val']) == (len(fit_set), len(val_set))
    assert {'recipe', 'train_curve', 'loss_curve', 'n_parameters', 'wall_time_s', 'machine',
            'versions'} <= set(rec)


def test_ensemble_record_keeps_each_member():
    torch.set_num_threads(1)
    ds, fit_set, val_set = _parts()
    one = fit_on_validation(build_for('test_tiny', ds, None, 3), fit_set, val_set, RECIPE, 3,
                            'one')
    rec = ensemble_on_validation(lambda s: build_for('test_tiny', ds, None, s), fit_set,
                                 val_set, RECIPE, [3, 4], 'ens')
    assert [m['seed'] for m in rec['members']] == [3, 4]
    assert rec['members'][0]['val_curve'] == one['val_curve'], 'a member is its own run'
    assert rec['n_parameters'] == 2 * one['n_parameters']
    assert rec['val_acc_final'] == rec['val_curve'][-1] and len(rec['val_curve']) == 7
