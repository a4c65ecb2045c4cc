"""The in-memory event representation shared by adapters, binning, bags and the nodes.

``EVENT_DTYPE = [('t', '<i8'), ('taxel', '<u2'), ('polarity', 'u1')]``: ``t`` absolute
nanoseconds (``header.stamp`` + per-event offset), ``taxel`` the 0-based location index,
``polarity`` 1 = pressure up / ON, 0 = down / OFF. Arrays are sorted by ``t`` within a
packet (``docs/interfaces.md``).
"""
from __future__ import annotations

import numpy as np

__all__ = ['EVENT_DTYPE', 'empty_events', 'make_events', 'concat_events', 'check_sorted']

EVENT_DTYPE = np.dtype([('t', '<i8'), ('taxel', '<u2'), ('polarity', 'u1')])


def empty_events(n: int = 0) -> np.ndarray:
    """An (n,) zero-filled event array."""
    return np.zeros(n, dtype=EVENT_DTYPE)


def make_events(t_ns, taxel, polarity, *, sort: bool = True) -> np.ndarray:
    """Build an event array from three equal-length columns.

    Args:
        t_ns: (E,) absolute times in ns (int).
        taxel: (E,) 0-based location indices.
        polarity: (E,) 0/1.
        sort: stable-sort by ``t`` (ties keep their order).
    """
    t_ns = np.asarray(t_ns, dtype=np.int64)
    ev = np.empty(t_ns.shape[0], dtype=EVENT_DTYPE)
    ev['t'] = t_ns
    ev['taxel'] = taxel
    ev['polarity'] = polarity
    if sort and ev.shape[0] > 1 and np.any(np.diff(t_ns) < 0):
        ev = ev[np.argsort(t_ns, kind='stable')]
    return ev


def concat_events(parts) -> np.ndarray:
    """Concatenate event arrays (each already ``EVENT_DTYPE``) into one."""
    parts = [np.asarray(p, dtype=EVENT_DTYPE) for p in parts]
    if not parts:
        return empty_events()
    return np.concatenate(parts)


def check_sorted(events: np.ndarray) -> bool:
    """True when ``events['t']`` is non-decreasing."""
    t = events['t']
    return bool(t.shape[0] < 2 or np.all(t[1:] >= t[:-1]))
