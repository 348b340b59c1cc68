"""The README's "Identify your own loop", over real DDS between real processes: a loop that is not
made of clid nodes (clid_ros/examples), identified from its own topics.

Each case starts the four processes of the walkthrough with the example's params file as a
``ros2 run`` user does (``--params-file examples/<loop>.yaml``): the simulated robot, its PID
(control_toolbox's equation, ros2_controllers style), the excitation publishing the PID's
reference (setpoint + PRBS), and the estimator reading ``y``, ``u``, ``r`` by signal specs, with
the PID given by its gains. The estimate is compared with the example's exact discretisation.

Tolerance: 0.005 on each parameter. Offline, 20 noisy runs of the joint loop identified from
its operating point spread by σ(a) ≈ 1.3e-3, σ(b0) ≈ 5e-4 (test/test_operating_point.py's
loop); the live loop adds the answers a loaded machine delivers late (the simulator then holds
the previous effort) and the samples the zero-order hold takes off their instant: 0.005 is
about 4 σ of the offline spread of a.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from .rosutil import probe, run_params_file_until_result

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: (params file, simulator node, the true (a1, b1) of the identified channel, its signals)
LOOPS = {
    "joint": ("joint_loop.yaml", "example_joints",
              (-0.9753099120283326, 0.04938017594333477),
              {"y": "/joint_states:velocity[elbow]", "u": "/effort_controller/commands:data[1]",
               "r": "/pid_controller/reference:data[1]"}),
    "base": ("base_loop.yaml", "example_base",
             (-0.9048374180359595, 0.08564632376763644),
             {"y": "/odom:twist.twist.angular.z", "u": "/cmd_vel:angular.z",
              "r": "/base_controller/reference:data[1]"}),
}  # fmt: skip
TOLERANCE = 0.005
#: more per sample the zero-order hold took off its instant (a message more than T/2 late:
#: ``repeated_*``) or could not feed (``stale_*``), and per effort the robot held (its
#: ``late``: an answer after the next instant, which the estimator does not see): observed,
#: 12 such samples of 750 moved the base loop's estimate by 0.0061, 118 by 0.045 (about 4e-4
#: each)
PER_LATE_SAMPLE = 0.0005


@pytest.mark.parametrize("loop", sorted(LOOPS))
def test_example_loop_identified_from_its_own_topics(tmp_path: Path, loop: str) -> None:
    params, simulator, truth, signals = LOOPS[loop]
    statuses = (f"/{simulator}/status", "/example_pid/status")
    with probe() as pr:
        res, procs = run_params_file_until_result(
            pr, tmp_path, (simulator, "example_pid", "excitation", "estimator"),
            EXAMPLES / params, f"the estimator's result on the {loop} loop",
            status_topics=statuses,
        )  # fmt: skip
        status = {t: json.loads(pr.got(t)[-1].data) if pr.got(t) else None for t in statuses}
    for node in procs:
        assert "Traceback" not in (tmp_path / f"{node}.log").read_text(), node
    assert res["time_base"] == "sampled" and res["signals"] == signals
    assert res["operating_point"] is not None  # auto: deviations on the user's topics
    theta = res["theta"]
    err = [abs(t - e) for t, e in zip(theta, truth, strict=True)]
    late = sum(n for key, n in res["sampler"].items() if key.startswith(("repeated_", "stale_")))
    held = (status[statuses[0]] or {}).get("late", 0)  # the robot held its effort: unseen here
    tol = TOLERANCE + PER_LATE_SAMPLE * (late + held)
    assert max(err) < tol, json.dumps({
        "theta": theta, "truth": truth, "sampler": res["sampler"],
        "operating_point": res["operating_point"], "status": status,
        "r_sample_point": res.get("r_sample_point"),
    })  # fmt: skip
    verdicts = res["validation"]["verdicts"]
    assert verdicts["uncorrelation_practical"] == "pass" and verdicts["fit"] == "pass", verdicts
