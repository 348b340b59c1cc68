"""The ``loop`` node (``clid launch --loop-process single``): plant and controller stepped in one
process, over real DDS between real processes, publishing what the two nodes publish.

* lock-step: the signals on ``clid/y`` and ``clid/u`` are those of ``clid simulate`` bit for bit
  (with the plant holding a random 10 % of the answers too: ``u_applied`` and ``held`` as well);
* real time: a run completes with no answer late (each is computed in the sampling thread), so
  at 10 Hz its estimate is the offline one, and ``clid identify`` of its recording gives the
  live estimate;
* the launch plan: the loop node's wait counts are the subscriptions of the others.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros import wire
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build
from clid_ros.launcher import make_plan
from clid_ros.nodes import common as c

from .rosutil import isolate_ros
from .test_nodes import launch_args, offline_theta, run_until_results

pytestmark = pytest.mark.ros

STATUS_PLANT = wire.status_topic("plant")


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def by_stamp(msgs: list[Any]) -> dict[int, dict[str, float]]:
    return {c.stamp_to_ns(m.header.stamp): dict(zip(m.name, m.position, strict=True))
            for m in msgs}  # fmt: skip


def test_plan_single_starts_the_loop_node_with_the_wait_counts() -> None:
    split = make_plan(launch_args("--realtime", "--rt-priority", "5"))
    assert set(split.nodes) == {"plant", "controller", "excitation", "estimator"}
    plan = make_plan(launch_args("--realtime", "--rt-priority", "5", "--loop-process", "single"))
    assert set(plan.nodes) == {"loop", "excitation", "estimator"}
    loop = plan.nodes["loop"]
    # the estimator takes y from clid/u: nobody subscribes clid/y, the estimator clid/u, the
    # excitation the plant's status (its t0)
    assert (loop["wait_for_subscribers"], loop["wait_for_u_subscribers"],
            loop["wait_for_status_subscribers"]) == (0, 1, 1)  # fmt: skip
    assert loop["realtime_start_delay"] == 1.0 and loop["realtime_priority"] == 5
    assert loop["mode"] == "realtime" and plan.nodes["excitation"]["realtime_priority"] == 5
    rec = make_plan(launch_args("--loop-process", "single", "--record", "x.mcap"), recorder=True)
    assert (rec.nodes["loop"]["wait_for_subscribers"],
            rec.nodes["loop"]["wait_for_u_subscribers"]) == (1, 2)  # fmt: skip
    assert plan.command("loop")[:5] == [sys.executable, "-m", "clid_ros.nodes.run", "loop",
                                        "--ros-args"]  # fmt: skip


def test_lockstep_loop_node_gives_the_signals_of_clid_simulate_bit_for_bit(
    tmp_path: Path,
) -> None:
    n, seed, hold = 600, 3, 0.1
    plan = make_plan(launch_args("--loop-process", "single", "--samples", str(n), "--seed",
                                 str(seed)))  # fmt: skip
    loop = plan.nodes["loop"]
    loop["hold_fraction"] = hold
    loop["wait_for_subscribers"] += 1  # the probe's readers, matched before the first sample
    loop["wait_for_u_subscribers"] += 1
    subs = [
        (JointState, c.TOPIC_Y, c.LOOP_QOS),
        (JointState, c.TOPIC_U, c.LOOP_QOS),
        (String, c.TOPIC_CONTROLLER, c.LATCHED_QOS),
        (String, STATUS_PLANT, c.LATCHED_QOS),
    ]

    def complete(pr: Any) -> bool:
        st = pr.json_results(STATUS_PLANT)
        return (len(pr.got(c.TOPIC_Y)) >= n and len(pr.got(c.TOPIC_U)) >= n
                and bool(st) and st[-1]["state"] == "complete")  # fmt: skip

    results, got = run_until_results(plan, [c.TOPIC_RESULT], tmp_path, extra_subs=subs,
                                     until=complete)  # fmt: skip
    setup = build("simubf", seed=seed, samples=n)
    ref = simulate(setup, hold_fraction=hold, seed=seed)
    assert ref.held is not None and ref.u_applied is not None and 30 < ref.held.sum() < 90
    ts = round(setup.sample_time * 1e9)
    ys, us = by_stamp(got[c.TOPIC_Y]), by_stamp(got[c.TOPIC_U])
    assert sorted(ys) == sorted(us) == [k * ts for k in range(n)]
    y = {ch: np.array([ys[k * ts][ch] for k in range(n)]) for ch in wire.Y_CHANNELS}
    u = {ch: np.array([us[k * ts][ch] for k in range(n)]) for ch in wire.U_CHANNELS}
    # bit for bit (== on float64), not to a tolerance
    for name, live, want in (("y", y["y"], ref.y), ("u_applied", y["u_applied"], ref.u_applied),
                             ("held", y["held"], ref.held), ("u", u["u"], ref.u),
                             ("r", u["r"], ref.r), ("u.y", u["y"], ref.y),
                             ("u.u_applied", u["u_applied"], ref.u_applied),
                             ("u.held", u["held"], ref.held)):  # fmt: skip
        assert np.array_equal(live, want), f"{name}: live != clid simulate"
    assert np.array_equal(u["u_c"], ref.u)  # setpoint injection: u = u_c
    desc = json.loads(got[c.TOPIC_CONTROLLER][-1].data)
    assert desc["injection"] == "setpoint" and desc["sample_time"] == setup.sample_time
    assert desc["rst"]["R"] == pytest.approx([0.8659, -1.2763, 0.5204], abs=1e-12)
    status = [json.loads(m.data) for m in got[STATUS_PLANT]][-1]
    assert status["loop_process"] == "single" and status["sample"] == n
    assert status["held_u"] == int(ref.held.sum()) and status["late_u"] == 0
    assert results[c.TOPIC_RESULT]["samples"] == n


def test_realtime_loop_node_completes_and_its_recording_identifies_as_live(
    tmp_path: Path,
) -> None:
    """10 Hz: every answer in time (computed in the sampler thread), the excitation on the
    plant's grid: the real-time loop is the offline simulation, the estimate the offline one;
    the recording of the single-process loop is read by ``clid identify`` unchanged."""
    bag = tmp_path / "f.mcap"
    run = [sys.executable, "-m", "clid_ros.cli"]
    proc = subprocess.run(
        [*run, "launch", "--scenario", "fopdt_mpc", "--realtime", "--loop-process", "single",
         "--samples", "40", "--record", str(bag), "--json", "--quiet", "--log-dir",
         str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["samples"] == 40 and res["alignment"]["lost"] == 0
    assert res["wall_time_s"] > 3.0  # 40 samples at T = 0.1 s: about 4 s
    ref = offline_theta("fopdt_mpc", "setpoint", 0, res["algorithm"], samples=40)
    assert_allclose(res["theta"], ref, rtol=0, atol=1e-12)
    log = (tmp_path / "logs" / "loop.log").read_text()
    # the answer is computed before the next sample: never late, never held (overruns counted)
    assert re.search(r"40 samples done \(0 late answers, 0 held, .*, \d+ overruns\)", log), log
    ident = subprocess.run([*run, "identify", str(bag), "--json"], capture_output=True,
                           text=True, timeout=120)  # fmt: skip
    assert ident.returncode == 0, ident.stderr
    assert_allclose(json.loads(ident.stdout)["theta"], res["theta"], rtol=0, atol=1e-12)
