"""The iteration page of a report: what the ``designer`` node designed, what each deployed
controller achieved, and the performance differential that drove the choice.

Seed 002 (Whorton & Calise, 002_9320b30c42cb609b.txt, "4. Iterative control redesign"): identify
in closed loop, design a set of controllers of increasing authority on the new model, keep the
highest whose *performance differential* ``‖J(P, C) − J(P̂, C)‖`` stays small, identify again.
Its figures 2, 4, 7 and 8 ("Performance Differential Using Initial / Estimated Plant") compare the
design (nominal) performance with the achieved one over the authority of a set of controllers;
here :class:`DifferentialCurves` holds both views of a designer record: the predicted
differential of each candidate set against authority with the measured one of each deployed
controller, and the output cost against the control cost (predicted and measured), as the seed
plots ``Vy`` against ``Vu``.

The record is the designer's latched JSON on ``/clid/designer/iteration`` (the last message of a
recording holds the final one; ``Iteration.as_dict`` of :mod:`clid_ros.core.iteration`):
``{"state", "reason", "method", "authority": {"from", "to", "meaning"}, "threshold", "rho",
"max_iterations", "iterations": [entry, …]}``, each entry with its ``controller`` ``{R, S, T, …}``,
``design_model`` ``{A, B}``, ``designed`` ``{poles, modulus_margin, delay_margin, predicted, …}``,
``model`` (identified under this controller, or null), ``measured``, ``performance_differential``,
``relative_differential``, ``deployed``, ``reason`` and ``candidates``.

Per iteration (closed loop ``P = A S + B R``, r → y transfer ``B T / P``; 001_d05c7d16d2c69aac.txt,
"Notations"):

* designed poles: the record's (the roots of ``P`` on the design model, dominant first);
* achieved poles: the roots of ``A S + B R`` of the *true* plant when the scenario is known, else
  of the model identified under that controller (the page says which); the *pole distance* is the
  largest, over the two dominant designed poles, of the distance to the nearest achieved pole;
* closed-loop step responses ``B T / P`` designed (design model) and achieved (true plant or
  identified model), :func:`clid_ros.core.poly.step_response`.
* ITCLI's additive error (000_fd42851cc57276d6.txt, "ITCLI"): ``|p − p̂|`` of the model identified
  under the controller against the true plant (scenario known), with ``|Ŝyp|`` of that model and
  ``|Syp|`` of the true plant under that controller (:mod:`clid_ros.core.spectra`).

Data (this module's dataclasses, pure numpy) are apart from the figures (:func:`poles_figure`,
:func:`differential_figure`, :func:`steps_figure`, matplotlib objects as in
:mod:`.figures`, every series with a ``gid``) and from the page (:func:`write_page`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import wire
from ..core.errors import ClidError, DataError
from ..core.iteration import dominant_distance
from ..core.poly import RST, char_poly, pmul, roots, step_response

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FloatArray = NDArray[np.float64]
ComplexArray = NDArray[np.complex128]

#: the designer's topic as recorded (``wire.TOPIC_DESIGNER`` of the designer branch, absolute)
DESIGNER_TOPIC = wire.absolute(wire.TOPIC_DESIGNER)
#: dominant designed poles the pole distance is taken over (the dominant pair)
DOMINANT_POLES = 2
#: iterations drawn as panels at most (the first ones and the last one; the table has them all)
MAX_PANELS = 12
#: what "achieved" means on the page, by where the plant came from
ACHIEVED_ON = {
    "truth": "the true plant (the scenario's)",
    "model": "the model identified under that controller",
    "none": "nothing (no identification under that controller yet)",
}

FILE_DESCRIPTIONS = {
    "iteration.html": "the iteration page: the designer's record, one row per iteration "
    "(authority, margins, pole distance, J measured / predicted, differential, reason)",
    "iteration_poles.png": "designed vs achieved closed-loop poles per iteration (x designed on "
    "the design model, + achieved, o on the model identified under it)",
    "iteration_differential.png": "performance differential vs authority (each candidate set "
    "predicted, ▼ refused designs, deployed controllers measured) and output vs input cost "
    "(seed 002)",
    "iteration_steps.png": "closed-loop step responses r → y per iteration: designed (design "
    "model) vs achieved",
    "iteration_additive_error.png": "per iteration: additive error |p − p̂| of the model "
    "identified under it (scenario known) with |Ŝyp| and the true |Syp| under it",
}
FIGURE_TITLES = {
    "iteration_poles.png": "Designed vs achieved closed-loop poles",
    "iteration_differential.png": "Performance differential vs authority",
    "iteration_steps.png": "Closed-loop step responses, designed vs achieved",
    "iteration_additive_error.png": "Additive error and sensitivity function per iteration",
}


# -- reading the record from a recording -------------------------------------------------------


@dataclass(frozen=True)
class RecordRead:
    """The designer's final record of a recording: the last readable message on
    :data:`DESIGNER_TOPIC`; ``messages`` counts the topic's messages, ``unreadable`` those that
    were not a JSON object (skipped, and said on the page)."""

    record: dict[str, Any]
    messages: int
    unreadable: int


def has_designer_record(meta: Mapping[str, Any]) -> bool:
    """True if a recording's metadata (``LoopRecording.meta``) lists designer messages."""
    entry = (meta.get("topics") or {}).get(DESIGNER_TOPIC) or {}
    return int(entry.get("messages") or 0) > 0


def read_designer_record(path: str | Path) -> RecordRead | None:
    """The last designer record of the recording at ``path`` (one pass over the file, only the
    designer topic decoded), or None if it has none. A message that is not a JSON object is
    skipped and counted; if none is readable, :class:`DataError` (one line)."""
    from ..bag.reader import iter_raw
    from ..wire import WireError, decode_string

    last: dict[str, Any] | None = None
    messages = unreadable = 0
    for _, _, _, _, data in iter_raw(path, topics={DESIGNER_TOPIC}):
        messages += 1
        try:
            obj = json.loads(decode_string(data))
        except (ValueError, WireError):
            obj = None
        if isinstance(obj, dict):
            last = obj
        else:
            unreadable += 1
    if messages == 0:
        return None
    if last is None:
        raise DataError(f"{path}: none of the {messages} messages on {DESIGNER_TOPIC} is a "
                        "designer record (JSON object)")  # fmt: skip
    return RecordRead(record=last, messages=messages, unreadable=unreadable)


# -- data ----------------------------------------------------------------------------------------


def _bad(where: str, what: str) -> DataError:
    return DataError(f"designer record: {where}: {what}")


def _poly(entry: Mapping[str, Any], key: str, where: str) -> list[float]:
    v = entry.get(key)
    if not isinstance(v, list) or not v or not all(isinstance(x, int | float) for x in v):
        raise _bad(where, f"{key} must be a non-empty list of numbers, got {v!r}")
    return [float(x) for x in v]


def _float(v: Any) -> float | None:
    """A JSON number as float (None: null or not a number)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    return float(v)


def entry_rst(entry: Mapping[str, Any]) -> RST:
    """An iteration's controller as :class:`RST` (its ``controller`` R, S, T)."""
    where = f"iteration {entry.get('index')}"
    c = entry.get("controller")
    if not isinstance(c, Mapping):
        raise _bad(where, "has no controller")
    try:
        return RST.of(_poly(c, "R", where), _poly(c, "S", where), _poly(c, "T", where))
    except ClidError as exc:
        raise _bad(where, str(exc)) from exc


def entry_plant(entry: Mapping[str, Any], key: str) -> tuple[FloatArray, FloatArray] | None:
    """``(A, B)`` of an entry's ``design_model`` or ``model`` (None when absent)."""
    m = entry.get(key)
    if not isinstance(m, Mapping) or m.get("A") is None or m.get("B") is None:
        return None
    where = f"iteration {entry.get('index')}: {key}"
    return np.asarray(_poly(m, "A", where)), np.asarray(_poly(m, "B", where))


def closed_loop_poles(A: ArrayLike, B: ArrayLike, rst: RST) -> ComplexArray:
    """Roots of ``P = A S + B R``, dominant (largest modulus) first."""
    z = roots(char_poly(A, B, rst)).astype(complex)
    return z[np.argsort(-np.abs(z), kind="stable")]


def pole_distance(designed: ArrayLike, achieved: ArrayLike, n: int = DOMINANT_POLES) -> float:
    """``max_k min_j |d_k − a_j|`` over the ``n`` designed poles ``d_k`` of largest modulus
    (the dominant pair), ``a_j`` the achieved poles; NaN when either set is empty: the
    designer's :func:`clid_ros.core.iteration.dominant_distance`."""
    return dominant_distance(designed, achieved, n)


def closed_loop_step(A: ArrayLike, B: ArrayLike, rst: RST, n: int) -> FloatArray:
    """First ``n`` samples of the r → y step response ``B T / (A S + B R)``."""
    return step_response(pmul(B, rst.T), char_poly(A, B, rst), n)


def _designed_poles(entry: Mapping[str, Any], rst: RST) -> ComplexArray:
    poles = (entry.get("designed") or {}).get("poles")
    if isinstance(poles, list) and poles:
        try:
            z = np.array([complex(float(p[0]), float(p[1])) for p in poles])
        except (TypeError, ValueError, IndexError) as exc:
            raise _bad(f"iteration {entry.get('index')}", f"designed poles: {exc}") from exc
        return z[np.argsort(-np.abs(z), kind="stable")]
    plant = entry_plant(entry, "design_model")
    if plant is None:
        raise _bad(f"iteration {entry.get('index')}", "no designed poles and no design_model")
    return closed_loop_poles(*plant, rst)


@dataclass(frozen=True)
class IterationPoles:
    """One iteration's closed-loop poles: designed (on the design model), achieved (on the true
    plant, or the identified model: ``achieved_on``), on the identified model (None if not
    identified yet), and the pole distance designed → achieved."""

    index: int
    authority: float | None
    deployed: bool
    designed: ComplexArray
    achieved: ComplexArray | None
    identified: ComplexArray | None
    achieved_on: str  # key of ACHIEVED_ON
    distance: float  # NaN when nothing was achieved
    stable: bool | None  # every achieved pole strictly inside the unit circle


@dataclass(frozen=True)
class IterationStep:
    """One iteration's closed-loop step responses r → y (``t = k·Ts``)."""

    index: int
    authority: float | None
    t: FloatArray
    designed: FloatArray  # on the design model
    achieved: FloatArray | None  # on the true plant or the identified model
    achieved_on: str


@dataclass(frozen=True)
class IterationAdditive:
    """One iteration's ITCLI "Additive Error" panel (000_fd42851cc57276d6.txt, "ITCLI"): the
    model identified under its controller against the true plant, ``|p − p̂|(ω)``
    (:func:`clid_ros.core.spectra.additive_error`), with ``|Ŝyp|`` of that model under that
    controller and ``|Syp|`` of the true plant under it; None where the record or the scenario
    does not give it. ``w`` in rad/sample, 0 < ω ≤ π."""

    index: int
    authority: float | None
    w: FloatArray
    error: FloatArray | None  # truth and model known
    syp_model: FloatArray | None  # model known
    syp_true: FloatArray | None  # truth known


@dataclass(frozen=True)
class CandidateSet:
    """The candidates an iteration's entry lists: authority, predicted relative differential
    (NaN for a refused design), accepted."""

    index: int
    authority: FloatArray
    differential: FloatArray
    accepted: NDArray[np.bool_]
    refused: tuple[str, ...]  # why, for each refused design


@dataclass(frozen=True)
class DifferentialCurves:
    """Seed 002's figure, both ways: the predicted differential of each candidate set against
    authority with the measured relative differential of each deployed controller at its
    authority, and the output variance against the input variance (predicted vs measured)."""

    method: str
    meaning: str  # what the authority number is (its unit and direction)
    more_is_larger: bool  # more authority = a larger number (rst bandwidth); else smaller
    threshold: float | None
    candidates: tuple[CandidateSet, ...]
    measured_index: NDArray[np.int_]
    measured_authority: FloatArray
    measured_differential: FloatArray  # relative: |J_pred − J_meas| / J_meas
    #: per iteration with both: (index, predicted (var u, var y), measured (var u, var y))
    perf_index: NDArray[np.int_]
    predicted_uy: FloatArray  # shape (n, 2)
    measured_uy: FloatArray  # shape (n, 2)


@dataclass(frozen=True)
class IterationRow:
    """One line of the iteration table."""

    index: int
    authority: float | None
    deployed: bool
    passed: bool | None  # the identification under it passed validation (identify's verdict)
    gate_passed: bool | None  # it passed the designer's validation gate (None: not in the record)
    modulus_margin: float | None  # designed, on the design model
    delay_margin: float | None  # designed, s
    achieved_modulus_margin: float | None  # on the plant of ``achieved_on`` (0: unstable)
    pole_distance: float | None
    j_predicted: float | None
    j_measured: float | None
    differential: float | None
    relative_differential: float | None
    reason: str


@dataclass(frozen=True)
class IterationReport:
    """Everything the iteration page shows."""

    state: str
    reason: str
    method: str
    meaning: str
    authority_from: float | None
    authority_to: float | None
    threshold: float | None
    rho: float | None
    achieved_on: str  # "truth" or "model": the plant the achieved loop is taken on
    poles: tuple[IterationPoles, ...]
    steps: tuple[IterationStep, ...]
    differential: DifferentialCurves
    rows: tuple[IterationRow, ...]
    unreadable: int = 0
    additive: tuple[IterationAdditive, ...] = ()


def _cost(perf: Any, rho: float | None) -> float | None:
    """``J = var y + ρ var u`` of a ``{output_variance, input_variance}`` (seed 002's J)."""
    if not isinstance(perf, Mapping) or rho is None:
        return None
    vy, vu = _float(perf.get("output_variance")), _float(perf.get("input_variance"))
    if vy is None or vu is None:
        return None
    return vy + rho * vu


def _achieved_margin(A: ArrayLike, B: ArrayLike, rst: RST, stable: bool) -> float | None:
    from ..core.design import margins

    if not stable:
        return 0.0
    try:
        return float(margins(A, B, rst).modulus_margin)
    except ClidError:
        return None


def _candidate_set(entry: Mapping[str, Any]) -> CandidateSet | None:
    cands = entry.get("candidates") or []
    if not isinstance(cands, list) or not cands:
        return None
    auth, diff, acc, refused = [], [], [], []
    for c in cands:
        if not isinstance(c, Mapping) or _float(c.get("authority")) is None:
            continue
        auth.append(_float(c.get("authority")))
        d = _float(c.get("predicted_differential"))
        diff.append(math.nan if d is None else d)
        acc.append(bool(c.get("accepted")))
        if c.get("refused"):
            refused.append(f"{c['authority']:g}: {c['refused']}")
    if not auth:
        return None
    return CandidateSet(index=int(entry["index"]), authority=np.asarray(auth, dtype=float),
                        differential=np.asarray(diff, dtype=float),
                        accepted=np.asarray(acc, dtype=bool), refused=tuple(refused))  # fmt: skip


def step_samples(polys: Sequence[ArrayLike]) -> int:
    """Samples of the step plots: :func:`.data.settling_samples` of the slowest closed loop."""
    from .data import settling_samples

    return max((settling_samples(p) for p in polys), default=100)


def iteration_report(
    record: Mapping[str, Any],
    truth: tuple[ArrayLike, ArrayLike] | None,
    sample_time: float,
    *,
    unreadable: int = 0,
) -> IterationReport:
    """The page's data from a designer record and, when the scenario is known, the true plant
    ``(A, B)``. Raises :class:`DataError` (one line naming the iteration and field) for a record
    that is not the designer's schema."""
    its = record.get("iterations")
    if not isinstance(its, list) or not all(isinstance(e, Mapping) for e in its):
        raise _bad("iterations", f"must be a list of objects, got {type(its).__name__}")
    for k, e in enumerate(its):
        if not isinstance(e.get("index"), int):
            raise _bad(f"iterations[{k}]", f"index must be an integer, got {e.get('index')!r}")
    rho = _float(record.get("rho"))
    method = str(record.get("method") or "")
    got = record.get("authority")
    auth: Mapping[str, Any] = got if isinstance(got, Mapping) else {}
    on = "truth" if truth is not None else "model"
    rsts = [entry_rst(e) for e in its]
    Plant = tuple[FloatArray, FloatArray]
    poles: list[IterationPoles] = []
    plants: list[Plant | None] = []
    true_plant: Plant | None = None
    if truth is not None:
        true_plant = (np.asarray(truth[0], dtype=float), np.asarray(truth[1], dtype=float))
    for e, rst in zip(its, rsts, strict=True):
        designed = _designed_poles(e, rst)
        model = entry_plant(e, "model")
        identified = None if model is None else closed_loop_poles(*model, rst)
        plant = true_plant if true_plant is not None else model
        achieved = None if plant is None else closed_loop_poles(*plant, rst)
        where = on if plant is not None else "none"
        stable = None if achieved is None else bool(np.all(np.abs(achieved) < 1.0))
        poles.append(IterationPoles(
            index=int(e["index"]), authority=_float(e.get("authority")),
            deployed=bool(e.get("deployed", True)), designed=designed, achieved=achieved,
            identified=identified, achieved_on=where,
            distance=math.nan if achieved is None else pole_distance(designed, achieved),
            stable=stable))  # fmt: skip
        plants.append(plant)
    design_models = [entry_plant(e, "design_model") for e in its]
    loops = [char_poly(*m, r) for m, r in zip(design_models, rsts, strict=True) if m is not None]
    loops += [char_poly(*p, r) for p, r in zip(plants, rsts, strict=True) if p is not None]
    n = step_samples(loops)
    t = np.arange(n, dtype=float) * float(sample_time)
    steps = []
    for e, rst, dm, plant in zip(its, rsts, design_models, plants, strict=True):
        if dm is None:
            raise _bad(f"iteration {e['index']}", "has no design_model")
        steps.append(IterationStep(
            index=int(e["index"]), authority=_float(e.get("authority")), t=t,
            designed=closed_loop_step(*dm, rst, n),
            achieved=None if plant is None else closed_loop_step(*plant, rst, n),
            achieved_on=on if plant is not None else "none"))  # fmt: skip
    rows = []
    m_idx, m_auth, m_diff, p_idx, p_uy, m_uy = [], [], [], [], [], []
    for e, rst, p, plant in zip(its, rsts, poles, plants, strict=True):
        des = e.get("designed") if isinstance(e.get("designed"), Mapping) else {}
        pred, meas = des.get("predicted"), e.get("measured")
        rel = _float(e.get("relative_differential"))
        a = _float(e.get("authority"))
        if rel is not None and a is not None and math.isfinite(rel):
            m_idx.append(int(e["index"]))
            m_auth.append(a)
            m_diff.append(rel)
        if isinstance(pred, Mapping) and isinstance(meas, Mapping):
            vals = [_float(x.get(k)) for x in (pred, meas)
                    for k in ("input_variance", "output_variance")]  # fmt: skip
            if all(v is not None for v in vals):
                p_idx.append(int(e["index"]))
                p_uy.append(vals[:2])
                m_uy.append(vals[2:])
        mm = (None if plant is None or p.stable is None
              else _achieved_margin(*plant, rst, p.stable))  # fmt: skip
        rows.append(IterationRow(
            index=int(e["index"]), authority=a, deployed=p.deployed,
            passed=None if e.get("passed") is None else bool(e.get("passed")),
            gate_passed=None if e.get("gate_passed") is None else bool(e.get("gate_passed")),
            modulus_margin=_float(des.get("modulus_margin")),
            delay_margin=_float(des.get("delay_margin")),
            achieved_modulus_margin=mm,
            pole_distance=None if math.isnan(p.distance) else p.distance,
            j_predicted=_cost(pred, rho), j_measured=_cost(meas, rho),
            differential=_float(e.get("performance_differential")),
            relative_differential=rel, reason=str(e.get("reason") or "")))  # fmt: skip
    additive = tuple(_additive(e, rst, true_plant) for e, rst in zip(its, rsts, strict=True))
    cands = tuple(c for c in (_candidate_set(e) for e in its) if c is not None)
    curves = DifferentialCurves(
        method=method, meaning=str(auth.get("meaning") or "authority"),
        more_is_larger=method not in ("pid", "dmc"), threshold=_float(record.get("threshold")),
        candidates=cands, measured_index=np.asarray(m_idx, dtype=int),
        measured_authority=np.asarray(m_auth, dtype=float),
        measured_differential=np.asarray(m_diff, dtype=float),
        perf_index=np.asarray(p_idx, dtype=int),
        predicted_uy=np.asarray(p_uy, dtype=float).reshape(-1, 2),
        measured_uy=np.asarray(m_uy, dtype=float).reshape(-1, 2))  # fmt: skip
    return IterationReport(
        state=str(record.get("state") or ""), reason=str(record.get("reason") or ""),
        method=method, meaning=curves.meaning, authority_from=_float(auth.get("from")),
        authority_to=_float(auth.get("to")), threshold=curves.threshold, rho=rho,
        achieved_on=on, poles=tuple(poles), steps=tuple(steps), differential=curves,
        rows=tuple(rows), unreadable=unreadable, additive=additive)  # fmt: skip


def _additive(entry: Mapping[str, Any], rst: RST,
              truth: tuple[FloatArray, FloatArray] | None) -> IterationAdditive:  # fmt: skip
    from ..core.spectra import additive_error, output_sensitivity
    from .data import frequency_grid

    w = 2.0 * math.pi * frequency_grid()
    model = entry_plant(entry, "model")
    with np.errstate(all="ignore"):
        error = None if model is None or truth is None else additive_error(*truth, *model, w)
        syp_model = None if model is None else output_sensitivity(*model, rst, w)
        syp_true = None if truth is None else output_sensitivity(*truth, rst, w)
    return IterationAdditive(index=int(entry["index"]), authority=_float(entry.get("authority")),
                             w=w, error=error, syp_model=syp_model, syp_true=syp_true)  # fmt: skip


def row_dict(row: IterationRow) -> dict[str, Any]:
    """A table row as JSON (report.json's ``iteration.rows``)."""
    return {k: getattr(row, k) for k in row.__dataclass_fields__}


# -- figures -------------------------------------------------------------------------------------


def panel_items(items: Sequence[Any], limit: int = MAX_PANELS) -> list[Any]:
    """The iterations drawn as panels: all up to ``limit``, else the first ``limit − 1`` and the
    last."""
    return list(items) if len(items) <= limit else [*items[: limit - 1], items[-1]]


def _grid(fig: Figure, n: int) -> list[Any]:
    cols = min(3, max(n, 1))
    rows = max(1, math.ceil(n / cols))
    axes = list(np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).ravel())
    for ax in axes[n:]:
        fig.delaxes(ax)
    return axes[:n]


def _figure_for(n: int, panel: float) -> Figure:
    from .figures import new_figure

    cols = min(3, max(n, 1))
    return new_figure(3.4 * cols, panel * max(1, math.ceil(n / cols)) + 0.6)


def _auth(a: float | None) -> str:
    return "n/a" if a is None else f"{a:.4g}"


def poles_figure(rep: IterationReport) -> Figure:
    """One panel per iteration: unit circle, designed poles (x), achieved (+), on the identified
    model (o) when the achieved ones are the true plant's."""
    items = panel_items(rep.poles)
    fig = _figure_for(len(items), 3.4)
    w = np.linspace(0.0, 2.0 * math.pi, 361)
    for ax, p in zip(_grid(fig, len(items)), items, strict=True):
        ax.plot(np.cos(w), np.sin(w), color="k", lw=0.8, gid=f"unit_circle:{p.index}")
        ax.plot(p.designed.real, p.designed.imag, "x", color="C3", ms=9, mew=2.0,
                gid=f"designed:{p.index}", label="designed (design model)")  # fmt: skip
        if p.achieved is not None:
            what = "true plant" if p.achieved_on == "truth" else "identified model"
            ax.plot(p.achieved.real, p.achieved.imag, "+", color="k", ms=10, mew=1.5,
                    gid=f"achieved:{p.index}", label=f"achieved ({what})")  # fmt: skip
        if p.identified is not None and p.achieved_on == "truth":
            ax.plot(p.identified.real, p.identified.imag, "o", mfc="none", mec="C0", ms=8,
                    gid=f"identified:{p.index}", label="on the identified model")  # fmt: skip
        dist = "n/a" if math.isnan(p.distance) else f"{p.distance:.3g}"
        unstable = " UNSTABLE" if p.stable is False else ""
        ax.set_title(f"C{p.index}: authority {_auth(p.authority)}, distance {dist}{unstable}",
                     fontsize="small", color="tab:red" if p.stable is False else "k")  # fmt: skip
        ax.set_aspect("equal")
        ax.axhline(0.0, color="0.7", lw=0.5)
        ax.axvline(0.0, color="0.7", lw=0.5)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize="xx-small")
    fig.suptitle(f"Closed-loop poles per iteration: designed vs achieved on "
                 f"{'the true plant' if rep.achieved_on == 'truth' else 'the identified model'}",
                 fontsize="medium")  # fmt: skip
    return fig


def differential_figure(rep: IterationReport) -> Figure:
    """Seed 002's figures 2/4/7/8: (left) the predicted performance differential of each
    iteration's candidates against authority (filled: accepted), the measured one of each
    deployed controller (star) and the threshold; (right) the output variance against the input
    variance, predicted (o) and measured (x) for each iteration."""
    from .figures import new_figure

    c = rep.differential
    fig = new_figure(11.0, 4.6)
    ax, ax2 = fig.subplots(1, 2)
    for k, cs in enumerate(c.candidates):
        colour = f"C{k % 10}"
        ax.plot(cs.authority, 100.0 * cs.differential, "-", color=colour, lw=1.0,
                gid=f"candidates:{cs.index}",
                label=f"candidate set of C{cs.index}'s entry")  # fmt: skip
        ok = cs.accepted & np.isfinite(cs.differential)
        ax.plot(cs.authority[ok], 100.0 * cs.differential[ok], "o", color=colour, ms=6,
                gid=f"accepted:{cs.index}")  # fmt: skip
        no = ~cs.accepted & np.isfinite(cs.differential)
        ax.plot(cs.authority[no], 100.0 * cs.differential[no], "o", mfc="none", mec=colour,
                ms=6, gid=f"rejected:{cs.index}")  # fmt: skip
        refused = ~np.isfinite(cs.differential)
        if refused.any():  # no differential: marked on the axis (x in data, y in axes units)
            ax.plot(cs.authority[refused], np.full(int(refused.sum()), 0.03), "v", color=colour,
                    ms=7, transform=ax.get_xaxis_transform(), gid=f"refused:{cs.index}",
                    label=f"refused design (C{cs.index}'s entry)")  # fmt: skip
    if c.measured_authority.size:
        ax.plot(c.measured_authority, 100.0 * c.measured_differential, "*", color="k", ms=13,
                ls="none", gid="measured", label="deployed: measured")  # fmt: skip
        for i, a, v in zip(c.measured_index, c.measured_authority, c.measured_differential,
                           strict=True):  # fmt: skip
            ax.annotate(f"C{i}", (a, 100.0 * v), textcoords="offset points", xytext=(5, 5),
                        fontsize="x-small")  # fmt: skip
    if c.threshold is not None:
        ax.axhline(100.0 * c.threshold, color="tab:red", ls="--", lw=1.0, gid="threshold",
                   label=f"threshold {100 * c.threshold:g} %")  # fmt: skip
    xs = [cs.authority for cs in c.candidates] + [c.measured_authority]
    if all(np.all(x > 0) for x in xs) and any(x.size for x in xs):
        from matplotlib.ticker import FuncFormatter

        ax.set_xscale("log")
        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax.xaxis.set_major_formatter(plain)
        ax.xaxis.set_minor_formatter(plain)
    if not c.more_is_larger:
        ax.invert_xaxis()
    ax.set_xlabel(f"authority: {c.meaning}" + ("" if c.more_is_larger else " (axis reversed)"))
    ax.set_ylabel("performance differential |ΔJ| / J [%]")
    ax.set_title("Performance differential vs authority", fontsize="medium")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize="x-small")
    if c.perf_index.size:
        ax2.plot(c.predicted_uy[:, 0], c.predicted_uy[:, 1], "o--", color="C3", lw=0.8,
                 gid="perf:predicted", label="predicted (design model)")  # fmt: skip
        ax2.plot(c.measured_uy[:, 0], c.measured_uy[:, 1], "x-", color="k", lw=1.0, ms=8,
                 gid="perf:measured", label="measured (live loop)")  # fmt: skip
        for i, (pu, py), (mu, my) in zip(c.perf_index, c.predicted_uy, c.measured_uy,
                                         strict=True):  # fmt: skip
            ax2.plot([pu, mu], [py, my], color="0.6", lw=0.6)
            ax2.annotate(f"C{i}", (mu, my), textcoords="offset points", xytext=(5, 5),
                         fontsize="x-small")  # fmt: skip
        ax2.legend(loc="best", fontsize="x-small")
    else:
        ax2.text(0.5, 0.5, "no iteration measured yet", ha="center", va="center",
                 transform=ax2.transAxes)  # fmt: skip
    ax2.set_xlabel("input variance var u")
    ax2.set_ylabel("output variance var y")
    rho = "" if rep.rho is None else f" (J = var y + {rep.rho:g} var u)"
    ax2.set_title(f"Output vs input cost{rho}", fontsize="medium")
    ax2.grid(True, alpha=0.3)
    return fig


def steps_figure(rep: IterationReport) -> Figure:
    """One panel per iteration: the r → y step response designed (design model, dashed) and
    achieved (true plant or identified model)."""
    items = panel_items(rep.steps)
    fig = _figure_for(len(items), 2.8)
    for ax, s in zip(_grid(fig, len(items)), items, strict=True):
        ax.plot(s.t, s.designed, color="C3", ls="--", lw=1.4, drawstyle="steps-post",
                gid=f"step_designed:{s.index}", label="designed (design model)")  # fmt: skip
        lim = None
        if s.achieved is not None:
            what = "true plant" if s.achieved_on == "truth" else "identified model"
            ax.plot(s.t, s.achieved, color="k", lw=1.2, drawstyle="steps-post",
                    gid=f"step_achieved:{s.index}", label=f"achieved ({what})")  # fmt: skip
            top = float(np.max(np.abs(s.designed), initial=1.0))
            if not np.all(np.abs(s.achieved) <= 3.0 * top):  # diverging: keep the designed one
                lim = (-3.0 * top, 3.0 * top)
        if lim is not None:
            ax.set_ylim(*lim)
        ax.set_title(f"C{s.index}: authority {_auth(s.authority)}", fontsize="small")
        ax.set_xlabel("time [s]", fontsize="small")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower right", fontsize="xx-small")
    fig.suptitle("Closed-loop step responses r → y (B T / P): designed vs achieved",
                 fontsize="medium")  # fmt: skip
    return fig


def _db20(x: ArrayLike) -> FloatArray:
    with np.errstate(divide="ignore"):
        return np.asarray(20.0 * np.log10(np.asarray(x, dtype=float)), dtype=float)


def additive_figure(rep: IterationReport) -> Figure:
    """One panel per iteration, ITCLI's "Additive Error" (000_fd42851cc57276d6.txt, "ITCLI"):
    |p − p̂| of the model identified under that controller (left axis, dB) and |Ŝyp| of that
    model, |Syp| of the true plant, under it (right axis, dB)."""
    items = panel_items(rep.additive)
    fig = _figure_for(len(items), 3.0)
    for ax, a in zip(_grid(fig, len(items)), items, strict=True):
        twin = ax.twinx()
        if a.error is not None:
            ax.plot(a.w, _db20(a.error), color="C3", lw=1.3, gid=f"additive:{a.index}",
                    label="|p − p̂|")  # fmt: skip
        if a.syp_model is not None:
            twin.plot(a.w, _db20(a.syp_model), color="k", lw=1.1, gid=f"syp_model:{a.index}",
                      label="|Ŝyp| (model, right)")  # fmt: skip
        if a.syp_true is not None:
            twin.plot(a.w, _db20(a.syp_true), color="0.5", ls="--", lw=0.9,
                      gid=f"syp_true:{a.index}", label="|Syp| (true plant, right)")  # fmt: skip
        if a.error is None:
            why = "no model identified yet" if a.syp_model is None else "true plant unknown"
            ax.text(0.5, 0.5, f"|p − p̂|: {why}", transform=ax.transAxes, ha="center",
                    fontsize="x-small", color="0.3")  # fmt: skip
        ax.set_xlim(0.0, math.pi)
        ax.set_title(f"C{a.index}: authority {_auth(a.authority)}", fontsize="small")
        ax.set_xlabel("ω [rad/sample]", fontsize="small")
        ax.set_ylabel("|p − p̂| [dB]", fontsize="small")
        twin.set_ylabel("|Syp| [dB]", fontsize="small")
        ax.grid(True, alpha=0.3)
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = twin.get_legend_handles_labels()
        if h1 or h2:
            ax.legend(h1 + h2, l1 + l2, loc="lower right", fontsize="xx-small")
    fig.suptitle("Additive error of the model identified under each controller, with its "
                 "output sensitivity", fontsize="medium")  # fmt: skip
    return fig


FIGURES = {
    "iteration_poles.png": poles_figure,
    "iteration_differential.png": differential_figure,
    "iteration_steps.png": steps_figure,
    "iteration_additive_error.png": additive_figure,
}


def captions(rep: IterationReport) -> dict[str, str]:
    """The figure captions, saying which plant "achieved" is taken on."""
    on = ACHIEVED_ON[rep.achieved_on]
    n = len(rep.poles)
    shown = "" if n <= MAX_PANELS else (f" Panels: iterations 0 … {MAX_PANELS - 2} and the last "
                                        f"of {n}; the table has them all.")  # fmt: skip
    return {
        "iteration_poles.png": f"x: closed-loop poles designed on each iteration's design model "
        f"(roots of A S + B R); +: achieved, on {on}; o: on the model identified under that "
        f"controller. Title: the distance of the {DOMINANT_POLES} dominant designed poles to "
        f"the nearest achieved ones.{shown}",
        "iteration_differential.png": "Left: for each candidate set of the record, the "
        "predicted relative performance differential (over models drawn from θ̂ ± σ̂) against "
        "authority, filled where accepted, ▼ on the axis a design refused (margins); stars: "
        "the measured |J_pred − J_meas| / J_meas of each deployed controller at its "
        "authority; dashed: the threshold. Right: var y against var u, predicted by the "
        "design model (o) and measured on the loop (x), per "
        "iteration (Whorton & Calise, seed 002, figures 2, 4, 7, 8).",
        "iteration_steps.png": f"r → y step response B T / P: dashed designed on the design "
        f"model, solid achieved on {on}.{shown}",
        "iteration_additive_error.png": "ITCLI's additive error (seed 000) per iteration: "
        "|p − p̂| of the model identified under that controller against the true plant (only "
        "when the scenario is known), with |Ŝyp| = |ÂS/P̂| of that model and |Syp| of the true "
        f"plant under that controller: where |Syp| is high the model must be right.{shown}",
    }


# -- page ----------------------------------------------------------------------------------------

#: the table's columns: (key, heading, format)
COLUMNS = (
    ("authority", "authority", "{:.4g}"),
    ("deployed", "deployed", None),
    ("passed", "validation", None),
    ("gate_passed", "designer's gate", None),
    ("modulus_margin", "ΔM designed", "{:.3f}"),
    ("delay_margin", "Δτ designed [s]", "{:.3g}"),
    ("achieved_modulus_margin", "ΔM achieved", "{:.3f}"),
    ("pole_distance", "pole distance", "{:.4f}"),
    ("j_measured", "J measured", "{:.4g}"),
    ("j_predicted", "J predicted", "{:.4g}"),
    ("differential", "|ΔJ|", "{:.4g}"),
    ("relative_differential", "|ΔJ| / J", "{:.1%}"),
)


def table_html(rep: IterationReport) -> str:
    """``<table id="iterations">``: one row per iteration, every value exact in ``data-value``."""
    from .html import _attr, _num

    def cell(key: str, val: Any, fmt: str | None) -> str:
        if isinstance(val, bool):
            text = ("yes" if val else "no") if key == "deployed" else ("pass" if val else "FAIL")
        elif val is None:
            text = ""
        else:
            text = _num(val, fmt or "{:.6g}")
        return f'<td data-key="{key}" data-value="{_attr(val)}">{escape(text)}</td>'

    rows = ['<table id="iterations">',
            "<tr><th>iteration</th>" + "".join(f"<th>{escape(h)}</th>" for _, h, _ in COLUMNS)
            + "<th>reason</th></tr>"]  # fmt: skip
    for r in rep.rows:
        rows.append(f'<tr data-index="{r.index}"><td>C{r.index}</td>'
                    + "".join(cell(k, getattr(r, k), f) for k, _, f in COLUMNS)
                    + f'<td data-key="reason" data-value="{_attr(r.reason)}" '
                    f'style="text-align:left">{escape(r.reason)}</td>'
                    "</tr>")  # fmt: skip
    rows.append("</table>")
    return "\n".join(rows)


def summary_lines(rep: IterationReport) -> list[str]:
    """The page's first paragraphs (HTML-escaped)."""
    deployed = sum(r.deployed for r in rep.rows)
    span = ""
    if rep.authority_from is not None and rep.authority_to is not None:
        span = f" from {rep.authority_from:g} to {rep.authority_to:g}"
    lines = [
        f"Designer ({escape(rep.method or 'unknown method')}, authority{span}: "
        f"{escape(rep.meaning)}): {len(rep.rows)} iteration(s), {deployed} deployed; state "
        f"<b>{escape(rep.state or 'unknown')}</b>"
        + (f": {escape(rep.reason)}" if rep.reason else "") + ".",
        f"Achieved closed loops are taken on {escape(ACHIEVED_ON[rep.achieved_on])}"
        + (". The designer never sees it: it shows here what each controller achieved."
           if rep.achieved_on == "truth" else
           " (the scenario is unknown: the true plant is not available).")
        + (f" Threshold on the relative differential: {100 * rep.threshold:g} %."
           if rep.threshold is not None else ""),
    ]  # fmt: skip
    if rep.unreadable:
        lines.append(
            f"Warning: {rep.unreadable} designer message(s) of the recording were not "
            "readable JSON and were skipped; the page shows the last readable one."
        )
    return lines


def write_page(path: Path, rep: IterationReport, figures: Sequence[str], *,
               back: str = "index.html") -> None:  # fmt: skip
    """Write ``iteration.html`` (self-contained, relative links to the figures and to
    ``back``)."""
    from .html import CSS

    caps = captions(rep)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        "<title>clid report: iterative redesign</title>",
        f"<style>{CSS}</style></head><body>",
        f'<h1 id="iteration-headline" data-state="{escape(rep.state)}">Iterative redesign: '
        f"{len(rep.rows)} iteration(s), {escape(rep.state or 'unknown')}</h1>",
        f'<p><a href="{escape(back)}">back to the identification report</a></p>',
    ]
    parts += [f"<p>{line}</p>" for line in summary_lines(rep)]
    parts.append("<h2>Iterations</h2>")
    parts.append(table_html(rep))
    parts.append("<h2>Figures</h2>")
    for i, file in enumerate(figures, start=1):
        title = FIGURE_TITLES[file]
        parts.append(f'<figure id="fig-{escape(Path(file).stem)}"><img src="{escape(file)}" '
                     f'alt="{escape(title)}"><figcaption>{i}. <b>{escape(title)}</b>. '
                     f"{escape(caps[file])}</figcaption></figure>")  # fmt: skip
    parts.append("</body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")


def index_section(rep: IterationReport, page: str = "iteration.html") -> str:
    """The section ``index.html`` gets: one paragraph and the link to the iteration page."""
    last = rep.rows[-1] if rep.rows else None
    dist = "" if last is None or last.pole_distance is None else (
        f"; pole distance of the last controller {last.pole_distance:.3g}")  # fmt: skip
    return (f'<h2 id="iteration">Iterative redesign</h2>\n<p>The recording holds the designer\'s '
            f"record: {len(rep.rows)} iteration(s), state {escape(rep.state or 'unknown')}"
            f"{dist}. See <a href=\"{escape(page)}\">the iteration page</a> (designed vs "
            "achieved poles, performance differential vs authority, closed-loop step "
            "responses, additive error per iteration).</p>")  # fmt: skip
