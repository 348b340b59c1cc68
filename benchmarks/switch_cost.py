"""Per-sample cost of keeping the past for a runtime law switch, and the cost of a switch.

``ControllerStep.answer`` appends ``(y, r, u_c)`` to a bounded deque per sample so that a law
switched in can be initialised from the loop's past (``ControllerStep.switch``). This prints,
per scenario controller, the time per answer of ``ControllerStep`` and of a baseline in the
same process — the same class with the answer of the code before the switch (no append) — and
their ratio, then the time of building a new law of the same kind and switching it in (``switch``:
initialise from the 512 kept samples).

    python benchmarks/switch_cost.py [--samples 20000] [--repeat 7]
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from clid_ros.core.closedloop import Answer, ControllerStep
from clid_ros.core.controllers import Controller, make_controller
from clid_ros.core.scenarios import build


class NoPastStep(ControllerStep):
    """The answer as it was before the switch existed (nothing kept)."""

    def answer(self, y: float, x: float) -> Answer:
        if not math.isfinite(x):
            x = 0.0
        r = self.setpoint if self.actuator else self.setpoint + x
        self.held = not math.isfinite(y)
        if self.held:
            self.nonfinite_y += 1
        else:
            self.u_c = self.controller.step(y, r)
        uc = self.u_c
        return Answer(uc + x if self.actuator else uc, uc, r, x, y)


def per_answer(cls: type[ControllerStep], scenario: str, ys: list[float], repeat: int) -> float:
    best = math.inf
    for _ in range(repeat):
        s = build(scenario)
        st = cls(s.controller, s.injection, 0.0)
        t = time.perf_counter()
        for y in ys:
            st.answer(y, 0.5)
        best = min(best, (time.perf_counter() - t) / len(ys))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    ys = np.random.default_rng(0).normal(size=args.samples).tolist()
    print(f"{'scenario':<10} {'kept past':>11} {'baseline':>11} {'ratio':>7} {'build+switch':>13}")
    for scenario in ("simubf", "itcli5", "fopdt_mpc"):
        # interleaved, best of repeat: the machine is shared
        new = min(per_answer(ControllerStep, scenario, ys, 1) for _ in range(args.repeat))
        base = min(per_answer(NoPastStep, scenario, ys, 1) for _ in range(args.repeat))
        s = build(scenario)
        st = ControllerStep(s.controller, s.injection, 0.0)
        for y in ys[:1000]:
            st.answer(y, 0.5)
        d = s.controller.description()
        t = time.perf_counter()
        for _ in range(20):
            st.switch(_other(d))
        sw = (time.perf_counter() - t) / 20
        print(f"{scenario:<10} {new * 1e6:>8.3f} us {base * 1e6:>8.3f} us {new / base:>7.3f} "
              f"{sw * 1e3:>10.3f} ms")  # fmt: skip


def _other(d: dict[str, Any]) -> Controller:
    """A law of the same kind that differs from ``d`` (so that the switch initialises it)."""
    settings = dict(d["settings"])
    if d["type"] == "rst":
        settings["T"] = [1.01 * v for v in settings["T"]]
    elif d["type"] == "pid":
        settings["kp"] = 1.01 * settings["kp"]
    else:
        settings["lam"] = 1.01 * settings["lam"]
    return make_controller(str(d["type"]), **settings)


if __name__ == "__main__":
    main()
