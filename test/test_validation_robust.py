"""Analytic gradients, the bounded window and bad input of the validation (issue 11, item 3).

Reference facts, none taken from the code under test:

* central finite differences of ``lfilter`` predictors (the Jacobians ``∂ŷ/∂θ``);
* noise-free data ``y = B/F u`` (the OE fit must return ``B, F``);
* the property: any array (NaN, inf, 1e308, constant, tiny) gives a result or a one-line
  ``DataError``, in finite time.

The findings of the reliability campaign are in test_validation_findings.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.core.batch import (
    cloe_jacobian,
    closed_loop_output,
    fit_cloe_batch,
    fit_oe,
    oe_jacobian,
)
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.errors import DataError
from clid_ros.core.poly import RST, delay_numerator
from clid_ros.core.scenarios import build
from clid_ros.core.validation import OE_WINDOW, ValidationResult, validate

TRUE_A = np.array([1.0, -1.5, 0.7])
TRUE_B = np.array([0.0, 1.0, 0.5])


def _random_stable(rng: np.random.Generator, n: int) -> np.ndarray:
    """Monic polynomial of degree n with roots of modulus < 0.9 (conjugate pairs, real)."""
    rts: list[complex] = []
    while len(rts) < n:
        rad, ang = 0.9 * rng.random(), math.pi * rng.random()
        if n - len(rts) >= 2 and rng.random() < 0.5:
            rts += [rad * np.exp(1j * ang), rad * np.exp(-1j * ang)]
        else:
            rts.append(rad * (1 if rng.random() < 0.5 else -1))
    return np.real(np.poly(rts))


def _central_differences(f, theta: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    cols = [(f(theta + h * e) - f(theta - h * e)) / (2 * h) for e in np.eye(theta.size)]
    return np.column_stack(cols)


@pytest.mark.parametrize("seed", range(6))
def test_oe_jacobian_matches_central_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    nb, nf, nk = int(rng.integers(1, 4)), int(rng.integers(1, 5)), int(rng.integers(0, 3))
    u = rng.standard_normal(400)
    theta = np.concatenate([rng.standard_normal(nb), _random_stable(rng, nf)[1:]])

    def yhat(t: np.ndarray) -> np.ndarray:
        return lfilter(np.concatenate([np.zeros(nk), t[:nb]]), np.r_[1.0, t[nb:]], u)

    J = oe_jacobian(u, yhat(theta), np.r_[1.0, theta[nb:]], nb, nk)
    Jfd = _central_differences(yhat, theta)
    # central differences: truncation O(h²) plus rounding O(1e-16/h) ≈ 1e-10 of the scale
    assert_allclose(J, Jfd, atol=1e-6 * np.max(np.abs(Jfd)), err_msg=f"nb={nb} nf={nf} nk={nk}")


@pytest.mark.parametrize("d", [0, 1, 2])
def test_cloe_jacobian_matches_central_differences(
    simubf: LoopData, simubf_ctrl: RST, d: int
) -> None:
    rng = np.random.default_rng(d)
    na, nb = 2, 2
    r = simubf.excitation()
    theta = np.array([-1.5, 0.7, 1.0, 0.5]) + 0.05 * rng.standard_normal(4)

    def yhat(t: np.ndarray) -> np.ndarray:
        return closed_loop_output(np.r_[1.0, t[:na]], delay_numerator(t[na:], d), simubf_ctrl, r)

    A, B = np.r_[1.0, theta[:na]], delay_numerator(theta[na:], d)
    J = cloe_jacobian(A, B, simubf_ctrl, r, yhat(theta), na, nb, d)
    Jfd = _central_differences(yhat, theta)
    assert_allclose(J, Jfd, atol=1e-6 * np.max(np.abs(Jfd)), err_msg=f"d={d}")


@pytest.mark.parametrize(("nb", "nf", "nk"), [(1, 1, 1), (2, 2, 1), (3, 2, 0), (2, 4, 2)])
def test_fit_oe_recovers_the_true_model_noise_free(nb: int, nf: int, nk: int) -> None:
    rng = np.random.default_rng(nb * 10 + nf)
    u = rng.standard_normal(2000)
    b = rng.uniform(0.5, 1.5, nb) * rng.choice([-1, 1], nb)
    F = _random_stable(rng, nf)
    num = np.concatenate([np.zeros(nk), b])
    y = lfilter(num, F, u)
    fit = fit_oe(u, y, nb, nf, nk)
    assert_allclose(fit.tf.num, num, atol=1e-7, err_msg="B")
    assert_allclose(fit.tf.den, F, atol=1e-7, err_msg="F")
    assert fit.loss < 1e-16


def test_fit_cloe_batch_recovers_the_true_model_noise_free(simubf_ctrl: RST) -> None:
    r = simulate(build("simubf", seed=0, samples=1024)).excitation()
    y = closed_loop_output(TRUE_A, TRUE_B, simubf_ctrl, r)
    theta, loss = fit_cloe_batch(y, r, simubf_ctrl, 2, 2, 0, theta0=[-1.3, 0.5, 0.8, 0.3])
    assert_allclose(theta, [-1.5, 0.7, 1.0, 0.5], atol=1e-8)
    assert loss < 1e-20


@pytest.mark.parametrize("scale", [1e150, 1e-150])
def test_fit_oe_is_scale_equivariant(scale: float) -> None:
    rng = np.random.default_rng(3)
    u = rng.standard_normal(1500)
    y = lfilter([0.0, 1.0, 0.5], [1.0, -1.2, 0.5], u) + 0.1 * rng.standard_normal(1500)
    ref = fit_oe(u, y, 2, 2)
    got = fit_oe(u * scale, y * scale, 2, 2)
    assert_allclose(got.tf.num, ref.tf.num, rtol=1e-8, atol=1e-12)
    assert_allclose(got.tf.den, ref.tf.den, rtol=1e-8, atol=1e-12)
    assert_allclose(got.loss, ref.loss * scale**2, rtol=1e-8)


def test_identified_loop_uses_the_last_window_and_statistics_every_sample(
    simubf_ctrl: RST,
) -> None:
    data = simulate(build("simubf", seed=4, samples=6000))
    r = data.excitation()
    W = 2000
    full = validate(TRUE_A, TRUE_B, simubf_ctrl, data.y, r, na=2, nb=2, d=0, oe_window=W)
    tail = validate(TRUE_A, TRUE_B, simubf_ctrl, data.y[-W:], r[-W:], na=2, nb=2, d=0, oe_window=W)
    assert full.samples == 6000, "RN, loss and fit use every sample"
    assert_allclose(full.rn_threshold, 2.17 / math.sqrt(6000))
    # the identified closed loop: fitted on the last W samples only, the same fit as on them
    assert_allclose(np.sort_complex(full.poles_identified), np.sort_complex(tail.poles_identified))
    assert OE_WINDOW == 20_000


# --- property: any array gives a result or a DataError, in finite time -------------------------

_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 1.0, -1.0, 1e308, -1e308, 1e-308, 5e-324, math.nan, math.inf]),
)
_arrays = st.integers(0, 120).flatmap(
    lambda n: st.tuples(
        st.lists(_values, min_size=n, max_size=n), st.lists(_values, min_size=n, max_size=n)
    )
)


@pytest.mark.property
@pytest.mark.timeout(300)
@given(
    data=_arrays,
    constant=st.booleans(),
    na=st.integers(0, 6),
    nb=st.integers(0, 4),
    d=st.integers(0, 3),
    coeffs=st.lists(st.floats(-3, 3), min_size=4, max_size=4),
)
def test_validate_returns_a_result_or_a_data_error(
    data: tuple[list[float], list[float]],
    constant: bool,
    na: int,
    nb: int,
    d: int,
    coeffs: list[float],
) -> None:
    y, r = (np.asarray(x, dtype=float) for x in data)
    if constant:
        r = np.ones_like(r)
    ctrl = RST.of([0.8, -0.6], [1.0, -1.0], [0.2])
    A = np.r_[1.0, coeffs[:2]]
    B = delay_numerator(coeffs[2:], 0)
    try:
        v = validate(A, B, ctrl, y, r, na=na, nb=nb, d=d)
    except DataError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(v, ValidationResult)
    assert set(v.verdicts.values()) <= {"pass", "fail"}
    for name in ("rn_max", "fit_percent"):
        value = getattr(v, name)
        if not math.isfinite(value):
            assert v.verdicts["fit" if name == "fit_percent" else "uncorrelation"] == "fail"


@pytest.mark.property
@pytest.mark.timeout(300)
@given(
    data=_arrays,
    nb=st.integers(0, 4),
    nf=st.integers(0, 4),
    nk=st.integers(0, 3),
)
def test_fit_oe_returns_a_fit_or_a_data_error(
    data: tuple[list[float], list[float]], nb: int, nf: int, nk: int
) -> None:
    u, y = (np.asarray(x, dtype=float) for x in data)
    try:
        fit = fit_oe(u, y, nb, nf, nk)
    except DataError as exc:
        assert "\n" not in str(exc)
        return
    assert np.all(np.isfinite(fit.tf.num)) and np.all(np.isfinite(fit.tf.den))
