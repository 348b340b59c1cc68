"""Tests of clid_ros.core.plants against closed forms, explicit convolutions and seeded draws."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from clid_ros.core.errors import ClidError, ModelError, ParameterError
from clid_ros.core.plants import (
    DiscretePlant,
    NoiseSource,
    PlantCallOrderError,
    dc_gain,
    step_response,
    zoh_discretize,
)

# SIMUBF data-generation plant (Landau, 001_d05c7d16d2c69aac.txt, "File SIMUBF")
A_SIMUBF = [1.0, -1.5, 0.7]
B_SIMUBF = [0.0, 1.0, 0.5]
C_SIMUBF = [1.0, 1.6, 0.9]


def conv_residual(p: list[float] | np.ndarray, x: np.ndarray) -> np.ndarray:
    """``p(q⁻¹) x(t)`` for t = 0..N-1 (zero initial conditions) by explicit convolution."""
    return np.convolve(np.asarray(p, dtype=float), x)[: x.size]


def step_all(plant: DiscretePlant, u: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
    """Open-loop run through the per-sample API (output, then advance)."""
    y = np.empty(u.size)
    for t in range(u.size):
        y[t] = plant.output() if noise is None else plant.output(noise[t])
        plant.advance(float(u[t]))
    return y


def make_plants(seed: int) -> dict[str, DiscretePlant]:
    return {
        "armax": DiscretePlant.armax(A_SIMUBF, B_SIMUBF, C_SIMUBF, 0.3, sigma_u=0.2, seed=seed),
        "oe": DiscretePlant.oe([0, 0, 0.4, 0.2], [1, -0.8], 0.1, sigma_u=0.5, seed=seed),
        "bj": DiscretePlant.box_jenkins(
            [0, 0.5, -0.2], [1, -1.2, 0.45], [1, 0.3], [1, -0.9], 0.2, sigma_u=0.1, seed=seed
        ),
    }


# ----------------------------------------------------------------------------------------------
# noise source
# ----------------------------------------------------------------------------------------------


def test_noise_single_draws_equal_one_vector_draw() -> None:
    n = 257
    rng = np.random.default_rng(11)
    single = np.array([rng.standard_normal() for _ in range(n)])
    assert_array_equal(single, np.random.default_rng(11).standard_normal(n))

    src = NoiseSource(11, channels=2)
    rows = np.array([src.draw() for _ in range(n)])
    block = NoiseSource(11, channels=2).draw_block(n)
    assert_array_equal(rows, block, err_msg="per-sample draws differ from one block draw")
    # documented order: row k = [channel 0, channel 1] of default_rng(seed).standard_normal
    assert_array_equal(block.ravel(), np.random.default_rng(11).standard_normal(2 * n))
    assert src.count == n


def test_noise_seeded_reproducible_and_chunked() -> None:
    a = NoiseSource(5, 2).draw_block(100)
    b = NoiseSource(5, 2).draw_block(100)
    c = NoiseSource(6, 2).draw_block(100)
    assert_array_equal(a, b, err_msg="same seed must give identical noise")
    assert np.max(np.abs(a - c)) > 0.1, "different seeds must give different noise"
    src = NoiseSource(5, 2)
    chunks = np.vstack([src.draw_block(30), src.draw(), src.draw_block(69)])
    assert_array_equal(chunks, a, err_msg="chunked draws differ from one block")
    state = src.state
    nxt = src.draw_block(10)
    src.state = state
    assert_array_equal(src.draw_block(10), nxt, err_msg="restored state must replay the stream")
    src.reset()
    assert_array_equal(src.draw_block(100), a, err_msg="reset must rewind to the seed")


# ----------------------------------------------------------------------------------------------
# discrete plants: defining equations by explicit convolution
# ----------------------------------------------------------------------------------------------


def test_armax_equation_holds_sample_by_sample() -> None:
    rng = np.random.default_rng(1)
    n = 500
    u = rng.standard_normal(n)
    noise = rng.standard_normal((n, 2))
    sigma, sigma_u = 0.3, 0.25
    plant = DiscretePlant.armax(A_SIMUBF, B_SIMUBF, C_SIMUBF, sigma, sigma_u=sigma_u)
    y = step_all(plant, u, noise)
    e, wu = noise[:, 0], noise[:, 1]
    res = (
        conv_residual(A_SIMUBF, y)
        - conv_residual(B_SIMUBF, u + sigma_u * wu)
        - sigma * conv_residual(C_SIMUBF, e)
    )
    assert_allclose(res, 0.0, atol=1e-9, err_msg="A y - B (u + σu wu) - σ C e != 0")


def test_oe_and_bj_equations_hold() -> None:
    rng = np.random.default_rng(2)
    n = 400
    u = rng.standard_normal(n)
    noise = rng.standard_normal((n, 2))
    e, wu = noise[:, 0], noise[:, 1]

    B, F = [0, 0, 0.4, 0.2], [1, -0.8]
    y = DiscretePlant.oe(B, F, 0.1, sigma_u=0.5).simulate(u, noise)
    res = conv_residual(F, y - 0.1 * e) - conv_residual(B, u + 0.5 * wu)
    assert_allclose(res, 0.0, atol=1e-10, err_msg="OE: F (y - σ e) != B (u + σu wu)")

    B, F, C, D = [0, 0.5, -0.2], [1, -1.2, 0.45], [1, 0.3], [1, -0.9]
    y = DiscretePlant.box_jenkins(B, F, C, D, 0.2, sigma_u=0.1).simulate(u, noise)
    res = (
        conv_residual(np.convolve(D, F), y)
        - conv_residual(np.convolve(D, B), u + 0.1 * wu)
        - 0.2 * conv_residual(np.convolve(F, C), e)
    )
    assert_allclose(res, 0.0, atol=1e-10, err_msg="BJ: D F y != D B v + σ F C e")


def test_simubf_impulse_response_recursion() -> None:
    n = 60
    h = np.zeros(n)
    b = {1: 1.0, 2: 0.5}
    for k in range(n):
        h[k] = (
            (1.5 * h[k - 1] if k >= 1 else 0.0)
            - (0.7 * h[k - 2] if k >= 2 else 0.0)
            + b.get(k, 0.0)
        )
    plant = DiscretePlant.armax(A_SIMUBF, B_SIMUBF, C_SIMUBF, 0.0)
    u = np.zeros(n)
    u[0] = 1.0
    assert_allclose(plant.simulate(u), h, rtol=0, atol=1e-12, err_msg="SIMUBF impulse (batch)")
    plant.reset()
    assert_allclose(step_all(plant, u), h, rtol=0, atol=1e-12, err_msg="SIMUBF impulse (step)")


@pytest.mark.parametrize("kind", ["armax", "oe", "bj"])
def test_per_sample_equals_batch(kind: str) -> None:
    rng = np.random.default_rng(3)
    u = rng.standard_normal(700)
    stepped = step_all(make_plants(42)[kind], u)
    batch = make_plants(42)[kind].simulate(u)
    assert_allclose(stepped, batch, rtol=0, atol=1e-12, err_msg=f"{kind}: step != batch")

    noise = rng.standard_normal((700, 2))
    stepped = step_all(make_plants(0)[kind], u, noise)
    batch = make_plants(0)[kind].simulate(u, noise)
    assert_allclose(stepped, batch, rtol=0, atol=1e-12, err_msg=f"{kind}: explicit noise")


@pytest.mark.parametrize("kind", ["armax", "oe", "bj"])
def test_chunked_and_mixed_runs_equal_one_shot(kind: str) -> None:
    u = np.random.default_rng(4).standard_normal(300)
    whole = make_plants(9)[kind].simulate(u)
    plant = make_plants(9)[kind]
    first = plant.simulate(u[:100])
    middle = step_all(plant, u[100:137])
    last = plant.simulate(u[137:])
    assert plant.t == 300
    assert_allclose(np.concatenate([first, middle, last]), whole, rtol=0, atol=1e-12, err_msg=kind)


def test_seeded_reproducibility() -> None:
    u = np.random.default_rng(5).standard_normal(200)
    for kind in ("armax", "oe", "bj"):
        a = make_plants(7)[kind].simulate(u)
        b = make_plants(7)[kind].simulate(u)
        c = make_plants(8)[kind].simulate(u)
        assert_array_equal(a, b, err_msg=f"{kind}: same seed must reproduce")
        assert np.max(np.abs(a - c)) > 1e-3, f"{kind}: different seeds must differ"
    plant = make_plants(7)["armax"]
    a = plant.simulate(u)
    plant.reset()
    assert_array_equal(plant.simulate(u), a, err_msg="reset must replay the same run")


def test_noise_draw_order_e_then_wu() -> None:
    ref = NoiseSource(13, 2).draw_block(50)
    # B = 0: y(t) = σ e(t), so y shows channel 0
    only_e = DiscretePlant([0.0], [1.0], sigma=2.0, sigma_u=1.0, seed=13)
    assert_allclose(only_e.simulate(np.zeros(50)), 2.0 * ref[:, 0], atol=1e-15)
    # B = q^-1, σ = 0: y(t) = σu w_u(t-1), so y shows channel 1 one sample later
    only_wu = DiscretePlant([0.0, 1.0], [1.0], sigma=0.0, sigma_u=3.0, seed=13)
    y = step_all(only_wu, np.zeros(50))
    assert_allclose(y[1:], 3.0 * ref[:-1, 1], atol=1e-15, err_msg="w_u(t) enters with u(t)")
    assert y[0] == 0.0
    # the e sequence does not depend on whether input noise is on
    y_off = DiscretePlant([0.0], [1.0], sigma=1.0, sigma_u=0.0, seed=13).simulate(np.zeros(50))
    assert_allclose(y_off, ref[:, 0], atol=1e-15, err_msg="sigma_u must not shift e draws")


def test_closed_loop_stepping() -> None:
    """A proportional loop u(t) = r - k y(t) stepped with the two-call API, against a recursion."""
    plant = DiscretePlant.oe([0.0, 0.5], [1.0, -0.9])
    k, r, n = 0.4, 1.0, 80
    y = np.empty(n)
    for t in range(n):
        y[t] = plant.output()
        plant.advance(r - k * y[t])
    # y(t) = 0.9 y(t-1) + 0.5 (r - k y(t-1)) = (0.9 - 0.5 k) y(t-1) + 0.5 r
    ref = np.zeros(n)
    for t in range(1, n):
        ref[t] = (0.9 - 0.5 * k) * ref[t - 1] + 0.5 * r
    assert_allclose(y, ref, atol=1e-13)
    assert_allclose(y[-1], 0.5 / (1 - 0.9 + 0.5 * k), rtol=1e-6, err_msg="closed-loop DC gain")


# ----------------------------------------------------------------------------------------------
# zero-order hold with dead time
# ----------------------------------------------------------------------------------------------


def test_zoh_fopdt_integer_delay_closed_form() -> None:
    # Rivera, 000_fd42851cc57276d6.txt "Example 1": e^{-0.1 s}/(s+1) at T = 0.1
    B, A = zoh_discretize([1.0], [1.0, 1.0], 0.1, 0.1)
    a = math.exp(-0.1)
    assert_allclose(B, [0.0, 0.0, 1.0 - a], rtol=0, atol=1e-12, err_msg="FOPDT B")
    assert_allclose(A, [1.0, -a], rtol=0, atol=1e-12, err_msg="FOPDT A")
    # 0.3/0.1 = 2.9999999999999996 in floating point: still three whole samples
    B3, A3 = zoh_discretize([1.0], [1.0, 1.0], 0.1, 0.3)
    assert_allclose(B3, [0.0, 0.0, 0.0, 0.0, 1.0 - a], rtol=0, atol=1e-12, err_msg="τ = 3T")
    assert_allclose(A3, [1.0, -a], rtol=0, atol=1e-12)


def test_zoh_fifth_order_step_and_dc_gain() -> None:
    T = 0.5
    den = np.poly(-np.ones(5))  # (s + 1)^5
    B, A = zoh_discretize([1.0], den, T)
    assert B[0] == 0.0 and len(A) == 6
    assert_allclose(dc_gain(B, A), 1.0, rtol=1e-10, err_msg="(s+1)^-5 DC gain")
    t = np.arange(120) * T
    exact = 1.0 - np.exp(-t) * sum(t**k / math.factorial(k) for k in range(5))
    assert_allclose(step_response(B, A, t.size), exact, rtol=0, atol=1e-10, err_msg="step")
    assert_allclose(np.abs(np.roots(A)), math.exp(-T), rtol=1e-2, err_msg="poles e^{-T}")


def test_zoh_fractional_dead_time() -> None:
    T, tau = 0.1, 0.25
    B, A = zoh_discretize([1.0], [1.0, 1.0], T, tau)
    t = np.arange(100) * T
    exact = np.where(t >= tau, 1.0 - np.exp(-(t - tau)), 0.0)
    assert_allclose(step_response(B, A, t.size), exact, rtol=0, atol=1e-12, err_msg="τ=2.5T")
    assert_allclose(dc_gain(B, A), 1.0, rtol=1e-12)
    # closed form (τ = 2T + τ', τ' = 0.05): Γ0 = 1 - e^{-(T-τ')}, Γ1 = e^{-(T-τ')} - e^{-T}
    g0 = 1.0 - math.exp(-0.05)
    g1 = math.exp(-0.05) - math.exp(-0.1)
    assert_allclose(B, [0, 0, 0, g0, g1], rtol=0, atol=1e-12, err_msg="modified z-transform B")
    assert_allclose(A, [1.0, -math.exp(-0.1)], rtol=0, atol=1e-12)


def test_zoh_second_order_and_feedthrough_with_fractional_delay() -> None:
    T, tau = 0.1, 0.17
    t = np.arange(150) * T
    tp = t - tau
    B, A = zoh_discretize([1.0], [1.0, 3.0, 2.0], T, tau)  # 1/((s+1)(s+2))
    exact = np.where(tp >= 0, 0.5 - np.exp(-tp) + 0.5 * np.exp(-2 * tp), 0.0)
    assert_allclose(step_response(B, A, t.size), exact, rtol=0, atol=1e-12, err_msg="2nd order")
    B, A = zoh_discretize([1.0, 3.0], [1.0, 1.0], T, tau)  # (s+3)/(s+1): feedthrough
    exact = np.where(tp >= 0, 3.0 - 2.0 * np.exp(-tp), 0.0)
    assert_allclose(step_response(B, A, t.size), exact, rtol=0, atol=1e-12, err_msg="biproper")
    assert B[0] == 0.0
    assert_allclose(dc_gain(B, A), 3.0, rtol=1e-12)


def test_zoh_integrator_with_fractional_delay() -> None:
    # 1/s, τ = 0.05 at T = 0.1: ramp t - τ after the delay
    B, A = zoh_discretize([1.0], [1.0, 0.0], 0.1, 0.05)
    t = np.arange(50) * 0.1
    assert_allclose(step_response(B, A, 50), np.maximum(t - 0.05, 0.0), atol=1e-12)
    assert_allclose(A, [1.0, -1.0], atol=1e-15)
    with pytest.raises(ModelError, match="integrator"):
        dc_gain(B, A)


def test_zoh_static_gain_with_delay() -> None:
    B, A = zoh_discretize([2.0], [1.0], 0.1, 0.25)
    assert_allclose(B, [0, 0, 0, 2.0], atol=0)
    assert_allclose(A, [1.0], atol=0)


def test_from_continuous() -> None:
    plant = DiscretePlant.from_continuous([1.0], [1.0, 1.0], 0.1, 0.1, sigma=0.0)
    a = math.exp(-0.1)
    assert_allclose(plant.B, [0.0, 0.0, 1.0 - a], atol=1e-12)
    assert plant.sample_time == 0.1
    y = plant.simulate(np.ones(40))
    t = np.arange(40) * 0.1
    assert_allclose(y, np.where(t >= 0.1, 1 - np.exp(-(t - 0.1)), 0.0), atol=1e-12)
    armax = DiscretePlant.from_continuous(
        [1.0], [1.0, 1.0], 0.1, 0.0, sigma=0.5, C=[1.0, 0.5], D=None, seed=3
    )
    assert_allclose(armax.D, armax.A, err_msg="D=None must use the sampled A")
    with pytest.raises(ModelError, match=r"B\[0\] must be 0"):
        DiscretePlant.from_continuous([1.0, 3.0], [1.0, 1.0], 0.1)  # feedthrough, no delay


# ----------------------------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------------------------


def test_bad_models_rejected() -> None:
    with pytest.raises(ModelError, match="A must be monic"):
        DiscretePlant([0.0, 1.0], [2.0, -1.0])
    with pytest.raises(
        ModelError, match=r"B\[0\] must be 0: the plant must have at least one sample of delay"
    ):
        DiscretePlant([0.5, 1.0], [1.0, -0.5])
    with pytest.raises(ModelError, match="B: coefficients must be finite"):
        DiscretePlant([0.0, math.nan], [1.0, -0.5])
    with pytest.raises(ModelError, match="A: coefficients must be finite"):
        DiscretePlant([0.0, 1.0], [1.0, math.inf])
    with pytest.raises(ModelError, match="C must be monic"):
        DiscretePlant.armax(A_SIMUBF, B_SIMUBF, [0.5, 1.0])
    with pytest.raises(ModelError, match="F must be monic"):
        DiscretePlant.oe([0.0, 1.0], [3.0])
    with pytest.raises(ModelError, match="D: coefficients must be finite"):
        DiscretePlant.box_jenkins([0, 1], [1], [1], [1, math.nan])
    with pytest.raises(ModelError, match="proper"):
        zoh_discretize([1.0, 0.0, 0.0], [1.0, 1.0], 0.1)
    with pytest.raises(ModelError, match="num_s"):
        zoh_discretize([math.nan], [1.0, 1.0], 0.1)


def test_bad_settings_rejected() -> None:
    with pytest.raises(ParameterError, match="sigma must be"):
        DiscretePlant.armax(A_SIMUBF, B_SIMUBF, C_SIMUBF, -0.1)
    with pytest.raises(ParameterError, match="sigma_u must be"):
        DiscretePlant.oe([0, 1], [1], 0.1, sigma_u=math.nan)
    with pytest.raises(ParameterError, match="seed"):
        DiscretePlant.oe([0, 1], [1], seed=-1)
    with pytest.raises(ParameterError, match="sample_time"):
        zoh_discretize([1.0], [1.0, 1.0], 0.0)
    with pytest.raises(ParameterError, match="sample_time"):
        zoh_discretize([1.0], [1.0, 1.0], -0.1)
    with pytest.raises(ParameterError, match="sample_time"):
        DiscretePlant([0, 1], [1], sample_time=math.inf)
    with pytest.raises(ParameterError, match="dead_time"):
        zoh_discretize([1.0], [1.0, 1.0], 0.1, -0.01)
    with pytest.raises(ParameterError, match="channels"):
        NoiseSource(0, channels=0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_u_raises_and_does_not_poison_state(bad: float) -> None:
    u = np.random.default_rng(6).standard_normal(30)
    ref = make_plants(1)["armax"].simulate(u)
    plant = make_plants(1)["armax"]
    y = np.empty(30)
    for t in range(30):
        y[t] = plant.output()
        if t == 10:
            with pytest.raises(ParameterError, match="u must be finite"):
                plant.advance(bad)
        plant.advance(float(u[t]))
    assert_allclose(y, ref, rtol=0, atol=1e-12, err_msg="a rejected u must leave the state")
    with pytest.raises(ParameterError, match="u must be finite"):
        make_plants(1)["oe"].simulate(np.array([0.0, bad]))


def test_call_order_and_noise_shape_enforced() -> None:
    plant = DiscretePlant.oe([0, 1], [1, -0.5], 0.1)
    with pytest.raises(PlantCallOrderError, match="advance"):
        plant.advance(0.0)
    plant.output()
    with pytest.raises(PlantCallOrderError, match="twice"):
        plant.output()
    with pytest.raises(PlantCallOrderError):
        plant.simulate(np.zeros(3))
    assert issubclass(PlantCallOrderError, ClidError)
    plant.advance(1.0)
    with pytest.raises(ParameterError, match="noise must have shape"):
        plant.output([0.1])
    with pytest.raises(ParameterError, match="noise must be finite"):
        plant.output([math.nan, 0.0])
    with pytest.raises(ParameterError, match="noise must have shape"):
        plant.simulate(np.zeros(4), np.zeros((4, 1)))
    assert plant.t == 1
