"""Draw the report's figures from :mod:`clid_ros.report.data` (matplotlib, no display).

Object-oriented matplotlib only: a :class:`matplotlib.figure.Figure` with its own
:class:`~matplotlib.backends.backend_agg.FigureCanvasAgg`, never pyplot, so there is no global
state and no display is needed. Every plotted series carries a ``gid`` (``theta:a1``,
``signal:y``, ``model:Syp`` …) so that tests read the plotted data back from the figure objects
(:func:`lines_by_gid`) and compare it with what :mod:`~clid_ros.report.data` computed.

Figures follow the seeds: ITCLI's signal plots and step-response comparison (Rivera,
000_fd42851cc57276d6.txt, "ITCLI"), CLID's RN(i) bars, pole map and ν-gap (Landau,
001_d05c7d16d2c69aac.txt, "Validation of Models Identified in Closed Loop"), ITCLI's power spectra
and additive error (000_fd42851cc57276d6.txt, "ITCLI").
"""

from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from . import data as d

PASS_COLOUR = "tab:green"
FAIL_COLOUR = "tab:red"


def _new(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


#: a new Figure with its own Agg canvas (for the figures of other report modules: .iteration)
new_figure = _new


def _verdict_colour(verdict: str) -> str:
    return PASS_COLOUR if verdict == "pass" else FAIL_COLOUR


def lines_by_gid(fig: Figure) -> dict[str, Line2D]:
    """Every line of ``fig`` that has a gid, by gid."""
    out = {}
    for ax in fig.axes:
        for line in ax.get_lines():
            gid = line.get_gid()
            if gid:
                out[gid] = line
    return out


#: noise-model parameters (X-CLOE's h) get a legend only when there are few of them
MAX_LEGEND_NOISE = 8


def parameters_figure(p: d.ParameterTrajectories) -> Figure:
    """θ̂(t) per parameter; the true value dashed in the same colour (001_d05c7d16d2c69aac.txt,
    "CLOE Algorithms"). X-CLOE's noise-model parameters h (up to deg S + … of them) go to a second
    panel."""
    plant = [i for i, n in enumerate(p.names) if not n.startswith("h")]
    noise = [i for i, n in enumerate(p.names) if n.startswith("h")]
    fig = _new(8.0, 6.5 if noise else 4.5)
    axes = fig.subplots(2, 1, sharex=True) if noise else [fig.add_subplot()]
    for ax, idx in zip(axes, (plant, noise), strict=False):
        for k, i in enumerate(idx):
            name = p.names[i]
            colour = f"C{k % 10}"
            label = f"{name} = {p.final[i]:.4f} ± {p.std[i]:.4f}"
            show = ax is axes[0] or len(idx) <= MAX_LEGEND_NOISE
            ax.plot(
                p.t,
                p.theta[:, i],
                color=colour,
                lw=1.2,
                gid=f"theta:{name}",
                label=label if show else None,
            )
            if name in p.truth:
                ax.axhline(
                    p.truth[name],
                    color=colour,
                    ls="--",
                    lw=0.9,
                    gid=f"truth:{name}",
                    label=f"{name} true = {p.truth[name]:g}",
                )
        ax.set_ylabel("estimate")
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize="small", ncol=2)
    axes[-1].set_xlabel("time [s]")
    truth = " (dashed: true values)" if p.truth else ""
    axes[0].set_title(f"Parameter estimates, {d.method_label(p.algorithm)}{truth}")
    if noise:
        axes[1].set_title(f"noise-model parameters h1 … h{len(noise)} (X-CLOE)")
    return fig


def signals_figure(s: d.LoopSignals) -> Figure:
    """ITCLI's signal plots (000_fd42851cc57276d6.txt, "ITCLI"): excitation, setpoint/reference,
    plant input, output."""
    fig = _new(8.0, 8.0)
    axes = fig.subplots(4, 1, sharex=True)
    where = "setpoint" if s.injection == "setpoint" else "controller output"
    axes[0].plot(s.t, s.excitation, drawstyle="steps-post", lw=0.9, gid="signal:x")
    axes[0].set_ylabel("x")
    axes[0].set_title(f"excitation x(t), added to the {where}")
    sp_label = "setpoint" if s.setpoint_known else "setpoint (unknown: taken as 0)"
    axes[1].plot(
        s.t, s.reference, drawstyle="steps-post", lw=0.9, gid="signal:r", label="reference r"
    )
    axes[1].plot(s.t, s.setpoint, color="k", ls="--", lw=0.9, gid="signal:setpoint", label=sp_label)
    axes[1].set_ylabel("r")
    axes[1].set_title("setpoint and reference")
    axes[1].legend(loc="upper right", fontsize="small")
    axes[2].plot(s.t, s.u, drawstyle="steps-post", lw=0.9, color="C2", gid="signal:u")
    axes[2].set_ylabel("u")
    axes[2].set_title("plant input u(t)")
    axes[3].plot(s.t, s.y, lw=0.9, color="C3", gid="signal:y", label="measured y")
    axes[3].plot(
        s.t,
        s.yhat,
        lw=0.9,
        color="k",
        alpha=0.7,
        gid="signal:yhat",
        label="model, closed-loop simulation ŷ",
    )
    axes[3].set_ylabel("y")
    axes[3].set_title("plant output y(t)")
    axes[3].legend(loc="upper right", fontsize="small")
    axes[3].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig


def uncorrelation_figure(u: d.Uncorrelation) -> Figure:
    """RN(i) bars with the ±2.17/√N band (001_d05c7d16d2c69aac.txt, "« Uncorrelation » Test"); RN(0)
    grey: it is not part of the test."""
    fig = _new(7.0, 4.0)
    ax = fig.add_subplot()
    colours = ["0.6"] + [
        _verdict_colour("pass" if abs(x) <= u.threshold else "fail") for x in u.rn[1:]
    ]
    ax.bar(u.lags, u.rn, color=colours, width=0.6, gid="rn")
    bounds = (("band", u.threshold, "k", "--", "±2.17/√N"),
              ("practical", u.practical, "0.5", ":", "±0.15 (practical)"))  # fmt: skip
    for sign in (1, -1):
        tag = "+" if sign > 0 else "-"
        for gid, level, colour, style, label in bounds:
            ax.axhline(sign * level, color=colour, ls=style, lw=1.0, gid=f"{gid}:{tag}",
                       label=label if sign > 0 else None)  # fmt: skip
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xticks(u.lags)
    ax.set_xlabel("lag i")
    ax.set_ylabel("RN(i)")
    ax.set_title(
        f"Uncorrelation test, {d.method_label(u.algorithm)}: |RN|max = {u.rn_max:.4f}, "
        f"bound {u.threshold:.4f} (N = {u.samples}): {u.verdict}",
        color=_verdict_colour(u.verdict),
        fontsize="medium",
    )
    lim = max(1.5 * u.practical, 1.2 * float(np.max(np.abs(u.rn[1:]), initial=0.0)))
    ax.set_ylim(-lim, max(lim, 1.05 * float(np.max(u.rn, initial=0.0))))
    ax.legend(loc="upper right", fontsize="small")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def poles_figure(p: d.PoleMap) -> Figure:
    """Pole map (001_d05c7d16d2c69aac.txt, "Poles map"): x computed poles of the simulated closed
    loop (model + controller), o identified poles of the true closed loop (from [r, y]), + the true
    plant's, unit circle."""
    fig = _new(6.0, 6.0)
    ax = fig.add_subplot()
    w = np.linspace(0.0, 2.0 * math.pi, 361)
    ax.plot(np.cos(w), np.sin(w), color="k", lw=0.8, gid="unit_circle")
    ax.plot(
        p.identified.real,
        p.identified.imag,
        "o",
        mfc="none",
        mec="C0",
        ms=10,
        mew=1.5,
        gid="identified",
        label="identified from [r, y] (o)",
    )
    for i, (alg, poles) in enumerate(p.computed.items()):
        primary = alg == p.primary
        ax.plot(
            poles.real,
            poles.imag,
            "x",
            color="C3" if primary else f"C{(i + 4) % 10}",
            ms=10 if primary else 7,
            mew=2.0 if primary else 1.0,
            gid=f"computed:{alg}",
            label=f"computed, {d.method_label(alg)} model (x)",
        )
    if p.truth is not None:
        ax.plot(
            p.truth.real,
            p.truth.imag,
            "+",
            color="k",
            ms=9,
            gid="truth",
            label="true plant + controller (+)",
        )
    ax.axhline(0.0, color="0.7", lw=0.5)
    ax.axvline(0.0, color="0.7", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    dist = "n/a" if not math.isfinite(p.pole_distance) else f"{p.pole_distance:.3f}"
    ax.set_title(
        f"Closed-loop poles: distance {dist} (≤ {p.threshold:g}): {p.verdict}",
        color=_verdict_colour(p.verdict),
        fontsize="medium",
    )
    ax.legend(loc="lower left", fontsize="x-small")
    ax.grid(True, alpha=0.3)
    return fig


SENS_TITLES = {
    "Syp": "|Syp| = |AS/P| (output sensitivity)",
    "Syr": "|Syr| = |BR/P| (complementary)",
    "Sup": "|Sup| = |AR/P| (input sensitivity)",
    "Syv": "|Syv| = |BS/P| (input-disturbance)",
    "Hyr": "|Hyr| = |BT/P| (reference to output)",
}


def sensitivity_figure(s: d.SensitivityCurves) -> Figure:
    """Bode magnitudes of the sensitivity functions (001_d05c7d16d2c69aac.txt "Notations"), model vs
    truth; the r → y panel adds the closed loop identified from data, on which the ν-gap is
    taken."""
    fig = _new(10.0, 10.0)
    axes = fig.subplots(3, 2, sharex=True).ravel()
    for ax, name in zip(axes, d.SENSITIVITY_NAMES, strict=False):
        ax.plot(
            s.freq,
            s.model[name],
            color="C3",
            lw=1.3,
            gid=f"model:{name}",
            label=f"{s.primary} model",
        )
        if s.reference is not None:
            ax.plot(
                s.freq,
                s.reference[name],
                color="k",
                ls="--",
                lw=1.0,
                gid=f"reference:{name}",
                label=s.reference_label,
            )
        if name == "Hyr" and s.identified_cl is not None:
            ax.plot(
                s.freq,
                s.identified_cl,
                color="C0",
                ls=":",
                lw=1.3,
                gid="identified_cl",
                label="identified from [r, y]",
            )
        ax.set_title(SENS_TITLES[name], fontsize="medium")
        ax.set_ylabel("dB")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="x-small")
    for ax in axes[len(d.SENSITIVITY_NAMES) :]:
        fig.delaxes(ax)
    for ax in axes[3:5]:
        ax.set_xlabel("normalised frequency f = ω/2π [cycles/sample]")
        ax.xaxis.set_tick_params(labelbottom=True)
    fig.suptitle(
        f"Sensitivity functions; Vinnicombe ν-gap (identified vs computed closed loop) "
        f"= {s.nu_gap:.4f}: {s.nu_gap_verdict}",
        color=_verdict_colour(s.nu_gap_verdict),
    )
    return fig


def step_figure(s: d.StepResponses) -> Figure:
    """Model step response comparison (000_fd42851cc57276d6.txt, "Model Step Response
    Comparison"): identified plants vs the true one."""
    fig = _new(7.0, 4.5)
    ax = fig.add_subplot()
    if s.truth is not None:
        ax.plot(
            s.t,
            s.truth,
            color="k",
            lw=2.0,
            drawstyle="steps-post",
            gid="step:truth",
            label="true plant",
        )
    for i, (alg, y) in enumerate(s.models.items()):
        primary = alg == s.primary
        ax.plot(
            s.t,
            y,
            lw=1.6 if primary else 1.0,
            ls="-" if primary else "--",
            color="C3" if primary else f"C{(i + 4) % 10}",
            drawstyle="steps-post",
            gid=f"step:{alg}",
            label=f"{d.method_label(alg)} model",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("y")
    ax.set_title("Open-loop step response of the identified plant")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower right", fontsize="small")
    return fig


def _hz_axis(ax: Axes, sample_time: float) -> None:
    """A top x axis in Hz for a bottom axis in rad/sample (``Hz = ω / (2π T)``)."""
    k = 1.0 / (2.0 * math.pi * sample_time)

    def to_hz(w: Any) -> Any:
        return np.asarray(w, dtype=float) * k

    def to_w(hz: Any) -> Any:
        return np.asarray(hz, dtype=float) / k

    top = ax.secondary_xaxis("top", functions=(to_hz, to_w))
    top.set_xlabel(f"frequency [Hz] (T = {sample_time:g} s)", fontsize="small")


def _db_power(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(np.asarray(x, dtype=float))


def _db_mag(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return 20.0 * np.log10(np.asarray(x, dtype=float))


def _notes(ax: Axes, notes: tuple[str, ...] | list[str]) -> None:
    if notes:
        text = "\n".join(textwrap.fill(n, 110) for n in notes)
        ax.text(0.01, 0.02, text, transform=ax.transAxes, fontsize="x-small",
                va="bottom", ha="left",
                bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"})  # fmt: skip


RESIDUAL_COLOURS = ("C3", "C0", "C2", "C4", "C1", "C6", "C8", "C9")


def spectra_figure(p: d.PowerSpectra) -> Figure:
    """ITCLI's "Power Spectrum" panel (000_fd42851cc57276d6.txt, "ITCLI"): Φu of the plant input
    and Φε of each model's residual, 10 log10 Φ [dB], ω from 0 to π (Nyquist)."""
    fig = _new(8.0, 5.4)
    ax = fig.add_subplot()
    spectra = [("u", "plant input u", p.input, "k", 1.6)]
    spectra += [(f"eps:{alg}", f"residual ε = y − ŷ, {d.method_label(alg)}", s,
                 RESIDUAL_COLOURS[i % len(RESIDUAL_COLOURS)], 1.3 if i == 0 else 0.9)
                for i, (alg, s) in enumerate(p.residuals.items())]  # fmt: skip
    for gid, label, spec, colour, lw in spectra:
        if spec.w.size:
            ax.plot(spec.w, _db_power(spec.density), color=colour, lw=lw, gid=f"psd:{gid}",
                    label=label)  # fmt: skip
    ax.set_xlim(0.0, math.pi)
    ax.set_xlabel("ω [rad/sample] (π: Nyquist)")
    ax.set_ylabel("10 log10 Φ(ω) [dB];  var = (1/2π) ∫ Φ dω")
    seg = p.input.segment
    ax.set_title(
        f"Power spectra over the validation window ({p.window} samples; Welch, Hann {seg}, "
        f"50 % overlap)",
        fontsize="medium",
    )
    _hz_axis(ax, p.sample_time)
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        fig.legend(loc="outside lower center", ncol=2, fontsize="small")
    _notes(ax, p.notes)
    return fig


def additive_error_figure(a: d.AdditiveErrors) -> Figure:
    """ITCLI's "Additive Error" panel (000_fd42851cc57276d6.txt, "ITCLI"), one row per model:
    |p − p̂| [dB] with its CLOE weighting |Syp||ÂT/P̂||p − p̂| and 2σ of p̂ (left axis), |Ŝyp|
    (and the true loop's |Syp|) [dB] on the right axis (001_d05c7d16d2c69aac.txt, "Properties of
    the Estimated Model (1)/(2)")."""
    algs = list(a.syp)
    fig = _new(9.0, 1.0 + 2.8 * len(algs))
    axes = fig.subplots(len(algs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, alg in zip(axes, algs, strict=True):
        if alg in a.error:
            ax.plot(a.w, _db_mag(a.error[alg]), color="C3", lw=1.4, gid=f"additive:{alg}",
                    label="|p − p̂|")  # fmt: skip
            ax.plot(a.w, _db_mag(a.weighted[alg]), color="C1", lw=1.0, ls="-.",
                    gid=f"weighted:{alg}",
                    label="|Syp| |ÂT/P̂| |p − p̂| (CLOE weighting)")  # fmt: skip
        ax.plot(a.w, _db_mag(a.two_sigma[alg]), color="C0", lw=1.0, ls=":",
                gid=f"sigma:{alg}", label="2σ of p̂ (parameter covariance)")  # fmt: skip
        ax.set_ylabel("model error [dB]")
        twin = ax.twinx()
        twin.plot(a.w, _db_mag(a.syp[alg]), color="k", lw=1.2, gid=f"syp:{alg}",
                  label="|Ŝyp| = |ÂS/P̂| with the model (right axis)")  # fmt: skip
        if a.syp_true is not None:
            twin.plot(a.w, _db_mag(a.syp_true), color="0.5", lw=0.9, ls="--", gid=f"syp_true:{alg}",
                      label="|Syp| with the true plant (right axis)")  # fmt: skip
        twin.set_ylabel("|Syp| [dB]")
        ax.set_title(f"{d.method_label(alg)} model: modulus margin ΔM = 1/max|Ŝyp| = "
                     f"{a.modulus_margin[alg]:.3f}", fontsize="medium")  # fmt: skip
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    h2, l2 = fig.axes[-1].get_legend_handles_labels()  # the last twin axis
    fig.legend(handles + h2, labels + l2, loc="outside lower center", ncol=3, fontsize="small")
    axes[-1].set_xlim(0.0, math.pi)
    axes[-1].set_xlabel("ω [rad/sample] (π: Nyquist)")
    _hz_axis(axes[0], a.sample_time)
    title = "Additive error and output sensitivity: where |Syp| is large the model must be right"
    notes = [textwrap.fill(n, 100) for n in a.notes]
    fig.suptitle("\n".join([title, *notes]), fontsize="medium")
    return fig


def _cl_subspace_figure(c: d.ClSubspaceCoefficients, which: str) -> Figure:
    """``which`` = "impulse" (g_k) or "step" (s_k): the cl-subspace coefficients with the
    ± 2σ band (fill_between), the true ones, each CLOE-family model's; one subplot per
    output/input pair (004_58c3dc5b85f23eba.txt, §3 eq. 39, figure 5)."""
    est, std = (c.impulse, c.impulse_std) if which == "impulse" else (c.step, c.step_std)
    true = c.truth_impulse if which == "impulse" else c.truth_step
    models = c.model_impulse if which == "impulse" else c.model_step
    m, q = est.shape[1], est.shape[2]
    fig = _new(7.5 if m * q == 1 else 4.2 * q, 1.4 + 3.2 * m)
    axes = fig.subplots(m, q, sharex=True, squeeze=False)
    sym = "g" if which == "impulse" else "s"
    for a in range(m):
        for b in range(q):
            ax = axes[a, b]
            pair = "" if m == q == 1 else f"y{a + 1}/u{b + 1}"
            tag = f":{pair}" if pair else ""
            lo, hi = est[:, a, b] - 2.0 * std[:, a, b], est[:, a, b] + 2.0 * std[:, a, b]
            ax.fill_between(c.k, lo, hi, color="C0", alpha=0.25, lw=0, gid=f"band:{which}{tag}",
                            label="± 2σ (standard errors)")  # fmt: skip
            ax.plot(c.k, est[:, a, b], color="C0", lw=1.4, marker="o", ms=2.5,
                    gid=f"clsub:{which}{tag}", label=f"cl-subspace {sym}_k")  # fmt: skip
            if true is not None:
                ax.plot(c.k, true[:, a, b], color="k", lw=1.6, ls="--",
                        gid=f"truth:{which}{tag}", label=f"true {sym}_k")  # fmt: skip
            for i, (alg, v) in enumerate(models.items()):
                ax.plot(c.k, v, color=f"C{(i + 3) % 10}", lw=1.0, ls="-.",
                        gid=f"model:{which}:{alg}",
                        label=f"{d.method_label(alg)} model B̂/Â")  # fmt: skip
            ax.axhline(0.0, color="0.6", lw=0.6)
            ax.set_ylabel(f"{sym}_k {pair}".strip())
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel(f"k [samples] (t = k·T, T = {c.sample_time:g} s)")
    for ax in axes.flat:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    what = "Impulse response g_k" if which == "impulse" else "Step response s_k"
    fig.suptitle(f"{what} from closed-loop data, no controller used\n(cl-subspace, seed 004; "
                 f"rows {c.k.size})", fontsize="medium")  # fmt: skip
    fig.legend(*axes[0, 0].get_legend_handles_labels(), loc="outside lower center", ncol=2,
               fontsize="small")  # fmt: skip
    return fig


def cl_impulse_figure(c: d.ClSubspaceCoefficients) -> Figure:
    """``impulse_response.png``: g_k ± 2σ vs the true g_k and the CLOE models' (seed 004)."""
    return _cl_subspace_figure(c, "impulse")


def cl_step_figure(c: d.ClSubspaceCoefficients) -> Figure:
    """``step_response.png``: s_k ± 2σ vs the true s_k and the CLOE models' (seed 004)."""
    return _cl_subspace_figure(c, "step")


#: file name -> (figure builder, one line on what it shows)
FIGURE_FILES = {
    "parameters": "parameters.png",
    "signals": "signals.png",
    "uncorrelation": "uncorrelation.png",
    "poles": "poles.png",
    "sensitivity": "sensitivity.png",
    "step": "step.png",
    "spectra": "spectra.png",
    "additive_error": "additive_error.png",
    "cl_impulse": "impulse_response.png",
    "cl_step": "step_response.png",
}


def save(fig: Figure, path: Path, dpi: int = 100) -> None:
    fig.savefig(path, dpi=dpi)
