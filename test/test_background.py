"""Validation in a worker process (``clid_ros.runtime.background``) gives the in-process result."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import clid_ros.core
from clid_ros.core.closedloop import simulate
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.core.validation import validate
from clid_ros.runtime.background import BackgroundValidator


def wait(bv: BackgroundValidator, timeout: float = 60.0):  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = bv.collect()
        if done is not None:
            return done
        time.sleep(0.01)
    raise AssertionError("the background validation did not finish")


KW = {"na": 2, "nb": 2, "d": 0}


def validation_args(seed: int, algorithm: str) -> tuple:  # type: ignore[type-arg]
    """``validate`` arguments for a SIMUBF run identified with ``algorithm``."""
    s = build("simubf", seed=seed)
    d = simulate(s)
    ctrl = s.predictor_controller
    est, _ = identify(EstimatorConfig(algorithm, 2, 2, 0), ctrl, d.y, d.excitation(), d.u)
    m = est.model()
    return (m.A, m.B, ctrl, d.y, d.excitation())


def test_background_equals_in_process_and_skips_while_busy() -> None:
    args = validation_args(4, "afcloe")
    kw = KW
    ref = validate(*args, **kw)
    bv = BackgroundValidator()
    try:
        assert bv.submit("first", args, kw)
        assert not bv.submit("second", args, kw) and bv.skipped == 1  # one at a time
        tag, val, err = wait(bv)
        assert tag == "first" and err is None and val is not None
        assert json.dumps(val.as_dict()) == json.dumps(ref.as_dict())  # every number, exactly
        assert bv.collect() is None  # nothing left
        # an impossible validation comes back as the reason, not as an exception
        assert bv.submit("short", (*args[:3], args[3][:3], args[4][:3]), kw)
        tag, val, err = wait(bv)
        assert tag == "short" and val is None and err
        # the worker yields: SCHED_IDLE for every thread
        procs = list(bv.pool._processes.values())
        assert len(procs) == 1
        tids = os.listdir(f"/proc/{procs[0].pid}/task")
        assert all(os.sched_getscheduler(int(t)) == os.SCHED_IDLE for t in tids)
        # … and stays on one CPU when there is more than one (the others keep room for the loop)
        expected = {max(os.sched_getaffinity(0))} if len(os.sched_getaffinity(0)) > 1 else None
        for t in tids:
            got = os.sched_getaffinity(int(t))
            assert got == (expected or os.sched_getaffinity(0)), (t, got)
    finally:
        gone = bv.close()
    assert gone and not procs[0].is_alive()  # close() waits for the worker to exit


def test_discard_drops_the_running_job() -> None:
    """A discarded job's result never comes back, even once it has certainly finished: the next
    job is accepted at once (not skipped as busy), and what is collected is that job's result."""
    discarded = validation_args(1, "cloe")
    kept = validation_args(2, "afcloe")
    ref = validate(*kept, **KW)
    assert json.dumps(ref.as_dict()) != json.dumps(validate(*discarded, **KW).as_dict())
    bv = BackgroundValidator()
    try:
        assert bv.submit("discarded", discarded, KW)
        assert bv.pending is not None
        first = bv.pending[1]
        bv.discard()
        assert bv.submit("kept", kept, KW) and bv.skipped == 0
        tag, val, err = wait(bv)
        # one worker runs the jobs in order: the discarded one has run to its end or was
        # cancelled before it started
        assert first.done()
        assert tag == "kept" and err is None and val is not None
        assert json.dumps(val.as_dict()) == json.dumps(ref.as_dict())
        assert bv.collect() is None and bv.pending is None
    finally:
        assert bv.close()


def test_core_does_no_os_scheduling() -> None:
    """The numerical core neither imports the runtime package nor calls the scheduler."""
    core = Path(clid_ros.core.__file__).parent
    modules = sorted(f"clid_ros.core.{f.stem}" for f in core.glob("*.py") if f.stem != "__init__")
    code = (
        f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
        "bad = [m for m in sys.modules if m.startswith('clid_ros.runtime')]\n"
        "assert not bad, bad"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    for f in core.glob("*.py"):
        assert "os.sched_" not in f.read_text(encoding="utf-8"), f.name
