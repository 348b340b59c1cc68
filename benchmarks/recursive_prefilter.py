"""The prefilter L(q) on the recursive prediction-error forms against the batch fits (issue 15).

Rivera, 000_fd42851cc57276d6.txt, "Choice of prefilter L(q)": the fit is weighted by |L|²; a
band-pass over the loop's band keeps a disturbance outside it out of the criterion. Two data
sets, SIMUBF's closed loop (seed 001, setpoint PRBS), ``seeds`` noise seeds of ``samples``
samples each:

* ``simubf``: the scenario as it is (ARMAX noise ``C = 1 + 1.6q⁻¹ + 0.9q⁻²``);
* ``simubf-hf``: the same plant with a high-frequency disturbance instead,
  ``v = (1 − 0.95q⁻¹)⁴ e`` (ARMAX ``C = A (1 − 0.95q⁻¹)⁴``: gain 6e-6 at DC, 13 at Nyquist), the
  closed-loop error variance 0.1.

For each, RLS, RELS, RML and ROE (``clid_ros.core.online.OnlineIdentifier``, the live and
``clid identify`` path) and the batch ARMAX (``nc = 2``) and OE (``clid_ros.core.pem``), without
and with the prefilter ``butter:2:0.02:0.4`` (band 0.02–0.4 of Nyquist): the root-mean-square
error over the seeds of ``[a1, a2, b1, b2]`` against the true plant, and its norm.

    nice -n 10 .venv/bin/python benchmarks/recursive_prefilter.py [--seeds 20] [--samples 2048]
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from clid_ros.core import pem
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import MEASURED_INPUT, EstimatorConfig
from clid_ros.core.online import OnlineIdentifier, OnlineSettings
from clid_ros.core.poly import pmul
from clid_ros.core.prefilter import parse_prefilter
from clid_ros.core.scenarios import build

TRUE = np.array([-1.5, 0.7, 1.0, 0.5])
A = [1.0, -1.5, 0.7]
HIGH_PASS = pmul(pmul([1.0, -0.95], [1.0, -0.95]), pmul([1.0, -0.95], [1.0, -0.95]))
HF = {"plant": {"C": pmul(A, HIGH_PASS).tolist(), "cl_error_variance": 0.1}}
DATASETS: dict[str, dict[str, Any] | None] = {"simubf": None, "simubf-hf": HF}
PREFILTER = "butter:2:0.02:0.4"


def recursive(alg: str, data: Any, ctrl: Any, prefilter: Any) -> np.ndarray:
    ident = OnlineIdentifier(OnlineSettings(config=EstimatorConfig(alg, 2, 2, 0, nc=2),
                                            controller=ctrl, prefilter=prefilter))  # fmt: skip
    stamps = np.arange(data.y.size, dtype=np.int64) * 1_000_000_000
    ident.add_samples(stamps, data.y, data.u, data.r)
    m = ident.estimator.model()
    return np.r_[m.A[1:3], m.B[1:3]]


def batch(method: str, data: Any, prefilter: Any) -> np.ndarray:
    if method == "armax":
        m = pem.armax(data.y, data.u, 2, 2, 2, 0, prefilter=prefilter)
    else:
        m = pem.oe(data.y, data.u, 2, 2, 0, prefilter=prefilter)
    return np.r_[m.A[1:3], m.B[1:3]]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--samples", type=int, default=2048)
    args = ap.parse_args()
    spec = parse_prefilter(PREFILTER)
    methods = [*MEASURED_INPUT, "armax", "oe"]
    for name, over in DATASETS.items():
        err: dict[tuple[str, bool], list[np.ndarray]] = {}
        for seed in range(args.seeds):
            setup = build("simubf", seed=seed, samples=args.samples, overrides=over)
            data = simulate(setup)
            for pf in (None, spec):
                for meth in methods:
                    th = (recursive(meth, data, setup.predictor_controller, pf)
                          if meth in MEASURED_INPUT else batch(meth, data, pf))  # fmt: skip
                    err.setdefault((meth, pf is not None), []).append(th - TRUE)
        print(f"\n{name}: N = {args.samples}, {args.seeds} seeds; RMS error of "
              f"[a1, a2, b1, b2] (norm), without / with L = {PREFILTER}")  # fmt: skip
        for meth in methods:
            cells = []
            for with_pf in (False, True):
                e = np.sqrt(np.mean(np.square(err[(meth, with_pf)]), axis=0))
                cells.append(f"[{', '.join(f'{x:.3f}' for x in e)}] ({np.linalg.norm(e):.3f})")
            kind = "recursive" if meth in MEASURED_INPUT else "batch"
            print(f"  {meth:<6}{kind:<10} {cells[0]:<40} {cells[1]}")


if __name__ == "__main__":
    main()
