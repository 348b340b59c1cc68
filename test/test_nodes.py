"""The node suite over real DDS between real processes (no mocks of ROS).

Each test module runs in its own ROS_DOMAIN_ID with loopback-only discovery (test/rosutil.py).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from numpy.testing import assert_allclose
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from clid_ros import wire
from clid_ros.cli import build_parser
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import Estimator, EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.launcher import Launcher, LaunchPlan, make_plan
from clid_ros.nodes import common as c

from .rosutil import isolate_ros, probe, run_params_file_until_result, stop

pytestmark = pytest.mark.ros

SIMUBF = {"R": [0.8659, -1.2763, 0.5204], "S": [1.0, -0.6283, -0.3717], "T": [0.11]}


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def launch_args(*argv: str) -> Any:
    parser, _ = build_parser()
    return parser.parse_args(["launch", *argv])


def run_until_results(
    plan: LaunchPlan, result_topics: list[str], log_dir: Path, timeout: float = 90.0,
    extra_subs: list[tuple[Any, str, Any]] | None = None,
    until: Any = None,
) -> tuple[dict[str, dict[str, Any]], Any]:  # fmt: skip
    """Run the plan until every result topic has a message (and ``until(probe)`` holds: the
    results and another topic's stream are not ordered with each other)."""
    with probe() as pr:
        for t in result_topics:
            pr.subscribe(String, t, c.LATCHED_QOS)
        for sub in extra_subs or []:
            pr.subscribe(*sub)
        launcher = Launcher(plan, log_dir=log_dir)
        try:
            launcher.start()

            def done() -> bool:
                bad = launcher.failed_child()
                if bad is not None:
                    raise AssertionError(f"{bad.name} failed:\n{bad.tail(40)}")
                return all(pr.got(t) for t in result_topics) and (until is None or until(pr))

            pr.wait_for(done, timeout, f"results on {result_topics}")
            results = {t: pr.json_results(t)[-1] for t in result_topics}
            extra = {sub[1]: pr.got(sub[1]) for sub in extra_subs or []}
        finally:
            launcher.stop()
        for ch in launcher.children:
            assert ch.proc.returncode is not None, f"{ch.name} still running"
        return results, extra


def offline_theta(
    scenario: str, injection: str, seed: int, algorithm: str, samples: int | None = None
) -> np.ndarray:
    setup = build(scenario, injection=injection, seed=seed, samples=samples)
    data = simulate(setup)
    m = setup.model
    cfg = EstimatorConfig(algorithm, m["na"], m["nb"], m["d"], nc=m["nc"])
    est, _ = identify(cfg, setup.predictor_controller, data.y, data.excitation(), data.u)
    return est.theta


@pytest.mark.parametrize(
    ("scenario", "injection", "algorithm"),
    [("simubf", "setpoint", "afcloe"), ("simubf", "actuator", "xcloe"),
     ("fopdt_mpc", "setpoint", "cloe"), ("fopdt_mpc", "actuator", "fcloe")],
)  # fmt: skip
def test_live_equals_offline(tmp_path: Path, scenario: str, injection: str, algorithm: str) -> None:
    """Lock-step live estimates equal `clid simulate` + `clid identify` to 1e-12, once per
    scenario and injection point (the node and clid identify run the same OnlineIdentifier:
    every algorithm and every bad-input path are pinned in test_online.py)."""
    plan = make_plan(launch_args("--scenario", scenario, "--injection", injection, "--seed", "5",
                                 "--algorithm", algorithm))  # fmt: skip
    results, _ = run_until_results(plan, [c.TOPIC_RESULT], tmp_path)
    res = results[c.TOPIC_RESULT]
    ref = offline_theta(scenario, injection, 5, algorithm)
    assert res["samples"] == build(scenario, injection=injection).samples
    assert res["injection"] == injection
    assert_allclose(res["theta"], ref, rtol=0, atol=1e-12, err_msg=f"live != offline: {algorithm}")
    assert res["alignment"]["gap_samples"] == 0 and res["alignment"]["lost"] == 0


def test_live_estimate_stream_and_diagnostics(tmp_path: Path) -> None:
    """An independent subscriber sees the estimate stream and the diagnostics of a live run."""
    n = 4096
    plan = make_plan(launch_args("--scenario", "simubf", "--samples", str(n)))
    # the estimator waits for this probe on each of its outputs before the loop starts (as for
    # a recorder): it then gets every estimate (matched a moment late it got 1870 of 4096, on
    # a loaded machine)
    plan.nodes["estimator"]["wait_for_subscribers"] = 1
    subs = [(JointState, c.TOPIC_MODEL, c.OUTPUT_QOS),
            (Float64MultiArray, c.TOPIC_THETA, c.OUTPUT_QOS),
            (JointState, c.TOPIC_PREDICTION, c.OUTPUT_QOS),
            (JointState, c.TOPIC_VALIDATION, c.OUTPUT_QOS),
            (DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)]  # fmt: skip

    def last_estimate(pr: Any) -> bool:  # the result and the stream are not ordered
        got = pr.got(c.TOPIC_MODEL)
        return bool(got) and got[-1].header.stamp.sec == n - 1

    results, extra = run_until_results(plan, [c.TOPIC_RESULT], tmp_path, extra_subs=subs,
                                       until=last_estimate)  # fmt: skip
    model = extra[c.TOPIC_MODEL]
    assert list(model[-1].name) == ["a1", "a2", "b1", "b2"]
    stamps = [c.stamp_to_ns(m.header.stamp) // 1_000_000_000 for m in model]
    assert stamps == list(range(n)), "estimates missing"
    assert_allclose(model[-1].position, results[c.TOPIC_RESULT]["theta"], rtol=0, atol=1e-12)
    assert all(np.isfinite(model[-1].velocity)) and min(model[-1].velocity) > 0
    statuses = [s for arr in extra[c.TOPIC_DIAGNOSTICS] for s in arr.status
                if s.name == "clid_ros: estimator"]  # fmt: skip
    assert statuses, "no estimator diagnostics received"
    keys = {kv.key for kv in statuses[-1].values}
    assert {"samples", "updates", "skipped_nonfinite_y", "alignment_gap_samples"} <= keys


def _node_processes() -> set[int]:
    """PIDs of running clid_ros node processes of this interpreter (scan of /proc: other test
    runs on the machine, with their own venvs, do not count)."""
    me = sys.executable.encode()
    pids = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if b"clid_ros.nodes" in cmd and cmd.startswith(me):
            pids.add(int(d.name))
    return pids


def test_clid_launch_json_and_clean_exit(tmp_path: Path) -> None:
    before = _node_processes()
    proc = subprocess.run(
        [sys.executable, "-m", "clid_ros.cli", "launch", "--scenario", "simubf", "--seed", "7",
         "--samples", "400", "--algorithm", "cloe", "--json", "--log-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    for key in ("algorithm", "na", "nb", "d", "A", "B", "samples", "validation"):
        assert key in res
    assert res["samples"] == 400
    assert "Traceback" not in proc.stderr
    time.sleep(0.5)
    assert _node_processes() - before == set(), "orphan node processes after clid launch"
    for log in tmp_path.glob("*.log"):
        assert "Traceback" not in log.read_text(), log.name


def test_clid_launch_ctrl_c_stops_everything(tmp_path: Path) -> None:
    before = _node_processes()
    proc = subprocess.Popen(
        [sys.executable, "-m", "clid_ros.cli", "launch", "--scenario", "fopdt_mpc", "--realtime",
         "--samples", "100000", "--log-dir", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(_node_processes() - before) < 4:
        time.sleep(0.2)
    time.sleep(2.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    time.sleep(0.5)
    assert _node_processes() - before == set(), "orphan node processes after Ctrl-C"
    for log in tmp_path.glob("*.log"):
        assert "Traceback" not in log.read_text(), log.name


# -- the estimator alone, fed by the test --------------------------------------------------------


def start_node(module: str, *params: str, log: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "clid_ros.nodes.run", module, "--ros-args"]
    for p in params:
        cmd += ["-p", p]
    fh = open(log, "wb")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)


def diag_values(arrs: list[DiagnosticArray]) -> tuple[int, str, dict[str, str]]:
    st = [s for a in arrs for s in a.status if s.name == "clid_ros: estimator"][-1]
    return st.level[0], st.message, {kv.key: kv.value for kv in st.values}


def test_estimator_bad_samples_are_detected_and_never_corrupt(tmp_path: Path) -> None:
    """NaN, a gap, a duplicate and an out-of-order stamp: counted, logged, estimate exact."""
    log = tmp_path / "estimator.log"
    proc = start_node(
        "estimator", "controller_source:=parameters", f"rst.R:={SIMUBF['R']}",
        f"rst.S:={SIMUBF['S']}", f"rst.T:={SIMUBF['T']}", "sample_time:=1.0",
        "algorithm:=cloe", "na:=2", "nb:=2", "d:=0", "validate_every:=0",
        "diagnostics_period:=0.2", log=log,
    )  # fmt: skip
    data = simulate(build("simubf", seed=9, samples=60))
    try:
        with probe() as pr:
            pub_y = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
            pub_u = pr.publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
            pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
            pr.subscribe(JointState, c.TOPIC_MODEL, c.OUTPUT_QOS)
            pr.wait_for(lambda: pub_y.get_subscription_count() >= 1
                        and pub_u.get_subscription_count() >= 1, 30, "the estimator")  # fmt: skip
            feed_y = data.y.copy()
            feed_y[5] = math.nan

            def model_stamps() -> set[int]:
                return {m.header.stamp.sec for m in pr.got(c.TOPIC_MODEL)}

            for k in range(60):
                if k in (20, 21):  # a gap of two samples
                    continue
                ns = k * 1_000_000_000
                pub_y.publish(c.sample_msg(ns, ["y"], [feed_y[k]]))
                if k == 30:  # duplicate measurement with a different value
                    pub_y.publish(c.sample_msg(ns, ["y"], [123.0]))
                vals = [data.u[k], data.u[k], data.r[k], data.r[k]]
                pub_u.publish(c.sample_msg(ns, ["u", "u_c", "r", "x"], vals))
                if k == 40:
                    # a stale sample from the past, once sample 40 has been estimated (before
                    # that, y(8) could still be pending and this would be a duplicate of it)
                    pr.wait_for(lambda: 40 in model_stamps(), 30, "the estimate of sample 40")
                    pub_y.publish(c.sample_msg(8 * 1_000_000_000, ["y"], [0.0]))

            def final_diagnostics() -> bool:
                arrs = pr.got(c.TOPIC_DIAGNOSTICS)
                return bool(arrs) and diag_values(arrs)[2].get("samples") == "60"

            pr.wait_for(lambda: len(pr.got(c.TOPIC_MODEL)) >= 58, 30, "58 estimates")
            pr.wait_for(final_diagnostics, 30, "diagnostics after the 60th sample")
            level, message, vals = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
            theta_live = np.array(pr.got(c.TOPIC_MODEL)[-1].position)
    finally:
        assert stop(proc) == 0
    # independent offline feed: the same sequence with the gap as missing samples
    est = Estimator(EstimatorConfig("cloe", 2, 2, 0), build("simubf").predictor_controller)
    for k in range(60):
        if k in (20, 21):
            est.update(math.nan, math.nan, math.nan)
        else:
            est.update(feed_y[k], data.r[k], data.u[k])
    assert_allclose(theta_live, est.theta, rtol=0, atol=1e-12)
    assert level == 1, message  # WARN
    assert int(vals["alignment_duplicates"]) == 1
    assert int(vals["alignment_out_of_order"]) == 1
    assert int(vals["alignment_gap_samples"]) == 2
    assert int(vals["skipped_nonfinite_y"]) == 3  # the NaN and the two missing samples
    assert int(vals["held_nonfinite_r"]) == 2
    text = log.read_text()
    assert "gap of 2 sample(s)" in text
    assert "duplicates sample on y" in text
    assert "out of order sample on y" in text
    assert "non-finite sample at stamp 5000000000" in text
    assert "Traceback" not in text


def _set_param(pr: Any, node: str, name: str, value: float) -> Any:
    req = SetParameters.Request()
    req.parameters = [ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))]  # fmt: skip
    return pr.call(SetParameters, f"/{node}/set_parameters", req).results[0]


def test_estimator_parameters_validated_at_start_and_runtime(tmp_path: Path) -> None:
    for bad, word in (("lam1:=1.5", "lam1"), ("algorithm:=foo", "algorithm"),
                      ("na:=-5", "na")):  # fmt: skip
        log = tmp_path / "bad.log"
        proc = start_node("estimator", bad, "scenario:=simubf", log=log)
        code = proc.wait(timeout=60)
        text = log.read_text()
        assert code == 2, text
        assert word in text and "Traceback" not in text
    log = tmp_path / "ok.log"
    proc = start_node("estimator", "scenario:=simubf", log=log)
    try:
        with probe() as pr:
            res = _set_param(pr, "estimator", "lam1", 1.5)
            assert not res.successful and "lam1" in res.reason
            res = _set_param(pr, "estimator", "lam0", -0.1)
            assert not res.successful
            res = _set_param(pr, "estimator", "lam0", 0.0)  # 0: the algorithm's default
            assert res.successful, res.reason
            res = _set_param(pr, "estimator", "lam1", 0.98)
            assert res.successful, res.reason
            res = _set_param(pr, "estimator", "fin", 10.0)  # read-only
            assert not res.successful
            resp = pr.call(Trigger, "/estimator/reset", Trigger.Request())
            assert not resp.success and "controller description" in resp.message
    finally:
        assert stop(proc) == 0


def test_estimator_controller_description_missing_or_inconsistent(tmp_path: Path) -> None:
    log = tmp_path / "est.log"
    proc = start_node("estimator", "scenario:=simubf", "injection:=setpoint",
                      "diagnostics_period:=0.2", log=log)  # fmt: skip
    try:
        with probe() as pr:
            pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
            pr.wait_for(lambda: bool(pr.got(c.TOPIC_DIAGNOSTICS)), 30, "diagnostics")
            level, message, _ = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
            assert level == 1 and "waiting for the controller description" in message
            pub = pr.publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
            desc = {"type": "rst", "rst": SIMUBF, "linear": True, "injection": "actuator",
                    "sample_time": 1.0}  # fmt: skip
            pub.publish(c.json_msg(desc))

            def errored() -> bool:
                lv, msg, _ = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
                return lv == 2 and "inconsistent" in msg

            pr.wait_for(errored, 20, "an ERROR diagnostic about the inconsistent controller")
    finally:
        assert stop(proc) == 0
    assert "inconsistent settings" in log.read_text()


def test_excitation_switch_and_amplitude_at_runtime(tmp_path: Path) -> None:
    log = tmp_path / "exc.log"
    proc = start_node("excitation", "scenario:=fopdt_mpc", "mode:=realtime",
                      "realtime_anchor:=own", log=log)  # fmt: skip
    try:
        with probe() as pr:
            pr.subscribe(JointState, c.TOPIC_X, c.LOOP_QOS)
            pr.wait_for(lambda: len(pr.got(c.TOPIC_X)) >= 3, 30, "excitation samples")
            assert {abs(m.position[0]) for m in pr.got(c.TOPIC_X)} == {1.5}
            resp = pr.call(SetBool, "/excitation/enable", SetBool.Request(data=False))
            assert resp.success
            n = len(pr.got(c.TOPIC_X))
            pr.wait_for(lambda: len(pr.got(c.TOPIC_X)) >= n + 3, 10, "samples while off")
            assert all(m.position[0] == 0.0 for m in pr.got(c.TOPIC_X)[n:])
            assert _set_param(pr, "excitation", "amplitude", -1.0).successful is False
            assert _set_param(pr, "excitation", "amplitude", 0.25).successful
            pr.call(SetBool, "/excitation/enable", SetBool.Request(data=True))
            n = len(pr.got(c.TOPIC_X))
            pr.wait_for(lambda: len(pr.got(c.TOPIC_X)) >= n + 3, 10, "samples after on")
            assert {abs(m.position[0]) for m in pr.got(c.TOPIC_X)[n + 1 :]} == {0.25}
    finally:
        assert stop(proc) == 0


def test_node_rejects_bad_scenario_parameter(tmp_path: Path) -> None:
    for module in ("plant", "controller", "excitation"):
        log = tmp_path / f"{module}.log"
        proc = start_node(module, "scenario:=nope", log=log)
        assert proc.wait(timeout=60) == 2
        text = log.read_text()
        assert "scenario must be one of" in text and "Traceback" not in text
    log = tmp_path / "ctrl.log"
    proc = start_node("controller", "scenario:=fopdt_mpc", "dmc.m:=80", log=log)
    assert proc.wait(timeout=60) == 2
    assert "Traceback" not in log.read_text()


def test_realtime_loop_runs_on_timers(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "clid_ros.cli", "launch", "--scenario", "fopdt_mpc", "--realtime",
         "--samples", "40", "--json", "--quiet", "--log-dir", str(tmp_path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert res["samples"] == 40
    assert res["alignment"]["lost"] == 0 and res["alignment"]["duplicates"] == 0
    # 40 samples at T = 0.1 s take about 4 s of wall time
    assert res["wall_time_s"] > 3.0
    # the excitation on the plant's grid: with every answer in time (10 Hz) the loop is the
    # offline simulation sample for sample, so the estimate is the offline one
    ref = offline_theta("fopdt_mpc", "setpoint", 0, res["algorithm"], samples=40)
    assert_allclose(res["theta"], ref, rtol=0, atol=1e-12)
    lat = res["latency"]  # stamp -> estimate published, and its first part: stamp -> arrival
    assert lat["n"] == 40 and 1 <= lat["max_at"] <= 40
    assert 0 < lat["arrival_p50_us"] <= lat["p50_us"] <= lat["p99_us"] <= lat["max_us"]
    # (no bound on the figures: a loaded machine makes them anything; benchmarks/ measures them)


def test_realtime_plan_waits_for_discovery_and_passes_the_priority() -> None:
    plan = make_plan(launch_args("--scenario", "fopdt_mpc", "--realtime", "--rt-priority", "7"))
    assert plan.nodes["plant"]["realtime_start_delay"] == 1.0
    for name in ("plant", "controller", "excitation", "estimator"):
        assert plan.nodes[name]["realtime_priority"] == 7
    plan = make_plan(launch_args("--scenario", "fopdt_mpc"))
    assert "realtime_start_delay" not in plan.nodes["plant"]
    assert all("realtime_priority" not in p for p in plan.nodes.values())


# -- settings declared once: the nodes' parameters and a ros2-run start from the YAML files ------


def _node(name: str, ctx: Any, **overrides: Any) -> Any:
    import importlib

    from rclpy.parameter import Parameter

    mod = importlib.import_module(f"clid_ros.nodes.{name}")
    cls = getattr(mod, name.capitalize() + "Node")
    params = [Parameter(k, value=v) for k, v in overrides.items()]
    return cls(context=ctx, parameter_overrides=params)


def test_declared_parameters_and_subscriptions_are_the_settings(tmp_path: Path) -> None:
    """Each node declares exactly its settings class's parameters, with the descriptor of each
    (type, read-only, range), and subscribes the topics settings.subscribed_topics says (what
    the generated wait_for_subscribers counts)."""
    import rclpy
    from rcl_interfaces.msg import ParameterType as PType

    from clid_ros import settings as st

    types = {"bool": PType.PARAMETER_BOOL, "int": PType.PARAMETER_INTEGER,
             "float": PType.PARAMETER_DOUBLE, "str": PType.PARAMETER_STRING,
             "float[]": PType.PARAMETER_DOUBLE_ARRAY,
             "str[]": PType.PARAMETER_STRING_ARRAY}  # fmt: skip
    overrides = {"recorder": {"path": str(tmp_path / "r.mcap")},
                 "player": {"path": str(Path(__file__).parent.parent / "bags" / "simubf.mcap")},
                 "estimator": {"scenario": "simubf"}}  # fmt: skip
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        for name, cls in st.NODE_SETTINGS.items():
            node = _node(name, ctx, **overrides.get(name, {}))
            try:
                # rclpy's own: use_sim_time, start_type_description_service
                declared = set(node._parameters) - {"use_sim_time",
                                                    "start_type_description_service"}  # fmt: skip
                assert declared == {s.name for _, s in st.specs(cls)}, name
                for _, s in st.specs(cls):
                    d = node.describe_parameter(s.name)
                    assert (d.type, d.read_only) == (types[s.type], not s.runtime), s.name
                    rng = d.floating_point_range or d.integer_range
                    got = (rng[0].from_value, rng[0].to_value) if rng else None
                    assert got == (s.ros_range if s.type in ("int", "float") else None), s.name
                subs = {sub.topic_name for sub in node.subscriptions}
                assert subs == st.subscribed_topics(name, node.settings), name
            finally:
                node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("scenario", ["simubf", "fopdt_mpc", "itcli5"])
def test_params_file_alone_runs_every_scenario(tmp_path: Path, scenario: str) -> None:
    """As a ros2 run user starts them: each node with only --params-file config/<s>.yaml."""
    config = Path(__file__).resolve().parent.parent / "config" / f"{scenario}.yaml"
    with probe() as pr:
        res, procs = run_params_file_until_result(
            pr, tmp_path, ("plant", "controller", "excitation", "estimator"), config,
            f"the estimator's result of {scenario}", exit_ok=True,
            status_topics=[wire.status_topic(n) for n in ("plant", "estimator")],
        )  # fmt: skip
    setup = build(scenario)
    assert res["samples"] == setup.samples
    ref = offline_theta(scenario, setup.injection, 0, "afcloe")
    assert_allclose(res["theta"], ref, rtol=0, atol=1e-12, err_msg=scenario)
    for node in procs:
        assert "Traceback" not in (tmp_path / f"{node}.log").read_text(), node
