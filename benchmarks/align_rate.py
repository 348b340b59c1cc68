"""Per-message cost of the online identifier's way in (the live estimator's path), and what one
bad stamp costs.

Runs, in child processes importing clid_ros from this checkout and from ``--against DIR`` (e.g.
the code before issue 11, DIR), the same three streams through
``OnlineIdentifier.add`` (y and u messages, T = 1 ms, AF-CLOE 2/2):

* ``regular``: 20,000 samples, nothing wrong (the rate must not drop);
* ``jump``: the same with one pair stamped 1,000 s ahead (10⁶ instants; the reported case was
  10⁶ s: 10⁹ instants, which the old code feeds for minutes);
* ``flood``: 20,000 ``y``-only messages stamped far ahead, then the regular stream (the samples
  that come through).

Prints each figure for both checkouts and their ratio.

    python benchmarks/align_rate.py --against DIR
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

CHILD = r"""
import json, sys, time
import numpy as np
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.online import OnlineIdentifier, OnlineSettings
from clid_ros.core.scenarios import build

case = sys.argv[1]
setup = build("simubf", seed=1, samples=1024)
d = simulate(setup)
T = 1_000_000
n = 20_000
ident = OnlineIdentifier(OnlineSettings(config=EstimatorConfig("afcloe", 2, 2, 0),
                                        controller=setup.predictor_controller,
                                        sample_time=1e-3))
ys = [{"y": float(d.y[k % 1024])} for k in range(1024)]
us = [{"u": float(d.u[k % 1024]), "r": float(d.r[k % 1024]), "x": 0.0} for k in range(1024)]
if case == "flood":
    for k in range(n):
        ident.add("y", 10**15 + k * T, {"y": 1.0})
t0 = time.perf_counter()
for k in range(n):
    stamp = k * T + (10**12 if case == "jump" and k == n // 2 else 0)
    ident.add("y", stamp, ys[k % 1024])
    ident.add("u", stamp, us[k % 1024])
wall = time.perf_counter() - t0
import clid_ros
assert clid_ros.__file__.startswith(sys.argv[2]), clid_ros.__file__
print(json.dumps({"wall": wall, "rate": 2 * n / wall, "samples_fed": ident.samples,
                  "paired": ident.alignment()["samples"]}))
"""


def run(code: Path, case: str) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(code))
    # cwd: "-c" puts the working directory first on sys.path (it must not be a checkout)
    cmd = [sys.executable, "-c", CHILD, case, str(code)]
    out = subprocess.run(cmd, env=env, check=True, cwd="/", capture_output=True, text=True,
                         timeout=3600).stdout  # fmt: skip
    res: dict[str, float] = json.loads(out.strip().splitlines()[-1])
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--against", required=True, help="another checkout (the baseline)")
    args = ap.parse_args()
    here = Path(__file__).resolve().parent.parent
    base = Path(args.against).resolve()
    print(f"{'case':<8} {'code':<6} {'messages/s':>11} {'wall s':>8} {'fed':>9} {'paired':>7}")
    for case in ("regular", "jump", "flood"):
        res = {name: run(code, case) for name, code in (("base", base), ("this", here))}
        for name, r in res.items():
            print(f"{case:<8} {name:<6} {r['rate']:>11.0f} {r['wall']:>8.2f} "
                  f"{r['samples_fed']:>9} {r['paired']:>7}")  # fmt: skip
        print(
            f"{case:<8} ratio this/base messages/s: {res['this']['rate'] / res['base']['rate']:.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
