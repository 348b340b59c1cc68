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
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, TypeVar

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import wire
from ..core.closedloop import ControllerStep
from ..core.errors import ClidError
from ..core.scenarios import Setup
from ..settings import ControllerSettings, spec_of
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
    injection, sample time, scenario, setpoint, model orders."""
    d = setup.controller.description()
    d.update({
        "injection": setup.injection,
        "sample_time": setup.sample_time,
        "scenario": setup.name,
        "setpoint": setpoint,
        "model": setup.model,
    })  # fmt: skip
    return d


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
        super().__init__("controller", **kwargs)
        self.done = False
        # the setpoint's default is the scenario's: declared once the scenario is built
        cs, s = declare_controller(self, ControllerSettings)
        self.settings, self.setup = cs, s
        self.mode = cs.mode
        self.wait_for = cs.wait_for_subscribers
        self.setpoint = float(cs.setpoint)  # type: ignore[arg-type]
        c.watch_settings(self, cs, self._apply_settings)
        self.loop = ControllerStep(s.controller, s.injection, self.setpoint)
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
        self.pub_desc.publish(c.json_msg(controller_description(self.setup, self.setpoint)))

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
        on clid/u."""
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
