"""Start-up time of `clid info` and of the nodes, for one or several source trees, interleaved.

    python benchmarks/startup_time.py [--runs 5] [--no-numba] [--tree DIR …]

* ``clid info bags/simubf.mcap``: process start to exit;
* ``python -m clid_ros.nodes.run estimator|plant --ros-args -p scenario:=simubf``: process start to
  the first line the node prints (its first log line), then SIGINT.

``--tree DIR`` (repeatable) puts ``DIR`` (a directory holding ``clid_ros/``, e.g. ``git archive
<commit> | tar -x -C DIR``) first on ``PYTHONPATH``; without it this checkout is measured. The
trees take turns, run by run, so that a change of load hits them alike. ``--no-numba`` makes numba
unimportable (as if ``clid_ros.core.kernels`` did not import it). Prints min and median per tree.
The nodes run in the caller's ``ROS_DOMAIN_ID`` (one of this process's own when unset) with
loopback-only discovery.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
BAG = REPO / "bags" / "simubf.mcap"
NO_NUMBA = "import sys, runpy; sys.modules['numba'] = None; "


def command(module: str, argv: list[str], no_numba: bool) -> list[str]:
    if no_numba:
        run = f"sys.argv = {[module, *argv]!r}; runpy.run_module({module!r}, run_name='__main__')"
        return [sys.executable, "-c", NO_NUMBA + run]
    return [sys.executable, "-m", module, *argv]


def time_info(env: dict[str, str], no_numba: bool) -> float:
    t0 = time.monotonic()
    subprocess.run(command("clid_ros.cli", ["info", str(BAG)], no_numba), env=env, check=True,
                   capture_output=True, cwd="/")  # fmt: skip
    return time.monotonic() - t0


def time_node(env: dict[str, str], node: str, no_numba: bool) -> tuple[float, str]:
    argv = [node, "--ros-args", "-p", "scenario:=simubf"]
    t0 = time.monotonic()
    proc = subprocess.Popen(command("clid_ros.nodes.run", argv, no_numba), env=env, cwd="/",
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    assert proc.stdout is not None
    line = proc.stdout.readline().decode(errors="replace").strip()
    elapsed = time.monotonic() - t0
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return elapsed, line


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--no-numba", action="store_true")
    ap.add_argument("--tree", action="append", default=[], help="source tree (repeatable)")
    args = ap.parse_args()
    env0 = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    if not env0.get("ROS_DOMAIN_ID"):
        env0["ROS_DOMAIN_ID"] = str(random.Random(os.getpid()).randint(1, 200))
    trees = [str(Path(t).resolve()) for t in args.tree] or [str(REPO)]
    kinds = ("info", "estimator", "plant")
    results: dict[tuple[str, str], list[float]] = {(t, k): [] for t in trees for k in kinds}
    first: dict[tuple[str, str], str] = {}
    for _ in range(args.runs):
        for tree in trees:
            env = dict(env0, PYTHONPATH=tree)
            results[(tree, "info")].append(time_info(env, args.no_numba))
            for node in ("estimator", "plant"):
                elapsed, line = time_node(env, node, args.no_numba)
                results[(tree, node)].append(elapsed)
                first[(tree, node)] = line
    print(f"numba {'blocked' if args.no_numba else 'importable'}, {args.runs} runs, "
          f"load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    for (tree, what), times in results.items():
        label = "clid info" if what == "info" else f"{what} node"
        med = statistics.median(times)
        print(f"{tree}: {label:<15} min {min(times):.3f} s  median {med:.3f} s")
        if what != "info":
            print(f"    first line: {first[(tree, what)][:110]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
