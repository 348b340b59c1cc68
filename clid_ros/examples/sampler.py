"""Real-time sampling of a simulated robot (no ROS import): a thread that wakes at each instant
``t0 + k·T`` of the system clock, and the zero-order hold of the commands it samples there.

As the plant node's real-time sampler (:mod:`clid_ros.nodes.plant`): not an rclpy timer (those
fire late and drift); an instant whose time has passed is taken at once, never skipped (the
robot is a discrete-time system and every ``k`` must happen).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Generic, TypeVar

from ..runtime import sched

C = TypeVar("C")


class CommandHold(Generic[C]):
    """The latest command received, as the simulator samples it at each instant.

    :meth:`put` (the subscription's thread) stores a command; :meth:`take` (the sampler, at an
    instant) returns the latest one stored — a zero-order hold: with no new command since the
    previous instant the previous one is returned again and counted in :attr:`late` (only once
    a first command came: before it the robot is not in a loop). Commands that were replaced
    by a newer one before an instant took them are counted in :attr:`superseded`.
    """

    def __init__(self, initial: C) -> None:
        self._lock = threading.Lock()
        self._latest = initial
        self._new = 0
        self.received = 0
        self.late = 0
        self.superseded = 0

    def put(self, command: C) -> None:
        with self._lock:
            self._latest = command
            self._new += 1
            self.received += 1

    def take(self) -> tuple[C, bool]:
        """``(command, late)``: the command to apply over the period that ends now."""
        with self._lock:
            late = self._new == 0 and self.received > 0
            if late:
                self.late += 1
            elif self._new > 1:
                self.superseded += self._new - 1
            self._new = 0
            return self._latest, late


class Sampler:
    """Calls ``on_instant(k, stamp_ns)`` at ``stamp_ns = t0 + k·period_ns`` (system clock, integer
    ns) from its own thread, ``k = 0, 1, …`` until :meth:`stop`. ``t0`` is the first multiple of
    ``period_ns`` after :meth:`start`."""

    def __init__(self, period_ns: int, on_instant: Callable[[int, int], None]) -> None:
        self.period_ns = int(period_ns)
        self.on_instant = on_instant
        self.t0_ns = 0
        self.k = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        now = time.time_ns()
        self.t0_ns = (now // self.period_ns + 1) * self.period_ns
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        sched.set_timer_slack(1000)  # wake within ~10 µs of the instant, not ~60
        while not self._stop.is_set():
            due = self.t0_ns + self.k * self.period_ns
            wait = (due - time.time_ns()) / 1e9
            if wait > 0 and self._stop.wait(wait):
                return
            self.on_instant(self.k, due)
            self.k += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
