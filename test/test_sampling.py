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
                at_anchor: tuple[str, ...] = (),
                ) -> tuple[list[tuple[int, dict[str, float] | None]], dict[str, int],
                           dict[str, int]]:  # fmt: skip
    """Per instant, by a scan of every arrival: the latest value of each signal received at or
    before it — for a signal of ``at_anchor``, the latest received before the ``y`` held there —
    (None when one has none yet or one is older than ``stale`` periods), and the stale
    counts."""
    out: list[tuple[int, dict[str, float] | None]] = []
    counts = {s: 0 for s in SIGNALS}
    repeats = {s: 0 for s in SIGNALS}
    before: dict[str, int] = {}  # the arrival held at the previous instant
    for t in instants:
        latest: dict[str, tuple[int, float]] = {}
        held: dict[str, int] = {}
        for i, (s, ta, v) in enumerate(arrivals):  # in arrival order: a later one wins a tie
            if ta <= t and s not in at_anchor:
                latest[s] = (ta, v)
                held[s] = i
        if "y" in held:
            for i, (s, ta, v) in enumerate(arrivals[: held["y"]]):
                if s in at_anchor:
                    latest[s] = (ta, v)
                    held[s] = i
        for s, i in held.items():
            repeats[s] += before.get(s) == i
        before = held
        fresh = True
        for s in SIGNALS:
            if s in latest and t - latest[s][0] > stale * T:
                counts[s] += 1
                fresh = False
        if len(latest) < len(SIGNALS) or not fresh:
            out.append((t, None))
        else:
            out.append((t, {s: latest[s][1] for s in SIGNALS}))
    return out, counts, repeats


arrival_lists = st.lists(
    st.tuples(st.sampled_from(SIGNALS), st.integers(0, 40), st.floats(-1e6, 1e6)),
    min_size=1, max_size=60,
)  # fmt: skip


@pytest.mark.property
@given(
    steps=arrival_lists,
    stale=st.integers(1, 4),
    polls=st.lists(st.booleans(), max_size=60),
    at_anchor=st.sampled_from([(), ("r",), ("u", "r")]),
)
def test_samples_equal_a_brute_force_zero_order_hold(
    steps: list[tuple[str, int, float]], stale: int, polls: list[bool],
    at_anchor: tuple[str, ...],
) -> None:  # fmt: skip
    """Random arrivals (times nondecreasing overall, gaps of 0–40 ns at T = 10 ns), sampled at
    random points in between: every grid instant's samples and the stale counters equal the
    brute-force computation, the grid is ``t0 + k·T`` with ``t0`` = first y + T/2."""
    arrivals = []
    t = 0
    for s, dt, v in steps:
        t += dt
        arrivals.append((s, t, v))
    z = ZohSampler(SIGNALS, T, stale_periods=stale, at_anchor=at_anchor)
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
    ref, counts, repeats = brute_force(arrivals, instants, stale, at_anchor)
    assert [g.stamp_ns for g in got] == instants
    assert [(g.stamp_ns, g.values) for g in got] == ref
    assert z.stale == counts
    assert z.repeated == repeats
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
    assert z.repeated == {"y": 0, "u": 20, "r": 0}  # u(9) held at 1050 … 2950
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


# -- the identifier fed from user signals (aligner sources, sampled samples) --------------------


def _loop(n: int = 300, seed: int = 3) -> tuple[object, object]:
    from clid_ros.core.closedloop import simulate
    from clid_ros.core.scenarios import build

    setup = build("simubf", seed=seed, samples=n)
    return setup, simulate(setup)


@pytest.mark.property
@given(order=st.lists(st.permutations([0, 1, 2]), min_size=300, max_size=300),
       grouped=st.booleans())  # fmt: skip
def test_three_topics_paired_by_stamp_equal_offline(order: list[list[int]], grouped: bool) -> None:
    """y, u, r from three topics (kinds y/u/r) or two (y and ur: u and r in one message), each
    instant's messages in a random order: the identifier's estimate equals identify() on the
    loop's samples to 1e-12 (the pairing is exact)."""
    import numpy as np

    from clid_ros.core.estimators import EstimatorConfig, identify
    from clid_ros.core.online import OnlineIdentifier, OnlineSettings

    setup, data = _loop()
    cfg = EstimatorConfig("cloe", 2, 2, 0)
    if grouped:
        kinds, sources = ("y", "ur"), {"y": ("y",), "ur": ("u", "r", "x")}
    else:
        kinds, sources = ("y", "u", "r"), {"y": ("y",), "u": ("u",), "r": ("r", "x")}
    ident = OnlineIdentifier(OnlineSettings(config=cfg, controller=setup.predictor_controller,
                                            kinds=kinds, sources=sources))  # fmt: skip
    for k in range(len(data)):
        vals = {"y": data.y[k], "u": data.u[k], "r": data.r[k], "x": data.r[k]}
        for i in order[k]:
            if i < len(kinds):
                ident.add(kinds[i], k * 1_000_000_000, vals)
    ref, _ = identify(cfg, setup.predictor_controller, data.y, data.r, data.u)
    assert ident.samples == len(data)
    assert np.abs(ident.estimator.theta - ref.theta).max() <= 1e-12


def test_sampled_samples_fed_with_gaps_equal_offline_with_missing_samples() -> None:
    """The loop's messages stamped on receipt (y at k·T + jitter < T/2, u and r right after),
    u lost for 20 periods (18 instants with a u older than 3 periods): the sampler's samples
    fed to the identifier equal identify() on the loop with the stale instants as missing
    samples (NaN rows), to 1e-12."""
    import math
    import random

    import numpy as np

    from clid_ros.core.estimators import EstimatorConfig, identify
    from clid_ros.core.online import OnlineIdentifier, OnlineSettings

    setup, data = _loop()
    cfg = EstimatorConfig("cloe", 2, 2, 0)
    period = 10_000_000
    ident = OnlineIdentifier(OnlineSettings(
        config=cfg, controller=setup.predictor_controller, sample_time=period / 1e9,
        kinds=("s",), sources={"s": ("y", "u", "r", "x")}))  # fmt: skip
    z = ZohSampler(SIGNALS, period, stale_periods=3)
    rnd = random.Random(5)
    gap = range(100, 120)
    fed_k = []

    def feed(now: int) -> None:
        for smp in z.sample_until(now):
            if smp.values is not None:
                v = smp.values
                ident.add("s", smp.stamp_ns, {"y": v["y"], "u": v["u"], "r": v["r"], "x": v["r"]})
                fed_k.append(round((smp.stamp_ns - z.t0) / period))  # type: ignore[operator]

    for k in range(len(data)):
        t = k * period + rnd.randrange(0, period // 3)
        feed(t - 1)
        z.add("y", t, data.y[k])
        if k not in gap:
            z.add("u", t + 1000, data.u[k])
        z.add("r", t + 2000, data.r[k])
    feed(len(data) * period)
    y, r, u = data.y.copy(), data.r.copy(), data.u.copy()
    missing = sorted(set(range(len(data))) - set(fed_k))
    assert z.stale["u"] == len(missing) == 18 and missing == list(range(102, 120))
    y[missing] = r[missing] = u[missing] = math.nan
    ref, _ = identify(cfg, setup.predictor_controller, y, r, u)
    assert ident.samples == len(data)
    assert ident.alignment()["gap_samples"] == 18
    assert np.abs(ident.estimator.theta - ref.theta).max() <= 1e-12


# -- the phase of the grid (a first measurement received late) ----------------------------------


def _late_first_loop_arrivals(first_late_ns: int, seed: int = 4) -> tuple[
        list[tuple[str, int, float]], tuple[object, object, object]]:  # fmt: skip
    """The README's joint loop (test_operating_point's noise-free elbow under its PI) on the
    wire at 100 Hz: y(k) received 0.3–0.5 ms after kT, the PID's answer u(k) 0.3–1.5 ms after
    that, the reference r(k) (the excitation's, half a period ahead) at kT − 5 ms; the first y
    received ``first_late_ns`` late (the receiver still busy starting)."""
    import random

    from .test_operating_point import joint_loop

    y, u, r = joint_loop(n=800)
    rnd = random.Random(seed)
    period = 10_000_000
    arrivals: list[tuple[str, int, float]] = []
    for k in range(y.size):
        ty = k * period + rnd.randrange(300_000, 500_000) + (first_late_ns if k == 0 else 0)
        arrivals.append(("r", k * period - period // 2, float(r[k])))
        arrivals.append(("y", ty, float(y[k])))
        arrivals.append(("u", ty + rnd.randrange(300_000, 1_500_000), float(u[k])))
    arrivals.sort(key=lambda a: a[1])
    return arrivals, (y, u, r)


def _sampled_theta(arrivals: list[tuple[str, int, float]], phase_lock: int) -> tuple[
        object, ZohSampler]:  # fmt: skip
    from .test_operating_point import identifier

    z = ZohSampler(SIGNALS, 10_000_000, at_anchor=("r",), phase_lock=phase_lock)
    ident = identifier("first")

    def feed(now: int) -> None:
        for smp in z.sample_until(now):
            if smp.values is not None:
                w = smp.values
                ident.add("y", smp.stamp_ns, {"y": w["y"]})
                ident.add("u", smp.stamp_ns, {"u": w["u"], "r": w["r"]})

    for s, t, v in arrivals:
        feed(t - 1)
        z.add(s, t, v)
    feed(arrivals[-1][1] + 5_000_000)
    return ident.estimator.theta, z


@pytest.mark.parametrize("first_late_ms", [0.0, 2.0, 5.6, 7.0, 9.5])
def test_phase_locked_on_regular_arrivals_samples_the_loop_as_it_ran(first_late_ms: float) -> None:
    """The first y received up to 9.5 ms (0.95 T) late: with the phase locked on 20 regular
    arrivals every instant pairs y(k) with the PID's u(k) and the r(k) it used — the estimate
    equals the block identification of the loop's own samples from the first one sampled on,
    to 1e-12 — and ``first_offset_ns`` says how late the first came. Locked on the first
    arrival alone (``phase_lock = 1``) a first y 5 ms late puts the grid among the y arrivals:
    instants hold y(k) or y(k − 1) as the arrival jitter falls (counted in ``repeated_y``) and
    the estimate is off."""
    import numpy as np

    from .test_operating_point import A_TRUE, block_theta

    late = round(first_late_ms * 1e6)
    arrivals, (y, u, r) = _late_first_loop_arrivals(late)
    theta, z = _sampled_theta(arrivals, phase_lock=20)
    # the first y more than T/2 late counts as in y(1)'s slot: superseded by y(1) there
    skip = y.size - z.fed  # type: ignore[attr-defined]
    assert skip == (late > 5_000_000)
    ref = block_theta("first", y[skip:], u[skip:], r[skip:])  # type: ignore[index]
    np.testing.assert_allclose(theta, ref, rtol=0, atol=1e-12)
    assert abs(theta[0] + A_TRUE) < 1e-4  # noise-free: the recursion converged
    assert z.repeated == {"y": 0, "u": 0, "r": 0}
    offset_ms = z.first_offset_ns / 1e6
    assert abs(offset_ms - (first_late_ms - 10.0 * skip)) < 0.3


def test_grid_on_the_first_arrival_alone_falls_among_the_y_arrivals() -> None:
    """The first y 5 ms late and the grid locked on it alone (``phase_lock = 1``): the
    instants sit among the y arrivals (0.3–0.5 ms after kT) and hold y(k) or y(k − 1) as the
    jitter falls — hundreds of repeats, the estimate off; locked on 20 regular arrivals, no
    repeat of y."""
    from .test_operating_point import A_TRUE

    arrivals, _ = _late_first_loop_arrivals(5_000_000)
    old, z1 = _sampled_theta(arrivals, phase_lock=1)
    assert z1.repeated["y"] > 100 and abs(old[0] + A_TRUE) > 1e-3, (z1.repeated, old)
    _, z20 = _sampled_theta(arrivals, phase_lock=20)
    assert z20.repeated["y"] == 0


@pytest.mark.property
@given(
    phase=st.integers(0, 9_999),
    jitter=st.integers(0, 2_000),
    burst=st.integers(0, 15),
    first_late=st.integers(0, 30_000),
    seed=st.integers(0, 10**6),
)
def test_locked_phase_is_the_typical_arrival(phase: int, jitter: int, burst: int,
                                             first_late: int, seed: int) -> None:  # fmt: skip
    """y at ``kT + phase + U(0, jitter)`` (T = 10 µs here, in ns), its first ``burst`` messages
    queued and received together after ``first_late``: the locked phase (``t0 − T/2``) is
    within the span of the regular arrivals' phases (circularly), and the first offset is the
    first arrival's distance from its slot."""
    import random

    rnd = random.Random(seed)
    period = 10_000
    z = ZohSampler(SIGNALS, period, phase_lock=20)
    t_burst = phase + first_late
    times = []
    for k in range(200):
        t = k * period + phase + rnd.randrange(0, jitter + 1)
        if k < burst:
            t = max(t, t_burst + k)
        times.append(t)
    times.sort()
    for t in times:
        z.add("y", t, 0.0)
        if z.t0 is not None:
            break
    assert z.t0 is not None
    locked = (z.t0 - period // 2 - phase) % period  # the locked phase after `phase`
    assert locked <= jitter or locked >= period - 1, (locked, jitter)
    assert (times[0] - z.first_offset_ns - phase) % period <= jitter + 1 or (
        times[0] - z.first_offset_ns - phase
    ) % period >= period - 1
