"""Cross-checks of an MCAP recording: is what the linear pass read what the file says it holds?

A chunk whose opcode byte is damaged is skipped as an unknown record, a dropped chunk leaves no
trace in the record framing, and two swapped chunks frame correctly: the chunk CRCs pass in all
three cases. What gives them away (MCAP spec, "Summary section", "Chunk Index", "Statistics",
"Message"):

* the summary section's chunk indexes list every chunk with its log-time span and sizes: an
  indexed chunk that was not read is *missing*, a chunk read after one indexed later is *out of
  order*, a chunk read that no index lists is *unindexed*; the message-index sizes of a missing
  chunk give how many messages of which channel it held;
* the statistics record counts the messages per channel;
* message sequence numbers: the suite's writer numbers messages 0, 1, 2, … across all channels,
  other writers per channel; when every chunk's numbers run on by one (the numbering is in use),
  a jump between chunks is a gap (messages missing) and a step back is a chunk out of order;
* log times: a chunk starting before the previous chunk ended is out of order (used when the
  file has no readable summary, e.g. a cut file).

The summary is found from the footer (its ``summary_start``), or, when bytes before it were
dropped, from the data-end record just before it; its CRC is checked when the writer stored one.
"""

from __future__ import annotations

import itertools
import struct
import zlib
from dataclasses import dataclass, field
from io import BytesIO
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Schema, Statistics

MAGIC_LEN = 8
_FOOTER = struct.Struct("<BQQQI")  # opcode, length (20), summary start, offset start, crc
#: the data-end record's opcode and length: the summary section follows its 4-byte CRC
_DATA_END = bytes([Opcode.DATA_END]) + struct.pack("<Q", 4)
#: how far before the footer the summary section is looked for when the footer's offset is off
SUMMARY_SEARCH_BYTES = 64 * 1024 * 1024
#: chunks named one by one in a damage line before the rest is counted
MAX_LISTED = 4
_KNOWN = frozenset(int(op) for op in Opcode)
_MSG_INDEX_HEAD = 9 + 2 + 4  # opcode, length, channel id, entries length
_MSG_INDEX_ENTRY = 16  # log time, offset


@dataclass
class Summary:
    """The summary section's records this module uses, and where it was found."""

    start: int
    footer_start: int  # what the footer says
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    statistics: Statistics | None = None


@dataclass
class ChunkSeen:
    """A chunk the pass read (``first_seq`` / ``last_seq``: sequence numbers of its first and
    last message; ``runs``: they run on by one within the chunk, globally and per channel)."""

    offset: int
    start: int
    end: int
    usize: int
    csize: int
    messages: int = 0
    first_seq: int = -1
    last_seq: int = -1
    runs_global: bool = True
    #: channel id -> (first, last) sequence in this chunk
    channel_seq: dict[int, list[int]] = field(default_factory=dict)
    runs_channel: bool = True


def _parse_summary(body: bytes, start: int, footer_start: int) -> Summary:
    """Records of a summary section (raises on anything malformed)."""
    out = Summary(start=start, footer_start=footer_start)
    i, end = 0, len(body)
    while i < end:
        op, length = struct.unpack_from("<BQ", body, i)
        j = i + 9 + length
        if j > end:
            raise ValueError("a summary record overruns the summary section")
        rec = ReadDataStream(BytesIO(body[i + 9 : j]))
        if op == Opcode.SCHEMA:
            sch = Schema.read(rec)
            out.schemas[sch.id] = sch
        elif op == Opcode.CHANNEL:
            ch = Channel.read(rec)
            out.channels[ch.id] = ch
        elif op == Opcode.CHUNK_INDEX:
            out.chunk_indexes.append(ChunkIndex.read(rec))
        elif op == Opcode.STATISTICS:
            out.statistics = Statistics.read(rec)
        elif op not in _KNOWN:
            raise ValueError(f"unknown record opcode {op:#04x} in the summary section")
        i = j
    return out


def read_summary(fh: Any, size: int) -> tuple[Summary | None, str | None]:
    """``(summary, problem)``: the summary section of an MCAP file (None if it has none or it
    cannot be read; ``problem`` then says why, or None when there is simply no summary)."""
    foot_pos = size - MAGIC_LEN - _FOOTER.size
    if foot_pos < MAGIC_LEN:
        return None, None
    fh.seek(foot_pos)
    tail = fh.read(_FOOTER.size)
    if len(tail) < _FOOTER.size:
        return None, None
    op, length, summary_start, _, crc = _FOOTER.unpack(tail)
    if op != Opcode.FOOTER or length != 20:
        return None, None  # no footer: a cut file (the pass says so)
    if summary_start == 0:
        return None, None
    tried: set[int] = set()
    problem = "the summary section cannot be read"

    def attempt(start: int, body: bytes) -> Summary | None:
        nonlocal problem
        tried.add(start)
        if crc and zlib.crc32(tail[:-4], zlib.crc32(body)) != crc:
            problem = "the summary section fails its CRC"
            return None
        try:
            return _parse_summary(body, start, summary_start)
        except Exception:  # any malformed record: try the next candidate
            return None

    if MAGIC_LEN <= summary_start < foot_pos and foot_pos - summary_start <= SUMMARY_SEARCH_BYTES:
        fh.seek(summary_start)
        found = attempt(summary_start, fh.read(foot_pos - summary_start))
        if found is not None:
            return found, None
    span = 1 << 20
    while True:  # bytes dropped before the summary: the data-end record before it, last first
        lo = max(MAGIC_LEN, foot_pos - span)
        fh.seek(lo)
        window = fh.read(foot_pos - lo)
        k, looked = len(window), 0
        while looked < 8:
            k = window.rfind(_DATA_END, 0, k)
            if k < 0:
                break
            start = lo + k + 13
            if start not in tried:
                looked += 1
                found = attempt(start, window[k + 13 :])
                if found is not None:
                    return found, None
        if lo == MAGIC_LEN or span >= SUMMARY_SEARCH_BYTES:
            return None, problem
        span *= 8


def _span(start: int, end: int) -> str:
    return f"log time {start / 1e9:.3f}–{end / 1e9:.3f} s"


def _index_counts(ci: ChunkIndex) -> dict[int, int]:
    """Messages per channel of an indexed chunk, from the sizes of its message-index records."""
    offs = sorted(ci.message_index_offsets.items(), key=lambda kv: kv[1])
    end = ci.chunk_start_offset + ci.chunk_length + ci.message_index_length
    out: dict[int, int] = {}
    for n, (cid, off) in enumerate(offs):
        nxt = offs[n + 1][1] if n + 1 < len(offs) else end
        out[cid] = max(0, (nxt - off - _MSG_INDEX_HEAD) // _MSG_INDEX_ENTRY)
    return out


def _topic_counts(counts: dict[int, int], topics: dict[int, str]) -> str:
    parts = [f"{n} on {topics.get(cid, f'channel {cid}')}" for cid, n in sorted(counts.items())]
    return ", ".join(parts)


def _listed(items: list[str]) -> list[str]:
    if len(items) <= MAX_LISTED:
        return items
    return [*items[:MAX_LISTED], f"and {len(items) - MAX_LISTED} more"]


def check_chunks(
    seen: list[ChunkSeen],
    summary: Summary | None,
    topics: dict[int, str],
    counts: dict[int, int],
    skipped: dict[int, str],
    *,
    whole: bool,
) -> list[str]:
    """Damage found by the cross-checks, one phrase each (empty for a sound file).

    ``topics``: channel id -> topic; ``counts``: messages read per channel id; ``skipped``:
    byte offset -> why the pass skipped the record there (a chunk that fails its CRC, a record
    with an unknown opcode); ``whole``: the pass read the data section to its end (otherwise
    chunks after the stop are not missing)."""
    damage: list[str] = []
    skipped = dict(skipped)
    if summary is not None and whole:
        damage += _against_index(seen, summary, topics, skipped)
        if summary.start != summary.footer_start:
            damage.append(f"the summary section is at byte {summary.start}, the footer says "
                          f"{summary.footer_start} (bytes dropped or added before it)")  # fmt: skip
        stats = summary.statistics
        if stats is not None and not damage and not skipped:
            want = {c: n for c, n in stats.channel_message_counts.items() if n}
            got = {c: n for c, n in counts.items() if n}
            if want != got:
                diff = {c: got.get(c, 0) - want.get(c, 0) for c in want.keys() | got.keys()}
                damage.append("the statistics count other messages than were read ("
                              + _topic_counts({c: d for c, d in diff.items() if d}, topics)
                              + " more read than counted)")  # fmt: skip
    damage[:0] = _listed([f"the record at byte {at} skipped: {why}"
                          for at, why in sorted(skipped.items())])  # fmt: skip
    if not damage:
        damage += _sequences(seen, topics, stamps=summary is None)
    return damage


def _against_index(
    seen: list[ChunkSeen], summary: Summary, topics: dict[int, str], skipped: dict[int, str]
) -> list[str]:
    """Chunks missing, out of order or unindexed (``skipped`` loses the entries it explains)."""
    idx = summary.chunk_indexes
    total = len(idx)
    by_key: dict[tuple[int, int, int, int], list[int]] = {}
    for k, ci in enumerate(idx):
        key = (ci.message_start_time, ci.message_end_time, ci.uncompressed_size,
               ci.compressed_size)  # fmt: skip
        by_key.setdefault(key, []).append(k)
    order: list[tuple[int, ChunkSeen]] = []
    extra: list[str] = []
    for ch in seen:
        ks = by_key.get((ch.start, ch.end, ch.usize, ch.csize))
        if ks:
            order.append((ks.pop(0), ch))
        else:
            extra.append(f"a chunk at byte {ch.offset} ({_span(ch.start, ch.end)}, "
                         f"{ch.messages} messages) is not in the summary's index")  # fmt: skip
    found = {k for k, _ in order}
    missing = []
    for k, ci in enumerate(idx):
        if k in found:
            continue
        held = _topic_counts(_index_counts(ci), topics)
        why = skipped.pop(ci.chunk_start_offset, None)
        missing.append(f"chunk {k + 1} of {total} " + ("missing (" if why is None else
                       f"unreadable ({why}, ") + f"byte {ci.chunk_start_offset}, "
                       f"{_span(ci.message_start_time, ci.message_end_time)}"
                       + (f"; messages {held}" if held else "") + ")")  # fmt: skip
    late = []
    for (k0, _), (k1, ch) in itertools.pairwise(order):
        if k1 < k0:
            late.append(f"chunk {k1 + 1} of {total} ({_span(ch.start, ch.end)}) comes after "
                        f"chunk {k0 + 1} in the file (out of order)")  # fmt: skip
    return _listed(missing) + _listed(late) + _listed(extra)


def _numbering(runs: list[tuple[int, int, ChunkSeen]], what: str) -> list[str]:
    """Chunks out of order and numbers missing, from each chunk's ``(first, last)`` sequence
    number (in file order) of one numbering (``what``: "" or " on TOPIC")."""
    out: list[str] = []
    high = -1
    for first, last, ch in runs:
        if first <= high:
            out.append(f"the chunk at byte {ch.offset} ({_span(ch.start, ch.end)}) holds "
                       f"messages{what} {first}–{last}, after {high} (out of order)")  # fmt: skip
        high = max(high, last)
    ordered = sorted((first, last) for first, last, _ in runs)
    for (_, last), (first, _) in itertools.pairwise(ordered):
        if first > last + 1:
            out.append(f"messages{what} {last + 1}–{first - 1} (by sequence number) missing")
    return out


def _sequences(seen: list[ChunkSeen], topics: dict[int, str], *, stamps: bool) -> list[str]:
    """Gaps and steps back of the message numbering between chunks (when it is in use), and of
    the log times (``stamps``)."""
    out: list[str] = []
    used = [c for c in seen if c.messages]
    if len(used) < 2:
        return out
    numbered = any(c.last_seq > 0 for c in used)
    if numbered and all(c.runs_global for c in used):
        out += _numbering([(c.first_seq, c.last_seq, c) for c in used], "")
    elif numbered and all(c.runs_channel for c in used):
        for cid in sorted({cid for c in used for cid in c.channel_seq}):
            runs = [(*c.channel_seq[cid], c) for c in used if cid in c.channel_seq]
            out += _numbering(runs, f" on {topics.get(cid, f'channel {cid}')}")  # type: ignore[arg-type]
    if stamps and not out:
        for a, b in itertools.pairwise(used):
            if b.start < a.end:
                out.append(f"the chunk at byte {b.offset} starts at log time {b.start / 1e9:.3f} "
                           f"s, before the previous chunk ends ({a.end / 1e9:.3f} s): "
                           "out of order")  # fmt: skip
    return _listed(out)
