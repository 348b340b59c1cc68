"""Polynomials in the backward shift operator q⁻¹ and RST closed-loop algebra.

Conventions (Landau, 001_d05c7d16d2c69aac.txt "Notations"; CLID's conventions):

* A polynomial ``X(q⁻¹) = x0 + x1 q⁻¹ + … + xn q⁻ⁿ`` is the 1-D float array ``[x0, x1, …, xn]``.
* The plant is ``A(q⁻¹) y(t) = B(q⁻¹) u(t) + C(q⁻¹) e(t)`` where ``A`` is monic and ``B`` is the
  *full* numerator ``q⁻ᵈ B'(q⁻¹)``, i.e. it carries the ``d + 1`` leading zeros of the pure delay
  and of the one-sample computation delay (``B = [0]*(d+1) + [b1, …, b_nb]``).
* The controller is ``S(q⁻¹) u(t) = -R(q⁻¹) y(t) + T(q⁻¹) r(t)``.
* The closed-loop characteristic polynomial is ``P = A S + B R`` (001_d05c7d16d2c69aac.txt,
  "Notations": ``P(z⁻¹) = A(z⁻¹) S(z⁻¹) + z⁻ᵈ B(z⁻¹) R(z⁻¹)``).

The roots of ``X(z⁻¹)`` in the z-plane are the roots of ``x0 zⁿ + x1 zⁿ⁻¹ + … + xn``, which is why
``numpy.roots`` applies directly to the coefficient array.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels
from .errors import ModelError, ParameterError

FloatArray = NDArray[np.float64]


def as_poly(coeffs: ArrayLike, name: str = "polynomial") -> FloatArray:
    """Return ``coeffs`` as a finite non-empty 1-D float array, or raise ``ModelError``."""
    try:
        arr = np.atleast_1d(np.asarray(coeffs, dtype=float))
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: coefficients must be numbers, got {coeffs!r}") from exc
    if arr.ndim != 1 or arr.size == 0:
        raise ModelError(
            f"{name}: expected a non-empty list of coefficients, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name}: coefficients must be finite, got {arr.tolist()}")
    return arr


def check_monic(a: ArrayLike, name: str = "A") -> FloatArray:
    """Return ``a`` as a polynomial whose leading coefficient is 1, or raise ``ModelError``."""
    arr = as_poly(a, name)
    if abs(arr[0] - 1.0) > 1e-12:
        raise ModelError(f"{name} must be monic (leading coefficient 1), got {arr[0]!r}")
    return arr


def padd(*polys: ArrayLike) -> FloatArray:
    """Sum of polynomials of possibly different lengths (zero-padded at the high-order end)."""
    arrs = [np.asarray(p, dtype=float) for p in polys]
    out = np.zeros(max(a.size for a in arrs))
    for a in arrs:
        out[: a.size] += a
    return out


def pmul(*polys: ArrayLike) -> FloatArray:
    """Product of polynomials in q⁻¹ (a convolution of the coefficient arrays)."""
    out = np.array([1.0])
    for p in polys:
        out = np.convolve(out, np.asarray(p, dtype=float))
    return out


def trim(p: ArrayLike, tol: float = 0.0) -> FloatArray:
    """Drop trailing (high-order) coefficients whose magnitude is ``<= tol``; keep at least one."""
    arr = np.asarray(p, dtype=float)
    nz = np.flatnonzero(np.abs(arr) > tol)
    return arr[: nz[-1] + 1].copy() if nz.size else arr[:1].copy()


def degree(p: ArrayLike) -> int:
    """Degree in q⁻¹ (index of the last non-zero coefficient)."""
    return int(trim(p).size - 1)


def delay_numerator(b: ArrayLike, d: int) -> FloatArray:
    """Full numerator ``q⁻ᵈ B(q⁻¹)`` from ``b = [b1, …, b_nb]``: ``[0]*(d+1) + b``."""
    if d < 0:
        raise ModelError(f"delay d must be >= 0, got {d}")
    return np.concatenate([np.zeros(d + 1), np.asarray(b, dtype=float)])


def roots(p: ArrayLike) -> NDArray[np.complex128]:
    """z-plane roots of ``p(z⁻¹)`` (zeros at the origin included, as ``numpy.roots`` of ``p``).

    Raises ``ModelError`` (one line, naming the coefficients) for a polynomial with a non-finite
    coefficient or one whose companion matrix overflows (a leading coefficient negligible
    against the others), instead of LAPACK's ``LinAlgError``.
    """
    arr = np.asarray(p, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"roots: coefficients must be finite, got {arr[:8].tolist()}")
    arr = trim(arr)
    if arr.size <= 1:
        return np.zeros(0, dtype=complex)
    # roots at z=0 come from trailing zeros that trim() removed; P(z^-1) has none by construction
    lead = np.flatnonzero(arr)  # numpy.roots drops leading zeros (a numerator's delay)
    core = arr[lead[0] :]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        companion_row = core[1:] / core[0]
    if not np.all(np.isfinite(companion_row)):
        c0 = float(core[0])
        raise ModelError(f"roots: leading coefficient {c0!r} negligible against the others")
    try:
        return np.roots(arr).astype(complex)
    except np.linalg.LinAlgError as exc:  # an eigenvalue problem that overflowed all the same
        raise ModelError(f"roots: no roots computable for {arr[:8].tolist()} ({exc})") from exc


#: reflection coefficients with |k| >= 1 - SCHUR_MARGIN count as unstable: a root on the unit
#: circle (an integrator) must not pass because rounding put it at |z| = 1 - 1e-17
SCHUR_MARGIN = kernels.SCHUR_MARGIN


def is_schur_stable(p: ArrayLike) -> bool:
    """True if every root of ``p(z⁻¹)`` lies strictly inside the unit circle (with a 1e-12
    margin on the reflection coefficients, ``SCHUR_MARGIN``).

    Schur-Cohn step-down recursion (reflection coefficients): for ``p`` normalised monic with
    degree n, ``k = p[n]``; stable only if ``|k| < 1``; then
    ``p ← (p - k·reverse(p)) / (1 - k²)`` truncated to degree n-1, and repeat. O(n²), no root
    finding. The recursion is ``kernels.schur_stable``, the one the compiled estimator kernel
    runs for AF-CLOE's ``P̂(t)``. A polynomial with a coefficient that is not finite is not
    stable.
    """
    arr = np.atleast_1d(np.asarray(p, dtype=np.float64))
    if not np.all(np.isfinite(arr)):
        return False
    return bool(kernels.schur_stable(arr, np.empty_like(arr)))


@dataclass(frozen=True)
class RST:
    """A two-degree-of-freedom digital controller ``S u = -R y + T r`` (001_d05c7d16d2c69aac.txt,
    "R-S-T Controller"; CLID ``cloe``).

    Excitation added to the reference of a unit-feedback controller gives ``T = R``; excitation
    added to the controller output (plant input) gives ``T = S`` (001_d05c7d16d2c69aac.txt, "CLID
    Toolbox").
    """

    R: FloatArray
    S: FloatArray
    T: FloatArray

    @classmethod
    def of(cls, R: ArrayLike, S: ArrayLike, T: ArrayLike | None = None) -> RST:
        r = as_poly(R, "R")
        s = as_poly(S, "S")
        if s[0] == 0.0:
            raise ModelError("S: leading coefficient s0 must be non-zero (controller not causal)")
        t = r.copy() if T is None else as_poly(T, "T")
        return cls(R=r, S=s, T=t)

    def with_T(self, T: ArrayLike) -> RST:
        return RST.of(self.R, self.S, T)

    def for_injection(self, injection: str) -> RST:
        """Controller used by the CLOE predictor for an excitation at ``injection``.

        ``setpoint`` keeps the controller's own ``T``; ``actuator`` (excitation added to the plant
        input, ``u = -R/S y + r_u``) uses ``T = S``.
        """
        if injection == "setpoint":
            return self
        if injection == "actuator":
            return RST.of(self.R, self.S, self.S)
        raise ModelError(f"injection must be 'setpoint' or 'actuator', got {injection!r}")

    def as_dict(self) -> dict[str, list[float]]:
        return {"R": self.R.tolist(), "S": self.S.tolist(), "T": self.T.tolist()}


def char_poly(A: ArrayLike, B: ArrayLike, ctrl: RST) -> FloatArray:
    """Closed-loop characteristic polynomial ``P = A S + B R`` (Landau,
    001_d05c7d16d2c69aac.txt, "Notations").

    ``numpy.convolve`` products, then their sum. The estimator kernel builds AF-CLOE's
    ``P̂(t)`` in place (``kernels.char_poly_from_theta``), summing the same terms in another
    order: the two agree to rounding, and each keeps its own order so that the results (the
    estimates, the validation's poles and ν-gap) stay the same to the last bit.
    """
    return padd(pmul(A, ctrl.S), pmul(B, ctrl.R))


@dataclass(frozen=True)
class TransferFunction:
    """``num(z⁻¹)/den(z⁻¹)`` with both polynomials in q⁻¹."""

    num: FloatArray
    den: FloatArray

    def freqresp(self, w: ArrayLike) -> NDArray[np.complex128]:
        """Frequency response at normalised angular frequencies ``w`` (rad/sample)."""
        z1 = np.exp(-1j * np.asarray(w, dtype=float))
        return np.polyval(self.num[::-1], z1) / np.polyval(self.den[::-1], z1)

    def poles(self) -> NDArray[np.complex128]:
        return roots(self.den)

    def dcgain(self) -> float:
        """Static gain ``num(1)/den(1)`` (:func:`dc_gain`; raises ``ModelError`` if den(1) = 0)."""
        return dc_gain(self.num, self.den)


def sensitivities(A: ArrayLike, B: ArrayLike, ctrl: RST) -> dict[str, TransferFunction]:
    """The four sensitivity functions of 001_d05c7d16d2c69aac.txt "Notations", plus the r→y
    transfer.

    ``Syp = A S / P``, ``Sup = -A R / P``, ``Syv = B S / P``, ``Syr = B R / P`` and
    ``Hyr = B T / P`` (the closed-loop transfer from the external reference).
    """
    P = char_poly(A, B, ctrl)
    return {
        "Syp": TransferFunction(pmul(A, ctrl.S), P),
        "Sup": TransferFunction(-pmul(A, ctrl.R), P),
        "Syv": TransferFunction(pmul(B, ctrl.S), P),
        "Syr": TransferFunction(pmul(B, ctrl.R), P),
        "Hyr": TransferFunction(pmul(B, ctrl.T), P),
    }


def step_response(B: ArrayLike, A: ArrayLike, n: int) -> FloatArray:
    """First ``n`` samples of ``(B/A)`` driven by the unit step ``u(k) = 1, k >= 0``
    (``scipy.signal.lfilter``); ``B`` is the full numerator, so ``y(0) = B[0]``.

    The one step response of the package: ``plants.step_response`` is this function and
    ``controllers.step_response_from_tf`` (DMC's coefficients ``s_1 … s_n``) calls it.
    """
    from scipy.signal import lfilter

    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ParameterError(f"n must be an integer >= 0, got {n!r}")
    b = as_poly(B, "B")
    a = as_poly(A, "A")
    if a[0] == 0.0:
        raise ModelError("A: leading coefficient must be non-zero")
    return np.asarray(lfilter(b, a, np.ones(int(n))), dtype=float)


def dc_gain(B: ArrayLike, A: ArrayLike) -> float:
    """Static gain ``B(1)/A(1)``; raises ``ModelError`` if ``A(1) = 0`` (an integrator).

    The one DC gain of the package (``plants.dc_gain``, ``TransferFunction.dcgain``).
    """
    b = as_poly(B, "B")
    a = trim(as_poly(A, "A"))
    a1 = float(np.sum(a))
    if abs(a1) <= 1e-14 * float(np.sum(np.abs(a))):
        raise ModelError(f"dc_gain: A(1) = 0 (integrator), A = {a.tolist()}")
    return float(np.sum(b)) / a1


def impulse(tf: TransferFunction, n: int) -> FloatArray:
    """First ``n`` samples of the impulse response of ``tf`` (scipy.signal.lfilter)."""
    from scipy.signal import lfilter

    x = np.zeros(n)
    x[0] = 1.0
    return np.asarray(lfilter(tf.num, tf.den, x), dtype=float)


def h2_norm_sq(tf: TransferFunction, n: int = 20000) -> float:
    """Squared H2 norm ``Σ h(k)²`` of a stable transfer function, from its impulse response."""
    if not is_schur_stable(tf.den):
        raise ModelError("H2 norm of an unstable transfer function is infinite")
    h = impulse(tf, n)
    return float(np.dot(h, h))


def poly_str(p: Sequence[float]) -> str:
    """Readable form ``1 - 1.5 q^-1 + 0.7 q^-2`` for tables and logs."""
    out = f"{p[0]:.6g}"
    for i, c in enumerate(p[1:], start=1):
        if c != 0:
            out += f" {'-' if c < 0 else '+'} {abs(c):.6g} q^-{i}"
    return out
