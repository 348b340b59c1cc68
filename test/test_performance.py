"""Predicted and measured loop variances (clid_ros.core.performance).

References: a closed form for a first-order loop (geometric sums, 1e-10); a sample-by-sample
simulation of the same loop written out here (the project's controllers through
``closedloop.ControllerStep``, the plant as its own difference equation), equal to the
``lfilter`` prediction of the same excitation to 1e-9; the white-noise H2 prediction against long
simulations with seeded noise, within 4 % (the relative standard error of a sample variance of
these correlated signals over 200 000 samples is below 1 %)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from clid_ros.core.closedloop import ControllerStep
from clid_ros.core.controllers import RSTController, make_controller
from clid_ros.core.design import design
from clid_ros.core.errors import DataError, ParameterError
from clid_ros.core.performance import (
    Performance,
    measured_performance,
    performance_differential,
    predict_performance,
)
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import SCENARIOS

SIMUBF = SCENARIOS["simubf"]
A_S, B_S, C_S = SIMUBF["plant"]["A"], SIMUBF["plant"]["B"], SIMUBF["plant"]["C"]
RST_S = RST.of(SIMUBF["controller"]["R"], SIMUBF["controller"]["S"], SIMUBF["controller"]["T"])


def simulate_loop(A, B, controller, injection, x, e=None, C=(1.0,), setpoint=0.0):
    """``A y = B u + C e`` closed by ``controller`` as the controller node does (ControllerStep),
    the plant written out as its difference equation; returns (y, u)."""
    n = len(x)
    e = np.zeros(n) if e is None else e
    step = ControllerStep(controller, injection, setpoint)
    y, u = np.zeros(n), np.zeros(n)
    for t in range(n):
        acc = sum(B[i] * u[t - i] for i in range(1, len(B)) if t - i >= 0)
        acc += sum(C[i] * e[t - i] for i in range(len(C)) if t - i >= 0)
        acc -= sum(A[i] * y[t - i] for i in range(1, len(A)) if t - i >= 0)
        y[t] = acc
        u[t] = step.answer(y[t], x[t]).u
    return y, u


def test_first_order_closed_form():
    """A = 1 − a q⁻¹, B = b q⁻¹, R = r0, S = 1, T = t0: P = 1 − p q⁻¹ with p = a − b r0;
    y = b t0 q⁻¹/P x, u = t0 (1 − a q⁻¹)/P x, noise y = e/P, u = −r0 e/P."""
    a, b, r0, t0, sx2, s2 = 0.8, 0.5, 0.6, 0.9, 1.7, 0.3
    p = a - b * r0
    rst = RST.of([r0], [1.0], [t0])
    perf = predict_performance([1.0, -a], [0.0, b], rst, injection="setpoint",
                               excitation_variance=sx2, noise_variance=s2)  # fmt: skip
    vy = sx2 * b * b * t0 * t0 / (1 - p * p) + s2 / (1 - p * p)
    vu = sx2 * t0 * t0 * (1 + (p - a) ** 2 / (1 - p * p)) + s2 * r0 * r0 / (1 - p * p)
    assert perf.output_variance == pytest.approx(vy, rel=1e-10)
    assert perf.input_variance == pytest.approx(vu, rel=1e-10)
    # actuator injection: T = S = 1 → y = b q⁻¹/P x, u = (1 − a q⁻¹)/P x
    act = predict_performance([1.0, -a], [0.0, b], rst, injection="actuator",
                              excitation_variance=sx2)  # fmt: skip
    assert act.output_variance == pytest.approx(sx2 * b * b / (1 - p * p), rel=1e-10)
    assert act.input_variance == pytest.approx(sx2 * (1 + (p - a) ** 2 / (1 - p * p)), rel=1e-10)


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
@pytest.mark.parametrize("method, authority", [("rst", 0.5), ("pid", 6.0), ("dmc", 1.0)])
def test_excitation_sequence_equals_simulated_loop(injection, method, authority):
    """With the excitation sequence the prediction is the loop's own response: the designed
    controller (built by make_controller) run by ControllerStep on the difference equation."""
    d = design(method, A_S, B_S, sample_time=1.0, authority=authority)
    ctrl = make_controller(d.controller["type"], **d.controller["settings"])
    x = np.random.default_rng(5).choice([-1.0, 1.0], size=2000)
    y, u = simulate_loop(A_S, B_S, ctrl, injection, x, setpoint=0.0)
    skip = x.size // 10
    pred = predict_performance(A_S, B_S, d.rst(), injection=injection, excitation=x)
    assert pred.output_variance == pytest.approx(np.var(y[skip:]), rel=1e-9)
    assert pred.input_variance == pytest.approx(np.var(u[skip:]), rel=1e-9)


def test_setpoint_only_moves_the_mean():
    x = np.random.default_rng(6).normal(size=3000)
    ctrl = RSTController(RST_S)
    y, u = simulate_loop(A_S, B_S, ctrl, "setpoint", x, setpoint=0.0)
    ctrl.reset()
    y2, u2 = simulate_loop(A_S, B_S, ctrl, "setpoint", x, setpoint=4.0)
    skip = 300 + 300  # the step's transient gone too
    assert np.var(y2[skip:]) == pytest.approx(np.var(y[skip:]), rel=1e-9)
    assert np.var(u2[skip:]) == pytest.approx(np.var(u[skip:]), rel=1e-9)
    a = predict_performance(A_S, B_S, RST_S, injection="setpoint", excitation=x, setpoint=4.0)
    b = predict_performance(A_S, B_S, RST_S, injection="setpoint", excitation=x)
    assert a == b


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
def test_white_noise_prediction_against_long_simulation(injection):
    """H2 prediction (white excitation of variance 0.5 and ARMAX noise C e of variance 0.2 on
    SIMUBF's loop) against the sample variances of a 200 000-sample simulation."""
    n = 200_000
    rng = np.random.default_rng(11)
    x = rng.normal(scale=math.sqrt(0.5), size=n)
    e = rng.normal(scale=math.sqrt(0.2), size=n)
    y, u = _fast_loop(A_S, B_S, C_S, RST_S, injection, x, e)
    pred = predict_performance(A_S, B_S, RST_S, injection=injection, excitation_variance=0.5,
                               noise_variance=0.2, C=C_S)  # fmt: skip
    meas = measured_performance(y[1000:], u[1000:])
    assert pred.output_variance == pytest.approx(meas.output_variance, rel=0.04)
    assert pred.input_variance == pytest.approx(meas.input_variance, rel=0.04)


def _fast_loop(A, B, C, rst, injection, x, e):
    """The loop of :func:`simulate_loop` with the RST as a difference equation (numpy, no
    ControllerStep; checked against it on the first samples)."""
    n = x.size
    y, u, uc = np.zeros(n), np.zeros(n), np.zeros(n)
    R, S, T = rst.R, rst.S, rst.T
    r = x if injection == "setpoint" else np.zeros(n)
    for t in range(n):
        acc = 0.0
        for i in range(1, len(B)):
            if t >= i:
                acc += B[i] * u[t - i]
        for i in range(len(C)):
            if t >= i:
                acc += C[i] * e[t - i]
        for i in range(1, len(A)):
            if t >= i:
                acc -= A[i] * y[t - i]
        y[t] = acc
        v = 0.0
        for i in range(len(T)):
            if t >= i:
                v += T[i] * r[t - i]
        for i in range(len(R)):
            if t >= i:
                v -= R[i] * y[t - i]
        for i in range(1, len(S)):
            if t >= i:
                v -= S[i] * uc[t - i]
        uc[t] = v / S[0]
        u[t] = uc[t] + (x[t] if injection == "actuator" else 0.0)
    return y, u


def test_fast_loop_is_the_controller_step_loop():
    rng = np.random.default_rng(2)
    x, e = rng.normal(size=300), rng.normal(size=300)
    for inj in ("setpoint", "actuator"):
        y1, u1 = simulate_loop(A_S, B_S, RSTController(RST_S), inj, x, e, C=C_S)
        y2, u2 = _fast_loop(A_S, B_S, C_S, RST_S, inj, x, e)
        assert np.max(np.abs(y1 - y2)) <= 1e-12 and np.max(np.abs(u1 - u2)) <= 1e-12


def test_measured_and_differential():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    u = np.array([0.0, 0.0, 1.0, 1.0])
    m = measured_performance(y, u)
    assert m == Performance(1.25, 0.25)
    p = Performance(2.0, 0.5)
    assert p.cost(0.1) == pytest.approx(2.05, rel=1e-15)
    assert performance_differential(p, m, 0.1) == pytest.approx(2.05 - 1.275, rel=1e-14)
    assert performance_differential(m, p, 0.0) == pytest.approx(0.75, rel=1e-15)
    assert p.as_dict() == {"output_variance": 2.0, "input_variance": 0.5}


def test_bad_input():
    with pytest.raises(ParameterError, match="unstable"):
        predict_performance([1.0, -0.5], [0.0, 1.0], RST.of([3.0], [1.0]), injection="setpoint")
    with pytest.raises(ParameterError, match="injection"):
        predict_performance(A_S, B_S, RST_S, injection="output")
    with pytest.raises(ParameterError, match="noise_variance"):
        predict_performance(A_S, B_S, RST_S, injection="setpoint", noise_variance=-1.0)
    with pytest.raises(ParameterError, match="excitation"):
        predict_performance(A_S, B_S, RST_S, injection="setpoint", excitation=[1.0, float("nan")]
                            * 20)  # fmt: skip
    with pytest.raises(ParameterError, match="rho"):
        Performance(1.0, 1.0).cost(-1.0)
    with pytest.raises(DataError, match="equal length"):
        measured_performance([1.0, 2.0], [1.0])
    with pytest.raises(DataError, match="finite"):
        measured_performance([1.0, float("inf")], [1.0, 2.0])
