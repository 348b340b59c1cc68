"""Bad input on the path from a sample to an estimate (issue 11, items 6 and 7): stamps that jump,
go backwards or never complete, flag values out of range, data that diverge or carry nothing.

Each finding of the reliability campaign is reproduced by a test that failed before its fix; the
properties feed arbitrary flag values to ``clid identify`` and arbitrary message streams to the
online identifier: a one-line error or a counted recovery, bounded work, never a traceback.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros import cli
from clid_ros.bag.loopdata import loop_data
from clid_ros.core.alignment import CHANNELS, DEFAULT_MAX_GAP, MessageBatch, SampleAligner
from clid_ros.core.closedloop import simulate
from clid_ros.core.errors import ParameterError
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.online import Events, History, OnlineIdentifier, OnlineSettings
from clid_ros.core.persistence import excitation_order
from clid_ros.core.scenarios import build
from clid_ros.io.csvio import write_csv

T = 1_000_000  # ns: 1 ms
SETUP = build("simubf", seed=3, samples=300)
DATA = simulate(SETUP)
CTRL = SETUP.predictor_controller
Message = tuple[str, int, dict[str, float]]


def y_msg(k: int, stamp: int | None = None) -> Message:
    return ("y", k * T if stamp is None else stamp, {"y": float(DATA.y[k % len(DATA)])})


def u_msg(k: int, stamp: int | None = None) -> Message:
    i = k % len(DATA)
    return ("u", k * T if stamp is None else stamp,
            {"u": float(DATA.u[i]), "r": float(DATA.r[i]), "x": 0.0})  # fmt: skip


def pair(k: int, stamp: int | None = None) -> list[Message]:
    return [y_msg(k, stamp), u_msg(k, stamp)]


def identifier(events: Events | None = None, **kw: Any) -> OnlineIdentifier:
    base: dict[str, Any] = {"config": EstimatorConfig("afcloe", 2, 2, 0), "controller": CTRL,
                            "sample_time": T / 1e9}  # fmt: skip
    base.update(kw)
    return OnlineIdentifier(OnlineSettings(**base), events)


def batch_of(messages: list[Message], kinds: tuple[str, ...] = ("y", "u")) -> MessageBatch:
    return MessageBatch(
        kinds=np.array([kinds.index(k) for k, _, _ in messages], dtype=np.uint8),
        stamps=np.array([s for _, s, _ in messages], dtype=np.int64),
        values=np.array([[v.get(c, math.nan) for c in CHANNELS] for _, _, v in messages],
                        dtype=float).reshape(-1, len(CHANNELS)),
    )  # fmt: skip


class Restarts(Events):
    def __init__(self) -> None:
        self.restarts: list[tuple[int | None, int]] = []

    def time_base_restarted(self, stamp_ns: int | None, total: int) -> None:
        self.restarts.append((stamp_ns, total))


# -- 1. gaps: a jump restarts the time base instead of being fed sample by sample --------------


def test_a_recording_stamp_jump_is_bounded_by_the_gap_limit() -> None:
    """Found: stamps jumping by 1e9 s at T = 1 ms made a 36 TiB ``np.full`` (the expanded
    gap rows of the recording); here 1e3 s, 10⁶ instants, so that the old code fails fast."""
    jump = 1000 * 10**9
    msgs = [m for k in range(50) for m in pair(k)]
    msgs += [m for k in range(50, 100) for m in pair(k, k * T + jump)]
    al = SampleAligner(("y", "u"), T)
    block = al.add_batch(batch_of(msgs))
    data = loop_data([block], T / 1e9, actuator=False)
    assert len(data) == 100 + DEFAULT_MAX_GAP  # 100 samples, one restart fed as the bound
    assert al.counters.samples == 100 and al.counters.gap_samples == DEFAULT_MAX_GAP
    # the rows before the sample after the jump are on its grid, T apart
    assert np.allclose(np.diff(data.t[50 + DEFAULT_MAX_GAP - 1 : 50 + DEFAULT_MAX_GAP + 1]), 1e-3)


def test_a_huge_recording_jump_allocates_nothing_big() -> None:
    """The reported case itself: 1e9 s at 1 ms (10¹² instants)."""
    msgs = [*pair(0), *pair(1), *pair(2, 2 * T + 10**18)]
    al = SampleAligner(("y", "u"), T, max_gap=7)
    pos, rows = al.add_batch(batch_of(msgs)).expanded()
    assert rows.shape == (3 + 7, len(CHANNELS)) and pos.tolist() == [0, 1, 9]
    assert al.counters.time_base_restarts == 1


@pytest.mark.parametrize("path", ["add", "add_batch"])
def test_one_pair_stamped_far_ahead_costs_two_restarts_and_the_stream_goes_on(path: str) -> None:
    """Found: one y/u pair stamped +1e6 s ahead made the live estimator feed 10⁹ gap samples
    (stuck, reset and SIGINT unanswered), and every later sample was then out of order. Here
    +1e3 s (10⁶ instants: the old code is slow, not stuck)."""
    msgs = [m for k in range(100) for m in pair(k)]
    msgs[100:102] = pair(50, 50 * T + 1000 * 10**9)  # sample 50 stamped 1000 s ahead
    log = Restarts()
    ident = identifier(log)
    if path == "add":
        for m in msgs:
            ident.add(*m)
    else:
        ident.add_batch(batch_of(msgs))
    cnt = ident.alignment()
    assert cnt["samples"] == 100  # the stream went on after the bad pair
    assert cnt["time_base_restarts"] == 2  # ahead, and back
    assert ident.samples == 100 + 2 * DEFAULT_MAX_GAP
    assert [t for _, t in log.restarts][-1] == 2
    assert ident.bad_input_events >= 2


def test_a_first_pair_at_minus_2_31_s_restarts_once() -> None:
    """Found: a first pair stamped sec = −2³¹ made the estimator feed 10¹¹ gap samples."""
    ident = identifier()
    for m in pair(0, -(2**31) * 10**9):
        ident.add(*m)
    for k in range(1, 60):
        for m in pair(k):
            ident.add(*m)
    assert ident.samples == 60 + DEFAULT_MAX_GAP
    assert ident.alignment()["time_base_restarts"] == 1


def test_a_stamp_far_behind_restarts_only_once_complete() -> None:
    """A single stale message far behind does not restart anything (it never completes: lost),
    a complete sample far behind does."""
    ident = identifier(max_gap=10)
    for k in range(40):
        for m in pair(k):
            ident.add(*m)
    ident.add(*y_msg(0, -(10**12)))  # alone: pending, then lost when sample 40 completes
    for m in pair(40):
        ident.add(*m)
    assert ident.alignment()["time_base_restarts"] == 0
    assert ident.alignment()["lost"] == 1
    for m in pair(1, -(10**12)):  # complete: a new time base
        ident.add(*m)
    assert ident.alignment()["time_base_restarts"] == 1
    assert ident.samples == 41 + 10 + 1


def test_a_gap_within_the_bound_is_fed_as_before() -> None:
    ident = identifier(max_gap=10)
    for k in [*range(20), *range(30, 40)]:  # 10 missing instants: fed, no restart
        for m in pair(k):
            ident.add(*m)
    assert ident.alignment()["time_base_restarts"] == 0
    assert ident.alignment()["gap_samples"] == 10 and ident.samples == 40


# -- 2. the pending table cannot starve the aligner; reset clears it ----------------------------


def test_a_flood_of_incomplete_messages_ahead_does_not_starve_the_stream() -> None:
    """Found: 50,000 y-only messages stamped ahead filled the pending table; every later (older)
    sample was evicted: 0 samples forever."""
    ident = identifier()
    for k in range(50):
        for m in pair(k):
            ident.add(*m)
    far = 10**15
    batch = MessageBatch(kinds=np.zeros(50_000, dtype=np.uint8),
                         stamps=far + np.arange(50_000, dtype=np.int64) * T,
                         values=np.full((50_000, len(CHANNELS)), 1.0))  # fmt: skip
    ident.add_batch(batch)
    for k in range(50, 150):
        for m in pair(k):
            ident.add(*m)
    assert ident.alignment()["samples"] == 150
    assert ident.alignment()["overflow"] == 50_000 - ident.aligner.max_pending + 1
    assert ident.bad_input_events > 0  # the node's status says WARN


def test_reset_clears_the_pending_table() -> None:
    """Found: ``~/reset`` did not reset the aligner (the node's reset calls
    ``OnlineIdentifier.reset``)."""
    ident = identifier()
    for k in range(10):
        ident.add(*y_msg(k, 10**15 + k))
    assert ident.aligner.pending == 10
    ident.reset()
    assert ident.aligner.pending == 0
    assert ident.alignment()["lost"] == 10  # counted, the counters go on


# -- 3. flag values ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def small_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("hard") / "simubf.csv"
    write_csv(out, simulate(build("simubf", seed=4)))
    return out


def run_cli(*argv: str) -> tuple[int, str, str]:
    """``clid`` in-process: (exit status, stdout, stderr); a traceback escapes as itself."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(list(argv))
        except SystemExit as exc:  # argparse
            rc = int(exc.code or 0)
    return rc, out.getvalue(), err.getvalue()


def one_line_error(rc: int, err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert lines[0].startswith("clid"), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--na", "100000000000"], "--na: na must be in [-1, 100]"),  # was a 745 GiB allocation
        (["--lam1", "1e-300"], "--lam1: lam1 must be in "),  # was a ZeroDivisionError
        (["--filter-after", "100000000000000000000"], "--filter-after"),  # OverflowError
        (["--d", "5000"], "--d: d must be in [-1, 1000]"),  # exited 0
        (["--d", "900"], "need at least 1806 samples"),  # exited 0
        (["--na", "2000"], "--na"),  # ValueError in the validation
        (["--lam1", "nan"], "lam1 must be finite"),
        (["--fin", "inf"], "fin must be finite"),
        (["--history", "5"], "--history: history must be in [10,"),
        (["--max-gap-samples", "0"], "--max-gap-samples"),
        (["--na", "two"], "argument --na: invalid int value"),  # argparse: 9 lines before
        (["--sweep", "na=1:2", "--workers", "0"], "--workers: expected an integer >= 1"),
        (["--sweep", "na=1:2", "--workers", "-3"], "--workers: expected an integer >= 1"),
        (["--R", ",".join(["0.1"] * 5000), "--S", "1"], "--R: at most 256 coefficients"),
    ],
)
def test_bad_flag_values_are_one_line_errors(small_csv: Path, args: list[str],
                                             needle: str) -> None:  # fmt: skip
    rc, _, err = run_cli("identify", str(small_csv), "--scenario", "simubf", *args)
    one_line_error(rc, err, needle)


def test_usage_errors_are_one_line_with_a_hint() -> None:
    rc, _, err = run_cli("identify")
    one_line_error(rc, err, "clid identify: error:", "(see clid identify --help)")
    rc, _, err = run_cli("no-such-command")
    one_line_error(rc, err, "clid: error:")


_NUMERIC_FLAGS = ["--na", "--nb", "--d", "--nc", "--fin", "--lam1", "--lam0", "--trace",
                  "--trace-max", "--filter-after", "--history", "--max-gap-samples"]  # fmt: skip
_VALUES = st.one_of(
    st.sampled_from(["0", "-1", "-3", "1", "2", "1e-300", "1e300", "nan", "inf", "-inf",
                     "100000000000000000000", "abc", "", "0x10", "1_000", " 3"]),
    st.integers(-(10**12), 10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)  # fmt: skip


@pytest.mark.property
@given(flag=st.sampled_from(_NUMERIC_FLAGS), value=_VALUES,
       algorithm=st.sampled_from(["rls", "cloe", "fcloe", "afcloe", "xcloe"]))  # fmt: skip
def test_any_flag_value_gives_a_result_or_one_line(tmp_path_factory: pytest.TempPathFactory,
                                                   flag: str, value: str,
                                                   algorithm: str) -> None:  # fmt: skip
    csv = _property_csv(tmp_path_factory)
    rc, out, err = run_cli("identify", str(csv), "--scenario", "simubf", "--json", "--compact",
                           "--algorithm", algorithm, f"{flag}={value}")  # fmt: skip
    assert "Traceback" not in err
    if rc == 0:
        res = json.loads(out)
        assert all(math.isfinite(x) for x in res["theta"]) and not res["diverged"]
    else:
        one_line_error(rc, err)


_CSV: list[Path] = []


def _property_csv(factory: pytest.TempPathFactory) -> Path:
    if not _CSV:
        out = factory.mktemp("prop") / "simubf300.csv"
        write_csv(out, simulate(build("simubf", seed=2, samples=300)))
        _CSV.append(out)
    return _CSV[0]


# -- 4. offline stops on divergence the way the node does ---------------------------------------


def test_a_diverged_identification_says_so_in_the_json(small_csv: Path, tmp_path: Path) -> None:
    lines = small_csv.read_text().splitlines()
    cells = lines[90].split(",")
    cells[3] = "1e165"
    lines[90] = ",".join(cells)
    bad = tmp_path / "diverges.csv"
    bad.write_text("\n".join(lines) + "\n")
    rc, out, err = run_cli("identify", str(bad), "--scenario", "simubf", "--json")
    one_line_error(rc, err, "diverged")
    res = json.loads(out)
    assert res["diverged"] is True and res["samples"] < 1024
    rc, out, _ = run_cli("identify", str(small_csv), "--scenario", "simubf", "--json")
    assert rc == 0 and json.loads(out)["diverged"] is False


# -- 5. nothing usable, no excitation -------------------------------------------------------------


def test_all_u_nan_with_rls_is_refused(small_csv: Path, tmp_path: Path) -> None:
    """Found: exit 0 with A = [1, 0, 0] and nothing counted."""
    rows = small_csv.read_text().splitlines()
    out = [rows[0]] + [",".join([*r.split(",")[:2], "nan", r.split(",")[3]]) for r in rows[1:]]
    bad = tmp_path / "u_nan.csv"
    bad.write_text("\n".join(out) + "\n")
    rc, _, err = run_cli("identify", str(bad), "--scenario", "simubf", "--algorithm", "rls")
    one_line_error(rc, err, "no usable sample", "1023 skipped")


def test_a_constant_setpoint_is_not_persistently_exciting(small_csv: Path, tmp_path: Path) -> None:
    rows = small_csv.read_text().splitlines()
    out = [rows[0]] + [",".join([r.split(",")[0], "1.0", *r.split(",")[2:]]) for r in rows[1:]]
    flat = tmp_path / "flat.csv"
    flat.write_text("\n".join(out) + "\n")
    rc, text, _ = run_cli("identify", str(flat), "--scenario", "simubf")
    assert rc == 0
    assert "WARNING: the excitation is not persistently exciting of order na + nb = 4" in text
    rc, js, err = run_cli("identify", str(flat), "--scenario", "simubf", "--json")
    assert json.loads(js)["excitation"] == {"order": 0, "needed": 4,
                                            "persistently_exciting": False}  # fmt: skip
    assert "warning: the excitation is not persistently exciting" in err
    rc, js, err = run_cli("identify", str(small_csv), "--scenario", "simubf", "--json")
    assert json.loads(js)["excitation"]["persistently_exciting"] is True and err == ""


def test_excitation_order_of_known_signals() -> None:
    """Closed forms: a constant is of order 0, a sinusoid 2, m sinusoids 2m, white noise any."""
    n = np.arange(4000)
    rng = np.random.default_rng(5)
    assert excitation_order(np.full(500, 3.0), 4) == 0
    assert excitation_order(np.sin(0.7 * n), 6) == 2
    assert excitation_order(np.sin(0.4 * n) + np.cos(1.9 * n + 0.3), 6) == 4
    assert excitation_order(rng.normal(size=4000), 12) == 12
    assert excitation_order(np.full(3, np.nan), 2) == 0
    assert excitation_order(DATA.r, 4) == 4  # the scenario's PRBS


# -- 6b. any message stream: counted, bounded, the same by message and by batch ----------------

_STAMP = st.one_of(
    st.integers(0, 400),  # near the stream: duplicates, backwards, small gaps
    st.integers(-(2**62), 2**62),  # anywhere: huge jumps either way
)
_VALUE = st.one_of(st.floats(-10, 10), st.sampled_from([math.nan, math.inf, -math.inf, 1e308]))
_MESSAGE = st.tuples(st.sampled_from(["y", "u"]), _STAMP, _VALUE,
                     st.sampled_from(["right", "wrong_names", "missing"]))  # fmt: skip


def _message(kind: str, k: int, v: float, names: str) -> Message:
    stamp = k * T if abs(k) <= 400 else k
    if names == "missing":
        return (kind, stamp, {})
    if names == "wrong_names":
        return (kind, stamp, {"z": v, "Y": v})
    return (kind, stamp, {"y": v} if kind == "y" else {"u": v, "r": v, "x": 0.0})


@pytest.mark.property
@given(stream=st.lists(st.one_of(_MESSAGE.map(lambda m: [m]),
                                 st.tuples(_MESSAGE, st.integers(2, 50)).map(
                                     lambda mn: [mn[0]] * mn[1])),  # a flood of one message
                       max_size=60),
       max_gap=st.integers(1, 50),
       algorithm=st.sampled_from(["cloe", "afcloe", "rls"]),
       kinds=st.sampled_from([("y", "u"), ("u",)]))  # fmt: skip
def test_any_message_stream_is_counted_and_bounded(stream: list[list[Any]], max_gap: int,
                                                   algorithm: str,
                                                   kinds: tuple[str, ...]) -> None:  # fmt: skip
    """Per message (the node) and per batch (a recording) alike: every message accounted for,
    at most ``max_gap`` missing samples fed per sample, the counters consistent. With
    ``kinds = ("u",)`` (``clid launch``: y from the controller's answer) every message is a
    sample."""
    msgs = [_message(*m) for part in stream for m in part]
    if kinds == ("u",):
        msgs = [("u", stamp, {**vals, "y": vals.get("y", vals.get("u", math.nan))})
                for _, stamp, vals in msgs]  # fmt: skip
    cfg = EstimatorConfig(algorithm, 2, 2, 0)
    a = identifier(config=cfg, max_gap=max_gap, kinds=kinds)
    for m in msgs:
        a.add(*m)
    b = identifier(config=cfg, max_gap=max_gap, kinds=kinds)
    if msgs:
        b.add_batch(batch_of(msgs, kinds))
    cnt = a.alignment()
    assert cnt == b.alignment()
    assert a.counters() == b.counters()
    assert np.array_equal(a.estimator.theta, b.estimator.theta, equal_nan=True)
    # every message is accounted for: paired, rejected, dropped or still waiting
    accounted = (len(kinds) * cnt["samples"] + cnt["duplicates"] + cnt["out_of_order"]
                 + cnt["lost"] + cnt["overflow"] + a.aligner.pending)  # fmt: skip
    assert accounted == len(msgs)
    # bounded work: at most max_gap missing samples fed per sample, whatever the stamps
    assert cnt["gap_samples"] <= cnt["samples"] * max_gap
    assert cnt["time_base_restarts"] <= cnt["samples"]
    if a.error is None:
        assert a.samples == cnt["samples"] + cnt["gap_samples"]


def test_an_unknown_message_kind_is_a_parameter_error() -> None:
    ident = identifier()
    with pytest.raises(ParameterError, match="unknown message kind 'z'"):
        ident.add("z", 0, {"y": 1.0})
    assert ident.alignment()["samples"] == 0


class SmallHistory(History):
    INITIAL = 2


@pytest.mark.property
@given(ops=st.lists(st.one_of(st.floats(allow_nan=False, width=32),
                              st.lists(st.floats(allow_nan=False, width=32), max_size=40)),
                    max_size=40),
       capacity=st.integers(1, 64))  # fmt: skip
def test_a_growing_history_keeps_the_last_samples(ops: list[Any], capacity: int) -> None:
    """The history's buffers grow as samples come (``--history 100000000`` allocated 1.6 GB at
    the start); what it keeps is the last ``capacity`` samples, as a list would."""
    h = SmallHistory(capacity)
    ref: list[float] = []
    for op in ops:
        if isinstance(op, list):
            arr = np.array(op, dtype=float)
            h.extend(arr, -arr, 2 * arr, 3 * arr)  # y, r, u, u_applied
            ref += op
        else:
            h.append(op, -op, 2 * op, 3 * op)
            ref.append(op)
        y, r, u, ua = h.snapshot()
        assert y.tolist() == ref[-capacity:] and r.tolist() == [-x for x in ref[-capacity:]]
        assert np.array_equal(u, 2 * y) and np.array_equal(ua, 3 * y)
    assert all(b.size <= capacity for b in h.bufs)


class Exciting(Events):
    def __init__(self) -> None:
        self.reports: list[tuple[int, int, int]] = []

    def not_exciting(self, stamp_ns: int, order: int, needed: int) -> None:
        self.reports.append((stamp_ns, order, needed))


def test_the_live_identifier_reports_a_constant_setpoint_once() -> None:
    """The node's part: at the periodic validations, one ``not_exciting`` event (then quiet)."""
    log = Exciting()
    ident = identifier(log, validate_every=50)
    for k in range(200):
        ident.add(*y_msg(k))
        ident.add("u", k * T, {"u": float(DATA.u[k]), "r": 1.0, "x": 0.0})
    assert log.reports == [(49 * T, 0, 4)]
    assert ident.excitation == {"order": 0, "needed": 4, "persistently_exciting": False}
    log2 = Exciting()
    ok = identifier(log2, validate_every=50)
    for k in range(200):
        for m in pair(k):
            ok.add(*m)
    assert log2.reports == [] and ok.excitation is not None
    assert ok.excitation["persistently_exciting"]


def test_identify_of_a_recording_with_a_1e9_s_stamp_jump(tmp_path: Path) -> None:
    """The reported case end to end: ``clid identify`` of a recording whose stamps jump by 1e9 s
    at T = 1 ms (a 36 TiB ``np.full`` before): one restart, counted in the JSON."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from clid_ros.bag.writer import BagWriter
    from clid_ros.wire import JointStateEncoder

    path = tmp_path / "jump.mcap"
    js = "sensor_msgs/msg/JointState"
    enc_y, enc_u = JointStateEncoder(["y"]), JointStateEncoder(["u", "u_c", "r", "x", "y"])
    desc = {"sample_time": 0.001, "injection": "setpoint", "scenario": "simubf",
            "rst": CTRL.as_dict()}  # fmt: skip
    with BagWriter(path) as w:
        w.add_topic("/clid/controller/description", "std_msgs/msg/String", [])
        w.add_topic("/clid/y", js, [])
        w.add_topic("/clid/u", js, [])
        text = bytes(serialize_message(String(data=json.dumps(desc))))
        w.write("/clid/controller/description", text, 0, 0)
        for k in range(len(DATA)):
            stamp = k * T + (10**18 if k >= 150 else 0)  # + 1e9 s from sample 150 on
            y, u, r = float(DATA.y[k]), float(DATA.u[k]), float(DATA.r[k])
            w.write("/clid/y", enc_y.encode(stamp, [y]), 2 * k + 1, stamp)
            w.write("/clid/u", enc_u.encode(stamp, [u, u, r, 0.0, y]), 2 * k + 2, stamp)
    rc, out, err = run_cli("identify", str(path), "--json", "--max-gap-samples", "500")
    assert rc == 0, err
    res = json.loads(out)
    assert res["recording"]["alignment"]["time_base_restarts"] == 1
    assert res["recording"]["alignment"]["gap_samples"] == 500
    assert res["samples"] == len(DATA) + 500


@pytest.mark.parametrize("path", ["add", "add_samples"])
def test_a_kernel_arithmetic_failure_stops_as_a_divergence(path: str) -> None:
    """``lam1 = 1e-300`` made the kernel raise ``ZeroDivisionError`` (a traceback offline, the
    node's end live); whatever lets such a value through, the identifier stops as diverged."""
    from clid_ros.core.estimators import GainSchedule

    cfg = EstimatorConfig("afcloe", 2, 2, 0, schedule=GainSchedule(lam1=1e-300))
    ident = identifier(config=cfg)
    n = len(DATA)
    if path == "add":
        for k in range(n):
            for m in pair(k):
                ident.add(*m)
    else:
        ident.add_samples(np.arange(n) * T, DATA.y, DATA.u, DATA.r)
    assert ident.error is not None and "ZeroDivisionError" in ident.error
    assert ident.samples < n  # stopped
    ident.reset()
    assert ident.error is None
