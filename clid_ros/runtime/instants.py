"""A thread that calls back at each instant ``t0 + k·T`` of the system clock.

Not an rclpy timer: a periodic timer is phased when it is created, so one created by a callback
that ran late (a one-shot timer meant to start it at ``t0``, on a process still busy starting)
keeps that lateness at every period — an excitation meant to publish half a period after a
robot's instants published at them, and the estimator could no longer tell which reference the
controller used (``r_sample_point: measurement``). This thread sleeps until each instant
itself; an instant whose time has passed is taken at once, never skipped (every sample ``k``
must happen). Used by the example robots (:mod:`clid_ros.examples`) and the excitation node's
real-time grid without look-ahead.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from . import sched


class InstantSampler:
    """Calls ``on_instant(k, stamp_ns)`` at ``stamp_ns = t0 + k·period_ns`` (system clock,
    integer ns) from its own thread, ``k = 0, 1, …`` until :meth:`stop` or until
    ``on_instant`` returns False. ``t0`` is the one given to :meth:`start`, or the first
    multiple of ``period_ns`` after it is called."""

    def __init__(self, period_ns: int, on_instant: Callable[[int, int], bool | None]) -> None:
        self.period_ns = int(period_ns)
        self.on_instant = on_instant
        self.t0_ns = 0
        self.k = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, t0_ns: int | None = None) -> None:
        if t0_ns is None:
            t0_ns = (time.time_ns() // self.period_ns + 1) * self.period_ns
        self.t0_ns = int(t0_ns)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        sched.set_timer_slack(1000)  # wake within ~10 µs of the instant, not ~60
        while not self._stop.is_set():
            due = self.t0_ns + self.k * self.period_ns
            wait = (due - time.time_ns()) / 1e9
            if wait > 0 and self._stop.wait(wait):
                return
            if self.on_instant(self.k, due) is False:
                return
            self.k += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
