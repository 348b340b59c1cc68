"""Batch (non-recursive) output-error fits by nonlinear least squares (scipy.optimize).

Two uses:

* the *identified closed loop* of the validation (001_d05c7d16d2c69aac.txt, "Closed loop
  poles/Sensitivity functions Estimation": the closed-loop transfer r → y fitted with an open-loop
  algorithm on the same signals), :func:`fit_oe`;
* an independent reference for the recursive CLOE family: the batch closed-loop output-error
  estimate ``argmin_θ Σ (y(t) − ŷ(t, θ))²`` with ``ŷ = B̂ T / (Â S + B̂ R) · r`` — the criterion
  CLOE minimises asymptotically (001_d05c7d16d2c69aac.txt, "Criterion minimized by CLOE
  algorithms"), :func:`fit_cloe_batch`.

Both give Levenberg–Marquardt the analytic Jacobian of the residual (the sensitivity filters of
the output-error predictor, one ``lfilter`` per parameter group plus shifts) instead of finite
differences, and both refuse (``DataError``) data that are not finite; :func:`fit_oe` works on
data normalised by a power of two (exact in floating point) so that data near the overflow scale
neither overflow its squares nor reach LAPACK with infinite norms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.signal import lfilter

from .errors import DataError
from .poly import RST, FloatArray, TransferFunction, delay_numerator, padd, pmul


def _stabilise(f: FloatArray) -> FloatArray:
    """Reflect roots of ``f(z⁻¹)`` outside the unit circle to ``1/conj(z)`` (same magnitude
    response shape, stable), keeping ``f`` monic."""
    if f.size <= 1:
        return f
    if not np.all(np.isfinite(f)):
        return np.concatenate([[1.0], np.zeros(f.size - 1)])
    rts = np.roots(f)
    mags = np.abs(rts)
    if np.all(mags < 1.0):
        return f
    with np.errstate(divide="ignore", invalid="ignore"):  # the unused branch at z = 0
        rts = np.where(mags >= 1.0, 0.98 / np.conj(rts), rts)
    return np.real(np.poly(rts))


def _arx_init(u: FloatArray, y: FloatArray, nb: int, nf: int, nk: int) -> FloatArray:
    """Least-squares ARX ``F y = B u`` estimate used as the OE starting point."""
    N = y.size
    start = max(nf, nk + nb - 1)
    rows = N - start
    if rows <= nb + nf:
        raise DataError(f"too few samples ({N}) for an OE fit with nb={nb}, nf={nf}")
    cols = []
    for i in range(1, nf + 1):
        cols.append(-y[start - i : N - i])
    for i in range(nb):
        lag = nk + i
        cols.append(u[start - lag : N - lag])
    M = np.column_stack(cols)
    theta, *_ = np.linalg.lstsq(M, y[start:], rcond=None)
    f = np.concatenate([[1.0], theta[:nf]])
    return np.concatenate([theta[nf:], _stabilise(f)[1:]])


def _shifted_into(out: FloatArray, x: FloatArray, lags: range, sign: float = 1.0) -> None:
    """Fill column ``j`` of ``out`` with ``sign · q⁻ᵏ x`` (zero before the first sample) for the
    ``j``-th ``k`` in ``lags``."""
    n = x.size
    for j, k in enumerate(lags):
        out[:k, j] = 0.0
        np.multiply(x[: n - k], sign, out=out[k:, j])


def _check_signal(x: FloatArray, name: str) -> None:
    if x.ndim != 1:
        raise DataError(f"{name} must be 1-D, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise DataError(f"{name} has non-finite samples: an output-error fit needs finite data")


def pow2_scale(x: FloatArray) -> float:
    """A power of two ``s`` with ``max |x| / s`` in ``[1, 2)`` (1 for an all-zero ``x``):
    dividing by it is exact (barring underflow) and the quotient's squares cannot overflow.
    ``x`` must be finite."""
    m = float(np.max(np.abs(x), initial=0.0))
    return math.ldexp(1.0, math.frexp(m)[1] - 1) if m > 0.0 else 1.0  # x / it: |x| < 2


@dataclass(frozen=True)
class OEFit:
    """``y = (num/den) u + v`` fitted by output error; ``loss`` = mean squared residual."""

    tf: TransferFunction
    loss: float
    success: bool


def oe_jacobian(u: ArrayLike, yhat: ArrayLike, den: ArrayLike, nb: int, nk: int) -> FloatArray:
    """``∂ŷ/∂θ`` of the output-error predictor ``F ŷ = B u`` at ``θ = [b_0 … b_{nb−1}, f_1 …
    f_nf]`` (``B = q⁻ⁿᵏ Σ b_i q⁻ⁱ``, ``F = 1 + Σ f_i q⁻ⁱ``, zero initial conditions as
    ``lfilter``'s): the sensitivity filters

        ``∂ŷ/∂b_i = q^-(nk+i) u / F``,   ``∂ŷ/∂f_i = −q^-i ŷ / F``

    (differentiate ``F ŷ = B u``: ``F ∂ŷ/∂f_i + q⁻ⁱ ŷ = 0``; the predictor gradient ψ(t, θ) of
    the output-error model in Ljung, *System Identification*, 2nd ed.; the open-loop form of
    001_d05c7d16d2c69aac.txt, "Criterion minimized by CLOE algorithms", ``∂e/∂θ = −(S/P) φ``).
    Two ``lfilter`` calls, then shifts; the residual ``y − ŷ`` has Jacobian ``−∂ŷ/∂θ``.
    """
    F = np.asarray(den, dtype=float)
    nf = F.size - 1
    uf = np.asarray(lfilter([1.0], F, np.asarray(u, dtype=float)), dtype=float)
    yf = np.asarray(lfilter([1.0], F, np.asarray(yhat, dtype=float)), dtype=float)
    J = np.empty((uf.size, nb + nf))
    _shifted_into(J[:, :nb], uf, range(nk, nk + nb))
    _shifted_into(J[:, nb:], yf, range(1, nf + 1), -1.0)
    return J


def fit_oe(u: ArrayLike, y: ArrayLike, nb: int, nf: int, nk: int = 1) -> OEFit:
    """Output-error fit ``y(t) = B(q⁻¹)/F(q⁻¹) u(t) + v(t)`` with ``B = q⁻ⁿᵏ(b1 + … )``.

    Levenberg–Marquardt (``scipy.optimize.least_squares``) from an ARX start; the residual is
    ``y − lfilter(B, F, u)``, its Jacobian :func:`oe_jacobian` (analytic). ``u`` and ``y`` are
    divided by powers of two near their largest magnitudes first (an exact rescaling; ``B`` is
    scaled back), so that the fit is the same at any scale and never squares an overflow.

    Raises
    ------
    DataError
        ``u``/``y`` not 1-D of equal length, not finite, orders negative, or too few samples.
    """
    uu = np.asarray(u, dtype=float)
    yy = np.asarray(y, dtype=float)
    _check_signal(uu, "u")
    _check_signal(yy, "y")
    if uu.shape != yy.shape:
        raise DataError(f"u and y must have equal length, got {uu.size} and {yy.size}")
    if min(nb, nf) < 0 or nk < 0 or nb == 0:
        raise DataError(f"OE orders must be nb >= 1, nf >= 0, nk >= 0, got {nb}, {nf}, {nk}")
    su, sy = pow2_scale(uu), pow2_scale(yy)
    uu, yy = uu / su, yy / sy

    def model(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        num = np.concatenate([np.zeros(nk), theta[:nb]])
        den = np.concatenate([[1.0], theta[nb:]])
        return num, den

    last: dict[str, FloatArray] = {}  # ŷ of the last residual: LM asks for J at that point

    def predict(theta: FloatArray) -> FloatArray:
        if "theta" in last and np.array_equal(last["theta"], theta):
            return last["yhat"]
        num, den = model(theta)
        out = np.asarray(lfilter(num, den, uu), dtype=float)
        last["theta"], last["yhat"] = theta.copy(), out
        return out

    def resid(theta: FloatArray) -> FloatArray:
        res = yy - predict(theta)
        if not np.all(np.isfinite(res)):
            return np.full_like(yy, 1e6)
        return np.asarray(res, dtype=float)

    def jac(theta: FloatArray) -> FloatArray:
        _, den = model(theta)
        J = oe_jacobian(uu, predict(theta), den, nb, nk)
        np.negative(J, out=J)  # the residual y − ŷ
        return J if np.all(np.isfinite(J)) else np.zeros_like(J)

    theta0 = _arx_init(uu, yy, nb, nf, nk)
    sol = least_squares(
        resid, theta0, jac=jac, method="lm", x_scale="jac", max_nfev=200 * (nb + nf + 1)
    )
    num, den = model(sol.x)
    with np.errstate(over="ignore", invalid="ignore"):  # checked below
        num = num * (sy / su)
        loss = float(np.mean(sol.fun**2)) * sy * sy  # inf when it exceeds the float range
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise DataError("the output-error fit overflows at the scale of the data")
    return OEFit(TransferFunction(num, den), loss, bool(sol.success))


def closed_loop_output(A: ArrayLike, B: ArrayLike, ctrl: RST, r: ArrayLike) -> FloatArray:
    """``ŷ = B T / P · r`` with ``P = A S + B R`` (the CLOE predictor with frozen parameters)."""
    P = padd(pmul(A, ctrl.S), pmul(B, ctrl.R))
    return np.asarray(lfilter(pmul(B, ctrl.T), P, np.asarray(r, dtype=float)), dtype=float)


def cloe_jacobian(
    A: ArrayLike, B: ArrayLike, ctrl: RST, r: ArrayLike, yhat: ArrayLike, na: int, nb: int, d: int
) -> FloatArray:
    """``∂ŷ/∂θ`` of the closed-loop predictor ``P ŷ = B T r`` (``P = A S + B R``) at
    ``θ = [a1 … a_na, b1 … b_nb]``, ``B = q^-(d+1) Σ b_i q^-(i-1)``:

        ``∂ŷ/∂a_i = −q⁻ⁱ S ŷ / P``,   ``∂ŷ/∂b_i = q^-(d+i) (T r − R ŷ) / P``

    (differentiate ``P ŷ = B T r`` with ``∂P/∂a_i = q⁻ⁱ S``, ``∂P/∂b_i = q^-(d+i) R``): the
    filtered regressor ``(S/P) φ`` of 001_d05c7d16d2c69aac.txt, "Criterion minimized by CLOE
    algorithms" (``∂e/∂θ = −(S/P) φ``, ``φ = [−ŷ(t) …, û(t−d) …]``, ``û = (T r − R ŷ)/S``).
    """
    P = padd(pmul(A, ctrl.S), pmul(B, ctrl.R))
    rr = np.asarray(r, dtype=float)
    yh = np.asarray(yhat, dtype=float)
    sy = np.asarray(lfilter(ctrl.S, P, yh), dtype=float)
    su = np.asarray(lfilter([1.0], P, lfilter(ctrl.T, [1.0], rr) - lfilter(ctrl.R, [1.0], yh)))
    J = np.empty((rr.size, na + nb))
    _shifted_into(J[:, :na], sy, range(1, na + 1), -1.0)
    _shifted_into(J[:, na:], su, range(d + 1, d + nb + 1))
    return J


def fit_cloe_batch(
    y: ArrayLike,
    r: ArrayLike,
    ctrl: RST,
    na: int,
    nb: int,
    d: int,
    theta0: ArrayLike,
) -> tuple[FloatArray, float]:
    """Batch closed-loop output error: ``argmin Σ (y − B̂T/(ÂS + B̂R) r)²`` from ``theta0``.

    Levenberg–Marquardt with the analytic Jacobian :func:`cloe_jacobian`. Returns
    ``(θ̂ = [a1..a_na, b1..b_nb], mean squared residual)``; ``DataError`` for non-finite data.
    """
    yy = np.asarray(y, dtype=float)
    rr = np.asarray(r, dtype=float)
    _check_signal(yy, "y")
    _check_signal(rr, "r")

    def model(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.concatenate([[1.0], theta[:na]]), delay_numerator(theta[na:], d)

    def resid(theta: FloatArray) -> FloatArray:
        A, B = model(theta)
        res = yy - closed_loop_output(A, B, ctrl, rr)
        if not np.all(np.isfinite(res)) or np.max(np.abs(res)) > 1e8:
            return np.full_like(yy, 1e6)
        return res

    def jac(theta: FloatArray) -> FloatArray:
        A, B = model(theta)
        yh = closed_loop_output(A, B, ctrl, rr)
        J = cloe_jacobian(A, B, ctrl, rr, yh, na, nb, d)
        np.negative(J, out=J)  # the residual y − ŷ
        return J if np.all(np.isfinite(J)) else np.zeros_like(J)

    th0 = np.asarray(theta0, dtype=float)
    sol = least_squares(resid, th0, jac=jac, method="lm", x_scale="jac")
    return np.asarray(sol.x, dtype=float), float(np.mean(sol.fun**2))
