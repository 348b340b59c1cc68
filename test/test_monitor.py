"""``clid monitor``: the pure screen (render) without ROS, and the command against a real
replay into a real estimator process over DDS."""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from clid_ros.core.validation import validation_channels
from clid_ros.monitor import (
    GREEN,
    RED,
    RESET,
    YELLOW,
    MonitorState,
    arrow,
    render,
    status_topic_for,
)

from .rosutil import isolated_ros, probe
from .test_validation import LABELS, custom_threshold_run, expected_rows

REPO = Path(__file__).resolve().parent.parent
SIMUBF_BAG = REPO / "bags" / "simubf.mcap"
NAMES = ["a1", "a2", "b1", "b2"]


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> Iterator[None]:
    with isolated_ros():
        yield


def full_state() -> MonitorState:
    """A state as after a SIMUBF run: one failing test, a few bad-input counters."""
    st = MonitorState(trend_window=3)
    for k in range(5):
        st.on_model(
            NAMES,
            [-1.5 + 0.01 * k, 0.7 - 0.01 * k, 1.0, 0.5 + 1e-6 * k],
            [0.02, 0.02, 0.05, 0.05],
            stamp_ns=k * 10**9,
            now=float(k),
        )
    names = [
        "samples",
        "rn_max",
        "rn_threshold",
        "loss",
        "nu_gap",
        "fit_percent",
        "pole_distance",
        "rn0",
        "rn1",
        "rn2",
    ]
    vals = [1024.0, 0.0238, 2.17 / 32, 0.0306, 0.018, 57.9, 0.31, 0.0266, 0.0219, 0.0238]
    st.on_validation(names, vals, stamp_ns=4 * 10**9)
    st.on_status({"state": "complete", "sample": 1024, "samples": 1024, "rate": 1183.4})
    st.on_diagnostics(
        1,
        "validation fails: pole_closeness",
        {
            "algorithm": "afcloe",
            "alignment_gap_samples": "3",
            "skipped_nonfinite_y": "2",
            "held_nonfinite_r": "0",
            "resets": "0",
            "alignment_lost": "0",
        },
    )
    return st


def line_with(text: str, needle: str) -> str:
    return next(line for line in text.splitlines() if needle in line)


# -- render, without ROS ------------------------------------------------------------------------


def test_plain_screen_has_every_section_and_no_escape_codes() -> None:
    text = render(full_state(), color=False)
    assert "\x1b" not in text
    assert "sample 1024/1024, 1,183 samples/s" in text
    for i, name in enumerate(NAMES):
        row = line_with(text, f"  {name} ")
        th = [-1.46, 0.66, 1.0, 0.500004][i]
        assert f"{th:+.7f}" in row and f"{[0.02, 0.02, 0.05, 0.05][i]:.7f}" in row
    assert "validation at 1024 samples" in text
    assert line_with(text, "uncorrelation |RN|max").split()[-1] == "pass"
    assert "0.06781" in line_with(text, "uncorrelation |RN|max")
    assert line_with(text, "pole closeness").split()[-1] == "FAIL"
    assert line_with(text, "Vinnicombe nu-gap").split()[-1] == "pass"
    assert line_with(text, "fit %").split()[-1] == "pass"
    assert "RN(i): 0.0266 0.0219 0.0238" in text
    assert "status WARN: validation fails: pole_closeness" in text
    diag = line_with(text, "diagnostics:")
    assert "gap samples 3" in diag and "NaN y skipped 2" in diag and "resets 0" in diag


def test_colours_follow_verdicts_and_warnings() -> None:
    text = render(full_state(), color=True)
    assert f"{RED}FAIL{RESET}" in line_with(text, "pole closeness")
    assert f"{GREEN}pass{RESET}" in line_with(text, "uncorrelation |RN|max")
    assert f"{GREEN}" not in line_with(text, "pole closeness")
    assert f"{YELLOW}WARN{RESET}" in line_with(text, "status")
    diag = line_with(text, "diagnostics:")
    assert f"{YELLOW}gap samples 3{RESET}" in diag and f"{YELLOW}resets" not in diag
    st = full_state()
    st.on_diagnostics(0, "all validation tests pass", {})
    assert f"{GREEN}OK{RESET}" in render(st, color=True)
    # the same screen without colour: only the escape codes differ
    plain = re.sub(r"\x1b\[[0-9;]*m", "", text)
    assert plain == render(full_state(), color=False)


def test_trend_arrows_over_the_last_estimates() -> None:
    st = full_state()  # window 3: change between estimates 1 and 4
    assert st.trend() == pytest.approx([0.03, -0.03, 0.0, 3e-6])
    text = render(st)
    assert "↑ +3.00e-02" in line_with(text, "  a1 ")
    assert "↓ -3.00e-02" in line_with(text, "  a2 ")
    assert "→" in line_with(text, "  b1 ")
    assert "→" in line_with(text, "  b2 ")  # 3e-6 is far below a tenth of its std (0.05)
    assert arrow(0.01, 0.05) == "↑" and arrow(-0.01, 0.05) == "↓" and arrow(0.004, 0.05) == "→"
    assert arrow(1e-6, math.nan) == "↑"  # no std: any change above 1e-9 shows
    st.on_model(["a1", "b1"], [0.1, 0.2], [0.01, 0.01], stamp_ns=5 * 10**9, now=5.0)
    assert len(st.history) == 1 and all(math.isnan(x) for x in st.trend())


def test_screen_shows_the_estimators_own_bounds() -> None:
    """The bounds on the screen are the ones the estimator published with its validation."""
    run = custom_threshold_run()
    expected = expected_rows(run.result["validation"])
    names, values = validation_channels(run.validation)
    st = MonitorState()
    st.on_validation(names, values, stamp_ns=1)
    text = render(st)
    for test, (value, bound, ver) in expected.items():
        row = line_with(text, f"  {LABELS[test]} ").split()
        assert row[-4:] == [f"{value:.4g}", "≥" if test == "fit" else "≤", f"{bound:.4g}",
                            "pass" if ver == "pass" else "FAIL"], (test, row)  # fmt: skip
    assert "default bounds" not in text
    # an estimator that publishes no bounds: the defaults are shown, and said to be
    k = names.index("rn_practical_threshold")
    st.on_validation(names[:k], values[:k], stamp_ns=2)
    text = render(st)
    assert line_with(text, "Vinnicombe nu-gap").split()[-2:] == ["0.1", "pass"]
    assert line_with(text, "fit %").split()[-2:] == ["50", "pass"]
    assert (
        "default bounds (not published by the estimator): rn_practical_threshold, "
        "pole_distance_threshold, nu_gap_threshold, fit_percent_threshold" in text
    )


def test_waiting_screen_and_readiness() -> None:
    st = MonitorState()
    text = render(st)
    assert "waiting for /clid/estimator/model" in text
    assert "waiting for /clid/estimator/validation" in text
    assert "waiting for /clid/status/estimator" in text
    assert not st.ready and not st.received_anything
    st.on_validation(["samples"], [10.0], stamp_ns=10)
    st.on_model(["a1"], [0.5], [0.1], stamp_ns=9, now=0.0)
    assert not st.ready  # the estimate is older than the validation
    st.on_model(["a1"], [0.5], [0.1], stamp_ns=10, now=0.1)
    assert st.ready and not st.settled
    assert status_topic_for("/clid/estimator") == "/clid/status/estimator"
    assert status_topic_for("/ns/clid/estimator_cloe/") == "/ns/clid/status/estimator_cloe"


# -- the command over DDS ----------------------------------------------------------------------


def clid_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "clid_ros.cli", *args]


@pytest.mark.ros
def test_monitor_once_against_replay_into_estimator(tmp_path: Path) -> None:
    ref = json.loads((REPO / "bags" / "simubf.result.json").read_text())
    est_log = (tmp_path / "est.log").open("wb")
    est = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "clid_ros.nodes.run",
            "estimator",
            "--ros-args",
            "-p",
            "scenario:=simubf",
            "-p",
            "samples:=1024",
            "-p",
            "validate_every:=0",
        ],
        stdout=est_log,
        stderr=subprocess.STDOUT,
    )
    mon = subprocess.Popen(
        clid_cmd("monitor", "--once", "--timeout", "90"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with probe("monitor_test_probe") as pr:
            # the estimator listens to y, the monitor to the estimate: then replay
            pr.wait_for(
                lambda: (
                    pr.node.count_subscribers("/clid/y") >= 1
                    and pr.node.count_subscribers("/clid/estimator/model") >= 1
                    and pr.node.count_subscribers("/clid/estimator/validation") >= 1
                ),
                60,
                "the estimator and the monitor",
            )
        rep = subprocess.run(
            clid_cmd("replay", str(SIMUBF_BAG), "--rate", "0"),
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert rep.returncode == 0, rep.stderr
        out, err = mon.communicate(timeout=90)
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.wait()
        est.send_signal(signal.SIGINT)
        est.wait(timeout=20)
        est_log.close()
    assert mon.returncode == 0, err
    assert "\x1b" not in out  # not a terminal: no escape codes
    assert "Traceback" not in err
    values = {}
    for line in out.splitlines():
        m = re.match(r"^\s+(a1|a2|b1|b2)\s+([+-]\d+\.\d+)\s+(\d+\.\d+)\s", line)
        if m:
            values[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    assert list(values) == NAMES, out
    for name, th in zip(ref["parameter_names"], ref["theta"], strict=True):
        assert abs(values[name][0] - th) < 1e-6, (name, values[name], th)
        assert 0 < values[name][1] < 1
    assert "sample 1024/1024" in out
    assert "validation at 1024 samples" in out
    verdicts = ref["validation"]["verdicts"]
    labels = {
        "uncorrelation": "uncorrelation |RN|max",
        "pole_closeness": "pole closeness",
        "nu_gap": "Vinnicombe nu-gap",
        "fit": "fit %",
    }
    for test, label in labels.items():
        shown = line_with(out, label).split()[-1]
        assert shown == ("pass" if verdicts[test] == "pass" else "FAIL"), (test, shown)
    assert f"{ref['validation']['rn_max']:.4g}" in line_with(out, "uncorrelation |RN|max")


@pytest.mark.ros
def test_monitor_timeout_and_ctrl_c() -> None:
    proc = subprocess.run(
        clid_cmd("monitor", "--once", "--timeout", "1"), capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 1 and proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("clid monitor: error: nothing received on /clid/estimator/model")
    # live mode: a first (waiting) snapshot, then Ctrl-C ends it with status 0, no traceback
    mon = subprocess.Popen(
        clid_cmd("monitor", "--period", "0.2"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert mon.stdout is not None
        first = mon.stdout.readline()
        assert first.startswith("clid monitor  /clid/estimator"), first
        mon.send_signal(signal.SIGINT)
        _, err = mon.communicate(timeout=20)
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.wait()
    assert mon.returncode == 0, err
    assert "Traceback" not in err
