"""What the sampled (headerless) time base costs in accuracy against the stamped one, same loop.

For each rate in ``--rates`` (Hz) and each of ``--runs`` runs, one real-time SIMUBF loop
(``clid launch --scenario simubf --realtime --sample-time 1/rate --samples S
--loop-process P``, built in this process with the launcher's own ``make_plan`` so that the
loop can be told to wait for one more subscriber) is identified by two estimators at once:

* the launch's own (**stamped**): ``clid/y`` and ``clid/u`` paired by their header stamps,
  exact whatever the delivery delays;
* a second estimator process (**sampled**), namespace ``/sampled`` (its outputs and result under
  ``/sampled/clid/estimator/``), with the same algorithm, orders and settings as the launch's,
  the controller from the loop's ``clid/controller/description`` (remapped to it), and the
  default specs made absolute and forced sampled: ``y_signal /clid/y:position[y]``,
  ``u_signal /clid/u:position[u]``, ``r_signal /clid/u:position[r]``, ``time_base: sampled``,
  ``sample_time: 1/rate`` — the zero-order-hold grid of ``clid_ros/core/sampling.py``
  (``t0`` = first ``y`` receipt + T/2, ``r`` as it was when the instant's ``y`` arrived),
  as for a robot's headerless topics. ``operating_point: none`` is set explicitly (``auto``
  would be ``first`` for these non-default specs): the clid loop starts from rest at 0, so
  both estimators see the same numbers. ``signal_reliability`` is ``--signal-reliability``
  (default ``reliable``, the delivery of the stamped path, so that only the time base differs).

The loop waits for the second estimator's subscriptions (``clid/y`` and ``clid/u``: the
plant's / loop node's ``wait_for_subscribers`` and the controller's / loop node's
``wait_for_u_subscribers`` counts, +1), so neither estimator misses the start. Both are compared
with the **offline** estimate: the lock-step ``clid launch`` of the same scenario, seed, samples
and sample time (the data a real-time loop gives when no answer is late), once per rate.

Printed per rate: mean and max |Δθ| (over the runs and the parameters) of stamped − offline,
sampled − offline, sampled − stamped, the mean θ of each path, sampled − offline relative to
|θ offline|, the ratio sampled/stamped of the errors against offline (when the stamped one is not
exact: a late answer), the sampler's counts (``repeated_y/u/r``: instants that held the previous
instant's value, a message more than T/2 late; ``stale_y/u/r``), the loop's late answers (the
plant held its input: ``late_answers`` of the stamped result) and, ``--loop-process single``,
the loop node's overruns (answers computed after the next instant, from its last log line),
summed over the runs.

The node processes run the clid_ros of ``PYTHONPATH`` when it is set (another checkout's code,
e.g. a changed sampler: ``PYTHONPATH=DIR``, run from a directory outside any checkout, since
``python -m`` puts the working directory first), else this checkout's.

    nice -n 10 python benchmarks/sampled_vs_stamped.py [--runs 5] [--rates 50,100,200]
        [--samples 2000] [--loop-process single|split] [--seed 0] [--algorithm afcloe]
        [--signal-reliability reliable|best_effort]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

NS = "/sampled"
SIGNALS = {"y": "/clid/y:position[y]", "u": "/clid/u:position[u]", "r": "/clid/u:position[r]"}
#: the loop node's last line: ``plant: N samples done (…, K overruns)``
OVERRUNS = re.compile(r"samples done \(.*?(\d+) overruns\)")
COUNTS = ("repeated_y", "repeated_u", "repeated_r", "stale_y", "stale_u", "stale_r")


def launch_argv(args: argparse.Namespace, rate: float, realtime: bool) -> list[str]:
    argv = ["launch", "--scenario", "simubf", "--sample-time", repr(1.0 / rate), "--samples",
            str(args.samples), "--seed", str(args.seed), "--algorithm", args.algorithm,
            "--loop-process", args.loop_process, "--quiet"]  # fmt: skip
    return argv + (["--realtime"] if realtime else [])


def build_plan(args: argparse.Namespace, rate: float, realtime: bool) -> Any:
    from clid_ros.cli import build_parser
    from clid_ros.launcher import make_plan

    parser, _ = build_parser()
    return make_plan(parser.parse_args(launch_argv(args, rate, realtime)))


def sampled_command(plan: Any, rate: float, reliability: str) -> list[str]:
    """The second estimator: the launch estimator's parameters, its signals sampled."""
    from clid_ros.launcher import _param

    params = dict(plan.nodes["estimator"])
    for name in ("y_source", "wait_for_subscribers"):
        params.pop(name, None)
    params.update(controller_source="topic", time_base="sampled", sample_time=1.0 / rate,
                  operating_point="none", signal_reliability=reliability,
                  y_signal=SIGNALS["y"], u_signal=SIGNALS["u"], r_signal=SIGNALS["r"])  # fmt: skip
    cmd = [sys.executable, "-m", "clid_ros.nodes.run", "estimator", "--ros-args",
           "-r", f"__ns:={NS}", "-r", f"{NS}/clid/controller/description:=/clid/controller/"
           "description"]  # fmt: skip
    for key, val in params.items():
        cmd += _param(key, val)
    return cmd


def wait_for_one_more(plan: Any) -> None:
    """The loop starts once the second estimator's ``clid/y`` and ``clid/u`` subscriptions are
    matched too."""
    if "loop" in plan.nodes:
        plan.nodes["loop"]["wait_for_subscribers"] += 1
        plan.nodes["loop"]["wait_for_u_subscribers"] += 1
    else:
        plan.nodes["plant"]["wait_for_subscribers"] += 1
        plan.nodes["controller"]["wait_for_subscribers"] += 1


def offline(args: argparse.Namespace, rate: float) -> dict[str, Any]:
    """The lock-step run of the same scenario, seed, samples and sample time."""
    from clid_ros.launcher import run_plan

    plan = build_plan(args, rate, realtime=False)
    log_dir = Path(tempfile.mkdtemp(prefix="clid_svs_lockstep_"))
    code, result, error = run_plan(plan, timeout=120 + 0.01 * args.samples, log_dir=log_dir,
                                   progress=False)  # fmt: skip
    if code != 0 or result is None:
        raise SystemExit(f"the lock-step run at {rate:g} Hz failed: {error}")
    return result


def realtime_pair(args: argparse.Namespace, rate: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """One real-time loop, both estimators; returns (stamped result, sampled result)."""
    from std_msgs.msg import String

    from clid_ros import wire
    from clid_ros.launcher import Launcher, ResultWatcher
    from clid_ros.nodes import common as c

    plan = build_plan(args, rate, realtime=True)
    wait_for_one_more(plan)
    plan.extra["sampled"] = sampled_command(plan, rate, args.signal_reliability)
    log_dir = Path(tempfile.mkdtemp(prefix="clid_svs_"))
    launcher = Launcher(plan, log_dir=log_dir, progress=False)
    watcher = ResultWatcher()
    sampled: dict[str, Any] = {}
    watcher.node.create_subscription(
        String, f"{NS}/{wire.TOPIC_RESULT}", lambda m: sampled.update(json.loads(m.data)),
        c.LATCHED_QOS,
    )  # fmt: skip
    timeout = 120 + 2.0 * args.samples / rate
    error = ""
    try:
        launcher.start()
        t0 = time.monotonic()
        while watcher.result is None or not sampled:
            bad = launcher.failed_child()
            if bad is not None:
                error = f"node '{bad.name}' exited {bad.proc.returncode}:\n{bad.tail()}"
                break
            if time.monotonic() - t0 > timeout:
                error = (f"timed out after {timeout:.0f} s (stamped result "
                         f"{'in' if watcher.result else 'missing'}, sampled "
                         f"{'in' if sampled else 'missing'}; logs in {log_dir})")  # fmt: skip
                break
            time.sleep(0.05)
    finally:
        launcher.stop()
        watcher.close()
    if error:
        raise SystemExit(f"the real-time run at {rate:g} Hz failed: {error}")
    assert watcher.result is not None
    found = OVERRUNS.findall((log_dir / "loop.log").read_text(errors="replace")) \
        if (log_dir / "loop.log").is_file() else []  # fmt: skip
    watcher.result["loop_overruns"] = int(found[-1]) if found else None
    return watcher.result, sampled


def dtheta(a: dict[str, Any], b: dict[str, Any]) -> np.ndarray:
    return np.abs(np.asarray(a["theta"], float) - np.asarray(b["theta"], float))


def ratio(a: float, b: float) -> str:
    if b == 0:
        return "x-" if a == 0 else "x inf"
    return f"x{a / b:.2f}"


def report(rate: float, ref: dict[str, Any], runs: list[tuple[dict, dict]], S: int) -> None:
    pairs = {
        "stamped - offline": [dtheta(st, ref) for st, _ in runs],
        "sampled - offline": [dtheta(sa, ref) for _, sa in runs],
        "sampled - stamped": [dtheta(sa, st) for st, sa in runs],
    }
    print(f"== {rate:g} Hz (T = {1e3 / rate:g} ms), {len(runs)} runs of {S} samples; offline "
          f"theta {[round(v, 4) for v in ref['theta']]}")  # fmt: skip
    print(f"{'|dtheta|':<20} {'mean':>10} {'max':>10}   per run (max)")
    means = {}
    for name, ds in pairs.items():
        allv = np.concatenate(ds)
        means[name] = float(allv.mean())
        per = " ".join(f"{d.max():.2e}" for d in ds)
        print(f"{name:<20} {allv.mean():10.2e} {allv.max():10.2e}   {per}")
    for name, i in (("stamped", 0), ("sampled", 1)):
        mean = np.mean([np.asarray(run[i]["theta"], float) for run in runs], axis=0)
        print(f"theta {name} (mean over runs): {np.round(mean, 4).tolist()}")
    scale = np.abs(np.asarray(ref["theta"], float))
    rel = np.concatenate([dtheta(sa, ref) / scale for _, sa in runs])
    print(f"sampled - offline relative to |theta offline|: mean {100 * rel.mean():.3f} %, max "
          f"{100 * rel.max():.3f} %")  # fmt: skip
    if means["stamped - offline"] > 0:  # (0: no answer was late, the stamped path is exact)
        print(f"sampled/stamped error against offline (mean): "
              f"{ratio(means['sampled - offline'], means['stamped - offline'])}")  # fmt: skip
    counts = {k: sum(int((sa.get("sampler") or {}).get(k, 0)) for _, sa in runs) for k in COUNTS}
    fed = [int((sa.get("sampler") or {}).get("fed", 0)) for _, sa in runs]
    print("sampler (sum over runs): " + ", ".join(f"{k} {v}" for k, v in counts.items())
          + f"; fed per run {fed}")  # fmt: skip
    late = [int((st.get("late_answers") or {}).get("count") or 0) for st, _ in runs]
    print(f"late answers (stamped result): {sum(late)} of {S * len(runs)} "
          f"({100 * sum(late) / (S * len(runs)):.2f} %), per run {late}")  # fmt: skip
    over = [st.get("loop_overruns") for st, _ in runs]
    if any(v is not None for v in over):
        print(f"loop node overruns: per run {over}")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--rates", default="50,100,200", help="comma-separated rates [Hz]")
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0, help="plant noise seed (every run)")
    ap.add_argument("--algorithm", default="afcloe")
    ap.add_argument(
        "--loop-process",
        choices=["single", "split"],
        default="single",
        help="clid launch --loop-process (default single: fewer late answers)",
    )
    ap.add_argument(
        "--signal-reliability",
        choices=["reliable", "best_effort"],
        default="reliable",
        help="the sampled estimator's signal_reliability",
    )
    args = ap.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("PYTHONPATH", str(HERE))
    rates = [float(r) for r in args.rates.split(",")]
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; SIMUBF, "
          f"{args.algorithm}, {args.samples} samples, seed {args.seed}, loop process "
          f"{args.loop_process}, sampled signal_reliability {args.signal_reliability}")  # fmt: skip
    for rate in rates:
        t = time.monotonic()
        ref = offline(args, rate)
        print(f"  {rate:g} Hz: lock-step done ({time.monotonic() - t:.1f} s)", file=sys.stderr)
        runs = []
        for i in range(args.runs):
            t = time.monotonic()
            runs.append(realtime_pair(args, rate))
            print(f"  {rate:g} Hz: run {i + 1}/{args.runs} done ({time.monotonic() - t:.1f} s, "
                  f"load {os.getloadavg()[0]:.2f})", file=sys.stderr, flush=True)  # fmt: skip
        report(rate, ref, runs, args.samples)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
