"""The estimator reading the user's own topics (issue 12, "Signals from any topic"), over real DDS.

Reference: the SIMUBF loop (Landau, 001_d05c7d16d2c69aac.txt, "File SIMUBF": the ARMAX plant
under its RST controller, PRBS on the reference) simulated by the core
(``clid_ros.core.closedloop.simulate``) and identified offline by the core
(``clid_ros.core.estimators.identify``) with the same RST. A probe publishes the loop in real time
at 100 Hz on robot-like topics — ``y`` as the velocity of joint ``elbow`` on ``/joint_states``,
``u`` and ``r`` as ``data[1]`` of ``Float64MultiArray`` commands — and the estimator, given the
RST by parameters and the signal specs, identifies it:

* all signals stamped (three JointState topics): paired by stamp, θ̂ equal to the offline one
  to 1e-9;
* headerless ``u`` and ``r``: sampled on the grid (zero-order hold half a period after the ``y``
  arrivals); θ̂ equal to the offline one to 1e-9 when every message was in less than T/2 after
  its instant, else within ``PER_LATE_SAMPLE`` per sample taken off its instant (counted by the
  sampler: ``repeated_*``); the measured error is printed;
* a spec that is wrong stops the estimator with one line naming it (exit code 2), at start when
  the type is forced, on learning the type from the graph, or on the first message;
* ``u`` stopped for 20 periods: counted in ``stale_u``, WARN on /diagnostics naming ``u``.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from numpy.testing import assert_allclose
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from clid_ros import wire
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.nodes import common as c

from .rosutil import Probe, probe
from .test_nodes import SIMUBF, ros_isolation, start_node, stop  # noqa: F401 (the fixture)

pytestmark = pytest.mark.ros

T = 0.01
N = 600
#: samples the estimator is asked for (the stream is a little longer: it finishes while fed)
M = N - 40
#: sampled vs offline, max |Δθ|, per sample taken off its instant (a value the sampler held
#: twice, ``repeated_*``: it came more than T/2 late): one such sample moves this 560-sample
#: CLOE estimate by at most 0.033 / 0.039 / 0.041 (seeds 21 / 4 / 7, computed offline); with
#: none the sampled path is exact (1e-9)
PER_LATE_SAMPLE = 0.05
#: at most, whatever happened (a gap of 10 instants moves the estimate by at most 0.16 / 0.47 /
#: 0.29, offline)
STALLED_TOL = 0.5
Y_TOPIC, U_TOPIC, R_TOPIC = (
    "/joint_states",
    "/effort_controller/commands",
    "/pid_controller/reference",
)
BEST_EFFORT_SAFE = c.LOOP_QOS  # reliable publishers: matched by best-effort subscriptions too


def loop_data(seed: int, samples: int) -> tuple[LoopData, np.ndarray]:
    setup = build("simubf", seed=seed, samples=samples)
    data = simulate(setup)
    n = min(M, samples)
    ref, _ = identify(EstimatorConfig("cloe", 2, 2, 0), setup.predictor_controller,
                      data.y[:n], data.r[:n], data.u[:n])  # fmt: skip
    return data, ref.theta


def estimator(*extra: str, log: Path, samples: int = M) -> subprocess.Popen[bytes]:
    return start_node(
        "estimator", "controller_source:=parameters", f"rst.R:={SIMUBF['R']}",
        f"rst.S:={SIMUBF['S']}", f"rst.T:={SIMUBF['T']}", f"sample_time:={T}",
        "algorithm:=cloe", "na:=2", "nb:=2", "d:=0", "validate_every:=0",
        f"samples:={samples}", "diagnostics_period:=0.2",
        # the simulated loop starts from rest at 0, and identify() takes the values as they are
        "operating_point:=none", *extra, log=log,
    )  # fmt: skip


def joint_msg(ns: int, field: str, value: float) -> JointState:
    m = JointState()
    m.header.stamp = c.ns_to_stamp(ns)
    m.name = ["shoulder", "elbow"]
    vals = {"position": [0.0, 0.0], "velocity": [0.0, 0.0], "effort": [0.0, 0.0]}
    vals[field] = [0.5, float(value)]
    m.position, m.velocity, m.effort = vals["position"], vals["velocity"], vals["effort"]
    return m


def array_msg(value: float) -> Float64MultiArray:
    return Float64MultiArray(data=[-1.0, float(value)])


def publish_loop(pr: Probe, pubs: dict[str, Any], data: LoopData, make: dict[str, Any],
                 skip_u: range = range(0), nan_y: int = -1,
                 r_ahead: bool = False) -> None:  # fmt: skip
    """y(k), then at once u(k) and r(k), at k·T of the wall clock (real time). ``r_ahead``: r on
    a grid of its own instead, r(k+1) published T/4 after y(k) (a reference that changes
    between the measurement the controller answered with r(k) and the sampler's instant)."""
    t_start = time.monotonic() + 0.1
    if r_ahead:  # r(0) a quarter period before y(0), as every later r before its y
        wait = t_start - 0.25 * T - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        pubs["r"].publish(make["r"](0, data.r[0]))
    for k in range(len(data)):
        wait = t_start + k * T - time.monotonic()
        if wait > 0:
            time.sleep(wait)  # pacing the real-time publication, not ordering events
        ns = k * 10_000_000
        pubs["y"].publish(make["y"](ns, math.nan if k == nan_y else data.y[k]))
        if k not in skip_u:
            pubs["u"].publish(make["u"](ns, data.u[k]))
        if r_ahead:
            wait = t_start + (k + 0.25) * T - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if k + 1 < len(data):
                pubs["r"].publish(make["r"](ns, data.r[k + 1]))
        elif "r" in pubs:  # else r comes with u
            pubs["r"].publish(make["r"](ns, data.r[k]))


def run_loop(tmp_path: Path, topics: dict[str, tuple[Any, str]], make: dict[str, Any],
             specs: list[str], data: LoopData, skip_u: range = range(0), nan_y: int = -1,
             samples: int = M, counts: list[int] | None = None, r_ahead: bool = False,
             ) -> tuple[dict[str, Any], list[DiagnosticArray]]:  # fmt: skip
    log = tmp_path / "estimator.log"
    proc = estimator(*specs, log=log, samples=samples)
    try:
        with probe() as pr:
            pubs = {k: pr.publisher(cls, topic, BEST_EFFORT_SAFE)
                    for k, (cls, topic) in topics.items()}  # fmt: skip
            pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
            pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)

            def subscribed() -> bool:
                if proc.poll() is not None:
                    raise AssertionError(f"the estimator stopped:\n{log.read_text()}")
                return all(p.get_subscription_count() >= 1 for p in pubs.values())

            pr.wait_for(subscribed, 60, "the estimator's subscriptions")
            publish_loop(pr, pubs, data, make, skip_u, nan_y, r_ahead)
            pr.wait_for(lambda: bool(pr.got(c.TOPIC_RESULT)), 30,
                        f"the result\n{log.read_text()}")  # fmt: skip
            res = json.loads(pr.got(c.TOPIC_RESULT)[-1].data)
            if counts is not None:  # the subscriptions matched on each topic (long since)
                counts += [p.get_subscription_count() for p in pubs.values()]
            diags = pr.got(c.TOPIC_DIAGNOSTICS)

    finally:
        assert stop(proc) == 0, log.read_text()
    assert "Traceback" not in log.read_text()
    return res, diags


ROBOT_TOPICS = {"y": (JointState, Y_TOPIC), "u": (Float64MultiArray, U_TOPIC),
                "r": (Float64MultiArray, R_TOPIC)}  # fmt: skip
ROBOT_MAKE = {"y": lambda ns, v: joint_msg(ns, "velocity", v), "u": lambda ns, v: array_msg(v),
              "r": lambda ns, v: array_msg(v)}  # fmt: skip
ROBOT_SPECS = [f"y_signal:={Y_TOPIC}:velocity[elbow]", f"u_signal:={U_TOPIC}:data[1]",
               f"r_signal:={R_TOPIC}:data[1]"]  # fmt: skip


def test_sampled_signals_from_robot_topics(tmp_path: Path) -> None:
    """JointState y, Float64MultiArray u and r (headerless): sampled time base, θ̂ equal to the
    offline identification of the same loop (1e-9) when no sample was taken off its instant,
    else within PER_LATE_SAMPLE per such sample."""
    data, ref = loop_data(seed=21, samples=N)
    # r published with the answer: it is the one the answer used, sampled at the instant
    specs = [*ROBOT_SPECS, "r_sample_point:=instant"]
    res, _ = run_loop(tmp_path, ROBOT_TOPICS, ROBOT_MAKE, specs, data)
    assert res["r_sample_point"] == "instant"
    err = np.abs(np.asarray(res["theta"]) - ref).max()
    print(f"sampled vs offline (= stamped): max |dtheta| = {err:.3g}, theta = {res['theta']}, "
          f"offline = {ref.tolist()}, grid lag {res.get('grid_lag_us')}, "
          f"sampler {res.get('sampler')}")  # fmt: skip
    assert res["time_base"] == "sampled"
    assert res["signal_types"] == {"y": "sensor_msgs/msg/JointState",
                                   "u": "std_msgs/msg/Float64MultiArray",
                                   "r": "std_msgs/msg/Float64MultiArray"}  # fmt: skip
    assert res["samples"] == M
    late = sum(res["sampler"][f"repeated_{k}"] for k in "yur")
    tol = 1e-9 if late == 0 else min(STALLED_TOL, PER_LATE_SAMPLE * late)
    assert err <= tol, (res["theta"], ref.tolist(), res["sampler"])


def test_reference_on_its_own_grid_sampled_when_the_measurement_came_in(tmp_path: Path) -> None:
    """r on a topic of its own, changing T/4 after each measurement (r(k+1) is out before the
    instant of sample k): ``r_sample_point`` auto takes r as it was when y(k) came in, the r(k)
    the controller used — the estimate is the offline one (1e-9 when no sample was taken off
    its instant); at the instant it would be r(k+1) at every sample."""
    data, ref = loop_data(seed=21, samples=N)
    res, _ = run_loop(tmp_path, ROBOT_TOPICS, ROBOT_MAKE, ROBOT_SPECS, data, r_ahead=True)
    assert res["r_sample_point"] == "measurement"
    err = np.abs(np.asarray(res["theta"]) - ref).max()
    # samples taken off their instant, and instants not fed (a stale signal: a gap)
    late = sum(res["sampler"][f"{what}_{k}"] for k in "yur" for what in ("repeated", "stale"))
    tol = 1e-9 if late == 0 else min(STALLED_TOL, PER_LATE_SAMPLE * late)
    assert err <= tol, (res["theta"], ref.tolist(), res["sampler"])


def test_stamped_signals_pair_exactly(tmp_path: Path) -> None:
    """Three JointState topics (every message stamped): paired by stamp, θ̂ equal to the
    offline identification to 1e-9; u and r from one topic would be one subscription (here
    three topics, as a robot with three publishers)."""
    data, ref = loop_data(seed=21, samples=N)
    topics = {"y": (JointState, Y_TOPIC), "u": (JointState, "/elbow_effort"),
              "r": (JointState, "/elbow_reference")}  # fmt: skip
    make = {"y": lambda ns, v: joint_msg(ns, "velocity", v),
            "u": lambda ns, v: joint_msg(ns, "effort", v),
            "r": lambda ns, v: joint_msg(ns, "position", v)}  # fmt: skip
    specs = [
        f"y_signal:={Y_TOPIC}:velocity[elbow]",
        "u_signal:=/elbow_effort:effort[elbow]",
        "r_signal:=/elbow_reference:position[elbow]",
        "signal_reliability:=reliable",
    ]
    res, _ = run_loop(tmp_path, topics, make, specs, data)
    assert res["time_base"] == "stamped"
    assert res["samples"] == M and res["alignment"]["lost"] == 0
    assert_allclose(res["theta"], ref, rtol=0, atol=1e-9)


def test_u_and_r_from_one_message_one_subscription(tmp_path: Path) -> None:
    """u and r in one JointState message (effort and position of the elbow): that topic is
    subscribed once, the pair is one message kind, θ̂ equal to the offline one to 1e-9."""
    n, m = 300, 260
    setup = build("simubf", seed=8, samples=n)
    data = simulate(setup)
    ref, _ = identify(EstimatorConfig("cloe", 2, 2, 0), setup.predictor_controller,
                      data.y[:m], data.r[:m], data.u[:m])  # fmt: skip

    def command(ns: int, v: float) -> JointState:
        msg = joint_msg(ns, "effort", v)
        msg.position = [0.0, float(data.r[ns // 10_000_000])]
        return msg

    topics = {"y": (JointState, Y_TOPIC), "u": (JointState, "/elbow_command")}
    make = {"y": lambda ns, v: joint_msg(ns, "velocity", v), "u": command}
    specs = [
        f"y_signal:={Y_TOPIC}:velocity[elbow]",
        "u_signal:=/elbow_command:effort[elbow]",
        "r_signal:=/elbow_command:position[elbow]",
        "signal_reliability:=reliable",
    ]
    counts: list[int] = []
    res, _ = run_loop(tmp_path, topics, make, specs, data, samples=m, counts=counts)
    assert counts == [1, 1]  # subscriptions matched on /joint_states, /elbow_command
    assert res["time_base"] == "stamped" and res["samples"] == m
    assert_allclose(res["theta"], ref.theta, rtol=0, atol=1e-9)


def test_stale_u_counted_and_warned(tmp_path: Path) -> None:
    """u not published for 20 periods: 18 grid instants have a u older than 3 periods (± 2 for
    the wall clock's jitter), counted in stale_u and not fed; WARN on /diagnostics names u. A
    NaN y in a message is counted as a non-finite sample (skipped_nonfinite_y)."""
    n = 300
    data, _ = loop_data(seed=4, samples=n)
    res, diags = run_loop(tmp_path, ROBOT_TOPICS, ROBOT_MAKE, ROBOT_SPECS, data,
                          skip_u=range(100, 120), nan_y=200, samples=n - 40)  # fmt: skip
    # the NaN y read from the user's message: counted by the estimator's NaN policy
    assert res["counters"]["skipped_nonfinite_y"] >= 1
    # a stalled process makes every signal stale at once: stale_y = stale_r counts those
    assert res["stale_y"] == res["stale_r"], res
    assert 16 <= res["stale_u"] - res["stale_y"] <= 20, res
    assert res["alignment"]["gap_samples"] >= res["stale_u"]
    st = [s for a in diags for s in a.status if s.name == "clid_ros: estimator"]
    warned = [s for s in st if s.level[0] == 1 and s.message.startswith("stale signal(s): u")]
    assert warned, [s.message for s in st]
    kv = {k.key: k.value for k in warned[-1].values}
    assert int(kv["stale_u"]) > 0 and kv["time_base"] == "sampled"


def fatal_line(log: Path) -> str:
    lines = [ln for ln in log.read_text().splitlines() if "[FATAL]" in ln]
    assert len(lines) == 1, log.read_text()
    assert "Traceback" not in log.read_text()
    return lines[0]


@pytest.mark.parametrize(
    ("spec", "expected"),
    [("y_signal:=/joint_states", "y_signal '/joint_states': expected TOPIC:PATH"),
     ("y_signal:=/joint_states:velocty[elbow]@sensor_msgs/msg/JointState",
      "y_signal '/joint_states:velocty[elbow]@sensor_msgs/msg/JointState': no field 'velocty'"),
     ("u_signal:=/joint_states:name[0]@sensor_msgs/msg/JointState", "is a string, not a number"),
     ("u_signal:=/cmd:data@nosuch_msgs/msg/Command",
      "message type nosuch_msgs/msg/Command is not installed"),
     ("r_signal:=/cmd:data@std_msgs/msg/Float64 time_base:=stamped",
      "r_signal '/cmd:data@std_msgs/msg/Float64': time_base is 'stamped' but std_msgs/msg/"
      "Float64 has no"),
     ("y_signal:=/cmd:data@std_msgs/msg/Float64 time_base:=sampled sample_time:=0.0",
      "time_base is 'sampled': set sample_time (> 0) too")],
)  # fmt: skip
def test_bad_spec_refused_at_start(tmp_path: Path, spec: str, expected: str) -> None:
    """A spec whose text, field or forced type is wrong: one FATAL line naming it, exit 2."""
    log = tmp_path / "estimator.log"
    proc = estimator(*spec.split(), log=log)
    try:
        assert proc.wait(timeout=60) == 2, log.read_text()
    finally:
        stop(proc)
    line = fatal_line(log)
    assert expected in line, line


def test_bad_spec_refused_once_the_type_is_known(tmp_path: Path) -> None:
    """The type learnt from the graph (a publisher of /joint_states appears) has no such field:
    one FATAL line naming the spec, exit 2."""
    log = tmp_path / "estimator.log"
    proc = estimator(f"y_signal:={Y_TOPIC}:velocities[elbow]", log=log)
    try:
        with probe() as pr:
            pr.wait_for(lambda: "waiting for a publisher of /joint_states to learn its type (or "
                        "give TOPIC:PATH@pkg/msg/Type)" in log.read_text(), 60,
                        "the estimator to wait for a publisher")  # fmt: skip
            pr.publisher(JointState, Y_TOPIC, BEST_EFFORT_SAFE)
            assert proc.wait(timeout=60) == 2, log.read_text()
    finally:
        stop(proc)
    line = fatal_line(log)
    assert f"y_signal '{Y_TOPIC}:velocities[elbow]': no field 'velocities'" in line, line


def test_unknown_joint_refused_on_the_first_message(tmp_path: Path) -> None:
    log = tmp_path / "estimator.log"
    proc = estimator(f"y_signal:={Y_TOPIC}:velocity[wrist]", *ROBOT_SPECS[1:], log=log)
    try:
        with probe() as pr:
            pub = pr.publisher(JointState, Y_TOPIC, BEST_EFFORT_SAFE)
            for topic in (U_TOPIC, R_TOPIC):
                pr.publisher(Float64MultiArray, topic, BEST_EFFORT_SAFE)
            pr.wait_for(lambda: pub.get_subscription_count() >= 1 or proc.poll() is not None,
                        60, "the estimator's subscription")  # fmt: skip
            pub.publish(joint_msg(0, "velocity", 1.0))
            assert proc.wait(timeout=30) == 2, log.read_text()
    finally:
        stop(proc)
    line = fatal_line(log)
    assert "y_signal: signal '/joint_states:velocity[wrist]': velocity[wrist]: no element " \
        "named 'wrist'" in line, line  # fmt: skip


def test_status_names_the_time_base_and_specs(tmp_path: Path) -> None:
    """The defaults: the raw path, time_base stamped, the default specs in the status."""
    log = tmp_path / "estimator.log"
    proc = estimator(log=log)
    try:
        with probe() as pr:
            pr.subscribe(String, wire.status_topic("estimator"), c.LATCHED_QOS)
            pr.wait_for(lambda: bool(pr.got(wire.status_topic("estimator"))), 60, "a status")
            st = json.loads(pr.got(wire.status_topic("estimator"))[-1].data)
    finally:
        assert stop(proc) == 0
    assert st["time_base"] == "stamped" and st["stale_u"] == 0
    assert st["signals"] == {"y": "clid/y:position[y]", "u": "clid/u:position[u]",
                             "r": "clid/u:position[r]"}  # fmt: skip


def test_topic_with_two_advertised_types_refused(tmp_path: Path) -> None:
    """Two publishers of one topic with different types (seen before the estimator starts):
    one FATAL line naming both, exit 2."""
    log = tmp_path / "estimator.log"
    with probe() as pr, probe("other_probe") as other:  # one participant takes one type
        pr.publisher(Float64MultiArray, "/mixed", BEST_EFFORT_SAFE)
        other.publisher(JointState, "/mixed", BEST_EFFORT_SAFE)
        pr.publisher(JointState, c.TOPIC_U, BEST_EFFORT_SAFE)  # y and r: the defaults
        pr.publisher(JointState, c.TOPIC_Y, BEST_EFFORT_SAFE)
        pr.wait_for(lambda: len(pr.node.get_publishers_info_by_topic("/mixed")) == 2, 30,
                    "both publishers of /mixed")  # fmt: skip
        proc = estimator("u_signal:=/mixed:data[0]", log=log)
        try:
            assert proc.wait(timeout=60) == 2, log.read_text()
        finally:
            stop(proc)
    line = fatal_line(log)
    assert (
        "u_signal '/mixed:data[0]': the publishers of /mixed advertise several types "
        "['sensor_msgs/msg/JointState', 'std_msgs/msg/Float64MultiArray']"
    ) in line, line
