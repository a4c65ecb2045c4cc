"""Tactile graphs (spatial MST, sparse / dense temporal) and location orders.

The sensor layout is data: graphs are built from taxel coordinates passed in (an
``(L, 2)`` array, e.g. ``lsn_ros.data.layout.neutouch().coords``), never from a table in
this module. This module imports no ``lsn_ros.data``.

Edge lists are ``(2, E)`` long tensors ``[source; target]`` as in torch_geometric
(``flow='source_to_target'``: a message goes from ``edge_index[0]`` to ``edge_index[1]``).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import torch
from torch import Tensor

#: The four example orders printed in the paper (Sec. "Location Orders"), 1-based taxel ids
#: of one 39-taxel NeuTouch pad.
PAPER_ORDERS_1BASED: dict[str, tuple[int, ...]] = {
    'arch': (11, 25, 35, 4, 18, 30, 7, 2, 20, 37, 29, 12, 9, 33, 23, 16, 1, 6, 15, 21, 27,
             34, 39, 24, 17, 10, 31, 38, 28, 14, 3, 22, 32, 8, 19, 36, 5, 13, 26),
    'whorl': (21, 15, 16, 23, 27, 24, 17, 6, 9, 12, 20, 29, 33, 34, 31, 28, 22, 14, 10, 1, 2,
              7, 18, 30, 37, 39, 38, 32, 19, 8, 3, 4, 11, 25, 35, 36, 26, 13, 5),
    'loop': tuple(range(1, 40)),
    'random_paper': (4, 7, 12, 9, 2, 1, 6, 15, 10, 3, 5, 8, 14, 17, 21, 22, 13, 26, 19, 24,
                     27, 28, 32, 36, 38, 31, 34, 39, 37, 33, 23, 29, 30, 35, 25, 11, 18, 20,
                     16),
}
ORDER_NAMES = ('arch', 'whorl', 'loop', 'random', 'random_paper')


class GraphError(ValueError):
    """Bad coordinates, graph or order specification."""


# --------------------------------------------------------------------------- spatial
def _as_coords(coords: Any) -> np.ndarray:
    if coords is None:
        raise GraphError('no taxel coordinates: the spatial graph (an MST per pad) is '
                         "built from them; describe the sensor's coordinates in its layout")
    c = np.asarray(coords, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 1:
        raise GraphError(f'coords must be (L, 2) taxel x/y, got shape {c.shape}')
    if not np.all(np.isfinite(c)):
        raise GraphError('coords contain non-finite values')
    return c


def centre_taxel(coords: Any) -> int:
    """Index of the taxel nearest the centroid of ``coords (L, 2)`` (lowest index on ties)."""
    c = _as_coords(coords)
    d = np.linalg.norm(c - c.mean(0), axis=1)
    return int(np.argmin(d))


def mst_edges(coords: Any, root: int | None = None) -> list[tuple[int, int]]:
    """Minimum spanning tree over Euclidean taxel distances (Prim from ``root``).

    Prim's algorithm as in TactileSGNet's ``to_graph.py``: grow the tree from the centre
    taxel (the one nearest the centroid unless ``root`` is given), each time adding the
    shortest edge from a visited to an unvisited taxel (ties: earliest-visited origin,
    then lowest target index).

    Args:
        coords: ``(L, 2)`` taxel coordinates.
        root: start taxel (default :func:`centre_taxel`).

    Returns:
        the ``L - 1`` tree edges ``(parent, child)`` in the order they were added.
    """
    c = _as_coords(coords)
    n = c.shape[0]
    root = centre_taxel(c) if root is None else int(root)
    if not 0 <= root < n:
        raise GraphError(f'root {root} out of range 0..{n - 1}')
    dist = np.linalg.norm(c[:, None, :] - c[None, :, :], axis=-1)
    visited = [root]
    in_tree = np.zeros(n, dtype=bool)
    in_tree[root] = True
    edges: list[tuple[int, int]] = []
    while len(visited) < n:
        best = (np.inf, -1, -1)
        for o in visited:  # earliest-visited origin wins ties (strict <)
            d = np.where(in_tree, np.inf, dist[o])
            j = int(np.argmin(d))  # lowest index among equal distances
            if d[j] < best[0]:
                best = (d[j], o, j)
        _, o, j = best
        edges.append((o, j))
        visited.append(j)
        in_tree[j] = True
    return edges


def spatial_graph(coords: Any, taxels_per_finger: int | None = None) -> Tensor:
    """The tactile spatial graph ``G_s``: an undirected MST per finger (pad).

    Each pad of ``taxels_per_finger`` consecutive locations (finger-major) gets its own MST
    (Prim from that pad's centre taxel); pads are not connected to each other.

    Args:
        coords: ``(L, 2)`` taxel coordinates, finger-major.
        taxels_per_finger: locations per pad (default: all L in one pad).

    Returns:
        ``(2, 2·(L - F))`` edge index with both directions of every tree edge
        (76 entries = 38 undirected edges for one 39-taxel pad).
    """
    c = _as_coords(coords)
    n = c.shape[0]
    per = n if taxels_per_finger in (None, 0) else int(taxels_per_finger)
    if n % per:
        raise GraphError(f'L={n} locations is not a multiple of taxels_per_finger={per}')
    src, dst = [], []
    for f in range(n // per):
        off = f * per
        for a, b in mst_edges(c[off:off + per]):
            src += [a + off, b + off]
            dst += [b + off, a + off]
    return torch.tensor([src, dst], dtype=torch.long).reshape(2, -1)


#: finger layouts of the graph models: ``'nodes'`` = every taxel of every finger is a graph
#: node (L = F·P nodes, C features, one MST per pad); ``'stacked'`` = the reference code's
#: layout (TactileLSN ``HybridLIFGNN``: ``torch.cat((x[:, :39], x[:, 39:]), dim=-1)``):
#: the F fingers' taxel ``p`` is one node with F·C features, P nodes, one MST.
FINGER_LAYOUTS = ('nodes', 'stacked')


def stacked_pad_coords(coords: Any, taxels_per_finger: int | None = None,
                       atol: float = 1e-6) -> np.ndarray:
    """The ``(P, 2)`` node coordinates of the ``'stacked'`` finger layout: pad 0's taxels.

    Stacking the fingers' taxel ``p`` into one node is only meaningful when every pad has
    the same arrangement: each pad must equal pad 0 up to a translation (NeuTouch's second
    pad is pad 0 shifted along x), so the one MST over pad 0 is every pad's MST.

    Args:
        coords: ``(L, 2)`` taxel coordinates, finger-major.
        taxels_per_finger: P (default: all L in one pad).
        atol: tolerance of the congruence check (coordinate units).

    Raises:
        GraphError: L not a multiple of P, or a pad that is not a translated pad 0.
    """
    c = _as_coords(coords)
    n = c.shape[0]
    per = n if taxels_per_finger in (None, 0) else int(taxels_per_finger)
    if n % per:
        raise GraphError(f'L={n} locations is not a multiple of taxels_per_finger={per}')
    pads = c.reshape(n // per, per, 2)
    rel = pads - pads.mean(1, keepdims=True)
    for f in range(1, pads.shape[0]):
        if not np.allclose(rel[f], rel[0], atol=atol, rtol=0):
            raise GraphError(
                f"finger_layout='stacked' needs every pad to be pad 0 translated; pad {f} "
                f'differs by up to {float(np.abs(rel[f] - rel[0]).max()):.3g} (use '
                "finger_layout='nodes' for this sensor)")
    return pads[0].copy()


# --------------------------------------------------------------------------- temporal
def temporal_graph(n_steps: int, kind: str = 'sparse') -> Tensor:
    """The tactile temporal graph ``G_t(n)`` over T time nodes (the same for every taxel).

    Args:
        n_steps: T.
        kind: ``'sparse'`` (edges t -> t+1) or ``'dense'`` (edges i -> j for all i < j);
            both directed.

    Returns:
        ``(2, E)`` edge index; E = T - 1 (sparse) or T(T - 1)/2 (dense).
    """
    if n_steps < 1:
        raise GraphError(f'n_steps must be >= 1, got {n_steps}')
    if kind == 'sparse':
        s = torch.arange(n_steps - 1)
        return torch.stack([s, s + 1])
    if kind == 'dense':
        i, j = torch.triu_indices(n_steps, n_steps, offset=1)
        return torch.stack([i, j])
    raise GraphError(f"temporal graph kind must be 'sparse' or 'dense', got {kind!r}")


def dense_adjacency(edge_index: Tensor, n_nodes: int) -> Tensor:
    """``(V, V)`` dense adjacency ``A[target, source] = 1`` (summed for multi-edges)."""
    a = torch.zeros(n_nodes, n_nodes)
    a.index_put_((edge_index[1], edge_index[0]), torch.ones(edge_index.shape[1]),
                 accumulate=True)
    return a


# --------------------------------------------------------------------------- orders
def location_order(spec: str | Sequence[int] | None, n_locations: int,
                   taxels_per_finger: int | None = None, seed: int = 0) -> list[int]:
    """A location order for the location neurons: a 0-based permutation of ``range(L)``.

    The order is defined for one pad and applied per finger: pad ``f`` visits
    ``f·P + order[k]`` for k = 0..P-1, pads one after another (finger-major). Polarities
    are channels of a location, so the two polarities of a taxel stay together.

    Args:
        spec: ``'arch' | 'whorl' | 'loop' | 'random_paper'`` (the paper's printed examples,
            39-taxel pads only), ``'random'`` (a seeded random permutation of one pad), a
            custom list of 0-based ids of one pad (length P) or of all L locations, or
            ``None`` (= ``'loop'``, natural order).
        n_locations: L.
        taxels_per_finger: P (default: 39 if L is a multiple of 39, else L).
        seed: seed of ``'random'``.

    Returns:
        the visiting order, a list of L distinct 0-based location indices.
    """
    per = taxels_per_finger or (39 if n_locations % 39 == 0 else n_locations)
    if n_locations % per:
        raise GraphError(f'L={n_locations} is not a multiple of taxels_per_finger={per}')
    fingers = n_locations // per
    if spec is None:
        spec = 'loop'
    if isinstance(spec, str):
        if spec == 'loop':
            one = list(range(per))
        elif spec == 'random':
            g = torch.Generator().manual_seed(int(seed))
            one = torch.randperm(per, generator=g).tolist()
        elif spec in PAPER_ORDERS_1BASED:
            if per != 39:
                raise GraphError(f'order {spec!r} is printed for 39-taxel pads; '
                                 f'this layout has {per} taxels per pad')
            one = [i - 1 for i in PAPER_ORDERS_1BASED[spec]]
        else:
            raise GraphError(f'unknown location order {spec!r}; known: '
                             f'{", ".join(ORDER_NAMES)} or a list of 0-based ids')
    else:
        one = [int(i) for i in spec]
        if len(one) == n_locations and fingers > 1:
            _check_perm(one, n_locations)
            return one
    _check_perm(one, per)
    return [f * per + i for f in range(fingers) for i in one]


def _check_perm(order: list[int], n: int) -> None:
    if sorted(order) != list(range(n)):
        raise GraphError(f'location order must be a permutation of 0..{n - 1} '
                         f'(0-based), got {order}')
