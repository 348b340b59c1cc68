"""Small clid_ros recordings written by the suite's writer, and damaged copies of them: a chunk
dropped, a chunk's opcode byte changed, two chunks swapped (at the offsets of the summary's chunk
indexes), a cut at any byte, a byte changed anywhere."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

from mcap.reader import make_reader

from clid_ros.bag.writer import BagWriter
from clid_ros.wire import JointStateEncoder


def encode_string(text: str) -> bytes:
    """CDR of ``std_msgs/msg/String``."""
    raw = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


def write_loop(path: Path, samples: int = 400, chunk_size: int = 4096) -> Path:
    """A closed loop (first-order plant y(t) = 0.8 y(t-1) + 0.5 u(t-1) + noise under a
    proportional controller with a PRBS-like setpoint), recorded as the recorder does: the
    controller description, then ``/clid/y`` and ``/clid/u`` at 1 kHz, small chunks."""
    ctrl = {"R": [0.4], "S": [1.0], "T": [0.4]}
    desc = {"type": "rst", "rst": ctrl, "linear": True, "injection": "setpoint",
            "sample_time": 0.001, "model": {"na": 1, "nb": 1, "d": 0}}  # fmt: skip
    enc_y = JointStateEncoder(["y"])
    enc_u = JointStateEncoder(["u", "u_c", "r", "x"])
    y = 0.0
    u_prev = 0.0
    state = 0x1234
    with BagWriter(path, chunk_size=chunk_size) as w:
        w.add_topic("/clid/controller/description", "std_msgs/msg/String", [])
        w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
        w.add_topic("/clid/u", "sensor_msgs/msg/JointState", [])
        w.write("/clid/controller/description", encode_string(json.dumps(desc)), 0, 0)
        for k in range(samples):
            state = (state * 1103515245 + 12345) % 2**31
            r = 1.0 if (k // 7 + (state >> 16)) % 2 else -1.0
            noise = 0.05 * math.sin(0.37 * k * k)
            y = 0.8 * y + 0.5 * u_prev + noise
            u = 0.4 * r - 0.4 * y
            u_prev = u
            stamp = 1_000_000_000 + k * 1_000_000
            w.write("/clid/y", enc_y.encode(stamp, [y]), stamp, stamp)
            w.write("/clid/u", enc_u.encode(stamp, [u, u, r, r]), stamp + 1, stamp)
    return path


def chunk_spans(path: Path) -> list[tuple[int, int]]:
    """``(start, end)`` bytes of each chunk with its message-index records, from the summary."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    return [(ci.chunk_start_offset,
             ci.chunk_start_offset + ci.chunk_length + ci.message_index_length)
            for ci in summary.chunk_indexes]  # fmt: skip


def drop_chunk(src: Path, dst: Path, k: int) -> Path:
    data = src.read_bytes()
    a, b = chunk_spans(src)[k]
    dst.write_bytes(data[:a] + data[b:])
    return dst


def flip_opcode(src: Path, dst: Path, k: int, value: int = 0x66) -> Path:
    data = bytearray(src.read_bytes())
    a, _ = chunk_spans(src)[k]
    data[a] = value
    dst.write_bytes(bytes(data))
    return dst


def swap_chunks(src: Path, dst: Path, k: int) -> Path:
    """Chunks ``k`` and ``k + 1`` (each with its message indexes) trade places."""
    data = src.read_bytes()
    spans = chunk_spans(src)
    (a, b), (c, d) = spans[k], spans[k + 1]
    assert b == c
    dst.write_bytes(data[:a] + data[c:d] + data[a:b] + data[d:])
    return dst
