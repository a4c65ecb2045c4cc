r"""The SRM neuron (TSRM / LSRM of Kang et al., eqs. 1-4, 11-12), SLAYER flavour.

One pure step function, :func:`srm_step`, scanned along any axis by
:func:`lsn_ros.snn.neurons.scan`: along time it is the **TSRM** neuron (eqs. 1, 2, 11),
along the location axis in a location order it is the **LSRM** neuron (eqs. 3, 4, 12).
:func:`srm_seq` is the multi-step entry point (fused fast path, tested equal to the scan).

Membrane potential (eq. 2 / 4 / 11 / 12) with ``nu`` = t (TSRM) or l (LSRM):

.. math::
    u[\nu] = \sum_{\nu^f < \nu} \eta(\nu - \nu^f)
             + \sum_j w_j \sum_{s \le \nu} \varepsilon(\nu - s)\, x_j[s], \qquad
    o[\nu] = H(u[\nu] - \theta)

with the SRM-alpha kernels sampled every ``Ts`` (SLAYER ``_calculateAlphaKernel``):

.. math::
    \varepsilon(s) = \frac{s}{\tau_{sr}} e^{1 - s/\tau_{sr}}, \qquad
    \eta(s) = -\mathrm{scale_{ref}}\,\theta\,\frac{s}{\tau_{ref}} e^{1 - s/\tau_{ref}}.

Both kernels are ``c * k * a**k`` sequences (``k = s / Ts``), i.e. the impulse response of
an exact 2nd-order IIR filter: with ``a = exp(-Ts / tau)``,
``h[k] = a h[k-1] + x[k]`` and ``g[k] = a (g[k-1] + h[k-1])`` give
``g[k] = sum_j (k - j) a**(k - j) x[j]``, so ``psp = c * g`` with ``c = e Ts / tau`` equals
convolution with the (untruncated) kernel. The state of one neuron is therefore four
tensors (:class:`SRMState`): ``(h, g)`` for the incoming PSP, ``(hr, gr)`` for the
refractory response to the neuron's own spikes.

What follows SLAYER (slayerPytorch ``src/slayer.py`` ``_spikeFunction`` and
``src/cuda/spikeKernels.cu`` ``getSpikesKernel``, as used by VT-SNN and
pkang2017/TactileLocNeurons):

* a spike when ``u >= theta``; the refractory kernel is added to the potential of the
  following steps (``eta(0) = 0``); spike values are 0/1 here (SLAYER's are ``1/Ts`` but its
  PSP multiplies by ``Ts``, so the potentials are the same);
* surrogate gradient ``dO/du = scale_rho / tau_pdf * exp(-|u - theta| / tau_pdf)`` with
  ``tau_pdf = tau_rho * theta`` ("needs to be scaled by theta" in slayerPytorch), evaluated
  at the potential *including* the refractory response;
* the refractory path is not differentiated (SLAYER's ``getSpikes`` is a CUDA kernel
  outside autograd; its backward is ``grad * pdf(u)`` only).

One difference: SLAYER truncates each kernel where ``|value| < 0.01`` (after ``tau``); the
IIR state here is the untruncated kernel (the tail it drops is below 0.01 per input spike).
"""
from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import torch
from torch import Tensor

from . import native
from .neurons import _membrane_dtype, check_order, scan

__all__ = ['SRM', 'SRMParameters', 'SRMState', 'SlayerSpike', 'alpha_kernel', 'psp_kernel',
           'refractory_kernel', 'srm_step', 'srm_seq', 'srm_potential', 'spike_pdf']


class SRMParameters(NamedTuple):
    """SRM-alpha neuron parameters; defaults as published for Hybrid_SRM_FC / VT-SNN
    (TactileLocNeurons ``network_config/*.yml``: SRMALPHA, theta 10, tauSr 10, tauRef 1,
    scaleRef 2, tauRho 1, scaleRho 1, Ts 1).

    Attributes:
        theta: firing threshold ``u_th``.
        tau_sr: time (location) constant of the incoming kernel ``epsilon``.
        tau_ref: constant of the refractory kernel ``eta``.
        scale_ref: refractory scale, relative to ``theta``.
        tau_rho: surrogate-gradient width, relative to ``theta``.
        scale_rho: surrogate-gradient scale.
        ts: sampling step ``Ts`` of the kernels (bins are ``Ts`` apart).
    """

    theta: float = 10.0
    tau_sr: float = 10.0
    tau_ref: float = 1.0
    scale_ref: float = 2.0
    tau_rho: float = 1.0
    scale_rho: float = 1.0
    ts: float = 1.0

    def check(self) -> 'SRMParameters':
        """Return self; raise ``ValueError`` on a non-positive constant."""
        for name in ('theta', 'tau_sr', 'tau_ref', 'tau_rho', 'ts'):
            if not getattr(self, name) > 0:
                raise ValueError(f'SRMParameters.{name} must be > 0, got {getattr(self, name)}')
        return self


class SRMState(NamedTuple):
    """SRM neuron state after a step, every field ``(N, *)``.

    Attributes:
        h: first IIR stage of the PSP, ``sum_j a**(k-j) i[j]``.
        g: second stage; the PSP is ``c * g`` (``= sum_j eps(k - j) i[j]``).
        hr: first stage of the refractory filter on the neuron's own spikes.
        gr: second stage; the refractory response is ``c_ref * gr``.
    """

    h: Tensor
    g: Tensor
    hr: Tensor
    gr: Tensor


def _consts(p: SRMParameters) -> tuple[float, float, float, float]:
    """``(a, c, a_ref, c_ref)``: kernel ``c * k * a**k`` for epsilon and eta."""
    a = math.exp(-p.ts / p.tau_sr)
    c = math.e * p.ts / p.tau_sr
    ar = math.exp(-p.ts / p.tau_ref)
    cr = -p.scale_ref * p.theta * math.e * p.ts / p.tau_ref
    return a, c, ar, cr


def alpha_kernel(n: int, tau: float, mult: float = 1.0, ts: float = 1.0, *,
                 dtype: torch.dtype = torch.float32) -> Tensor:
    """``(n,)`` samples ``mult * s/tau * exp(1 - s/tau)`` at ``s = 0, Ts, ..., (n-1) Ts``
    (SLAYER ``_calculateAlphaKernel`` without its truncation)."""
    s = torch.arange(n, dtype=torch.float64) * ts
    return (mult * s / tau * torch.exp(1.0 - s / tau)).to(dtype)


def psp_kernel(n: int, p: SRMParameters = SRMParameters(), **kw) -> Tensor:
    """``(n,)`` incoming spike response kernel ``epsilon`` (eqs. 2, 11, 12)."""
    return alpha_kernel(n, p.tau_sr, 1.0, p.ts, **kw)


def refractory_kernel(n: int, p: SRMParameters = SRMParameters(), **kw) -> Tensor:
    """``(n,)`` refractory kernel ``eta`` (eqs. 2, 11, 12), ``-scale_ref * theta`` at its
    peak ``s = tau_ref``."""
    return alpha_kernel(n, p.tau_ref, -p.scale_ref * p.theta, p.ts, **kw)


def spike_pdf(u: Tensor, p: SRMParameters) -> Tensor:
    """SLAYER's surrogate ``dO/du = scale_rho/tau_pdf * exp(-|u - theta|/tau_pdf)``,
    ``tau_pdf = tau_rho * theta``."""
    tau = p.tau_rho * p.theta
    return p.scale_rho / tau * torch.exp(-(u - p.theta).abs() / tau)


class SlayerSpike(torch.autograd.Function):
    """``o = H(u - theta)`` (``u >= theta`` fires) with SLAYER's exponential surrogate."""

    @staticmethod
    def forward(ctx, u: Tensor, theta: float, tau_pdf: float, scale_rho: float
                ) -> Tensor:  # noqa: D102
        ctx.save_for_backward(u)
        ctx.consts = (theta, tau_pdf, scale_rho)
        return (u >= theta).to(u.dtype)

    @staticmethod
    def backward(ctx, grad: Tensor):  # noqa: D102
        (u,) = ctx.saved_tensors
        theta, tau, scale = ctx.consts
        return grad * (scale / tau * torch.exp(-(u - theta).abs() / tau)), None, None, None


def _zero_state(i: Tensor) -> SRMState:
    z = torch.zeros_like(i)
    return SRMState(z, z, z, z)


def srm_step(i: Tensor, state: SRMState | None, p: SRMParameters = SRMParameters()
             ) -> tuple[Tensor, SRMState]:
    r"""One SRM step (eqs. 11 / 12) with explicit state; the unit :func:`scan` runs.

    .. math::
        g &\leftarrow a (g + h), \quad h \leftarrow a h + i, \quad
        g_r \leftarrow a_r (g_r + h_r) \\
        u &= c\, g + c_r\, g_r, \quad o = H(u - \theta), \quad
        h_r \leftarrow a_r h_r + o

    Args:
        i: ``(N, *)`` synaptic input ``sum_j w_ij x_j`` at this time step / location.
        state: previous :class:`SRMState` or ``None`` (at rest, no past input or spike).
        p: :class:`SRMParameters`.

    Returns:
        ``(o, state)``: spikes ``(N, *)`` (0/1) and the new state; the potential of this
        step is :func:`srm_potential` of the new state.
    """
    a, c, ar, cr = _consts(p)
    h, g, hr, gr = _zero_state(i) if state is None else state
    g = a * (g + h)
    h = a * h + i
    gr = ar * (gr + hr)
    u = c * g + cr * gr
    o = SlayerSpike.apply(u, float(p.theta), float(p.tau_rho * p.theta), float(p.scale_rho))
    hr = ar * hr + o.detach()  # the refractory path is not differentiated (SLAYER)
    return o, SRMState(h, g, hr, gr)


def srm_potential(state: SRMState, p: SRMParameters = SRMParameters()) -> Tensor:
    """Membrane potential ``u`` of the step that produced ``state``."""
    _, c, _, cr = _consts(p)
    return c * state.g + cr * state.gr


# --------------------------------------------------------------------------- fused path
_TOEPLITZ: dict[tuple, Tensor] = {}


def _psp_matrix(n: int, p: SRMParameters, dtype: torch.dtype, device: torch.device
                ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Cached ``(E, wh, wg, ak, kak)`` for ``n`` steps: ``E (n, n)`` lower-triangular
    ``E[k, j] = eps(k - j)`` (``psp = E @ i``); ``wh[j] = a**(n-1-j)``,
    ``wg[j] = (n-1-j) a**(n-1-j)`` (final ``h``, ``g``); ``ak[k] = a**(k+1)``,
    ``kak[k] = (k+1) a**(k+1)`` (response to an initial ``g``, ``h``)."""
    key = (n, p.tau_sr, p.ts, dtype, str(device))
    hit = _TOEPLITZ.get(key)
    if hit is None:
        a = math.exp(-p.ts / p.tau_sr)
        eps = psp_kernel(n, p, dtype=torch.float64)
        k = torch.arange(n)
        d = k[:, None] - k[None, :]
        m = torch.where(d >= 0, eps[d.clamp(min=0)], torch.zeros((), dtype=torch.float64))
        j = torch.arange(n - 1, -1, -1, dtype=torch.float64)
        k1 = torch.arange(1, n + 1, dtype=torch.float64)
        hit = tuple(t.to(dtype=dtype, device=device)
                    for t in (m, a ** j, j * a ** j, a ** k1, k1 * a ** k1))
        if len(_TOEPLITZ) > 64:
            _TOEPLITZ.clear()
        _TOEPLITZ[key] = hit
    return hit


class _SRMFire(torch.autograd.Function):
    """Sequential spike + refractory recurrence over dim 0 given the PSP of every step.

    Forward: the loop of :func:`srm_step` minus its (linear, precomputed) PSP part.
    Backward: ``grad * pdf(u)`` per step: the refractory path carries no gradient (SLAYER),
    so this equals autograd through the scanned :func:`srm_step`.
    """

    @staticmethod
    def forward(ctx, psp: Tensor, hr0: Tensor, gr0: Tensor, theta: float, ar: float,
                cr: float, tau_pdf: float, scale_rho: float):  # noqa: D102
        n = psp.shape[0]
        u_seq = torch.empty_like(psp, memory_format=torch.contiguous_format)
        fired = torch.empty(psp.shape, dtype=torch.bool, device=psp.device)
        hr, gr = hr0.clone().contiguous(), gr0.clone().contiguous()
        if native.usable(psp, hr, gr):
            native.srm_fire(psp.contiguous(), hr, gr, u_seq, fired, theta, ar, cr)
        else:
            for k in range(n):                     # in place: no allocation per step
                gr.add_(hr).mul_(ar)               # gr = a_r (gr + hr)
                u = torch.add(psp[k], gr, alpha=cr, out=u_seq[k])
                torch.ge(u, theta, out=fired[k])   # o = H(u - theta)
                hr.mul_(ar).add_(fired[k])         # hr = a_r hr + o
        o_seq = fired.to(psp.dtype)
        ctx.save_for_backward(u_seq)
        ctx.consts = (theta, tau_pdf, scale_rho)
        ctx.mark_non_differentiable(hr, gr)
        return o_seq, hr, gr

    @staticmethod
    def backward(ctx, g_o: Tensor, _ghr, _ggr):  # noqa: D102
        (u_seq,) = ctx.saved_tensors
        theta, tau, scale = ctx.consts
        pdf = scale / tau * torch.exp(-(u_seq - theta).abs() / tau)
        return g_o * pdf, None, None, None, None, None, None, None


def _srm_fused(x: Tensor, p: SRMParameters, state: SRMState | None
               ) -> tuple[Tensor, SRMState]:
    """Fused multi-step SRM over dim 0 of ``x (S, N, *)`` (natural order)."""
    n = x.shape[0]
    a, c, ar, cr = _consts(p)
    rest = x.shape[1:]
    flat = x.reshape(n, -1)
    m, wh, wg, ak, kak = _psp_matrix(n, p, x.dtype, x.device)
    psp = (m @ flat).reshape(x.shape)
    h_last = (wh @ flat).reshape(rest)       # final (h, g) after the last step
    g_last = (wg @ flat).reshape(rest)
    if state is None:
        hr0 = gr0 = torch.zeros(rest, dtype=x.dtype, device=x.device)
    else:
        h0, g0, hr0, gr0 = state
        shape = (n,) + (1,) * len(rest)
        psp = psp + c * (ak.reshape(shape) * g0 + kak.reshape(shape) * h0)
        h_last = h_last + a ** n * h0
        g_last = g_last + a ** n * g0 + n * a ** n * h0
    o, hr, gr = _SRMFire.apply(psp, hr0.detach(), gr0.detach(),
                               float(p.theta), ar, cr, float(p.tau_rho * p.theta),
                               float(p.scale_rho))
    return o, SRMState(h_last, g_last, hr, gr)


def srm_seq(i_seq: Tensor, p: SRMParameters = SRMParameters(), state: SRMState | None = None,
            *, dim: int = 0, order: Sequence[int] | Tensor | None = None, fused: bool = True
            ) -> tuple[Tensor, SRMState]:
    """Multi-step SRM along ``dim``: TSRM along time (eq. 11), LSRM along locations in
    ``order`` (eq. 12).

    Equal to ``neurons.scan(srm_step, i_seq, p, state, dim=dim, order=order)`` (tested, and
    so are chunked calls carrying ``state``); the fused path (default) computes the PSP of
    every step at once as a Toeplitz matmul with ``epsilon`` and runs only the spike /
    refractory recurrence sequentially.

    Args:
        i_seq: synaptic input with the scan axis at ``dim``, e.g. ``(T, N, F)`` (TSRM) or
            ``(N, L, F)`` with ``dim=1`` (LSRM).
        p: :class:`SRMParameters`.
        state: initial state (``None``: at rest), shaped like one slice of ``i_seq``.
        dim: the scan axis.
        order: visiting order (0-based permutation of the scan axis) or ``None``.
        fused: use the fused path.

    Returns:
        ``(o_seq, state)``: 0/1 spikes shaped like ``i_seq`` (index order) and the state
        after the last visited position.
    """
    if not fused:
        return scan(srm_step, i_seq, p, state, dim=dim, order=order)
    x = _membrane_dtype(i_seq).movedim(dim, 0)
    idx = check_order(order, x.shape[0])
    if idx is not None:
        x = x.index_select(0, idx)
    o, last = _srm_fused(x, p, state)
    if idx is not None:
        o = o.index_select(0, torch.argsort(idx))
    return o.movedim(0, dim), last


class SRM(torch.nn.Module):
    """A thin SRM layer (no weights) with SpikingJelly-style step modes.

    ``step_mode='m'``: ``forward(i_seq)`` runs :func:`srm_seq` along ``dim`` (from rest,
    state not kept). ``step_mode='s'``: ``forward(i)`` makes one :func:`srm_step` and keeps
    the state until :meth:`reset` (the streaming mode).

    Args:
        p: :class:`SRMParameters`.
        dim: scan axis in multi-step mode.
        order: visiting order for a location neuron (``None``: natural order).
        step_mode: ``'m'`` or ``'s'``.
    """

    def __init__(self, p: SRMParameters = SRMParameters(), *, dim: int = 0,
                 order: Sequence[int] | None = None, step_mode: str = 'm'):
        super().__init__()
        if step_mode not in ('s', 'm'):
            raise ValueError(f"step_mode must be 's' or 'm', got {step_mode!r}")
        self.p, self.dim, self.order, self.step_mode = p.check(), dim, order, step_mode
        self.state: SRMState | None = None

    def reset(self) -> None:
        """Forget the single-step state."""
        self.state = None

    def forward(self, i: Tensor) -> Tensor:  # noqa: D102
        if self.step_mode == 'm':
            return srm_seq(i, self.p, dim=self.dim, order=self.order)[0]
        z, self.state = srm_step(i, self.state, self.p)
        return z
