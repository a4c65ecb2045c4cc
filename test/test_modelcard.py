"""``lsn_ros.modelcard``: cards written from small fixed records: the JSON front matter
states the checkpoint and the picked row, the Markdown marks the shipped and kept rows,
compares with the anchor, and the early detector's goals and corners are judged."""
from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from lsn_ros import modelcard
from lsn_ros.data.binning import BinningConfig
from lsn_ros.snn import registry


@pytest.fixture(scope='module')
def ck():
    model = registry.build_model('hybrid_srm_fc', n_locations=4, n_channels=2, n_steps=10,
                                 n_classes=2, hidden=8)
    return SimpleNamespace(model=model, classes=['ball', 'cup'],
                           binning=BinningConfig(0.02, threshold=1, n_bins=10, n_taxels=4),
                           layout=SimpleNamespace(name='tiny-1f', fingers=1, n_locations=4),
                           provenance={})


@pytest.fixture()
def ckpt_file(tmp_path):
    path = tmp_path / 'objects.pt'
    path.write_bytes(b'x' * 123)
    return path


def _row(name, val, held, kept_from=None):
    r = {'model': name, 'registry_name': 'hybrid_srm_fc', 'epochs': 60, 'best_val_epoch': 40,
         'model_kwargs': {'hidden': 8}, 'recipe': {'lr': 0.01}, 'parameters': 418,
         'train_accuracy': 1.0, 'val_accuracy': val, 'heldout_accuracy': held,
         'step_ms': [0.0712, 0.1405], 'train_wall_s': 12.3, 'path': f'/x/{name}.pt'}
    return {**r, 'kept_from': kept_from} if kept_from else r


INFO = {'rows': {'fast': _row('fast', 0.95, 0.9),
                 'slow': _row('slow', 0.85, 0.8, kept_from='2026-01-01 10:00 UTC')},
        'anchor': {'model': 'anchor', 'chosen': {'n_chunks': 5, 'log': True, 'C': 1.0},
                   'val_accuracy': 0.9, 'train_accuracy': 1.0, 'heldout_accuracy': 0.95},
        'pick': 'fast', 'max_step_ms': 2.0, 'val_frac': 0.2,
        'data': {'generator': 'lsn_ros.data.synth', 'train_seed': 1, 'test_seed': 2,
                 'train_per_class': 4, 'test_per_class': 1, 'train_windows': 8,
                 'val_windows': 2, 'test_windows': 2},
        'threads': 1, 'load_average': [0.5, 0.4, 0.3], 'trained_at': '2026-01-02 10:00 UTC'}


def _front(card: str) -> dict:
    head, meta, body = card.split('---\n', 2)
    assert head == '' and body.startswith('\n# Default ')
    return json.loads(meta)


def test_objects_card_of_a_fixed_record(ck, ckpt_file):
    card = modelcard.objects_card(INFO, ck, ckpt_file, goal_ref='the goal')
    meta = _front(card)
    assert meta['file'] == 'objects.pt' and meta['size_bytes'] == 123
    assert meta['model'] == 'hybrid_srm_fc' and meta['classes'] == ['ball', 'cup']
    assert meta['training']['epochs'] == 60 and meta['training']['wall_time_s'] == 12.3
    assert meta['heldout_synthetic_accuracy'] == 0.9
    assert meta['anchor_heldout_accuracy'] == 0.95
    assert meta['sensor'] == {'layout': 'tiny-1f', 'fingers': 1, 'taxels': 4}
    lines = card.splitlines()
    assert '| `fast` **(shipped)** | 418 | 100.0 % | 95.0 % (epoch 40 of 60) | 90.0 % | ' \
        '0.071 / 0.141 ms |' in lines
    assert any(line.startswith('| `slow` † |') for line in lines)
    assert '(2026-01-01 10:00 UTC), merged into this table' in card
    assert '5 points below the linear anchor' in card and '(the goal).' in card
    assert card.endswith('--tasks objects`.\n')


def test_objects_card_without_kept_rows_beating_the_anchor(ck, ckpt_file):
    info = {**INFO, 'rows': {'fast': _row('fast', 0.95, 0.97)}}
    card = modelcard.objects_card(info, ck, ckpt_file, goal_ref='the goal')
    assert '†' not in card and 'merged' not in card
    assert 'beats the linear anchor on the held-out seed (97.0 vs 95.0 %; the goal asks' in card


def test_versus_anchor_matches():
    pick = SimpleNamespace(train_accuracy=0.99, heldout_accuracy=0.95)
    text = modelcard.versus_anchor(pick, {'heldout_accuracy': 0.95}, 'G')
    assert text == ('The shipped model fits its training windows to 99 % and matches the '
                    'linear anchor on the held-out seed (95.0 vs 95.0 %; G asks for at least '
                    'the anchor).')


def _early_info(corner_recall):
    lat = {'p50': 12.0, 'p99': 40.0}
    point = {'label': 'stride 1 debounce 2', 'point': {'stride': 1}, 'recall': 1.0,
             'detected': 20, 'n_slip': 20, 'false_alarms': 1, 'stable_windows': 400,
             'false_alarms_per_stable_window': 0.0025, 'latency_ms': lat}
    corner = {'corner': 'noise high', 'recall': corner_recall, 'detected': 19, 'n_slip': 20,
              'false_alarms': 0, 'stable_windows': 100, 'false_alarms_per_100_windows': 0.0,
              'latency_ms': lat}
    recipe = {'train_seed': 1, 'val_seed': 3, 'test_seed': 2, 'per_class': 10,
              'robust_per_class': 5, 'window': 40, 'decision': 'window', 'epochs': 2,
              'model': 'hybrid_srm_fc', 'model_kwargs': {'hidden': 8},
              'windows': {'n_before': 3, 'n_after': 8, 'd_min': 3, 'd_early': 25}}
    return {'recipe': recipe, 'goal': {'recall': 0.99, 'false_alarms_per_100_windows': 1.0,
                                       'p50': 30.0, 'p99': 60.0, 'robust_recall': 0.97,
                                       'robust_false_alarms_per_100_windows': 2.0},
            'pick': point, 'validation_front': [point, {**point, 'label': 'other'}],
            'n_points': 7,
            'heldout_nominal': {**point, 'per_kind': {'rotational': point,
                                                      'squeeze': {**point, 'n_slip': 0}}},
            'robustness': [corner],
            'training_ranges': {'name': 'MODERATE', 'rate_scale': [0.5, 1.6]},
            'train_windows': 220, 'train_wall_s': 9.6,
            'machine': {'threads': 1}, 'plot': 'docs/plots/slip_curve.png'}


def test_slip_early_card_judges_goals_and_corners(ck, tmp_path):
    path = tmp_path / 'slip.pt'
    path.write_bytes(b'y' * 7)
    win = {'accuracy': 0.91234, 'n': 100, 'slip_recall': 0.9, 'stable_called_slip': 0.05}
    card = modelcard.slip_early_card(_early_info(0.95), ck, path, win)
    meta = _front(card)
    assert meta['heldout_synthetic_accuracy'] == 0.9123 and meta['size_bytes'] == 7
    assert meta['operating_point'] == {'stride': 1}
    assert '| held-out nominal: recall | 100.0 % | ≥ 99 % | met |' in card
    assert '| held-out nominal: false alarms per 100 stable windows | 0.25 | ≤ 1 | met |' \
        in card
    assert '| **stride 1 debounce 2** (picked) | 100.0 % (20/20) | 1 / 400 (0.25) | ' \
        '12 / 40 |' in card
    assert '| squeeze |' not in card, 'kinds without slips are left out'
    assert '| rate_scale | 0.5 – 1.6 |' in card
    assert 'windows): noise high.' in card and '| 0 of 1 corners | all | **missed** |' in card
    ok = modelcard.slip_early_card(_early_info(0.99), ck, path, win)
    assert 'windows): none of these corners.' in ok and '| 1 of 1 corners | all | met |' in ok


def test_slip_early_card_names_the_decision_and_the_flags_that_made_it(ck, tmp_path):
    """The card says how the model decides and how it was trained, and the command
    holds every flag that differs from the script's defaults; only a default recipe is
    called the defaults."""
    path = tmp_path / 'slip.pt'
    path.write_bytes(b'y' * 7)
    win = {'accuracy': 0.9, 'n': 100, 'slip_recall': 0.9, 'stable_called_slip': 0.05}
    info = _early_info(0.99)
    card = modelcard.slip_early_card(info, ck, path, win)
    assert '(window decisions: the model runs on the last window at every decision)' in card
    assert '- Made by `python scripts/train_slip_early.py --window 40 --hidden 8 --epochs 2 ' \
        '--ranges MODERATE` (10 s of training, 1 torch thread).' in card
    info['recipe'] = {**info['recipe'], 'decision': 'stream', 'prefix_every': 5,
                      'init_seed': 1, 'val_ranges': 'RANDOMISED'}
    card = modelcard.slip_early_card(info, ck, path, win)
    assert '(stream decisions: two streamers staggered by half a window, the older one ' \
        'decides from its running output; trained with the loss after every 5th prefix ' \
        'from half a window on)' in card
    assert '--ranges MODERATE --decision stream --prefix-every 5 --init-seed 1 ' \
        '--val-ranges RANDOMISED` (10 s' in card
    card = modelcard.slip_early_card({**_early_info(0.99), 'script_defaults': True}, ck,
                                     path, win)
    assert "--ranges MODERATE` (the script's defaults; 10 s of training" in card


def test_stream_row_formats_missing_latency_and_rates():
    r = {'latency_ms': {'p50': None, 'p99': None}, 'policy': {
        'stride': 10, 'on_threshold': 0.6, 'off_threshold': 0.4, 'debounce': 2},
        'recall': None, 'detected': 0, 'n_slip': 0, 'false_alarms': 2, 'stable_windows': 50,
        'false_alarms_per_stable_window': 0.04, 'false_alarms_per_minute': None}
    assert modelcard.stream_row('m', r) == '| m | 10 / 0.6 / 0.4 / 2 | - (0/0) | 2 / 50 | ' \
        '4.0 | - | - |'
    assert modelcard.stream_title('G') == '## Streaming evaluation from the true onset (G)'
