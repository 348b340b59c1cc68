"""The live estimator follows controller switches, over real DDS between real processes (plant,
controller, excitation, estimator, recorder: `clid launch`'s plan), and the recording of the run
re-identifies each law offline to its live result (issue 13).

The controller node of this branch answers with its own law all along; the test publishes the
switch descriptions itself (the controller's own description with ``switch_index`` and
``switch_stamp`` added: the same law, so the loop stays self-consistent), as the controller of
the "switch" branch will: law 1 before the loop starts (a stamp in its future), law 2 once the
loop has ended (a description that comes after every sample of its law: the estimator's replay
ring gives the new identification its samples)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros import wire
from clid_ros.bag.loopdata import load_recording
from clid_ros.cli import build_parser
from clid_ros.core.estimators import EstimatorConfig, identify
from clid_ros.core.scenarios import build
from clid_ros.launcher import Launcher, make_plan
from clid_ros.nodes import common as c

from .rosutil import clid_here, isolate_ros, probe

pytestmark = pytest.mark.ros

TOTAL = 1000  # loop samples
N = 250  # samples of each identification (the estimator's samples parameter)
SWITCHES = (400, 700)  # the first sample of laws 1 and 2
T_NS = 1_000_000_000  # simubf: T = 1 s, lock-step stamps k T
DEEP_LATCHED = c.qos_profile(replace(wire.LATCHED_QOS, depth=100))


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def clid(*argv: str) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", *argv], capture_output=True,
                          text=True, timeout=180)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc


def test_live_switches_equal_the_recording_segments(tmp_path: Path) -> None:
    bag = tmp_path / "run.mcap"
    argv = ["launch", "--scenario", "simubf", "--seed", "3", "--samples", str(TOTAL),
            "--record", str(bag)]  # fmt: skip
    args = build_parser()[0].parse_args(argv)
    plan = make_plan(args, recorder=True)
    plan.nodes["estimator"]["samples"] = N
    plan.nodes["plant"]["wait_for_subscribers"] += 1  # the loop starts once the test subscribes
    status_est = wire.absolute(wire.status_topic("estimator"))
    status_rec = wire.absolute(wire.status_topic("recorder"))
    desc_topic = wire.absolute(wire.TOPIC_CONTROLLER)
    with probe() as pr:
        pr.subscribe(String, c.TOPIC_RESULT, DEEP_LATCHED)
        pr.subscribe(String, c.TOPIC_CONTROLLER, DEEP_LATCHED)
        pr.subscribe(String, status_est, c.LATCHED_QOS)
        pr.subscribe(String, status_rec, c.LATCHED_QOS)
        launcher = Launcher(plan, log_dir=tmp_path, progress=False)

        def wait(cond: Any, what: str, timeout: float = 90.0) -> None:
            def check() -> bool:
                bad = launcher.failed_child()
                if bad is not None:
                    raise AssertionError(f"{bad.name} failed:\n{bad.tail(40)}")
                return bool(cond())

            pr.wait_for(check, timeout, what)

        def last(topic: str) -> dict[str, Any]:
            got = pr.json_results(topic)
            return got[-1] if got else {}

        def received(topic: str) -> int:
            return int(last(status_rec).get("received", {}).get(topic, 0))

        def results() -> dict[int, dict[str, Any]]:
            return {r["switch_index"]: r for r in pr.json_results(c.TOPIC_RESULT)}

        pub = pr.publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)

        def own_descriptions() -> list[dict[str, Any]]:
            return [d for d in pr.json_results(c.TOPIC_CONTROLLER)
                    if d.get("switch_index") in (None, 0)]  # fmt: skip

        def publish_switch(index: int) -> None:
            wait(own_descriptions, "the controller's description")
            own = own_descriptions()[0]
            desc = {**own, "switch_index": index, "switch_stamp": SWITCHES[index - 1] * T_NS}
            pub.publish(c.json_msg(desc))

        launcher.start()
        try:
            wait(lambda: last(status_est).get("switch_index") == 0,
                 "the estimator identifying the controller's own law")  # fmt: skip
            publish_switch(1)  # before the loop starts: a stamp in its future
            wait(lambda: last(status_est).get("switch_index") == 1, "the estimator at law 1")
            wait(lambda: received(desc_topic) >= 2, "the recorder to keep both descriptions")
            pr.subscribe(JointState, c.TOPIC_Y, c.LOOP_QOS)  # the loop starts
            wait(lambda: {0, 1} <= set(results()), "the results of laws 0 and 1")
            wait(lambda: len(pr.got(c.TOPIC_Y)) >= TOTAL, "the whole loop")
            publish_switch(2)  # after every sample of law 2: replayed from the ring
            wait(lambda: 2 in results(), "the result of law 2 (replayed samples)")
            wait(lambda: received(desc_topic) >= 3 and received(wire.absolute(c.TOPIC_RESULT))
                 >= 3 and received(wire.absolute(c.TOPIC_Y)) >= TOTAL,
                 "the recorder to receive every sample and result")  # fmt: skip
            live = results()
        finally:
            launcher.stop()
    est_log = (tmp_path / "estimator.log").read_text()
    assert "Traceback" not in est_log
    assert "abandoned" not in est_log  # each law had its N samples before the next switch
    assert "law 1:" not in est_log  # law 1's description came before its samples
    # law 2's came after (nearly) all of them: replayed from the ring (u(999) may still have
    # been on its way)
    got = re.search(r"law 2: (\d+) messages stamped from its switch came before", est_log)
    assert got is not None and int(got.group(1)) >= 1, est_log[-3000:]
    for k in (0, 1, 2):
        res = live[k]
        assert res["samples"] == N
        assert res["switch_stamp"] == (SWITCHES[k - 1] * T_NS if k else None)
        assert res["alignment"]["lost"] == 0 and res["alignment"]["gap_samples"] == 0
    # offline: each law's samples of the recording, with the same --samples
    info = json.loads(clid_here("info", str(bag), "--json").stdout)
    laws = info["loop"]["switches"]
    assert [(w["switch_index"], w["samples"]) for w in laws] == [(0, 400), (1, 300), (2, 300)]
    data, _, _ = load_recording(bag)
    setup = build("simubf", seed=3)
    m = setup.model
    cfg = EstimatorConfig(live[0]["algorithm"], m["na"], m["nb"], m["d"], nc=m["nc"])
    stamps = np.rint(data.t * 1e9).astype(np.int64)
    for k in (0, 1, 2):
        off = json.loads(clid_here("identify", str(bag), "--segment", str(k), "--samples", str(N),
                              "--json").stdout)  # fmt: skip
        assert off["switch_index"] == k and off["samples"] == N
        # live = offline bit for bit: the same identifier on the same samples
        assert off["theta"] == live[k]["theta"], (k, off["theta"], live[k]["theta"])
        # and the estimator core fed exactly the first N samples stamped from the switch on
        lo = int(np.searchsorted(stamps, SWITCHES[k - 1] * T_NS)) if k else 0
        sl = slice(lo, lo + N)
        est, _ = identify(cfg, setup.predictor_controller, data.y[sl], data.r[sl], data.u[sl])
        assert_allclose(live[k]["theta"], est.theta, rtol=0, atol=1e-12)


BAD_SWITCHES = [
    ({"switch_index": 1}, "needs its switch_stamp"),
    ({"switch_index": "1", "switch_stamp": 5}, "switch_index must be an integer"),
    ({"switch_index": True, "switch_stamp": 5}, "switch_index must be an integer"),
    ({"switch_index": 0, "switch_stamp": 5}, "given for switch_index 0"),
    ({"switch_index": 1, "switch_stamp": -5}, "switch_stamp must be null or an integer"),
    ({"switch_index": 1, "switch_stamp": 1.5}, "switch_stamp must be null or an integer"),
    ({"switch_index": 1, "switch_stamp": 2**64}, "switch_stamp must be null or an integer"),
    ({"switch_index": -1}, "switch_index must be an integer"),
]


def test_bad_switch_fields_are_refused_in_one_line_and_counted(tmp_path: Path) -> None:
    """The estimator alone: its law, bad switch descriptions (each one ERROR line, counted in
    bad_descriptions), a good switch, then the same index with another stamp and a stamp not
    after it (refused too), an older index (a late copy: ignored, counted)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from .rosutil import stop
    from .test_nodes import SIMUBF, diag_values, start_node

    log = tmp_path / "est.log"
    proc = start_node("estimator", "scenario:=simubf", "diagnostics_period:=0.2", log=log)
    base = {"type": "rst", "rst": SIMUBF, "linear": True, "injection": "setpoint",
            "sample_time": 1.0}  # fmt: skip
    later = [({"switch_index": 1, "switch_stamp": 100}, None),
             ({"switch_index": 1, "switch_stamp": 200}, "again with another switch_stamp"),
             ({"switch_index": 2, "switch_stamp": 50}, "is not after the law in force"),
             ({"switch_index": 0}, None)]  # fmt: skip
    try:
        with probe() as pr:
            pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
            pr.subscribe(String, wire.status_topic("estimator"), c.LATCHED_QOS)
            pub = pr.publisher(String, c.TOPIC_CONTROLLER, DEEP_LATCHED)
            pub.publish(c.json_msg(base))
            status = wire.status_topic("estimator")

            def at(index: int) -> bool:
                got = pr.json_results(status)
                return bool(got) and got[-1].get("switch_index") == index

            pr.wait_for(lambda: at(0), 30, "the estimator at law 0")
            for fields, _ in BAD_SWITCHES + later:
                pub.publish(c.json_msg({**base, **fields}))

            def counted() -> bool:
                arrs = pr.got(c.TOPIC_DIAGNOSTICS)
                if not arrs:
                    return False
                vals = diag_values(arrs)[2]
                return vals.get("bad_descriptions") == str(len(BAD_SWITCHES) + 2) and vals.get(
                    "stale_descriptions") == "1"  # fmt: skip

            pr.wait_for(counted, 30, "every refusal counted")
            _, _, vals = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
            assert vals["switch_index"] == "1" and at(1)
    finally:
        assert stop(proc) == 0
    text = log.read_text()
    assert "Traceback" not in text
    refusals = [ln for ln in text.splitlines() if "controller description: switch_" in ln]
    assert len(refusals) == len(BAD_SWITCHES) + 2, refusals
    for (_, word), line in zip(BAD_SWITCHES + later[1:3], refusals, strict=True):
        assert word in line and "ignored" in line, line
