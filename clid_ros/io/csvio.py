"""Closed-loop data as CSV: a header row ``t,r,u,y`` (plus ``ru`` for actuator excitation).

Values are written with Python's shortest round-trip representation (``repr(float)``), so a
written file reads back bit for bit. Reading names the file, line and column of every problem;
``nan`` / ``inf`` cells are accepted (the estimators skip and count them), empty or non-numeric
cells are errors.
"""

from __future__ import annotations

import csv
from pathlib import Path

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


def read_csv(path: str | Path) -> LoopData:
    """Read loop data; raises :class:`DataError` naming the file, line and column on bad input."""
    p = Path(path)
    if not p.exists():
        raise DataError(f"{p}: no such file")
    try:
        fh = open(p, newline="")  # noqa: SIM115 - closed by the with-block below
    except OSError as exc:
        raise DataError(f"{p}: cannot open ({exc.strerror})") from exc
    with fh:
        reader = csv.reader(fh)
        try:
            header = next(reader)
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
        wanted = [c for c in (*REQUIRED, *OPTIONAL) if c in names]
        index = {c: names.index(c) for c in wanted}
        rows: list[list[float]] = []
        line = 1
        try:
            for line, row in enumerate(reader, start=2):
                if not row or all(not c.strip() for c in row):
                    continue
                if len(row) != len(names):
                    raise DataError(
                        f"{p} line {line}: {len(row)} cells, the header has {len(names)}"
                    )
                vals = []
                for c in wanted:
                    cell = row[index[c]].strip()
                    try:
                        vals.append(float(cell))
                    except ValueError:
                        raise DataError(
                            f"{p} line {line}: column '{c}': {cell!r} is not a number"
                        ) from None
                rows.append(vals)
        except (csv.Error, UnicodeDecodeError) as exc:
            raise DataError(f"{p} line {line}: unreadable ({exc})") from exc
    if not rows:
        raise DataError(f"{p}: no data rows after the header")
    arr = np.asarray(rows, dtype=float)
    cols = {c: arr[:, i].copy() for i, c in enumerate(wanted)}
    t = cols["t"]
    bad_t = np.flatnonzero(~np.isfinite(t))
    if bad_t.size:
        raise DataError(f"{p} line {int(bad_t[0]) + 2}: column 't' must be finite")
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        k = int(back[0]) + 1
        raise DataError(
            f"{p} line {k + 2}: time stamps must increase (t = {t[k]!r} after {t[k - 1]!r})"
        )
    return LoopData(t=t, r=cols["r"], u=cols["u"], y=cols["y"], ru=cols.get("ru"))
