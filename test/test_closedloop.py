"""The loop step shared by ``clid simulate`` and the controller and plant nodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clid_ros import wire
from clid_ros.core.closedloop import Answer, ControllerStep, PlantStep, simulate
from clid_ros.core.scenarios import build, scenario_names


def reference_loop(scenario: str, injection: str, seed: int, samples: int) -> np.ndarray:
    """The closed loop written out from its equations (README, "Clocks"): y(t), x(t),
    r = setpoint (+ x at the setpoint), u_c = controller(y, r), u = u_c (+ x at the actuator)."""
    s = build(scenario, injection=injection, seed=seed, samples=samples)
    out = []
    for _ in range(samples):
        y = s.plant.output()
        x = s.excitation.next()
        r = s.setpoint if injection == "actuator" else s.setpoint + x
        uc = s.controller.step(y, r)
        u = uc + x if injection == "actuator" else uc
        s.plant.advance(u)
        out.append((r, u, y, x))
    return np.array(out)


@pytest.mark.parametrize("scenario", scenario_names())
@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
def test_simulate_is_the_loop_of_the_equations(scenario: str, injection: str) -> None:
    d = simulate(build(scenario, injection=injection, seed=4, samples=300))
    ref = reference_loop(scenario, injection, 4, 300)
    assert np.array_equal(np.column_stack([d.r, d.u, d.y]), ref[:, :3])
    if injection == "actuator":
        assert d.ru is not None and np.array_equal(d.ru, ref[:, 3])
    else:
        assert d.ru is None


def test_answer_fields_are_the_u_channels() -> None:
    # the answer, then what came with the measurement it answered
    assert Answer._fields + wire.Y_CHANNELS[1:] == wire.U_CHANNELS


def test_nonfinite_measurement_holds_the_previous_output() -> None:
    s = build("simubf", seed=1, samples=50)
    ref = build("simubf", seed=1, samples=50).controller
    step = ControllerStep(s.controller, "setpoint", 0.5)
    a0 = step.answer(math.nan, 1.0)  # before any output: holds 0
    assert step.held and (a0.u, a0.u_c, a0.r, a0.x) == (0.0, 0.0, 1.5, 1.0) and math.isnan(a0.y)
    first = step.answer(0.2, 1.0)
    assert first.u_c == ref.step(0.2, 1.5) and not step.held
    held = step.answer(math.inf, -1.0)  # the controller's state is left alone
    assert step.held and held.u == held.u_c == first.u_c and held.r == -0.5
    after = step.answer(0.1, math.nan)  # a non-finite excitation counts as 0
    assert after.x == 0.0 and after.r == 0.5 and after.u_c == ref.step(0.1, 0.5)
    assert step.nonfinite_y == 2  # NaN and inf


def test_actuator_injection_adds_the_excitation_to_the_output() -> None:
    s = build("simubf", injection="actuator", samples=50)
    ref = build("simubf", injection="actuator", samples=50).controller
    step = ControllerStep(s.controller, "actuator", 0.25)
    a = step.answer(0.3, 2.0)
    assert a.r == 0.25 and a.u_c == ref.step(0.3, 0.25) and a.u == a.u_c + 2.0


def test_nonfinite_plant_input_holds_the_previous_input() -> None:
    s = build("fopdt_mpc", seed=2, samples=50)
    ref = build("fopdt_mpc", seed=2, samples=50).plant
    step = PlantStep(s.plant)
    for u in (0.5, math.nan, -0.25, math.inf):
        assert step.output() == ref.output()
        held = step.advance(u)
        assert held == (not math.isfinite(u))
        ref.advance(u if math.isfinite(u) else step.u_last)
    assert step.u_last == -0.25 and step.nonfinite_u == 2
    assert step.output() == ref.output()
