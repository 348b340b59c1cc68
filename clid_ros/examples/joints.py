"""``example_joints``: a two-joint robot simulated in real time, the way a ros2_control robot
with a ``joint_state_broadcaster`` and an effort ``forward_command_controller`` looks from
outside: ``sensor_msgs/JointState`` on ``/joint_states``, ``std_msgs/Float64MultiArray`` efforts
on ``/effort_controller/commands``.

Model (:class:`clid_ros.examples.models.JointModel`), per joint ``J dv/dt = −b v + τ``,
``dp/dt = v``, exact with zero-order hold over ``T = round(1e9/rate)`` ns::

    v(k+1) = a v(k) + b0 τ(k),                a = exp(−b T/J),  b0 = (1 − a)/b
    p(k+1) = p(k) + c_v v(k) + c_τ τ(k),      c_v = (J/b)(1 − a),  c_τ = (T − c_v)/b

(``c_v v(k) + c_τ τ(k)`` is the exact ``∫ v dt`` over the period). Velocity per effort:
``G(q⁻¹) = b0 q⁻¹/(1 − a q⁻¹)``. Defaults at 100 Hz: shoulder ``a = 0.9801986733067553``,
``b0 = 0.019801326693244747``; elbow ``a = 0.9753099120283326``, ``b0 = 0.04938017594333477``.

Timing. A sampler thread wakes at each instant ``t_k = t0 + k·T`` of the system clock (``t0`` a
multiple of ``T``) and there:

1. (``k ≥ 1``) takes the latest valid command received before ``t_k`` as ``τ(k−1)`` and advances
   the state from ``k−1`` to ``k`` with it — the command that answered the state published at
   ``t_{k−1}`` (a PID answers within about a millisecond) acts as the effort over
   ``[t_{k−1}, t_k)``, i.e. the loop is the discrete one of ``G`` with ``τ(k) = PID(y(k))``;
2. publishes the JointState of instant ``k``: ``header.stamp = t_k`` exactly (integer ns),
   ``name = joints``, ``position = p(k)``, ``velocity = v(k) + noise`` (Gaussian, std ``noise``,
   seeded by ``seed``), ``effort = τ(k−1)``, the effort that was applied over the period that
   ended at ``t_k`` (0 at ``k = 0``). So the records obey ``v(k) = a v(k−1) + b0 effort(k)``
   with the effort field of the *same* message.

Before any command the effort is 0. A late answer (no new command between ``t_{k−1}`` and
``t_k``, once a first command came) holds the previous effort and is counted (``late``); of
several commands between two instants the latest is applied and the others are counted
(``superseded``). A command of the wrong length or with a non-finite value is counted
(``bad_commands``), logged (once, then at a rate) and ignored. The counters are on
``~/status`` (std_msgs/String JSON, every second) and in the last log line.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.errors import ParameterError
from ..nodes import common as c
from ..runtime.instants import InstantSampler
from . import node_util as nu
from .models import FloatArray, JointModel
from .sampler import CommandHold

NODE_NAME = "example_joints"


class JointsNode(nu.SimulatorNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        d = nu.declare
        names = d(self, "joints", ["shoulder", "elbow"], "joint names, in command order")
        inertia = d(self, "inertia", [0.5, 0.2], "J of each joint [kg m²]")
        damping = d(self, "damping", [1.0, 0.5], "b of each joint [N m s/rad]")
        rate = d(self, "rate", 100.0, "sample rate [Hz]; T = round(1e9/rate) ns")
        self.noise = float(d(self, "noise", 0.01, "std of the velocity measurement noise"))
        seed = d(self, "seed", 0, "seed of the measurement noise")
        command_topic = d(
            self,
            "command_topic",
            "/effort_controller/commands",
            "effort commands in (std_msgs/Float64MultiArray, one per joint)",
        )
        state_topic = d(self, "state_topic", "/joint_states", "sensor_msgs/JointState out")
        self.names = nu.check_names("joints", names)
        if len(inertia) != len(self.names) or len(damping) != len(self.names):
            raise ParameterError(
                f"inertia and damping must have one value per joint "
                f"({len(self.names)}), got {len(inertia)} and {len(damping)}"
            )
        if not (np.isfinite(self.noise) and self.noise >= 0.0):
            raise ParameterError(f"noise must be finite and >= 0, got {self.noise!r}")
        if seed < 0:
            raise ParameterError(f"seed must be >= 0, got {seed}")
        period_ns = nu.check_rate(rate)
        self.model = JointModel(inertia, damping, period_ns / 1e9)
        self.rng = np.random.default_rng(seed)
        n = len(self.names)
        self.hold: CommandHold[FloatArray] = CommandHold(np.zeros(n))
        self.bad_commands = 0
        self.warn = c.LogLimiter(self.get_logger().warning)
        self.pub = self.create_publisher(JointState, state_topic, nu.QOS)
        self.create_subscription(Float64MultiArray, command_topic, self.on_command, nu.SUB_QOS)
        self.status = nu.Status(self, self.status_fields)
        self.create_timer(5.0, self.warn.flush)
        self.sampler = InstantSampler(period_ns, self.on_instant)
        self.sampler.start()
        self.get_logger().info(
            f"{n} joints {self.names} at {rate} Hz: a = {self.model.a.tolist()}, "
            f"b0 = {self.model.b0.tolist()}; {state_topic} out, {command_topic} in"
        )

    def on_command(self, msg: Float64MultiArray) -> None:
        got = nu.float_array(msg.data, len(self.names))
        if isinstance(got, str):
            self.bad_commands += 1
            self.warn("bad_command", f"bad effort command ({got}): ignored "
                                     f"(total {self.bad_commands})")  # fmt: skip
            return
        self.hold.put(got)

    def on_instant(self, k: int, stamp_ns: int) -> None:
        """The sampler thread at instant ``k`` (module docstring)."""
        tau = np.zeros(len(self.names))
        if k > 0:
            tau, late = self.hold.take()
            if late:
                self.warn("late", f"no effort command since the previous instant at k = {k}: "
                                  f"holding it (total {self.hold.late})")  # fmt: skip
            self.model.step(tau)
        msg = JointState()
        msg.header.stamp = c.ns_to_stamp(stamp_ns)
        msg.name = self.names
        msg.position = self.model.p.tolist()
        v = self.model.v
        if self.noise > 0.0:
            v = v + self.noise * self.rng.standard_normal(v.shape)
        msg.velocity = v.tolist()
        msg.effort = tau.tolist()
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return c.run_node(JointsNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
