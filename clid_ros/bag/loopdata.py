"""Loop data from a recording, paired exactly as the live estimator pairs it.

``/clid/y`` and ``/clid/u`` messages are fed, in file order, to the same
:class:`clid_ros.core.alignment.SampleAligner` the estimator node uses, and gaps become rows of
missing samples, so identifying a recording reproduces the live estimate bit for bit.
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..core.alignment import AlignerCounters, SampleAligner
from ..core.closedloop import LoopData
from ..core.poly import RST
from . import cdr
from .errors import BagError
from .reader import ReadReport, iter_raw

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
    path: str | Path,
    progress: Callable[[int, int], None] | None = None,
    *,
    fast_pairing: bool = True,
) -> tuple[LoopData, RST | None, dict[str, Any]]:
    """``(LoopData, recorded RST or None, metadata)`` of a clid_ros recording.

    Raises :class:`BagError` (one line) for a missing or non-MCAP file, a recording without the
    loop topics, or an unknown schema; a truncated file gives what its complete chunks hold, and
    ``metadata["recording_complete"]`` / ``metadata["read_report"]`` say so.

    ``fast_pairing``: a recording whose ``y`` and ``u`` stamps are the same increasing sequence
    (the normal case) is paired with numpy (:func:`_pair_regular`); anything else — and
    everything when this is False — goes message by message through the estimator node's
    :class:`SampleAligner`. Both give the same rows and counters (tested).
    """
    report = ReadReport(path=Path(path), size=0)
    desc: dict[str, Any] | None = None
    live: dict[str, Any] | None = None
    decoder = cdr.JointStatePositions()
    msgs = LoopMessages()
    for topic, type_name, _, _, raw in iter_raw(path, topics={Y, U, DESCRIPTION, RESULT},
                                                  progress=progress, report=report):  # fmt: skip
        if topic in (Y, U):
            if type_name != JOINT_STATE:
                _check_type(topic, type_name, JOINT_STATE)
            msgs.add(0 if topic == Y else 1, *decoder.decode(raw))
        elif topic == DESCRIPTION:
            _check_type(topic, type_name, STRING)
            try:
                desc = json.loads(cdr.string_msg(raw))
            except ValueError as exc:
                raise BagError(f"{path}: unreadable controller description ({exc})") from exc
        elif topic == RESULT:
            try:
                live = json.loads(cdr.string_msg(raw))
            except ValueError:
                live = None
    missing = [t for t in (Y, U) if t not in report.topics]
    if missing:
        raise BagError(f"{path}: the recording has no {' and no '.join(missing)} topic "
                       f"(topics: {', '.join(sorted(report.topics)) or 'none'})")  # fmt: skip
    if not msgs.stamps:
        raise BagError(f"{path}: no loop samples could be read ({report.describe()})")
    if desc is not None and "sample_time" in desc:
        ts = float(desc["sample_time"])
    else:
        kinds = np.frombuffer(msgs.kinds, dtype=np.uint8)
        y_stamps = np.unique(np.asarray(msgs.stamps, dtype=np.int64)[kinds == 0])
        if y_stamps.size < 2:
            raise BagError(f"{path}: cannot infer the sample time (no controller description)")
        ts = float(np.median(np.diff(y_stamps))) / 1e9
    ts_ns = round(ts * 1e9)
    paired = _pair_regular(msgs, ts) if fast_pairing else None
    if paired is None:
        paired = _pair_aligned(msgs, ts)
    arr, counters = paired
    if arr.shape[0] == 0:
        raise BagError(f"{path}: no /clid/y sample has its /clid/u answer in the recording")
    injection = (desc or {}).get("injection", "setpoint")
    ru = arr[:, 4].copy() if injection == "actuator" else None
    data = LoopData(t=arr[:, 0].copy(), y=arr[:, 1].copy(), r=arr[:, 2].copy(),
                    u=arr[:, 3].copy(), ru=ru)  # fmt: skip
    assert ts_ns > 0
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
        "alignment": counters,
        "topics": {k: {"type": v[0], "messages": v[1]} for k, v in report.topics.items()},
    }
    if desc and desc.get("model"):
        meta["model"] = desc["model"]
    if live is not None:
        meta["live_result"] = {"algorithm": live.get("algorithm"), "theta": live.get("theta"),
                               "samples": live.get("samples")}  # fmt: skip
    return data, rst, meta


#: the loop data columns after the time: y, r, u, x
COLUMNS = ("y", "r", "u", "x")


class LoopMessages:
    """The ``/clid/y`` and ``/clid/u`` messages of a recording in file order, compactly
    (≈100 bytes per sample instead of ≈2 KB as Python tuples): kind (0 = y, 1 = u), stamp, the
    index of its channel names, and its values in one flat array."""

    def __init__(self) -> None:
        self.kinds = bytearray()
        self.stamps = array("q")
        self.layout = array("H")
        self.offsets = array("q")
        self.flat = array("d")
        self.layouts: list[tuple[str, ...]] = []
        self._index: dict[tuple[str, ...], int] = {}

    def add(self, kind: int, stamp: int, names: tuple[str, ...], values: tuple[float, ...]) -> None:
        idx = self._index.get(names)
        if idx is None:
            if len(self.layouts) >= 65535:
                raise BagError("more than 65535 different channel layouts on the loop topics")
            idx = self._index[names] = len(self.layouts)
            self.layouts.append(names)
        self.kinds.append(kind)
        self.stamps.append(stamp)
        self.layout.append(idx)
        self.offsets.append(len(self.flat))
        self.flat.extend(values)

    def __len__(self) -> int:
        return len(self.kinds)

    def values(self, i: int) -> dict[str, float]:
        """Message ``i`` as ``{name: value}`` (a repeated name keeps its last value)."""
        names = self.layouts[self.layout[i]]
        end = self.offsets[i + 1] if i + 1 < len(self.offsets) else len(self.flat)
        return dict(zip(names, self.flat[self.offsets[i] : end], strict=False))


def _pair_aligned(msgs: LoopMessages, ts: float) -> tuple[np.ndarray, dict[str, int]]:
    """Rows ``[t, y, r, u, x]`` by the estimator node's own pairing, message by message: a gap
    of g sample periods becomes g rows of NaN (the time base stays right)."""
    aligner = SampleAligner(("y", "u"), round(ts * 1e9))
    rows: list[tuple[float, float, float, float, float]] = []
    for i, (k, stamp) in enumerate(zip(msgs.kinds, msgs.stamps, strict=True)):
        for s in aligner.add("u" if k else "y", stamp, msgs.values(i)):
            for g in range(s.missing_before, 0, -1):
                rows.append((s.stamp_ns / 1e9 - g * ts, math.nan, math.nan, math.nan, math.nan))
            v = s.values
            rows.append((s.stamp_ns / 1e9, v.get("y", math.nan), v.get("r", math.nan),
                         v.get("u", math.nan), v.get("x", math.nan)))  # fmt: skip
    arr = np.asarray(rows, dtype=float).reshape(-1, 5)
    return arr, aligner.counters.as_dict()


def _pair_regular(
    msgs: LoopMessages, ts: float, max_pending: int = 10000
) -> tuple[np.ndarray, dict[str, int]] | None:
    """The same rows and counters as :func:`_pair_aligned`, with numpy, for the regular case;
    None when the recording is not regular.

    Regular: each topic keeps one channel layout; the ``y`` stamps and the ``u`` stamps are
    strictly increasing and equal up to the shorter sequence; at no point of the file is one
    topic more than ``max_pending`` messages ahead of the other. Then, as the aligner works,
    sample k completes when the later of ``y(k)``, ``u(k)`` arrives, after sample k−1: nothing
    is a duplicate, out of order, lost or overflowed; the surplus tail of the longer topic stays
    pending (never emitted); and the gaps are ``round(Δs / T) − 1`` between paired stamps.
    """
    k = np.frombuffer(msgs.kinds, dtype=np.uint8)
    st = np.frombuffer(msgs.stamps, dtype=np.int64)
    yi, ui = np.flatnonzero(k == 0), np.flatnonzero(k == 1)
    if yi.size == 0 or ui.size == 0:
        return None
    lay = np.frombuffer(msgs.layout, dtype=np.uint16)
    ylay, ulay = np.unique(lay[yi]), np.unique(lay[ui])
    if ylay.size != 1 or ulay.size != 1:
        return None
    yn, un = msgs.layouts[int(ylay[0])], msgs.layouts[int(ulay[0])]
    off = np.frombuffer(msgs.offsets, dtype=np.int64)
    counts = np.diff(off, append=len(msgs.flat))
    if np.any(counts[yi] != len(yn)) or np.any(counts[ui] != len(un)):
        return None  # values and names of different lengths: the aligner's zip decides
    if len(set(yn)) != len(yn) or len(set(un)) != len(un):
        return None  # a repeated channel name: the aligner's dict keeps the last one
    ys, us = st[yi], st[ui]
    if np.any(np.diff(ys) <= 0) or np.any(np.diff(us) <= 0):
        return None
    n = min(ys.size, us.size)
    if not np.array_equal(ys[:n], us[:n]):
        return None
    ahead = np.cumsum(np.where(k == 0, 1, -1))  # y messages seen minus u messages seen
    if np.abs(ahead).max() > max_pending:
        return None
    period = round(ts * 1e9)
    s = ys[:n]
    gaps = np.zeros(n, dtype=np.int64)
    if n > 1:
        steps = np.rint(np.diff(s) / period).astype(np.int64)
        gaps[1:] = np.maximum(0, steps - 1)
    total = n + int(gaps.sum())
    arr = np.full((total, 5), math.nan)
    real = np.arange(n) + np.cumsum(gaps)
    t = s / 1e9
    arr[real, 0] = t
    # u's channels overwrite y's (the aligner merges the y message, then the u message)
    flat = np.frombuffer(msgs.flat, dtype=np.float64)
    yv = flat[off[yi[:n], None] + np.arange(len(yn))]
    uv = flat[off[ui[:n], None] + np.arange(len(un))]
    for col, name in enumerate(COLUMNS, start=1):
        if name in un:
            arr[real, col] = uv[:, un.index(name)]
        elif name in yn:
            arr[real, col] = yv[:, yn.index(name)]
    if total > n:
        inserted = np.ones(total, dtype=bool)
        inserted[real] = False
        owner = np.repeat(np.arange(n), gaps)  # the sample each inserted row precedes
        first = np.cumsum(gaps) - gaps
        within = np.arange(total - n) - np.repeat(first, gaps)
        j = np.repeat(gaps, gaps) - within  # g, g-1, …, 1 before each sample
        arr[inserted, 0] = t[owner] - j * ts
    counters = AlignerCounters(samples=n, gap_samples=int(gaps.sum())).as_dict()
    return arr, counters
