"""``controller`` node: the scenario's PID / DMC / RST controller.

Subscribes ``clid/y`` and ``clid/excitation``; publishes ``clid/u`` (JointState
``["u", "u_c", "r", "x", "y", "u_applied", "held"]``: plant input, controller output, reference,
excitation, the measurement answered and the plant's applied input and hold flag that came with
it) stamped with the stamp of the measurement it answers, and its own
description (JSON: type, settings, exact or equivalent RST, injection, sample time) latched on
``clid/controller/description``.

Setpoint injection: ``r = setpoint + x``, ``u = u_c``. Actuator injection: ``r = setpoint``,
``u = u_c + x``. In lockstep mode ``u(k)`` waits for both ``y(k)`` and ``x(k)`` (same stamp); in
realtime mode the excitation is held between its samples: ``y`` stamped ``t`` is answered with
the excitation sample of the latest stamp ``≤ t`` received (the excitation node publishes
ahead), or the last one used if none has arrived (0 before the first).

**Runtime law switch** (:class:`LawSwitch`): ``type`` and every ``rst.*``, ``pid.*``, ``dmc.*``
parameter may be set while the node runs. The parameters of one ``SetParameters`` call (the
node's own parameter service, :class:`clid_ros.nodes.common.GroupedParameterService`) or of one
``SetParametersAtomically`` call form one law, validated as a whole in the call: the complete
controller is built by the scenario's builder (``core.scenarios.build``, ``make_controller``)
and its description must pass ``parse_description``; a refused law changes nothing (no
parameter set) and its one-line reason is the call's result and a log line. An accepted law is
switched in at the next sample boundary, before the next measurement is answered, bumplessly
(``ControllerStep.switch``: its state initialised from the past ``y``, ``r``, ``u``), and the
latched description is re-published with ``switch_stamp`` (the stamp of that measurement, ns)
and ``switch_index`` (1, 2, …; the initial description has neither: index 0).

**An identified DMC model** (``dmc.model_source: identified``, issue 14): the node also
subscribes ``clid/estimator/step_response`` (latched; remappable), the step coefficients the
estimator identifies by closed-loop subspace (:mod:`clid_ros.core.stepmsg`). Each message, read
and cut or held to the model length ``N`` of the DMC in force
(:func:`~clid_ros.core.stepmsg.fit_model_length`), is set as the node's own
``dmc.step_response`` parameter in one call (:meth:`LawSwitch.on_step_response`): the same
validation, the same switch at the next sample boundary and the same re-published description
as a ``dmc.step_response`` ``SetParameters`` call, plus ``model_source: identified`` and
``identified_models`` (the models switched in so far) in it. A message that cannot be read
(layout, size, non-finite), a law in force that is no DMC, or a model the DMC refuses is
counted (``bad_models``, ``ignored_models``, ``refused``) and ignored with one log line.
"""

from __future__ import annotations

import json
import math
import threading
from array import array
from collections import deque
from collections.abc import Callable
from typing import Any, TypeVar

from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from .. import wire
from ..core.closedloop import ControllerStep
from ..core.controllers import Controller
from ..core.description import MAX_COEFFICIENTS, parse_description
from ..core.errors import ClidError
from ..core.scenarios import Setup
from ..core.stepmsg import TOPIC_STEP_RESPONSE, decode_step, fit_model_length
from ..settings import ControllerSettings, is_law_parameter, spec_of, specs
from . import common as c

CS = TypeVar("CS", bound=ControllerSettings)


def declare_controller(node: Node, cls: type[CS]) -> tuple[CS, Setup]:
    """Declare a controller's settings (``cls``: :class:`ControllerSettings` or a subclass),
    the setpoint with the scenario's as its default, and build the scenario with the
    controller's overrides (shared by the ``controller`` and ``loop`` nodes)."""
    cs = c.declare_settings(node, cls, skip=("setpoint",))
    try:
        setup = cs.build_setup(cs.controller_overrides() or None)
    except ClidError as exc:
        node.get_logger().fatal(f"invalid controller settings: {exc}")
        raise
    cs.setpoint = c.declare_setting(node, spec_of(cs, "setpoint")[1], float(setup.setpoint))
    return cs, setup


def controller_description(setup: Setup, setpoint: float) -> dict[str, Any]:
    """The latched ``clid/controller/description``: type, settings, exact or equivalent RST,
    injection, sample time, scenario, setpoint, model orders (of ``setup.controller``, the law
    in force)."""
    d = setup.controller.description()
    d.update({
        "injection": setup.injection,
        "sample_time": setup.sample_time,
        "scenario": setup.name,
        "setpoint": setpoint,
        "model": setup.model,
    })  # fmt: skip
    return d


def build_law(cs: ControllerSettings, setup: Setup) -> Controller:
    """The complete controller of a law set at runtime (``cs.build_law()``: the law's
    overrides on the scenario, by its builder), whose description (with the running loop's
    injection and sample time) the estimator can read; raises ClidError."""
    new = cs.build_law()
    d = new.description()
    d.update({"injection": setup.injection, "sample_time": setup.sample_time})
    parse_description(json.dumps(d))
    return new


class LawSwitch:
    """The runtime law switch of a node that runs a :class:`ControllerStep` (the controller
    and loop nodes; module docstring). Owns the node's runtime settings: validates a change in
    ``on_set`` (the law as a whole when law parameters are in it), applies it in ``post_set``
    (``other(names)`` for the settings that are no law parameter, e.g. the setpoint) and holds
    an accepted law until :meth:`at_boundary`. Thread-safe between the executor (parameters)
    and a sampler thread (:meth:`at_boundary`); the per-sample cost is one attribute test."""

    def __init__(self, node: Any, cs: ControllerSettings, setup: Setup, control: ControllerStep,
                 other: Callable[[list[str]], None]) -> None:  # fmt: skip
        self.node, self.cs, self.setup, self.control, self.other = node, cs, setup, control, other
        self.index = 0  #: switches so far (0: the initial law)
        self.stamp: int | None = None  #: stamp of the first measurement answered by the law
        self.pending: Controller | None = None
        self._candidate: Controller | None = None
        self._lock = threading.Lock()
        self.refused = 0
        self._specs = {sp.name: sp for _, sp in specs(cs)}
        node.add_pre_set_parameters_callback(self._log_wrong_types)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)
        #: ``dmc.model_source: identified``: step responses received, switched in, unreadable,
        #: ignored (the law in force is no DMC)
        self.identified = getattr(cs, "dmc_model_source", "parameter") == "identified"
        self.models_received = self.models_switched = self.bad_models = 0
        self.ignored_models = 0
        self._from_model = False  # the set_parameters call in progress is a received model's
        self._pending_model = False  # the pending law is a received model
        if self.identified:
            node.create_subscription(Float64MultiArray, TOPIC_STEP_RESPONSE,
                                     self.on_step_response, c.LATCHED_QOS)  # fmt: skip

    def on_step_response(self, msg: Float64MultiArray) -> None:
        """An identified step response (module docstring): set as ``dmc.step_response`` in
        one ``set_parameters`` call of the node's own, after :func:`identified_law`."""
        self.models_received += 1
        log = self.node.get_logger()
        dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
        try:
            value = identified_law(self.control.controller, dims, list(msg.data),
                                   int(msg.layout.data_offset))  # fmt: skip
        except ClidError as exc:
            self.bad_models += 1
            log.warning(f"{exc}: identified model ignored ({self.bad_models} so far)")
            return
        if value is None:
            self.ignored_models += 1
            log.warning(f"identified model ignored: the law in force is "
                        f"{self.control.controller.kind}, not a DMC "
                        f"({self.ignored_models} so far)")  # fmt: skip
            return
        self._from_model = True
        try:  # refused: counted and logged by the law switch (``refused``)
            self.node.set_parameters(
                [Parameter("dmc.step_response", Parameter.Type.DOUBLE_ARRAY, value)]
            )
        finally:
            self._from_model = False

    def _log_wrong_types(self, params: list[Parameter]) -> list[Parameter]:
        """rclpy refuses a value of the wrong type before any ``on_set`` callback runs (and
        says why in the result): the log line of that refusal (the list is not changed)."""
        law = [p.name for p in params if is_law_parameter(p.name)]
        for p in params:
            sp = self._specs.get(p.name)
            if sp is not None and law and p.type_ != c.parameter_type(sp):
                self.refused += 1
                self.node.get_logger().warning(
                    f"controller law refused ({', '.join(law)}): {p.name} must be of type "
                    f"{sp.type}, got {p.type_.name.lower()}; the law in force is kept"
                )
                break
        return params

    def _check(self, params: list[Parameter]) -> Any:
        law = [p.name for p in params if is_law_parameter(p.name)]
        self._candidate = None

        def whole(candidate: Any) -> str | None:
            if not law:
                return None
            for p in params:  # before any root finding on them
                n = len(p.value) if isinstance(p.value, list | tuple | array) else 0
                if p.name in law and n > MAX_COEFFICIENTS:
                    return (f"controller law refused ({', '.join(law)}): {p.name} has {n} "
                            f"coefficients (at most {MAX_COEFFICIENTS})")  # fmt: skip
            try:
                self._candidate = build_law(candidate, self.setup)
            except (ClidError, ValueError, TypeError, ArithmeticError) as exc:
                return f"controller law refused ({', '.join(law)}): {exc}"
            return None

        res = c.check_settings(self.cs, params, whole)
        if law and not res.successful and not res.reason.startswith("controller law refused"):
            res = c.reject(f"controller law refused ({', '.join(law)}): {res.reason}")
        if law and not res.successful:
            self.refused += 1
            self.node.get_logger().warning(f"{res.reason}; the law in force is kept")
        return res

    def _apply(self, params: list[Parameter]) -> None:
        names = c.apply_settings(self.cs, params)
        if self._candidate is not None and any(is_law_parameter(n) for n in names):
            self.node.get_logger().info(
                f"new controller law {self._candidate.kind} accepted "
                f"({', '.join(sorted(names))}): switched in at the next sample"
            )
            with self._lock:
                self.pending, self._candidate = self._candidate, None
                self._pending_model = self._from_model
        self.other([n for n in names if not is_law_parameter(n)])

    def at_boundary(self, stamp: int) -> bool:
        """Before the measurement ``stamp`` is answered: switch in the accepted law, if any
        (True: the caller re-publishes the description)."""
        if self.pending is None:
            return False
        with self._lock:
            new, self.pending = self.pending, None
            from_model, self._pending_model = self._pending_model, False
        if new is None:
            return False
        try:
            self.control.switch(new)
        except ClidError as exc:  # the past is finite by construction: not expected
            self.node.get_logger().error(f"controller law not switched in: {exc}")
            return False
        self.setup.controller = self.control.controller
        self.index += 1
        self.models_switched += from_model
        self.stamp = stamp
        self.node.get_logger().info(
            f"controller law switch {self.index}: {new.kind} from stamp {stamp} ns"
        )
        return True

    def description(self, setpoint: float) -> dict[str, Any]:
        """The latched description of the law in force (with ``switch_stamp`` and
        ``switch_index`` after a switch)."""
        d = controller_description(self.setup, setpoint)
        if self.index:
            d["switch_stamp"] = self.stamp
            d["switch_index"] = self.index
        if self.identified:
            d["model_source"] = "identified"
            d["identified_models"] = self.models_switched
        return d


def identified_law(controller: Controller, dims: list[tuple[str, int, int]],
                   data: list[float], offset: int = 0) -> list[float] | None:  # fmt: skip
    """The ``dmc.step_response`` value of a received step response (its layout ``dims``,
    ``data``, ``data_offset``): decoded (:func:`~clid_ros.core.stepmsg.decode_step`, raises
    :class:`DataError`) and cut or held to the model length ``N`` of ``controller`` (the DMC in
    force); None when ``controller`` is no DMC."""
    step = decode_step(dims, data, offset)
    model = getattr(controller, "step_response", None)
    if controller.kind != "dmc" or model is None:
        return None
    return fit_model_length(step, len(model))


class ExcitationInput:
    """The excitation samples a controller answers with. Lock-step: ``x(k)`` by its stamp
    (:meth:`take`, the answer waits for it). Real time: a zero-order hold of the samples
    (:meth:`at`: the sample of the latest stamp ``≤ t``, or the last one used, 0 before the
    first), the excitation node publishing ahead."""

    def __init__(self, realtime: bool) -> None:
        self.realtime = realtime
        self.pending: dict[int, float] = {}
        self.latest = 0.0
        self.ahead: deque[tuple[int, float]] = deque()  # realtime: (stamp, x) in stamp order

    def add(self, stamp: int, x: float) -> None:
        if self.realtime:
            if self.ahead and stamp <= self.ahead[-1][0]:
                self.ahead.clear()  # the excitation restarted: its new grid from here on
            self.ahead.append((stamp, x))
        else:
            self.pending[stamp] = x

    def take(self, stamp: int) -> float | None:
        """Lock-step: ``x(stamp)`` (removed), or None if it has not come yet."""
        return self.pending.pop(stamp, None)

    def at(self, stamp: int) -> float:
        """Real time: the excitation in effect at ``stamp`` (zero-order hold of its samples)."""
        ahead = self.ahead
        while ahead and ahead[0][0] <= stamp:
            self.latest = ahead.popleft()[1]
        return self.latest

    def drop_before(self, stamp: int) -> None:
        """Lock-step: forget samples older than ``stamp`` once there are many (they can never
        be used)."""
        if len(self.pending) > 100_000:
            for s in [s for s in self.pending if s < stamp]:
                del self.pending[s]


class ControllerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", start_parameter_services=False, **kwargs)
        self.param_service = c.GroupedParameterService(self, is_law_parameter)
        self.done = False
        # the setpoint's default is the scenario's: declared once the scenario is built
        cs, s = declare_controller(self, ControllerSettings)
        self.settings, self.setup = cs, s
        self.mode = cs.mode
        self.wait_for = cs.wait_for_subscribers
        self.setpoint = float(cs.setpoint)  # type: ignore[arg-type]
        self.loop = ControllerStep(s.controller, s.injection, self.setpoint)
        self.law = LawSwitch(self, cs, s, self.loop, self._apply_settings)
        #: bytes on clid/y, clid/excitation that are no JointState: counted, logged, dropped
        self.decoder = c.LoopDecoder(c.LogLimiter(self.get_logger().warning))
        self.encoder = wire.JointStateEncoder(wire.U_CHANNELS)
        self.ts_ns = c.seconds_to_ns(s.sample_time)
        #: stamp -> (y, u_applied, held) of the plant's message
        self.pending_y: dict[int, tuple[float, float, float]] = {}
        self.x = ExcitationInput(self.mode == "realtime")
        self.matched = False
        self.last_answered = -1
        self.answered = 0
        self.pub_u = self.create_publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
        self.pub_desc = self.create_publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
        self.create_subscription(JointState, c.TOPIC_Y, self.on_y, c.LOOP_QOS, raw=True)
        self.sub_x = self.create_subscription(JointState, c.TOPIC_X, self.on_x, c.LOOP_QOS,
                                              raw=True)  # fmt: skip
        self.create_timer(0.01, self.flush)
        self.get_logger().info(
            f"controller {s.controller.description()['type']} for {s.name}, "
            f"{s.injection} injection, {self.mode}"
        )

    def _apply_settings(self, names: list[str]) -> None:
        if "setpoint" in names:
            self.setpoint = self.loop.setpoint = float(self.settings.setpoint)  # type: ignore[arg-type]
            self.get_logger().info(f"setpoint changed to {self.setpoint}")

    def publish_description(self) -> None:
        self.pub_desc.publish(c.json_msg(self.law.description(self.setpoint)))

    # -- samples ------------------------------------------------------------------------------
    def on_y(self, data: bytes) -> None:
        got = self.decoder.channels("y", data)
        if got is None:
            return
        stamp, vals = got
        self.pending_y[stamp] = (vals.get("y", math.nan), vals.get("u_applied", math.nan),
                                 vals.get("held", math.nan))  # fmt: skip
        self.flush()

    def on_x(self, data: bytes) -> None:
        got = self.decoder.channels("excitation", data)
        if got is None:
            return
        stamp, vals = got
        self.x.add(stamp, vals.get("x", math.nan))
        if self.mode == "lockstep":
            self.flush()

    def flush(self) -> None:
        """Answer every measurement whose excitation sample is there (in stamp order)."""
        if not self.matched:
            if self.pub_u.get_subscription_count() < self.wait_for:
                return
            if (self.mode == "realtime" and self.settings.wait_for_excitation
                    and self.sub_x.get_publisher_count() < 1):  # fmt: skip
                return  # real time: an answer without its excitation sample is a wrong one
            self.matched = True
            # the description doubles as "ready": published once every consumer of clid/u is
            # matched (a real-time plant waits for it before its first sample)
            self.publish_description()
        if not self.pending_y:
            return
        for stamp in sorted(self.pending_y):
            if self.mode == "lockstep":
                x = self.x.take(stamp)
                if x is None:
                    return
            else:
                x = self.x.at(stamp)
            self.answer(stamp, self.pending_y.pop(stamp), x)
            self.last_answered = stamp
        # excitation samples older than the last answered measurement can never be used
        self.x.drop_before(self.last_answered)

    def answer(self, stamp: int, plant: tuple[float, float, float], x: float) -> None:
        """The core's controller step (:class:`clid_ros.core.closedloop.ControllerStep`, as
        ``clid simulate`` runs it) on one measurement (``plant``: y, u_applied, held), published
        on clid/u. A law accepted since the last answer is switched in first (and the
        description re-published before this answer)."""
        if self.law.at_boundary(stamp):
            self.publish_description()
        a = self.loop.answer(plant[0], x)
        if self.loop.held:
            self.get_logger().warning(
                f"non-finite measurement y at stamp {stamp} ns: holding the previous output"
            )
        self.pub_u.publish(self.encoder.encode(stamp, (*a, plant[1], plant[2])))
        self.answered += 1


def main(args: list[str] | None = None) -> int:
    return c.run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
