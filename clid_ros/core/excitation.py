"""Excitation signals for closed-loop identification: PRBS, Schroeder multisine, Rivera's PRBS rule.

Every signal is a function of the sample index ``k = 0, 1, 2, …`` counted from the start (or from
the last ``reset``), so that one-sample-at-a-time use (``next()``, which the ROS excitation node
calls at each sample), batch use (``generate(n)``) and direct evaluation (``value_at(k)``) all agree
exactly, whatever the chunking (the chunk-safe habit of ``scipy.signal.max_len_seq(nbits,
state=...)``; the explicit state here is ``sample_index``, restorable with ``seek(k)``).

Output at sample ``k``::

    u(k) = offset + amplitude · s(k)     while enabled,
    u(k) = offset                        while disabled,

with a unit shape ``s(k) ∈ [-1, 1]`` that is periodic with ``period_samples``. ``amplitude`` (> 0),
``offset`` and ``enabled`` may be changed between samples (runtime control from the node); the
sample index keeps advancing while the signal is disabled, so re-enabling resumes the sequence
where the clock is, not where it was switched off.

Sources: Rivera, 000_fd42851cc57276d6.txt (ITCLI), "Example 1" and "Example 2" (PRBS with T_sw = 1.4
min, n_r = 4, a 21-minute cycle); Schoukens et al., 003_7d7a14986243d5ce.txt, Section IV "Periodic
signals" and Section VI.D (multisines on a selected set of frequencies, odd multisines); M. R.
Schroeder, "Synthesis of low-peak-factor signals and binary sequences with low autocorrelation",
IEEE Trans. Inf. Theory 16(1):85-89, 1970 (the phases).
"""

from __future__ import annotations

import inspect
import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeGuard

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int8]

#: Register counts for which ``scipy.signal.max_len_seq`` has a built-in taps table.
MIN_REGISTERS = 2
MAX_REGISTERS = 32
#: Largest multisine period (one period of the waveform is tabulated: 2**24 floats = 128 MiB).
MAX_MULTISINE_PERIOD = 2**24
HARMONIC_GRIDS = ("all", "odd", "odd-odd")


def _mls(nbits: int, **kw: Any) -> Any:
    """``scipy.signal.max_len_seq``, imported when a PRBS is first generated (scipy.signal
    costs ~0.3 s to import: ``clid info`` and the settings do not need it)."""
    from scipy.signal import max_len_seq

    return max_len_seq(nbits, **kw)


_BIT_BLOCK = 1024  # LFSR bits generated ahead for one-sample-at-a-time use


# --------------------------------------------------------------------------- validation helpers
def _is_int(value: object) -> TypeGuard[int | np.integer[Any]]:
    return isinstance(value, int | np.integer) and not isinstance(value, bool | np.bool_)


def _check_int(name: str, value: object, lo: int, hi: int | None = None) -> int:
    """Return ``value`` as an ``int`` in ``lo..hi`` (no bool, no float), or raise ParameterError."""
    if not (_is_int(value) and int(value) >= lo and (hi is None or int(value) <= hi)):
        rng = f"in {lo}..{hi}" if hi is not None else f">= {lo}"
        raise ParameterError(f"{name} must be an integer {rng}, got {value!r}")
    return int(value)


def _check_float(name: str, value: object, *, positive: bool = False) -> float:
    """Return ``value`` as a finite ``float`` (``> 0`` if ``positive``), or raise ParameterError."""
    x = math.nan
    if isinstance(value, int | float | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    ):
        x = float(value)
    if not (math.isfinite(x) and (not positive or x > 0.0)):
        what = "a finite number > 0" if positive else "a finite number"
        raise ParameterError(f"{name} must be {what}, got {value!r}")
    return x


def _check_bool(name: str, value: object) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ParameterError(f"{name} must be a boolean, got {value!r}")
    return bool(value)


# --------------------------------------------------------------------------- common interface
class Excitation(ABC):
    """A periodic excitation ``u(k) = offset + amplitude·s(k)`` (``offset`` alone when disabled).

    Subclasses provide the unit shape ``s(k) ∈ [-1, 1]``; this class holds the sample index and the
    runtime controls. ``amplitude`` must stay > 0 (switch the signal off with ``enabled = False``).
    """

    def __init__(self, *, amplitude: float, offset: float, enabled: bool) -> None:
        self._amplitude = _check_float("amplitude", amplitude, positive=True)
        self._offset = _check_float("offset", offset)
        self._enabled = _check_bool("enabled", enabled)
        self._k = 0

    # runtime controls ------------------------------------------------------------------------
    @property
    def amplitude(self) -> float:
        """Scale of the unit shape: ±amplitude for a PRBS, the peak deviation for a multisine."""
        return self._amplitude

    @amplitude.setter
    def amplitude(self, value: float) -> None:
        self._amplitude = _check_float("amplitude", value, positive=True)

    @property
    def offset(self) -> float:
        """Value added to every sample (the output while disabled)."""
        return self._offset

    @offset.setter
    def offset(self, value: float) -> None:
        self._offset = _check_float("offset", value)

    @property
    def enabled(self) -> bool:
        """When False the output is ``offset``; the sample index keeps advancing."""
        return self._enabled

    @enabled.setter
    def enabled(self, value: bool) -> None:
        self._enabled = _check_bool("enabled", value)

    @property
    def sample_index(self) -> int:
        """Index of the sample the next call to ``next()`` returns."""
        return self._k

    @property
    @abstractmethod
    def period_samples(self) -> int:
        """Period of the signal in samples: ``u(k + period_samples) = u(k)``."""

    # generation --------------------------------------------------------------------------------
    def next(self) -> float:
        """Return sample ``sample_index`` and advance by one (equal to ``generate(1)[0]``)."""
        unit = self._unit_next(self._k)
        self._k += 1
        return self._offset + self._amplitude * unit if self._enabled else self._offset

    def generate(self, n_samples: int) -> FloatArray:
        """Return samples ``sample_index … sample_index + n_samples − 1`` and advance."""
        n = _check_int("n_samples", n_samples, 0)
        unit = self._unit_block(self._k, n)
        self._k += n
        return self._scale(unit)

    def value_at(self, k: int) -> float:
        """Sample ``k`` (from the start) with the current settings, without moving the index."""
        kk = _check_int("k", k, 0)
        return float(self._scale(np.array([self._unit_at(kk)]))[0])

    def seek(self, k: int) -> None:
        """Make sample ``k`` the next one returned (a node restarting at a known sample index)."""
        kk = _check_int("k", k, 0)
        self._seek_unit(kk)
        self._k = kk

    def reset(self) -> None:
        """Restart from sample 0 (equivalent to ``seek(0)``)."""
        self.seek(0)

    def _scale(self, unit: FloatArray) -> FloatArray:
        if not self._enabled:
            return np.full(unit.shape, self._offset)
        return self._offset + self._amplitude * unit

    # subclass hooks ------------------------------------------------------------------------------
    @abstractmethod
    def _unit_block(self, k0: int, n: int) -> FloatArray:
        """Unit shape at samples ``k0 … k0+n−1``; called with consecutive ``k0`` (may cache)."""

    @abstractmethod
    def _unit_at(self, k: int) -> float:
        """Unit shape at sample ``k``, stateless."""

    def _unit_next(self, k: int) -> float:
        """Unit shape at sample ``k`` for ``next()``; a scalar fast path may override it."""
        return float(self._unit_block(k, 1)[0])

    def _seek_unit(self, k: int) -> None:  # noqa: B027 - optional hook, default: nothing cached
        """Prepare ``_unit_block(k, ·)`` after a jump of the sample index."""


# --------------------------------------------------------------------------- PRBS
def _gf2_matpow(m: NDArray[np.int64], e: int) -> NDArray[np.int64]:
    """``m**e`` over GF(2) by repeated squaring."""
    out = np.eye(m.shape[0], dtype=np.int64)
    base = m.copy()
    while e:
        if e & 1:
            out = (out @ base) % 2
        base = (base @ base) % 2
        e >>= 1
    return out


class Prbs(Excitation):
    """Maximum-length PRBS held for ``divider`` samples per bit (Rivera, 000_fd42851cc57276d6.txt,
    "Example 1").

    The bit sequence ``b(j) ∈ {0, 1}``, ``j = 0, 1, …``, is ``scipy.signal.max_len_seq(registers,
    state=state)`` (its default taps; a Fibonacci LFSR, period ``N = 2**registers − 1``) continued
    periodically. Each bit is held for ``p = divider`` samples (switching time ``T_sw = p·T``), and
    bit 1 maps to ``+amplitude``, bit 0 to ``−amplitude``::

        u(k) = offset + amplitude · (2·b(⌊k/p⌋ mod N) − 1),        period p·N samples.

    One period holds ``2**(n−1)`` ones and ``2**(n−1) − 1`` zeros, so its mean is
    ``offset + amplitude/N`` (not exactly ``offset``), and the circular autocorrelation of the ±1
    sequence (p = 1) is ``N`` at lag 0 and ``−1`` at every other lag.

    ``state`` is the initial LFSR register (``b(0) = state[0]``): ``None`` for all ones (as
    ``max_len_seq``), a sequence of ``registers`` bits not all zero, or an integer seed in
    ``1 … 2**registers − 1`` read most significant bit first (``state[i] = (seed >> (n−1−i)) & 1``,
    so the default equals seed ``2**registers − 1``).
    """

    def __init__(
        self,
        *,
        registers: int,
        divider: int = 1,
        amplitude: float = 1.0,
        offset: float = 0.0,
        state: int | Sequence[int] | None = None,
        enabled: bool = True,
    ) -> None:
        super().__init__(amplitude=amplitude, offset=offset, enabled=enabled)
        self.registers = _check_int("registers", registers, MIN_REGISTERS, MAX_REGISTERS)
        self.divider = _check_int("divider", divider, 1)
        self.length = 2**self.registers - 1
        self.initial_state = self._check_state(state)
        n = self.registers
        eye = np.eye(n, dtype=np.int8)
        # One LFSR step is linear over GF(2): column i is the successor of the unit state e_i.
        self._step = np.stack(
            [_mls(n, state=eye[i], length=1)[1] for i in range(n)], axis=1
        ).astype(np.int64)
        self._seek_unit(0)

    def _check_state(self, state: int | Sequence[int] | None) -> IntArray:
        n = self.registers
        if state is None:
            return np.ones(n, dtype=np.int8)
        if _is_int(state):
            seed = _check_int("state", state, 1, 2**n - 1)
            return np.array([(seed >> (n - 1 - i)) & 1 for i in range(n)], dtype=np.int8)
        if isinstance(state, str | bytes | bool) or not isinstance(state, Sequence | np.ndarray):
            raise ParameterError(
                f"state must be an integer seed or a sequence of {n} bits, got {state!r}"
            )
        bits = list(state)
        if len(bits) != n or not all(_is_int(b) and int(b) in (0, 1) for b in bits):
            raise ParameterError(f"state must be {n} bits (0 or 1), got {state!r}")
        if not any(bits):
            raise ParameterError(f"state must not be all zeros, got {state!r}")
        return np.array(bits, dtype=np.int8)

    @property
    def period_samples(self) -> int:
        return self.divider * self.length

    def _lfsr_state(self, j: int) -> IntArray:
        """Register contents whose output is bit ``j``: ``S^(j mod N) · state`` over GF(2)."""
        power = _gf2_matpow(self._step, j % self.length)
        return ((power @ self.initial_state.astype(np.int64)) % 2).astype(np.int8)

    def bit_at(self, j: int) -> int:
        """LFSR bit ``b(j)`` (bit ``j`` of the periodic sequence, before holding)."""
        return int(self._lfsr_state(_check_int("j", j, 0))[0])

    def _seek_unit(self, k: int) -> None:
        self._buf_start = k // self.divider  # bit index of _buf[0]
        self._buf: IntArray = np.zeros(0, dtype=np.int8)
        self._buf_next_state = self._lfsr_state(self._buf_start)

    def _unit_block(self, k0: int, n: int) -> FloatArray:
        # Consecutive calls: k0 continues the previous block (or follows _seek_unit), so the
        # bits before b(k0 // p) can be dropped and the cache ends at most at b(k0 // p).
        if n == 0:
            return np.zeros(0)
        j = (k0 + np.arange(n, dtype=np.int64)) // self.divider
        j_first, j_last = int(j[0]), int(j[-1])
        self._buf = self._buf[j_first - self._buf_start :]
        self._buf_start = j_first
        missing = j_last - j_first + 1 - self._buf.size
        if missing > 0:
            more, self._buf_next_state = _mls(
                self.registers, state=self._buf_next_state, length=max(missing, _BIT_BLOCK)
            )
            self._buf = np.concatenate([self._buf, more])
        bits = self._buf[j - j_first]
        return 2.0 * bits.astype(np.float64) - 1.0

    def _unit_next(self, k: int) -> float:
        i = k // self.divider - self._buf_start
        if i < self._buf.size:  # cached bit: no array work
            return 2.0 * float(self._buf[i]) - 1.0
        return float(self._unit_block(k, 1)[0])

    def _unit_at(self, k: int) -> float:
        return 2.0 * float(self._lfsr_state(k // self.divider)[0]) - 1.0


# --------------------------------------------------------------------------- Rivera's rule
def _tidy(x: float) -> float:
    """Round to 12 significant digits (``1.4000000000000001`` → ``1.4``)."""
    return float(f"{x:.12g}")


@dataclass(frozen=True)
class RiveraPrbsDesign:
    """Result of :func:`rivera_prbs_design`; times in the unit of ``sample_time``."""

    switching_time: float  #: T_sw = divider·T, the largest multiple of T ≤ the bound
    divider: int  #: samples per PRBS bit
    registers: int  #: n_r
    length: int  #: N_s = 2**n_r − 1 bits per cycle
    cycle_time: float  #: N_s·T_sw
    cycle_samples: int  #: N_s·divider
    switching_time_bound: float  #: 2.8·τ_dom^L/α_s (unrounded)
    length_bound: float  #: 2π·β_s·τ_dom^H/T_sw (unrounded, with the rounded T_sw)

    def make_prbs(
        self,
        *,
        amplitude: float = 1.0,
        offset: float = 0.0,
        state: int | Sequence[int] | None = None,
    ) -> Prbs:
        """The PRBS of this design."""
        return Prbs(
            registers=self.registers,
            divider=self.divider,
            amplitude=amplitude,
            offset=offset,
            state=state,
        )


def rivera_prbs_design(
    tau_dom_low: float,
    tau_dom_high: float,
    alpha_s: float,
    beta_s: float,
    sample_time: float,
) -> RiveraPrbsDesign:
    """Rivera's PRBS design from the dominant time constant
    (000_fd42851cc57276d6.txt, "Example 1")::

        T_sw ≤ 2.8·τ_dom^L / α_s,          N_s = 2**n_r − 1 ≥ 2π·β_s·τ_dom^H / T_sw.

    ``τ_dom^L ≤ τ_dom^H`` bracket the dominant time constant; ``α_s`` (closed-loop speed-up, high
    frequencies) and ``β_s`` (settling-time multiple, low frequencies) are Rivera's coverage
    factors. The rule itself is not spelled out in the seed; it reproduces the seed's numbers:
    τ = 1.05, α_s = 2, β_s = 3, T = 0.1 give T_sw ≤ 1.47 → 1.4, N_s ≥ 14.1 → 15, n_r = 4 and a
    cycle of 21 (minutes), 210 samples.

    ``T_sw`` is the largest multiple of ``sample_time`` not above its bound (a relative tolerance
    of 1e-9 absorbs float rounding, e.g. a bound of exactly 1.4 with T = 0.1); ``n_r`` is the
    smallest integer ≥ 2 meeting the length bound.
    """
    tau_l = _check_float("tau_dom_low", tau_dom_low, positive=True)
    tau_h = _check_float("tau_dom_high", tau_dom_high, positive=True)
    if tau_l > tau_h:
        raise ParameterError(
            f"tau_dom_low must not exceed tau_dom_high, got tau_dom_low={tau_l!r} > "
            f"tau_dom_high={tau_h!r}"
        )
    a_s = _check_float("alpha_s", alpha_s, positive=True)
    b_s = _check_float("beta_s", beta_s, positive=True)
    t = _check_float("sample_time", sample_time, positive=True)

    t_sw_bound = 2.8 * tau_l / a_s
    ratio = t_sw_bound / t
    divider = math.floor(ratio + 1e-9 * max(1.0, ratio))
    if divider < 1:
        raise ParameterError(
            f"sample_time={t!r} is longer than the switching-time bound 2.8*tau_dom_low/alpha_s"
            f"={t_sw_bound!r}: sample faster or lower alpha_s"
        )
    t_sw = _tidy(divider * t)
    n_bound = 2.0 * math.pi * b_s * tau_h / t_sw
    registers = MIN_REGISTERS
    while 2**registers - 1 < n_bound * (1.0 - 1e-12):
        registers += 1
        if registers > MAX_REGISTERS:
            raise ParameterError(
                f"the PRBS length bound 2*pi*beta_s*tau_dom_high/T_sw={n_bound!r} needs more "
                f"than {MAX_REGISTERS} registers (beta_s={b_s!r}, tau_dom_high={tau_h!r})"
            )
    length = 2**registers - 1
    return RiveraPrbsDesign(
        switching_time=t_sw,
        divider=divider,
        registers=registers,
        length=length,
        cycle_time=_tidy(length * divider * t),
        cycle_samples=length * divider,
        switching_time_bound=t_sw_bound,
        length_bound=n_bound,
    )


# --------------------------------------------------------------------------- multisine
def schroeder_phases(n_harmonics: int) -> FloatArray:
    """Schroeder's equal-power phases ``φ_i = −π·i·(i−1)/K``, ``i = 1 … K`` (Schroeder 1970).

    This is Schroeder's ``φ_n = φ_1 − 2π Σ_{l<n} (n−l) p_l`` with equal powers ``p_l = 1/K`` and
    ``φ_1 = 0``; ``i`` is the rank of the component among the ``K`` excited ones (not its harmonic
    number), which keeps the crest factor low on sparse (odd, odd-odd) grids too.
    """
    k = _check_int("n_harmonics", n_harmonics, 1)
    i = np.arange(1, k + 1, dtype=np.float64)
    return -np.pi * i * (i - 1.0) / k


class Multisine(Excitation):
    """Periodic Schroeder multisine (Schoukens et al., 003_7d7a14986243d5ce.txt, Sections IV and
    VI.D)::

        s(k) = c · Σ_{i=1..K} cos(2π·h_i·k/P + φ_i),    φ_i = −π·i·(i−1)/K   (Schroeder 1970),
        u(k) = offset + amplitude · s(k),

    over the excited harmonics ``h_1 < … < h_K`` of the period ``P = period`` samples, all with the
    same amplitude. ``c`` makes ``max_k |s(k)| = 1`` over the ``P`` samples of one period, so
    ``amplitude`` is the exact **peak** deviation of the sampled signal from ``offset`` (the
    continuous waveform between samples may peak slightly higher).

    ``harmonics`` is an explicit list of distinct integers ``1 ≤ h < P/2``, or a grid up to
    ``k_max`` (default: the largest harmonic below ``P/2``): ``"all"`` (1, 2, 3, …), ``"odd"``
    (1, 3, 5, …), ``"odd-odd"`` (1, 5, 9, …, i.e. h ≡ 1 mod 4; leaves the even and the 3-mod-4
    lines free to detect nonlinear distortions, 003_7d7a14986243d5ce.txt, Section VI.F). The DC term
    is ``offset``.
    """

    def __init__(
        self,
        *,
        period: int,
        harmonics: str | Sequence[int] = "all",
        k_max: int | None = None,
        amplitude: float = 1.0,
        offset: float = 0.0,
        enabled: bool = True,
    ) -> None:
        super().__init__(amplitude=amplitude, offset=offset, enabled=enabled)
        self.period = _check_int("period", period, 3, MAX_MULTISINE_PERIOD)
        h_top = (self.period - 1) // 2  # largest h < P/2
        self.harmonics = self._select(harmonics, k_max, h_top)
        self.phases = schroeder_phases(self.harmonics.size)
        spectrum = np.zeros(self.period // 2 + 1, dtype=np.complex128)
        spectrum[self.harmonics] = 0.5 * self.period * np.exp(1j * self.phases)
        wave = np.fft.irfft(spectrum, n=self.period)  # Σ cos(2π h k/P + φ) exactly, one period
        peak = float(np.max(np.abs(wave)))
        self._table: FloatArray = wave / peak
        #: peak / RMS of one period (√2 for a single sine)
        self.crest_factor = float(1.0 / np.sqrt(np.mean(self._table**2)))

    @staticmethod
    def _select(harmonics: str | Sequence[int], k_max: int | None, h_top: int) -> NDArray[np.int64]:
        if isinstance(harmonics, str):
            if harmonics not in HARMONIC_GRIDS:
                raise ParameterError(
                    f"harmonics must be one of {', '.join(HARMONIC_GRIDS)} or a list of "
                    f"integers, got {harmonics!r}"
                )
            top = h_top if k_max is None else _check_int("k_max", k_max, 1, h_top)
            start, step = {"all": (1, 1), "odd": (1, 2), "odd-odd": (1, 4)}[harmonics]
            return np.arange(start, top + 1, step, dtype=np.int64)
        if k_max is not None:
            raise ParameterError(
                f"k_max applies to a named harmonics grid only, got k_max={k_max!r} with an "
                "explicit harmonics list"
            )
        if not isinstance(harmonics, Sequence | np.ndarray):
            raise ParameterError(f"harmonics must be a grid name or a list, got {harmonics!r}")
        values = [int(h) for h in harmonics if _is_int(h)]
        if (
            not values
            or len(values) != len(harmonics)
            or not 1 <= min(values) <= max(values) <= h_top
        ):
            raise ParameterError(
                f"harmonics must be a non-empty list of integers in 1..{h_top} (< period/2), "
                f"got {harmonics!r}"
            )
        if len(set(values)) != len(values):
            raise ParameterError(f"harmonics must not repeat, got {harmonics!r}")
        return np.array(sorted(values), dtype=np.int64)

    @property
    def period_samples(self) -> int:
        return self.period

    def _unit_block(self, k0: int, n: int) -> FloatArray:
        return self._table[(k0 + np.arange(n, dtype=np.int64)) % self.period]

    def _unit_at(self, k: int) -> float:
        return float(self._table[k % self.period])

    def _unit_next(self, k: int) -> float:
        return float(self._table[k % self.period])


# --------------------------------------------------------------------------- factory
_KINDS: dict[str, type[Excitation]] = {"prbs": Prbs, "multisine": Multisine}


def make_excitation(kind: str, **settings: Any) -> Excitation:
    """Build an excitation from parameters: ``kind`` in {"prbs", "multisine"} and its settings.

    Unknown kinds, unknown or missing settings raise ``ParameterError`` naming them; the values
    are validated by the constructors (:class:`Prbs`, :class:`Multisine`).
    """
    cls = _KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ParameterError(f"kind must be one of {', '.join(_KINDS)}, got {kind!r}")
    params = inspect.signature(cls.__init__).parameters
    accepted = [p for p in params if p != "self"]
    unknown = sorted(set(settings) - set(accepted))
    if unknown:
        raise ParameterError(
            f"unknown {kind} setting(s): {', '.join(unknown)}; accepted: {', '.join(accepted)}"
        )
    missing = [
        p for p in accepted if params[p].default is inspect.Parameter.empty and p not in settings
    ]
    if missing:
        raise ParameterError(f"missing {kind} setting(s): {', '.join(missing)}")
    return cls(**settings)
