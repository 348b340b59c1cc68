"""clid_ros: online closed-loop system identification for ROS 2 (see README.md)."""

__version__ = "0.1.0"
