"""Tests of clid_ros.core.validation (and batch) against independent facts.

Reference facts, none taken from the code under test:

* the uncorrelation statistic written from its formula (Landau, 001_d05c7d16d2c69aac.txt,
  "« Uncorrelation » Test") and the seed's bounds ``2.17/√1024 = 0.0678``, ``2.17/√256 = 0.136``;
* ``P(|Z| > 2.17) = 0.030`` for independent white sequences, and Bartlett's formula
  ``cov(RN(i), RN(j)) ≈ (1/N) Σ_k ρ_ε(k) ρ_ŷ(k + i − j)`` for coloured ones;
* the scenario's noise scaling ``R(0) = σ² ‖C S / P‖²₂ = 0.032`` (001_d05c7d16d2c69aac.txt,
  "File SIMUBF – comparison of identified models": 0.031–0.032);
* Vinnicombe's ν-gap (IEEE TAC 38(9), 1993): ``δν(k1, k2) = |k1 − k2|/√((1+k1²)(1+k2²))`` for
  static gains; the stability-margin theorem "C stabilises P1 but not P2 ⇒ δν(P1, P2) ≥ b(P1, C)"
  which with ``P1 = 0, C = 0`` gives ``δν(0, P2) = 1`` for every unstable ``P2``; the winding
  condition in its coprime-factor form ``wno det(G2* G1) = 0`` (direction-free);
* a least-squares fit of the noise-free simulated loop ``y = BT/P r`` for the closed-loop poles;
* the hand-expanded SIMUBF closed-loop polynomial (see test_poly.py).
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.signal import lfilter, tf2zpk
from scipy.stats import binom, norm

from clid_ros.core import accel
from clid_ros.core.batch import closed_loop_output, fit_cloe_batch, fit_oe
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.errors import DataError
from clid_ros.core.estimators import Estimator, EstimatorConfig, identify
from clid_ros.core.identification import IdentifyRequest, format_table, run_identification
from clid_ros.core.poly import RST, TransferFunction
from clid_ros.core.scenarios import build
from clid_ros.core.validation import (
    Thresholds,
    ValidationResult,
    nu_gap,
    uncorrelation_test,
    validate,
    validation_channels,
    validation_from_channels,
    verdict,
    verdict_rows,
)

A_TRUE = np.array([1.0, -1.5, 0.7])
B_TRUE = np.array([0.0, 1.0, 0.5])
C_SIMUBF = np.array([1.0, 1.6, 0.9])
SIMUBF_RST = RST.of([0.8659, -1.2763, 0.5204], [1.0, -0.6283, -0.3717], [0.11])
P_HAND = np.array([1.0, -1.2624, 0.4274, -0.00001, 0.00001])  # A S + B R by hand (test_poly)
THETA_TRUE = np.array([-1.5, 0.7, 1.0, 0.5])

VAL_SEEDS = range(30)


def tf(num: list[float], den: list[float]) -> TransferFunction:
    return TransferFunction(np.asarray(num, dtype=float), np.asarray(den, dtype=float))


def chordal_max(G1: TransferFunction, G2: TransferFunction, n: int = 20001) -> float:
    """``max_ω |G1 − G2| / (√(1+|G1|²) √(1+|G2|²))`` on a dense grid, written out directly."""
    z1 = np.exp(-1j * np.linspace(0.0, np.pi, n))

    def ev(g: TransferFunction) -> np.ndarray:
        return np.polyval(g.num[::-1], z1) / np.polyval(g.den[::-1], z1)

    g1, g2 = ev(G1), ev(G2)
    return float(np.max(np.abs(g1 - g2) / np.sqrt((1 + np.abs(g1) ** 2) * (1 + np.abs(g2) ** 2))))


# ----------------------------------------------------------------------------------------------
# 1. uncorrelation test
# ----------------------------------------------------------------------------------------------


def test_uncorrelation_test_matches_the_formula() -> None:
    rng = np.random.default_rng(1)
    N, imax = 1024, 4
    yhat = lfilter([1.0], [1.0, -0.7], rng.standard_normal(N)) + 0.3
    eps = 0.5 + rng.standard_normal(N) + 0.2 * np.concatenate([[0.0, 0.0], yhat[:-2]])
    # 001_d05c7d16d2c69aac.txt, "Statistical Model Validation":
    # ε centred; R(i) = 1/N Σ_t ε(t) ŷ(t−i);  RN(i) = R(i)/[(1/N Σŷ²)(1/N Σε²)]^½
    e = eps - eps.mean()
    expected = np.zeros(imax + 1)
    for i in range(imax + 1):
        Ri = sum(e[t] * yhat[t - i] for t in range(i, N)) / N
        expected[i] = Ri / math.sqrt((sum(yhat**2) / N) * (sum(e**2) / N))
    got = uncorrelation_test(eps, yhat, imax)
    assert_allclose(got, expected, rtol=1e-12, atol=1e-15, err_msg="RN(i)")
    assert abs(got[2]) > 0.1, "the lag-2 correlation planted in the data must show"
    assert_allclose(uncorrelation_test(np.zeros(10), np.ones(10), 2), 0.0)


def test_rn_threshold_values_of_the_seed() -> None:
    for N, seed_value in ((1024, 0.0678), (256, 0.136)):
        rng = np.random.default_rng(N)
        res = validate(A_TRUE, B_TRUE, SIMUBF_RST, rng.standard_normal(N),
                       np.sign(rng.standard_normal(N)), na=2, nb=2, d=0)  # fmt: skip
        assert res.samples == N
        assert_allclose(res.rn_threshold, seed_value, atol=5e-4, err_msg=f"2.17/sqrt({N})")
        assert res.rn.size == 3, "i = 0 … max(nA, nB + d)"
        assert_allclose(res.rn_max, np.max(np.abs(res.rn[1:])), rtol=1e-15)
        verdict = "pass" if res.rn_max <= res.rn_threshold else "fail"
        assert res.verdicts["uncorrelation"] == verdict


def test_false_alarm_rate_on_independent_white_sequences() -> None:
    rng = np.random.default_rng(2)
    trials, N = 2000, 1024
    bound = 2.17 / math.sqrt(N)
    exceed = np.zeros(2)
    for _ in range(trials):
        rn = uncorrelation_test(rng.standard_normal(N), rng.standard_normal(N), 2)
        exceed += np.abs(rn[1:]) > bound
    p = 2 * norm.sf(2.17)  # 0.0300
    assert_allclose(exceed / trials, p, atol=3.5 * math.sqrt(p * (1 - p) / trials),
                    err_msg="per-lag false-alarm rate of the 2.17/sqrt(N) bound")  # fmt: skip


# ----------------------------------------------------------------------------------------------
# Monte-Carlo data shared by 2. and 6.
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def simubf_runs() -> list[LoopData]:
    return [simulate(build("simubf", seed=seed)) for seed in VAL_SEEDS]


@pytest.fixture(scope="module")
def true_model_results(simubf_runs: list[LoopData]) -> list[ValidationResult]:
    return [validate(A_TRUE, B_TRUE, SIMUBF_RST, d.y, d.r, na=2, nb=2, d=0) for d in simubf_runs]


def bartlett_pass_probability(N: int) -> float:
    """P(max(|RN(1)|, |RN(2)|) ≤ 2.17/√N) for ε = CS/P e and ŷ = BT/P r (r ≈ white PRBS)."""
    imp = np.zeros(600)
    imp[0] = 1.0
    he = lfilter(np.convolve(C_SIMUBF, SIMUBF_RST.S), P_HAND, imp)
    hy = lfilter(np.convolve(B_TRUE, SIMUBF_RST.T), P_HAND, imp)
    re = np.correlate(he, he, "full") / np.dot(he, he)  # two-sided normalised ACFs, lag 0 at mid
    ry = np.correlate(hy, hy, "full") / np.dot(hy, hy)
    mid = imp.size - 1
    kappa = [
        float(np.dot(re[mid - 300 : mid + 300], ry[mid - 300 + m : mid + 300 + m])) for m in (0, 1)
    ]
    cov = np.array([[kappa[0], kappa[1]], [kappa[1], kappa[0]]]) / N
    z = np.random.default_rng(0).multivariate_normal([0.0, 0.0], cov, 200_000)
    return float(np.mean(np.max(np.abs(z), axis=1) <= 2.17 / math.sqrt(N)))


# ----------------------------------------------------------------------------------------------
# 2. the true model
# ----------------------------------------------------------------------------------------------


def test_true_model_uncorrelation_and_loss(true_model_results: list[ValidationResult]) -> None:
    passes = sum(res.verdicts["uncorrelation"] == "pass" for res in true_model_results)
    # ε_CL = CS/P e and ŷ = BT/P r are both coloured, so RN(i) has variance ≈ 2.2/N instead of
    # 1/N (Bartlett) and the true model fails the 2.17/√N bound far more often than 3 %/lag.
    p = bartlett_pass_probability(1024)
    assert 0.7 < p < 0.9, p
    n = len(true_model_results)
    lo, hi = binom.ppf(0.001, n, p), binom.ppf(0.999, n, p)
    assert lo <= passes <= hi, f"{passes}/{n} passes, Bartlett predicts {p:.3f}"
    for res in true_model_results:
        assert res.verdicts["uncorrelation"] == (
            "pass" if res.rn_max <= res.rn_threshold else "fail"
        )
        assert res.rn_max < 0.15 * 1.5, "far beyond the practical bound 0.15"
    loss = np.mean([res.loss for res in true_model_results])
    # 001_d05c7d16d2c69aac.txt, "File SIMUBF – comparison of identified models": R(0) 0.031–0.032
    assert_allclose(loss, 0.032, rtol=0.05, err_msg="R(0) = σ²‖CS/P‖² = 0.032")
    assert np.median([res.nu_gap for res in true_model_results]) < 0.05


def test_true_model_identified_closed_loop_of_its_own_order_is_close(
    simubf_runs: list[LoopData],
) -> None:
    """The r → y closed loop fitted with the model's own order (2) is within ν-gap 0.05 of
    BT/P in every run: the data support a ν-gap check of the true model."""
    computed = tf(np.convolve(B_TRUE, SIMUBF_RST.T).tolist(), P_HAND.tolist())
    gaps = [nu_gap(fit_oe(d.r, d.y, 2, 2, nk=1).tf, computed) for d in simubf_runs]
    assert max(gaps) < 0.05, np.round(gaps, 3)


def test_true_model_nu_gap_small_in_nearly_all_runs(
    true_model_results: list[ValidationResult],
) -> None:
    gaps = np.array([res.nu_gap for res in true_model_results])
    assert np.mean(gaps < 0.05) >= 0.9, np.round(gaps, 3)
    assert all(res.verdicts["nu_gap"] == "pass" for res in true_model_results)


# ----------------------------------------------------------------------------------------------
# 3. ν-gap
# ----------------------------------------------------------------------------------------------


def random_stable_tf(rng: np.random.Generator) -> TransferFunction:
    poles = rng.uniform(-0.9, 0.9, int(rng.integers(1, 4)))
    return TransferFunction(rng.standard_normal(poles.size + 1), np.real(np.poly(poles)))


def test_nu_gap_metric_properties() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        G1, G2 = random_stable_tf(rng), random_stable_tf(rng)
        d12, d21 = nu_gap(G1, G2), nu_gap(G2, G1)
        assert nu_gap(G1, G1) < 1e-12, "δν(G, G) = 0"
        assert_allclose(d12, d21, rtol=1e-9, atol=1e-12, err_msg="symmetry")
        assert 0.0 <= d12 <= 1.0
        # δν is the chordal maximum when the winding condition holds, else 1: never below it
        assert d12 >= chordal_max(G1, G2) - 1e-3


@pytest.mark.parametrize(("k1", "k2"), [(2.0, 3.0), (1.0, -2.0), (0.0, 5.0), (-0.5, 0.25)])
def test_nu_gap_of_static_gains(k1: float, k2: float) -> None:
    expected = abs(k1 - k2) / math.sqrt((1 + k1 * k1) * (1 + k2 * k2))
    assert_allclose(nu_gap(tf([k1], [1.0]), tf([k2], [1.0])), expected, rtol=1e-12)


def test_nu_gap_zero_versus_unstable_is_one() -> None:
    # C = 0 stabilises P1 = 0 with margin b(0, 0) = 1 and stabilises no unstable P2, so
    # δν(0, P2) ≥ 1 (Vinnicombe's robustness theorem) although the chordal distance is < 1.
    zero = tf([0.0], [1.0])
    P2 = tf([0.0, 1.0], [1.0, -2.0])  # pole at z = 2
    assert chordal_max(zero, P2) < 0.75
    assert nu_gap(zero, P2) == 1.0
    assert nu_gap(P2, zero) == 1.0
    # a stable P2 instead: δν(0, P2) = max |P2|/√(1+|P2|²) = 2/√5 at ω = 0 for 1/(1 − 0.5z⁻¹)
    assert_allclose(nu_gap(zero, tf([1.0], [1.0, -0.5])), 2 / math.sqrt(5), rtol=1e-6)


def coprime_winding(p1: float, p2: float) -> float:
    """Winding number of det(G2* G1) = M2* M1 + N2* N1 for P_i = z⁻¹/(1 − p_i z⁻¹), with the
    stable coprime factors N_i = z⁻¹/(1 − 0.5z⁻¹), M_i = (1 − p_i z⁻¹)/(1 − 0.5z⁻¹)."""
    z1 = np.exp(-1j * np.linspace(0.0, 2 * np.pi, 20001))
    N = z1 / (1 - 0.5 * z1)
    M1, M2 = (1 - p1 * z1) / (1 - 0.5 * z1), (1 - p2 * z1) / (1 - 0.5 * z1)
    phase = np.unwrap(np.angle(np.conj(M2) * M1 + np.conj(N) * N))
    return float((phase[-1] - phase[0]) / (2 * np.pi))


def test_nu_gap_two_unstable_neighbours_are_close() -> None:
    assert abs(coprime_winding(2.0, 2.1)) < 1e-6, "winding condition holds"
    P1, P2 = tf([0.0, 1.0], [1.0, -2.0]), tf([0.0, 1.0], [1.0, -2.1])
    assert_allclose(nu_gap(P1, P2), chordal_max(P1, P2), rtol=1e-4, err_msg="δν = chordal max")


def test_nu_gap_stable_and_unstable_near_integrator_are_close() -> None:
    # z⁻¹/(1 − 0.99z⁻¹) and z⁻¹/(1 − 1.01z⁻¹): discrete analogue of 100/(s+1) vs 100/(s−1),
    # the classic pair that is close in the gap metrics (same behaviour under high-gain feedback)
    assert abs(coprime_winding(0.99, 1.01)) < 1e-6, "winding condition holds"
    P1, P2 = tf([0.0, 1.0], [1.0, -0.99]), tf([0.0, 1.0], [1.0, -1.01])
    # max chordal distance at ω = 0: |100 − (−100)| / (1 + 100²) = 200/10001
    assert_allclose(chordal_max(P1, P2), 200 / 10001, rtol=1e-9)
    assert_allclose(nu_gap(P1, P2), 200 / 10001, rtol=1e-3, err_msg="δν(stable, unstable)")


# ----------------------------------------------------------------------------------------------
# 4.–5. closed-loop poles and the identified closed loop on noise-free data
# ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def noise_free() -> LoopData:
    setup = build("simubf", seed=4, overrides={"plant": {"cl_error_variance": 0.0}})
    assert setup.plant.sigma == 0.0
    return simulate(setup)


def test_computed_poles_are_the_simulated_closed_loop_poles(noise_free: LoopData) -> None:
    y, r = noise_free.y, noise_free.r
    # fit y(t) = −Σ p_i y(t−i) + Σ n_i r(t−i), i = 1…4, by least squares (exact: no noise)
    t = np.arange(4, y.size)
    X = np.column_stack([-y[t - i] for i in range(1, 5)] + [r[t - i] for i in range(1, 5)])
    coef, *_ = np.linalg.lstsq(X, y[t], rcond=None)
    P_fit = np.concatenate([[1.0], coef[:4]])
    assert_allclose(P_fit, P_HAND, atol=1e-9, err_msg="closed-loop recursion of the simulation")
    assert_allclose(coef[4:], [0.11, 0.055, 0.0, 0.0], atol=1e-9, err_msg="BT = 0.11 + 0.055q⁻¹")
    res = validate(A_TRUE, B_TRUE, SIMUBF_RST, y, r, na=2, nb=2, d=0)
    # poles of BT/P (the leading zero of BT dropped: it does not change the denominator)
    _, poles_scipy, _ = tf2zpk(np.convolve(B_TRUE, SIMUBF_RST.T)[1:], P_HAND)

    def srt(z: np.ndarray) -> np.ndarray:
        return np.sort_complex(np.round(z, 12))

    assert_allclose(srt(res.poles_computed), srt(np.roots(P_fit)), atol=1e-6, err_msg="poles")
    assert_allclose(srt(res.poles_computed), srt(poles_scipy), atol=1e-9, err_msg="tf2zpk")
    dominant = res.poles_computed[np.abs(res.poles_computed) > 0.3]
    assert_allclose(np.abs(dominant), math.sqrt(0.4274), rtol=1e-3)
    # the closed loop identified from [r, y] has the same dominant poles
    assert res.pole_distance < 1e-4
    assert res.verdicts["pole_closeness"] == "pass"


def test_identified_closed_loop_recovers_BT_over_P_noise_free(noise_free: LoopData) -> None:
    fit = fit_oe(noise_free.r, noise_free.y, 2, 4, nk=1)
    assert_allclose(fit.tf.num, [0.0, 0.11, 0.055], atol=1e-6, err_msg="identified BT")
    assert_allclose(fit.tf.den, P_HAND, atol=1e-6, err_msg="identified P")
    assert fit.loss < 1e-20
    res = validate(A_TRUE, B_TRUE, SIMUBF_RST, noise_free.y, noise_free.r, na=2, nb=2, d=0)
    assert res.identified_cl is not None
    # validate() keeps the most parsimonious fit without pole-zero cancellations: order 2 here
    # (the loop's two poles at |z| = 0.005 are within 0.1 of the extra zeros of an order-4 fit),
    # whose distance to the exact BT/P is at the 1e-6 level
    assert res.nu_gap < 1e-5
    assert res.loss < 1e-25 and res.fit_percent > 99.999
    for test in ("pole_closeness", "nu_gap", "fit"):
        assert res.verdicts[test] == "pass", test
    # (the uncorrelation verdict is meaningless here: ε_CL is pure rounding noise ~1e-13)


# ----------------------------------------------------------------------------------------------
# 6. open-loop RLS vs AF-CLOE (001_d05c7d16d2c69aac.txt, "File SIMUBF –
# comparison of identified models": RLS RN max 0.0843 > 0.0678, AF-CLOE 0.0092)
# ----------------------------------------------------------------------------------------------


def test_rls_fails_and_afcloe_passes_uncorrelation(simubf_runs: list[LoopData]) -> None:
    verdicts: dict[str, list[bool]] = {"rls": [], "afcloe": []}
    for data in simubf_runs:
        for alg in verdicts:
            est, _ = identify(EstimatorConfig(alg, 2, 2, 0), SIMUBF_RST, data.y, data.r, data.u)
            m = est.model()
            res = validate(m.A, m.B, SIMUBF_RST, data.y, data.r, na=2, nb=2, d=0)
            verdicts[alg].append(res.verdicts["uncorrelation"] == "pass")
    assert np.mean(verdicts["rls"]) <= 0.4, "open-loop RLS must fail in >= 60 % of the runs"
    assert np.mean(verdicts["afcloe"]) >= 0.9, "AF-CLOE must pass in >= 90 % of the runs"


# ----------------------------------------------------------------------------------------------
# 7. batch closed-loop output error vs recursive AF-CLOE
# ----------------------------------------------------------------------------------------------


@pytest.mark.skipif(accel.backend_name() == "python", reason="numba unavailable")
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batch_cloe_agrees_with_recursive_afcloe(seed: int) -> None:
    data = simulate(build("simubf", seed=seed, samples=4096))
    y, r, u = data.y, data.r, data.u
    # start from the (biased) open-loop least-squares ARX estimate, computed here
    X = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    theta0, *_ = np.linalg.lstsq(X, y[2:], rcond=None)
    assert np.max(np.abs(theta0 - THETA_TRUE)) > 0.05, "the start should be visibly biased"
    theta_b, loss_b = fit_cloe_batch(y, r, SIMUBF_RST, 2, 2, 0, theta0)
    est, _ = identify(EstimatorConfig("afcloe", 2, 2, 0), SIMUBF_RST, y, r)
    assert_allclose(theta_b, est.theta, atol=0.03, err_msg=f"batch CLOE vs AF-CLOE, seed {seed}")
    m = est.model()
    loss_rec = float(np.mean((y - closed_loop_output(m.A, m.B, SIMUBF_RST, r)) ** 2))
    assert loss_b <= loss_rec * (1 + 1e-9), "the batch estimate minimises the criterion"
    assert_allclose(theta_b, THETA_TRUE, atol=0.06, err_msg="batch CLOE near the truth")


# ----------------------------------------------------------------------------------------------
# 8. bad input
# ----------------------------------------------------------------------------------------------


def test_validate_rejects_bad_data(noise_free: LoopData) -> None:
    y, r = noise_free.y, noise_free.r
    with pytest.raises(DataError, match="equal length"):
        validate(A_TRUE, B_TRUE, SIMUBF_RST, y, r[:-1], na=2, nb=2, d=0)
    with pytest.raises(DataError, match="equal length"):
        validate(A_TRUE, B_TRUE, SIMUBF_RST, np.vstack([y, y]), np.vstack([r, r]),
                 na=2, nb=2, d=0)  # fmt: skip
    with pytest.raises(DataError, match="finite excitation"):
        validate(A_TRUE, B_TRUE, SIMUBF_RST, y, np.full_like(r, np.nan), na=2, nb=2, d=0)
    with pytest.raises(DataError, match="at least 10"):
        validate(A_TRUE, B_TRUE, SIMUBF_RST, y[:9], r[:9], na=2, nb=2, d=0)
    y_gappy = y[:50].copy()
    y_gappy[:41] = np.nan  # 9 finite samples left
    with pytest.raises(DataError, match="at least 10"):
        validate(A_TRUE, B_TRUE, SIMUBF_RST, y_gappy, r[:50], na=2, nb=2, d=0)


def test_validate_holds_missing_excitation(simubf_runs: list[LoopData]) -> None:
    """A non-finite r is held at its previous value (as the estimators do) and that sample is
    left out of the statistics: the same as validating the held signal without that sample."""
    data = simubf_runs[0]
    r_bad = data.r.copy()
    r_bad[10] = np.nan
    res = validate(A_TRUE, B_TRUE, SIMUBF_RST, data.y, r_bad, na=2, nb=2, d=0)
    r_held = data.r.copy()
    r_held[10] = r_held[9]
    y_skip = data.y.copy()
    y_skip[10] = np.nan
    ref = validate(A_TRUE, B_TRUE, SIMUBF_RST, y_skip, r_held, na=2, nb=2, d=0)
    assert res.samples == data.y.size - 1
    assert_allclose(res.rn, ref.rn, rtol=0, atol=1e-12)
    assert_allclose(res.loss, ref.loss, rtol=1e-12)


def test_validate_ignores_missing_y(simubf_runs: list[LoopData]) -> None:
    data = simubf_runs[0]
    y = data.y.copy()
    y[[5, 100, 101, 700]] = [np.nan, np.nan, np.inf, np.nan]
    res = validate(A_TRUE, B_TRUE, SIMUBF_RST, y, data.r, na=2, nb=2, d=0)
    assert res.samples == y.size - 4
    assert_allclose(res.rn_threshold, 2.17 / math.sqrt(y.size - 4), rtol=1e-12)
    ok = np.isfinite(y)
    yhat = lfilter(np.convolve(B_TRUE, SIMUBF_RST.T), P_HAND, data.r)
    assert_allclose(res.loss, np.mean((y[ok] - yhat[ok]) ** 2), rtol=1e-9, err_msg="loss")
    assert np.all(np.isfinite(res.rn)) and math.isfinite(res.nu_gap)


# ----------------------------------------------------------------------------------------------
# 7. verdict tables and the live validation channels
# ----------------------------------------------------------------------------------------------

#: bounds unlike the defaults (ν-gap 0.1, pole distance 0.25, fit 50 %)
CUSTOM = Thresholds(nu_gap=0.0123, pole_distance=0.0456, fit_percent=61.5)
#: the tables' labels, as the README's tables print them
LABELS = {
    "uncorrelation": "uncorrelation |RN|max",
    "uncorrelation_practical": "uncorrelation (practical)",
    "pole_closeness": "pole closeness",
    "nu_gap": "Vinnicombe nu-gap",
    "fit": "fit %",
}
#: today's channels of clid/estimator/validation before RN(i) (README, "Topics")
TODAYS_CHANNELS = ["samples", "rn_max", "rn_threshold", "loss", "nu_gap", "fit_percent",
                   "pole_distance"]  # fmt: skip


@dataclass(frozen=True)
class CustomRun:
    data: LoopData
    controller: RST
    estimator: Estimator
    validation: ValidationResult
    result: dict[str, Any]  # as `clid identify --json` prints it


@functools.cache
def custom_threshold_run() -> CustomRun:
    """SIMUBF (seed 3) identified by AF-CLOE and validated with :data:`CUSTOM`."""
    s = build("simubf", seed=3)
    data = simulate(s)
    req = IdentifyRequest(EstimatorConfig("afcloe", 2, 2, 0), s.predictor_controller, s.injection)
    est, val, res = run_identification(data, req, thresholds=CUSTOM)
    return CustomRun(data, s.predictor_controller, est, val, json.loads(json.dumps(res)))


def expected_rows(v: dict[str, Any]) -> dict[str, tuple[float, float, str]]:
    """``test -> (value, bound, verdict)`` written out from a result JSON's validation."""
    th = v["thresholds"]

    def pf(ok: bool) -> str:
        return "pass" if ok else "fail"

    return {
        "uncorrelation": (v["rn_max"], v["rn_threshold"], pf(v["rn_max"] <= v["rn_threshold"])),
        "uncorrelation_practical": (v["rn_max"], 0.15, pf(v["rn_max"] <= 0.15)),
        "pole_closeness": (v["pole_distance"], th["pole_distance"],
                           pf(v["pole_distance"] <= th["pole_distance"])),
        "nu_gap": (v["nu_gap"], th["nu_gap"], pf(v["nu_gap"] <= th["nu_gap"])),
        "fit": (v["fit_percent"], th["fit_percent"], pf(v["fit_percent"] >= th["fit_percent"])),
    }  # fmt: skip


def test_verdicts_and_table_follow_the_results_own_thresholds() -> None:
    v = custom_threshold_run().result["validation"]
    assert v["thresholds"] == {"nu_gap": 0.0123, "pole_distance": 0.0456,
                               "pole_min_magnitude": 0.3, "fit_percent": 61.5}  # fmt: skip
    expected = expected_rows(v)
    # the case is telling: ν-gap and fit fail these bounds but pass the defaults, the pole
    # distance passes a bound far below the default
    default = Thresholds()
    assert expected["nu_gap"][2] == "fail" and v["nu_gap"] <= default.nu_gap
    assert expected["fit"][2] == "fail" and v["fit_percent"] >= default.fit_percent
    assert expected["pole_closeness"][2] == "pass"
    assert v["verdicts"] == {test: row[2] for test, row in expected.items()}
    rows = verdict_rows(v)
    assert [r.test for r in rows] == list(expected)
    for r in rows:
        assert (r.value, r.bound, r.verdict) == expected[r.test], r.test
        assert r.relation == (">=" if r.test == "fit" else "<=")
    # without the verdicts it carries, a validation is decided the same way
    bare = {k: x for k, x in v.items() if k != "verdicts"}
    assert [r.verdict for r in verdict_rows(bare)] == [r.verdict for r in rows]
    # `clid identify` prints those bounds and verdicts
    text = format_table(custom_threshold_run().result)
    assert text.splitlines()[0] == "VALIDATION FAILED: nu_gap, fit"
    for test, (value, bound, ver) in expected.items():
        line = next(x for x in text.splitlines() if x.startswith(f"  {LABELS[test]} "))
        assert line.split()[-3:] == [f"{value:.4g}", f"{bound:.4g}", ver], line


def test_validation_channels_keep_todays_order_then_the_bounds() -> None:
    val = custom_threshold_run().validation
    names, values = validation_channels(val)
    today = TODAYS_CHANNELS + [f"rn{i}" for i in range(val.rn.size)]
    assert names[: len(today)] == today
    stats = [val.samples, val.rn_max, val.rn_threshold, val.loss, val.nu_gap, val.fit_percent,
             val.pole_distance]  # fmt: skip
    assert values[: len(today)] == [*stats, *val.rn]
    assert dict(zip(names[len(today) :], values[len(today) :], strict=True)) == {
        "rn_practical_threshold": 0.15,
        "pole_distance_threshold": 0.0456,
        "nu_gap_threshold": 0.0123,
        "fit_percent_threshold": 61.5,
    }
    back = validation_from_channels(dict(zip(names, values, strict=True)))
    full = val.as_dict()
    assert back["thresholds"] == {k: full["thresholds"][k] for k in ("pole_distance", "nu_gap",
                                                                     "fit_percent")}  # fmt: skip
    assert {k: x for k, x in back.items() if k != "thresholds"} == {
        k: full[k] for k in back if k != "thresholds"
    }
    assert [r.verdict for r in verdict_rows(back)] == list(val.verdicts.values())


finite = st.floats(-1e6, 1e6, allow_nan=False)
stat = st.one_of(finite, st.just(math.inf), st.just(-math.inf), st.just(math.nan))


@pytest.mark.property
@given(
    samples=st.integers(10, 10**7),
    rn=st.lists(finite, min_size=1, max_size=6),
    stats=st.tuples(stat, stat, finite, stat, stat, stat),
    bounds=st.tuples(st.floats(0, 1), st.floats(0, 2), st.floats(-100, 100)),
)
def test_channels_round_trip_and_verdicts_written_out(
    samples: int,
    rn: list[float],
    stats: tuple[float, float, float, float, float, float],
    bounds: tuple[float, float, float],
) -> None:
    rn_threshold, rn_max, loss, gap, pdist, fit = stats
    th = Thresholds(nu_gap=bounds[0], pole_distance=bounds[1], fit_percent=bounds[2])
    val = ValidationResult(
        samples=samples, rn=np.array(rn), rn_threshold=rn_threshold, rn_max=rn_max, loss=loss,
        nu_gap=gap, poles_computed=np.zeros(0), poles_identified=np.zeros(0),
        pole_distance=pdist, fit_percent=fit, verdicts={}, yhat=np.zeros(0), thresholds=th,
    )  # fmt: skip
    names, values = validation_channels(val)
    back = validation_from_channels(dict(zip(names, values, strict=True)))
    assert back["samples"] == samples
    assert np.array_equal(back["rn"], rn)
    for key, x in zip(TODAYS_CHANNELS[1:], (rn_max, rn_threshold, loss, gap, fit, pdist),
                      strict=True):  # fmt: skip
        assert back[key] == x or (math.isnan(back[key]) and math.isnan(x)), key
    assert back["rn_practical_threshold"] == 0.15
    assert back["thresholds"] == {"pole_distance": th.pole_distance, "nu_gap": th.nu_gap,
                                  "fit_percent": th.fit_percent}  # fmt: skip
    # the live verdicts, written out: a NaN statistic fails every comparison
    got = {r.test: r.verdict for r in verdict_rows(back)}
    assert got == {
        "uncorrelation": "pass" if rn_max <= rn_threshold else "fail",
        "uncorrelation_practical": "pass" if rn_max <= 0.15 else "fail",
        "pole_closeness": "pass" if pdist <= th.pole_distance else "fail",
        "nu_gap": "pass" if gap <= th.nu_gap else "fail",
        "fit": "pass" if fit >= th.fit_percent else "fail",
    }


def test_verdict_rule() -> None:
    assert verdict(0.0678, 0.0678, "<=") == "pass" and verdict(0.07, 0.0678, "<=") == "fail"
    assert verdict(50.0, 50.0, ">=") == "pass" and verdict(49.9, 50.0, ">=") == "fail"
    assert verdict(math.inf, 0.15, "<=") == "fail" and verdict(-math.inf, 50.0, ">=") == "fail"
    assert verdict(math.nan, 0.1, "<=") == "fail" and verdict(0.05, math.nan, "<=") == "fail"
    assert verdict(None, 0.1, "<=") == "fail" and verdict(0.05, None, "<=") == "fail"
    with pytest.raises(ValueError, match="relation"):
        verdict(0.0, 1.0, "<")
