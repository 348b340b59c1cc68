# SIMUBF benchmark (Landau, seed 001): ARMAX plant under an RST controller, PRBS on the reference.
# Use: ros2 run clid_ros <node> --ros-args --params-file config/simubf.yaml
#      clid launch --scenario simubf --params-file config/simubf.yaml
# Every value below equals the scenario's built-in default; edit to override.
plant:
  ros__parameters:
    scenario: simubf
    injection: setpoint
    seed: 0
    samples: 1024
    mode: lockstep            # lockstep | realtime
    wait_for_subscribers: 3   # controller, estimator, excitation (+1 per recorder)
controller:
  ros__parameters:
    scenario: simubf
    injection: setpoint
    seed: 0
    samples: 1024
    mode: lockstep
    wait_for_subscribers: 2   # plant, estimator
    type: rst
    rst.R: [0.8659, -1.2763, 0.5204]
    rst.S: [1.0, -0.6283, -0.3717]
    rst.T: [0.11]
    setpoint: 0.0
excitation:
  ros__parameters:
    scenario: simubf
    injection: setpoint
    seed: 0
    samples: 1024
    mode: lockstep
    wait_for_subscribers: 1   # controller
    kind: prbs
    registers: 10
    divider: 1
    amplitude: 1.0
    enabled: true
estimator:
  ros__parameters:
    scenario: simubf
    algorithm: afcloe          # rls | cloe | fcloe | afcloe | xcloe
    na: 2
    nb: 2
    d: 0
    nc: 2
    fin: 1000.0
    lam1: 1.0
    lam0: 1.0
    samples: 1024
    publish_every: 1
    validate_every: 500
    controller_source: topic
