"""Write MCAP files the way rosbag2's MCAP storage does, with a bounded loss on a crash.

Messages go into chunks that are closed and flushed to the file at least every
``flush_period`` seconds of log time (and by the recorder's timer while no message comes), so a
SIGKILL loses at most that much data; :meth:`BagWriter.close` (SIGINT / SIGTERM) writes the
summary section and the ``rosbag2`` metadata record, leaving a complete, indexed file.

A write that fails (disk full: ``ENOSPC``; any ``OSError``) raises :class:`BagError` with one
line naming the file and the errno; the writer is then failed: later calls raise the same error,
:meth:`BagWriter.close` only releases the file (what was flushed before stays readable, as after
a crash).
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from .. import __version__
from .errors import BagError
from .msgdefs import schema_text, type_hash
from .qos import to_yaml

DEFAULT_FLUSH_PERIOD = 0.5  # s: half the 1-s crash-loss bound stated in the README
DEFAULT_CHUNK_SIZE = 256 * 1024


def _compression(name: str) -> CompressionType:
    try:
        return {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                "lz4": CompressionType.LZ4}[name]  # fmt: skip
    except KeyError:
        raise BagError(f"compression must be none, zstd or lz4, got {name!r}") from None


@dataclass
class _Topic:
    channel_id: int
    name: str
    type_name: str
    qos_yaml: str
    type_hash: str
    count: int = 0


@dataclass
class BagWriter:
    """``with BagWriter(path) as w: cid = w.add_topic(...); w.write(cid, cdr, log, pub)``."""

    path: Path
    compression: str = "zstd"
    chunk_size: int = DEFAULT_CHUNK_SIZE
    flush_period: float = DEFAULT_FLUSH_PERIOD
    fsync: bool = False
    _topics: dict[str, _Topic] = field(default_factory=dict)
    _schemas: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.flush_period <= 0:
            raise BagError(f"flush_period must be > 0 s, got {self.flush_period}")
        try:
            self._fh = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise BagError(f"{self.path}: cannot create ({exc.strerror})") from exc
        self._writer = Writer(self._fh, chunk_size=self.chunk_size,
                              compression=_compression(self.compression))  # fmt: skip
        self._writer.start(profile="ros2", library=f"clid_ros {__version__} (python mcap)")
        self._first: int | None = None
        self._last = 0
        self._last_flush: int | None = None
        self._unflushed = 0
        self._sequence = 0
        self._closed = False
        #: the one-line reason of the first failed write (the writer is unusable after it)
        self.failed: str | None = None

    @contextlib.contextmanager
    def _io(self, what: str) -> Iterator[None]:
        """File operations: an ``OSError`` becomes a one-line :class:`BagError` (file, errno)."""
        if self.failed is not None:
            raise BagError(self.failed)
        try:
            yield
        except OSError as exc:
            code = errno.errorcode.get(exc.errno or 0, "?")
            self.failed = (f"{self.path}: {what} failed: {code} (errno {exc.errno}): "
                           f"{exc.strerror or exc}")  # fmt: skip
            raise BagError(self.failed) from exc

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:  # fmt: skip
        self.close()

    def add_topic(self, name: str, type_name: str, qos_profiles: list[dict[str, Any]]) -> int:
        """Register a channel (and its schema once per type); returns the channel id."""
        if name in self._topics:
            return self._topics[name].channel_id
        with self._io("writing the channel of " + name):
            return self._add_topic(name, type_name, qos_profiles)

    def _add_topic(self, name: str, type_name: str, qos_profiles: list[dict[str, Any]]) -> int:
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=schema_text(type_name).encode()
            )
        qos_yaml = to_yaml(qos_profiles)
        th = type_hash(type_name)
        meta = {"offered_qos_profiles": qos_yaml}
        if th:
            meta["topic_type_hash"] = th
        cid = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=self._schemas[type_name], metadata=meta
        )
        self._topics[name] = _Topic(cid, name, type_name, qos_yaml, th)
        return cid

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        """One serialised (CDR) message; times are integer nanoseconds."""
        t = self._topics[topic]
        with self._io("write"):
            self._writer.add_message(channel_id=t.channel_id, log_time=log_time, data=data,
                                     publish_time=publish_time,
                                     sequence=self._sequence)  # fmt: skip
        self._sequence += 1
        t.count += 1
        self._unflushed += 1
        if self._first is None:
            self._first = log_time
            self._last_flush = log_time
        self._last = max(self._last, log_time)
        assert self._last_flush is not None
        if log_time - self._last_flush >= self.flush_period * 1e9:
            self.flush(log_time)

    def flush(self, now: int | None = None) -> None:
        """Close the open chunk and push it to the file (and to the disk with ``fsync``)."""
        if self._closed or not self._unflushed:
            return
        with self._io("flush"):
            self._writer.flush()
            if self.fsync:
                os.fsync(self._fh.fileno())
        self._unflushed = 0
        self._last_flush = self._last if now is None else now

    @property
    def counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    def rosbag2_metadata(self) -> str:
        """The ``metadata.yaml`` content rosbag2 stores in the ``rosbag2`` metadata record."""
        start = self._first or 0
        dur = max(0, self._last - start)
        topics = [{
            "topic_metadata": {
                "name": t.name, "type": t.type_name, "serialization_format": "cdr",
                "offered_qos_profiles": t.qos_yaml, "type_description_hash": t.type_hash,
            },
            "message_count": t.count,
        } for t in self._topics.values()]  # fmt: skip
        total = sum(t.count for t in self._topics.values())
        info = {"rosbag2_bagfile_information": {
            "version": 9, "storage_identifier": "mcap",
            "duration": {"nanoseconds": dur}, "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total, "topics_with_message_count": topics,
            "compression_format": "", "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": dur}, "message_count": total}],
            "custom_data": {"recorded_by": f"clid_ros {__version__}"}, "ros_distro": "jazzy",
        }}  # fmt: skip
        return str(yaml.safe_dump(info, sort_keys=False))

    def close(self) -> None:
        """Write the rosbag2 metadata and the summary section; the file is complete after this."""
        if self._closed:
            return
        if self.failed is not None:  # only release the file: nothing more can be written
            self._closed = True
            with contextlib.suppress(OSError):
                self._fh.close()
            return
        try:
            with self._io("close"):
                self._writer.add_metadata(
                    "rosbag2", {"serialized_metadata": self.rosbag2_metadata()}
                )
                self._writer.finish()
                self._fh.flush()
                if self.fsync:
                    os.fsync(self._fh.fileno())
        finally:
            self._closed = True
            with contextlib.suppress(OSError):
                self._fh.close()
