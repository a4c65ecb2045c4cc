"""``msg_adapters.frames``: Float32MultiArray frames (send-on-delta), output builders, dvs
EventArray decoding."""
from __future__ import annotations

import numpy as np
import pytest

from msg_adapters.errors import (AdapterError, FieldError, NonFiniteError, SizeError,
                                 TimeError)
from msg_adapters.frames import frame_to_multiarray, multiarray_to_frame, SendOnDeltaEncoder
from msg_adapters.outputs import (diagnostic_array_to_final_class, FinalClass,
                                  final_class_to_diagnostic_array, format_stamp,
                                  label_to_string_msg, multiarray_msg_to_scores, parse_stamp,
                                  scores_to_multiarray_msg, slip_to_bool_msg,
                                  stamp_to_header_msg, stamp_to_time_msg, time_msg_to_ns)
from msg_adapters.types import rclpy_types, rosbags_types

RB = rosbags_types()


@pytest.fixture(params=['rclpy', 'rosbags'])
def types(request):
    return rclpy_types() if request.param == 'rclpy' else RB


def test_frame_round_trip(types):
    f = np.linspace(-1, 1, 39).astype(np.float32)
    np.testing.assert_array_equal(multiarray_to_frame(frame_to_multiarray(f, types),
                                                      n_taxels=39), f)


def test_frame_errors():
    msg = frame_to_multiarray(np.ones(39), RB)
    with pytest.raises(SizeError, match='expected 78 taxels') as exc:
        multiarray_to_frame(msg, n_taxels=78)
    assert exc.value.reason == 'size_mismatch'
    msg.layout.dim[0].size = 40
    with pytest.raises(SizeError, match='layout needs'):
        multiarray_to_frame(msg)
    bad = np.ones(39, np.float32)
    bad[7] = np.inf
    with pytest.raises(NonFiniteError, match='1 of 39 frame values are NaN/inf') as exc:
        multiarray_to_frame(frame_to_multiarray(bad, RB))
    assert exc.value.reason == 'non_finite'


def test_send_on_delta_worked_example():
    enc = SendOnDeltaEncoder(3, threshold=0.5)
    assert enc.encode(np.array([0.0, 0.0, 0.0]), 0).shape == (0,)  # references only
    ev = enc.encode(np.array([0.6, -0.6, 0.4]), 10)
    assert ev['taxel'].tolist() == [0, 1] and ev['polarity'].tolist() == [1, 0]
    assert ev['t'].tolist() == [10, 10]
    # taxel 2 accumulates from its old reference (0.0): 0.4 -> 0.9 crosses; taxel 0's
    # reference moved to 0.6, so 0.9 does not fire it.
    ev = enc.encode(np.array([0.9, -0.6, 0.9]), 20)
    assert ev['taxel'].tolist() == [2] and ev['polarity'].tolist() == [1]
    with pytest.raises(TimeError, match='previous') as exc:
        enc.encode(np.zeros(3), 5)
    assert exc.value.reason == 'non_monotonic'
    with pytest.raises(SizeError):
        enc.encode(np.zeros(4), 30)
    with pytest.raises(NonFiniteError):
        enc.encode(np.array([0, np.nan, 0]), 30)
    with pytest.raises(ValueError, match='threshold must be'):
        SendOnDeltaEncoder(3, 0.0)


def test_outputs(types):
    assert label_to_string_msg('mug', types.String).data == 'mug'
    assert slip_to_bool_msg(np.True_, types.Bool).data is True
    kw = {} if types.kind == 'rclpy' else {'MultiArrayLayout': types.MultiArrayLayout}
    msg = scores_to_multiarray_msg([0.1, 0.7, 0.2], ['a', 'b', 'c'], types.Float32MultiArray,
                                   types.MultiArrayDimension, **kw)
    scores, names = multiarray_msg_to_scores(msg)
    assert names == ['a', 'b', 'c']
    np.testing.assert_allclose(scores, [0.1, 0.7, 0.2], rtol=1e-6)
    with pytest.raises(SizeError, match='2 scores for 3 class names'):
        scores_to_multiarray_msg([1, 2], ['a', 'b', 'c'], types.Float32MultiArray,
                                 types.MultiArrayDimension, **kw)
    with pytest.raises(ValueError, match='must not contain'):
        scores_to_multiarray_msg([1], ['a,b'], types.Float32MultiArray,
                                 types.MultiArrayDimension, **kw)
    with pytest.raises(AdapterError, match='NaN/inf'):
        scores_to_multiarray_msg([np.nan], ['a'], types.Float32MultiArray,
                                 types.MultiArrayDimension, **kw)


def _diag_classes(types):
    """DiagnosticArray, DiagnosticStatus, KeyValue of the same kind as ``types``."""
    if types.kind == 'rclpy':
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        return DiagnosticArray, DiagnosticStatus, KeyValue
    t = types.typestore.types
    return (t['diagnostic_msgs/msg/DiagnosticArray'], t['diagnostic_msgs/msg/DiagnosticStatus'],
            t['diagnostic_msgs/msg/KeyValue'])


def _final(types, n_bins=200, **kw):
    DA, DS, KV = _diag_classes(types)
    args = dict(t_start_ns=1_700_000_000_999_999_999, t_end_ns=1_700_000_004_999_999_999,
                n_bins=n_bins, window_bins=200, frame_id='finger0', name='classifier: final',
                hardware_id='hand_left', DiagnosticArray=DA, DiagnosticStatus=DS,
                KeyValue=KV, Header=types.Header, Time=types.Time)
    args.update(kw)
    return final_class_to_diagnostic_array('cup', [0.25, 0.5, 0.25], ['ball', 'cup', 'mug'],
                                           **args)


def test_stamps_are_exact_in_nanoseconds(types):
    t = 1_700_000_123_000_000_001
    h = stamp_to_header_msg(t, 'finger1', types.Header, types.Time)
    assert (h.stamp.sec, h.stamp.nanosec, h.frame_id) == (1_700_000_123, 1, 'finger1')
    assert time_msg_to_ns(h.stamp) == t
    assert format_stamp(t) == '1700000123.000000001' and parse_stamp(format_stamp(t)) == t
    assert format_stamp(5) == '0.000000005'
    with pytest.raises(TimeError) as exc:
        stamp_to_time_msg(-1, types.Time)
    assert exc.value.reason == 'bad_time'
    for bad in ('12', '12.5', '1.0000000001', '-1.000000000', 'a.000000000'):
        with pytest.raises(FieldError):
            parse_stamp(bad)


def test_final_class_stamped_round_trip(types):
    msg = _final(types)
    assert time_msg_to_ns(msg.header.stamp) == 1_700_000_004_999_999_999
    (st,) = msg.status
    assert st.message == 'cup' and st.hardware_id == 'hand_left'
    assert st.level == types_level(types, 'OK'), 'a complete window is OK'
    fc = diagnostic_array_to_final_class(msg)
    assert fc == FinalClass(label='cup', scores={'ball': 0.25, 'cup': 0.5, 'mug': 0.25},
                            t_start_ns=1_700_000_000_999_999_999,
                            t_end_ns=1_700_000_004_999_999_999, n_bins=200,
                            window_bins=200, complete=True, frame_id='finger0', level=0)
    part = _final(types, n_bins=37)
    assert part.status[0].level == types_level(types, 'WARN'), 'a partial window is WARN'
    fc = diagnostic_array_to_final_class(part)
    assert (fc.complete, fc.n_bins, fc.level) == (False, 37, 1)


def types_level(types, name):
    return getattr(_diag_classes(types)[1], name)


def test_final_class_refuses_inconsistent_decisions(types):
    with pytest.raises(TimeError, match='before it starts'):
        _final(types, t_start_ns=10, t_end_ns=9)
    with pytest.raises(ValueError, match='outside 1..200'):
        _final(types, n_bins=0)
    with pytest.raises(ValueError, match='outside 1..200'):
        _final(types, n_bins=201)
    DA, DS, KV = _diag_classes(types)
    with pytest.raises(SizeError):
        final_class_to_diagnostic_array('a', [1.0], ['a', 'b'], t_start_ns=0, t_end_ns=1,
                                        n_bins=1, window_bins=1, frame_id='', name='',
                                        hardware_id='', DiagnosticArray=DA,
                                        DiagnosticStatus=DS, KeyValue=KV, Header=types.Header,
                                        Time=types.Time)
    msg = _final(types)
    msg.status[0].values = [v for v in msg.status[0].values if v.key != 'complete']
    with pytest.raises(FieldError, match="lacks 'complete'"):
        diagnostic_array_to_final_class(msg)


def test_stamped_outputs_are_plain_common_interfaces_on_the_wire():
    """Built with rosbags classes, serialised to CDR, read by rclpy's generated types: a
    stack needs no custom message to parse them."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Header
    msg = _final(RB, n_bins=50)
    raw = RB.typestore.serialize_cdr(msg, 'diagnostic_msgs/msg/DiagnosticArray')
    back = deserialize_message(bytes(raw), DiagnosticArray)
    assert diagnostic_array_to_final_class(back) == diagnostic_array_to_final_class(msg)
    h = stamp_to_header_msg(123_000_000_007, 'tactile', RB.Header, RB.Time)
    raw = RB.typestore.serialize_cdr(h, 'std_msgs/msg/Header')
    back = deserialize_message(bytes(raw), Header)
    assert time_msg_to_ns(back.stamp) == 123_000_000_007 and back.frame_id == 'tactile'


def test_rclpy_types_does_not_import_rclpy():
    import subprocess
    import sys
    code = ('import sys; from msg_adapters.types import rclpy_types; rclpy_types(); '
            'import msg_adapters.pointcloud, msg_adapters.frames, msg_adapters.outputs; '
            "assert 'rclpy' not in sys.modules, 'rclpy imported'; "
            "assert 'lsn_ros.snn' not in sys.modules")
    subprocess.run([sys.executable, '-c', code], check=True)


def test_dvs_eventarray(tmp_path):
    """dvs_msgs/EventArray definitions registered with the typestore; a bag round trip."""
    from rosbags.rosbag2 import Reader, Writer
    from rosbags.typesys import get_typestore, Stores
    from msg_adapters.dvs import eventarray_to_events, grid_location_map, register_dvs_types
    ts = register_dvs_types(get_typestore(Stores.ROS2_JAZZY))
    E, EA = ts.types['dvs_msgs/msg/Event'], ts.types['dvs_msgs/msg/EventArray']
    T = ts.types['builtin_interfaces/msg/Time']
    H = ts.types['std_msgs/msg/Header']
    evs = [E(x=x, y=y, ts=T(sec=1, nanosec=100 * i), polarity=bool(i % 2))
           for i, (x, y) in enumerate([(0, 0), (3, 3), (1, 2), (3, 0)])]
    msg = EA(header=H(stamp=T(sec=1, nanosec=0), frame_id='cam'), height=4, width=4,
             events=evs)
    with Writer(tmp_path / 'dvs', version=9) as w:
        c = w.add_connection('/events', 'dvs_msgs/msg/EventArray', typestore=ts)
        w.write(c, 1, ts.serialize_cdr(msg, 'dvs_msgs/msg/EventArray'))
    with Reader(tmp_path / 'dvs') as r:
        (_, _, raw), = list(r.messages())
        back = ts.deserialize_cdr(raw, 'dvs_msgs/msg/EventArray')
    lmap = grid_location_map(4, 4, 2, 2)
    lmap[0, 3] = -1
    ev, dropped = eventarray_to_events(back, lmap)
    assert dropped == 1
    assert ev['taxel'].tolist() == [0, 3, 2]
    assert ev['t'].tolist() == [1_000_000_000, 1_000_000_100, 1_000_000_200]
