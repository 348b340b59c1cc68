"""``clid identify --algorithm arx|armax|oe|bj``: the direct approach on closed-loop data (issue
15, part 1), through the command line, with the CLOE family's JSON and validation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from clid_ros.core.closedloop import simulate
from clid_ros.core.direct import identify_direct
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import write_csv

from .rosutil import clid_here

TRUE_THETA = [-1.5, 0.7, 1.0, 0.5]  # simubf: a1, a2, b1, b2


@pytest.fixture(scope="module")
def csv_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("direct")
    out = {}
    for name, over in (("noisy", None), ("clean", {"plant": {"cl_error_variance": 0.0}})):
        path = d / f"simubf_{name}.csv"
        write_csv(path, simulate(build("simubf", seed=4, samples=2048, overrides=over)))
        out[name] = path
    return out


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj"])
def test_noise_free_closed_loop_gives_the_plant(csv_files: dict[str, Path], method: str) -> None:
    """A noise-free closed loop under a persistently exciting reference: every direct method
    gives the plant exactly (the controller is only used for the validation)."""
    res = json.loads(clid_here("identify", str(csv_files["clean"]), "--scenario", "simubf",
                          "--algorithm", method, "--json").stdout)  # fmt: skip
    assert res["algorithm"] == method
    np.testing.assert_allclose(res["A"], [1.0, -1.5, 0.7], atol=1e-8)
    np.testing.assert_allclose(res["B"], [0.0, 1.0, 0.5], atol=1e-8)
    assert set(res["validation"]["verdicts"]) >= {"uncorrelation", "pole_closeness"}


def test_the_json_has_the_cloe_families_fields(csv_files: dict[str, Path]) -> None:
    direct = json.loads(clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf",
                             "--algorithm", "armax", "--json").stdout)  # fmt: skip
    cloe = json.loads(clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf",
                           "--json").stdout)  # fmt: skip
    for key in ("algorithm", "na", "nb", "d", "A", "B", "samples", "theta", "theta_std",
                "theta_covariance", "error_variance", "injection", "controller", "validation",
                "passed", "source"):  # fmt: skip
        assert key in direct and key in cloe, key
    assert direct["controller"] == cloe["controller"]
    assert set(direct["validation"]) == set(cloe["validation"])
    # ARMAX is simubf's own structure (C = 1 + 1.6 q^-1 + 0.9 q^-2): consistent, and on these
    # 2048 samples within 4 of its own standard deviations of the truth
    err = np.abs(np.array(direct["theta"][:4]) - TRUE_THETA)
    assert np.all(err <= 4 * np.array(direct["theta_std"][:4])), (direct["theta"], err)


def test_core_and_command_line_agree(csv_files: dict[str, Path]) -> None:
    from clid_ros.io.csvio import read_csv

    data = read_csv(csv_files["noisy"])
    setup = build("simubf")
    core = identify_direct(data, "oe", na=2, nb=2, d=0, controller=setup.predictor_controller,
                           injection="setpoint", history=1024)  # fmt: skip
    cli = json.loads(clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf",
                          "--algorithm", "oe", "--history", "1024", "--json").stdout)  # fmt: skip
    assert cli["theta"] == core["theta"]
    assert cli["validation"] == core["validation"]


@pytest.mark.parametrize(("args", "message"), [
    (["--algorithm", "arx", "--prefilter", "1,2"], "expected NUM/DEN"),
    (["--algorithm", "arx", "--prefilter", "1/0,1"], "DEN[0] != 0"),
    (["--algorithm", "arx", "--prefilter", "a/1"], "expected numbers"),
    (["--nd", "2"], "are for the direct methods"),
    (["--algorithm", "oe", "--na", "2", "--nf", "3"], "give one"),
    (["--algorithm", "arx", "--two-pass"], "for the recursive methods"),
])  # fmt: skip
def test_bad_flags_are_one_line(csv_files: dict[str, Path], args: list[str], message: str) -> None:
    proc = clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf", *args,
                     check=False)  # fmt: skip
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) <= 2 and message in proc.stderr, proc.stderr  # usage line + error
    assert "Traceback" not in proc.stderr


def test_prefilter_is_recorded_and_changes_the_fit(csv_files: dict[str, Path]) -> None:
    plain = json.loads(clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf",
                            "--algorithm", "arx", "--json").stdout)  # fmt: skip
    filt = json.loads(clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf",
                           "--algorithm", "arx", "--prefilter", "0.5,0.5/1",
                           "--json").stdout)  # fmt: skip
    assert filt["prefilter"] == {"num": [0.5, 0.5], "den": [1.0]}
    assert plain["prefilter"] is None
    assert filt["theta"] != plain["theta"]


@pytest.mark.parametrize("method", ["arx", "armax", "oe", "bj", "two-stage", "iv"])
def test_no_controller_needed_for_the_fit(csv_files: dict[str, Path], method: str) -> None:
    """A CSV with no scenario and no --R/--S/--T: the methods whose fit needs no controller
    run — the core's fit with the scenario's controller, to 1e-12 (the controller is the
    validation's only) — with ``validation`` null and a note saying why (in the text table
    too); ``indirect`` and the recursive CLOE family refuse in one line (below)."""
    from clid_ros.io.csvio import read_csv

    path = str(csv_files["clean"])
    args = ("--algorithm", method, "--na", "2", "--nb", "2", "--d", "0")
    res = json.loads(clid_here("identify", path, *args, "--json").stdout)
    data = read_csv(csv_files["clean"])
    ref = identify_direct(data, method, na=2, nb=2, d=0,
                          controller=build("simubf").predictor_controller,
                          injection="setpoint", history=1024)  # fmt: skip
    np.testing.assert_allclose(res["theta"], ref["theta"], rtol=0, atol=1e-12)
    assert ref["validation"] is not None
    assert res["controller"] is None and res["validation"] is None and not res["passed"]
    assert "closed-loop validation needs R, S, T" in res["validation_note"]
    if method == "oe":
        text = clid_here("identify", path, *args).stdout
        assert "validation: none (no controller known" in text


@pytest.mark.parametrize("method", ["indirect", "cloe"])
def test_methods_that_need_the_controller_say_so(csv_files: dict[str, Path], method: str) -> None:
    proc = clid_here("identify", str(csv_files["clean"]), "--algorithm", method, "--na", "2",
                "--nb", "2", "--d", "0", check=False)  # fmt: skip
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().endswith("the controller is unknown: give --scenario NAME or "
                                        "--R … --S … [--T …]"), proc.stderr  # fmt: skip


def test_indirect_on_a_high_order_controller_warns(tmp_path: Path) -> None:
    """fopdt_mpc's DMC has deg S = 60: the indirect fit's closed loop has 61 poles, said in
    ``closed_loop_order`` and in one warning line on stderr; simubf's RST (4 poles) gets none."""
    path = tmp_path / "f.csv"
    write_csv(path, simulate(build("fopdt_mpc", seed=0)))
    proc = clid_here("identify", str(path), "--scenario", "fopdt_mpc", "--algorithm", "indirect",
                "--json")  # fmt: skip
    assert json.loads(proc.stdout)["closed_loop_order"] == 61
    assert proc.stderr.count("\n") == 1 and "closed loop r -> y has 61 poles" in proc.stderr


def test_indirect_on_a_low_order_controller_is_quiet(csv_files: dict[str, Path]) -> None:
    proc = clid_here("identify", str(csv_files["noisy"]), "--scenario", "simubf", "--algorithm",
                "indirect", "--json")  # fmt: skip
    assert json.loads(proc.stdout)["closed_loop_order"] == 4 and proc.stderr == ""


def test_butterworth_prefilter_is_scipys_and_keeps_noise_free_exactness(
    csv_files: dict[str, Path],
) -> None:  # fmt: skip
    """``--prefilter butter:2:0.05:0.5``: the recorded L is ``scipy.signal.butter(2, [0.05,
    0.5], 'bandpass')`` (1e-15), its gain is 1 at the band's (warped) centre (1e-12), and the
    noise-free closed loop still gives the plant (1e-8: L filters y and u alike)."""
    from scipy.signal import butter, freqz

    res = json.loads(clid_here("identify", str(csv_files["clean"]), "--scenario", "simubf",
                          "--algorithm", "oe", "--prefilter", "butter:2:0.05:0.5",
                          "--json").stdout)  # fmt: skip
    num, den = butter(2, [0.05, 0.5], btype="bandpass")
    np.testing.assert_allclose(res["prefilter"]["num"], num, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res["prefilter"]["den"], den, rtol=0, atol=1e-15)
    # the analogue prototype's centre, through the bilinear transform's warping
    wc = 2 * np.arctan(np.sqrt(np.tan(np.pi * 0.05 / 2) * np.tan(np.pi * 0.5 / 2)))
    _, h = freqz(res["prefilter"]["num"], res["prefilter"]["den"], worN=[wc])
    assert abs(abs(h[0]) - 1.0) < 1e-12
    np.testing.assert_allclose(res["B"], [0.0, 1.0, 0.5], atol=1e-8)
    low = json.loads(clid_here("identify", str(csv_files["clean"]), "--scenario", "simubf",
                          "--algorithm", "arx", "--prefilter", "butter:3:0:0.3",
                          "--json").stdout)  # fmt: skip
    np.testing.assert_allclose(low["prefilter"]["num"], butter(3, 0.3)[0], atol=1e-15)


BAD_BUTTER = ["butter:2:0.5:0.1", "butter:0:0.1:0.2", "butter:2:0:1", "butter:2:0.1",
              "butter:x:0.1:0.2", "butter:2:-1:0.5"]  # fmt: skip


@pytest.mark.parametrize("text", BAD_BUTTER)
def test_bad_butterworth_is_one_line(csv_files: dict[str, Path], text: str) -> None:
    proc = clid_here("identify", str(csv_files["clean"]), "--scenario", "simubf", "--algorithm",
                "arx", "--prefilter", text, check=False)  # fmt: skip
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "--prefilter" in proc.stderr.strip().splitlines()[-1], proc.stderr
