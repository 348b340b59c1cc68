"""The direct approach on closed-loop data: a prediction-error model fitted to the plant's own
``u → y``, with the same result JSON and validation object as the CLOE family.

Rivera, 000_fd42851cc57276d6.txt, "Direct approach": "Prediction-error methods applied in a
direct fashion with a suitable noise model structure give consistent estimates with optimal
accuracy" — the controller is not needed for the fit (:mod:`clid_ros.core.pem`). It is needed
for the validation, which is the closed-loop one of every other method
(:func:`clid_ros.core.validation.validate` of the plant model ``A, B`` under the controller, on
the last ``history`` samples), so that a direct model and a CLOE model are judged alike.

The closed-loop approaches that use the external excitation ``r`` (the signal entering through
``T``, :meth:`LoopData.excitation`) — :func:`identify_indirect`, :func:`identify_two_stage`
(``two-stage`` and ``iv``) — return the same JSON through the same builder (:func:`loop_result`).

No ROS import.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .errors import DataError, ParameterError

if TYPE_CHECKING:  # imported where a fit runs: the CLI's parser needs DIRECT_METHODS only
    from . import pem
    from .closedloop import LoopData
    from .poly import RST
    from .validation import Thresholds

#: the direct methods ``clid identify --algorithm`` accepts (batch: not for the live estimator)
DIRECT_METHODS = ("arx", "armax", "oe", "bj")
#: the closed-loop approaches on the external excitation (batch, seeds 000 and 001)
CLOSED_LOOP_METHODS = ("indirect", "two-stage", "iv")
#: every batch method of ``clid identify --algorithm``
IDENTIFY_METHODS = DIRECT_METHODS + CLOSED_LOOP_METHODS
#: the methods whose fit needs no controller (``clid identify`` runs them without R, S, T: no
#: closed-loop validation then); ``indirect`` recovers the plant with it
CONTROLLER_FREE_METHODS = (*DIRECT_METHODS, "two-stage", "iv")
#: ``two-stage``: coefficients of the long FIR ``r → u`` of the first stage
FIR_LENGTH = 64
#: ``indirect``: iteration limit of the closed-loop OE (4 × pem's: the over-parametrised closed
#: loop converges slowly along the direction its data hardly determine, e.g. SIMUBF seed 22
#: needs 122 iterations)
CLOSED_LOOP_MAX_ITERATIONS = 400


def _clean(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def fit_direct(method: str, y: Any, u: Any, *, na: int, nb: int, d: int, nc: int | None = None,
               nd: int | None = None, prefilter: tuple[Sequence[float], Sequence[float]] | None
               = None) -> pem.PemModel:  # fmt: skip
    """The ``method`` fit of ``u → y`` with ``na`` the order of the plant's denominator (``A``
    of ARX/ARMAX, ``F`` of OE/BJ), ``nc``/``nd`` the noise model's orders (default ``na``)."""
    from . import pem

    if method not in DIRECT_METHODS:
        raise ParameterError(f"direct method must be one of {', '.join(DIRECT_METHODS)}, got "
                             f"{method!r}")  # fmt: skip
    c = na if nc is None or nc < 0 else nc
    dd = na if nd is None or nd < 0 else nd
    if method == "arx":
        return pem.arx(y, u, na, nb, d, prefilter=prefilter)
    if method == "armax":
        return pem.armax(y, u, na, nb, c, d, prefilter=prefilter)
    if method == "oe":
        return pem.oe(y, u, nb, na, d, prefilter=prefilter)
    return pem.bj(y, u, nb, c, dd, na, d, prefilter=prefilter)


def _loop_signals(data: LoopData, method: str) -> tuple[Any, Any]:
    import numpy as np

    y = np.asarray(data.y, dtype=float)
    u = np.asarray(data.u, dtype=float)
    bad = np.flatnonzero(~(np.isfinite(y) & np.isfinite(u)))
    if bad.size:
        raise DataError(f"direct {method}: non-finite y or u at sample {int(bad[0])} (the batch "
                        "fit needs every sample; the recursive methods skip them)")  # fmt: skip
    return y, u


def identify_direct(data: LoopData, method: str, *, na: int, nb: int, d: int,
                    controller: RST | None, injection: str, history: int,
                    nc: int | None = None, nd: int | None = None,
                    prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                    thresholds: Thresholds | None = None,
                    indirect_signals: str | None = None) -> dict[str, Any]:  # fmt: skip
    """The ``clid identify --json`` result of a direct fit: ``algorithm, na, nb, d, A, B, C, D,
    samples, theta, theta_std, theta_covariance, error_variance, injection, controller,
    validation, passed`` and the fit's ``cost``, ``iterations``, ``converged``. Without a
    controller there is no validation (``validation`` null: the fit needs none).

    ``method`` may also be one of :data:`CLOSED_LOOP_METHODS` (:func:`identify_closed_loop`;
    ``nc``/``nd`` are then unused: those methods estimate no noise model;
    ``indirect_signals`` is :func:`identify_indirect`'s ``signals``). The whole of it —
    fits, covariances, the indirect reduction, the validation — runs with one BLAS thread
    (:func:`clid_ros.core.blas.one_thread`)."""
    from .blas import one_thread

    with one_thread():
        return _identify_direct(data, method, na=na, nb=nb, d=d, controller=controller,
                                injection=injection, history=history, nc=nc, nd=nd,
                                prefilter=prefilter, thresholds=thresholds,
                                indirect_signals=indirect_signals)  # fmt: skip


def _identify_direct(data: LoopData, method: str, *, na: int, nb: int, d: int,
                     controller: RST | None, injection: str, history: int,
                     nc: int | None, nd: int | None,
                     prefilter: tuple[Sequence[float], Sequence[float]] | None,
                     thresholds: Thresholds | None,
                     indirect_signals: str | None = None) -> dict[str, Any]:  # fmt: skip
    if method in CLOSED_LOOP_METHODS:
        return identify_closed_loop(data, method, na=na, nb=nb, d=d, controller=controller,
                                    injection=injection, history=history,
                                    prefilter=prefilter, thresholds=thresholds,
                                    indirect_signals=indirect_signals)  # fmt: skip
    if indirect_signals is not None:
        raise ParameterError(f"indirect signals are for the indirect method, not {method}")
    y, u = _loop_signals(data, method)
    m = fit_direct(method, y, u, na=na, nb=nb, d=d, nc=nc, nd=nd, prefilter=prefilter)
    return loop_result(data, method, m, na=na, nb=nb, d=d, controller=controller,
                       injection=injection, history=history, prefilter=prefilter,
                       thresholds=thresholds)  # fmt: skip


def loop_result(data: LoopData, algorithm: str, m: pem.PemModel, *, na: int, nb: int, d: int,
                controller: RST | None, injection: str, history: int,
                prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                thresholds: Thresholds | None = None) -> dict[str, Any]:  # fmt: skip
    """The result JSON of every batch method (see :func:`identify_direct`) for the plant model
    ``m`` (``A``, ``B`` the plant; ``C``, ``D`` the noise model; ``theta``, ``covariance``,
    ``cost``, ``iterations``, ``converged``), with the closed-loop validation of ``A, B`` under
    ``controller`` on the last ``history`` samples."""
    import numpy as np

    from .validation import validate

    y = np.asarray(data.y, dtype=float)
    cov = np.asarray(m.covariance, dtype=float)
    out: dict[str, Any] = {
        "algorithm": algorithm, "na": na, "nb": nb, "d": d,
        "nc": m.nc, "nd": m.nd,
        "A": np.asarray(m.A).tolist(), "B": np.asarray(m.B).tolist(),
        "C": np.asarray(m.C).tolist(), "D": np.asarray(m.D).tolist(),
        "samples": int(y.size), "theta": np.asarray(m.theta).tolist(),
        "theta_std": [_clean(float(x)) for x in np.sqrt(np.maximum(np.diag(cov), 0.0))],
        "theta_covariance": [[_clean(float(x)) for x in row] for row in cov],
        "error_variance": _clean(float(m.cost)),
        "cost": _clean(float(m.cost)), "iterations": int(m.iterations),
        "converged": bool(m.converged), "injection": injection,
        "prefilter": None if prefilter is None else {"num": list(map(float, prefilter[0])),
                                                      "den": list(map(float, prefilter[1]))},
    }  # fmt: skip
    if controller is None:
        out["controller"] = None
        out["validation"] = None
        out["validation_note"] = ("no controller known: the closed-loop validation needs R, S, "
                                  "T (--R/--S/--T or --scenario)")  # fmt: skip
        out["passed"] = False
        return out
    out["controller"] = controller.as_dict()
    k = min(history, y.size)
    r = data.excitation(injection)
    val = validate(m.A, m.B, controller, y[-k:], r[-k:], na=na, nb=nb, d=d,
                   thresholds=thresholds)  # fmt: skip
    v = val.as_dict()
    for key in ("rn_max", "pole_distance", "fit_percent"):
        if isinstance(v.get(key), float):
            v[key] = _clean(v[key])
    out["validation"] = v
    out["passed"] = val.passed
    return out


# ---------------------------------------------------------------------------------------------
# the indirect approach


def closed_loop_orders(controller: RST, na: int, nb: int, d: int) -> tuple[int, int]:
    """Orders of the OE fit of ``r → y`` that hold the closed loop ``B T / P`` of a plant of
    orders ``na, nb, d``: ``(n_P, nb + deg T)`` with ``n_P = deg(A S + B R) = max(na + deg S,
    nb + d + deg R)`` (the numerator ``B T`` keeps the plant's ``d + 1`` leading zeros)."""
    from .poly import degree

    n_p = max(na + degree(controller.S), nb + d + degree(controller.R))
    return n_p, nb + degree(controller.T)


def _pdiv(num: Any, den: Any) -> tuple[Any, float]:
    """``num = q·den + rem`` as polynomials in q⁻¹ (coefficient arrays lowest power first):
    ``(q, ‖rem‖∞ / ‖num‖∞)``."""
    import numpy as np

    from .poly import trim

    n, dd = trim(num), trim(den)
    if n.size < dd.size:
        return np.zeros(1), 1.0 if np.any(n) else 0.0
    q, r = np.polydiv(n[::-1], dd[::-1])
    scale = max(float(np.max(np.abs(n))), 1e-300)
    return np.asarray(q[::-1], dtype=float), float(np.max(np.abs(r))) / scale


@dataclass(frozen=True)
class Recovery:
    """The plant of the closed loop ``N / F`` by exact division (:func:`recover_plant`):
    ``B = s0 N / T``, ``A = (s0 F − B R) / S``, and the relative remainders of the two divisions
    (zero, to rounding, when ``N / F`` is the closed loop of a plant under this controller)."""

    A: Any
    B: Any
    remainder_B: float
    remainder_A: float


def recover_plant(F: Any, N: Any, controller: RST) -> Recovery:
    """Invert ``G_cl = B T / P``, ``P = A S + B R`` (Rivera, 000_fd42851cc57276d6.txt, "Closed-Loop
    Identification: Indirect Approach": ``p = p_cl / (1 − c p_cl)``, in RST form) for the monic
    identified denominator ``F = P / s0`` and numerator ``N = B T / s0`` (``s0 = S[0]``: ``A`` is
    monic and ``B[0] = 0``, so ``P[0] = s0``) by polynomial division: ``B = s0 N / T`` (a
    division by the constant for a constant ``T``), then ``A = (s0 F − B R) / S``. The orders
    are those the closed loop gives; :func:`reduce_plant` fits given ones."""
    import numpy as np

    from .poly import padd, pmul

    s0 = float(controller.S[0])
    B, rem_b = _pdiv(s0 * np.asarray(N, dtype=float), controller.T)
    A, rem_a = _pdiv(padd(s0 * np.asarray(F, dtype=float), -pmul(B, controller.R)), controller.S)
    return Recovery(A=A, B=B, remainder_B=rem_b, remainder_A=rem_a)


def reduce_plant(F: Any, N: Any, controller: RST, na: int, nb: int, d: int,
                 weight: Any = None, *, F_u: Any = None,
                 N_u: Any = None) -> tuple[Any, Any]:  # fmt: skip
    """The reduction to the requested orders: ``x = [a1 … a_na, b1 … b_nb]`` (``A = 1 + Σ aᵢq⁻ⁱ``,
    ``B = q^-(d+1) Σ bⱼ q^-(j-1)``) by linear least squares on the coefficients of the two
    identities of the closed loop ``r → y``, ``A S + B R = s0 F`` and ``B T = s0 N``: ``M x ≈ h``,
    rows ``[coefficients 0 … l1−1 of A S + B R − S; coefficients 0 … l2−1 of B T]``, weighted by
    ``weight`` (a symmetric positive semi-definite matrix on those rows; None: unweighted).

    With the fit of ``r → u`` (``F_u``, ``N_u``: ``u = A T / P · r``, monic ``F_u = P / s0``,
    ``N_u = A T / s0`` from ``q⁰``) its two identities ``A S + B R = s0 F_u`` and ``A T = s0 N_u``
    are further rows, ``[…; coefficients 0 … l1−1 of A S + B R − S; coefficients 0 … l3−1 of
    A T − T]`` (``weight`` then on all of them); ``F = N = None`` for ``r → u`` alone.
    Exact (zero residual, any weight) when the fits are the closed loop of a plant of these
    orders, equal then to :func:`recover_plant`'s. Returns ``(x, K)`` with ``x = K h`` (for the
    covariance). ``ParameterError`` when the orders are not determined (rank-deficient)."""
    import numpy as np

    M, h = _reduction_system(F, N, controller, na, nb, d, F_u=F_u, N_u=N_u)
    Wm = np.eye(M.shape[0]) if weight is None else np.asarray(weight, dtype=float)
    G = M.T @ Wm @ M
    if np.linalg.matrix_rank(M) < M.shape[1] or np.linalg.matrix_rank(G) < G.shape[0]:
        which = " and ".join(
            ([] if F is None else ["A S + B R = P", "B T = N"])
            + ([] if F_u is None else ["A S + B R = P_u", "A T = N_u"])
        )
        raise ParameterError(f"indirect: the orders na={na}, nb={nb}, d={d} are not determined "
                             f"by {which} with this controller")  # fmt: skip
    K = np.linalg.solve(G, M.T @ Wm)
    return K @ h, K


def _pole_rows(F: Any, S: Any, R: Any, na: int, nb: int, d: int) -> tuple[Any, Any]:
    """``(M, h)`` of ``A S + B R − S = s0 F − S`` on coefficients ``0 … l1−1``, ``l1 = max(na +
    deg S, nb + d + deg R, deg F) + 1``."""
    import numpy as np

    s0 = float(S[0])
    l1 = max(na + S.size, nb + d + R.size, F.size)
    M = np.zeros((l1, na + nb))
    h = np.zeros(l1)
    for i in range(1, na + 1):
        M[i : i + S.size, i - 1] += S
    for j in range(1, nb + 1):
        k = d + j
        M[k : k + R.size, na + j - 1] += R
    h[: F.size] += s0 * F
    h[: S.size] -= S
    return M, h


def _reduction_system(F: Any, N: Any, controller: RST, na: int, nb: int, d: int, *,
                      F_u: Any = None, N_u: Any = None) -> tuple[Any, Any]:  # fmt: skip
    """``(M, h)`` of :func:`reduce_plant`: the rows of ``r → y`` (``l1`` of :func:`_pole_rows`,
    ``l2 = max(nb + d + deg T, deg N) + 1`` of ``B T = s0 N``), then those of ``r → u`` (``l1``
    of ``F_u``, ``l3 = max(na + deg T, deg N_u) + 1`` of ``A T − T = s0 N_u − T``)."""
    import numpy as np

    S, R, T = (np.asarray(p, dtype=float) for p in (controller.S, controller.R, controller.T))
    s0 = float(S[0])
    blocks: list[tuple[Any, Any]] = []
    if F is not None:
        M1, h1 = _pole_rows(np.asarray(F, dtype=float), S, R, na, nb, d)
        Ny = np.asarray(N, dtype=float)
        l2 = max(nb + d + T.size, Ny.size)
        M2 = np.zeros((l2, na + nb))
        h2 = np.zeros(l2)
        for j in range(1, nb + 1):
            k = d + j
            M2[k : k + T.size, na + j - 1] += T
        h2[: Ny.size] += s0 * Ny
        blocks += [(M1, h1), (M2, h2)]
    if F_u is not None:
        M3, h3 = _pole_rows(np.asarray(F_u, dtype=float), S, R, na, nb, d)
        Nu = np.asarray(N_u, dtype=float)
        l3 = max(na + T.size, Nu.size)
        M4 = np.zeros((l3, na + nb))
        h4 = np.zeros(l3)
        for i in range(1, na + 1):
            M4[i : i + T.size, i - 1] += T
        h4[: Nu.size] += s0 * Nu
        h4[: T.size] -= T
        blocks += [(M3, h3), (M4, h4)]
    if not blocks:
        raise ParameterError("indirect: the reduction needs the fit of r -> y or of r -> u")
    return np.vstack([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


#: ``indirect``'s closed-loop fits (``clid identify --indirect-signals``): ``r → y`` (the
#: default), ``r → u``, or both
INDIRECT_SIGNALS = ("y", "u", "yu")


def closed_loop_orders_u(controller: RST, na: int, nb: int, d: int) -> tuple[int, int]:
    """Orders of the OE fit of ``r → u``, ``u = A T / P · r``: ``(n_P, na + deg T + 1)``, the
    denominator of :func:`closed_loop_orders` and the numerator ``A T`` from ``q⁰`` in pem's
    one-sample-delay structure, fitted on ``[0, u]`` against ``[r, 0]`` (as
    :func:`sensitivity_fit`), so ``N_u`` is the fit's ``B[1:]``."""
    from .poly import degree

    n_p, _ = closed_loop_orders(controller, na, nb, d)
    return n_p, na + degree(controller.T) + 1


def _prefiltered(prefilter: tuple[Sequence[float], Sequence[float]] | None, *xs: Any) -> list[Any]:
    """``L = num/den`` (normalised by ``den[0]``, as :mod:`pem` filters) on each of ``xs``."""
    import numpy as np
    from scipy.signal import lfilter

    arrs = [np.asarray(x, dtype=float) for x in xs]
    if prefilter is None:
        return arrs
    num = np.asarray(prefilter[0], dtype=float)
    den = np.asarray(prefilter[1], dtype=float)
    num, den = num / den[0], den / den[0]
    return [np.asarray(lfilter(num, den, x), dtype=float) for x in arrs]


@dataclass(frozen=True)
class JointFit:
    """The two-output output-error fit of :func:`joint_oe`: ``y = N_y / F · r + v_y``, ``u = N_u
    / F · r + v_u`` with one monic ``F``; ``theta = [f1 … f_nP, n_y…, n_u…]`` (``N_y`` with its
    ``d + 1`` leading zeros, ``N_u`` from ``q⁰``), ``cost_y``, ``cost_u`` the mean squared
    errors of each output, ``weights = (λ_y, λ_u)`` of the criterion."""

    F: Any
    N_y: Any
    N_u: Any
    theta: Any
    cost_y: float
    cost_u: float
    weights: tuple[float, float]
    iterations: int
    converged: bool


def _joint_structures(
    n_p: int, n_num: int, n_num_u: int, d: int
) -> tuple[pem.Structure, pem.Structure]:
    """pem's OE structures of :func:`joint_oe`'s two outputs: ``r → y`` and ``[r, 0] → [0, u]``."""
    from . import pem

    return pem.Structure("oe", n_p, n_num, 0, 0, d), pem.Structure("oe", n_p, n_num_u, 0, 0, 0)


def _joint_errors(theta: Any, y: Any, r: Any, uu: Any, rr: Any, n_p: int, n_num: int,
                  n_num_u: int, d: int) -> tuple[Any, Any, Any, Any]:  # fmt: skip
    """``(ε_y, w_y, ε_u, w_u)`` of :func:`joint_oe` at ``θ``: pem's OE errors and simulated
    outputs of each output (:func:`pem.prediction`; ``ε_u`` on ``[0, u]`` against ``[r, 0]``)."""
    import numpy as np

    from . import pem

    th = np.asarray(theta, dtype=float)
    f, ny, nu = th[:n_p], th[n_p : n_p + n_num], th[n_p + n_num :]
    sy, su = _joint_structures(n_p, n_num, n_num_u, d)
    ey, wy = pem.prediction(sy, np.r_[f, ny], y, r)
    eu, wu = pem.prediction(su, np.r_[f, nu], uu, rr)
    return ey, wy, eu, wu


def _joint_gradients(theta: Any, y: Any, r: Any, uu: Any, rr: Any, n_p: int, n_num: int,
                     n_num_u: int, d: int, errors: tuple[Any, Any, Any, Any]
                     ) -> tuple[Any, Any]:  # fmt: skip
    """``(Ψ_y, Ψ_u)``, the predictor gradients ``−∂ε/∂θ`` of each output at ``θ`` from its
    :func:`_joint_errors` (:func:`pem.jacobian_at`), placed in the columns of the whole ``θ``."""
    import numpy as np

    from . import pem

    th = np.asarray(theta, dtype=float)
    f, ny, nu = th[:n_p], th[n_p : n_p + n_num], th[n_p + n_num :]
    sy, su = _joint_structures(n_p, n_num, n_num_u, d)
    ey, wy, eu, wu = errors
    jy = pem.jacobian_at(sy, np.r_[f, ny], y, r, ey, wy)
    ju = pem.jacobian_at(su, np.r_[f, nu], uu, rr, eu, wu)
    psi_y = np.zeros((ey.size, th.size))
    psi_y[:, : n_p + n_num] = -jy
    psi_u = np.zeros((eu.size, th.size))
    psi_u[:, :n_p] = -ju[:, :n_p]
    psi_u[:, n_p + n_num :] = -ju[:, n_p:]
    return psi_y, psi_u


def _joint_residuals(theta: Any, y: Any, r: Any, uu: Any, rr: Any, n_p: int, n_num: int,
                     n_num_u: int, d: int) -> tuple[Any, Any, Any, Any]:  # fmt: skip
    """``(ε_y, Ψ_y, ε_u, Ψ_u)`` of :func:`joint_oe` at ``θ``: :func:`_joint_errors` and
    :func:`_joint_gradients` (pem's OE errors and predictor gradients of each output, the
    gradients placed in the columns of the whole ``θ``; ``ε_u``, ``Ψ_u`` on ``[0, u]`` against
    ``[r, 0]``)."""
    errors = _joint_errors(theta, y, r, uu, rr, n_p, n_num, n_num_u, d)
    psi_y, psi_u = _joint_gradients(theta, y, r, uu, rr, n_p, n_num, n_num_u, d, errors)
    return errors[0], psi_y, errors[2], psi_u


def joint_oe(y: Any, r: Any, u: Any, *, n_p: int, n_num: int, n_num_u: int, d: int,
             start: pem.PemModel, max_iterations: int = CLOSED_LOOP_MAX_ITERATIONS
             ) -> JointFit:  # fmt: skip
    """The closed loop ``r → (y, u)`` with one denominator: ``min_θ Σ_t ε_y(t)²/λ_y + ε_u(t)²/λ_u``
    over ``θ = [f, n_y, n_u]``, ``ε_y = y − N_y/F · r``, ``ε_u = u − N_u/F · r`` (a two-output
    output error; Ljung, *System Identification*, 2nd ed., §7.3, the multivariable criterion
    with the weight ``Λ⁻¹ = diag(1/λ_y, 1/λ_u)``: consistent for any fixed weight, as ``r`` is
    independent of the noise). ``start`` is the OE fit of ``r → u`` (:func:`closed_loop_orders_u`,
    on ``[0, u]`` against ``[r, 0]``): ``F``, ``N_u`` from it, ``N_y`` by least squares of
    ``y`` on ``q^-(d+j) r / F``; ``λ_u`` its cost, ``λ_y`` the mean squared residual of that
    least squares. Minimised by pem's one Levenberg–Marquardt driver :func:`pem.minimise` (the
    algorithm and its stopping rules stated there) on the stacked ``[ε_y/√λ_y; ε_u/√λ_u]``,
    its Jacobian (Gauss–Newton's steps: no curvature) from the accepted candidate's errors and
    simulated outputs, ``F`` stabilised by :func:`pem.stabilise`, ``scale = yᵀy + uᵀu``; with
    one BLAS thread (:func:`clid_ros.core.blas.one_thread`: the factorisations of ``2N × n_θ``
    matrices took up to 30 × as long with OpenBLAS's threads on this 2-core machine)."""
    from .blas import one_thread

    with one_thread():
        return _joint_oe(y, r, u, n_p=n_p, n_num=n_num, n_num_u=n_num_u, d=d, start=start,
                         max_iterations=max_iterations)  # fmt: skip


def _joint_oe(y: Any, r: Any, u: Any, *, n_p: int, n_num: int, n_num_u: int, d: int,
              start: pem.PemModel, max_iterations: int) -> JointFit:  # fmt: skip
    import numpy as np
    from scipy.signal import lfilter

    from . import pem

    y, r, u = (np.asarray(x, dtype=float) for x in (y, r, u))
    uu, rr = np.r_[0.0, u], np.r_[r, 0.0]
    F0 = np.asarray(start.A, dtype=float)
    lags = np.stack([np.r_[np.zeros(k), r[: r.size - k]] for k in range(d + 1, d + 1 + n_num)],
                    axis=1)  # fmt: skip
    X = lfilter([1.0], F0, lags, axis=0)
    ny0, *_ = np.linalg.lstsq(X, y, rcond=None)
    lam_y = max(float(np.mean((y - X @ ny0) ** 2)), 1e-300)
    lam_u = max(float(start.cost), 1e-300)
    wy, wu = 1.0 / math.sqrt(lam_y), 1.0 / math.sqrt(lam_u)

    def residuals(th: Any) -> tuple[Any, Any]:
        errors = _joint_errors(th, y, r, uu, rr, n_p, n_num, n_num_u, d)
        return np.r_[wy * errors[0], wu * errors[2]], errors

    def jacobian(th: Any, eps: Any, errors: Any, curvature: bool) -> tuple[Any, None]:
        py, pu = _joint_gradients(th, y, r, uu, rr, n_p, n_num, n_num_u, d, errors)
        return -np.vstack([wy * py, wu * pu]), None

    def stabilised(th: Any) -> Any:
        out = np.array(th, dtype=float)
        out[:n_p] = pem.stabilise(np.r_[1.0, out[:n_p]])[1:]
        return out

    sol = pem.minimise(residuals, jacobian, np.r_[F0[1:], ny0, np.asarray(start.theta)[n_p:]],
                       stabilised=stabilised, scale=max(float(y @ y + u @ u), 1e-300),
                       max_iterations=max_iterations)  # fmt: skip
    theta = sol.theta
    ey, _, eu, _ = _joint_errors(theta, y, r, uu, rr, n_p, n_num, n_num_u, d)
    F = np.r_[1.0, theta[:n_p]]
    N_y = np.r_[np.zeros(d + 1), theta[n_p : n_p + n_num]]
    return JointFit(F=F, N_y=N_y, N_u=np.asarray(theta[n_p + n_num :]), theta=theta,
                    cost_y=float(np.mean(ey**2)), cost_u=float(np.mean(eu[1:] ** 2)),
                    weights=(lam_y, lam_u), iterations=sol.iterations,
                    converged=sol.converged)  # fmt: skip


def joint_oe_covariance(fit: JointFit, y: Any, r: Any, u: Any, *, n_p: int, n_num: int,
                        n_num_u: int, d: int, lag: int | None = None) -> Any:  # fmt: skip
    """The sandwich covariance of :func:`joint_oe`'s ``θ`` with the two outputs' errors
    correlated (``ε_y = S C/P · e`` and ``ε_u = −R C/P · e`` share ``e``) and coloured:

        ``Σ = H⁻¹ S H⁻¹``, ``H = Ψ_yᵀΨ_y/λ_y + Ψ_uᵀΨ_u/λ_u``,
        ``S`` = :func:`pem.hac_scores` of ``g_t = ψ_y(t) ε_y(t)/λ_y + ψ_u(t) ε_u(t)/λ_u``

    (the criterion's Gauss–Newton Hessian and the long-run covariance of its per-sample score,
    both outputs' terms of sample ``t`` summed: Ljung §9.3 ``P = R⁻¹ Q R⁻¹`` for the weighted
    two-output criterion, Bartlett lag :func:`pem.newey_west_lag` by default), as
    :func:`pem.robust_covariance` for one output. Pass the (prefiltered) data of the fit."""
    import numpy as np

    from . import pem
    from .blas import one_thread

    y, r, u = (np.asarray(x, dtype=float) for x in (y, r, u))
    with one_thread():
        ey, py, eu, pu = _joint_residuals(fit.theta, y, r, np.r_[0.0, u], np.r_[r, 0.0], n_p,
                                          n_num, n_num_u, d)  # fmt: skip
        eu, pu = eu[1:], pu[1:]  # [0, u]'s first row is before the first sample (ε = ψ = 0)
        lam_y, lam_u = fit.weights
        H = py.T @ py / lam_y + pu.T @ pu / lam_u
        g = py * (ey / lam_y)[:, None] + pu * (eu / lam_u)[:, None]
        h_inv = np.linalg.pinv(H, hermitian=True)
        lag = pem.newey_west_lag(ey.size) if lag is None else int(lag)
        return np.asarray(h_inv @ pem.hac_scores(g, lag) @ h_inv, dtype=float)


def _rhs_jacobian_y(s0: float, n_p: int, n_num: int, d: int) -> Any:
    """``∂h/∂θ_cl`` of the ``r → y`` rows of :func:`reduce_plant`'s right-hand side, ``θ_cl =
    [f1 … f_nP, n1 … n_num]``: ``h[i] = s0 f_i − S_i``, ``h[l1 + d + j] = s0 n_j`` (``l1 = n_P +
    1``)."""
    import numpy as np

    l1 = n_p + 1
    E = np.zeros((l1 + d + 1 + n_num, n_p + n_num))
    for i in range(1, n_p + 1):
        E[i, i - 1] = s0
    for j in range(1, n_num + 1):
        E[l1 + d + j, n_p + j - 1] = s0
    return E


def _rhs_jacobian_u(s0: float, n_p: int, n_num_u: int) -> Any:
    """``∂h/∂θ_u`` of the ``r → u`` rows, ``θ_u = [f1 … f_nP, b1 … b_nu]`` (``N_u = [b1 …]``):
    ``h[i] = s0 f_i − S_i``, ``h[l1 + j] = s0 b_(j+1) − T_j``."""
    import numpy as np

    l1 = n_p + 1
    E = np.zeros((l1 + n_num_u, n_p + n_num_u))
    for i in range(1, n_p + 1):
        E[i, i - 1] = s0
    for j in range(n_num_u):
        E[l1 + j, n_p + j] = s0
    return E


def identify_indirect(data: LoopData, *, na: int, nb: int, d: int, controller: RST | None,
                      injection: str, history: int,
                      prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                      thresholds: Thresholds | None = None,
                      signals: str | None = None) -> dict[str, Any]:  # fmt: skip
    """The indirect approach (Rivera, 000_fd42851cc57276d6.txt, "Closed-Loop Identification
    Schemes", *Indirect Approach*, and "Closed-Loop Identification: Indirect Approach"): an
    output-error fit of the closed loop ``r → y``, ``y = B T / P · r + S C / P · e`` — open loop in
    effect, consistent without a noise model because ``r`` is independent of the noise — of the
    orders :func:`closed_loop_orders` gives (``nf = n_P``, numerator ``nb + deg T``, delay ``d``),
    then the plant from the known controller ``controller`` (the one the excitation enters
    through: ``T = S`` for ``actuator``), reduced to ``na, nb`` by :func:`reduce_plant`
    weighted by the inverse of the closed-loop OE's covariance ``Σ`` (a Markov estimate: the
    over-parametrised closed loop — ``n_P`` poles where two may sit near the origin, as
    SIMUBF's — has coefficients that the data hardly determine, and the weight discounts them;
    unweighted when that system is singular).

    ``Σ`` is the closed-loop OE's :func:`pem.robust_covariance` (its residual ``S C / P · e`` is
    coloured; the white-noise ``σ̂² H⁻¹`` understated the spread of SIMUBF's estimates 1.4–2.3
    times, the robust one 1.3–1.6 times — the reduction is linearised — and weighted by it
    the estimate of b2 spreads 0.039 instead of 0.063, 30 seeds, N = 2048).
    The reported ``theta = [a, b]`` has the covariance ``K Σ_h Kᵀ``, ``Σ_h`` the OE's ``Σ`` on
    the reduction's right-hand side; ``cost`` (and
    ``error_variance``), ``iterations``, ``converged`` are the closed-loop OE's. ``C = D = 1``.
    The prefilter, if any, filters ``r`` and ``y`` of the closed-loop fit.

    ``signals`` (:data:`INDIRECT_SIGNALS`; None: ``"y"`` without the JSON field) chooses the
    closed-loop fits: ``"y"`` the above; ``"u"`` the OE fit of ``r → u``, ``u = A T / P · r −
    R C / P · e`` (:func:`closed_loop_orders_u`; ``T = S`` at the actuator: ``A S / P``), ``Σ``
    its :func:`pem.robust_covariance`, and the plant from its identities ``A S + B R = s0 F_u``,
    ``A T = s0 N_u``; ``"yu"`` the two-output OE of ``r → (y, u)`` with one denominator
    (:func:`joint_oe`, started from the ``r → u`` fit), ``Σ`` its :func:`joint_oe_covariance`
    (the two outputs' errors share ``e``), and the reduction on all four identities with ``F_u
    = F`` (:func:`reduce_plant`'s ``F_u``, ``N_u`` rows; the repeated pole rows are perfectly
    correlated, the weight ``pinv(Σ_h)`` counts them once). Two separate fits, stacked with their
    joint sandwich covariance, were measured first and dropped: on SIMUBF (20 seeds, N = 1024,
    setpoint) b1 spread 0.028 and the spread was 1.3–1.8 × the reported std (the ``r → y`` fit's
    covariance is too small, as the ``"y"`` row's 1.3–1.65 ×, and the weight trusts it); the
    joint fit: b1 0.023, 0.93–1.23 ×. The JSON then has ``indirect_signals``, and for
    ``u``/``yu`` ``closed_loop_order_u`` (``n_P``, the poles of ``r → u``), ``cost_u`` (the mean
    squared error of ``u``), ``iterations_u`` and ``converged_u`` (the ``r → u`` OE's); ``cost``
    and ``iterations`` are the ``r → y`` OE's, the joint fit's (``yu``, ``cost`` its ``y``
    error) or the ``r → u`` OE's (``u``); ``converged`` that every fit converged. The prefilter
    filters ``r``, ``y`` and ``u`` of every closed-loop fit."""
    import numpy as np

    from . import pem

    if controller is None:
        raise ParameterError("indirect: the controller is needed to recover the plant from the "
                             "closed loop (give it, or use two-stage or iv)")  # fmt: skip
    if signals is not None and signals not in INDIRECT_SIGNALS:
        raise ParameterError(f"indirect: signals must be one of {', '.join(INDIRECT_SIGNALS)}, "
                             f"got {signals!r}")  # fmt: skip
    if signals in ("u", "yu"):
        return _identify_indirect_u(data, na=na, nb=nb, d=d, controller=controller,
                                    injection=injection, history=history,
                                    prefilter=prefilter, thresholds=thresholds,
                                    signals=signals)  # fmt: skip
    y, _ = _loop_signals(data, "indirect")
    r = np.asarray(data.excitation(injection), dtype=float)
    n_p, n_num = closed_loop_orders(controller, na, nb, d)
    cl = pem.oe(y, r, n_num, n_p, d, prefilter=prefilter,
                max_iterations=CLOSED_LOOP_MAX_ITERATIONS)  # fmt: skip
    s0 = float(controller.S[0])
    E = _rhs_jacobian_y(s0, n_p, n_num, d)
    cov_cl = pem.robust_covariance(cl, y, r, prefilter=prefilter)  # S C / P e: coloured
    if not np.all(np.isfinite(cov_cl)):
        cov_cl = np.asarray(cl.covariance, dtype=float)
    cov_h = E @ cov_cl @ E.T
    x, K = _weighted_reduction(cov_h, controller, na, nb, d, F=cl.A, N=cl.B)
    out = _indirect_result(data, x, K @ cov_h @ K.T, cl, na=na, nb=nb, d=d,
                           controller=controller, injection=injection, history=history,
                           prefilter=prefilter, thresholds=thresholds)  # fmt: skip
    out["closed_loop_order"] = n_p
    if signals is not None:
        out["indirect_signals"] = signals
    return out


def _weighted_reduction(cov_h: Any, controller: RST, na: int, nb: int, d: int, *, F: Any = None,
                        N: Any = None, F_u: Any = None,
                        N_u: Any = None) -> tuple[Any, Any]:  # fmt: skip
    """:func:`reduce_plant` weighted by ``pinv(Σ_h)`` (scaled by its largest diagonal entry),
    unweighted when that system is singular."""
    import numpy as np

    scale = float(np.max(np.diag(cov_h)))
    weight = np.linalg.pinv(cov_h / scale, hermitian=True) if scale > 0.0 else None
    try:
        return reduce_plant(F, N, controller, na, nb, d, weight, F_u=F_u, N_u=N_u)
    except ParameterError:
        if weight is None:
            raise
        return reduce_plant(F, N, controller, na, nb, d, F_u=F_u, N_u=N_u)


def _indirect_result(data: LoopData, x: Any, cov: Any, cl: pem.PemModel, *, na: int, nb: int,
                     d: int, controller: RST, injection: str, history: int,
                     prefilter: tuple[Sequence[float], Sequence[float]] | None,
                     thresholds: Thresholds | None,
                     converged: bool | None = None) -> dict[str, Any]:  # fmt: skip
    """:func:`loop_result` of the reduced plant ``x`` (covariance ``cov``) with the closed-loop
    fit ``cl``'s cost and iterations."""
    import numpy as np

    from . import pem

    s = pem.Structure("oe", na, nb, 0, 0, d)
    A, B, C, D = s.split(x)
    model = pem.PemModel(method="oe", A=A, B=B, C=C, D=D, na=na, nb=nb, nc=0, nd=0, d=d,
                         theta=np.asarray(x, dtype=float), cost=cl.cost,
                         iterations=cl.iterations,
                         converged=cl.converged if converged is None else converged,
                         covariance=cov)  # fmt: skip
    return loop_result(data, "indirect", model, na=na, nb=nb, d=d, controller=controller,
                       injection=injection, history=history, prefilter=prefilter,
                       thresholds=thresholds)  # fmt: skip


def _identify_indirect_u(data: LoopData, *, na: int, nb: int, d: int, controller: RST,
                         injection: str, history: int,
                         prefilter: tuple[Sequence[float], Sequence[float]] | None,
                         thresholds: Thresholds | None,
                         signals: str) -> dict[str, Any]:  # fmt: skip
    """:func:`identify_indirect` with ``signals`` ``"u"`` (the OE of ``r → u``, its
    :func:`pem.robust_covariance`) or ``"yu"`` (:func:`joint_oe` started from it, its
    :func:`joint_oe_covariance`)."""
    import numpy as np

    from . import pem

    y, u = _loop_signals(data, "indirect")
    r = np.asarray(data.excitation(injection), dtype=float)
    n_p, n_num = closed_loop_orders(controller, na, nb, d)
    _, n_num_u = closed_loop_orders_u(controller, na, nb, d)
    s0 = float(controller.S[0])
    uu = np.concatenate([[0.0], u])
    rr = np.concatenate([r, [0.0]])
    cl_u = pem.oe(uu, rr, n_num_u, n_p, 0, prefilter=prefilter,
                  max_iterations=CLOSED_LOOP_MAX_ITERATIONS)  # fmt: skip
    Eu = _rhs_jacobian_u(s0, n_p, n_num_u)
    if signals == "u":
        cov = pem.robust_covariance(cl_u, uu, rr, prefilter=prefilter)  # −R C / P e: coloured
        if not np.all(np.isfinite(cov)):
            cov = np.asarray(cl_u.covariance, dtype=float)
        cov_h = Eu @ cov @ Eu.T
        x, K = _weighted_reduction(cov_h, controller, na, nb, d, F_u=cl_u.A, N_u=cl_u.B[1:])
        out = _indirect_result(data, x, K @ cov_h @ K.T, cl_u, na=na, nb=nb, d=d,
                               controller=controller, injection=injection, history=history,
                               prefilter=prefilter, thresholds=thresholds)  # fmt: skip
        cost_u = float(cl_u.cost)
    else:
        yf, rf, uf = _prefiltered(prefilter, y, r, u)
        orders = {"n_p": n_p, "n_num": n_num, "n_num_u": n_num_u, "d": d}
        jf = joint_oe(yf, rf, uf, start=cl_u, **orders)
        cov = joint_oe_covariance(jf, yf, rf, uf, **orders)
        Ey = _rhs_jacobian_y(s0, n_p, n_num, d)
        # h = [r → y rows; r → u rows], θ = [f, n_y, n_u]: F's columns shared by both blocks
        E = np.zeros((Ey.shape[0] + Eu.shape[0], jf.theta.size))
        E[: Ey.shape[0], : n_p + n_num] = Ey
        E[Ey.shape[0] :, :n_p] = Eu[:, :n_p]
        E[Ey.shape[0] :, n_p + n_num :] = Eu[:, n_p:]
        cov_h = E @ cov @ E.T
        x, K = _weighted_reduction(cov_h, controller, na, nb, d, F=jf.F, N=jf.N_y, F_u=jf.F,
                                   N_u=jf.N_u)  # fmt: skip
        model = pem.PemModel(method="oe", A=jf.F, B=jf.N_y, C=np.ones(1), D=np.ones(1),
                             na=n_p, nb=n_num, nc=0, nd=0, d=d, theta=jf.theta,
                             cost=jf.cost_y, iterations=jf.iterations,
                             converged=jf.converged and cl_u.converged,
                             covariance=cov)  # fmt: skip
        out = _indirect_result(data, x, K @ cov_h @ K.T, model, na=na, nb=nb, d=d,
                               controller=controller, injection=injection, history=history,
                               prefilter=prefilter, thresholds=thresholds)  # fmt: skip
        cost_u = jf.cost_u
    out["closed_loop_order"] = n_p
    out["indirect_signals"] = signals
    out["closed_loop_order_u"] = n_p
    out["cost_u"] = _clean(cost_u)
    out["iterations_u"] = int(cl_u.iterations)
    out["converged_u"] = bool(cl_u.converged)
    return out


#: closed-loop orders above which ``clid identify --algorithm indirect`` warns: the OE of
#: ``r → y`` has ``n_P`` poles (a DMC's S has the degree of its horizon: fopdt_mpc's 61 gave
#: K = 0.37 ± 0.66 for 1 at the actuator, 10 seeds of seed 000's Example 2, and 600–1600 ×
#: ARX's time)
INDIRECT_ORDER_WARNING = 20


def indirect_warning(res: dict[str, Any]) -> str | None:
    """The one-line warning for an indirect fit of a high closed-loop order (or None)."""
    n_p = res.get("closed_loop_order")
    if not isinstance(n_p, int) or n_p <= INDIRECT_ORDER_WARNING:
        return None
    return (f"indirect: the closed loop r -> y has {n_p} poles (the controller's degree): its "
            f"output-error fit is ill-conditioned on {res.get('samples')} samples; two-stage or "
            "iv do not depend on the controller's order")  # fmt: skip


# ---------------------------------------------------------------------------------------------
# the two-stage and instrumental-variable approaches


def stage1_order(na: int, nb: int, d: int) -> int:
    """``iv``'s order of the sensitivity ``r → u`` (denominator and numerator degree):
    ``na + nb + d``. Landau, 001_d05c7d16d2c69aac.txt, "Identification in Closed Loop: The
    instrumental variable approach", 1st approach: "approx: n_A + n_B + d − 1" — the degree of
    ``P`` under the minimal pole-placement controller (``deg S = nB + d − 1``, ``deg R = nA −
    1``); one more for the integrator ``(1 − q⁻¹)`` in ``S`` that the project's controllers
    carry (``deg S = nB + d``, ``deg R = nA``: ``deg P = nA + nB + d``)."""
    return na + nb + d


def noise_free_input(
    r: Any, u: Any, method: str, *, order: int | None = None, fir_length: int = FIR_LENGTH
) -> Any:
    """``û = Ŝ r``: the part of ``u`` the excitation explains, free of the loop's noise (Landau,
    001_d05c7d16d2c69aac.txt, "The instrumental variable approach", steps 1–2; Rivera,
    000_fd42851cc57276d6.txt, "Closed-Loop Identification Schemes (Cont.)", *Two-stage
    Approach*: "retrieve the noise-free signal u(t), without making use of the controller").

    ``Ŝ`` — ``A T / P`` (setpoint) or ``A S / P`` (actuator), its numerator starting with q⁰ — is
    identified from ``r`` to ``u``: ``iv`` by output error of degree ``order`` (required;
    :func:`identify_two_stage` passes :func:`stage1_order`; the seed's 1st approach),
    ``two-stage`` by a FIR of ``fir_length`` coefficients (linear least squares; the seed's 2nd
    approach, "a FIR filter of large dimension": exact to ``ρ^fir_length`` for closed-loop
    poles of radius ``ρ``). The direct term fits :mod:`pem`'s one-sample-delay structure on
    ``[0, u]`` against ``[r, 0]`` (the same zero initial conditions)."""
    import numpy as np
    from scipy.signal import lfilter

    m, _, _ = sensitivity_fit(r, u, method, order=order, fir_length=fir_length)
    return lfilter(m.B[1:], m.A, np.asarray(r, dtype=float))


def sensitivity_fit(
    r: Any, u: Any, method: str, *, order: int | None = None, fir_length: int = FIR_LENGTH
) -> tuple[Any, Any, Any]:
    """Stage 1 of :func:`noise_free_input`: the fit of ``Ŝ`` and the data it was fitted on,
    ``(model, [0, u], [r, 0])``."""
    import numpy as np

    from . import pem

    uu = np.concatenate([[0.0], np.asarray(u, dtype=float)])
    rr = np.concatenate([np.asarray(r, dtype=float), [0.0]])
    if method == "two-stage":
        return pem.arx(uu, rr, 0, fir_length, 0), uu, rr
    if order is None:
        raise ParameterError("iv: the order of the sensitivity r -> u is needed")
    return pem.oe(uu, rr, order + 1, order, 0), uu, rr


def two_step_covariance(stage1: Any, uu: Any, rr: Any, stage2: Any, y: Any, u_hat: Any, *,
                        prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                        lag: int | None = None) -> Any:  # fmt: skip
    """The covariance of the second stage's ``θ₂`` with the first stage's uncertainty in it: the
    two steps as one M-estimator (Newey & McFadden, "Large sample estimation and hypothesis
    testing", Handbook of Econometrics IV, 1994, §6), with the scores ``g = [ψ₁ε₁; ψ₂ε₂]``
    and their Jacobian (Gauss–Newton) ``−[[H₁₁, 0], [C₂₁, H₂₂]]``, ``H_ii = ψ_iᵀψ_i``,
    ``C₂₁ = ψ₂ᵀ K``, ``K = L·(B̂/F̂)·∂û/∂θ₁`` (how ``ŷ₂`` moves with stage 1):
    ``V₂ = H₂₂⁻¹ M S Mᵀ H₂₂⁻¹``, ``M = [−C₂₁ H₁₁⁻¹, I]``, ``S`` = :func:`pem.hac_scores` (the
    second stage's disturbance ``B/A (u − û) + v`` is coloured). Measured on SIMUBF (30 seeds,
    N = 2048): the empirical spread of the two-stage and IV estimates is 1.0–1.2 × this
    standard deviation, 1.8–5 × the second stage's own ``σ̂² H₂₂⁻¹``."""
    import numpy as np
    from scipy.signal import lfilter

    from . import pem

    e1, j1 = pem.residual_jacobian(stage1.structure, stage1.theta, uu, rr)
    psi1, e1 = -j1[1:], e1[1:]  # ∂û(t)/∂θ₁ at sample t (the fit's frame is one sample later)
    yy, uh = np.asarray(y, dtype=float), np.asarray(u_hat, dtype=float)
    if prefilter is not None:
        num = np.asarray(prefilter[0], dtype=float)
        den = np.asarray(prefilter[1], dtype=float)
        num, den = num / den[0], den / den[0]
        yy, uh = lfilter(num, den, yy), lfilter(num, den, uh)
        psi1 = lfilter(num, den, psi1, axis=0)
    e2, j2 = pem.residual_jacobian(stage2.structure, stage2.theta, yy, uh)
    psi2 = -j2
    K = lfilter(stage2.B, stage2.A, psi1, axis=0)
    h11_inv = np.linalg.pinv(psi1.T @ psi1, hermitian=True)
    h22_inv = np.linalg.pinv(psi2.T @ psi2, hermitian=True)
    M = np.hstack([-(psi2.T @ K) @ h11_inv, np.eye(psi2.shape[1])])
    g = np.hstack([psi1 * e1[:, None], psi2 * e2[:, None]])
    lag = pem.newey_west_lag(e2.size) if lag is None else lag
    return h22_inv @ M @ pem.hac_scores(g, lag) @ M.T @ h22_inv


def identify_two_stage(data: LoopData, method: str, *, na: int, nb: int, d: int,
                       controller: RST | None, injection: str, history: int,
                       prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                       thresholds: Thresholds | None = None, order: int | None = None,
                       fir_length: int = FIR_LENGTH) -> dict[str, Any]:  # fmt: skip
    """``two-stage`` (Rivera, 000_fd42851cc57276d6.txt, "Closed-Loop Identification Schemes
    (Cont.)") or ``iv`` (Landau, 001_d05c7d16d2c69aac.txt, "Identification in Closed Loop without
    Controller knowledge — The instrumental variable approach (Hof/Shrama)"): ``û`` by
    :func:`noise_free_input`, then the plant by output error ``û → y`` of orders ``na, nb, d``
    (step 3, "identify the plant model between û and y using OLOE"). ``y = B/A û + (B/A (u − û) +
    noise)``, the bracket independent of ``r``, hence of ``û``: consistent, with the variance of
    an output error fed the excitation's part of ``u`` only. The controller is not used for the
    fit; it is for the validation. ``theta_covariance`` is :func:`two_step_covariance`: the
    second stage's with stage 1's uncertainty and the coloured disturbance in it. The
    prefilter, if any, filters ``û`` and ``y``."""
    import numpy as np

    from . import pem

    if method not in ("two-stage", "iv"):
        raise ParameterError(f"method must be two-stage or iv, got {method!r}")
    from dataclasses import replace

    from scipy.signal import lfilter

    y, u = _loop_signals(data, method)
    r = np.asarray(data.excitation(injection), dtype=float)
    n1 = stage1_order(na, nb, d) if order is None else order
    m1, uu, rr = sensitivity_fit(r, u, method, order=n1, fir_length=fir_length)
    u_hat = lfilter(m1.B[1:], m1.A, r)
    m = pem.oe(y, u_hat, nb, na, d, prefilter=prefilter)
    cov = two_step_covariance(m1, uu, rr, m, y, u_hat, prefilter=prefilter)
    if np.all(np.isfinite(cov)):
        m = replace(m, covariance=cov)
    return loop_result(data, method, m, na=na, nb=nb, d=d, controller=controller,
                       injection=injection, history=history, prefilter=prefilter,
                       thresholds=thresholds)  # fmt: skip


def identify_closed_loop(data: LoopData, method: str, *, na: int, nb: int, d: int,
                         controller: RST | None, injection: str, history: int,
                         prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                         thresholds: Thresholds | None = None,
                         indirect_signals: str | None = None) -> dict[str, Any]:  # fmt: skip
    """``indirect`` (:func:`identify_indirect`, ``indirect_signals`` its ``signals``),
    ``two-stage`` or ``iv`` (:func:`identify_two_stage`); ``ParameterError`` for orders outside
    ``na >= 0``, ``nb >= 1``, ``d >= 0``, and for ``indirect_signals`` with another method."""
    for name, val, low in (("na", na, 0), ("nb", nb, 1), ("d", d, 0)):
        if isinstance(val, bool) or not isinstance(val, int) or val < low:
            raise ParameterError(f"{method}: {name} must be an integer >= {low}, got {val!r}")
    if method == "indirect":
        return identify_indirect(data, na=na, nb=nb, d=d, controller=controller,
                                 injection=injection, history=history, prefilter=prefilter,
                                 thresholds=thresholds, signals=indirect_signals)  # fmt: skip
    if indirect_signals is not None:
        raise ParameterError(f"indirect signals are for the indirect method, not {method}")
    if method in ("two-stage", "iv"):
        return identify_two_stage(data, method, na=na, nb=nb, d=d, controller=controller,
                                  injection=injection, history=history, prefilter=prefilter,
                                  thresholds=thresholds)  # fmt: skip
    raise ParameterError(f"closed-loop method must be one of {', '.join(CLOSED_LOOP_METHODS)}, "
                         f"got {method!r}")  # fmt: skip
