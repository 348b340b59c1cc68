"""Node settings declared once: one dataclass per node, each field a ROS parameter.

A field's metadata is its :class:`Setting`: ROS parameter name (dotted names such as ``pid.kp``
allowed), type, default, description, range or choices, whether it may change at runtime, and
the ``clid`` command-line flag that sets it, if any. Everything else is generated from these
classes:

* the ROS parameter declarations with their descriptors and validation
  (``clid_ros.nodes.common.declare_settings`` / ``watch_settings``);
* the estimator flags of ``clid identify``, ``clid launch`` and ``clid report``
  (:func:`add_flags`, :func:`from_args`) and the estimator configuration of both
  (:func:`estimator_config`);
* the node parameters ``clid launch`` passes (``clid_ros.launcher.make_plan``);
* the ``config/<scenario>.yaml`` parameter files (:func:`scenario_settings`,
  :func:`render_yaml`; ``python -m clid_ros.settings --write-config config/``), with
  ``wait_for_subscribers`` counted from the subscriptions the nodes really make
  (:func:`subscribed_topics`).

No ROS import: the CLI and the file generator work without rclpy.
"""

# ruff: noqa: RUF009 - the field helpers (setting, _unset, _wait) return dataclasses.field

from __future__ import annotations

import argparse
import contextlib
import math
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

from . import wire
from .core.alignment import DEFAULT_MAX_GAP
from .core.errors import ParameterError
from .core.estimators import (
    ALGORITHMS,
    DEFAULT_SCHEDULES,
    MEASURED_INPUT,
    EstimatorConfig,
    GainSchedule,
    default_schedule,
)
from .core.excitation import HARMONIC_GRIDS, Excitation, make_excitation
from .core.pidforms import DERIVATIVE_ON as PID_DERIVATIVE_ON
from .core.pidforms import FORMS as PID_FORMS
from .core.prefilter import parse_prefilter, refusal
from .core.scenarios import SCENARIOS, Setup, build, build_controller, scenario_spec
from .runtime.sched import MAX_PRIORITY

if TYPE_CHECKING:  # the controllers module (scipy.optimize) only where a law is built
    from .core.controllers import Controller

TYPES = ("bool", "int", "float", "str", "float[]", "str[]")
MODES = ("lockstep", "realtime")
INJECTIONS = ("", "setpoint", "actuator")
#: the commands whose estimator flags come from :class:`EstimatorSettings`
COMMANDS = ("identify", "launch", "report")


@dataclass(frozen=True)
class Setting:
    """One ROS parameter of a node (and the CLI flag that sets it, if any)."""

    name: str
    type: str
    default: Any
    description: str
    range: tuple[float, float] | None = None
    choices: tuple[str, ...] | None = None
    #: changeable while the node runs (validated, then applied); read-only otherwise
    runtime: bool = False
    #: the ``clid`` flag (``--lam1``) and the commands that have it
    flag: str | None = None
    commands: tuple[str, ...] = ()
    #: CLI help, when it should say more than the description
    help: str | None = None
    #: the parameter value meaning "not given" (the flag's default None maps to it)
    unset: Any = None
    #: a check of a value beyond its type, range and choices: raises ParameterError saying why
    #: (e.g. :func:`clid_ros.core.prefilter.parse_prefilter`)
    parse: Callable[[Any], Any] | None = None

    def check(self, value: Any) -> str | None:
        """Why ``value`` is not a valid value of this parameter, or None. (rclpy enforces type,
        range and read-only on its own; this is also used without ROS.)"""
        if value is None:
            return None if self.default is None else f"{self.name} must be set"
        ok = {
            "bool": lambda v: isinstance(v, bool),
            "int": lambda v: isinstance(v, int) and not isinstance(v, bool),
            "float": lambda v: isinstance(v, float),
            "str": lambda v: isinstance(v, str),
            "float[]": lambda v: all(isinstance(x, float) for x in v),
            "str[]": lambda v: all(isinstance(x, str) for x in v),
        }[self.type]
        if not ok(value):
            return f"{self.name} must be of type {self.type}, got {value!r}"
        if self.parse is not None:
            try:
                self.parse(value)
            except ParameterError as exc:
                return f"{self.name}: {exc}"
        if self.type in ("float", "float[]"):
            vals = [value] if self.type == "float" else list(value)
            if not all(math.isfinite(v) for v in vals):
                return f"{self.name} must be finite, got {value!r}"
        if self.unset is not None and value == self.unset:
            return None  # "not given": the meaning the setting documents (e.g. the default)
        if self.range is not None and not self.range[0] <= value <= self.range[1]:
            lo, hi = self.range
            also = "" if self.unset is None else f" (or {self.unset!r}: not given)"
            return f"{self.name} must be in [{lo}, {hi}]{also}, got {value!r}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name} must be {choice_text(self.choices)}, got {value!r}"
        return None

    @property
    def ros_range(self) -> tuple[float, float] | None:
        """The range the ROS parameter descriptor states: ``range`` widened to take the
        ``unset`` value (rclpy has no "this value or that range"; :meth:`check` is exact)."""
        if self.range is None or not isinstance(self.unset, (int, float)):
            return self.range
        return (min(self.range[0], self.unset), max(self.range[1], self.unset))

    @property
    def dest(self) -> str:
        """The argparse destination of the flag."""
        assert self.flag is not None
        return self.flag.lstrip("-").replace("-", "_")


def choice_text(choices: Sequence[str]) -> str:
    shown = [c if c else "''" for c in choices]
    return " or ".join(shown) if len(shown) == 2 else "one of " + ", ".join(shown)


def setting(name: str, type_: str, default: Any, description: str, **kw: Any) -> Any:
    """A dataclass field carrying its :class:`Setting`."""
    assert type_ in TYPES, type_
    spec = Setting(name, type_, default, description, **kw)
    return field(default=default, metadata={"setting": spec})


T = TypeVar("T")


def specs(cls: type | object) -> tuple[tuple[str, Setting], ...]:
    """``(attribute, Setting)`` of every field of a settings class (or object), in order."""
    return tuple((f.name, f.metadata["setting"]) for f in fields(cls)  # type: ignore[arg-type]
                 if "setting" in f.metadata)  # fmt: skip


def spec_of(cls: type | object, name: str) -> tuple[str, Setting]:
    """``(attribute, Setting)`` of the parameter ``name``."""
    for attr, s in specs(cls):
        if s.name == name:
            return attr, s
    raise KeyError(name)


def values(obj: object) -> dict[str, Any]:
    """``{parameter name: value}`` of a settings object."""
    return {s.name: getattr(obj, attr) for attr, s in specs(obj)}


def validate(obj: object) -> None:
    """Raise :class:`ParameterError` naming the first invalid setting of ``obj``."""
    for attr, s in specs(obj):
        reason = s.check(getattr(obj, attr))
        if reason is not None:
            raise ParameterError(reason)


def from_params(cls: type[T], params: Mapping[str, Any]) -> T:
    """A validated settings object from ``{parameter name: value}`` (others at their default)."""
    names = {s.name: attr for attr, s in specs(cls)}
    unknown = sorted(set(params) - set(names))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(unknown)}")
    obj = cls(**{names[k]: v for k, v in params.items()})
    validate(obj)
    return obj


# -- the settings of each node ------------------------------------------------------------------


def _wait(topic: str, before: str) -> Any:
    what = f"subscribers of {topic} to wait for before {before}"
    return setting("wait_for_subscribers", "int", 1, what, range=(0, 64))


@dataclass
class LoopSettings:
    """What the simulation nodes (plant, controller, excitation) share: the scenario they
    build, injection point, seed, length and clock."""

    scenario: str = setting("scenario", "str", "simubf",
                            f"benchmark scenario ({', '.join(SCENARIOS)})",
                            choices=tuple(SCENARIOS))  # fmt: skip
    injection: str = setting("injection", "str", "", "excitation injection point: setpoint | "
                             "actuator ('' = the scenario's default)",
                             choices=INJECTIONS)  # fmt: skip
    seed: int = setting("seed", "int", 0, "noise seed of the simulated plant",
                        range=(0, 2**31 - 1))  # fmt: skip
    samples: int = setting("samples", "int", 0,
                           "samples to run (0 = the scenario's default, -1 = unlimited)",
                           range=(-1, 2**31 - 1))  # fmt: skip
    sample_time: float = setting("sample_time", "float", 0.0,
                                 "sample period [s] (0 = the scenario's; a continuous plant is "
                                 "re-sampled by ZOH)", range=(0.0, 1e6))  # fmt: skip
    mode: str = setting("mode", "str", "lockstep",
                        "clock: lockstep (deterministic, as fast as DDS allows) or realtime "
                        "(timers at the sample period)", choices=MODES)  # fmt: skip

    def build_setup(self, overrides: Mapping[str, Any] | None = None) -> Setup:
        """The scenario resolved with these settings (and the node's ``overrides``)."""
        over = dict(overrides or {})
        if self.sample_time:
            over["sample_time"] = self.sample_time
        return build(self.scenario, injection=self.injection or None, seed=self.seed,
                     samples=self.samples if self.samples > 0 else None,
                     overrides=over or None)  # fmt: skip


def _status_wait() -> Any:
    return setting(
        "wait_for_status_subscribers", "int", 1,
        "realtime: subscribers of clid/status/plant (the excitation on the plant's grid) to wait "
        "for before the first sample", range=(0, 64))  # fmt: skip


def _start_delay() -> Any:
    return setting(
        "realtime_start_delay", "float", 0.0,
        "realtime: seconds between 'everything matched' and the first sample",
        range=(0.0, 60.0))  # fmt: skip


def _hold_fraction() -> Any:
    return setting(
        "hold_fraction", "float", 0.0,
        "fraction of the controller's answers the plant holds at random, as if late (a test "
        "of the real-time defect, seeded by seed; 0 = none)", range=(0.0, 0.99))  # fmt: skip


@dataclass
class PlantSettings(LoopSettings):
    wait_for_subscribers: int = _wait("clid/y", "the first sample")
    wait_for_status_subscribers: int = _status_wait()
    realtime_start_delay: float = _start_delay()
    hold_fraction: float = _hold_fraction()


#: the range of the loop's signal levels a user may set at runtime (the controller's setpoint,
#: the excitation's amplitude): wide for any physical unit, far from where the estimator's
#: squares overflow (``setpoint = 1e308`` was accepted and made it diverge)
RUNTIME_SIGNAL_RANGE = (-1e6, 1e6)


def _unset(name: str, type_: str, what: str, **kw: Any) -> Any:
    return setting(name, type_, None, what, **kw)


def _law(name: str, type_: str, what: str) -> Any:
    """A parameter of the controller law: runtime (a new law, set in one call, is validated as
    a whole and switched in bumplessly at the next sample boundary; README, "controller")."""
    return _unset(name, type_, what + " (runtime)", runtime=True)


#: the parameter groups of the controller law (with ``type``)
LAW_GROUPS = ("pid", "dmc", "rst")


#: parameters of a law group that are no parameter of the law (the node's, read-only)
NOT_LAW = frozenset({"dmc.model_source"})
#: ``dmc.model_source`` choices: the ``dmc.*`` parameters (today's behaviour), or the step
#: response the estimator identifies (``clid/estimator/step_response``, issue 14)
MODEL_SOURCES = ("parameter", "identified")


def is_law_parameter(name: str) -> bool:
    """``type`` and every ``pid.*``, ``dmc.*``, ``rst.*`` parameter (but :data:`NOT_LAW`)."""
    return name == "type" or (name.partition(".")[0] in LAW_GROUPS and name not in NOT_LAW)


@dataclass
class ControllerSettings(LoopSettings):
    """The controller type and its settings override the scenario's when set."""

    wait_for_subscribers: int = _wait("clid/u", "the first answer")
    wait_for_excitation: bool = setting(
        "wait_for_excitation", "bool", True,
        "realtime: announce readiness (the description the plant waits for) only once "
        "clid/excitation has a publisher")  # fmt: skip
    type: str = setting("type", "str", "", "controller type: pid | dmc | rst ('' = the "
                        "scenario's) (runtime)", choices=("", "pid", "dmc", "rst"),
                        runtime=True)  # fmt: skip
    pid_kp: float | None = _law("pid.kp", "float", "PID kp (unset = scenario's)")
    pid_ki: float | None = _law("pid.ki", "float", "PID ki (unset = scenario's)")
    pid_kd: float | None = _law("pid.kd", "float", "PID kd (unset = scenario's)")
    pid_tf: float | None = _law("pid.tf", "float", "PID tf (unset = scenario's)")
    pid_u_min: float | None = _law("pid.u_min", "float", "PID u_min (unset = scenario's)")
    pid_u_max: float | None = _law("pid.u_max", "float", "PID u_max (unset = scenario's)")
    dmc_gamma: float | None = _law("dmc.gamma", "float", "DMC gamma (unset = scenario's)")
    dmc_lam: float | None = _law("dmc.lam", "float", "DMC lam (unset = scenario's)")
    dmc_u_min: float | None = _law("dmc.u_min", "float", "DMC u_min (unset = scenario's)")
    dmc_u_max: float | None = _law("dmc.u_max", "float", "DMC u_max (unset = scenario's)")
    dmc_p: int | None = _law("dmc.p", "int", "DMC horizon p (unset = scenario's)")
    dmc_m: int | None = _law("dmc.m", "int", "DMC horizon m (unset = scenario's)")
    dmc_step_response: list[float] | None = _law(
        "dmc.step_response",
        "float[]",
        "DMC model: step-response coefficients s_1..s_N, N >= p (unset = scenario's)",
    )
    dmc_model_source: str = setting(
        "dmc.model_source", "str", "parameter",
        "DMC model: parameter (dmc.step_response or the scenario's) | identified (also each "
        "step response received on clid/estimator/step_response, cut or held to the model's "
        "length N, switched in as a dmc.step_response law)", choices=MODEL_SOURCES)  # fmt: skip
    rst_R: list[float] | None = _law("rst.R", "float[]", "RST polynomial R in q^-1")
    rst_S: list[float] | None = _law("rst.S", "float[]", "RST polynomial S in q^-1")
    rst_T: list[float] | None = _law("rst.T", "float[]", "RST polynomial T in q^-1")
    #: declared with the scenario's setpoint as its value when not given
    setpoint: float | None = setting("setpoint", "float", None, "reference value around which "
                                     "the excitation is applied (runtime)",
                                     range=RUNTIME_SIGNAL_RANGE, runtime=True)  # fmt: skip

    def controller_overrides(self) -> dict[str, Any]:
        """The scenario overrides of the set controller parameters (``{}`` if none): what the
        node starts with (a parameter of another kind than the law's is refused by the
        scenario's builder)."""
        ctrl: dict[str, Any] = {}
        for attr, s in specs(self):
            key = s.name.partition(".")[2]
            law = is_law_parameter(s.name) and s.name != "type"
            if law and getattr(self, attr) is not None:
                v = getattr(self, attr)
                ctrl[key] = [float(x) for x in v] if s.type == "float[]" else v
        if self.type:
            ctrl["kind"] = self.type
        return {"controller": ctrl} if ctrl else {}

    def law_overrides(self) -> dict[str, Any]:
        """The scenario overrides of a law set at runtime: its kind (``type``, '' = the
        scenario's) and the set parameters of that kind only; those of the other kinds are
        kept for a later switch to their kind (they cannot be unset at runtime)."""
        kind = self.type or str(scenario_spec(self.scenario, self.injection or None)
                                ["controller"]["kind"])  # fmt: skip
        ctrl: dict[str, Any] = {"kind": kind}
        for attr, s in specs(self):
            group, _, key = s.name.partition(".")
            if group == kind and is_law_parameter(s.name) and getattr(self, attr) is not None:
                v = getattr(self, attr)
                ctrl[key] = [float(x) for x in v] if s.type == "float[]" else v
        return {"controller": ctrl}

    def build_law(self) -> Controller:
        """The complete controller of :meth:`law_overrides` (the scenario's builder, at the
        node's sample time); raises ``ParameterError`` / ``ClidError``."""
        over: dict[str, Any] = self.law_overrides()
        if self.sample_time:
            over["sample_time"] = self.sample_time
        return build_controller(self.scenario, injection=self.injection or None, overrides=over)


@dataclass
class LoopNodeSettings(ControllerSettings):
    """The ``loop`` node (plant and controller stepped in one process): the controller's
    settings, ``wait_for_subscribers`` counting the subscribers of ``clid/y`` (as the plant's)
    and ``wait_for_u_subscribers`` those of ``clid/u``, and the plant's own."""

    wait_for_subscribers: int = _wait("clid/y", "the first sample")
    wait_for_u_subscribers: int = setting(
        "wait_for_u_subscribers", "int", 1,
        "subscribers of clid/u to wait for before the first sample", range=(0, 64))  # fmt: skip
    wait_for_status_subscribers: int = _status_wait()
    realtime_start_delay: float = _start_delay()
    hold_fraction: float = _hold_fraction()


@dataclass
class ExcitationSettings(LoopSettings):
    """The excitation kind and its settings override the scenario's when set.

    Without a scenario (``scenario`` '' with an ``output_signal``: an excitation for a loop that
    is not a clid scenario) the parameters alone configure it (:meth:`build_excitation`):
    ``sample_time`` > 0 is required, ``kind`` '' is prbs, ``registers`` 7, ``divider`` 1,
    ``amplitude`` 1 (:data:`NO_SCENARIO_DEFAULTS`), ``samples`` 0 or -1 = unlimited."""

    #: '' = not given: simubf for clid/excitation (today's default), none with output_signal
    scenario: str = setting("scenario", "str", "",
                            f"benchmark scenario ({', '.join(SCENARIOS)}; '' = simubf, or none "
                            "with output_signal: configured by the parameters alone)",
                            choices=("", *SCENARIOS))  # fmt: skip
    wait_for_subscribers: int = _wait("clid/excitation", "x(0)")
    kind: str = setting("kind", "str", "", "prbs | multisine ('' = the scenario's)",
                        choices=("", "prbs", "multisine"))  # fmt: skip
    registers: int | None = _unset("registers", "int", "PRBS shift-register length n (period "
                                   "2^n - 1) (unset = scenario's)")  # fmt: skip
    divider: int | None = _unset("divider", "int", "PRBS frequency divider p (switching every "
                                 "p samples) (unset = scenario's)")  # fmt: skip
    period: int | None = _unset("period", "int", "multisine period in samples (unset = "
                                "scenario's)")  # fmt: skip
    k_max: int | None = _unset("k_max", "int", "multisine highest harmonic (unset = "
                               "scenario's)")  # fmt: skip
    harmonics: str = setting("harmonics", "str", "", "multisine grid: all | odd | odd-odd "
                             "('' = the scenario's)", choices=("", *HARMONIC_GRIDS))  # fmt: skip
    #: declared with the scenario's amplitude as its value when not given
    amplitude: float | None = setting("amplitude", "float", None, "peak amplitude (runtime)",
                                      range=(1e-12, RUNTIME_SIGNAL_RANGE[1]),
                                      runtime=True)  # fmt: skip
    enabled: bool = setting("enabled", "bool", True, "excitation on/off (runtime)", runtime=True)
    lookahead: int = setting("lookahead", "int", 2048,
                             "lockstep: samples published ahead of the plant",
                             range=(1, 9000))  # fmt: skip
    realtime_lookahead: float = setting(
        "realtime_lookahead", "float", 0.05,
        "realtime: publish samples up to this many seconds ahead of their instant (0 = each "
        "at its instant)", range=(0.0, 10.0))  # fmt: skip
    realtime_anchor: str = setting(
        "realtime_anchor", "str", "plant",
        "realtime: grid origin, 'plant' (its first sampling instant, from clid/status/plant) "
        "or 'own' (when matched)", choices=("plant", "own"))  # fmt: skip
    realtime_phase: float = setting(
        "realtime_phase", "float", -1.0,
        "realtime_anchor own, publishing the whole message: the instants at (n + phase)·T of "
        "the system clock (0 <= phase < 1; -1, the default: from when the node is matched, "
        "any phase)", range=(-1.0, 0.999999))  # fmt: skip

    output_signal: str = setting(
        "output_signal", "str", "",
        "signal spec TOPIC:PATH[@pkg/msg/Type] the excitation writes to ('' = clid/excitation "
        "only); with input_signal a relay, else it publishes the whole message itself")  # fmt: skip
    input_signal: str = setting(
        "input_signal", "str", "",
        "signal spec TOPIC:PATH it relays from (same PATH as output_signal): every message is "
        "republished on the output topic with the excitation sample added to PATH "
        "('' = no relay)")  # fmt: skip
    setpoint: float = setting("setpoint", "float", 0.0,
                              "own publishing (output_signal without input_signal): the value "
                              "the excitation is added to (runtime)",
                              range=RUNTIME_SIGNAL_RANGE, runtime=True)  # fmt: skip
    setpoint_message: str = setting(
        "setpoint_message", "str", "",
        "own publishing: the other fields of the published message as YAML or JSON, e.g. "
        "'{data: [0.0, 0.0]}' ('' = the type's defaults)")  # fmt: skip

    @property
    def scenario_name(self) -> str | None:
        """The scenario the excitation is built from, or None (configured by parameters)."""
        if self.scenario:
            return self.scenario
        return None if self.output_signal else "simubf"

    def build_setup(self, overrides: Mapping[str, Any] | None = None) -> Setup:
        """The scenario resolved (scenario '' = simubf; :meth:`build_excitation` is what the
        node uses, which also builds without a scenario)."""
        named = replace(self, scenario=self.scenario_name or "simubf")
        return LoopSettings.build_setup(named, overrides)

    def build_excitation(self) -> tuple[Excitation, float, int]:
        """``(excitation, sample_time, samples)``; ``samples`` <= 0: unlimited. From the
        scenario (with the overrides, as :meth:`build_setup`) or, without one, from the
        parameters alone (:data:`NO_SCENARIO_DEFAULTS` for those not given)."""
        if self.scenario_name is not None:
            setup = self.build_setup(self.excitation_overrides() or None)
            samples = setup.samples if self.samples == 0 else self.samples
            return setup.excitation, setup.sample_time, samples
        if not self.sample_time > 0:
            raise SettingError(spec_of(self, "sample_time")[1],
                               "sample_time must be > 0 without a scenario (the excitation is "
                               "configured by its parameters alone)")  # fmt: skip
        kind = self.kind or NO_SCENARIO_DEFAULTS["kind"]
        kw: dict[str, Any] = {k: getattr(self, k) for k in ("registers", "divider", "period",
                                                             "k_max")
                              if getattr(self, k) is not None}  # fmt: skip
        if kind == "prbs":
            kw.setdefault("registers", NO_SCENARIO_DEFAULTS["registers"])
            kw.setdefault("divider", NO_SCENARIO_DEFAULTS["divider"])
        if self.harmonics:
            kw["harmonics"] = self.harmonics
        kw["amplitude"] = (NO_SCENARIO_DEFAULTS["amplitude"] if self.amplitude is None
                           else self.amplitude)  # fmt: skip
        return make_excitation(kind, **kw), float(self.sample_time), self.samples

    def excitation_overrides(self) -> dict[str, Any]:
        over = {k: getattr(self, k) for k in ("registers", "divider", "period", "k_max")
                if getattr(self, k) is not None}  # fmt: skip
        if self.harmonics:
            over["harmonics"] = self.harmonics
        if self.kind:
            over["kind"] = self.kind
        return {"excitation": over} if over else {}


#: the excitation's settings without a scenario (``ExcitationSettings.build_excitation``)
NO_SCENARIO_DEFAULTS: dict[str, Any] = {"kind": "prbs", "registers": 7, "divider": 1,
                                        "amplitude": 1.0}  # fmt: skip
#: the estimator's signal specs that read clid_ros's own topics (clid/y, clid/u: JointState,
#: channel names in ``name``, values in ``position``) — with these the node takes its raw path
DEFAULT_SIGNALS = {"y": f"{wire.TOPIC_Y}:position[y]", "u": f"{wire.TOPIC_U}:position[u]",
                   "r": f"{wire.TOPIC_U}:position[r]"}  # fmt: skip
#: the estimator's ``time_base`` choices
TIME_BASES = ("auto", "stamped", "sampled")


def _schedule_defaults(index: int) -> str:
    """``xcloe 0.99, the others 1``: lam1 (``index`` 0) or lam0 (1) of
    :data:`clid_ros.core.estimators.DEFAULT_SCHEDULES`, for the flags' help."""
    vals = {alg: sch[index] for alg, sch in DEFAULT_SCHEDULES.items()}
    common = max(set(vals.values()), key=list(vals.values()).count)
    own = [f"{alg} {v:g}" for alg, v in vals.items() if v != common]
    return ", ".join([*own, f"the others {common:g}"])


@dataclass
class EstimatorSettings:
    algorithm: str = setting("algorithm", "str", "afcloe", f"estimator: {' | '.join(ALGORITHMS)}",
                             choices=tuple(ALGORITHMS), flag="--algorithm",
                             commands=("identify", "launch"),
                             help="estimator (default afcloe)")  # fmt: skip
    scenario: str = setting("scenario", "str", "", "scenario giving default orders ('' = none)",
                            choices=("", *SCENARIOS))  # fmt: skip
    na: int = setting("na", "int", -1, "order of A (-1 = scenario's)", range=(-1, 100),
                      flag="--na", commands=COMMANDS, unset=-1,
                      help="order of A (default: the scenario's)")  # fmt: skip
    nb: int = setting("nb", "int", -1, "order of B (-1 = scenario's)", range=(-1, 100),
                      flag="--nb", commands=COMMANDS, unset=-1,
                      help="order of B (default: the scenario's)")  # fmt: skip
    d: int = setting("d", "int", -1, "pure delay in samples (-1 = scenario's)", range=(-1, 1000),
                     flag="--d", commands=COMMANDS, unset=-1,
                     help="pure delay in samples (default: the scenario's)")  # fmt: skip
    nc: int = setting("nc", "int", -1, "order of C for xcloe, rels, rml (-1 = scenario's / na)",
                      range=(-1, 100), flag="--nc", commands=COMMANDS, unset=-1,
                      help="order of C for xcloe, rels, rml (default: the scenario's, or "
                      "na)")  # fmt: skip
    fin: float = setting("fin", "float", 1000.0, "initial adaptation gain F0 = fin*I",
                         range=(1e-9, 1e12), flag="--fin", commands=COMMANDS,
                         help="F0 = fin*I (default 1000)")  # fmt: skip
    #: 0 = not given: the algorithm's default (clid_ros.core.estimators.DEFAULT_SCHEDULES)
    lam1: float = setting("lam1", "float", 0.0, "forgetting factor lambda1 (0 = the "
                          "algorithm's default; runtime)", range=(1e-6, 1.0), runtime=True,
                          flag="--lam1", commands=COMMANDS, unset=0.0,
                          help="forgetting factor lambda1(0), (0,1]; 1 = decreasing gain "
                          f"(default: the algorithm's, {_schedule_defaults(0)})")  # fmt: skip
    lam0: float = setting("lam0", "float", 0.0, "variable-forgetting lambda0 (0 = the "
                          "algorithm's default; runtime)", range=(1e-6, 1.0), runtime=True,
                          flag="--lam0", commands=COMMANDS, unset=0.0,
                          help="variable-forgetting lambda0, (0,1]; 1 = fixed lambda1 "
                          f"(default: the algorithm's, {_schedule_defaults(1)})")  # fmt: skip
    trace_target: float = setting("trace_target", "float", 0.0,
                                  "constant-trace target (0 = off)", range=(0.0, 1e15),
                                  flag="--trace", commands=COMMANDS, unset=0.0,
                                  help="constant-trace target for F (default: off)")  # fmt: skip
    trace_max: float = setting("trace_max", "float", 0.0, "trace ceiling (0 = trace F0)",
                               range=(0.0, 1e15), flag="--trace-max", commands=COMMANDS, unset=0.0,
                               help="ceiling on trace F against wind-up "
                               "(default trace F0)")  # fmt: skip
    filter_after: int = setting(
        "filter_after", "int", -1, "fcloe/afcloe/rml updates before filtering (-1 = default)",
        range=(-1, 2**31 - 1), flag="--filter-after", commands=COMMANDS, unset=-1,
        help="F-CLOE/AF-CLOE/RML: updates before the filter S/P (RML: 1/C) is adopted "
        "(default 256 for fcloe, 50 for afcloe and rml)")  # fmt: skip
    injection: str = setting("injection", "str", "",
                             "setpoint | actuator ('' = from the controller description)",
                             choices=INJECTIONS)  # fmt: skip
    controller_source: str = setting("controller_source", "str", "topic",
                                     "topic (the controller's description) | parameters (rst.*)",
                                     choices=("topic", "parameters"))  # fmt: skip
    rst_R: list[float] | None = _unset(
        "rst.R", "float[]", "controller R when controller_source = parameters"
    )
    rst_S: list[float] | None = _unset(
        "rst.S", "float[]", "controller S when controller_source = parameters"
    )
    rst_T: list[float] | None = _unset(
        "rst.T", "float[]", "controller T when controller_source = parameters"
    )
    controller_type: str = setting(
        "controller_type", "str", "rst", "controller_source = parameters: rst (rst.R/S/T) or "
        "pid (pid.* gains in the form pid.form, turned into R, S, T at sample_time)",
        choices=("rst", "pid"))  # fmt: skip
    pid_kp: float | None = _unset("pid.kp", "float", "PID kp (controller_type = pid)")
    pid_ki: float | None = _unset("pid.ki", "float", "PID ki (parallel forms)")
    pid_kd: float | None = _unset("pid.kd", "float", "PID kd (parallel forms)")
    pid_tf: float | None = _unset("pid.tf", "float", "PID derivative filter time constant [s]")
    pid_ti: float | None = _unset("pid.ti", "float", "PID integral time [s] (form ideal)")
    pid_td: float | None = _unset("pid.td", "float", "PID derivative time [s] (form ideal)")
    pid_form: str = setting("pid.form", "str", "control_toolbox",
                            "PID form: " + " | ".join(PID_FORMS), choices=PID_FORMS)  # fmt: skip
    pid_derivative_on: str = setting("pid.derivative_on", "str", "error",
                                     "PID derivative on: error | measurement",
                                     choices=PID_DERIVATIVE_ON)  # fmt: skip
    y_source: str = setting("y_source", "str", "plant",
                            "where y comes from: plant (clid/y, paired by stamp) | controller "
                            "(the 'y' channel of clid/u: one subscription less)",
                            choices=("plant", "controller"))  # fmt: skip
    y_signal: str = setting(
        "y_signal", "str", DEFAULT_SIGNALS["y"],
        "plant output: signal spec TOPIC:PATH[@pkg/msg/Type] (e.g. /joint_states:velocity[elbow]; "
        "the default is clid/y)")  # fmt: skip
    u_signal: str = setting(
        "u_signal", "str", DEFAULT_SIGNALS["u"],
        "plant input (the controller's answer): signal spec (e.g. "
        "/effort_controller/commands:data[1]; the default is clid/u)")  # fmt: skip
    r_signal: str = setting(
        "r_signal", "str", DEFAULT_SIGNALS["r"],
        "reference (setpoint injection) or excitation added at the actuator (actuator "
        "injection): signal spec (the default is clid/u)")  # fmt: skip
    time_base: str = setting(
        "time_base", "str", "auto",
        "how the signals are paired: stamped (by header stamp, as clid/y and clid/u) | sampled "
        "(zero-order hold on a grid of sample_time, half a period after the y arrivals) | auto "
        "(stamped when every signal's message has a header)",
        choices=TIME_BASES)  # fmt: skip
    r_sample_point: str = setting(
        "r_sample_point", "str", "auto",
        "sampled time base: where r is sampled: measurement (as it was when the instant's y "
        "came in: when the controller computed its answer, with the reference it held; for a "
        "reference published on a grid of its own) | instant (at the grid instant, as y and u: "
        "for a reference the controller publishes with or after its answer) | auto "
        "(measurement when r has a topic of its own, instant when it comes with u or y)",
        choices=("auto", "measurement", "instant"))  # fmt: skip
    stale_periods: int = setting(
        "stale_periods", "int", 3,
        "sampled time base: a signal with no new value for more than this many periods is "
        "stale (counted in stale_y/u/r, WARN; the sample is not fed)",
        range=(1, 1_000_000))  # fmt: skip
    phase_lock: int = setting(
        "phase_lock", "int", 20,
        "sampled time base: the grid's phase is locked on this many regular y arrivals (one "
        "to 1.5 periods after the previous): half a period after a typical measurement, "
        "whatever the first one did (1: the first y alone)",
        range=(1, 100_000))  # fmt: skip
    operating_point: str = setting(
        "operating_point", "str", "auto",
        "identify on deviations from where the loop was at the first sample (y - y0, u - u0, "
        "r - y0): first | none | auto (first with signal specs other than the defaults, none "
        "on clid_ros's own topics)", choices=("auto", "none", "first"),
        flag="--operating-point", commands=("identify",),
        help="first: identify on deviations from the first sample's y and u (a loop running at "
        "an operating point; exact for a controller with integral action); none (the default "
        "of auto offline): the values as recorded")  # fmt: skip
    integrator: bool = setting(
        "integrator", "bool", False,
        "the plant has an integrator: identify A, B without it on the output variations "
        "dy = y(t) - y(t-1) under S(1-q^-1), T(1-q^-1), report A with it (seed 001 appendix; "
        "true for scenario integrator)", flag="--integrator",
        commands=("identify", "launch", "report"),
        help="the plant has an integrator: identify A and B without it on the output "
        "variations (the controller modified accordingly); A is reported with it, "
        "A_without_integrator without (default: the scenario's, off)")  # fmt: skip
    prefilter: str = setting(
        "prefilter", "str", "",
        "prefilter L = NUM/DEN on y and u of the prediction-error methods "
        f"({', '.join(MEASURED_INPUT)}): NUM/DEN, coefficients in q^-1 comma-separated (e.g. "
        "0.5,0.5/1), or butter:ORDER:LOW:HIGH, a Butterworth band in fractions of Nyquist "
        "('' = none; clid identify --prefilter)", parse=parse_prefilter)  # fmt: skip
    signal_reliability: str = setting(
        "signal_reliability", "str", "best_effort",
        "QoS reliability of the subscriptions to signal specs other than the defaults: "
        "best_effort matches reliable and best-effort publishers (a reliable subscription "
        "matches only reliable ones) | reliable",
        choices=("best_effort", "reliable"))  # fmt: skip
    sample_time: float = setting("sample_time", "float", 0.0,
                                 "sample period [s] (0 = from the description)",
                                 range=(0.0, 1e6))  # fmt: skip
    samples: int = setting("samples", "int", 0,
                           "publish the final result after this many samples (0 = never)",
                           range=(0, 2**62))  # fmt: skip
    publish_every: int = setting("publish_every", "int", 1,
                                 "publish the estimate every n samples (runtime)",
                                 range=(1, 1_000_000), runtime=True, flag="--publish-every",
                                 commands=("launch",),
                                 help="publish the estimate every n")  # fmt: skip
    validate_every: int = setting("validate_every", "int", 500,
                                  "validate every n samples (0 = only at the end; runtime)",
                                  range=(0, 2**31 - 1), runtime=True, flag="--validate-every",
                                  commands=("launch",),
                                  help="live validation every n samples (0 = only at the "
                                  "end)")  # fmt: skip
    wait_for_subscribers: int = setting(
        "wait_for_subscribers", "int", 0, "subscribers (recorders) of each of the estimator's "
        "outputs (model, theta, prediction, validation) to wait for before subscribing clid/u: "
        "the loop waits for that subscription, so a recorder records every estimate",
        range=(0, 64))  # fmt: skip
    history: int = setting("history", "int", 200_000,
                           "samples kept for validation (the last ones)",
                           range=(10, 100_000_000), flag="--history", commands=COMMANDS,
                           help="validate on the last N samples (default 200000; offline as "
                           "live)")  # fmt: skip
    max_gap_samples: int = setting(
        "max_gap_samples", "int", DEFAULT_MAX_GAP,
        "longest gap (missing sample instants) fed as missing samples; a longer one, or a "
        "sample stamped that far behind the last, restarts the time base (fed as this many "
        "missing samples, counted as alignment time_base_restarts)",
        range=(1, 10_000_000), flag="--max-gap-samples", commands=("identify",),
        help=f"a gap longer than N sample instants restarts the time base instead of being "
        f"fed sample by sample (default {DEFAULT_MAX_GAP})")  # fmt: skip
    diagnostics_period: float = setting("diagnostics_period", "float", 1.0,
                                        "seconds between diagnostics",
                                        range=(0.01, 3600.0))  # fmt: skip
    validate_in_background: bool = setting(
        "validate_in_background", "bool", False,
        "run the periodic validation in a worker process (real time: the estimate is never "
        "held up by it); the cl_subspace identifications too")  # fmt: skip
    cl_subspace_every: int = setting(
        "cl_subspace.every", "int", 0,
        "closed-loop subspace identification of the kept window every n samples, published "
        "on clid/estimator/step_response (0 = off; setpoint injection only)",
        range=(0, 2**31 - 1))  # fmt: skip
    cl_subspace_rows: int = setting(
        "cl_subspace.rows", "int", 30,
        "cl_subspace: step coefficients s_1..s_i identified (i, Hankel block rows - 1)",
        range=(1, 10_000))  # fmt: skip
    cl_subspace_cols: int = setting(
        "cl_subspace.cols",
        "int",
        0,
        "cl_subspace: Hankel columns j (0 = all the window gives)",
        range=(0, 2**31 - 1),
    )

    def signal_specs(self) -> dict[str, str]:
        """``{"y": y_signal, "u": u_signal, "r": r_signal}``."""
        return {"y": self.y_signal, "u": self.u_signal, "r": self.r_signal}

    @property
    def default_signals(self) -> bool:
        """The signals are clid_ros's own topics, paired by stamp: the node's raw path."""
        return self.signal_specs() == DEFAULT_SIGNALS and self.time_base != "sampled"

    def prefilter_spec(self) -> tuple[list[float], list[float]] | None:
        """The ``prefilter`` parsed (:func:`~clid_ros.core.prefilter.parse_prefilter`; None for
        ''). Raises :class:`SettingError` naming it for a bad value or an algorithm that has no
        use for it (the CLOE family: its predictor is driven by r through the controller)."""
        spec = spec_of(self, "prefilter")[1]
        try:
            got = parse_prefilter(self.prefilter, "prefilter")
        except ParameterError as exc:
            raise SettingError(spec, str(exc)) from None
        why = refusal(self.algorithm) if got is not None else None
        if why is not None:
            raise SettingError(spec, why)
        return got

    def schedule(self) -> GainSchedule:
        """The adaptation gain schedule, ``lam1``/``lam0`` at 0 from the algorithm's default
        (raises ParameterError for a bad lam1/lam0)."""
        return default_schedule(self.algorithm, lam1=self.lam1 or None, lam0=self.lam0 or None,
                                trace_target=self.trace_target or None,
                                trace_max=self.trace_max or None)  # fmt: skip


@dataclass
class RecorderSettings:
    path: str = setting("path", "str", "", "output MCAP file")
    topics: list[str] | None = _unset("topics", "str[]",
                                      "topics to record (unset = every clid topic)")  # fmt: skip
    compression: str = setting("compression", "str", "zstd", "none | zstd | lz4",
                               choices=("none", "zstd", "lz4"))  # fmt: skip
    chunk_size: int = setting("chunk_size", "int", 256 * 1024, "chunk size in bytes",
                              range=(1024, 1 << 30))  # fmt: skip
    flush_period: float = setting("flush_period", "float", 0.5,
                                  "seconds between chunk flushes (a SIGKILL loses at most about "
                                  "this much, plus scheduling delay)",
                                  range=(0.01, 3600.0))  # fmt: skip
    fsync: bool = setting("fsync", "bool", False, "fsync after every flush")
    wait_for_publishers: list[str] | None = _unset(
        "wait_for_publishers", "str[]", "topics whose publishers the recorder must see before "
        "it subscribes clid/y and clid/u (the loop waits for those subscriptions; clid launch "
        "names the estimator's outputs: every estimate recorded)")  # fmt: skip


@dataclass
class PlayerSettings:
    path: str = setting("path", "str", "", "MCAP file to replay")
    rate: float = setting("rate", "float", 1.0, "time scale (0 = as fast as possible)",
                          range=(0.0, 1e6))  # fmt: skip
    loop: bool = setting("loop", "bool", False, "repeat the recording")
    topics: list[str] | None = _unset("topics", "str[]", "topics to replay (unset = loop topics)")
    remap: list[str] | None = _unset("remap", "str[]", "topic renames 'from:=to'")
    wait_for_subscribers: int = _wait("/clid/u", "the first message")


@dataclass
class DesignerSettings:
    """The ``designer`` node (issue 13): seed 002's iteration of identification and redesign
    (:mod:`clid_ros.core.iteration`) on the running loop."""

    scenario: str = setting("scenario", "str", "simubf",
                            "scenario: its true plant (off by initial_model_error) is the a "
                            "priori model, its controller kind the design method",
                            choices=tuple(SCENARIOS))  # fmt: skip
    injection: str = setting("injection", "str", "", "excitation injection point ('' = the "
                             "scenario's)", choices=INJECTIONS)  # fmt: skip
    samples: int = setting("samples", "int", 0, "samples of each identification (the "
                           "estimator's samples; 0 = the scenario's)",
                           range=(0, 2**31 - 1))  # fmt: skip
    sample_time: float = setting("sample_time", "float", 0.0, "sample period [s] (0 = the "
                                 "scenario's)", range=(0.0, 1e6))  # fmt: skip
    iterations: int = setting("iterations", "int", 3, "redesigns at most (K)", range=(1, 100))
    initial_model_error: float = setting(
        "initial_model_error", "float", 0.5, "relative error E of the a priori model's gain and "
        "time constants (seed 002: 0.5)", range=(-0.9, 10.0))  # fmt: skip
    authority_from: float = setting("authority_from", "float", 0.0,
                                    "authority of the initial controller (0 = the method's "
                                    "default; rst: bandwidth rad/s, pid: IMC lambda s, dmc: "
                                    "Lambda)", range=(0.0, 1e6))  # fmt: skip
    authority_to: float = setting("authority_to", "float", 0.0,
                                  "target authority (0 = the method's default)",
                                  range=(0.0, 1e6))  # fmt: skip
    threshold: float = setting("threshold", "float", 0.3,
                               "largest relative performance differential |J_pred - J|/J "
                               "accepted (predicted for a candidate, measured for a deployed "
                               "controller)", range=(1e-6, 100.0))  # fmt: skip
    rho: float = setting("rho", "float", 0.1, "J = var y + rho var u", range=(0.0, 1e6))
    min_modulus_margin: float = setting("min_modulus_margin", "float", 0.5,
                                        "smallest modulus margin of a design on its model",
                                        range=(0.0, 1.0))  # fmt: skip
    candidates: int = setting("candidates", "int", 6, "designs per redesign, from the "
                              "authority in force to the target", range=(2, 50))  # fmt: skip
    controller_node: str = setting("controller_node", "str", "controller",
                                   "node whose parameters take the new law")  # fmt: skip
    deploy_timeout: float = setting("deploy_timeout", "float", 10.0,
                                    "seconds to wait for the controller's parameter service",
                                    range=(0.1, 3600.0))  # fmt: skip

    def authority(self) -> tuple[float, float] | None:
        if not self.authority_from and not self.authority_to:
            return None
        from .core.iteration import DEFAULT_AUTHORITY

        kind = build(self.scenario).spec["controller"]["kind"]
        lo, hi = DEFAULT_AUTHORITY[kind]
        return (self.authority_from or lo, self.authority_to or hi)


#: every node's settings (``realtime_priority`` is declared for every node by run_node)
NODE_SETTINGS: dict[str, type] = {
    "plant": PlantSettings,
    "controller": ControllerSettings,
    "loop": LoopNodeSettings,
    "excitation": ExcitationSettings,
    "estimator": EstimatorSettings,
    "recorder": RecorderSettings,
    "player": PlayerSettings,
    "designer": DesignerSettings,
}
#: declared by every node (``clid_ros.nodes.common.apply_realtime_priority``)
REALTIME_PRIORITY = Setting(
    "realtime_priority", "int", 0,
    "0 = default scheduling; 1..98 = SCHED_FIFO at this priority for every thread of the node "
    "(needs CAP_SYS_NICE or an rtprio limit)", range=(0, MAX_PRIORITY))  # fmt: skip


# -- who subscribes what: wait_for_subscribers --------------------------------------------------


def subscribed_topics(node: str, s: object) -> set[str]:
    """The topics (absolute names) the node subscribes with these settings (mirrors the
    ``create_subscription`` calls of ``clid_ros/nodes/<node>.py``; tested against them)."""
    a = wire.absolute
    if node == "plant":
        return {a(wire.TOPIC_U), a(wire.TOPIC_CONTROLLER)}
    if node == "controller":
        return {a(wire.TOPIC_Y), a(wire.TOPIC_X)}
    if node == "loop":
        return {a(wire.TOPIC_X)}
    if node == "excitation":
        assert isinstance(s, ExcitationSettings)
        out: set[str] = set()
        if s.mode == "lockstep" or s.realtime_anchor == "plant":
            out.add(a(wire.status_topic("plant")))
        if s.input_signal and s.output_signal:  # the relay's input (once its type is known)
            from .signals import SignalError, parse_spec

            with contextlib.suppress(SignalError):  # refused by the node at start
                out.add(a(parse_spec(s.input_signal, "input_signal").topic))
        return out
    if node == "estimator":
        assert isinstance(s, EstimatorSettings)
        out = {a(wire.TOPIC_U)}
        if s.y_source == "plant":
            out.add(a(wire.TOPIC_Y))
        if s.controller_source == "topic":
            out.add(a(wire.TOPIC_CONTROLLER))
        return out
    if node == "designer":
        return {a(wire.TOPIC_U), a(wire.TOPIC_CONTROLLER), a(wire.TOPIC_RESULT)}
    if node == "recorder":
        assert isinstance(s, RecorderSettings)
        return {a(t) for t in s.topics} if s.topics else {a(t.name) for t in wire.TOPICS}
    return set()


#: the topic each waiting node publishes and counts the subscribers of
WAITS_ON = {"plant": wire.TOPIC_Y, "controller": wire.TOPIC_U, "excitation": wire.TOPIC_X,
            "player": wire.TOPIC_U, "loop": wire.TOPIC_Y}  # fmt: skip
#: the estimator's per-sample and validation outputs: it waits for the subscribers every one of
#: them has (a recorder) before it subscribes clid/u (``nodes/estimator.py``)
ESTIMATOR_OUTPUTS = (wire.TOPIC_MODEL, wire.TOPIC_THETA, wire.TOPIC_PREDICTION,
                     wire.TOPIC_VALIDATION)  # fmt: skip


def with_wait_counts(nodes: Mapping[str, object]) -> dict[str, object]:
    """The nodes' settings with ``wait_for_subscribers`` = the number of the other nodes that
    subscribe the topic the node publishes, and the plant's (or loop node's)
    ``wait_for_status_subscribers`` likewise for its status, the loop node's
    ``wait_for_u_subscribers`` for ``clid/u`` (nodes keyed by name; ``estimator_x`` is an
    estimator, ``recorder_x`` a recorder)."""
    subs = {name: subscribed_topics(_kind(name), s) for name, s in nodes.items()}
    out = dict(nodes)
    for name, s in nodes.items():
        topic = WAITS_ON.get(_kind(name))
        if topic is not None:
            n = sum(wire.absolute(topic) in t for other, t in subs.items() if other != name)
            out[name] = replace(s, wait_for_subscribers=n)  # type: ignore[type-var]
        if _kind(name) == "estimator":
            n = min(sum(wire.absolute(t) in topics for other, topics in subs.items()
                        if other != name) for t in ESTIMATOR_OUTPUTS)  # fmt: skip
            out[name] = replace(s, wait_for_subscribers=n)  # type: ignore[type-var]
        if _kind(name) in ("plant", "loop"):
            status = wire.absolute(wire.status_topic("plant"))
            n = sum(status in t for other, t in subs.items() if other != name)
            out[name] = replace(out[name], wait_for_status_subscribers=n)  # type: ignore[type-var]
        if _kind(name) == "loop":
            n = sum(wire.absolute(wire.TOPIC_U) in t for other, t in subs.items() if other != name)
            out[name] = replace(out[name], wait_for_u_subscribers=n)  # type: ignore[type-var]
    return out


def _kind(name: str) -> str:
    return name.split("_", 1)[0] if name.split("_", 1)[0] in NODE_SETTINGS else name


# -- the scenario parameter files ---------------------------------------------------------------

CONFIG_NODES = ("plant", "controller", "excitation", "estimator")


def scenario_settings(name: str) -> dict[str, object]:
    """The four loop nodes' settings that reproduce scenario ``name`` (its default injection)
    when each node is started with only these parameters."""
    setup = build(name)
    spec = scenario_spec(name)
    loop: dict[str, Any] = {"scenario": name, "injection": setup.injection,
                            "samples": setup.samples}  # fmt: skip
    ctrl: dict[str, Any] = {"type": spec["controller"]["kind"], "setpoint": setup.setpoint}
    for attr, s in specs(ControllerSettings):
        group, _, key = s.name.partition(".")
        if group == ctrl["type"] and key in spec["controller"]:
            val = spec["controller"][key]
            ctrl[attr] = [float(v) for v in val] if s.type == "float[]" else val
    exc = setup.excitation
    ex: dict[str, Any] = {"kind": spec["excitation"]["kind"], "amplitude": float(exc.amplitude)}
    for key in ("registers", "divider", "period", "k_max"):
        if hasattr(exc, key):  # the PRBS of a Rivera design has its registers computed
            ex[key] = int(getattr(exc, key))
    if "harmonics" in spec["excitation"]:
        ex["harmonics"] = spec["excitation"]["harmonics"]
    m = setup.model
    nodes: dict[str, object] = {
        "plant": PlantSettings(**loop),
        "controller": ControllerSettings(**loop, **ctrl),
        "excitation": ExcitationSettings(**loop, **ex),
        "estimator": EstimatorSettings(scenario=name, na=m["na"], nb=m["nb"], d=m["d"],
                                       nc=m.get("nc", -1), samples=setup.samples,
                                       integrator=bool(spec.get("integrator", False))),
    }  # fmt: skip
    nodes = with_wait_counts(nodes)
    for obj in nodes.values():
        validate(obj)
    return nodes


def yaml_value(s: Setting, value: Any) -> str:
    """A parameter value as YAML of the parameter's type (``1.0``, not ``1``, for a double)."""
    if s.type == "bool":
        return "true" if value else "false"
    if s.type == "float":
        return repr(float(value))
    if s.type == "int":
        return str(int(value))
    if s.type == "float[]":
        return "[" + ", ".join(repr(float(v)) for v in value) + "]"
    if s.type == "str[]":
        return "[" + ", ".join(_yaml_str(v) for v in value) + "]"
    return _yaml_str(value)


_YAML_WORDS = {"true", "false", "yes", "no", "on", "off", "y", "n", "null", "~"}


def _yaml_str(text: str) -> str:
    """Plain when YAML reads it back as this string, else single-quoted."""
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_./-]*", text) and text.lower() not in _YAML_WORDS:
        return text
    return "'" + text.replace("'", "''") + "'"


def render_yaml(name: str, nodes: Mapping[str, object] | None = None) -> str:
    """The ``config/<name>.yaml`` text: every parameter of the four loop nodes that has a
    value, as the scenario sets it or as its default."""
    nodes = scenario_settings(name) if nodes is None else nodes
    lines = [
        f"# {SCENARIOS[name]['description']}",
        f"# Generated from scenario '{name}' and the nodes' settings (clid_ros/settings.py) by",
        "# `python -m clid_ros.settings --write-config config/`: edit a copy, not this file.",
        f"# Use: ros2 run clid_ros <node> --ros-args --params-file config/{name}.yaml",
        f"#      clid launch --scenario {name} --params-file config/{name}.yaml",
        "# wait_for_subscribers: the nodes below that subscribe the node's output topic (+1 per",
        "# recorder).",
    ]
    for node in CONFIG_NODES:
        lines += [f"{node}:", "  ros__parameters:"]
        s = nodes[node]
        for attr, spec in specs(s):
            value = getattr(s, attr)
            if value is not None:
                lines.append(f"    {spec.name}: {yaml_value(spec, value)}")
    return "\n".join(lines) + "\n"


def write_config(directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    out = []
    for name in SCENARIOS:
        path = directory / f"{name}.yaml"
        path.write_text(render_yaml(name), encoding="utf-8")
        out.append(path)
    return out


# -- command-line flags -------------------------------------------------------------------------


def add_flags(p: argparse.ArgumentParser, cls: type, command: str,
              skip: Iterable[str] = ()) -> None:  # fmt: skip
    """The flags of ``clid <command>`` that set fields of ``cls`` (skipping parameter names in
    ``skip``). A flag whose setting has an ``unset`` value defaults to None (= not given)."""
    skipped = set(skip)
    for _, s in specs(cls):
        if s.flag is None or command not in s.commands or s.name in skipped:
            continue
        kw: dict[str, Any] = {"dest": s.dest, "help": s.help or s.description}
        if s.type == "bool":  # a switch: given = true, not given = None (the default)
            p.add_argument(s.flag, action="store_const", const=True, default=None, **kw)
            continue
        kw["type"] = {"int": int, "float": float, "str": str}[s.type]
        kw["default"] = None if s.unset is not None else s.default
        if s.choices is not None:
            kw["choices"] = list(s.choices)
        p.add_argument(s.flag, **kw)


def from_args(cls: type[T], args: argparse.Namespace, **overrides: Any) -> T:
    """The settings object of the flags in ``args`` (a flag not given: its ``unset`` value or
    the default; a flag the command does not have: the default), then ``overrides``. Not
    validated: the core checks the values (as for any other input)."""
    kw: dict[str, Any] = {}
    for attr, s in specs(cls):
        if s.flag is None or not hasattr(args, s.dest):
            continue
        v = getattr(args, s.dest)
        kw[attr] = (s.unset if s.unset is not None else s.default) if v is None else v
    kw.update(overrides)
    return cls(**kw)


class SettingError(ParameterError):
    """A setting that cannot be used; ``setting`` names it (callers name the flag or the
    parameter)."""

    def __init__(self, setting: Setting, message: str, *, missing: bool = False) -> None:
        super().__init__(message)
        self.setting = setting
        self.missing = missing  # a required setting not given


def given_flags(cls: type, args: argparse.Namespace) -> set[str]:
    """The parameter names whose flags were given in ``args``."""
    return {s.name for _, s in specs(cls)
            if s.flag is not None and getattr(args, s.dest, None) is not None}  # fmt: skip


def estimator_config(s: EstimatorSettings, default_orders: Mapping[str, int] | None,
                     given: Iterable[str] = ()) -> EstimatorConfig:  # fmt: skip
    """The estimator configuration of the settings; orders left at -1 come from
    ``default_orders`` (a scenario's or a recording's). A setting at its "not given" value
    (-1, 0) means the default unless it is named in ``given`` (a flag the user gave: then the
    value goes to the core, which refuses it, e.g. ``--na -1``). Raises :class:`SettingError`."""
    dflt = dict(default_orders or {})
    explicit = set(given)
    orders = {}
    for key in ("na", "nb", "d"):
        val = getattr(s, key)
        if val < 0 and key not in explicit:
            if key not in dflt:
                raise SettingError(spec_of(s, key)[1], f"{key} is required", missing=True)
            val = dflt[key]
        orders[key] = int(val)
    nc = s.nc if s.nc >= 0 or "nc" in explicit else dflt.get("nc")
    floor = s.trace_target if "trace_target" in explicit else s.trace_target or None
    ceiling = s.trace_max if "trace_max" in explicit else s.trace_max or None
    lam1 = s.lam1 if "lam1" in explicit else s.lam1 or None  # None: the algorithm's default
    lam0 = s.lam0 if "lam0" in explicit else s.lam0 or None
    keep = "filter_after" in explicit
    try:
        return EstimatorConfig(
            algorithm=s.algorithm, na=orders["na"], nb=orders["nb"], d=orders["d"], nc=nc,
            fin=s.fin, schedule=default_schedule(s.algorithm, lam1=lam1, lam0=lam0,
                                                 trace_target=floor, trace_max=ceiling),
            filter_after=None if s.filter_after < 0 and not keep else s.filter_after,
        )  # fmt: skip
    except ParameterError as exc:
        word = str(exc).split(" ", 1)[0]
        by_name = {sp.name: sp for _, sp in specs(s)}
        target = by_name.get({"trace": "trace_target"}.get(word, word))
        if target is None:
            raise
        raise SettingError(target, str(exc)) from exc


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m clid_ros.settings",
                                 description="generate the scenario parameter files")  # fmt: skip
    ap.add_argument("--write-config", metavar="DIR", help="write DIR/<scenario>.yaml")
    ap.add_argument(
        "--check-config",
        metavar="DIR",
        help="exit 1 if DIR/<scenario>.yaml differ from the generated files",
    )
    args = ap.parse_args(argv)
    if args.write_config:
        for path in write_config(Path(args.write_config)):
            print(f"wrote {path}")
    if args.check_config:
        where = Path(args.check_config)
        stale = [n for n in SCENARIOS if not (where / f"{n}.yaml").is_file()
                 or (where / f"{n}.yaml").read_text() != render_yaml(n)]  # fmt: skip
        if stale:
            print(f"out of date: {', '.join(stale)} (run --write-config)", file=sys.stderr)
            return 1
    if not (args.write_config or args.check_config):
        ap.print_help()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
