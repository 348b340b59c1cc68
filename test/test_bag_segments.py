"""Recordings of a run whose controller switched (issue 13): every description kept, ``clid info``
lists the laws, ``clid identify --segment K [--samples N]`` identifies the samples of law K with
its controller — against the estimator core fed exactly those samples (an independent feed)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from clid_ros.bag.loopdata import LoopRecording, read_laws
from clid_ros.bag.writer import BagWriter
from clid_ros.core.estimators import Estimator, EstimatorConfig
from clid_ros.core.identification import IdentifyRequest, run_identification
from clid_ros.core.poly import RST
from clid_ros.wire import JointStateEncoder

from .bagdamage import encode_string, write_loop

T_NS = 1_000_000  # 1 kHz
T0 = 1_000_000_000
GAINS = (0.4, 0.25, 0.55)  # law k: u = g r - g y (R = T = [g], S = [1])
SWITCHES = (300, 600)  # the first sample of laws 1 and 2
SAMPLES = 800
LATE = 3  # a switch's description is recorded after this many samples of its law
CFG = EstimatorConfig("cloe", 1, 1, 0)


def stamp(k: int) -> int:
    return T0 + k * T_NS


def law_of(k: int) -> int:
    return sum(k >= s for s in SWITCHES)


def description(index: int) -> dict[str, Any]:
    g = GAINS[index]
    desc: dict[str, Any] = {
        "type": "rst", "rst": {"R": [g], "S": [1.0], "T": [g]}, "linear": True,
        "injection": "setpoint", "sample_time": T_NS / 1e9, "scenario": None,
        "model": {"na": 1, "nb": 1, "d": 0}, "switch_index": index,
        "switch_stamp": stamp(SWITCHES[index - 1]) if index else None,
    }  # fmt: skip
    return desc


def simulate_loop() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """y(t) = 0.8 y(t-1) + 0.5 u(t-1) + noise under the law in force at each sample."""
    y = np.zeros(SAMPLES)
    u = np.zeros(SAMPLES)
    r = np.zeros(SAMPLES)
    state, yk, u_prev = 0x1234, 0.0, 0.0
    for k in range(SAMPLES):
        state = (state * 1103515245 + 12345) % 2**31
        r[k] = 1.0 if (k // 7 + (state >> 16)) % 2 else -1.0
        yk = 0.8 * yk + 0.5 * u_prev + 0.05 * math.sin(0.37 * k * k)
        g = GAINS[law_of(k)]
        u[k] = u_prev = g * r[k] - g * yk
        y[k] = yk
    return y, u, r


Y, U, R = simulate_loop()


def write_switched(path: Path) -> Path:
    enc_y = JointStateEncoder(["y"])
    enc_u = JointStateEncoder(["u", "u_c", "r", "x"])
    desc_topic = "/clid/controller/description"
    with BagWriter(path, chunk_size=4096) as w:
        w.add_topic(desc_topic, "std_msgs/msg/String", [])
        w.add_topic("/clid/y", "sensor_msgs/msg/JointState", [])
        w.add_topic("/clid/u", "sensor_msgs/msg/JointState", [])
        w.write(desc_topic, encode_string(json.dumps(description(0))), 0, 0)
        for k in range(SAMPLES):
            s = stamp(k)
            w.write("/clid/y", enc_y.encode(s, [Y[k]]), s, s)
            w.write("/clid/u", enc_u.encode(s, [U[k], U[k], R[k], R[k]]), s + 1, s)
            for index, first in enumerate(SWITCHES, start=1):
                if k == first + LATE:  # recorded after some samples of its law
                    w.write(desc_topic, encode_string(json.dumps(description(index))), s + 2, s)
                if k == first + LATE + 1 and index == 1:  # a re-publication: ignored
                    w.write(desc_topic, encode_string(json.dumps(description(index))), s + 2, s)
    return path


@pytest.fixture(scope="module")
def switched(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_switched(tmp_path_factory.mktemp("seg") / "switched.mcap")


def bare_theta(index: int, lo: int, hi: int) -> np.ndarray:
    g = GAINS[index]
    est = Estimator(CFG, RST.of([g], [1.0], [g]))
    for k in range(lo, hi):
        est.update(float(Y[k]), float(R[k]), float(U[k]))
    return est.theta


def clid(*argv: str, ok: bool = True) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", *argv], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    if ok:
        assert proc.returncode == 0, proc.stderr
    return proc


def identify(path: Path, *flags: str) -> dict[str, Any]:
    out = clid("identify", str(path), "--algorithm", "cloe", *flags, "--json").stdout
    res: dict[str, Any] = json.loads(out)
    return res


def test_every_law_is_read_with_its_window(switched: Path) -> None:
    laws, problems = read_laws(switched)
    assert [law.index for law in laws] == [0, 1, 2] and problems == []
    assert [law.stamp for law in laws] == [None, stamp(300), stamp(600)]
    rec = LoopRecording(switched, segment=1)
    assert rec.window.start == stamp(300) and rec.window.stop == stamp(600)
    assert rec.rst is not None and rec.rst.R.tolist() == [GAINS[1]]


def test_info_lists_the_switches(switched: Path) -> None:
    d = json.loads(clid("info", str(switched), "--json").stdout)
    sw = d["loop"]["switches"]
    assert [(s["switch_index"], s["switch_stamp"], s["type"]) for s in sw] == [
        (0, None, "rst"), (1, stamp(300), "rst"), (2, stamp(600), "rst")]  # fmt: skip
    assert [(s["y_messages"], s["u_messages"], s["samples"]) for s in sw] == [
        (300, 300, 300), (300, 300, 300), (200, 200, 200)]  # fmt: skip
    text = clid("info", str(switched)).stdout
    assert "controller switches: 2" in text
    assert f"law 1   from {stamp(300)} ns" in text


@pytest.mark.parametrize(("segment", "samples", "lo", "hi"),
                         [(1, None, 300, 600), (1, 100, 300, 400), (2, None, 600, 800),
                          (0, None, 0, 300), (0, 50, 0, 50)])  # fmt: skip
def test_identify_segment_is_the_core_on_exactly_its_samples(
    switched: Path, segment: int, samples: int | None, lo: int, hi: int
) -> None:
    flags = ["--segment", str(segment)] if segment else []  # 0: the default
    if samples is not None:
        flags += ["--samples", str(samples)]
    res = identify(switched, *flags)
    assert res["samples"] == hi - lo
    assert res["switch_index"] == segment
    assert res["switch_stamp"] == (stamp(SWITCHES[segment - 1]) if segment else None)
    assert res["controller"]["R"] == [GAINS[segment]]
    # bit for bit: the same kernel on the same samples (JSON floats round-trip exactly)
    assert np.array_equal(res["theta"], bare_theta(segment, lo, hi))


def test_one_law_recording_is_identified_as_before(tmp_path: Path) -> None:
    """No switch: --segment 0 (the default) reads as without segments, bit for bit, and the
    JSON is what it was (no switch fields: the recording has one law)."""
    bag = write_loop(tmp_path / "one.mcap")
    res = identify(bag)
    req = IdentifyRequest(config=CFG, controller=LoopRecording(bag).rst, injection="setpoint")
    _, _, ref = run_identification(LoopRecording(bag), req)
    assert res["theta"] == ref["theta"] and res["samples"] == ref["samples"] == 400
    assert "switch_index" not in res and "switch_stamp" not in res
    assert "window" not in res["recording"]
    assert identify(bag, "--segment", "0") == res


@pytest.mark.parametrize(("argv", "word"), [
    (["--segment", "7"], "no controller law with switch_index 7"),
    (["--segment", "-1"], "--segment"),
    (["--samples", "x"], "--samples"),
    (["--samples", "10", "--sweep", "na=1:2"], "--samples is not for --sweep"),
])  # fmt: skip
def test_bad_segment_flags_are_one_line_errors(switched: Path, argv: list[str], word: str) -> None:
    proc = clid("identify", str(switched), *argv, ok=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and word in lines[0], proc.stderr


def test_segment_of_a_csv_is_a_one_line_error(tmp_path: Path) -> None:
    csv = tmp_path / "a.csv"
    clid("simulate", "--scenario", "simubf", "--samples", "50", "--out", str(csv))
    proc = clid("identify", str(csv), "--scenario", "simubf", "--segment", "1", ok=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and "MCAP" in lines[0], proc.stderr


def test_a_segment_is_read_as_a_stream(switched: Path) -> None:
    """The window is applied batch by batch: no batch exceeds batch_messages, nothing of the
    file is kept but the laws (memory does not grow with the recording)."""
    rec = LoopRecording(switched, segment=1, batch_messages=64)
    sizes = [len(b) for b in rec.batches()]
    assert max(sizes) <= 64 and sum(sizes) == 2 * 300
    assert all(b.stamps.min() >= stamp(300) and b.stamps.max() < stamp(600)
               for b in rec.batches())  # fmt: skip
    assert len(rec.laws) == 3
