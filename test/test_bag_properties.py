"""Properties of the recording path under damage (hypothesis): an MCAP file cut at any byte, or
with any byte changed, into ``clid info`` and ``clid identify`` (the CLI's main, in process).

The property: no traceback, no hang (pytest-timeout), and either a one-line error naming the
file, or a warning naming the file and what is wrong with it (before the estimate), or an
estimate bit-identical to the sound file's (a changed byte the reader never uses: padding, the
message indexes, a CRC field) — never a different estimate without a warning."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.cli import main

from .bagdamage import chunk_spans, write_loop

pytestmark = [pytest.mark.property, pytest.mark.timeout(300)]

SAMPLES = 200


def run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


class Sound:
    """The sound recording, its bytes and its ``clid identify --json`` result."""

    def __init__(self, path: Path, data: bytes, result: dict[str, object]) -> None:
        self.path, self.data, self.result = path, data, result

    def __repr__(self) -> str:  # hypothesis prints it with a failing example
        return f"Sound({self.path.name}, {len(self.data)} bytes)"


@pytest.fixture(scope="module")
def sound(tmp_path_factory: pytest.TempPathFactory) -> Sound:
    path = write_loop(tmp_path_factory.mktemp("prop") / "sound.mcap", SAMPLES, chunk_size=2048)
    code, out, err = run("identify", str(path), "--json", "--compact")
    assert code == 0 and err == ""
    return Sound(path, path.read_bytes(), json.loads(out))


def check(path: Path, sound: dict[str, object]) -> None:
    """The property for one damaged file."""
    name = str(path)
    code, out, err = run("info", name, "--json")
    if code != 0:
        assert err.count("\n") == 1 and err.startswith(f"clid info: error: {name}"), err
    else:
        info = json.loads(out)
        assert info["complete"] or not info["status"].startswith("complete")
    code, out, err = run("identify", name, "--json", "--compact")
    if code != 0:
        assert err.count("\n") == 1 and err.startswith("clid identify: error: "), err
        assert name in err or "controller" in err or "sample" in err, err
        return
    res = json.loads(out)
    if err:  # a warning: it names the file and says what is wrong
        assert err.startswith(f"clid identify: warning: {name}: "), err
        assert not res["recording"]["recording_complete"]
        return
    assert res["recording"]["recording_complete"], res["recording"]
    for key in ("theta", "A", "B", "samples"):
        assert res[key] == sound[key], (key, res[key], sound[key])


@given(frac=st.floats(0.0, 1.0))
def test_a_cut_recording_is_reported_or_identified_the_same(
    sound: Sound, tmp_path_factory: pytest.TempPathFactory,
    frac: float,
) -> None:  # fmt: skip
    data, result = sound.data, sound.result
    at = int(frac * len(data))
    bad = tmp_path_factory.getbasetemp() / "cut.mcap"
    bad.write_bytes(data[:at])
    check(bad, result)


@given(data=st.data())
def test_a_changed_byte_is_reported_or_harmless(
    sound: Sound, tmp_path_factory: pytest.TempPathFactory,
    data: st.DataObject,
) -> None:  # fmt: skip
    blob0, result = sound.data, sound.result
    starts = [a for a, _ in chunk_spans(sound.path)]
    # anywhere, or in the first 48 bytes of a chunk record (opcode, length, times, sizes)
    anywhere = st.integers(0, len(blob0) - 1)
    head = st.sampled_from(starts).flatmap(lambda a: st.integers(a, a + 47))
    at = data.draw(st.one_of(anywhere, head), label="byte")
    xor = data.draw(st.integers(1, 255), label="xor")
    blob = bytearray(blob0)
    blob[at] ^= xor
    bad = tmp_path_factory.getbasetemp() / "flip.mcap"
    bad.write_bytes(bytes(blob))
    check(bad, result)
