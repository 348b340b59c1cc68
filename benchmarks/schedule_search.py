"""Which gain schedule gives each algorithm the best accuracy on SIMUBF (the default table's data).

For every algorithm and candidate schedule (decreasing gain, fixed and variable forgetting), the
rmse of a1, a2, b1, b2 against the nominal model over ``--seeds`` noise realisations of the SIMUBF
closed loop (N = ``--samples``, as ``benchmarks/simubf_table.py``), printed as the ratio to the
rmse of the batch closed-loop output-error optimum (``clid_ros.core.batch.fit_cloe_batch``) on
the same data; the worst ratio over the parameters ranks the schedules. Schedules: CLID's
``lam1``/``lam0`` (001_d05c7d16d2c69aac.txt, "CLID Toolbox").

    nice -n 10 python benchmarks/schedule_search.py --seeds 20
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from clid_ros.core.batch import fit_cloe_batch
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig, GainSchedule, identify
from clid_ros.core.scenarios import build

TRUTH = np.array([-1.5, 0.7, 1.0, 0.5])
#: decreasing gain, fixed forgetting, variable forgetting lam1(0) = 0.95…0.995, lam0 = 0.98…0.999
CANDIDATES = [(1.0, 1.0), (0.999, 1.0), (0.998, 1.0)] + [
    (l1, l0) for l1 in (0.95, 0.97, 0.98, 0.99, 0.995) for l0 in (0.98, 0.99, 0.995, 0.999)
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--algorithms", default="afcloe,cloe,fcloe,xcloe,rls")
    ap.add_argument("--candidates", help="schedules lam1/lam0,… (default: the grid above)")
    args = ap.parse_args()
    algs = args.algorithms.split(",")
    if args.candidates:
        CANDIDATES[:] = [tuple(float(x) for x in c.split("/")) for c in args.candidates.split(",")]
    t0 = time.perf_counter()
    est = {(a, c): [] for a in algs for c in CANDIDATES}
    batch = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        setup = build("simubf", seed=seed, samples=args.samples)
        data = simulate(setup)
        ctrl = setup.predictor_controller
        r = data.excitation()
        for a in algs:
            for c in CANDIDATES:
                cfg = EstimatorConfig(a, 2, 2, 0, nc=2, schedule=GainSchedule(lam1=c[0], lam0=c[1]))
                e, _ = identify(cfg, ctrl, data.y, r, data.u, two_pass=a == "fcloe")
                est[a, c].append(e.theta[:4])
        th0 = est[algs[0], CANDIDATES[0]][-1]
        batch.append(fit_cloe_batch(data.y, r, ctrl, 2, 2, 0, theta0=th0)[0])

    def rmse(x: list[np.ndarray]) -> np.ndarray:
        return np.sqrt(np.mean((np.array(x) - TRUTH) ** 2, axis=0))

    ref = rmse(batch)
    print(f"SIMUBF, N = {args.samples}, seeds {args.first_seed}…{args.first_seed + args.seeds - 1};"
          " batch CL-OE rmse "
          + ", ".join(f"{x:.4f}" for x in ref))  # fmt: skip
    print(f"{'algorithm':<8}{'lam1':>7}{'lam0':>7}   rmse / batch CL-OE rmse: a1     a2     b1"
          "     b2    worst")  # fmt: skip
    for a in algs:
        rows = sorted(((rmse(est[a, c]) / ref, c) for c in CANDIDATES), key=lambda t: t[0].max())
        for ratio, c in rows:
            print(f"{a:<8}{c[0]:>7}{c[1]:>7}{'':27}" + "".join(f"{x:>7.2f}" for x in ratio)
                  + f"{ratio.max():>7.2f}")  # fmt: skip
    print(f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
