"""The example robot of issue 12 (clid_ros.examples): its true models against independent closed
forms, its PID against control_toolbox's RST (core/pidforms), and the loops over real DDS between
real processes (example_joints + example_pid, example_base + example_pid interface twist)."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from numpy.testing import assert_allclose
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import QoSProfile
from scipy.signal import cont2discrete
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from clid_ros.core.controllers import RSTController
from clid_ros.core.pidforms import pid_rst
from clid_ros.examples.models import BaseModel, JointModel
from clid_ros.examples.pid import Pid
from clid_ros.nodes import common as c

from .rosutil import Probe, isolate_ros, probe
from .test_nodes import start_node, stop

#: the nodes' profile (reliable, volatile) with a deep reader history: the probe's Python
#: executor may fall a few tens of messages behind on a loaded machine, and a depth of 10 then
#: lost a state (1 run in 6)
QOS = QoSProfile(depth=1000)


# -- the true models (no ROS) -------------------------------------------------------------------


def zoh(A: list[list[float]], B: list[float], T: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation by the matrix exponential (scipy, independent of models.py)."""
    Ad, Bd, *_ = cont2discrete((np.array(A), np.array([B]).T, np.eye(2), np.zeros((2, 1))), T)
    return Ad, Bd[:, 0]


@pytest.mark.parametrize(("J", "b", "T"), [(0.5, 1.0, 0.01), (0.2, 0.5, 0.01), (3.0, 0.1, 0.05)])
def test_joint_step_is_the_exact_zoh_solution(J: float, b: float, T: float) -> None:
    """[p, v] stepped by JointModel = the matrix-exponential ZOH of J dv/dt = −b v + τ."""
    Ad, Bd = zoh([[0.0, 1.0], [0.0, -b / J]], [0.0, 1.0 / J], T)
    model = JointModel([J], [b], T)
    assert_allclose(model.a[0], math.exp(-b * T / J), rtol=1e-13)
    assert_allclose(model.b0[0], (1.0 - math.exp(-b * T / J)) / b, rtol=1e-13)
    rng = np.random.default_rng(3)
    x = np.zeros(2)
    for tau in rng.standard_normal(300):
        model.step(np.array([tau]))
        x = Ad @ x + Bd * tau
        assert_allclose([model.p[0], model.v[0]], x, rtol=1e-9, atol=1e-12)


def test_joint_defaults_are_the_documented_numbers() -> None:
    """The a, b0 the README and the docstrings quote for the defaults at 100 Hz."""
    m = JointModel([0.5, 0.2], [1.0, 0.5], 0.01)
    assert_allclose(m.a, [0.9801986733067553, 0.9753099120283326], rtol=1e-13)
    assert_allclose(m.b0, [0.019801326693244747, 0.04938017594333477], rtol=1e-13)
    base = BaseModel(0.3, 0.2, 1.0, 0.9, 0.02)
    assert_allclose(base.a, [0.9355069850316178, 0.9048374180359595], rtol=1e-13)
    assert_allclose(base.b0, [0.06449301496838222, 0.08564632376763644], rtol=1e-13)


def test_base_step_is_the_exact_zoh_solution() -> None:
    """[yaw, ω] and v of BaseModel = the ZOH of τ dω/dt = −ω + K cmd, d yaw/dt = ω."""
    T, tau_v, tau_w, k_v, k_w = 0.02, 0.3, 0.2, 1.0, 0.9
    Aw, Bw = zoh([[0.0, 1.0], [0.0, -1.0 / tau_w]], [0.0, k_w / tau_w], T)
    Av, Bv = zoh([[0.0, 1.0], [0.0, -1.0 / tau_v]], [0.0, k_v / tau_v], T)
    model = BaseModel(tau_v, tau_w, k_v, k_w, T)
    rng = np.random.default_rng(4)
    xw, xv = np.zeros(2), np.zeros(2)
    for cmd in 0.3 * rng.standard_normal((200, 2)):
        model.step(cmd)
        xw, xv = Aw @ xw + Bw * cmd[1], Av @ xv + Bv * cmd[0]
        assert_allclose(model.twist, [xv[1], xw[1]], rtol=1e-9, atol=1e-12)
        assert_allclose(math.remainder(model.yaw - xw[0], math.tau), 0.0, atol=1e-9)
    # straight ahead (no turn): x is exactly the distance ∫v dt
    straight = BaseModel(tau_v, tau_w, k_v, k_w, T)
    xv = np.zeros(2)
    for v_cmd in rng.standard_normal(50):
        straight.step(np.array([v_cmd, 0.0]))
        xv = Av @ xv + Bv * v_cmd
    assert_allclose([straight.x, straight.y], [xv[0], 0.0], rtol=1e-9, atol=1e-12)


# -- the PID against control_toolbox's RST (the independent check) ------------------------------


def toolbox_u(gains: tuple[float, float, float], dt: float, r: Any, y: Any) -> np.ndarray:
    """S u = T r − R y from zero initial conditions, the RST of pidforms' control_toolbox form."""
    kp, ki, kd = gains
    return RSTController(
        pid_rst("control_toolbox", kp=kp, ki=ki, kd=kd, sample_time=dt), allow_unstable=True
    ).run(np.asarray(y, dtype=float), np.asarray(r, dtype=float))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_pid_is_control_toolbox_difference_equation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    kp, ki, kd = rng.uniform(0.1, 5.0), rng.uniform(0.0, 10.0), rng.uniform(0.0, 0.1)
    dt = [0.01, 0.02, 0.001, 0.005][seed]
    r, y = rng.standard_normal(500), rng.standard_normal(500)
    pid = Pid(kp, ki, kd)
    u = np.array([pid.compute(rk - yk, dt) for rk, yk in zip(r, y, strict=True)])
    ref = toolbox_u((kp, ki, kd), dt, r, y)
    scale = max(1.0, float(np.max(np.abs(ref))))
    assert float(np.max(np.abs(u - ref))) <= 1e-12 * scale


@pytest.mark.parametrize(
    ("dof", "model", "index", "dt", "roots"),
    [
        ("shoulder", JointModel([0.5], [1.0], 0.01), 0, 0.01, [0.97993258, 0.92106078]),
        ("elbow", JointModel([0.2], [0.5], 0.01), 0, 0.01, [0.97489436, 0.90165520]),
        ("linear_x", BaseModel(0.3, 0.2, 1.0, 0.9, 0.02), 0, 0.02, [0.94350192, 0.86301904]),
        ("angular_z", BaseModel(0.3, 0.2, 1.0, 0.9, 0.02), 1, 0.02, [0.89167886, 0.84186591]),
    ],
)
def test_default_gains_closed_loop_roots(dof: str, model: Any, index: int, dt: float,
                                         roots: list[float]) -> None:  # fmt: skip
    """The roots example_pid's docstring and the README state for its default gains: A S + B R
    of the exact model and control_toolbox's RST (pidforms), all inside the unit circle."""
    from clid_ros.examples.pid_controller import DEFAULT_GAINS

    kp, ki, kd = DEFAULT_GAINS[dof]
    rst = pid_rst("control_toolbox", kp=kp, ki=ki, kd=kd, sample_time=dt)
    a, b0 = float(model.a[index]), float(model.b0[index])
    AS, BR = np.convolve([1.0, -a], rst.S), np.convolve([0.0, b0], rst.R)  # in powers of q⁻¹
    n = max(AS.size, BR.size)
    char = np.trim_zeros(np.pad(AS, (0, n - AS.size)) + np.pad(BR, (0, n - BR.size)), "b")
    got = np.sort_complex(np.roots(char))[::-1]  # z^deg char(z⁻¹): the same coefficients
    assert_allclose(got, roots, atol=5e-9)


# -- over DDS -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ros_env() -> None:
    isolate_ros()


def set_param(pr: Probe, node: str, name: str, value: float) -> Any:
    req = SetParameters.Request()
    req.parameters = [ParameterMsg(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))]  # fmt: skip
    return pr.call(SetParameters, f"/{node}/set_parameters", req).results[0]


def log_tails(logs: list[Path]) -> str:
    return "\n".join(f"--- {p.name}:\n" + p.read_text(errors="replace")[-1500:] for p in logs)


def status_of(pr: Probe, topic: str) -> dict[str, Any]:
    got = pr.json_results(topic)
    return got[-1] if got else {}


def step_reference(pr: Probe, topic: str, value: list[float], answered: Callable[[], bool],
                   logs: list[Path]) -> None:  # fmt: skip
    """Publish the reference every 50 ms (a probe timer, for the rest of the recording: the same
    value, still one step) and wait until ``answered()`` (the PID used it): a reliable, volatile
    publisher's first message may precede the subscriber's matching of it."""
    pub = pr.publisher(Float64MultiArray, topic, QOS)
    pr.node.create_timer(0.05, lambda: pub.publish(Float64MultiArray(data=value)))
    wait(pr, answered, 15.0, f"an answer to the reference on {topic}", logs)


def wait(pr: Probe, cond: Callable[[], bool], timeout: float, what: str, logs: list[Path]) -> None:
    try:
        pr.wait_for(cond, timeout, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{log_tails(logs)}") from None


def nonzero(values: Any) -> bool:
    return any(v != 0.0 for v in values)


JOINT_GAINS = {"shoulder": (4.0, 8.0, 0.01), "elbow": (2.0, 5.0, 0.005)}
REF = [0.5, 0.3]


@pytest.mark.ros
def test_joint_loop_over_dds_obeys_model_and_pid(ros_env: None, tmp_path: Path) -> None:
    """example_joints + example_pid: a step on /pid_controller/reference. (a) the velocities
    converge to it; (b) every recorded sample obeys the true model with the effort field
    (noise 0) to 1e-9; (c) the PID's commands are control_toolbox's RST on the recorded states
    and the reference, to 1e-9, and the simulator applied the answer to state k at k+1 (or,
    late, held the previous effort)."""
    logs = [tmp_path / "joints.log", tmp_path / "pid.log"]
    gain_params = [f"gains.{j}.{g}:={v}" for j, gs in JOINT_GAINS.items()
                   for g, v in zip("pid", gs, strict=True)]  # fmt: skip
    with probe() as pr:
        pr.subscribe(JointState, "/joint_states", QOS)
        pr.subscribe(Float64MultiArray, "/effort_controller/commands", QOS)
        pr.subscribe(String, "/example_joints/status", c.LATCHED_QOS)
        procs = [start_node("example_joints", "noise:=0.0", log=logs[0]),
                 start_node("example_pid", *gain_params, log=logs[1])]  # fmt: skip
        try:
            cmds = lambda: pr.got("/effort_controller/commands")  # noqa: E731
            states = lambda: pr.got("/joint_states")  # noqa: E731
            wait(pr, lambda: len(cmds()) >= 20 and len(states()) >= 20, 20.0,
                 "the loop to run", logs)  # fmt: skip
            step_reference(pr, "/pid_controller/reference", REF,
                           lambda: any(nonzero(m.data) for m in cmds()), logs)  # fmt: skip
            n_step = len(states())
            wait(pr, lambda: len(states()) >= n_step + 200, 10.0, "2 s after the step", logs)
            wait(pr, lambda: status_of(pr, "/example_joints/status").get("commands", 0) > 0,
                 5.0, "the simulator's status", logs)  # fmt: skip
        finally:
            codes = [stop(p) for p in procs]
        st, cm = states(), [list(m.data) for m in cmds()]
    assert codes == [0, 0], log_tails(logs)
    stamps = np.array([c.stamp_to_ns(m.header.stamp) for m in st])
    gaps = np.flatnonzero(np.diff(stamps) != 10_000_000)
    assert gaps.size == 0, f"states lost or off the grid at {gaps}: {np.diff(stamps)[gaps]}"
    for m in st:
        assert list(m.name) == ["shoulder", "elbow"]
    v = np.array([m.velocity for m in st])
    p = np.array([m.position for m in st])
    eff = np.array([m.effort for m in st])
    model = JointModel([0.5, 0.2], [1.0, 0.5], 0.01)
    # (a) converged (noise 0: closed-loop roots ≤ 0.98, 2 s after the step: 1e-4 off when every
    # answer is on time; a run of late answers on a loaded machine disturbs it, seen 3e-3)
    assert_allclose(np.median(v[-50:], axis=0), REF, atol=1e-2,
                    err_msg="velocity did not converge to the reference")  # fmt: skip
    # (b) the true model, sample for sample, with the applied effort of the same message
    assert_allclose(v[1:], model.a * v[:-1] + model.b0 * eff[1:], rtol=0, atol=1e-9)
    assert_allclose(p[1:], p[:-1] + model.c_v * v[:-1] + model.c_tau * eff[1:], rtol=0,
                    atol=1e-9)  # fmt: skip
    # (c) the commands: control_toolbox's PID on the recorded states with r stepped at state s
    # (all zero before: e = 0, so the PID's state is zero whatever it saw before the recording)
    first_cmd = next(i for i, u in enumerate(cm) if nonzero(u))
    answers = np.array(cm[first_cmd:])
    j = next(i for i, e in enumerate(eff) if nonzero(e))  # the first state with effort ≠ 0
    matches, why = [], []
    for s in range(max(0, j - 10), j):
        r = np.where(np.arange(len(st))[:, None] >= s, REF, 0.0)
        u = np.column_stack([toolbox_u(JOINT_GAINS[name], 0.01, r[:, i], v[:, i])
                             for i, name in enumerate(["shoulder", "elbow"])])  # fmt: skip
        n = min(len(answers), len(st) - s)
        bad = np.flatnonzero(np.any(np.abs(u[s : s + n] - answers[:n]) > 1e-9, axis=1))
        if bad.size == 0:
            matches.append((s, u, n))
        else:
            why.append(f"s={s}: {bad.size} of {n} differ, first at answer {bad[0]}")
    assert len(matches) == 1, (f"commands match the PID for step states "
                               f"{[m[0] for m in matches]} (first effort at state {j}; "
                               f"{'; '.join(why)})\n{log_tails(logs)}")  # fmt: skip
    s, u, n = matches[0]
    assert n >= 150, f"only {n} answers compared"
    # the simulator applied at instant k+1 the latest answer it had: the answer to state k, or
    # (late) an older one — the previous effort held, or an answer that came after its instant
    # (before state j the effort is 0, held: the answers to s … j−2 came late)
    applied: list[int] = []  # the state each effort answered
    for k in range(j - 1, len(st) - 1):
        older = range(applied[-1] if applied else s, k + 1)
        hit = [i for i in older if np.all(np.abs(eff[k + 1] - u[i]) <= 1e-12)]
        assert hit, f"effort at state {k + 1} is no PID answer to states {older}"
        applied.append(hit[-1])
    on_time = np.array(applied) == np.arange(j - 1, len(st) - 1)
    # the nominal path is k → k+1 (a simulator one instant behind would score 0); not a timing
    # bound: late answers on a loaded machine come in runs of a few instants
    assert on_time.mean() >= 0.5, f"{(~on_time).sum()} of {on_time.size} answers late"


BASE_REF = [0.4, 0.8]


@pytest.mark.ros
def test_twist_loop_over_dds_converges(ros_env: None, tmp_path: Path) -> None:
    """example_base + example_pid interface twist: a step on /base_controller/reference; v and
    ω converge to it (noise 0); odometry stamped on the 50 Hz grid, frames odom/base_link; the
    bad Twist (NaN) is counted and ignored."""
    logs = [tmp_path / "base.log", tmp_path / "pid.log"]
    with probe() as pr:
        pr.subscribe(Odometry, "/odom", QOS)
        pr.subscribe(Twist, "/cmd_vel", QOS)
        pr.subscribe(String, "/example_base/status", c.LATCHED_QOS)
        procs = [start_node("example_base", "noise:=0.0", log=logs[0]),
                 start_node("example_pid", "interface:=twist", log=logs[1])]  # fmt: skip
        try:
            odom = lambda: pr.got("/odom")  # noqa: E731
            cmds = lambda: pr.got("/cmd_vel")  # noqa: E731
            wait(pr, lambda: len(cmds()) >= 10 and len(odom()) >= 10, 20.0, "the loop", logs)
            step_reference(pr, "/base_controller/reference", BASE_REF,
                           lambda: any(m.angular.z != 0.0 for m in cmds()), logs)  # fmt: skip
            n_step = len(odom())
            wait(pr, lambda: len(odom()) >= n_step + 100, 10.0, "2 s after the step", logs)
            bad = Twist()
            bad.angular.z = math.nan
            pub = pr.publisher(Twist, "/cmd_vel", QOS)
            wait(pr, lambda: pub.get_subscription_count() >= 1, 5.0, "the base's sub", logs)
            pub.publish(bad)
            wait(pr, lambda: status_of(pr, "/example_base/status").get("bad_commands") == 1,
                 5.0, "the bad Twist counted", logs)  # fmt: skip
            n_bad = len(odom())
            wait(pr, lambda: len(odom()) >= n_bad + 10, 5.0, "odometry after it", logs)
        finally:
            codes = [stop(p) for p in procs]
        od = odom()
    assert codes == [0, 0], log_tails(logs)
    stamps = np.array([c.stamp_to_ns(m.header.stamp) for m in od])
    assert np.all(np.diff(stamps) == 20_000_000)
    assert {(m.header.frame_id, m.child_frame_id) for m in od} == {("odom", "base_link")}
    last = np.median([[m.twist.twist.linear.x, m.twist.twist.angular.z] for m in od[-25:]], axis=0)
    assert_allclose(last, BASE_REF, atol=1e-2, err_msg="v, ω did not converge")
    assert all(math.isfinite(m.twist.twist.angular.z) for m in od)


@pytest.mark.ros
def test_bad_commands_and_references_are_counted_never_fatal(ros_env: None,
                                                             tmp_path: Path) -> None:  # fmt: skip
    """Wrong length and NaN commands (simulator) and references (PID); states without a dof,
    with a stamp not after the previous one, with a NaN (PID): counted on ~/status, ignored;
    the PID takes each dof's velocity by joint name; a valid command afterwards is applied;
    clean exit."""
    logs = [tmp_path / "joints.log", tmp_path / "pid.log"]
    with probe() as pr:
        pr.subscribe(JointState, "/joint_states", QOS)
        pr.subscribe(Float64MultiArray, "/other_commands", QOS)
        pr.subscribe(String, "/example_joints/status", c.LATCHED_QOS)
        pr.subscribe(String, "/example_pid/status", c.LATCHED_QOS)
        # the PID on its own topics here (no loop: the simulator gets only our commands)
        procs = [start_node("example_joints", log=logs[0]),
                 start_node("example_pid", "state_topic:=/other_states",
                            "command_topic:=/other_commands", log=logs[1])]  # fmt: skip
        pid_status = lambda: status_of(pr, "/example_pid/status")  # noqa: E731
        answers = lambda: [list(m.data) for m in pr.got("/other_commands")]  # noqa: E731
        try:
            cmd_pub = pr.publisher(Float64MultiArray, "/effort_controller/commands", QOS)
            ref_pub = pr.publisher(Float64MultiArray, "/pid_controller/reference", QOS)
            st_pub = pr.publisher(JointState, "/other_states", QOS)
            for pub in (cmd_pub, ref_pub, st_pub):
                wait(pr, lambda p=pub: p.get_subscription_count() >= 1, 20.0, "a node", logs)
            wait(pr, lambda: len(pr.got("/joint_states")) >= 5, 10.0, "states", logs)
            # the PID's answers go to a volatile topic: its publisher known to the probe first
            # (else the answers to the states below can go out before the probe has matched it)
            wait(pr, lambda: pr.node.count_publishers("/other_commands") >= 1, 20.0,
                 "the PID's command publisher", logs)  # fmt: skip
            for data in ([1.0], [math.nan, 0.0], [1.0, 2.0, 3.0]):
                cmd_pub.publish(Float64MultiArray(data=data))
                ref_pub.publish(Float64MultiArray(data=data))

            def state(sec: int, names: list[str], velocity: list[float]) -> JointState:
                m = JointState(name=names, velocity=velocity)
                m.header.stamp.sec = sec
                return m

            st_pub.publish(state(0, ["shoulder"], [0.0]))  # no elbow
            st_pub.publish(state(1, ["elbow", "shoulder"], [0.3, 0.1]))  # by name
            st_pub.publish(state(1, ["shoulder", "elbow"], [0.0, 0.0]))  # stamp not after
            st_pub.publish(state(2, ["shoulder", "elbow"], [math.nan, 0.0]))
            st_pub.publish(state(3, ["shoulder", "elbow"], [0.0, 0.0]))  # 2 s later: a gap
            wait(pr, lambda: status_of(pr, "/example_joints/status").get("bad_commands") == 3,
                 5.0, "3 bad commands counted", logs)  # fmt: skip
            wait(pr, lambda: pid_status().get("bad_references") == 3
                 and pid_status().get("bad_states") == 3 and pid_status().get("gaps") == 1,
                 5.0, "3 bad references, 3 bad states, 1 gap counted", logs)  # fmt: skip
            wait(pr, lambda: len(answers()) >= 2, 5.0, "the PID's answers", logs)
            # runtime gains: a finite one is taken at the next state (the integral kept), NaN
            # is refused with the reason
            nan_gain = set_param(pr, "example_pid", "gains.elbow.i", math.nan)
            assert not nan_gain.successful and "gains.elbow.i must be" in nan_gain.reason
            assert set_param(pr, "example_pid", "gains.shoulder.p", 10.0).successful
            st_pub.publish(state(4, ["shoulder", "elbow"], [0.1, 0.0]))
            wait(pr, lambda: len(answers()) >= 3, 5.0, "the answer with the new gain", logs)
            cmd_pub.publish(Float64MultiArray(data=[0.25, -0.5]))
            wait(pr, lambda: any(list(m.effort) == [0.25, -0.5]
                                 for m in pr.got("/joint_states")),
                 5.0, "the valid command applied", logs)  # fmt: skip
        finally:
            codes = [stop(p) for p in procs]
    assert codes == [0, 0], log_tails(logs)
    assert "bad effort command (1 values, expected 2)" in logs[0].read_text()
    assert pid_status()["reference"] == [0.0, 0.0]
    # r = 0, default gains shoulder (4, 8, 0), elbow (2, 5, 0); the first state: dt = 1/rate:
    # u = −kp v; the next valid one: u = I = ki·0.01·(−v) of the first (its dt enters I later)
    # then kp = 10: u = 10·(−0.1) + I (I unchanged by the zero error of the previous state)
    i_prev = [-8 * 0.01 * 0.1, -5 * 0.01 * 0.3]
    assert_allclose(answers(), [[-0.4, -0.6], i_prev, [-1.0 + i_prev[0], i_prev[1]]],
                    rtol=1e-15)  # fmt: skip


@pytest.mark.parametrize(
    ("name", "param", "says"),
    [
        ("example_joints", "inertia:=[0.5]", "inertia and damping must have one value per joint"),
        ("example_pid", "interface:=wheel", "interface must be one of joint, twist"),
        ("example_base", "tau_linear:=-1.0", "tau_linear, tau_angular must be finite and > 0"),
    ],
)
def test_bad_parameter_one_line_exit_2(name: str, param: str, says: str, tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "clid_ros.nodes.run", name, "--ros-args", "-p", param],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    fatal = [line for line in out.stderr.splitlines() if "[FATAL]" in line]
    assert len(fatal) == 1 and says in fatal[0], out.stderr
    assert "Traceback" not in out.stderr


def test_run_names_the_examples() -> None:
    from clid_ros.nodes import run

    assert run.EXAMPLES == ("example_joints", "example_pid", "example_base")
    out = subprocess.run([sys.executable, "-m", "clid_ros.nodes.run", "nope"],
                         capture_output=True, text=True, timeout=30)  # fmt: skip
    assert out.returncode == 2 and "example_joints" in out.stderr
