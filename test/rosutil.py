"""Helpers for tests that run real nodes over real DDS (no mocks): isolation, a probe node."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, MutableMapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

import rclpy
from rclpy.executors import SingleThreadedExecutor


def unique_domain_id() -> int:
    """A ROS_DOMAIN_ID for this test process (Fast DDS accepts 0..232)."""
    rnd = random.Random(os.getpid() * 7919 + time.time_ns())
    return rnd.randint(1, 200)


#: what :func:`isolate_ros` sets
ISOLATION_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "PYTHONUNBUFFERED")


def isolate_ros(env: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Environment for this test run's participants (``env``, default ``os.environ``, is
    changed): the caller's ``ROS_DOMAIN_ID`` when it is set, else one of this process's own
    (:func:`unique_domain_id`); loopback-only discovery; unbuffered output. Returns a copy."""
    e = os.environ if env is None else env
    if not e.get("ROS_DOMAIN_ID"):
        e["ROS_DOMAIN_ID"] = str(unique_domain_id())
    e["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    e["PYTHONUNBUFFERED"] = "1"
    return dict(e)


@contextmanager
def isolated_ros() -> Iterator[dict[str, str]]:
    """:func:`isolate_ros` on ``os.environ`` for the block; afterwards the variables it set are
    as the caller had them (unset ones unset again)."""
    with mock.patch.dict(os.environ):  # restored as it was, whatever the block set
        yield isolate_ros()


class Probe:
    """An independent rclpy node (own context, own thread) that records what it receives."""

    def __init__(self, name: str = "test_probe") -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self.lock = threading.Lock()
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.02)

    def subscribe(self, msg_type: Any, topic: str, qos: Any) -> None:
        def cb(msg: Any) -> None:
            with self.lock:
                self.messages[topic].append(msg)

        self.node.create_subscription(msg_type, topic, cb, qos)

    def publisher(self, msg_type: Any, topic: str, qos: Any) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def got(self, topic: str) -> list[Any]:
        with self.lock:
            return list(self.messages[topic])

    def wait_for(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def json_results(self, topic: str) -> list[dict[str, Any]]:
        return [json.loads(m.data) for m in self.got(topic)]

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 10.0) -> Any:
        cli = self.node.create_client(srv_type, name)
        if not cli.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f"service {name} not available")
        return call_until_answered(cli, request, timeout, name)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@contextmanager
def probe(name: str = "test_probe") -> Iterator[Probe]:
    p = Probe(name)
    try:
        yield p
    finally:
        p.close()


#: s to wait for a service's answer before the request is sent again
RESEND_AFTER = 2.0


def call_until_answered(cli: Any, request: Any, timeout: float, what: str) -> Any:
    """The answer to ``request``, sent again every :data:`RESEND_AFTER` s until ``timeout``:
    ``wait_for_service`` is true once the server's request reader is matched, but its response
    writer may not yet know the client's reader, and that first answer is then lost (seen: a
    SetParameters answer missing for 10 s in 1 of 3 suite runs). Only for requests that may be
    repeated (SetParameters, Trigger of an idempotent service)."""
    deadline = time.monotonic() + timeout
    while True:
        fut = cli.call_async(request)
        resend = min(deadline, time.monotonic() + RESEND_AFTER)
        while time.monotonic() < resend and not fut.done():
            time.sleep(0.01)
        if fut.done():
            return fut.result()
        cli.remove_pending_request(fut)
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for the answer of {what}")


def run_params_file_until_result(
    pr: Probe, tmp_path: Path, nodes: Sequence[str], config: Path, what: str, *,
    exit_ok: bool = False, status_topics: Sequence[str] = (), timeout: float = 120.0,
) -> tuple[dict[str, Any], dict[str, subprocess.Popen[bytes]]]:  # fmt: skip
    """Start ``nodes`` as a ``ros2 run`` user does (each with only ``--params-file config``,
    its output in ``tmp_path/<node>.log``) and wait for the estimator's latched result (``pr``
    subscribes it here); a node that exits first (with status 0 too, unless ``exit_ok``) fails
    the test with its log; on a timeout every node's log tail and the last message of each of
    ``status_topics`` say where the loop stopped. The nodes are stopped before returning
    (SIGINT). Returns the result and the processes (their logs are for the caller to check)."""
    from std_msgs.msg import String

    from clid_ros.nodes import common as c

    pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
    for topic in status_topics:
        pr.subscribe(String, topic, c.LATCHED_QOS)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    try:
        for node in nodes:
            fh = open(tmp_path / f"{node}.log", "wb")  # noqa: SIM115 - the child owns it
            cmd = [sys.executable, "-m", "clid_ros.nodes.run", node, "--ros-args",
                   "--params-file", str(config)]  # fmt: skip
            procs[node] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
            fh.close()

        def done() -> bool:
            for node, proc in procs.items():
                code = proc.poll()
                if code is not None and not (exit_ok and code == 0):
                    log = (tmp_path / f"{node}.log").read_text()
                    raise AssertionError(f"{node} exited with {code}:\n{log}")
            return bool(pr.got(c.TOPIC_RESULT))

        try:
            pr.wait_for(done, timeout, what)
        except AssertionError as exc:  # say where the loop stopped
            logs = "".join(f"\n--- {n}.log ---\n" + (tmp_path / f"{n}.log").read_text()[-3000:]
                           for n in procs)  # fmt: skip
            logs += "".join(f"\n--- last {t} ---\n{pr.got(t)[-1].data if pr.got(t) else None}"
                            for t in status_topics)  # fmt: skip
            raise AssertionError(f"{exc}{logs}") from None
        return pr.json_results(c.TOPIC_RESULT)[-1], procs
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                stop(proc)


def stop(proc: subprocess.Popen[bytes]) -> int:
    """Ctrl-C a node process (SIGINT), kill it if it has not exited 10 s later; its status."""
    proc.send_signal(signal.SIGINT)
    try:
        return proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.wait()


def clid(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """``python -m clid_ros.cli ARGS`` as a user runs it (output captured); with ``check`` a
    non-zero exit fails the test with the command's stderr."""
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip
    if check and proc.returncode != 0:
        raise AssertionError(f"clid {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def clid_here(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """``clid ARGS`` in this process (``clid_ros.cli.main``), for tests that call it many times
    on files and are not about the process boundary (that is :func:`clid`'s): the same exit
    status, stdout and stderr, the numpy error state restored after; an exception that
    escapes ``main`` (a traceback for a user) fails the test as itself."""
    import contextlib
    import io

    import numpy as np

    from clid_ros import cli

    out, err = io.StringIO(), io.StringIO()
    saved = np.geterr()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli.main(list(args))
            except SystemExit as exc:  # argparse's usage errors
                rc = exc.code if isinstance(exc.code, int) else 2
    finally:
        np.seterr(**saved)
    proc = subprocess.CompletedProcess(["clid", *args], rc, out.getvalue(), err.getvalue())
    if check and rc != 0:
        raise AssertionError(f"clid {' '.join(args)} failed ({rc}):\n{proc.stderr}")
    return proc


@contextmanager
def rclpy_context() -> Iterator[Any]:
    """An rclpy context of its own, for nodes built in the test process (their callbacks
    called directly): initialised, and shut down after."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def controller_node(ctx: Any, scenario: str, **parameters: Any) -> Any:
    """The controller node of ``scenario`` in this process, with ``parameters`` (names with
    dots as keyword arguments: ``**{"dmc.model_source": "identified"}``) as overrides."""
    from rclpy.parameter import Parameter

    from clid_ros.nodes.controller import ControllerNode

    over = [Parameter("scenario", value=scenario)]
    over += [Parameter(k, value=v) for k, v in parameters.items()]
    return ControllerNode(context=ctx, parameter_overrides=over)
