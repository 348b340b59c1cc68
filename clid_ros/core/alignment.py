"""Pairing of sampled signals that arrive on separate topics, by their sample stamps.

The estimator receives the plant output ``y(t)`` and the controller's message ``(u(t), r(t),
x(t))`` separately. :class:`SampleAligner` pairs them by **exact** stamp (integer nanoseconds: the
controller stamps its answer with the stamp of the measurement it answered), emits complete samples
in stamp order, and never pairs values of different instants. It detects and counts

* **duplicates** — a second message of the same kind with an already-seen stamp (ignored);
* **out-of-order** — a message older than the last emitted sample (dropped);
* **lost** — an incomplete sample overtaken by a complete later one (its partial data dropped);
* **gaps** — missing sample instants between consecutive emitted samples, from the sample period:
  ``round((s_k − s_{k−1}) / Ts) − 1`` (the estimator feeds that many missing samples, so its time
  base stays right).

Per-publisher delivery is in order (reliable QoS), and in the closed loop ``u(k+1)`` cannot exist
before ``y(k)`` and ``u(k)`` were sent, so "a later sample is complete while an earlier one is not"
means the earlier one's missing part was lost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import ParameterError


@dataclass(frozen=True)
class AlignedSample:
    stamp_ns: int
    values: dict[str, float]
    missing_before: int  # sample instants missing between the previous emitted sample and this one


@dataclass
class AlignerCounters:
    samples: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    lost: int = 0
    gap_samples: int = 0
    overflow: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class SampleAligner:
    """Pairs messages of the ``kinds`` (e.g. ``("y", "u")``) that carry the same stamp."""

    kinds: tuple[str, ...]
    sample_period_ns: int
    max_pending: int = 10000
    counters: AlignerCounters = field(default_factory=AlignerCounters)

    def __post_init__(self) -> None:
        if not self.kinds:
            raise ParameterError("kinds must name at least one message kind")
        if self.sample_period_ns <= 0:
            raise ParameterError(f"sample period must be > 0 ns, got {self.sample_period_ns}")
        self._pending: dict[int, dict[str, dict[str, float]]] = {}
        self._last_emitted: int | None = None

    @property
    def last_stamp_ns(self) -> int | None:
        return self._last_emitted

    def reset(self) -> None:
        self._pending.clear()
        self._last_emitted = None
        self.counters = AlignerCounters()

    def add(self, kind: str, stamp_ns: int, values: dict[str, float]) -> list[AlignedSample]:
        """Register one message; returns the samples that became complete, in stamp order."""
        if kind not in self.kinds:
            raise ParameterError(f"unknown message kind {kind!r}; expected one of {self.kinds}")
        if self._last_emitted is not None and stamp_ns <= self._last_emitted:
            if stamp_ns == self._last_emitted:
                self.counters.duplicates += 1
            else:
                self.counters.out_of_order += 1
            return []
        slot = self._pending.setdefault(stamp_ns, {})
        if kind in slot:
            self.counters.duplicates += 1
            return []
        slot[kind] = values
        if len(self._pending) > self.max_pending:
            oldest = min(self._pending)
            del self._pending[oldest]
            self.counters.overflow += 1
        if len(slot) < len(self.kinds):
            return []
        # stamp complete: everything older still pending was lost
        out = []
        for old in sorted(s for s in self._pending if s < stamp_ns):
            del self._pending[old]
            self.counters.lost += 1
        merged: dict[str, float] = {}
        for k in self.kinds:
            merged.update(slot[k])
        del self._pending[stamp_ns]
        missing = 0
        if self._last_emitted is not None:
            steps = round((stamp_ns - self._last_emitted) / self.sample_period_ns)
            missing = max(0, steps - 1)
        self.counters.gap_samples += missing
        self.counters.samples += 1
        self._last_emitted = stamp_ns
        out.append(AlignedSample(stamp_ns=stamp_ns, values=merged, missing_before=missing))
        return out
