"""Reports: ``clid report FILE.mcap|FILE.csv [--algorithm a,b,…] --out DIR`` (and
``clid launch … --report DIR``).

Writes PNG figures (matplotlib, Agg canvas, no display) and an ``index.html`` that shows them with
the numbers: parameter trajectories (with the true values when the scenario is known), ITCLI's
signal plots and step-response comparison (Rivera, 000_fd42851cc57276d6.txt, "ITCLI"), CLID's
uncorrelation test, pole map, sensitivity functions and ν-gap, ITCLI's power spectra of the input
and residuals and additive error with the sensitivity function, and the comparison table of
algorithms (Landau, 001_d05c7d16d2c69aac.txt, "Validation of Models Identified in Closed
Loop"). With ``cl-subspace`` among the algorithms, also the closed-loop subspace estimate of the
impulse and step coefficients with their ± 2σ band against the true ones and the CLOE models'
(Kadali & Huang, 004_58c3dc5b85f23eba.txt, §3, figure 5): never the primary algorithm, it needs no
controller. The first line (stdout and the page's heading) says in words whether validation passed.

Computation (:mod:`.data`) is apart from drawing (:mod:`.figures`) and from the page
(:mod:`.html`). Every number is that of ``clid identify --json`` with the same settings: each
algorithm goes through :func:`clid_ros.core.identification.run_identification`, and its
trajectory θ̂(t) recorded on the way, min/max decimated as it comes
(:class:`.data.ThetaRecorder`: a bounded number of points held, whatever the length of the
record). Every figure plots at most ``data.MAX_PLOT_POINTS`` points per time axis; records up to
that length are plotted whole.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the cli imports this module on every `clid` call: keep it light
    from collections.abc import Callable, Iterator

    from matplotlib.figure import Figure

    from ..core.closedloop import LoopData
    from ..core.clsubspace import ClSubspaceResult
    from ..core.estimators import EstimatorConfig, PlantModel
    from ..core.poly import RST
    from .data import AlgorithmRun
    from .iteration import RecordRead

#: what each file of a report shows (the command prints these lines)
FILE_DESCRIPTIONS = {
    "index.html": "the report page: verdict in words, parameters ± std. dev., validation values "
    "/ bounds / verdicts, comparison table, the figures below",
    "parameters.png": "parameter estimates θ̂(t) of the primary algorithm over time, true values "
    "dashed when the scenario is known",
    "signals.png": "excitation x, setpoint and reference r, plant input u, output y with the "
    "model's closed-loop simulation ŷ (ITCLI's signal plots)",
    "uncorrelation.png": "uncorrelation test: RN(i) bars with the ±2.17/√N band and the "
    "practical ±0.15",
    "poles.png": "pole map: closed-loop poles computed from model + controller (x, each "
    "algorithm) vs identified from [r, y] (o), true (+), unit circle",
    "sensitivity.png": "Bode magnitude of Syp, Syr, Sup, Syv and Hyr: model vs true plant (or "
    "the second algorithm), identified closed loop, ν-gap in the title",
    "step.png": "open-loop step responses of the identified model(s) vs the true plant",
    "spectra.png": "power spectra (Welch) of the plant input u and of each model's residual "
    "ε = y − ŷ over the validation window, dB vs ω up to Nyquist (ITCLI's power spectrum)",
    "additive_error.png": "per model: additive error |p − p̂| (with the true plant), its CLOE "
    "weighting |Syp||ÂT/P̂||p − p̂| and 2σ of p̂ from the parameter covariance, with |Ŝyp| "
    "overlaid (ITCLI's additive error; where |Syp| is high the model must be right)",
    "impulse_response.png": "cl-subspace impulse coefficients g_k (k = 1 … rows) with the ± 2σ "
    "band of their standard errors, the true g_k when the scenario is known (dashed) and the "
    "impulse response of each CLOE-family model B̂/Â on the same data (dash-dot)",
    "step_response.png": "cl-subspace step coefficients s_k = Σ g_n (the DMC dynamic matrix's "
    "entries) with the ± 2σ band, the true s_k when the scenario is known and each CLOE-family "
    "model's step response",
    "comparison.txt": "the algorithms on the same data as a text table (seed 001's table)",
    "report.json": "every number of the report: each algorithm's identify JSON, std. devs., "
    "headline, files, the spectra's settings and notes",
}

FIGURE_TITLES = {
    "parameters.png": "Parameter trajectories",
    "signals.png": "Loop signals",
    "uncorrelation.png": "Uncorrelation test",
    "poles.png": "Pole map",
    "sensitivity.png": "Sensitivity functions and ν-gap",
    "step.png": "Step responses",
    "spectra.png": "Power spectra of input and residuals",
    "additive_error.png": "Additive error and sensitivity function",
    "impulse_response.png": "cl-subspace impulse coefficients",
    "step_response.png": "cl-subspace step coefficients",
}


@dataclass(frozen=True)
class ReportSettings:
    """How the data were identified and labelled (everything but the estimator configs)."""

    injection: str
    two_pass: bool = False
    source: str = ""
    scenario: str | None = None
    sample_time: float | None = None  # None: from the data's time column
    setpoint: float | None = None  # None: unknown (plotted as 0, and said so)
    dpi: int = 100
    history: int | None = None  # samples the validation uses (the last ones; None: default)
    integrator: bool = False  # the plant has an integrator (clid_ros.core.integrator)
    cl_subspace: bool = False  # also the closed-loop subspace estimate (clid_ros.core.clsubspace)
    rows: int | None = None  # its impulse coefficients (None: auto_rows, seed 004 §4.1 (a))
    cols: int | None = None  # its Hankel columns (None: all the data give)


#: rows fed to the identifier at a time (as a CSV file is read): the estimator's per-block work
#: arrays stay bounded instead of growing with the record
FEED_ROWS = 65536


@dataclass
class LoopBlocks:
    """:class:`LoopData` in memory as a record: fed to an identifier block by block (the
    samples :class:`~clid_ros.core.identification.ArraySource` feeds at once, in the same
    order), and read block by block (:meth:`blocks`) for the figures."""

    data: LoopData
    block_rows: int = FEED_ROWS
    kinds: tuple[str, ...] = ("y", "u")
    sample_time: float = 1.0  # consecutive samples: the period plays no part

    @property
    def rows(self) -> int:
        return len(self.data)

    def blocks(self) -> Iterator[LoopData]:
        from ..core.closedloop import LoopData

        d = self.data
        for i in range(0, len(d), self.block_rows):
            j = i + self.block_rows
            yield LoopData(t=d.t[i:j], r=d.r[i:j], u=d.u[i:j], y=d.y[i:j],
                           ru=None if d.ru is None else d.ru[i:j])  # fmt: skip

    def feed(self, ident: Any) -> None:
        from ..core.identification import feed_loop_data

        for block in self.blocks():
            feed_loop_data(ident, block)


@dataclass
class CsvRecord:
    """A CSV file as a record, never held whole: each identification pass and the figures'
    pass read it block by block (:class:`~clid_ros.io.csvio.CsvSource`)."""

    source: Any  # CsvSource
    kinds: tuple[str, ...] = ("y", "u")
    sample_time: float = 1.0

    @property
    def rows(self) -> int:
        return int(self.source.file.rows)  # of the last pass

    def blocks(self) -> Iterator[LoopData]:
        return iter(self.source.file.blocks())

    def feed(self, ident: Any) -> None:
        self.source.feed(ident)


def run_algorithm(
    data: LoopData | LoopBlocks | CsvRecord,
    controller: RST,
    config: EstimatorConfig,
    settings: ReportSettings,
) -> AlgorithmRun:
    """One algorithm as ``clid identify`` runs it, plus its trajectory θ̂(t) (decimated)."""
    from ..core.identification import IdentifyRequest, run_identification
    from ..core.online import DEFAULT_HISTORY
    from .data import AlgorithmRun, ThetaRecorder

    req = IdentifyRequest(
        config=config,
        controller=controller,
        injection=settings.injection,
        two_pass=settings.two_pass,
        history=DEFAULT_HISTORY if settings.history is None else settings.history,
        integrator=settings.integrator,
    )
    recorder = ThetaRecorder()
    record = data if isinstance(data, (LoopBlocks, CsvRecord)) else LoopBlocks(data)
    est, val, res = run_identification(record, req, events=recorder, record_theta=True)
    traj, index = recorder.result()
    return AlgorithmRun(
        config=config,
        estimator=est,
        validation=val,
        result=res,
        trajectory=traj,
        std=est.std_devs(),
        theta_index=index,
    )


def _summary(
    runs: list[AlgorithmRun],
    controller: RST,
    meta: dict[str, Any],
    truth: PlantModel | None,
    settings: ReportSettings,
    truth_theta: dict[str, float],
) -> list[str]:
    from html import escape

    from ..core.estimators import NOISE_MODEL
    from ..core.late import late_answer_warning
    from .data import method_label

    p = runs[0]
    res = p.result
    c = p.config
    orders = f"na={c.na} nb={c.nb} d={c.d}" + (
        f" nc={c.nc_eff}" if c.algorithm in NOISE_MODEL else ""
    )
    scen = f"scenario {settings.scenario}" if settings.scenario else "no known scenario"
    lines = [
        f"{escape(method_label(c.algorithm))} (<code>{c.algorithm}</code>) on "
        f"<code>{escape(settings.source)}</code>: {res['samples']} samples, "
        f"{settings.injection} injection, {orders}, {escape(scen)}.",
        f"Adaptation: {res['adaptation']['schedule']}, F0 = {c.fin:g}·I, "
        f"λ1 = {c.schedule.lam1:g}, λ0 = {c.schedule.lam0:g}. Controller "
        f"R = <code>{controller.R.tolist()}</code>, S = <code>{controller.S.tolist()}</code>, "
        f"T = <code>{controller.T.tolist()}</code> (as the predictor sees it).",
    ]
    if truth is not None and not truth_theta:
        lines.append(
            "The model structure differs from the scenario's true plant: true "
            "parameter values are not shown (the true plant still is, in the "
            "sensitivity, pole and step figures)."
        )
    if truth is None:
        lines.append(
            "The true plant is unknown: figures compare with the closed loop "
            "identified from [r, y] and with the second algorithm, if any."
        )
    late_warning = late_answer_warning(res.get("late_answers"))
    if late_warning is not None:
        lines.append(f"Warning: {escape(late_warning)}.")
    if len(runs) > 1:
        others = ", ".join(r.algorithm for r in runs[1:])
        lines.append(f"Also identified on the same data, for comparison: {others}.")
    live: dict[str, Any] = meta.get("live_result") or {}
    same_run = (
        live.get("algorithm") == c.algorithm
        and live.get("samples") == res["samples"]
        and len(live.get("theta") or []) == len(res["theta"])
    )
    if same_run:
        diff = max(abs(a - b) for a, b in zip(live["theta"], res["theta"], strict=True))
        lines.append(
            f"Live estimate stored in the recording ({c.algorithm}) against this "
            f"re-identification: max |Δθ| = {diff:.3g}."
        )
    if meta and not meta.get("recording_complete", True):
        lines.append(
            f"Warning: {escape(str(meta.get('read_report')))}; the report covers "
            f"the {res['samples']} recovered samples."
        )
    return lines


def make_report(
    data: LoopData | LoopBlocks | CsvRecord,
    controller: RST,
    meta: dict[str, Any] | None,
    truth: PlantModel | None,
    algorithms: Sequence[EstimatorConfig],
    out_dir: str | Path,
    settings: ReportSettings,
    designer: RecordRead | None = None,
) -> dict[str, Any]:
    """Identify ``data`` with each configuration (the first is the primary one), write the
    figures, ``index.html``, ``report.json`` (and ``comparison.txt`` for several algorithms) to
    ``out_dir``, and return what was written. With ``settings.cl_subspace`` also the closed-loop
    subspace estimate on the same samples (:func:`clid_ros.core.clsubspace.cl_subspace_summary`):
    ``impulse_response.png``, ``step_response.png`` and report.json's ``cl_subspace``. With
    ``designer`` (the designer's record of the recording, :func:`.iteration.read_designer_record`)
    also the iteration page ``iteration.html`` and its figures (:mod:`.iteration`), linked from
    ``index.html``.

    ``controller`` is the RST as the predictor sees it (``T = S`` for actuator injection);
    ``truth`` the true plant when the scenario is known. The returned dict has ``headline``,
    ``passed``, ``index`` (path), ``files`` (name → what it shows), ``results`` (each algorithm's
    ``clid identify --json`` dict, with ``source`` = ``settings.source``), ``std`` (standard
    deviations per algorithm), and, for callers that inspect the figures, ``data`` (the
    :mod:`.data` objects) and ``figures`` (the matplotlib Figures, by file name).
    """
    from ..cli import CliError
    from . import data as d
    from . import figures as f
    from . import html

    if not algorithms:
        raise CliError("--algorithm: give at least one algorithm")
    meta = meta or {}
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a directory")
    if settings.cl_subspace and settings.injection == "actuator":
        raise CliError(f"--algorithm: {CL_SUBSPACE} needs setpoint excitation (r), the data "
                       "excite the actuator (ru)")  # fmt: skip
    record = data if isinstance(data, (LoopBlocks, CsvRecord)) else LoopBlocks(data)
    # cl-subspace first: a --rows the data cannot hold is an error before the long runs
    subspace = _cl_subspace(record, settings) if settings.cl_subspace else None
    runs = [run_algorithm(record, controller, cfg, settings) for cfg in algorithms]
    for run in runs:  # the result dicts exactly as `clid identify --json` prints them
        run.result["source"] = settings.source
        if meta:
            run.result["recording"] = {k: v for k, v in meta.items() if k != "model"}
    primary = runs[0]
    window = max(len(r.validation.yhat) for r in runs)
    sampled = d.RecordPass(record.rows, primary.validation.yhat, settings.injection,
                           settings.setpoint, d.theta_points(primary)[0], window)  # fmt: skip
    for block in record.blocks():
        sampled.add(block)
    given = settings.sample_time
    ts = float(given) if given is not None and given > 0 else sampled.sample_time()
    objs: dict[str, Any] = {
        "parameters": d.parameter_trajectories(sampled.theta_t, primary, truth),
        "signals": sampled.signals(),
        "uncorrelation": d.uncorrelation(primary),
        "poles": d.pole_map(runs, controller, truth),
        "sensitivity": d.sensitivity_curves(runs, controller, truth),
        "step": d.step_responses(runs, truth, ts),
        "spectra": d.power_spectra(runs, sampled.window_signals(), ts),
        "additive_error": d.additive_errors(runs, controller, truth, ts),
    }
    if subspace is not None:
        objs["cl_subspace"] = d.cl_subspace_coefficients(*subspace, runs, truth, ts)
    table = d.comparison_table(runs, truth) if len(runs) > 1 else None
    if table is not None:
        objs["comparison"] = table
    drawers: dict[str, Callable[[Any], Figure]] = {
        "parameters": f.parameters_figure,
        "signals": f.signals_figure,
        "uncorrelation": f.uncorrelation_figure,
        "poles": f.poles_figure,
        "sensitivity": f.sensitivity_figure,
        "step": f.step_figure,
        "spectra": f.spectra_figure,
        "additive_error": f.additive_error_figure,
    }
    if settings.cl_subspace:
        drawers.update(cl_impulse=f.cl_impulse_figure, cl_step=f.cl_step_figure)
    drawn = {"cl_impulse": "cl_subspace", "cl_step": "cl_subspace"}  # figure -> its data
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    for key, draw in drawers.items():
        name = f.FIGURE_FILES[key]
        fig = draw(objs[drawn.get(key, key)])
        f.save(fig, out / name, dpi=settings.dpi)
        figs[name] = fig
    verdicts = primary.validation.verdicts
    head = d.headline(verdicts)
    passed = primary.validation.passed
    truth_theta = d.true_theta(truth, primary.config)
    files = ["index.html", *figs]
    shown = list(figs)  # on index.html (the iteration page shows its own)
    if table is not None:
        (out / "comparison.txt").write_text(d.format_comparison(table) + "\n", encoding="utf-8")
        files.append("comparison.txt")
    descriptions = dict(FILE_DESCRIPTIONS)
    sections: list[str] = []
    iteration_summary = None
    if designer is not None:
        files_it, sections, iteration_summary = _iteration_page(designer, truth, ts, out,
                                                                settings, objs, figs)  # fmt: skip
        files += files_it
        from .iteration import FILE_DESCRIPTIONS as ITERATION_FILES

        descriptions.update(ITERATION_FILES)
    files.append("report.json")
    html.write_index(
        out / "index.html",
        headline=head,
        passed=passed,
        summary=_summary(runs, controller, meta, truth, settings, truth_theta),
        primary=primary,
        truth=truth_theta,
        comparison=table,
        figures=[(n, FIGURE_TITLES[n], _caption(n, objs)) for n in shown],
        alignment=meta.get("alignment"),
        sections=sections,
    )
    described = {n: descriptions[n] for n in files}
    summary = {
        "headline": head,
        "passed": passed,
        "failed": d.failed_tests(verdicts),
        "source": settings.source,
        "scenario": settings.scenario,
        "out_dir": str(out),
        "index": str(out / "index.html"),
        "files": described,
        "algorithms": [r.algorithm for r in runs],
        "true_theta": truth_theta,
        "results": [r.result for r in runs],
        "std": {r.algorithm: [float(x) for x in r.std] for r in runs},
        "frequency": _frequency_summary(objs["spectra"], objs["additive_error"]),
    }
    if settings.cl_subspace:
        summary["cl_subspace"] = objs["cl_subspace"].summary
    if iteration_summary is not None:
        summary["iteration"] = iteration_summary
    with open(out / "report.json", "w", encoding="utf-8") as fh:
        json.dump(_json_safe(summary), fh, indent=2)
        fh.write("\n")
    return {**summary, "data": objs, "figures": figs}


def _frequency_summary(spectra: Any, errors: Any) -> dict[str, Any]:
    """report.json's ``frequency``: the Welch settings, the notes of the two ITCLI figures, and
    per model the largest |p − p̂| (null without the truth) and ΔM = 1/max|Ŝyp| on the grid."""
    from ..core.spectra import WELCH_WINDOW

    spec = spectra.input
    return {
        "welch": {
            "window": WELCH_WINDOW,
            "segment": spec.segment,
            "overlap": 0.5,
            "segments": spec.segments,
            "samples": spec.samples,
        },
        "notes": [*spectra.notes, *errors.notes],
        "additive_error_max": {
            alg: float(errors.error[alg].max()) if alg in errors.error else None
            for alg in errors.syp
        },
        "modulus_margin_grid": dict(errors.modulus_margin),
    }


def _caption(name: str, objs: dict[str, Any]) -> str:
    """A figure's caption on the page: what it shows, then its notes (bad input said plainly)."""
    notes = {"spectra.png": "spectra", "additive_error.png": "additive_error",
             "impulse_response.png": "cl_subspace", "step_response.png": "cl_subspace"}  # fmt: skip
    text = FILE_DESCRIPTIONS[name]
    if name in ("impulse_response.png", "step_response.png"):
        text += ". " + _cl_subspace_numbers(objs["cl_subspace"].summary, name)
    if name in notes and objs[notes[name]].notes:
        text += ". Note: " + "; ".join(objs[notes[name]].notes)
    return text


def _fmt(v: Any, spec: str = ".3g") -> str:
    return "n/a" if v is None else format(v, spec)


def _cl_subspace_numbers(s: dict[str, Any], name: str) -> str:
    """The caption's numbers of a cl-subspace figure, from report.json's ``cl_subspace``."""
    parts = [f"rows {s['rows']} ({s['rows_rule']}), cols {s['cols']}"]
    v = s.get("validation")
    if v:
        w, fit = v["whiteness"], v["fit"]["fit_percent"]
        rn = w["rn_max"] if not isinstance(w["rn_max"], dict) else max(
            (x for x in w["rn_max"].values() if x is not None), default=None)  # fmt: skip
        fits = [fit] if not isinstance(fit, dict) else list(fit.values())
        parts.append(f"noise estimate whiteness max|RN| = {_fmt(rn)} (bound "
                     f"{w['rn_threshold']:.3g}): {'pass' if w['passed'] else 'FAIL'}")  # fmt: skip
        parts.append("fit of the deterministic part " + ", ".join(
            f"{_fmt(x, '.1f')} %" for x in fits))  # fmt: skip
    t = s.get("truth")
    key = "impulse" if name == "impulse_response.png" else "step"
    if t:
        parts.append(f"max |error| against the truth {_fmt(t[f'{key}_max_error'])}")
        if key == "impulse":
            parts.append(f"{100 * t['impulse_within_2sigma']:.0f} % of the g_k within 2σ of the "
                         "true ones")  # fmt: skip
    elif key == "step":
        parts.append("true plant unknown")
    for alg, m in s.get("models", {}).items():
        if key == "step":
            parts.append(f"max |ŝ_k − s_k({alg})| = {_fmt(m['step_max_difference'])}")
    return "; ".join(parts)


def _cl_subspace(
    record: LoopBlocks | CsvRecord, settings: ReportSettings
) -> tuple[ClSubspaceResult, dict[str, Any]]:
    """cl-subspace on the record's samples (r, u, y of its blocks, held whole: a batch method)
    as ``clid identify --algorithm cl-subspace --json`` computes it
    (:func:`clid_ros.core.clsubspace.cl_subspace_summary`); its warnings on stderr."""
    import numpy as np

    from ..core.clsubspace import cl_subspace_summary

    blocks = list(record.blocks())
    r, u, y = (np.concatenate([getattr(b, k) for b in blocks]) for k in ("r", "u", "y"))
    del blocks
    res, summary = cl_subspace_summary(r, u, y, settings.rows, settings.cols)
    for w in res.warnings:
        print(f"clid report: warning: {w}", file=sys.stderr)
    return res, summary


def _iteration_page(
    designer: RecordRead,
    truth: PlantModel | None,
    sample_time: float,
    out: Path,
    settings: ReportSettings,
    objs: dict[str, Any],
    figs: dict[str, Figure],
) -> tuple[list[str], list[str], dict[str, Any]]:
    """The iteration page of a designer run: its figures and ``iteration.html`` written to
    ``out``; returns (files written, index.html's section, report.json's ``iteration``)."""
    from . import figures as f
    from . import iteration as it

    plant = None if truth is None else (truth.A, truth.B)
    rep = it.iteration_report(designer.record, plant, sample_time,
                              unreadable=designer.unreadable)  # fmt: skip
    objs["iteration"] = rep
    for name, draw in it.FIGURES.items():
        fig = draw(rep)
        f.save(fig, out / name, dpi=settings.dpi)
        figs[name] = fig
    it.write_page(out / "iteration.html", rep, list(it.FIGURES))
    summary = {"state": rep.state, "reason": rep.reason, "method": rep.method,
               "achieved_on": rep.achieved_on, "messages": designer.messages,
               "unreadable": designer.unreadable,
               "rows": [it.row_dict(r) for r in rep.rows]}  # fmt: skip
    return ["iteration.html", *it.FIGURES], [it.index_section(rep)], summary


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


# -- command line ------------------------------------------------------------------------------


#: the report's batch method beside the recursive ones (clid identify's name)
CL_SUBSPACE = "cl-subspace"


def parse_algorithms(text: str) -> list[str]:
    """``"cloe,afcloe"`` → ``["cloe", "afcloe"]`` (order kept, duplicates dropped); the
    recursive algorithms and :data:`CL_SUBSPACE`."""
    from ..cli import CliError
    from ..core.estimators import ALGORITHMS

    names: list[str] = []
    for part in text.split(","):
        name = part.strip().lower()
        if not name:
            continue
        if name not in ALGORITHMS and name != CL_SUBSPACE:
            raise CliError(
                f"--algorithm: unknown algorithm {name!r} (expected a comma-separated list "
                f"of {', '.join(ALGORITHMS)}, {CL_SUBSPACE})"
            )
        if name not in names:
            names.append(name)
    if not names:
        raise CliError(f"--algorithm: expected a comma-separated list of algorithms, got {text!r}")
    return names


def report_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """``clid report`` without the printing: resolve data, controller, orders and truth exactly
    as ``clid identify`` does (cli.cmd_identify), then :func:`make_report`."""
    from ..cli import (
        CliError,
        estimator_config,
        plant_has_integrator,
        prepare_input,
        warn_if_incomplete,
    )
    from ..core.scenarios import build, scenario_spec
    from .iteration import has_designer_record, read_designer_record

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out: {out} exists and is not a directory")
    algorithms = parse_algorithms(args.algorithm)
    cl_subspace = CL_SUBSPACE in algorithms
    rows, cols = getattr(args, "rows", None), getattr(args, "cols", None)
    if not cl_subspace and (rows is not None or cols is not None):
        raise CliError(f"--rows and --cols are for --algorithm …,{CL_SUBSPACE}")
    algorithms = [a for a in algorithms if a != CL_SUBSPACE]
    if not algorithms:
        raise CliError(f"--algorithm: {CL_SUBSPACE} is compared with a CLOE-family model in the "
                       f"report: give one too (e.g. afcloe,{CL_SUBSPACE})")  # fmt: skip
    src, rst, injection, defaults = prepare_input(args)
    assert rst is not None  # not controller_optional: a one-line error above when unknown
    from ..io.csvio import CsvSource

    record: LoopData | CsvRecord
    if isinstance(src, CsvSource):  # read block by block on each pass: never held whole
        record, meta = CsvRecord(src), {}
    else:  # a recording: paired once, in memory
        data, meta = src.load()
        warn_if_incomplete(meta, "report", args.file, len(data), "reporting on")
        record = data
    designer = None
    if meta and has_designer_record(meta):  # a second pass, only over a designer run
        designer = read_designer_record(args.file)
    configs = [
        estimator_config(argparse.Namespace(**{**vars(args), "algorithm": a}), defaults)
        for a in algorithms
    ]
    truth = build(args.scenario, injection=injection).truth if args.scenario else None
    desc = meta.get("controller_description") or {}
    setpoint = desc.get("setpoint")
    if setpoint is None and args.scenario:
        setpoint = scenario_spec(args.scenario, injection).get("setpoint", 0.0)
    settings = ReportSettings(
        injection=injection,
        two_pass=bool(args.two_pass),
        source=str(args.file),
        scenario=args.scenario,
        sample_time=meta.get("sample_time"),
        setpoint=setpoint,
        history=args.history,
        integrator=plant_has_integrator(args),
        cl_subspace=cl_subspace,
        rows=rows,
        cols=cols,
    )
    return make_report(record, rst, meta, truth, configs, out, settings, designer)


def format_summary(rep: dict[str, Any]) -> str:
    """What ``clid report`` prints: the verdict first, then the files and the comparison."""
    from .data import format_comparison

    res = rep["results"][0]
    lines = [
        rep["headline"],
        f"{rep['algorithms'][0]} on {rep['source']}: {res['samples']} samples; "
        f"report in {rep['index']}",
    ]
    width = max(len(n) for n in rep["files"])
    lines += [f"  {n:<{width}}  {desc}" for n, desc in rep["files"].items()]
    if "comparison" in rep.get("data", {}):
        lines.append(format_comparison(rep["data"]["comparison"]))
    return "\n".join(lines)


def cmd_report(args: argparse.Namespace) -> int:
    rep = report_from_args(args)
    print(format_summary(rep))
    return 0


def report_for_launch(args: argparse.Namespace, recording: Path, out_dir: Path) -> dict[str, Any]:
    """The report of a finished ``clid launch`` run, from its recording, with the launch's
    estimator settings (same as ``clid report RECORDING --algorithm A …``)."""
    ns = argparse.Namespace(**vars(args))
    ns.file = str(recording)
    ns.out = str(out_dir)
    for key in ("R", "S", "T"):
        setattr(ns, key, None)
    ns.two_pass = False
    return report_from_args(ns)


def register(sub: Any, handlers: dict[str, Any]) -> None:
    from ..cli import add_cl_subspace_args, add_controller_args, add_model_args

    p = sub.add_parser(
        "report",
        help="write figures and an index.html of an identification (one or several algorithms)",
    )
    p.add_argument("file", help="CSV (t,r,u,y[,ru]) or MCAP recording")
    p.add_argument(
        "--algorithm",
        default="afcloe",
        help="comma-separated algorithms (rls, cloe, fcloe, afcloe, xcloe, and cl-subspace: "
        "the closed-loop subspace impulse/step coefficients, never the primary one); the first "
        "recursive one is the primary one (default afcloe)",
    )
    add_model_args(p, with_algorithm=False)
    add_cl_subspace_args(p)
    add_controller_args(p)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    handlers["report"] = cmd_report
