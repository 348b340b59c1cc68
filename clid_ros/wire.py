"""The wire format of clid_ros: topic names, channel names, QoS, and the message codecs.

One module for what goes over DDS and into recordings, shared by the nodes, the recorder, the
player, the bag reader, the monitor and the launcher. It imports nothing from ROS, so a
recording can be read without rclpy: QoS profiles are plain data here (:class:`Qos`);
``clid_ros.nodes.common`` turns them into rclpy profiles and ``clid_ros.bag.qos`` writes them
as rosbag2's ``offered_qos_profiles``.

Loop signals are ``sensor_msgs/msg/JointState``: ``header.stamp`` = sample time (integer
nanoseconds at this boundary), ``name`` = channel names, ``position`` = values. Messages are
XCDR1 little-endian CDR, as ROS 2 serialises them: a 4-byte encapsulation header
(``00 01 00 00``), then the fields, each primitive aligned to its size relative to the end of
that header. The encoders give bytes that rclpy's ``deserialize_message`` reads back as the
message (tested), the decoder gives what rclpy's and mcap-ros2-support's deserialisers give.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from .core.errors import ClidError

# -- topics (relative names: a namespace or remapping moves them) -------------------------------
TOPIC_Y = "clid/y"  #: plant output, JointState :data:`Y_CHANNELS`
TOPIC_U = "clid/u"  #: controller answer, JointState :data:`U_CHANNELS`
TOPIC_X = "clid/excitation"  #: excitation, JointState :data:`X_CHANNELS`
TOPIC_CONTROLLER = "clid/controller/description"  #: String (JSON), latched
ESTIMATOR_NS = "clid/estimator"
#: JointState: name = parameter names, position = θ̂, velocity = standard deviations
TOPIC_MODEL = ESTIMATOR_NS + "/model"
TOPIC_THETA = ESTIMATOR_NS + "/theta"  #: Float64MultiArray, layout label "theta:a1,a2,…"
TOPIC_PREDICTION = ESTIMATOR_NS + "/prediction"  #: JointState :data:`PREDICTION_CHANNELS`
TOPIC_VALIDATION = ESTIMATOR_NS + "/validation"  #: JointState of the numeric validation values
TOPIC_RESULT = ESTIMATOR_NS + "/result"  #: String (JSON, as ``clid identify --json``), latched
#: String (JSON: the designer's iterations, :meth:`clid_ros.core.iteration.Iteration.as_dict`),
#: latched (issue 13)
TOPIC_DESIGNER = "clid/designer/iteration"
TOPIC_STATUS = "clid/status"  #: String (JSON) progress per node: ``clid/status/<node>``
TOPIC_DIAGNOSTICS = "/diagnostics"


def status_topic(node: str) -> str:
    """``clid/status/<node>``: the node's progress (String JSON, latched)."""
    return f"{TOPIC_STATUS}/{node}"


def absolute(topic: str) -> str:
    """The topic's name in the root namespace (as recorded): ``clid/y`` → ``/clid/y``."""
    return topic if topic.startswith("/") else "/" + topic


# -- channel names ------------------------------------------------------------------------------
#: plant output ``y(t)``, the input the plant applied over the period that ended at ``t``
#: (``u(t − T)``, the answer to the previous measurement, or — that answer being late — an
#: older answer that came late or the previous input held), and ``held`` (1.0 when it was one
#: of those, else 0.0)
Y_CHANNELS = ("y", "u_applied", "held")
#: plant input, controller output, reference, excitation, and the measurement answered with
#: what came with it (so an estimator can take all of it from here and spare itself a
#: subscription)
U_CHANNELS = ("u", "u_c", "r", "x", "y", "u_applied", "held")
X_CHANNELS = ("x",)
PREDICTION_CHANNELS = ("yhat", "eps0")  #: a-posteriori prediction, a-priori error

# -- message types ------------------------------------------------------------------------------
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"


# -- QoS as data --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Qos:
    """A QoS profile as plain data. Policies carry rmw's names in lower case (what rosbag2
    writes: ``keep_last``, ``reliable``, ``transient_local``, ``system_default`` …); durations are
    integer nanoseconds, 0 = the default (infinite)."""

    depth: int
    history: str = "keep_last"
    reliability: str = "reliable"
    durability: str = "volatile"
    liveliness: str = "system_default"
    deadline_ns: int = 0
    lifespan_ns: int = 0
    liveliness_lease_duration_ns: int = 0
    avoid_ros_namespace_conventions: bool = False


#: the loop signals: reliable, deep queue so nothing is dropped while a subscriber is busy
LOOP_QOS = Qos(depth=10000)
#: descriptions, status and final results: latched (late joiners get the last one)
LATCHED_QOS = Qos(depth=1, durability="transient_local")
#: estimator outputs for live plots (deep: a slow monitor or recorder still gets every sample
#: of a fast lock-step run)
OUTPUT_QOS = Qos(depth=10000)
#: ``/diagnostics`` (rclpy's default profile with depth 10)
DIAGNOSTICS_QOS = Qos(depth=10)
#: the monitor's subscriptions to the estimator's outputs
MONITOR_QOS = Qos(depth=100)


@dataclass(frozen=True)
class TopicSpec:
    """A clid topic: its relative name, message type and the QoS its publisher offers."""

    name: str
    type_name: str
    qos: Qos


#: every topic a clid loop publishes, in recording order (the recorder's default set)
TOPICS = (
    TopicSpec(TOPIC_Y, JOINT_STATE, LOOP_QOS),
    TopicSpec(TOPIC_U, JOINT_STATE, LOOP_QOS),
    TopicSpec(TOPIC_X, JOINT_STATE, LOOP_QOS),
    TopicSpec(TOPIC_CONTROLLER, STRING, LATCHED_QOS),
    TopicSpec(TOPIC_MODEL, JOINT_STATE, OUTPUT_QOS),
    TopicSpec(TOPIC_THETA, FLOAT64_MULTI_ARRAY, OUTPUT_QOS),
    TopicSpec(TOPIC_PREDICTION, JOINT_STATE, OUTPUT_QOS),
    TopicSpec(TOPIC_VALIDATION, JOINT_STATE, OUTPUT_QOS),
    TopicSpec(TOPIC_RESULT, STRING, LATCHED_QOS),
    TopicSpec(TOPIC_DESIGNER, STRING, LATCHED_QOS),
    TopicSpec(TOPIC_DIAGNOSTICS, DIAGNOSTIC_ARRAY, DIAGNOSTICS_QOS),
)
#: message types whose first field is a ``std_msgs/Header`` (their stamp is the sample time)
STAMPED_TYPES = frozenset({JOINT_STATE, DIAGNOSTIC_ARRAY})


# -- CDR ----------------------------------------------------------------------------------------
class WireError(ClidError):
    """Bytes that are not the message they claim to be (the message names the type)."""


_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_CDR_LE = b"\x00\x01\x00\x00"


def _stamp(sec: int, nsec: int) -> int:
    return sec * 1_000_000_000 + nsec


def header_stamp_ns(data: bytes) -> int | None:
    """Stamp of a message whose first field is ``std_msgs/Header`` (CDR offset 4), or None
    when the message is too short to hold one."""
    if len(data) < 12:
        return None
    return _stamp(*_TIME.unpack_from(data, 4))


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[1] != 1:
            raise WireError("not little-endian CDR (bad encapsulation header)")
        self.buf = buf
        self.pos = 4

    def align(self, n: int) -> None:
        off = (self.pos - 4) % n
        if off:
            self.pos += n - off

    def u32(self) -> int:
        self.align(4)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        s = self.buf[self.pos : self.pos + n - 1].decode("utf-8")
        self.pos += n
        return s

    def f64_seq(self) -> tuple[float, ...]:
        n = self.u32()
        if n == 0:
            return ()
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.buf):
            raise WireError("truncated float64 sequence")
        out = struct.unpack_from(f"<{n}d", self.buf, self.pos)
        self.pos = end
        return out


def _parse_joint_state(
    buf: bytes, *, velocity: bool = True
) -> tuple[int, list[str], tuple[float, ...], tuple[float, ...]]:
    """Field by field: ``(stamp_ns, name, position, velocity)`` (effort is not read; nor is
    velocity unless ``velocity``: what :meth:`JointStateDecoder.decode` reads, so that its
    fast path and this one accept the same bytes)."""
    try:
        c = _Cursor(buf)
        sec, nsec = _TIME.unpack_from(buf, c.pos)
        c.pos += 8
        c.string()  # frame_id
        names = [c.string() for _ in range(c.u32())]
        position = c.f64_seq()
        vel = c.f64_seq() if velocity else ()
    except (struct.error, UnicodeDecodeError, ValueError, WireError) as exc:
        raise WireError(f"corrupt JointState message ({exc})") from exc
    return _stamp(sec, nsec), names, position, vel


def _positions_layout(buf: bytes) -> tuple[tuple[tuple[int, bytes], ...], int, int] | None:
    """``(key, offset of the first position, number of positions)`` of a well-formed
    JointState, or None; the key lists ``(offset, bytes)`` of every field between the stamp and
    the positions (frame_id, names, counts), adjacent fields merged, padding left out."""
    spans: list[list[int]] = []
    try:
        c = _Cursor(buf)
        c.pos = 12  # after the stamp

        def field(read: Callable[[], object]) -> object:
            c.align(4)
            start = c.pos
            value = read()
            if spans and spans[-1][1] == start:
                spans[-1][1] = c.pos
            else:
                spans.append([start, c.pos])
            return value

        field(c.string)  # frame_id
        for _ in range(int(field(c.u32))):  # type: ignore[call-overload]
            field(c.string)
        n = int(field(c.u32))  # type: ignore[call-overload]
        if n:
            c.align(8)
    except (struct.error, UnicodeDecodeError, WireError):
        return None
    key = tuple((a, bytes(buf[a:b])) for a, b in spans)
    return key, c.pos, n


class JointStateDecoder:
    """``sensor_msgs/msg/JointState`` bytes → stamp, names, positions (and velocities), fast
    when layouts repeat.

    The messages of one topic share their structure: frame_id, names, the position count. The
    first message of each layout is decoded field by field, and the byte ranges of those fields
    (not the alignment padding, which serialisers may leave uninitialised) become its key: a
    later message whose bytes agree on every range is read with one ``struct.unpack_from``
    (≈1 µs instead of ≈10). A message with a new layout takes the full path; the result is the
    same either way. Up to 16 layouts are kept (a node's topics, a recording's loop topics).

    Raises :class:`WireError` (one line) for bytes that are not a JointState.
    """

    __slots__ = ("_layouts",)

    MAX_LAYOUTS = 16

    def __init__(self) -> None:
        #: ([(offset, bytes)] to match, offset of the positions, names, struct of them)
        self._layouts: list[
            tuple[tuple[tuple[int, bytes], ...], int, tuple[str, ...], struct.Struct]
        ] = []

    @property
    def layouts(
        self,
    ) -> tuple[tuple[tuple[tuple[int, bytes], ...], int, tuple[str, ...], struct.Struct], ...]:
        """The layouts learned so far, read only: ``(key ranges, positions offset, names,
        struct of the positions)`` each (``bag/fastcdr.py`` decodes whole chunks with them)."""
        return tuple(self._layouts)

    def decode(self, buf: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...]]:
        """``(stamp_ns, names, positions)``."""
        if buf.startswith(_CDR_LE):
            for key, off, names, vals in self._layouts:
                if len(buf) >= off + vals.size and all(buf.startswith(b, o) for o, b in key):
                    return _stamp(*_TIME.unpack_from(buf, 4)), names, vals.unpack_from(buf, off)
        stamp, names_l, pos, _ = _parse_joint_state(buf, velocity=False)
        names = tuple(names_l)
        if len(self._layouts) < self.MAX_LAYOUTS:
            layout = _positions_layout(buf)
            if layout is not None and layout[2] == len(pos):
                key, off, n = layout
                self._layouts.append((key, off, names, struct.Struct(f"<{n}d")))
        return stamp, names, pos

    def decode_with_velocity(
        self, buf: bytes
    ) -> tuple[int, tuple[str, ...], tuple[float, ...], tuple[float, ...]]:
        """``(stamp_ns, names, positions, velocities)`` (the estimate on ``clid/estimator/model``
        carries its standard deviations as velocities)."""
        stamp, names, pos, vel = _parse_joint_state(bytes(buf))
        return stamp, tuple(names), pos, vel

    def channels(self, buf: bytes) -> tuple[int, dict[str, float]]:
        """``(stamp_ns, {name: position})``; a repeated name keeps its last value, names
        without a value (more names than positions) are left out."""
        stamp, names, pos = self.decode(bytes(buf))
        return stamp, dict(zip(names, pos, strict=False))


def decode_string(buf: bytes) -> str:
    """``std_msgs/msg/String`` → its text."""
    try:
        return _Cursor(buf).string()
    except (struct.error, UnicodeDecodeError) as exc:
        raise WireError(f"corrupt String message ({exc})") from exc


def _pad(body: bytearray, n: int) -> None:
    while len(body) % n:
        body += b"\x00"


def _cdr_string(body: bytearray, text: str) -> None:
    raw = text.encode() + b"\x00"
    _pad(body, 4)
    body += _U32.pack(len(raw)) + raw


class JointStateEncoder:
    """Serialise ``sensor_msgs/msg/JointState`` samples with fixed channel names, fast.

    The bytes are the CDR of a JointState with ``frame_id = ""``, the given names, the positions,
    the velocities if ``with_velocity`` (else empty) and empty effort — rclpy's
    ``deserialize_message`` gives that message back (tested; rclpy's own serialiser appends a few
    padding bytes that carry nothing) — so a publisher can send them as a serialised message
    without building a message object (≈1 µs instead of ≈19).
    """

    def __init__(self, names: Sequence[str], *, with_velocity: bool = False) -> None:
        self.names = list(names)
        n = len(self.names)
        # layout after the 4-byte encapsulation header (offsets relative to its end):
        # stamp (8) | frame_id "" (4 + 1, padded to 4) | names | position count (4) [pad to 8]
        # | doubles | velocity count (4) [pad to 8 | doubles] | effort count (4)
        body = bytearray(b"\x00" * 8)  # stamp placeholder
        _cdr_string(body, "")  # frame_id
        _pad(body, 4)
        body += _U32.pack(n)
        for name in self.names:
            _cdr_string(body, name)
        _pad(body, 4)
        body += _U32.pack(n)
        _pad(body, 8)
        self._prefix = _CDR_LE + bytes(body[8:])
        self.with_velocity = with_velocity
        # the doubles end 8-aligned: the velocity count is followed by 4 bytes of padding
        self._values = struct.Struct(f"<{n}d")
        self._mid = _U32.pack(n) + b"\x00" * 4 if with_velocity and n else _U32.pack(0)
        self._tail = _U32.pack(0)

    def encode(
        self, stamp_ns: int, values: Sequence[float],
        velocity: Sequence[float] | None = None,
    ) -> bytes:  # fmt: skip
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        parts = [self._prefix[:4], _TIME.pack(sec, nsec), self._prefix[4:],
                 self._values.pack(*values), self._mid]  # fmt: skip
        if self.with_velocity:
            if velocity is None:
                raise ValueError("this encoder writes velocities: pass velocity=")
            if self.names:
                parts.append(self._values.pack(*velocity))
        parts.append(self._tail)
        return b"".join(parts)


class Float64MultiArrayEncoder:
    """Serialise ``std_msgs/msg/Float64MultiArray`` with one fixed layout dimension ``label``
    (size = stride = the number of values) and ``data_offset = 0``, like
    :class:`JointStateEncoder` (tested against rclpy's ``deserialize_message``)."""

    def __init__(self, label: str, size: int) -> None:
        body = bytearray()
        body += _U32.pack(1)  # layout.dim: one MultiArrayDimension
        _cdr_string(body, label)
        _pad(body, 4)
        body += _U32.pack(size) + _U32.pack(size)  # size, stride
        body += _U32.pack(0)  # data_offset
        body += _U32.pack(size)  # data count
        if size:
            _pad(body, 8)
        self.size = size
        self._prefix = _CDR_LE + bytes(body)
        self._values = struct.Struct(f"<{size}d")

    def encode(self, values: Sequence[float]) -> bytes:
        return self._prefix + self._values.pack(*values)
