"""Signal specs (clid_ros/signals.py): every refusal of the module docstring, with its one-line
message naming the spec; random spec texts parse or are refused, never anything else; bind + get
reads what was put into random messages; set / add / ensure round-trip."""

from __future__ import annotations

import math
import sys
import types
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Int32

from clid_ros.core.errors import ParameterError
from clid_ros.signals import SignalError, bind, message_class, parse_spec

JS = "sensor_msgs/msg/JointState"
FMA = "std_msgs/msg/Float64MultiArray"
ODOM = "nav_msgs/msg/Odometry"


def refused(spec: Any, type_name: str | None, what: str = "y_signal") -> str:
    with pytest.raises(SignalError) as err:
        if type_name is None:
            parse_spec(spec, what)
        else:
            bind(spec, type_name, what)
    text = str(err.value)
    assert "\n" not in text
    assert isinstance(err.value, ParameterError)
    return text


# -- the text -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "message"),
    [(42, "y_signal: expected a signal spec TOPIC:PATH, got 42"),
     ("/js:position[0]@JointState", "y_signal '/js:position[0]@JointState': message type "
      "'JointState' is not pkg/msg/Type"),
     ("/js", "y_signal '/js': expected TOPIC:PATH (e.g. /joint_states:velocity[elbow])"),
     (":position", "y_signal ':position': expected TOPIC:PATH"),
     ("/a b:data", "y_signal '/a b:data': '/a b' is not a valid topic name"),
     ("/a//b:data", "'/a//b' is not a valid topic name"),
     ("/a/:data", "'/a/' is not a valid topic name"),
     ("/js:", "y_signal '/js:': the field path after ':' is empty"),
     ("/js:position[]", "field path segment 'position[]': expected name, name[i] or "
      "name[element]"),
     ("/js:Position", "field path segment 'Position'"),
     ("/js:a..b", "field path segment ''")],
)  # fmt: skip
def test_bad_text_refused(spec: Any, message: str) -> None:
    assert message in refused(spec, None)


def test_parse_reads_topic_path_and_type() -> None:
    s = parse_spec(" /odom:twist.twist.angular.z@nav_msgs/msg/Odometry ")
    assert (s.topic, s.path_text, s.type_name) == ("/odom", "twist.twist.angular.z", ODOM)
    s = parse_spec("/joint_states:velocity[elbow]")
    assert s.path[0].name == "elbow" and s.path[0].index is None and s.type_name is None
    s = parse_spec("clid/u:data[12]")
    assert s.topic == "clid/u" and s.path[0].index == 12


# -- the type and the path ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("spec", "type_name", "message"),
    [("/x:data", None, "y_signal '/x:data': the message type is unknown (no publisher "
      "advertises it yet; give TOPIC:PATH@pkg/msg/Type)"),
     ("/x:data", "nosuch_msgs/msg/Thing", "y_signal '/x:data': message type "
      "nosuch_msgs/msg/Thing is not installed"),
     ("/x:data", "std_msgs/msg/NoSuchType", "message type std_msgs/msg/NoSuchType is not "
      "installed"),
     ("/js:velocty[elbow]", JS, "y_signal '/js:velocty[elbow]': no field 'velocty' (fields of "
      "the message: header, name, position, velocity, effort) (in sensor_msgs/msg/JointState)"),
     ("/odom:pose.pos.x", ODOM, "no field 'pose.pos' (fields of pose: pose, covariance)"),
     ("/js:velocity", JS, "velocity is an array (double[]): select an element with "
      "velocity[i]"),
     ("/odom:pose.pose[0].position.x", ODOM, "pose.pose is not an array "
      "(geometry_msgs/msg/Pose), [0] selects nothing"),
     ("/odom:pose.covariance[36]", ODOM, "pose.covariance[36] is outside the array of 36"),
     ("/x:data[elbow]", FMA, "data[elbow] selects by name, but the message has no string "
      "array 'name' beside it"),
     ("/odom:pose.pose", ODOM, "pose.pose is a message (geometry_msgs/msg/Pose), not a number: "
      "name one of its fields"),
     ("/x:data.value", "std_msgs/msg/Float64", "data is a number, it has no field 'value'"),
     ("/js:name[0]", JS, "name[0] is a string, not a number"),
     ("/js:header.frame_id", JS, "header.frame_id is a string, not a number"),
     ("/x:data", "std_msgs/msg/Bool", "data is boolean, not a number"),
     ("/x:layout", FMA, "layout is a message (std_msgs/msg/MultiArrayLayout), not a number")],
)  # fmt: skip
def test_bad_path_or_type_refused(spec: str, type_name: str | None, message: str) -> None:
    if type_name is None:
        with pytest.raises(SignalError) as err:
            bind(spec, None, "y_signal")
        text = str(err.value)
    else:
        text = refused(spec, type_name)
    assert message in text, text
    assert spec in text


def test_forced_type_wins() -> None:
    b = bind("/x:data[0]@std_msgs/msg/Float64MultiArray", JS)
    assert b.type_name == FMA and b.msg_class is Float64MultiArray and not b.stamped


def test_message_class_refusals(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(SignalError, match="'JointState' is not pkg/msg/Type"):
        message_class("JointState")
    fake = types.ModuleType("fakepkg_clid.msg")
    fake.Thing = int  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "fakepkg_clid.msg", fake)
    with pytest.raises(SignalError, match="fakepkg_clid/msg/Thing is not a ROS message type"):
        message_class("fakepkg_clid/msg/Thing")
    assert message_class(JS) is JointState


def test_stamped_types() -> None:
    assert bind("/js:position[0]", JS).stamped
    assert bind("/odom:twist.twist.angular.z", ODOM).stamped
    assert not bind("/x:data[1]", FMA).stamped
    assert not bind("/v:angular.z", "geometry_msgs/msg/Twist").stamped


# -- the messages -------------------------------------------------------------------------------


def joint_state(names: list[str], values: list[float]) -> JointState:
    m = JointState()
    m.name = names
    m.velocity = values
    return m


def test_element_missing_in_a_message_refused() -> None:
    b = bind("/js:velocity[wrist]", JS, "y_signal")
    with pytest.raises(SignalError) as err:
        b.get(joint_state(["shoulder", "elbow"], [1.0, 2.0]))
    assert str(err.value) == ("signal '/js:velocity[wrist]': velocity[wrist]: no element named "
                              "'wrist' (name has ['shoulder', 'elbow'])")  # fmt: skip
    b = bind("/js:velocity[elbow]", JS)
    with pytest.raises(SignalError, match=r"velocity\[elbow\]: velocity has only 1 values for 2 "
                       "names"):  # fmt: skip
        b.get(joint_state(["shoulder", "elbow"], [1.0]))
    b = bind("/x:data[3]", FMA)
    with pytest.raises(SignalError, match=r"data\[3\]: the message has only 2 values"):
        b.get(Float64MultiArray(data=[1.0, 2.0]))


def test_integer_field_refuses_a_non_finite_value_and_rounds() -> None:
    b = bind("/i:data", "std_msgs/msg/Int32")
    m = Int32()
    with pytest.raises(SignalError, match="cannot write nan to an integer field"):
        b.set(m, math.nan)
    b.set(m, 2.6)
    assert m.data == 3 and b.get(m) == 3.0


def test_ensure_keeps_empty_arrays_empty() -> None:
    """An empty JointState array (not given) is not grown with a name added for another."""
    b = bind("/js:effort[elbow]", JS)
    m = JointState(name=["shoulder"], position=[1.0])
    b.ensure(m)
    assert list(m.name) == ["shoulder", "elbow"] and list(m.position) == [1.0, 0.0]
    assert list(m.velocity) == [] and list(m.effort) == [0.0, 0.0]


def test_ensure_refuses_what_a_bounded_sequence_cannot_hold() -> None:
    b = bind("/s:dimensions[5]", "shape_msgs/msg/SolidPrimitive")
    with pytest.raises(SignalError, match="dimensions holds at most 3 values"):
        b.ensure(b.msg_class())
    b = bind("/s:dimensions[2]", "shape_msgs/msg/SolidPrimitive")
    m = b.ensure(b.msg_class())
    b.set(m, 4.5)
    assert list(m.dimensions) == [0.0, 0.0, 4.5]


# -- properties ---------------------------------------------------------------------------------

SPEC_ALPHABET = "/:._[]@ abcxyz019ABJoint_sm"


@pytest.mark.property
@given(text=st.text(SPEC_ALPHABET, max_size=40) | st.from_regex(
    r"\A/?[a-z]{1,4}(/[a-z]{1,3})?:[a-z]{1,5}(\[[a-z0-9]{1,3}\])?(\.[a-z]{1,4})?"
    r"(@[a-z_]{1,8}/msg/[A-Z][a-z]{0,6})?\Z"))  # fmt: skip
def test_random_spec_texts_parse_or_are_refused(text: str) -> None:
    """Any text: a SignalSpec, or a SignalError naming it; bound against three types, a
    BoundSignal or a SignalError — never another exception."""
    try:
        spec = parse_spec(text, "y_signal")
    except SignalError as exc:
        assert "y_signal" in str(exc) and "\n" not in str(exc)
        return
    assert spec.text == text.strip()
    for type_name in (JS, FMA, ODOM):
        try:
            b = bind(spec, type_name)
        except SignalError as exc:
            assert spec.text in str(exc)
            continue
        assert b.value_type


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
names = st.lists(st.text("abcdefgh_", min_size=1, max_size=6), min_size=1, max_size=6,
                 unique=True)  # fmt: skip


@pytest.mark.property
@given(data=st.data(), values=st.lists(finite, min_size=1, max_size=20))
def test_get_reads_a_float64_multiarray_element(data: st.DataObject, values: list[float]) -> None:
    i = data.draw(st.integers(0, len(values) - 1))
    b = bind(f"/cmd:data[{i}]", FMA)
    assert b.get(Float64MultiArray(data=values)) == values[i]


@pytest.mark.property
@given(data=st.data(), joints=names)
def test_get_reads_a_joint_by_name(data: st.DataObject, joints: list[str]) -> None:
    field = data.draw(st.sampled_from(["position", "velocity", "effort"]))
    vals = {f: data.draw(st.lists(finite, min_size=len(joints), max_size=len(joints)))
            for f in ("position", "velocity", "effort")}  # fmt: skip
    m = JointState(name=joints, **vals)
    j = data.draw(st.sampled_from(joints))
    b = bind(f"/joint_states:{field}[{j}]", JS)
    assert b.get(m) == vals[field][joints.index(j)]


@pytest.mark.property
@given(data=st.data(), v=finite, d=st.floats(-1e6, 1e6))
def test_set_add_ensure_round_trip(data: st.DataObject, v: float, d: float) -> None:
    """ensure makes the path exist in an empty message (extending JointState's parallel arrays
    together), set writes v, get reads v, add d reads v + d; the other elements are
    untouched."""
    spec, type_name = data.draw(st.sampled_from([
        ("/js:effort[elbow]", JS), ("/js:position[wrist]", JS), ("/cmd:data[3]", FMA),
        ("/odom:twist.twist.angular.z", ODOM), ("/odom:pose.covariance[35]", ODOM),
        ("/v:linear.x", "geometry_msgs/msg/Twist"),
    ]))  # fmt: skip
    b = bind(spec, type_name)
    msg = b.msg_class()
    if type_name == JS:
        msg.name = ["shoulder"]
        msg.position, msg.velocity, msg.effort = [1.0], [2.0], [3.0]
    b.ensure(msg)
    b.ensure(msg)  # idempotent
    b.set(msg, v)
    assert b.get(msg) == v
    b.add(msg, d)
    assert b.get(msg) == v + d
    if type_name == JS:  # the arrays JointState keeps parallel to name grew together
        assert list(msg.name) == ["shoulder", b.spec.path[0].name]
        assert (msg.position[0], msg.velocity[0], msg.effort[0]) == (1.0, 2.0, 3.0)
        assert len(msg.position) == len(msg.velocity) == len(msg.effort) == 2
    if type_name == FMA:
        assert list(msg.data[:3]) == [0.0, 0.0, 0.0]
    if type_name == ODOM:
        assert isinstance(msg, Odometry)
