"""Real-time operation: SCHED_FIFO (``realtime_priority`` / ``clid launch --rt-priority``), the
excitation's grid and look-ahead, the controller's hold, validation in the background.

The policy is read back from the kernel (``os.sched_getscheduler`` on every thread id of the
node processes), not from the code's own bookkeeping. Changing the policy needs CAP_SYS_NICE:
the success cases are skipped on a machine that does not grant it; the refusal case drops the
capability (or runs unprivileged) in the child so it is exercised everywhere.
"""

from __future__ import annotations

import ctypes
import itertools
import json
import os
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from clid_ros.runtime import sched

from .rosutil import isolated_ros
from .test_nodes import start_node, stop

PR_CAPBSET_DROP = 24
CAP_SYS_NICE = 23


@pytest.fixture(scope="module", autouse=True)
def _ros_isolation() -> Iterator[None]:
    with isolated_ros():
        yield


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def drop_sys_nice() -> None:
    """preexec_fn: the child (and what it execs) loses CAP_SYS_NICE; an unprivileged user has
    no capability to lose and is refused by RLIMIT_RTPRIO = 0 instead."""
    if os.geteuid() == 0:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_CAPBSET_DROP, CAP_SYS_NICE, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))


needs_fifo = pytest.mark.skipif(not sched.fifo_permitted(), reason="SCHED_FIFO not permitted here")

THREADS_SCRIPT = """
import json, os, sys, threading, time
from clid_ros.runtime import sched
stop = threading.Event()
before = [threading.Thread(target=stop.wait) for _ in range(3)]
for t in before: t.start()
reason = sched.set_fifo_priority(int(sys.argv[1]))
after = threading.Thread(target=stop.wait); after.start()  # started after: inherits
time.sleep(0.05)
pol = {tid: sched.policy_of(tid) for tid in sched.thread_ids()}
stop.set()
print(json.dumps({"reason": reason, "policies": list(pol.values())}))
"""


def run_threads_script(priority: int, **kw: object) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", THREADS_SCRIPT, str(priority)],
                         capture_output=True, text=True, timeout=60, **kw)  # type: ignore[call-overload]  # fmt: skip
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_bad_priorities_are_refused_with_the_reason() -> None:
    assert sched.set_fifo_priority(0) is None  # off: nothing changes
    for bad, word in ((-1, "0 (off) or 1..98"), (99, "0 (off) or 1..98"), (1.5, "integer"),
                      (True, "integer"), ("5", "integer")):  # fmt: skip
        reason = sched.set_fifo_priority(bad)  # type: ignore[arg-type]
        assert reason is not None and word in reason, (bad, reason)
    assert sched.policy_of() == (os.SCHED_OTHER, 0)  # this process untouched


@needs_fifo
def test_every_thread_runs_fifo_including_those_started_later() -> None:
    res = run_threads_script(7)
    assert res["reason"] is None
    pols = res["policies"]
    assert len(pols) == 5  # main + 3 before + 1 after
    assert all(p == [os.SCHED_FIFO, 7] for p in pols), pols


def test_without_the_capability_the_process_keeps_its_policy_and_says_why() -> None:
    res = run_threads_script(7, preexec_fn=drop_sys_nice)
    assert res["reason"] is not None and "permission denied" in str(res["reason"])
    assert all(p == [os.SCHED_OTHER, 0] for p in res["policies"]), res["policies"]


# -- the nodes ------------------------------------------------------------------------------------


def node_pids() -> dict[int, str]:
    out = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"clid_ros.nodes.run" in cmd:
                out[int(d.name)] = cmd[cmd.index(b"clid_ros.nodes.run") + 1].decode()
    return out


def thread_policies(pid: int) -> list[tuple[int, int]]:
    pols = []
    for t in Path(f"/proc/{pid}/task").iterdir():
        try:
            pols.append((os.sched_getscheduler(int(t.name)),
                         os.sched_getparam(int(t.name)).sched_priority))  # fmt: skip
        except OSError:
            continue
    return pols


@needs_fifo
def test_launch_rt_priority_puts_every_loop_thread_under_fifo(tmp_path: Path) -> None:
    before = set(node_pids())
    proc = subprocess.Popen(
        [sys.executable, "-m", "clid_ros.cli", "launch", "--scenario", "fopdt_mpc", "--realtime",
         "--rt-priority", "11", "--samples", "60", "--json", "--quiet", "--log-dir",
         str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    seen: dict[str, list[tuple[int, int]]] = {}
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(seen) < 4:
        for pid, name in node_pids().items():
            if pid in before or name in seen:
                continue
            log = tmp_path / f"{name}.log"
            if log.exists() and "SCHED_FIFO priority 11" in log.read_text(errors="replace"):
                seen[name] = thread_policies(pid)
        time.sleep(0.1)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert sorted(seen) == ["controller", "estimator", "excitation", "plant"], seen
    for name, pols in seen.items():
        assert len(pols) >= 3, (name, pols)  # rclpy + DDS threads, not just the main one
        assert all(p == (os.SCHED_FIFO, 11) for p in pols), (name, pols)
    res = json.loads(out)
    assert res["samples"] == 60 and res["alignment"]["lost"] == 0


def test_node_without_the_capability_warns_and_runs(tmp_path: Path) -> None:
    log = tmp_path / "excitation.log"
    with open(log, "wb") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-m", "clid_ros.nodes.run", "excitation", "--ros-args", "-p",
             "scenario:=fopdt_mpc", "-p", "mode:=realtime", "-p", "realtime_priority:=30"],
            stdout=fh, stderr=subprocess.STDOUT, preexec_fn=drop_sys_nice,
        )  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "permission denied" not in log.read_text():
            assert proc.poll() is None, log.read_text()
            time.sleep(0.1)
        time.sleep(0.5)
        assert proc.poll() is None, log.read_text()  # still running
        assert all(p == (os.SCHED_OTHER, 0) for p in thread_policies(proc.pid))
    finally:
        assert stop(proc) == 0
    text = log.read_text()
    assert "cannot use SCHED_FIFO priority 30: permission denied" in text
    assert "running under the default policy" in text and "Traceback" not in text


def test_out_of_range_priority_parameter_stops_the_node(tmp_path: Path) -> None:
    log = tmp_path / "plant.log"
    with open(log, "wb") as fh:
        proc = subprocess.run(
            [sys.executable, "-m", "clid_ros.nodes.run", "plant", "--ros-args", "-p",
             "scenario:=fopdt_mpc", "-p", "realtime_priority:=120"],
            stdout=fh, stderr=subprocess.STDOUT, timeout=60,
        )  # fmt: skip
    text = log.read_text()
    assert proc.returncode == 2, text
    assert "realtime_priority" in text and "Traceback" not in text


@pytest.mark.parametrize(("flags", "word"), [
    (["--rt-priority", "5"], "--rt-priority needs --realtime"),
    (["--realtime", "--rt-priority", "99"], "--rt-priority must be 0 (off) or 1..98"),
])  # fmt: skip
def test_launch_refuses_bad_rt_priority(flags: list[str], word: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", "launch", "--samples", "20",
                           *flags], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert word in proc.stderr and "Traceback" not in proc.stderr


# -- real-time excitation: published ahead on its grid, held at the controller ---------------------


@pytest.mark.parametrize("lookahead", [0.2, 0.0])
def test_realtime_excitation_publishes_its_grid_ahead(tmp_path: Path, lookahead: float) -> None:
    from sensor_msgs.msg import JointState

    from clid_ros.nodes import common as c

    from .rosutil import probe

    proc = start_node("excitation", "scenario:=fopdt_mpc", "mode:=realtime", "sample_time:=0.01",
                      f"realtime_lookahead:={lookahead}", "realtime_anchor:=own",
                      log=tmp_path / "exc.log")  # fmt: skip
    arrivals: list[tuple[int, int]] = []  # (stamp, receive time) [ns]
    try:
        with probe() as pr:
            pr.node.create_subscription(
                JointState, c.TOPIC_X,
                lambda m: arrivals.append((c.stamp_to_ns(m.header.stamp), time.time_ns())),
                c.LOOP_QOS,
            )  # fmt: skip
            pr.wait_for(lambda: len(arrivals) >= 150, 60, "150 excitation samples")
    finally:
        assert stop(proc) == 0
    stamps = [s for s, _ in arrivals]
    assert {b - a for a, b in itertools.pairwise(stamps)} == {10_000_000}
    ahead = [(s - t) / 1e9 for s, t in arrivals[30:]]  # [s]; past the start-up burst
    if lookahead:
        # each sample arrives before its instant, by at most the look-ahead
        assert min(ahead) > 0.0 and max(ahead) <= lookahead + 0.005, (min(ahead), max(ahead))
        assert max(ahead) > 0.75 * lookahead
    else:
        assert max(ahead) <= 0.001, max(ahead)  # published at (not before) its instant


def test_realtime_controller_holds_the_excitation_in_effect_at_each_measurement(
    tmp_path: Path,
) -> None:
    from sensor_msgs.msg import JointState

    from clid_ros.nodes import common as c

    from .rosutil import probe

    proc = start_node("controller", "scenario:=fopdt_mpc", "mode:=realtime",
                      "wait_for_subscribers:=1", log=tmp_path / "ctrl.log")  # fmt: skip
    s = 10**9
    try:
        with probe() as pr:
            pr.subscribe(JointState, c.TOPIC_U, c.LOOP_QOS)
            pub_x = pr.publisher(JointState, c.TOPIC_X, c.LOOP_QOS)
            pub_y = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
            pr.wait_for(lambda: pub_x.get_subscription_count() >= 1
                        and pub_y.get_subscription_count() >= 1, 60, "the controller")  # fmt: skip
            for k, x in enumerate([1.0, -1.0, 1.0]):  # samples ahead: t = 10.0, 10.1, 10.2 s
                pub_x.publish(c.encode_sample(10 * s + k * s // 10, ("x",), (x,)))
            time.sleep(1.0)  # another topic: let the excitation samples reach the controller
            y_stamps = [9 * s, 10 * s + s // 20, 10 * s + s // 10, 10 * s + 3 * s // 20, 11 * s]
            for t in y_stamps:
                pub_y.publish(c.encode_sample(t, ("y",), (0.0,)))
            pr.wait_for(lambda: len(pr.got(c.TOPIC_U)) >= 5, 20, "five answers")
    finally:
        assert stop(proc) == 0
    got = {c.stamp_to_ns(m.header.stamp): dict(zip(m.name, m.position, strict=True))
           for m in pr.got(c.TOPIC_U)}  # fmt: skip
    # before the first sample: 0; then the sample of the latest stamp <= t (a stamp equal to t
    # counts); after the last: held
    expected = [0.0, 1.0, -1.0, -1.0, 1.0]
    assert [got[t]["x"] for t in y_stamps] == expected
    assert [got[t]["r"] for t in y_stamps] == expected  # setpoint 0 + x (setpoint injection)


def validation_worker() -> int | None:
    """PID of a spawned multiprocessing worker whose parent is an estimator node process."""
    for pid, name in node_pids().items():
        if name != "estimator":
            continue
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                status = (d / "status").read_text()
                cmd = (d / "cmdline").read_bytes()
            except OSError:
                continue
            if f"PPid:\t{pid}\n" in status and b"spawn_main" in cmd:
                return int(d.name)
    return None


def test_realtime_validation_runs_in_the_background_during_the_run(tmp_path: Path) -> None:
    """clid launch --realtime validates in a worker process: validation messages arrive while
    the loop runs (stamped with the sample they were asked at, on the history up to it)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from clid_ros.nodes import common as c

    from .rosutil import probe

    with probe() as pr:
        pr.subscribe(JointState, c.TOPIC_VALIDATION, c.OUTPUT_QOS)
        pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
        proc = subprocess.Popen(
            [sys.executable, "-m", "clid_ros.cli", "launch", "--scenario", "fopdt_mpc",
             "--realtime", "--sample-time", "0.01", "--samples", "500", "--validate-every",
             "100", "--json", "--quiet", "--log-dir", str(tmp_path)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        worker = None
        deadline = time.monotonic() + 60
        while worker is None and proc.poll() is None and time.monotonic() < deadline:
            worker = validation_worker()
            time.sleep(0.1)
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        assert worker is not None, "no validation worker process beside the estimator"
        # the kernel kills the worker when its parent exits (PR_SET_PDEATHSIG): under load that
        # takes a moment; a zombie (killed, not yet reaped by init) is gone too
        gone = time.monotonic() + 15
        while alive(worker) and time.monotonic() < gone:
            time.sleep(0.05)
        assert not alive(worker), "the validation worker outlived its node"
        pr.wait_for(lambda: bool(pr.got(c.TOPIC_RESULT)), 10, "the result")
        vals = pr.got(c.TOPIC_VALIDATION)
    res = json.loads(out)
    assert res["samples"] == 500
    periodic = [dict(zip(m.name, m.position, strict=True)) for m in vals]
    # the periodic ones (100, 200, …; one may be skipped while the previous is running) + final
    counts = [int(v["samples"]) for v in periodic]
    assert counts[-1] == 500 and len(counts) >= 3, counts
    assert all(n % 100 == 0 for n in counts) and counts == sorted(counts), counts
    stamps = [c.stamp_to_ns(m.header.stamp) for m in vals]
    assert stamps == sorted(stamps)
    assert all(np.isfinite(v["rn_max"]) and np.isfinite(v["nu_gap"]) for v in periodic)
    est_log = (tmp_path / "estimator.log").read_text()
    assert "Traceback" not in est_log and "worker failed" not in est_log
