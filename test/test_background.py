"""Validation in a worker process (``clid_ros.runtime.background``) gives the in-process result."""

from __future__ import annotations

import contextlib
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
    assert gone and not _alive(procs[0].pid)  # close() waits for the worker to exit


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


def _children(pid: int) -> dict[int, str]:
    """``{pid: command line}`` of the live (not zombie) children of process ``pid``."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if fields[0] != "Z" and int(fields[1]) == pid:
            out[int(d.name)] = cmd
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def test_sigkilled_estimator_leaves_no_child_behind(tmp_path: Path) -> None:
    """SIGKILL of an estimator that validates in the background (as in a --realtime run): its
    validation worker and multiprocessing's resource tracker end too (they stayed for minutes:
    issue 11). Polls up to 30 s for them to go."""
    import signal

    from .rosutil import isolated_ros

    with isolated_ros() as env, open(tmp_path / "estimator.log", "wb") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "clid_ros.nodes.run", "estimator", "--ros-args",
             "-p", "scenario:=simubf", "-p", "validate_in_background:=true"],
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 120
        kids: dict[int, str] = {}
        # the node starts its worker in its constructor (and waits for it to be up)
        while time.monotonic() < deadline and proc.poll() is None:
            kids = _children(proc.pid)
            if any("spawn_main" in cmd for cmd in kids.values()):
                break
            time.sleep(0.1)
        assert any("spawn_main" in cmd for cmd in kids.values()), (
            kids, (tmp_path / "estimator.log").read_text())  # fmt: skip
        kids = _children(proc.pid)  # the worker and the resource tracker
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in kids):
        time.sleep(0.1)
    left = {p: cmd for p, cmd in kids.items() if _alive(p)}
    for p in left:  # do not leave them to the next test
        with contextlib.suppress(OSError):
            os.kill(p, signal.SIGKILL)
    assert not left, f"still alive 30 s after the node's SIGKILL: {left}"
