"""Monte-Carlo reproduction of seed 000's Example 2: the bias/variance picture of closed-loop
identification of a first-order-plus-delay plant under MPC, by injection point and tuning.

Rivera, 000_fd42851cc57276d6.txt, "Example 2: Unconstrained, with Noise" (the ``fopdt_mpc``
scenario of :mod:`clid_ros.core.scenarios`): ``y = e^{−0.1s}/(s+1) u + n`` sampled at T = 0.1
(ZOH: ``A = 1 − 0.9048q⁻¹``, ``B = 0.09516q⁻²``, ``na = nb = d = 1``), white measurement noise
``n`` of the same variance for both injection points, a PRBS of ±1.5 at the setpoint or ±1.0 at
the manipulated variable (two 21-minute cycles, N = 420), unconstrained DMC ``p = 50``, ``m =
5``, ``Γ = 1``. The seed's Example 2 uses ``Λ = 3`` (setpoint) and ``Λ = 0.5`` (manipulated
variable); its Example 1 runs ``Λ = 20, 3, 0.5`` at both injection points — this script runs
that whole grid with noise.

Methods, on the same data: the direct prediction-error methods ARX, OE and BJ
(:func:`clid_ros.core.direct.identify_direct`, ``u → y``; BJ with ``nc = nd = 1``) and, when
:mod:`clid_ros.core.direct` offers them, the two-stage, indirect and IV methods
(``EXTRA_METHODS``: two-stage by default, indirect and IV with ``--methods``); and the CLOE
family's AF-CLOE (``--cloe`` picks another member; it runs on
``y`` and the excitation through the known RST form of the DMC, with its default gain
schedule). Per cell, over ``--seeds`` noise realisations: mean ± standard deviation of the
static gain ``K = B(1)/A(1)`` (true 1) and of the time constant ``τ = −T/ln(−a1)`` (true 1 min),
their bias in units of that standard deviation, the RMS step-response error over the true
model's 2 % settling time (``t_s`` = 4.2 min with the delay; ``K = 1``: the error is relative),
the pass rate of the closed-loop uncorrelation test ``|RN(i)| ≤ 2.17/√N`` (the validation every
``clid identify`` method gets) and the median time per identification (the fit, without the
validation) as a ratio to ARX's in the same cell.

What the seed says, and what the table shows (50 seeds; the README has the table). The seed's
own estimation table and step-response comparison are figures, not in its text, so the
comparison is qualitative and the numbers are ours:

* "Prediction-error methods applied in a direct fashion with a suitable noise model structure
  give consistent estimates with optimal accuracy" (seed 000, "Closed-Loop Identification
  Summary, Continued"). The noise is white at the output, so OE (``C = D = 1``) and BJ (which
  contains it) are the suitable structures: K and τ within 0.8 % of the truth in every cell,
  every run passing the uncorrelation test; BJ's two extra noise parameters cost nothing
  visible.
* "Be careful with … PEM with wrong noise models … when using closed-loop data" (ibid.). ARX
  imposes the noise model ``1/A``: biased in every cell by 5–23 standard deviations, failing
  the uncorrelation test (0–4 of 50). At the manipulated variable its bias grows as the
  controller gets faster (K = 0.83, 0.76, 0.52 for Λ = 20, 3, 0.5); at the setpoint it shrinks
  (K = 0.89, 0.93, 0.96), the faster loop putting more of the excitation into ``u``.
* Manipulated-variable injection: "aggressive tuning attenuates the low frequency portion of the
  input signal; greater emphasis given to initial-time (high frequency) information at the
  expense of long-time/steady-state information" ("Signal Injection, Manipulated Variable").
  The spread of the static gain of OE/BJ triples from Λ = 20 to Λ = 0.5 (±0.010 → ±0.028).
* Setpoint injection: "aggressive tuning amplifies the high-frequency portion of the input
  signal" ("Signal Injection, Setpoint"): the spread of K halves from Λ = 20 to Λ = 0.5 (±0.008
  → ±0.004); the price, larger moves and output variance, is not in this table.
* Example 2's own pair (setpoint with Λ = 3, manipulated variable with Λ = 0.5): the setpoint
  experiment gives a static gain 5× less spread (OE ±0.006 against ±0.028) and an ARX bias of
  7 % against 48 % — the seed's "signal injection at the setpoint (r), under a
  not-too-aggressive feedback controller, seems sensible".
* AF-CLOE (the CLOE family on the excitation, no noise model needed) is within 1.6 % wherever
  it has converged, with 1.1–2.3× the spread of OE/BJ (a recursive estimate from 420 samples,
  default gain schedule); at the setpoint with the slow Λ = 20 it has not (K = 1.02 ± 0.03,
  τ = 0.96 ± 0.14, 29/50 passes).
* Two-stage (when ``core.direct`` has it) needs neither the controller nor a noise model: within
  1.4 % of K and τ in every cell, with 1.0–1.8× OE's spread.

The time baseline depends on OpenBLAS's threads: ARX's least squares (420 × 2) took 4.5 ms with
the default threads and 0.45 ms with ``OPENBLAS_NUM_THREADS=1`` on this 2-core machine (OE and
BJ the same either way), so the ratios are printed with the variable's value; the fits now run
with one BLAS thread themselves (``clid_ros.core.blas``).

    python benchmarks/rivera_example2.py              # 50 seeds per cell
    python benchmarks/rivera_example2.py --seeds 2    # a smoke run (a few seconds)
"""

from __future__ import annotations

import argparse
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.signal import lfilter

import clid_ros
from clid_ros.core import direct
from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.estimators import ALGORITHM_TITLES, EstimatorConfig, identify
from clid_ros.core.scenarios import Setup, build
from clid_ros.core.validation import validate

#: the direct methods of the table, and those added when ``clid_ros.core.direct`` has them
BASE_METHODS = ("arx", "oe", "bj")
EXTRA_METHODS = ("two-stage", "indirect", "iv")
#: where the closed-loop approaches live: ``core.direct.CLOSED_LOOP_METHODS`` (run by
#: ``identify_closed_loop``), or ``DIRECT_METHODS`` (run by ``identify_direct``)
CLOSED_LOOP = tuple(getattr(direct, "CLOSED_LOOP_METHODS", ()))
AVAILABLE = BASE_METHODS + tuple(
    m for m in EXTRA_METHODS if m in direct.DIRECT_METHODS or m in CLOSED_LOOP
)
#: the default table: seed 000's methods (indirect and IV on request: ``--methods``; the DMC's
#: RST is of high degree, so the indirect approach's closed-loop OE is large and slow)
DEFAULT_METHODS = tuple(m for m in (*BASE_METHODS, "two-stage") if m in AVAILABLE)
TITLES = {"arx": "ARX", "oe": "OE", "bj": "BJ", "two-stage": "two-stage", "indirect": "indirect",
          "iv": "IV"}  # fmt: skip
LAMBDAS = (20.0, 3.0, 0.5)
INJECTIONS = ("setpoint", "actuator")
NA, NB, D = 1, 1, 1
#: the methods whose fit needs the controller (the rest are timed without the validation)
NEEDS_CONTROLLER = ("indirect",)
#: settling band of the true step response
SETTLING = 0.02


def gain_and_tau(A: np.ndarray, B: np.ndarray, ts: float) -> tuple[float, float]:
    """``K = B(1)/A(1)`` and, for a first-order ``A = 1 + a1 q⁻¹``, ``τ = −T/ln(−a1)``."""
    a = np.asarray(A, float)
    den = float(np.sum(a))
    k = float(np.sum(B)) / den if den != 0.0 else math.nan
    tau = -ts / math.log(-a[1]) if a.size == 2 and 0.0 < -a[1] < 1.0 else math.nan
    return k, tau


def settling_samples(A: np.ndarray, B: np.ndarray, horizon: int = 10_000) -> int:
    """Samples until the step response of ``B/A`` stays within ``SETTLING`` of its final value."""
    s = lfilter(B, A, np.ones(horizon))
    final = float(np.sum(B) / np.sum(A))
    outside = np.flatnonzero(np.abs(s - final) > SETTLING * abs(final))
    return int(outside[-1]) + 2 if outside.size else 1


def step_rms(A: np.ndarray, B: np.ndarray, truth: np.ndarray, n: int) -> float:
    """RMS difference of the step responses of ``B/A`` and the true one over ``n`` samples."""
    s = lfilter(B, A, np.ones(n))
    return float(np.sqrt(np.mean((s - truth) ** 2)))


Fit = Callable[[Setup, LoopData], tuple[np.ndarray, np.ndarray, bool, float]]


def _validated(setup: Setup, data: LoopData, A: Any, B: Any) -> bool:
    """The closed-loop uncorrelation verdict of ``B/A`` on all of ``data`` (what
    ``identify_direct`` and ``clid identify`` report, with ``history`` = all samples)."""
    v = validate(A, B, setup.predictor_controller, data.y, data.excitation(), na=NA, nb=NB, d=D)
    return v.verdicts["uncorrelation"] == "pass"


def identify_any(data: LoopData, method: str, ctrl: Any, injection: str) -> dict[str, Any]:
    """The result JSON of ``method`` (first order, one sample of delay, BJ's ``nc = nd = 1``)."""
    if method in CLOSED_LOOP:
        return direct.identify_closed_loop(data, method, na=NA, nb=NB, d=D, controller=ctrl,
                                           injection=injection, history=len(data.y))  # fmt: skip
    return direct.identify_direct(data, method, na=NA, nb=NB, d=D, controller=ctrl,
                                  injection=injection, history=len(data.y), nc=1,
                                  nd=1)  # fmt: skip


def fit_direct(method: str) -> Fit:
    """``identify_direct``; timed without its validation (~30 ms, 50x an ARX fit): the fit runs
    without the controller and the model is validated here, except for a method that needs the
    controller for the fit (``NEEDS_CONTROLLER``), whose validation time is subtracted."""

    def fit(setup: Setup, data: LoopData) -> tuple[np.ndarray, np.ndarray, bool, float]:
        ctrl = setup.predictor_controller if method in NEEDS_CONTROLLER else None
        t = time.perf_counter()
        res = identify_any(data, method, ctrl, setup.injection)
        dt = time.perf_counter() - t
        A, B = np.asarray(res["A"]), np.asarray(res["B"])
        t = time.perf_counter()
        ok = _validated(setup, data, A, B)
        if ctrl is not None:
            dt -= time.perf_counter() - t
        return A, B, ok, dt

    return fit


def fit_cloe(alg: str) -> Fit:
    def fit(setup: Setup, data: LoopData) -> tuple[np.ndarray, np.ndarray, bool, float]:
        t = time.perf_counter()
        est, _ = identify(EstimatorConfig(alg, NA, NB, D), setup.predictor_controller, data.y,
                          data.excitation(), data.u)  # fmt: skip
        m = est.model()
        dt = time.perf_counter() - t
        A, B = np.asarray(m.A), np.asarray(m.B)
        return A, B, _validated(setup, data, A, B), dt

    return fit


def cell(x: np.ndarray) -> str:
    ok = x[np.isfinite(x)]
    return f"{ok.mean():>8.3f} ±{ok.std():.3f}" if ok.size else f"{'n/a':>15}"


def bias_sigma(x: np.ndarray, truth: float) -> str:
    ok = x[np.isfinite(x)]
    sd = ok.std() if ok.size > 1 else 0.0
    return f"{(ok.mean() - truth) / sd:>+8.2f}" if sd > 0 else f"{'n/a':>8}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50, help="noise realisations per cell")
    ap.add_argument("--cloe", default="afcloe", choices=["afcloe", "cloe", "fcloe", "xcloe"],
                    help="the CLOE-family member of the table (default afcloe)")  # fmt: skip
    ap.add_argument("--methods", default=",".join(DEFAULT_METHODS),
                    help=f"comma-separated, of {', '.join(AVAILABLE)} (ARX always: the time "
                    f"baseline; default {','.join(DEFAULT_METHODS)})")  # fmt: skip
    args = ap.parse_args()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in methods if m not in AVAILABLE]
    if bad:
        ap.error(f"--methods: {', '.join(bad)} not among {', '.join(AVAILABLE)}")
    t0 = time.perf_counter()
    fits = {m: fit_direct(m) for m in dict.fromkeys(["arx", *methods])}
    fits[args.cloe] = fit_cloe(args.cloe)
    titles = dict(TITLES, **{args.cloe: ALGORITHM_TITLES.get(args.cloe, args.cloe)})
    warm = build("fopdt_mpc", seed=0)
    warm_data = simulate(warm)
    for fit in fits.values():  # compile/cache-load the kernels outside the timed runs
        fit(warm, warm_data)
    truth_A, truth_B = warm.truth.A, warm.truth.B
    ts = warm.sample_time
    k_true, tau_true = gain_and_tau(truth_A, truth_B, ts)
    n_settle = settling_samples(truth_A, truth_B)
    truth_step = lfilter(truth_B, truth_A, np.ones(n_settle))
    print(f"Rivera Example 2 (seed 000): e^(-0.1s)/(s+1), T = {ts:g}, N = {warm.samples}, DMC p=50 "
          f"m=5 Gamma=1, {args.seeds} noise seeds per cell; true K = {k_true:.3f}, tau = "
          f"{tau_true:.3f}; step error = RMS over t_s = {n_settle * ts:.1f} (2 %); "
          f"code: {clid_ros.__file__}")  # fmt: skip
    print("bias/sd: (mean - true) / sd over the seeds (|.| > 2/sqrt(seeds) = "
          f"{2 / math.sqrt(args.seeds):.2f} is significant); pass: closed-loop uncorrelation "
          "test; time: median per identification (the fit) / ARX's; OPENBLAS_NUM_THREADS="
          f"{os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")  # fmt: skip
    head = (f"{'injection':<10}{'Lambda':>7}  {'method':<10}{'K':>15}{'bias/sd':>8}"
            f"{'tau':>16}{'bias/sd':>8}{'step RMS':>16}{'pass':>8}{'time':>7}")  # fmt: skip
    print(head)
    for inj in INJECTIONS:
        for lam in LAMBDAS:
            res: dict[str, list[tuple[float, float, float, bool, float]]] = {m: [] for m in fits}
            for seed in range(args.seeds):
                setup = build("fopdt_mpc", injection=inj, seed=seed,
                              overrides={"controller": {"lam": lam}})  # fmt: skip
                data = simulate(setup)
                for m, fit in fits.items():
                    A, B, ok, dt = fit(setup, data)
                    k, tau = gain_and_tau(A, B, ts)
                    res[m].append((k, tau, step_rms(A, B, truth_step, n_settle), ok, dt))
            t_ref = float(np.median([row[4] for row in res["arx"]]))
            for m in fits:
                arr = np.array(res[m], dtype=float)
                print(f"{inj:<10}{lam:>7g}  {titles[m]:<10}{cell(arr[:, 0])}"
                      f"{bias_sigma(arr[:, 0], k_true)} {cell(arr[:, 1])}"
                      f"{bias_sigma(arr[:, 1], tau_true)} {cell(arr[:, 2])}"
                      f"{int(arr[:, 3].sum()):>5d}/{args.seeds:<2d}"
                      f"{np.median(arr[:, 4]) / t_ref:>7.1f}")  # fmt: skip
    print(f"\nARX median time per identification {1e3 * t_ref:.2f} ms (last cell); "
          f"({time.perf_counter() - t0:.1f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
