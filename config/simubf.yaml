# Landau's SIMUBF benchmark (seed 001): ARMAX plant under an RST controller
# Generated from scenario 'simubf' and the nodes' settings (clid_ros/settings.py) by
# `python -m clid_ros.settings --write-config config/`: edit a copy, not this file.
# Use: ros2 run clid_ros <node> --ros-args --params-file config/simubf.yaml
#      clid launch --scenario simubf --params-file config/simubf.yaml
# wait_for_subscribers: the nodes below that subscribe the node's output topic (+1 per
# recorder).
plant:
  ros__parameters:
    scenario: simubf
    injection: setpoint
    seed: 0
    samples: 1024
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 2
    wait_for_status_subscribers: 1
    realtime_start_delay: 0.0
    hold_fraction: 0.0
controller:
  ros__parameters:
    scenario: simubf
    injection: setpoint
    seed: 0
    samples: 1024
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 2
    wait_for_excitation: true
    type: rst
    dmc.model_source: parameter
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
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 1
    kind: prbs
    registers: 10
    divider: 1
    harmonics: ''
    amplitude: 1.0
    enabled: true
    lookahead: 2048
    realtime_lookahead: 0.05
    realtime_anchor: plant
    realtime_phase: -1.0
    output_signal: ''
    input_signal: ''
    setpoint: 0.0
    setpoint_message: ''
estimator:
  ros__parameters:
    algorithm: afcloe
    scenario: simubf
    na: 2
    nb: 2
    d: 0
    nc: 2
    fin: 1000.0
    lam1: 0.0
    lam0: 0.0
    trace_target: 0.0
    trace_max: 0.0
    filter_after: -1
    injection: ''
    controller_source: topic
    controller_type: rst
    pid.form: control_toolbox
    pid.derivative_on: error
    y_source: plant
    y_signal: 'clid/y:position[y]'
    u_signal: 'clid/u:position[u]'
    r_signal: 'clid/u:position[r]'
    time_base: auto
    r_sample_point: auto
    stale_periods: 3
    phase_lock: 20
    operating_point: auto
    integrator: false
    prefilter: ''
    signal_reliability: best_effort
    sample_time: 0.0
    samples: 1024
    publish_every: 1
    validate_every: 500
    wait_for_subscribers: 0
    history: 200000
    max_gap_samples: 10000
    diagnostics_period: 1.0
    validate_in_background: false
    cl_subspace.every: 0
    cl_subspace.rows: 30
    cl_subspace.cols: 0
