"""The cost of OpenBLAS's threads on the small solves of the batch fits, before/after
``clid_ros.core.blas.one_thread`` (what ``clid_ros.core.pem`` wraps its fits in).

"before" is the same code with the limit switched off (``pem.one_thread`` replaced by a no-op
context, in this process and in the CLI subprocesses), "after" the code as it is; they take
turns, run by run, so that a change of load hits both alike. Each measurement runs with
``--busy`` (repeatable, default ``0 2``) busy-looping processes started by this script at normal
priority beside it (the machine's other work: the node suite, another fit; this machine has
2 cores), ended when the measurement ends:

* the core fits (``pem.arx/armax/oe/bj`` on SIMUBF seed 1, N = 1024, orders of the SIMUBF
  table): median time per fit over ``--repeats``, before / after;
* ``clid identify bags/simubf.mcap --algorithm armax|bj`` end to end (process start to exit):
  median wall time over ``--runs``, before / after;
* the fits' results with and without the limit, compared bit for bit (θ, cost, covariance) on
  ``--seeds`` SIMUBF realisations, with both cores busy so that OpenBLAS's threads are in use.

    python benchmarks/blas_threads.py                  # busy 0 and 2 (~1 min)
    python benchmarks/blas_threads.py --busy 1 --runs 3
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from clid_ros.core import pem
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / "bags" / "simubf.mcap"
AFTER = pem.one_thread
#: the CLI with the limit switched off ("before"), otherwise ``python -m clid_ros.cli``
BEFORE_CLI = ("import contextlib, sys; import clid_ros.core.pem as p; "
              "p.one_thread = contextlib.nullcontext; from clid_ros.cli import main; "
              "sys.exit(main(sys.argv[1:]))")  # fmt: skip
FITS: dict[str, Callable[[np.ndarray, np.ndarray], pem.PemModel]] = {
    "arx": lambda y, u: pem.arx(y, u, 2, 2, 0),
    "armax": lambda y, u: pem.armax(y, u, 2, 2, 2, 0),
    "oe": lambda y, u: pem.oe(y, u, 2, 2, 0),
    "bj": lambda y, u: pem.bj(y, u, 2, 2, 2, 2, 0),
}


@contextlib.contextmanager
def busy(n: int) -> Iterator[None]:
    """``n`` busy-looping processes (normal priority) for the duration of the block."""
    procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(0.2 if n else 0.0)
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()


def limited(on: bool) -> None:
    pem.one_thread = AFTER if on else contextlib.nullcontext  # type: ignore[assignment]


def core_times(y: np.ndarray, u: np.ndarray, repeats: int) -> dict[str, tuple[float, float]]:
    out: dict[str, tuple[float, float]] = {}
    for name, fit in FITS.items():
        t: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(repeats):
            for on in (False, True):
                limited(on)
                t0 = time.perf_counter()
                fit(y, u)
                t[on].append(time.perf_counter() - t0)
        limited(True)
        out[name] = (statistics.median(t[False]), statistics.median(t[True]))
    return out


def cli_times(algorithm: str, runs: int) -> tuple[float, float]:
    argv = ["identify", str(BAG), "--algorithm", algorithm]
    cmds = {False: [sys.executable, "-c", BEFORE_CLI, *argv],
            True: [sys.executable, "-m", "clid_ros.cli", *argv]}  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(REPO))
    t: dict[bool, list[float]] = {False: [], True: []}
    outputs: dict[bool, bytes] = {}
    for _ in range(runs):
        for on in (False, True):
            t0 = time.monotonic()
            proc = subprocess.run(cmds[on], env=env, capture_output=True, check=True, cwd="/")
            t[on].append(time.monotonic() - t0)
            outputs[on] = proc.stdout
    if outputs[False] != outputs[True]:
        print(f"  clid identify --algorithm {algorithm}: the printed results DIFFER")
    return statistics.median(t[False]), statistics.median(t[True])


def identical(seeds: int) -> tuple[int, int]:
    same = total = 0
    for seed in range(seeds):
        data = simulate(build("simubf", seed=seed))
        for fit in FITS.values():
            res: list[Any] = []
            for on in (False, True):
                limited(on)
                m = fit(data.y, data.u)
                res.append((m.theta.tobytes(), m.cost, m.covariance.tobytes(), m.iterations))
            limited(True)
            total += 1
            same += res[0] == res[1]
    return same, total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, action="append", help="busy processes (repeatable; "
                    "default 0 and 2)")  # fmt: skip
    ap.add_argument("--repeats", type=int, default=15, help="fits per core timing")
    ap.add_argument("--runs", type=int, default=5, help="CLI runs per timing")
    ap.add_argument("--seeds", type=int, default=10, help="realisations of the identity check")
    args = ap.parse_args()
    loads = args.busy or [0, 2]
    from threadpoolctl import threadpool_info

    libs = ", ".join(f"{i['internal_api']} {i['version']} ({i['num_threads']} threads)"
                     for i in threadpool_info() if i["user_api"] == "blas")  # fmt: skip
    print(f"{os.cpu_count()} cores; BLAS: {libs}; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")  # fmt: skip
    print("before: the fits without core.blas.one_thread (BLAS threads as loaded); after: with it")
    data = simulate(build("simubf", seed=1))
    for f in FITS.values():  # warm up (imports, the controller's library scan)
        f(data.y, data.u)
    for n in loads:
        with busy(n):
            core = core_times(data.y, data.u, args.repeats)
            cli = {a: cli_times(a, args.runs) for a in ("armax", "bj")}
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        print(f"\n{n} busy process(es) beside (load average after: {load}):")
        print(f"  {'core fit (SIMUBF, N = 1024)':<44}{'before':>10}{'after':>10}{'ratio':>8}")
        for name, (b, a) in core.items():
            print(f"  {'pem.' + name:<44}{1e3 * b:>8.2f}ms{1e3 * a:>8.2f}ms{b / a:>8.1f}")
        for alg, (b, a) in cli.items():
            label = f"clid identify simubf.mcap --algorithm {alg}"
            print(f"  {label:<44}{b:>9.3f}s{a:>9.3f}s{b / a:>8.1f}")
    with busy(2):
        same, total = identical(args.seeds)
    print(
        f"\nresults with/without the limit bit-identical (theta, cost, covariance, iterations; "
        f"{args.seeds} SIMUBF seeds x {len(FITS)} methods, 2 busy): {same}/{total}"
    )


if __name__ == "__main__":
    main()
