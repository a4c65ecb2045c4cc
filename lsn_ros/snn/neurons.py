r"""Spiking neurons written once, run along any axis (time or location).

A neuron is a pure step function ``step(x, state, p) -> (z, state)`` on ``(N, *)``
tensors (Norse style); ``state`` may be ``None`` (the step makes its zero state), a
tensor, or a (named) tuple of tensors. :func:`scan` runs any such step along any dim of
a tensor, optionally visiting the positions in a given order (an index permutation):

* a **time** neuron (TLIF, TSRM) scans the time axis in natural order;
* a **location** neuron (LLIF, LSRM) is *the same step* scanned over the location axis in
  a location order (arch / whorl / loop / random / custom, see :mod:`.graphs`).

There is no class per variant or per order: the axis and the order are arguments.

LIF (STBP, eqs. 7, 10, 13, 14 of Kang et al.):

.. math::
    u[\nu] = \mathrm{decay}\, u[\nu-1]\,(1 - o[\nu-1]) + I[\nu], \qquad
    o[\nu] = H(u[\nu] - u_{th}),

with ``nu = t`` (TLIF, eq. 13) or ``nu = l`` in location order (LLIF, eq. 14), and the
rectangular STBP surrogate ``dH/du = 1`` where ``|u - u_th| < a``, else 0.
"""
from __future__ import annotations

from typing import Any, Callable, NamedTuple, Sequence

import torch
from torch import Tensor

from . import native

StepFn = Callable[[Tensor, Any, Any], tuple[Any, Any]]


# --------------------------------------------------------------------------- helpers
def _tree_map(fn: Callable[[Tensor], Any], tree: Any) -> Any:
    if tree is None:
        return None
    if isinstance(tree, Tensor):
        return fn(tree)
    if isinstance(tree, tuple) and hasattr(tree, '_fields'):  # NamedTuple
        return type(tree)(*(_tree_map(fn, t) for t in tree))
    if isinstance(tree, (tuple, list)):
        return type(tree)(_tree_map(fn, t) for t in tree)
    raise TypeError(f'unsupported state/output leaf {type(tree).__name__}')


def _tree_stack(items: list[Any]) -> Any:
    first = items[0]
    if isinstance(first, Tensor):
        return torch.stack(items)
    if isinstance(first, tuple) and hasattr(first, '_fields'):
        return type(first)(*(_tree_stack([it[k] for it in items]) for k in range(len(first))))
    if isinstance(first, (tuple, list)):
        return type(first)(_tree_stack([it[k] for it in items]) for k in range(len(first)))
    raise TypeError(f'unsupported output leaf {type(first).__name__}')


def check_order(order: Sequence[int] | Tensor | None, n: int) -> Tensor | None:
    """Validate a visiting order: a permutation of ``range(n)`` (0-based).

    Returns:
        the order as a long tensor, or ``None`` for ``None`` or the natural order.

    Raises:
        ValueError: if ``order`` is not a permutation of ``0..n-1``.
    """
    if order is None:
        return None
    idx = torch.as_tensor(order, dtype=torch.long).flatten()
    if idx.numel() != n or not torch.equal(torch.sort(idx).values, torch.arange(n)):
        raise ValueError(f'order must be a permutation of 0..{n - 1} (0-based), got '
                         f'{idx.tolist()[:10]}{"..." if idx.numel() > 10 else ""} '
                         f'of length {idx.numel()}')
    if torch.equal(idx, torch.arange(n)):
        return None  # natural order: nothing to permute
    return idx


def scan(step: StepFn, x: Tensor, p: Any = None, state: Any = None, *, dim: int = 0,
         order: Sequence[int] | Tensor | None = None) -> tuple[Any, Any]:
    """Run ``step`` along ``dim`` of ``x`` (the scan axis), in ``order`` if given.

    The scan axis is moved to the front, the positions are visited in ``order``
    (``order[k]`` = the index visited k-th), each ``x[order[k]]`` is fed to
    ``step(x_k, state, p)``, and the outputs are put back at their original positions
    and axis. ``x[i]`` is the input current of position ``i``; the step's recurrence
    runs along the visiting order.

    Args:
        step: pure step ``(x_k (N, *), state, p) -> (z_k, state)``; ``z_k`` a tensor or a
            (named) tuple of tensors of the same leading shape.
        x: input with a scan axis at ``dim``, e.g. ``(T, N, L, C)`` with ``dim=0`` for a
            time neuron or ``(N, L, F)`` with ``dim=1`` for a location neuron.
        p: neuron parameters passed to ``step``.
        state: initial state (``None``: the step's zero state).
        dim: the scan axis.
        order: optional permutation of ``range(x.shape[dim])``.

    Returns:
        ``(z, state)``: ``z`` stacked back along ``dim`` in the original index order
        (same shape as ``x`` for a LIF neuron); ``state`` after the last visited position.
    """
    x_seq = x.movedim(dim, 0)
    idx = check_order(order, x_seq.shape[0])
    if idx is not None:
        x_seq = x_seq.index_select(0, idx)
    outs = []
    for k in range(x_seq.shape[0]):
        z, state = step(x_seq[k], state, p)
        outs.append(z)
    z_seq = _tree_stack(outs)
    if idx is not None:
        inv = torch.argsort(idx)
        z_seq = _tree_map(lambda t: t.index_select(0, inv), z_seq)
    z_seq = _tree_map(lambda t: t.movedim(0, dim), z_seq)
    return z_seq, state


def _membrane_dtype(i: Tensor) -> Tensor:
    """Membrane potentials integrate in float32 at least: under mixed precision
    (``torch.autocast`` with bfloat16 / float16 matmuls) the input currents arrive in
    16 bits, and a 16-bit potential would lose the threshold crossings."""
    return i.float() if i.dtype in (torch.bfloat16, torch.float16) else i


# --------------------------------------------------------------------------- LIF
class LIFParameters(NamedTuple):
    """LIF (STBP) parameters; defaults as published for TactileSGNet / Hybrid_LIF_GNN.

    Attributes:
        u_th: firing threshold ``u_th``.
        decay: ``alpha`` (TLIF, eq. 7) or ``beta`` (LLIF, eq. 10).
        a: half-width of the rectangular surrogate (``|u - u_th| < a`` -> slope 1).
    """

    u_th: float = 0.5
    decay: float = 0.2
    a: float = 0.5


class LIFState(NamedTuple):
    """LIF state after a step: membrane potential ``v`` and output spikes ``z``, both
    ``(N, *)``."""

    v: Tensor
    z: Tensor


class RectSpike(torch.autograd.Function):
    """Heaviside ``H(u - u_th)`` (``u >= u_th`` fires, eqs. 13 / 14; the reference code's
    ``input.gt(thresh)`` differs only at exact ties) with the STBP rectangular surrogate
    ``dH/du = 1[|u - u_th| < a]`` (unscaled, as in TactileSGNet / TactileLSN)."""

    @staticmethod
    def forward(ctx, v: Tensor, u_th: float, a: float) -> Tensor:  # noqa: D102
        ctx.save_for_backward(v)
        ctx.u_th, ctx.a = u_th, a
        return (v >= u_th).to(v.dtype)

    @staticmethod
    def backward(ctx, grad: Tensor):  # noqa: D102
        (v,) = ctx.saved_tensors
        return grad * ((v - ctx.u_th).abs() < ctx.a).to(grad.dtype), None, None


def spike_fn(v: Tensor, p: LIFParameters) -> Tensor:
    """``o = H(v - u_th)`` with the rectangular surrogate gradient (STBP)."""
    return RectSpike.apply(v, float(p.u_th), float(p.a))


def lif_step(i: Tensor, state: LIFState | None, p: LIFParameters = LIFParameters()
             ) -> tuple[Tensor, LIFState]:
    r"""One LIF step (eqs. 13 / 14).

    .. math::
        v = \mathrm{decay}\, v_{prev} (1 - z_{prev}) + i, \qquad z = H(v - u_{th})

    Args:
        i: ``(N, *)`` input current ``I`` at this time step / location.
        state: previous :class:`LIFState` or ``None`` (zero potential, no spike).
        p: :class:`LIFParameters`.

    Returns:
        ``(z, state)``: spikes ``(N, *)`` and the new state.
    """
    if state is None:
        v = i
    else:
        v = p.decay * state.v * (1.0 - state.z) + i
    z = spike_fn(v, p)
    return z, LIFState(v, z)


class _serial:
    """Run the sequential membrane loops on one intra-op thread: they are many small
    element-wise kernels, where waking worker threads per kernel costs more than it
    saves, most of all on a loaded machine. Restores the thread count after."""

    def __enter__(self) -> None:
        self.n = torch.get_num_threads()
        if self.n > 1:
            torch.set_num_threads(1)

    def __exit__(self, *exc: Any) -> None:
        if self.n > 1:
            torch.set_num_threads(self.n)


class _LIFSeq(torch.autograd.Function):
    """Fused LIF sequence over dim 0: forward loop without autograd bookkeeping and a
    hand-written BPTT backward that equals autograd through :func:`lif_step` (the
    gradient also flows through the reset factor ``(1 - z_prev)``, as in STBP code).

    Backward as a linear recurrence (``s`` = surrogate slope, ``g`` = dL/dv):
    ``g[k] = dL/dz[k]·s[k] + g[k+1]·decay·((1 - z[k]) - v[k]·s[k])``, one fused
    multiply-add per step.
    """

    @staticmethod
    def forward(ctx, i_seq: Tensor, v0: Tensor, z0: Tensor, decay: float, u_th: float,
                a: float):  # noqa: D102
        n = i_seq.shape[0]
        v_seq = torch.empty_like(i_seq)
        if native.usable(i_seq, v0, z0):
            z_seq = torch.empty_like(i_seq)
            native.lifx_forward(i_seq, v0.contiguous(), z0.contiguous(), None, v_seq, z_seq,
                                decay, u_th)
        else:
            r_seq = torch.empty_like(i_seq)  # reset factors 1 - o = [u < u_th]
            r = 1.0 - z0
            v = v0
            with _serial():
                for k in range(n):  # 2 in-place ops per step, no temporaries
                    torch.addcmul(i_seq[k], v, r, value=decay, out=v_seq[k])
                    v = v_seq[k]
                    r = r_seq[k]
                    torch.lt(v, u_th, out=r)
            z_seq = torch.rsub(r_seq, 1.0)  # o = H(u - u_th) = 1 - [u < u_th]
            del r_seq
        ctx.set_materialize_grads(False)
        ctx.save_for_backward(v_seq, z_seq, v0, z0)
        ctx.consts = (decay, u_th, a)
        return z_seq, v_seq

    @staticmethod
    def backward(ctx, gz_seq: Tensor | None, gv_out: Tensor | None):  # noqa: D102
        v_seq, z_seq, v0, z0 = ctx.saved_tensors
        decay, u_th, a = ctx.consts
        if gz_seq is None:
            gz_seq = torch.zeros_like(v_seq)
        if native.usable(v_seq, gz_seq, *(() if gv_out is None else (gv_out,))):
            gi = torch.empty_like(v_seq)
            native.lifx_backward(v_seq, gz_seq.contiguous(),
                                 None if gv_out is None else gv_out.contiguous(), None, gi,
                                 torch.empty_like(v_seq[0]), v_seq.dtype, decay, u_th, a)
        else:
            # chunks of time keep the element-wise temporaries cache-sized
            per = max(1, (1 << 18) // max(1, v_seq[0].numel()))
            with _serial():
                gi = _LIFSeq._bptt(v_seq, z_seq, gz_seq, gv_out, decay, u_th, a, per)
        # the initial state enters step 0 as decay * v0 * (1 - z0)
        return gi, decay * (1.0 - z0) * gi[0], -decay * v0 * gi[0], None, None, None

    @staticmethod
    def _bptt(v_seq: Tensor, z_seq: Tensor, gz_seq: Tensor, gv_out: Tensor | None,
              decay: float, u_th: float, a: float, per: int) -> Tensor:
        """dL/di of every step (the Python loop of ``lsn_lifx_bwd``)."""
        n = v_seq.shape[0]
        gi = torch.empty_like(v_seq)
        g_next = None
        for k1 in range(n, 0, -per):
            k0 = max(0, k1 - per)
            vc, rc = v_seq[k0:k1], torch.rsub(z_seq[k0:k1], 1.0)
            surr = ((vc - u_th).abs_() < a).to(vc.dtype)
            acc = gz_seq[k0:k1] * surr
            if gv_out is not None:
                acc += gv_out[k0:k1]
            coef = (vc * surr).neg_().add_(rc).mul_(decay)  # decay ((1 - z) - v s)
            for j in range(k1 - k0 - 1, -1, -1):
                if g_next is None:
                    gi[k0 + j] = acc[j]
                else:
                    torch.addcmul(acc[j], coef[j], g_next, out=gi[k0 + j])
                g_next = gi[k0 + j]
        return gi


class _LIFSeqX(torch.autograd.Function):
    """The fused LIF sequence on the native ``lsn_lifx`` kernels: the same operations as
    :class:`_LIFSeq` (bitwise equal, tested), with the visiting order and the precision
    casts inside the kernel instead of around it:

    - positions are visited in ``order`` but read and written in place, so the LLIF
      branch needs no permuted copy of its input or output (forward and backward);
    - 16-bit input currents (bf16 autocast) are read as they are, their gradient written
      in bf16 (round to nearest even, as the cast's backward does), with the membrane and
      the BPTT carry in float32; spikes may be written in bf16 (0 / 1 are exact) for a
      layer that feeds a bf16 matmul. Each saves a pass over the layer's tensor;
    - checkpointed BPTT: the forward keeps the potential of every ``m``-th visited step
      (:func:`native.ckpt_interval`, 15 for long sequences) and saves its input currents;
      the backward recomputes each segment of ``m`` steps, a column block at a time, in
      an L2-sized scratch (bitwise the forward's potentials) before the segment's reverse
      sweep. Under bf16 the forward moves 4 instead of 8 bytes per value, and the layer
      holds 16-bit currents instead of 32-bit potentials until the backward, which
      recomputes the potentials from them. Without autograd no checkpoint is kept: one
      row of potentials, the returned state.

    Returns ``(z_seq, v_last)``: the spikes and the last visited step's potential.
    """

    @staticmethod
    def forward(ctx, i_seq: Tensor, v0: Tensor, z0: Tensor, order: Tensor | None,
                decay: float, u_th: float, a: float, z_dtype: torch.dtype
                ):  # noqa: D102
        n = i_seq.shape[0]
        # without a backward to come (inference), no checkpoints: one row of potentials
        m = native.ckpt_interval(n) if any(ctx.needs_input_grad[:3]) else max(n, 1)
        v_last = torch.empty(i_seq.shape[1:], dtype=v0.dtype)
        ck = torch.empty(((n - 1) // m, *i_seq.shape[1:]), dtype=v0.dtype)
        z_seq = torch.empty(i_seq.shape, dtype=z_dtype)
        native.lifx_forward_ckpt(i_seq, v0, z0, order, v_last, ck, z_seq, m, decay, u_th)
        ctx.set_materialize_grads(False)
        ctx.save_for_backward(i_seq, v0, z0, ck)
        ctx.order = order
        ctx.consts = (m, decay, u_th, a, z_dtype)
        return z_seq, v_last

    @staticmethod
    def backward(ctx, gz_seq: Tensor | None, gv_last: Tensor | None):  # noqa: D102
        i_seq, v0, z0, ck = ctx.saved_tensors
        m, decay, u_th, a, z_dtype = ctx.consts
        gi = torch.empty(i_seq.shape, dtype=i_seq.dtype)
        g_first = torch.empty(i_seq.shape[1:], dtype=v0.dtype)
        native.lifx_backward_ckpt(
            i_seq, v0, z0, ck, None if gz_seq is None else gz_seq.to(z_dtype).contiguous(),
            None if gv_last is None else gv_last.to(v0.dtype).contiguous(), ctx.order, gi,
            g_first, m, z_dtype, decay, u_th, a)
        # the initial state enters the first visited step as decay * v0 * (1 - z0)
        return (gi, decay * (1.0 - z0) * g_first, -decay * v0 * g_first, None, None, None,
                None, None)


def lif_seq(i_seq: Tensor, p: LIFParameters = LIFParameters(), state: LIFState | None = None,
            *, dim: int = 0, order: Sequence[int] | Tensor | None = None, fused: bool = True,
            spikes_dtype: torch.dtype | None = None) -> tuple[Tensor, LIFState]:
    """Multi-step LIF along ``dim`` (time: TLIF eq. 13; location in ``order``: LLIF eq. 14).

    Equal to ``scan(lif_step, i_seq, p, state, dim=dim, order=order)`` (tested); the fused
    path (default) is only faster.

    Args:
        i_seq: input currents with the scan axis at ``dim``, e.g. ``(T, N, F)``.
        p: :class:`LIFParameters`.
        state: initial state (``None``: zero), shaped like one slice of ``i_seq``.
        dim: the scan axis.
        order: visiting order (0-based permutation) or ``None`` (natural order).
        fused: use the fused autograd function.
        spikes_dtype: dtype of the returned spikes (default: the membrane's, float32 for
            16-bit input); ``torch.bfloat16`` for a layer whose spikes feed a bf16
            matmul under autocast (the same 0 / 1 values, without a cast pass).

    Returns:
        ``(z_seq, state)``: spikes shaped like ``i_seq`` and the state after the last
        visited position (in the membrane dtype).
    """
    if not fused:
        z_seq, last = scan(lif_step, i_seq, p, state, dim=dim, order=order)
        return (z_seq if spikes_dtype is None else z_seq.to(spikes_dtype)), last
    x = i_seq.movedim(dim, 0)
    n = x.shape[0]
    mem = torch.float32 if x.dtype in (torch.bfloat16, torch.float16) else x.dtype
    zdt = spikes_dtype or mem
    if native.lifx_tag(x.dtype, zdt) is not None and n > 0 and x.device.type == 'cpu':
        if state is None:
            v0 = torch.zeros(x.shape[1:], dtype=mem)
            z0 = torch.zeros(x.shape[1:], dtype=mem)
        else:
            v0, z0 = state.v.to(mem).contiguous(), state.z.to(mem).contiguous()
        if native.usable(v0, z0):
            idx = check_order(order, n)
            k = n - 1 if idx is None else int(idx[-1])   # the last visited position
            z_seq, v_last = _LIFSeqX.apply(x.contiguous(), v0, z0, idx, float(p.decay),
                                           float(p.u_th), float(p.a), zdt)
            return z_seq.movedim(0, dim), LIFState(v_last, z_seq[k].to(mem))
    z_seq, last = _lif_seq_torch(_membrane_dtype(x), p, state, order)
    return (z_seq if spikes_dtype is None else z_seq.to(spikes_dtype)).movedim(0, dim), last


def _lif_seq_torch(x: Tensor, p: LIFParameters, state: LIFState | None,
                   order: Sequence[int] | Tensor | None) -> tuple[Tensor, LIFState]:
    """:func:`lif_seq` over dim 0 with :class:`_LIFSeq` (permuted copies around it)."""
    idx = check_order(order, x.shape[0])
    if idx is not None:
        x = x.index_select(0, idx)
    if state is None:
        v0 = torch.zeros_like(x[0])
        z0 = torch.zeros_like(x[0])
    else:
        v0, z0 = state.v, state.z
    z_seq, v_seq = _LIFSeq.apply(x.contiguous(), v0, z0, float(p.decay), float(p.u_th),
                                 float(p.a))
    last = LIFState(v_seq[-1], z_seq[-1])
    if idx is not None:
        inv = torch.argsort(idx)
        z_seq = z_seq.index_select(0, inv)
    return z_seq, last


class LIF(torch.nn.Module):
    """A thin LIF layer (no weights) with SpikingJelly-style step modes.

    ``step_mode='m'``: ``forward(i_seq)`` scans ``dim`` (state starts at zero, not kept).
    ``step_mode='s'``: ``forward(i)`` makes one step and keeps the state until
    :meth:`reset` (the streaming mode of the nodes).

    Args:
        p: :class:`LIFParameters`.
        dim: scan axis in multi-step mode.
        order: visiting order for a location neuron (``None``: natural order).
        step_mode: ``'m'`` or ``'s'``.
    """

    def __init__(self, p: LIFParameters = LIFParameters(), *, dim: int = 0,
                 order: Sequence[int] | None = None, step_mode: str = 'm'):
        super().__init__()
        if step_mode not in ('s', 'm'):
            raise ValueError(f"step_mode must be 's' or 'm', got {step_mode!r}")
        self.p, self.dim, self.order, self.step_mode = p, dim, order, step_mode
        self.state: LIFState | None = None

    def reset(self) -> None:
        """Forget the single-step state."""
        self.state = None

    def forward(self, i: Tensor) -> Tensor:  # noqa: D102
        if self.step_mode == 'm':
            z, _ = lif_seq(i, self.p, dim=self.dim, order=self.order)
            return z
        z, self.state = lif_step(i, self.state, self.p)
        return z


# --------------------------------------------------------------------------- non-spiking
class RecurrentParameters(NamedTuple):
    """Parameters of the non-spiking recurrent unit of the recurrent-GNN baselines.

    Attributes:
        decay: leak of the recurrence.
        activation: ``'linear' | 'elu' | 'leaky_relu'``, in place of the Heaviside.
    """

    decay: float = 0.2
    activation: str = 'linear'


ACTIVATIONS: dict[str, Callable[[Tensor], Tensor]] = {
    'linear': lambda v: v,
    'elu': torch.nn.functional.elu,
    'leaky_relu': torch.nn.functional.leaky_relu,
}


def recurrent_step(i: Tensor, state: Tensor | None, p: RecurrentParameters
                   ) -> tuple[Tensor, Tensor]:
    r"""The recurrent-GNN unit: eqs. 13 / 14 with an activation instead of spikes.

    .. math::
        v = \mathrm{decay}\, v_{prev} + i, \qquad o = \mathrm{act}(v)

    The spike reset factor ``(1 - o_prev)`` is dropped: with real-valued outputs it is not
    a reset (and with ``linear`` it would make the recurrence a quadratic map).

    Args:
        i: ``(N, *)`` input current.
        state: previous membrane potential ``(N, *)`` or ``None``.
        p: :class:`RecurrentParameters`.

    Returns:
        ``(o, v)``.
    """
    try:
        act = ACTIVATIONS[p.activation]
    except KeyError:
        raise ValueError(f'activation must be one of {", ".join(ACTIVATIONS)}, '
                         f'got {p.activation!r}') from None
    v = i if state is None else p.decay * state + i
    return act(v), v


class _LeakySeq(torch.autograd.Function):
    """``v[k] = decay · v[k-1] + i[k]`` over dim 0 (v[-1] = 0), one op per step both ways
    (backward: ``g_i[k] = g_v[k] + decay · g_i[k+1]``)."""

    @staticmethod
    def forward(ctx, i_seq: Tensor, decay: float):  # noqa: D102
        v_seq = torch.empty_like(i_seq)
        v_seq[0] = i_seq[0]
        with _serial():
            for k in range(1, i_seq.shape[0]):
                torch.add(i_seq[k], v_seq[k - 1], alpha=decay, out=v_seq[k])
        ctx.decay = decay
        return v_seq

    @staticmethod
    def backward(ctx, gv: Tensor):  # noqa: D102
        gi = torch.empty_like(gv)
        n = gv.shape[0]
        gi[n - 1] = gv[n - 1]
        with _serial():
            for k in range(n - 2, -1, -1):
                torch.add(gv[k], gi[k + 1], alpha=ctx.decay, out=gi[k])
        return gi, None


def recurrent_seq(i_seq: Tensor, p: RecurrentParameters, *, dim: int = 0,
                  order: Sequence[int] | Tensor | None = None, fused: bool = True) -> Tensor:
    """Multi-step :func:`recurrent_step` along ``dim`` in ``order`` (zero initial state).

    Equal to ``scan(recurrent_step, i_seq, p, dim=dim, order=order)[0]`` (tested): the leaky
    recurrence is linear, so it runs as one fused loop and the activation is applied to
    all steps at once.

    Args:
        i_seq: input currents with the scan axis at ``dim``.
        p: :class:`RecurrentParameters`.
        dim, order: scan axis and visiting order (as :func:`scan`).
        fused: use the fused loop.

    Returns:
        outputs ``act(v)`` shaped like ``i_seq``.
    """
    if p.activation not in ACTIVATIONS:
        raise ValueError(f'activation must be one of {", ".join(ACTIVATIONS)}, '
                         f'got {p.activation!r}')
    if not fused:
        return scan(recurrent_step, i_seq, p, dim=dim, order=order)[0]
    x = _membrane_dtype(i_seq).movedim(dim, 0)
    idx = check_order(order, x.shape[0])
    if idx is not None:
        x = x.index_select(0, idx)
    o = ACTIVATIONS[p.activation](_LeakySeq.apply(x.contiguous(), float(p.decay)))
    if idx is not None:
        o = o.index_select(0, torch.argsort(idx))
    return o.movedim(0, dim)
