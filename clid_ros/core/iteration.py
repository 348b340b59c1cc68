"""Iterative closed-loop identification and controller redesign (seed 002's algorithm).

Whorton & Calise, 002_9320b30c42cb609b.txt, "4. Iterative control redesign": identify the plant
in closed loop under a low-authority controller, design *a set* of controllers of increasing
authority on the new model, evaluate the performance differential of each (eq. 1: the achieved
performance is bounded by the nominal one plus ``‖J(P, C) − J(P̂, C)‖``), deploy the highest
authority whose differential stays under a threshold, identify again; "repeat until desired
performance is attained". The seed's J is the mean-square output and control response; here
``J = var y + ρ var u`` (:mod:`clid_ros.core.performance`).

One iteration ``i`` is one controller ``C_i`` in force on the loop:

* ``C_0`` is designed on the *a priori* model: the true plant with its static gain and time
  constants off by ``E`` (:func:`perturbed_model`; seed 002's examples start from "50 % error"),
  at the lowest authority ``FROM``;
* under ``C_i`` the estimator identifies ``P̂_i`` (its result JSON); the designer measures
  ``var y``, ``var u`` over the same samples and compares them with what the design model
  predicted for ``C_i`` under the excitation that was applied: the performance differential
  ``|J(P̂_{i−1}, C_i) − J(P, C_i)|`` (``J(P, ·)`` measured on the real loop, the only way to
  know it);
* decisions, in this order: an identification that failed validation stops the iteration (the
  controller in force stays); ``i ≥ 1`` with a relative differential above ``threshold`` goes back
  to ``C_{i−1}`` and stops; ``i = K`` or ``C_i`` at the target authority ``TO`` stops; otherwise
  candidates at authorities from ``C_i``'s to ``TO`` (geometric steps) are designed on ``P̂_i``,
  and the highest whose margins hold on ``P̂_i`` and whose *predicted* differential — the spread
  of ``J(P̃, C)`` over models ``P̃`` drawn from ``θ̂ ± σ̂`` (the estimator's ``theta_std``) —
  stays under ``threshold`` is deployed as ``C_{i+1}``.

Noise: the estimator's mean squared closed-loop error ``σ²_ε`` (``error_variance``) is the part
of ``y`` the model does not explain; with ``ε = C S/P e`` (001_d05c7d16d2c69aac.txt, "CLOE
analysis – Stochastic environment") the innovation variance is ``σ̂² = σ²_ε / ‖Ĉ S/P̂‖²₂`` under
the controller it was measured with, and a new controller's predicted noise part is
``σ̂² ‖Ĉ S'/P̂'‖²`` (``Ĉ = 1`` when the algorithm gives no noise model).

No ROS import: the ``designer`` node (:mod:`clid_ros.nodes.designer`) feeds it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .design import AUTHORITY, Design, design
from .errors import ClidError, ParameterError
from .estimators import PlantModel
from .performance import (
    TRANSIENT_FRACTION,
    Performance,
    measured_performance,
    performance_differential,
    predict_performance,
)
from .poly import RST, FloatArray, TransferFunction, char_poly, h2_norm_sq, pmul, roots

METHODS = tuple(AUTHORITY)
#: per controller kind of a scenario: the design method and its default FROM:TO authority
DEFAULT_AUTHORITY: dict[str, tuple[float, float]] = {
    "rst": (0.3, 0.5),  # bandwidth [rad/s]
    "pid": (10.0, 3.5),  # IMC λ [s]
    "dmc": (20.0, 1.0),  # move suppression Λ
}
VALIDATION_GATES = ("statistical", "all")
POOLS = ("authority", "all", "none")
#: the verdict of the ``statistical`` gate: seed 001's "1) Statistical Model Validation", the
#: uncorrelation test |RN(i)| <= 2.17/sqrt(N) (001_d05c7d16d2c69aac.txt, "Validation of Models
#: Identified in Closed Loop")
STATISTICAL = ("uncorrelation",)
#: models drawn from θ̂ ± σ̂ for a candidate's predicted performance differential
UNCERTAINTY_DRAWS = 24


def more_authority(method: str, a: float, b: float) -> bool:
    """True if authority ``a`` is strictly more than ``b`` for ``method`` (bandwidth up, λ/Λ
    down)."""
    return a > b if method == "rst" else a < b


def perturbed_model(A: ArrayLike, B: ArrayLike, error: float) -> tuple[FloatArray, FloatArray]:
    """The plant ``B/A`` with its static gain and its time constants multiplied by ``1 + E``.

    Each pole ``z = exp(s Ts)`` moves to ``exp(s Ts / (1 + E))`` (the continuous pole ``s``
    divided by ``1 + E``: every time constant ``1/|s|`` times ``1 + E``, damping unchanged;
    a pole on the negative real axis, which no continuous pole maps to, is kept). The numerator
    keeps its shape (zeros and delay) and is scaled so that ``B'(1)/A'(1) = (1 + E) B(1)/A(1)``.
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(B, dtype=float)
    if not (isinstance(error, int | float) and math.isfinite(error) and error > -1.0):
        raise ParameterError(f"initial model error must be a finite number > -1, got {error!r}")
    z = roots(a).astype(complex)
    keep = (np.abs(z.imag) < 1e-12) & (z.real <= 0.0)
    z2 = np.where(keep, z, np.exp(np.log(np.where(keep, 1.0, z)) / (1.0 + error)))
    a2 = np.real(np.poly(z2)) if z2.size else np.array([1.0])
    b1, a1 = float(np.sum(b)), float(np.sum(a))
    if abs(b1) < 1e-300 or abs(a1) < 1e-300:
        raise ParameterError("the plant has no finite non-zero static gain: cannot perturb it")
    gain = (1.0 + error) * b1 / a1
    b2 = b / b1 * gain * float(np.sum(a2))
    return a2, b2


@dataclass(frozen=True)
class IterationSettings:
    """What the designer is told (the ``designer`` node's parameters)."""

    method: str
    authority_from: float
    authority_to: float
    iterations: int = 3
    threshold: float = 0.3
    rho: float = 0.1
    min_modulus_margin: float = 0.5
    candidates: int = 6
    #: which validation verdicts must pass before a redesign: ``statistical`` (seed 001's
    #: statistical model validation, the uncorrelation test; its pole-closeness and time-domain
    #: validations compare with an auxiliary fit of the closed loop r -> y and a signal-to-noise
    #: figure, which a slow low-authority loop under noise fails with a valid model: simubf
    #: under C_0 had pole distance 0.42 and fit 33-47 % with θ within 0.04) or ``all``
    validation_gate: str = "statistical"
    #: at the target authority, a redesign on the pooled model is deployed only if it moves the
    #: dominant designed poles by more than this
    pole_tolerance: float = 0.01
    #: which identifications the design model pools: ``authority`` | ``all`` | ``none``
    pool: str = "authority"
    #: identifications under one controller that may fail the validation gate before the
    #: iteration stops (each failure: the designer asks for another one)
    identification_retries: int = 2
    injection: str = "setpoint"
    sample_time: float = 1.0
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ParameterError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        for name in ("authority_from", "authority_to"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a finite number > 0, got {v!r}")
        if more_authority(self.method, self.authority_from, self.authority_to) and (
            self.authority_from != self.authority_to
        ):
            raise ParameterError(
                f"authority {self.authority_from:g}:{self.authority_to:g} goes the wrong way for "
                f"{self.method} ({AUTHORITY[self.method]}): FROM is the low authority"
            )
        if not (isinstance(self.iterations, int) and 1 <= self.iterations <= 100):
            raise ParameterError(
                f"iterations must be an integer in [1, 100], got {self.iterations!r}"
            )
        if not (math.isfinite(self.threshold) and self.threshold > 0):
            raise ParameterError(f"threshold must be > 0, got {self.threshold!r}")
        if not (math.isfinite(self.rho) and self.rho >= 0):
            raise ParameterError(f"rho must be >= 0, got {self.rho!r}")
        if self.pool not in POOLS:
            raise ParameterError(f"pool must be one of {', '.join(POOLS)}, got {self.pool!r}")
        if not (
            isinstance(self.identification_retries, int) and 0 <= self.identification_retries <= 100
        ):
            raise ParameterError("identification_retries must be an integer in [0, 100], got "
                                 f"{self.identification_retries!r}")  # fmt: skip
        if self.validation_gate not in VALIDATION_GATES:
            raise ParameterError(f"validation_gate must be one of {', '.join(VALIDATION_GATES)}, "
                                 f"got {self.validation_gate!r}")  # fmt: skip
        if not (isinstance(self.candidates, int) and 2 <= self.candidates <= 50):
            raise ParameterError(
                f"candidates must be an integer in [2, 50], got {self.candidates!r}"
            )

    def authorities(self, current: float) -> list[float]:
        """Candidate authorities from ``current`` to the target, geometric, increasing
        authority."""
        lo, hi = float(current), float(self.authority_to)
        if lo == hi:
            return [hi]
        return [float(x) for x in np.geomspace(lo, hi, self.candidates)]

    def design(self, A: ArrayLike, B: ArrayLike, authority: float) -> Design:
        return design(self.method, A, B, sample_time=self.sample_time, authority=authority,
                      min_modulus_margin=self.min_modulus_margin, detune=False,
                      **dict(self.options))  # fmt: skip


def controller_dict(d: Design) -> dict[str, Any]:
    """An iteration's ``controller``: ``{"type", "settings", "R", "S", "T"}``."""
    return {"type": d.controller["type"], "settings": d.controller["settings"],
            "R": list(d.R), "S": list(d.S), "T": list(d.T)}  # fmt: skip


def noise_gain(A: ArrayLike, B: ArrayLike, C: ArrayLike | None, rst: RST) -> float:
    """``‖C S/P‖²₂`` with ``P = A S + B R`` (``C = 1`` when None): ε_CL per unit innovation."""
    c = np.array([1.0]) if C is None else np.asarray(C, dtype=float)
    P = char_poly(A, B, rst)
    return float(h2_norm_sq(TransferFunction(pmul(c, rst.S), P)))


def innovation_variance(result: Mapping[str, Any], rst: RST) -> float:
    """``σ̂² = σ²_ε / ‖Ĉ S/P̂‖²`` from an identification result (0 if it gives none)."""
    ev = result.get("error_variance")
    if ev is None or not math.isfinite(float(ev)):
        return 0.0
    try:
        g = noise_gain(result["A"], result["B"], result.get("C"), rst)
    except ClidError:
        return 0.0
    return float(ev) / g if g > 0 and math.isfinite(g) else 0.0


def as_complex_poles(poles: Any) -> Any:
    """Poles as a complex array, from ``[[re, im], …]`` pairs (the JSON form) or complex."""
    arr = np.asarray(poles)
    if arr.ndim == 2 and arr.shape[1] == 2 and not np.iscomplexobj(arr):
        return arr[:, 0].astype(float) + 1j * arr[:, 1].astype(float)
    return arr.astype(complex).ravel()


def dominant_distance(designed: Any, achieved: Any, n: int = 2) -> float:
    """Distance of the ``n`` dominant designed poles to the achieved ones: the largest, over the
    designed poles of largest modulus, of the distance to the nearest achieved pole (poles as
    ``[[re, im], …]`` or complex; NaN when either set is empty)."""
    des = as_complex_poles(designed)
    ach = as_complex_poles(achieved)
    if des.size == 0 or ach.size == 0:
        return math.nan
    dom = des[np.argsort(-np.abs(des), kind="stable")][:n]
    return float(max(np.min(np.abs(ach - z)) for z in dom))


@dataclass
class Segment:
    """The samples one controller was in force for (what the designer measured)."""

    y: FloatArray
    u: FloatArray
    x: FloatArray


class Iteration:
    """Seed 002's loop as a state machine: :meth:`evaluate` takes the identification made under
    the controller in force and returns the next one to deploy (or None: done)."""

    def __init__(self, settings: IterationSettings, initial: Design, initial_model: tuple[Any, Any],
                 *, reason: str = "initial controller") -> None:  # fmt: skip
        self.settings = settings
        self.entries: list[dict[str, Any]] = []
        self.designs: list[Design] = []
        self.design_models: list[tuple[FloatArray, FloatArray, FloatArray | None, float]] = []
        self.done = False
        self.reason = ""
        #: the last evaluation asks for another identification under the same controller
        self.again = False
        #: the identifications that passed the gate (pooled into the design model)
        self.identified: list[dict[str, Any]] = []
        A0 = np.asarray(initial_model[0], float)
        B0 = np.asarray(initial_model[1], float)
        self._add(initial, (A0, B0, None, 0.0), reason)

    @property
    def current(self) -> Design:
        return self.designs[-1]

    def _add(self, d: Design, model: tuple[FloatArray, FloatArray, FloatArray | None, float],
             reason: str, candidates: list[dict[str, Any]] | None = None) -> None:  # fmt: skip
        self.designs.append(d)
        self.design_models.append(model)
        dd = d.as_dict()
        self.entries.append({
            "index": len(self.entries),
            "controller": controller_dict(d),
            "authority": d.authority,
            "design_model": {"A": model[0].tolist(), "B": model[1].tolist(),
                             "pooled": len(self.identified)},
            "designed": {
                "poles": dd["poles"], "bandwidth": dd["bandwidth"],
                "modulus_margin": dd["modulus_margin"], "delay_margin": dd["delay_margin_s"],
                "authority": d.authority, "detuned": d.detuned, "predicted": None,
            },
            "switch_stamp": None, "switch_index": None,
            "model": None, "validation": None, "passed": None,
            "measured": None, "performance_differential": None, "relative_differential": None,
            "deployed": True, "reason": reason, "candidates": candidates or [],
        })  # fmt: skip

    def predicted(self, k: int, excitation: ArrayLike) -> Performance:
        """What iteration ``k``'s design model predicts for its controller under ``excitation``."""
        A, B, C, s2 = self.design_models[k]
        return predict_performance(A, B, self.designs[k].rst(), injection=self.settings.injection,
                                   excitation=excitation, noise_variance=s2, C=C)  # fmt: skip

    def evaluate(self, result: Mapping[str, Any], seg: Segment, switch_stamp: int | None = None,
                 switch_index: int | None = None) -> Design | None:  # fmt: skip
        """Take iteration ``i``'s identification (``result``: the estimator's result JSON) and the
        samples it ran on; decide. Returns the controller to deploy next, or None (then
        :attr:`done` and :attr:`reason` say why)."""
        st = self.settings
        i = len(self.entries) - 1
        e = self.entries[i]
        rst_i = self.designs[i].rst()
        model = {k: result.get(k) for k in ("algorithm", "na", "nb", "d", "A", "B", "C", "theta",
                                             "theta_std", "theta_covariance",
                                             "error_variance")}  # fmt: skip
        e["model"] = {k: v for k, v in model.items() if v is not None}
        e["validation"] = result.get("validation")
        e["passed"] = bool(result.get("passed", False))
        e["gate_passed"] = gate_passed(result, st.validation_gate)
        e["switch_stamp"] = switch_stamp
        e["switch_index"] = switch_index
        s2 = innovation_variance(result, rst_i)
        if i == 0:  # the a priori model has no noise estimate: the first identification's
            A0, B0, _, _ = self.design_models[0]
            self.design_models[0] = (A0, B0, None, s2)
        pred = self.predicted(i, seg.x)
        # as the prediction: after the first len // TRANSIENT_FRACTION samples (the switch's
        # transient)
        skip = seg.y.size // TRANSIENT_FRACTION
        meas = measured_performance(seg.y[skip:], seg.u[skip:])
        diff = performance_differential(pred, meas, st.rho)
        j_meas = meas.cost(st.rho)
        rel = diff / j_meas if j_meas > 0 else math.inf
        e["designed"]["predicted"] = pred.as_dict()
        e["measured"] = meas.as_dict()
        e["performance_differential"] = diff
        e["relative_differential"] = rel
        self.again = False
        if not e["gate_passed"]:
            verdicts = (result.get("validation") or {}).get("verdicts") or {}
            failed = ", ".join(k for k, v in verdicts.items() if v != "pass") or "no validation"
            e.setdefault("attempts", []).append({
                "validation_failed": failed, "theta": result.get("theta"),
                "switch_stamp": switch_stamp, "switch_index": switch_index})  # fmt: skip
            if i >= st.iterations:
                return self._stop(f"{st.iterations} iteration(s) done (the last identification "
                                  f"did not pass validation: {failed})")  # fmt: skip
            if len(e["attempts"]) <= st.identification_retries:
                self.again = True  # wait for the next identification under the same law
                return None
            return self._stop(
                f"{len(e['attempts'])} identification(s) under this controller did "
                f"not pass validation (last: {failed}): it stays in force"
            )
        if i >= 1 and rel > st.threshold:
            prev = self.designs[i - 1]
            self._add(
                prev,
                self.design_models[i - 1],
                f"back to the previous controller: the measured performance departs from "
                f"the prediction by {100 * rel:.0f} % > {100 * st.threshold:.0f} %",
            )
            self.done = True
            self.reason = self.entries[-1]["reason"]
            return prev
        if i >= st.iterations:
            return self._stop(f"{st.iterations} iteration(s) done")
        self.identified.append(dict(result, authority=self.designs[i].authority))
        pooled = pooled_model(self.pool())
        A = np.asarray(pooled["A"], float)
        B = np.asarray(pooled["B"], float)
        C = None if result.get("C") is None else np.asarray(result["C"], float)
        if i >= 1 and self.designs[i].authority == st.authority_to:
            # at the target: redesign only if the pooled model says the controller in force
            # misses its designed poles (pole placement puts the *designed* poles where asked
            # whatever the model: compare the achieved ones on the model)
            ctrl = self.entries[i]["controller"]
            try:
                moved = dominant_distance(self.entries[i]["designed"]["poles"],
                                          achieved_poles(A, B, ctrl))  # fmt: skip
            except ClidError:
                moved = math.inf
            if moved <= st.pole_tolerance:
                return self._stop(f"target authority {st.authority_to:g} reached (on "
                                  f"{pooled['pooled']} pooled identifications its closed loop is "
                                  f"within {moved:.3g} of the design)")  # fmt: skip
        cands = self.candidates(pooled, A, B, C, s2, seg.x)
        ok = [c for c in cands if c["accepted"]]
        if not ok:
            e["candidates"] = [{k: v for k, v in c.items() if k != "design"} for c in cands]
            return self._stop(
                "no candidate keeps its margins and its predicted performance "
                "differential under the threshold: the controller in force stays"
            )
        best = ok[-1]
        self._add(best["design"], (A, B, C, s2),
                  f"highest authority of {len(cands)} candidates whose predicted differential "
                  f"({100 * best['predicted_differential']:.1f} %) and modulus margin "
                  f"({best['modulus_margin']:.3f}) hold",
                  [{k: v for k, v in c.items() if k != "design"} for c in cands])  # fmt: skip
        return best["design"]

    def pool(self) -> list[dict[str, Any]]:
        """The identifications the design model pools (:func:`pooled_model`): with ``pool``
        ``authority`` those made under controllers of the authority in force (a low-authority
        loop identifies less well: its estimate would bias the pool), ``all`` every one,
        ``none`` the last one only (seed 002's step 4)."""
        ids = self.identified
        mode = self.settings.pool
        if mode == "none":
            return ids[-1:]
        if mode == "authority":
            return [r for r in ids if r["authority"] == ids[-1]["authority"]]
        return list(ids)

    def _stop(self, reason: str) -> Design | None:
        """Stop with ``reason`` (recorded on the last iteration); returns None."""
        self.done = True
        self.reason = reason
        self.entries[-1]["reason"] += f"; stopped: {reason}"
        return None

    def candidates(
        self,
        result: Mapping[str, Any],
        A: FloatArray,
        B: FloatArray,
        C: FloatArray | None,
        s2: float,
        x: ArrayLike,
    ) -> list[dict[str, Any]]:
        """Designs on ``P̂`` at each candidate authority, with their robustness to ``θ̂ ± σ̂``."""
        st = self.settings
        models = uncertain_models(result, UNCERTAINTY_DRAWS)
        out: list[dict[str, Any]] = []
        for a in st.authorities(self.current.authority):
            row: dict[str, Any] = {"authority": a, "accepted": False}
            try:
                d = st.design(A, B, a)
            except ClidError as exc:
                row["refused"] = str(exc)
                out.append(row)
                continue
            rst = d.rst()
            nominal = predict_performance(A, B, rst, injection=st.injection, excitation=x,
                                          noise_variance=s2, C=C).cost(st.rho)  # fmt: skip
            spread = []
            for Am, Bm in models:
                try:
                    jm = predict_performance(Am, Bm, rst, injection=st.injection, excitation=x,
                                             noise_variance=s2, C=C).cost(st.rho)  # fmt: skip
                except ClidError:
                    jm = math.inf
                spread.append(abs(jm - nominal) / nominal if nominal > 0 else math.inf)
            # the expected differential over the model's uncertainty (an unstable draw: inf)
            diff = float(np.mean(spread)) if spread else 0.0
            row.update(
                design=d,
                modulus_margin=d.modulus_margin,
                predicted_cost=nominal,
                predicted_differential=diff,
                accepted=bool(diff <= st.threshold),
            )
            out.append(row)
        return out

    def as_dict(self) -> dict[str, Any]:
        st = self.settings
        return {
            "state": "done" if self.done else "running",
            "reason": self.reason,
            "method": st.method,
            "authority": {"from": st.authority_from, "to": st.authority_to,
                          "meaning": AUTHORITY[st.method]},
            "threshold": st.threshold, "rho": st.rho, "max_iterations": st.iterations,
            "iterations": self.entries,
        }  # fmt: skip


def _covariance(r: Mapping[str, Any], n: int) -> FloatArray | None:
    """The result's ``theta_covariance`` (first ``n`` parameters: the plant's), or the diagonal
    of ``theta_std``; None when neither is usable."""
    cov = r.get("theta_covariance")
    if cov is not None:
        try:
            m = np.asarray([[math.nan if v is None else float(v) for v in row[:n]]
                            for row in cov[:n]], dtype=float)  # fmt: skip
        except (TypeError, ValueError):
            m = None
        if m is not None and m.shape == (n, n) and np.all(np.isfinite(m)):
            m = (m + m.T) / 2.0
            if np.all(np.linalg.eigvalsh(m) > 0):
                return m
    std = r.get("theta_std")
    if std is not None:
        sd = np.asarray([math.nan if v is None else float(v) for v in std[:n]], dtype=float)
        if sd.shape == (n,) and np.all(np.isfinite(sd) & (sd > 0)):
            return np.diag(sd**2)
    return None


def pooled_model(results: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The design model from every identification so far: the information-weighted mean
    ``θ̄ = (Σ Σᵢ⁻¹)⁻¹ Σ Σᵢ⁻¹ θ̂ᵢ`` with ``Σ̄ = (Σ Σᵢ⁻¹)⁻¹`` (``Σᵢ`` the result's
    ``theta_covariance``). Seed 002, §4 (coupled-mass example): "five sets of measurements are
    used and the five resulting sets of estimated system matrices are averaged"; here the sets
    come from successive controllers, each estimate consistent (CLOE, 001_d05c7d16d2c69aac.txt,
    "CLOE analysis"). Results of another structure than the last are left out; without a usable
    covariance the last result is used alone."""
    last = results[-1]
    key = (int(last["na"]), int(last["nb"]), int(last["d"]))
    n = key[0] + key[1]
    same = [r for r in results if (int(r["na"]), int(r["nb"]), int(r["d"])) == key]
    covs = [_covariance(r, n) for r in same]
    used = [(r, c) for r, c in zip(same, covs, strict=True) if c is not None]
    cov: FloatArray | None
    if not used or _covariance(last, n) is None:
        theta = np.asarray(last["theta"][:n], dtype=float)
        cov = _covariance(last, n)
        count = 1
    else:
        count = len(used)
        info = sum(np.linalg.inv(c) for _, c in used)
        vec = sum(np.linalg.solve(c, np.asarray(r["theta"][:n], dtype=float)) for r, c in used)
        cov = np.linalg.inv(info)
        theta = cov @ vec
    m = PlantModel.from_theta(theta, *key)
    out: dict[str, Any] = {"na": key[0], "nb": key[1], "d": key[2], "theta": theta.tolist(),
                           "A": m.A.tolist(), "B": m.B.tolist(), "pooled": count}  # fmt: skip
    if cov is not None:
        out["theta_covariance"] = cov.tolist()
        out["theta_std"] = np.sqrt(np.diag(cov)).tolist()
    return out


def gate_passed(result: Mapping[str, Any], gate: str) -> bool:
    """Whether an identification result passes the designer's validation gate."""
    if gate == "all":
        return bool(result.get("passed", False))
    verdicts = (result.get("validation") or {}).get("verdicts") or {}
    kept = [verdicts.get(k) for k in STATISTICAL]
    return all(v == "pass" for v in kept)


def uncertain_models(result: Mapping[str, Any], draws: int, seed: int = 0
                     ) -> list[tuple[FloatArray, FloatArray]]:  # fmt: skip
    """Plant models drawn from ``θ ~ N(θ̂, Σ)`` (the plant's ``na + nb`` parameters, ``Σ`` the
    result's ``theta_covariance``: its correlations matter — drawn independently, the
    parameters of a 3rd-order model of a 5th-order plant give models far outside the confidence
    region); none without a covariance. Seeded: the same result gives the same draws."""
    na, nb, d = int(result["na"]), int(result["nb"]), int(result["d"])
    n = na + nb
    cov = _covariance(result, n)
    if cov is None or not result.get("theta"):
        return []
    th = np.asarray(result["theta"][:n], dtype=float)
    rng = np.random.default_rng(seed)
    L = np.linalg.cholesky(cov)
    out = []
    for _ in range(draws):
        m = PlantModel.from_theta(th + L @ rng.standard_normal(n), na, nb, d)
        out.append((m.A, m.B))
    return out


def achieved_poles(A: ArrayLike, B: ArrayLike, controller: Mapping[str, Any]) -> Any:
    """Roots of ``A S + B R`` for an iteration's ``controller`` on a plant ``B/A``."""
    return roots(char_poly(A, B, RST.of(controller["R"], controller["S"], controller.get("T"))))


#: the controller node's parameters of each kind's settings (``type`` is set as well)
NODE_PARAMETERS: dict[str, tuple[str, ...]] = {
    "rst": ("R", "S", "T"),
    "pid": ("kp", "ki", "kd", "tf", "u_min", "u_max"),
    "dmc": ("step_response", "p", "m", "gamma", "lam", "u_min", "u_max"),
}


def controller_parameters(d: Design) -> dict[str, Any]:
    """The controller node's parameters that set ``d``'s law (one SetParameters call):
    ``type`` and the ``rst.*`` / ``pid.*`` / ``dmc.*`` of its settings (unset limits left out)."""
    kind = d.controller["type"]
    settings = d.controller["settings"]
    out: dict[str, Any] = {"type": kind}
    for key in NODE_PARAMETERS[kind]:
        v = settings.get(key)
        if v is None:
            continue
        if isinstance(v, list | tuple | np.ndarray):
            out[f"{kind}.{key}"] = [float(x) for x in v]
        elif isinstance(v, bool):
            out[f"{kind}.{key}"] = v
        elif isinstance(v, int) and key in ("p", "m"):
            out[f"{kind}.{key}"] = int(v)
        else:
            out[f"{kind}.{key}"] = float(v)
    return out


def scenario_iteration(
    setup: Any,
    *,
    iterations: int = 3,
    initial_model_error: float = 0.5,
    authority: tuple[float, float] | None = None,
    **kw: Any,
) -> tuple[IterationSettings, Design, tuple[FloatArray, FloatArray]]:
    """The iteration of a scenario (a :class:`clid_ros.core.scenarios.Setup`): the method of its
    controller kind, its default authority range, and ``C_0`` designed at ``FROM`` on the true
    plant off by ``initial_model_error`` (:func:`perturbed_model`). Returns
    ``(settings, C_0, (A0, B0))``."""
    kind = setup.spec["controller"]["kind"]
    options: dict[str, Any] = {}
    c = setup.spec["controller"]
    if kind == "dmc":
        options = {k: c[k] for k in ("p", "m", "gamma", "model_horizon") if k in c}
    elif kind == "rst":
        options = {"damping": 0.9}
    lo, hi = authority if authority is not None else DEFAULT_AUTHORITY[kind]
    st = IterationSettings(method=kind, authority_from=float(lo), authority_to=float(hi),
                           iterations=iterations, injection=setup.injection,
                           sample_time=setup.sample_time, options=options, **kw)  # fmt: skip
    A0, B0 = perturbed_model(setup.truth.A, setup.truth.B, initial_model_error)
    try:
        c0 = design(kind, A0, B0, sample_time=setup.sample_time, authority=st.authority_from,
                    min_modulus_margin=st.min_modulus_margin, detune=True, **options)  # fmt: skip
    except ClidError as exc:
        raise ParameterError(f"initial controller (authority {st.authority_from:g} on the model "
                             f"off by {initial_model_error:g}): {exc}") from exc  # fmt: skip
    return st, c0, (A0, B0)


def true_plant_check(entry: Mapping[str, Any], A: ArrayLike, B: ArrayLike) -> dict[str, Any]:
    """An iteration's controller on the *true* plant ``B/A`` (a scenario's, which the designer
    never sees): the achieved closed-loop poles, stability, the modulus margin, and the distance
    of the dominant designed poles to the achieved ones (:func:`dominant_distance`)."""
    from .design import margins

    ctrl = entry["controller"]
    ach = achieved_poles(A, B, ctrl)
    stable = bool(np.max(np.abs(ach), initial=0.0) < 1.0)
    mm = (
        margins(A, B, RST.of(ctrl["R"], ctrl["S"], ctrl.get("T"))).modulus_margin if stable else 0.0
    )
    order = np.argsort(-np.abs(ach))
    return {
        "poles": [[float(z.real), float(z.imag)] for z in ach[order]],
        "stable": stable,
        "modulus_margin": float(mm),
        "dominant_distance": dominant_distance(entry["designed"]["poles"], ach),
    }
