"""Direct prediction-error models (issue 15, part 1): ARX, ARMAX, OE, BJ in clid_ros.core.pem.

Reference values are independent computations: numpy's least squares on regressors built here
sample by sample, central finite differences of the cost, the exact plant of noise-free data
(open and closed loop), and on noisy data the asymptotic covariance ``σ² (Ψ₀ᵀΨ₀)⁻¹`` evaluated
at the true parameters (Ljung, System Identification, §9.2) as the tolerance scale.
"""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.core import pem
from clid_ros.core.closedloop import simulate
from clid_ros.core.errors import DataError, ParameterError
from clid_ros.core.poly import is_schur_stable
from clid_ros.core.scenarios import build

A0 = np.array([1.0, -1.5, 0.7])
B0 = np.array([0.0, 0.0, 1.0, 0.5])  # d = 1
C0 = np.array([1.0, -0.5, 0.2])
D0 = np.array([1.0, -0.8])


def prbs_like(n: int, seed: int) -> np.ndarray:
    """±1 random binary input (persistently exciting of any order)."""
    return np.sign(np.random.default_rng(seed).standard_normal(n))


def stable_poly(rng: np.random.Generator, n: int, radius: float = 0.8) -> np.ndarray:
    """Monic real polynomial of degree ``n`` with random real roots inside ``radius``."""
    return np.real(np.poly(rng.uniform(-radius, radius, n))) if n else np.ones(1)


def fit(method: str, y: np.ndarray, u: np.ndarray, **kw: Any) -> pem.PemModel:
    """Each method at the orders of the test systems (na = nf = 2, nb = 2, d = 1)."""
    if method == "arx":
        return pem.arx(y, u, 2, 2, 1, **kw)
    if method == "armax":
        return pem.armax(y, u, 2, 2, 2, 1, **kw)
    if method == "oe":
        return pem.oe(y, u, 2, 2, 1, **kw)
    return pem.bj(y, u, 2, 2, 1, 2, 1, **kw)


# --- ARX ------------------------------------------------------------------------------------


def test_arx_equals_numpy_lstsq_on_the_same_regressors() -> None:
    rng = np.random.default_rng(7)
    n, na, nb, d = 400, 3, 2, 2
    u = rng.standard_normal(n) * 3.0
    y = lfilter([0, 0, 0, 0.4, -0.2], [1, -0.9, 0.2], u) + rng.standard_normal(n)
    t0 = max(na, nb + d)
    rows = [[-y[t - i] for i in range(1, na + 1)] + [u[t - d - j] for j in range(1, nb + 1)]
            for t in range(t0, n)]  # fmt: skip
    ref, *_ = np.linalg.lstsq(np.array(rows), y[t0:], rcond=None)
    m = pem.arx(y, u, na, nb, d)
    assert_allclose(m.theta, ref, rtol=1e-10, atol=1e-12)
    assert_allclose(m.A, np.concatenate([[1.0], ref[:na]]), rtol=1e-10, atol=1e-12)
    assert_allclose(m.B, np.concatenate([np.zeros(d + 1), ref[na:]]), rtol=1e-10, atol=1e-12)
    res = y[t0:] - np.array(rows) @ ref
    assert_allclose(m.cost, np.mean(res**2), rtol=1e-10)
    assert_allclose(pem.prediction_errors(m, y, u)[t0:], res, atol=1e-10)
    assert (m.nc, m.nd) == (0, na) and m.C.tolist() == [1.0] and np.array_equal(m.D, m.A)


# --- analytic gradients ---------------------------------------------------------------------


def random_case(method: str, seed: int) -> tuple[pem.Structure, np.ndarray, np.ndarray, Any]:
    rng = np.random.default_rng(seed)
    n = 300
    u = rng.standard_normal(n)
    y = lfilter([0, 0, 1.0, 0.3], [1, -0.6, 0.1], u) + 0.5 * rng.standard_normal(n)
    nb, nc, nd, na, d = 2, 2, 2, 2, 1
    if method == "armax":
        s = pem.Structure("armax", na, nb, nc, 0, d)
        A = np.concatenate([[1.0], rng.uniform(-1, 1, na)])  # ARMAX's A need not be stable
        D = A
    elif method == "oe":
        s = pem.Structure("oe", na, nb, 0, 0, d)
        A = stable_poly(rng, na)
        D = np.ones(1)
    else:
        s = pem.Structure("bj", na, nb, nc, nd, d)
        A, D = stable_poly(rng, na), stable_poly(rng, nd)
    C = stable_poly(rng, s.nc)
    B = np.concatenate([np.zeros(d + 1), rng.uniform(-1, 1, nb)])
    return s, s.join(A, B, C, D), y, u


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("method", ["armax", "oe", "bj"])
def test_analytic_gradient_equals_central_differences(method: str, seed: int) -> None:
    s, theta, y, u = random_case(method, seed)
    _, grad = pem.cost_gradient(s, theta, y, u)
    fd = np.empty_like(theta)
    for i in range(theta.size):
        h = 1e-6 * max(1.0, abs(theta[i]))
        tp, tm = theta.copy(), theta.copy()
        tp[i] += h
        tm[i] -= h
        fd[i] = (pem.cost_gradient(s, tp, y, u)[0] - pem.cost_gradient(s, tm, y, u)[0]) / (2 * h)
    # central differences: truncation O(h²), rounding O(1e-16 V / h) ≈ 1e-10 V, both << 1e-6
    assert np.linalg.norm(grad - fd) <= 1e-6 * np.linalg.norm(grad), (grad, fd)
    _, J = pem.residual_jacobian(s, theta, y, u)  # and the solver's Jacobian, column by column
    for i in range(theta.size):
        h = 1e-6 * max(1.0, abs(theta[i]))
        step = np.zeros_like(theta)
        step[i] = h
        col = (pem.residual_jacobian(s, theta + step, y, u)[0]
               - pem.residual_jacobian(s, theta - step, y, u)[0]) / (2 * h)  # fmt: skip
        assert np.linalg.norm(J[:, i] - col) <= 1e-6 * np.linalg.norm(col), (method, i)


@pytest.mark.parametrize("seed", [1, 2])
def test_armax_curvature_equals_central_differences_of_the_gradient(seed: int) -> None:
    # the Hessian of ½ Σ ε² is JᵀJ + K: K against central differences of Jᵀε, at a random θ
    # and at orders with a delay and nb != nc (every block of K: a-c, b-c, c-c)
    _, theta, y, u = random_case("armax", seed)
    for s, th in [(pem.Structure("armax", 2, 2, 2, 0, 1), theta),
                  (pem.Structure("armax", 1, 3, 2, 0, 2), np.array([-0.5, 1.0, 0.4, -0.2,
                                                                     0.3, 0.1]))]:  # fmt: skip
        eps, w = pem._predict(s, th, y, u)
        J, K = pem._jacobian(s, th, y, u, eps, w, curvature=True)
        assert K is not None
        H = np.empty((th.size, th.size))
        for i in range(th.size):
            h = 1e-6 * max(1.0, abs(th[i]))
            step = np.zeros_like(th)
            step[i] = h
            ep, Jp = pem.residual_jacobian(s, th + step, y, u)
            em, Jm = pem.residual_jacobian(s, th - step, y, u)
            H[:, i] = (Jp.T @ ep - Jm.T @ em) / (2 * h)
        assert_allclose(K, K.T, rtol=0, atol=0)
        assert np.linalg.norm(J.T @ J + K - H) <= 1e-6 * np.linalg.norm(H)


@pytest.mark.parametrize("newton", [False, True])
def test_damped_steps_from_one_factorisation_equal_the_direct_solves(newton: bool) -> None:
    # δ(λ) from one QR of [J ε] (and one small SVD or eigendecomposition) against numpy's solve
    # of (JᵀJ [+ K] + λ diag(‖J_i‖²)) δ = −Jᵀε for every λ the solver may try
    s, theta, y, u = random_case("armax", 4)
    eps, w = pem._predict(s, theta, y, u)
    J, K = pem._jacobian(s, theta, y, u, eps, w, curvature=True)
    assert K is not None
    if newton:  # a positive definite K (the random θ's own may be indefinite)
        K = 0.1 * np.diag(np.sum(J * J, axis=0))
    steps = pem.DampedSteps.of(J, eps, K if newton else None)
    assert steps is not None and steps.newton == newton
    H = J.T @ J + (K if newton else 0.0)
    D2 = np.diag(np.sum(J * J, axis=0))
    gn = steps.gauss_newton()  # the solver's fallback when a Newton candidate is rejected
    assert gn is not None and not gn.newton
    for lam in [0.0, 1e-12, 1e-6, 1e-3, 1.0, 1e3, 1e12]:
        direct = np.linalg.solve(H + lam * D2, -(J.T @ eps))
        assert_allclose(steps(lam), direct, rtol=1e-10, atol=1e-10 * np.abs(direct).max())
        direct = np.linalg.solve(J.T @ J + lam * D2, -(J.T @ eps))
        assert_allclose(gn(lam), direct, rtol=1e-10, atol=1e-10 * np.abs(direct).max())


@pytest.mark.parametrize("curvature", [False, True])
@pytest.mark.parametrize("exact", [False, True])
def test_minimise_on_linear_least_squares_is_numpys_lstsq(curvature: bool, exact: bool) -> None:
    # the one Levenberg–Marquardt driver on ε = M θ − b (J = M; with curvature its K = 0: Newton's
    # steps, the same minimum), columns scaled 0.1 … 30. Consistent b = M θ₀: numpy's lstsq θ to
    # 1e-12 (the zero-cost rule). Noisy b: the cost is lstsq's to COST_TOL, i.e. the excess
    # V(θ) − V(θ*) = ‖M (θ − θ*)‖² within COST_TOL · V(θ*) (the stopping rule's accuracy)
    rng = np.random.default_rng(11)
    M = rng.standard_normal((60, 5)) * np.array([1.0, 10.0, 0.1, 3.0, 30.0])
    b = M @ rng.standard_normal(5) if exact else rng.standard_normal(60)
    K = np.zeros((5, 5)) if curvature else None

    def residuals(theta: np.ndarray) -> tuple[np.ndarray, None]:
        return M @ theta - b, None

    def jacobian(theta: np.ndarray, eps: np.ndarray, aux: None, curv: bool) -> tuple[Any, Any]:
        return M, K if curv else None

    sol = pem.minimise(residuals, jacobian, np.zeros(5), stabilised=lambda th: th,
                       scale=float(b @ b))  # fmt: skip
    ref = np.linalg.lstsq(M, b, rcond=None)[0]
    assert sol.converged and 0 < sol.iterations < 20
    assert_allclose(sol.eps, M @ sol.theta - b, rtol=0, atol=0)
    assert sol.jac is M
    if exact:
        assert_allclose(sol.theta, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))
    else:
        excess = M @ (sol.theta - ref)
        assert excess @ excess <= pem.COST_TOL * float((M @ ref - b) @ (M @ ref - b))


def test_minimise_reaches_the_zero_residual_of_rosenbrocks_function() -> None:
    # ε = [10 (θ2 − θ1²), 1 − θ1] from the classic (−1.2, 1): the minimum (1, 1), the cost below
    # 1e-28 · scale (the zero-cost rule), converged
    def residuals(th: np.ndarray) -> tuple[np.ndarray, None]:
        return np.array([10.0 * (th[1] - th[0] ** 2), 1.0 - th[0]]), None

    def jacobian(th: np.ndarray, eps: np.ndarray, aux: None, curv: bool) -> tuple[Any, None]:
        return np.array([[-20.0 * th[0], 10.0], [-1.0, 0.0]]), None

    sol = pem.minimise(residuals, jacobian, [-1.2, 1.0], stabilised=lambda th: th, scale=1.0)
    assert sol.converged
    assert_allclose(sol.theta, [1.0, 1.0], rtol=0, atol=1e-12)


# --- exact recovery from noise-free data ----------------------------------------------------


def truth_theta(method: str) -> np.ndarray:
    s = {"armax": pem.Structure("armax", 2, 2, 2, 0, 1), "oe": pem.Structure("oe", 2, 2, 0, 0, 1),
         "bj": pem.Structure("bj", 2, 2, 2, 1, 1)}[method]  # fmt: skip
    return s.join(A0, B0, C0, D0)


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj"])
def test_noise_free_open_loop_plant_is_recovered_exactly(method: str) -> None:
    u = prbs_like(600, 11)
    y = lfilter(B0, A0, u)
    m = fit(method, y, u)
    assert_allclose(m.A, A0, atol=1e-8, err_msg=method)
    assert_allclose(m.B, B0, atol=1e-8, err_msg=method)
    assert m.converged and m.cost < 1e-20
    if method != "arx":  # the solver itself, from a start far from the plant
        start = truth_theta(method) + np.random.default_rng(5).uniform(-0.1, 0.1, m.theta.size)
        m2 = fit(method, y, u, initial=start)
        assert_allclose(m2.A, A0, atol=1e-8, err_msg=method)
        assert_allclose(m2.B, B0, atol=1e-8, err_msg=method)
        assert m2.converged and m2.iterations > 0


@pytest.fixture(scope="module")
def noise_free_loop() -> tuple[Any, Any]:
    """SIMUBF (A = 1 − 1.5q⁻¹ + 0.7q⁻², B = q⁻¹ + 0.5q⁻², RST, PRBS reference), noise off."""
    setup = build("simubf", overrides={"plant": {"cl_error_variance": 0.0}})
    return setup, simulate(setup)


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj"])
def test_noise_free_closed_loop_plant_is_recovered_exactly(
    method: str, noise_free_loop: tuple[Any, Any]
) -> None:
    setup, data = noise_free_loop
    A, B = setup.truth.A, setup.truth.B
    assert np.std(data.r) > 0.5  # a PRBS reference: the loop is persistently excited
    kw = {"arx": (2, 2, 0), "armax": (2, 2, 2, 0), "oe": (2, 2, 0), "bj": (2, 1, 1, 2, 0)}
    fn = getattr(pem, method)
    m = fn(data.y, data.u, *kw[method])
    assert_allclose(m.A, A, atol=1e-8, err_msg=method)
    assert_allclose(m.B, B, atol=1e-8, err_msg=method)
    if method != "arx":  # Levenberg–Marquardt from a perturbed plant
        start = m.theta + np.random.default_rng(3).uniform(-0.05, 0.05, m.theta.size)
        m2 = fn(data.y, data.u, *kw[method], initial=start)
        assert_allclose(m2.A, A, atol=1e-8, err_msg=method)
        assert_allclose(m2.B, B, atol=1e-8, err_msg=method)


# --- noisy data: within the asymptotic spread -----------------------------------------------

N_NOISY = 5000
SIGMA = 0.5


@pytest.mark.parametrize("method", ["armax", "oe", "bj"])
def test_noisy_estimate_is_within_the_asymptotic_spread(method: str) -> None:
    """θ̂ − θ₀ is asymptotically N(0, P₀), P₀ = σ² (Ψ₀ᵀΨ₀)⁻¹ at the true θ₀ (Ljung §9.2): every
    parameter within 4.5 √P₀ᵢᵢ (a false alarm with probability < 1e-4 for 7 parameters); the
    reported covariance within ±30 % of P₀ (its estimate converges at rate 1/√N, the θ̂ it is
    evaluated at is within 4.5σ); the cost within 4.5 √(2/N) of σ² (the spread of a mean of N
    squared Gaussians) plus n_θ/N. Measured over 200 seeds: standardised errors of std
    0.93–1.08 (max |z| 3.98), covariance within 15 %, cost within 0.06."""
    rng = np.random.default_rng({"armax": 21, "oe": 22, "bj": 23}[method])
    u = prbs_like(N_NOISY, 31)
    e = SIGMA * rng.standard_normal(N_NOISY)
    noise = {"armax": lfilter(C0, A0, e), "oe": e, "bj": lfilter(C0, D0, e)}[method]
    y = lfilter(B0, A0, u) + noise
    m = fit(method, y, u)
    theta0 = truth_theta(method)
    _, J0 = pem.residual_jacobian(m.structure, theta0, y, u)
    P0 = SIGMA**2 * np.linalg.inv(J0.T @ J0)
    sd0 = np.sqrt(np.diag(P0))
    assert np.all(np.abs(m.theta - theta0) <= 4.5 * sd0), (m.theta - theta0) / sd0
    assert_allclose(np.sqrt(np.diag(m.covariance)), sd0, rtol=0.3)
    tol = 4.5 * np.sqrt(2.0 / N_NOISY) + m.theta.size / N_NOISY
    assert abs(m.cost / SIGMA**2 - 1.0) <= tol
    assert m.converged
    assert_allclose(np.mean(pem.prediction_errors(m, y, u) ** 2), m.cost, rtol=1e-10)


def test_direct_armax_is_consistent_in_closed_loop_where_arx_is_biased() -> None:
    """Seed 000's claim on SIMUBF (ARMAX plant, C = 1 + 1.6q⁻¹ + 0.9q⁻², RST loop, N = 4096):
    direct ARMAX within 4.5 √P₀ᵢᵢ of the truth (40 seeds measured: standardised errors of std
    0.94–1.17, max 3.2), ARX on the same closed-loop data off by more than 10 of its own
    standard deviations (measured: 11–21) — the noise model must be right."""
    setup = build("simubf", seed=0, samples=4096)
    data = simulate(setup)
    m = pem.armax(data.y, data.u, 2, 2, 2, 0)
    truth = setup.truth
    theta0 = m.structure.join(truth.A, truth.B, truth.C, truth.A)
    _, J0 = pem.residual_jacobian(m.structure, theta0, data.y, data.u)
    sd0 = np.sqrt(np.diag(setup.plant.sigma**2 * np.linalg.inv(J0.T @ J0)))
    assert np.all(np.abs(m.theta - theta0) <= 4.5 * sd0), (m.theta - theta0) / sd0
    a = pem.arx(data.y, data.u, 2, 2, 0)
    z_arx = np.abs(a.theta - theta0[:4]) / np.sqrt(np.diag(a.covariance))
    assert np.max(z_arx) > 10.0, z_arx


# --- prefilter, stability, JSON -------------------------------------------------------------

L_NUM, L_DEN = [0.2, 0.2], [1.0, -0.6]


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj"])
def test_prefilter_is_the_fit_of_the_filtered_data(method: str) -> None:
    rng = np.random.default_rng(41)
    u = prbs_like(800, 42)
    y = lfilter(B0, A0, u) + lfilter(C0, D0, 0.3 * rng.standard_normal(u.size))
    m = fit(method, y, u, prefilter=(L_NUM, L_DEN))
    ref = fit(method, lfilter(L_NUM, L_DEN, y), lfilter(L_NUM, L_DEN, u))
    assert_allclose(m.theta, ref.theta, rtol=1e-9, atol=1e-12)
    exact = fit(method, lfilter(B0, A0, u), u, prefilter=(L_NUM, L_DEN))  # L leaves the plant
    assert_allclose(exact.B, B0, atol=1e-8)
    assert_allclose(exact.A, A0, atol=1e-8)


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj"])
def test_fit_is_equivariant_to_the_data_scale(method: str) -> None:
    """``y → ky``, ``u → mu`` scales ``B`` by ``k/m``, the cost by ``k²`` and leaves A, C, D."""
    rng = np.random.default_rng(81)
    u = prbs_like(600, 82)
    y = lfilter(B0, A0, u) + lfilter(C0, D0, 0.3 * rng.standard_normal(u.size))
    ref = fit(method, y, u)
    k, m_ = 3.0e7, 1.0e-5
    m = fit(method, k * y, m_ * u)
    # equal optima; the iterative fits stop within their tolerances (COST_TOL, STEP_TOL)
    assert_allclose(m.B, ref.B * (k / m_), rtol=1e-6)
    for name in ("A", "C", "D"):
        assert_allclose(getattr(m, name), getattr(ref, name), rtol=1e-6, atol=1e-8)
    assert_allclose(m.cost, ref.cost * k * k, rtol=1e-9)


def test_stabilise_reflects_roots_and_keeps_the_spectrum_shape() -> None:
    p = np.array([1.0, -2.5, 1.0])  # roots 2 and 0.5
    s = pem.stabilise(p)
    assert_allclose(np.sort(np.abs(np.roots(s))), [0.5, 0.5], atol=1e-12)
    w = np.exp(1j * np.linspace(0.0, np.pi, 50))
    ratio = np.abs(np.polyval(p, w)) ** 2 / np.abs(np.polyval(s, w)) ** 2
    assert_allclose(ratio, ratio[0], rtol=1e-10)  # |p|² = 4 |s|² at every frequency
    assert_allclose(pem.stabilise([1.0, -0.5]), [1.0, -0.5])
    assert np.max(np.abs(np.roots(pem.stabilise([1.0, -1.0])))) <= pem.STABILITY_RADIUS + 1e-12


def test_unstable_start_is_reflected_and_the_fit_is_stable() -> None:
    u = prbs_like(600, 51)
    y = lfilter(B0, A0, u) + 0.1 * np.random.default_rng(52).standard_normal(u.size)
    start = pem.Structure("oe", 2, 2, 0, 0, 1).join(np.array([1.0, -2.5, 1.0]), B0, C0, D0)
    m = pem.oe(y, u, 2, 2, 1, initial=start)
    assert np.max(np.abs(np.roots(m.A))) < 1.0
    assert_allclose(m.A, A0, atol=0.05)


def test_as_dict_is_json_ready() -> None:
    u = prbs_like(300, 61)
    m = pem.bj(lfilter(B0, A0, u) + 0.1 * np.sin(np.arange(300.0)), u, 2, 1, 1, 2, 1)
    out = json.loads(json.dumps(m.as_dict()))
    keys = {"method", "A", "B", "C", "D", "na", "nb", "nc", "nd", "d", "theta", "cost",
            "iterations", "converged", "covariance"}  # fmt: skip
    assert set(out) == keys
    assert out["method"] == "bj" and out["B"][:2] == [0.0, 0.0]
    assert np.array(out["covariance"]).shape == (m.theta.size, m.theta.size)


# --- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "exc", "word"),
    [
        (lambda y, u: pem.arx(y * np.nan, u, 2, 2, 0), DataError, "y"),
        (lambda y, u: pem.oe(y, np.vstack([u, u]), 2, 2, 0), DataError, "u"),
        (lambda y, u: pem.armax(y[:-1], u, 2, 2, 1, 0), DataError, "equal length"),
        (lambda y, u: pem.arx(y, u, 2, 0, 0), ParameterError, "nb"),
        (lambda y, u: pem.bj(y, u, 2, -1, 1, 2, 0), ParameterError, "nc"),
        (lambda y, u: pem.oe(y, u, 2, 2.5, 0), ParameterError, "nf"),
        (lambda y, u: pem.armax(y, u, 2, 2, 1, True), ParameterError, "d"),
        (lambda y, u: pem.bj(y[:10], u[:10], 2, 2, 2, 2, 0), DataError, "too few samples"),
        (lambda y, u: pem.arx(y, 0 * u, 2, 2, 0), DataError, "rank-deficient"),
        (lambda y, u: pem.oe(y, u, 2, 2, 0, prefilter=([1], [1, -2])), ParameterError, "stable"),
        (lambda y, u: pem.oe(y, u, 2, 2, 0, initial=[1, 2]), ParameterError, "initial"),
        (lambda y, u: pem.arx(["a"] * 50, u[:50], 1, 1, 0), DataError, "y"),
        (lambda y, u: pem.armax(y, u, 2, 2, 1, 0, max_iterations=-1), ParameterError, "max_it"),
        (lambda y, u: pem.arx(y, u, 1, 1, 0, prefilter=[1.0]), ParameterError, "prefilter"),
        (lambda y, u: pem.arx(y, u, 1, 1, 0, prefilter=([], [1])), ParameterError, "prefilter"),
    ],
)
def test_bad_input_is_refused_in_one_line(call: Any, exc: type, word: str) -> None:
    u = prbs_like(200, 71)
    y = lfilter(B0, A0, u)
    with pytest.raises(exc) as info:
        call(y, u)
    assert word in str(info.value) and "\n" not in str(info.value)


values = st.floats(allow_nan=True, allow_infinity=True, width=64)
PREFILTERS = [None, ([1.0], [1.0, -0.5]), ([1.0], [1.0, -1.5]), ([0.0], [1.0]),
              ([1.0], [0.0, 1.0]), "x"]  # fmt: skip
orders = st.one_of(st.integers(-1, 4), st.sampled_from([1.5, True, "2", None]))


@pytest.mark.property
@given(
    method=st.sampled_from(pem.METHODS),
    n=st.integers(0, 60),
    data=st.data(),
    ords=st.tuples(orders, orders, orders, orders, orders),
    prefilter=st.sampled_from(PREFILTERS),
)
def test_bad_inputs_give_one_line_errors(
    method: str, n: int, data: Any, ords: tuple, prefilter: Any
) -> None:
    y = data.draw(st.lists(values, min_size=n, max_size=n))
    k = data.draw(st.sampled_from([n, n - 1, n + 1])) if n else 0
    u = data.draw(st.lists(values, min_size=max(k, 0), max_size=max(k, 0)))
    fn = getattr(pem, method)
    nargs = {"arx": 3, "armax": 4, "oe": 3, "bj": 5}[method]
    try:
        m = fn(y, u, *ords[:nargs], prefilter=prefilter)
    except (DataError, ParameterError) as exc:
        assert "\n" not in str(exc) and str(exc)
    else:
        assert np.all(np.isfinite(m.theta)) and np.isfinite(m.cost)
        assert np.all(np.isfinite(m.covariance))


@pytest.mark.property
@given(
    method=st.sampled_from(pem.METHODS),
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(10, 80),
    ords=st.tuples(*[st.integers(0, 3)] * 5),
    scale=st.sampled_from([1e-200, 1e-3, 1.0, 1e150, 1e300]),
)
def test_random_data_give_a_model_or_a_one_line_error(
    method: str, seed: int, n: int, ords: tuple, scale: float
) -> None:
    """Any finite data at any scale: a finite model, or a one-line DataError/ParameterError."""
    rng = np.random.default_rng(seed)
    y, u = scale * rng.standard_normal(n), rng.standard_normal(n)
    nargs = {"arx": 3, "armax": 4, "oe": 3, "bj": 5}[method]
    args = (ords[0], max(ords[1], 1), *ords[2:nargs])
    try:
        m = getattr(pem, method)(y, u, *args)
    except (DataError, ParameterError) as exc:
        assert "\n" not in str(exc) and str(exc)
    else:
        assert np.all(np.isfinite(m.theta)) and np.isfinite(m.cost)
        assert np.all(np.isfinite(m.covariance))
        if method in ("oe", "bj"):
            assert is_schur_stable(m.A), m.A
        if method in ("armax", "bj"):
            assert is_schur_stable(m.C), m.C


def test_pem_imports_no_ros() -> None:
    code = "import sys, clid_ros.core.pem; sys.exit(1 if 'rclpy' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
