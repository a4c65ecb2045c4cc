"""``lsn_ros.snn.lif_gnn``: the Hybrid_LIF_GNN family: training step, timestep-wise inference,
incremental streamer, config round trip, and the branch structure."""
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


# --------------------------------------------------------------------------- finger layout
def _two_finger_layout():
    from lsn_ros.data.layout import neutouch
    return neutouch(2)


def _build_two(name='hybrid_lif_gnn', T2=8, **kw):
    lay = _two_finger_layout()
    torch.manual_seed(0)
    return build_model(name, n_locations=78, n_channels=C, n_steps=T2, n_classes=K,
                       coords=lay.coords.tolist(), taxels_per_finger=lay.taxels_per_finger,
                       **kw)


def test_stacked_finger_layout_is_the_reference_cat_with_one_mst_over_a_pad():
    from lsn_ros.data.layout import neutouch
    from lsn_ros.snn.graphs import GraphError, spatial_graph, stacked_pad_coords
    from lsn_ros.snn.lif_gnn import stack_fingers
    m = _build_two(finger_layout='stacked')
    # stacking = the reference's torch.cat((x[:, :39], x[:, 39:]), dim=-2), windows and bins
    x = (torch.rand(3, 78, C, 8, generator=torch.Generator().manual_seed(2)) < 0.3).float()
    ref = torch.cat((x[:, :39], x[:, 39:]), dim=-2)
    assert torch.equal(stack_fingers(x, 2), ref) and ref.shape == (3, 39, 4, 8)
    assert torch.equal(stack_fingers(x[..., 5], 2), ref[..., 5])
    # graph: one undirected MST over the 39 coordinates of one pad (either pad: congruent)
    one = spatial_graph(neutouch(1).coords)
    assert one.shape == (2, 76)
    assert torch.equal(m.s_conv.edge_index, one)
    edges = lambda ei: set(map(tuple, ei.t().tolist()))  # noqa: E731
    assert edges(spatial_graph(neutouch(2).coords[39:])) == edges(one)  # pad 1: same tree
    assert m.s_conv.n_nodes == 39 and m.s_conv.in_channels == 4
    assert m.t_conv.in_channels == 4 and m.s_fc1.in_features == 39 * 64
    assert m.order.tolist() == list(range(39))
    out = m(x)
    assert out.scores.shape == (3, K) and out.extra['o2'].shape == (39, 3, K)
    assert out.extra['o1'].shape == (8, 3, K)
    assert out.spikes['spatial.conv'].shape == (8, 3, 39 * 64)
    # the input contract is unchanged: (N, 78, 2, T); the one-finger layout is refused
    with pytest.raises(ValueError, match='expected x of shape'):
        m(torch.zeros(1, 39, 4, 8))
    # pads that are not translated copies of pad 0 cannot share one MST
    bent = neutouch(2).coords.copy()
    bent[40] += [0.5, 0.0]
    with pytest.raises(GraphError, match='pad 1'):
        stacked_pad_coords(bent, 39)
    with pytest.raises(ValueError, match='pad 1'):
        build_model('hybrid_lif_gnn', n_locations=78, n_channels=C, n_steps=8, n_classes=K,
                    coords=bent.tolist(), taxels_per_finger=39, finger_layout='stacked')
    with pytest.raises(ValueError, match='finger_layout'):
        _build_two(finger_layout='fingers')


def test_stacked_differs_from_nodes_and_one_finger_stacked_is_nodes():
    nodes, stacked = _build_two(), _build_two(finger_layout='stacked')
    assert nodes.s_fc1.in_features == 78 * 64 and stacked.s_fc1.in_features == 39 * 64
    with pytest.raises(RuntimeError):  # a stacked state dict does not fit a nodes model
        nodes.load_state_dict(stacked.state_dict())
    # with one finger there is nothing to stack: same graph, same parameters, same outputs
    a = _build('hybrid_lif_gnn')
    b = _build('hybrid_lif_gnn', finger_layout='stacked')
    b.load_state_dict(a.state_dict())
    x1, _ = _batch(n=2)
    with torch.no_grad():
        assert torch.equal(a(x1).scores, b(x1).scores)
    assert torch.equal(a.s_conv.edge_index, b.s_conv.edge_index)


@pytest.mark.parametrize('name', MODELS)
def test_stacked_equals_the_literal_reference_loop_and_streams_exactly(name):
    # the benchmark's naive twin stacks with the reference's torch.cat and loops per step
    from lsn_ros.bench.models import _check_equal
    m = _build_two(name, finger_layout='stacked', location_order='whorl')
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(3.0)
    x = (torch.rand(2, 78, C, 8, generator=torch.Generator().manual_seed(4)) < 0.3).float()
    assert _check_equal(m, x) == 'equal (float64)'
    m = m.double()
    x = x.double()
    with torch.no_grad():
        full = m(x)
    if 'temporal.fc3' in full.spikes:
        assert full.spikes['temporal.fc3'].sum() > 0, 'livelier weights: the LLIF layers spike'
    ts = m.timestep_scores(x, method='recompute')
    st = m.streamer(batch_size=2)
    key = 'time_weighted' if 'time_weighted' in ts else 'hybrid'
    for t in range(8):
        r = st.step(x[..., t])
        assert torch.allclose(r.scores, ts[key][t], atol=1e-9), t
    assert torch.allclose(ts['hybrid'][-1], full.scores)


def test_stacked_layout_synops_count_39_nodes_of_4_features():
    from lsn_ros.snn.energy import synops_table
    m = _build_two(finger_layout='stacked')
    rows = {r['layer']: r for r in synops_table(m, torch.zeros(1, 78, C, 8))}
    assert rows['spatial.conv']['M'] == 39 * 64 and rows['temporal.conv']['steps'] == 39
    assert rows['spatial.fc1']['C'] == 39 * 64
    # conv fan-in = C_in (4 stacked features) x mean K-hop receptive field
    assert rows['spatial.conv']['C'] == pytest.approx(
        4 * float((m.s_conv.hops != 0).sum()) / 39)


def test_two_finger_stacked_train_checkpoint_reload_and_live_decision(tmp_path):
    """Product path with the option: synthetic two-finger bags -> `lsn-ros train
    --model-arg finger_layout=stacked` -> checkpoint (config keeps the layout) -> reload ->
    the live ClassifierEngine's decisions equal the offline timestep-wise ones."""
    import numpy as np
    from lsn_ros import engine as eng
    from lsn_ros.checkpoint import load_checkpoint, read_raw
    from lsn_ros.cli import main
    from lsn_ros.data import synth
    from lsn_ros.data.binning import bin_events
    from msg_adapters.events import make_events
    bags = synth.make('objects', tmp_path, seed=0, per_class=6, n_classes=3, order_pairs=0,
                      name='train')
    ck = tmp_path / 'stacked.pt'
    assert main(['train', '--bags', str(bags), '--task', 'objects', '--model',
                 'hybrid_lif_gnn', '--bin-duration', '0.2', '--n-bins', '12', '--epochs', '2',
                 '--lr', '3e-3', '--seed', '0', '--no-progress', '--out', str(ck),
                 '--model-arg', 'finger_layout=stacked']) == 0
    raw = read_raw(ck)
    assert raw['model']['kwargs']['finger_layout'] == 'stacked'
    assert len(raw['layout']['coords']) == 78  # the sensor is still 2 x 39 taxels
    c = load_checkpoint(ck)
    m = c.model
    assert m.n_fingers == 2 and m.s_conv.n_nodes == 39 and m.t_conv.in_channels == 4
    assert torch.equal(m.s_fc1.weight, raw['state_dict']['s_fc1.weight'])
    # crossval passes the option through to every round's model and its checkpoint
    rep_path, ck2 = tmp_path / 'cv.json', tmp_path / 'cv.pt'
    assert main(['crossval', '--bags', str(bags), '--model', 'hybrid_lif_gnn',
                 '--bin-duration', '0.2', '--n-bins', '12', '--epochs', '1', '--splits', '2',
                 '--rounds', '0', '--model-arg', 'finger_layout=stacked', '--json',
                 str(rep_path), '--save-ckpt', str(ck2)]) == 0
    assert json.loads(rep_path.read_text())['model_kwargs'] == {'finger_layout': 'stacked'}
    assert read_raw(ck2)['model']['kwargs']['finger_layout'] == 'stacked'
    # the live engine: random packets of a 78-taxel stream vs offline binning + Alg. 2
    cfg = c.binning
    t0, n = 1_000_000_000, 3000
    rng = np.random.default_rng(5)
    # 13 bins of events: the 12th bin is decided once the stream has passed its end
    ev = make_events(t0 + np.sort(rng.integers(0, 13 * cfg.bin_ns, n)),
                     rng.integers(0, 78, n), rng.integers(0, 2, n))
    x = torch.from_numpy(bin_events(ev, cfg, t0))[None].float()
    assert x.shape == (1, 78, 2, 12)
    with torch.no_grad():
        for p in m.parameters():  # livelier weights: decisions that are not all zero
            p.mul_(3.0)
    offline = m.timestep_scores(x)['time_weighted'][:, 0]
    assert offline[-1].abs().sum() > 0
    ce = eng.ClassifierEngine(m, c.classes, cfg, publish_every=1)
    ce.start(t0)
    got = []
    for pk in np.array_split(ev, 7):
        got += ce.push(pk)
    assert [d.n_bins for d in got] == list(range(1, 13)) and got[-1].final
    np.testing.assert_allclose(np.stack([d.scores for d in got]), offline.numpy(),
                               rtol=1e-5, atol=1e-6)
    assert got[-1].label == c.classes[int(offline[-1].argmax())]
