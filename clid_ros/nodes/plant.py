"""``plant`` node: the scenario's simulated plant, one sample per controller answer.

Publishes ``clid/y`` (JointState ``["y", "u_applied", "held"]``, stamp = sample time: the
output, the input applied over the period that ended at the stamp, and 1.0 when that was an
earlier input held because the answer was late) and subscribes ``clid/u``.

* **lockstep** (default): publishes ``y(0)`` once ``wait_for_subscribers`` subscribers are matched,
  then ``y(k+1)`` as soon as the controller's ``u(k)`` (same stamp as ``y(k)``) arrives; stamps are
  ``k·T`` from 0. Deterministic: the same numbers as ``clid simulate``.
* **realtime**: after the same wait and the controller's description (published once the
  controller's own consumers are matched) and ``realtime_start_delay`` more seconds (discovery
  settles), a sampler thread sleeps until each instant
  ``t0 + k·T`` (system clock, the node clock without sim time), applies the latest ``u``
  (zero-order hold; a missing answer is counted as late and the previous input is held),
  samples ``y`` and stamps it with that instant.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from .. import wire
from ..core.closedloop import PlantStep
from ..core.errors import ClidError
from ..core.scenarios import Setup
from ..runtime import sched
from ..settings import PlantSettings
from . import common as c

#: lockstep: the plant also publishes its status every this many samples
STATUS_EVERY = 256
#: real time: the answer latencies kept for the final status (the last this many samples)
LATENCY_KEEP = 1 << 16


class LatencyRing:
    """The last :data:`LATENCY_KEEP` delays [ns] of one hop; :meth:`stats` gives p50 / p99 /
    max in µs and the count (computed once, for the final status: a percentile over 65,536
    values holds the interpreter ~1 ms, too long beside a 1 kHz sampler thread)."""

    def __init__(self) -> None:
        self.values = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self.n = 0

    def add(self, ns: int) -> None:
        self.values[self.n % LATENCY_KEEP] = ns
        self.n += 1

    def stats(self) -> dict[str, float] | None:
        if self.n == 0:
            return None
        v = self.values[: min(self.n, LATENCY_KEEP)] / 1e3
        return {"p50_us": float(np.percentile(v, 50)), "p99_us": float(np.percentile(v, 99)),
                "max_us": float(v.max()), "n": int(v.size)}  # fmt: skip


class PlantNode(Node):
    """The plant; :class:`clid_ros.nodes.loop.LoopNode` extends it with the controller in the
    same process (the hooks ``_declare``, ``_connect_inputs``, ``_inputs_ready``,
    ``_start_lockstep``, ``rt_sample``)."""

    NODE_NAME = "plant"
    #: the process ends once the last sample is done (the loop node stays: it publishes clid/u
    #: and the latched description, which a subscriber may not have received yet)
    EXIT_WHEN_FINISHED = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        self.done = False
        self.finished = False
        self.exit_code = 0
        s = self.settings = self._declare()
        self.mode: str = s.mode
        self.wait_for = s.wait_for_subscribers
        self.start_delay = s.realtime_start_delay
        self.samples = self.setup.samples if s.samples == 0 else s.samples
        self.ts_ns = c.seconds_to_ns(self.setup.sample_time)
        self.k = 0
        self.started = False
        self.loop = PlantStep(self.setup.plant, hold_fraction=s.hold_fraction, seed=s.seed)
        #: bytes on clid/u that are no JointState: counted (status bad_messages), dropped
        self.decoder = c.LoopDecoder(c.LogLimiter(self.get_logger().warning))
        self.encoder = wire.JointStateEncoder(wire.Y_CHANNELS)
        self.late_u = 0
        self.unexpected_u = 0
        self._u_pending: tuple[int, float] | None = None  # realtime: (stamp, u) of the latest
        self._lock = threading.Lock()
        self.rt_started = False
        self.t0_ns = 0
        #: real time: sample instant -> y published, and -> the answer to it at the plant [ns]
        self.sample_delay = LatencyRing()
        self.answer_delay = LatencyRing()
        self.pub_y = self.create_publisher(JointState, c.TOPIC_Y, c.LOOP_QOS)
        self.pub_status = self.create_publisher(String, wire.status_topic("plant"), c.LATCHED_QOS)
        self._connect_inputs()
        # both clocks wait for the consumers first (nothing is published into the void)
        self.start_timer = self.create_timer(0.01, self.try_start)
        self.create_timer(0.5, self.publish_status)
        self.get_logger().info(
            f"plant {self.setup.name}: {self.mode}, T = {self.setup.sample_time} s, "
            f"{self.samples if self.samples > 0 else 'unlimited'} samples, seed {s.seed}"
        )

    # -- the hooks of the loop node -------------------------------------------------------------
    def _declare(self) -> PlantSettings:
        """Declare the settings and build ``self.setup``."""
        s = c.declare_settings(self, PlantSettings)
        try:
            self.setup: Setup = s.build_setup()
        except ClidError as exc:
            self.get_logger().fatal(f"cannot build the plant: {exc}")
            raise
        return s

    def _connect_inputs(self) -> None:
        """Subscribe the controller's answers and its description (its "ready")."""
        self.controller_ready = self.mode == "lockstep"
        self.create_subscription(String, c.TOPIC_CONTROLLER, self.on_description, c.LATCHED_QOS)
        self.sub_u = self.create_subscription(JointState, c.TOPIC_U, self.on_u, c.LOOP_QOS,
                                              raw=True)  # fmt: skip

    def _inputs_ready(self) -> bool:
        """The controller is there: its description (real time) and its answers' publisher."""
        return self.controller_ready and self.sub_u.get_publisher_count() >= 1

    def _start_lockstep(self) -> None:
        self.publish_y(0)

    def _status_extra(self) -> dict[str, Any]:
        """More fields of the status (and the final log line)."""
        return {}

    # -- helpers ----------------------------------------------------------------------------------
    def publish_y(self, stamp_ns: int) -> None:
        self.pub_y.publish(self.encoder.encode(stamp_ns, self.loop.measure()))

    def advance(self, u: float, late: bool = False) -> None:
        """The core's plant step (:class:`clid_ros.core.closedloop.PlantStep`: a non-finite u,
        or a late answer, holds the previous input)."""
        if self.loop.advance(u, late=late):
            held = self.loop.u_last
            self.get_logger().warning(
                f"non-finite plant input u = {u} at sample {self.k}: holding u = {held}"
            )

    def finish(self) -> None:
        extra = "".join(f", {v} {k}" for k, v in self._status_extra().items())
        self.get_logger().info(f"plant: {self.k} samples done ({self.late_u} late answers, "
                               f"{self.loop.held_answers} held, longest run "
                               f"{self.loop.longest_held_run}, {self.loop.nonfinite_u} "
                               f"non-finite u{extra})")  # fmt: skip
        self.finished = True
        self.publish_status(final=True)
        self.done = self.EXIT_WHEN_FINISHED

    def publish_status(self, final: bool = False) -> None:
        final = final or self.finished
        state = "complete" if final else ("running" if self.started else "waiting")
        status = {
            "node": "plant", "state": state, "sample": self.k, "samples": self.samples,
            "bad_u": self.loop.nonfinite_u, "late_u": self.late_u,
            "held_u": self.loop.held_answers, "longest_held_run": self.loop.longest_held_run,
            "unexpected_u": self.unexpected_u, "bad_messages": self.decoder.bad,
            "t0_ns": self.t0_ns if self.rt_started else None,
            "loop_process": "single" if self.NODE_NAME == "loop" else "split",
            **self._status_extra(),
        }  # fmt: skip
        if final and self.mode == "realtime":
            # per hop [µs]: the instant to y published (the sampler's wake-up), the instant to
            # the answer to y at the plant (split: its arrival; single: computed)
            status["latency"] = {"sample": self.sample_delay.stats(),
                                 "answer": self.answer_delay.stats()}  # fmt: skip
        self.pub_status.publish(c.json_msg(status))

    # -- lock-step ------------------------------------------------------------------------------
    def on_description(self, msg: String) -> None:
        self.controller_ready = True

    def try_start(self) -> None:
        if self.started or not self._inputs_ready():
            return
        if self.pub_y.get_subscription_count() < self.wait_for:
            return
        if (self.mode == "realtime"
                and self.pub_status.get_subscription_count()
                < self.settings.wait_for_status_subscribers):  # fmt: skip
            return  # the excitation must learn t0 before the first instant
        self.started = True
        self.start_timer.cancel()
        if self.mode == "realtime":
            # a sampler thread sleeps until each sample's instant (rclpy timers fire late and
            # drift); the executor thread keeps taking the controller's answers
            self.t0_ns = time.time_ns() + c.seconds_to_ns(self.start_delay)
            self.rt_started = True
            self.publish_status()  # t0: the excitation puts its samples on the same grid
            self._sampler = threading.Thread(target=self._sample_loop, daemon=True)
            self._sampler.start()
            return
        self._start_lockstep()

    def on_u(self, data: bytes) -> None:
        got = self.decoder.channels("u", data)
        if got is None:
            return
        stamp, vals = got
        u = vals.get("u", math.nan)
        if self.mode == "realtime":
            self.answer_delay.add(time.time_ns() - stamp)
            with self._lock:
                self._u_pending = (stamp, u)
            return
        if not self.started or stamp != self.k * self.ts_ns:
            self.unexpected_u += 1
            self.get_logger().warning(
                f"ignoring u stamped {stamp} ns: waiting for the answer to sample {self.k}"
            )
            return
        self.advance(u)
        self.k += 1
        if 0 < self.samples <= self.k:
            self.finish()
            return
        if self.k % STATUS_EVERY == 0:
            self.publish_status()  # progress for the excitation's look-ahead and the launcher
        self.publish_y(self.k * self.ts_ns)

    # -- real time --------------------------------------------------------------------------------
    def _sample_loop(self) -> None:
        """Real-time sampling: sleep until ``t0 + k·T``, then take the sample. A sample whose
        instant has passed is taken at once (never skipped: the plant is a discrete-time
        system and every k must happen)."""
        sched.set_timer_slack(1000)  # wake within ~10 µs of the instant, not ~60
        while not self.done and not self.finished:
            due = self.t0_ns + self.k * self.ts_ns
            wait = (due - time.time_ns()) / 1e9
            if wait > 0:
                time.sleep(wait)
            with self._lock:
                if self.done or self.finished:
                    return
                if 0 < self.samples <= self.k:
                    self.finish()
                    return
                self.rt_sample()

    def destroy_node(self) -> None:
        """Stop the sampler thread before the node (and its publishers) go away."""
        self.done = True
        sampler = getattr(self, "_sampler", None)
        if sampler is not None:
            sampler.join(timeout=2.0)
        super().destroy_node()

    def rt_sample(self) -> None:
        """One real-time sample (called with ``self._lock`` held)."""
        if self.k > 0:
            pending = self._u_pending
            if pending is None:  # no answer since the last instant: hold the previous input
                self.late_u += 1
                self.advance(math.nan, late=True)
            elif pending[0] != self.t0_ns + (self.k - 1) * self.ts_ns:
                self.late_u += 1  # an older answer that came late: applied now (ZOH)
                self.advance(pending[1], late=True)
            else:
                self.advance(pending[1])
            self._u_pending = None
        stamp = self.t0_ns + self.k * self.ts_ns
        self.publish_y(stamp)
        self.sample_delay.add(time.time_ns() - stamp)
        self.k += 1


def main(args: list[str] | None = None) -> int:
    return c.run_node(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
