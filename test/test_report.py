"""``clid report`` and ``clid launch --report``: real files, real processes, and the figures'
content checked against numbers computed independently (identify JSON, core.poly, scipy)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.bag.loopdata import load_recording
from clid_ros.cli import build_parser
from clid_ros.core.batch import closed_loop_output
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.poly import RST, sensitivities
from clid_ros.core.scenarios import build
from clid_ros.report import data as report_data
from clid_ros.report import report_from_args
from clid_ros.report.figures import lines_by_gid
from clid_ros.report.html import validation_table

from .rosutil import isolated_ros
from .test_validation import custom_threshold_run, expected_rows

REPO = Path(__file__).resolve().parent.parent
SIMUBF_BAG = REPO / "bags" / "simubf.mcap"
FOPDT_BAG = REPO / "bags" / "fopdt_mpc.mcap"
ALGORITHMS = ("afcloe", "cloe", "fcloe", "xcloe", "rls")
TESTS = ("uncorrelation", "uncorrelation_practical", "pole_closeness", "nu_gap", "fit")
PNGS = (
    "parameters.png",
    "signals.png",
    "uncorrelation.png",
    "poles.png",
    "sensitivity.png",
    "step.png",
    "spectra.png",
    "additive_error.png",
)


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> Iterator[None]:
    with isolated_ros():
        yield


def cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "clid_ros.cli", *args]


def run_all(argvs: list[list[str]], timeout: float = 240) -> list[subprocess.CompletedProcess[str]]:
    """Run commands concurrently (2 cores here); each result as subprocess.run would give it."""
    procs = [
        subprocess.Popen(a, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for a in argvs
    ]
    out = []
    for a, p in zip(argvs, procs, strict=True):
        so, se = p.communicate(timeout=timeout)
        out.append(subprocess.CompletedProcess(a, p.returncode, so, se))
    return out


def ok(proc: subprocess.CompletedProcess[str]) -> subprocess.CompletedProcess[str]:
    assert proc.returncode == 0, f"{' '.join(proc.args)} failed ({proc.returncode}):\n{proc.stderr}"
    return proc


def expected_headline(res: dict[str, Any]) -> str:
    """The first line in words, derived here from the identify JSON's verdicts."""
    failed = [t for t in TESTS if res["validation"]["verdicts"][t] != "pass"]
    if failed:
        return "Validation FAILED: " + ", ".join(failed)
    return f"Validation passed: all {len(TESTS)} tests"


class Page(HTMLParser):
    """The parts of index.html a reader checks: headline, first visible text, table rows."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.table: str | None = None
        self.rows: dict[str, list[dict[str, Any]]] = {}
        self.headline_attrs: dict[str, str | None] = {}
        self.texts: list[tuple[str, str]] = []  # (tag, text) of visible text in body order
        self.ids: dict[str, dict[str, str | None]] = {}
        self.images: list[str] = []
        self.in_body = False
        self.feed(text)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.stack.append(tag)
        if tag == "body":
            self.in_body = True
        if a.get("id"):
            self.ids[a["id"]] = a
        if tag == "h1":
            self.headline_attrs = a
        if tag == "table":
            self.table = a.get("id")
            self.rows.setdefault(self.table or "", [])
        elif tag == "tr" and self.table and any(k.startswith("data-") for k in a):
            self.rows[self.table].append({"attrs": a, "cells": {}})
        elif tag == "td" and self.table and "data-key" in a and self.rows[self.table]:
            self.rows[self.table][-1]["cells"][a["data-key"]] = a["data-value"]
        elif tag == "img":
            self.images.append(a["src"] or "")

    def handle_endtag(self, tag: str) -> None:
        if self.stack and self.stack[-1] == tag:
            self.stack.pop()
        if tag == "table":
            self.table = None

    def handle_data(self, data: str) -> None:
        if self.in_body and data.strip() and self.stack and self.stack[-1] not in ("style",):
            self.texts.append((self.stack[-1], data.strip()))

    def first_visible(self) -> str:
        return self.texts[0][1]


def jval(attr: str | None) -> Any:
    return json.loads(attr) if attr is not None else None


# -- fixtures: one report of the shipped SIMUBF bag with five algorithms, and the identify JSONs --


@pytest.fixture(scope="module")
def simubf(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    out = tmp_path_factory.mktemp("rep") / "simubf"
    argvs = [cmd("report", str(SIMUBF_BAG), "--algorithm", ",".join(ALGORITHMS), "--out", str(out))]
    argvs += [cmd("identify", str(SIMUBF_BAG), "--algorithm", a, "--json") for a in ALGORITHMS]
    procs = [ok(p) for p in run_all(argvs)]
    refs = {a: json.loads(p.stdout) for a, p in zip(ALGORITHMS, procs[1:], strict=True)}
    html = (out / "index.html").read_text(encoding="utf-8")
    return {
        "out": out,
        "stdout": procs[0].stdout,
        "stderr": procs[0].stderr,
        "refs": refs,
        "page": Page(html),
        "json": json.loads((out / "report.json").read_text()),
    }


@pytest.fixture(scope="module")
def inproc(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The same report built in this process, to read the plotted data from the Figures."""
    out = tmp_path_factory.mktemp("rep") / "inproc"
    parser, _ = build_parser()
    args = parser.parse_args(
        ["report", str(SIMUBF_BAG), "--algorithm", ",".join(ALGORITHMS), "--out", str(out)]
    )
    return report_from_args(args)


# -- the command: first line, files, HTML numbers ---------------------------------------------


def test_first_line_says_the_verdict_and_files_are_listed(simubf: dict[str, Any]) -> None:
    lines = simubf["stdout"].splitlines()
    headline = expected_headline(simubf["refs"]["afcloe"])
    assert lines[0] == headline
    page = simubf["page"]
    assert page.first_visible() == headline
    assert page.texts[0][0] == "h1"
    assert jval(page.headline_attrs["data-passed"]) is simubf["refs"]["afcloe"]["passed"]
    out: Path = simubf["out"]
    for name in (*PNGS, "index.html", "comparison.txt", "report.json"):
        assert any(line.split()[:1] == [name] for line in lines), f"{name} not listed"
        assert (out / name).stat().st_size > 500, name
    for name in PNGS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert sorted(page.images) == sorted(PNGS)  # relative links, every figure shown
    assert all(not Path(src).is_absolute() for src in page.images)


def test_html_numbers_equal_identify_json(simubf: dict[str, Any]) -> None:
    ref = simubf["refs"]["afcloe"]
    page = simubf["page"]
    params = page.rows["parameters"]
    assert [r["attrs"]["data-name"] for r in params] == ref["parameter_names"]
    assert [jval(r["attrs"]["data-value"]) for r in params] == ref["theta"]
    stds = [jval(r["attrs"]["data-std"]) for r in params]
    assert all(s > 0 and math.isfinite(s) for s in stds)
    assert [jval(r["attrs"]["data-true"]) for r in params] == [-1.5, 0.7, 1.0, 0.5]
    v = ref["validation"]
    rows = {r["attrs"]["data-test"]: r["attrs"] for r in page.rows["validation"]}
    expected = {
        "uncorrelation": (v["rn_max"], v["rn_threshold"]),
        "uncorrelation_practical": (v["rn_max"], v["rn_practical_threshold"]),
        "pole_closeness": (v["pole_distance"], 0.25),
        "nu_gap": (v["nu_gap"], 0.1),
        "fit": (v["fit_percent"], 50.0),
    }
    for test, (value, bound) in expected.items():
        assert jval(rows[test]["data-value"]) == value, test
        assert jval(rows[test]["data-threshold"]) == bound, test
        assert rows[test]["data-verdict"] == v["verdicts"][test], test
    assert jval(rows["loss"]["data-value"]) == v["loss"]
    assert jval(page.ids["rn"]["data-rn"]) == v["rn"]
    # report.json carries each algorithm's identify JSON unchanged
    assert [r["algorithm"] for r in simubf["json"]["results"]] == list(ALGORITHMS)
    for res in simubf["json"]["results"]:
        assert res == simubf["refs"][res["algorithm"]], res["algorithm"]


def test_html_shows_the_results_own_bounds() -> None:
    """A result validated with non-default thresholds: the page shows those bounds."""
    run = custom_threshold_run()
    expected = expected_rows(run.result["validation"])
    page = Page(validation_table(run.result))
    rows = {r["attrs"]["data-test"]: r["attrs"] for r in page.rows["validation"]}
    for test, (value, bound, ver) in expected.items():
        assert jval(rows[test]["data-value"]) == value, test
        assert jval(rows[test]["data-threshold"]) == bound, test
        assert rows[test]["data-verdict"] == ver and rows[test]["class"] == ver, test
    # … and so does the pole map's caption
    algorithm_run = report_data.AlgorithmRun(
        config=run.estimator.config,
        estimator=run.estimator,
        validation=run.validation,
        result=run.result,
        trajectory=None,  # type: ignore[arg-type]  # the pole map does not read it
        std=run.estimator.std_devs(),
    )
    poles = report_data.pole_map([algorithm_run], run.controller, None)
    assert poles.threshold == 0.0456 and poles.verdict == "pass"


def test_comparison_table_rows_equal_each_identify_json(simubf: dict[str, Any]) -> None:
    rows = simubf["page"].rows["comparison"]
    assert [r["attrs"]["data-algorithm"] for r in rows] == ["nominal", *ALGORITHMS]
    nominal = {k: jval(x) for k, x in rows[0]["cells"].items()}
    assert {k: nominal[k] for k in ("a1", "a2", "b1", "b2")} == {
        "a1": -1.5,
        "a2": 0.7,
        "b1": 1.0,
        "b2": 0.5,
    }
    for row in rows[1:]:
        ref = simubf["refs"][row["attrs"]["data-algorithm"]]
        cells = {k: jval(x) for k, x in row["cells"].items()}
        for name, val in zip(ref["parameter_names"], ref["theta"], strict=True):
            if name[0] in "ab":  # the seed's table: plant parameters (X-CLOE's h are not in it)
                assert cells[name] == val, (ref["algorithm"], name)
            else:
                assert name not in cells
        for key in ("loss", "rn_max", "nu_gap", "pole_distance", "fit_percent"):
            assert cells[key] == ref["validation"][key], (ref["algorithm"], key)
    text = (simubf["out"] / "comparison.txt").read_text()
    assert "OL type identification (RLS)" in text and "Nominal model" in text


# -- the figures' content -----------------------------------------------------------------------


def test_parameter_trajectory_equals_identify_trajectory(inproc: dict[str, Any]) -> None:
    data, rst, _ = load_recording(SIMUBF_BAG)
    cfg = EstimatorConfig("afcloe", na=2, nb=2, d=0, nc=2)
    _, traj = identify(cfg, rst, data.y, data.excitation("setpoint"), data.u)
    lines = lines_by_gid(inproc["figures"]["parameters.png"])
    for i, name in enumerate(("a1", "a2", "b1", "b2")):
        line = lines[f"theta:{name}"]
        assert np.array_equal(line.get_ydata(), traj.theta[:, i]), name
        assert np.array_equal(line.get_xdata(), data.t), name
    truth = build("simubf").truth
    for name, val in zip(("a1", "a2", "b1", "b2"), [*truth.A[1:], *truth.B[1:]], strict=True):
        assert list(lines[f"truth:{name}"].get_ydata()) == [val, val], name
    assert np.array_equal(traj.theta[-1], inproc["results"][0]["theta"])


def test_uncorrelation_bars_and_band(inproc: dict[str, Any], simubf: dict[str, Any]) -> None:
    fig = inproc["figures"]["uncorrelation.png"]
    ax = fig.axes[0]
    heights = [p.get_height() for p in ax.containers[0].patches]
    assert heights == simubf["refs"]["afcloe"]["validation"]["rn"]
    lines = lines_by_gid(fig)
    band = 2.17 / math.sqrt(1024)
    assert_allclose(lines["band:+"].get_ydata(), [band, band], rtol=1e-15)
    assert_allclose(lines["band:-"].get_ydata(), [-band, -band], rtol=1e-15)
    assert_allclose(lines["practical:+"].get_ydata(), [0.15, 0.15], rtol=0)


def test_pole_map_points(inproc: dict[str, Any], simubf: dict[str, Any]) -> None:
    lines = lines_by_gid(inproc["figures"]["poles.png"])
    for alg in ALGORITHMS:
        pc = np.array(simubf["refs"][alg]["validation"]["poles_computed"])
        line = lines[f"computed:{alg}"]
        assert np.array_equal(line.get_xdata(), pc[:, 0]) and np.array_equal(
            line.get_ydata(), pc[:, 1]
        ), alg
    pi = np.array(simubf["refs"]["afcloe"]["validation"]["poles_identified"])
    assert np.array_equal(lines["identified"].get_xdata(), pi[:, 0])
    assert np.array_equal(lines["identified"].get_ydata(), pi[:, 1])
    # the true closed loop: roots of A S + B R, computed here with numpy
    A, B = [1.0, -1.5, 0.7], [0.0, 1.0, 0.5]
    S, R = [1.0, -0.6283, -0.3717], [0.8659, -1.2763, 0.5204]
    P = np.polyadd(np.convolve(A, S), np.convolve(B, R))
    true = np.sort_complex(np.roots(P))
    got = np.sort_complex(lines["truth"].get_xdata() + 1j * lines["truth"].get_ydata())
    assert_allclose(got, true, atol=1e-12)
    circle = lines["unit_circle"]
    assert_allclose(np.hypot(circle.get_xdata(), circle.get_ydata()), 1.0, atol=1e-15)


def test_bode_curves_equal_independent_sensitivities(
    inproc: dict[str, Any], simubf: dict[str, Any]
) -> None:
    ref = simubf["refs"]["afcloe"]
    ctrl = RST.of(ref["controller"]["R"], ref["controller"]["S"], ref["controller"]["T"])
    fig = inproc["figures"]["sensitivity.png"]
    lines = lines_by_gid(fig)
    truth = build("simubf").truth
    for name in ("Syp", "Syr", "Sup", "Syv", "Hyr"):
        f = lines[f"model:{name}"].get_xdata()
        assert f[0] > 0 and f[-1] == 0.5
        w = 2 * np.pi * f
        for curve, (A, B) in (("model", (ref["A"], ref["B"])), ("reference", (truth.A, truth.B))):
            resp = sensitivities(A, B, ctrl)[name].freqresp(w)
            assert_allclose(lines[f"{curve}:{name}"].get_ydata(), 20 * np.log10(np.abs(resp)),
                            rtol=1e-12, atol=1e-12, err_msg=f"{curve} {name}")  # fmt: skip
    assert f"{ref['validation']['nu_gap']:.4f}" in fig.get_suptitle()


def test_step_responses_and_signals(inproc: dict[str, Any], simubf: dict[str, Any]) -> None:
    lines = lines_by_gid(inproc["figures"]["step.png"])
    n = len(lines["step:truth"].get_xdata())
    assert n >= 30
    assert_allclose(
        lines["step:truth"].get_ydata(),
        lfilter([0, 1.0, 0.5], [1, -1.5, 0.7], np.ones(n)),
        rtol=1e-12,
    )
    for alg in ALGORITHMS:
        ref = simubf["refs"][alg]
        assert_allclose(
            lines[f"step:{alg}"].get_ydata(),
            lfilter(ref["B"], ref["A"], np.ones(n)),
            rtol=1e-12,
            err_msg=alg,
        )
    data, rst, meta = load_recording(SIMUBF_BAG)
    sig = lines_by_gid(inproc["figures"]["signals.png"])
    assert np.array_equal(sig["signal:y"].get_ydata(), data.y)
    assert np.array_equal(sig["signal:u"].get_ydata(), data.u)
    assert np.array_equal(sig["signal:r"].get_ydata(), data.r)
    setpoint = meta["controller_description"]["setpoint"]
    assert np.array_equal(sig["signal:x"].get_ydata(), data.r - setpoint)
    ref = simubf["refs"]["afcloe"]
    yhat = closed_loop_output(np.array(ref["A"]), np.array(ref["B"]), rst, data.r)
    assert_allclose(sig["signal:yhat"].get_ydata(), yhat, rtol=0, atol=1e-12)


def hand_welch(x: np.ndarray, seg: int = 256) -> np.ndarray:
    """Welch's two-sided density for 0 ≤ ω ≤ π written out: periodic Hann, 50 % overlap, each
    segment's mean removed, |FFT|² / Σw² averaged (var x = (1/2π)∫Φ dω)."""
    win = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(seg) / seg)
    starts = range(0, x.size - seg + 1, seg // 2)
    pers = [np.abs(np.fft.fft((x[i : i + seg] - x[i : i + seg].mean()) * win)) ** 2
            for i in starts]  # fmt: skip
    return np.mean(pers, axis=0)[: seg // 2 + 1] / np.sum(win**2)


def test_itcli_power_spectra_equal_an_independent_welch(
    inproc: dict[str, Any], simubf: dict[str, Any]
) -> None:
    """spectra.png: Φu of the recorded u and Φε of each model's ε = y − ŷ (ŷ: the closed-loop
    simulation of its identify JSON's A, B) equal a hand-written Welch (1e-10)."""
    data, rst, _ = load_recording(SIMUBF_BAG)
    lines = lines_by_gid(inproc["figures"]["spectra.png"])
    w = lines["psd:u"].get_xdata()
    assert w[0] == 0.0 and w[-1] == pytest.approx(np.pi)
    assert_allclose(10 ** (lines["psd:u"].get_ydata() / 10), hand_welch(data.u), rtol=1e-10)
    for alg in ALGORITHMS:
        ref = simubf["refs"][alg]
        eps = data.y - closed_loop_output(np.array(ref["A"]), np.array(ref["B"]), rst, data.r)
        assert_allclose(10 ** (lines[f"psd:eps:{alg}"].get_ydata() / 10), hand_welch(eps),
                        rtol=1e-9, err_msg=alg)  # fmt: skip


def test_itcli_additive_error_and_sensitivity_equal_direct_sums(
    inproc: dict[str, Any], simubf: dict[str, Any]
) -> None:
    """additive_error.png, per model: |p − p̂| and |Ŝyp| = |ÂS/P̂| summed term by term on
    e^{-jωk} from the identify JSON and the true plant (1e-10); ΔM in the title is 1/max|Ŝyp|."""
    fig = inproc["figures"]["additive_error.png"]
    lines = lines_by_gid(fig)
    truth = build("simubf").truth

    def resp(num: Any, den: Any, w: np.ndarray) -> np.ndarray:
        num, den = np.asarray(num, float), np.asarray(den, float)
        e = lambda c: np.exp(-1j * np.outer(w, np.arange(c.size))) @ c  # noqa: E731
        return np.asarray(e(num) / e(den))

    titles = [ax.get_title() for ax in fig.axes]
    for alg in ALGORITHMS:
        ref = simubf["refs"][alg]
        ctrl = RST.of(ref["controller"]["R"], ref["controller"]["S"], ref["controller"]["T"])
        w = lines[f"additive:{alg}"].get_xdata()
        assert w[0] > 0 and w[-1] == pytest.approx(np.pi)
        err = np.abs(resp(truth.B, truth.A, w) - resp(ref["B"], ref["A"], w))
        assert_allclose(10 ** (lines[f"additive:{alg}"].get_ydata() / 20), err, rtol=1e-10)
        A_, B_ = np.array(ref["A"]), np.array(ref["B"])
        syp = np.abs(resp(np.convolve(A_, ctrl.S), np.convolve(A_, ctrl.S)
                          + np.convolve(B_, ctrl.R), w))  # fmt: skip
        assert_allclose(10 ** (lines[f"syp:{alg}"].get_ydata() / 20), syp, rtol=1e-10)
        assert any(f"ΔM = 1/max|Ŝyp| = {1 / syp.max():.3f}" in t for t in titles), alg
        freq = simubf["json"]["frequency"]
        assert freq["modulus_margin_grid"][alg] == pytest.approx(1 / syp.max(), rel=1e-10)
        assert freq["additive_error_max"][alg] == pytest.approx(err.max(), rel=1e-10)
        assert np.all(np.isfinite(lines[f"sigma:{alg}"].get_ydata()))


def test_constant_input_and_zero_residual_are_notes_not_errors(tmp_path: Path) -> None:
    """A recorded u that is constant (an input channel stuck: CLOE needs only r and y) gives a
    zero input spectrum and a note on the page; an exact model's zero residual a note too."""
    csv = tmp_path / "loop.csv"
    ok(subprocess.run(cmd("simulate", "--scenario", "simubf", "--seed", "4", "--out", str(csv)),
                      capture_output=True, text=True, timeout=120))  # fmt: skip
    rows = csv.read_text().splitlines()
    stuck = [rows[0]] + [",".join([*r.split(",")[:2], "0.25", r.split(",")[3]]) for r in rows[1:]]
    csv.write_text("\n".join(stuck) + "\n")
    out = tmp_path / "rep"
    parser, _ = build_parser()
    argv = ["report", str(csv), "--scenario", "simubf", "--algorithm", "cloe", "--out", str(out)]
    rep = report_from_args(parser.parse_args(argv))
    lines = lines_by_gid(rep["figures"]["spectra.png"])
    assert np.all(np.isneginf(lines["psd:u"].get_ydata()))
    note = f"plant input u is constant over the {len(rows) - 1} samples: zero power spectrum"
    assert note in (out / "index.html").read_text(encoding="utf-8")
    assert (out / "spectra.png").stat().st_size > 5000
    win = report_data.WindowSignals(x=np.ones(50), u=np.ones(50), y=np.zeros(50))
    run = SimpleNamespace(algorithm="cloe", validation=SimpleNamespace(yhat=np.zeros(50)))
    spec = report_data.power_spectra([run], win, 1.0)  # type: ignore[list-item]
    assert spec.notes == ("plant input u is constant over the 50 samples: zero power spectrum",
                          "cloe residual ε is constant over the 50 samples: zero power "
                          "spectrum")  # fmt: skip
    big = np.where(np.arange(50) % 2, 1e308, 1.0)  # y − ŷ overflows on every other sample
    win = report_data.WindowSignals(x=np.ones(50), u=np.arange(50.0), y=big)
    run = SimpleNamespace(algorithm="rls", validation=SimpleNamespace(yhat=-big))
    spec = report_data.power_spectra([run], win, 1.0)  # type: ignore[list-item]
    assert spec.notes == ("rls: 25 samples without a finite y, excitation or ŷ: ε = 0",)
    assert np.all(np.isfinite(spec.residuals["rls"].density))


# -- failing validation, no known scenario, bad input ------------------------------------------


def test_failed_validation_is_the_first_line(tmp_path: Path) -> None:
    rep, ident = run_all(
        [
            cmd("report", str(FOPDT_BAG), "--algorithm", "rls", "--out", str(tmp_path / "r")),
            cmd("identify", str(FOPDT_BAG), "--algorithm", "rls", "--json"),
        ]
    )
    ref = json.loads(ok(ident).stdout)
    assert ref["passed"] is False
    first = ok(rep).stdout.splitlines()[0]
    assert first == expected_headline(ref)
    assert first.startswith("Validation FAILED: uncorrelation")
    page = Page((tmp_path / "r" / "index.html").read_text(encoding="utf-8"))
    assert page.first_visible() == first and page.headline_attrs["class"] == "fail"
    assert not (tmp_path / "r" / "comparison.txt").exists()  # one algorithm: no comparison


def test_csv_without_scenario_compares_with_second_algorithm(tmp_path: Path) -> None:
    csv = tmp_path / "loop.csv"
    ok(
        subprocess.run(
            cmd("simulate", "--scenario", "simubf", "--seed", "4", "--out", str(csv)),
            capture_output=True,
            text=True,
            timeout=120,
        )
    )
    ctrl = [
        "--R",
        "0.8659,-1.2763,0.5204",
        "--S",
        "1,-0.6283,-0.3717",
        "--T",
        "0.11",
        "--na",
        "2",
        "--nb",
        "2",
        "--d",
        "0",
    ]
    out = tmp_path / "new" / "dir"
    rep, ident = run_all(
        [
            cmd("report", str(csv), "--algorithm", "cloe,afcloe", *ctrl, "--out", str(out)),
            cmd("identify", str(csv), "--algorithm", "cloe", *ctrl, "--json"),
        ]
    )
    ref = json.loads(ok(ident).stdout)
    assert ok(rep).stdout.splitlines()[0] == expected_headline(ref)
    page = Page((out / "index.html").read_text(encoding="utf-8"))
    assert [jval(r["attrs"]["data-value"]) for r in page.rows["parameters"]] == ref["theta"]
    assert [jval(r["attrs"]["data-true"]) for r in page.rows["parameters"]] == [None] * 4
    assert [r["attrs"]["data-algorithm"] for r in page.rows["comparison"]] == ["cloe", "afcloe"]


@pytest.mark.parametrize("case", ["missing", "not_a_number", "out_is_a_file", "bad_algorithm"])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, case: str) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,r,u,y\n0,1,0.5,0.1\n1,1,zero,0.2\n")
    out = tmp_path / "out"
    argv = {
        "missing": [str(tmp_path / "nope.mcap"), "--out", str(out)],
        "not_a_number": [str(bad), "--scenario", "simubf", "--out", str(out)],
        "out_is_a_file": [str(SIMUBF_BAG), "--out", str(bad)],
        "bad_algorithm": [str(SIMUBF_BAG), "--algorithm", "cloe,nope", "--out", str(out)],
    }[case]
    proc = subprocess.run(cmd("report", *argv), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("clid report: error: "), proc.stderr
    word = {
        "missing": "nope.mcap",
        "not_a_number": "line 3",
        "out_is_a_file": "--out",
        "bad_algorithm": "'nope'",
    }[case]
    assert word in lines[0]
    assert not out.exists()


# -- clid launch --report ----------------------------------------------------------------------


@pytest.mark.ros
def test_launch_report_equals_live_result(tmp_path: Path) -> None:
    out = tmp_path / "report"
    proc = ok(
        subprocess.run(
            cmd(
                "launch",
                "--scenario",
                "simubf",
                "--seed",
                "2",
                "--samples",
                "300",
                "--report",
                str(out),
                "--json",
                "--quiet",
                "--log-dir",
                str(tmp_path / "logs"),
            ),
            capture_output=True,
            text=True,
            timeout=180,
        )
    )
    live = json.loads(proc.stdout)
    assert f"report written to {out / 'index.html'}" in proc.stderr
    assert (out / "run.mcap").exists()
    page = Page((out / "index.html").read_text(encoding="utf-8"))
    theta = [jval(r["attrs"]["data-value"]) for r in page.rows["parameters"]]
    assert_allclose(theta, live["theta"], rtol=0, atol=1e-12)
    assert page.first_visible() == expected_headline(live)
    rep = json.loads((out / "report.json").read_text())
    assert rep["results"][0]["samples"] == live["samples"] == 300


def test_held_answers_are_reported(tmp_path: Path) -> None:
    """A CSV with 10 % held answers (``clid simulate --hold-fraction``): the page warns and its
    counters table has the identify JSON's late_answers."""
    csv = tmp_path / "held.csv"
    ok(subprocess.run(cmd("simulate", "--scenario", "simubf", "--seed", "4", "--hold-fraction",
                          "0.1", "--out", str(csv)), capture_output=True, text=True))  # fmt: skip
    rep, ident = run_all([cmd("report", str(csv), "--scenario", "simubf", "--out",
                              str(tmp_path / "r")),
                          cmd("identify", str(csv), "--scenario", "simubf", "--json")])  # fmt: skip
    late = json.loads(ok(ident).stdout)["late_answers"]
    ok(rep)
    html = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert f"Warning: {late['count']} of {late['samples']} controller answers were late" in html
    for key in ("count", "longest_run", "samples"):
        assert f'data-key="late_answers_{key}" data-value="{late[key]}"' in html
