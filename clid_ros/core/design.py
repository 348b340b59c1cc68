"""RST pole placement on an identified model, and the robustness of the design on that model.

The controller is the project's ``S u = T r − R y`` (:class:`clid_ros.core.poly.RST`) and the plant
``A y = B u`` with ``B`` the *full* numerator ``q⁻ᵈ B'`` (it carries the one-sample computation
delay and the pure delay as leading zeros, ``clid identify --json``'s ``B``), so that the
closed-loop characteristic polynomial is ``P = A S + B R`` (001_d05c7d16d2c69aac.txt,
"Notations": ``P = A S + z⁻ᵈ B R``; "R-S-T Controller" for the two-degree-of-freedom law).

Design (Landau & Zito's pole placement; the seeds give the closed-loop algebra above, not the
design procedure, which is the textbook one):

* desired dominant pair from a continuous specification: ``s = ω0 (−ζ ± j √(1 − ζ²))`` mapped by
  ``z = exp(s Ts)``, ``P_D = 1 + p1 q⁻¹ + p2 q⁻²`` with ``p1 = −(z1 + z2)``, ``p2 = z1 z2``;
  auxiliary real poles ``z_k`` multiply it: ``P = P_D · Π (1 − z_k q⁻¹)``;
* fixed parts ``S = Hs S'`` (``Hs = 1 − q⁻¹``, the integrator, by default) and ``R = Hr R'``
  (``Hr = 1`` or ``1 + q⁻¹``, opening the loop at the Nyquist frequency);
* the Bezout equation ``(A Hs) S' + (B Hr) R' = P`` solved through its Sylvester matrix with the
  minimal degrees ``n_S' = deg(B Hr) − 1`` and ``n_R' = deg(A Hs) − 1`` (with ``deg B = n_B + d``
  in Landau's notation: ``n_S' = n_B + d + n_Hr − 1``, ``n_R' = n_A + n_Hs − 1``); ``P`` must have
  degree ``≤ deg(A Hs) + deg(B Hr) − 1``. ``B[0] = 0`` makes ``S'`` monic;
* ``T = P(1) / B(1)`` (a constant): the transfer from ``r`` to ``y`` is ``B T / P``, whose static
  gain is then 1 (``Hr`` does not enter it: ``R`` only acts through ``P``).

Robustness on the model, reported with the design:

* modulus margin ``ΔM = 1 / max_ω |Syp(e^{jω})|``, ``Syp = A S / P``
  (:func:`clid_ros.core.poly.sensitivities`);
* delay margin from the open loop ``L = B R / (A S)``: at each crossover ``|L(e^{jω_c})| = 1`` the
  phase margin ``φ_c = (π + arg L) mod 2π`` and ``Δτ = min_c φ_c / ω_c`` (samples; × Ts seconds);
  infinite when ``|L|`` never reaches 1.

A design whose modulus margin is below ``min_modulus_margin`` (default 0.5) is refused with a
``ParameterError`` stating ΔM. This first part offers no detuning: choose a lower bandwidth, more
damping or faster auxiliary poles yourself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import ParameterError
from .poly import RST, FloatArray, as_poly, check_monic, pmul, roots, sensitivities, trim

#: the integrator ``Hs = 1 − q⁻¹`` (default fixed part of S)
INTEGRATOR = (1.0, -1.0)
#: ``Hr = 1 + q⁻¹``: R(−1) = 0, the loop opened at the Nyquist frequency
NYQUIST_OPENING = (1.0, 1.0)
#: a Sylvester matrix whose condition number exceeds this counts as singular (a common factor)
MAX_SYLVESTER_CONDITION = 1e10
#: default lower bound on the modulus margin of a design
MIN_MODULUS_MARGIN = 0.5
#: frequency grid (rad/sample, (0, π]) on which the margins are searched before refinement
GRID_POINTS = 4096


def desired_poles(bandwidth: float, damping: float, sample_time: float) -> FloatArray:
    """``P_D = 1 + p1 q⁻¹ + p2 q⁻²`` whose roots are ``exp(s Ts)`` of the continuous pair
    ``s² + 2 ζ ω0 s + ω0² = 0`` (ω0 = ``bandwidth`` [rad/s], ζ = ``damping``, Ts [s]).

    Raises ``ParameterError`` for ω0, ζ or Ts not finite and > 0, or for ``ω0 Ts ≥ π`` (the
    pair beyond the Nyquist frequency)."""
    for name, val in (("bandwidth", bandwidth), ("damping", damping),
                      ("sample_time", sample_time)):  # fmt: skip
        if isinstance(val, bool) or not isinstance(val, int | float) or not math.isfinite(val):
            raise ParameterError(f"{name} must be a finite number > 0, got {val!r}")
        if val <= 0.0:
            raise ParameterError(f"{name} must be > 0, got {val!r}")
    if bandwidth * sample_time >= math.pi:
        raise ParameterError(
            f"bandwidth {bandwidth!r} rad/s is at or beyond the Nyquist frequency "
            f"pi/Ts = {math.pi / sample_time:.6g} rad/s"
        )
    root = complex(damping * damping - 1.0) ** 0.5
    s1 = bandwidth * (-damping + root)
    s2 = bandwidth * (-damping - root)
    z1, z2 = np.exp(s1 * sample_time), np.exp(s2 * sample_time)
    return np.array([1.0, -float((z1 + z2).real), float((z1 * z2).real)])


def closed_loop_poly(
    bandwidth: float, damping: float, sample_time: float, aux_poles: Sequence[float] = ()
) -> FloatArray:
    """``P = P_D · Π (1 − z_k q⁻¹)``; each auxiliary pole a real ``z_k`` with ``|z_k| < 1``."""
    P = desired_poles(bandwidth, damping, sample_time)
    for k, z in enumerate(aux_poles):
        if isinstance(z, bool) or not isinstance(z, int | float) or not math.isfinite(z):
            raise ParameterError(f"aux_poles[{k}] must be a finite real number, got {z!r}")
        if abs(z) >= 1.0:
            raise ParameterError(f"aux_poles[{k}] = {z!r} is not inside the unit circle")
        P = pmul(P, [1.0, -float(z)])
    return P


def solve_bezout(AHs: ArrayLike, BHr: ArrayLike, P: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(S', R')`` of minimal degrees with ``AHs · S' + BHr · R' = P`` (Sylvester matrix).

    ``n_S' = deg BHr − 1``, ``n_R' = deg AHs − 1``; the square system has ``deg AHs + deg BHr``
    equations (the coefficients of q⁰ … q^-(n−1)). Raises ``ParameterError`` when ``P`` has a
    higher degree, or when the Sylvester matrix is singular or ill-conditioned (condition number
    above :data:`MAX_SYLVESTER_CONDITION`): the two polynomials share a factor."""
    a = trim(np.asarray(AHs, dtype=float))
    b = trim(np.asarray(BHr, dtype=float))
    na, nb = a.size - 1, b.size - 1
    n = na + nb
    if nb < 1 or not np.any(b):
        raise ParameterError("B is zero: no input reaches the output, nothing to design")
    if na < 1:
        raise ParameterError(
            "A Hs has degree 0 (a model without poles and no integrator): the minimal-degree "
            "solution is R = 0, no feedback (keep the integrator)"
        )
    p = trim(np.asarray(P, dtype=float))
    if p.size > n:
        raise ParameterError(
            f"P has degree {p.size - 1}, more than deg(A Hs) + deg(B Hr) - 1 = {n - 1} that the "
            "minimal-degree Bezout solution can place (use fewer auxiliary poles, or keep the "
            "integrator)"
        )
    M = np.zeros((n, n))
    for j in range(nb):  # columns of S': AHs shifted by j
        M[j : j + na + 1, j] = a
    for j in range(na):  # columns of R': BHr shifted by j
        M[j : j + nb + 1, nb + j] = b
    cond = float(np.linalg.cond(M)) if n else 1.0
    if not math.isfinite(cond) or cond > MAX_SYLVESTER_CONDITION:
        raise ParameterError(
            "A and B have a common factor (a pole-zero cancellation): the model is not coprime "
            f"(Sylvester matrix condition number {cond:.3g}; the fixed parts Hs, Hr count too)"
        )
    rhs = np.zeros(n)
    rhs[: p.size] = p
    x = np.asarray(np.linalg.solve(M, rhs), dtype=np.float64)
    return x[:nb], x[nb:]


@dataclass(frozen=True)
class Margins:
    """Modulus and delay margins of a loop (see the module docstring for the equations)."""

    modulus_margin: float
    #: ω (rad/sample) of max |Syp|
    modulus_frequency: float
    #: crossover frequencies (rad/sample) where |L| = 1, and the phase margins there (rad)
    crossovers: tuple[float, ...]
    phase_margins: tuple[float, ...]
    #: min φ_c / ω_c in samples (inf when |L| never reaches 1)
    delay_margin_samples: float


def _refine_max(f: Any, w: FloatArray, i: int) -> tuple[float, float]:
    """Maximum of ``f`` near grid point ``i`` (bounded scalar search on the neighbouring cells)."""
    from scipy.optimize import minimize_scalar

    lo, hi = w[max(i - 1, 0)], w[min(i + 1, w.size - 1)]
    best_w, best = float(w[i]), float(f(w[i]))
    if hi > lo:
        res = minimize_scalar(lambda x: -f(x), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12})  # fmt: skip
        if -res.fun > best:
            best_w, best = float(res.x), float(-res.fun)
    return best_w, best


def margins(A: ArrayLike, B: ArrayLike, ctrl: RST, grid_points: int = GRID_POINTS) -> Margins:
    """Modulus margin ``1/max|Syp|`` and delay margin of ``ctrl`` on the plant ``B/A`` (full
    numerator), on a grid of ``(0, π]`` refined by a bounded search around the maximum and by
    Brent's method at each crossover."""
    from scipy.optimize import brentq

    w = np.linspace(0.0, math.pi, grid_points + 1)[1:]
    syp = sensitivities(A, B, ctrl)["Syp"]

    def mag_syp(x: Any) -> Any:
        return np.abs(syp.freqresp(x))

    i = int(np.argmax(mag_syp(w)))
    w_max, peak = _refine_max(mag_syp, w, i)
    z1 = lambda x: np.exp(-1j * np.asarray(x, dtype=float))  # noqa: E731

    def loop(x: Any) -> Any:
        q = z1(x)
        num = np.polyval(pmul(B, ctrl.R)[::-1], q)
        den = np.polyval(pmul(A, ctrl.S)[::-1], q)
        return num / den

    with np.errstate(divide="ignore", invalid="ignore"):
        g = np.log(np.abs(loop(w)))  # log|L|: its sign changes at the crossovers
    crossings: list[float] = []
    phases: list[float] = []
    sign = np.where(np.isfinite(g), np.sign(g), np.nan)
    for k in range(w.size):
        if sign[k] == 0.0:
            wc = float(w[k])
        elif k + 1 < w.size and sign[k] * sign[k + 1] < 0:
            wc = float(brentq(lambda x: float(np.log(np.abs(loop(x)))), w[k], w[k + 1],
                              xtol=1e-14))  # fmt: skip
        else:
            continue
        crossings.append(wc)
        phases.append(float((math.pi + np.angle(loop(wc))) % (2.0 * math.pi)))
    delay = min((pm / wc for pm, wc in zip(phases, crossings, strict=True)), default=math.inf)
    return Margins(
        modulus_margin=1.0 / peak,
        modulus_frequency=w_max,
        crossovers=tuple(crossings),
        phase_margins=tuple(phases),
        delay_margin_samples=float(delay),
    )


@dataclass(frozen=True)
class RstDesign:
    """An RST designed by pole placement on a model, with its robustness on that model."""

    R: list[float]
    S: list[float]
    T: list[float]
    P: list[float]
    #: closed-loop poles (the roots of P) as [re, im] pairs
    poles: list[list[float]]
    modulus_margin: float
    delay_margin_s: float
    delay_margin_samples: float
    bandwidth: float
    damping: float
    sample_time: float
    aux_poles: list[float] = field(default_factory=list)
    integrator: bool = True
    open_nyquist: bool = False
    crossovers: list[float] = field(default_factory=list)

    def rst(self) -> RST:
        return RST.of(self.R, self.S, self.T)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready; an infinite delay margin (|L| < 1 everywhere) is ``null``."""

        def finite(x: float) -> float | None:
            return x if math.isfinite(x) else None

        return {
            "method": "rst",
            "R": self.R,
            "S": self.S,
            "T": self.T,
            "P": self.P,
            "poles": self.poles,
            "modulus_margin": self.modulus_margin,
            "delay_margin_s": finite(self.delay_margin_s),
            "delay_margin_samples": finite(self.delay_margin_samples),
            "bandwidth": self.bandwidth,
            "damping": self.damping,
            "sample_time": self.sample_time,
            "aux_poles": self.aux_poles,
            "integrator": self.integrator,
            "open_nyquist": self.open_nyquist,
            "crossovers": self.crossovers,
        }


def design_rst(
    A: ArrayLike,
    B: ArrayLike,
    *,
    bandwidth: float,
    damping: float = 0.9,
    sample_time: float,
    aux_poles: Sequence[float] = (),
    integrator: bool = True,
    open_nyquist: bool = False,
    min_modulus_margin: float = MIN_MODULUS_MARGIN,
) -> RstDesign:
    """Pole placement of ``P`` (:func:`closed_loop_poly`) on ``B/A`` (``B`` the full numerator,
    ``B[0] = 0``); see the module docstring for the equations. Raises ``ParameterError`` (one
    line) for a bad specification, a model that is not coprime, ``B(1) = 0``, or a design whose
    modulus margin is below ``min_modulus_margin`` (no detuning in this first part)."""
    a = trim(check_monic(A, "A"))
    b = trim(as_poly(B, "B"))
    if b[0] != 0.0:
        raise ParameterError(
            f"B[0] must be 0 (B is the full numerator q^-d B' with the one-sample computation "
            f"delay), got B = {b.tolist()}"
        )
    if (isinstance(min_modulus_margin, bool) or not isinstance(min_modulus_margin, int | float)
            or not 0.0 <= min_modulus_margin <= 1.0):  # fmt: skip
        raise ParameterError(f"min_modulus_margin must be in [0, 1], got {min_modulus_margin!r}")
    P = closed_loop_poly(bandwidth, damping, sample_time, aux_poles)
    hs = np.array(INTEGRATOR if integrator else (1.0,))
    hr = np.array(NYQUIST_OPENING if open_nyquist else (1.0,))
    s_prime, r_prime = solve_bezout(pmul(a, hs), pmul(b, hr), P)
    s_prime[0] = 1.0  # exactly: P[0] = 1, (B Hr)[0] = 0; the solve gives it to rounding
    S = pmul(hs, s_prime)
    R = pmul(hr, r_prime)
    b1 = float(np.sum(b))
    if abs(b1) <= 1e-12 * float(np.sum(np.abs(b))):
        raise ParameterError(f"B(1) = 0 (a zero at z = 1): no static gain to set, B = {b.tolist()}")
    T = np.array([float(np.sum(P)) / b1])
    ctrl = RST.of(R, S, T)
    m = margins(a, b, ctrl)
    if m.modulus_margin < min_modulus_margin:
        raise ParameterError(
            f"modulus margin dM = {m.modulus_margin:.4g} < min_modulus_margin "
            f"{min_modulus_margin:g} (at {m.modulus_frequency:.4g} rad/sample): lower the "
            "bandwidth, add damping or auxiliary poles"
        )
    return RstDesign(
        R=R.tolist(),
        S=S.tolist(),
        T=T.tolist(),
        P=P.tolist(),
        poles=[[float(z.real), float(z.imag)] for z in roots(P)],
        modulus_margin=m.modulus_margin,
        delay_margin_s=m.delay_margin_samples * sample_time,
        delay_margin_samples=m.delay_margin_samples,
        bandwidth=float(bandwidth),
        damping=float(damping),
        sample_time=float(sample_time),
        aux_poles=[float(z) for z in aux_poles],
        integrator=integrator,
        open_nyquist=open_nyquist,
        crossovers=list(m.crossovers),
    )
