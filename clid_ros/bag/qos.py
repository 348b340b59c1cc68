"""QoS profiles as rosbag2 serialises them in ``offered_qos_profiles`` (metadata version ≥ 9:
policies as strings, durations as ``{sec, nsec}``; rosbag2_storage ``qos.cpp``)."""

from __future__ import annotations

from typing import Any

INFINITE = {"sec": 9223372036, "nsec": 854775807}

HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
               4: "best_available"}  # fmt: skip
DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
              4: "best_available"}  # fmt: skip
LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
              5: "best_available"}  # fmt: skip


def _duration(d: Any) -> dict[str, int]:
    ns = int(getattr(d, "nanoseconds", 0))
    if ns <= 0 or ns >= 9223372036854775807:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def profile_dict(qos: Any) -> dict[str, Any]:
    """An rclpy ``QoSProfile`` as the rosbag2 mapping."""
    return {
        "history": HISTORY.get(int(qos.history), "unknown"),
        "depth": int(qos.depth),
        "reliability": RELIABILITY.get(int(qos.reliability), "unknown"),
        "durability": DURABILITY.get(int(qos.durability), "unknown"),
        "deadline": _duration(qos.deadline),
        "lifespan": _duration(qos.lifespan),
        "liveliness": LIVELINESS.get(int(qos.liveliness), "unknown"),
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def to_yaml(profiles: list[dict[str, Any]]) -> str:
    """The YAML sequence rosbag2 writes (a small emitter: the values are all scalars/maps)."""
    lines = []
    for p in profiles:
        first = True
        for key, val in p.items():
            prefix = "- " if first else "  "
            first = False
            if isinstance(val, dict):
                lines.append(f"{prefix}{key}:")
                for k2, v2 in val.items():
                    lines.append(f"    {k2}: {v2}")
            elif isinstance(val, bool):
                lines.append(f"{prefix}{key}: {'true' if val else 'false'}")
            else:
                lines.append(f"{prefix}{key}: {val}")
    return "\n".join(lines)


def from_yaml(text: str) -> list[dict[str, Any]]:
    """Parse what :func:`to_yaml` (or rosbag2) wrote; unknown layouts give an empty list."""
    import yaml  # PyYAML comes with the ROS wheels (rclpy depends on it)

    try:
        data = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    return data if isinstance(data, list) else []
