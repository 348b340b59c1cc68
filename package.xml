<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>clid_ros</name>
  <version>0.1.0</version>
  <description>Online closed-loop system identification (Landau's CLOE family) as a ROS 2 node suite:
    simulated plant, PID/MPC controller, PRBS/multisine excitation, recursive estimator, validation,
    MCAP recording and replay.</description>
  <maintainer email="clid_ros@example.com">clid_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- from PyPI (no rosdep keys): mcap, mcap-ros2-support, numba, threadpoolctl — see requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
