"""Pure numpy/scipy core of clid_ros: no ROS import anywhere below this package."""
