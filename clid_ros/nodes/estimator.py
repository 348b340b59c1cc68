"""``estimator`` node: a recursive closed-loop estimator on the topic stream.

Subscribes ``clid/y`` (plant output) and ``clid/u`` (plant input, reference, excitation), pairs them
by stamp (:class:`clid_ros.core.alignment.SampleAligner`: gaps, duplicates, out-of-order and lost
samples are detected and counted; a gap of g samples feeds g missing samples so the time base stays
right), and runs :class:`clid_ros.core.estimators.Estimator` one sample at a time.

The controller (R, S, T) comes from the controller's latched description on
``clid/controller/description`` (``controller_source: topic``) or from the ``rst.*`` parameters;
``T = S`` is used for actuator injection.

Publishes the estimate (``clid/estimator/model``, ``clid/estimator/theta``), the closed-loop
prediction, the validation statistics every ``validate_every`` samples
(``clid/estimator/validation`` and ``/diagnostics``: OK when every validation test passes, WARN
when one fails or bad samples were seen, ERROR on divergence, a missing or inconsistent
controller), and after ``samples`` samples the final result (``clid/estimator/result``, the JSON of
``clid identify --json``).
"""

from __future__ import annotations

import json
import math
import time
from array import array
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from ..core.alignment import SampleAligner
from ..core.background import BackgroundValidator
from ..core.errors import ClidError
from ..core.estimators import Estimator, EstimatorConfig
from ..core.identification import result_dict
from ..core.poly import RST
from ..core.scenarios import scenario_spec
from ..core.validation import ValidationResult, validate
from ..settings import EstimatorSettings, SettingError, estimator_config
from ..wire import Float64MultiArrayEncoder, JointStateEncoder
from . import common as c

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
DIVERGENCE_LIMIT = 1e8
LATENCY_KEEP = 200_000
PREDICTION_NAMES = ("yhat", "eps0")


class EstimatorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("estimator", **kwargs)
        self.done = False
        self._declare()
        self.aligner: SampleAligner | None = None
        self.est: Estimator | None = None
        self.ctrl: RST | None = None
        self.ctrl_desc: dict[str, Any] | None = None
        self.injection: str | None = self.p_injection or None
        self.error: str | None = None
        self.buffer: list[tuple[int, dict[str, float], int]] = []
        # the kept history (validation), trimmed to `history` samples in batches
        self.hist_y = array("d")
        self.hist_r = array("d")
        self.hist_u = array("d")
        self.last_val: ValidationResult | None = None
        self.resets = 0
        self.finished = False
        self.ignored_after_finish = 0
        self.bad_input_events = 0
        self.last_stamp = 0
        self.t_start: float | None = None
        # latency sample stamp -> estimate published [ns], and stamp -> its message received,
        # last LATENCY_KEEP samples (system clock, as the real-time plant's stamps)
        self.latency = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self.arrival = np.zeros(LATENCY_KEEP, dtype=np.int64)
        self._t_recv = 0
        # serialisers of the estimate's messages (the parameter names are fixed per estimator)
        self._enc_model = JointStateEncoder([], with_velocity=True)
        self._enc_theta = Float64MultiArrayEncoder("theta:", 0)
        self.n_latency = 0

        # the first log call (rclpy sets up its /rosout path then: ~60 ms measured) and the
        # kernel's loading (or compiling) happen now, before any subscription exists
        cfg = self.config
        self.get_logger().info(
            f"estimator {cfg.algorithm} na={cfg.na} nb={cfg.nb} d={cfg.d}; controller from "
            + ("clid/controller/description" if self.p_source == "topic" else "parameters")
        )
        Estimator(self.config, RST.of([0.0], [1.0], [0.0])).run(np.zeros(3), np.zeros(3),
                                                                 np.zeros(3))  # fmt: skip
        self.pub_model = self.create_publisher(JointState, c.TOPIC_MODEL, c.OUTPUT_QOS)
        self.pub_theta = self.create_publisher(Float64MultiArray, c.TOPIC_THETA, c.OUTPUT_QOS)
        self.pub_pred = self.create_publisher(JointState, c.TOPIC_PREDICTION, c.OUTPUT_QOS)
        self.pub_val = self.create_publisher(JointState, c.TOPIC_VALIDATION, c.OUTPUT_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
        self.pub_result = self.create_publisher(String, c.TOPIC_RESULT, c.LATCHED_QOS)
        self.pub_status = self.create_publisher(String, c.TOPIC_STATUS + "/estimator",
                                                c.LATCHED_QOS)  # fmt: skip
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)
        if self.p_source == "topic":
            self.create_subscription(String, c.TOPIC_CONTROLLER, self.on_description,
                                     c.LATCHED_QOS)  # fmt: skip
        else:
            self._controller_from_params()
        self.create_timer(self.p_diag_period, self.publish_diagnostics)
        self.create_timer(0.5, self.publish_status)
        self.validator: BackgroundValidator | None = None
        if self.p_validate_bg:
            try:
                self.validator = BackgroundValidator()
                self.create_timer(0.05, self.collect_validation)
            except Exception as exc:  # the worker could not start: validate here, say so
                self.get_logger().warning(
                    f"validation worker unavailable ({type(exc).__name__}: {exc}): "
                    "validating in the node (the estimate waits for each validation)"
                )
        # the loop's subscriptions last: once they are matched the loop may start, and nothing
        # slow (type support loading, first log) may be left to do
        if self.p_y_source == "plant":
            self.create_subscription(JointState, c.TOPIC_Y, self.on_y, c.LOOP_QOS, raw=True)
        self.create_subscription(JointState, c.TOPIC_U, self.on_u, c.LOOP_QOS, raw=True)

    # -- parameters ---------------------------------------------------------------------------
    def _declare(self) -> None:
        """The parameters of :class:`clid_ros.settings.EstimatorSettings` (descriptors, ranges,
        choices), mirrored as the ``p_*`` attributes the node reads."""
        s = self.settings = c.declare_settings(self, EstimatorSettings)
        self.p_algorithm, self.p_scenario = s.algorithm, s.scenario
        self.p_na, self.p_nb, self.p_d, self.p_nc = s.na, s.nb, s.d, s.nc
        self.p_fin, self.p_lam1, self.p_lam0 = s.fin, s.lam1, s.lam0
        self.p_trace, self.p_trace_max = s.trace_target, s.trace_max
        self.p_filter_after, self.p_injection = s.filter_after, s.injection
        self.p_source, self.p_y_source = s.controller_source, s.y_source
        self.p_rst = {"R": s.rst_R, "S": s.rst_S, "T": s.rst_T}
        self.p_ts, self.p_samples = s.sample_time, s.samples
        self.p_publish_every, self.p_validate_every = s.publish_every, s.validate_every
        self.p_history, self.p_diag_period = s.history, s.diagnostics_period
        self.p_validate_bg = s.validate_in_background
        self.config = self._config()

    def _config(self) -> EstimatorConfig:
        s = self.settings
        try:
            return estimator_config(s, scenario_spec(s.scenario)["model"] if s.scenario else None)
        except SettingError as exc:
            if exc.missing:
                name = exc.setting.name
                raise ClidError(f"parameter {name} is required (or set scenario)") from exc
            raise

    def _check_params(self, params: list[Parameter]) -> Any:
        def schedule_ok(cand: EstimatorSettings) -> str | None:
            try:
                cand.schedule()
            except ClidError as exc:
                return str(exc)
            return None

        return c.check_settings(self.settings, params, schedule_ok)

    def _apply_params(self, params: list[Parameter]) -> None:
        s = self.settings
        for name in c.apply_settings(s, params):
            setattr(self, f"p_{name}", getattr(s, name))
            if name in ("lam1", "lam0"):
                if self.est is not None:
                    self.est.set_forgetting(**{name: float(getattr(s, name))})
                self.get_logger().info(f"{name} set to {getattr(s, name)}")

    # -- controller ---------------------------------------------------------------------------
    def _controller_from_params(self) -> None:
        R, S, T = (self.p_rst[k] for k in ("R", "S", "T"))
        if R is None or S is None:
            self.fail("controller_source is 'parameters' but rst.R / rst.S are not set")
            return
        if not self.p_ts:
            self.fail("controller_source is 'parameters': set sample_time too")
            return
        try:
            rst = RST.of(list(R), list(S), None if T is None else list(T))
        except ClidError as exc:
            self.fail(f"invalid controller parameters: {exc}")
            return
        self.start(rst, self.p_injection or "setpoint", self.p_ts)

    def on_description(self, msg: String) -> None:
        try:
            desc = json.loads(msg.data)
            rst_d = desc["rst"]
            rst = RST.of(rst_d["R"], rst_d["S"], rst_d["T"])
            inj = desc.get("injection", "setpoint")
            ts = float(desc["sample_time"])
        except (ValueError, KeyError, TypeError, ClidError) as exc:
            self.fail(f"controller description unusable ({type(exc).__name__}: {exc})")
            return
        if self.p_injection and self.p_injection != inj:
            self.fail(f"inconsistent settings: estimator injection '{self.p_injection}' but the "
                      f"controller adds the excitation at the {inj}")  # fmt: skip
            return
        if self.p_ts and abs(self.p_ts - ts) > 1e-12 * max(ts, 1.0):
            self.fail(f"inconsistent settings: estimator sample_time {self.p_ts} s but the "
                      f"controller runs at {ts} s")  # fmt: skip
            return
        if not desc.get("linear", True):
            self.get_logger().warning(
                "the controller is constrained/saturating: its RST is only the unconstrained "
                "equivalent, estimates are biased whenever the constraints are active"
            )
        if self.est is not None:
            if self.ctrl_desc is not None and desc.get("rst") == self.ctrl_desc.get("rst"):
                return
            self.get_logger().warning("controller description changed: estimator restarted")
        self.ctrl_desc = desc
        self.start(rst, inj, ts)

    def start(self, rst: RST, injection: str, sample_time: float) -> None:
        self.injection = injection
        self.ctrl = rst.for_injection(injection)
        try:
            self.est = Estimator(self.config, self.ctrl)
        except ClidError as exc:
            self.fail(f"cannot build the estimator: {exc}")
            return
        names = list(self.est.parameter_names())
        self._enc_model = JointStateEncoder(names, with_velocity=True)
        self._enc_theta = Float64MultiArrayEncoder("theta:" + ",".join(names), len(names))
        self.sample_time = sample_time
        kinds = ("y", "u") if self.p_y_source == "plant" else ("u",)
        self.aligner = SampleAligner(kinds, c.seconds_to_ns(sample_time))
        self.error = None
        self.get_logger().info(
            f"estimator {self.config.algorithm} na={self.config.na} nb={self.config.nb} "
            f"d={self.config.d} ({injection} injection, T = {sample_time} s)"
        )
        pending, self.buffer = self.buffer, []
        for kind, stamp, vals in pending:  # samples that came before the description
            self.add(kind, stamp, vals)

    def destroy_node(self) -> None:
        if self.validator is not None:
            self.validator.close()
        super().destroy_node()

    def fail(self, reason: str) -> None:
        self.error = reason
        self.get_logger().error(reason)
        self.publish_diagnostics()

    # -- samples ------------------------------------------------------------------------------
    def on_y(self, data: bytes) -> None:
        self._t_recv = time.time_ns()
        self.add("y", *c.decode_sample(data))

    def on_u(self, data: bytes) -> None:
        self._t_recv = time.time_ns()
        stamp, vals = c.decode_sample(data)
        if self.p_y_source == "plant":
            vals.pop("y", None)  # the plant's own message is the measurement of record
        self.add("u", stamp, vals)

    def add(self, kind: str, stamp: int, vals: dict[str, float]) -> None:
        if self.aligner is None:
            if len(self.buffer) < 2 * self.p_history:
                self.buffer.append((kind, stamp, vals))
            return
        cnt = self.aligner.counters
        before = (cnt.duplicates, cnt.out_of_order, cnt.lost)
        for sample in self.aligner.add(kind, stamp, vals):
            self.process(sample.stamp_ns, sample.values, sample.missing_before)
        cnt = self.aligner.counters
        after = (cnt.duplicates, cnt.out_of_order, cnt.lost)
        if after != before:
            for key, b, a in zip(("duplicates", "out_of_order", "lost"), before, after,
                                 strict=True):  # fmt: skip
                if a > b:
                    self.bad_input_events += 1
                    self.get_logger().warning(
                        f"{key.replace('_', ' ')} sample on {kind} at stamp {stamp} ns: "
                        f"ignored (total {a})"
                    )

    def process(self, stamp: int, vals: dict[str, float], missing: int) -> None:
        est = self.est
        if est is None or self.error is not None:
            return
        if self.finished:
            self.ignored_after_finish += 1
            return
        if self.t_start is None:
            self.t_start = time.monotonic()
        if missing:
            self.bad_input_events += 1
            self.get_logger().warning(
                f"gap of {missing} sample(s) before stamp {stamp} ns: fed as missing samples"
            )
            for _ in range(missing):
                est.update(math.nan, math.nan, math.nan)
                self._remember(math.nan, math.nan, math.nan)
        y = vals.get("y", math.nan)
        u = vals.get("u", math.nan)
        r = vals.get("x" if self.injection == "actuator" else "r", math.nan)
        if not math.isfinite(y) or not math.isfinite(r):
            self.bad_input_events += 1
            self.get_logger().warning(
                f"non-finite sample at stamp {stamp} ns (y={y}, r={r}): "
                "skipped by the estimator (counted)"
            )
        yhat = est.update(y, r, u)
        self._remember(y, r, u)
        self.last_stamp = stamp
        th = est.theta
        if not np.all(np.isfinite(th)) or float(np.max(np.abs(th), initial=0.0)) > DIVERGENCE_LIMIT:
            self.fail(f"estimator diverged at stamp {stamp} ns (theta = {th.tolist()}): "
                      "stopped; call ~/reset")  # fmt: skip
            return
        n = est.samples
        if n % self.p_publish_every == 0:
            self.publish_estimate(stamp, yhat)
            i = self.n_latency % LATENCY_KEEP
            self.latency[i] = time.time_ns() - stamp
            self.arrival[i] = self._t_recv - stamp
            self.n_latency += 1
        if self.p_samples and n >= self.p_samples:
            self.finish()
        elif self.p_validate_every and n % self.p_validate_every == 0:
            self.run_validation()

    def _remember(self, y: float, r: float, u: float) -> None:
        self.hist_y.append(y)
        self.hist_r.append(r)
        self.hist_u.append(u)
        if len(self.hist_y) > self.p_history + max(1, self.p_history // 4):
            drop = len(self.hist_y) - self.p_history  # one memmove per history/4 samples
            del self.hist_y[:drop], self.hist_r[:drop], self.hist_u[:drop]

    def history(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the last ``history`` samples of y and r."""
        n = self.p_history
        y = np.frombuffer(self.hist_y, dtype=np.float64)[-n:].copy()
        r = np.frombuffer(self.hist_r, dtype=np.float64)[-n:].copy()
        return y, r

    # -- outputs ------------------------------------------------------------------------------
    def publish_estimate(self, stamp: int, yhat: float) -> None:
        """θ̂ ± σ on clid/estimator/model, θ̂ on clid/estimator/theta, ŷ and ε⁰ on
        clid/estimator/prediction — serialised directly (≈15 µs for the three instead of ≈60)."""
        est = self.est
        assert est is not None
        th = est.theta.tolist()
        self.pub_model.publish(self._enc_model.encode(stamp, th, est.std_devs().tolist()))
        self.pub_theta.publish(self._enc_theta.encode(th))
        self.pub_pred.publish(c.encode_sample(stamp, PREDICTION_NAMES, (yhat, est.last_eps0)))

    def run_validation(self, *, final: bool = False) -> ValidationResult | None:
        """Validate the current model on the kept history. With ``validate_in_background``
        a periodic run is handed to the worker process (skipped while the previous one is
        still running) and published by :meth:`collect_validation`; the final one always runs
        here."""
        est = self.est
        if est is None or self.ctrl is None:
            return None
        m = est.model()
        cfg = self.config
        args = (m.A, m.B, self.ctrl, *self.history())
        kw = {"na": cfg.na, "nb": cfg.nb, "d": cfg.d}
        if self.validator is not None and not final:
            self.validator.submit(self.last_stamp, args, kw)
            return None
        try:
            val = validate(*args, **kw)
        except ClidError as exc:
            self.get_logger().warning(f"validation not possible yet: {exc}")
            return None
        self.publish_validation(val, self.last_stamp)
        return val

    def collect_validation(self) -> None:
        """Publish a finished background validation (timer)."""
        assert self.validator is not None
        done = self.validator.collect()
        if done is None or self.finished:
            return
        stamp, val, error = done
        if error is not None:
            self.get_logger().warning(f"validation not possible yet: {error}")
            return
        assert val is not None
        self.publish_validation(val, stamp)

    def publish_validation(self, val: ValidationResult, stamp: int) -> None:
        self.last_val = val
        names = ["samples", "rn_max", "rn_threshold", "loss", "nu_gap", "fit_percent",
                 "pole_distance"] + [f"rn{i}" for i in range(val.rn.size)]  # fmt: skip
        vals = [val.samples, val.rn_max, val.rn_threshold, val.loss, val.nu_gap,
                val.fit_percent, val.pole_distance, *val.rn]  # fmt: skip
        self.pub_val.publish(c.sample_msg(stamp, names, vals))
        self.publish_diagnostics()

    def latency_stats(self) -> dict[str, float] | None:
        """Latency in µs from the sample stamp (the real-time plant's clock at sampling) to the
        estimate being published — p50 / p99 / max, and the estimate (1-based, among the last
        LATENCY_KEEP) where the max occurred — and to the sample's message reaching this node
        (``arrival_*``: plant → controller → here). In lock-step the stamps are k·T and these
        figures are moot."""
        n = min(self.n_latency, LATENCY_KEEP)
        if n == 0:
            return None
        lat = self.latency[:n] / 1e3
        arr = self.arrival[:n] / 1e3
        if self.n_latency > LATENCY_KEEP:  # ring buffer: oldest first
            k = self.n_latency % LATENCY_KEEP
            lat, arr = np.roll(lat, -k), np.roll(arr, -k)
        return {"p50_us": float(np.percentile(lat, 50)), "p99_us": float(np.percentile(lat, 99)),
                "max_us": float(lat.max()), "max_at": int(np.argmax(lat)) + 1 + max(
                    0, self.n_latency - LATENCY_KEEP),
                "arrival_p50_us": float(np.percentile(arr, 50)),
                "arrival_p99_us": float(np.percentile(arr, 99)), "n": n}  # fmt: skip

    def result(self) -> dict[str, Any]:
        assert self.est is not None
        extra = {
            "latency": self.latency_stats(),
            "alignment": self.aligner.counters.as_dict() if self.aligner else {},
            "resets": self.resets,
            "controller_description": self.ctrl_desc,
            "live": True,
        }
        return result_dict(self.est, self.last_val, injection=self.injection or "setpoint",
                           extra=extra)  # fmt: skip

    def finish(self) -> None:
        self.run_validation(final=True)
        self.finished = True
        res = self.result()
        if self.t_start is not None:
            res["wall_time_s"] = time.monotonic() - self.t_start
        self.pub_result.publish(c.json_msg(res))
        self.publish_status()
        self.get_logger().info(
            f"final estimate after {self.est.samples if self.est else 0} samples: "
            f"theta = {res['theta']}"
        )

    def level(self) -> tuple[bytes, str]:
        if self.error is not None:
            return ERROR, self.error
        if self.est is None:
            return WARN, "waiting for the controller description"
        if self.last_val is not None and not self.last_val.passed:
            failed = [k for k, v in self.last_val.verdicts.items() if v != "pass"]
            return WARN, f"validation fails: {', '.join(failed)}"
        if self.bad_input_events:
            return WARN, f"{self.bad_input_events} bad input event(s): see counters"
        if self.last_val is None:
            return OK, f"estimating ({self.est.samples} samples, not validated yet)"
        return OK, "all validation tests pass"

    def publish_diagnostics(self) -> None:
        level, message = self.level()
        st = DiagnosticStatus(level=level, name="clid_ros: estimator",
                              message=message, hardware_id=self.p_algorithm)  # fmt: skip
        kv: list[tuple[str, Any]] = [("algorithm", self.p_algorithm)]
        if self.est is not None:
            kv += list(self.est.counters().items())
            kv += list(zip(self.est.parameter_names(), self.est.theta.tolist(), strict=True))
        if self.aligner is not None:
            kv += [(f"alignment_{k}", v) for k, v in self.aligner.counters.as_dict().items()]
        kv += [("resets", self.resets), ("bad_input_events", self.bad_input_events)]
        if self.last_val is not None:
            v = self.last_val
            kv += [("rn_max", v.rn_max), ("rn_threshold", v.rn_threshold), ("loss", v.loss),
                   ("nu_gap", v.nu_gap), ("fit_percent", v.fit_percent),
                   ("pole_distance", v.pole_distance)]  # fmt: skip
            kv += [(f"verdict_{k}", s) for k, s in v.verdicts.items()]
        st.values = [KeyValue(key=k, value=f"{x:.10g}" if isinstance(x, float) else str(x))
                     for k, x in kv]  # fmt: skip
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.pub_diag.publish(arr)

    def publish_status(self) -> None:
        n = self.est.samples if self.est is not None else 0
        rate = None
        if self.t_start is not None and n:
            rate = n / max(time.monotonic() - self.t_start, 1e-9)
        self.pub_status.publish(c.json_msg({
            "node": "estimator", "state": "complete" if self.finished else "running",
            "sample": n, "samples": self.p_samples, "rate": rate, "error": self.error,
        }))  # fmt: skip

    def on_reset(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self.est is None:
            resp.success = False
            resp.message = "no estimator yet (waiting for the controller description)"
            return resp
        self.est.reset()
        del self.hist_y[:], self.hist_r[:], self.hist_u[:]
        if self.validator is not None:
            self.validator.discard()  # a running validation is of the model before the reset
        self.last_val = None
        self.error = None
        self.finished = False
        self.resets += 1
        resp.success = True
        resp.message = f"estimator reset (reset #{self.resets})"
        self.get_logger().info(resp.message)
        return resp


def main(args: list[str] | None = None) -> int:
    return c.run_node(EstimatorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
