"""What every clid_ros node shares: the wire names as rclpy objects, parameters, main().

Topic and channel names, QoS and the message codecs are :mod:`clid_ros.wire` (no ROS import);
this module turns its QoS data into rclpy profiles (:func:`qos_profile`) and back
(:func:`qos_data`). Stamps cross the ROS boundary as integer nanoseconds.
"""

from __future__ import annotations

import copy
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.duration import Duration
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterNotDeclaredException,
)
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_service import ParameterService
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import settings, wire
from ..core.errors import ParameterError
from ..settings import Setting
from ..wire import (  # noqa: F401 - the topic names every node module uses as c.TOPIC_*
    TOPIC_CONTROLLER,
    TOPIC_DESIGNER,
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


class LogLimiter:
    """Log once per kind, then a rate: the first event of a kind is logged at once, later ones
    at most once per ``period`` seconds, with the number of events of that kind since the last
    line (a flood of 33,000 duplicates is a handful of lines; the counters on ``/diagnostics``
    keep the exact totals). :meth:`flush` (the diagnostics timer) logs what a period that has
    ended left unsaid, so a burst's count is reported even if no later event comes."""

    def __init__(self, emit: Callable[[str], None], period: float = 5.0,
                 clock: Callable[[], float] = time.monotonic) -> None:  # fmt: skip
        self.emit = emit
        self.period = period
        self.clock = clock
        #: kind -> [time of its last line, events not logged since, text of the last one]
        self._kinds: dict[str, list[Any]] = {}

    def __call__(self, kind: str, text: str) -> None:
        now = self.clock()
        st = self._kinds.get(kind)
        if st is None:
            self._kinds[kind] = [now, 0, text]
            self.emit(text)
            return
        st[1] += 1
        st[2] = text
        if now - st[0] >= self.period:
            self._say(st, now)

    def _say(self, st: list[Any], now: float) -> None:
        self.emit(f"{st[2]} [{st[1]} like it in the last {now - st[0]:.1f} s]")
        st[0], st[1] = now, 0

    def flush(self) -> None:
        now = self.clock()
        for st in self._kinds.values():
            if st[1] and now - st[0] >= self.period:
                self._say(st, now)


class LoopDecoder:
    """A node's decoder of loop samples (raw subscriptions): bytes that are no JointState are
    counted (:attr:`bad`), logged through ``warn`` (a :class:`LogLimiter`: once per topic, then
    at a rate) and dropped — never fatal (issue 11: a malformed message used to end the node
    with a traceback)."""

    def __init__(self, warn: LogLimiter) -> None:
        self.decoder = wire.JointStateDecoder()
        self.warn = warn
        self.bad = 0

    def channels(self, topic: str, data: bytes) -> tuple[int, dict[str, float]] | None:
        """``(stamp_ns, {name: value})``, or None for bytes that are no JointState."""
        try:
            return self.decoder.channels(data)
        except wire.WireError as exc:
            self.bad += 1
            self.warn(f"bad_message:{topic}", f"bad message on {topic} ({len(data)} bytes): "
                      f"{exc}: dropped (total {self.bad})")  # fmt: skip
            return None


def publish_diagnostic(node: Node, pub: Any, status: Any, values: Sequence[tuple[str, Any]]
                       ) -> None:  # fmt: skip
    """Publish one ``diagnostic_msgs/DiagnosticStatus`` (``status``) with ``values`` as its
    KeyValues (floats as ``%.10g``) in a DiagnosticArray stamped with the node's clock."""
    from diagnostic_msgs.msg import DiagnosticArray, KeyValue

    status.values = [KeyValue(key=k, value=f"{x:.10g}" if isinstance(x, float) else str(x))
                     for k, x in values]  # fmt: skip
    arr = DiagnosticArray()
    arr.header.stamp = node.get_clock().now().to_msg()
    arr.status = [status]
    pub.publish(arr)


def json_msg(obj: Any) -> String:
    m = String()
    m.data = json.dumps(obj)
    return m


# -- parameters ---------------------------------------------------------------------------------


# -- settings (clid_ros.settings) as ROS parameters ---------------------------------------------

_PARAM_TYPES = {"bool": Parameter.Type.BOOL, "int": Parameter.Type.INTEGER,
                "float": Parameter.Type.DOUBLE, "str": Parameter.Type.STRING,
                "float[]": Parameter.Type.DOUBLE_ARRAY,
                "str[]": Parameter.Type.STRING_ARRAY}  # fmt: skip
_NO_DEFAULT = object()
S = TypeVar("S")


def parameter_type(s: Setting) -> Parameter.Type:
    """The ROS parameter type of a setting."""
    return _PARAM_TYPES[s.type]


def descriptor(s: Setting) -> ParameterDescriptor:
    """The ParameterDescriptor of a setting: description, type, range, read-only (every
    setting that is not ``runtime``), choices as ``additional_constraints``."""
    desc = ParameterDescriptor(description=s.description, read_only=not s.runtime,
                               type=_PARAM_TYPES[s.type].value)  # fmt: skip
    rng = s.ros_range
    if rng is not None and s.type == "float":
        desc.floating_point_range = [
            FloatingPointRange(from_value=float(rng[0]), to_value=float(rng[1]))
        ]
    if rng is not None and s.type == "int":
        desc.integer_range = [IntegerRange(from_value=int(rng[0]), to_value=int(rng[1]), step=1)]
    if s.choices is not None:
        desc.additional_constraints = f"{s.name} must be {settings.choice_text(s.choices)}"
    return desc


def declare_setting(node: Node, s: Setting, default: Any = _NO_DEFAULT) -> Any:
    """Declare one setting (its default, or ``default``) and return its checked value; a
    value it refuses raises ParameterError (the node exits with status 2 and that line)."""
    value = s.default if default is _NO_DEFAULT else default
    if value is None:  # statically typed, no value unless the user sets one
        got = node.declare_parameter(s.name, _PARAM_TYPES[s.type], descriptor(s)).value
    else:
        if s.type == "float":
            value = float(value)
        got = node.declare_parameter(s.name, value, descriptor(s)).value
    reason = s.check(got)
    if reason is not None:
        raise ParameterError(reason)
    return got


def declare_settings(node: Node, cls: type[S], *, skip: Sequence[str] = ()) -> S:
    """Declare every setting of ``cls`` (but the parameter names in ``skip``, left at their
    defaults: the node declares them itself, e.g. with a default that depends on the
    scenario) and return the settings object of their values."""
    kw = {attr: declare_setting(node, s) for attr, s in settings.specs(cls) if s.name not in skip}
    return cls(**kw)


def check_settings(
    obj: Any, params: Sequence[Parameter], extra: Callable[[Any], str | None] | None = None
) -> SetParametersResult:
    """Runtime change of ``params``: each runtime setting's own check, then ``extra`` on the
    settings as they would be (a check across settings); the reason of the first refusal.
    rclpy itself refuses read-only parameters, wrong types and out-of-range values."""
    by_name = {s.name: (attr, s) for attr, s in settings.specs(obj)}
    candidate = copy.copy(obj)
    for prm in params:
        if prm.name not in by_name or not by_name[prm.name][1].runtime:
            continue
        attr, s = by_name[prm.name]
        reason = s.check(prm.value)
        if reason is not None:
            return reject(reason)
        setattr(candidate, attr, prm.value)
    reason = extra(candidate) if extra is not None else None
    return accept() if reason is None else reject(reason)


def apply_settings(obj: Any, params: Sequence[Parameter]) -> list[str]:
    """Set the runtime settings of ``params`` in ``obj`` (after :func:`check_settings`
    accepted them); returns their parameter names."""
    by_name = {s.name: (attr, s) for attr, s in settings.specs(obj)}
    changed = []
    for prm in params:
        if prm.name in by_name and by_name[prm.name][1].runtime:
            setattr(obj, by_name[prm.name][0], prm.value)
            changed.append(prm.name)
    return changed


def watch_settings(node: Node, obj: Any, apply: Callable[[list[str]], None],
                   extra: Callable[[Any], str | None] | None = None) -> None:  # fmt: skip
    """Validate runtime changes in ``add_on_set_parameters_callback`` (with a reason) and apply
    them in ``add_post_set_parameters_callback``: ``obj`` is updated, then ``apply(names)``."""
    node.add_on_set_parameters_callback(lambda ps: check_settings(obj, ps, extra))
    node.add_post_set_parameters_callback(lambda ps: apply(apply_settings(obj, ps)))


class GroupedParameterService(ParameterService):
    """rclpy's parameter services, but ``SetParameters`` sets the parameters of one call that
    ``grouped(name)`` selects together, as ``SetParametersAtomically`` would: validated as a
    whole (one ``on_set`` callback sees them all), all set or none, the one result (its reason)
    repeated for each of them. The other parameters of the call are set one by one after them,
    as rclpy does. (rclpy's own ``SetParameters`` calls the callbacks once per parameter, so a
    controller law given as ``rst.R``, ``rst.S``, ``rst.T`` would be checked, and could be
    refused, half set.) Start the node with ``start_parameter_services=False``."""

    def __init__(self, node: Node, grouped: Callable[[str], bool]) -> None:
        self._grouped = grouped
        super().__init__(node)

    def _set_parameters_callback(self, request: Any, response: Any) -> Any:
        node = self._get_node()
        params = [Parameter.from_parameter_msg(p) for p in request.parameters]
        results: list[SetParametersResult | None] = [None] * len(params)
        together = [i for i, p in enumerate(params) if self._grouped(p.name)]
        batches = ([together] if together else []) + [[i] for i in range(len(params))
                                                     if i not in together]  # fmt: skip
        for batch in batches:
            try:
                res = node.set_parameters_atomically([params[i] for i in batch])
            except ParameterNotDeclaredException as exc:
                res = reject(str(exc))
            for i in batch:
                results[i] = SetParametersResult(successful=res.successful, reason=res.reason)
        response.results = results
        return response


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

    prio = declare_setting(node, settings.REALTIME_PRIORITY)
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
        except (ClidError, ParameterNotDeclaredException, InvalidParameterValueException,
                InvalidParameterTypeException) as exc:  # fmt: skip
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
            node.destroy_node()  # may fail the node (a recorder's last write): exit_code again
            code = code or int(getattr(node, "exit_code", 0))
        rclpy.try_shutdown()
    return code
