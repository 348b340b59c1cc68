"""``clid simulate`` / ``clid identify`` as a user runs them: real processes, real files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import read_csv

SIMUBF_R = "0.8659,-1.2763,0.5204"
SIMUBF_S = "1,-0.6283,-0.3717"


def clid(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run(
        [sys.executable, "-m", "clid_ros.cli", *args], capture_output=True, text=True, timeout=120
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"clid {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def simubf_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "simubf.csv"
    clid("simulate", "--scenario", "simubf", "--seed", "4", "--out", str(out))
    return out


def test_simulate_writes_exact_round_trip(simubf_csv: Path) -> None:
    data = read_csv(simubf_csv)
    ref = simulate(build("simubf", seed=4))
    assert simubf_csv.read_text().splitlines()[0] == "t,r,u,y"
    assert len(data) == 1024
    for name in ("t", "r", "u", "y"):
        assert np.array_equal(getattr(data, name), getattr(ref, name)), name


def test_simulate_actuator_has_ru_column(tmp_path: Path) -> None:
    out = tmp_path / "act.csv"
    clid("simulate", "--scenario", "fopdt_mpc", "--seed", "1", "--injection", "actuator",
         "--samples", "300", "--out", str(out))  # fmt: skip
    assert out.read_text().splitlines()[0] == "t,r,u,y,ru"
    data = read_csv(out)
    assert data.ru is not None and len(data) == 300
    # u = controller output + ru; the reference is the constant setpoint
    assert np.all(data.r == 0.0)
    assert set(np.round(np.unique(data.ru), 12)) == {-1.0, 1.0}


@pytest.mark.parametrize("algorithm", ["rls", "cloe", "fcloe", "afcloe", "xcloe"])
def test_identify_json_equals_library(simubf_csv: Path, algorithm: str) -> None:
    res = json.loads(
        clid("identify", str(simubf_csv), "--algorithm", algorithm, "--na", "2", "--nb", "2",
             "--d", "0", "--R", SIMUBF_R, "--S", SIMUBF_S, "--T", "0.11", "--json").stdout
    )  # fmt: skip
    for key in ("algorithm", "na", "nb", "d", "A", "B", "samples", "validation"):
        assert key in res, key
    v = res["validation"]
    for key in ("rn", "rn_threshold", "rn_max", "loss", "nu_gap", "poles_computed",
                "poles_identified", "fit_percent", "verdicts"):  # fmt: skip
        assert key in v, key
    assert ("C" in res) == (algorithm == "xcloe")
    assert res["samples"] == 1024
    assert res["A"][0] == 1.0 and res["B"][0] == 0.0 and len(res["B"]) == 3
    assert_allclose(v["rn_threshold"], 2.17 / 32, rtol=1e-12)
    assert len(v["rn"]) == 3  # i = 0 .. max(na, nb + d)
    data = read_csv(simubf_csv)
    ctrl = build("simubf").controller.to_rst()
    est, _ = identify(EstimatorConfig(algorithm, 2, 2, 0), ctrl, data.y, data.r, data.u)
    assert_allclose(res["theta"], est.theta, rtol=0, atol=1e-12, err_msg=algorithm)


def test_identify_scenario_defaults_and_table(simubf_csv: Path) -> None:
    out = clid("identify", str(simubf_csv), "--scenario", "simubf").stdout
    assert "algorithm afcloe" in out and "uncorrelation" in out and "nu-gap" in out


def test_identify_cloe_family_is_close_to_truth(simubf_csv: Path) -> None:
    res = json.loads(clid("identify", str(simubf_csv), "--scenario", "simubf",
                          "--algorithm", "fcloe", "--two-pass", "--json").stdout)  # fmt: skip
    assert_allclose(res["A"], [1, -1.5, 0.7], atol=0.1)
    assert_allclose(res["B"], [0, 1, 0.5], atol=0.2)
    assert res["validation"]["verdicts"]["uncorrelation"] == "pass"


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("t,r,y\n0,1,2\n", "missing column(s) u"),
        ("t,r,u,y\n0,1,2,3\n1,1,abc,3\n", "line 3: column 'u': 'abc' is not a number"),
        ("t,r,u,y\n0,1,2,3\n1,1,,3\n", "line 3: column 'u': '' is not a number"),
        ("t,r,u,y\n0,1,2,3\n1,1,2\n", "line 3: 3 cells, the header has 4"),
        ("t,r,u,y\n1,1,2,3\n0,1,2,3\n", "line 3: time stamps must increase"),
        ("", "empty file"),
    ],
)
def test_identify_bad_csv(tmp_path: Path, content: str, message: str) -> None:
    f = write(tmp_path / "bad.csv", content)
    proc = clid("identify", str(f), "--scenario", "simubf", check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--na", "-1"], "na must be >= 0"),
        (["--nb", "0"], "nb must be >= 1"),
        # the flags share the node parameters' ranges (clid_ros/settings.py), checked first
        (["--lam1", "1.5"], "--lam1: lam1 must be in "),
        (["--lam1", "0"], "--lam1: lam1 must be in "),
        (["--lam0", "-0.1"], "--lam0: lam0 must be in "),
        (["--fin", "0"], "--fin: fin must be in [1e-09, 1000000000000.0]"),
    ],
)
def test_identify_bad_settings(simubf_csv: Path, args: list[str], message: str) -> None:
    proc = clid("identify", str(simubf_csv), "--scenario", "simubf", *args, check=False)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_identify_controller_errors(simubf_csv: Path) -> None:
    proc = clid("identify", str(simubf_csv), "--na", "2", "--nb", "2", "--d", "0", check=False)
    assert proc.returncode == 2 and "controller is unknown" in proc.stderr
    proc = clid("identify", str(simubf_csv), "--na", "2", "--nb", "2", "--d", "0",
                "--R", "1", "--S", "1,-2.5", check=False)  # fmt: skip
    assert proc.returncode == 2 and "unstable controller" in proc.stderr
    proc = clid("identify", str(simubf_csv), "--scenario", "simubf", "--R", "1,x", "--S", "1",
                check=False)  # fmt: skip
    assert proc.returncode == 2 and "--R: expected comma-separated numbers" in proc.stderr
    proc = clid("identify", str(simubf_csv), "--na", "2", "--nb", "2", "--R", "1", "--S", "1",
                check=False)  # fmt: skip
    assert proc.returncode == 2 and "--d is required" in proc.stderr


def test_identify_missing_file(tmp_path: Path) -> None:
    proc = clid("identify", str(tmp_path / "nope.csv"), "--scenario", "simubf", check=False)
    assert proc.returncode == 2 and "no such file" in proc.stderr


def test_nan_samples_are_skipped_and_counted(tmp_path: Path, simubf_csv: Path) -> None:
    lines = simubf_csv.read_text().splitlines()
    cells = lines[500].split(",")
    cells[3] = "nan"
    lines[500] = ",".join(cells)
    f = write(tmp_path / "nan.csv", "\n".join(lines) + "\n")
    res = json.loads(clid("identify", str(f), "--scenario", "simubf", "--algorithm", "cloe",
                          "--json").stdout)  # fmt: skip
    assert res["counters"]["skipped_nonfinite_y"] == 1
    assert res["validation"]["samples"] == 1023
    assert all(np.isfinite(res["theta"]))


def test_clid_info_imports_neither_scipy_nor_ros() -> None:
    """`clid info` reads a recording with numpy and mcap alone: scipy's signal, optimize and
    linalg (what validation, the plants and the controllers need; 0.6 s to import) and rclpy stay
    out of the process. (numba, while core.kernels imports it, brings in scipy's top level.)"""
    bag = Path(__file__).resolve().parent.parent / "bags" / "simubf.mcap"
    code = (
        "import sys\nfrom clid_ros.cli import main\n"
        f"rc = main(['info', {str(bag)!r}])\n"
        "heavy = sorted(set(sys.modules) & {'scipy.signal', 'scipy.optimize', 'scipy.linalg',"
        " 'rclpy', 'matplotlib'})\n"
        "print('heavy:', heavy, file=sys.stderr)\nsys.exit(rc or (3 if heavy else 0))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "paired samples" in proc.stdout


def test_a_closed_stdout_is_quiet(simubf_csv: Path) -> None:
    """``clid identify … | true`` (the reader gone before the output is written: a pipe to
    ``head``): no error line, the status of a Unix tool ended by SIGPIPE (141), not the
    ``[Errno 32] Broken pipe`` error of before."""
    proc = subprocess.Popen([sys.executable, "-m", "clid_ros.cli", "identify", str(simubf_csv),
                             "--scenario", "simubf", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader goes away before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == ""
