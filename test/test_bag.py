"""MCAP recording and replay: real recordings of real runs, read back by independent readers."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory
from numpy.testing import assert_allclose
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from clid_ros.bag.loopdata import load_recording
from clid_ros.bag.msgdefs import schema_text
from clid_ros.bag.writer import BagWriter
from clid_ros.core.closedloop import simulate
from clid_ros.core.scenarios import build
from clid_ros.launcher import Launcher, make_plan
from clid_ros.nodes import common as c
from clid_ros.wire import JointStateDecoder, decode_string

from .rosutil import clid_here, isolated_ros, probe
from .test_nodes import launch_args

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parent.parent
BAGS = REPO / "bags"
SHIPPED = sorted(BAGS.glob("*.mcap"))


@pytest.fixture(scope="module", autouse=True)
def ros_isolation() -> Iterator[None]:
    with isolated_ros():
        yield


def clid(*args: str, check: bool = True, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    proc = subprocess.run([sys.executable, "-m", "clid_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip
    if check and proc.returncode != 0:
        raise AssertionError(f"clid {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A lock-step SIMUBF run recorded to MCAP, with its live result."""
    d = tmp_path_factory.mktemp("rec")
    bag = d / "run.mcap"
    out = clid("launch", "--scenario", "simubf", "--seed", "3", "--algorithm", "afcloe",
               "--record", str(bag), "--json", "--quiet", "--log-dir", str(d))  # fmt: skip
    return bag, json.loads(out.stdout)


def rosbags_messages(path: Path) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    with AnyReader([path]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            assert type(msg).__name__.split("__")[-1] == conn.msgtype.split("/")[-1]
            out.setdefault(conn.topic, []).append(msg)
    return out


def mcap_ros2_count(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    return counts


def test_recording_is_complete_and_lossless(recorded: tuple[Path, dict[str, Any]]) -> None:
    bag, live = recorded
    msgs = rosbags_messages(bag)
    for topic in ("/clid/y", "/clid/u", "/clid/excitation", "/clid/estimator/model",
                  "/clid/estimator/theta", "/clid/estimator/prediction"):  # fmt: skip
        assert len(msgs[topic]) == 1024, topic
    assert len(msgs["/clid/controller/description"]) == 1
    assert len(msgs["/clid/estimator/result"]) == 1
    assert json.loads(msgs["/clid/estimator/result"][0].data)["theta"] == live["theta"]
    assert msgs["/diagnostics"], "no diagnostics recorded"
    # the independent mcap-ros2-support decoder reads exactly the same
    assert mcap_ros2_count(bag) == {k: len(v) for k, v in msgs.items()}


@pytest.mark.parametrize("bag", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_bags_read_by_independent_readers(bag: Path) -> None:
    msgs = rosbags_messages(bag)
    assert len(msgs["/clid/y"]) == len(msgs["/clid/u"]) > 100
    assert mcap_ros2_count(bag) == {k: len(v) for k, v in msgs.items()}


def test_rosbag2_layout(recorded: tuple[Path, dict[str, Any]]) -> None:
    bag, _ = recorded
    with open(bag, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        metas = list(reader.iter_metadata())
        assert header.profile == "ros2"
        assert summary is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        js = schemas["sensor_msgs/msg/JointState"]
        assert js.encoding == "ros2msg"
        text = js.data.decode()
        assert "MSG: std_msgs/Header" in text and "MSG: builtin_interfaces/Time" in text
        assert "float64[] position" in text
        chans = {ch.topic: ch for ch in summary.channels.values()}
        for ch in chans.values():
            assert ch.message_encoding == "cdr"
            qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert qos and qos[0]["reliability"] == "reliable", ch.topic
            assert ch.metadata.get("topic_type_hash", "").startswith("RIHS01_")
        desc_qos = yaml.safe_load(chans["/clid/controller/description"]
                                  .metadata["offered_qos_profiles"])  # fmt: skip
        assert desc_qos[0]["durability"] == "transient_local"
        y_qos = yaml.safe_load(chans["/clid/y"].metadata["offered_qos_profiles"])
        # (DDS discovery carries no history depth: offered profiles show depth 0, as in rosbag2)
        assert y_qos[0]["durability"] == "volatile" and y_qos[0]["liveliness"] == "automatic"
        rosbag2 = [m for m in metas if m.name == "rosbag2"]
        assert len(rosbag2) == 1
        info = yaml.safe_load(rosbag2[0].metadata["serialized_metadata"])
        bag_info = info["rosbag2_bagfile_information"]
        topics = {t["topic_metadata"]["name"]: t["message_count"]
                  for t in bag_info["topics_with_message_count"]}  # fmt: skip
        assert topics["/clid/y"] == 1024
        assert info["rosbag2_bagfile_information"]["storage_identifier"] == "mcap"
        # log_time = receive time (wall clock); publish_time = the sample's stamp (k·T)
        for _, _ch, msg in reader.iter_messages(topics=["/clid/y"]):
            stamp, *_ = JointStateDecoder().decode(msg.data)
            assert msg.publish_time == stamp
            assert msg.log_time > 1_600_000_000 * 10**9
        assert stamp == 1023 * 10**9


def test_identify_recording_equals_live_and_simulation(
    recorded: tuple[Path, dict[str, Any]],
) -> None:
    bag, live = recorded
    res = json.loads(clid_here("identify", str(bag), "--json").stdout)
    assert res["algorithm"] == "afcloe" and res["samples"] == 1024
    assert_allclose(res["theta"], live["theta"], rtol=0, atol=1e-12)
    assert res["validation"]["verdicts"] == live["validation"]["verdicts"]
    # the recorded signals are exactly those of `clid simulate` with the same seed
    data, rst, meta = load_recording(bag)
    ref = simulate(build("simubf", seed=3))
    for name in ("y", "u", "r"):
        assert np.array_equal(getattr(data, name), getattr(ref, name)), name
    assert rst is not None and meta["scenario"] == "simubf" and meta["recording_complete"]
    # other algorithms, orders and forgetting, re-identified offline from the same file
    res = json.loads(clid_here("identify", str(bag), "--algorithm", "xcloe", "--lam1", "0.95",
                          "--lam0", "0.995", "--json").stdout)  # fmt: skip
    assert res["algorithm"] == "xcloe" and "C" in res


def start_estimator(log: Path) -> subprocess.Popen[bytes]:
    """The live estimator of the replay tests (CLOE, 1024 samples, no periodic validation)."""
    with log.open("wb") as fh:
        return subprocess.Popen(
            [sys.executable, "-m", "clid_ros.nodes.run", "estimator", "--ros-args", "-p",
             "scenario:=simubf", "-p", "algorithm:=cloe", "-p", "samples:=1024",
             "-p", "validate_every:=0"],
            stdout=fh, stderr=subprocess.STDOUT,
        )  # fmt: skip


def stop_estimator(est: subprocess.Popen[bytes]) -> None:
    est.send_signal(signal.SIGCONT)  # (a no-op unless a test stalled it)
    est.send_signal(signal.SIGINT)
    est.wait(timeout=20)


def live_result(pr: Any, log: Path, replay_stderr: str) -> dict[str, Any]:
    """The estimator's result. ``clid replay`` returns once every subscriber acknowledged every
    message, so the estimator holds all of them: the bound only keeps a failure from hanging."""
    try:
        pr.wait_for(lambda: bool(pr.got(c.TOPIC_RESULT)), 60, "the live estimator's result")
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n-- replay:\n{replay_stderr}\n-- estimator:\n"
                             f"{log.read_text()}") from None  # fmt: skip
    return pr.json_results(c.TOPIC_RESULT)[-1]


def test_replay_into_live_estimator_equals_file(
    recorded: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    bag, _ = recorded
    ref = json.loads(clid_here("identify", str(bag), "--algorithm", "cloe", "--json").stdout)
    log = tmp_path / "est.log"
    est = start_estimator(log)
    try:
        with probe() as pr:
            pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
            rep = clid("replay", str(bag), "--rate", "0")
            assert "replay complete: 3073 messages" in rep.stderr
            live = live_result(pr, log, rep.stderr)
    finally:
        stop_estimator(est)
    assert live["samples"] == 1024
    assert live["alignment"]["lost"] == 0 and live["alignment"]["gap_samples"] == 0
    assert_allclose(live["theta"], ref["theta"], rtol=0, atol=1e-12)


def test_replay_completes_only_once_a_stalled_subscriber_has_everything(
    recorded: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    """A subscriber stalled during a ``--rate 0`` flood (SIGSTOP at the first sample out: the
    CPU-starved estimator of a loaded machine, made certain) misses most of the flood; it gets
    the rest from the DDS repair, which needs the player alive. The player waits for every
    subscriber's acknowledgement and says so (the "waiting for the subscribers" line, at 5 s):
    only then is the estimator resumed, and it reaches the file's estimate. (The player of
    738edca gave up after 5 s per topic and exited with "replay complete": the estimator stayed
    short of its 1024 samples, "no live result within 60 s".)"""
    bag, _ = recorded
    ref = json.loads(clid_here("identify", str(bag), "--algorithm", "cloe", "--json").stdout)
    log = tmp_path / "est.log"
    est = start_estimator(log)
    stalled: list[bool] = []

    def stall(_msg: Any) -> None:  # (the probe's thread: at once, not at the next poll)
        if not stalled:
            est.send_signal(signal.SIGSTOP)
            stalled.append(True)

    lines: list[str] = []
    try:
        with probe() as pr:
            pr.node.create_subscription(JointState, c.TOPIC_Y, stall, c.LOOP_QOS, raw=True)
            pr.subscribe(String, c.TOPIC_RESULT, c.LATCHED_QOS)
            rep = subprocess.Popen([sys.executable, "-m", "clid_ros.cli", "replay", str(bag),
                                    "--rate", "0"], stderr=subprocess.PIPE, text=True)  # fmt: skip
            assert rep.stderr is not None
            reader = threading.Thread(target=lambda: lines.extend(rep.stderr or ()), daemon=True)
            reader.start()
            try:
                pr.wait_for(lambda: rep.poll() is not None
                            or any("waiting for the subscribers" in x for x in lines),
                            120, "the player to wait for the stalled estimator")  # fmt: skip
            finally:
                est.send_signal(signal.SIGCONT)
            rep.wait(timeout=180)
            reader.join(timeout=10)
            err = "".join(lines)
            assert stalled and rep.returncode == 0, err
            assert "replay complete: 3073 messages" in err
            live = live_result(pr, log, err)
    finally:
        stop_estimator(est)
    assert live["samples"] == 1024
    assert live["alignment"]["lost"] == 0 and live["alignment"]["gap_samples"] == 0
    assert_allclose(live["theta"], ref["theta"], rtol=0, atol=1e-12)


def test_replay_remap_and_timing(recorded: tuple[Path, dict[str, Any]]) -> None:
    bag, _ = recorded
    with probe() as pr:
        pr.subscribe(JointState, "/replayed/y", c.LOOP_QOS)
        t0 = time.monotonic()
        clid("replay", str(bag), "--rate", "5", "--topics", "/clid/y", "--remap",
             "/clid/y:=/replayed/y")  # fmt: skip
        pr.wait_for(lambda: len(pr.got("/replayed/y")) == 1024, 20, "1024 replayed samples")
        elapsed = time.monotonic() - t0
    # the recording spans its run's wall time; at rate 5 the replay takes a fifth of it
    data = load_recording(bag)[0]
    assert len(data) == 1024
    assert elapsed > 0.1


def test_sigkill_recorder_loses_at_most_one_second(tmp_path: Path) -> None:
    """Realtime loop at 10 Hz, recorder killed mid-run: recovered data ≥ published − 1 s."""
    bag = tmp_path / "killed.mcap"
    args = launch_args("--scenario", "fopdt_mpc", "--realtime", "--samples", "400",
                       "--record", str(bag))  # fmt: skip
    plan = make_plan(args, recorder=True)
    with probe() as pr:
        pr.subscribe(JointState, c.TOPIC_Y, c.LOOP_QOS)
        launcher = Launcher(plan, log_dir=tmp_path)
        launcher.start()
        try:
            pr.wait_for(lambda: len(pr.got(c.TOPIC_Y)) >= 45, 60, "4.5 s of samples")
            rec = next(ch for ch in launcher.children if ch.name == "recorder")
            published = len(pr.got(c.TOPIC_Y))
            os.kill(rec.proc.pid, signal.SIGKILL)
            rec.proc.wait(timeout=10)
        finally:
            launcher.stop()
    info = clid_here("info", str(bag), "--json")
    d = json.loads(info.stdout)
    assert not d["complete"] and "INCOMPLETE" in d["status"]
    recovered_y = d["topics"]["/clid/y"]["messages"]
    assert recovered_y >= published - 10, (recovered_y, published)  # ≤ 1 s at 10 Hz
    res = clid_here("identify", str(bag), "--json")
    assert "INCOMPLETE" in res.stderr and "recovered" in res.stderr
    assert json.loads(res.stdout)["samples"] >= recovered_y - 2


def chunk_ends_and_counts(path: Path) -> tuple[list[tuple[int, int]], int]:
    """``[(end offset, messages)]`` of every chunk, and where the data section ends, from the
    mcap library alone (summary chunk indexes + its own chunk parser): the reference for what a
    cut file must still yield."""
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    ends = [ci.chunk_start_offset + ci.chunk_length for ci in summary.chunk_indexes]
    counts = []
    with open(path, "rb") as fh:
        for rec in StreamReader(fh, emit_chunks=True).records:
            if isinstance(rec, Chunk):
                counts.append(sum(1 for r in breakup_chunk(rec) if type(r).__name__ == "Message"))
            elif isinstance(rec, DataEnd):
                break
    assert len(ends) == len(counts) and ends == sorted(ends)
    return list(zip(ends, counts, strict=True)), ends[-1]


def test_truncated_files_recover_every_complete_chunk(
    recorded: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    bag, _ = recorded
    blob = bag.read_bytes()
    size = len(blob)
    chunks, _ = chunk_ends_and_counts(bag)
    total = json.loads(clid_here("info", str(bag), "--json").stdout)["messages"]
    assert sum(n for _, n in chunks) == total  # every message is in a chunk
    cuts = [max(9, int(size * f)) for f in (0.0005, 0.1, 0.33, 0.5, 0.77, 0.95, 0.999)]
    cuts += [end for end, _ in chunks[:3]] + [end - 1 for end, _ in chunks[:3]]
    for pos in sorted(set(cuts)):
        cut = tmp_path / f"cut{pos}.mcap"
        cut.write_bytes(blob[:pos])
        info = clid_here("info", str(cut), "--json", check=False)
        assert info.returncode == 0, info.stderr
        assert "Traceback" not in info.stderr
        d = json.loads(info.stdout)
        assert not d["complete"]
        # exactly the messages of the chunks that end before the cut
        assert d["messages"] == sum(n for end, n in chunks if end <= pos), pos
        ident = clid_here("identify", str(cut), "--json", check=False)
        assert "Traceback" not in ident.stderr
        paired = (d.get("loop") or {}).get("samples", 0)
        if ident.returncode == 0:  # a warning (incomplete) on stderr, the result on stdout
            assert paired >= 10 and json.loads(ident.stdout)["samples"] == paired
        else:  # too short to identify or validate: one line
            assert paired < 30, (pos, paired, ident.stderr)
            assert ident.returncode == 2 and len(ident.stderr.strip().splitlines()) == 1


def _write_bag(path: Path, topics: list[tuple[str, str]]) -> None:
    with BagWriter(path) as w:
        for name, type_name in topics:
            w.add_topic(name, type_name, [])
            w.write(name, b"\x00\x01\x00\x00" + bytes(32), 1, 1)


def test_bad_recordings_give_one_line_errors(tmp_path: Path) -> None:
    text = tmp_path / "notes.mcap"
    text.write_text("hello")
    no_loop = tmp_path / "no_loop.mcap"
    _write_bag(no_loop, [("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")])
    foreign = tmp_path / "json.mcap"
    with open(foreign, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema(name="Thing", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic="/clid/y", message_encoding="json", schema_id=sid)
        w.add_message(channel_id=cid, log_time=1, data=b"{}", publish_time=1)
        w.finish()
    cases = [
        (tmp_path / "missing.mcap", "no such file"),
        (text, "not an MCAP file"),
        (no_loop, "has no /clid/y and no /clid/u topic"),
        (foreign, "this reader knows ROS 2 recordings (ros2msg / cdr) only"),
    ]
    for path, message in cases:
        for cmd in (["identify", str(path), "--scenario", "simubf"], ["info", str(path)]):
            proc = clid(*cmd, check=False)
            if cmd[0] == "info" and path == no_loop:
                assert proc.returncode == 0 and "loop data: none" in proc.stdout
                continue
            assert proc.returncode == 2, (cmd, proc.stdout, proc.stderr)
            assert message in proc.stderr, (cmd, proc.stderr)
            assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr


def test_cdr_decoder_matches_mcap_ros2(recorded: tuple[Path, dict[str, Any]]) -> None:
    bag, _ = recorded
    with open(bag, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        n = 0
        decoder = JointStateDecoder()
        wanted = ["/clid/u", "/clid/estimator/model", "/clid/controller/description"]
        for _, ch, msg, dec in reader.iter_decoded_messages(topics=wanted):
            if ch.topic == "/clid/controller/description":
                assert decode_string(msg.data) == dec.data
                continue
            stamp, names, pos, vel = decoder.decode_with_velocity(msg.data)
            assert stamp == dec.header.stamp.sec * 10**9 + dec.header.stamp.nanosec
            assert list(names) == list(dec.name)
            assert decoder.decode(msg.data) == (stamp, names, pos)
            assert np.array_equal(pos, np.asarray(dec.position), equal_nan=True)
            assert np.array_equal(vel, np.asarray(dec.velocity), equal_nan=True)
            n += 1
        assert n == 2048


def test_schema_text_of_every_recorded_type() -> None:
    for t in ("sensor_msgs/msg/JointState", "std_msgs/msg/String",
              "std_msgs/msg/Float64MultiArray", "diagnostic_msgs/msg/DiagnosticArray"):  # fmt: skip
        text = schema_text(t)
        assert text.endswith("\n")
        deps = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]
        assert len(deps) == len(set(deps)), t
    diag = schema_text("diagnostic_msgs/msg/DiagnosticArray")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "diagnostic_msgs/DiagnosticStatus",
                "diagnostic_msgs/KeyValue"):  # fmt: skip
        assert f"MSG: {dep}" in diag
    fma = schema_text("std_msgs/msg/Float64MultiArray")
    assert "MSG: std_msgs/MultiArrayLayout" in fma and "MSG: std_msgs/MultiArrayDimension" in fma


@pytest.mark.parametrize("bag", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_bags_reproduce_their_recorded_results(bag: Path) -> None:
    """bags/<name>.result.json holds `clid launch --json` of the run that made the bag."""
    expected = json.loads(bag.with_suffix(".result.json").read_text())
    res = json.loads(clid_here("identify", str(bag), "--algorithm", expected["algorithm"],
                          "--json").stdout)  # fmt: skip
    assert res["samples"] == expected["samples"]
    assert_allclose(res["theta"], expected["theta"], rtol=0, atol=1e-12)
    assert res["validation"]["verdicts"] == expected["validation"]["verdicts"]
    assert all(math.isfinite(x) for x in res["theta"])
