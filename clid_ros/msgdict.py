"""A ROS message filled from a dict: the YAML or JSON a user gives for "the other fields".

``fill_message(msg, {"data": [0.2, 0.0]})`` sets ``msg.data``; a nested message takes a mapping
(``{"header": {"frame_id": "base"}, "twist": {"linear": {"x": 0.1}}}``), a sequence of messages a
list of mappings, a number field a number (an integer is taken for a floating-point field, not the
other way round), a string field a string, a bool field a bool. The fields are those of the
message class's rosidl introspection (``get_fields_and_field_types()``, ``SLOT_TYPES``), so any
installed message type works. A field the type does not have, a value of the wrong kind, or one
the generated setter refuses (an ``int8`` out of range, a fixed array of the wrong length) is a
:class:`clid_ros.core.errors.ParameterError` of one line naming ``what``, the field path and the
reason; nothing else escapes (tested by properties in test/test_excitation_relay.py).

No rclpy import: only the message classes and ``rosidl_parser``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

from .core.errors import ParameterError

__all__ = ["fill_message", "parse_fields"]

_FLOATS = ("float", "double", "long double")
_FLOAT32_MAX = 3.4028234663852886e38
_INT_RANGES = {f"{s}int{n}": ((0, 2**n - 1) if s else (-(2 ** (n - 1)), 2 ** (n - 1) - 1))
               for s in ("", "u") for n in (8, 16, 32, 64)}  # fmt: skip


def parse_fields(text: str, what: str) -> dict[str, Any]:
    """The mapping in ``text`` (YAML or JSON; '' = ``{}``), or a one-line ParameterError."""
    if not text.strip():
        return {}
    try:
        import yaml

        value = yaml.safe_load(text)
    except Exception as exc:  # any YAML error becomes the one line below
        first = " ".join(str(exc).split())[:200]
        try:  # JSON is (nearly) YAML; say so when it parses as JSON after all
            value = json.loads(text)
        except ValueError:
            raise ParameterError(f"{what}: not YAML or JSON ({first})") from None
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ParameterError(f"{what}: expected a mapping of field: value (e.g. "
                             f"'{{data: [0.0, 0.0]}}'), got {_short(value)}")  # fmt: skip
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(cls: type) -> str:
    mod = cls.__module__.split(".")
    return f"{mod[0]}/msg/{cls.__name__}"


def fill_message(msg: Any, values: Mapping[Any, Any], what: str, _where: str = "") -> Any:
    """Set the fields of ``msg`` named in ``values`` (recursively); returns ``msg``."""
    from rosidl_parser import definition as d

    cls = type(msg)
    names = list(cls.get_fields_and_field_types())
    for key, value in values.items():
        here = f"{_where}.{key}" if _where else str(key)
        if not isinstance(key, str) or key not in names:
            raise ParameterError(f"{what}: no field {here!r} in {_type_name(cls)} (fields: "
                                 f"{', '.join(names)})")  # fmt: skip
        t = cls.SLOT_TYPES[names.index(key)]
        if isinstance(t, d.NamespacedType):
            if not isinstance(value, Mapping):
                kind = "/".join([*t.namespaces, t.name])
                raise ParameterError(f"{what}: {here} is a message ({kind}): expected a "
                                     f"mapping, got {_short(value)}")  # fmt: skip
            fill_message(getattr(msg, key), value, what, here)
            continue
        if isinstance(t, d.AbstractNestedType):
            if not isinstance(value, list):
                raise ParameterError(f"{what}: {here} is an array: expected a list, got "
                                     f"{_short(value)}")  # fmt: skip
            size = t.size if isinstance(t, d.Array) else None
            if size is not None and len(value) != size:
                raise ParameterError(f"{what}: {here} is an array of {size}, got {len(value)} "
                                     "values")  # fmt: skip
            if isinstance(t, d.BoundedSequence) and len(value) > t.maximum_size:
                raise ParameterError(f"{what}: {here} holds at most {t.maximum_size} values, got "
                                     f"{len(value)}")  # fmt: skip
            vt = t.value_type
            if isinstance(vt, d.NamespacedType):
                elem_cls = _message_class(vt)
                items = []
                for i, v in enumerate(value):
                    if not isinstance(v, Mapping):
                        raise ParameterError(f"{what}: {here}[{i}] is a message: expected a "
                                             f"mapping, got {_short(v)}")  # fmt: skip
                    items.append(fill_message(elem_cls(), v, what, f"{here}[{i}]"))
                _assign(msg, key, items, what, here)
            else:
                items = [_scalar(vt, v, what, f"{here}[{i}]") for i, v in enumerate(value)]
                _assign(msg, key, items, what, here)
            continue
        _assign(msg, key, _scalar(t, value, what, here), what, here)
    return msg


def _message_class(t: Any) -> type:
    import importlib

    module = importlib.import_module(".".join(t.namespaces))
    return getattr(module, t.name)


def _scalar(t: Any, value: Any, what: str, here: str) -> Any:
    """``value`` as the Python value of the basic or string type ``t`` (or the error)."""
    from rosidl_parser import definition as d

    if isinstance(t, d.AbstractGenericString):
        if not isinstance(value, str):
            raise ParameterError(f"{what}: {here} is a string, got {_short(value)}")
        if t.has_maximum_size() and len(value) > t.maximum_size:
            raise ParameterError(f"{what}: {here} holds at most {t.maximum_size} characters")
        return value
    if isinstance(t, d.BasicType):
        name = t.typename
        if name == "boolean":
            if not isinstance(value, bool):
                raise ParameterError(f"{what}: {here} is a bool, got {_short(value)}")
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"{what}: {here} is a number ({name}), got {_short(value)}")
        if name in _FLOATS:
            try:
                x = float(value)
            except OverflowError:
                raise ParameterError(f"{what}: {here} is a number ({name}), got {value}, too "
                                     "large") from None  # fmt: skip
            if name == "float" and math.isfinite(x) and abs(x) > _FLOAT32_MAX:
                raise ParameterError(f"{what}: {here} is a float (32 bits), got {value!r}")
            return x
        if name in ("char", "octet"):
            raise ParameterError(f"{what}: {here} is a {name}: not settable from "
                                 "setpoint_message")  # fmt: skip
        if isinstance(value, float):
            if not (math.isfinite(value) and value.is_integer()):
                raise ParameterError(f"{what}: {here} is an integer ({name}), got {value!r}")
            value = int(value)
        lo, hi = _INT_RANGES[name]
        if not lo <= value <= hi:
            raise ParameterError(f"{what}: {here} is {name}, in [{lo}, {hi}]: got {value}")
        return value
    raise ParameterError(f"{what}: {here} cannot be set from a mapping")


def _assign(msg: Any, key: str, value: Any, what: str, here: str) -> None:
    """``setattr`` through the generated setter, its refusal as one line."""
    try:
        setattr(msg, key, value)
    except (AssertionError, TypeError, ValueError, OverflowError) as exc:
        reason = " ".join(str(exc).split())[:160] or "refused by the message type"
        raise ParameterError(f"{what}: {here}: {_short(value)} is not a valid value "
                             f"({reason})") from None  # fmt: skip
