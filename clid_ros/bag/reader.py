"""Read MCAP recordings in one linear pass, recovering what a crash or a cut left behind.

The pass reads the file record by record from the start (no seeking, no reliance on the summary
section), so a file whose writer was killed, or that was cut at any byte, still yields every
message of every complete chunk; :class:`ReadReport` says whether the file was complete and, if
not, where reading stopped and how much was recovered.

The record framing (MCAP spec: ``opcode u8 | length u64 | body``) and the chunk and message
records are parsed here with ``struct`` over whole decompressed chunks; every other record
(header, schema, channel, metadata) is parsed by the ``mcap`` library's record classes. The
library's own ``StreamReader`` parses each message, and every entry of every message index,
field by field in Python: 38 µs per message in the profile of ``clid identify`` against ~1 µs
here (``benchmarks/identify_speed.py``). Chunk CRCs are checked (a damaged chunk ends the
pass like a cut: reported, never silently decoded).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Header, Metadata, Schema
from numpy.typing import NDArray

from .errors import BagError
from .integrity import ChunkSeen, check_chunks, read_summary

MAGIC = b"\x89MCAP0\r\n"
_KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


@dataclass(frozen=True)
class BagMessage:
    topic: str
    type_name: str
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ReadReport:
    path: Path
    size: int
    bytes_read: int = 0
    messages: int = 0
    data_complete: bool = False  # the data section ended properly (DataEnd seen)
    complete: bool = False  # data and summary read to the closing magic without error
    error: str | None = None  # why reading stopped early
    profile: str = ""
    topics: dict[str, list[Any]] = field(default_factory=dict)  # name -> [type, count]
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    #: what the cross-checks of :mod:`.integrity` found (empty: none)
    damage: list[str] = field(default_factory=list)
    chunks: int = 0  # chunks read

    def describe(self) -> str:
        if self.damage:
            where = (("; reading stopped: " if not self.data_complete else "; summary: ")
                     + self.error if self.error else "")  # fmt: skip
            return (f"damaged: {'; '.join(self.damage)}{where}; {self.messages} messages "
                    "read")  # fmt: skip
        if self.complete:
            return f"complete ({self.messages} messages)"
        if self.data_complete:
            return (f"INCOMPLETE: summary section damaged ({self.error}); all {self.messages} "
                    "messages of the data section recovered")  # fmt: skip
        return (f"INCOMPLETE: {self.error}; recovered {self.messages} messages from the complete "
                f"chunks (the first {self.bytes_read} of {self.size} bytes)")  # fmt: skip


def check_mcap(path: str | Path) -> Path:
    """Raise :class:`BagError` with a one-line reason unless ``path`` is an existing MCAP file."""
    p = Path(path)
    if not p.exists():
        raise BagError(f"{p}: no such file")
    if p.is_dir():
        raise BagError(f"{p}: is a directory (give the .mcap file)")
    try:
        with open(p, "rb") as fh:
            head = fh.read(len(MAGIC))
    except OSError as exc:
        raise BagError(f"{p}: cannot open ({exc.strerror})") from exc
    if head != MAGIC:
        raise BagError(f"{p}: not an MCAP file (bad magic bytes)")
    return p


class _TruncatedError(EOFError):
    """The file ends inside a record."""


_OPLEN = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_U64 = struct.Struct("<Q")

#: (topic, schema name, log_time, publish_time, serialised message)
RawMessage = tuple[str, str, int, int, bytes]

#: a message record's head after its opcode: length, channel id, sequence, log and publish time
_HEAD_DTYPE = np.dtype([("len", "<u8"), ("cid", "<u2"), ("seq", "<u4"), ("log", "<u8"),
                        ("pub", "<u8")])  # fmt: skip


@dataclass
class ChunkMessages:
    """The wanted messages of one chunk, in file order, as arrays over its decompressed bytes:
    message ``i`` is ``data[start[i]:end[i]]`` on channel ``channel[i]``."""

    data: bytes
    channel: NDArray[np.uint16]
    log_time: NDArray[np.uint64]
    publish_time: NDArray[np.uint64]
    start: NDArray[np.int64]
    end: NDArray[np.int64]
    #: channel id -> (topic, schema name)
    topics: dict[int, tuple[str, str]]

    def __len__(self) -> int:
        return int(self.start.size)

    def raw(self) -> Iterator[RawMessage]:
        ch, lt, pt = self.channel.tolist(), self.log_time.tolist(), self.publish_time.tolist()
        for k, (a, b) in enumerate(zip(self.start.tolist(), self.end.tolist(), strict=True)):
            topic, type_name = self.topics[ch[k]]
            yield (topic, type_name, lt[k], pt[k], self.data[a:b])


def _records(fh: Any, size_limit: int) -> Iterator[tuple[int, bytes]]:
    """``(opcode, body)`` of each top-level record, up to and including the footer."""
    if fh.read(len(MAGIC)) != MAGIC:
        raise BagError("not an MCAP file (bad magic bytes)")
    while True:
        head = fh.read(9)
        if len(head) < 9:
            raise _TruncatedError("the file ends between records")
        op, length = _OPLEN.unpack(head)
        if length > size_limit:
            raise ValueError(f"record length {length} exceeds the file size")
        body = fh.read(length)
        if len(body) < length:
            raise _TruncatedError("the file ends inside a record")
        yield op, body
        if op == Opcode.FOOTER:
            if fh.read(len(MAGIC)) != MAGIC:
                raise _TruncatedError("no closing magic after the footer")
            return


def _chunk_data(body: bytes) -> bytes:
    """The decompressed records of a chunk record, CRC-checked."""
    _, _, usize, crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
    pos = _CHUNK_HEAD.size
    compression = body[pos : pos + clen].decode(errors="replace")
    pos += clen
    (dlen,) = _U64.unpack_from(body, pos)
    pos += 8
    data = body[pos : pos + dlen]
    if len(data) < dlen:
        raise ValueError("chunk data shorter than its length")
    if compression == "zstd":
        import zstandard

        data = zstandard.decompress(data, usize)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(data)
    elif compression:
        raise ValueError(f"unsupported chunk compression {compression!r}")
    if len(data) != usize:
        raise ValueError(f"chunk decompresses to {len(data)} bytes, expected {usize}")
    if crc and zlib.crc32(data) != crc:
        raise ValueError("chunk CRC mismatch (damaged data)")
    return bytes(data)


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(BytesIO(body))


def iter_raw(
    path: str | Path,
    *,
    topics: set[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: ReadReport | None = None,
) -> Iterator[RawMessage]:
    """All messages in file order (optionally only ``topics``) as :data:`RawMessage` tuples,
    filling ``report`` as it goes (what :func:`read_bag` yields, without the objects); see
    :func:`iter_chunks`."""
    for item in iter_chunks(path, topics=topics, progress=progress, report=report):
        if isinstance(item, ChunkMessages):
            yield from item.raw()
        else:
            yield item


def iter_chunks(
    path: str | Path,
    *,
    topics: set[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: ReadReport | None = None,
) -> Iterator[ChunkMessages | RawMessage]:
    """All messages in file order (optionally only ``topics``), a chunk's at once as
    :class:`ChunkMessages` (a message outside chunks as a :data:`RawMessage`), filling
    ``report`` as it goes.

    Schemas must be ``ros2msg`` and messages ``cdr`` (the ``ros2`` profile); anything else
    raises :class:`BagError` naming the channel. The summary section, when the file has a
    readable one, is read first (its channels serve messages whose chunk of channel records was
    lost) and cross-checked against what the pass read (:mod:`.integrity`):
    ``report.damage`` lists what is missing, unindexed or out of order.
    """
    p = check_mcap(path)
    size = p.stat().st_size
    rep = report if report is not None else ReadReport(path=p, size=size)
    rep.size = size
    schemas: dict[int, Schema] = {}
    #: channel id -> (topic, schema name, wanted, the report's [type, count] entry)
    channels: dict[int, tuple[str, str, bool, list[Any]]] = {}
    counts: dict[int, int] = {}
    seen: list[ChunkSeen] = []
    #: byte offset -> why a record of the data section was skipped
    skipped: dict[int, str] = {}
    footer = False
    pos = len(MAGIC)
    n = 0

    def add_channel(ch: Channel) -> None:
        if ch.id in channels:
            return  # the summary section repeats channels
        sch = schemas.get(ch.schema_id)
        if sch is None:
            raise BagError(f"{p}: channel {ch.topic} refers to a missing schema")
        if ch.message_encoding != "cdr" or sch.encoding != "ros2msg":
            raise BagError(
                f"{p}: topic {ch.topic} has schema encoding {sch.encoding!r} / "
                f"message encoding {ch.message_encoding!r}; this reader knows "
                "ROS 2 recordings (ros2msg / cdr) only"
            )
        entry = rep.topics.setdefault(ch.topic, [sch.name, 0])
        channels[ch.id] = (ch.topic, sch.name, topics is None or ch.topic in topics, entry)
        counts.setdefault(ch.id, 0)

    def message(body: bytes) -> RawMessage | None:
        """A message record outside chunks."""
        cid, _, log_time, publish_time = _MSG_HEAD.unpack_from(body, 0)
        ch = channels.get(cid)
        if ch is None:
            raise BagError(_unknown_channel(p, cid, pos))
        rep.messages += 1
        ch[3][1] += 1
        counts[cid] += 1
        if not ch[2]:
            return None
        return (ch[0], ch[1], log_time, publish_time, body[_MSG_HEAD.size :])

    def chunk_messages(
        data: bytes, starts: list[int], chunk: ChunkSeen | None
    ) -> ChunkMessages | None:
        """The message records at ``starts`` of a chunk: counted, their numbering followed,
        the wanted ones returned (None if none)."""
        if not starts:
            return None
        s = np.asarray(starts, dtype=np.int64)
        arr = np.frombuffer(data, dtype=np.uint8)
        head = arr[s[:, None] + np.arange(1, 1 + _HEAD_DTYPE.itemsize)]
        rec = np.frombuffer(head.tobytes(), dtype=_HEAD_DTYPE)
        cid = rec["cid"]
        ids, n_of = np.unique(cid, return_counts=True)
        for c, k in zip(ids.tolist(), n_of.tolist(), strict=True):
            ch = channels.get(c)
            if ch is None:
                raise BagError(_unknown_channel(p, c, pos))
            ch[3][1] += k
            counts[c] += k
        rep.messages += int(s.size)
        if chunk is not None:
            _sequences(chunk, cid, rec["seq"].astype(np.int64), ids)
        wanted = [c for c in ids.tolist() if channels[c][2]]
        if not wanted:
            return None
        keep = slice(None) if len(wanted) == ids.size else np.isin(cid, wanted)
        return ChunkMessages(
            data=data, channel=cid[keep], log_time=rec["log"][keep],
            publish_time=rec["pub"][keep], start=(s + 9 + _MSG_HEAD.size)[keep],
            end=(s + 9 + rec["len"].astype(np.int64))[keep],
            topics={c: (channels[c][0], channels[c][1]) for c in wanted},
        )  # fmt: skip

    with open(p, "rb") as fh:
        summary, problem = read_summary(fh, size)
        if summary is not None:
            schemas.update(summary.schemas)
            for sch_ch in summary.channels.values():
                add_channel(sch_ch)
        fh.seek(0)
        try:
            for op, body in _records(fh, size):
                at = pos
                pos += 9 + len(body)
                if op == Opcode.CHUNK:
                    try:
                        data = _chunk_data(body)
                    except BagError:
                        raise
                    except Exception as exc:  # CRC, size, zstd / lz4 errors
                        skipped[at] = f"its data are damaged ({_reason(exc)})"
                        data = b""
                    if data:
                        start_t, end_t, usize, _, clen = _CHUNK_HEAD.unpack_from(body, 0)
                        csize = len(body) - _CHUNK_HEAD.size - clen - 8
                        chunk = ChunkSeen(at, start_t, end_t, usize, csize)
                        seen.append(chunk)
                        starts: list[int] = []
                        overrun: ValueError | None = None
                        try:
                            _walk_chunk(data, starts, schemas, add_channel)
                        except ValueError as exc:  # the messages before the bad record count
                            overrun = exc
                        cm = chunk_messages(data, starts, chunk)
                        if cm is not None:
                            yield cm
                        if overrun is not None:
                            raise overrun
                elif op == Opcode.MESSAGE:
                    m = message(body)
                    if m is not None:
                        yield m
                elif op == Opcode.SCHEMA:
                    sch = Schema.read(_stream(body))
                    schemas[sch.id] = sch
                elif op == Opcode.CHANNEL:
                    add_channel(Channel.read(_stream(body)))
                elif op == Opcode.HEADER:
                    rep.profile = Header.read(_stream(body)).profile
                elif op == Opcode.METADATA:
                    md = Metadata.read(_stream(body))
                    rep.metadata[md.name] = dict(md.metadata)
                elif op == Opcode.DATA_END:
                    rep.data_complete = True
                elif op == Opcode.FOOTER:
                    footer = True
                elif op not in _KNOWN_OPCODES and not rep.data_complete:
                    skipped[at] = f"a record of {len(body)} bytes with unknown opcode {op:#04x}"
                rep.bytes_read = pos
                n += 1
                if progress is not None and n % 64 == 0:
                    progress(pos, size)
        except BagError:
            raise
        except (McapError, EOFError, struct.error, ValueError, OSError, MemoryError,
                UnicodeDecodeError) as exc:  # fmt: skip
            rep.error = f"file ends or is damaged at byte {pos} ({type(exc).__name__})"
        except Exception as exc:  # decompression errors of a cut chunk (zstd, lz4)
            rep.error = f"file ends or is damaged at byte {pos} ({type(exc).__name__}: {exc})"
        if not rep.data_complete and rep.error is None:
            rep.error = "no data-end record (the writer did not finish)"
        topic_of = {cid: ch[0] for cid, ch in channels.items()}
        rep.damage = check_chunks(seen, summary, topic_of, counts, skipped,
                                  whole=rep.data_complete)  # fmt: skip
        if problem and rep.data_complete:
            rep.damage.append(problem)
        rep.chunks = len(seen)
        rep.complete = rep.data_complete and footer and rep.error is None and not rep.damage
        if progress is not None:
            progress(size, size)


def _unknown_channel(path: Path, cid: int, at: int) -> str:
    return (f"{path}: the recording is damaged: a message on channel {cid} (chunk ending at byte "
            f"{at}) that no channel record defines (the record that defines it is missing or "
            "damaged, and the file has no readable summary)")  # fmt: skip


def _reason(exc: Exception) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _walk_chunk(
    data: bytes,
    starts: list[int],
    schemas: dict[int, Schema],
    add_channel: Callable[[Channel], None],
    *,
    speculate: bool = True,
) -> None:
    """The records of a decompressed chunk: schemas and channels registered, the offsets of the
    message records appended to ``starts``.

    Record by record; after :data:`SPECULATE_AFTER` message records in a row whose lengths
    repeat with a period of at most 4 (a recording's loop topics take turns), the offsets of the
    rest of the chunk are predicted from that pattern and checked at once (opcode and length
    field at each predicted offset, numpy): the checked prefix is exactly what the record walk
    would find (each checked record ends where the next predicted one starts), and the walk goes
    on from the first offset that does not check. ``speculate=False``: the plain walk (the
    reference of ``test/test_fast_reading.py``)."""
    i, end = 0, len(data)
    unpack = _OPLEN.unpack_from
    append = starts.append
    run: list[int] = []  # lengths of the message records walked in a row
    arr: NDArray[np.uint8] | None = None
    while i < end:
        cop, length = unpack(data, i)
        j = i + 9 + length
        if j > end:
            raise ValueError("a record overruns its chunk")
        if cop == Opcode.MESSAGE:
            if length < _MSG_HEAD.size:
                raise ValueError("a message record shorter than its header")
            append(i)
            run.append(length)
            if speculate and len(run) >= SPECULATE_AFTER:
                if arr is None:
                    arr = np.frombuffer(data, dtype=np.uint8)
                j = _predicted(arr, j, run, starts)
                run = []
        else:
            run = []
            if cop == Opcode.SCHEMA:
                sch = Schema.read(_stream(data[i + 9 : j]))
                schemas[sch.id] = sch
            elif cop == Opcode.CHANNEL:
                add_channel(Channel.read(_stream(data[i + 9 : j])))
        i = j


#: message records walked one by one before their pattern is tried on the rest of the chunk
SPECULATE_AFTER = 8


def _predicted(arr: NDArray[np.uint8], i: int, run: list[int], starts: list[int]) -> int:
    """Message records from offset ``i`` on whose lengths continue the periodic pattern of
    ``run``, checked: their offsets appended to ``starts``; returns where the walk goes on."""
    end = arr.size
    for p in range(1, 5):
        tail = run[-SPECULATE_AFTER:]
        if all(tail[k] == tail[k - p] for k in range(p, len(tail))):
            break
    else:
        return i
    pattern = np.asarray(run[-p:], dtype=np.int64)
    cycle = int(pattern.sum()) + 9 * p
    m = (end - i) // cycle + 1
    within = np.concatenate(([0], np.cumsum(pattern + 9)[:-1]))
    offs = ((i + cycle * np.arange(m))[:, None] + within).ravel()
    lens = np.tile(pattern, m)
    fits = offs + 9 + lens <= end
    offs, lens = offs[fits], lens[fits]
    if offs.size == 0:
        return i
    field = arr[offs[:, None] + np.arange(9)]
    ok = (field[:, 0] == Opcode.MESSAGE) & (
        np.ascontiguousarray(field[:, 1:9]).view("<u8")[:, 0] == lens.astype(np.uint64)
    )
    bad = np.flatnonzero(~ok)
    good = int(bad[0]) if bad.size else int(offs.size)
    if good == 0:
        return i
    starts.extend(offs[:good].tolist())
    return int(offs[good - 1] + 9 + lens[good - 1])


def _sequences(
    chunk: ChunkSeen, cid: NDArray[np.uint16], seq: NDArray[np.int64], ids: NDArray[np.uint16]
) -> None:
    """Follow the message numbering within a chunk (globally and per channel)."""
    chunk.messages = int(seq.size)
    chunk.first_seq, chunk.last_seq = int(seq[0]), int(seq[-1])
    chunk.runs_global = bool((np.diff(seq) == 1).all())
    for c in ids.tolist():
        sq = seq[cid == c] if ids.size > 1 else seq
        chunk.channel_seq[c] = [int(sq[0]), int(sq[-1])]
        if not (np.diff(sq) == 1).all():
            chunk.runs_channel = False


def read_bag(
    path: str | Path,
    *,
    topics: set[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: ReadReport | None = None,
) -> Iterator[BagMessage]:
    """All messages in file order (optionally only ``topics``) as :class:`BagMessage`, filling
    ``report`` as it goes (see :func:`iter_raw`)."""
    for m in iter_raw(path, topics=topics, progress=progress, report=report):
        yield BagMessage(*m)
