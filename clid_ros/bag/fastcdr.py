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


def _rows(arr: NDArray[np.uint8], start: NDArray[np.int64], width: int) -> NDArray[np.uint8]:
    """``arr[start[i] : start[i] + width]`` as the rows of a matrix: strided views over the runs
    of equally spaced rows (a recording's loop messages within a chunk), joined."""
    n = int(start.size)
    if n == 1:
        return arr[int(start[0]) : int(start[0]) + width][None, :]
    step = np.diff(start)
    cut = np.flatnonzero(step[1:] != step[:-1]) + 1  # a run of equal steps ends at each cut
    if cut.size > max(16, n // 64):  # irregular: gather
        return arr[start[:, None] + np.arange(width)]
    parts = []
    for a, b in zip([0, *(cut + 1).tolist()], [*(cut + 1).tolist(), n], strict=True):
        s0 = int(start[a])
        if b - a == 1 or s0 + width > arr.size or int(start[b - 1]) + width > arr.size:
            parts.append(arr[start[a:b, None] + np.arange(width)])
            continue
        parts.append(np.lib.stride_tricks.as_strided(arr[s0:], shape=(b - a, width),
                                                     strides=(int(step[a]), 1),
                                                     writeable=False))  # fmt: skip
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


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
    rounds = 0
    while True:
        layouts = decoder.layouts
        pending = np.flatnonzero(todo)
        sizes = np.unique(length[pending])
        for size in sizes.tolist():  # a layout's messages share their length, usually
            group = pending if sizes.size == 1 else pending[length[pending] == size]
            fits = [lay for lay in layouts if lay[1] + lay[3].size <= size]
            if size < 4 or not fits:
                continue
            sub = _rows(arr, start[group], max(off + st.size for _, off, _, st in fits))
            free = (sub[:, :4] == _CDR_LE).all(axis=1)
            for key, off, names, st in fits:  # the decoder's order: the first match wins
                ok = free.copy()
                for o, b in key:
                    if not ok.any():
                        break
                    ok &= (sub[:, o : o + len(b)] == np.frombuffer(b, dtype=np.uint8)).all(axis=1)
                hit = np.flatnonzero(ok)
                if hit.size == 0:
                    continue
                free[hit] = False
                rows = group[hit]
                todo[rows] = False
                part = sub[hit]
                sec = np.ascontiguousarray(part[:, 4:8]).view("<i4")[:, 0].astype(np.int64)
                nsec = np.ascontiguousarray(part[:, 8:12]).view("<u4")[:, 0].astype(np.int64)
                stamps[rows] = sec * 1_000_000_000 + nsec
                k = st.size // 8
                if k:
                    vals = np.ascontiguousarray(part[:, off : off + 8 * k]).view("<f8")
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
