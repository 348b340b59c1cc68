# DC-motor-like position loop 1/(s(0.5s+1)), T=0.1, RST (seed 001 appendix)
# Generated from scenario 'integrator' and the nodes' settings (clid_ros/settings.py) by
# `python -m clid_ros.settings --write-config config/`: edit a copy, not this file.
# Use: ros2 run clid_ros <node> --ros-args --params-file config/integrator.yaml
#      clid launch --scenario integrator --params-file config/integrator.yaml
# wait_for_subscribers: the nodes below that subscribe the node's output topic (+1 per
# recorder).
plant:
  ros__parameters:
    scenario: integrator
    injection: setpoint
    seed: 0
    samples: 2048
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 2
    wait_for_status_subscribers: 1
    realtime_start_delay: 0.0
    hold_fraction: 0.0
controller:
  ros__parameters:
    scenario: integrator
    injection: setpoint
    seed: 0
    samples: 2048
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 2
    wait_for_excitation: true
    type: rst
    dmc.model_source: parameter
    rst.R: [17.23029512683032, -13.422453301735041]
    rst.S: [1.0, 0.14363876096660422]
    rst.T: [3.8078418250952857]
    setpoint: 0.0
excitation:
  ros__parameters:
    scenario: integrator
    injection: setpoint
    seed: 0
    samples: 2048
    sample_time: 0.0
    mode: lockstep
    wait_for_subscribers: 1
    kind: prbs
    registers: 8
    divider: 2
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
    scenario: integrator
    na: 1
    nb: 2
    d: 0
    nc: 1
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
    integrator: true
    prefilter: ''
    signal_reliability: best_effort
    sample_time: 0.0
    samples: 2048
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
