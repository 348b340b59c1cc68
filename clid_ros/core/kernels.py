"""Sample loop of the recursive estimators, written once for the interpreter and for numba.

Everything here is plain loops over numpy arrays and scalars, so the *same* source runs interpreted
(the reference implementation) and compiled by ``numba.njit`` (``clid_ros.core.accel``); per-sample
and batch estimation both call :func:`run_block` (with a block of one sample, or of N).

Algorithms (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE Algorithms", "X-CLOE – the algorithm";
direct approach "Identification in closed loop – direct approach"):

* predictor controller  ``S û(t) = -R ŷ(t) + T r(t)``  (``T = S`` for actuator injection)
* regressor  ``φ(t) = [-ŷ(t) … -ŷ(t-nA+1), û(t-d) … û(t-d-nB+1)]`` (RLS: measured y, u)
* X-CLOE appends ``ε_CLf(t) … ε_CLf(t-nH+1)`` with ``ε_CLf = ε_CL / S``
* a priori error  ``ε⁰(t+1) = y(t+1) - θ̂ᵀ(t) φ(t)``
* observation vector  ``Φ = φ`` (RLS, CLOE, X-CLOE), ``Φ = (S/P̂) φ`` (F-CLOE with a fixed P̂,
  AF-CLOE with ``P̂(t) = Â(t) S + B̂(t) R``, adopted only when Schur-stable)
* PAA  ``F(t+1) = [F - FΦΦᵀF / (λ1/λ2 + ΦᵀFΦ)] / λ1``,  ``θ̂(t+1) = θ̂(t) + F(t+1) Φ ε⁰(t+1)``
  (001_d05c7d16d2c69aac.txt, "The Parameter Adaptation Algorithm"), with
  ``λ1(t) = λ0 λ1(t-1) + 1 - λ0`` (CLID ``lam1``/``lam0``: decreasing gain, fixed or variable
  forgetting), optional constant trace, and a trace ceiling against covariance wind-up.
* a posteriori prediction  ``ŷ(t+1) = θ̂ᵀ(t+1) φ(t)``.

F is kept as ``U D Uᵀ`` (U unit upper triangular, D > 0) and updated by Bierman's UD measurement
update, so it stays symmetric positive definite by construction (the textbook update went negative
after ≈73k steps with λ1 = 0.99).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

_F = TypeVar("_F", bound=Callable[..., Any])

try:  # numba present: helpers become inlinable into the compiled run_block, yet stay plain Python
    from numba.extending import register_jitable as _jitable
except Exception:  # pragma: no cover - exercised only where numba is missing or broken

    def _jitable(fn: _F) -> _F:  # type: ignore[no-redef]
        return fn


ALG_RLS = 0
ALG_CLOE = 1
ALG_FCLOE = 2
ALG_AFCLOE = 3
ALG_XCLOE = 4

# integer configuration (icfg)
IC_ALG = 0
IC_NA = 1
IC_NB = 2
IC_D = 3
IC_NH = 4
IC_FILTER_AFTER = 5
IC_FILTER_GIVEN = 6
IC_SIZE = 7

# float configuration (fcfg)
FC_LAM0 = 0
FC_LAM2 = 1
FC_TRACE_MAX = 2
FC_TRACE_TARGET = 3
FC_SIZE = 4

# integer state (ist)
IS_T = 0  # samples consumed
IS_UPDATES = 1  # parameter updates performed
IS_SKIPPED_Y = 2  # updates skipped because y (or, for RLS, the regressor) was not finite
IS_HELD_R = 3  # non-finite excitation samples replaced by the previous value
IS_FILTER_ADOPTED = 4  # 1 once a stable filter P̂ is in use (F-CLOE / AF-CLOE)
IS_FILTER_REJECTED = 5  # AF-CLOE: samples where P̂(t) was unstable and the old filter was kept
IS_TRACE_CLIPPED = 6  # updates where the trace ceiling was applied
IS_SIZE = 7

# float state (fst)
FS_LAM1 = 0
FS_LAST_R = 1
FS_LAST_EPS0 = 2
FS_SUM_EPS2 = 3  # Σ ε⁰² over performed updates (error-variance estimate for the monitor)
FS_SIZE = 4


@_jitable
def shift_in(buf: np.ndarray, value: float) -> None:
    """``buf[i] <- buf[i-1]``, ``buf[0] <- value`` (index i holds the value of i samples ago)."""
    for i in range(buf.shape[0] - 1, 0, -1):
        buf[i] = buf[i - 1]
    if buf.shape[0] > 0:
        buf[0] = value


@_jitable
def shift_rows(buf: np.ndarray, row: np.ndarray) -> None:
    """Row-wise :func:`shift_in` for a history of vectors."""
    for i in range(buf.shape[0] - 1, 0, -1):
        for j in range(buf.shape[1]):
            buf[i, j] = buf[i - 1, j]
    if buf.shape[0] > 0:
        for j in range(buf.shape[1]):
            buf[0, j] = row[j]


@_jitable
def schur_stable(p: np.ndarray, work: np.ndarray) -> bool:
    """Schur–Cohn step-down test: every root of ``p(z⁻¹)`` strictly inside the unit circle.

    Same recursion as ``clid_ros.core.poly.is_schur_stable`` (``work`` is scratch of len(p)).
    """
    n = p.shape[0] - 1
    while n > 0 and p[n] == 0.0:
        n -= 1
    if p[0] == 0.0:
        return False
    for i in range(n + 1):
        work[i] = p[i] / p[0]
    while n > 0:
        k = work[n]
        if not abs(k) < 1.0 - 1e-12:  # poly.SCHUR_MARGIN: an integrator is not stable
            return False
        den = 1.0 - k * k
        # in-place step-down: a_i <- (a_i - k a_{n-i}) / (1 - k²), i = 0..n-1 (pairwise)
        for i in range(n // 2 + 1):
            j = n - i
            a_i = work[i]
            a_j = work[j]
            work[i] = (a_i - k * a_j) / den
            if j != i and j != n:
                work[j] = (a_j - k * a_i) / den
        n -= 1
    return True


@_jitable
def char_poly_from_theta(
    theta: np.ndarray, na: int, nb: int, d: int, R: np.ndarray, S: np.ndarray, out: np.ndarray
) -> None:
    """``out <- Â S + B̂ R`` with ``Â = [1, a1..a_na]``, ``B̂ = [0]*(d+1) + [b1..b_nb]``."""
    for i in range(out.shape[0]):
        out[i] = 0.0
    ns1 = S.shape[0]
    nr1 = R.shape[0]
    for j in range(ns1):
        out[j] += S[j]
    for i in range(na):
        ai = theta[i]
        for j in range(ns1):
            out[i + 1 + j] += ai * S[j]
    for i in range(nb):
        bi = theta[na + i]
        for j in range(nr1):
            out[d + 1 + i + j] += bi * R[j]


@_jitable
def ud_update(
    U: np.ndarray,
    D: np.ndarray,
    h: np.ndarray,
    r: float,
    f: np.ndarray,
    v: np.ndarray,
    b: np.ndarray,
) -> float:
    """Bierman's UD measurement update of ``F = U D Uᵀ`` with observation ``h`` and variance ``r``.

    On return ``U D Uᵀ = F - F h hᵀ F / (r + hᵀ F h)`` and ``b / alpha = F h / (r + hᵀ F h)``,
    where ``alpha = r + hᵀ F h`` is returned (Bierman 1977, "Factorization Methods for Discrete
    Sequential Estimation", ch. V; D stays positive because every factor beta/alpha is positive).
    """
    n = h.shape[0]
    for j in range(n):
        acc = h[j]
        for i in range(j):
            acc += U[i, j] * h[i]
        f[j] = acc
    for j in range(n):
        v[j] = D[j] * f[j]
    alpha = r + v[0] * f[0]
    D[0] = D[0] * r / alpha
    b[0] = v[0]
    for j in range(1, n):
        beta = alpha
        alpha = alpha + v[j] * f[j]
        lam = -f[j] / beta
        D[j] = D[j] * beta / alpha
        for i in range(j):
            u_old = U[i, j]
            U[i, j] = u_old + b[i] * lam
            b[i] = b[i] + v[j] * u_old
        b[j] = v[j]
    return alpha


@_jitable
def ud_trace(U: np.ndarray, D: np.ndarray) -> float:
    """``trace(U D Uᵀ) = Σ_j D_j (1 + Σ_{i<j} U_ij²)``."""
    n = D.shape[0]
    tr = 0.0
    for j in range(n):
        s = 1.0
        for i in range(j):
            s += U[i, j] * U[i, j]
        tr += D[j] * s
    return tr


def run_block(
    icfg: np.ndarray,
    fcfg: np.ndarray,
    R: np.ndarray,
    S: np.ndarray,
    T: np.ndarray,
    theta: np.ndarray,
    U: np.ndarray,
    D: np.ndarray,
    ist: np.ndarray,
    fst: np.ndarray,
    yhat_h: np.ndarray,
    uhat_h: np.ndarray,
    r_h: np.ndarray,
    ym_h: np.ndarray,
    um_h: np.ndarray,
    epsf_h: np.ndarray,
    phi: np.ndarray,
    Phi: np.ndarray,
    phi_h: np.ndarray,
    Phi_h: np.ndarray,
    Pf: np.ndarray,
    Ptmp: np.ndarray,
    work: np.ndarray,
    f: np.ndarray,
    v: np.ndarray,
    b: np.ndarray,
    y_in: np.ndarray,
    r_in: np.ndarray,
    u_in: np.ndarray,
    theta_out: np.ndarray,
    yhat_out: np.ndarray,
    eps0_out: np.ndarray,
    record_theta: bool,
) -> None:
    """Consume ``y_in[k], r_in[k], u_in[k]`` for every k, updating all state arrays in place.

    ``theta_out[k]`` (when ``record_theta``), ``yhat_out[k]`` (a posteriori ŷ(t)) and
    ``eps0_out[k]`` (a priori error ε⁰(t), NaN where no update happened) are written per sample.
    """
    alg = icfg[IC_ALG]
    na = icfg[IC_NA]
    nb = icfg[IC_NB]
    d = icfg[IC_D]
    nh = icfg[IC_NH]
    filter_after = icfg[IC_FILTER_AFTER]
    filter_given = icfg[IC_FILTER_GIVEN]
    lam0 = fcfg[FC_LAM0]
    lam2 = fcfg[FC_LAM2]
    trace_max = fcfg[FC_TRACE_MAX]
    trace_target = fcfg[FC_TRACE_TARGET]
    n = theta.shape[0]
    ns = S.shape[0] - 1
    nr = R.shape[0] - 1
    nt = T.shape[0] - 1
    npf = Pf.shape[0] - 1
    filtered = alg in (ALG_FCLOE, ALG_AFCLOE)

    for k in range(y_in.shape[0]):
        y = y_in[k]
        r = r_in[k]
        u = u_in[k]
        if not math.isfinite(r):
            r = fst[FS_LAST_R]
            ist[IS_HELD_R] += 1
        fst[FS_LAST_R] = r
        y_ok = math.isfinite(y)
        eps0_out[k] = math.nan

        # --- parameter adaptation on the new measurement y(t) ------------------------------
        if ist[IS_T] > 0:
            yhat0 = 0.0
            phi_ok = True
            for i in range(n):
                yhat0 += theta[i] * phi[i]
                if not math.isfinite(phi[i]):
                    phi_ok = False
            if y_ok and phi_ok:
                eps0 = y - yhat0
                lam1 = fst[FS_LAM1]
                alpha = ud_update(U, D, Phi, lam1 / lam2, f, v, b)
                gain = eps0 / (alpha * lam2)
                for i in range(n):
                    theta[i] += b[i] * gain
                for i in range(n):
                    D[i] = D[i] / lam1
                tr = ud_trace(U, D)
                if trace_target > 0.0 and tr < trace_target:
                    scale = trace_target / tr
                    for i in range(n):
                        D[i] *= scale
                    tr = trace_target
                if tr > trace_max:
                    scale = trace_max / tr
                    for i in range(n):
                        D[i] *= scale
                    ist[IS_TRACE_CLIPPED] += 1
                fst[FS_LAM1] = lam0 * lam1 + 1.0 - lam0
                fst[FS_LAST_EPS0] = eps0
                fst[FS_SUM_EPS2] += eps0 * eps0
                eps0_out[k] = eps0
                ist[IS_UPDATES] += 1
            else:
                ist[IS_SKIPPED_Y] += 1
            yhat = 0.0
            for i in range(n):
                yhat += theta[i] * phi[i]
        else:
            yhat = 0.0
        eps = y - yhat if y_ok else 0.0
        yhat_out[k] = yhat

        # --- closed-loop predictor: S û(t) = -R ŷ(t) + T r(t) ------------------------------
        shift_in(yhat_h, yhat)
        shift_in(r_h, r)
        acc = 0.0
        for i in range(nt + 1):
            acc += T[i] * r_h[i]
        for i in range(nr + 1):
            acc -= R[i] * yhat_h[i]
        for i in range(1, ns + 1):
            acc -= S[i] * uhat_h[i - 1]
        shift_in(uhat_h, acc / S[0])
        shift_in(ym_h, y)
        shift_in(um_h, u)

        # --- regressor φ(t) ------------------------------------------------------------------
        if alg == ALG_RLS:
            for i in range(na):
                phi[i] = -ym_h[i]
            for i in range(nb):
                phi[na + i] = um_h[d + i]
        else:
            for i in range(na):
                phi[i] = -yhat_h[i]
            for i in range(nb):
                phi[na + i] = uhat_h[d + i]
        if alg == ALG_XCLOE:
            accf = eps
            for i in range(1, ns + 1):
                accf -= S[i] * epsf_h[i - 1]
            shift_in(epsf_h, accf / S[0])
            for i in range(nh):
                phi[na + nb + i] = epsf_h[i]

        # --- observation vector Φ(t) ---------------------------------------------------------
        if filtered:
            if alg == ALG_AFCLOE and ist[IS_UPDATES] >= filter_after:
                char_poly_from_theta(theta, na, nb, d, R, S, Ptmp)
                if schur_stable(Ptmp, work):
                    for i in range(npf + 1):
                        Pf[i] = Ptmp[i]
                    ist[IS_FILTER_ADOPTED] = 1
                elif ist[IS_FILTER_ADOPTED] == 1:
                    ist[IS_FILTER_REJECTED] += 1
            elif ist[IS_FILTER_ADOPTED] == 0:
                if filter_given == 1:
                    ist[IS_FILTER_ADOPTED] = 1
                elif ist[IS_UPDATES] >= filter_after:
                    char_poly_from_theta(theta, na, nb, d, R, S, Ptmp)
                    if schur_stable(Ptmp, work):
                        for i in range(npf + 1):
                            Pf[i] = Ptmp[i]
                        ist[IS_FILTER_ADOPTED] = 1
            shift_rows(phi_h, phi)
            if ist[IS_FILTER_ADOPTED] == 1:
                for j in range(n):
                    accp = 0.0
                    for i in range(ns + 1):
                        accp += S[i] * phi_h[i, j]
                    for i in range(1, npf + 1):
                        accp -= Pf[i] * Phi_h[i - 1, j]
                    Phi[j] = accp / Pf[0]
            else:
                for j in range(n):
                    Phi[j] = phi[j]
            shift_rows(Phi_h, Phi)
        else:
            for j in range(n):
                Phi[j] = phi[j]

        ist[IS_T] += 1
        if record_theta:
            for i in range(n):
                theta_out[k, i] = theta[i]


def alloc_state(
    alg: int, na: int, nb: int, d: int, nh: int, ns: int, nr: int, nt: int, fin: float
) -> dict[str, np.ndarray]:
    """Zero-initialised state arrays for :func:`run_block` (``F0 = fin·I``: U = I, D = fin)."""
    n = na + nb + (nh if alg == ALG_XCLOE else 0)
    npf = max(na + ns, d + nb + nr)
    n_hist_phi = ns + 1 if alg in (ALG_FCLOE, ALG_AFCLOE) else 0
    n_hist_Phi = npf if alg in (ALG_FCLOE, ALG_AFCLOE) else 0
    fst = np.zeros(FS_SIZE)
    fst[FS_LAM1] = 1.0
    return {
        "theta": np.zeros(n),
        "U": np.eye(n),
        "D": np.full(n, float(fin)),
        "ist": np.zeros(IS_SIZE, dtype=np.int64),
        "fst": fst,
        "yhat_h": np.zeros(max(na, nr + 1)),
        "uhat_h": np.zeros(max(d + nb, ns, 1)),
        "r_h": np.zeros(nt + 1),
        "ym_h": np.zeros(max(na, 1)),
        "um_h": np.zeros(max(d + nb, 1)),
        "epsf_h": np.zeros(max(nh, ns, 1)),
        "phi": np.zeros(n),
        "Phi": np.zeros(n),
        "phi_h": np.zeros((n_hist_phi, n)),
        "Phi_h": np.zeros((n_hist_Phi, n)),
        "Pf": np.zeros(npf + 1),
        "Ptmp": np.zeros(npf + 1),
        "work": np.zeros(npf + 1),
        "f": np.zeros(n),
        "v": np.zeros(n),
        "b": np.zeros(n),
    }


STATE_ORDER = (
    "theta", "U", "D", "ist", "fst", "yhat_h", "uhat_h", "r_h", "ym_h", "um_h", "epsf_h",
    "phi", "Phi", "phi_h", "Phi_h", "Pf", "Ptmp", "work", "f", "v", "b",
)  # fmt: skip
