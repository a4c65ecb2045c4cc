"""``lsn_ros.compare``: the paired comparison of crossval records against a baseline."""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from lsn_ros.cli import main
from lsn_ros.compare import (bootstrap_interval, compare_records, format_table, MIN_ROUNDS,
                             PairingError)


def _record(model: str, acc: list[float], *, seed: int = 0, n_test: int = 100,
            dataset: str = 'toy', rounds: list[int] | None = None,
            n_samples: int = 500) -> dict:
    """A crossval record with the fields crossval writes that name the split."""
    rounds = list(range(len(acc))) if rounds is None else rounds
    return {'model': model, 'dataset': dataset, 'n_samples': n_samples, 'n_classes': 4,
            'class_subset': None, 'train_per_class': None, 'splits': 5, 'test_frac': 0.2,
            'seed': seed, 'accuracy_per_split': acc,
            'rounds': [{'round': r, 'n_train': 4 * n_test, 'n_test': n_test} for r in rounds]}


# 100 test samples per round, so one sample is one point: differences -1, 0, +2, +3, +6
MODEL = [0.91, 0.93, 0.95, 0.97, 0.98]
ANCHOR = [0.92, 0.93, 0.93, 0.94, 0.92]


def test_t_interval_matches_the_hand_worked_case():
    c = compare_records([('m.json', _record('hybrid', MODEL))],
                        [('a.json', _record('anchor', ANCHOR))])
    # d = -1, 0, 2, 3, 6: mean 10 / 5 = 2; deviations -3, -2, 0, 1, 4, squares sum
    # 9 + 4 + 0 + 1 + 16 = 30, s^2 = 30 / 4 = 7.5, s = 2.738613, s / sqrt(5) = sqrt(1.5)
    # = 1.224745; t_{0.975, 4} = 2.776445 (t table); half width 2.776445 * 1.224745
    # = 3.400437, interval [2 - 3.400437, 2 + 3.400437] = [-1.400437, 5.400437]
    assert [r.diff for r in c.rounds] == pytest.approx([-1, 0, 2, 3, 6])
    assert c.n == 5 and c.mean == pytest.approx(2.0)
    assert c.sd == pytest.approx(2.738613, abs=1e-6)
    assert c.t_crit == pytest.approx(2.776445, abs=1e-6)
    assert c.t_low == pytest.approx(-1.400437, abs=1e-5)
    assert c.t_high == pytest.approx(5.400437, abs=1e-5)
    assert (c.wins, c.ties, c.losses) == (3, 1, 1)
    assert not c.meets_round_rule and MIN_ROUNDS == 10
    text = format_table(c)
    assert '[-1.40, +5.40]' in text and 'fewer than the 10' in text


def test_bootstrap_is_seeded_and_matches_the_exact_resampling_distribution():
    d = [-1.0, 0.0, 2.0, 3.0, 6.0]
    a = bootstrap_interval(d, n_boot=20_000, seed=3)
    assert a == bootstrap_interval(d, n_boot=20_000, seed=3)
    odd = [-1.3, 0.1, 2.7, 3.2, 6.9]  # another seed draws other resamples
    assert bootstrap_interval(odd, seed=1) != bootstrap_interval(odd, seed=2)
    # all 5^5 equally likely resamples enumerated: the exact percentile interval
    means = [np.mean(t) for t in itertools.product(d, repeat=5)]
    lo, hi = np.quantile(means, [0.025, 0.975])
    assert a[0] == pytest.approx(lo, abs=0.2) and a[1] == pytest.approx(hi, abs=0.2)
    assert a[0] < np.mean(d) < a[1]
    c = compare_records([('m.json', _record('hybrid', MODEL))],
                        [('a.json', _record('anchor', ANCHOR))], boot_seed=3, n_boot=20_000)
    assert (c.boot_low, c.boot_high) == pytest.approx(a, abs=1e-9)
    assert c.boot_low < c.mean < c.boot_high


def test_two_seeds_pair_with_their_own_baseline_records():
    m0, m1 = _record('hybrid', MODEL), _record('hybrid', [0.95] * 5, seed=1)
    a0, a1 = _record('anchor', ANCHOR), _record('anchor', [0.94] * 5, seed=1)
    c = compare_records([('m0', m0), ('m1', m1)], [('a1', a1), ('a0', a0)])
    assert c.n == 10 and c.meets_round_rule and c.seeds == [0, 1]
    assert [r.diff for r in c.rounds[5:]] == pytest.approx([1.0] * 5)
    assert c.mean == pytest.approx((10 + 5) / 10)


@pytest.mark.parametrize('models, baselines, match', [
    ([_record('hybrid', MODEL, seed=1)], [_record('anchor', ANCHOR)],
     'no --against record on the same splits'),
    ([_record('hybrid', MODEL, dataset='other')], [_record('anchor', ANCHOR)],
     'no --against record on the same splits'),
    ([_record('hybrid', MODEL)], [_record('anchor', ANCHOR[:4])], 'round 4 .* is missing'),
    ([_record('hybrid', MODEL)], [_record('anchor', ANCHOR, n_test=99)],
     'not the same test part'),
    ([_record('hybrid', MODEL), _record('other', MODEL, seed=1)], [_record('anchor', ANCHOR)],
     'different models'),
    ([_record('hybrid', MODEL), _record('hybrid', MODEL)], [_record('anchor', ANCHOR)],
     'given twice'),
])
def test_records_that_do_not_pair_are_refused(models, baselines, match):
    with pytest.raises(PairingError, match=match):
        compare_records([(f'm{i}', m) for i, m in enumerate(models)],
                        [(f'a{i}', a) for i, a in enumerate(baselines)])


def test_compare_cli_prints_the_table_writes_json_and_refuses_in_one_line(tmp_path, capsys):
    m, a, a1 = tmp_path / 'm.json', tmp_path / 'a.json', tmp_path / 'a1.json'
    m.write_text(json.dumps(_record('hybrid', MODEL)))
    a.write_text(json.dumps(_record('anchor', ANCHOR)))
    a1.write_text(json.dumps(_record('anchor', ANCHOR, seed=1)))
    out = tmp_path / 'c.json'
    assert main(['compare', str(m), '--against', str(a), '--json', str(out)]) == 0
    assert '| 0 | 2 | 100 | 95.00 | 93.00 | +2.00 |' in capsys.readouterr().out
    rec = json.loads(out.read_text())
    assert rec['mean'] == pytest.approx(2.0) and len(rec['rounds']) == 5
    assert rec['t_low'] == pytest.approx(-1.400437, abs=1e-5) and rec['n_boot'] == 10_000
    assert main(['compare', str(m), '--against', str(a1)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'split seed 0' in err and '--seed' in err


def test_crossval_compare_to_prints_the_paired_table_and_refuses_other_seeds(tmp_path,
                                                                             capsys):
    from helpers.train_tiny_model import make_tensor_set, write_tsg
    folder = write_tsg(tmp_path / 'tsg', make_tensor_set(n_per_class=10))
    base = tmp_path / 'anchor.json'
    args = ['crossval', '--tactilesgnet', str(folder), '--model', 'anchor', '--splits', '2',
            '--model-arg', 'n_chunks=1', '--model-arg', 'log=false']  # a 4-point grid
    assert main([*args, '--json', str(base)]) == 0
    capsys.readouterr()
    assert main([*args, '--json', str(tmp_path / 'again.json'), '--compare-to',
                 str(base)]) == 0
    out = capsys.readouterr().out
    assert 'anchor − anchor on' in out and 'wins / ties / losses 0 / 2 / 0' in out
    assert main([*args, '--seed', '1', '--json', str(tmp_path / 's1.json'),
                 '--compare-to', str(base)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'seed 1' in err
    assert not (tmp_path / 's1.json').exists()  # refused before any round ran
