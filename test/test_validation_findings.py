"""Regression tests of the validation findings of issue 11's reliability campaign.

Each failed on the code before the issue (commit ebf44ee) and passes now (the CLI guard of the
1e308/inf file excepted, see its docstring):

* ``fit_oe`` on ``y`` = 1e308 next to ``inf`` never returned (``lstsq`` of the ARX start,
  LAPACK ``DLASCL parameter number 4``);
* every ``y`` = 1e308 drove the estimate to non-finite coefficients and ``poly.roots`` raised
  ``LinAlgError``;
* orders longer than the data (``--na 2000`` on 1024 samples) raised ``ValueError`` in RN;
* all columns ×1e150: the squares of RN overflowed and RN = 0 "passed".

Only names that existed before the issue are imported, so the file runs against the old code
(``PYTHONPATH=/work/wt/base``) too. Reference facts: RN, fit and ν-gap are invariant and the loss
homogeneous of degree 2 in a common scale of the data; RN from its formula
(001_d05c7d16d2c69aac.txt, "« Uncorrelation » Test") on ε divided by 1e300 (no square overflows).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

import clid_ros
from clid_ros.core.batch import closed_loop_output
from clid_ros.core.closedloop import LoopData
from clid_ros.core.errors import DataError, ModelError
from clid_ros.core.poly import RST, roots
from clid_ros.core.validation import validate

#: the checkout whose clid_ros is under test (the subprocess imports the same one)
REPO = Path(clid_ros.__file__).resolve().parents[1]
TRUE_A = np.array([1.0, -1.5, 0.7])
TRUE_B = np.array([0.0, 1.0, 0.5])


def test_fit_oe_with_1e308_next_to_inf_ends_with_a_data_error() -> None:
    """Before: ``lstsq`` of the ARX start never returned (LAPACK ``DLASCL parameter number
    4``). Run in a subprocess so that a hang fails the test instead of stalling the run."""
    code = textwrap.dedent(
        """
        import numpy as np
        from clid_ros.core.batch import fit_oe
        from clid_ros.core.errors import DataError
        rng = np.random.default_rng(0)
        u, y = rng.standard_normal(1024), rng.standard_normal(1024)
        y[88], y[89] = 1e308, np.inf
        try:
            fit_oe(u, y, 2, 2)
        except DataError as exc:
            print("DataError:", exc)
        """
    )
    env = dict(os.environ, PYTHONPATH=str(REPO))
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env
        )
    except subprocess.TimeoutExpired:
        pytest.fail("fit_oe hangs on y = 1e308 next to inf")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("DataError: y has non-finite samples"), out.stdout


@pytest.mark.timeout(60)
def test_validate_with_1e308_next_to_inf_is_computed_without_overflow(
    simubf: LoopData, simubf_ctrl: RST
) -> None:
    """The awk repro of issue 11 (``y`` = 1e308 on one row, ``inf`` on the next), validated
    with the true model: the RN are those of the formula on data divided by 1e300 (before: the
    squares overflowed and RN = 0 "passed"), the fit fails."""
    y = simubf.y.copy()
    y[88], y[89] = 1e308, np.inf
    r = simubf.excitation()
    v = validate(TRUE_A, TRUE_B, simubf_ctrl, y, r, na=2, nb=2, d=0)
    ok = np.isfinite(y)
    yhat = closed_loop_output(TRUE_A, TRUE_B, simubf_ctrl, r)[ok]
    e = (y[ok] / 1e300) - yhat / 1e300  # RN is invariant to scaling ε alone
    e = e - e.mean()
    N = e.size
    expected = [np.dot(e[i:], yhat[: N - i]) / N / math.sqrt(np.mean(e**2) * np.mean(yhat**2))
                for i in range(3)]  # fmt: skip
    assert_allclose(v.rn, expected, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(v.rn[1:])) > 0
    assert v.verdicts["fit"] == "fail" and not v.passed


def test_validate_of_a_diverged_model_is_a_data_error(simubf: LoopData, simubf_ctrl: RST) -> None:
    """Every ``y`` = 1e308 drove the estimate to ``[0, 0, inf, 0]``: ``LinAlgError`` in
    ``poly.roots`` before."""
    y = np.full(1024, 1e308)
    with pytest.raises(DataError, match="non-finite coefficients"):
        validate([1.0, 0.0, 0.0], [0.0, np.inf, 0.0], simubf_ctrl, y, simubf.excitation(),
                 na=2, nb=2, d=0)  # fmt: skip
    with pytest.raises(ModelError, match="finite"):
        roots([1.0, np.inf, 0.0])
    with pytest.raises(ModelError, match="negligible"):
        roots([1e-320, 1.0, 1e10])


def test_validate_of_constant_1e308_output_fails_without_traceback(
    simubf: LoopData, simubf_ctrl: RST
) -> None:
    v = validate(TRUE_A, TRUE_B, simubf_ctrl, np.full(1024, 1e308), simubf.excitation(),
                 na=2, nb=2, d=0)  # fmt: skip
    assert v.verdicts["uncorrelation"] == "fail", "ε is a pure offset: RN not computable"
    assert v.verdicts["fit"] == "fail" and not v.passed
    assert v.as_dict()["rn_max"] is None


def test_orders_longer_than_the_data_are_a_clear_data_error(
    simubf: LoopData, simubf_ctrl: RST
) -> None:
    """``--na 2000`` on 1024 samples: a ``ValueError`` from ``np.dot`` before."""
    A = np.r_[1.0, np.zeros(2000)]
    with pytest.raises(DataError, match="not enough data"):
        validate(A, TRUE_B, simubf_ctrl, simubf.y, simubf.excitation(), na=2000, nb=2, d=0)


def test_data_times_1e150_give_the_statistics_of_the_unscaled_data(
    simubf: LoopData, simubf_ctrl: RST
) -> None:
    """All columns ×1e150: RN "passed" by overflow (RN = 0) before."""
    r = simubf.excitation()
    ref = validate(TRUE_A, TRUE_B, simubf_ctrl, simubf.y, r, na=2, nb=2, d=0)
    big = validate(TRUE_A, TRUE_B, simubf_ctrl, simubf.y * 1e150, r * 1e150, na=2, nb=2, d=0)
    assert_allclose(big.rn, ref.rn, rtol=1e-9, atol=1e-12, err_msg="RN is scale invariant")
    assert_allclose(big.fit_percent, ref.fit_percent, rtol=1e-9)
    assert_allclose(big.loss, ref.loss * 1e300, rtol=1e-9)
    assert_allclose(big.nu_gap, ref.nu_gap, rtol=1e-6, atol=1e-9)
    assert big.verdicts == ref.verdicts


@pytest.fixture(scope="module")
def simubf_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    csv = tmp_path_factory.mktemp("cli") / "x.csv"
    subprocess.run([sys.executable, "-m", "clid_ros.cli", "simulate", "--scenario", "simubf",
                    "--out", str(csv)], env=dict(os.environ, PYTHONPATH=str(REPO)), check=True,
                   capture_output=True, timeout=120)  # fmt: skip
    return csv


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param({89: "1e308", 90: "inf"}, id="1e308-then-inf"),
        pytest.param("na2000", id="na-2000-on-1024-samples"),
    ],
)
def test_clid_identify_ends_with_one_line_in_finite_time(
    tmp_path: Path, simubf_csv: Path, edit: dict[int, str] | str
) -> None:
    """The CLI repros of issue 11 (``clid simulate``, then the awk edit of the ``y`` column, or
    ``--na 2000``): exit status 2 with one ``clid identify: error: …`` line, never a traceback
    or a hang. ``--na 2000`` printed a ``ValueError`` traceback before; the 1e308/inf file
    already ended at the estimator's divergence check before this issue's validation work (a
    guard here: the hang itself is pinned by the ``fit_oe`` test above)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cli = [sys.executable, "-m", "clid_ros.cli"]
    csv = simubf_csv
    extra: list[str] = []
    if isinstance(edit, dict):
        lines = csv.read_text().splitlines()
        for row, value in edit.items():  # awk's NR counts the header as row 1
            cells = lines[row].split(",")
            cells[3] = value
            lines[row] = ",".join(cells)
        csv = tmp_path / "h.csv"
        csv.write_text("\n".join(lines) + "\n")
    else:
        extra = ["--na", "2000"]
    try:
        out = subprocess.run([*cli, "identify", str(csv), "--scenario", "simubf", *extra],
                             env=env, capture_output=True, text=True, timeout=120)  # fmt: skip
    except subprocess.TimeoutExpired:
        pytest.fail("clid identify hangs")
    err = out.stderr.strip().splitlines()
    assert out.returncode == 2, out.stderr
    assert len(err) == 1 and err[0].startswith("clid identify: error: "), out.stderr
