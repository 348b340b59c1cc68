"""Real-time operation at 1 kHz: lost or misaligned samples, estimator latency, CPU per node.

Runs the suite on timers (``clid launch --realtime``) at ``--rate`` Hz (default 1000) for
``--seconds`` (default 60) on the SIMUBF loop, and prints:

* samples the estimator paired, and the alignment counters (gaps, lost, duplicates,
  out-of-order — all must be 0), plus the plant's late answers (a controller answer that missed
  its sample period: the plant then holds the previous input);
* the estimator's latency from the sample stamp (plant clock at sampling) to the estimate being
  published: p50, p99, max;
* CPU per node process (user + system time over the run / wall time), from /proc;

once under the default scheduler (the baseline) and once with ``--rt-priority 20`` (the loop's
nodes under SCHED_FIFO, see ``clid_ros/runtime/sched.py``), then the ratio of the two latencies.

    python benchmarks/realtime_rate.py [--rate 1000] [--seconds 60] [--algorithm afcloe]
        [--rt-priority 0,20]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run_once(args: argparse.Namespace, priority: int) -> dict[str, object]:
    """One real-time run; returns the estimator's result, the plant's status and CPU shares."""
    from std_msgs.msg import String

    from clid_ros.cli import build_parser
    from clid_ros.launcher import Launcher, ResultWatcher, make_plan
    from clid_ros.nodes import common as c

    samples = int(args.rate * args.seconds)
    parser, _ = build_parser()
    largs = parser.parse_args(["launch", "--scenario", "simubf", "--realtime", "--sample-time",
                               repr(1.0 / args.rate), "--samples", str(samples), "--algorithm",
                               args.algorithm, "--validate-every", str(args.validate_every),
                               "--rt-priority", str(priority)])  # fmt: skip
    plan = make_plan(largs)
    launcher = Launcher(plan, log_dir=Path(tempfile.mkdtemp(prefix="clid_rt_")))
    watcher = ResultWatcher()
    plant_status: dict[str, object] = {}
    watcher.node.create_subscription(
        String, c.TOPIC_STATUS + "/plant", lambda m: plant_status.update(json.loads(m.data)),
        c.LATCHED_QOS,
    )  # fmt: skip
    launcher.start()
    try:
        deadline = time.monotonic() + 120
        while watcher.status.get("sample", 0) < 10 and time.monotonic() < deadline:
            time.sleep(0.01)
        cpu0 = {ch.name: cpu_seconds(ch.proc.pid) for ch in launcher.children}
        t0 = time.monotonic()
        deadline = t0 + args.seconds * 2 + 60
        while watcher.result is None and time.monotonic() < deadline:
            time.sleep(0.05)
        t1 = time.monotonic()
        cpu1 = {ch.name: cpu_seconds(ch.proc.pid) for ch in launcher.children}
        time.sleep(1.0)  # the plant's final status
    finally:
        launcher.stop()
        watcher.close()
    if watcher.result is None:
        raise SystemExit(f"the run with priority {priority} did not complete")
    wall = t1 - t0
    cpu = {name: 100 * (cpu1[name] - cpu0[name]) / wall for name in cpu0}
    return {"result": watcher.result, "plant": plant_status, "cpu": cpu}


def report(priority: int, run: dict[str, Any]) -> None:
    res, plant, cpu = run["result"], run["plant"], run["cpu"]
    policy = f"SCHED_FIFO priority {priority}" if priority else "default scheduling (SCHED_OTHER)"
    from clid_ros.runtime.sched import fifo_permitted

    if priority and not fifo_permitted():
        policy += " REFUSED here (no CAP_SYS_NICE / rtprio limit): default scheduling"
    print(f"-- {policy}")
    al = res["alignment"]
    print(f"estimator: {res['samples']} samples; gaps {al['gap_samples']}, lost {al['lost']}, "
          f"duplicates {al['duplicates']}, out of order {al['out_of_order']}")  # fmt: skip
    print(f"plant: late controller answers {plant.get('late_u')}, bad u {plant.get('bad_u')}")
    lat = res.get("latency") or {}
    if lat:
        print(f"latency stamp -> estimate published: p50 {lat['p50_us']:.0f} us, "
              f"p99 {lat['p99_us']:.0f} us, max {lat['max_us']:.0f} us at estimate "
              f"{lat['max_at']} (n={lat['n']})")  # fmt: skip
        print(f"  of which stamp -> sample at the estimator: p50 {lat['arrival_p50_us']:.0f} us, "
              f"p99 {lat['arrival_p99_us']:.0f} us")  # fmt: skip
    for name, share in cpu.items():
        print(f"CPU {name:<11} {share:5.1f} % of a core")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz]")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--algorithm", default="afcloe")
    ap.add_argument("--validate-every", type=int, default=0,
                    help="live validation period in samples, in the background as clid launch "
                    "--realtime does (default 0 = only at the end: the loop alone)")  # fmt: skip
    ap.add_argument("--rt-priority", default="0,20",
                    help="comma-separated SCHED_FIFO priorities to run, 0 = default scheduling "
                    "(the baseline; default: 0,20)")  # fmt: skip
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    priorities = [int(p) for p in args.rt_priority.split(",")]
    print(f"machine: {os.cpu_count()} cores; real time at {args.rate:g} Hz for {args.seconds:g} s "
          f"({int(args.rate * args.seconds)} samples), estimator {args.algorithm}, "
          "EventsExecutor")  # fmt: skip
    runs = {}
    for prio in priorities:
        runs[prio] = run_once(args, prio)
        report(prio, runs[prio])
    if 0 in runs and len(runs) > 1:
        base = runs[0]["result"].get("latency") or {}
        for prio, run in runs.items():
            lat = run["result"].get("latency") or {}
            if prio and base and lat:
                print(f"priority {prio} vs default: p50 x{lat['p50_us'] / base['p50_us']:.2f}, "
                      f"p99 x{lat['p99_us'] / base['p99_us']:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
