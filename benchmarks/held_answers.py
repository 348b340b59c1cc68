"""Late controller answers and the accuracy of the CLOE family (issue 16, item 1).

A real-time plant holds its previous input when the controller's answer misses its period; the
plant says so (``u_applied``, ``held``) and the estimator takes the applied input into account.
This script measures what that is worth on the SIMUBF plant (Landau, 001_d05c7d16d2c69aac.txt,
"SIMUBF"): the plant holds a random fraction of the answers (``clid simulate --hold-fraction``),
and per algorithm the rms parameter error over seeds is printed for

* ``lockstep``: the same seeds without holds (the baseline);
* ``applied``: with holds, identified with ``u_applied`` (the code as it is);
* ``ignored``: with holds, identified without it (the code before issue 16);

and the ratios applied/lockstep and ignored/lockstep.

    python benchmarks/held_answers.py [--seeds 20] [--samples 4096] [--fractions 0.01,0.1,0.2]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build

TRUE = np.array([-1.5, 0.7, 1.0, 0.5])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--samples", type=int, default=4096)
    ap.add_argument("--fractions", default="0.01,0.1,0.2")
    ap.add_argument("--algorithms", default="cloe,fcloe,afcloe,xcloe")
    args = ap.parse_args()
    fractions = [float(f) for f in args.fractions.split(",")]
    algs = args.algorithms.split(",")
    t0 = time.perf_counter()
    print(f"SIMUBF, N = {args.samples}, {args.seeds} seeds: rms error of a1, a2, b1, b2")
    print(f"{'held':>6} {'algorithm':>9} {'lockstep':>9} {'applied':>9} {'ignored':>9} "
          f"{'applied/lockstep':>17} {'ignored/lockstep':>17}")  # fmt: skip
    for frac in fractions:
        err: dict[str, dict[str, list[np.ndarray]]] = {
            a: {"lockstep": [], "applied": [], "ignored": []} for a in algs
        }
        for seed in range(args.seeds):
            s = build("simubf", seed=seed, samples=args.samples)
            d0 = simulate(s)
            s = build("simubf", seed=seed, samples=args.samples)
            d = simulate(s, hold_fraction=frac, seed=seed)
            ctrl = s.predictor_controller
            for alg in algs:
                cfg = EstimatorConfig(alg, 2, 2, 0)
                for key, data in (("lockstep", (d0.y, d0.r, d0.u)),
                                  ("applied", (d.y, d.r, d.u, d.u_applied)),
                                  ("ignored", (d.y, d.r, d.u))):  # fmt: skip
                    est, _ = identify(cfg, ctrl, *data)
                    err[alg][key].append(est.theta[:4] - TRUE)
        for alg in algs:
            rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in err[alg].items()}
            print(f"{frac:>6.2f} {alg:>9} {rms['lockstep']:>9.4f} {rms['applied']:>9.4f} "
                  f"{rms['ignored']:>9.4f} {rms['applied'] / rms['lockstep']:>17.2f} "
                  f"{rms['ignored'] / rms['lockstep']:>17.2f}")  # fmt: skip
    print(f"({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
