"""Controller switches: which law answered which sample (no ROS).

The controller re-publishes its description when a new law takes over (issue 13, "Redesign on
the live graph") with two fields: ``switch_index`` (0 for the law the node started with, +1 per
switch) and ``switch_stamp`` (int ns: the stamp of the first measurement the new law answered;
absent / null for the initial law). Law ``k`` answered the samples whose stamp ``t`` is in

    switch_stamp(k) <= t < switch_stamp(k + 1)

(``-inf`` and ``+inf`` at the ends): a :class:`StampWindow`. The live estimator feeds each of its
identifications only the messages of its window, a recording's ``--segment K`` feeds the same
window to the same identifier (Landau, 001_d05c7d16d2c69aac.txt, "The CLOE Algorithms": the
closed-loop predictor needs the controller in force at each sample, so no identification may mix
two laws). :func:`switch_fields` is the one reader of the two fields (the estimator node and the
recordings use it); bad values are a one-line :class:`DataError`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .alignment import MessageBatch
from .errors import DataError

#: the largest stamp (int64 ns)
MAX_STAMP = 2**63 - 1
#: the largest switch index accepted (a controller switching every millisecond for 60 years
#: stays below it)
MAX_INDEX = 2**40


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def switch_fields(desc: Mapping[str, Any]) -> tuple[int, int | None]:
    """``(switch_index, switch_stamp)`` of a parsed description: ``(0, None)`` when it has
    neither (a controller from before issue 13). ``switch_index`` an integer in [0,
    :data:`MAX_INDEX`]; ``switch_stamp`` an integer in [0, :data:`MAX_STAMP`] ns, given exactly
    when ``switch_index > 0``. Raises :class:`DataError` (one line naming the field)."""
    index = desc.get("switch_index")
    stamp = desc.get("switch_stamp")
    if index is None:
        index = 0
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index <= MAX_INDEX:
        raise DataError(f"controller description: switch_index must be an integer in "
                        f"[0, {MAX_INDEX}], got {_short(index)}")  # fmt: skip
    if stamp is not None and (
        isinstance(stamp, bool) or not isinstance(stamp, int) or not 0 <= stamp <= MAX_STAMP
    ):
        raise DataError(f"controller description: switch_stamp must be null or an integer "
                        f"stamp in [0, 2**63) ns, got {_short(stamp)}")  # fmt: skip
    if index > 0 and stamp is None:
        raise DataError(
            f"controller description: switch_index {index} needs its "
            "switch_stamp (the stamp of the first measurement of the new law)"
        )
    if index == 0 and stamp is not None:
        raise DataError(f"controller description: switch_stamp {stamp} given for "
                        "switch_index 0 (the initial law has none)")  # fmt: skip
    return index, stamp


@dataclass(frozen=True)
class StampWindow:
    """The stamps ``start <= t < stop`` (None: unbounded on that side)."""

    start: int | None = None
    stop: int | None = None

    @property
    def unbounded(self) -> bool:
        return self.start is None and self.stop is None

    def contains(self, stamp: int) -> bool:
        return (self.start is None or stamp >= self.start) and (
            self.stop is None or stamp < self.stop
        )

    def mask(self, stamps: np.ndarray) -> np.ndarray:
        keep = np.ones(stamps.size, dtype=bool)
        if self.start is not None:
            keep &= stamps >= self.start
        if self.stop is not None:
            keep &= stamps < self.stop
        return keep

    def select(self, batch: MessageBatch) -> tuple[MessageBatch, int]:
        """The messages of ``batch`` in the window (in their order) and how many were not."""
        if self.unbounded:
            return batch, 0
        keep = self.mask(batch.stamps)
        out = int(keep.size - np.count_nonzero(keep))
        if out == 0:
            return batch, 0
        return MessageBatch(kinds=batch.kinds[keep], stamps=batch.stamps[keep],
                            values=batch.values[keep]), out  # fmt: skip

    def as_dict(self) -> dict[str, int | None]:
        return {"start": self.start, "stop": self.stop}


@dataclass(frozen=True)
class Law:
    """One controller law of a run: its description, index and switch stamp."""

    index: int
    stamp: int | None
    description: dict[str, Any]

    @property
    def type(self) -> str | None:
        t = self.description.get("type")
        return t if isinstance(t, str) else None


def law_windows(laws: Sequence[Law]) -> list[StampWindow]:
    """The window of each law (sorted by index): from its switch stamp (the first law: from
    the start) to the next law's."""
    out = []
    for k, law in enumerate(laws):
        nxt = laws[k + 1].stamp if k + 1 < len(laws) else None
        out.append(StampWindow(None if k == 0 else law.stamp, nxt))
    return out


def order_laws(found: Sequence[Law], where: str) -> tuple[list[Law], list[str]]:
    """The laws of a run from the descriptions found (in file order): one per index (a repeat
    of an index with the same stamp is a re-publication, ignored), sorted by index, their
    switch stamps increasing. Returns the laws and the problems met (a repeat with another
    stamp, a stamp not after the previous law's: that description is left out)."""
    by_index: dict[int, Law] = {}
    problems: list[str] = []
    for law in found:
        have = by_index.get(law.index)
        if have is None:
            by_index[law.index] = law
        elif have.stamp != law.stamp:
            problems.append(f"{where}: switch_index {law.index} described twice with switch "
                            f"stamps {have.stamp} and {law.stamp}: the first kept")  # fmt: skip
    laws: list[Law] = []
    for index in sorted(by_index):
        law = by_index[index]
        prev = laws[-1].stamp if laws else None
        if laws and law.stamp is not None and prev is not None and law.stamp <= prev:
            problems.append(f"{where}: switch_index {index} has switch_stamp {law.stamp}, not "
                            f"after the previous law's {prev}: left out")  # fmt: skip
            continue
        laws.append(law)
    return laws, problems
