"""lsn_ros: event-driven tactile perception with location spiking neurons (Kang et al.).

Rooms (see README "Layout"): ``lsn_ros.snn`` (neurons, graphs, models), ``lsn_ros.data``
(layouts, binning, bags, converters, synthetic sensor), ``lsn_ros.engine`` (streaming
inference), ``lsn_ros.serving`` (checkpoints for the live engines), ``lsn_ros.plumbing``
and ``lsn_ros.ingest`` (the torch-free live input path), ``lsn_ros.nodes`` (the only rclpy
importers), ``lsn_ros.cli`` (``lsn-ros``).
"""

__version__ = '0.1.0'
