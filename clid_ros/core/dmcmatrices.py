"""The matrices of Dynamic Matrix Control: one builder for the SISO and the MIMO DMC.

:func:`dmc_matrices` is used by :class:`clid_ros.core.controllers.DMC` (SISO, unconstrained and
constrained; a law switch with a new ``dmc.step_response`` builds a new DMC, hence calls it again)
and by :class:`clid_ros.core.mimo.MimoDMC` (its constructor and ``replace_model``). numpy only:
both modules import it, it imports neither.

Model: step coefficients ``S_1 … S_N`` (``ny × nu`` each; the array ``(N, ny, nu)``, row ``k-1`` =
``S_k``; ``(N,)`` for SISO), ``S_k = S_N`` for ``k ≥ N`` and ``S_k = 0`` for ``k ≤ 0`` (no direct
term). Rivera, 000_fd42851cc57276d6.txt, "Example 1" (SISO); Cutler & Ramaker,
004_58c3dc5b85f23eba.txt §1, refs 3, 4 (MIMO). At sample ``t`` the moves ``Δu(t) … Δu(t+m-1)``
minimise

    ``J = Σ_{j=1..p} ‖Γ (r(t) − ŷ(t+j|t))‖² + Σ_{k=0..m-1} ‖Λ Δu(t+k)‖²``

with ``Γ = diag(gamma)`` (``ny``) and ``Λ = diag(lam)`` (``nu``) — squared weights, as Morari &
Ricker's MPC toolbox ``mpccon(model, ywt, uwt, M, P)`` which Rivera used. With the DMC constant
output-disturbance estimate ``d(t) = y(t) − ŷ_model(t)`` the free response is

    ``ŷ_free(t+j) = y(t) + Σ_{i=1}^{N-1} (S_{j+i} − S_i) Δu(t−i)``,  i.e.  ``ŷ_free = 1⊗y(t) + M δ``

with ``δ = [Δu(t−1); …; Δu(t−N+1)]`` and the ``(p·ny) × ((N−1)·nu)`` free-response matrix ``M``
of blocks ``M[j-1, i-1] = S_{j+i} − S_i``; the prediction is ``ŷ = ŷ_free + G Δu_future`` with the
``(p·ny) × (m·nu)`` dynamic matrix ``G`` of blocks ``G[j-1, k] = S_{j-k}`` (0 for ``j ≤ k``),
vectors stacked time-major. The unconstrained optimum is

    ``H = Gᵀ Γ̄² G + Λ̄²``,  ``Δu(t) = K (1⊗r(t) − ŷ_free)``,  ``K`` = the first ``nu`` rows of
    ``H⁻¹ Gᵀ Γ̄²``

(``Γ̄``, ``Λ̄``: the weights repeated over the horizons); only ``Δu(t)`` is applied (receding
horizon). The problem is ill-posed (a ``ParameterError``) unless ``cond(H) < 1e12``
(:data:`MAX_CONDITION`).

Order of operations (the results are pinned bit for bit by test/test_mimo.py): equal weights
(``gamma`` one number or all entries equal, likewise ``lam``) take the scalar form
``H = γ² (GᵀG) + λ² I``, ``K`` from ``solve(H, γ² Gᵀ)`` — the SISO DMC's arithmetic since it was
written, so a SISO DMC and a MIMO DMC with equal weights give identical matrices; unequal
weights take ``H = Gᵀ (γ̄² ⊙ G) + diag(λ̄²)``, ``solve(H, Gᵀ ⊙ γ̄²)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError

FloatArray = NDArray[np.float64]

#: ``cond(H)`` at or above this: the problem is ill-posed (increase ``lam`` or ``p``, reduce ``m``)
MAX_CONDITION = 1e12


@dataclass(frozen=True)
class DmcMatrices:
    """The matrices of :func:`dmc_matrices` (the module docstring's equations)."""

    #: dynamic matrix ``(p·ny, m·nu)``
    G: FloatArray
    #: free-response matrix ``(p·ny, (N−1)·nu)``
    M: FloatArray
    #: ``Gᵀ Γ̄² G + Λ̄²`` ``(m·nu, m·nu)``
    H: FloatArray
    #: unconstrained gain, the first ``nu`` rows of ``H⁻¹ Gᵀ Γ̄²``: ``(nu, p·ny)``
    K: FloatArray
    #: ``cond(H)`` (2-norm)
    cond: float


def _uniform(w: float | FloatArray) -> float | None:
    """The common value of a weight (a number, or an array of equal entries), else ``None``."""
    a = np.asarray(w, dtype=float).ravel()
    if a.size == 0 or not np.all(a == a[0]):
        return None
    return w if isinstance(w, float) else float(a[0])


def dmc_matrices(
    step_model: ArrayLike,
    p: int,
    m: int,
    gamma: float | FloatArray = 1.0,
    lam: float | FloatArray = 0.0,
    *,
    model_name: str = "step_model",
) -> DmcMatrices:
    """``G``, ``M``, ``H``, ``K`` and ``cond(H)`` of the DMC with the step model ``(N, ny, nu)``
    (or ``(N,)``), horizons ``m ≤ p ≤ N`` and output / move weights ``gamma`` (a number or
    ``ny``), ``lam`` (a number or ``nu``) — the module docstring's equations and order of
    operations. The callers validate their settings (with their own messages); this checks the
    shapes and raises ``ParameterError`` for an ill-posed problem, naming ``lam``, ``m``, ``p``
    and ``model_name``."""
    s = np.asarray(step_model, dtype=float)
    if s.ndim == 1:
        s = s.reshape(-1, 1, 1)
    if s.ndim != 3 or not 1 <= m <= p <= s.shape[0]:
        raise ParameterError(
            f"{model_name} must have shape (N, ny, nu) with m <= p <= N, got {s.shape}, "
            f"p={p}, m={m}"
        )
    N, ny, nu = s.shape
    s0 = np.concatenate([np.zeros((1, ny, nu)), s])  # s0[k] = S_k, k = 0..N (S_0 = 0)
    j = np.arange(1, p + 1)[:, None]
    G = s0[np.clip(j - np.arange(m)[None, :], 0, N)].transpose(0, 2, 1, 3).reshape(p * ny, m * nu)
    i = np.arange(1, N)[None, :]
    M = (s0[np.minimum(j + i, N)] - s0[i]).transpose(0, 2, 1, 3).reshape(p * ny, (N - 1) * nu)
    g, lm = _uniform(gamma), _uniform(lam)
    if g is not None:
        H = g**2 * (G.T @ G)
    else:
        g2 = np.tile(np.asarray(gamma, dtype=float) ** 2, p)
        H = G.T @ (g2[:, None] * G)
    if lm is not None:
        H = H + lm**2 * np.eye(m * nu)
    else:
        H = H + np.diag(np.tile(np.asarray(lam, dtype=float) ** 2, m))
    cond = float(np.linalg.cond(H))
    if not cond < MAX_CONDITION:
        shown = lam.tolist() if isinstance(lam, np.ndarray) else lam
        raise ParameterError(
            f"lam={shown!r} with m={m}, p={p} and this {model_name} gives an ill-posed problem "
            f"(condition number {cond:.3g}); increase lam or p, or reduce m"
        )
    rhs = g**2 * G.T if g is not None else G.T * g2
    K = np.asarray(np.linalg.solve(H, rhs)[:nu], dtype=float)
    return DmcMatrices(G=G, M=M, H=H, K=K, cond=cond)
