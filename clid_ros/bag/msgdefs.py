"""ROS 2 message definitions as rosbag2 stores them in MCAP schemas (``ros2msg`` encoding).

The schema of ``pkg/msg/Type`` is the text of ``Type.msg`` followed, for every message type it
depends on (depth first, each once), by a separator line of 80 ``=``, ``MSG: pkg/Dep`` and the
dependency's text — what rosbag2's ``LocalMessageDefinitionSource`` produces. Definitions are
read from the installed ``share/<pkg>/msg/*.msg`` files: through the ament index when
``AMENT_PREFIX_PATH`` is set (a ROS install), else next to the Python packages (a venv of PyPI
ROS wheels).
"""

from __future__ import annotations

import json
import os
import re
import sys
from functools import cache
from pathlib import Path

from .errors import BagError

SEPARATOR = "=" * 80
BUILTINS = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
}  # fmt: skip
_FIELD = re.compile(r"^\s*([A-Za-z_][\w/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+([A-Za-z_]\w*)")


def _share_dirs(package: str) -> list[Path]:
    out = []
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        out.append(Path(prefix) / "share" / package)
    out.append(Path(sys.prefix) / "share" / package)
    try:
        mod = __import__(package)
        init = getattr(mod, "__file__", None)
        if init:
            # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>/share/<pkg>
            out.append(Path(init).resolve().parents[4] / "share" / package)
    except ImportError:
        pass
    return out


def split_type(type_name: str) -> tuple[str, str]:
    """``"sensor_msgs/msg/JointState"`` or ``"sensor_msgs/JointState"`` → (package, name)."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise BagError(f"not a message type name: {type_name!r}")


@cache
def msg_file(package: str, name: str) -> Path:
    for share in _share_dirs(package):
        candidate = share / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise BagError(f"message definition {package}/msg/{name}.msg is not installed")


def _dependencies(package: str, text: str) -> list[tuple[str, str]]:
    deps = []
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        m = _FIELD.match(line)
        if not m or "=" in line.split(m.group(2), 1)[1][:2]:
            continue  # not a field, or a constant
        ftype = m.group(1)
        if ftype in BUILTINS:
            continue
        if ftype == "Header":
            deps.append(("std_msgs", "Header"))
        elif "/" in ftype:
            deps.append(split_type(ftype))
        else:
            deps.append((package, ftype))
    return deps


@cache
def schema_text(type_name: str) -> str:
    """The full ``ros2msg`` schema text of a message type (see the module docstring)."""
    package, name = split_type(type_name)
    top = msg_file(package, name).read_text()
    parts = [top.rstrip("\n")]
    seen: set[tuple[str, str]] = {(package, name)}

    def visit(pkg: str, text: str) -> None:
        for dep in _dependencies(pkg, text):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = msg_file(*dep).read_text()
            parts.append(f"{SEPARATOR}\nMSG: {dep[0]}/{dep[1]}\n{dep_text.rstrip(chr(10))}")
            visit(dep[0], dep_text)

    visit(package, top)
    return "\n".join(parts) + "\n"


@cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type-description hash from the installed ``Type.json`` ('' if unavailable)."""
    package, name = split_type(type_name)
    for share in _share_dirs(package):
        f = share / "msg" / f"{name}.json"
        if f.is_file():
            try:
                data = json.loads(f.read_text())
                for entry in data.get("type_hashes", []):
                    if entry.get("type_name") == f"{package}/msg/{name}":
                        return str(entry["hash_string"])
            except (ValueError, KeyError):
                return ""
    return ""
