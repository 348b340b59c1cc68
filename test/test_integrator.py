"""Plants with an integrator (Landau, 001_d05c7d16d2c69aac.txt, "Appendix"): the transform of
clid_ros.core.integrator, the scenario ``integrator``, ``clid identify --integrator``."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from clid_ros.core import integrator as integ
from clid_ros.core import pem
from clid_ros.core.alignment import CHANNELS
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.design import design_rst
from clid_ros.core.errors import ModelError
from clid_ros.core.estimators import EstimatorConfig, default_schedule
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.online import Events, OnlineIdentifier, OnlineSettings
from clid_ros.core.plants import zoh_discretize
from clid_ros.core.poly import RST, char_poly
from clid_ros.core.scenarios import build

from .rosutil import clid_here

CLEAN = {"plant": {"sigma": 0.0}}
TS = 0.1
#: the plant without its integrator: 1/(0.5 s + 1) behind the integrator, ZOH at T = 0.1 s
A1 = -math.exp(-TS / 0.5)
RECURSIVE = ("cloe", "fcloe", "afcloe", "xcloe")


def truth_theta() -> np.ndarray:
    s = build("integrator")
    return np.array([A1, *s.truth.B[1:]])


def identify(data: LoopData, alg: str, injection: str, ctrl: RST, *, integrator: bool = True,
             na: int = 1) -> dict[str, Any]:  # fmt: skip
    cfg = EstimatorConfig(algorithm=alg, na=na, nb=2, d=0, nc=1, schedule=default_schedule(alg))
    req = IdentifyRequest(config=cfg, controller=ctrl, injection=injection, integrator=integrator)
    return run_identification(data, req)[2]


# -- the algebra --------------------------------------------------------------------------------


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
def test_the_closed_loop_polynomial_is_unchanged(injection: str) -> None:
    """A S' + q^-d B R' = A (1 - q^-1) S + q^-d B R (1e-12), on random models and controllers;
    T' = S' at the actuator."""
    rng = np.random.default_rng(15)
    for _ in range(20):
        A = np.r_[1.0, rng.normal(size=2)]
        B = np.r_[0.0, rng.normal(size=3)]
        ctrl = RST.of(rng.normal(size=3), np.r_[1.0, rng.normal(size=2)],
                      rng.normal(size=2)).for_injection(injection)  # fmt: skip
        pred = integ.predictor_controller(ctrl)
        assert_allclose(char_poly(A, B, pred), char_poly(integ.with_integrator(A), B, ctrl),
                        rtol=0, atol=1e-12)  # fmt: skip
        assert_allclose(pred.R, ctrl.R, rtol=0, atol=0)
        if injection == "actuator":
            assert_allclose(pred.T, pred.S, rtol=0, atol=0)


def test_the_variations_are_chunk_safe_and_start_at_rest() -> None:
    y = np.random.default_rng(1).normal(size=50)
    y[20] = math.nan
    whole, last = integ.variations(y)
    assert whole[0] == 0.0 and last == y[-1]  # Δy(0) = 0: at rest at the first sample
    assert_allclose(whole[1:20], np.diff(y[:20]), rtol=0, atol=0)
    assert np.isnan(whole[20]) and np.isnan(whole[21]) and np.isfinite(whole[22:]).all()
    t = integ.Integrator(RST.of([1.0], [1.0], [1.0]))
    parts = np.concatenate([t.variations(y[:7]), [t.variation(float(y[7]))], t.variations(y[8:])])
    assert np.array_equal(parts, whole, equal_nan=True)


def test_a_controller_with_no_static_feedback_is_refused() -> None:
    """R(1) = 0: the integrating loop has a root at z = 1 whatever the plant: one line."""
    ctrl = RST.of([1.0, -1.0], [1.0], [1.0])
    with pytest.raises(ModelError, match=r"^integrator: the controller has R\(1\) = 0") as exc:
        integ.predictor_controller(ctrl)
    assert "\n" not in str(exc.value)
    cfg = EstimatorConfig("cloe", 1, 2, 0)
    with pytest.raises(ModelError, match="R\\(1\\) = 0"):
        OnlineIdentifier(OnlineSettings(config=cfg, controller=ctrl, integrator=True))
    OnlineIdentifier(OnlineSettings(config=cfg, controller=ctrl))  # without: no such rule


# -- the scenario ----------------------------------------------------------------------------------


def test_the_scenario_is_the_stated_plant_under_its_pole_placement() -> None:
    s = build("integrator")
    B, A = zoh_discretize([1.0], [0.5, 1.0, 0.0], TS, 0.0)
    assert_allclose(s.truth.A, A, rtol=0, atol=1e-15)
    assert_allclose(s.truth.A, integ.with_integrator([1.0, A1]), rtol=0, atol=1e-15)
    ref = design_rst(A, B, bandwidth=3.0, damping=0.9, sample_time=TS, integrator=False)
    rst = s.controller.to_rst()
    assert_allclose(rst.R, ref.R, rtol=1e-15)
    assert_allclose(rst.S, ref.S, rtol=1e-15)
    assert_allclose(rst.T, ref.T, rtol=1e-15)
    poles = np.roots(char_poly(s.truth.A, s.truth.B, rst))
    # the placed pair: ω0 = 3 rad/s, ζ = 0.9 at T = 0.1 s (and the root at 0 of deg P = 3)
    pair = np.exp(3.0 * TS * (-0.9 + 1j * math.sqrt(1 - 0.9**2)))
    got = sorted(poles, key=lambda z: (abs(z), z.imag))
    assert_allclose(got[0], 0.0, atol=1e-12)
    assert_allclose(sorted([got[1], got[2]], key=lambda z: z.imag), [pair.conjugate(), pair],
                    rtol=0, atol=1e-12)  # fmt: skip
    assert ref.modulus_margin > 0.8
    # a well-damped position loop: unit static gain, overshoot of the step below 1 %
    step = simulate(build("integrator", overrides={**CLEAN, "excitation": {"kind": "prbs",
                    "registers": 8, "divider": 200, "amplitude": 1.0}}))  # fmt: skip
    first = step.y[:200] / step.r[0]
    assert_allclose(first[-1], 1.0, atol=1e-6) and first.max() < 1.01


# -- noise-free: the plant without its integrator ----------------------------------------------


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
def test_noise_free_batch_oe_on_the_variations_is_exact(injection: str) -> None:
    """pem's OE on (u, Δy): the plant without its integrator to 1e-8 (measured 2e-15)."""
    s = build("integrator", injection=injection, overrides=CLEAN)
    d = simulate(s)
    m = pem.oe(integ.variations(d.y)[0], d.u, nb=2, nf=1, d=0)
    assert_allclose(np.r_[m.A[1:], m.B[1:]], truth_theta(), rtol=0, atol=1e-8)


@pytest.mark.parametrize("injection", ["setpoint", "actuator"])
@pytest.mark.parametrize("alg", RECURSIVE)
def test_noise_free_recursive_recovers_the_plant_without_integrator(
    alg: str, injection: str
) -> None:
    """Recursive: asymptotic. N = 2048: max |θ̂ − θ| measured 3.3e-5 (CLOE, setpoint) down to
    4e-6 (X-CLOE, actuator): 1e-4 here; N = 8192 at least twice closer. ``A`` is reported
    with the integrator, ``A_without_integrator`` without."""
    s = build("integrator", injection=injection, overrides=CLEAN)
    res = identify(simulate(s), alg, injection, s.predictor_controller)
    theta = np.array(res["theta"][:3])
    err = np.max(np.abs(theta - truth_theta()))
    assert err < 1e-4, (alg, injection, err)
    assert res["integrator"] is True and res["na"] == 1
    assert res["A_without_integrator"] == [1.0, res["theta"][0]]
    assert_allclose(res["A"], integ.with_integrator(res["A_without_integrator"]), rtol=0, atol=0)
    assert_allclose(res["A"], s.truth.A, rtol=0, atol=2e-4)
    assert res["controller"] == s.predictor_controller.as_dict()
    # θ̂, its std and covariance: the parameters without the integrator (and X-CLOE's noise ones)
    assert len(res["theta_std"]) == len(res["theta"]) == len(res["parameter_names"])
    assert res["parameter_names"][:3] == ["a1", "b1", "b2"]
    long = build("integrator", injection=injection, samples=8192, overrides=CLEAN)
    res8 = identify(simulate(long), alg, injection, long.predictor_controller)
    assert np.max(np.abs(np.array(res8["theta"][:3]) - truth_theta())) < err / 2


# -- noisy ---------------------------------------------------------------------------------------

#: max |θ̂ − θ| over the 8 seeds below (σ = 0.005 on y, N = 2048), measured: a1, b1, b2
NOISY_TOLERANCE = {
    "cloe": (3e-3, 1.5e-4, 1.5e-4),  # measured 1.1e-3, 4.4e-5, 4.4e-5
    "fcloe": (3e-3, 1.5e-4, 1.5e-4),  # 6.6e-4, 5.8e-5, 5.3e-5
    "afcloe": (3e-3, 1.5e-4, 1.5e-4),  # 6.4e-4, 4.6e-5, 4.9e-5
    # white noise on y is C = A(1 - q^-1) after differencing, out of X-CLOE's reach: 3-5x worse
    "xcloe": (1.5e-2, 4e-4, 4e-4),  # 5.6e-3, 1.3e-4, 1.1e-4
}


@pytest.mark.parametrize("alg", RECURSIVE)
def test_noisy_estimates_within_stated_tolerances(alg: str) -> None:
    """And the validation on the loop with the integrator, measured on these seeds: F-CLOE and
    AF-CLOE pass every test on all 8, CLOE all but the strict uncorrelation test on 2 of them
    (the practical one passes), X-CLOE fails the strict one on all 8 (its noise model)."""
    errs = []
    failed: list[str] = []
    for seed in range(8):
        s = build("integrator", seed=seed)
        res = identify(simulate(s, seed=seed), alg, "setpoint", s.predictor_controller)
        errs.append(np.abs(np.array(res["theta"][:3]) - truth_theta()))
        failed += [k for k, v in res["validation"]["verdicts"].items() if v != "pass"]
    worst = np.max(errs, axis=0)
    assert np.all(worst < NOISY_TOLERANCE[alg]), (alg, worst)
    allowed = {"cloe": {"uncorrelation"}, "fcloe": set(), "afcloe": set(),
               "xcloe": {"uncorrelation", "uncorrelation_practical"}}[alg]  # fmt: skip
    assert set(failed) <= allowed, (alg, failed)
    if alg == "cloe":
        assert failed.count("uncorrelation") <= 2


def test_validation_is_on_the_loop_with_the_integrator() -> None:
    """The final validation is validate() of (A_full, B, R, S, T) on the measured y."""
    from clid_ros.core.validation import validate

    s = build("integrator", seed=2)
    d = simulate(s, seed=2)
    res = identify(d, "afcloe", "setpoint", s.predictor_controller)
    ref = validate(res["A"], res["B"], s.predictor_controller, d.y, d.r, na=2, nb=2, d=0)
    assert res["validation"]["fit_percent"] == ref.fit_percent
    assert res["validation"]["rn"] == ref.rn.tolist()


# -- without the transform -------------------------------------------------------------------------


def test_without_integrator_on_integrating_data() -> None:
    """Measured (seed 0, σ = 0.005, AF-CLOE): at the orders of the plant without integrator
    (na = 1) the model is wrong (a1 = -1.016 for -0.819, validation fails); at na = 2 the CLOE
    identifies the integrating plant as it is (its closed loop is stable) and finds the
    integrator itself: A(1) = 1 + a1 + a2 within 2e-5, |A − A_full| < 1e-3."""
    s = build("integrator")
    d = simulate(s)
    wrong = identify(d, "afcloe", "setpoint", s.predictor_controller, integrator=False)
    assert abs(wrong["theta"][0] - A1) > 0.1 and not wrong["passed"]
    full = identify(d, "afcloe", "setpoint", s.predictor_controller, integrator=False, na=2)
    assert full["passed"] and "integrator" not in full
    assert abs(sum(full["A"])) < 2e-5
    assert_allclose(full["A"], s.truth.A, rtol=0, atol=1e-3)


# -- live = offline ----------------------------------------------------------------------------


class _Log(Events):
    def __init__(self) -> None:
        self.yhat: list[float] = []

    def estimate(self, stamp_ns: int, yhat: float, eps0: float, samples: int) -> None:
        self.yhat.append(yhat)

    def block(self, stamps: Any, yhat: Any, eps0: Any, theta: Any) -> None:
        self.yhat += yhat.tolist()


def test_message_by_message_equals_the_block_run_with_gaps() -> None:
    """The live path (one message at a time) and the offline one (a batch) run the same
    transform: same θ̂, predictions, counters, history — with a gap and a NaN measurement."""
    from clid_ros.core.alignment import MessageBatch

    s = build("integrator", seed=3, samples=600)
    d = simulate(s, seed=3)
    T = 100_000_000
    msgs = []
    for k in range(600):
        if 200 <= k < 203:
            continue  # a gap of 3 instants
        y = math.nan if k == 400 else float(d.y[k])
        msgs.append(("y", k * T, {"y": y}))
        msgs.append(("u", k * T, {"u": float(d.u[k]), "u_c": float(d.u[k]), "r": float(d.r[k]),
                                  "x": 0.0}))  # fmt: skip
    cfg = EstimatorConfig("afcloe", 1, 2, 0)
    mk = dict(config=cfg, controller=s.predictor_controller, sample_time=0.1, integrator=True,
              validate_every=100)  # fmt: skip
    one, log1 = OnlineIdentifier(OnlineSettings(**mk), _Log()), _Log()
    one.events = log1
    for kind, st, vals in msgs:
        one.add(kind, st, vals)
    log2 = _Log()
    two = OnlineIdentifier(OnlineSettings(**mk), log2)
    for part in (msgs[:333], msgs[333:]):
        two.add_batch(MessageBatch(
            kinds=np.array([("y", "u").index(k) for k, _, _ in part], dtype=np.uint8),
            stamps=np.array([st for _, st, _ in part], dtype=np.int64),
            values=np.array([[v.get(c, math.nan) for c in CHANNELS] for _, _, v in part]),
        ))  # fmt: skip
    assert np.array_equal(one.estimator.theta, two.estimator.theta)
    assert one.counters() == two.counters()
    assert one.counters()["skipped_nonfinite_y"] == 3 + 1 + 2  # gap, the NaN, their next Δy
    assert np.array_equal(log1.yhat, log2.yhat, equal_nan=True)
    for a, b in zip(one.history.snapshot(), two.history.snapshot(), strict=True):
        assert np.array_equal(a, b, equal_nan=True)
    assert one.validate_final().fit_percent == two.validate_final().fit_percent


# -- the command line -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def integ_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("integrator") / "integ.csv"
    clid_here("simulate", "--scenario", "integrator", "--out", str(path))
    return path


def test_clid_identify_integrator_equals_the_core(integ_csv: Path) -> None:
    out = clid_here("identify", str(integ_csv), "--scenario", "integrator", "--integrator",
               "--algorithm", "cloe", "--json")  # fmt: skip
    res = json.loads(out.stdout)
    s = build("integrator")
    ref = identify(simulate(s), "cloe", "setpoint", s.predictor_controller)
    assert_allclose(res["theta"], ref["theta"], rtol=0, atol=1e-12)
    assert res["integrator"] is True
    assert_allclose(res["A"], ref["A"], rtol=0, atol=1e-12)
    assert_allclose(res["A_without_integrator"], ref["A_without_integrator"], rtol=0, atol=1e-12)
    assert res["passed"] is True
    table = clid_here("identify", str(integ_csv), "--scenario", "integrator", "--integrator").stdout
    assert "(with the integrator; identified without it:" in table
    # the scenario's plant has one: --scenario integrator alone applies it (the same numbers)
    dflt = json.loads(clid_here("identify", str(integ_csv), "--scenario", "integrator",
                           "--algorithm", "cloe", "--json").stdout)  # fmt: skip
    assert dflt["integrator"] is True and dflt["theta"] == res["theta"]


def test_clid_report_identifies_with_the_integrator(integ_csv: Path, tmp_path: Path) -> None:
    """``clid report`` on the integrating scenario's data: the report's model is the one
    ``clid identify`` gives with the integrator (A with it, 1e-12), its validation passes."""
    out = tmp_path / "rep"
    clid_here("report", str(integ_csv), "--scenario", "integrator", "--algorithm", "cloe",
         "--out", str(out))  # fmt: skip
    rep = json.loads((out / "report.json").read_text())
    ident = json.loads(clid_here("identify", str(integ_csv), "--scenario", "integrator",
                            "--algorithm", "cloe", "--json").stdout)  # fmt: skip
    (res,) = rep["results"]
    assert res["integrator"] is True
    assert_allclose(res["A"], ident["A"], rtol=0, atol=1e-12)
    assert res["passed"] is True


@pytest.mark.parametrize(
    ("flags", "message"),
    [(["--scenario", "integrator", "--algorithm", "oe"], "clid identify: error: --integrator is "
      "for the recursive methods (rls, cloe, fcloe, afcloe, xcloe, rels, rml, roe), not oe"),
     (["--R", "1.0,-1.0", "--S", "1.0", "--T", "1.0"],
      "clid identify: error: integrator: the controller has R(1) = 0")],
)  # fmt: skip
def test_clid_identify_integrator_bad_input_is_one_line(integ_csv: Path, flags: list[str],
                                                         message: str) -> None:  # fmt: skip
    proc = clid_here("identify", str(integ_csv), "--integrator", *flags, "--na", "1", "--nb", "2",
                "--d", "0", check=False)  # fmt: skip
    assert proc.returncode != 0
    assert proc.stderr.startswith(message), proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
