"""``clid monitor``: watch a live estimator in the terminal (its topics, refreshed in place).

Subscribes the estimator's outputs (README, "Topics"):

* ``<prefix>/model`` (JointState: ``name`` = parameter names, ``position`` = θ̂, ``velocity`` =
  standard deviations √(σ̂² diag F) from the adaptation gain F and the error variance σ̂²);
* ``<prefix>/validation`` (JointState of ``samples, rn_max, rn_threshold, loss, nu_gap,
  fit_percent, pole_distance, rn0…`` and the bounds the estimator validated with,
  ``rn_practical_threshold, pole_distance_threshold, nu_gap_threshold, fit_percent_threshold``;
  :func:`clid_ros.core.validation.validation_channels`);
* the estimator's progress ``clid/status/estimator`` (String JSON ``sample, samples, rate``;
  derived from the prefix: ``/a/b`` → ``/a/status/b``);
* ``/diagnostics`` (status ``clid_ros: estimator``: level, message and the counters).

and shows the parameters with their standard deviations and trend (change over the last N
estimates), the sample count and rate, each validation test with its value, bound and verdict
(Landau, 001_d05c7d16d2c69aac.txt, "Validation of models identified in closed loop":
``|RN(i)| ≤ 2.17/√N``, pole closeness, Vinnicombe ν-gap; the bounds are the ones the estimator
published, the defaults of :class:`clid_ros.core.validation.Thresholds` where it published none,
and the screen says so), and the diagnostics counters (gaps, NaNs skipped, resets).

The screen is a pure function, :func:`render`, of a small :class:`MonitorState` (unit-tested
without ROS); the rclpy part only converts messages into ``MonitorState.on_*`` calls. On a TTY
the screen is redrawn in place (ANSI cursor-home + clear, ~4 Hz) with colours (green pass, red
fail, yellow warnings); otherwise plain snapshots are appended, without escape codes, whenever
something changed. ``--once`` prints one snapshot as soon as a validation and a model at least
as recent have arrived; Ctrl-C exits with status 0.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, TextIO

from .wire import ESTIMATOR_NS, absolute

#: where the estimator's outputs are (``--topic-prefix``)
DEFAULT_PREFIX = absolute(ESTIMATOR_NS)

GREEN = "\x1b[32m"
RED = "\x1b[31m"
YELLOW = "\x1b[33m"
BOLD = "\x1b[1m"
RESET = "\x1b[0m"
CLEAR = "\x1b[H\x1b[2J"  # cursor home, clear screen

DIAG_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


def shown_validation(channels: dict[str, float]) -> tuple[dict[str, Any], list[str]]:
    """The live validation (channel → value) in the result JSON's shape, with the bounds the
    estimator published (:func:`~clid_ros.core.validation.validation_channels`). A bound it did
    not publish (an estimator that predates the threshold channels) is the default of
    :class:`~clid_ros.core.validation.Thresholds`; those channels are returned too."""
    from .core.validation import Thresholds, threshold_channels, validation_from_channels

    defaults = threshold_channels(Thresholds())
    missing = [k for k in defaults if k not in channels]
    return validation_from_channels({**defaults, **channels}), missing


#: diagnostics KeyValues shown as counters: (key, label)
COUNTERS = (
    ("alignment_gap_samples", "gap samples"),
    ("alignment_lost", "lost"),
    ("alignment_duplicates", "duplicates"),
    ("alignment_out_of_order", "out of order"),
    ("skipped_nonfinite_y", "NaN y skipped"),
    ("held_nonfinite_r", "NaN r held"),
    ("resets", "resets"),
)


def status_topic_for(prefix: str) -> str:
    """``/clid/estimator`` → ``/clid/status/estimator`` (where the estimator's progress goes)."""
    head, _, tail = prefix.rstrip("/").rpartition("/")
    return f"{head}/status/{tail}"


@dataclass
class MonitorState:
    """What the monitor knows; updated by the ``on_*`` methods (one per topic)."""

    prefix: str = DEFAULT_PREFIX
    trend_window: int = 50
    names: list[str] = field(default_factory=list)
    theta: list[float] = field(default_factory=list)
    std: list[float] = field(default_factory=list)
    history: deque[tuple[float, ...]] = field(default_factory=deque)
    model_stamp_ns: int | None = None
    models_received: int = 0
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=200))
    validation: dict[str, float] = field(default_factory=dict)
    validation_stamp_ns: int | None = None
    validations_received: int = 0
    status: dict[str, Any] = field(default_factory=dict)
    diag_level: int | None = None
    diag_message: str = ""
    diag_values: dict[str, str] = field(default_factory=dict)
    version: int = 0  # bumped on every change (plain mode prints only new snapshots)

    def on_model(
        self,
        names: Sequence[str],
        position: Sequence[float],
        velocity: Sequence[float],
        stamp_ns: int,
        now: float,
    ) -> None:
        names = list(names)
        if names != self.names:
            self.history.clear()  # another structure (estimator restarted): trend starts over
        self.names = names
        self.theta = [float(x) for x in position]
        vel = [float(x) for x in velocity]
        self.std = vel if len(vel) == len(names) else [math.nan] * len(names)
        self.history.append(tuple(self.theta))
        while len(self.history) > self.trend_window + 1:
            self.history.popleft()
        self.model_stamp_ns = stamp_ns
        self.models_received += 1
        self.arrivals.append(now)
        self.version += 1

    def on_validation(self, names: Sequence[str], values: Sequence[float], stamp_ns: int) -> None:
        self.validation = {n: float(v) for n, v in zip(names, values, strict=False)}
        self.validation_stamp_ns = stamp_ns
        self.validations_received += 1
        self.version += 1

    def on_status(self, status: dict[str, Any]) -> None:
        self.status = dict(status)
        self.version += 1

    def on_diagnostics(self, level: int, message: str, values: dict[str, str]) -> None:
        self.diag_level = int(level)
        self.diag_message = message
        self.diag_values = dict(values)
        self.version += 1

    # -- derived ---------------------------------------------------------------------------
    def trend(self) -> list[float]:
        """Change of each parameter over the last ``trend_window`` estimates (NaN: too few)."""
        if len(self.history) < 2:
            return [math.nan] * len(self.names)
        return [b - a for a, b in zip(self.history[0], self.history[-1], strict=False)]

    def local_rate(self) -> float | None:
        """Estimates per second received here, over the last 200 (None: too few)."""
        if len(self.arrivals) < 2 or self.arrivals[-1] <= self.arrivals[0]:
            return None
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])

    @property
    def received_anything(self) -> bool:
        return bool(
            self.models_received
            or self.validations_received
            or self.status
            or self.diag_level is not None
        )

    @property
    def ready(self) -> bool:
        """A validation and a model estimate at least as recent have arrived."""
        return (
            self.validation_stamp_ns is not None
            and self.model_stamp_ns is not None
            and self.model_stamp_ns >= self.validation_stamp_ns
        )

    @property
    def settled(self) -> bool:
        """Ready, and the progress and diagnostics have caught up with the validation."""
        n_val = self.validation.get("samples", 0.0)
        return (
            self.ready
            and self.diag_level is not None
            and float(self.status.get("sample") or 0) >= n_val
        )


def arrow(change: float, std: float) -> str:
    """↑ / ↓ when the change exceeds a tenth of the standard deviation (else →)."""
    if not math.isfinite(change):
        return " "
    tol = 0.1 * std if math.isfinite(std) and std > 0 else 1e-9
    if change > tol:
        return "↑"
    if change < -tol:
        return "↓"
    return "→"


def _fmt(x: float | None, spec: str) -> str:
    return format(x, spec) if x is not None and math.isfinite(x) else "n/a"


def render(state: MonitorState, *, color: bool = False) -> str:
    """The monitor's screen as text; ANSI colours only when ``color``."""
    # imported here, not by `clid` for every command: core.validation imports scipy (0.4 s)
    from .core.validation import verdict_rows

    def paint(text: str, code: str) -> str:
        return f"{code}{text}{RESET}" if color else text

    def by_verdict(v: str) -> str:
        return paint(v if v == "pass" else v.upper(), GREEN if v == "pass" else RED)

    st = state.status
    algorithm = state.diag_values.get("algorithm", "")
    lines = [
        paint(f"clid monitor  {state.prefix}", BOLD) + (f"  ({algorithm})" if algorithm else "")
    ]
    # progress: sample count and rate
    if st:
        n = st.get("sample") or 0
        of = f"/{st['samples']}" if st.get("samples") else ""
        rate = st.get("rate")
        rate_s = f"{rate:,.0f} samples/s" if isinstance(rate, (int, float)) else "rate n/a"
        line = f"estimator {st.get('state', '?')}: sample {n}{of}, {rate_s}"
        if st.get("error"):
            line += "  " + paint(f"error: {st['error']}", RED)
        lines.append(line)
    else:
        lines.append(f"estimator: waiting for {status_topic_for(state.prefix)}")
    local = state.local_rate()
    local_s = f" ({local:,.0f}/s here)" if local is not None else ""
    lines.append(
        f"estimates received: {state.models_received}{local_s}, "
        f"validations received: {state.validations_received}"
    )
    if state.diag_level is not None:
        lvl = DIAG_LEVELS.get(state.diag_level, str(state.diag_level))
        code = {0: GREEN, 1: YELLOW}.get(state.diag_level, RED)
        lines.append(f"status {paint(lvl, code)}: {state.diag_message}")
    # parameters
    lines.append("")
    if state.names:
        lines.append(
            f"{'parameter':<12}{'estimate':>14}{'std. dev.':>13}   "
            f"trend (last {max(len(state.history) - 1, 0)} estimates)"
        )
        for name, th, sd, ch in zip(
            state.names, state.theta, state.std, state.trend(), strict=False
        ):
            tr = f"{arrow(ch, sd)} {_fmt(ch, '+.2e')}" if math.isfinite(ch) else "  n/a"
            lines.append(f"  {name:<10}{_fmt(th, '+.7f'):>14}{_fmt(sd, '.7f'):>13}   {tr}")
    else:
        lines.append(f"parameters: waiting for {state.prefix}/model")
    # validation
    lines.append("")
    if state.validation:
        v, defaulted = shown_validation(state.validation)
        n_s = str(v["samples"]) if "samples" in v else "?"
        lines.append(f"validation at {n_s} samples")
        lines.append(f"  {'test':<28}{'value':>10}{'bound':>12}  verdict")
        for row in verdict_rows(v):
            sym = "≤" if row.relation == "<=" else "≥"
            lines.append(
                f"  {row.label:<28}{_fmt(row.value, '.4g'):>10}{sym:>4} {_fmt(row.bound, '<7.4g')}"
                f"  {by_verdict(row.verdict)}"
            )
        lines.append(f"  {'loss R(0)':<28}{_fmt(v.get('loss'), '.4g'):>10}")
        if v["rn"]:
            lines.append("  RN(i): " + " ".join(_fmt(x, ".4f") for x in v["rn"]))
        if defaulted:
            lines.append(
                f"  default bounds (not published by the estimator): {', '.join(defaulted)}"
            )
    else:
        lines.append(f"validation: waiting for {state.prefix}/validation")
    # diagnostics counters
    lines.append("")
    if state.diag_values:
        parts = []
        for key, label in COUNTERS:
            raw = state.diag_values.get(key)
            if raw is None:
                continue
            try:
                bad = float(raw) != 0.0
            except ValueError:
                bad = False
            parts.append(paint(f"{label} {raw}", YELLOW) if bad else f"{label} {raw}")
        lines.append("diagnostics: " + ("  ".join(parts) if parts else "no counters yet"))
    else:
        lines.append("diagnostics: waiting for /diagnostics")
    return "\n".join(lines)


# -- rclpy plumbing ------------------------------------------------------------------------------


@dataclass(frozen=True)
class MonitorOptions:
    prefix: str = DEFAULT_PREFIX
    status_topic: str | None = None
    diagnostics_name: str = "clid_ros: estimator"
    once: bool = False
    timeout: float = 0.0  # 0: wait forever
    period: float = 0.25
    trend: int = 50
    color: bool = False
    in_place: bool = False


def _subscribe(node: Any, state: MonitorState, opts: MonitorOptions) -> None:
    """Messages → ``state.on_*`` (conversion only)."""
    import json

    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from . import wire
    from .nodes import common as c

    qos = c.qos_profile(wire.MONITOR_QOS)

    def on_model(msg: JointState) -> None:
        state.on_model(
            msg.name, msg.position, msg.velocity, c.stamp_to_ns(msg.header.stamp), time.monotonic()
        )

    def on_validation(msg: JointState) -> None:
        state.on_validation(msg.name, msg.position, c.stamp_to_ns(msg.header.stamp))

    def on_status(msg: String) -> None:
        with contextlib.suppress(ValueError, TypeError):  # not a clid status: ignored
            state.on_status(json.loads(msg.data))

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == opts.diagnostics_name:
                level = st.level if isinstance(st.level, int) else int.from_bytes(st.level, "big")
                state.on_diagnostics(level, st.message, {kv.key: kv.value for kv in st.values})

    prefix = opts.prefix.rstrip("/")
    for topic, cb in ((wire.TOPIC_MODEL, on_model), (wire.TOPIC_VALIDATION, on_validation)):
        # the estimator's output under the prefix: clid/estimator/model → <prefix>/model
        node.create_subscription(JointState, prefix + topic[len(wire.ESTIMATOR_NS) :], cb, qos)
    node.create_subscription(
        String, opts.status_topic or status_topic_for(prefix), on_status, c.LATCHED_QOS
    )
    node.create_subscription(DiagnosticArray, wire.TOPIC_DIAGNOSTICS, on_diag, c.DIAGNOSTICS_QOS)


def run_monitor(opts: MonitorOptions, out: TextIO | None = None) -> int:
    """Spin until Ctrl-C (0), ``--once`` printed (0) or ``--timeout`` (1)."""
    stream = out or sys.stdout
    state = MonitorState(prefix=opts.prefix.rstrip("/"), trend_window=opts.trend)
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    except KeyboardInterrupt:  # Ctrl-C while rclpy is still importing
        return 0
    context = rclpy.Context()
    node = executor = None
    try:
        rclpy.init(context=context, args=["--ros-args", "--disable-rosout-logs"])
        # as nodes.common.run_node: Ctrl-C is a KeyboardInterrupt again after rclpy.init
        signal.signal(signal.SIGINT, signal.default_int_handler)
        node = rclpy.create_node(f"clid_monitor_{os.getpid()}", context=context)
        _subscribe(node, state, opts)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        return _loop(executor, context, state, opts, stream)
    except (KeyboardInterrupt, ExternalShutdownException):
        if opts.in_place:
            stream.write("\n")  # leave the prompt below the last screen
        return 0
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def _loop(
    executor: Any, context: Any, state: MonitorState, opts: MonitorOptions, stream: TextIO
) -> int:
    t0 = time.monotonic()
    last_draw = -math.inf
    drawn = -1
    ready_at: float | None = None
    while context.ok():
        executor.spin_once(timeout_sec=0.05)
        now = time.monotonic()
        if opts.once:
            if state.ready:
                ready_at = now if ready_at is None else ready_at
                if state.settled or now - ready_at > 1.0:
                    stream.write(render(state, color=opts.color) + "\n")
                    stream.flush()
                    return 0
            elif opts.timeout and now - t0 > opts.timeout:
                return _timed_out(state, opts)
            continue
        if opts.timeout and not state.received_anything and now - t0 > opts.timeout:
            return _timed_out(state, opts)
        if state.version != drawn and now - last_draw >= opts.period:
            text = render(state, color=opts.color)
            stream.write(CLEAR + text + "\n" if opts.in_place else text + "\n\n")
            stream.flush()
            drawn, last_draw = state.version, now
    return 0


def _timed_out(state: MonitorState, opts: MonitorOptions) -> int:
    p = state.prefix
    if opts.once:
        got = (
            (f"{p}/model", state.models_received),
            (f"{p}/validation", state.validations_received),
        )
        missing = [topic for topic, n in got if not n]
        if missing:
            what = f"nothing received on {', '.join(missing)}"
        else:
            what = f"no estimate on {p}/model as recent as the last validation"
    else:
        status = opts.status_topic or status_topic_for(p)
        what = f"nothing received on {p}/model, {p}/validation, {status} or /diagnostics"
    domain = os.environ.get("ROS_DOMAIN_ID", "unset")
    print(
        f"clid monitor: error: {what} within {opts.timeout:g} s (is an estimator running, "
        f"in this ROS_DOMAIN_ID ({domain})?)",
        file=sys.stderr,
    )
    return 1


def cmd_monitor(args: argparse.Namespace) -> int:
    from .cli import CliError

    if args.timeout < 0:
        raise CliError(f"--timeout must be >= 0 (0 = wait forever), got {args.timeout}")
    tty = sys.stdout.isatty()
    period = args.period if args.period is not None else (0.25 if tty else 1.0)
    if not period > 0:
        raise CliError(f"--period must be > 0, got {args.period}")
    if args.trend < 1:
        raise CliError(f"--trend must be >= 1, got {args.trend}")
    if not args.topic_prefix.startswith("/") or args.topic_prefix.rstrip("/").count("/") < 1:
        raise CliError(
            f"--topic-prefix must be an absolute topic such as /clid/estimator, "
            f"got {args.topic_prefix!r}"
        )
    color = {"always": True, "never": False}.get(args.color, tty and "NO_COLOR" not in os.environ)
    opts = MonitorOptions(
        prefix=args.topic_prefix,
        status_topic=args.status_topic,
        diagnostics_name=args.diagnostics_name,
        once=args.once,
        timeout=args.timeout,
        period=period,
        trend=args.trend,
        color=color,
        in_place=tty and not args.once,
    )
    return run_monitor(opts)


def register(sub: Any, handlers: dict[str, Any]) -> None:
    p = sub.add_parser("monitor", help="watch a live estimator: parameters, validation, counters")
    p.add_argument(
        "--topic-prefix",
        default=DEFAULT_PREFIX,
        help=f"the estimator's output topics (default {DEFAULT_PREFIX})",
    )
    p.add_argument(
        "--status-topic",
        default=None,
        help="progress topic (default: from the prefix, /clid/status/estimator)",
    )
    p.add_argument(
        "--diagnostics-name",
        default="clid_ros: estimator",
        help="status name in /diagnostics (default 'clid_ros: estimator')",
    )
    p.add_argument(
        "--once",
        action="store_true",
        help="print one snapshot once a validation and the model have arrived",
    )
    p.add_argument(
        "--timeout",
        type=float,
        default=0.0,
        help="exit 1 if nothing arrives within S seconds (--once: if no snapshot "
        "is ready); 0 = wait forever (default)",
    )
    p.add_argument(
        "--period",
        type=float,
        default=None,
        help="refresh period in s (default 0.25 on a terminal, else 1)",
    )
    p.add_argument(
        "--trend", type=int, default=50, help="trend over the last N estimates (default 50)"
    )
    p.add_argument(
        "--color",
        choices=["auto", "always", "never"],
        default="auto",
        help="ANSI colours (auto: only on a terminal)",
    )
    handlers["monitor"] = cmd_monitor
