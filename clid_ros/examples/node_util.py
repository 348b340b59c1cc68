"""What the example nodes share: parameter declaration, command checks, the status topic."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from std_msgs.msg import String

from ..core.errors import ParameterError
from ..nodes import common as c
from .models import FloatArray

#: publishers: reliable, volatile, depth 10 (rclpy's default profile; ros2_control's too)
QOS = 10
#: subscriptions: the same with a deeper reader history, so that a node stalled for up to 100
#: samples on a loaded machine takes every message late rather than losing some (with depth 10
#: the PID lost states, seen 1 run in 3 at load 5 on 2 cores); depth is no QoS-compatibility
#: criterion, any publisher of the same reliability and durability matches
SUB_QOS = 100


def declare(node: Node, name: str, default: Any, description: str, *,
            read_only: bool = True) -> Any:  # fmt: skip
    """Declare a parameter with its description (read-only unless it is runtime-changeable)
    and return its value."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    return node.declare_parameter(name, default, desc).value


def check_rate(rate: float) -> int:
    """The period in integer ns of a rate in Hz (> 0)."""
    if not (np.isfinite(rate) and rate > 0.0):
        raise ParameterError(f"rate must be finite and > 0 Hz, got {rate!r}")
    return round(1e9 / rate)


def check_names(param: str, names: Sequence[str], n: int | None = None) -> list[str]:
    names = list(names)
    if not names or len(set(names)) != len(names) or any(not s for s in names):
        raise ParameterError(f"{param} must be distinct non-empty names, got {names!r}")
    if n is not None and len(names) != n:
        raise ParameterError(f"{param} must have {n} names, got {len(names)}")
    return names


def float_array(data: Sequence[float], n: int) -> FloatArray | str:
    """``data`` as ``n`` finite floats, or the reason it is not."""
    if len(data) != n:
        return f"{len(data)} values, expected {n}"
    arr = np.array(data, dtype=float)
    if not np.all(np.isfinite(arr)):
        return f"non-finite value in {arr.tolist()}"
    return arr


class Status:
    """The node's counters as JSON on ``~/status`` (std_msgs/String, transient local), published
    every ``period`` s and once more at the end."""

    def __init__(self, node: Node, fields: Callable[[], dict[str, Any]],
                 period: float = 1.0) -> None:  # fmt: skip
        self.fields = fields
        self.pub = node.create_publisher(String, "~/status", c.LATCHED_QOS)
        node.create_timer(period, self.publish)

    def publish(self) -> None:
        self.pub.publish(String(data=json.dumps(self.fields())))


class SimulatorNode(Node):
    """What the simulated robots (``example_joints``, ``example_base``) share: their counters on
    ``~/status`` and the final line they log (their ``__init__`` sets ``sampler``,
    ``hold``, ``bad_commands`` and ``status``)."""

    sampler: Any
    hold: Any
    bad_commands: int
    status: Status

    def status_fields(self) -> dict[str, object]:
        return {
            "node": self.get_name(), "instants": self.sampler.k, "t0_ns": self.sampler.t0_ns,
            "commands": self.hold.received, "late": self.hold.late,
            "superseded": self.hold.superseded, "bad_commands": self.bad_commands,
        }  # fmt: skip

    def destroy_node(self) -> None:
        self.sampler.stop()
        f = self.status_fields()
        self.get_logger().info(
            f"{f['instants']} instants, {f['commands']} commands, {f['late']} late, "
            f"{f['superseded']} superseded, {f['bad_commands']} bad"
        )
        self.status.publish()
        super().destroy_node()
