"""``lsn_ros.slip_early``: the shipped early slip detector's data stage records what it
was made from."""
from __future__ import annotations

import pytest

from lsn_ros.slip_early import make_data, RECIPE


@pytest.mark.parametrize('ranges', ['MODERATE', 'RANDOMISED'])
def test_training_windows_name_the_sensor_ranges_they_were_drawn_from(tmp_path, ranges):
    """The checkpoint's provenance source names the recipe's ranges (it once said
    RANDOMISED for a model trained on MODERATE), and the validation and held-out bags are
    written."""
    r = {**RECIPE, 'per_class': 6, 'val_nominal_per_class': 2, 'test_per_class': 2,
         'ranges': ranges}
    tr, binning, val, test = make_data(r, tmp_path)
    src = tr.sources[0]
    assert src['generator'] == f'lsn_ros.data.synth.generate_slip ({ranges})'
    assert src['seed'] == r['train_seed'] and src['per_class'] == 6
    assert len(src['episodes']) == len(set(src['episodes'])) < 12   # the carve kept some
    assert binning.n_bins == r['window'] and len(tr) > 0
    assert [p.name for p in val] == ['val_randomised', 'val_nominal']
    assert all((p / 'metadata.yaml').exists() for p in (*val, test))


def test_validation_ranges_draw_the_carved_episodes_over_other_sensors(tmp_path):
    """Training on ``MODERATE_WEAK`` with ``val_ranges='MODERATE'``: the training windows
    are those of ``MODERATE_WEAK`` alone, and the randomised validation bag is byte for byte
    the one a ``MODERATE`` recipe writes (the same seed, carve and sensor draws)."""
    import torch
    base = {**RECIPE, 'per_class': 6, 'val_nominal_per_class': 2, 'test_per_class': 2}
    runs = {}
    for name, extra in (('mod', {'ranges': 'MODERATE'}),
                        ('weak', {'ranges': 'MODERATE_WEAK'}),
                        ('weak_val_mod', {'ranges': 'MODERATE_WEAK', 'val_ranges': 'MODERATE'})):
        (tmp_path / name).mkdir()
        runs[name] = make_data({**base, **extra}, tmp_path / name)

    def bag_bytes(run):
        return {p.name: p.read_bytes() for p in sorted(run[2][0].iterdir())}
    assert torch.equal(runs['weak_val_mod'][0].x, runs['weak'][0].x)
    assert not torch.equal(runs['weak'][0].x, runs['mod'][0].x)
    assert bag_bytes(runs['weak_val_mod']) == bag_bytes(runs['mod'])
    assert bag_bytes(runs['weak']) != bag_bytes(runs['mod'])
