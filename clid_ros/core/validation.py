"""Validation of models identified in closed loop (Landau, 001_d05c7d16d2c69aac.txt, "Validation of
models identified in closed loop"; CLID's ``clvalid``).

One call, :func:`validate`, returns every statistic with a pass/fail verdict per test:

1. *Statistical (uncorrelation) test*: with ``ε_CL = y − ŷ`` centred and ``ŷ`` the closed-loop
   prediction of the identified model under the actual controller,
   ``R(i) = 1/N Σ ε_CL(t) ŷ(t−i)``,
   ``RN(i) = R(i) / [ (1/N Σ ŷ²) (1/N Σ ε_CL²) ]^½``, ``i = 0 … max(nA, nB + d)``;
   pass when ``|RN(i)| ≤ 2.17/√N`` for ``i ≥ 1`` (practical bound 0.15).
2. *Closed-loop error variance*: ``loss = 1/N Σ (y − ŷ)²`` (CLID's ``lossf``; the table's R(0)).
3. *Pole closeness*: computed closed-loop poles (roots of ``P̂ = Â S + B̂ R``) against the poles of
   the closed loop identified from ``[r, y]`` by an open-loop output-error fit
   (:func:`clid_ros.core.batch.fit_oe`), its order (≤ ``Thresholds.max_cl_order``) chosen by BIC.
4. *Vinnicombe ν-gap* between the identified and the computed closed-loop transfer functions
   ``B̂T/P̂`` (CLID: "gap … between identified and computed closed loop transfer function").
5. *Time-domain fit* ``100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)`` %.

The thresholds of tests 3–5 are not in the seed; they are :class:`Thresholds` with documented
defaults (the seed's good model has ν-gap 0.0105).

*Bounded cost.* Tests 1, 2 and 5 (RN, loss, fit) are O(N) passes over all the data given
(offline: the identifier's last ``history`` samples; live: the kept history of the periodic
request). The identified closed loop of tests 3–4 (up to ``max_cl_order`` output-error fits,
each tens of Levenberg–Marquardt iterations over its samples) runs on the last
``oe_window`` samples only (:data:`OE_WINDOW`), so a validation costs a bounded amount whatever
the history; live and offline share this one bound.

*Scale safety.* RN, loss and fit are computed on data divided by powers of two
(:func:`~clid_ros.core.batch.pow2_scale`), so values near the overflow scale neither overflow a
square nor pass a test by overflow; a statistic that cannot be computed (non-finite prediction,
``ŷ ≡ 0``) is NaN and its test fails. Data or a model that cannot be validated at all raise
``DataError`` with one line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment
from scipy.signal import lfilter

from .batch import closed_loop_output, fit_oe, pow2_scale
from .errors import ClidError, DataError
from .poly import (
    RST,
    FloatArray,
    TransferFunction,
    char_poly,
    degree,
    is_schur_stable,
    pmul,
    roots,
)

# 001_d05c7d16d2c69aac.txt, "Statistical Model Validation":
# |RN(i)| <= 2.17/sqrt(N), practical value 0.15
RN_FACTOR = 2.17
RN_PRACTICAL = 0.15

#: samples (the last ones) on which the identified closed loop's output-error fits run; see
#: README, "Reading the validation verdicts" for the measurement behind the value
OE_WINDOW = 20_000


@dataclass(frozen=True)
class Thresholds:
    """Pass thresholds of the tests whose bound the seed does not fix."""

    nu_gap: float = 0.1
    pole_distance: float = (
        0.25  # true SIMUBF model: 95th percentile 0.10 (setpoint), 0.21 (actuator)
    )
    pole_min_magnitude: float = 0.3
    fit_percent: float = 50.0
    max_cl_order: int = 8  # order cap of the closed loop identified from [r, y]
    cancellation_distance: float = 0.1  # identified-loop fits with a closer pole-zero pair: skipped


@dataclass(frozen=True)
class ValidationTest:
    """One pass/fail test of :func:`validate`: ``value relation bound``.

    ``value`` names the statistic and ``bound`` its bound, both keys of
    :meth:`ValidationResult.as_dict` (``bound`` a key of its ``thresholds`` when ``threshold``)
    and channels of :func:`validation_channels` (a threshold's channel is ``<bound>_threshold``).
    """

    test: str  # the key in ``verdicts``
    label: str
    value: str
    relation: str  # "<=" or ">="
    bound: str
    threshold: bool = False  # the bound is a field of :class:`Thresholds`

    @property
    def bound_channel(self) -> str:
        return f"{self.bound}_threshold" if self.threshold else self.bound


#: the tests, in the order of ``verdicts`` and of every table of them (README, "Reading the
#: validation verdicts")
VALIDATION_TESTS = (
    ValidationTest("uncorrelation", "uncorrelation |RN|max", "rn_max", "<=", "rn_threshold"),
    ValidationTest("uncorrelation_practical", "uncorrelation (practical)", "rn_max", "<=",
                   "rn_practical_threshold"),
    ValidationTest("pole_closeness", "pole closeness", "pole_distance", "<=", "pole_distance",
                   threshold=True),
    ValidationTest("nu_gap", "Vinnicombe nu-gap", "nu_gap", "<=", "nu_gap", threshold=True),
    ValidationTest("fit", "fit %", "fit_percent", ">=", "fit_percent", threshold=True),
)  # fmt: skip

#: the channels of ``clid/estimator/validation`` before the RN(i) (README, "Topics")
VALIDATION_CHANNELS = ("samples", "rn_max", "rn_threshold", "loss", "nu_gap", "fit_percent",
                       "pole_distance")  # fmt: skip


def verdict(value: float | None, bound: float | None, relation: str) -> str:
    """``"pass"`` when ``value <= bound`` (``relation`` ``"<="``) or ``value >= bound``
    (``">="``) holds, else ``"fail"``; a missing (None) or NaN value or bound fails."""
    if relation not in ("<=", ">="):
        raise ValueError(f"relation must be '<=' or '>=', got {relation!r}")
    if value is None or bound is None:
        return "fail"
    ok = value <= bound if relation == "<=" else value >= bound
    return "pass" if ok else "fail"


@dataclass(frozen=True)
class VerdictRow:
    """One line of a verdict table: the test, its value, relation, bound and verdict."""

    test: str
    label: str
    value: float | None  # None: not finite (null in the JSON) or not known
    relation: str
    bound: float | None  # None: not known
    verdict: str


def verdict_rows(v: Mapping[str, Any]) -> list[VerdictRow]:
    """The rows of the verdict table of a validation in the shape of
    :meth:`ValidationResult.as_dict` (the result JSON's ``validation``, or
    :func:`validation_from_channels` of the live topic), with the bounds it carries.

    The verdict is the one ``v["verdicts"]`` carries; a test without one gets
    :func:`verdict` of its value and bound (how :func:`validate` decides).
    """
    thresholds = v.get("thresholds") or {}
    carried = v.get("verdicts") or {}
    rows = []
    for t in VALIDATION_TESTS:
        value = v.get(t.value)
        bound = thresholds.get(t.bound) if t.threshold else v.get(t.bound)
        value = None if value is None else float(value)
        bound = None if bound is None else float(bound)
        rows.append(
            VerdictRow(
                test=t.test,
                label=t.label,
                value=value,
                relation=t.relation,
                bound=bound,
                verdict=carried.get(t.test) or verdict(value, bound, t.relation),
            )
        )
    return rows


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass
class ValidationResult:
    """Everything :func:`validate` computes (JSON-able through :meth:`as_dict`)."""

    samples: int
    rn: FloatArray
    rn_threshold: float
    rn_max: float
    loss: float
    nu_gap: float
    poles_computed: np.ndarray
    poles_identified: np.ndarray
    pole_distance: float
    fit_percent: float
    verdicts: dict[str, str]
    yhat: FloatArray = field(repr=False)
    thresholds: Thresholds = field(default_factory=Thresholds)
    identified_cl: TransferFunction | None = field(default=None, repr=False)
    computed_cl: TransferFunction | None = field(default=None, repr=False)

    @property
    def passed(self) -> bool:
        return all(v == "pass" for v in self.verdicts.values())

    def as_dict(self) -> dict[str, Any]:
        """The JSON form; a statistic that is not finite is ``None`` (``null``), never NaN."""

        def cplx(z: np.ndarray) -> list[list[float]]:
            return [[float(np.real(p)), float(np.imag(p))] for p in z]

        return {
            "samples": self.samples,
            "rn": [_finite_or_none(x) for x in self.rn],
            "rn_threshold": self.rn_threshold,
            "rn_practical_threshold": RN_PRACTICAL,
            "rn_max": _finite_or_none(self.rn_max),
            "loss": _finite_or_none(self.loss),
            "nu_gap": _finite_or_none(self.nu_gap),
            "poles_computed": cplx(self.poles_computed),
            "poles_identified": cplx(self.poles_identified),
            "pole_distance": _finite_or_none(self.pole_distance),
            "fit_percent": _finite_or_none(self.fit_percent),
            "verdicts": dict(self.verdicts),
            "thresholds": {
                "nu_gap": self.thresholds.nu_gap,
                "pole_distance": self.thresholds.pole_distance,
                "pole_min_magnitude": self.thresholds.pole_min_magnitude,
                "fit_percent": self.thresholds.fit_percent,
            },
        }


def threshold_channels(th: Thresholds) -> dict[str, float]:
    """The bounds of :data:`VALIDATION_TESTS` that are not among :data:`VALIDATION_CHANNELS`,
    by channel name (``rn_practical_threshold``, ``pole_distance_threshold``, …)."""
    bounds = {
        "rn_practical_threshold": RN_PRACTICAL,
        "pole_distance": th.pole_distance,
        "nu_gap": th.nu_gap,
        "fit_percent": th.fit_percent,
    }
    return {
        t.bound_channel: float(bounds[t.bound])
        for t in VALIDATION_TESTS
        if t.bound_channel not in VALIDATION_CHANNELS
    }


def validation_channels(val: ValidationResult) -> tuple[list[str], list[float]]:
    """Names and values of the ``clid/estimator/validation`` JointState: ``samples, rn_max,
    rn_threshold, loss, nu_gap, fit_percent, pole_distance, rn0…rn<imax>``, then the bounds the
    validation used (:func:`threshold_channels`: ``rn_practical_threshold,
    pole_distance_threshold, nu_gap_threshold, fit_percent_threshold``)."""
    stats = {
        "samples": val.samples,
        "rn_max": val.rn_max,
        "rn_threshold": val.rn_threshold,
        "loss": val.loss,
        "nu_gap": val.nu_gap,
        "fit_percent": val.fit_percent,
        "pole_distance": val.pole_distance,
    }
    bounds = threshold_channels(val.thresholds)
    names = [*VALIDATION_CHANNELS, *(f"rn{i}" for i in range(val.rn.size)), *bounds]
    values = [float(stats[n]) for n in VALIDATION_CHANNELS]
    values += [float(x) for x in val.rn]
    values += list(bounds.values())
    return names, values


def validation_from_channels(channels: Mapping[str, float]) -> dict[str, Any]:
    """The inverse of :func:`validation_channels`: the channels (name → value) in the shape of
    :meth:`ValidationResult.as_dict` (no verdicts, no poles); missing channels stay missing."""
    out: dict[str, Any] = {k: float(channels[k]) for k in VALIDATION_CHANNELS if k in channels}
    if "samples" in out:
        n = out.pop("samples")
        if math.isfinite(n):
            out["samples"] = int(n)
    lags = sorted(int(k[2:]) for k in channels if k[:2] == "rn" and k[2:].isdigit())
    out["rn"] = [float(channels[f"rn{i}"]) for i in lags]
    thresholds = {}
    for t in VALIDATION_TESTS:
        if t.bound_channel in channels and t.bound_channel not in VALIDATION_CHANNELS:
            if t.threshold:
                thresholds[t.bound] = float(channels[t.bound_channel])
            else:
                out[t.bound] = float(channels[t.bound_channel])
    out["thresholds"] = thresholds
    return out


def hold_nonfinite(x: np.ndarray) -> np.ndarray:
    """Replace non-finite samples by the previous finite one (0 before the first)."""
    out = np.asarray(x, dtype=float).copy()
    bad = ~np.isfinite(out)
    idx = np.where(bad, 0, np.arange(out.size))
    np.maximum.accumulate(idx, out=idx)
    out = out[idx]
    out[~np.isfinite(out)] = 0.0
    return out


def uncorrelation_test(eps: ArrayLike, yhat: ArrayLike, imax: int) -> FloatArray:
    """``RN(i)``, ``i = 0 … imax`` (001_d05c7d16d2c69aac.txt, "« Uncorrelation » Test"); ε is
    centred."""
    e = np.asarray(eps, dtype=float)
    yh = np.asarray(yhat, dtype=float)
    N = e.size
    if not (np.all(np.isfinite(e)) and np.all(np.isfinite(yh))) or N == 0:
        return np.full(imax + 1, math.nan)  # not computable: the test fails
    # RN is invariant to scaling ε and ŷ: divide each by a power of two near its largest
    # magnitude (exact) so that no square overflows (data near 1e308: no pass by overflow)
    se, sy = pow2_scale(e), pow2_scale(yh)
    e = e / se
    e_raw2 = float(np.mean(e**2))
    e = e - e.mean()
    yh = yh / sy
    out = np.zeros(imax + 1)
    e2 = float(np.mean(e**2))
    y2 = float(np.mean(yh**2))
    if y2 == 0.0:
        return np.full(imax + 1, math.nan)  # ŷ ≡ 0: RN is not defined
    if e_raw2 == 0.0:
        return out  # ε ≡ 0: an exact model
    if e2 <= 1e-20 * e_raw2:
        # ε is a constant offset ≥ 1e10 times its own variation: centring left rounding only
        return np.full(imax + 1, math.nan)
    # a residual at rounding level (noise-free data, exact model) is uncorrelated by definition:
    # mean ε² ≤ 1e-24 mean ŷ² in the original units
    if e2 == 0.0 or (
        math.log(e2) + 2 * math.log(se) <= math.log(1e-24) + math.log(y2) + 2 * math.log(sy)
    ):
        return out
    denom = math.sqrt(y2 * e2)
    for i in range(imax + 1):
        out[i] = float(np.dot(e[i:], yh[: N - i])) / N / denom
    return out


def _winding_number(values: np.ndarray) -> int:
    """Winding number of a closed curve sampled along ``z = e^{jω}``, ω increasing, counted in
    Vinnicombe's orientation for discrete time: the unit circle bounds the instability region
    ``|z| > 1`` and is traversed clockwise around it, so the counter-clockwise turns in the
    ``e^{jω}`` order are negated."""
    phase = np.unwrap(np.angle(np.concatenate([values, values[:1]])))
    return -round(float(phase[-1] - phase[0]) / (2 * math.pi))


def nu_gap(G1: TransferFunction, G2: TransferFunction, n_freq: int = 4096) -> float:
    """Vinnicombe ν-gap of two SISO discrete-time transfer functions.

    ``δ_ν = max_ω |G1 − G2| / (√(1+|G1|²) √(1+|G2|²))`` when the winding condition
    ``wno(1 + G2* G1) + η(G1) − η(G2) − η0(G2) = 0`` holds (η: poles outside, η0: poles on the unit
    circle), else 1 (Vinnicombe, IEEE TAC 38(9), 1993). A frequency response that is not finite
    on the grid (a coefficient overflow, a pole on it) gives 1, the largest distance.
    """
    w = np.linspace(0.0, 2 * math.pi, n_freq, endpoint=False) + math.pi / n_freq
    with np.errstate(all="ignore"):
        g1 = G1.freqresp(w)
        g2 = G2.freqresp(w)
        f = 1.0 + np.conj(g2) * g1
    if not (np.all(np.isfinite(g1)) and np.all(np.isfinite(g2)) and np.all(np.isfinite(f))):
        return 1.0
    if np.min(np.abs(f)) < 1e-12:
        return 1.0
    p1 = np.abs(G1.poles())
    p2 = np.abs(G2.poles())
    eta1 = int(np.sum(p1 > 1.0 + 1e-9))
    eta2 = int(np.sum(p2 > 1.0 + 1e-9))
    eta0_2 = int(np.sum(np.abs(p2 - 1.0) <= 1e-9))
    if _winding_number(f) + eta1 - eta2 - eta0_2 != 0:
        return 1.0
    kappa = np.abs(g1 - g2) / (np.sqrt(1.0 + np.abs(g1) ** 2) * np.sqrt(1.0 + np.abs(g2) ** 2))
    return float(np.max(kappa))


def _near_cancellation(tf: TransferFunction, tol: float) -> bool:
    """True if some pole lies within ``tol`` of a zero (the fit has a spurious pole-zero pair)."""
    z = roots(tf.num)
    p = roots(tf.den)
    if z.size == 0 or p.size == 0:
        return False
    return bool(np.min(np.abs(p[:, None] - z[None, :])) < tol)


def pole_distance(
    computed: np.ndarray, identified: np.ndarray, min_magnitude: float = 0.3
) -> float:
    """Largest distance between the dominant computed poles (``|z| ≥ min_magnitude``) and the
    identified poles assigned to them one-to-one (scipy.optimize.linear_sum_assignment).

    Poles closer to the origin decay within a few samples, carry little of the output's energy and
    are poorly determined by the r → y fit, so they are left out of the distance (they are still
    reported and plotted). ``inf`` if there is nothing to compare or a pole is not finite.
    """
    if not (np.all(np.isfinite(computed)) and np.all(np.isfinite(identified))):
        return math.inf
    dom = computed[np.abs(computed) >= min_magnitude]
    if dom.size == 0:
        dom = computed[np.argsort(-np.abs(computed))[:1]]
    if dom.size == 0 or identified.size == 0:
        return math.inf
    cost = np.abs(dom[:, None] - identified[None, :])
    rows, cols = linear_sum_assignment(cost)
    return float(np.max(cost[rows, cols]))


def _norm(x: FloatArray) -> float:
    """``‖x‖`` without overflow of the squares (``inf`` only if the norm itself overflows)."""
    s = pow2_scale(x)
    with np.errstate(over="ignore"):
        return float(np.linalg.norm(x / s)) * s


def _centred_norm(x: FloatArray) -> float:
    """``‖x − x̄‖``, scale-safe (:func:`_norm`); ``nan`` for non-finite ``x``."""
    if not np.all(np.isfinite(x)):
        return math.nan
    s = pow2_scale(x)
    xs = x / s
    with np.errstate(over="ignore"):
        return float(np.linalg.norm(xs - xs.mean())) * s


def _mean_square(x: FloatArray) -> float:
    """``1/N Σ x²``, scale-safe (``inf`` only if the value exceeds the float range)."""
    if not np.all(np.isfinite(x)):
        return math.nan
    s = pow2_scale(x)
    with np.errstate(over="ignore"):
        return float(np.mean((x / s) ** 2)) * s * s


def _ratio(a: float, b: float) -> float:
    with np.errstate(all="ignore"):
        return float(np.float64(a) / np.float64(b))


def validate(
    A: ArrayLike,
    B: ArrayLike,
    ctrl: RST,
    y: ArrayLike,
    r: ArrayLike,
    *,
    na: int,
    nb: int,
    d: int,
    thresholds: Thresholds | None = None,
    oe_window: int = OE_WINDOW,
    du: ArrayLike | None = None,
) -> ValidationResult:
    """All closed-loop validation statistics of model ``(A, B)`` under ``ctrl`` on data ``y, r``.

    ``ctrl`` is the controller as the predictor sees it (``T = S`` for actuator injection);
    ``r`` is the excitation entering through ``T``; ``du`` the deviation δ of the input the
    plant applied from the controller's answers (a late answer held an earlier input:
    :func:`~clid_ros.core.closedloop.input_deviation`), a known signal at the actuator: the
    prediction is ``ŷ = (B T / P) r + (B S / P) δ``, and the identified closed loop ``r → y`` is
    fitted on ``y − (B S / P) δ``. RN, loss and fit use every sample given; the
    identified closed loop (pole closeness, ν-gap) is fitted on the last ``oe_window`` samples
    (:data:`OE_WINDOW`), which bounds the cost of a validation.

    Raises
    ------
    DataError
        One line: ``y``/``r`` not 1-D of equal length or not numbers, no finite excitation, fewer
        than 10 finite samples or not more than the largest RN lag ``max(na, nb + d)``, orders or
        ``oe_window`` out of range, or a model (``A``, ``B``, ``P = AS + BR``) that is not finite.
    """
    th = thresholds or Thresholds()
    for name, val, low in (("na", na, 0), ("nb", nb, 0), ("d", d, 0), ("oe_window", oe_window, 10)):
        if isinstance(val, bool) or not isinstance(val, int | np.integer) or val < low:
            raise DataError(f"validation: {name} must be an integer >= {low}, got {val!r}")
    try:
        yy = np.asarray(y, dtype=float)
        rr = np.asarray(r, dtype=float)
        A_ = np.asarray(A, dtype=float)
        B_ = np.asarray(B, dtype=float)
    except (TypeError, ValueError) as exc:
        raise DataError(f"validation: y, r, A and B must be arrays of numbers ({exc})") from exc
    if yy.shape != rr.shape or yy.ndim != 1:
        raise DataError(f"y and r must be 1-D of equal length, got {yy.shape} and {rr.shape}")
    if not (np.all(np.isfinite(A_)) and np.all(np.isfinite(B_))):
        raise DataError("validation: the model has non-finite coefficients (diverged estimate)")
    ok = np.isfinite(yy) & np.isfinite(rr)
    if not np.any(np.isfinite(rr)):
        raise DataError("validation needs a finite excitation r")
    if not np.all(np.isfinite(rr)):
        rr = hold_nonfinite(rr)  # as the estimators do: a missing excitation holds its last value
    N = int(np.sum(ok))
    if N < 10:
        raise DataError(f"validation needs at least 10 finite samples, got {N}")
    imax = max(na, nb + d)
    if imax >= N:
        raise DataError(
            f"validation: not enough data: {N} finite samples for RN lags up to "
            f"max(na, nb + d) = {imax}"
        )
    P = char_poly(A_, B_, ctrl)
    if not np.all(np.isfinite(P)):
        raise DataError("validation: the closed-loop polynomial A S + B R overflows")
    dd = None
    if du is not None:
        dd = np.asarray(du, dtype=float)
        if dd.shape != yy.shape or not np.all(np.isfinite(dd)):
            raise DataError(f"validation: du must be finite and of the shape of y {yy.shape}")
    with np.errstate(all="ignore"):  # an unstable model's prediction may overflow: tests fail
        yhat = closed_loop_output(A_, B_, ctrl, rr)
        y_del = None if dd is None else np.asarray(lfilter(pmul(B_, ctrl.S), P, dd), dtype=float)
        if y_del is not None:
            yhat = yhat + y_del
        eps = np.where(ok, yy - yhat, 0.0)
    eps_v = eps[ok]
    yhat_v = yhat[ok]
    rn = uncorrelation_test(eps_v, yhat_v, imax)
    rn_threshold = RN_FACTOR / math.sqrt(N)
    rn_max = float(np.max(np.abs(rn[1:]))) if imax >= 1 else 0.0
    loss = _mean_square(eps_v)
    yv = yy[ok]
    spread = _centred_norm(yv)
    if not math.isfinite(spread) or not np.all(np.isfinite(eps_v)):
        fit = math.nan
    else:
        fit = 100.0 * (1.0 - _ratio(_norm(eps_v), spread)) if spread > 0 else -math.inf

    computed = TransferFunction(pmul(B_, ctrl.T), P)
    try:
        poles_c = roots(P)
    except ClidError as exc:
        raise DataError(f"validation: {exc}") from exc
    # identified closed loop r -> y: output-error fits of increasing order (capped: a DMC makes
    # deg P large), the order chosen by BIC = N log(loss) + k log(N)
    ident: TransferFunction | None = None
    # the fits run on the last oe_window samples (bounded cost); missing y: the model's own
    # prediction (no information)
    win = slice(max(0, yy.size - oe_window), yy.size)
    y_fill = np.where(ok[win], yy[win], yhat[win])
    if y_del is not None:
        y_fill = y_fill - y_del[win]  # the part of y the excitation r explains
    r_win = rr[win]
    n_win = int(np.sum(ok[win]))
    best = math.inf
    for n_cl in range(1, min(degree(P), th.max_cl_order) + 1):
        try:
            cand = fit_oe(r_win, y_fill, n_cl, n_cl, nk=d + 1)
        except (ClidError, np.linalg.LinAlgError, ValueError):
            continue
        if not (0 < cand.loss < math.inf and is_schur_stable(cand.tf.den)):
            continue  # the true loop is stable: an unstable fit is an over-fit of the noise
        try:
            if n_cl > 1 and _near_cancellation(cand.tf, th.cancellation_distance):
                continue  # a pole-zero pair that (nearly) cancels: the data do not support it
        except ClidError:
            continue
        bic = n_win * math.log(cand.loss) + 2 * n_cl * math.log(n_win)
        if bic < best:
            best, ident = bic, cand.tf
    if ident is not None:
        poles_i = roots(ident.den)
        gap = nu_gap(ident, computed)
    else:
        poles_i = np.zeros(0, dtype=complex)
        gap = 1.0
    pdist = pole_distance(poles_c, poles_i, th.pole_min_magnitude)

    values = {"rn_max": rn_max, "pole_distance": pdist, "nu_gap": gap, "fit_percent": fit}
    bounds = {
        "rn_threshold": rn_threshold,
        "rn_practical_threshold": RN_PRACTICAL,
        "pole_distance": th.pole_distance,
        "nu_gap": th.nu_gap,
        "fit_percent": th.fit_percent,
    }
    verdicts = {
        t.test: verdict(values[t.value], bounds[t.bound], t.relation) for t in VALIDATION_TESTS
    }
    return ValidationResult(
        samples=N,
        rn=rn,
        rn_threshold=rn_threshold,
        rn_max=rn_max,
        loss=loss,
        nu_gap=gap,
        poles_computed=poles_c,
        poles_identified=poles_i,
        pole_distance=pdist,
        fit_percent=fit,
        verdicts=verdicts,
        yhat=yhat,
        thresholds=th,
        identified_cl=ident,
        computed_cl=computed,
    )
