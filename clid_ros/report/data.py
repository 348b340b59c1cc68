"""What each report figure shows, computed apart from any plotting (python-control style).

One small frozen dataclass per figure, built by a pure numpy function from an identification run
(:class:`AlgorithmRun`); :mod:`clid_ros.report.figures` only draws them, so tests check the numbers
here and the artists there against each other.

* :class:`ParameterTrajectories` — θ̂(t) of the recursive estimator (Landau,
  001_d05c7d16d2c69aac.txt, "CLOE Algorithms"), with the true values when the scenario is known and
  the structure matches.
* :class:`LoopSignals` — excitation, setpoint, plant input and output with the model's closed-loop
  prediction ŷ (Rivera, 000_fd42851cc57276d6.txt, ITCLI's "Input signal" / "Output signal" /
  "Full input signal").
* :class:`Uncorrelation` — RN(i) with the ±2.17/√N band
  (001_d05c7d16d2c69aac.txt, "« Uncorrelation » Test").
* :class:`PoleMap` — closed-loop poles computed from model + controller (x) against those
  identified from [r, y] (o) (001_d05c7d16d2c69aac.txt, "Poles map").
* :class:`SensitivityCurves` — |Syp|, |Syr|, |Sup|, |Syv| and the r→y transfer in dB over the
  normalised frequency, model against truth (or a second model), with the Vinnicombe ν-gap
  (001_d05c7d16d2c69aac.txt, "Notations" and "Validation"; 000_fd42851cc57276d6.txt, ITCLI's
  "Additive Error" panel).
* :class:`StepResponses` — open-loop step responses of the identified plants against the true one
  (000_fd42851cc57276d6.txt, "Model Step Response Comparison").
* :class:`ComparisonTable` — the algorithms on the same data
  (001_d05c7d16d2c69aac.txt, "File SIMUBF – comparison of identified models").
* :class:`PowerSpectra` and :class:`AdditiveErrors` — ITCLI's "Power Spectrum" (input u and each
  model's residual ε) and "Additive Error" (|p − p̂| with the sensitivity function) panels
  (000_fd42851cc57276d6.txt, "ITCLI"; numbers by :mod:`clid_ros.core.spectra`).
* :class:`ClSubspaceCoefficients` — the impulse and step coefficients ``g_k``, ``s_k`` of the
  closed-loop subspace method with their ± 2σ band, against the true plant's and each CLOE-family
  model's (Kadali & Huang, 004_58c3dc5b85f23eba.txt, §3, eq. 39, figure 5;
  :mod:`clid_ros.core.clsubspace`).

Long records are decimated for plotting (:func:`plot_indices`): at most :data:`MAX_PLOT_POINTS`
points per figure's time axis, keeping in each bucket of samples the ones where each plotted
series is smallest and largest (min/max decimation: every peak and the envelope of the full trace
stay); records of up to :data:`MAX_PLOT_POINTS` samples are plotted whole.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..core.closedloop import LoopData
from ..core.estimators import ALGORITHM_TITLES, Estimator, EstimatorConfig, PlantModel, Trajectory
from ..core.online import Events
from ..core.plants import step_response
from ..core.poly import RST, char_poly, roots, sensitivities
from ..core.spectra import (
    Spectrum,
    additive_error,
    cloe_error_weight,
    output_sensitivity,
    power_spectrum,
    response_std,
)
from ..core.validation import RN_PRACTICAL, ValidationResult, hold_nonfinite

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: the four sensitivity functions of 001_d05c7d16d2c69aac.txt "Notations", then the r → y transfer
SENSITIVITY_NAMES = ("Syp", "Syr", "Sup", "Syv", "Hyr")

#: labels of the seed 001 table ("File SIMUBF – comparison of identified models")
METHOD_LABELS = ALGORITHM_TITLES  # the estimators' own titles: one table of names

#: the tests of :func:`clid_ros.core.validation.validate`, in the order of the README's table
TEST_ORDER = ("uncorrelation", "uncorrelation_practical", "pole_closeness", "nu_gap", "fit")


@dataclass
class AlgorithmRun:
    """One algorithm on the report's data: what ``clid identify --json`` prints, plus the
    estimator, its validation and its trajectory θ̂(t) (``estimators.identify``; decimated
    when ``theta_index`` is set, ``trajectory.consumed`` then counts every sample)."""

    config: EstimatorConfig
    estimator: Estimator
    validation: ValidationResult
    result: dict[str, Any]
    trajectory: Trajectory
    std: FloatArray
    #: samples of ``trajectory.theta`` when the report kept a decimated trajectory
    #: (:class:`MinMaxDecimator`); None: every sample
    theta_index: NDArray[np.int_] | None = None

    @property
    def algorithm(self) -> str:
        return self.config.algorithm

    @property
    def model(self) -> PlantModel:
        return self.estimator.model()

    @property
    def names(self) -> list[str]:
        return list(self.result["parameter_names"])


def method_label(algorithm: str) -> str:
    return METHOD_LABELS.get(algorithm, algorithm)


def failed_tests(verdicts: dict[str, str]) -> list[str]:
    return [k for k in TEST_ORDER if verdicts.get(k, "pass") != "pass"] + [
        k for k, v in verdicts.items() if k not in TEST_ORDER and v != "pass"
    ]


def headline(verdicts: dict[str, str]) -> str:
    """The report's first line, in words: ``Validation FAILED: a, b`` or ``Validation passed:
    all 5 tests``."""
    failed = failed_tests(verdicts)
    if failed:
        return f"Validation FAILED: {', '.join(failed)}"
    return f"Validation passed: all {len(verdicts)} tests"


# -- decimation for plotting ---------------------------------------------------------------------

#: points per plotted time axis at most (more samples: min/max decimation)
MAX_PLOT_POINTS = 20_000


def bucket_width(n: int, series: int, max_points: int = MAX_PLOT_POINTS) -> int:
    """Samples per decimation bucket for ``n`` samples of ``series`` plotted series: 1 (every
    sample) up to ``max_points`` samples, else the smallest power of two that leaves at most
    ``max_points`` points (the first sample of a bucket, and two per series). Powers of two
    nest, so a streaming decimation (:class:`MinMaxDecimator`) reaches the same buckets."""
    if n <= max_points:
        return 1
    buckets = max(1, max_points // (2 * max(1, series) + 1))
    w = 1
    while -(-n // w) > buckets:
        w *= 2
    return w


def minmax_keep(index: NDArray[np.int_], values: FloatArray, width: int) -> NDArray[np.int_]:
    """Positions (into ``index``, sorted) of the rows to keep: in each bucket
    ``index // width`` the row where each column of ``values`` (rows × series) is smallest and
    the one where it is largest (NaN ignored; a bucket of NaN keeps its first row)."""
    if width <= 1 or index.size == 0:
        return np.arange(index.size)
    bucket = index // width
    starts = np.flatnonzero(np.r_[True, bucket[1:] != bucket[:-1]])
    keep = [starts]
    for col in np.atleast_2d(values.T):
        for v in (col, -col):
            filled = np.where(np.isnan(v), np.inf, v)
            order = np.lexsort((filled, bucket))  # by bucket, then by value: first is the min
            first = np.flatnonzero(np.r_[True, bucket[order][1:] != bucket[order][:-1]])
            keep.append(order[first])
    return np.unique(np.concatenate(keep))


def plot_indices(series: Sequence[Any], max_points: int = MAX_PLOT_POINTS) -> NDArray[np.int_]:
    """Indices of the samples to plot of equally long ``series`` (min/max decimation,
    :func:`bucket_width`; all of them for short records): the rows :func:`minmax_keep` keeps
    of the whole record, computed one series at a time on its buckets as rows of a matrix
    (no sort, one padded copy of a series at a time)."""
    n = len(series[0])
    width = bucket_width(n, len(series), max_points)
    if width == 1:
        return np.arange(n)
    buckets = -(-n // width)
    base = np.arange(buckets) * width
    keep = [base]
    for s in series:
        col = np.asarray(s, dtype=float)
        for sign in (1.0, -1.0):
            filled = np.full(buckets * width, np.inf)
            filled[:n] = sign * col
            filled[:n][np.isnan(col)] = np.inf
            keep.append(base + np.argmin(filled.reshape(buckets, width), axis=1))
    idx = np.unique(np.concatenate(keep))
    return idx[idx < n]


class MinMaxDecimator:
    """:func:`plot_indices` over rows that arrive in blocks, in bounded memory: rows are kept
    with their index; whenever more than twice ``max_points`` are held they are decimated at
    the current bucket width, then at doubled widths while still too many (a width doubles only
    when it holds more than ``max_points``, so it never passes :func:`bucket_width` of the
    record; the buckets nest, so :meth:`result` equals :func:`plot_indices` of all the rows)."""

    def __init__(self, series: int, max_points: int = MAX_PLOT_POINTS, carry: int = 0) -> None:
        self.series, self.max_points, self.carry = series, max_points, carry
        self.n = 0
        self.width = 1
        self._index = np.zeros(0, dtype=np.int_)
        self._rows = np.zeros((0, series + carry))

    def add(self, rows: FloatArray) -> None:
        """Rows of ``series`` values (which decide what is kept) and ``carry`` more (kept
        with them, e.g. the time)."""
        rows = np.asarray(rows, dtype=float).reshape(-1, self.series + self.carry)
        self._index = np.concatenate([self._index, np.arange(self.n, self.n + len(rows))])
        self._rows = np.concatenate([self._rows, rows])
        self.n += len(rows)
        if len(self._index) > 2 * self.max_points and self.width > 1:
            self._reduce(self.width)  # the new rows first, at the width reached
        while len(self._index) > 2 * self.max_points:  # then wider buckets: still ≤ the final
            self.width *= 2
            self._reduce(self.width)

    def _reduce(self, width: int) -> None:
        keep = minmax_keep(self._index, self._rows[:, : self.series], width)
        self._index, self._rows = self._index[keep], self._rows[keep]

    def result(self) -> tuple[NDArray[np.int_], FloatArray]:
        """The kept ``(indices, rows)``."""
        width = bucket_width(self.n, self.series, self.max_points)
        if width > 1:
            self._reduce(width)
        return self._index, self._rows


class ThetaRecorder(Events):
    """θ̂ after each sample of the blocks an identifier reports (``record_theta``), min/max
    decimated as they come (:class:`MinMaxDecimator`): bounded memory for any record."""

    def __init__(self) -> None:
        self.decimator: MinMaxDecimator | None = None

    def block(
        self,
        stamps: NDArray[np.int64],
        yhat: FloatArray,
        eps0: FloatArray,
        theta: FloatArray | None,
    ) -> None:
        if theta is None or len(theta) == 0:
            return
        if self.decimator is None:
            self.decimator = MinMaxDecimator(theta.shape[1])
        self.decimator.add(theta)

    def result(self) -> tuple[Trajectory, NDArray[np.int_]]:
        """``(Trajectory of the kept rows, counting every sample in consumed; their sample
        indices)``."""
        if self.decimator is None:
            return Trajectory(np.zeros((0, 0)), np.zeros(0), np.zeros(0), 0), np.zeros(0, int)
        index, rows = self.decimator.result()
        return Trajectory(rows, np.zeros(0), np.zeros(0), self.decimator.n), index


# -- truth --------------------------------------------------------------------------------------


def true_theta(truth: PlantModel | None, config: EstimatorConfig) -> dict[str, float]:
    """True ``a1…a_na, b1…b_nb`` when the model structure equals the true one (same na, nb, d):
    ``a_i = A[i]``, ``b_i = B[d + i]`` (B carries its d + 1 leading zeros); else ``{}``."""
    if truth is None:
        return {}
    A = np.asarray(truth.A, dtype=float)
    B = np.asarray(truth.B, dtype=float)
    na_true = A.size - 1
    nb_true = B.size - truth.d - 1
    if (config.na, config.nb, config.d) != (na_true, nb_true, truth.d):
        return {}
    out = {f"a{i + 1}": float(a) for i, a in enumerate(A[1:])}
    out.update({f"b{i + 1}": float(b) for i, b in enumerate(B[truth.d + 1 :])})
    return out


# -- 1. parameter trajectories ------------------------------------------------------------------


@dataclass(frozen=True)
class ParameterTrajectories:
    algorithm: str
    t: FloatArray  # (M,) sample times [s] of the plotted samples (M = N up to MAX_PLOT_POINTS)
    names: tuple[str, ...]
    theta: FloatArray  # (M, n): θ̂ after each plotted sample (min/max decimated beyond)
    final: FloatArray  # θ̂(N)
    std: FloatArray  # √(σ̂² diag F) at the end
    truth: dict[str, float]  # true values of the parameters that have one
    samples: int  # N, the samples the trajectory covers


def theta_points(run: AlgorithmRun) -> tuple[NDArray[np.int_], FloatArray, int]:
    """The samples of θ̂(t) to plot: ``(indices, θ̂ rows, samples of the record)``, min/max
    decimated to :data:`MAX_PLOT_POINTS` (already done when ``run.theta_index`` is set)."""
    theta = np.asarray(run.trajectory.theta, dtype=float)
    if run.theta_index is not None:
        return run.theta_index, theta, run.trajectory.consumed
    index = minmax_keep(np.arange(len(theta)), theta, bucket_width(len(theta), theta.shape[1]))
    return index, theta[index], len(theta)


def parameter_trajectories(
    t: FloatArray, run: AlgorithmRun, truth: PlantModel | None
) -> ParameterTrajectories:
    """θ̂(t) to plot (:func:`theta_points`); ``t``: the times of those samples."""
    _, theta, samples = theta_points(run)
    return ParameterTrajectories(
        algorithm=run.algorithm,
        t=np.asarray(t, dtype=float),
        names=tuple(run.names),
        theta=theta,
        final=np.asarray(run.result["theta"], dtype=float),
        std=np.asarray(run.std, dtype=float),
        truth=true_theta(truth, run.config),
        samples=samples,
    )


# -- 2. loop signals ----------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopSignals:
    injection: str
    t: FloatArray  # (M,) times of the plotted samples (every sample up to MAX_PLOT_POINTS)
    excitation: FloatArray  # x(t): added to the setpoint, or to the controller output
    setpoint: FloatArray  # the setpoint level (constant here)
    reference: FloatArray  # r(t) = setpoint (+ x for setpoint injection)
    u: FloatArray
    y: FloatArray
    yhat: FloatArray  # closed-loop simulation of the primary model (NaN before its window)
    setpoint_known: bool
    samples: int  # N, the samples of the record


@dataclass(frozen=True)
class WindowSignals:
    """The excitation x, plant input u and output y over the validation window (the last
    samples of the record), every sample."""

    x: FloatArray
    u: FloatArray
    y: FloatArray


class RecordPass:
    """What the figures need of the record, from one pass over its blocks in bounded memory:
    the loop signals min/max decimated (:class:`MinMaxDecimator`; ITCLI's signal plots,
    000_fd42851cc57276d6.txt, "ITCLI": x, setpoint, r, u, y and ŷ), the times of the plotted
    θ̂ samples (``theta_index``), and the sample times' median step (over the first
    :data:`SAMPLE_TIME_ROWS` finite times).

    ``samples`` is the record's length and ``yhat`` the validation's closed-loop simulation of
    the primary model over its window, the last ``len(yhat)`` samples (``--history``); ŷ is NaN
    before it. ``setpoint`` ``None`` (a CSV without scenario) is taken as 0 and said so. The
    excitation x, u and y of the last ``window`` samples (default ``len(yhat)``: the validation
    window) are kept whole for the spectra (:meth:`window_signals`)."""

    def __init__(
        self,
        samples: int,
        yhat: FloatArray,
        injection: str,
        setpoint: float | None,
        theta_index: NDArray[np.int_],
        window: int | None = None,
    ) -> None:
        self.samples, self.injection, self.setpoint = samples, injection, setpoint
        self.sim = np.asarray(yhat, dtype=float)[-samples:] if samples else np.zeros(0)
        keep = self.sim.size if window is None else max(0, min(int(window), samples))
        self._win = np.full((keep, 3), np.nan)  # x, u, y of the last `keep` samples
        self.theta_index = np.asarray(theta_index, dtype=np.int_)
        self.decimator = MinMaxDecimator(5, carry=1)  # x, r, u, y, ŷ; t carried
        self.theta_t = np.full(self.theta_index.size, np.nan)
        self._times: list[FloatArray] = []
        self._timed = 0
        self.n = 0

    def add(self, block: LoopData) -> None:
        sp = 0.0 if self.setpoint is None else float(self.setpoint)
        t = np.asarray(block.t, dtype=float)
        r = np.asarray(block.r, dtype=float)
        ru = block.ru if self.injection == "actuator" else None
        x = r - sp if ru is None else np.asarray(ru, dtype=float)
        lo, hi = self.n, self.n + len(t)
        first = self.samples - self.sim.size  # the window's first sample
        yhat = np.full(len(t), np.nan)
        a, b = max(lo, first), min(hi, self.samples)
        if b > a:
            yhat[a - lo : b - lo] = self.sim[a - first : b - first]
        self.decimator.add(np.column_stack([x, r, block.u, block.y, yhat, t]))
        first_w = self.samples - len(self._win)
        a, b = max(lo, first_w), min(hi, self.samples)
        if b > a:
            bu, by = np.asarray(block.u, dtype=float), np.asarray(block.y, dtype=float)
            rows = slice(a - lo, b - lo)
            self._win[a - first_w : b - first_w] = np.column_stack([x[rows], bu[rows], by[rows]])
        i, j = np.searchsorted(self.theta_index, [lo, hi])
        self.theta_t[i:j] = t[self.theta_index[i:j] - lo]
        if self._timed < SAMPLE_TIME_ROWS:
            finite = t[np.isfinite(t)][: SAMPLE_TIME_ROWS - self._timed]
            self._times.append(finite)
            self._timed += finite.size
        self.n = hi

    def sample_time(self) -> float:
        """The median step of the finite times (1.0 when there is none, or not positive)."""
        t = np.concatenate(self._times) if self._times else np.zeros(0)
        dt = np.diff(t)
        return float(np.median(dt)) if dt.size and np.median(dt) > 0 else 1.0

    def window_signals(self) -> WindowSignals:
        """x, u and y of the last samples (the validation window), every sample."""
        x, u, y = self._win.T
        return WindowSignals(x=x.copy(), u=u.copy(), y=y.copy())

    def signals(self) -> LoopSignals:
        index, rows = self.decimator.result()
        x, r, u, y, yhat, t = rows.T
        return LoopSignals(
            injection=self.injection,
            t=t.copy(),
            excitation=x.copy(),
            setpoint=np.full(index.size, 0.0 if self.setpoint is None else float(self.setpoint)),
            reference=r.copy(),
            u=u.copy(),
            y=y.copy(),
            yhat=yhat.copy(),
            setpoint_known=self.setpoint is not None,
            samples=self.n,
        )


#: sample times that give the median step (bounded; the whole of any record up to that length)
SAMPLE_TIME_ROWS = 1 << 20


# -- 3. uncorrelation test ----------------------------------------------------------------------


@dataclass(frozen=True)
class Uncorrelation:
    algorithm: str
    lags: NDArray[np.int_]  # 0 … max(na, nb + d)
    rn: FloatArray
    threshold: float  # 2.17/√N
    practical: float  # 0.15
    samples: int
    rn_max: float
    verdict: str


def uncorrelation(run: AlgorithmRun) -> Uncorrelation:
    v = run.validation
    return Uncorrelation(
        algorithm=run.algorithm,
        lags=np.arange(v.rn.size),
        rn=np.asarray(v.rn, dtype=float),
        threshold=float(v.rn_threshold),
        practical=RN_PRACTICAL,
        samples=int(v.samples),
        rn_max=float(v.rn_max),
        verdict=v.verdicts["uncorrelation"],
    )


# -- 4. pole map --------------------------------------------------------------------------------


@dataclass(frozen=True)
class PoleMap:
    primary: str
    computed: dict[str, ComplexArray]  # algorithm -> roots of Â S + B̂ R
    identified: ComplexArray  # poles of the closed loop identified from [r, y]
    truth: ComplexArray | None  # roots of A S + B R of the true plant
    pole_distance: float
    threshold: float
    verdict: str


def pole_map(runs: list[AlgorithmRun], controller: RST, truth: PlantModel | None) -> PoleMap:
    v = runs[0].validation
    return PoleMap(
        primary=runs[0].algorithm,
        computed={r.algorithm: np.asarray(r.validation.poles_computed) for r in runs},
        identified=np.asarray(v.poles_identified),
        truth=None if truth is None else roots(char_poly(truth.A, truth.B, controller)),
        pole_distance=float(v.pole_distance),
        threshold=v.thresholds.pole_distance,
        verdict=v.verdicts["pole_closeness"],
    )


# -- 5. sensitivity functions -------------------------------------------------------------------


def db(values: NDArray[np.complex128]) -> FloatArray:
    """``20 log10 |values|`` (−inf where a value is exactly 0)."""
    with np.errstate(divide="ignore"):
        return np.asarray(20.0 * np.log10(np.abs(values)), dtype=float)


def frequency_grid(n: int = 512) -> FloatArray:
    """Normalised frequencies ``f = ω/2π`` in cycles/sample, ``0.5 k/n``, k = 1 … n (ω = 0 is
    left out: an integrating controller makes ``Syp(1) = 0``)."""
    return 0.5 * np.arange(1, n + 1) / n


@dataclass(frozen=True)
class SensitivityCurves:
    primary: str
    freq: FloatArray  # f = ω/2π [cycles/sample]
    model: dict[str, FloatArray]  # name -> dB, with the primary model's A, B and the controller
    reference: dict[str, FloatArray] | None  # the same with the true plant (or a second model)
    reference_label: str | None
    identified_cl: FloatArray | None  # |Hyr| of the closed loop identified from [r, y], dB
    nu_gap: float
    nu_gap_verdict: str


def sensitivity_curves(
    runs: list[AlgorithmRun], controller: RST, truth: PlantModel | None, n_freq: int = 512
) -> SensitivityCurves:
    """Syp = AS/P, Syr = BR/P, Sup = −AR/P, Syv = BS/P, Hyr = BT/P (core.poly.sensitivities) of
    the primary model, against the true plant when known, else against the second algorithm."""
    f = frequency_grid(n_freq)
    w = 2.0 * math.pi * f

    def curves(A: Any, B: Any) -> dict[str, FloatArray]:
        tfs = sensitivities(A, B, controller)
        return {k: db(tfs[k].freqresp(w)) for k in SENSITIVITY_NAMES}

    m = runs[0].model
    ref: dict[str, FloatArray] | None = None
    label: str | None = None
    if truth is not None:
        ref, label = curves(truth.A, truth.B), "true plant"
    elif len(runs) > 1:
        m2 = runs[1].model
        ref, label = curves(m2.A, m2.B), f"{runs[1].algorithm} model"
    v = runs[0].validation
    ident = None if v.identified_cl is None else db(v.identified_cl.freqresp(w))
    return SensitivityCurves(
        primary=runs[0].algorithm,
        freq=f,
        model=curves(m.A, m.B),
        reference=ref,
        reference_label=label,
        identified_cl=ident,
        nu_gap=float(v.nu_gap),
        nu_gap_verdict=v.verdicts["nu_gap"],
    )


# -- 6. step responses --------------------------------------------------------------------------


def settling_samples(A: Any, *, low: int = 30, high: int = 400) -> int:
    """Samples for a step plot: 1 % settling of the slowest pole of ``A``, 1.5×, clipped."""
    rho = float(np.max(np.abs(roots(A)), initial=0.0))
    if not rho < 1.0:
        return 100
    if rho <= 1e-3:
        return low
    return int(min(high, max(low, math.ceil(1.5 * math.log(0.01) / math.log(rho)))))


@dataclass(frozen=True)
class StepResponses:
    primary: str
    t: FloatArray  # k · T
    models: dict[str, FloatArray]  # algorithm -> step response of B̂/Â
    truth: FloatArray | None


def step_responses(
    runs: list[AlgorithmRun], truth: PlantModel | None, sample_time: float,
    samples: int | None = None,
) -> StepResponses:  # fmt: skip
    """Unit step ``u(k) = 1, k ≥ 0`` through ``B/A`` (core.plants.step_response), ``samples``
    long (None: :func:`settling_samples` of the truth and of the primary model)."""
    n = samples if samples is not None else max(settling_samples((truth or runs[0].model).A),
                                                settling_samples(runs[0].model.A))  # fmt: skip
    models = {}
    for r in runs:
        m = r.model
        models[r.algorithm] = step_response(m.B, m.A, n)
    return StepResponses(
        primary=runs[0].algorithm,
        t=np.arange(n, dtype=float) * float(sample_time),
        models=models,
        truth=None if truth is None else step_response(truth.B, truth.A, n),
    )


# -- 7. comparison table ------------------------------------------------------------------------


@dataclass(frozen=True)
class ComparisonRow:
    algorithm: str | None  # None: the nominal (true) model
    label: str
    theta: dict[str, float]
    loss: float | None  # closed-loop error variance R(0)
    rn_max: float | None
    nu_gap: float | None
    pole_distance: float | None
    fit_percent: float | None
    failed: tuple[str, ...]


@dataclass(frozen=True)
class ComparisonTable:
    names: tuple[str, ...]  # a and b columns (union, in order of appearance)
    rows: tuple[ComparisonRow, ...]
    rn_threshold: float


def comparison_table(runs: list[AlgorithmRun], truth: PlantModel | None) -> ComparisonTable:
    """Seed 001's table: one row per algorithm (θ̂, R(0), RN max, …), the nominal model first
    when the scenario is known. Values are those of each algorithm's result JSON."""
    names: list[str] = []  # plant parameters only, as in the seed (X-CLOE's h: in its result)
    for r in runs:
        names += [n for n in r.names if n not in names and n[:1] in ("a", "b")]
    rows = []
    nominal = true_theta(truth, runs[0].config)
    if nominal:
        rows.append(ComparisonRow(None, "Nominal model", nominal, None, None, None, None, None, ()))
    for r in runs:
        v = r.result["validation"]
        rows.append(
            ComparisonRow(
                algorithm=r.algorithm,
                label=method_label(r.algorithm),
                theta=dict(zip(r.names, r.result["theta"], strict=True)),
                loss=v["loss"],
                rn_max=v["rn_max"],
                nu_gap=v["nu_gap"],
                pole_distance=v["pole_distance"],
                fit_percent=v["fit_percent"],
                failed=tuple(failed_tests(v["verdicts"])),
            )
        )
    return ComparisonTable(
        names=tuple(names), rows=tuple(rows), rn_threshold=runs[0].validation.rn_threshold
    )


def format_comparison(table: ComparisonTable) -> str:
    """Fixed-width text form of :class:`ComparisonTable` (``comparison.txt``)."""

    def num(x: float | None, fmt: str = "{:.4f}") -> str:
        return "" if x is None or not math.isfinite(x) else fmt.format(x)

    head = f"{'Method':<30}" + "".join(f"{n:>10}" for n in table.names)
    head += f"{'R(0)':>10}{'RN(max)':>10}{'nu-gap':>10}{'fit %':>8}  failed tests"
    lines = [head, f"(uncorrelation bound 2.17/sqrt(N) = {table.rn_threshold:.4f})"]
    for row in table.rows:
        line = f"{row.label:<30}" + "".join(f"{num(row.theta.get(n)):>10}" for n in table.names)
        line += f"{num(row.loss, '{:.5f}'):>10}{num(row.rn_max):>10}{num(row.nu_gap):>10}"
        line += f"{num(row.fit_percent, '{:.1f}'):>8}  "
        line += ", ".join(row.failed) if row.algorithm else ""
        if row.algorithm and not row.failed:
            line += "none"
        lines.append(line.rstrip())
    return "\n".join(lines)


# -- 8. power spectra and additive error (ITCLI's frequency panels) ------------------------------


def residual(y: ArrayLike, x: ArrayLike, yhat: ArrayLike) -> tuple[FloatArray, int]:
    """The validation's closed-loop output error ``ε = y − ŷ`` (:func:`~clid_ros.core.validation
    .validate`), 0 where ``y`` or the excitation ``x`` is not finite, as there (and where ŷ or
    the difference is not: a diverging model's simulation); and how many such samples."""
    yy, xx, yh = (np.asarray(v, dtype=float) for v in (y, x, yhat))
    with np.errstate(invalid="ignore", over="ignore"):
        diff = yy - yh
    ok = np.isfinite(yy) & np.isfinite(xx) & np.isfinite(diff)
    eps = np.where(ok, diff, 0.0)
    return np.asarray(eps, dtype=float), int(np.sum(~ok))


@dataclass(frozen=True)
class PowerSpectra:
    """ITCLI's "Power Spectrum" panel (000_fd42851cc57276d6.txt, "ITCLI"): Φu of the plant input
    and Φε of each model's closed-loop output error over the validation window
    (:mod:`clid_ros.core.spectra`: Welch, Hann, 50 % overlap)."""

    sample_time: float
    input: Spectrum
    residuals: dict[str, Spectrum]  # algorithm -> Φε
    window: int  # samples of the validation window
    notes: tuple[str, ...]


def power_spectra(
    runs: list[AlgorithmRun], window: WindowSignals, sample_time: float
) -> PowerSpectra:
    """Φu and each run's Φε on ``window`` (the last samples of the record, those the
    validation used). Bad input (too few samples, a constant input, non-finite samples) gives a
    note, never an error."""
    notes: list[str] = []
    u = np.asarray(window.u, dtype=float)
    bad_u = int(np.sum(~np.isfinite(u)))
    if bad_u:
        notes.append(f"u: {bad_u} non-finite samples held at their previous value")
        u = hold_nonfinite(u)
    spec_u = power_spectrum(u, name="plant input u")
    if spec_u.note:
        notes.append(spec_u.note)
    residuals = {}
    for r in runs:
        yhat = np.asarray(r.validation.yhat, dtype=float)
        n = min(yhat.size, window.y.size)  # the last n samples of both
        tail = slice(window.y.size - n, None)
        eps, bad = residual(window.y[tail], window.x[tail], yhat[yhat.size - n :])
        if bad:
            notes.append(f"{r.algorithm}: {bad} samples without a finite y, excitation or ŷ: ε = 0")
        spec = power_spectrum(eps, name=f"{r.algorithm} residual ε")
        if spec.note:
            notes.append(spec.note)
        residuals[r.algorithm] = spec
    return PowerSpectra(float(sample_time), spec_u, residuals, int(window.y.size), tuple(notes))


@dataclass(frozen=True)
class AdditiveErrors:
    """ITCLI's "Additive Error" panel (000_fd42851cc57276d6.txt, "ITCLI"), per model:
    ``|p − p̂|(ω)`` (truth known), its CLOE weighting ``|Syp| |Â T / P̂| |p − p̂|``
    (001_d05c7d16d2c69aac.txt, "Properties of the Estimated Model (1)/(2)"), the model's ``2σ``
    of ``p̂(e^{jω})`` from the parameter covariance, and ``|Ŝyp|`` of the loop with the model
    (``1/max`` of it: the modulus margin on the grid). ``w`` in rad/sample, 0 < ω ≤ π."""

    primary: str
    w: FloatArray
    sample_time: float
    truth_known: bool
    error: dict[str, FloatArray]  # |p − p̂| (empty without the truth)
    weighted: dict[str, FloatArray]  # |Syp| |Â T/P̂| |p − p̂| (empty without the truth)
    two_sigma: dict[str, FloatArray]  # 2 σp̂(ω)
    syp: dict[str, FloatArray]  # |Ŝyp| with each model
    syp_true: FloatArray | None  # |Syp| with the true plant
    modulus_margin: dict[str, float]  # 1 / max |Ŝyp| on the grid
    notes: tuple[str, ...]


def additive_errors(
    runs: list[AlgorithmRun],
    controller: RST,
    truth: PlantModel | None,
    sample_time: float,
    n_freq: int = 512,
) -> AdditiveErrors:
    """The :class:`AdditiveErrors` of every run on ``ω = π k / n_freq``, k = 1 … n_freq (the
    grid of :func:`frequency_grid`)."""
    w = 2.0 * math.pi * frequency_grid(n_freq)
    error, weighted, sigma, syp, mm = {}, {}, {}, {}, {}
    notes: list[str] = []
    if truth is None:
        notes.append(
            "true plant unknown: |p − p̂| cannot be computed; shown instead: 2σ of p̂(e^jω) "
            "from the parameter covariance (variance only: a bias does not show)"
        )
    for r in runs:
        m, c = r.model, r.config
        with np.errstate(all="ignore"):
            s = output_sensitivity(m.A, m.B, controller, w)
            cov = r.estimator.theta_covariance()
            sigma[r.algorithm] = 2.0 * response_std(m.A, m.B, c.na, c.nb, c.d, cov, w)
            if truth is not None:
                error[r.algorithm] = additive_error(truth.A, truth.B, m.A, m.B, w)
                weighted[r.algorithm] = error[r.algorithm] * cloe_error_weight(
                    truth.A, truth.B, m.A, m.B, controller, w
                )
        syp[r.algorithm] = s
        peak = float(np.max(s)) if np.all(np.isfinite(s)) else math.inf
        mm[r.algorithm] = 1.0 / peak if peak > 0 else math.inf
        if not np.all(np.isfinite(sigma[r.algorithm])):
            notes.append(f"{r.algorithm}: parameter covariance not finite: no 2σ band")
    syp_true = None if truth is None else output_sensitivity(truth.A, truth.B, controller, w)
    return AdditiveErrors(
        primary=runs[0].algorithm, w=w, sample_time=float(sample_time),
        truth_known=truth is not None, error=error, weighted=weighted, two_sigma=sigma, syp=syp,
        syp_true=syp_true, modulus_margin=mm, notes=tuple(notes),
    )  # fmt: skip


# -- 9. cl-subspace impulse and step coefficients ----------------------------------------------


@dataclass(frozen=True)
class ClSubspaceCoefficients:
    """The closed-loop subspace estimate (004_58c3dc5b85f23eba.txt, §3: ``g_k`` from ``H_i``,
    ``s_k = Σ_{n≤k} g_n``, eq. 39) for ``k = 1 … i`` (``(i, m, l)`` arrays, ``*_std`` the standard
    errors of :func:`~clid_ros.core.clsubspace.identify_cl_subspace`), the true plant's ``g_k``,
    ``s_k`` when the scenario is known (``(i, m, l)`` or None), and the step response
    ``s_k`` / impulse response ``g_k = s_k − s_{k−1}`` of each CLOE-family model ``B̂/Â`` on the
    same data (SISO). ``summary``: report.json's ``cl_subspace``."""

    k: NDArray[np.int_]
    sample_time: float
    impulse: FloatArray
    impulse_std: FloatArray
    step: FloatArray
    step_std: FloatArray
    truth_impulse: FloatArray | None
    truth_step: FloatArray | None
    model_impulse: dict[str, FloatArray]
    model_step: dict[str, FloatArray]
    summary: dict[str, Any]
    notes: tuple[str, ...]


def _max_abs(a: FloatArray) -> float | None:
    v = float(np.max(np.abs(a), initial=0.0))
    return v if math.isfinite(v) else None


def cl_subspace_coefficients(
    res: Any,
    summary: dict[str, Any],
    runs: list[AlgorithmRun],
    truth: PlantModel | None,
    sample_time: float,
) -> ClSubspaceCoefficients:
    """``res`` (a :class:`~clid_ros.core.clsubspace.ClSubspaceResult`) and its JSON
    ``summary`` (:func:`~clid_ros.core.clsubspace.cl_subspace_summary`, the one of ``clid
    identify --algorithm cl-subspace --json``) set against the truth and the ``runs``' models:
    their step responses are :func:`step_responses` ``rows + 1`` samples long (``s_0 … s_i``;
    ``g_0 = s_0``). report.json's ``cl_subspace`` is ``summary`` plus ``truth`` (``impulse``,
    ``step``: ``g_k``, ``s_k`` of the true plant, ``impulse_max_error`` = max_k |ĝ_k − g_k|,
    ``step_max_error`` the same for ``s``, ``impulse_within_2sigma``: the fraction of the
    ``k`` where |ĝ_k − g_k| ≤ 2σ; null without the truth), ``models`` (per algorithm its
    ``step`` ``s_1 … s_i`` and ``step_max_difference`` = max_k |ŝ_k − s_k(model)|) and
    ``notes``."""
    i = int(res.rows)
    siso = res.outputs == 1 and res.inputs == 1
    steps = step_responses(runs, truth, sample_time, samples=i + 1)
    model_step = {alg: s[1:] for alg, s in steps.models.items()} if siso else {}
    model_impulse = {alg: np.diff(s) for alg, s in steps.models.items()} if siso else {}
    t_imp = t_step = None
    truth_json: dict[str, Any] | None = None
    if truth is not None and siso and steps.truth is not None:
        t_step = steps.truth[1:].reshape(i, 1, 1)
        t_imp = np.diff(steps.truth).reshape(i, 1, 1)
        err = res.impulse - t_imp
        with np.errstate(invalid="ignore"):
            inside = np.abs(err) <= 2.0 * res.impulse_std
        truth_json = {
            "impulse": res.layout(t_imp),
            "step": res.layout(t_step),
            "impulse_max_error": _max_abs(err),
            "step_max_error": _max_abs(res.step - t_step),
            "impulse_within_2sigma": float(np.mean(inside)),
        }
    notes: list[str] = ["the controller is not used: cl-subspace needs none (seed 004 §3)"]
    if truth is not None and not siso:
        notes.append("the scenario's true plant is SISO, the data are not: no true coefficients")
    notes += list(res.warnings)
    models_json = {
        alg: {"step": [float(v) for v in s],
              "step_max_difference": _max_abs(res.step[:, 0, 0] - s)}
        for alg, s in model_step.items()
    }  # fmt: skip
    full = {**summary, "truth": truth_json, "models": models_json, "notes": notes}
    return ClSubspaceCoefficients(
        k=np.arange(1, i + 1), sample_time=float(sample_time), impulse=res.impulse,
        impulse_std=res.impulse_std, step=res.step, step_std=res.step_std,
        truth_impulse=t_imp, truth_step=t_step, model_impulse=model_impulse,
        model_step=model_step, summary=full, notes=tuple(notes),
    )  # fmt: skip
