"""Issue 14, "Live": the estimator's closed-loop subspace step response on
``clid/estimator/step_response`` and a DMC that takes its model from there
(``dmc.model_source: identified``).

Unit tests: the message layout (encode / decode / refusals, :mod:`clid_ros.core.stepmsg`), the
model length rule, the controller node's model replacement (its callbacks called in this
process) equal to the last bit to a ``dmc.step_response`` parameter switch, the estimator's
cadence and counted failures, its hand-over to the worker (in this process).

Live test (real processes over DDS): plant + controller (``fopdt_mpc``, DMC, ``dmc.model_source:
identified``) + excitation, lock-step, and the estimator with ``cl_subspace.every``; the
controller's re-published description says it switched to an identified model; the step
coefficients published are within a stated tolerance of the true plant's; the whole ``clid/u``
stream recomputed by the core (``ControllerStep`` with the switch at ``switch_stamp`` to the DMC
of the published model) equals the live one to the last bit, and at the switch ``|u(t) −
u_old(t)|`` (what the old DMC would have answered) is within the excitation step (2 × the PRBS
amplitude), as the issue 13 switch tests check.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from clid_ros.core.controllers import make_controller
from clid_ros.core.errors import DataError
from clid_ros.core.scenarios import build
from clid_ros.core.stepmsg import (
    TOPIC_STEP_INFO,
    TOPIC_STEP_RESPONSE,
    decode_step,
    encode_step,
    fit_model_length,
    step_layout,
)
from clid_ros.nodes import common as c
from clid_ros.nodes.estimator import DESCRIPTION_QOS

from .rosutil import controller_node, isolate_ros, probe, stop
from .test_nodes import start_node
from .test_switch_live import assert_u_recomputed_bumpless


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


# -- the message -------------------------------------------------------------------------------


def test_layout_is_labelled_coefficient_output_input_with_row_major_strides() -> None:
    dims, data = encode_step(np.array([0.0, 0.5, 0.75]))
    assert dims == [("coefficient", 3, 3), ("output", 1, 1), ("input", 1, 1)]
    assert data == [0.0, 0.5, 0.75]
    assert decode_step(dims, data) == data
    # the (i, 1, 1) array of ClSubspaceResult.step reads the same
    assert encode_step(np.array([0.0, 0.5, 0.75]).reshape(3, 1, 1)) == (dims, data)


@pytest.mark.parametrize(("dims", "data", "offset", "word"), [
    ([("coefficients", 2, 2), ("output", 1, 1), ("input", 1, 1)], [1.0, 2.0], 0, "labels"),
    ([("coefficient", 2, 2), ("output", 1, 1)], [1.0, 2.0], 0, "labels"),
    ([("coefficient", 2, 4), ("output", 2, 2), ("input", 1, 1)], [1.0] * 4, 0, "SISO"),
    ([("coefficient", 2, 3), ("output", 1, 1), ("input", 1, 1)], [1.0, 2.0], 0, "layout"),
    ([("coefficient", 0, 0), ("output", 1, 1), ("input", 1, 1)], [], 0, "layout"),
    (step_layout(3), [1.0, 2.0], 0, "2 values for a layout of 3"),
    (step_layout(2), [1.0, math.nan], 0, "not finite"),
    (step_layout(2), [1.0, math.inf], 0, "not finite"),
    (step_layout(2), [1.0, 2.0], 1, "data_offset"),
])  # fmt: skip
def test_bad_message_refused_with_one_line(
    dims: list[Any], data: list[float], offset: int, word: str
) -> None:
    with pytest.raises(DataError) as err:
        decode_step(dims, data, offset)
    assert word in str(err.value) and "\n" not in str(err.value)


def test_encode_refuses_what_is_no_siso_step_response() -> None:
    for bad in (np.zeros((3, 2, 2)), np.array([]), np.array([1.0, math.nan])):
        with pytest.raises(DataError):
            encode_step(bad)


def test_model_length_cut_or_last_coefficient_held() -> None:
    assert fit_model_length([1.0, 2.0, 3.0], 2) == [1.0, 2.0]
    assert fit_model_length([1.0, 2.0, 3.0], 3) == [1.0, 2.0, 3.0]
    assert fit_model_length([1.0, 2.0, 3.0], 5) == [1.0, 2.0, 3.0, 3.0, 3.0]
    with pytest.raises(DataError):
        fit_model_length([], 3)


# -- the controller node, in this process (its callbacks called directly) ----------------------


def dmc_node(ctx: Any, source: str) -> Any:
    return controller_node(ctx, "fopdt_mpc", **{"dmc.model_source": source})


def step_msg(dims: list[tuple[str, int, int]], data: list[float]) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=st) for lb, n, st in dims]
    msg.data = data
    return msg


def answers(node: Any, start: int, n: int) -> list[float]:
    """``n`` measurements answered by the node's own answer step (y, x from a fixed sequence)."""
    rng = np.random.default_rng(start)
    out = []
    for k in range(start, start + n):
        node.answer(k * node.ts_ns, (float(rng.normal()), math.nan, 0.0), float(rng.normal()))
        out.append(node.loop.u_c)
    return out


def test_identified_model_is_the_same_switch_as_a_step_response_parameter(context: Any) -> None:
    """A received step response (30 coefficients, held up to the DMC's N = 60) switched in by
    the node equals, to the last bit, the law of a ``dmc.step_response`` parameter set to the
    fitted coefficients: same answers after the switch, same description apart from the
    ``model_source`` fields, same switch stamp."""
    from rclpy.parameter import Parameter

    a = np.exp(-0.1)
    s = [0.0] + [0.9 * (1 - a**k) for k in range(1, 30)]  # 10 % off in gain
    ident, param = dmc_node(context, "identified"), dmc_node(context, "parameter")
    try:
        n_model = len(ident.loop.controller.step_response)
        assert n_model == 60
        for node in (ident, param):
            answers(node, 0, 80)
        ident.law.on_step_response(step_msg(*encode_step(s)))
        res = param.set_parameters([Parameter("dmc.step_response", Parameter.Type.DOUBLE_ARRAY,
                                              fit_model_length(s, n_model))])  # fmt: skip
        assert res[0].successful, res[0].reason
        assert ident.law.pending is not None and param.law.pending is not None
        u_ident, u_param = answers(ident, 80, 60), answers(param, 80, 60)
        assert u_ident == u_param
        assert ident.loop.controller.step_response.tolist() == s + [s[-1]] * 30
        d_ident = ident.law.description(ident.setpoint)
        d_param = param.law.description(param.setpoint)
        assert (d_ident.pop("model_source"), d_ident.pop("identified_models")) == ("identified", 1)
        assert d_ident == d_param and d_ident["switch_stamp"] == 80 * ident.ts_ns
        assert ident.get_parameter("dmc.step_response").value == param.get_parameter(
            "dmc.step_response").value  # fmt: skip
        # bad messages: counted, ignored (no switch pending, the law in force kept)
        before = ident.loop.controller
        ident.law.on_step_response(step_msg(step_layout(3), [1.0, math.nan, 1.0]))
        ident.law.on_step_response(step_msg([("coefficient", 2, 2)], [1.0, 1.0]))
        ident.law.on_step_response(step_msg(*encode_step([0.0] * 5)))  # all zeros: refused
        answers(ident, 140, 2)
        assert ident.law.bad_models == 2 and ident.law.refused == 1
        assert ident.loop.controller is before and ident.law.index == 1
    finally:
        ident.destroy_node()
        param.destroy_node()


# -- the estimator node, in this process (samples handed to its callback) ---------------------


def estimator_node(ctx: Any, *extra: tuple[str, Any]) -> Any:
    from rclpy.parameter import Parameter

    from clid_ros.nodes.estimator import EstimatorNode

    from .test_nodes import SIMUBF

    over = [("controller_source", "parameters"), ("sample_time", 1.0), ("algorithm", "cloe"),
            ("na", 2), ("nb", 2), ("d", 0), ("validate_every", 0), ("y_source", "controller"),
            *extra]  # fmt: skip
    params = [Parameter(k, value=v) for k, v in over]
    params += [Parameter(f"rst.{k}", Parameter.Type.DOUBLE_ARRAY, v) for k, v in SIMUBF.items()]
    return EstimatorNode(context=ctx, parameter_overrides=params)


def test_estimator_identifies_its_window_every_n_samples_and_counts_failures(
    context: Any,
) -> None:
    """``cl_subspace.every = 50``, ``rows = 30`` (248 samples needed): the windows of 50 … 200
    samples fail (counted, logged), those of 250 … 450 are published; the last one equals
    ``identify_cl_subspace`` on the same samples offline, to the last bit."""
    from clid_ros.core.closedloop import simulate
    from clid_ros.core.clsubspace import identify_cl_subspace

    data = simulate(build("simubf", seed=3, samples=450))
    node = estimator_node(context, ("cl_subspace.every", 50), ("cl_subspace.rows", 30))
    sent: list[Any] = []
    node.pub_step.publish = sent.append
    infos: list[Any] = []
    node.pub_step_info.publish = infos.append
    try:
        for k in range(450):
            vals = [data.u[k], data.u[k], data.r[k], data.r[k], data.y[k]]
            node.on_u(c.encode_sample(k * 10**9, ["u", "u_c", "r", "x", "y"], vals))
        assert (node.cl_failed, node.cl_published) == (4, 5)
        off = identify_cl_subspace(data.r, data.u, data.y, 30)
        last = decode_step([(d.label, d.size, d.stride) for d in sent[-1].layout.dim],
                           list(sent[-1].data))  # fmt: skip
        assert last == off.step[:, 0, 0].tolist()
        info = json.loads(infos[-1].data)
        assert (info["samples"], info["stamp_ns"], info["rows"]) == (450, 449 * 10**9, 30)
        assert info["step_std"] == off.as_dict()["std"]["step"]
    finally:
        node.destroy_node()


def test_estimator_hands_the_identification_to_its_worker(context: Any) -> None:
    """``validate_in_background``: the window goes to the worker (the same one as the periodic
    validation, which runs beside it); a window too short comes back as a counted failure with
    its one-line reason; the result published by the node's collect timer equals the offline
    identification to the last bit."""
    import time

    from clid_ros.core.closedloop import simulate
    from clid_ros.core.clsubspace import identify_cl_subspace

    data = simulate(build("simubf", seed=3, samples=300))
    node = estimator_node(context, ("cl_subspace.every", 150), ("cl_subspace.rows", 20),
                          ("validate_in_background", True), ("validate_every", 300))  # fmt: skip
    sent: list[Any] = []
    node.pub_step.publish = sent.append
    node.pub_step_info.publish = lambda msg: None
    reasons: list[str] = []
    failed = node.cl_subspace_failed
    node.cl_subspace_failed = lambda reason: (reasons.append(reason), failed(reason))
    deadline = time.monotonic() + 60

    def feed(k0: int, k1: int) -> None:
        for k in range(k0, k1):
            vals = [data.u[k], data.u[k], data.r[k], data.r[k], data.y[k]]
            node.on_u(c.encode_sample(k * 10**9, ["u", "u_c", "r", "x", "y"], vals))

    try:
        assert node.validator is not None
        feed(0, 150)  # 150 samples: fewer than the 168 that rows = 20 needs
        while not reasons and time.monotonic() < deadline:
            node.collect_cl_subspace()
            time.sleep(0.01)
        assert node.cl_failed == 1 and "samples" in reasons[0] and "\n" not in reasons[0]
        feed(150, 300)
        assert not sent and set(node.validator.jobs) == {"validation", "cl_subspace"}
        while not sent and time.monotonic() < deadline:
            node.collect_cl_subspace()
            time.sleep(0.01)
        off = identify_cl_subspace(data.r, data.u, data.y, 20)
        assert list(sent[0].data) == off.step[:, 0, 0].tolist()
        assert (node.cl_published, node.cl_failed) == (1, 1)
        while (val := node.validator.collect()) is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert val is not None and val[2] is None  # the validation, from the same worker
    finally:
        node.destroy_node()


def test_estimator_refuses_cl_subspace_with_actuator_injection(context: Any) -> None:
    from clid_ros.core.errors import ClidError

    with pytest.raises(ClidError, match="excitation at the setpoint"):
        estimator_node(context, ("cl_subspace.every", 50), ("injection", "actuator"))


# -- live ---------------------------------------------------------------------------------------

#: samples of the run (lock-step), the cl-subspace cadence and its rows: one model identified
#: and switched in (the new law's window would be full EVERY samples after the switch)
SAMPLES, EVERY, ROWS = 2400, 1200, 30
#: |ŝ_k − s_k| ≤ 4 σ̂_k + 0.05 for every k (σ ≈ 0.06 at 1200 samples, σ_noise = 0.1)
STEP_SIGMAS, STEP_SLACK = 4.0, 0.05


@pytest.mark.ros
def test_dmc_relearns_its_model_in_closed_loop(tmp_path: Path) -> None:
    setup = build("fopdt_mpc")
    common = ("scenario:=fopdt_mpc", f"samples:={SAMPLES}")
    with probe() as pr:
        pr.subscribe(JointState, c.TOPIC_U, c.LOOP_QOS)
        pr.subscribe(String, c.TOPIC_CONTROLLER, DESCRIPTION_QOS)  # every one, not the last
        pr.subscribe(Float64MultiArray, TOPIC_STEP_RESPONSE, c.LATCHED_QOS)
        pr.subscribe(String, TOPIC_STEP_INFO, c.LATCHED_QOS)
        procs = {
            "estimator": start_node(
                "estimator", "scenario:=fopdt_mpc", f"cl_subspace.every:={EVERY}",
                f"cl_subspace.rows:={ROWS}", "validate_every:=0", "y_source:=controller",
                # in the node: a lock-step loop runs flat out, and the SCHED_IDLE worker may
                # get no CPU before the loop has ended (the worker path: the in-process tests)
                "validate_in_background:=false",
                log=tmp_path / "estimator.log"),
            # clid/u: the plant, the estimator and this probe
            "controller": start_node("controller", *common, "dmc.model_source:=identified",
                                     "wait_for_subscribers:=3",
                                     log=tmp_path / "controller.log"),
            "plant": start_node("plant", *common, log=tmp_path / "plant.log"),
            "excitation": start_node("excitation", *common, log=tmp_path / "excitation.log"),
        }  # fmt: skip
        try:

            def switched() -> bool:
                return any(d.get("switch_index", 0) >= 1 and d.get("identified_models")
                           for d in pr.json_results(c.TOPIC_CONTROLLER))  # fmt: skip

            pr.wait_for(switched, 60, "the controller's switch to an identified model")
            pr.wait_for(lambda: len(pr.got(c.TOPIC_U)) >= SAMPLES, 60, "every answer")
            pr.wait_for(lambda: procs["plant"].poll() is not None, 30, "the plant's end")
            # this probe takes the 2400 answers first: the model may still be in its queue
            pr.wait_for(lambda: bool(pr.got(TOPIC_STEP_RESPONSE) and pr.got(TOPIC_STEP_INFO)),
                        30, "the published model")  # fmt: skip
        finally:
            codes = {name: stop(p) for name, p in procs.items()}
        descs = pr.json_results(c.TOPIC_CONTROLLER)
        msgs = pr.got(c.TOPIC_U)
        models = pr.got(TOPIC_STEP_RESPONSE)
        infos = pr.json_results(TOPIC_STEP_INFO)
    for name, code in codes.items():
        text = (tmp_path / f"{name}.log").read_text()
        assert code == 0 and "Traceback" not in text, (name, text)
    assert "cl_subspace: step response s_1..s_30" in (tmp_path / "estimator.log").read_text()
    # the first model: the coefficients against the true plant's step response
    first = decode_step([(d.label, d.size, d.stride) for d in models[0].layout.dim],
                        list(models[0].data))  # fmt: skip
    info = infos[0]
    assert info["samples"] == EVERY and info["rows"] == ROWS and len(info["step_std"]) == ROWS
    true = np.array([0.0, *(1 - np.exp(-0.1 * k) for k in range(1, ROWS))])  # e^{-0.1s}/(s+1)
    err = np.abs(np.array(first) - true)
    band = STEP_SIGMAS * np.array(info["step_std"]) + STEP_SLACK
    assert (err <= band).all(), (err.max(), list(zip(err, band, strict=True)))
    # the switches: each to the DMC of a published model, held to N = 60
    # one switch: the new law's window fills again, EVERY more samples after the end
    assert [d.get("switch_index", 0) for d in descs] == [0, 1]
    assert [d["identified_models"] for d in descs] == [0, 1]
    switches = {d["switch_stamp"]: d for d in descs if d.get("switch_index")}
    d1 = switches[min(switches)]
    assert d1["settings"]["step_response"] == fit_model_length(first, 60)
    # the whole u stream recomputed by the core, switching at each switch_stamp; bumpless
    stamps = [c.stamp_to_ns(m.header.stamp) for m in msgs]
    assert len(stamps) == SAMPLES and set(switches) <= set(stamps)
    assert_u_recomputed_bumpless(setup, msgs, stamps, switches,
                                 lambda d: make_controller(d["type"], **d["settings"]))  # fmt: skip
