"""The iteration page of ``clid report`` (issue 13): a designer record built by hand from known
polynomials (SIMUBF's true plant, RSTs of ``design_rst`` at two bandwidths on a perturbed and on
an identified model), its data checked against independent numpy computations, its figures
against the data, and the page of a real recording written with the project's bag writer and
reported by a real ``clid report`` process."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.bag.writer import BagWriter
from clid_ros.core.design import design_rst, margins
from clid_ros.core.errors import DataError
from clid_ros.core.poly import RST
from clid_ros.report import iteration as it
from clid_ros.report.figures import lines_by_gid
from clid_ros.wire import JointStateEncoder

from .bagdamage import encode_string, write_loop
from .test_report import Page, jval

#: SIMUBF's true plant (001_d05c7d16d2c69aac.txt, "File SIMUBF")
A_TRUE = [1.0, -1.5, 0.7]
B_TRUE = [0.0, 1.0, 0.5]
#: the a priori design model (gain and dynamics off) and the model identified under C0
A0, B0 = [1.0, -1.4, 0.6], [0.0, 1.3, 0.6]
A1, B1 = [1.0, -1.49, 0.695], [0.0, 1.02, 0.49]
RHO = 0.1
BASE_FILES = {"index.html", "parameters.png", "signals.png", "uncorrelation.png", "poles.png",
              "sensitivity.png", "step.png", "spectra.png", "additive_error.png",
              "report.json"}  # fmt: skip
ITERATION_FILES = {"iteration.html", "iteration_poles.png", "iteration_differential.png",
                   "iteration_steps.png", "iteration_additive_error.png"}  # fmt: skip


def entry(index: int, d: Any, model: tuple[list[float], list[float]], identified: Any,
          measured: dict[str, float] | None, predicted: dict[str, float] | None,
          candidates: list[dict[str, Any]], reason: str) -> dict[str, Any]:  # fmt: skip
    """An iteration entry in the schema of ``Iteration.as_dict`` (core.iteration)."""
    jp = None if predicted is None else predicted["output_variance"] + RHO * predicted[
        "input_variance"]  # fmt: skip
    jm = None if measured is None else measured["output_variance"] + RHO * measured[
        "input_variance"]  # fmt: skip
    diff = None if jp is None or jm is None else abs(jp - jm)
    return {
        "index": index,
        "controller": {
            "type": "rst",
            "settings": {"R": d.R, "S": d.S, "T": d.T},
            "R": d.R,
            "S": d.S,
            "T": d.T,
        },
        "authority": d.bandwidth,
        "design_model": {"A": model[0], "B": model[1]},
        "designed": {
            "poles": d.poles,
            "bandwidth": d.bandwidth,
            "modulus_margin": d.modulus_margin,
            "delay_margin": d.delay_margin_s,
            "authority": d.bandwidth,
            "detuned": False,
            "predicted": predicted,
        },
        "switch_stamp": None if index == 0 else 1_000_000_000 + 200 * 10**9,
        "model": None
        if identified is None
        else {
            "algorithm": "afcloe",
            "na": 2,
            "nb": 2,
            "d": 0,
            "A": identified[0],
            "B": identified[1],
        },
        "validation": None,
        "passed": None if identified is None else True,
        "measured": measured,
        "performance_differential": diff,
        "relative_differential": None if diff is None or jm is None else diff / jm,
        "deployed": True,
        "reason": reason,
        "candidates": candidates,
    }


@pytest.fixture(scope="module")
def designs() -> tuple[Any, Any]:
    c0 = design_rst(A0, B0, bandwidth=0.2, sample_time=1.0)
    c1 = design_rst(A1, B1, bandwidth=0.4, sample_time=1.0)
    return c0, c1


@pytest.fixture(scope="module")
def record(designs: tuple[Any, Any]) -> dict[str, Any]:
    c0, c1 = designs
    cands = [
        {"authority": 0.2, "accepted": True, "modulus_margin": 0.73, "predicted_cost": 1.2,
         "predicted_differential": 0.02},
        {"authority": 0.4, "accepted": True, "modulus_margin": 0.63, "predicted_cost": 1.1,
         "predicted_differential": 0.08},
        {"authority": 0.8, "accepted": False, "modulus_margin": 0.41, "predicted_cost": 1.0,
         "predicted_differential": 0.45},
        {"authority": 1.6, "accepted": False, "refused": "modulus margin 0.21 < 0.5"},
    ]  # fmt: skip
    e0 = entry(
        0,
        c0,
        (A0, B0),
        (A1, B1),
        {"output_variance": 1.3, "input_variance": 0.4},
        {"output_variance": 1.0, "input_variance": 0.5},
        [],
        "initial controller",
    )
    e1 = entry(1, c1, (A1, B1), None, None, None, cands,
               "highest authority of 4 candidates whose predicted differential (8.0 %) and "
               "modulus margin (0.630) hold")  # fmt: skip
    return {"state": "running", "reason": "", "method": "rst",
            "authority": {"from": 0.2, "to": 1.6, "meaning": "bandwidth w0 [rad/s] (higher = "
                          "more authority)"},
            "threshold": 0.3, "rho": RHO, "max_iterations": 3,
            "iterations": [e0, e1]}  # fmt: skip


# -- independent computations --------------------------------------------------------------------


def np_poles(A: list[float], B: list[float], R: list[float], S: list[float]) -> np.ndarray:
    """Roots of A S + B R by numpy only (z-plane, trailing zeros trimmed)."""
    a_s, b_r = np.convolve(A, S), np.convolve(B, R)
    P = np.zeros(max(a_s.size, b_r.size))
    P[: a_s.size] += a_s
    P[: b_r.size] += b_r
    P = np.trim_zeros(P, "b")
    return np.roots(P)


def same_set(a: np.ndarray, b: np.ndarray, tol: float = 1e-9) -> None:
    assert a.size == b.size
    for z in a:
        assert np.min(np.abs(b - z)) <= tol, (z, b)


def test_achieved_poles_are_the_roots_of_AS_plus_BR(record: dict[str, Any]) -> None:
    rep = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0)
    assert rep.achieved_on == "truth"
    for p, e in zip(rep.poles, record["iterations"], strict=True):
        c = e["controller"]
        same_set(p.achieved, np_poles(A_TRUE, B_TRUE, c["R"], c["S"]))
        designed = np.array([complex(*z) for z in e["designed"]["poles"]])
        same_set(p.designed, designed, 0.0)
        # the record's designed poles are those of the design model: check the record itself
        dm = e["design_model"]
        des_full = np_poles(dm["A"], dm["B"], c["R"], c["S"])
        for z in designed:
            assert np.min(np.abs(des_full - z)) < 1e-8
        assert p.stable is True and p.achieved_on == "truth"
        assert np.all(np.diff(np.abs(p.achieved)) <= 1e-15)  # dominant first
    ident = rep.poles[0].identified
    c0 = record["iterations"][0]["controller"]
    same_set(ident, np_poles(A1, B1, c0["R"], c0["S"]))
    assert rep.poles[1].identified is None  # not identified under C1 yet


def test_pole_distance_against_an_independent_computation(record: dict[str, Any]) -> None:
    rep = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0)
    for p, e in zip(rep.poles, record["iterations"], strict=True):
        c = e["controller"]
        ach = np_poles(A_TRUE, B_TRUE, c["R"], c["S"])
        des = sorted((complex(*z) for z in e["designed"]["poles"]), key=abs, reverse=True)[:2]
        expected = max(min(abs(z - a) for a in ach) for z in des)
        assert p.distance == pytest.approx(expected, abs=1e-12)
        assert 0.0 < p.distance < 0.5
    # C0 was designed on the model off by much more than C1's: it misses the designed poles more
    assert rep.poles[0].distance > rep.poles[1].distance
    assert math.isnan(it.pole_distance([], [0.5]))
    assert it.pole_distance([[0.5, 0.1], [0.5, -0.1], [0.1, 0.0]], np.array([0.5 + 0.1j, 0.5]))\
        == pytest.approx(0.1, abs=1e-15)  # fmt: skip


def test_without_truth_the_achieved_loop_is_the_identified_model(record: dict[str, Any]) -> None:
    rep = it.iteration_report(record, None, 1.0)
    assert rep.achieved_on == "model"
    p0, p1 = rep.poles
    c0 = record["iterations"][0]["controller"]
    same_set(p0.achieved, np_poles(A1, B1, c0["R"], c0["S"]))
    assert p0.achieved_on == "model"
    assert p1.achieved is None and p1.achieved_on == "none" and math.isnan(p1.distance)
    assert rep.steps[1].achieved is None
    assert "identified under that controller" in it.captions(rep)["iteration_poles.png"]
    assert "true plant" in it.captions(it.iteration_report(record, (A_TRUE, B_TRUE), 1.0))[
        "iteration_poles.png"]  # fmt: skip


def test_step_responses_designed_and_achieved(record: dict[str, Any]) -> None:
    ts = 0.5
    rep = it.iteration_report(record, (A_TRUE, B_TRUE), ts)
    for s, e in zip(rep.steps, record["iterations"], strict=True):
        c, dm = e["controller"], e["design_model"]
        n = s.t.size
        assert_allclose(s.t, np.arange(n) * ts, rtol=0, atol=0)
        for (A, B), y in (((dm["A"], dm["B"]), s.designed), ((A_TRUE, B_TRUE), s.achieved)):
            P = np.convolve(A, c["S"])
            P[: len(np.convolve(B, c["R"]))] += np.convolve(B, c["R"])
            ref = lfilter(np.convolve(B, c["T"]), P, np.ones(n))
            assert_allclose(y, ref, rtol=0, atol=1e-12)
            # T = P(1)/B(1) with an integrator in S: unit static gain on any plant
            assert np.sum(np.convolve(B, c["T"])) / np.sum(P) == pytest.approx(1.0, abs=1e-12)
            long = it.closed_loop_step(A, B, RST.of(c["R"], c["S"], c["T"]), 3000)
            assert long[-1] == pytest.approx(1.0, abs=1e-9)
            assert abs(y[-1] - 1.0) < 0.02  # the plotted span reaches the steady state


def test_table_rows(record: dict[str, Any]) -> None:
    rep = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0)
    r0, r1 = rep.rows
    e0 = record["iterations"][0]
    assert r0.j_measured == pytest.approx(1.3 + RHO * 0.4, abs=1e-15)
    assert r0.j_predicted == pytest.approx(1.0 + RHO * 0.5, abs=1e-15)
    assert r0.differential == e0["performance_differential"]
    assert r0.relative_differential == e0["relative_differential"]
    assert r0.modulus_margin == e0["designed"]["modulus_margin"]
    assert r0.pole_distance == rep.poles[0].distance
    c = e0["controller"]
    assert r0.achieved_modulus_margin == pytest.approx(
        margins(A_TRUE, B_TRUE, RST.of(c["R"], c["S"], c["T"])).modulus_margin, abs=1e-12
    )
    assert r0.passed is True and r0.gate_passed is None  # no gate in this record
    gated = json.loads(json.dumps(record))
    gated["iterations"][0].update(gate_passed=False, relative_differential=math.inf)
    g0 = it.iteration_report(gated, None, 1.0).rows[0]
    assert g0.gate_passed is False and g0.relative_differential == math.inf
    assert 'data-key="gate_passed" data-value="false">FAIL<' in it.table_html(
        it.iteration_report(gated, None, 1.0)
    )
    assert 'data-key="relative_differential" data-value="null">n/a<' in it.table_html(
        it.iteration_report(gated, None, 1.0)
    )
    assert r1.j_measured is None and r1.relative_differential is None
    assert r1.reason.startswith("highest authority")
    # the differential curves: candidates as listed, the measured point of C0 at its authority
    dc = rep.differential
    (cs,) = dc.candidates
    assert cs.index == 1
    assert_allclose(cs.authority, [0.2, 0.4, 0.8, 1.6])
    assert_allclose(cs.differential[:3], [0.02, 0.08, 0.45])
    assert math.isnan(cs.differential[3]) and cs.accepted.tolist() == [True, True, False, False]
    assert cs.refused == ("1.6: modulus margin 0.21 < 0.5",)
    assert dc.measured_index.tolist() == [0]
    assert_allclose(dc.measured_authority, [e0["authority"]])
    assert_allclose(dc.measured_differential, [e0["relative_differential"]])
    assert_allclose(dc.predicted_uy, [[0.5, 1.0]])
    assert_allclose(dc.measured_uy, [[0.4, 1.3]])


def test_figures_plot_the_data(record: dict[str, Any]) -> None:
    rep = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0)
    lines = lines_by_gid(it.poles_figure(rep))
    for p in rep.poles:
        assert_allclose(lines[f"designed:{p.index}"].get_xdata(), p.designed.real)
        assert_allclose(lines[f"achieved:{p.index}"].get_ydata(), p.achieved.imag)
    assert "identified:0" in lines and "identified:1" not in lines
    lines = lines_by_gid(it.steps_figure(rep))
    for s in rep.steps:
        assert_allclose(lines[f"step_designed:{s.index}"].get_ydata(), s.designed)
        assert_allclose(lines[f"step_achieved:{s.index}"].get_ydata(), s.achieved)
    fig = it.differential_figure(rep)
    lines = lines_by_gid(fig)
    assert_allclose(lines["candidates:1"].get_xdata(), [0.2, 0.4, 0.8, 1.6])
    assert_allclose(lines["accepted:1"].get_ydata(), [2.0, 8.0])
    assert_allclose(lines["rejected:1"].get_ydata(), [45.0])
    assert_allclose(lines["refused:1"].get_xdata(), [1.6])
    assert_allclose(lines["measured"].get_ydata(), 100 * rep.differential.measured_differential)
    assert_allclose(lines["threshold"].get_ydata(), [30.0, 30.0])
    assert_allclose(lines["perf:measured"].get_xydata(), [[0.4, 1.3]])
    # λ / Λ methods: less is more authority, the axis is reversed
    pid = {**record, "method": "pid"}
    ax = it.differential_figure(it.iteration_report(pid, None, 1.0)).axes[0]
    lo, hi = ax.get_xlim()
    assert lo > hi


def test_additive_error_per_iteration_equals_direct_sums(record: dict[str, Any]) -> None:
    """Each iteration's |p − p̂| (its identified model against the truth) and |Ŝyp| = |ÂS/P̂|
    under its controller, summed term by term on e^{-jωk} (1e-10); no model or no truth: no
    curve, and the panel says why."""

    def resp(num: Any, den: Any, w: np.ndarray) -> np.ndarray:
        num, den = np.asarray(num, float), np.asarray(den, float)
        e = lambda c: np.exp(-1j * np.outer(w, np.arange(c.size))) @ c  # noqa: E731
        return np.asarray(e(num) / e(den))

    rep = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0)
    fig = it.additive_figure(rep)
    lines = lines_by_gid(fig)
    e0 = record["iterations"][0]
    A_, B_ = e0["model"]["A"], e0["model"]["B"]
    R, S = e0["controller"]["R"], e0["controller"]["S"]
    w = lines["additive:0"].get_xdata()
    assert w[0] > 0 and w[-1] == pytest.approx(np.pi)
    err = np.abs(resp(B_TRUE, A_TRUE, w) - resp(B_, A_, w))
    assert_allclose(10 ** (lines["additive:0"].get_ydata() / 20), err, rtol=1e-10)
    P = np.convolve(A_, S) + np.convolve(B_, R)
    syp = np.abs(resp(np.convolve(A_, S), P, w))
    assert_allclose(10 ** (lines["syp_model:0"].get_ydata() / 20), syp, rtol=1e-10)
    assert "syp_true:1" in lines and "additive:1" not in lines  # iteration 1: no model yet
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert "|p − p̂|: no model identified yet" in texts
    no_truth = it.additive_figure(it.iteration_report(record, None, 1.0))
    assert not any(g.startswith("additive:") for g in lines_by_gid(no_truth))
    assert "|p − p̂|: true plant unknown" in [t.get_text() for ax in no_truth.axes
                                              for t in ax.texts]  # fmt: skip


def test_many_iterations_panels_are_capped(record: dict[str, Any]) -> None:
    e = record["iterations"][0]
    many = {**record, "iterations": [{**e, "index": k} for k in range(15)]}
    rep = it.iteration_report(many, (A_TRUE, B_TRUE), 1.0)
    assert len(rep.rows) == 15
    shown = [p.index for p in it.panel_items(rep.poles)]
    assert shown == [*range(11), 14]
    lines = lines_by_gid(it.poles_figure(rep))
    assert "designed:14" in lines and "designed:12" not in lines


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r.update(iterations={"a": 1}), "iterations: must be a list"),
        (lambda r: r["iterations"][1]["controller"].pop("S"), "iteration 1: S must be"),
        (lambda r: r["iterations"][0].update(index="zero"), "index must be an integer"),
        (lambda r: r["iterations"][0]["design_model"].update(B="x"), "design_model: B must"),
    ],
)
def test_malformed_record_is_one_line(record: dict[str, Any], change: Any, message: str) -> None:
    bad = json.loads(json.dumps(record))
    change(bad)
    with pytest.raises(DataError, match=message) as exc:
        it.iteration_report(bad, None, 1.0)
    assert "\n" not in str(exc.value) and str(exc.value).startswith("designer record: ")


# -- a real recording, a real `clid report` ------------------------------------------------------


def write_designer_run(path: Path, record: dict[str, Any], samples: int = 300,
                       extra: list[str] | None = None) -> Path:  # fmt: skip
    """SIMUBF's true plant under C0 (the record's first controller) with a ±1 setpoint, recorded
    as the recorder does: the controller description (scenario simubf), /clid/y and /clid/u at
    1 s, the designer's record (and ``extra`` designer messages before it), and a second
    description when C1 is switched in at the end."""
    c0 = record["iterations"][0]["controller"]
    desc = {"type": "rst", "rst": {k: c0[k] for k in "RST"}, "linear": True,
            "injection": "setpoint", "sample_time": 1.0, "scenario": "simubf",
            "setpoint": 0.0, "model": {"na": 2, "nb": 2, "d": 0}}  # fmt: skip
    R, S, T = (np.asarray(c0[k]) for k in "RST")
    enc_y = JointStateEncoder(["y"])
    enc_u = JointStateEncoder(["u", "u_c", "r", "x"])
    rng = np.random.default_rng(7)
    y = np.zeros(samples + 3)
    u = np.zeros(samples + 3)
    r = np.zeros(samples + 3)
    start = 1_000_000_000
    with BagWriter(path, chunk_size=4096) as w:
        for topic in ("/clid/controller/description", it.DESIGNER_TOPIC):
            w.add_topic(topic, "std_msgs/msg/String", [])
        w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
        w.add_topic("/clid/u", "sensor_msgs/msg/JointState", [])
        w.write("/clid/controller/description", encode_string(json.dumps(desc)), 0, 0)
        for k in range(2, samples + 2):
            y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + u[k - 1] + 0.5 * u[k - 2] \
                + 0.02 * rng.standard_normal()  # fmt: skip
            r[k] = 1.0 if (k // 13) % 2 else -1.0
            u[k] = (T[0] * r[k] - R[0] * y[k] - R[1] * y[k - 1] - R[2] * y[k - 2]
                    - S[1] * u[k - 1] - S[2] * u[k - 2])  # fmt: skip
            stamp = start + (k - 2) * 1_000_000_000
            w.write("/clid/y", enc_y.encode(stamp, [y[k]]), stamp, stamp)
            w.write("/clid/u", enc_u.encode(stamp, [u[k], u[k], r[k], r[k]]), stamp + 1, stamp)
        end = start + samples * 1_000_000_000
        for text in extra or []:
            w.write(it.DESIGNER_TOPIC, encode_string(text), end, end)
        w.write(it.DESIGNER_TOPIC, encode_string(json.dumps(record)), end + 1, end + 1)
        c1 = record["iterations"][1]["controller"]
        desc2 = {**desc, "rst": {k: c1[k] for k in "RST"}, "switch_stamp": end + 2,
                 "switch_index": 1}  # fmt: skip
        w.write("/clid/controller/description", encode_string(json.dumps(desc2)), end + 2,
                end + 2)  # fmt: skip
    return path


def clid(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "clid_ros.cli", *args], capture_output=True,
                          text=True, timeout=240)  # fmt: skip


def test_clid_report_adds_the_iteration_page(tmp_path: Path, record: dict[str, Any]) -> None:
    older = {**record, "state": "running", "iterations": record["iterations"][:1]}
    bag = write_designer_run(tmp_path / "run.mcap", record, extra=["not json", json.dumps(older)])
    assert it.read_designer_record(bag) == it.RecordRead(record, 3, 1)
    out = tmp_path / "rep"
    proc = clid("report", str(bag), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    listed = {line.split()[0] for line in proc.stdout.splitlines()[2:] if line.startswith("  ")}
    assert listed == BASE_FILES | ITERATION_FILES
    for name in ITERATION_FILES - {"iteration.html"}:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert (out / name).stat().st_size > 5000, name
    page = Page((out / "iteration.html").read_text(encoding="utf-8"))
    assert sorted(page.images) == sorted(ITERATION_FILES - {"iteration.html"})
    expected = it.iteration_report(record, (A_TRUE, B_TRUE), 1.0, unreadable=1)
    rows = page.rows["iterations"]
    assert [int(r["attrs"]["data-index"]) for r in rows] == [0, 1]
    assert [jval(r["cells"]["passed"]) for r in rows] == [True, None]
    for row, ref in zip(rows, expected.rows, strict=True):
        for key in ("authority", "modulus_margin", "pole_distance", "j_measured", "j_predicted",
                    "relative_differential", "achieved_modulus_margin"):  # fmt: skip
            assert jval(row["cells"][key]) == getattr(ref, key), key
    text = " ".join(t for _, t in page.texts)
    assert "true plant" in text and "1 designer message(s)" in text
    index = Page((out / "index.html").read_text(encoding="utf-8"))
    assert "iteration" in index.ids
    assert "iteration.html" in (out / "index.html").read_text(encoding="utf-8")
    rep_json = json.loads((out / "report.json").read_text())
    assert rep_json["iteration"]["achieved_on"] == "truth"
    assert [r["pole_distance"] for r in rep_json["iteration"]["rows"]] == [
        p.distance for p in expected.poles]  # fmt: skip
    assert set(rep_json["files"]) == BASE_FILES | ITERATION_FILES


def test_recording_without_designer_record_has_no_iteration_page(tmp_path: Path) -> None:
    bag = write_loop(tmp_path / "loop.mcap")
    assert it.read_designer_record(bag) is None
    out = tmp_path / "rep"
    proc = clid("report", str(bag), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert {p.name for p in out.iterdir()} == BASE_FILES
    html = (out / "index.html").read_text(encoding="utf-8")
    assert "iteration" not in html
    assert "iteration" not in json.loads((out / "report.json").read_text())


def test_unreadable_designer_record_is_one_line(tmp_path: Path, record: dict[str, Any]) -> None:
    bag = tmp_path / "bad.mcap"
    with BagWriter(bag) as w:
        w.add_topic(it.DESIGNER_TOPIC, "std_msgs/msg/String", [])
        w.write(it.DESIGNER_TOPIC, encode_string("[1, 2]"), 1, 1)
    with pytest.raises(DataError, match="none of the 1 messages on /clid/designer/iteration"):
        it.read_designer_record(bag)
    broken = json.loads(json.dumps(record))
    broken["iterations"][1]["design_model"]["B"] = "oops"
    bag2 = write_designer_run(tmp_path / "broken.mcap", broken, samples=120)
    proc = clid("report", str(bag2), "--out", str(tmp_path / "rep"))
    assert proc.returncode != 0
    err = proc.stderr.strip()
    assert "\n" not in err and "Traceback" not in err
    assert err.startswith("clid report: error: designer record: iteration 1: design_model: B")
