"""``sensor_msgs/PointCloud2`` event packets ↔ :data:`~msg_adapters.events.EVENT_DTYPE`.

Wire contract (README "Event messages"): height 1, width E = number of events, one point
per event with named fields at least

- ``taxel`` — UINT16 (any unsigned/signed integer PointField type is accepted), 0-based;
- ``polarity`` — UINT8 (integer), 1 = pressure up / ON, 0 = down / OFF;
- ``t`` — either UINT32 nanoseconds after ``header.stamp`` or FLOAT64 seconds after
  ``header.stamp``; the encoding is detected from the field's datatype.

Extra fields are ignored, padding and ``point_step`` are honoured, ``header.frame_id``
names the finger / sensor. Decoding is duck-typed: ``msg.data`` may be rclpy's
``array.array('B')``, a rosbags numpy uint8 array, ``bytes`` or a memoryview; the packet is
read through a zero-copy numpy structured view (:func:`pointcloud2_view`).
"""
from __future__ import annotations

import functools
from typing import Any

import numpy as np

from .errors import FieldError, NonFiniteError, RangeError, SizeError, TimeError
from .events import EVENT_DTYPE, empty_events
from .types import MessageTypes

__all__ = ['pointcloud2_view', 'pointcloud2_to_events', 'events_to_pointcloud2',
           'stamp_to_ns', 'TIME_ENCODINGS', 'POINTFIELD_DTYPES', 'MAX_TIME_NS']

# PointField datatype constants (sensor_msgs/msg/PointField) -> numpy little-endian dtype.
POINTFIELD_DTYPES = {1: np.dtype('i1'), 2: np.dtype('u1'), 3: np.dtype('<i2'),
                     4: np.dtype('<u2'), 5: np.dtype('<i4'), 6: np.dtype('<u4'),
                     7: np.dtype('<f4'), 8: np.dtype('<f8')}
_INT_TYPES = (1, 2, 3, 4, 5, 6)
UINT8, UINT16, UINT32, FLOAT64 = 2, 4, 6, 8
TIME_ENCODINGS = ('uint32_ns', 'float64_s')
_UINT32_SPAN = 1 << 32
#: largest absolute event time (ns) a packet may carry: 2^62 ns (year ~2116) keeps
#: ``stamp + offset`` and later differences far from int64 overflow
MAX_TIME_NS = 1 << 62


def stamp_to_ns(stamp: Any) -> int:
    """``builtin_interfaces/Time`` → integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _as_buffer(data: Any) -> np.ndarray:
    """The message's byte buffer as a uint8 numpy array, without copying."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8) if data.dtype != np.uint8 else data.reshape(-1)
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except TypeError:  # a list of ints (e.g. a hand-built message)
        return np.asarray(data, dtype=np.uint8)


def pointcloud2_view(msg: Any) -> tuple[np.ndarray, str]:
    """Zero-copy structured view of an event packet's ``t``, ``taxel``, ``polarity``.

    Args:
        msg: a ``sensor_msgs/PointCloud2`` (rclpy or rosbags).

    Returns:
        ``(view, time_encoding)``: ``view`` (E,) structured array over ``msg.data`` with
        fields ``t``, ``taxel``, ``polarity`` at their wire offsets and itemsize
        ``point_step``; ``time_encoding`` is ``'uint32_ns'`` or ``'float64_s'``.

    Raises:
        FieldError: a required field is missing (``missing_field``) or has a wrong
            datatype / count, or the cloud is big-endian (``bad_datatype``).
        SizeError: ``point_step`` / ``row_step`` / ``data`` length disagree
            (``size_mismatch``).
    """
    point_step = int(msg.point_step)
    fields, big = msg.fields, bool(msg.is_bigendian)
    if isinstance(fields, tuple):   # records of msg_adapters.cdr: checked once per layout
        try:
            dtype, encoding = _checked_layout(fields, big, point_step)
        except TypeError:   # unhashable fields (a tuple of rclpy PointFields)
            dtype, encoding = _field_layout(fields, big, point_step)
    else:
        dtype, encoding = _field_layout(fields, big, point_step)
    height, width = int(msg.height), int(msg.width)
    row_step = int(msg.row_step)
    n = height * width
    buf = _as_buffer(msg.data)
    if n == 0:
        if buf.shape[0] != height * row_step:
            raise SizeError(f'empty cloud (width {width}) but data has {buf.shape[0]} B',
                            'size_mismatch')
        return np.zeros(0, dtype=dtype), encoding
    if row_step != width * point_step:
        raise SizeError(f'row_step {row_step} != width {width} x point_step {point_step}',
                        'size_mismatch')
    if buf.shape[0] != height * row_step:
        raise SizeError(f'data has {buf.shape[0]} B, expected height {height} x row_step '
                        f'{row_step} = {height * row_step}', 'size_mismatch')
    return np.frombuffer(buf, dtype=dtype, count=n), encoding


def _field_layout(field_seq: Any, is_bigendian: bool, point_step: int
                  ) -> tuple[np.dtype, str]:
    """The structured view dtype (``t``, ``taxel``, ``polarity`` at their offsets,
    itemsize ``point_step``) and time encoding of an event packet's fields; raises the
    field errors of :func:`pointcloud2_view`."""
    fields = {f.name: f for f in field_seq}
    for name in ('t', 'taxel', 'polarity'):
        if name not in fields:
            raise FieldError(f'PointCloud2 event packet lacks field {name!r} (has '
                             f'{sorted(fields)}); see README "Event messages"',
                             'missing_field')
    ft, fx, fp = fields['t'], fields['taxel'], fields['polarity']
    if ft.datatype == UINT32:
        encoding = 'uint32_ns'
    elif ft.datatype == FLOAT64:
        encoding = 'float64_s'
    else:
        raise FieldError(f"field 't' has PointField datatype {ft.datatype}; expected "
                         f'UINT32 ({UINT32}, ns after header.stamp) or FLOAT64 ({FLOAT64}, '
                         's after header.stamp)', 'bad_datatype')
    for f in (fx, fp):
        if f.datatype not in _INT_TYPES:
            raise FieldError(f'field {f.name!r} has PointField datatype {f.datatype}; '
                             f'expected an integer type (taxel UINT16, polarity UINT8)',
                             'bad_datatype')
    for f in (ft, fx, fp):
        if int(f.count) != 1:
            raise FieldError(f'field {f.name!r} has count {f.count}; expected 1',
                             'bad_datatype')
    if is_bigendian:
        raise FieldError('big-endian PointCloud2 is not supported', 'bad_datatype')
    names = ('t', 'taxel', 'polarity')
    dts = [POINTFIELD_DTYPES[int(fields[k].datatype)] for k in names]
    offs = [int(fields[k].offset) for k in names]
    for k, dt, off in zip(names, dts, offs):
        if off < 0 or off + dt.itemsize > point_step:
            raise SizeError(f'field {k!r} at offset {off} ({dt.itemsize} B) does not fit '
                            f'point_step {point_step}', 'size_mismatch')
    return _view_dtype(tuple(dts), tuple(offs), point_step), encoding


#: :func:`_field_layout` of hashable fields (``msg_adapters.cdr`` records), once per layout
_checked_layout = functools.lru_cache(maxsize=64)(_field_layout)


@functools.lru_cache(maxsize=64)
def _view_dtype(dts: tuple, offs: tuple, point_step: int) -> np.dtype:
    return np.dtype({'names': ['t', 'taxel', 'polarity'], 'formats': list(dts),
                     'offsets': list(offs), 'itemsize': point_step})


def pointcloud2_to_events(msg: Any, *, n_taxels: int | None = None,
                          check_monotonic: bool = True) -> np.ndarray:
    """Decode an event packet into absolute-time events.

    Args:
        msg: ``sensor_msgs/PointCloud2`` event packet (rclpy or rosbags).
        n_taxels: when given, every ``taxel`` must be ``< n_taxels``.
        check_monotonic: refuse packets whose times decrease.

    Returns:
        events: (E,) :data:`EVENT_DTYPE`, ``t = header.stamp + offset`` in ns. An empty
        packet (width 0) is valid and returns an empty array.

    Raises:
        FieldError, SizeError: see :func:`pointcloud2_view`.
        NonFiniteError: NaN/inf float64 times (``non_finite``).
        TimeError: negative offsets or absolute times, ``header.stamp.nanosec`` outside
            ``[0, 1e9)``, or FLOAT64 offsets whose absolute
            time would pass :data:`MAX_TIME_NS` (e.g. ``1e10`` s; ``bad_time``), decreasing
            times (``non_monotonic``).
        RangeError: taxel ``>= n_taxels`` or (wider integer fields) past the uint16
            location index (``taxel_out_of_range``), polarity not 0/1
            (``bad_polarity``).
    """
    view, encoding = pointcloud2_view(msg)
    n = view.shape[0]
    if n == 0:
        return empty_events()
    if not 0 <= int(msg.header.stamp.nanosec) < 1_000_000_000:
        raise TimeError(f'header.stamp.nanosec {int(msg.header.stamp.nanosec)} is outside '
                        '[0, 1e9)', 'bad_time')
    stamp = stamp_to_ns(msg.header.stamp)
    if stamp < 0:
        raise TimeError(f'header.stamp is negative ({stamp} ns)', 'bad_time')
    out = np.empty(n, dtype=EVENT_DTYPE)
    t_raw = view['t']
    if encoding == 'uint32_ns':
        out['t'] = t_raw
        out['t'] += stamp
    else:
        if not np.all(np.isfinite(t_raw)):
            raise NonFiniteError(f'{int(np.sum(~np.isfinite(t_raw)))} of {n} event times '
                                 f'are NaN/inf', 'non_finite')
        if np.any(t_raw < 0):
            raise TimeError(f'negative float64 time offsets (min {float(t_raw.min())} s)',
                            'bad_time')
        t_max = float(t_raw.max())
        if t_max * 1e9 > MAX_TIME_NS - stamp:  # checked in float before any int cast
            raise TimeError(f'float64 time offset {t_max:g} s after header.stamp is past '
                            f'the representable range (absolute time must stay below '
                            f'2^62 ns)', 'bad_time')
        out['t'] = np.rint(t_raw * 1e9).astype(np.int64) + stamp
    taxel = view['taxel']
    if taxel.dtype.kind == 'i' and np.any(taxel < 0):
        raise RangeError(f'negative taxel index (min {int(taxel.min())})',
                         'taxel_out_of_range')
    if taxel.dtype.itemsize > 2 and int(taxel.max()) > 0xFFFF:
        # a UINT32 taxel 65539 would become 3 in the uint16 event array
        raise RangeError(f'taxel {int(taxel.max())} does not fit the uint16 location index '
                         f'(frame {msg.header.frame_id!r})', 'taxel_out_of_range')
    if n_taxels is not None:
        tmax = int(taxel.max())
        if tmax >= n_taxels:
            raise RangeError(f'taxel {tmax} out of range for {n_taxels} taxels '
                             f'(frame {msg.header.frame_id!r})', 'taxel_out_of_range')
    out['taxel'] = taxel
    pol = view['polarity']
    if pol.max() > 1 or (pol.dtype.kind == 'i' and pol.min() < 0):
        raise RangeError('polarity must be 0 (OFF/down) or 1 (ON/up), got values '
                         f'{sorted(set(np.unique(pol).tolist()) - {0, 1})[:5]}',
                         'bad_polarity')
    out['polarity'] = pol
    if check_monotonic and n > 1:
        t = out['t']
        dec = t[1:] < t[:-1]
        if dec.any():
            bad = np.flatnonzero(dec)
            i = int(bad[0])
            raise TimeError(f'event times decrease within the packet ({bad.size} times; '
                            f'first at index {i + 1}: {int(t[i + 1])} ns < {int(t[i])} ns)',
                            'non_monotonic')
    return out


_WIRE = {
    'uint32_ns': (np.dtype({'names': ['t', 'taxel', 'polarity'], 'formats': ['<u4', '<u2', 'u1'],
                            'offsets': [0, 4, 6], 'itemsize': 8}),
                  (('t', 0, UINT32), ('taxel', 4, UINT16), ('polarity', 6, UINT8))),
    'float64_s': (np.dtype({'names': ['t', 'taxel', 'polarity'], 'formats': ['<f8', '<u2', 'u1'],
                            'offsets': [0, 8, 10], 'itemsize': 16}),
                  (('t', 0, FLOAT64), ('taxel', 8, UINT16), ('polarity', 10, UINT8))),
}


def _wire_layout(types: MessageTypes, time_encoding: str) -> tuple[np.dtype, list]:
    """Wire dtype and (fresh: messages are mutable) PointField list of an encoding."""
    wire, spec = _WIRE[time_encoding]
    PF = types.PointField
    return wire, [PF(name=nm, offset=o, datatype=d, count=1) for nm, o, d in spec]


def _wire_buffer(events: np.ndarray, stamp_ns: int | None,
                 time_encoding: str) -> tuple[np.ndarray, int, np.dtype]:
    """Checked wire bytes (uint8), the stamp and the wire dtype of an event packet."""
    if time_encoding not in TIME_ENCODINGS:
        raise ValueError(f'time_encoding must be one of {TIME_ENCODINGS}, '
                         f'got {time_encoding!r}')
    events = np.asarray(events)
    n = events.shape[0]
    t = events['t'].astype(np.int64, copy=False) if n else np.zeros(0, np.int64)
    if stamp_ns is None:
        stamp_ns = int(t[0]) if n else 0
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise TimeError(f'stamp_ns is negative ({stamp_ns})', 'bad_time')
    off = t - stamp_ns
    if n:
        if off.min() < 0:
            raise TimeError(f'event at {int(t[off.argmin()])} ns precedes stamp {stamp_ns} '
                            'ns', 'bad_time')
        if n > 1 and np.any(t[1:] < t[:-1]):
            raise TimeError('events must be sorted by t', 'non_monotonic')
    if time_encoding == 'uint32_ns' and n and off.max() >= _UINT32_SPAN:
        raise TimeError(f'packet spans {int(off.max())} ns > 2^32 ns (4.29 s); split it '
                        "or use time_encoding='float64_s'", 'bad_time')
    wire = _WIRE[time_encoding][0]
    buf = np.zeros(n, dtype=wire)
    if n:
        buf['t'] = off if time_encoding == 'uint32_ns' else off / 1e9
        buf['taxel'] = events['taxel']
        buf['polarity'] = events['polarity']
    raw = buf.view(np.uint8).reshape(-1)
    return raw, stamp_ns, wire


def events_to_pointcloud2(events: np.ndarray, types: MessageTypes, *, frame_id: str,
                          stamp_ns: int | None = None,
                          time_encoding: str = 'uint32_ns') -> Any:
    """Encode events as a PointCloud2 event packet.

    Wire layout: ``uint32_ns`` → ``t`` UINT32 @0, ``taxel`` UINT16 @4, ``polarity`` UINT8
    @6, point_step 8; ``float64_s`` → ``t`` FLOAT64 @0, ``taxel`` @8, ``polarity`` @10,
    point_step 16.

    Args:
        events: (E,) :data:`EVENT_DTYPE`, sorted by ``t``.
        types: message classes (:func:`~msg_adapters.types.rclpy_types` or
            :func:`~msg_adapters.types.rosbags_types`).
        frame_id: ``header.frame_id`` (finger / sensor name).
        stamp_ns: ``header.stamp``; default the first event's time (0 if empty).
        time_encoding: ``'uint32_ns'`` or ``'float64_s'``.

    Raises:
        ValueError: unknown ``time_encoding``.
        TimeError: an event before ``stamp_ns`` or (uint32) more than 2^32 ns after it;
            decreasing times.
    """
    raw, stamp_ns, wire = _wire_buffer(events, stamp_ns, time_encoding)
    n = raw.shape[0] // wire.itemsize
    _, fields = _wire_layout(types, time_encoding)
    return types.PointCloud2(header=types.header(stamp_ns, frame_id), height=1, width=n,
                             fields=fields, is_bigendian=False, point_step=wire.itemsize,
                             row_step=wire.itemsize * n, data=types.uint8_data(raw),
                             is_dense=True)
