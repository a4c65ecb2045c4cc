"""``lsn_ros.snn.baselines``: ANN comparison models: gru_mlp, cnn3d, logreg, anchor."""
from __future__ import annotations

import math

import pytest
import torch

from lsn_ros.snn.baselines import VTSNN_GRID, grid_matrix
from lsn_ros.snn.registry import build_model, model_from_config
from lsn_ros.recipe import make_optimizer

K = 3
CASES = (('gru_mlp', 39, 20, {}), ('cnn3d', 39, 24, {}), ('cnn3d', 78, 24, {}),
         ('cnn3d', 10, 24, {'grid': 'line'}), ('logreg', 39, 20, {}),
         ('anchor', 39, 20, {'n_chunks': 5}))


def _batch(n, L, T, density=0.2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, L, 2, T, generator=g) < density).float(), torch.arange(n) % K


def _model(name, L, T, seed=0, **kw):
    torch.manual_seed(seed)
    return build_model(name, n_locations=L, n_channels=2, n_steps=T, n_classes=K, **kw)


@pytest.mark.parametrize('name,L,T,kw', CASES)
def test_one_training_step_lowers_the_loss(name, L, T, kw):
    x, y = _batch(8, L, T, seed=1)
    m = _model(name, L, T, seed=1, **kw)
    opt = make_optimizer(m.parameters(), dict(m.TRAIN_DEFAULTS))
    out = m(x)
    assert out.scores.shape == (8, K)
    before = m.loss(out, y)
    opt.zero_grad()
    before.backward()
    opt.step()
    with torch.no_grad():
        after = m.loss(m(x), y)
    assert float(after) < float(before.detach())
    m2 = model_from_config(m.config)
    m2.load_state_dict(m.state_dict())
    assert torch.equal(m2(x).scores, m(x).scores)


@pytest.mark.parametrize('name,L,T,kw', CASES[:2] + CASES[-1:])
def test_streaming_equals_timestep_scores_and_full_at_T(name, L, T, kw):
    x, _ = _batch(2, L, T, density=0.3, seed=2)
    m = _model(name, L, T, seed=2, **kw)
    ts = m.timestep_scores(x)['hybrid']
    assert ts.shape == (T, 2, K)
    with torch.no_grad():
        assert torch.allclose(ts[-1], m(x).scores)
    s = m.streamer(batch_size=2)
    for t in range(T):
        assert torch.allclose(s.step(x[..., t]).scores, ts[t])
    assert not torch.allclose(ts[0], ts[-1])


def test_gru_mlp_reads_the_final_step_and_matches_vtsnn_op_count():
    x, _ = _batch(3, 39, 20, seed=3)
    m = _model('gru_mlp', 39, 20, seed=3)
    seq = x.reshape(3, 78, 20).permute(2, 0, 1)
    h, _ = m.gru(seq)
    assert torch.allclose(m(x).scores, m.fc(h[-1]))
    # VT-SNN tactile GRU-MLP: 156 inputs, hidden 32, 325 steps: the paper's 5.89e6 ops
    big = build_model('gru_mlp', n_locations=78, n_channels=2, n_steps=325, n_classes=20)
    ops = sum(s.m * s.c * s.steps for s in big.synops_layers())
    assert ops / 1e6 == pytest.approx(5.89, abs=0.05)


def test_vtsnn_grid_places_every_taxel_once_and_averages_neighbours():
    singles = sorted(c[0] for row in VTSNN_GRID for c in row if len(c) == 1)
    assert singles == list(range(39))
    assert grid_matrix().shape == (63, 39)
    m = _model('cnn3d', 39, 24)
    x = torch.zeros(1, 39, 2, 24)
    x[0, 24, 1, 5] = 1.0          # taxel 24 sits at row 0, col 4 of the 9 x 7 grid
    img = m.images(x)[0]          # (N, C, T, 9, 7)
    assert img.shape == (1, 2, 24, 9, 7)
    assert img[0, 1, 5, 0, 4] == 1 and float(img.sum()) == 1.0  # mean of 1 of 3 < 0.5
    x[0, 29, 1, 5] = 1.0          # 24 and 29 active: the cell mean(24, 29, 34) = 2/3 > 0.5
    img = m.images(x)[0]
    assert img[0, 1, 5, 0, 5] == 1 and img[0, 1, 5, 1, 5] == 1
    with pytest.raises(ValueError, match='too small'):
        _model('cnn3d', 39, 20)
    with pytest.raises(ValueError, match='does not fit'):
        _model('cnn3d', 40, 24, grid='vtsnn')


def test_logreg_features_are_log1p_window_counts():
    m = _model('logreg', 2, 10, n_windows=3)       # windows [0,3) [3,7) [7,10)
    x = torch.zeros(1, 2, 2, 10)
    x[0, 0, 0, [0, 1, 2]] = 1
    x[0, 0, 0, 8] = 1
    x[0, 1, 1, 3:7] = 1
    f = m.features(x).reshape(2, 2, 3)
    assert f[0, 0].tolist() == pytest.approx([math.log(4), 0.0, math.log(2)])
    assert f[1, 1].tolist() == pytest.approx([0.0, math.log(5), 0.0])
    assert float(f[0, 1].abs().sum() + f[1, 0].abs().sum()) == 0.0
    assert m.synops_layers()[0].c == 2 * 2 * 3


def test_vtsnn_grid_agrees_with_the_neutouch_coordinate_table():
    # VT-SNN's grid and TactileSGNet's coordinates index the same 39 taxels: a taxel's grid
    # row follows its y coordinate and its column its x coordinate
    import numpy as np
    from lsn_ros.data.layout import neutouch
    xy = np.asarray(neutouch(1).coords)
    cells = [(r, c, ids[0]) for r, row in enumerate(VTSNN_GRID) for c, ids in enumerate(row)
             if len(ids) == 1]
    r, c, t = (np.array(v) for v in zip(*cells))
    assert np.corrcoef(r, xy[t, 1])[0, 1] > 0.98
    assert np.corrcoef(c, xy[t, 0])[0, 1] > 0.98
