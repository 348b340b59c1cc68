"""Digital controllers of the closed loop: RST, PID (with its exact RST form) and DMC/MPC.

Timing used by the whole project (the sampled loop): at sample ``t`` the controller receives the
measurement ``y(t)`` and the reference ``r(t)`` and returns ``u(t)``; the plant then advances and
produces ``y(t+1)`` (the plant numerator has ``B[0] = 0``). Every controller therefore has

* ``step(y, r) -> u``: one sample, advancing the controller's own state;
* ``run(y_array, r_array) -> u_array``: repeated ``step`` from the current state (for open-loop
  evaluation on recorded ``y``; chunk-safe: two runs on consecutive chunks equal one run);
* ``reset()``: back to zero initial conditions (all past ``y``, ``r``, ``u`` and internal states 0);
* ``initialise(y_past, r_past, u_past)``: the state a law swapped in at a sample boundary
  continues from, given the loop's actual past (most recent first: ``y_past[0] = y(t-1)``);
  the bumpless transfer of a runtime law switch (``ControllerStep.switch``);
* ``to_rst()``: the linear controller ``S u = -R y + T r`` (Landau, 001_d05c7d16d2c69aac.txt,
  "Notations"), exact when the controller is linear, the unconstrained equivalent otherwise;
* ``description()``: a JSON-able dict ``{"type", "settings", "rst": {"R","S","T"}, "linear"}``;
  ``"linear"`` is ``True`` when ``rst`` reproduces the controller exactly, ``False`` when output
  limits / input bounds make the controller nonlinear and ``rst`` is only its unconstrained
  equivalent. ``make_controller(d["type"], **d["settings"])`` rebuilds the same controller.

Zero initial conditions everywhere, so a controller and ``RSTController(controller.to_rst())``
started together produce the same ``u`` sample for sample (while unsaturated). A non-finite
``y`` or ``r`` raises ``DataError`` and leaves the state untouched (the caller may hold the
previous ``u``).

Settings are validated in the constructors; a bad one raises ``ParameterError`` naming it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import lsq_linear

from .dmcmatrices import dmc_matrices
from .errors import DataError, ModelError, ParameterError
from .poly import RST, FloatArray, as_poly, padd, pmul, roots, step_response, trim

__all__ = [
    "DMC",
    "PID",
    "Controller",
    "IMCTuning",
    "RSTController",
    "check_controller",
    "half_rule_fopdt",
    "imc_pid_fopdt",
    "imc_tuning_fopdt",
    "make_controller",
    "step_response_from_tf",
]


# --------------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------------


def _real(
    name: str,
    value: Any,
    *,
    lo: float | None = None,
    lo_strict: bool = False,
    allow_inf: bool = False,
) -> float:
    """``value`` as a finite float (``lo``: lower bound, strict if ``lo_strict``)."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, Real):
        raise ParameterError(f"{name} must be a real number, got {value!r}")
    v = float(value)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise ParameterError(f"{name} must be finite, got {v!r}")
    if lo is not None:
        if lo_strict and not v > lo:
            raise ParameterError(f"{name} must be > {lo:g}, got {v!r}")
        if not lo_strict and not v >= lo:
            raise ParameterError(f"{name} must be >= {lo:g}, got {v!r}")
    return v


def _int(name: str, value: Any, *, lo: int) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v < lo:
        raise ParameterError(f"{name} must be >= {lo}, got {v}")
    return v


def _bounds(u_min: Any, u_max: Any) -> tuple[float | None, float | None]:
    """Optional output/input bounds; ``None`` or an infinite value of the right sign = no bound."""
    lo = None if u_min is None else _real("u_min", u_min, allow_inf=True)
    hi = None if u_max is None else _real("u_max", u_max, allow_inf=True)
    if lo is not None and math.isinf(lo):
        if lo > 0:
            raise ParameterError(f"u_min must be finite or -inf, got {lo!r}")
        lo = None
    if hi is not None and math.isinf(hi):
        if hi < 0:
            raise ParameterError(f"u_max must be finite or +inf, got {hi!r}")
        hi = None
    if lo is not None and hi is not None and not lo < hi:
        raise ParameterError(f"u_min must be < u_max, got u_min={lo!r}, u_max={hi!r}")
    return lo, hi


def _sample(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name} sample must be a number, got {value!r}") from exc
    if not math.isfinite(v):
        raise DataError(f"{name} sample must be finite, got {v!r}")
    return v


def _poly_setting(name: str, value: ArrayLike) -> FloatArray:
    if isinstance(value, str | bytes):
        raise ParameterError(f"{name}: coefficients must be numbers, got {value!r}")
    try:
        return as_poly(value, name)
    except ModelError as exc:
        raise ParameterError(str(exc)) from exc


def _past_arrays(y_past: ArrayLike, r_past: ArrayLike, u_past: ArrayLike
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
    """The past of ``initialise`` as three equally long 1-D finite float arrays."""
    arrs = [np.asarray(v, dtype=float) for v in (y_past, r_past, u_past)]
    if any(a.ndim != 1 for a in arrs) or not arrs[0].size == arrs[1].size == arrs[2].size:
        raise DataError(
            "initialise: y_past, r_past and u_past must be 1-D arrays of equal length, got "
            f"shapes {arrs[0].shape}, {arrs[1].shape} and {arrs[2].shape}"
        )
    for name, a in zip(("y_past", "r_past", "u_past"), arrs, strict=True):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise DataError(f"initialise: non-finite {name} at lag {int(bad[0]) + 1}")
    return arrs[0], arrs[1], arrs[2]


def _fill(dest: FloatArray, past: FloatArray) -> None:
    """``dest[i] = past[i]`` where the past has a sample, 0 beyond (before the loop started)."""
    n = min(dest.size, past.size)
    dest[:n] = past[:n]
    dest[n:] = 0.0


def _deflate_unit_root(p: FloatArray) -> FloatArray:
    """Divide ``p(q⁻¹)`` by ``(1 - q⁻¹)`` (synthetic division; exact when ``p(1) = 0``)."""
    quot = np.cumsum(p)[:-1]
    return np.asarray(quot, dtype=float)


# --------------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------------


class Controller(ABC):
    """Common interface: ``step``, ``run``, ``reset``, ``to_rst``, ``description``."""

    kind: str = ""

    @abstractmethod
    def step(self, y: float, r: float) -> float:
        """Return ``u(t)`` from ``y(t)`` and ``r(t)`` and advance the state by one sample."""

    @abstractmethod
    def reset(self) -> None:
        """Return to zero initial conditions."""

    @abstractmethod
    def to_rst(self) -> RST:
        """The (unconstrained) linear equivalent ``S u = -R y + T r``."""

    def initialise(self, y_past: ArrayLike, r_past: ArrayLike, u_past: ArrayLike) -> None:
        """Set the state from the loop's past, most recent first (``y_past[0] = y(t-1)``,
        ``r_past[0] = r(t-1)``, ``u_past[0] = u(t-1)``, the controller outputs): the next
        ``step(y(t), r(t))`` continues from it without a bump (bumpless transfer of a law
        switched in at a sample boundary). Samples before the given past count as 0 (the loop
        at rest before it started), so with the whole past since the start the state is the
        one the controller would have had, had it run all along on the same data. Each
        controller states its equations. Raises ``DataError`` for bad arrays (state untouched).
        """
        y, r, u = _past_arrays(y_past, r_past, u_past)
        self._initialise(y, r, u)

    @abstractmethod
    def _initialise(self, y: FloatArray, r: FloatArray, u: FloatArray) -> None:
        """``initialise`` on checked arrays."""

    @abstractmethod
    def settings(self) -> dict[str, Any]:
        """JSON-able settings; ``make_controller(kind, **settings)`` rebuilds the controller."""

    @property
    def linear(self) -> bool:
        """True if ``to_rst()`` reproduces the controller exactly (no limits)."""
        return True

    def run(self, y: ArrayLike, r: ArrayLike) -> FloatArray:
        """``u`` for whole arrays ``y`` and ``r`` from the current state (state is advanced)."""
        yy = np.asarray(y, dtype=float)
        rr = np.asarray(r, dtype=float)
        if yy.ndim != 1 or rr.shape != yy.shape:
            raise DataError(
                f"run: y and r must be 1-D arrays of equal length, got shapes {yy.shape} "
                f"and {rr.shape}"
            )
        bad = np.flatnonzero(~(np.isfinite(yy) & np.isfinite(rr)))
        if bad.size:
            raise DataError(f"run: non-finite y or r at sample {int(bad[0])}")
        out = np.empty(yy.size)
        for k in range(yy.size):
            out[k] = self.step(float(yy[k]), float(rr[k]))
        return out

    def description(self) -> dict[str, Any]:
        """``{"type", "settings", "rst": {"R","S","T"}, "linear"}`` (JSON-able)."""
        return {
            "type": self.kind,
            "settings": self.settings(),
            "rst": self.to_rst().as_dict(),
            "linear": self.linear,
        }


# --------------------------------------------------------------------------------------------
# RST
# --------------------------------------------------------------------------------------------


def check_controller(rst: RST, *, allow_unstable: bool = False, tol: float = 1e-6) -> None:
    """Reject an unstable controller: ``S`` with a root strictly outside the unit circle.

    Roots on the unit circle are allowed (integral action ``S = (1 - q⁻¹) S'``, internal models
    of periodic disturbances): the factors ``(1 - q⁻¹)`` are divided out exactly first, and a
    remaining root counts as outside only if ``|z| > 1 + tol``. With ``allow_unstable=True``
    nothing is checked.
    Raises ``ParameterError("unstable controller: S has a root at |z| = 1.23 …")``.
    """
    if allow_unstable:
        return
    s = trim(rst.S)
    scale = float(np.sum(np.abs(s)))
    while s.size > 1 and abs(float(np.sum(s))) <= 1e-12 * scale:
        s = trim(_deflate_unit_root(s))
    if s.size <= 1:
        return
    try:
        mags = np.abs(roots(s))
    except ModelError as exc:  # e.g. S = [1e-300, 1.8e8]: its root overflows
        raise ParameterError(f"controller S = {s[:8].tolist()}: {exc}") from exc
    worst = float(np.max(mags))
    if worst > 1.0 + tol:
        raise ParameterError(
            f"unstable controller: S has a root at |z| = {worst:.6g} "
            f"(S = {s.tolist()} after removing integrators); pass allow_unstable=True to accept it"
        )


class RSTController(Controller):
    """Direct-form RST controller ``S(q⁻¹) u(t) = -R(q⁻¹) y(t) + T(q⁻¹) r(t)``.

    Landau, 001_d05c7d16d2c69aac.txt, "Notations" (``K = R/S``). Realised literally as the
    difference equation

        ``u(t) = [Σ_i t_i r(t-i) - Σ_i r_i y(t-i) - Σ_{i≥1} s_i u(t-i)] / s0``

    with explicit histories ``r_hist[i] = r(t-i)``, ``y_hist[i] = y(t-i)`` (current sample
    included after a step) and ``u_hist[i-1] = u(t-i)``. ``S`` with a root strictly outside the
    unit circle is rejected unless ``allow_unstable=True`` (see ``check_controller``).
    """

    kind = "rst"

    def __init__(self, rst: RST, *, allow_unstable: bool = False) -> None:
        if not isinstance(rst, RST):
            raise ParameterError(f"rst must be an RST, got {type(rst).__name__}")
        if not isinstance(allow_unstable, bool):
            raise ParameterError(f"allow_unstable must be a bool, got {allow_unstable!r}")
        try:
            self.rst = RST.of(rst.R, rst.S, rst.T)
        except ModelError as exc:
            raise ParameterError(f"rst: {exc}") from exc
        check_controller(self.rst, allow_unstable=allow_unstable)
        self.allow_unstable = allow_unstable
        self._R = self.rst.R
        self._T = self.rst.T
        self._s0 = float(self.rst.S[0])
        self._S1 = self.rst.S[1:].copy()
        self.y_hist = np.zeros(self._R.size)
        self.r_hist = np.zeros(self._T.size)
        self.u_hist = np.zeros(self._S1.size)

    def reset(self) -> None:
        self.y_hist[:] = 0.0
        self.r_hist[:] = 0.0
        self.u_hist[:] = 0.0

    def step(self, y: float, r: float) -> float:
        yv = _sample("y", y)
        rv = _sample("r", r)
        yh, rh, uh = self.y_hist, self.r_hist, self.u_hist
        yh[1:] = yh[:-1]
        yh[0] = yv
        rh[1:] = rh[:-1]
        rh[0] = rv
        u = (float(self._T @ rh) - float(self._R @ yh) - float(self._S1 @ uh)) / self._s0
        if uh.size:
            uh[1:] = uh[:-1]
            uh[0] = u
        return u

    def to_rst(self) -> RST:
        return self.rst

    def _initialise(self, y: FloatArray, r: FloatArray, u: FloatArray) -> None:
        """The histories of the difference equation from the past I/O:
        ``y_hist[i] = y(t-1-i)``, ``r_hist[i] = r(t-1-i)`` (``i < len R``, ``len T``) and
        ``u_hist[i] = u(t-1-i)`` (``i < len S - 1``). The next ``u(t)`` is then the law's
        ``[T r(t) - R y(t) - (S - s0) u(t)] / s0`` on the loop's actual past (the past ``u``
        being the old law's outputs): exactly what this law, run all along, would give when
        that past is its own (a switch to the same R, S, T changes nothing, bit for bit)."""
        _fill(self.y_hist, y)
        _fill(self.r_hist, r)
        _fill(self.u_hist, u)

    def settings(self) -> dict[str, Any]:
        d: dict[str, Any] = dict(self.rst.as_dict())
        d["allow_unstable"] = self.allow_unstable
        return d


# --------------------------------------------------------------------------------------------
# PID
# --------------------------------------------------------------------------------------------

_ANTI_WINDUP = ("clamping", "none")


class PID(Controller):
    """Discrete PID with setpoint weights, derivative filter, output limits and anti-windup.

    Continuous-time law (parallel form, setpoint weights ``b`` on P and ``c`` on D):

        ``u = kp (b r - y) + ki ∫(r - y) dt + kd s/(tf s + 1) (c r - y)``

    discretised by backward Euler, ``s → (1 - q⁻¹)/Ts``, in both the integral and the filtered
    derivative (exact difference equations, zero initial conditions):

        ``P(t) = kp (b r(t) - y(t))``
        ``I(t) = I(t-1) + ki Ts e(t)``,  ``e = r - y``
        ``D(t) = tf/(tf+Ts) D(t-1) + kd/(tf+Ts) (e_d(t) - e_d(t-1))``,  ``e_d = c r - y``
        ``u(t) = sat(P(t) + I(t) + D(t))``

    ``tf = 0`` is an unfiltered backward difference ``kd/Ts (e_d(t) - e_d(t-1))``.
    ``ki = kp/ti`` and ``kd = kp td`` may be given instead of ``ki`` / ``kd``. ``b = c = 1`` is
    pure error feedback. Gains may be negative (reverse-acting loops for a negative plant gain)
    but ``kp`` and ``ki`` must not have opposite signs.

    Anti-windup (``anti_windup="clamping"``, the default; only acts with limits): integrator
    clamping. When the unsaturated output ``P + I(t-1) + ki Ts e(t) + D`` is above ``u_max`` and
    the increment ``ki Ts e(t)`` is positive, the increment is cut where the output reaches the
    limit, and dropped if it is already beyond: ``I(t) = max(I(t-1), u_max - P(t) - D(t))``
    (mirror image below ``u_min``). So the integrator never moves further into saturation, yet the
    output does reach the limit (plain conditional integration can stall below it). An increment
    that pulls out of saturation is always taken. ``anti_windup="none"`` lets the integrator wind
    up (the output is still clipped). Without limits the PID is linear and
    ``to_rst()`` is exact; the initial derivative state ``e_d(-1) = 0`` (a derivative kick at
    ``t = 0``) is what the RST form with zero initial conditions does too.

    ITCLI's fifth-order plant is run under "PI-PID-PID with filter controllers tuned using the IMC
    tuning rules" (Rivera, 000_fd42851cc57276d6.txt, "ITCLI"); see ``imc_pid_fopdt``.
    """

    kind = "pid"

    def __init__(
        self,
        *,
        kp: float = 0.0,
        ki: float | None = None,
        kd: float | None = None,
        ti: float | None = None,
        td: float | None = None,
        tf: float = 0.0,
        sample_time: float,
        u_min: float | None = None,
        u_max: float | None = None,
        b: float = 1.0,
        c: float = 1.0,
        anti_windup: str = "clamping",
    ) -> None:
        self.kp = _real("kp", kp)
        if ki is not None and ti is not None:
            raise ParameterError(f"give ki or ti, not both (ki={ki!r}, ti={ti!r})")
        if kd is not None and td is not None:
            raise ParameterError(f"give kd or td, not both (kd={kd!r}, td={td!r})")
        if ti is not None:
            tiv = _real("ti", ti, lo=0.0, lo_strict=True)
            if self.kp == 0.0:
                raise ParameterError(f"ti={tiv!r} needs kp != 0 (ki = kp/ti); give ki instead")
            self.ki = self.kp / tiv
        else:
            self.ki = 0.0 if ki is None else _real("ki", ki)
        if td is not None:
            tdv = _real("td", td, lo=0.0)
            if self.kp == 0.0 and tdv != 0.0:
                raise ParameterError(f"td={tdv!r} needs kp != 0 (kd = kp*td); give kd instead")
            self.kd = self.kp * tdv
        else:
            self.kd = 0.0 if kd is None else _real("kd", kd)
        if self.kp * self.ki < 0.0:
            raise ParameterError(
                f"kp and ki must have the same sign, got kp={self.kp!r}, ki={self.ki!r}"
            )
        if self.kp == 0.0 and self.ki == 0.0 and self.kd == 0.0:
            raise ParameterError("kp, ki and kd are all 0: the PID does nothing")
        self.tf = _real("tf", tf, lo=0.0)
        self.sample_time = _real("sample_time", sample_time, lo=0.0, lo_strict=True)
        self.u_min, self.u_max = _bounds(u_min, u_max)
        self.b = _real("b", b)
        self.c = _real("c", c)
        if anti_windup not in _ANTI_WINDUP:
            raise ParameterError(f"anti_windup must be one of {_ANTI_WINDUP}, got {anti_windup!r}")
        self.anti_windup = anti_windup
        ts = self.sample_time
        self._ad = self.tf / (self.tf + ts)  # derivative filter pole
        self._kdd = self.kd / (self.tf + ts)  # derivative gain on the difference
        self._kit = self.ki * ts  # integral gain per sample
        self.integral = 0.0  # I(t-1)
        self.derivative = 0.0  # D(t-1)
        self.ed_prev = 0.0  # e_d(t-1)

    @property
    def linear(self) -> bool:
        return self.u_min is None and self.u_max is None

    def reset(self) -> None:
        self.integral = 0.0
        self.derivative = 0.0
        self.ed_prev = 0.0

    def step(self, y: float, r: float) -> float:
        yv = _sample("y", y)
        rv = _sample("r", r)
        e = rv - yv
        ed = self.c * rv - yv
        p_term = self.kp * (self.b * rv - yv)
        d_term = self._ad * self.derivative + self._kdd * (ed - self.ed_prev)
        di = self._kit * e
        i_term = self.integral + di
        if self.anti_windup == "clamping":
            v = p_term + i_term + d_term
            if self.u_max is not None and v > self.u_max and di > 0.0:
                i_term = max(self.integral, self.u_max - p_term - d_term)
            elif self.u_min is not None and v < self.u_min and di < 0.0:
                i_term = min(self.integral, self.u_min - p_term - d_term)
        u = p_term + i_term + d_term
        if self.u_max is not None and u > self.u_max:
            u = self.u_max
        if self.u_min is not None and u < self.u_min:
            u = self.u_min
        self.integral = i_term
        self.derivative = d_term
        self.ed_prev = ed
        return u

    def _initialise(self, y: FloatArray, r: FloatArray, u: FloatArray) -> None:
        """Classic bumpless transfer (Åström & Hägglund, *Advanced PID Control*, ISA 2006,
        "bumpless transfer"). The PID's own equations are run over the past ``y``, ``r``
        (oldest first, from the zero state: ``e_d = 0``, ``D = 0``, ``I = 0`` before the past),
        which gives the derivative state

            ``D(k) = a D(k-1) + kD (e_d(k) - e_d(k-1))``,  ``e_d = c r - y``,  ``k`` up to ``t-1``,

        ``e_d(t-1)`` for the next difference and an integral ``I_run(t-1)``. If that run's output
        at ``t-1`` is the loop's ``u(t-1)`` (the past is this PID's own, whole: it has run all
        along), its state is kept as is — a switch to the same PID changes nothing, bit for bit.
        Otherwise the integral is set so that the PID's output at the last past sample is the
        loop's ``u(t-1)``:

            ``I(t-1) = sat(u(t-1)) - kp (b r(t-1) - y(t-1)) - D(t-1)``

        (``sat``: the output limits of this PID, so that the integrator does not start wound
        up beyond them). Then ``u(t) = P(t) + I(t-1) + kI e(t) + D(t)`` moves from ``u(t-1)``
        only by the P, I and D increments of the new sample. With no past, the zero state."""
        self.reset()
        if y.size == 0:
            return
        out = 0.0
        for yk, rk in zip(y[::-1].tolist(), r[::-1].tolist(), strict=True):
            out = self.step(yk, rk)
        u_last = float(u[0])
        if out == u_last:
            return
        if self.u_max is not None and u_last > self.u_max:
            u_last = self.u_max
        if self.u_min is not None and u_last < self.u_min:
            u_last = self.u_min
        p_last = self.kp * (self.b * float(r[0]) - float(y[0]))
        self.integral = u_last - p_last - self.derivative

    def to_rst(self) -> RST:
        """Exact RST form of the unsaturated PID (backward Euler, as in ``step``).

        With ``a = tf/(tf+Ts)``, ``kD = kd/(tf+Ts)``, ``kI = ki Ts`` and ``Δ = 1 - q⁻¹``:

            ``u = kp (b r - y) + kI/Δ (r - y) + kD Δ/(1 - a q⁻¹) (c r - y)``

        so, over the common denominator ``S = Δ (1 - a q⁻¹)``,

            ``R = kp Δ (1 - a q⁻¹) + kI (1 - a q⁻¹) + kD Δ²``
            ``T = b kp Δ (1 - a q⁻¹) + kI (1 - a q⁻¹) + c kD Δ²``

        The factor ``Δ`` is left out of ``S`` when ``ki = 0`` (then the ``kI`` term and one ``Δ`` of
        every other term go), and ``(1 - a q⁻¹)`` when ``kd = 0`` or ``tf = 0``. ``b = c = 1`` gives
        ``T = R``.
        """
        one = np.array([1.0])
        delta = np.array([1.0, -1.0]) if self.ki != 0.0 else one
        filt = np.array([1.0, -self._ad]) if (self.kd != 0.0 and self._ad != 0.0) else one
        diff = np.array([1.0, -1.0])
        S = pmul(delta, filt)
        i_part = self._kit * filt  # kI/Δ · S  (zero when ki = 0)
        d_part = self._kdd * pmul(diff, delta) if self.kd != 0.0 else np.zeros(1)  # kD Δ/filt · S
        R = padd(self.kp * S, i_part, d_part)
        T = padd(self.b * self.kp * S, i_part, self.c * d_part)
        return RST.of(R, S, T)

    def settings(self) -> dict[str, Any]:
        return {
            "kp": self.kp,
            "ki": self.ki,
            "kd": self.kd,
            "tf": self.tf,
            "sample_time": self.sample_time,
            "u_min": self.u_min,
            "u_max": self.u_max,
            "b": self.b,
            "c": self.c,
            "anti_windup": self.anti_windup,
        }


class IMCTuning:
    """IMC-PID settings ``c(s) = Kc (1 + 1/(τI s) + τD s) / (τF s + 1)`` (series output filter).

    Rivera, Morari & Skogestad (1986), "Internal Model Control. 4. PID controller design",
    Ind. Eng. Chem. Process Des. Dev. 25, 252-265, Table I, first-order-plus-dead-time model
    ``k e^{-θs}/(τs + 1)`` with a first-order Padé ``e^{-θs} ≈ (1 - θs/2)/(1 + θs/2)`` and the
    IMC filter ``1/(λs + 1)`` ("PID with filter"):

        ``Kc = (2τ + θ)/(2k(λ + θ))``, ``τI = τ + θ/2``, ``τD = τθ/(2τ + θ)``,
        ``τF = λθ/(2(λ + θ))``.

    ``parallel_gains()`` rewrites this exactly as the PID with derivative filter of ``PID``,
    ``kp + ki/s + kd s/(tf s + 1)`` with ``tf = τF``: matching numerator coefficients of
    ``Kc (τI τD s² + τI s + 1)/(τI s (τF s + 1))`` gives ``ki = Kc/τI``, ``kp = Kc (1 - τF/τI)``,
    ``kd = Kc τD - kp τF``.
    """

    def __init__(self, kc: float, ti: float, td: float, tf: float) -> None:
        self.kc = kc
        self.ti = ti
        self.td = td
        self.tf = tf

    def parallel_gains(self) -> dict[str, float]:
        ki = self.kc / self.ti
        kp = self.kc * (1.0 - self.tf / self.ti)
        kd = self.kc * self.td - kp * self.tf
        return {"kp": kp, "ki": ki, "kd": kd, "tf": self.tf}

    def as_dict(self) -> dict[str, float]:
        return {"kc": self.kc, "ti": self.ti, "td": self.td, "tf": self.tf}


def imc_tuning_fopdt(k: float, tau: float, theta: float, lam: float) -> IMCTuning:
    """IMC-PID settings for ``k e^{-θs}/(τs+1)`` (Rivera, Morari & Skogestad 1986; ``IMCTuning``).

    Seed 000 (ITCLI) tunes its "PI-PID-PID with filter controllers ... using the IMC tuning rules".
    """
    kv = _real("k", k)
    if kv == 0.0:
        raise ParameterError("k must be non-zero (plant gain), got 0.0")
    tv = _real("tau", tau, lo=0.0, lo_strict=True)
    th = _real("theta", theta, lo=0.0)
    lv = _real("lam", lam, lo=0.0, lo_strict=True)
    kc = (2.0 * tv + th) / (2.0 * kv * (lv + th))
    ti = tv + th / 2.0
    td = tv * th / (2.0 * tv + th)
    tf = lv * th / (2.0 * (lv + th))
    return IMCTuning(kc, ti, td, tf)


def imc_pid_fopdt(
    k: float, tau: float, theta: float, lam: float, sample_time: float, **pid_settings: Any
) -> PID:
    """``PID`` realising the IMC-PID with filter of ``imc_tuning_fopdt`` exactly (before sampling).

    The series form ``Kc (1 + 1/(τI s) + τD s)/(τF s + 1)`` is converted to ``PID``'s parallel
    form with derivative filter ``tf = τF`` (``IMCTuning.parallel_gains``); with ``θ = 0`` it is the
    IMC PI ``Kc = τ/(kλ)``, ``τI = τ``. Further ``PID`` settings (limits, weights) pass through.
    """
    tuning = imc_tuning_fopdt(k, tau, theta, lam)
    for key in ("kp", "ki", "kd", "ti", "td", "tf"):
        if key in pid_settings:
            raise ParameterError(f"imc_pid_fopdt sets {key} itself; do not pass it")
    gains = tuning.parallel_gains()
    return PID(
        kp=gains["kp"],
        ki=gains["ki"],
        kd=gains["kd"],
        tf=gains["tf"],
        sample_time=sample_time,
        **pid_settings,
    )


def half_rule_fopdt(
    k: float, time_constants: Sequence[float], delay: float = 0.0
) -> tuple[float, float, float]:
    """First-order-plus-dead-time approximation by Skogestad's half rule.

    Skogestad (2003), "Simple analytic rules for model reduction and PID controller tuning",
    J. Process Control 13, 291-309: for ``k e^{-θ0 s}/Π(τi s + 1)`` with ``τ1 ≥ τ2 ≥ …``, half of
    the largest neglected time constant goes to the kept one and half to the delay:

        ``τ = τ1 + τ2/2``,  ``θ = θ0 + τ2/2 + Σ_{i≥3} τi``.

    ``1/(s+1)^5`` (ITCLI's fifth-order plant, 000_fd42851cc57276d6.txt, "ITCLI") gives
    ``(1, 1.5, 3.5)``. Returns ``(k, tau, theta)``.
    """
    kv = _real("k", k)
    if isinstance(time_constants, str | bytes):
        raise ParameterError(f"time_constants must be numbers, got {time_constants!r}")
    taus = sorted(
        (
            _real(f"time_constants[{i}]", t, lo=0.0, lo_strict=True)
            for i, t in enumerate(time_constants)
        ),
        reverse=True,
    )
    if not taus:
        raise ParameterError("time_constants must hold at least one time constant, got []")
    th = _real("delay", delay, lo=0.0)
    if len(taus) == 1:
        return kv, taus[0], th
    return kv, taus[0] + taus[1] / 2.0, th + taus[1] / 2.0 + float(sum(taus[2:]))


# --------------------------------------------------------------------------------------------
# DMC
# --------------------------------------------------------------------------------------------


def step_response_from_tf(B: ArrayLike, A: ArrayLike, n: int) -> FloatArray:
    """Step-response coefficients ``s_1 … s_n`` of ``y = B/A u`` (``u(t) = 1`` for ``t ≥ 0``).

    ``s_i = y(i)``; ``B[0]`` must be 0 (project convention: ``y(t)`` depends on ``u(t-1)`` and
    earlier), so ``s_0 = 0`` and is not returned. The response is ``poly.step_response``.
    """
    bb = _poly_setting("B", B)
    aa = _poly_setting("A", A)
    nn = _int("n", n, lo=1)
    if bb[0] != 0.0:
        raise ParameterError(f"B[0] must be 0 (one-sample delay, y(t) from u(t-1)), got {bb[0]!r}")
    if aa[0] == 0.0:
        raise ParameterError("A[0] must be non-zero (monic A expected), got 0.0")
    return step_response(bb, aa, nn + 1)[1:]


class DMC(Controller):
    """Dynamic Matrix Control (step-response MPC) of Rivera, 000_fd42851cc57276d6.txt, "Example 1"
    and "Example 2".

    Rivera, 000_fd42851cc57276d6.txt, "Example 1: No Noise, Unconstrained": "unconstrained MPC
    control for p = 50, m = 5, Γ = 1 and Λ = 20, 3, and 0.5" on ``e^{-0.1s}/(s+1)`` at ``T = 0.1``.

    Model: step-response coefficients ``s_1 … s_N`` (``N ≥ p``), ``s_l = s_N`` for ``l ≥ N``. The
    cost ``J`` (squared weights ``Γ = gamma``, ``Λ = lam``; the reference held at ``r(t)``), the
    free response ``ŷ_free = y(t) + M δ`` and the matrices ``G`` (p×m), ``M``, ``H`` and the
    unconstrained gain ``K`` (its one row, precomputed) are those of
    :func:`clid_ros.core.dmcmatrices.dmc_matrices` (the one builder, shared with
    :class:`clid_ros.core.mimo.MimoDMC`; ``ny = nu = 1``, the scalar order of operations).
    Unconstrained: ``Δu(t) = K (r(t) 1 - ŷ_free)``; only ``Δu(t)`` is applied (receding horizon).

    Constrained (``u_min`` and/or ``u_max``): the decision variables are the levels
    ``v_k = u(t+k)``, ``k = 0..m-1``, box-bounded; ``Δu = D v - e1 u(t-1)`` with ``D`` the first
    difference matrix, so ``J`` is the bounded least-squares problem on the same ``G``

        ``min ‖[Γ G D; Λ D] v - [Γ (r 1 - ŷ_free + G e1 u(t-1)); Λ e1 u(t-1)]‖²``, ``lo ≤ v ≤ hi``

    solved by ``scipy.optimize.lsq_linear(method="bvls")``; ``u(t) = v_0``. When no bound is active
    this is the unconstrained law.

    State: ``u_prev = u(t-1)`` and ``du_hist[i-1] = Δu(t-i)``, ``i = 1..N-1`` (zero initially).
    """

    kind = "dmc"

    def __init__(
        self,
        *,
        step_response: ArrayLike,
        p: int,
        m: int,
        gamma: float = 1.0,
        lam: float = 0.0,
        u_min: float | None = None,
        u_max: float | None = None,
    ) -> None:
        s = _poly_setting("step_response", step_response)
        self.p = _int("p", p, lo=1)
        self.m = _int("m", m, lo=1)
        if self.m > self.p:
            raise ParameterError(f"m (control horizon) must be <= p, got m={self.m}, p={self.p}")
        if s.size < self.p:
            raise ParameterError(
                f"step_response must hold N >= p coefficients (model horizon), got N={s.size}, "
                f"p={self.p}"
            )
        if not np.any(s != 0.0):
            raise ParameterError("step_response is all zeros: the model has no input effect")
        self.gamma = _real("gamma", gamma, lo=0.0, lo_strict=True)
        self.lam = _real("lam", lam, lo=0.0)
        self.u_min, self.u_max = _bounds(u_min, u_max)
        self.step_response = s
        n = s.size
        mats = dmc_matrices(s, self.p, self.m, self.gamma, self.lam, model_name="step_response")
        self.G = G = mats.G
        self.M = mats.M
        self.K = mats.K[0]
        # constrained formulation (precomputed)
        D = np.eye(self.m) - np.eye(self.m, k=-1)
        self._A_ls = np.vstack([self.gamma * G @ D, self.lam * D])
        self._Ge1 = G[:, 0].copy()
        lo = -np.inf if self.u_min is None else self.u_min
        hi = np.inf if self.u_max is None else self.u_max
        self._lb = np.full(self.m, lo)
        self._ub = np.full(self.m, hi)
        self.u_prev = 0.0
        self.du_hist = np.zeros(n - 1)

    @property
    def linear(self) -> bool:
        return self.u_min is None and self.u_max is None

    def reset(self) -> None:
        self.u_prev = 0.0
        self.du_hist[:] = 0.0

    def _initialise(self, y: FloatArray, r: FloatArray, u: FloatArray) -> None:
        """The DMC's state is the past input only: ``u_prev = u(t-1)`` and
        ``du_hist[i-1] = Δu(t-i) = u(t-i) - u(t-i-1)``, ``i = 1..N-1`` (``u = 0`` before the
        past). The free response ``ŷ_free(t+j) = y(t) + Σ_i (s_{j+i} - s_i) Δu(t-i)`` then
        predicts from the inputs the loop really applied, and the first move ``Δu(t)`` starts
        from ``u(t-1)``: no bump beyond the move itself. An unconstrained DMC first runs its own
        law over the past ``y``, ``r`` from the zero state; if that run gives the loop's ``u``
        exactly (the past is its own, whole), its state is kept as is (the moves as it computed
        them: a switch to the same DMC changes nothing, bit for bit)."""
        if self.linear and u.size:
            self.reset()
            own = np.array([self.step(yk, rk) for yk, rk in
                            zip(y[::-1].tolist(), r[::-1].tolist(), strict=True)])  # fmt: skip
            if np.array_equal(own, u[::-1]):
                return
        self.u_prev = float(u[0]) if u.size else 0.0
        n = min(self.du_hist.size, u.size)
        du = np.zeros(self.du_hist.size)
        if n:
            older = np.append(u[1 : n + 1], np.zeros(max(0, n + 1 - u.size)))[:n]
            du[:n] = u[:n] - older
        self.du_hist[:] = du

    def free_response(self, y: float) -> FloatArray:
        """``ŷ_free(t+j|t)``, ``j = 1..p``, from the current state and the measurement ``y(t)``."""
        return np.asarray(y + self.M @ self.du_hist, dtype=float)

    def step(self, y: float, r: float) -> float:
        yv = _sample("y", y)
        rv = _sample("r", r)
        err = rv - self.free_response(yv)
        if self.linear:
            du = float(self.K @ err)
            u = self.u_prev + du
        else:
            e1u = np.zeros(self.m)
            e1u[0] = self.u_prev
            b_ls = np.concatenate([self.gamma * (err + self._Ge1 * self.u_prev), self.lam * e1u])
            res = lsq_linear(self._A_ls, b_ls, bounds=(self._lb, self._ub), method="bvls")
            u = float(np.clip(res.x[0], self._lb[0], self._ub[0]))
            du = u - self.u_prev
        h = self.du_hist
        if h.size:
            h[1:] = h[:-1]
            h[0] = du
        self.u_prev = u
        return u

    def to_rst(self) -> RST:
        """RST form of the unconstrained law.

        ``Δu(t) = Σ_j K_j (r(t) - ŷ_free(t+j)) = K_c (r(t) - y(t)) - Σ_{i=1}^{N-1} g_i Δu(t-i)``
        with ``K_c = Σ_j K_j`` and ``g_i = Σ_j K_j (s_{j+i} - s_i)``, hence
        ``(1 - q⁻¹)(1 + Σ g_i q⁻ⁱ) u(t) = K_c (r(t) - y(t))``:

            ``S = (1 - q⁻¹)(1 + Σ_i g_i q⁻ⁱ)``,  ``R = T = [K_c]``.

        ``S(1) = 0``: integral action, zero steady-state error to a constant reference.
        """
        g = self.K @ self.M
        S = pmul([1.0, -1.0], np.concatenate([[1.0], g]))
        kc = float(np.sum(self.K))
        return RST.of([kc], S, [kc])

    def settings(self) -> dict[str, Any]:
        return {
            "step_response": self.step_response.tolist(),
            "p": self.p,
            "m": self.m,
            "gamma": self.gamma,
            "lam": self.lam,
            "u_min": self.u_min,
            "u_max": self.u_max,
        }


# --------------------------------------------------------------------------------------------
# factory
# --------------------------------------------------------------------------------------------

_RST_KEYS = {"R", "S", "T", "allow_unstable"}
_PID_KEYS = {
    "kp",
    "ki",
    "kd",
    "ti",
    "td",
    "tf",
    "sample_time",
    "u_min",
    "u_max",
    "b",
    "c",
    "anti_windup",
}
_DMC_KEYS = {"step_response", "p", "m", "gamma", "lam", "u_min", "u_max", "B", "A", "model_horizon"}


def _check_keys(kind: str, settings: dict[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(settings) - allowed)
    if unknown:
        raise ParameterError(f"unknown {kind} setting(s) {unknown}; allowed: {sorted(allowed)}")


def make_controller(kind: str, **settings: Any) -> Controller:
    """Build a controller from its kind and settings (what the controller node's parameters give).

    * ``"rst"``: ``R``, ``S``, ``T`` (default ``R``), ``allow_unstable`` (default False);
    * ``"pid"``: the keyword settings of ``PID`` (``sample_time`` required);
    * ``"dmc"``: the keyword settings of ``DMC``; instead of ``step_response`` a plant model ``B``,
      ``A`` and ``model_horizon`` (N) may be given (``step_response_from_tf(B, A, N)``).

    ``make_controller(d["type"], **d["settings"])`` inverts ``description()``.
    Raises ``ParameterError`` for an unknown kind or a bad / unknown / missing setting.
    """
    if not isinstance(kind, str):
        raise ParameterError(f"kind must be one of 'rst', 'pid', 'dmc', got {kind!r}")
    k = kind.strip().lower()
    if k == "rst":
        _check_keys(k, settings, _RST_KEYS)
        if "R" not in settings or "S" not in settings:
            raise ParameterError("rst controller needs settings R and S (T defaults to R)")
        R = _poly_setting("R", settings["R"])
        S = _poly_setting("S", settings["S"])
        T = None if settings.get("T") is None else _poly_setting("T", settings["T"])
        try:
            rst = RST.of(R, S, T)
        except ModelError as exc:
            raise ParameterError(str(exc)) from exc
        return RSTController(rst, allow_unstable=settings.get("allow_unstable", False))
    if k == "pid":
        _check_keys(k, settings, _PID_KEYS)
        if "sample_time" not in settings:
            raise ParameterError("pid controller needs the setting sample_time")
        return PID(**settings)
    if k == "dmc":
        _check_keys(k, settings, _DMC_KEYS)
        opts = dict(settings)
        model = {key: opts.pop(key) for key in ("B", "A", "model_horizon") if key in opts}
        if model:
            if "step_response" in opts:
                raise ParameterError("give step_response or B, A, model_horizon, not both")
            missing = sorted({"B", "A", "model_horizon"} - set(model))
            if missing:
                raise ParameterError(
                    f"dmc plant model needs B, A and model_horizon; missing {missing}"
                )
            opts["step_response"] = step_response_from_tf(
                model["B"], model["A"], model["model_horizon"]
            )
        for key in ("step_response", "p", "m"):
            if key not in opts:
                raise ParameterError(f"dmc controller needs the setting {key}")
        return DMC(**opts)
    raise ParameterError(f"kind must be one of 'rst', 'pid', 'dmc', got {kind!r}")
