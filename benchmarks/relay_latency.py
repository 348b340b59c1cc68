"""What the excitation relay adds to a loop's latency: input → relay → output over DDS.

A probe participant publishes ``std_msgs/Float64MultiArray`` messages at ``--rate`` Hz for
``--seconds`` on two topics at once: ``/bench/in``, which the excitation node relays to
``/bench/out`` (``input_signal:=/bench/in:data[1]``, ``output_signal:=/bench/out:data[1]``,
PRBS at ``--sample-time``), and ``/bench/direct``, the baseline: one DDS hop, no relay. A second
participant (another context in this process, its own spin thread) takes both and stamps their
arrival (``time.monotonic_ns``). Prints p50/p99/max of publish → arrival for each path, the
relay's added p50/p99 (relay − direct) and the ratio relay / direct, plus the relay process's
CPU (idle for 2 s, then while relaying: the difference per message). Run in its own ROS domain
with loopback discovery (``ROS_DOMAIN_ID`` if set).

    nice -n 10 .venv/bin/python benchmarks/relay_latency.py [--rate 200] [--seconds 10]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(HERE))

from test.rosutil import Probe, isolate_ros  # noqa: E402


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--sample-time", type=float, default=0.01)
    args = ap.parse_args()
    isolate_ros()
    from std_msgs.msg import Float64MultiArray

    log = Path(tempfile.mkdtemp(prefix="relay_bench_")) / "excitation.log"
    cmd = [sys.executable, "-m", "clid_ros.nodes.run", "excitation", "--ros-args",
           "-p", "input_signal:=/bench/in:data[1]", "-p", "output_signal:=/bench/out:data[1]",
           "-p", "mode:=realtime", "-p", "realtime_anchor:=own",
           "-p", f"sample_time:={args.sample_time}", "-p", "samples:=-1"]  # fmt: skip
    with open(log, "wb") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, cwd=HERE)
    sender, receiver = Probe("bench_sender"), Probe("bench_receiver")
    arrivals: dict[str, dict[int, int]] = {"/bench/out": {}, "/bench/direct": {}}
    lock = threading.Lock()

    def sub(topic: str) -> None:
        def cb(msg: Any) -> None:
            t = time.monotonic_ns()
            with lock:
                arrivals[topic][int(msg.data[0])] = t

        receiver.node.create_subscription(Float64MultiArray, topic, cb, 1000)

    try:
        for topic in arrivals:
            sub(topic)
        relay_in = sender.publisher(Float64MultiArray, "/bench/in", 1000)
        direct = sender.publisher(Float64MultiArray, "/bench/direct", 1000)

        def ready() -> bool:
            if proc.poll() is not None:
                raise SystemExit(f"the relay exited:\n{log.read_text()}")
            if relay_in.get_subscription_count() >= 1:
                relay_in.publish(Float64MultiArray(data=[-1.0, 0.0]))
            return -1 in arrivals["/bench/out"] and direct.get_subscription_count() >= 1

        sender.wait_for(ready, 30, "the relay and the direct path")
        idle0, t_idle = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(2.0)  # the relay's CPU with no input (its executor and DDS threads)
        idle = (cpu_seconds(proc.pid) - idle0) / (time.monotonic() - t_idle)
        n = int(args.rate * args.seconds)
        sent: list[int] = []
        cpu0 = cpu_seconds(proc.pid)
        t_start = time.monotonic()
        for i in range(n):
            msg = Float64MultiArray(data=[float(i), 0.0])
            sent.append(time.monotonic_ns())
            relay_in.publish(msg)
            direct.publish(msg)
            delay = t_start + (i + 1) / args.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        wall = time.monotonic() - t_start
        cpu = cpu_seconds(proc.pid) - cpu0

        def complete() -> bool:
            with lock:
                return all(sum(k >= 0 for k in a) >= n for a in arrivals.values())

        with contextlib.suppress(AssertionError):  # report what arrived
            sender.wait_for(complete, 20, "every message on both paths")
        with lock:
            lat = {t: [(a[i] - sent[i]) / 1e3 for i in range(n) if i in a]
                   for t, a in arrivals.items()}  # fmt: skip
    finally:
        sender.close()
        receiver.close()
        proc.terminate()
        proc.wait(timeout=10)
    print(f"relay latency, {n} messages at {args.rate:g} Hz ({args.seconds:g} s), "
          f"T = {args.sample_time:g} s")  # fmt: skip
    for name, topic in (("direct (1 hop)", "/bench/direct"), ("relay (2 hops)", "/bench/out")):
        xs = lat[topic]
        print(f"  {name:15s} received {len(xs)}/{n}: p50 {pct(xs, 0.5):7.0f} us  "
              f"p99 {pct(xs, 0.99):7.0f} us  max {max(xs):7.0f} us")  # fmt: skip
    d, r = lat["/bench/direct"], lat["/bench/out"]
    print(f"  added by the relay: p50 {pct(r, 0.5) - pct(d, 0.5):.0f} us, p99 "
          f"{pct(r, 0.99) - pct(d, 0.99):.0f} us; ratio relay/direct p50 "
          f"{pct(r, 0.5) / pct(d, 0.5):.2f}, p99 {pct(r, 0.99) / pct(d, 0.99):.2f}")  # fmt: skip
    busy = cpu / wall
    print(f"  relay process CPU {100 * busy:.1f} % of a core ({100 * idle:.1f} % idle): "
          f"{(busy - idle) / args.rate * 1e6:.0f} us of CPU per relayed message")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
