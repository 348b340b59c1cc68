"""Parameters every simulation node shares: which scenario, injection point, seed, clock mode."""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from ..core.errors import ParameterError
from ..core.scenarios import Setup, build, scenario_names
from . import common as c


def declare_scenario(node: Node) -> dict[str, Any]:
    names = ", ".join(scenario_names())
    p = {
        "scenario": c.declare(node, "scenario", "simubf", f"benchmark scenario ({names})",
                              read_only=True),
        "injection": c.declare(node, "injection", "",
                               "excitation injection point: setpoint | actuator "
                               "('' = the scenario's default)", read_only=True),
        "seed": c.declare(node, "seed", 0, "noise seed of the simulated plant", read_only=True,
                          int_range=(0, 2**31 - 1)),
        "samples": c.declare(node, "samples", 0,
                             "samples to run (0 = the scenario's default, -1 = unlimited)",
                             read_only=True, int_range=(-1, 2**31 - 1)),
        "sample_time": c.declare(node, "sample_time", 0.0,
                                 "sample period [s] (0 = the scenario's; a continuous plant is "
                                 "re-sampled by ZOH)", read_only=True, float_range=(0.0, 1e6)),
        "mode": c.declare(node, "mode", "lockstep",
                          "clock: lockstep (deterministic, as fast as DDS allows) or realtime "
                          "(timers at the sample period)", read_only=True),
    }  # fmt: skip
    if p["scenario"] not in scenario_names():
        raise ParameterError(f"scenario must be one of {names}, got {p['scenario']!r}")
    if p["injection"] not in ("", "setpoint", "actuator"):
        raise ParameterError(f"injection must be setpoint or actuator, got {p['injection']!r}")
    if p["mode"] not in c.MODES:
        raise ParameterError(f"mode must be lockstep or realtime, got {p['mode']!r}")
    return p


def setup_from_params(
    node: Node, p: dict[str, Any], overrides: dict[str, Any] | None = None
) -> Setup:
    samples = p["samples"] if p["samples"] > 0 else None
    over = dict(overrides or {})
    if p.get("sample_time"):
        over["sample_time"] = p["sample_time"]
    return build(
        p["scenario"], injection=p["injection"] or None, seed=p["seed"], samples=samples,
        overrides=over or None,
    )  # fmt: skip
