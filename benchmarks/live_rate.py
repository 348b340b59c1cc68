"""Lock-step rate of the whole node suite vs a bare rclpy ping-pong, measured in one run.

Each lock-step sample needs one round trip plant → controller → plant over DDS, so the ceiling
is the round-trip rate of two rclpy processes exchanging the same message type
(``sensor_msgs/JointState``, reliable QoS). Both are measured here, back to back:

    python benchmarks/live_rate.py [--samples 2000] [--pings 2000] [--scenario simubf]

Prints the ping-pong round trips per second, the suite's samples per second (from the
estimator's own wall clock, first to last sample), their ratio, and the alignment counters
(lost/gap samples must be 0).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def ponger() -> None:
    import rclpy
    from sensor_msgs.msg import JointState

    from clid_ros.nodes import common as c

    rclpy.init()
    node = rclpy.create_node("pong")
    pub = node.create_publisher(JointState, "bench/pong", c.LOOP_QOS)
    node.create_subscription(JointState, "bench/ping", pub.publish, c.LOOP_QOS)
    ex = c.make_executor()
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def ping_pong(n: int, executor: str) -> float:
    """Round trips per second between this process and a ponger process (``executor``:
    ``single`` = rclpy's Python SingleThreadedExecutor, ``events`` = its C++ EventsExecutor)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from clid_ros.nodes import common as c

    os.environ["CLID_ROS_EXECUTOR"] = executor
    proc = subprocess.Popen([sys.executable, __file__, "--role", "ponger"])
    rclpy.init()
    node = rclpy.create_node("ping")
    pub = node.create_publisher(JointState, "bench/ping", c.LOOP_QOS)
    count = [0]
    t_first = [0.0]

    def on_pong(msg: JointState) -> None:
        count[0] += 1
        if count[0] == 1:
            t_first[0] = time.perf_counter()
        if count[0] <= n:
            pub.publish(c.sample_msg(count[0], ["y"], [float(count[0])]))

    sub = node.create_subscription(JointState, "bench/pong", on_pong, c.LOOP_QOS)
    ex = c.make_executor()
    ex.add_node(node)
    deadline = time.monotonic() + 60
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and (
        time.monotonic() < deadline
    ):
        ex.spin_once(timeout_sec=0.05)
    time.sleep(0.5)
    pub.publish(c.sample_msg(0, ["y"], [0.0]))
    while count[0] <= n and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.5)
    rate = (count[0] - 1) / (time.perf_counter() - t_first[0])
    proc.terminate()
    proc.wait(timeout=10)
    node.destroy_node()
    rclpy.try_shutdown()
    return rate


def suite_rate(scenario: str, samples: int, algorithm: str) -> dict[str, object]:
    from clid_ros.cli import build_parser
    from clid_ros.launcher import make_plan, run_plan

    parser, _ = build_parser()
    args = parser.parse_args(["launch", "--scenario", scenario, "--samples", str(samples),
                              "--algorithm", algorithm, "--validate-every", "0"])  # fmt: skip
    plan = make_plan(args)
    code, result, error = run_plan(plan, timeout=300, log_dir=Path(tempfile.mkdtemp()),
                                   progress=False, total=samples)  # fmt: skip
    if code != 0 or result is None:
        raise SystemExit(f"suite run failed: {error}")
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", default="main", choices=["main", "ponger"])
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--pings", type=int, default=2000)
    ap.add_argument("--scenario", default="simubf")
    ap.add_argument("--algorithm", default="afcloe")
    args = ap.parse_args()
    if args.role == "ponger":
        ponger()
        return
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    pp = {ex: ping_pong(args.pings, ex) for ex in ("single", "events")}
    os.environ["CLID_ROS_EXECUTOR"] = "events"
    res = suite_rate(args.scenario, args.samples, args.algorithm)
    rate = res["samples"] / res["wall_time_s"]  # type: ignore[operator]
    rmw = os.environ.get("RMW_IMPLEMENTATION", "default (rmw_fastrtps_cpp)")
    print(f"machine: {os.cpu_count()} cores; rmw: {rmw}")
    labels = {"single": "SingleThreadedExecutor (Python)", "events": "EventsExecutor (C++)"}
    for ex, label in labels.items():
        print(f"bare rclpy ping-pong, {label}: {pp[ex]:,.0f} round trips/s "
              f"({1e6 / pp[ex]:.0f} us each)")  # fmt: skip
    print(f"lock-step suite ({args.scenario}, {args.algorithm}, 4 processes, EventsExecutor): "
          f"{rate:,.0f} samples/s over {res['samples']} samples")  # fmt: skip
    for ex in labels:
        print(f"ratio suite / ping-pong ({ex}): {rate / pp[ex]:.2f}")
    print(f"alignment counters: {res['alignment']}")


if __name__ == "__main__":
    main()
