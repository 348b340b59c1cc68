"""Loop data from a recording, paired exactly as the live estimator pairs it.

``/clid/y`` and ``/clid/u`` messages are fed, in file order, to the same
:class:`clid_ros.core.alignment.SampleAligner` the estimator node uses, and gaps become rows of
missing samples, so identifying a recording reproduces the live estimate bit for bit.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.alignment import SampleAligner
from ..core.closedloop import LoopData
from ..core.poly import RST
from . import cdr
from .errors import BagError
from .reader import ReadReport, read_bag

Y = "/clid/y"
U = "/clid/u"
DESCRIPTION = "/clid/controller/description"
RESULT = "/clid/estimator/result"
JOINT_STATE = "sensor_msgs/msg/JointState"
STRING = "std_msgs/msg/String"


def _check_type(topic: str, type_name: str, expected: str) -> None:
    if type_name != expected:
        raise BagError(f"topic {topic} has type {type_name}, expected {expected}")


def load_recording(
    path: str | Path, progress: Callable[[int, int], None] | None = None
) -> tuple[LoopData, RST | None, dict[str, Any]]:
    """``(LoopData, recorded RST or None, metadata)`` of a clid_ros recording.

    Raises :class:`BagError` (one line) for a missing or non-MCAP file, a recording without the
    loop topics, or an unknown schema; a truncated file gives what its complete chunks hold, and
    ``metadata["recording_complete"]`` / ``metadata["read_report"]`` say so.
    """
    report = ReadReport(path=Path(path), size=0)
    desc: dict[str, Any] | None = None
    live: dict[str, Any] | None = None
    events: list[tuple[str, int, dict[str, float]]] = []
    for m in read_bag(path, topics={Y, U, DESCRIPTION, RESULT}, progress=progress, report=report):
        if m.topic in (Y, U):
            _check_type(m.topic, m.type_name, JOINT_STATE)
            stamp, names, pos, _ = cdr.joint_state(m.data)
            events.append(("y" if m.topic == Y else "u", stamp,
                           dict(zip(names, pos.tolist(), strict=False))))  # fmt: skip
        elif m.topic == DESCRIPTION:
            _check_type(m.topic, m.type_name, STRING)
            try:
                desc = json.loads(cdr.string_msg(m.data))
            except ValueError as exc:
                raise BagError(f"{path}: unreadable controller description ({exc})") from exc
        elif m.topic == RESULT:
            try:
                live = json.loads(cdr.string_msg(m.data))
            except ValueError:
                live = None
    missing = [t for t in (Y, U) if t not in report.topics]
    if missing:
        raise BagError(f"{path}: the recording has no {' and no '.join(missing)} topic "
                       f"(topics: {', '.join(sorted(report.topics)) or 'none'})")  # fmt: skip
    if not events:
        raise BagError(f"{path}: no loop samples could be read ({report.describe()})")
    if desc is not None and "sample_time" in desc:
        ts = float(desc["sample_time"])
    else:
        stamps = np.unique([e[1] for e in events if e[0] == "y"])
        if stamps.size < 2:
            raise BagError(f"{path}: cannot infer the sample time (no controller description)")
        ts = float(np.median(np.diff(stamps))) / 1e9
    aligner = SampleAligner(("y", "u"), round(ts * 1e9))
    rows: list[tuple[float, float, float, float, float]] = []
    for kind, stamp, vals in events:
        for s in aligner.add(kind, stamp, vals):
            for g in range(s.missing_before, 0, -1):
                rows.append((s.stamp_ns / 1e9 - g * ts, math.nan, math.nan, math.nan, math.nan))
            v = s.values
            rows.append((s.stamp_ns / 1e9, v.get("y", math.nan), v.get("r", math.nan),
                         v.get("u", math.nan), v.get("x", math.nan)))  # fmt: skip
    if not rows:
        raise BagError(f"{path}: no /clid/y sample has its /clid/u answer in the recording")
    arr = np.asarray(rows, dtype=float)
    injection = (desc or {}).get("injection", "setpoint")
    ru = arr[:, 4].copy() if injection == "actuator" else None
    data = LoopData(t=arr[:, 0].copy(), y=arr[:, 1].copy(), r=arr[:, 2].copy(),
                    u=arr[:, 3].copy(), ru=ru)  # fmt: skip
    rst = None
    if desc is not None and "rst" in desc:
        try:
            rst = RST.of(desc["rst"]["R"], desc["rst"]["S"], desc["rst"]["T"])
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f"{path}: controller description has no usable rst ({exc})") from exc
    meta: dict[str, Any] = {
        "scenario": (desc or {}).get("scenario"),
        "injection": injection,
        "sample_time": ts,
        "controller_description": desc,
        "recording_complete": report.complete,
        "read_report": report.describe(),
        "alignment": aligner.counters.as_dict(),
        "topics": {k: {"type": v[0], "messages": v[1]} for k, v in report.topics.items()},
    }
    if desc and desc.get("model"):
        meta["model"] = desc["model"]
    if live is not None:
        meta["live_result"] = {"algorithm": live.get("algorithm"), "theta": live.get("theta"),
                               "samples": live.get("samples")}  # fmt: skip
    return data, rst, meta
