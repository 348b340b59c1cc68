"""Helpers for tests that run real nodes over real DDS (no mocks): isolation, a probe node."""

from __future__ import annotations

import json
import os
import random
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, MutableMapping
from contextlib import contextmanager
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
