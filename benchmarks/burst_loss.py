"""A burst of loop samples into a live estimator: how many does DDS deliver?

Starts the estimator node (``controller_source: parameters``, no validation) as its own
process, then publishes ``--pairs`` y/u pairs as fast as this process can (serialised
JointStates, the loop topics' QoS of ``clid_ros.wire``), waits until the estimator's counters
stop moving and prints what was sent, what the estimator received (its ``samples`` minus the
``gap`` samples it had to feed for the missing ones) and what was dropped:

    python benchmarks/burst_loss.py [--pairs 50000] [--code DIR]

``--code DIR`` runs the same measurement with the clid_ros of DIR (e.g. DIR).
Set ``ROS_DOMAIN_ID`` / ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` to keep it to yourself.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent

SIMUBF = {"R": [0.8659, -1.2763, 0.5204], "S": [1.0, -0.6283, -0.3717], "T": [0.11]}


def estimator_counters(arrs: list[Any]) -> dict[str, str]:
    st = [s for a in arrs for s in a.status if s.name == "clid_ros: estimator"]
    return {kv.key: kv.value for kv in st[-1].values} if st else {}


def measure(pairs: int, settle: float) -> dict[str, Any]:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from clid_ros import wire
    from clid_ros.nodes import common as c

    log = Path(tempfile.mkdtemp(prefix="burst_")) / "estimator.log"
    cmd = [sys.executable, "-m", "clid_ros.nodes.run", "estimator", "--ros-args"]
    for p in ("controller_source:=parameters", f"rst.R:={SIMUBF['R']}",
              f"rst.S:={SIMUBF['S']}", f"rst.T:={SIMUBF['T']}", "sample_time:=1.0",
              "algorithm:=cloe", "na:=2", "nb:=2", "d:=0", "validate_every:=0",
              "diagnostics_period:=0.2"):  # fmt: skip
        cmd += ["-p", p]
    with open(log, "wb") as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("burst")
    diags: list[Any] = []
    node.create_subscription(DiagnosticArray, c.TOPIC_DIAGNOSTICS, diags.append, 10)
    pub_y = node.create_publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
    pub_u = node.create_publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
    try:
        deadline = time.monotonic() + 60
        while pub_y.get_subscription_count() < 1 or pub_u.get_subscription_count() < 1:
            if time.monotonic() > deadline:
                raise SystemExit(f"the estimator did not come up (log: {log})")
            rclpy.spin_once(node, timeout_sec=0.05)
        enc_y = wire.JointStateEncoder(["y"])
        enc_u = wire.JointStateEncoder(["u", "u_c", "r", "x"])
        t0 = time.perf_counter()
        for k in range(pairs):
            ns = k * 1_000_000_000
            v = 0.001 * (k % 7)
            pub_y.publish(enc_y.encode(ns, [v]))
            pub_u.publish(enc_u.encode(ns, [v, v, v, v]))
        t_pub = time.perf_counter() - t0
        # until the counters stop moving: unchanged over `settle` s *and* 5 diagnostics (a
        # node busy with its backlog publishes none, which is no sign of being done)
        last: tuple[str, str] | None = None
        still, seen = time.monotonic(), len(diags)
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            kv = estimator_counters(diags)
            now = (kv.get("samples", ""), kv.get("alignment_gap_samples", ""))
            if now != last:
                last, still, seen = now, time.monotonic(), len(diags)
            elif time.monotonic() - still >= settle and len(diags) - seen >= 5:
                break
        kv = estimator_counters(diags)
    finally:
        proc.terminate()
        proc.wait(timeout=30)
        node.destroy_node()
        rclpy.try_shutdown()
    samples = int(kv.get("samples", 0))
    gaps = int(kv.get("alignment_gap_samples", 0))
    received = samples - gaps
    align = {k[len("alignment_") :]: int(v) for k, v in kv.items() if k.startswith("alignment_")}
    return {"alignment": align, "sent": pairs, "received": received, "dropped": pairs - received,
            "gap_samples": gaps, "publish_rate": pairs / t_pub,
            "qos": f"{wire.LOOP_QOS.history} depth {wire.LOOP_QOS.depth} "
                   f"{wire.LOOP_QOS.reliability}"}  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=50_000)
    ap.add_argument("--settle", type=float, default=5.0,
                    help="s without a counter change that ends the wait")  # fmt: skip
    ap.add_argument("--code", default=None, help="run with the clid_ros of this checkout")
    args = ap.parse_args()
    if args.code:
        env = dict(os.environ, PYTHONPATH=str(Path(args.code).resolve()))
        return subprocess.call([sys.executable, __file__, "--pairs", str(args.pairs),
                                "--settle", str(args.settle)], env=env)  # fmt: skip
    import clid_ros

    r = measure(args.pairs, args.settle)
    print(f"code {Path(clid_ros.__file__).parent.parent}  loop QoS: {r['qos']}")
    print(f"sent {r['sent']} pairs at {r['publish_rate']:,.0f} pairs/s; received "
          f"{r['received']}, dropped {r['dropped']} ({100 * r['dropped'] / r['sent']:.1f} %), "
          f"fed as gap samples {r['gap_samples']}")  # fmt: skip
    print("estimator alignment counters:", r["alignment"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
