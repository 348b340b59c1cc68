"""``example_base``: a differential-drive base simulated in real time, seen as a mobile robot's
driver shows it: ``geometry_msgs/Twist`` on ``/cmd_vel`` in, ``nav_msgs/Odometry`` on ``/odom``
out (``header.frame_id = "odom"``, ``child_frame_id = "base_link"``).

Model (:class:`clid_ros.examples.models.BaseModel`): the forward speed and the yaw rate follow
first-order lags of their commands, exact with zero-order hold over ``T = round(1e9/rate)`` ns::

    v(k+1) = a_v v(k) + (1 − a_v) K_v cmd_v(k),     a_v = exp(−T/τ_v)
    ω(k+1) = a_ω ω(k) + (1 − a_ω) K_ω cmd_ω(k),     a_ω = exp(−T/τ_ω)

so ``ω`` per commanded ``ω``: ``G_ω(q⁻¹) = b_ω q⁻¹/(1 − a_ω q⁻¹)``, ``b_ω = (1 − a_ω) K_ω``
(likewise ``v``). Defaults at 50 Hz: ``a_v = 0.9355069850316178``, ``b_v = 0.06449301496838222``;
``a_ω = 0.9048374180359595``, ``b_ω = 0.08564632376763644``. The pose (x, y, yaw; the yaw as a
quaternion in ``pose.pose.orientation``) integrates the velocities (models docstring).

Timing as in :mod:`clid_ros.examples.joints`: at instant ``t_k = t0 + k·T`` the latest valid
Twist received before ``t_k`` is ``cmd(k−1)`` (the answer to the odometry of ``t_{k−1}``), the
state advances to ``k``, and the Odometry of ``t_k`` is published with ``header.stamp = t_k``
exactly and ``twist.twist.linear.x = v(k) + noise``, ``twist.twist.angular.z = ω(k) + noise``.
A late answer holds the previous command (``late``); a Twist with a non-finite ``linear.x`` or
``angular.z`` is counted (``bad_commands``) and ignored; the other Twist fields are ignored.
Counters on ``~/status`` (std_msgs/String JSON).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

from ..core.errors import ParameterError
from ..nodes import common as c
from ..runtime.instants import InstantSampler
from . import node_util as nu
from .models import BaseModel, FloatArray
from .sampler import CommandHold

NODE_NAME = "example_base"


class BaseNode(nu.SimulatorNode):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        d = nu.declare
        rate = d(self, "rate", 50.0, "sample rate [Hz]; T = round(1e9/rate) ns")
        tau_v = d(self, "tau_linear", 0.3, "time constant of the forward speed [s]")
        tau_w = d(self, "tau_angular", 0.2, "time constant of the yaw rate [s]")
        k_v = d(self, "gain_linear", 1.0, "static gain of the forward speed per command")
        k_w = d(self, "gain_angular", 0.9, "static gain of the yaw rate per command")
        self.noise = float(d(self, "noise", 0.005, "std of the velocity measurement noise"))
        seed = d(self, "seed", 0, "seed of the measurement noise")
        command_topic = d(self, "command_topic", "/cmd_vel", "geometry_msgs/Twist in")
        state_topic = d(self, "state_topic", "/odom", "nav_msgs/Odometry out")
        if not (np.isfinite(self.noise) and self.noise >= 0.0):
            raise ParameterError(f"noise must be finite and >= 0, got {self.noise!r}")
        if seed < 0:
            raise ParameterError(f"seed must be >= 0, got {seed}")
        period_ns = nu.check_rate(rate)
        self.model = BaseModel(tau_v, tau_w, k_v, k_w, period_ns / 1e9)
        self.rng = np.random.default_rng(seed)
        self.hold: CommandHold[FloatArray] = CommandHold(np.zeros(2))
        self.bad_commands = 0
        self.warn = c.LogLimiter(self.get_logger().warning)
        self.pub = self.create_publisher(Odometry, state_topic, nu.QOS)
        self.create_subscription(Twist, command_topic, self.on_command, nu.SUB_QOS)
        self.status = nu.Status(self, self.status_fields)
        self.create_timer(5.0, self.warn.flush)
        self.sampler = InstantSampler(period_ns, self.on_instant)
        self.sampler.start()
        self.get_logger().info(
            f"base at {rate} Hz: [v, ω] a = {self.model.a.tolist()}, "
            f"b0 = {self.model.b0.tolist()}; {state_topic} out, {command_topic} in"
        )

    def on_command(self, msg: Twist) -> None:
        cmd = np.array([msg.linear.x, msg.angular.z])
        if not np.all(np.isfinite(cmd)):
            self.bad_commands += 1
            self.warn("bad_command", f"bad Twist (linear.x, angular.z = {cmd.tolist()}): "
                                     f"ignored (total {self.bad_commands})")  # fmt: skip
            return
        self.hold.put(cmd)

    def on_instant(self, k: int, stamp_ns: int) -> None:
        if k > 0:
            cmd, late = self.hold.take()
            if late:
                self.warn("late", f"no Twist since the previous instant at k = {k}: "
                                  f"holding it (total {self.hold.late})")  # fmt: skip
            self.model.step(cmd)
        m = self.model
        msg = Odometry()
        msg.header.stamp = c.ns_to_stamp(stamp_ns)
        msg.header.frame_id = "odom"
        msg.child_frame_id = "base_link"
        msg.pose.pose.position.x = m.x
        msg.pose.pose.position.y = m.y
        msg.pose.pose.orientation.z = math.sin(m.yaw / 2.0)
        msg.pose.pose.orientation.w = math.cos(m.yaw / 2.0)
        twist = m.twist
        if self.noise > 0.0:
            twist = twist + self.noise * self.rng.standard_normal(2)
        msg.twist.twist.linear.x = float(twist[0])
        msg.twist.twist.angular.z = float(twist[1])
        self.pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return c.run_node(BaseNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
