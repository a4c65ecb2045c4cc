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


def test_prefix_trained_model_streams_the_decisions_of_its_offline_prefix_scores(tmp_path):
    """A model trained with the loss after every 5th prefix (``prefix_every``) on the
    recipe's whole onset windows decides live, through the SlipEngine's staggered
    streamers, exactly what its offline timestep-wise scores (Alg. 1, eq. 20) say after
    each streamer's age; the branch counts the loss was trained on are those scores'."""
    import numpy as np
    import torch
    from lsn_ros import engine as eng
    from lsn_ros.checkpoint import load_checkpoint
    from lsn_ros.data import synth
    from lsn_ros.data.binning import bin_events
    from lsn_ros.slip_early import _train, prefixes
    r = {**RECIPE, 'per_class': 6, 'val_nominal_per_class': 2, 'test_per_class': 2,
         'decision': 'stream', 'prefix_every': 5, 'epochs': 2}
    assert prefixes(r) == [20, 25, 30, 35, 40]
    with pytest.raises(ValueError, match="needs decision 'stream'"):
        prefixes({**r, 'decision': 'window'})
    tr, binning, _, _ = make_data(r, tmp_path)
    assert tr.y_steps is not None and (tr.x.shape[-1], tr.y_steps.shape[1]) == (40, 40)
    labelled = (tr.y_steps >= 0).any(0).nonzero().flatten() + 1
    assert labelled.tolist() == [20, 25, 30, 35, 40]
    _train(r, tr, binning, tmp_path / 'slip.pt', None)
    ck = load_checkpoint(tmp_path / 'slip.pt')
    m = ck.model.eval()
    assert ck.provenance['recipe']['step_loss'] == 'prefix'
    ep = next(e for e in synth.generate_slip(synth.SlipSpec(per_class=1), 9)
              if e.label == 'slip')
    ev = ep.events.copy()
    t0 = 1_000_000_000
    ev['t'] += t0
    se = eng.SlipEngine(m, ck.classes, ck.binning, stride=2, decision='stream')
    decs = []
    step = 2 * binning.bin_ns
    for k in range(0, ep.duration_ns // step):
        pk = ev[(ev['t'] >= t0 + k * step) & (ev['t'] < t0 + (k + 1) * step)]
        decs += se.push(pk, t0 + k * step)
    assert len(decs) > 100
    half = r['window'] // 2
    probs = []
    for d in decs[::7]:
        e = round((d.t_ns - t0) / binning.bin_ns)
        a = half + (e - 1) % half + 1               # the age of the streamer that decides
        x = torch.from_numpy(bin_events(ev, ck.binning, t0 + (e - a) * binning.bin_ns))[None]
        scores = m.timestep_scores(x.float())
        want = scores['time_weighted'][a - 1, 0].numpy()
        assert d.probability == pytest.approx(eng.slip_probability(want, 0), abs=1e-6)
        with torch.no_grad():
            c1, c2 = m.prefix_counts(m(x.float()), torch.tensor([a]))
        assert torch.equal(c1[0], scores['tsrm'][a - 1]) and \
            torch.equal(c2[0], scores['lsrm'][a - 1])
        probs.append(d.probability)
    assert len({round(p, 6) for p in probs}) > 3, 'decisions must differ'
    assert np.isfinite(probs).all()


def test_only_the_shipped_recipe_counts_as_the_script_defaults():
    """The card calls a run the script's defaults (``is_default``) only when its recipe is
    RECIPE; options left unset are their defaults, any other value is not."""
    from lsn_ros.slip_early import is_default
    assert is_default(RECIPE) and is_default({**RECIPE, 'val_ranges': None,
                                              'prefix_every': None})
    for change in ({'prefix_every': 5}, {'init_seed': 0}, {'decision': 'stream'},
                   {'model_kwargs': {**RECIPE['model_kwargs'], 'hidden': 128}}):
        assert not is_default({**RECIPE, **change}), change
