"""Offline reading of ``dvs_msgs/msg/EventArray`` (event cameras used as tactile sensors).

The message definitions are registered with a rosbags typestore
(:func:`register_dvs_types`); pixel (x, y) maps to a location index through an (H, W)
integer map (−1 = pixel not used). Unmapped events are counted, never silently dropped.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .errors import RangeError, SizeError, TimeError
from .events import EVENT_DTYPE
from .pointcloud import stamp_to_ns

__all__ = ['DVS_EVENT_MSG', 'DVS_EVENTARRAY_MSG', 'register_dvs_types',
           'eventarray_to_events', 'grid_location_map']

DVS_EVENT_MSG = """uint16 x
uint16 y
builtin_interfaces/Time ts
bool polarity
"""
DVS_EVENTARRAY_MSG = """std_msgs/Header header
uint32 height
uint32 width
dvs_msgs/Event[] events
"""


def register_dvs_types(typestore: Any) -> Any:
    """Register ``dvs_msgs/msg/Event`` and ``dvs_msgs/msg/EventArray``; returns it."""
    from rosbags.typesys import get_types_from_msg
    types = {}
    types.update(get_types_from_msg(DVS_EVENT_MSG, 'dvs_msgs/msg/Event'))
    types.update(get_types_from_msg(DVS_EVENTARRAY_MSG, 'dvs_msgs/msg/EventArray'))
    typestore.register(types)
    return typestore


def grid_location_map(height: int, width: int, rows: int, cols: int) -> np.ndarray:
    """(H, W) map pooling the image into a rows × cols grid of locations (row-major)."""
    r = (np.arange(height) * rows) // height
    c = (np.arange(width) * cols) // width
    return (r[:, None] * cols + c[None, :]).astype(np.int64)


def eventarray_to_events(msg: Any, location_map: np.ndarray) -> tuple[np.ndarray, int]:
    """Decode an EventArray into location events.

    Args:
        msg: ``dvs_msgs/msg/EventArray`` (rosbags dataclass).
        location_map: (H, W) int, location of each pixel, −1 = unused.

    Returns:
        ``(events, n_unmapped)``: sorted :data:`EVENT_DTYPE` events of the mapped pixels and
        the number of events whose pixel maps to −1.

    Raises:
        RangeError: a pixel outside the map; SizeError: map smaller than the sensor;
        TimeError: a negative event time (``bad_time``).
    """
    location_map = np.asarray(location_map)
    h, w = int(msg.height), int(msg.width)
    if h and w and (location_map.shape[0] < h or location_map.shape[1] < w):
        raise SizeError(f'location map {location_map.shape} smaller than sensor {h}x{w}',
                        'size_mismatch')
    evs = msg.events
    n = len(evs)
    x = np.fromiter((e.x for e in evs), dtype=np.int64, count=n)
    y = np.fromiter((e.y for e in evs), dtype=np.int64, count=n)
    t = np.fromiter((stamp_to_ns(e.ts) for e in evs), dtype=np.int64, count=n)
    p = np.fromiter((bool(e.polarity) for e in evs), dtype=np.uint8, count=n)
    if n and t.min() < 0:
        raise TimeError(f'{int((t < 0).sum())} of {n} event times are negative (min '
                        f'{int(t.min())} ns)', 'bad_time')
    if n and (x.max() >= location_map.shape[1] or y.max() >= location_map.shape[0]):
        raise RangeError(f'pixel outside the location map {location_map.shape}',
                         'taxel_out_of_range')
    loc = location_map[y, x] if n else np.zeros(0, np.int64)
    keep = loc >= 0
    out = np.empty(int(keep.sum()), dtype=EVENT_DTYPE)
    out['t'], out['taxel'], out['polarity'] = t[keep], loc[keep], p[keep]
    order = np.argsort(out['t'], kind='stable')
    return out[order], int(n - keep.sum())
