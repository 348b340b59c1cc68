"""The online identifier (clid_ros.core.online): one path from a sample to an estimate.

Its three ways in — one message at a time (the live node), message batches (a recording) and
paired samples (a CSV file) — are pinned to each other on random message streams, and the
per-sample policy (gaps, NaN, cadence, history, finish) to an independent re-computation with
the bare estimator.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core.alignment import CHANNELS, MessageBatch, SampleAligner
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import ALGORITHMS, Estimator, EstimatorConfig
from clid_ros.core.online import Events, OnlineIdentifier, OnlineSettings
from clid_ros.core.scenarios import build
from clid_ros.core.validation import validate

T = 1_000_000  # ns: 1 ms sample period of the synthetic streams
SETUP = build("simubf", seed=11, samples=400)
DATA = simulate(SETUP)
CTRL = SETUP.predictor_controller
Message = tuple[str, int, dict[str, float]]


def y_msg(k: int, y: float | None = None) -> Message:
    return ("y", k * T, {"y": float(DATA.y[k]) if y is None else y})


def u_msg(k: int) -> Message:
    # the controller's message also carries the measurement it answered ("y"): the plant's
    # own message is the measurement of record when both are paired
    return ("u", k * T, {"u": float(DATA.u[k]), "u_c": float(DATA.u[k]),
                         "r": float(DATA.r[k]), "x": 0.0, "y": -99.0})  # fmt: skip


class Log(Events):
    """Every event, in order (rejections as totals: a batch reports them at once)."""

    def __init__(self) -> None:
        self.events: list[tuple[Any, ...]] = []
        self.rejected_total: dict[str, int] = {}
        self.stamps: list[int] = []
        self.yhat: list[float] = []
        self.eps0: list[float] = []

    def rejected(self, what: str, kind: str, stamp_ns: int | None, total: int) -> None:
        self.rejected_total[what] = total

    def gap(self, stamp_ns: int, missing: int) -> None:
        self.events.append(("gap", stamp_ns, missing))

    def nonfinite(self, stamp_ns: int, y: float, r: float) -> None:
        self.events.append(("nonfinite", stamp_ns))

    def estimate(self, stamp_ns: int, yhat: float, eps0: float, samples: int) -> None:
        self.stamps.append(stamp_ns)
        self.yhat.append(yhat)
        self.eps0.append(eps0)

    def block(self, stamps: Any, yhat: Any, eps0: Any, theta: Any) -> None:
        self.stamps += stamps.tolist()
        self.yhat += yhat.tolist()
        self.eps0 += eps0.tolist()

    def validation_due(self, request: Any) -> None:
        self.events.append(("validate", request.stamp_ns, request.samples, request.y.size))

    def diverged(self, stamp_ns: int, reason: str) -> None:
        self.events.append(("diverged", stamp_ns))

    def finished(self, stamp_ns: int) -> None:
        self.events.append(("finished", stamp_ns))


def settings(**kw: Any) -> OnlineSettings:
    base: dict[str, Any] = {"config": EstimatorConfig("afcloe", 2, 2, 0), "controller": CTRL,
                            "sample_time": T / 1e9}  # fmt: skip
    base.update(kw)
    return OnlineSettings(**base)


def batch_of(messages: list[Message], kinds: tuple[str, ...] = ("y", "u")) -> MessageBatch:
    return MessageBatch(
        kinds=np.array([kinds.index(k) for k, _, _ in messages], dtype=np.uint8),
        stamps=np.array([s for _, s, _ in messages], dtype=np.int64),
        values=np.array([[v.get(c, math.nan) for c in CHANNELS] for _, _, v in messages],
                        dtype=float).reshape(-1, len(CHANNELS)),
    )  # fmt: skip


def split(messages: list[Message], cuts: list[int]) -> list[list[Message]]:
    edges = [0, *sorted({c for c in cuts if 0 < c < len(messages)}), len(messages)]
    return [messages[a:b] for a, b in itertools.pairwise(edges)]


def per_message(messages: list[Message], **kw: Any) -> tuple[OnlineIdentifier, Log]:
    log = Log()
    ident = OnlineIdentifier(settings(**kw), log)
    for kind, stamp, vals in messages:
        ident.add(kind, stamp, vals)
    return ident, log


def batched(messages: list[Message], cuts: list[int], **kw: Any) -> tuple[OnlineIdentifier, Log]:
    log = Log()
    ident = OnlineIdentifier(settings(**kw), log)
    for part in split(messages, cuts):
        ident.add_batch(batch_of(part))
    return ident, log


def assert_same(a: tuple[OnlineIdentifier, Log], b: tuple[OnlineIdentifier, Log]) -> None:
    (ia, la), (ib, lb) = a, b
    assert np.array_equal(ia.estimator.theta, ib.estimator.theta)
    assert ia.counters() == ib.counters()
    assert ia.alignment() == ib.alignment()
    assert (ia.bad_input_events, ia.ignored_after_finish, ia.finished, ia.last_stamp) == (
        ib.bad_input_events, ib.ignored_after_finish, ib.finished, ib.last_stamp)  # fmt: skip
    assert la.events == lb.events
    assert la.rejected_total == lb.rejected_total
    assert la.stamps == lb.stamps
    assert np.array_equal(la.yhat, lb.yhat, equal_nan=True)
    assert np.array_equal(la.eps0, lb.eps0, equal_nan=True)
    ya, ra, *_ = ia.history.snapshot()
    yb, rb, *_ = ib.history.snapshot()
    assert np.array_equal(ya, yb, equal_nan=True) and np.array_equal(ra, rb, equal_nan=True)


# -- message streams with every kind of trouble --------------------------------------------------


@st.composite
def streams(draw: st.DrawFn) -> list[Message]:
    n = draw(st.integers(20, 150))
    out: list[Message] = []
    nan_at = set(draw(st.lists(st.integers(0, n - 1), max_size=3)))
    for k in range(n):
        action = draw(st.sampled_from(["pair"] * 12 + ["skip", "u first", "y only", "u only",
                                                       "dup y", "dup u", "stale"]))  # fmt: skip
        y = y_msg(k, math.nan if k in nan_at else None)
        if action == "skip":
            continue
        if action == "u first":
            out += [u_msg(k), y]
        elif action == "y only":
            out.append(y)
        elif action == "u only":
            out.append(u_msg(k))
        else:
            out += [y, u_msg(k)]
        if action == "dup y":
            out.append(y_msg(k, 5.0))
        elif action == "dup u":
            out.append(u_msg(k))
        elif action == "stale" and k > 3:
            out.append(y_msg(k - 3))
    if draw(st.booleans()):  # a stretch where y runs ahead of u
        m = draw(st.integers(1, 30))
        out += [y_msg(k) for k in range(n, n + m)] + [u_msg(k) for k in range(n, n + m)]
    return out


@pytest.mark.property
@given(
    messages=streams(),
    cuts=st.lists(st.integers(0, 400), max_size=6),
    validate_every=st.sampled_from([0, 7, 50]),
    samples=st.sampled_from([0, 30, 90]),
    history=st.sampled_from([10, 64, 1000]),
    algorithm=st.sampled_from(list(ALGORITHMS)),
)
def test_message_by_message_equals_batches(
    messages: list[Message], cuts: list[int], validate_every: int, samples: int, history: int,
    algorithm: str,
) -> None:  # fmt: skip
    """What the live node does (one message at a time) = what clid identify does (batches)."""
    kw = {"validate_every": validate_every, "samples": samples, "history": history,
          "config": EstimatorConfig(algorithm, 2, 2, 0)}  # fmt: skip
    assert_same(per_message(messages, **kw), batched(messages, cuts, **kw))


@pytest.mark.property
@given(messages=streams(), cuts=st.lists(st.integers(0, 400), max_size=6),
       max_pending=st.sampled_from([3, 10000]))  # fmt: skip
def test_aligner_batches_equal_messages_one_by_one(
    messages: list[Message], cuts: list[int], max_pending: int
) -> None:
    one = SampleAligner(("y", "u"), T, max_pending=max_pending)
    rows = [s for m in messages for s in one.add(*m)]
    many = SampleAligner(("y", "u"), T, max_pending=max_pending)
    blocks = [many.add_batch(batch_of(part)) for part in split(messages, cuts)]
    got = [(s, m, tuple(v)) for b in blocks for s, m, v in zip(b.stamps.tolist(),
           b.missing.tolist(), b.values.tolist(), strict=True)]  # fmt: skip
    want = [(r.stamp_ns, r.missing_before, r.values) for r in rows]
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert g[:2] == w[:2] and np.array_equal(g[2], w[2], equal_nan=True)
    assert one.counters == many.counters
    assert one.pending == many.pending


def regular(n: int, start: int = 0) -> list[Message]:
    return [m for k in range(start, start + n) for m in (y_msg(k), u_msg(k))]


def test_a_regular_recording_is_paired_the_numpy_way_across_batches() -> None:
    messages = regular(300)
    al = SampleAligner(("y", "u"), T)
    for a in range(0, len(messages), 77):  # cuts between a y and its u: pending carried over
        al.add_batch(batch_of(messages[a : a + 77]))
    assert al.batches_per_message == 0 and al.batches_vectorised == 8
    assert al.counters.samples == 300 and al.pending == 0
    al.add_batch(batch_of([y_msg(300), y_msg(300, 2.0), u_msg(300)]))  # a duplicate
    assert al.batches_per_message == 1 and al.counters.duplicates == 1


def test_the_plant_y_is_the_measurement_of_record() -> None:
    ident, _ = per_message(regular(50))
    y, *_ = ident.history.snapshot()
    assert np.array_equal(y, DATA.y[:50])  # not the -99 the controller's message carries
    alone = OnlineIdentifier(settings(kinds=("u",)))
    for k in range(50):
        alone.add("u", k * T, {**u_msg(k)[2], "y": float(DATA.y[k])})
    assert np.array_equal(alone.estimator.theta, ident.estimator.theta)


# -- the policy against the bare estimator --------------------------------------------------------


def test_gaps_nan_and_cadence_against_the_bare_estimator() -> None:
    skip = {20, 21, 22, 130}
    messages = [m for k in range(200) if k not in skip
                for m in (y_msg(k, math.nan if k == 50 else None), u_msg(k))]  # fmt: skip
    ident, log = per_message(messages, validate_every=40, samples=180, history=64)
    est = Estimator(EstimatorConfig("afcloe", 2, 2, 0), CTRL)
    ys, rs = [], []
    for k in range(180):  # gaps are fed as missing samples: the count includes them
        y = math.nan if k in skip or k == 50 else float(DATA.y[k])
        r = math.nan if k in skip else float(DATA.r[k])
        est.update(y, r, math.nan if k in skip else float(DATA.u[k]))
        ys.append(y)
        rs.append(r)
    assert np.array_equal(ident.estimator.theta, est.theta)
    cnt = ident.counters()
    assert cnt["skipped_nonfinite_y"] == 5 and cnt["held_nonfinite_r"] == 4
    assert ident.alignment()["gap_samples"] == 4
    # validations after 40, 80, 120, 160 samples (sample k is the (k+1)-th), finished at 180
    assert [e for e in log.events if e[0] == "validate"] == [
        ("validate", (n - 1) * T, n, min(n, 64)) for n in (40, 80, 120, 160)
    ]
    assert ("finished", 179 * T) in log.events and ident.finished
    assert ident.ignored_after_finish == 200 - 180  # every later sample, none of them fed
    assert ("gap", 23 * T, 3) in log.events and ("nonfinite", 50 * T) in log.events
    assert ident.bad_input_events == 3  # two gaps and one NaN
    y, r, *_ = ident.history.snapshot()  # the last 64 samples fed, gaps as NaN
    assert np.array_equal(y, ys[-64:], equal_nan=True) and np.array_equal(
        r, rs[-64:], equal_nan=True
    )


def test_a_gap_over_a_cadence_point_skips_that_validation() -> None:
    messages = [m for k in range(60) if k not in (9, 10) for m in (y_msg(k), u_msg(k))]
    _, log = per_message(messages, validate_every=10)
    assert [e[2] for e in log.events if e[0] == "validate"] == [20, 30, 40, 50, 60]


def test_final_validation_is_validate_on_the_history() -> None:
    ident, _ = per_message(regular(400), history=300)
    val = ident.validate_final()
    m = ident.estimator.model()
    ref = validate(m.A, m.B, CTRL, DATA.y[100:400], DATA.r[100:400], na=2, nb=2, d=0)
    assert val.as_dict() == ref.as_dict()
    assert ident.last_validation is val


def test_reset_starts_over_and_clears_the_alignment() -> None:
    ident, _ = per_message(regular(100))
    ident.add(*y_msg(500, 0.0))  # pending when the reset comes: dropped by it (counted as lost)
    ident.reset()
    assert ident.samples == 0 and ident.history.count == 0 and ident.resets == 1
    assert ident.aligner.pending == 0 and ident.alignment()["lost"] == 1
    ident.add(*y_msg(50))  # older than before the reset: the time base was forgotten
    assert ident.alignment()["out_of_order"] == 0
    for m in regular(100, start=100):
        ident.add(*m)
    fresh, _ = per_message(regular(100, start=100))
    assert np.array_equal(ident.estimator.theta, fresh.estimator.theta)


def test_samples_already_paired_equal_messages() -> None:
    a, la = per_message(regular(300), validate_every=50)
    log = Log()
    b = OnlineIdentifier(settings(validate_every=50), log)
    for lo in range(0, 300, 64):
        hi = min(lo + 64, 300)
        b.add_samples(np.arange(lo, hi) * T, DATA.y[lo:hi], DATA.u[lo:hi], DATA.r[lo:hi])
    assert np.array_equal(a.estimator.theta, b.estimator.theta)
    assert la.events == log.events and la.stamps == log.stamps


def test_settings_are_checked() -> None:
    from clid_ros.core.errors import ParameterError

    for bad in ({"injection": "foo"}, {"sample_time": 0.0}, {"sample_time": math.nan},
                {"history": 3}, {"samples": -1}, {"validate_every": 1.5}):  # fmt: skip
        with pytest.raises(ParameterError):
            settings(**bad)


@pytest.mark.parametrize(
    ("cuts", "kw"),
    [([50, 121, 200], {}), ([122], {}), ([], {"validate_every": 61}), ([], {"samples": 61}),
     ([122], {"validate_every": 61, "samples": 61})],
)  # fmt: skip
def test_divergence_stops_both_ways_at_the_same_sample(cuts: list[int], kw: Any) -> None:
    """A y of 1e200 blows θ̂ past the limit: the identifier stops at that sample, live and
    offline (also when it is the last of a batch or of a cadence segment), and says so; later
    samples are not fed until reset."""
    messages = [m for k in range(120) for m in (y_msg(k, 1e200 if k == 60 else None), u_msg(k))]
    messages += [y_msg(120, math.nan), u_msg(120)]  # a NaN after it: never fed, never reported
    a, la = per_message(messages, **kw)
    b, lb = batched(messages, cuts, **kw)
    assert_same((a, la), (b, lb))
    assert ("nonfinite", 120 * T) not in lb.events and b.bad_input_events == 0
    assert ("diverged", 60 * T) in la.events and a.samples == 61
    assert a.error is not None and "diverged at stamp 60000000 ns" in a.error
    a.add(*y_msg(120))
    a.add(*u_msg(120))
    assert a.samples == 61  # stopped
    a.reset()
    assert a.error is None and not a.estimator.diverged
    a.add(*y_msg(121))
    a.add(*u_msg(121))
    assert a.samples == 1


def test_identify_of_diverging_data_is_a_one_line_error(tmp_path: Any) -> None:
    import subprocess
    import sys

    from clid_ros.io.csvio import write_csv

    data = simulate(build("simubf", seed=1, samples=200))
    data.y[100] = 1e200
    path = tmp_path / "bad.csv"
    write_csv(path, data)
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", "identify", str(path),
                           "--scenario", "simubf"], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "diverged" in lines[0] and "Traceback" not in proc.stderr


def test_a_halted_identifier_aligns_and_counts_but_feeds_nothing() -> None:
    ident, _ = per_message(regular(30))
    ident.halt("inconsistent controller description")
    for m in [*regular(10, start=30), y_msg(39)]:  # the last one a duplicate
        ident.add(*m)
    assert ident.samples == 30 and ident.alignment()["samples"] == 40
    assert ident.alignment()["duplicates"] == 1
    ident.reset()
    for m in regular(10, start=40):
        ident.add(*m)
    assert ident.samples == 10 and ident.error is None
