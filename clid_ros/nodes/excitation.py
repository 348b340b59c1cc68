"""``excitation`` node: PRBS or multisine samples on ``clid/excitation`` (JointState ``["x"]``).

Runtime control: the ``~/enable`` service (std_srvs/SetBool) and the ``enabled`` and ``amplitude``
parameters; a change applies from the next generated sample. While disabled the output is 0 (the
offset) and the sequence keeps advancing, so the signal stays a function of the sample index.

* **lockstep**: once ``wait_for_subscribers`` subscribers are matched, the samples ``x(k)``
  (stamps ``k·T``) are published up to ``lookahead`` samples ahead of the plant, whose progress
  comes from its status topic (every 256 samples): the excitation is never on the loop's
  critical path and costs no callback per sample. A runtime change (``~/enable``, ``amplitude``)
  applies from the next sample not yet published; the service reply names it.
* **realtime**: samples on the grid ``t_e0 + k·T``, each stamped with its instant. With
  ``realtime_anchor`` = ``plant`` (default) ``t_e0`` is the plant's first sampling instant
  ``t0`` (from its latched status), so ``x(k)`` carries the stamp of ``y(k)`` — the loop gets
  the same excitation sample by sample as ``clid simulate`` — and ``samples`` counts from
  there; with ``own``, ``t_e0`` is when the subscribers were matched (an excitation for a loop
  without the clid plant node). With ``realtime_lookahead`` = L > 0
  (default 0.05 s) a timer every L/4 publishes every sample due up to L ahead, so the node wakes
  at 80 Hz (instead of 1 kHz at T = 1 ms) and the sample is at the controller before its
  instant; the clid
  controller applies each sample from its stamp on (zero-order hold at the measurement instant).
  A consumer that applies a sample when it arrives needs L = 0: one sample per period, published
  at its instant. A runtime change applies from the next sample not yet published (at most L
  later); the service reply names it.
"""

from __future__ import annotations

import json
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from .. import wire
from ..core.errors import ClidError
from ..settings import ExcitationSettings, spec_of
from . import common as c


class ExcitationNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("excitation", **kwargs)
        self.done = False
        # the amplitude's default is the scenario's: declared once the scenario is built
        es = self.settings = c.declare_settings(self, ExcitationSettings, skip=("amplitude",))
        self.mode = es.mode
        self.wait_for = es.wait_for_subscribers
        try:
            self.setup = es.build_setup(es.excitation_overrides() or None)
        except ClidError as exc:
            self.get_logger().fatal(f"invalid excitation settings: {exc}")
            raise
        self.exc = self.setup.excitation
        es.amplitude = c.declare_setting(self, spec_of(es, "amplitude")[1],
                                         float(self.exc.amplitude))  # fmt: skip
        self.exc.amplitude = es.amplitude
        self.exc.enabled = es.enabled
        c.watch_settings(self, es, self._apply_settings)
        self.ts_ns = c.seconds_to_ns(self.setup.sample_time)
        self.samples = self.setup.samples if es.samples == 0 else es.samples
        self.k = 0
        self.plant_k = 0  # samples the plant has completed (lockstep, from its status)
        self.started = False
        self.pub = self.create_publisher(JointState, c.TOPIC_X, c.LOOP_QOS)
        self.encoder = wire.JointStateEncoder(wire.X_CHANNELS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        self.lookahead = es.lookahead
        self.rt_lookahead_ns = c.seconds_to_ns(es.realtime_lookahead)
        self.rt_anchor = es.realtime_anchor
        self.t_e0_ns = 0
        self.plant_t0_ns: int | None = None
        self.grid_started = False
        if self.mode == "lockstep" or self.rt_anchor == "plant":
            self.create_subscription(String, wire.status_topic("plant"), self.on_plant_status,
                                     c.LATCHED_QOS)  # fmt: skip
        self.start_timer = self.create_timer(0.01, self.try_start)

    def _apply_settings(self, names: list[str]) -> None:
        for name in names:
            if name == "amplitude":
                self.exc.amplitude = float(self.settings.amplitude)  # type: ignore[arg-type]
            elif name == "enabled":
                self.exc.enabled = bool(self.settings.enabled)
            else:
                continue
            self.get_logger().info(f"{name} set to {getattr(self.settings, name)} from sample "
                                   f"{self.k}")  # fmt: skip

    def on_enable(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        self.set_parameters([Parameter("enabled", Parameter.Type.BOOL, bool(req.data))])
        resp.success = True
        resp.message = f"excitation {'on' if req.data else 'off'} from sample {self.k}"
        return resp

    def emit(self, stamp_ns: int) -> None:
        self.pub.publish(self.encoder.encode(stamp_ns, (self.exc.next(),)))
        self.k += 1

    def try_start(self) -> None:
        if self.pub.get_subscription_count() < self.wait_for:
            return
        self.start_timer.cancel()
        self.started = True
        if self.mode == "realtime":
            if self.rt_anchor == "own":
                self.start_grid(self.get_clock().now().nanoseconds)
            elif self.plant_t0_ns is not None:
                self.start_grid(self.plant_t0_ns)
            else:
                self.get_logger().info("waiting for the plant's first sampling instant "
                                       "(clid/status/plant)")  # fmt: skip
            return
        self.pump()

    def start_grid(self, t0_ns: int) -> None:
        """Real time: samples at ``t0_ns + k·T`` from now on. With a look-ahead L the timer
        runs every L/4 (each sample goes out at least 3L/4 before its instant, whatever the
        sample period); without, it runs at the sample period, phased on the grid."""
        if self.grid_started:
            return
        self.grid_started = True
        self.t_e0_ns = t0_ns
        if self.rt_lookahead_ns > 0:
            self.create_timer(self.rt_lookahead_ns / 4e9, self.on_tick)
            self.on_tick()
            return
        delay = (t0_ns - self.get_clock().now().nanoseconds) / 1e9
        if delay <= 0:
            self._periodic()
            return
        self._phase_timer: Timer | None = self.create_timer(delay, self._periodic)

    def _periodic(self) -> None:
        timer: Timer | None = getattr(self, "_phase_timer", None)
        if timer is not None:
            timer.cancel()
            self._phase_timer = None
        self.create_timer(self.setup.sample_time, self.on_tick)
        self.on_tick()

    def on_plant_status(self, msg: String) -> None:
        try:
            status = json.loads(msg.data)
            sample = int(status.get("sample", 0))
            t0 = status.get("t0_ns")
        except (ValueError, TypeError, AttributeError):
            return
        if self.mode == "realtime":
            if isinstance(t0, int) and self.plant_t0_ns is None:
                self.plant_t0_ns = t0
                if self.started:
                    self.start_grid(t0)
            return
        self.plant_k = max(self.plant_k, sample)
        self.pump()

    def pump(self) -> None:
        """Publish every sample up to ``lookahead`` ahead of the plant."""
        if not self.started:
            return
        while self.k < self.plant_k + self.lookahead and not (0 < self.samples <= self.k):
            self.emit(self.k * self.ts_ns)

    def on_tick(self) -> None:
        """Real time: publish every sample whose instant is at most ``realtime_lookahead``
        ahead (a late timer catches up: no grid point is skipped)."""
        horizon = self.get_clock().now().nanoseconds + self.rt_lookahead_ns
        while not (0 < self.samples <= self.k):
            stamp = self.t_e0_ns + self.k * self.ts_ns
            if stamp > horizon:
                return
            self.emit(stamp)


def main(args: list[str] | None = None) -> int:
    return c.run_node(ExcitationNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
