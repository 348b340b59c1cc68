"""``designer`` node: seed 002's iterative identification and controller redesign on the live loop.

A thin wrapper of :class:`clid_ros.core.iteration.Iteration`:

* subscribes ``clid/controller/description`` (the law in force and the stamp it took over,
  ``switch_stamp`` / ``switch_index``), ``clid/u`` (``y``, ``u`` and ``x`` of every answer: the
  measured variances and the excitation the predictions use) and ``clid/estimator/result`` (one
  identification per law);
* when the identification of the law in force has finished, evaluates it and deploys the next
  law through the controller's ``set_parameters_atomically`` service (one call: ``type`` and the
  ``rst.*`` / ``pid.*`` / ``dmc.*`` of the design,
  :func:`clid_ros.core.iteration.controller_parameters`);
* publishes every decision: the whole iteration record (JSON, latched) on
  ``clid/designer/iteration`` with ``state`` ``running`` / ``done``, a log line, and
  ``/diagnostics``.

The initial law ``C_0`` is designed here exactly as ``clid launch --iterate`` designs it for the
controller node (:func:`clid_ros.core.iteration.scenario_iteration`); a controller that starts
with another law is reported (WARN) and its description is what iteration 0 records.
"""

from __future__ import annotations

import json
import math
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from ..core.description import parse_description
from ..core.errors import ClidError, DataError
from ..core.iteration import Iteration, Segment, controller_parameters, scenario_iteration
from ..settings import DesignerSettings
from . import common as c

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def parameter_msgs(values: dict[str, Any]) -> list[ParameterMsg]:
    """``rcl_interfaces/Parameter`` messages of ``{name: value}``."""
    return [Parameter(name, value=v).to_parameter_msg() for name, v in values.items()]


class DesignerNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("designer", **kwargs)
        self.done = False
        ds = self.settings = c.declare_settings(self, DesignerSettings)
        over = {"sample_time": ds.sample_time} if ds.sample_time else None
        from ..core.scenarios import build

        self.setup = build(ds.scenario, injection=ds.injection or None,
                           samples=ds.samples or None, overrides=over)  # fmt: skip
        self.samples = int(self.setup.samples)
        st, c0, m0 = scenario_iteration(
            self.setup, iterations=ds.iterations, initial_model_error=ds.initial_model_error,
            authority=ds.authority(), threshold=ds.threshold, rho=ds.rho,
            min_modulus_margin=ds.min_modulus_margin, candidates=ds.candidates)  # fmt: skip
        self.iteration = Iteration(
            st, c0, m0, reason=f"initial controller: designed at authority {c0.authority:g} on the "
            f"true plant off by {ds.initial_model_error:g}")  # fmt: skip
        #: the law in force: its switch index and stamp (from the description)
        self.law_index: int | None = None
        self.law_stamp: int | None = None
        #: the index the designer waits for (the law it deployed last)
        self.expected = 0
        self.deploying = False
        self.error: str | None = None
        #: (stamp, y, u, x) of recent answers (those that came before their law's description)
        self.early: deque[tuple[int, float, float, float]] = deque(maxlen=4 * self.samples + 64)
        #: the answers of the law in force, from its switch stamp on (at most ``samples``)
        self.rows: list[tuple[int, float, float, float]] = []
        #: the estimator result waiting for its law's description or answers
        self.pending: dict[str, Any] | None = None
        self.decoder = c.LoopDecoder(c.LogLimiter(self.get_logger().warning))
        self.client = self.create_client(
            SetParametersAtomically, f"/{ds.controller_node}/set_parameters_atomically"
        )
        self.pub = self.create_publisher(String, c.TOPIC_DESIGNER, c.LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, c.TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(String, c.TOPIC_CONTROLLER, self.on_description, c.LATCHED_QOS)
        self.create_subscription(String, c.TOPIC_RESULT, self.on_result, c.LATCHED_QOS)
        self.create_subscription(JointState, c.TOPIC_U, self.on_u, c.LOOP_QOS, raw=True)
        self.create_timer(1.0, self.publish_diagnostics)
        self.create_timer(0.2, self.try_evaluate)
        self.publish()
        self.get_logger().info(
            f"designer: {st.method} from authority {st.authority_from:g} to {st.authority_to:g}, "
            f"at most {st.iterations} redesign(s), {self.samples} samples per identification"
        )

    # -- inputs -------------------------------------------------------------------------------
    def on_u(self, data: bytes) -> None:
        got = self.decoder.channels("u", data)
        if got is None:
            return
        stamp, v = got
        row = (stamp, v.get("y", math.nan), v.get("u", math.nan), v.get("x", math.nan))
        self.early.append(row)
        if self.law_index == self.expected and len(self.rows) < self.samples and (
                self.law_stamp is None or stamp >= self.law_stamp):  # fmt: skip
            self.rows.append(row)

    def on_description(self, msg: String) -> None:
        try:
            parsed = parse_description(msg.data)
        except DataError as exc:
            self.get_logger().error(f"{exc}: ignored")
            return
        raw = parsed.raw
        index = raw.get("switch_index") or 0
        stamp = raw.get("switch_stamp")
        if not isinstance(index, int) or index < self.expected or index == self.law_index:
            return  # an older law (the latched message of a previous switch), or a repeat
        self.law_index, self.law_stamp = index, stamp if isinstance(stamp, int) else None
        start = -1 if self.law_stamp is None else self.law_stamp
        self.rows = sorted(r for r in self.early if r[0] >= start)[: self.samples]
        if index == 0 and parsed.rst is not None:
            want = self.iteration.current
            if not (np.allclose(parsed.rst.R, want.R, rtol=1e-9, atol=1e-12)
                    and np.allclose(parsed.rst.S, want.S, rtol=1e-9, atol=1e-12)):  # fmt: skip
                self.get_logger().warning(
                    "the controller runs another law than the designer's initial one: iteration "
                    "0 is evaluated against the designed law's prediction")  # fmt: skip
        self.try_evaluate()

    def segment(self) -> Segment:
        """The first ``samples`` answers of the law in force (stamps from its switch on)."""
        arr = np.asarray(sorted(self.rows), dtype=float).reshape(-1, 4)
        return Segment(y=arr[:, 1], u=arr[:, 2], x=arr[:, 3])

    def on_result(self, msg: String) -> None:
        try:
            res = json.loads(msg.data)
        except ValueError as exc:
            self.get_logger().error(f"estimator result is not JSON ({exc}): ignored")
            return
        if isinstance(res, dict) and (res.get("switch_index") or 0) == self.expected:
            self.pending = res
            self.try_evaluate()

    def try_evaluate(self) -> None:
        """Evaluate the pending result once its law's description and answers are in."""
        res = self.pending
        if res is None or self.iteration.done or self.deploying or self.error is not None:
            return
        if self.law_index != self.expected:
            return  # the result came before the description of its law
        if len(self.rows) < self.samples:
            return  # the designer's copy of the answers is still coming in
        self.pending = None
        index = self.expected
        k = len(self.iteration.entries) - 1
        try:
            nxt = self.iteration.evaluate(res, self.segment(), switch_stamp=self.law_stamp,
                                          switch_index=index)  # fmt: skip
        except ClidError as exc:
            self.fail(f"iteration {k}: {exc}")
            return
        entry = self.iteration.entries[k]
        self.get_logger().info(
            f"iteration {k} (law {index}): model A={np.round(entry['model']['A'], 4).tolist()} "
            f"B={np.round(entry['model']['B'], 4).tolist()}, measured differential "
            f"{100 * (entry['relative_differential'] or 0):.1f} %; "
            f"{self.iteration.entries[-1]['reason']}"
        )  # fmt: skip
        if self.iteration.again:
            # another identification under the same law: the law deployed again (a switch to
            # the identical law changes no u; the estimator starts afresh at its stamp, and a
            # recording keeps every identification as its own segment)
            self.get_logger().warning(
                f"iteration {k}: the identification failed validation "
                f"({entry['attempts'][-1]['validation_failed']}): identifying again")  # fmt: skip
            self.deploy(self.iteration.current)
            return
        if nxt is None:
            self.finish()
            return
        self.deploy(nxt)

    # -- outputs ------------------------------------------------------------------------------
    def deploy(self, design: Any) -> None:
        if not self.client.wait_for_service(timeout_sec=self.settings.deploy_timeout):
            self.fail(f"no /{self.settings.controller_node}/set_parameters_atomically service")
            return
        req = SetParametersAtomically.Request()
        req.parameters = parameter_msgs(controller_parameters(design))
        self.deploying = True
        self.expected += 1
        self.client.call_async(req).add_done_callback(self._deployed)
        self.publish()

    def _deployed(self, future: Any) -> None:
        self.deploying = False
        try:
            res = future.result().result
        except Exception as exc:
            self.fail(f"deploying iteration {self.expected}: {exc}")
            return
        if not res.successful:
            self.fail(f"the controller refused iteration {self.expected}'s law: {res.reason}")
            return
        self.get_logger().info(f"iteration {self.expected} deployed")
        if self.iteration.done:  # a return to the previous law: nothing more to identify
            self.finish()
        else:
            self.publish()

    def fail(self, reason: str) -> None:
        self.error = reason
        self.iteration.done = True
        self.iteration.reason = f"error: {reason}"
        self.get_logger().error(reason)
        self.publish()

    def finish(self) -> None:
        self.get_logger().info(f"designer done: {self.iteration.reason}")
        self.publish()

    def publish(self) -> None:
        doc = self.iteration.as_dict()
        if self.iteration.done and self.deploying:
            doc["state"] = "running"  # the revert is under way
        doc["error"] = self.error
        self.pub.publish(c.json_msg(doc))
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        it = self.iteration
        last = it.entries[-1]
        level = ERROR if self.error else OK
        message = it.reason if it.done else f"iteration {len(it.entries) - 1}: identifying"
        st = DiagnosticStatus(level=level, name="clid_ros: designer", message=message,
                              hardware_id=it.settings.method)  # fmt: skip
        kv: list[tuple[str, Any]] = [("iterations", len(it.entries)), ("done", it.done),
                                     ("authority", last["authority"]),
                                     ("last_reason", last["reason"])]  # fmt: skip
        if last.get("relative_differential") is not None:
            kv.append(("relative_differential", last["relative_differential"]))
        c.publish_diagnostic(self, self.pub_diag, st, kv)


def main(args: list[str] | None = None) -> int:
    return c.run_node(DesignerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
