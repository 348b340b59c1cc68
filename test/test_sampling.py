"""ZohSampler (clid_ros/core/sampling.py) against an independent brute-force zero-order hold."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core.errors import ParameterError
from clid_ros.core.sampling import ZohSampler

SIGNALS = ("y", "u", "r")
T = 10


def brute_force(arrivals: list[tuple[str, int, float]], instants: list[int], stale: int,
                ) -> tuple[list[tuple[int, dict[str, float] | None]], dict[str, int]]:  # fmt: skip
    """Per instant, by a scan of every arrival: the latest value of each signal received at or
    before it (None when one has none yet or one is older than ``stale`` periods), and the
    stale counts."""
    out: list[tuple[int, dict[str, float] | None]] = []
    counts = {s: 0 for s in SIGNALS}
    for t in instants:
        latest: dict[str, tuple[int, float]] = {}
        for s, ta, v in arrivals:  # in arrival order: a later one at the same time wins
            if ta <= t:
                latest[s] = (ta, v)
        fresh = True
        for s in SIGNALS:
            if s in latest and t - latest[s][0] > stale * T:
                counts[s] += 1
                fresh = False
        if len(latest) < len(SIGNALS) or not fresh:
            out.append((t, None))
        else:
            out.append((t, {s: latest[s][1] for s in SIGNALS}))
    return out, counts


arrival_lists = st.lists(
    st.tuples(st.sampled_from(SIGNALS), st.integers(0, 40), st.floats(-1e6, 1e6)),
    min_size=1, max_size=60,
)  # fmt: skip


@pytest.mark.property
@given(steps=arrival_lists, stale=st.integers(1, 4), polls=st.lists(st.booleans(), max_size=60))
def test_samples_equal_a_brute_force_zero_order_hold(
    steps: list[tuple[str, int, float]], stale: int, polls: list[bool]
) -> None:
    """Random arrivals (times nondecreasing overall, gaps of 0–40 ns at T = 10 ns), sampled at
    random points in between: every grid instant's samples and the stale counters equal the
    brute-force computation, the grid is ``t0 + k·T`` with ``t0`` = first y + T/2."""
    arrivals = []
    t = 0
    for s, dt, v in steps:
        t += dt
        arrivals.append((s, t, v))
    z = ZohSampler(SIGNALS, T, stale_periods=stale)
    got = []
    for i, (s, ta, v) in enumerate(arrivals):
        if i < len(polls) and polls[i]:
            got += z.sample_until(ta - 1)  # every arrival so far came before ta
        z.add(s, ta, v)
    end = arrivals[-1][1] + 5 * T
    got += z.sample_until(end)
    ys = [ta for s, ta, _ in arrivals if s == "y"]
    if not ys:
        assert got == [] and z.t0 is None
        return
    t0 = ys[0] + T // 2
    instants = list(range(t0, end + 1, T))
    ref, counts = brute_force(arrivals, instants, stale)
    assert [g.stamp_ns for g in got] == instants
    assert [(g.stamp_ns, g.values) for g in got] == ref
    assert z.stale == counts
    assert z.fed == sum(v is not None for _, v in ref)
    assert z.instants == len(instants)


def test_stale_signal_counted_once_per_instant_and_not_fed() -> None:
    """u stops for 20 periods: the instants at which its value is older than 3 periods are
    counted, not fed; y and r go on; once u is back the samples are fed again."""
    z = ZohSampler(SIGNALS, 100, stale_periods=3)
    fed = []
    for k in range(40):
        z.add("y", k * 100, float(k))
        if not 10 <= k < 30:
            z.add("u", k * 100 + 1, 10.0 * k)
        z.add("r", k * 100 + 2, -float(k))
        fed += z.sample_until(k * 100 + 99)
    values = [s.values for s in fed]
    # u's last value before the stop came at 901: stale at instants 950 + 100 j once
    # 950 + 100 j − 901 > 300, i.e. j >= 3 (1250 … 2950, up to the arrival at 3001)
    assert z.stale == {"y": 0, "u": 18, "r": 0}
    assert [s.stamp_ns for s in fed if s.stale] == list(range(1250, 3000, 100))
    assert values[0] == {"y": 0.0, "u": 0.0, "r": 0.0}
    assert values[11] == {"y": 11.0, "u": 90.0, "r": -11.0}  # held, not yet stale
    assert values[30] == {"y": 30.0, "u": 300.0, "r": -30.0}


def test_nothing_fed_before_every_signal_has_a_value() -> None:
    z = ZohSampler(SIGNALS, 10)
    assert z.sample_until(10**9) == []  # no y: no grid
    z.add("y", 0, 1.0)
    z.add("u", 0, 2.0)
    got = z.sample_until(45)
    assert [s.stamp_ns for s in got] == [5, 15, 25, 35, 45]
    assert all(s.values is None for s in got) and z.waiting == 5
    z.add("r", 50, 3.0)
    (s,) = z.sample_until(55)
    assert s.values is None and s.stale == ("y", "u")  # y and u are 55 ns old: stale too
    assert z.fed == 0


def test_clock_jump_skips_instants_counted() -> None:
    z = ZohSampler(SIGNALS, 10, max_instants=100)
    for s in SIGNALS:
        z.add(s, 0, 1.0)
    got = z.sample_until(10**6)
    assert len(got) == 100 and z.skipped == (10**6 - 5) // 10 + 1 - 100
    assert got[-1].stamp_ns == 999_995


@pytest.mark.parametrize(
    ("kw", "message"),
    [({"signals": ()}, "distinct"), ({"signals": ("y", "y")}, "distinct"),
     ({"anchor": "q"}, "anchor"), ({"sample_period_ns": 0}, "sample period"),
     ({"stale_periods": 0}, "stale_periods")],
)  # fmt: skip
def test_bad_settings_refused(kw: dict[str, object], message: str) -> None:
    args: dict[str, object] = {"signals": SIGNALS, "sample_period_ns": 10, **kw}
    with pytest.raises(ParameterError, match=message):
        ZohSampler(**args)  # type: ignore[arg-type]


def test_unknown_signal_refused() -> None:
    with pytest.raises(ParameterError, match="unknown signal 'q'"):
        ZohSampler(SIGNALS, 10).add("q", 0, 1.0)
