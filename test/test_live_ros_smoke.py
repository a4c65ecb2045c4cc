"""Live graph: a real rclpy graph over Fast DDS (loopback, this session's domain): a PointCloud2
published by one node arrives at another, in this process, byte for byte."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_pointcloud2_publish_and_receive(rclpy_context):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2, PointField

    dtype = np.dtype([('taxel', '<u2'), ('polarity', 'u1'), ('t', '<u4')], align=False)
    events = np.zeros(100, dtype)
    events['taxel'] = np.arange(100) % 39
    events['polarity'] = np.arange(100) % 2
    events['t'] = np.arange(100) * 1000

    msg = PointCloud2()
    msg.header.frame_id = 'finger_0'
    msg.height, msg.width = 1, len(events)
    msg.fields = [PointField(name='taxel', offset=0, datatype=PointField.UINT16, count=1),
                  PointField(name='polarity', offset=2, datatype=PointField.UINT8, count=1),
                  PointField(name='t', offset=3, datatype=PointField.UINT32, count=1)]
    msg.point_step = dtype.itemsize
    msg.row_step = dtype.itemsize * len(events)
    msg.is_dense = True
    msg.data = events.tobytes()

    pub_node = rclpy.create_node('smoke_pub', context=rclpy_context)
    sub_node = rclpy.create_node('smoke_sub', context=rclpy_context)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    got: list = []
    sub_node.create_subscription(PointCloud2, 'tactile_events', got.append, qos)
    pub = pub_node.create_publisher(PointCloud2, 'tactile_events', qos)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    try:
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            if pub.get_subscription_count() > 0:
                pub.publish(msg)
            executor.spin_once(timeout_sec=0.05)
        assert got, 'no PointCloud2 received over Fast DDS within 20 s'
        rx = got[0]
        assert rx.header.frame_id == 'finger_0'
        assert rx.width == 100 and [f.name for f in rx.fields] == ['taxel', 'polarity', 't']
        decoded = np.frombuffer(rx.data, dtype)
        np.testing.assert_array_equal(decoded, events)
    finally:
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()


# --------------------------------------------------------------------------- replay
N_PACKETS = 200
T0_NS = 1_700_000_000 * 10**9


@pytest.fixture(scope='module')
def replay_bag(tmp_path_factory):
    """A bag of N_PACKETS 1 ms packets (10 events each), one label at the start."""
    from lsn_ros.data import bags
    from msg_adapters.events import make_events
    n = N_PACKETS * 10
    t = T0_NS + (np.arange(n) // 10) * 1_000_000 + (np.arange(n) % 10) * 1000
    path = tmp_path_factory.mktemp('replay') / 'bag'
    bags.write_event_bag(path, make_events(t, np.arange(n) % 39, np.arange(n) % 2),
                         labels=[(T0_NS, 'mug')], packet_ns=1_000_000)
    return path


def _start_replay(bag, domain_id, *params: str):
    import subprocess

    from lsn_ros import rosenv
    from lsn_ros.nodes.probe import node_command
    args = ['-p', f'bag:={bag}', '-p', 'linger_s:=0.3']
    for p in params:
        args += ['-p', p]
    return subprocess.Popen(node_command('replay', *args), env=rosenv.loopback_env(domain_id),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _spin_until_exit(executor, proc, timeout: float = 60.0) -> tuple[str, str]:
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    for _ in range(20):  # what is still in flight after the replay exited
        executor.spin_once(timeout_sec=0.01)
    if proc.poll() is None:
        proc.kill()
    return proc.communicate(timeout=10)


def test_replay_bag_has_the_packets_the_tests_expect(replay_bag):
    from lsn_ros.nodes.replay import load_bag
    events, windows = load_bag(str(replay_bag))
    assert len(events) == N_PACKETS and windows[0][2] == 'mug'


def test_replay_waits_for_a_late_subscriber_and_delivers_every_packet(
        rclpy_context, domain_id, replay_bag):
    """Default parameters: replay starts first and must wait; a BEST_EFFORT subscriber
    (sensor-data style, what drops packets sent before its side matched) created 1.5 s
    later gets every packet, in order, and the label."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String
    proc = _start_replay(replay_bag, domain_id)
    node = rclpy.create_node('replay_sink', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        time.sleep(1.5)
        assert proc.poll() is None, 'replay did not wait for a subscriber'
        got: list = []
        labels: list = []
        # the label first: replay waits for the events subscriber only (by default)
        node.create_subscription(String, 'tactile/label', labels.append, 10)
        node.create_subscription(PointCloud2, 'tactile/events', got.append, QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
        out, err = _spin_until_exit(executor, proc)
        assert proc.returncode == 0, err
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got]
        assert len(got) == N_PACKETS, f'{len(got)} of {N_PACKETS} packets delivered'
        assert stamps == sorted(stamps) and stamps[0] == T0_NS
        assert [m.data for m in labels] == ['mug']
    finally:
        executor.shutdown()
        node.destroy_node()


def test_replay_ends_once_a_slow_reliable_subscriber_has_everything(
        rclpy_context, domain_id, replay_bag):
    """rate:=0 (as fast as possible) into a RELIABLE subscriber that is not spun until
    replay has published everything: every packet arrives, and replay ends as soon as the
    subscriber acknowledged them, not after the whole linger_s (20 s here)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    node = rclpy.create_node('slow_sink', context=rclpy_context)
    got: list = []
    node.create_subscription(PointCloud2, 'tactile/events', got.append, QoSProfile(
        depth=N_PACKETS, reliability=ReliabilityPolicy.RELIABLE))
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        t0 = time.monotonic()
        proc = _start_replay(replay_bag, domain_id, 'rate:=0.0', 'linger_s:=20.0')
        time.sleep(3.0)  # replay matched and published; nothing taken yet
        out, err = _spin_until_exit(executor, proc)
        assert proc.returncode == 0, err
        assert time.monotonic() - t0 < 15.0, 'replay waited out linger_s instead of the acks'
        assert len(got) == N_PACKETS, f'{len(got)} of {N_PACKETS} packets delivered'
    finally:
        executor.shutdown()
        node.destroy_node()


def test_replay_without_subscriber_fails_with_one_line(domain_id, replay_bag):
    proc = _start_replay(replay_bag, domain_id, 'wait_timeout_s:=0.5')
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    lines = [ln for ln in err.splitlines() if 'no subscriber' in ln]
    assert len(lines) == 1 and '/tactile/events has 0 of 1' in lines[0], err
    assert 'Traceback' not in err


def test_replay_publishes_bag_time_on_clock(rclpy_context, domain_id, replay_bag):
    """publish_clock:=true: /clock carries the bag time (first packet .. last packet),
    never going back, at least every clock_period_s of bag time."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import PointCloud2
    from rclpy.parameter import Parameter
    # a node on sim time, as the lsn_ros nodes run with -p use_sim_time:=true
    node = rclpy.create_node('clock_sink', context=rclpy_context, parameter_overrides=[
        Parameter('use_sim_time', Parameter.Type.BOOL, True)])
    clocks: list[int] = []
    node.create_subscription(Clock, '/clock', lambda m: clocks.append(
        m.clock.sec * 10**9 + m.clock.nanosec), QoSProfile(
        depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(PointCloud2, 'tactile/events', lambda m: None, 10)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    try:
        proc = _start_replay(replay_bag, domain_id, 'publish_clock:=true',
                             'clock_period_s:=0.01')
        out, err = _spin_until_exit(executor, proc)
        assert proc.returncode == 0, err
        from lsn_ros.nodes.replay import load_bag
        events, windows = load_bag(str(replay_bag))
        # the last message is the grasp end (grasp_active False) after the last packet
        last = max(events[-1][0], max(end for _, end, _ in windows))
        assert clocks, 'no /clock message'
        assert clocks == sorted(clocks)
        # starts at the bag's start: the first samples are best effort, so one lost while
        # the subscription is still being matched moves it by at most a clock period
        assert T0_NS <= clocks[0] <= T0_NS + 10_000_000, clocks[:3]
        assert clocks[-1] == last
        # 0.2 s of bag time at one clock per 10 ms (best effort on loopback: allow a few)
        assert len(clocks) >= 15, clocks
        assert node.get_clock().now().nanoseconds == last  # the node's time is bag time
    finally:
        executor.shutdown()
        node.destroy_node()


def test_replay_does_not_import_torch():
    """replay runs no model: it must not pay torch's start-up time and ~180 MB RSS."""
    import os
    import subprocess
    import sys
    code = ('import sys; import lsn_ros.nodes.replay; '
            'print(sorted(m for m in ("torch", "lsn_ros.engine") if m in sys.modules))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60, env=dict(os.environ))
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == '[]', f'replay imports {out.stdout.strip()}'
