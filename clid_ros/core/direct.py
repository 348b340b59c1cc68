"""The direct approach on closed-loop data: a prediction-error model fitted to the plant's own
``u → y``, with the same result JSON and validation object as the CLOE family.

Rivera, 000_fd42851cc57276d6.txt, "Direct approach": "Prediction-error methods applied in a
direct fashion with a suitable noise model structure give consistent estimates with optimal
accuracy" — the controller is not needed for the fit (:mod:`clid_ros.core.pem`). It is needed
for the validation, which is the closed-loop one of every other method
(:func:`clid_ros.core.validation.validate` of the plant model ``A, B`` under the controller, on
the last ``history`` samples), so that a direct model and a CLOE model are judged alike.

No ROS import.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from .errors import DataError, ParameterError

if TYPE_CHECKING:  # imported where a fit runs: the CLI's parser needs DIRECT_METHODS only
    from . import pem
    from .closedloop import LoopData
    from .poly import RST
    from .validation import Thresholds

#: the direct methods ``clid identify --algorithm`` accepts (batch: not for the live estimator)
DIRECT_METHODS = ("arx", "armax", "oe", "bj")


def _clean(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def fit_direct(method: str, y: Any, u: Any, *, na: int, nb: int, d: int, nc: int | None = None,
               nd: int | None = None, prefilter: tuple[Sequence[float], Sequence[float]] | None
               = None) -> pem.PemModel:  # fmt: skip
    """The ``method`` fit of ``u → y`` with ``na`` the order of the plant's denominator (``A``
    of ARX/ARMAX, ``F`` of OE/BJ), ``nc``/``nd`` the noise model's orders (default ``na``)."""
    from . import pem

    if method not in DIRECT_METHODS:
        raise ParameterError(f"direct method must be one of {', '.join(DIRECT_METHODS)}, got "
                             f"{method!r}")  # fmt: skip
    c = na if nc is None or nc < 0 else nc
    dd = na if nd is None or nd < 0 else nd
    if method == "arx":
        return pem.arx(y, u, na, nb, d, prefilter=prefilter)
    if method == "armax":
        return pem.armax(y, u, na, nb, c, d, prefilter=prefilter)
    if method == "oe":
        return pem.oe(y, u, nb, na, d, prefilter=prefilter)
    return pem.bj(y, u, nb, c, dd, na, d, prefilter=prefilter)


def identify_direct(data: LoopData, method: str, *, na: int, nb: int, d: int,
                    controller: RST | None, injection: str, history: int,
                    nc: int | None = None, nd: int | None = None,
                    prefilter: tuple[Sequence[float], Sequence[float]] | None = None,
                    thresholds: Thresholds | None = None) -> dict[str, Any]:  # fmt: skip
    """The ``clid identify --json`` result of a direct fit: ``algorithm, na, nb, d, A, B, C, D,
    samples, theta, theta_std, theta_covariance, error_variance, injection, controller,
    validation, passed`` and the fit's ``cost``, ``iterations``, ``converged``. Without a
    controller there is no validation (``validation`` null: the fit needs none)."""
    import numpy as np

    from .validation import validate

    y = np.asarray(data.y, dtype=float)
    u = np.asarray(data.u, dtype=float)
    bad = np.flatnonzero(~(np.isfinite(y) & np.isfinite(u)))
    if bad.size:
        raise DataError(f"direct {method}: non-finite y or u at sample {int(bad[0])} (the batch "
                        "fit needs every sample; the recursive methods skip them)")  # fmt: skip
    m = fit_direct(method, y, u, na=na, nb=nb, d=d, nc=nc, nd=nd, prefilter=prefilter)
    cov = np.asarray(m.covariance, dtype=float)
    out: dict[str, Any] = {
        "algorithm": method, "na": na, "nb": nb, "d": d,
        "nc": m.nc, "nd": m.nd,
        "A": np.asarray(m.A).tolist(), "B": np.asarray(m.B).tolist(),
        "C": np.asarray(m.C).tolist(), "D": np.asarray(m.D).tolist(),
        "samples": int(y.size), "theta": np.asarray(m.theta).tolist(),
        "theta_std": [_clean(float(x)) for x in np.sqrt(np.maximum(np.diag(cov), 0.0))],
        "theta_covariance": [[_clean(float(x)) for x in row] for row in cov],
        "error_variance": _clean(float(m.cost)),
        "cost": _clean(float(m.cost)), "iterations": int(m.iterations),
        "converged": bool(m.converged), "injection": injection,
        "prefilter": None if prefilter is None else {"num": list(map(float, prefilter[0])),
                                                      "den": list(map(float, prefilter[1]))},
    }  # fmt: skip
    if controller is None:
        out["controller"] = None
        out["validation"] = None
        out["passed"] = False
        return out
    out["controller"] = controller.as_dict()
    k = min(history, y.size)
    r = data.excitation(injection)
    val = validate(m.A, m.B, controller, y[-k:], r[-k:], na=na, nb=nb, d=d,
                   thresholds=thresholds)  # fmt: skip
    v = val.as_dict()
    for key in ("rn_max", "pole_distance", "fit_percent"):
        if isinstance(v.get(key), float):
            v[key] = _clean(v[key])
    out["validation"] = v
    out["passed"] = val.passed
    return out
