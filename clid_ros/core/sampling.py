"""Zero-order-hold sampling of signals that arrive unstamped, on a grid of the sample period.

A signal read from a headerless message (``Float64MultiArray``, ``Twist``) has no sample stamp:
it is stamped on receipt. Such signals cannot be paired by stamp
(:class:`~clid_ros.core.alignment.SampleAligner`); :class:`ZohSampler` samples each of them on one
grid instead, the way a digital controller sees its inputs: at the grid instant

    t_k = t0 + k·T,   k = 0, 1, …,   t0 = φ + T/2,

the sample of signal ``s`` is the latest value of ``s`` received at or before ``t_k``
(zero-order hold). The grid sits half a period after the ``y`` arrivals: when ``y(k)`` arrives
at about ``kT`` and the controller's answer ``u(k)`` (and its reference ``r(k)``) right after
it, both are in at ``kT + T/2``, and ``y(k+1)`` is not yet — so a loop whose messages are late by
less than ``T/2`` is sampled exactly as its controller ran.

**The phase φ of the ``y`` arrivals** (``phase_lock``, default 1) is locked on ``phase_lock``
*regular* arrivals of ``y``: those that come between ``T/2`` and ``3T/2`` after the previous one
(an arrival of a burst — messages queued while the receiver was busy, delivered together — says
nothing of the phase and is left out). With ``a_j`` their times and ``ψ`` the circular mean of
their phases ``2π (a_j mod T)/T``, the offsets ``o_j = wrap(a_j − ψ)`` to ``[−T/2, T/2)`` form one
cluster around 0 and φ is their median: the arrival phase of a typical ``y``, whatever the first
one did. ``t0`` is the first instant of that phase after the first ``y`` arrival's slot,
``t0 = a_1 − wrap(a_1 − φ) + T/2``; no instant is sampled before φ is locked (the arrivals are
kept and sampled once it is). With ``phase_lock = 1`` the first ``y`` sets the grid,
``t0 = a_1 + T/2`` — a first measurement received late (the receiver still busy starting, a
queued message) then misplaces the whole grid: when ``t0`` falls among the ``y`` arrivals, the
instants hold ``y(k)`` or ``y(k−1)`` as the arrival jitter falls (hundreds of ``repeated_y`` in
800 samples, ``test/test_sampling.py``); among the controller's answers, ``u(k)`` or ``u(k−1)``.
The estimator locks on 20 (its ``phase_lock`` parameter).
:attr:`ZohSampler.first_offset_ns` is how late the first ``y`` came against its slot.

**The reference as the controller saw it** (``at_anchor``; the estimator gives ``("r",)`` for
a reference on a topic of its own, its ``r_sample_point`` parameter):
the controller computes ``u(k)`` when the measurement ``y(k)`` comes in, with the reference it
holds at that moment, and a reference published on a grid of its own (the excitation node, a
planner) may change between that moment and ``t_k``. So a signal of ``at_anchor`` is sampled
not at ``t_k`` but as it was when the anchor's value held at ``t_k`` arrived: its latest value
received *before* that ``y`` (in arrival order). Sampled at ``t_k`` instead, a reference whose
grid is phased in the first half of the period would be taken one sample early at every
instant — the example joint loop of the README gave θ = [−0.672, 0.0845] for [−0.9753,
0.0494] that way.

**Stale signals.** A signal whose latest value at ``t_k`` is older than ``stale_periods``
periods (``t_k − t_last > stale_periods·T``) is *stale* at ``t_k``: each such instant counts once
in that signal's counter (:attr:`ZohSampler.stale`), and the sample is **not fed** (its
:attr:`ZohSample.values` is None): the estimator sees a gap there (the aligner's missing
samples, so the predictor's time base stays right) instead of a held value fed silently. Before
every signal has its first value nothing is fed (counted in :attr:`ZohSampler.waiting`).

**Repeated values.** An instant whose held value of a signal is the same arrival as at the
previous instant counts in :attr:`ZohSampler.repeated` (a stale instant too): with one value
per period, a repeat means that value came more than ``T/2`` late (or was lost) — the sample
of another instant was taken; in a loop whose messages are in time the counters stay at 0.

Arrival times are the receiver's clock; per signal they are taken in the order given, a time
earlier than the signal's previous one counts as that previous time (a clock step back).
No ROS import: the estimator node drives it from a timer (``sample_until(now)``), a test from
a list of arrivals.
"""

from __future__ import annotations

import cmath
import math
import statistics
from collections import deque
from dataclasses import dataclass, field

from .errors import ParameterError

#: instants one :meth:`ZohSampler.sample_until` call produces at most; a longer stretch (the
#: clock jumped ahead) is skipped, counted in :attr:`ZohSampler.skipped`
DEFAULT_MAX_INSTANTS = 10_000


@dataclass(frozen=True)
class ZohSample:
    """The samples at grid instant ``stamp_ns``: ``values`` (``{signal: value}``; None when
    the sample is not fed: a stale signal, or one without a first value yet), ``stale`` the
    signals stale at this instant, ``age_ns`` the age of each signal's held value (None before
    its first value)."""

    stamp_ns: int
    values: dict[str, float] | None
    stale: tuple[str, ...]
    age_ns: dict[str, int | None]


@dataclass
class ZohSampler:
    """Zero-order-hold samples of ``signals`` on the grid ``t0 + k·T`` (see the module
    docstring); ``anchor`` is the signal whose first arrival fixes ``t0``."""

    signals: tuple[str, ...]
    sample_period_ns: int
    stale_periods: int = 3
    anchor: str = "y"
    #: signals sampled at the arrival of the anchor value the instant holds (see above)
    at_anchor: tuple[str, ...] = ()
    max_instants: int = DEFAULT_MAX_INSTANTS
    #: regular anchor arrivals the grid's phase is locked on (module docstring)
    phase_lock: int = 1
    #: stale instants per signal (each instant counts once per signal stale at it)
    stale: dict[str, int] = field(default_factory=dict)
    #: instants per signal whose held value is the one of the previous instant
    repeated: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.signals or len(set(self.signals)) != len(self.signals):
            raise ParameterError(f"signals must be distinct names, got {self.signals}")
        if self.anchor not in self.signals:
            raise ParameterError(f"anchor {self.anchor!r} is not one of {self.signals}")
        if self.anchor in self.at_anchor or not set(self.at_anchor) <= set(self.signals):
            raise ParameterError(f"at_anchor {self.at_anchor} must be signals other than the "
                                 f"anchor {self.anchor!r}")  # fmt: skip
        if isinstance(self.sample_period_ns, bool) or int(self.sample_period_ns) <= 0:
            raise ParameterError(f"sample period must be > 0 ns, got {self.sample_period_ns}")
        for name in ("stale_periods", "max_instants", "phase_lock"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {val!r}")
        self.stale = {s: 0 for s in self.signals}
        self.repeated = {s: 0 for s in self.signals}
        #: per signal: its arrivals (time, value, number) not yet superseded at the last instant
        self._arrivals: dict[str, deque[tuple[int, float, int]]] = {
            s: deque() for s in self.signals
        }
        #: per signal: the number of the arrival held at the previous instant (-1: none)
        self._held: dict[str, int] = {s: -1 for s in self.signals}
        self._last_t: dict[str, int | None] = {s: None for s in self.signals}
        self.t0: int | None = None
        #: the next grid instant's index
        self.k = 0
        #: grid instants sampled, fed (every signal fresh), waiting (a signal had no value yet),
        #: skipped (beyond ``max_instants`` in one call)
        self.instants = 0
        self.fed = 0
        self.waiting = 0
        self.skipped = 0
        self.arrivals = 0
        self.clock_steps_back = 0
        #: the anchor's first arrival, and its regular arrivals until the phase is locked
        self._first_anchor: int | None = None
        self._last_anchor: int | None = None
        self._lock_times: list[int] = []
        #: how late the first anchor value came against its slot (ns; 0 before the lock)
        self.first_offset_ns = 0

    @property
    def period_ns(self) -> int:
        return int(self.sample_period_ns)

    @property
    def next_instant_ns(self) -> int | None:
        """The next grid instant (None before the first ``anchor`` value)."""
        return None if self.t0 is None else self.t0 + self.k * self.period_ns

    def add(self, signal: str, t_ns: int, value: float) -> None:
        """One value of ``signal`` received at ``t_ns``."""
        try:
            q = self._arrivals[signal]
        except KeyError:
            raise ParameterError(f"unknown signal {signal!r}; expected one of "
                                 f"{self.signals}") from None  # fmt: skip
        t = int(t_ns)
        last = self._last_t[signal]
        if last is not None and t < last:
            self.clock_steps_back += 1
            t = last
        self._last_t[signal] = t
        self.arrivals += 1
        q.append((t, float(value), self.arrivals))
        if self.t0 is None and signal == self.anchor:
            self._lock_phase(t)

    def _lock_phase(self, t: int) -> None:
        """One anchor arrival before the lock (module docstring: the phase φ). The lock also
        comes ``2·phase_lock`` periods after the first arrival with fewer regular arrivals (an
        anchor faster or slower than the grid: its phase matters little), on those it has."""
        T = self.period_ns
        prev, self._last_anchor = self._last_anchor, t
        if self._first_anchor is None:
            self._first_anchor = t
        if prev is None or T // 2 <= t - prev <= T + T // 2:
            self._lock_times.append(t)
        first = self._first_anchor
        if len(self._lock_times) < self.phase_lock and t - first < 2 * self.phase_lock * T:
            return
        times = self._lock_times
        mean = sum(cmath.exp(2j * math.pi * (a % T) / T) for a in times)
        psi = round((cmath.phase(mean) / (2 * math.pi)) % 1.0 * T)
        phi = psi + round(statistics.median(_wrap(a - psi, T) for a in times))
        self.first_offset_ns = _wrap(first - phi, T)
        self.t0 = first - self.first_offset_ns + T // 2
        self._lock_times = []

    def sample(self) -> ZohSample:
        """The samples at the next grid instant (the caller knows it has come: no arrival at
        or before it is still to be added)."""
        instant = self.next_instant_ns
        if instant is None:
            raise ParameterError(f"no grid yet: no {self.anchor!r} value arrived")
        self.k += 1
        self.instants += 1
        limit = self.stale_periods * self.period_ns
        values: dict[str, float] = {}
        ages: dict[str, int | None] = {}
        stale = []
        complete = True
        # the anchor first: its held arrival is where the at_anchor signals are sampled
        anchor_q = self._arrivals[self.anchor]
        while len(anchor_q) >= 2 and anchor_q[1][0] <= instant:
            anchor_q.popleft()
        anchor_number = anchor_q[0][2] if anchor_q and anchor_q[0][0] <= instant else None
        for s, q in self._arrivals.items():
            if s in self.at_anchor:
                if anchor_number is None:
                    ages[s] = None
                    complete = False
                    continue
                while len(q) >= 2 and q[1][2] < anchor_number:
                    q.popleft()
                if not q or q[0][2] > anchor_number:
                    ages[s] = None
                    complete = False
                    continue
            else:
                while len(q) >= 2 and q[1][0] <= instant:
                    q.popleft()
            if not q or q[0][0] > instant:
                ages[s] = None
                complete = False
                continue
            t, v, number = q[0]
            if number == self._held[s]:
                self.repeated[s] += 1
            self._held[s] = number
            ages[s] = instant - t
            values[s] = v
            if instant - t > limit:
                stale.append(s)
                self.stale[s] += 1
        if not complete:
            self.waiting += 1
            return ZohSample(instant, None, tuple(stale), ages)
        if stale:
            return ZohSample(instant, None, tuple(stale), ages)
        self.fed += 1
        return ZohSample(instant, values, (), ages)

    def sample_until(self, now_ns: int) -> list[ZohSample]:
        """The samples of every grid instant at or before ``now_ns`` not sampled yet; more than
        ``max_instants`` of them (the clock jumped ahead): the older ones are skipped
        (counted), the grid goes on from the last ``max_instants``."""
        if self.t0 is None or now_ns < self.t0 + self.k * self.period_ns:
            return []
        due = (int(now_ns) - self.t0) // self.period_ns + 1 - self.k
        if due > self.max_instants:
            skip = due - self.max_instants
            self.k += skip
            self.skipped += skip
            instant = self.t0 + (self.k - 1) * self.period_ns
            for s, q in self._arrivals.items():  # what the skipped instants held
                if s not in self.at_anchor:  # (those are popped at the next sample)
                    while len(q) >= 2 and q[1][0] <= instant:
                        q.popleft()
        out = []
        while self.t0 + self.k * self.period_ns <= now_ns:
            out.append(self.sample())
        return out

    def counters(self) -> dict[str, int]:
        """``stale_<signal>`` per signal, and the grid's counts."""
        out = {f"stale_{s}": n for s, n in self.stale.items()}
        out.update({f"repeated_{s}": n for s, n in self.repeated.items()})
        out.update(instants=self.instants, fed=self.fed, waiting=self.waiting,
                   skipped=self.skipped, arrivals=self.arrivals,
                   clock_steps_back=self.clock_steps_back,
                   first_offset_us=self.first_offset_ns // 1000)  # fmt: skip
        return out


def _wrap(dt: int, period: int) -> int:
    """``dt`` wrapped to ``[−period/2, period/2)``."""
    return (dt + period // 2) % period - period // 2
