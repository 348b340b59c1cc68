"""Closed-loop subspace identification of the dynamic matrix and the noise model (Kadali & Huang,
004_58c3dc5b85f23eba.txt, §3 "Estimation of the Process Dynamic Matrix and the Noise Model from
Closed-Loop Data", §4 "The Algorithm", §4.1 guidelines), with no knowledge of the controller.

Plant in innovation form (seed eqs. 1–2), ``l`` inputs ``u``, ``m`` outputs ``y``, white ``e``:
``x(k+1) = A x + B u + K e``, ``y = C x + D u + e``, under a linear feedback ``u = Q(r − y)``
(eq. 19) with ``m`` setpoints ``r``. With the block Hankel matrices of eq. 3 (``p`` block rows,
``j`` columns; ``Up`` from ``u_0``, ``Uf`` from ``u_p``; the same for ``Y``, ``R`` and ``E``)
the closed loop is (Theorem 1, eqs. 27–29)

    ``Yf = L^O Dp + L^O_c Rf + L^O_e Ef``,  ``Uf = L^I Dp + L^I_c Rf + L^I_e Ef``,
    ``L^O_c = (I + H_i H^c_i)⁻¹ H_i H^c_i``,  ``L^I_c = (I + H^c_i H_i)⁻¹ H^c_i``,
    ``L^I_e = −(I + H^c_i H_i)⁻¹ H^c_i H^s_i``,

where ``H_i`` (eq. 5: block lower-triangular Toeplitz of the Markov parameters ``g_0 = D``,
``g_k = C A^{k−1} B``), ``H^s_i`` (blocks ``l_0 = I``, ``l_k = C A^{k−1} K``) and the controller's
``H^c_i`` are the subspace matrices. The steps (§4):

I.   Regress ``Yf`` and ``Uf`` on ``[Mp; Rf]``, ``Mp = [Yp; Up; Rp]`` (eqs. 30–31), by a QR
     (LQ) factorisation of the stacked data (§4.1 (d)): ``[L^O, L^O_c]`` and ``[L^I, L^I_c]``.
II.  The noise: the first block row of ``Yf − Ŷf`` (eq. 32), ``e_f = [e_p … e_{p+j−1}]``;
     ``Ξf = Uf − Ûf = L^I_e Ef`` (eq. 33), so ``L^I_e = Ξf Ef^†`` (eq. 34), ``Ef`` the Hankel
     matrix of ``e_f``.
III. ``H_i = L^O_c (L^I_c)⁻¹`` (eqs. 37–38).
IV.  ``H^s_i = −(L^I_c)⁻¹ L^I_e`` (eq. 41).

From the first block column of ``H_i``: ``g_0 … g_i``; step response ``s_k = Σ_{n=0..k} g_n``
(eq. 39); the dynamic matrix DMC uses is the ``(i m) × (i l)`` lower block-triangular Toeplitz
matrix with ``s_1`` on its diagonal, block ``(a, b) = s_{a−b+1}`` (``a ≥ b``), as
:class:`clid_ros.core.controllers.DMC`'s ``G``. The noise model in impulse-response form is the
first block column of ``H^s_i`` (eqs. 42–43), ``l_0 … l_{i−1}``.

Conventions of this implementation (not in the seed):

- ``rows = i`` is the number of impulse coefficients ``g_1 … g_i`` returned; the Hankel matrices
  have ``p = i + 1`` block rows so that ``H_i`` holds ``g_0 … g_i`` (``g_0 = D``, 0 for the
  project's plants where ``y(t)`` depends on ``u(t−1)`` and earlier, is ``feedthrough``). Data
  needed: ``N ≥ 2p + j − 1`` samples.
- ``H^s_i``'s first block column is divided by its first block: ``l_0 = I`` by definition
  (eq. 42); when ``D D_c ≠ 0`` the first row of ``Yf − Ŷf`` is ``(I + D D_c)⁻¹ e`` and the
  division removes that scale.
- ``L^I_c`` must be invertible (§4.1 (c)): square (``l = m``) and the controller with a direct
  term (``D_c`` invertible, e.g. a PI or PID acting on ``e(t)``); a rank-deficient one is a
  :class:`DataError` (decrease ``rows`` or increase ``cols``).

Standard errors: first-order propagation of the least-squares errors through steps I–IV. A
coefficient ``θ̂ − θ ≈ Σ_c ψ_c`` (``c``: Hankel column). For ``g``: ``δH_i = (δL^O_c − H_i
δL^I_c)(L^I_c)⁻¹``, and ``δL^O_c − H_i δL^I_c`` is the ``Rf`` coefficient of the regression of
``V = Yf − H_i Uf`` (``= Γ Xf + H^s_i Ef``, eq. 6), so ``ψ_c = ε_V(c) a(c)`` with ``ε_V`` the
residuals of ``V`` and ``a = Zᵀ(ZZᵀ)⁻¹ S (L^I_c)⁻¹`` (``S`` places the ``Rf`` coefficients);
``s_k``: the sums of the ``ψ`` of ``g_0 … g_k``. For ``l_k``: ``δH^s = −(L^I_c)⁻¹(δL^I_c H^s +
δL^I_e)``, the second regression's errors ``ε_Ξ Ef^†``, through the division by ``l_0``. The
Hankel columns overlap, so ``ψ_c`` are correlated over up to ``p`` lags: ``var θ̂ = Σ_c ψ_c
Σ_τ w(τ) ψ_{c+τ}``, a HAC sum with the Bartlett kernel ``w(τ) = (1 − |τ|/2p)₊`` (positive
semi-definite: never negative; :func:`_hac_std`), for ``g`` and ``s`` times
``√(j/(j − n_z))`` (``n_z`` regressors of step I, HC1). The estimated noise ``ê = e − bᵀZ``
enters ``Ef`` shifted, ``Δ_k(c) = bᵀZ_{c+k}``, which is correlated with the future noise: a
first-order term of ``δL^I_e`` that is kept (without it the noise-model errors were 3.4 times too
small). ``benchmarks/clsubspace_calibration.py`` measures the band against a Monte-Carlo spread
(README, "Closed-loop subspace: the dynamic matrix").
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sl
from numpy.lib.stride_tricks import as_strided
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from .errors import DataError, ParameterError

FloatArray = NDArray[np.float64]

#: Hankel columns per QR chunk (bounded memory; this size measured fastest for ~200 columns)
CHUNK_COLUMNS = 2048
#: §4.1 (b): fewer Hankel columns than this many times the regressors gives a warning (seed 004
#: §5.2 has 2500 columns for 408 regressors: 6.1)
MIN_COLUMNS_PER_REGRESSOR = 5
#: §4.1 (c): a closed-loop subspace matrix L^I_c with a larger condition number is rank deficient
MAX_CONDITION = 1e10
#: §4.1 (a): the last coefficients (``|g_k|``, last tenth of ``k``) above this fraction of the
#: peak and above 2 σ: the impulse response has not settled within ``rows``
SETTLE_FRACTION = 0.05


# ---------------------------------------------------------------------------------------------
# block Hankel matrices (seed eq. 3)


def block_hankel(x: ArrayLike, rows: int, cols: int, start: int = 0) -> FloatArray:
    """The block Hankel matrix of seed 004 eq. 3 as a read-only strided view (no copy):
    ``H[k d + a, c] = x[start + k + c, a]``, ``k < rows`` block rows of ``d = x.shape[1]``
    rows each, ``cols`` columns (004_58c3dc5b85f23eba.txt, §2, eq. 3: ``Up`` is
    ``block_hankel(u, i, j)``, ``Uf`` is ``block_hankel(u, i, j, i)``).

    ``x``: ``(N,)`` or ``(N, d)``; it is made C-contiguous (a copy only if it is not)."""
    a = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2:
        raise ParameterError(f"x: expected a 1-D or 2-D array, got shape {a.shape}")
    n, d = a.shape
    if rows < 1 or cols < 1 or start < 0 or start + rows + cols - 1 > n:
        raise DataError(
            f"x: {n} samples cannot hold a Hankel matrix of {rows} block rows and {cols} "
            f"columns from sample {start} (needs {start + rows + cols - 1})"
        )
    item = a.itemsize
    view = as_strided(a[start:], shape=(rows * d, cols), strides=(item, d * item),
                      writeable=False)  # fmt: skip
    return view


def _hankel_t(x: FloatArray, rows: int, start: int, c0: int, c1: int) -> FloatArray:
    """Columns ``c0 … c1−1`` of ``block_hankel(x, rows, ·, start)`` transposed, ``(c1−c0,
    rows d)``: a strided view of the flat data (each Hankel column is a contiguous window)."""
    d = x.shape[1]
    item = x.itemsize
    base = x[start + c0 :]
    return as_strided(base, shape=(c1 - c0, rows * d), strides=(d * item, item), writeable=False)


# ---------------------------------------------------------------------------------------------
# QR (LQ) of stacked Hankel matrices, chunked


def _fill_chunk(parts: list[tuple[FloatArray, int]], rows: int, c0: int, c1: int,
                out: FloatArray) -> None:  # fmt: skip
    """``out[:c1−c0]`` (Fortran order) ← columns ``c0 … c1−1`` of ``[H_1; …; H_q]``
    transposed, ``H_k = block_hankel(x_k, rows, ·, start_k)``: column ``k d + a`` of the chunk
    is the contiguous run ``x[start + c0 + k : start + c1 + k, a]``."""
    nc = c1 - c0
    col = 0
    for x, s in parts:
        d = x.shape[1]
        for k in range(rows):
            out[:nc, col : col + d] = x[s + c0 + k : s + c1 + k]
            col += d


def _chunks(cols: int) -> Iterator[tuple[int, int]]:
    for c0 in range(0, cols, CHUNK_COLUMNS):
        yield c0, min(cols, c0 + CHUNK_COLUMNS)


def _tsqr(fill: Any, width: int, cols: int) -> FloatArray:
    """Upper ``R`` of the QR of a tall matrix given chunk by chunk (``fill(c0, c1, out)``
    writes rows ``c0 … c1−1`` into ``out``): ``R ← qr([R; chunk])`` by LAPACK ``dgeqrf`` in
    place in one Fortran-order buffer (memory bounded by :data:`CHUNK_COLUMNS`)."""
    buf = np.zeros((width + CHUNK_COLUMNS, width), order="F")
    lwork = int(lapack.dgeqrf_lwork(buf.shape[0], width)[0])
    have = 0  # rows of R at the top of buf
    for c0, c1 in _chunks(cols):
        nc = c1 - c0
        fill(c0, c1, buf[have:])
        a = buf[: have + nc] if have + nc < buf.shape[0] else buf
        qr, _, _, info = lapack.dgeqrf(a, lwork=lwork, overwrite_a=1)
        if info != 0:  # pragma: no cover - LAPACK argument errors only
            raise DataError(f"QR failed (LAPACK dgeqrf info {info})")
        k = min(width, have + nc)
        R = np.triu(qr[:k])
        buf[:k] = R
        have = k
    R = np.triu(buf[:have])
    if have < width:
        R = np.vstack([R, np.zeros((width - have, width))])
    return R


def lq_factor(parts: list[tuple[FloatArray, int]], rows: int, cols: int) -> FloatArray:
    """Lower-triangular ``L`` of the LQ factorisation ``H = L Q`` of the stacked Hankel
    matrices ``H = [H_1; …; H_q]`` (``H_k = block_hankel(x_k, rows, cols, start_k)``), by a
    chunked (tall-skinny) Householder QR of ``Hᵀ`` (004_58c3dc5b85f23eba.txt, §4.1 (d): "QR
    decomposition can be used to avoid numerical problems associated with the inversion of big
    matrices"); ``H`` is never formed whole."""
    width = sum(x.shape[1] for x, _ in parts) * rows
    R = _tsqr(lambda c0, c1, out: _fill_chunk(parts, rows, c0, c1, out), width, cols)
    return np.ascontiguousarray(R.T)


# ---------------------------------------------------------------------------------------------
# result


@dataclass(frozen=True)
class ClSubspaceResult:
    """What :func:`identify_cl_subspace` estimated (``i = rows``; ``m`` outputs, ``l`` inputs).

    ``impulse[k−1] = g_k`` (``(i, m, l)``), ``step[k−1] = s_k = Σ_{n≤k} g_n``,
    ``noise_impulse[k] = l_k`` (``(i, m, m)``, ``l_0 = I``), ``dynamic_matrix`` ``(i m, i l)``
    with block ``(a, b) = s_{a−b+1}``; ``*_std`` their standard errors; ``feedthrough = g_0``
    (``D``); ``noise``: the estimated innovations ``e_p … e_{p+j−1}`` (``(j, m)``), ``first`` the
    sample index of ``noise[0]``; ``condition``: the condition number of ``L^I_c``."""

    impulse: FloatArray
    impulse_std: FloatArray
    step: FloatArray
    step_std: FloatArray
    noise_impulse: FloatArray
    noise_std: FloatArray
    dynamic_matrix: FloatArray
    feedthrough: FloatArray
    feedthrough_std: FloatArray
    rows: int
    cols: int
    noise: FloatArray
    first: int
    condition: float
    warnings: list[str] = field(default_factory=list)

    @property
    def outputs(self) -> int:
        return int(self.impulse.shape[1])

    @property
    def inputs(self) -> int:
        return int(self.impulse.shape[2])

    def layout(self, coef: FloatArray, noise: bool = False) -> Any:
        """``coef`` (``(i, m, l)`` or ``(i, m, m)``) as JSON: a list for SISO, else a dict
        keyed ``"y1/u1"`` (``"y1/e1"`` for the noise model), one list per pair."""
        m, q = coef.shape[1], coef.shape[2]
        if m == 1 and q == 1:
            return [_num(v) for v in coef[:, 0, 0]]
        tag = "e" if noise else "u"
        return {f"y{a + 1}/{tag}{b + 1}": [_num(v) for v in coef[:, a, b]]
                for a in range(m) for b in range(q)}  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        """The JSON fields of ``clid identify --algorithm cl-subspace`` (README, "Closed-loop
        subspace: the dynamic matrix")."""
        return {
            "impulse": self.layout(self.impulse),
            "step": self.layout(self.step),
            "noise_impulse": self.layout(self.noise_impulse, noise=True),
            "feedthrough": self.layout(self.feedthrough[None]),
            "dynamic_matrix": [[_num(v) for v in row] for row in self.dynamic_matrix],
            "std": {
                "impulse": self.layout(self.impulse_std),
                "step": self.layout(self.step_std),
                "noise_impulse": self.layout(self.noise_std, noise=True),
                "feedthrough": self.layout(self.feedthrough_std[None]),
            },
            "rows": self.rows,
            "cols": self.cols,
            "outputs": self.outputs,
            "inputs": self.inputs,
            "condition": _num(self.condition),
            "warnings": list(self.warnings),
        }


def _num(v: float) -> float | None:
    """A JSON number (None for NaN/inf)."""
    f = float(v)
    return f if math.isfinite(f) else None


# ---------------------------------------------------------------------------------------------
# inputs and defaults


def _signal(name: str, x: ArrayLike) -> FloatArray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: not an array of numbers") from None
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[1] < 1:
        raise ParameterError(
            f"{name}: expected a 1-D (N,) or 2-D (N, k) array, got shape {a.shape}"
        )
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        k, c = (int(v) for v in bad[0])
        raise DataError(f"{name}: not finite ({a[k, c]!r}) at sample {k}, column {c + 1}")
    return np.ascontiguousarray(a)


def _int(name: str, v: Any, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or int(v) < lo:
        raise ParameterError(f"{name}: must be an integer >= {lo}, got {v!r}")
    return int(v)


def regressors(rows: int, m: int, l: int) -> int:
    """Rows of ``[Yp; Up; Rp; Rf]`` for ``p = rows + 1`` block rows."""
    return (rows + 1) * (3 * m + l)


def min_samples(rows: int, m: int = 1, l: int = 1) -> int:
    """Fewest samples for ``rows``: ``2p + j − 1`` with ``j`` the regressors plus the targets
    ``[Yf; Uf]`` plus one (a least-squares fit with residual degrees of freedom)."""
    p = rows + 1
    j = regressors(rows, m, l) + p * (m + l) + 1
    return 2 * p + j - 1


def default_cols(n: int, rows: int) -> int:
    """§4.1 (b): "the maximum number of columns that can be constructed with the available
    data", ``j = N − 2p + 1`` (004_58c3dc5b85f23eba.txt, §4.1)."""
    return n - 2 * (rows + 1) + 1


def rows_from_settling(settling_samples: float) -> int:
    """§4.1 (a): ``i`` such that the last impulse coefficient has decayed: the settling time
    (in samples, e.g. 98 % of an open-loop step, or of the closed loop's when the plant's is
    unknown) plus 20 % margin, at least 5 (004_58c3dc5b85f23eba.txt, §4.1 (a))."""
    if not settling_samples > 0 or not math.isfinite(settling_samples):
        raise ParameterError(f"settling_samples: must be > 0, got {settling_samples!r}")
    return max(5, math.ceil(1.2 * settling_samples))


# ---------------------------------------------------------------------------------------------
# the estimator


#: Bartlett window of the HAC sums, in units of ``p = rows + 1`` (the lags the overlapping
#: Hankel columns are correlated over): weights ``1 − |τ|/(HAC_WINDOW p)``; chosen by
#: ``benchmarks/clsubspace_calibration.py`` (1, 2, 3 and Parzen compared: README, "Closed-loop
#: subspace: the dynamic matrix")
HAC_WINDOW = 2


def _hac_std(psi: FloatArray, lags: int, scale: FloatArray | None = None) -> FloatArray:
    """``sqrt(Σ_{c,c'} ψ_c ψ_{c'} w(c − c'))`` per row of ``psi`` (``(K, J)``), the variance of
    ``Σ_c ψ_c`` when ``ψ`` is correlated over about ``lags`` columns, with the Bartlett
    (Newey–West) kernel ``w(τ) = max(0, 1 − |τ|/M)``, ``M = HAC_WINDOW · lags``. It is positive
    semi-definite, so the sum is never negative: ``Σ_{c,c'} ψ_c ψ_{c'} w(c − c') = (1/M) Σ_b
    S_b²`` with ``S_b`` the sums of ``ψ`` over the windows ``b − M < c ≤ b`` (all the windows
    that meet ``0 … J−1``, zero outside), by a cumulative sum (O(K J)); > 0 unless ``ψ ≡ 0``.
    (A truncated kernel, ``w = 1`` for ``|τ| ≤ lags``, is not: its sum was negative, the error
    clipped to 0, for a quarter of the step coefficients of the seed004-tank scenario.) With
    ``scale`` (``(J,)``) the rows are ``psi[k] * scale`` (formed a block of rows at a time)."""
    K, J = psi.shape
    M = max(1, round(HAC_WINDOW * lags))
    out = np.empty(K)
    rows = max(1, (1 << 19) // (J + 2 * M))  # a few MB per block: stays in cache
    ext = np.zeros((rows, J + 2 * M - 1))  # ext[:, M + c] = Σ_{c' ≤ c} ψ_c'
    buf = np.empty((rows, J)) if scale is not None else None
    for k0 in range(0, K, rows):
        k1 = min(K, k0 + rows)
        e = ext[: k1 - k0]
        blk = psi[k0:k1]
        if buf is not None and scale is not None:
            blk = np.multiply(blk, scale[None, :], out=buf[: k1 - k0])
        np.cumsum(blk, axis=1, out=e[:, M : M + J])
        e[:, M + J :] = e[:, M + J - 1 : M + J]
        window = e[:, M:] - e[:, : J + M - 1]  # S_b, b = 0 … J+M−2
        out[k0:k1] = np.einsum("kb,kb->k", window, window)
    return np.sqrt(out / M)


def _lstsq_right(Lmat: FloatArray, rhs: FloatArray) -> FloatArray:
    """``X`` with ``X L = rhs`` (minimum norm when ``L`` is singular: noise-free data make the
    past data ``Mp`` rank deficient)."""
    X = sl.lstsq(Lmat.T, rhs.T, cond=1e-13, check_finite=False)[0]
    return np.asarray(X.T)


def identify_cl_subspace(
    r: ArrayLike, u: ArrayLike, y: ArrayLike, rows: int, cols: int | None = None,
    *, std: bool = True,
) -> ClSubspaceResult:  # fmt: skip
    """Open-loop impulse response, step response, dynamic matrix and noise model from
    closed-loop data with setpoint excitation, with no controller knowledge
    (004_58c3dc5b85f23eba.txt, §3, §4 steps I–IV; see the module docstring for the equations).

    ``r`` ``(N, m)`` setpoints, ``u`` ``(N, l)`` inputs, ``y`` ``(N, m)`` outputs (1-D arrays:
    SISO); ``rows = i`` coefficients ``g_1 … g_i`` (Hankel matrices of ``i + 1`` block rows);
    ``cols = j`` Hankel columns (default: all the data give, §4.1 (b)); ``std=False`` skips the
    standard errors (NaN). Runs with one BLAS thread (:func:`clid_ros.core.blas.one_thread`:
    the factorisations are small and a woken BLAS worker on a busy machine costs more).

    Raises
    ------
    ParameterError
        ``rows``/``cols`` not integers ≥ 1, arrays not 1-D/2-D, ``r`` and ``y`` of different
        widths, ``l ≠ m``.
    DataError
        Non-finite samples, lengths that differ, too few samples for ``rows``/``cols``, no
        setpoint excitation, a rank-deficient ``L^I_c`` (§4.1 (c)).
    """
    from .blas import one_thread

    with one_thread():  # small dense factorisations: one BLAS thread (core/blas.py)
        return _identify(r, u, y, rows, cols, std)


def _identify(r: ArrayLike, u: ArrayLike, y: ArrayLike, rows: int, cols: int | None,
              std: bool) -> ClSubspaceResult:  # fmt: skip
    rr, uu, yy = _signal("r", r), _signal("u", u), _signal("y", y)
    i = _int("rows", rows, 1)
    if cols is not None:
        cols = _int("cols", cols, 1)
    n = rr.shape[0]
    if not (uu.shape[0] == n == yy.shape[0]):
        raise DataError(f"r, u, y: lengths differ ({n}, {uu.shape[0]}, {yy.shape[0]} samples)")
    m, l = yy.shape[1], uu.shape[1]
    if rr.shape[1] != m:
        raise ParameterError(f"r: {rr.shape[1]} setpoint column(s), y has {m} output(s)")
    if l != m:
        raise ParameterError(
            f"u: {l} input(s) for {m} output(s); cl-subspace needs as many inputs as setpoints "
            "(L^I_c square, 004_58c3dc5b85f23eba.txt eq. 38)"
        )
    p = i + 1
    nz = regressors(i, m, l)
    nt = p * (m + l)
    need = min_samples(i, m, l)
    if n < need:
        raise DataError(f"r, u, y: {n} samples are too short for rows={i} (need at least {need}: "
                        f"2(rows+1) + cols − 1 with cols > {nz + nt})")  # fmt: skip
    j = default_cols(n, i) if cols is None else cols
    if j <= nz + nt:
        raise DataError(f"cols: {j} Hankel columns are too few for rows={i} (need > {nz + nt})")
    if 2 * p + j - 1 > n:
        raise DataError(f"cols: {j} columns with rows={i} need {2 * p + j - 1} samples, the data "
                        f"have {n}")  # fmt: skip
    flat = np.flatnonzero(np.ptp(rr, axis=0) == 0.0)
    if flat.size:
        raise DataError(f"r: column {int(flat[0]) + 1} is constant: no setpoint excitation")
    notes: list[str] = []
    if j < MIN_COLUMNS_PER_REGRESSOR * nz:
        notes.append(
            f"data too short for rows={i}: {j} Hankel columns for {nz} regressors (fewer than "
            f"{MIN_COLUMNS_PER_REGRESSOR} per regressor; 004_58c3dc5b85f23eba.txt §4.1 (b)): "
            "reduce rows or record longer"
        )

    # -- step I: LQ of [Yp; Up; Rp; Rf; Yf; Uf] ------------------------------------------------
    zparts = [(yy, 0), (uu, 0), (rr, 0), (rr, p)]
    tparts = [(yy, p), (uu, p)]
    L = lq_factor(zparts + tparts, p, j)
    Lzz, Ltz = L[:nz, :nz], L[nz:, :nz]
    rf = slice(p * (2 * m + l), nz)
    Lrr = L[rf, rf]
    scale = math.sqrt(j) * float(np.max(np.std(rr, axis=0)))
    if not float(np.min(np.abs(np.diag(Lrr)))) > 1e-8 * scale:
        raise DataError("r: the future setpoints are (nearly) predictable from the past data: "
                        "no setpoint excitation the regression can use")  # fmt: skip
    # Rf coefficient (unique even when Mp is rank deficient): Θ_r L_rr = L_tr
    theta_r = sl.solve_triangular(Lrr, L[nz:, rf].T, trans="T", lower=True,
                                  check_finite=False).T  # fmt: skip
    LOc, LIc = theta_r[: p * m], theta_r[p * m :]
    sv = np.linalg.svd(LIc, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    if not cond < MAX_CONDITION:
        raise DataError(
            f"the closed-loop subspace matrix L^I_c is rank deficient (condition {cond:.3g}; "
            "004_58c3dc5b85f23eba.txt §4.1 (c)): the controller has no direct term, or decrease "
            "rows / increase cols"
        )
    # -- step III: H_i = L^O_c (L^I_c)⁻¹ -------------------------------------------------------
    W = np.linalg.inv(LIc)  # (pm × pl)
    Hi = LOc @ W

    # -- residuals (and a = Zᵀ(ZZᵀ)⁻¹ S W for the errors) in one more pass ----------------------
    theta = _lstsq_right(Lzz, Ltz)  # (nt × nz)
    SW = np.zeros((nz, p * l))
    SW[rf] = W
    bW = sl.lstsq(Lzz.T, sl.lstsq(Lzz, SW, cond=1e-13, check_finite=False)[0], cond=1e-13,
                  check_finite=False)[0] if std else None  # fmt: skip
    res = np.empty((nt, j))
    aW = np.empty((j, l)) if std else None  # a_q, q < l (the noise's a' in a later pass)
    buf = np.empty((CHUNK_COLUMNS, nz + nt), order="F")
    for c0, c1 in _chunks(j):
        _fill_chunk(zparts + tparts, p, c0, c1, buf)
        nc = c1 - c0
        Zc, Tc = buf[:nc, :nz], buf[:nc, nz:]
        res[:, c0:c1] = Tc.T - theta @ Zc.T
        if aW is not None and bW is not None:
            aW[c0:c1] = Zc @ bW[:, :l]
    resY, resU = res[: p * m], res[p * m :]

    # -- step II: the noise and L^I_e = Ξf Ef^† -------------------------------------------------
    ef = np.ascontiguousarray(resY[:m].T)  # (j × m): e_p … e_{p+j-1}
    je = j - p + 1
    yscale = float(np.linalg.norm(yy[p : p + j] - yy[p : p + j].mean(axis=0)))
    noise_free = not float(np.linalg.norm(ef)) > 1e-9 * max(yscale, 1e-300)
    XiT = resU[:, :je]  # Ξf (pl × je), a view
    nan_noise = np.full((i, m, m), math.nan)
    if noise_free:
        notes.append("the noise estimate is zero (noise-free data): the noise model is "
                     "undetermined")  # fmt: skip
        Hs0 = np.full((p * m, m), math.nan)
        noise_imp = nan_noise.copy()
        LIe = None
    else:
        Lx = _lq_ef(ef, XiT, p, je)
        pm = p * m
        LIe = sl.solve_triangular(Lx[:pm, :pm], Lx[pm:, :pm].T, trans="T", lower=True,
                                  check_finite=False).T  # fmt: skip
        # -- step IV: H^s_i = −(L^I_c)⁻¹ L^I_e ---------------------------------------------------
        Hs = -W @ LIe
        Hs0 = Hs[:, :m]
        l0inv = np.linalg.inv(Hs0[:m])
        noise_imp = (Hs0 @ l0inv).reshape(p, m, m)[:i]

    g = Hi[:, :l].reshape(p, m, l)
    step = np.cumsum(g, axis=0)
    imp_std = step_std = np.full((p, m, l), math.nan)
    noise_std = nan_noise.copy()
    if std and aW is not None:
        # ψ for g: ε_V(c) a_q(c), ε_V = ε_Y − H_i ε_U
        eV = resY  # in place (e_f is a copy): ε_V = ε_Y − H_i ε_U, (pm × j)
        for c0, c1 in _chunks(j):
            eV[:, c0:c1] -= Hi @ resU[:, c0:c1]
        dof = math.sqrt(j / (j - nz))  # residuals of nz regressors: the HC1 correction
        imp_std = np.empty((p, m, l))
        step_std = np.empty((p, m, l))
        for q in range(l):  # ψ_q(c) = ε_V(c) a_q(c)
            imp_std[:, :, q] = (dof * _hac_std(eV, p, aW[:, q])).reshape(p, m)
        ev3 = eV.reshape(p, m, j)
        np.cumsum(ev3, axis=0, out=ev3)  # s_k: the sums of the ψ of g_0 … g_k
        for q in range(l):
            step_std[:, :, q] = (dof * _hac_std(eV, p, aW[:, q])).reshape(p, m)
        if LIe is not None and bW is not None:
            noise_std = _noise_std(W, LIe, resU, ef, Hs0, p, m, je, i, zparts, Lzz,
                                   -(bW @ LIe[:, :m]))  # fmt: skip
    dyn = dynamic_matrix(step[1:])
    imp = g[1:]
    notes.extend(_settle_notes(imp, imp_std[1:], i))
    return ClSubspaceResult(
        impulse=imp, impulse_std=imp_std[1:], step=step[1:], step_std=step_std[1:],
        noise_impulse=noise_imp, noise_std=noise_std, dynamic_matrix=dyn,
        feedthrough=g[0], feedthrough_std=imp_std[0], rows=i, cols=j, noise=ef, first=p,
        condition=cond, warnings=notes,
    )  # fmt: skip


def _lq_ef(ef: FloatArray, XiT: FloatArray, p: int, je: int) -> FloatArray:
    """``L`` of the LQ of ``[Ef; Ξf]`` (``Ef``: ``p`` block rows of ``e_f``; ``Ξf = XiT``)."""
    d = ef.shape[1] * p

    def fill(c0: int, c1: int, out: FloatArray) -> None:
        _fill_chunk([(ef, 0)], p, c0, c1, out)
        out[: c1 - c0, d:] = XiT[:, c0:c1].T

    return np.ascontiguousarray(_tsqr(fill, d + XiT.shape[0], je).T)


def _ef_beta(ef: FloatArray, p: int, je: int) -> FloatArray:
    """``β' = Efᵀ (Ef Efᵀ)⁻¹ [I_m; 0]`` (``je × m``): the influence of step II's columns on the
    first block column of ``L^I_e`` (``Ef Efᵀ`` summed chunk by chunk)."""
    m = ef.shape[1]
    pm = p * m
    G = np.zeros((pm, pm))
    for c0, c1 in _chunks(je):
        Efc = np.ascontiguousarray(_hankel_t(ef, p, 0, c0, c1))  # BLAS needs a plain layout
        G += Efc.T @ Efc
    X = np.linalg.solve(G, np.eye(pm)[:, :m])
    beta = np.empty((je, m))
    for c0, c1 in _chunks(je):
        beta[c0:c1] = np.ascontiguousarray(_hankel_t(ef, p, 0, c0, c1)) @ X
    return beta


def _ef_error_weights(beta: FloatArray, zparts: list[tuple[FloatArray, int]], p: int, je: int,
                      Lzz: FloatArray, nz: int, m: int) -> FloatArray:  # fmt: skip
    """``(ZZᵀ)⁻¹ W_{q'}`` (``nz × m p``, column ``q' p + k``), so that ``h_{q'}(c)_k`` is its
    column times ``Z_c``: the error of the estimated noise ``ê = e − bᵀZ`` (``b = (ZZᵀ)⁻¹ Z εᵀ``,
    step I) enters step II's ``Ef`` shifted by ``k``, ``Δ_k(c) = bᵀ Z_{c+k}``, so
    ``δL^I_e[:, q'] ∋ L^I_e Δ β'_{q'}`` with ``(Δ β'_{q'})_{k,a} = Σ_c ε_a(c) h_{q'}(c)_k``,
    ``W_{q'}[:, k] = Σ_c β'_{q'}(c) Z_{c+k}`` (cross-correlations of ``β'`` with the data, by
    the Hankel structure; ``beta``: :func:`_ef_beta`)."""
    Wq = np.zeros((m, nz, p))
    row = 0
    for x, start in zparts:
        d = x.shape[1]
        for a in range(d):
            seg = x[start : start + je + 2 * p - 2, a]
            for q in range(m):
                corr = np.correlate(seg, beta[:, q], "valid")  # corr[τ], τ = 0 … 2p−2
                for kk in range(p):  # Hankel block kk of this part: rows row + kk d + a
                    Wq[q, row + kk * d + a] = corr[kk : kk + p]
        row += p * d
    D = Wq.transpose(1, 0, 2).reshape(nz, m * p)
    out = sl.lstsq(Lzz.T, sl.lstsq(Lzz, D, cond=1e-13, check_finite=False)[0], cond=1e-13,
                   check_finite=False)[0]  # fmt: skip
    return np.asarray(out)


def _noise_std(W: FloatArray, LIe: FloatArray, resU: FloatArray, ef: FloatArray,
               Hs0: FloatArray, p: int, m: int, je: int, i: int,
               zparts: list[tuple[FloatArray, int]], Lzz: FloatArray,
               b_p: FloatArray) -> FloatArray:  # fmt: skip
    """Standard errors of ``l_0 … l_{i−1}``: ``δH^s = −(L^I_c)⁻¹(δL^I_c H^s + δL^I_e)``, with
    ``δL^I_c H^s_{:,q} = ε_U a'_q``, ``a' = Zᵀ(ZZᵀ)⁻¹ S H^s = Z b_p`` (``b_p = −(ZZᵀ)⁻¹ S
    (L^I_c)⁻¹ L^I_e``), ``δL^I_e = ε_Ξ Ef^† + L^I_e Δ Ef^†`` (step II's residuals ``ε_Ξ = Ξf −
    L^I_e Ef``, and the error ``Δ`` of the estimated noise in ``Ef``: :func:`_ef_error_weights`),
    then ``l_k = H^s_k (H^s_0)⁻¹``: ``δl_k = (δH^s_k − l_k δH^s_0)(H^s_0)⁻¹`` (module
    docstring). One pass over the columns (chunks of :data:`CHUNK_COLUMNS`) forms ``ψ``."""
    j = resU.shape[1]
    nz = Lzz.shape[0]
    pm = p * m
    beta = _ef_beta(ef, p, je)  # (je × m)
    Dext = np.hstack([_ef_error_weights(beta, zparts, p, je, Lzz, nz, m), b_p])
    l0inv = np.linalg.inv(Hs0[:m])
    lk = (Hs0 @ l0inv).reshape(p, m, m)
    psi = np.empty((m, p, m, j))  # [q', block, out, c] of δH^s_{:, q'}
    zbuf = np.empty((CHUNK_COLUMNS, nz), order="F")
    for c0, c1 in _chunks(j):
        nc = c1 - c0
        _fill_chunk(zparts, p, c0, c1, zbuf)
        hc = zbuf[:nc] @ Dext  # (nc × (m p + m)): h_{q'}(c)_k, then a'(c)
        h, ap = hc[:, :pm].reshape(nc, m, p), hc[:, pm:]
        Uc = resU[:, c0:c1]  # ε_U = Ξf, (pl × nc)
        ne = max(0, min(c1, je) - c0)  # columns with a step II regression
        if ne:
            Efc = np.ascontiguousarray(_hankel_t(ef, p, 0, c0, c0 + ne))
            eXc = Uc[:, :ne] - LIe @ Efc.T  # ε_Ξ
        for q in range(m):
            inner = Uc * ap[:, q][None, :]
            if ne:
                inner[:, :ne] += eXc * beta[c0 : c0 + ne, q][None, :]
            v = h[:, q, :, None] * ef[c0:c1, None, :]  # (nc, p, m): ε_a(c) h_q(c)_k
            inner += LIe @ v.reshape(nc, pm).T
            psi[q][:, :, c0:c1] = (-(W @ inner)).reshape(p, m, nc)
    # δl_k[:, q] = Σ_q'' (ψ_q''[k] − l_k ψ_q''[0]) l0inv[q'', q]
    psi0 = psi[:, 0].copy()  # (q'', m, j)
    for b in range(m):
        psi -= lk[None, :, :, b, None] * psi0[:, None, b, None, :]
    if m == 1:
        psi *= l0inv[0, 0]
        psi_l = psi
    else:
        psi_l = np.tensordot(l0inv, psi, axes=([0], [0]))
    sd = _hac_std(psi_l[:, :i].reshape(-1, j), p).reshape(m, i, m).transpose(1, 2, 0)
    sd[0] = 0.0  # l_0 = I by the normalisation: no error (ψ of block 0 is round-off)
    return sd


def dynamic_matrix(step: ArrayLike) -> FloatArray:
    """The DMC dynamic matrix of step coefficients ``s_1 … s_n`` (``(n, m, l)`` or ``(n,)``):
    the ``(n m) × (n l)`` lower block-triangular Toeplitz matrix with block ``(a, b) =
    s_{a−b+1}`` for ``a ≥ b`` (Cutler & Ramaker; 004_58c3dc5b85f23eba.txt eq. 39 with ``s_0 =
    0``; the ``G`` of :class:`clid_ros.core.controllers.DMC`)."""
    s = np.asarray(step, dtype=float)
    if s.ndim == 1:
        s = s[:, None, None]
    n, m, l = s.shape
    out = np.zeros((n * m, n * l))
    for a in range(n):
        for b in range(a + 1):
            out[a * m : (a + 1) * m, b * l : (b + 1) * l] = s[a - b]
    return out


def significant(imp: FloatArray, imp_std: FloatArray) -> NDArray[np.bool_]:
    """Per ``k``: some ``|g_k|`` above :data:`SETTLE_FRACTION` of the peak and above 3 of its
    standard errors (NaN errors: the first test alone)."""
    peak = float(np.max(np.abs(imp)))
    a = np.abs(imp)
    band = 3 * np.nan_to_num(imp_std, nan=0.0)
    return np.asarray(np.any((a > SETTLE_FRACTION * peak) & (a > band), axis=(1, 2)))


def _settle_notes(imp: FloatArray, imp_std: FloatArray, i: int) -> list[str]:
    """§4.1 (a): a warning when a coefficient of the last tenth is :func:`significant`."""
    k = max(1, i // 10)
    if bool(np.any(significant(imp, imp_std)[-k:])):
        return [f"the impulse response has not settled within rows={i} (a coefficient of the "
                f"last tenth exceeds {SETTLE_FRACTION:.0%} of the peak and 3 standard errors; "
                "004_58c3dc5b85f23eba.txt §4.1 (a)): increase rows"]  # fmt: skip
    return []


# ---------------------------------------------------------------------------------------------
# validation without the controller

#: the fit is computed on this last fraction of the samples
FIT_FRACTION = 0.25


def validate_cl_subspace(
    res: ClSubspaceResult, u: ArrayLike, y: ArrayLike, *, max_lag: int | None = None
) -> dict[str, Any]:
    """Checks a user can run without the controller:

    - *whiteness of the noise estimate* ``e_f`` (step II): per noise channel, the project's
      uncorrelation statistic (:func:`clid_ros.core.validation.uncorrelation_test` of ``e`` with
      itself, Landau, 001_d05c7d16d2c69aac.txt, "« Uncorrelation » Test") ``RN(τ) = R(τ)/R(0)``,
      ``τ = 1 … max_lag`` (default ``min(rows, 20)``), pass when ``max |RN| ≤ 2.17/√N``
      (practical 0.15);
    - *fit of the deterministic part* on the last :data:`FIT_FRACTION` of the samples: the
      predictor ``ŷ(t) = Σ_{k=0..i} g_k u(t−k)`` (the identified impulse response, the noise
      model not used), ``fit = 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` % per output. Under feedback
      ``y − ŷ`` is the disturbance ``H e`` (plus the truncation of ``g`` at ``i``), so the fit
      measures the noise level as much as the model; compare it with the same predictor of a
      reference model."""
    from .validation import RN_FACTOR, RN_PRACTICAL, uncorrelation_test

    uu, yy = _signal("u", u), _signal("y", y)
    e = res.noise
    lag = max_lag or min(res.rows, 20)
    ne = e.shape[0]
    bound = RN_FACTOR / math.sqrt(ne)
    rn = []
    for c in range(e.shape[1]):
        ec = e[:, c] - e[:, c].mean()
        rn.append(uncorrelation_test(ec, ec, lag)[1:])
    rn_max = [float(np.max(np.abs(v))) if np.all(np.isfinite(v)) else math.nan for v in rn]
    g = np.concatenate([res.feedthrough[None], res.impulse])  # g_0 … g_i
    n = yy.shape[0]
    start = max(g.shape[0] - 1, n - max(int(FIT_FRACTION * n), 1))
    yhat = np.zeros((n - start, yy.shape[1]))
    for k in range(g.shape[0]):
        yhat += uu[start - k : n - k] @ g[k].T
    yv = yy[start:]
    fit = []
    for c in range(yy.shape[1]):
        den = float(np.linalg.norm(yv[:, c] - yv[:, c].mean()))
        num = float(np.linalg.norm(yv[:, c] - yhat[:, c]))
        fit.append(100.0 * (1.0 - num / den) if den > 0 else math.nan)
    single = yy.shape[1] == 1
    white = all(v <= bound for v in rn_max)
    return {
        "whiteness": {
            "statistic": "RN(tau) = R(tau)/R(0) of the noise estimate e_f (seed 004 eq. 32)",
            "lags": lag, "samples": ne,
            "rn_max": _num(rn_max[0]) if single else {f"e{c + 1}": _num(v)
                                                    for c, v in enumerate(rn_max)},
            "rn": [_num(v) for v in rn[0]] if single else {f"e{c + 1}": [_num(x) for x in v]
                                                           for c, v in enumerate(rn)},
            "rn_threshold": bound, "rn_practical_threshold": RN_PRACTICAL,
            "passed": white,
            "passed_practical": all(v <= RN_PRACTICAL for v in rn_max),
        },
        "fit": {
            "predictor": "deterministic part only: y_hat(t) = sum_{k=0..i} g_k u(t-k)",
            "samples": int(n - start), "first_sample": int(start),
            "fit_percent": _num(fit[0]) if single else {f"y{c + 1}": _num(v)
                                                        for c, v in enumerate(fit)},
        },
    }  # fmt: skip


def auto_rows(r: ArrayLike, u: ArrayLike, y: ArrayLike, cols: int | None = None,
              first: int = 10) -> tuple[int, str]:  # fmt: skip
    """§4.1 (a) as a default: ``rows`` doubled from ``first`` until
    :func:`rows_from_settling` of the last :func:`significant` coefficient ``k`` fits in it
    (``1.2 k ≤ rows``), or the data allow no more (fewer than
    :data:`MIN_COLUMNS_PER_REGRESSOR` columns per regressor); then ``rows = 1.2 k`` (capped).
    Returns ``(rows, how it was chosen)``."""
    yy = _signal("y", y)
    n, m = yy.shape
    i = first

    def fits(k: int) -> bool:
        j = default_cols(n, k) if cols is None else cols
        return j >= MIN_COLUMNS_PER_REGRESSOR * regressors(k, m, m) and 2 * (k + 1) + j - 1 <= n

    if not fits(i):
        raise DataError(
            f"r, u, y: {n} samples are too few to choose rows (need rows >= {first} with "
            f"{MIN_COLUMNS_PER_REGRESSOR} columns per regressor); give rows"
        )
    while True:
        res = identify_cl_subspace(r, u, y, i, cols, std=True)
        big = np.flatnonzero(significant(res.impulse, res.impulse_std))
        settle = int(big[-1]) + 1 if big.size else 1
        settled = rows_from_settling(settle) <= i
        if settled or not fits(2 * i):
            break
        i *= 2
    rows = min(i, rows_from_settling(settle))
    how = (f"§4.1 (a): impulse response significant (above {SETTLE_FRACTION:.0%} of its peak "
           f"and 3 standard errors) up to k = "
           f"{settle} (rows tried up to {i}{'' if settled else ', not settled: data too short'});"
           f" rows = 1.2 × {settle}")  # fmt: skip
    return rows, how


def cl_subspace_summary(
    r: ArrayLike, u: ArrayLike, y: ArrayLike, rows: int | None = None, cols: int | None = None
) -> tuple[ClSubspaceResult, dict[str, Any]]:
    """The one JSON of a cl-subspace identification, for ``clid identify --algorithm cl-subspace
    --json`` and ``clid report``'s ``cl_subspace``: ``rows`` (None: :func:`auto_rows`, seed 004
    §4.1 (a)), :func:`identify_cl_subspace`, then ``algorithm``, ``samples``,
    :meth:`ClSubspaceResult.as_dict`, ``rows_rule`` (how ``rows`` was chosen) and ``validation``
    (:func:`validate_cl_subspace`; None without a noise estimate). Returns the result too."""
    rows_rule = "--rows"
    if rows is None:
        rows, rows_rule = auto_rows(r, u, y, cols)
    res = identify_cl_subspace(r, u, y, rows, cols)
    out: dict[str, Any] = {"algorithm": "cl-subspace", "samples": len(_signal("y", y)),
                           **res.as_dict(), "rows_rule": rows_rule}  # fmt: skip
    out["validation"] = validate_cl_subspace(res, u, y) if res.noise.size else None
    return res, out
