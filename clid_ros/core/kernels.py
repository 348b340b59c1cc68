"""Sample loop of the recursive estimators, written once for the interpreter and for numba.

Everything here is plain Python over numpy arrays and scalars and imports no numba: the *same*
source runs interpreted (the reference implementation, and the fallback without numba) and
compiled by ``numba.njit`` (:mod:`clid_ros.core.accel` registers the functions listed in
:data:`JITABLE` and compiles the entry points :func:`run_block` and :func:`run_one`). Batch and
per-sample estimation both go through :func:`consume` (``run_one`` hands it one sample), so
they give the same numbers to the bit.

The whole state of one estimator is one :class:`KernelState`: settings, θ̂, the UD factors of
F, the signal histories, counters and scratch, each a named field. :func:`consume` (the sample
loop) binds its fields once and runs, per sample t (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE
Algorithms", "X-CLOE – the algorithm"; RLS is the open-loop type estimator of "Identification
in closed loop – direct approach"):

1. a non-finite ``r(t)`` is replaced by the previous excitation (counted);
2. the previous sample's regressor is completed, now that the input the plant applied over the
   period that just ended, ``u_a(t-1)``, is known (it comes with ``y(t)``): the predicted plant
   input ``û_a(t-1) = û(t-1) + δ(t-1)``, ``δ = u_a - u`` the deviation of the applied input
   from the controller's answer (a late answer held the previous input; 0 when unknown) — a
   known signal at the actuator, entering like an actuator excitation (``T = S`` path);
   :func:`regressor` — ``φ(t-1)``, for X-CLOE :func:`xcloe_error` (``ε_CLf(t-1)``); the
   observation vector ``Φ(t-1) = φ(t-1)``, or ``(S/P̂) φ(t-1)`` for F-CLOE / AF-CLOE once a
   Schur-stable ``P̂`` is adopted (:func:`observation`);
3. :func:`adapt_parameters` — the PAA on the new ``y(t)`` with ``φ(t-1)``, ``Φ(t-1)``; then
   :func:`bound_trace`, the λ1 schedule and the a posteriori prediction ``ŷ(t) = θ̂ᵀ(t) φ(t-1)``;
4. :func:`closed_loop_predictor` — ``S û(t) = -R ŷ(t) + T r(t)`` (the control law on the
   prediction, with the law's own past outputs, as the controller computes it).

Step 2 at sample t does what the end of sample t-1 did before the applied input was data: with
``δ = 0`` the numbers are the same to the bit.

The recursive prediction-error forms for the direct (open-loop type) approach use the measured
y and u like RLS and ignore the controller (001_d05c7d16d2c69aac.txt, "Identification in closed
loop – direct approach": "for theoretical reasons one prefers OL alg. for ARMAX (pred. error)";
Ljung & Söderström 1983, "Theory and Practice of Recursive Identification"; Landau, Lozano &
M'Saad 1997, "Adaptive Control"), on the same PAA (step 3, ``Φ = φ`` unless stated):

* RELS (extended least squares) for ARMAX ``A y = q⁻ᵈ B u + C e``:
  ``φ(t) = [-y(t) … -y(t-nA+1), u(t-d) … u(t-d-nB+1), ε(t) … ε(t-nC+1)]``, with the a
  posteriori residual ``ε(t) = y(t) - θ̂ᵀ(t) φ(t-1)`` (:func:`residual_regressor`), ``θ̂ = [a…,
  b…, c…]``; convergence condition ``1/C - λ2/2`` strictly positive real (001, "X-CLOE
  Properties": "like in open loop for ELS");
* RML (recursive maximum likelihood, the RPEM of ARMAX): RELS's ``φ`` and ``ε``, with the
  observation vector ``Φ(t) = φ(t) / Ĉ(t, q⁻¹)`` while Ĉ is Schur-stable
  (:func:`rml_observation`) — no positive-real condition;
* ROE (recursive output error, open-loop predictor driven by the measured u):
  ``φ(t) = [-ŷ(t) … -ŷ(t-nA+1), u(t-d) … u(t-d-nB+1)]`` with ``ŷ(t) = θ̂ᵀ(t) φ(t-1)`` the a
  posteriori output-error prediction; unbiased in open loop, biased by the noise in closed loop
  (u is correlated with it), exact on noise-free data.

The stages take the arrays they work on as arguments, not the state: numba passes a NamedTuple
by value, field by field, so a stage taking the ~50-field state would copy it on every call.

F is kept as ``U D Uᵀ`` (U unit upper triangular, D > 0) and updated by Bierman's UD measurement
update (:func:`ud_update`), so it stays symmetric positive definite by construction: the
textbook update went negative after ≈73k steps with λ1 = 0.99 on exciting data.

Divergence: after every parameter update, a θ̂ with a non-finite entry or an entry larger in
magnitude than ``divergence_limit`` sets ``diverged``; that sample is completed, and from then
on :func:`run_block` and :func:`run_one` consume nothing until a new state is made (reset).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

ALG_RLS = 0
ALG_CLOE = 1
ALG_FCLOE = 2
ALG_AFCLOE = 3
ALG_XCLOE = 4
ALG_RELS = 5
ALG_RML = 6
ALG_ROE = 7

#: reflection coefficients with ``|k| >= 1 - SCHUR_MARGIN`` count as unstable: a root on the unit
#: circle (an integrator) must not pass because rounding put it at ``|z| = 1 - 1e-17``
SCHUR_MARGIN = 1e-12

# outcome of adapt_parameters
SKIPPED = 0  # y(t) or φ(t-1) not finite: no update
UPDATED = 1
DIVERGED = 2  # updated, and θ̂(t) has an entry not finite or above divergence_limit

Floats = NDArray[np.float64]
Ints = NDArray[np.int64]


class KernelState(NamedTuple):
    """Settings and state of one estimator's sample loop (one structure, named fields).

    Scalars that the loop changes are one-element arrays (``st.updates[0] += 1``), so the
    caller reads what the compiled kernel wrote; settings are plain numbers (a change, such as
    ``lam0``, is a new state: ``state._replace(lam0=…)``).
    """

    # settings (fixed while running)
    alg: int  # ALG_*
    na: int  # order of Â
    nb: int  # order of B̂
    d: int  # pure delay
    nh: int  # X-CLOE: order of Ĥ* (0 otherwise)
    nc: int  # RELS / RML: order of Ĉ (0 otherwise)
    filter_after: int  # F-CLOE / AF-CLOE: updates before P̂ may be adopted
    filter_given: int  # 1: F-CLOE filters by the given P̂ in Pf from the first sample
    lam0: float  # variable forgetting λ1(t) = λ0 λ1(t-1) + 1 - λ0
    lam2: float  # λ2 of F⁻¹(t+1) = λ1 F⁻¹(t) + λ2 Φ Φᵀ
    trace_max: float  # ceiling on trace F (against covariance wind-up)
    trace_target: float  # constant trace: floor on trace F (0: off)
    divergence_limit: float  # finite; |θ̂_i| above it (or not finite) stops the estimator
    R: Floats  # controller S û = -R ŷ + T r as the predictor sees it
    S: Floats
    T: Floats
    # parameter estimate and adaptation gain F = U D Uᵀ
    theta: Floats  # θ̂ = [a1 … a_na, b1 … b_nb, h1 … h_nh]
    U: Floats  # (n, n) unit upper triangular
    D: Floats  # (n,)
    # scalars the loop updates
    lam1: Floats  # λ1(t)
    last_r: Floats  # excitation of the previous sample (held in place of a non-finite one)
    eps0: Floats  # a priori error ε⁰ of the latest sample (NaN if it made no update)
    sum_eps2: Floats  # Σ ε⁰² over the updates (error-variance estimate)
    t: Ints  # samples consumed
    updates: Ints  # parameter updates performed
    skipped_y: Ints  # updates skipped: y (or, for RLS, the regressor) not finite
    held_r: Ints  # non-finite excitation samples replaced by the previous value
    filter_adopted: Ints  # 1 once a stable filter P̂ (RML: Ĉ) is in use (F-CLOE / AF-CLOE / RML)
    filter_rejected: Ints  # AF-CLOE / RML: samples where P̂(t) (Ĉ(t)) was unstable, old one kept
    trace_clipped: Ints  # updates where the trace ceiling was applied
    diverged: Ints  # 1 once θ̂ diverged (nothing is consumed any more)
    # histories, index i = i samples ago
    yhat_h: Floats  # ŷ
    uhat_h: Floats  # û
    r_h: Floats  # r
    ua_h: Floats  # û_a = û + δ: the plant input the predictor applies (the regressor's input)
    ym_h: Floats  # measured y (RLS)
    um_h: Floats  # measured u (RLS)
    epsf_h: Floats  # X-CLOE ε_CLf
    eps_h: Floats  # RELS / RML: a posteriori residual ε
    prev: Floats  # y(t-1), u(t-1), ε_CL(t-1) of the sample whose φ is completed at t
    # regressor and observation vector, with their histories for the filter S/P̂
    phi: Floats
    Phi: Floats
    phi_h: Floats  # (ns + 1, n) for F-CLOE / AF-CLOE, else (0, n)
    Phi_h: Floats  # (deg P̂, n) for F-CLOE / AF-CLOE, (nc, n) for RML, else (0, n)
    Pf: Floats  # P̂ in use (RML: Ĉ)
    # scratch
    Ptmp: Floats  # candidate P̂(t)
    work: Floats  # Schur-Cohn recursion
    f: Floats  # UD update
    v: Floats
    b: Floats
    io: Floats  # run_one: y, r, u, u_a in; ŷ, ε⁰ out
    theta_row: Floats  # run_one: (1, n), the theta_out it does not record into


def new_state(
    alg: int,
    na: int,
    nb: int,
    d: int,
    nh: int,
    R: Floats,
    S: Floats,
    T: Floats,
    *,
    fin: float,
    lam1: float,
    lam0: float,
    lam2: float,
    trace_max: float,
    trace_target: float,
    filter_after: int,
    divergence_limit: float,
    nc: int = 0,
) -> KernelState:
    """State at ``t = 0``: ``θ̂ = 0``, ``F0 = fin·I`` (U = I, D = fin), zero histories.

    ``nc`` (RELS / RML only) is the order of Ĉ: ``θ̂ = [a…, b…, c1 … c_nc]``."""
    nc = nc if alg in (ALG_RELS, ALG_RML) else 0
    n = na + nb + (nh if alg == ALG_XCLOE else 0) + nc
    ns = S.shape[0] - 1
    nr = R.shape[0] - 1
    nt = T.shape[0] - 1
    npf = nc if alg == ALG_RML else max(na + ns, d + nb + nr)
    filtered = alg in (ALG_FCLOE, ALG_AFCLOE)

    def one(x: float) -> Floats:
        return np.full(1, x, dtype=np.float64)

    def count() -> Ints:
        return np.zeros(1, dtype=np.int64)

    return KernelState(
        alg=int(alg), na=int(na), nb=int(nb), d=int(d), nh=int(nh), nc=int(nc),
        filter_after=int(filter_after), filter_given=0,
        lam0=float(lam0), lam2=float(lam2), trace_max=float(trace_max),
        trace_target=float(trace_target), divergence_limit=float(divergence_limit),
        R=np.ascontiguousarray(R, dtype=np.float64),
        S=np.ascontiguousarray(S, dtype=np.float64),
        T=np.ascontiguousarray(T, dtype=np.float64),
        theta=np.zeros(n), U=np.eye(n), D=np.full(n, float(fin)),
        lam1=one(lam1), last_r=one(0.0), eps0=one(math.nan), sum_eps2=one(0.0),
        t=count(), updates=count(), skipped_y=count(), held_r=count(), filter_adopted=count(),
        filter_rejected=count(), trace_clipped=count(), diverged=count(),
        yhat_h=np.zeros(max(na, nr + 1)), uhat_h=np.zeros(max(d + nb, ns, 1)),
        r_h=np.zeros(nt + 1), ua_h=np.zeros(max(d + nb, 1)), ym_h=np.zeros(max(na, 1)),
        um_h=np.zeros(max(d + nb, 1)),
        epsf_h=np.zeros(max(nh, ns, 1)), eps_h=np.zeros(max(nc, 1)), prev=np.zeros(3),
        phi=np.zeros(n), Phi=np.zeros(n),
        phi_h=np.zeros((ns + 1 if filtered else 0, n)),
        Phi_h=np.zeros((npf if filtered or alg == ALG_RML else 0, n)),
        Pf=np.zeros(npf + 1), Ptmp=np.zeros(npf + 1), work=np.zeros(npf + 1),
        f=np.zeros(n), v=np.zeros(n), b=np.zeros(n), io=np.zeros(6), theta_row=np.zeros((1, n)),
    )  # fmt: skip


# ----------------------------------------------------------------------------------------------
# small helpers
# ----------------------------------------------------------------------------------------------


def shift_in(buf: Floats, value: float) -> None:
    """``buf[i] <- buf[i-1]``, ``buf[0] <- value`` (index i holds the value of i samples ago)."""
    for i in range(buf.shape[0] - 1, 0, -1):
        buf[i] = buf[i - 1]
    if buf.shape[0] > 0:
        buf[0] = value


def shift_rows(buf: Floats, row: Floats) -> None:
    """Row-wise :func:`shift_in` for a history of vectors."""
    for i in range(buf.shape[0] - 1, 0, -1):
        for j in range(buf.shape[1]):
            buf[i, j] = buf[i - 1, j]
    if buf.shape[0] > 0:
        for j in range(buf.shape[1]):
            buf[0, j] = row[j]


def schur_stable(p: Floats, work: Floats) -> bool:
    """Schur–Cohn step-down test: every root of ``p(z⁻¹)`` strictly inside the unit circle.

    For ``p`` normalised monic of degree n (exact trailing zeros dropped), the reflection
    coefficient is ``k = p[n]``; stable only if ``|k| < 1 - SCHUR_MARGIN``; then
    ``p <- (p - k·reverse(p)) / (1 - k²)`` truncated to degree n-1, and repeat. O(n²), no root
    finding. ``work`` is scratch of ``len(p)``. This is the one implementation:
    ``poly.is_schur_stable`` calls it.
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
        if not abs(k) < 1.0 - SCHUR_MARGIN:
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


def char_poly_from_theta(
    theta: Floats, na: int, nb: int, d: int, R: Floats, S: Floats, out: Floats
) -> None:
    """``out <- P̂ = Â S + q⁻ᵈ B̂ R`` with ``Â = [1, a1..a_na]``, ``B̂ = [0]*(d+1) + [b1..b_nb]``
    (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE Algorithms", AF-CLOE's ``P̂(q⁻¹, t)``).

    The in-place, allocation-free form of ``poly.char_poly`` for the sample loop; it sums in
    its own order (terms of Â S, then of B̂ R, into one accumulator), so the two agree to
    rounding, not to the bit (both are pinned against ``numpy.convolve`` in test_poly).
    """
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


def ud_update(
    U: Floats,
    D: Floats,
    h: Floats,
    r: float,
    f: Floats,
    v: Floats,
    b: Floats,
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


def ud_trace(U: Floats, D: Floats) -> float:
    """``trace(U D Uᵀ) = Σ_j D_j (1 + Σ_{i<j} U_ij²)``."""
    n = D.shape[0]
    tr = 0.0
    for j in range(n):
        s = 1.0
        for i in range(j):
            s += U[i, j] * U[i, j]
        tr += D[j] * s
    return tr


def bound_trace(U: Floats, D: Floats, trace_target: float, trace_max: float) -> bool:
    """Rescale F = U D Uᵀ so that ``trace_target <= trace F <= trace_max``; True if clipped.

    Constant trace (Landau, Lozano & M'Saad, "Adaptive Control", 1997, §3.2.3) when
    ``trace_target > 0``; the ceiling keeps forgetting without excitation from winding F up.
    """
    n = D.shape[0]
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
        return True
    return False


# ----------------------------------------------------------------------------------------------
# the stages of one sample
# ----------------------------------------------------------------------------------------------


def adapt_parameters(
    y: float,
    theta: Floats,
    phi: Floats,
    Phi: Floats,
    U: Floats,
    D: Floats,
    lam1: float,
    lam2: float,
    limit: float,
    f: Floats,
    v: Floats,
    b: Floats,
) -> tuple[float, int]:
    """One step of the PAA on ``y(t)``; returns ``(ε⁰(t), UPDATED or DIVERGED)``, or
    ``(NaN, SKIPPED)``.

    Landau, 001_d05c7d16d2c69aac.txt, "The Parameter Adaptation Algorithm" (CLOE; X-CLOE
    likewise), with ``φ = φ(t-1)``, ``Φ = Φ(t-1)``:

    * ``ε⁰(t) = y(t) - θ̂ᵀ(t-1) φ`` (a priori closed-loop prediction error);
    * ``F(t) = [F - FΦΦᵀF / (λ1/λ2 + ΦᵀFΦ)] / λ1``: :func:`ud_update` with variance λ1/λ2,
      then ``D /= λ1``;
    * ``θ̂(t) = θ̂(t-1) + F(t) Φ ε⁰(t)``, with ``F(t) Φ = b / (α λ2)`` from the UD update.

    Skipped when ``y(t)`` or an entry of ``φ`` (RLS: a past measured y or u) is not finite.
    DIVERGED: an entry of the new θ̂ is not finite or above ``limit`` in magnitude (``limit``
    is finite, so ``not |x| <= limit`` also holds for NaN and ±inf).
    """
    n = theta.shape[0]
    yhat0 = 0.0
    phi_ok = True
    for i in range(n):
        yhat0 += theta[i] * phi[i]
        if not math.isfinite(phi[i]):
            phi_ok = False
    if not (math.isfinite(y) and phi_ok):
        return math.nan, SKIPPED
    eps0 = y - yhat0
    alpha = ud_update(U, D, Phi, lam1 / lam2, f, v, b)
    gain = eps0 / (alpha * lam2)
    outcome = UPDATED
    for i in range(n):
        x = theta[i] + b[i] * gain
        theta[i] = x
        if not abs(x) <= limit:
            outcome = DIVERGED
    for i in range(n):
        D[i] = D[i] / lam1
    return eps0, outcome


def closed_loop_predictor(
    yhat: float,
    r: float,
    R: Floats,
    S: Floats,
    T: Floats,
    yhat_h: Floats,
    r_h: Floats,
    uhat_h: Floats,
) -> None:
    """``S û(t) = -R ŷ(t) + T r(t)``: the controller driven by the prediction instead of y.

    Landau, 001_d05c7d16d2c69aac.txt, "Closed Loop Output Error Identification Algorithms
    (CLOE)": ``û = -(R/S) ŷ + (T/S) r`` (``T = R`` for an excitation added to the reference,
    ``T = S`` for one added to the controller output). Shifts ŷ(t), r(t) and û(t) into their
    histories.
    """
    shift_in(yhat_h, yhat)
    shift_in(r_h, r)
    acc = 0.0
    for i in range(T.shape[0]):
        acc += T[i] * r_h[i]
    for i in range(R.shape[0]):
        acc -= R[i] * yhat_h[i]
    for i in range(1, S.shape[0]):
        acc -= S[i] * uhat_h[i - 1]
    shift_in(uhat_h, acc / S[0])


def regressor(
    alg: int,
    na: int,
    nb: int,
    d: int,
    y: float,
    u: float,
    yhat_h: Floats,
    ua_h: Floats,
    ym_h: Floats,
    um_h: Floats,
    phi: Floats,
) -> None:
    """The plant part of the regressor ``φ(t)`` (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE
    Algorithms").

    CLOE family: ``φ(t) = [-ŷ(t) … -ŷ(t-nA+1), û_a(t-d) … û_a(t-d-nB+1)]`` with
    ``û_a = û + δ`` the predicted plant input plus the known deviation of the applied input
    from the control law (0 in a loop that applied every answer); RLS (open-loop type on
    closed-loop data, "Identification in closed loop – direct approach"): the measured y and the
    applied u instead (their histories are kept for every algorithm); RELS / RML likewise (their
    residual part is :func:`residual_regressor`); ROE (open-loop output error): the a posteriori
    predictions ``-ŷ(t) …`` of the output-error model driven by the measured u,
    ``[-ŷ(t) … -ŷ(t-nA+1), u(t-d) … u(t-d-nB+1)]``.
    """
    shift_in(ym_h, y)
    shift_in(um_h, u)
    if alg in (ALG_RLS, ALG_RELS, ALG_RML):
        for i in range(na):
            phi[i] = -ym_h[i]
        for i in range(nb):
            phi[na + i] = um_h[d + i]
    elif alg == ALG_ROE:
        for i in range(na):
            phi[i] = -yhat_h[i]
        for i in range(nb):
            phi[na + i] = um_h[d + i]
    else:
        for i in range(na):
            phi[i] = -yhat_h[i]
        for i in range(nb):
            phi[na + i] = ua_h[d + i]


def xcloe_error(eps: float, S: Floats, epsf_h: Floats, phi: Floats, first: int, nh: int) -> None:
    """X-CLOE's part of ``φ(t)``: ``ε_CLf(t) … ε_CLf(t-nH+1)`` into ``phi[first:first+nh]``,
    with ``S ε_CLf = ε_CL`` and ``ε_CL(t) = y(t) - ŷ(t)`` (``eps``; 0 where y is missing).

    Landau, 001_d05c7d16d2c69aac.txt, "X-CLOE – the algorithm".
    """
    acc = eps
    for i in range(1, S.shape[0]):
        acc -= S[i] * epsf_h[i - 1]
    shift_in(epsf_h, acc / S[0])
    for i in range(nh):
        phi[first + i] = epsf_h[i]


def residual_regressor(eps: float, eps_h: Floats, phi: Floats, first: int, nc: int) -> None:
    """RELS / RML's part of ``φ(t)``: the a posteriori residuals ``ε(t) … ε(t-nC+1)`` into
    ``phi[first:first+nc]``, with ``ε(t) = y(t) - θ̂ᵀ(t) φ(t-1)`` (``eps``; 0 where it is not
    finite: y missing, or a regressor entry missing, so that one bad sample leaves the residual
    history after nC samples)."""
    shift_in(eps_h, eps)
    for i in range(nc):
        phi[first + i] = eps_h[i]


def rml_observation(
    theta: Floats,
    first: int,
    nc: int,
    updates: int,
    filter_after: int,
    Pf: Floats,
    Ptmp: Floats,
    work: Floats,
    filter_adopted: Ints,
    filter_rejected: Ints,
    phi: Floats,
    Phi_h: Floats,
    Phi: Floats,
) -> None:
    """RML's observation vector ``ψ(t) = φ(t) / Ĉ(q⁻¹)``: ``ψ(t) = φ(t) - ĉ1 ψ(t-1) - … -
    ĉ_nC ψ(t-nC)`` entry by entry (Ljung & Söderström 1983, "Theory and Practice of Recursive
    Identification", RML / RPEM for ARMAX; Landau, Lozano & M'Saad 1997, "Adaptive Control",
    recursive maximum likelihood).

    ``Ĉ`` is the current estimate's ``[1, θ̂[first:first+nc]]`` when it is Schur-stable (1/Ĉ
    must not explode), after ``filter_after`` updates (before: ``ψ = φ``, RELS); an unstable
    ``Ĉ(t)`` keeps the last stable one (counted in ``filter_rejected``). A non-finite entry of
    ``φ`` (a missing y or u, which skips the update) enters the filter's history as 0, so the
    filter recovers nC samples later."""
    n = phi.shape[0]
    if updates >= filter_after:
        Ptmp[0] = 1.0
        for i in range(nc):
            Ptmp[1 + i] = theta[first + i]
        if schur_stable(Ptmp, work):
            for i in range(nc + 1):
                Pf[i] = Ptmp[i]
            filter_adopted[0] = 1
        elif filter_adopted[0] == 1:
            filter_rejected[0] += 1
    if filter_adopted[0] == 1:
        for j in range(n):
            acc = phi[j]
            for i in range(nc):
                acc -= Pf[1 + i] * Phi_h[i, j]
            Phi[j] = acc
    else:
        for j in range(n):
            Phi[j] = phi[j]
    for i in range(Phi_h.shape[0] - 1, 0, -1):
        for j in range(n):
            Phi_h[i, j] = Phi_h[i - 1, j]
    if Phi_h.shape[0] > 0:
        for j in range(n):
            Phi_h[0, j] = Phi[j] if math.isfinite(Phi[j]) else 0.0


def filtered_observation(
    S: Floats, Pf: Floats, phi: Floats, phi_h: Floats, Phi_h: Floats, Phi: Floats
) -> None:
    """F-CLOE / AF-CLOE: ``Φ(t) = (S/P̂) φ(t)``, i.e. ``P̂ Φ(t) = S φ(t)`` entry by entry over
    the histories (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE Algorithms"). ``phi_h`` must
    already hold φ(t) in row 0; shifts Φ(t) into ``Phi_h``."""
    for j in range(phi.shape[0]):
        acc = 0.0
        for i in range(S.shape[0]):
            acc += S[i] * phi_h[i, j]
        for i in range(1, Pf.shape[0]):
            acc -= Pf[i] * Phi_h[i - 1, j]
        Phi[j] = acc / Pf[0]
    shift_rows(Phi_h, Phi)


def observation(
    alg: int,
    na: int,
    nb: int,
    d: int,
    filter_after: int,
    filter_given: int,
    R: Floats,
    S: Floats,
    theta: Floats,
    updates: int,
    Pf: Floats,
    Ptmp: Floats,
    work: Floats,
    filter_adopted: Ints,
    filter_rejected: Ints,
    phi: Floats,
    phi_h: Floats,
    Phi_h: Floats,
    Phi: Floats,
) -> None:
    """F-CLOE / AF-CLOE's observation vector: ``Φ = φ``, or ``(S/P̂) φ`` once a Schur-stable
    ``P̂`` is adopted (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE Algorithms").

    AF-CLOE: after ``filter_after`` updates, ``P̂(t) = Â(t) S + q⁻ᵈ B̂(t) R`` of the current
    estimate, adopted only if Schur-stable (an unstable P̂ makes S/P̂ explode), else the old
    filter is kept (counted). F-CLOE: the given model's P̂ (``filter_given``), else the first
    stable estimate after ``filter_after`` updates, then frozen."""
    n = phi.shape[0]
    if alg == ALG_AFCLOE and updates >= filter_after:
        char_poly_from_theta(theta, na, nb, d, R, S, Ptmp)
        if schur_stable(Ptmp, work):
            for i in range(Pf.shape[0]):
                Pf[i] = Ptmp[i]
            filter_adopted[0] = 1
        elif filter_adopted[0] == 1:
            filter_rejected[0] += 1
    elif filter_adopted[0] == 0:
        if filter_given == 1:
            filter_adopted[0] = 1
        elif updates >= filter_after:
            char_poly_from_theta(theta, na, nb, d, R, S, Ptmp)
            if schur_stable(Ptmp, work):
                for i in range(Pf.shape[0]):
                    Pf[i] = Ptmp[i]
                filter_adopted[0] = 1
    shift_rows(phi_h, phi)
    if filter_adopted[0] == 1:
        filtered_observation(S, Pf, phi, phi_h, Phi_h, Phi)
    else:
        for j in range(n):
            Phi[j] = phi[j]
        shift_rows(Phi_h, Phi)


def consume(
    st: KernelState,
    y_in: Floats,
    r_in: Floats,
    u_in: Floats,
    ua_in: Floats,
    theta_out: Floats,
    yhat_out: Floats,
    eps0_out: Floats,
    record_theta: bool,
) -> int:
    """Consume ``y_in[k], r_in[k], u_in[k], ua_in[k]`` in order; returns the number of samples
    consumed. ``u_in`` is the controller's answer ``u(t)`` (the plant input by the control law),
    ``ua_in`` the input the plant actually applied over the period that ended at ``t``,
    ``u_a(t-1)`` (NaN: unknown, taken as ``u(t-1)``).

    Per consumed sample k: ``yhat_out[k] = ŷ(t)`` (a posteriori prediction ``θ̂ᵀ(t) φ(t-1)``,
    0 at t = 0), ``eps0_out[k] = ε⁰(t)`` (a priori error, NaN where no update happened) and,
    when ``record_theta``, ``theta_out[k] = θ̂(t)``. Stops after the sample on which θ̂
    diverged (that one is consumed); on a diverged state it consumes nothing. Outputs past the
    returned count are left as they were. The stages of one sample are listed in the module
    docstring; the fields of ``st`` are bound to locals once, before the loop.
    """
    # settings
    alg = st.alg
    na = st.na
    nb = st.nb
    d = st.d
    nh = st.nh
    filter_after = st.filter_after
    filter_given = st.filter_given
    lam0 = st.lam0
    lam2 = st.lam2
    trace_max = st.trace_max
    trace_target = st.trace_target
    divergence_limit = st.divergence_limit
    R = st.R
    S = st.S
    T = st.T
    # state
    theta = st.theta
    U = st.U
    D = st.D
    lam1 = st.lam1
    last_r = st.last_r
    last_eps0 = st.eps0
    sum_eps2 = st.sum_eps2
    t = st.t
    updates = st.updates
    skipped_y = st.skipped_y
    held_r = st.held_r
    filter_adopted = st.filter_adopted
    filter_rejected = st.filter_rejected
    trace_clipped = st.trace_clipped
    diverged = st.diverged
    yhat_h = st.yhat_h
    uhat_h = st.uhat_h
    r_h = st.r_h
    ua_h = st.ua_h
    ym_h = st.ym_h
    um_h = st.um_h
    epsf_h = st.epsf_h
    eps_h = st.eps_h
    nc = st.nc
    prev = st.prev
    phi = st.phi
    Phi = st.Phi
    phi_h = st.phi_h
    Phi_h = st.Phi_h
    Pf = st.Pf
    Ptmp = st.Ptmp
    work = st.work
    f = st.f
    v = st.v
    b = st.b
    n = theta.shape[0]
    filtered = alg in (ALG_FCLOE, ALG_AFCLOE)

    if diverged[0] != 0:
        return 0
    for k in range(y_in.shape[0]):
        y = y_in[k]
        r = r_in[k]
        if not math.isfinite(r):  # a missing excitation holds its previous value (counted)
            r = last_r[0]
            held_r[0] += 1
        last_r[0] = r
        y_ok = math.isfinite(y)

        if t[0] > 0:
            # 0. complete φ(t-1), Φ(t-1): the input the plant applied over the period that
            # ended now, u_a(t-1), is known only with sample t; δ(t-1) = u_a(t-1) - u(t-1) is a
            # known signal at the actuator (0 where either is unknown)
            u_prev = prev[1]
            ua = ua_in[k]
            du = 0.0
            if math.isfinite(ua) and math.isfinite(u_prev):
                du = ua - u_prev
            shift_in(ua_h, uhat_h[0] + du)
            um = ua if math.isfinite(ua) else u_prev
            regressor(alg, na, nb, d, prev[0], um, yhat_h, ua_h, ym_h, um_h, phi)
            if alg == ALG_XCLOE:
                xcloe_error(prev[2], S, epsf_h, phi, na + nb, nh)
            elif alg in (ALG_RELS, ALG_RML):
                residual_regressor(prev[2], eps_h, phi, na + nb, nc)
            if filtered:
                observation(alg, na, nb, d, filter_after, filter_given, R, S, theta, updates[0],
                            Pf, Ptmp, work, filter_adopted, filter_rejected, phi, phi_h, Phi_h,
                            Phi)  # fmt: skip
            elif alg == ALG_RML:
                rml_observation(theta, na + nb, nc, updates[0], filter_after, Pf, Ptmp, work,
                                filter_adopted, filter_rejected, phi, Phi_h, Phi)  # fmt: skip
            else:
                for j in range(n):
                    Phi[j] = phi[j]

        # 1. parameter adaptation on y(t), a posteriori prediction ŷ(t) = θ̂ᵀ(t) φ(t-1)
        eps0 = math.nan
        outcome = SKIPPED
        yhat = 0.0
        if t[0] > 0:
            eps0, outcome = adapt_parameters(
                y, theta, phi, Phi, U, D, lam1[0], lam2, divergence_limit, f, v, b
            )
            if outcome == SKIPPED:
                skipped_y[0] += 1
            else:
                if bound_trace(U, D, trace_target, trace_max):
                    trace_clipped[0] += 1
                lam1[0] = lam0 * lam1[0] + 1.0 - lam0  # λ1(t) = λ0 λ1(t-1) + 1 - λ0
                sum_eps2[0] += eps0 * eps0
                updates[0] += 1
            for i in range(n):
                yhat += theta[i] * phi[i]
            if alg == ALG_ROE and not math.isfinite(yhat):
                yhat = yhat_h[0]  # ROE: a missing u holds the output-error prediction ŷ(t-1)

        # 2. closed-loop predictor û(t); y(t), u(t), ε_CL(t) kept for completing φ(t)
        closed_loop_predictor(yhat, r, R, S, T, yhat_h, r_h, uhat_h)
        prev[0] = y
        prev[1] = u_in[k]
        # ε_CL(t), X-CLOE's noise-model input; RELS / RML: the a posteriori residual ε(t)
        eps_post = y - yhat
        prev[2] = eps_post if y_ok and math.isfinite(eps_post) else 0.0

        t[0] += 1
        last_eps0[0] = eps0
        yhat_out[k] = yhat
        eps0_out[k] = eps0
        if record_theta:
            for i in range(n):
                theta_out[k, i] = theta[i]
        if outcome == DIVERGED:  # this sample is complete; stop here
            diverged[0] = 1
            return k + 1
    return y_in.shape[0]


# ----------------------------------------------------------------------------------------------
# entry points (accel compiles these two)
# ----------------------------------------------------------------------------------------------


class StateBox:
    """What the entry points take: ``box.state`` is the :class:`KernelState`.

    The interpreter gets this plain holder; the compiled kernel gets accel's numba structref
    with the same single field, so a call unboxes one pointer, not the ~50 fields of the state.
    """

    __slots__ = ("state",)

    def __init__(self, state: KernelState) -> None:
        self.state = state


def run_block(
    box: StateBox,
    y_in: Floats,
    r_in: Floats,
    u_in: Floats,
    ua_in: Floats,
    theta_out: Floats,
    yhat_out: Floats,
    eps0_out: Floats,
    record_theta: bool,
) -> int:
    """:func:`consume` on ``box.state`` (batch estimation)."""
    return consume(box.state, y_in, r_in, u_in, ua_in, theta_out, yhat_out, eps0_out, record_theta)


def run_one(box: StateBox, y: float, r: float, u: float, ua: float) -> float:
    """One sample through :func:`consume` (per-sample estimation): ``ŷ(t)``, or NaN (nothing
    consumed) once diverged. ``st.io`` is its scratch (y, r, u, u_a in; ŷ, ε⁰ out)."""
    st = box.state
    io = st.io
    io[0] = y
    io[1] = r
    io[2] = u
    io[3] = ua
    if consume(st, io[0:1], io[1:2], io[2:3], io[3:4], st.theta_row, io[4:5], io[5:6],
               False) == 0:  # fmt: skip
        st.eps0[0] = math.nan
        return math.nan
    return io[4]


#: everything the entry points call: accel registers each with numba's ``register_jitable``
#: (without reference counting: none of them allocates) before compiling run_block and run_one
JITABLE = (
    shift_in,
    shift_rows,
    schur_stable,
    char_poly_from_theta,
    ud_update,
    ud_trace,
    bound_trace,
    adapt_parameters,
    closed_loop_predictor,
    regressor,
    xcloe_error,
    residual_regressor,
    rml_observation,
    filtered_observation,
    observation,
    consume,
)
