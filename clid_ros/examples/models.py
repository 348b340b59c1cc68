"""The true models of the example robot, discretised exactly (zero-order hold); no ROS import.

Joint (:class:`JointModel`), per joint with inertia ``J`` and viscous damping ``b`` driven by the
effort ``τ``::

    J dv/dt = −b v + τ,      dp/dt = v

Over one period ``T`` with ``τ`` held constant (zero-order hold) the exact solution is
``v(t) = v∞ + (v(k) − v∞) e^{−b t/J}`` with ``v∞ = τ/b``, so::

    v(k+1) = a v(k) + b0 τ(k),                a = exp(−b T/J),  b0 = (1 − a)/b
    p(k+1) = p(k) + c_v v(k) + c_τ τ(k),      c_v = (J/b)(1 − a),  c_τ = (T − c_v)/b

(``c_v v + c_τ τ = ∫₀ᵀ v(t) dt``). The velocity per effort is the discrete transfer function
``G(q⁻¹) = b0 q⁻¹/(1 − a q⁻¹)`` (static gain ``1/b``). Defaults at 100 Hz (``T = 0.01 s``):
shoulder ``J = 0.5, b = 1.0``: ``a = 0.9801986733067553``, ``b0 = 0.019801326693244747``;
elbow ``J = 0.2, b = 0.5``: ``a = 0.9753099120283326``, ``b0 = 0.04938017594333477``.

Base (:class:`BaseModel`), the forward speed ``v`` and the yaw rate ``ω`` of a differential-drive
base follow first-order lags of their commands (time constant ``τ``, gain ``K``),
``τ dv/dt = −v + K cmd``, discretised exactly::

    v(k+1) = a_v v(k) + (1 − a_v) K_v cmd_v(k),     a_v = exp(−T/τ_v)
    ω(k+1) = a_ω ω(k) + (1 − a_ω) K_ω cmd_ω(k),     a_ω = exp(−T/τ_ω)

so ``G_ω(q⁻¹) = (1 − a_ω) K_ω q⁻¹/(1 − a_ω q⁻¹)``. Defaults at 50 Hz (``T = 0.02 s``):
``τ_v = 0.3, K_v = 1.0``: ``a_v = 0.9355069850316178``, ``b_v = 0.06449301496838222``;
``τ_ω = 0.2, K_ω = 0.9``: ``a_ω = 0.9048374180359595``, ``b_ω = 0.08564632376763644``.
The yaw integrates ``ω`` exactly (``∫ω dt`` as for the joint's position); ``x, y`` advance by the
exact distance ``∫v dt`` along the mean heading of the period (second-order accurate; the pose
is not part of the identified models).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..core.errors import ParameterError

FloatArray = NDArray[np.float64]


def _positive(name: str, values: Sequence[float]) -> FloatArray:
    arr = np.array(values, dtype=float)
    if arr.ndim != 1 or not np.all(np.isfinite(arr)) or not np.all(arr > 0.0):
        raise ParameterError(f"{name} must be finite and > 0, got {list(values)!r}")
    return arr


def _check_sample_time(sample_time: float) -> float:
    if not (math.isfinite(sample_time) and sample_time > 0.0):
        raise ParameterError(f"sample time must be finite and > 0, got {sample_time!r}")
    return float(sample_time)


class JointModel:
    """Joints ``J dv/dt = −b v + τ`` stepped exactly over ``sample_time`` (module docstring).

    ``inertia`` and ``damping`` hold one value per joint (> 0). :attr:`a`, :attr:`b0` are the
    velocity recursion's coefficients, :attr:`c_v`, :attr:`c_tau` the position's; the state
    :attr:`p`, :attr:`v` starts at rest.
    """

    def __init__(
        self, inertia: Sequence[float], damping: Sequence[float], sample_time: float
    ) -> None:
        J = _positive("inertia", inertia)
        b = _positive("damping", damping)
        if J.shape != b.shape:
            raise ParameterError(
                f"inertia and damping must have one value per joint, got {len(J)} and {len(b)}"
            )
        T = _check_sample_time(sample_time)
        self.sample_time = T
        self.a: FloatArray = np.exp(-b * T / J)
        self.b0: FloatArray = (1.0 - self.a) / b
        self.c_v: FloatArray = J / b * (1.0 - self.a)
        self.c_tau: FloatArray = (T - self.c_v) / b
        self.p: FloatArray = np.zeros_like(J)
        self.v: FloatArray = np.zeros_like(J)

    def step(self, tau: FloatArray) -> None:
        """Advance one period with the effort ``tau`` held over it."""
        self.p = self.p + self.c_v * self.v + self.c_tau * tau
        self.v = self.a * self.v + self.b0 * tau


class BaseModel:
    """A differential-drive base: first-order lags of ``v`` and ``ω`` (module docstring)."""

    def __init__(
        self,
        tau_linear: float,
        tau_angular: float,
        gain_linear: float,
        gain_angular: float,
        sample_time: float,
    ) -> None:
        tau = _positive("tau_linear, tau_angular", [tau_linear, tau_angular])
        gain = np.array([gain_linear, gain_angular], dtype=float)
        if not np.all(np.isfinite(gain)):
            raise ParameterError(
                f"gain_linear, gain_angular must be finite, got {gain_linear!r}, {gain_angular!r}"
            )
        T = _check_sample_time(sample_time)
        self.sample_time = T
        #: [linear, angular]
        self.a: FloatArray = np.exp(-T / tau)
        self.b0: FloatArray = (1.0 - self.a) * gain
        self._c_x: FloatArray = tau * (1.0 - self.a)  # ∫₀ᵀ of the free response per x(k)
        self._c_cmd: FloatArray = gain * (T - self._c_x)  # ∫₀ᵀ of the forced one per cmd
        self.twist: FloatArray = np.zeros(2)  # [v, ω]
        self.x = self.y = self.yaw = 0.0

    def step(self, cmd: FloatArray) -> None:
        """Advance one period with the command ``[cmd_v, cmd_ω]`` held over it."""
        distance, turn = self._c_x * self.twist + self._c_cmd * cmd
        heading = self.yaw + 0.5 * turn
        self.x += distance * math.cos(heading)
        self.y += distance * math.sin(heading)
        self.yaw = math.remainder(self.yaw + turn, math.tau)
        self.twist = self.a * self.twist + self.b0 * cmd
