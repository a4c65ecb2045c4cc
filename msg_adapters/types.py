"""Message classes for the builders, from either rclpy's generated packages or a rosbags
typestore.

The adapters never import rclpy: :func:`rclpy_types` imports only the generated message
packages (``sensor_msgs.msg``, ``std_msgs.msg``, ``builtin_interfaces.msg``), which the
node layer has anyway; :func:`rosbags_types` takes the classes from a rosbags typestore
(bag writing, tests without a ROS graph).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ['MessageTypes', 'rclpy_types', 'rosbags_types']


@dataclass(frozen=True)
class MessageTypes:
    """The message classes a builder needs, plus how their array fields are assigned.

    Attributes:
        kind: ``'rclpy'`` or ``'rosbags'``.
        typestore: the rosbags typestore (``None`` for rclpy).
    """

    kind: str
    PointCloud2: Any
    PointField: Any
    Header: Any
    Time: Any
    String: Any
    Bool: Any
    Float32MultiArray: Any
    MultiArrayDimension: Any
    MultiArrayLayout: Any
    typestore: Any = None

    def uint8_data(self, buf: np.ndarray) -> Any:
        """A uint8 buffer in the form the message's ``data`` field wants (rclpy: ``bytes``
        is the fast path; rosbags: a numpy uint8 array)."""
        if self.kind == 'rclpy':
            return buf.tobytes()
        return np.ascontiguousarray(buf, dtype=np.uint8).reshape(-1)

    def float32_data(self, values: np.ndarray) -> Any:
        """A float32 sequence for ``Float32MultiArray.data``."""
        arr = np.ascontiguousarray(values, dtype=np.float32).reshape(-1)
        if self.kind == 'rclpy':
            import array
            out = array.array('f')
            out.frombytes(arr.tobytes())
            return out
        return arr

    def stamp(self, stamp_ns: int) -> Any:
        """``builtin_interfaces/Time`` for an absolute time in ns (non-negative)."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return self.Time(sec=sec, nanosec=nsec)

    def header(self, stamp_ns: int, frame_id: str) -> Any:
        return self.Header(stamp=self.stamp(stamp_ns), frame_id=str(frame_id))


def rclpy_types() -> MessageTypes:
    """Message classes from the ROS 2 generated Python packages (not rclpy itself)."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import (Bool, Float32MultiArray, Header, MultiArrayDimension,
                              MultiArrayLayout, String)
    return MessageTypes('rclpy', PointCloud2, PointField, Header, Time, String, Bool,
                        Float32MultiArray, MultiArrayDimension, MultiArrayLayout)


def rosbags_types(typestore: Any = None) -> MessageTypes:
    """Message classes from a rosbags typestore (default: ROS 2 Jazzy)."""
    if typestore is None:
        from rosbags.typesys import get_typestore, Stores
        typestore = get_typestore(Stores.ROS2_JAZZY)
    t = typestore.types
    return MessageTypes('rosbags', t['sensor_msgs/msg/PointCloud2'],
                        t['sensor_msgs/msg/PointField'], t['std_msgs/msg/Header'],
                        t['builtin_interfaces/msg/Time'], t['std_msgs/msg/String'],
                        t['std_msgs/msg/Bool'], t['std_msgs/msg/Float32MultiArray'],
                        t['std_msgs/msg/MultiArrayDimension'],
                        t['std_msgs/msg/MultiArrayLayout'], typestore=typestore)
