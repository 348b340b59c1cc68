"""The controller description, validated as a whole before anything uses it.

The controller publishes its description on ``clid/controller/description`` (JSON, latched) and
the recorder keeps it as a recording's first controller message: ``type``, ``settings``, the
exact or equivalent ``rst`` (``{"R", "S", "T"}`` in q⁻¹), ``linear``, ``injection`` and
``sample_time``. :func:`parse_description` is the one reader of that text — the live estimator
and a recording's head (``clid_ros.bag.loopdata``) use it — and it returns a
:class:`ControllerDescription` whose fields are checked, or raises :class:`DataError` with one
line naming the field. Bounds (a description is a few hundred bytes):

* at most :data:`MAX_BYTES` bytes and :data:`MAX_DEPTH` levels of nested arrays/objects, checked
  before the JSON parser runs (a 50,000-level nesting would raise ``RecursionError`` in it);
* ``sample_time`` finite, in [:data:`MIN_SAMPLE_TIME`, :data:`MAX_SAMPLE_TIME`] s;
* ``injection`` ``setpoint`` or ``actuator``; ``linear`` a boolean;
* ``rst``: an object with ``R``, ``S`` (and optionally ``T``), each a non-empty list of at most
  :data:`MAX_COEFFICIENTS` finite numbers, ``s0 ≠ 0`` (:meth:`clid_ros.core.poly.RST.of`);
* ``switch_stamp`` (the stamp, ns, of the first measurement answered by a law switched in at
  runtime) and ``switch_index`` (0 for the law the controller started with, +1 per switch):
  each an integer in [0, 2⁶³) or null / absent (absent: the initial law, index 0).

Other fields are kept in ``raw`` and not checked.

No ROS import.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ClidError, DataError
from .poly import RST
from .switches import switch_fields

MAX_BYTES = 1_000_000
MAX_DEPTH = 32
MIN_SAMPLE_TIME = 1e-6  #: s (1 MHz: faster than any loop the node suite can run)
MAX_SAMPLE_TIME = 1e6  #: s (the ``sample_time`` parameter's upper bound)
#: coefficients of a controller polynomial, from a description or from ``clid``'s ``--R/--S/--T``
#: (the estimator's work per sample grows with the controller's degree: 5,000 coefficients took
#: > 200 s on 1,024 samples; the longest shipped polynomial, fopdt_mpc's S, has 61)
MAX_COEFFICIENTS = 256
INJECTIONS = ("setpoint", "actuator")
#: a JSON string (escapes included): left out when the nesting depth is counted
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)


@dataclass(frozen=True)
class ControllerDescription:
    """A checked description: the parsed object (``raw``) and its fields as the code uses them
    (``rst`` / ``sample_time`` are None when the description has none)."""

    raw: dict[str, Any]
    rst: RST | None
    injection: str
    sample_time: float | None
    linear: bool
    #: the stamp [ns] from which this law answers (None: the law the controller started with)
    switch_stamp: int | None = None
    #: 0 for the initial law, +1 per runtime switch
    switch_index: int = 0


def _number(value: Any) -> float | None:
    """A JSON number as a float (None: not a number; a huge integer is ``inf``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.inf


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def nesting_depth(raw: bytes) -> int:
    """The deepest nesting of ``[``/``{`` in JSON text (brackets inside strings not counted)."""
    body = np.frombuffer(_JSON_STRING.sub(b'""', raw), dtype=np.uint8)
    if body.size == 0:
        return 0
    step = np.isin(body, (ord("["), ord("{"))).astype(np.int64)
    step -= np.isin(body, (ord("]"), ord("}")))
    return int(np.cumsum(step).max(initial=0))


def _poly(rst: dict[str, Any], key: str) -> list[float]:
    coeffs = rst[key]
    if not isinstance(coeffs, list) or not coeffs:
        raise DataError(f"controller description: rst.{key} must be a non-empty list of "
                        f"numbers, got {_short(coeffs)}")  # fmt: skip
    if len(coeffs) > MAX_COEFFICIENTS:
        raise DataError(f"controller description: rst.{key} has {len(coeffs)} coefficients "
                        f"(at most {MAX_COEFFICIENTS})")  # fmt: skip
    out = [_number(v) for v in coeffs]
    for v, x in zip(coeffs, out, strict=True):
        if x is None or not math.isfinite(x):
            raise DataError(f"controller description: rst.{key} must hold finite numbers, "
                            f"got {_short(v)}")  # fmt: skip
    return [float(x) for x in out]  # type: ignore[arg-type]


def _rst(value: Any) -> RST:
    if not isinstance(value, dict) or "R" not in value or "S" not in value:
        raise DataError(f"controller description: rst must be an object with R, S (and T), "
                        f"got {_short(value)}")  # fmt: skip
    R, S = _poly(value, "R"), _poly(value, "S")
    T = _poly(value, "T") if value.get("T") is not None else None
    try:
        return RST.of(R, S, T)
    except ClidError as exc:
        raise DataError(f"controller description: rst unusable ({_short(str(exc), 120)})") from exc


def _sample_time(value: Any) -> float:
    ts = _number(value)
    if ts is None:
        raise DataError(f"controller description: sample_time must be a number, got "
                        f"{_short(value)}")  # fmt: skip
    if not (math.isfinite(ts) and MIN_SAMPLE_TIME <= ts <= MAX_SAMPLE_TIME):
        raise DataError(f"controller description: sample_time must be in "
                        f"[{MIN_SAMPLE_TIME:g}, {MAX_SAMPLE_TIME:g}] s, got {ts!r}")  # fmt: skip
    return ts


def parse_description(
    text: str | bytes, *, require: Sequence[str] = ("rst", "sample_time")
) -> ControllerDescription:
    """Parse and check a controller description (JSON text); ``require`` names the fields that
    must be present (the live estimator needs ``rst`` and ``sample_time``; a recording's head
    needs neither: it infers the sample time from the stamps). Raises :class:`DataError`."""
    if isinstance(text, str):
        raw = text.encode("utf-8", "surrogatepass")
    else:
        raw = bytes(text)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise DataError(f"controller description: not UTF-8 text ({exc.reason} at byte "
                            f"{exc.start})") from exc  # fmt: skip
    if len(raw) > MAX_BYTES:
        raise DataError(f"controller description: {len(raw)} bytes (at most {MAX_BYTES})")
    depth = nesting_depth(raw)
    if depth > MAX_DEPTH:
        raise DataError(f"controller description: nested {depth} levels deep "
                        f"(at most {MAX_DEPTH})")  # fmt: skip
    try:
        desc = json.loads(text)
    except (ValueError, RecursionError) as exc:  # UnicodeDecodeError is a ValueError
        raise DataError(f"controller description: not JSON ({_short(str(exc), 100)})") from exc
    if not isinstance(desc, dict):
        raise DataError(f"controller description: not a JSON object, got {_short(desc)}")
    missing = [k for k in require if desc.get(k) is None]
    if missing:
        raise DataError(f"controller description: no {' and no '.join(missing)}")
    injection = desc.get("injection", "setpoint")
    if injection not in INJECTIONS:
        raise DataError(f"controller description: injection must be setpoint or actuator, "
                        f"got {_short(injection)}")  # fmt: skip
    linear = desc.get("linear", True)
    if not isinstance(linear, bool):
        raise DataError(f"controller description: linear must be true or false, got "
                        f"{_short(linear)}")  # fmt: skip
    rst = _rst(desc["rst"]) if desc.get("rst") is not None else None
    ts = _sample_time(desc["sample_time"]) if desc.get("sample_time") is not None else None
    index, stamp = switch_fields(desc)  # the one reader of the switch fields
    return ControllerDescription(raw=desc, rst=rst, injection=str(injection), sample_time=ts,
                                 linear=linear, switch_stamp=stamp,
                                 switch_index=index)  # fmt: skip
