# Rivera's example 2 (seed 000): e^{-0.1s}/(s+1) at T = 0.1 under unconstrained DMC, PRBS at the
# setpoint (±1.5, Lambda = 3). For actuator injection use injection: actuator, dmc.lam: 0.5 and
# amplitude: 1.0 (the scenario's actuator variant).
plant:
  ros__parameters:
    scenario: fopdt_mpc
    injection: setpoint
    seed: 0
    samples: 420
    mode: lockstep
    wait_for_subscribers: 3
controller:
  ros__parameters:
    scenario: fopdt_mpc
    injection: setpoint
    samples: 420
    mode: lockstep
    wait_for_subscribers: 2
    type: dmc
    dmc.p: 50
    dmc.m: 5
    dmc.gamma: 1.0
    dmc.lam: 3.0
    setpoint: 0.0
excitation:
  ros__parameters:
    scenario: fopdt_mpc
    injection: setpoint
    samples: 420
    mode: lockstep
    wait_for_subscribers: 1
    kind: prbs
    registers: 4              # Rivera's rule: n_r = 4
    divider: 14               # T_sw = 1.4 min at T = 0.1 min
    amplitude: 1.5
    enabled: true
estimator:
  ros__parameters:
    scenario: fopdt_mpc
    algorithm: afcloe
    na: 1
    nb: 1
    d: 1
    nc: 1
    fin: 1000.0
    lam1: 1.0
    lam0: 1.0
    samples: 420
    validate_every: 0
    controller_source: topic
