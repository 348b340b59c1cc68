"""Reading a recording, this checkout against another: read + decode + align, and `clid identify`.

Writes (or reuses, ``--keep``) the synthetic SIMUBF recording of ``identify_memory.py`` with
``--samples`` samples, then, in child processes and alternating between the two checkouts
(``--repeat`` times, the minimum kept: the machine is shared), times

* the read stage alone: ``LoopRecording.batches()`` into the estimator's ``SampleAligner``
  (chunk walk, CDR decoding, pairing: the recording layer's part of ``clid identify``);
* ``clid identify FILE.mcap --json`` end to end (reading, estimation, validation, start-up).

    python benchmarks/recording_read.py --samples 3000000 --against DIR
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

READ = """
import sys, time
from pathlib import Path
from clid_ros.bag.loopdata import LoopRecording
t, c = time.perf_counter(), time.process_time()
rec = LoopRecording(Path(sys.argv[1]))
aligner = rec.aligner()
for batch in rec.batches():
    aligner.add_batch(batch)
print(time.perf_counter() - t, time.process_time() - c, aligner.counters.samples)
"""


def child(code: str, argv: list[str]) -> tuple[float, float, str]:
    """``(wall [s], CPU [s], stdout)`` of a child process importing clid_ros from ``code``."""
    env = dict(os.environ, PYTHONPATH=code)
    t0 = time.perf_counter()
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env,
                         cwd=code, check=True).stdout  # fmt: skip
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime
    return time.perf_counter() - t0, cpu, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3_000_000)
    ap.add_argument(
        "--against",
        required=True,
        help="the other checkout (e.g. a clone at the commit before a change)",
    )
    ap.add_argument("--keep", default=None, help="directory for the recording (reused)")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    root = Path(args.keep or tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"simubf_{args.samples}.mcap"
    if not path.exists():
        from identify_memory import write_recording

        write_recording(path, args.samples)
    here = str(Path(__file__).resolve().parent.parent)
    codes = {"this checkout": here, args.against: str(Path(args.against).resolve())}
    read: dict[str, float] = {}
    read_cpu: dict[str, float] = {}
    full: dict[str, float] = {}
    full_cpu: dict[str, float] = {}
    theta: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for name, code in codes.items():
            _, _, out = child(code, ["-c", READ, str(path)])
            sec, cpu, samples = out.split()
            assert int(samples) == args.samples, (name, samples)
            read[name] = min(read.get(name, float("inf")), float(sec))
            read_cpu[name] = min(read_cpu.get(name, float("inf")), float(cpu))
            wall, cpu_all, out = child(code, ["-m", "clid_ros.cli", "identify", str(path),
                                              "--json", "--compact"])  # fmt: skip
            full[name] = min(full.get(name, float("inf")), wall)
            full_cpu[name] = min(full_cpu.get(name, float("inf")), cpu_all)
            theta[name] = json.loads(out)["theta"]
    n = args.samples
    print(f"{path.name}: {path.stat().st_size / 1e6:,.0f} MB, {n:,} samples "
          f"(min of {args.repeat}, {os.cpu_count()} cores, shared; samples/s of wall time, "
          "CPU time in brackets)")  # fmt: skip
    for name in codes:
        print(f"  {name:<16} read+decode+align {read[name]:6.2f} s ({read_cpu[name]:6.2f} s CPU) "
              f"{n / read[name]:>9,.0f} samples/s ({n / read_cpu[name]:>9,.0f})   "
              f"clid identify {full[name]:6.2f} s ({full_cpu[name]:6.2f} s CPU) "
              f"{n / full[name]:>9,.0f} samples/s ({n / full_cpu[name]:>9,.0f})")  # fmt: skip
    a, b = codes
    print(f"  ratio: read+decode+align x{read[b] / read[a]:.1f} (CPU x"
          f"{read_cpu[b] / read_cpu[a]:.1f}), clid identify x{full[b] / full[a]:.2f} (CPU x"
          f"{full_cpu[b] / full_cpu[a]:.2f}); same estimate: {theta[a] == theta[b]}")  # fmt: skip


if __name__ == "__main__":
    main()
