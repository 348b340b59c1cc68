"""One identification run on recorded loop data → the JSON-able result every front end prints.

``clid identify`` (CSV or MCAP), ``clid launch --json`` (the live estimator's final state) and the
reports all produce this same shape (see README, "Result JSON"). Offline, the data are fed to the
live estimator's own :class:`~clid_ros.core.online.OnlineIdentifier` from a :class:`LoopSource`
(a recording chunk by chunk, a CSV file block by block, or arrays in memory), so the estimate of a
recording is the live one by construction and memory does not grow with the file.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from .alignment import DEFAULT_MAX_GAP
from .closedloop import LoopData
from .errors import DataError
from .estimators import (
    MEASURED_INPUT,
    NOISE_MODEL,
    Estimator,
    EstimatorConfig,
    with_first_pass_filter,
)
from .integrator import Integrator
from .late import late_answer_warning
from .online import DEFAULT_HISTORY, Events, OnlineIdentifier, OnlineSettings
from .persistence import excitation_order
from .poly import RST
from .validation import Thresholds, ValidationResult, verdict_rows


@dataclass(frozen=True)
class IdentifyRequest:
    config: EstimatorConfig
    controller: RST | None  # as the predictor sees it (T = S for actuator injection)
    injection: str
    two_pass: bool = False
    history: int = DEFAULT_HISTORY  # samples kept for the validation (the last ones)
    max_gap: int = DEFAULT_MAX_GAP  # a longer gap restarts the time base
    operating_point: str = "none"  # or "first": deviations (online.OperatingPoint)
    integrator: bool = False  # the plant has an integrator (clid_ros.core.integrator)
    #: the prefilter (num, den) of rls, rels, rml, roe (clid_ros.core.prefilter); None: none
    prefilter: tuple[Sequence[float], Sequence[float]] | None = None


class DivergedError(DataError):
    """The estimate diverged (offline as live: the identification stops); ``result`` is what
    ``clid identify --json`` prints with the error (``diverged: true``, θ̂ and counters)."""

    def __init__(self, message: str, result: dict[str, Any]) -> None:
        super().__init__(message)
        self.result = result


def minimum_samples(config: EstimatorConfig, n_theta: int) -> int:
    """Samples an identification of ``n_theta`` parameters needs: 10 per parameter, and twice
    the longest lag of the validation's correlations (``max(na, nb + d) + 1``), at least 10."""
    c = config
    return max(10, 10 * n_theta, 2 * (max(c.na, c.nb + c.d) + 1))


def excitation_check(ident: OnlineIdentifier) -> dict[str, Any]:
    """Whether the excitation of the kept history is persistently exciting of order
    ``na + nb`` (:func:`~clid_ros.core.persistence.excitation_order`)."""
    cfg = ident.settings.config
    needed = cfg.na + cfg.nb
    _, r, *_ = ident.history.snapshot()
    order = excitation_order(r, needed)
    return {"order": order, "needed": needed, "persistently_exciting": order >= needed}


class LoopSource(Protocol):
    """Loop data that can be fed to an :class:`OnlineIdentifier`, once per pass."""

    #: message kinds paired by stamp, and the sample period [s] of the stamps
    kinds: tuple[str, ...]
    sample_time: float

    def feed(self, ident: OnlineIdentifier) -> None:
        """Feed every sample, in order (raises :class:`ClidError` on unusable data)."""


def _stamps(t: np.ndarray) -> np.ndarray:
    """Times [s] as integer ns stamps (used to name samples in events; a non-finite or
    out-of-range time, which a CSV file cannot have, becomes 0)."""
    tt = np.asarray(t, dtype=float)
    ok = np.isfinite(tt) & (np.abs(tt) < 9e9)
    return np.rint(np.where(ok, tt, 0.0) * 1e9).astype(np.int64)


def feed_loop_data(ident: OnlineIdentifier, data: LoopData) -> None:
    """Samples in memory (consecutive rows, as ``clid simulate`` writes them)."""
    x = data.excitation("actuator") if ident.settings.injection == "actuator" else None
    ident.add_samples(_stamps(data.t), data.y, data.u, data.r, x, data.u_applied, data.held)


@dataclass
class ArraySource:
    """:class:`LoopData` in memory as a :class:`LoopSource` (consecutive samples: no
    alignment, so the period plays no part)."""

    data: LoopData
    kinds: tuple[str, ...] = ("y", "u")
    sample_time: float = 1.0

    def feed(self, ident: OnlineIdentifier) -> None:
        feed_loop_data(ident, self.data)


def _clean(x: float) -> float | None:
    """JSON has no NaN/inf: map them to null."""
    return float(x) if math.isfinite(x) else None


def result_dict(
    est: Estimator,
    val: ValidationResult | None,
    *,
    injection: str,
    extra: dict[str, Any] | None = None,
    integrator: Integrator | None = None,
) -> dict[str, Any]:
    """The result JSON: ``algorithm, na, nb, d, A, B, [C], samples, validation, …``; with
    ``integrator``, ``A`` with the integrator (:meth:`Integrator.report`)."""
    c = est.config
    m = est.model()
    out: dict[str, Any] = {
        "algorithm": c.algorithm,
        "na": c.na,
        "nb": c.nb,
        "d": c.d,
        "A": m.A.tolist(),
        "B": m.B.tolist(),
    }
    if c.algorithm in NOISE_MODEL:
        out["nc"] = c.nc_eff
        out["C"] = m.C.tolist() if m.C is not None else None
    out["samples"] = est.samples
    out["diverged"] = est.diverged
    out["theta"] = est.theta.tolist()
    #: √(σ̂² diag F) (:meth:`Estimator.std_devs`): the designer's model uncertainty (issue 13)
    out["theta_std"] = [_clean(float(x)) for x in est.std_devs()]
    #: σ̂² F (its diagonal is theta_std²): the correlations the designer's model draws need
    out["theta_covariance"] = [[_clean(float(x)) for x in row] for row in est.theta_covariance()]
    out["parameter_names"] = est.parameter_names()
    out["injection"] = injection
    out["controller"] = est.controller.as_dict()
    sch = c.schedule
    out["adaptation"] = {
        "fin": c.fin,
        "lam1": sch.lam1,
        "lam0": sch.lam0,
        "lam2": sch.lam2,
        "trace_target": sch.trace_target,
        "trace_max": sch.trace_max,
        "schedule": sch.kind,
        "filter_after": c.filter_after_eff if c.algorithm in ("fcloe", "afcloe", "rml") else None,
    }
    out["counters"] = est.counters()
    out["error_variance"] = _clean(est.error_variance())
    if val is not None:
        v = val.as_dict()
        v["rn_max"] = _clean(v["rn_max"])
        v["pole_distance"] = _clean(v["pole_distance"])
        v["fit_percent"] = _clean(v["fit_percent"])
        out["validation"] = v
        out["passed"] = val.passed
    if integrator is not None:
        integrator.report(out)
    if extra:
        out.update(extra)
    return out


def run_identification(
    data: LoopData | LoopSource,
    req: IdentifyRequest,
    *,
    thresholds: Thresholds | None = None,
    events: Events | None = None,
    record_theta: bool = False,
) -> tuple[Estimator, ValidationResult, dict[str, Any]]:
    """Estimate over ``data`` (fed to an :class:`OnlineIdentifier`), validate the final model on
    the last ``req.history`` samples, and build the result JSON. ``events`` (of the final pass)
    see every block of estimates, with θ̂ after each sample when ``record_theta``.

    F-CLOE ``two_pass`` first runs CLOE over the data for its filter (CLID style: Landau,
    001_d05c7d16d2c69aac.txt, "F-CLOE needs an « estimated model » for filtering").
    """
    if req.controller is None:
        raise DataError("identification needs the controller (give --scenario or --R/--S/--T)")
    source = ArraySource(data) if isinstance(data, LoopData) else data
    cfg = req.config

    def run(
        config: EstimatorConfig, ev: Events | None, record: bool, history: int
    ) -> OnlineIdentifier:
        assert req.controller is not None
        settings = OnlineSettings(
            config=config, controller=req.controller, injection=req.injection,
            sample_time=source.sample_time, kinds=source.kinds, history=history,
            thresholds=thresholds, record_theta=record, max_gap=req.max_gap,
            operating_point=req.operating_point, integrator=req.integrator,
            prefilter=req.prefilter,
        )  # fmt: skip
        ident = OnlineIdentifier(settings, ev)
        source.feed(ident)
        return ident

    if req.two_pass and cfg.algorithm == "fcloe" and cfg.filter_model is None:
        first = run(cfg.with_(algorithm="cloe"), None, False, 10).estimator  # nothing validated
        cfg = with_first_pass_filter(cfg, first)
    ident = run(cfg, events, record_theta, req.history)
    est = ident.estimator
    if ident.error is not None:
        msg = f"{ident.error}: the estimate is unusable (try other settings)"
        partial = {"error": msg, "diverged": est.diverged, "samples": est.samples,
                   "theta": [_clean(x) for x in est.theta.tolist()],
                   "counters": est.counters(), "alignment": ident.alignment()}  # fmt: skip
        raise DivergedError(msg, partial)
    need = minimum_samples(cfg, est.n_theta)
    if ident.samples < need:
        raise DataError(f"need at least {need} samples for na={cfg.na}, nb={cfg.nb}, "
                        f"d={cfg.d} (10 per parameter, twice the longest lag), got "
                        f"{ident.samples}")  # fmt: skip
    cnt = est.counters()
    if cnt["updates"] == 0:
        raise DataError(
            f"no usable sample: {ident.samples} samples, no parameter update "
            f"({cnt['skipped_nonfinite_y']} skipped for a non-finite y or regressor entry"
            f"{f', e.g. u for {cfg.algorithm}' if cfg.algorithm in MEASURED_INPUT else ''}, "
            f"{ident.aligner.counters.gap_samples} missing)"
        )
    val = ident.validate_final()
    res = result_dict(est, val, injection=req.injection, integrator=ident.integrator)
    res["two_pass"] = bool(req.two_pass and req.config.algorithm == "fcloe")
    res["excitation"] = excitation_check(ident)
    res["late_answers"] = ident.late.as_dict()
    if ident.operating_point is not None:
        res["operating_point"] = ident.operating_point.as_dict()
    res.update(prefilter_fields(ident))
    return est, val, res


def prefilter_fields(ident: OnlineIdentifier) -> dict[str, Any]:
    """The result's ``prefilter`` (``{"num", "den"}`` as given, as the batch methods give it)
    and ``prefilter_restarts`` (:class:`~clid_ros.core.prefilter.LoopPrefilter`); none without
    a prefilter (the JSON of a run without one is unchanged)."""
    pf = ident.prefilter
    if pf is None:
        return {}
    return {"prefilter": pf.as_dict(), "prefilter_restarts": pf.restarts}


def format_table(res: dict[str, Any]) -> str:
    """Readable text form of a result dict (``clid identify`` without ``--json``)."""
    lines = []
    v = res.get("validation")
    if v is not None and not res.get("passed", False):
        failed = [k for k, s in v["verdicts"].items() if s != "pass"]
        lines.append(f"VALIDATION FAILED: {', '.join(failed)}")
    lines.append(
        f"algorithm {res['algorithm']}  na={res['na']} nb={res['nb']} d={res['d']}"
        f"  samples={res['samples']}  injection={res['injection']}"
    )
    lines.append("  A = [" + ", ".join(f"{x:.6g}" for x in res["A"]) + "]"
                 + ("  (with the integrator; identified without it: ["
                    + ", ".join(f"{x:.6g}" for x in res["A_without_integrator"]) + "])"
                    if res.get("integrator") else ""))  # fmt: skip
    lines.append("  B = [" + ", ".join(f"{x:.6g}" for x in res["B"]) + "]")
    if res.get("C") is not None:
        lines.append("  C = [" + ", ".join(f"{x:.6g}" for x in res["C"]) + "]")
    if v is not None:
        lines.append("validation")
        lines.append(f"  {'test':<26}{'value':>12}{'bound':>12}  verdict")
        rows = [(r.label, r.value, r.bound, r.verdict) for r in verdict_rows(v)]
        rows.append(("loss R(0)", v["loss"], None, ""))
        for name, val, bound, verdict in rows:
            vs = "n/a" if val is None else f"{val:.4g}"
            bs = "" if bound is None else f"{bound:.4g}"
            lines.append(f"  {name:<26}{vs:>12}{bs:>12}  {verdict}")
        lines.append("  RN(i) = [" + ", ".join(f"{x:.4f}" for x in v["rn"]) + "]")
    elif res.get("validation_note"):
        lines.append(f"validation: none ({res['validation_note']})")
    cnt = res.get("counters", {})
    skipped = cnt.get("skipped_nonfinite_y", 0) + cnt.get("held_nonfinite_r", 0)
    if skipped:
        lines.append(
            f"note: {cnt.get('skipped_nonfinite_y', 0)} samples skipped (non-finite y or "
            f"regressor entry), {cnt.get('held_nonfinite_r', 0)} non-finite excitation "
            "samples held"
        )
    for warning in (excitation_warning(res), late_answer_warning(res.get("late_answers"))):
        if warning:
            lines.append(f"WARNING: {warning}")
    return "\n".join(lines)


def excitation_warning(res: dict[str, Any]) -> str | None:
    """The warning of a result whose excitation is not persistently exciting, or None."""
    exc = res.get("excitation")
    if not exc or exc["persistently_exciting"]:
        return None
    return (f"the excitation is not persistently exciting of order na + nb = {exc['needed']} "
            f"(order {exc['order']}): the parameters are not identifiable from these "
            "data")  # fmt: skip
