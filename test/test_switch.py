"""Runtime law switch in the core: ``Controller.initialise`` and ``ControllerStep.switch``.

Reference facts: (1) a law initialised from the past it produced itself continues exactly as
if it had not been swapped (bit for bit; with only the tail of a longer past kept, RST still
bit for bit, PID and DMC, whose states are then rebuilt by the bumpless equations, to
rounding: 1e-12 of the signal scale); (2) a switch to an identical law changes
nothing at all, bit for bit; (3) the issue's bumpless criterion: at the switch
``|u(t) − u(t−1)|`` stays within what the old law would have produced ``±`` the excitation
step, i.e. ``|u_new(t) − u_old(t)| ≤ step`` (``step`` = the excitation's step height, 2 × the
PRBS amplitude), while the same switch from zero initial conditions (no ``initialise``)
violates it — the criterion can fail.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from clid_ros.core.closedloop import PAST_SAMPLES, LoopStepper
from clid_ros.core.controllers import (
    DMC,
    PID,
    Controller,
    RSTController,
    imc_pid_fopdt,
    make_controller,
    step_response_from_tf,
)
from clid_ros.core.design import design_rst
from clid_ros.core.errors import DataError
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import build, build_controller


def rebuilt(ctrl: Controller) -> Controller:
    """A fresh controller of the same law (zero state)."""
    d = ctrl.description()
    return make_controller(d["type"], **d["settings"])


def run_loop(scenario: str, n: int, *, setpoint: float | None = None, switch_at: int | None = None,
             new: Controller | None = None, cold: bool = False) -> dict[str, Any]:  # fmt: skip
    """``n`` samples of the scenario's loop; at ``switch_at`` the law ``new`` is switched in
    (``cold``: without initialise). Returns u, x and what the old law would have answered at
    the switch (``u_old``)."""
    setup = build(scenario, seed=3, samples=max(n, 10))
    st = LoopStepper(setup)
    if setpoint is not None:
        st.control.setpoint = setpoint
    u, x, u_old = np.zeros(n), np.zeros(n), np.nan
    changed = None
    for k in range(n):
        if k == switch_at:
            assert new is not None
            y_next = copy.deepcopy(setup.plant).output()  # what the next step will measure
            x_next = copy.deepcopy(setup.excitation).next()
            r_next = st.control.setpoint + x_next
            u_old = copy.deepcopy(st.control.controller).step(y_next, r_next)
            if cold:
                st.control.controller = new
            else:
                changed = st.control.switch(new)
        _, u[k], _, x[k], _, _ = st.step()
    return {"u": u, "x": x, "u_old": u_old, "changed": changed, "setup": setup}


def recorded(scenario: str, n: int, setpoint: float = 0.0) -> tuple[Any, LoopStepper]:
    setup = build(scenario, seed=5, samples=max(n, 10))
    st = LoopStepper(setup)
    st.control.setpoint = setpoint
    for _ in range(n):
        st.step()
    return setup, st


def continue_both(old: Controller, new: Controller, st: LoopStepper, m: int) -> np.ndarray:
    """Step the running law and the new one on the same next ``m`` measurements (the old
    law's loop), returning both outputs as columns."""
    out = np.zeros((m, 2))
    for k in range(m):
        y = st.setup.plant.output()
        r = st.control.setpoint + st.setup.excitation.next()
        out[k, 0] = old.step(y, r)
        out[k, 1] = new.step(y, r)
        st.setup.plant.advance(out[k, 0])
    return out


# -- the same law, initialised from its own past ------------------------------------------------


@pytest.mark.parametrize("n", [40, PAST_SAMPLES + 100])  # whole past kept, or only its tail
def test_rst_initialised_from_its_own_past_continues_bit_for_bit(n: int) -> None:
    setup, st = recorded("simubf", n, setpoint=3.0)
    new = rebuilt(setup.controller)
    new.initialise(*st.control.past())
    out = continue_both(setup.controller, new, st, 200)
    assert np.array_equal(out[:, 0], out[:, 1])


@pytest.mark.parametrize(("scenario", "n"), [("itcli5", 60), ("fopdt_mpc", 80),
                                             ("itcli5", PAST_SAMPLES - 1)])  # fmt: skip
def test_pid_and_dmc_initialised_from_their_whole_own_past_continue_bit_for_bit(
    scenario: str, n: int
) -> None:
    setup, st = recorded(scenario, n, setpoint=2.0)
    new = rebuilt(setup.controller)
    assert isinstance(new, PID | DMC)
    new.initialise(*st.control.past())
    out = continue_both(setup.controller, new, st, 200)
    assert np.array_equal(out[:, 0], out[:, 1])


@pytest.mark.parametrize("scenario", ["itcli5", "fopdt_mpc"])
def test_pid_and_dmc_initialised_from_the_tail_of_their_past_continue_to_rounding(
    scenario: str,
) -> None:
    """Only the last PAST_SAMPLES samples kept: the state is rebuilt from them (the bumpless
    equations), equal to the running one to rounding."""
    setup, st = recorded(scenario, PAST_SAMPLES + 88, setpoint=2.0)
    new = rebuilt(setup.controller)
    new.initialise(*st.control.past())
    out = continue_both(setup.controller, new, st, 200)
    scale = float(np.max(np.abs(out[:, 0])))
    assert np.max(np.abs(out[:, 0] - out[:, 1])) <= 1e-12 * scale


@pytest.mark.parametrize("scenario", ["simubf", "itcli5", "fopdt_mpc"])
def test_switch_to_an_identical_law_changes_nothing_bit_for_bit(scenario: str) -> None:
    base = run_loop(scenario, 300, setpoint=1.0)
    same = rebuilt(build(scenario).controller)
    sw = run_loop(scenario, 300, setpoint=1.0, switch_at=150, new=same)
    assert sw["changed"] is False
    assert np.array_equal(base["u"], sw["u"])


def test_pid_output_at_the_last_past_sample_is_the_loops_u() -> None:
    """The classic bumpless condition: P(t-1) + I(t-1) + D(t-1) = u(t-1), checked by stepping
    the initialised PID's own equations backwards (closed form, hand-written here)."""
    pid = PID(kp=0.7, ki=0.2, kd=0.4, tf=0.3, sample_time=0.5, b=0.8, c=0.5)
    y, r, u = np.array([1.5, 1.2, 0.9]), np.array([2.0, 2.0, 1.0]), np.array([3.0, 2.5, 2.0])
    pid.initialise(y, r, u)
    p_last = 0.7 * (0.8 * 2.0 - 1.5)
    assert pid.integral + pid.derivative + p_last == pytest.approx(3.0, abs=1e-14)
    a, kdd = 0.3 / 0.8, 0.4 / 0.8
    ed = [0.5 * 1.0 - 0.9, 0.5 * 2.0 - 1.2, 0.5 * 2.0 - 1.5]  # oldest first
    d = kdd * ed[0]
    d = a * d + kdd * (ed[1] - ed[0])
    d = a * d + kdd * (ed[2] - ed[1])
    assert pid.derivative == pytest.approx(d, abs=1e-15)
    assert pid.ed_prev == ed[2]


def test_dmc_state_is_the_past_input_and_its_differences() -> None:
    dmc = DMC(step_response=[0.2, 0.5, 0.8, 1.0], p=4, m=2, lam=0.5)
    dmc.initialise([0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0], [3.0, 2.0, 4.0, 1.0])
    assert dmc.u_prev == 3.0
    assert dmc.du_hist.tolist() == [1.0, -2.0, 3.0]
    dmc.initialise([0.0], [0.0], [5.0])  # shorter past: u = 0 before it
    assert dmc.du_hist.tolist() == [5.0, 0.0, 0.0]


def test_initialise_refuses_bad_arrays_and_keeps_the_state() -> None:
    c = RSTController(RST.of([1.0, 0.5], [1.0, -1.0], [1.5]))
    c.step(1.0, 2.0)
    before = (c.y_hist.copy(), c.u_hist.copy())
    with pytest.raises(DataError, match="equal length"):
        c.initialise([1.0, 2.0], [1.0], [1.0, 2.0])
    with pytest.raises(DataError, match="non-finite u_past at lag 2"):
        c.initialise([1.0, 2.0], [1.0, 2.0], [1.0, np.nan])
    assert np.array_equal(c.y_hist, before[0]) and np.array_equal(c.u_hist, before[1])


# -- bumpless across laws -----------------------------------------------------------------------


def _simubf_rst(bandwidth: float) -> Controller:
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    d = design_rst(A, B, bandwidth=bandwidth, sample_time=1.0, min_modulus_margin=0.0)
    return RSTController(RST.of(d.R, d.S, d.T))


def _itcli5_pid(lam: float) -> Controller:
    return imc_pid_fopdt(1.0, 1.5, 3.5, lam, 1.0)


def _fopdt_dmc(lam: float) -> Controller:
    s = build("fopdt_mpc")
    B, A = s.truth.B, s.truth.A
    return DMC(step_response=step_response_from_tf(B, A, 60), p=50, m=5, lam=lam)


def _fopdt_pid() -> Controller:
    return imc_pid_fopdt(1.0, 1.0, 0.1, 0.5, 0.1)


def _itcli5_rst() -> Controller:
    return RSTController(_itcli5_pid(5.0).to_rst())


SWITCHES = {
    "rst->rst": ("simubf", 20.0, lambda: _simubf_rst(0.6)),
    "pid->pid": ("itcli5", 5.0, lambda: _itcli5_pid(2.0)),
    "dmc->dmc": ("fopdt_mpc", 5.0, lambda: _fopdt_dmc(1.0)),
    "dmc->pid": ("fopdt_mpc", 5.0, _fopdt_pid),
    "pid->rst": ("itcli5", 5.0, _itcli5_rst),
    "rst->dmc": ("simubf", 20.0, lambda: DMC(step_response=step_response_from_tf(
        [0.0, 1.0, 0.5], [1.0, -1.5, 0.7], 40), p=20, m=3, lam=2.0)),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(SWITCHES))
def test_switch_is_bumpless_and_a_cold_start_is_not(case: str) -> None:
    scenario, setpoint, make = SWITCHES[case]
    n, at = 400, 300
    hot = run_loop(scenario, n, setpoint=setpoint, switch_at=at, new=make())
    cold = run_loop(scenario, n, setpoint=setpoint, switch_at=at, new=make(), cold=True)
    step = 2.0 * float(hot["setup"].excitation.amplitude)  # PRBS ±a: its steps are 2a
    assert hot["changed"] is True
    assert abs(hot["u"][at] - hot["u_old"]) <= step, (hot["u"][at], hot["u_old"], step)
    assert abs(cold["u"][at] - cold["u_old"]) > step  # without initialise: a bump
    assert np.all(np.isfinite(hot["u"]))


# -- the law of a runtime switch: the scenario's builder ------------------------------------------


@pytest.mark.parametrize("scenario", ["simubf", "itcli5", "fopdt_mpc"])
@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
def test_build_controller_is_the_controller_build_makes(scenario: str, injection: str) -> None:
    # (a PID on simubf destabilises its plant: build refuses it, computing the noise level)
    law = {"T": [0.2]} if scenario == "simubf" else {"kind": "pid", "kp": 0.3, "ki": 0.1}
    for overrides in (None, {"controller": law}):
        a = build_controller(scenario, injection=injection, overrides=overrides)
        b = build(scenario, injection=injection, overrides=overrides).controller
        assert a.description() == b.description()


def test_given_gains_replace_an_imc_tuning_and_a_step_response_the_dmc_model() -> None:
    pid = build_controller("itcli5", overrides={"controller": {"kp": 0.5, "ki": 0.1}})
    assert isinstance(pid, PID) and (pid.kp, pid.ki, pid.kd) == (0.5, 0.1, 0.0)
    dmc = build_controller("fopdt_mpc", overrides={"controller": {
        "step_response": [0.1 * k for k in range(1, 61)]}})  # fmt: skip
    assert isinstance(dmc, DMC) and dmc.step_response[-1] == pytest.approx(6.0)
    assert (dmc.p, dmc.m, dmc.lam) == (50, 5, 3.0)  # the scenario's other settings
