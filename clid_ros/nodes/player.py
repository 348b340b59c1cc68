"""``player`` node: republish a recording to its topics with the original timing.

Publishes the recorded serialised messages as they are (no decode/re-encode), with the recorded
inter-message log-time spacing divided by ``rate`` (``rate: 0`` = as fast as the subscribers
acknowledge). Default topics: the loop signals and the controller description, so that a live
estimator can run on the replay. ``remap`` entries ``from:=to`` rename topics; ``loop: true``
repeats the recording with every stamp shifted by the recording's length, so the estimator sees
one continuous run. Publishers use the recorded offered QoS (transient local for the
description). Waits for ``wait_for_subscribers`` subscribers on ``/clid/u`` (every estimator
subscribes it), then 0.5 s more, before the first message.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String

from ..bag.errors import BagError
from ..bag.msgdefs import split_type
from ..bag.reader import BagMessage, ReadReport, check_mcap, read_bag
from ..settings import PlayerSettings
from ..wire import (
    LATCHED_QOS,
    TOPIC_CONTROLLER,
    TOPIC_U,
    TOPIC_X,
    TOPIC_Y,
    TOPICS,
    absolute,
    status_topic,
)
from . import common as c

DEFAULT_TOPICS = [absolute(t) for t in (TOPIC_Y, TOPIC_U, TOPIC_X, TOPIC_CONTROLLER)]
#: published once (not again on each loop) with the latched QoS
LATCHED_TOPICS = {absolute(t.name) for t in TOPICS if t.qos == LATCHED_QOS}


def message_class(type_name: str) -> Any:
    pkg, name = split_type(type_name)
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError) as exc:
        raise BagError(f"message type {type_name} is not installed here") from exc


class PlayerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("player", **kwargs)
        self.done = False
        ps = self.settings = c.declare_settings(self, PlayerSettings)
        self.path, self.rate, self.loop = ps.path, ps.rate, ps.loop
        topics, remaps, self.wait_for = ps.topics, ps.remap, ps.wait_for_subscribers
        if not self.path:
            raise BagError("player: parameter 'path' (the .mcap file) is required")
        check_mcap(self.path)
        self.topics = set(topics) if topics else set(DEFAULT_TOPICS)
        self.remap: dict[str, str] = {}
        for entry in remaps or []:
            if ":=" not in entry:
                raise BagError(f"player: remap entries are 'from:=to', got {entry!r}")
            a, b = entry.split(":=", 1)
            self.remap["/" + a.lstrip("/")] = "/" + b.lstrip("/")
        report = ReadReport(path=Path(self.path), size=0)
        self.messages: list[BagMessage] = list(read_bag(self.path, topics=self.topics,
                                                        report=report))  # fmt: skip
        if not report.complete:
            self.get_logger().warning(f"{self.path}: {report.describe()}")
        if not self.messages:
            raise BagError(f"player: {self.path} has none of the topics {sorted(self.topics)}")
        self.pubs: dict[str, Any] = {}
        self.classes: dict[str, Any] = {}
        for m in self.messages:
            if m.topic not in self.pubs:
                cls = message_class(m.type_name)
                self.classes[m.topic] = cls
                qos = c.LATCHED_QOS if m.topic in LATCHED_TOPICS else c.LOOP_QOS
                self.pubs[m.topic] = self.create_publisher(cls, self.remap.get(m.topic, m.topic),
                                                           qos)  # fmt: skip
        self.pub_status = self.create_publisher(String, status_topic("player"), c.LATCHED_QOS)
        # every estimator subscribes clid/u (whatever its y_source): wait on that topic
        self.gate_pub = self.pubs.get(absolute(TOPIC_U)) or self.pubs.get(absolute(TOPIC_Y))
        self.gate_since: float | None = None
        span = self.messages[-1].log_time - self.messages[0].log_time
        stamps = [m.publish_time for m in self.messages if m.topic == absolute(TOPIC_Y)]
        period = (stamps[1] - stamps[0]) if len(stamps) > 1 else 1
        self.loop_shift = max(span, (stamps[-1] - stamps[0]) if stamps else 0) + period
        self.index = 0
        self.iteration = 0
        self.published = 0
        self.t0_wall: float | None = None
        self.create_timer(0.005, self.step)
        self.get_logger().info(
            f"replaying {len(self.messages)} messages of {len(self.pubs)} topics from "
            f"{self.path} at rate {self.rate or 'max'}{' (loop)' if self.loop else ''}"
        )

    def ready(self) -> bool:
        """``wait_for_subscribers`` subscribers on clid/u, then a 0.5 s grace period so that the
        same nodes' other subscriptions (clid/y, the description) are matched too."""
        if self.gate_pub is None or self.wait_for == 0:
            return True
        if self.gate_pub.get_subscription_count() < self.wait_for:
            self.gate_since = None
            return False
        if self.gate_since is None:
            self.gate_since = time.monotonic()
        return time.monotonic() - self.gate_since >= 0.5

    def shifted(self, m: BagMessage) -> bytes:
        if self.iteration == 0 or not hasattr(self.classes[m.topic], "header"):
            return m.data
        msg = deserialize_message(m.data, self.classes[m.topic])
        ns = c.stamp_to_ns(msg.header.stamp) + self.iteration * self.loop_shift
        msg.header.stamp = c.ns_to_stamp(ns)
        return bytes(serialize_message(msg))

    def step(self) -> None:
        if self.done:
            return
        if self.t0_wall is None:
            if not self.ready():
                return
            self.t0_wall = time.monotonic()
        first = self.messages[0].log_time
        budget = 2000  # messages per timer call at most (keeps the executor responsive)
        while budget and self.index < len(self.messages):
            m = self.messages[self.index]
            if self.rate > 0:
                due = self.t0_wall + (m.log_time - first) / 1e9 / self.rate
                if time.monotonic() < due:
                    return
            if self.iteration > 0 and m.topic in LATCHED_TOPICS:
                self.index += 1
                continue  # a latched description is published once
            pub = self.pubs[m.topic]
            pub.publish(self.shifted(m))
            self.published += 1
            self.index += 1
            budget -= 1
        if self.index >= len(self.messages):
            if self.loop:
                self.iteration += 1
                self.index = 0
                self.t0_wall = time.monotonic()
                return
            for topic, pub in self.pubs.items():
                if not pub.wait_for_all_acked(c.seconds_to_duration(5.0)):
                    self.get_logger().warning(f"not every subscriber acknowledged {topic}")
            self.pub_status.publish(c.json_msg({"node": "player", "state": "complete",
                                                "published": self.published}))  # fmt: skip
            self.get_logger().info(f"replay complete: {self.published} messages")
            self.done = True


def main(args: list[str] | None = None) -> int:
    return c.run_node(PlayerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
