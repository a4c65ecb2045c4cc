"""``scripts/paired_validation.py``: per-round validation accuracies of ``crossval --select
val`` records paired with the baseline setting and the anchor on the same carve."""
from __future__ import annotations

import json

import pytest

from helpers.scripts import load_script


@pytest.fixture(scope='module')
def script():
    return load_script('paired_validation')


SPLIT = {'dataset': 'tiny', 'n_samples': 90, 'n_classes': 3, 'class_subset': None,
         'train_per_class': None, 'splits': 5, 'test_frac': 0.2, 'seed': 0}


def _model(curves, **kw):
    return {**SPLIT, 'model': 'm', 'select': 'val', 'val_frac': 0.2, 'epochs': len(curves[0]),
            'recipe': {'precision': 'fp32'}, 'model_kwargs': {},
            'rounds': [{'round': r, 'n_val': 10} for r in range(len(curves))],
            'histories': [[{'val_acc': v, 'test_acc': 0.0} for v in c] for c in curves], **kw}


def _anchor(vals):
    return {**SPLIT, 'model': 'anchor', 'select': 'val', 'val_frac': 0.2,
            'rounds': [{'round': r, 'anchor': {'n_val': 10, 'val_accuracy': v,
                                               'chosen': {'n_chunks': 5}}}
                       for r, v in enumerate(vals)]}


def test_pairs_final_and_last5_with_the_baseline_and_the_anchor(script, tmp_path):
    base = _model([[0.5] * 5 + [0.8], [0.6] * 6, [0.7] * 6])
    lever = _model([[0.9] * 6, [0.6] * 6, [0.5] * 5 + [0.8]], merge_bins=5,
                   recipe={'precision': 'fp32', 'step_loss': 'steps', 'dropout': 0.0,
                           'mixup': 1.0, 'spike_drop': 0.0})
    anchor = _anchor([0.8, 0.7, 0.6, 0.9])  # an extra anchor round is unused
    s = script.summarise([('base', base), ('lever', lever)], [('anc', anchor)])
    b, lv = s['settings']
    assert lv['merge_bins'] == 5 and b['merge_bins'] == 1
    # training options at their defaults are not named; the others label the row
    assert lv['train_options'] == {'step_loss': 'steps', 'mixup': 1.0}
    assert b['train_options'] == {}
    assert '| merge_bins=5, step_loss=steps, mixup=1.0 |' in script.markdown(s)[3]
    assert lv['final_vs_baseline']['diffs'] == pytest.approx([10.0, 0.0, 10.0])
    assert lv['final_vs_anchor']['diffs'] == pytest.approx([10.0, -10.0, 20.0])
    assert b['last5_vs_anchor']['diffs'] == pytest.approx([-24.0, -10.0, 10.0])
    assert lv['last5_vs_baseline']['diffs'] == pytest.approx([34.0, 0.0, -14.0])
    p = lv['final_vs_baseline']
    assert p['mean'] == pytest.approx(20 / 3) and p['t_low'] < p['mean'] < p['t_high']
    assert (p['wins'], p['ties'], p['losses']) == (2, 1, 0)
    out = tmp_path / 's.json'
    files = []
    for name, rec in (('b.json', base), ('l.json', lever), ('a.json', anchor)):
        files.append(tmp_path / name)
        files[-1].write_text(json.dumps(rec))
    assert script.main([str(files[0]), str(files[1]), '--anchor', str(files[2]),
                        '--json', str(out)]) == 0
    assert json.loads(out.read_text())['settings'][1]['file'] == 'l.json'


def test_refuses_rounds_that_do_not_pair(script):
    base = _model([[0.5] * 6])
    with pytest.raises(ValueError, match='same validation carve'):
        script.summarise([('b', base)], [('a', {**_anchor([0.5]), 'seed': 1})])
    with pytest.raises(ValueError, match='same validation carve'):
        script.summarise([('b', base)], [('a', {**_anchor([0.5]), 'val_frac': 0.1})])
    with pytest.raises(ValueError, match='not a crossval --select val'):
        script.summarise([('b', {**base, 'select': 'final'})], [('a', _anchor([0.5]))])


def test_one_swa_record_gives_its_live_average_and_snapshot_settings(script, tmp_path):
    def rows(live, avg, snap):
        return [{'val_acc': a, 'val_acc_live': b, 'val_acc_snapshots': c, 'test_acc': 0.0}
                for a, b, c in zip(avg, live, snap)]
    rec = _model([[0.5] * 6] * 2, recipe={'precision': 'fp32', 'swa': 5})
    rec['histories'] = [[{'val_acc': 0.5}] + rows([0.6] * 5, [0.7] * 5, [0.8] * 5),
                        [{'val_acc': 0.5}] + rows([0.5] * 5, [0.6] * 4 + [0.9], [0.5] * 5)]
    f = tmp_path / 'swa.json'
    f.write_text(json.dumps(rec))
    a = tmp_path / 'a.json'
    a.write_text(json.dumps(_anchor([0.6, 0.6])))
    out = tmp_path / 's.json'
    assert script.main([f'{f}:val_acc_live', str(f), f'{f}:val_acc_snapshots',
                        '--anchor', str(a), '--json', str(out)]) == 0
    live, avg, snap = json.loads(out.read_text())['settings']
    assert [s['field'] for s in (live, avg, snap)] == [
        'val_acc_live', 'val_acc', 'val_acc_snapshots']
    assert live['final_vs_anchor']['diffs'] == pytest.approx([0.0, -10.0])
    assert avg['final_vs_baseline']['diffs'] == pytest.approx([10.0, 40.0])
    assert snap['final_vs_baseline']['diffs'] == pytest.approx([20.0, 0.0])
    assert avg['last5_vs_baseline']['diffs'] == pytest.approx([10.0, 16.0])
    # a record without the field in its last 5 epochs is refused
    with pytest.raises(ValueError, match='val_acc_live'):
        script.summarise([('b:val_acc_live', _model([[0.5] * 6]))], [('a', _anchor([0.5]))])
