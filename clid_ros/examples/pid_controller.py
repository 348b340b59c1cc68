"""``example_pid``: a PID node in the style of ros2_controllers' ``pid_controller`` — the user's
controller, not clid's.

Each degree of freedom (``dof_names``) has a :class:`clid_ros.examples.pid.Pid`, the
``control_toolbox`` difference equation::

    e(k) = r(k) − y(k)
    u(k) = kp e(k) + I(k−1) + kd (e(k) − e(k−1))/dt,     I(k) = I(k−1) + ki dt e(k)

(zero initial conditions: ``I(−1) = 0``, ``e(−1) = 0``) with ``y(k)`` the measured velocity of the
state message ``k`` and ``dt`` the difference of consecutive header stamps in s (the first
message: ``dt = 1/rate``). One command message is published per state message, data in dof order.
``r`` is the latest reference received (0 before any).

Interfaces (``interface``, read-only):

* ``joint`` (default): state ``sensor_msgs/JointState`` on ``/joint_states`` (the velocity of
  each dof selected by joint *name*), command ``std_msgs/Float64MultiArray`` on
  ``/effort_controller/commands``, reference ``Float64MultiArray`` on ``/pid_controller/reference``;
  ``dof_names`` default ``["shoulder", "elbow"]``, ``rate`` 100 Hz.
* ``twist`` (a mobile base): state ``nav_msgs/Odometry`` on ``/odom`` (``twist.twist.linear.x``
  for dof ``linear_x``, ``twist.twist.angular.z`` for ``angular_z``, likewise the other axes),
  command ``geometry_msgs/Twist`` on ``/cmd_vel``, reference ``Float64MultiArray`` ``[v, ω]`` on
  ``/base_controller/reference``; ``dof_names`` default ``["linear_x", "angular_z"]``,
  ``rate`` 50 Hz.

The interface chooses the defaults of the topics, ``dof_names`` and ``rate``; a value the user
sets wins. Gains ``gains.<dof>.p``, ``gains.<dof>.i``, ``gains.<dof>.d`` (runtime-changeable; a
change keeps the integral, as ``control_toolbox``'s ``set_gains`` does). Defaults
(:data:`DEFAULT_GAINS`, ``p = 1, i = d = 0`` for other names) checked on the exact discrete
models of :mod:`clid_ros.examples.models`: the closed-loop polynomial ``A S + B R`` with
``A = 1 − a q⁻¹``, ``B = b0 q⁻¹``, ``S = 1 − q⁻¹``,
``R = kp (1 − q⁻¹) + ki dt q⁻¹ + (kd/dt)(1 − q⁻¹)²`` (d = 0: degree 2) has the roots

* shoulder ``p = 4, i = 8`` at 100 Hz: ``0.97993258, 0.92106078`` (time constants 0.49, 0.12 s);
* elbow ``p = 2, i = 5`` at 100 Hz: ``0.97489436, 0.90165520`` (0.39, 0.097 s);
* linear_x ``p = 2, i = 6`` at 50 Hz: ``0.94350192, 0.86301904`` (0.34, 0.14 s);
* angular_z ``p = 2, i = 10`` at 50 Hz: ``0.89167886, 0.84186591`` (0.17, 0.12 s);

all real and inside the unit circle. Each slow root nearly cancels the zero ``1 − ki dt/kp`` of
``R`` (0.98, 0.975, 0.94, 0.90), so a reference step is followed without oscillation (overshoot
below 0.2 %) at the speed of the fast root.

Bad input is counted on ``~/status`` (std_msgs/String JSON, every second), logged once then at
a rate, and never fatal: a reference of the wrong length or with a non-finite value
(``bad_references``: ignored, the previous one stays); a state message without one of the dofs,
with a non-finite value, or whose stamp is not after the previous one (``bad_states``: no
command for it, the robot holds the previous one). A state more than 1.5 nominal periods after
the previous one (states missed) is answered with that ``dt`` and counted (``gaps``).
"""

from __future__ import annotations

import math
from typing import Any

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ..core.errors import ParameterError
from ..nodes import common as c
from . import node_util as nu
from .pid import Pid

NODE_NAME = "example_pid"
INTERFACES = ("joint", "twist")
#: per interface: dof_names, state_topic, command_topic, reference_topic, rate
DEFAULTS: dict[str, tuple[list[str], str, str, str, float]] = {
    "joint": (["shoulder", "elbow"], "/joint_states", "/effort_controller/commands",
              "/pid_controller/reference", 100.0),
    "twist": (["linear_x", "angular_z"], "/odom", "/cmd_vel", "/base_controller/reference", 50.0),
}  # fmt: skip
#: (p, i, d) of the example robot's dofs (module docstring: the closed-loop roots)
DEFAULT_GAINS = {
    "shoulder": (4.0, 8.0, 0.0),
    "elbow": (2.0, 5.0, 0.0),
    "linear_x": (2.0, 6.0, 0.0),
    "angular_z": (2.0, 10.0, 0.0),
}
OTHER_GAINS = (1.0, 0.0, 0.0)
TWIST_AXES = tuple(f"{kind}_{axis}" for kind in ("linear", "angular") for axis in "xyz")


class PidNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        d = nu.declare
        self.interface = d(self, "interface", "joint", f"one of {', '.join(INTERFACES)}")
        if self.interface not in INTERFACES:
            raise ParameterError(
                f"interface must be one of {', '.join(INTERFACES)}, got {self.interface!r}"
            )
        names, state_topic, command_topic, reference_topic, rate = DEFAULTS[self.interface]
        self.dofs = nu.check_names("dof_names", d(self, "dof_names", names, "controlled dofs"))
        if self.interface == "twist":
            unknown = [n for n in self.dofs if n not in TWIST_AXES]
            if unknown:
                raise ParameterError(f"dof_names {unknown} are no Twist axes "
                                     f"({', '.join(TWIST_AXES)})")  # fmt: skip
        state_topic = d(self, "state_topic", state_topic, "measured state in")
        command_topic = d(self, "command_topic", command_topic, "command out")
        reference_topic = d(
            self,
            "reference_topic",
            reference_topic,
            "reference in (std_msgs/Float64MultiArray, one value per dof)",
        )
        rate = d(self, "rate", rate, "nominal rate [Hz]: dt = 1/rate for the first state")
        nu.check_rate(rate)
        self.first_dt = 1.0 / rate
        self.pids = []
        for dof in self.dofs:
            gains = [
                float(d(self, f"gains.{dof}.{g}", v, f"{g} gain of {dof}", read_only=False))
                for g, v in zip("pid", DEFAULT_GAINS.get(dof, OTHER_GAINS), strict=True)
            ]
            self.pids.append(Pid(*gains))
        self.check_gains()
        self.add_on_set_parameters_callback(self.on_set)
        self.add_post_set_parameters_callback(self.after_set)
        self.reference = [0.0] * len(self.dofs)
        self.prev_stamp: int | None = None
        self.states = 0
        self.bad_states = 0
        self.bad_references = 0
        self.gaps = 0
        self.warn = c.LogLimiter(self.get_logger().warning)
        if self.interface == "joint":
            self.pub = self.create_publisher(Float64MultiArray, command_topic, nu.QOS)
            self.create_subscription(JointState, state_topic, self.on_joint_state, nu.SUB_QOS)
        else:
            self.pub = self.create_publisher(Twist, command_topic, nu.QOS)
            self.create_subscription(Odometry, state_topic, self.on_odometry, nu.SUB_QOS)
        self.create_subscription(Float64MultiArray, reference_topic, self.on_reference, nu.SUB_QOS)
        self.status = nu.Status(self, self.status_fields)
        self.create_timer(5.0, self.warn.flush)
        gain_text = ", ".join(
            f"{n} p={p.kp} i={p.ki} d={p.kd}" for n, p in zip(self.dofs, self.pids, strict=True)
        )
        self.get_logger().info(
            f"PID ({self.interface}) of {self.dofs}: {state_topic} → {command_topic}, "
            f"reference {reference_topic}; gains {gain_text}"
        )

    # -- parameters -----------------------------------------------------------------------------
    def check_gains(self) -> None:
        for dof, p in zip(self.dofs, self.pids, strict=True):
            if not all(math.isfinite(g) for g in (p.kp, p.ki, p.kd)):
                raise ParameterError(f"gains.{dof}: gains must be finite, got "
                                     f"p={p.kp} i={p.ki} d={p.kd}")  # fmt: skip

    def on_set(self, params: list[Parameter]) -> SetParametersResult:
        for prm in params:
            if prm.name.startswith("gains.") and not (
                isinstance(prm.value, float) and math.isfinite(prm.value)
            ):
                return SetParametersResult(
                    successful=False, reason=f"{prm.name} must be a finite double"
                )
        return SetParametersResult(successful=True)

    def after_set(self, params: list[Parameter]) -> None:
        for prm in params:
            parts = prm.name.split(".")
            if len(parts) == 3 and parts[0] == "gains" and parts[1] in self.dofs:
                pid = self.pids[self.dofs.index(parts[1])]
                attr = {"p": "kp", "i": "ki", "d": "kd"}.get(parts[2])
                if attr is not None:
                    setattr(pid, attr, float(prm.value))

    # -- callbacks ------------------------------------------------------------------------------
    def on_reference(self, msg: Float64MultiArray) -> None:
        got = nu.float_array(msg.data, len(self.dofs))
        if isinstance(got, str):
            self.bad_references += 1
            self.warn("bad_reference", f"bad reference ({got}): ignored "
                                       f"(total {self.bad_references})")  # fmt: skip
            return
        self.reference = got.tolist()

    def on_joint_state(self, msg: JointState) -> None:
        try:
            y = [msg.velocity[msg.name.index(dof)] for dof in self.dofs]
        except (ValueError, IndexError):
            self.bad_state(f"no velocity of {self.dofs} in {list(msg.name)}")
            return
        self.control(c.stamp_to_ns(msg.header.stamp), y)

    def on_odometry(self, msg: Odometry) -> None:
        tw = msg.twist.twist
        y = [getattr(getattr(tw, kind), axis) for kind, axis in
             (dof.split("_") for dof in self.dofs)]  # fmt: skip
        self.control(c.stamp_to_ns(msg.header.stamp), y)

    def bad_state(self, why: str) -> None:
        self.bad_states += 1
        self.warn("bad_state", f"state message skipped ({why}; total {self.bad_states})")

    def control(self, stamp_ns: int, y: list[float]) -> None:
        """One PID sample per dof (module docstring) and its command."""
        if not all(math.isfinite(v) for v in y):
            self.bad_state(f"non-finite value in {y}")
            return
        if self.prev_stamp is None:
            dt = self.first_dt
        elif stamp_ns > self.prev_stamp:
            dt = (stamp_ns - self.prev_stamp) / 1e9
        else:
            self.bad_state(f"stamp {stamp_ns} ns not after the previous {self.prev_stamp} ns")
            return
        if dt > 1.5 * self.first_dt:
            self.gaps += 1  # states missed (the PID integrates over the whole dt)
        self.prev_stamp = stamp_ns
        self.states += 1
        u = [p.compute(r - v, dt) for p, r, v in zip(self.pids, self.reference, y, strict=True)]
        if self.interface == "joint":
            self.pub.publish(Float64MultiArray(data=u))
            return
        cmd = Twist()
        for dof, value in zip(self.dofs, u, strict=True):
            kind, axis = dof.split("_")
            setattr(getattr(cmd, kind), axis, value)
        self.pub.publish(cmd)

    def status_fields(self) -> dict[str, object]:
        return {
            "node": NODE_NAME, "states": self.states, "gaps": self.gaps,
            "bad_states": self.bad_states,
            "bad_references": self.bad_references, "reference": self.reference,
        }  # fmt: skip

    def destroy_node(self) -> None:
        f = self.status_fields()
        self.get_logger().info(f"{f['states']} states answered, {f['gaps']} gaps, "
                               f"{f['bad_states']} bad states, "
                               f"{f['bad_references']} bad references")  # fmt: skip
        self.status.publish()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return c.run_node(PidNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
