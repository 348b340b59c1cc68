"""MCAP recordings in the layout rosbag2's MCAP storage writes (profile ``ros2``, ``ros2msg``
schemas with the full dependency text, ``cdr`` messages, a ``rosbag2`` metadata record).

No ROS import here except where a function says so: offline identification of a recording needs
no ROS graph.
"""
