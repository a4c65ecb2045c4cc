"""``msg_adapters.pointcloud``: PointCloud2 event packets: round trips (both time encodings,
rclpy and rosbags message classes, both bag storages) and every bad-input case raising its typed
error."""
from __future__ import annotations

import numpy as np
import pytest

from msg_adapters.errors import AdapterError, FieldError, RangeError, SizeError, TimeError
from msg_adapters.events import EVENT_DTYPE, make_events
from msg_adapters.pointcloud import (events_to_pointcloud2, pointcloud2_to_events,
                                     pointcloud2_view)
from msg_adapters.types import rclpy_types, rosbags_types

RB = rosbags_types()


def _events(n=200, seed=0, t0=1_700_000_000_123_456_789):
    rng = np.random.default_rng(seed)
    t = t0 + np.sort(rng.integers(0, 3_000_000_000, n))
    return make_events(t, rng.integers(0, 78, n), rng.integers(0, 2, n))


@pytest.fixture(params=['rclpy', 'rosbags'])
def types(request):
    return rclpy_types() if request.param == 'rclpy' else RB


@pytest.mark.parametrize('enc', ['uint32_ns', 'float64_s'])
def test_round_trip(types, enc):
    ev = _events()
    msg = events_to_pointcloud2(ev, types, frame_id='finger1', time_encoding=enc)
    assert msg.width == 200 and msg.header.frame_id == 'finger1'
    assert isinstance(msg.data, bytes if types.kind == 'rclpy' else np.ndarray) or \
        type(msg.data).__name__ == 'array'
    out = pointcloud2_to_events(msg, n_taxels=78)
    assert out.dtype == EVENT_DTYPE
    np.testing.assert_array_equal(out, ev)


def test_view_is_zero_copy():
    ev = _events()
    msg = events_to_pointcloud2(ev, RB, frame_id='f')
    view, enc = pointcloud2_view(msg)
    assert enc == 'uint32_ns'
    assert np.shares_memory(view, msg.data)


def test_rclpy_serialisation_reads_in_rosbags_and_back():
    """A packet serialised by rclpy deserialises in rosbags (zero-copy from a memoryview)
    to the same events, and rosbags' serialisation deserialises in rclpy likewise.
    (Bytes are compared after decoding: CDR alignment padding is not defined content.)"""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2
    ev = _events(50)
    raw = serialize_message(events_to_pointcloud2(ev, rclpy_types(), frame_id='f'))
    msg = RB.typestore.deserialize_cdr(memoryview(raw), 'sensor_msgs/msg/PointCloud2')
    np.testing.assert_array_equal(pointcloud2_to_events(msg), ev)
    raw_rb = RB.typestore.serialize_cdr(events_to_pointcloud2(ev, RB, frame_id='f'),
                                        'sensor_msgs/msg/PointCloud2')
    back = deserialize_message(bytes(raw_rb), PointCloud2)
    np.testing.assert_array_equal(pointcloud2_to_events(back), ev)
    assert len(raw) == len(raw_rb)


def test_extra_fields_and_padding_are_honoured():
    """A foreign layout: extra float32 'pressure' field first, t as float64, padding to 24 B."""
    ev = _events(30)
    stamp = int(ev['t'][0]) - 1000
    wire = np.dtype({'names': ['pressure', 'taxel', 't', 'polarity'],
                     'formats': ['<f4', '<u2', '<f8', 'u1'], 'offsets': [0, 4, 8, 17],
                     'itemsize': 24})
    buf = np.zeros(30, wire)
    buf['pressure'] = 3.5
    buf['taxel'] = ev['taxel']
    buf['t'] = (ev['t'] - stamp) / 1e9
    buf['polarity'] = ev['polarity']
    PF = RB.PointField
    msg = RB.PointCloud2(header=RB.header(stamp, 'x'), height=1, width=30,
                         fields=[PF(name='pressure', offset=0, datatype=7, count=1),
                                 PF(name='taxel', offset=4, datatype=4, count=1),
                                 PF(name='t', offset=8, datatype=8, count=1),
                                 PF(name='polarity', offset=17, datatype=2, count=1)],
                         is_bigendian=False, point_step=24, row_step=24 * 30,
                         data=buf.view(np.uint8).reshape(-1), is_dense=True)
    np.testing.assert_array_equal(pointcloud2_to_events(msg), ev)


def test_empty_packet_is_valid(types):
    msg = events_to_pointcloud2(np.zeros(0, EVENT_DTYPE), types, frame_id='f', stamp_ns=5)
    out = pointcloud2_to_events(msg)
    assert out.shape == (0,) and out.dtype == EVENT_DTYPE


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
@pytest.mark.parametrize('enc', ['uint32_ns', 'float64_s'])
def test_bag_round_trip(tmp_path, storage, enc):
    """Packets written to a real rosbag2 bag and read back decode to the same events."""
    from lsn_ros.data.bags import iter_event_packets, write_event_bag
    ev = _events(1000)
    path = tmp_path / 'b'
    write_event_bag(path, ev, storage=storage, packet_ns=100_000_000, time_encoding=enc,
                    frame_id='finger0')
    packets = list(iter_event_packets(path))
    assert len(packets) > 5
    got = np.concatenate([p.events for p in packets])
    np.testing.assert_array_equal(got, ev)
    assert all(p.frame_id == 'finger0' for p in packets)


# ----------------------------------------------------------------------------- bad input

def _msg(**over):
    ev = _events(10)
    msg = events_to_pointcloud2(ev, RB, frame_id='f')
    for k, v in over.items():
        setattr(msg, k, v)
    return msg


def test_missing_field():
    msg = _msg()
    msg.fields = [f for f in msg.fields if f.name != 'polarity']
    with pytest.raises(FieldError, match="lacks field 'polarity'") as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'missing_field'


@pytest.mark.parametrize('name,dt,match', [('t', 7, "field 't' has PointField datatype 7"),
                                           ('taxel', 7, "'taxel' has PointField datatype"),
                                           ('polarity', 8, "'polarity' has PointField")])
def test_wrong_datatype(name, dt, match):
    msg = _msg()
    for f in msg.fields:
        if f.name == name:
            f.datatype = dt
    with pytest.raises(FieldError, match=match) as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'bad_datatype'


def test_big_endian_refused():
    with pytest.raises(FieldError, match='big-endian') as exc:
        pointcloud2_to_events(_msg(is_bigendian=True))
    assert exc.value.reason == 'bad_datatype'


@pytest.mark.parametrize('over,match', [
    ({'point_step': 4}, 'does not fit point_step 4'),
    ({'row_step': 79}, 'row_step 79 != width 10'),
    ({'width': 11}, 'row_step 80 != width 11'),
    ({'data': np.zeros(79, np.uint8)}, 'data has 79 B'),
])
def test_size_mismatch(over, match):
    with pytest.raises(SizeError, match=match) as exc:
        pointcloud2_to_events(_msg(**over))
    assert exc.value.reason == 'size_mismatch'
    assert isinstance(exc.value, AdapterError) and isinstance(exc.value, ValueError)


def test_taxel_out_of_range():
    ev = _events(10)
    ev['taxel'] %= 39
    ev['taxel'][3] = 39
    pointcloud2_to_events(events_to_pointcloud2(ev, RB, frame_id='f'), n_taxels=40)
    with pytest.raises(RangeError, match='taxel 39 out of range for 39') as exc:
        pointcloud2_to_events(events_to_pointcloud2(ev, RB, frame_id='f'), n_taxels=39)
    assert exc.value.reason == 'taxel_out_of_range'


def test_bad_polarity():
    msg = _msg()
    msg.data = msg.data.copy()
    msg.data[6] = 2
    with pytest.raises(RangeError, match='polarity must be 0') as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'bad_polarity'


def test_non_monotonic_times():
    msg = _msg()
    view, _ = pointcloud2_view(msg)
    data = msg.data.copy()
    v = np.frombuffer(data, dtype=view.dtype)
    v2 = v.view(np.ndarray)
    t = np.array(v2['t'])
    t[5] = 0
    raw = np.zeros(10, np.dtype({'names': ['t'], 'formats': ['<u4'], 'offsets': [0],
                                 'itemsize': 8}))
    data.view(raw.dtype)['t'] = t
    msg.data = data
    with pytest.raises(TimeError, match='decrease within the packet') as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'non_monotonic'


def test_negative_and_non_finite_float_times():
    ev = _events(10)
    msg = events_to_pointcloud2(ev, RB, frame_id='f', time_encoding='float64_s')
    tv = msg.data.view(np.dtype({'names': ['t'], 'formats': ['<f8'], 'offsets': [0],
                                 'itemsize': 16}))
    tv['t'][0] = -0.5
    with pytest.raises(TimeError, match='negative float64 time') as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'bad_time'
    tv['t'][0] = np.nan
    with pytest.raises(AdapterError, match='NaN/inf') as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'non_finite'


@pytest.mark.parametrize('offset_s', [1e10, 9.3e9, 1e300])
def test_float_offsets_past_int64_ns_are_bad_time_not_garbage(offset_s):
    """1e10 s after the stamp overflows int64 ns (numpy would cast it to about -9.2e18
    with only a RuntimeWarning): the packet is refused as ``bad_time`` before any cast."""
    import warnings
    ev = _events(10)
    msg = events_to_pointcloud2(ev, RB, frame_id='f', time_encoding='float64_s')
    tv = msg.data.view(np.dtype({'names': ['t'], 'formats': ['<f8'], 'offsets': [0],
                                 'itemsize': 16}))
    tv['t'][-1] = offset_s
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # no numpy overflow warning on the way
        with pytest.raises(TimeError, match='representable range') as exc:
            pointcloud2_to_events(msg)
    assert exc.value.reason == 'bad_time'
    tv['t'][-1] = 3600.0  # an hour after the stamp is representable: decoded exactly
    out = pointcloud2_to_events(msg)
    assert int(out['t'][-1]) == int(ev['t'][0]) + 3_600_000_000_000


def test_encoder_refuses_unrepresentable_times():
    ev = _events(10)
    with pytest.raises(TimeError, match='precedes stamp'):
        events_to_pointcloud2(ev, RB, frame_id='f', stamp_ns=int(ev['t'][-1]))
    ev['t'][-1] = ev['t'][0] + (1 << 32)
    with pytest.raises(TimeError, match=r'2\^32 ns'):
        events_to_pointcloud2(ev, RB, frame_id='f')
    events_to_pointcloud2(ev, RB, frame_id='f', time_encoding='float64_s')  # fine
    with pytest.raises(ValueError, match='time_encoding must be one of'):
        events_to_pointcloud2(ev, RB, frame_id='f', time_encoding='ms')


def test_negative_stamp():
    msg = _msg()
    msg.header.stamp.sec = -1
    with pytest.raises(TimeError, match='header.stamp is negative') as exc:
        pointcloud2_to_events(msg)
    assert exc.value.reason == 'bad_time'


@pytest.mark.parametrize('enc', ['uint32_ns', 'float64_s'])
def test_fast_cdr_path_equals_rosbags(enc):
    """msg_adapters.cdr parses the same PointCloud2 as rosbags' deserialiser (frame ids of
    every length for the string alignment, empty packets), and refuses bad bytes."""
    from msg_adapters.cdr import CdrError, pointcloud2_from_cdr
    ts = RB.typestore
    for n, fid in [(0, 'f'), (1, 'ab'), (7, 'abc'), (100, 'finger1'), (33, 'tactile_x')]:
        ev = _events(n, seed=n)
        msg = events_to_pointcloud2(ev, RB, frame_id=fid, time_encoding=enc,
                                    stamp_ns=int(ev['t'][0]) if n else 123)
        raw = ts.serialize_cdr(msg, 'sensor_msgs/msg/PointCloud2')
        fast = pointcloud2_from_cdr(raw)
        ref = ts.deserialize_cdr(raw, 'sensor_msgs/msg/PointCloud2')
        assert fast.header.frame_id == fid and fast.width == n
        assert [(f.name, f.offset, f.datatype, f.count) for f in fast.fields] == \
            [(f.name, f.offset, f.datatype, f.count) for f in ref.fields]
        assert (fast.point_step, fast.row_step, fast.is_dense) == \
            (ref.point_step, ref.row_step, ref.is_dense)
        np.testing.assert_array_equal(pointcloud2_to_events(fast), pointcloud2_to_events(ref))
        np.testing.assert_array_equal(pointcloud2_to_events(fast), ev)
        with pytest.raises(CdrError):
            pointcloud2_from_cdr(raw[: len(raw) // 2])
    with pytest.raises(CdrError, match='little-endian'):
        pointcloud2_from_cdr(b'\x00\x00\x00\x00' + bytes(40))


def test_fast_cdr_parses_each_field_layout_once_and_each_packet_as_rosbags():
    """The CDR parser keeps each fields block it has parsed and the view the checked layout
    of each: packets of several layouts, interleaved and repeated (the second time from
    those caches), give rosbags' fields and the same events or the same refusal."""
    from msg_adapters.cdr import pointcloud2_from_cdr
    from msg_adapters.pointcloud import pointcloud2_view
    ts = RB.typestore
    base = events_to_pointcloud2(_events(12, seed=5), RB, frame_id='finger1')
    PF = RB.PointField
    layouts = {
        'wire': list(base.fields),
        'reordered': [base.fields[2], base.fields[0], base.fields[1]],
        'no polarity': [f for f in base.fields if f.name != 'polarity'],
        'taxel float': [PF(name=f.name, offset=f.offset, datatype=7 if f.name == 'taxel'
                           else f.datatype, count=f.count) for f in base.fields],
        'count 2': [PF(name=f.name, offset=f.offset, datatype=f.datatype,
                       count=2 if f.name == 't' else 1) for f in base.fields],
        'extra field': [*base.fields, PF(name='pressure', offset=7, datatype=2, count=1)],
    }
    raws = {}
    for name, fields in layouts.items():
        base.fields = fields
        raws[name] = ts.serialize_cdr(base, 'sensor_msgs/msg/PointCloud2')

    def outcome(msg):
        try:
            return pointcloud2_to_events(msg)
        except AdapterError as exc:
            return exc.reason
    for name in list(raws) * 2:
        fast = pointcloud2_from_cdr(raws[name])
        ref = ts.deserialize_cdr(raws[name], 'sensor_msgs/msg/PointCloud2')
        assert [tuple(f) for f in fast.fields] == \
            [(f.name, f.offset, f.datatype, f.count) for f in ref.fields], name
        got, want = outcome(fast), outcome(ref)
        if isinstance(want, str):
            assert got == want, name
        else:
            np.testing.assert_array_equal(got, want)
    assert isinstance(outcome(pointcloud2_from_cdr(raws['reordered'])), np.ndarray)
    assert outcome(pointcloud2_from_cdr(raws['no polarity'])) == 'missing_field'
    # a tuple of rclpy-like (unhashable) fields is checked without the cache
    msg = _msg()
    msg.fields = tuple(msg.fields)
    assert pointcloud2_view(msg)[1] == 'uint32_ns'


@pytest.mark.parametrize('enc', ['uint32_ns', 'float64_s'])
def test_fast_cdr_writer_is_byte_identical_to_rosbags(enc):
    from msg_adapters.cdr import pointcloud2_to_cdr
    ts = RB.typestore
    for n, fid in [(0, 'f'), (1, 'ab'), (5, 'abc'), (64, 'finger1'), (9, 'tactile_xy')]:
        ev = _events(n, seed=n)
        stamp = int(ev['t'][0]) - 17 if n else 99
        ref = ts.serialize_cdr(events_to_pointcloud2(ev, RB, frame_id=fid, stamp_ns=stamp,
                                                     time_encoding=enc),
                               'sensor_msgs/msg/PointCloud2')
        fast = pointcloud2_to_cdr(ev, frame_id=fid, stamp_ns=stamp, time_encoding=enc)
        assert bytes(ref) == fast
    with pytest.raises(TimeError, match='precedes stamp'):
        pointcloud2_to_cdr(_events(3), frame_id='f', stamp_ns=int(_events(3)['t'][-1]))
