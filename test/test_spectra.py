"""core.spectra: Welch power spectra, additive error, the CLOE error weighting and the model's
frequency-response uncertainty, against closed forms and independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.core.batch import closed_loop_output
from clid_ros.core.design import margins
from clid_ros.core.errors import DataError
from clid_ros.core.poly import RST, char_poly, pmul
from clid_ros.core.spectra import (
    WELCH_SEGMENT,
    additive_error,
    cloe_error_weight,
    hertz,
    output_sensitivity,
    plant_response,
    power_spectrum,
    response_jacobian,
    response_std,
)

# seed 001's SIMUBF plant and its RST (test_report's CSV controller)
A = np.array([1.0, -1.5, 0.7])
B = np.array([0.0, 1.0, 0.5])
CTRL = RST.of([0.8659, -1.2763, 0.5204], [1.0, -0.6283, -0.3717], [0.11])
A_HAT = np.array([1.0, -1.46, 0.66])
B_HAT = np.array([0.0, 0.88, 0.48])
W = np.linspace(0.0, math.pi, 513)[1:]


def direct_response(num: np.ndarray, den: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``Σ num_k e^{-jωk} / Σ den_k e^{-jωk}`` summed term by term (no polyval, no freqresp)."""
    k_n, k_d = np.arange(num.size), np.arange(den.size)
    e_n = np.exp(-1j * np.outer(w, k_n)) @ num
    e_d = np.exp(-1j * np.outer(w, k_d)) @ den
    return np.asarray(e_n / e_d)


# -- power spectra -------------------------------------------------------------------------------


def test_white_noise_spectrum_is_flat_at_its_variance() -> None:
    """Φ(ω) = σ² for white noise (two-sided density, var = (1/2π)∫Φ dω). Each bin is within
    5 of its stated relative standard deviations √((1 + 2c²)/K), their mean within 4 standard
    errors (bins correlate with their neighbours under Hann: n/2 independent taken), and
    (1/π)∫_0^π Φ dω equals the sample variance within 2 %."""
    sigma = 1.7
    x = np.random.default_rng(3).normal(0.0, sigma, 1 << 16)
    s = power_spectrum(x)
    assert s.segment == WELCH_SEGMENT and s.segments == 2 * (x.size // WELCH_SEGMENT) - 1
    assert s.w[0] == 0.0 and s.w[-1] == pytest.approx(math.pi, abs=1e-15)
    inner = s.density[1:-1] / sigma**2 - 1.0
    rel = s.relative_std
    assert rel == pytest.approx(math.sqrt((1 + 2 * 0.167**2) / s.segments))
    assert np.max(np.abs(inner)) <= 5.0 * rel
    assert abs(np.mean(inner)) <= 4.0 * rel / math.sqrt(inner.size / 2)
    assert np.trapezoid(s.density, s.w) / math.pi == pytest.approx(np.var(x), rel=0.02)
    assert s.note is None


def test_sinusoid_peaks_at_its_frequency_with_its_power() -> None:
    """a cos(ω0 n): the peak bin is ω0 (on a bin) or within one bin spacing 2π/L of it, and the
    power around the peak, (1/π)∫Φ dω, is a²/2."""
    n = np.arange(1 << 14)
    noise = np.random.default_rng(5).normal(0.0, 0.01, n.size)
    for w0, on_bin in ((2 * math.pi * 20 / WELCH_SEGMENT, True), (1.0, False)):
        a = 2.0
        s = power_spectrum(a * np.cos(w0 * n) + noise)
        peak = int(np.argmax(s.density))
        if on_bin:
            assert s.w[peak] == pytest.approx(w0, abs=1e-12)
        assert abs(s.w[peak] - w0) <= 2 * math.pi / WELCH_SEGMENT
        near = slice(peak - 4, peak + 5)
        assert np.trapezoid(s.density[near], s.w[near]) / math.pi == pytest.approx(
            a**2 / 2, rel=0.05
        )


def test_spectrum_of_bad_input_is_a_note_or_a_named_error() -> None:
    const = power_spectrum(np.full(500, 0.3), name="plant input u")
    assert np.all(const.density == 0.0) and const.w.size == WELCH_SEGMENT // 2 + 1
    assert const.note == "plant input u is constant over the 500 samples: zero power spectrum"
    short = power_spectrum(np.arange(5.0), name="residual")
    assert short.w.size == 0 and "fewer than 16" in (short.note or "")
    with pytest.raises(DataError, match=r"^u: the power spectrum needs finite samples"):
        power_spectrum([1.0, math.nan] * 20, name="u")
    few = power_spectrum(np.random.default_rng(0).normal(size=100))
    assert few.segment == 100 and few.segments == 1  # shorter than a segment: one periodogram


def test_hertz() -> None:
    assert_allclose(hertz([math.pi, 2 * math.pi], 0.5), [1.0, 2.0], rtol=1e-15)


# -- additive error, sensitivity, weighting ------------------------------------------------------


def test_additive_error_of_the_true_model_is_zero_and_of_a_model_is_the_direct_sum() -> None:
    assert np.max(additive_error(A, B, A, B, W)) <= 1e-12
    direct = np.abs(direct_response(B, A, W) - direct_response(B_HAT, A_HAT, W))
    assert_allclose(additive_error(A, B, A_HAT, B_HAT, W), direct, rtol=1e-10, atol=1e-12)
    assert_allclose(plant_response(A, B, W), direct_response(B, A, W), rtol=1e-12)


def test_output_sensitivity_matches_the_design_modulus_margin() -> None:
    """ΔM = 1/max|Syp| (core.design.margins, refined search): |Syp| at its ω is 1/ΔM (1e-6), and
    the grid maximum is never above it and within 1e-4 of it on 4096 points."""
    for a, b in ((A, B), (A_HAT, B_HAT)):
        m = margins(a, b, CTRL)
        at = output_sensitivity(a, b, CTRL, [m.modulus_frequency])[0]
        assert 1.0 / at == pytest.approx(m.modulus_margin, rel=1e-6)
        grid = output_sensitivity(a, b, CTRL, np.linspace(0, math.pi, 4097)[1:])
        assert np.max(grid) <= 1.0 / m.modulus_margin * (1 + 1e-12)
        assert 1.0 / np.max(grid) == pytest.approx(m.modulus_margin, rel=1e-4)
        direct = direct_response(pmul(a, CTRL.S), char_poly(a, b, CTRL), W)
        assert_allclose(output_sensitivity(a, b, CTRL, W), np.abs(direct), rtol=1e-10)


@pytest.mark.parametrize("T", ["own", "actuator"])
def test_cloe_weighting_is_the_noise_free_residual_transfer(T: str) -> None:
    """ε = y − ŷ of the noise-free loop (the validation's closed-loop simulations of plant and
    model) is T S (B Â − B̂ A)/(P P̂) r (checked by filtering), and its magnitude on the unit
    circle is |Syp||ÂT/P̂||p − p̂| (001_d05c7d16d2c69aac.txt, "Properties of the Estimated
    Model (1)/(2)")."""
    ctrl = CTRL if T == "own" else CTRL.for_injection("actuator")
    r = np.random.default_rng(2).choice([-1.0, 1.0], 600)
    eps = closed_loop_output(A, B, ctrl, r) - closed_loop_output(A_HAT, B_HAT, ctrl, r)
    num = pmul(pmul(ctrl.T, ctrl.S), pmul(B, A_HAT) - pmul(B_HAT, A))
    den = pmul(char_poly(A, B, ctrl), char_poly(A_HAT, B_HAT, ctrl))
    assert_allclose(eps, lfilter(num, den, r), rtol=0, atol=1e-10)
    weighted = cloe_error_weight(A, B, A_HAT, B_HAT, ctrl, W) * additive_error(
        A, B, A_HAT, B_HAT, W
    )
    assert_allclose(weighted, np.abs(direct_response(num, den, W)), rtol=1e-10)


# -- model uncertainty ---------------------------------------------------------------------------


def test_response_jacobian_equals_finite_differences_and_std_its_quadratic_form() -> None:
    na, nb, d = 2, 2, 1
    theta = np.array([-1.46, 0.66, 0.88, 0.48])

    def resp(th: np.ndarray) -> np.ndarray:
        a = np.r_[1.0, th[:na]]
        b = np.r_[np.zeros(d + 1), th[na:]]
        return plant_response(a, b, W)

    a_hat, b_hat = np.r_[1.0, theta[:na]], np.r_[np.zeros(d + 1), theta[na:]]
    J = response_jacobian(a_hat, b_hat, na, nb, d, W)
    h = 1e-6
    for i in range(theta.size):
        e = np.zeros(theta.size)
        e[i] = h
        fd = (resp(theta + e) - resp(theta - e)) / (2 * h)
        assert_allclose(J[:, i], fd, rtol=1e-6, atol=1e-8, err_msg=f"θ{i}")
    var = np.array([0.01, 0.02, 0.03, 0.04]) ** 2
    cov = np.diag([*var, 9.0])  # an extra (noise-model) row/column is ignored
    expected = np.sqrt(np.abs(J) ** 2 @ var)
    assert_allclose(response_std(a_hat, b_hat, na, nb, d, cov, W), expected, rtol=1e-12)
    assert np.all(np.isnan(response_std(a_hat, b_hat, na, nb, d, np.full((4, 4), np.nan), W)))
