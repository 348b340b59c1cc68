"""Late controller answers on the live graph (issue 16), as a user runs it: ``clid launch`` with a
plant that holds a random 10 % of the answers (``--hold-fraction``), in lock-step and in real time,
recorded, then ``clid info`` and ``clid identify`` of the recording.

References: in lock-step, ``clid simulate --hold-fraction`` + ``clid identify`` of the same seed
(the core's loop and estimator; equal to 1e-12); in real time, the true SIMUBF parameters (Landau,
001_d05c7d16d2c69aac.txt, "SIMUBF") within the lock-step accuracy, and the recording identified
offline equal to the live estimate.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from numpy.testing import assert_allclose

from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.scenarios import build
from clid_ros.launcher import make_plan

from .rosutil import isolate_ros
from .test_nodes import launch_args, run_until_results

pytestmark = pytest.mark.ros

TRUE = [-1.5, 0.7, 1.0, 0.5]


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def clid(*argv: str, timeout: float = 240.0) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-m", "clid_ros.cli", *argv], capture_output=True,
                         text=True, timeout=timeout)  # fmt: skip
    assert out.returncode == 0, f"clid {' '.join(argv)}:\n{out.stderr[-3000:]}"
    return json.loads(out.stdout)  # type: ignore[no-any-return]


def test_lockstep_held_answers_live_equal_offline(tmp_path: Path) -> None:
    bag = tmp_path / "held.mcap"
    live = clid("launch", "--scenario", "simubf", "--seed", "3", "--hold-fraction", "0.1",
                "--algorithm", "afcloe", "--record", str(bag), "--json", "--quiet")  # fmt: skip
    setup = build("simubf", seed=3)
    data = simulate(setup, hold_fraction=0.1, seed=3)
    req = IdentifyRequest(config=EstimatorConfig("afcloe", 2, 2, 0),
                          controller=setup.predictor_controller, injection="setpoint")  # fmt: skip
    _, _, ref = run_identification(data, req)
    assert_allclose(live["theta"], ref["theta"], rtol=0, atol=1e-12)
    assert live["late_answers"] == ref["late_answers"]
    assert live["late_answers"]["count"] == int(data.held.sum()) > 50
    info = clid("info", str(bag), "--json")
    assert info["loop"]["late_answers"] == ref["late_answers"]
    offline = clid("identify", str(bag), "--json")
    assert_allclose(offline["theta"], live["theta"], rtol=0, atol=1e-12)
    assert offline["late_answers"] == live["late_answers"]


def test_realtime_held_answers_keep_the_lock_step_accuracy(tmp_path: Path) -> None:
    """4000 samples at 500 Hz with 10 % of the answers held (plus whatever this machine makes
    late): the estimate is within 0.08 of the true parameters (about 4 σ of the lock-step
    estimate at this length; ignoring the held inputs biases b1 by about −0.1), and the
    recording identified offline gives the live estimate."""
    bag = tmp_path / "rt.mcap"
    live = clid("launch", "--scenario", "simubf", "--realtime", "--sample-time", "0.002",
                "--samples", "4000", "--hold-fraction", "0.1", "--algorithm", "xcloe",
                "--record", str(bag), "--json", "--quiet")  # fmt: skip
    late = live["late_answers"]
    assert late["samples"] == 4000 and late["fraction"] >= 0.08, late
    assert np.max(np.abs(np.asarray(live["theta"][:4]) - TRUE)) < 0.08, live["theta"]
    offline = clid("identify", str(bag), "--algorithm", "xcloe", "--json")
    assert_allclose(offline["theta"], live["theta"], rtol=0, atol=1e-9)
    assert offline["late_answers"] == late


def test_diagnostics_warn_about_late_answers(tmp_path: Path) -> None:
    """/diagnostics of a run with 10 % held answers: WARN naming the cause, and the counts."""
    from clid_ros.nodes import common as c

    plan = make_plan(launch_args("--scenario", "simubf", "--seed", "2", "--hold-fraction", "0.1",
                                 "--validate-every", "256"))  # fmt: skip

    def warned(pr: Any) -> bool:
        return any(s.level == DiagnosticStatus.WARN and "late" in s.message
                   for arr in pr.got(c.TOPIC_DIAGNOSTICS) for s in arr.status)  # fmt: skip

    results, extra = run_until_results(
        plan,
        [c.TOPIC_RESULT],
        tmp_path,
        until=warned,
        extra_subs=[(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)],
    )
    late = results[c.TOPIC_RESULT]["late_answers"]
    assert late["fraction"] > 0.05 and results[c.TOPIC_RESULT]["passed"]
    status = [s for arr in extra[c.TOPIC_DIAGNOSTICS] for s in arr.status
              if s.level == DiagnosticStatus.WARN and "late" in s.message][-1]  # fmt: skip
    assert "controller answers were late" in status.message and "held" in status.message
    kv = {k.key: k.value for k in status.values}
    assert int(kv["late_answers"]) > 0 and 0.05 < float(kv["late_answers_fraction"]) < 0.2
    assert int(kv["late_answers_longest_run"]) >= 1
