"""QoS profiles as rosbag2 serialises them in ``offered_qos_profiles`` (metadata version ≥ 9:
policies as strings, durations as ``{sec, nsec}``; rosbag2_storage ``qos.cpp``).

The profiles are :class:`clid_ros.wire.Qos` data (``clid_ros.nodes.common.qos_data`` turns the
rclpy profile of a publisher found in the graph into one)."""

from __future__ import annotations

from typing import Any

from ..wire import Qos

INFINITE = {"sec": 9223372036, "nsec": 854775807}


def _duration(ns: int) -> dict[str, int]:
    if ns <= 0 or ns >= 9223372036854775807:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def profile_dict(qos: Qos) -> dict[str, Any]:
    """A QoS profile as the rosbag2 mapping."""
    return {
        "history": qos.history,
        "depth": int(qos.depth),
        "reliability": qos.reliability,
        "durability": qos.durability,
        "deadline": _duration(qos.deadline_ns),
        "lifespan": _duration(qos.lifespan_ns),
        "liveliness": qos.liveliness,
        "liveliness_lease_duration": _duration(qos.liveliness_lease_duration_ns),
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
