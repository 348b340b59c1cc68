"""Tests of clid_ros.core.estimators (and its kernels) against independent references.

Reference facts, none taken from the code under test:

* noise-free ARX data: recursive least squares is the regularised batch least-squares solution
  ``θ̂ = (F0⁻¹ + Σ φφᵀ)⁻¹ Σ φ y``, whose distance to the truth is ``F(t) F0⁻¹ θ`` (bounded below);
* straightforward numpy implementations of the PAA of Landau, 001_d05c7d16d2c69aac.txt ("The
  Parameter Adaptation Algorithm": ``F(t+1) = [F − FΦΦᵀF/(λ1/λ2 + ΦᵀFΦ)]/λ1``,
  ``θ̂(t+1) = θ̂(t) + F(t+1)Φ(t)ε⁰(t+1)``) with the *standard* (symmetrised) covariance update, the
  open-loop output-error predictor, the closed-loop predictor ``S û = −R ŷ + T r``, the filters
  ``S/P̂`` of F-CLOE/AF-CLOE and X-CLOE's ``ε_CLf = ε_CL/S`` — written from the seed's equations;
* the SIMUBF truth ``A = 1 − 1.5q⁻¹ + 0.7q⁻²``, ``B = q⁻¹ + 0.5q⁻²`` (001_d05c7d16d2c69aac.txt,
  "File SIMUBF") for Monte-Carlo bias checks; the X-CLOE identity ``H* = C*S − A*S − B*R``
  (001_d05c7d16d2c69aac.txt, "Identification in Closed Loop of ARMAX Models") under which the
  predictor error is the white noise ``e`` itself;
* the closed form ``λ1(k) = 1 − (1 − λ1(0)) λ0ᵏ`` of the variable forgetting factor and the
  exponentially weighted least-squares solution for fixed forgetting.
"""

from __future__ import annotations

import copy
import math
import pickle
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.signal import lfilter

from clid_ros.core import accel
from clid_ros.core.batch import fit_cloe_batch
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.errors import DataError, ModelError, ParameterError
from clid_ros.core.estimators import (
    Estimator,
    EstimatorConfig,
    GainSchedule,
    identify,
    xcloe_noise_order,
    xcloe_noise_polynomial,
)
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import Setup, build

ALGS = ("rls", "cloe", "fcloe", "afcloe", "xcloe", "rels", "rml", "roe")

# Landau, 001_d05c7d16d2c69aac.txt, "File SIMUBF": plant and RST controller
A_TRUE = np.array([1.0, -1.5, 0.7])
B_TRUE = np.array([0.0, 1.0, 0.5])
C_SIMUBF = np.array([1.0, 1.6, 0.9])
THETA_TRUE = np.array([-1.5, 0.7, 1.0, 0.5])  # a1, a2, b1, b2
SIMUBF_RST = RST.of([0.8659, -1.2763, 0.5204], [1.0, -0.6283, -0.3717], [0.11])
# 001_d05c7d16d2c69aac.txt "An interesting connection CL/OL": R = 0, S = T = 1 gives the open-loop
# algorithms
OPEN_LOOP = RST.of([0.0], [1.0], [1.0])

NUMBA = accel.backend_name() == "numba"
needs_numba = pytest.mark.skipif(
    not NUMBA, reason="numba unavailable (accel.backend_name() == 'python'): too slow interpreted"
)


# ----------------------------------------------------------------------------------------------
# independent reference implementations (plain numpy, time-indexed, standard-form covariance)
# ----------------------------------------------------------------------------------------------


def _at(x: np.ndarray, t: int) -> Any:
    """``x[t]`` for t >= 0, zero (of the right shape) before the start: zero initial conditions."""
    return x[t] if t >= 0 else np.zeros_like(x[0])


def _strictly_stable(p: np.ndarray) -> bool:
    p = np.trim_zeros(np.asarray(p, dtype=float), "b")
    return p.size <= 1 or bool(np.all(np.abs(np.roots(p)) < 1.0))


def _paa_step(
    theta: np.ndarray, F: np.ndarray, Phi: np.ndarray, eps0: float, lam1: float, lam2: float
) -> tuple[np.ndarray, np.ndarray]:
    """001_d05c7d16d2c69aac.txt, "The Parameter Adaptation Algorithm":
    F(t+1) = [F − FΦΦᵀF/(λ1/λ2 + ΦᵀFΦ)]/λ1 (symmetrised); θ += F(t+1) Φ ε⁰."""
    FPhi = F @ Phi
    F_new = (F - np.outer(FPhi, FPhi) / (lam1 / lam2 + Phi @ FPhi)) / lam1
    F_new = 0.5 * (F_new + F_new.T)
    return theta + F_new @ Phi * eps0, F_new


def reference_oe(
    y: np.ndarray, u: np.ndarray, na: int, nb: int, d: int, fin: float, lam1: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Landau's open-loop recursive output-error algorithm (parallel model, a priori error).

    ``ŷ⁰(t+1) = θ̂ᵀ(t)φ(t)``, ``φ(t) = [−ŷ(t) … −ŷ(t−nA+1), u(t−d) … u(t−d−nB+1)]`` with ``ŷ`` the
    a posteriori predictions ``ŷ(t+1) = θ̂ᵀ(t+1)φ(t)``; returns (θ̂ after each sample, ŷ).
    """
    N = y.size
    theta = np.zeros(na + nb)
    F = fin * np.eye(na + nb)
    yhat = np.zeros(N)
    thetas = np.zeros((N, na + nb))
    phi_prev = None
    for t in range(N):
        if phi_prev is not None:
            theta, F = _paa_step(theta, F, phi_prev, y[t] - theta @ phi_prev, lam1, 1.0)
            yhat[t] = theta @ phi_prev
        phi_prev = np.array(
            [-_at(yhat, t - i) for i in range(na)] + [_at(u, t - d - i) for i in range(nb)]
        )
        thetas[t] = theta
    return thetas, yhat


def reference_closed_loop(
    alg: str,
    y: np.ndarray,
    r: np.ndarray,
    u: np.ndarray,
    na: int,
    nb: int,
    d: int,
    ctrl: RST,
    *,
    fin: float = 1000.0,
    lam1: float = 1.0,
    lam0: float = 1.0,
    lam2: float = 1.0,
    filter_after: int = 0,
    filter_P: np.ndarray | None = None,
    nc: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RLS / CLOE / F-CLOE / AF-CLOE / X-CLOE written from 001_d05c7d16d2c69aac.txt ("The CLOE
    Algorithms").

    Closed-loop predictor ``S û(t) = −R ŷ(t) + T r(t)``; ``φ(t) = [−ŷ(t) …, û(t−d) …]`` (RLS: the
    measured y and u); ``Φ = (S/P̂) φ`` for F-CLOE/AF-CLOE once a Schur-stable ``P̂ = ÂS + B̂R``
    (np.roots) is in use — before that ``Φ = φ``; X-CLOE appends ``ε_CLf(t) …`` with
    ``S ε_CLf = ε_CL = y − ŷ``. ``trace F`` is capped at ``trace F0`` (documented ceiling). A
    sample whose ``y(t)`` or regressor ``φ(t−1)`` is not finite is not used for adaptation.
    """
    R, S, T = ctrl.R, ctrl.S, ctrl.T
    N = y.size
    nh = 0
    if alg == "xcloe":
        nc_ = na if nc is None else nc
        nh = max(nc_ + S.size - 1, na + S.size - 1, nb + d + R.size - 1)
    n = na + nb + nh
    trace_max = n * fin
    theta = np.zeros(n)
    F = fin * np.eye(n)
    yhat = np.zeros(N)
    uhat = np.zeros(N)
    epsf = np.zeros(N)
    phis = np.zeros((N, n))
    Phis = np.zeros((N, n))
    thetas = np.zeros((N, n))
    P = None if filter_P is None else np.asarray(filter_P, dtype=float)
    updates = 0
    for t in range(N):
        # documented bad-sample rule: no update where y(t) or the regressor is not finite
        if t > 0 and np.isfinite(y[t]) and np.all(np.isfinite(phis[t - 1])):
            theta, F = _paa_step(theta, F, Phis[t - 1], y[t] - theta @ phis[t - 1], lam1, lam2)
            tr = np.trace(F)
            if tr > trace_max:
                F = F * (trace_max / tr)
            lam1 = lam0 * lam1 + 1.0 - lam0
            updates += 1
        if t > 0:
            yhat[t] = theta @ phis[t - 1]
        uhat[t] = (
            sum(T[i] * _at(r, t - i) for i in range(T.size))
            - sum(R[i] * _at(yhat, t - i) for i in range(R.size))
            - sum(S[i] * _at(uhat, t - i) for i in range(1, S.size))
        ) / S[0]
        src_y, src_u = (y, u) if alg == "rls" else (yhat, uhat)
        phis[t, :na] = [-_at(src_y, t - i) for i in range(na)]
        phis[t, na : na + nb] = [_at(src_u, t - d - i) for i in range(nb)]
        if alg == "xcloe":
            eps = y[t] - yhat[t] if np.isfinite(y[t]) else 0.0  # documented: ε_CL = 0 if y missing
            epsf[t] = (eps - sum(S[i] * _at(epsf, t - i) for i in range(1, S.size))) / S[0]
            phis[t, na + nb :] = [_at(epsf, t - i) for i in range(nh)]
        if (
            alg in ("fcloe", "afcloe")
            and updates >= filter_after
            and (alg == "afcloe" or P is None)
        ):
            A_hat = np.concatenate([[1.0], theta[:na]])
            B_hat = np.concatenate([np.zeros(d + 1), theta[na : na + nb]])
            AS, BR = np.convolve(A_hat, S), np.convolve(B_hat, R)
            cand = np.zeros(max(AS.size, BR.size))
            cand[: AS.size] += AS
            cand[: BR.size] += BR
            if _strictly_stable(cand):
                P = cand
        if alg in ("fcloe", "afcloe") and P is not None:
            acc = sum(S[i] * _at(phis, t - i) for i in range(S.size))
            acc = acc - sum(P[i] * _at(Phis, t - i) for i in range(1, P.size))
            Phis[t] = acc / P[0]
        else:
            Phis[t] = phis[t]
        thetas[t] = theta
    return thetas, yhat


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def simubf3() -> tuple[Setup, LoopData]:
    setup = build("simubf", seed=3)
    return setup, simulate(setup)


@pytest.fixture(scope="module")
def simubf5000() -> LoopData:
    return simulate(build("simubf", seed=1, samples=5000))


def closed_loop_lfilter(
    r: np.ndarray, e: np.ndarray, A: np.ndarray, B: np.ndarray, C: np.ndarray, ctrl: RST
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop in closed form: ``y = BT/P r + CS/P e``, ``u = AT/P r − CR/P e``."""
    AS, BR = np.convolve(A, ctrl.S), np.convolve(B, ctrl.R)
    P = np.zeros(max(AS.size, BR.size))
    P[: AS.size] += AS
    P[: BR.size] += BR
    y = lfilter(np.convolve(B, ctrl.T), P, r) + lfilter(np.convolve(C, ctrl.S), P, e)
    u = lfilter(np.convolve(A, ctrl.T), P, r) - lfilter(np.convolve(C, ctrl.R), P, e)
    return y, u


# ----------------------------------------------------------------------------------------------
# 1. RLS on noise-free ARX data
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("A", "b", "d"),
    [
        ([1.0, -1.5, 0.7], [1.0, 0.5], 0),
        ([1.0, -1.5, 0.7], [1.0, 0.5], 1),
        ([1.0, -1.5, 0.7], [1.0, 0.5], 2),
        # (1 − 0.5q⁻¹)(1 − 1.5q⁻¹ + 0.7q⁻²): na = 3
        ([1.0, -2.0, 1.45, -0.35], [1.0, 0.5], 1),
    ],
)
def test_rls_recovers_noise_free_arx_exactly(A: list[float], b: list[float], d: int) -> None:
    na, nb = len(A) - 1, len(b)
    N, fin = 4000, 1e6
    rng = np.random.default_rng(10 + d + na)
    u = rng.standard_normal(N)
    y = lfilter(np.concatenate([np.zeros(d + 1), b]), A, u)  # A y = q^-d B u, no noise
    est = Estimator(EstimatorConfig("rls", na, nb, d, fin=fin))
    est.run(y, np.zeros(N), u)
    theta_true = np.concatenate([A[1:], b])

    # regressors φ(t) = [-y(t) …, u(t-d) …] predicting y(t+1), t = 0 … N-2 (zero before start)
    Phi = np.array(
        [
            [-y[t - i] if t - i >= 0 else 0.0 for i in range(na)]
            + [u[t - d - i] if t - d - i >= 0 else 0.0 for i in range(nb)]
            for t in range(N - 1)
        ]
    )
    M = Phi.T @ Phi
    # θ̂ = (F0⁻¹ + M)⁻¹ Φᵀy and θ̂ − θ = −(F0⁻¹ + M)⁻¹ F0⁻¹ θ: ‖θ̂ − θ‖ ≤ ‖θ‖ / (fin λmin(M))
    bound = np.linalg.norm(theta_true) / (fin * np.linalg.eigvalsh(M).min())
    assert bound < 1e-8, f"initial-condition bias bound {bound:.2e} too large for this check"
    regularised = np.linalg.solve(np.eye(na + nb) / fin + M, Phi.T @ y[1:])
    assert_allclose(est.theta, regularised, atol=1e-10, err_msg="RLS != regularised batch LS")
    assert_allclose(est.theta, theta_true, atol=1e-8, err_msg=f"RLS, A={A}, b={b}, d={d}")
    m = est.model()
    assert_allclose(m.A, A, atol=1e-8, err_msg="model().A")
    assert_allclose(m.B, np.concatenate([np.zeros(d + 1), b]), atol=1e-8, err_msg="model().B")


# ----------------------------------------------------------------------------------------------
# 2. CLOE with R = 0, S = T = 1 is open-loop output error
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("d", [0, 2])
def test_open_loop_cloe_converges_on_noise_free_oe_data(d: int) -> None:
    rng = np.random.default_rng(40 + d)
    N = 3000
    u = rng.standard_normal(N)
    y = lfilter(np.concatenate([np.zeros(d + 1), [1.0, 0.5]]), A_TRUE, u)
    # fixed forgetting: on noise-free data the parameter error then decays geometrically
    cfg = EstimatorConfig("cloe", 2, 2, d, schedule=GainSchedule(lam1=0.98))
    est = Estimator(cfg, OPEN_LOOP)
    traj = est.run(y, u)
    assert_allclose(est.theta, THETA_TRUE, atol=1e-6, err_msg=f"open-loop OE, d={d}")
    # the a posteriori prediction then is the frozen-model output lfilter(B̂, Â, u)
    m = est.model()
    tail = slice(N - 200, N)
    assert_allclose(
        traj.yhat[tail], lfilter(m.B, m.A, u)[tail], atol=1e-5, err_msg="ŷ vs frozen B̂/Â u"
    )


@pytest.mark.parametrize("lam1", [1.0, 0.98])
def test_open_loop_cloe_equals_reference_output_error_algorithm(lam1: float) -> None:
    rng = np.random.default_rng(5)
    N = 500
    u = np.sign(rng.standard_normal(N))
    y = lfilter(B_TRUE, A_TRUE, u) + 0.2 * rng.standard_normal(N)
    est = Estimator(
        EstimatorConfig("cloe", 2, 2, 0, schedule=GainSchedule(lam1=lam1)), OPEN_LOOP, pure=True
    )
    traj = est.run(y, u)
    ref_theta, ref_yhat = reference_oe(y, u, 2, 2, 0, 1000.0, lam1)
    assert_allclose(traj.theta, ref_theta, atol=1e-9, rtol=0, err_msg="θ̂(t) vs reference OE")
    assert_allclose(traj.yhat, ref_yhat, atol=1e-9, rtol=0, err_msg="ŷ(t) vs reference OE")
    assert np.max(np.abs(ref_theta[-1] - THETA_TRUE)) < 0.2, "reference itself must converge"


# ----------------------------------------------------------------------------------------------
# 3. closed-loop algorithms against the reference implementation
# ----------------------------------------------------------------------------------------------

FILTER_MODEL = ((1.0, -1.4, 0.6), (0.0, 0.9, 0.5))  # an approximate plant for F-CLOE's S/P̂

REFERENCE_CASES: list[tuple[str, dict[str, Any]]] = [
    ("rls", {}),
    ("cloe", {}),
    ("cloe", {"lam1": 0.98}),
    ("fcloe", {"filter_model": FILTER_MODEL}),
    ("fcloe", {}),  # filter frozen at its own estimate after 256 updates
    ("afcloe", {}),  # filters by S/P̂(t) after 50 updates
    ("afcloe", {"filter_after": 0}),  # early P̂(t) unstable: kept / not adopted
    ("afcloe", {"lam1": 0.95, "lam0": 0.99}),
    ("xcloe", {}),
    ("xcloe", {"nc": 1}),
]


@pytest.mark.parametrize(
    ("alg", "opts"),
    REFERENCE_CASES,
    ids=[f"{a}-{'-'.join(o) or 'default'}" for a, o in REFERENCE_CASES],
)
def test_kernel_equals_reference_on_simubf(
    alg: str, opts: dict[str, Any], simubf3: tuple[Setup, LoopData]
) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    r = data.excitation()
    sched = GainSchedule(lam1=opts.get("lam1", 1.0), lam0=opts.get("lam0", 1.0))
    cfg = EstimatorConfig(
        alg, 2, 2, 0, nc=opts.get("nc"), schedule=sched,
        filter_after=opts.get("filter_after"), filter_model=opts.get("filter_model"),
    )  # fmt: skip
    est = Estimator(cfg, ctrl)
    traj = est.run(data.y, r, data.u)
    filter_P = None
    if "filter_model" in opts:
        A_f, B_f = (np.asarray(p) for p in opts["filter_model"])
        filter_P = np.convolve(A_f, ctrl.S)
        filter_P[: B_f.size + ctrl.R.size - 1] += np.convolve(B_f, ctrl.R)
    ref_theta, ref_yhat = reference_closed_loop(
        alg, data.y, r, data.u, 2, 2, 0, ctrl, lam1=sched.lam1, lam0=sched.lam0,
        filter_after=cfg.filter_after_eff, filter_P=filter_P, nc=opts.get("nc"),
    )  # fmt: skip
    assert_allclose(traj.theta, ref_theta, atol=1e-8, rtol=0, err_msg=f"{alg} {opts}: θ̂(t)")
    assert_allclose(traj.yhat, ref_yhat, atol=1e-8, rtol=0, err_msg=f"{alg} {opts}: ŷ(t)")
    if alg in ("fcloe", "afcloe"):
        assert est.counters()["filter_adopted"] == 1, "the filter S/P̂ must have been used"


@pytest.mark.parametrize("structure", [(2, 2, 1), (1, 3, 0), (3, 2, 0)], ids=str)
@pytest.mark.parametrize("alg", ["cloe", "fcloe", "afcloe", "xcloe"])
def test_kernel_equals_reference_other_structures(
    alg: str, structure: tuple[int, int, int], simubf3: tuple[Setup, LoopData]
) -> None:
    """Delays and orders other than SIMUBF's own (the model need not be right for the
    algorithm's equations to apply)."""
    setup, data = simubf3
    na, nb, d = structure
    cfg = EstimatorConfig(alg, na, nb, d)
    traj = Estimator(cfg, setup.predictor_controller).run(data.y, data.r)
    ref_theta, _ = reference_closed_loop(
        alg, data.y, data.r, data.u, na, nb, d, setup.predictor_controller,
        filter_after=cfg.filter_after_eff, lam1=cfg.schedule.lam1, lam0=cfg.schedule.lam0,
    )  # fmt: skip
    assert_allclose(traj.theta, ref_theta, atol=1e-8, rtol=0, err_msg=f"{alg} {structure}")


@pytest.mark.parametrize("alg", ["cloe", "afcloe", "xcloe"])
def test_kernel_equals_reference_actuator_injection(alg: str) -> None:
    """Excitation added to the plant input: the predictor uses T = S and the excitation ru."""
    setup = build("simubf", injection="actuator", seed=3)
    data = simulate(setup)
    ctrl = setup.predictor_controller
    assert_array_equal(ctrl.T, ctrl.S)
    ru = data.excitation()
    assert data.ru is not None and ru is data.ru
    cfg = EstimatorConfig(alg, 2, 2, 0)
    est = Estimator(cfg, ctrl)
    traj = est.run(data.y, ru)
    ref_theta, _ = reference_closed_loop(
        alg, data.y, ru, data.u, 2, 2, 0, ctrl, filter_after=cfg.filter_after_eff,
        lam1=cfg.schedule.lam1, lam0=cfg.schedule.lam0,
    )  # fmt: skip
    assert_allclose(traj.theta, ref_theta, atol=1e-8, rtol=0, err_msg=f"{alg}, actuator")
    assert_allclose(est.theta[:4], THETA_TRUE, atol=0.1, err_msg="actuator injection estimate")


def test_filtered_algorithms_differ_from_cloe(simubf3: tuple[Setup, LoopData]) -> None:
    """Non-vacuity of the reference comparison: Φ = (S/P̂)φ really changes the estimates."""
    setup, data = simubf3
    ctrl = setup.predictor_controller
    base = Estimator(EstimatorConfig("cloe", 2, 2, 0), ctrl).run(data.y, data.r).theta
    for alg in ("fcloe", "afcloe"):
        th = Estimator(EstimatorConfig(alg, 2, 2, 0), ctrl).run(data.y, data.r).theta
        n_f = EstimatorConfig(alg, 2, 2, 0).filter_after_eff
        assert_array_equal(th[: n_f + 1], base[: n_f + 1], err_msg=f"{alg}: Φ = φ before filtering")
        assert np.max(np.abs(th[-1] - base[-1])) > 1e-3, f"{alg} identical to CLOE"


def test_two_pass_fcloe_uses_the_cloe_model_as_filter(simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    first = Estimator(EstimatorConfig("cloe", 2, 2, 0), ctrl)
    first.run(data.y, data.r)
    m = first.model()
    cfg = EstimatorConfig("fcloe", 2, 2, 0, filter_model=(tuple(m.A), tuple(m.B)))
    direct = Estimator(cfg, ctrl).run(data.y, data.r)
    est, traj = identify(EstimatorConfig("fcloe", 2, 2, 0), ctrl, data.y, data.r, two_pass=True)
    assert_array_equal(traj.theta, direct.theta, err_msg="two_pass != F-CLOE filtered by CLOE")
    assert est.config.filter_model is not None


# ----------------------------------------------------------------------------------------------
# 4. per-sample = batch = chunked; interpreted = compiled
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alg", ALGS)
def test_update_equals_run_and_chunked_run(alg: str, simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    N = 700
    y, r, u = data.y[:N], data.r[:N], data.u[:N]
    cfg = EstimatorConfig(alg, 2, 2, 0, filter_after=100 if alg == "fcloe" else None)
    batch = Estimator(cfg, ctrl).run(y, r, u)

    step = Estimator(cfg, ctrl)
    thetas = np.zeros_like(batch.theta)
    yhats = np.zeros(N)
    for t in range(N):
        yhats[t] = step.update(y[t], r[t], u[t])
        thetas[t] = step.theta
    assert_array_equal(thetas, batch.theta, err_msg=f"{alg}: update() != run() θ̂")
    assert_array_equal(yhats, batch.yhat, err_msg=f"{alg}: update() != run() ŷ")

    chunked = Estimator(cfg, ctrl)
    parts = [chunked.run(y[a:b], r[a:b], u[a:b]) for a, b in ((0, 1), (1, 250), (250, N))]
    assert_array_equal(np.vstack([p.theta for p in parts]), batch.theta, err_msg=f"{alg} chunks")
    assert_array_equal(np.concatenate([p.eps0 for p in parts]), batch.eps0, err_msg="ε⁰ chunks")
    assert_array_equal(chunked.covariance(), step.covariance(), err_msg=f"{alg}: F differs")
    assert chunked.counters() == step.counters()

    step.reset()
    again = step.run(y, r, u)
    assert_array_equal(again.theta, batch.theta, err_msg=f"{alg}: reset() does not restart")


@needs_numba
@pytest.mark.parametrize("alg", ALGS)
def test_pure_and_numba_kernels_agree(alg: str, simubf5000: LoopData) -> None:
    data = simubf5000
    cfg = EstimatorConfig(alg, 2, 2, 0)
    fast = Estimator(cfg, SIMUBF_RST, pure=False)
    slow = Estimator(cfg, SIMUBF_RST, pure=True)
    assert fast._run_block is not slow._run_block, "pure=False must select the compiled kernel"
    a = fast.run(data.y, data.r, data.u)
    b = slow.run(data.y, data.r, data.u)
    # the same source, no fast-math: the same numbers to the bit
    assert_array_equal(a.theta, b.theta, err_msg=f"{alg}: θ̂ numba vs python")
    assert_array_equal(a.yhat, b.yhat, err_msg=f"{alg}: ŷ numba vs python")
    assert_array_equal(a.eps0, b.eps0, err_msg=f"{alg}: ε⁰ numba vs python")
    assert_array_equal(fast.covariance(), slow.covariance(), err_msg=f"{alg}: F numba vs python")
    assert fast.counters() == slow.counters()
    assert fast.lam1 == slow.lam1 and fast.error_variance() == slow.error_variance()


@needs_numba
@pytest.mark.parametrize("alg", ALGS)
def test_pure_and_numba_per_sample_updates_agree(alg: str, simubf3: tuple[Setup, LoopData]) -> None:
    """``update()`` goes through the compiled per-sample entry point: same numbers as the
    interpreter sample by sample, NaN inputs included."""
    setup, data = simubf3
    y, r, u = data.y[:300].copy(), data.r[:300].copy(), data.u[:300].copy()
    y[[50, 51]], r[80], u[120] = np.nan, np.inf, np.nan
    cfg = EstimatorConfig(alg, 2, 2, 0, filter_after=20)
    fast = Estimator(cfg, setup.predictor_controller, pure=False)
    slow = Estimator(cfg, setup.predictor_controller, pure=True)
    for t in range(y.size):
        a, b = fast.update(y[t], r[t], u[t]), slow.update(y[t], r[t], u[t])
        assert a == b or (math.isnan(a) and math.isnan(b)), f"{alg}: ŷ({t}) {a} != {b}"
        ea, eb = fast.last_eps0, slow.last_eps0
        assert ea == eb or (math.isnan(ea) and math.isnan(eb)), f"{alg}: ε⁰({t}) {ea} != {eb}"
    assert_array_equal(fast.theta, slow.theta)
    assert_array_equal(fast.covariance(), slow.covariance())
    assert fast.counters() == slow.counters()


@pytest.mark.parametrize("alg", ["rls", "afcloe", "xcloe", "rml"])
def test_copied_and_pickled_estimators_continue_independently(
    alg: str, simubf3: tuple[Setup, LoopData]
) -> None:
    setup, data = simubf3
    y, r, u = data.y, data.r, data.u
    est = Estimator(EstimatorConfig(alg, 2, 2, 0), setup.predictor_controller)
    est.run(y[:300], r[:300], u[:300])
    clones = [copy.deepcopy(est), pickle.loads(pickle.dumps(est))]
    rest = est.run(y[300:], r[300:], u[300:])
    for c in clones:
        assert c.samples == 300
        assert_array_equal(c.run(y[300:], r[300:], u[300:]).theta, rest.theta)
        assert c.counters() == est.counters()


# ----------------------------------------------------------------------------------------------
# 5. Monte-Carlo bias on SIMUBF (001_d05c7d16d2c69aac.txt "CLOE Properties"; table "File SIMUBF")
# ----------------------------------------------------------------------------------------------

MC_SEEDS = range(20)
MC_N = 4096


@pytest.fixture(scope="module")
def mc_simubf() -> list[tuple[RST, LoopData]]:
    runs = []
    for seed in MC_SEEDS:
        setup = build("simubf", seed=seed, samples=MC_N)
        runs.append((setup.predictor_controller, simulate(setup)))
    return runs


@pytest.fixture(scope="module")
def mc_spr_noise() -> list[tuple[RST, LoopData]]:
    runs = []
    for seed in MC_SEEDS:
        setup = build("simubf", seed=seed, samples=MC_N, overrides={"plant": {"C": [1.0, 0.5]}})
        runs.append((setup.predictor_controller, simulate(setup)))
    return runs


def mc_mean(runs: list[tuple[RST, LoopData]], alg: str, **kw: Any) -> np.ndarray:
    thetas = []
    for ctrl, data in runs:
        est, _ = identify(
            EstimatorConfig(alg, 2, 2, 0, **kw), ctrl, data.y, data.r, data.u, two_pass=True
        )
        thetas.append(est.theta[:4])
    return np.mean(thetas, axis=0)


def min_real_part_minus_half(poly: np.ndarray) -> float:
    """``min_ω Re 1/poly(e^{jω}) − 1/2`` (> 0: ``1/poly − 1/2`` strictly positive real)."""
    w = np.linspace(0.0, np.pi, 4001)
    return float(np.min(np.real(1.0 / np.polyval(poly[::-1], np.exp(-1j * w)))) - 0.5)


@needs_numba
@pytest.mark.parametrize(("alg", "tol"), [("cloe", 0.03), ("fcloe", 0.03), ("afcloe", 0.03)])
def test_cloe_family_unbiased_on_simubf(
    alg: str, tol: float, mc_simubf: list[tuple[RST, LoopData]]
) -> None:
    mean = mc_mean(mc_simubf, alg)
    assert_allclose(mean, THETA_TRUE, atol=tol, rtol=0, err_msg=f"{alg}: mean of a1 a2 b1 b2")


@needs_numba
def test_xcloe_close_and_rls_biased_on_simubf(mc_simubf: list[tuple[RST, LoopData]]) -> None:
    # SIMUBF's C = 1 + 1.6q⁻¹ + 0.9q⁻² violates X-CLOE's condition 1/C − λ/2 SPR
    # (001_d05c7d16d2c69aac.txt, "X-CLOE Properties"):
    # only a looser agreement is expected (the seed's table has b2 = 0.3775 for X-CLOE)
    assert min_real_part_minus_half(C_SIMUBF) < 0
    assert_allclose(mc_mean(mc_simubf, "xcloe"), THETA_TRUE, atol=0.05, err_msg="X-CLOE mean")
    # direct open-loop RLS on closed-loop data is biased (table: a1 = -1.3991)
    rls = mc_mean(mc_simubf, "rls")
    assert abs(rls[0] + 1.5) >= 0.08, f"open-loop RLS should be biased, mean a1 = {rls[0]}"


@needs_numba
def test_default_schedules_within_1_2_of_batch_cloe_on_simubf(
    mc_simubf: list[tuple[RST, LoopData]],
) -> None:
    """Each CLOE-family algorithm with its default schedule (no schedule given) estimates a1, a2,
    b1, b2 with an rmse over the seeds at most 1.2 times that of the batch closed-loop
    output-error optimum on the same data (issue 11 item 4; measured ratios ≤ 1.06 here, X-CLOE
    with a decreasing gain: 1.8)."""
    batch = [fit_cloe_batch(d.y, d.r, ctrl, 2, 2, 0, theta0=THETA_TRUE)[0] for ctrl, d in mc_simubf]
    ref = np.sqrt(np.mean((np.array(batch) - THETA_TRUE) ** 2, axis=0))
    for alg in ("cloe", "fcloe", "afcloe", "xcloe"):
        th = [identify(EstimatorConfig(alg, 2, 2, 0), ctrl, d.y, d.r, d.u, two_pass=alg == "fcloe")
              [0].theta[:4] for ctrl, d in mc_simubf]  # fmt: skip
        ratio = np.sqrt(np.mean((np.array(th) - THETA_TRUE) ** 2, axis=0)) / ref
        assert np.all(ratio <= 1.2), f"{alg}: rmse / batch CL-OE rmse = {np.round(ratio, 2)}"


@needs_numba
@pytest.mark.parametrize("alg", ["afcloe", "xcloe"])
def test_unbiased_with_spr_noise_model(alg: str, mc_spr_noise: list[tuple[RST, LoopData]]) -> None:
    assert min_real_part_minus_half(np.array([1.0, 0.5])) > 0, "1/C − 1/2 must be SPR here"
    mean = mc_mean(mc_spr_noise, alg, nc=1)
    assert_allclose(mean, THETA_TRUE, atol=0.03, rtol=0, err_msg=f"{alg}, C = 1 + 0.5q⁻¹")


# ----------------------------------------------------------------------------------------------
# 6. covariance health: a million steps with forgetting, and wind-up without excitation
# ----------------------------------------------------------------------------------------------

SOAK_N = 1_000_000
SOAK_CHUNK = 100_000


@pytest.fixture(scope="module")
def soak_data() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(77)
    r = np.sign(rng.standard_normal(SOAK_N))
    e = 0.05 * rng.standard_normal(SOAK_N)
    y, u = closed_loop_lfilter(r, e, A_TRUE, B_TRUE, C_SIMUBF, SIMUBF_RST)
    return y, r, u


@needs_numba
@pytest.mark.parametrize("alg", ALGS)
def test_covariance_stays_spd_over_a_million_steps(
    alg: str, soak_data: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> None:
    y, r, u = soak_data
    est = Estimator(EstimatorConfig(alg, 2, 2, 0, schedule=GainSchedule(lam1=0.99)), SIMUBF_RST)
    for k in range(SOAK_N // SOAK_CHUNK):
        sl = slice(k * SOAK_CHUNK, (k + 1) * SOAK_CHUNK)
        est.run(y[sl], r[sl], u[sl], record=False)
        F = est.covariance()
        np.linalg.cholesky(F)  # raises LinAlgError unless symmetric positive definite
        assert_allclose(F, F.T, rtol=0, atol=1e-13 * np.abs(F).max(), err_msg="F not symmetric")
        assert np.all(np.isfinite(est.theta)), f"{alg}: θ̂ not finite after {(k + 1) * SOAK_CHUNK}"
    assert est.counters()["updates"] == SOAK_N - 1
    assert np.trace(est.covariance()) <= est.n_theta * 1000.0 * (1 + 1e-12)


@needs_numba
def test_rls_forgetting_equals_weighted_least_squares_after_a_million_steps(
    soak_data: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    y, r, u = soak_data
    lam = 0.99
    est = Estimator(EstimatorConfig("rls", 2, 2, 0, schedule=GainSchedule(lam1=lam)))
    for k in range(SOAK_N // SOAK_CHUNK):
        sl = slice(k * SOAK_CHUNK, (k + 1) * SOAK_CHUNK)
        est.run(y[sl], r[sl], u[sl], record=False)
    # F⁻¹(N) = λ^{N-1} F0⁻¹ + Σ_j λ^{N-2-j} φ(j)φ(j)ᵀ; terms older than L samples weigh < λ^L
    L = 6000  # 0.99**6000 ≈ 6e-27
    j = np.arange(SOAK_N - 1 - L, SOAK_N - 1)
    Phi = np.column_stack([-y[j], -y[j - 1], u[j], u[j - 1]])
    w = lam ** (SOAK_N - 2 - j)
    info = (Phi * w[:, None]).T @ Phi
    theta_wls = np.linalg.solve(info, (Phi * w[:, None]).T @ y[j + 1])
    assert_allclose(est.covariance(), np.linalg.inv(info), rtol=1e-8, err_msg="F vs (ΣλΦΦᵀ)⁻¹")
    assert_allclose(est.theta, theta_wls, atol=1e-9, err_msg="θ̂ vs weighted least squares")


@pytest.mark.parametrize("trace_max", [None, 50.0])
@pytest.mark.parametrize("alg", ["rls", "cloe"])
def test_trace_bounded_without_excitation(alg: str, trace_max: float | None) -> None:
    rng = np.random.default_rng(3)
    r = np.concatenate([np.sign(rng.standard_normal(500)), np.zeros(5000)])
    y, u = closed_loop_lfilter(r, 0.05 * rng.standard_normal(r.size), A_TRUE, B_TRUE, C_SIMUBF,
                               SIMUBF_RST)  # fmt: skip
    y[500:] = 0.0
    u[500:] = 0.0  # the loop is at rest: nothing excites the estimator any more
    sched = GainSchedule(lam1=0.95, trace_max=trace_max)
    est = Estimator(EstimatorConfig(alg, 2, 2, 0, schedule=sched), SIMUBF_RST)
    ceiling = 4 * 1000.0 if trace_max is None else trace_max  # default: trace F0 = n·fin
    for k in range(0, r.size, 500):
        est.run(y[k : k + 500], r[k : k + 500], u[k : k + 500], record=False)
        F = est.covariance()
        assert np.trace(F) <= ceiling * (1 + 1e-12), f"trace {np.trace(F)} above {ceiling}"
        np.linalg.cholesky(F)
    # with λ1 < 1 and Φ → 0, F/λ1 grows until the ceiling holds it
    assert_allclose(np.trace(est.covariance()), ceiling, rtol=1e-9, err_msg="wound up to ceiling")
    assert est.counters()["trace_clipped"] > 1000


# ----------------------------------------------------------------------------------------------
# 7. gain schedules
# ----------------------------------------------------------------------------------------------


def test_variable_forgetting_closed_form(simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    lam1_0, lam0 = 0.95, 0.99
    y = data.y.copy()
    y[[40, 41, 90]] = np.nan  # skipped updates do not advance λ1
    est = Estimator(
        EstimatorConfig("cloe", 2, 2, 0, schedule=GainSchedule(lam1=lam1_0, lam0=lam0)),
        setup.predictor_controller,
    )
    for t in range(300):
        est.update(y[t], data.r[t])
        k = est.counters()["updates"]
        expected = 1.0 - (1.0 - lam1_0) * lam0**k
        assert_allclose(est.lam1, expected, rtol=1e-13, err_msg=f"λ1 after {k} updates")
    assert est.counters()["updates"] == 299 - 3


def test_fixed_forgetting_and_decreasing_gain_keep_lam1(simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    for lam1 in (1.0, 0.97):
        est = Estimator(
            EstimatorConfig("cloe", 2, 2, 0, schedule=GainSchedule(lam1=lam1, lam0=1.0)),
            setup.predictor_controller,
        )
        est.run(data.y[:200], data.r[:200])
        assert est.lam1 == lam1


@pytest.mark.parametrize(("lam1", "target"), [(1.0, 2.0), (0.98, 10.0)])
def test_constant_trace(lam1: float, target: float, simubf3: tuple[Setup, LoopData]) -> None:
    """``trace F`` never drops below ``trace_target``; with λ1 = 1 it then stays exactly there
    (F only shrinks, and is rescaled), with forgetting it may rise above it again."""
    setup, data = simubf3
    est = Estimator(
        EstimatorConfig("cloe", 2, 2, 0, schedule=GainSchedule(lam1=lam1, trace_target=target)),
        setup.predictor_controller,
    )
    traces = np.zeros(data.y.size)
    for t in range(data.y.size):
        est.update(data.y[t], data.r[t])
        traces[t] = np.trace(est.covariance())
    reached = np.flatnonzero(np.isclose(traces, target, rtol=1e-9))
    assert reached.size > 0 and reached[0] > 0, "trace F0 = 4000 must first decrease to target"
    first = reached[0]
    assert np.all(traces[:first] > target), "trace went below the target before reaching it"
    assert np.all(traces[first:] >= target * (1 - 1e-9)), "trace F dropped below trace_target"
    if lam1 == 1.0:
        assert_allclose(traces[first:], target, rtol=1e-9, err_msg="trace F left trace_target")
    else:
        assert reached.size > 10 and np.max(traces[first:]) > 1.01 * target


def test_set_forgetting_validates_and_applies() -> None:
    est = Estimator(EstimatorConfig("cloe", 2, 2, 0), SIMUBF_RST)
    est.set_forgetting(lam1=0.9, lam0=0.95)
    assert est.lam1 == 0.9
    est.update(0.0, 1.0)
    est.update(0.1, 1.0)  # one update: λ1 ← 0.95·0.9 + 0.05
    assert_allclose(est.lam1, 0.95 * 0.9 + 0.05, rtol=1e-15)
    with pytest.raises(ParameterError, match="lam1"):
        est.set_forgetting(lam1=1.5)
    assert est.config.schedule.lam1 == 0.9, "a rejected setting must leave the schedule alone"


# ----------------------------------------------------------------------------------------------
# 8. X-CLOE
# ----------------------------------------------------------------------------------------------


def test_xcloe_recovers_spr_noise_polynomial_on_long_data() -> None:
    setup = build("simubf", seed=0, samples=20000, overrides={"plant": {"C": [1.0, 0.5]}})
    data = simulate(setup)
    est, _ = identify(EstimatorConfig("xcloe", 2, 2, 0, nc=1), setup.predictor_controller,
                      data.y, data.r)  # fmt: skip
    m = est.model()
    assert m.C is not None
    assert_allclose(m.C, [1.0, 0.5], atol=0.05, err_msg="X-CLOE noise polynomial C")
    assert_allclose(est.theta[:4], THETA_TRUE, atol=0.05, err_msg="X-CLOE plant parameters")


def test_xcloe_predictor_error_is_the_white_noise_with_true_parameters() -> None:
    """With Â = A, B̂ = B, Ĥ* = C*S − A*S − B*R the X-CLOE predictor is the optimal closed-loop
    predictor (001_d05c7d16d2c69aac.txt, "X-CLOE – the algorithm") and ε_CL(t) = σ e(t) exactly
    (zero initial conditions everywhere)."""
    seed = 5
    setup = build("simubf", seed=seed, overrides={"plant": {"C": [1.0, 0.5]}})
    data = simulate(setup)
    ctrl = setup.predictor_controller
    C = np.array([1.0, 0.5])
    H = -np.convolve(A_TRUE[1:], ctrl.S) - np.convolve(B_TRUE[1:], ctrl.R)
    H[: C.size - 1 + ctrl.S.size - 1] += np.convolve(C[1:], ctrl.S)
    # tiny adaptation gain: θ̂ stays at the value written below (white-box: kernel state)
    est = Estimator(EstimatorConfig("xcloe", 2, 2, 0, nc=1, fin=1e-300), ctrl)
    assert est.n_theta == 4 + H.size
    est._state.theta[:] = np.concatenate([THETA_TRUE, H])
    traj = est.run(data.y, data.r)
    # the plant's noise: column 0 of default_rng(seed).standard_normal((N, 2)) (plants.py)
    e = np.random.default_rng(seed).standard_normal((data.y.size, 2))[:, 0]
    sigma = setup.plant.sigma
    assert_allclose(data.y - traj.yhat, sigma * e, atol=1e-12, err_msg="ε_CL != σ e")
    assert_allclose(traj.eps0[1:], sigma * e[1:], atol=1e-12, err_msg="ε⁰ != σ e")


@pytest.mark.parametrize(("na", "nb", "d", "nc"), [(2, 2, 0, 2), (2, 2, 0, 1), (1, 3, 2, 2)])
def test_xcloe_noise_order_and_polynomial(na: int, nb: int, d: int, nc: int) -> None:
    rng = np.random.default_rng(na + 10 * nb + 100 * d + 1000 * nc)
    ctrl = SIMUBF_RST
    A = np.concatenate([[1.0], 0.3 * rng.standard_normal(na)])
    B = np.concatenate([np.zeros(d + 1), rng.standard_normal(nb)])
    C = np.concatenate([[1.0], 0.3 * rng.standard_normal(nc)])
    # H* = C*S − A*S − B*R with A = 1 + q⁻¹A*, B = q⁻¹B*, C = 1 + q⁻¹C*
    # (001_d05c7d16d2c69aac.txt, "Identification in Closed Loop of ARMAX Models")
    parts = [np.convolve(C[1:], ctrl.S), -np.convolve(A[1:], ctrl.S), -np.convolve(B[1:], ctrl.R)]
    H = np.zeros(max(p.size for p in parts))
    for p in parts:
        H[: p.size] += p
    assert xcloe_noise_order(na, nb, d, nc, ctrl) == H.size, "nH = number of coefficients of H*"
    assert_allclose(xcloe_noise_polynomial(A, B, H, ctrl, nc), C, atol=1e-12, err_msg="C from H*")
    est = Estimator(EstimatorConfig("xcloe", na, nb, d, nc=nc), ctrl)
    assert est.n_theta == na + nb + H.size
    assert est.parameter_names()[-1] == f"h{H.size}"


# ----------------------------------------------------------------------------------------------
# 9. bad input
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alg", ["rls", "cloe", "afcloe", "xcloe"])
def test_nonfinite_y_skips_update_and_is_counted(alg: str, simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    y = data.y.copy()
    bad = [120, 121, 400]
    y[120], y[121], y[400] = np.nan, np.inf, -np.inf
    est = Estimator(EstimatorConfig(alg, 2, 2, 0), ctrl)
    traj = est.run(y, data.r, data.u)
    for t in bad:
        assert_array_equal(traj.theta[t], traj.theta[t - 1], err_msg=f"θ̂ changed at bad y({t})")
        assert np.isnan(traj.eps0[t])
    # RLS: a bad y(t) also sits in the regressors φ(t), φ(t+1) (na = 2) used at t+1, t+2:
    # samples 120–123 and 400–402 are skipped
    n_skip = 7 if alg == "rls" else len(bad)
    assert est.counters()["skipped_nonfinite_y"] == n_skip
    assert est.counters()["updates"] == data.y.size - 1 - n_skip
    assert np.all(np.isfinite(traj.theta))
    cfg = est.config
    ref_theta, _ = reference_closed_loop(
        alg, y, data.r, data.u, 2, 2, 0, ctrl, filter_after=cfg.filter_after_eff,
        lam1=cfg.schedule.lam1, lam0=cfg.schedule.lam0,
    )  # fmt: skip
    assert_allclose(traj.theta, ref_theta, atol=1e-8, rtol=0, err_msg=f"{alg}: skipping rule")


def test_nonfinite_r_is_held_and_counted(simubf3: tuple[Setup, LoopData]) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    r_bad = data.r.copy()
    r_bad[[200, 201, 600]] = [np.nan, np.inf, np.nan]
    r_held = data.r.copy()
    r_held[[200, 201, 600]] = [r_held[199], r_held[199], r_held[599]]
    for alg in ("cloe", "xcloe"):
        est = Estimator(EstimatorConfig(alg, 2, 2, 0), ctrl)
        a = est.run(data.y, r_bad)
        b = Estimator(EstimatorConfig(alg, 2, 2, 0), ctrl).run(data.y, r_held)
        assert_array_equal(a.theta, b.theta, err_msg=f"{alg}: r not held at its previous value")
        assert est.counters()["held_nonfinite_r"] == 3


@pytest.mark.parametrize(("where", "d"), [("y", 0), ("u", 0), ("u", 1), ("y", 2)])
def test_rls_skips_exactly_the_samples_whose_regressor_is_not_finite(where: str, d: int) -> None:
    na, nb, N, t0 = 2, 3, 300, 100
    rng = np.random.default_rng(8)
    u = rng.standard_normal(N)
    y = lfilter(np.concatenate([np.zeros(d + 1), [1.0, 0.5, -0.2]]), A_TRUE, u)
    y += 0.01 * rng.standard_normal(N)
    (y if where == "y" else u)[t0] = np.nan
    est = Estimator(EstimatorConfig("rls", na, nb, d))
    traj = est.run(y, np.zeros(N), u)
    # the update at sample t uses y(t) and φ(t-1) = [-y(t-1), -y(t-2), u(t-1-d) … u(t-d-nb)]
    if where == "y":
        expected = [t0] + [t0 + 1 + i for i in range(na)]
    else:
        expected = [t0 + d + 1 + i for i in range(nb)]
    skipped = np.flatnonzero(np.isnan(traj.eps0[1:])) + 1
    assert_array_equal(skipped, expected, err_msg=f"NaN {where}({t0}), d={d}: skipped samples")
    for t in expected:
        assert_array_equal(traj.theta[t], traj.theta[t - 1])
    assert est.counters()["skipped_nonfinite_y"] == len(expected)
    assert np.all(np.isfinite(est.theta))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"lam1": 0.0}, "lam1"),
        ({"lam1": -0.5}, "lam1"),
        ({"lam1": 1.0001}, "lam1"),
        ({"lam1": float("nan")}, "lam1"),
        ({"lam1": True}, "lam1"),
        ({"lam1": "0.99"}, "lam1"),
        ({"lam0": 0.0}, "lam0"),
        ({"lam0": 1.5}, "lam0"),
        ({"lam0": float("inf")}, "lam0"),
        ({"lam2": 2.0}, "lam2"),
        ({"lam2": 0.0}, "lam2"),
        ({"trace_target": -1.0}, "trace_target"),
        ({"trace_max": 0.0}, "trace_max"),
        ({"trace_target": 10.0, "trace_max": 5.0}, "trace_target"),
    ],
)
def test_invalid_gain_schedule_raises_parameter_error(kwargs: dict[str, Any], name: str) -> None:
    with pytest.raises(ParameterError, match=name):
        GainSchedule(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"algorithm": "els"}, "algorithm"),
        ({"na": -1}, "na"),
        ({"na": True}, "na"),
        ({"na": 2.0}, "na"),
        ({"nb": 0}, "nb"),
        ({"nb": -2}, "nb"),
        ({"d": -1}, "d"),
        ({"nc": -1}, "nc"),
        ({"fin": 0.0}, "fin"),
        ({"fin": -10.0}, "fin"),
        ({"fin": float("nan")}, "fin"),
        ({"fin": True}, "fin"),
        ({"filter_after": -1}, "filter_after"),
        ({"divergence_limit": 0.0}, "divergence_limit"),
    ],
)
def test_invalid_config_raises_parameter_error(kwargs: dict[str, Any], name: str) -> None:
    base: dict[str, Any] = {"algorithm": "cloe", "na": 2, "nb": 2, "d": 0}
    base.update(kwargs)
    with pytest.raises(ParameterError, match=rf"\b{name}\b"):
        EstimatorConfig(**base)


def test_model_errors() -> None:
    with pytest.raises(ModelError, match="controller"):
        Estimator(EstimatorConfig("cloe", 2, 2, 0))
    Estimator(EstimatorConfig("rls", 2, 2, 0))  # RLS needs no controller
    # B̂ = -(q⁻¹ + 0.5q⁻²): positive feedback; P = A S + B R has a root outside the unit circle
    A_f, B_f = (1.0, -1.5, 0.7), (0.0, -1.0, -0.5)
    P = np.convolve(A_f, SIMUBF_RST.S)
    P[:5] += np.convolve(B_f, SIMUBF_RST.R)
    assert np.max(np.abs(np.roots(P))) > 1.0
    with pytest.raises(ModelError, match="unstable"):
        Estimator(EstimatorConfig("fcloe", 2, 2, 0, filter_model=(A_f, B_f)), SIMUBF_RST)
    with pytest.raises(ModelError, match="monic"):
        Estimator(
            EstimatorConfig("fcloe", 2, 2, 0, filter_model=((2.0, -1.5, 0.7), (0.0, 1.0, 0.5))),
            SIMUBF_RST,
        )


def test_run_rejects_bad_shapes() -> None:
    est = Estimator(EstimatorConfig("rls", 2, 2, 0))
    with pytest.raises(DataError, match="equal length"):
        est.run(np.zeros(10), np.zeros(9), np.zeros(10))
    with pytest.raises(DataError, match="rls needs"):
        est.run(np.zeros(10), np.zeros(10))
    with pytest.raises(DataError, match="u must have"):
        est.run(np.zeros(10), np.zeros(10), np.zeros(11))


# ----------------------------------------------------------------------------------------------
# 10. divergence stop (contract: EstimatorConfig.divergence_limit, Trajectory.consumed,
#     Estimator.diverged; the diverging sample is consumed, then nothing until reset())
# ----------------------------------------------------------------------------------------------


def _first_over(theta: np.ndarray, limit: float) -> int:
    """Index of the first row of an unlimited run with an entry not finite or above limit."""
    over = ~(np.abs(theta) <= limit).all(axis=1)
    assert over.any(), "the reference run never exceeds the limit: no divergence to test"
    return int(np.flatnonzero(over)[0])


@pytest.mark.parametrize("alg", ALGS)
def test_divergence_stops_block_and_per_sample_runs_at_the_same_sample(
    alg: str, simubf3: tuple[Setup, LoopData]
) -> None:
    setup, data = simubf3
    ctrl = setup.predictor_controller
    N = 600
    y, r, u = data.y[:N], data.r[:N], data.u[:N]
    limit = 1.3  # |a1| of SIMUBF is 1.5: every algorithm crosses it within the first samples
    free = Estimator(EstimatorConfig(alg, 2, 2, 0, divergence_limit=1e300), ctrl).run(y, r, u)
    k = _first_over(free.theta, limit)
    assert 0 < k < N - 10
    cfg = EstimatorConfig(alg, 2, 2, 0, divergence_limit=limit)

    block = Estimator(cfg, ctrl)
    traj = block.run(y, r, u)
    assert traj.consumed == k + 1, "the diverging sample is consumed, then the run stops"
    assert block.diverged and block.samples == k + 1
    assert_array_equal(traj.theta[: k + 1], free.theta[: k + 1], err_msg="θ̂ up to divergence")
    assert_array_equal(traj.yhat[: k + 1], free.yhat[: k + 1])
    assert np.isnan(traj.theta[k + 1 :]).all() and np.isnan(traj.yhat[k + 1 :]).all()
    assert np.isnan(traj.eps0[k + 1 :]).all()

    # the same state as an unlimited estimator given exactly k + 1 samples
    ref = Estimator(EstimatorConfig(alg, 2, 2, 0, divergence_limit=1e300), ctrl)
    ref.run(y[: k + 1], r[: k + 1], u[: k + 1])
    assert_array_equal(block.theta, ref.theta)
    assert_array_equal(block.covariance(), ref.covariance())
    assert block.counters() == ref.counters()

    step = Estimator(cfg, ctrl)
    yhats = np.array([step.update(y[t], r[t], u[t]) for t in range(N)])
    assert step.diverged and step.samples == k + 1
    assert_array_equal(yhats[: k + 1], traj.yhat[: k + 1])
    assert np.isnan(yhats[k + 1 :]).all(), "update() on a diverged estimator returns NaN"
    assert math.isnan(step.last_eps0)
    assert_array_equal(step.theta, block.theta)
    assert_array_equal(step.covariance(), block.covariance())
    assert step.counters() == block.counters()

    chunked = Estimator(cfg, ctrl)
    a = chunked.run(y[: k // 2], r[: k // 2], u[: k // 2])
    b = chunked.run(y[k // 2 :], r[k // 2 :], u[k // 2 :])
    c = chunked.run(y, r, u)
    assert (a.consumed, b.consumed, c.consumed) == (k // 2, k + 1 - k // 2, 0)
    assert np.isnan(c.yhat).all() and np.isnan(c.theta).all(), "a diverged run consumes nothing"
    assert_array_equal(chunked.theta, block.theta)
    assert chunked.counters() == block.counters()

    block.reset()
    assert not block.diverged and block.samples == 0
    again = block.run(y, r, u)
    assert again.consumed == k + 1
    assert_array_equal(again.theta[: k + 1], traj.theta[: k + 1], err_msg="reset() restarts")


def test_divergence_at_the_default_limit_and_a_normal_run_unaffected(
    simubf3: tuple[Setup, LoopData],
) -> None:
    """RLS on data with a gain of 1e10 passes |θ̂| > 1e8 (the default limit); the SIMUBF runs
    of every algorithm never diverge and are unchanged by the check."""
    assert EstimatorConfig("rls", 1, 1).divergence_limit == 1e8
    rng = np.random.default_rng(4)
    u = rng.standard_normal(400)
    y = lfilter([0.0, 1e10], [1.0, -0.5], u)
    r = np.zeros(400)
    free = Estimator(EstimatorConfig("rls", 1, 1, 0, divergence_limit=1e300)).run(y, r, u)
    k = _first_over(free.theta, 1e8)
    est = Estimator(EstimatorConfig("rls", 1, 1, 0))
    traj = est.run(y, r, u)
    assert est.diverged and traj.consumed == k + 1 < 400
    assert_array_equal(est.theta, free.theta[k])

    setup, data = simubf3
    for alg in ALGS:
        cfg = EstimatorConfig(alg, 2, 2, 0)
        a = Estimator(cfg, setup.predictor_controller)
        ta = a.run(data.y, data.r, data.u)
        tb = Estimator(cfg.with_(divergence_limit=1e300), setup.predictor_controller).run(
            data.y, data.r, data.u
        )
        assert ta.consumed == data.y.size and not a.diverged, alg
        assert_array_equal(ta.theta, tb.theta, err_msg=f"{alg}: the check changed a normal run")
        assert_array_equal(ta.eps0, tb.eps0)


@pytest.mark.parametrize("limit", [0.0, -1.0, float("nan"), float("inf"), True, "1e8"])
def test_invalid_divergence_limit_raises_parameter_error(limit: Any) -> None:
    with pytest.raises(ParameterError, match="divergence_limit"):
        EstimatorConfig("cloe", 2, 2, 0, divergence_limit=limit)


# ----------------------------------------------------------------------------------------------
# 11. the core does not import ROS, nor numba before the compiled kernel is asked for
# ----------------------------------------------------------------------------------------------


def test_core_does_not_import_rclpy() -> None:
    code = (
        "import sys; import clid_ros.core.estimators, clid_ros.core.validation, "
        "clid_ros.core.scenarios, clid_ros.core.closedloop; "
        "assert 'rclpy' not in sys.modules, sorted(m for m in sys.modules if 'rclpy' in m)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_numba_is_imported_only_when_the_compiled_kernel_is_requested() -> None:
    code = (
        "import sys; import clid_ros.core.scenarios, clid_ros.core.estimators, "
        "clid_ros.core.identification, clid_ros.core.validation, clid_ros.core.closedloop; "
        "from clid_ros.core import accel; accel.get_kernel(pure=True); "
        "assert 'numba' not in sys.modules, sorted(m for m in sys.modules if 'numba' in m); "
        "print(accel.get_kernel().backend, 'numba' in sys.modules)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    backend, loaded = proc.stdout.split()
    assert loaded == ("True" if backend == "numba" else "False"), proc.stdout


@needs_numba
def test_compiled_kernel_is_loaded_from_numbas_cache() -> None:
    """cache=True works: a second process compiles nothing (bind, run_block, run_one)."""
    code = (
        "import numpy as np\n"
        "from clid_ros.core import accel\n"
        "from clid_ros.core.estimators import Estimator, EstimatorConfig\n"
        "from clid_ros.core.poly import RST\n"
        "e = Estimator(EstimatorConfig('afcloe', 2, 2, 0), RST.of([0.5], [1.0, -0.5], [0.5]))\n"
        "e.run(np.ones(20), np.ones(20)); e.update(1.0, 1.0)\n"
        "k = accel.get_kernel()\n"
        "print(sum(sum(f.stats.cache_misses.values()) for f in (k.bind, k.run_block, k.run_one)))\n"
    )
    misses = []
    for _ in range(2):  # the first may compile and save (a cold cache), the second must load
        proc = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=600
        )
        assert proc.returncode == 0, proc.stderr
        misses.append(int(proc.stdout.split()[-1]))
    assert misses[1] == 0, f"cache misses per process: {misses}"


def test_math_nan_default_for_u_is_accepted_by_update() -> None:
    """``update(y, r)`` without ``u`` (CLOE family) must not disturb the estimate."""
    est_a = Estimator(EstimatorConfig("cloe", 2, 2, 0), SIMUBF_RST)
    est_b = Estimator(EstimatorConfig("cloe", 2, 2, 0), SIMUBF_RST)
    rng = np.random.default_rng(0)
    for _ in range(50):
        y, r = float(rng.standard_normal()), float(np.sign(rng.standard_normal()))
        est_a.update(y, r)
        est_b.update(y, r, 123.0)
    assert_array_equal(est_a.theta, est_b.theta)
    assert not math.isnan(float(est_a.theta[0]))
