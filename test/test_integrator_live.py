"""The integrating plant live: ``clid launch --scenario integrator --json`` and the estimator
started with only ``config/integrator.yaml`` (real processes over DDS) identify the plant
without its integrator on the output variations, as ``clid identify --integrator`` does
(clid_ros.core.integrator; Landau, 001_d05c7d16d2c69aac.txt, "Appendix")."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from clid_ros import wire
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig, default_schedule
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.scenarios import build

from .rosutil import clid, isolate_ros, probe, run_params_file_until_result


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def offline(seed: int = 0) -> dict:
    s = build("integrator", seed=seed)
    m = s.model
    cfg = EstimatorConfig("afcloe", m["na"], m["nb"], m["d"], schedule=default_schedule("afcloe"))
    req = IdentifyRequest(config=cfg, controller=s.predictor_controller, injection=s.injection,
                          integrator=True)  # fmt: skip
    return run_identification(simulate(s, seed=seed), req)[2]


def test_clid_launch_identifies_the_plant_without_its_integrator() -> None:
    """θ̂ within 2e-3 (a1) and 1e-4 (b1, b2) of the plant without integrator (measured here:
    6.4e-4 and 4.8e-5; the noisy tolerances of test_integrator), equal to the offline
    identification of the same seed to 1e-12; A reported with the integrator."""
    out = clid("launch", "--scenario", "integrator", "--json", "--quiet", timeout=240)
    res = json.loads(out.stdout)
    s = build("integrator")
    truth = [-math.exp(-0.2), *s.truth.B[1:]]
    assert res["integrator"] is True and res["live"] is True
    assert res["samples"] == s.samples
    err = np.abs(np.array(res["theta"]) - truth)
    assert np.all(err < [2e-3, 1e-4, 1e-4]), err
    assert_allclose(res["theta"], offline()["theta"], rtol=0, atol=1e-12)
    assert_allclose(res["A"], np.convolve(res["A_without_integrator"], [1.0, -1.0]), atol=0)
    assert res["passed"] is True


def test_params_file_alone_runs_the_integrator_scenario(tmp_path: Path) -> None:
    """As a ros2 run user starts them (config/integrator.yaml, which sets integrator: true)."""
    config = Path(__file__).resolve().parent.parent / "config" / "integrator.yaml"
    with probe() as pr:
        res, procs = run_params_file_until_result(
            pr, tmp_path, ("plant", "controller", "excitation", "estimator"), config,
            "the estimator's result of integrator", exit_ok=True,
            status_topics=[wire.status_topic(n) for n in ("plant", "estimator")],
        )  # fmt: skip
    assert res["integrator"] is True
    assert_allclose(res["theta"], offline()["theta"], rtol=0, atol=1e-12)
    for node in procs:
        assert "Traceback" not in (tmp_path / f"{node}.log").read_text(), node
