"""Node entry points that stay quiet on Ctrl-C even while the node is still importing rclpy.

``python -m clid_ros.nodes.run <node> --ros-args …`` (what ``clid launch`` starts) and the
``ros2 run clid_ros <node>`` console scripts come here: a SIGINT before ``rclpy.init`` installs
its own handler ends the process with status 130 instead of a KeyboardInterrupt traceback.
"""

from __future__ import annotations

import importlib
import signal
import sys
from types import FrameType

NODES = ("plant", "controller", "loop", "excitation", "estimator", "recorder", "player")


def _quiet_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def run(name: str) -> int:
    if name not in NODES:
        print(f"unknown node {name!r}; expected one of {', '.join(NODES)}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGINT, _quiet_exit)
    module = importlib.import_module(f"clid_ros.nodes.{name}")
    return int(module.main())


def plant() -> int:
    return run("plant")


def controller() -> int:
    return run("controller")


def loop() -> int:
    return run("loop")


def excitation() -> int:
    return run("excitation")


def estimator() -> int:
    return run("estimator")


def recorder() -> int:
    return run("recorder")


def player() -> int:
    return run("player")


if __name__ == "__main__":
    sys.exit(run(sys.argv[1] if len(sys.argv) > 1 else ""))
