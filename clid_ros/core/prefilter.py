"""The prefilter ``L(q) = num/den`` of the prediction-error methods, batch and streaming.

Rivera, 000_fd42851cc57276d6.txt, "Choice of prefilter L(q)": the prediction errors of the
filtered data ``y_F = L y``, ``u_F = L u`` weight the fit by ``|L(e^{jω})|²``, "a
frequency-dependent weight on the estimation problem that can be used to influence the goodness
of fit in selected portions of the model's response". ``L`` leaves the plant model alone
(``A y = q⁻ᵈ B u + v`` gives ``A y_F = q⁻ᵈ B u_F + L v``): the batch fits
(:mod:`clid_ros.core.pem`) filter the whole record at once, the recursive ones (RLS, RELS, RML,
ROE: :data:`clid_ros.core.estimators.MEASURED_INPUT`, through
:class:`clid_ros.core.online.OnlineIdentifier`) filter sample by sample or block by block.

The filter is the difference equation of ``scipy.signal.lfilter`` (direct form II transposed,
coefficients normalised so that ``den[0] = 1``, both padded to ``n = max(len num, len den)``):

    y(t) = num₀ x(t) + z₀(t−1)
    zᵢ(t) = zᵢ₊₁(t−1) + numᵢ₊₁ x(t) − denᵢ₊₁ y(t),   i = 0 … n−2   (z_{n−1} ≡ 0)

:meth:`StreamingFilter.step` runs it on one sample, :meth:`StreamingFilter.block` runs
``lfilter`` with its ``zi`` state on many, in the same order of operations: the two give the same
numbers (a test pins them to each other and to ``lfilter`` of the whole signal from zero state,
which is what the batch methods use).

**Gaps.** A non-finite input sample (a missing instant, which the identifier feeds as NaN, or a
NaN measurement) gives a NaN output and sets the state to zero: the filter restarts after it, from
rest, as if the signal began there (its transient restarts too: the first ``~n`` outputs after a
gap see only the samples after it). An output that overflows (non-finite from finite inputs) is
treated the same way. :attr:`StreamingFilter.restarts` counts the restarts (a finite sample after
one or more non-finite ones).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError
from .poly import is_schur_stable

FloatArray = NDArray[np.float64]

#: a prefilter as the user gives it: ``(numerator, denominator)``, coefficients in ``q⁻¹``
PrefilterSpec = tuple[Sequence[float], Sequence[float]]


def check_prefilter(prefilter: Any) -> tuple[FloatArray, FloatArray]:
    """The coefficients of ``L = num/den`` normalised to ``den[0] = 1``, checked: a pair of
    non-empty 1-D finite sequences, ``den[0] ≠ 0``, a non-zero numerator, a stable denominator.

    Raises
    ------
    ParameterError
        One line saying what is wrong with the prefilter.
    """
    try:
        num_in, den_in = prefilter
    except (TypeError, ValueError):
        raise ParameterError("prefilter must be a pair (numerator, denominator)") from None
    try:
        num = np.atleast_1d(np.asarray(num_in, dtype=float))
        den = np.atleast_1d(np.asarray(den_in, dtype=float))
    except (TypeError, ValueError, OverflowError):
        raise ParameterError("prefilter coefficients must be numbers") from None
    if num.ndim != 1 or den.ndim != 1 or num.size == 0 or den.size == 0:
        raise ParameterError("prefilter numerator and denominator must be non-empty 1-D")
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise ParameterError("prefilter coefficients must be finite")
    if den[0] == 0.0 or not np.any(num != 0.0):
        raise ParameterError("prefilter needs den[0] != 0 and a non-zero numerator")
    num, den = num / den[0], den / den[0]
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))) or not is_schur_stable(den):
        raise ParameterError(f"prefilter denominator {den.tolist()} must be stable")
    return num, den


def parse_prefilter(text: str, name: str | None = None) -> tuple[list[float], list[float]] | None:
    """The prefilter of a flag or parameter value: ``""`` none (None); ``NUM/DEN`` two
    comma-separated coefficient lists in ``q⁻¹`` (``0.5,0.5/1``); or ``butter:ORDER:LOW:HIGH``,
    a Butterworth band in fractions of Nyquist (:func:`clid_ros.core.pem.butterworth_prefilter`).
    Returns the coefficients as given (the JSON's ``prefilter``), checked by
    :func:`check_prefilter`. ``clid identify --prefilter`` and the estimator's ``prefilter``
    parameter both parse with this.

    Raises
    ------
    ParameterError
        One line, starting with ``name:`` when a name is given.
    """
    where = f"{name}: " if name else ""
    text = text.strip()
    if not text:
        return None
    try:
        if text.startswith("butter:"):
            from .pem import butterworth_prefilter

            parts = text.split(":")
            try:
                if len(parts) != 4:
                    raise ValueError
                order, low, high = int(parts[1]), float(parts[2]), float(parts[3])
            except ValueError:
                raise ParameterError(
                    f"expected butter:ORDER:LOW:HIGH (fractions of Nyquist), got {text!r}"
                ) from None
            num_b, den_b = butterworth_prefilter(order, low, high)
            num, den = num_b.tolist(), den_b.tolist()
        else:
            num_t, sep, den_t = text.partition("/")
            if not sep:
                raise ParameterError(f"expected NUM/DEN or butter:ORDER:LOW:HIGH, got {text!r}")
            try:
                num = [float(v) for v in num_t.split(",")]
                den = [float(v) for v in den_t.split(",")]
            except ValueError:
                raise ParameterError(f"expected numbers in NUM/DEN, got {text!r}") from None
            if not all(map(math.isfinite, num + den)) or den[0] == 0.0:
                raise ParameterError(
                    f"expected finite numbers and DEN[0] != 0, got {text!r}"
                )  # fmt: skip
        check_prefilter((num, den))
    except ParameterError as exc:
        raise ParameterError(f"{where}{exc}") from None
    return num, den


def as_dict(prefilter: PrefilterSpec | None) -> dict[str, list[float]] | None:
    """The JSON's ``prefilter``: ``{"num": [...], "den": [...]}`` as given, or None."""
    if prefilter is None:
        return None
    return {"num": list(map(float, prefilter[0])), "den": list(map(float, prefilter[1]))}


class StreamingFilter:
    """``L(q) = num/den`` on a stream, with its state between calls (see the module docstring
    for the equation and the gap rule). :meth:`step` (one sample) and :meth:`block` (many) may
    be mixed in any order and give the numbers of one ``lfilter`` run over the stream between
    gaps."""

    def __init__(self, prefilter: Any) -> None:
        num, den = check_prefilter(prefilter)
        n = max(num.size, den.size)
        self.num = np.zeros(n)
        self.den = np.zeros(n)
        self.num[: num.size] = num
        self.den[: den.size] = den
        self._b = self.num.tolist()  # Python floats for the per-sample step
        self._a = self.den.tolist()
        self._z = [0.0] * (n - 1)
        #: restarts after a gap (a finite sample after non-finite ones)
        self.restarts = 0
        self._broken = False  # the last sample was non-finite: the next finite one restarts

    @property
    def state(self) -> FloatArray:
        """The state ``z`` (``lfilter``'s ``zi``), a copy."""
        return np.array(self._z, dtype=float)

    def reset(self) -> None:
        """At rest, as new (the restart counter goes on)."""
        self._z = [0.0] * len(self._z)
        self._broken = False

    def _gap(self) -> float:
        self._z = [0.0] * len(self._z)
        self._broken = True
        return math.nan

    def step(self, x: float) -> float:
        """One sample through the filter: ``y(t)`` (NaN for a non-finite ``x``, then at rest)."""
        if not math.isfinite(x):
            return self._gap()
        if self._broken:
            self.restarts += 1
            self._broken = False
        b, a, z = self._b, self._a, self._z
        m = len(z)
        if m == 0:
            y = x * b[0]
        else:
            y = z[0] + b[0] * x
            for i in range(m - 1):
                z[i] = z[i + 1] + x * b[i + 1] - y * a[i + 1]
            z[m - 1] = x * b[m] - y * a[m]
        if not math.isfinite(y):
            return self._gap()
        return y

    def block(self, x: ArrayLike) -> FloatArray:
        """Many samples through the filter (``lfilter`` with ``zi`` on each run of finite
        samples): the numbers of :meth:`step` on each."""
        xx = np.asarray(x, dtype=float)
        out = np.full(xx.shape, math.nan)
        edges = np.diff(np.r_[0, np.isfinite(xx).astype(np.int8), 0])
        pos = 0
        for lo, hi in zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist(),
                          strict=True):  # fmt: skip
            if lo > pos:  # non-finite samples before this run
                self._gap()
            while lo < hi:
                lo = self._run(xx, out, lo, hi)
            pos = hi
        if pos < xx.size:
            self._gap()
        return out

    def _run(self, x: FloatArray, out: FloatArray, lo: int, hi: int) -> int:
        """Samples ``lo … hi−1`` (finite) from the current state; stops after an output that
        overflows (a gap there) and returns where to go on."""
        if self._broken:
            self.restarts += 1
            self._broken = False
        from scipy.signal import lfilter  # here: the settings parse prefilters without scipy

        seg = x[lo:hi]
        with np.errstate(over="ignore", invalid="ignore"):
            if self._z:
                y, zf = lfilter(self.num, self.den, seg, zi=np.array(self._z))
            else:
                y, zf = seg * self.num[0], np.zeros(0)
        y = np.asarray(y, dtype=float)
        over = np.flatnonzero(~np.isfinite(y))
        if over.size:  # as step: the first overflowing output is a gap, the rest restarts
            k = int(over[0])
            out[lo : lo + k] = y[:k]
            self._gap()
            return lo + k + 1
        out[lo:hi] = y
        self._z = np.asarray(zf, dtype=float).tolist()
        return hi


class LoopPrefilter:
    """``L`` on what a recursive prediction-error estimator identifies
    (:class:`~clid_ros.core.online.OnlineIdentifier`): the output ``y`` (after the integrator's
    ``Δy`` if any), the controller's answer ``u`` and the applied input ``u_a``, one
    :class:`StreamingFilter` each (a NaN ``u_a``, "unknown", stays NaN: the kernel then takes
    the filtered ``u(t−1)``). Not the excitation ``r`` nor the history kept for the validation,
    which validates the plant model on the measured signals."""

    def __init__(self, prefilter: PrefilterSpec) -> None:
        check_prefilter(prefilter)
        self.spec = prefilter
        self.y, self.u, self.ua = (StreamingFilter(prefilter) for _ in range(3))

    def step(self, y: float, u: float, ua: float) -> tuple[float, float, float]:
        """One sample: ``(L y, L u, L u_a)``."""
        return self.y.step(y), self.u.step(u), self.ua.step(ua)

    def block(
        self, y: FloatArray, u: FloatArray, ua: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Many samples: ``(L y, L u, L u_a)`` (the numbers of :meth:`step` on each)."""
        return self.y.block(y), self.u.block(u), self.ua.block(ua)

    def gap(self) -> None:
        """Missing instants (fed as NaN): every filter restarts after them."""
        self.step(math.nan, math.nan, math.nan)

    def reset(self) -> None:
        for f in (self.y, self.u, self.ua):
            f.reset()

    @property
    def restarts(self) -> int:
        """Restarts of the output's filter (after a gap or a non-finite ``y``)."""
        return self.y.restarts

    def as_dict(self) -> dict[str, list[float]] | None:
        return as_dict(self.spec)


def refusal(algorithm: str) -> str | None:
    """Why ``algorithm`` takes no prefilter (one line), or None: the recursive ones take it only
    in :data:`~clid_ros.core.estimators.MEASURED_INPUT` (RLS, RELS, RML, ROE, whose regressors
    hold the measured ``y`` and ``u``); the CLOE family's predictor is driven by ``r`` through
    the controller, so filtering ``y`` and ``u`` would not filter what it predicts."""
    from .estimators import ALGORITHMS, MEASURED_INPUT

    if algorithm not in ALGORITHMS or algorithm in MEASURED_INPUT:
        return None
    return (f"prefilter is for the prediction-error methods (the batch ones and "
            f"{', '.join(MEASURED_INPUT)}), not {algorithm}: the CLOE family's predictor is "
            "driven by r through the controller")  # fmt: skip
