"""Closed-loop data as CSV: a header row ``t,r,u,y`` (plus ``ru`` for actuator excitation, and
``u_applied``, ``held`` where the plant said what input it applied: see
:class:`~clid_ros.core.closedloop.LoopData`).

Values are written with Python's shortest round-trip representation (``repr(float)``), so a
written file reads back bit for bit. Reading names the file, line and column of every problem;
``nan`` / ``inf`` cells are accepted (the estimators skip and count them), empty or non-numeric
cells are errors.

What a file may hold (one contract, two paths):

- the header is the first CSV row (a UTF-8 byte-order mark before it is ignored); it names at
  least ``t``, ``r``, ``u``, ``y`` (``ru``, ``u_applied``, ``held`` optional), in any order, no
  name twice; other columns are allowed and not read;
- every data row has as many cells as the header; a cell is ``float(cell.strip())`` (so ``nan``,
  ``inf``, ``1e308``, surrounding blanks are fine; a quoted cell is its text without the quotes);
  empty rows and rows of blank cells are skipped (their lines still count);
- line endings ``\\n``, ``\\r\\n`` or ``\\r``; the last line may lack one; the text is UTF-8;
- ``t`` is finite and increases.

Multivariable data (:func:`read_mimo_csv`, :func:`write_mimo_csv`; ``clid identify --algorithm
cl-subspace``): the header names ``t, r1…rm, u1…ul, y1…ym`` (numbered from 1 without gaps, one
setpoint per output), or the SISO ``t, r, u, y`` (``m = l = 1``); the same reader
(``CsvLoopFile(path, mimo=True)``), paths and errors.

Reading is done in chunks of :data:`CHUNK_BYTES` (memory does not grow with the file) by two
paths behind that one contract. The **fast path** hands a chunk of whole lines to numpy's C
``loadtxt`` when the chunk is plain ASCII without quotes, lone ``\\r`` or over-long lines, and
keeps the result only if every line gave one row of the header's width; ``loadtxt`` converts a
field with ``PyOS_string_to_double`` after stripping blanks, the function behind ``float()``, so
the values are the same bits. Any other chunk, or one ``loadtxt`` refuses, goes through the
**precise path** (``csv.reader`` and ``float`` per cell), which names the file, line and column of
the first bad cell; a chunk with a quote hands the rest of the file to it (a quoted cell may
span lines). ``test/test_csvio.py`` pins both paths to each other on generated files.

Why numpy: a 1,000,000-row file (55 MB) reads in 0.88 s (1.1 M rows/s, 3.3× the Python line
parser; ``benchmarks/csv_speed.py``), so reading is no longer what bounds ``clid identify``
(≈8 s of its 9.3 s on that file are start-up and the validation); pandas or pyarrow would read
faster still but would add a large runtime dependency for a stage that is not the bottleneck.
"""

from __future__ import annotations

import csv
import io
import re
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.closedloop import OPTIONAL_COLUMNS, LoopData
from ..core.errors import DataError, ParameterError

REQUIRED = ("t", "r", "u", "y")
OPTIONAL = OPTIONAL_COLUMNS

#: bytes read per chunk (whole lines are parsed; the rest waits for the next chunk)
CHUNK_BYTES = 1 << 22
#: the fast path leaves longer lines to the precise path (``csv``'s default field size limit)
MAX_FAST_LINE = 131072
#: bytes the fast path accepts: printable ASCII without the quote, tab, line ends
_FAST_BYTES = bytes(range(0x20, 0x7F)).replace(b'"', b"") + b"\t\n\r"
_BOM = b"\xef\xbb\xbf"
#: a split point after each ``\r`` that does not start ``\r\n``
_LONE_CR = re.compile(rb"(?<=\r)(?!\n)")


def write_csv(path: str | Path, data: LoopData) -> None:
    cols = data.columns()
    names = list(cols)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(cols[n] for n in names), strict=True):
            w.writerow([repr(float(v)) for v in row])


class _Piece(NamedTuple):
    """Rows parsed from a run of lines: ``vals[i]`` (the wanted columns) read from line
    ``lines[i]``; ``error`` (a :class:`DataError`) stops the file after these rows."""

    vals: NDArray[np.float64]
    lines: NDArray[np.int64]
    error: DataError | None = None


class _UndecodableError(DataError):
    """A line that is not UTF-8 (``reason``: the decoder's message)."""

    def __init__(self, message: str, reason: UnicodeDecodeError) -> None:
        super().__init__(message)
        self.reason = reason


class _Lines:
    """Text lines of a binary stream as ``csv.reader`` wants them (ends kept; ``\\n``, ``\\r\\n``
    and a lone ``\\r`` end a line, as a file opened with ``newline=""``), decoded as UTF-8 one
    line at a time, so that an undecodable byte is a :class:`DataError` naming its own line.
    ``consumed``: bytes handed out so far; ``physical``: lines handed out so far."""

    def __init__(self, fh: IO[bytes], path: Path, first_line: int, *, bom: bool = False):
        self.fh, self.path, self.bom = fh, path, bom
        self.next_line = first_line
        self.consumed = 0

    def __iter__(self) -> Iterator[str]:
        for raw in self.fh:  # split at b"\n"
            for part in _LONE_CR.split(raw) if b"\r" in raw else (raw,):
                if not part:
                    continue
                self.consumed += len(part)
                if self.bom:
                    self.bom = False
                    part = part.removeprefix(_BOM)
                    if not part:
                        continue
                try:
                    text = part.decode("utf-8")
                except UnicodeDecodeError as exc:
                    raise _UndecodableError(
                        f"{self.path} line {self.next_line}: unreadable ({exc})", exc
                    ) from None
                self.next_line += 1
                yield text


class CsvLoopFile:
    """A CSV loop-data file read block by block (:meth:`blocks`): ``has_ru`` is known from the
    header, every block is a :class:`LoopData` of at most ``block_rows`` rows; the same errors
    (file, line, column) as :func:`read_csv`, which is these blocks joined. The file is read in
    chunks of ``chunk_bytes``; ``fast=False`` reads it whole by the precise path, in one stream
    (the reference the fast path is tested against)."""

    def __init__(
        self,
        path: str | Path,
        *,
        block_rows: int = 65536,
        chunk_bytes: int = CHUNK_BYTES,
        fast: bool = True,
        mimo: bool = False,
    ) -> None:
        self.path = Path(path)
        self.block_rows = block_rows
        self.chunk_bytes = chunk_bytes
        self.fast = fast
        self.mimo = mimo
        #: MIMO layout (``mimo=True``): setpoints/outputs ``m`` and inputs ``l``
        self.outputs = self.inputs = 1
        self.names, self.wanted, self._data_offset = self._header()
        self.has_ru = "ru" in self.wanted
        self.rows = 0  # data rows read so far
        self._index = [self.names.index(c) for c in self.wanted]

    @property
    def injection(self) -> str:
        return "actuator" if self.has_ru else "setpoint"

    def _open(self) -> IO[bytes]:
        p = self.path
        if not p.exists():
            raise DataError(f"{p}: no such file")
        try:
            return open(p, "rb")
        except OSError as exc:
            raise DataError(f"{p}: cannot open ({exc.strerror})") from exc

    def _header(self) -> tuple[list[str], list[str], int]:
        """The column names, the wanted ones, and the byte offset where the data rows start."""
        p = self.path
        with self._open() as fh:
            lines = _Lines(fh, p, 1, bom=True)
            try:
                header = next(csv.reader(lines))
            except StopIteration:
                raise DataError(f"{p}: empty file (expected a header row t,r,u,y)") from None
            except csv.Error as exc:
                raise DataError(f"{p} line 1: not a CSV file ({exc})") from exc
            except _UndecodableError as exc:
                raise DataError(f"{p} line 1: not a CSV file ({exc.reason})") from None
            offset = lines.consumed
        names = [h.strip() for h in header]
        if self.mimo:
            return names, self._mimo_columns(names), offset
        missing = [c for c in REQUIRED if c not in names]
        if missing:
            raise DataError(
                f"{p} line 1: missing column(s) {', '.join(missing)} "
                f"(header is {','.join(names)}; expected t,r,u,y[,ru])"
            )
        if len(set(names)) != len(names):
            raise DataError(f"{p} line 1: duplicate column names in {','.join(names)}")
        return names, [c for c in (*REQUIRED, *OPTIONAL) if c in names], offset

    def _mimo_columns(self, names: list[str]) -> list[str]:
        """The wanted columns of a MIMO file, ``t, r1…rm, u1…ul, y1…ym`` (numbered from 1 without
        gaps, ``m`` setpoints as outputs), or of a SISO one, ``t, r, u, y`` (``m = l = 1``)."""
        p = self.path
        if len(set(names)) != len(names):
            raise DataError(f"{p} line 1: duplicate column names in {','.join(names)}")
        expected = "expected t,r1…rm,u1…ul,y1…ym or t,r,u,y"
        if "r1" not in names and "u1" not in names and "y1" not in names:
            missing = [c for c in REQUIRED if c not in names]
            if missing:
                raise DataError(f"{p} line 1: missing column(s) {', '.join(missing)} "
                                f"(header is {','.join(names)}; {expected})")  # fmt: skip
            return list(REQUIRED)
        counts = {}
        for v in ("r", "u", "y"):
            k = 0
            while f"{v}{k + 1}" in names:
                k += 1
            stray = sorted(n for n in names if re.fullmatch(rf"{v}\d+", n) and
                           not 1 <= int(n[1:]) <= k)  # fmt: skip
            if k == 0 or stray or v in names:
                if stray:
                    what = f"{v}{k + 1} is missing before {stray[0]}"
                else:
                    what = f"both {v} and {v}1" if v in names and k else f"no column {v}1"
                raise DataError(f"{p} line 1: {what} (header is {','.join(names)}; {expected})")
            counts[v] = k
        if "t" not in names:
            raise DataError(f"{p} line 1: missing column(s) t (header is {','.join(names)}; "
                            f"{expected})")  # fmt: skip
        if counts["r"] != counts["y"]:
            raise DataError(f"{p} line 1: {counts['r']} setpoint column(s) r1… for "
                            f"{counts['y']} output(s) y1… (one setpoint per output)")  # fmt: skip
        self.outputs, self.inputs = counts["y"], counts["u"]
        return ["t", *(f"{v}{k + 1}" for v in ("r", "u", "y") for k in range(counts[v]))]

    # -- blocks: pieces of parsed rows regrouped into blocks of block_rows -----------------------

    def blocks(self) -> Iterator[LoopData]:
        """The data rows as :class:`LoopData` blocks, in file order."""
        if self.mimo:
            raise DataError(f"{self.path}: a MIMO layout is read by rows(), not blocks()")
        return self._blocks(self._block)

    def row_blocks(self) -> Iterator[NDArray[np.float64]]:
        """The data rows as arrays of the :attr:`wanted` columns (``t`` checked as in
        :meth:`blocks`), in file order: the MIMO reader's blocks."""
        return self._blocks(self._rows)

    def _blocks(self, make: Any) -> Iterator[Any]:
        self.rows = 0
        k = len(self.wanted)
        vals = np.empty((0, k))
        lines = np.empty(0, dtype=np.int64)
        t_prev: float | None = None
        for piece in self._pieces():
            if len(piece.vals):
                vals = np.concatenate([vals, piece.vals]) if len(vals) else piece.vals
                lines = np.concatenate([lines, piece.lines]) if len(lines) else piece.lines
            while len(vals) >= self.block_rows:
                n = self.block_rows
                yield make(vals[:n], lines[:n], t_prev)
                t_prev = float(vals[n - 1, 0])
                vals, lines = vals[n:], lines[n:]
            if piece.error is not None:
                raise piece.error
        if len(vals):
            yield make(vals, lines, t_prev)
        if self.rows == 0:
            raise DataError(f"{self.path}: no data rows after the header")

    def _pieces(self) -> Iterator[_Piece]:
        """Parsed rows chunk by chunk: whole lines of :data:`CHUNK_BYTES`, by the fast path
        when it takes the chunk, else by the precise one."""
        with self._open() as fh:
            pos = self._data_offset  # of the next chunk
            fh.seek(pos)
            line = 2
            if not self.fast:
                yield from self._precise(fh, line)
                return
            rest = b""
            while True:
                buf = fh.read(self.chunk_bytes)
                data = rest + buf if rest else buf
                if not data:
                    return
                if buf:
                    cut = _cut(data)
                    if cut == 0:  # no whole line yet
                        rest = data
                        continue
                    chunk, rest = data[:cut], data[cut:]
                else:
                    chunk, rest = data, b""
                if b'"' in chunk:  # quoted cells may span chunks: precise to the end
                    fh.seek(pos)
                    yield from self._precise(fh, line)
                    return
                fast = self._fast(chunk, line)
                if fast is None:
                    pieces = list(self._precise(io.BytesIO(chunk), line))
                    yield from pieces
                    if pieces and pieces[-1].error is not None:
                        return
                    line += _count_lines(chunk)
                else:
                    yield fast[0]
                    line += fast[1]
                pos += len(chunk)

    def _fast(self, chunk: bytes, line: int) -> tuple[_Piece, int] | None:
        """The chunk's rows by numpy's ``loadtxt`` and its number of lines, or None when the
        chunk is not plain (see the module docstring) or ``loadtxt`` refuses it."""
        if chunk.translate(None, _FAST_BYTES):  # a byte outside the plain set
            return None
        u = np.frombuffer(chunk, dtype=np.uint8)
        ends = np.flatnonzero(u == 0x0A)
        if b"\r" in chunk:  # loadtxt reads \r\n; a lone \r (a line end for csv) is left out
            cr = np.flatnonzero(u == 0x0D)
            if cr[-1] == u.size - 1 or not np.all(u[cr + 1] == 0x0A):
                return None
        closed = chunk.endswith(b"\n")
        stops = ends if closed else np.append(ends, u.size)
        n = stops.size
        if n == 0 or int(np.max(np.diff(stops, prepend=-1))) > MAX_FAST_LINE:
            return None
        ncol = len(self.names)
        cols = sorted(self._index)
        every = cols == list(range(ncol))
        if not every:  # loadtxt with usecols does not check the width: count the commas
            commas = np.flatnonzero(u == 0x2C)
            per_line = np.diff(np.searchsorted(commas, stops), prepend=0)
            if not np.all(per_line == ncol - 1):
                return None
        try:
            with warnings.catch_warnings():  # "input contained no data": only blank lines
                warnings.simplefilter("error")
                arr = np.loadtxt(chunk.decode("ascii").splitlines(), delimiter=",",
                                 comments=None, quotechar=None, dtype=np.float64, ndmin=2,
                                 usecols=None if every else cols)  # fmt: skip
        except (ValueError, UserWarning):
            return None
        if arr.shape[0] != n or arr.shape[1] != len(cols):  # a blank line was skipped
            return None
        order = [cols.index(i) for i in self._index]
        vals = arr if order == list(range(len(order))) else np.ascontiguousarray(arr[:, order])
        return _Piece(vals, np.arange(line, line + n)), n

    def _precise(self, fh: IO[bytes], first_line: int) -> Iterator[_Piece]:
        """Rows by ``csv.reader`` and ``float`` per cell from ``fh``'s position to its end
        (line numbers: csv rows from ``first_line``); the first bad cell ends the pieces with
        its error."""
        p, ncol = self.path, len(self.names)
        wanted = list(zip(self.wanted, self._index, strict=True))
        rows: list[list[float]] = []
        lines: list[int] = []

        def piece(error: DataError | None = None) -> _Piece:
            vals = np.asarray(rows, dtype=np.float64).reshape(len(rows), len(wanted))
            return _Piece(vals, np.asarray(lines, dtype=np.int64), error)

        line = first_line - 1
        reader: Iterable[list[str]] = csv.reader(_Lines(fh, p, first_line))
        try:
            for line, row in enumerate(reader, start=first_line):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != ncol:
                    raise DataError(f"{p} line {line}: {len(row)} cells, the header has {ncol}")
                vals = []
                for c, i in wanted:
                    cell = row[i].strip()
                    try:
                        vals.append(float(cell))
                    except ValueError:
                        raise DataError(
                            f"{p} line {line}: column '{c}': {cell!r} is not a number"
                        ) from None
                rows.append(vals)
                lines.append(line)
                if len(rows) >= self.block_rows:
                    yield piece()
                    rows, lines = [], []
        except DataError as exc:
            yield piece(exc)
            return
        except csv.Error as exc:
            yield piece(DataError(f"{p} line {line + 1}: unreadable ({exc})"))
            return
        if rows:
            yield piece()

    def _block(
        self, vals: NDArray[np.float64], lines: NDArray[np.int64], t_prev: float | None
    ) -> LoopData:
        """Rows (read from ``lines``) → LoopData, after :meth:`_rows`' checks of the time
        column."""
        vals = self._rows(vals, lines, t_prev)
        cols = {c: vals[:, i].copy() for i, c in enumerate(self.wanted)}
        return LoopData(t=cols["t"], r=cols["r"], u=cols["u"], y=cols["y"], ru=cols.get("ru"),
                        u_applied=cols.get("u_applied"), held=cols.get("held"))  # fmt: skip

    def _rows(
        self, vals: NDArray[np.float64], lines: NDArray[np.int64], t_prev: float | None
    ) -> NDArray[np.float64]:
        """Rows (read from ``lines``) → the same array, checking the time column (the first
        wanted one): finite, and increasing, also across blocks (``t_prev``: the last time of
        the previous block)."""
        p = self.path
        t = vals[:, 0]
        self.rows += len(vals)
        bad_t = np.flatnonzero(~np.isfinite(t))
        if bad_t.size:
            raise DataError(f"{p} line {lines[int(bad_t[0])]}: column 't' must be finite")
        back = np.flatnonzero(np.diff(t) <= 0)
        if t_prev is not None and not t[0] > t_prev:
            k, before = 0, t_prev
        elif back.size:
            k = int(back[0]) + 1
            before = float(t[k - 1])
        else:
            return vals
        raise DataError(
            f"{p} line {lines[k]}: time stamps must increase (t = {float(t[k])!r} after {before!r})"
        )


def _cut(data: bytes) -> int:
    """Length of the whole lines at the start of ``data`` (0: none): after its last ``\\n``,
    or after a later ``\\r`` that is not the last byte (a ``\\n`` may follow it unseen)."""
    return max(data.rfind(b"\n"), data.rfind(b"\r", 0, len(data) - 1)) + 1


def _count_lines(chunk: bytes) -> int:
    """Lines in a chunk (``\\n``, ``\\r\\n``, lone ``\\r``; an unterminated last line counts)."""
    ends = chunk.count(b"\n") + chunk.count(b"\r") - chunk.count(b"\r\n")
    return ends + (0 if chunk.endswith((b"\n", b"\r")) else 1)


def read_csv(path: str | Path) -> LoopData:
    """Read loop data; raises :class:`DataError` naming the file, line and column on bad input."""
    return LoopData.concat(list(CsvLoopFile(path).blocks()))


class MimoLoopData(NamedTuple):
    """Multivariable closed-loop data: ``t`` ``(N,)``, setpoints ``r`` ``(N, m)``, inputs ``u``
    ``(N, l)``, outputs ``y`` ``(N, m)``."""

    t: NDArray[np.float64]
    r: NDArray[np.float64]
    u: NDArray[np.float64]
    y: NDArray[np.float64]


def read_mimo_csv(path: str | Path) -> MimoLoopData:
    """Read ``t, r1…rm, u1…ul, y1…ym`` (or the SISO ``t, r, u, y``: ``m = l = 1``) by the same
    chunked reader as :func:`read_csv` (fast and precise paths, the same errors naming the file,
    line and column)."""
    f = CsvLoopFile(path, mimo=True)
    parts = list(f.row_blocks())
    vals = np.concatenate(parts) if len(parts) > 1 else parts[0]
    m, l = f.outputs, f.inputs
    cols = np.ascontiguousarray
    return MimoLoopData(t=cols(vals[:, 0]), r=cols(vals[:, 1 : 1 + m]),
                        u=cols(vals[:, 1 + m : 1 + m + l]),
                        y=cols(vals[:, 1 + m + l : 1 + 2 * m + l]))  # fmt: skip


def write_mimo_csv(
    path: str | Path, t: ArrayLike, r: ArrayLike, u: ArrayLike, y: ArrayLike
) -> None:
    """Write ``t`` ``(N,)``, ``r`` ``(N, m)``, ``u`` ``(N, l)``, ``y`` ``(N, m)`` (1-D ``r``,
    ``u``, ``y``: one column) as ``t, r1…rm, u1…ul, y1…ym``, values as ``repr(float)``: read
    back bit for bit by :func:`read_mimo_csv`."""
    tt = np.asarray(t, dtype=np.float64)
    if tt.ndim != 1:
        raise ParameterError(f"t: expected a 1-D array (N,), got shape {tt.shape}")
    n = tt.size
    arrays = {}
    for name, x in (("r", r), ("u", u), ("y", y)):
        a = np.asarray(x, dtype=np.float64)
        a = a.reshape(-1, 1) if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[0] != n or a.shape[1] < 1:
            raise ParameterError(f"{name}: expected shape ({n}, k) to match t, got {a.shape}")
        arrays[name] = a
    if arrays["r"].shape[1] != arrays["y"].shape[1]:
        raise ParameterError(f"r: {arrays['r'].shape[1]} setpoint column(s) for "
                             f"{arrays['y'].shape[1]} output(s) y")  # fmt: skip
    names = ["t"] + [f"{v}{k + 1}" for v in ("r", "u", "y") for k in range(arrays[v].shape[1])]
    table = np.column_stack([tt, arrays["r"], arrays["u"], arrays["y"]])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in table.tolist():
            w.writerow([repr(float(v)) for v in row])


class CsvSource:
    """A CSV file as a :class:`~clid_ros.core.identification.LoopSource`: each pass reads the
    file block by block (consecutive samples: no alignment)."""

    kinds = ("y", "u")

    def __init__(self, path: str | Path, *, block_rows: int = 65536) -> None:
        self.file = CsvLoopFile(path, block_rows=block_rows)
        self.sample_time = 1.0  # rows are consecutive samples: the period plays no part

    @property
    def injection(self) -> str:
        return self.file.injection

    @property
    def has_actuator_excitation(self) -> bool:
        return self.file.has_ru

    recorded_rst = None

    @property
    def head_meta(self) -> dict[str, object]:
        return {}

    def feed(self, ident: Any) -> None:
        from ..core.identification import feed_loop_data

        for block in self.file.blocks():
            feed_loop_data(ident, block)

    def meta(self) -> dict[str, object]:
        return {}

    def load(self) -> tuple[LoopData, dict[str, object]]:
        return read_csv(self.file.path), {}
