"""``indirect`` from ``r → u`` and from ``r → (y, u)`` (issue 15, "OE fit of the closed loop r → y
(and r → u)"; Rivera 000_fd42851cc57276d6.txt, "Closed-Loop Identification: Indirect Approach"):
the plant recovered with the known RST from ``u = A T / P · r`` (:func:`direct.identify_indirect`
with ``signals="u"``) or from the two-output fit with one denominator (``signals="yu"``,
:func:`direct.joint_oe`), in the core and through ``clid identify --indirect-signals``."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from clid_ros.core import direct, pem
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.errors import ParameterError
from clid_ros.core.poly import RST, char_poly
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import write_csv

from .rosutil import clid_here

#: SIMUBF (na = nb = 2, d = 0) and a plant with nb != na and a delay under SIMUBF's RST
#: (``A = 1 − 0.7 q⁻¹``, ``B = q⁻²(0.4 + 0.2 q⁻¹)``: na = 1, nb = 2, d = 1; closed-loop poles of
#: radius 0.45–0.84)
PLANTS = {
    "simubf": ({}, [1.0, -1.5, 0.7], [0.0, 1.0, 0.5], 2, 2, 0),
    "delayed": ({"A": [1.0, -0.7], "B": [0.0, 0.0, 0.4, 0.2]}, [1.0, -0.7], [0.0, 0.0, 0.4, 0.2],
                1, 2, 1),
}  # fmt: skip
#: one noisy SIMUBF seed (N = 1024, setpoint, seed 21: outside the seeds the numbers come from):
#: 4 × the root-mean-square error of [a1, a2, b1, b2] over seeds 0–19 of ``yu`` ([0.026 0.032
#: 0.023 0.023]; ``y``'s [0.038 0.035 0.079 0.077], ``u``'s [0.024 0.034 0.022 0.019]), rounded up
YU_TOL = np.array([0.11, 0.13, 0.10, 0.10])


@cache
def _data(plant: str, injection: str, seed: int = 0, clean: bool = True) -> LoopData:
    over: dict = {"plant": dict(PLANTS[plant][0])}
    if clean:
        over["plant"]["cl_error_variance"] = 0.0
    return simulate(build("simubf", seed=seed, samples=1024, injection=injection,
                          overrides=over))  # fmt: skip


def _controller(injection: str) -> RST:
    return build("simubf", injection=injection).predictor_controller


def _fit(plant: str, injection: str, signals: str | None, data: LoopData | None = None,
         **kw: object) -> dict:  # fmt: skip
    _, _, _, na, nb, d = PLANTS[plant]
    return direct.identify_direct(data if data is not None else _data(plant, injection),
                                  "indirect", na=na, nb=nb, d=d,
                                  controller=_controller(injection), injection=injection,
                                  history=1024, indirect_signals=signals,
                                  **kw)  # type: ignore[arg-type]  # fmt: skip


def _truth(plant: str) -> np.ndarray:
    _, A, B, na, nb, d = PLANTS[plant]
    return np.r_[A[1 : na + 1], B[d + 1 : d + 1 + nb]]


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
@pytest.mark.parametrize("plant", list(PLANTS))
@pytest.mark.parametrize("signals", ["u", "yu"])
def test_noise_free_closed_loop_gives_the_plant(plant: str, injection: str, signals: str) -> None:
    """Noise-free closed loop: the plant to 1e-8, from ``r → u`` alone and from both outputs
    (actuator injection: ``T = S``, the numerator of ``r → u`` is ``A S``)."""
    res = _fit(plant, injection, signals)
    _, A, B, _, _, _ = PLANTS[plant]
    np.testing.assert_allclose(res["A"], A, atol=1e-8)
    np.testing.assert_allclose(res["B"], B, atol=1e-8)
    np.testing.assert_allclose(res["theta"], _truth(plant), atol=1e-8)
    assert res["indirect_signals"] == signals
    n_p, _ = direct.closed_loop_orders(_controller(injection), *PLANTS[plant][3:])
    assert res["closed_loop_order_u"] == n_p == res["closed_loop_order"]
    assert res["converged"] and res["converged_u"] and res["passed"]


def _true_fits(plant: str, injection: str) -> tuple[np.ndarray, ...]:
    """The closed loop's monic ``F = P/s0``, ``N = B T/s0``, ``N_u = A T/s0`` (closed form)."""
    _, A, B, _, _, _ = PLANTS[plant]
    ctrl = _controller(injection)
    s0 = float(ctrl.S[0])
    P = char_poly(np.asarray(A), np.asarray(B), ctrl)
    return P / s0, np.convolve(B, ctrl.T) / s0, np.convolve(A, ctrl.T) / s0


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
@pytest.mark.parametrize("plant", list(PLANTS))
def test_reduction_with_a_random_weight_is_exact(plant: str, injection: str) -> None:
    """``reduce_plant`` on the closed-form closed loop with the ``r → u`` rows (alone or after
    the ``r → y`` rows) and a random positive-definite weight: the plant to 1e-12; its system
    is the ``r → y`` system with the ``r → u`` one stacked under it."""
    ctrl = _controller(injection)
    _, _, _, na, nb, d = PLANTS[plant]
    F, N, Nu = _true_fits(plant, injection)
    rng = np.random.default_rng(7)
    for kw in ({"F_u": F, "N_u": Nu}, {"F": F, "N": N, "F_u": F, "N_u": Nu}):
        M, _ = direct._reduction_system(kw.get("F"), kw.get("N"), ctrl, na, nb, d, F_u=F, N_u=Nu)
        X = rng.standard_normal((M.shape[0], M.shape[0]))
        W = X @ X.T + 0.1 * np.eye(M.shape[0])
        x, K = direct.reduce_plant(kw.get("F"), kw.get("N"), ctrl, na, nb, d, W, F_u=F, N_u=Nu)
        np.testing.assert_allclose(x, _truth(plant), atol=1e-12)
        assert K.shape == (na + nb, M.shape[0])
    My, hy = direct._reduction_system(F, N, ctrl, na, nb, d)
    Mu, hu = direct._reduction_system(None, None, ctrl, na, nb, d, F_u=F, N_u=Nu)
    M, h = direct._reduction_system(F, N, ctrl, na, nb, d, F_u=F, N_u=Nu)
    np.testing.assert_array_equal(M, np.vstack([My, Mu]))
    np.testing.assert_array_equal(h, np.r_[hy, hu])
    with pytest.raises(ParameterError, match="r -> y or of r -> u"):
        direct._reduction_system(None, None, ctrl, na, nb, d)


def test_joint_fit_of_noise_free_data_is_the_closed_loop() -> None:
    """``joint_oe`` on noise-free SIMUBF: its ``F``, ``N_y``, ``N_u`` are the closed form's (1e-8),
    and the reduction weighted by a random matrix still gives the plant."""
    data = _data("simubf", "setpoint")
    ctrl = _controller("setpoint")
    n_p, n_num = direct.closed_loop_orders(ctrl, 2, 2, 0)
    _, n_nu = direct.closed_loop_orders_u(ctrl, 2, 2, 0)
    r = data.excitation("setpoint")
    start = pem.oe(np.r_[0.0, data.u], np.r_[r, 0.0], n_nu, n_p, 0)
    jf = direct.joint_oe(data.y, r, data.u, n_p=n_p, n_num=n_num, n_num_u=n_nu, d=0, start=start)
    F, N, Nu = _true_fits("simubf", "setpoint")
    np.testing.assert_allclose(jf.F, F, atol=1e-8)
    np.testing.assert_allclose(jf.N_y, N[: jf.N_y.size], atol=1e-8)
    np.testing.assert_allclose(jf.N_u, Nu, atol=1e-8)
    rng = np.random.default_rng(3)
    M, _ = direct._reduction_system(jf.F, jf.N_y, ctrl, 2, 2, 0, F_u=jf.F, N_u=jf.N_u)
    X = rng.standard_normal(M.shape)
    x, _ = direct.reduce_plant(jf.F, jf.N_y, ctrl, 2, 2, 0, X @ X.T + np.eye(M.shape[0]),
                               F_u=jf.F, N_u=jf.N_u)  # fmt: skip
    np.testing.assert_allclose(x, _truth("simubf"), atol=1e-8)


def test_joint_gradient_against_finite_differences() -> None:
    """``_joint_residuals``' ``Ψ = −∂ε/∂θ`` of both outputs equals central differences (1e-6) at a
    random stable ``θ`` on noisy data."""
    data = _data("simubf", "setpoint", seed=1, clean=False)
    y, u, r = data.y[:300], data.u[:300], data.r[:300]
    uu, rr = np.r_[0.0, u], np.r_[r, 0.0]
    n_p, n_num, n_nu, d = 4, 2, 3, 0
    rng = np.random.default_rng(5)
    theta = np.r_[np.poly([0.5, -0.3, 0.2 + 0.3j, 0.2 - 0.3j]).real[1:],
                  rng.standard_normal(n_num + n_nu)]  # fmt: skip
    _, py, _, pu = direct._joint_residuals(theta, y, r, uu, rr, n_p, n_num, n_nu, d)
    h = 1e-6
    for k in range(theta.size):
        dt = np.zeros(theta.size)
        dt[k] = h
        ey1, _, eu1, _ = direct._joint_residuals(theta + dt, y, r, uu, rr, n_p, n_num, n_nu, d)
        ey0, _, eu0, _ = direct._joint_residuals(theta - dt, y, r, uu, rr, n_p, n_num, n_nu, d)
        np.testing.assert_allclose(-(ey1 - ey0) / (2 * h), py[:, k], atol=1e-6)
        np.testing.assert_allclose(-(eu1 - eu0) / (2 * h), pu[:, k], atol=1e-6)


def test_joint_covariance_against_the_formula_written_out() -> None:
    """``joint_oe_covariance`` is ``H⁻¹ S H⁻¹`` of the weighted two-output criterion: with lag 0
    and the stacked weighted Jacobian ``J = [Ψ_y/√λ_y; Ψ_u/√λ_u]``, ``H = JᵀJ`` and ``S = Σ_t
    g_t g_tᵀ`` with ``g_t`` the sum of both outputs' score at sample ``t`` (1e-12 relative)."""
    data = _data("simubf", "setpoint", seed=2, clean=False)
    ctrl = _controller("setpoint")
    n_p, n_num = direct.closed_loop_orders(ctrl, 2, 2, 0)
    _, n_nu = direct.closed_loop_orders_u(ctrl, 2, 2, 0)
    r = data.excitation("setpoint")
    start = pem.oe(np.r_[0.0, data.u], np.r_[r, 0.0], n_nu, n_p, 0)
    orders = {"n_p": n_p, "n_num": n_num, "n_num_u": n_nu, "d": 0}
    jf = direct.joint_oe(data.y, r, data.u, start=start, **orders)
    cov = direct.joint_oe_covariance(jf, data.y, r, data.u, lag=0, **orders)
    ey, py, eu, pu = direct._joint_residuals(jf.theta, data.y, r, np.r_[0.0, data.u],
                                             np.r_[r, 0.0], n_p, n_num, n_nu, 0)  # fmt: skip
    ly, lu = jf.weights
    J = np.vstack([py / np.sqrt(ly), pu[1:] / np.sqrt(lu)])
    Hi = np.linalg.inv(J.T @ J)
    g = [py[t] * ey[t] / ly + pu[t + 1] * eu[t + 1] / lu for t in range(ey.size)]
    S = sum(np.outer(x, x) for x in g)
    ref = Hi @ S @ Hi
    np.testing.assert_allclose(cov, ref, rtol=1e-9, atol=1e-12 * np.max(np.abs(ref)))


def test_default_is_r_to_y_unchanged() -> None:
    """``signals`` None (the default) and ``"y"`` are the same fit to the last bit; only the
    explicit one names it in the JSON. Non-indirect methods refuse ``indirect_signals``."""
    data = _data("simubf", "setpoint", seed=4, clean=False)
    a = _fit("simubf", "setpoint", None, data)
    b = _fit("simubf", "setpoint", "y", data)
    assert "indirect_signals" not in a and b.pop("indirect_signals") == "y"
    assert a == b
    with pytest.raises(ParameterError, match="indirect: signals must be one of y, u, yu"):
        _fit("simubf", "setpoint", "uy", data)
    with pytest.raises(ParameterError, match="indirect signals are for the indirect method"):
        direct.identify_direct(data, "iv", na=2, nb=2, d=0, controller=None,
                               injection="setpoint", history=1024,
                               indirect_signals="u")  # fmt: skip


def test_noisy_simubf_yu_within_tolerance() -> None:
    """One noisy SIMUBF seed: ``yu`` within :data:`YU_TOL` of the plant, and positive finite
    standard deviations. (The spread over 20 seeds and its ratio to ``theta_std``:
    benchmarks/simubf_table.py.)"""
    data = _data("simubf", "setpoint", seed=21, clean=False)
    res = _fit("simubf", "setpoint", "yu", data)
    err = np.abs(np.array(res["theta"]) - _truth("simubf"))
    assert np.all(err <= YU_TOL), res["theta"]
    assert all(s is not None and 0 < s < 0.2 for s in res["theta_std"])
    assert res["converged"] and res["cost_u"] > 0


def test_prefilter_keeps_noise_free_exactness() -> None:
    lp = ([0.5, 0.5], [1.0])
    for signals in ("u", "yu"):
        res = _fit("simubf", "setpoint", signals, prefilter=lp)
        np.testing.assert_allclose(res["theta"], _truth("simubf"), atol=1e-8)
        assert res["prefilter"] == {"num": [0.5, 0.5], "den": [1.0]}


# ---------------------------------------------------------------------------------------------
# the command line


@pytest.fixture(scope="module")
def noisy_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("indirect_ru") / "simubf_noisy.csv"
    write_csv(path, _data("simubf", "setpoint", seed=3, clean=False))
    return path


def test_command_line_gives_the_cores_numbers(noisy_csv: Path) -> None:
    from clid_ros.io.csvio import read_csv

    core = _fit("simubf", "setpoint", "yu", read_csv(noisy_csv))
    cli = json.loads(clid_here("identify", str(noisy_csv), "--scenario", "simubf", "--algorithm",
                          "indirect", "--indirect-signals", "yu", "--history", "1024",
                          "--json").stdout)  # fmt: skip
    for key in ("theta", "theta_covariance", "validation", "indirect_signals",
                "closed_loop_order_u", "cost_u"):  # fmt: skip
        assert cli[key] == core[key], key


def test_command_line_refuses_the_flag_for_other_methods(noisy_csv: Path) -> None:
    proc = clid_here("identify", str(noisy_csv), "--scenario", "simubf", "--algorithm", "two-stage",
                "--indirect-signals", "u", check=False)  # fmt: skip
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--indirect-signals is for --algorithm indirect" in lines[0]
    assert "Traceback" not in proc.stderr
