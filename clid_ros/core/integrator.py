"""Closed-loop identification of a plant with an integrator (Landau, 001_d05c7d16d2c69aac.txt,
"Appendix": "How to identify in closed loop systems with integrators ?").

The plant has a known integrator and the controller ``S u = T r − R y`` (``T = S`` for an
excitation added at the actuator):

    G = q⁻ᵈ B / (A (1 − q⁻¹))

The appendix: "Replace the measured output by its variations", "the controller in the
predictor has to be modified", "one identifies the plant model without integrator". With the
output variations ``Δy(t) = y(t) − y(t−1)`` the loop seen from ``u`` to ``Δy`` has the plant
``G' = q⁻ᵈ B / A`` and, multiplying the control law by ``1 − q⁻¹``, the controller

    R' = R,   S' = S (1 − q⁻¹),   T' = T (1 − q⁻¹)        (S' u = T' r − R' Δy)

(an actuator excitation keeps ``T' = S'``). Its closed-loop polynomial is the loop's own:

    P = A S' + q⁻ᵈ B R' = A (1 − q⁻¹) S + q⁻ᵈ B R

so the CLOE family (CLOE, F-CLOE, AF-CLOE, X-CLOE; RLS as the open-loop baseline) identifies
``A`` and ``B`` on ``(Δy, r, u)`` with ``(R', S', T')`` unchanged, and the model is reported with
the integrator: ``A_full = A (1 − q⁻¹)``. The parameters θ̂ (and ``theta_std``,
``theta_covariance``) are those of ``A`` and ``B`` *without* the integrator: ``A_full`` is a
fixed linear map of them (``a_full,i = a_i − a_{i−1}``), the integrator itself is not estimated.

**The first sample.** ``Δy(0) = 0``: the loop is taken at rest at its first sample
(``y(−1) = y(0)``). A loop started from rest (``clid simulate``, the scenarios) has ``y(0) = 0``
without noise, so nothing is lost; a loop at an operating point gives no false step. After a
non-finite ``y`` (a gap, a missing measurement) the next ``Δy`` is non-finite too: one more
sample without a parameter update (the predictor goes on).

**X-CLOE.** Its noise model is that of the differenced equation ``A Δy = q⁻ᵈ B u + C e``, i.e. a
plant ``A (1 − q⁻¹) y = q⁻ᵈ B u + C e`` (ARIMAX: an integrated disturbance). White measurement
noise on ``y`` gives ``C = A (1 − q⁻¹)``, a root on the unit circle that ``C`` of order ``nc``
cannot be: there X-CLOE is an approximation (see README, "Plants with an integrator").

**Validation** uses the loop with the integrator: the full model ``(A_full, B)``, the original
controller ``(R, S, T)`` and the measured ``y`` (:meth:`Integrator.full_model`), the loop the user
has; its closed-loop polynomial is the same ``P`` as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ModelError
from .poly import RST, FloatArray, as_poly, pmul

#: ``1 − q⁻¹``
DIFFERENCE = np.array([1.0, -1.0])


def check_controller(ctrl: RST) -> None:
    """Refuse a controller that cannot hold a loop with an integrating plant: ``R(1) = 0`` puts
    a root at ``z = 1`` in ``P = A (1 − q⁻¹) S + q⁻ᵈ B R`` whatever ``A`` and ``B`` (no stable
    loop to identify). ``S(0) = 0`` is refused by :meth:`RST.of` already (``S'`` keeps ``s0``).

    Raises
    ------
    ModelError
        One line naming the controller's ``R``.
    """
    r1 = float(np.sum(ctrl.R))
    if abs(r1) <= 1e-12 * max(float(np.sum(np.abs(ctrl.R))), 1e-300):
        raise ModelError(
            f"integrator: the controller has R(1) = 0 (R = {ctrl.R.tolist()}): with an "
            "integrating plant its closed loop A(1-q^-1)S + q^-d B R has a root at z = 1, "
            "there is no stable loop to identify"
        )


def predictor_controller(ctrl: RST) -> RST:
    """``(R, S, T) → (R, S (1 − q⁻¹), T (1 − q⁻¹))``: the controller of the loop ``u → Δy``
    (module docstring; ``ctrl`` as the predictor sees it, ``T = S`` at the actuator, so that
    ``T' = S'`` there too). Raises :class:`ModelError` (:func:`check_controller`)."""
    check_controller(ctrl)
    return RST.of(ctrl.R, pmul(ctrl.S, DIFFERENCE), pmul(ctrl.T, DIFFERENCE))


def with_integrator(A: ArrayLike) -> FloatArray:
    """``A_full = A (1 − q⁻¹)``: the model's denominator with the integrator."""
    return pmul(as_poly(A, "A"), DIFFERENCE)


def variations(y: ArrayLike, previous: float | None = None) -> tuple[NDArray[np.float64], float]:
    """``Δy(t) = y(t) − y(t−1)`` with ``y(−1) = previous`` (None: ``y(0)``, the loop at rest at
    its first sample: ``Δy(0) = 0``); returns ``(Δy, y(last))`` for the next call (chunk-safe:
    chunks give the one-shot result). A non-finite ``y`` gives a non-finite ``Δy`` there and at
    the next sample."""
    yy = np.asarray(y, dtype=float)
    if yy.size == 0:
        return yy.copy(), (math.nan if previous is None else previous)
    prev = float(yy[0]) if previous is None else previous
    dy = np.empty_like(yy)
    dy[0] = yy[0] - prev
    dy[1:] = yy[1:] - yy[:-1]
    return dy, float(yy[-1])


@dataclass
class Integrator:
    """The transform of one identification: the original controller (as the predictor sees
    it), the transformed one, and the last ``y`` seen (the state of :meth:`variations`)."""

    controller: RST
    predictor: RST = field(init=False)
    previous: float | None = None

    def __post_init__(self) -> None:
        self.predictor = predictor_controller(self.controller)

    def reset(self) -> None:
        """The next sample is a first one (``Δy = 0``)."""
        self.previous = None

    def variations(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Δy`` of consecutive samples ``y`` following those seen (:func:`variations`)."""
        dy, self.previous = variations(y, self.previous)
        return dy

    def variation(self, y: float) -> float:
        """One sample's ``Δy`` (as :meth:`variations` of one element)."""
        return float(self.variations(np.array([y]))[0])

    def full_model(self, A: ArrayLike, B: ArrayLike) -> tuple[FloatArray, FloatArray, RST]:
        """The loop with the integrator: ``(A (1 − q⁻¹), B, original controller)``."""
        return with_integrator(A), np.asarray(B, dtype=float), self.controller

    def report(self, res: dict[str, Any]) -> dict[str, Any]:
        """The result JSON with the integrator: ``A`` becomes ``A (1 − q⁻¹)``, ``na`` stays the
        order identified (without the integrator), ``A_without_integrator`` and
        ``integrator: true`` are added, ``controller`` is the original one (as the predictor of
        the loop with the integrator sees it)."""
        if res.get("A") is None:
            return res
        res["A_without_integrator"] = res["A"]
        res["A"] = with_integrator(res["A"]).tolist()
        res["integrator"] = True
        res["controller"] = self.controller.as_dict()
        res["predictor_controller"] = self.predictor.as_dict()
        return res


def make(ctrl: RST | None, enabled: bool) -> Integrator | None:
    """The transform when ``enabled`` (raises :class:`ModelError` for a controller that does
    not fit, or none: the transform needs the controller)."""
    if not enabled:
        return None
    if ctrl is None:
        raise ModelError("integrator: the transform needs the controller (R, S, T)")
    return Integrator(ctrl)
