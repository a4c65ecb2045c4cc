"""``lsn_ros.candidates``: the typed candidate rows and their records, the pick on
validation under a live-cost limit, rows kept from earlier runs, and the stream-result
order, on hand-made tables."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from lsn_ros import candidates as cd


def _row(name, val, step, **kw) -> cd.ObjectsCandidate:
    return cd.ObjectsCandidate(
        model=name, registry_name='hybrid_srm_fc', epochs=60, best_val_epoch=50,
        model_kwargs={'hidden': 32}, recipe={'lr': 0.01}, parameters=1000,
        train_accuracy=1.0, val_accuracy=val, heldout_accuracy=val - 0.01,
        step_ms=[step, 2 * step], train_wall_s=1.5, path=f'/x/{name}.pt', **kw)


TABLE = [_row('a', 0.90, 0.5), _row('b', 0.95, 3.0), _row('c', 0.93, 0.3),
         _row('d', 0.93, 0.2)]


def test_pick_live_is_the_most_accurate_under_the_limit_ties_to_the_cheaper():
    # b is the most accurate but over the limit; c and d tie on accuracy: d is cheaper
    assert cd.pick_live(TABLE, lambda r: r.cost_ms, 2.0).model == 'd'
    # without d, c; every row live: b
    assert cd.pick_live(TABLE[:3], lambda r: r.cost_ms, 2.0).model == 'c'
    assert cd.pick_live(TABLE, lambda r: r.cost_ms, 10.0).model == 'b'
    # none under the limit: the pick among all rows
    assert cd.pick_live(TABLE, lambda r: r.cost_ms, 0.1).model == 'b'
    # equal accuracy and cost: the earlier row
    twins = [_row('x', 0.9, 1.0), _row('y', 0.9, 1.0)]
    assert cd.pick_live(twins, lambda r: r.cost_ms, 2.0).model == 'x'
    with pytest.raises(ValueError):
        cd.pick_live([], lambda r: r.cost_ms, 2.0)


def test_slip_pick_compares_the_decision_p50():
    def slip(name, val, dec, candidate=True):
        return cd.SlipCandidate(
            model=name, candidate=candidate, epochs=1, best_val_epoch=1, model_kwargs={},
            recipe={}, parameters=1, val_accuracy=val, heldout={'accuracy': val},
            cost_ms={k: [dec, dec] for k in cd.COST_KEYS}, train_wall_s=0.0, path='p')
    rows = [slip('fast', 0.8, 0.5), slip('slow', 0.9, 1.5)]
    assert cd.pick_live(rows, lambda r: r.decision_ms, 1.0).model == 'fast'
    assert cd.pick_live(rows, lambda r: r.decision_ms, 2.0).model == 'slow'
    assert list(rows[0].record()) == [f.name for f in dataclasses.fields(cd.SlipCandidate)]
    assert cd.SlipCandidate.from_record(rows[1].record()) == rows[1]


def test_record_keys_are_the_summary_keys_and_read_back():
    r = TABLE[0]
    rec = r.record()
    assert list(rec) == ['model', 'registry_name', 'epochs', 'best_val_epoch',
                         'model_kwargs', 'recipe', 'parameters', 'train_accuracy',
                         'val_accuracy', 'heldout_accuracy', 'step_ms', 'train_wall_s', 'path']
    assert cd.ObjectsCandidate.from_record(json.loads(json.dumps(rec))) == r
    kept = dataclasses.replace(r, kept_from='2026-01-01 00:00 UTC')
    assert list(kept.record())[-1] == 'kept_from'
    assert cd.ObjectsCandidate.from_record(kept.record()) == kept
    with pytest.raises(TypeError):
        cd.ObjectsCandidate.from_record({**rec, 'unknown': 1})
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.val_accuracy = 1.0


def _summary(path, rows, pick, data, trained_at='2026-01-01 10:00 UTC'):
    path.write_text(json.dumps({'rows': {r.model: r.record() for r in rows}, 'pick': pick,
                                'data': data, 'trained_at': trained_at}))
    return path


def test_kept_rows_join_from_summaries_of_the_same_data(tmp_path):
    data = {'train_windows': 8, 'val_windows': 2, 'test_windows': 2, 'train_seed': 1,
            'test_seed': 2}
    older = dataclasses.replace(TABLE[2], kept_from='2025-12-31 09:00 UTC')
    s1 = _summary(tmp_path / 's1.json', [TABLE[0], older], 'a', data)
    s2 = _summary(tmp_path / 's2.json', [_row('a', 0.5, 9.0), TABLE[1]], 'b', data,
                  trained_at='2026-01-02 11:00 UTC')
    kept, picks = cd.load_kept_rows([s1, s2], data, skip={'b'})
    assert list(kept) == ['a', 'c'] and picks == {'a', 'b'}
    assert kept['a'].val_accuracy == 0.90, 'of two rows of one name the first is kept'
    assert kept['a'].kept_from == '2026-01-01 10:00 UTC'      # its summary's time
    assert kept['c'].kept_from == '2025-12-31 09:00 UTC'      # its own, kept from before
    with pytest.raises(cd.CandidateError, match='trained on other data'):
        cd.load_kept_rows([s1], {**data, 'val_windows': 3}, skip=())


def _stream(detected, false_alarms, p99, stride=10, n_slip=10, p50=None):
    lat = {'p50': p99 / 2 if p50 is None else p50, 'p99': p99}
    return {'n_slip': n_slip, 'detected': detected, 'recall': detected / n_slip,
            'false_alarms': false_alarms, 'false_alarms_per_stable_window': false_alarms / 200,
            'latency_ms': lat, 'policy': {'stride': stride}}


def test_policy_order_goals_first_then_errors_latency_and_stride():
    met = _stream(10, 0, 50.0)
    assert cd.meets(met)
    assert not cd.meets(_stream(10, 0, 70.0)) and not cd.meets(_stream(9, 0, 20.0))
    assert not cd.meets(_stream(10, 3, 20.0)), '3 per 200 stable windows is over 1 %'
    results = [_stream(9, 0, 10.0), met, _stream(10, 0, 40.0, stride=5),
               _stream(10, 0, 40.0, stride=10), _stream(10, 0, 70.0)]
    order = sorted(range(len(results)), key=lambda i: cd.policy_key(results[i]))
    # met goals first (the larger stride on equal latency), then fewer errors
    assert order == [3, 2, 1, 4, 0]
    silent = {**_stream(0, 0, 1.0), 'latency_ms': {'p50': None, 'p99': None}}
    assert not cd.meets(silent) and cd.policy_key(silent)[2] == 1e9


def test_window_metrics_of_a_hand_made_table():
    classes = ['slip', 'stable']
    y = np.array([0, 0, 0, 1, 1, 1, 1, 1])
    pred = np.array([0, 0, 1, 1, 1, 0, 1, 1])
    kinds = ['rot', 'rot', 'tr', 'hold', 'hold', 'vib', 'vib', 'hold']
    m = cd.window_metrics(pred, y, classes, kinds)
    assert m['accuracy'] == 6 / 8 and m['slip_recall'] == 2 / 3
    assert m['stable_false_alarm_rate'] == 1 / 5 and (m['n'], m['n_slip']) == (8, 3)
    assert m['accuracy_by_kind'] == {'hold': 1.0, 'rot': 1.0, 'tr': 0.0, 'vib': 0.5}
    only_stable = cd.window_metrics(np.array([1, 0]), np.array([1, 1]), classes)
    assert only_stable['slip_recall'] is None and 'accuracy_by_kind' not in only_stable
