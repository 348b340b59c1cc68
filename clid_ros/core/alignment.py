"""Pairing of sampled signals that arrive on separate topics, by their sample stamps.

The estimator receives the plant output ``y(t)`` and the controller's message ``(u(t), r(t),
x(t))`` separately. :class:`SampleAligner` pairs them by **exact** stamp (integer nanoseconds: the
controller stamps its answer with the stamp of the measurement it answered), emits complete samples
in stamp order, and never pairs values of different instants. It detects and counts

* **duplicates** — a second message of the same kind with an already-seen stamp (ignored);
* **out-of-order** — a message older than the last emitted sample, by at most ``max_gap``
  periods (dropped; farther behind, see *time base restarts*);
* **lost** — an incomplete sample overtaken by a complete later one (its partial data dropped);
* **overflow** — when more than ``max_pending`` incomplete samples wait, the one farthest from
  the message that came in is dropped (so a table filled by messages that never complete, e.g.
  stamped far ahead, cannot starve the stream: each new message keeps its own neighbourhood);
* **gaps** — missing sample instants between consecutive emitted samples, from the sample period:
  ``round((s_k − s_{k−1}) / Ts) − 1`` (the estimator feeds that many missing samples, so its time
  base stays right);
* **time base restarts** — a gap of more than ``max_gap`` instants, or a sample completed more
  than ``max_gap`` periods *behind* the last one, restarts the time base: the sample is emitted
  with ``max_gap`` missing instants before it (the estimator's predictor holds the excitation that
  long, which is where an endless gap leads it too) and the stamps go on from it. A single bad
  stamp (a pair stamped 10⁶ s ahead, a first pair at −2³¹ s) therefore costs two restarts and at
  most ``2 max_gap`` missing samples, never a feed of 10¹¹ instants; messages between the time
  bases (far behind, incomplete) are dropped as lost. The work per message is bounded by
  ``max_gap`` plus a bisection in the pending table.

Per-publisher delivery is in order (reliable QoS), and in the closed loop ``u(k+1)`` cannot exist
before ``y(k)`` and ``u(k)`` were sent, so "a later sample is complete while an earlier one is not"
means the earlier one's missing part was lost.

A sample is a row over :data:`CHANNELS` (``y, u, r, x, u_applied, held``); each message kind
contributes its own channels (:data:`DEFAULT_SOURCES`, or the aligner's ``sources``: e.g.
``{"y": ("y",), "u": ("u",), "r": ("r",)}`` for three user topics): the plant's ``clid/y``
message gives ``y`` and the input it applied over the period that ended at the stamp
(``u_applied``, ``held``), the controller's ``clid/u`` message ``u, r, x`` — and the plant's
channels too when it is paired alone (``kinds = ("u",)``: the estimator taking them from the
controller's answer, which carries what came with the measurement it answered). A channel a
message lacks is NaN (a recording made before the plant said what it applied: ``u_applied``
unknown).

Two ways in, one contract: :meth:`SampleAligner.add` takes one message (the live node);
:meth:`SampleAligner.add_batch` takes many (a recording, chunk by chunk) and pairs them with numpy
when they are regular — both kinds' stamps strictly increasing and the same sequence, no
duplicate, nothing stale, never more than ``max_pending`` waiting — and message by message
through :meth:`add` otherwise. Both give the same samples and counters (tested on random message
sequences).
"""

from __future__ import annotations

import math
from bisect import bisect_left, insort
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .errors import DataError, ParameterError

#: the columns of an aligned sample
CHANNELS: tuple[str, ...] = ("y", "u", "r", "x", "u_applied", "held")
Y, U, R, X, UA, HELD = range(6)

#: which channels each message kind contributes
DEFAULT_SOURCES: dict[str, tuple[str, ...]] = {"y": ("y", "u_applied", "held"),
                                               "u": ("u", "r", "x")}  # fmt: skip
#: the controller's message alone: it carries the measurement it answered too
ALONE_SOURCES: dict[str, tuple[str, ...]] = {"u": CHANNELS}
#: the longest gap (missing sample instants) fed as such; a longer one restarts the time base
DEFAULT_MAX_GAP = 10_000
#: incomplete samples kept waiting for their other message(s)
DEFAULT_MAX_PENDING = 10_000
#: stamps the numpy path takes (their differences fit in int64)
_STAMP_LIMIT = 2**62


def check_sources(
    kinds: tuple[str, ...], sources: Mapping[str, tuple[str, ...]] | None
) -> Mapping[str, tuple[str, ...]]:
    """The channels each of ``kinds`` gives: ``sources`` (checked: every kind has channels of
    :data:`CHANNELS`, no channel comes from two kinds) or, when None, the default ones."""
    if sources is None:
        src: Mapping[str, tuple[str, ...]] = ALONE_SOURCES if kinds == ("u",) else DEFAULT_SOURCES
    else:
        src = sources
        seen: set[str] = set()
        for k in kinds:
            chans = tuple(src.get(k, ()))
            bad = [ch for ch in chans if ch not in CHANNELS]
            if bad:
                raise ParameterError(f"kind {k!r}: unknown channel(s) {bad}; expected {CHANNELS}")
            twice = seen.intersection(chans)
            if twice:
                raise ParameterError(f"channel(s) {sorted(twice)} given by two message kinds")
            seen.update(chans)
    unknown = [k for k in kinds if not src.get(k)]
    if unknown:
        raise ParameterError(f"no channels known for message kind(s) {unknown}")
    return src


@dataclass(frozen=True)
class AlignedSample:
    stamp_ns: int
    values: tuple[float, ...]  # over CHANNELS (NaN where no message gave the channel)
    missing_before: int  # sample instants missing between the previous emitted sample and this one


@dataclass
class AlignedBlock:
    """Many aligned samples at once: ``stamps`` (int64 ns), ``missing`` (instants missing before
    each), ``values`` (``(n, len(CHANNELS))``)."""

    stamps: NDArray[np.int64]
    missing: NDArray[np.int64]
    values: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.stamps.size)

    @classmethod
    def empty(cls) -> AlignedBlock:
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, len(CHANNELS))))

    @classmethod
    def of(cls, samples: Sequence[AlignedSample]) -> AlignedBlock:
        if not samples:
            return cls.empty()
        return cls(
            np.fromiter((s.stamp_ns for s in samples), np.int64, len(samples)),
            np.fromiter((s.missing_before for s in samples), np.int64, len(samples)),
            np.array([s.values for s in samples], dtype=float).reshape(-1, len(CHANNELS)),
        )

    def expanded(self) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """``(pos, rows)``: every instant, gaps included — ``rows[pos[k]]`` is sample k and the
        ``missing[k]`` rows before it are NaN (the missing samples the estimator is fed)."""
        n = len(self)
        pos = np.arange(n) + np.cumsum(self.missing)
        total = n + int(self.missing.sum())
        if total == n:
            return pos, self.values
        rows = np.full((total, len(CHANNELS)), math.nan)
        rows[pos] = self.values
        return pos, rows

    @classmethod
    def concat(cls, blocks: Sequence[AlignedBlock]) -> AlignedBlock:
        blocks = [b for b in blocks if len(b)]
        if not blocks:
            return cls.empty()
        if len(blocks) == 1:
            return blocks[0]
        return cls(
            np.concatenate([b.stamps for b in blocks]),
            np.concatenate([b.missing for b in blocks]),
            np.concatenate([b.values for b in blocks]),
        )


@dataclass
class MessageBatch:
    """Messages in arrival order: ``kinds[i]`` indexes the aligner's ``kinds``, ``stamps[i]`` in
    ns, ``values[i]`` the message's channels over :data:`CHANNELS` (NaN where it has none; what
    the message gives beyond its kind's channels is ignored by the aligner)."""

    kinds: NDArray[np.uint8]
    stamps: NDArray[np.int64]
    values: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.stamps.size)


@dataclass
class AlignerCounters:
    samples: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    lost: int = 0
    gap_samples: int = 0
    overflow: int = 0
    time_base_restarts: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class SampleAligner:
    """Pairs messages of the ``kinds`` (e.g. ``("y", "u")``) that carry the same stamp; at most
    ``max_pending`` incomplete samples wait, a gap longer than ``max_gap`` instants restarts the
    time base (see the module docstring)."""

    kinds: tuple[str, ...]
    sample_period_ns: int
    max_pending: int = DEFAULT_MAX_PENDING
    max_gap: int = DEFAULT_MAX_GAP
    counters: AlignerCounters = field(default_factory=AlignerCounters)
    #: which channels each kind gives (None: :data:`DEFAULT_SOURCES`, or
    #: :data:`ALONE_SOURCES` for ``kinds = ("u",)``); e.g. ``{"y": ("y",), "ur": ("u", "r")}``
    #: for signals read from the user's own topics (one kind per topic)
    sources: Mapping[str, tuple[str, ...]] | None = None

    def __post_init__(self) -> None:
        if not self.kinds:
            raise ParameterError("kinds must name at least one message kind")
        if self.sample_period_ns <= 0:
            raise ParameterError(f"sample period must be > 0 ns, got {self.sample_period_ns}")
        for name in ("max_pending", "max_gap"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < 1:
                raise ParameterError(f"{name} must be an integer >= 1, got {val!r}")
        src = check_sources(self.kinds, self.sources)
        #: per kind index: its channel names, and their columns of CHANNELS
        self._names: list[tuple[str, ...]] = [src[k] for k in self.kinds]
        self._cols: list[list[int]] = [[CHANNELS.index(c) for c in n] for n in self._names]
        #: (kind index, position in its part, column) of every channel a sample gets
        self._merge = [(i, j, col) for i, cols in enumerate(self._cols)
                       for j, col in enumerate(cols)]  # fmt: skip
        self._index = {k: i for i, k in enumerate(self.kinds)}
        #: stamp -> {kind index: the message's own channels (in ``_names`` order)}
        self._pending: dict[int, dict[int, tuple[float, ...]]] = {}
        #: the pending stamps, ascending
        self._order: list[int] = []
        self._last_emitted: int | None = None
        #: messages that were not fed, one per message and reason (a message that completes a
        #: sample and makes several older ones lost counts once)
        self.rejections = 0
        #: batches paired the numpy way, and message by message (what add_batch chose)
        self.batches_vectorised = 0
        self.batches_per_message = 0

    @property
    def last_stamp_ns(self) -> int | None:
        return self._last_emitted

    @property
    def pending(self) -> int:
        """Incomplete samples waiting for their other message(s)."""
        return len(self._pending)

    def reset(self) -> None:
        """As new: nothing pending, no time base, counters at zero."""
        self._pending.clear()
        self._order.clear()
        self._last_emitted = None
        self.counters = AlignerCounters()

    def clear(self) -> None:
        """Drop what is pending (counted as lost) and forget the time base: the next complete
        sample is a first one. The counters go on (an estimator reset calls this; what it drops
        is not a bad input, so :attr:`rejections` does not grow)."""
        self.counters.lost += len(self._order)
        self._pending.clear()
        self._order.clear()
        self._last_emitted = None

    def kind_index(self, kind: str) -> int:
        try:
            return self._index[kind]
        except KeyError:
            raise ParameterError(
                f"unknown message kind {kind!r}; expected one of {self.kinds}"
            ) from None

    # -- one message ------------------------------------------------------------------------------
    def add(self, kind: str, stamp_ns: int, values: Mapping[str, float]) -> list[AlignedSample]:
        """Register one message (``{channel: value}``; the channels its kind does not give are
        ignored, a missing one is NaN); returns the samples that became complete, in order."""
        ki = self.kind_index(kind)
        stamp = int(stamp_ns)
        if not -(2**63) <= stamp < 2**63:
            raise DataError(f"stamp {stamp} ns is outside the int64 range")
        part = tuple([values.get(name, math.nan) for name in self._names[ki]])
        return self._add(ki, stamp, part)

    def _add(self, ki: int, stamp_ns: int, part: tuple[float, ...]) -> list[AlignedSample]:
        last = self._last_emitted
        behind = last is not None and stamp_ns <= last
        if behind and not self._far_behind(stamp_ns):
            if stamp_ns == last:
                self.counters.duplicates += 1
            else:
                self.counters.out_of_order += 1
            self.rejections += 1
            return []
        pending = self._pending
        order = self._order
        slot = pending.get(stamp_ns)
        if slot is None:
            slot = pending[stamp_ns] = {}
            if not order or stamp_ns > order[-1]:
                order.append(stamp_ns)
            else:
                insort(order, stamp_ns)
        elif ki in slot:
            self.counters.duplicates += 1
            self.rejections += 1
            return []
        slot[ki] = part
        if len(pending) > self.max_pending:
            self._evict_farthest(stamp_ns)
        if len(slot) < len(self.kinds):
            return []
        # stamp complete: everything older still pending was lost (and, for a sample far behind
        # the time base, everything newer too: it belongs to the time base left behind)
        del pending[stamp_ns]
        if len(order) == 1:  # the usual case: nothing else waits
            order.clear()
        else:
            i = bisect_left(order, stamp_ns)
            dropped = order[:i] + order[i + 1 :] if behind else order[:i]
            for old in dropped:
                del pending[old]
            if behind:
                order.clear()
            else:
                del order[: i + 1]
            self.counters.lost += len(dropped)
            self.rejections += bool(dropped)
        merged = [math.nan] * len(CHANNELS)
        for i, j, col in self._merge:
            merged[col] = slot[i][j]
        missing = 0
        if last is not None:
            steps = round((stamp_ns - last) / self.sample_period_ns)
            missing = max(0, steps - 1)
            if behind or missing > self.max_gap:
                missing = self.max_gap
                self.counters.time_base_restarts += 1
        self.counters.gap_samples += missing
        self.counters.samples += 1
        self._last_emitted = stamp_ns
        return [AlignedSample(stamp_ns=stamp_ns, values=tuple(merged), missing_before=missing)]

    def _far_behind(self, stamp_ns: int) -> bool:
        """More than ``max_gap`` sample periods behind the last emitted sample."""
        assert self._last_emitted is not None
        return round((self._last_emitted - stamp_ns) / self.sample_period_ns) > self.max_gap

    def _evict_farthest(self, stamp_ns: int) -> None:
        """Overflow: drop the pending sample farthest from ``stamp_ns`` (the oldest on a tie)."""
        order = self._order
        oldest, newest = order[0], order[-1]
        if newest - stamp_ns > stamp_ns - oldest:
            order.pop()
            del self._pending[newest]
        else:
            del order[0]
            del self._pending[oldest]
        self.counters.overflow += 1
        self.rejections += 1

    # -- many messages ----------------------------------------------------------------------------
    def add_batch(self, batch: MessageBatch) -> AlignedBlock:
        """Register many messages in arrival order; the samples that became complete, as arrays
        (the same samples and counters as :meth:`add` message by message)."""
        if len(batch) == 0:
            return AlignedBlock.empty()
        if int(batch.kinds.max()) >= len(self.kinds):
            raise ParameterError(f"message kind index out of range for kinds {self.kinds}")
        fast = self._pair_regular(batch)
        if fast is not None:
            self.batches_vectorised += 1
            return fast
        self.batches_per_message += 1
        out: list[AlignedSample] = []
        cols = self._cols
        for ki, stamp, row in zip(batch.kinds.tolist(), batch.stamps.tolist(),
                                  batch.values.tolist(), strict=True):  # fmt: skip
            out += self._add(ki, stamp, tuple([row[c] for c in cols[ki]]))
        return AlignedBlock.of(out)

    def _pair_regular(self, batch: MessageBatch) -> AlignedBlock | None:
        """The numpy way for a regular batch (see the module docstring), None otherwise.

        What is pending before the batch counts as messages that came first, so a sample whose
        other half is in the next batch still pairs. In a regular sequence sample k completes
        when the later of its messages arrives, after sample k − 1: nothing is a duplicate, out
        of order, lost or overflowed, and the surplus tail of the longer kind stays pending."""
        nk = len(self.kinds)
        if nk > 2:
            return None
        pend_stamps = sorted(self._pending)
        pend_kind = -1
        if pend_stamps:
            kinds_pending = {k for slot in self._pending.values() for k in slot}
            if len(kinds_pending) != 1 or any(len(s) != 1 for s in self._pending.values()):
                return None
            pend_kind = kinds_pending.pop()
        k = batch.kinds
        st = batch.stamps
        last = self._last_emitted
        lo, hi = int(st.min()), int(st.max())
        if pend_stamps:
            lo, hi = min(lo, pend_stamps[0]), max(hi, pend_stamps[-1])
        if hi >= _STAMP_LIMIT or lo <= -_STAMP_LIMIT:  # differences could overflow int64
            return None
        if nk == 1:
            if pend_stamps:
                return None
            if np.any(np.diff(st) <= 0) or (last is not None and st[0] <= last):
                return None
            return self._emit(st, [batch.values], last)
        idx = [np.flatnonzero(k == i) for i in range(2)]
        seqs = [st[i] for i in idx]
        rows = [batch.values[i] for i in idx]
        if pend_stamps:
            p = np.asarray(pend_stamps, dtype=np.int64)
            prow = np.full((p.size, len(CHANNELS)), math.nan)
            prow[:, self._cols[pend_kind]] = [self._pending[s][pend_kind] for s in pend_stamps]
            seqs[pend_kind] = np.concatenate([p, seqs[pend_kind]])
            rows[pend_kind] = np.concatenate([prow, rows[pend_kind]])
        for s in seqs:
            if s.size and (np.any(np.diff(s) <= 0) or (last is not None and s[0] <= last)):
                return None
        n = min(seqs[0].size, seqs[1].size)
        if not np.array_equal(seqs[0][:n], seqs[1][:n]):
            return None
        # messages of kind 0 seen minus kind 1, after each message (the pending ones first)
        start = len(pend_stamps) * (1 if pend_kind == 0 else -1)
        ahead = start + np.cumsum(np.where(k == 0, 1, -1))
        if np.abs(ahead).max(initial=abs(start)) > self.max_pending:
            return None
        # the surplus of the longer kind: pending afterwards (ascending, one kind)
        self._pending.clear()
        for i in range(2):
            own = rows[i][n:][:, self._cols[i]].tolist()
            for s, part in zip(seqs[i][n:].tolist(), own, strict=True):
                self._pending[s] = {i: tuple(part)}
        self._order = sorted(self._pending)
        return self._emit(seqs[0][:n], [rows[0][:n], rows[1][:n]], last)

    def _emit(
        self, stamps: NDArray[np.int64], rows: list[NDArray[np.float64]], last: int | None
    ) -> AlignedBlock:
        n = stamps.size
        values = np.full((n, len(CHANNELS)), math.nan)
        for i, cols in enumerate(self._cols):
            values[:, cols] = rows[i][:, cols]
        missing = np.zeros(n, dtype=np.int64)
        if n:
            prev = np.empty(n, dtype=np.int64)
            prev[1:] = stamps[:-1]
            if last is not None:
                prev[0] = last
            steps = np.rint((stamps - prev) / self.sample_period_ns).astype(np.int64)
            missing = np.maximum(0, steps - 1)
            if last is None:
                missing[0] = 0
            restart = missing > self.max_gap
            missing[restart] = self.max_gap
            self.counters.time_base_restarts += int(np.count_nonzero(restart))
            self._last_emitted = int(stamps[-1])
        self.counters.samples += n
        self.counters.gap_samples += int(missing.sum())
        return AlignedBlock(stamps.astype(np.int64, copy=True), missing, values)
