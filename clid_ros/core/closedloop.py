"""Closed-loop simulation, one sample at a time, in exactly the order the ROS nodes use.

Per sample ``t`` (the lock-step timing of README, "Clocks"):

1. the plant measures ``y(t)`` (depends on ``u(t−1)``, … and the noise at ``t``);
2. the excitation node produces ``x(t)``;
3. the controller computes ``u_c(t)`` from ``y(t)`` and the reference
   ``r(t) = setpoint + x(t)`` (setpoint injection) or ``r(t) = setpoint`` (actuator injection);
4. the plant input is ``u(t) = u_c(t)`` or ``u_c(t) + x(t)`` (actuator injection), and the plant
   advances.

Steps 3–4, from ``y(t)`` and ``x(t)``, are :class:`ControllerStep` (what the controller node runs
per measurement); the plant's side is :class:`PlantStep` (what the plant node runs per answer);
:class:`LoopStepper` chains the two for ``clid simulate``. The nodes call the same objects in
the same order, so ``clid simulate`` and a lock-step ``clid launch`` produce bit-identical
signals. Bad samples (README, "Bad input"): a non-finite excitation counts as 0, a non-finite
measurement makes the controller hold its previous output, a non-finite plant input makes the
plant hold its previous input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .controllers import Controller
from .errors import DataError
from .plants import DiscretePlant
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

    @classmethod
    def concat(cls, parts: list[LoopData]) -> LoopData:
        """Blocks of one recording, in order, as one."""
        if not parts:
            raise DataError("no loop data")
        if len(parts) == 1:
            return parts[0]
        ru = (
            None
            if parts[0].ru is None
            else np.concatenate([p.ru for p in parts if p.ru is not None])
        )
        return cls(t=np.concatenate([p.t for p in parts]), r=np.concatenate([p.r for p in parts]),
                   u=np.concatenate([p.u for p in parts]), y=np.concatenate([p.y for p in parts]),
                   ru=ru)  # fmt: skip

    def columns(self) -> dict[str, NDArray[np.float64]]:
        cols = {"t": self.t, "r": self.r, "u": self.u, "y": self.y}
        if self.ru is not None:
            cols["ru"] = self.ru
        return cols


class Answer(NamedTuple):
    """The controller's answer to the measurement ``y(t)``, in the order of the ``clid/u``
    channels: plant input, controller output, reference, excitation, the measurement."""

    u: float
    u_c: float
    r: float
    x: float
    y: float


class ControllerStep:
    """The controller half of a loop sample (steps 3–4 of the module docstring).

    ``r = setpoint + x`` (setpoint injection) or ``r = setpoint`` (actuator injection);
    ``u_c = controller.step(y, r)``; ``u = u_c`` or ``u_c + x``. A non-finite ``x`` counts as 0;
    a non-finite ``y`` leaves the controller's state alone and holds the previous ``u_c``
    (0 before the first), counted in ``nonfinite_y`` and flagged by ``held``. ``setpoint`` may
    be changed between samples.
    """

    __slots__ = ("actuator", "controller", "held", "nonfinite_y", "setpoint", "u_c")

    def __init__(self, controller: Controller, injection: str, setpoint: float) -> None:
        self.controller = controller
        self.actuator = injection == "actuator"
        self.setpoint = float(setpoint)
        self.u_c = 0.0  # the last controller output
        self.held = False  # the last answer held the previous output
        self.nonfinite_y = 0

    def answer(self, y: float, x: float) -> Answer:
        if not math.isfinite(x):
            x = 0.0
        r = self.setpoint if self.actuator else self.setpoint + x
        self.held = not math.isfinite(y)
        if self.held:
            self.nonfinite_y += 1
        else:
            self.u_c = self.controller.step(y, r)
        uc = self.u_c
        return Answer(uc + x if self.actuator else uc, uc, r, x, y)


class PlantStep:
    """The plant half of a loop sample: measure ``y(t)``, then advance with ``u(t)``.

    A non-finite ``u`` holds the previous input (0 before the first), counted in
    ``nonfinite_u``; ``u_last`` is the input applied last.
    """

    __slots__ = ("nonfinite_u", "plant", "u_last")

    def __init__(self, plant: DiscretePlant) -> None:
        self.plant = plant
        self.u_last = 0.0
        self.nonfinite_u = 0

    def output(self) -> float:
        return self.plant.output()

    def advance(self, u: float) -> bool:
        """Apply ``u`` and advance one sample; True when ``u`` was non-finite and the previous
        input was held instead."""
        held = not math.isfinite(u)
        if held:
            self.nonfinite_u += 1
            u = self.u_last
        self.plant.advance(u)
        self.u_last = u
        return held


class LoopStepper:
    """The sample loop of :func:`simulate`, exposed one sample at a time."""

    def __init__(self, setup: Setup) -> None:
        self.setup = setup
        self.control = ControllerStep(setup.controller, setup.injection, setup.setpoint)
        self.plant = PlantStep(setup.plant)

    @property
    def actuator(self) -> bool:
        return self.control.actuator

    def step(self) -> tuple[float, float, float, float]:
        """Advance one sample; returns ``(r(t), u(t), y(t), x(t))``."""
        y = self.plant.output()
        a = self.control.answer(y, self.setup.excitation.next())
        self.plant.advance(a.u)
        return a.r, a.u, a.y, a.x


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
