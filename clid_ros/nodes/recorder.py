"""``recorder`` node: record topics to an MCAP file in rosbag2's layout.

Subscribes raw (serialised CDR, no decode/re-encode) to ``topics`` (default: every clid topic,
including the controller description, the estimator outputs and ``/diagnostics``) and writes each
message with ``log_time`` = receive time (node clock) and ``publish_time`` = the sample time (the
header stamp of stamped messages; the receive time otherwise). The channel's offered QoS (from the
publishers found in the graph) goes into the channel metadata.

Crash safety: chunks are flushed to the file at least every ``flush_period`` seconds (0.5 s by
default), also when no message arrives, so a SIGKILL loses at most the last second; SIGINT / SIGTERM
close the file with its summary section and the ``rosbag2`` metadata record.

A write that fails (disk full) ends the node: one ERROR line naming the file and the errno,
the file released (what was flushed stays readable), exit status 1 — ``clid launch`` reports it.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from .. import wire
from ..bag.errors import BagError
from ..bag.qos import profile_dict
from ..bag.writer import BagWriter
from ..settings import RecorderSettings
from . import common as c

#: the message classes of the clid topics' types
TYPE_CLASSES: dict[str, type] = {
    wire.JOINT_STATE: JointState,
    wire.STRING: String,
    wire.FLOAT64_MULTI_ARRAY: Float64MultiArray,
    wire.DIAGNOSTIC_ARRAY: DiagnosticArray,
}
#: the recorder's history depth on the latched topics (controller description, results): a
#: controller that switches, an estimator that publishes one result per law, publish several
#: messages on them, and a depth-1 reader keeps only the last one it has not yet taken (the
#: publishers' depth 1 still gives a late-joining recorder only their last message)
LATCHED_DEPTH = 1000
#: default topics (absolute names, as recorded) and their specs
CLID_TOPICS: dict[str, wire.TopicSpec] = {wire.absolute(t.name): t for t in wire.TOPICS}


class RecorderNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("recorder", **kwargs)
        self.done = False
        rs = self.settings = c.declare_settings(self, RecorderSettings)
        path, topics, flush = rs.path, rs.topics, rs.flush_period
        if not path:
            raise BagError("recorder: parameter 'path' (the output .mcap file) is required")
        wanted = list(topics) if topics else list(CLID_TOPICS)
        unknown = [t for t in wanted if t not in CLID_TOPICS]
        if unknown:
            raise BagError(f"recorder: cannot record {unknown}: only clid topics "
                           f"{sorted(CLID_TOPICS)} have known types")  # fmt: skip
        self.writer = BagWriter(Path(path), compression=rs.compression, chunk_size=rs.chunk_size,
                                flush_period=flush, fsync=rs.fsync)  # fmt: skip
        self.received: dict[str, int] = {t: 0 for t in wanted}
        self.closed = False
        self.error: str | None = None
        self.exit_code = 0
        self.subs: dict[str, Any] = {}
        gates = {wire.absolute(wire.TOPIC_Y), wire.absolute(wire.TOPIC_U)}
        self.awaited = [t for t in rs.wait_for_publishers or [] if t in wanted]
        #: the loop topics subscribed late: only once this participant knows their writers too
        self._gates = sorted(gates & set(wanted)) if self.awaited else []
        for topic in wanted:
            if not (self.awaited and topic in gates):
                self._subscribe(topic)
        self._wait_timer = None
        if self.awaited:  # the loop's topics once every awaited topic has its publisher
            self._wait_timer = self.create_timer(0.01, self._subscribe_loop_when_matched)
        self._wanted = wanted
        self.pub_status = self.create_publisher(String, wire.status_topic("recorder"),
                                                c.LATCHED_QOS)  # fmt: skip
        self.create_timer(flush, self.periodic_flush)
        self.create_timer(0.5, self.publish_status)
        self.get_logger().info(f"recording {len(wanted)} topics to {path}")

    def _subscribe(self, topic: str) -> None:
        spec = CLID_TOPICS[topic]
        qos = spec.qos
        if qos.durability == "transient_local":  # every description / result, not the last one
            qos = replace(qos, depth=max(qos.depth, LATCHED_DEPTH))
        self.subs[topic] = self.create_subscription(
            TYPE_CLASSES[spec.type_name], topic, self._callback(topic, spec.type_name),
            c.qos_profile(qos), raw=True)  # fmt: skip

    def _subscribe_loop_when_matched(self) -> None:
        if self._wait_timer is None:
            return
        # the plant starts once it sees this node's clid/y reader; if this reader matches the
        # plant's writer only later, a volatile reader misses what came before. Creating the
        # loop's readers after the graph has their writers was meant to prevent that (one CI
        # run recorded 72 of 300 y); it does not always: a later first run after set-up still
        # recorded 103 of 1024 (not reproduced in 8 runs since). The cause is open.
        if all(self.subs[t].get_publisher_count() >= 1 for t in self.awaited) and all(
            self.count_publishers(t) >= 1 for t in self._gates
        ):
            self.destroy_timer(self._wait_timer)
            self._wait_timer = None
            for topic in self._wanted:
                if topic not in self.subs:
                    self._subscribe(topic)

    def _callback(self, topic: str, type_name: str) -> Any:
        def cb(data: bytes) -> None:
            if self.error is not None:
                return
            now = self.get_clock().now().nanoseconds
            self.received[topic] += 1
            try:
                if topic not in self.writer.counts:
                    infos = self.get_publishers_info_by_topic(topic)
                    self.writer.add_topic(
                        topic, type_name, [profile_dict(c.qos_data(i.qos_profile)) for i in infos]
                    )
                stamp = wire.header_stamp_ns(data) if type_name in wire.STAMPED_TYPES else None
                self.writer.write(topic, bytes(data), now, stamp if stamp is not None else now)
            except BagError as exc:
                self.fail(exc)

        return cb

    def periodic_flush(self) -> None:
        if self.error is not None:
            return
        try:
            self.writer.flush(self.get_clock().now().nanoseconds)
        except BagError as exc:
            self.fail(exc)

    def fail(self, exc: BagError) -> None:
        """A write failed: say it once, release the file, stop the node with status 1."""
        self.error = str(exc)
        self.get_logger().error(f"{exc}: recording stopped")
        self.close()
        self.exit_code = 1
        self.done = True

    def publish_status(self) -> None:
        self.pub_status.publish(c.json_msg({
            "node": "recorder",
            "state": "failed" if self.error else "closed" if self.closed else "recording",
            "error": self.error,
            "received": self.received, "written": self.writer.counts,
            "path": str(self.writer.path),
        }))  # fmt: skip

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.close()
        except BagError as exc:
            if self.error is None:
                self.error = str(exc)
                self.exit_code = 1
                self.get_logger().error(f"{exc}: the file has no summary section")
            return
        if self.error is None:
            self.get_logger().info(f"closed {self.writer.path}: {self.writer.counts}")

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return c.run_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
