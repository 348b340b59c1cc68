"""``estimator`` node: the ROS plumbing around :class:`clid_ros.core.online.OnlineIdentifier`.

Subscribes ``clid/y`` (plant output) and ``clid/u`` (plant input, reference, excitation) and hands
every message to the identifier, which pairs them by stamp, feeds gaps as missing samples, applies
the NaN policy and the divergence stop, keeps the history and decides when to validate — the
same object ``clid identify`` feeds a recording into, so live = offline by construction. This
node turns the identifier's events into log lines, topics and diagnostics.

The controller (R, S, T) comes from the controller's latched description on
``clid/controller/description`` (``controller_source: topic``) or from the ``rst.*`` parameters;
``T = S`` is used for actuator injection.

**Controller switches** (issue 13): a description with a higher ``switch_index`` starts a new
identification fed only the messages stamped from its ``switch_stamp`` on
(:class:`~clid_ros.core.online.LawRouter`: a ring of the last raw messages is replayed into it,
for a description that came after the first samples of its law); the previous law's
identification is abandoned if it had not finished (logged, counted). Each identification
publishes its own result, with ``switch_index`` and ``switch_stamp``; the status shows the
newest ``switch_index``.

Publishes the estimate (``clid/estimator/model``, ``clid/estimator/theta``), the closed-loop
prediction, the validation statistics every ``validate_every`` samples
(``clid/estimator/validation`` and ``/diagnostics``: OK when every validation test passes, WARN
when one fails, when more than 1 % of the controller's answers were late (the plant held its
input: counted from the ``held`` flag the plant sends with each sample; the estimate takes the
applied input into account), or bad samples were seen, ERROR on divergence, a missing or
inconsistent controller), and after ``samples`` samples the final result
(``clid/estimator/result``, the JSON of ``clid identify --json``).

**The step response, live** (issue 14, ``cl_subspace.every`` > 0): every ``cl_subspace.every``
samples of an identification, the closed-loop subspace identification of its kept window
(``y``, ``r``, ``u`` of the history: :func:`~clid_ros.core.clsubspace.identify_cl_subspace`
with ``cl_subspace.rows``, ``cl_subspace.cols``; no controller knowledge, setpoint excitation:
``injection: actuator`` is refused at start) runs in the validation worker with
``validate_in_background`` (one at a time; one still running: skipped, counted), else here, and
its step coefficients are published on ``clid/estimator/step_response`` (Float64MultiArray,
layout ``coefficient × output × input``: :mod:`clid_ros.core.stepmsg`) and what they are of on
``clid/estimator/step_response_info`` (String JSON), both latched. A window that cannot be
identified (too short, rank deficient) is counted (``cl_subspace_failed``) and logged, never
fatal.

**Signals from any topic.** ``y_signal``, ``u_signal``, ``r_signal`` are signal specs
(:mod:`clid_ros.signals`: ``TOPIC:PATH[@pkg/msg/Type]``). With the defaults (``clid/y``,
``clid/u``) the node takes its raw path above, unchanged. Otherwise each spec's message type is
forced (``@pkg/msg/Type``) or learnt from the graph (the topic's publishers, polled until one
appears), the field path is checked against it (a bad one stops the node with a one-line FATAL,
exit code 2), one typed subscription is made per distinct topic, and the values are paired by
``time_base``: ``stamped`` (every message has a ``header``: by its stamp, through the same
aligner) or ``sampled`` (:class:`~clid_ros.core.sampling.ZohSampler`: zero-order hold on the
grid ``t0 + k·sample_time``, ``t0`` half a period after the first ``y`` arrival; a signal with
no new value for more than ``stale_periods`` periods is counted in ``stale_y/u/r`` and its
instants are not fed, WARN on /diagnostics).
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger

from .. import wire
from ..core.description import parse_description
from ..core.errors import ClidError, DataError
from ..core.estimators import Estimator, EstimatorConfig
from ..core.identification import prefilter_fields, result_dict
from ..core.late import late_answer_warning
from ..core.online import (
    REPLAY_MESSAGES,
    Events,
    LawRouter,
    LawRun,
    OnlineIdentifier,
    OnlineSettings,
    ValidationRequest,
)
from ..core.pidforms import GAINS as PID_GAINS
from ..core.pidforms import pid_rst
from ..core.poly import RST
from ..core.sampling import ZohSampler
from ..core.scenarios import scenario_spec
from ..core.stepmsg import TOPIC_STEP_INFO, TOPIC_STEP_RESPONSE, encode_step, step_info
from ..core.switches import StampWindow, switch_fields
from ..core.validation import ValidationResult, validation_channels
from ..runtime.background import BackgroundValidator
from ..settings import EstimatorSettings, SettingError, estimator_config
from ..signals import BoundSignal, SignalError, SignalSpec, bind, graph_type, parse_spec
from ..wire import PREDICTION_CHANNELS, Float64MultiArrayEncoder, JointStateEncoder
from . import common as c

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
LATENCY_KEEP = 200_000
#: s between two log lines of the same kind of event (the first one is logged at once)
LOG_PERIOD = 5.0
#: the signals, their parameters, and the channels each gives the identifier (r gives x too:
#: the excitation for actuator injection, the reference for setpoint injection)
SIGNALS = ("y", "u", "r")
SIGNAL_CHANNELS = {"y": ("y",), "u": ("u",), "r": ("r", "x")}
#: the sampled time base's one message kind (every signal, sampled at one grid instant)
SAMPLED_KIND = "s"
#: s between two looks at the graph for the type of a signal's topic
TYPE_POLL = 0.1


#: the controller descriptions' subscription: latched, with a history for several switches
DESCRIPTION_QOS = c.qos_profile(replace(wire.LATCHED_QOS, depth=100))


class _NodeEvents(Events):
    """The identifier's events, turned into log lines and topics by the node."""

    def __init__(self, node: EstimatorNode) -> None:
        self.node = node
        #: the identification these events are of (set once it exists)
        self.run: LawRun | None = None

    def rejected(self, what: str, kind: str, stamp_ns: int | None, total: int) -> None:
        self.node.warn(f"{what}:{kind}", f"{what.replace('_', ' ')} sample on {kind} at stamp "
                       f"{stamp_ns} ns: ignored (total {total})")  # fmt: skip

    def gap(self, stamp_ns: int, missing: int) -> None:
        self.node.warn("gap", f"gap of {missing} sample(s) before stamp {stamp_ns} ns: fed as "
                       "missing samples")  # fmt: skip

    def time_base_restarted(self, stamp_ns: int | None, total: int) -> None:
        where = "" if stamp_ns is None else f" at stamp {stamp_ns} ns"
        self.node.warn("time_base", f"gap longer than max_gap_samples{where}: time base "
                       f"restarted (total {total})")  # fmt: skip

    def not_exciting(self, stamp_ns: int, order: int, needed: int) -> None:
        self.node.warn("not_exciting", f"the excitation is not persistently exciting of order "
                       f"{needed} (only {order}) at stamp {stamp_ns} ns: the estimate is not "
                       "identifiable from these data")  # fmt: skip

    def nonfinite(self, stamp_ns: int, y: float, r: float) -> None:
        self.node.warn("nonfinite", f"non-finite sample at stamp {stamp_ns} ns (y={y}, r={r}): "
                       "skipped by the estimator (counted)")  # fmt: skip

    def estimate(self, stamp_ns: int, yhat: float, eps0: float, samples: int) -> None:
        assert self.run is not None
        self.node.on_estimate(stamp_ns, yhat, eps0, samples, self.run)

    def validation_due(self, request: ValidationRequest) -> None:
        self.node.run_validation(request)

    def diverged(self, stamp_ns: int, reason: str) -> None:
        if self.run is self.node.run:
            self.node.fail(f"{reason}: stopped; call ~/reset")
        else:  # the previous law's identification, not finished before the switch
            self.node.get_logger().error(f"{reason} (identification of the previous law)")

    def finished(self, stamp_ns: int) -> None:
        assert self.run is not None
        self.node.finish(self.run)


class EstimatorNode(Node):
    _type_timer: Any
    _grid_timer: Any

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("estimator", **kwargs)
        self.done = False
        self.exit_code = 0
        self._declare()
        self._init_signals()
        #: the identification of the newest controller law (``router.current``), and the
        #: previous law's while it still gets the messages stamped before the switch
        self.router = LawRouter(REPLAY_MESSAGES, self._law_event)
        #: switch descriptions older than the law in force (ignored)
        self.stale_descriptions = 0
        self.ctrl_desc: dict[str, Any] | None = None
        self.injection: str | None = self.settings.injection or None
        self.error: str | None = None
        #: messages that came before the controller was known (replayed once it is)
        self.buffer: list[tuple[str, int, dict[str, float]]] = []
        self.t_start: float | None = None
        # latency sample stamp -> estimate published [ns], and stamp -> its message received,
        # last LATENCY_KEEP samples (system clock, as the real-time plant's stamps)
        self.latency = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self.arrival = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self._t_recv = 0
        # serialisers of the estimate's messages (the parameter names are fixed per estimator)
        self._enc_model = JointStateEncoder([], with_velocity=True)
        self._enc_theta = Float64MultiArrayEncoder("theta:", 0)
        self.n_latency = 0
        #: every event the node logs as a warning goes through this: once per kind, then a rate
        self.warn = c.LogLimiter(self.get_logger().warning, period=LOG_PERIOD)
        #: the samples' decoder: it counts (and drops) the messages that are no JointState
        self.decoder = c.LoopDecoder(self.warn)
        #: controller descriptions refused by parse_description (ignored)
        self.bad_descriptions = 0
        self.description_error: str | None = None

        # the first log call (rclpy sets up its /rosout path then: ~60 ms measured) and the
        # kernel's loading (or compiling: both entry points) happen now, before any subscription
        # exists
        cfg = self.config
        self.get_logger().info(
            f"estimator {cfg.algorithm} na={cfg.na} nb={cfg.nb} d={cfg.d}; controller from "
            + (
                "clid/controller/description"
                if self.settings.controller_source == "topic"
                else "parameters"
            )
        )
        warm = Estimator(self.config, RST.of([0.0], [1.0], [0.0]))
        warm.run(np.zeros(3), np.zeros(3), np.zeros(3))
        warm.update(0.0, 0.0, 0.0, 0.0)  # the per-sample entry point loads apart (≈10 ms)
        warm.std_devs()
        self.pub_model = self.create_publisher(JointState, c.TOPIC_MODEL, c.OUTPUT_QOS)
        self.pub_theta = self.create_publisher(Float64MultiArray, c.TOPIC_THETA, c.OUTPUT_QOS)
        self.pub_pred = self.create_publisher(JointState, c.TOPIC_PREDICTION, c.OUTPUT_QOS)
        self.pub_val = self.create_publisher(JointState, c.TOPIC_VALIDATION, c.OUTPUT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
        self.pub_result = self.create_publisher(String, c.TOPIC_RESULT, c.LATCHED_QOS)
        self.pub_status = self.create_publisher(String, wire.status_topic("estimator"),
                                                c.LATCHED_QOS)  # fmt: skip
        self.create_service(Trigger, "~/reset", self.on_reset)
        #: cl_subspace: identifications published, failed (window not identifiable), skipped
        #: (the previous one still running in the worker)
        self.cl_published = self.cl_failed = 0
        self._cl_every = self.settings.cl_subspace_every  # read-only: looked at every sample
        if self.settings.cl_subspace_every:
            if self.settings.injection == "actuator":
                raise ClidError("cl_subspace.every: the closed-loop subspace identification "
                                "needs the excitation at the setpoint, not injection "
                                "'actuator'")  # fmt: skip
            self.pub_step = self.create_publisher(Float64MultiArray, TOPIC_STEP_RESPONSE,
                                                  c.LATCHED_QOS)  # fmt: skip
            self.pub_step_info = self.create_publisher(String, TOPIC_STEP_INFO, c.LATCHED_QOS)
        c.watch_settings(self, self.settings, self._apply, self._schedule_ok)
        if self.settings.controller_source == "topic":
            # deep: two switches in quick succession are both seen (a depth-1 reader keeps
            # only the last description it has not taken yet)
            self.create_subscription(String, c.TOPIC_CONTROLLER, self.on_description,
                                     DESCRIPTION_QOS)  # fmt: skip
        else:
            self._controller_from_params()
        self.create_timer(self.settings.diagnostics_period, self.publish_diagnostics)
        self.create_timer(0.5, self.publish_status)
        self.validator: BackgroundValidator | None = None
        if self.settings.validate_in_background:
            try:
                self.validator = BackgroundValidator()
                self.create_timer(0.05, self.collect_validation)
                if self.settings.cl_subspace_every:
                    self.create_timer(0.05, self.collect_cl_subspace)
            except Exception as exc:  # the worker could not start: validate here, say so
                self.get_logger().warning(
                    f"validation worker unavailable ({type(exc).__name__}: {exc}): "
                    "validating in the node (the estimate waits for each validation)"
                )
        # the loop's subscriptions last: once they are matched the loop may start, and nothing
        # slow (type support loading, first log) may be left to do; with a recorder, only once
        # it is matched to every output (a lock-step loop publishes 1024 estimates in 0.3 s:
        # a recorder matched later recorded none of them)
        self._outputs = (self.pub_model, self.pub_theta, self.pub_pred, self.pub_val)
        self._wait_timer = None
        if self._outputs_matched():
            self._subscribe_loop()
        else:
            self._wait_timer = self.create_timer(0.01, self._subscribe_when_matched)

    def _outputs_matched(self) -> bool:
        n = self.settings.wait_for_subscribers
        return all(p.get_subscription_count() >= n for p in self._outputs)

    def _subscribe_when_matched(self) -> None:
        if self._wait_timer is not None and self._outputs_matched():
            self.destroy_timer(self._wait_timer)
            self._wait_timer = None
            self._subscribe_loop()

    def _subscribe_loop(self) -> None:
        if self.specs is not None:
            self._resolve_signals()
            if self.mode is None and not self.done and self._type_timer is None:
                self._type_timer = self.create_timer(TYPE_POLL, self._resolve_signals)
            return
        if self.settings.y_source == "plant":
            self.create_subscription(JointState, c.TOPIC_Y, self.on_y, c.LOOP_QOS, raw=True)
        self.create_subscription(JointState, c.TOPIC_U, self.on_u, c.LOOP_QOS, raw=True)

    # -- signals from any topic ---------------------------------------------------------------
    def _init_signals(self) -> None:
        """The specs of ``y_signal``, ``u_signal``, ``r_signal`` parsed (None: the defaults, the
        raw path); the ones with a forced type bound now. A bad spec raises
        :class:`~clid_ros.signals.SignalError` (the node stops: FATAL, exit code 2)."""
        s = self.settings
        #: the time base in use: "stamped" or "sampled" (None until the signals are resolved)
        self.mode: str | None = "stamped" if s.default_signals else None
        self.specs: dict[str, SignalSpec] | None = None
        self.bound: dict[str, BoundSignal] = {}
        #: per subscribed topic: its message kind and the signals its message gives
        self.groups: dict[str, tuple[str, list[str]]] = {}
        self.sampler: ZohSampler | None = None
        self.bad_signal_messages = 0
        self._read_ok: set[str] = set()  # the signals read from a message at least once
        self._waiting_logged: set[str] = set()
        self._graph_seen: dict[str, list[str]] = {}  # the types of the last look at the graph
        self._type_timer = None
        self._grid_timer = None
        self._pending_start: tuple[RST, str, float] | None = None
        self._pending_law: tuple[int, int | None] = (0, None)
        self.grid_lag = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self.n_grid = 0
        #: the longest age of a stale signal's held value seen [ns]
        self.stale_age = dict.fromkeys(SIGNALS, 0)
        if s.default_signals:
            return
        self.specs = {k: parse_spec(text, f"{k}_signal") for k, text in s.signal_specs().items()}
        for k, spec in self.specs.items():
            if spec.type_name is not None:
                self.bound[k] = bind(spec, None, f"{k}_signal")
        if s.time_base == "sampled" and not s.sample_time:
            raise ClidError("time_base is 'sampled': set sample_time (> 0) too")
        if s.time_base == "stamped":
            for k, b in self.bound.items():
                if not b.stamped:
                    raise SignalError(self._unstamped(k, b))

    @staticmethod
    def _unstamped(k: str, b: BoundSignal) -> str:
        return (f"{k}_signal {b.spec.text!r}: time_base is 'stamped' but {b.type_name} has no "
                "std_msgs/Header header (use time_base auto or sampled)")  # fmt: skip

    def fatal(self, reason: str) -> None:
        """Stop the node with one line (as a bad setting at start): exit code 2."""
        print(f"[FATAL] {type(self).__name__}: {reason}", file=sys.stderr, flush=True)
        self.error = reason
        self.exit_code = 2
        self.done = True
        self.publish_status()

    def _resolve_signals(self) -> None:
        """Learn the type of every signal not forced (the topic's publishers: the same on two
        looks ``TYPE_POLL`` apart), bind it, then decide the time base and subscribe (timer
        until every type is known)."""
        assert self.specs is not None
        if self.mode is not None or self.done:
            return
        for k, spec in self.specs.items():
            if k in self.bound:
                continue
            types = graph_type(self, spec.topic)
            if not types:
                if spec.topic not in self._waiting_logged:
                    self._waiting_logged.add(spec.topic)
                    self.get_logger().info(
                        f"waiting for a publisher of {self.resolve_topic_name(spec.topic)} to "
                        "learn its type (or give TOPIC:PATH@pkg/msg/Type)"
                    )
                return
            if self._graph_seen.get(k) != types:  # taken once two looks agree: the graph of a
                self._graph_seen[k] = types  # node just started may still be filling in
                return
            if len(types) > 1:
                self.fatal(f"{k}_signal {spec.text!r}: the publishers of {spec.topic} advertise "
                           f"several types {types}: force one with @pkg/msg/Type")  # fmt: skip
                return
            try:
                self.bound[k] = bind(spec, types[0], f"{k}_signal")
            except SignalError as exc:
                self.fatal(str(exc))
                return
        if self._type_timer is not None:
            self.destroy_timer(self._type_timer)
            self._type_timer = None
        try:
            self._subscribe_signals()
        except ClidError as exc:
            self.fatal(str(exc))

    def _subscribe_signals(self) -> None:
        """The time base, one typed subscription per distinct topic, the sampling grid."""
        s = self.settings
        b = self.bound
        stamped = all(b[k].stamped for k in SIGNALS)
        if s.time_base == "stamped" and not stamped:
            k = next(k for k in SIGNALS if not b[k].stamped)
            raise SignalError(self._unstamped(k, b[k]))
        mode = "stamped" if s.time_base == "stamped" or (s.time_base == "auto" and stamped) \
            else "sampled"  # fmt: skip
        if mode == "sampled" and not s.sample_time:
            raise ClidError("the signals are sampled (a message without header, or time_base "
                            "sampled): set sample_time (> 0) too")  # fmt: skip
        by_topic: dict[str, list[str]] = {}
        for k in SIGNALS:
            by_topic.setdefault(self.resolve_topic_name(b[k].spec.topic), []).append(k)
        for topic, ks in by_topic.items():
            types = {b[k].type_name for k in ks}
            if len(types) > 1:
                raise SignalError(f"{', '.join(k + '_signal' for k in ks)} read {topic} as "
                                  f"different types {sorted(types)}")  # fmt: skip
            self.groups[topic] = ("".join(ks), ks)
        if mode == "sampled":
            self.sampler = ZohSampler(SIGNALS, round(s.sample_time * 1e9),
                                      stale_periods=s.stale_periods, phase_lock=s.phase_lock,
                                      at_anchor=self._r_at_measurement())  # fmt: skip
        self.mode = mode
        qos = QoSProfile(
            depth=c.LOOP_QOS.depth, history=HistoryPolicy.KEEP_LAST,
            durability=DurabilityPolicy.VOLATILE,
            reliability=ReliabilityPolicy.BEST_EFFORT if s.signal_reliability == "best_effort"
            else ReliabilityPolicy.RELIABLE,
        )  # fmt: skip
        specs = ", ".join(f"{k}={b[k].spec.text} ({b[k].type_name})" for k in SIGNALS)
        self.get_logger().info(f"signals {specs}: time base {mode}")
        for topic, (_, ks) in self.groups.items():
            cls = b[ks[0]].msg_class
            self.create_subscription(cls, topic, self._signal_callback(topic), qos)
        if self._pending_start is not None:
            pending, self._pending_start = self._pending_start, None
            index, stamp = self._pending_law
            self.start(*pending, index=index, stamp=stamp)

    def _r_at_measurement(self) -> tuple[str, ...]:
        """``("r",)`` when r is sampled as it was when the instant's y came in (``r_sample_point``
        ``measurement``, or ``auto`` with r on a topic of its own: a reference published on its
        own grid, which the controller read when the measurement came in), else ``()`` (at the
        instant: a reference that comes with the controller's answer, or with y, is the one
        that answer used)."""
        point = self.settings.r_sample_point
        if point == "auto":
            topic = {k: self.resolve_topic_name(self.bound[k].spec.topic) for k in SIGNALS}
            point = "instant" if topic["r"] in (topic["u"], topic["y"]) else "measurement"
        return ("r",) if point == "measurement" else ()

    def _signal_callback(self, topic: str) -> Any:
        def callback(msg: Any) -> None:
            self.on_signal(topic, msg)

        return callback

    def _sources(self) -> tuple[tuple[str, ...], dict[str, tuple[str, ...]]]:
        """The identifier's message kinds and the channels each gives (user signals)."""
        if self.mode == "sampled":
            chans = tuple(ch for k in SIGNALS for ch in SIGNAL_CHANNELS[k])
            return (SAMPLED_KIND,), {SAMPLED_KIND: chans}
        kinds = tuple(kind for kind, _ in self.groups.values())
        return kinds, {kind: tuple(ch for k in ks for ch in SIGNAL_CHANNELS[k])
                       for kind, ks in self.groups.values()}  # fmt: skip

    def on_signal(self, topic: str, msg: Any) -> None:
        """A message of a user topic: its signals read, then paired by stamp (stamped) or
        handed to the sampler with the receipt time (sampled)."""
        now = time.time_ns()
        self._t_recv = now
        kind, ks = self.groups[topic]
        vals: dict[str, float] = {}
        for k in ks:
            b = self.bound[k]
            try:
                vals[k] = b.get(msg)
            except SignalError as exc:
                if k not in self._read_ok:  # the first message lacks it: the spec is wrong
                    self.fatal(f"{k}_signal: {exc} (in the first message on {topic})")
                    return
                self.bad_signal_messages += 1
                self.warn(f"bad_signal:{k}", f"{exc}: message on {topic} dropped (total "
                          f"{self.bad_signal_messages})")  # fmt: skip
                return
            self._read_ok.add(k)
        if self.sampler is not None:
            first = self.sampler.t0 is None
            for k, v in vals.items():
                self.sampler.add(k, now, v)
            if first and self.sampler.t0 is not None:  # the grid exists: its timer, in phase
                self._grid_timer = self.create_timer(self.settings.sample_time, self.on_grid)
            return
        stamp = self.bound[ks[0]].stamp_ns(msg)
        assert stamp is not None  # stamped time base: every type has a header
        self.add(kind, stamp, {ch: v for k, v in vals.items() for ch in SIGNAL_CHANNELS[k]})

    def on_grid(self) -> None:
        """The sampling grid (timer at sample_time): the samples of every instant that has come,
        fed with the instants as stamps (a stale one is not fed: a gap)."""
        sampler = self.sampler
        assert sampler is not None
        now = time.time_ns()
        for smp in sampler.sample_until(now):
            self.grid_lag[self.n_grid % LATENCY_KEEP] = now - smp.stamp_ns
            self.n_grid += 1
            for k in smp.stale:
                age = smp.age_ns[k]
                self.stale_age[k] = max(self.stale_age[k], age or 0)
            if smp.values is None:
                continue
            self._t_recv = now
            self.add(
                SAMPLED_KIND,
                smp.stamp_ns,
                {ch: v for k, v in smp.values.items() for ch in SIGNAL_CHANNELS[k]},
            )

    def signal_info(self) -> dict[str, Any]:
        """The time base, the specs (and their types), the stale counters, the grid's lag."""
        info: dict[str, Any] = {
            "time_base": self.mode,
            "signals": self.settings.signal_specs(),
            "signal_types": {k: b.type_name for k, b in self.bound.items()},
        }
        info.update(self.stale_counts())
        if self.sampler is not None:
            info["sampler"] = self.sampler.counters()
            info["r_sample_point"] = "measurement" if self.sampler.at_anchor else "instant"
            n = min(self.n_grid, LATENCY_KEEP)
            if n:
                lag = self.grid_lag[:n] / 1e3
                info["grid_lag_us"] = {"p50": float(np.percentile(lag, 50)),
                                       "p99": float(np.percentile(lag, 99)),
                                       "max": float(lag.max()), "n": n}  # fmt: skip
        return info

    def stale_counts(self) -> dict[str, int]:
        sampler = self.sampler
        return {f"stale_{k}": 0 if sampler is None else sampler.stale[k] for k in SIGNALS}

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self) -> None:
        """The parameters of :class:`clid_ros.settings.EstimatorSettings` (descriptors, ranges,
        choices); ``self.settings`` holds their values (runtime changes applied to it)."""
        self.settings = c.declare_settings(self, EstimatorSettings)
        self.config = self._config()
        #: the ``prefilter`` parsed (None: none); refused at start for the CLOE family
        self.prefilter = self.settings.prefilter_spec()

    def _config(self) -> EstimatorConfig:
        s = self.settings
        try:
            return estimator_config(s, scenario_spec(s.scenario)["model"] if s.scenario else None)
        except SettingError as exc:
            if exc.missing:
                name = exc.setting.name
                raise ClidError(f"parameter {name} is required (or set scenario)") from exc
            raise

    @staticmethod
    def _schedule_ok(candidate: EstimatorSettings) -> str | None:
        """The forgetting factors as they would be, checked together (the gain schedule)."""
        try:
            candidate.schedule()
        except ClidError as exc:
            return str(exc)
        return None

    def _apply(self, names: list[str]) -> None:
        """Runtime changes (already in ``self.settings``) that the identifier must follow."""
        s = self.settings
        for name in names:
            if name in ("lam1", "lam0"):
                value = getattr(s.schedule(), name)  # 0: the algorithm's default
                if self.ident is not None:
                    self.ident.estimator.set_forgetting(**{name: value})
                self.get_logger().info(f"{name} set to {value}")
            elif name == "validate_every" and self.ident is not None:
                self.ident.validate_every = s.validate_every

    # -- controller ---------------------------------------------------------------------------
    def _controller_from_params(self) -> None:
        """``controller_source: parameters``: the RST from ``rst.*``, or (``controller_type:
        pid``) from the PID's ``pid.*`` gains in ``pid.form`` (:mod:`clid_ros.core.pidforms`,
        at ``sample_time``)."""
        s = self.settings
        if not self.settings.sample_time:
            self.fail("controller_source is 'parameters': set sample_time too")
            return
        if s.controller_type == "pid":
            gains = {name: v for name in PID_GAINS
                     if (v := getattr(s, f"pid_{name}")) is not None}  # fmt: skip
            try:
                rst = pid_rst(s.pid_form, sample_time=s.sample_time,
                              derivative_on=s.pid_derivative_on, **gains)  # fmt: skip
            except ClidError as exc:
                self.fail(f"invalid PID parameters: {exc}")
                return
        else:
            R, S, T = s.rst_R, s.rst_S, s.rst_T
            if R is None or S is None:
                self.fail("controller_source is 'parameters' but rst.R / rst.S are not set")
                return
            try:
                rst = RST.of(list(R), list(S), None if T is None else list(T))
            except ClidError as exc:
                self.fail(f"invalid controller parameters: {exc}")
                return
        self.start(rst, self.settings.injection or "setpoint", self.settings.sample_time)

    def on_description(self, msg: String) -> None:
        """A description is checked as a whole (:func:`parse_description`, and its switch
        fields by :func:`~clid_ros.core.switches.switch_fields`); a bad one is logged (ERROR),
        counted (``bad_descriptions``) and ignored: the estimator goes on with the last good one
        (or keeps waiting for one).

        A description with a higher ``switch_index`` than the law in force is a controller
        switch: a new identification starts, fed only the messages stamped from its
        ``switch_stamp`` on (those of the replay ring too, which came before the description);
        the previous law's identification still gets the messages stamped before it until the
        new one has fed a sample, and is abandoned then if it has not finished (logged,
        counted). An older ``switch_index`` is ignored (a late copy, counted); the same index
        with a changed ``rst`` restarts the estimator, as before switches existed."""
        try:
            parsed = parse_description(msg.data)
            index, stamp = switch_fields(parsed.raw)
            run = self.run
            if run is not None and index == run.index and stamp != run.stamp:
                raise DataError(f"controller description: switch_index {index} again with "
                                f"another switch_stamp ({stamp}, was {run.stamp})")  # fmt: skip
            if (run is not None and index > run.index and run.stamp is not None
                    and stamp is not None and stamp <= run.stamp):  # fmt: skip
                raise DataError(f"controller description: switch_stamp {stamp} of "
                                f"switch_index {index} is not after the law in force's "
                                f"({run.stamp})")  # fmt: skip
        except DataError as exc:
            self.bad_descriptions += 1
            self.description_error = str(exc)
            keep = "the last good one kept" if self.ctrl_desc is not None else "still waiting"
            self.get_logger().error(f"{exc}: ignored ({keep}; {self.bad_descriptions} refused)")
            self.publish_diagnostics()
            return
        desc, inj, ts = parsed.raw, parsed.injection, parsed.sample_time
        assert parsed.rst is not None and ts is not None  # required by parse_description
        rst = parsed.rst
        own = self.settings
        if own.injection and own.injection != inj:
            self.fail(f"inconsistent settings: estimator injection '{own.injection}' but the "
                      f"controller adds the excitation at the {inj}")  # fmt: skip
            return
        if own.sample_time and abs(own.sample_time - ts) > 1e-12 * max(ts, 1.0):
            self.fail(f"inconsistent settings: estimator sample_time {own.sample_time} s but the "
                      f"controller runs at {ts} s")  # fmt: skip
            return
        if run is not None and index < run.index:
            self.stale_descriptions += 1
            self.get_logger().warning(
                f"controller description of switch_index {index} after that of {run.index}: "
                f"ignored (a late copy; {self.stale_descriptions} so far)"
            )
            return
        if not parsed.linear:
            self.get_logger().warning(
                "the controller is constrained/saturating: its RST is only the unconstrained "
                "equivalent, estimates are biased whenever the constraints are active"
            )
        switch = run is not None and index > run.index
        if self.ident is not None and not switch:
            if self.ctrl_desc is not None and desc.get("rst") == self.ctrl_desc.get("rst"):
                return
            self.get_logger().warning("controller description changed: estimator restarted")
        if switch:
            self.get_logger().info(f"controller switch {index} at stamp {stamp} ns: a new "
                                   "identification starts there")  # fmt: skip
        self.ctrl_desc = desc
        self.start(rst, inj, ts, index=index, stamp=stamp, switch=switch)

    def start(
        self, rst: RST, injection: str, sample_time: float, *, index: int = 0,
        stamp: int | None = None, switch: bool = False,
    ) -> None:  # fmt: skip
        if self.mode is None:  # the signals' types are not known yet: once they are
            self._pending_start = (rst, injection, sample_time)
            self._pending_law = (index, stamp)
            return
        self.injection = injection
        kinds: tuple[str, ...] = ("y", "u") if self.settings.y_source == "plant" else ("u",)
        sources = None
        if self.specs is not None:
            kinds, sources = self._sources()
        previous = self.ident
        events = _NodeEvents(self)
        try:
            self.config = self._config()  # with the forgetting factors as they are now
            settings = OnlineSettings(
                config=self.config, controller=rst.for_injection(injection), injection=injection,
                sample_time=sample_time, kinds=kinds, samples=self.settings.samples,
                validate_every=self.settings.validate_every, history=self.settings.history,
                max_gap=self.settings.max_gap_samples, sources=sources,
                operating_point=self._operating_point(), window=StampWindow(stamp),
                integrator=self.settings.integrator, prefilter=self.prefilter,
            )  # fmt: skip
            ident = OnlineIdentifier(settings, events)
        except ClidError as exc:
            self.fail(f"cannot build the estimator: {exc}")
            return
        if previous is not None:  # the node's lifetime counts go on across a restart
            ident.resets = previous.resets
            ident.bad_input_events = previous.bad_input_events
        run = events.run = LawRun(ident, index, stamp, self.ctrl_desc)
        if switch and self.validator is not None:
            self.validator.discard()  # a running validation may be of either law
        names = list(ident.estimator.parameter_names())
        self._enc_model = JointStateEncoder(names, with_velocity=True)
        self._enc_theta = Float64MultiArrayEncoder("theta:" + ",".join(names), len(names))
        self.error = None
        self.get_logger().info(
            f"estimator {self.config.algorithm} na={self.config.na} nb={self.config.nb} "
            f"d={self.config.d} ({injection} injection, T = {sample_time} s)"
            + (f", law {index} from stamp {stamp} ns" if stamp is not None else "")
        )
        if switch:
            replayed = self.router.switch(run)  # the kept messages of the new law replayed
            if replayed:
                self.get_logger().info(f"law {index}: {replayed} messages stamped from its "
                                       "switch came before its description: replayed")  # fmt: skip
        else:
            self.router.start(run)
        pending, self.buffer = self.buffer, []
        for kind, st, vals in pending:  # samples that came before the description
            self.router.route(kind, st, vals)
        self.publish_status()

    def _law_event(self, what: str, old: LawRun | None, new: LawRun) -> None:
        """What the router reports of a switch, as a warning."""
        r = self.router
        if what == "abandoned" and old is not None:
            self.get_logger().warning(
                f"identification of law {old.index} abandoned after {old.ident.samples} of "
                f"{self.settings.samples or 'unlimited'} samples: the controller switched at "
                f"stamp {new.stamp} ns ({r.abandoned} abandoned)"
            )
        elif what == "mixed" and old is not None:
            self.get_logger().warning(
                f"the result of law {old.index} (published) took samples up to stamp "
                f"{old.ident.last_stamp} ns, after the switch at {new.stamp} ns: its description "
                f"came late ({r.mixed_results} such results)"
            )
        elif what == "short":
            self.get_logger().warning(
                f"controller switch at stamp {new.stamp} ns: its description came after more "
                f"than {REPLAY_MESSAGES} messages of the new law; the first ones are not "
                f"identified ({r.replay_short} such switches)"
            )

    @property
    def run(self) -> LawRun | None:
        """The identification of the newest controller law (None before the first)."""
        return self.router.current

    @property
    def ident(self) -> OnlineIdentifier | None:
        return self.run.ident if self.run is not None else None

    @property
    def switch_index(self) -> int | None:
        return self.run.index if self.run is not None else None

    def _operating_point(self) -> str:
        """``auto``: deviations from the first sample on the user's topics (a loop that runs
        at an operating point), the values as they are on clid_ros's own."""
        op = self.settings.operating_point
        if op == "auto":
            return "none" if self.specs is None else "first"
        return op

    def destroy_node(self) -> None:
        if self.validator is not None:
            self.validator.close()
        super().destroy_node()

    def fail(self, reason: str) -> None:
        """ERROR until ``~/reset``: the identifier feeds nothing meanwhile (but still counts)."""
        self.error = reason
        if self.ident is not None:
            self.ident.halt(reason)
        self.get_logger().error(reason)
        self.publish_diagnostics()
        self.publish_status()  # clid launch stops the run on it

    # -- samples ------------------------------------------------------------------------------
    def on_y(self, data: bytes) -> None:
        self._t_recv = time.time_ns()
        self.on_sample("y", data)

    def on_u(self, data: bytes) -> None:
        self._t_recv = time.time_ns()
        self.on_sample("u", data)

    def on_sample(self, kind: str, data: bytes) -> None:
        """Decode and add one serialised sample; bytes that are no JointState are counted
        (``bad_messages``), logged once per topic then at a rate, and dropped."""
        got = self.decoder.channels(kind, data)
        if got is not None:
            self.add(kind, *got)

    def add(self, kind: str, stamp: int, vals: dict[str, float]) -> None:
        """One message to the identification of its controller law (:class:`LawRouter`); kept
        until the controller is known (replayed once it is)."""
        if self.run is None:
            self.router.ring.append((kind, stamp, vals))
            if len(self.buffer) < 2 * self.settings.history:
                self.buffer.append((kind, stamp, vals))
            return
        self.router.add(kind, stamp, vals)

    # -- outputs ------------------------------------------------------------------------------
    def on_estimate(self, stamp: int, yhat: float, eps0: float, n: int, run: LawRun) -> None:
        """After every sample: θ̂ ± σ on clid/estimator/model, θ̂ on clid/estimator/theta, ŷ and
        ε⁰ on clid/estimator/prediction (every ``publish_every``) — serialised directly (≈15 µs
        for the three instead of ≈60)."""
        if self.t_start is None:
            self.t_start = time.monotonic()
        if run.t_start is None:
            run.t_start = time.monotonic() if run.index else self.t_start
        every = self._cl_every
        if every and n % every == 0:
            self.run_cl_subspace(stamp, run)
        if n % self.settings.publish_every:
            return
        est = run.ident.estimator
        th = est.theta.tolist()
        self.pub_model.publish(self._enc_model.encode(stamp, th, est.std_devs().tolist()))
        self.pub_theta.publish(self._enc_theta.encode(th))
        self.pub_pred.publish(c.encode_sample(stamp, PREDICTION_CHANNELS, (yhat, eps0)))
        i = self.n_latency % LATENCY_KEEP
        self.latency[i] = time.time_ns() - stamp
        self.arrival[i] = self._t_recv - stamp
        self.n_latency += 1

    def run_validation(self, request: ValidationRequest) -> None:
        """A periodic validation: handed to the worker process with ``validate_in_background``
        (skipped while the previous one is still running) and published by
        :meth:`collect_validation`, else run here."""
        if self.validator is not None:
            args, kw = request.arguments()
            self.validator.submit(request.stamp_ns, args, kw)
            return
        try:
            val = request.run()
        except ClidError as exc:
            self.warn("validation", f"validation not possible yet: {exc}")
            return
        self.publish_validation(val, request.stamp_ns)

    def run_cl_subspace(self, stamp: int, run: LawRun) -> None:
        """The closed-loop subspace identification of ``run``'s kept window (module
        docstring): to the worker, or here."""
        if self.injection == "actuator":
            self.cl_failed += 1
            self.warn("cl_subspace", "cl_subspace: the controller adds the excitation at the "
                      "actuator; the identification needs it at the setpoint: not run")  # fmt: skip
            return
        y, r, u, _ = run.ident.history.snapshot()
        s = self.settings
        args = (r, u, y, s.cl_subspace_rows, s.cl_subspace_cols or None)
        if self.validator is not None:
            self.validator.submit((stamp, y.size), args, {}, kind="cl_subspace")
            return
        from ..core.clsubspace import identify_cl_subspace

        try:
            res = identify_cl_subspace(*args)
        except ClidError as exc:
            self.cl_subspace_failed(str(exc))
            return
        self.publish_step_response(res, stamp, y.size)

    def collect_cl_subspace(self) -> None:
        """Publish a finished background cl_subspace identification (timer)."""
        assert self.validator is not None
        done = self.validator.collect("cl_subspace")
        if done is None:
            return
        (stamp, samples), res, error = done
        if error is not None:
            self.cl_subspace_failed(error)
            return
        self.publish_step_response(res, stamp, samples)

    def cl_subspace_failed(self, reason: str) -> None:
        self.cl_failed += 1
        self.warn("cl_subspace", f"cl_subspace: window not identified: {reason} "
                  f"({self.cl_failed} failed)")  # fmt: skip

    def publish_step_response(self, res: Any, stamp: int, samples: int) -> None:
        """``clid/estimator/step_response`` and its ``_info`` (:mod:`clid_ros.core.stepmsg`)."""
        try:
            dims, data = encode_step(res.step)
        except ClidError as exc:
            self.cl_subspace_failed(str(exc))
            return
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=st) for lb, n, st in dims]
        msg.data = data
        self.pub_step.publish(msg)
        self.pub_step_info.publish(c.json_msg(step_info(res, stamp, samples)))
        self.cl_published += 1
        self.get_logger().info(f"cl_subspace: step response s_1..s_{len(data)} of "
                               f"{samples} samples to stamp {stamp} ns published")  # fmt: skip

    def collect_validation(self) -> None:
        """Publish a finished background validation (timer)."""
        assert self.validator is not None
        done = self.validator.collect()
        if done is None or self.ident is None:
            return
        stamp, val, error = done
        ident = self._owner(stamp)
        if ident.finished:
            return
        if error is not None:
            self.warn("validation", f"validation not possible yet: {error}")
            return
        assert val is not None
        self.publish_validation(val, stamp)

    def _owner(self, stamp: int) -> OnlineIdentifier:
        """The identification a sample stamped ``stamp`` went to."""
        run = self.router.owner(stamp)
        assert run is not None
        return run.ident

    def publish_validation(self, val: ValidationResult, stamp: int) -> None:
        if self.ident is not None:
            self._owner(stamp).record_validation(val)
        names, vals = validation_channels(val)
        self.pub_val.publish(c.sample_msg(stamp, names, vals))
        self.publish_diagnostics()

    def latency_stats(self) -> dict[str, float] | None:
        """Latency in µs from the sample stamp (the real-time plant's clock at sampling) to the
        estimate being published — p50 / p99 / max, and the estimate (1-based, among the last
        LATENCY_KEEP) where the max occurred — and to the sample's message reaching this node
        (``arrival_*``: plant → controller → here). In lock-step the stamps are k·T and these
        figures are moot."""
        n = min(self.n_latency, LATENCY_KEEP)
        if n == 0:
            return None
        lat = self.latency[:n] / 1e3
        arr = self.arrival[:n] / 1e3
        if self.n_latency > LATENCY_KEEP:  # ring buffer: oldest first
            k = self.n_latency % LATENCY_KEEP
            lat, arr = np.roll(lat, -k), np.roll(arr, -k)
        return {"p50_us": float(np.percentile(lat, 50)), "p99_us": float(np.percentile(lat, 99)),
                "max_us": float(lat.max()), "max_at": int(np.argmax(lat)) + 1 + max(
                    0, self.n_latency - LATENCY_KEEP),
                "arrival_p50_us": float(np.percentile(arr, 50)),
                "arrival_p99_us": float(np.percentile(arr, 99)), "n": n}  # fmt: skip

    def result(self, run: LawRun | None = None) -> dict[str, Any]:
        """The result JSON of an identification (default: the newest law's), with the law it
        ran under: ``switch_index`` (0: the initial law) and ``switch_stamp`` (None for it)."""
        run = run if run is not None else self.run
        assert run is not None
        ident = run.ident
        extra = {
            "latency": self.latency_stats(),
            "alignment": ident.alignment(),
            "late_answers": ident.late.as_dict(),
            "resets": ident.resets,
            "controller_description": run.description,
            "switch_index": run.index,
            "switch_stamp": run.stamp,
            "live": True,
            **self.signal_info(),
        }
        if ident.operating_point is not None:
            extra["operating_point"] = ident.operating_point.as_dict()
        extra.update(prefilter_fields(ident))
        return result_dict(ident.estimator, ident.last_validation,
                           injection=self.injection or "setpoint", extra=extra,
                           integrator=ident.integrator)  # fmt: skip

    def finish(self, run: LawRun) -> None:
        """``samples`` samples done: the final validation (here, not in the worker), the result."""
        ident = run.ident
        try:
            val = ident.validate_final()
        except ClidError as exc:
            self.get_logger().warning(f"validation not possible yet: {exc}")
        else:
            ident.record_validation(val)
            names, vals = validation_channels(val)
            self.pub_val.publish(c.sample_msg(ident.last_stamp, names, vals))
            self.publish_diagnostics()
        res = self.result(run)
        if run.t_start is not None:
            res["wall_time_s"] = time.monotonic() - run.t_start
        self.pub_result.publish(c.json_msg(res))
        self.publish_status()
        law = f" of law {run.index}" if run.index else ""
        self.get_logger().info(f"final estimate{law} after {ident.samples} samples: "
                               f"theta = {res['theta']}")  # fmt: skip

    @property
    def bad_messages(self) -> int:
        """Messages on clid/y, clid/u that were no JointState, or messages of a user topic
        that lacked a signal's element (dropped)."""
        return self.decoder.bad + self.bad_signal_messages

    def stale_warning(self) -> str | None:
        """Which signals were stale (sampled time base), for how long at most."""
        counts = self.stale_counts()
        stale = [k for k in SIGNALS if counts[f"stale_{k}"]]
        if not stale:
            return None
        ts = self.settings.sample_time
        parts = [f"{k} ({counts['stale_' + k]} instants, no new value for up to "
                 f"{self.stale_age[k] / 1e9:.3g} s)" for k in stale]  # fmt: skip
        return (
            f"stale signal(s): {', '.join(parts)}: not fed (more than "
            f"{self.settings.stale_periods} periods of {ts} s without a new value)"
        )

    def level(self) -> tuple[bytes, str]:
        ident = self.ident
        if self.error is not None:
            return ERROR, self.error
        if ident is None:
            if self.mode is None:
                return WARN, "waiting for a publisher of each signal's topic (its type)"
            if self.description_error is not None:
                return WARN, ("waiting for the controller description (last one refused: "
                              f"{self.description_error})")  # fmt: skip
            return WARN, "waiting for the controller description"
        val = ident.last_validation
        if val is not None and not val.passed:
            failed = [k for k, v in val.verdicts.items() if v != "pass"]
            return WARN, f"validation fails: {', '.join(failed)}"
        late = late_answer_warning(ident.late.as_dict())
        if late is not None:
            return WARN, late
        stale = self.stale_warning()
        if stale is not None:
            return WARN, stale
        if ident.bad_input_events:
            return WARN, f"{ident.bad_input_events} bad input event(s): see counters"
        if self.bad_messages or self.bad_descriptions:
            return WARN, (f"{self.bad_messages} bad message(s), {self.bad_descriptions} refused "
                          "controller description(s): see counters")  # fmt: skip
        if val is None:
            return OK, f"estimating ({ident.samples} samples, not validated yet)"
        return OK, "all validation tests pass"

    def publish_diagnostics(self) -> None:
        level, message = self.level()
        st = DiagnosticStatus(level=level, name="clid_ros: estimator",
                              message=message, hardware_id=self.settings.algorithm)  # fmt: skip
        kv: list[tuple[str, Any]] = [("algorithm", self.settings.algorithm)]
        ident = self.ident
        if ident is not None:
            est = ident.estimator
            kv += list(ident.counters().items())
            kv += list(zip(est.parameter_names(), est.theta.tolist(), strict=True))
            kv += [(f"alignment_{k}", v) for k, v in ident.alignment().items()]
            kv += [("resets", ident.resets), ("bad_input_events", ident.bad_input_events)]
            late = ident.late
            kv += [("late_answers", late.count), ("late_answers_fraction", late.fraction or 0.0),
                   ("late_answers_longest_run", late.longest_run)]  # fmt: skip
            v = ident.last_validation
            if v is not None:
                kv += [("rn_max", v.rn_max), ("rn_threshold", v.rn_threshold), ("loss", v.loss),
                       ("nu_gap", v.nu_gap), ("fit_percent", v.fit_percent),
                       ("pole_distance", v.pole_distance)]  # fmt: skip
                kv += [(f"verdict_{k}", s) for k, s in v.verdicts.items()]
        else:
            kv += [("resets", 0), ("bad_input_events", 0)]
        kv += [("bad_messages", self.bad_messages), ("bad_descriptions", self.bad_descriptions)]
        kv += [("switch_index", self.switch_index if self.run is not None else "none"),
               ("abandoned_identifications", self.router.abandoned),
               ("stale_descriptions", self.stale_descriptions),
               ("mixed_law_results", self.router.mixed_results),
               ("replay_short", self.router.replay_short),
               ("outside_window", ident.outside_window if ident is not None else 0)]  # fmt: skip
        if self.settings.cl_subspace_every:
            skipped = self.validator.skipped_by_kind["cl_subspace"] if self.validator else 0
            kv += [("cl_subspace_published", self.cl_published),
                   ("cl_subspace_failed", self.cl_failed),
                   ("cl_subspace_skipped", skipped)]  # fmt: skip
        kv += [("time_base", self.mode or "unknown"), *self.stale_counts().items()]
        kv += [(f"{k}_signal", v) for k, v in self.settings.signal_specs().items()]
        self.warn.flush()
        c.publish_diagnostic(self, self.pub_diag, st, kv)

    def publish_status(self) -> None:
        ident = self.ident
        n = ident.samples if ident is not None else 0
        rate = None
        if self.t_start is not None and n:
            rate = n / max(time.monotonic() - self.t_start, 1e-9)
        self.pub_status.publish(c.json_msg({
            "node": "estimator",
            "state": "complete" if ident is not None and ident.finished else "running",
            "sample": n, "samples": self.settings.samples, "rate": rate, "error": self.error,
            "time_base": self.mode, "signals": self.settings.signal_specs(),
            **self.stale_counts(),
            "switch_index": self.switch_index,
            "switch_stamp": self.run.stamp if self.run is not None else None,
            "abandoned": self.router.abandoned,
        }))  # fmt: skip

    def on_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        ident = self.ident
        if ident is None:
            resp.success = False
            resp.message = "no estimator yet (waiting for the controller description)"
            return resp
        ident.reset()
        if self.validator is not None:
            self.validator.discard()  # a running validation is of the model before the reset
        self.error = None
        resp.success = True
        resp.message = f"estimator reset (reset #{ident.resets})"
        self.get_logger().info(resp.message)
        return resp


def main(args: list[str] | None = None) -> int:
    return c.run_node(EstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
