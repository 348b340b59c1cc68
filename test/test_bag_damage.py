"""Damaged recordings say so before any estimate: chunks missing, unreadable or out of order
(chunk indexes, statistics, message sequence numbers and log times cross-checked), in
``clid info`` (status, ``damage`` in ``--json``), ``clid identify`` (a warning on stderr naming
the damage before the estimate; ``recording.damage`` in ``--json``) and ``clid report``.

The damaged files are made here from a small recording of the suite's writer (small chunks): a
chunk dropped, its opcode byte changed, two chunks swapped, at the offsets of the summary's
chunk indexes; and the same with the file cut (no summary: the sequence numbers tell)."""

from __future__ import annotations

import contextlib
import io
import json
from collections.abc import Callable
from pathlib import Path

import pytest

from clid_ros.bag.loopdata import load_recording
from clid_ros.bag.reader import ReadReport, iter_raw
from clid_ros.cli import main

from .bagdamage import chunk_spans, drop_chunk, flip_opcode, swap_chunks, write_loop


def run(*argv: str) -> tuple[int, str, str]:
    """``(exit code, stdout, stderr)`` of ``clid ARGV`` in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def sound(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_loop(tmp_path_factory.mktemp("damage") / "sound.mcap")


def report_of(path: Path) -> ReadReport:
    rep = ReadReport(path=path, size=0)
    for _ in iter_raw(path, report=rep):
        pass
    return rep


def cut(src: Path, dst: Path, frac: float = 0.8) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * frac)])
    return dst


def test_the_sound_recording_has_no_damage(sound: Path) -> None:
    rep = report_of(sound)
    assert rep.complete and rep.damage == []
    assert rep.chunks == len(chunk_spans(sound)) > 10
    code, out, err = run("info", str(sound), "--json")
    assert code == 0 and json.loads(out)["damage"] is None and json.loads(out)["complete"]
    code, out, err = run("identify", str(sound), "--json")
    assert code == 0 and err == "" and json.loads(out)["recording"]["damage"] is None


DAMAGES: dict[str, tuple[Callable[[Path, Path, int], Path], str]] = {
    # name: (how, what the status says of chunk 4)
    "dropped": (drop_chunk, "chunk 4 of {n} missing (byte {at}, log time 1.039–1.058 s; "
                "messages 19 on /clid/y, 20 on /clid/u)"),
    "opcode": (flip_opcode, "chunk 4 of {n} unreadable (a record of"),
    "swapped": (swap_chunks, "chunk 4 of {n} (log time 1.039–1.058 s) comes after chunk 5 in "
                "the file (out of order)"),
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(DAMAGES))
def test_a_damaged_chunk_is_named_by_info_and_identify(
    sound: Path, tmp_path: Path, kind: str
) -> None:
    how, text = DAMAGES[kind]
    spans = chunk_spans(sound)
    bad = how(sound, tmp_path / f"{kind}.mcap", 3)
    expect = text.format(n=len(spans), at=spans[3][0])
    code, out, _ = run("info", str(bad))
    status = next(line for line in out.splitlines() if line.startswith("status:"))
    assert code == 0 and status.startswith("status:    damaged: ") and expect in status
    code, out, _ = run("info", str(bad), "--json")
    info = json.loads(out)
    assert not info["complete"] and any(expect in d for d in info["damage"])
    code, out, err = run("identify", str(bad))
    assert code == 0
    warn = err.splitlines()[0]
    assert warn.startswith(f"clid identify: warning: {bad}: damaged: ") and expect in warn
    code, out, err = run("identify", str(bad), "--json")
    rec = json.loads(out)["recording"]
    assert not rec["recording_complete"] and any(expect in d for d in rec["damage"])


@pytest.mark.parametrize("kind", ["dropped", "swapped"])
def test_a_cut_file_without_summary_still_shows_chunks_missing_or_out_of_order(
    sound: Path, tmp_path: Path, kind: str
) -> None:
    how, _ = DAMAGES[kind]
    bad = cut(how(sound, tmp_path / f"{kind}.mcap", 3), tmp_path / f"{kind}_cut.mcap")
    rep = report_of(bad)
    # the writer numbers messages 0, 1, 2 … across channels: chunk 4 held 80–118
    want = ("messages 80–118 (by sequence number) missing" if kind == "dropped"
            else "holds messages 80–118, after 157 (out of order)")  # fmt: skip
    assert any(want in d for d in rep.damage), rep.damage
    code, _, err = run("identify", str(bad))
    assert code == 0 and want in err.splitlines()[0]


def test_a_chunk_failing_its_crc_is_skipped_and_named(sound: Path, tmp_path: Path) -> None:
    data = bytearray(sound.read_bytes())
    spans = chunk_spans(sound)
    a, b = spans[5]
    data[(a + b) // 2] ^= 0xFF
    bad = tmp_path / "crc.mcap"
    bad.write_bytes(bytes(data))
    rep = report_of(bad)
    assert any(d.startswith(f"chunk 6 of {len(spans)} unreadable (its data are damaged")
               for d in rep.damage), rep.damage  # fmt: skip
    # the chunks after it are read: all but chunk 6's messages
    assert rep.messages == report_of(sound).messages - 39


@pytest.mark.parametrize("damage", ["crc", "dropped", "opcode"])
def test_report_on_a_damaged_first_chunk_says_damaged_not_no_topic(
    sound: Path, tmp_path: Path, damage: str
) -> None:
    bad = tmp_path / f"first_{damage}.mcap"
    if damage == "crc":
        data = bytearray(sound.read_bytes())
        a, b = chunk_spans(sound)[0]
        data[(a + b) // 2] ^= 0xFF
        bad.write_bytes(bytes(data))
    else:
        DAMAGES[damage][0](sound, bad, 0)
    code, _, err = run("report", str(bad), "--out", str(tmp_path / "rep"))
    assert code != 0
    assert err.count("\n") == 1 and "no /clid/y" not in err
    assert err.startswith(f"clid report: error: {bad}: the recording is damaged: chunk 1 of ")
    assert "controller description was not read" in err
    with pytest.raises(Exception, match="damaged: chunk 1 of"):
        load_recording(bad)


def test_a_cut_file_that_lost_its_channel_records_says_damaged(sound: Path, tmp_path: Path) -> None:
    bad = cut(drop_chunk(sound, tmp_path / "first.mcap", 0), tmp_path / "first_cut.mcap", 0.75)
    code, _, err = run("report", str(bad), "--out", str(tmp_path / "rep"))
    assert code != 0 and err.count("\n") == 1
    assert err.startswith(f"clid report: error: {bad}: the recording is damaged: a message on "
                          "channel 2 (chunk ending at byte ")  # fmt: skip
