"""``lsn_ros.snn.srm``: TSRM / LSRM neuron: kernels, recurrence, surrogate, any-axis scan."""
from __future__ import annotations

import math

import pytest
import torch

from lsn_ros.snn import losses
from lsn_ros.snn.neurons import scan
from lsn_ros.snn.srm import (SRM, SRMParameters, SRMState, SlayerSpike, alpha_kernel,
                             psp_kernel, refractory_kernel, spike_pdf, srm_potential,
                             srm_seq, srm_step)

P = SRMParameters()


def _rand_current(*shape, seed=0, scale=25.0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(*shape, generator=g, dtype=torch.float64) * scale


def test_kernel_shapes_match_the_formulas():
    eps = psp_kernel(40, P, dtype=torch.float64)
    eta = refractory_kernel(12, P, dtype=torch.float64)
    assert eps.shape == (40,) and eta.shape == (12,)
    assert eps[0] == 0 and eta[0] == 0                 # causal, no instantaneous response
    assert int(eps.argmax()) == 10 and eps[10] == pytest.approx(1.0)  # peak 1 at tau_sr
    assert int(eta.argmin()) == 1 and eta[1] == pytest.approx(-20.0)  # -scale_ref*theta
    for s in (1, 3, 17):
        assert eps[s] == pytest.approx(s / 10 * math.exp(1 - s / 10))
    assert eta[3] == pytest.approx(-2 * 10 * 3 * math.exp(1 - 3))
    # Ts sets the sampling: kernel of Ts=0.5 at k equals the Ts=1 kernel at k/2
    half = alpha_kernel(21, 10.0, ts=0.5, dtype=torch.float64)
    assert torch.allclose(half[::2], alpha_kernel(11, 10.0, dtype=torch.float64))


def test_two_step_recurrence_worked_by_hand():
    # one input of 100 at step 0, nothing after: u[1] = 100*eps(1) = 24.596 >= 10 fires;
    # u[2] = 100*eps(2) + eta(1) = 44.511 - 20 = 24.511 fires again
    i = torch.tensor([[100.0], [0.0], [0.0]], dtype=torch.float64)
    us, zs, state = [], [], None
    for k in range(3):
        z, state = srm_step(i[k], state, P)
        us.append(float(srm_potential(state, P)))
        zs.append(float(z))
    assert us[0] == 0.0 and zs[0] == 0.0
    assert us[1] == pytest.approx(100 * 0.1 * math.exp(0.9), rel=1e-12)
    assert us[1] == pytest.approx(24.5960311, rel=1e-7)
    assert us[2] == pytest.approx(100 * 0.2 * math.exp(0.8) - 20.0, rel=1e-12)
    assert zs == [0.0, 1.0, 1.0]
    # a smaller input: u[1] = 30*eps(1) = 7.38 < theta: silent at step 1, fires at step 2
    z_seq, _ = scan(srm_step, torch.tensor([[30.0], [0.0], [0.0]], dtype=torch.float64), P)
    assert z_seq.flatten().tolist() == [0.0, 0.0, 1.0]


def test_iir_state_equals_convolution_with_the_kernels():
    n = 60
    i = _rand_current(n, 5, seed=1)
    z, _ = scan(srm_step, i, P)
    eps, eta = psp_kernel(n, P, dtype=torch.float64), refractory_kernel(n, P,
                                                                        dtype=torch.float64)
    for k in range(n):   # explicit sums: u[k] = sum_j eps(k-j) i[j] + sum_j eta(k-j) z[j]
        u = sum(eps[k - j] * i[j] for j in range(k + 1)) + \
            sum(eta[k - j] * z[j] for j in range(k))
        assert torch.equal(z[k], (u >= P.theta).double())


def test_surrogate_is_slayer_exponential_scaled_by_theta():
    u = torch.tensor([10.0, 0.0, 25.0, 7.5], dtype=torch.float64, requires_grad=True)
    o = SlayerSpike.apply(u, 10.0, 10.0, 1.0)
    assert o.tolist() == [1.0, 0.0, 1.0, 0.0]          # u >= theta fires
    (g,) = torch.autograd.grad(o.sum(), u)
    want = 1.0 / 10.0 * torch.exp(-(u.detach() - 10.0).abs() / 10.0)  # tau_pdf = 1 * theta
    assert torch.allclose(g, want)
    assert g[0] == pytest.approx(0.1) and g[1] == pytest.approx(0.1 * math.exp(-1))
    assert torch.allclose(spike_pdf(u.detach(), P), want)
    p2 = P._replace(tau_rho=0.5, scale_rho=3.0)
    assert spike_pdf(torch.tensor(10.0), p2) == pytest.approx(3.0 / 5.0)


def test_refractory_path_is_not_differentiated():
    i = _rand_current(30, 4, seed=2).requires_grad_()
    z, _ = scan(srm_step, i, P)
    (g,) = torch.autograd.grad(z[-1].sum(), i)
    # d z[-1] / d i[j] = pdf(u[-1]) * eps(T-1-j): no path through earlier spikes
    _, st = scan(srm_step, i.detach(), P)
    u_last = srm_potential(st, P)
    eps = psp_kernel(30, P, dtype=torch.float64).flip(0)
    assert torch.allclose(g, spike_pdf(u_last, P) * eps[:, None])


@pytest.mark.parametrize('fused', [True, False])
def test_fused_equals_scanned_step_values_and_gradients(fused):
    i = _rand_current(50, 3, 7, seed=3).requires_grad_()
    weights = torch.rand(50, 3, 7, dtype=torch.float64)
    z_ref, s_ref = scan(srm_step, i, P)
    z, s = srm_seq(i, P, fused=fused)
    assert torch.equal(z, z_ref) and 0.1 < float(z.detach().mean()) < 0.6
    for a, b in zip(s, s_ref):
        assert torch.allclose(a, b, atol=1e-9)
    g_ref, = torch.autograd.grad((z_ref * weights).sum(), i)
    g, = torch.autograd.grad((z * weights).sum(), i)
    assert torch.allclose(g, g_ref, atol=1e-12)


@pytest.mark.parametrize('fused', [True, False])
def test_chunked_streaming_equals_one_full_run(fused):
    i = _rand_current(45, 2, 6, seed=4)
    z_full, s_full = srm_seq(i, P, fused=fused)
    parts, state = [], None
    for a, b in ((0, 7), (7, 8), (8, 30), (30, 45)):
        z, state = srm_seq(i[a:b], P, state, fused=fused)
        parts.append(z)
    assert torch.equal(torch.cat(parts), z_full)
    for a, b in zip(state, s_full):
        assert torch.allclose(a, b, atol=1e-9)
    # single steps (streaming mode) continue a fused chunk exactly
    z0, st = srm_seq(i[:20], P)
    rest = []
    for k in range(20, 45):
        z, st = srm_step(i[k], st, P)
        rest.append(z)
    assert torch.equal(torch.cat([z0, torch.stack(rest)]), z_full)


def test_location_neuron_is_the_time_neuron_on_the_transposed_permuted_input():
    # (N, S, F) with the location axis at dim 1, visited in a custom order
    i = _rand_current(3, 12, 5, seed=5)
    order = [5, 0, 11, 3, 2, 9, 1, 4, 10, 6, 8, 7]
    z_loc, _ = srm_seq(i, P, dim=1, order=order)
    z_loc_scan, _ = scan(srm_step, i, P, dim=1, order=order)
    # the time neuron on the transposed input, in visiting order, put back in index order
    xt = i.transpose(0, 1)[order]                       # (S, N, F) in visiting order
    z_time, _ = srm_seq(xt, P)
    back = torch.empty_like(z_time)
    back[order] = z_time
    assert torch.equal(z_loc, back.transpose(0, 1))
    assert torch.equal(z_loc_scan, z_loc)
    # the order matters (recurrence along locations): natural order differs
    z_nat, _ = srm_seq(i, P, dim=1)
    assert not torch.equal(z_nat, z_loc)


def test_bad_parameters_and_orders_raise():
    with pytest.raises(ValueError, match='theta'):
        SRMParameters(theta=0.0).check()
    with pytest.raises(ValueError, match='permutation'):
        srm_seq(torch.zeros(4, 2), P, order=[0, 1, 1, 3])
    assert isinstance(srm_step(torch.zeros(2), None, P)[1], SRMState)


def test_losses_equations():
    counts = torch.tensor([[3.0, 1.0, 0.0], [0.0, 4.0, 2.0]])
    y = torch.tensor([0, 2])
    # eq. 17: 1/2 sum_k (count - desired)^2, desired 5 at the label, 1 elsewhere; batch mean
    want = 0.5 * (((3 - 5) ** 2 + 0 + 1) + (1 + 9 + 9)) / 2
    assert float(losses.spike_count_loss(counts, y, 5, 1)) == pytest.approx(want)
    # eq. 18 with lambda: counts_time + lam * counts_location
    ct, cl = counts, torch.ones_like(counts)
    assert float(losses.weighted_spike_count_loss(ct, cl, y, 5, 1, lam=0.5)) == \
        pytest.approx(float(losses.spike_count_loss(ct + 0.5, y, 5, 1)))
    # eq. 19: MSE to one-hot (mean like nn.MSELoss, or per-sample squared norm)
    out = torch.tensor([[0.5, 0.0], [0.25, 0.75]])
    yy = torch.tensor([0, 1])
    assert float(losses.mse_one_hot_loss(out, yy)) == pytest.approx(
        (0.25 + 0 + 0.0625 + 0.0625) / 4)
    assert float(losses.mse_one_hot_loss(out, yy, reduction='batchmean')) == \
        pytest.approx((0.25 + 0.125) / 2)
    assert losses.default_count_targets(325) == (150, 5)
    assert losses.default_count_targets(250) == (115, 5)
    assert losses.default_count_targets(156, 156) == (150, 5)
    assert losses.default_count_targets(78, 156) == (75, 5)
    with pytest.raises(ValueError, match='class indices'):
        losses.spike_count_loss(counts, torch.tensor([0, 3]), 5, 1)


def test_module_single_step_mode_equals_multi_step_mode():
    i = _rand_current(25, 2, 3, seed=6)
    multi = SRM(P)(i)
    single = SRM(P, step_mode='s')
    assert torch.equal(torch.stack([single(i[k]) for k in range(25)]), multi)
    single.reset()
    assert single.state is None
    with pytest.raises(ValueError, match='step_mode'):
        SRM(P, step_mode='x')
