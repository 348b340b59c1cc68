"""Read MCAP recordings in one linear pass, recovering what a crash or a cut left behind.

The pass uses :class:`mcap.stream_reader.StreamReader` (no seeking, no reliance on the summary
section), so a file whose writer was killed, or that was cut at any byte, still yields every
message of every complete chunk; :class:`ReadReport` says whether the file was complete and, if
not, where reading stopped and how much was recovered.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .errors import BagError

MAGIC = b"\x89MCAP0\r\n"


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

    def describe(self) -> str:
        if self.complete:
            return f"complete ({self.messages} messages)"
        if self.data_complete:
            return (f"INCOMPLETE: summary section damaged ({self.error}); all {self.messages} "
                    "messages of the data section recovered")  # fmt: skip
        return (f"INCOMPLETE: {self.error}; recovered {self.messages} messages from the complete "
                f"chunks (the first {self.bytes_read} of {self.size} bytes)")  # fmt: skip


class _Counting:
    """File wrapper that remembers how far the reader got (for progress and the report)."""

    def __init__(self, fh: Any) -> None:
        self.fh = fh
        self.pos = 0

    def read(self, n: int = -1) -> bytes:
        b = self.fh.read(n)
        self.pos += len(b)
        return bytes(b)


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


def read_bag(
    path: str | Path,
    *,
    topics: set[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: ReadReport | None = None,
) -> Iterator[BagMessage]:
    """All messages in file order (optionally only ``topics``), filling ``report`` as it goes.

    Schemas must be ``ros2msg`` and messages ``cdr`` (the ``ros2`` profile); anything else
    raises :class:`BagError` naming the channel.
    """
    p = check_mcap(path)
    size = p.stat().st_size
    rep = report if report is not None else ReadReport(path=p, size=size)
    rep.size = size
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str]] = {}
    with open(p, "rb") as raw:
        fh = _Counting(raw)
        reader = StreamReader(fh, record_size_limit=size)  # type: ignore[arg-type]
        n = 0
        footer = False
        try:
            for rec in reader.records:
                n += 1
                if isinstance(rec, Message):
                    ch = channels.get(rec.channel_id)
                    if ch is None:
                        raise BagError(f"{p}: message on unknown channel {rec.channel_id}")
                    rep.messages += 1
                    rep.topics[ch[0]][1] += 1
                    if topics is None or ch[0] in topics:
                        yield BagMessage(ch[0], ch[1], rec.log_time, rec.publish_time, rec.data)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    if rec.id in channels:
                        continue  # the summary section repeats channels
                    sch = schemas.get(rec.schema_id)
                    if sch is None:
                        raise BagError(f"{p}: channel {rec.topic} refers to a missing schema")
                    if rec.message_encoding != "cdr" or sch.encoding != "ros2msg":
                        raise BagError(
                            f"{p}: topic {rec.topic} has schema encoding {sch.encoding!r} / "
                            f"message encoding {rec.message_encoding!r}; this reader knows "
                            "ROS 2 recordings (ros2msg / cdr) only"
                        )
                    channels[rec.id] = (rec.topic, sch.name)
                    rep.topics.setdefault(rec.topic, [sch.name, 0])
                elif isinstance(rec, Header):
                    rep.profile = rec.profile
                elif isinstance(rec, Metadata):
                    rep.metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, DataEnd):
                    rep.data_complete = True
                elif isinstance(rec, Footer):
                    footer = True
                rep.bytes_read = fh.pos
                if progress is not None and n % 2000 == 0:
                    progress(fh.pos, size)
        except BagError:
            raise
        except (McapError, EOFError, struct.error, ValueError, OSError, MemoryError) as exc:
            rep.error = f"file ends or is damaged at byte {fh.pos} ({type(exc).__name__})"
        except Exception as exc:  # decompression errors of a cut chunk (zstd, lz4)
            rep.error = f"file ends or is damaged at byte {fh.pos} ({type(exc).__name__}: {exc})"
        rep.complete = rep.data_complete and footer and rep.error is None
        if not rep.data_complete and rep.error is None:
            rep.error = "no data-end record (the writer did not finish)"
        if rep.error is None:
            rep.bytes_read = fh.pos
        if progress is not None:
            progress(size, size)
