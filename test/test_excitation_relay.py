"""The excitation into the user's loop (issue 12): relay and own publishing over real DDS.

The excitation node runs as a process (``python -m clid_ros.nodes.run excitation``) in this
module's ROS domain (test/rosutil.py); a probe node publishes the user's input topic and records
what the node publishes. No fixed sleeps: every wait is on an observable condition. The PRBS is
checked against the core's (:class:`clid_ros.core.excitation.Prbs`) sample for sample.
"""

from __future__ import annotations

import itertools
import math
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import Twist
from hypothesis import given
from hypothesis import strategies as st
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from clid_ros.core.errors import ParameterError
from clid_ros.core.excitation import Prbs
from clid_ros.msgdict import fill_message, parse_fields
from clid_ros.nodes import common as c

from .rosutil import Probe, isolate_ros, probe
from .test_nodes import start_node, stop

REALTIME_OWN = ("mode:=realtime", "realtime_anchor:=own")


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


@pytest.fixture
def node_log(tmp_path: Path) -> Path:
    return tmp_path / "excitation.log"


class Timed:
    """A subscription that keeps each message with its arrival time (``time.monotonic_ns``)."""

    def __init__(self, pr: Probe, msg_type: Any, topic: str) -> None:
        self.items: list[tuple[int, Any]] = []
        #: the arrival times on the system clock (``time.time_ns``), as ``items``
        self.wall: list[int] = []
        self.lock = threading.Lock()
        pr.node.create_subscription(msg_type, topic, self._cb, 1000)

    def _cb(self, msg: Any) -> None:
        t, w = time.monotonic_ns(), time.time_ns()
        with self.lock:
            self.items.append((t, msg))
            self.wall.append(w)

    def got(self) -> list[tuple[int, Any]]:
        with self.lock:
            return list(self.items)

    def clear(self) -> None:
        with self.lock:
            self.items.clear()


def _running(proc: subprocess.Popen[bytes], log: Path) -> None:
    if proc.poll() is not None:
        raise AssertionError(f"the excitation exited with {proc.returncode}:\n{log.read_text()}")


@pytest.fixture
def started(node_log: Path) -> Iterator[Any]:
    """``start(*params)``: the excitation node; stopped (status 0) at the end."""
    procs: list[subprocess.Popen[bytes]] = []

    def start(*params: str) -> subprocess.Popen[bytes]:
        proc = start_node("excitation", *params, log=node_log)
        procs.append(proc)
        return proc

    yield start
    for proc in procs:
        assert stop(proc) == 0, node_log.read_text()
    assert "Traceback" not in node_log.read_text()


def _set(pr: Probe, name: str, value: Any) -> Any:
    if isinstance(value, bool):
        pv = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
    return pr.call(SetParameters, "/excitation/set_parameters", req).results[0]


def _prbs_offset(values: list[float], prbs: Prbs) -> int:
    """The sample index ``k0`` at which ``values`` is the core's PRBS ``x(k0), x(k0+1), …``
    (the first one that fits; the test then asserts the whole sequence)."""
    n = prbs.period_samples
    ref = [prbs.value_at(k) for k in range(n + len(values))]
    for k0 in range(n):
        if ref[k0 : k0 + len(values)] == values:
            return k0
    raise AssertionError(f"not the PRBS of {prbs.registers} registers, divider {prbs.divider}: "
                         f"{values[:40]}")  # fmt: skip


def _relay_round(pr: Probe, pub: Any, out: Timed, make: Any, key: Any, n: int,
                 gap_s: float) -> list[Any]:  # fmt: skip
    """Publish ``n`` messages ``make(i)``, ``gap_s`` apart; the ``(send ns, input, (arrival ns,
    output))`` of each, matched by ``key(msg)`` (= i), once all are relayed."""
    sent = []
    for i in range(n):
        msg = make(i)
        sent.append((time.monotonic_ns(), msg))
        pub.publish(msg)
        time.sleep(gap_s)  # the input's rate (not an ordering wait)

    def by_key() -> dict[int, tuple[int, Any]]:
        return {round(key(m)): (t, m) for t, m in out.got()}

    try:
        pr.wait_for(lambda: all(i in by_key() for i in range(n)), 20, f"{n} relayed messages")
    except AssertionError as exc:
        missing = [i for i in range(n) if i not in by_key()]
        raise AssertionError(f"{exc}: missing {missing[:20]}") from None
    got = by_key()
    out.clear()
    return [(t, m, got[i]) for i, (t, m) in enumerate(sent)]


def _percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def _wait_relay_ready(pr: Probe, pub: Any, out: Timed, warm: Any, proc: Any, log: Path) -> None:
    """Both ends matched: ``warm`` (a message whose key is -1) sent until one comes out."""

    def ready() -> bool:
        _running(proc, log)
        if pub.get_subscription_count() >= 1:
            pub.publish(warm)
        return bool(out.got())

    pr.wait_for(ready, 30, "the relay's subscription and publisher")
    out.clear()


def _fma(*values: float) -> Float64MultiArray:
    return Float64MultiArray(data=[float(v) for v in values])


def _key(msg: Float64MultiArray) -> float:
    return float(msg.data[0])


@pytest.mark.ros
def test_relay_adds_the_prbs_to_the_field_and_passes_through_when_disabled(
    started: Any, node_log: Path
) -> None:
    """(a) /planner/reference → /pid_controller/reference:data[1]: data[1] = input + x with x a
    ±amplitude PRBS (the core's, on clid/excitation), data[0] unchanged; (b) enabled false:
    output == input exactly; on again: excitation again. Prints the relay's latency."""
    amp = 0.5  # input values in quarters: input ± amp is exact in binary
    proc = started("input_signal:=/planner/reference:data[1]",
                   "output_signal:=/pid_controller/reference:data[1]", *REALTIME_OWN,
                   "sample_time:=0.01", f"amplitude:={amp}", "registers:=5", "divider:=1",
                   "samples:=-1")  # fmt: skip
    with probe() as pr:
        out = Timed(pr, Float64MultiArray, "/pid_controller/reference")
        xs = Timed(pr, JointState, c.TOPIC_X)
        pub = pr.publisher(Float64MultiArray, "/planner/reference", 1000)
        _wait_relay_ready(pr, pub, out, _fma(-1.0, 0.0), proc, node_log)
        rows = _relay_round(pr, pub, out, lambda i: _fma(i, 3.0 - i * 0.25), _key, 300, 0.002)
        deltas = []
        for _, m_in, (_, m_out) in rows:
            assert m_out.data[0] == m_in.data[0]
            deltas.append(m_out.data[1] - m_in.data[1])
        assert set(deltas) == {amp, -amp}, set(deltas)
        lat = [(t_out - t_in) / 1e3 for t_in, _, (t_out, _) in rows]
        print(f"\nrelay latency input -> output over DDS: p50 {_percentile(lat, 0.5):.0f} us, "
              f"p99 {_percentile(lat, 0.99):.0f} us ({len(lat)} messages)")  # fmt: skip
        # the samples applied, on clid/excitation on the grid: the core's PRBS
        pr.wait_for(lambda: len(xs.got()) >= 10, 10, "samples on clid/excitation")
        samples = [m for _, m in xs.got()]
        stamps = [c.stamp_to_ns(m.header.stamp) for m in samples]
        steps = [(b - stamps[0]) / 10_000_000 for b in stamps]
        assert all(s == int(s) for s in steps), "stamps off the 10 ms grid"
        prbs = Prbs(registers=5, divider=1, amplitude=amp)
        values = [m.position[0] for m in samples]
        assert any(values == [prbs.value_at(k0 + int(s)) for s in steps]
                   for k0 in range(prbs.period_samples)), values  # fmt: skip
        assert set(deltas) <= set(values)

        # (b) off: the relay passes every message through unchanged
        assert _set(pr, "enabled", False).successful
        rows = _relay_round(pr, pub, out, lambda i: _fma(i, -1.0 / 3.0), _key, 50, 0.002)
        for _, m_in, (_, m_out) in rows:
            assert list(m_out.data) == list(m_in.data)
        resp = pr.call(SetBool, "/excitation/enable", SetBool.Request(data=True))
        assert resp.success
        rows = _relay_round(pr, pub, out, lambda i: _fma(i, 1.0), _key, 50, 0.002)
        assert {m_out.data[1] - 1.0 for _, _, (_, m_out) in rows} <= {amp, -amp}
        _running(proc, node_log)
    assert "relaying /planner/reference -> /pid_controller/reference" in node_log.read_text()


@pytest.mark.ros
def test_relay_on_twist_angular_z(started: Any, node_log: Path) -> None:
    """(e) geometry_msgs/Twist /cmd_vel_in → /cmd_vel:angular.z: only angular.z changes."""
    proc = started("input_signal:=/cmd_vel_in:angular.z", "output_signal:=/cmd_vel:angular.z",
                   *REALTIME_OWN, "sample_time:=0.02", "amplitude:=0.25")  # fmt: skip
    with probe() as pr:
        out = Timed(pr, Twist, "/cmd_vel")
        pub = pr.publisher(Twist, "/cmd_vel_in", 1000)
        warm = Twist()
        warm.linear.x = -1.0
        _wait_relay_ready(pr, pub, out, warm, proc, node_log)

        def twist(i: int) -> Twist:
            t = Twist()
            t.linear.x, t.linear.y, t.angular.x, t.angular.z = float(i), -0.3, 7.0, 0.5 * i
            return t

        rows = _relay_round(pr, pub, out, twist, lambda m: m.linear.x, 100, 0.002)
        for _, m_in, (_, m_out) in rows:
            assert (m_out.linear, m_out.angular.x, m_out.angular.y) == (
                m_in.linear, m_in.angular.x, m_in.angular.y)  # fmt: skip
            assert m_out.angular.z - m_in.angular.z in (0.25, -0.25)


@pytest.mark.ros
def test_own_publisher_is_setpoint_plus_the_core_prbs(started: Any, node_log: Path) -> None:
    """(c) no input_signal, no scenario: the node publishes Float64MultiArray on
    /pid_controller/reference at 100 Hz, data[0] = 0.2 from setpoint_message, data[1] = 0.5 +
    the core's PRBS (registers 5, divider 2, amplitude 0.25), every sample in order; the type is
    learnt from the probe's subscription."""
    proc = started("output_signal:=/pid_controller/reference:data[1]", *REALTIME_OWN,
                   "sample_time:=0.01", "setpoint:=0.5", "setpoint_message:='{data: [0.2, 0.0]}'",
                   "registers:=5", "divider:=2", "amplitude:=0.25")  # fmt: skip
    with probe() as pr:
        out = Timed(pr, Float64MultiArray, "/pid_controller/reference")
        xs = Timed(pr, JointState, c.TOPIC_X)

        def enough() -> bool:
            _running(proc, node_log)
            return len(out.got()) >= 150

        pr.wait_for(enough, 30, "150 messages of the excitation's own publisher")
        got = out.got()
        assert all(m.data[0] == 0.2 and len(m.data) == 2 for _, m in got)
        seq = [m.data[1] - 0.5 for _, m in got]
        prbs = Prbs(registers=5, divider=2, amplitude=0.25)
        k0 = _prbs_offset(seq, prbs)
        assert seq == [prbs.value_at(k0 + i) for i in range(len(seq))]  # every sample, in order
        arrivals = [t for t, _ in got]
        period_ms = (arrivals[-1] - arrivals[0]) / (len(arrivals) - 1) / 1e6
        print(f"\nown publisher: mean period {period_ms:.2f} ms over {len(got)} messages")
        assert 5.0 < period_ms < 20.0, period_ms  # loose: a loaded machine catches up late
        stamps = [c.stamp_to_ns(m.header.stamp) for _, m in xs.got()]
        assert {b - a for a, b in itertools.pairwise(stamps)} == {10_000_000}
        # runtime setpoint
        assert _set(pr, "setpoint", -1.0).successful
        n = len(out.got())
        pr.wait_for(lambda: len(out.got()) >= n + 20, 10, "messages after the setpoint change")
        assert {m.data[1] for _, m in out.got()[-10:]} <= {-0.75, -1.25}
    assert "setpoint set to -1.0 from sample" in node_log.read_text()


@pytest.mark.ros
def test_own_publisher_into_a_stamped_type(started: Any, node_log: Path) -> None:
    """(d) sensor_msgs/JointState velocity[elbow]: header stamps on the grid (those of
    clid/excitation), the shoulder's velocity from setpoint_message, the elbow's setpoint + x."""
    proc = started("output_signal:=/joint_commands:velocity[elbow]", *REALTIME_OWN,
                   "sample_time:=0.02", "realtime_phase:=0.5", "setpoint:=1.0", "amplitude:=0.5",
                   "setpoint_message:='{name: [shoulder, elbow], velocity: [0.25, 0]}'",
                   )  # fmt: skip
    with probe() as pr:
        waiting = "waiting for a subscriber of /joint_commands to learn its type"
        pr.wait_for(lambda: waiting in node_log.read_text(), 30, "the type wait to be logged")
        out = Timed(pr, JointState, "/joint_commands")
        xs = Timed(pr, JointState, c.TOPIC_X)

        def enough() -> bool:
            _running(proc, node_log)
            return len(out.got()) >= 40 and len(xs.got()) >= 40

        pr.wait_for(enough, 30, "40 stamped messages")
        msgs = [m for _, m in out.got()]
        stamps = [c.stamp_to_ns(m.header.stamp) for m in msgs]
        assert {b - a for a, b in itertools.pairwise(stamps)} == {20_000_000}
        # realtime_phase 0.5: the instants half a period after those of the system clock's grid
        assert {s % 20_000_000 for s in stamps} == {10_000_000}
        # and each message sent at its instant, not at the phase a late-started timer kept:
        # the median delay from the stamp to the arrival here is well under a quarter period
        with out.lock:
            delays = sorted(w - s for w, s in zip(out.wall, stamps, strict=True))
        assert 0 <= delays[len(delays) // 2] < 5_000_000, delays
        x_by_stamp = {c.stamp_to_ns(m.header.stamp): m.position[0] for _, m in xs.got()}
        for m, s in zip(msgs, stamps, strict=True):
            assert list(m.name) == ["shoulder", "elbow"] and m.velocity[0] == 0.25
            if s in x_by_stamp:
                assert m.velocity[1] == 1.0 + x_by_stamp[s]
        assert {m.velocity[1] for m in msgs} == {0.5, 1.5}
        assert len(set(stamps) & set(x_by_stamp)) >= 30


@pytest.mark.ros
def test_relay_passes_through_after_its_samples(started: Any, node_log: Path) -> None:
    """``samples`` 40 at 50 ms: the messages within the first 2 s of the grid get the
    excitation, every later one passes through unchanged."""
    proc = started("input_signal:=/in_s:data[0]", "output_signal:=/out_s:data[0]",
                   *REALTIME_OWN, "sample_time:=0.05", "samples:=40",
                   "amplitude:=0.5")  # fmt: skip
    with probe() as pr:
        out = Timed(pr, Float64MultiArray, "/out_s")
        xs = Timed(pr, JointState, c.TOPIC_X)
        pub = pr.publisher(Float64MultiArray, "/in_s", 1000)
        sent: list[Float64MultiArray] = []

        def unchanged_run() -> bool:  # publishes one more message at each look
            _running(proc, node_log)
            if pub.get_subscription_count() >= 1:
                sent.append(_fma(0.25, len(sent)))
                pub.publish(sent[-1])
            got = [m for _, m in out.got()]
            return len(got) >= 20 and all(list(m.data) == [0.25, m.data[1]] for m in got[-20:])

        pr.wait_for(unchanged_run, 30, "20 messages passed through unchanged")
        got = [m.data[0] - 0.25 for _, m in out.got()]
        changed = [i for i, d in enumerate(got) if d != 0.0]
        assert changed == list(range(len(changed))), "an excited message after one passed through"
        assert changed and set(got[: len(changed)]) <= {0.5, -0.5}
        assert 1 <= len(xs.got()) <= 40


@pytest.mark.ros
def test_relay_subscriptions_are_the_settings() -> None:
    """A relay with a forced type subscribes its input at once: what
    settings.subscribed_topics says (what the generated wait counts use)."""
    import rclpy
    from rclpy.parameter import Parameter

    from clid_ros import settings as cs
    from clid_ros.nodes.excitation import ExcitationNode

    params = {"input_signal": "/in_q:data[0]@std_msgs/msg/Float64MultiArray",
              "output_signal": "/out_q:data[0]", "mode": "realtime", "realtime_anchor": "own",
              "sample_time": 0.01}  # fmt: skip
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        node = ExcitationNode(context=ctx, parameter_overrides=overrides)
        try:
            subs = {sub.topic_name for sub in node.subscriptions}
            assert subs == cs.subscribed_topics("excitation", node.settings) == {"/in_q"}
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# -- refusals -----------------------------------------------------------------------------------

BAD = [
    (("output_signal:=nocolon",), "expected TOPIC:PATH"),
    (("output_signal:=/x:dat[1]@std_msgs/msg/Float64MultiArray",), "no field 'dat'"),
    (("output_signal:=/x:data[1]@std_msgs/msg/Nope",), "is not installed"),
    (("input_signal:=/a:data[0]", "output_signal:=/b:data[1]"), "must name the same field path"),
    (("input_signal:=/a:data[0]", "output_signal:=/a:data[0]"), "the relay would feed itself"),
    (
        (
            "output_signal:=/x:data[1]@std_msgs/msg/Float64MultiArray",
            "setpoint_message:='{foo: 1}'",
        ),
        "setpoint_message: no field 'foo'",
    ),
    (
        ("output_signal:=/x:data[1]@std_msgs/msg/Float64MultiArray", "setpoint_message:='[1'"),
        "setpoint_message: not YAML or JSON",
    ),
    (("output_signal:=/x:data", "mode:=lockstep"), "needs mode realtime"),
    (("input_signal:=/a:data[0]",), "input_signal needs output_signal"),
    (
        (
            "input_signal:=/a:data[0]@std_msgs/msg/Float64MultiArray",
            "output_signal:=/b:data[0]@std_msgs/msg/Float32MultiArray",
        ),
        "the forced types differ",
    ),
    (
        ("input_signal:=/a:data[0]", "output_signal:=/b:data[0]", "setpoint_message:='{data: []}'"),
        "setpoint_message is for own publishing",
    ),
]


@pytest.mark.ros
@pytest.mark.parametrize(("params", "word"), BAD, ids=[w for _, w in BAD])
def test_bad_specs_are_refused_in_one_line(tmp_path: Path, params: tuple[str, ...],
                                           word: str) -> None:  # fmt: skip
    """(f) exit status 2, the reason on one line, no traceback."""
    log = tmp_path / "bad.log"
    defaults = () if "mode:=lockstep" in params else REALTIME_OWN
    proc = start_node("excitation", *params, *defaults, "sample_time:=0.01", log=log)
    assert proc.wait(timeout=60) == 2, log.read_text()
    text = log.read_text()
    assert "Traceback" not in text
    assert any(word in line for line in text.splitlines()), text


@pytest.mark.ros
def test_no_scenario_needs_a_sample_time(tmp_path: Path) -> None:
    log = tmp_path / "bad.log"
    proc = start_node("excitation", "output_signal:=/x:data", *REALTIME_OWN, log=log)
    assert proc.wait(timeout=60) == 2
    text = log.read_text()
    assert "sample_time must be > 0 without a scenario" in text and "Traceback" not in text


@pytest.mark.ros
def test_a_forced_type_the_input_does_not_have_stops_the_relay(tmp_path: Path) -> None:
    """output_signal forces Float32MultiArray, the input's publisher has Float64MultiArray: the
    relay would never receive a message; it says so in one line, exit 2."""
    log = tmp_path / "bad.log"
    proc = start_node("excitation", "input_signal:=/in_f:data[0]",
                      "output_signal:=/out_f:data[0]@std_msgs/msg/Float32MultiArray",
                      *REALTIME_OWN, "sample_time:=0.01", log=log)  # fmt: skip
    with probe() as pr:
        pr.publisher(Float64MultiArray, "/in_f", 10)
        pr.wait_for(lambda: proc.poll() is not None, 30, "the relay to stop")
    assert proc.returncode == 2
    text = log.read_text()
    assert "Traceback" not in text
    assert any(
        "its publishers advertise std_msgs/msg/Float64MultiArray, not "
        "std_msgs/msg/Float32MultiArray" in line
        for line in text.splitlines()
    ), text


@pytest.mark.ros
def test_a_path_the_graph_type_lacks_stops_the_relay(tmp_path: Path) -> None:
    """The type learnt from the input's publisher does not have the field: one line, exit 2."""
    log = tmp_path / "bad.log"
    proc = start_node("excitation", "input_signal:=/in_x:velocity[elbow]",
                      "output_signal:=/out_x:velocity[elbow]", *REALTIME_OWN, "sample_time:=0.01",
                      log=log)  # fmt: skip
    with probe() as pr:
        pr.publisher(Float64MultiArray, "/in_x", 10)
        pr.wait_for(lambda: proc.poll() is not None, 30, "the relay to stop")
    assert proc.returncode == 2
    text = log.read_text()
    assert "Traceback" not in text
    assert any("input_signal '/in_x:velocity[elbow]': no field 'velocity'" in line
               for line in text.splitlines()), text  # fmt: skip


# -- setpoint_message → message: properties -----------------------------------------------------

MESSAGES = [Float64MultiArray, JointState, Twist]
FIELD_NAMES = st.sampled_from(["data", "layout", "dim", "size", "label", "stride", "data_offset",
                               "name", "position", "velocity", "effort", "header", "stamp",
                               "sec", "nanosec", "frame_id", "linear", "angular", "x", "y",
                               "z"])  # fmt: skip
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-(2**70), 2**70), st.floats(),
                    st.text(max_size=6))  # fmt: skip
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4),
    st.dictionaries(FIELD_NAMES | st.text(max_size=4) | st.integers(), inner, max_size=4)),
    max_leaves=12)  # fmt: skip


@pytest.mark.property
@given(cls=st.sampled_from(MESSAGES),
       values=st.dictionaries(FIELD_NAMES | st.text(max_size=5), VALUES, max_size=4))  # fmt: skip
def test_setpoint_message_fills_or_refuses_in_one_line(cls: type, values: dict[Any, Any]) -> None:
    try:
        msg = fill_message(cls(), values, "setpoint_message")
    except ParameterError as exc:
        text = str(exc)
        assert text.startswith("setpoint_message: ") and "\n" not in text, text
        return
    assert isinstance(msg, cls)
    from rclpy.serialization import serialize_message

    serialize_message(msg)  # whatever was accepted can be published


@pytest.mark.property
@given(data=st.lists(st.floats(allow_nan=False) | st.integers(-(2**53), 2**53), max_size=6),
       names=st.lists(st.text(max_size=5), max_size=3),
       stamp=st.integers(0, 2**31 - 1))  # fmt: skip
def test_setpoint_message_sets_what_it_names(data: list[float], names: list[str],
                                             stamp: int) -> None:  # fmt: skip
    m = fill_message(Float64MultiArray(), {"data": data}, "setpoint_message")
    assert list(m.data) == [float(v) for v in data]
    js = fill_message(JointState(), {"name": names, "velocity": data,
                                     "header": {"stamp": {"sec": stamp}}}, "m")  # fmt: skip
    assert list(js.name) == names and list(js.velocity) == [float(v) for v in data]
    assert js.header.stamp.sec == stamp


@pytest.mark.property
@given(text=st.text(max_size=30))
def test_setpoint_message_text_is_a_mapping_or_one_line(text: str) -> None:
    try:
        got = parse_fields(text, "setpoint_message")
    except ParameterError as exc:
        assert str(exc).startswith("setpoint_message: ") and "\n" not in str(exc)
        return
    assert isinstance(got, dict)


def test_setpoint_message_examples() -> None:
    assert parse_fields("{data: [0.0, 0.0]}", "m") == {"data": [0.0, 0.0]}
    assert parse_fields('{"data": [1, 2]}', "m") == {"data": [1, 2]}
    assert parse_fields("", "m") == {}
    msg = fill_message(JointState(), parse_fields("{name: [shoulder, elbow], velocity: [0, 0]}",
                                                  "m"), "m")  # fmt: skip
    assert list(msg.name) == ["shoulder", "elbow"] and list(msg.velocity) == [0.0, 0.0]
    with pytest.raises(ParameterError, match=r"^setpoint_message: no field 'foo' in "
                       r"std_msgs/msg/Float64MultiArray \(fields: layout, data\)$"):  # fmt: skip
        fill_message(Float64MultiArray(), {"foo": 1}, "setpoint_message")
    with pytest.raises(ParameterError, match="is uint32, in"):
        fill_message(Float64MultiArray(), {"layout": {"dim": [{"size": -1}]}}, "m")
    assert math.isinf(fill_message(Float64MultiArray(), {"data": [math.inf]}, "m").data[0])


def test_ensure_keeps_jointstate_arrays_parallel() -> None:
    """A setpoint_message naming other joints than the signal's: the joint appended to ``name``
    gets an element in every non-empty array beside it (clid_ros.signals.BoundSignal.ensure's
    docstring; before, only the signal's array grew: name 2, position 1, effort 1), an empty
    one stays empty ("not given")."""
    from clid_ros.signals import bind

    sig = bind("/j:velocity[elbow]", "sensor_msgs/msg/JointState")
    msg = fill_message(JointState(), parse_fields(
        "{name: [shoulder], position: [1.5], velocity: [2.0]}", "m"), "m")  # fmt: skip
    sig.ensure(msg)
    assert list(msg.name) == ["shoulder", "elbow"]
    assert (list(msg.position), list(msg.velocity), list(msg.effort)) == (
        [1.5, 0.0],
        [2.0, 0.0],
        [],
    )
    sig.set(msg, 0.25)
    assert sig.get(msg) == 0.25 and msg.velocity[0] == 2.0
