"""Abuse of a live estimator's inputs over real DDS (issue 11): bad bytes on the loop topics,
bad controller descriptions, floods — counted, logged at a rate, never fatal."""

from __future__ import annotations

import json
import math
import struct
import subprocess
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros import wire
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build
from clid_ros.nodes import common as c

from .rosutil import isolate_ros, probe
from .test_nodes import SIMUBF, diag_values, start_node, stop

pytestmark = pytest.mark.ros

S = 1_000_000_000


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> None:
    isolate_ros()


def bad_joint_states() -> list[bytes]:
    """The campaign's malformed JointStates: 4 bytes, a name that is not UTF-8, a float
    sequence shorter than its count."""
    good = wire.JointStateEncoder(["y"]).encode(3 * S, [1.0])
    bad_utf8 = good.replace(b"y\x00", b"\xff\x00")
    # the position count says 3, one double follows
    n_at = good.rindex(struct.pack("<I", 1), 0, len(good) - 12)
    short = good[:n_at] + struct.pack("<I", 3) + good[n_at + 4 :]
    return [b"\x00\x01\x00\x00", bad_utf8, short]


def estimator(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen[bytes], Path]:
    log = tmp_path / "estimator.log"
    proc = start_node("estimator", "scenario:=simubf", "injection:=setpoint",
                      "validate_every:=0", "diagnostics_period:=0.2", *extra,
                      log=log)  # fmt: skip
    return proc, log


def counter(pr: Any, key: str) -> int:
    arrs = pr.got(c.TOPIC_DIAGNOSTICS)
    return int(diag_values(arrs)[2].get(key, "0")) if arrs else 0


GOOD_DESC = {"type": "rst", "rst": SIMUBF, "linear": True, "injection": "setpoint",
             "sample_time": 1.0}  # fmt: skip
BAD_DESCS = [
    "[" * 50_000 + "]" * 50_000,
    json.dumps({**GOOD_DESC, "sample_time": 0}),
    json.dumps({**GOOD_DESC, "sample_time": -1.0}),
    json.dumps({**GOOD_DESC, "sample_time": math.nan}),
    json.dumps({**GOOD_DESC, "sample_time": math.inf}),
    json.dumps({**GOOD_DESC, "sample_time": 1e-12}),
    json.dumps({**GOOD_DESC, "injection": "foo"}),
]


def _loop_publishers(pr: Any) -> tuple[Any, Any, Any]:
    pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
    pr.subscribe(JointState, c.TOPIC_MODEL, c.OUTPUT_QOS)
    pub_desc = pr.publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
    pub_y = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
    pub_u = pr.publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
    pr.wait_for(lambda: pub_y.get_subscription_count() >= 1
                and pub_u.get_subscription_count() >= 1
                and pub_desc.get_subscription_count() >= 1, 30, "the estimator")  # fmt: skip
    return pub_desc, pub_y, pub_u


def _feed_and_wait(pr: Any, pub_y: Any, pub_u: Any, n: int) -> None:
    data = simulate(build("simubf", seed=3, samples=n))
    for k in range(n):
        pub_y.publish(c.sample_msg(k * S, ["y"], [data.y[k]]))
        vals = [data.u[k], data.u[k], data.r[k], data.r[k]]
        pub_u.publish(c.sample_msg(k * S, ["u", "u_c", "r", "x"], vals))
    pr.wait_for(lambda: any(m.header.stamp.sec == n - 1 for m in pr.got(c.TOPIC_MODEL))
                and counter(pr, "samples") == n, 30, f"the estimate of sample {n - 1}")  # fmt: skip


def test_bad_bytes_on_the_loop_topics_are_counted_and_dropped(tmp_path: Path) -> None:
    """Malformed serialised JointStates on clid/y and clid/u (4 bytes, a name that is not
    UTF-8, a float sequence shorter than its count) are dropped and counted
    (``bad_messages``), logged once per topic; the estimate of the good samples goes on."""
    proc, log = estimator(tmp_path)
    try:
        with probe() as pr:
            pub_desc, pub_y, pub_u = _loop_publishers(pr)
            pub_desc.publish(c.json_msg(GOOD_DESC))
            for k, raw in enumerate(bad_joint_states() * 2):
                (pub_y if k < 3 else pub_u).publish(raw)
            pr.wait_for(lambda: counter(pr, "bad_messages") == 6, 30, "6 bad messages")
            _feed_and_wait(pr, pub_y, pub_u, 20)
            level, message, vals = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
            assert proc.poll() is None
    finally:
        code = stop(proc)
    text = log.read_text()
    assert code == 0, text
    assert "Traceback" not in text
    assert level == 1, message  # WARN: bad input seen, estimating
    assert int(vals["bad_messages"]) == 6
    assert int(vals["samples"]) == 20
    assert 1 <= text.count("bad message on y") <= 2 and 1 <= text.count("bad message on u") <= 2


def test_bad_controller_descriptions_are_refused_and_the_last_good_one_kept(
    tmp_path: Path,
) -> None:
    """Each bad controller description (50,000-level nesting, sample_time 0, < 0, NaN, inf,
    1e-12, injection "foo") is refused with one ERROR line and counted
    (``bad_descriptions``), before and after a good one, which stays in use."""
    proc, log = estimator(tmp_path)
    try:
        with probe() as pr:
            pub_desc, pub_y, pub_u = _loop_publishers(pr)
            for i, text in enumerate(BAD_DESCS[:4], start=1):  # before any good one
                pub_desc.publish(String(data=text))
                pr.wait_for(lambda i=i: counter(pr, "bad_descriptions") == i, 30, f"refusal {i}")
            assert proc.poll() is None
            pub_desc.publish(c.json_msg(GOOD_DESC))
            pr.wait_for(lambda: "waiting" not in diag_values(pr.got(c.TOPIC_DIAGNOSTICS))[1],
                        30, "the good description")  # fmt: skip
            for i, text in enumerate(BAD_DESCS[4:], start=5):  # after it
                pub_desc.publish(String(data=text))
                pr.wait_for(lambda i=i: counter(pr, "bad_descriptions") == i, 30, f"refusal {i}")
            _feed_and_wait(pr, pub_y, pub_u, 20)
            level, message, vals = diag_values(pr.got(c.TOPIC_DIAGNOSTICS))
            assert proc.poll() is None
    finally:
        code = stop(proc)
    text = log.read_text()
    assert code == 0, text
    assert "Traceback" not in text
    assert level == 1, message  # WARN: bad input seen, estimating
    assert int(vals["bad_descriptions"]) == len(BAD_DESCS)
    assert int(vals["samples"]) == 20
    errors = [ln for ln in text.splitlines() if "controller description:" in ln]
    assert len(errors) == len(BAD_DESCS), errors
    assert all("ERROR" in ln for ln in errors)
    assert "nested 50000 levels deep" in text and "injection must be setpoint or actuator" in text


def test_a_flood_of_duplicates_logs_once_then_a_rate(tmp_path: Path) -> None:
    """3,000 duplicates of one pending y sample: all counted on /diagnostics, a handful of log lines
    (once per kind, then at most one per 5 s with the count since) instead of 3,000."""
    n_dup = 3000
    proc, log = estimator(tmp_path)
    data = simulate(build("simubf", seed=3, samples=10))
    try:
        with probe() as pr:
            pr.subscribe(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
            pub_desc = pr.publisher(String, c.TOPIC_CONTROLLER, c.LATCHED_QOS)
            pub_y = pr.publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
            pub_u = pr.publisher(JointState, c.TOPIC_U, c.LOOP_QOS)
            pr.wait_for(lambda: pub_y.get_subscription_count() >= 1
                        and pub_u.get_subscription_count() >= 1, 30,
                        "the estimator")  # fmt: skip
            pub_desc.publish(c.json_msg(GOOD_DESC))
            for k in range(10):
                vals = [data.u[k], data.u[k], data.r[k], data.r[k]]
                pub_u.publish(c.sample_msg(k * S, ["u", "u_c", "r", "x"], vals))
                pub_y.publish(c.sample_msg(k * S, ["y"], [data.y[k]]))
            pr.wait_for(lambda: counter(pr, "samples") == 10, 30, "10 samples")
            dup = c.encode_sample(10 * S, ["y"], [123.0])
            for _ in range(n_dup + 1):  # the first one is pending, the others duplicates
                pub_y.publish(dup)
            pr.wait_for(lambda: counter(pr, "alignment_duplicates") == n_dup, 60,
                        f"{n_dup} duplicates counted")  # fmt: skip
    finally:
        code = stop(proc)
    text = log.read_text()
    assert code == 0, text
    lines = [ln for ln in text.splitlines() if "duplicates sample on y" in ln]
    assert 1 <= len(lines) <= 10, len(lines)


def test_controller_and_plant_drop_bad_bytes_too(tmp_path: Path) -> None:
    """The same policy in the other nodes that decode loop samples: the controller (clid/y,
    clid/excitation) and the plant (clid/u) log the bad message and run on."""
    procs = {n: start_node(n, "scenario:=simubf", log=tmp_path / f"{n}.log")
             for n in ("controller", "plant")}  # fmt: skip
    try:
        with probe() as pr:
            pubs = {t: pr.publisher(JointState, t, c.LOOP_QOS)
                    for t in (c.TOPIC_Y, c.TOPIC_X, c.TOPIC_U)}  # fmt: skip
            pr.wait_for(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                        30, "the controller and the plant")  # fmt: skip
            for pub in pubs.values():
                for raw in bad_joint_states():
                    pub.publish(raw)

            def logged() -> bool:
                text = {n: (tmp_path / f"{n}.log").read_text() for n in procs}
                return ("bad message on y" in text["controller"]
                        and "bad message on excitation" in text["controller"]
                        and "bad message on u" in text["plant"])  # fmt: skip

            pr.wait_for(logged, 30, "the bad messages logged")
            assert all(p.poll() is None for p in procs.values())
    finally:
        codes = {n: stop(p) for n, p in procs.items()}
    for n, code in codes.items():
        text = (tmp_path / f"{n}.log").read_text()
        assert code == 0 and "Traceback" not in text, text
