"""Speed of ``clid_ros.core.clsubspace.identify_cl_subspace`` (issue 14's goal: 10⁵ samples,
``i = 30``, SISO, under 1 s on one core) and its ratio to SIPPY's N4SID on the same data.

Data: the SISO closed loop of ``test/test_clsubspace.py`` (``G = (q⁻¹ + 0.5q⁻²)/(1 − 1.5q⁻¹ +
0.7q⁻²)``, innovation noise σ = 0.1 through ``K``, discrete PI, ±1 random binary setpoint),
``--samples`` samples (default 10⁵). Ours: ``rows = 30``, all the columns the data give (``j =
N − 61``), with the standard errors (the default) and without (``std=False``), one BLAS thread
(``identify_cl_subspace`` runs under :func:`clid_ros.core.blas.one_thread`); the median of
``--repeats`` runs, and the first full-size call of the process apart (it touches fresh memory
pages, which cost on this machine; ``clid identify`` makes one call). SIPPY (``sippy_unipi``
1.0.1, a benchmark-only dependency: ``.venv/bin/pip
install -r benchmarks/requirements-peers.txt``): ``system_identification(y, u, "N4SID", SS_f=30,
SS_fixed_order=2)`` (the future horizon ``f = i``, the true order), also under ``one_thread``.
Both are also scored on the impulse response they give, ``g_1 … g_30`` against the truth
``C A^{k−1} B`` (SIPPY's from its ``A, B, C``): N4SID is an open-loop method, biased under
feedback (seed 004 §2).

    .venv/bin/pip install -r benchmarks/requirements-peers.txt
    nice -n 10 .venv/bin/python benchmarks/clsubspace_speed.py
    nice -n 10 .venv/bin/python benchmarks/clsubspace_speed.py --samples 20000 --no-sippy
"""

from __future__ import annotations

import argparse
import contextlib
import io
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from clid_ros.core.blas import one_thread
from clid_ros.core.clsubspace import identify_cl_subspace
from test.test_clsubspace import SISO, closed_loop, markov


def timed(fn, repeats: int) -> tuple[float, object]:  # type: ignore[no-untyped-def]
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--rows", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-sippy", action="store_true")
    args = ap.parse_args()
    i = args.rows
    A, B, C, K = (np.asarray(SISO[k], dtype=float) for k in ("A", "B", "C", "K"))
    r, u, y = closed_loop(A, B, C, K, kp=0.08, ki=0.03, n=args.samples, sigma=0.1, seed=0)
    r, u, y = r[:, 0], u[:, 0], y[:, 0]
    g = markov(A, B, C, i)[:, 0, 0]
    identify_cl_subspace(r[:5000], u[:5000], y[:5000], i)  # warm up (imports, LAPACK)
    t_first, _ = timed(lambda: identify_cl_subspace(r, u, y, i), 1)  # fresh memory pages
    t_std, res = timed(lambda: identify_cl_subspace(r, u, y, i), args.repeats)
    t_nostd, _ = timed(lambda: identify_cl_subspace(r, u, y, i, std=False), args.repeats)
    err = float(np.max(np.abs(res.impulse[:, 0, 0] - g)))  # type: ignore[attr-defined]
    print(f"N = {args.samples}, rows {i}, cols {res.cols} (SISO), one BLAS thread, median of "  # type: ignore[attr-defined]
          f"{args.repeats}")  # fmt: skip
    print(f"cl-subspace with std    {t_std:8.3f} s   max|g_k - true| {err:.4f}  (the first "
          f"call in the process: {t_first:.3f} s)")  # fmt: skip
    print(f"cl-subspace without std {t_nostd:8.3f} s")
    if args.no_sippy:
        return
    from sippy_unipi import system_identification

    def n4sid() -> object:
        with contextlib.redirect_stdout(io.StringIO()), one_thread():
            return system_identification(y[None, :], u[None, :], "N4SID", SS_f=i,
                                         SS_fixed_order=2)  # fmt: skip

    t_sippy, m = timed(n4sid, max(1, min(args.repeats, 3)))
    As, Bs, Cs = (np.asarray(getattr(m, k), dtype=float) for k in ("A", "B", "C"))
    gs = markov(As, Bs, Cs, i)[:, 0, 0]
    err_s = float(np.max(np.abs(gs - g)))
    print(f"SIPPY N4SID (f = {i}, n = 2) {t_sippy:8.3f} s   max|g_k - true| {err_s:.4f}")
    print(f"ratio SIPPY / cl-subspace: {t_sippy / t_std:.2f} (with std), "
          f"{t_sippy / t_nostd:.2f} (without)")  # fmt: skip


if __name__ == "__main__":
    main()
