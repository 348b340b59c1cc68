"""``clid launch``: start plant, controller, excitation and estimator as separate OS processes.

What ``ros2 launch`` would do, without the launch package (not installable here): each node runs
``python -m clid_ros.nodes.<name> --ros-args -p …`` in its own process; the launcher waits for the
estimator's final result (``clid/estimator/result``), prints it (table, or ``--json`` in the shape
of ``clid identify --json``) and stops every child with SIGINT (then SIGTERM, then SIGKILL after
timeouts). Ctrl-C stops the children the same way. Exit status: 0 on success, 1 if the run did not
complete (a node failed, the estimator reported an error on its status — a divergence, an
inconsistent controller: the run stops at once with that reason — or ``--timeout``), 130 on
Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .cli import CliError, Command, add_hold_fraction_arg, add_model_args, estimator_config

NODE_NAMES = ("plant", "controller", "excitation", "estimator")
#: seconds between "every loop node matched" and the first real-time sample
REALTIME_START_DELAY = 1.0


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log_path: Path

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])


def _param(name: str, value: Any) -> list[str]:
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, float):
        text = repr(value)
    elif isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value) and value:
        text = "[" + ",".join("'" + v.replace("'", "''") + "'" for v in value) + "]"  # YAML
    elif isinstance(value, (list, tuple)):
        text = "[" + ",".join(repr(float(v)) for v in value) + "]"
    else:
        text = str(value)
    return ["-p", f"{name}:={text}"]


@dataclass
class LaunchPlan:
    """Which node processes to start, with which ROS parameters."""

    nodes: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: node process name -> module under clid_ros.nodes (default: the same name)
    modules: dict[str, str] = field(default_factory=dict)
    #: extra ROS arguments per node (remaps ``-r a:=b``, ``--params-file F``), before the ``-p``s
    ros_args: dict[str, list[str]] = field(default_factory=dict)
    extra: dict[str, list[str]] = field(default_factory=dict)  # additional processes
    #: run the installed executables ``<prefix>/<node>`` (a colcon ``lib/clid_ros``) instead of
    #: ``python -m clid_ros.nodes.run <node>``
    executable_prefix: Path | None = None

    def command(self, name: str) -> list[str]:
        module = self.modules.get(name, name)
        if self.executable_prefix is not None:
            args = [str(self.executable_prefix / module), "--ros-args"]
        else:
            args = [sys.executable, "-m", "clid_ros.nodes.run", module, "--ros-args"]
        args += self.ros_args.get(name, [])
        for key, val in self.nodes[name].items():
            args += _param(key, val)
        return args


def node_params(s: object, names: Any) -> dict[str, Any]:
    """``{parameter: value}`` of the settings object's parameters ``names``, each value of its
    setting's type (a double stays a double on the command line)."""
    from . import settings as st

    out: dict[str, Any] = {}
    for name in names:
        attr, spec = st.spec_of(s, name)
        v = getattr(s, attr)
        out[name] = float(v) if spec.type == "float" else v
    return out


def make_plan(args: argparse.Namespace, *, recorder: bool = False) -> LaunchPlan:
    """Node parameters for a ``clid launch`` run (shared by recording and tests), from the
    nodes' settings objects; ``wait_for_subscribers`` counts who subscribes what."""
    from . import settings as st
    from . import wire

    over = {"sample_time": args.sample_time} if getattr(args, "sample_time", None) else None
    loop: dict[str, Any] = {
        "scenario": args.scenario, "injection": args.injection or "", "seed": args.seed,
        "samples": args.samples or 0, "mode": "realtime" if args.realtime else "lockstep",
    }  # fmt: skip
    if over:
        loop["sample_time"] = float(args.sample_time)
    setup = st.PlantSettings(**loop).build_setup()
    loop.update(injection=setup.injection, samples=setup.samples)
    cfg = estimator_config(args, setup.model)
    est = st.from_args(
        st.EstimatorSettings, args, scenario=args.scenario, na=cfg.na, nb=cfg.nb, d=cfg.d,
        nc=cfg.nc_eff, samples=setup.samples,
        # the periodic validation never holds up a real-time sample
        validate_in_background=bool(args.realtime),
        # the estimator takes y from the controller's answer (one subscription less per sample;
        # the recorder still records the plant's own clid/y)
        y_source="controller",
        # the scenario's plant has an integrator (or --integrator)
        integrator=bool(getattr(args, "integrator", None) or setup.spec.get("integrator", False)),
    )  # fmt: skip
    nodes: dict[str, object] = {
        # let discovery settle before the first real-time sample: a reader still being matched
        # can hold up a Fast DDS publisher for a few hundred ms (measured: 1 run in 8 without)
        "plant": st.PlantSettings(**loop, realtime_start_delay=REALTIME_START_DELAY
                                  if args.realtime else 0.0),
        "controller": st.ControllerSettings(**loop),
        "excitation": st.ExcitationSettings(**loop),
        "estimator": est,
    }  # fmt: skip
    iterate = iteration_plan(args, setup) if getattr(args, "iterate", None) else None
    if iterate is not None:
        nodes["designer"] = iterate[0]
    if recorder:
        # both ends of every estimator output matched before the loop starts: the estimator
        # waits for its writers' subscribers, the recorder for its readers' publishers
        nodes["recorder"] = st.RecorderSettings(
            path=str(Path(args.record).resolve()),
            wait_for_publishers=[wire.absolute(t) for t in st.ESTIMATOR_OUTPUTS],
        )
    single = getattr(args, "loop_process", "split") == "single"
    if single:  # plant and controller stepped in one process (nodes/loop.py)
        del nodes["plant"], nodes["controller"]
        nodes = {"loop": st.LoopNodeSettings(**loop), **nodes}
    nodes = st.with_wait_counts(nodes)
    for s in nodes.values():
        st.validate(s)
    plan = LaunchPlan()
    names = [*loop, "wait_for_subscribers"]
    plant = "loop" if single else "plant"
    plan.nodes[plant] = node_params(
        nodes[plant],
        [*names, "wait_for_status_subscribers"] + (["wait_for_u_subscribers"] if single else []),
    )
    if args.realtime:
        plan.nodes[plant]["realtime_start_delay"] = REALTIME_START_DELAY
    if getattr(args, "hold_fraction", 0.0):
        plan.nodes[plant]["hold_fraction"] = float(args.hold_fraction)
    if not single:
        plan.nodes["controller"] = node_params(nodes["controller"], names)
    plan.nodes["excitation"] = node_params(nodes["excitation"], names)
    est_names = ["algorithm", "scenario", "na", "nb", "d", "nc", "fin", "lam1", "lam0",
                 "samples", "validate_every", "publish_every"]  # fmt: skip
    if args.realtime:
        est_names.append("validate_in_background")
    est_names += [n for n, v in (("trace_target", est.trace_target), ("trace_max", est.trace_max),
                                 ("filter_after", est.filter_after >= 0)) if v]  # fmt: skip
    est_names += ["y_source", "wait_for_subscribers"] + (["integrator"] if est.integrator else [])
    if est.history != st.EstimatorSettings.history:
        est_names.append("history")
    plan.nodes["estimator"] = node_params(nodes["estimator"], est_names)
    prio = getattr(args, "rt_priority", 0) or 0
    if prio:
        # the loop's four processes; the recorder stays under the default policy (it writes
        # files and has a deep queue)
        for name in (*NODE_NAMES, "loop"):
            if name in plan.nodes:
                plan.nodes[name]["realtime_priority"] = int(prio)
    if recorder:
        plan.nodes["recorder"] = node_params(nodes["recorder"], ["path", "wait_for_publishers"])
    if iterate is not None:
        ds, params = iterate
        plan.nodes["designer"] = node_params(ds, [
            "scenario", "injection", "samples", "iterations", "initial_model_error",
            "authority_from", "authority_to", "threshold", "rho", "min_modulus_margin",
            "candidates"])  # fmt: skip
        if over:
            plan.nodes["designer"]["sample_time"] = float(args.sample_time)
        # the loop runs until the designer is done; the controller starts with C_0
        for name in ("plant", "controller", "excitation"):
            plan.nodes[name]["samples"] = -1
        plan.nodes["controller"].update(params)
    if getattr(args, "params_file", None):
        for name in plan.nodes:
            plan.ros_args[name] = ["--params-file", str(args.params_file)]
    return plan


def parse_authority(text: str | None) -> tuple[float, float] | None:
    """``--authority FROM:TO`` (None: the method's default)."""
    if text is None:
        return None
    parts = text.split(":")
    try:
        lo, hi = (float(p) for p in parts)
    except ValueError:
        raise CliError(f"--authority must be FROM:TO (two numbers), got {text!r}") from None
    return lo, hi


def iteration_plan(args: argparse.Namespace, setup: Any) -> tuple[Any, dict[str, Any]]:
    """``--iterate``: the designer's settings and the controller node's parameters of ``C_0``
    (:func:`clid_ros.core.iteration.scenario_iteration`, the function the designer runs too)."""
    from . import settings as st
    from .core.errors import ClidError
    from .core.iteration import controller_parameters, scenario_iteration

    if getattr(args, "loop_process", "split") == "single":
        raise CliError("--iterate needs the controller node (--loop-process split): the designer "
                       "deploys each new law through its parameters")  # fmt: skip
    auth = parse_authority(args.authority)
    ds = st.DesignerSettings(
        scenario=args.scenario, injection=setup.injection, samples=setup.samples,
        iterations=int(args.iterate), initial_model_error=float(args.initial_model_error),
        authority_from=auth[0] if auth else 0.0, authority_to=auth[1] if auth else 0.0)  # fmt: skip
    try:
        st.validate(ds)
        _, c0, _ = scenario_iteration(setup, iterations=ds.iterations,
                                      initial_model_error=ds.initial_model_error,
                                      authority=ds.authority())  # fmt: skip
    except ClidError as exc:
        raise CliError(f"--iterate: {exc}") from exc
    return ds, controller_parameters(c0)


class Launcher:
    """Start the plan's processes, wait for the result, stop everything cleanly."""

    def __init__(self, plan: LaunchPlan, *, log_dir: Path, env: dict[str, str] | None = None,
                 progress: bool = True) -> None:  # fmt: skip
        self.plan = plan
        self.log_dir = log_dir
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("PYTHONUNBUFFERED", "1")
        self.children: list[Child] = []
        self.progress = progress

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        cmds = {name: self.plan.command(name) for name in self.plan.nodes}
        cmds.update(self.plan.extra)
        for name, cmd in cmds.items():
            log = self.log_dir / f"{name}.log"
            fh = open(log, "wb")  # noqa: SIM115 - the child owns it for its lifetime
            proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env,
                                    stdin=subprocess.DEVNULL)  # fmt: skip
            fh.close()
            self.children.append(Child(name, proc, log))

    def failed_child(self) -> Child | None:
        for ch in self.children:
            code = ch.proc.poll()
            if code is not None and code != 0:
                return ch
        return None

    def stop(self, grace: float = 5.0, children: list[Child] | None = None) -> None:
        """SIGINT every child (or those given), then SIGTERM, then SIGKILL: no orphans."""
        targets = self.children if children is None else children
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            alive = [ch for ch in targets if ch.proc.poll() is None]
            if not alive:
                return
            for ch in alive:
                with contextlib.suppress(ProcessLookupError):
                    ch.proc.send_signal(sig)
            deadline = time.monotonic() + wait
            for ch in alive:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    ch.proc.wait(timeout=max(0.0, deadline - time.monotonic()))


class ResultWatcher:
    """An rclpy node in the launcher process that waits for the estimator's result and status."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        from . import wire
        from .nodes import common as c

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=["--ros-args", "--disable-rosout-logs"])
        self.node = rclpy.create_node("clid_launch", context=self.context)
        self.result: dict[str, Any] | None = None
        self.status: dict[str, Any] = {}
        self.recorder: dict[str, Any] = {}
        #: the designer's last iteration record (``--iterate``) and how many came
        self.designer: dict[str, Any] = {}
        self.designer_messages = 0
        self.node.create_subscription(String, wire.TOPIC_RESULT, self._on_result, c.LATCHED_QOS)
        self.node.create_subscription(String, wire.TOPIC_DESIGNER, self._on_designer,
                                      c.LATCHED_QOS)  # fmt: skip
        self.node.create_subscription(String, wire.status_topic("estimator"), self._on_status,
                                      c.LATCHED_QOS)  # fmt: skip
        self.node.create_subscription(String, wire.status_topic("recorder"), self._on_recorder,
                                      c.LATCHED_QOS)  # fmt: skip
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _on_result(self, msg: Any) -> None:
        self.result = json.loads(msg.data)

    def _on_designer(self, msg: Any) -> None:
        self.designer = json.loads(msg.data)
        self.designer_messages += 1

    def done(self, iterate: bool) -> bool:
        """The run is complete: the estimator's result, or (``--iterate``) the designer done."""
        if iterate:
            return self.designer.get("state") == "done"
        return self.result is not None

    def _on_status(self, msg: Any) -> None:
        self.status = json.loads(msg.data)

    def _on_recorder(self, msg: Any) -> None:
        self.recorder = json.loads(msg.data)

    def recorder_has(self, samples: int) -> bool:
        """The recorder received every loop sample and the final result (and every designer
        record the launcher saw)."""
        from .wire import TOPIC_DESIGNER, TOPIC_RESULT, TOPIC_Y, absolute

        got = self.recorder.get("received", {})
        if got.get(absolute(TOPIC_DESIGNER), 0) < self.designer_messages:
            return False
        return bool(got.get(absolute(TOPIC_RESULT))) and got.get(absolute(TOPIC_Y), 0) >= samples

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def run_plan(
    plan: LaunchPlan, *, timeout: float, log_dir: Path, progress: bool = True,
    total: int | None = None, iterate: bool = False,
) -> tuple[int, dict[str, Any] | None, str]:  # fmt: skip
    """Run a plan to completion. Returns ``(exit_code, result_or_None, error_text)``; with
    ``iterate`` the result is the designer's record (done), the estimator's last result under
    ``"result"``."""
    launcher = Launcher(plan, log_dir=log_dir, progress=progress)
    watcher = ResultWatcher()
    code, error = 1, ""
    t0 = time.monotonic()
    last_print = 0.0
    try:
        launcher.start()
        while True:
            if watcher.done(iterate):
                code = 0
                break
            if iterate and watcher.designer.get("error"):
                error = f"the designer stopped: {watcher.designer['error']}"
                break
            bad = launcher.failed_child()
            if bad is not None:
                error = (f"node '{bad.name}' exited with status {bad.proc.returncode}; "
                         f"last lines of {bad.log_path}:\n{bad.tail()}")  # fmt: skip
                break
            if watcher.status.get("error"):  # diverged, inconsistent controller: stopped
                error = f"the estimator stopped: {watcher.status['error']}"
                break
            if time.monotonic() - t0 > timeout:
                error = f"timed out after {timeout:.0f} s (logs in {log_dir})"
                break
            now = time.monotonic()
            if progress and now - last_print > 0.5 and watcher.status.get("sample"):
                n = watcher.status["sample"]
                rate = watcher.status.get("rate") or 0.0
                of = f"/{total}" if total else ""
                it = ""
                if iterate and watcher.designer.get("iterations"):
                    it = f"iteration {len(watcher.designer['iterations']) - 1}: "
                print(f"\r  {it}sample {n}{of}  {rate:,.0f} samples/s", end="", file=sys.stderr)
                last_print = now
            time.sleep(0.02)
    except KeyboardInterrupt:
        code, error = 130, "interrupted"
    finally:
        if progress and last_print:
            print(file=sys.stderr)
        rec = [ch for ch in launcher.children if ch.name == "recorder"]
        if rec and code == 0:
            # let the recorder take in the last messages before the loop goes away
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline and not watcher.recorder_has(total or 0):
                time.sleep(0.05)
            if not watcher.recorder_has(total or 0):
                code = 1
                error = (f"the recorder did not receive every sample and the result in time "
                         f"(received {watcher.recorder.get('received')})")  # fmt: skip
        launcher.stop(children=[ch for ch in launcher.children if ch.name != "recorder"])
        launcher.stop(children=rec)  # last: it takes in what the others sent until the end
        watcher.close()
    if iterate:
        out = dict(watcher.designer) if watcher.designer else None
        if out is not None:
            out["result"] = watcher.result
        return code, out, error
    return code, watcher.result, error


def cmd_launch(args: argparse.Namespace) -> int:
    import tempfile

    from .core.identification import format_table
    from .core.late import LATE_WARN_FRACTION

    if args.samples is not None and args.samples < 10:
        raise CliError(f"--samples must be >= 10, got {args.samples}")
    if args.two_pass:
        raise CliError("--two-pass needs the whole record: it is for `clid identify` only")
    check_rt_priority(args)
    # -- report (issue #5): the report is made from the run's recording --------------------------
    if args.report:
        report_dir = Path(args.report)
        if report_dir.exists() and not report_dir.is_dir():
            raise CliError(f"--report: {report_dir} exists and is not a directory")
        if not args.record:
            report_dir.mkdir(parents=True, exist_ok=True)
            args.record = str(report_dir / "run.mcap")
    # -- end report ------------------------------------------------------------------------------
    iterate = bool(getattr(args, "iterate", None))
    if iterate:
        return launch_iterations(args)
    plan = make_plan(args, recorder=bool(args.record))
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="clid_launch_"))
    total = plan.nodes["estimator"]["samples"]
    mode = "realtime" if args.realtime else "lockstep"
    print(f"clid launch: scenario {args.scenario}, {total} samples, {mode}, algorithm "
          f"{plan.nodes['estimator']['algorithm']}; node logs in {log_dir}",
          file=sys.stderr)  # fmt: skip
    if args.timeout:
        timeout = args.timeout
    elif args.realtime:
        timeout = 60.0 + 1.5 * total * plan_sample_time(args)
    else:
        timeout = 60.0 + 0.01 * total
    code, result, error = run_plan(plan, timeout=timeout, log_dir=log_dir,
                                   progress=not args.quiet, total=total)  # fmt: skip
    if code != 0 or result is None:
        print(f"clid launch: error: {error}", file=sys.stderr)
        return code if code else 1
    if args.record:
        result["recording"] = str(Path(args.record).resolve())
        print(f"recorded to {args.record}", file=sys.stderr)
    late = (result.get("late_answers") or {}).get("fraction")
    if late is not None and late > LATE_WARN_FRACTION and args.loop_process == "split":
        print(f"clid launch: {100 * late:.1f} % of the controller's answers were late; "
              "--loop-process single steps the plant and the controller in one process "
              "(none late, the loop is the control law at every sample)",
              file=sys.stderr)  # fmt: skip
    if args.json:
        print(json.dumps(result, indent=None if args.compact else 2))
    else:
        print(format_table(result))
        wt = result.get("wall_time_s")
        if wt:
            print(f"live run: {result['samples']} samples in {wt:.2f} s "
                  f"({result['samples'] / wt:,.0f} samples/s)")  # fmt: skip
    # -- report (issue #5) -----------------------------------------------------------------------
    if args.report:
        from .report import report_for_launch

        rep = report_for_launch(args, Path(args.record), Path(args.report))
        print(f"report written to {rep['index']} ({rep['headline']})", file=sys.stderr)
    # -- end report ------------------------------------------------------------------------------
    return 0


def launch_iterations(args: argparse.Namespace) -> int:
    """``clid launch --iterate K``: the loop, the estimator and the designer until the designer
    is done; prints its record (``--json``: ``iterations`` …) with each controller checked on
    the scenario's true plant (``true_plant``)."""
    import tempfile

    from .core.iteration import true_plant_check
    from .core.scenarios import build

    if args.iterate < 1:
        raise CliError(f"--iterate must be >= 1, got {args.iterate}")
    plan = make_plan(args, recorder=bool(args.record))
    log_dir = Path(args.log_dir) if args.log_dir else Path(tempfile.mkdtemp(prefix="clid_launch_"))
    total = plan.nodes["estimator"]["samples"]
    print(f"clid launch: scenario {args.scenario}, up to {args.iterate} redesign(s) of "
          f"{total} samples each; node logs in {log_dir}", file=sys.stderr)  # fmt: skip
    timeout = args.timeout or 120.0 + 0.05 * total * (args.iterate + 2)
    code, doc, error = run_plan(plan, timeout=timeout, log_dir=log_dir, progress=not args.quiet,
                                total=total, iterate=True)  # fmt: skip
    if code != 0 or doc is None:
        print(f"clid launch: error: {error}", file=sys.stderr)
        return code if code else 1
    setup = build(args.scenario, injection=args.injection or None)
    for entry in doc["iterations"]:
        entry["true_plant"] = true_plant_check(entry, setup.truth.A, setup.truth.B)
    if args.record:
        doc["recording"] = str(Path(args.record).resolve())
        print(f"recorded to {args.record}", file=sys.stderr)
    if args.json:
        print(json.dumps(doc, indent=None if args.compact else 2))
    else:
        print(format_iterations(doc))
    if args.report:
        from .report import report_for_launch

        rep = report_for_launch(args, Path(args.record), Path(args.report))
        print(f"report written to {rep['index']} ({rep['headline']})", file=sys.stderr)
    return 0


def format_iterations(doc: dict[str, Any]) -> str:
    """The text form of ``clid launch --iterate``: one line per iteration."""
    a = doc["authority"]
    lines = [f"designer: {doc['method']}, authority {a['from']:g} -> {a['to']:g} ({a['meaning']}); "
             f"{doc['reason']}",
             f"{'it':>3} {'authority':>10} {'dM model':>9} {'dM true':>8} {'pole dist':>9} "
             f"{'J meas':>10} {'J pred':>10} {'diff %':>7}  reason"]  # fmt: skip
    rho = doc["rho"]
    for e in doc["iterations"]:
        meas, pred = e.get("measured"), (e.get("designed") or {}).get("predicted")
        jm = meas["output_variance"] + rho * meas["input_variance"] if meas else math.nan
        jp = pred["output_variance"] + rho * pred["input_variance"] if pred else math.nan
        tp = e.get("true_plant") or {}
        rel = e.get("relative_differential")
        lines.append(
            f"{e['index']:>3} {e['authority']:>10.4g} {e['designed']['modulus_margin']:>9.3f} "
            f"{tp.get('modulus_margin', math.nan):>8.3f} "
            f"{tp.get('dominant_distance', math.nan):>9.4f} "
            f"{jm:>10.4g} {jp:>10.4g} {100 * rel if rel is not None else math.nan:>7.1f}  "
            f"{e['reason']}"
        )  # fmt: skip
    return "\n".join(lines)


def check_rt_priority(args: argparse.Namespace) -> None:
    from .runtime.sched import MAX_PRIORITY

    prio = args.rt_priority
    if prio and not args.realtime:
        raise CliError("--rt-priority needs --realtime (a lock-step loop runs flat out and "
                       "must not hold the CPUs under SCHED_FIFO)")  # fmt: skip
    if not 0 <= prio <= MAX_PRIORITY:
        raise CliError(f"--rt-priority must be 0 (off) or 1..{MAX_PRIORITY}, got {prio}")


def plan_sample_time(args: argparse.Namespace) -> float:
    from .core.scenarios import scenario_spec

    if args.sample_time:
        return float(args.sample_time)
    return float(scenario_spec(args.scenario, args.injection)["sample_time"])


def add_launch_args(p: argparse.ArgumentParser) -> None:
    from .core.scenarios import scenario_names

    p.add_argument("--scenario", default="simubf", choices=scenario_names())
    p.add_argument("--seed", type=int, default=0, help="plant noise seed (default 0)")
    p.add_argument("--samples", type=int, default=None, help="samples (default: scenario's)")
    p.add_argument("--injection", choices=["setpoint", "actuator"], default=None)
    p.add_argument(
        "--sample-time",
        type=float,
        default=None,
        help="override the scenario's sample period [s] (e.g. 0.001 for 1 kHz)",
    )
    p.add_argument("--realtime", action="store_true",
                   help="run on timers at the sample period instead of lock-step")  # fmt: skip
    add_hold_fraction_arg(p)
    p.add_argument("--loop-process", choices=["split", "single"], default="split",
                   help="split: plant and controller as two processes (default); single: "
                   "both stepped in one process, the `loop` node, as a robot's ros2_control "
                   "loop (excitation, estimator, recorder stay separate)")  # fmt: skip
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="with --realtime: the loop's nodes under SCHED_FIFO at priority N "
                   "(1..98; needs CAP_SYS_NICE or an rtprio limit; default 0 = off)")  # fmt: skip
    add_model_args(p, command="launch")  # with --validate-every, --publish-every
    p.add_argument("--record", default=None, metavar="FILE.mcap",
                   help="record every clid topic to this MCAP file")  # fmt: skip
    p.add_argument(
        "--report",
        default=None,
        metavar="DIR",
        help="at the end, write the run's report (figures, index.html) to DIR; "
        "records to DIR/run.mcap unless --record is given",
    )
    p.add_argument("--params-file", default=None,
                   help="ros__parameters YAML given to every node (flags still win)")  # fmt: skip
    p.add_argument("--iterate", type=int, default=None, metavar="K",
                   help="iterative identification and redesign (seed 002): the designer node "
                        "deploys up to K new controllers, one per identification")  # fmt: skip
    p.add_argument("--initial-model-error", type=float, default=0.5, metavar="E",
                   help="--iterate: the initial controller is designed on the true plant with "
                        "its gain and time constants off by E (default 0.5)")  # fmt: skip
    p.add_argument("--authority", default=None, metavar="FROM:TO",
                   help="--iterate: initial and target authority (rst: bandwidth rad/s; pid: "
                        "IMC lambda s; dmc: Lambda; default: the method's)")  # fmt: skip
    p.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")
    p.add_argument("--log-dir", default=None, help="where node logs go (default: a temp dir)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--compact", action="store_true", help="JSON on one line")
    p.add_argument("--quiet", action="store_true", help="no progress line")


def register(sub: Any, handlers: dict[str, Command]) -> None:
    p = sub.add_parser("launch", help="run the node suite (plant, controller, excitation, "
                       "estimator) as separate processes")  # fmt: skip
    add_launch_args(p)
    handlers["launch"] = cmd_launch


def main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - use `clid launch`
    from .cli import main as cli_main

    return cli_main(["launch", *(argv or [])])
