"""Signal specs: one number of any ROS message, named ``TOPIC:PATH[@pkg/msg/Type]``.

A *signal spec* names the topic and, inside its message, the field path of one numeric value:

* ``PATH`` is dotted field names, each optionally followed by one selector: ``[i]`` an array
  index (``data[1]``, ``pose.covariance[35]``, ``markers[0].pose.position.x``) or ``[name]`` an
  element selected by name — the index of ``name`` in the ``name`` field next to the array, as
  ``sensor_msgs/JointState`` pairs ``name[i]`` with ``position[i]``, ``velocity[i]``, ``effort[i]``
  (``velocity[elbow]``). A selector that is all digits is an index.
* The message type comes from the ROS graph (:func:`graph_type`: the type the topic's publishers —
  or, for a topic clid_ros publishes to, its subscribers — advertise), or is forced with
  ``@pkg/msg/Type``. Any installed interface works: the field path is checked against the
  message's rosidl introspection (``SLOT_TYPES``, ``get_fields_and_field_types()``), not against a
  fixed list of types.
* A message whose top-level field ``header`` is a ``std_msgs/Header`` is *stamped*: the sample's
  time is its ``header.stamp``. Other messages (``Float64MultiArray``, ``Twist``) are stamped on
  receipt by the node that reads them.

Examples: ``/joint_states:velocity[elbow]``, ``/effort_controller/commands:data[1]``,
``/odom:twist.twist.angular.z``, ``/cmd:data`` (``std_msgs/Float64``), ``/cmd_vel:angular.z``.

:func:`parse_spec` checks the text; :func:`bind` resolves it against a message type and refuses
a missing field, a non-numeric field, an index outside a fixed array, a name selector without a
``name`` field next to it, or a type that cannot be imported — each with one line naming the
spec and what is wrong (:class:`SignalError`). :class:`BoundSignal` then reads (:meth:`get`),
writes (:meth:`set`, :meth:`add`) and completes (:meth:`ensure`) that field in messages; an
element that a message lacks (a joint not in its ``name`` list, an index past the end of a
sequence) is a :class:`SignalError` too, raised on the first message that lacks it.

No rclpy import here: the message classes are imported by name (``importlib``), and
:func:`graph_type` takes the node as an argument.
"""

from __future__ import annotations

import importlib
import math
import re
from dataclasses import dataclass
from typing import Any

from .core.errors import ParameterError

__all__ = ["BoundSignal", "SignalError", "SignalSpec", "bind", "graph_type", "message_class",
           "parse_spec"]  # fmt: skip

#: rosidl basic types read as a number (``boolean``, ``char``, ``octet`` and strings are not)
NUMERIC_TYPES = frozenset({"float", "double", "long double", "int8", "uint8", "int16", "uint16",
                           "int32", "uint32", "int64", "uint64"})  # fmt: skip
_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/msg/([A-Z][A-Za-z0-9]*)$")
_SEGMENT_RE = re.compile(r"^([a-z][a-z0-9_]*)(?:\[([^\[\]]+)\])?$")
_TOPIC_RE = re.compile(r"^~?/?[A-Za-z_{][A-Za-z0-9_{}~]*(?:/[A-Za-z_{][A-Za-z0-9_{}]*)*$")


class SignalError(ParameterError):
    """A signal spec that cannot be used (its text, its type, its field path, or a message
    that lacks the element it names)."""


@dataclass(frozen=True)
class Step:
    """One segment of a field path: ``field``, then optionally ``[index]`` or ``[name]``."""

    field: str
    index: int | None = None
    name: str | None = None

    def text(self) -> str:
        if self.index is not None:
            return f"{self.field}[{self.index}]"
        if self.name is not None:
            return f"{self.field}[{self.name}]"
        return self.field


@dataclass(frozen=True)
class SignalSpec:
    """A parsed ``TOPIC:PATH[@pkg/msg/Type]``."""

    text: str
    topic: str
    path: tuple[Step, ...]
    type_name: str | None = None  # forced with ``@pkg/msg/Type``

    @property
    def path_text(self) -> str:
        return ".".join(s.text() for s in self.path)


def parse_spec(text: Any, what: str = "signal") -> SignalSpec:
    """``TOPIC:PATH[@pkg/msg/Type]`` → :class:`SignalSpec`; :class:`SignalError` naming
    ``what`` and the spec when the text is not one."""
    if not isinstance(text, str):
        raise SignalError(f"{what}: expected a signal spec TOPIC:PATH, got {text!r}")
    raw = text.strip()

    def bad(reason: str) -> SignalError:
        return SignalError(f"{what} {text!r}: {reason}")

    type_name = None
    if "@" in raw:
        raw, _, type_name = raw.rpartition("@")
        if not _TYPE_RE.match(type_name):
            raise bad(f"message type {type_name!r} is not pkg/msg/Type")
    topic, sep, path = raw.rpartition(":")
    if not sep or not topic:
        raise bad("expected TOPIC:PATH (e.g. /joint_states:velocity[elbow])")
    if not _TOPIC_RE.match(topic) or "//" in topic or topic.endswith("/"):
        raise bad(f"{topic!r} is not a valid topic name")
    if not path:
        raise bad("the field path after ':' is empty")
    steps = []
    for seg in path.split("."):
        m = _SEGMENT_RE.match(seg)
        if m is None:
            raise bad(f"field path segment {seg!r}: expected name, name[i] or name[element]")
        sel = m.group(2)
        if sel is None:
            steps.append(Step(m.group(1)))
        elif sel.isdigit():
            steps.append(Step(m.group(1), index=int(sel)))
        else:
            steps.append(Step(m.group(1), name=sel.strip()))
    return SignalSpec(text.strip(), topic, tuple(steps), type_name)


def message_class(type_name: str, what: str = "message type") -> type:
    """``pkg/msg/Type`` → the Python message class (imported by name)."""
    m = _TYPE_RE.match(type_name)
    if m is None:
        raise SignalError(f"{what}: {type_name!r} is not pkg/msg/Type")
    pkg, name = m.groups()
    try:
        module = importlib.import_module(f"{pkg}.msg")
        cls = getattr(module, name)
    except (ImportError, AttributeError):
        raise SignalError(f"{what}: message type {type_name} is not installed") from None
    if not hasattr(cls, "SLOT_TYPES"):
        raise SignalError(f"{what}: {type_name} is not a ROS message type")
    return cls


def _type_name(namespaced: Any) -> str:
    return "/".join([*namespaced.namespaces, namespaced.name])


def _slot(cls: type, field: str) -> Any | None:
    """The rosidl type of ``cls.field``, or None when there is no such field."""
    fields = list(cls.get_fields_and_field_types())  # type: ignore[attr-defined]
    if field not in fields:
        return None
    return cls.SLOT_TYPES[fields.index(field)]  # type: ignore[attr-defined]


def _describe(t: Any) -> str:
    from rosidl_parser import definition as d

    if isinstance(t, d.BasicType):
        return t.typename
    if isinstance(t, d.AbstractGenericString):
        return "a string"
    if isinstance(t, d.NamespacedType):
        return _type_name(t)
    if isinstance(t, d.AbstractNestedType):
        return f"{_describe(t.value_type)}[]"
    return type(t).__name__.lower()


@dataclass(frozen=True)
class _Resolved:
    """A step resolved: how to reach the value it selects."""

    field: str
    kind: str  # "field" | "index" | "name"
    index: int = 0
    name: str = ""
    bound: int | None = None  # fixed array size, or sequence upper bound (None: unbounded)


class BoundSignal:
    """A :class:`SignalSpec` resolved against its message type: read, write and complete the
    field it names in messages of that type."""

    def __init__(self, spec: SignalSpec, type_name: str, cls: type, steps: tuple[_Resolved, ...],
                 value_type: str) -> None:  # fmt: skip
        self.spec = spec
        self.type_name = type_name
        self.msg_class = cls
        self.steps = steps
        self.value_type = value_type  # the rosidl basic type of the value (double, int32 …)
        self.integer = value_type not in ("float", "double", "long double")
        header = _slot(cls, "header")
        self.stamped = header is not None and _describe(header) == "std_msgs/msg/Header"

    def __repr__(self) -> str:
        return f"BoundSignal({self.spec.text!r}, {self.type_name})"

    def _error(self, reason: str) -> SignalError:
        return SignalError(f"signal {self.spec.text!r}: {reason}")

    def _parent(self, msg: Any) -> tuple[Any, _Resolved]:
        """The object that holds the value and the last step (whose selector picks it)."""
        obj = msg
        for step in self.steps[:-1]:
            obj = self._select(obj, step)
        return obj, self.steps[-1]

    def _position(self, holder: Any, step: _Resolved, seq: Any) -> int:
        if step.kind == "index":
            if step.index >= len(seq):
                raise self._error(f"{step.field}[{step.index}]: the message has only "
                                  f"{len(seq)} values")  # fmt: skip
            return step.index
        names = list(holder.name)
        if step.name not in names:
            raise self._error(f"{step.field}[{step.name}]: no element named {step.name!r} "
                              f"(name has {names})")  # fmt: skip
        i = names.index(step.name)
        if i >= len(seq):
            raise self._error(f"{step.field}[{step.name}]: {step.field} has only {len(seq)} "
                              f"values for {len(names)} names")  # fmt: skip
        return i

    def _select(self, obj: Any, step: _Resolved) -> Any:
        value = getattr(obj, step.field)
        if step.kind == "field":
            return value
        return value[self._position(obj, step, value)]

    def get(self, msg: Any) -> float:
        """The value in ``msg``, as a float."""
        holder, step = self._parent(msg)
        return float(self._select(holder, step))

    def stamp_ns(self, msg: Any) -> int | None:
        """``header.stamp`` in ns (stamped types), else None."""
        if not self.stamped:
            return None
        s = msg.header.stamp
        return int(s.sec) * 1_000_000_000 + int(s.nanosec)

    def _store(self, msg: Any, value: float) -> None:
        holder, step = self._parent(msg)
        v: Any = value
        if self.integer:
            if not math.isfinite(value):
                raise self._error(f"cannot write {value} to an integer field")
            v = round(value)
        if step.kind == "field":
            setattr(holder, step.field, v)
            return
        seq = getattr(holder, step.field)
        seq[self._position(holder, step, seq)] = v

    def set(self, msg: Any, value: float) -> None:
        """Write ``value`` into the field (rounded for an integer field)."""
        self._store(msg, value)

    def add(self, msg: Any, delta: float) -> None:
        """Add ``delta`` to the field (the excitation relay)."""
        self._store(msg, self.get(msg) + delta)

    def ensure(self, msg: Any) -> Any:
        """Complete ``msg`` so that the path exists: sequences along it are extended with
        default elements up to the index, a missing ``[name]`` element is appended to ``name``
        and to the array (and to the other non-empty arrays of the same length, which
        JointState keeps parallel). Returns ``msg``. A fixed array or a bounded sequence that
        cannot hold the index is a :class:`SignalError`."""
        obj = msg
        for step in self.steps:
            if step.kind == "field":
                obj = getattr(obj, step.field)
                continue
            seq = list(getattr(obj, step.field))
            if step.kind == "index":
                i = step.index
            else:
                names = list(obj.name)
                if step.name not in names:
                    names.append(step.name)
                    obj.name = names
                    self._extend_parallel(obj, step.field, len(names) - 1)
                i = names.index(step.name)
            if i >= len(seq):
                if step.bound is not None and i >= step.bound:
                    raise self._error(f"{step.field} holds at most {step.bound} values")
                element = self._element_default(obj, step)
                seq = seq + [element() for _ in range(i + 1 - len(seq))]
                setattr(obj, step.field, seq)
            obj = getattr(obj, step.field)[i]
        return msg

    @staticmethod
    def _extend_parallel(holder: Any, own: str, n_names: int) -> None:
        """A name was appended to ``holder.name`` (it had ``n_names``): every other numeric
        sequence of ``holder`` that had one value per name gets a default one for it (the
        arrays JointState keeps parallel to ``name``; an empty array, "not given", stays
        empty)."""
        from rosidl_parser import definition as d

        if n_names == 0:
            return
        cls = type(holder)
        for field in cls.get_fields_and_field_types():
            if field in (own, "name"):
                continue
            t = _slot(cls, field)
            if not (isinstance(t, d.AbstractSequence) and isinstance(t.value_type, d.BasicType)
                    and t.value_type.typename in NUMERIC_TYPES):  # fmt: skip
                continue
            seq = list(getattr(holder, field))
            if len(seq) == n_names:
                zero = 0.0 if t.value_type.typename in ("float", "double", "long double") else 0
                setattr(holder, field, [*seq, zero])

    def _element_default(self, holder: Any, step: _Resolved) -> Any:
        from rosidl_parser import definition as d

        t = _slot(type(holder), step.field)
        assert t is not None  # bind() checked the path
        vt = t.value_type
        if isinstance(vt, d.NamespacedType):
            return message_class(_type_name(vt))
        if isinstance(vt, d.BasicType) and vt.typename not in ("float", "double", "long double"):
            return int
        return float


def bind(spec: SignalSpec | str, type_name: str | None = None, what: str = "signal") -> BoundSignal:
    """Resolve ``spec`` against ``type_name`` (the forced ``@type`` wins; one of the two is
    needed): every field must exist, the value must be numeric, a selector must follow an
    array, ``[name]`` needs a ``name`` field beside the array, an index must fit a fixed
    array."""
    from rosidl_parser import definition as d

    if isinstance(spec, str):
        spec = parse_spec(spec, what)
    tname = spec.type_name or type_name
    if tname is None:
        raise SignalError(f"{what} {spec.text!r}: the message type is unknown (no publisher "
                          "advertises it yet; give TOPIC:PATH@pkg/msg/Type)")  # fmt: skip
    cls = message_class(tname, f"{what} {spec.text!r}")

    def bad(reason: str) -> SignalError:
        return SignalError(f"{what} {spec.text!r}: {reason} (in {tname})")

    cur: type | None = cls
    resolved = []
    value_type = ""
    where = ""
    for n, step in enumerate(spec.path):
        last = n == len(spec.path) - 1
        if cur is None:
            raise bad(f"{where} is a number, it has no field {step.field!r}")
        t = _slot(cur, step.field)
        here = f"{where}.{step.field}" if where else step.field
        if t is None:
            fields = ", ".join(cur.get_fields_and_field_types())  # type: ignore[attr-defined]
            raise bad(f"no field {here!r} (fields of {where or 'the message'}: {fields})")
        sel_text = step.text()[len(step.field) :]
        if step.index is None and step.name is None:
            if isinstance(t, d.AbstractNestedType):
                raise bad(f"{here} is an array ({_describe(t)}): select an element with "
                          f"{here}[i]")  # fmt: skip
            resolved.append(_Resolved(step.field, "field"))
            elem = t
        else:
            if not isinstance(t, d.AbstractNestedType):
                raise bad(f"{here} is not an array ({_describe(t)}), {sel_text} selects nothing")
            bound = (t.size if isinstance(t, d.Array)
                     else t.maximum_size if isinstance(t, d.BoundedSequence) else None)  # fmt: skip
            if step.index is not None:
                if isinstance(t, d.Array) and step.index >= t.size:
                    raise bad(f"{here}[{step.index}] is outside the array of {t.size}")
                resolved.append(_Resolved(step.field, "index", index=step.index, bound=bound))
            else:
                names_t = _slot(cur, "name")
                if names_t is None or not (
                    isinstance(names_t, d.AbstractNestedType)
                    and isinstance(names_t.value_type, d.AbstractGenericString)
                ):  # fmt: skip
                    raise bad(f"{here}[{step.name}] selects by name, but {where or 'the message'}"
                              " has no string array 'name' beside it")  # fmt: skip
                resolved.append(_Resolved(step.field, "name", name=step.name or "", bound=bound))
            elem = t.value_type
            here += sel_text
        if isinstance(elem, d.NamespacedType):
            cur = message_class(_type_name(elem), f"{what} {spec.text!r}")
            if last:
                raise bad(f"{here} is a message ({_type_name(elem)}), not a number: name one "
                          "of its fields")  # fmt: skip
        elif isinstance(elem, d.BasicType) and elem.typename in NUMERIC_TYPES:
            cur = None
            value_type = elem.typename
        else:
            if last or not isinstance(elem, d.NamespacedType):
                raise bad(f"{here} is {_describe(elem)}, not a number")
        where = here
    return BoundSignal(spec, tname, cls, tuple(resolved), value_type)


def graph_type(node: Any, topic: str, *, publishers: bool = True) -> list[str]:
    """The message types the graph advertises for ``topic``: by its publishers (a signal
    clid_ros reads) or by its subscribers (a topic clid_ros publishes to). ``topic`` is
    resolved against the node's namespace first (``node.resolve_topic_name``)."""
    name = node.resolve_topic_name(topic)
    infos = (node.get_publishers_info_by_topic(name) if publishers
             else node.get_subscriptions_info_by_topic(name))  # fmt: skip
    return sorted({i.topic_type for i in infos})
