"""The wire module: its codecs against rclpy's serialiser, its QoS data against rclpy's
profiles and rosbag2's format, and its import without ROS."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from clid_ros import wire
from clid_ros.bag.qos import profile_dict
from clid_ros.nodes import common as c


def test_wire_imports_no_ros() -> None:
    code = ("import sys; import clid_ros.wire, clid_ros.bag.qos; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'sensor_msgs', 'std_msgs', 'numpy')))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# -- encoders: rclpy's deserialiser reads them back ---------------------------------------------


@pytest.mark.parametrize("names", [["y"], ["x"], list(wire.U_CHANNELS), ["a1", "b10"]])
def test_joint_state_encoder_round_trips_through_rclpy(names: list[str]) -> None:
    rng = np.random.default_rng(len(names))
    enc = wire.JointStateEncoder(names)
    dec = wire.JointStateDecoder()
    for _ in range(50):
        stamp = int(rng.integers(0, 2**60))  # builtin_interfaces/Time: int32 seconds
        vals = rng.normal(size=len(names)) * 10.0 ** rng.integers(-20, 20)
        vals[rng.integers(len(names))] = rng.choice([math.nan, math.inf, -0.0, 1e308])
        data = enc.encode(stamp, vals.tolist())
        msg = deserialize_message(data, JointState)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
        assert list(msg.name) == names and msg.header.frame_id == ""
        assert np.array_equal(np.asarray(msg.position), vals, equal_nan=True)
        assert len(msg.velocity) == 0 and len(msg.effort) == 0
        s2, n2, p2 = dec.decode(data)
        assert s2 == stamp and list(n2) == names and np.array_equal(p2, vals, equal_nan=True)


@pytest.mark.parametrize("names", [[], ["a1"], ["a1", "a2", "b1", "b2"], ["c1", "b10", "a3"]])
def test_joint_state_encoder_with_velocity_round_trips_through_rclpy(names: list[str]) -> None:
    rng = np.random.default_rng(7 + len(names))
    enc = wire.JointStateEncoder(names, with_velocity=True)
    for _ in range(30):
        stamp = int(rng.integers(0, 2**60))
        pos, vel = rng.normal(size=len(names)), np.abs(rng.normal(size=len(names)))
        data = enc.encode(stamp, pos.tolist(), vel.tolist())
        msg = deserialize_message(data, JointState)
        assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
        assert list(msg.name) == names
        assert np.array_equal(np.asarray(msg.position), pos)
        assert np.array_equal(np.asarray(msg.velocity), vel) and len(msg.effort) == 0
        assert wire.JointStateDecoder().decode_with_velocity(data) == (
            stamp, tuple(names), tuple(pos), tuple(vel))  # fmt: skip
    with pytest.raises(ValueError, match="velocity"):
        enc.encode(0, [0.0] * len(names))


@pytest.mark.parametrize("size", [0, 1, 4, 9])
def test_float64_multiarray_encoder_round_trips_through_rclpy(size: int) -> None:
    rng = np.random.default_rng(size)
    label = "theta:" + ",".join(f"p{i}" for i in range(size))
    enc = wire.Float64MultiArrayEncoder(label, size)
    vals = rng.normal(size=size) * 1e3
    msg = deserialize_message(enc.encode(vals.tolist()), Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [(label, size, size)]
    assert msg.layout.data_offset == 0
    assert np.array_equal(np.asarray(msg.data), vals)


def test_common_encode_sample_is_the_wire_encoder() -> None:
    names = ("yhat", "eps0")
    assert c.encode_sample(5, names, (1.0, 2.0)) == wire.JointStateEncoder(names).encode(
        5, (1.0, 2.0)
    )
    assert c.decode_sample(c.encode_sample(5, names, (1.0, 2.0))) == (
        5, {"yhat": 1.0, "eps0": 2.0})  # fmt: skip


# -- the one decoder: rclpy's serialiser writes, every path reads the same -----------------------


def rclpy_bytes(stamp: int, names: list[str], pos: list[float], frame: str = "",
                vel: list[float] | None = None) -> bytes:  # fmt: skip
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
    msg.header.frame_id = frame
    msg.name = names
    msg.position = pos
    if vel is not None:
        msg.velocity = vel
    return bytes(serialize_message(msg))


def test_layout_keyed_decoder_equals_rclpy_on_every_message() -> None:
    rng = np.random.default_rng(3)
    dec = wire.JointStateDecoder()
    msgs = []
    for k in range(3000):
        case = k % 6
        stamp = int(rng.integers(0, 2**60))
        if case == 0:  # our encoder (zero padding)
            msgs.append(wire.JointStateEncoder(["y"]).encode(stamp, [rng.normal()]))
        elif case == 1:  # rclpy's serialiser: padding bytes are left uninitialised
            msgs.append(rclpy_bytes(stamp, list(wire.U_CHANNELS), list(rng.normal(size=5))))
        elif case == 2:  # a frame id, velocities
            msgs.append(rclpy_bytes(stamp, ["y"], [rng.normal()], frame="plant",
                                    vel=[float(rng.normal())]))  # fmt: skip
        elif case == 3:  # names and positions of different lengths
            msgs.append(rclpy_bytes(stamp, ["a", "b"], [rng.normal()]))
        elif case == 4:  # same names, a different name length after them
            msgs.append(rclpy_bytes(stamp, ["y", "x" * int(rng.integers(1, 4))], [1.0, 2.0]))
        else:  # no positions at all
            msgs.append(rclpy_bytes(stamp, ["y"], []))
    for data in msgs:
        ref = deserialize_message(data, JointState)
        ref_stamp = ref.header.stamp.sec * 10**9 + ref.header.stamp.nanosec
        stamp, names, pos = dec.decode(data)
        assert stamp == ref_stamp
        assert list(names) == list(ref.name)
        assert np.array_equal(np.asarray(pos), np.asarray(ref.position))
        s2, n2, p2, v2 = dec.decode_with_velocity(data)
        assert (s2, n2, p2) == (stamp, names, pos)
        assert np.array_equal(np.asarray(v2), np.asarray(ref.velocity))
        s3, vals = dec.channels(data)
        assert s3 == stamp and vals == dict(zip(ref.name, ref.position, strict=False))
    assert 0 < len(dec._layouts) <= dec.MAX_LAYOUTS  # the fast path was taken


def test_decoders_refuse_bytes_that_are_not_the_message() -> None:
    good = wire.JointStateEncoder(list(wire.U_CHANNELS)).encode(7, [1.0] * len(wire.U_CHANNELS))
    dec = wire.JointStateDecoder()
    for bad in (b"", b"\x01\x00\x00\x00" + good[4:], good[:40], good[:-12]):
        with pytest.raises(wire.WireError, match=r"JointState|CDR"):
            dec.decode(bad)
    text = bytes(serialize_message(String(data='{"a": 1}')))
    assert wire.decode_string(text) == '{"a": 1}'
    with pytest.raises(wire.WireError, match="String"):
        wire.decode_string(text[:6])
    assert wire.header_stamp_ns(good) == 7 and wire.header_stamp_ns(good[:8]) is None


# -- QoS: the data, rclpy's profiles and rosbag2's YAML agree ------------------------------------


def test_qos_data_gives_the_rclpy_profiles() -> None:
    loop = c.qos_profile(wire.LOOP_QOS)
    assert (loop.history, loop.depth, loop.reliability, loop.durability) == (
        HistoryPolicy.KEEP_LAST, 10000, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE,
    )  # fmt: skip
    latched = c.qos_profile(wire.LATCHED_QOS)
    assert (latched.depth, latched.durability) == (1, DurabilityPolicy.TRANSIENT_LOCAL)
    # rclpy's own default profile with the depth of /diagnostics
    assert c.qos_profile(wire.DIAGNOSTICS_QOS) == QoSProfile(depth=10)
    for spec in wire.TOPICS:
        assert c.qos_data(c.qos_profile(spec.qos)) == spec.qos, spec.name
    odd = QoSProfile(depth=3, history=HistoryPolicy.KEEP_ALL,
                     reliability=ReliabilityPolicy.BEST_EFFORT,
                     liveliness=LivelinessPolicy.MANUAL_BY_TOPIC,
                     deadline=Duration(seconds=2, nanoseconds=5),
                     avoid_ros_namespace_conventions=True)  # fmt: skip
    assert c.qos_profile(c.qos_data(odd)) == odd


def test_qos_serialised_as_rosbag2_does() -> None:
    inf = {"sec": 9223372036, "nsec": 854775807}
    assert profile_dict(wire.LATCHED_QOS) == {
        "history": "keep_last", "depth": 1, "reliability": "reliable",
        "durability": "transient_local", "deadline": inf, "lifespan": inf,
        "liveliness": "system_default", "liveliness_lease_duration": inf,
        "avoid_ros_namespace_conventions": False,
    }  # fmt: skip
    odd = QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT,
                     liveliness=LivelinessPolicy.AUTOMATIC,
                     deadline=Duration(seconds=2, nanoseconds=5))  # fmt: skip
    d = profile_dict(c.qos_data(odd))
    assert d["deadline"] == {"sec": 2, "nsec": 5} and d["lifespan"] == inf
    assert (d["reliability"], d["liveliness"], d["depth"]) == ("best_effort", "automatic", 3)


def test_topic_table() -> None:
    names = [t.name for t in wire.TOPICS]
    assert len(set(names)) == len(names)
    assert wire.absolute(wire.TOPIC_Y) == "/clid/y" and wire.absolute("/diagnostics") == (
        "/diagnostics")  # fmt: skip
    assert wire.status_topic("plant") == "clid/status/plant"
    assert {wire.absolute(t.name) for t in wire.TOPICS if t.qos == wire.LATCHED_QOS} == {
        "/clid/controller/description", "/clid/estimator/result",
        "/clid/designer/iteration"}  # fmt: skip
