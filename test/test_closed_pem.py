"""``clid identify --algorithm indirect|two-stage|iv``: the closed-loop approaches on the external
excitation (issue 15; Rivera 000_fd42851cc57276d6.txt, Landau 001_d05c7d16d2c69aac.txt), in the
core (:mod:`clid_ros.core.direct`) and through the command line."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from clid_ros.core import pem
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.direct import (
    CLOSED_LOOP_METHODS,
    closed_loop_orders,
    identify_direct,
    recover_plant,
    reduce_plant,
)
from clid_ros.core.errors import ParameterError
from clid_ros.core.poly import RST, char_poly
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import write_csv

from .rosutil import clid_here

A_TRUE = [1.0, -1.5, 0.7]  # simubf
B_TRUE = [0.0, 1.0, 0.5]
TRUE_THETA = np.array([-1.5, 0.7, 1.0, 0.5])  # a1, a2, b1, b2
CLEAN = {"plant": {"cl_error_variance": 0.0}}

#: noisy simubf (2048 samples, setpoint PRBS): 4 × the root-mean-square error of [a1, a2, b1, b2]
#: over seeds 0–19 (indirect [0.035 0.031 0.055 0.078], two-stage [0.047 0.040 0.092 0.128],
#: iv [0.044 0.037 0.064 0.116]; the largest of the 20 errors is 2–2.8 × the rms), rounded up.
#: All three are consistent; two-stage and iv, with the variance of an OE fed only the
#: excitation's part of u, are the less efficient (for comparison: armax, simubf's own
#: structure, rms [0.018 0.017 0.009 0.003]; the direct OE is biased, b1 off by 1.08).
NOISY_TOL = {
    "indirect": np.array([0.15, 0.13, 0.22, 0.32]),
    "two-stage": np.array([0.19, 0.16, 0.37, 0.52]),
    "iv": np.array([0.18, 0.15, 0.26, 0.47]),
}


@cache
def _data(seed: int, clean: bool, injection: str = "setpoint") -> LoopData:
    over = CLEAN if clean else None
    return simulate(build("simubf", seed=seed, samples=2048, injection=injection,
                          overrides=over))  # fmt: skip


def _controller(injection: str = "setpoint") -> RST:
    return build("simubf", injection=injection).predictor_controller


def _fit(method: str, data: LoopData, injection: str = "setpoint", **kw: object) -> dict:
    ctrl = kw.pop("controller", _controller(injection))
    orders = {"na": 2, "nb": 2, "d": 0, **kw}
    return identify_direct(data, method, controller=ctrl, injection=injection,  # type: ignore[arg-type]
                           history=1024, **orders)  # type: ignore[arg-type]  # fmt: skip


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("method", CLOSED_LOOP_METHODS)
def test_noise_free_closed_loop_gives_the_plant(method: str, seed: int) -> None:
    res = _fit(method, _data(seed, True))
    assert res["algorithm"] == method
    np.testing.assert_allclose(res["A"], A_TRUE, atol=1e-8)
    np.testing.assert_allclose(res["B"], B_TRUE, atol=1e-8)
    assert res["C"] == [1.0] and res["D"] == [1.0] and res["nc"] == 0 and res["nd"] == 0
    assert res["passed"]


@pytest.mark.parametrize("method", CLOSED_LOOP_METHODS)
def test_actuator_injection_noise_free(method: str) -> None:
    """Excitation at the plant input: ``T = S``, a polynomial, in the indirect recovery."""
    res = _fit(method, _data(0, True, "actuator"), "actuator")
    np.testing.assert_allclose(res["A"], A_TRUE, atol=1e-8)
    np.testing.assert_allclose(res["B"], B_TRUE, atol=1e-8)


def test_indirect_recovery_is_exact_division_for_the_shipped_rst() -> None:
    """The closed loop of the true plant, ``B T / P``, divides exactly (remainders 0 to
    rounding), and the least-squares reduction at the plant's orders gives the same plant."""
    ctrl = _controller()
    P = char_poly(A_TRUE, B_TRUE, ctrl)
    N = np.convolve(B_TRUE, ctrl.T)
    rec = recover_plant(P / P[0], N / P[0], ctrl)
    np.testing.assert_allclose(rec.A[:3], A_TRUE, atol=1e-12)
    np.testing.assert_allclose(rec.B[:3], B_TRUE, atol=1e-12)
    assert rec.remainder_A < 1e-12 and rec.remainder_B < 1e-12
    x, _ = reduce_plant(P / P[0], N / P[0], ctrl, 2, 2, 0)
    np.testing.assert_allclose(x, TRUE_THETA, atol=1e-12)
    assert closed_loop_orders(ctrl, 2, 2, 0) == (4, 2)
    # from the closed-loop OE of noise-free data: the same to the fit's accuracy
    data = _data(0, True)
    cl = pem.oe(data.y, data.excitation("setpoint"), 2, 4, 0)
    rec = recover_plant(cl.A, cl.B, ctrl)
    np.testing.assert_allclose(rec.A, A_TRUE, atol=1e-8)
    assert rec.remainder_A < 1e-8


def test_reduction_below_the_plant_order_is_the_least_squares_fit() -> None:
    """na = nb = 1 on the true closed loop: the residual of ``M x = h`` is orthogonal to ``M``."""
    from clid_ros.core.direct import _reduction_system

    ctrl = _controller()
    P = char_poly(A_TRUE, B_TRUE, ctrl)
    N = np.convolve(B_TRUE, ctrl.T)
    x, _ = reduce_plant(P, N, ctrl, 1, 1, 0)
    M, h = _reduction_system(P, N, ctrl, 1, 1, 0)
    ref, *_ = np.linalg.lstsq(M, h, rcond=None)
    np.testing.assert_allclose(x, ref, atol=1e-12)


@pytest.mark.parametrize("method", CLOSED_LOOP_METHODS)
def test_noisy_simubf_within_tolerance(method: str) -> None:
    for seed in (21, 22):  # outside the seeds the tolerance was taken from
        res = _fit(method, _data(seed, False))
        err = np.abs(np.array(res["theta"]) - TRUE_THETA)
        assert np.all(err <= NOISY_TOL[method]), (seed, res["theta"])
        assert res["converged"]
        assert all(s is not None and s > 0 for s in res["theta_std"])


def test_same_keys_as_the_direct_methods() -> None:
    data = _data(0, False)
    ref = set(_fit("oe", data))
    for method in CLOSED_LOOP_METHODS:
        extra = {"closed_loop_order"} if method == "indirect" else set()
        assert set(_fit(method, data)) == ref | extra, method


def test_refusals_are_one_line_errors() -> None:
    data = _data(0, True)
    with pytest.raises(ParameterError, match="indirect: the controller is needed"):
        _fit("indirect", data, controller=None)
    for bad, name in (({"nb": 0}, "nb"), ({"d": -1}, "d"), ({"na": 1.5}, "na")):
        for method in CLOSED_LOOP_METHODS:
            with pytest.raises(ParameterError, match=f"{method}: {name} must be an integer"):
                _fit(method, data, **bad)
    # two-stage and iv need no controller for the fit (no validation then)
    res = _fit("iv", data, controller=None)
    np.testing.assert_allclose(res["B"], B_TRUE, atol=1e-8)
    assert res["validation"] is None and res["controller"] is None


# ---------------------------------------------------------------------------------------------
# the command line


@pytest.fixture(scope="module")
def noisy_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("closed_pem") / "simubf_noisy.csv"
    write_csv(path, _data(3, False))
    return path


@pytest.mark.parametrize("method", CLOSED_LOOP_METHODS)
def test_command_line_gives_the_cores_numbers(noisy_csv: Path, method: str) -> None:
    from clid_ros.io.csvio import read_csv

    core = _fit(method, read_csv(noisy_csv))
    cli = json.loads(clid_here("identify", str(noisy_csv), "--scenario", "simubf", "--algorithm",
                          method, "--history", "1024", "--json").stdout)  # fmt: skip
    assert cli["algorithm"] == method
    assert cli["theta"] == core["theta"]
    assert cli["theta_covariance"] == core["theta_covariance"]
    assert cli["validation"] == core["validation"]


@pytest.mark.parametrize(("args", "message"), [
    (["--algorithm", "indirect", "--na", "2", "--nb", "2", "--d", "0"], "controller is unknown"),
    (["--scenario", "simubf", "--algorithm", "iv", "--nb", "0"], "iv: nb must be an integer"),
    (["--scenario", "simubf", "--algorithm", "two-stage", "--nd", "1"], "estimates no noise"),
])  # fmt: skip
def test_command_line_refusals(noisy_csv: Path, args: list[str], message: str) -> None:
    proc = clid_here("identify", str(noisy_csv), *args, check=False)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("method", CLOSED_LOOP_METHODS)
def test_prefilter_is_recorded_and_keeps_noise_free_exactness(method: str) -> None:
    """``L = (1 + q⁻¹)/2`` on the OE fits (indirect: ``r, y``; two-stage, iv: ``û, y``): the same
    plant on noise-free data, a different fit on noisy data."""
    lp = ([0.5, 0.5], [1.0])
    res = _fit(method, _data(0, True), prefilter=lp)
    assert res["prefilter"] == {"num": [0.5, 0.5], "den": [1.0]}
    np.testing.assert_allclose(res["theta"], TRUE_THETA, atol=1e-8)
    noisy = _data(0, False)
    assert _fit(method, noisy, prefilter=lp)["theta"] != _fit(method, noisy)["theta"]


def test_reported_std_is_the_spread_of_the_estimates() -> None:
    """Two-stage and IV over 30 noisy SIMUBF seeds (N = 2048): the spread of each estimated
    parameter is 0.75–1.4 × the mean ``theta_std`` reported (the std of a 30-sample standard
    deviation is 13 %: the band is about ±2.5 of it). The second stage's own white-noise
    ``σ̂² H₂₂⁻¹`` (stage 1's uncertainty and the coloured disturbance left out, as before)
    understates the spread of a1 and a2 more than 1.5 times."""
    from scipy.signal import lfilter

    from clid_ros.core import pem
    from clid_ros.core.direct import sensitivity_fit, stage1_order

    for method in ("two-stage", "iv"):
        theta, std, naive = [], [], []
        for seed in range(30):
            data = _data(seed, False)
            res = _fit(method, data)
            theta.append(res["theta"])
            std.append(res["theta_std"])
            if seed < 10:
                m1, _, _ = sensitivity_fit(data.r, data.u, method, order=stage1_order(2, 2, 0))
                m2 = pem.oe(data.y, lfilter(m1.B[1:], m1.A, data.r), 2, 2, 0)
                naive.append(np.sqrt(np.diag(m2.covariance)))
        ratio = np.std(theta, axis=0, ddof=1) / np.mean(std, axis=0)
        assert np.all((ratio > 0.75) & (ratio < 1.4)), (method, ratio)
        naive_ratio = np.std(theta, axis=0, ddof=1) / np.mean(naive, axis=0)
        assert np.all(naive_ratio[:2] > 1.5), (method, naive_ratio)


def test_hac_scores_against_direct_sums() -> None:
    """:func:`pem.hac_scores` equals the Bartlett-weighted double sum written out (1e-12); lag 0
    is ``gᵀg``; ``robust_covariance`` of an OE on white noise (open loop) is its ``σ̂² H⁻¹``
    within 10 % on the diagonal (N = 20000)."""
    from clid_ros.core import pem

    rng = np.random.default_rng(3)
    g = rng.standard_normal((50, 3))
    lag = 4
    ref = np.zeros((3, 3))
    for t in range(50):
        for s in range(50):
            if abs(t - s) <= lag:
                ref += (1 - abs(t - s) / (lag + 1)) * np.outer(g[t], g[s])
    np.testing.assert_allclose(pem.hac_scores(g, lag), ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pem.hac_scores(g, 0), g.T @ g, rtol=0, atol=1e-12)
    from scipy.signal import lfilter

    u = rng.standard_normal(20000)
    y = lfilter([0.0, 1.0, 0.5], [1.0, -1.5, 0.7], u) + 0.3 * rng.standard_normal(u.size)
    m = pem.oe(y, u, 2, 2, 0)
    ratio = np.diag(pem.robust_covariance(m, y, u)) / np.diag(m.covariance)
    assert np.all(np.abs(ratio - 1.0) < 0.1), ratio


#: fopdt_mpc (seed 000's Example 2: e^{-0.1s}/(s+1) at T = 0.1 under a DMC, N = 420): the
#: exact discretisation, a = −e^{−0.1}, b = 1 − e^{−0.1}, one sample of delay
FOPDT_TRUE = np.array([-np.exp(-0.1), 1.0 - np.exp(-0.1)])


@pytest.mark.parametrize("method", ["armax", "oe", "bj", "two-stage", "iv"])
def test_noisy_fopdt_mpc_within_tolerance(method: str) -> None:
    """A second plant and controller: over seeds 0–11 every consistent method's a and b spread
    ±0.001 around the truth (mean within 0.0005); tolerance 0.006 (about 5 σ) on seeds 21–23,
    with the controller knowledge each needs (none for the fit). ARX, the wrong noise model,
    is biased by more than 0.01 in a (−0.892 for −0.905) on the same data."""
    for seed in (21, 22, 23):
        setup = build("fopdt_mpc", seed=seed)
        data = simulate(setup)
        res = identify_direct(data, method, na=1, nb=1, d=1, controller=None,
                              injection="setpoint", history=420, nc=1)  # fmt: skip
        err = np.abs(np.array(res["theta"][:2]) - FOPDT_TRUE)
        assert np.all(err < 0.006), (seed, res["theta"])
        if method == "armax":
            arx = identify_direct(data, "arx", na=1, nb=1, d=1, controller=None,
                                  injection="setpoint", history=420)  # fmt: skip
            assert abs(arx["theta"][0] - FOPDT_TRUE[0]) > 0.01, arx["theta"]
