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

NODES = ("plant", "controller", "loop", "excitation", "estimator", "recorder", "player", "designer")
#: the example robot (issue 12), a loop that is not clid's: name -> module of clid_ros.examples
EXAMPLE_MODULES = {"example_joints": "joints", "example_pid": "pid_controller",
                   "example_base": "mobile_base"}  # fmt: skip
EXAMPLES = tuple(EXAMPLE_MODULES)


def _quiet_exit(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def run(name: str) -> int:
    if name not in NODES and name not in EXAMPLES:
        print(f"unknown node {name!r}; expected one of {', '.join(NODES + EXAMPLES)}",
              file=sys.stderr)  # fmt: skip
        return 2
    signal.signal(signal.SIGINT, _quiet_exit)
    if name in EXAMPLES:
        module = importlib.import_module(f"clid_ros.examples.{EXAMPLE_MODULES[name]}")
    else:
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


def designer() -> int:
    return run("designer")


def example_joints() -> int:
    return run("example_joints")


def example_pid() -> int:
    return run("example_pid")


def example_base() -> int:
    return run("example_base")


if __name__ == "__main__":
    sys.exit(run(sys.argv[1] if len(sys.argv) > 1 else ""))
