"""What every clid_ros node shares: the wire names as rclpy objects, parameters, main().

Topic and channel names, QoS and the message codecs are :mod:`clid_ros.wire` (no ROS import);
this module turns its QoS data into rclpy profiles (:func:`qos_profile`) and back
(:func:`qos_data`). Stamps cross the ROS boundary as integer nanoseconds.
"""

from __future__ import annotations

import json
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.duration import Duration
from rclpy.exceptions import InvalidParameterValueException, ParameterNotDeclaredException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import wire
from ..wire import (  # noqa: F401 - the topic names every node module uses as c.TOPIC_*
    TOPIC_CONTROLLER,
    TOPIC_DIAGNOSTICS,
    TOPIC_MODEL,
    TOPIC_PREDICTION,
    TOPIC_RESULT,
    TOPIC_STATUS,
    TOPIC_THETA,
    TOPIC_U,
    TOPIC_VALIDATION,
    TOPIC_X,
    TOPIC_Y,
)

MODES = ("lockstep", "realtime")

_POLICIES: tuple[tuple[str, Any], ...] = (
    ("history", HistoryPolicy),
    ("reliability", ReliabilityPolicy),
    ("durability", DurabilityPolicy),
    ("liveliness", LivelinessPolicy),
)
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


def qos_profile(q: wire.Qos) -> QoSProfile:
    """The rclpy profile of a :class:`clid_ros.wire.Qos`."""
    kw: dict[str, Any] = {name: enum[getattr(q, name).upper()] for name, enum in _POLICIES}
    for name in _DURATIONS:
        kw[name] = Duration(nanoseconds=getattr(q, name + "_ns"))
    kw["avoid_ros_namespace_conventions"] = q.avoid_ros_namespace_conventions
    return QoSProfile(depth=q.depth, **kw)


def qos_data(profile: QoSProfile) -> wire.Qos:
    """A rclpy profile (e.g. of a publisher found in the graph) as :class:`clid_ros.wire.Qos`;
    a policy value rclpy has no name for is ``unknown``."""
    kw: dict[str, Any] = {}
    for name, enum in _POLICIES:
        try:
            kw[name] = enum(int(getattr(profile, name))).name.lower()
        except ValueError:
            kw[name] = "unknown"
    for name in _DURATIONS:
        kw[name + "_ns"] = int(getattr(profile, name).nanoseconds)
    return wire.Qos(depth=int(profile.depth),
                    avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
                    **kw)  # fmt: skip


LOOP_QOS = qos_profile(wire.LOOP_QOS)
LATCHED_QOS = qos_profile(wire.LATCHED_QOS)
OUTPUT_QOS = qos_profile(wire.OUTPUT_QOS)
DIAGNOSTICS_QOS = qos_profile(wire.DIAGNOSTICS_QOS)


def stamp_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    t = Time()
    t.sec, t.nanosec = divmod(int(ns), 1_000_000_000)
    return t


def seconds_to_ns(seconds: float) -> int:
    return round(seconds * 1e9)


def seconds_to_duration(seconds: float) -> Duration:
    return Duration(nanoseconds=seconds_to_ns(seconds))


def sample_msg(stamp_ns: int, names: Sequence[str], values: Sequence[float]) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in values]
    return msg


_ENCODERS: dict[tuple[str, ...], wire.JointStateEncoder] = {}
_DECODER = wire.JointStateDecoder()


def encode_sample(stamp_ns: int, names: Sequence[str], values: Sequence[float]) -> bytes:
    """Serialised JointState sample (publish it as is), for publishers whose channel names
    change; a node with fixed channels keeps its own :class:`clid_ros.wire.JointStateEncoder`."""
    key = tuple(names)
    enc = _ENCODERS.get(key)
    if enc is None:
        enc = _ENCODERS[key] = wire.JointStateEncoder(key)
    return enc.encode(stamp_ns, [float(v) for v in values])


def decode_sample(data: bytes) -> tuple[int, dict[str, float]]:
    """``(stamp_ns, {name: value})`` of a serialised JointState (raw subscription), by the one
    decoder of :mod:`clid_ros.wire`."""
    return _DECODER.channels(data)


def json_msg(obj: Any) -> String:
    m = String()
    m.data = json.dumps(obj)
    return m


# -- parameters ---------------------------------------------------------------------------------


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    read_only: bool = False,
    float_range: tuple[float, float] | None = None,
    int_range: tuple[int, int] | None = None,
    type_: int | None = None,
) -> Any:
    """Declare a parameter with a descriptor (range, read-only) and return its value.

    ``type_`` (a ``ParameterType``) makes the type explicit where the default could mislead
    (an int default for a double, ``[]`` for an array).
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if float_range is not None:
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(float_range[0]), to_value=float(float_range[1]))
        ]
    if int_range is not None:
        desc.integer_range = [
            IntegerRange(from_value=int(int_range[0]), to_value=int(int_range[1]), step=1)
        ]
    if type_ is not None:
        desc.type = type_
    if default is None:
        # statically typed, no value unless the user sets one (.value is then None)
        if type_ is None:
            raise ValueError(f"parameter {name}: a None default needs type_")
        ptype = {DOUBLE: Parameter.Type.DOUBLE, DOUBLE_ARRAY: Parameter.Type.DOUBLE_ARRAY,
                 STRING: Parameter.Type.STRING, INTEGER: Parameter.Type.INTEGER,
                 STRING_ARRAY: Parameter.Type.STRING_ARRAY}[type_]  # fmt: skip
        return node.declare_parameter(name, ptype, desc).value
    return node.declare_parameter(name, default, desc).value


DOUBLE = ParameterType.PARAMETER_DOUBLE
DOUBLE_ARRAY = ParameterType.PARAMETER_DOUBLE_ARRAY
STRING = ParameterType.PARAMETER_STRING
INTEGER = ParameterType.PARAMETER_INTEGER
STRING_ARRAY = ParameterType.PARAMETER_STRING_ARRAY


def reject(reason: str) -> SetParametersResult:
    return SetParametersResult(successful=False, reason=reason)


def accept() -> SetParametersResult:
    return SetParametersResult(successful=True)


# -- main ---------------------------------------------------------------------------------------


def make_executor() -> Any:
    """rclpy's C++ events executor (single-threaded, several times less overhead per callback
    than the Python ``SingleThreadedExecutor``) where it exists; ``CLID_ROS_EXECUTOR=single``
    selects the Python one."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("CLID_ROS_EXECUTOR", "events") != "single":
        try:
            from rclpy.experimental.events_executor import EventsExecutor

            return EventsExecutor()
        except (ImportError, AttributeError):
            pass
    return SingleThreadedExecutor()


def apply_realtime_priority(node: Node) -> str | None:
    """Declare the read-only ``realtime_priority`` parameter (0 = default scheduling, 1..98 =
    ``SCHED_FIFO`` at that priority, see :mod:`clid_ros.runtime.sched`) and apply it to the
    process. Returns ``None`` or the reason it could not be applied."""
    from ..runtime import sched

    prio = declare(node, "realtime_priority", 0,
                   "0 = default scheduling; 1..98 = SCHED_FIFO at this priority for every "
                   "thread of the node (needs CAP_SYS_NICE or an rtprio limit)",
                   read_only=True, int_range=(0, sched.MAX_PRIORITY))  # fmt: skip
    reason = sched.set_fifo_priority(int(prio))
    if reason is None and prio:
        node.get_logger().info(f"SCHED_FIFO priority {prio} for every thread")
    return reason


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Jazzy's shutdown idiom (demo_nodes_py talker): spin until Ctrl-C or an external shutdown.

    The node may stop itself by calling ``rclpy.try_shutdown()`` or by setting ``node.done``.
    Returns the node's ``exit_code`` attribute (0 by default).
    """
    from ..core.errors import ClidError

    rclpy.init(args=None if args is None else list(args))
    # Ctrl-C / SIGTERM: ask the spin loop below to stop after the callback in progress (a
    # KeyboardInterrupt raised inside a callback would be logged by the executor as an error)
    stop = {"requested": False}

    def request_stop(signum: int, frame: object) -> None:
        stop["requested"] = True

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    node: Node | None = None
    code = 0
    try:
        # the executor first: its import and set-up must not delay the first callbacks once the
        # node's subscriptions exist
        executor = make_executor()
        try:
            node = factory()
            reason = apply_realtime_priority(node)
        except (ClidError, ParameterNotDeclaredException, InvalidParameterValueException) as exc:
            print(f"[FATAL] {factory.__name__}: {exc}", file=sys.stderr)
            return 2
        if reason is not None:
            node.get_logger().warning(reason + ": running under the default policy")
        executor.add_node(node)
        while rclpy.ok() and not stop["requested"] and not getattr(node, "done", False):
            executor.spin_once(timeout_sec=0.1)
        code = int(getattr(node, "exit_code", 0))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
