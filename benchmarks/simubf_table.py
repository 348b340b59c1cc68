"""Monte-Carlo reproduction of seed 001's "Closed Loop Statistical Validation" table (SIMUBF).

For each algorithm: mean ± standard deviation of a1, a2, b1, b2 over ``--seeds`` noise
realisations of the SIMUBF closed loop (``clid_ros.core.scenarios``, N = ``--samples``), the mean
closed-loop error variance R(0), the mean RN(max), and how often the uncorrelation test
|RN(i)| ≤ 2.17/√N passes. The seed's single-realisation values are printed underneath for
comparison, plus an independent batch closed-loop output-error fit (scipy least squares) as the
reference the recursive CLOE family should agree with, and each row's rmse per parameter (against
the nominal model) as a ratio to the batch fit's.

The direct prediction-error methods (:func:`clid_ros.core.direct.identify_direct` on ``u → y``:
ARX, ARMAX, OE, BJ with ``nc = nd = 2``, and the indirect, two-stage and IV methods when
``clid_ros.core.direct.DIRECT_METHODS`` has them) get rows on the same data, validated alike.
SIMUBF's noise is ARMAX (``C/A``), so ARMAX and BJ hold the true noise model and are consistent
on closed-loop data, ARX and OE are not (Rivera, 000_fd42851cc57276d6.txt, "Closed-Loop
Identification Summary, Continued": "PEM with wrong noise models"). A last block gives every
row's bias in units of its standard deviation over the seeds and its median time per
identification (the estimation without the validation) as a ratio to AF-CLOE's. The direct
fits' times depended on OpenBLAS's threads (numpy's least squares on 1024 × 6 matrices): on this
2-core machine ``OPENBLAS_NUM_THREADS=1`` made ARMAX and BJ 20-50x faster and the script 3x;
the fits now run with one BLAS thread themselves (``clid_ros.core.blas``).

The indirect method gets two more rows when ``core.direct`` has ``INDIRECT_SIGNALS``: the plant
from the closed loop ``r → u`` alone and from ``r → (y, u)`` with one denominator
(``identify_closed_loop(..., indirect_signals="u" | "yu")``). A block after the timings gives
every direct row's spread over the seeds as a ratio to its mean reported ``theta_std``.

The recursive prediction-error rows (RELS, RML with ``nc = 2``, ROE: the measured ``u → y``
on the estimators' PAA, when ``ALGORITHMS`` has them) are the live counterparts of ARMAX and OE:
RML holds the true noise model and needs no positive-real condition, RELS needs ``1/C − 1/2``
strictly positive real (it is not for SIMUBF's C), ROE is output error (biased in closed loop).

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
import os
import time

import numpy as np

import clid_ros
from clid_ros.core import direct
from clid_ros.core.batch import fit_cloe_batch
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.estimators import (
    ALGORITHM_TITLES,
    ALGORITHMS,
    EstimatorConfig,
    GainSchedule,
    identify,
)
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import build
from clid_ros.core.validation import ValidationResult, validate

TRUTH = np.array([-1.5, 0.7, 1.0, 0.5])
#: the recursive prediction-error forms of the direct approach (issue 15), when the estimators
#: have them: RELS, RML (ARMAX, nc = 2) and ROE on the measured u → y
RECURSIVE_PEM = [a for a in ("rels", "rml", "roe") if a in ALGORITHMS]
ORDER = ["afcloe", "cloe", "fcloe", "xcloe", "xcloe_dg", "xcloe_vf", "rls", *RECURSIVE_PEM]
#: why a recursive direct row is biased on SIMUBF's closed loop
BIASED_WHY = {"rls": "open loop on closed-loop data: biased",
              "roe": "output error on closed-loop data: biased"}  # fmt: skip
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
#: the direct rows: the prediction-error methods, and the closed-loop ones when core.direct has them
#: ``core.direct.CLOSED_LOOP_METHODS`` run by ``identify_closed_loop``, else ``identify_direct``
CLOSED_LOOP = tuple(getattr(direct, "CLOSED_LOOP_METHODS", ()))
EXTRA = tuple(
    m for m in ("indirect", "two-stage", "iv") if m in direct.DIRECT_METHODS or m in CLOSED_LOOP
)
#: the indirect rows from r -> u and from r -> (y, u) when core.direct has them (``signals``)
INDIRECT_ROWS = {"indirect_u": "u", "indirect_yu": "yu"} if hasattr(direct, "INDIRECT_SIGNALS") \
    else {}  # fmt: skip
DIRECT = ("arx", "armax", "oe", "bj", *EXTRA[:1], *INDIRECT_ROWS, *EXTRA[1:])
#: the direct methods whose fit needs the controller (validation time subtracted from theirs)
NEEDS_CONTROLLER = ("indirect", *INDIRECT_ROWS)
TITLES.update({"arx": "ARX (direct)", "armax": "ARMAX (direct)", "oe": "OE (direct)",
               "bj": "BJ (direct)", "indirect": "indirect (r -> y, RST)",
               "indirect_u": "indirect (r -> u, RST)", "indirect_yu": "indirect (r -> y,u, RST)",
               "two-stage": "two-stage (r -> u, u^ -> y)", "iv": "IV (u^ -> y, OLOE)"})  # fmt: skip
DIRECT_LABELS = {"arx": "batch least squares", "indirect": "batch CL-OE + RST algebra",
                 "indirect_u": "batch CL-OE r->u + RST algebra",
                 "indirect_yu": "batch 2-output CL-OE + RST",
                 "two-stage": "batch FIR + OE", "iv": "batch OE + OE"}  # fmt: skip
#: the direct methods without the true noise model of SIMUBF (C/A): biased on closed-loop data
WRONG_NOISE = ("arx", "oe")
SEED_TABLE = {  # 001_d05c7d16d2c69aac.txt, "File SIMUBF – comparison of identified models"
    "afcloe": (-1.4689, 0.6699, 0.991, 0.5276, 0.03176, 0.0092),
    "cloe": (-1.476, 0.6674, 0.9592, 0.4862, 0.03181, 0.0284),
    "fcloe": (-1.4692, 0.6704, 0.9591, 0.5152, 0.03175, 0.0085),
    "xcloe": (-1.49, 0.6822, 0.9668, 0.3775, 0.0312, 0.0237),
    "rls": (-1.3991, 0.6034, 0.975, 0.508, 0.0323, 0.0843),
}


def rmse(thetas: list[np.ndarray]) -> np.ndarray:
    return np.sqrt(np.mean((np.array(thetas) - TRUTH) ** 2, axis=0))


def fit_direct(
    method: str, data: LoopData, ctrl: RST, injection: str
) -> tuple[np.ndarray, ValidationResult, float, np.ndarray]:
    """``identify_direct`` and its closed-loop validation, with the time of the fit alone and the
    reported ``theta_std``."""
    need = method in NEEDS_CONTROLLER
    t = time.perf_counter()
    c = ctrl if need else None
    if method in INDIRECT_ROWS:
        res = direct.identify_closed_loop(data, "indirect", na=2, nb=2, d=0, controller=c,
                                          injection=injection, history=len(data.y),
                                          indirect_signals=INDIRECT_ROWS[method])  # fmt: skip
    elif method in CLOSED_LOOP:
        res = direct.identify_closed_loop(data, method, na=2, nb=2, d=0, controller=c,
                                          injection=injection, history=len(data.y))  # fmt: skip
    else:
        res = direct.identify_direct(data, method, na=2, nb=2, d=0, controller=c,
                                     injection=injection, history=len(data.y), nc=2,
                                     nd=2)  # fmt: skip
    dt = time.perf_counter() - t
    A, B = np.asarray(res["A"]), np.asarray(res["B"])
    t = time.perf_counter()
    v = validate(A, B, ctrl, data.y, data.excitation(injection), na=2, nb=2, d=0)
    if need:
        dt -= time.perf_counter() - t
    std = np.array([np.nan if x is None else x for x in res["theta_std"][:4]], dtype=float)
    return np.concatenate([A[1:3], B[1:3]]), v, dt, std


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
    rows = ORDER + list(DIRECT)
    theta = {a: [] for a in rows}
    r0 = {a: [] for a in rows}
    rnmax = {a: [] for a in rows}
    passes = {a: 0 for a in rows}
    seconds: dict[str, list[float]] = {a: [] for a in rows}
    stds: dict[str, list[np.ndarray]] = {a: [] for a in DIRECT}
    warm = build("simubf", injection=args.injection, seed=0, samples=args.samples)
    warm_data = simulate(warm)
    for alg in {k.split("_")[0] for k in ORDER}:  # load the compiled kernels before the timing
        identify(EstimatorConfig(alg, 2, 2, 0, nc=2), warm.predictor_controller, warm_data.y,
                 warm_data.excitation(), warm_data.u)  # fmt: skip
    for method in DIRECT:
        fit_direct(method, warm_data, warm.predictor_controller, args.injection)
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
            t = time.perf_counter()
            est, _ = identify(cfg, ctrl, data.y, r, data.u, two_pass=alg == "fcloe")
            seconds[key].append(time.perf_counter() - t)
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
        for method in DIRECT:
            th, v, dt, sd = fit_direct(method, data, ctrl, args.injection)
            stds[method].append(sd)
            theta[method].append(th)
            r0[method].append(v.loss)
            rnmax[method].append(v.rn_max)
            passes[method] += v.verdicts["uncorrelation"] == "pass"
            seconds[method].append(dt)
    elapsed = time.perf_counter() - t0
    n = args.samples
    print(f"SIMUBF closed-loop statistical validation: N = {n}, {args.seeds} noise seeds, "
          f"{args.injection} injection, F0 = 1000 I; validation bound 2.17/sqrt(N) = "
          f"{2.17 / np.sqrt(n):.4f}; code: {clid_ros.__file__}")  # fmt: skip
    head = f"{'Method':<30}" + "".join(f"{c:>17}" for c in ("a1", "a2", "b1", "b2"))
    print(head + f"{'R(0)':>9}{'RN(max)':>9}{'uncorr. pass':>14}")
    print(f"{'Nominal model':<30}" + "".join(f"{x:>17.4f}" for x in TRUTH))
    for alg in rows:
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
    for alg in rows:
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
    for alg in rows:
        ratio = rmse(theta[alg]) / ref
        if alg in DIRECT:
            label = DIRECT_LABELS.get(alg, "batch prediction error")
        else:
            sch = used[alg]
            label = f"{sch.kind} {sch.lam1:g}/{sch.lam0:g}" if sch.lam1 < 1 else sch.kind
        mark = "" if alg in FIXED or alg in DIRECT else ("  ok" if np.all(ratio <= BOUND)
                                                          else f"  > {BOUND}")  # fmt: skip
        if alg in BIASED_WHY and mark:
            mark += f" ({BIASED_WHY[alg]})"
        if alg in WRONG_NOISE:
            mark += "  (wrong noise model on closed-loop data: biased)"
        print(f"  {TITLES[alg]:<31}{label:<31}" + "".join(f"{x:>7.2f}" for x in ratio) + mark)
    print()
    t_ref = float(np.median(seconds["afcloe"]))
    print(f"bias / std over the seeds (|.| > 2/sqrt(seeds) = {2 / np.sqrt(args.seeds):.2f} is "
          "significant) and median time per identification (without the validation) / "
          f"AF-CLOE's ({1e3 * t_ref:.2f} ms; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}):")  # fmt: skip
    print(f"  {'Method':<31}" + "".join(f"{c:>8}" for c in ("a1", "a2", "b1", "b2")) + "    time")
    for alg in rows:
        th = np.array(theta[alg])
        sd = th.std(0)
        z = np.where(sd > 0, (th.mean(0) - TRUTH) / np.where(sd > 0, sd, 1.0), np.nan)
        ratio = float(np.median(seconds[alg])) / t_ref
        print(f"  {TITLES[alg]:<31}" + "".join(f"{x:>+8.2f}" for x in z) + f"{ratio:>8.2f}")
    print()
    rel = 100 / np.sqrt(2 * (args.seeds - 1))
    print("spread over the seeds / mean reported theta_std (1 = the std is the spread; the "
          f"std of a {args.seeds}-seed std is {rel:.0f} %):")  # fmt: skip
    print(f"  {'Method':<31}" + "".join(f"{c:>8}" for c in ("a1", "a2", "b1", "b2")))
    for alg in DIRECT:
        ratio = np.std(theta[alg], axis=0, ddof=1) / np.nanmean(stds[alg], axis=0)
        print(f"  {TITLES[alg]:<31}" + "".join(f"{x:>8.2f}" for x in ratio))
    print()
    print("seed 001 table (one realisation, N = 1024):")
    for alg in SEED_TABLE:
        vals = SEED_TABLE[alg]
        print(f"  {TITLES[alg]:<30}" + "".join(f"{x:>10.4f}" for x in vals[:4])
              + f"{vals[4]:>10.5f}{vals[5]:>9.4f}")  # fmt: skip
    print(f"\n({elapsed:.1f} s)")


if __name__ == "__main__":
    main()
