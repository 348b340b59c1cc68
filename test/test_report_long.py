"""Reports of long records: min/max decimation of what the figures plot (bounded points and
memory), short records plotted whole, and the model's ŷ over the validation window only."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.cli import build_parser
from clid_ros.cli import main as clid_main
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import CsvSource, write_csv
from clid_ros.report import report_from_args
from clid_ros.report.data import (
    MAX_PLOT_POINTS,
    MinMaxDecimator,
    bucket_width,
    minmax_keep,
    plot_indices,
)
from clid_ros.report.figures import lines_by_gid


def test_short_records_are_plotted_whole() -> None:
    x = np.random.default_rng(0).standard_normal(MAX_PLOT_POINTS)
    assert np.array_equal(plot_indices([x, -x]), np.arange(x.size))
    assert bucket_width(MAX_PLOT_POINTS, 6) == 1


def test_decimation_keeps_every_buckets_extremes() -> None:
    """At most ``max_points`` indices; in every bucket the samples where each series is
    smallest and largest are kept (so peaks and the envelope stay), NaN ignored."""
    rng = np.random.default_rng(1)
    n, max_points = 100_003, 1000
    a = np.cumsum(rng.standard_normal(n))
    b = rng.standard_normal(n)
    b[rng.integers(0, n, 50)] = np.nan
    b[777] = 40.0  # a spike
    idx = plot_indices([a, b], max_points)
    assert idx.size <= max_points
    w = bucket_width(n, 2, max_points)
    assert -(-n // w) * 5 <= max_points < -(-n // (w // 2)) * 5  # the smallest power of two
    assert 777 in idx
    kept = set(idx.tolist())
    for lo in range(0, n, w):
        for s in (a, b):
            seg = s[lo : lo + w]
            if np.all(np.isnan(seg)):
                continue
            assert lo + int(np.nanargmin(seg)) in kept and lo + int(np.nanargmax(seg)) in kept


@pytest.mark.property
@given(
    n=st.integers(0, 6000),
    series=st.integers(1, 4),
    blocks=st.lists(st.integers(1, 900), min_size=1, max_size=20),
    seed=st.integers(0, 2**32 - 1),
)
def test_streaming_decimation_equals_decimating_the_whole(
    n: int, series: int, blocks: list[int], seed: int
) -> None:
    """:class:`MinMaxDecimator` (rows in blocks, bounded memory) keeps exactly the rows
    :func:`plot_indices` keeps of the whole record (ties and NaN included)."""
    rng = np.random.default_rng(seed)
    rows = rng.integers(-3, 4, (n, series)).astype(float)  # many ties
    rows[rng.random((n, series)) < 0.05] = np.nan
    max_points = 200
    dec = MinMaxDecimator(series, max_points)
    start, k = 0, 0
    while start < n:
        size = blocks[k % len(blocks)]
        dec.add(rows[start : start + size])
        assert len(dec._index) <= 2 * max_points + size
        start, k = start + size, k + 1
    index, kept = dec.result()
    want = plot_indices(list(rows.T), max_points) if n else np.zeros(0, int)
    assert np.array_equal(index, want)
    assert np.array_equal(kept, rows[want], equal_nan=True)
    assert np.array_equal(minmax_keep(np.arange(n), rows, 1), np.arange(n))


def test_report_longer_than_the_validation_window(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Finding: ``clid report`` of a record longer than ``--history`` (default 200,000) ended
    in a matplotlib traceback (ŷ of the window plotted against every sample); ŷ is now drawn
    over its window, NaN before it."""
    data = simulate(build("simubf", seed=2, samples=600))
    p = tmp_path / "loop.csv"
    write_csv(p, data)
    out = tmp_path / "rep"
    rc = clid_main(["report", str(p), "--scenario", "simubf", "--history", "200", "--out",
                    str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 0, err
    assert (out / "signals.png").stat().st_size > 0


def test_long_report_plots_bounded_points(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A 60,000-sample CSV record, never loaded whole: every plotted time series has at most
    MAX_PLOT_POINTS points, and the extremes of y are among them."""

    def no_load(self: CsvSource) -> None:
        raise AssertionError("the report loaded the whole CSV file")

    monkeypatch.setattr(CsvSource, "load", no_load)
    n = 60_000
    data = simulate(build("simubf", seed=3, samples=n))
    p = tmp_path / "long.csv"
    write_csv(p, data)
    parser, _ = build_parser()
    args = parser.parse_args(["report", str(p), "--scenario", "simubf", "--algorithm", "afcloe",
                              "--out", str(tmp_path / "rep")])  # fmt: skip
    rep = report_from_args(args)
    sig = lines_by_gid(rep["figures"]["signals.png"])
    par = lines_by_gid(rep["figures"]["parameters.png"])
    for gid, line in {**sig, **par}.items():
        if gid.startswith(("signal:", "theta:")):
            assert len(line.get_xdata()) <= MAX_PLOT_POINTS, gid
    t = sig["signal:y"].get_xdata()
    idx = np.searchsorted(data.t, t)
    assert np.array_equal(data.t[idx], t)  # plotted samples are samples of the record
    assert np.array_equal(sig["signal:y"].get_ydata(), data.y[idx])
    assert np.array_equal(sig["signal:u"].get_ydata(), data.u[idx])
    assert np.max(data.y[idx]) == np.max(data.y) and np.min(data.y[idx]) == np.min(data.y)
    assert rep["data"]["parameters"].samples == n
    assert rep["data"]["signals"].samples == n
