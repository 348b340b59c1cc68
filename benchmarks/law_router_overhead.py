"""Per-message cost of the estimator's law routing (``LawRouter.add``: the replay ring and the
routing to the identification of each message's law, issue 13) against ``OnlineIdentifier.add``
alone (the path before switches), in this process: 20,000 samples of SIMUBF (y and u messages,
T = 1 ms, AF-CLOE 2/2), three repetitions; prints µs per message of both and their ratio, and
checks both give the same θ̂ bit for bit.

    nice -n 10 python benchmarks/law_router_overhead.py
"""

from __future__ import annotations

import time

import numpy as np

from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.online import LawRouter, LawRun, OnlineIdentifier, OnlineSettings
from clid_ros.core.scenarios import build

SAMPLES = 20_000


def main() -> None:
    setup = build("simubf", seed=1, samples=SAMPLES)
    d = simulate(setup)
    msgs: list[tuple[str, int, dict[str, float]]] = []
    for k in range(SAMPLES):
        msgs.append(("y", k * 1_000_000, {"y": float(d.y[k])}))
        msgs.append(("u", k * 1_000_000, {"u": float(d.u[k]), "r": float(d.r[k]), "x": 0.0}))

    def make() -> OnlineIdentifier:
        return OnlineIdentifier(OnlineSettings(config=EstimatorConfig("afcloe", 2, 2, 0),
                                               controller=setup.predictor_controller,
                                               sample_time=0.001))  # fmt: skip

    make().add(*msgs[0])  # the kernel loaded
    for _ in range(3):
        alone = make()
        t = time.perf_counter()
        for m in msgs:
            alone.add(*m)
        t_alone = time.perf_counter() - t
        router = LawRouter()
        router.start(LawRun(make()))
        t = time.perf_counter()
        for m in msgs:
            router.add(*m)
        t_router = time.perf_counter() - t
        assert router.current is not None
        assert np.array_equal(alone.estimator.theta, router.current.ident.estimator.theta)
        n = len(msgs)
        print(f"OnlineIdentifier.add {t_alone / n * 1e6:.2f} us/msg, LawRouter.add "
              f"{t_router / n * 1e6:.2f} us/msg, ratio {t_router / t_alone:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
