"""The ROS 2 nodes of lsn_ros: the only package that imports rclpy."""
