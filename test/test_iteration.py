"""Seed 002's iteration (clid_ros.core.iteration) without ROS: the a priori model, the pooled
design model, the model draws, the decisions, and a whole iteration on simulated loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core.closedloop import simulate
from clid_ros.core.controllers import make_controller
from clid_ros.core.design import design, margins
from clid_ros.core.errors import ParameterError
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.iteration import (
    Iteration,
    IterationSettings,
    Segment,
    controller_parameters,
    dominant_distance,
    perturbed_model,
    pooled_model,
    scenario_iteration,
    true_plant_check,
    uncertain_models,
)
from clid_ros.core.plants import zoh_discretize
from clid_ros.core.poly import RST, char_poly, roots
from clid_ros.core.scenarios import build

SIMUBF_A = np.array([1.0, -1.5, 0.7])
SIMUBF_B = np.array([0.0, 1.0, 0.5])


# -- the a priori model ---------------------------------------------------------------------------


def test_perturbed_first_order_plant_has_its_gain_and_time_constant_off_by_e() -> None:
    """ZOH of k/(τs+1) off by E is the ZOH of (1+E)k/((1+E)τ s+1) (pole and static gain)."""
    ts, k, tau, e = 0.1, 2.0, 1.3, 0.5
    B, A = zoh_discretize([k], [tau, 1.0], ts, 0.0)
    A2, B2 = perturbed_model(A, B, e)
    Bx, Ax = zoh_discretize([(1 + e) * k], [(1 + e) * tau, 1.0], ts, 0.0)
    np.testing.assert_allclose(A2, Ax, rtol=0, atol=1e-12)
    assert np.sum(B2) / np.sum(A2) == pytest.approx((1 + e) * k, rel=1e-12)
    np.testing.assert_allclose(B2, Bx, rtol=1e-9, atol=1e-12)


def test_perturbed_oscillating_plant_keeps_damping_and_scales_time() -> None:
    """Complex poles: s = ln z / Ts divided by 1+E (ω0 / (1+E), same ζ)."""
    A2, B2 = perturbed_model(SIMUBF_A, SIMUBF_B, 0.5)
    s1 = np.log(roots(SIMUBF_A).astype(complex))
    s2 = np.log(roots(A2).astype(complex))
    np.testing.assert_allclose(sorted(np.abs(s2)), sorted(np.abs(s1) / 1.5), rtol=1e-12)
    np.testing.assert_allclose(sorted(np.angle(-s2)), sorted(np.angle(-s1)), atol=1e-12)
    assert np.sum(B2) / np.sum(A2) == pytest.approx(1.5 * 7.5, rel=1e-12)
    assert B2[0] == 0.0 and B2[2] / B2[1] == pytest.approx(0.5, rel=1e-12)  # zeros kept


@pytest.mark.parametrize("bad", [-1.0, -2.0, math.nan, math.inf])
def test_perturbed_model_refuses_impossible_errors(bad: float) -> None:
    with pytest.raises(ParameterError, match="initial model error"):
        perturbed_model(SIMUBF_A, SIMUBF_B, bad)


# -- settings -------------------------------------------------------------------------------------


def test_settings_refuse_a_range_that_goes_the_wrong_way() -> None:
    with pytest.raises(ParameterError, match="wrong way"):
        IterationSettings(method="rst", authority_from=0.5, authority_to=0.3)
    with pytest.raises(ParameterError, match="wrong way"):
        IterationSettings(method="pid", authority_from=3.0, authority_to=10.0)
    with pytest.raises(ParameterError, match="method"):
        IterationSettings(method="lqg", authority_from=1.0, authority_to=2.0)


def test_candidate_authorities_are_geometric_from_the_current_to_the_target() -> None:
    s = IterationSettings(method="dmc", authority_from=20.0, authority_to=1.0, candidates=5)
    a = s.authorities(20.0)
    assert a[0] == pytest.approx(20.0) and a[-1] == pytest.approx(1.0)
    np.testing.assert_allclose(np.diff(np.log(a)), np.log(1 / 20) / 4, rtol=1e-12)
    assert s.authorities(1.0) == [1.0]


# -- a law as the controller node's parameters ----------------------------------------------------


@pytest.mark.parametrize(
    ("method", "authority", "options"),
    [("rst", 0.4, {}), ("pid", 4.0, {}), ("dmc", 2.0, {"p": 50, "m": 5, "model_horizon": 60})],
)
def test_controller_parameters_rebuild_the_designed_law(method: str, authority: float,
                                                        options: dict) -> None:  # fmt: skip
    """The parameters the designer sets build (core make_controller) the very RST designed."""
    setup = build({"rst": "simubf", "pid": "itcli5", "dmc": "fopdt_mpc"}[method])
    d = design(method, setup.truth.A, setup.truth.B, sample_time=setup.sample_time,
               authority=authority, **options)  # fmt: skip
    params = controller_parameters(d)
    assert params["type"] == method
    settings = {k.split(".", 1)[1]: v for k, v in params.items() if "." in k}
    if method == "pid":
        settings["sample_time"] = setup.sample_time
    rst = make_controller(method, **settings).to_rst()
    np.testing.assert_allclose(rst.R, d.R, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(rst.S, d.S, rtol=1e-12, atol=1e-14)


# -- distances and checks -------------------------------------------------------------------------


def test_dominant_distance_takes_the_slowest_designed_pair() -> None:
    designed = [[0.9, 0.1], [0.9, -0.1], [0.1, 0.0]]
    achieved = np.array([0.92 + 0.1j, 0.92 - 0.1j, 0.5])
    assert dominant_distance(designed, achieved) == pytest.approx(0.02, abs=1e-15)
    assert dominant_distance(designed, achieved, n=3) == pytest.approx(0.4, abs=1e-15)


def test_true_plant_check_against_numpy_and_the_margins() -> None:
    d = design("rst", *perturbed_model(SIMUBF_A, SIMUBF_B, 0.5), sample_time=1.0,
               authority=0.3, damping=0.9)  # fmt: skip
    entry = {"controller": {"R": d.R, "S": d.S, "T": d.T}, "designed": {"poles": d.poles}}
    chk = true_plant_check(entry, SIMUBF_A, SIMUBF_B)
    P = np.polyadd(np.convolve(SIMUBF_A, d.S)[::-1], np.convolve(SIMUBF_B, d.R)[::-1])[::-1]
    got = np.sort_complex(np.array([complex(*p) for p in chk["poles"]]))
    np.testing.assert_allclose(got, np.sort_complex(np.roots(P)), atol=1e-9)
    assert chk["stable"] is True
    want = margins(SIMUBF_A, SIMUBF_B, RST.of(d.R, d.S, d.T)).modulus_margin
    assert chk["modulus_margin"] == pytest.approx(want, rel=1e-12)
    # 50 % off, at low authority: measurably off the design, with a margin on the true plant
    assert chk["dominant_distance"] > 0.05
    assert chk["modulus_margin"] >= 0.4


# -- the pooled design model and its draws --------------------------------------------------------


def _result(theta: list[float], cov: np.ndarray) -> dict:
    return {"na": 2, "nb": 2, "d": 0, "theta": theta, "theta_covariance": cov.tolist(),
            "theta_std": np.sqrt(np.diag(cov)).tolist()}  # fmt: skip


def test_pooled_model_is_the_information_weighted_mean() -> None:
    rng = np.random.default_rng(1)
    covs = []
    for _ in range(2):
        m = rng.standard_normal((4, 4))
        covs.append(m @ m.T / 100 + np.eye(4) * 1e-3)
    th = [[-1.5, 0.7, 1.0, 0.5], [-1.48, 0.69, 1.02, 0.49]]
    got = pooled_model([_result(th[0], covs[0]), _result(th[1], covs[1])])
    # the closed form, written as the stacked least-squares problem it solves
    W = np.linalg.inv(covs[0]) + np.linalg.inv(covs[1])
    want = np.linalg.solve(W, np.linalg.solve(covs[0], th[0]) + np.linalg.solve(covs[1], th[1]))
    np.testing.assert_allclose(got["theta"], want, rtol=1e-12)
    np.testing.assert_allclose(got["theta_covariance"], np.linalg.inv(W), rtol=1e-10)
    np.testing.assert_allclose(got["A"], [1.0, *want[:2]], rtol=1e-12)
    assert got["pooled"] == 2
    one = pooled_model([_result(th[0], covs[0])])
    np.testing.assert_allclose(one["theta"], th[0], rtol=1e-12)


def test_model_draws_have_the_result_covariance() -> None:
    cov = np.array([[4e-4, -3e-4, 0, 0], [-3e-4, 4e-4, 0, 0], [0, 0, 1e-4, 0], [0, 0, 0, 1e-4]])
    res = _result([-1.5, 0.7, 1.0, 0.5], cov)
    models = uncertain_models(res, 4000, seed=3)
    th = np.array([[*A[1:], *B[1:]] for A, B in models])
    np.testing.assert_allclose(np.cov(th.T), cov, atol=2e-5)  # 4000 draws: ~2 % of the entries
    assert uncertain_models(res, 5, seed=3)[0][0].tolist() == models[0][0].tolist()  # seeded
    assert uncertain_models({"na": 2, "nb": 2, "d": 0, "theta": [0.0] * 4}, 5) == []


# -- decisions ------------------------------------------------------------------------------------


def _iteration(**kw: object) -> Iteration:
    setup = build("simubf")
    st_, c0, m0 = scenario_iteration(setup, iterations=2, initial_model_error=0.5, **kw)  # type: ignore[arg-type]
    return Iteration(st_, c0, m0)


def _truth_result(passed: bool = True) -> dict:
    cov = np.diag([1e-6] * 4)
    verdicts = {"uncorrelation": "pass" if passed else "fail", "pole_closeness": "fail",
                "fit": "fail"}  # fmt: skip
    out = _result([-1.5, 0.7, 1.0, 0.5], cov)
    out.update(A=SIMUBF_A.tolist(), B=SIMUBF_B.tolist(), error_variance=0.0, passed=False,
               validation={"verdicts": verdicts})  # fmt: skip
    return out


def _segment(it: Iteration, k: int, noise: float = 0.0) -> Segment:
    """A noise-free segment of the design model's loop (what the model predicts exactly)."""
    from scipy.signal import lfilter

    A, B = it.design_models[k][:2]
    d = it.designs[k]
    x = np.where(np.random.default_rng(k).random(2048) < 0.5, -1.0, 1.0)
    P = char_poly(A, B, RST.of(d.R, d.S, d.T))
    y = lfilter(np.convolve(B, d.T), P, x) * (1 + noise)
    u = lfilter(np.convolve(A, d.T), P, x) * (1 + noise)
    return Segment(y=y, u=u, x=x)


def test_a_failed_gate_asks_for_another_identification_then_stops() -> None:
    it = _iteration()
    assert it.evaluate(_truth_result(passed=False), _segment(it, 0)) is None
    assert it.again and not it.done
    assert it.evaluate(_truth_result(passed=False), _segment(it, 0)) is None
    assert it.again
    assert it.evaluate(_truth_result(passed=False), _segment(it, 0)) is None
    assert it.done and not it.again and "did not pass validation" in it.reason
    assert len(it.entries[0]["attempts"]) == 3


def test_pole_closeness_and_fit_alone_do_not_hold_up_a_redesign() -> None:
    it = _iteration()
    nxt = it.evaluate(_truth_result(), _segment(it, 0))
    assert nxt is not None and nxt.authority == pytest.approx(0.5)  # the target at once
    assert it.entries[0]["gate_passed"] is True and it.entries[0]["passed"] is False


def test_a_deployed_law_whose_measured_cost_departs_goes_back_to_the_previous_one() -> None:
    it = _iteration()
    first = it.current
    it.evaluate(_truth_result(), _segment(it, 0))
    back = it.evaluate(_truth_result(), _segment(it, 1, noise=1.0))  # J measured 4x predicted
    assert back is first and it.done
    assert "back to the previous controller" in it.reason
    assert it.entries[-1]["controller"]["R"] == it.entries[0]["controller"]["R"]


def test_the_target_reached_with_the_model_confirmed_stops() -> None:
    it = _iteration()
    it.evaluate(_truth_result(), _segment(it, 0))
    assert it.evaluate(_truth_result(), _segment(it, 1)) is None
    assert it.done and "target authority" in it.reason
    e = it.entries[1]
    assert e["relative_differential"] == pytest.approx(0.0, abs=1e-9)  # noise-free, exact model
    assert e["designed"]["predicted"]["output_variance"] == pytest.approx(
        e["measured"]["output_variance"], rel=1e-9)  # fmt: skip


@pytest.mark.property
@given(st.floats(min_value=0.2, max_value=1.5), st.floats(min_value=-0.5, max_value=2.0))
def test_every_initial_design_holds_its_margin_on_its_model(error: float, w: float) -> None:
    """Any a priori error and authority: a design that holds its margin on the a priori model,
    or a one-line refusal."""
    setup = build("simubf")
    try:
        _, c0, (A0, B0) = scenario_iteration(setup, initial_model_error=w,
                                               authority=(error * 0.5, error))  # fmt: skip
    except ParameterError as exc:
        assert "\n" not in str(exc)
        return
    assert margins(A0, B0, RST.of(c0.R, c0.S, c0.T)).modulus_margin >= 0.5 - 1e-9


# -- a whole iteration on simulated loops ---------------------------------------------------------


def test_simulated_iteration_on_simubf_approaches_its_design_on_the_true_plant() -> None:
    """Each identification on a fresh simulation under the law in force (as the designer node
    does live); the deployed laws on the true plant: stable, ΔM ≥ 0.4, and the last one's
    dominant poles within 0.05 of its design while the first misses by more."""
    setup = build("simubf")
    st_, c0, m0 = scenario_iteration(setup, iterations=3, initial_model_error=0.5)
    it = Iteration(st_, c0, m0)
    d, k = c0, 0
    while not it.done and k < 8:
        ctrl = {"kind": d.controller["type"], **d.controller["settings"]}
        s = build("simubf", overrides={"controller": ctrl}, seed=k, samples=4096)
        k += 1
        data = simulate(s)
        cfg = EstimatorConfig(algorithm="xcloe", na=2, nb=2, d=0, nc=2)
        _, _, res = run_identification(data, IdentifyRequest(
            config=cfg, controller=s.predictor_controller, injection=s.injection))  # fmt: skip
        nxt = it.evaluate(res, Segment(y=data.y, u=data.u, x=data.excitation()))
        d = nxt if nxt is not None else d
    assert it.done
    checks = [true_plant_check(e, SIMUBF_A, SIMUBF_B) for e in it.entries]
    assert all(c["stable"] and c["modulus_margin"] >= 0.4 for c in checks)
    assert checks[0]["dominant_distance"] > 0.05
    assert checks[-1]["dominant_distance"] <= 0.05
