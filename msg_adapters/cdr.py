"""A fast path for reading ``sensor_msgs/PointCloud2`` straight from CDR bytes.

Bag reading spends most of its time deserialising messages into objects; an event
packet only needs its header, fields and a view of its data. :func:`pointcloud2_from_cdr`
parses the CDR (XCDR1, little-endian, as rosbag2 stores it) with ``struct`` and returns a
light object with the PointCloud2 attribute names, whose ``data`` is a zero-copy numpy
view of the buffer — so :func:`msg_adapters.pointcloud.pointcloud2_to_events` decodes it
like any other message. Anything unexpected raises :class:`CdrError`; callers then fall
back to the full deserialiser (rosbags), so the fast path never changes results (tested
against rosbags on many packets).
"""
from __future__ import annotations

import struct
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = ['CdrError', 'pointcloud2_from_cdr']

_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')
_U32U32 = struct.Struct('<II')


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR PointCloud2 this parser understands."""


def _string(buf: memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if n == 0 or pos + n > len(buf):
        raise CdrError('bad string length')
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
        ``width``, ``fields`` (``name``, ``offset``, ``datatype``, ``count``),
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
        (nf,) = _U32.unpack_from(buf, pos)
        pos += 4
        if nf > 64:
            raise CdrError('implausible field count')
        fields = []
        for _ in range(nf):
            name, pos = _string(buf, pos)
            pos = _align(pos, 4)
            (offset,) = _U32.unpack_from(buf, pos)
            datatype = buf[pos + 4]
            pos = _align(pos + 5, 4)
            (count,) = _U32.unpack_from(buf, pos)
            pos += 4
            fields.append(SimpleNamespace(name=name, offset=offset, datatype=datatype,
                                          count=count))
        is_bigendian = bool(buf[pos])
        pos = _align(pos + 1, 4)
        point_step, row_step = _U32U32.unpack_from(buf, pos)
        pos += 8
        (nd,) = _U32.unpack_from(buf, pos)
        pos += 4
        if pos + nd + 1 > len(buf):
            raise CdrError('truncated data')
        data = np.frombuffer(buf, dtype=np.uint8, count=nd, offset=pos)
        is_dense = bool(buf[pos + nd])
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise CdrError(f'truncated or malformed PointCloud2 CDR ({exc})') from exc
    header = SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nsec), frame_id=frame_id)
    return SimpleNamespace(header=header, height=height, width=width, fields=fields,
                           is_bigendian=is_bigendian, point_step=point_step,
                           row_step=row_step, data=data, is_dense=is_dense)
