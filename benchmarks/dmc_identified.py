"""The column's DMC with a given dynamic matrix on a setpoint step: IAE against the true model.

Issue 14's closing note: "the DMC using the identified dynamic matrix tracks a setpoint step with
the same performance (IAE within 10 %) as the DMC using the true one, starting from a model 50 %
off". Plant: 004_58c3dc5b85f23eba.txt §5.2 (the 2 × 2 column, T = 2, noise-free here); DMC:
``clid_ros.core.mimo.COLUMN_DMC`` (P = 30, M = 5, N = 60, Γ = 1, Λ = 3). Setpoint steps
``r = (1, 0)`` and ``r = (0, 1)`` from rest, 100 samples each; IAE = T Σ |r − y| over both
outputs. Rows:

* ``true``: the plant's own step coefficients (the baseline, ratio 1);
* ``off x1.5`` / ``off x0.5``: every gain and time constant × 1.5 / × 0.5 (dead times kept): the
  "model 50 % off" the identification starts from;
* ``identified``: ``--step-model FILE.npy``, an array ``(N, 2, 2)`` of step coefficients
  ``s_1 … s_N`` (row ``k-1`` = ``s_k``, e.g. ``step[1:]`` of ``clid identify --algorithm
  cl-subspace`` on ``clid simulate --scenario seed004-column``), or :func:`iae_table` called with
  ``identified=`` — the one call for that leg once the identification lands.

Usage: ``nice -n 10 .venv/bin/python benchmarks/dmc_identified.py [--step-model FILE.npy]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clid_ros.core import mimo

SETPOINTS = ((1.0, 0.0), (0.0, 1.0))
SAMPLES = 100


def off_model(factor: float) -> np.ndarray:
    """The column's step model with gains and time constants × ``factor``."""
    d = mimo.COLUMN_DMC
    els = mimo.scaled_first_order(mimo.SEED004_COLUMN["G"], gain=factor, tau=factor)
    return mimo.dmc_step_model(mimo.MimoPlant.transfer_matrix(els, 2.0), d["n"])


def iae(step_model: np.ndarray | None) -> list[float]:
    """IAE of each setpoint step of :data:`SETPOINTS` (``None``: the true model)."""
    return [mimo.column_dmc_iae(step_model, setpoint=r, samples=SAMPLES) for r in SETPOINTS]


def iae_table(identified: np.ndarray | None = None) -> list[tuple[str, list[float]]]:
    rows = [
        ("true", iae(None)),
        ("off x1.5", iae(off_model(1.5))),
        ("off x0.5", iae(off_model(0.5))),
    ]
    if identified is not None:
        n = mimo.COLUMN_DMC["n"]
        model = np.asarray(identified, dtype=float)
        if model.shape[0] < n:  # hold the last coefficient (the DMC's own convention)
            model = np.concatenate([model, np.repeat(model[-1:], n - model.shape[0], axis=0)])
        rows.append(("identified", iae(model)))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--step-model", type=Path, default=None, help="(N, 2, 2) step coefficients")
    args = ap.parse_args()
    identified = None if args.step_model is None else np.load(args.step_model)
    rows = iae_table(identified)
    base = rows[0][1]
    print(
        f"{'model':<12}{'IAE r=(1,0)':>14}{'IAE r=(0,1)':>14}{'ratio':>9}{'ratio':>9}  within 10 %"
    )
    for name, vals in rows:
        ratios = [v / b for v, b in zip(vals, base, strict=True)]
        ok = "yes" if max(abs(q - 1.0) for q in ratios) <= 0.10 else "no"
        print(f"{name:<12}{vals[0]:>14.4f}{vals[1]:>14.4f}{ratios[0]:>9.3f}{ratios[1]:>9.3f}  {ok}")
    if identified is None:
        print("identified: not run (give --step-model FILE.npy, an (N, 2, 2) step model)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
