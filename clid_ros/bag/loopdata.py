"""The loop of a clid_ros recording, read as a stream of message batches.

:class:`LoopRecording` reads the controller's description first (the predictor needs it before
the first sample), then walks the file once and yields the ``/clid/y`` and ``/clid/u`` messages
in file order as :class:`~clid_ros.core.alignment.MessageBatch` chunks: ``clid identify`` feeds
them to the same :class:`~clid_ros.core.online.OnlineIdentifier` the live estimator node runs,
so the estimate of a recording is the live one by construction, and memory does not grow with
the file. :func:`load_recording` pairs the whole recording into :class:`LoopData` arrays (for the
reports, sweeps and tests) with the same aligner.

**Controller switches.** The recorder keeps every description the controller publishes; each
carries its ``switch_index`` and ``switch_stamp`` (:mod:`clid_ros.core.switches`).
:func:`read_laws` lists the laws of a recording; ``LoopRecording(path, segment=K)`` takes law
``K``'s description as its head and feeds only the messages stamped in law ``K``'s window
(``switch_stamp(K) <= t < switch_stamp(K + 1)``), the window the live estimator fed its
identification of law ``K`` (``samples=N`` finishes after ``N`` samples, as its ``samples``
parameter): the offline estimate of a law is its live one. A recording with one description is
read as before (no extra pass: the summary's statistics say so).
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..core.alignment import CHANNELS, AlignedBlock, MessageBatch, SampleAligner
from ..core.description import parse_description
from ..core.errors import DataError
from ..core.poly import RST
from ..core.switches import Law, StampWindow, law_windows, order_laws, switch_fields
from ..wire import (
    JOINT_STATE,
    STRING,
    TOPIC_CONTROLLER,
    TOPIC_RESULT,
    TOPIC_U,
    TOPIC_Y,
    JointStateDecoder,
    WireError,
    absolute,
    decode_string,
)
from .errors import BagError
from .fastcdr import ChannelColumns, decode_chunk
from .integrity import read_summary
from .reader import ChunkMessages, RawMessage, ReadReport, check_mcap, iter_chunks, iter_raw

if TYPE_CHECKING:  # the loop simulation (and scipy) only where arrays are wanted
    from ..core.closedloop import LoopData

Y = absolute(TOPIC_Y)
U = absolute(TOPIC_U)
DESCRIPTION = absolute(TOPIC_CONTROLLER)
RESULT = absolute(TOPIC_RESULT)
#: the message kinds of the loop topics, in the aligner's order
KINDS = ("y", "u")
#: y stamps used to infer the sample time of a recording without a controller description
INFER_STAMPS = 10001
#: loop messages per batch
BATCH_MESSAGES = 65536
#: loop messages of consecutive chunks decoded in one call (amortises numpy's per-call cost)
DECODE_MESSAGES = 16384


def _check_type(topic: str, type_name: str, expected: str) -> None:
    if type_name != expected:
        raise BagError(f"topic {topic} has type {type_name}, expected {expected}")


def _check_topics(path: Path, report: ReadReport) -> None:
    missing = [t for t in (Y, U) if t not in report.topics]
    if missing and (report.damage or report.error):
        raise BagError(f"{path}: the recording is {report.describe()}; no "
                       f"{' and no '.join(missing)} topic could be read")  # fmt: skip
    if missing:
        raise BagError(f"{path}: the recording has no {' and no '.join(missing)} topic "
                       f"(topics: {', '.join(sorted(report.topics)) or 'none'})")  # fmt: skip


@dataclass
class RecordingHead:
    """What the predictor needs before the first sample: the controller description (the first
    one in the file) and the sample time (from it, or the median spacing of the first
    :data:`INFER_STAMPS` ``/clid/y`` stamps)."""

    description: dict[str, Any] | None
    sample_time: float

    @property
    def injection(self) -> str:
        return str((self.description or {}).get("injection", "setpoint"))

    def rst(self, path: Path) -> RST | None:
        """The recorded controller, if the description has one."""
        desc = self.description
        if desc is None or "rst" not in desc:
            return None
        try:
            return RST.of(desc["rst"]["R"], desc["rst"]["S"], desc["rst"]["T"])
        except (KeyError, TypeError, ValueError) as exc:
            raise BagError(f"{path}: controller description has no usable rst ({exc})") from exc


def read_head(path: Path) -> RecordingHead:
    """Read until the controller description (normally in the first chunk); without one, the
    whole file, keeping the first :data:`INFER_STAMPS` ``/clid/y`` stamps."""
    desc: dict[str, Any] | None = None
    stamps: list[int] = []
    decoder = JointStateDecoder()
    report = ReadReport(path=path, size=0)
    for topic, type_name, _, _, data in iter_raw(path, topics={Y, DESCRIPTION}, report=report):
        if topic == DESCRIPTION:
            _check_type(topic, type_name, STRING)
            try:
                parsed = parse_description(decode_string(data), require=())
            except (DataError, WireError) as exc:
                raise BagError(f"{path}: {exc}") from exc
            desc = parsed.raw
            break
        if type_name == JOINT_STATE and len(stamps) < INFER_STAMPS:
            try:
                stamps.append(decoder.decode(data)[0])
            except WireError:
                continue
    if desc is not None and desc.get("sample_time") is not None:
        ts = float(desc["sample_time"])  # checked by parse_description
    else:
        _check_topics(path, report)  # the whole file was read: say what is missing first
        if report.damage:
            raise BagError(f"{path}: the recording is {report.describe()}; its controller "
                           "description was not read (a damaged recording is not identified "
                           "without it)")  # fmt: skip
        y_stamps = np.unique(np.asarray(stamps, dtype=np.int64))
        if y_stamps.size < 2:
            raise BagError(f"{path}: cannot infer the sample time (no controller description)")
        ts = float(np.median(np.diff(y_stamps))) / 1e9
    if not (math.isfinite(ts) and ts > 0):
        raise BagError(f"{path}: the sample time must be > 0 s, got {ts}")
    return RecordingHead(description=desc, sample_time=ts)


def description_count(path: Path) -> int | None:
    """Messages on the description topic by the summary's statistics (None: the file has no
    readable summary, or no statistics)."""
    with open(path, "rb") as fh:
        summary, _ = read_summary(fh, path.stat().st_size)
    if summary is None or summary.statistics is None:
        return None
    ids = [cid for cid, ch in summary.channels.items() if ch.topic == DESCRIPTION]
    counts = summary.statistics.channel_message_counts
    return sum(int(counts.get(cid, 0)) for cid in ids)


def read_laws(path: Path) -> tuple[list[Law], list[str]]:
    """The controller laws of a recording (one pass over its description messages), sorted by
    ``switch_index``, and the problems met (a description whose switch fields are unusable is
    left out, and named; see :func:`~clid_ros.core.switches.order_laws`)."""
    found: list[Law] = []
    problems: list[str] = []
    for topic, type_name, _, _, data in iter_raw(path, topics={DESCRIPTION}):
        _check_type(topic, type_name, STRING)
        try:
            raw = parse_description(decode_string(data), require=()).raw
            index, stamp = switch_fields(raw)
        except (DataError, WireError) as exc:
            problems.append(f"{path}: {exc}: left out")
            continue
        found.append(Law(index, stamp, raw))
    laws, more = order_laws(found, str(path))
    return laws, problems + more


def recording_laws(path: Path, head: RecordingHead) -> tuple[list[Law], list[str]]:
    """:func:`read_laws`, without the pass when the summary counts at most one description
    (the head's, as law 0)."""
    count = description_count(path)
    if count is not None and count <= 1:
        if head.description is None:
            return [], []
        try:
            index, stamp = switch_fields(head.description)
        except DataError as exc:
            return [], [f"{path}: {exc}: left out"]
        return [Law(index, stamp, head.description)], []
    return read_laws(path)


class _BatchBuilder:
    """Loop messages → :class:`MessageBatch`, each message's channels over
    :data:`~clid_ros.core.alignment.CHANNELS` (the value of a repeated name is its last one; a
    name without a value is missing, as ``dict(zip(names, values))`` has it). Per message only
    appends (kind, stamp, layout, offset, values); the channels are gathered with numpy, one
    layout at a time, when the batch is taken."""

    def __init__(self) -> None:
        #: (names, number of values) -> layout id; per layout the CHANNELS index of each value
        self._ids: dict[tuple[tuple[str, ...], int], int] = {}
        self._columns: list[list[tuple[int, int]]] = []
        self.clear()

    def clear(self) -> None:
        self.kinds = bytearray()
        self.stamps = array("q")
        self.layouts = array("H")
        self.offsets = array("q")
        self.flat = array("d")

    def __len__(self) -> int:
        return len(self.kinds)

    def add(self, kind: int, stamp: int, names: tuple[str, ...], values: tuple[float, ...]) -> None:
        key = (names, len(values))
        lid = self._ids.get(key)
        if lid is None:
            if len(self._ids) >= 4096:
                raise BagError("more than 4096 different channel layouts on the loop topics")
            pos = dict(zip(names, range(len(values)), strict=False))
            lid = self._ids[key] = len(self._columns)
            self._columns.append([(CHANNELS.index(c), pos[c]) for c in CHANNELS if c in pos])
        self.kinds.append(kind)
        self.stamps.append(stamp)
        self.layouts.append(lid)
        self.offsets.append(len(self.flat))
        self.flat.extend(values)

    def take(self) -> MessageBatch:
        n = len(self.kinds)
        values = np.full((n, len(CHANNELS)), math.nan)
        flat = np.frombuffer(self.flat, dtype=np.float64)
        off = np.frombuffer(self.offsets, dtype=np.int64)
        lay = np.frombuffer(self.layouts, dtype=np.uint16)
        for lid in np.unique(lay).tolist():
            idx = np.flatnonzero(lay == lid) if len(self._columns) > 1 else np.arange(n)
            for col, p in self._columns[lid]:
                values[idx, col] = flat[off[idx] + p]
        batch = MessageBatch(
            kinds=np.frombuffer(bytes(self.kinds), dtype=np.uint8),
            stamps=np.frombuffer(self.stamps, dtype=np.int64).copy(),
            values=values,
        )
        self.clear()
        return batch


@dataclass
class LoopRecording:
    """A clid_ros recording: its head (:class:`RecordingHead`), then its loop messages by
    :meth:`batches`, one pass over the file; :attr:`report` says how the reading went. It is a
    :class:`~clid_ros.core.identification.LoopSource`: :meth:`feed` walks the file once into an
    online identifier (memory independent of the file's length)."""

    path: Path
    progress: Callable[[int, int], None] | None = None
    batch_messages: int = BATCH_MESSAGES
    #: the controller law whose samples are read (its ``switch_index``; None: every sample, with
    #: the first description as the head)
    segment: int | None = None
    #: with ``segment``: the identification finishes after this many samples (0 = all)
    samples: int = 0
    head: RecordingHead = field(init=False)
    report: ReadReport = field(init=False)
    live_result: dict[str, Any] | None = field(init=False, default=None)
    #: the last live result of each law (by its ``switch_index``; 0 for a result without one)
    live_results: dict[int, dict[str, Any]] = field(init=False, default_factory=dict)
    #: the law read (``segment``), its window, and every law of the recording
    law: Law | None = field(init=False, default=None)
    window: StampWindow = field(init=False, default_factory=StampWindow)
    laws: list[Law] = field(init=False, default_factory=list)
    law_problems: list[str] = field(init=False, default_factory=list)
    #: the alignment counters of the last :meth:`feed`
    alignment: dict[str, int] = field(init=False, default_factory=dict)
    kinds = KINDS

    def __post_init__(self) -> None:
        self.path = check_mcap(self.path)
        self.head = read_head(self.path)
        self.report = ReadReport(path=self.path, size=0)
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or self.samples < 0:
            raise BagError(f"samples must be an integer >= 0, got {self.samples!r}")
        if self.segment is not None:
            self._select_law(self.segment)

    def _select_law(self, k: int) -> None:
        """Law ``k``'s description as the head, its window for the messages."""
        if isinstance(k, bool) or not isinstance(k, int) or k < 0:
            raise BagError(f"segment must be a switch_index >= 0, got {k!r}")
        self.laws, self.law_problems = recording_laws(self.path, self.head)
        if not self.laws and k == 0:  # no usable description: the whole file, as before
            return
        found = [i for i, law in enumerate(self.laws) if law.index == k]
        if not found:
            have = ", ".join(str(law.index) for law in self.laws) or "none"
            raise BagError(f"{self.path}: no controller law with switch_index {k} in the "
                           f"recording (laws: {have})")  # fmt: skip
        i = found[0]
        self.law = self.laws[i]
        self.window = law_windows(self.laws)[i]
        desc = self.law.description
        ts = self.head.sample_time
        if desc.get("sample_time") is not None:
            ts = float(desc["sample_time"])  # checked by parse_description
        self.head = RecordingHead(description=desc, sample_time=ts)

    @property
    def switched(self) -> bool:
        """The controller switched laws during the recording (or a law other than the first
        was asked for): the metadata name the law read."""
        return len(self.laws) > 1 or (self.law is not None and self.law.index != 0)

    @property
    def sample_time(self) -> float:
        return self.head.sample_time

    @property
    def injection(self) -> str:
        return self.head.injection

    @property
    def rst(self) -> RST | None:
        return self.head.rst(self.path)

    recorded_rst = rst

    @property
    def has_actuator_excitation(self) -> bool:
        return self.injection == "actuator"

    @property
    def head_meta(self) -> dict[str, Any]:
        """What is known before the pass: scenario and model of the description."""
        desc = self.head.description or {}
        return {"scenario": desc.get("scenario"), "model": desc.get("model") or None}

    def feed(self, ident: Any) -> None:
        """One pass: every batch into ``ident`` (an OnlineIdentifier, finishing after
        :attr:`samples` samples when given), then :meth:`check`."""
        if self.samples:
            ident.limit(self.samples)
        for batch in self.batches():
            ident.add_batch(batch)
        self.alignment = ident.alignment()
        self.check(ident.aligner.counters.samples)

    def load(self) -> tuple[LoopData, dict[str, Any]]:
        """The whole loop as arrays (reports, sweeps) and the metadata: one pass, paired by the
        estimator's aligner."""
        aligner = self.aligner()
        blocks = [aligner.add_batch(b) for b in self.batches()]
        self.check(aligner.counters.samples)
        data = loop_data(blocks, self.sample_time, self.injection == "actuator")
        return data, self.meta(aligner.counters.as_dict())

    def aligner(self) -> SampleAligner:
        return SampleAligner(KINDS, round(self.sample_time * 1e9))

    def batches(self) -> Iterator[MessageBatch]:
        """The loop messages in file order (kind 0: ``/clid/y``, 1: ``/clid/u``) stamped in
        :attr:`window` (every message without ``segment``), in batches of at most
        :attr:`batch_messages`."""
        window = self.window
        for batch in self._all_batches():
            if not window.unbounded:
                batch = window.select(batch)[0]
                if not len(batch):
                    continue
            yield batch

    def _all_batches(self) -> Iterator[MessageBatch]:
        """The loop messages in file order, in batches of :attr:`batch_messages`; the
        JointState messages of consecutive chunks decoded at once
        (:func:`~clid_ros.bag.fastcdr.decode_chunk`, at least :data:`DECODE_MESSAGES` a call)."""
        self.report = ReadReport(path=self.path, size=0)
        self.live_result = None
        self.live_results = {}
        decoder = JointStateDecoder()
        columns = ChannelColumns()
        pending: list[tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.float64]]] = []
        size = 0
        #: loop messages of chunks not decoded yet: (chunk bytes, starts, ends, kinds)
        chunks: list[tuple[bytes, NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]]] = []
        held = 0

        def decode() -> tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.float64]]:
            nonlocal held
            base = np.cumsum([0] + [len(c[0]) for c in chunks[:-1]])
            data = b"".join(c[0] for c in chunks) if len(chunks) > 1 else chunks[0][0]
            start = np.concatenate([c[1] + o for c, o in zip(chunks, base.tolist(), strict=True)])
            end = np.concatenate([c[2] + o for c, o in zip(chunks, base.tolist(), strict=True)])
            kinds = np.concatenate([c[3] for c in chunks])
            chunks.clear()
            held = 0
            stamps, values = decode_chunk(data, start, end, decoder, columns)
            return kinds, stamps, values

        def flushed(final: bool) -> Iterator[MessageBatch]:
            nonlocal pending, size
            while size >= self.batch_messages or (final and size):
                kinds, stamps, values = (np.concatenate(x) for x in zip(*pending, strict=True))
                n = min(self.batch_messages, size)
                yield MessageBatch(kinds=kinds[:n], stamps=stamps[:n], values=values[:n])
                pending = [(kinds[n:], stamps[n:], values[n:])] if kinds.size > n else []
                size -= n

        for item in iter_chunks(self.path, topics={Y, U, RESULT}, progress=self.progress,
                                report=self.report):  # fmt: skip
            part = None
            if isinstance(item, ChunkMessages):
                loop = self._loop_rows(item)
                if loop is not None:
                    chunks.append(loop)
                    held += loop[1].size
                if held >= DECODE_MESSAGES:
                    part = decode()
            else:
                if chunks:  # keep the file order
                    pending.append(decode())
                    size += pending[-1][0].size
                part = self._loop_part_raw(item, decoder, columns)
            if part is not None:
                pending.append(part)
                size += part[0].size
                yield from flushed(False)
        if chunks:
            pending.append(decode())
            size += pending[-1][0].size
        yield from flushed(True)

    def _result(self, data: bytes) -> None:
        try:
            live = json.loads(decode_string(data))
        except (ValueError, WireError):
            live = None
        self.live_result = live if isinstance(live, dict) else None
        if self.live_result is not None:
            index = self.live_result.get("switch_index")
            self.live_results[index if isinstance(index, int) else 0] = self.live_result

    def _loop_rows(
        self, cm: ChunkMessages
    ) -> tuple[bytes, NDArray[np.int64], NDArray[np.int64], NDArray[np.uint8]] | None:
        """(chunk bytes, starts, ends, kinds) of a chunk's loop messages; its result messages
        read."""
        kind = np.full(len(cm), 255, dtype=np.uint8)
        for cid, (topic, type_name) in cm.topics.items():
            if topic == RESULT:
                for i in np.flatnonzero(cm.channel == cid).tolist():
                    self._result(cm.data[cm.start[i] : cm.end[i]])
                continue
            if type_name != JOINT_STATE:
                _check_type(topic, type_name, JOINT_STATE)
            kind[cm.channel == cid] = 0 if topic == Y else 1
        rows = np.flatnonzero(kind != 255)
        if rows.size == 0:
            return None
        if rows.size == kind.size:
            return cm.data, cm.start, cm.end, kind
        return cm.data, cm.start[rows], cm.end[rows], kind[rows]

    def _loop_part_raw(
        self, m: RawMessage, decoder: JointStateDecoder, columns: ChannelColumns
    ) -> tuple[NDArray[np.uint8], NDArray[np.int64], NDArray[np.float64]] | None:
        """The same for a message outside chunks."""
        topic, type_name, _, _, data = m
        if topic == RESULT:
            self._result(data)
            return None
        if type_name != JOINT_STATE:
            _check_type(topic, type_name, JOINT_STATE)
        stamps, values = decode_chunk(data, np.zeros(1, dtype=np.int64),
                                      np.full(1, len(data), dtype=np.int64), decoder,
                                      columns)  # fmt: skip
        return np.full(1, 0 if topic == Y else 1, dtype=np.uint8), stamps, values

    def check(self, samples: int) -> None:
        """After the pass: the one-line errors of a recording without a usable loop."""
        p, topics = self.path, self.report.topics
        _check_topics(p, self.report)
        if not any(topics[t][1] for t in (Y, U)):
            raise BagError(f"{p}: no loop samples could be read ({self.report.describe()})")
        if samples == 0:
            raise BagError(f"{p}: no /clid/y sample has its /clid/u answer in the recording")

    def meta(self, alignment: dict[str, int] | None = None) -> dict[str, Any]:
        """The recording's metadata (printed by ``clid identify --json`` as ``recording``), with
        the alignment counters given or those of the last :meth:`feed`."""
        if alignment is None:
            alignment = self.alignment
        desc = self.head.description
        rep = self.report
        meta: dict[str, Any] = {
            "scenario": (desc or {}).get("scenario"),
            "injection": self.injection,
            "sample_time": self.sample_time,
            "controller_description": desc,
            "recording_complete": rep.complete,
            "read_report": rep.describe(),
            "damage": list(rep.damage) or None,
            "alignment": alignment,
            "topics": {k: {"type": v[0], "messages": v[1]} for k, v in rep.topics.items()},
        }
        if desc and desc.get("model"):
            meta["model"] = desc["model"]
        live = self.live_result
        if self.switched and self.law is not None:
            meta["switch_index"] = self.law.index
            meta["switch_stamp"] = self.law.stamp
            meta["window"] = self.window.as_dict()
            live = self.live_results.get(self.law.index)
        if live is not None:
            meta["live_result"] = _live_summary(live)
        return meta


def loop_data(blocks: list[AlignedBlock], sample_time: float, actuator: bool) -> LoopData:
    """Aligned samples as :class:`LoopData` rows ``t, r, u, y[, ru][, u_applied, held]`` (the
    last two where the plant said what it applied): a gap of g instants becomes g rows of NaN at
    the instants of the grid."""
    from ..core.closedloop import LoopData

    block = AlignedBlock.concat(blocks)
    pos, cols = block.expanded()
    miss = block.missing
    n = len(block)
    total = cols.shape[0]
    t = np.full(total, math.nan)
    stamps = block.stamps / 1e9
    t[pos] = stamps
    if total > n:
        gap = np.ones(total, dtype=bool)
        gap[pos] = False
        owner = np.repeat(np.arange(n), miss)  # the sample each inserted row precedes
        within = np.arange(total - n) - np.repeat(np.cumsum(miss) - miss, miss)
        t[gap] = stamps[owner] - (np.repeat(miss, miss) - within) * sample_time
    y, u, r, x, ua, held = (cols[:, CHANNELS.index(c)].copy() for c in CHANNELS)
    said = bool(np.isfinite(ua).any())
    return LoopData(t=t, r=r, u=u, y=y, ru=x if actuator else None,
                    u_applied=ua if said else None, held=held if said else None)  # fmt: skip


def load_recording(
    path: str | Path, progress: Callable[[int, int], None] | None = None
) -> tuple[LoopData, RST | None, dict[str, Any]]:
    """``(LoopData, recorded RST or None, metadata)`` of a clid_ros recording, paired by the
    estimator's aligner.

    Raises :class:`BagError` (one line) for a missing or non-MCAP file, a recording without the
    loop topics, or an unknown schema; a truncated file gives what its complete chunks hold, and
    ``metadata["recording_complete"]`` / ``metadata["read_report"]`` say so.
    """
    rec = LoopRecording(Path(path), progress=progress)
    data, meta = rec.load()
    return data, rec.rst, meta


def scan_recording(
    path: str | Path, progress: Callable[[int, int], None] | None = None
) -> tuple[int, dict[str, Any]]:
    """``(rows, metadata)`` of a recording's loop without keeping it: ``rows`` is what
    :func:`load_recording` would give (paired samples plus gap rows); ``metadata["late_answers"]``
    counts the samples at which the plant held its input (its ``held`` flags, as the estimator
    counts them); ``metadata["laws"]`` lists the controller laws (:func:`read_laws`) with the
    ``y`` and ``u`` messages and the paired samples stamped in each one's window."""
    from ..core.alignment import HELD
    from ..core.late import LateAnswers

    rec = LoopRecording(Path(path), progress=progress)
    laws, problems = recording_laws(rec.path, rec.head)
    bounds = np.asarray([law.stamp for law in laws[1:]], dtype=np.int64)
    n_laws = max(len(laws), 1)
    y_msgs = np.zeros(n_laws, dtype=np.int64)
    u_msgs = np.zeros(n_laws, dtype=np.int64)
    paired = np.zeros(n_laws, dtype=np.int64)

    def of_law(stamps: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.searchsorted(bounds, stamps, side="right")

    aligner = rec.aligner()
    late = LateAnswers()
    for batch in rec.batches():
        block = aligner.add_batch(batch)
        late.add(block.values[:, HELD])
        ids = of_law(batch.stamps)
        y_msgs += np.bincount(ids[batch.kinds == 0], minlength=n_laws)
        u_msgs += np.bincount(ids[batch.kinds == 1], minlength=n_laws)
        paired += np.bincount(of_law(block.stamps), minlength=n_laws)
    cnt = aligner.counters
    rec.check(cnt.samples)
    meta = rec.meta(cnt.as_dict())
    meta["late_answers"] = late.as_dict()
    meta["laws"] = [
        {"switch_index": law.index, "switch_stamp": law.stamp, "type": law.type,
         "rst": law.description.get("rst"), "y_messages": int(y_msgs[i]),
         "u_messages": int(u_msgs[i]), "samples": int(paired[i]),
         "live_result": _live_summary(rec.live_results.get(law.index))}
        for i, law in enumerate(laws)
    ]  # fmt: skip
    meta["law_problems"] = problems or None
    return cnt.samples + cnt.gap_samples, meta


def _live_summary(live: dict[str, Any] | None) -> dict[str, Any] | None:
    if live is None:
        return None
    return {"algorithm": live.get("algorithm"), "theta": live.get("theta"),
            "samples": live.get("samples")}  # fmt: skip
