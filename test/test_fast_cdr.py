"""The chunk decoder (:func:`clid_ros.bag.fastcdr.decode_chunk`) gives what
:class:`clid_ros.wire.JointStateDecoder` gives message by message, bit for bit, on
hypothesis-generated JointState messages: several layouts mixed, repeated and missing names,
NaN / inf / any bit pattern of values, messages with trailing bytes, garbage among them."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.bag.fastcdr import ChannelColumns, decode_chunk
from clid_ros.core.alignment import CHANNELS
from clid_ros.wire import JointStateDecoder, JointStateEncoder, WireError

pytestmark = pytest.mark.property

NAMES = st.lists(st.sampled_from(["y", "u", "r", "x", "u_c", "z", ""]), max_size=5)
BITS = st.integers(0, 2**64 - 1).map(lambda b: struct.unpack("<d", struct.pack("<Q", b))[0])
VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True), BITS)


@st.composite
def messages(draw: st.DrawFn) -> list[bytes]:
    layouts = draw(st.lists(NAMES, min_size=1, max_size=4))
    out = []
    for _ in range(draw(st.integers(1, 40))):
        names = draw(st.sampled_from(layouts))
        n = len(names) if draw(st.booleans()) else draw(st.integers(0, 5))
        enc = JointStateEncoder(names)
        vals = draw(st.lists(VALUE, min_size=n, max_size=n))
        stamp = draw(st.integers(-(2**31) * 10**9, (2**31 - 1) * 10**9))
        if n == len(names):
            msg = enc.encode(stamp, vals)
        else:  # a count that differs from the names: build it with another encoder's prefix
            msg = JointStateEncoder(names).encode(stamp, [0.0] * len(names))
            msg = msg[: len(msg) - 8 * len(names) - 4 - 4] + struct.pack("<I", n)
            msg += b"\0" * ((-len(msg)) % 8) + struct.pack(f"<{n}d", *vals) + b"\0" * 8
        if draw(st.booleans()):
            msg += draw(st.binary(max_size=6))  # trailing bytes
        if draw(st.integers(0, 9)) == 0:
            msg = draw(st.binary(max_size=40))  # garbage
        out.append(msg)
    return out


def one_by_one(msgs: list[bytes]) -> tuple[list[int], np.ndarray] | type[WireError]:
    dec = JointStateDecoder()
    stamps, rows = [], []
    try:
        for m in msgs:
            stamp, names, vals = dec.decode(m)
            row = [math.nan] * len(CHANNELS)
            d = dict(zip(names, vals, strict=False))
            for col, c in enumerate(CHANNELS):
                if c in d:
                    row[col] = d[c]
            stamps.append(stamp)
            rows.append(row)
    except WireError:
        return WireError
    return stamps, np.array(rows, dtype=np.float64).reshape(len(rows), len(CHANNELS))


@given(msgs=messages())
def test_the_chunk_decoder_is_the_message_decoder_bit_for_bit(msgs: list[bytes]) -> None:
    data = b"".join(msgs)
    ends = np.cumsum([len(m) for m in msgs]).astype(np.int64)
    starts = ends - np.array([len(m) for m in msgs], dtype=np.int64)
    want = one_by_one(msgs)
    try:
        stamps, values = decode_chunk(data, starts, ends, JointStateDecoder(), ChannelColumns())
    except WireError:
        assert want is WireError
        return
    assert want is not WireError and not isinstance(want, type)
    assert stamps.tolist() == want[0]
    assert values.view(np.int64).tolist() == want[1].view(np.int64).tolist()  # bits, NaN too
