"""The applied plant input is data (issue 16): a late controller answer must not corrupt the model.

When an answer misses its period the plant holds its previous input, so at that sample the plant
input is not the control law. The plant says what it applied (``u_applied``, ``held``); the
estimator takes the deviation ``δ = u_applied − u`` into its closed-loop predictor (an actuator
signal, ``T = S`` path) and the validation into its prediction. References: the true SIMUBF plant
(Landau, 001_d05c7d16d2c69aac.txt, "SIMUBF"), a noise-free loop (the exact model must then give
a zero prediction error), and the same data without holds (the lock-step accuracy).
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_array_equal

from clid_ros.core.closedloop import LoopData, PlantStep, input_deviation, simulate
from clid_ros.core.errors import DataError, ParameterError
from clid_ros.core.estimators import Estimator, EstimatorConfig, identify
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.late import LateAnswers, late_answer_warning
from clid_ros.core.scenarios import build
from clid_ros.core.validation import validate
from clid_ros.io.csvio import read_csv, write_csv

TRUE = np.array([-1.5, 0.7, 1.0, 0.5])
CLOE_FAMILY = ("cloe", "fcloe", "afcloe", "xcloe")
NOISE_FREE = {"plant": {"cl_error_variance": 0.0}}


def held_loop(seed: int, fraction: float, samples: int = 4096, **kw: object) -> tuple:
    s = build("simubf", seed=seed, samples=samples, **kw)  # type: ignore[arg-type]
    return s, simulate(s, hold_fraction=fraction, seed=seed)


def test_simulated_holds_are_the_plant_input_of_the_previous_sample() -> None:
    """u_applied(t) is u(t-1), or the input before it where held(t) = 1; about the fraction."""
    _, d = held_loop(1, 0.1)
    assert d.u_applied is not None and d.held is not None
    assert d.u_applied[0] == 0.0 and d.held[0] == 0.0
    applied = [0.0]  # what a plant that holds where told applies, written out
    for t in range(1, len(d)):
        applied.append(applied[-1] if d.held[t] == 1.0 else d.u[t - 1])
    assert_array_equal(d.u_applied, applied)
    assert 0.08 < d.held.mean() < 0.12  # 4096 Bernoulli(0.1): ±4.2 σ
    # the holds draw from their own stream, not the plant's noise: the loop is the one without
    # holds up to the first output after a held input
    _, ref = held_loop(1, 0.0)
    first = int(np.flatnonzero(d.held)[0])
    assert_array_equal(d.y[:first], ref.y[:first])
    assert d.y[first] != ref.y[first]


def test_plant_step_counts_holds_and_their_longest_run() -> None:
    s = build("simubf", seed=0, samples=10)
    p = PlantStep(s.plant)
    for late in (False, True, True, False, True, True, True, False):
        p.output()
        p.advance(1.0, late=late)
    assert p.held_answers == 5 and p.longest_held_run == 3 and not p.held
    for bad in (-0.1, 1.0, math.nan, "0.1"):
        with pytest.raises(ParameterError, match="hold_fraction"):
            PlantStep(s.plant, hold_fraction=bad)  # type: ignore[arg-type]


def test_noise_free_loop_with_holds_is_predicted_exactly_only_with_the_applied_input() -> None:
    """The true model predicts a noise-free loop exactly when it is told the applied input
    (validation: ŷ = BT/P r + BS/P δ), and not without it."""
    s, d = held_loop(2, 0.1, overrides=NOISE_FREE)
    A, B = s.truth.A, s.truth.B
    ctrl = s.predictor_controller
    du = input_deviation(d.u, d.u_applied)
    assert np.count_nonzero(du) > 300
    with_du = validate(A, B, ctrl, d.y, d.r, na=2, nb=2, d=0, du=du)
    without = validate(A, B, ctrl, d.y, d.r, na=2, nb=2, d=0)
    assert np.max(np.abs(d.y - with_du.yhat)) < 1e-9
    assert np.max(np.abs(d.y - without.yhat)) > 1e-2
    assert with_du.fit_percent > 99.99 and with_du.passed


@pytest.mark.parametrize("alg", CLOE_FAMILY)
def test_noise_free_loop_with_holds_converges_to_the_plant(alg: str) -> None:
    """The kernel's δ enters at the right sample: on a noise-free loop with 10 % held answers
    the CLOE family converges to the true parameters with the applied input (the kernel forms
    δ(t-1) = u_applied(t) − u(t-1) one sample at a time, the validation with
    input_deviation: both give an exact fit here), and stays off without it."""
    s, d = held_loop(3, 0.1, samples=3000, overrides=NOISE_FREE)
    cfg = EstimatorConfig(alg, 2, 2, 0)
    ctrl = s.predictor_controller
    good, _ = identify(cfg, ctrl, d.y, d.r, d.u, d.u_applied)
    bad, _ = identify(cfg, ctrl, d.y, d.r, d.u)
    assert np.max(np.abs(good.theta[:4] - TRUE)) < 2e-3, good.theta
    assert np.max(np.abs(bad.theta[:4] - TRUE)) > 2e-2, bad.theta


@pytest.mark.parametrize("alg", CLOE_FAMILY)
def test_ten_percent_held_answers_keep_the_lock_step_accuracy(alg: str) -> None:
    """Issue 16's goal on the SIMUBF plant (its noise, N = 4096, 8 seeds): with 10 % of the
    answers held, the rms parameter error with the applied input is within 1.25 × (+0.005) of the
    lock-step loop's on the same seeds; without it, it is larger than 1.5 × (the bias the issue
    reported)."""
    err = {"lockstep": [], "applied": [], "ignored": []}
    for seed in range(8):
        s, d0 = held_loop(seed, 0.0)
        s, d = held_loop(seed, 0.1)
        cfg = EstimatorConfig(alg, 2, 2, 0)
        ctrl = s.predictor_controller
        for key, args in (("lockstep", (d0.y, d0.r, d0.u)), ("applied", (d.y, d.r, d.u,
                          d.u_applied)), ("ignored", (d.y, d.r, d.u))):  # fmt: skip
            est, _ = identify(cfg, ctrl, *args)
            err[key].append(est.theta[:4] - TRUE)
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err.items()}
    assert rms["applied"] <= 1.25 * rms["lockstep"] + 0.005, rms
    assert rms["ignored"] > 1.5 * rms["lockstep"], rms


def test_update_equals_run_with_the_applied_input() -> None:
    """Per sample, as a block and in chunks: the same numbers to the bit with u_applied."""
    s, d = held_loop(4, 0.1, samples=600)
    ctrl = s.predictor_controller
    for alg in ("rls", *CLOE_FAMILY):
        cfg = EstimatorConfig(alg, 2, 2, 0, filter_after=100 if alg == "fcloe" else None)
        batch = Estimator(cfg, ctrl).run(d.y, d.r, d.u, d.u_applied)
        step = Estimator(cfg, ctrl)
        yhat = [step.update(d.y[t], d.r[t], d.u[t], d.u_applied[t]) for t in range(len(d))]
        assert_array_equal(yhat, batch.yhat, err_msg=alg)
        chunked = Estimator(cfg, ctrl)
        for a, b in ((0, 1), (1, 333), (333, len(d))):
            chunked.run(d.y[a:b], d.r[a:b], d.u[a:b], d.u_applied[a:b])
        assert_array_equal(chunked.theta, step.theta, err_msg=alg)
    with pytest.raises(DataError, match="ua must have the length of y"):
        Estimator(EstimatorConfig("cloe", 2, 2, 0), ctrl).run(d.y, d.r, d.u, d.u_applied[:-1])


def test_identification_reports_late_answers_and_reads_them_back_from_csv(tmp_path) -> None:
    s, d = held_loop(5, 0.1, samples=2048)
    req = IdentifyRequest(config=EstimatorConfig("xcloe", 2, 2, 0),
                          controller=s.predictor_controller, injection=s.injection)  # fmt: skip
    _, _, res = run_identification(d, req)
    late = res["late_answers"]
    assert late["count"] == int(d.held.sum()) and late["samples"] == len(d)
    assert late["fraction"] == pytest.approx(d.held.mean())
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], d.held, [0])))))[::2]
    assert late["longest_run"] == runs.max()
    assert res["passed"]
    warning = late_answer_warning(late)
    assert warning is not None and "late" in warning and "held" in warning
    write_csv(tmp_path / "h.csv", d)
    back = read_csv(tmp_path / "h.csv")
    assert_array_equal(back.u_applied, d.u_applied) and assert_array_equal(back.held, d.held)
    _, _, res2 = run_identification(back, req)
    assert res2["theta"] == res["theta"] and res2["late_answers"] == late
    # a file without the columns: nothing known, nothing said
    plain = dataclasses.replace(d, u_applied=None, held=None)
    _, _, res3 = run_identification(plain, req)
    assert res3["late_answers"] == {"count": 0, "fraction": None, "longest_run": 0, "samples": 0}
    assert late_answer_warning(res3["late_answers"]) is None
    assert late_answer_warning({"count": 1, "fraction": 0.01, "longest_run": 1,
                                "samples": 100}) is None  # fmt: skip


@pytest.mark.property
@given(flags=st.lists(st.sampled_from([0.0, 1.0, math.nan]), max_size=60),
       cuts=st.lists(st.integers(0, 60), max_size=5))  # fmt: skip
def test_late_answers_in_blocks_equal_one_by_one(flags: list[float], cuts: list[int]) -> None:
    one, blocks = LateAnswers(), LateAnswers()
    for f in flags:
        one.add_one(f)
    arr = np.asarray(flags, dtype=float)
    edges = [0, *sorted(min(c, arr.size) for c in cuts), arr.size]
    for a, b in itertools.pairwise(edges):
        blocks.add(arr[a:b])
    assert one == blocks
    # the longest run, written out
    best = run = 0
    for f in flags:
        run = run + 1 if f == 1.0 else 0
        best = max(best, run)
    assert one.longest_run == best and one.count == flags.count(1.0)


def test_loop_data_concatenates_the_applied_input() -> None:
    _, d = held_loop(6, 0.1, samples=100)
    parts = [LoopData(**{k: (None if v is None else v[a:b]) for k, v in vars(d).items()})
             for a, b in ((0, 40), (40, 100))]  # fmt: skip
    joined = LoopData.concat(parts)
    assert_array_equal(joined.u_applied, d.u_applied) and assert_array_equal(joined.held, d.held)
    assert list(joined.columns()) == ["t", "r", "u", "y", "u_applied", "held"]
