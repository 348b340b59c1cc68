"""Multivariable plants, a MIMO DMC and the closed loops of Kadali & Huang (seed 004, issue 14).

Source: Kadali & Huang, 004_58c3dc5b85f23eba.txt, §5.1 "Univariate System", §5.2 "Multivariate
System", §6 "Identification of the Dynamic Matrix: Practical Application on a Pilot-Scale Plant".

Signals (``m`` outputs, ``l`` inputs, ``p`` noise channels; the setpoint has size ``m``)::

    x(t+1) = A x(t) + B u(t) + Bw w(t)
    y(t)   = C x(t) + D u(t) + Dw w(t),        w(t) = diag(σ) ε(t),  ε white, unit variance.

One plant class, :class:`MimoPlant`, holds this discrete state space; it is built from

* a discrete innovation form ``(A, B, C, D, K)`` (:meth:`MimoPlant.innovation`: ``Bw = K``,
  ``Dw = I``, ``w = e`` the innovation; 004_58c3dc5b85f23eba.txt, §2 eq. 1 and §5.1), or
* a continuous transfer matrix with dead times (:meth:`MimoPlant.transfer_matrix`): every element
  ``e^{-θs} N(s)/D(s)`` (``first_order(K, τ, θ)`` = ``K e^{-θs}/(τ s + 1)``) is sampled exactly
  under a zero-order hold by the project's SISO :func:`~clid_ros.core.plants.zoh_discretize`
  (whole samples of delay as ``q⁻ˡ``, the fractional part by the two-integral ZOH formula), then
  realised as a discrete state space; the elements are stacked block-diagonally. A noise transfer
  matrix (m × p, sampled the same way: ``w`` held over the sample) filters the noise; without one
  the noise is white on each output (``Dw = I``).

Timing (the project's, :mod:`clid_ros.core.plants`, extended to a direct term ``D``): at sample
``t`` the plant gives ``y0(t) = C x(t) + Dw w(t)`` (:meth:`MimoPlant.free_output`), the
controller computes ``u(t)`` from ``y(t) = y0(t) + D u(t)`` — an algebraic loop when both have a
direct term, solved exactly by :func:`simulate_loop` for a linear controller, as Simulink does
for seed §5.1 — and :meth:`MimoPlant.advance` applies ``u(t)`` and returns ``y(t)``.

Truth (what the closed-loop subspace method estimates; 004_58c3dc5b85f23eba.txt, §3, the first
block column of the lower block-triangular Toeplitz ``H_i`` and ``H^s_i``), index ``k = 0..n-1``:

* impulse (Markov) coefficients ``g_0 = D``, ``g_k = C A^{k-1} B`` — array ``(n, m, l)``;
* step coefficients ``s_k = Σ_{j=0..k} g_j`` — array ``(n, m, l)`` (``s_0 = D``);
* noise impulse ``l_0 = Dw``, ``l_k = C A^{k-1} Bw`` — array ``(n, m, p)``, for the unit-variance
  ``ε`` scaled by ``σ`` (``y = Σ g_k u(t-k) + Σ l_k σ ε(t-k)``).

The DMC of :class:`MimoDMC` takes the step coefficients ``s_1 … s_N`` as an array ``(N, m, l)``
(row ``k-1`` = ``s_k``): :func:`dmc_step_model` cuts them from a plant, and an identified dynamic
matrix plugs in the same way (``dmc.model_source: identified``, issue 14).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .dmcmatrices import dmc_matrices
from .errors import ParameterError

if TYPE_CHECKING:  # scipy.signal is imported where a plant is built (keeps `clid` start-up light)
    from .controllers import Controller

FloatArray = NDArray[np.float64]

#: The seed 004 scenarios of :func:`build_seed004` (``clid simulate --scenario NAME``).
SEED004_SCENARIOS: tuple[str, ...] = ("seed004-siso", "seed004-column", "seed004-tank")


# --------------------------------------------------------------------------------------------
# checks
# --------------------------------------------------------------------------------------------


def _matrix(name: str, value: ArrayLike, shape: tuple[int | None, int | None]) -> FloatArray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a matrix of numbers, got {value!r}") from exc
    if a.ndim == 1 and shape[1] == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2:
        raise ParameterError(f"{name} must be a 2-D matrix, got shape {a.shape}")
    for axis, want in enumerate(shape):
        if want is not None and a.shape[axis] != want:
            raise ParameterError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ParameterError(f"{name} must be finite")
    return a


def _positive_int(name: str, value: Any, lo: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < lo:
        raise ParameterError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _positive(name: str, value: Any, *, strict: bool = True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or v < 0.0 or (strict and v == 0.0):
        raise ParameterError(
            f"{name} must be finite and {'>' if strict else '>='} 0, got {value!r}"
        )
    return v


def _weights(name: str, value: Any, size: int, *, strict: bool) -> FloatArray:
    try:
        w = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number or {size} numbers, got {value!r}") from exc
    if w.size == 1:
        w = np.full(size, float(w[0]))
    if w.size != size:
        raise ParameterError(f"{name} must be a number or {size} numbers, got {w.size}")
    if not np.all(np.isfinite(w)) or np.any(w < 0.0) or (strict and np.any(w == 0.0)):
        raise ParameterError(
            f"{name} must be finite and {'>' if strict else '>='} 0, got {value!r}"
        )
    return w


def _signal(name: str, value: ArrayLike, width: int, rows: int | None = None) -> FloatArray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be an array of numbers, got {value!r}") from exc
    if a.ndim == 1 and width == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2 or a.shape[1] != width or (rows is not None and a.shape[0] != rows):
        want = f"({'N' if rows is None else rows}, {width})"
        raise ParameterError(f"{name} must have shape {want}, got {a.shape}")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        raise ParameterError(f"{name} must be finite, got {a[tuple(bad[0])]!r} at row {bad[0][0]}")
    return a


def _vector(name: str, value: ArrayLike, size: int) -> FloatArray:
    try:
        v = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be {size} numbers, got {value!r}") from exc
    if v.size != size:
        raise ParameterError(f"{name} must hold {size} values, got {v.size}")
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be finite, got {v.tolist()}")
    return v


# --------------------------------------------------------------------------------------------
# elements of a continuous transfer matrix
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Element:
    """One continuous element ``e^{-θs} num(s)/den(s)`` (descending powers of ``s``)."""

    num: tuple[float, ...]
    den: tuple[float, ...]
    dead_time: float = 0.0


def first_order(gain: float, tau: float, dead_time: float = 0.0) -> Element:
    """``K e^{-θs}/(τ s + 1)``; ``τ = 0`` is the static gain ``K e^{-θs}``."""
    k = float(gain)
    t = _positive("tau", tau, strict=False)
    th = _positive("dead_time", dead_time, strict=False)
    if not math.isfinite(k):
        raise ParameterError(f"gain must be finite, got {gain!r}")
    return Element((k,), (t, 1.0) if t > 0.0 else (1.0,), th)


def _as_element(name: str, value: Any) -> Element | None:
    """An :class:`Element`, a ``(K, τ, θ)`` triple or ``None``/``0`` (no coupling)."""
    if value is None or (isinstance(value, int | float) and value == 0):
        return None
    if isinstance(value, Element):
        return value
    if isinstance(value, Sequence) and len(value) == 3 and not isinstance(value, str):
        try:
            return first_order(*value)
        except ParameterError as exc:
            raise ParameterError(f"{name}: {exc}") from exc
    raise ParameterError(
        f"{name} must be an Element, a (K, tau, theta) triple or None, got {value!r}"
    )


def element_zoh(element: Element, sample_time: float) -> tuple[FloatArray, FloatArray]:
    """ZOH sampling of one element: ``(B, A)`` in ``q⁻¹`` (``B`` holds the delay zeros).

    Exactly :func:`clid_ros.core.plants.zoh_discretize` (the SISO one): ``θ = l·T + θ'``, whole
    samples as ``q⁻ˡ``, the fractional ``θ'`` by the two ZOH integrals ``Γ0``, ``Γ1``. For
    ``K e^{-θs}/(τ s + 1)`` with ``a = e^{-T/τ}``: ``θ' = 0`` gives ``B = q⁻ˡ K(1 − a) q⁻¹``;
    ``θ' > 0`` gives ``B = q⁻ˡ K[(1 − e^{-(T−θ')/τ}) q⁻¹ + (e^{-(T−θ')/τ} − a) q⁻²]``,
    ``A = 1 − a q⁻¹``.
    """
    from scipy.signal import BadCoefficients

    from .plants import zoh_discretize

    with warnings.catch_warnings():  # scipy's tf2ss flags a gain below 1e-14 as "badly conditioned"
        warnings.simplefilter("ignore", BadCoefficients)
        return zoh_discretize(list(element.num), list(element.den), sample_time, element.dead_time)


def _poly_ss(B: FloatArray, A: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """A discrete state space ``(a, b, c, d)`` of ``B(q⁻¹)/A(q⁻¹)`` (controllable canonical).

    With both padded to length ``n + 1`` the ratio is ``B(z)/A(z)`` in descending powers of ``z``,
    which ``scipy.signal.tf2ss`` realises.
    """
    from scipy.signal import BadCoefficients, tf2ss

    n = max(A.size, B.size) - 1
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), float(B[0] / A[0])
    with warnings.catch_warnings():  # B[0] = 0 (a delay) is not a badly conditioned numerator
        warnings.simplefilter("ignore", BadCoefficients)
        a, b, c, d = tf2ss(np.pad(B, (0, n + 1 - B.size)), np.pad(A, (0, n + 1 - A.size)))
    return (
        np.asarray(a, dtype=float),
        np.asarray(b, dtype=float).reshape(n, 1),
        np.asarray(c, dtype=float).reshape(1, n),
        float(np.asarray(d).reshape(-1)[0]),
    )


# --------------------------------------------------------------------------------------------
# the plant
# --------------------------------------------------------------------------------------------


class MimoPlant:
    """``x(t+1) = A x + B u + Bw w``, ``y = C x + D u + Dw w``, ``w = diag(σ) ε`` (module doc).

    Stepping: :meth:`free_output` (draws ``ε(t)``, returns ``y0(t) = C x + Dw w``) then
    :meth:`advance` (applies ``u(t)``, returns ``y(t) = y0 + D u(t)``, moves to ``t+1``). Block:
    :meth:`simulate` runs ``N`` samples from rest, one ``lfilter`` per (output, input) and
    (output, noise) element — an independent computation of the same numbers (tested against
    stepping from rest to 1e-10). ``ε`` is ``numpy.random.default_rng(seed).standard_normal``,
    ``p`` values per sample (channel 0 first), the same stream for stepping and for the block.
    """

    def __init__(
        self,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        D: ArrayLike | None = None,
        *,
        Bw: ArrayLike | None = None,
        Dw: ArrayLike | None = None,
        sigma: float | ArrayLike = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
        elements: tuple[list[list[tuple[FloatArray, FloatArray]]], ...] | None = None,
    ) -> None:
        self.A = _matrix("A", A, (None, None))
        n = self.A.shape[0]
        if self.A.shape != (n, n):
            raise ParameterError(f"A must be square, got shape {self.A.shape}")
        self.B = _matrix("B", B, (n, None)) if n else np.zeros((0, np.array(B).shape[-1]))
        self.C = _matrix("C", C, (None, n)) if n else np.zeros((np.array(C).shape[0], 0))
        m, l = self.C.shape[0], self.B.shape[1]
        if m < 1 or l < 1:
            raise ParameterError(f"the plant needs >= 1 output and >= 1 input, got m={m}, l={l}")
        self.D = np.zeros((m, l)) if D is None else _matrix("D", D, (m, l))
        self.Dw = np.eye(m) if Dw is None else _matrix("Dw", Dw, (m, None))
        p = self.Dw.shape[1]
        self.Bw = np.zeros((n, p)) if Bw is None else _matrix("Bw", Bw, (n, p))
        self.sigma = _weights("sigma", sigma, p, strict=False)
        self.sample_time = _positive("sample_time", sample_time)
        from .plants import NoiseSource

        self.noise = NoiseSource(seed, channels=p)
        self._elements = elements
        self._x = np.zeros(n)
        self._w: FloatArray | None = None
        self._t = 0

    # ---- constructors --------------------------------------------------------------------------

    @classmethod
    def innovation(
        cls,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike,
        D: ArrayLike | None,
        K: ArrayLike,
        *,
        sigma: float = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
    ) -> MimoPlant:
        """Innovation form ``x(t+1) = A x + B u + K e``, ``y = C x + D u + e``, ``e = σ ε``
        (004_58c3dc5b85f23eba.txt, §2 eq. 1)."""
        a = _matrix("A", A, (None, None))
        k = _matrix("K", K, (a.shape[0], None))
        c = _matrix("C", C, (None, a.shape[0]))
        if k.shape[1] != c.shape[0]:
            raise ParameterError(f"K must have shape ({a.shape[0]}, {c.shape[0]}), got {k.shape}")
        return cls(
            a, B, c, D, Bw=k, Dw=np.eye(c.shape[0]), sigma=sigma, seed=seed, sample_time=sample_time
        )

    @classmethod
    def transfer_matrix(
        cls,
        elements: Sequence[Sequence[Any]],
        sample_time: float,
        *,
        noise: Sequence[Sequence[Any]] | None = None,
        sigma: float | ArrayLike = 0.0,
        seed: int = 0,
    ) -> MimoPlant:
        """ZOH-sampled continuous transfer matrix ``G(s)`` (m × l) with output noise
        ``H(s) w`` (m × p; ``None``: white noise on each output, ``H = I``).

        Each element is an :class:`Element`, a ``(K, τ, θ)`` triple (``K e^{-θs}/(τ s + 1)``) or
        ``None`` (no coupling); each is sampled by :func:`element_zoh` and realised by its own
        states (the realisation is not minimal across a row; the transfer is exact).
        """
        h = _positive("sample_time", sample_time)
        g_polys = _sample_matrix("elements", elements, h)
        m, l = len(g_polys), len(g_polys[0])
        w_polys = (
            [
                [(np.array([1.0 if i == k else 0.0]), np.array([1.0])) for k in range(m)]
                for i in range(m)
            ]
            if noise is None
            else _sample_matrix("noise", noise, h)
        )
        if len(w_polys) != m:
            raise ParameterError(f"noise must have {m} rows (one per output), got {len(w_polys)}")
        p = len(w_polys[0])
        blocks: list[tuple[FloatArray, FloatArray, FloatArray, int, int, float, bool]] = []
        for polys, width, is_noise in ((g_polys, l, False), (w_polys, p, True)):
            for i in range(m):
                for j in range(width):
                    bb, aa = polys[i][j]
                    a, b, c, d = _poly_ss(bb, aa)
                    blocks.append((a, b, c, i, j, d, is_noise))
        n = sum(b[0].shape[0] for b in blocks)
        A = np.zeros((n, n))
        B = np.zeros((n, l))
        Bw = np.zeros((n, p))
        C = np.zeros((m, n))
        D = np.zeros((m, l))
        Dw = np.zeros((m, p))
        k0 = 0
        for a, b, c, i, j, d, is_noise in blocks:
            k1 = k0 + a.shape[0]
            A[k0:k1, k0:k1] = a
            (Bw if is_noise else B)[k0:k1, j] = b[:, 0]
            C[i, k0:k1] = c[0]
            (Dw if is_noise else D)[i, j] += d
            k0 = k1
        return cls(
            A,
            B,
            C,
            D,
            Bw=Bw,
            Dw=Dw,
            sigma=sigma,
            seed=seed,
            sample_time=h,
            elements=(g_polys, w_polys),
        )

    # ---- sizes ---------------------------------------------------------------------------------

    @property
    def n_outputs(self) -> int:
        return int(self.C.shape[0])

    @property
    def n_inputs(self) -> int:
        return int(self.B.shape[1])

    @property
    def n_noise(self) -> int:
        return int(self.Dw.shape[1])

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    @property
    def t(self) -> int:
        return self._t

    # ---- stepping ------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to rest at sample 0, noise stream rewound to the seed."""
        self._x = np.zeros(self.order)
        self._w = None
        self._t = 0
        self.noise.reset()

    def free_output(self, eps: ArrayLike | None = None) -> FloatArray:
        """``y0(t) = C x(t) + Dw w(t)``: the output before the direct term ``D u(t)``.

        ``eps`` is the unit-variance noise row ``ε(t)`` (``p`` values); ``None`` draws it."""
        if self._w is not None:
            from .plants import PlantCallOrderError

            raise PlantCallOrderError(f"free_output() called twice for sample {self._t}: advance")
        e = self.noise.draw() if eps is None else _vector("eps", eps, self.n_noise)
        self._w = self.sigma * e
        return np.asarray(self.C @ self._x + self.Dw @ self._w, dtype=float)

    def advance(self, u: ArrayLike) -> FloatArray:
        """Apply ``u(t)``, return ``y(t) = y0(t) + D u(t)`` and move to sample ``t + 1``."""
        if self._w is None:
            from .plants import PlantCallOrderError

            raise PlantCallOrderError(f"advance() before free_output() at sample {self._t}")
        uu = _vector("u", u, self.n_inputs)
        y = self.C @ self._x + self.Dw @ self._w + self.D @ uu
        self._x = self.A @ self._x + self.B @ uu + self.Bw @ self._w
        self._w = None
        self._t += 1
        return np.asarray(y, dtype=float)

    # ---- block ---------------------------------------------------------------------------------

    def element_polys(self) -> tuple[list[list[tuple[FloatArray, FloatArray]]], ...]:
        """``(B_ij, A_ij)`` in ``q⁻¹`` of every input and noise element (ZOH polynomials of a
        transfer matrix; ``scipy.signal.ss2tf`` of a state space)."""
        if self._elements is None:
            from scipy.signal import BadCoefficients, ss2tf

            out = []
            for BB, DD in ((self.B, self.D), (self.Bw, self.Dw)):
                rows: list[list[tuple[FloatArray, FloatArray]]] = [
                    [] for _ in range(self.n_outputs)
                ]
                for j in range(BB.shape[1]):
                    if self.order == 0:
                        for i in range(self.n_outputs):
                            rows[i].append((np.array([DD[i, j]]), np.array([1.0])))
                        continue
                    with warnings.catch_warnings():  # a zero numerator is exact here
                        warnings.simplefilter("ignore", BadCoefficients)
                        num, den = ss2tf(self.A, BB, self.C, DD, input=j)
                    for i in range(self.n_outputs):
                        rows[i].append((np.asarray(num[i], float), np.asarray(den, float)))
                out.append(rows)
            self._elements = (out[0], out[1])
        return self._elements

    def simulate(self, u: ArrayLike, eps: ArrayLike | None = None) -> FloatArray:
        """Open-loop block run from rest: ``y(0 … N-1)`` (N × m) for ``u`` (N × l).

        ``eps`` (N × p) is the unit-variance noise; ``None`` takes the first N rows of the
        seed's stream (what stepping from :meth:`reset` draws). The stepping state is untouched.
        """
        from scipy.signal import lfilter

        uu = _signal("u", u, self.n_inputs)
        n = uu.shape[0]
        if eps is None:
            from .plants import NoiseSource

            ee = NoiseSource(self.noise.seed, channels=self.n_noise).draw_block(n)
        else:
            ee = _signal("eps", eps, self.n_noise, rows=n)
        w = ee * self.sigma
        g_polys, w_polys = self.element_polys()
        y = np.zeros((n, self.n_outputs))
        for i in range(self.n_outputs):
            for j in range(self.n_inputs):
                b, a = g_polys[i][j]
                y[:, i] += lfilter(b, a, uu[:, j])
            for k in range(self.n_noise):
                b, a = w_polys[i][k]
                y[:, i] += lfilter(b, a, w[:, k])
        return y

    # ---- truth ---------------------------------------------------------------------------------

    def _markov(self, BB: FloatArray, DD: FloatArray, n: int) -> FloatArray:
        out = np.zeros((n, self.n_outputs, BB.shape[1]))
        if n:
            out[0] = DD
        x = BB.copy()
        for k in range(1, n):
            out[k] = self.C @ x  # C A^{k-1} B
            x = self.A @ x
        return out

    def impulse(self, n: int) -> FloatArray:
        """``g_0 = D``, ``g_k = C A^{k-1} B``, ``k = 0..n-1``: shape ``(n, m, l)``."""
        return self._markov(self.B, self.D, _positive_int("n", n))

    def step(self, n: int) -> FloatArray:
        """``s_k = Σ_{j=0..k} g_j``, ``k = 0..n-1``: shape ``(n, m, l)``."""
        return np.cumsum(self.impulse(n), axis=0)

    def noise_impulse(self, n: int) -> FloatArray:
        """``l_0 = Dw``, ``l_k = C A^{k-1} Bw``: shape ``(n, m, p)`` (for ``ε``, times ``σ``)."""
        return self._markov(self.Bw, self.Dw, _positive_int("n", n))

    def dc_gain(self) -> FloatArray:
        """``G(1) = C (I − A)⁻¹ B + D`` (m × l)."""
        return np.asarray(
            self.C @ np.linalg.solve(np.eye(self.order) - self.A, self.B) + self.D, dtype=float
        )


def _sample_matrix(
    name: str, rows: Sequence[Sequence[Any]], h: float
) -> list[list[tuple[FloatArray, FloatArray]]]:
    if isinstance(rows, str) or not isinstance(rows, Sequence) or not rows:
        raise ParameterError(f"{name} must be a non-empty list of rows, got {rows!r}")
    width = None
    out = []
    for i, row in enumerate(rows):
        if isinstance(row, str) or not isinstance(row, Sequence) or not row:
            raise ParameterError(f"{name}[{i}] must be a non-empty row, got {row!r}")
        if width is None:
            width = len(row)
        if len(row) != width:
            raise ParameterError(f"{name}: row {i} has {len(row)} elements, row 0 has {width}")
        polys = []
        for j, value in enumerate(row):
            el = _as_element(f"{name}[{i}][{j}]", value)
            none = el is None or not any(el.num)  # no coupling, or a zero gain
            polys.append((np.zeros(1), np.ones(1)) if none or el is None else element_zoh(el, h))
        out.append(polys)
    return out


def dmc_step_model(plant: MimoPlant, n: int) -> FloatArray:
    """The DMC model ``s_1 … s_n`` of a plant: ``plant.step(n + 1)[1:]``, shape ``(n, m, l)``."""
    return plant.step(_positive_int("n", n) + 1)[1:]


# --------------------------------------------------------------------------------------------
# setpoint excitation
# --------------------------------------------------------------------------------------------


def rbs_setpoints(
    samples: int,
    channels: int,
    *,
    amplitude: float = 1.0,
    registers: int = 10,
    divider: int = 1,
    offset: float | ArrayLike = 0.0,
) -> FloatArray:
    """``channels`` binary setpoints ``offset + amplitude·(±1)``, shape ``(samples, channels)``.

    Each channel is the project's maximum-length PRBS (:class:`~clid_ros.core.excitation.Prbs`,
    ``registers``, each bit held ``divider`` samples), channel ``c`` started ``c·⌊N_b/channels⌋``
    bits into the sequence (``N_b = 2**registers − 1``). A circularly shifted m-sequence is
    uncorrelated with the original (autocorrelation ``−1/N_b`` off lag 0) for lags below the
    shift, so the setpoints excite the outputs independently. 004_58c3dc5b85f23eba.txt §5 uses
    "a designed RBS signal of magnitude 1"; the PRBS is our realisation of it.
    """
    from .excitation import Prbs

    n = _positive_int("samples", samples, lo=0)
    c = _positive_int("channels", channels)
    off_in: Any = [offset] * c if np.ndim(offset) == 0 else offset
    off = _vector("offset", off_in, c)
    out = np.zeros((n, c))
    for k in range(c):
        sig = Prbs(registers=registers, divider=divider, amplitude=amplitude, offset=float(off[k]))
        shift = k * ((2**sig.registers - 1) // c) * sig.divider
        sig.seek(shift)
        out[:, k] = sig.generate(n)
    return out


# --------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------


class MimoController(ABC):
    """A controller of the MIMO loop: ``u(t)`` (l) from ``y(t)`` (m) and ``r(t)`` (m).

    :meth:`peek` is the answer without a state change (the loop solves an algebraic loop with
    it); :meth:`step` is the answer with the state moved to the next sample."""

    n_measured: int
    n_inputs: int

    @abstractmethod
    def peek(self, y: FloatArray, r: FloatArray) -> FloatArray: ...

    @abstractmethod
    def step(self, y: FloatArray, r: FloatArray) -> FloatArray: ...

    @abstractmethod
    def reset(self) -> None: ...


class SisoLoopController(MimoController):
    """A project SISO controller (:class:`~clid_ros.core.controllers.Controller`: ``PID``,
    ``DMC``, ``RSTController``) in the MIMO loop, plus a constant input bias ``u_bias``
    (``u = u_bias + C(r, y)``: the operating-point input of a nonlinear plant)."""

    def __init__(self, controller: Controller, u_bias: float = 0.0) -> None:
        self.controller = controller
        self.u_bias = float(u_bias)
        self.n_measured = 1
        self.n_inputs = 1

    def peek(self, y: FloatArray, r: FloatArray) -> FloatArray:
        return np.array(
            [self.u_bias + copy.deepcopy(self.controller).step(float(y[0]), float(r[0]))]
        )

    def step(self, y: FloatArray, r: FloatArray) -> FloatArray:
        return np.array([self.u_bias + self.controller.step(float(y[0]), float(r[0]))])

    def reset(self) -> None:
        self.controller.reset()


def seed_pid(kp: float, ki: float, kd: float, sample_time: float) -> Controller:
    """``kp + ki/s + kd s`` as the project's :class:`~clid_ros.core.controllers.PID`: backward
    Euler in the integral and an unfiltered backward-difference derivative (``tf = 0``)::

        u(t) = kp e(t) + I(t),  I(t) = I(t-1) + ki T e(t),  + kd (e(t) − e(t-1))/T

    i.e. ``R = T = kp Δ + ki T + (kd/T) Δ²``, ``S = Δ`` (pidforms ``control_toolbox_legacy``).
    004_58c3dc5b85f23eba.txt: §5.1 "0.1 + 0.08/s + 0.08s", §6 "2.5 + 0.05/s + s".
    """
    from .controllers import PID

    return PID(kp=kp, ki=ki, kd=kd, tf=0.0, sample_time=sample_time)


class MimoDMC(MimoController):
    """Unconstrained multivariable DMC (Cutler & Ramaker; 004_58c3dc5b85f23eba.txt §1, refs 3, 4).

    Model: step coefficients ``S_1 … S_N`` (m × l each; the array ``(N, m, l)``, row ``k-1`` =
    ``S_k``), ``S_k = S_N`` for ``k ≥ N``. The cost ``J`` with ``Γ = diag(gamma)`` (m) and
    ``Λ = diag(lam)`` (l) — squared weights, the convention of the project's SISO
    :class:`~clid_ros.core.controllers.DMC` (Morari & Ricker's toolbox), so the brief's
    ``(AᵀA + Λ I)⁻¹Aᵀ`` is this with ``Λ_brief = lam²``, ``gamma = 1`` — the free response
    ``ŷ_free = 1⊗y(t) + M δ``, the (P·m × M·l) dynamic matrix ``G`` (the seed's ``𝒜``), ``H`` and
    the gain ``K`` (its first ``l`` rows) are those of
    :func:`clid_ros.core.dmcmatrices.dmc_matrices`, the one builder, shared with the SISO DMC
    (constructor and :meth:`replace_model`). The law is ``Δu(t) = K (1⊗r(t) − ŷ_free)``, only
    ``Δu(t)`` applied (receding horizon). Because ``ŷ_free`` starts from the measured ``y(t)``, a
    constant output disturbance or a model gain error leaves no steady-state offset (the law has
    integral action). For ``m = l = 1`` this is the project's DMC operation for operation (the
    same builder; tested bit for bit). As there, the model starts at ``S_1`` (``S_0 = D`` is taken
    as 0: a plant without direct term, like every DMC plant here).
    """

    def __init__(
        self,
        step_model: ArrayLike,
        *,
        p: int,
        m: int,
        gamma: float | ArrayLike = 1.0,
        lam: float | ArrayLike = 0.0,
    ) -> None:
        self.p = _positive_int("p", p)
        self.m = _positive_int("m", m)
        if self.m > self.p:
            raise ParameterError(f"m (control horizon) must be <= p, got m={self.m}, p={self.p}")
        s = self._check_model(step_model)
        self.n_measured, self.n_inputs = s.shape[1], s.shape[2]
        self.gamma = _weights("gamma", gamma, self.n_measured, strict=True)
        self.lam = _weights("lam", lam, self.n_inputs, strict=False)
        self._set_model(s)
        self.u_prev = np.zeros(self.n_inputs)
        self.du_hist = np.zeros((s.shape[0] - 1) * self.n_inputs)  # [Δu(t-1), Δu(t-2), …]

    def _check_model(self, step_model: ArrayLike) -> FloatArray:
        try:
            s = np.array(step_model, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(
                f"step_model must be an array (N, m, l), got {step_model!r}"
            ) from exc
        if s.ndim == 1:
            s = s.reshape(-1, 1, 1)
        if s.ndim != 3 or s.shape[0] < 1:
            raise ParameterError(f"step_model must have shape (N, m, l), got {s.shape}")
        if not np.all(np.isfinite(s)):
            raise ParameterError("step_model must be finite")
        if self.p > s.shape[0]:
            raise ParameterError(
                f"step_model must hold N >= p coefficients, got N={s.shape[0]}, p={self.p}"
            )
        return s

    def _set_model(self, s: FloatArray) -> None:
        mats = dmc_matrices(s, self.p, self.m, self.gamma, self.lam)
        self.step_model = s
        self.G = mats.G
        self.M = mats.M
        self.K = mats.K

    def replace_model(self, step_model: ArrayLike) -> None:
        """Take a new step model (same m × l) between two samples, without a bump.

        The state — ``u(t-1)`` and the past moves ``Δu(t-i)`` — is the loop's own, whatever the
        model, so it is kept (cut or zero-extended to the new ``N − 1``); the next ``u(t)`` moves
        from ``u(t-1)`` by the new law's first move only. This is the switch of
        ``dmc.model_source: identified`` (issue 14): the same model again changes nothing."""
        s = self._check_model(step_model)
        if s.shape[1:] != (self.n_measured, self.n_inputs):
            raise ParameterError(
                f"step_model must be (N, {self.n_measured}, {self.n_inputs}) like the current "
                f"one, got {s.shape}"
            )
        self._set_model(s)
        keep = np.zeros((s.shape[0] - 1) * self.n_inputs)
        n = min(keep.size, self.du_hist.size)
        keep[:n] = self.du_hist[:n]
        self.du_hist = keep

    def reset(self) -> None:
        self.u_prev[:] = 0.0
        self.du_hist[:] = 0.0

    def free_response(self, y: FloatArray) -> FloatArray:
        """``ŷ_free(t+j|t)``, ``j = 1..P``, stacked (P·m)."""
        return np.asarray(np.tile(y, self.p) + self.M @ self.du_hist, dtype=float)

    def peek(self, y: FloatArray, r: FloatArray) -> FloatArray:
        yv = _vector("y", y, self.n_measured)
        rv = _vector("r", r, self.n_measured)
        err = np.tile(rv, self.p) - self.free_response(yv)
        return np.asarray(self.u_prev + self.K @ err, dtype=float)

    def step(self, y: FloatArray, r: FloatArray) -> FloatArray:
        u = self.peek(y, r)
        nu = self.n_inputs
        h = self.du_hist
        if h.size:
            h[nu:] = h[:-nu]
            h[:nu] = u - self.u_prev
        self.u_prev = u.copy()
        return u


# --------------------------------------------------------------------------------------------
# the closed loop
# --------------------------------------------------------------------------------------------


@dataclass
class MimoLoop:
    """A simulated closed loop: ``t`` (N), ``r`` (N × m), ``u`` (N × l), ``y`` (N × m), and the
    truth of its (linear or linearised) plant, ``n`` coefficients each (module docstring):
    ``impulse`` ``(n, m, l)``, ``step`` ``(n, m, l)``, ``noise_impulse`` ``(n, m, p)`` with
    ``noise_sigma`` (p)."""

    name: str
    t: FloatArray
    r: FloatArray
    u: FloatArray
    y: FloatArray
    impulse: FloatArray
    step: FloatArray
    noise_impulse: FloatArray
    noise_sigma: FloatArray
    sample_time: float
    info: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.t.size)


def _feedthrough(controller: MimoController, y0: FloatArray, r: FloatArray) -> FloatArray:
    """``J = ∂u/∂y`` of a linear controller at its current state (columns from ``peek``)."""
    base = controller.peek(y0, r)
    cols = []
    for j in range(y0.size):
        yj = y0.copy()
        yj[j] += 1.0
        cols.append(controller.peek(yj, r) - base)
    return np.array(cols).T.reshape(base.size, y0.size)


def simulate_loop(
    plant: MimoPlant,
    controller: MimoController,
    r: ArrayLike,
    *,
    eps: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Run the loop over the setpoints ``r`` (N × m) from the plant's current state: ``(u, y)``.

    Per sample: ``y0 = plant.free_output()``; if ``D = 0``, ``u = controller.step(y0, r)``;
    otherwise the algebraic loop ``u = 𝒞(r, y0 + D u)`` of a linear controller (affine in ``y``
    with ``J = ∂u/∂y``, found once by :meth:`MimoController.peek`) is solved exactly,
    ``u = (I − J D)⁻¹ 𝒞(r, y0)``, and the controller is stepped with ``y = y0 + D u``. Then
    ``y = plant.advance(u)``. ``eps`` (N × p): the unit-variance noise rows (``None``: drawn).
    """
    rr = _signal("r", r, plant.n_outputs)
    if controller.n_measured != plant.n_outputs or controller.n_inputs != plant.n_inputs:
        raise ParameterError(
            f"controller is {controller.n_inputs}x{controller.n_measured} (inputs x outputs), the "
            f"plant {plant.n_inputs}x{plant.n_outputs}"
        )
    n = rr.shape[0]
    ee = None if eps is None else _signal("eps", eps, plant.n_noise, rows=n)
    u = np.zeros((n, plant.n_inputs))
    y = np.zeros((n, plant.n_outputs))
    direct = bool(np.any(plant.D != 0.0))
    solve: FloatArray = np.eye(plant.n_inputs)
    for k in range(n):
        y0 = plant.free_output(None if ee is None else ee[k])
        if direct:
            if k == 0:
                J = _feedthrough(controller, y0, rr[k])
                solve = np.asarray(np.linalg.inv(np.eye(plant.n_inputs) - J @ plant.D), dtype=float)
            uk = solve @ controller.peek(y0, rr[k])
            uk = controller.step(y0 + plant.D @ uk, rr[k])
        else:
            uk = controller.step(y0, rr[k])
        u[k] = uk
        y[k] = plant.advance(uk)
    return u, y


def _times(n: int, h: float) -> FloatArray:
    return np.arange(n, dtype=np.float64) * np.float64(h)


def _loop(
    name: str,
    plant: MimoPlant,
    controller: MimoController,
    r: FloatArray,
    rows: int,
    info: dict[str, Any],
) -> MimoLoop:
    u, y = simulate_loop(plant, controller, r)
    n = r.shape[0]
    return MimoLoop(
        name,
        _times(n, plant.sample_time),
        r,
        u,
        y,
        plant.impulse(rows),
        plant.step(rows),
        plant.noise_impulse(rows),
        plant.sigma.copy(),
        plant.sample_time,
        info,
    )


# --------------------------------------------------------------------------------------------
# seed 004 §5.1: the univariate system
# --------------------------------------------------------------------------------------------

#: 004_58c3dc5b85f23eba.txt §5.1 (Van Overschee & De Moor's example, its ref. 29), read from the
#: garbled extraction as ``x(k+1) = A x + B u + K e``, ``y = C x + D u + e``: the rows
#: "0.6 0.6 0 1.6161 / -0.6 0.6 0 -0.3481 / 0 0 0.7 2.6319" are ``[A | B]``, the column
#: "-1.1472 -1.5204 ... -3.1993" is ``K``, "[-0.4373, -0.5046, 0.0936]" is ``C``, "[-0.7759]" is
#: ``D`` (the number next to ``u_k``). Poles 0.6 ± 0.6j, 0.7; DC gain 0.7533.
SEED004_SISO = {
    "A": [[0.6, 0.6, 0.0], [-0.6, 0.6, 0.0], [0.0, 0.0, 0.7]],
    "B": [[1.6161], [-0.3481], [2.6319]],
    "C": [[-0.4373, -0.5046, 0.0936]],
    "D": [[-0.7759]],
    "K": [[-1.1472], [-1.5204], [-3.1993]],
}

#: 004_58c3dc5b85f23eba.txt §5.2 (from the MATLAB MPC toolbox help: the Wood–Berry column with a
#: disturbance column), read from the extraction as (K, τ, θ) of ``K e^{-θs}/(τ s + 1)``:
#: ``y1 = 12.8e^{-s}/(16.7s+1) u1 − 18.9e^{-3s}/(21.0s+1) u2 + 3.8e^{-8s}/(14.9s+1) w``,
#: ``y2 = 6.6e^{-7s}/(10.9s+1) u1 − 19.4e^{-3s}/(14.4s+1) u2 + 4.9e^{-3s}/(13.2s+1) w``.
#: The disturbance dead times are the seed's 8 and 3 (the toolbox's are 8.1 and 3.4).
SEED004_COLUMN = {
    "G": [[(12.8, 16.7, 1.0), (-18.9, 21.0, 3.0)], [(6.6, 10.9, 7.0), (-19.4, 14.4, 3.0)]],
    "H": [[(3.8, 14.9, 8.0)], [(4.9, 13.2, 3.0)]],
}


def seed004_siso_plant(sigma: float = 0.1, seed: int = 0) -> MimoPlant:
    """§5.1's innovation-form plant (:data:`SEED004_SISO`), ``e`` white with std ``sigma``,
    sample time 1 (the seed's model is discrete and gives none)."""
    s = SEED004_SISO
    return MimoPlant.innovation(s["A"], s["B"], s["C"], s["D"], s["K"], sigma=sigma, seed=seed)


def seed004_siso(
    seed: int = 0,
    *,
    rows: int = 30,
    cols: int = 2000,
    samples: int | None = None,
    sigma: float = 0.1,
    divider: int = 5,
) -> MimoLoop:
    """004_58c3dc5b85f23eba.txt §5.1: the 3-state plant under the PID ``0.1 + 0.08/s + 0.08s``
    (:func:`seed_pid`, T = 1), RBS setpoint of magnitude 1 (PRBS, 11 registers, ``divider`` 5),
    white innovation of std 0.1, ``N = 2 i + j + 1`` samples (what
    :func:`~clid_ros.core.clsubspace.identify_cl_subspace` needs for ``i`` rows and ``j``
    columns; i = 30, j = 2000: 2061).
    ``D ≠ 0`` and the PID's direct term make an algebraic loop, solved exactly
    (:func:`simulate_loop`); the loop is stable (closed-loop poles |z| ≤ 0.941)."""
    n = (
        2 * _positive_int("rows", rows) + _positive_int("cols", cols) + 1
        if samples is None
        else samples
    )
    n = _positive_int("samples", n, lo=10)
    plant = seed004_siso_plant(sigma=sigma, seed=seed)
    ctrl = SisoLoopController(seed_pid(0.1, 0.08, 0.08, plant.sample_time))
    r = rbs_setpoints(n, 1, amplitude=1.0, registers=11, divider=divider)
    info = {"pid": "0.1 + 0.08/s + 0.08s", "sigma": sigma, "rows": rows, "cols": cols}
    return _loop("seed004-siso", plant, ctrl, r, rows, info)


# --------------------------------------------------------------------------------------------
# seed 004 §5.2: the multivariable distillation column
# --------------------------------------------------------------------------------------------

#: the column's DMC (our tuning: the seed says "a state-space-based MPC controller"): prediction
#: horizon 30 samples (60 time units), control horizon 5, model horizon 60 samples (120 time
#: units, beyond the settling time), Γ = 1, Λ = 3 on both inputs (squared weights).
COLUMN_DMC: dict[str, Any] = {"p": 30, "m": 5, "n": 60, "gamma": 1.0, "lam": 3.0}


def seed004_column_plant(sigma: float = 0.1, seed: int = 0, sample_time: float = 2.0) -> MimoPlant:
    """§5.2's 2 × 2 column (:data:`SEED004_COLUMN`) with the disturbance column driven by one white
    ``w`` of std ``sigma``, ZOH at T = 2 (dead times 1, 3, 7, 3 → 0.5, 1.5, 3.5, 1.5 samples)."""
    c = SEED004_COLUMN
    return MimoPlant.transfer_matrix(c["G"], sample_time, noise=c["H"], sigma=sigma, seed=seed)


def seed004_column(
    seed: int = 0,
    *,
    rows: int = 50,
    cols: int = 2500,
    samples: int | None = None,
    sigma: float = 0.1,
    divider: int = 10,
) -> MimoLoop:
    """004_58c3dc5b85f23eba.txt §5.2: the column under the unconstrained MIMO DMC
    (:data:`COLUMN_DMC`, model = the true step coefficients), RBS setpoints of magnitude 1
    (PRBS, 10 registers, ``divider`` 10, channel 2 shifted half a period), ``w`` of std 0.1,
    ``N = 2 i + j + 1`` samples (i = 50, j = 2500: 2601)."""
    n = (
        2 * _positive_int("rows", rows) + _positive_int("cols", cols) + 1
        if samples is None
        else samples
    )
    n = _positive_int("samples", n, lo=10)
    plant = seed004_column_plant(sigma=sigma, seed=seed)
    d = COLUMN_DMC
    dmc = MimoDMC(dmc_step_model(plant, d["n"]), p=d["p"], m=d["m"], gamma=d["gamma"], lam=d["lam"])
    r = rbs_setpoints(n, 2, amplitude=1.0, registers=10, divider=divider)
    info = {"dmc": dict(d), "sigma": sigma, "rows": rows, "cols": cols}
    return _loop("seed004-column", plant, dmc, r, rows, info)


# --------------------------------------------------------------------------------------------
# seed 004 §6: the pilot-scale level tank (simulated)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TankParams:
    """The simulated tank of 004_58c3dc5b85f23eba.txt §6 (our numbers: the seed gives none).

    ``area · dh/dt = u + d − c √h`` (inlet flow ``u``, outlet valve fixed, outflow ``c√h``;
    ``d`` the unmeasured inlet-head disturbance as an inlet-flow change). Linearised at ``h0``:
    ``u0 = c √h0``, gain ``K = 2 √h0 / c`` (level per flow), time constant ``τ = 2 area √h0 / c``.
    Defaults: ``h0 = 25`` cm, ``c = 10`` → ``u0 = 50``, ``K = 1``; ``area = 40`` → ``τ = 40`` s;
    T = 1 s; ``d`` is AR(1) ``d(t) = 0.95 d(t−1) + σ_d ε_d(t)``, σ_d = 0.2, held over the
    sample; the level is measured with white noise σ_y = 0.02 cm. RK4 with 10 sub-steps per
    sample (``h`` clipped at 0 under the root).
    """

    h0: float = 25.0
    c: float = 10.0
    area: float = 40.0
    sample_time: float = 1.0
    sigma_d: float = 0.2
    pole_d: float = 0.95
    sigma_y: float = 0.02
    substeps: int = 10

    @property
    def u0(self) -> float:
        return self.c * math.sqrt(self.h0)

    @property
    def gain(self) -> float:
        return 2.0 * math.sqrt(self.h0) / self.c

    @property
    def tau(self) -> float:
        return 2.0 * self.area * math.sqrt(self.h0) / self.c

    def check(self) -> TankParams:
        for name in ("h0", "c", "area", "sample_time"):
            _positive(name, getattr(self, name))
        _positive("sigma_d", self.sigma_d, strict=False)
        _positive("sigma_y", self.sigma_y, strict=False)
        if not 0.0 <= self.pole_d < 1.0:
            raise ParameterError(f"pole_d must be in [0, 1), got {self.pole_d!r}")
        _positive_int("substeps", self.substeps)
        return self


class LevelTank:
    """The nonlinear tank of :class:`TankParams`, started at rest at ``h0`` with ``u0``."""

    def __init__(self, params: TankParams | None = None, seed: int = 0) -> None:
        from .plants import NoiseSource

        self.params = (params or TankParams()).check()
        self.noise = NoiseSource(seed, channels=2)  # [ε_d, ε_y] per sample
        self.h = self.params.h0
        self.d = 0.0

    def _rate(self, h: float, q: float) -> float:
        p = self.params
        return (q - p.c * math.sqrt(max(h, 0.0))) / p.area

    def measure(self) -> float:
        """``y(t) = h(t) + σ_y ε_y(t)``; draws ``[ε_d(t), ε_y(t)]``, updates ``d(t)``."""
        p = self.params
        e = self.noise.draw()
        self.d = p.pole_d * self.d + p.sigma_d * float(e[0])
        return self.h + p.sigma_y * float(e[1])

    def advance(self, u: float) -> None:
        """Integrate over one sample with ``u + d`` held (RK4, ``substeps``)."""
        p = self.params
        q = float(u) + self.d
        dt = p.sample_time / p.substeps
        h = self.h
        for _ in range(p.substeps):
            k1 = self._rate(h, q)
            k2 = self._rate(h + 0.5 * dt * k1, q)
            k3 = self._rate(h + 0.5 * dt * k2, q)
            k4 = self._rate(h + dt * k3, q)
            h = max(h + dt * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0, 0.0)
        self.h = h


def tank_linear_plant(params: TankParams | None = None) -> MimoPlant:
    """The linearisation ``K/(τ s + 1)`` at ``h0`` (ZOH), with the two noise channels
    ``[ε_d, ε_y]``: ``d`` (AR(1)) through ``K/(τ s + 1)`` and white ``σ_y`` on the level."""
    p = (params or TankParams()).check()
    a = math.exp(-p.sample_time / p.tau)
    b = p.gain * (1.0 - a)
    # states: [level deviation x, disturbance d]; d(t) = pole d(t-1) + σ_d ε_d(t) enters at t
    A = [[a, b * p.pole_d], [0.0, p.pole_d]]
    return MimoPlant(
        A,
        [[b], [0.0]],
        [[1.0, 0.0]],
        [[0.0]],
        Bw=[[b, 0.0], [1.0, 0.0]],
        Dw=[[0.0, 1.0]],
        sigma=[p.sigma_d, p.sigma_y],
        sample_time=p.sample_time,
    )


def tank_step_test(
    n: int = 200,
    du: float = 2.5,
    params: TankParams | None = None,
    *,
    noise: bool = False,
    seed: int = 0,
) -> FloatArray:
    """Open-loop step test of the simulated tank: from rest at ``h0``, ``u = u0 + du`` from
    sample 0; returns ``s_k = (y(k) − h0)/du``, ``k = 0..n-1`` (``s_0 = 0``), the step
    coefficients to compare a closed-loop estimate with (004_58c3dc5b85f23eba.txt §6 compares
    with an open-loop identification). ``noise=False``: no disturbance, no measurement noise."""
    p = (params or TankParams()).check()
    if not noise:
        p = dataclasses.replace(p, sigma_d=0.0, sigma_y=0.0)
    dv = float(du)
    if not math.isfinite(dv) or dv == 0.0:
        raise ParameterError(f"du must be finite and != 0, got {du!r}")
    tank = LevelTank(p, seed=seed)
    out = np.zeros(_positive_int("n", n))
    for k in range(out.size):
        out[k] = (tank.measure() - p.h0) / dv
        tank.advance(p.u0 + dv)
    return out


def seed004_tank(
    seed: int = 0,
    *,
    rows: int = 200,
    cols: int = 1500,
    samples: int | None = None,
    params: TankParams | None = None,
    amplitude: float = 2.0,
    divider: int = 20,
) -> MimoLoop:
    """004_58c3dc5b85f23eba.txt §6 (simulated): the level tank under the PID
    ``2.5 + 0.05/s + s`` (:func:`seed_pid`, T = 1 s, acting around ``u0``), RBS setpoint
    changes ``h0 ± amplitude`` (PRBS, 8 registers, ``divider`` 20), ``N = 2 i + j + 1`` (the seed's
    i = 200, j = 1500: 1901). ``y`` and ``r`` are absolute levels, ``u`` the absolute inflow;
    the truth is that of the linearisation (:func:`tank_linear_plant`)."""
    p = (params or TankParams()).check()
    n = (
        2 * _positive_int("rows", rows) + _positive_int("cols", cols) + 1
        if samples is None
        else samples
    )
    n = _positive_int("samples", n, lo=10)
    tank = LevelTank(p, seed=seed)
    pid = seed_pid(2.5, 0.05, 1.0, p.sample_time)
    r = rbs_setpoints(n, 1, amplitude=amplitude, registers=8, divider=divider, offset=p.h0)
    u = np.zeros((n, 1))
    y = np.zeros((n, 1))
    for k in range(n):
        y[k, 0] = tank.measure()
        u[k, 0] = p.u0 + pid.step(y[k, 0], r[k, 0])
        tank.advance(u[k, 0])
    lin = tank_linear_plant(p)
    info = {
        "pid": "2.5 + 0.05/s + s",
        "h0": p.h0,
        "u0": p.u0,
        "gain": p.gain,
        "tau": p.tau,
        "rows": rows,
        "cols": cols,
    }
    return MimoLoop(
        "seed004-tank",
        _times(n, p.sample_time),
        r,
        u,
        y,
        lin.impulse(rows),
        lin.step(rows),
        lin.noise_impulse(rows),
        lin.sigma.copy(),
        p.sample_time,
        info,
    )


def build_seed004(name: str, seed: int = 0, samples: int | None = None) -> MimoLoop:
    """The scenario ``name`` of :data:`SEED004_SCENARIOS` with its defaults."""
    makers: dict[str, Callable[..., MimoLoop]] = {
        "seed004-siso": seed004_siso,
        "seed004-column": seed004_column,
        "seed004-tank": seed004_tank,
    }
    if name not in makers:
        raise ParameterError(f"unknown seed 004 scenario {name!r}; known: {list(makers)}")
    return makers[name](seed, samples=samples)


# --------------------------------------------------------------------------------------------
# DMC on a setpoint step (issue 14: "IAE within 10 % … starting from a model 50 % off")
# --------------------------------------------------------------------------------------------


def scaled_first_order(
    elements: Sequence[Sequence[Any]], gain: float = 1.5, tau: float = 1.5
) -> list[list[Element | None]]:
    """A ``(K, τ, θ)`` matrix with every gain × ``gain`` and time constant × ``tau`` (dead times
    kept): "a model 50 % off" is ``gain = tau = 1.5`` (or 0.5)."""
    out: list[list[Element | None]] = []
    for i, row in enumerate(elements):
        out.append([])
        for j, value in enumerate(row):
            el = _as_element(f"elements[{i}][{j}]", value)
            if el is None:
                out[-1].append(None)
                continue
            if len(el.num) != 1 or len(el.den) > 2:
                raise ParameterError(f"elements[{i}][{j}] is not first order: {el}")
            t = el.den[0] if len(el.den) == 2 else 0.0
            out[-1].append(first_order(el.num[0] * gain, t * tau, el.dead_time))
    return out


def dmc_setpoint_step(
    plant: MimoPlant,
    step_model: ArrayLike,
    *,
    setpoint: ArrayLike,
    samples: int,
    p: int,
    m: int,
    gamma: float | ArrayLike = 1.0,
    lam: float | ArrayLike = 0.0,
) -> tuple[float, FloatArray, FloatArray]:
    """A :class:`MimoDMC` with ``step_model`` (``(N, m, l)``: the true one, one 50 % off, or an
    identified one) on ``plant`` from rest, setpoint step to ``setpoint`` (m) at sample 0:
    returns ``(IAE, u, y)`` with ``IAE = T Σ_t Σ_i |r_i − y_i(t)|`` over ``samples``."""
    plant.reset()
    n = _positive_int("samples", samples)
    r = np.tile(_vector("setpoint", setpoint, plant.n_outputs), (n, 1))
    dmc = MimoDMC(step_model, p=p, m=m, gamma=gamma, lam=lam)
    u, y = simulate_loop(plant, dmc, r)
    return float(plant.sample_time * np.abs(r - y).sum()), u, y


def column_dmc_iae(
    step_model: ArrayLike | None = None,
    *,
    setpoint: ArrayLike = (1.0, 0.0),
    samples: int = 100,
    settings: Mapping[str, Any] | None = None,
) -> float:
    """IAE of the column's DMC (:data:`COLUMN_DMC`, noise-free plant) on a setpoint step;
    ``step_model=None`` is the true step model. The one call for the identified leg."""
    d = {**COLUMN_DMC, **(settings or {})}
    plant = seed004_column_plant(sigma=0.0)
    model = dmc_step_model(plant, d["n"]) if step_model is None else step_model
    iae, _, _ = dmc_setpoint_step(
        plant,
        model,
        setpoint=setpoint,
        samples=samples,
        p=d["p"],
        m=d["m"],
        gamma=d["gamma"],
        lam=d["lam"],
    )
    return iae
