"""The Hybrid_LIF_GNN family: training step, timestep-wise inference, incremental streamer,
config round trip, and the branch structure."""
from __future__ import annotations

import json

import pytest
import torch

from lsn_ros.snn.base import Streamer
from lsn_ros.snn.registry import build_model, model_from_config

MODELS = ['hybrid_lif_gnn', 'tactile_sgnet', 'tactile_sgnet_mlp', 'temporal_sgnn',
          'recurrent_gnn']
L, C, T, K = 39, 2, 20, 5


def _coords():
    try:
        from lsn_ros.data.layout import neutouch
        return neutouch(1).coords.tolist()
    except ImportError:
        return (torch.rand(L, 2, generator=torch.Generator().manual_seed(0)) * 10).tolist()


def _build(name, **kw):
    torch.manual_seed(0)
    return build_model(name, n_locations=L, n_channels=C, n_steps=T, n_classes=K,
                       coords=_coords(), **kw)


def _batch(n=4, rate=0.3, seed=1):
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(n, L, C, T, generator=g) < rate).float()
    return x, torch.arange(n) % K


@pytest.mark.parametrize('name', MODELS)
def test_one_training_step_decreases_loss(name):
    m = _build(name)
    spiking = name != 'recurrent_gnn'
    if spiking:
        # the default init leaves a T=20 network almost silent (piecewise-constant loss);
        # start from livelier weights so one step has spikes to move
        with torch.no_grad():
            for p in m.parameters():
                p.mul_(3.0)
    x, y = _batch()
    # spiking: one Adam step of the published recipe; ANN: a small smooth gradient step
    opt = (torch.optim.Adam(m.parameters(), lr=1e-3, amsgrad=True) if spiking
           else torch.optim.SGD(m.parameters(), lr=1e-3))
    out = m(x)
    assert out.scores.shape == (4, K)
    loss0 = m.loss(out, y)
    opt.zero_grad()
    loss0.backward()
    assert sum(p.grad.abs().sum() for p in m.parameters() if p.grad is not None) > 0
    opt.step()
    with torch.no_grad():
        loss1 = m.loss(m(x), y)
    assert loss1 < loss0


def test_hybrid_structure_rates_and_fusion():
    m = _build('hybrid_lif_gnn')
    x, _ = _batch()
    with torch.no_grad():
        out = m(x)
    o1, o2 = out.extra['o1'], out.extra['o2']
    assert o1.shape == (T, 4, K) and o2.shape == (L, 4, K)
    assert set(o1.unique().tolist()) <= {0.0, 1.0}
    assert torch.allclose(out.branches['spatial'], o1.mean(0))  # eq. 15
    assert torch.allclose(out.branches['temporal'], o2.mean(0))  # eq. 16
    assert torch.allclose(out.scores, (o1.mean(0) + o2.mean(0)) / 2)
    mx = _build('hybrid_lif_gnn', fusion='max')
    with torch.no_grad():
        o = mx(x)
    assert torch.allclose(o.scores, torch.maximum(o.branches['spatial'],
                                                  o.branches['temporal']))
    # the temporal branch depends on the location order, the spatial one does not
    ma = _build('hybrid_lif_gnn', location_order='arch')
    with torch.no_grad():
        oa = ma(x)
    assert torch.equal(oa.branches['spatial'], out.branches['spatial'])
    assert not torch.equal(oa.spikes['temporal.fc1'], out.spikes['temporal.fc1'])


@pytest.mark.parametrize('kw', [dict(), dict(temporal_graph='dense', location_order='whorl'),
                                dict(fusion='max', location_order='random', order_seed=3)])
def test_timestepwise_at_T_equals_full_and_streamer_equals_timestepwise(kw):
    m = _build('hybrid_lif_gnn', **kw).double()
    # bigger weights so that every layer spikes (a stronger check than silent layers)
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(4.0)
    x, _ = _batch(n=2, rate=0.3, seed=4)
    x = x.double()
    with torch.no_grad():
        full = m(x)
    assert full.spikes['temporal.fc3'].sum() > 0 and full.spikes['spatial.fc3'].sum() > 0
    ts = m.timestep_scores(x, method='recompute')
    assert set(ts) == {'spatial', 'temporal', 'hybrid', 'time_weighted'}
    assert ts['hybrid'].shape == (T, 2, K)
    assert torch.allclose(ts['hybrid'][-1], full.scores)
    assert torch.allclose(ts['spatial'][-1], full.branches['spatial'])
    assert torch.allclose(ts['temporal'][-1], full.branches['temporal'])
    # eq. 21 at t = T with zeta = 2 is the mean of the branches
    assert torch.allclose(ts['time_weighted'][-1],
                          (full.branches['spatial'] + full.branches['temporal']) / 2)
    # timestep-wise at t: the model on the zero-padded window (Alg. 2 literally)
    t = 7
    xt = torch.zeros_like(x)
    xt[..., :t] = x[..., :t]
    with torch.no_grad():
        lit = m.running_output(m(xt), t)
    for k in ts:
        assert torch.allclose(ts[k][t - 1], lit.branches[k])
    # the incremental streamer equals timestep-wise inference at every t
    st = m.streamer(batch_size=2)
    assert not type(st) is Streamer
    for t in range(T):
        r = st.step(x[..., t])
        for k in ts:
            assert torch.allclose(r.branches[k], ts[k][t]), (t, k)
        assert torch.allclose(r.scores, ts['time_weighted'][t])
    with pytest.raises(ValueError, match='window full'):
        st.step(x[..., 0])
    # the default (streamed, batched over N) timestep-wise inference agrees too
    ts2 = m.timestep_scores(x)
    for k in ts:
        assert torch.allclose(ts2[k], ts[k]), k
    st.reset()
    assert torch.allclose(st.step(x[..., 0]).scores, ts['time_weighted'][0])


@pytest.mark.parametrize('name', ['tactile_sgnet', 'temporal_sgnn', 'recurrent_gnn'])
def test_streamer_matches_timestepwise_other_models(name):
    m = _build(name).double()
    x, _ = _batch(n=1, seed=6)
    x = x.double()
    ts = m.timestep_scores(x, method='recompute')
    st = m.streamer(1)
    for t in range(T):
        r = st.step(x[..., t])
        want = ts['time_weighted' if 'time_weighted' in ts else 'hybrid'][t]
        assert torch.allclose(r.scores, want, atol=1e-9), t
        assert torch.allclose(r.branches['hybrid'], ts['hybrid'][t], atol=1e-9), t


def test_config_round_trip_and_errors():
    m = _build('recurrent_gnn', activation='elu', location_order='arch')
    cfg = json.loads(json.dumps(m.config))
    assert cfg['name'] == 'recurrent_gnn' and cfg['kwargs']['activation'] == 'elu'
    m2 = model_from_config(cfg)
    m2.load_state_dict(m.state_dict())
    x, _ = _batch(n=2)
    with torch.no_grad():
        assert torch.equal(m(x).scores, m2(x).scores)
    with pytest.raises(ValueError, match='coords'):
        build_model('hybrid_lif_gnn', n_locations=L, n_channels=C, n_steps=T, n_classes=K)
    with pytest.raises(ValueError, match='expected x of shape'):
        m(torch.zeros(1, L, C, T + 1))
    with pytest.raises(ValueError, match='fusion'):
        _build('hybrid_lif_gnn', fusion='sum')
    with pytest.raises(ValueError, match='activation'):
        _build('hybrid_lif_gnn', activation='elu')
    with pytest.raises(TypeError, match='unknown hyper-parameter'):
        _build('tactile_sgnet', hidden_size=3)
    # temporal-only and MLP need no coordinates
    build_model('temporal_sgnn', n_locations=L, n_channels=C, n_steps=T, n_classes=K)


@pytest.mark.parametrize('name', MODELS)
def test_naive_per_step_twin_of_the_benchmark_gives_the_same_outputs(name):
    # the reference loop of `lsn-ros bench models` (per-step torch_geometric TAGConv + FC)
    from lsn_ros.bench.models import _check_equal
    m = _build(name, **({'location_order': 'whorl'} if name != 'tactile_sgnet' else {}))
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(3.0)
    x, _ = _batch(n=2)
    assert _check_equal(m, x) == 'equal (float64)'


def test_two_fingers_78_locations_per_finger_graph_and_order():
    try:
        from lsn_ros.data.layout import neutouch
        lay = neutouch(2)
        coords, per = lay.coords.tolist(), lay.taxels_per_finger
    except ImportError:
        coords = (torch.rand(78, 2, generator=torch.Generator().manual_seed(0)) * 10).tolist()
        per = 39
    torch.manual_seed(0)
    m = build_model('hybrid_lif_gnn', n_locations=78, n_channels=C, n_steps=8, n_classes=K,
                    coords=coords, taxels_per_finger=per, location_order='arch')
    # spatial graph: one MST per finger (2 x 38 undirected edges), never across fingers
    ei = m.s_conv.edge_index
    assert ei.shape == (2, 152) and ((ei[0] < 39) == (ei[1] < 39)).all()
    # the order visits finger 0 in the arch order, then finger 1 in the same order
    o = m.order.tolist()
    assert o[:3] == [10, 24, 34] and o[39:42] == [49, 63, 73]
    x = (torch.rand(2, 78, C, 8) < 0.3).float()
    out = m(x)
    assert out.scores.shape == (2, K) and out.extra['o2'].shape == (78, 2, K)
