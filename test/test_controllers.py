"""Tests of clid_ros.core.controllers against closed forms and independent computations.

Reference facts: hand-derived RST polynomials of a PI and a filtered PD, the closed-form PID step
response, the IMC controller ``q/(1 - p̃ q)`` of Rivera, Morari & Skogestad (1986) computed
directly, Skogestad's half rule for ``1/(s+1)^5``, the closed-form FOPDT step response, the
deadbeat gain ``1/g`` of a one-step DMC, a bounded QP solved by a different solver (L-BFGS-B on
the DMC cost written from its definition), and integral action (zero steady-state error).
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize
from scipy.signal import cont2discrete

from clid_ros.core.controllers import (
    DMC,
    PID,
    Controller,
    RSTController,
    check_controller,
    half_rule_fopdt,
    imc_pid_fopdt,
    imc_tuning_fopdt,
    make_controller,
    step_response_from_tf,
)
from clid_ros.core.errors import DataError, ParameterError
from clid_ros.core.lti import StreamFilter
from clid_ros.core.poly import RST, char_poly, is_schur_stable, pmul

# Rivera, 000_fd42851cc57276d6.txt, "Example 1": e^{-0.1 s}/(s+1) at T = 0.1 by ZOH (one sample dead
# time + ZOH delay)
A_FO = np.array([1.0, -np.exp(-0.1)])
B_FO = np.array([0.0, 0.0, 1.0 - np.exp(-0.1)])
N_MODEL = 100


def closed_loop(
    ctrl: Controller, B: np.ndarray, A: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Simulate A y = B u under ``ctrl`` with the project's timing: y(t) -> u(t) -> y(t+1)."""
    plant = StreamFilter(B, A, name="plant")
    y = np.empty(r.size)
    u = np.empty(r.size)
    for t in range(r.size):
        y[t] = plant.peek()
        u[t] = ctrl.step(y[t], r[t])
        plant.step(u[t])
    return y, u


def seed_dmc(lam: float, **kw: Any) -> DMC:
    s = step_response_from_tf(B_FO, A_FO, N_MODEL)
    return DMC(step_response=s, p=50, m=5, gamma=1.0, lam=lam, **kw)


# ------------------------------------------------------------------------------------------
# PID
# ------------------------------------------------------------------------------------------


def test_pi_rst_closed_form() -> None:
    # by hand: u = 2 e + 0.5/(1 - q^-1) e  ->  (1 - q^-1) u = (2(1 - q^-1) + 0.5) e
    rst = PID(kp=2.0, ki=0.5, sample_time=1.0).to_rst()
    assert_allclose(rst.S, [1.0, -1.0], err_msg="PI: S = 1 - q^-1")
    assert_allclose(rst.R, [2.5, -2.0], err_msg="PI: R = 2.5 - 2 q^-1")
    assert_allclose(rst.T, [2.5, -2.0], err_msg="PI with b = 1: T = R")


def test_filtered_pd_rst_closed_form() -> None:
    # kp=1, kd=2, tf=1, Ts=1: a = tf/(tf+Ts) = 0.5, kd/(tf+Ts) = 1
    # u = e + (1 - q^-1)/(1 - 0.5 q^-1) e -> S = 1 - 0.5 q^-1, R = (1 - 0.5 q^-1) + (1 - q^-1)
    rst = PID(kp=1.0, kd=2.0, tf=1.0, sample_time=1.0).to_rst()
    assert_allclose(rst.S, [1.0, -0.5], err_msg="filtered PD: S")
    assert_allclose(rst.R, [2.0, -1.5], err_msg="filtered PD: R")
    # setpoint weights b = 0.5, c = 0: T = 0.5 (1 - 0.5 q^-1)
    rst_w = PID(kp=1.0, kd=2.0, tf=1.0, sample_time=1.0, b=0.5, c=0.0).to_rst()
    assert_allclose(rst_w.T, [0.5, -0.25], err_msg="weighted filtered PD: T")
    assert_allclose(rst_w.R, [2.0, -1.5], err_msg="weights do not change R")


def test_pid_error_step_closed_form() -> None:
    # constant e = 1 from t = 0: u(t) = kp + ki Ts (t+1) + kd/(tf+Ts) (tf/(tf+Ts))^t
    kp, ki, kd, tf, ts = 1.5, 0.4, 0.8, 0.3, 0.1
    pid = PID(kp=kp, ki=ki, kd=kd, tf=tf, sample_time=ts)
    t = np.arange(50)
    u = pid.run(np.zeros(50), np.ones(50))
    expected = kp + ki * ts * (t + 1) + kd / (tf + ts) * (tf / (tf + ts)) ** t
    assert_allclose(u, expected, rtol=1e-12, err_msg="PID response to a unit error step")


PID_CASES: dict[str, dict[str, Any]] = {
    "P": {"kp": 1.3},
    "PI": {"kp": 1.3, "ki": 0.7},
    "I": {"ki": 0.7},
    "PD": {"kp": 1.3, "kd": 0.2},
    "PID": {"kp": 1.3, "ki": 0.7, "kd": 0.2},
    "PID+filter": {"kp": 1.3, "ki": 0.7, "kd": 0.2, "tf": 0.05},
    "PID ti/td": {"kp": 2.0, "ti": 1.5, "td": 0.3, "tf": 0.03},
    "PID+filter weighted": {"kp": 1.3, "ki": 0.7, "kd": 0.2, "tf": 0.05, "b": 0.6, "c": 0.0},
    "PI weighted": {"kp": 1.3, "ki": 0.7, "b": 0.0},
    "reverse acting": {"kp": -1.3, "ki": -0.7, "kd": -0.2, "tf": 0.05},
}


@pytest.mark.parametrize("name", list(PID_CASES))
def test_pid_rst_equivalence(name: str) -> None:
    rng = np.random.default_rng(11)
    y = rng.standard_normal(2000)
    r = rng.standard_normal(2000)
    pid = PID(sample_time=0.1, **PID_CASES[name])
    rst = pid.to_rst()
    u_pid = pid.run(y, r)
    u_rst = RSTController(rst).run(y, r)
    assert_allclose(u_rst, u_pid, rtol=1e-12, atol=1e-12, err_msg=f"{name}: RST form != PID")
    weighted = "b" in PID_CASES[name] or "c" in PID_CASES[name]
    assert np.allclose(rst.T, rst.R) != weighted, f"{name}: T = R exactly when b = c = 1"


def _windup_scenario(**kw: Any) -> tuple[np.ndarray, np.ndarray]:
    # plant y(t+1) = 0.9 y(t) + 0.1 u(t) (gain 1); r = 1 needs u = 1 in steady state, u_max = 1.1
    pid = PID(kp=2.0, ki=0.2, sample_time=1.0, **kw)
    return closed_loop(pid, np.array([0.0, 0.1]), np.array([1.0, -0.9]), np.ones(300))


def test_pid_limits_and_anti_windup() -> None:
    y_aw, u_aw = _windup_scenario(u_min=-1.1, u_max=1.1, anti_windup="clamping")
    y_nw, u_nw = _windup_scenario(u_min=-1.1, u_max=1.1, anti_windup="none")
    y_lin, u_lin = _windup_scenario()
    assert u_lin.max() > 2.0, "the linear loop asks for u far above u_max"
    for u in (u_aw, u_nw):
        assert np.all(u <= 1.1) and np.all(u >= -1.1), "u must stay within [u_min, u_max]"
        assert np.sum(u == 1.1) >= 3, "scenario must saturate"
    over = {
        name: float(np.max(y) - 1.0) for name, y in (("aw", y_aw), ("nw", y_nw), ("lin", y_lin))
    }
    # the PI zero (0.909) nearly cancels the plant pole (0.9): no overshoot unless it winds up
    assert over["lin"] < 0.01, f"linear loop overshoot {over}"
    assert over["nw"] > 0.05, f"windup must show as overshoot {over}"
    assert over["aw"] < 0.01, f"clamping must prevent the windup overshoot {over}"
    assert_allclose(y_aw[-1], 1.0, atol=1e-6, err_msg="anti-windup PI settles to r")
    assert_allclose(y_nw[-1], 1.0, atol=1e-6, err_msg="windup PI settles to r")


def test_pid_integrator_not_wound_up_after_saturation() -> None:
    # open loop: y held at 0 below r = 1 for 40 samples (e = 1, P = 0.5), then y = r (e = 0)
    y = np.concatenate([np.zeros(40), np.ones(10)])
    r = np.ones(50)
    aw = PID(kp=0.5, ki=0.2, sample_time=1.0, u_max=1.0, anti_windup="clamping")
    nw = PID(kp=0.5, ki=0.2, sample_time=1.0, u_max=1.0, anti_windup="none")
    u_aw = aw.run(y[:40], r[:40])
    u_nw = nw.run(y[:40], r[:40])
    # unsaturated start: u = 0.5 + 0.2 (t+1), i.e. 0.7, 0.9, then the limit 1.0
    assert_allclose(u_aw[:2], [0.7, 0.9], err_msg="linear until the limit")
    assert_allclose(u_aw[2:], 1.0, err_msg="clamped PID reaches and holds u_max")
    assert_allclose(u_nw[2:], 1.0, err_msg="saturated at u_max")
    # clamped integrator holds just what keeps u at the limit: I = u_max - P = 0.5
    assert_allclose(aw.integral, 0.5, err_msg="clamped integrator")
    assert_allclose(nw.integral, 0.2 * 40, err_msg="no anti-windup: I = ki Ts (t+1)")
    # once the error is gone the clamped PID leaves saturation, the wound-up one stays there
    assert_allclose(aw.run(y[40:], r[40:]), 0.5, err_msg="after saturation: u = I = 0.5")
    assert np.all(nw.run(y[40:], r[40:]) == 1.0)


def test_pid_random_limits_respected() -> None:
    rng = np.random.default_rng(3)
    pid = PID(kp=3.0, ki=2.0, kd=0.5, tf=0.1, sample_time=0.1, u_min=-0.5, u_max=0.7)
    u = pid.run(rng.standard_normal(1000), rng.standard_normal(1000))
    assert u.min() >= -0.5 and u.max() <= 0.7
    assert np.any(u == -0.5) and np.any(u == 0.7)
    assert not pid.description()["linear"]


# ------------------------------------------------------------------------------------------
# IMC tuning, half rule
# ------------------------------------------------------------------------------------------


def test_half_rule_fifth_order() -> None:
    assert_allclose(half_rule_fopdt(1.0, [1.0] * 5), (1.0, 1.5, 3.5), err_msg="1/(s+1)^5")
    # tau = 5 + 3/2, theta = 0.2 + 3/2 + 1 (time constants in any order)
    assert_allclose(half_rule_fopdt(2.0, [1.0, 5.0, 3.0], delay=0.2), (2.0, 6.5, 2.7))
    assert_allclose(half_rule_fopdt(2.0, [4.0], delay=0.3), (2.0, 4.0, 0.3))


def test_imc_tuning_formulas() -> None:
    k, tau, theta, lam = 2.0, 1.5, 3.5, 1.0
    tun = imc_tuning_fopdt(k, tau, theta, lam)
    assert_allclose(tun.kc, 6.5 / (2 * 2.0 * 4.5), err_msg="Kc = (2τ+θ)/(2k(λ+θ))")
    assert_allclose(tun.ti, 3.25, err_msg="τI = τ + θ/2")
    assert_allclose(tun.td, 5.25 / 6.5, err_msg="τD = τθ/(2τ+θ)")
    assert_allclose(tun.tf, 3.5 / 9.0, err_msg="τF = λθ/(2(λ+θ))")


@pytest.mark.parametrize(("k", "tau", "theta", "lam"), [(1.0, 1.5, 3.5, 2.0), (2.0, 1.0, 0.1, 0.3)])
def test_imc_pid_equals_imc_controller(k: float, tau: float, theta: float, lam: float) -> None:
    # IMC controller c = q/(1 - p̃ q) evaluated directly (Rivera, Morari & Skogestad 1986):
    # p̃ = k (1 - θs/2)/((τs+1)(1 + θs/2)) (first-order Padé), q = (τs+1)/(k (λs+1))
    pid = imc_pid_fopdt(k, tau, theta, lam, sample_time=0.01)
    s = 1j * np.logspace(-2, 2, 25)
    p_model = k * (1 - theta * s / 2) / ((tau * s + 1) * (1 + theta * s / 2))
    q = (tau * s + 1) / (k * (lam * s + 1))
    c_imc = q / (1 - p_model * q)
    c_pid = pid.kp + pid.ki / s + pid.kd * s / (pid.tf * s + 1)
    assert_allclose(c_pid, c_imc, rtol=1e-10, err_msg="parallel PID != IMC controller")


def test_imc_pid_fifth_order_closed_loop() -> None:
    # Rivera, 000_fd42851cc57276d6.txt, "ITCLI": fifth-order plant 1/(s+1)^5 under an IMC-tuned PID
    # with filter
    ts = 0.1
    num, den, _ = cont2discrete(([1.0], np.poly([-1.0] * 5)), ts, method="zoh")
    B = np.asarray(num, dtype=float).ravel()
    B[0] = 0.0  # strictly proper (rounding residue only)
    A = np.asarray(den, dtype=float)
    k, tau, theta = half_rule_fopdt(1.0, [1.0] * 5)
    pid = imc_pid_fopdt(k, tau, theta, lam=theta, sample_time=ts)
    P = char_poly(A, B, pid.to_rst())
    assert is_schur_stable(P), "IMC-PID must stabilise the fifth-order plant"
    y, _ = closed_loop(pid, B, A, np.ones(1500))
    assert_allclose(y[-1], 1.0, atol=1e-4, err_msg="IMC-PID: zero steady-state error")


# ------------------------------------------------------------------------------------------
# DMC
# ------------------------------------------------------------------------------------------


def test_step_response_fopdt_closed_form() -> None:
    a = np.exp(-0.1)
    s = step_response_from_tf(B_FO, A_FO, 60)
    k = np.arange(1, 61)
    expected = np.where(k >= 2, 1.0 - a ** (k - 1.0), 0.0)
    assert_allclose(s, expected, atol=1e-14, err_msg="step of e^{-0.1s}/(s+1): 1 - a^(k-1)")


def test_dmc_one_step_deadbeat() -> None:
    g = 0.37
    s = step_response_from_tf([0.0, g], [1.0, -0.5], 20)
    assert_allclose(s[0], g)
    dmc = DMC(step_response=s, p=1, m=1, lam=0.0)
    assert_allclose(dmc.K, [1.0 / g], rtol=1e-12, err_msg="p = m = 1, Λ = 0: K = 1/g")
    assert_allclose(dmc.step(0.0, 1.0), 1.0 / g, rtol=1e-12, err_msg="first move = 1/g")
    # Γ does not matter when Λ = 0
    dmc2 = DMC(step_response=s, p=1, m=1, gamma=7.0, lam=0.0)
    assert_allclose(dmc2.K, [1.0 / g], rtol=1e-12)


def test_dmc_move_suppression_closed_form() -> None:
    # p = m = 1: K = Γ² g / (Γ² g² + Λ²)
    g, gam, lam = 0.5, 2.0, 0.7
    s = step_response_from_tf([0.0, g], [1.0, -0.2], 10)
    dmc = DMC(step_response=s, p=1, m=1, gamma=gam, lam=lam)
    assert_allclose(dmc.K, [gam**2 * g / (gam**2 * g**2 + lam**2)], rtol=1e-12)


@pytest.mark.parametrize("lam", [20.0, 3.0, 0.5])
def test_dmc_rst_equivalence(lam: float) -> None:
    rng = np.random.default_rng(5)
    y = rng.standard_normal(2000)
    r = rng.standard_normal(2000)
    dmc = seed_dmc(lam)
    rst = dmc.to_rst()
    assert_allclose(np.sum(rst.S), 0.0, atol=1e-12, err_msg="S(1) = 0: integral action")
    assert_allclose(rst.T, rst.R, err_msg="DMC: T = R")
    u_dmc = dmc.run(y, r)
    u_rst = RSTController(rst).run(y, r)
    scale = max(1.0, float(np.max(np.abs(u_dmc))))
    assert_allclose(u_rst, u_dmc, rtol=1e-12, atol=1e-12 * scale, err_msg=f"Λ={lam}: RST != DMC")


def test_dmc_seed_closed_loop() -> None:
    rise = {}
    for lam in (20.0, 3.0, 0.5):
        dmc = seed_dmc(lam)
        P = char_poly(A_FO, B_FO, dmc.to_rst())
        assert is_schur_stable(P), f"Λ={lam}: closed loop must be stable"
        y, _ = closed_loop(dmc, B_FO, A_FO, np.ones(800))
        assert_allclose(y[-50:], 1.0, atol=1e-6, err_msg=f"Λ={lam}: zero steady-state error")
        rise[lam] = int(np.argmax(y >= 1.0 - np.exp(-1.0)))
    # Rivera, 000_fd42851cc57276d6.txt, "Example 1": Λ=20 slow, Λ=3 similar to open loop, Λ=0.5 fast
    # tuning
    open_loop_rise = 1 + 10  # one sample of dead time + τ = 1 = 10 samples
    assert rise[20.0] > rise[3.0] > rise[0.5], f"rise times {rise}"
    assert 0.5 * open_loop_rise <= rise[3.0] <= 2.0 * open_loop_rise, f"rise times {rise}"


def test_dmc_free_response_is_model_prediction() -> None:
    # independent prediction: simulate the truncated step-response model with u held from t on
    rng = np.random.default_rng(8)
    s = step_response_from_tf(B_FO, A_FO, N_MODEL)
    dmc = DMC(step_response=s, p=30, m=3, lam=1.0)
    n_past = 150
    u_past = np.cumsum(rng.standard_normal(n_past)) * 0.1
    y_meas = rng.standard_normal(n_past)
    # drive the DMC's history through the constrained-free state update with known moves
    du = np.diff(np.concatenate([[0.0], u_past]))
    dmc.du_hist[:] = du[::-1][: N_MODEL - 1]
    t = n_past  # now; past moves du[0..t-1] at times 0..t-1
    y_now = y_meas[-1]

    def model(tt: int) -> float:  # y_m(tt) = Σ_{i>=1} s_i Δu(tt - i) (s_l = s_N beyond N)
        out = 0.0
        for i in range(1, tt + 1):
            j = tt - i
            if 0 <= j < t:
                out += s[min(i, N_MODEL) - 1] * du[j]
        return out

    expected = np.array([y_now + model(t + j) - model(t) for j in range(1, 31)])
    assert_allclose(dmc.free_response(y_now), expected, rtol=1e-10, atol=1e-12)


def test_dmc_constrained_equals_unconstrained_when_inactive() -> None:
    r = np.where(np.arange(400) < 200, 1.0, -0.5)
    y_u, u_u = closed_loop(seed_dmc(3.0), B_FO, A_FO, r)
    y_c, u_c = closed_loop(seed_dmc(3.0, u_min=-50.0, u_max=50.0), B_FO, A_FO, r)
    assert_allclose(u_c, u_u, rtol=1e-9, atol=1e-9, err_msg="inactive bounds change u")
    assert_allclose(y_c, y_u, rtol=1e-9, atol=1e-9)
    rng = np.random.default_rng(2)
    y = rng.standard_normal(300) * 0.1
    rr = rng.standard_normal(300) * 0.1
    u1 = seed_dmc(0.5).run(y, rr)
    u2 = seed_dmc(0.5, u_max=1e3).run(y, rr)
    assert_allclose(u2, u1, rtol=1e-9, atol=1e-9, err_msg="one-sided inactive bound")


def test_dmc_constrained_bounds_respected() -> None:
    dmc = seed_dmc(0.5, u_min=-0.3, u_max=0.8)
    r = np.where(np.arange(600) < 300, 1.0, -1.0)
    y, u = closed_loop(dmc, B_FO, A_FO, r)
    assert u.max() <= 0.8 and u.min() >= -0.3, "u out of bounds"
    assert np.any(u == 0.8) and np.any(u == -0.3), "bounds must be active in this scenario"
    # plant gain 1: the best reachable outputs are the bounds
    assert_allclose(y[290:300], 0.8, atol=1e-6, err_msg="y -> u_max (r = 1 unreachable)")
    assert_allclose(y[590:600], -0.3, atol=1e-6, err_msg="y -> u_min (r = -1 unreachable)")
    rng = np.random.default_rng(9)
    u_rand = seed_dmc(3.0, u_min=-0.2, u_max=0.2).run(rng.standard_normal(300), np.zeros(300))
    assert u_rand.max() <= 0.2 and u_rand.min() >= -0.2
    assert dmc.description()["linear"] is False


@pytest.mark.parametrize(
    ("lo", "hi", "r_now", "at_bound"),
    [(-0.2, 0.3, 5.0, True), (-0.4, 0.6, 2.0, False)],
    ids=["u(t) at u_max", "later level at u_max"],
)
def test_dmc_constrained_step_is_qp_optimum(
    lo: float, hi: float, r_now: float, at_bound: bool
) -> None:
    # the cost of Rivera, 000_fd42851cc57276d6.txt, "Example 1", written from its definition,
    # minimised by another solver
    rng = np.random.default_rng(4)
    dmc = seed_dmc(3.0, u_min=lo, u_max=hi)
    dmc.run(rng.uniform(-1, 1, 40), rng.uniform(-1, 1, 40))  # some history
    y_now = 0.3
    u_prev = dmc.u_prev
    free = dmc.free_response(y_now)
    s = dmc.step_response

    def cost(v: np.ndarray) -> float:
        du = np.diff(np.concatenate([[u_prev], v]))
        yhat = free.copy()
        for j in range(1, 51):
            for k in range(5):
                if j - k >= 1:
                    yhat[j - 1] += s[j - k - 1] * du[k]
        return float(np.sum((r_now - yhat) ** 2) + 9.0 * np.sum(du**2))

    ref = minimize(
        cost,
        np.full(5, 0.1),
        method="L-BFGS-B",
        bounds=[(lo, hi)] * 5,
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    unconstrained = u_prev + float(dmc.K @ (r_now - free))  # the same step without bounds
    u = dmc.step(y_now, r_now)
    assert_allclose(u, ref.x[0], atol=1e-5, err_msg="constrained DMC move is not the QP optimum")
    assert np.any(np.isclose(ref.x, hi, atol=1e-9)), "a bound must be active in this case"
    assert (u == hi) == at_bound
    assert abs(u - unconstrained) > 0.1, "the bound must change the move"


# ------------------------------------------------------------------------------------------
# RST controller and its checks
# ------------------------------------------------------------------------------------------


def test_rst_controller_difference_equation() -> None:
    # S u = -R y + T r by hand: u(t) = (0.5 r(t) - 2 y(t) + y(t-1) + 0.5 u(t-1)) / 2
    ctrl = RSTController(RST.of([2.0, -1.0], [2.0, -0.5], [0.5]))
    u0 = ctrl.step(1.0, 1.0)
    assert_allclose(u0, (0.5 - 2.0) / 2.0)
    u1 = ctrl.step(3.0, 2.0)
    assert_allclose(u1, (1.0 - 6.0 + 1.0 + 0.5 * u0) / 2.0)


def test_check_controller_integrators_and_unstable() -> None:
    d = [1.0, -1.0]
    check_controller(RST.of([1.0], pmul(d, d, d, [1.0, -0.5])))  # triple integrator: allowed
    check_controller(RST.of([1.0], [1.0, 0.0, 1.0]))  # roots ±j on the unit circle: allowed
    with pytest.raises(ParameterError, match=r"unstable controller: S has a root at \|z\| = 1\.23"):
        check_controller(RST.of([1.0], pmul(d, [1.0, -1.23])))
    with pytest.raises(ParameterError, match="unstable controller"):
        RSTController(RST.of([1.0], [1.0, -2.0]))
    RSTController(RST.of([1.0], [1.0, -2.0]), allow_unstable=True)
    with pytest.raises(ParameterError, match="unstable controller"):
        make_controller("rst", R=[1.0], S=[1.0, 1.5])


def test_nan_sample_raises_and_keeps_state() -> None:
    for ctrl in (
        PID(kp=1.0, ki=0.5, sample_time=0.1),
        seed_dmc(3.0),
        RSTController(RST.of([1.0, -0.5], [1.0, -1.0])),
    ):
        u_before = ctrl.run([0.1, 0.2], [1.0, 1.0])
        with pytest.raises(DataError, match="y"):
            ctrl.step(float("nan"), 1.0)
        with pytest.raises(DataError, match="r"):
            ctrl.step(0.0, float("inf"))
        u_next = ctrl.step(0.3, 1.0)
        ctrl.reset()
        u_clean = ctrl.run([0.1, 0.2, 0.3], [1.0, 1.0, 1.0])
        assert_allclose(np.append(u_before, u_next), u_clean, err_msg=f"{ctrl.kind}: state hit")


def test_chunked_run_equals_one_shot() -> None:
    rng = np.random.default_rng(1)
    y = rng.standard_normal(500)
    r = rng.standard_normal(500)
    for make in (
        lambda: PID(kp=1.0, ki=0.5, kd=0.1, tf=0.02, sample_time=0.1, u_max=1.0),
        lambda: seed_dmc(3.0, u_min=-1.0, u_max=1.0),
    ):
        whole = make().run(y, r)
        c = make()
        parts = np.concatenate([c.run(y[:123], r[:123]), c.run(y[123:], r[123:])])
        assert_allclose(parts, whole, rtol=0, atol=0, err_msg="chunked != one-shot")


def test_description_json_and_round_trip() -> None:
    rng = np.random.default_rng(6)
    y = rng.standard_normal(200)
    r = rng.standard_normal(200)
    ctrls = [
        make_controller("pid", kp=1.0, ti=2.0, td=0.1, tf=0.01, sample_time=0.1, b=0.5),
        make_controller("pid", kp=1.0, ki=0.3, sample_time=0.1, u_min=-1.0, u_max=float("inf")),
        make_controller(
            "dmc", B=B_FO.tolist(), A=A_FO.tolist(), model_horizon=80, p=50, m=5, lam=3.0
        ),
        make_controller("rst", R=[1.0, -0.4], S=[1.0, -1.0], T=[0.6]),
    ]
    for ctrl in ctrls:
        d = json.loads(json.dumps(ctrl.description()))
        assert set(d) == {"type", "settings", "rst", "linear"}
        assert set(d["rst"]) == {"R", "S", "T"}
        rebuilt = make_controller(d["type"], **d["settings"])
        assert_allclose(rebuilt.run(y, r), ctrl.run(y, r), err_msg=f"{d['type']} round trip")
        assert_allclose(RST.of(**d["rst"]).S, ctrl.to_rst().S)
    assert ctrls[0].description()["linear"] is True
    assert ctrls[1].description()["linear"] is False
    assert ctrls[1].description()["settings"]["u_max"] is None


# ------------------------------------------------------------------------------------------
# bad settings
# ------------------------------------------------------------------------------------------

BAD = [
    ("pid", {"kp": 1.0, "sample_time": 0.0}, "sample_time"),
    ("pid", {"kp": 1.0, "sample_time": float("nan")}, "sample_time"),
    ("pid", {"kp": 1.0, "sample_time": -0.1}, "sample_time"),
    ("pid", {"kp": True, "sample_time": 0.1}, "kp"),
    ("pid", {"kp": float("nan"), "sample_time": 0.1}, "kp"),
    ("pid", {"kp": "1", "sample_time": 0.1}, "kp"),
    ("pid", {"kp": 1.0, "ki": -0.5, "sample_time": 0.1}, "ki"),
    ("pid", {"kp": 1.0, "ti": 0.0, "sample_time": 0.1}, "ti"),
    ("pid", {"kp": 1.0, "ti": -1.0, "sample_time": 0.1}, "ti"),
    ("pid", {"kp": 1.0, "ki": 1.0, "ti": 1.0, "sample_time": 0.1}, "ti"),
    ("pid", {"kp": 1.0, "td": -0.1, "sample_time": 0.1}, "td"),
    ("pid", {"kp": 1.0, "kd": 0.1, "tf": -0.01, "sample_time": 0.1}, "tf"),
    ("pid", {"kp": 1.0, "sample_time": 0.1, "u_min": 1.0, "u_max": 1.0}, "u_min"),
    ("pid", {"kp": 1.0, "sample_time": 0.1, "u_min": float("nan")}, "u_min"),
    ("pid", {"kp": 1.0, "sample_time": 0.1, "anti_windup": "magic"}, "anti_windup"),
    ("pid", {"kp": 0.0, "sample_time": 0.1}, "kp"),
    ("pid", {"kp": 1.0}, "sample_time"),
    ("pid", {"kp": 1.0, "sample_time": 0.1, "gain": 2.0}, "gain"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 2, "m": 3}, "m"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 0, "m": 1}, "p"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 2.5, "m": 1}, "p"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 2, "m": True}, "m"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 5, "m": 1}, "step_response"),
    ("dmc", {"step_response": [0.0, 0.0, 0.0], "p": 3, "m": 1, "lam": 1.0}, "step_response"),
    ("dmc", {"step_response": [0.0, np.nan, 0.8], "p": 2, "m": 1}, "step_response"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 2, "m": 1, "gamma": 0.0}, "gamma"),
    ("dmc", {"step_response": [0.0, 0.5, 0.8], "p": 2, "m": 1, "lam": -1.0}, "lam"),
    ("dmc", {"step_response": [0.0, 0.0, 0.0, 1.0], "p": 4, "m": 4, "lam": 0.0}, "lam"),
    (
        "dmc",
        {"step_response": [0.0, 0.5, 0.8], "p": 2, "m": 1, "u_min": 2.0, "u_max": 1.0},
        "u_min",
    ),
    ("dmc", {"B": [0.5, 0.5], "A": [1.0, -0.5], "model_horizon": 10, "p": 5, "m": 1}, "B"),
    ("dmc", {"B": [0.0, 0.5], "A": [1.0, -0.5], "p": 5, "m": 1}, "model_horizon"),
    ("dmc", {"p": 5, "m": 1}, "step_response"),
    ("rst", {"R": [1.0], "S": [0.0, 1.0]}, "S"),
    ("rst", {"R": [np.inf], "S": [1.0]}, "R"),
    ("rst", {"S": [1.0]}, "R"),
    ("mpc", {}, "kind"),
]


@pytest.mark.parametrize(("kind", "settings", "name"), BAD)
def test_bad_settings_raise(kind: str, settings: dict[str, Any], name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        make_controller(kind, **settings)


def test_bad_helper_settings() -> None:
    with pytest.raises(ParameterError, match="lam"):
        imc_tuning_fopdt(1.0, 1.0, 0.1, 0.0)
    with pytest.raises(ParameterError, match="tau"):
        imc_tuning_fopdt(1.0, -1.0, 0.1, 1.0)
    with pytest.raises(ParameterError, match="k"):
        imc_tuning_fopdt(0.0, 1.0, 0.1, 1.0)
    with pytest.raises(ParameterError, match="time_constants"):
        half_rule_fopdt(1.0, [])
    with pytest.raises(ParameterError, match=r"time_constants\[1\]"):
        half_rule_fopdt(1.0, [1.0, -2.0])
    with pytest.raises(ParameterError, match="delay"):
        half_rule_fopdt(1.0, [1.0], delay=-1.0)
    with pytest.raises(ParameterError, match="n"):
        step_response_from_tf([0.0, 1.0], [1.0, -0.5], 0)


def test_core_controllers_do_not_import_rclpy() -> None:
    code = (
        "import sys, clid_ros.core.controllers; "
        "sys.exit(1 if any(m.split('.')[0] in ('rclpy', 'rosidl_runtime_py') for m in sys.modules)"
        " else 0)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_a_controller_whose_roots_overflow_is_a_parameter_error() -> None:
    """``S = [1e-300, 1.8e8]`` (found by the long run of the node-parameter property): its root
    overflows; was a LinAlgError traceback from numpy.roots, now a one-line ParameterError."""
    import pytest as _pytest

    from clid_ros.core.controllers import RSTController
    from clid_ros.core.errors import ParameterError
    from clid_ros.core.poly import RST

    with _pytest.raises(ParameterError, match="controller S"):
        RSTController(RST.of([1.0], [1e-300, 179769314.0], [1.0]))
