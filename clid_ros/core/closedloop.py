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

**The applied input is data.** In real time a controller answer can miss its period; the plant
then holds the input it applied before, so the loop that ran is not the control law. The plant
says what it applied: with each ``y(t)`` it gives ``u_applied(t)``, the input applied over the
period that ended at ``t``, and ``held(t)`` (1 when that was a held input instead of the answer
to ``y(t − T)``). ``hold_fraction`` makes the plant hold a random fraction of the answers as if
they were late: a real-time loop's defect, reproducible in lock-step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .controllers import Controller
from .errors import DataError, ParameterError
from .plants import DiscretePlant
from .scenarios import Setup

#: the past samples ``(y, r, u_c)`` a :class:`ControllerStep` keeps for a law switched in
#: (:meth:`ControllerStep.switch`): more than any law needs (an RST polynomial has at most
#: ``description.MAX_COEFFICIENTS`` = 256 coefficients, a DMC's step response as many), so that
#: a new law starts from the loop's actual past, never from zeros it did not see
PAST_SAMPLES = 512

#: the columns a :class:`LoopData` may lack (``t, r, u, y`` it always has), in file order
OPTIONAL_COLUMNS = ("ru", "u_applied", "held")


@dataclass
class LoopData:
    """Sampled closed-loop signals: ``t`` [s], reference ``r``, plant input ``u`` (the
    controller's answer to ``y(t)``, the excitation included at the actuator), output ``y``,
    for actuator injection the excitation ``ru`` added to the controller output, and where the
    plant said so ``u_applied`` (the input it applied over the period that ended at ``t``:
    ``u(t − T)``, or an earlier input it held) with ``held`` (1 where it held one)."""

    t: NDArray[np.float64]
    r: NDArray[np.float64]
    u: NDArray[np.float64]
    y: NDArray[np.float64]
    ru: NDArray[np.float64] | None = None
    u_applied: NDArray[np.float64] | None = None
    held: NDArray[np.float64] | None = None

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

    def head(self, n: int) -> LoopData:
        """The first ``n`` samples (all of them when ``n`` is 0 or more than there are)."""
        if n <= 0 or n >= len(self):
            return self

        def cut(a: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            return None if a is None else a[:n].copy()

        return LoopData(t=self.t[:n].copy(), r=self.r[:n].copy(), u=self.u[:n].copy(),
                        y=self.y[:n].copy(), ru=cut(self.ru), u_applied=cut(self.u_applied),
                        held=cut(self.held))  # fmt: skip

    @classmethod
    def concat(cls, parts: list[LoopData]) -> LoopData:
        """Blocks of one recording, in order, as one."""
        if not parts:
            raise DataError("no loop data")
        if len(parts) == 1:
            return parts[0]

        def joined(name: str) -> NDArray[np.float64] | None:
            if getattr(parts[0], name) is None:
                return None
            return np.concatenate([getattr(p, name) for p in parts
                                   if getattr(p, name) is not None])  # fmt: skip

        return cls(t=np.concatenate([p.t for p in parts]), r=np.concatenate([p.r for p in parts]),
                   u=np.concatenate([p.u for p in parts]), y=np.concatenate([p.y for p in parts]),
                   ru=joined("ru"), u_applied=joined("u_applied"),
                   held=joined("held"))  # fmt: skip

    def columns(self) -> dict[str, NDArray[np.float64]]:
        cols = {"t": self.t, "r": self.r, "u": self.u, "y": self.y}
        for name in OPTIONAL_COLUMNS:
            val = getattr(self, name)
            if val is not None:
                cols[name] = val
        return cols


def input_deviation(u: NDArray[np.float64], u_applied: NDArray[np.float64]) -> NDArray[np.float64]:
    """``δ(t) = u_applied(t + T) − u(t)`` per row: how far the input the plant applied over
    ``[t, t + T)`` was from the controller's answer ``u(t)`` (a late answer held an earlier
    input); 0 where either is unknown, and on the last row (its applied input comes with the
    next sample). The estimator kernel forms the same difference one sample at a time
    (:func:`clid_ros.core.kernels.consume`, step 2; a test pins the two)."""
    uu = np.asarray(u, dtype=float)
    d = np.zeros(uu.size)
    if uu.size > 1:
        with np.errstate(invalid="ignore"):
            d[:-1] = np.asarray(u_applied, dtype=float)[1:] - uu[:-1]
        d[~np.isfinite(d)] = 0.0
    return d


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
    be changed between samples, and so may the law (:meth:`switch`).

    The last :data:`PAST_SAMPLES` samples the controller stepped on, ``(y, r, u_c)``, are kept
    (one tuple appended per sample: the per-sample cost of the switch) for the law that may be
    switched in.
    """

    __slots__ = ("_past", "actuator", "controller", "held", "nonfinite_y", "setpoint", "u_c")

    def __init__(self, controller: Controller, injection: str, setpoint: float) -> None:
        self.controller = controller
        self.actuator = injection == "actuator"
        self.setpoint = float(setpoint)
        self.u_c = 0.0  # the last controller output
        self.held = False  # the last answer held the previous output
        self.nonfinite_y = 0
        self._past: deque[tuple[float, float, float]] = deque(maxlen=PAST_SAMPLES)

    def past(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The kept past ``(y, r, u_c)`` the controller stepped on, most recent first (the
        arguments of :meth:`clid_ros.core.controllers.Controller.initialise`)."""
        arr = np.array(list(reversed(self._past)), dtype=float).reshape(-1, 3)
        return arr[:, 0].copy(), arr[:, 1].copy(), arr[:, 2].copy()

    def switch(self, controller: Controller) -> bool:
        """Make ``controller`` the law from the next :meth:`answer` on (call it between two
        answers: a sample boundary), bumplessly: its state is set from the kept past
        (``controller.initialise(*self.past())``: the samples the old law stepped on and its
        outputs). A law equal to the running one (same type, same settings) leaves the running
        controller in place, so its answers do not change at all, bit for bit. Returns whether
        the controller object changed. Raises ``DataError`` (nothing changed) if the new law
        cannot take the past."""
        old = self.controller
        if controller is old or (type(controller) is type(old)
                                 and controller.description() == old.description()):  # fmt: skip
            return False
        controller.initialise(*self.past())
        self.controller = controller
        return True

    def answer(self, y: float, x: float) -> Answer:
        if not math.isfinite(x):
            x = 0.0
        r = self.setpoint if self.actuator else self.setpoint + x
        self.held = not math.isfinite(y)
        if self.held:
            self.nonfinite_y += 1
        else:
            self.u_c = self.controller.step(y, r)
            self._past.append((y, r, self.u_c))
        uc = self.u_c
        return Answer(uc + x if self.actuator else uc, uc, r, x, y)


class PlantStep:
    """The plant half of a loop sample: measure ``y(t)``, then advance with ``u(t)``.

    A non-finite ``u`` holds the previous input (0 before the first), counted in
    ``nonfinite_u``; ``late=True`` (the answer did not come in its period) applies an older
    answer or holds the previous input; with ``hold_fraction`` > 0 a random fraction of the
    answers is held as if late (seeded by ``seed``). ``u_last`` is the input applied last,
    ``held`` whether that advance applied an earlier input instead of its answer;
    ``held_answers`` counts those, ``longest_held_run`` the longest run of consecutive ones.
    """

    __slots__ = ("_rng", "held", "held_answers", "held_run", "hold_fraction",
                 "longest_held_run", "nonfinite_u", "plant", "u_last")  # fmt: skip

    def __init__(self, plant: DiscretePlant, *, hold_fraction: float = 0.0, seed: int = 0) -> None:
        if not (isinstance(hold_fraction, (int, float)) and 0.0 <= hold_fraction < 1.0):
            raise ParameterError(f"hold_fraction must be a number in [0, 1), got {hold_fraction!r}")
        self.plant = plant
        self.u_last = 0.0
        self.nonfinite_u = 0
        self.hold_fraction = float(hold_fraction)
        # its own stream (the noise of the plant is not disturbed by the holds)
        self._rng = np.random.default_rng([int(seed), 0x401D]) if hold_fraction else None
        self.held = False
        self.held_answers = 0
        self.held_run = 0
        self.longest_held_run = 0

    def output(self) -> float:
        return self.plant.output()

    def measure(self) -> tuple[float, float, float]:
        """What the plant says at a sample instant, the values of ``clid/y``
        (:data:`clid_ros.wire.Y_CHANNELS`): ``y(t)``, the input applied over the period that
        ended at ``t``, and 1.0 when that was an earlier input (held), else 0.0."""
        return self.plant.output(), self.u_last, float(self.held)

    def advance(self, u: float, *, late: bool = False) -> bool:
        """Apply ``u`` and advance one sample; True when ``u`` was non-finite and the previous
        input was held instead.

        ``late``: ``u`` is not the answer to the last measurement, which did not come in time —
        an older answer that came late (applied, as a zero-order-hold actuator applies the
        latest command it has), or NaN when none came (the previous input is held); either way
        :attr:`held` is set and counted.
        """
        nonfinite = not late and not math.isfinite(u)
        hold = late or nonfinite
        if not hold and self._rng is not None:
            hold = bool(self._rng.random() < self.hold_fraction)
        if nonfinite:
            self.nonfinite_u += 1
        if hold:
            if not (late and math.isfinite(u)):
                u = self.u_last
            if not nonfinite:
                self.held_answers += 1
            self.held_run += 1
            self.longest_held_run = max(self.longest_held_run, self.held_run)
        else:
            self.held_run = 0
        self.held = hold
        self.plant.advance(u)
        self.u_last = u
        return nonfinite


class LoopStepper:
    """The sample loop of :func:`simulate`, exposed one sample at a time."""

    def __init__(self, setup: Setup, *, hold_fraction: float = 0.0, seed: int = 0) -> None:
        self.setup = setup
        self.control = ControllerStep(setup.controller, setup.injection, setup.setpoint)
        self.plant = PlantStep(setup.plant, hold_fraction=hold_fraction, seed=seed)

    @property
    def actuator(self) -> bool:
        return self.control.actuator

    def step(self) -> tuple[float, float, float, float, float, float]:
        """Advance one sample; returns ``(r(t), u(t), y(t), x(t), u_applied(t), held(t))``."""
        y, applied, held = self.plant.measure()
        a = self.control.answer(y, self.setup.excitation.next())
        self.plant.advance(a.u)
        return a.r, a.u, a.y, a.x, applied, held


def simulate(setup: Setup, *, hold_fraction: float = 0.0, seed: int = 0) -> LoopData:
    """Run ``setup.samples`` samples of the closed loop from rest; with ``hold_fraction`` the
    plant holds that fraction of the answers at random (seeded by ``seed``) and the data carry
    ``u_applied`` and ``held``."""
    n = setup.samples
    stepper = LoopStepper(setup, hold_fraction=hold_fraction, seed=seed)
    out = np.zeros((n, 6))
    for k in range(n):
        out[k] = stepper.step()
    t = np.arange(n, dtype=float) * float(setup.sample_time)
    ru = out[:, 3].copy() if stepper.actuator else None
    applied = (out[:, 4].copy(), out[:, 5].copy()) if hold_fraction else (None, None)
    return LoopData(t=t, r=out[:, 0].copy(), u=out[:, 1].copy(), y=out[:, 2].copy(), ru=ru,
                    u_applied=applied[0], held=applied[1])  # fmt: skip
