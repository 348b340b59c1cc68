"""``player`` node: republish a recording to its topics with the original timing.

Publishes the recorded serialised messages as they are (no decode/re-encode), with the recorded
inter-message log-time spacing divided by ``rate`` (``rate: 0`` = as fast as it can publish).
Default topics: the loop signals and the controller description, so that a live estimator can
run on the replay. ``remap`` entries ``from:=to`` rename topics; ``loop: true`` repeats the
recording with every stamp shifted by the recording's length, so the estimator sees one
continuous run. Publishers use the recorded offered QoS (transient local for the description).

Start: once ``wait_for_subscribers`` subscribers of ``/clid/u`` (every estimator subscribes it)
are matched and every subscription the ROS graph shows on a replayed topic (of its type, with a
compatible QoS) is matched too, then 0.5 s more for the subscribers' side of the match (not
observable from here).

End: "replay complete" only once every matched subscriber has acknowledged every message of
every topic (reliable delivery done; a subscriber that leaves stops counting). A flood
(``rate: 0``) overruns a busy subscriber's transport queue: the lost samples are sent again
through the DDS repair (measured with Fast DDS: at most 256 samples per topic per heartbeat, one
heartbeat every 3 s: 410 of 1024 samples lost took two rounds, 6 s). The player stays until
that is done: exiting earlier (it waited at most 5 s per topic before) loses the rest for good,
and an estimator then never reaches its sample count.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSCompatibility, qos_check_compatible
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
#: s between two "waiting for ..." log lines (start and end waits)
WAIT_LOG_PERIOD = 5.0
#: s that one acknowledgement check may block the timer callback (per topic)
ACK_POLL = 0.05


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
        self.type_names: dict[str, str] = {}
        for m in self.messages:
            if m.topic not in self.pubs:
                cls = message_class(m.type_name)
                self.classes[m.topic] = cls
                self.type_names[m.topic] = m.type_name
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
        #: topics whose messages are not yet acknowledged by every subscriber (after the last)
        self.unacked: list[str] | None = None
        self.last_wait_log = time.monotonic()
        self.exit_code = 0
        self.create_timer(0.005, self.step)
        self.get_logger().info(
            f"replaying {len(self.messages)} messages of {len(self.pubs)} topics from "
            f"{self.path} at rate {self.rate or 'max'}{' (loop)' if self.loop else ''}"
        )

    def ready(self) -> bool:
        """``wait_for_subscribers`` subscribers of clid/u matched, and every subscription the ROS
        graph shows on a replayed topic matched too (:meth:`unmatched`), then a 0.5 s grace
        period for the subscribers' own side of the match."""
        if self.gate_pub is None or self.wait_for == 0:
            return True
        missing = self.unmatched()
        if self.gate_pub.get_subscription_count() < self.wait_for or missing:
            self.gate_since = None
            self.log_waiting(f"waiting for {self.wait_for} subscriber(s) of "
                             f"{self.gate_pub.topic_name}"
                             + (f" and for the subscriptions of {', '.join(missing)} to match"
                                if missing else ""))  # fmt: skip
            return False
        if self.gate_since is None:
            self.gate_since = time.monotonic()
        return time.monotonic() - self.gate_since >= 0.5

    def unmatched(self) -> list[str]:
        """Replayed topics with fewer matched subscriptions than the graph shows (of the topic's
        type, QoS compatible with its publisher): an estimator announces its clid/y reader
        before its clid/u one, but either may be matched here first."""
        out = []
        for topic, pub in self.pubs.items():
            name = pub.topic_name
            known = 0
            for info in self.get_subscriptions_info_by_topic(name):
                ok, _ = qos_check_compatible(pub.qos_profile, info.qos_profile)
                known += info.topic_type == self.type_names[topic] and ok != QoSCompatibility.ERROR
            if pub.get_subscription_count() < known:
                out.append(name)
        return out

    def log_waiting(self, what: str) -> None:
        now = time.monotonic()
        if now - self.last_wait_log >= WAIT_LOG_PERIOD:
            self.last_wait_log = now
            self.get_logger().info(what)

    def acknowledged(self) -> bool:
        """Whether every matched subscriber has acknowledged every message (checks each pending
        topic for up to ACK_POLL s, so that the timer callback returns and Ctrl-C is seen)."""
        if self.unacked is None:
            self.unacked = list(self.pubs)
            self.last_wait_log = time.monotonic()
        poll = c.seconds_to_duration(ACK_POLL)
        self.unacked = [t for t in self.unacked if not self.pubs[t].wait_for_all_acked(poll)]
        if self.unacked:
            topics = ", ".join(self.pubs[t].topic_name for t in self.unacked)
            self.log_waiting(f"published {self.published} messages; waiting for the subscribers "
                             f"of {topics} to acknowledge them (lost samples are sent again by "
                             "the DDS repair)")  # fmt: skip
        return not self.unacked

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
            if not self.acknowledged():
                return
            self.pub_status.publish(c.json_msg({"node": "player", "state": "complete",
                                                "published": self.published}))  # fmt: skip
            self.get_logger().info(f"replay complete: {self.published} messages")
            self.done = True

    def destroy_node(self) -> None:
        if self.unacked and not self.done:  # Ctrl-C while subscribers still lacked messages
            self.get_logger().warning(
                f"replay interrupted: {self.published} messages published, not all acknowledged "
                f"on {', '.join(self.unacked)}"
            )
            self.exit_code = 1
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return c.run_node(PlayerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
