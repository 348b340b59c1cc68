"""The recursive prediction-error forms of the direct approach (issue 15): RELS, RML (ARMAX) and
ROE (output error) on the estimators' PAA (clid_ros.core.kernels).

References: an independent time-indexed numpy implementation of the equations in the kernel's
docstring (Ljung & Söderström 1983, "Theory and Practice of Recursive Identification"; Landau,
Lozano & M'Saad 1997, "Adaptive Control"); the true plant on noise-free data; the batch
prediction-error optimum of :mod:`clid_ros.core.pem` on noisy data (tolerances from measurements,
stated at each test); Landau's open-loop output-error algorithm (001_d05c7d16d2c69aac.txt, "An
interesting connection CL/OL": CLOE with ``R = 0, S = T = 1``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from scipy.signal import lfilter

from clid_ros.core import pem
from clid_ros.core.closedloop import simulate
from clid_ros.core.errors import DataError
from clid_ros.core.estimators import (
    ALGORITHMS,
    DEFAULT_FILTER_AFTER,
    Estimator,
    EstimatorConfig,
    GainSchedule,
)
from clid_ros.core.scenarios import build

from .rosutil import clid, clid_here
from .test_estimators import (
    A_TRUE,
    B_TRUE,
    OPEN_LOOP,
    SIMUBF_RST,
    THETA_TRUE,
    _at,
    _paa_step,
    _strictly_stable,
    closed_loop_lfilter,
    reference_oe,
)

RECURSIVE = ("rels", "rml", "roe")
#: ARMAX noise polynomial of the open-loop tests: 1/C − 1/2 is strictly positive real
#: (min Re = 0.088), RELS's convergence condition (001_d05c7d16d2c69aac.txt, "X-CLOE
#: Properties": "like in open loop for ELS")
C_OL = np.array([1.0, -0.5, 0.2])
N = 4000


def open_loop(seed: int, sigma: float, C: np.ndarray = C_OL) -> tuple[np.ndarray, np.ndarray]:
    """``A y = B u + C e`` with SIMUBF's A, B, a ±1 random input, white e of std ``sigma``."""
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(N))
    e = sigma * rng.standard_normal(N)
    return lfilter(B_TRUE, A_TRUE, u) + lfilter(C, A_TRUE, e), u


def reference_recursive(
    alg: str, y: np.ndarray, u: np.ndarray, na: int, nb: int, nc: int, d: int, *,
    fin: float = 1000.0, filter_after: int = 0, lam1: float = 1.0, lam0: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """RELS / RML / ROE as the kernel's docstring states them, time-indexed, standard-form F.

    ``φ(t) = [−y(t) …, u(t−d) …, ε(t) …]`` (ROE: ``−ŷ(t) …`` and no ε), ``ε(t) = y(t) − ŷ(t)``
    (0 where not finite), ``ŷ(t) = θ̂ᵀ(t)φ(t−1)`` (ROE: ŷ(t−1) where not finite); RML's
    ``Φ(t) = φ(t) − Σ ĉ_i Φ(t−i)`` with the latest Schur-stable Ĉ (np.roots) after
    ``filter_after`` updates (non-finite Φ entries enter the filter's past as 0), else ``Φ = φ``.
    No update where ``y(t)`` or ``φ(t−1)`` is not finite. Gain schedule ``λ1(t) = λ0 λ1(t−1) +
    1 − λ0``, ``trace F`` capped at ``trace F0`` (the documented ceiling).
    """
    nc = nc if alg != "roe" else 0
    n = na + nb + nc
    theta = np.zeros(n)
    F = fin * np.eye(n)
    yhat = np.zeros(y.size)
    eps = np.zeros(y.size)
    phis = np.zeros((y.size, n))
    Phis = np.zeros((y.size, n))
    thetas = np.zeros((y.size, n))
    Cf: np.ndarray | None = None
    updates = 0
    for t in range(y.size):
        if t > 0 and np.isfinite(y[t]) and np.all(np.isfinite(phis[t - 1])):
            theta, F = _paa_step(theta, F, Phis[t - 1], y[t] - theta @ phis[t - 1], lam1, 1.0)
            if np.trace(F) > n * fin:
                F = F * (n * fin / np.trace(F))
            lam1 = lam0 * lam1 + 1.0 - lam0
            updates += 1
        if t > 0:
            yhat[t] = theta @ phis[t - 1]
            if alg == "roe" and not np.isfinite(yhat[t]):
                yhat[t] = yhat[t - 1]
        e = y[t] - yhat[t]
        eps[t] = e if np.isfinite(e) else 0.0
        src = yhat if alg == "roe" else y
        phis[t, :na] = [-_at(src, t - i) for i in range(na)]
        phis[t, na : na + nb] = [_at(u, t - d - i) for i in range(nb)]
        phis[t, na + nb :] = [_at(eps, t - i) for i in range(nc)]
        if alg == "rml" and updates >= filter_after:
            cand = np.concatenate([[1.0], theta[na + nb :]])
            if _strictly_stable(cand):
                Cf = cand
        if Cf is not None:
            past = np.where(np.isfinite(Phis), Phis, 0.0)
            Phis[t] = phis[t] - sum(Cf[i] * _at(past, t - i) for i in range(1, nc + 1))
        else:
            Phis[t] = phis[t]
        thetas[t] = theta
    return thetas, yhat


# ----------------------------------------------------------------------------------------------
# the equations
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alg", RECURSIVE)
@pytest.mark.parametrize(("na", "nb", "nc", "d"), [(2, 2, 2, 0), (1, 2, 1, 2), (2, 1, 0, 1)])
def test_kernel_equals_reference_implementation(
    alg: str, na: int, nb: int, nc: int, d: int
) -> None:
    """θ̂(t) of the kernel = the independent implementation, every sample, to 1e-8 (rounding
    of the UD-factored F against the standard form over 1500 samples), NaN samples included."""
    y, u = open_loop(11, 0.3)
    y, u = y[:1500].copy(), u[:1500].copy()
    y[[300, 301, 900]] = np.nan
    u[600] = np.nan
    cfg = EstimatorConfig(alg, na, nb, d, nc=nc)
    traj = Estimator(cfg).run(y, np.zeros(y.size), u)
    sch = cfg.schedule
    ref, ref_yhat = reference_recursive(alg, y, u, na, nb, nc, d, filter_after=cfg.filter_after_eff,
                                        lam1=sch.lam1, lam0=sch.lam0)  # fmt: skip
    assert_allclose(traj.theta, ref, rtol=0, atol=1e-8, err_msg=f"{alg}: θ̂ != reference")
    assert_allclose(traj.yhat, ref_yhat, rtol=0, atol=1e-8, err_msg=f"{alg}: ŷ != reference")


@pytest.mark.parametrize("d", [0, 2])
def test_roe_is_landaus_open_loop_output_error(d: int) -> None:
    """ROE on (y, u) = CLOE with ``R = 0, S = T = 1`` driven by r = u (001_d05c7d16d2c69aac.txt,
    "An interesting connection CL/OL") to the bit, and = Landau's open-loop output-error
    algorithm (test_estimators.reference_oe) to 1e-9."""
    y, u = open_loop(4, 0.2)
    y, u = y[:2000], u[:2000]
    roe = Estimator(EstimatorConfig("roe", 2, 2, d)).run(y, np.zeros(y.size), u)
    cloe = Estimator(EstimatorConfig("cloe", 2, 2, d), OPEN_LOOP).run(y, u)
    assert_array_equal(roe.theta, cloe.theta)
    assert_array_equal(roe.yhat, cloe.yhat)
    ref, _ = reference_oe(y, u, 2, 2, d, 1000.0)
    assert_allclose(roe.theta, ref, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------------------------
# noise-free data: the plant
# ----------------------------------------------------------------------------------------------

#: max |θ̂ − θ| over a1, a2, b1, b2 after N = 4000 samples (default schedules, F0 = 1000 I),
#: measured worst over seeds 0…9: open loop rels/rml 8.6e-8, roe 5.2e-5; SIMUBF closed loop
#: rels/rml 8.2e-6, roe 3.5e-3 (with a decreasing gain the error falls like 1/N: rels 5.1e-7
#: at N = 2000, 2.1e-7 at N = 5000 on seed 1). Tolerances: 10× or more of those.
NOISE_FREE_TOL = {"open": {"rels": 3e-6, "rml": 3e-6, "roe": 5e-4},
                  "closed": {"rels": 3e-4, "rml": 3e-4, "roe": 3e-2}}  # fmt: skip


@pytest.mark.parametrize("alg", RECURSIVE)
@pytest.mark.parametrize("loop", ["open", "closed"])
def test_noise_free_data_give_the_plant(alg: str, loop: str) -> None:
    """A and B of SIMUBF's plant from noise-free data, open loop and in SIMUBF's loop (the
    measured u; the controller is not given). C is not determined by noise-free data (ε → 0):
    the noisy tests below check it."""
    rng = np.random.default_rng(3)
    if loop == "open":
        u = np.sign(rng.standard_normal(N))
        y = lfilter(B_TRUE, A_TRUE, u)
    else:
        r = np.sign(rng.standard_normal(N))
        y, u = closed_loop_lfilter(r, np.zeros(N), A_TRUE, B_TRUE, C_OL, SIMUBF_RST)
    est = Estimator(EstimatorConfig(alg, 2, 2, 0))
    est.run(y, np.zeros(N), u, record=False)
    err = np.max(np.abs(est.theta[:4] - THETA_TRUE))
    assert err < NOISE_FREE_TOL[loop][alg], f"{alg} {loop} loop: |θ̂ − θ| = {err:.2e}"
    assert est.counters()["updates"] == N - 1


# ----------------------------------------------------------------------------------------------
# noisy open-loop data: the batch prediction-error optimum
# ----------------------------------------------------------------------------------------------

SEEDS = range(5)
#: max over the 6 parameters of |θ̂_rec − θ̂_pem| / σ_pem (σ_pem: pem's standard deviations), on
#: A y = B u + C e with C = C_OL, σ_e = 0.3, N = 4000, default schedules (variable forgetting,
#: chosen on SIMUBF's closed loop); measured worst over seeds 0…19: RELS 4.33, RML 0.92 (with a
#: decreasing gain 2.09 and 0.46). Max |ĉ − c|: RELS 0.050, RML 0.033, pem 0.030.
PEM_SIGMAS = {"rels": 6.0, "rml": 1.5}
C_TOL = 0.07


@pytest.mark.parametrize("alg", ["rels", "rml"])
def test_rels_and_rml_agree_with_batch_armax(alg: str) -> None:
    assert DEFAULT_FILTER_AFTER["rml"] == 50
    for seed in SEEDS:
        y, u = open_loop(seed, 0.3)
        ref = pem.armax(y, u, 2, 2, 2, 0)
        sd = np.sqrt(np.diag(ref.covariance))
        est = Estimator(EstimatorConfig(alg, 2, 2, 0))
        est.run(y, np.zeros(N), u, record=False)
        dist = np.max(np.abs(est.theta - ref.theta) / sd)
        assert dist < PEM_SIGMAS[alg], f"{alg} seed {seed}: {dist:.2f} σ from batch ARMAX"
        m = est.model()
        assert m.C is not None
        assert_allclose(m.C, C_OL, rtol=0, atol=C_TOL, err_msg=f"{alg} seed {seed}: C")
        assert est.parameter_names() == ["a1", "a2", "b1", "b2", "c1", "c2"]


def test_roe_agrees_with_batch_oe() -> None:
    """ROE on output-error data ``y = B/A u + e`` (σ_e = 0.3, N = 4000): unbiased but not
    efficient — over seeds 0…19 its spread around the batch OE optimum is 0.006 (a1, a2), 0.002
    (b1), 0.016 (b2), up to 19 of pem's σ (≈ 0.001 for a1, a2): the tolerance is absolute, 0.05
    (3× that spread; measured worst 0.034, on b2, over the 20 seeds)."""
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        u = np.sign(rng.standard_normal(N))
        y = lfilter(B_TRUE, A_TRUE, u) + 0.3 * rng.standard_normal(N)
        ref = pem.oe(y, u, 2, 2, 0)
        est = Estimator(EstimatorConfig("roe", 2, 2, 0))
        est.run(y, np.zeros(N), u, record=False)
        assert_allclose(est.theta, ref.theta, rtol=0, atol=0.05, err_msg=f"roe seed {seed}")
        assert est.model().C is None


def test_simubf_closed_loop_direct_rml_agrees_with_batch_armax_rels_and_roe_do_not() -> None:
    """Direct identification on SIMUBF's noisy closed loop (C = 1 + 1.6q⁻¹ + 0.9q⁻², 1/C not
    positive real; N = 4096), against the batch ARMAX optimum on the same y, u: RML within 2 of
    pem's σ (measured worst 0.82 over seeds 0…9; 3.6 with a decreasing gain), RELS further, by
    more than 2 σ and twice RML's distance (2.9…27 σ, at least 4.4× RML's: its positive-real
    condition fails), ROE by more than 50 σ (192…210: the noise is correlated with u in closed
    loop) — 001_d05c7d16d2c69aac.txt, "Identification in closed loop – direct approach": "for
    theoretical reasons one prefers OL alg. for ARMAX (pred. error)"."""
    for seed in range(3):
        data = simulate(build("simubf", seed=seed, samples=4096))
        ref = pem.armax(data.y, data.u, 2, 2, 2, 0)
        sd = np.sqrt(np.diag(ref.covariance))
        dist = {}
        for alg in RECURSIVE:
            est = Estimator(EstimatorConfig(alg, 2, 2, 0))
            est.run(data.y, data.r, data.u, record=False)
            k = est.n_theta
            dist[alg] = np.max(np.abs(est.theta - ref.theta[:k]) / sd[:k])
        assert dist["rml"] < 2.0 < dist["rels"], (seed, dist)
        assert dist["rels"] > 2 * dist["rml"] and dist["roe"] > 50.0, (seed, dist)


# ----------------------------------------------------------------------------------------------
# API, bad input
# ----------------------------------------------------------------------------------------------


def test_names_and_no_controller_needed() -> None:
    for alg in RECURSIVE:
        assert alg in ALGORITHMS
        est = Estimator(EstimatorConfig(alg, 2, 2, 1, nc=1))  # no controller
        with pytest.raises(DataError, match=f"{alg} needs the measured plant input u"):
            est.run(np.zeros(10), np.zeros(10))
    assert Estimator(EstimatorConfig("rels", 2, 2, 1, nc=1)).n_theta == 5
    assert Estimator(EstimatorConfig("rml", 3, 2, 0)).parameter_names()[-3:] == ["c1", "c2", "c3"]
    assert Estimator(EstimatorConfig("roe", 2, 2, 0, nc=3)).n_theta == 4


@pytest.mark.parametrize("alg", RECURSIVE)
@pytest.mark.parametrize(("where", "d"), [("y", 0), ("u", 0), ("u", 1), ("y", 2)])
def test_nonfinite_samples_skip_exactly_the_updates_they_enter(
    alg: str, where: str, d: int
) -> None:
    """As RLS (test_estimators.test_rls_skips_exactly_the_samples_whose_regressor_is_not_finite):
    the update at t uses y(t) and φ(t−1). RELS/RML: a bad y(t0) skips t0 … t0 + na (their ε is
    taken as 0, so the residual history stays finite); ROE: only t0 (its regressor holds ŷ, not
    y); a bad u(t0) skips t0 + d + 1 … t0 + d + nb for all three. Afterwards every update is
    made again and θ̂ stays finite."""
    na, nb, T, t0 = 2, 3, 600, 100
    y, u = open_loop(8, 0.05)
    y, u = y[:T].copy(), u[:T].copy()
    (y if where == "y" else u)[t0] = np.nan
    est = Estimator(EstimatorConfig(alg, na, nb, d, nc=2))
    traj = est.run(y, np.zeros(T), u)
    if where == "y":
        expected = [t0] if alg == "roe" else [t0 + i for i in range(na + 1)]
    else:
        expected = [t0 + d + 1 + i for i in range(nb)]
    skipped = np.flatnonzero(np.isnan(traj.eps0[1:])) + 1
    assert_array_equal(skipped, expected, err_msg=f"{alg}: NaN {where}({t0}), d={d}")
    assert est.counters()["skipped_nonfinite_y"] == len(expected)
    assert est.counters()["updates"] == T - 1 - len(expected)
    assert np.all(np.isfinite(traj.theta)) and np.all(np.isfinite(traj.yhat[t0 + 10 :]))


_BAD = st.sampled_from([math.nan, math.inf, -math.inf])


@pytest.mark.property
@given(alg=st.sampled_from(RECURSIVE), na=st.integers(0, 3), nb=st.integers(1, 3),
       nc=st.integers(0, 2), d=st.integers(0, 2),
       bad_y=st.lists(st.tuples(st.integers(0, 199), _BAD), max_size=8),
       bad_u=st.lists(st.tuples(st.integers(0, 199), _BAD), max_size=8),
       lam1=st.sampled_from([1.0, 0.98]))  # fmt: skip
def test_bad_samples_are_counted_and_update_equals_run(
    alg: str, na: int, nb: int, nc: int, d: int,
    bad_y: list[tuple[int, float]], bad_u: list[tuple[int, float]], lam1: float,
) -> None:  # fmt: skip
    """Any non-finite y/u samples: no exception, θ̂ finite, every sample either updates or is
    counted as skipped, per-sample = batch to the bit."""
    y, u = open_loop(5, 0.1)
    y, u = y[:200].copy(), u[:200].copy()
    for k, v in bad_y:
        y[k] = v
    for k, v in bad_u:
        u[k] = v
    cfg = EstimatorConfig(alg, na, nb, d, nc=nc, schedule=GainSchedule(lam1=lam1))
    est = Estimator(cfg)
    traj = est.run(y, np.zeros(y.size), u)
    cnt = est.counters()
    assert cnt["updates"] + cnt["skipped_nonfinite_y"] == y.size - 1
    assert cnt["skipped_nonfinite_y"] == int(np.isnan(traj.eps0[1:]).sum())
    assert np.all(np.isfinite(est.theta)) and not est.diverged
    step = Estimator(cfg)
    yhats = [step.update(y[t], 0.0, u[t]) for t in range(y.size)]
    assert_array_equal(yhats, traj.yhat)
    assert_array_equal(step.theta, est.theta)
    assert step.counters() == cnt


# ----------------------------------------------------------------------------------------------
# clid identify
# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("alg", RECURSIVE)
def test_clid_identify_equals_library(tmp_path: Path, alg: str) -> None:
    """``clid simulate`` + ``clid identify --algorithm rels|rml|roe``: the library's estimate on
    the same y, u to 1e-12, C (rels, rml) and the validation RLS gets."""
    csv = tmp_path / "simubf.csv"
    clid_here("simulate", "--scenario", "simubf", "--seed", "2", "--samples", "2048", "--out",
              str(csv))  # fmt: skip
    res = json.loads(clid_here("identify", str(csv), "--scenario", "simubf", "--algorithm", alg,
                          "--json").stdout)  # fmt: skip
    data = simulate(build("simubf", seed=2, samples=2048))
    est = Estimator(EstimatorConfig(alg, 2, 2, 0))
    est.run(data.y, data.r, data.u, record=False)
    assert res["algorithm"] == alg
    assert_allclose(res["theta"], est.theta, rtol=0, atol=1e-12)
    assert res["parameter_names"] == est.parameter_names()
    assert ("C" in res) == (alg != "roe")
    if alg != "roe":
        assert res["nc"] == 2 and res["C"] == est.model().C.tolist()  # type: ignore[union-attr]
    assert "verdicts" in res["validation"]
    assert res["adaptation"]["filter_after"] == (50 if alg == "rml" else None)


@pytest.mark.ros
def test_live_estimator_node_runs_rels(tmp_path: Path) -> None:
    """``clid launch --algorithm rels`` (plant, controller, excitation and estimator nodes over
    DDS, lock-step, recorded): the live result equals the library's identification of the same
    simulated loop to 1e-12, with C, and ``clid identify`` of the recording gives it again."""
    from clid_ros.core.identification import IdentifyRequest, run_identification

    from .rosutil import isolated_ros

    bag = tmp_path / "rels.mcap"
    with isolated_ros():
        out = clid("launch", "--scenario", "simubf", "--seed", "5", "--algorithm", "rels",
                   "--record", str(bag), "--json", "--quiet")  # fmt: skip
    live = json.loads(out.stdout)
    setup = build("simubf", seed=5)
    req = IdentifyRequest(config=EstimatorConfig("rels", 2, 2, 0, nc=2),
                          controller=setup.predictor_controller, injection="setpoint")  # fmt: skip
    _, _, ref = run_identification(simulate(setup), req)
    assert live["algorithm"] == "rels" and live["samples"] == setup.samples
    assert_allclose(live["theta"], ref["theta"], rtol=0, atol=1e-12)
    assert_allclose(live["C"], ref["C"], rtol=0, atol=1e-12)
    assert live["validation"]["verdicts"] == ref["validation"]["verdicts"]
    offline = json.loads(clid_here("identify", str(bag), "--algorithm", "rels", "--json").stdout)
    assert_allclose(offline["theta"], live["theta"], rtol=0, atol=1e-12)
