r"""TAGConv (Du et al., topology adaptive GCN) with a dense normalised adjacency.

Same maths as ``torch_geometric.nn.TAGConv(in, out, K, bias=True, normalize=True)``:

.. math::
    \mathrm{out} = \sum_{k=0}^{K} (\hat A^k X) W_k + b, \qquad
    \hat A = D^{-1/2} A D^{-1/2}

where ``A[target, source] = 1`` per edge (messages flow source -> target), ``D`` is the
in-degree of the *target* nodes, no self loops are added, and ``deg^{-1/2}`` of a node
with no incoming edge is 0 (``gcn_norm(..., add_self_loops=False)``). The powers
``\hat A^0..\hat A^K`` are precomputed once (a buffer), so a layer applied to all time
steps (or all locations) of a batch at once is one ``einsum`` and one ``Linear``. Tested
equal to torch_geometric's TAGConv on random directed and undirected graphs.

The ``Linear`` has few input features ((K+1)·C + 1 = 9 for two polarities and K = 3) and
many rows (~78 000 per training batch), so its weight gradient is a product with a long
inner dimension and a tiny result. :func:`tall_linear` computes it as ``(xᵀ g)ᵀ``, the
orientation BLAS handles well for such shapes, instead of autograd's ``gᵀ x``.
"""
from __future__ import annotations

import torch
from torch import nn, Tensor
from torch.nn import functional as F

from .graphs import dense_adjacency


def gcn_norm_dense(edge_index: Tensor, n_nodes: int) -> Tensor:
    """``(V, V)`` float64 normalised adjacency ``D^{-1/2} A D^{-1/2}`` (torch_geometric
    ``gcn_norm`` with ``add_self_loops=False``: in-degree of target nodes, ``inf -> 0``)."""
    a = dense_adjacency(edge_index, n_nodes).double()
    deg = a.sum(1)  # in-degree of each target node
    dinv = deg.pow(-0.5)
    dinv[torch.isinf(dinv)] = 0.0
    return dinv[:, None] * a * dinv[None, :]


class _TallLinear(torch.autograd.Function):
    """``y = x wᵀ`` with the weight gradient computed as ``(xᵀ g)ᵀ``."""

    @staticmethod
    def forward(ctx, x: Tensor, w: Tensor) -> Tensor:  # noqa: D102
        ctx.save_for_backward(x, w)
        return x @ w.t()

    @staticmethod
    def backward(ctx, g: Tensor) -> tuple[Tensor | None, Tensor | None]:  # noqa: D102
        x, w = ctx.saved_tensors
        gx = g @ w if ctx.needs_input_grad[0] else None
        gw = (x.t() @ g).t() if ctx.needs_input_grad[1] else None
        return gx, gw


def tall_linear(x: Tensor, w: Tensor) -> Tensor:
    """``F.linear(x, w)`` (no bias) for ``x (..., F_in)`` with few features and many rows.

    The forward is the same product as ``F.linear``; the weight gradient ``gᵀ x`` of shape
    ``(F_out, F_in)`` is computed as ``(xᵀ g)ᵀ``. With MKL on a 2-core AMD EPYC (AVX2,
    one thread) and ``x (78 000, 9)``, ``g (78 000, 64)``, autograd's ``gᵀ x`` takes
    ~18 ms, ``(xᵀ g)ᵀ`` ~2.6 ms; the sums are the same up to float rounding (summation
    order). Under autocast (bf16 training) it is ``F.linear``, unchanged.

    Args:
        x: ``(..., F_in)`` input.
        w: ``(F_out, F_in)`` weight.

    Returns:
        ``(..., F_out)``.
    """
    if torch.is_autocast_enabled(x.device.type):
        return F.linear(x, w)
    lead = x.shape[:-1]
    return _TallLinear.apply(x.reshape(-1, x.shape[-1]), w).reshape(*lead, w.shape[0])


def hop_stack(a_norm: Tensor, k: int) -> Tensor:
    """``(K+1, V, V)``: ``[I, Â, Â², ..., Â^K]``."""
    v = a_norm.shape[0]
    mats = [torch.eye(v, dtype=a_norm.dtype)]
    for _ in range(k):
        mats.append(a_norm @ mats[-1])
    return torch.stack(mats)


class DenseTAGConv(nn.Module):
    """TAGConv on a fixed graph, batched over any leading dims.

    The weights of the ``K+1`` hop filters are one ``Linear((K+1)·F_in -> F_out)``; block
    ``k`` of its input is ``Â^k X`` (so ``lin.weight[:, k·F_in:(k+1)·F_in]`` is PyG's
    ``lins[k].weight``).

    Args:
        in_channels: F_in, node feature size.
        out_channels: F_out.
        edge_index: ``(2, E)`` edges ``[source; target]``.
        n_nodes: V.
        k: number of hops K (default 3).
        bias: add a bias.
    """

    def __init__(self, in_channels: int, out_channels: int, edge_index: Tensor, n_nodes: int,
                 k: int = 3, bias: bool = True):
        super().__init__()
        self.in_channels, self.out_channels, self.k, self.n_nodes = (
            in_channels, out_channels, k, n_nodes)
        self.register_buffer('edge_index', edge_index.detach().long().clone(),
                             persistent=False)
        self.lin = nn.Linear((k + 1) * in_channels, out_channels, bias=bias)
        self.register_buffer('hops', torch.empty(0), persistent=False)
        self._refresh_hops()

    def _refresh_hops(self) -> None:
        # computed in float64, then cast: .double() of a model gives float64-exact hops
        w = self.lin.weight
        a = gcn_norm_dense(self.edge_index.cpu(), self.n_nodes)
        self.hops = hop_stack(a, self.k).to(device=w.device, dtype=w.dtype)

    def _apply(self, fn, *args, **kwargs):  # noqa: D102 - keep hops in the weights' dtype
        out = super()._apply(fn, *args, **kwargs)
        self._refresh_hops()
        return out

    def propagate(self, x: Tensor, ones: bool = False) -> Tensor:
        """``x (..., V, F_in)`` -> ``(..., V, (K+1)·F_in)`` = ``[X, ÂX, ..., Â^K X]``; with
        ``ones`` one more feature, 1, after them (the bias's input)."""
        h = torch.einsum('kuv,...vf->...ukf', self.hops, x)
        h = h.reshape(*x.shape[:-2], self.n_nodes, (self.k + 1) * self.in_channels)
        if not ones:
            return h
        return torch.cat([h, h.new_ones(()).expand(*h.shape[:-1], 1)], -1)

    def forward(self, x: Tensor) -> Tensor:
        """``x (..., V, F_in)`` -> ``(..., V, F_out)``.

        With a bias, the bias is one more weight column on an input feature of ones
        (``[W | b] [h; 1]``): one matmul writes the output, with no broadcast pass of the
        bias before it, and the bias gradient comes out of the weight-gradient matmul, with
        no column-sum pass over the output gradient. These are two of the few passes over
        a layer's ~5 M outputs that a training step makes; the sum is
        ``W h + b`` up to rounding (its gradients equal torch_geometric's to 1e-12
        in float64, tested). The product is :func:`tall_linear`."""
        if x.shape[-2:] != (self.n_nodes, self.in_channels):
            raise ValueError(f'DenseTAGConv: expected x of shape (..., V={self.n_nodes}, '
                             f'F={self.in_channels}), got {tuple(x.shape)}')
        if self.lin.bias is None:
            return tall_linear(self.propagate(x), self.lin.weight)
        w = torch.cat([self.lin.weight, self.lin.bias[:, None]], 1)
        return tall_linear(self.propagate(x, ones=True), w)

    @torch.no_grad()
    def load_pyg(self, conv: nn.Module) -> 'DenseTAGConv':
        """Copy the weights of a ``torch_geometric.nn.TAGConv`` (same sizes and K)."""
        w = torch.cat([lin.weight for lin in conv.lins], dim=1)
        self.lin.weight.copy_(w)
        if self.lin.bias is not None:
            self.lin.bias.copy_(conv.bias)
        return self
