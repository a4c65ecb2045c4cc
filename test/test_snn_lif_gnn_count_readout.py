"""``lsn_ros.snn.lif_gnn``: the count readout of the Hybrid_LIF_GNN family
(``count_chunks = W``): off changes nothing, on it starts at the spiking model's output,
trains jointly, and streams exactly as timestep-wise inference."""
from __future__ import annotations

import pytest
import torch

from lsn_ros.snn.registry import build_model, model_from_config

L, C, T, K = 39, 2, 20, 5


def _coords():
    from lsn_ros.data.layout import neutouch
    return neutouch(1).coords.tolist()


def _build(**kw):
    torch.manual_seed(0)
    return build_model('hybrid_lif_gnn', n_locations=L, n_channels=C, n_steps=T,
                       n_classes=K, coords=_coords(), **kw)


def _batch(n=4, rate=0.3, seed=1):
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(n, L, C, T, generator=g) < rate).float(), torch.arange(n) % K


def test_off_by_default_and_zero_at_start():
    """W = 0 builds no readout; W = 4 builds the same spiking layers (same init) and a
    zero readout, so both give the same scores before training."""
    plain, counted = _build(), _build(count_chunks=4)
    assert not plain.has_counts and counted.has_counts
    extra = set(counted.state_dict()) - set(plain.state_dict())
    assert extra == {'c_fc.weight', 'c_fc.bias'}
    assert counted.c_fc.in_features == L * C * 4
    for k, v in plain.state_dict().items():
        assert torch.equal(v, counted.state_dict()[k]), k
    x, _ = _batch()
    with torch.no_grad():
        a, b = plain(x), counted(x)
    assert torch.equal(a.scores, b.scores)
    assert torch.equal(b.branches['counts'], torch.zeros(4, K))
    assert 'counts' not in a.branches


def test_readout_of_chunk_counts_trains_jointly():
    """O3 = A log(1 + counts per chunk) + b is added to the fused output; one Adam step on
    the loss moves the readout and the spiking layers."""
    m = _build(count_chunks=5)
    x, y = _batch(n=6, seed=2)
    with torch.no_grad():
        for p in m.parameters():  # every layer spikes: surrogate gradients everywhere
            p.mul_(4.0)
        m.c_fc.weight.normal_(0, 0.1)
        m.c_fc.bias.normal_(0, 0.1)
        out = m(x)
    counts = x.reshape(6, L, C, 5, T // 5).sum(-1)
    want = torch.log1p(counts).flatten(1) @ m.c_fc.weight.T + m.c_fc.bias
    assert torch.allclose(out.branches['counts'], want, atol=1e-6)
    fused = (out.branches['spatial'] + out.branches['temporal']) / 2
    assert torch.allclose(out.scores, fused + want, atol=1e-6)
    before = {k: v.clone() for k, v in m.state_dict().items()}
    opt = torch.optim.Adam(m.parameters(), lr=1e-2)
    m.loss(m(x), y).backward()
    assert m.c_fc.weight.grad.abs().sum() > 0
    assert m.s_fc3.weight.grad.abs().sum() > 0 and m.t_fc3.weight.grad.abs().sum() > 0
    opt.step()
    assert not torch.equal(before['c_fc.weight'], m.c_fc.weight)
    assert not torch.equal(before['s_fc3.weight'], m.s_fc3.weight)
    assert any(s.name == 'counts.fc' and not s.spiking for s in m.synops_layers())


@pytest.mark.parametrize('W', [1, 3, 7])
def test_streamer_equals_timestepwise_and_full_window(W):
    """At every t the streamed decision equals Alg. 2 on the zero-padded window (the
    counts of the first t bins); at t = T it is the forward pass."""
    m = _build(count_chunks=W).double()
    with torch.no_grad():
        for p in m.parameters():
            p.mul_(4.0)
        m.c_fc.weight.normal_(0, 0.3)
        m.c_fc.bias.normal_(0, 0.3)
    x, _ = _batch(n=2, seed=4)
    x = x.double()
    with torch.no_grad():
        full = m(x)
    ts = m.timestep_scores(x, method='recompute')
    assert set(ts) == {'spatial', 'temporal', 'counts', 'hybrid', 'time_weighted'}
    assert torch.allclose(ts['hybrid'][-1], full.scores)
    assert torch.allclose(ts['counts'][-1], full.branches['counts'])
    assert torch.allclose(ts['time_weighted'][-1], full.scores)  # zeta = 2, t = T
    t = 7
    xt = torch.zeros_like(x)
    xt[..., :t] = x[..., :t]
    with torch.no_grad():
        lit = m.running_output(m(xt), t)
    for k in ts:
        assert torch.allclose(ts[k][t - 1], lit.branches[k]), k
    st = m.streamer(batch_size=2)
    for t in range(T):
        r = st.step(x[..., t])
        for k in ts:
            assert torch.allclose(r.branches[k], ts[k][t]), (t, k)
        assert torch.allclose(r.scores, ts['time_weighted'][t])
    ts2 = m.timestep_scores(x)
    for k in ts:
        assert torch.allclose(ts2[k], ts[k]), k


def test_config_round_trip_and_bad_values():
    m = _build(count_chunks=4)
    m2 = model_from_config(m.config)
    m2.load_state_dict(m.state_dict())
    assert m2.has_counts and m2.c_fc.in_features == L * C * 4
    for bad in (-1, 2.5):
        with pytest.raises(ValueError, match='count_chunks'):
            _build(count_chunks=bad)
