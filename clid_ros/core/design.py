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

:func:`design_rst` refuses a design whose modulus margin is below ``min_modulus_margin`` (default
0.5) with a ``ParameterError`` stating ΔM.

:func:`design` is the generic entry point for the three laws of the controller node (``rst``,
``pid``, ``dmc``), each with one *authority* number (:data:`AUTHORITY`), returning a
:class:`Design`: the controller as ``make_controller`` settings, its RST, the closed-loop poles on
the model, the dominant pole's bandwidth and both margins. Below ``min_modulus_margin`` (or with a
closed loop that is unstable on the model, or an RST whose ``S`` is unstable) it detunes: the
authority steps toward less authority (× 0.8 for the rst bandwidth, × 1.25 for the pid λ and the
dmc Λ), at most :data:`MAX_DETUNE_STEPS` steps, until the design holds; otherwise (or with
``detune=False``) ``ParameterError``, one line.

* ``pid``: IMC-PID with filter (Rivera, Morari & Skogestad 1986, ``controllers.imc_pid_fopdt``; seed
  000_fd42851cc57276d6.txt, "ITCLI": "PI-PID-PID with filter controllers tuned using the IMC tuning
  rules") on the first-order-plus-dead-time reduction :func:`fopdt_from_model`, λ the authority.
* ``dmc``: the DMC of 000_fd42851cc57276d6.txt, "Example 1" with its step-response model replaced
  by the identified model's step response (``controllers.step_response_from_tf``), move
  suppression Λ the authority.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .controllers import (
    DMC,
    Controller,
    RSTController,
    imc_pid_fopdt,
    imc_tuning_fopdt,
    step_response_from_tf,
)
from .errors import ModelError, ParameterError
from .poly import (
    RST,
    FloatArray,
    as_poly,
    char_poly,
    check_monic,
    dc_gain,
    is_schur_stable,
    pmul,
    roots,
    sensitivities,
    step_response,
    trim,
)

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


# -- the generic design: rst, pid, dmc ------------------------------------------------------------

#: what the authority number of each method is
AUTHORITY = {
    "rst": "bandwidth w0 [rad/s] (higher = more authority)",
    "pid": "IMC lambda [s] (lower = more authority)",
    "dmc": "move suppression Lambda (lower = more authority)",
}
#: one detuning step: the factor applied to the authority (toward less authority)
DETUNE_FACTOR = {"rst": 0.8, "pid": 1.25, "dmc": 1.25}
#: at most this many detuning steps
MAX_DETUNE_STEPS = 30
#: a step response counts as settled when it stays within this fraction of its final value
SETTLE_TOLERANCE = 1e-3
#: the longest step response a pid/dmc design computes (samples)
MAX_MODEL_HORIZON = 2000
#: DMC defaults (the fopdt_mpc scenario's, Rivera 000_fd42851cc57276d6.txt, "Example 1")
DMC_DEFAULTS = {"p": 50, "m": 5, "gamma": 1.0}
#: θ grid of the FOPDT fit before refinement
FOPDT_GRID = 200

_OPTIONS = {
    "rst": {"damping", "aux_poles", "integrator", "open_nyquist"},
    "pid": {"u_min", "u_max", "b", "c", "anti_windup", "hold_delay"},
    "dmc": {"p", "m", "gamma", "model_horizon", "u_min", "u_max"},
}


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class Design:
    """A controller designed on a model (:func:`design`), with its closed loop on that model."""

    method: str
    #: the authority actually used (after detuning), :data:`AUTHORITY`
    authority: float
    requested_authority: float
    detuned: bool
    #: ``{"type", "settings"}``: ``make_controller(type, **settings)`` rebuilds it
    controller: dict[str, Any]
    #: its (unconstrained) RST, q⁻¹
    R: list[float]
    S: list[float]
    T: list[float]
    #: roots of ``A S + B R`` as [re, im], by decreasing modulus (dominant first)
    poles: list[list[float]]
    #: ``|ln z_dom| / Ts`` of the dominant closed-loop pole [rad/s] (inf: all poles at 0)
    bandwidth: float
    modulus_margin: float
    delay_margin_s: float | None
    delay_margin_samples: float | None
    #: method specifics (rst: damping, aux_poles, P, …; pid: the FOPDT k, tau, theta and the IMC
    #: kc, ti, td, tf; dmc: p, m, gamma, lam, model_horizon), and for all: sample_time, crossovers
    extra: dict[str, Any] = field(default_factory=dict)

    def rst(self) -> RST:
        return RST.of(self.R, self.S, self.T)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready (an infinite bandwidth or delay margin is ``null``)."""
        return {
            "method": self.method,
            "authority": self.authority,
            "requested_authority": self.requested_authority,
            "detuned": self.detuned,
            "controller": self.controller,
            "R": self.R,
            "S": self.S,
            "T": self.T,
            "poles": self.poles,
            "bandwidth": _finite(self.bandwidth),
            "modulus_margin": self.modulus_margin,
            "delay_margin_s": self.delay_margin_s,
            "delay_margin_samples": self.delay_margin_samples,
            "extra": self.extra,
        }


def _check_number(name: str, value: Any, *, positive: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    if positive and value <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {value!r}")
    return float(value)


def _model(A: ArrayLike, B: ArrayLike) -> tuple[FloatArray, FloatArray]:
    try:
        a = trim(check_monic(A, "A"))
        b = trim(as_poly(B, "B"))
    except ModelError as exc:
        raise ParameterError(str(exc)) from exc
    if b[0] != 0.0:
        raise ParameterError(
            f"B[0] must be 0 (B is the full numerator q^-d B' with the one-sample computation "
            f"delay), got B = {b[:8].tolist()}"
        )
    if not np.any(b):
        raise ParameterError("B is zero: no input reaches the output, nothing to design")
    return a, b


def _check_stable_model(a: FloatArray, method: str) -> None:
    if not is_schur_stable(a):
        worst = float(np.max(np.abs(roots(a)))) if a.size > 1 else 0.0
        raise ParameterError(
            f"a {method} design needs a stable model (its step response must settle): A has a "
            f"root at |z| = {worst:.6g}"
        )


def settling_samples(B: ArrayLike, A: ArrayLike, tol: float = SETTLE_TOLERANCE,
                     max_samples: int = MAX_MODEL_HORIZON) -> int:  # fmt: skip
    """Samples ``n`` after which the step response of a stable ``B/A`` stays within
    ``tol·|k|`` of its final value ``k = B(1)/A(1)``: ``|y(j) − k| ≤ tol |k|`` for ``j ≥ n``
    (checked on ``4·max_samples`` samples). Raises ``ParameterError`` when ``n > max_samples``."""
    a, b = as_poly(A, "A"), as_poly(B, "B")
    k = dc_gain(b, a)
    y = step_response(b, a, 4 * max_samples)
    out = np.flatnonzero(np.abs(y - k) > tol * abs(k))
    n = int(out[-1]) + 1 if out.size else 0
    if n > max_samples:
        raise ParameterError(
            f"the model's step response does not settle within {max_samples} samples "
            f"(to {tol:g} of its final value): too slow a model for this sample time"
        )
    return n


def fopdt_from_model(A: ArrayLike, B: ArrayLike, sample_time: float) -> tuple[float, float, float]:
    """First-order-plus-dead-time reduction ``k e^{-θs}/(τs + 1)`` of a stable model ``B/A``.

    ``k = B(1)/A(1)``; ``(τ, θ)`` minimise the squared error between the model's sampled step
    response ``y(j)`` (``poly.step_response``, ``j = 0 … N``, ``N`` the settling time of
    :func:`settling_samples`, at least 20) and the FOPDT's

        ``y_F(j Ts) = k (1 − exp(−(j Ts − θ)/τ))`` for ``j Ts ≥ θ``, else 0

    (the nonlinear least-squares fit of the process reaction curve: Seborg, Edgar & Mellichamp,
    *Process Dynamics and Control*, ch. 7, "Fitting first-order-plus-time-delay models by
    nonlinear regression"). ``τ`` is found by a bounded scalar search (in ln τ) for each ``θ``;
    ``θ`` on a grid of ``[0, t50]`` (``t50``: first time the response reaches half its final
    value), refined by a bounded search around the best grid point.

    The one-sample computation delay (``B[0] = 0``) is *not* part of θ: the ZOH sampling of a
    continuous plant is strictly proper by itself and its step response at the sample instants is
    the continuous one (step invariance; ``plants.zoh_discretize``). So a model that is exactly
    the ZOH of ``k e^{-θs}/(τs+1)`` gives back ``(k, τ, θ)`` with zero residual; the digital
    controller's hold is accounted for where the PID is designed (:func:`design`, ``hold_delay``).

    On ``1/(s+1)^5`` (ITCLI, 000_fd42851cc57276d6.txt) at Ts = 1 the fit gives ``k = 1``,
    ``τ ≈ 2.61``, ``θ ≈ 2.60``; Skogestad's half rule (``controllers.half_rule_fopdt``) gives
    ``(1, 1.5, 3.5)``: the same ``τ + θ`` within 5 % (the mean residence time, 5 s), with more of
    it in the delay (the half rule is a deliberately conservative reduction for PI tuning).
    Raises ``ParameterError`` for an unstable or integrating model, or a zero static gain.
    """
    from scipy.optimize import least_squares, minimize_scalar

    ts = _check_number("sample_time", sample_time)
    a, b = _model(A, B)
    _check_stable_model(a, "FOPDT reduction (pid)")
    k = dc_gain(b, a)
    if k == 0.0 or not math.isfinite(k):
        raise ParameterError(f"the model's static gain B(1)/A(1) is {k!r}: no FOPDT reduction")
    n = max(settling_samples(b, a), 20)
    y = step_response(b, a, n + 1)
    t = np.arange(n + 1) * ts
    half = np.flatnonzero(y / k >= 0.5)
    t50 = float(t[half[0]]) if half.size else float(t[-1])
    ltau_lo, ltau_hi = math.log(1e-3 * ts), math.log(10.0 * max(t[-1], ts))

    def sse(theta: float, ltau: float) -> float:
        model = k * (1.0 - np.exp(-np.maximum(t - theta, 0.0) / math.exp(ltau)))
        return float(np.sum((y - model) ** 2))

    def best_tau(theta: float) -> tuple[float, float]:
        res = minimize_scalar(lambda lt: sse(theta, lt), bounds=(ltau_lo, ltau_hi),
                              method="bounded", options={"xatol": 1e-12})  # fmt: skip
        return float(res.fun), float(res.x)

    grid = np.linspace(0.0, t50, FOPDT_GRID + 1)
    costs = [best_tau(float(th))[0] for th in grid]
    i = int(np.argmin(costs))
    lo, hi = float(grid[max(i - 1, 0)]), float(grid[min(i + 1, grid.size - 1)])
    theta, cost = float(grid[i]), costs[i]
    if hi > lo:
        res = minimize_scalar(lambda th: best_tau(th)[0], bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-12 * max(t50, ts)})  # fmt: skip
        if float(res.fun) <= cost:
            theta = float(res.x)
    ltau = best_tau(theta)[1]
    # polish (ln τ, θ) jointly (smooth near the optimum): the bounded searches stop at ~1e-8
    # relative; θ stays in [0, t50]
    fit = least_squares(
        lambda x: y - k * (1.0 - np.exp(-np.maximum(t - x[1], 0.0) / math.exp(x[0]))),
        [ltau, min(max(theta, 0.0), t50)], bounds=([-np.inf, 0.0], [np.inf, max(t50, 1e-300)]),
        method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15,
    )  # fmt: skip
    if sse(float(fit.x[1]), float(fit.x[0])) <= sse(theta, ltau):
        ltau, theta = float(fit.x[0]), float(fit.x[1])
    return float(k), math.exp(ltau), theta


def _bandwidth(poles: NDArray[np.complex128], ts: float) -> float:
    if poles.size == 0 or abs(poles[0]) == 0.0:
        return math.inf
    return abs(cmath.log(complex(poles[0]))) / ts


class _Candidate:
    """One design at one authority: the controller and what ``design`` reports of it."""

    def __init__(self, controller: Controller, extra: dict[str, Any]) -> None:
        self.controller = controller
        self.extra = extra


def _rst_candidate(a: FloatArray, b: FloatArray, ts: float, w0: float,
                   opts: dict[str, Any]) -> _Candidate:  # fmt: skip
    d = design_rst(a, b, bandwidth=w0, damping=opts.get("damping", 0.9), sample_time=ts,
                   aux_poles=opts.get("aux_poles", ()), integrator=opts.get("integrator", True),
                   open_nyquist=opts.get("open_nyquist", False),
                   min_modulus_margin=0.0)  # fmt: skip
    extra = {"damping": d.damping, "aux_poles": d.aux_poles, "P": d.P,
             "integrator": d.integrator, "open_nyquist": d.open_nyquist}  # fmt: skip
    # an unstable S is refused here (ParameterError): the detuning goes on
    return _Candidate(RSTController(d.rst()), extra)


def _pid_candidate(fopdt: tuple[float, float, float], ts: float, lam: float,
                   opts: dict[str, Any]) -> _Candidate:  # fmt: skip
    k, tau, theta = fopdt
    hold = opts.get("hold_delay", True)
    theta_d = theta + (0.5 * ts if hold else 0.0)
    settings = {
        key: opts[key] for key in ("u_min", "u_max", "b", "c", "anti_windup") if key in opts
    }
    pid = imc_pid_fopdt(k, tau, theta_d, lam, ts, **settings)
    tuning = imc_tuning_fopdt(k, tau, theta_d, lam)
    extra = {"k": k, "tau": tau, "theta": theta, "theta_design": theta_d, "hold_delay": hold,
             **tuning.as_dict()}  # fmt: skip
    return _Candidate(pid, extra)


def _dmc_candidate(step: FloatArray, lam: float, opts: dict[str, Any]) -> _Candidate:
    p = opts.get("p", DMC_DEFAULTS["p"])
    m = opts.get("m", DMC_DEFAULTS["m"])
    gamma = opts.get("gamma", DMC_DEFAULTS["gamma"])
    dmc = DMC(step_response=step, p=p, m=m, gamma=gamma, lam=lam, u_min=opts.get("u_min"),
              u_max=opts.get("u_max"))  # fmt: skip
    extra = {"p": dmc.p, "m": dmc.m, "gamma": dmc.gamma, "lam": dmc.lam,
             "model_horizon": int(step.size)}  # fmt: skip
    return _Candidate(dmc, extra)


def _check_options(method: str, options: dict[str, Any]) -> None:
    unknown = sorted(set(options) - _OPTIONS[method])
    if unknown:
        raise ParameterError(
            f"unknown {method} option(s) {unknown}; allowed: {sorted(_OPTIONS[method])}"
        )
    for key in ("integrator", "open_nyquist", "hold_delay"):
        if key in options and not isinstance(options[key], bool):
            raise ParameterError(f"{key} must be true or false, got {options[key]!r}")


def design(
    method: str,
    A: ArrayLike,
    B: ArrayLike,
    *,
    sample_time: float,
    authority: float,
    min_modulus_margin: float = MIN_MODULUS_MARGIN,
    detune: bool = True,
    **options: Any,
) -> Design:
    """Design a ``method`` controller (``rst``, ``pid`` or ``dmc``) on the model ``B/A`` (``B`` the
    full numerator, ``B[0] = 0``) at ``authority`` (:data:`AUTHORITY`).

    Options: rst ``damping=0.9, aux_poles=(), integrator=True, open_nyquist=False``
    (:func:`design_rst`); pid ``u_min, u_max, b, c, anti_windup`` (passed to ``PID``) and
    ``hold_delay=True`` (θ + Ts/2 in the IMC rule for the sample-and-hold of the digital PID,
    Åström & Wittenmark, *Computer-Controlled Systems*, "the hold as a delay of h/2"); dmc ``p=50,
    m=5, gamma=1.0, model_horizon`` (default: :func:`settling_samples`, at least ``p``),
    ``u_min, u_max``.

    The design holds when the closed loop ``A S + B R`` is stable, ``S`` is stable (the controller
    node refuses an unstable one) and the modulus margin is ``≥ min_modulus_margin``. Otherwise,
    with ``detune`` the authority is multiplied by :data:`DETUNE_FACTOR` (toward less authority)
    up to :data:`MAX_DETUNE_STEPS` times; without it, or when no step holds, ``ParameterError``
    (one line). A bad specification or model raises ``ParameterError`` at once.
    """
    try:
        return _design(method, A, B, sample_time=sample_time, authority=authority,
                       min_modulus_margin=min_modulus_margin, detune=detune,
                       **options)  # fmt: skip
    except ModelError as exc:  # a polynomial the numerics cannot use: a bad model, one line
        raise ParameterError(f"{method} design: {exc}") from exc
    except (np.linalg.LinAlgError, FloatingPointError) as exc:
        raise ParameterError(
            f"{method} design: numerically impossible on this model ({exc})"
        ) from exc


def _design(
    method: str,
    A: ArrayLike,
    B: ArrayLike,
    *,
    sample_time: float,
    authority: float,
    min_modulus_margin: float,
    detune: bool,
    **options: Any,
) -> Design:
    if method not in AUTHORITY:
        raise ParameterError(f"method must be one of {sorted(AUTHORITY)}, got {method!r}")
    ts = _check_number("sample_time", sample_time)
    auth0 = _check_number("authority", authority)
    if (isinstance(min_modulus_margin, bool) or not isinstance(min_modulus_margin, int | float)
            or not 0.0 <= min_modulus_margin <= 1.0):  # fmt: skip
        raise ParameterError(f"min_modulus_margin must be in [0, 1], got {min_modulus_margin!r}")
    if not isinstance(detune, bool):
        raise ParameterError(f"detune must be true or false, got {detune!r}")
    _check_options(method, options)
    a, b = _model(A, B)
    build: Callable[[float], _Candidate]
    if method == "rst":
        build = lambda w0: _rst_candidate(a, b, ts, w0, options)  # noqa: E731
    elif method == "pid":
        fopdt = fopdt_from_model(a, b, ts)
        build = lambda lam: _pid_candidate(fopdt, ts, lam, options)  # noqa: E731
    else:
        _check_stable_model(a, "dmc")
        p = options.get("p", DMC_DEFAULTS["p"])
        if "model_horizon" in options:
            n = options["model_horizon"]
        else:
            n = max(settling_samples(b, a), p if isinstance(p, int) else 1)
        step = step_response_from_tf(b, a, n)
        build = lambda lam: _dmc_candidate(step, lam, options)  # noqa: E731
    auth = auth0
    steps = MAX_DETUNE_STEPS if detune else 0
    why = ""
    for k in range(steps + 1):
        if k:
            auth *= DETUNE_FACTOR[method]
        try:
            cand = build(auth)
        except ParameterError as exc:
            if k == 0 and "unstable controller" not in str(exc):
                raise
            why = f"{exc}"
            continue
        rst = cand.controller.to_rst()
        P = trim(char_poly(a, b, rst))
        P = trim(P, 1e-13 * float(np.max(np.abs(P))))
        if not is_schur_stable(P):
            worst = float(np.max(np.abs(roots(P))))
            why = f"the closed loop is unstable on the model (a pole at |z| = {worst:.4g})"
            continue
        m = margins(a, b, rst)
        if m.modulus_margin < min_modulus_margin:
            why = (f"modulus margin dM = {m.modulus_margin:.4g} < min_modulus_margin "
                   f"{min_modulus_margin:g} (at {m.modulus_frequency:.4g} rad/sample)")  # fmt: skip
            continue
        poles = roots(P)
        poles = poles[np.argsort(-np.abs(poles), kind="stable")]
        dm = m.delay_margin_samples
        extra = dict(cand.extra)
        extra["crossovers"] = list(m.crossovers)
        extra["sample_time"] = ts
        desc = cand.controller.description()
        return Design(
            method=method,
            authority=float(auth),
            requested_authority=auth0,
            detuned=k > 0,
            controller={"type": desc["type"], "settings": desc["settings"]},
            R=rst.R.tolist(),
            S=rst.S.tolist(),
            T=rst.T.tolist(),
            poles=[[float(z.real), float(z.imag)] for z in poles],
            bandwidth=_bandwidth(poles, ts),
            modulus_margin=m.modulus_margin,
            delay_margin_s=_finite(dm * ts),
            delay_margin_samples=_finite(dm),
            extra=extra,
        )
    name = {"rst": "bandwidth", "pid": "lambda", "dmc": "Lambda"}[method]
    if not detune:
        raise ParameterError(f"{method} design at {name} = {auth0:g}: {why} (detune is off)")
    raise ParameterError(
        f"{method} design: {why} at {name} = {auth:.4g} after {steps} detuning steps from {auth0:g}"
    )
