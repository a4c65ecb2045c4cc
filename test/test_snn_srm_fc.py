"""``lsn_ros.snn.srm_fc``: Hybrid_SRM_FC and its branches on the shared model API."""
from __future__ import annotations

import pytest
import torch

from lsn_ros.snn import graphs, losses
from lsn_ros.snn.registry import build_model, model_from_config
from lsn_ros.snn.srm_fc import time_weight
from lsn_ros.recipe import make_optimizer

NAMES = ('hybrid_srm_fc', 'tactile_snn', 'location_tactile_snn')
L, C, K = 39, 2, 3


def _batch(n=6, T=20, density=0.2, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(n, L, C, T, generator=g) < density).float()
    return x, torch.arange(n) % K


def _model(name, T=20, seed=0, **kw):
    torch.manual_seed(seed)
    return build_model(name, n_locations=L, n_channels=C, n_steps=T, n_classes=K, **kw)


@pytest.mark.parametrize('name', NAMES)
def test_forward_shapes_scores_are_spike_counts_and_config_round_trip(name):
    x, _ = _batch()
    m = _model(name, location_order='whorl')
    out = m(x)
    assert out.scores.shape == (6, K)
    assert torch.equal(out.scores, out.scores.round()) and float(out.scores.detach().min()) >= 0
    if name == 'hybrid_srm_fc':
        assert set(out.branches) == {'tsrm', 'lsrm'}
        assert torch.equal(out.scores, out.branches['tsrm'] + out.branches['lsrm'])
        assert out.extra['o1'].shape == (20, 6, K) and out.extra['o2'].shape == (L * C, 6, K)
        assert out.spikes['lsrm.fc1'].shape == (L * C, 6, m.DEFAULT_HIDDEN)
    m2 = model_from_config(m.config)
    m2.load_state_dict(m.state_dict())
    assert torch.equal(m2(x).scores, out.scores)
    assert m.predict(x).shape == (6,)
    with pytest.raises(ValueError, match=r'\(N, L=39, C=2, T=20\)'):
        m(torch.zeros(2, L, C, 21))


@pytest.mark.parametrize('name', NAMES)
def test_one_training_step_lowers_the_loss_on_a_fixed_batch(name):
    x, y = _batch(n=8, T=24, density=0.3, seed=1)
    m = _model(name, T=24, seed=1)
    assert m.TRAIN_DEFAULTS['optimizer'] == 'rmsprop'
    opt = make_optimizer(m.parameters(), dict(m.TRAIN_DEFAULTS))
    before = m.loss(m(x), y)
    opt.zero_grad()
    before.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in m.parameters())
    opt.step()
    with torch.no_grad():
        after = m.loss(m(x), y)
    assert float(after) < float(before.detach())


def test_hybrid_loss_is_eq18_with_lambda():
    x, y = _batch()
    m = _model('hybrid_srm_fc', lam=0.5, target_true=12, target_false=2)
    out = m(x)
    c1, c2 = out.extra['o1'].sum(0), out.extra['o2'].sum(0)
    want = losses.spike_count_loss(c1 + 0.5 * c2, y, 12, 2)
    assert float(m.loss(out, y).detach()) == pytest.approx(float(want.detach()))
    # defaults scale with T
    assert (m.target_true, m.target_false) == (12.0, 2.0)
    assert _model('tactile_snn', T=325).target_true == 150
    # the published 150 / 5 scaled to each output's window: 78 locations of 156, 325 + 78
    assert _model('location_tactile_snn', T=325).target_true == 75
    assert _model('hybrid_srm_fc', T=325).target_true == round(150 * 403 / 481)


def test_prefix_loss_is_eq18_on_each_zero_padded_prefix_with_its_gradient():
    """The prefix loss equals eq. 18 computed by running the model on the window cut after
    each labelled prefix (the rest zero), targets scaled by the outputs that prefix has,
    averaged over the labelled (sample, prefix) pairs: value and weight gradients."""
    x, _ = _batch(n=4, T=20, density=0.3, seed=5)
    x = x.double()
    y = torch.full((4, 20), -1, dtype=torch.long)
    y[:, [9, 14, 19]] = torch.tensor([[0, 1, 2], [2, 2, 2], [1, 0, 1], [0, 0, 1]])
    y[1, 14] = -1                                  # an unlabelled (ambiguous) prefix
    m = _model('hybrid_srm_fc', lam=0.5, target_true=12, target_false=2, weight_scale=40.0)
    m = m.double()
    m.step_loss = 'prefix'
    got = m.loss(m(x), y)
    got.backward()
    g_got = [p.grad.clone() for p in m.parameters()]
    m.zero_grad()
    terms = []
    for n in range(4):
        for t in range(1, 21):
            if y[n, t - 1] < 0:
                continue
            xp = x[n:n + 1].clone()
            xp[..., t:] = 0
            o = m(xp)
            c = o.extra['o1'][:t].sum(0) + 0.5 * o.extra['o2'].sum(0)
            share = (t + L * C) / (20 + L * C)
            terms.append(losses.spike_count_loss(c, y[n:n + 1, t - 1], 12 * share, 2 * share))
    want = torch.stack(terms).mean()
    want.backward()
    assert len(terms) == 11 and float(want.detach()) > 0
    assert float(got.detach()) == pytest.approx(float(want.detach()), rel=1e-12)
    for a, b in zip(g_got, (p.grad for p in m.parameters())):
        assert b.abs().sum() > 0
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-9)


def test_prefix_loss_refuses_what_it_cannot_use():
    """Labels of another shape, a batch without a labelled prefix, SLAYER's scale, and the
    option on a model that has it not (one branch; LIF-GNN takes 'steps' instead)."""
    from lsn_ros.recipe import apply_train_options
    x, y = _batch(n=3, T=20)
    m = _model('hybrid_srm_fc')
    apply_train_options(m, {'step_loss': 'prefix'})
    assert m.step_loss == 'prefix'
    out = m(x)
    with pytest.raises(ValueError, match=r'labels \(N, T\) = \(3, 20\)'):
        m.loss(out, y)
    with pytest.raises(ValueError, match='no prefix of the batch is labelled'):
        m.loss(out, torch.full((3, 20), -1))
    m.loss_scale = 'slayer'
    with pytest.raises(ValueError, match="loss_scale 'paper'"):
        m.loss(out, torch.zeros(3, 20, dtype=torch.long))
    for name, kw in (('tactile_snn', {}), ('location_tactile_snn', {})):
        with pytest.raises(ValueError, match="step_loss 'prefix' is not an option"):
            apply_train_options(_model(name, **kw), {'step_loss': 'prefix'})
    from lsn_ros.snn.registry import model_class
    lif = model_class('hybrid_lif_gnn')     # refused before anything is set on it
    with pytest.raises(ValueError, match="it takes \\('window', 'steps'\\)"):
        apply_train_options(lif, {'step_loss': 'prefix'})


@pytest.mark.parametrize('name', NAMES)
def test_timestep_scores_equal_literal_alg1_and_full_at_T(name):
    x, _ = _batch(n=3, T=20, density=0.4, seed=2)
    m = _model(name, seed=3, location_order='arch', weight_scale=20).double()
    x = x.double()
    ts = m.timestep_scores(x)
    key = 'time_weighted' if name == 'hybrid_srm_fc' else 'hybrid'
    for t in range(1, 21):   # Alg. 1 literally: zero-pad, run, count
        xt = torch.zeros_like(x)
        xt[..., :t] = x[..., :t]
        out = m(xt)
        run = m.running_output(out, t)
        assert torch.equal(ts[key][t - 1], run.scores)
        if name == 'hybrid_srm_fc':
            assert torch.equal(ts['tsrm'][t - 1], out.extra['o1'][:t].sum(0))
            assert torch.equal(ts['lsrm'][t - 1], out.branches['lsrm'])
    assert torch.equal(ts['hybrid'][-1], m(x).scores)
    assert ts['hybrid'][-1].abs().sum() > 0   # not a silent network


@pytest.mark.parametrize('name', NAMES)
def test_incremental_streamer_equals_timestep_scores(name):
    x, _ = _batch(n=2, T=20, density=0.4, seed=3)
    m = _model(name, seed=3, location_order='random', order_seed=4,
               weight_scale=20).double()
    x = x.double()
    ts = m.timestep_scores(x)
    key = 'time_weighted' if name == 'hybrid_srm_fc' else 'hybrid'
    s = m.streamer(batch_size=2)
    for t in range(20):
        out = s.step(x[..., t])
        assert torch.equal(out.scores, ts[key][t])
        if name == 'hybrid_srm_fc':
            for b in ('tsrm', 'lsrm', 'hybrid'):
                assert torch.equal(out.branches[b], ts[b][t])
    with pytest.raises(ValueError, match='window full'):
        s.step(x[..., 0])
    s.reset()
    assert torch.equal(s.step(x[..., 0]).scores, ts[key][0])
    with pytest.raises(ValueError, match='expected frame'):
        s.step(torch.zeros(3, L, C, dtype=torch.float64))


def test_time_weight_eq20():
    assert time_weight(20, 20, 10.0) == pytest.approx(0.5)
    assert time_weight(1, 20, 10.0) == pytest.approx(1 / (1 + torch.e ** (10 * 0.95)))
    assert time_weight(5, 20, 2.0) > time_weight(5, 20, 10.0)


def test_location_order_equals_permuted_taxels_with_polarities_adjacent():
    x, _ = _batch(n=4, T=20, density=0.3, seed=5)
    arch = _model('location_tactile_snn', seed=5, location_order='arch').double()
    loop = _model('location_tactile_snn', seed=5, location_order='loop').double()
    loop.load_state_dict(arch.state_dict())
    order = graphs.location_order('arch', L)
    x = x.double()
    out_arch, out_loop = arch(x), loop(x)
    assert torch.equal(out_arch.scores, loop(x[:, order]).scores)  # same taxel-major visit
    assert not torch.equal(out_arch.scores, out_loop.scores)       # the order matters
    sites = arch.site_order.tolist()
    assert sites[:4] == [2 * order[0], 2 * order[0] + 1, 2 * order[1], 2 * order[1] + 1]


def test_two_fingers_order_is_applied_per_finger():
    m = build_model('hybrid_srm_fc', n_locations=78, n_channels=2, n_steps=10, n_classes=2,
                    location_order='whorl')
    sites = m.site_order.tolist()
    one = graphs.location_order('whorl', 39)
    assert sites[78:80] == [2 * (39 + one[0]), 2 * (39 + one[0]) + 1]
    assert sorted(sites) == list(range(156))
    out = m(torch.zeros(1, 78, 2, 10))
    assert out.scores.shape == (1, 2) and float(out.scores.detach().sum()) == 0.0


def test_synops_layers_describe_both_branches():
    m = _model('hybrid_srm_fc')
    layers = {s.name: s for s in m.synops_layers()}
    assert layers['tsrm.fc1'].c == L * C and layers['tsrm.fc1'].steps == 20
    assert layers['lsrm.fc1'].c == 20 and layers['lsrm.fc1'].steps == L * C
    assert layers['lsrm.fc2'].axis == 'location' and layers['lsrm.fc2'].input == 'lsrm.fc1'
    out = m(_batch()[0])
    assert all(s.input in out.spikes for s in layers.values())


@pytest.mark.parametrize('name', NAMES)
def test_naive_per_step_reference_equals_the_model_values_and_gradients(name):
    from lsn_ros.bench.naive_srm import naive_forward
    x, y = _batch(n=2, T=12, density=0.4, seed=6)
    m = _model(name, T=12, seed=6, location_order='whorl', weight_scale=20).double()
    x = x.double()
    fast, slow = m(x), naive_forward(m, x)
    assert torch.equal(fast.scores, slow.scores) and float(fast.scores.detach().sum()) > 0
    for k in fast.spikes:
        assert torch.equal(fast.spikes[k], slow.spikes[k]), k
    g_fast = torch.autograd.grad(m.loss(fast, y), list(m.parameters()))
    g_slow = torch.autograd.grad(m.loss(slow, y), list(m.parameters()))
    for a, b in zip(g_fast, g_slow):
        assert torch.allclose(a, b, rtol=1e-9, atol=1e-9)


@pytest.fixture(params=['native', 'python'])
def neuron_loops(request, monkeypatch):
    """Run a test with the native kernels (when built) and with the Python loops."""
    from lsn_ros.snn import native
    if request.param == 'native' and not native.available():
        pytest.skip(f'native kernels unavailable: {native.status()}')
    if request.param == 'python':
        monkeypatch.setattr(native, 'usable', lambda *t: False)
    return request.param


@pytest.mark.parametrize('name', ('hybrid_srm_fc', 'tactile_snn'))
def test_lazy_streamer_equals_timestep_scores_at_every_decision_slip_config(name,
                                                                            neuron_loops):
    """The slip configuration (78 taxels x 2 polarities, T = 150): bins fed with update()
    only, the running output asked for every 10 bins (as SlipEngine decides) equals Alg. 1
    at that t, float64, for both samples of a batch; the scan runs once per decision."""
    T, stride = 150, 10
    torch.manual_seed(7)
    m = build_model(name, n_locations=78, n_channels=2, n_steps=T, n_classes=2,
                    location_order='loop', weight_scale=20).double().eval()
    g = torch.Generator().manual_seed(8)
    x = (torch.rand(2, 78, 2, T, generator=g) < 0.08).double()
    ts = m.timestep_scores(x)
    key = 'time_weighted' if name == 'hybrid_srm_fc' else 'hybrid'
    assert ts[key][-1].sum() > 0 and ts['hybrid'].std(0).sum() > 0   # outputs move in t
    if name == 'hybrid_srm_fc':
        assert ts['lsrm'][-1].sum() > 0 and ts['lsrm'].std(0).sum() > 0
    s = m.streamer(batch_size=2)
    with pytest.raises(ValueError, match='no bin fed'):
        s.output()
    for t in range(1, T + 1):
        s.update(x[..., t - 1])
        if t % stride == 0 or t == 1:
            out = s.output()
            assert s.output() is out                                # computed once per bin
            assert torch.equal(out.scores, ts[key][t - 1]), t
            if name == 'hybrid_srm_fc':
                for b in ('tsrm', 'lsrm', 'hybrid'):
                    assert torch.equal(out.branches[b], ts[b][t - 1]), (b, t)
    s.reset()
    assert torch.equal(s.step(x[..., 0]).scores, ts[key][0])


def test_lazy_streamer_outputs_are_not_aliased_to_its_state(neuron_loops):
    """An output handed out stays what it was when later bins arrive (in-place state)."""
    m = _model('hybrid_srm_fc', seed=3, weight_scale=20).double()
    x, _ = _batch(n=1, T=20, density=0.4, seed=3)
    s = m.streamer(1)
    first = [s.step(x[..., t].double()) for t in range(20)]
    ts = m.timestep_scores(x.double())
    for t, out in enumerate(first):
        assert torch.equal(out.branches['tsrm'], ts['tsrm'][t])
        assert torch.equal(out.scores, ts['time_weighted'][t])


@pytest.fixture
def one_thread():
    """Small per-bin torch ops on a loaded 2-core machine: one intra-op thread (as live)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def test_native_and_torch_streamers_agree_in_float32(one_thread):
    """The live dtype: the native LSRM scan (IIR PSP) and the torch path the streamer ran
    before (Toeplitz PSP, at every bin) round differently, so spike counts could differ
    where a potential sits within rounding of the threshold; on this input they agree at
    every bin."""
    from lsn_ros.snn import native
    if not native.available():
        pytest.skip(native.status())
    torch.manual_seed(9)
    m = build_model('hybrid_srm_fc', n_locations=78, n_channels=2, n_steps=150,
                    n_classes=2, weight_scale=20).eval()
    x = (torch.rand(1, 78, 2, 150, generator=torch.Generator().manual_seed(9)) < 0.08)
    x = x.float()
    nat, ref = m.streamer(1), m.streamer(1)
    ref.use_native = False
    ref.reset()
    assert nat._native and not ref._native
    for t in range(150):
        a, b = nat.step(x[..., t]), ref.step(x[..., t])
        assert torch.equal(a.scores, b.scores), t
        assert torch.equal(a.branches['lsrm'], b.branches['lsrm']), t
    assert a.branches['lsrm'].sum() > 0 and a.branches['tsrm'].sum() > 0


def _slip_model(seed: int, dtype=torch.float64):
    torch.manual_seed(seed)
    return build_model('hybrid_srm_fc', n_locations=78, n_channels=2, n_steps=40,
                       n_classes=2, hidden=64, weight_scale=20).to(dtype).eval()


def test_window_scorer_is_the_full_window_decision_natively_and_batch_free(one_thread):
    """The live slip engine's whole-window decision: in float64 the native call (IIR PSP,
    sparse sums) gives exactly ``running_output(forward(x), T)`` on windows of every
    density, and a sample's scores are bitwise the same alone or in any batch."""
    from lsn_ros.snn import native
    if not native.available():
        pytest.skip(native.status())
    m = _slip_model(11)
    score = m.window_scorer()
    g = torch.Generator().manual_seed(12)
    x = torch.cat([(torch.rand(16, 78, 2, 40, generator=g) < d).double()
                   for d in (0.0, 0.02, 0.08, 0.3)])
    want = m.running_output(m(x), 40).scores
    got = score(x)
    assert torch.equal(got, want)
    assert want[16:].std() > 0 and want[16:].sum() > 0     # spikes, and they vary
    alone = torch.cat([score(x[i:i + 1]) for i in range(len(x))])
    assert torch.equal(alone, got)
    assert torch.equal(torch.cat([score(x[:5]), score(x[5:])]), got)


def test_window_scorer_in_float32_agrees_with_the_forward_and_falls_back(one_thread,
                                                                         monkeypatch):
    """float32 (the live dtype): the native path rounds differently from the Toeplitz
    forward, on these windows never by a decision; without the kernels, or with a
    non-finite weight (zeros could not be skipped), the scorer is the forward itself."""
    from lsn_ros.snn import native
    if not native.available():
        pytest.skip(native.status())
    m = _slip_model(13, torch.float32)
    g = torch.Generator().manual_seed(14)
    x = (torch.rand(64, 78, 2, 40, generator=g) < 0.06).float()
    want = m.running_output(m(x), 40).scores
    got = m.window_scorer()(x)
    assert torch.equal(got.argmax(1), want.argmax(1))
    assert (got - want).abs().max() <= 1.0
    monkeypatch.setattr(native, 'usable', lambda *t: False)
    assert torch.equal(m.window_scorer()(x), want)
    monkeypatch.undo()
    with torch.no_grad():
        m.tsrm.fc2.weight[0, 0] = float('inf')
    assert torch.equal(m.window_scorer()(x), m.running_output(m(x), 40).scores)
    with pytest.raises(ValueError, match='expected x of shape'):
        m.window_scorer()(x[..., :39])
