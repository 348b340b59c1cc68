"""One identification run on recorded loop data → the JSON-able result every front end prints.

``clid identify`` (CSV or MCAP), ``clid launch --json`` (the live estimator's final state) and the
reports all produce this same shape (see README, "Result JSON").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .closedloop import LoopData
from .errors import DataError
from .estimators import Estimator, EstimatorConfig, identify
from .poly import RST
from .validation import Thresholds, ValidationResult, validate, verdict_rows


@dataclass(frozen=True)
class IdentifyRequest:
    config: EstimatorConfig
    controller: RST | None  # as the predictor sees it (T = S for actuator injection)
    injection: str
    two_pass: bool = False


def _clean(x: float) -> float | None:
    """JSON has no NaN/inf: map them to null."""
    return float(x) if math.isfinite(x) else None


def result_dict(
    est: Estimator,
    val: ValidationResult | None,
    *,
    injection: str,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The result JSON: ``algorithm, na, nb, d, A, B, [C], samples, validation, …``."""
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
    if c.algorithm == "xcloe":
        out["nc"] = c.nc_eff
        out["C"] = m.C.tolist() if m.C is not None else None
    out["samples"] = est.samples
    out["theta"] = est.theta.tolist()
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
        "filter_after": c.filter_after_eff if c.algorithm in ("fcloe", "afcloe") else None,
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
    if extra:
        out.update(extra)
    return out


def run_identification(
    data: LoopData,
    req: IdentifyRequest,
    *,
    thresholds: Thresholds | None = None,
) -> tuple[Estimator, ValidationResult, dict[str, Any]]:
    """Estimate over ``data``, validate the final model, and build the result JSON."""
    c = req.config
    if req.controller is None:
        raise DataError("identification needs the controller (give --scenario or --R/--S/--T)")
    if len(data) < 10:
        raise DataError(f"need at least 10 samples, got {len(data)}")
    r = data.excitation(req.injection)
    est, _ = identify(c, req.controller, data.y, r, data.u, two_pass=req.two_pass)
    m = est.model()
    val = validate(
        m.A, m.B, req.controller, data.y, r, na=c.na, nb=c.nb, d=c.d, thresholds=thresholds
    )
    res = result_dict(est, val, injection=req.injection)
    res["two_pass"] = bool(req.two_pass and c.algorithm == "fcloe")
    return est, val, res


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
    lines.append("  A = [" + ", ".join(f"{x:.6g}" for x in res["A"]) + "]")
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
    cnt = res.get("counters", {})
    skipped = cnt.get("skipped_nonfinite_y", 0) + cnt.get("held_nonfinite_r", 0)
    if skipped:
        lines.append(
            f"note: {cnt.get('skipped_nonfinite_y', 0)} non-finite y samples skipped, "
            f"{cnt.get('held_nonfinite_r', 0)} non-finite excitation samples held"
        )
    return "\n".join(lines)
