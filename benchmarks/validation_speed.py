"""Cost of one closed-loop validation, this code against another checkout, in one run.

``validate()`` of the true SIMUBF model on a SIMUBF closed loop of N samples (batch-simulated,
``estimator_speed.simubf_data``) for each ``--samples`` N, timed in a child process per code
(``PYTHONPATH`` = this checkout, then ``--against``): the wall time (best of ``--repeat``), the
verdicts and the ν-gap, and the ratio. Since issue 11 the identified closed loop's output-error
fits have analytic Jacobians and run on the last ``OE_WINDOW`` samples, so the cost no longer
grows with N beyond the O(N) statistics.

``--verdicts SEEDS`` instead counts, per algorithm of ``simubf_table.py`` and per test, how
often each verdict passes over SEEDS noise seeds (N = 1024) with both codes, and how many
(seed, algorithm) validations differ in any verdict.

    python benchmarks/validation_speed.py --against DIR [--samples 20000 200000 1000000]
    python benchmarks/validation_speed.py --against DIR --verdicts 50
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
TESTS = ("uncorrelation", "uncorrelation_practical", "pole_closeness", "nu_gap", "fit")


def child_speed(samples: int, repeat: int) -> dict[str, object]:
    import clid_ros
    from clid_ros.core.scenarios import build
    from clid_ros.core.validation import validate

    # imported after clid_ros: estimator_speed puts its own checkout first on sys.path
    simubf_data = importlib.import_module("estimator_speed").simubf_data

    truth = build("simubf").truth
    y, r, _u, ctrl = simubf_data(samples)
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        v = validate(truth.A, truth.B, ctrl, y, r, na=2, nb=2, d=0)
        best = min(best, time.perf_counter() - t0)
    code = str(Path(clid_ros.__file__).resolve().parents[1])
    return {"seconds": best, "verdicts": v.verdicts, "nu_gap": v.nu_gap, "code": code}


def child_verdicts(seeds: int) -> dict[str, object]:
    from simubf_table import ORDER, XCLOE_VF

    import clid_ros
    from clid_ros.core.closedloop import simulate
    from clid_ros.core.estimators import EstimatorConfig, GainSchedule, identify
    from clid_ros.core.scenarios import build
    from clid_ros.core.validation import validate

    out: dict[str, list[dict[str, str]]] = {a: [] for a in ORDER}
    for seed in range(seeds):
        setup = build("simubf", seed=seed, samples=1024)
        data = simulate(setup)
        ctrl = setup.predictor_controller
        r = data.excitation()
        for key in ORDER:
            alg = "xcloe" if key == "xcloe_vf" else key
            sched = XCLOE_VF if key == "xcloe_vf" else GainSchedule()
            cfg = EstimatorConfig(alg, 2, 2, 0, nc=2, schedule=sched)
            est, _ = identify(cfg, ctrl, data.y, r, data.u, two_pass=alg == "fcloe")
            m = est.model()
            out[key].append(validate(m.A, m.B, ctrl, data.y, r, na=2, nb=2, d=0).verdicts)
    return {"verdicts": out, "code": str(Path(clid_ros.__file__).resolve().parents[1])}


def run_child(code: Path, args: list[str]) -> dict:  # type: ignore[type-arg]
    env = dict(os.environ, PYTHONPATH=f"{code}{os.pathsep}{HERE}")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", *args]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"child failed ({code}): {done.stderr.strip().splitlines()[-1:]}")
    res = json.loads(done.stdout.strip().splitlines()[-1])
    if Path(res["code"]) != code.resolve():
        raise SystemExit(f"the child ran the code in {res['code']}, not {code}")
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", type=Path, help="the other checkout (required)")
    ap.add_argument("--samples", type=int, nargs="+", default=[20_000, 200_000, 1_000_000])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--verdicts", type=int, default=0, metavar="SEEDS")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        if args.verdicts:
            res = child_verdicts(args.verdicts)
        else:
            res = child_speed(args.samples[0], args.repeat)
        print(json.dumps(res))
        return
    if args.against is None:
        ap.error("--against DIR is required")
    if args.verdicts:
        print_verdicts(args.against, args.verdicts)
        return
    print(f"validate() of the true SIMUBF model, best of {args.repeat}; this code = {REPO}, "
          f"against = {args.against}")  # fmt: skip
    print(f"{'samples':>10}{'against s':>12}{'this s':>10}{'speed-up':>10}  verdicts equal"
          f"  nu_gap against / this")  # fmt: skip
    for n in args.samples:
        cargs = ["--samples", str(n), "--repeat", str(args.repeat)]
        base = run_child(args.against, cargs)
        ours = run_child(REPO, cargs)
        same = base["verdicts"] == ours["verdicts"]
        print(f"{n:>10}{base['seconds']:>12.3f}{ours['seconds']:>10.3f}"
              f"{base['seconds'] / ours['seconds']:>9.1f}x  {same!s:>14}"
              f"  {base['nu_gap']:.4f} / {ours['nu_gap']:.4f}", flush=True)  # fmt: skip


def print_verdicts(against: Path, seeds: int) -> None:
    base = run_child(against, ["--verdicts", str(seeds)])["verdicts"]
    ours = run_child(REPO, ["--verdicts", str(seeds)])["verdicts"]
    print(f"SIMUBF N = 1024, {seeds} seeds: passes per test, against / this code")
    print(f"{'algorithm':<10}" + "".join(f"{t:>26}" for t in TESTS) + f"{'differing':>11}")
    for alg, runs in base.items():
        cells = ""
        for t in TESTS:
            nb = sum(v[t] == "pass" for v in runs)
            no = sum(v[t] == "pass" for v in ours[alg])
            cells += f"{f'{nb} / {no}':>26}"
        diff = sum(a != b for a, b in zip(runs, ours[alg], strict=True))
        print(f"{alg:<10}{cells}{diff:>11}")


if __name__ == "__main__":
    main()
