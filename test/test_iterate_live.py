"""``clid launch --iterate``: seed 002's identification and redesign on the live graph (real
processes over DDS: plant, controller, excitation, estimator, designer, recorder), checked on the
scenarios' *true* plants — which the designer never sees — and against the recording re-identified
offline, law by law."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from clid_ros.core.design import margins
from clid_ros.core.iteration import achieved_poles, dominant_distance
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import build

from .rosutil import clid, clid_here

#: per scenario: extra flags (simubf: X-CLOE, the algorithm for its ARMAX noise, seed 001
#: "SIMUBF"; 4096 samples per identification, the low-authority loop identifies poorly on 1024)
RUNS: dict[str, list[str]] = {
    "simubf": ["--algorithm", "xcloe", "--samples", "4096"],
    "fopdt_mpc": [],
    "itcli5": [],
}


@pytest.fixture(scope="module", params=list(RUNS))
def iterated(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[str, Path, dict[str, Any]]:  # fmt: skip
    name = request.param
    d = tmp_path_factory.mktemp(f"iterate_{name}")
    bag = d / "run.mcap"
    out = clid("launch", "--scenario", name, "--iterate", "3", "--initial-model-error", "0.5",
               *RUNS[name], "--record", str(bag), "--json", "--quiet",
               "--log-dir", str(d / "logs"))  # fmt: skip
    return name, bag, json.loads(out.stdout)


def test_the_record_has_the_issue_fields(iterated: tuple[str, Path, dict[str, Any]]) -> None:
    _, _, doc = iterated
    assert doc["state"] == "done" and doc["reason"]
    its = doc["iterations"]
    assert len(its) >= 2  # the initial controller and at least one redesign
    for e in its:
        assert set(e["controller"]) >= {"type", "settings", "R", "S", "T"}
        assert set(e["designed"]) >= {"poles", "bandwidth", "modulus_margin", "delay_margin",
                                      "predicted"}  # fmt: skip
        assert isinstance(e["deployed"], bool) and e["reason"]
        assert all(len(p) == 2 for p in e["designed"]["poles"])
    evaluated = [e for e in its if e["model"] is not None]
    assert len(evaluated) >= 2
    for e in evaluated:
        assert {"A", "B"} <= set(e["model"])
        assert set(e["measured"]) == {"output_variance", "input_variance"}
        assert set(e["designed"]["predicted"]) == {"output_variance", "input_variance"}
        assert e["performance_differential"] >= 0.0
        assert e["validation"]["verdicts"]


def test_deployed_controllers_on_the_true_plant(iterated: tuple[str, Path, dict[str, Any]]) -> None:
    """Computed here from the scenario's true polynomials: no deployed law destabilises the
    plant, each has a modulus margin >= 0.4 on it, and the achieved dominant poles come within
    0.05 of the designed ones at the end, closer than the first design (on the a priori model
    50 % off)."""
    name, _, doc = iterated
    truth = build(name).truth
    dist = []
    for e in doc["iterations"]:
        c = e["controller"]
        ach = achieved_poles(truth.A, truth.B, c)
        assert np.max(np.abs(ach)) < 1.0, f"iteration {e['index']} destabilises {name}"
        mm = margins(truth.A, truth.B, RST.of(c["R"], c["S"], c["T"])).modulus_margin
        assert mm >= 0.4, f"iteration {e['index']}: modulus margin {mm:.3f} on the true plant"
        dist.append(dominant_distance(e["designed"]["poles"], ach))
        # the launcher's own check agrees
        assert e["true_plant"]["dominant_distance"] == pytest.approx(dist[-1], rel=1e-9)
    assert dist[-1] <= 0.05, f"{name}: distances {dist}"
    assert dist[-1] < dist[0], f"{name}: distances {dist}"
    if name != "fopdt_mpc":  # the DMC's closed loop hardly moves with this error: 0.034
        assert dist[0] > 0.05, f"{name}: distances {dist}"


def test_each_identification_re_identifies_offline(iterated: tuple[str, Path, dict[str, Any]]
                                                   ) -> None:  # fmt: skip
    """``clid identify rec.mcap --segment K --samples N`` of every law's samples gives the live
    identification the designer used (and every failed attempt's)."""
    name, bag, doc = iterated
    samples = int(dict(zip(RUNS[name][::2], RUNS[name][1::2], strict=True)).get(
        "--samples", build(name).samples))  # fmt: skip
    algo = RUNS[name][1] if RUNS[name][:1] == ["--algorithm"] else "afcloe"
    laws = []
    for e in doc["iterations"]:
        for a in e.get("attempts", []):
            laws.append((a["switch_index"], a["theta"]))
        if e["model"] is not None and e.get("gate_passed"):
            laws.append((e["switch_index"], e["model"]["theta"]))
    assert laws
    for index, theta in laws:
        out = clid_here("identify", str(bag), "--segment", str(index), "--samples", str(samples),
                   "--algorithm", algo, "--json")  # fmt: skip
        res = json.loads(out.stdout)
        np.testing.assert_allclose(res["theta"], theta, rtol=1e-12, atol=1e-15,
                                   err_msg=f"law {index}")  # fmt: skip


def test_clid_info_lists_every_switch(iterated: tuple[str, Path, dict[str, Any]]) -> None:
    _, bag, doc = iterated
    text = clid_here("info", str(bag)).stdout
    last = max((e["switch_index"] or 0) for e in doc["iterations"] if e["model"] is not None)
    for k in range(last + 1):
        assert f"law {k} " in text, text


@pytest.mark.parametrize("iterated", ["simubf"], indirect=True)  # one scenario for the page
def test_clid_report_adds_the_iteration_page(iterated: tuple[str, Path, dict[str, Any]],
                                             tmp_path: Path) -> None:  # fmt: skip
    """The report of an iterated recording: law 0's identification pages (never the laws
    mixed) and the iteration page with one table row per iteration."""
    _, bag, doc = iterated
    clid_here("report", str(bag), "--out", str(tmp_path / "rep"))
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert '"switch_index": 0' in json.dumps(rep)  # law 0's samples, not the laws mixed
    page = (tmp_path / "rep" / "iteration.html").read_text()
    assert page.count("<tr") >= len(doc["iterations"]) + 1
    for fig in ("iteration_poles.png", "iteration_differential.png", "iteration_steps.png"):
        assert (tmp_path / "rep" / fig).stat().st_size > 1000
