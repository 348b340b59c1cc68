"""Benchmark scenarios as data, and the one generic builder that turns them into objects.

A scenario is a plain dictionary (what a YAML file would hold): the plant, the controller, the
excitation, the default number of samples and the default model structure, with per-injection
overrides. :func:`build` resolves it into a :class:`Setup` of ready objects; there is no
scenario-specific code path anywhere else.

* ``simubf`` — Landau, 001_d05c7d16d2c69aac.txt "DEMOCLID" / "File SIMUBF":
  ``A = 1 − 1.5q⁻¹ + 0.7q⁻²``, ``B = q⁻¹ + 0.5q⁻²``, ``d = 0``, ``C = 1 + 1.6q⁻¹ + 0.9q⁻²``; RST
  ``R = 0.8659 − 1.2763q⁻¹ + 0.5204q⁻²``, ``S = 1 − 0.6283q⁻¹ − 0.3717q⁻²``, ``T = 0.11``; PRBS on
  the reference; N = 1024; noise scaled so that the closed-loop error variance
  ``R(0) = σ²‖C S / P‖²₂ = 0.032`` (the table's 0.031–0.032). The PRBS (10 registers, divider 1, ±1)
  is our choice: the seed does not give it.
* ``fopdt_mpc`` — Rivera, 000_fd42851cc57276d6.txt "Example 2": ``e^{−0.1s}/(s+1)`` sampled at T =
  0.1 (ZOH), unconstrained DMC ``p = 50``, ``m = 5``, ``Γ = 1``, ``Λ = 3`` (setpoint injection) or
  ``0.5`` (actuator injection), PRBS from Rivera's rule (τ = 1.05, α_s = 2, β_s = 3 → T_sw = 1.4,
  n_r = 4, 21-min cycle), ±1.5 at the setpoint or ±1.0 at the manipulated variable, two cycles,
  white measurement noise of the same variance in both cases (σ = 0.1, our choice).
* ``itcli5`` — Rivera, 000_fd42851cc57276d6.txt "ITCLI": ``1/(s+1)^5`` under an IMC-tuned PID (FOPDT
  by Skogestad's half rule: k = 1, τ = 1.5, θ = 3.5; λ = θ), ``y = p(q)(u + n1) + n2`` with white
  input and output disturbances; T = 1 (our choice), PRBS from Rivera's rule with τ_dom = 5.
* ``integrator`` — a plant with an integrator (Landau, 001_d05c7d16d2c69aac.txt, "Appendix":
  closed-loop identification of systems with integrators): a DC-motor-like position loop
  ``1/(s (0.5 s + 1))`` sampled at T = 0.1 s (ZOH: ``A = (1 − q⁻¹)(1 − 0.81873q⁻¹)``,
  ``B = 0.0093654q⁻¹ + 0.0087615q⁻²``) under an RST placed by ``design_rst`` on the known plant
  (ω0 = 3 rad/s, ζ = 0.9, no integrator in S: the plant has one; closed-loop poles
  0.7569 ± 0.0995j and 0, |z| = 0.763, modulus margin 0.81), PRBS ±1 at the setpoint (8 registers,
  divider 2), white measurement noise σ = 0.005 (our choice); ``"integrator": true``: identified
  without the integrator (``na = 1``, ``nb = 2``, ``d = 0``) on the output variations
  (:mod:`clid_ros.core.integrator`), the estimator's ``integrator`` default.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import ParameterError
from .poly import RST, TransferFunction, char_poly, h2_norm_sq, pmul

if TYPE_CHECKING:  # imported where a scenario is built: `clid info` and the CLI's parser
    # need only the names and specs, and these bring in scipy.signal (0.6 s)
    from .controllers import Controller
    from .estimators import PlantModel
    from .excitation import Excitation
    from .plants import DiscretePlant

INJECTIONS = ("setpoint", "actuator")

SCENARIOS: dict[str, dict[str, Any]] = {
    "simubf": {
        "description": "Landau's SIMUBF benchmark (seed 001): ARMAX plant under an RST controller",
        "sample_time": 1.0,
        "samples": 1024,
        "injection": "setpoint",
        "setpoint": 0.0,
        "plant": {
            "type": "armax",
            "A": [1.0, -1.5, 0.7],
            "B": [0.0, 1.0, 0.5],
            "C": [1.0, 1.6, 0.9],
            "cl_error_variance": 0.032,
        },
        "controller": {
            "kind": "rst",
            "R": [0.8659, -1.2763, 0.5204],
            "S": [1.0, -0.6283, -0.3717],
            "T": [0.11],
        },
        "excitation": {"kind": "prbs", "registers": 10, "divider": 1, "amplitude": 1.0},
        "model": {"na": 2, "nb": 2, "d": 0, "nc": 2},
        "injections": {"actuator": {"excitation": {"amplitude": 0.25}}},
    },
    "fopdt_mpc": {
        "description": "Rivera's example 2 (seed 000): e^{-0.1s}/(s+1), T=0.1, unconstrained DMC",
        "sample_time": 0.1,
        "cycles": 2,
        "injection": "setpoint",
        "setpoint": 0.0,
        "plant": {
            "type": "continuous",
            "num": [1.0],
            "den": [1.0, 1.0],
            "dead_time": 0.1,
            "sigma": 0.1,
        },
        "controller": {
            "kind": "dmc",
            "p": 50,
            "m": 5,
            "gamma": 1.0,
            "lam": 3.0,
            "model_horizon": 60,
        },
        "excitation": {
            "kind": "prbs",
            "amplitude": 1.5,
            "design": {"tau_dom_low": 1.05, "tau_dom_high": 1.05, "alpha_s": 2.0, "beta_s": 3.0},
        },
        "model": {"na": 1, "nb": 1, "d": 1, "nc": 1},
        "injections": {
            "actuator": {"controller": {"lam": 0.5}, "excitation": {"amplitude": 1.0}},
        },
    },
    "itcli5": {
        "description": "ITCLI fifth-order plant 1/(s+1)^5 under an IMC-tuned PID (seed 000)",
        "sample_time": 1.0,
        "cycles": 6,
        "injection": "setpoint",
        "setpoint": 0.0,
        "plant": {
            "type": "continuous",
            "num": [1.0],
            "den": [1.0, 5.0, 10.0, 10.0, 5.0, 1.0],
            "dead_time": 0.0,
            "sigma": 0.05,
            "sigma_u": 0.05,
        },
        "controller": {
            "kind": "pid",
            "tuning": "imc_half_rule",
            "lam": 3.5,
            "time_constants": [1.0, 1.0, 1.0, 1.0, 1.0],
        },
        "excitation": {
            "kind": "prbs",
            "amplitude": 1.0,
            "design": {"tau_dom_low": 5.0, "tau_dom_high": 5.0, "alpha_s": 2.0, "beta_s": 3.0},
        },
        "model": {"na": 3, "nb": 3, "d": 0, "nc": 3},
        "injections": {"actuator": {"excitation": {"amplitude": 0.5}}},
    },
    "integrator": {
        "description": "DC-motor-like position loop 1/(s(0.5s+1)), T=0.1, RST (seed 001 appendix)",
        "sample_time": 0.1,
        "samples": 2048,
        "injection": "setpoint",
        "setpoint": 0.0,
        "integrator": True,
        "plant": {
            "type": "continuous",
            "num": [1.0],
            "den": [0.5, 1.0, 0.0],
            "dead_time": 0.0,
            "sigma": 0.005,
        },
        "controller": {
            "kind": "rst",
            "R": [17.23029512683032, -13.422453301735041],
            "S": [1.0, 0.14363876096660422],
            "T": [3.8078418250952857],
        },
        "excitation": {"kind": "prbs", "registers": 8, "divider": 2, "amplitude": 1.0},
        "model": {"na": 1, "nb": 2, "d": 0, "nc": 1},
        "injections": {"actuator": {"excitation": {"amplitude": 5.0}}},
    },
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out


def scenario_spec(name: str, injection: str | None = None) -> dict[str, Any]:
    """The scenario's data with the overrides of ``injection`` applied."""
    if name not in SCENARIOS:
        raise ParameterError(f"scenario must be one of {', '.join(SCENARIOS)}, got {name!r}")
    spec = SCENARIOS[name]
    inj = spec["injection"] if injection is None else injection
    if inj not in INJECTIONS:
        raise ParameterError(f"injection must be 'setpoint' or 'actuator', got {inj!r}")
    out = _merge({k: v for k, v in spec.items() if k != "injections"},
                 spec.get("injections", {}).get(inj, {}))  # fmt: skip
    out["injection"] = inj
    out["name"] = name
    return out


@dataclass
class Setup:
    """A scenario resolved into objects, ready to run (``clid simulate`` or the nodes)."""

    name: str
    injection: str
    sample_time: float
    samples: int
    setpoint: float
    plant: DiscretePlant
    controller: Controller
    excitation: Excitation
    truth: PlantModel
    model: dict[str, int]
    spec: dict[str, Any]

    @property
    def predictor_controller(self) -> RST:
        """The RST the CLOE predictor needs: the controller's, with ``T = S`` at the actuator."""
        return self.controller.to_rst().for_injection(self.injection)


def _plant_polys(p: dict[str, Any], ts: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if p["type"] == "armax":
        return (np.asarray(p["B"], float), np.asarray(p["A"], float), np.asarray(p["C"], float))
    if p["type"] == "continuous":
        from .plants import zoh_discretize

        B, A = zoh_discretize(p["num"], p["den"], ts, p.get("dead_time", 0.0))
        return B, A, np.array([1.0])
    raise ParameterError(f"plant type must be 'armax' or 'continuous', got {p['type']!r}")


def _controller(c: dict[str, Any], B: np.ndarray, A: np.ndarray, ts: float) -> Controller:
    from .controllers import half_rule_fopdt, imc_pid_fopdt, make_controller

    c = dict(c)
    kind = c.pop("kind")
    if kind == "dmc" and "step_response" in c:  # a given model replaces the plant's
        for key in ("B", "A", "model_horizon"):
            c.pop(key, None)
    if kind == "pid" and "tuning" in c and any(k in c for k in ("kp", "ki", "kd", "ti", "td")):
        for key in ("tuning", "lam", "time_constants", "delay"):  # given gains replace the tuning
            c.pop(key, None)
    if kind == "dmc" and "step_response" not in c:
        c.setdefault("B", B.tolist())
        c.setdefault("A", A.tolist())
    if kind == "pid" and c.get("tuning") == "imc_half_rule":
        k, tau, theta = half_rule_fopdt(1.0, c.pop("time_constants"), c.pop("delay", 0.0))
        c.pop("tuning")
        return imc_pid_fopdt(k, tau, theta, c.pop("lam"), ts, **c)
    if kind == "pid":
        c.setdefault("sample_time", ts)
    return make_controller(kind, **c)


def _resolved_spec(
    name: str, injection: str | None, overrides: dict[str, Any] | None
) -> dict[str, Any]:
    """The scenario's data with the ``injection`` overrides, then ``overrides`` (a controller or
    excitation of another kind replaces the scenario's instead of being merged into it)."""
    spec = scenario_spec(name, injection)
    if overrides:
        overrides = dict(overrides)
        for part, key in (("controller", "kind"), ("excitation", "kind")):
            new = overrides.get(part)
            if isinstance(new, dict) and new.get(key, spec[part][key]) != spec[part][key]:
                spec[part] = copy.deepcopy(new)  # another kind: replace, do not merge
                del overrides[part]
        spec = _merge(spec, overrides)
    return spec


def build_controller(
    name: str, *, injection: str | None = None, overrides: dict[str, Any] | None = None
) -> Controller:
    """The controller :func:`build` makes for these arguments, without the rest of the setup
    (a law set at runtime: its plant noise level, computed under the scenario's controller,
    and its excitation do not matter)."""
    spec = _resolved_spec(name, injection, overrides)
    ts = float(spec["sample_time"])
    B, A, _ = _plant_polys(spec["plant"], ts)
    return _controller(spec["controller"], B, A, ts)


def build(
    name: str,
    *,
    injection: str | None = None,
    seed: int = 0,
    samples: int | None = None,
    overrides: dict[str, Any] | None = None,
) -> Setup:
    """Resolve scenario ``name`` (with ``injection`` overrides, then ``overrides``) into objects."""
    from .estimators import PlantModel
    from .excitation import make_excitation, rivera_prbs_design
    from .plants import DiscretePlant

    spec = _resolved_spec(name, injection, overrides)
    ts = float(spec["sample_time"])
    p = spec["plant"]
    B, A, C = _plant_polys(p, ts)
    ctrl = _controller(spec["controller"], B, A, ts)
    rst = ctrl.to_rst()
    sigma = float(p.get("sigma", 0.0))
    if "cl_error_variance" in p:
        # R(0) of the true model is sigma² ‖C S / P‖²₂ (ε_CL = C S / P e;
        # 001_d05c7d16d2c69aac.txt, "CLOE analysis – Stochastic environment")
        P = char_poly(A, B, rst.for_injection(spec["injection"]))
        sigma = math.sqrt(p["cl_error_variance"] / h2_norm_sq(TransferFunction(pmul(C, rst.S), P)))
    plant = DiscretePlant(
        B, A, C=C, D=A if p["type"] == "armax" else [1.0], sigma=sigma,
        sigma_u=float(p.get("sigma_u", 0.0)), seed=seed, sample_time=ts,
    )  # fmt: skip
    e = dict(spec["excitation"])
    kind = e.pop("kind")
    cycle_samples: int | None = None
    if "design" in e:
        design = rivera_prbs_design(sample_time=ts, **e.pop("design"))
        e["registers"] = design.registers
        e["divider"] = design.divider
        cycle_samples = design.cycle_samples
    exc = make_excitation(kind, **e)
    if cycle_samples is None:
        cycle_samples = exc.period_samples
    if samples is None:
        samples = int(spec["samples"]) if "samples" in spec else int(spec["cycles"]) * cycle_samples
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 10:
        raise ParameterError(f"samples must be an integer >= 10, got {samples!r}")
    m = spec["model"]
    truth = PlantModel(A=A, B=B, d=int(np.argmax(B != 0)) - 1, C=C)
    return Setup(
        name=name, injection=spec["injection"], sample_time=ts, samples=samples,
        setpoint=float(spec.get("setpoint", 0.0)), plant=plant, controller=ctrl, excitation=exc,
        truth=truth, model={k: int(v) for k, v in m.items()}, spec=spec,
    )  # fmt: skip
