"""``loop`` node: the simulated plant and the controller stepped in one process.

What a real robot's ``ros2_control`` loop is: read the sensor, compute the law, write the
actuator, in one thread of one process, with nothing on the wire in between. The node is the
``plant`` node (:class:`clid_ros.nodes.plant.PlantNode`, its sampler thread and status) with the
``controller`` node's pieces (:func:`clid_ros.nodes.controller.declare_controller`,
:class:`clid_ros.nodes.controller.ExcitationInput`, the description) and the core's
:class:`clid_ros.core.closedloop.ControllerStep` in place of the ``clid/u`` subscription. It
publishes exactly what the two nodes publish — ``clid/y`` (``y, u_applied, held``), ``clid/u``
(the seven :data:`clid_ros.wire.U_CHANNELS`, stamped like the measurement they answer), the
latched ``clid/controller/description`` and ``clid/status/plant`` — so that the excitation,
estimator, recorder, monitor and ``clid identify`` of a recording work unchanged; it subscribes
only ``clid/excitation``. ``clid launch --loop-process single`` starts it instead of the two.

* **lockstep**: for k = 0, 1, …, once ``x(k)`` (stamp ``k·T``) has come, the plant measures
  ``y(k)``, the controller answers, both are published and the plant advances: the order of
  :class:`clid_ros.core.closedloop.LoopStepper`, so the signals of ``clid simulate`` bit for bit.
* **realtime**: the plant's sampler thread, at each instant ``t_k = t0 + k·T``: applies the
  answer to ``y(k−1)``, measures ``y(k)``, answers it with the excitation in effect at ``t_k``
  (the latest stamp ``≤ t_k``; the excitation node publishes ahead) and publishes both. The
  plant node holds an answer that has not arrived when it takes the next sample (``late_u``);
  here the answer is computed before the next sample is taken, so none is late by that rule —
  the loop's own lateness is counted instead: ``overruns``, the samples whose answer was
  computed after the next instant ``t_{k+1}`` (the period was missed; a real actuator would have
  kept the previous command that much longer, the simulated plant does not see wall time), in
  the status and the final log line, with the instant → answer latency.

The controller law may be switched at runtime exactly as on the ``controller`` node (its
:class:`clid_ros.nodes.controller.LawSwitch`: one ``SetParameters`` / ``SetParametersAtomically``
call validated as a whole, the new law switched in bumplessly before the next measurement is
answered — in the sampler thread in real time — and the description re-published with
``switch_stamp`` and ``switch_index``).

After the last sample the node stays up (as the controller node does; the plant node ends):
its writers of ``clid/u`` and of the latched description must outlive their delivery.
"""

from __future__ import annotations

import math
import time
from typing import Any

from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import wire
from ..core.closedloop import ControllerStep
from ..settings import LoopNodeSettings, is_law_parameter
from . import common as c
from .controller import ExcitationInput, LawSwitch, declare_controller
from .plant import STATUS_EVERY, PlantNode


class LoopNode(PlantNode):
    NODE_NAME = "loop"
    EXIT_WHEN_FINISHED = False  # as the controller node: clid/u and its description stay

    def __init__(self, **kwargs: Any) -> None:
        # the parameter services are the controller node's (a law set in one call together)
        super().__init__(start_parameter_services=False, **kwargs)

    # -- the plant node's hooks -------------------------------------------------------------------
    def _declare(self) -> LoopNodeSettings:  # type: ignore[override]
        cs, self.setup = declare_controller(self, LoopNodeSettings)
        return cs

    def _connect_inputs(self) -> None:
        cs = self.settings
        assert isinstance(cs, LoopNodeSettings)
        s = self.setup
        self.control = ControllerStep(s.controller, s.injection, float(cs.setpoint))  # type: ignore[arg-type]
        self.param_service = c.GroupedParameterService(self, is_law_parameter)
        self.law = LawSwitch(self, cs, s, self.control, self._apply_settings)
        self.x = ExcitationInput(self.mode == "realtime")
        self.u_encoder = wire.JointStateEncoder(wire.U_CHANNELS)
        self.described = False
        #: real time: the answer to the last measurement
        self._u_next = math.nan
        #: real time: answers computed after the next sampling instant (the loop overran)
        self.overruns = 0
        self.pub_u = self.create_publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
        self.pub_desc = self.create_publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
        self.sub_x = self.create_subscription(JointState, c.TOPIC_X, self.on_x, c.LOOP_QOS,
                                              raw=True)  # fmt: skip
        self.get_logger().info(
            f"loop: plant and controller {s.controller.description()['type']} in one process, "
            f"{s.injection} injection"
        )

    def _inputs_ready(self) -> bool:
        cs = self.settings
        assert isinstance(cs, LoopNodeSettings)
        if self.pub_u.get_subscription_count() < cs.wait_for_u_subscribers:
            return False
        if (self.mode == "realtime" and cs.wait_for_excitation
                and self.sub_x.get_publisher_count() < 1):  # fmt: skip
            return False  # real time: an answer without its excitation sample is a wrong one
        if not self.described:
            self.described = True
            self.publish_description()
        return True

    def publish_description(self) -> None:
        self.pub_desc.publish(c.json_msg(self.law.description(self.control.setpoint)))

    def _start_lockstep(self) -> None:
        self.pump()

    def _status_extra(self) -> dict[str, Any]:
        return {"overruns": self.overruns}

    def _apply_settings(self, names: list[str]) -> None:
        if "setpoint" in names:
            self.control.setpoint = float(self.settings.setpoint)  # type: ignore[attr-defined]
            self.get_logger().info(f"setpoint changed to {self.control.setpoint}")

    # -- one sample -------------------------------------------------------------------------------
    def answer(self, x: float, stamp: int) -> tuple[tuple[float, ...], tuple[float, float, float]]:
        """Measure ``y`` (stamped ``stamp``) and answer it (:class:`ControllerStep`; a law
        accepted since the last answer is switched in first and the description re-published):
        the ``clid/u`` values and the ``clid/y`` values (``y``, the input applied over the
        period that ended now, held)."""
        if self.law.at_boundary(stamp):
            self.publish_description()
        y, applied, held = self.loop.measure()
        a = self.control.answer(y, x)
        if self.control.held:
            self.get_logger().warning(
                f"non-finite measurement y at sample {self.k}: holding the previous output"
            )
        return (*a, applied, held), (a.y, applied, held)

    def publish(self, stamp: int, u_vals: tuple[float, ...], y_vals: tuple[float, ...]) -> None:
        self.pub_y.publish(self.encoder.encode(stamp, y_vals))
        self.pub_u.publish(self.u_encoder.encode(stamp, u_vals))

    def on_x(self, data: bytes) -> None:
        got = self.decoder.channels("excitation", data)
        if got is None:
            return
        stamp, vals = got
        with self._lock:
            self.x.add(stamp, vals.get("x", math.nan))
        if self.mode == "lockstep":
            self.pump()

    # -- lock-step ------------------------------------------------------------------------------
    def pump(self) -> None:
        """Run every sample whose excitation has come (LoopStepper.step's order)."""
        while self.started and not self.finished:
            stamp = self.k * self.ts_ns
            x = self.x.take(stamp)
            if x is None:
                break
            u_vals, y_vals = self.answer(x, stamp)
            self.publish(stamp, u_vals, y_vals)
            self.advance(u_vals[0])
            self.k += 1
            if 0 < self.samples <= self.k:
                self.finish()
                return
            if self.k % STATUS_EVERY == 0:
                self.publish_status()  # progress for the excitation's look-ahead
        self.x.drop_before(self.k * self.ts_ns)

    # -- real time --------------------------------------------------------------------------------
    def rt_sample(self) -> None:
        """One real-time sample (called with ``self._lock`` held, by the sampler thread)."""
        stamp = self.t0_ns + self.k * self.ts_ns
        if self.k > 0:
            self.advance(self._u_next)  # computed in this thread before this sample: never late
        u_vals, y_vals = self.answer(self.x.at(stamp), stamp)
        done = time.time_ns()
        self._u_next = u_vals[0]
        if done > stamp + self.ts_ns:
            self.overruns += 1
        self.answer_delay.add(done - stamp)
        self.publish(stamp, u_vals, y_vals)
        self.sample_delay.add(time.time_ns() - stamp)
        self.k += 1
        if 0 < self.samples <= self.k:
            # at once, not one period later: the final status and log line come before the
            # estimator's result (the node stays up, so nothing it published is cut off)
            self.finish()


def main(args: list[str] | None = None) -> int:
    return c.run_node(LoopNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
