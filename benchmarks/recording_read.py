"""Reading a recording, this checkout against another: read + decode + align, and `clid identify`.

Writes (or reuses, ``--keep``) the synthetic SIMUBF recording of ``identify_memory.py`` with
``--samples`` samples, then, in child processes and alternating between the two checkouts
(``--repeat`` times, the minimum kept: the machine is shared), times

* the read stage alone: ``LoopRecording.batches()`` into the estimator's ``SampleAligner``
  (chunk walk, CDR decoding, pairing: the recording layer's part of ``clid identify``);
* ``clid identify FILE.mcap --json`` end to end (reading, estimation, validation, start-up).

    python benchmarks/recording_read.py --samples 3000000 --against /work/wt/base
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

READ = """
import sys, time
from pathlib import Path
from clid_ros.bag.loopdata import LoopRecording
t = time.perf_counter()
rec = LoopRecording(Path(sys.argv[1]))
aligner = rec.aligner()
for batch in rec.batches():
    aligner.add_batch(batch)
print(time.perf_counter() - t, aligner.counters.samples)
"""


def child(code: str, argv: list[str]) -> tuple[float, str]:
    env = dict(os.environ, PYTHONPATH=code)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, *argv], capture_output=True, text=True, env=env,
                         cwd=code, check=True).stdout  # fmt: skip
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3_000_000)
    ap.add_argument("--against", default="/work/wt/base", help="the other checkout")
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
    full: dict[str, float] = {}
    theta: dict[str, list[float]] = {}
    for _ in range(args.repeat):
        for name, code in codes.items():
            _, out = child(code, ["-c", READ, str(path)])
            sec, samples = out.split()
            assert int(samples) == args.samples, (name, samples)
            read[name] = min(read.get(name, float("inf")), float(sec))
            wall, out = child(code, ["-m", "clid_ros.cli", "identify", str(path), "--json",
                                     "--compact"])  # fmt: skip
            full[name] = min(full.get(name, float("inf")), wall)
            theta[name] = json.loads(out)["theta"]
    n = args.samples
    print(f"{path.name}: {path.stat().st_size / 1e6:,.0f} MB, {n:,} samples "
          f"(min of {args.repeat}, {os.cpu_count()} cores, shared)")  # fmt: skip
    for name in codes:
        print(f"  {name:<16} read+decode+align {read[name]:7.2f} s ({n / read[name]:>10,.0f} "
              f"samples/s)   clid identify {full[name]:7.2f} s ({n / full[name]:>9,.0f} "
              "samples/s)")  # fmt: skip
    a, b = codes
    print(f"  ratio: read+decode+align x{read[b] / read[a]:.1f}, clid identify "
          f"x{full[b] / full[a]:.2f}; same estimate: {theta[a] == theta[b]}")  # fmt: skip


if __name__ == "__main__":
    main()
