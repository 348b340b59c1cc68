"""The performance of a controller on a loop: predicted on a model, measured on the live loop.

Whorton & Calise, 002_9320b30c42cb609b.txt, "2. BACKGROUND", eq. (1): the achieved performance
``‖J(P, Cp)‖`` is bounded by the nominal one ``‖J(P̂, Cp)‖`` plus the *performance differential*
``‖J(P̂, Cp) − J(P, Cp)‖``; "4. ITERATIVE CONTROL REDESIGN EXAMPLES": "the output and control
costs for performance assessment are evaluated from the mean-square closed-loop output response to
white noise inputs and the mean-square control signal". Here ``J = var(y) + ρ var(u)``.

The loop: model ``A y = B u + C e`` (``B`` the full numerator, ``B[0] = 0``), controller
``S u_c = T r − R y`` (:class:`clid_ros.core.poly.RST`), ``P = A S + B R``. The excitation ``x``
enters as :class:`clid_ros.core.closedloop.ControllerStep` adds it:

* ``setpoint``: ``r = setpoint + x``, ``u = u_c``: ``y = B T / P x``, ``u = A T / P x``;
* ``actuator``: ``r = setpoint``, ``u = u_c + x``: ``y = B S / P x``, ``u = A S / P x``

(the controller with ``T = S``, :meth:`RST.for_injection`, makes both one formula). The white
noise ``e`` of variance ``σ²`` adds ``y = C S / P e`` and ``u = −C R / P e``
(001_d05c7d16d2c69aac.txt, "Notations": ``Syp``, ``Sup``). A constant setpoint only moves the
means (the loop is linear, taken in steady state): the variances do not depend on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .errors import DataError, ModelError, ParameterError
from .poly import (
    RST,
    TransferFunction,
    as_poly,
    char_poly,
    h2_norm_sq,
    is_schur_stable,
    pmul,
    roots,
    trim,
)

#: the variances of a simulated excitation are taken after this fraction of its length
TRANSIENT_FRACTION = 10


@dataclass(frozen=True)
class Performance:
    """Variances (about the mean) of the loop's output ``y`` and plant input ``u``."""

    output_variance: float
    input_variance: float

    def cost(self, rho: float) -> float:
        """``J = var(y) + ρ var(u)`` (002_9320b30c42cb609b.txt, "4. ITERATIVE CONTROL REDESIGN
        EXAMPLES": output and control costs)."""
        return self.output_variance + _rho(rho) * self.input_variance

    def as_dict(self) -> dict[str, Any]:
        return {"output_variance": self.output_variance, "input_variance": self.input_variance}


def _rho(rho: Any) -> float:
    if isinstance(rho, bool) or not isinstance(rho, int | float) or not math.isfinite(rho):
        raise ParameterError(f"rho must be a finite number >= 0, got {rho!r}")
    if rho < 0.0:
        raise ParameterError(f"rho must be >= 0, got {rho!r}")
    return float(rho)


def _variance(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    if value < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {value!r}")
    return float(value)


#: impulse-response length of the H2 norms: at least this, more for a slow loop
H2_MIN_SAMPLES = 256
#: the impulse response is taken until the slowest pole's envelope ``|z|ⁿ`` is ``e^-72``
#: (twice ``e^-36 ≈ 2e-16``: room for the ``nᵐ`` of repeated poles)
H2_DECAY = 72.0
H2_MAX_SAMPLES = 2_000_000


def _h2(num: ArrayLike, P: ArrayLike) -> float:
    """``‖num/P‖²₂`` from the impulse response (``poly.h2_norm_sq``), long enough for the slowest
    pole ``z`` of a stable ``P`` to decay by ``e^-72`` (``|z|ⁿ``), at least
    :data:`H2_MIN_SAMPLES` (a fixed 20,000 samples made a DMC loop's prediction take 25 ms; the
    designer computes hundreds)."""
    den = np.asarray(P, dtype=float)
    zmax = float(np.max(np.abs(roots(den)))) if trim(den).size > 1 else 0.0
    n = H2_MIN_SAMPLES if zmax <= 0.0 else max(H2_MIN_SAMPLES,
                                               math.ceil(-H2_DECAY / math.log(zmax)))  # fmt: skip
    if n > H2_MAX_SAMPLES:
        raise ParameterError(
            f"the closed loop is too slow for its variances (a pole at |z| = {zmax:.8g})"
        )
    return h2_norm_sq(TransferFunction(np.asarray(num, dtype=float), den), n)


def predict_performance(
    A: ArrayLike,
    B: ArrayLike,
    rst: RST,
    *,
    injection: str,
    excitation: ArrayLike | None = None,
    excitation_variance: float = 1.0,
    noise_variance: float = 0.0,
    C: ArrayLike | None = None,
    setpoint: float = 0.0,
) -> Performance:
    """Predicted variances of ``y`` and ``u`` of the loop (model ``B/A``, controller ``rst``).

    Excitation part: with ``excitation`` (a sequence, e.g. the PRBS the loop runs) the responses
    ``y = B T'/P x`` and ``u = A T'/P x`` (``T' = T`` or ``S``, see the module docstring) are
    computed by ``scipy.signal.lfilter`` and their variances taken after the first
    ``len // 10`` samples (the transient from rest); without it ``x`` is white of variance
    ``excitation_variance``: ``σx² ‖B T'/P‖²₂`` and ``σx² ‖A T'/P‖²₂`` (``poly.h2_norm_sq``).
    Noise part, added: ``σ² ‖C S/P‖²₂`` on ``y``, ``σ² ‖C R/P‖²₂`` on ``u`` (``σ²`` =
    ``noise_variance``, ``C = 1`` if None). Raises ``ParameterError`` for a bad setting or a closed
    loop unstable on the model (the variances are infinite).
    """
    from scipy.signal import lfilter

    if not isinstance(rst, RST):
        raise ParameterError(f"rst must be an RST, got {type(rst).__name__}")
    try:
        a = as_poly(A, "A")
        b = as_poly(B, "B")
        c = np.array([1.0]) if C is None else as_poly(C, "C")
        ctrl = rst.for_injection(injection)
    except ModelError as exc:
        raise ParameterError(str(exc)) from exc
    sx2 = _variance("excitation_variance", excitation_variance)
    s2 = _variance("noise_variance", noise_variance)
    if isinstance(setpoint, bool) or not isinstance(setpoint, int | float):
        raise ParameterError(f"setpoint must be a number, got {setpoint!r}")
    if not math.isfinite(setpoint):
        raise ParameterError(f"setpoint must be finite, got {setpoint!r}")
    P = char_poly(a, b, ctrl)
    if not is_schur_stable(P):
        raise ParameterError(
            "the closed loop is unstable on the model (P = A S + B R has a root on or outside the "
            "unit circle): its variances are infinite"
        )
    num_y, num_u = pmul(b, ctrl.T), pmul(a, ctrl.T)
    if excitation is None:
        vy, vu = sx2 * _h2(num_y, P), sx2 * _h2(num_u, P)
    else:
        x = np.asarray(excitation, dtype=float)
        if x.ndim != 1 or x.size < 2 * TRANSIENT_FRACTION:
            raise ParameterError(
                f"excitation must be a 1-D sequence of at least {2 * TRANSIENT_FRACTION} samples, "
                f"got shape {x.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise ParameterError("excitation must be finite")
        skip = x.size // TRANSIENT_FRACTION
        vy = float(np.var(np.asarray(lfilter(num_y, P, x))[skip:]))
        vu = float(np.var(np.asarray(lfilter(num_u, P, x))[skip:]))
    if s2 > 0.0:
        vy += s2 * _h2(pmul(c, ctrl.S), P)
        vu += s2 * _h2(pmul(c, ctrl.R), P)
    return Performance(output_variance=float(vy), input_variance=float(vu))


def measured_performance(y: ArrayLike, u: ArrayLike) -> Performance:
    """Sample variances (about the mean, ``1/N Σ (x − x̄)²``) of recorded ``y`` and ``u``.
    Raises ``DataError`` for empty, unequal-length or non-finite samples."""
    yy = np.asarray(y, dtype=float)
    uu = np.asarray(u, dtype=float)
    if yy.ndim != 1 or uu.shape != yy.shape or yy.size < 2:
        raise DataError(
            f"y and u must be 1-D arrays of equal length >= 2, got shapes {yy.shape}, {uu.shape}"
        )
    if not (np.all(np.isfinite(yy)) and np.all(np.isfinite(uu))):
        raise DataError("y and u must be finite")
    return Performance(output_variance=float(np.var(yy)), input_variance=float(np.var(uu)))


def performance_differential(predicted: Performance, measured: Performance, rho: float) -> float:
    """``|J(P̂, C) − J(P, C)|`` with ``J = var(y) + ρ var(u)`` (002_9320b30c42cb609b.txt,
    "2. BACKGROUND", eq. (1): the performance differential)."""
    r = _rho(rho)
    return abs(predicted.cost(r) - measured.cost(r))
