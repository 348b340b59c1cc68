"""An example robot that is *not* made of clid nodes (issue 12): the user's own loop.

``example_joints`` (:mod:`.joints`) simulates a two-joint arm at a real-time rate on
``/joint_states`` and ``/effort_controller/commands``; ``example_pid`` (:mod:`.pid_controller`)
is a PID node in the style of ros2_controllers' ``pid_controller``; ``example_base``
(:mod:`.mobile_base`) is a differential-drive base on ``/cmd_vel`` and ``/odom``. They speak only
standard messages and never import the estimator or :mod:`clid_ros.core.pidforms`: clid_ros is
meant to identify them from their topics. The true models (:mod:`.models`) and the PID's
difference equation (:mod:`.pid`) have no ROS import.
"""
