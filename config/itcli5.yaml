# ITCLI fifth-order plant 1/(s+1)^5 (seed 000) under an IMC-tuned PID, white input and output
# disturbances, PRBS at the setpoint.
plant:
  ros__parameters:
    scenario: itcli5
    injection: setpoint
    seed: 0
    samples: 630
    mode: lockstep
    wait_for_subscribers: 3
controller:
  ros__parameters:
    scenario: itcli5
    injection: setpoint
    samples: 630
    mode: lockstep
    wait_for_subscribers: 2
    type: pid                 # IMC tuning (half rule k=1, tau=1.5, theta=3.5, lambda=3.5)
    setpoint: 0.0
excitation:
  ros__parameters:
    scenario: itcli5
    injection: setpoint
    samples: 630
    mode: lockstep
    wait_for_subscribers: 1
    kind: prbs
    registers: 4
    divider: 7
    amplitude: 1.0
    enabled: true
estimator:
  ros__parameters:
    scenario: itcli5
    algorithm: afcloe
    na: 3
    nb: 3
    d: 0
    nc: 3
    fin: 1000.0
    lam1: 1.0
    lam0: 1.0
    samples: 630
    validate_every: 0
    controller_source: topic
