"""Real-time operation at 1 kHz: late answers, latency per hop, CPU per node.

Runs the suite on the system clock (``clid launch --realtime``) at ``--rate`` Hz (default 1000)
for ``--seconds`` (default 20) on the SIMUBF loop, once per combination of ``--loop-process``
(``split``: plant and controller as two processes; ``single``: both stepped in one, the ``loop``
node) and ``--rt-priority`` (0 = default scheduling, N = the loop's nodes under SCHED_FIFO at
N, see ``clid_ros/runtime/sched.py``), and prints for each:

* the plant's **late answers** (a controller answer not there when the plant took the next
  sample: the plant held the previous input) — count, fraction, longest run of consecutive
  ones; for the loop node (where the answer is computed in the sampling thread, never late by
  that rule) also its **overruns**: answers computed after the next sampling instant;
* **latency per hop** from the sample instant (the plant's clock at sampling): to ``y``
  published and to the controller's answer at the plant (the plant's final status; ``n/a`` for
  code without it), to the sample at the estimator and to the estimate published (the
  estimator's result): p50, p99, max;
* **CPU per node process** (user + system time over the run / wall time, from /proc);
* samples the estimator paired and the alignment counters (all must be 0), the estimate.

``--against DIR`` runs the same measurements on the code checked out in DIR (e.g. the base
before a change, ``/work/wt/pre16``; only ``split`` there if it has no loop node) in the same
invocation and prints the ratios this code / DIR. Each measurement runs in its own process with
the chosen code first on ``PYTHONPATH`` (the node processes inherit it).

``--find-max-rate`` instead bisects, per loop process and priority, the highest rate in
``[--min-rate, --max-rate]`` at which no answer is late over ``--seconds``.

    python benchmarks/realtime_rate.py [--rate 1000] [--seconds 20] [--validate-every 500]
        [--loop-process split,single] [--rt-priority 0,20] [--against DIR]
        [--find-max-rate [--min-rate 100] [--max-rate 4000]] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- one measurement (in a worker process, with the code under test on sys.path) ----------------


def run_once(rate: float, seconds: float, algorithm: str, validate_every: int, priority: int,
             loop_process: str) -> dict[str, Any]:  # fmt: skip
    """One real-time run; returns the estimator's result, the plant's final status and the CPU
    share of each node process."""
    from std_msgs.msg import String

    from clid_ros.cli import build_parser
    from clid_ros.launcher import Launcher, ResultWatcher, make_plan
    from clid_ros.nodes import common as c

    samples = int(rate * seconds)
    parser, _ = build_parser()
    argv = ["launch", "--scenario", "simubf", "--realtime", "--sample-time", repr(1.0 / rate),
            "--samples", str(samples), "--algorithm", algorithm, "--validate-every",
            str(validate_every), "--rt-priority", str(priority)]  # fmt: skip
    if loop_process != "split":
        argv += ["--loop-process", loop_process]
    plan = make_plan(parser.parse_args(argv))
    log_dir = Path(tempfile.mkdtemp(prefix="clid_rt_"))
    launcher = Launcher(plan, log_dir=log_dir, progress=False)
    watcher = ResultWatcher()
    plant_status: dict[str, Any] = {}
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
        deadline = t0 + seconds * 2 + 60
        while watcher.result is None and time.monotonic() < deadline:
            time.sleep(0.05)
        t1 = time.monotonic()
        cpu1 = {ch.name: cpu_seconds(ch.proc.pid) for ch in launcher.children}
        deadline = time.monotonic() + 5.0  # the plant's final status
        while plant_status.get("state") != "complete" and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        launcher.stop()
        watcher.close()
    if watcher.result is None:
        raise SystemExit(f"the run ({loop_process}, priority {priority}) did not complete")
    wall = t1 - t0
    cpu = {name: 100 * (cpu1[name] - cpu0[name]) / wall for name in cpu0}
    if plant_status.get("state") != "complete":
        # the plant process ends after its last sample: its final status may not have been
        # delivered; its log's last line has the final counts
        log = log_dir / ("loop.log" if loop_process == "single" else "plant.log")
        plant_status.update(final_counts(log))
    return {"result": watcher.result, "plant": plant_status, "cpu": cpu, "samples": samples}


FINAL_LINE = re.compile(r"(\d+) samples done \((\d+) late answers(?:, (\d+) held, longest run "
                        r"(\d+))?")  # fmt: skip


def final_counts(log: Path) -> dict[str, int]:
    """``late_u`` (and ``held_u``, ``longest_held_run`` where logged) of the plant's last line
    (``plant: N samples done (L late answers, H held, longest run R, …)``)."""
    try:
        found = FINAL_LINE.findall(log.read_text(errors="replace"))
    except OSError:
        return {}
    if not found:
        return {}
    _, late, held, run = found[-1]
    out = {"late_u": int(late)}
    if held:
        out.update(held_u=int(held), longest_held_run=int(run))
    return out


def measure(code: Path, args: argparse.Namespace, rate: float, priority: int,
            loop_process: str) -> dict[str, Any]:  # fmt: skip
    """:func:`run_once` in a worker process running ``code``'s clid_ros (cwd outside any
    checkout, so that PYTHONPATH decides which package is imported, here and in the nodes)."""
    env = dict(os.environ, PYTHONPATH=str(code))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--rate", repr(rate),
           "--seconds", repr(args.seconds), "--algorithm", args.algorithm, "--validate-every",
           str(args.validate_every), "--rt-priority", str(priority), "--loop-process",
           loop_process]  # fmt: skip
    out = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True,
                         text=True, timeout=args.seconds * 3 + 300)  # fmt: skip
    if out.returncode != 0:
        raise SystemExit(f"measurement failed ({code}, {loop_process}, priority {priority}):\n"
                         f"{out.stderr[-2000:]}")  # fmt: skip
    run: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return run


# -- figures ----------------------------------------------------------------------------------


def figures(run: dict[str, Any]) -> dict[str, float | None]:
    """The headline numbers of a run (None where the code does not report them)."""
    res, plant = run["result"], run["plant"]
    lat = res.get("latency") or {}
    hops = plant.get("latency") or {}
    answer = hops.get("answer") or {}
    late = plant.get("late_u")
    return {
        "late": late, "late_fraction": None if late is None else late / run["samples"],
        "longest_held_run": plant.get("longest_held_run"),
        "p50_us": lat.get("p50_us"), "p99_us": lat.get("p99_us"), "max_us": lat.get("max_us"),
        "answer_p99_us": answer.get("p99_us"), "overruns": plant.get("overruns"),
        "cpu_total": sum(run["cpu"].values()),
    }  # fmt: skip


def _us(d: dict[str, Any] | None) -> str:
    if not d:
        return "n/a"
    return f"p50 {d['p50_us']:.0f} us, p99 {d['p99_us']:.0f} us, max {d['max_us']:.0f} us"


def report(label: str, run: dict[str, Any], fifo_refused: bool) -> None:
    res, plant, cpu = run["result"], run["plant"], run["cpu"]
    print(f"-- {label}" + (" (SCHED_FIFO REFUSED here: default scheduling)" if fifo_refused
                           else ""))  # fmt: skip
    al = res["alignment"]
    print(f"estimator: {res['samples']} samples; gaps {al['gap_samples']}, lost {al['lost']}, "
          f"duplicates {al['duplicates']}, out of order {al['out_of_order']}; theta "
          f"{[round(v, 3) for v in res['theta']]}")  # fmt: skip
    f = figures(run)
    held = plant.get("held_u")
    print(f"late answers: {f['late']} of {run['samples']} ({100 * (f['late_fraction'] or 0):.2f} "
          f"%), held {held if held is not None else 'n/a'}, longest run "
          f"{f['longest_held_run'] if f['longest_held_run'] is not None else 'n/a'}")  # fmt: skip
    if f["overruns"] is not None:
        print(
            f"overruns (answer computed after the next instant; the loop node applies it "
            f"anyway): {f['overruns']} ({100 * f['overruns'] / run['samples']:.2f} %)"
        )
    hops = plant.get("latency") or {}
    print(f"instant -> y published:        {_us(hops.get('sample'))}")
    print(f"instant -> answer at the plant: {_us(hops.get('answer'))}")
    lat = res.get("latency") or {}
    if lat:
        print(f"instant -> sample at estimator: p50 {lat['arrival_p50_us']:.0f} us, "
              f"p99 {lat['arrival_p99_us']:.0f} us")  # fmt: skip
        print(f"instant -> estimate published:  {_us(lat)} (at estimate {lat['max_at']})")
    print("CPU % of a core: " + ", ".join(f"{name} {share:.1f}" for name, share in cpu.items())
          + f"; total {sum(cpu.values()):.1f}")  # fmt: skip


def ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None:
        return "n/a"
    if b == 0:
        return "x-" if a == 0 else "x inf"
    return f"x{a / b:.2f}"


def has_loop_node(code: Path) -> bool:
    return (code / "clid_ros" / "nodes" / "loop.py").is_file()


def find_max_rate(code: Path, args: argparse.Namespace, priority: int, lp: str) -> None:
    """Bisect (on a log scale, to 5 %) the highest rate with no late answer (and, for the loop
    node, whose answers are never late, no overrun either: no answer computed after the next
    sampling instant)."""
    lo, hi = args.min_rate, args.max_rate
    good: float | None = None
    while hi / lo > 1.05:
        mid = round((lo * hi) ** 0.5)
        f = figures(measure(code, args, mid, priority, lp))
        ok = f["late"] == 0 and not f["overruns"]
        over = "" if f["overruns"] is None else f", {f['overruns']} overruns"
        print(f"   {mid:6.0f} Hz: {f['late']} late answers{over}, p99 {f['p99_us']:.0f} us "
              f"-> {'ok' if ok else 'late'}", flush=True)  # fmt: skip
        if ok:
            lo, good = mid, mid
        else:
            hi = mid
    what = "late answers" + (" or overruns" if lp == "single" else "")
    print(
        f"== {code.name} {lp}, priority {priority}: highest rate with 0 {what} in "
        f"{args.seconds:g} s: " + (f"{good:.0f} Hz" if good else f"below {args.min_rate:g} Hz")
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz]")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--algorithm", default="afcloe")
    ap.add_argument("--validate-every", type=int, default=0,
                    help="live validation period in samples, in the background as clid launch "
                    "--realtime does (default 0 = only at the end: the loop alone)")  # fmt: skip
    ap.add_argument("--rt-priority", default="0,20",
                    help="comma-separated SCHED_FIFO priorities to run, 0 = default scheduling "
                    "(default: 0,20)")  # fmt: skip
    ap.add_argument("--loop-process", default="split,single",
                    help="comma-separated: split (plant and controller processes), single (the "
                    "loop node) (default: both)")  # fmt: skip
    ap.add_argument(
        "--against",
        default=None,
        metavar="DIR",
        help="also measure the code in DIR (e.g. /work/wt/pre16), print ratios",
    )
    ap.add_argument("--find-max-rate", action="store_true",
                    help="bisect the highest rate with no late answer instead")  # fmt: skip
    ap.add_argument("--min-rate", type=float, default=100.0)
    ap.add_argument("--max-rate", type=float, default=4000.0)
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="measure every combination this many times, alternating the code "
        "(the machine may be shared): each run listed, ratios of the medians",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        run = run_once(args.rate, args.seconds, args.algorithm, args.validate_every,
                       int(args.rt_priority), args.loop_process)  # fmt: skip
        print(json.dumps(run))
        return
    priorities = [int(p) for p in args.rt_priority.split(",")]
    processes = args.loop_process.split(",")
    for lp in processes:
        if lp not in ("split", "single"):
            raise SystemExit(f"--loop-process: split or single, got {lp!r}")
    codes = [HERE] + ([Path(args.against).resolve()] if args.against else [])
    sys.path.insert(0, str(HERE))
    from clid_ros.runtime.sched import fifo_permitted

    fifo = fifo_permitted()
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; real time "
        f"at {args.rate:g} Hz for {args.seconds:g} s, estimator {args.algorithm}, validation "
        f"every {args.validate_every or 'end only'}; SCHED_FIFO "
        f"{'permitted' if fifo else 'NOT permitted here (the FIFO runs fall back to default)'}"
    )
    if args.find_max_rate:
        for code in codes:
            for lp in processes:
                if lp == "single" and not has_loop_node(code):
                    continue
                for prio in priorities:
                    print(f"== {code}: {lp}, priority {prio}", flush=True)
                    find_max_rate(code, args, prio, lp)
        return
    runs: dict[tuple[Path, str, int], list[dict[str, Any]]] = {}
    for rep in range(args.repeat):
        for prio in priorities:
            for lp in processes:
                for code in codes if rep % 2 == 0 else codes[::-1]:
                    if lp == "single" and not has_loop_node(code):
                        continue
                    run = measure(code, args, args.rate, prio, lp)
                    runs.setdefault((code, lp, prio), []).append(run)
                    policy = f"SCHED_FIFO {prio}" if prio else "default scheduling"
                    report(f"{code}: {lp}, {policy} (load average {os.getloadavg()[0]:.2f})",
                           run, bool(prio) and not fifo)  # fmt: skip
                    sys.stdout.flush()
    print("== summary: late answers (fraction, longest run), latency instant -> estimate p50 / "
          "p99 / max, CPU total")  # fmt: skip
    for (code, lp, prio), rs in runs.items():
        for run in rs:
            f = figures(run)
            print(f"{code.name:>6} {lp:<6} prio {prio:>2}: late {f['late']} "
                  f"({100 * (f['late_fraction'] or 0):.2f} %, run {f['longest_held_run']}), "
                  f"p50 {f['p50_us']:.0f} / p99 {f['p99_us']:.0f} / max {f['max_us']:.0f} us, "
                  f"CPU {f['cpu_total']:.0f} %"
                  + ("" if f["overruns"] is None else f", overruns {f['overruns']}"))  # fmt: skip
    base = {(lp, prio): rs for (code, lp, prio), rs in runs.items() if code != HERE}
    if base:
        print(f"== ratios this code / {codes[1]} split (same priority; medians of the runs)")
    for (code, lp, prio), rs in runs.items():
        ref = base.get(("split", prio))
        if code != HERE or ref is None:
            continue
        f, g = median_figures(rs), median_figures(ref)
        print(f"{lp:<6} prio {prio:>2}: late {ratio(f['late'], g['late'])}, "
              f"p50 {ratio(f['p50_us'], g['p50_us'])}, p99 {ratio(f['p99_us'], g['p99_us'])}, "
              f"max {ratio(f['max_us'], g['max_us'])}, CPU "
              f"{ratio(f['cpu_total'], g['cpu_total'])}")  # fmt: skip


def median_figures(runs: list[dict[str, Any]]) -> dict[str, float | None]:
    each = [figures(r) for r in runs]
    out: dict[str, float | None] = {}
    for key in each[0]:
        vals = [v for f in each if (v := f[key]) is not None]
        out[key] = statistics.median(vals) if vals else None
    return out


if __name__ == "__main__":
    main()
