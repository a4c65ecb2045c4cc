"""Float32MultiArray frames (send-on-delta), output builders, dvs EventArray decoding."""
from __future__ import annotations

import numpy as np
import pytest

from msg_adapters.errors import AdapterError, NonFiniteError, SizeError, TimeError
from msg_adapters.frames import frame_to_multiarray, multiarray_to_frame, SendOnDeltaEncoder
from msg_adapters.outputs import (label_to_string_msg, multiarray_msg_to_scores,
                                  scores_to_multiarray_msg, slip_to_bool_msg)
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
