"""``excitation`` node: PRBS or multisine samples on ``clid/excitation`` (JointState ``["x"]``).

Runtime control: the ``~/enable`` service (std_srvs/SetBool) and the ``enabled`` and ``amplitude``
parameters; a change applies from the next generated sample. While disabled the output is 0 (the
offset) and the sequence keeps advancing, so the signal stays a function of the sample index.

* **lockstep**: once ``wait_for_subscribers`` subscribers are matched, the samples ``x(k)``
  (stamps ``k·T``) are published up to ``lookahead`` samples ahead of the plant, whose progress
  comes from its status topic (every 256 samples): the excitation is never on the loop's
  critical path and costs no callback per sample. A runtime change (``~/enable``, ``amplitude``)
  applies from the next sample not yet published; the service reply names it.
* **realtime**: samples on the grid ``t_e0 + k·T``, each stamped with its instant. With
  ``realtime_anchor`` = ``plant`` (default) ``t_e0`` is the plant's first sampling instant
  ``t0`` (from its latched status), so ``x(k)`` carries the stamp of ``y(k)`` — the loop gets
  the same excitation sample by sample as ``clid simulate`` — and ``samples`` counts from
  there; with ``own``, ``t_e0`` is when the subscribers were matched (an excitation for a loop
  without the clid plant node). With ``realtime_lookahead`` = L > 0
  (default 0.05 s) a timer every L/4 publishes every sample due up to L ahead, so the node wakes
  at 80 Hz (instead of 1 kHz at T = 1 ms) and the sample is at the controller before its
  instant; the clid
  controller applies each sample from its stamp on (zero-order hold at the measurement instant).
  A consumer that applies a sample when it arrives needs L = 0: one sample per period, published
  at its instant. A runtime change applies from the next sample not yet published (at most L
  later); the service reply names it.

Into the user's loop (``output_signal``, a signal spec of :mod:`clid_ros.signals`; needs
``mode: realtime`` and ``realtime_anchor: own``; the excitation's grid ``t_e0 + k·T`` starts when
the node is set up, sample ``k`` holds over ``[t_e0 + kT, t_e0 + (k+1)T)``):

* **relay** (``input_signal`` set, the same field path): every message arriving on the input topic
  is republished on the output topic unchanged but for the selected field, to which the sample in
  effect at its arrival is added (:meth:`clid_ros.signals.BoundSignal.add`). The type is the input
  topic's publishers' (or the forced ``@pkg/msg/Type``); the output has the same type. With
  ``enabled`` false, or after ``samples`` samples, messages pass through unchanged (the relay can
  stay in the loop). ``clid/excitation`` gets the sample applied in each period that relayed a
  message, stamped with its instant.
* **own publishing** (no ``input_signal``): the node publishes the whole message at each grid
  instant (``realtime_lookahead`` is 0 here: a reference is applied when it arrives), the selected
  field = ``setpoint`` + ``x(k)``, the other fields from ``setpoint_message`` (YAML/JSON,
  :mod:`clid_ros.msgdict`) completed so the path exists
  (:meth:`~clid_ros.signals.BoundSignal.ensure`); a stamped type gets ``header.stamp`` = the
  instant. The type is the output topic's subscribers' (polled until one appears) or the forced
  one; ``wait_for_subscribers`` counts the output topic's subscribers. ``clid/excitation`` gets
  every sample too.

Without a scenario (``scenario`` '' with ``output_signal``) the parameters alone configure the
excitation (:meth:`clid_ros.settings.ExcitationSettings.build_excitation`).
"""

from __future__ import annotations

import json
import threading
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from .. import wire
from ..core.errors import ClidError, ParameterError
from ..msgdict import fill_message, parse_fields
from ..runtime.instants import InstantSampler
from ..settings import ExcitationSettings, spec_of
from ..signals import BoundSignal, SignalSpec, bind, graph_type, parse_spec
from . import common as c

#: seconds between looks at the graph for the user topic's type
TYPE_POLL = 0.1
#: a relayed message this many samples after the last one seeks the excitation there (instead of
#: stepping through the samples in between)
SEEK_AFTER = 4096
#: the user topics' QoS: reliable and volatile as the ROS default, which ros2_controllers and
#: most nodes use (the relay's subscription is best effort when a publisher of its input is),
#: with a deeper queue than the default 10: a relay stalled for a moment (a shared core) must not
#: drop what its input delivered (seen: 20 of 300 messages at 500 Hz with depth 10)
USER_QOS = QoSProfile(depth=100)


class UserSignals:
    """``output_signal`` / ``input_signal`` / ``setpoint_message`` checked at start (their text,
    the mode, the two paths): the relay or own-publishing plan, bound once the type is known."""

    @classmethod
    def of(cls, es: ExcitationSettings) -> UserSignals | None:
        """The plan of ``es``, or None (``output_signal`` '': clid/excitation only)."""
        if es.output_signal:
            return cls(es)
        for name in ("input_signal", "setpoint_message"):
            if getattr(es, name).strip():
                raise ParameterError(f"{name} needs output_signal (the signal spec the "
                                     "excitation writes to)")  # fmt: skip
        return None

    def __init__(self, es: ExcitationSettings) -> None:
        self.out: SignalSpec = parse_spec(es.output_signal, "output_signal")
        self.inp: SignalSpec | None = None
        if es.mode != "realtime" or es.realtime_anchor != "own":
            raise ParameterError(f"output_signal needs mode realtime and realtime_anchor own "
                                 f"(got {es.mode}, {es.realtime_anchor})")  # fmt: skip
        if es.input_signal:
            inp = self.inp = parse_spec(es.input_signal, "input_signal")
            if inp.path != self.out.path:
                raise ParameterError(f"input_signal {inp.text!r} and output_signal "
                                     f"{self.out.text!r} must name the same field path "
                                     f"({inp.path_text} != {self.out.path_text})")  # fmt: skip
            if inp.topic == self.out.topic:
                raise ParameterError(f"input_signal and output_signal name the same topic "
                                     f"{inp.topic}: the relay would feed itself")  # fmt: skip
            forced = {t for t in (inp.type_name, self.out.type_name) if t}
            if len(forced) > 1:
                raise ParameterError(f"input_signal {inp.text!r} and output_signal "
                                     f"{self.out.text!r}: the relay republishes the input's type, "
                                     "the forced types differ")  # fmt: skip
            if es.setpoint_message.strip():
                raise ParameterError("setpoint_message is for own publishing (output_signal "
                                     "without input_signal): the relay keeps the input's "
                                     "fields")  # fmt: skip
        self.fields = parse_fields(es.setpoint_message, "setpoint_message")

    @property
    def relay(self) -> bool:
        return self.inp is not None

    @property
    def forced_type(self) -> str | None:
        return self.out.type_name or (self.inp.type_name if self.inp is not None else None)

    @property
    def type_topic(self) -> str:
        """The topic whose graph entries give the type: the input's publishers, or the
        output's subscribers."""
        return self.inp.topic if self.inp is not None else self.out.topic

    def bind(self, type_name: str) -> tuple[BoundSignal, Any]:
        """The output signal bound to ``type_name`` and the own-publishing template (None for
        the relay): ``setpoint_message`` filled in, completed so the path exists."""
        if self.inp is not None:
            bind(self.inp, type_name, "input_signal")
        out = bind(self.out, type_name, "output_signal")
        if self.inp is not None:
            return out, None
        template = fill_message(out.msg_class(), self.fields, "setpoint_message")
        return out, out.ensure(template)


class ExcitationNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("excitation", **kwargs)
        self.done = False
        # the amplitude's default is the scenario's: declared once the scenario is built
        es = self.settings = c.declare_settings(self, ExcitationSettings, skip=("amplitude",))
        self.mode = es.mode
        self.wait_for = es.wait_for_subscribers
        try:
            self.exc, self.sample_time, samples = es.build_excitation()
            self.user = UserSignals.of(es)
        except ClidError as exc:
            self.get_logger().fatal(f"invalid excitation settings: {exc}")
            raise
        es.amplitude = c.declare_setting(self, spec_of(es, "amplitude")[1],
                                         float(self.exc.amplitude))  # fmt: skip
        self.exc.amplitude = es.amplitude
        self.exc.enabled = es.enabled
        c.watch_settings(self, es, self._apply_settings)
        self.ts_ns = c.seconds_to_ns(self.sample_time)
        self.samples = samples
        self.k = 0
        self.plant_k = 0  # samples the plant has completed (lockstep, from its status)
        self.started = False
        self.pub = self.create_publisher(JointState, c.TOPIC_X, c.LOOP_QOS)
        self.encoder = wire.JointStateEncoder(wire.X_CHANNELS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        self.lookahead = es.lookahead
        self.rt_lookahead_ns = c.seconds_to_ns(es.realtime_lookahead)
        self.rt_anchor = es.realtime_anchor
        self.t_e0_ns = 0
        self.plant_t0_ns: int | None = None
        self.grid_started = False
        self._lock = threading.Lock()
        self._instants: InstantSampler | None = None
        if self.mode == "lockstep" or self.rt_anchor == "plant":
            self.create_subscription(String, wire.status_topic("plant"), self.on_plant_status,
                                     c.LATCHED_QOS)  # fmt: skip
        #: the user's topic (output_signal): bound signal, publisher, own-publishing template
        self.out: BoundSignal | None = None
        self.user_pub: Any = None
        self.template: Any = None
        self.x_k = -1  # relay: the sample index of self.x_value
        self.x_value = 0.0
        self.relayed = 0
        if self.user is not None:
            if self.rt_lookahead_ns and not self.user.relay:
                self.get_logger().info(f"realtime_lookahead {es.realtime_lookahead} s not used: "
                                       "own publishing sends each message at its "
                                       "instant")  # fmt: skip
            self.rt_lookahead_ns = 0
            self._type_logged = False
            self._type_timer: Timer | None = None
            forced = self.user.forced_type
            if forced is not None:
                self._connect_user(forced)  # a bad path: refused here, exit 2
                if self.user.relay:  # the input's publishers must have that type
                    self._type_timer = self.create_timer(TYPE_POLL, self._check_forced)
            else:
                self._type_timer = self.create_timer(TYPE_POLL, self._poll_type)
            if self.user.relay:
                return
        self.start_timer = self.create_timer(0.01, self.try_start)

    # -- the user's topic -----------------------------------------------------------------------
    def _fail(self, reason: str) -> None:
        """A setting found unusable once the node runs (the type the graph gives): one line,
        exit status 2."""
        self.get_logger().fatal(f"invalid excitation settings: {reason}")
        self.exit_code = 2
        self.done = True

    def _poll_type(self) -> None:
        """Learn the user topic's type from the graph (the input's publishers, or the
        output's subscribers)."""
        assert self.user is not None
        topic = self.user.type_topic
        types = graph_type(self, topic, publishers=self.user.relay)
        if not types:
            if not self._type_logged:
                self._type_logged = True
                who = "publisher" if self.user.relay else "subscriber"
                spec = "input_signal" if self.user.relay else "output_signal"
                self.get_logger().info(f"waiting for a {who} of {topic} to learn its type (or "
                                       f"give {spec} TOPIC:PATH@pkg/msg/Type)")  # fmt: skip
            return
        if self._type_timer is not None:
            self._type_timer.cancel()
            self._type_timer = None
        if len(types) > 1:
            self._fail(f"{topic} has several types in the graph ({', '.join(types)}): give "
                       "TOPIC:PATH@pkg/msg/Type")  # fmt: skip
            return
        try:
            self._connect_user(types[0])
        except ClidError as exc:
            self._fail(str(exc))

    def _check_forced(self) -> None:
        """Relay with a forced type: the input's publishers advertise it (else nothing would
        match the subscription, silently): a different type stops the node in one line."""
        assert self.user is not None and self.user.inp is not None and self.out is not None
        types = graph_type(self, self.user.inp.topic)
        if not types:
            return
        if self._type_timer is not None:
            self._type_timer.cancel()
            self._type_timer = None
        other = [t for t in types if t != self.out.type_name]
        if other:
            self._fail(f"input_signal {self.user.inp.text!r}: its publishers advertise "
                       f"{', '.join(types)}, not {self.out.type_name}; the relay republishes "
                       "the input's type")  # fmt: skip

    def _connect_user(self, type_name: str) -> None:
        """Bind the signal, create the output publisher and (relay) the input subscription;
        the relay's grid starts now."""
        assert self.user is not None
        self.out, self.template = self.user.bind(type_name)
        cls = self.out.msg_class
        self.user_pub = self.create_publisher(cls, self.user.out.topic, USER_QOS)
        inp = self.user.inp
        if inp is None:
            self.get_logger().info(f"publishing {self.user.out.text} ({type_name}) = setpoint + "
                                   f"excitation every {self.sample_time} s")  # fmt: skip
            return
        qos = USER_QOS
        pubs = self.get_publishers_info_by_topic(self.resolve_topic_name(inp.topic))
        if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in pubs):
            qos = QoSProfile(depth=USER_QOS.depth, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.started = True
        self.grid_started = True
        self.t_e0_ns = self.get_clock().now().nanoseconds
        self.create_subscription(cls, inp.topic, self.on_input, qos)
        self.get_logger().info(f"relaying {inp.topic} -> {self.user.out.topic} ({type_name}), "
                               f"excitation added to {inp.path_text}")  # fmt: skip

    def on_input(self, msg: Any) -> None:
        """Relay: the message with the sample in effect at its arrival added to the field."""
        if self.exc.enabled:
            k = (self.get_clock().now().nanoseconds - self.t_e0_ns) // self.ts_ns
            if not 0 < self.samples <= k:
                if k != self.x_k:
                    self._sample(k)
                assert self.out is not None
                try:
                    self.out.add(msg, self.x_value)
                except ClidError as exc:  # a message without the element: passed on as is
                    self.warn_limited("element", f"{exc}: relayed unchanged")
        self.user_pub.publish(msg)
        self.relayed += 1

    def _sample(self, k: int) -> None:
        """``x(k)`` (the generator stepped or sought there) into ``self.x_value``, and on
        clid/excitation stamped with its instant."""
        if k < self.exc.sample_index or k - self.exc.sample_index > SEEK_AFTER:
            self.exc.seek(k)
        while self.exc.sample_index < k:
            self.exc.next()
        self.x_value = self.exc.next()
        self.x_k = self.k = k
        self.pub.publish(self.encoder.encode(self.t_e0_ns + k * self.ts_ns, (self.x_value,)))

    def warn_limited(self, kind: str, text: str) -> None:
        limiter = getattr(self, "_limiter", None)
        if limiter is None:
            limiter = self._limiter = c.LogLimiter(self.get_logger().warning)
        limiter(kind, text)

    def _apply_settings(self, names: list[str]) -> None:
        with self._lock:  # between two samples of the real-time thread
            self._apply_settings_locked(names)

    def _apply_settings_locked(self, names: list[str]) -> None:
        for name in names:
            if name == "amplitude":
                self.exc.amplitude = float(self.settings.amplitude)  # type: ignore[arg-type]
            elif name == "enabled":
                self.exc.enabled = bool(self.settings.enabled)
            elif name == "setpoint":
                if self.template is None:
                    continue  # used by own publishing only
            else:
                continue
            self.get_logger().info(f"{name} set to {getattr(self.settings, name)} from sample "
                                   f"{self.k}")  # fmt: skip

    def on_enable(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        self.set_parameters([Parameter("enabled", Parameter.Type.BOOL, bool(req.data))])
        resp.success = True
        resp.message = f"excitation {'on' if req.data else 'off'} from sample {self.k}"
        return resp

    def emit(self, stamp_ns: int) -> None:
        x = self.exc.next()
        self.pub.publish(self.encoder.encode(stamp_ns, (x,)))
        if self.template is not None:  # own publishing: setpoint + x(k) in the user's message
            assert self.out is not None
            if self.out.stamped:
                self.template.header.stamp = c.ns_to_stamp(stamp_ns)
            self.out.set(self.template, float(self.settings.setpoint) + x)
            self.user_pub.publish(self.template)
        self.k += 1

    def try_start(self) -> None:
        waits_on = self.pub
        if self.user is not None:  # own publishing: the output topic's subscribers
            if self.user_pub is None:
                return
            waits_on = self.user_pub
        if waits_on.get_subscription_count() < self.wait_for:
            return
        self.start_timer.cancel()
        self.started = True
        if self.mode == "realtime":
            if self.rt_anchor == "own":
                self.start_grid(self._own_t0(self.get_clock().now().nanoseconds))
            elif self.plant_t0_ns is not None:
                self.start_grid(self.plant_t0_ns)
            else:
                self.get_logger().info("waiting for the plant's first sampling instant "
                                       "(clid/status/plant)")  # fmt: skip
            return
        self.pump()

    def _own_t0(self, now_ns: int) -> int:
        """The own grid's origin: now, or (``realtime_phase`` ≥ 0) the next instant at
        ``(n + phase)·T`` of the system clock. A reference published at nearly the instants the
        robot samples its state reaches the controller and the estimator in either order, and
        the estimator can no longer tell which one the controller used (``r_sample_point``
        ``measurement``); with both on the system clock's grid (the example robot samples at
        ``n·T``), a phase of 0.5 keeps them half a period apart."""
        phase = float(self.settings.realtime_phase)
        if phase < 0.0:
            return now_ns
        T = self.ts_ns
        return (now_ns // T + 1) * T + round(phase * T)

    def start_grid(self, t0_ns: int) -> None:
        """Real time: samples at ``t0_ns + k·T`` from now on. With a look-ahead L the timer
        runs every L/4 (each sample goes out at least 3L/4 before its instant, whatever the
        sample period); without, a thread publishes each sample at its instant (instants
        already past, a ``t0_ns`` before now: at once, in order)."""
        if self.grid_started:
            return
        self.grid_started = True
        self.t_e0_ns = t0_ns
        if self.rt_lookahead_ns > 0:
            self.create_timer(self.rt_lookahead_ns / 4e9, self.on_tick)
            self.on_tick()
            return
        self._instants = InstantSampler(self.ts_ns, self._on_instant)
        self._instants.start(t0_ns)

    def _on_instant(self, k: int, stamp_ns: int) -> bool:
        """Real time without look-ahead: sample ``k`` at its instant, from the
        :class:`~clid_ros.runtime.instants.InstantSampler` thread (an rclpy timer keeps the
        phase at which it was created: one started late by a busy executor publishes late at
        every period). False once ``samples`` are out."""
        with self._lock:
            if 0 < self.samples <= self.k:
                return False
            self.emit(stamp_ns)
            return True

    def on_plant_status(self, msg: String) -> None:
        try:
            status = json.loads(msg.data)
            sample = int(status.get("sample", 0))
            t0 = status.get("t0_ns")
        except (ValueError, TypeError, AttributeError):
            return
        if self.mode == "realtime":
            if isinstance(t0, int) and self.plant_t0_ns is None:
                self.plant_t0_ns = t0
                if self.started:
                    self.start_grid(t0)
            return
        self.plant_k = max(self.plant_k, sample)
        self.pump()

    def pump(self) -> None:
        """Publish every sample up to ``lookahead`` ahead of the plant."""
        if not self.started:
            return
        while self.k < self.plant_k + self.lookahead and not (0 < self.samples <= self.k):
            self.emit(self.k * self.ts_ns)

    def on_tick(self) -> None:
        """Real time: publish every sample whose instant is at most ``realtime_lookahead``
        ahead (a late timer catches up: no grid point is skipped)."""
        horizon = self.get_clock().now().nanoseconds + self.rt_lookahead_ns
        while not (0 < self.samples <= self.k):
            stamp = self.t_e0_ns + self.k * self.ts_ns
            if stamp > horizon:
                return
            self.emit(stamp)

    def destroy_node(self) -> None:
        if self._instants is not None:  # no sample published by a destroyed node
            self._instants.stop()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return c.run_node(ExcitationNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
