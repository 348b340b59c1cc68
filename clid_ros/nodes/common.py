"""What every clid_ros node shares: topic names, QoS, sample messages, parameters, main().

Sample messages are ``sensor_msgs/JointState``: ``header.stamp`` = sample time, ``name`` = channel
names, ``position`` = values (README, "Topics"). Stamps cross the ROS boundary as integer
nanoseconds.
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
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..bag.cdr import JointStateEncoder, joint_state

# -- topics (relative names: a namespace or remapping moves them) -------------------------------
TOPIC_Y = "clid/y"  # plant output:      JointState name ["y"]
TOPIC_U = "clid/u"  # controller answer: JointState name ["u", "u_c", "r", "x"]
TOPIC_X = "clid/excitation"  # excitation:  JointState name ["x"]
TOPIC_CONTROLLER = "clid/controller/description"  # String (JSON), transient local
TOPIC_MODEL = "clid/estimator/model"  # JointState: name = parameter names, position = θ̂,
#                                       velocity = standard deviations
TOPIC_THETA = "clid/estimator/theta"  # Float64MultiArray, layout label "theta:a1,a2,…"
TOPIC_PREDICTION = "clid/estimator/prediction"  # JointState ["yhat", "eps0"]
TOPIC_VALIDATION = "clid/estimator/validation"  # JointState of the numeric validation values
TOPIC_RESULT = "clid/estimator/result"  # String (JSON, same shape as `clid identify --json`)
TOPIC_STATUS = "clid/status"  # String (JSON) progress/state of plant and estimator
TOPIC_DIAGNOSTICS = "/diagnostics"

MODES = ("lockstep", "realtime")

#: the loop signals: reliable, deep queue so nothing is dropped while a subscriber is busy
LOOP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: descriptions and final results: latched (late joiners get the last one)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: estimator outputs for live plots (deep: a slow monitor or recorder still gets every sample
#: of a fast lock-step run)
OUTPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE
)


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


_ENCODERS: dict[tuple[str, ...], JointStateEncoder] = {}


def encode_sample(stamp_ns: int, names: Sequence[str], values: Sequence[float]) -> bytes:
    """Serialised JointState sample (publish it as is): ~1 µs instead of building a message."""
    key = tuple(names)
    enc = _ENCODERS.get(key)
    if enc is None:
        enc = _ENCODERS[key] = JointStateEncoder(list(key))
    return enc.encode(stamp_ns, [float(v) for v in values])


def decode_sample(data: bytes) -> tuple[int, dict[str, float]]:
    """``(stamp_ns, {name: value})`` of a serialised JointState (raw subscription)."""
    stamp, names, pos, _ = joint_state(bytes(data))
    return stamp, dict(zip(names, pos.tolist(), strict=False))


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
