"""The fast recording path (chunk walk, layout-keyed JointState decoding, numpy pairing) gives
exactly what the straightforward one gives: the mcap library's own reader and the estimator
node's SampleAligner (the layout-keyed decoder against rclpy's deserialiser: test_wire.py)."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from clid_ros.bag.loopdata import KINDS, LoopRecording, load_recording
from clid_ros.bag.reader import ReadReport, _walk_chunk, iter_raw
from clid_ros.bag.writer import BagWriter
from clid_ros.core.alignment import CHANNELS
from clid_ros.wire import JointStateDecoder, JointStateEncoder

from .test_wire import rclpy_bytes

REPO = Path(__file__).resolve().parent.parent
SHIPPED = sorted((REPO / "bags").glob("*.mcap"))
JS = "sensor_msgs/msg/JointState"


def library_messages(path: Path) -> list[tuple[str, int, int, bytes]]:
    """Every message by the mcap library's StreamReader (the independent reference)."""
    topics: dict[int, str] = {}
    out = []
    with open(path, "rb") as fh:
        for rec in StreamReader(fh, validate_crcs=True).records:
            if isinstance(rec, Channel):
                topics[rec.id] = rec.topic
            elif isinstance(rec, Message):
                out.append((topics[rec.channel_id], rec.log_time, rec.publish_time, rec.data))
    return out


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_chunk_walk_yields_what_the_mcap_library_reads(path: Path) -> None:
    rep = ReadReport(path=path, size=0)
    ours = [(t, lt, pt, d) for t, _, lt, pt, d in iter_raw(path, report=rep)]
    assert ours == library_messages(path)
    assert rep.complete and rep.messages == len(ours)


def test_a_damaged_chunk_is_reported_and_skipped_not_decoded(tmp_path: Path) -> None:
    path = tmp_path / "plain.mcap"
    enc = JointStateEncoder(["y"])
    with BagWriter(path, compression="none", chunk_size=4096) as w:
        w.add_topic("/clid/y", JS, [])
        for k in range(2000):
            w.write("/clid/y", enc.encode(k * 1000, [float(k)]), k, k)
    blob = bytearray(path.read_bytes())
    payload = enc.encode(1000 * 1000, [1000.0])  # message 1000's bytes, somewhere mid-file
    at = blob.find(payload)
    assert at > 0
    blob[at + len(payload) - 1] ^= 0xFF  # one flipped bit pattern in its value
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(blob))
    rep = ReadReport(path=bad, size=0)
    got = list(iter_raw(bad, report=rep))
    assert not rep.complete and rep.error is None
    assert len(rep.damage) == 1 and "unreadable (its data are damaged" in rep.damage[0]
    assert "CRC mismatch" in rep.damage[0]
    values = [JointStateDecoder().decode(m[4])[2][0] for m in got]
    # the damaged chunk is skipped, the chunks before and after it are read, nothing corrupt
    assert 0 < len(got) < 2000 and 1000.0 not in values
    lost = sorted(set(range(2000)) - {int(v) for v in values})
    assert lost == list(range(lost[0], lost[-1] + 1)) and lost[0] <= 1000 <= lost[-1]
    assert values == [float(k) for k in range(2000) if k not in lost]


# -- pairing: numpy for the regular case, the aligner for everything, same result ---------------


def write_loop(path: Path, events: list[tuple[str, int, float]], *, u_has_y: bool = True,
               description: bool = True) -> None:  # fmt: skip
    """A recording of ``(kind, stamp in periods, value)`` events in file order (T = 1 ms)."""
    import json

    from rclpy.serialization import serialize_message as ser
    from std_msgs.msg import String

    y_enc = JointStateEncoder(["y"])
    u_names = ["u", "u_c", "r", "x", "y"] if u_has_y else ["u", "u_c", "r", "x"]
    u_enc = JointStateEncoder(u_names)
    with BagWriter(path) as w:
        w.add_topic("/clid/controller/description", "std_msgs/msg/String", [])
        w.add_topic("/clid/y", JS, [])
        w.add_topic("/clid/u", JS, [])
        if description:
            desc = {"sample_time": 0.001, "injection": "setpoint",
                    "rst": {"R": [1.0], "S": [1.0], "T": [1.0]}}  # fmt: skip
            w.write("/clid/controller/description", bytes(ser(String(data=json.dumps(desc)))),
                    0, 0)  # fmt: skip
        for i, (kind, k, v) in enumerate(events):
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000
            if kind == "y":
                w.write("/clid/y", y_enc.encode(stamp, [v]), i + 1, stamp)
            else:
                vals = [v, v, 2 * v, 3 * v, v + 0.5][: len(u_names)]
                w.write("/clid/u", u_enc.encode(stamp, vals), i + 1, stamp)


def regular(
    n: int, start: int = 0, skip: frozenset[int] = frozenset()
) -> list[tuple[str, int, float]]:
    ev: list[tuple[str, int, float]] = []
    for k in range(start, start + n):
        if k not in skip:
            ev += [("y", k, k * 0.1), ("u", k, -k * 0.1)]
    return ev


def one_by_one(path: Path) -> tuple[list[tuple[int, int, tuple[float, ...]]], dict[str, int]]:
    """The recording's loop messages through the aligner one message at a time (what the live
    node does): ``[(stamp, missing before, values)]`` and the counters."""
    rec = LoopRecording(path)
    al = rec.aligner()
    rows = []
    for batch in rec.batches():
        for k, stamp, vals in zip(batch.kinds.tolist(), batch.stamps.tolist(),
                                  batch.values.tolist(), strict=True):  # fmt: skip
            names = dict(zip(CHANNELS, vals, strict=True))
            rows += [(s.stamp_ns, s.missing_before, s.values)
                     for s in al.add(KINDS[k], stamp, names)]  # fmt: skip
    return rows, al.counters.as_dict()


def assert_same(path: Path) -> dict[str, int]:
    """load_recording (batches, numpy where regular) equals pairing message by message, a gap
    of g instants being g rows of NaN at the grid's instants."""
    data, _, meta = load_recording(path)
    rows, counters = one_by_one(path)
    assert meta["alignment"] == counters
    ts = meta["sample_time"]
    want: list[tuple[float, ...]] = []
    for stamp, missing, (y, u, r, _x, *_) in rows:
        nan = math.nan
        want += [(stamp / 1e9 - g * ts, nan, nan, nan) for g in range(missing, 0, -1)]
        want.append((stamp / 1e9, y, r, u))
    got = np.column_stack([data.t, data.y, data.r, data.u])
    assert np.array_equal(got, np.array(want).reshape(-1, 4), equal_nan=True)
    return counters


E = list[tuple[str, int, float]]
SHUFFLED: E = [("y", 31, 1.0), ("y", 30, 1.0), ("u", 30, 1.0), ("u", 31, 1.0)]
CASES: dict[str, E] = {
    "regular": regular(500),
    "gaps": regular(300, skip=frozenset({7, 8, 9, 100, 250})),
    "u before y": [e for k in range(200) for e in (("u", k, 1.0 * k), ("y", k, 0.5 * k))],
    "y far ahead": [("y", k, 0.1 * k) for k in range(300)] + [("u", k, 1.0) for k in range(300)],
    "trailing y": [*regular(100), ("y", 100, 9.0), ("y", 101, 9.0)],
    "lost u": [*regular(50), ("y", 50, 1.0), *regular(50, start=51)],
    "duplicate": [*regular(60), ("u", 59, 3.0), *regular(40, start=60)],
    "stale": [*regular(60), ("y", 10, 3.0), *regular(40, start=60)],
    "shuffled pair": [*regular(30), *SHUFFLED, *regular(30, start=32)],
}


REGULAR = {"regular", "gaps", "u before y", "y far ahead", "trailing y"}


@pytest.mark.parametrize("case", list(CASES))
def test_numpy_pairing_equals_the_aligner(tmp_path: Path, case: str) -> None:
    path = tmp_path / "loop.mcap"
    write_loop(path, CASES[case])
    counters = assert_same(path)
    # which way the batch went: numpy for the regular cases, message by message otherwise
    rec = LoopRecording(path)
    al = rec.aligner()
    for batch in rec.batches():
        al.add_batch(batch)
    assert (al.batches_per_message == 0) == (case in REGULAR), case
    if case == "gaps":
        assert counters["gap_samples"] == 5
    if case == "lost u":
        assert counters["lost"] == 1
    if case in ("duplicate", "stale"):
        assert counters["duplicates"] + counters["out_of_order"] == 1


def test_pairing_without_y_in_u_and_without_description(tmp_path: Path) -> None:
    path = tmp_path / "loop.mcap"
    write_loop(path, regular(200, skip=frozenset({50})), u_has_y=False, description=False)
    counters = assert_same(path)
    data, _, meta = load_recording(path)
    assert meta["sample_time"] == pytest.approx(0.001)
    assert counters["gap_samples"] == 1 and math.isnan(data.y[50])
    assert data.y[51] == pytest.approx(5.1)  # y from the plant's message when u has none


def test_pairing_when_names_and_values_differ_in_length(tmp_path: Path) -> None:
    path = tmp_path / "loop.mcap"
    y_enc = JointStateEncoder(["y"])
    with BagWriter(path) as w:
        w.add_topic("/clid/y", JS, [])
        w.add_topic("/clid/u", JS, [])
        for k in range(100):
            stamp = k * 1_000_000
            w.write("/clid/y", y_enc.encode(stamp, [0.1 * k]), 2 * k, stamp)
            # four names, three values: the aligner's zip pairs the first three
            w.write("/clid/u", rclpy_bytes(stamp, ["u", "r", "x", "u_c"], [1.0, 2.0, 3.0]),
                    2 * k + 1, stamp)  # fmt: skip
    assert_same(path)
    data, _, _ = load_recording(path)
    assert np.all(data.u == 1.0) and np.all(data.r == 2.0)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_bags_pair_the_same_both_ways(path: Path) -> None:
    counters = assert_same(path)
    assert counters["lost"] == 0 and counters["gap_samples"] == 0


# -- the chunk walk: offsets predicted from a repeating pattern, checked, = the plain walk -------


@st.composite
def chunk_records(draw: st.DrawFn) -> bytes:
    """Message records whose lengths follow a pattern for a while, other records between them,
    and sometimes a broken tail (a length overrunning the chunk, a short message)."""
    out = bytearray()
    for _ in range(draw(st.integers(0, 6))):
        pattern = draw(st.lists(st.integers(22, 60), min_size=1, max_size=5))
        for k in range(draw(st.integers(0, 40))):
            body = draw(st.binary(min_size=pattern[k % len(pattern)],
                                  max_size=pattern[k % len(pattern)]))  # fmt: skip
            if draw(st.integers(0, 30)) == 0:
                body = body[: draw(st.integers(0, len(body)))]
            out += struct.pack("<BQ", 0x05, len(body)) + body
        if draw(st.booleans()):
            other = draw(st.binary(max_size=30))
            out += struct.pack("<BQ", draw(st.sampled_from([0x07, 0x80, 0x05])), len(other))
            out += other
    if draw(st.integers(0, 4)) == 0:
        out += struct.pack("<BQ", 0x05, draw(st.integers(0, 2**40)))
    return bytes(out)


def walk(data: bytes, speculate: bool) -> tuple[list[int], str | None]:
    starts: list[int] = []
    try:
        _walk_chunk(data, starts, {}, lambda ch: None, speculate=speculate)
    except ValueError as exc:
        return starts, str(exc)
    return starts, None


@pytest.mark.property
@given(data=chunk_records())
def test_the_predicted_chunk_walk_is_the_plain_walk(data: bytes) -> None:
    assert walk(data, speculate=True) == walk(data, speculate=False)
