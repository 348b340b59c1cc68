"""``clid info`` and ``clid replay``: look into a recording, or play it back into ROS."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ..wire import WireError
from .errors import BagError

PROGRESS_MIN_BYTES = 4 * 1024 * 1024


class ProgressBar:
    """A one-line progress bar on stderr (only for long files, or when forced)."""

    def __init__(self, label: str, enabled: bool) -> None:
        self.label = label
        self.enabled = enabled
        self.shown = False

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        frac = min(1.0, done / total)
        bar = "#" * int(30 * frac)
        print(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f} %", end="", file=sys.stderr)
        self.shown = True
        if frac >= 1.0:
            print(file=sys.stderr)

    @classmethod
    def for_file(cls, label: str, size: int, force: bool) -> ProgressBar:
        return cls(label, force or (size >= PROGRESS_MIN_BYTES and sys.stderr.isatty()))


def info_dict(path: str, *, progress: bool = False) -> dict[str, Any]:
    from pathlib import Path

    from .loopdata import scan_recording
    from .reader import ChunkMessages, ReadReport, check_mcap, iter_chunks

    p = check_mcap(path)
    size = p.stat().st_size
    report = ReadReport(path=p, size=size)
    first = last = None
    bar = ProgressBar.for_file("reading", size, progress)
    for item in iter_chunks(p, progress=bar, report=report):
        if isinstance(item, ChunkMessages):
            lo, hi = int(item.log_time.min()), int(item.log_time.max())
        else:
            lo = hi = item[2]
        first = lo if first is None else min(first, lo)
        last = hi if last is None else max(last, hi)
    out: dict[str, Any] = {
        "path": str(Path(path)),
        "size_bytes": size,
        "profile": report.profile,
        "complete": report.complete,
        "status": report.describe(),
        "damage": list(report.damage) or None,
        "chunks": report.chunks,
        "messages": report.messages,
        "duration_s": (last - first) / 1e9 if first is not None and last is not None else 0.0,
        "start_ns": first,
        "topics": {k: {"type": v[0], "messages": v[1]} for k, v in sorted(report.topics.items())},
        "rosbag2_metadata": "rosbag2" in report.metadata,
    }
    try:
        rows, meta = scan_recording(p)
    except (BagError, WireError) as exc:
        out["loop"] = None
        out["loop_error"] = str(exc)
        return out
    desc = meta.get("controller_description") or {}
    out["loop"] = {
        "samples": rows,
        "sample_time": meta["sample_time"],
        "scenario": meta.get("scenario"),
        "injection": meta.get("injection"),
        "controller": {
            "type": desc.get("type"),
            "rst": desc.get("rst"),
            "linear": desc.get("linear"),
        },
        "alignment": meta["alignment"],
        "late_answers": meta["late_answers"],
        "live_result": meta.get("live_result"),
        "switches": meta["laws"],
        "switch_problems": meta["law_problems"],
    }
    return out


def format_info(d: dict[str, Any]) -> str:
    from ..core.late import late_answer_warning

    lines = [f"file:      {d['path']} ({d['size_bytes']:,} bytes, profile {d['profile'] or '?'})",
             f"status:    {d['status']}",
             f"duration:  {d['duration_s']:.3f} s, {d['messages']} messages"]  # fmt: skip
    lines.append("topics:")
    for name, t in d["topics"].items():
        lines.append(f"  {name:<34} {t['messages']:>8}  {t['type']}")
    loop = d.get("loop")
    if loop:
        ctrl = loop["controller"]
        rst = ctrl.get("rst") or {}
        lines.append(f"scenario:  {loop['scenario']}  ({loop['injection']} injection, "
                     f"T = {loop['sample_time']} s, {loop['samples']} paired samples)")  # fmt: skip
        lines.append(f"controller: {ctrl.get('type')}  R={rst.get('R')} S={rst.get('S')} "
                     f"T={rst.get('T')}")  # fmt: skip
        al = loop["alignment"]
        if any(al[k] for k in ("duplicates", "out_of_order", "lost", "gap_samples")):
            lines.append(f"alignment: {al}")
        late = loop["late_answers"]
        if late["fraction"] is None:
            lines.append("late answers: not recorded (the plant did not send u_applied/held)")
        else:
            lines.append(f"late answers: {late['count']} of {late['samples']} "
                         f"({100 * late['fraction']:.2f} %), longest run "
                         f"{late['longest_run']}")  # fmt: skip
        warning = late_answer_warning(late)
        if warning:
            lines.append(f"WARNING: {warning}")
        if loop.get("live_result"):
            lr = loop["live_result"]
            lines.append(f"live estimate ({lr['algorithm']}, {lr['samples']} samples): "
                         f"{[round(x, 6) for x in lr['theta']]}")  # fmt: skip
        switches = loop.get("switches") or []
        if len(switches) > 1:
            lines.append(f"controller switches: {len(switches) - 1} "
                         "(clid identify --segment K: the samples of law K)")  # fmt: skip
            for law in switches:
                start = "start" if law["switch_stamp"] is None else f"{law['switch_stamp']} ns"
                lines.append(f"  law {law['switch_index']:<3} from {start:<24} {law['type']!s:<6} "
                             f"y {law['y_messages']:>8}  u {law['u_messages']:>8}  "
                             f"samples {law['samples']:>8}")  # fmt: skip
                lr = law.get("live_result")
                if lr:
                    lines.append(f"          live estimate ({lr['samples']} samples): "
                                 f"{[round(x, 6) for x in lr['theta']]}")  # fmt: skip
        for problem in loop.get("switch_problems") or []:
            lines.append(f"WARNING: {problem}")
    elif d.get("loop_error"):
        lines.append(f"loop data: none ({d['loop_error']})")
    return "\n".join(lines)


def cmd_info(args: argparse.Namespace) -> int:
    d = info_dict(args.file, progress=args.progress)
    print(json.dumps(d, indent=2) if args.json else format_info(d))
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from ..nodes.common import run_node
    from ..nodes.player import PlayerNode
    from .reader import check_mcap

    check_mcap(args.file)
    if args.rate < 0:
        raise BagError(f"--rate must be >= 0 (0 = as fast as possible), got {args.rate}")
    ros = ["--ros-args", "-p", f"path:={args.file}", "-p", f"rate:={float(args.rate)!r}",
           "-p", f"loop:={'true' if args.loop else 'false'}",
           "-p", f"wait_for_subscribers:={args.wait_for}"]  # fmt: skip
    if args.remap:
        ros += ["-p", "remap:=[" + ",".join(f"'{r}'" for r in args.remap) + "]"]
    if args.topics:
        ros += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    return run_node(PlayerNode, ros)


def register(sub: Any, handlers: dict[str, Any]) -> None:
    p = sub.add_parser("info", help="summarise a recording (topics, counts, scenario, controller)")
    p.add_argument("file", help="MCAP recording")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--progress", action="store_true", help="always show the progress bar")
    handlers["info"] = cmd_info
    p = sub.add_parser("replay", help="republish a recording to its topics")
    p.add_argument("file", help="MCAP recording")
    p.add_argument(
        "--rate",
        type=float,
        default=1.0,
        help="time scale: 2 = twice as fast, 0 = as fast as possible",
    )
    p.add_argument("--loop", action="store_true", help="repeat (stamps keep increasing)")
    p.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                   help="rename a topic (repeatable)")  # fmt: skip
    p.add_argument("--topics", nargs="+", default=None,
                   help="topics to replay (default: /clid/y /clid/u /clid/excitation and the "
                        "controller description)")  # fmt: skip
    p.add_argument(
        "--wait-for",
        type=int,
        default=1,
        help="subscribers of /clid/u to wait for before the first message (default 1; 0 = none)",
    )
    handlers["replay"] = cmd_replay
