"""A real rclpy graph over Fast DDS (loopback, this session's domain): a PointCloud2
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
