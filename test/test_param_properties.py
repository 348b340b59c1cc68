"""Property tests of node parameter values (issue 11, item 6): at start (parameter overrides,
what a params file or ``-p`` gives) and at runtime (``SetParameters`` against one running node
process per node type): 0, negative, huge, NaN, inf, wrong types, unknown names. The property:
refused with a reason (at start: the exception ``run_node`` turns into one line and exit 2), or
accepted with a value its setting accepts — and the node never dies."""

from __future__ import annotations

import math
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterNotDeclaredException,
)

from clid_ros import settings as cs
from clid_ros.core.errors import ClidError

from .rosutil import Probe, call_until_answered, isolate_ros, rclpy_context
from .test_nodes import start_node, stop

pytestmark = pytest.mark.ros

NODES = {"estimator": cs.EstimatorSettings, "controller": cs.ControllerSettings,
         "excitation": cs.ExcitationSettings}  # fmt: skip
#: not fuzzed at start: a worker process per example, SCHED_FIFO
SKIP_AT_START = {"validate_in_background", "realtime_priority"}

NASTY_FLOATS = st.sampled_from([0.0, -0.0, -1.0, 1e308, -1e308, math.nan, math.inf, -math.inf,
                                1e-300, 5e-324, 1e-12, 0.5, 1.0, 2.0])  # fmt: skip
FLOATS = NASTY_FLOATS | st.floats()
INTS = st.sampled_from([0, -1, -(2**63), 2**63 - 1, 1, 10, 2**31]) | st.integers(
    -(2**63), 2**63 - 1
)
VALUES = st.one_of(FLOATS, INTS, st.booleans(), st.text(max_size=8), st.lists(FLOATS, max_size=4),
                   st.lists(st.text(max_size=4), max_size=3))  # fmt: skip


def param_names(cls: type) -> list[str]:
    return [s.name for _, s in cs.specs(cls)]


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def value_msg(v: Any) -> ParameterValue:
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    if isinstance(v, str):
        return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    if all(isinstance(x, str) for x in v) and v:
        return ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=v)
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=v)


# -- at start -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def context() -> Iterator[Any]:
    """One context for the whole module (hypothesis runs its many examples in it)."""
    with rclpy_context() as ctx:
        yield ctx


@pytest.mark.property
@settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(node=st.sampled_from(sorted(NODES)), data=st.data())
def test_start_values_refused_with_a_reason_or_accepted_in_range(
    context: Any, node: str, data: Any
) -> None:
    import importlib

    from rclpy.parameter import Parameter

    cls = NODES[node]
    names = [n for n in param_names(cls) if n not in SKIP_AT_START]
    name = data.draw(st.sampled_from(names), label="name")
    value = data.draw(VALUES, label="value")
    if isinstance(value, list) and not value:
        value = [0.0]  # rclpy cannot infer the type of []
    mod = importlib.import_module(f"clid_ros.nodes.{node}")
    extra = [Parameter("scenario", value="simubf")] if name != "scenario" else []
    try:
        n = getattr(mod, node.capitalize() + "Node")(
            context=context, parameter_overrides=[Parameter(name, value=value), *extra]
        )
    except (ClidError, ParameterNotDeclaredException, InvalidParameterValueException,
            InvalidParameterTypeException) as exc:  # fmt: skip
        assert str(exc).strip(), "refused without a reason"
        return
    try:
        got = n.get_parameter(name).value
        _, spec = cs.spec_of(cls, name)
        assert spec.check(got) is None, (name, got)
    finally:
        n.destroy_node()


# -- at runtime ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """One process per node type, and a probe to call them."""
    d: Path = tmp_path_factory.mktemp("params")
    procs: dict[str, subprocess.Popen[bytes]] = {}
    pr = Probe("param_fuzzer")
    try:
        for node in NODES:
            procs[node] = start_node(node, "scenario:=simubf", log=d / f"{node}.log")
        clients = {}
        for node in NODES:
            cli = pr.node.create_client(SetParameters, f"/{node}/set_parameters")
            assert cli.wait_for_service(timeout_sec=60), node
            clients[node] = cli
        yield {"procs": procs, "probe": pr, "clients": clients, "dir": d}
    finally:
        codes = {node: stop(p) for node, p in procs.items()}
        pr.close()
    for node, code in codes.items():
        text = (d / f"{node}.log").read_text()
        assert code == 0 and "Traceback" not in text, text


@pytest.mark.property
@settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(node=st.sampled_from(sorted(NODES)), data=st.data())
def test_runtime_values_refused_with_a_reason_or_accepted_in_range(
    running: dict[str, Any], node: str, data: Any
) -> None:
    cls = NODES[node]
    names = [*param_names(cls), "realtime_priority", "no_such_parameter"]
    runtime = [s.name for _, s in cs.specs(cls) if s.runtime]
    name = data.draw(st.sampled_from(runtime) | st.sampled_from(names), label="name")
    value = data.draw(VALUES, label="value")
    req = SetParameters.Request()
    req.parameters = [ParameterMsg(name=name, value=value_msg(value))]
    res = call_until_answered(running["clients"][node], req, 30, f"{node}/set_parameters")
    res = res.results[0]
    assert running["procs"][node].poll() is None, f"{node} died on {name} = {value!r}"
    if res.successful:
        _, spec = cs.spec_of(cls, name)
        assert spec.runtime, f"read-only {name} changed"
        assert spec.check(value) is None, (name, value)
    else:
        assert res.reason.strip(), f"{name} = {value!r} refused without a reason"
