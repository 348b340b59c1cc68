"""Calibration of ``clid_ros.core.clsubspace``'s standard errors against a Monte-Carlo spread.

A SISO closed loop (the plant of ``test/test_clsubspace.py``: ``x⁺ = A x + B u + K e``, ``y = C x
+ e``, ``G = (q⁻¹ + 0.5q⁻²)/(1 − 1.5q⁻¹ + 0.7q⁻²)``, under the discrete PI ``kp = 0.08, ki =
0.03``, ±1 random binary setpoint held 4 samples, innovation σ = 0.1) is simulated for
``--seeds`` noise realisations; each is identified with ``rows = 30`` and ``cols = 2000`` (seed
004 §5.1's sizes, N = 2061 samples). Per coefficient (``g_1 … g_10``, ``s_1 … s_10``, ``l_1 …
l_10``): the Monte-Carlo standard deviation of the estimates, the mean of the reported standard
errors, their ratio (reported / Monte-Carlo: 1 is calibrated, < 1 too narrow), and the coverage
of the ± 2σ̂ band around the truth (the fraction of seeds whose error is within twice the reported
error; 95.4 % for a Gaussian error with calibrated σ̂).

    python benchmarks/clsubspace_calibration.py               # 200 seeds (~30 s)
    python benchmarks/clsubspace_calibration.py --seeds 50
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clid_ros.core.clsubspace import identify_cl_subspace
from test.test_clsubspace import SISO, closed_loop, markov


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--cols", type=int, default=2000)
    ap.add_argument("--sigma", type=float, default=0.1)
    ap.add_argument("--coefficients", type=int, default=10)
    args = ap.parse_args()
    i, j, kk = args.rows, args.cols, args.coefficients
    n = 2 * (i + 1) + j - 1
    A, B, C, K = (np.asarray(SISO[k], dtype=float) for k in ("A", "B", "C", "K"))
    g = markov(A, B, C, i)[:, 0, 0]
    truth = {
        "g": g[:kk],
        "s": np.cumsum(g)[:kk],
        "l": np.array(
            [(C @ np.linalg.matrix_power(A, k - 1) @ K).item() for k in range(1, kk + 1)]
        ),
    }
    est: dict[str, list[np.ndarray]] = {k: [] for k in truth}
    sd: dict[str, list[np.ndarray]] = {k: [] for k in truth}
    t0 = time.perf_counter()
    for seed in range(args.seeds):
        r, u, y = closed_loop(A, B, C, K, kp=0.08, ki=0.03, n=n, sigma=args.sigma, seed=seed)
        res = identify_cl_subspace(r, u, y, rows=i, cols=j)
        est["g"].append(res.impulse[:kk, 0, 0])
        sd["g"].append(res.impulse_std[:kk, 0, 0])
        est["s"].append(res.step[:kk, 0, 0])
        sd["s"].append(res.step_std[:kk, 0, 0])
        est["l"].append(res.noise_impulse[1 : kk + 1, 0, 0])
        sd["l"].append(res.noise_std[1 : kk + 1, 0, 0])
    wall = time.perf_counter() - t0
    print(f"{args.seeds} seeds, N = {n}, rows {i}, cols {j}, sigma {args.sigma} "
          f"({wall:.1f} s)")  # fmt: skip
    print(f"{'coef':>5} {'truth':>9} {'bias':>9} {'MC std':>9} {'mean se':>9} {'ratio':>6} "
          f"{'cover2':>6}")  # fmt: skip
    for name in ("g", "s", "l"):
        E, S = np.array(est[name]), np.array(sd[name])
        ratios, covers = [], []
        for k in range(kk):
            err = E[:, k] - truth[name][k]
            mc = float(np.std(E[:, k], ddof=1))
            se = float(np.mean(S[:, k]))
            cover = float(np.mean(np.abs(err) <= 2 * S[:, k]))
            ratios.append(se / mc)
            covers.append(cover)
            print(f"{name}_{k + 1:<3d} {truth[name][k]:9.4f} {float(np.mean(err)):9.4f} {mc:9.4f} "
                  f"{se:9.4f} {se / mc:6.2f} {cover:6.1%}")  # fmt: skip
        print(f"{name}: ratio reported/MC {min(ratios):.2f}–{max(ratios):.2f} (median "
              f"{float(np.median(ratios)):.2f}), ±2σ coverage {min(covers):.1%}–{max(covers):.1%}"
              f" (median {float(np.median(covers)):.1%})")  # fmt: skip


if __name__ == "__main__":
    main()
