"""``lsn_ros.snn.neurons``: LIF neurons and the generic scan: hand-worked recurrence, surrogate
gradient, fused == reference, location neuron == time neuron on transposed / permuted input,
streaming."""
from __future__ import annotations

from typing import NamedTuple

import pytest
import torch

from lsn_ros.snn.neurons import (LIF, LIFParameters, LIFState, lif_seq, lif_step, scan,
                                 spike_fn)


def test_two_step_recurrence_by_hand():
    p = LIFParameters(u_th=0.5, decay=0.2, a=0.5)
    # neuron 0: 0.3 -> v1 = 0.3 (no spike), v2 = 0.2*0.3 + 0.45 = 0.51 (spike)
    # neuron 1: 0.6 -> v1 = 0.6 (spike), v2 = 0.2*0.6*(1-1) + 0.4 = 0.4 (reset, no spike)
    # neuron 2: 0.5 -> v1 = 0.5 (spike: u >= u_th), v2 = 0 + 0.1 = 0.1
    i_seq = torch.tensor([[[0.3, 0.6, 0.5]], [[0.45, 0.4, 0.1]]])  # (T=2, N=1, 3)
    z1, s1 = lif_step(i_seq[0], None, p)
    assert z1.tolist() == [[0.0, 1.0, 1.0]]
    z2, s2 = lif_step(i_seq[1], s1, p)
    assert torch.allclose(s2.v, torch.tensor([[0.51, 0.4, 0.1]]))
    assert z2.tolist() == [[1.0, 0.0, 0.0]]
    for fused in (True, False):
        z, st = lif_seq(i_seq, p, fused=fused)
        assert z.tolist() == [[[0.0, 1.0, 1.0]], [[1.0, 0.0, 0.0]]]
        assert torch.allclose(st.v, s2.v)


def test_rectangular_surrogate_gradient_values():
    p = LIFParameters(u_th=0.5, decay=0.2, a=0.5)
    v = torch.tensor([-0.1, 0.0, 0.01, 0.5, 0.99, 1.0, 1.2], requires_grad=True)
    z = spike_fn(v, p)
    assert z.tolist() == [0, 0, 0, 1, 1, 1, 1]
    z.sum().backward()
    # slope 1 strictly inside |v - 0.5| < 0.5, else 0
    assert v.grad.tolist() == [0, 0, 1, 1, 1, 0, 0]


def test_fused_equals_scan_values_and_gradients():
    torch.manual_seed(0)
    p = LIFParameters(u_th=0.5, decay=0.3, a=0.4)
    x = torch.rand(30, 4, 5) * 0.8
    x1 = x.clone().requires_grad_(True)
    x2 = x.clone().requires_grad_(True)
    w = torch.randn(30, 4, 5)
    z1, s1 = lif_seq(x1, p, fused=True)
    z2, s2 = scan(lif_step, x2, p)
    assert torch.equal(z1, z2)
    ((z1 * w).sum() + s1.v.sum()).backward()
    ((z2 * w).sum() + s2.v.sum()).backward()
    assert torch.allclose(x1.grad, x2.grad, atol=1e-6)
    assert x1.grad.abs().sum() > 0


@pytest.mark.parametrize('fused', [True, False])
def test_location_neuron_equals_time_neuron_on_transposed_permuted_input(fused):
    torch.manual_seed(1)
    p = LIFParameters()
    L, N, F = 39, 3, 7
    x = torch.rand(N, L, F)  # location neuron scans dim 1 (L)
    order = torch.randperm(L)
    z_loc, _ = lif_seq(x, p, dim=1, order=order, fused=fused)
    # time neuron on the transposed input, visited in that order = natural order of x[:, order]
    x_t = x[:, order].transpose(0, 1)  # (L', N, F), L' in visiting order
    z_time, _ = lif_seq(x_t, p, dim=0, fused=fused)
    assert torch.equal(z_loc[:, order], z_time.transpose(0, 1))
    # and a different order gives a different result (the order matters)
    z_nat, _ = lif_seq(x, p, dim=1, fused=fused)
    assert not torch.equal(z_nat, z_loc)


def test_bad_order_raises():
    with pytest.raises(ValueError, match='permutation'):
        lif_seq(torch.rand(2, 4, 3), dim=1, order=[0, 1, 1, 2])
    with pytest.raises(ValueError, match="step_mode"):
        LIF(step_mode='x')


def test_streaming_chunks_and_single_step_equal_full_run():
    torch.manual_seed(2)
    x = torch.rand(40, 2, 6)
    full, _ = lif_seq(x, LIFParameters())
    # chunk by chunk, state carried
    state, outs = None, []
    for chunk in x.split([7, 13, 1, 19]):
        z, state = lif_seq(chunk, LIFParameters(), state)
        outs.append(z)
    assert torch.equal(torch.cat(outs), full)
    # single-step module (the ROS callback mode)
    cell = LIF(step_mode='s')
    assert torch.equal(torch.stack([cell(x[t]) for t in range(40)]), full)
    cell.reset()
    assert torch.equal(cell(x[0]), full[0])


class _CounterState(NamedTuple):
    acc: torch.Tensor
    n: int


def test_scan_generic_tuple_state_and_tuple_output():
    def step(x, state, p):
        acc = x if state is None else state.acc * p + x
        return (acc, -acc), _CounterState(acc, 0 if state is None else state.n + 1)

    x = torch.arange(12.0).reshape(3, 4)  # scan dim 1 (4 positions)
    (a, b), st = scan(step, x, 0.5, dim=1, order=[3, 2, 1, 0])
    assert st.n == 3
    # visiting 3,2,1,0: acc3 = x3, acc2 = .5 x3 + x2, ...
    assert torch.allclose(a[:, 3], x[:, 3])
    assert torch.allclose(a[:, 2], 0.5 * x[:, 3] + x[:, 2])
    assert torch.allclose(b, -a)
    assert isinstance(st, _CounterState) and isinstance(LIFState(a, b), LIFState)


@pytest.mark.parametrize('act', ['linear', 'elu', 'leaky_relu'])
def test_recurrent_unit_fused_equals_scan(act):
    from lsn_ros.snn.neurons import RecurrentParameters, recurrent_seq
    torch.manual_seed(3)
    p = RecurrentParameters(decay=0.3, activation=act)
    x = torch.randn(6, 12, 3)  # scan over dim 1 (12 positions) in a random order
    order = torch.randperm(12)
    x1, x2 = x.clone().requires_grad_(True), x.clone().requires_grad_(True)
    w = torch.randn(6, 12, 3)
    o1 = recurrent_seq(x1, p, dim=1, order=order)
    o2 = recurrent_seq(x2, p, dim=1, order=order, fused=False)
    assert torch.allclose(o1, o2, atol=1e-6)
    (o1 * w).sum().backward()
    (o2 * w).sum().backward()
    assert torch.allclose(x1.grad, x2.grad, atol=1e-5)
    # by hand, first two visited positions: v0 = x0, v1 = 0.3 x0 + x1 (linear)
    if act == 'linear':
        a, b = order[0], order[1]
        assert torch.allclose(o1[:, b], 0.3 * x[:, a] + x[:, b], atol=1e-6)
    with pytest.raises(ValueError, match='activation'):
        recurrent_seq(x, RecurrentParameters(activation='tanh'))


def test_membranes_integrate_in_float32_under_bf16_autocast():
    """Mixed precision: the linear map runs in bfloat16, the LIF potential in float32."""
    torch.manual_seed(3)
    lin = torch.nn.Linear(16, 8)
    x = (torch.rand(20, 4, 16) < 0.3).float()
    with torch.autocast('cpu', dtype=torch.bfloat16):
        i = lin(x)
        z, st = lif_seq(i, LIFParameters())
    assert i.dtype == torch.bfloat16
    assert z.dtype == torch.float32 and st.v.dtype == torch.float32
    z_ref, st_ref = lif_seq(i.float(), LIFParameters())
    assert torch.equal(z, z_ref) and torch.equal(st.v, st_ref.v)
