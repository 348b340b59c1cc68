"""Offline estimator throughput: compiled kernel vs the interpreted kernel vs plain numpy.

For RLS, CLOE, F-CLOE, AF-CLOE and X-CLOE at na = nb = 2 and 4, on SIMUBF closed-loop data
(one core; numba's kernel is single-threaded):

* ``numba``  — ``Estimator.run``: the kernel (``clid_ros.core.kernels``) compiled by
  ``clid_ros.core.accel``;
* ``python`` — the same kernel interpreted (the fallback when numba is missing);
* ``numpy``  — a straightforward per-sample numpy implementation written below (textbook PAA
  with ``np.outer``, the closed-loop predictor and, for F/AF-CLOE, the filter S/P̂ with
  ``np.roots`` as the stability test): the baseline the speed ratios refer to;
* ``update()`` — the per-sample API with the compiled kernel, in µs per call (what the live
  estimator node pays per sample, Python call included).

    python benchmarks/estimator_speed.py [--samples 1000000] [--repeat 3]

``--repeat N`` reports the best of N timings of every cell (the machine may be shared).

Before/after in one run: ``--against TREE`` (another checkout, e.g. ``git worktree add
/tmp/old <commit>``) runs this script and TREE's own ``benchmarks/estimator_speed.py``
alternately, ``--rounds`` times each, each in a fresh process with its own ``clid_ros``, plus
the per-sample ``update()`` cost of both (µs per call, na = nb = 2), and prints the best of the
rounds side by side with the ratio this/TREE.

Also printed: an estimate of the floating-point operations of one update and the rate achieved,
to compare the kernel with the flop count of the algorithm.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.signal import lfilter

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from clid_ros.core.accel import backend_name
from clid_ros.core.estimators import Estimator, EstimatorConfig
from clid_ros.core.poly import RST, char_poly, pmul
from clid_ros.core.scenarios import build

ALGS = ("rls", "cloe", "fcloe", "afcloe", "xcloe")
ROOT = Path(__file__).resolve().parent.parent  # this checkout


def simubf_data(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, RST]:
    """SIMUBF closed loop, batch-simulated (lfilter) for speed: y, r, u and the controller."""
    s = build("simubf")
    ctrl = s.predictor_controller
    r = np.resize(s.excitation.generate(s.excitation.period_samples), n)
    e = np.random.default_rng(0).standard_normal(n) * s.plant.sigma
    P = char_poly(s.truth.A, s.truth.B, ctrl)
    assert s.truth.C is not None
    y = lfilter(pmul(s.truth.B, ctrl.T), P, r) + lfilter(pmul(s.truth.C, ctrl.S), P, e)
    u = lfilter(pmul(s.truth.A, ctrl.T), P, r) - lfilter(pmul(s.truth.C, ctrl.R), P, e)
    return y, r, u, ctrl


def numpy_baseline(alg: str, n_ab: int, y: np.ndarray, r: np.ndarray, u: np.ndarray,
                   ctrl: RST) -> np.ndarray:  # fmt: skip
    """Straightforward per-sample numpy CLOE-family estimator (the speed baseline)."""
    na = nb = n_ab
    R, S, T = ctrl.R, ctrl.S, ctrl.T
    nh = max(na + S.size - 1, nb + R.size - 1) if alg == "xcloe" else 0
    n = na + nb + nh
    theta = np.zeros(n)
    F = 1000.0 * np.eye(n)
    yh = np.zeros(max(na, R.size))
    uh = np.zeros(max(nb, S.size))
    rh = np.zeros(T.size)
    ym = np.zeros(na)
    um = np.zeros(nb)
    ef = np.zeros(max(nh, S.size))
    phi = np.zeros(n)
    phis = np.zeros((S.size, n))
    Phis = np.zeros((na + nb + S.size + R.size, n))
    Pf: np.ndarray | None = None
    for t in range(y.size):
        yhat = 0.0
        if t > 0:
            Phi = phi if Pf is None else Phis[0]
            e0 = y[t] - theta @ phi
            Fp = F @ Phi
            F = F - np.outer(Fp, Fp) / (1.0 + Phi @ Fp)
            theta = theta + F @ Phi * e0
            yhat = theta @ phi
        yh = np.roll(yh, 1)
        yh[0] = yhat
        rh = np.roll(rh, 1)
        rh[0] = r[t]
        unew = (T @ rh - R @ yh[: R.size] - S[1:] @ uh[: S.size - 1]) / S[0]
        uh = np.roll(uh, 1)
        uh[0] = unew
        if alg == "rls":
            ym = np.roll(ym, 1)
            ym[0] = y[t]
            um = np.roll(um, 1)
            um[0] = u[t]
            phi = np.concatenate([-ym, um])
        else:
            phi = np.concatenate([-yh[:na], uh[:nb]])
        if alg == "xcloe":
            fnew = ((y[t] - yhat) - S[1:] @ ef[: S.size - 1]) / S[0]
            ef = np.roll(ef, 1)
            ef[0] = fnew
            phi = np.concatenate([phi, ef[:nh]])
        if alg in ("fcloe", "afcloe"):
            A = np.concatenate([[1.0], theta[:na]])
            B = np.concatenate([[0.0], theta[na : na + nb]])
            P = np.convolve(A, S)
            P[: B.size + R.size - 1] += np.convolve(B, R)
            if (alg == "afcloe" or Pf is None) and t > 50 and np.all(np.abs(np.roots(P)) < 1):
                Pf = P
            phis = np.roll(phis, 1, axis=0)
            phis[0] = phi
            if Pf is not None:
                new = (S @ phis - Pf[1:] @ Phis[: Pf.size - 1]) / Pf[0]
                Phis = np.roll(Phis, 1, axis=0)
                Phis[0] = new
    return theta


def flops_per_update(n: int, ctrl: RST, filtered: bool) -> int:
    """Rough flop count of one update: prediction, Bierman UD update, θ update, trace, predictor
    controller, and for F/AF-CLOE the filter S/P̂ (plus P̂ and its Schur test for AF-CLOE)."""
    ns, nr, nt = ctrl.S.size, ctrl.R.size, ctrl.T.size
    base = 4 * n + (3 * n * n + 6 * n) + 2 * n + n * n + 2 * (ns + nr + nt)
    if filtered:
        npf = ns + nr
        base += 2 * n * (ns + npf) + 2 * n * ns + npf * npf
    return base


def rate(fn, samples: int, repeat: int = 1) -> float:  # type: ignore[no-untyped-def]
    """Best of ``repeat`` timings, in samples per second."""
    best = 0.0
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = max(best, samples / (time.perf_counter() - t0))
    return best


def update_us(est: Estimator, y: list[float], r: list[float], u: list[float], repeat: int) -> float:
    """Per-sample ``Estimator.update()`` cost in µs per call (best of ``repeat`` passes)."""
    best = float("inf")
    est.update(y[0], r[0], u[0])  # load the compiled entry point outside the timing
    for _ in range(repeat):
        est.reset()
        upd = est.update
        t0 = time.perf_counter()
        for k in range(len(y)):
            upd(y[k], r[k], u[k])
        best = min(best, (time.perf_counter() - t0) / len(y) * 1e6)
    return best


#: the per-sample cost with any checkout's public API (run with that checkout first on the path)
UPDATE_CODE = """
import time
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import Estimator, EstimatorConfig
from clid_ros.core.scenarios import build
s = build("simubf", seed=1, samples=20000)
d = simulate(s)
y, r, u = d.y.tolist(), d.r.tolist(), d.u.tolist()
for alg in ("rls", "cloe", "fcloe", "afcloe", "xcloe"):
    est = Estimator(EstimatorConfig(alg, 2, 2, 0), s.predictor_controller)
    est.update(0.0, 0.0, 0.0)
    best = float("inf")
    for _ in range(5):
        est.reset()
        upd = est.update
        t0 = time.perf_counter()
        for k in range(len(y)):
            upd(y[k], r[k], u[k])
        best = min(best, (time.perf_counter() - t0) / len(y) * 1e6)
    print(alg, best)
"""

ROW = re.compile(r"^(\w+)\s+(\d+)\s+([\d,]+)/s\s+([\d,]+)/s\s+([\d,]+)/s")


def compare(other: Path, rounds: int, samples: int, slow_samples: int) -> None:
    """This checkout against ``other``, alternating fresh processes; best of ``rounds``."""
    trees = {"this": ROOT, "other": other.resolve()}
    rates: dict[str, dict[tuple[str, int], list[int]]] = {k: {} for k in trees}
    upd: dict[str, dict[str, float]] = {k: {} for k in trees}
    cwd = tempfile.gettempdir()  # not a checkout: each process imports its own tree
    for i in range(rounds):
        for name in ("this", "other") if i % 2 == 0 else ("other", "this"):
            tree = trees[name]
            env = dict(os.environ, PYTHONPATH=str(tree))
            script = str(tree / "benchmarks" / "estimator_speed.py")
            cmd = [sys.executable, script, "--samples", str(samples)]
            cmd += ["--slow-samples", str(slow_samples)]
            out = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, check=True)
            for line in out.stdout.splitlines():
                m = ROW.match(line)
                if m:
                    vals = [int(x.replace(",", "")) for x in m.groups()[2:]]
                    cur = rates[name].setdefault((m[1], int(m[2])), [0, 0, 0])
                    cur[:] = [max(a, b) for a, b in zip(cur, vals, strict=True)]
            out = subprocess.run([sys.executable, "-c", UPDATE_CODE], cwd=cwd, env=env,
                                 capture_output=True, text=True, check=True)  # fmt: skip
            for line in out.stdout.splitlines():
                alg, us = line.split()
                upd[name][alg] = min(upd[name].get(alg, float("inf")), float(us))
            print(f"round {i + 1}/{rounds}: {name} done", file=sys.stderr, flush=True)
    print(f"this = {trees['this']}, other = {trees['other']}; best of {rounds} alternating")
    print(f"runs each, samples/s ({samples:,} for numba, {slow_samples:,} for python/numpy)")
    head = f"{'algorithm':<10}{'na=nb':>5} |{'numba other':>12}{'this':>12}{'ratio':>7} |"
    print(head + f"{'python other':>13}{'this':>9}{'ratio':>7} |{'numpy other':>12}{'this':>9}")
    for key, o in rates["other"].items():
        t = rates["this"][key]
        print(f"{key[0]:<10}{key[1]:>5} |{o[0]:>12,}{t[0]:>12,}{t[0] / o[0]:>7.3f} |"
              f"{o[1]:>13,}{t[1]:>9,}{t[1] / o[1]:>7.3f} |{o[2]:>12,}{t[2]:>9,}")  # fmt: skip
    print("per-sample Estimator.update(), compiled kernel, na = nb = 2, µs per call (best)")
    for alg, o_us in upd["other"].items():
        t_us = upd["this"][alg]
        print(f"{alg:<9} other {o_us:6.2f}  this {t_us:6.2f}  ratio {t_us / o_us:6.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=1_000_000, help="samples for the compiled run")
    ap.add_argument("--slow-samples", type=int, default=4000, help="samples for python/numpy")
    ap.add_argument("--update-samples", type=int, default=20000, help="samples for update()")
    ap.add_argument("--repeat", type=int, default=1, help="best of N timings per cell")
    ap.add_argument("--against", type=Path, help="another checkout: compare, alternating runs")
    ap.add_argument("--rounds", type=int, default=4, help="runs of each checkout (--against)")
    args = ap.parse_args()
    if args.against is not None:
        compare(args.against, max(1, args.rounds), args.samples, args.slow_samples)
        return
    y, r, u, ctrl = simubf_data(args.samples)
    ns = args.slow_samples
    nu = min(args.update_samples, args.samples)
    yl, rl, ul = y[:nu].tolist(), r[:nu].tolist(), u[:nu].tolist()
    rep = max(1, args.repeat)
    print(f"machine: {os.cpu_count()} cores (one used), kernel backend: {backend_name()}; "
          f"SIMUBF data, {args.samples:,} samples for numba, {ns:,} for python/numpy")  # fmt: skip
    print(f"{'algorithm':<8}{'na=nb':>6}{'numba':>14}{'python':>12}{'numpy':>12}"
          f"{'numba/numpy':>13}{'numba/python':>13}{'flops/upd':>11}{'GFLOP/s':>9}"
          f"{'update()':>11}")  # fmt: skip
    for alg in ALGS:
        for n_ab in (2, 4):
            cfg = EstimatorConfig(alg, n_ab, n_ab, 0)
            est = Estimator(cfg, ctrl)
            est.run(y[:100], r[:100], u[:100], record=False)  # compile outside the timing
            est.reset()
            fast = rate(lambda e=est: (e.reset(), e.run(y, r, u, record=False)), args.samples, rep)
            slow = Estimator(cfg, ctrl, pure=True)
            py = rate(lambda e=slow: (e.reset(), e.run(y[:ns], r[:ns], u[:ns], record=False)),
                      ns, rep)  # fmt: skip
            npy = rate(lambda a=alg, k=n_ab: numpy_baseline(a, k, y[:ns], r[:ns], u[:ns], ctrl),
                       ns, rep)  # fmt: skip
            us = update_us(est, yl, rl, ul, rep)
            fl = flops_per_update(est.n_theta, ctrl, alg in ("fcloe", "afcloe"))
            gflops = fast * fl / 1e9
            print(f"{alg:<8}{n_ab:>6}{fast:>12,.0f}/s{py:>10,.0f}/s{npy:>10,.0f}/s"
                  f"{fast / npy:>12.0f}x{fast / py:>12.0f}x{fl:>11d}{gflops:>9.2f}"
                  f"{us:>9.2f}us", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
