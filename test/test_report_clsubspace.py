"""``clid report … --algorithm A,cl-subspace`` (issue 14): the closed-loop subspace impulse and step
coefficients with their ± 2σ band against the true plant's and the CLOE model's. Checked against
independent computations: ``identify_cl_subspace`` on the CSV's columns, ``clid identify
--algorithm cl-subspace --json`` on the same file, the true plant's impulse response by
``scipy.signal.lfilter``, the model's from its identify JSON A, B."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.signal import lfilter

from clid_ros.cli import build_parser, main
from clid_ros.core.clsubspace import identify_cl_subspace, validate_cl_subspace
from clid_ros.io.csvio import read_mimo_csv
from clid_ros.report import report_from_args
from clid_ros.report.figures import lines_by_gid

ROWS = 20
#: the SIMUBF plant (clid_ros.core.scenarios "simubf"): B/A with one sample of delay
TRUE_A = [1.0, -1.5, 0.7]
TRUE_B = [0.0, 1.0, 0.5]
FIGURES = ("impulse_response.png", "step_response.png")


@pytest.fixture(scope="module")
def csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("clsub") / "simubf.csv"
    assert main(["simulate", "--scenario", "simubf", "--seed", "4", "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def rep(csv: Path) -> dict[str, Any]:
    out = csv.parent / "rep"
    parser, _ = build_parser()
    argv = ["report", str(csv), "--scenario", "simubf", "--algorithm", "cloe,cl-subspace",
            "--rows", str(ROWS), "--out", str(out)]  # fmt: skip
    return report_from_args(parser.parse_args(argv))


def impulse_of(B: list[float], A: list[float], n: int) -> np.ndarray:
    """g_0 … g_{n−1} of B/A: the filter driven by a unit pulse."""
    pulse = np.zeros(n)
    pulse[0] = 1.0
    return np.asarray(lfilter(B, A, pulse))


def test_report_writes_the_figures_the_json_and_the_captions(rep: dict[str, Any]) -> None:
    out = Path(rep["out_dir"])
    saved = json.loads((out / "report.json").read_text())
    for name in FIGURES:
        assert (out / name).stat().st_size > 5000
        assert name in saved["files"]
    assert saved["algorithms"] == ["cloe"]  # cl-subspace is never a recursive run
    c = saved["cl_subspace"]
    for key in ("impulse", "step", "std", "rows", "cols", "validation", "truth", "models"):
        assert key in c
    assert c["rows"] == ROWS and len(c["impulse"]) == ROWS and len(c["std"]["step"]) == ROWS
    assert set(c["validation"]) == {"whiteness", "fit"}
    html = (out / "index.html").read_text(encoding="utf-8")
    for name in FIGURES:
        assert f'<img src="{name}"' in html
    err = c["truth"]["impulse_max_error"]
    assert f"max |error| against the truth {err:.3g}" in html
    assert "noise estimate whiteness max|RN|" in html


def test_json_equals_identify_cl_subspace_and_clid_identify(
    rep: dict[str, Any], csv: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    c = rep["cl_subspace"]
    _, r, u, y = read_mimo_csv(str(csv))
    res = identify_cl_subspace(r, u, y, ROWS)
    assert_allclose(c["impulse"], res.impulse[:, 0, 0], rtol=0, atol=1e-12)
    assert_allclose(c["step"], res.step[:, 0, 0], rtol=0, atol=1e-12)
    assert_allclose(c["std"]["impulse"], res.impulse_std[:, 0, 0], rtol=0, atol=1e-12)
    assert_allclose(c["std"]["step"], res.step_std[:, 0, 0], rtol=0, atol=1e-12)
    assert c["validation"] == validate_cl_subspace(res, u, y)
    capsys.readouterr()
    assert main(["identify", str(csv), "--algorithm", "cl-subspace", "--rows", str(ROWS),
                 "--json"]) == 0  # fmt: skip
    ident = json.loads(capsys.readouterr().out)
    for key in ("notes", "source"):
        del ident[key]
    assert {k: c[k] for k in ident} == ident  # one JSON builder: the same fields and values


def test_truth_and_cloe_model_against_independent_responses(rep: dict[str, Any]) -> None:
    c = rep["cl_subspace"]
    g = impulse_of(TRUE_B, TRUE_A, ROWS + 1)[1:]
    s = np.cumsum(impulse_of(TRUE_B, TRUE_A, ROWS + 1))[1:]
    assert_allclose(c["truth"]["impulse"], g, rtol=0, atol=1e-12)
    assert_allclose(c["truth"]["step"], s, rtol=0, atol=1e-12)
    imp, std = np.array(c["impulse"]), np.array(c["std"]["impulse"])
    assert c["truth"]["impulse_max_error"] == pytest.approx(np.max(np.abs(imp - g)), abs=1e-12)
    assert c["truth"]["step_max_error"] == pytest.approx(
        np.max(np.abs(np.array(c["step"]) - s)), abs=1e-12
    )
    assert c["truth"]["impulse_within_2sigma"] == pytest.approx(np.mean(np.abs(imp - g) <= 2 * std))
    res = rep["results"][0]
    s_model = np.cumsum(impulse_of(res["B"], res["A"], ROWS + 1))[1:]
    assert_allclose(c["models"]["cloe"]["step"], s_model, rtol=0, atol=1e-12)
    assert c["models"]["cloe"]["step_max_difference"] == pytest.approx(
        np.max(np.abs(np.array(c["step"]) - s_model)), abs=1e-12
    )
    # the estimate is the plant's, not a biased one: within 0.7 of the truth on this record
    # (σ of g_k 0.04–0.22 here), and the CLOE model closer still (its structure is the true one)
    assert c["truth"]["impulse_max_error"] < 0.7
    assert np.max(np.abs(s_model - s)) < c["truth"]["step_max_error"]


def test_figures_plot_the_json_numbers_and_the_band(rep: dict[str, Any]) -> None:
    c = rep["cl_subspace"]
    for name, key in zip(FIGURES, ("impulse", "step"), strict=True):
        fig = rep["figures"][name]
        lines = lines_by_gid(fig)
        k = np.arange(1, ROWS + 1)
        assert_allclose(lines[f"clsub:{key}"].get_xdata(), k)
        assert_allclose(lines[f"clsub:{key}"].get_ydata(), c[key], rtol=0, atol=1e-12)
        assert_allclose(lines[f"truth:{key}"].get_ydata(), c["truth"][key], rtol=0, atol=1e-12)
        model = np.asarray(lines[f"model:{key}:cloe"].get_ydata())
        expect = np.array(c["models"]["cloe"]["step"])
        if key == "impulse":
            expect = np.diff(np.concatenate([[0.0], expect]))  # B[0] = 0: s_0 = 0
        assert_allclose(model, expect, rtol=0, atol=1e-12)
        band = next(col for col in fig.axes[0].collections if col.get_gid() == f"band:{key}")
        ys = band.get_paths()[0].vertices[:, 1]
        mid, two = np.array(c[key]), 2.0 * np.array(c["std"][key])
        assert_allclose(ys.max(), (mid + two).max(), rtol=1e-12)
        assert_allclose(ys.min(), (mid - two).min(), rtol=1e-12)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--algorithm", "cloe,cl-subspace", "--rows", "600"],
         "clid report: error: r, u, y: 1024 samples are too short for rows=600"),
        (["--algorithm", "cloe", "--rows", "10"],
         "clid report: error: --rows and --cols are for --algorithm …,cl-subspace"),
        (["--algorithm", "cl-subspace"],
         "clid report: error: --algorithm: cl-subspace is compared with a CLOE-family model"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line(
    csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    capsys.readouterr()
    code = main(["report", str(csv), "--scenario", "simubf", *extra, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith(message) and err.count("\n") == 1, err
    assert not (tmp_path / "impulse_response.png").exists()


def test_actuator_excitation_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    act = tmp_path / "act.csv"
    assert main(["simulate", "--scenario", "simubf", "--injection", "actuator", "--seed", "4",
                 "--out", str(act)]) == 0  # fmt: skip
    capsys.readouterr()
    code = main(["report", str(act), "--scenario", "simubf", "--algorithm", "cloe,cl-subspace",
                 "--out", str(tmp_path / "rep")])  # fmt: skip
    assert code == 2
    assert capsys.readouterr().err == ("clid report: error: --algorithm: cl-subspace needs "
                                       "setpoint excitation (r), the data excite the actuator "
                                       "(ru)\n")  # fmt: skip


def test_rows_zero_is_an_argparse_error(csv: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["report", str(csv), "--algorithm", "cloe,cl-subspace", "--rows", "0", "--out", "x"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("clid report: error: argument --rows")
