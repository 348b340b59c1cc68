"""Monte-Carlo reproduction of seed 001's "Closed Loop Statistical Validation" table (SIMUBF).

For each algorithm: mean ± standard deviation of a1, a2, b1, b2 over ``--seeds`` noise
realisations of the SIMUBF closed loop (``clid_ros.core.scenarios``, N = ``--samples``), the mean
closed-loop error variance R(0), the mean RN(max), and how often the uncorrelation test
|RN(i)| ≤ 2.17/√N passes. The seed's single-realisation values are printed underneath for
comparison, plus an independent batch closed-loop output-error fit (scipy least squares) as the
reference the recursive CLOE family should agree with, and each row's rmse per parameter (against
the nominal model) as a ratio to the batch fit's.

The rows without a schedule in their name use each algorithm's default gain schedule (an
``EstimatorConfig`` given none: ``clid_ros.core.estimators.DEFAULT_SCHEDULES``), or
``--lam1``/``--lam0`` when given. Run it on another checkout's code (the base) with
``PYTHONPATH=DIR``.

    python benchmarks/simubf_table.py                 # N = 1024, 50 seeds
    python benchmarks/simubf_table.py --samples 8192  # the CLOE-family errors shrink
    PYTHONPATH=DIR python benchmarks/simubf_table.py   # the base code's defaults
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import clid_ros
from clid_ros.core.batch import fit_cloe_batch
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import ALGORITHM_TITLES, EstimatorConfig, GainSchedule, identify
from clid_ros.core.scenarios import build
from clid_ros.core.validation import validate

TRUTH = np.array([-1.5, 0.7, 1.0, 0.5])
ORDER = ["afcloe", "cloe", "fcloe", "xcloe", "xcloe_dg", "xcloe_vf", "rls"]
#: X-CLOE's convergence condition 1/C − λ2/2 strictly positive real (001_d05c7d16d2c69aac.txt,
#: "X-CLOE Properties") fails for SIMUBF's C = 1 + 1.6q⁻¹ + 0.9q⁻² (min Re 1/C(e^jω) = −3.0), so
#: with a decreasing gain its noise parameters converge slowly; variable forgetting
#: (0.95 < lam1, lam0 < 1) forgets the initial transient. X-CLOE is printed with its default
#: schedule, with a decreasing gain and with CLID's usual variable forgetting .95/.995.
FIXED = {
    "xcloe_dg": GainSchedule(lam1=1.0, lam0=1.0),
    "xcloe_vf": GainSchedule(lam1=0.95, lam0=0.995),
}
TITLES = dict(ALGORITHM_TITLES, xcloe_dg="X-CLOE (decreasing gain)",
              xcloe_vf="X-CLOE (var. forget. .95/.995)")  # fmt: skip
#: the acceptance bound of issue 11 item 4: default rows within 1.2× the batch CL-OE rmse
BOUND = 1.2
SEED_TABLE = {  # 001_d05c7d16d2c69aac.txt, "File SIMUBF – comparison of identified models"
    "afcloe": (-1.4689, 0.6699, 0.991, 0.5276, 0.03176, 0.0092),
    "cloe": (-1.476, 0.6674, 0.9592, 0.4862, 0.03181, 0.0284),
    "fcloe": (-1.4692, 0.6704, 0.9591, 0.5152, 0.03175, 0.0085),
    "xcloe": (-1.49, 0.6822, 0.9668, 0.3775, 0.0312, 0.0237),
    "rls": (-1.3991, 0.6034, 0.975, 0.508, 0.0323, 0.0843),
}


def rmse(thetas: list[np.ndarray]) -> np.ndarray:
    return np.sqrt(np.mean((np.array(thetas) - TRUTH) ** 2, axis=0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1024)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--lam1", type=float, help="lam1 of the default rows (default: each "
                    "algorithm's)")  # fmt: skip
    ap.add_argument("--lam0", type=float, help="lam0 of the default rows")
    ap.add_argument("--injection", default="setpoint", choices=["setpoint", "actuator"])
    args = ap.parse_args()
    t0 = time.perf_counter()
    theta = {a: [] for a in ORDER}
    r0 = {a: [] for a in ORDER}
    rnmax = {a: [] for a in ORDER}
    passes = {a: 0 for a in ORDER}
    used: dict[str, GainSchedule] = {}
    batch = []
    batch_diff = []
    for seed in range(args.seeds):
        setup = build("simubf", injection=args.injection, seed=seed, samples=args.samples)
        data = simulate(setup)
        ctrl = setup.predictor_controller
        r = data.excitation()
        for key in ORDER:
            alg = key.split("_")[0]
            cfg = EstimatorConfig(alg, 2, 2, 0, nc=2)  # the algorithm's default schedule
            if key in FIXED:
                cfg = cfg.with_(schedule=FIXED[key])
            elif args.lam1 is not None or args.lam0 is not None:
                sch = cfg.schedule
                lam1 = sch.lam1 if args.lam1 is None else args.lam1
                lam0 = sch.lam0 if args.lam0 is None else args.lam0
                cfg = cfg.with_(schedule=GainSchedule(lam1=lam1, lam0=lam0))
            used[key] = cfg.schedule
            est, _ = identify(cfg, ctrl, data.y, r, data.u, two_pass=alg == "fcloe")
            m = est.model()
            v = validate(m.A, m.B, ctrl, data.y, r, na=2, nb=2, d=0)
            theta[key].append(est.theta[:4])
            r0[key].append(v.loss)
            rnmax[key].append(v.rn_max)
            passes[key] += v.verdicts["uncorrelation"] == "pass"
            if key == "afcloe":
                th_b, _ = fit_cloe_batch(data.y, r, ctrl, 2, 2, 0, theta0=est.theta[:4])
                batch.append(th_b)
                batch_diff.append(np.abs(th_b - est.theta[:4]))
    elapsed = time.perf_counter() - t0
    n = args.samples
    print(f"SIMUBF closed-loop statistical validation: N = {n}, {args.seeds} noise seeds, "
          f"{args.injection} injection, F0 = 1000 I; validation bound 2.17/sqrt(N) = "
          f"{2.17 / np.sqrt(n):.4f}; code: {clid_ros.__file__}")  # fmt: skip
    head = f"{'Method':<30}" + "".join(f"{c:>17}" for c in ("a1", "a2", "b1", "b2"))
    print(head + f"{'R(0)':>9}{'RN(max)':>9}{'uncorr. pass':>14}")
    print(f"{'Nominal model':<30}" + "".join(f"{x:>17.4f}" for x in TRUTH))
    for alg in ORDER:
        th = np.array(theta[alg])
        mean, std = th.mean(0), th.std(0)
        cells = "".join(f"{m:>10.4f} ±{s:.3f}" for m, s in zip(mean, std, strict=True))
        print(f"{TITLES[alg]:<30}{cells}{np.mean(r0[alg]):>9.4f}"
              f"{np.mean(rnmax[alg]):>9.4f}{passes[alg]:>9d}/{args.seeds}")  # fmt: skip
    thb = np.array(batch)
    cells = "".join(f"{m:>10.4f} ±{s:.3f}" for m, s in zip(thb.mean(0), thb.std(0), strict=True))
    print(f"{'batch CL output error (scipy)':<30}{cells}")
    print()
    print("mean |error| of the mean estimate vs the nominal model:")
    for alg in ORDER:
        err = np.abs(np.mean(theta[alg], 0) - TRUTH)
        print(f"  {TITLES[alg]:<30}" + "".join(f"{e:>10.4f}" for e in err))
    print("AF-CLOE vs independent batch CL-OE fit, mean |difference| per parameter: "
          + ", ".join(f"{x:.4f}" for x in np.mean(batch_diff, 0)))  # fmt: skip
    print()
    ref = rmse(batch)
    print(f"rmse per parameter / batch CL-OE rmse ({', '.join(f'{x:.4f}' for x in ref)}); "
          f"default rows within {BOUND}x?")  # fmt: skip
    print(
        f"  {'Method':<31}{'schedule':<31}" + "".join(f"{c:>7}" for c in ("a1", "a2", "b1", "b2"))
    )
    for alg in ORDER:
        ratio = rmse(theta[alg]) / ref
        sch = used[alg]
        label = f"{sch.kind} {sch.lam1:g}/{sch.lam0:g}" if sch.lam1 < 1 else sch.kind
        mark = "" if alg in FIXED else ("  ok" if np.all(ratio <= BOUND) else f"  > {BOUND}")
        if alg == "rls" and mark:
            mark += " (open loop on closed-loop data: biased)"
        print(f"  {TITLES[alg]:<31}{label:<31}" + "".join(f"{x:>7.2f}" for x in ratio) + mark)
    print()
    print("seed 001 table (one realisation, N = 1024):")
    for alg in SEED_TABLE:
        vals = SEED_TABLE[alg]
        print(f"  {TITLES[alg]:<30}" + "".join(f"{x:>10.4f}" for x in vals[:4])
              + f"{vals[4]:>10.5f}{vals[5]:>9.4f}")  # fmt: skip
    print(f"\n({elapsed:.1f} s)")


if __name__ == "__main__":
    main()
