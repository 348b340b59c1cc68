# Identify the yaw-rate loop of the example mobile base (example_base + example_pid with
# interface twist) from /cmd_vel and /odom:
#   ros2 run clid_ros example_base --ros-args --params-file examples/base_loop.yaml
#   ros2 run clid_ros example_pid  --ros-args --params-file examples/base_loop.yaml
#   ros2 run clid_ros excitation   --ros-args --params-file examples/base_loop.yaml
#   ros2 run clid_ros estimator    --ros-args --params-file examples/base_loop.yaml
example_base:
  ros__parameters:
    rate: 50.0
example_pid:
  ros__parameters:
    interface: twist
    gains.linear_x.p: 2.0
    gains.linear_x.i: 6.0
    gains.angular_z.p: 2.0
    gains.angular_z.i: 10.0
    gains.angular_z.d: 0.0
# the base's reference [v, omega]: v = 0.2 m/s from setpoint_message, omega = setpoint + PRBS
excitation:
  ros__parameters:
    output_signal: /base_controller/reference:data[1]
    setpoint_message: "{data: [0.2, 0.0]}"
    setpoint: 0.0
    mode: realtime
    realtime_anchor: own
    realtime_phase: 0.5
    sample_time: 0.02
    kind: prbs
    registers: 8
    divider: 2
    amplitude: 0.3
    samples: -1
# the estimator reads the yaw-rate loop from /odom, /cmd_vel and the reference (sampled at
# 50 Hz: Twist and Float64MultiArray have no header); the PID by its gains
estimator:
  ros__parameters:
    y_signal: /odom:twist.twist.angular.z
    u_signal: /cmd_vel:angular.z
    r_signal: /base_controller/reference:data[1]
    sample_time: 0.02
    controller_source: parameters
    controller_type: pid
    pid.form: control_toolbox
    pid.kp: 2.0
    pid.ki: 10.0
    pid.kd: 0.0
    algorithm: cloe
    na: 1
    nb: 1
    d: 0
    samples: 750
    validate_every: 250
