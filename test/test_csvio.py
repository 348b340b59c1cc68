"""CSV loop data (clid_ros.io.csvio): the fast (numpy ``loadtxt``) and the precise (``csv``)
paths pinned to each other, today's error messages, bounded memory, and ``clid identify`` of
generated files (a result or a one-line error naming the file, never a traceback)."""

from __future__ import annotations

import json
import math
import struct
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clid_ros.cli import main as clid_main
from clid_ros.core.closedloop import LoopData
from clid_ros.core.errors import DataError
from clid_ros.io.csvio import CsvLoopFile, read_csv, write_csv


def outcome(path: Path, **kw: Any) -> tuple[Any, ...]:
    """What reading ``path`` gives: the columns' bytes and the block lengths, or the error."""
    f = CsvLoopFile(path, **kw)
    try:
        blocks = list(f.blocks())
    except DataError as exc:
        return ("error", str(exc))
    d = LoopData.concat(blocks)
    cols = tuple(np.asarray(c).tobytes() for c in (d.t, d.r, d.u, d.y))
    return ("data", f.wanted, cols, None if d.ru is None else d.ru.tobytes(),
            [len(b) for b in blocks])  # fmt: skip


def write(tmp_path: Path, content: bytes | str, name: str = "x.csv") -> Path:
    p = tmp_path / name
    p.write_bytes(content.encode() if isinstance(content, str) else content)
    return p


# -- today's contract, case by case ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("t,r,u,y\n1,2,3,4\n2,3,4\n", "line 3: 3 cells, the header has 4"),
        ("t,x,r,u,y\n1,2,3,4,5\n2,3,4,5\n", "line 3: 4 cells, the header has 5"),
        ("t,r,u,y\n1,,3,4\n", "line 2: column 'r': '' is not a number"),
        ("t,r,u,y\n1,2,3,4\n2,zz,3,4\n", "line 3: column 'r': 'zz' is not a number"),
        ("t,r,u,y\n1,2,3,4\n\n\n2,3, ,5\n", "line 5: column 'u': '' is not a number"),
        ("t,r,u,y\n1,2,3,4\nnan,2,3,4\n", "line 3: column 't' must be finite"),
        ("t,r,u,y\n1,2,3,4\n0.5,2,3,4\n", "line 3: time stamps must increase (t = 0.5 after 1.0)"),
        ("t,r,u,y\n\n", ": no data rows after the header"),
        ("", ": empty file (expected a header row t,r,u,y)"),
        ("t,r,u,y,t\n1,2,3,4,5\n", "line 1: duplicate column names in t,r,u,y,t"),
        ("t,r,u\n1,2,3\n", "line 1: missing column(s) y (header is t,r,u; expected t,r,u,y[,ru])"),
        ("t,r,u,y\n1,2,3,é4\n", "line 2: column 'y': 'é4' is not a number"),
        ("t,r,u,y\n1,2,3,4\x00\n", "line 2: column 'y': '4\\x00' is not a number"),
        ('t,r,u,y\n1,"2,5",3,4\n', "line 2: column 'r': '2,5' is not a number"),
    ],
)
def test_bad_file_error_names_file_line_and_column(
    tmp_path: Path, content: str, message: str
) -> None:
    p = write(tmp_path, content)
    for fast in (True, False):
        with pytest.raises(DataError) as err:
            list(CsvLoopFile(p, fast=fast).blocks())
        assert str(err.value) == f"{p}{'' if message.startswith(':') else ' '}{message}"


def test_accepted_shapes_read_as_today(tmp_path: Path) -> None:
    """Column order, extra columns (not read, may hold text), ``ru``, blank lines, CRLF or CR
    line ends, blanks around cells, quoted cells, nan/inf/huge cells, no final newline."""
    want = {"t": [1.0, 2.0], "r": [2.0, math.nan], "u": [-math.inf, 3.0], "y": [1e308, 4.0],
            "ru": [0.5, -0.5]}  # fmt: skip
    files = [
        "y,note,u,ru,r,t\n1e308,abc,-inf,0.5,2,1\n\n4, ,3,-0.5,nan,2",
        "t,r,u,y,ru\r\n1,2,-inf,1e308,0.5\r\n ,,, ,\r\n2,NaN,3,4,-0.5\r\n",
        "t,r,u,y,ru\r1,2,-Infinity,1e308,0.5\r2,nan,3,4,-0.5\r",
        't,r,u,y,"ru"\n 1 ,"2",-inf\t,1e308,0.5\n2,+nan,"3\n",4,-0.5\n',
    ]
    for i, content in enumerate(files):
        d = read_csv(write(tmp_path, content, f"{i}.csv"))
        for c, v in want.items():
            np.testing.assert_array_equal(getattr(d, c), v, err_msg=f"file {i} column {c}")


def test_utf8_bom_accepted(tmp_path: Path) -> None:
    """Finding (issue 11): a CSV with a UTF-8 BOM was refused (``missing column(s) t``)."""
    p = write(tmp_path, b"\xef\xbb\xbft,r,u,y\r\n1,2,3,4\r\n2,3,4,5\r\n")
    d = read_csv(p)
    np.testing.assert_array_equal(d.t, [1.0, 2.0])
    np.testing.assert_array_equal(d.y, [4.0, 5.0])


def test_undecodable_byte_names_its_line(tmp_path: Path) -> None:
    """A byte that is not UTF-8 is named on its own line (was: the line of the 8 KB buffer the
    decoder read, e.g. ``line 1: not a CSV file`` for a bad byte on line 2)."""
    p = write(tmp_path, b"t,r,u,y\n1,2,3,4\n2,3,\xe9,5\n")
    for fast in (True, False):
        with pytest.raises(DataError, match=r"x\.csv line 3: unreadable \('utf-8' codec"):
            list(CsvLoopFile(p, fast=fast).blocks())


def test_round_trip_bit_for_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n = 5000
    special = [math.nan, math.inf, -math.inf, 1e308, -0.0, 5e-324, 2.2250738585072014e-308]
    cols = {c: rng.standard_normal(n) * 10.0 ** rng.integers(-300, 300, n) for c in "ruy"}
    cols["y"][: len(special)] = special
    d = LoopData(t=np.arange(n) * 1e-3, **cols, ru=rng.standard_normal(n))
    p = tmp_path / "rt.csv"
    write_csv(p, d)
    back = read_csv(p)
    for c in ("t", "r", "u", "y", "ru"):
        assert getattr(back, c).tobytes() == getattr(d, c).tobytes(), c


def test_plain_file_takes_the_fast_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A file as ``clid simulate`` writes it never reaches the precise path (or the speed-up
    would be lost without a failing test); a chunk with a bad cell does."""
    d = LoopData(t=np.arange(3000.0), r=np.ones(3000), u=np.zeros(3000), y=np.full(3000, 0.1))
    p = tmp_path / "plain.csv"
    write_csv(p, d)
    calls: list[int] = []
    precise = CsvLoopFile._precise

    def counted(self: CsvLoopFile, fh: Any, first_line: int) -> Any:
        calls.append(first_line)
        return precise(self, fh, first_line)

    monkeypatch.setattr(CsvLoopFile, "_precise", counted)
    assert len(list(CsvLoopFile(p, chunk_bytes=4096, block_rows=1000).blocks())) == 3
    assert calls == []
    p.write_bytes(p.read_bytes().replace(b"\r\n1500.0,", b"\r\n1500.0,x", 1))
    with pytest.raises(DataError, match=r"line 1502: column 'r': 'x1\.0' is not a number"):
        list(CsvLoopFile(p, chunk_bytes=4096, block_rows=1000).blocks())
    assert len(calls) == 1


def test_memory_does_not_grow_with_the_file(tmp_path: Path) -> None:
    """Blocks are read chunk by chunk: the peak of Python allocations while reading a
    200,000-row file (≈ 11 MB, 6.4 MB of values) stays near one chunk and one block."""
    n = 200_000
    d = LoopData(t=np.arange(n) * 1e-3, r=np.sin(np.arange(n)), u=np.cos(np.arange(n)),
                 y=np.arange(n) / 7.0)  # fmt: skip
    p = tmp_path / "long.csv"
    write_csv(p, d)
    f = CsvLoopFile(p, block_rows=4096, chunk_bytes=1 << 18)
    tracemalloc.start()
    rows = 0
    for block in f.blocks():
        rows += len(block)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert rows == n
    assert peak < 4 << 20, peak  # a chunk (0.25 MB, its text and its values) and two blocks


# -- generated files: fast path == precise path; clid identify never a traceback -----------------

SPECIAL_NUMBERS = ("nan", "NaN", "-nan", "+inf", "-Infinity", "1e308", "-1e308", "1e400",
                   "5e-324", ".5", "5.", "-0", "1E5", "0x10", "1_0", "1e", ".")  # fmt: skip
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(SPECIAL_NUMBERS),
)
CELLS = st.one_of(
    NUMBERS,
    NUMBERS.map(lambda s: f" {s}\t"),
    NUMBERS.map(lambda s: f'"{s}"'),
    st.sampled_from(["", " ", "abc", '"', '"1\n2"', '"a""b"', "é", "\u0664", "1,5", "\x00"]),
    st.text(max_size=4),
)
NAMES = st.lists(
    st.sampled_from(["t", "r", "u", "y", "ru", "x", "", " t", '"y"', "note", "\ufefft"]),
    min_size=0, max_size=7,
)  # fmt: skip
ENDS = st.sampled_from(["\n", "\r\n", "\r"])


@st.composite
def csv_files(draw: st.DrawFn) -> bytes:
    """A CSV loop-data file: usually a well-formed header and rows (t increasing) with some
    cells replaced; sometimes missing, extra or duplicate columns, ragged rows, blank lines,
    a BOM, mixed line ends, a truncated last line, a stray non-UTF-8 byte."""
    if draw(st.booleans()):
        names = draw(st.permutations(["t", "r", "u", "y", *draw(st.sampled_from(
            [[], ["ru"], ["x"], ["ru", "note"]]))]))  # fmt: skip
    else:
        names = draw(NAMES)
    end = draw(ENDS)
    mixed = draw(st.booleans()) and draw(st.booleans())
    lines = [",".join(names)]
    for k in range(draw(st.integers(0, 40))):
        row = [repr(float(k)) if n == "t" else repr(draw(st.floats(-10, 10))) for n in names]
        if draw(st.integers(0, 9)) == 0 and row:
            row[draw(st.integers(0, len(row) - 1))] = draw(CELLS)
        if draw(st.integers(0, 19)) == 0:
            row = row[:-1] if draw(st.booleans()) else [*row, draw(CELLS)]
        if draw(st.integers(0, 19)) == 0:
            lines.append(draw(st.sampled_from(["", " ", ",,,", " , , ,"])))
        lines.append(",".join(row))
    text = "".join(line + (draw(ENDS) if mixed else end) for line in lines)
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]  # a truncated last line
    data = text.encode("utf-8")
    if draw(st.integers(0, 9)) == 0:
        data = b"\xef\xbb\xbf" + data
    if draw(st.integers(0, 19)) == 0 and data:
        i = draw(st.integers(0, len(data) - 1))
        data = data[:i] + b"\xff" + data[i:]
    return data


@pytest.mark.property
@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=csv_files(), chunk=st.integers(1, 300), block_rows=st.integers(1, 12))
def test_fast_path_equals_precise_path(
    tmp_path: Path, content: bytes, chunk: int, block_rows: int
) -> None:
    """The same arrays bit for bit in the same blocks, or the same error message, whatever the
    chunk size (the fast path on chunks of ``chunk`` bytes, the precise one in one stream)."""
    p = write(tmp_path, content)
    try:
        precise = outcome(p, block_rows=block_rows, fast=False)
    except DataError as exc:  # a bad header: the same for both (read once, before the paths)
        with pytest.raises(DataError) as err:
            CsvLoopFile(p)
        assert str(err.value) == str(exc)
        return
    assert outcome(p, block_rows=block_rows, chunk_bytes=chunk) == precise
    assert outcome(p, block_rows=block_rows) == precise


@st.composite
def loop_files(draw: st.DrawFn) -> bytes:
    """A SIMUBF-like loop (enough rows to identify) with damaged cells and shapes. Values stay
    moderate: huge values (1e100…1e308) reach the estimator and the validation, whose hang and
    silent results on them are issue 11 findings owned by the validation/core branches."""
    n = draw(st.integers(5, 120))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    r = np.sign(rng.standard_normal(n))
    y = np.convolve(r, [0.0, 0.2, 0.3], "full")[:n] + 0.01 * rng.standard_normal(n)
    u = r - 0.5 * y
    names = draw(st.sampled_from([["t", "r", "u", "y"], ["y", "u", "r", "t"],
                                  ["t", "r", "u", "y", "ru"], ["t", "r", "u"]]))  # fmt: skip
    cols = {"t": np.arange(n, dtype=float), "r": r, "u": u, "y": y, "ru": 0.1 * r}
    moderate = st.one_of(
        st.floats(-1e6, 1e6).map(repr),
        st.sampled_from(["nan", "inf", "-inf", "", "abc", '"1"', " 2 ", "1e"]),
    )
    end = draw(ENDS)
    lines = [",".join(names)]
    for k in range(n):
        row = [repr(float(cols[c][k])) for c in names]
        if draw(st.integers(0, 14)) == 0:
            row[draw(st.integers(0, len(row) - 1))] = draw(moderate)
        if draw(st.integers(0, 59)) == 0:
            row = row[:-1]
        lines.append(",".join(row))
    text = end.join(lines) + (end if draw(st.booleans()) else "")
    bom = b"\xef\xbb\xbf" if draw(st.booleans()) else b""
    return bom + text.encode()


@pytest.mark.property
@settings(suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(content=loop_files(), algorithm=st.sampled_from(["rls", "cloe", "afcloe", "xcloe"]))
def test_identify_generated_csv_is_a_result_or_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, algorithm: str
) -> None:
    """``clid identify FILE.csv``: exit 0 and one JSON object, or exit 2 and one line
    ``clid identify: error: …`` naming the file; never a traceback."""
    p = write(tmp_path, content, "loop.csv")
    rc = clid_main(["identify", str(p), "--scenario", "simubf", "--algorithm", algorithm,
                    "--json", "--compact"])  # fmt: skip
    out, err = capsys.readouterr()
    if rc == 0:
        res = json.loads(out)
        assert res["source"] == str(p)
        assert res["samples"] >= 10
    else:
        assert rc == 2, (rc, err)
        assert out == ""
        assert err.count("\n") == 1 and err.startswith("clid identify: error: "), err
        if "samples" not in err and "unusable" not in err:  # input errors name the file
            assert str(p) in err, err


def test_double_round_trip_repr_is_shortest() -> None:
    """``repr(float)`` (what :func:`write_csv` writes) reads back to the same bits: the property
    the fast path relies on (``loadtxt`` converts with the same correctly rounded parser)."""
    rng = np.random.default_rng(0)
    bits = rng.integers(0, 2**63, 2000, dtype=np.uint64)
    vals = [struct.unpack("<d", struct.pack("<Q", int(b)))[0] for b in bits]
    text = "\n".join(repr(v) for v in vals if math.isfinite(v))
    arr = np.loadtxt(text.splitlines(), dtype=np.float64)
    ref = np.array([float(s) for s in text.splitlines()])
    assert arr.tobytes() == ref.tobytes()


# -- MIMO layout (issue 14: t, r1…rm, u1…ul, y1…ym) ------------------------------------------


def _mimo(n: int = 50, m: int = 2, l: int = 2, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.1
    return t, rng.standard_normal((n, m)), rng.standard_normal((n, l)) * 1e-300, \
        rng.standard_normal((n, m)) * 1e300  # fmt: skip


def test_mimo_csv_round_trip_bit_for_bit(tmp_path: Path) -> None:
    from clid_ros.io.csvio import read_mimo_csv, write_mimo_csv

    t, r, u, y = _mimo()
    u[3, 1] = math.nan  # nan cells read back as nan (the estimators' business)
    p = tmp_path / "m.csv"
    write_mimo_csv(p, t, r, u, y)
    assert p.read_text().splitlines()[0] == "t,r1,r2,u1,u2,y1,y2"
    back = read_mimo_csv(p)
    for a, b in zip((t, r, u, y), back, strict=True):
        assert a.shape == b.shape and a.tobytes() == b.tobytes()
    # the fast and the precise paths agree on the same file
    fast = np.concatenate(list(CsvLoopFile(p, mimo=True).row_blocks()))
    precise = np.concatenate(list(CsvLoopFile(p, mimo=True, fast=False).row_blocks()))
    assert fast.tobytes() == precise.tobytes()


def test_mimo_reader_chunks_and_blocks_equal_one_read(tmp_path: Path) -> None:
    """Many chunks (4 KiB) and blocks (100 rows) give the rows of the precise one-stream read."""
    from clid_ros.io.csvio import write_mimo_csv

    t, r, u, y = _mimo(2000, m=2, l=3, seed=1)
    p = tmp_path / "big.csv"
    write_mimo_csv(p, t, r, u, y)
    f = CsvLoopFile(p, mimo=True, chunk_bytes=4096, block_rows=100)
    blocks = list(f.row_blocks())
    assert len(blocks) == 20 and (f.outputs, f.inputs) == (2, 3)
    precise = np.concatenate(list(CsvLoopFile(p, mimo=True, fast=False).row_blocks()))
    assert np.concatenate(blocks).tobytes() == precise.tobytes()
    assert precise.tobytes() == np.column_stack([t, r, u, y]).tobytes()


def test_mimo_reader_reads_siso_files_as_one_by_one(tmp_path: Path) -> None:
    from clid_ros.io.csvio import read_mimo_csv

    p = write(tmp_path, "t,r,u,y,ru\n0,1,2,3,9\n1,4,5,6,9\n")
    t, r, u, y = read_mimo_csv(p)
    assert r.shape == u.shape == y.shape == (2, 1)
    np.testing.assert_array_equal(np.c_[t, r, u, y], [[0, 1, 2, 3], [1, 4, 5, 6]])
    assert read_csv(p).y.tolist() == [3.0, 6.0]  # the SISO reader unchanged


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("t,r1,r2,u1,y1,y3\n", "y2 is missing before y3"),
        ("t,r1,u1,u2,y1,y2\n", "1 setpoint column(s) r1… for 2 output(s)"),
        ("t,r,r1,u1,y1\n", "both r and r1"),
        ("t,r1,y1\n", "no column u1"),
        ("r1,u1,y1\n", "missing column(s) t"),
        ("t,r1,u1,y1\n0,1,x,3\n", "line 2: column 'u1': 'x' is not a number"),
        ("t,r1,u1,y1\n1,1,2,3\n0,1,2,3\n", "line 3: time stamps must increase"),
        ("t,r1,u1,y1\n", "no data rows after the header"),
    ],
)
def test_mimo_reader_errors_name_file_line_column(tmp_path: Path, content: str,
                                                  message: str) -> None:  # fmt: skip
    from clid_ros.io.csvio import read_mimo_csv

    p = write(tmp_path, content)
    with pytest.raises(DataError) as info:
        read_mimo_csv(p)
    assert message in str(info.value) and str(p) in str(info.value)


def test_write_mimo_csv_checks_shapes(tmp_path: Path) -> None:
    from clid_ros.core.errors import ParameterError
    from clid_ros.io.csvio import write_mimo_csv

    t, r, u, y = _mimo(10)
    with pytest.raises(ParameterError, match=r"u: expected shape \(10, k\)"):
        write_mimo_csv(tmp_path / "x.csv", t, r, u[:5], y)
    with pytest.raises(ParameterError, match="r: 2 setpoint column"):
        write_mimo_csv(tmp_path / "x.csv", t, r, u, y[:, :1])
