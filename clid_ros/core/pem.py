"""Direct prediction-error models: ARX, ARMAX, output error (OE) and Box–Jenkins (BJ).

Rivera, 000_fd42851cc57276d6.txt, "Closed-Loop Identification Summary, Continued": "Prediction-error
methods applied in a direct fashion with a suitable noise model structure give consistent
estimates with optimal accuracy. This is Ljung's recommended approach." The direct approach
("Closed-Loop Identification Schemes"): prediction-error methods applied to ``(y, u)`` as in open
loop, whether the loop is open or closed, without the external signals or the controller.

One model family, ``y(t) = B(q⁻¹)/A(q⁻¹) u(t) + C(q⁻¹)/D(q⁻¹) e(t)``, with

* ``A`` the plant denominator (for OE and BJ the polynomial the literature calls ``F``),
* ``B = q^-(d+1) (b1 + b2 q⁻¹ + …)`` the full numerator with its delay zeros (``B[0] = 0``:
  ``y(t)`` depends on ``u(t − 1 − d)`` …), as :meth:`estimators.PlantModel.from_theta`,
* ``C / D`` the noise model: ARX ``C = 1, D = A``; ARMAX ``D = A``; OE ``C = D = 1``; BJ free.

The one-step prediction error of every structure is (Ljung, *System Identification*, 2nd ed.,
§4.2, eq. 4.33 and §10.2)

    ``ε(t, θ) = D/C · (y(t) − B/A · u(t))``

computed with zero initial conditions (data before the first sample taken as zero, ``lfilter``'s).
The parameter vector holds the free coefficients in the order ``θ = [a1 … a_na, b1 … b_nb, c1 …
c_nc, d1 … d_nd]`` (``d`` only for BJ; ARX and ARMAX tie ``D`` to ``A``; OE has no ``c``/``d``).

ARX is linear least squares on the regressor ``φ(t) = [−y(t−1) … −y(t−na), u(t−d−1) …
u(t−d−nb)]`` over the samples ``t ≥ max(na, d + nb)`` whose regressors lie inside the data.
ARMAX, OE and BJ minimise ``V(θ) = (1/N) Σ ε(t, θ)²`` by Levenberg–Marquardt (:func:`minimise`,
the one driver) with the analytic Jacobian ``∂ε/∂θ = −ψ(t, θ)``, the predictor gradient
obtained by filtering the regressors (Ljung §10.2, "pseudo-linear regressions"; the filters,
for ``w = B/A u`` and ``v = y − w``):

    ARMAX ``ε = (A y − B u)/C``:  ``∂ε/∂a_i = q⁻ⁱ y/C``, ``∂ε/∂b_i = −q^-(d+i) u/C``,
                                 ``∂ε/∂c_i = −q⁻ⁱ ε/C``
    OE    ``ε = y − w``:          ``∂ε/∂a_i = q⁻ⁱ w/A``, ``∂ε/∂b_i = −q^-(d+i) u/A``
    BJ    ``ε = D/C · v``:        ``∂ε/∂a_i = q⁻ⁱ D w/(C A)``, ``∂ε/∂b_i = −q^-(d+i) D u/(C A)``,
                                 ``∂ε/∂c_i = −q⁻ⁱ ε/C``, ``∂ε/∂d_i = q⁻ⁱ v/C``

For ARMAX the solver takes Newton's step, with the exact Hessian ``JᵀJ + Σ ε ∂²ε/∂θ∂θᵀ`` (the
second derivatives are filtered regressors too: :func:`_armax_curvature`), wherever it is
positive definite: Gauss–Newton's convergence is only linear where the residual curvature is
not negligible (closed loop, ``C`` near the unit circle), Newton's quadratic.

ARMAX starts from a Hannan–Rissanen estimate (a long ARX gives the innovations ``ê``, then least
squares on ``[−y, u, ê]``; ``C = 1`` when the data are too short for it), OE from an
instrumental-variable estimate (instruments: the input and the output simulated by the ARX
estimate, Ljung §7.6), BJ from that IV plant plus a Hannan–Rissanen ARMA fit ``D v = C ê`` of its
residual.

The predictor's filters ``1/C`` (ARMAX, BJ) and ``1/A`` (OE, BJ) must be stable, and the noise
model ``C/D`` a stable, inversely stable spectral factor: any root of ``C``, of ``D`` (BJ) or of
the OE/BJ ``A`` with ``|z| ≥ 1`` is reflected to ``1/z̄`` (radius at most ``STABILITY_RADIUS``)
in the starting point and in every Levenberg–Marquardt candidate; for the noise polynomials
this leaves the spectrum's shape unchanged (Ljung §4.2, the spectral factorisation), and a
reflected candidate is accepted only if it lowers ``V``.

An optional prefilter ``L(q) = num/den`` (Rivera, 000_fd42851cc57276d6.txt, "Choice of
prefilter L(q)", with "Consider prefiltered input/output data") is applied to ``y`` and ``u``
before the fit: the criterion becomes ``Σ (L ε)²``, the prediction-error spectrum weighted by
``|L(e^{jω})|²``.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.lapack import dgeqrf, dgesdd, dsyevd, dtrtrs
from scipy.signal import lfilter

from .blas import one_thread
from .errors import DataError, ParameterError
from .poly import FloatArray, delay_numerator, is_schur_stable, pmul

METHODS = ("arx", "armax", "oe", "bj")

#: largest root magnitude of C, D and the OE/BJ A after a reflection (a root on the unit circle
#: is pulled just inside it)
STABILITY_RADIUS = 0.9999

#: Levenberg–Marquardt settings: iteration limit, relative tolerance on the cost decrease and
#: on the step, and the largest damping before the solver stops (no descent left)
MAX_ITERATIONS = 100
COST_TOL = 1e-12
STEP_TOL = 1e-10
MAX_DAMPING = 1e12
#: Newton's step (the full Hessian, ARMAX) only where the scaled Hessian's eigenvalues are all
#: above this fraction of the largest (positive definite and well-conditioned); else
#: Gauss–Newton's
NEWTON_MIN_EIGEN = 1e-8


@dataclass(frozen=True)
class Structure:
    """Orders of a prediction-error model (``na`` is ``A``'s, for OE/BJ the literature's ``nf``)."""

    method: str
    na: int
    nb: int
    nc: int
    nd: int
    d: int

    @property
    def n_theta(self) -> int:
        """Number of free parameters (``D`` is free only for BJ)."""
        return self.na + self.nb + self.nc + (self.nd if self.method == "bj" else 0)

    def split(self, theta: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(A, B, C, D)`` from ``θ = [a, b, c, d]``, the noise model tied as the method says."""
        th = np.asarray(theta, dtype=float)
        i = 0
        A = np.concatenate([[1.0], th[i : i + self.na]])
        i += self.na
        B = delay_numerator(th[i : i + self.nb], self.d)
        i += self.nb
        C = np.concatenate([[1.0], th[i : i + self.nc]])
        i += self.nc
        if self.method == "bj":
            D = np.concatenate([[1.0], th[i : i + self.nd]])
        elif self.method in ("arx", "armax"):
            D = A
        else:
            D = np.ones(1)
        return A, B, C, D

    def join(self, A: FloatArray, B: FloatArray, C: FloatArray, D: FloatArray) -> FloatArray:
        """Inverse of :meth:`split` (the coefficients the orders hold; the others ignored)."""
        d0 = self.d + 1
        parts = [A[1 : 1 + self.na], B[d0 : d0 + self.nb], C[1 : 1 + self.nc]]
        if self.method == "bj":
            parts.append(D[1 : 1 + self.nd])
        return np.concatenate(parts)


@dataclass(frozen=True)
class PemModel:
    """A fitted prediction-error model ``y = B/A u + C/D e`` (see the module docstring).

    ``cost`` is the mean squared prediction error of the criterion (of the prefiltered data when
    a prefilter was given); ``covariance`` is ``σ̂² (ΨᵀΨ)⁻¹`` with ``Ψ = ∂ŷ/∂θ`` at the estimate
    (the regressor matrix for ARX) and ``σ̂² = Σ ε² / (N − n_θ)`` (Ljung §9.2, eq. 9.17), a
    pseudo-inverse where ``ΨᵀΨ`` is singular (a noise model that the noise-free data do not
    determine).
    """

    method: str
    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    na: int
    nb: int
    nc: int
    nd: int
    d: int
    theta: FloatArray
    cost: float
    iterations: int
    converged: bool
    covariance: NDArray[np.float64] = field(repr=False)

    @property
    def structure(self) -> Structure:
        return Structure(self.method, self.na, self.nb, self.nc, self.nd, self.d)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready fields (lists and plain numbers)."""
        return {
            "method": self.method,
            "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
            "D": self.D.tolist(),
            "na": self.na, "nb": self.nb, "nc": self.nc, "nd": self.nd, "d": self.d,
            "theta": self.theta.tolist(), "cost": float(self.cost),
            "iterations": int(self.iterations), "converged": bool(self.converged),
            "covariance": self.covariance.tolist(),
        }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# checks


def _order(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}")
    try:
        n = operator.index(value)
    except TypeError:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {value!r}") from None
    if n < minimum:
        raise ParameterError(f"{name} must be an integer >= {minimum}, got {n}")
    return int(n)


def _signal(x: Any, name: str) -> FloatArray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise DataError(f"{name} must be a 1-D array of numbers") from None
    if arr.ndim != 1:
        raise DataError(f"{name} must be 1-D, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DataError(f"{name} has non-finite samples (NaN or inf)")
    return arr


def _data(y: Any, u: Any) -> tuple[FloatArray, FloatArray]:
    yy, uu = _signal(y, "y"), _signal(u, "u")
    if yy.size != uu.size:
        raise DataError(f"y and u must have equal length, got {yy.size} and {uu.size}")
    return yy, uu


def butterworth_prefilter(order: int, low: float, high: float) -> tuple[FloatArray, FloatArray]:
    """A Butterworth prefilter ``L(q) = NUM/DEN`` (coefficients in ``q⁻¹``) passing the band
    ``[low, high]``, fractions of the Nyquist frequency (``scipy.signal.butter``): ``low = 0`` a
    low-pass at ``high``, ``high = 1`` a high-pass at ``low``, else a band-pass of twice
    ``order``. Seed 000 (000_fd42851cc57276d6.txt, "Choice of prefilter L(q)"): "a frequency-
    dependent weight on the estimation problem that can be used to influence the goodness of
    fit in selected portions of the model's response"."""
    from scipy.signal import butter

    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or not 1 <= order <= 10:
        raise ParameterError(f"butterworth order must be an integer in 1..10, got {order!r}")
    lo, hi = float(low), float(high)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi <= 1.0 and
            (lo > 0.0 or hi < 1.0)):  # fmt: skip
        raise ParameterError(f"butterworth band must be 0 <= low < high <= 1 (fractions of "
                             f"Nyquist, not both 0 and 1), got {low!r}, {high!r}")  # fmt: skip
    if lo == 0.0:
        num, den = butter(int(order), hi, btype="lowpass")
    elif hi == 1.0:
        num, den = butter(int(order), lo, btype="highpass")
    else:
        num, den = butter(int(order), [lo, hi], btype="bandpass")
    return np.asarray(num, dtype=float), np.asarray(den, dtype=float)


def _prefiltered(
    y: FloatArray, u: FloatArray, prefilter: tuple[ArrayLike, ArrayLike] | None
) -> tuple[FloatArray, FloatArray]:
    from .prefilter import check_prefilter  # the one check of L (clid_ros.core.prefilter)

    if prefilter is None:
        return y, u
    num, den = check_prefilter(prefilter)
    with np.errstate(over="ignore", invalid="ignore"):
        yf = np.asarray(lfilter(num, den, y), dtype=float)
        uf = np.asarray(lfilter(num, den, u), dtype=float)
    if not (np.all(np.isfinite(yf)) and np.all(np.isfinite(uf))):
        raise DataError("the prefiltered data overflow")
    return yf, uf


def _pow2(x: FloatArray) -> float:
    """A power of two near ``max |x|`` (1 for zero data): dividing by it is exact."""
    m = float(np.max(np.abs(x), initial=0.0))
    return math.ldexp(1.0, math.frexp(m)[1] - 1) if m > 0.0 else 1.0


def _first_row(s: Structure) -> int:
    return max(s.na, s.nb + s.d, s.nc, s.nd)


def _check_length(s: Structure, n: int) -> None:
    need = _first_row(s) + s.n_theta + 1
    if n < need:
        raise DataError(
            f"too few samples ({n}) for {s.method} with na={s.na}, nb={s.nb}, nc={s.nc}, "
            f"nd={s.nd}, d={s.d}: need at least {need}"
        )


# ---------------------------------------------------------------------------------------------
# filters and regressors


def _lagged(parts: list[tuple[FloatArray, range, float]]) -> FloatArray:
    """The ``N × p`` matrix of columns ``sign · q⁻ᵏ x`` (zero before the first sample), for
    each ``(x, lags, sign)`` of ``parts`` in turn and ``k`` in its ``lags``: each column one
    copy of a slice into a row of a ``p × N`` buffer (the result is its transpose, Fortran
    order, as LAPACK takes it; no per-sample loop)."""
    n = parts[0][0].size if parts else 0
    out = np.zeros((sum(len(lags) for _, lags, _ in parts), n))
    j = 0
    for x, lags, sign in parts:
        xs = x if sign == 1.0 else sign * x
        for k in lags:
            if k < n:
                out[j, k:] = xs[: n - k]
            j += 1
    return out.T


def _filt(num: FloatArray, den: FloatArray, x: FloatArray) -> FloatArray:
    """``num/den`` on ``x`` (1-D, or each row of ``k × N``), zero initial conditions; a
    constant ``num/den`` is a product (no filter call: an ``lfilter`` call costs about 30 µs
    whatever its length, most of a small fit's time)."""
    if num.size == 1 and den.size == 1:
        return np.asarray(x * (num[0] / den[0]), dtype=float)
    return np.asarray(lfilter(num, den, x, axis=-1), dtype=float)


def _fir(b: FloatArray, x: FloatArray) -> FloatArray:
    """``b(q⁻¹) x`` with zero initial conditions (``np.convolve``: the FIR part of the
    predictors, without an ``lfilter`` call)."""
    return np.convolve(x, b)[: x.size]


def stabilise(p: ArrayLike) -> FloatArray:
    """Monic ``p(z⁻¹)`` with every root ``|z| ≥ 1`` reflected to ``1/z̄`` (magnitude at most
    ``STABILITY_RADIUS``); a stable ``p`` is returned unchanged."""
    f = np.asarray(p, dtype=float)
    if f.size <= 1 or is_schur_stable(f):
        return f
    if not np.all(np.isfinite(f)):
        return np.concatenate([[1.0], np.zeros(f.size - 1)])
    rts = np.roots(f)
    mags = np.abs(rts)
    with np.errstate(divide="ignore", invalid="ignore"):
        new_mag = np.minimum(np.where(mags >= 1.0, 1.0 / mags, mags), STABILITY_RADIUS)
        rts = np.where(mags >= STABILITY_RADIUS, rts / mags * new_mag, rts)
    out = np.real(np.poly(rts))
    return np.concatenate([out, np.zeros(f.size - out.size)])


def _stabilised(s: Structure, theta: FloatArray) -> FloatArray:
    """``θ`` with :func:`stabilise` applied to the predictor's denominators (``C`` of ARMAX,
    ``A`` of OE, ``A``, ``C`` and ``D`` of BJ); ``θ`` itself when they are all stable (the
    Schur–Cohn test on each, without splitting ``θ``)."""
    i_c = s.na + s.nb
    blocks = {"armax": ((i_c, s.nc),), "oe": ((0, s.na),),
              "bj": ((0, s.na), (i_c, s.nc), (i_c + s.nc, s.nd))}.get(s.method, ())  # fmt: skip
    out = theta
    for i, n in blocks:
        poly = np.concatenate([[1.0], theta[i : i + n]])
        if n and not is_schur_stable(poly):
            out = out.copy() if out is theta else out
            out[i : i + n] = stabilise(poly)[1:]
    return out


def _predict(
    s: Structure, theta: ArrayLike, y: FloatArray, u: FloatArray
) -> tuple[FloatArray, FloatArray | None]:
    """``(ε, w)``: the prediction errors and, for OE/BJ, the simulated output ``w = B/A u``
    that :func:`_jacobian` filters (None for ARX/ARMAX, whose ``ε = (A y − B u)/C``)."""
    A, B, C, D = s.split(theta)
    if s.method in ("arx", "armax"):
        return _filt(np.ones(1), C, _fir(A, y) - _fir(B, u)), None
    w = _filt(B, A, u)
    return _filt(D, C, y - w), w


def _errors(s: Structure, theta: ArrayLike, y: FloatArray, u: FloatArray) -> FloatArray:
    return _predict(s, theta, y, u)[0]


def _jacobian(
    s: Structure, theta: ArrayLike, y: FloatArray, u: FloatArray, eps: FloatArray,
    w: FloatArray | None, curvature: bool = False,
) -> tuple[FloatArray, FloatArray | None]:  # fmt: skip
    """``(∂ε/∂θ, S)`` at ``θ`` from its :func:`_predict` ``(ε, w)``: the Jacobian (``N × n_θ``)
    by the filtered regressors of the module docstring, one ``lfilter`` call on the stacked
    signals per filter (ARMAX: ``y, u, ε`` through ``1/C``), then the shifts (:func:`_lagged`);
    with ``curvature``, for ARMAX, also :func:`_armax_curvature` (else ``S`` is None)."""
    A, _, C, D = s.split(theta)
    one = np.ones(1)
    alags, blags = range(1, s.na + 1), range(s.d + 1, s.d + 1 + s.nb)
    if s.method in ("arx", "armax"):
        f = _filt(one, C, np.stack([y, u, eps]))  # y, u, ε through 1/C: one call
        J = _lagged([(f[0], alags, 1.0), (f[1], blags, -1.0),
                     (f[2], range(1, s.nc + 1), -1.0)])  # fmt: skip
        S = _armax_curvature(s, C, f, eps) if curvature and s.nc else None
        return J, S
    assert w is not None
    g = _filt(D, pmul(C, A), np.stack([w, u]))  # w, u through D/(C A)
    parts = [(g[0], alags, 1.0), (g[1], blags, -1.0)]
    if s.method == "bj":
        h = _filt(one, C, np.stack([eps, y - w]))  # ε, v through 1/C
        parts += [(h[0], range(1, s.nc + 1), -1.0), (h[1], range(1, s.nd + 1), 1.0)]
    return _lagged(parts), None


def _armax_curvature(s: Structure, C: FloatArray, f: FloatArray, eps: FloatArray) -> FloatArray:
    """``K = Σ_t ε(t) ∂²ε(t)/∂θ∂θᵀ`` of ARMAX, the term of the Hessian of ``½ Σ ε²`` that
    Gauss–Newton drops (Ljung §10.2): from ``ε = (A y − B u)/C`` the only second derivatives
    are ``∂²ε/∂a_i∂c_j = −q^-(i+j) y/C²``, ``∂²ε/∂b_i∂c_j = q^-(d+i+j) u/C²`` and
    ``∂²ε/∂c_i∂c_j = 2 q^-(i+j) ε/C²``, so each entry is a correlation ``r_g(m) = Σ_t ε(t)
    g(t − m)`` of ``ε`` with ``g = f/C``, ``f = (y, u, ε)/C`` (the Jacobian's filtered
    signals). With ``h`` the impulse response of ``1/C`` (zero initial conditions, ``N``
    samples), ``r_g(m) = Σ_s f(s) ε̃(s + m)``, ``ε̃(τ) = Σ_{t ≥ τ} ε(t) h(t − τ)`` the
    anti-causal ``1/C`` of ``ε`` (exactly, on the finite record): one ``lfilter`` call on the
    reversed ``ε`` instead of three on ``f``, then one product with the lagged ``f``."""
    lags, rows, cols, coef, where = _curvature_layout(s)
    et = _filt(np.ones(1), C, eps[::-1])[::-1]
    r = et @ _lagged([(f[0], lags[0], 1.0), (f[1], lags[1], 1.0), (f[2], lags[2], 1.0)])
    out = np.zeros((s.n_theta, s.n_theta))
    out[rows, cols] = coef * r[where]
    return out


@cache
def _curvature_layout(
    s: Structure,
) -> tuple[tuple[range, range, range], NDArray[np.intp], NDArray[np.intp], FloatArray,
           NDArray[np.intp]]:  # fmt: skip
    """Where :func:`_armax_curvature`'s correlations go: the lags of ``y/C², u/C², ε/C²``
    (``2 … na+nc``, ``d+2 … d+nb+nc``, ``2 … 2nc``), and for every entry of ``K`` (both
    triangles) its row, column, factor (−1, 1, 2) and correlation index."""
    ic = s.na + s.nb
    lags = (range(2, s.na + s.nc + 1), range(s.d + 2, s.d + s.nb + s.nc + 1),
            range(2, 2 * s.nc + 1))  # fmt: skip
    base = (0, len(lags[0]), len(lags[0]) + len(lags[1]))
    entries: list[tuple[int, int, float, int]] = []
    for j in range(1, s.nc + 1):
        for i in range(1, s.na + 1):
            entries.append((i - 1, ic + j - 1, -1.0, base[0] + i + j - 2))
        for i in range(1, s.nb + 1):
            entries.append((s.na + i - 1, ic + j - 1, 1.0, base[1] + i + j - 2))
        for i in range(1, s.nc + 1):
            entries.append((ic + i - 1, ic + j - 1, 2.0, base[2] + i + j - 2))
    sym = entries + [(c, r, k, m) for r, c, k, m in entries if r != c and r < ic]
    rows, cols, coef, where = zip(*sym, strict=True) if sym else ((), (), (), ())
    return (lags, np.array(rows, dtype=np.intp), np.array(cols, dtype=np.intp),
            np.array(coef, dtype=float), np.array(where, dtype=np.intp))  # fmt: skip


def residual_jacobian(
    s: Structure, theta: ArrayLike, y: ArrayLike, u: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """``(ε, ∂ε/∂θ)`` of structure ``s`` at ``θ`` (``N`` and ``N × n_θ``): the filtered
    regressors of the module docstring (``∂ε/∂θ = −ψ``, Ljung §10.2), a few ``lfilter`` calls
    and shifts (:func:`_predict`, :func:`_jacobian`)."""
    th = np.asarray(theta, dtype=float)
    yy = np.asarray(y, dtype=float)
    uu = np.asarray(u, dtype=float)
    eps, w = _predict(s, th, yy, uu)
    return eps, _jacobian(s, th, yy, uu, eps, w)[0]


def prediction(
    s: Structure, theta: ArrayLike, y: ArrayLike, u: ArrayLike
) -> tuple[FloatArray, FloatArray | None]:
    """``(ε, w)`` of structure ``s`` at ``θ`` (:func:`_predict`): the prediction errors and what
    :func:`jacobian_at` reuses of them (OE/BJ's simulated output ``w``; None for ARMAX)."""
    th = np.asarray(theta, dtype=float)
    return _predict(s, th, np.asarray(y, dtype=float), np.asarray(u, dtype=float))


def jacobian_at(
    s: Structure, theta: ArrayLike, y: ArrayLike, u: ArrayLike, eps: FloatArray,
    w: FloatArray | None,
) -> FloatArray:  # fmt: skip
    """``∂ε/∂θ`` at ``θ`` from its :func:`prediction` ``(ε, w)`` (:func:`_jacobian`), without
    filtering the data for ``ε`` again: :func:`residual_jacobian` in two halves, for a caller of
    :func:`minimise` that evaluates candidates by their residuals alone."""
    th = np.asarray(theta, dtype=float)
    return _jacobian(s, th, np.asarray(y, dtype=float), np.asarray(u, dtype=float), eps, w)[0]


def cost_gradient(
    s: Structure, theta: ArrayLike, y: ArrayLike, u: ArrayLike
) -> tuple[float, FloatArray]:
    """``V(θ) = mean ε²`` and its analytic gradient ``(2/N) (∂ε/∂θ)ᵀ ε`` (the solver's)."""
    eps, J = residual_jacobian(s, theta, y, u)
    n = eps.size
    return float(eps @ eps) / n, (2.0 / n) * (J.T @ eps)


def prediction_errors(model: PemModel, y: ArrayLike, u: ArrayLike) -> FloatArray:
    """One-step prediction errors ``ε = D/C (y − B/A u)`` of ``model`` on ``y, u`` (zero
    initial conditions; for ARX and ARMAX computed as ``(A y − B u)/C``, so an unstable ARX
    ``A`` is fine). Pass prefiltered data if the model was fitted with a prefilter."""
    yy, uu = _data(y, u)
    return _errors(model.structure, model.theta, yy, uu)


# ---------------------------------------------------------------------------------------------
# starting points


def _lstsq(M: FloatArray, rhs: FloatArray, what: str) -> FloatArray:
    """``argmin ‖M θ − rhs‖`` by one Householder QR of ``[M rhs]`` (LAPACK ``dgeqrf``: ``R``
    and ``Qᵀ rhs`` without forming ``Q``) and the triangular solve ``R θ = Qᵀ rhs``; refused
    (``DataError``) when ``M`` is rank-deficient by ``numpy.linalg.matrix_rank``'s rule, on the
    singular values of ``R`` (those of ``M``): fewer than ``p`` above ``s_max · max(m, p) · eps``
    (a third of the time of ``matrix_rank`` and ``numpy.linalg.lstsq`` on the 1012 × 24 long
    ARX of :func:`_hannan_rissanen`; the same estimate to rounding)."""
    m, p = M.shape
    if p == 0:
        return np.zeros(0)
    deficient = DataError(
        f"{what}: the regressors are rank-deficient (input not persistently exciting for "
        f"these orders, or orders above the system's)"
    )
    if m < p:
        raise deficient
    a = np.empty((m, p + 1), order="F")
    a[:, :p] = M
    a[:, p] = rhs
    qr, _, _, info = dgeqrf(a, overwrite_a=1)
    R = np.triu(qr[:p, :p])
    if info != 0 or not np.all(np.isfinite(qr[:p])):
        raise deficient
    sv = np.linalg.svd(R, compute_uv=False)
    if np.count_nonzero(sv > sv.max() * max(m, p) * np.finfo(float).eps) < p:
        raise deficient
    theta, info = dtrtrs(R, qr[:p, p])
    return np.asarray(theta, dtype=float)


def arx_regressors(y: FloatArray, u: FloatArray, na: int, nb: int, d: int) -> FloatArray:
    """``Φ`` with rows ``φ(t)ᵀ = [−y(t−1) … −y(t−na), u(t−d−1) … u(t−d−nb)]`` for
    ``t = max(na, d + nb) … N−1``."""
    t0 = max(na, d + nb)
    return _lagged([(y, range(1, na + 1), -1.0), (u, range(d + 1, d + 1 + nb), 1.0)])[t0:]


def _arx_theta(
    y: FloatArray, u: FloatArray, na: int, nb: int, d: int, what: str = "arx"
) -> FloatArray:
    t0 = max(na, d + nb)
    return _lstsq(arx_regressors(y, u, na, nb, d), y[t0:], what)


def _hannan_rissanen(
    x: FloatArray, known: FloatArray | None, na: int, nb: int, nc: int, d: int, long: int
) -> FloatArray | None:
    """``[a, b, c]`` of ``A x = B known + C e`` (``known`` None: the ARMA ``A x = C e``) by
    Hannan–Rissanen: innovations ``ê`` of a long ARX/AR fit, then least squares on
    ``[−x, known, ê]``; None when the data are too short or the regressors singular."""
    n = x.size
    if n < 3 * (2 * long + na + nb + nc) + 10:
        return None
    try:
        parts = [(x, range(1, long + 1), -1.0)]
        if known is not None:
            parts.append((known, range(d + 1, d + 1 + long), 1.0))
        full = _lagged(parts)
        t_long = long + (d if known is not None else 0)
        e = x - full @ _lstsq(full[t_long:], x[t_long:], "long ARX")
        parts = [(x, range(1, na + 1), -1.0)]
        if known is not None:
            parts.append((known, range(d + 1, d + 1 + nb), 1.0))
        parts.append((e, range(1, nc + 1), 1.0))
        t0 = max(t_long, na, nb + d) + nc
        M = _lagged(parts)[t0:]
        return _lstsq(M, x[t0:], "initial estimate")
    except DataError:
        return None


def _iv_plant(y: FloatArray, u: FloatArray, na: int, nb: int, d: int) -> FloatArray:
    """``[a, b]`` by instrumental variables, instruments ``[−x(t−i), u(t−d−j)]`` with ``x`` the
    output simulated by the ARX estimate (Ljung §7.6); the ARX estimate itself when the IV
    system is singular."""
    th = _arx_theta(y, u, na, nb, d, "the ARX start of the IV estimate")
    A0 = stabilise(np.concatenate([[1.0], th[:na]]))
    x = _filt(delay_numerator(th[na:], d), A0, u)
    t0 = max(na, d + nb)
    Phi = arx_regressors(y, u, na, nb, d)
    Z = arx_regressors(x, u, na, nb, d)
    G = Z.T @ Phi
    if np.linalg.matrix_rank(G) < G.shape[0]:
        return th
    return np.asarray(np.linalg.solve(G, Z.T @ y[t0:]), dtype=float)


def _initial(s: Structure, y: FloatArray, u: FloatArray) -> FloatArray:
    long = max(2 * (s.na + s.nb + s.nc + s.nd), 10)
    if s.method == "armax":
        hr = _hannan_rissanen(y, u, s.na, s.nb, s.nc, s.d, long) if s.nc else None
        if hr is None:
            th = _arx_theta(y, u, s.na, s.nb, s.d, "the ARX start of armax")
            hr = np.concatenate([th, np.zeros(s.nc)])
        return _stabilised(s, hr)
    plant = _iv_plant(y, u, s.na, s.nb, s.d)
    if s.method == "oe":
        return _stabilised(s, plant)
    A = stabilise(np.concatenate([[1.0], plant[: s.na]]))
    B = delay_numerator(plant[s.na :], s.d)
    v = y - _filt(B, A, u)
    noise = _hannan_rissanen(v, None, s.nd, 0, s.nc, 0, long) if (s.nc or s.nd) else None
    if noise is None:
        noise = np.zeros(s.nd + s.nc)
    D = np.concatenate([[1.0], noise[: s.nd]])
    C = np.concatenate([[1.0], noise[s.nd :]])
    return _stabilised(s, s.join(A, B, C, D))


# ---------------------------------------------------------------------------------------------
# solver


@dataclass
class Solution:
    """Result of :func:`minimise`: ``θ``, ``ε`` and ``∂ε/∂θ`` there, the iterations taken and
    whether a stopping rule (not the iteration limit or a non-finite value) ended the fit."""

    theta: FloatArray
    eps: FloatArray
    jac: FloatArray
    iterations: int
    converged: bool


def _cost(eps: FloatArray) -> float:
    with np.errstate(over="ignore", invalid="ignore"):
        c = float(eps @ eps)
    return c if math.isfinite(c) else math.inf


@dataclass(frozen=True)
class DampedSteps:
    """The Levenberg–Marquardt steps of one Jacobian for every damping ``λ``, from one
    factorisation: ``δ(λ)`` solves ``(JᵀJ + λ S²) δ = −Jᵀε``, ``S = diag(‖J_i‖)`` (Marquardt's
    column scaling), i.e. the least-squares problem ``[J S⁻¹; √λ I] S δ = [−ε; 0]``.

    :meth:`of` takes a Householder QR of ``[J ε]`` (one LAPACK ``dgeqrf``, ``Q`` not formed):
    ``J = Q R``, ``z = Qᵀε``, the column norms of ``J`` are those of ``R``; then the SVD of the
    small ``R S⁻¹ = U diag(s) Vᵀ`` (``n_θ × n_θ``), so that ``J S⁻¹ = (QU) diag(s) Vᵀ`` and
    ``δ(λ) = −S⁻¹ V diag(s / (s² + λ)) Uᵀ z`` costs a few small products per ``λ`` (Nocedal &
    Wright, *Numerical Optimization*, 2nd ed., §10.3). Half the time of the SVD of the
    ``N × n_θ`` scaled Jacobian it replaces, whose ``U`` is never needed.

    With ``curvature`` ``K = Σ ε ∂²ε/∂θ∂θᵀ`` (ARMAX: :func:`_armax_curvature`) the steps are
    Newton's, ``(JᵀJ + K + λ S²) δ = −Jᵀε`` (the full Hessian of ``½ Σ ε²``), by the
    eigendecomposition ``S⁻¹ (JᵀJ + K) S⁻¹ = V diag(μ) Vᵀ``, ``δ(λ) = −S⁻¹ V diag(1/(μ + λ))
    Vᵀ S⁻¹ Jᵀε`` — if that matrix is positive definite with ``μ_min > NEWTON_MIN_EIGEN ·
    μ_max``; otherwise (far from a minimum, or ill-conditioned) Gauss–Newton's as above.
    Gauss–Newton converges only linearly where ``K`` is not negligible (rate ``ρ((JᵀJ)⁻¹ K)``,
    0.1–0.4 on the SIMUBF ARMAX fits); Newton's step quadratically."""

    v: FloatArray
    curv: FloatArray
    grad: FloatArray
    norms: FloatArray
    newton: bool
    rs: FloatArray  # R S⁻¹
    z: FloatArray  # Qᵀε

    @classmethod
    def of(
        cls, J: FloatArray, eps: FloatArray, curvature: FloatArray | None = None
    ) -> DampedSteps | None:
        """The factorisation at ``(J, ε)`` (and ``K``); None if LAPACK fails or overflows (an
        extreme Jacobian)."""
        n, p = J.shape
        a = np.empty((n, p + 1), order="F")
        a[:, :p] = J
        a[:, p] = eps
        qr, _, _, info = dgeqrf(a, overwrite_a=1)
        R = np.triu(qr[:p, :p])
        norms = np.sqrt(np.einsum("ij,ij->j", R, R))
        norms[norms == 0.0] = 1.0
        if info != 0 or not np.all(np.isfinite(norms)):
            return None
        Rs, z = R / norms, qr[:p, p]
        if curvature is not None:
            mu, V, info = dsyevd(Rs.T @ Rs + curvature / np.outer(norms, norms))
            if info == 0 and np.all(np.isfinite(mu)) and mu[0] > NEWTON_MIN_EIGEN * mu[-1]:
                return cls(V, mu, V.T @ (Rs.T @ z), norms, True, Rs, z)
        return cls._gauss_newton(Rs, z, norms)

    @classmethod
    def _gauss_newton(cls, Rs: FloatArray, z: FloatArray, norms: FloatArray) -> DampedSteps | None:
        U, sv, Vt, info = dgesdd(Rs)
        if info != 0:
            return None
        return cls(Vt.T, sv * sv, sv * (U.T @ z), norms, False, Rs, z)

    def gauss_newton(self) -> DampedSteps | None:
        """Gauss–Newton's steps of the same factorisation (``self`` if they are already)."""
        return DampedSteps._gauss_newton(self.rs, self.z, self.norms) if self.newton else self

    def __call__(self, lam: float) -> FloatArray:
        """``δ(λ) = −S⁻¹ V (g / (μ + λ))``."""
        return np.asarray(-(self.v @ (self.grad / (self.curv + lam))) / self.norms)


#: ``residuals(θ) -> (ε, aux)`` of :func:`minimise`: the residuals of a candidate and whatever
#: of their computation the Jacobian reuses (OE/BJ's simulated output; None if nothing)
Residuals = Callable[[FloatArray], tuple[FloatArray, Any]]
#: ``jacobian(θ, ε, aux, curvature) -> (J, K)`` of :func:`minimise`: ``∂ε/∂θ`` at an accepted
#: ``θ`` from its residuals, and, when ``curvature`` is asked, ``K = Σ ε ∂²ε/∂θ∂θᵀ`` (or None)
Jacobian = Callable[[FloatArray, FloatArray, Any, bool], tuple[FloatArray, FloatArray | None]]


def minimise(
    residuals: Residuals, jacobian: Jacobian, theta0: ArrayLike, *,
    stabilised: Callable[[FloatArray], FloatArray], scale: float,
    max_iterations: int = MAX_ITERATIONS,
) -> Solution:  # fmt: skip
    """The one Levenberg–Marquardt driver: minimise ``Σ ε(θ)²`` from ``theta0`` (Marquardt's
    column scaling and damping schedule; Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
    §10.3; Ljung §10.2). Used by :func:`levenberg_marquardt` (the ARMAX/OE/BJ fits) and by
    :func:`clid_ros.core.direct.joint_oe` (the two-output OE).

    Each iteration factorises ``(J, ε)`` once (:class:`DampedSteps`: one QR of ``[J ε]`` and a
    small SVD, or with ``K`` the eigendecomposition of the scaled Hessian) and tries the
    damped steps ``δ(λ)`` in Marquardt's column scaling: the damped Newton step where
    ``jacobian`` returns a curvature ``K`` and the Hessian is positive definite, else
    Gauss–Newton's ``[J; √λ S] δ = [−ε; 0]``. A candidate ``stabilised(θ + δ)`` is accepted if
    it lowers the cost (then λ ÷ 10, at least 1e-12); a rejected Newton candidate is retried
    with Gauss–Newton's step at the same λ, a rejected Gauss–Newton one with λ × 10. The start's
    Jacobian is asked without curvature (the start may be far from a minimum), the accepted
    candidates' with it; ``residuals`` is called once per candidate, ``jacobian`` once per
    accepted one with that candidate's ``(ε, aux)`` (the work of the residuals reused).

    Stops, ``converged`` True, when the relative cost decrease of an accepted step is below
    ``COST_TOL``, a rejected candidate's cost is within ``COST_TOL`` (relative) of the current
    one (the cost is at its minimum to rounding), the step is below ``STEP_TOL`` relative to
    ``θ``, the cost is below ``1e-28 · scale`` (zero to rounding; ``scale`` the data's sum of
    squares), or λ exceeds ``MAX_DAMPING`` (no descent direction left: a local minimum);
    ``converged`` is False after ``max_iterations``, when the start's cost or Jacobian is not
    finite, when an accepted ``θ``'s Jacobian is not finite, or when LAPACK fails on an extreme
    Jacobian (the last finite ``θ`` is kept)."""
    theta = stabilised(np.array(theta0, dtype=float))
    with np.errstate(over="ignore", invalid="ignore"):
        eps, aux = residuals(theta)
        cost = _cost(eps)
        J, K = jacobian(theta, eps, aux, False)  # the start's step: Gauss-Newton's
        if not math.isfinite(cost) or not np.all(np.isfinite(J)):
            return Solution(theta, eps, np.nan_to_num(J), 0, False)
        lam = 1e-3
        for it in range(1, max_iterations + 1):
            if cost <= 1e-28 * scale:
                return Solution(theta, eps, J, it - 1, True)
            steps = DampedSteps.of(J, eps, K)
            if steps is None:  # LAPACK gave up on an extreme Jacobian: keep θ
                return Solution(theta, eps, J, it - 1, False)
            while True:
                cand = stabilised(theta + steps(lam))
                c_eps, c_aux = residuals(cand)
                c_cost = _cost(c_eps)
                if c_cost < cost:
                    break
                if c_cost - cost <= COST_TOL * cost:  # no change beyond rounding: a minimum
                    return Solution(theta, eps, J, it, True)
                if steps.newton:  # the quadratic model failed: Gauss–Newton's step, same λ
                    steps = steps.gauss_newton()
                    if steps is None:
                        return Solution(theta, eps, J, it - 1, False)
                    continue
                lam *= 10.0
                if lam > MAX_DAMPING:
                    return Solution(theta, eps, J, it, True)
            dt = cand - theta
            small_step = math.sqrt(dt @ dt) <= STEP_TOL * (math.sqrt(theta @ theta) + STEP_TOL)
            small_drop = cost - c_cost <= COST_TOL * cost
            theta, eps, cost = cand, c_eps, c_cost
            lam = max(lam / 10.0, 1e-12)
            J, K = jacobian(theta, eps, c_aux, True)
            if not np.all(np.isfinite(J)):
                return Solution(theta, eps, np.nan_to_num(J), it, False)
            if small_step or small_drop:
                return Solution(theta, eps, J, it, True)
    return Solution(theta, eps, J, max_iterations, False)


def levenberg_marquardt(
    s: Structure, theta0: ArrayLike, y: FloatArray, u: FloatArray,
    max_iterations: int = MAX_ITERATIONS,
) -> Solution:  # fmt: skip
    """Minimise ``Σ ε(t, θ)²`` of structure ``s`` on ``(y, u)`` from ``theta0`` by
    :func:`minimise` (the algorithm and its stopping rules are stated there): the residuals
    :func:`_predict` (OE/BJ's simulated output reused by the Jacobian), the analytic Jacobian
    :func:`_jacobian` with, for ARMAX, the curvature :func:`_armax_curvature` (Newton's steps
    from the second iteration on), candidates stabilised by :func:`_stabilised` (a reflected
    candidate is accepted only if it lowers the cost), ``scale = yᵀy``."""

    def residuals(theta: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        return _predict(s, theta, y, u)

    def jacobian(
        theta: FloatArray, eps: FloatArray, w: FloatArray | None, curvature: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        return _jacobian(s, theta, y, u, eps, w, curvature=curvature)

    return minimise(residuals, jacobian, theta0, stabilised=lambda th: _stabilised(s, th),
                    scale=max(float(y @ y), 1e-300), max_iterations=max_iterations)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# public fits


def _model(
    s: Structure, theta: FloatArray, eps: FloatArray, psi: FloatArray, iterations: int,
    converged: bool, sy: float, su: float,
) -> PemModel:  # fmt: skip
    """Undo the power-of-two scaling (``b`` by ``sy/su``, ε by ``sy``) and build the model."""
    n = eps.size
    p = s.n_theta
    factor = np.ones(p)
    factor[s.na : s.na + s.nb] = sy / su
    sigma2 = float(eps @ eps) / max(n - p, 1)
    info = psi.T @ psi
    try:
        inv = np.linalg.pinv(info, hermitian=True) if p else np.zeros((0, 0))
    except np.linalg.LinAlgError:
        inv = np.full((p, p), np.nan)
    with np.errstate(over="ignore", invalid="ignore"):
        cov = sigma2 * inv * np.outer(factor, factor)
        th = theta * factor
        cost = float(eps @ eps) / n * sy * sy
    if not (np.all(np.isfinite(th)) and math.isfinite(cost) and np.all(np.isfinite(cov))):
        raise DataError("the fit overflows at the scale of the data (theta, cost or covariance)")
    A, B, C, D = s.split(th)
    nd = s.na if s.method in ("arx", "armax") else s.nd
    return PemModel(
        method=s.method, A=A, B=B, C=C, D=D, na=s.na, nb=s.nb, nc=s.nc, nd=nd, d=s.d,
        theta=th, cost=cost, iterations=iterations, converged=converged, covariance=cov,
    )  # fmt: skip


def _prepare(
    s: Structure, y: Any, u: Any, prefilter: tuple[ArrayLike, ArrayLike] | None
) -> tuple[FloatArray, FloatArray, float, float]:
    yy, uu = _data(y, u)
    _check_length(s, yy.size)
    yy, uu = _prefiltered(yy, uu, prefilter)
    sy, su = _pow2(yy), _pow2(uu)
    return yy / sy, uu / su, sy, su


def _scaled_initial(
    s: Structure, initial: ArrayLike | None, sy: float, su: float
) -> FloatArray | None:
    if initial is None:
        return None
    try:
        th = np.asarray(initial, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError("initial must be a vector of numbers") from None
    if th.shape != (s.n_theta,) or not np.all(np.isfinite(th)):
        raise ParameterError(f"initial must be {s.n_theta} finite numbers, got shape {th.shape}")
    th = th.copy()
    th[s.na : s.na + s.nb] *= su / sy
    return th


def arx(
    y: ArrayLike, u: ArrayLike, na: int, nb: int, d: int = 0, *,
    prefilter: tuple[ArrayLike, ArrayLike] | None = None,
) -> PemModel:  # fmt: skip
    """ARX ``A y = B u + e`` by linear least squares on :func:`arx_regressors` (Ljung §7.3).

    Parameters
    ----------
    y, u : 1-D arrays of equal length (output and input)
    na, nb, d : orders of ``A`` (``>= 0``) and of ``B`` (``>= 1``), delay (``>= 0``)
    prefilter : optional ``(num, den)`` of ``L(q)``, stable ``den``

    Raises
    ------
    ParameterError, DataError
        Bad orders or prefilter; non-finite or mis-shaped data, too few samples, or regressors
        without full rank.
    """
    s = Structure("arx", _order(na, "na", 0), _order(nb, "nb", 1), 0, 0, _order(d, "d", 0))
    yy, uu, sy, su = _prepare(s, y, u, prefilter)
    t0 = max(s.na, s.nb + s.d)
    with one_thread():  # small dense solves: one BLAS thread (core/blas.py)
        Phi = arx_regressors(yy, uu, s.na, s.nb, s.d)
        theta = _lstsq(Phi, yy[t0:], "arx")
        eps = yy[t0:] - Phi @ theta
        return _model(s, theta, eps, Phi, 0, True, sy, su)


def _iterative(
    s: Structure, y: Any, u: Any, prefilter: tuple[ArrayLike, ArrayLike] | None,
    initial: ArrayLike | None, max_iterations: int,
) -> PemModel:  # fmt: skip
    max_iterations = _order(max_iterations, "max_iterations", 0)
    yy, uu, sy, su = _prepare(s, y, u, prefilter)
    theta0 = _scaled_initial(s, initial, sy, su)
    with one_thread():  # small dense solves: one BLAS thread (core/blas.py)
        if theta0 is None:
            theta0 = _initial(s, yy, uu)
        sol = levenberg_marquardt(s, theta0, yy, uu, max_iterations)
        return _model(s, sol.theta, sol.eps, -sol.jac, sol.iterations, sol.converged, sy, su)


def armax(
    y: ArrayLike, u: ArrayLike, na: int, nb: int, nc: int, d: int = 0, *,
    prefilter: tuple[ArrayLike, ArrayLike] | None = None, initial: ArrayLike | None = None,
    max_iterations: int = MAX_ITERATIONS,
) -> PemModel:  # fmt: skip
    """ARMAX ``A y = B u + C e`` by prediction error (Levenberg–Marquardt, analytic gradient);
    ``θ = [a, b, c]``, start from a Hannan–Rissanen ARX fit (or ``initial``). ``C`` is kept
    stable (reflection). Raises ``ParameterError``/``DataError`` as :func:`arx`."""
    s = Structure(
        "armax", _order(na, "na", 0), _order(nb, "nb", 1), _order(nc, "nc", 0), 0,
        _order(d, "d", 0),
    )  # fmt: skip
    return _iterative(s, y, u, prefilter, initial, max_iterations)


def oe(
    y: ArrayLike, u: ArrayLike, nb: int, nf: int, d: int = 0, *,
    prefilter: tuple[ArrayLike, ArrayLike] | None = None, initial: ArrayLike | None = None,
    max_iterations: int = MAX_ITERATIONS,
) -> PemModel:  # fmt: skip
    """Output error ``y = B/F u + e`` by prediction error; the model's ``A`` is ``F`` (``na =
    nf``), ``θ = [f, b]``; start from an IV estimate (or ``initial``); ``F`` kept stable.
    Raises ``ParameterError``/``DataError`` as :func:`arx`."""
    s = Structure("oe", _order(nf, "nf", 0), _order(nb, "nb", 1), 0, 0, _order(d, "d", 0))
    return _iterative(s, y, u, prefilter, initial, max_iterations)


def bj(
    y: ArrayLike, u: ArrayLike, nb: int, nc: int, nd: int, nf: int, d: int = 0, *,
    prefilter: tuple[ArrayLike, ArrayLike] | None = None, initial: ArrayLike | None = None,
    max_iterations: int = MAX_ITERATIONS,
) -> PemModel:  # fmt: skip
    """Box–Jenkins ``y = B/F u + C/D e`` by prediction error; the model's ``A`` is ``F`` (``na =
    nf``), ``θ = [f, b, c, d]``; start from the IV plant and a Hannan–Rissanen ARMA fit of its
    residual (or ``initial``); ``F``, ``C``, ``D`` kept stable. Raises
    ``ParameterError``/``DataError`` as :func:`arx`."""
    s = Structure(
        "bj", _order(nf, "nf", 0), _order(nb, "nb", 1), _order(nc, "nc", 0),
        _order(nd, "nd", 0), _order(d, "d", 0),
    )  # fmt: skip
    return _iterative(s, y, u, prefilter, initial, max_iterations)


# ---------------------------------------------------------------------------------------------
# covariance robust to coloured residuals


def newey_west_lag(n: int) -> int:
    """The Bartlett kernel's truncation lag ``⌊4 (N/100)^{2/9}⌋`` (Newey & West, "Automatic
    lag selection in covariance matrix estimation", Rev. Econ. Stud. 61, 1994): 7 at N = 2048."""
    return int(4.0 * (max(n, 1) / 100.0) ** (2.0 / 9.0))


def hac_scores(g: ArrayLike, lag: int) -> FloatArray:
    """``Σ_{|τ|≤L} (1 − |τ|/(L+1)) Σ_t g_t g_{t−τ}ᵀ``: the long-run covariance of the score rows
    ``g_t`` (N × p) with Bartlett weights (Newey & West 1987, positive semi-definite by
    construction)."""
    gg = np.asarray(g, dtype=float)
    out = gg.T @ gg
    for tau in range(1, int(lag) + 1):
        if tau >= gg.shape[0]:
            break
        c = gg[tau:].T @ gg[:-tau]
        out += (1.0 - tau / (lag + 1.0)) * (c + c.T)
    return np.asarray(out, dtype=float)


def robust_covariance(model: PemModel, y: ArrayLike, u: ArrayLike, *,
                      prefilter: tuple[ArrayLike, ArrayLike] | None = None,
                      lag: int | None = None) -> FloatArray:  # fmt: skip
    """The sandwich ``H⁻¹ S H⁻¹`` of ``model``'s criterion on ``y, u``: ``H = ΨᵀΨ``, ``S`` the
    :func:`hac_scores` of ``ψ_t ε_t`` (lag :func:`newey_west_lag` by default). Unlike
    :attr:`PemModel.covariance` (``σ̂² H⁻¹``, white ε) it holds when the residuals are
    coloured — an output error whose disturbance is not white: Ljung §9.3, "the asymptotic
    covariance … for a general noise", ``P = R⁻¹ Q R⁻¹``. Pass the data the model was fitted on
    (``prefilter`` as given to the fit)."""
    with one_thread():
        yy, uu = _prefiltered(*_data(y, u), prefilter)
        eps, jac = residual_jacobian(model.structure, model.theta, yy, uu)
        psi = -jac
        h_inv = np.linalg.pinv(psi.T @ psi, hermitian=True)
        lag = newey_west_lag(eps.size) if lag is None else int(lag)
        return np.asarray(h_inv @ hac_scores(psi * eps[:, None], lag) @ h_inv, dtype=float)
