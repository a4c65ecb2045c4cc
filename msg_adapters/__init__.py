"""Pure ROS message ↔ numpy conversion for lsn_ros (no rclpy import).

Modules: :mod:`.events` (``EVENT_DTYPE``), :mod:`.pointcloud` (PointCloud2 event packets),
:mod:`.frames` (Float32MultiArray frames, send-on-delta), :mod:`.outputs` (label, scores,
slip alarm), :mod:`.dvs` (dvs_msgs/EventArray, offline), :mod:`.types` (message classes
from rclpy's generated packages or a rosbags typestore), :mod:`.errors` (``AdapterError``).
"""
from .errors import AdapterError  # noqa: F401
from .events import EVENT_DTYPE  # noqa: F401
