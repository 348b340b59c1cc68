"""Runtime law switch of the controller node over real DDS between real processes.

plant + controller + excitation (SIMUBF, lock-step) run; mid-run the test sets refused laws
(an unstable S, an R of the wrong type, an atomic call with an unstable S) and then a new RST
law in one ``SetParameters`` call and a second one in one ``SetParametersAtomically`` call. It
reads back the re-published descriptions (``switch_stamp``, ``switch_index``) and the whole
``clid/u`` stream, and recomputes every controller output offline with the core
(``ControllerStep`` with ``switch`` at each ``switch_stamp``): equal to the last bit, so the
first answer by each new law is the one stamped ``switch_stamp`` and the refused laws changed
nothing. The bumpless criterion of the issue holds at each switch:
``|u(t) − u_old(t)| ≤`` the excitation step (2 × the PRBS amplitude).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros.core.closedloop import ControllerStep
from clid_ros.core.controllers import RSTController, make_controller
from clid_ros.core.description import parse_description
from clid_ros.core.design import design_rst
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import build
from clid_ros.nodes import common as c

from .rosutil import controller_node, isolate_ros, probe, stop
from .test_nodes import start_node

pytestmark = pytest.mark.ros

#: samples of each run: lock-step (controller node), real time at 250 Hz (loop node)
SAMPLES = {"controller": 6000, "loop": 3000}


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def array(name: str, values: list[float]) -> ParameterMsg:
    return ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values))  # fmt: skip


def rst_params(R: list[float], S: list[float], T: list[float]) -> list[ParameterMsg]:
    return [array("rst.R", R), array("rst.S", S), array("rst.T", T)]


def set_params(pr: Any, node: str, params: list[ParameterMsg]) -> list[Any]:
    req = SetParameters.Request()
    req.parameters = params
    return list(pr.call(SetParameters, f"/{node}/set_parameters", req, timeout=20).results)


def set_atomically(pr: Any, node: str, params: list[ParameterMsg]) -> Any:
    req = SetParametersAtomically.Request()
    req.parameters = params
    return pr.call(SetParametersAtomically, f"/{node}/set_parameters_atomically", req,
                   timeout=20).result  # fmt: skip


def rst_S_value(pr: Any, node: str) -> list[float] | None:
    req = GetParameters.Request()
    req.names = ["rst.S"]
    vals = pr.call(GetParameters, f"/{node}/get_parameters", req).values
    if not vals or vals[0].type == ParameterType.PARAMETER_NOT_SET:  # never set: no value
        return None
    return list(vals[0].double_array_value)


def start_loop(node: str, tmp_path: Path) -> dict[str, Any]:
    """plant + controller + excitation in lock-step (``node`` = controller), or loop +
    excitation (the ``loop`` node: plant and controller in one process); this probe subscribes
    clid/u."""
    common = ("scenario:=simubf", f"samples:={SAMPLES[node]}")
    if node == "controller":
        return {
            # clid/u: the plant and this probe
            "controller": start_node(
                "controller", *common, "wait_for_subscribers:=2", log=tmp_path / "controller.log"
            ),
            "plant": start_node("plant", *common, log=tmp_path / "plant.log"),
            "excitation": start_node("excitation", *common, log=tmp_path / "excitation.log"),
        }
    # real time (the switch in the sampler thread), 250 Hz: the lock-step loop node would be
    # done before the test's calls
    rt = (*common, "mode:=realtime", "sample_time:=0.004")
    return {
        "loop": start_node(
            "loop",
            *rt,
            "wait_for_subscribers:=0",
            "wait_for_u_subscribers:=1",
            log=tmp_path / "loop.log",
        ),
        "excitation": start_node("excitation", *rt, log=tmp_path / "excitation.log"),
    }


@pytest.mark.parametrize("node", ["controller", "loop"])
def test_rst_law_switched_bumplessly_at_runtime_and_refused_laws_change_nothing(
    tmp_path: Path, node: str
) -> None:
    setup = build("simubf")
    A, B = setup.truth.A.tolist(), setup.truth.B.tolist()
    law1 = design_rst(A, B, bandwidth=0.6, sample_time=1.0, min_modulus_margin=0.0)
    law2 = design_rst(A, B, bandwidth=0.4, sample_time=1.0, min_modulus_margin=0.0)
    with probe() as pr:
        pr.subscribe(JointState, c.TOPIC_U, c.LOOP_QOS)
        pr.subscribe(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
        procs = start_loop(node, tmp_path)
        try:
            pr.wait_for(lambda: len(pr.got(c.TOPIC_U)) >= 300, 60, "300 answers")
            # refused: an unstable S (one SetParameters call), an R of the wrong type, an
            # unstable S set atomically
            res = set_params(pr, node, rst_params(law1.R, [1.0, -2.5], law1.T))
            assert not any(r.successful for r in res)
            assert all("unstable controller" in r.reason for r in res), res[0].reason
            bad_r = ParameterMsg(name="rst.R", value=ParameterValue(
                type=ParameterType.PARAMETER_STRING, string_value="0.8"))  # fmt: skip
            res = set_params(pr, node, [bad_r, array("rst.S", law1.S), array("rst.T", law1.T)])
            assert not any(r.successful for r in res) and res[0].reason.strip()
            res1 = set_atomically(pr, node, rst_params(law1.R, [1.0, 0.5, -1.2], law1.T))
            assert not res1.successful and "unstable controller" in res1.reason
            assert rst_S_value(pr, node) is None  # never set
            n_refused = len(pr.got(c.TOPIC_U))
            # law 1 in one SetParameters call
            res = set_params(pr, node, rst_params(law1.R, law1.S, law1.T))
            assert all(r.successful for r in res), [r.reason for r in res]

            def described(index: int) -> bool:
                return any(d.get("switch_index") == index
                           for d in pr.json_results(c.TOPIC_CONTROLLER))  # fmt: skip

            pr.wait_for(lambda: described(1), 60, "the description of switch 1")
            n1 = len(pr.got(c.TOPIC_U))
            pr.wait_for(lambda: len(pr.got(c.TOPIC_U)) >= n1 + 200, 60, "answers of law 1")
            # law 2 in one SetParametersAtomically call
            res1 = set_atomically(pr, node, rst_params(law2.R, law2.S, law2.T))
            assert res1.successful, res1.reason
            pr.wait_for(lambda: described(2), 60, "the description of switch 2")
            assert rst_S_value(pr, node) == law2.S
            pr.wait_for(lambda: len(pr.got(c.TOPIC_U)) >= SAMPLES[node], 120, "every answer")
            if "plant" in procs:
                pr.wait_for(lambda: procs["plant"].poll() is not None, 60, "the plant's end")
        finally:
            codes = {name: stop(p) for name, p in procs.items()}
        descs = pr.json_results(c.TOPIC_CONTROLLER)
        msgs = pr.got(c.TOPIC_U)
    for name, code in codes.items():
        text = (tmp_path / f"{name}.log").read_text()
        assert code == 0 and "Traceback" not in text, text
    log = (tmp_path / f"{node}.log").read_text()
    assert log.count("controller law refused") == 3, log
    # one description per law: the refused ones published nothing
    assert [d.get("switch_index", 0) for d in descs] == [0, 1, 2]
    assert "switch_stamp" not in descs[0]
    switches = {d["switch_stamp"]: d for d in descs[1:]}
    parsed = [parse_description(json.dumps(d)) for d in descs]  # as the estimator reads them
    assert [(p.switch_stamp, p.switch_index) for p in parsed] == [
        (None, 0), *((s, i) for i, s in enumerate(switches, start=1))]  # fmt: skip
    assert descs[1]["rst"] == {"R": law1.R, "S": law1.S, "T": law1.T}
    assert descs[2]["rst"] == {"R": law2.R, "S": law2.S, "T": law2.T}
    stamps = [c.stamp_to_ns(m.header.stamp) for m in msgs]
    ts = stamps[1] - stamps[0]
    assert stamps == [stamps[0] + k * ts for k in range(SAMPLES[node])], "an answer was lost"
    k1, k2 = (stamps.index(s) for s in sorted(switches))
    assert n_refused <= k1 < k2  # law 1 came after the refused ones
    # the whole u stream recomputed by the core, switching at each switch_stamp
    assert_u_recomputed_bumpless(setup, msgs, stamps, switches, lambda d: RSTController(
        RST.of(d["rst"]["R"], d["rst"]["S"], d["rst"]["T"])))  # fmt: skip
    assert np.isfinite([m.position for m in msgs]).all()


# -- across kinds, on the node in this process (its callbacks called directly) -----------------


def params(law: dict[str, Any]) -> list[Any]:
    from rclpy.parameter import Parameter

    return [Parameter(k, Parameter.Type.DOUBLE_ARRAY, v) if isinstance(v, list)
            else Parameter(k, value=v) for k, v in law.items()]  # fmt: skip


def answer_some(node: Any, n: int, start: int) -> None:
    """``n`` measurements answered by the node's own answer step (y from a fixed sequence)."""
    rng = np.random.default_rng(start)
    for k in range(start, start + n):
        node.answer(k * node.ts_ns, (float(rng.normal()), float("nan"), 0.0), 0.5)


@pytest.mark.parametrize(("scenario", "law", "kind"), [
    ("simubf", {"type": "pid", "pid.kp": 0.2, "pid.ki": 0.05}, "PID"),
    ("simubf", {"type": "dmc", "dmc.step_response": [0.0, 1.0, 2.0, 2.5, 2.8, 3.0], "dmc.p": 5,
                "dmc.m": 2, "dmc.lam": 1.0}, "DMC"),
    ("itcli5", {"pid.kp": 0.5, "pid.ki": 0.1, "pid.kd": 0.2, "pid.tf": 0.5}, "PID"),  # no IMC
    ("fopdt_mpc", {"dmc.lam": 1.0}, "DMC"),
    ("fopdt_mpc", {"type": "rst", "rst.R": [0.5, -0.3], "rst.S": [1.0, -1.0]}, "RSTController"),
])  # fmt: skip
def test_law_of_another_kind_switched_in_at_the_next_answer(
    context: Any, scenario: str, law: dict[str, Any], kind: str
) -> None:
    node = controller_node(context, scenario)
    try:
        answer_some(node, 50, 0)
        old = node.loop.controller
        res = node.set_parameters_atomically(params(law))
        assert res.successful, res.reason
        assert node.loop.controller is old  # not before the next sample
        answer_some(node, 1, 50)
        assert type(node.loop.controller).__name__ == kind
        assert (node.law.index, node.law.stamp) == (1, 50 * node.ts_ns)
        d = node.law.description(node.setpoint)
        assert d["switch_index"] == 1 and d["type"] == kind.replace("Controller", "").lower()
        for k, v in law.items():
            if k.startswith(("pid.", "dmc.")):
                assert d["settings"][k.split(".")[1]] == v
    finally:
        node.destroy_node()


@pytest.mark.parametrize(("law", "word"), [
    ({"type": "pid"}, "kp, ki and kd are all 0"),
    ({"type": "pid", "pid.kp": 1.0, "pid.ki": -1.0}, "same sign"),
    ({"type": "dmc", "dmc.p": 5, "dmc.m": 2}, "model_horizon"),  # simubf has no DMC model
    ({"rst.R": [], "rst.S": [1.0]}, "rst.R"),
    ({"rst.S": [0.0, 1.0]}, "S"),
    ({"rst.S": [1.0, float("nan")]}, "finite"),
    ({"rst.S": [1.0] + [0.0] * 300}, "at most 256"),  # refused before any root finding
    ({"type": "dmc", "dmc.step_response": [0.1] * 300, "dmc.p": 5, "dmc.m": 2}, "at most 256"),
])  # fmt: skip
def test_refused_law_changes_nothing(context: Any, law: dict[str, Any], word: str) -> None:
    node = controller_node(context, "simubf")
    try:
        answer_some(node, 20, 0)
        before = (node.loop.controller, node.get_parameter("type").value)
        res = node.set_parameters_atomically(params(law))
        assert not res.successful and word in res.reason and "\n" not in res.reason, res.reason
        answer_some(node, 5, 20)
        assert (node.loop.controller, node.get_parameter("type").value) == before
        assert node.law.index == 0 and node.law.pending is None
        assert not node.has_parameter("rst.S") or node.settings.rst_S is None
    finally:
        node.destroy_node()


def test_set_parameters_call_sets_the_law_together_and_the_others_one_by_one(
    context: Any,
) -> None:
    """The node's SetParameters service (its callback called as the executor would): the law
    parameters of the call validated together (one refusal for both), the setpoint apart."""
    node = controller_node(context, "simubf")
    try:
        req = SetParameters.Request()
        req.parameters = [
            ParameterMsg(name="setpoint", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=2.0)),
            array("rst.S", [1.0, -2.5]),  # unstable
            array("rst.R", [0.5, -0.3]),
        ]  # fmt: skip
        res = node.param_service._set_parameters_callback(req, SetParameters.Response()).results
        assert [r.successful for r in res] == [True, False, False]
        assert res[1].reason == res[2].reason and "unstable controller" in res[1].reason
        assert node.setpoint == 2.0 and node.settings.rst_R is None and node.law.pending is None
        req.parameters = [array("rst.R", [0.5, -0.3]), array("rst.S", [1.0, -1.0])]
        res = node.param_service._set_parameters_callback(req, SetParameters.Response()).results
        assert all(r.successful for r in res)
        assert node.law.pending is not None and node.law.pending.to_rst().S.tolist() == [1.0, -1.0]
    finally:
        node.destroy_node()


def assert_u_recomputed_bumpless(setup: Any, msgs: list[Any], stamps: list[int],
                                 switches: dict[int, dict[str, Any]],
                                 new_law: Callable[[dict[str, Any]], Any]) -> None:  # fmt: skip
    """The live ``clid/u`` stream ``msgs`` (stamps ``stamps``) equals, to the last bit, the core's
    ``ControllerStep`` from the scenario's controller switched at each ``switch_stamp`` to
    ``new_law(description)``; and at each switch the answer is within two excitation steps of
    what the old law would have answered (bumpless)."""
    step = ControllerStep(setup.controller, "setpoint", 0.0)
    amplitude = float(setup.excitation.amplitude)
    for k, m in enumerate(msgs):
        ch = dict(zip(m.name, m.position, strict=True))
        if stamps[k] in switches:
            old = json.loads(json.dumps(step.controller.description()))
            u_old = make_controller(old["type"], **old["settings"])
            u_old.initialise(*step.past())
            u_old_t = u_old.step(ch["y"], ch["r"])  # what the old law would have answered
            assert step.switch(new_law(switches[stamps[k]]))
        a = step.answer(ch["y"], ch["x"])
        assert a.u_c == ch["u_c"] and a.r == ch["r"], (k, a, ch)
        if stamps[k] in switches:
            assert abs(a.u_c - u_old_t) <= 2.0 * amplitude, (k, a.u_c, u_old_t)
