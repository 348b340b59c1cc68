"""Reproduction of seed 004 (Kadali & Huang, 004_58c3dc5b85f23eba.txt) with
``clid_ros.core.clsubspace.identify_cl_subspace`` on the scenarios of ``clid_ros.core.mimo``.

Parts (sub-commands; none: all of them, in this order):

* ``siso`` — §5.1 univariate system (``seed004-siso``, i = 30, j = 2000), ``--seeds`` (50)
  noise realisations: per coefficient the truth, the mean error (bias), the Monte-Carlo spread and
  the mean reported standard error of ``g_k`` and of ``l_k / l_0``; seed 0's figure 5 (identified
  vs true impulse coefficients, ± 2σ̂) as ``siso_impulse.png`` under ``--plots DIR``.
* ``column`` — §5.2 2 × 2 column (``seed004-column``, i = 50, j = 2500), 10 seeds: per pair the
  max |ĝ_k − g_k| relative to the pair's peak |g_k|; seed figure 8 as ``column_impulse.png``.
* ``tank`` — §6 level tank (``seed004-tank``, i = 200, j = 1500, 10 seeds; and a longer record,
  j = 6000, 5 seeds): the closed-loop step coefficients against the open-loop step test of the
  same simulated tank (``mimo.tank_step_test``, du = ±2.5) and against the linearisation
  (``tank_step.png``).
* ``noise-free`` — σ = 0 loops (§5.1 at j = 2000 and 20000, the column at j = 5000): max
  |ĝ_k − g_k|, goal 1e-6.
* ``peers`` — on the same r/u/y (§5.1, 20 seeds; the tank, 20 seeds): cl-subspace, the project's
  recursive CLOE with the controller known (``clid_ros.core.estimators.identify``) and SIPPY's
  open-loop N4SID, MOESP and CVA (``sippy_unipi``, benchmark-only:
  ``.venv/bin/pip install -r benchmarks/requirements-peers.txt``): bias (the mean estimate's
  error) and spread of the impulse (and step) coefficients, median time per fit.
* ``dmc`` — the column's DMC with the identified dynamic matrix
  (``benchmarks/dmc_identified.py``'s ``iae_table(identified=…)``): IAE ratio to the DMC with the
  true model, goal within 10 %, with identification data from the loop under the DMC with the
  true model and with the model 50 % off (gains and time constants × 1.5 and × 0.5).

Conventions (clsubspace vs mimo): clsubspace needs ``N ≥ 2(i + 1) + j − 1`` samples, so every
loop is simulated with ``samples = 2 i + j + 1``; its ``impulse[k−1]`` is ``g_k``
(``plant.impulse(i + 1)[k]``), its ``feedthrough`` is ``g_0``, its ``step[k−1]`` is ``s_k``;
its noise model is normalised to ``l_0 = I``, mimo's ``noise_impulse`` has ``l_0 = Dw``, so
``l_k / l_0`` is compared.

    nice -n 10 .venv/bin/python benchmarks/seed004_reproduction.py                 # all (~4 min)
    nice -n 10 .venv/bin/python benchmarks/seed004_reproduction.py --smoke         # a few seeds
    nice -n 10 .venv/bin/python benchmarks/seed004_reproduction.py siso --plots /tmp/s004
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clid_ros.core import mimo
from clid_ros.core.blas import one_thread
from clid_ros.core.clsubspace import ClSubspaceResult, identify_cl_subspace
from clid_ros.core.estimators import EstimatorConfig, identify

PARTS = ("siso", "column", "tank", "noise-free", "peers", "dmc")
SISO_I, SISO_J = 30, 2000
COLUMN_I, COLUMN_J = 50, 2500
TANK_I, TANK_J, TANK_J_LONG = 200, 1500, 6000
TANK_DU = 2.5


def samples(i: int, j: int) -> int:
    """clsubspace's ``2 (i + 1) + j − 1`` (mimo's default is ``2 i + j − 1``)."""
    return 2 * i + j + 1


_CACHE: dict[tuple[Any, ...], Any] = {}


def cached(key: tuple[Any, ...], make: Callable[[], Any]) -> Any:
    if key not in _CACHE:
        _CACHE[key] = make()
    return _CACHE[key]


def siso_loop(seed: int, j: int = SISO_J, sigma: float = 0.1) -> mimo.MimoLoop:
    return cached(("siso", seed, j, sigma), lambda: mimo.seed004_siso(
        seed, rows=SISO_I, cols=j, samples=samples(SISO_I, j), sigma=sigma))  # fmt: skip


def column_loop(seed: int, j: int = COLUMN_J, sigma: float = 0.1) -> mimo.MimoLoop:
    return cached(("column", seed, j, sigma), lambda: mimo.seed004_column(
        seed, rows=COLUMN_I, cols=j, samples=samples(COLUMN_I, j), sigma=sigma))  # fmt: skip


def tank_loop(seed: int, j: int = TANK_J) -> mimo.MimoLoop:
    return cached(("tank", seed, j), lambda: mimo.seed004_tank(
        seed, rows=TANK_I, cols=j, samples=samples(TANK_I, j)))  # fmt: skip


def cl_identify(lp: mimo.MimoLoop, i: int, j: int) -> ClSubspaceResult:
    return identify_cl_subspace(lp.r, lp.u, lp.y, i, j)


def g_of(res: ClSubspaceResult) -> np.ndarray:
    """``g_0 … g_i`` (``(i + 1, m, l)``) of a cl-subspace result."""
    return np.concatenate([res.feedthrough[None], res.impulse])


def g_std_of(res: ClSubspaceResult) -> np.ndarray:
    return np.concatenate([res.feedthrough_std[None], res.impulse_std])


def savefig(fig: Any, plots: Path | None, name: str) -> None:
    if plots is None:
        return
    plots.mkdir(parents=True, exist_ok=True)
    path = plots / name
    fig.savefig(path, dpi=80)
    print(f"  figure: {path} ({path.stat().st_size / 1024:.0f} kB)")


def pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------------------------------------
# part 1: §5.1


def part_siso(seeds: int, plots: Path | None) -> None:
    i, j = SISO_I, SISO_J
    plant = mimo.seed004_siso_plant()
    g = plant.impulse(i + 1)[:, 0, 0]  # g_0 … g_i
    nl = plant.noise_impulse(i)[:, 0, 0]
    lt = nl / nl[0]  # l_k / l_0, k = 0 … i−1
    t0 = time.perf_counter()
    G, GS, L, LS = [], [], [], []
    for s in range(seeds):
        res = cl_identify(siso_loop(s), i, j)
        G.append(g_of(res)[:, 0, 0])
        GS.append(g_std_of(res)[:, 0, 0])
        L.append(res.noise_impulse[:, 0, 0])
        LS.append(res.noise_std[:, 0, 0])
    G_, GS_, L_, LS_ = (np.array(x) for x in (G, GS, L, LS))
    wall = time.perf_counter() - t0
    print(
        f"\n== part 1: seed 004 §5.1 univariate system (seed004-siso), i = {i}, j = {j}, "
        f"N = {samples(i, j)}, sigma = 0.1, {seeds} seeds ({wall:.1f} s with the simulation)"
    )
    print("   bias = mean(est) - true; MC sd = spread of the estimates over the seeds; se = mean "
          "reported std")  # fmt: skip
    hdr = f"{'k':>3} | {'g_k':>8} {'bias':>8} {'MC sd':>7} {'se':>7} {'se/MC':>5} |"
    print(hdr + f" {'l_k/l_0':>8} {'bias':>8} {'MC sd':>7} {'se':>7} {'se/MC':>5}")
    shown = [*range(0, 11), 15, 20, 25, 30]
    for k in shown:
        eg = G_[:, k] - g[k]
        mc = float(np.std(G_[:, k], ddof=1))
        se = float(np.mean(GS_[:, k]))
        row = f"{k:>3} | {g[k]:8.4f} {np.mean(eg):8.4f} {mc:7.4f} {se:7.4f} {se / mc:5.2f} |"
        if k < i and k >= 1:
            el = L_[:, k] - lt[k]
            mcl = float(np.std(L_[:, k], ddof=1))
            sel = float(np.mean(LS_[:, k]))
            row += f" {lt[k]:8.4f} {np.mean(el):8.4f} {mcl:7.4f} {sel:7.4f} {sel / mcl:5.2f}"
        elif k == 0:
            row += f" {1.0:8.4f} {'(l_0 = 1 by definition)':>38}"
        print(row)
    bias_g = np.abs(G_.mean(0) - g)
    mc_g = G_.std(0, ddof=1)
    ratio_g = GS_.mean(0) / mc_g
    bias_l = np.abs(L_[:, 1:].mean(0) - lt[1:])
    mc_l = L_[:, 1:].std(0, ddof=1)
    ratio_l = LS_[:, 1:].mean(0) / mc_l
    print(f"   all k = 0..{i}: max |bias g| {bias_g.max():.4f} (max |bias|/(MC sd/sqrt(seeds)) "
          f"{np.max(bias_g / (mc_g / math.sqrt(seeds))):.2f}), MC sd {mc_g.min():.4f}-"
          f"{mc_g.max():.4f}, se/MC {ratio_g.min():.2f}-{ratio_g.max():.2f} (median "
          f"{np.median(ratio_g):.2f}); peak |g_k| {np.abs(g).max():.4f}")  # fmt: skip
    print(f"   all k = 1..{i - 1}: max |bias l| {bias_l.max():.4f} (max |bias|/(MC sd/sqrt(seeds)) "
          f"{np.max(bias_l / (mc_l / math.sqrt(seeds))):.2f}), MC sd {mc_l.min():.4f}-"
          f"{mc_l.max():.4f}, se/MC {ratio_l.min():.2f}-{ratio_l.max():.2f} (median "
          f"{np.median(ratio_l):.2f})")  # fmt: skip
    if plots is not None:
        plt = pyplot()
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
        k = np.arange(i + 1)
        axes[0].errorbar(k, G_[0], yerr=2 * GS_[0], fmt="o", ms=3, capsize=2,
                         label="identified (seed 0) ± 2σ̂")  # fmt: skip
        axes[0].plot(k, g, "k-", lw=1, label="true")
        axes[0].set(title="§5.1 impulse response g_k (seed fig. 5)", xlabel="k")
        axes[0].legend(fontsize=8)
        kl = np.arange(i)
        axes[1].errorbar(kl, L_[0], yerr=2 * LS_[0], fmt="o", ms=3, capsize=2,
                         label="identified (seed 0) ± 2σ̂")  # fmt: skip
        axes[1].plot(kl, lt, "k-", lw=1, label="true")
        axes[1].set(title="noise model l_k / l_0", xlabel="k")
        axes[1].legend(fontsize=8)
        fig.tight_layout()
        savefig(fig, plots, "siso_impulse.png")
        plt.close(fig)


# ---------------------------------------------------------------------------------------------
# part 2: §5.2


def column_results(seeds: int) -> list[ClSubspaceResult]:
    def one(s: int) -> ClSubspaceResult:
        return cached(("column-res", s), lambda: cl_identify(column_loop(s), COLUMN_I, COLUMN_J))

    return [one(s) for s in range(seeds)]


def part_column(seeds: int, plots: Path | None) -> None:
    i, j = COLUMN_I, COLUMN_J
    plant = mimo.seed004_column_plant()
    g = plant.impulse(i + 1)  # g_0 … g_i, (i+1, 2, 2)
    s_true = plant.step(i + 1)
    t0 = time.perf_counter()
    res = column_results(seeds)
    wall = time.perf_counter() - t0
    G = np.array([g_of(r) for r in res])
    S = np.array([np.concatenate([r.feedthrough[None], r.step]) for r in res])
    print(
        f"\n== part 2: seed 004 §5.2 2x2 column (seed004-column) under the DMC, i = {i}, "
        f"j = {j}, N = {samples(i, j)}, {seeds} seeds ({wall:.1f} s)"
    )
    print(f"{'pair':>6} {'peak|g|':>8} {'max|err|/peak: mean':>20} {'worst':>7} {'bias/peak':>10}"
          f" {'|s_i| true':>10} {'max|s err|/|s_i|':>17}")  # fmt: skip
    for a in range(2):
        for b in range(2):
            peak = float(np.abs(g[:, a, b]).max())
            rel = np.abs(G[:, :, a, b] - g[:, a, b]).max(axis=1) / peak
            bias = float(np.abs(G[:, :, a, b].mean(0) - g[:, a, b]).max()) / peak
            sf = abs(float(s_true[-1, a, b]))
            srel = np.abs(S[:, :, a, b] - s_true[:, a, b]).max(axis=1) / sf
            print(f"{f'y{a + 1}/u{b + 1}':>6} {peak:8.4f} {rel.mean():20.3f} {rel.max():7.3f} "
                  f"{bias:10.3f} {sf:10.3f} {srel.mean():17.3f}")  # fmt: skip
    print(f"   warnings (seed 0): {res[0].warnings or 'none'}; condition of L^I_c "
          f"{res[0].condition:.3g}")  # fmt: skip
    if plots is not None:
        plt = pyplot()
        fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True)
        k = np.arange(i + 1)
        sd = g_std_of(res[0])
        for a in range(2):
            for b in range(2):
                ax = axes[a, b]
                ax.errorbar(k, G[0, :, a, b], yerr=2 * sd[:, a, b], fmt="o", ms=2.5,
                            capsize=1.5, label="identified (seed 0) ± 2σ̂")  # fmt: skip
                ax.plot(k, g[:, a, b], "k-", lw=1, label="true")
                ax.set_title(f"g_k  y{a + 1}/u{b + 1}", fontsize=9)
        axes[1, 0].set_xlabel("k (T = 2)")
        axes[1, 1].set_xlabel("k (T = 2)")
        axes[0, 0].legend(fontsize=7)
        fig.suptitle("§5.2 column: impulse responses (seed fig. 8)", fontsize=10)
        fig.tight_layout()
        savefig(fig, plots, "column_impulse.png")
        plt.close(fig)


# ---------------------------------------------------------------------------------------------
# part 3: §6


def part_tank(seeds: int, seeds_long: int, plots: Path | None) -> None:
    i = TANK_I
    lin = mimo.tank_linear_plant().step(i + 1)[:, 0, 0]  # s_0 … s_i
    up = mimo.tank_step_test(i + 1, TANK_DU)
    down = mimo.tank_step_test(i + 1, -TANK_DU)
    both = 0.5 * (up + down)
    t0 = time.perf_counter()
    runs = {}
    for j, n in ((TANK_J, seeds), (TANK_J_LONG, seeds_long)):
        est, sd = [], []
        for s in range(n):
            res = cached(("tank-res", s, j), lambda s=s, j=j: cl_identify(tank_loop(s, j), i, j))
            est.append(np.concatenate([[0.0], res.step[:, 0, 0]]))
            sd.append(np.concatenate([[0.0], res.step_std[:, 0, 0]]))
        runs[j] = (np.array(est), np.array(sd), tank_loop(0, j), res)
    wall = time.perf_counter() - t0
    p = mimo.TankParams()
    print(
        f"\n== part 3: seed 004 §6 level tank (seed004-tank, simulated), i = {i}; linearised at "
        f"h0 = {p.h0}: u0 = {p.u0:g}, K = {p.gain:g}, tau = {p.tau:g} s ({wall:.1f} s)"
    )
    print(f"   open-loop step test of the same tank (noise-free): du = +{TANK_DU} and -{TANK_DU};"
          f" closed loop: j = {TANK_J} ({seeds} seeds) and j = {TANK_J_LONG} ({seeds_long} "
          "seeds); mean ± MC sd over the seeds, seed 0 ± se, se/MC: mean reported std / MC "
          "sd")  # fmt: skip
    E, SD = runs[TANK_J][0], runs[TANK_J][1]
    EL, SDL = runs[TANK_J_LONG][0], runs[TANK_J_LONG][1]
    print(
        f"{'k':>4} {'linear':>7} {'test+':>7} {'test-':>7} {'mean±':>7} | "
        f"{f'j={TANK_J} mean ± sd':>17} {'seed 0 ± se':>16} {'se/MC':>5} | "
        f"{f'j={TANK_J_LONG} mean ± sd':>17} {'se/MC':>5}"
    )
    for k in (1, 5, 10, 20, 40, 60, 80, 100, 120, 160, 200):
        print(f"{k:>4} {lin[k]:7.4f} {up[k]:7.4f} {down[k]:7.4f} {both[k]:7.4f} | "
              f"{E[:, k].mean():8.4f} ±{E[:, k].std(ddof=1):7.4f} {E[0, k]:7.4f} ±{SD[0, k]:7.4f}"
              f" {SD[:, k].mean() / E[:, k].std(ddof=1):5.2f} | {EL[:, k].mean():8.4f} "
              f"±{EL[:, k].std(ddof=1):7.4f} "
              f"{SDL[:, k].mean() / EL[:, k].std(ddof=1):5.2f}")  # fmt: skip
    print("   errors over k = 1..200 (per seed, then mean over seeds; 'of mean': the mean "
          "estimate's):")  # fmt: skip
    print(f"{'record':>10} {'vs':>14} {'max|err|':>9} {'rms err':>8} {'of mean: max':>13} "
          f"{'rms':>7}")  # fmt: skip
    for j in (TANK_J, TANK_J_LONG):
        est = runs[j][0]
        for name, ref in (("step test +", up), ("step test ±", both), ("linearisation", lin)):
            e = est[:, 1:] - ref[1:]
            em = est.mean(0)[1:] - ref[1:]
            print(f"{f'j={j}':>10} {name:>14} {np.abs(e).max(1).mean():9.4f} "
                  f"{np.sqrt((e**2).mean(1)).mean():8.4f} {np.abs(em).max():13.4f} "
                  f"{np.sqrt((em**2).mean()):7.4f}")  # fmt: skip
    print(f"   step test vs linearisation: max |test+ - linear| {np.abs(up - lin).max():.4f}, "
          f"max |test- - linear| {np.abs(down - lin).max():.4f}, max |mean - linear| "
          f"{np.abs(both - lin).max():.4f}")  # fmt: skip
    w = runs[TANK_J][3].warnings
    print(f"   warnings (j = {TANK_J}): {w or 'none'}")
    for j in (TANK_J, TANK_J_LONG):
        sd = runs[j][1][:, 1:]
        print(f"   j = {j}: reported step std exactly 0 for "
              f"{int(np.sum(sd == 0.0))} of {sd.size} coefficients")  # fmt: skip
    if plots is not None:
        plt = pyplot()
        fig, ax = plt.subplots(figsize=(6.5, 3.6))
        k = np.arange(i + 1)
        ax.fill_between(k, E[0] - 2 * SD[0], E[0] + 2 * SD[0], alpha=0.25,
                        label=f"closed loop j={TANK_J}, seed 0 ± 2σ̂")  # fmt: skip
        ax.plot(k, E[0], lw=1)
        ax.plot(k, EL.mean(0), lw=1, label=f"closed loop j={TANK_J_LONG}, mean of {seeds_long}")
        ax.plot(k, up, "k-", lw=1.2, label=f"open-loop step test du=+{TANK_DU}")
        ax.plot(k, lin, "k--", lw=1, label="linearisation")
        ax.set(title="§6 tank: step coefficients s_k", xlabel="k (T = 1 s)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        savefig(fig, plots, "tank_step.png")
        plt.close(fig)


# ---------------------------------------------------------------------------------------------
# part 4: noise-free


def noise_free(j_siso: list[int], j_column: list[int]) -> list[tuple[str, int, float, float]]:
    """``(scenario, j, max |ĝ_k − g_k| over k = 0..i and pairs, max |ŝ_k − s_k|)``."""
    out = []
    for j in j_siso:
        res = cl_identify(siso_loop(0, j, sigma=0.0), SISO_I, j)
        g = mimo.seed004_siso_plant().impulse(SISO_I + 1)
        out.append(("seed004-siso", j, float(np.abs(g_of(res) - g).max()),
                    float(np.abs(res.step - np.cumsum(g, 0)[1:]).max())))  # fmt: skip
    for j in j_column:
        res = cl_identify(column_loop(0, j, sigma=0.0), COLUMN_I, j)
        g = mimo.seed004_column_plant().impulse(COLUMN_I + 1)
        out.append(("seed004-column", j, float(np.abs(g_of(res) - g).max()),
                    float(np.abs(res.step - np.cumsum(g, 0)[1:]).max())))  # fmt: skip
    return out


def part_noise_free(smoke: bool) -> None:
    t0 = time.perf_counter()
    rows = noise_free([SISO_J] if smoke else [SISO_J, 20000], [] if smoke else [5000])
    print(f"\n== part 4: noise-free closed loops (sigma = 0), goal max |g_k - true| <= 1e-6 "
          f"({time.perf_counter() - t0:.1f} s)")  # fmt: skip
    print(f"{'scenario':>15} {'i':>3} {'j':>6} {'max|g err| k=0..i':>18} {'max|s err|':>11} "
          f"{'goal':>5}")  # fmt: skip
    for name, j, eg, es in rows:
        i = SISO_I if name == "seed004-siso" else COLUMN_I
        print(f"{name:>15} {i:>3} {j:>6} {eg:18.2e} {es:11.2e} {'met' if eg <= 1e-6 else 'NOT':>5}")


# ---------------------------------------------------------------------------------------------
# part 5: peers


def sippy_fit(method: str, y: np.ndarray, u: np.ndarray, f: int, order: int, d_req: bool,
              n: int) -> np.ndarray:  # fmt: skip
    """SIPPY's ``g_0 … g_{n−1}`` (``g_0 = D``, ``g_k = C A^{k−1} B``)."""
    from sippy_unipi import system_identification

    with contextlib.redirect_stdout(io.StringIO()), one_thread():
        m = system_identification(y[None, :], u[None, :], method, SS_f=f, SS_fixed_order=order,
                                  SS_D_required=d_req)  # fmt: skip
    A, B, C, D = (np.atleast_2d(np.asarray(getattr(m, k), float)) for k in "ABCD")
    g = np.zeros(n)
    g[0] = float(D[0, 0])
    x = B
    for k in range(1, n):
        g[k] = float((C @ x)[0, 0])
        x = A @ x
    return g


def cl_fit(r: np.ndarray, u: np.ndarray, y: np.ndarray, i: int, j: int) -> np.ndarray:
    """cl-subspace's ``g_0 … g_i`` (SISO)."""
    return g_of(identify_cl_subspace(r, u, y, i, j))[:, 0, 0]


def cloe_fit(y: np.ndarray, r: np.ndarray, pid: Any, na: int, nb: int, n: int) -> np.ndarray:
    """The recursive CLOE (controller known), one pass, decreasing gain: ``g_0 … g_{n−1}`` of
    ``B/A`` (``b_0 = 0``)."""
    est, _ = identify(EstimatorConfig("cloe", na=na, nb=nb, d=0), pid.to_rst(), y, r)
    m = est.model()
    imp = np.zeros(n)
    imp[0] = 1.0
    return np.asarray(lfilter(m.B, m.A, imp), float)


def peer_table(title: str, truth: np.ndarray, fits: dict[str, tuple[list[np.ndarray],
               list[float]]], note: str, start: int) -> None:  # fmt: skip
    """Bias (mean estimate − truth) and spread (sd over seeds) of ``g_k``, ``k ≥ start``, and of
    ``s_k``; median time."""
    kk = slice(start, None)
    peak = float(np.abs(truth).max())
    st = np.cumsum(truth)
    print(f"\n   {title}; {note}")
    print(
        f"{'method':>22} {'g: max|bias|':>13} {'rms bias':>9} {'max sd':>8} {'rms sd':>8} "
        f"{'/peak':>6} {'s: max|bias|':>13} {'max sd':>8} {'g_0 bias':>9} {'ms/fit':>8}"
    )
    for name, (gs, ts) in fits.items():
        G = np.array(gs)
        bias = G.mean(0) - truth
        sd = G.std(0, ddof=1) if len(gs) > 1 else np.zeros_like(truth)
        S = np.cumsum(G, axis=1)
        sbias = S.mean(0) - st
        ssd = S.std(0, ddof=1) if len(gs) > 1 else np.zeros_like(truth)
        b, s = bias[kk], sd[kk]
        print(f"{name:>22} {np.abs(b).max():13.4f} {np.sqrt((b**2).mean()):9.4f} "
              f"{s.max():8.4f} {np.sqrt((s**2).mean()):8.4f} {np.abs(b).max() / peak:6.2f} "
              f"{np.abs(sbias[kk]).max():13.4f} {ssd[kk].max():8.4f} {bias[0]:9.4f} "
              f"{1e3 * statistics.median(ts):8.1f}")  # fmt: skip


def timed(fn: Callable[[], Any]) -> tuple[Any, float]:
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def part_peers(seeds: int) -> None:
    try:
        import sippy_unipi  # noqa: F401
    except ImportError:
        print("\n== part 5: skipped: SIPPY is not installed (.venv/bin/pip install -r "
              "benchmarks/requirements-peers.txt)")  # fmt: skip
        return
    t0 = time.perf_counter()
    print(f"\n== part 5: peers on the same r/u/y, {seeds} seeds each; bias = max_k |mean over "
          "seeds - true|, sd = spread over seeds; one BLAS thread for all")  # fmt: skip
    # §5.1
    i, j = SISO_I, SISO_J
    truth = mimo.seed004_siso_plant().impulse(i + 1)[:, 0, 0]
    pid = mimo.seed_pid(0.1, 0.08, 0.08, 1.0)
    fits: dict[str, tuple[list[np.ndarray], list[float]]] = {}

    def add(name: str, fn: Callable[..., np.ndarray], *args: Any) -> None:
        g, dt = timed(lambda: fn(*args))
        fits.setdefault(name, ([], []))
        fits[name][0].append(g)
        fits[name][1].append(dt)

    lp0 = siso_loop(0)
    sippy_fit("N4SID", lp0.y[:, 0], lp0.u[:, 0], i, 3, True, i + 1)  # warm up
    cloe_fit(lp0.y[:, 0], lp0.r[:, 0], pid, 3, 3, i + 1)
    for s in range(seeds):
        lp = siso_loop(s)
        r, u, y = lp.r[:, 0], lp.u[:, 0], lp.y[:, 0]
        add("cl-subspace", cl_fit, r, u, y, i, j)
        add("CLOE (3,3), b0 = 0", cloe_fit, y, r, pid, 3, 3, i + 1)
        for meth in ("N4SID", "MOESP", "CVA"):
            add(f"SIPPY {meth} (n=3, D)", sippy_fit, meth, y, u, i, 3, True, i + 1)
    peer_table(f"§5.1 (seed004-siso, i = {i}, j = {j}, N = {samples(i, j)}); peak |g| "
               f"{np.abs(truth).max():.4f}, g_0 = D = {truth[0]:.4f}", truth, fits,
               "errors over k = 1..30 (g_0 apart); SIPPY f = 30, order 3, D estimated",
               1)  # fmt: skip
    # §6 tank, deviation variables
    i, j = TANK_I, TANK_J
    p = mimo.TankParams()
    truth = mimo.tank_linear_plant().impulse(i + 1)[:, 0, 0]
    pid = mimo.seed_pid(2.5, 0.05, 1.0, 1.0)
    fits = {}
    for s in range(seeds):
        lp = tank_loop(s)
        r, u, y = lp.r[:, 0] - p.h0, lp.u[:, 0] - p.u0, lp.y[:, 0] - p.h0
        add("cl-subspace", cl_fit, r, u, y, i, j)
        add("CLOE (1,1)", cloe_fit, y, r, pid, 1, 1, i + 1)
        for meth in ("N4SID", "MOESP", "CVA"):
            add(f"SIPPY {meth} (n=2)", sippy_fit, meth, y, u, 40, 2, False, i + 1)
    peer_table(f"§6 tank (seed004-tank, i = {i}, j = {j}, N = {samples(i, j)}); truth: the "
               f"linearisation, peak |g| {np.abs(truth).max():.4f}, s_200 = "
               f"{np.cumsum(truth)[-1]:.4f}", truth, fits,
               "errors over k = 1..200; SIPPY f = 40, order 2 (level + AR(1) disturbance)",
               1)  # fmt: skip
    print(f"   ({time.perf_counter() - t0:.1f} s)")


# ---------------------------------------------------------------------------------------------
# part 6: the DMC with the identified dynamic matrix


def dmc_module() -> Any:
    path = Path(__file__).resolve().parent / "dmc_identified.py"
    spec = importlib.util.spec_from_file_location("dmc_identified", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def column_loop_with(model: np.ndarray, seed: int, j: int = COLUMN_J) -> mimo.MimoLoop:
    """seed004-column's loop (same plant, noise and setpoints) with the DMC on ``model``."""
    i = COLUMN_I
    n = samples(i, j)
    plant = mimo.seed004_column_plant(seed=seed)
    d = mimo.COLUMN_DMC
    dmc = mimo.MimoDMC(model, p=d["p"], m=d["m"], gamma=d["gamma"], lam=d["lam"])
    r = mimo.rbs_setpoints(n, 2, amplitude=1.0, registers=10, divider=10)
    u, y = mimo.simulate_loop(plant, dmc, r)
    return mimo.MimoLoop("seed004-column", np.arange(n) * 2.0, r, u, y, plant.impulse(i),
                         plant.step(i), plant.noise_impulse(i), plant.sigma.copy(), 2.0,
                         {})  # fmt: skip


def part_dmc(seeds: int, long_seeds: int) -> None:
    t0 = time.perf_counter()
    dm = dmc_module()
    base = dm.iae_table()
    true_iae = base[0][1]
    print(f"\n== part 6: the column's DMC with the identified dynamic matrix (i = {COLUMN_I} "
          f"step coefficients, held beyond i up to N = {mimo.COLUMN_DMC['n']}); setpoint steps "
          "r = (1,0), (0,1), 100 samples, noise-free plant; IAE ratio to the DMC with the true "
          "model, goal within 10 %")  # fmt: skip
    print(f"{'model':>44} {'IAE (1,0)':>10} {'IAE (0,1)':>10} {'ratio':>6} {'ratio':>6} "
          f"{'within 10 %':>11}")  # fmt: skip

    def line(name: str, vals: list[float]) -> list[float]:
        q = [v / b for v, b in zip(vals, true_iae, strict=True)]
        ok = "yes" if max(abs(x - 1) for x in q) <= 0.10 else "no"
        print(f"{name:>44} {vals[0]:10.4f} {vals[1]:10.4f} {q[0]:6.3f} {q[1]:6.3f} {ok:>11}")
        return q

    for name, vals in base:
        line(name, vals)
    sources: list[tuple[str, Callable[[int], mimo.MimoLoop] | None]] = [
        ("true", None),
        ("off x1.5", lambda s: column_loop_with(dm.off_model(1.5), s)),
        ("off x0.5", lambda s: column_loop_with(dm.off_model(0.5), s)),
    ]
    summary = []
    for src, make in sources:
        worst = 0.0
        qs = []
        for s in range(seeds):
            if make is None:
                res = column_results(seeds)[s]
            else:
                res = cl_identify(make(s), COLUMN_I, COLUMN_J)
            vals = dm.iae_table(identified=res.step)[-1][1]
            q = [v / b for v, b in zip(vals, true_iae, strict=True)]
            qs.append(q)
            worst = max(worst, max(abs(x - 1) for x in q))
            if s == 0:
                line(f"identified from the loop on '{src}', seed 0", vals)
        Q = np.array(qs)
        summary.append((src, Q, worst))
    print(f"   over {seeds} seeds (identification data from the loop under the DMC on the model "
          "named, then the DMC on the identified one):")  # fmt: skip
    for src, Q, worst in summary:
        print(f"{f'data under {src!r}':>26}: ratio (1,0) {Q[:, 0].min():.3f}-{Q[:, 0].max():.3f},"
              f" (0,1) {Q[:, 1].min():.3f}-{Q[:, 1].max():.3f}; worst |ratio - 1| {worst:.3f}: "
              f"{'within 10 %' if worst <= 0.10 else 'NOT within 10 %'}")  # fmt: skip
    if long_seeds:
        print(f"   longer records (data under 'off x1.5', {long_seeds} seeds; j = {COLUMN_J} is "
              "the seed's):")  # fmt: skip
    for j in (10000, 40000) if long_seeds else ():
        qs = []
        for s in range(long_seeds):
            res = cl_identify(column_loop_with(dm.off_model(1.5), s, j), COLUMN_I, j)
            vals = dm.iae_table(identified=res.step)[-1][1]
            qs.append([v / b for v, b in zip(vals, true_iae, strict=True)])
        Q = np.array(qs)
        worst = float(np.abs(Q - 1).max())
        print(f"{f'j = {j}':>26}: ratio (1,0) {Q[:, 0].min():.3f}-{Q[:, 0].max():.3f}, (0,1) "
              f"{Q[:, 1].min():.3f}-{Q[:, 1].max():.3f}; worst |ratio - 1| {worst:.3f}: "
              f"{'within 10 %' if worst <= 0.10 else 'NOT within 10 %'}")  # fmt: skip
    st = mimo.dmc_step_model(mimo.seed004_column_plant(sigma=0.0), COLUMN_I)
    cells = []
    for name, a, b, f in (("all x1.05", None, None, 1.05), ("y1/u1 x1.05", 0, 0, 1.05),
                          ("y1/u2 x1.05", 0, 1, 1.05), ("y2/u1 x1.05", 1, 0, 1.05),
                          ("y2/u2 x1.05", 1, 1, 1.05)):  # fmt: skip
        m = st * f if a is None else st.copy()
        if a is not None:
            m[:, a, b] *= f
        vals = dm.iae_table(identified=m)[-1][1]
        q = [v / b0 for v, b0 in zip(vals, true_iae, strict=True)]
        cells.append(f"{name} {q[0]:.3f}/{q[1]:.3f}")
    print("   directions (the true i = 50 model, one element or all scaled; ratio (1,0)/(0,1)): "
          + ", ".join(cells))  # fmt: skip
    print(f"   ({time.perf_counter() - t0:.1f} s)")


# ---------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("parts", nargs="*", metavar="PART",
                    help=f"one or more of {', '.join(PARTS)} (default: all)")  # fmt: skip
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds for every part (default: siso 50, column 10, tank 10 + 5, "
                         "peers 20, dmc 10)")  # fmt: skip
    ap.add_argument("--smoke", action="store_true", help="a few seeds per part (a smoke run)")
    ap.add_argument("--plots", type=Path, default=None, help="save PNG figures in DIR")
    args = ap.parse_args(argv)
    if args.seeds is not None and args.seeds < 2:
        ap.error(f"--seeds: must be >= 2 (a spread over the seeds), got {args.seeds}")
    parts = args.parts or list(PARTS)
    bad = [x for x in parts if x not in PARTS]
    if bad:
        ap.error(f"unknown part {bad[0]!r}; known: {', '.join(PARTS)}")

    def n(default: int, smoke: int) -> int:
        return args.seeds if args.seeds is not None else (smoke if args.smoke else default)

    t0 = time.perf_counter()
    print("seed 004 (Kadali & Huang) reproduction with clid_ros.core.clsubspace; "
          f"parts: {', '.join(parts)}")  # fmt: skip
    for part in parts:
        if part == "siso":
            part_siso(n(50, 5), args.plots)
        elif part == "column":
            part_column(n(10, 2), args.plots)
        elif part == "tank":
            part_tank(n(10, 2), n(5, 2), args.plots)
        elif part == "noise-free":
            part_noise_free(args.smoke)
        elif part == "peers":
            part_peers(n(20, 3))
        elif part == "dmc":
            part_dmc(n(10, 2), 0 if args.smoke else n(3, 0))
    print(f"\n(total {time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
