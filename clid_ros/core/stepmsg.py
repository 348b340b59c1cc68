"""The live step-response model (issue 14, "Live"): what the estimator publishes after a
closed-loop subspace identification of its window, and what a DMC controller takes from it.

``clid/estimator/step_response`` is a ``std_msgs/Float64MultiArray`` of the step-response
coefficients ``s_1 … s_i`` (Kadali & Huang, 004_58c3dc5b85f23eba.txt, eq. 39: ``s_k = Σ_{n≤k}
g_n``) of a SISO plant, row-major, with the labelled layout (:func:`step_layout`)

    ``dim = [("coefficient", i, i), ("output", 1, 1), ("input", 1, 1)]``, ``data_offset = 0``

(``(label, size, stride)``, the ``std_msgs/MultiArrayLayout`` convention: ``stride`` of a
dimension = the product of its size and the sizes after it). ``clid/estimator/step_response_info``
(``std_msgs/String``, JSON, :func:`step_info`) says of which data: ``stamp_ns`` (the last sample
of the window), ``samples`` (the window's length), ``rows``, ``cols``, ``step_std`` (the
standard errors of ``s_1 … s_i``), ``impulse`` (``g_1 … g_i``), ``warnings``. Both latched.

A DMC's model has ``N`` coefficients (its model horizon, ``N ≥ p``): :func:`fit_model_length`
cuts the received ``s_1 … s_i`` to ``N`` (``i > N``) or holds ``s_i`` beyond ``i`` (``i < N``:
the DMC's own convention, ``s_l = s_N`` for ``l ≥ N``, :class:`clid_ros.core.controllers.DMC`).

No ROS import: the nodes build and read the messages from the ``(label, size, stride)`` tuples.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import DataError

#: the estimator's step-response topics (relative names: a namespace or remapping moves them)
TOPIC_STEP_RESPONSE = "clid/estimator/step_response"
TOPIC_STEP_INFO = "clid/estimator/step_response_info"
#: the labels of the layout's dimensions, outermost first
LABELS = ("coefficient", "output", "input")

Dim = tuple[str, int, int]


def step_layout(n: int) -> list[Dim]:
    """``(label, size, stride)`` of the layout of ``n`` SISO step coefficients."""
    return [(LABELS[0], n, n), (LABELS[1], 1, 1), (LABELS[2], 1, 1)]


def encode_step(step: Sequence[float] | NDArray[np.float64]) -> tuple[list[Dim], list[float]]:
    """The layout and data of the message of ``s_1 … s_i`` (``(i,)`` or ``(i, 1, 1)``);
    raises :class:`DataError` for an empty, non-finite or MIMO step response."""
    s = np.asarray(step, dtype=np.float64)
    if s.ndim == 3 and s.shape[1:] == (1, 1):
        s = s[:, 0, 0]
    if s.ndim != 1 or s.size == 0:
        raise DataError(f"step response: expected s_1..s_i of a SISO plant, got shape {s.shape}")
    if not np.isfinite(s).all():
        raise DataError("step response: not finite")
    return step_layout(int(s.size)), [float(v) for v in s]


def decode_step(dims: Sequence[Dim], data: Sequence[float], offset: int = 0) -> list[float]:
    """``s_1 … s_i`` of a message (its layout as ``(label, size, stride)``); raises
    :class:`DataError` naming what is wrong (layout, sizes, strides, offset, non-finite)."""
    got = [(str(lb), int(sz), int(st)) for lb, sz, st in dims]
    labels = tuple(lb for lb, _, _ in got)
    if labels != LABELS:
        raise DataError(f"step response: layout labels {list(labels)}, expected {list(LABELS)}")
    n = got[0][1]
    if n < 1 or got != step_layout(n):
        raise DataError(f"step response: layout {got}, expected {step_layout(max(n, 1))} "
                        "(SISO: one output, one input)")  # fmt: skip
    if offset != 0:
        raise DataError(f"step response: data_offset {offset}, expected 0")
    if len(data) != n:
        raise DataError(f"step response: {len(data)} values for a layout of {n} coefficients")
    values = [float(v) for v in data]
    if not all(math.isfinite(v) for v in values):
        raise DataError("step response: not finite")
    return values


def fit_model_length(step: Sequence[float], n: int) -> list[float]:
    """``s_1 … s_n`` from ``s_1 … s_i``: cut (``i ≥ n``) or ``s_i`` held beyond ``i``."""
    s = list(step)
    if not s or n < 1:
        raise DataError(f"step response: {len(s)} coefficients for a model of {n}")
    return s[:n] if len(s) >= n else s + [s[-1]] * (n - len(s))


def step_info(result: Any, stamp_ns: int, samples: int) -> dict[str, Any]:
    """The JSON of ``clid/estimator/step_response_info`` for a
    :class:`~clid_ros.core.clsubspace.ClSubspaceResult` of a window of ``samples`` samples
    ending at ``stamp_ns``."""
    d = result.as_dict()
    return {"stamp_ns": int(stamp_ns), "samples": int(samples), "rows": d["rows"],
            "cols": d["cols"], "step": d["step"], "step_std": d["std"]["step"],
            "impulse": d["impulse"], "condition": d["condition"],
            "warnings": d["warnings"]}  # fmt: skip
