"""Closed-loop validation in a worker process, so that a live estimator never waits for it.

``validate`` (``clid_ros.core.validation``) fits the identified closed loop by batch output
error over the whole kept history: tens to hundreds of milliseconds, far longer than a 1 ms
sample period. :class:`BackgroundValidator` runs it in one spawned worker process (not forked:
a ROS node's middleware threads do not survive ``fork``), one job at a time; a request made
while the previous one is still running is skipped (counted), so the results are always of a
recent model and the queue never grows. The same worker runs the estimator's closed-loop
subspace identifications of its window (``kind="cl_subspace"``, issue 14), one at a time too,
beside a validation (:data:`JOBS`).

The worker yields to everything else: every one of its threads (the BLAS library's included)
runs under Linux ``SCHED_IDLE`` — it gets a core only when nothing else wants it; no privileges
needed; ``nice 19`` where the policy is missing — on one CPU only (:func:`worker_cpus`), and
BLAS is held to one thread.

The worker dies with its node (:func:`die_with_parent`): a SIGKILLed estimator used to leave its
worker (≈100 MB) and multiprocessing's resource tracker alive for minutes. The worker asks the
kernel for SIGKILL when its parent dies (Linux ``prctl(PR_SET_PDEATHSIG)``) and also watches
``os.getppid()`` from a thread (other systems, and the window before the ``prctl``). The resource
tracker is started by the spawn itself (``popen_spawn_posix`` asks for its fd before launching
any spawned child, and the pool's queues register their semaphores with it); it exits on its
own once every process holding its pipe — the node and the worker — has gone, so the worker
dying with the node is what ends it too (tested).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from typing import Any

from ..core.errors import ClidError
from ..core.validation import ValidationResult, validate
from .sched import idle_every_thread, unidle

#: environment of the worker: one BLAS/OpenMP thread (the fits are small; more threads only
#: compete with the loop)
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def worker_cpus() -> set[int] | None:
    """The CPU the worker is confined to: the last one this process may use, when it may use
    more than one (None: no choice to make, or no affinity API). Measured on the README's
    2-vCPU machine at 1 kHz with a validation every 500 samples, default scheduler: p99
    3.2 ms and 595 late answers in 20 s with the worker free to move, 1.75 ms and 274 with it
    kept on one CPU (the other one then always has room for the loop)."""
    try:
        allowed = os.sched_getaffinity(0)
    except (AttributeError, OSError):
        return None
    return {max(allowed)} if len(allowed) > 1 else None


#: ``prctl`` option: the signal this process gets when its parent dies (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: s between two looks at the parent's pid by the watchdog thread
WATCHDOG_PERIOD = 0.5


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(WATCHDOG_PERIOD)
    os._exit(0)


def die_with_parent(parent: int) -> None:
    """Make this process end when process ``parent`` (the one that started it) ends: SIGKILL
    from the kernel on Linux (``prctl(PR_SET_PDEATHSIG, SIGKILL)``, which needs no CPU time of
    ours: the worker may sit under SCHED_IDLE), plus a daemon thread that exits once
    ``os.getppid()`` is no longer ``parent`` (the parent died before the ``prctl``, or no
    ``prctl``)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(0)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="parent-watchdog").start()  # fmt: skip


def _start_worker(cpus: set[int] | None, parent: int) -> None:
    """The worker's initializer: die with the node, then yield the CPU to everything else."""
    die_with_parent(parent)
    idle_every_thread(cpus)


def _running(pid: int) -> bool:
    """Whether process ``pid`` still runs: not reaped and not a zombie. (``Process.is_alive``
    cannot tell: the pool's manager thread may reap the worker first, and then ``is_alive`` of
    the other thread's handle says True for ever.)"""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            stat = fh.read()
    except OSError:
        try:
            os.kill(pid, 0)  # no /proc: only whether the pid exists
        except ProcessLookupError:
            return False
        except OSError:
            return True
        return True
    return stat[stat.rindex(")") + 2] != "Z"


def _wait_exited(pids: list[int], timeout: float) -> bool:
    """Wait up to ``timeout`` s until none of ``pids`` runs; whether none does."""
    deadline = time.monotonic() + timeout
    while any(_running(pid) for pid in pids):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def _job(args: tuple[Any, ...], kw: dict[str, Any]) -> ValidationResult:
    return validate(*args, **kw)


def _cl_subspace_job(args: tuple[Any, ...], kw: dict[str, Any]) -> Any:
    from ..core.clsubspace import identify_cl_subspace

    return identify_cl_subspace(*args, **kw)


#: the jobs the worker runs, by kind: ``validation`` (:func:`validate`) and ``cl_subspace``
#: (:func:`~clid_ros.core.clsubspace.identify_cl_subspace` on the estimator's window, issue 14)
JOBS = {"validation": _job, "cl_subspace": _cl_subspace_job}


class BackgroundValidator:
    """``submit(tag, args, kw)`` a :func:`validate` call; ``collect()`` its outcome when done.

    ``kind="cl_subspace"`` (:data:`JOBS`) does the same for a closed-loop subspace
    identification, in the same worker: at most one job of each kind at a time (one of a kind
    still running: the new one is skipped), the two kinds queued in the worker's order."""

    def __init__(self) -> None:
        import multiprocessing
        from unittest import mock

        with mock.patch.dict(os.environ, WORKER_ENV):  # inherited by the worker spawned here
            ctx = multiprocessing.get_context("spawn")
            self.cpus = worker_cpus()
            self.pool = ProcessPoolExecutor(max_workers=1, initializer=_start_worker,
                                            initargs=(self.cpus, os.getpid()),
                                            mp_context=ctx)  # fmt: skip
            self.pool.submit(int).result(timeout=120)  # the worker is up (imports done)
        self.jobs: dict[str, tuple[Any, Future[Any]]] = {}
        self.skipped = 0  #: validations skipped (one still running)
        self.skipped_by_kind = dict.fromkeys(JOBS, 0)

    @property
    def pending(self) -> tuple[Any, Future[Any]] | None:
        """The running validation: ``(tag, future)``, or None."""
        return self.jobs.get("validation")

    def submit(self, tag: Any, args: tuple[Any, ...], kw: dict[str, Any],
               kind: str = "validation") -> bool:  # fmt: skip
        """Start a job of ``kind`` unless one of that kind is running (then it is skipped:
        returns False)."""
        if kind in self.jobs:
            self.skipped_by_kind[kind] += 1
            if kind == "validation":
                self.skipped += 1
            return False
        self.jobs[kind] = (tag, self.pool.submit(JOBS[kind], args, kw))
        return True

    def collect(self, kind: str = "validation") -> tuple[Any, Any, str | None] | None:
        """``(tag, result, None)`` or ``(tag, None, reason)`` of a finished job of ``kind``,
        else None."""
        job = self.jobs.get(kind)
        if job is None or not job[1].done():
            return None
        tag, fut = self.jobs.pop(kind)
        exc = fut.exception()
        if isinstance(exc, ClidError):
            return tag, None, str(exc)
        if exc is not None:
            return tag, None, f"the {kind} worker failed ({type(exc).__name__}: {exc})"
        return tag, fut.result(), None

    def discard(self, kind: str = "validation") -> None:
        """Forget the running job of ``kind``: its result will not be collected."""
        job = self.jobs.pop(kind, None)
        if job is not None:
            job[1].cancel()

    def close(self, timeout: float = 10.0) -> bool:
        """Stop the worker now (a running fit is abandoned) and wait up to ``timeout`` s for it
        to exit; returns whether it has.

        Under ``SCHED_IDLE`` on a busy CPU the worker may get no CPU time to exit in for many
        seconds (measured: 17 s with three busy processes on its CPU), so it is first put back
        under the default policy on every allowed CPU (:func:`~clid_ros.runtime.sched.unidle`),
        then sent SIGTERM, and SIGKILL if it is still there after half the timeout.
        """
        procs = list((getattr(self.pool, "_processes", None) or {}).values())  # not public API
        self.pool.shutdown(wait=False, cancel_futures=True)
        try:
            allowed: set[int] | None = os.sched_getaffinity(0)
        except (AttributeError, OSError):
            allowed = None
        for proc in procs:
            if proc.pid is not None:
                unidle(proc.pid, allowed)
            with contextlib.suppress(OSError, ValueError):
                proc.terminate()
        pids = [proc.pid for proc in procs if proc.pid is not None]
        if not _wait_exited(pids, timeout / 2):
            for proc in procs:
                with contextlib.suppress(OSError, ValueError):
                    proc.kill()
            _wait_exited(pids, timeout / 2)
        return not any(_running(pid) for pid in pids)
