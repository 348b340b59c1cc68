"""SIPPY's ARX, ARMAX and OE beside ``clid_ros.core.pem``'s on the same data, in the same process:
accuracy against the truth and time per fit.

SIPPY (``sippy_unipi`` 1.0.1, CPCLAB-UNIPI/SIPPY, LGPL) is a benchmark-only dependency:
``.venv/bin/pip install -r benchmarks/requirements-peers.txt``; clid_ros and its tests never
import it. Its ``system_identification(y, u, method, …_orders=…, …_mod=…)`` is called with the
orders and delay of ours (its ``theta`` is our ``d``: both regress on ``u(t−d−1) … u(t−d−nb)``,
no ``b0``; its ``A``, ``B``, ``C`` read from ``DENOMINATOR``, ``NUMERATOR[d : d+nb]`` and
``NUMERATOR_H``, the same sign convention ``A y = B u + C e``, ``y = B/F u + e`` for OE), with its
defaults otherwise (no centering, ``max_iterations = 200``). Its algorithms (read from its source):

* ARX ``LLS``: least squares by ``pinv`` of the regressor matrix (ours: ``lstsq``, the same
  problem: both give the same estimate to rounding);
* ARMAX ``ILLS`` (its default): iterated least squares on ``[−y, u, ε̂]``, ``ε̂`` the previous
  iteration's residuals, stopped when the loss stops decreasing (an extended least squares, not a
  prediction-error minimum); ``RLLS``: recursive extended least squares (λ = 1, P₀ = 10⁴ I, one
  pass); ``OPT``: the prediction-error problem as a nonlinear program (casadi + IPOPT, the
  predictor's outputs as ``N`` extra variables with equality constraints);
* OE ``OPT`` (its default): as ARMAX ``OPT`` with ``y = B/F u + e``; ``RLLS``: recursive
  output error (pseudo-linear, the simulated output in the regressor).

Ours: ARX by least squares, ARMAX and OE by Levenberg–Marquardt on the prediction error with
analytic Jacobians from Hannan–Rissanen / IV starts (``clid_ros/core/pem.py``: every damping of
an iteration from one QR of ``[J ε]``; ARMAX's steps Newton's, with the analytic curvature,
where its Hessian is positive definite).

Data sets (``--seeds`` noise realisations each, the same arrays given to both):

* ``simubf``: seed 001's SIMUBF closed loop (``clid_ros.core.scenarios``, setpoint PRBS, N =
  1024; ARMAX plant ``A = 1 − 1.5q⁻¹ + 0.7q⁻²``, ``B = q⁻¹ + 0.5q⁻²``, ``C = 1 + 1.6q⁻¹ + 0.9q⁻²``),
  orders ``na = nb = nc = 2``, ``d = 0``. ARX and OE have the wrong noise model on closed-loop
  data (both are biased, ours and SIPPY's alike); ARMAX has the true one;
* ``fopdt``: seed 000's Example 2 (``fopdt_mpc``: ``e^{−0.1s}/(s+1)``, T = 0.1, DMC, setpoint
  PRBS, N = 420, white output noise), ``na = nb = 1``, ``d = 1``; OE is the true structure, ARMAX
  holds it with ``C = A`` (truth ``c1 = a1``), ARX is biased;
* ``armax_ol``: open loop, the SIMUBF ARMAX plant driven by a white ±1 binary input, ``e`` white
  with σ = 0.3, N = 1024: ARMAX and OE are consistent, ARX is not.

Before the tables a noise-free check: on open-loop data of both plants without noise every
method of both packages must return the plant (``A``, ``B``) to rounding — what makes the
conventions (signs, delay, ``b0``) agree.

Per data set and method: mean ± std over the seeds of each parameter, the rms error against the
truth over seeds and parameters and its ratio SIPPY/ours, the median time per fit over the seeds
(ours and SIPPY's, interleaved fit by fit) and the ratio SIPPY/ours; ``fail`` counts SIPPY's
exits (``sys.exit``/exceptions) and its "Reached maximum iterations" warnings. SIPPY runs with
one BLAS thread as ours does (``clid_ros.core.blas.one_thread``), so the ratio compares the
algorithms, not OpenBLAS's threads (``benchmarks/blas_threads.py``).

    .venv/bin/pip install -r benchmarks/requirements-peers.txt
    python benchmarks/peers_sippy.py               # 20 seeds per data set (~30 s)
    python benchmarks/peers_sippy.py --seeds 3     # a smoke run
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import lfilter

import clid_ros
from clid_ros.core import pem
from clid_ros.core.blas import one_thread
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build

try:
    from sippy_unipi import system_identification
except ImportError:  # pragma: no cover - the benchmark's own dependency
    sys.exit("peers_sippy: SIPPY is not installed: .venv/bin/pip install -r "
             "benchmarks/requirements-peers.txt")  # fmt: skip

#: SIPPY's solvers per method (its default first)
SIPPY_MODES = {"arx": ("LLS",), "armax": ("ILLS", "RLLS", "OPT"), "oe": ("OPT", "RLLS")}
METHODS = ("arx", "armax", "oe")
OPEN_LOOP_SIGMA = 0.3


@dataclass(frozen=True)
class DataSet:
    name: str
    title: str
    na: int
    nb: int
    d: int
    A: np.ndarray
    B: np.ndarray  # b1 … b_nb (after the d + 1 leading zeros)
    C: np.ndarray
    make: Callable[[int], tuple[np.ndarray, np.ndarray]]

    def truth(self, method: str) -> np.ndarray:
        a, b, c = self.A[1:], self.B, self.C[1:]
        return np.concatenate([a, b, c] if method == "armax" else [a, b])

    def names(self, method: str) -> list[str]:
        pa = "f" if method == "oe" else "a"
        out = [f"{pa}{i}" for i in range(1, self.na + 1)]
        out += [f"b{i}" for i in range(1, self.nb + 1)]
        return out + ([f"c{i}" for i in range(1, self.na + 1)] if method == "armax" else [])


def _closed(name: str) -> Callable[[int], tuple[np.ndarray, np.ndarray]]:
    def make(seed: int) -> tuple[np.ndarray, np.ndarray]:
        data = simulate(build(name, seed=seed))
        return np.asarray(data.y, float), np.asarray(data.u, float)

    return make


SIMUBF_A, SIMUBF_B, SIMUBF_C = (
    np.array([1, -1.5, 0.7]),
    np.array([1.0, 0.5]),
    np.array([1, 1.6, 0.9]),
)


def _open_loop(seed: int, n: int = 1024, sigma: float = OPEN_LOOP_SIGMA) -> tuple[Any, Any]:
    rng = np.random.default_rng(1000 + seed)
    u = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    e = sigma * rng.standard_normal(n)
    B = np.concatenate([[0.0], SIMUBF_B])
    y = lfilter(B, SIMUBF_A, u) + lfilter(SIMUBF_C, SIMUBF_A, e)
    return np.asarray(y, float), u


def data_sets() -> list[DataSet]:
    fo = build("fopdt_mpc", seed=0).truth
    fa = np.asarray(fo.A, float)
    return [
        DataSet("simubf", "SIMUBF closed loop (seed 001), N = 1024", 2, 2, 0, SIMUBF_A,
                SIMUBF_B, SIMUBF_C, _closed("simubf")),
        DataSet("fopdt", "Example 2 fopdt_mpc closed loop (seed 000), N = 420", 1, 1, 1, fa,
                np.asarray(fo.B, float)[2:], fa, _closed("fopdt_mpc")),
        DataSet("armax_ol", f"open-loop ARMAX (SIMUBF plant, white +-1 input, sigma = "
                f"{OPEN_LOOP_SIGMA}), N = 1024", 2, 2, 0, SIMUBF_A, SIMUBF_B, SIMUBF_C,
                _open_loop),
    ]  # fmt: skip


def ours(method: str, ds: DataSet, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    if method == "arx":
        m = pem.arx(y, u, ds.na, ds.nb, ds.d)
    elif method == "armax":
        m = pem.armax(y, u, ds.na, ds.nb, ds.na, ds.d)
    else:
        m = pem.oe(y, u, ds.nb, ds.na, ds.d)
    parts = [m.A[1 : ds.na + 1], m.B[ds.d + 1 : ds.d + 1 + ds.nb]]
    if method == "armax":
        parts.append(m.C[1 : ds.na + 1])
    return np.concatenate(parts)


def sippy(method: str, mode: str, ds: DataSet, y: np.ndarray, u: np.ndarray) -> tuple[Any, str]:
    """SIPPY's estimate ``[a, b(, c)]`` (None when it exits) and what it printed."""
    out = io.StringIO()
    na, nb, d = ds.na, ds.nb, ds.d
    kw: dict[str, Any] = {
        "arx": {"ARX_orders": [na, nb, d], "ARX_mod": mode},
        "armax": {"ARMAX_orders": [na, nb, na, d], "ARMAX_mod": mode},
        "oe": {"OE_orders": [nb, na, d], "OE_mod": mode},
    }[method]
    try:
        with contextlib.redirect_stdout(out), one_thread():
            m = system_identification(y, u, method.upper(), **kw)
    except (SystemExit, Exception) as exc:  # SIPPY reports bad input by sys.exit
        return None, f"{out.getvalue()} {type(exc).__name__}: {exc}"
    den = np.asarray(m.DENOMINATOR, float).reshape(-1)
    num = np.asarray(m.NUMERATOR, float).reshape(-1)
    parts = [den[1 : na + 1], num[d : d + nb]]
    if method == "armax":
        parts.append(np.asarray(m.NUMERATOR_H, float).reshape(-1)[1 : na + 1])
    return np.concatenate(parts), out.getvalue()


@dataclass
class Row:
    thetas: list[np.ndarray] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    fails: int = 0
    warnings: int = 0
    error: str = ""


def noise_free_check() -> None:
    print("noise-free check (open loop, white +-1 input, N = 400): max |error| of A and B")
    rng = np.random.default_rng(7)
    u = np.where(rng.random(400) < 0.5, -1.0, 1.0)
    fo = build("fopdt_mpc", seed=0).truth
    plants = [("SIMUBF plant, d = 0", 2, 2, 0, SIMUBF_A, SIMUBF_B),
              ("fopdt plant, d = 1", 1, 1, 1, np.asarray(fo.A, float),
               np.asarray(fo.B, float)[2:])]  # fmt: skip
    for title, na, nb, d, A, b in plants:
        y = np.asarray(lfilter(np.concatenate([np.zeros(d + 1), b]), A, u), float)
        ds = DataSet("nf", title, na, nb, d, A, b, np.concatenate([[1.0], np.zeros(na)]),
                     _open_loop)  # fmt: skip
        truth = ds.truth("arx")
        k = truth.size
        for method in METHODS:
            e_ours = np.max(np.abs(ours(method, ds, y, u)[:k] - truth))
            cells = [f"ours {e_ours:.1e}"]
            for mode in SIPPY_MODES[method]:
                th, _ = sippy(method, mode, ds, y, u)
                e = "fails" if th is None else f"{np.max(np.abs(th[:k] - truth)):.1e}"
                cells.append(f"SIPPY {mode} {e}")
            print(f"  {title:<22}{method.upper():<7}" + ", ".join(cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="noise realisations per data set")
    ap.add_argument("--repeats", type=int, default=5,
                    help="timed fits of ours per seed (SIPPY's: one)")  # fmt: skip
    ap.add_argument("--sets", default="simubf,fopdt,armax_ol", help="comma-separated data sets")
    args = ap.parse_args()
    t0 = time.perf_counter()
    import sippy_unipi

    version = getattr(sippy_unipi, "__version__", None)
    if version is None:
        from importlib.metadata import version as dist_version

        version = dist_version("sippy_unipi")
    print(f"SIPPY (sippy_unipi {version}) vs clid_ros.core.pem ({clid_ros.__file__}); "
          f"{args.seeds} seeds per data set; both with one BLAS thread")  # fmt: skip
    noise_free_check()
    wanted = [s.strip() for s in args.sets.split(",") if s.strip()]
    ratios: dict[tuple[str, str], tuple[float, float]] = {}
    for ds in (s for s in data_sets() if s.name in wanted):
        rows: dict[tuple[str, str], Row] = {}
        keys = [(m, "ours") for m in METHODS] + [(m, f"SIPPY {md}") for m in METHODS
                                                  for md in SIPPY_MODES[m]]  # fmt: skip
        for key in keys:
            rows[key] = Row()
        y0, u0 = ds.make(0)  # warm up both (imports, casadi's first solver)
        for method in METHODS:
            ours(method, ds, y0, u0)
            for mode in SIPPY_MODES[method]:
                sippy(method, mode, ds, y0, u0)
        for seed in range(args.seeds):
            y, u = ds.make(seed)
            for method in METHODS:
                for _ in range(args.repeats):
                    t = time.perf_counter()
                    th = ours(method, ds, y, u)
                    rows[(method, "ours")].seconds.append(time.perf_counter() - t)
                rows[(method, "ours")].thetas.append(th)
                for mode in SIPPY_MODES[method]:
                    row = rows[(method, f"SIPPY {mode}")]
                    t = time.perf_counter()
                    th_s, text = sippy(method, mode, ds, y, u)
                    row.seconds.append(time.perf_counter() - t)
                    if th_s is None:
                        row.fails += 1
                        row.error = text.strip().splitlines()[-1]
                    else:
                        row.thetas.append(th_s)
                    row.warnings += text.count("Reached maximum iterations")
        print(f"\n{ds.title}: na = nb = {ds.na if ds.na == ds.nb else (ds.na, ds.nb)}, "
              f"d = {ds.d} (ARMAX nc = na)")  # fmt: skip
        for method in METHODS:
            truth = ds.truth(method)
            names = ds.names(method)
            print(f"  {method.upper():<6}{'':<12}" + "".join(f"{n:>16}" for n in names)
                  + f"{'rms err':>9}{'/ours':>8}{'ms/fit':>9}{'/ours':>8}{'fail':>6}")  # fmt: skip
            print(f"  {'truth':<18}" + "".join(f"{x:>16.4f}" for x in truth))
            base = rows[(method, "ours")]
            rms_ours = float(np.sqrt(np.mean((np.array(base.thetas) - truth) ** 2)))
            t_ours = statistics.median(base.seconds)
            for key in [k for k in keys if k[0] == method]:
                row = rows[key]
                if not row.thetas:
                    print(f"  {key[1]:<18}fails on every seed: {row.error}")
                    continue
                th = np.array(row.thetas)
                mean, sd = th.mean(0), th.std(0)
                rms = float(np.sqrt(np.mean((th - truth) ** 2)))
                dt = statistics.median(row.seconds)
                cells = "".join(f"{m:>9.4f} ±{s:<5.3f}" for m, s in zip(mean, sd, strict=True))
                fail = f"{row.fails}+{row.warnings}w" if (row.fails or row.warnings) else "0"
                print(f"  {key[1]:<18}{cells}{rms:>9.4f}{rms / rms_ours:>8.2f}"
                      f"{1e3 * dt:>9.2f}{dt / t_ours:>8.1f}{fail:>6}")  # fmt: skip
                if key[1] != "ours":
                    ratios[(ds.name, f"{method.upper()} {key[1][6:]}")] = (rms / rms_ours,
                                                                         dt / t_ours)  # fmt: skip
    print("\nSIPPY / ours per method (rms error ratio, time ratio):")
    for (name, label), (r_err, r_time) in ratios.items():
        print(f"  {name:<9}{label:<12}{r_err:>7.2f}{r_time:>8.1f}")
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\n({time.perf_counter() - t0:.1f} s; load average {load})")


if __name__ == "__main__":
    main()
