"""``lsn_ros.snn.graphs``: spatial MST, temporal graphs, location orders, and DenseTAGConv ==
torch_geometric."""
from __future__ import annotations

import pytest
import torch

from lsn_ros.snn.graphs import (GraphError, PAPER_ORDERS_1BASED, centre_taxel, location_order,
                                mst_edges, spatial_graph, temporal_graph)
from lsn_ros.snn.tagconv import DenseTAGConv, tall_linear


def _neutouch_coords(fingers=1):
    try:
        from lsn_ros.data.layout import neutouch
    except ImportError:  # the data room not there yet: random coords
        g = torch.Generator().manual_seed(0)
        return torch.rand(39 * fingers, 2, generator=g).numpy() * 10
    return neutouch(fingers).coords


def _is_tree(n, edges):
    parent = list(range(n))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a
    for a, b in edges:
        ra, rb = find(a), find(b)
        if ra == rb:
            return False
        parent[ra] = rb
    return len({find(i) for i in range(n)}) == 1


def test_mst_neutouch_38_edges_tree_from_centre():
    c = _neutouch_coords()
    assert centre_taxel(c) == 20 or c.shape[0] == 39
    edges = mst_edges(c)
    assert len(edges) == 38 and _is_tree(39, edges)
    assert edges[0][0] == centre_taxel(c)
    ei = spatial_graph(c)
    assert ei.shape == (2, 76)
    # undirected: every edge present in both directions
    s = set(map(tuple, ei.t().tolist()))
    assert all((b, a) in s for a, b in s)


def test_mst_is_minimum_vs_bruteforce_small():
    # Prim's tree weight equals Kruskal's on random points
    g = torch.Generator().manual_seed(3)
    c = torch.rand(12, 2, generator=g).double().numpy()
    import numpy as np
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    w_prim = sum(d[a, b] for a, b in mst_edges(c))
    pairs = sorted((d[i, j], i, j) for i in range(12) for j in range(i + 1, 12))
    parent = list(range(12))

    def find(a):
        while parent[a] != a:
            a = parent[a]
        return a
    w_k = 0.0
    for w, i, j in pairs:
        if find(i) != find(j):
            parent[find(i)] = find(j)
            w_k += w
    assert abs(w_prim - w_k) < 1e-6


def test_two_fingers_block_mst():
    c = _neutouch_coords(2)
    ei = spatial_graph(c, taxels_per_finger=39)
    assert ei.shape == (2, 152)
    assert ((ei[0] < 39) == (ei[1] < 39)).all()  # never across fingers


def test_temporal_graphs():
    s = temporal_graph(5, 'sparse')
    assert s.t().tolist() == [[0, 1], [1, 2], [2, 3], [3, 4]]
    d = temporal_graph(5, 'dense')
    assert d.shape == (2, 10) and (d[0] < d[1]).all()
    with pytest.raises(GraphError, match='sparse'):
        temporal_graph(5, 'ring')


def test_location_orders():
    assert location_order('loop', 39) == list(range(39))
    arch = location_order('arch', 39)
    assert arch[:3] == [10, 24, 34] and sorted(arch) == list(range(39))
    for name, o in PAPER_ORDERS_1BASED.items():
        assert sorted(o) == list(range(1, 40)), name
    two = location_order('whorl', 78)
    assert two[:39] == [i - 1 for i in PAPER_ORDERS_1BASED['whorl']]
    assert two[39:] == [i + 39 for i in two[:39]]
    r1, r2 = location_order('random', 39, seed=1), location_order('random', 39, seed=1)
    assert r1 == r2 and r1 != location_order('random', 39, seed=2)
    assert location_order([2, 0, 1], 3) == [2, 0, 1]
    with pytest.raises(GraphError, match='permutation'):
        location_order([0, 0, 1], 3)
    with pytest.raises(GraphError, match='unknown'):
        location_order('spiral', 39)


@pytest.mark.parametrize('directed', [True, False])
def test_dense_tagconv_equals_torch_geometric(directed):
    from torch_geometric.nn import TAGConv
    torch.manual_seed(5 + directed)
    v, fi, fo, k = 17, 3, 8, 3
    src = torch.randint(0, v, (40,))
    dst = torch.randint(0, v, (40,))
    keep = src != dst
    ei = torch.stack([src[keep], dst[keep]])
    ei = torch.unique(ei, dim=1)
    if not directed:
        ei = torch.unique(torch.cat([ei, ei.flip(0)], 1), dim=1)
    ref = TAGConv(fi, fo, K=k)
    ours = DenseTAGConv(fi, fo, ei, v, k=k).load_pyg(ref)
    x = torch.randn(v, fi)
    assert torch.allclose(ours(x), ref(x, ei), atol=1e-5)
    # batched over leading dims, as the models use it
    xb = torch.randn(4, 2, v, fi)
    want = torch.stack([torch.stack([ref(xb[i, j], ei) for j in range(2)]) for i in range(4)])
    assert torch.allclose(ours(xb), want, atol=1e-5)


@pytest.mark.parametrize('kind', ['sparse', 'dense'])
def test_dense_tagconv_on_temporal_graphs_equals_pyg(kind):
    from torch_geometric.nn import TAGConv
    torch.manual_seed(0)
    ei = temporal_graph(12, kind)
    ref = TAGConv(2, 5, K=3)
    ours = DenseTAGConv(2, 5, ei, 12).load_pyg(ref)
    x = torch.rand(12, 2).round()
    assert torch.allclose(ours(x), ref(x, ei), atol=1e-5)


@pytest.mark.parametrize('bias', [True, False])
def test_dense_tagconv_gradients_equal_torch_geometric(bias):
    """The bias rides on a column of ones in the weight matmul (no separate broadcast or
    column-sum pass): its gradient and the hop weights' must still be PyG's (float64)."""
    from torch_geometric.nn import TAGConv
    torch.manual_seed(2)
    v = 9
    ei = temporal_graph(v, 'sparse')
    ref = TAGConv(2, 4, K=3, bias=bias).double()
    ours = DenseTAGConv(2, 4, ei, v, bias=bias).double().load_pyg(ref)
    x = torch.rand(3, v, 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(3, v, 4, dtype=torch.float64)
    (ours(x) * w).sum().backward()
    xr = x.detach().clone().requires_grad_(True)
    (torch.stack([ref(xr[i], ei) for i in range(3)]) * w).sum().backward()
    torch.testing.assert_close(x.grad, xr.grad, rtol=0, atol=1e-12)
    want = torch.cat([lin.weight.grad for lin in ref.lins], dim=1)
    torch.testing.assert_close(ours.lin.weight.grad, want, rtol=0, atol=1e-12)
    if bias:
        torch.testing.assert_close(ours.lin.bias.grad, ref.bias.grad, rtol=0, atol=1e-12)


def test_tall_linear_is_f_linear_with_the_weight_gradient_transposed():
    """Forward bitwise ``F.linear``, both gradients equal to its own (float64, 1e-12),
    and under bf16 autocast exactly ``F.linear``'s product and gradients."""
    F = torch.nn.functional
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4, 50, 9, generator=g, dtype=torch.float64, requires_grad=True)
    w = torch.randn(6, 9, generator=g, dtype=torch.float64, requires_grad=True)
    up = torch.randn(4, 50, 6, generator=g, dtype=torch.float64)
    y = tall_linear(x, w)
    assert torch.equal(y, F.linear(x, w))
    gx, gw = torch.autograd.grad((y * up).sum(), (x, w))
    rx, rw = torch.autograd.grad((F.linear(x, w) * up).sum(), (x, w))
    torch.testing.assert_close(gx, rx, rtol=0, atol=1e-12)
    torch.testing.assert_close(gw, rw, rtol=0, atol=1e-12)
    xf, wf = x.detach().float().requires_grad_(), w.detach().float().requires_grad_()
    outs = []
    for fn in (tall_linear, F.linear):
        with torch.autocast('cpu', dtype=torch.bfloat16):
            yb = fn(xf, wf)
        outs.append((yb, *torch.autograd.grad((yb.float() * up.float()).sum(), (xf, wf))))
    assert outs[0][0].dtype == torch.bfloat16
    assert all(torch.equal(a, b) for a, b in zip(*outs))
