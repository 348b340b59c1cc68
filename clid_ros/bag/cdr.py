"""Fast decoders of the two message types clid_ros records most (no ROS import).

ROS 2 serialises messages as XCDR1 little-endian CDR: a 4-byte encapsulation header
(``00 01 00 00``), then the fields, each primitive aligned to its size relative to the end of
that header. Tested against the mcap-ros2-support decoder, which any other type falls back to.
"""

from __future__ import annotations

import struct
from collections.abc import Callable

import numpy as np

from .errors import BagError

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


class _Cursor:
    __slots__ = ("buf", "pos")

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4 or buf[1] != 1:
            raise BagError("not little-endian CDR (bad encapsulation header)")
        self.buf = buf
        self.pos = 4

    def align(self, n: int) -> None:
        off = (self.pos - 4) % n
        if off:
            self.pos += n - off

    def u32(self) -> int:
        self.align(4)
        (v,) = _U32.unpack_from(self.buf, self.pos)
        self.pos += 4
        return int(v)

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        s = self.buf[self.pos : self.pos + n - 1].decode("utf-8")
        self.pos += n
        return s

    def f64_seq(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        self.align(8)
        end = self.pos + 8 * n
        if end > len(self.buf):
            raise BagError("truncated float64 sequence")
        out = np.frombuffer(self.buf, dtype="<f8", count=n, offset=self.pos).copy()
        self.pos = end
        return out


def joint_state(buf: bytes) -> tuple[int, list[str], np.ndarray, np.ndarray]:
    """``sensor_msgs/msg/JointState`` → ``(stamp_ns, name, position, velocity)``."""
    try:
        c = _Cursor(buf)
        c.align(4)
        sec, nsec = _TIME.unpack_from(buf, c.pos)
        c.pos += 8
        c.string()  # frame_id
        names = [c.string() for _ in range(c.u32())]
        position = c.f64_seq()
        velocity = c.f64_seq()
    except (struct.error, UnicodeDecodeError, ValueError) as exc:
        raise BagError(f"corrupt JointState message ({exc})") from exc
    return sec * 1_000_000_000 + nsec, names, position, velocity


_CDR_LE = b"\x00\x01\x00\x00"


class JointStatePositions:
    """``(stamp_ns, names, positions)`` of many JointState messages, fast when layouts repeat.

    A recording's messages on one topic share their structure: frame_id, names, the position
    count. The first message of each layout is decoded field by field (:func:`joint_state`),
    and the byte ranges of those fields (not the alignment padding, which serialisers may leave
    uninitialised) become its key: a later message whose bytes agree on every range is read
    with one ``struct.unpack_from`` (≈1 µs instead of ≈10). Velocities and efforts are not
    read. A message with a new layout takes the full path: the result is always what
    :func:`joint_state` gives.
    """

    __slots__ = ("_layouts",)

    def __init__(self) -> None:
        #: ([(offset, bytes)] to match, offset of the positions, names, struct of them)
        self._layouts: list[
            tuple[tuple[tuple[int, bytes], ...], int, tuple[str, ...], struct.Struct]
        ] = []

    def decode(self, buf: bytes) -> tuple[int, tuple[str, ...], tuple[float, ...]]:
        if buf.startswith(_CDR_LE):
            for key, off, names, vals in self._layouts:
                if len(buf) >= off + vals.size and all(buf.startswith(b, o) for o, b in key):
                    sec, nsec = _TIME.unpack_from(buf, 4)
                    return sec * 1_000_000_000 + nsec, names, vals.unpack_from(buf, off)
        stamp, names_l, pos, _ = joint_state(buf)
        names = tuple(names_l)
        if len(self._layouts) < 16:
            layout = _positions_layout(buf)
            if layout is not None and layout[2] == pos.size:
                key, off, n = layout
                self._layouts.append((key, off, names, struct.Struct(f"<{n}d")))
        return stamp, names, tuple(pos.tolist())


def _positions_layout(buf: bytes) -> tuple[tuple[tuple[int, bytes], ...], int, int] | None:
    """``(key, offset of the first position, number of positions)`` of a well-formed
    JointState, or None; the key lists ``(offset, bytes)`` of every field between the stamp and
    the positions (frame_id, names, counts), adjacent fields merged, padding left out."""
    spans: list[list[int]] = []
    try:
        c = _Cursor(buf)
        c.pos = 12  # after the stamp

        def field(read: Callable[[], object]) -> object:
            c.align(4)
            start = c.pos
            value = read()
            if spans and spans[-1][1] == start:
                spans[-1][1] = c.pos
            else:
                spans.append([start, c.pos])
            return value

        field(c.string)  # frame_id
        for _ in range(int(field(c.u32))):  # type: ignore[call-overload]
            field(c.string)
        n = int(field(c.u32))  # type: ignore[call-overload]
        if n:
            c.align(8)
    except (struct.error, UnicodeDecodeError, BagError):
        return None
    key = tuple((a, bytes(buf[a:b])) for a, b in spans)
    return key, c.pos, n


def string_msg(buf: bytes) -> str:
    """``std_msgs/msg/String`` → its text."""
    try:
        return _Cursor(buf).string()
    except (struct.error, UnicodeDecodeError) as exc:
        raise BagError(f"corrupt String message ({exc})") from exc


def _pad(body: bytearray, n: int) -> None:
    while len(body) % n:
        body += b"\x00"


def _cdr_string(body: bytearray, text: str) -> None:
    raw = text.encode() + b"\x00"
    _pad(body, 4)
    body += _U32.pack(len(raw)) + raw


class JointStateEncoder:
    """Serialise ``sensor_msgs/msg/JointState`` samples with fixed channel names, fast.

    The bytes are the CDR of a JointState with ``frame_id = ""``, the given names, the positions,
    the velocities if ``with_velocity`` (else empty) and empty effort — rclpy's
    ``deserialize_message`` gives that message back (tested; rclpy's own serialiser appends a few
    padding bytes that carry nothing) — so a publisher can send them as a serialised message
    without building a message object (≈1 µs instead of ≈19).
    """

    def __init__(self, names: list[str], *, with_velocity: bool = False) -> None:
        self.names = list(names)
        n = len(self.names)
        # layout after the 4-byte encapsulation header (offsets relative to its end):
        # stamp (8) | frame_id "" (4 + 1, padded to 4) | names | position count (4) [pad to 8]
        # | doubles | velocity count (4) [pad to 8 | doubles] | effort count (4)
        body = bytearray(b"\x00" * 8)  # stamp placeholder
        _cdr_string(body, "")  # frame_id
        _pad(body, 4)
        body += _U32.pack(n)
        for name in self.names:
            _cdr_string(body, name)
        _pad(body, 4)
        body += _U32.pack(n)
        _pad(body, 8)
        self._prefix = b"\x00\x01\x00\x00" + bytes(body[8:])
        self.with_velocity = with_velocity
        # the doubles end 8-aligned: the velocity count is followed by 4 bytes of padding
        self._values = struct.Struct(f"<{n}d")
        self._mid = _U32.pack(n) + b"\x00" * 4 if with_velocity and n else _U32.pack(0)
        self._tail = _U32.pack(0)

    def encode(
        self, stamp_ns: int, values: list[float] | tuple[float, ...],
        velocity: list[float] | tuple[float, ...] | None = None,
    ) -> bytes:  # fmt: skip
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        parts = [self._prefix[:4], _TIME.pack(sec, nsec), self._prefix[4:],
                 self._values.pack(*values), self._mid]  # fmt: skip
        if self.with_velocity:
            if velocity is None:
                raise ValueError("this encoder writes velocities: pass velocity=")
            if self.names:
                parts.append(self._values.pack(*velocity))
        parts.append(self._tail)
        return b"".join(parts)


class Float64MultiArrayEncoder:
    """Serialise ``std_msgs/msg/Float64MultiArray`` with one fixed layout dimension ``label``
    (size = stride = the number of values) and ``data_offset = 0``, like
    :class:`JointStateEncoder` (tested against rclpy's ``deserialize_message``)."""

    def __init__(self, label: str, size: int) -> None:
        body = bytearray()
        body += _U32.pack(1)  # layout.dim: one MultiArrayDimension
        _cdr_string(body, label)
        _pad(body, 4)
        body += _U32.pack(size) + _U32.pack(size)  # size, stride
        body += _U32.pack(0)  # data_offset
        body += _U32.pack(size)  # data count
        if size:
            _pad(body, 8)
        self.size = size
        self._prefix = b"\x00\x01\x00\x00" + bytes(body)
        self._values = struct.Struct(f"<{size}d")

    def encode(self, values: list[float] | tuple[float, ...]) -> bytes:
        return self._prefix + self._values.pack(*values)
