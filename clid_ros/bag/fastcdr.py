"""The JointState messages of a whole chunk decoded at once: numpy over the chunk's bytes.

:class:`~clid_ros.wire.JointStateDecoder` reads a message whose bytes agree with a known layout
(frame_id, names, position count at fixed offsets; padding not compared) with one
``struct.unpack_from`` (≈1 µs); a recording at 1 kHz has millions of them, all of two or three
layouts. :func:`decode_chunk` does the same test and the same read for every message of a chunk
as array operations: each of the decoder's layouts, in the decoder's order, claims the messages
not yet claimed whose bytes agree with it (the first match wins, as in ``decode``); the first
message no layout claims goes through ``decoder.decode`` itself (which may learn its layout),
and the rest is tried again. The result is the decoder's, bit for bit
(``test/test_fast_cdr.py`` pins the two on hypothesis-generated messages).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..core.alignment import CHANNELS
from ..wire import JointStateDecoder
from .errors import BagError

_CDR_LE = np.frombuffer(b"\x00\x01\x00\x00", dtype=np.uint8)
#: after this many messages taken one by one in a chunk, the rest of it is decoded one by one
MAX_SLOW_ROUNDS = 64
MAX_LAYOUTS = 4096


class ChannelColumns:
    """Names and value count of a message → ``[(CHANNELS index, value index)]``: the value of
    a repeated name is its last one, a name without a value is missing (``dict(zip(names,
    values))``)."""

    def __init__(self) -> None:
        self._cols: dict[tuple[tuple[str, ...], int], list[tuple[int, int]]] = {}

    def __call__(self, names: tuple[str, ...], n: int) -> list[tuple[int, int]]:
        key = (names, n)
        cols = self._cols.get(key)
        if cols is None:
            if len(self._cols) >= MAX_LAYOUTS:
                raise BagError("more than 4096 different channel layouts on the loop topics")
            pos = dict(zip(names, range(n), strict=False))
            cols = self._cols[key] = [(CHANNELS.index(c), pos[c]) for c in CHANNELS if c in pos]
        return cols


def decode_chunk(
    buf: bytes,
    start: NDArray[np.int64],
    end: NDArray[np.int64],
    decoder: JointStateDecoder,
    columns: ChannelColumns,
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``(stamps [ns], values over CHANNELS, NaN where none)`` of the JointState messages
    ``buf[start[i]:end[i]]``, as ``decoder.decode`` gives them one by one (and raising its
    :class:`~clid_ros.wire.WireError` for the first corrupt one)."""
    n = int(start.size)
    stamps = np.zeros(n, dtype=np.int64)
    values = np.full((n, len(CHANNELS)), math.nan)
    if n == 0:
        return stamps, values
    arr = np.frombuffer(buf, dtype=np.uint8)
    length = end - start
    todo = np.ones(n, dtype=bool)
    width = 0
    mat: NDArray[np.uint8] | None = None
    cdr = np.zeros(n, dtype=bool)
    rounds = 0
    while True:
        layouts = decoder._layouts
        need = max((off + st.size for _, off, _, st in layouts), default=0)
        if need > width:  # the bytes every layout looks at, one row per message
            width = need
            idx = np.minimum(start[:, None] + np.arange(width), max(arr.size - 1, 0))
            mat = arr[idx]
            cdr = (mat[:, :4] == _CDR_LE).all(axis=1) if width >= 4 else np.zeros(n, bool)
        for key, off, names, st in layouts:
            if not todo.any():
                break
            assert mat is not None
            ok = todo & cdr & (length >= off + st.size)
            for o, b in key:
                if not ok.any():
                    break
                ok &= (mat[:, o : o + len(b)] == np.frombuffer(b, dtype=np.uint8)).all(axis=1)
            rows = np.flatnonzero(ok)
            if rows.size == 0:
                continue
            todo[rows] = False
            sub = mat[rows]
            sec = np.ascontiguousarray(sub[:, 4:8]).view("<i4")[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(sub[:, 8:12]).view("<u4")[:, 0].astype(np.int64)
            stamps[rows] = sec * 1_000_000_000 + nsec
            k = st.size // 8
            if k:
                vals = np.ascontiguousarray(sub[:, off : off + 8 * k]).view("<f8")
                for col, p in columns(names, k):
                    values[rows, col] = vals[:, p]
        left = np.flatnonzero(todo)
        if left.size == 0:
            return stamps, values
        rounds += 1
        one_by_one = left if rounds > MAX_SLOW_ROUNDS else left[:1]
        for i in one_by_one.tolist():
            stamp, names_i, vals_i = decoder.decode(buf[start[i] : end[i]])
            stamps[i] = stamp
            for col, p in columns(names_i, len(vals_i)):
                values[i, col] = vals_i[p]
            todo[i] = False
