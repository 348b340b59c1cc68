"""The estimator node given the controller as the user knows it (issue 12): ``controller_source:
parameters`` with ``controller_type: pid``, the gains ``pid.kp/ki/kd`` and ``pid.form``.

Reference: the ITCLI fifth-order plant (seed 000, "ITCLI") under a PID with those gains, simulated
by the core (``controllers.PID`` with ``tf = 0``, which is the ``control_toolbox_legacy`` form:
``test_pidforms.py`` pins the two), identified offline with the PID's exact RST; the live
estimate fed the same samples over DDS must equal it to 1e-12, and its result names that RST.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from numpy.testing import assert_allclose
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros import wire
from clid_ros.core.closedloop import simulate
from clid_ros.core.controllers import PID
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.nodes import common as c

from .rosutil import probe
from .test_nodes import ros_isolation, start_node, stop  # noqa: F401 (the fixture)

N = 300


def test_estimator_takes_the_pid_by_its_gains(tmp_path: Path) -> None:
    base = build("itcli5", seed=3, samples=N)
    imc = base.controller
    pid = PID(kp=imc.kp, ki=imc.ki, kd=imc.kd, tf=0.0, sample_time=1.0)
    setup = dataclasses.replace(base, controller=pid)
    data = simulate(setup)
    ref, _ = identify(EstimatorConfig("cloe", 3, 3, 0), setup.predictor_controller,
                      data.y, data.r, data.u)  # fmt: skip
    proc = start_node(
        "estimator", "controller_source:=parameters", "controller_type:=pid",
        f"pid.kp:={imc.kp!r}", f"pid.ki:={imc.ki!r}", f"pid.kd:={imc.kd!r}",
        "pid.form:=control_toolbox_legacy", "sample_time:=1.0", "algorithm:=cloe", "na:=3",
        "nb:=3", "d:=0", f"samples:={N}", "validate_every:=0", log=tmp_path / "estimator.log",
    )  # fmt: skip
    try:
        with probe() as pr:
            pub_y = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
            pub_u = pr.publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
            pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
            pr.wait_for(lambda: pub_y.get_subscription_count() >= 1
                        and pub_u.get_subscription_count() >= 1, 30, "the estimator")  # fmt: skip
            for k in range(N):
                ns = k * 1_000_000_000
                pub_y.publish(c.sample_msg(ns, ["y"], [data.y[k]]))
                pub_u.publish(c.sample_msg(ns, ["u", "u_c", "r", "x"],
                                           [data.u[k], data.u[k], data.r[k], 0.0]))  # fmt: skip
            pr.wait_for(lambda: bool(pr.got(c.TOPIC_RESULT)), 60, "the result")
            res = json.loads(pr.got(c.TOPIC_RESULT)[-1].data)
    finally:
        assert stop(proc) == 0
    rst = setup.predictor_controller
    assert_allclose(res["controller"]["R"], rst.R, rtol=0, atol=1e-15)
    assert_allclose(res["controller"]["S"], rst.S, rtol=0, atol=1e-15)
    assert_allclose(res["controller"]["T"], rst.T, rtol=0, atol=1e-15)
    assert_allclose(res["theta"], ref.theta, rtol=0, atol=1e-12)


def test_bad_pid_parameters_stop_the_estimator_with_the_reason(tmp_path: Path) -> None:
    log = tmp_path / "estimator.log"
    proc = start_node(
        "estimator", "controller_source:=parameters", "controller_type:=pid", "pid.kp:=1.0",
        "pid.ti:=5.0", "pid.form:=control_toolbox", "sample_time:=1.0", "na:=2", "nb:=2", "d:=0",
        log=log,
    )  # fmt: skip
    try:
        with probe() as pr:  # the estimator's latched status says why it stopped
            pr.subscribe(String, wire.status_topic("estimator"), c.LATCHED_QOS)

            def error() -> str | None:
                got = [json.loads(m.data) for m in pr.got(wire.status_topic("estimator"))]
                return next((g["error"] for g in got if g.get("error")), None)

            pr.wait_for(lambda: error() is not None, 60, "the estimator's error status")
            reason = error()
    finally:
        stop(proc)
    assert reason is not None and reason.startswith("invalid PID parameters") and "ti" in reason
    assert "Traceback" not in log.read_text()
