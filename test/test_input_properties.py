"""Property tests of the node inputs that need no DDS (issue 11, item 6): the bytes on the loop
topics into the one JointState decoder, controller descriptions into the one validation
function, and the node's log rate limiter. The property: a result or the module's one-line
error (WireError, DataError), never another exception; the decoder's fast path agrees with
its field-by-field path."""

from __future__ import annotations

import json
import math
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros import wire
from clid_ros.core.description import (
    MAX_DEPTH,
    ControllerDescription,
    nesting_depth,
    parse_description,
)
from clid_ros.core.errors import DataError

GOOD = wire.JointStateEncoder(["u", "u_c", "r", "x", "y"]).encode(12 * 10**9, [1, 2, 3, 4, 5.5])
GOOD_DESC: dict[str, Any] = {
    "type": "rst", "rst": {"R": [0.8659, -1.2763, 0.5204], "S": [1.0, -0.6283, -0.3717],
                           "T": [0.11]},
    "linear": True, "injection": "setpoint", "sample_time": 1.0,
}  # fmt: skip


def decode_or_error(dec: wire.JointStateDecoder, data: bytes) -> Any:
    """The decoded ``(stamp, names, positions)``, or ``"WireError"``."""
    try:
        stamp, names, pos = dec.decode(data)
    except wire.WireError as exc:
        assert "\n" not in str(exc)
        return "WireError"
    assert isinstance(stamp, int) and all(isinstance(n, str) for n in names)
    assert all(isinstance(v, float) for v in pos)
    return stamp, names, pos


def warm() -> wire.JointStateDecoder:
    """A decoder that has seen the loop layout (its fast path is armed for it)."""
    dec = wire.JointStateDecoder()
    dec.decode(GOOD)
    return dec


@pytest.mark.property
@given(st.binary(max_size=300))
def test_random_bytes_decode_or_wire_error(data: bytes) -> None:
    assert decode_or_error(wire.JointStateDecoder(), data) == decode_or_error(warm(), data)


@pytest.mark.property
@given(st.integers(0, len(GOOD) - 1))
def test_truncated_message_is_refused_or_complete(n: int) -> None:
    """A prefix decodes to the whole message's values (only the trailing velocity/effort
    counts, which decode does not read, were cut) or is refused."""
    got = decode_or_error(wire.JointStateDecoder(), GOOD[:n])
    assert got == "WireError" or got == wire.JointStateDecoder().decode(GOOD)
    assert decode_or_error(warm(), GOOD[:n]) == got


@pytest.mark.property
@given(st.lists(st.tuples(st.integers(0, len(GOOD) - 1), st.integers(0, 255)), min_size=1,
                max_size=6))  # fmt: skip
def test_flipped_bytes_fast_path_equals_field_by_field(flips: list[tuple[int, int]]) -> None:
    data = bytearray(GOOD)
    for i, b in flips:
        data[i] = b
    assert decode_or_error(warm(), bytes(data)) == decode_or_error(
        wire.JointStateDecoder(), bytes(data)
    )


# -- controller descriptions --------------------------------------------------------------------

JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=4),
    max_leaves=20,
)  # fmt: skip
FIELDS = st.sampled_from(["rst", "injection", "sample_time", "linear", "type", "switch_stamp",
                          "switch_index"])  # fmt: skip
RST_KEYS = st.sampled_from(["R", "S", "T"])


def parse_or_error(text: str | bytes) -> ControllerDescription | None:
    try:
        return parse_description(text)
    except DataError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 300, str(exc)
        return None


@pytest.mark.property
@given(st.text(max_size=200) | st.binary(max_size=200))
def test_any_text_is_a_description_or_one_data_error(text: str | bytes) -> None:
    parse_or_error(text)


@pytest.mark.property
@given(FIELDS, JSON)
def test_a_field_replaced_by_any_json_is_checked(name: str, value: Any) -> None:
    """The good description with one field replaced: accepted only with a usable value."""
    desc = parse_or_error(json.dumps({**GOOD_DESC, name: value}))
    if desc is None:
        return
    assert desc.injection in ("setpoint", "actuator")
    assert desc.sample_time is not None and 1e-6 <= desc.sample_time <= 1e6
    assert desc.rst is not None and desc.rst.S[0] != 0.0
    assert isinstance(desc.linear, bool)
    for got in (desc.switch_stamp, desc.switch_index):
        assert got is None or (type(got) is int and 0 <= got < 2**63)


@pytest.mark.parametrize(("fields", "stamp", "index"), [
    ({}, None, 0),  # the initial law: neither field
    ({"switch_stamp": None, "switch_index": 0}, None, 0),
    ({"switch_stamp": 618 * 10**9, "switch_index": 1}, 618 * 10**9, 1),
    ({"switch_stamp": 0, "switch_index": 2**40}, 0, 2**40),  # core.switches.MAX_INDEX
])  # fmt: skip
def test_switch_fields_accepted(fields: dict[str, Any], stamp: int | None, index: int) -> None:
    desc = parse_description(json.dumps({**GOOD_DESC, **fields}))
    assert (desc.switch_stamp, desc.switch_index) == (stamp, index)


@pytest.mark.parametrize(("name", "value"), [
    ("switch_stamp", -1), ("switch_stamp", 1.5), ("switch_stamp", 1e9), ("switch_stamp", True),
    ("switch_stamp", "12"), ("switch_index", -3), ("switch_index", 2**63), ("switch_index", [1]),
])  # fmt: skip
def test_switch_fields_refused_with_one_line(name: str, value: Any) -> None:
    with pytest.raises(DataError) as err:
        parse_description(json.dumps({**GOOD_DESC, name: value}))
    text = str(err.value)
    assert "\n" not in text and text.startswith(f"controller description: {name} must be")


@pytest.mark.property
@given(RST_KEYS, JSON)
def test_a_polynomial_replaced_by_any_json_is_checked(key: str, value: Any) -> None:
    rst = {**GOOD_DESC["rst"], key: value}
    desc = parse_or_error(json.dumps({**GOOD_DESC, "rst": rst}))
    if desc is not None:
        assert desc.rst is not None
        assert all(math.isfinite(v) for p in (desc.rst.R, desc.rst.S, desc.rst.T) for v in p)


@pytest.mark.property
@given(st.integers(1, 3 * MAX_DEPTH), st.sampled_from(["[]", "{}"]))
def test_nesting_is_bounded_before_parsing(depth: int, pair: str) -> None:
    inner = pair[0] * depth + pair[1] * depth if pair == "[]" else '{"a":' * depth + "1" + (
        "}" * depth)  # fmt: skip
    text = json.dumps({**GOOD_DESC, "extra": "PLACEHOLDER"}).replace('"PLACEHOLDER"', inner)
    expected = max(3, depth + 1)  # the rst polynomials are 3 deep already
    assert nesting_depth(text.encode()) == expected
    assert (parse_or_error(text) is None) == (expected > MAX_DEPTH)


@pytest.mark.property
@given(st.text(alphabet='[]{}"\\ a', max_size=60))
def test_brackets_in_strings_do_not_count(text: str) -> None:
    """Brackets, quotes and backslashes inside a string (json.dumps escapes the last two)."""
    assert nesting_depth(json.dumps({"s": text}).encode()) == 1


# -- the log rate limiter -------------------------------------------------------------------------


def test_log_once_per_kind_then_a_rate() -> None:
    from clid_ros.nodes.common import LogLimiter

    lines: list[str] = []
    now = [0.0]
    log = LogLimiter(lines.append, period=5.0, clock=lambda: now[0])
    for i in range(33_028):  # the flood of the campaign, over 10 s
        now[0] = i * 10.0 / 33_028
        log("duplicates", f"duplicate {i}")
        if i % 100 == 0:
            log("gap", f"gap {i}")
    assert lines[:2] == ["duplicate 0", "gap 0"]
    dup = [ln for ln in lines if ln.startswith("duplicate")]
    assert len(dup) == 2  # the first at once, one 5 s later with the count since
    assert dup[1].endswith("s]") and "like it in the last 5.0 s" in dup[1]
    counted = int(dup[1].split("[")[1].split()[0])
    now[0] = 20.0
    log.flush()  # what the last period left unsaid
    rest = int([ln for ln in lines if ln.startswith("duplicate")][-1].split("[")[1].split()[0])
    assert 1 + counted + rest == 33_028
