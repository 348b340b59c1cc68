"""Batch (non-recursive) output-error fits by nonlinear least squares (scipy.optimize).

Two uses:

* the *identified closed loop* of the validation (001_d05c7d16d2c69aac.txt, "Closed loop
  poles/Sensitivity functions Estimation": the closed-loop transfer r → y fitted with an open-loop
  algorithm on the same signals), :func:`fit_oe`;
* an independent reference for the recursive CLOE family: the batch closed-loop output-error
  estimate ``argmin_θ Σ (y(t) − ŷ(t, θ))²`` with ``ŷ = B̂ T / (Â S + B̂ R) · r`` — the criterion
  CLOE minimises asymptotically (001_d05c7d16d2c69aac.txt, "Criterion minimized by CLOE
  algorithms"), :func:`fit_cloe_batch`.
"""

from __future__ import annotations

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
    rts = np.roots(f)
    mags = np.abs(rts)
    if np.all(mags < 1.0):
        return f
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


@dataclass(frozen=True)
class OEFit:
    """``y = (num/den) u + v`` fitted by output error; ``loss`` = mean squared residual."""

    tf: TransferFunction
    loss: float
    success: bool


def fit_oe(u: ArrayLike, y: ArrayLike, nb: int, nf: int, nk: int = 1) -> OEFit:
    """Output-error fit ``y(t) = B(q⁻¹)/F(q⁻¹) u(t) + v(t)`` with ``B = q⁻ⁿᵏ(b1 + … )``.

    Levenberg–Marquardt (``scipy.optimize.least_squares``) from an ARX start; the residual is
    ``y − lfilter(B, F, u)``.
    """
    uu = np.asarray(u, dtype=float)
    yy = np.asarray(y, dtype=float)

    def model(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        num = np.concatenate([np.zeros(nk), theta[:nb]])
        den = np.concatenate([[1.0], theta[nb:]])
        return num, den

    def resid(theta: FloatArray) -> FloatArray:
        num, den = model(theta)
        out = lfilter(num, den, uu)
        res = yy - out
        if not np.all(np.isfinite(res)):
            return np.full_like(yy, 1e6)
        return np.asarray(res, dtype=float)

    theta0 = _arx_init(uu, yy, nb, nf, nk)
    sol = least_squares(resid, theta0, method="lm", x_scale="jac", max_nfev=200 * (nb + nf + 1))
    num, den = model(sol.x)
    return OEFit(TransferFunction(num, den), float(np.mean(sol.fun**2)), bool(sol.success))


def closed_loop_output(A: ArrayLike, B: ArrayLike, ctrl: RST, r: ArrayLike) -> FloatArray:
    """``ŷ = B T / P · r`` with ``P = A S + B R`` (the CLOE predictor with frozen parameters)."""
    P = padd(pmul(A, ctrl.S), pmul(B, ctrl.R))
    return np.asarray(lfilter(pmul(B, ctrl.T), P, np.asarray(r, dtype=float)), dtype=float)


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

    Returns ``(θ̂ = [a1..a_na, b1..b_nb], mean squared residual)``.
    """
    yy = np.asarray(y, dtype=float)
    rr = np.asarray(r, dtype=float)

    def resid(theta: FloatArray) -> FloatArray:
        A = np.concatenate([[1.0], theta[:na]])
        B = delay_numerator(theta[na:], d)
        res = yy - closed_loop_output(A, B, ctrl, rr)
        if not np.all(np.isfinite(res)) or np.max(np.abs(res)) > 1e8:
            return np.full_like(yy, 1e6)
        return res

    sol = least_squares(resid, np.asarray(theta0, dtype=float), method="lm", x_scale="jac")
    return np.asarray(sol.x, dtype=float), float(np.mean(sol.fun**2))
