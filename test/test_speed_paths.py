"""The fast paths give the same numbers as the plain ones: numba fallback, sweeps (the CDR
encoders are tested in test_wire.py)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from clid_ros.core.closedloop import simulate
from clid_ros.core.errors import ParameterError
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.scenarios import build
from clid_ros.core.sweep import grid_configs, parse_grid, run_sweep


def test_numba_missing_falls_back_with_a_warning() -> None:
    code = """
import sys, warnings
sys.modules["numba"] = None  # as if numba were not installed
from clid_ros.core import accel, kernels
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    fn = accel.get_run_block()
assert fn is kernels.run_block, fn
assert accel.get_kernel().run_one is kernels.run_one
assert any("falling back to the pure-Python estimator kernel" in str(x.message) for x in w), w
assert accel.backend_name() == "python"
from clid_ros.core.estimators import Estimator, EstimatorConfig
from clid_ros.core.scenarios import build
from clid_ros.core.closedloop import simulate
s = build("simubf", seed=2, samples=300)
d = simulate(s)
e = Estimator(EstimatorConfig("afcloe", 2, 2, 0), s.predictor_controller)
e.run(d.y, d.r, d.u)
import json; print(json.dumps(e.theta.tolist()))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    theta_pure = np.array(json.loads(out.stdout.strip().splitlines()[-1]))
    s = build("simubf", seed=2, samples=300)
    d = simulate(s)
    from clid_ros.core.estimators import Estimator

    e = Estimator(EstimatorConfig("afcloe", 2, 2, 0), s.predictor_controller)
    e.run(d.y, d.r, d.u)
    assert_allclose(e.theta, theta_pure, rtol=0, atol=1e-12)


def test_parse_grid() -> None:
    assert parse_grid("na=1:3,nb=2,d=0:1") == {"na": [1, 2, 3], "nb": [2], "d": [0, 1]}
    for bad, word in (("na=3:1", "empty"), ("x=1", "unknown key"), ("na=a", "integer"),
                      ("na", "key=lo:hi"), ("", "at least one")):  # fmt: skip
        with pytest.raises(ParameterError, match=word):
            parse_grid(bad)


def test_sweep_ranks_the_true_structure_first_and_parallel_equals_serial() -> None:
    s = build("simubf", seed=1)
    d = simulate(s)
    ctrl = s.predictor_controller
    configs = grid_configs(EstimatorConfig("afcloe", 2, 2, 0), parse_grid("na=1:3,nb=1:3,d=0:1"))
    assert len(configs) == 18
    par = run_sweep(d, ctrl, "setpoint", configs, workers=2)
    ser = run_sweep(d, ctrl, "setpoint", configs, workers=1)
    assert [(r["na"], r["nb"], r["d"]) for r in par] == [(r["na"], r["nb"], r["d"]) for r in ser]
    assert (par[0]["na"], par[0]["nb"], par[0]["d"]) == (2, 2, 0)
    # each sweep entry is exactly the single identification with that structure
    for res in par[:3]:
        cfg = EstimatorConfig("afcloe", res["na"], res["nb"], res["d"])
        _, _, ref = run_identification(d, IdentifyRequest(cfg, ctrl, "setpoint"))
        assert_allclose(res["theta"], ref["theta"], rtol=0, atol=0)
    assert [r["rank"] for r in par] == list(range(1, 19))


def test_sweep_cli_json(tmp_path) -> None:  # type: ignore[no-untyped-def]
    csv = tmp_path / "d.csv"
    subprocess.run([sys.executable, "-m", "clid_ros.cli", "simulate", "--scenario", "simubf",
                    "--seed", "1", "--out", str(csv)], check=True, capture_output=True)  # fmt: skip
    out = subprocess.run([sys.executable, "-m", "clid_ros.cli", "identify", str(csv),
                          "--scenario", "simubf", "--sweep", "na=2:3,nb=2,d=0", "--json"],
                         capture_output=True, text=True, check=True)  # fmt: skip
    res = json.loads(out.stdout)
    assert res["models"] == 2 and len(res["results"]) == 2
    assert {(r["na"], r["nb"], r["d"]) for r in res["results"]} == {(2, 2, 0), (3, 2, 0)}
    for r in res["results"]:
        assert "validation" in r and "aic" in r and r["rank"] in (1, 2)
    bad = subprocess.run([sys.executable, "-m", "clid_ros.cli", "identify", str(csv),
                          "--scenario", "simubf", "--sweep", "na=3:1"],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and "range is empty" in bad.stderr
