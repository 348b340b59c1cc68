"""Late controller answers: the plant's ``held`` flags counted, and the warning about them.

In real time a controller answer can miss its sample period; the plant then applies an earlier
input and says so with the sample (``held``, see :mod:`clid_ros.core.closedloop`). The estimator
takes the applied input into account; this module only counts and reports (numpy only: ``clid
info`` uses it without loading the estimators).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass
class LateAnswers:
    """The plant's ``held`` flags of the samples fed: how many controller answers missed their
    period (the plant held an earlier input), of how many samples the plant said so for, and
    the longest run of consecutive ones (NaN flags, a plant that did not say, are not
    counted)."""

    count: int = 0
    samples: int = 0
    longest_run: int = 0
    run: int = 0

    def add_one(self, held: float) -> None:
        if not math.isfinite(held):
            self.run = 0
            return
        self.samples += 1
        if held == 1.0:
            self.count += 1
            self.run += 1
            self.longest_run = max(self.longest_run, self.run)
        else:
            self.run = 0

    def add(self, held: NDArray[np.float64]) -> None:
        """Many flags, in order (the same counts as :meth:`add_one` one by one)."""
        if held.size == 0:
            return
        self.samples += int(np.count_nonzero(np.isfinite(held)))
        h = held == 1.0
        if not h.any():
            self.run = 0
            return
        self.count += int(np.count_nonzero(h))
        edges = np.flatnonzero(np.diff(np.concatenate(([0], h.astype(np.int8), [0]))))
        starts, ends = edges[::2], edges[1::2]
        lengths = ends - starts
        if starts[0] == 0:
            lengths[0] += self.run
        self.longest_run = max(self.longest_run, int(lengths.max()))
        self.run = int(lengths[-1]) if ends[-1] == h.size else 0

    @property
    def fraction(self) -> float | None:
        return self.count / self.samples if self.samples else None

    def as_dict(self) -> dict[str, Any]:
        """``{"count", "fraction", "longest_run", "samples"}`` (fraction None when the plant
        said nothing)."""
        return {"count": self.count, "fraction": self.fraction,
                "longest_run": self.longest_run, "samples": self.samples}  # fmt: skip


#: above this fraction of held controller answers, a result or a live estimator warns
LATE_WARN_FRACTION = 0.01


def late_answer_warning(late: dict[str, Any] | None) -> str | None:
    """The warning for ``late_answers`` (:meth:`LateAnswers.as_dict`)
    above :data:`LATE_WARN_FRACTION`, or None: it names the cause, and says the estimate took
    the held inputs into account."""
    if not late or late.get("fraction") is None or late["fraction"] <= LATE_WARN_FRACTION:
        return None
    return (f"{late['count']} of {late['samples']} controller answers were late "
            f"({100 * late['fraction']:.1f} %, longest run {late['longest_run']}): the plant "
            "held its previous input at those samples; the estimate accounts for the inputs it "
            "applied (a loop that misses its period: see README, 'Late answers')")  # fmt: skip
