"""Seed 002's iteration on the core alone, over many seeds: how close the deployed controllers'
closed loops on the *true* plant come to their designs (the figure ``clid launch --iterate``
reports live), per scenario.

Each identification runs on a fresh simulation of the scenario under the controller in force
(``clid_ros.core.closedloop.simulate``, from rest: the live loop runs on without a restart),
identified by ``run_identification`` exactly as ``clid identify`` does; the designer's decisions
are :class:`clid_ros.core.iteration.Iteration`'s, the ones the ``designer`` node makes.

    python benchmarks/iteration_table.py [--scenario simubf] [--seeds 10] [--samples N]
        [--algorithm xcloe] [--authority FROM:TO] [--iterations K]

Prints, per seed, the dominant-pole distance per iteration and the modulus margin on the true
plant, then the mean / worst of the last iteration's distance and the worst margin.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.iteration import Iteration, Segment, scenario_iteration, true_plant_check
from clid_ros.core.scenarios import build


def run(
    name: str,
    seed: int,
    samples: int | None,
    algorithm: str,
    authority: tuple[float, float] | None,
    iterations: int,
) -> tuple[Iteration, list[dict]]:
    setup = build(name)
    st, c0, m0 = scenario_iteration(setup, iterations=iterations, initial_model_error=0.5,
                                    authority=authority)  # fmt: skip
    it = Iteration(st, c0, m0)
    d = c0
    k = 0
    while not it.done and k < 3 * (iterations + 1):
        ctrl = {"kind": d.controller["type"], **d.controller["settings"]}
        s = build(name, overrides={"controller": ctrl}, seed=1000 * seed + k, samples=samples)
        k += 1
        data = simulate(s)
        m = s.model
        cfg = EstimatorConfig(algorithm=algorithm, na=m["na"], nb=m["nb"], d=m["d"],
                              nc=m.get("nc", m["na"]))  # fmt: skip
        _, _, res = run_identification(data, IdentifyRequest(
            config=cfg, controller=s.predictor_controller, injection=s.injection))  # fmt: skip
        nxt = it.evaluate(res, Segment(y=data.y, u=data.u, x=data.excitation()))
        if nxt is not None:
            d = nxt
    checks = [true_plant_check(e, setup.truth.A, setup.truth.B) for e in it.entries]
    return it, checks


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="simubf")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--algorithm", default="xcloe")
    p.add_argument("--authority", default=None)
    p.add_argument("--iterations", type=int, default=3)
    a = p.parse_args()
    auth = tuple(float(v) for v in a.authority.split(":")) if a.authority else None
    last, worst_mm, first = [], [], []
    t0 = time.perf_counter()
    for seed in range(a.seeds):
        it, checks = run(a.scenario, seed, a.samples, a.algorithm, auth, a.iterations)  # type: ignore[arg-type]
        dist = [c["dominant_distance"] for c in checks]
        mm = [c["modulus_margin"] for c in checks]
        first.append(dist[0])
        last.append(dist[-1])
        worst_mm.append(min(mm))
        print(f"seed {seed:3d}: distance " + " ".join(f"{x:.4f}" for x in dist)
              + f" | dM true min {min(mm):.3f} | stable {all(c['stable'] for c in checks)} | "
              f"{it.reason}")  # fmt: skip
    print(f"{a.scenario} ({a.algorithm}, {a.samples or 'default'} samples, {a.seeds} seeds, "
          f"{time.perf_counter() - t0:.0f} s): first design distance mean {np.mean(first):.4f}; "
          f"last distance mean {np.mean(last):.4f}, worst {np.max(last):.4f}, "
          f"share <= 0.05: {np.mean(np.array(last) <= 0.05):.2f}; "
          f"worst true modulus margin {np.min(worst_mm):.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
