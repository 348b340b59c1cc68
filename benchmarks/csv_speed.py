"""`clid identify FILE.csv` end to end, and the CSV reading alone: speed and peak memory.

Writes SIMUBF closed-loop CSV files as ``clid simulate`` does (header ``t,r,u,y``, ``repr(float)``
cells, CRLF; batch-simulated, the 1,000,000-sample block repeated for longer files: constant
memory; in a child process, so that this one stays small: a child's peak RSS counts from its
parent's), then, in a child process per measurement (exactly as a user runs it, peak resident
memory from ``wait4``):

- ``read``: the file's blocks read by ``clid_ros.io.csvio.CsvLoopFile`` and nothing else
  (rows/s, peak RSS);
- ``identify``: ``clid identify FILE.csv --scenario simubf --json --compact`` (samples/s including
  start-up, reading, estimation and validation; peak RSS);
- with ``--report``: ``clid report FILE.csv --scenario simubf --out DIR`` (wall, peak RSS, or the
  last line of its error).

Times of the ``--samples`` files are the fastest of ``--repeat`` runs (a shared machine's load
only ever adds time); the ``--memory`` files are run once.

Each is run for this checkout and, with ``--code DIR``, for another one (e.g. the code before the
fast reader, ``DIR``) in the same run, and the ratios are printed.

    nice -n 10 python benchmarks/csv_speed.py [--samples 1000000] [--memory 5000000 10000000]
        [--code DIR] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

READ_ONLY = """
import json, sys, time
t0 = time.perf_counter()
from clid_ros.io.csvio import CsvLoopFile
t1 = time.perf_counter()
n = sum(len(b) for b in CsvLoopFile(sys.argv[1]).blocks())
print(json.dumps({"rows": n, "read_s": time.perf_counter() - t1, "import_s": t1 - t0}))
"""


def write_csv_file(path: Path, samples: int, block: int = 1_000_000) -> None:
    """SIMUBF rows ``t = k·1 ms, r, u, y`` in ``clid simulate``'s format, block by block."""
    from estimator_speed import simubf_data

    y, r, u, _ = simubf_data(min(samples, block))
    m = y.size
    yl, rl, ul = y.tolist(), r.tolist(), u.tolist()
    with open(path, "w", newline="") as fh:
        fh.write("t,r,u,y\r\n")
        for start in range(0, samples, m):
            n = min(m, samples - start)
            fh.write("".join(f"{(start + i) * 1e-3!r},{rl[i]!r},{ul[i]!r},{yl[i]!r}\r\n"
                             for i in range(n)))  # fmt: skip


def child(argv: list[str], code: Path, check: bool = True) -> tuple[float, float, str]:
    """``(peak RSS [MB], wall [s], stdout)`` of ``python argv`` importing clid_ros from
    ``code`` (its own peak: ``wait4``'s rusage of that child); without ``check`` a failure
    gives ``stdout`` ``"failed: <last line of stderr>"``."""
    env = dict(os.environ, PYTHONPATH=str(code))
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, *argv], stdout=subprocess.PIPE, stderr=err,
                                env=env, cwd=code)  # fmt: skip
        out = proc.stdout.read() if proc.stdout else b""
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            text = err.read().decode(errors="replace")
            if check:
                raise SystemExit(f"{argv} in {code} failed: {text}")
            out = b"failed: " + (text.strip().splitlines() or [""])[-1].encode()
    return usage.ru_maxrss / 1024, wall, out.decode()


def measure(path: Path, code: Path, repeat: int) -> dict[str, float]:
    """Reading alone and ``clid identify``, each the fastest of ``repeat`` runs (peak RSS: the
    largest)."""
    res: dict[str, float] = {}
    for _ in range(repeat):
        rss, _, out = child(["-c", READ_ONLY, str(path)], code)
        r = json.loads(out)
        res.update(rows=r["rows"], read_s=min(r["read_s"], res.get("read_s", math.inf)),
                   read_rss=max(rss, res.get("read_rss", 0.0)))  # fmt: skip
        rss, wall, out = child(["-m", "clid_ros.cli", "identify", str(path), "--scenario",
                                "simubf", "--json", "--compact"], code)  # fmt: skip
        samples = json.loads(out)["samples"]
        assert samples == r["rows"], (samples, r["rows"])
        res.update(identify_s=min(wall, res.get("identify_s", math.inf)),
                   identify_rss=max(rss, res.get("identify_rss", 0.0)))  # fmt: skip
    return res


def report(path: Path, code: Path, out: Path) -> dict[str, Any]:
    """``clid report FILE.csv --scenario simubf`` (peak RSS, wall; or how it failed)."""
    rss, wall, text = child(["-m", "clid_ros.cli", "report", str(path), "--scenario", "simubf",
                             "--out", str(out)], code, check=False)  # fmt: skip
    failed = text.startswith("failed: ")
    return {"report_s": wall, "report_rss": rss, "report_failed": text[:160] if failed else ""}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, nargs="+", default=[1_000_000])
    ap.add_argument("--memory", type=int, nargs="*", default=[5_000_000, 10_000_000],
                    help="longer files: identify's peak memory (and speed)")  # fmt: skip
    ap.add_argument("--code", type=Path, default=None, help="the other checkout (baseline)")
    ap.add_argument("--base-max", type=int, default=5_000_000,
                    help="run the baseline only on files up to this many rows")  # fmt: skip
    ap.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="runs per measurement of the --samples files (the fastest is shown)",
    )
    ap.add_argument("--keep", type=Path, default=None, help="directory for the CSV files (reused)")
    ap.add_argument("--report", action="store_true", help="also time `clid report` of each file")
    ap.add_argument("--write", nargs=2, metavar=("N", "PATH"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.write:
        write_csv_file(Path(args.write[1]), int(args.write[0]))
        return
    root = args.keep or Path(tempfile.mkdtemp())
    root.mkdir(parents=True, exist_ok=True)
    codes = [("this", ROOT)] + ([("base", args.code.resolve())] if args.code else [])
    print(f"this: {ROOT}; base: {args.code or '-'}; files in {root}")
    rows = []
    for n in sorted({*args.samples, *args.memory}):
        path = root / f"simubf_{n}.csv"
        if not path.exists():
            t0 = time.perf_counter()
            # in a child: the parent stays small (a child's peak RSS starts from its parent's)
            subprocess.run([sys.executable, __file__, "--write", str(n), str(path)], check=True)
            print(f"  wrote {path.name}: {path.stat().st_size / 1e6:,.0f} MB in "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)  # fmt: skip
        for name, code in codes:
            if name == "base" and n > args.base_max:
                continue
            m: dict[str, Any] = measure(path, code, args.repeat if n in args.samples else 1)
            if args.report:
                m.update(report(path, code, root / f"report_{name}_{n}"))
            rows.append((n, name, m))
            print(f"  {name:>4} {n:>11,}: read {m['read_s']:6.2f} s ({n / m['read_s']:>10,.0f} "
                  f"rows/s, {m['read_rss']:6,.0f} MB)  identify {m['identify_s']:6.1f} s "
                  f"({n / m['identify_s']:>9,.0f} samples/s, {m['identify_rss']:6,.0f} MB)",
                  flush=True)  # fmt: skip
    print(f"\n{'samples':>11} {'code':>5} {'read s':>8} {'rows/s':>11} {'read RSS':>9} "
          f"{'ident s':>8} {'samples/s':>10} {'peak RSS':>9}")  # fmt: skip
    for n, name, m in rows:
        print(f"{n:>11,} {name:>5} {m['read_s']:>8.2f} {n / m['read_s']:>11,.0f} "
              f"{m['read_rss']:>6,.0f} MB {m['identify_s']:>8.1f} {n / m['identify_s']:>10,.0f} "
              f"{m['identify_rss']:>6,.0f} MB")  # fmt: skip
    if args.report:
        print(f"\n{'samples':>11} {'code':>5} {'report s':>9} {'peak RSS':>9}")
        for n, name, m in rows:
            res = m["report_failed"] or ""
            print(f"{n:>11,} {name:>5} {m['report_s']:>9.1f} {m['report_rss']:>6,.0f} MB  {res}")
    by = {(n, name): m for n, name, m in rows}
    for n in sorted({n for n, _, _ in rows}):
        if (n, "base") in by:
            a, b = by[(n, "this")], by[(n, "base")]
            print(f"{n:>11,} this/base: reading x{b['read_s'] / a['read_s']:.1f} faster, "
                  f"identify x{b['identify_s'] / a['identify_s']:.2f} faster, peak RSS "
                  f"{a['identify_rss'] / b['identify_rss']:.2f}x")  # fmt: skip


if __name__ == "__main__":
    main()
