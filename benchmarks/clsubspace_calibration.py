"""Calibration of ``clid_ros.core.clsubspace``'s standard errors against a Monte-Carlo spread.

A SISO closed loop (the plant of ``test/test_clsubspace.py``: ``x⁺ = A x + B u + K e``, ``y = C x
+ e``, ``G = (q⁻¹ + 0.5q⁻²)/(1 − 1.5q⁻¹ + 0.7q⁻²)``, under the discrete PI ``kp = 0.08, ki =
0.03``, ±1 random binary setpoint held 4 samples, innovation σ = 0.1) is simulated for
``--seeds`` noise realisations; each is identified with ``rows = 30`` and ``cols = 2000`` (seed
004 §5.1's sizes, N = 2061 samples). Per coefficient (``g_1 … g_10``, ``s_1 … s_10``, ``l_1 …
l_10``): the Monte-Carlo standard deviation of the estimates, the mean of the reported standard
errors, their ratio (reported / Monte-Carlo: 1 is calibrated, < 1 too narrow), and the coverage
of the ± 2σ̂ band around the truth (the fraction of seeds whose error is within twice the reported
error; 95.4 % for a Gaussian error with calibrated σ̂); per family, how many reported errors
are exactly 0 (none expected: the HAC sum has a positive semi-definite kernel).

``--window W`` sets the Bartlett window of the HAC sums to ``W (rows + 1)`` columns
(``clsubspace.HAC_WINDOW``, default 2, chosen with this script: README, "Closed-loop subspace:
the dynamic matrix").

With ``--mimo``: the test's 2×2 loop (``A = diag(0.8, 0.7)``, coupled ``B``, diagonal PI
``kp = (0.3, 0.4)``, ``ki = (0.1, 0.12)``), ``rows = 20``, ``cols = 2500``; the table has one block
per output/input pair (``g``, ``s``) and per output/noise pair (``l``).

    python benchmarks/clsubspace_calibration.py               # 200 seeds (~10 s)
    python benchmarks/clsubspace_calibration.py --seeds 50
    python benchmarks/clsubspace_calibration.py --mimo --rows 20 --cols 2500
    python benchmarks/clsubspace_calibration.py --window 3
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clid_ros.core import clsubspace
from clid_ros.core.clsubspace import identify_cl_subspace
from test.test_clsubspace import MIMO, SISO, closed_loop, markov


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--cols", type=int, default=2000)
    ap.add_argument("--sigma", type=float, default=0.1)
    ap.add_argument("--coefficients", type=int, default=10)
    ap.add_argument("--mimo", action="store_true", help="the test's 2x2 loop")
    ap.add_argument("--window", type=float, default=clsubspace.HAC_WINDOW,
                    help="Bartlett window of the HAC sums in units of rows + 1")  # fmt: skip
    args = ap.parse_args()
    if not args.window > 0:
        ap.error(f"--window: must be > 0, got {args.window}")
    clsubspace.HAC_WINDOW = args.window
    i, j, kk = args.rows, args.cols, args.coefficients
    n = 2 * (i + 1) + j - 1
    plant = MIMO if args.mimo else SISO
    kp: float | np.ndarray = np.array([0.3, 0.4]) if args.mimo else 0.08
    ki: float | np.ndarray = np.array([0.1, 0.12]) if args.mimo else 0.03
    A, B, C, K = (np.atleast_2d(np.asarray(plant[k], dtype=float)) for k in ("A", "B", "C", "K"))
    g = markov(A, B, C, i)
    lk = np.array([C @ np.linalg.matrix_power(A, k - 1) @ K for k in range(1, kk + 1)])
    truth = {"g": g[:kk], "s": np.cumsum(g, axis=0)[:kk], "l": lk}
    est: dict[str, list[np.ndarray]] = {k: [] for k in truth}
    sd: dict[str, list[np.ndarray]] = {k: [] for k in truth}
    t0 = time.perf_counter()
    for seed in range(args.seeds):
        r, u, y = closed_loop(A, B, C, K, kp=kp, ki=ki, n=n, sigma=args.sigma, seed=seed)
        res = identify_cl_subspace(r, u, y, rows=i, cols=j)
        est["g"].append(res.impulse[:kk])
        sd["g"].append(res.impulse_std[:kk])
        est["s"].append(res.step[:kk])
        sd["s"].append(res.step_std[:kk])
        est["l"].append(res.noise_impulse[1 : kk + 1])
        sd["l"].append(res.noise_std[1 : kk + 1])
    wall = time.perf_counter() - t0
    print(f"{args.seeds} seeds, N = {n}, rows {i}, cols {j}, sigma {args.sigma}, "
          f"{'2x2' if args.mimo else 'SISO'}, HAC window {args.window:g} (rows + 1) "
          f"({wall:.1f} s)")  # fmt: skip
    print(f"{'coef':>9} {'truth':>9} {'bias':>9} {'MC std':>9} {'mean se':>9} {'ratio':>6} "
          f"{'cover2':>6}")  # fmt: skip
    for name in ("g", "s", "l"):
        E, S = np.array(est[name]), np.array(sd[name])  # (seeds, kk, m, q)
        ratios, covers = [], []
        tag = "e" if name == "l" else "u"
        for a in range(E.shape[2]):
            for b in range(E.shape[3]):
                pair = "" if E.shape[2] == E.shape[3] == 1 else f"y{a + 1}/{tag}{b + 1} "
                for k in range(kk):
                    err = E[:, k, a, b] - truth[name][k, a, b]
                    mc = float(np.std(E[:, k, a, b], ddof=1))
                    se = float(np.mean(S[:, k, a, b]))
                    cover = float(np.mean(np.abs(err) <= 2 * S[:, k, a, b]))
                    ratios.append(se / mc)
                    covers.append(cover)
                    label = f"{pair}{name}_{k + 1}"
                    print(f"{label:>9} {truth[name][k, a, b]:9.4f} {float(np.mean(err)):9.4f} "
                          f"{mc:9.4f} {se:9.4f} {se / mc:6.2f} {cover:6.1%}")  # fmt: skip
        print(f"{name}: ratio reported/MC {min(ratios):.2f}–{max(ratios):.2f} (median "
              f"{float(np.median(ratios)):.2f}), ±2σ coverage {min(covers):.1%}–{max(covers):.1%}"
              f" (median {float(np.median(covers)):.1%}), std exactly 0: {int(np.sum(S == 0))} of "
              f"{S.size}")  # fmt: skip


if __name__ == "__main__":
    main()
