"""The PID of ros2_controllers' ``pid_controller``: ``control_toolbox::Pid`` (no ROS import).

``control_toolbox/src/pid.cpp`` (ros-controls/control_toolbox, ``compute_command``, as in
master and in jazzy with ``antiwindup_strategy`` ``none``; see the ``control_toolbox`` form of
the README's PID section) forms the command from the integral accumulated *before* this sample,
then accumulates it::

    e(k) = r(k) − y(k)
    u(k) = kp e(k) + I(k−1) + kd (e(k) − e(k−1))/dt
    I(k) = I(k−1) + ki dt e(k)

with zero initial conditions ``I(−1) = 0``, ``e(−1) = 0`` (the first sample has the derivative
kick ``kd e(0)/dt``, as a freshly reset controller has). ``dt`` is the measured period of this
sample. No clamps, no dead band, no derivative filter.
"""

from __future__ import annotations


class Pid:
    """One degree of freedom's PID (module docstring); :meth:`compute` is one sample."""

    def __init__(self, kp: float, ki: float, kd: float) -> None:
        self.kp, self.ki, self.kd = kp, ki, kd
        self.i_term = 0.0
        self.e_prev = 0.0

    def compute(self, e: float, dt: float) -> float:
        """The command for the error ``e`` of this sample, ``dt`` s after the previous one."""
        u = self.kp * e + self.i_term + self.kd * (e - self.e_prev) / dt
        self.i_term += self.ki * dt * e
        self.e_prev = e
        return u

    def reset(self) -> None:
        self.i_term = 0.0
        self.e_prev = 0.0
