# Identify the elbow of the example robot (clid_ros/examples: example_joints + example_pid) from
# its own topics: the README's "Identify your own loop". One file for the four nodes:
#   ros2 run clid_ros example_joints --ros-args --params-file examples/joint_loop.yaml
#   ros2 run clid_ros example_pid    --ros-args --params-file examples/joint_loop.yaml
#   ros2 run clid_ros excitation     --ros-args --params-file examples/joint_loop.yaml
#   ros2 run clid_ros estimator      --ros-args --params-file examples/joint_loop.yaml
example_joints:
  ros__parameters:
    rate: 100.0
example_pid:
  ros__parameters:
    gains.shoulder.p: 4.0
    gains.shoulder.i: 8.0
    gains.elbow.p: 2.0
    gains.elbow.i: 5.0
    gains.elbow.d: 0.0
# the excitation publishes the PID's whole reference itself at 100 Hz, half a period after the
# robot's instants (realtime_phase: both on the system clock's grid): data[0] (shoulder) from
# setpoint_message, data[1] (elbow) = setpoint + a PRBS of +-amplitude
excitation:
  ros__parameters:
    output_signal: /pid_controller/reference:data[1]
    setpoint_message: "{data: [0.3, 0.0]}"
    setpoint: 0.5
    mode: realtime
    realtime_anchor: own
    realtime_phase: 0.5
    sample_time: 0.01
    kind: prbs
    registers: 8
    divider: 2
    amplitude: 0.2
    samples: -1
# the estimator reads the elbow's loop from the robot's topics (sampled at 100 Hz: the command
# and reference topics have no header) and knows the PID by its gains
estimator:
  ros__parameters:
    y_signal: /joint_states:velocity[elbow]
    u_signal: /effort_controller/commands:data[1]
    r_signal: /pid_controller/reference:data[1]
    sample_time: 0.01
    controller_source: parameters
    controller_type: pid
    pid.form: control_toolbox
    pid.kp: 2.0
    pid.ki: 5.0
    pid.kd: 0.0
    algorithm: cloe
    na: 1
    nb: 1
    d: 0
    samples: 1500
    validate_every: 500
