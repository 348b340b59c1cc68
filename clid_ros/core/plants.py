"""Plant simulators: discrete Box–Jenkins plants with input/output noise, and exact ZOH sampling.

The discrete plant (q⁻¹ polynomials as in :mod:`clid_ros.core.poly`) is

    y(t) = B(q⁻¹)/A(q⁻¹) · [u(t) + σ_u·w_u(t)]  +  σ·C(q⁻¹)/D(q⁻¹) · e(t)

with ``e`` and ``w_u`` independent unit-variance white Gaussian sequences. Special cases:

* ARMAX, Landau's data-generation plant (001_d05c7d16d2c69aac.txt, "File SIMUBF", "Plant model for
  data generation"): ``D = A``, so that ``A y(t) = B u(t) + σ C e(t)`` exactly (``B`` is the full
  numerator ``q⁻ᵈ B'``; with ``σ_u > 0`` the input noise adds ``σ_u B w_u(t)``).
* Output error: ``C = D = 1``, white measurement noise. With ``σ_u > 0`` this is Rivera's plant
  ``y(t) = p(q)(u(t) + n1(t)) + n2(t)`` with white input and output disturbances
  (000_fd42851cc57276d6.txt, "ITCLI", the fifth-order plant).
* Box–Jenkins: ``B/F`` for the plant and ``C/D`` for the noise.

Timing of a sampled loop (the whole project uses it): at sample ``t`` the plant first produces
``y(t)`` — it depends on ``u(t-1), u(t-2), …`` (``B[0] == 0``, at least one sample of delay) and on
the noise at ``t`` — then the controller computes ``u(t)``, then the plant advances with ``u(t)``::

    y = plant.output()      # y(t)
    u = controller(y)       # u(t)
    plant.advance(u)        # t -> t + 1

Noise draw order (fixed, documented, tested): every sample draws the vector ``[e(t), w_u(t)]``
(two ``standard_normal`` values, ``e(t)`` first) from the plant's :class:`NoiseSource`,
*always*, whatever ``σ`` and ``σ_u`` are, so a seed fixes the same ``e`` sequence whether or not
input noise is switched on. Both values of sample ``t`` are drawn in
:meth:`DiscretePlant.output`; ``w_u(t)`` is held until :meth:`DiscretePlant.advance` adds it to
``u(t)``. The batch :meth:`DiscretePlant.simulate` draws an ``(N, 2)`` block, which for
numpy's ``Generator`` is the same stream as ``N`` per-sample draws, so stepping and batch give
the same numbers.

Continuous plants with dead time ``e^{-τs} N(s)/D(s)`` are sampled exactly under a zero-order hold
by :func:`zoh_discretize` (Åström & Wittenmark, *Computer-Controlled Systems*, ch. 2, sampling of
systems with a time delay); Rivera's ``e^{-0.1s}/(s+1)`` at ``T = 0.1`` (000_fd42851cc57276d6.txt,
"Example 1") gives ``B = [0, 0, 1 - e^{-0.1}]``, ``A = [1, -e^{-0.1}]``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm
from scipy.signal import cont2discrete, tf2ss

from .errors import ClidError, ModelError, ParameterError
from .lti import StreamFilter
from .poly import TransferFunction, as_poly, check_monic
from .poly import dc_gain as dc_gain  # re-exported: the one implementation lives in poly
from .poly import step_response as step_response

FloatArray = NDArray[np.float64]

#: Noise channels drawn per sample by :class:`DiscretePlant`, in this order.
NOISE_CHANNELS: tuple[str, str] = ("e", "w_u")

#: A dead time within ``DEAD_TIME_RTOL · T`` of a multiple of ``T`` is taken as that multiple.
DEAD_TIME_RTOL = 1e-9


class PlantCallOrderError(ClidError, RuntimeError):
    """``output()`` and ``advance()`` called out of turn (each sample is output, then advance)."""


# --------------------------------------------------------------------------------------------
# settings checks
# --------------------------------------------------------------------------------------------


def _check_sigma(value: float, name: str) -> float:
    try:
        s = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(s) or s < 0.0:
        raise ParameterError(f"{name} must be finite and >= 0, got {value!r}")
    return s


def _check_sample_time(value: float, name: str = "sample_time") -> float:
    try:
        h = float(value)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(h) or h <= 0.0:
        raise ParameterError(f"{name} must be finite and > 0, got {value!r}")
    return h


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


# --------------------------------------------------------------------------------------------
# noise
# --------------------------------------------------------------------------------------------


class NoiseSource:
    """Reproducible white Gaussian noise: ``channels`` unit-variance values per sample.

    Draws come from ``numpy.random.default_rng(seed).standard_normal``: sample ``k`` is row ``k`` of
    ``default_rng(seed).standard_normal((N, channels))`` (channel 0 first), whether drawn one sample
    at a time with :meth:`draw` or in blocks with :meth:`draw_block` (numpy's ``Generator`` produces
    the same stream for ``N`` single draws as for one draw of ``N``).
    """

    def __init__(self, seed: int, channels: int = 1) -> None:
        self.seed = _check_seed(seed)
        if isinstance(channels, bool) or not isinstance(channels, int | np.integer) or channels < 1:
            raise ParameterError(f"channels must be an integer >= 1, got {channels!r}")
        self.channels = int(channels)
        self._rng = np.random.default_rng(self.seed)
        self.count = 0
        """Samples drawn since construction or the last :meth:`reset`."""

    def draw(self) -> FloatArray:
        """The ``channels`` values of the next sample, shape ``(channels,)``."""
        self.count += 1
        return np.asarray(self._rng.standard_normal(self.channels), dtype=float)

    def draw_block(self, n: int) -> FloatArray:
        """The next ``n`` samples, shape ``(n, channels)``: the numbers of ``n`` draw() calls."""
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
            raise ParameterError(f"n must be an integer >= 0, got {n!r}")
        self.count += int(n)
        return np.asarray(self._rng.standard_normal((int(n), self.channels)), dtype=float)

    def reset(self) -> None:
        """Rewind to the first sample of ``seed``."""
        self._rng = np.random.default_rng(self.seed)
        self.count = 0

    @property
    def state(self) -> dict[str, Any]:
        """Generator state and sample count (a copy), to checkpoint and later restore the stream."""
        return {"bit_generator": copy.deepcopy(self._rng.bit_generator.state), "count": self.count}

    @state.setter
    def state(self, value: Mapping[str, Any]) -> None:
        try:
            self._rng.bit_generator.state = copy.deepcopy(dict(value["bit_generator"]))
            self.count = int(value["count"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ParameterError(f"state: not a NoiseSource state: {exc}") from exc


# --------------------------------------------------------------------------------------------
# discrete plant
# --------------------------------------------------------------------------------------------


class DiscretePlant:
    """``y(t) = (B/A)[u(t) + σ_u w_u(t)] + σ (C/D) e(t)``, stepped or simulated in batch.

    ``A`` is monic and ``B`` is the full numerator with ``B[0] == 0`` (``y(t)`` depends on
    ``u(t-1)`` and earlier); ``C`` and ``D`` are monic. ``A`` and ``D`` may be unstable (plants with
    integrators, 001_d05c7d16d2c69aac.txt "Appendix"). The state starts at rest (all past inputs and
    noises zero). See the module docstring for the per-sample timing and the noise draw order
    ``[e(t), w_u(t)]``.

    Stepping (:meth:`output` then :meth:`advance`) and the batch :meth:`simulate` share the state,
    so they can be mixed and chunked: the numbers are those of one ``lfilter`` pass over the
    whole record (tested to 1e-12).
    """

    def __init__(
        self,
        B: ArrayLike,
        A: ArrayLike,
        *,
        C: ArrayLike = (1.0,),
        D: ArrayLike = (1.0,),
        sigma: float = 0.0,
        sigma_u: float = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
    ) -> None:
        self.A = check_monic(A, "A")
        b = as_poly(B, "B")
        if b[0] != 0.0:
            raise ModelError(
                "B[0] must be 0: the plant must have at least one sample of delay "
                f"(got B = {b.tolist()})"
            )
        self.B = b
        self.C = check_monic(C, "C")
        self.D = check_monic(D, "D")
        self.sigma = _check_sigma(sigma, "sigma")
        self.sigma_u = _check_sigma(sigma_u, "sigma_u")
        self.sample_time = _check_sample_time(sample_time)
        self.noise = NoiseSource(seed, channels=len(NOISE_CHANNELS))
        self._g = StreamFilter(self.B, self.A, name="plant B/A")
        self._h = StreamFilter(self.C, self.D, name="noise C/D")
        self._t = 0
        self._pending_wu: float | None = None

    # ---- named constructors ------------------------------------------------------------------

    @classmethod
    def armax(
        cls,
        A: ArrayLike,
        B: ArrayLike,
        C: ArrayLike = (1.0,),
        sigma: float = 0.0,
        *,
        sigma_u: float = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
    ) -> DiscretePlant:
        """ARMAX ``A y(t) = B [u(t) + σ_u w_u(t)] + σ C e(t)``, ``D = A``
        (001_d05c7d16d2c69aac.txt, "File SIMUBF")."""
        a = check_monic(A, "A")
        return cls(B, a, C=C, D=a, sigma=sigma, sigma_u=sigma_u, seed=seed, sample_time=sample_time)

    @classmethod
    def oe(
        cls,
        B: ArrayLike,
        F: ArrayLike,
        sigma: float = 0.0,
        *,
        sigma_u: float = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
    ) -> DiscretePlant:
        """Output-error plant ``y(t) = (B/F)[u(t) + σ_u w_u(t)] + σ e(t)``
        (000_fd42851cc57276d6.txt, "ITCLI")."""
        return cls(
            B,
            check_monic(F, "F"),
            sigma=sigma,
            sigma_u=sigma_u,
            seed=seed,
            sample_time=sample_time,
        )

    @classmethod
    def box_jenkins(
        cls,
        B: ArrayLike,
        F: ArrayLike,
        C: ArrayLike,
        D: ArrayLike,
        sigma: float = 0.0,
        *,
        sigma_u: float = 0.0,
        seed: int = 0,
        sample_time: float = 1.0,
    ) -> DiscretePlant:
        """Box–Jenkins plant ``y(t) = (B/F)[u(t) + σ_u w_u(t)] + σ (C/D) e(t)``."""
        return cls(
            B,
            check_monic(F, "F"),
            C=C,
            D=D,
            sigma=sigma,
            sigma_u=sigma_u,
            seed=seed,
            sample_time=sample_time,
        )

    @classmethod
    def from_continuous(
        cls,
        num_s: ArrayLike,
        den_s: ArrayLike,
        sample_time: float,
        dead_time: float = 0.0,
        *,
        sigma: float = 0.0,
        sigma_u: float = 0.0,
        C: ArrayLike = (1.0,),
        D: ArrayLike | None = (1.0,),
        seed: int = 0,
    ) -> DiscretePlant:
        """ZOH-sampled ``e^{-τs} num_s(s)/den_s(s)`` (:func:`zoh_discretize`) as a discrete plant.

        The noise model ``C/D`` is discrete; the default ``C = D = 1`` is white output noise
        (Rivera's ``y = p(q)(u + n1) + n2`` with ``sigma_u`` = σ(n1), ``sigma`` = σ(n2));
        ``D=None`` uses the sampled ``A`` (ARMAX: ``A y = B u + σ C e``).
        """
        B, A = zoh_discretize(num_s, den_s, sample_time, dead_time)
        return cls(
            B,
            A,
            C=C,
            D=A if D is None else D,
            sigma=sigma,
            sigma_u=sigma_u,
            seed=seed,
            sample_time=sample_time,
        )

    # ---- per-sample API ------------------------------------------------------------------------

    @property
    def t(self) -> int:
        """Index of the current sample (number of completed ``advance`` steps)."""
        return self._t

    def _check_noise_row(self, noise: ArrayLike) -> tuple[float, float]:
        try:
            row = np.asarray(noise, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"noise must be numbers [e, w_u], got {noise!r}") from exc
        if row.shape != (2,):
            raise ParameterError(f"noise must have shape (2,) = [e(t), w_u(t)], got {row.shape}")
        if not np.all(np.isfinite(row)):
            raise ParameterError(f"noise must be finite, got {row.tolist()} at sample {self._t}")
        return float(row[0]), float(row[1])

    def output(self, noise: ArrayLike | None = None) -> float:
        """Measurement ``y(t)`` of the current sample.

        ``noise`` is the unit-variance pair ``[e(t), w_u(t)]``; ``None`` draws it from the plant's
        own :class:`NoiseSource`. ``y(t) = (B/A)[v](t) + σ (C/D)[e](t)`` with ``v = u + σ_u w_u``
        known up to ``t-1``; ``w_u(t)`` is kept for the next :meth:`advance`.
        """
        if self._pending_wu is not None:
            raise PlantCallOrderError(
                f"output() called twice for sample {self._t}: call advance(u) first"
            )
        e, wu = self._check_noise_row(self.noise.draw() if noise is None else noise)
        y = self._g.peek() + self.sigma * self._h.step(e)
        self._pending_wu = wu
        return float(y)

    def advance(self, u: float) -> None:
        """Apply ``u(t)`` (held over the sample, plus ``σ_u w_u(t)``) and move to sample ``t+1``.

        A non-finite ``u`` raises ``ParameterError`` and leaves the state untouched (the call can
        be retried with a valid value).
        """
        if self._pending_wu is None:
            raise PlantCallOrderError(
                f"advance() called before output() for sample {self._t}: read y(t) first"
            )
        try:
            uu = float(u)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"u must be a number, got {u!r} at sample {self._t}") from exc
        if not math.isfinite(uu):
            raise ParameterError(f"u must be finite, got {uu!r} at sample {self._t}")
        self._g.step(uu + self.sigma_u * self._pending_wu)
        self._pending_wu = None
        self._t += 1

    # ---- batch API -----------------------------------------------------------------------------

    def simulate(self, u: ArrayLike, noise: ArrayLike | None = None) -> FloatArray:
        """Open-loop batch run from the current state: ``y(t), …, y(t+N-1)`` for ``u`` of length N.

        ``noise`` is an ``(N, 2)`` array of unit-variance ``[e, w_u]`` rows; ``None`` draws the
        block from the plant's :class:`NoiseSource` (the same numbers stepping would draw). The
        state and the noise stream advance by N samples, so consecutive chunks equal one long run.
        """
        if self._pending_wu is not None:
            raise PlantCallOrderError(
                f"simulate() called between output() and advance() at sample {self._t}"
            )
        try:
            uu = np.asarray(u, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"u must be an array of numbers, got {u!r}") from exc
        if uu.ndim != 1:
            raise ParameterError(f"u must be 1-D, got shape {uu.shape}")
        bad = np.flatnonzero(~np.isfinite(uu))
        if bad.size:
            raise ParameterError(f"u must be finite, got {uu[bad[0]]!r} at index {bad[0]}")
        n = uu.size
        if noise is None:
            w = self.noise.draw_block(n)
        else:
            try:
                w = np.asarray(noise, dtype=float)
            except (TypeError, ValueError) as exc:
                raise ParameterError(f"noise must be an array of numbers, got {noise!r}") from exc
            if w.shape != (n, 2):
                raise ParameterError(
                    f"noise must have shape ({n}, 2) = [e, w_u] per sample, got {w.shape}"
                )
            if not np.all(np.isfinite(w)):
                raise ParameterError("noise must be finite")
        y = self._g.run(uu + self.sigma_u * w[:, 1]) + self.sigma * self._h.run(w[:, 0])
        self._t += n
        return y

    def reset(self) -> None:
        """Back to rest at sample 0, noise stream rewound to the seed."""
        self._g.reset()
        self._h.reset()
        self.noise.reset()
        self._t = 0
        self._pending_wu = None

    # ---- descriptions --------------------------------------------------------------------------

    def transfer(self) -> TransferFunction:
        """Input-to-output transfer ``B/A``."""
        return TransferFunction(self.B.copy(), self.A.copy())

    def noise_transfer(self) -> TransferFunction:
        """Noise transfer ``C/D`` (multiplied by ``sigma`` in the output)."""
        return TransferFunction(self.C.copy(), self.D.copy())


# --------------------------------------------------------------------------------------------
# zero-order-hold sampling with dead time
# --------------------------------------------------------------------------------------------


def _split_dead_time(dead_time: float, h: float) -> tuple[int, float]:
    """``τ = l·h + τ'``, ``0 <= τ' < h``; τ within ``DEAD_TIME_RTOL·h`` of ``l·h`` gives τ' = 0."""
    r = dead_time / h
    nearest = round(r)
    if abs(r - nearest) <= DEAD_TIME_RTOL:
        return int(nearest), 0.0
    lag = math.floor(r)
    return lag, dead_time - lag * h


def zoh_discretize(
    num_s: ArrayLike, den_s: ArrayLike, sample_time: float, dead_time: float = 0.0
) -> tuple[FloatArray, FloatArray]:
    """Exact ZOH sampling of ``e^{-τs} num_s(s)/den_s(s)``: returns ``(B, A)`` in q⁻¹.

    ``num_s`` and ``den_s`` are coefficients in descending powers of ``s`` (scipy convention); the
    plant must be proper. ``A`` is monic of degree ``n = deg den_s``; ``B`` is the full numerator
    including the delay zeros.

    With a state-space realisation ``ẋ = F x + G u(t-τ)``, ``y = H x + J u(t-τ)`` and
    ``τ = l·h + τ'`` (``0 <= τ' < h``), the input over ``[kh, kh+h)`` is ``u(k-l-1)`` until
    ``kh+τ'`` and ``u(k-l)`` after, so (Åström & Wittenmark, *Computer-Controlled Systems*, ch. 2,
    sampling of systems with a time delay)::

        x(k+1) = Φ x(k) + Γ0 u(k-l) + Γ1 u(k-l-1),    Φ = e^{F h},
        Γ0 = ∫_0^{h-τ'} e^{Fs} ds G,    Γ1 = e^{F(h-τ')} ∫_0^{τ'} e^{Fs} ds G,
        y(k) = H x(k) + J u(k-l)  (τ' = 0),   or  H x(k) + J u(k-l-1)  (τ' > 0).

    ``Φ`` and ``Γ = Γ0`` (τ' = 0) come from ``scipy.signal.cont2discrete(method='zoh')``; for
    τ' > 0 the integrals come from the matrix exponential of ``[[F, G], [0, 0]]``. The discrete
    transfer is then ``q⁻ˡ N(q⁻¹)/A(q⁻¹)`` with ``A = det(I - Φ q⁻¹)`` and ``N`` the first
    ``n+1`` (τ' = 0) or ``n+2`` (τ' > 0) coefficients of ``A(q⁻¹)·Σ g_k q⁻ᵏ``, where ``g_k`` are
    the Markov parameters ``g_0 = J`` (τ' = 0), ``g_1 = HΓ0 + J·[τ'>0]``,
    ``g_k = HΦ^{k-1}Γ0 + HΦ^{k-2}Γ1``. Lengths: ``len(B) = l + n + 1`` (τ' = 0) or
    ``l + n + 2`` (τ' > 0). ``B[0] = g_0`` is exactly 0 unless ``J != 0`` and the dead time is
    zero (``B[0] = J``), which :class:`DiscretePlant` then rejects.

    A dead time within ``1e-9·h`` of a multiple of ``h`` is treated as that multiple, so
    ``e^{-0.1s}/(s+1)`` at ``h = 0.1`` gives ``B = [0, 0, 1-e^{-0.1}]``, ``A = [1, -e^{-0.1}]``.
    """
    h = _check_sample_time(sample_time)
    try:
        tau = float(dead_time)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"dead_time must be a number, got {dead_time!r}") from exc
    if not math.isfinite(tau) or tau < 0.0:
        raise ParameterError(f"dead_time must be finite and >= 0, got {dead_time!r}")
    num = as_poly(num_s, "num_s")
    den = as_poly(den_s, "den_s")
    nz = np.flatnonzero(den)
    if nz.size == 0:
        raise ModelError("den_s must not be identically zero")
    den = den[nz[0] :]  # leading zeros in den_s are not part of the degree
    nzn = np.flatnonzero(num)
    num = num[nzn[0] :] if nzn.size else num[-1:]
    n = den.size - 1
    if num.size - 1 > n:
        raise ModelError(
            f"num_s/den_s must be proper: deg num_s = {num.size - 1} > deg den_s = {n}"
        )
    lag, frac = _split_dead_time(tau, h)

    if n == 0:
        # static gain J·u(t-τ): y(k) = J u(k-l) (τ' = 0) or J u(k-l-1) (τ' > 0)
        gain = float(num[-1] / den[0])
        rational = np.array([gain]) if frac == 0.0 else np.array([0.0, gain])
        return np.concatenate([np.zeros(lag), rational]), np.array([1.0])

    Fc, Gc, Hc, Jc = (np.asarray(m, dtype=float) for m in tf2ss(num, den))
    Phi, Gamma, _, _, _ = cont2discrete((Fc, Gc, Hc, Jc), h, method="zoh")
    Phi = np.asarray(Phi, dtype=float)
    J = float(Jc[0, 0])
    if frac == 0.0:
        Gamma0 = np.asarray(Gamma, dtype=float)[:, 0]
        Gamma1 = np.zeros(n)
    else:
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n] = Fc
        aug[:n, n] = Gc[:, 0]
        E0 = expm(aug * (h - frac))  # [[e^{F(h-τ')}, ∫_0^{h-τ'} e^{Fs} ds G], [0, 1]]
        E1 = expm(aug * frac)  # [[e^{Fτ'}, ∫_0^{τ'} e^{Fs} ds G], [0, 1]]
        Gamma0 = E0[:n, n]
        Gamma1 = E0[:n, :n] @ E1[:n, n]
    a = np.real(np.poly(Phi)).astype(float)  # det(zI - Φ), monic
    n_num = n + 1 if frac == 0.0 else n + 2
    Hrow = Hc[0, :]
    g = np.zeros(n_num)
    g[0] = J if frac == 0.0 else 0.0
    x0 = Gamma0.copy()  # Φ^{k-1} Γ0
    x1 = np.zeros(n)  # Φ^{k-2} Γ1
    for k in range(1, n_num):
        g[k] = Hrow @ x0 + Hrow @ x1 + (J if (k == 1 and frac > 0.0) else 0.0)
        x1 = Gamma1.copy() if k == 1 else Phi @ x1
        x0 = Phi @ x0
    N = np.array([np.dot(a[: min(j, n) + 1], g[j::-1][: min(j, n) + 1]) for j in range(n_num)])
    return np.concatenate([np.zeros(lag), N]), a
