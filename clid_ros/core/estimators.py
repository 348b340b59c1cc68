"""Recursive closed-loop estimators: open-loop RLS, CLOE, F-CLOE, AF-CLOE and X-CLOE, and the
recursive prediction-error forms of the direct approach: RELS, RML (ARMAX) and ROE (output error).

All eight share one parameter adaptation algorithm (PAA) and one sample loop
(:mod:`clid_ros.core.kernels`, equations in its docstring; Landau, 001_d05c7d16d2c69aac.txt,
"The CLOE Algorithms", "X-CLOE – the algorithm", "The Parameter Adaptation Algorithm"). The
per-sample API (:meth:`Estimator.update`) and the batch API (:meth:`Estimator.run`) call the same
kernel and therefore give identical numbers.

Gain schedules (CLID ``lam1``/``lam0``, 001_d05c7d16d2c69aac.txt "CLID Toolbox"):

* decreasing gain: ``lam1 = 1`` (``lam0`` irrelevant);
* fixed forgetting: ``0 < lam1 < 1``, ``lam0 = 1``;
* variable forgetting: ``lam1(t) = lam0·lam1(t-1) + 1 - lam0`` with ``lam1(0), lam0 < 1``;
* constant trace: any of the above, with ``F`` rescaled so that ``trace F`` never drops below
  ``trace_target`` (Landau, Lozano & M'Saad, "Adaptive Control", 1997, §3.2.3).

Each algorithm has its default schedule (:data:`DEFAULT_SCHEDULES`, :func:`default_schedule`):
an :class:`EstimatorConfig` given no schedule, and the settings of ``clid`` and the estimator
node given no ``lam1``/``lam0``, get it.

``F0 = fin·I`` (CLID's help scales by ``nA+nB``: pass ``fin = 1000·(nA+nB)`` to reproduce it).
``trace F`` is capped at ``trace_max`` (default ``trace F0``) so that forgetting without
excitation cannot wind the covariance up.

Bad samples: a non-finite ``y(t)`` skips that update (θ unchanged) and is counted; for RLS a
regressor holding a non-finite past ``y`` or ``u`` skips the update likewise; a non-finite
excitation ``r(t)`` is replaced by the previous excitation value and counted. The closed-loop
predictor of the CLOE family depends only on ``r`` and θ, never on ``y``, so a skipped ``y``
does not disturb it. X-CLOE takes ``ε_CL(t) = 0`` where ``y(t)`` is missing. RELS, RML and ROE
skip like RLS (their regressors hold the measured y and u); RELS / RML take the residual
``ε(t) = 0`` where it is not finite, RML's filter 1/Ĉ takes a non-finite regressor entry as 0,
and ROE holds ``ŷ(t) = ŷ(t-1)`` where a missing u leaves the prediction undefined: one bad
sample is forgotten after a few samples, it does not propagate through the recursions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import kernels as K
from .accel import get_kernel
from .errors import DataError, ModelError, ParameterError
from .poly import RST, FloatArray, char_poly, check_monic, delay_numerator, is_schur_stable, pmul

ALGORITHMS: dict[str, int] = {
    "rls": K.ALG_RLS,
    "cloe": K.ALG_CLOE,
    "fcloe": K.ALG_FCLOE,
    "afcloe": K.ALG_AFCLOE,
    "xcloe": K.ALG_XCLOE,
    "rels": K.ALG_RELS,
    "rml": K.ALG_RML,
    "roe": K.ALG_ROE,
}

#: algorithms of the direct (open-loop type) approach: regressors of the measured y and u, no
#: closed-loop predictor, so no controller is needed and u is required
MEASURED_INPUT = ("rls", "rels", "rml", "roe")

#: algorithms whose model has a noise polynomial C (:meth:`Estimator.model`)
NOISE_MODEL = ("xcloe", "rels", "rml")

#: F-CLOE freezes its filter at its own estimate after this many updates (unless given a model);
#: AF-CLOE runs as CLOE for this many updates before it starts filtering by S/P̂(t): with
#: F0 = 1000·I the first tens of estimates are far off, and a stable but wrong P̂ early on
#: slows convergence (measured on SIMUBF, 50 seeds: std of b2 0.089 without warm-up, 0.043 with).
#: RML runs as RELS for this many updates before it filters by 1/Ĉ(t): on open-loop ARMAX data
#: (test_recursive_pem, C = 1 - 0.5q⁻¹ + 0.2q⁻², N = 4000, 20 seeds) with a decreasing gain,
#: the largest distance to the batch ARMAX optimum is 4.4 of its standard deviations without
#: warm-up (an early, wrong stable Ĉ), 0.70 after 20 updates, 0.46 after 50 and 0.50 after 100;
#: with RML's default variable forgetting (which forgets the early Ĉ anyway) 0.92…0.94 for all.
DEFAULT_FILTER_AFTER = {"fcloe": 256, "afcloe": 50, "rml": 50}

ALGORITHM_TITLES = {
    "rls": "OL type identification (RLS)",
    "cloe": "CLOE",
    "fcloe": "F-CLOE",
    "afcloe": "AF-CLOE",
    "xcloe": "X-CLOE",
    "rels": "RELS (direct, recursive)",
    "rml": "RML (direct, recursive)",
    "roe": "ROE (direct, recursive)",
}


def _check_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    val = float(value)
    if not math.isfinite(val):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return val


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise ParameterError(f"{name} must be >= {low}, got {value}")
    return int(value)


@dataclass(frozen=True)
class GainSchedule:
    """Adaptation-gain schedule of the PAA: ``F⁻¹(t+1) = λ1(t) F⁻¹(t) + λ2 Φ Φᵀ``."""

    lam1: float = 1.0
    lam0: float = 1.0
    lam2: float = 1.0
    trace_target: float | None = None
    trace_max: float | None = None

    def __post_init__(self) -> None:
        lam1 = _check_number("lam1", self.lam1)
        lam0 = _check_number("lam0", self.lam0)
        lam2 = _check_number("lam2", self.lam2)
        if not 0.0 < lam1 <= 1.0:
            raise ParameterError(f"lam1 must be in (0, 1], got {self.lam1}")
        if not 0.0 < lam0 <= 1.0:
            raise ParameterError(f"lam0 must be in (0, 1], got {self.lam0}")
        if not 0.0 < lam2 < 2.0:
            raise ParameterError(f"lam2 must be in (0, 2), got {self.lam2}")
        for name in ("trace_target", "trace_max"):
            val = getattr(self, name)
            if val is not None and not _check_number(name, val) > 0.0:
                raise ParameterError(f"{name} must be > 0, got {val}")
        if (
            self.trace_target is not None
            and self.trace_max is not None
            and self.trace_target > self.trace_max
        ):
            raise ParameterError(
                f"trace_target ({self.trace_target}) must not exceed trace_max ({self.trace_max})"
            )

    @property
    def kind(self) -> str:
        base = (
            "decreasing gain"
            if self.lam1 == 1.0
            else ("fixed forgetting" if self.lam0 == 1.0 else "variable forgetting")
        )
        return base + (" + constant trace" if self.trace_target is not None else "")


#: Default ``(lam1(0), lam0)`` of each algorithm: the schedule with the best accuracy on the
#: SIMUBF table (``benchmarks/simubf_table.py``, ``benchmarks/schedule_search.py``). Candidates:
#: CLID's three schedules (001_d05c7d16d2c69aac.txt, "CLID Toolbox": decreasing gain, the CLID
#: default; fixed forgetting 0.95 < lam1 < 1; variable forgetting 0.95 < lam1, lam0 < 1), here
#: decreasing gain, fixed forgetting 0.998/0.999, variable forgetting lam1(0) = 0.95…0.995 ×
#: lam0 = 0.98…0.999. Measure: rmse of a1, a2, b1, b2 against the nominal model over noise seeds,
#: divided by the rmse of the batch closed-loop output-error optimum on the same data
#: (``clid_ros.core.batch.fit_cloe_batch``); the worst of the four ratios ranks the schedules.
#:
#: * X-CLOE: variable forgetting 0.99/0.999. Its convergence condition ``1/C − λ2/2`` strictly
#:   positive real (001_d05c7d16d2c69aac.txt, "X-CLOE Properties") fails for SIMUBF's
#:   ``C = 1 + 1.6q⁻¹ + 0.9q⁻²`` (min Re 1/C(e^jω) = −3.0): with a decreasing gain the early,
#:   wrong noise-model estimates are never forgotten: worst ratio 1.67 on the table's 50 seeds
#:   (N = 1024), 1.46 on 200 seeds, 1.25 at N = 256 and 1.79 at N = 8192 (50 seeds each). With
#:   0.99/0.999: 0.89, 0.97, 0.89 and 1.05 (below 1: X-CLOE models the noise, the output-error
#:   optimum does not). Faster forgetting measures better at N = 1024 (0.98/0.995: 0.81 on the
#:   table) but worse on longer records (1.26 at N = 8192); slower forgetting measures worse on
#:   short ones (0.995/0.999: 1.06 at N = 256) and no better on long ones (1.08 at N = 8192);
#:   CLID's usual 0.95/0.995 measures 1.00 on the table and 1.41 at N = 8192 (20 seeds).
#:   0.99/0.999 has the lowest worst ratio over N = 256, 1024 and 8192.
#: * CLOE, F-CLOE, AF-CLOE: decreasing gain (worst ratio 1.10, 1.05, 1.09 on the table's
#:   50 seeds; on seeds 50…199: 1.06, 1.02, 1.26, the last AF-CLOE's b2, 1.24 at best
#:   with any schedule). No variable forgetting measures better by more than the seed-to-seed noise
#:   (0.03) on both seed sets; fixed forgetting 0.999 measures alike at N = 1024 but does not
#:   converge (worst ratio 2.3–2.8 at N = 8192, 20 seeds).
#: * RLS: decreasing gain. Open-loop least squares is biased on closed-loop data (worst ratio
#:   3.94; 3.93 at best with any schedule): it is the table's negative reference.
#: * RELS, RML (direct, on u → y, nc = 2): variable forgetting, as X-CLOE and for the same
#:   reason (SIMUBF's 1/C is not positive real; the early noise-model estimates must be
#:   forgotten). Worst ratio, decreasing gain: RELS 1.64, RML 1.62 on the table's 50 seeds (N =
#:   1024); 1.16, 1.34 at N = 256 and 1.67, 0.95 at N = 8192 (20 seeds). Candidates 0.95/0.995,
#:   0.98/0.995, 0.99/0.999, 0.995/0.999; the lowest worst ratio over N = 256, 1024, 8192:
#:   RELS 0.99/0.999 (0.80, 0.87, 1.02; 0.98/0.995 measures 0.77 at N = 1024 but 1.37 at 8192),
#:   RML 0.98/0.995 (0.90, 0.70, 0.51).
#: * ROE: decreasing gain (output error on u → y: biased on closed-loop data, no noise model to
#:   forget; not searched).
DEFAULT_SCHEDULES: dict[str, tuple[float, float]] = {
    "rls": (1.0, 1.0),
    "cloe": (1.0, 1.0),
    "fcloe": (1.0, 1.0),
    "afcloe": (1.0, 1.0),
    "xcloe": (0.99, 0.999),
    "rels": (0.99, 0.999),
    "rml": (0.98, 0.995),
    "roe": (1.0, 1.0),
}


def default_schedule(
    algorithm: str,
    *,
    lam1: float | None = None,
    lam0: float | None = None,
    trace_target: float | None = None,
    trace_max: float | None = None,
) -> GainSchedule:
    """The gain schedule of ``algorithm`` with ``lam1``/``lam0`` not given (None) taken from
    :data:`DEFAULT_SCHEDULES`, each on its own (``lam1 = 0.98`` alone for X-CLOE: variable
    forgetting 0.98/0.999)."""
    if algorithm not in DEFAULT_SCHEDULES:
        raise ParameterError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {algorithm!r}")
    d1, d0 = DEFAULT_SCHEDULES[algorithm]
    return GainSchedule(
        lam1=d1 if lam1 is None else lam1,
        lam0=d0 if lam0 is None else lam0,
        trace_target=trace_target,
        trace_max=trace_max,
    )


#: :class:`EstimatorConfig`'s ``schedule`` when none is given (compared by identity): replaced
#: by the algorithm's :func:`default_schedule`. ``GainSchedule()`` itself is decreasing gain.
ALGORITHM_DEFAULT = GainSchedule()


@dataclass(frozen=True)
class EstimatorConfig:
    """Structure and settings of one recursive estimator.

    ``na``, ``nb``: orders of ``A = 1 + a1 q⁻¹ + …`` and ``B = b1 q⁻¹ + …``; ``d``: pure delay
    in samples; ``nc``: order of ``C`` (X-CLOE, RELS, RML; default ``na``). ``filter_model``: fixed
    ``(A, B)`` of F-CLOE's filter ``S/P̂``; without it F-CLOE runs as CLOE for ``filter_after``
    updates and then freezes the filter at its own current estimate (the first stable one from
    then on). AF-CLOE
    runs as CLOE for ``filter_after`` updates, then filters by the latest stable ``P̂(t)``.
    ``divergence_limit``: an estimate with an entry above it in magnitude (or not finite)
    stops the estimator until :meth:`Estimator.reset` (see :attr:`Estimator.diverged`).
    ``schedule``: the gain schedule; not given, the algorithm's (:data:`DEFAULT_SCHEDULES`).
    """

    algorithm: str
    na: int
    nb: int
    d: int = 0
    nc: int | None = None
    fin: float = 1000.0
    schedule: GainSchedule = ALGORITHM_DEFAULT
    filter_after: int | None = None
    filter_model: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    divergence_limit: float = 1e8

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ParameterError(
                f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}"
            )
        if self.schedule is ALGORITHM_DEFAULT:
            object.__setattr__(self, "schedule", default_schedule(self.algorithm))
        _check_int("na", self.na, 0)
        _check_int("nb", self.nb, 1)
        _check_int("d", self.d, 0)
        if self.nc is not None:
            _check_int("nc", self.nc, 0)
        fin = _check_number("fin", self.fin)
        if not fin > 0.0:
            raise ParameterError(f"fin must be > 0, got {self.fin}")
        if self.filter_after is not None:
            _check_int("filter_after", self.filter_after, 0)
        if not _check_number("divergence_limit", self.divergence_limit) > 0.0:
            raise ParameterError(f"divergence_limit must be > 0, got {self.divergence_limit}")

    @property
    def filter_after_eff(self) -> int:
        """Updates before F-CLOE/AF-CLOE/RML adopt a filter (default 256, 50 and 50)."""
        if self.filter_after is not None:
            return self.filter_after
        return DEFAULT_FILTER_AFTER.get(self.algorithm, 0)

    @property
    def nc_eff(self) -> int:
        return self.na if self.nc is None else self.nc

    def with_(self, **changes: Any) -> EstimatorConfig:
        return replace(self, **changes)


@dataclass(frozen=True)
class PlantModel:
    """Identified plant ``A y = B u + C e`` (``B`` full numerator with its delay zeros)."""

    A: FloatArray
    B: FloatArray
    d: int
    C: FloatArray | None = None

    @classmethod
    def from_theta(cls, theta: ArrayLike, na: int, nb: int, d: int) -> PlantModel:
        th = np.asarray(theta, dtype=float)
        A = np.concatenate([[1.0], th[:na]])
        B = delay_numerator(th[na : na + nb], d)
        return cls(A=A, B=B, d=d)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"A": self.A.tolist(), "B": self.B.tolist(), "d": self.d}
        if self.C is not None:
            out["C"] = self.C.tolist()
        return out


@dataclass
class Trajectory:
    """Per-sample outputs of :meth:`Estimator.run`.

    ``consumed`` is the number of samples the estimator took: ``len(yhat)``, or fewer when the
    estimate diverged on sample ``consumed - 1`` before the end (the rows from ``consumed`` on
    are then NaN); :attr:`Estimator.diverged` says whether it diverged at all.
    """

    theta: NDArray[np.float64]  # (N, n_theta), θ̂ after sample t (empty without record)
    yhat: NDArray[np.float64]  # (N,), a posteriori closed-loop prediction ŷ(t)
    eps0: NDArray[np.float64]  # (N,), a priori error ε⁰(t) (NaN where no update happened)
    consumed: int


def xcloe_noise_order(na: int, nb: int, d: int, nc: int, ctrl: RST) -> int:
    """``nH = max(nC + nS, nA + nS, nB + d + nR)`` for ``H* = C*S - A*S - B*R``
    (001_d05c7d16d2c69aac.txt, "Identification in Closed Loop of ARMAX Models")."""
    ns = ctrl.S.size - 1
    nr = ctrl.R.size - 1
    return max(nc + ns, na + ns, nb + d + nr)


def xcloe_noise_polynomial(
    A: ArrayLike, B: ArrayLike, h: ArrayLike, ctrl: RST, nc: int
) -> FloatArray:
    """Recover ``C`` from X-CLOE's ``H*``: ``C* S = H* + A* S + B* R`` (least squares in C*).

    With ``A = 1 + q⁻¹A*``, ``B = q⁻¹B*``, ``C = 1 + q⁻¹C*`` and ``H* = C*S − A*S − B*R``
    (001_d05c7d16d2c69aac.txt, "Identification in Closed Loop of ARMAX Models").
    """
    hh = np.asarray(h, dtype=float)
    Astar = np.asarray(A, dtype=float)[1:]
    Bstar = np.asarray(B, dtype=float)[1:]
    num = np.zeros(max(hh.size, Astar.size + ctrl.S.size - 1, Bstar.size + ctrl.R.size - 1, 1))
    num[: hh.size] += hh
    if Astar.size:
        AS = pmul(Astar, ctrl.S)
        num[: AS.size] += AS
    BR = pmul(Bstar, ctrl.R)
    num[: BR.size] += BR
    if nc == 0:
        return np.array([1.0])
    rows = max(num.size, nc + ctrl.S.size - 1)
    M = np.zeros((rows, nc))
    for j in range(nc):
        M[j : j + ctrl.S.size, j] = ctrl.S
    rhs = np.zeros(rows)
    rhs[: num.size] = num
    cstar, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    return np.concatenate([[1.0], cstar])


class Estimator:
    """One recursive estimator (see the module docstring for the algorithms and their sources).

    ``controller`` is the RST controller *as seen by the predictor*: use
    ``rst.for_injection("actuator")`` (``T = S``) when the excitation is added to the plant input.
    RLS, RELS, RML and ROE (:data:`MEASURED_INPUT`) ignore it and need none.

    Divergence: once an update leaves θ̂ not finite or above ``config.divergence_limit`` in
    magnitude, that sample is completed and the estimator stops (:attr:`diverged`):
    :meth:`update` returns NaN and :meth:`run` consumes nothing until :meth:`reset`.
    """

    def __init__(
        self, config: EstimatorConfig, controller: RST | None = None, *, pure: bool | None = None
    ) -> None:
        self.config = config
        if config.algorithm not in MEASURED_INPUT and controller is None:
            raise ModelError(
                f"{config.algorithm} needs the controller (R, S, T): give --scenario or --R/--S/--T"
            )
        self.controller = controller if controller is not None else RST.of([0.0], [1.0], [0.0])
        if self.controller.S[0] == 0.0:
            raise ModelError("controller S must have s0 != 0")
        self._pure = pure
        self._use_kernel()
        self.nh = (
            xcloe_noise_order(config.na, config.nb, config.d, config.nc_eff, self.controller)
            if config.algorithm == "xcloe"
            else 0
        )
        #: order of Ĉ estimated by RELS / RML (0 for the others)
        self.nc = config.nc_eff if config.algorithm in ("rels", "rml") else 0
        self._alg = ALGORITHMS[config.algorithm]
        self.reset()

    # -- state -------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to ``θ̂ = 0``, ``F = F0``, empty histories, not diverged (a reset service calls
        this)."""
        c = self.config
        ctrl = self.controller
        sch = c.schedule
        trace_max = float(sch.trace_max if sch.trace_max is not None else self.n_theta * c.fin)
        if sch.trace_target is not None and sch.trace_target > trace_max:
            raise ParameterError(
                f"trace_target ({sch.trace_target}) exceeds the trace ceiling "
                f"({trace_max}, trace F0 by default): raise trace_max"
            )
        st = K.new_state(
            self._alg, c.na, c.nb, c.d, self.nh, ctrl.R, ctrl.S, ctrl.T,
            fin=c.fin, lam1=sch.lam1, lam0=sch.lam0, lam2=sch.lam2, trace_max=trace_max,
            trace_target=sch.trace_target if sch.trace_target is not None else 0.0,
            filter_after=c.filter_after_eff, divergence_limit=float(c.divergence_limit),
            nc=self.nc,
        )  # fmt: skip
        if c.algorithm == "fcloe" and c.filter_model is not None:
            A_f = check_monic(c.filter_model[0], "filter model A")
            B_f = np.asarray(c.filter_model[1], dtype=float)
            P_f = char_poly(A_f, B_f, ctrl)
            if not is_schur_stable(P_f):
                raise ModelError("F-CLOE filter model gives an unstable P = A S + B R")
            if P_f.size > st.Pf.size:
                raise ModelError(
                    f"F-CLOE filter model is of higher order than the estimated model "
                    f"(deg P = {P_f.size - 1} > {st.Pf.size - 1})"
                )
            st.Pf[: P_f.size] = P_f
            st = st._replace(filter_given=1)
        self._bind(st)

    def _use_kernel(self) -> None:
        self._kernel = get_kernel(pure=self._pure)
        self._run_block = self._kernel.run_block
        self._run_one = self._kernel.run_one

    def _bind(self, state: K.KernelState) -> None:
        self._state = state
        self._handle = self._kernel.bind(state)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle / deepcopy: the state arrays, not the compiled kernel's handle on them."""
        keep = ("_kernel", "_run_block", "_run_one", "_handle")
        return {k: v for k, v in self.__dict__.items() if k not in keep}

    def __setstate__(self, d: dict[str, Any]) -> None:
        self.__dict__.update(d)
        self._use_kernel()
        self._bind(self._state)

    @property
    def n_theta(self) -> int:
        c = self.config
        return c.na + c.nb + self.nh + self.nc

    # -- per sample ---------------------------------------------------------------------------
    def update(self, y: float, r: float, u: float = math.nan, ua: float = math.nan) -> float:
        """Consume one sample ``(y(t), r(t), u(t), u_a(t-1))``; returns the a posteriori
        prediction ŷ(t).

        ``r`` is the excitation as it enters the controller's ``T`` (setpoint injection) or the
        plant input (actuator injection, with ``T = S``); ``u`` is the controller's answer (the
        plant input by the law: RLS's regressor, and the reference of ``δ``); ``ua`` the input
        the plant applied over the period that ended at ``t`` (where it is not ``u(t-1)``, a
        late answer held the previous input: ``δ(t-1) = ua - u(t-1)`` enters the closed-loop
        predictor; NaN = unknown, taken as ``u(t-1)``). On a diverged estimator: returns NaN and
        consumes nothing.
        """
        return float(self._run_one(self._handle, float(y), float(r), float(u), float(ua)))

    @property
    def last_eps0(self) -> float:
        """A priori error ε⁰ of the last sample consumed (NaN if it made no update, before the
        first sample, and after an :meth:`update` refused by a diverged estimator)."""
        return float(self._state.eps0[0])

    @property
    def diverged(self) -> bool:
        """True once θ̂ diverged (not finite, or above ``config.divergence_limit``)."""
        return bool(self._state.diverged[0])

    def std_devs(self) -> FloatArray:
        """Parameter standard deviations ``√(σ̂² diag F)`` with σ̂² the mean ε⁰² (decreasing-gain
        least-squares interpretation: ``F ≈ (Σ Φ Φᵀ)⁻¹``)."""
        var = self.error_variance()
        diag = np.diag(self.covariance())
        return np.sqrt(np.maximum(diag, 0.0) * (var if math.isfinite(var) else math.nan))

    def theta_covariance(self) -> FloatArray:
        """``σ̂² F``: the covariance of θ̂ under the interpretation of :meth:`std_devs`."""
        var = self.error_variance()
        return np.asarray(self.covariance() * (var if math.isfinite(var) else math.nan), float)

    # -- batch ----------------------------------------------------------------------------------
    def run(
        self,
        y: ArrayLike,
        r: ArrayLike,
        u: ArrayLike | None = None,
        ua: ArrayLike | None = None,
        *,
        record: bool = True,
    ) -> Trajectory:
        """Consume whole arrays (continuing from the current state); same numbers as update()
        (``ua[k]``: the input applied over the period ending at sample k, see :meth:`update`).

        Stops after the sample on which the estimate diverged (``Trajectory.consumed``).
        """
        yy = np.ascontiguousarray(y, dtype=float)
        rr = np.ascontiguousarray(r, dtype=float)
        if yy.ndim != 1 or rr.shape != yy.shape:
            raise DataError(f"y and r must be 1-D of equal length, got {yy.shape} and {rr.shape}")
        if u is None:
            if self.config.algorithm in MEASURED_INPUT:
                raise DataError(f"{self.config.algorithm} needs the measured plant input u")
            uu = np.full(yy.shape, math.nan)
        else:
            uu = np.ascontiguousarray(u, dtype=float)
            if uu.shape != yy.shape:
                raise DataError(f"u must have the length of y ({yy.size}), got {uu.shape}")
        if ua is None:
            aa = np.full(yy.shape, math.nan)
        else:
            aa = np.ascontiguousarray(ua, dtype=float)
            if aa.shape != yy.shape:
                raise DataError(f"ua must have the length of y ({yy.size}), got {aa.shape}")
        n = self.n_theta
        theta = np.zeros((yy.size if record else 0, n)) if record else np.zeros((1, n))
        yhat = np.zeros(yy.size)
        eps = np.zeros(yy.size)
        consumed = int(self._run_block(self._handle, yy, rr, uu, aa, theta, yhat, eps, record))
        if consumed < yy.size:
            yhat[consumed:] = math.nan
            eps[consumed:] = math.nan
            if record:
                theta[consumed:] = math.nan
        return Trajectory(
            theta=theta if record else theta[:0], yhat=yhat, eps0=eps, consumed=consumed
        )

    # -- results --------------------------------------------------------------------------------
    @property
    def theta(self) -> FloatArray:
        return self._state.theta.copy()

    @property
    def samples(self) -> int:
        return int(self._state.t[0])

    def covariance(self) -> FloatArray:
        """Adaptation gain ``F = U D Uᵀ``."""
        U = self._state.U
        return np.asarray((U * self._state.D) @ U.T, dtype=float)

    @property
    def lam1(self) -> float:
        return float(self._state.lam1[0])

    def set_forgetting(self, lam1: float | None = None, lam0: float | None = None) -> None:
        """Change the forgetting factors at runtime (validated like :class:`GainSchedule`)."""
        sch = self.config.schedule
        new = replace(
            sch,
            lam1=sch.lam1 if lam1 is None else lam1,
            lam0=sch.lam0 if lam0 is None else lam0,
        )
        self.config = replace(self.config, schedule=new)
        if lam1 is not None:
            self._state.lam1[0] = new.lam1
        self._bind(self._state._replace(lam0=float(new.lam0)))

    def counters(self) -> dict[str, int]:
        st = self._state
        return {
            "samples": int(st.t[0]),
            "updates": int(st.updates[0]),
            "skipped_nonfinite_y": int(st.skipped_y[0]),
            "held_nonfinite_r": int(st.held_r[0]),
            "filter_adopted": int(st.filter_adopted[0]),
            "filter_rejected_unstable": int(st.filter_rejected[0]),
            "trace_clipped": int(st.trace_clipped[0]),
        }

    def error_variance(self) -> float:
        """Mean of ε⁰² over the updates performed (NaN before the first update)."""
        upd = int(self._state.updates[0])
        return float(self._state.sum_eps2[0] / upd) if upd else math.nan

    def model(self) -> PlantModel:
        c = self.config
        th = self._state.theta
        m = PlantModel.from_theta(th, c.na, c.nb, c.d)
        if c.algorithm == "xcloe":
            h = th[c.na + c.nb :]
            C = xcloe_noise_polynomial(m.A, m.B, h, self.controller, c.nc_eff)
            m = replace(m, C=C)
        elif c.algorithm in ("rels", "rml"):
            m = replace(m, C=np.concatenate([[1.0], th[c.na + c.nb : c.na + c.nb + self.nc]]))
        return m

    def parameter_names(self) -> list[str]:
        c = self.config
        names = [f"a{i + 1}" for i in range(c.na)] + [f"b{i + 1}" for i in range(c.nb)]
        names += [f"c{i + 1}" for i in range(self.nc)]
        return names + [f"h{i + 1}" for i in range(self.nh)]


def with_first_pass_filter(config: EstimatorConfig, first: Estimator) -> EstimatorConfig:
    """F-CLOE's configuration with the filter ``S/P̂`` of a first (CLOE) pass over the data, when
    that model gives a Schur-stable ``P̂ = Â S + B̂ R`` (a diverged pass gives none: the
    configuration is returned as it is)."""
    m = first.model()
    if first.diverged or not is_schur_stable(char_poly(m.A, m.B, first.controller)):
        return config
    return config.with_(filter_model=(tuple(m.A.tolist()), tuple(m.B.tolist())))


def identify(
    config: EstimatorConfig,
    controller: RST | None,
    y: ArrayLike,
    r: ArrayLike,
    u: ArrayLike | None = None,
    ua: ArrayLike | None = None,
    *,
    two_pass: bool = False,
    pure: bool | None = None,
) -> tuple[Estimator, Trajectory]:
    """Run one estimator over recorded data; F-CLOE ``two_pass`` first runs CLOE for its filter.

    ``two_pass`` reproduces CLID's ``fcloe`` usage (001_d05c7d16d2c69aac.txt, "CLID Toolbox":
    "F-CLOE needs an « estimated model » for filtering … a model identified with CLOE").
    """
    if two_pass and config.algorithm == "fcloe" and config.filter_model is None:
        first = Estimator(config.with_(algorithm="cloe"), controller, pure=pure)
        first.run(y, r, u, ua, record=False)
        config = with_first_pass_filter(config, first)
    est = Estimator(config, controller, pure=pure)
    traj = est.run(y, r, u, ua)
    return est, traj
