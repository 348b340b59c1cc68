"""Peak memory of `clid identify` on long recordings: does it grow with the file?

Writes synthetic SIMUBF recordings in the suite's layout (``/clid/y``, ``/clid/u`` JointState
messages, the controller description; 1 kHz stamps) of each ``--samples`` size, runs
``clid identify FILE.mcap --json`` on each in a child process exactly as a user does, and prints
the child's peak resident memory (``wait4`` rusage) and its throughput. The baseline, run in the
same script: the same command on a 1,000-sample recording (the interpreter, numpy, scipy, numba
and the kernel: the fixed cost). With ``--code DIR`` the children import clid_ros from another
checkout (e.g. the commit before the streaming reader, for a before/after in one run).

    python benchmarks/identify_memory.py [--samples 3000000 10000000] [--code DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def write_recording(path: Path, samples: int, block: int = 1_000_000) -> None:
    """SIMUBF data batch-simulated block by block (constant memory), serialised by the suite's
    own JointState encoder (the bytes rclpy would send)."""
    from estimator_speed import simubf_data
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from clid_ros.bag.writer import BagWriter
    from clid_ros.wire import JointStateEncoder

    y, r, u, ctrl = simubf_data(min(samples, block))
    desc = {"type": "rst", "rst": ctrl.as_dict(), "linear": True, "injection": "setpoint",
            "sample_time": 0.001, "scenario": "simubf"}  # fmt: skip
    enc_y = JointStateEncoder(["y"])
    enc_u = JointStateEncoder(["u", "u_c", "r", "x", "y"])
    ts = 1_000_000
    with BagWriter(path) as w:
        w.add_topic("/clid/controller/description", "std_msgs/msg/String", [])
        w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
        w.add_topic("/clid/u", "sensor_msgs/msg/JointState", [])
        w.write("/clid/controller/description",
                bytes(serialize_message(String(data=json.dumps(desc)))), 0, 0)  # fmt: skip
        for k in range(samples):
            i = k % y.size  # the block repeats: the data stay a closed-loop record
            stamp = k * ts
            w.write("/clid/y", enc_y.encode(stamp, [y[i]]), stamp, stamp)
            w.write("/clid/u", enc_u.encode(stamp, [u[i], u[i], r[i], r[i], y[i]]), stamp + 1,
                    stamp)  # fmt: skip


def identify(path: Path, code: str | None) -> tuple[float, float, dict[str, object]]:
    """``(peak RSS [MB], wall time [s], result JSON)`` of ``clid identify path --json``."""
    env = dict(os.environ)
    if code:
        env["PYTHONPATH"] = code  # and run there: `python -m` puts the working directory first
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "clid_ros.cli", "identify", str(path),
                             "--json", "--compact"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=code)  # fmt: skip
    out = proc.stdout.read() if proc.stdout else b""
    err = proc.stderr.read() if proc.stderr else b""
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"clid identify failed: {err.decode(errors='replace')[-500:]}")
    return usage.ru_maxrss / 1024, wall, json.loads(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[3_000_000, 10_000_000])
    ap.add_argument("--code", default=None, help="import clid_ros from this checkout")
    ap.add_argument("--keep", default=None, help="directory for the recordings (reused)")
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    print(f"code: {args.code or 'this checkout'}; recordings in {root}")
    rows = []
    for n in [1_000, *args.samples]:
        path = root / f"simubf_{n}.mcap"
        if not path.exists():
            t0 = time.perf_counter()
            write_recording(path, n)
            print(f"  wrote {path.name}: {path.stat().st_size / 1e6:,.0f} MB in "
                  f"{time.perf_counter() - t0:.0f} s")  # fmt: skip
        rss, wall, res = identify(path, args.code)
        samples = int(res["samples"])  # type: ignore[call-overload]
        rows.append((n, rss, wall, samples))
    base = rows[0][1]
    print(f"{'samples':>12}{'peak RSS':>12}{'vs 1k':>8}{'wall':>9}{'samples/s':>12}")
    for n, rss, wall, samples in rows:
        assert samples == n, (samples, n)
        print(f"{n:>12,}{rss:>9,.0f} MB{rss / base:>7.2f}x{wall:>8.1f}s{n / wall:>12,.0f}")
    if len(rows) > 2:
        print(f"peak RSS {rows[-1][0]:,} vs {rows[-2][0]:,} samples: "
              f"x{rows[-1][1] / rows[-2][1]:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
