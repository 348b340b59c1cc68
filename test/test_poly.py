"""Tests of clid_ros.core.poly against hand computations, closed forms and numpy/scipy.

Reference facts: products and sums of polynomials expanded by hand; the SIMUBF closed-loop
polynomial ``P = A S + B R`` expanded by hand from the seed's coefficients (Landau,
001_d05c7d16d2c69aac.txt, "File SIMUBF"); the algebraic identity
``Syp + Syr = (A S + B R)/P = 1``; the integrator of ``S`` (``S(1) = 0``) and
``T(1) = R(1) = 0.11`` of the SIMUBF controller; ``numpy.roots`` for stability;
``scipy.signal.freqz`` for frequency responses; ``Σ a^{2k} = 1/(1 - a²)`` for an H2 norm;
``scipy.signal.dstep`` (state-space simulation of a ``dlti``) for step responses, and
``B(1)/A(1)`` for DC gains; ``math.fsum`` of the products for ``A S + B R`` (correctly rounded).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.signal import dlti, dstep, freqz

from clid_ros.core import kernels, plants
from clid_ros.core.controllers import step_response_from_tf
from clid_ros.core.errors import ModelError, ParameterError
from clid_ros.core.poly import (
    RST,
    TransferFunction,
    as_poly,
    char_poly,
    check_monic,
    dc_gain,
    degree,
    delay_numerator,
    h2_norm_sq,
    impulse,
    is_schur_stable,
    padd,
    pmul,
    poly_str,
    roots,
    sensitivities,
    step_response,
    trim,
)

# Landau, 001_d05c7d16d2c69aac.txt, "File SIMUBF"
A_SIMUBF = [1.0, -1.5, 0.7]
B_SIMUBF = [0.0, 1.0, 0.5]
R_SIMUBF = [0.8659, -1.2763, 0.5204]
S_SIMUBF = [1.0, -0.6283, -0.3717]
T_SIMUBF = [0.11]


def simubf_rst() -> RST:
    return RST.of(R_SIMUBF, S_SIMUBF, T_SIMUBF)


# ----------------------------------------------------------------------------------------------
# products, sums, closed-loop polynomial
# ----------------------------------------------------------------------------------------------


def test_pmul_padd_closed_forms() -> None:
    # (1 + 2 q^-1)(1 - 3 q^-1) = 1 - q^-1 - 6 q^-2
    assert_allclose(pmul([1, 2], [1, -3]), [1, -1, -6], err_msg="(1+2q)(1-3q)")
    # (1 - q^-1)^3 = 1 - 3 q^-1 + 3 q^-2 - q^-3
    assert_allclose(pmul([1, -1], [1, -1], [1, -1]), [1, -3, 3, -1], err_msg="(1-q)^3")
    # q^-2 * (2 + q^-1) = 2 q^-2 + q^-3
    assert_allclose(pmul([0, 0, 1], [2, 1]), [0, 0, 2, 1], err_msg="delay times polynomial")
    assert_allclose(pmul(), [1.0], err_msg="empty product is 1")
    # sums zero-pad the shorter polynomial at the high-order end
    assert_allclose(padd([1, 2], [0, 0, 5], [3]), [4, 2, 5], err_msg="padd of three")
    assert_allclose(padd([1, -1], [-1, 1]), [0, 0], err_msg="cancelling sum")


def test_char_poly_simubf_by_hand() -> None:
    # A S = [1, -1.5, 0.7] * [1, -0.6283, -0.3717], expanded by hand:
    #   q^0: 1
    #   q^-1: -0.6283 - 1.5                          = -2.1283
    #   q^-2: -0.3717 + 1.5*0.6283 + 0.7             =  1.27075
    #   q^-3: 1.5*0.3717 - 0.7*0.6283                =  0.11774
    #   q^-4: -0.7*0.3717                            = -0.26019
    # B R = [0, 1, 0.5] * [0.8659, -1.2763, 0.5204]:
    #   q^-1: 0.8659; q^-2: -1.2763 + 0.43295 = -0.84335; q^-3: 0.5204 - 0.63815 = -0.11775;
    #   q^-4: 0.2602
    AS = [1.0, -2.1283, 1.27075, 0.11774, -0.26019]
    BR = [0.0, 0.8659, -0.84335, -0.11775, 0.2602]
    P_hand = [1.0, -1.2624, 0.4274, -0.00001, 0.00001]
    rst = simubf_rst()
    assert_allclose(pmul(A_SIMUBF, S_SIMUBF), AS, atol=1e-12, err_msg="A S")
    assert_allclose(pmul(B_SIMUBF, R_SIMUBF), BR, atol=1e-12, err_msg="B R")
    assert_allclose(char_poly(A_SIMUBF, B_SIMUBF, rst), P_hand, atol=1e-12, err_msg="P = AS + BR")
    # the dominant closed-loop poles are those of 1 - 1.2624 z^-1 + 0.4274 z^-2 (|z|² = 0.4274)
    p = roots(char_poly(A_SIMUBF, B_SIMUBF, rst))
    dom = p[np.abs(p) > 0.3]
    assert dom.size == 2
    assert_allclose(np.abs(dom), np.sqrt(0.4274), rtol=1e-3, err_msg="dominant pole modulus")
    assert_allclose(2 * dom.real, 1.2624, rtol=1e-3, err_msg="dominant pole real part")


def test_sensitivities_static_values_and_identity() -> None:
    rst = simubf_rst()
    # S has an integrator: S(1) = 1 - 0.6283 - 0.3717 = 0; R(1) = 0.11 = T(1)
    assert abs(sum(S_SIMUBF)) < 1e-12
    sens = sensitivities(A_SIMUBF, B_SIMUBF, rst)
    assert abs(sens["Syp"].dcgain()) < 1e-12, "Syp(1) must vanish with an integrator in S"
    assert_allclose(sens["Syr"].dcgain(), 1.0, rtol=1e-12, err_msg="Syr(1) = 1")
    assert_allclose(sens["Hyr"].dcgain(), 1.0, rtol=1e-9, err_msg="BT/P at 1 = T(1)/R(1) = 1")
    w = np.linspace(0.0, np.pi, 257)
    syp = sens["Syp"].freqresp(w)
    syr = sens["Syr"].freqresp(w)
    assert_allclose(syp + syr, 1.0, atol=1e-12, err_msg="Syp + Syr = (AS + BR)/P = 1")
    # Sup = -(R/S) Syp and Syv = (B/A) Syp, pointwise (w > 0 where S(e^jw) != 0)
    z1 = np.exp(-1j * w[1:])
    R_w = np.polyval(np.asarray(R_SIMUBF)[::-1], z1)
    S_w = np.polyval(np.asarray(S_SIMUBF)[::-1], z1)
    A_w = np.polyval(np.asarray(A_SIMUBF)[::-1], z1)
    B_w = np.polyval(np.asarray(B_SIMUBF)[::-1], z1)
    assert_allclose(sens["Sup"].freqresp(w[1:]), -R_w / S_w * syp[1:], rtol=1e-10, err_msg="Sup")
    assert_allclose(sens["Syv"].freqresp(w[1:]), B_w / A_w * syp[1:], rtol=1e-10, err_msg="Syv")


# ----------------------------------------------------------------------------------------------
# stability, roots
# ----------------------------------------------------------------------------------------------


def test_is_schur_stable_matches_numpy_roots_on_random_polynomials() -> None:
    rng = np.random.default_rng(2024)
    checked = {True: 0, False: 0}
    for _ in range(600):
        n = int(rng.integers(1, 7))
        p = np.concatenate([[1.0], rng.uniform(-1.5, 1.5, n) * rng.uniform(0.2, 1.0)])
        rmax = float(np.max(np.abs(np.roots(p))))
        if abs(rmax - 1.0) < 1e-6:
            continue  # too close to the boundary for a fair comparison
        expected = rmax < 1.0
        assert is_schur_stable(p) is expected, f"p={p.tolist()}, max|root|={rmax}"
        # scaling the polynomial does not move its roots
        assert is_schur_stable(-3.0 * p) is expected, f"scaled p={p.tolist()}"
        checked[expected] += 1
    assert checked[True] > 50 and checked[False] > 50, checked


def test_is_schur_stable_known_cases() -> None:
    assert is_schur_stable([1.0, -1.5, 0.56])  # roots 0.8, 0.7
    assert not is_schur_stable([1.0, -2.5, 1.0])  # roots 2, 0.5
    # an integrator (root exactly at z = 1 in floating point) is not strictly inside
    assert not is_schur_stable([1.0, -0.5, -0.5]), "root at z = 1"
    assert not is_schur_stable([1.0, 0.0, -1.0]), "roots at z = ±1"
    assert is_schur_stable([1.0, -0.5, 0.0, 0.0]), "trailing zeros are roots at the origin"
    assert not is_schur_stable([0.0, 1.0]), "leading coefficient 0"
    assert is_schur_stable([2.0]), "a constant has no roots"


def test_is_schur_stable_is_the_kernel_recursion() -> None:
    """One stability test: poly's answer is the kernel's (the one AF-CLOE's P̂(t) goes through),
    on random polynomials of either verdict, with zero padding and scaling."""
    rng = np.random.default_rng(11)
    for _ in range(400):
        n = int(rng.integers(0, 8))
        p = np.concatenate([[rng.uniform(0.5, 2.0)], rng.uniform(-1.2, 1.2, n)])
        p = np.concatenate([p, np.zeros(int(rng.integers(0, 3)))])
        assert is_schur_stable(p) is kernels.schur_stable(p, np.empty_like(p)), p.tolist()
    for bad in ([1.0, 0.5, np.nan], [1.0, np.inf, 0.2], [np.nan, 0.1]):
        assert not is_schur_stable(bad), f"{bad}: a non-finite coefficient is not stable"
    assert kernels.SCHUR_MARGIN == 1e-12


def _char_poly_fsum(A: np.ndarray, B: np.ndarray, R: np.ndarray, S: np.ndarray) -> np.ndarray:
    """``A S + B R`` coefficient by coefficient, each a correctly rounded sum (math.fsum)."""
    n = max(A.size + S.size, B.size + R.size) - 1
    terms: list[list[float]] = [[] for _ in range(n)]
    for X, Y in ((A, S), (B, R)):
        for i, x in enumerate(X):
            for j, yv in enumerate(Y):
                terms[i + j].append(float(x) * float(yv))
    return np.array([math.fsum(t) for t in terms])


def test_char_poly_and_the_kernels_in_place_form_agree_with_exact_sums() -> None:
    """P = A S + B R: poly.char_poly (numpy.convolve) and kernels.char_poly_from_theta (AF-CLOE's
    P̂ from θ̂, in place) against correctly rounded sums, for random orders and delays."""
    rng = np.random.default_rng(3)
    for _ in range(300):
        na, nb, d = int(rng.integers(0, 4)), int(rng.integers(1, 4)), int(rng.integers(0, 3))
        R = rng.standard_normal(int(rng.integers(1, 4)))
        S = np.concatenate([[1.0], rng.standard_normal(int(rng.integers(0, 4)))])
        theta = rng.standard_normal(na + nb)
        A = np.concatenate([[1.0], theta[:na]])
        B = delay_numerator(theta[na:], d)
        exact = _char_poly_fsum(A, B, R, S)
        scale = float(np.sum(np.abs(np.convolve(np.abs(A), np.abs(S))))) + float(
            np.sum(np.abs(np.convolve(np.abs(B), np.abs(R))))
        )
        tol = 4 * np.finfo(float).eps * scale
        P = char_poly(A, B, RST.of(R, S))
        assert_allclose(P, exact, rtol=0, atol=tol, err_msg="poly.char_poly")
        out = np.full(max(na + S.size - 1, d + nb + R.size - 1) + 1, np.nan)
        kernels.char_poly_from_theta(theta, na, nb, d, R, S, out)
        assert_allclose(out, exact, rtol=0, atol=tol, err_msg="kernels.char_poly_from_theta")


def test_roots_trim_degree_delay() -> None:
    assert_allclose(np.sort(roots([1.0, -1.5, 0.56]).real), [0.7, 0.8], err_msg="(z-.8)(z-.7)")
    assert roots([3.0]).size == 0
    assert_array_equal(trim([1.0, 2.0, 0.0, 0.0]), [1.0, 2.0])
    assert_array_equal(trim([0.0, 0.0]), [0.0])
    assert_array_equal(trim([1.0, 1e-15], tol=1e-12), [1.0])
    assert degree([1.0, 0.5, 0.0]) == 1
    assert_array_equal(delay_numerator([1.0, 0.5], 2), [0.0, 0.0, 0.0, 1.0, 0.5])
    with pytest.raises(ModelError, match="delay d"):
        delay_numerator([1.0], -1)


# ----------------------------------------------------------------------------------------------
# RST, input checks
# ----------------------------------------------------------------------------------------------


def test_rst_for_injection() -> None:
    rst = simubf_rst()
    act = rst.for_injection("actuator")
    # 001_d05c7d16d2c69aac.txt, "CLID Toolbox": excitation at the plant input, T = S
    assert_array_equal(act.T, S_SIMUBF, err_msg="actuator injection: T = S")
    assert_array_equal(act.R, R_SIMUBF)
    assert_array_equal(act.S, S_SIMUBF)
    assert rst.for_injection("setpoint") is rst
    with pytest.raises(ModelError, match="injection"):
        rst.for_injection("plant")
    # T defaults to R (excitation on the reference of a unit-feedback controller)
    assert_array_equal(RST.of(R_SIMUBF, S_SIMUBF).T, R_SIMUBF)
    with pytest.raises(ModelError, match="s0"):
        RST.of([1.0], [0.0, 1.0])
    assert RST.of([1.0], [1.0], [2.0]).as_dict() == {"R": [1.0], "S": [1.0], "T": [2.0]}


@pytest.mark.parametrize(
    ("coeffs", "fragment"),
    [
        ("abc", "must be numbers"),
        ([], "non-empty"),
        ([[1.0, 2.0]], "non-empty"),
        ([1.0, float("nan")], "finite"),
        ([1.0, float("inf")], "finite"),
    ],
)
def test_as_poly_errors_name_the_input(coeffs: object, fragment: str) -> None:
    with pytest.raises(ModelError, match=f"^Rpoly: .*{fragment}"):
        as_poly(coeffs, "Rpoly")  # type: ignore[arg-type]


def test_check_monic() -> None:
    assert_array_equal(check_monic([1.0, -0.5], "A"), [1.0, -0.5])
    with pytest.raises(ModelError, match="Aplant must be monic"):
        check_monic([2.0, -0.5], "Aplant")
    with pytest.raises(ModelError, match="Aplant"):
        check_monic([], "Aplant")


# ----------------------------------------------------------------------------------------------
# transfer functions
# ----------------------------------------------------------------------------------------------


def test_freqresp_matches_scipy_freqz() -> None:
    rng = np.random.default_rng(7)
    w = np.linspace(0.0, np.pi, 301)
    for _ in range(5):
        num = rng.standard_normal(int(rng.integers(1, 5)))
        den = np.concatenate([[1.0], 0.3 * rng.standard_normal(int(rng.integers(0, 4)))])
        _, h = freqz(num, den, worN=w)
        assert_allclose(TransferFunction(num, den).freqresp(w), h, rtol=1e-12, atol=1e-14)


def test_transfer_function_poles_dcgain_impulse_h2() -> None:
    a = 0.6
    tf = TransferFunction(np.array([0.0, 2.0]), np.array([1.0, -a]))
    assert_allclose(tf.poles(), [a], err_msg="pole of 2 z^-1/(1 - a z^-1)")
    assert_allclose(tf.dcgain(), 2.0 / (1.0 - a), err_msg="dc gain")
    h = impulse(tf, 30)
    expected = np.concatenate([[0.0], 2.0 * a ** np.arange(29)])
    assert_allclose(h, expected, rtol=1e-12, err_msg="impulse response 2 a^(k-1)")
    # H2 norm²: Σ (2 a^k)² = 4 / (1 - a²)
    assert_allclose(h2_norm_sq(tf), 4.0 / (1.0 - a * a), rtol=1e-12, err_msg="H2 norm")
    with pytest.raises(ModelError, match="unstable"):
        h2_norm_sq(TransferFunction(np.array([1.0]), np.array([1.0, -1.2])))


def _dstep(B: np.ndarray, A: np.ndarray, n: int) -> np.ndarray:
    """Unit step response of ``B(z⁻¹)/A(z⁻¹)`` by scipy's state-space ``dstep``."""
    L = max(B.size, A.size)  # same length: z-polynomials of equal degree
    num = np.trim_zeros(np.concatenate([B, np.zeros(L - B.size)]), "f")  # leading zeros: none
    den = np.concatenate([A, np.zeros(L - A.size)])
    _, (y,) = dstep(dlti(num, den, dt=1.0), n=n)
    return np.asarray(y[:, 0], dtype=float)


def test_step_response_and_dc_gain_against_scipy_dstep() -> None:
    """One step response and one DC gain: poly's, which plants re-exports and the DMC's
    coefficients (controllers.step_response_from_tf) and TransferFunction.dcgain use."""
    assert plants.step_response is step_response and plants.dc_gain is dc_gain
    rng = np.random.default_rng(5)
    for _ in range(40):
        na, nb, d = int(rng.integers(1, 4)), int(rng.integers(1, 4)), int(rng.integers(0, 3))
        # a stable A from roots inside 0.9
        A = np.real(np.poly(rng.uniform(-0.9, 0.9, na)))
        B = delay_numerator(rng.standard_normal(nb), d)
        n = 400
        y = step_response(B, A, n)
        assert_allclose(y, _dstep(B, A, n), rtol=1e-9, atol=1e-9, err_msg=f"A={A}, B={B}")
        g = float(np.sum(B) / np.sum(A))  # B(1)/A(1)
        assert_allclose(dc_gain(B, A), g, rtol=1e-12, err_msg="B(1)/A(1)")
        assert_allclose(TransferFunction(B, A).dcgain(), g, rtol=1e-12)
        assert_allclose(y[-1], g, rtol=1e-6, atol=1e-9, err_msg="step response tends to B(1)/A(1)")
        s = step_response_from_tf(B, A, 60)
        assert_array_equal(s, y[1:61], err_msg="DMC coefficients s_1 … s_N = y(1) … y(N)")
    with pytest.raises(ModelError, match="integrator"):
        dc_gain([0.0, 1.0], [1.0, -1.0])
    with pytest.raises(ModelError, match="integrator"):
        TransferFunction(np.array([0.0, 1.0]), np.array([1.0, -1.0])).dcgain()
    with pytest.raises(ParameterError, match="n must be"):
        step_response([0.0, 1.0], [1.0, -0.5], -1)
    with pytest.raises(ModelError, match="leading coefficient"):
        step_response([0.0, 1.0], [0.0, 1.0], 5)


def test_poly_str() -> None:
    assert poly_str([1.0, -1.5, 0.7]) == "1 - 1.5 q^-1 + 0.7 q^-2"
    assert poly_str([0.0, 1.0, 0.0, 0.5]) == "0 + 1 q^-1 + 0.5 q^-3"
