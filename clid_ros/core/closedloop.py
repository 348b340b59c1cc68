"""Closed-loop simulation, one sample at a time, in exactly the order the ROS nodes use.

Per sample ``t`` (the lock-step timing of README, "Clocks"):

1. the plant measures ``y(t)`` (depends on ``u(t−1)``, … and the noise at ``t``);
2. the excitation node produces ``x(t)``;
3. the controller computes ``u_c(t)`` from ``y(t)`` and the reference
   ``r(t) = setpoint + x(t)`` (setpoint injection) or ``r(t) = setpoint`` (actuator injection);
4. the plant input is ``u(t) = u_c(t)`` or ``u_c(t) + x(t)`` (actuator injection), and the plant
   advances.

Because the nodes call the same core objects in the same order, ``clid simulate`` and a lock-step
``clid launch`` produce bit-identical signals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import DataError
from .scenarios import Setup


@dataclass
class LoopData:
    """Sampled closed-loop signals: ``t`` [s], reference ``r``, plant input ``u``, output ``y``,
    and for actuator injection the excitation ``ru`` added to the controller output."""

    t: NDArray[np.float64]
    r: NDArray[np.float64]
    u: NDArray[np.float64]
    y: NDArray[np.float64]
    ru: NDArray[np.float64] | None = None

    @property
    def injection(self) -> str:
        return "actuator" if self.ru is not None else "setpoint"

    def __len__(self) -> int:
        return int(self.y.size)

    def excitation(self, injection: str | None = None) -> NDArray[np.float64]:
        """Signal entering the predictor through ``T``: ``r`` (setpoint) or ``ru`` (actuator)."""
        inj = injection or self.injection
        if inj == "actuator":
            if self.ru is None:
                raise DataError("actuator injection needs the column 'ru' (excitation at u)")
            return self.ru
        return self.r

    def columns(self) -> dict[str, NDArray[np.float64]]:
        cols = {"t": self.t, "r": self.r, "u": self.u, "y": self.y}
        if self.ru is not None:
            cols["ru"] = self.ru
        return cols


class LoopStepper:
    """The sample loop of :func:`simulate`, exposed one sample at a time."""

    def __init__(self, setup: Setup) -> None:
        self.setup = setup
        self.actuator = setup.injection == "actuator"

    def step(self) -> tuple[float, float, float, float]:
        """Advance one sample; returns ``(r(t), u(t), y(t), x(t))``."""
        s = self.setup
        y = s.plant.output()
        x = s.excitation.next()
        r = s.setpoint if self.actuator else s.setpoint + x
        uc = s.controller.step(y, r)
        u = uc + x if self.actuator else uc
        s.plant.advance(u)
        return r, u, y, x


def simulate(setup: Setup) -> LoopData:
    """Run ``setup.samples`` samples of the closed loop from rest."""
    n = setup.samples
    stepper = LoopStepper(setup)
    out = np.zeros((n, 4))
    for k in range(n):
        out[k] = stepper.step()
    t = np.arange(n, dtype=float) * float(setup.sample_time)
    ru = out[:, 3].copy() if stepper.actuator else None
    return LoopData(t=t, r=out[:, 0].copy(), u=out[:, 1].copy(), y=out[:, 2].copy(), ru=ru)
