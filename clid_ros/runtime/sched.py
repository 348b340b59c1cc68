"""Linux scheduling of this process's threads: ``SCHED_FIFO`` for the real-time loop's nodes,
``SCHED_IDLE`` on one CPU for background work, timer slack for a sampler (no ROS import).

What ROS 2 real-time guides do for a control loop (the ros2_control node's ``thread_priority``,
the ROS 2 "real-time programming" demo): run the loop's threads under the Linux ``SCHED_FIFO``
policy so that a sample's callback preempts ordinary work (compilers, browsers, the other
processes of the suite) instead of waiting for its turn in the fair scheduler. On the 2-core
machine of the README's Performance section this is the difference between a 1.2 ms and a
0.7 ms p99 latency at 1 kHz.

The policy is set on every thread the process already has (rclpy's and the DDS middleware's)
and, since Linux threads inherit their creator's policy, on every thread started afterwards.
It needs ``CAP_SYS_NICE`` (root) or an ``rtprio`` limit in ``/etc/security/limits.conf``
(``@realtime - rtprio 98``); without it the node keeps the default policy and says why. The
kernel's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) keeps a
runaway FIFO thread from freezing the machine.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

#: the highest priority accepted (Linux SCHED_FIFO: 1..99; 99 is where kernel watchdogs live)
MAX_PRIORITY = 98


def thread_ids(pid: int | None = None) -> list[int]:
    """Kernel ids of the threads of process ``pid`` (``/proc/<pid>/task``; None: this process,
    and ``[0]``, the calling thread, when ``/proc`` cannot be read)."""
    try:
        return sorted(int(p.name) for p in Path(f"/proc/{pid or 'self'}/task").iterdir())
    except OSError:
        return [0] if pid is None else []


def set_fifo_priority(priority: int) -> str | None:
    """Put every thread of this process under ``SCHED_FIFO`` at ``priority``.

    Returns ``None`` on success, otherwise a one-line reason (the process is left under its
    previous policy). ``priority`` 0 means "leave the default policy" and returns ``None``.
    """
    if isinstance(priority, bool) or not isinstance(priority, int):
        return f"realtime_priority must be an integer, got {priority!r}"
    if priority == 0:
        return None
    if not 1 <= priority <= MAX_PRIORITY:
        return f"realtime_priority must be 0 (off) or 1..{MAX_PRIORITY}, got {priority}"
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_FIFO is not available on this platform"
    param = os.sched_param(priority)
    done: list[int] = []
    for tid in thread_ids():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            done.append(tid)
        except ProcessLookupError:
            continue  # a thread that ended meanwhile
        except PermissionError:
            for t in done:  # all or nothing: a half real-time process is worse than neither
                with contextlib.suppress(OSError):
                    os.sched_setscheduler(t, os.SCHED_OTHER, os.sched_param(0))
            return (
                f"cannot use SCHED_FIFO priority {priority}: permission denied (needs "
                "CAP_SYS_NICE, i.e. root, or an rtprio limit in /etc/security/limits.conf)"
            )
    return None


def fifo_permitted() -> bool:
    """Whether a process may use SCHED_FIFO here (tried in a child; this one is untouched)."""
    import subprocess
    import sys

    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def idle_every_thread(cpus: set[int] | None = None) -> None:
    """Every thread of this process under ``SCHED_IDLE`` (it runs only on a CPU nothing else
    wants; no privileges needed; nice 19 where the policy is missing), on ``cpus`` if given."""
    for tid in thread_ids():
        if cpus:
            with contextlib.suppress(AttributeError, OSError):
                os.sched_setaffinity(tid, cpus)
        try:
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except (AttributeError, OSError):
            with contextlib.suppress(OSError):
                os.nice(19)


def unidle(pid: int, cpus: set[int] | None = None) -> None:
    """Undo :func:`idle_every_thread` for process ``pid``: its threads back under
    ``SCHED_OTHER`` and on ``cpus`` (best effort: without ``CAP_SYS_NICE`` the policy may stay).
    Done before stopping a worker, which under ``SCHED_IDLE`` on a busy CPU can wait seconds
    for the CPU time to exit."""
    for tid in thread_ids(pid):
        if cpus:
            with contextlib.suppress(AttributeError, OSError):
                os.sched_setaffinity(tid, cpus)
        with contextlib.suppress(AttributeError, OSError):
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))


def policy_of(tid: int = 0) -> tuple[int, int]:
    """``(policy, priority)`` of a thread (0 = the calling one)."""
    return os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority


PR_SET_TIMERSLACK = 29


def set_timer_slack(ns: int) -> bool:
    """Timer slack of the calling thread (Linux ``prctl(PR_SET_TIMERSLACK)``): how late the
    kernel may wake a sleeping thread to batch wake-ups (50 µs by default). A sampler sleeping
    until each instant sets it to 1 µs: measured here, the median wake-up overshoot of a 1 ms
    sleep drops from 60 µs to 10 µs. (Ignored for SCHED_FIFO threads, which have no slack.)
    Returns whether it was applied."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        return bool(libc.prctl(PR_SET_TIMERSLACK, max(1, int(ns)), 0, 0, 0) == 0)
    except (OSError, AttributeError):
        return False
