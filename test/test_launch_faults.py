"""`clid launch` and the nodes under faults (issue 11): a diverged estimator stops the run at
once with the reason; an out-of-range runtime setpoint is refused."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import pytest

from clid_ros.launcher import LaunchPlan, run_plan

from .rosutil import isolate_ros, probe
from .test_nodes import SIMUBF, _set_param, start_node, stop

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


#: a loop stand-in: 40 samples of the SIMUBF loop, y = 1e200 from sample 30 on (the estimate
#: diverges there), then it idles until stopped
FEEDER = """
import signal, sys, time
import rclpy
from sensor_msgs.msg import JointState
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build
from clid_ros.nodes import common as c
signal.signal(signal.SIGINT, lambda *a: sys.exit(0))
rclpy.init()
node = rclpy.create_node("feeder")
pub_y = node.create_publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
pub_u = node.create_publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
while pub_y.get_subscription_count() < 1 or pub_u.get_subscription_count() < 1:
    time.sleep(0.05)
data = simulate(build("simubf", seed=1, samples=40))
for k in range(40):
    y = 1e200 if k >= 30 else data.y[k]
    pub_y.publish(c.sample_msg(k * 10**9, ["y"], [y]))
    pub_u.publish(c.sample_msg(k * 10**9, ["u", "u_c", "r", "x"],
                               [data.u[k], data.u[k], data.r[k], data.r[k]]))
while True:
    time.sleep(0.1)
"""


def test_launch_stops_at_once_on_a_diverged_estimator(tmp_path: Path) -> None:
    """The estimator diverges on sample 30: run_plan (what `clid launch` runs) returns 1 with
    the estimator's reason within seconds, not after its timeout."""
    plan = LaunchPlan()
    plan.nodes["estimator"] = {
        "controller_source": "parameters", "rst.R": SIMUBF["R"], "rst.S": SIMUBF["S"],
        "rst.T": SIMUBF["T"], "sample_time": 1.0, "algorithm": "cloe", "na": 2, "nb": 2,
        "d": 0, "validate_every": 0, "samples": 1000,
    }  # fmt: skip
    plan.extra["feeder"] = [sys.executable, "-c", FEEDER]
    timeout = 120.0
    t0 = time.monotonic()
    code, result, error = run_plan(plan, timeout=timeout, log_dir=tmp_path, progress=False)
    took = time.monotonic() - t0
    assert code == 1 and result is None
    assert "diverged" in error and "timed out" not in error, error
    assert took < timeout / 2, took  # the run stopped on the error, not on the timeout
    assert "Traceback" not in (tmp_path / "estimator.log").read_text()


@pytest.mark.parametrize(("node", "name", "value"),
                         [("controller", "setpoint", 1e308), ("controller", "setpoint", -1e7),
                          ("excitation", "amplitude", 1e12)])  # fmt: skip
def test_runtime_signal_levels_out_of_range_are_refused(
    tmp_path: Path, node: str, name: str, value: float
) -> None:
    """``controller setpoint = 1e308`` was accepted (and made the estimator diverge): the
    loop's runtime signal levels have a range, a value outside it is refused with a reason."""
    proc = start_node(node, "scenario:=simubf", log=tmp_path / f"{node}.log")
    try:
        with probe() as pr:
            res = _set_param(pr, node, name, value)
            assert not res.successful
            assert name in res.reason or "range" in res.reason, res.reason
            ok = _set_param(pr, node, name, 0.5)
            assert ok.successful, ok.reason
    finally:
        assert stop(proc) == 0
