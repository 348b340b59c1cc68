"""Thin rclpy wrappers over clid_ros.core: parameters in, topics out, no math here."""
