"""``clid``: offline and orchestration commands of clid_ros (see README, "Command line").

Subcommands: ``simulate``, ``identify``, ``rst``, ``design`` (this module); the ROS-facing ones
(``launch``, ``replay``, ``info``, ``report``, ``monitor``) are added by their own modules
(:data:`EXTENSION_MODULES`).
Errors print one line ``clid <command>: error: …`` on stderr and exit with status 2 — usage
errors too (:class:`OneLineParser`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

from .core.description import MAX_COEFFICIENTS
from .core.errors import ClidError, ParameterError
from .core.estimators import ALGORITHMS, EstimatorConfig
from .core.poly import RST

EXIT_ERROR = 2
#: the reader of stdout closed it (128 + SIGPIPE, as a Unix tool the signal ends)
EXIT_BROKEN_PIPE = 141
#: coefficients of a controller polynomial given by flags: the description's bound
MAX_CONTROLLER_COEFFICIENTS = MAX_COEFFICIENTS


class CliError(ClidError):
    """A bad command-line argument (message names it)."""


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line, ``clid <command>: error: … (see
    clid <command> --help)``, exit status 2 (argparse prints the whole usage otherwise)."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_ERROR, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def int_at_least(lo: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``lo`` (a one-line usage error otherwise)."""

    def parse(text: str) -> int:
        try:
            val = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {text!r}") from None
        if val < lo:
            raise argparse.ArgumentTypeError(f"expected an integer >= {lo}, got {val}")
        return val

    return parse


positive_int = int_at_least(1)
non_negative_int = int_at_least(0)


def parse_poly(text: str, name: str) -> list[float]:
    """``"0.8659,-1.2763,0.5204"`` → floats; the error names the flag."""
    try:
        vals = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise CliError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise CliError(f"{name}: expected finite comma-separated numbers, got {text!r}")
    if len(vals) > MAX_CONTROLLER_COEFFICIENTS:
        raise CliError(f"{name}: at most {MAX_CONTROLLER_COEFFICIENTS} coefficients, got "
                       f"{len(vals)} (the estimator's work grows with them)")  # fmt: skip
    return vals


# -- shared argument groups --------------------------------------------------------------------


def add_model_args(
    p: argparse.ArgumentParser, *, with_algorithm: bool = True, command: str | None = None
) -> None:
    """The estimator flags of ``clid <command>`` (generated from
    :class:`clid_ros.settings.EstimatorSettings`), and ``--two-pass``. ``command`` defaults to
    ``identify`` (``report`` without ``--algorithm``, which it spells its own way)."""
    from .settings import EstimatorSettings, add_flags

    cmd = command or ("identify" if with_algorithm else "report")
    add_flags(p, EstimatorSettings, cmd, skip=() if with_algorithm else ("algorithm",))
    p.add_argument("--two-pass", action="store_true",
                   help="F-CLOE: filter by a first CLOE pass (CLID style)")  # fmt: skip


def extend_algorithms(p: argparse.ArgumentParser, names: Sequence[str], text: str) -> None:
    """More choices ``names`` for the generated ``--algorithm`` flag (the recursive
    estimators'), and ``text`` appended to its help."""
    for action in p._actions:
        if "--algorithm" in action.option_strings and action.choices is not None:
            action.choices = [*action.choices, *names]
            action.help = f"{action.help}; {text}"


def add_direct_args(p: argparse.ArgumentParser) -> None:
    """``clid identify``'s direct prediction-error methods (issue 15): ``--algorithm`` also
    takes ``arx``, ``armax``, ``oe``, ``bj`` and the closed-loop ``indirect``, ``two-stage``,
    ``iv`` (batch, :mod:`clid_ros.core.direct`), with ``--nd``, ``--nf``, ``--prefilter`` and
    ``--indirect-signals`` (``indirect``'s closed-loop fit: ``y``, ``u`` or ``yu``)."""
    from .core.direct import (
        CLOSED_LOOP_METHODS,
        DIRECT_METHODS,
        IDENTIFY_METHODS,
        INDIRECT_SIGNALS,
    )

    extend_algorithms(p, IDENTIFY_METHODS, f"direct (batch): {', '.join(DIRECT_METHODS)}; "
                      f"closed-loop (batch): {', '.join(CLOSED_LOOP_METHODS)}")  # fmt: skip
    p.add_argument("--nd", type=int, default=None, help="bj: order of D (default na)")
    p.add_argument("--nf", type=int, default=None,
                   help="oe, bj: order of F, the plant denominator (the same as --na)")  # fmt: skip
    p.add_argument("--prefilter", type=prefilter_arg, default=None, metavar="NUM/DEN",
                   help="prediction-error methods (the direct ones; rls, rels, rml, roe): "
                   "prefilter L = NUM/DEN on y and u, coefficients in q^-1 "
                   "comma-separated, e.g. 0.5,0.5/1; or butter:ORDER:LOW:HIGH, a Butterworth "
                   "band in fractions of Nyquist (LOW 0: low-pass, HIGH 1: high-pass)")  # fmt: skip
    p.add_argument("--indirect-signals", choices=INDIRECT_SIGNALS, default=None,
                   help="indirect: the closed-loop fit the plant is recovered from: r -> y "
                   "(default), r -> u, or both with one denominator (yu)")  # fmt: skip


#: ``clid identify --algorithm cl-subspace`` (issue 14): :mod:`clid_ros.core.clsubspace`
CL_SUBSPACE = "cl-subspace"


def add_cl_subspace_args(p: argparse.ArgumentParser) -> None:
    """``clid identify --algorithm cl-subspace [--rows I] [--cols J]``: the dynamic matrix and
    the noise model from closed-loop data without the controller (seed 004,
    :mod:`clid_ros.core.clsubspace`)."""
    extend_algorithms(p, [CL_SUBSPACE], f"no controller needed (batch): {CL_SUBSPACE}")
    p.add_argument("--rows", type=positive_int, default=None, metavar="I",
                   help="cl-subspace: impulse coefficients g_1..g_I (Hankel block rows I+1; "
                   "default: doubled from 10 until the impulse response settles, seed 004 "
                   "§4.1 (a))")  # fmt: skip
    p.add_argument(
        "--cols",
        type=positive_int,
        default=None,
        metavar="J",
        help="cl-subspace: Hankel columns (default: all the data give, N - 2I - 1)",
    )


def prefilter_arg(text: str) -> tuple[list[float], list[float]]:
    """``--prefilter`` (argparse type): ``NUM/DEN``, two comma-separated coefficient lists; or
    ``butter:ORDER:LOW:HIGH``, a Butterworth band in fractions of Nyquist — parsed and checked
    by :func:`clid_ros.core.prefilter.parse_prefilter`, as the estimator's ``prefilter``
    parameter."""
    from .core.prefilter import parse_prefilter

    try:
        got = parse_prefilter(text)
    except ClidError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if got is None:
        raise argparse.ArgumentTypeError("expected NUM/DEN or butter:ORDER:LOW:HIGH, got ''")
    return got


def add_controller_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", help="take the controller (and default orders) from a scenario")
    p.add_argument("--R", dest="R", help="controller R coefficients, comma-separated")
    p.add_argument("--S", dest="S", help="controller S coefficients")
    p.add_argument("--T", dest="T", help="controller T coefficients (default R)")
    p.add_argument("--injection", choices=["setpoint", "actuator"], default=None,
                   help="excitation entry point (default: from the data)")  # fmt: skip


def estimator_config(args: argparse.Namespace, defaults: dict[str, int] | None) -> EstimatorConfig:
    """Build the estimator configuration from flags, falling back to scenario defaults."""
    from . import settings as st

    check_flag_ranges(args)
    try:
        given = st.given_flags(st.EstimatorSettings, args)
        return st.estimator_config(st.from_args(st.EstimatorSettings, args), defaults, given)
    except st.SettingError as exc:
        flag = exc.setting.flag or exc.setting.name
        if exc.missing:
            raise CliError(
                f"{flag} is required (or give --scenario for its default orders)"
            ) from exc
        raise CliError(f"{flag}: {exc}") from exc
    except ParameterError as exc:
        raise CliError(f"--{str(exc).split(' ', 1)[0].replace('_', '-')}: {exc}") from exc


def check_flag_ranges(args: argparse.Namespace) -> None:
    """Every estimator flag given, against its setting's type and range (the node's parameter
    has the same, see :mod:`clid_ros.settings`): ``--na 100000000000`` or ``--lam1 1e-300`` are
    one-line errors before anything is allocated or run. A flag at its "not given" value (``-1``
    for the orders) is left to the core, which names what it needs."""
    from . import settings as st

    for _, s in st.specs(st.EstimatorSettings):
        if s.flag is None or getattr(args, s.dest, None) is None:
            continue
        reason = s.check(getattr(args, s.dest))
        if reason is not None:
            raise CliError(f"{s.flag}: {reason}")


def resolve_controller(
    args: argparse.Namespace, injection: str, recorded: RST | None = None,
    *, optional: bool = False,
) -> tuple[RST | None, dict[str, int] | None]:  # fmt: skip
    """The predictor's controller: flags override a recording's, which overrides a scenario's.

    Returns ``(rst_for_the_predictor, default_orders)``; with ``optional`` (a method whose fit
    needs no controller) ``None`` when none is known, else a one-line error.
    """
    from .core.scenarios import build

    defaults = None
    rst: RST | None = recorded
    if args.scenario:
        setup = build(args.scenario, injection=injection)
        defaults = setup.model
        if recorded is None:
            rst = setup.controller.to_rst()
    if args.R or args.S or args.T:
        if not (args.R and args.S):
            raise CliError("--R and --S must be given together (--T defaults to R)")
        R = parse_poly(args.R, "--R")
        S = parse_poly(args.S, "--S")
        T = parse_poly(args.T, "--T") if args.T else None
        try:
            rst = RST.of(R, S, T)
        except ClidError as exc:
            raise CliError(f"--S: {exc}") from exc
    if rst is None:
        if optional:
            return None, defaults
        raise CliError("the controller is unknown: give --scenario NAME or --R … --S … [--T …]")
    from .core.controllers import check_controller

    try:
        check_controller(rst)
    except ParameterError as exc:
        raise CliError(f"--S: {exc}") from exc
    return rst.for_injection(injection), defaults


def hold_fraction(text: str) -> float:
    """``--hold-fraction``: a number in [0, 0.99] (argparse type: a one-line usage error)."""
    try:
        val = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not 0.0 <= val <= 0.99:
        raise argparse.ArgumentTypeError(f"must be in [0, 0.99], got {text}")
    return val


def add_hold_fraction_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--hold-fraction", type=hold_fraction, default=0.0, metavar="F",
                   help="the plant holds this fraction of the controller's answers at random, "
                   "as if late (the real-time defect, reproducible; default 0)")  # fmt: skip


# -- simulate ------------------------------------------------------------------------------------


def cmd_simulate_mimo(args: argparse.Namespace) -> int:
    """``clid simulate --scenario seed004-…``: a seed 004 loop (:mod:`clid_ros.core.mimo`) to a
    MIMO CSV ``t, r1…rm, u1…ul, y1…ym`` (``clid_ros.io.csvio.write_mimo_csv``, issue 14)."""
    from .core.mimo import build_seed004

    if args.injection is not None or args.hold_fraction:
        raise CliError(f"--injection and --hold-fraction do not apply to {args.scenario}")
    if args.samples is not None and args.samples < 10:
        raise CliError(f"--samples must be >= 10, got {args.samples}")
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0, got {args.seed}")
    from .io.csvio import write_mimo_csv

    loop = build_seed004(args.scenario, seed=args.seed, samples=args.samples)
    write_mimo_csv(args.out, loop.t, loop.r, loop.u, loop.y)
    print(
        f"wrote {len(loop)} samples of scenario {loop.name} ({loop.r.shape[1]} setpoint(s), "
        f"{loop.u.shape[1]} input(s), seed {args.seed}) to {args.out}",
        file=sys.stderr,
    )
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from .core.mimo import SEED004_SCENARIOS

    if args.scenario in SEED004_SCENARIOS:
        return cmd_simulate_mimo(args)
    from .core.closedloop import simulate
    from .core.scenarios import build
    from .io.csvio import write_csv

    if args.samples is not None and args.samples < 10:
        raise CliError(f"--samples must be >= 10, got {args.samples}")
    setup = build(args.scenario, injection=args.injection, seed=args.seed, samples=args.samples)
    data = simulate(setup, hold_fraction=args.hold_fraction, seed=args.seed)
    write_csv(args.out, data)
    print(
        f"wrote {len(data)} samples of scenario {setup.name} ({setup.injection} injection, "
        f"seed {args.seed}) to {args.out}",
        file=sys.stderr,
    )
    return 0


# -- identify ------------------------------------------------------------------------------------


def open_source(path: str, segment: int | None = None, samples: int = 0) -> Any:
    """A CSV file or an MCAP recording as a loop-data source, read block by block on each pass
    (:class:`~clid_ros.io.csvio.CsvSource`, :class:`~clid_ros.bag.loopdata.LoopRecording`);
    ``segment``/``samples``: a recording's controller law and the samples to identify of it
    (``clid identify --segment K --samples N``)."""
    if path.lower().endswith(".mcap"):
        from .bag.loopdata import LoopRecording

        return LoopRecording(Path(path), segment=segment, samples=samples)
    if segment or samples:
        raise CliError(f"{path}: --segment and --samples are for MCAP recordings")
    from .io.csvio import CsvSource

    return CsvSource(path)


def prepare_input(
    args: argparse.Namespace, *, controller_optional: bool = False,
) -> tuple[Any, RST | None, str, dict[str, int] | None]:  # fmt: skip
    """The source, the predictor's controller, the injection point and the default orders for
    ``clid identify`` / ``clid report`` (flags override the recording, which overrides the
    scenario); the controller may be None with ``controller_optional``."""
    segment = getattr(args, "segment", None)  # clid identify's (not clid report's)
    if segment is None and args.file.lower().endswith(".mcap"):
        # clid report on a recording that switched law (clid launch --iterate): law 0's
        # samples with law 0's controller, never the laws mixed (the iteration page has them)
        from .bag.loopdata import read_laws

        laws, _ = read_laws(Path(args.file))
        if len(laws) > 1:
            segment = 0  # the result JSON says so: switch_index 0, recording.window
    samples = getattr(args, "samples", None) or 0
    src = open_source(args.file, segment, samples if segment is not None else 0)
    injection = args.injection or src.injection
    if injection == "actuator" and not src.has_actuator_excitation:
        raise CliError(f"{args.file}: --injection actuator needs the column 'ru'")
    head = src.head_meta
    if args.scenario is None and head.get("scenario"):
        args.scenario = head["scenario"]
    rst, defaults = resolve_controller(args, injection, src.recorded_rst,
                                       optional=controller_optional)  # fmt: skip
    if head.get("model") and defaults is None:
        defaults = head["model"]
    return src, rst, injection, defaults


def warn_if_incomplete(
    meta: dict[str, Any], command: str, path: str, samples: int, doing: str
) -> None:
    """A recovered (incomplete) recording gets a warning on stderr (``doing``: what the command
    did with its samples, e.g. "identifying")."""
    if meta and not meta.get("recording_complete", True):
        print(f"clid {command}: warning: {path}: {meta['read_report']}; {doing} the {samples} "
              "recovered samples", file=sys.stderr)  # fmt: skip


def plant_has_integrator(args: argparse.Namespace) -> bool:
    """``--integrator``, or the scenario's (given or recorded: ``prepare_input`` has set
    ``args.scenario``) ``integrator`` (:mod:`clid_ros.core.integrator`)."""
    from .core.scenarios import scenario_spec

    if getattr(args, "integrator", False):
        return True
    return bool(args.scenario and scenario_spec(args.scenario).get("integrator", False))


def cmd_identify(args: argparse.Namespace) -> int:
    from .core.direct import CONTROLLER_FREE_METHODS, DIRECT_METHODS, IDENTIFY_METHODS
    from .core.identification import (
        DivergedError,
        IdentifyRequest,
        excitation_warning,
        format_table,
        run_identification,
    )
    from .core.prefilter import refusal

    if args.indirect_signals is not None and args.algorithm != "indirect":
        raise CliError(f"--indirect-signals is for --algorithm indirect, not {args.algorithm}")
    if args.algorithm == CL_SUBSPACE:
        return _identify_cl_subspace(args)
    if args.rows is not None or args.cols is not None:
        raise CliError(f"--rows and --cols are for --algorithm {CL_SUBSPACE}")
    if args.integrator and (args.sweep or args.algorithm in IDENTIFY_METHODS):
        raise CliError(f"--integrator is for the recursive methods ({', '.join(ALGORITHMS)}), "
                       f"not {'--sweep' if args.sweep else args.algorithm}")  # fmt: skip
    src, rst, injection, defaults = prepare_input(
        args, controller_optional=args.algorithm in CONTROLLER_FREE_METHODS
    )
    if args.algorithm in IDENTIFY_METHODS:
        return _identify_direct(args, src, rst, injection, defaults)
    assert rst is not None  # the recursive methods: required above
    if args.sweep and args.samples:
        raise CliError("--samples is not for --sweep (it identifies every sample of the law)")
    if args.nd is not None or args.nf is not None:  # before --sweep: it would ignore them
        raise CliError("--nd and --nf are for the direct methods "
                       f"({', '.join(DIRECT_METHODS)})")  # fmt: skip
    if args.sweep and args.prefilter is not None:
        raise CliError("--prefilter is not for --sweep")
    why = refusal(args.algorithm) if args.prefilter is not None else None
    if why is not None:
        raise CliError(f"--{why}")
    if args.sweep:
        data, meta = src.load()
        warn_if_incomplete(meta, "identify", args.file, len(data), "identifying")
        return _sweep(args, data, rst, injection, defaults)
    cfg = estimator_config(args, defaults)
    req = IdentifyRequest(config=cfg, controller=rst, injection=injection,
                          two_pass=args.two_pass, history=args.history,
                          max_gap=args.max_gap_samples,
                          operating_point="none" if args.operating_point == "auto"
                          else args.operating_point,
                          integrator=plant_has_integrator(args),
                          prefilter=args.prefilter)  # fmt: skip
    try:
        _, _, res = run_identification(src, req)
    except DivergedError as exc:
        if args.json:  # the diverged state, as the live node reports it
            print(json.dumps({**exc.result, "source": str(args.file)},
                             indent=None if args.compact else 2))  # fmt: skip
        raise
    meta = src.meta()
    warn_if_incomplete(meta, "identify", args.file, res["samples"], "identifying")
    res["source"] = str(args.file)
    if meta:
        res["recording"] = {k: v for k, v in meta.items() if k != "model"}
        if "switch_index" in meta:  # the controller law identified (--segment)
            res["switch_index"], res["switch_stamp"] = meta["switch_index"], meta["switch_stamp"]
    if args.json:
        warning = excitation_warning(res)
        if warning:
            print(f"clid identify: warning: {warning}", file=sys.stderr)
        print(json.dumps(res, indent=None if args.compact else 2))
    else:
        print(format_table(res))
    return 0


def _identify_direct(args: argparse.Namespace, src: Any, rst: RST | None, injection: str,
                     defaults: dict[str, int] | None) -> int:  # fmt: skip
    """``clid identify --algorithm arx|armax|oe|bj|indirect|two-stage|iv``: the whole record in
    memory, one batch fit (:func:`clid_ros.core.direct.identify_direct`), the same JSON and
    validation."""
    from .core.direct import CLOSED_LOOP_METHODS, identify_direct, indirect_warning
    from .core.identification import format_table

    if args.sweep or args.two_pass:
        raise CliError(f"--sweep and --two-pass are for the recursive methods, not "
                       f"{args.algorithm}")  # fmt: skip
    if args.algorithm in CLOSED_LOOP_METHODS and args.nd is not None:
        raise CliError(f"--nd: {args.algorithm} estimates no noise model (C = D = 1)")
    signals = (args.indirect_signals or "y") if args.algorithm == "indirect" else None
    dflt = dict(defaults or {})
    orders: dict[str, int] = {}
    for key in ("na", "nb", "d"):
        val = getattr(args, key, None)
        if key == "na" and args.nf is not None:
            if val is not None and val != args.nf:
                raise CliError(f"--na {val} and --nf {args.nf}: give one (F is the plant's "
                               "denominator)")  # fmt: skip
            val = args.nf
        if val is None or val < 0:
            if key not in dflt:
                raise CliError(f"--{key} is required (no scenario or recording gives it)")
            val = dflt[key]
        orders[key] = int(val)
    data, meta = src.load()
    if args.samples:
        data = data.head(args.samples)
    warn_if_incomplete(meta, "identify", args.file, len(data), "identifying")
    res = identify_direct(data, args.algorithm, na=orders["na"], nb=orders["nb"], d=orders["d"],
                          controller=rst, injection=injection,
                          history=args.history, nc=args.nc, nd=args.nd,
                          prefilter=args.prefilter, indirect_signals=signals)  # fmt: skip
    res["source"] = str(args.file)
    if meta:
        res["recording"] = {k: v for k, v in meta.items() if k != "model"}
        if "switch_index" in meta:
            res["switch_index"], res["switch_stamp"] = meta["switch_index"], meta["switch_stamp"]
    warning = indirect_warning(res)
    if warning:
        print(f"clid identify: warning: {warning}", file=sys.stderr)
    if args.json:
        print(json.dumps(res, indent=None if args.compact else 2))
    else:
        print(format_table(res))
    return 0


def _identify_cl_subspace(args: argparse.Namespace) -> int:
    """``clid identify FILE --algorithm cl-subspace [--rows I] [--cols J]``: a CSV (``t, r, u,
    y`` or ``t, r1…rm, u1…ul, y1…ym``) or a SISO MCAP recording; no controller is needed (one
    given is ignored, with a note); JSON: :meth:`ClSubspaceResult.as_dict` plus the validation
    of :func:`clid_ros.core.clsubspace.validate_cl_subspace`."""
    from .core.clsubspace import cl_subspace_summary

    misplaced = {"--sweep": args.sweep, "--two-pass": args.two_pass,
                 "--prefilter": args.prefilter is not None, "--nd": args.nd is not None,
                 "--nf": args.nf is not None, "--integrator": args.integrator,
                 "--indirect-signals": getattr(args, "indirect_signals", None) is not None,
                 }  # fmt: skip
    for flag, used in misplaced.items():
        if used:
            raise CliError(f"{flag} is not for --algorithm {CL_SUBSPACE}")
    meta: dict[str, Any] = {}
    recorded = False
    if args.file.lower().endswith(".mcap"):
        src = open_source(args.file, args.segment, args.samples)
        data, meta = src.load()
        if args.injection == "actuator" or (args.injection is None and data.ru is not None):
            raise CliError(f"{args.file}: {CL_SUBSPACE} needs setpoint excitation (r), the "
                           "recording excites the actuator (ru)")  # fmt: skip
        warn_if_incomplete(meta, "identify", args.file, len(data), "identifying")
        r, u, y = data.r, data.u, data.y
        recorded = src.recorded_rst is not None
    else:
        if args.segment or args.samples:
            raise CliError(f"{args.file}: --segment and --samples are for MCAP recordings")
        if args.injection == "actuator":
            raise CliError(f"--injection actuator: {CL_SUBSPACE} needs setpoint excitation (r)")
        from .io.csvio import read_mimo_csv

        _, r, u, y = read_mimo_csv(args.file)
    notes: list[str] = []
    if args.R or args.S or args.T or args.scenario or recorded:
        given = ("--R/--S/--T" if args.R or args.S or args.T
                 else "--scenario" if args.scenario else "recorded")  # fmt: skip
        notes.append(f"the controller ({given}) is ignored: {CL_SUBSPACE} needs no controller "
                     "(seed 004 §3)")  # fmt: skip
    res, out = cl_subspace_summary(r, u, y, args.rows, args.cols)
    out["notes"] = notes
    out["source"] = str(args.file)
    if meta:
        out["recording"] = {k: v for k, v in meta.items() if k != "model"}
    for w in res.warnings:
        print(f"clid identify: warning: {w}", file=sys.stderr)
    if args.json:
        print(json.dumps(out, indent=None if args.compact else 2))
    else:
        print(format_cl_subspace(out, res))
    return 0


def format_cl_subspace(out: dict[str, Any], res: Any) -> str:
    """The human-readable ``clid identify --algorithm cl-subspace`` table: per output/input
    pair ``k, g_k ± σ, s_k ± σ``, the noise model ``l_{k−1} ± σ``, the validation."""
    m, q = res.outputs, res.inputs
    lines = [f"{CL_SUBSPACE}: {out['samples']} samples, rows {res.rows}, cols {res.cols}, "
             f"{m} output(s), {q} input(s); L^I_c condition {res.condition:.3g}",
             "feedthrough g_0 (in s_k): " + ", ".join(
                 f"{res.feedthrough[a, b]:.4g} ± {res.feedthrough_std[a, b]:.2g}"
                 for a in range(m) for b in range(q))]  # fmt: skip
    for a in range(m):
        for b in range(q):
            tag = "" if m == q == 1 else f" y{a + 1}/u{b + 1}"
            lines.append(f"  k {'g_k' + tag:>18} {'±σ':>9} {'s_k' + tag:>18} {'±σ':>9}")
            for k in range(res.rows):
                lines.append(f"{k + 1:3d} {res.impulse[k, a, b]:18.6g} "
                             f"{res.impulse_std[k, a, b]:9.2g} {res.step[k, a, b]:18.6g} "
                             f"{res.step_std[k, a, b]:9.2g}")  # fmt: skip
    for a in range(m):
        for b in range(m):
            tag = "" if m == 1 else f" y{a + 1}/e{b + 1}"
            lines.append(f"  k {'l_k' + tag:>18} {'±σ':>9}")
            for k in range(res.rows):
                lines.append(f"{k:3d} {res.noise_impulse[k, a, b]:18.6g} "
                             f"{res.noise_std[k, a, b]:9.2g}")  # fmt: skip
    v = out.get("validation")
    if v:
        w, f = v["whiteness"], v["fit"]
        rn = w["rn_max"] if isinstance(w["rn_max"], dict) else {"e": w["rn_max"]}
        fp = f["fit_percent"] if isinstance(f["fit_percent"], dict) else {"y": f["fit_percent"]}
        rn_txt = ", ".join(f"{k} {v:.3g}" if v is not None else f"{k} nan" for k, v in rn.items())
        fit_txt = ", ".join(f"{k} {v:.1f} %" if v is not None else f"{k} nan"
                            for k, v in fp.items())  # fmt: skip
        lines.append(f"noise whiteness: max|RN| {rn_txt} (bound {w['rn_threshold']:.3g}, "
                     f"practical {w['rn_practical_threshold']}): "
                     f"{'pass' if w['passed'] else 'FAIL'}")  # fmt: skip
        lines.append(f"fit (deterministic part, last {f['samples']} samples): {fit_txt}")
    lines.extend(f"note: {n}" for n in out.get("notes", []))
    return "\n".join(lines)


def _sweep(
    args: argparse.Namespace, data: Any, rst: RST, injection: str, defaults: dict[str, int] | None
) -> int:
    from .core.sweep import format_sweep, grid_configs, parse_grid, run_sweep

    grid = parse_grid(args.sweep)
    dflt = dict(defaults or {})
    for key in ("na", "nb", "d"):  # keys the grid sweeps need no fixed value
        if key in grid:
            dflt.setdefault(key, grid[key][0])
    base = estimator_config(args, dflt)
    configs = grid_configs(base, grid)
    results = run_sweep(data, rst, injection, configs, two_pass=args.two_pass,
                        workers=args.workers)  # fmt: skip
    if args.json:
        print(json.dumps({"sweep": args.sweep, "algorithm": base.algorithm,
                          "models": len(results), "results": results},
                         indent=None if args.compact else 2))  # fmt: skip
    else:
        print(f"sweep {args.sweep}: {len(results)} models, algorithm {base.algorithm} "
              "(ranked: uncorrelation, nu-gap verdicts, then AIC, nu-gap)")  # fmt: skip
        print(format_sweep(results))
    return 0


# -- rst -----------------------------------------------------------------------------------------

PID_KEYS = ("kp", "ki", "kd", "tf", "ti", "td")


def pid_gains(text: str) -> dict[str, float]:
    """``--pid kp=2,ki=1,kd=0.1[,tf=0.01]`` → gains (argparse type: a one-line usage error).

    Which keys a form takes is the core's check (:data:`clid_ros.core.pidforms.FORM_GAINS`)."""
    gains: dict[str, float] = {}
    for item in text.replace(" ", "").split(","):
        key, sep, value = item.partition("=")
        if not sep or key not in PID_KEYS:
            raise argparse.ArgumentTypeError(
                f"expected KEY=NUMBER items with KEY in {', '.join(PID_KEYS)}, got {item!r}"
            )
        if key in gains:
            raise argparse.ArgumentTypeError(f"{key} given twice")
        try:
            gains[key] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{key}: not a number: {value!r}") from None
    return gains


def rst_flags(rst: RST) -> str:
    """``--R=… --S=… --T=…`` as ``clid identify`` parses them (:func:`parse_poly`); ``repr``
    floats round-trip exactly, and ``--R=`` keeps a leading minus sign from reading as a flag."""
    return " ".join(
        f"--{name}=" + ",".join(repr(float(c)) for c in getattr(rst, name)) for name in "RST"
    )


def cmd_rst(args: argparse.Namespace) -> int:
    from .core.pidforms import PidForm

    try:
        pid = PidForm.of(args.form, sample_time=args.sample_time,
                         derivative_on=args.derivative_on, **args.pid)  # fmt: skip
    except ParameterError as exc:
        first = str(exc).split(" ", 1)[0]
        flag = {"form": "--form", "sample_time": "--sample-time"}.get(first, "--pid")
        raise CliError(f"{flag}: {exc}") from exc
    if args.json:
        print(json.dumps(pid.as_dict()))
    else:
        print(rst_flags(pid.to_rst()))
    return 0


# -- design --------------------------------------------------------------------------------------


def aux_poles_arg(text: str) -> list[float]:
    """``--aux-poles 0.3,0.2`` → floats (argparse type: a one-line usage error)."""
    try:
        return [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def read_model(path: str) -> dict[str, Any]:
    """A ``clid identify --json`` result as a dict (its ``A`` and ``B`` checked); one-line errors
    naming the file."""
    try:
        with open(path, encoding="utf-8") as fh:
            model = json.load(fh)
    except json.JSONDecodeError as exc:
        raise CliError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise CliError(f"{path}: not a JSON text file") from None
    if not isinstance(model, dict):
        raise CliError(f"{path}: expected a JSON object (a clid identify --json result)")
    for key in ("A", "B"):
        val = model.get(key)
        if (
            not isinstance(val, list)
            or not val
            or not all(isinstance(c, int | float) and not isinstance(c, bool) for c in val)
        ):
            raise CliError(f"{path}: {key!r} missing or not a list of numbers "
                           "(expected a clid identify --json result)")  # fmt: skip
    return model


def load_model(path: str) -> tuple[list[float], list[float], float | None]:
    """``A``, ``B`` and the sample time (``sample_time`` or ``recording.sample_time``, else
    None) of a ``clid identify --json`` result; one-line errors naming the file."""
    model = read_model(path)
    return model["A"], model["B"], model_sample_time(model)


def model_sample_time(model: dict[str, Any]) -> float | None:
    ts = model.get("sample_time")
    rec = model.get("recording")
    if ts is None and isinstance(rec, dict):
        ts = rec.get("sample_time")
    return float(ts) if isinstance(ts, int | float) and not isinstance(ts, bool) else None


#: ``clid design`` flags that belong to one method only (flag, attribute, methods)
_DESIGN_METHOD_FLAGS = (
    ("--bandwidth", "bandwidth", ("rst",)),
    ("--damping", "damping", ("rst",)),
    ("--aux-poles", "aux_poles", ("rst",)),
    ("--no-integrator", "no_integrator", ("rst",)),
    ("--open-nyquist", "open_nyquist", ("rst",)),
    ("--lam", "lam", ("pid", "dmc")),
    ("--p", "p", ("dmc",)),
    ("--m", "m", ("dmc",)),
    ("--gamma", "gamma", ("dmc",)),
    ("--model-horizon", "model_horizon", ("dmc",)),
)


def _design_options(args: argparse.Namespace) -> tuple[float, dict[str, Any]]:
    """The authority and the ``design()`` options of ``clid design``'s flags."""
    for flag, attr, methods in _DESIGN_METHOD_FLAGS:
        val = getattr(args, attr)
        if args.method not in methods and val not in (None, False, []):
            raise CliError(f"{flag} applies to --method {'/'.join(methods)} only")
    if args.method == "rst":
        if args.bandwidth is None:
            raise CliError("--method rst needs --bandwidth W")
        opts: dict[str, Any] = {"damping": 0.9 if args.damping is None else args.damping,
                                "aux_poles": args.aux_poles or [],
                                "integrator": not args.no_integrator,
                                "open_nyquist": args.open_nyquist}  # fmt: skip
        return args.bandwidth, opts
    if args.lam is None:
        raise CliError(f"--method {args.method} needs --lam L")
    opts = {}
    if args.method == "dmc":
        for key in ("p", "m", "gamma", "model_horizon"):
            if getattr(args, key) is not None:
                opts[key] = getattr(args, key)
    return args.lam, opts


def _design_error(args: argparse.Namespace, exc: ClidError) -> CliError:
    """A design error with the flag it names (the message's first word), else the model file."""
    first = str(exc).split(" ", 1)[0]
    authority = "--bandwidth" if args.method == "rst" else "--lam"
    flag = {"bandwidth": "--bandwidth", "authority": authority, "damping": "--damping",
            "sample_time": "--sample-time", "min_modulus_margin": "--min-modulus-margin",
            "lam": "--lam", "p": "--p", "m": "--m", "gamma": "--gamma",
            "n": "--model-horizon", "step_response": "--model-horizon",
            "excitation_variance": "--excitation-variance",
            "noise_variance": "--noise-variance"}.get(first)  # fmt: skip
    if flag is None and first.startswith("aux_poles"):
        flag = "--aux-poles"
    return CliError(f"{flag}: {exc}" if flag else f"{args.model}: {exc}")


def cmd_design(args: argparse.Namespace) -> int:
    from .core.design import design
    from .core.performance import predict_performance

    model = read_model(args.model)
    A, B = model["A"], model["B"]
    ts = model_sample_time(model) if args.sample_time is None else args.sample_time
    if ts is None:
        raise CliError(f"{args.model} carries no sample time: give --sample-time TS")
    authority, opts = _design_options(args)
    injection = args.injection
    if injection is None:
        injection = model.get("injection") or "setpoint"
        if injection not in ("setpoint", "actuator"):
            raise CliError(f"{args.model}: injection must be 'setpoint' or 'actuator', "
                           f"got {injection!r}")  # fmt: skip
    noise = args.noise_variance
    if noise is None:
        ev = model.get("error_variance")
        noise = float(ev) if isinstance(ev, int | float) and not isinstance(ev, bool) else 0.0
    C = model.get("C")  # the noise model of an xcloe result, else C = 1
    if not (isinstance(C, list) and C and all(isinstance(c, int | float) for c in C)):
        C = None
    try:
        res = design(args.method, A, B, sample_time=ts, authority=authority,
                     min_modulus_margin=args.min_modulus_margin, detune=args.detune,
                     **opts)  # fmt: skip
        pred = predict_performance(A, B, res.rst(), injection=injection,
                                   excitation_variance=args.excitation_variance,
                                   noise_variance=noise, C=C)  # fmt: skip
    except ClidError as exc:
        raise _design_error(args, exc) from exc
    if args.json:
        print(json.dumps({**res.as_dict(), "predicted": pred.as_dict()}))
        return 0
    print(rst_flags(res.rst()))
    print("closed-loop poles: " + ", ".join(f"{re:.6g}{im:+.6g}j" for re, im in res.poles))
    dm = res.delay_margin_samples
    print(f"modulus margin: {res.modulus_margin:.4g}")
    print("delay margin: " + ("inf (|L| < 1 at every frequency)" if dm is None
                              else f"{res.delay_margin_s:.4g} s ({dm:.4g} samples)"))  # fmt: skip
    x = res.extra
    settings = res.controller["settings"]
    if res.method == "pid":
        print(f"fopdt: k={x['k']:.6g} tau={x['tau']:.6g} s theta={x['theta']:.6g} s "
              f"(theta + hold {x['theta_design']:.6g} s)")  # fmt: skip
        gains = " ".join(f"{k}={settings[k]!r}" for k in ("kp", "ki", "kd", "tf"))
        print(f"controller: pid {gains}")
    elif res.method == "dmc":
        print(f"controller: dmc p={x['p']} m={x['m']} gamma={x['gamma']!r} lam={x['lam']!r} "
              f"model_horizon={x['model_horizon']}")  # fmt: skip
    if res.detuned:
        print(f"detuned: authority {res.requested_authority:g} -> {res.authority:.6g}")
    print(f"predicted variances: output {pred.output_variance:.6g}, input "
          f"{pred.input_variance:.6g} (injection {injection}, excitation variance "
          f"{args.excitation_variance:g}, noise variance {noise:g})")  # fmt: skip
    return 0


# -- entry point ---------------------------------------------------------------------------------

Command = Callable[[argparse.Namespace], int]

#: modules that add subcommands through ``register(subparsers, handlers)``
EXTENSION_MODULES = (
    "clid_ros.launcher",
    "clid_ros.bag.commands",
    "clid_ros.report",
    "clid_ros.monitor",
)


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, Command]]:
    from .core.scenarios import scenario_names

    parser = OneLineParser(
        prog="clid", description="Closed-loop system identification (CLOE family) for ROS 2"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    handlers: dict[str, Command] = {}

    p = sub.add_parser("simulate", help="simulate a scenario's closed loop to CSV")
    from .core.mimo import SEED004_SCENARIOS

    p.add_argument("--scenario", required=True, choices=[*scenario_names(), *SEED004_SCENARIOS])
    p.add_argument("--seed", type=int, default=0, help="noise seed (default 0)")
    p.add_argument("--samples", type=int, default=None, help="number of samples")
    p.add_argument("--injection", choices=["setpoint", "actuator"], default=None)
    p.add_argument("--out", required=True, help="output CSV file")
    add_hold_fraction_arg(p)
    handlers["simulate"] = cmd_simulate

    p = sub.add_parser("identify", help="identify a plant model from recorded closed-loop data")
    p.add_argument("file", help="CSV (t,r,u,y[,ru]) or MCAP recording")
    add_model_args(p)
    add_direct_args(p)
    add_cl_subspace_args(p)
    add_controller_args(p)
    p.add_argument(
        "--sweep",
        default=None,
        metavar="GRID",
        help="identify a grid such as na=1:4,nb=1:4,d=0:2 in parallel and rank it",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="processes for --sweep (default: the number of cores)",
    )
    p.add_argument("--segment", type=non_negative_int, default=0, metavar="K",
                   help="MCAP: identify the samples of controller law K (its switch_index, see "
                   "clid info) with its controller (default 0: the first law)")  # fmt: skip
    p.add_argument("--samples", type=non_negative_int, default=0, metavar="N",
                   help="MCAP: stop after N samples of the law, as the live estimator's "
                   "samples parameter (default 0: all)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--compact", action="store_true", help="JSON on one line")
    handlers["identify"] = cmd_identify

    p = sub.add_parser("rst", help="the exact RST of a PID given by its gains and form")
    p.add_argument("--pid", required=True, type=pid_gains, metavar="KEY=V,…",
                   help="gains: kp,ki,kd[,tf] (form ideal: kp,ti,td[,tf])")  # fmt: skip
    p.add_argument("--form", required=True,
                   choices=["control_toolbox", "control_toolbox_legacy", "parallel_tustin",
                            "ideal"])  # fmt: skip
    p.add_argument("--sample-time", required=True, type=float, metavar="DT",
                   help="sample time [s]")  # fmt: skip
    p.add_argument("--derivative-on", choices=["error", "measurement"], default="error",
                   help="the D term acts on e = r - y or on -y (default error)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    handlers["rst"] = cmd_rst

    p = sub.add_parser("design", help="a controller (rst, pid, dmc) designed on a clid identify "
                       "--json model")  # fmt: skip
    p.add_argument("model", metavar="MODEL.json", help="a clid identify --json result")
    p.add_argument("--method", choices=["rst", "pid", "dmc"], default="rst",
                   help="rst: pole placement; pid: IMC on an FOPDT fit; dmc: the model's step "
                   "response (default rst)")  # fmt: skip
    p.add_argument("--bandwidth", type=float, default=None, metavar="W",
                   help="rst: natural frequency w0 of the dominant pair, rad/s")  # fmt: skip
    p.add_argument("--damping", type=float, default=None, metavar="Z",
                   help="rst: damping of the dominant pair (default 0.9)")  # fmt: skip
    p.add_argument("--aux-poles", type=aux_poles_arg, default=[], metavar="Z1,Z2",
                   help="rst: auxiliary real closed-loop poles (z-plane)")  # fmt: skip
    p.add_argument("--no-integrator", action="store_true",
                   help="rst: no fixed integrator 1 - q^-1 in S")  # fmt: skip
    p.add_argument("--open-nyquist", action="store_true",
                   help="rst: fixed part 1 + q^-1 in R (loop opened at Nyquist)")  # fmt: skip
    p.add_argument("--lam", type=float, default=None, metavar="L",
                   help="pid: IMC lambda [s]; dmc: move suppression Lambda")  # fmt: skip
    p.add_argument("--p", type=positive_int, default=None, metavar="P",
                   help="dmc: prediction horizon (default 50)")  # fmt: skip
    p.add_argument("--m", type=positive_int, default=None, metavar="M",
                   help="dmc: control horizon (default 5)")  # fmt: skip
    p.add_argument("--gamma", type=float, default=None, metavar="G",
                   help="dmc: output weight (default 1)")  # fmt: skip
    p.add_argument("--model-horizon", type=positive_int, default=None, metavar="N",
                   help="dmc: step-response coefficients (default: until the model settles, "
                   ">= P)")  # fmt: skip
    p.add_argument("--sample-time", type=float, default=None, metavar="TS",
                   help="sample time [s] (default: the model's, if it carries one)")  # fmt: skip
    p.add_argument("--min-modulus-margin", type=float, default=0.5, metavar="M",
                   help="refuse a design whose modulus margin is below M (default .5)")  # fmt: skip
    p.add_argument("--detune", action="store_true",
                   help="below the margin, step the authority down until it holds")  # fmt: skip
    p.add_argument("--injection", choices=["setpoint", "actuator"], default=None,
                   help="where the excitation enters (default: the model's)")  # fmt: skip
    p.add_argument("--excitation-variance", type=float, default=1.0, metavar="V",
                   help="variance of the white excitation (default 1)")  # fmt: skip
    p.add_argument("--noise-variance", type=float, default=None, metavar="S2",
                   help="noise variance (default: the model's error_variance, else 0)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print one JSON object")
    handlers["design"] = cmd_design

    for extension in _extensions():
        extension(sub, handlers)
    return parser, handlers


def _extensions() -> list[Callable[[Any, dict[str, Command]], None]]:
    """Subcommands contributed by other modules (ROS launcher, recordings, reports, monitor);
    each module imports what its command needs when the command runs."""
    import importlib

    return [importlib.import_module(name).register for name in EXTENSION_MODULES]


def main(argv: Sequence[str] | None = None) -> int:
    parser, handlers = build_parser()
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    import numpy as np

    # IEEE arithmetic stays as it is (an overflow gives inf, checked where it matters: the
    # divergence stop, the validation); numpy's RuntimeWarnings would only break the one-line
    # error a command promises (the interpreted kernel works on numpy scalars)
    np.seterr(over="ignore", invalid="ignore", divide="ignore", under="ignore")
    try:
        return handlers[args.command](args)
    except BrokenPipeError:  # the reader went away (`clid identify … | head`): quiet, as a
        # Unix tool killed by SIGPIPE; stdout to /dev/null so the exit's flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_BROKEN_PIPE
    except (ClidError, OSError) as exc:
        print(f"clid {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"clid {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
