"""Online identification: samples in, estimates out — the one path from a sample to an estimate.

:class:`OnlineIdentifier` is what the estimator node wraps and what ``clid identify`` feeds a
recording or a CSV file into, chunk by chunk; live = offline holds by construction. It owns, per
sample and in this order:

1. **alignment** of the loop messages by stamp (:class:`~clid_ros.core.alignment.SampleAligner`:
   duplicates, stale and lost messages are counted and never fed);
2. **gaps**: ``g`` missing sample instants are fed as ``g`` samples with ``y = r = u = NaN``, so
   the predictor's time base stays right (the estimator skips their update and holds ``r``); a
   gap of more than ``max_gap`` instants, or a sample far behind the last one, **restarts the
   time base** instead: it is fed as ``max_gap`` missing samples, counted
   (``time_base_restarts``) and reported (:meth:`Events.time_base_restarted`), so no stamp
   sequence makes the work grow beyond ``max_gap`` per message;
3. the **NaN policy**: a non-finite ``y`` skips its parameter update, a non-finite excitation is
   held at its previous value (both in the estimator kernel; counted there, and reported here);
4. the **estimate** (:class:`~clid_ros.core.estimators.Estimator`, Landau,
   001_d05c7d16d2c69aac.txt, "The CLOE Algorithms"), the excitation being ``r`` (setpoint
   injection) or ``x`` (actuator injection, ``T = S``); with ``settings.prefilter`` (the
   prediction-error methods RLS, RELS, RML, ROE only) the estimator identifies on ``L y``,
   ``L u``, ``L u_a`` (:class:`~clid_ros.core.prefilter.LoopPrefilter`: after the integrator's
   ``Δy``, not on ``r`` nor on the history; a gap or a non-finite sample restarts the filter
   from rest), and its prediction and ε⁰ are those of ``L y``;
5. the **divergence stop**: a non-finite θ̂ or ``max|θ̂| > divergence_limit`` (checked in the
   kernel after every update) stops the identifier with :attr:`error` set until :meth:`reset`;
6. the **bounded history**: the last ``history`` samples of ``y`` and ``r`` (gaps included), on
   which the model is validated (Landau, 001_d05c7d16d2c69aac.txt, "Validation of models
   identified in closed loop");
7. the **cadence**: with ``n`` the samples fed so far (gaps included), after a sample with
   ``n ≥ samples`` the identifier is finished (later samples are ignored and counted); otherwise
   ``n % validate_every == 0`` requests a periodic validation (:class:`ValidationRequest`: the
   owner runs it in-process or in a worker and hands the result back with
   :meth:`OnlineIdentifier.record_validation`);
8. the **counters** of all of the above.

Three ways in, one contract: :meth:`~OnlineIdentifier.add` (one message: the live node),
:meth:`~OnlineIdentifier.add_batch` (many messages: a recording), and
:meth:`~OnlineIdentifier.add_samples` (samples already paired: a CSV file). The first goes
sample by sample through the estimator's per-sample update, the others through its block run
(the same kernel); a test pins them to each other (same estimates, counters, events). What
happens is reported to an :class:`Events` object (the node logs and publishes; offline ignores).

An identifier may be restricted to the messages stamped in a window (``settings.window``: the
samples of one controller law, :mod:`clid_ros.core.switches`), dropped before the alignment and
counted; :class:`LawRouter` hands each live message to the identification of its law (the
estimator node), ``clid identify --segment K`` feeds a recording through the same window.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import integrator as integ
from .alignment import (
    CHANNELS,
    DEFAULT_MAX_GAP,
    HELD,
    UA,
    AlignedBlock,
    MessageBatch,
    R,
    SampleAligner,
    U,
    X,
    Y,
)  # fmt: skip
from .closedloop import input_deviation
from .errors import DataError, ParameterError
from .estimators import Estimator, EstimatorConfig, Trajectory
from .late import LateAnswers
from .persistence import excitation_order
from .poly import RST
from .prefilter import LoopPrefilter, PrefilterSpec, check_prefilter, refusal
from .switches import StampWindow
from .validation import Thresholds, ValidationResult, validate

#: every stamp
UNBOUNDED = StampWindow()
#: samples kept for validation by default
DEFAULT_HISTORY = 200_000

_REJECTIONS = ("duplicates", "out_of_order", "lost", "overflow")
#: what the estimator kernel may raise on extreme numbers: the identifier stops as diverged
ARITHMETIC_FAILURES = (ZeroDivisionError, OverflowError, FloatingPointError)


OPERATING_POINTS = ("none", "first")


@dataclass
class OperatingPoint:
    """Deviations from where the loop was when the identification started.

    A real loop runs at an operating point (a joint at 0.5 rad/s, a heater at 60 °C), and the
    CLOE predictor starts from rest at zero: fed absolute values, it first predicts a step from 0
    to the operating point that the loop never made, and the estimate takes that transient for
    dynamics (the example joint of the README, at rest at 0.5 rad/s: θ = [−0.9874, 0.0551] for
    [−0.9753, 0.0494], mean of 20 noisy runs of 1500 samples; from deviations [−0.9754, 0.0494],
    spread σ = [0.0013, 0.0005]).
    ``first`` subtracts, from every sample from the first one with a finite ``y`` on, the values
    of that one:

        y′ = y − y₀,  u′ = u − u₀ (and the applied input),  r′ = r − y₀ (setpoint injection;
        with actuator injection the excitation r is left as it is)

    For a controller with integral action and ``T(1) = R(1)`` (every PID with an integral term,
    on the error or on the measurement) the deviations obey the loop's equations exactly: the
    law ``S u = T r − R y`` with ``S(1) = 0`` loses the same constant ``R(1)·y₀`` on both sides
    of ``r − y``, and the plant's rest input ``u₀`` never enters the closed-loop predictor. If
    the loop was not at rest at ``y₀`` (noise, a transient) the difference is an initial
    condition that decays with the closed loop, not a bias. The prediction the estimator
    publishes has ``y₀`` added back (it is compared with the measured ``y``).
    """

    actuator: bool = False
    values: tuple[float, float, float] | None = None  # (y0, u0, r0) once set

    def take(self, y: float, u: float) -> None:
        """The operating point from this sample if it has none yet and ``y`` is finite (``u₀ =
        0`` when ``u`` is not: a recording without the controller's answer)."""
        if self.values is None and math.isfinite(y):
            self.values = (y, u if math.isfinite(u) else 0.0, 0.0 if self.actuator else y)

    def as_dict(self) -> dict[str, float] | None:
        if self.values is None:
            return None
        return dict(zip(("y", "u", "r"), self.values, strict=True))


@dataclass(frozen=True)
class OnlineSettings:
    """What an :class:`OnlineIdentifier` needs to know before the first sample.

    ``controller`` is the RST controller as the predictor sees it (``rst.for_injection``:
    ``T = S`` for actuator injection); ``kinds`` the message kinds paired by stamp (``("y",
    "u")``: the plant's output and the controller's answer; ``("u",)``: the answer alone, which
    carries the measurement too), with ``sources`` the channels each kind gives when they are
    not the default ones (``{"y": ("y",), "ur": ("u", "r")}``: signals read from the user's
    topics, one kind per topic; ``{"s": ("y", "u", "r")}``: samples of
    :class:`~clid_ros.core.sampling.ZohSampler`); ``samples`` the number of samples after which
    the identifier finishes (0 = never); ``validate_every`` the period of the periodic
    validation (0 = none); ``history`` the samples kept for validation; ``max_gap`` the longest
    gap (missing instants) fed as such, a longer one restarts the time base.
    """

    config: EstimatorConfig
    controller: RST
    injection: str = "setpoint"
    sample_time: float = 1.0
    kinds: tuple[str, ...] = ("y", "u")
    samples: int = 0
    validate_every: int = 0
    history: int = DEFAULT_HISTORY
    thresholds: Thresholds | None = None
    record_theta: bool = False
    max_gap: int = DEFAULT_MAX_GAP
    #: the channels each kind gives (None: the defaults of :class:`SampleAligner`)
    sources: Mapping[str, tuple[str, ...]] | None = None
    #: ``none`` or ``first``: identify on deviations from the first sample (:class:`OperatingPoint`)
    operating_point: str = "none"
    #: the stamps of the messages fed (:class:`~clid_ros.core.switches.StampWindow`: the samples
    #: of one controller law); the others are dropped before the alignment and counted
    #: (``outside_window``). Unbounded by default: every message.
    window: StampWindow = UNBOUNDED
    #: the plant has an integrator: identify ``A``, ``B`` without it on ``Δy`` under
    #: ``S (1 − q⁻¹)``, ``T (1 − q⁻¹)`` (:mod:`clid_ros.core.integrator`)
    integrator: bool = False
    #: the prefilter ``L = num/den`` of the prediction-error methods (RLS, RELS, RML, ROE:
    #: :data:`~clid_ros.core.estimators.MEASURED_INPUT`), on what the estimator identifies
    #: (:class:`~clid_ros.core.prefilter.LoopPrefilter`); None: none
    prefilter: PrefilterSpec | None = None

    def __post_init__(self) -> None:
        if self.prefilter is not None:
            check_prefilter(self.prefilter)
            why = refusal(self.config.algorithm)
            if why is not None:
                raise ParameterError(why)
        if not isinstance(self.integrator, bool):
            raise ParameterError(f"integrator must be true or false, got {self.integrator!r}")
        if self.operating_point not in OPERATING_POINTS:
            raise ParameterError(f"operating_point must be one of {', '.join(OPERATING_POINTS)}, "
                                 f"got {self.operating_point!r}")  # fmt: skip
        if self.injection not in ("setpoint", "actuator"):
            raise ParameterError(f"injection must be setpoint or actuator, got {self.injection!r}")
        if not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise ParameterError(f"sample_time must be a finite number > 0, got {self.sample_time}")
        for name, low in (("samples", 0), ("validate_every", 0), ("history", 10),
                          ("max_gap", 1)):  # fmt: skip
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < low:
                raise ParameterError(f"{name} must be an integer >= {low}, got {val!r}")


@dataclass(frozen=True)
class ValidationRequest:
    """A validation of the model at ``stamp_ns`` (after ``samples`` samples) on the kept history
    (copies): run it with :meth:`run`, or hand :meth:`arguments` to a worker."""

    stamp_ns: int
    samples: int
    A: NDArray[np.float64]
    B: NDArray[np.float64]
    controller: RST
    y: NDArray[np.float64]
    r: NDArray[np.float64]
    orders: dict[str, int]
    thresholds: Thresholds | None = None
    #: the deviation δ of the applied plant input from the controller's answers (None: the
    #: plant applied every answer, or did not say)
    du: NDArray[np.float64] | None = None

    def arguments(self) -> tuple[tuple[Any, ...], dict[str, Any]]:
        """``(args, kwargs)`` of :func:`~clid_ros.core.validation.validate`."""
        kw: dict[str, Any] = dict(self.orders)
        if self.thresholds is not None:
            kw["thresholds"] = self.thresholds
        if self.du is not None:
            kw["du"] = self.du
        return (self.A, self.B, self.controller, self.y, self.r), kw

    def run(self) -> ValidationResult:
        args, kw = self.arguments()
        return validate(*args, **kw)


class Events:
    """What an :class:`OnlineIdentifier` reports; every method does nothing here (override the
    ones you need). Stamps are integer nanoseconds."""

    def rejected(self, what: str, kind: str, stamp_ns: int | None, total: int) -> None:
        """A message was not fed: ``what`` is ``duplicates``, ``out_of_order``, ``lost`` or
        ``overflow``; ``stamp_ns`` is None when a batch was paired at once."""

    def gap(self, stamp_ns: int, missing: int) -> None:
        """``missing`` sample instants before ``stamp_ns``: fed as missing samples."""

    def time_base_restarted(self, stamp_ns: int | None, total: int) -> None:
        """A gap longer than ``max_gap`` (or a sample far behind the last one) restarted the time
        base at ``stamp_ns`` (None when a batch was paired at once): fed as ``max_gap`` missing
        samples; ``total`` restarts so far."""

    def nonfinite(self, stamp_ns: int, y: float, r: float) -> None:
        """A sample with a non-finite ``y`` (update skipped) or ``r`` (held)."""

    def estimate(self, stamp_ns: int, yhat: float, eps0: float, samples: int) -> None:
        """After each sample fed one at a time (:meth:`OnlineIdentifier.add`)."""

    def block(
        self,
        stamps: NDArray[np.int64],
        yhat: NDArray[np.float64],
        eps0: NDArray[np.float64],
        theta: NDArray[np.float64] | None,
    ) -> None:
        """After samples fed as a block (``add_batch``, ``add_samples``): their stamps, ŷ, ε⁰
        and, with ``record_theta``, θ̂ after each."""

    def validation_due(self, request: ValidationRequest) -> None:
        """The periodic validation is due (``validate_every``)."""

    def not_exciting(self, stamp_ns: int, order: int, needed: int) -> None:
        """At a periodic validation, the excitation of the history is (newly) not persistently
        exciting of the ``needed`` order ``na + nb`` (only of ``order``): reported once, again
        only after it was persistently exciting in between."""

    def diverged(self, stamp_ns: int, reason: str) -> None:
        """The estimate diverged at ``stamp_ns``; the identifier is stopped until reset."""

    def finished(self, stamp_ns: int) -> None:
        """``samples`` samples were fed; later ones are ignored."""


@dataclass
class History:
    """The last ``capacity`` samples of ``y``, ``r``, the controller's answer ``u`` and the
    applied input ``u_applied`` (a ring buffer: no allocation per sample, one copy per
    snapshot). The buffers grow geometrically up to ``capacity`` as samples come (a large
    ``capacity`` costs memory only once that many samples were kept)."""

    capacity: int
    count: int = 0
    #: one buffer per kept signal
    NAMES = ("y", "r", "u", "u_applied")
    #: the buffers' first size
    INITIAL = 4096

    def __post_init__(self) -> None:
        size = min(self.capacity, self.INITIAL)
        self.bufs = [np.zeros(size) for _ in self.NAMES]

    def clear(self) -> None:
        self.count = 0

    def _reserve(self, n: int) -> None:
        """Room for ``n`` more samples before the buffers wrap (while they are not full size:
        until then the samples are ``[0, count)``)."""
        size = self.bufs[0].size
        need = min(self.capacity, self.count + n)
        if size >= need:
            return
        new = min(self.capacity, max(2 * size, need))
        for i, old in enumerate(self.bufs):
            buf = np.zeros(new)
            buf[: self.count] = old[: self.count]
            self.bufs[i] = buf

    def append(self, *values: float) -> None:
        """One sample: ``y, r, u, u_applied``."""
        if self.count < self.capacity:
            self._reserve(1)
        i = self.count % self.capacity
        for buf, v in zip(self.bufs, values, strict=True):
            buf[i] = v
        self.count += 1

    def extend(self, *columns: NDArray[np.float64]) -> None:
        """Samples: ``y, r, u, u_applied`` arrays of one length."""
        n = columns[0].size
        cap = self.capacity
        if self.count < cap:
            self._reserve(n)
        if n >= cap:
            for buf, col in zip(self.bufs, columns, strict=True):
                buf[:] = col[n - cap :]
            self.count += n
            self.count -= self.count % cap  # the buffer now starts at index 0
            return
        i = self.count % cap
        first = min(n, cap - i)
        for buf, col in zip(self.bufs, columns, strict=True):
            buf[i : i + first] = col[:first]
            if first < n:
                buf[: n - first] = col[first:]
        self.count += n

    def snapshot(self) -> tuple[NDArray[np.float64], ...]:
        """Copies of the kept ``y, r, u, u_applied``, oldest first."""
        cap = self.capacity
        if self.count <= cap:
            return tuple(b[: self.count].copy() for b in self.bufs)
        i = self.count % cap
        return tuple(np.concatenate([b[i:], b[:i]]) for b in self.bufs)


class OnlineIdentifier:
    """One recursive closed-loop identification fed sample by sample or block by block (see the
    module docstring for what it owns, in which order)."""

    def __init__(self, settings: OnlineSettings, events: Events | None = None) -> None:
        self.settings = settings
        self.events = events if events is not None else Events()
        #: the integrator transform (None: the plant as it is)
        self.integrator = integ.make(settings.controller, settings.integrator)
        #: the prefilter L on the estimator's y, u, u_a (None: none)
        self.prefilter = None if settings.prefilter is None else LoopPrefilter(settings.prefilter)
        self.estimator = Estimator(settings.config, settings.controller if self.integrator is None
                                   else self.integrator.predictor)  # fmt: skip
        self.aligner = SampleAligner(settings.kinds, round(settings.sample_time * 1e9),
                                     max_gap=settings.max_gap,
                                     sources=settings.sources)  # fmt: skip
        self.validate_every = settings.validate_every
        #: samples after which the identifier finishes (0 = never): ``settings.samples``, or
        #: what :meth:`limit` set
        self.samples_limit = settings.samples
        self._window = None if settings.window.unbounded else settings.window
        #: messages dropped for a stamp outside ``settings.window``
        self.outside_window = 0
        self.history = History(settings.history)
        #: the controller answers the plant held (it says so with each sample)
        self.late = LateAnswers()
        self._r_col = X if settings.injection == "actuator" else R
        self.operating_point = (OperatingPoint(settings.injection == "actuator")
                                if settings.operating_point == "first" else None)  # fmt: skip
        self.last_validation: ValidationResult | None = None
        self.error: str | None = None
        self.finished = False
        self.ignored_after_finish = 0
        self.bad_input_events = 0
        self.resets = 0
        self.last_stamp = 0
        self._rejections_seen = 0
        self._rejected = (0, 0, 0, 0)  # the aligner's duplicates, out_of_order, lost, overflow
        self._restarts_seen = 0
        #: the last persistent-excitation check (at the periodic validations), None before one
        self.excitation: dict[str, Any] | None = None

    # -- state -----------------------------------------------------------------------------------
    @property
    def samples(self) -> int:
        """Samples fed to the estimator (gap samples included)."""
        return self.estimator.samples

    def reset(self) -> None:
        """Back to the initial estimate with an empty history; the aligner drops what is pending
        (counted as lost) and forgets its time base (the next sample is a first one); the
        counters go on."""
        self.aligner.clear()
        self._report_rejections("reset", None)
        self.estimator.reset()
        self.history.clear()
        if self.integrator is not None:
            self.integrator.reset()
        if self.prefilter is not None:
            self.prefilter.reset()
        if self.operating_point is not None:
            self.operating_point.values = None
        self.excitation = None
        self.last_validation = None
        self.error = None
        self.finished = False
        self.resets += 1

    def limit(self, samples: int) -> None:
        """Finish after ``samples`` samples (as ``settings.samples``; 0 = never): for a source
        that knows how many samples the identification it feeds should take (``clid identify
        --samples N``, the live estimator's ``samples``)."""
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
            raise ParameterError(f"samples must be an integer >= 0, got {samples!r}")
        self.samples_limit = samples

    def halt(self, reason: str) -> None:
        """Stop feeding samples until :meth:`reset` (the owner found its input unusable, e.g.
        an inconsistent controller description); messages are still aligned and counted."""
        self.error = reason

    def record_validation(self, val: ValidationResult) -> None:
        """A validation's result (periodic ones come back from the owner)."""
        self.last_validation = val

    def validation_request(self, stamp_ns: int | None = None) -> ValidationRequest:
        """The current model and a copy of the history, ready to validate."""
        cfg = self.settings.config
        m = self.estimator.model()
        A, B, ctrl, na = m.A, m.B, self.estimator.controller, cfg.na
        if self.integrator is not None:  # the loop with the integrator, on the measured y
            A, B, ctrl = self.integrator.full_model(A, B)
            na += 1
        y, r, u, ua = self.history.snapshot()
        du = input_deviation(u, ua)
        return ValidationRequest(
            stamp_ns=self.last_stamp if stamp_ns is None else stamp_ns,
            samples=self.samples, A=A, B=B, controller=ctrl, y=y, r=r,
            orders={"na": na, "nb": cfg.nb, "d": cfg.d}, thresholds=self.settings.thresholds,
            du=du if du.any() else None,
        )  # fmt: skip

    def validate_final(self) -> ValidationResult:
        """Validate the current model on the history now (raises :class:`DataError` when the
        history cannot be validated, e.g. too few samples) and keep the result."""
        if self.samples == 0:
            raise DataError("no sample was fed: nothing to validate")
        val = self.validation_request().run()
        self.last_validation = val
        return val

    def counters(self) -> dict[str, int]:
        """The estimator's counters (``samples``, ``updates``, ``skipped_nonfinite_y``, …)."""
        return self.estimator.counters()

    def alignment(self) -> dict[str, int]:
        return self.aligner.counters.as_dict()

    # -- one message at a time (live) ----------------------------------------------------------
    def add(self, kind: str, stamp_ns: int, values: Mapping[str, float]) -> None:
        """One loop message (``kind`` one of ``settings.kinds``); feeds what became complete.
        A message stamped outside ``settings.window`` is dropped (``outside_window``)."""
        if self._window is not None and not self._window.contains(stamp_ns):
            self.outside_window += 1
            return
        seen = self.aligner.rejections
        done = self.aligner.add(kind, stamp_ns, values)
        if self.aligner.rejections != seen:
            self._report_rejections(kind, stamp_ns)
        self._report_restarts(stamp_ns)
        for s in done:
            self._feed_one(s.stamp_ns, s.values, s.missing_before)

    def _report_rejections(self, kind: str, stamp: int | None) -> None:
        """Messages the aligner did not feed: one bad input event per message and reason, and
        an event per counter that grew (with the counter's total)."""
        al = self.aligner
        self.bad_input_events += al.rejections - self._rejections_seen
        self._rejections_seen = al.rejections
        cnt = al.counters
        now = (cnt.duplicates, cnt.out_of_order, cnt.lost, cnt.overflow)
        for what, before, total in zip(_REJECTIONS, self._rejected, now, strict=True):
            if total > before:
                self.events.rejected(what, kind, stamp, total)
        self._rejected = now

    def _report_restarts(self, stamp: int | None) -> None:
        """Time base restarts since the last report: a bad input event each, one event."""
        total = self.aligner.counters.time_base_restarts
        if total != self._restarts_seen:
            self.bad_input_events += total - self._restarts_seen
            self._restarts_seen = total
            self.events.time_base_restarted(stamp, total)

    def _flag(self, stamp: int, missing: int, y: float, r: float) -> None:
        """A gap before the sample, a non-finite y or r in it: bad input events, reported."""
        if missing:
            self.bad_input_events += 1
            self.events.gap(stamp, missing)
        if not (math.isfinite(y) and math.isfinite(r)):
            self.bad_input_events += 1
            self.events.nonfinite(stamp, y, r)

    def _feed_one(self, stamp: int, vals: tuple[float, ...], missing: int) -> None:
        if self.error is not None:
            return
        if self.finished:
            self.ignored_after_finish += 1
            return
        est = self.estimator
        y = vals[Y]
        r = vals[self._r_col]
        u, ua = vals[U], vals[UA]
        self._flag(stamp, missing, y, r)
        self.late.add_one(vals[HELD])
        op = self.operating_point
        y0 = 0.0
        if op is not None:
            op.take(y, u)
            if op.values is not None:
                y0, u0, r0 = op.values
                y, u, r, ua = y - y0, u - u0, r - r0, ua - u0
        y_est = y  # what the estimator identifies: y, or Δy with the integrator
        if self.integrator is not None:
            if missing:
                self.integrator.previous = math.nan  # the gap's y
            y_est, y0 = self.integrator.variation(y), 0.0
        u_est, ua_est = u, ua
        pf = self.prefilter
        if pf is not None:  # L on what the estimator identifies (its prediction is of L y)
            if missing:
                pf.gap()
            y_est, u_est, ua_est = pf.step(y_est, u, ua)
            y0 = 0.0
        try:
            if missing:  # the missing instants, as one block
                gap = np.full(missing, math.nan)
                est.run(gap, gap, gap, gap, record=False)
                self.history.extend(gap, gap, gap, gap)
            yhat = est.update(y_est, r, u_est, ua_est) + y0
        except ARITHMETIC_FAILURES as exc:
            self._arithmetic_failed(stamp, exc)
            return
        self.history.append(y, r, u, ua)
        self.last_stamp = stamp
        if est.diverged:
            self._diverged(stamp)
            return
        n = est.samples
        self.events.estimate(stamp, yhat, est.last_eps0, n)
        self._after_sample(stamp, n)

    def _after_sample(self, stamp: int, n: int) -> bool:
        """The cadence after a sample; True when the identifier finished."""
        limit = self.samples_limit
        if limit and n >= limit:
            self.finished = True
            self.events.finished(stamp)
            return True
        if self.validate_every and n % self.validate_every == 0:
            request = self.validation_request(stamp)
            self._check_excitation(stamp, request.r)
            self.events.validation_due(request)
        return False

    def _check_excitation(self, stamp: int, r: NDArray[np.float64]) -> None:
        """Persistent excitation of order ``na + nb`` of the kept excitation
        (:func:`~clid_ros.core.persistence.excitation_order`, bounded window): kept in
        :attr:`excitation`, reported when it turns false."""
        cfg = self.settings.config
        needed = cfg.na + cfg.nb
        order = excitation_order(r, needed)
        ok = order >= needed
        was = self.excitation
        self.excitation = {"order": order, "needed": needed, "persistently_exciting": ok}
        if not ok and (was is None or was["persistently_exciting"]):
            self.events.not_exciting(stamp, order, needed)

    def _arithmetic_failed(self, stamp: int, exc: ArithmeticError) -> None:
        """The kernel's arithmetic failed (numba raises ``ZeroDivisionError`` on a float
        division by zero, e.g. with a forgetting factor of 1e-300): stopped as a divergence."""
        self.error = (f"estimator arithmetic failed near stamp {stamp} ns "
                      f"({type(exc).__name__}: {exc}): diverged")  # fmt: skip
        self.events.diverged(stamp, self.error)

    def _diverged(self, stamp: int) -> None:
        th = self.estimator.theta.tolist()
        self.error = f"estimator diverged at stamp {stamp} ns (theta = {th})"
        self.events.diverged(stamp, self.error)

    # -- many at a time (offline) --------------------------------------------------------------
    def add_batch(self, batch: MessageBatch) -> None:
        """Many loop messages in arrival order (kind indices into ``settings.kinds``); what the
        aligner rejects is reported once per counter, with ``kind = "batch"`` and no stamp;
        messages stamped outside ``settings.window`` are dropped (``outside_window``)."""
        if self._window is not None:
            batch, out = self._window.select(batch)
            self.outside_window += out
        seen = self.aligner.rejections
        block = self.aligner.add_batch(batch)
        if self.aligner.rejections != seen:
            self._report_rejections("batch", None)
        self._report_restarts(None)
        self.feed_block(block)

    def add_samples(
        self,
        stamps: NDArray[np.int64],
        y: NDArray[np.float64],
        u: NDArray[np.float64],
        r: NDArray[np.float64],
        x: NDArray[np.float64] | None = None,
        u_applied: NDArray[np.float64] | None = None,
        held: NDArray[np.float64] | None = None,
    ) -> None:
        """Samples already paired (consecutive instants: no alignment, no gaps); ``u_applied``
        and ``held`` as the plant gives them (:class:`~clid_ros.core.closedloop.LoopData`)."""
        given = {X: x, UA: u_applied, HELD: held}
        cols = [np.asarray(a, dtype=float) for a in (stamps, y, u, r)]
        cols += [np.asarray(a, dtype=float) for a in given.values() if a is not None]
        n = cols[1].size
        if any(c.ndim != 1 or c.size != n for c in cols):
            raise DataError(f"stamps, y, u, r (and x, u_applied, held) must be 1-D of one "
                            f"length, got shapes {[c.shape for c in cols]}")  # fmt: skip
        values = np.full((n, len(CHANNELS)), math.nan)
        values[:, Y] = y
        values[:, U] = u
        values[:, R] = r
        for col, val in given.items():
            if val is not None:
                values[:, col] = val
        stamps = np.asarray(stamps, dtype=np.int64)
        self.feed_block(AlignedBlock(stamps, np.zeros(n, dtype=np.int64), values))

    def feed_block(self, block: AlignedBlock) -> None:
        """Aligned samples (with the instants missing before each) through the estimator's block
        run, cut at the cadence points so that each cadence event comes after the sample it
        follows, with the state of that sample, exactly as sample by sample; the gap and
        non-finite events of a segment come after its run (for the samples it fed)."""
        n_in = len(block)
        if n_in == 0 or self.error is not None:
            return
        if self.finished:
            self.ignored_after_finish += n_in
            return
        est = self.estimator
        s = self.settings
        pos, rows = block.expanded()  # row of each real sample among all the rows fed
        y = np.ascontiguousarray(rows[:, Y])
        r = np.ascontiguousarray(rows[:, self._r_col])
        u = np.ascontiguousarray(rows[:, U])
        ua = np.ascontiguousarray(rows[:, UA])
        op = self.operating_point
        y_back: NDArray[np.float64] | float = 0.0  # added back to the predictions, per row
        if op is not None:
            start = 0
            if op.values is None:  # from the first finite y on, as sample by sample
                ok = np.flatnonzero(np.isfinite(y))
                start = int(ok[0]) if ok.size else y.size
                if ok.size:
                    op.take(float(y[start]), float(u[start]))
            if op.values is not None:
                y0, u0, r0 = op.values
                y, u, r, ua = (c.copy() for c in (y, u, r, ua))
                for col, off in ((y, y0), (u, u0), (r, r0), (ua, u0)):
                    col[start:] -= off
                y_back = np.zeros(y.size)
                y_back[start:] = y0
        y_est = y  # what the estimator identifies: y, or Δy with the integrator
        if self.integrator is not None:
            y_est, y_back = self.integrator.variations(y), 0.0
        u_est, ua_est = u, ua
        if self.prefilter is not None:  # L on what the estimator identifies, as sample by sample
            y_est, u_est, ua_est = self.prefilter.block(y_est, u, ua)
            y_back = 0.0
        miss = block.missing
        n_after = est.samples + pos + 1  # samples fed after each real sample
        end = n_in - 1
        if self.samples_limit:
            over = np.flatnonzero(n_after >= self.samples_limit)
            if over.size:
                end = int(over[0])
        cuts: list[int] = []
        if self.validate_every:
            cuts = np.flatnonzero(n_after[: end + 1] % self.validate_every == 0).tolist()
        if not cuts or cuts[-1] != end:
            cuts.append(end)
        first = 0  # first real sample of the segment
        for last in cuts:
            lo = int(pos[first] - miss[first])
            hi = int(pos[last]) + 1
            try:
                traj = est.run(y_est[lo:hi], r[lo:hi], u_est[lo:hi], ua_est[lo:hi],
                               record=s.record_theta)  # fmt: skip
            except ARITHMETIC_FAILURES as exc:
                self._arithmetic_failed(int(block.stamps[first]), exc)
                return
            fed = traj.consumed
            self.history.extend(*(c[lo : lo + fed] for c in (y, r, u, ua)))
            local = pos[first : last + 1] - lo
            diverged = est.diverged  # on the last row fed: a real sample (gap rows skip)
            j = first + int(np.count_nonzero(local < fed)) - 1  # the last real sample fed
            self._report_block(block, first, j)
            keep = local < (fed - 1 if diverged else fed)  # a diverged sample has no estimate
            back = y_back if isinstance(y_back, float) else y_back[lo + local[keep]]
            self.events.block(
                block.stamps[first : last + 1][keep], traj.yhat[local[keep]] + back,
                traj.eps0[local[keep]], traj.theta[local[keep]] if s.record_theta else None,
            )  # fmt: skip
            self.last_stamp = int(block.stamps[j])
            if diverged:
                self._diverged(self.last_stamp)
                return
            if self._after_sample(self.last_stamp, est.samples):
                self.ignored_after_finish += n_in - 1 - last
                return
            first = last + 1

    def _report_block(self, block: AlignedBlock, first: int, last: int) -> None:
        """Gap and non-finite events of real samples ``first … last``, in sample order."""
        vals = block.values[first : last + 1]
        self.late.add(vals[:, HELD])
        y, r = vals[:, Y], vals[:, self._r_col]
        flagged = (block.missing[first : last + 1] > 0) | ~(np.isfinite(y) & np.isfinite(r))
        for j in np.flatnonzero(flagged).tolist():
            k = first + j
            self._flag(int(block.stamps[k]), int(block.missing[k]), float(y[j]), float(r[j]))


class TrajectoryRecorder(Events):
    """Collects the estimates of the samples fed as blocks (:meth:`Events.block`) into a
    :class:`~clid_ros.core.estimators.Trajectory` (θ̂ needs ``record_theta``)."""

    def __init__(self) -> None:
        self._parts: list[tuple[NDArray[np.float64], NDArray[np.float64],
                                NDArray[np.float64] | None]] = []  # fmt: skip

    def block(
        self,
        stamps: NDArray[np.int64],
        yhat: NDArray[np.float64],
        eps0: NDArray[np.float64],
        theta: NDArray[np.float64] | None,
    ) -> None:
        self._parts.append((yhat, eps0, theta))

    def trajectory(self) -> Trajectory:
        parts = self._parts
        yhat = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0)
        eps0 = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0)
        thetas = [p[2] for p in parts if p[2] is not None]
        theta = np.concatenate(thetas) if thetas else np.zeros((0, 0))
        return Trajectory(theta=theta, yhat=yhat, eps0=eps0, consumed=int(yhat.size))


#: raw loop messages a :class:`LawRouter` keeps (the last ones) for a controller switch whose
#: description comes after the first samples of its law
REPLAY_MESSAGES = 8192


@dataclass
class LawRun:
    """The identification of one controller law: its ``switch_index``, the ``switch_stamp`` from
    which it is fed (None: every message; the initial law) and the law's description."""

    ident: OnlineIdentifier
    index: int = 0
    stamp: int | None = None
    description: dict[str, Any] | None = None
    #: when its first estimate came (the owner's clock)
    t_start: float | None = None


class LawRouter:
    """Loop messages to the identification of the controller law that answered them
    (:mod:`clid_ros.core.switches`: law ``k`` answered the stamps ``switch_stamp(k) <= t <
    switch_stamp(k + 1)``).

    DDS orders nothing across topics: a switch's description may come before its first samples
    (a stamp in the future) or after some of them. So the router keeps the last ``capacity``
    raw messages and, at a :meth:`switch`, replays those stamped from the switch on into the new
    identification (whose window drops the older ones); the previous law's identification keeps
    the messages stamped before the switch until the new one has fed a sample, and is then
    abandoned if it has not finished. One that had already taken samples of the new law (the
    description came after them) cannot go on: abandoned at once, or, if it had finished,
    counted in ``mixed_results``. ``notify(what, old, new)`` hears of it: ``abandoned``,
    ``mixed``, ``short`` (the ring had already dropped messages of the new law)."""

    def __init__(
        self,
        capacity: int = REPLAY_MESSAGES,
        notify: Any = None,
    ) -> None:
        self.ring: deque[tuple[str, int, Mapping[str, float]]] = deque(maxlen=capacity)
        self.current: LawRun | None = None
        self.previous: LawRun | None = None
        self.notify = notify if notify is not None else (lambda what, old, new: None)
        self.abandoned = 0
        self.mixed_results = 0
        self.replay_short = 0

    def add(self, kind: str, stamp: int, values: Mapping[str, float]) -> None:
        """One raw message: kept in the ring, routed (dropped while there is no identification:
        the owner buffers what comes before the first description)."""
        self.ring.append((kind, stamp, values))
        self.route(kind, stamp, values)

    def route(self, kind: str, stamp: int, values: Mapping[str, float]) -> None:
        run = self.current
        if run is None:
            return
        old = self.previous
        if old is not None and run.stamp is not None and stamp < run.stamp:
            old.ident.add(kind, stamp, values)
            return
        run.ident.add(kind, stamp, values)
        if old is not None and self.previous is old and run.ident.samples:
            self.retire()

    def owner(self, stamp: int) -> LawRun | None:
        """The identification a sample stamped ``stamp`` went to."""
        run, old = self.current, self.previous
        if old is not None and run is not None and run.stamp is not None and stamp < run.stamp:
            return old
        return run

    def start(self, run: LawRun) -> None:
        """The first identification, or a restart of the law in force (no hand-over)."""
        self.current = run

    def switch(self, run: LawRun) -> int:
        """A new law from ``run.stamp`` on: the hand-over, then the replay of the ring; returns
        how many kept messages were replayed (stamped from the switch on)."""
        assert run.stamp is not None, "a switch has its switch_stamp"
        old, self.current = self.current, run
        if self.previous is not None:  # a switch before the previous one's first sample
            self.retire()
        if old is not None:
            ident = old.ident
            if ident.finished and ident.last_stamp >= run.stamp:
                self.mixed_results += 1
                self.notify("mixed", old, run)
            self.previous = old
            if ident.samples and ident.last_stamp >= run.stamp:
                self.retire()
        ring = self.ring
        if len(ring) == ring.maxlen and ring[0][1] > run.stamp:
            self.replay_short += 1
            self.notify("short", None, run)
        replayed = 0
        for kind, stamp, values in list(ring):
            if stamp >= run.stamp:
                self.route(kind, stamp, values)
                replayed += 1
        return replayed

    def retire(self) -> None:
        """The previous law's identification gets no more messages: abandoned if unfinished."""
        old, self.previous = self.previous, None
        if old is None or old.ident.finished or old.ident.error is not None:
            return
        self.abandoned += 1
        self.notify("abandoned", old, self.current)
