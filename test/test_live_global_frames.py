"""Live graph: packets in a driver's own TF frame on a real graph: two slip detectors in this
process (their own rclpy context on this session's domain, Fast DDS between them and a
driver node) get the same stream of global-taxel packets in frame
``tactile_sensor_link``. The one started with ``global_frames:=[tactile_sensor_link]``
decides on them exactly as the offline reader's decoder and the engine do; the one
without counts every packet as ``unknown_frame``, decides nothing and logs (once) the
parameter that fixes it."""
from __future__ import annotations

import time

import numpy as np
import pytest

from helpers.nodegraph import spinning, wait_until as _wait  # noqa: I100 - test helper

pytestmark = pytest.mark.ros

DRIVER = 'tactile_sensor_link'
MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000


def _packets(n: int, n_taxels: int) -> list:
    """``n`` 1 ms rclpy PointCloud2 packets in frame DRIVER, taxels of both fingers."""
    from msg_adapters.events import make_events
    from msg_adapters.pointcloud import events_to_pointcloud2
    from msg_adapters.types import rclpy_types
    types, rng, out = rclpy_types(), np.random.default_rng(7), []
    for k in range(n):
        m = int(rng.integers(20, 100))
        ev = make_events(np.sort(T0 + k * MS + rng.integers(0, MS, m)),
                         rng.integers(0, n_taxels, m), rng.integers(0, 2, m))
        out.append(events_to_pointcloud2(ev, types, frame_id=DRIVER, stamp_ns=T0 + k * MS))
    return out


def _offline(node, msgs) -> list[float]:
    """The named node's decisions, computed offline: the bag reader's decoder with
    ``global_frames`` and the same engine."""
    from lsn_ros import engine as eng
    from lsn_ros import serving
    from lsn_ros.data.bags import event_decoder
    ck = serving.load_for_sensor(serving.resolve_checkpoint('', 'slip'))
    decode = event_decoder(ck.layout, global_frames=[DRIVER])
    engine = eng.SlipEngine(ck.model, list(ck.classes), ck.binning, stride=10,
                            lag_ns=serving.default_lag_ns(ck.layout, -1.0))
    out = []
    for m in msgs:
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        out += [float(np.float32(d.probability)) for d in engine.push(decode(m), stamp)]
    return out


@pytest.fixture
def detectors(rclpy_context):
    import rclpy
    from rclpy.parameter import Parameter

    from lsn_ros.nodes.slip_detector import SlipDetectorNode
    # an alarm out of reach: every decision is a probability, none an alarm change
    quiet = [Parameter('on_threshold', value=0.999), Parameter('off_threshold', value=0.0),
             Parameter('debounce', value=1000)]
    named = SlipDetectorNode(context=rclpy_context, namespace='named',
                             parameter_overrides=quiet + [
                                 Parameter('global_frames', value=[DRIVER])])
    plain = SlipDetectorNode(context=rclpy_context, namespace='plain',
                             parameter_overrides=quiet)
    driver = rclpy.create_node('tf_driver', context=rclpy_context)
    with spinning(rclpy_context, named, plain, driver, threads=3):
        yield named, plain, driver


def test_the_driver_frame_is_decided_with_global_frames_and_refused_without(detectors):
    from rcl_interfaces.msg import Log
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float32
    named, plain, driver = detectors
    probs: dict[str, list[float]] = {'named': [], 'plain': []}
    logs: list[str] = []
    for ns, got in probs.items():
        driver.create_subscription(Float32, f'/{ns}/slip_detector/slip_probability',
                                   lambda m, got=got: got.append(float(m.data)), 100)
    driver.create_subscription(Log, '/rosout', lambda m: logs.append(m.msg), 100)
    pubs = [driver.create_publisher(PointCloud2, f'/{ns}/tactile/events',
                                    qos_profile_sensor_data) for ns in probs]
    assert _wait(lambda: all(p.get_subscription_count() >= 1 for p in pubs), 20.0)
    msgs = _packets(300, int(named.n_taxels))
    ref = _offline(named, msgs)
    assert ref, 'the stream is long enough for decisions'
    for m in msgs:
        for p in pubs:
            p.publish(m)
        time.sleep(0.0007)
    assert _wait(lambda: len(probs['named']) >= len(ref), 60.0), \
        (len(probs['named']), len(ref), dict(named.invalid))
    assert _wait(lambda: plain.invalid['unknown_frame'] >= len(msgs) * 0.9, 20.0), \
        dict(plain.invalid)
    time.sleep(0.3)   # nothing more may come
    assert probs['named'] == ref                      # live == offline
    assert named.invalid['unknown_frame'] == 0
    assert probs['plain'] == [] and plain.decisions == 0
    refusals = [t for t in logs if 'unknown_frame' in t]
    assert len(refusals) == 1, refusals               # once per frame id, not per packet
    assert f"frame_id '{DRIVER}'" in refusals[0]
    assert 'node parameter global_frames' in refusals[0], refusals[0]


def test_a_checkpoint_trained_with_global_frames_serves_the_driver_frame(rclpy_context,
                                                                         tmp_path):
    """Training and serving agree: a classifier started with a checkpoint trained with
    ``--global-frames`` and no ``global_frames`` parameter takes the driver's packets."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import PointCloud2

    from lsn_ros.cli import main
    from lsn_ros.data import synth
    from lsn_ros.nodes.classifier import ClassifierNode
    bag = synth.make('objects', tmp_path, seed=0, per_class=2, n_classes=2, order_pairs=0,
                     frame_id=DRIVER)
    ck = tmp_path / 'm.pt'
    assert main(['train', '--bags', str(bag), '--task', 'objects', '--model', 'logreg',
                 '--bin-duration', '0.2', '--n-bins', '20', '--epochs', '1',
                 '--no-progress', '--out', str(ck), '--global-frames', DRIVER]) == 0
    node = ClassifierNode(context=rclpy_context, parameter_overrides=[
        Parameter('checkpoint', value=str(ck))])
    driver = rclpy.create_node('tf_driver', context=rclpy_context)
    with spinning(rclpy_context, node, driver):
        pub = driver.create_publisher(PointCloud2, 'tactile/events', qos_profile_sensor_data)
        assert _wait(lambda: pub.get_subscription_count() >= 1, 20.0)
        msgs = _packets(50, int(node.n_taxels))
        for m in msgs:
            pub.publish(m)
            time.sleep(0.001)
        n = sum(int(m.width) for m in msgs)
        assert _wait(lambda: node.events_total >= n * 0.9, 20.0), \
            (node.events_total, n, dict(node.invalid))
        assert node.invalid['unknown_frame'] == 0, dict(node.invalid)
