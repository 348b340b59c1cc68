"""Closed-loop data as CSV: a header row ``t,r,u,y`` (plus ``ru`` for actuator excitation).

Values are written with Python's shortest round-trip representation (``repr(float)``), so a
written file reads back bit for bit. Reading names the file, line and column of every problem;
``nan`` / ``inf`` cells are accepted (the estimators skip and count them), empty or non-numeric
cells are errors.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..core.closedloop import LoopData
from ..core.errors import DataError

REQUIRED = ("t", "r", "u", "y")
OPTIONAL = ("ru",)


def write_csv(path: str | Path, data: LoopData) -> None:
    cols = data.columns()
    names = list(cols)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in zip(*(cols[n] for n in names), strict=True):
            w.writerow([repr(float(v)) for v in row])


class CsvLoopFile:
    """A CSV loop-data file read block by block (:meth:`blocks`): ``has_ru`` is known from the
    header, every block is a :class:`LoopData` of at most ``block_rows`` rows; the same errors
    (file, line, column) as :func:`read_csv`, which is these blocks joined."""

    def __init__(self, path: str | Path, *, block_rows: int = 65536) -> None:
        self.path = Path(path)
        self.block_rows = block_rows
        self.names, self.wanted = self._header()
        self.has_ru = "ru" in self.wanted
        self.rows = 0  # data rows read so far

    @property
    def injection(self) -> str:
        return "actuator" if self.has_ru else "setpoint"

    def _open(self) -> TextIO:
        p = self.path
        if not p.exists():
            raise DataError(f"{p}: no such file")
        try:
            return open(p, newline="")
        except OSError as exc:
            raise DataError(f"{p}: cannot open ({exc.strerror})") from exc

    def _header(self) -> tuple[list[str], list[str]]:
        p = self.path
        with self._open() as fh:
            try:
                header = next(csv.reader(fh))
            except StopIteration:
                raise DataError(f"{p}: empty file (expected a header row t,r,u,y)") from None
            except (csv.Error, UnicodeDecodeError) as exc:
                raise DataError(f"{p} line 1: not a CSV file ({exc})") from exc
        names = [h.strip() for h in header]
        missing = [c for c in REQUIRED if c not in names]
        if missing:
            raise DataError(
                f"{p} line 1: missing column(s) {', '.join(missing)} "
                f"(header is {','.join(names)}; expected t,r,u,y[,ru])"
            )
        if len(set(names)) != len(names):
            raise DataError(f"{p} line 1: duplicate column names in {','.join(names)}")
        return names, [c for c in (*REQUIRED, *OPTIONAL) if c in names]

    def blocks(self) -> Iterator[LoopData]:
        """The data rows as :class:`LoopData` blocks, in file order."""
        p = self.path
        names, wanted = self.names, self.wanted
        index = [names.index(c) for c in wanted]
        self.rows = 0
        t_prev: float | None = None
        with self._open() as fh:
            reader = csv.reader(fh)
            line = 1
            try:
                next(reader)
                rows: list[list[float]] = []
                lines: list[int] = []
                for line, row in enumerate(reader, start=2):
                    if not row or all(not c.strip() for c in row):
                        continue
                    if len(row) != len(names):
                        raise DataError(
                            f"{p} line {line}: {len(row)} cells, the header has {len(names)}"
                        )
                    vals = []
                    for c, i in zip(wanted, index, strict=True):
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
                        yield self._block(rows, lines, t_prev)
                        t_prev = rows[-1][0]
                        rows, lines = [], []
            except (csv.Error, UnicodeDecodeError) as exc:
                raise DataError(f"{p} line {line}: unreadable ({exc})") from exc
            if rows:
                yield self._block(rows, lines, t_prev)
        if self.rows == 0:
            raise DataError(f"{p}: no data rows after the header")

    def _block(self, rows: list[list[float]], lines: list[int], t_prev: float | None) -> LoopData:
        """Rows (read from ``lines``) → LoopData, checking the time column: finite, and
        increasing, also across blocks (``t_prev``: the last time of the previous block)."""
        p = self.path
        arr = np.asarray(rows, dtype=float)
        cols = {c: arr[:, i].copy() for i, c in enumerate(self.wanted)}
        t = cols["t"]
        self.rows += len(rows)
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
            return LoopData(t=t, r=cols["r"], u=cols["u"], y=cols["y"], ru=cols.get("ru"))
        raise DataError(
            f"{p} line {lines[k]}: time stamps must increase (t = {float(t[k])!r} after {before!r})"
        )


def read_csv(path: str | Path) -> LoopData:
    """Read loop data; raises :class:`DataError` naming the file, line and column on bad input."""
    return LoopData.concat(list(CsvLoopFile(path).blocks()))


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
