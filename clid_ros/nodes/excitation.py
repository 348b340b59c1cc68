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
import math
from typing import Any

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.timer import Timer
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import SetBool

from ..core.errors import ClidError
from . import common as c
from .scenario_params import declare_scenario, setup_from_params


class ExcitationNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("excitation", **kwargs)
        self.done = False
        p = declare_scenario(self)
        self.mode = p["mode"]
        self.wait_for = c.declare(self, "wait_for_subscribers", 1,
                                  "subscribers of clid/excitation to wait for before x(0)",
                                  int_range=(0, 64))  # fmt: skip
        over: dict[str, Any] = {}
        kind = c.declare(self, "kind", "", "prbs | multisine ('' = the scenario's)",
                         read_only=True)  # fmt: skip
        for key, typ, desc in (
            ("registers", c.INTEGER, "PRBS shift-register length n (period 2^n - 1)"),
            ("divider", c.INTEGER, "PRBS frequency divider p (switching every p samples)"),
            ("period", c.INTEGER, "multisine period in samples"),
            ("k_max", c.INTEGER, "multisine highest harmonic"),
        ):
            v = c.declare(self, key, None, desc + " (unset = scenario's)", read_only=True,
                          type_=typ)  # fmt: skip
            if v is not None:
                over[key] = v
        harmonics = c.declare(self, "harmonics", "", "multisine grid: all | odd | odd-odd",
                              read_only=True)  # fmt: skip
        if harmonics:
            over["harmonics"] = harmonics
        if kind:
            over["kind"] = kind
        try:
            self.setup = setup_from_params(self, p, {"excitation": over} if over else None)
        except ClidError as exc:
            self.get_logger().fatal(f"invalid excitation settings: {exc}")
            raise
        self.exc = self.setup.excitation
        amp0 = float(self.exc.amplitude)
        self.exc.amplitude = c.declare(self, "amplitude", amp0, "peak amplitude (runtime)",
                                       float_range=(1e-12, 1e12))  # fmt: skip
        self.exc.enabled = c.declare(self, "enabled", True, "excitation on/off (runtime)")
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)
        self.ts_ns = c.seconds_to_ns(self.setup.sample_time)
        self.samples = self.setup.samples if p["samples"] == 0 else p["samples"]
        self.k = 0
        self.plant_k = 0  # samples the plant has completed (lockstep, from its status)
        self.started = False
        self.pub = self.create_publisher(JointState, c.TOPIC_X, c.LOOP_QOS)
        self.create_service(SetBool, "~/enable", self.on_enable)
        self.lookahead = c.declare(self, "lookahead", 2048,
                                   "lockstep: samples published ahead of the plant",
                                   read_only=True, int_range=(1, 9000))  # fmt: skip
        self.rt_lookahead_ns = c.seconds_to_ns(c.declare(
            self, "realtime_lookahead", 0.05,
            "realtime: publish samples up to this many seconds ahead of their instant (0 = each "
            "at its instant)", read_only=True, float_range=(0.0, 10.0)))  # fmt: skip
        self.rt_anchor = c.declare(self, "realtime_anchor", "plant",
                                   "realtime: grid origin, 'plant' (its first sampling instant, "
                                   "from clid/status/plant) or 'own' (when matched)",
                                   read_only=True)  # fmt: skip
        if self.rt_anchor not in ("plant", "own"):
            raise ClidError(f"realtime_anchor must be 'plant' or 'own', got {self.rt_anchor!r}")
        self.t_e0_ns = 0
        self.plant_t0_ns: int | None = None
        self.grid_started = False
        if self.mode == "lockstep" or self.rt_anchor == "plant":
            self.create_subscription(String, c.TOPIC_STATUS + "/plant", self.on_plant_status,
                                     c.LATCHED_QOS)  # fmt: skip
        self.start_timer = self.create_timer(0.01, self.try_start)

    def _check_params(self, params: list[Parameter]) -> c.SetParametersResult:
        for prm in params:
            if prm.name == "amplitude" and not (
                isinstance(prm.value, float) and math.isfinite(prm.value) and prm.value > 0
            ):
                return c.reject(f"amplitude must be a finite number > 0, got {prm.value!r}")
            if prm.name == "enabled" and not isinstance(prm.value, bool):
                return c.reject(f"enabled must be a bool, got {prm.value!r}")
        return c.accept()

    def _apply_params(self, params: list[Parameter]) -> None:
        for prm in params:
            if prm.name == "amplitude":
                self.exc.amplitude = float(prm.value)
            elif prm.name == "enabled":
                self.exc.enabled = bool(prm.value)
            else:
                continue
            self.get_logger().info(f"{prm.name} set to {prm.value} from sample {self.k}")

    def on_enable(self, req: SetBool.Request, resp: SetBool.Response) -> SetBool.Response:
        self.set_parameters([Parameter("enabled", Parameter.Type.BOOL, bool(req.data))])
        resp.success = True
        resp.message = f"excitation {'on' if req.data else 'off'} from sample {self.k}"
        return resp

    def emit(self, stamp_ns: int) -> None:
        x = self.exc.next()
        self.pub.publish(c.encode_sample(stamp_ns, ("x",), (x,)))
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
        timer = getattr(self, "_phase_timer", None)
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
