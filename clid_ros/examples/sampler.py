"""The zero-order hold of the commands a simulated robot samples at its instants (no ROS
import); the instants themselves come from :class:`clid_ros.runtime.instants.InstantSampler`
(a thread on the system clock's grid, not an rclpy timer).
"""

from __future__ import annotations

import threading
from typing import Generic, TypeVar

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
