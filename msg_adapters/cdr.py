"""A fast path for reading ``sensor_msgs/PointCloud2`` straight from CDR bytes.

Bag reading spends most of its time deserialising messages into objects; an event
packet only needs its header, fields and a view of its data. :func:`pointcloud2_from_cdr`
parses the CDR (XCDR1, little-endian, as rosbag2 stores it) with ``struct`` and returns a
light object with the PointCloud2 attribute names, whose ``data`` is a zero-copy numpy
view of the buffer — so :func:`msg_adapters.pointcloud.pointcloud2_to_events` decodes it
like any other message; :func:`pointcloud2_to_cdr` writes an event packet's CDR directly
(byte-identical to rosbags' ``serialize_cdr``, tested). Anything unexpected raises
:class:`CdrError`; callers then fall back to the full deserialiser (rosbags), so the fast
path never changes results (tested against rosbags on many packets). It refuses what
rosbags refuses: a string without its NUL terminator, more than 3 bytes (padding) after
the last field (both tested against rosbags on the same bytes).
"""
from __future__ import annotations

import functools
import struct
from types import SimpleNamespace
from typing import Any, NamedTuple

import numpy as np

__all__ = ['CdrError', 'PointFieldRecord', 'pointcloud2_from_cdr', 'pointcloud2_to_cdr']

_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')
_U32U32 = struct.Struct('<II')


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR PointCloud2 this parser understands."""


class PointFieldRecord(NamedTuple):
    """One ``sensor_msgs/PointField`` as parsed from CDR (immutable, hashable: a packet's
    ``fields`` tuple is a cache key for its checked layout, ``msg_adapters.pointcloud``)."""

    name: str
    offset: int
    datatype: int
    count: int


#: CDR bytes of a fields sequence (count, the PointFields, is_bigendian and its padding)
#: -> (the parsed records, is_bigendian); a stream repeats one such block in every
#: packet, so it is parsed once (bounded: a few layouts per process)
_FIELD_BLOCKS: dict[bytes, tuple[tuple[PointFieldRecord, ...], bool]] = {}
_MAX_FIELD_BLOCKS = 16


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n == 0 or pos + n > len(buf):
        raise CdrError('bad string length')
    if buf[pos + n - 1] != 0:   # rosbags (check_string) refuses this too
        raise CdrError(f'missing string terminator at offset {pos + n - 1}')
    s = bytes(buf[pos:pos + n - 1]).decode()
    return s, pos + n


def _align(pos: int, k: int) -> int:
    # alignment is relative to the payload start (after the 4-byte encapsulation header)
    return 4 + ((pos - 4 + k - 1) // k) * k


def pointcloud2_from_cdr(raw: Any) -> SimpleNamespace:
    """Parse CDR bytes of a PointCloud2.

    Args:
        raw: ``bytes`` / memoryview / uint8 array of one serialised message.

    Returns:
        An object with ``header.stamp.sec/nanosec``, ``header.frame_id``, ``height``,
        ``width``, ``fields`` (a tuple of :class:`PointFieldRecord`: ``name``, ``offset``,
        ``datatype``, ``count``),
        ``is_bigendian``, ``point_step``, ``row_step``, ``data`` (uint8 numpy view) and
        ``is_dense``.

    Raises:
        CdrError: not little-endian CDR, truncated, or inconsistent lengths.
    """
    buf = memoryview(raw).cast('B') if not isinstance(raw, memoryview) else raw.cast('B')
    if len(buf) < 8 or buf[0] != 0 or buf[1] != 1:
        raise CdrError('not a little-endian CDR message')
    try:
        sec, nsec = _I32U32.unpack_from(buf, 4)
        frame_id, pos = _string(buf, 12)
        pos = _align(pos, 4)
        height, width = _U32U32.unpack_from(buf, pos)
        pos += 8
        fields, is_bigendian, pos = _field_block(buf, pos)
        point_step, row_step = _U32U32.unpack_from(buf, pos)
        pos += 8
        (nd,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + nd + 1 > len(buf):
            raise CdrError('truncated data')
        data = np.frombuffer(buf, dtype=np.uint8, count=nd, offset=pos)
        is_dense = bool(buf[pos + nd])
        # rosbags allows at most 3 bytes (padding) after the last field, as here
        if len(buf) - (pos + nd + 1) > 3:
            raise CdrError(f'{len(buf) - (pos + nd + 1)} bytes after the message')
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise CdrError(f'truncated or malformed PointCloud2 CDR ({exc})') from exc
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nsec), frame_id=frame_id)
    return SimpleNamespace(header=header, height=height, width=width, fields=fields,
                           is_bigendian=is_bigendian, point_step=point_step,
                           row_step=row_step, data=data, is_dense=is_dense)


def _field_block(buf: memoryview, pos: int
                 ) -> tuple[tuple[PointFieldRecord, ...], bool, int]:
    """The fields sequence and ``is_bigendian`` at ``pos`` (4-aligned); the position of
    ``point_step`` after them. A block seen before is compared, not parsed."""
    for block, (fields, big) in _FIELD_BLOCKS.items():
        end = pos + len(block)
        if buf[pos:end] == block:
            return fields, big, end
    start = pos
    (nf,) = _U32.unpack_from(buf, pos)
    pos += 4
    if nf > 64:
        raise CdrError('implausible field count')
    parsed = []
    for _ in range(nf):
        name, pos = _string(buf, pos)
        pos = _align(pos, 4)
        (offset,) = _U32.unpack_from(buf, pos)
        datatype = buf[pos + 4]
        pos = _align(pos + 5, 4)
        (count,) = _U32.unpack_from(buf, pos)
        pos += 4
        parsed.append(PointFieldRecord(name, offset, datatype, count))
    big = bool(buf[pos])
    pos = _align(pos + 1, 4)
    if pos > len(buf):
        raise CdrError('truncated fields')
    fields = tuple(parsed)
    if len(_FIELD_BLOCKS) < _MAX_FIELD_BLOCKS:
        _FIELD_BLOCKS[bytes(buf[start:pos])] = (fields, big)
    return fields, big, pos


def _cdr_string(s: str) -> bytes:
    b = s.encode() + b'\x00'
    return _U32.pack(len(b)) + b


@functools.lru_cache(maxsize=256)
def _frame_block(frame_id: str) -> bytes:
    """frame_id string + padding to 4 (the block starts at offset 12, 4-aligned)."""
    b = _cdr_string(frame_id)
    return b + b'\x00' * (-len(b) % 4)


@functools.lru_cache(maxsize=4)
def _fields_block(time_encoding: str) -> bytes:
    """Field count + the three PointFields (starts 4-aligned, so it is constant)."""
    from .pointcloud import _WIRE
    spec = _WIRE[time_encoding][1]
    out = [_U32.pack(len(spec))]
    for name, off, dt in spec:
        b = _cdr_string(name)
        out += [b, b'\x00' * (-len(b) % 4), _U32.pack(off), bytes([dt, 0, 0, 0]),
                _U32.pack(1)]
    out.append(b'\x00\x00\x00\x00')   # is_bigendian = False + padding to 4
    return b''.join(out)


def pointcloud2_to_cdr(events: np.ndarray, *, frame_id: str, stamp_ns: int | None = None,
                       time_encoding: str = 'uint32_ns') -> bytes:
    """CDR bytes of the event packet ``events_to_pointcloud2`` would build.

    Args and checks as :func:`msg_adapters.pointcloud.events_to_pointcloud2`.
    """
    from .pointcloud import _wire_buffer
    raw, stamp_ns, wire = _wire_buffer(events, stamp_ns, time_encoding)
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    n = raw.shape[0] // wire.itemsize
    step = wire.itemsize
    return b''.join((b'\x00\x01\x00\x00', _I32U32.pack(sec, nsec), _frame_block(frame_id),
                     _U32U32.pack(1, n), _fields_block(time_encoding),
                     _U32U32.pack(step, step * n), _U32.pack(raw.shape[0]), raw.tobytes(),
                     b'\x01'))
