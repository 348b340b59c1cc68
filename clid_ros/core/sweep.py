"""Model-structure sweeps: identify a grid of orders and delays in parallel, rank by validation.

``parse_grid("na=1:4,nb=1:4,d=0:2")`` gives every (na, nb, d) combination (inclusive ranges);
:func:`run_sweep` identifies each with the same algorithm and adaptation settings in a process
pool over the available cores, validates it (001_d05c7d16d2c69aac.txt, "Validation of models
identified in closed loop") and ranks the models:

1. the uncorrelation test passed (a model whose residuals correlate with ŷ is wrong whatever its
   loss), then the ν-gap test passed;
2. then the lower closed-loop error variance, penalised for size as Akaike's criterion
   ``AIC = N ln(loss) + 2 k`` (k parameters): a larger model must buy its parameters with a
   real drop in loss;
3. then the smaller ν-gap.
"""

from __future__ import annotations

import itertools
import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from typing import Any

from .closedloop import LoopData
from .errors import ClidError, ParameterError
from .estimators import EstimatorConfig
from .identification import IdentifyRequest, run_identification
from .poly import RST

GRID_KEYS = ("na", "nb", "d", "nc")


def parse_grid(text: str) -> dict[str, list[int]]:
    """``"na=1:4,nb=2,d=0:2"`` → ``{"na": [1,2,3,4], "nb": [2], "d": [0,1,2]}``."""
    out: dict[str, list[int]] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in part:
            raise ParameterError(f"--sweep: expected key=lo:hi, got {part!r}")
        key, rng = (s.strip() for s in part.split("=", 1))
        if key not in GRID_KEYS:
            raise ParameterError(f"--sweep: unknown key {key!r} (use {', '.join(GRID_KEYS)})")
        try:
            if ":" in rng:
                lo, hi = (int(v) for v in rng.split(":", 1))
            else:
                lo = hi = int(rng)
        except ValueError:
            raise ParameterError(f"--sweep: {key}={rng!r} is not an integer range") from None
        if hi < lo:
            raise ParameterError(f"--sweep: {key}={rng}: the range is empty")
        out[key] = list(range(lo, hi + 1))
    if not out:
        raise ParameterError("--sweep: give at least one of na=…, nb=…, d=…")
    return out


def grid_configs(base: EstimatorConfig, grid: dict[str, list[int]]) -> list[EstimatorConfig]:
    keys = list(grid)
    configs = []
    for values in itertools.product(*(grid[k] for k in keys)):
        changes: dict[str, Any] = dict(zip(keys, values, strict=True))
        configs.append(replace(base, **changes))
    return configs


def _one(args: tuple[LoopData, RST, str, EstimatorConfig, bool]) -> dict[str, Any]:
    data, ctrl, injection, cfg, two_pass = args
    try:
        req = IdentifyRequest(config=cfg, controller=ctrl, injection=injection, two_pass=two_pass)
        _, val, res = run_identification(data, req)
    except ClidError as exc:
        return {"na": cfg.na, "nb": cfg.nb, "d": cfg.d, "error": str(exc)}
    res["passed_tests"] = sum(v == "pass" for v in val.verdicts.values())
    k = len(res["theta"])
    res["aic"] = val.samples * math.log(max(val.loss, 1e-300)) + 2 * k
    return res


def rank_key(res: dict[str, Any]) -> tuple[Any, ...]:
    if "error" in res:
        return (1, 0, 0, 0.0, 0.0)
    v = res["validation"]["verdicts"]
    return (0, v["uncorrelation"] != "pass", v["nu_gap"] != "pass", res["aic"],
            res["validation"]["nu_gap"])  # fmt: skip


def run_sweep(
    data: LoopData,
    ctrl: RST,
    injection: str,
    configs: list[EstimatorConfig],
    *,
    two_pass: bool = False,
    workers: int | None = None,
) -> list[dict[str, Any]]:
    """Identify every configuration (in parallel) and return the results, best first."""
    jobs = [(data, ctrl, injection, cfg, two_pass) for cfg in configs]
    n = workers or min(len(jobs), os.cpu_count() or 1)
    if n <= 1:
        results = [_one(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=n) as pool:
            results = list(pool.map(_one, jobs))
    results.sort(key=rank_key)
    for i, res in enumerate(results, start=1):
        res["rank"] = i
    return results


def format_sweep(results: list[dict[str, Any]]) -> str:
    lines = [f"{'rank':>4} {'na':>3} {'nb':>3} {'d':>3} {'passed':>7} {'uncorr':>7} "
             f"{'RN max':>8} {'loss':>10} {'AIC':>10} {'nu-gap':>8} {'fit %':>7}"]  # fmt: skip
    for res in results:
        if "error" in res:
            lines.append(f"{'-':>4} {res['na']:>3} {res['nb']:>3} {res['d']:>3}  error: "
                         f"{res['error']}")  # fmt: skip
            continue
        v = res["validation"]
        rn = v["rn_max"] if v["rn_max"] is not None else float("nan")
        fit = v["fit_percent"] if v["fit_percent"] is not None else float("nan")
        lines.append(
            f"{res['rank']:>4} {res['na']:>3} {res['nb']:>3} {res['d']:>3} "
            f"{res['passed_tests']:>5}/5 {v['verdicts']['uncorrelation']:>7} {rn:>8.4f} "
            f"{v['loss']:>10.4g} {res['aic']:>10.1f} {v['nu_gap']:>8.4f} {fit:>7.1f}"
        )
    return "\n".join(lines)
