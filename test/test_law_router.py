"""The estimator's routing of loop messages to the identification of their controller law
(core/online.py LawRouter, core/switches.py), without ROS: whatever the order of a switch's
description and its samples, the new identification gets exactly the samples stamped from the
switch on, and equals an identification fed only those samples."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from clid_ros.core.errors import DataError
from clid_ros.core.estimators import Estimator, EstimatorConfig
from clid_ros.core.online import LawRouter, LawRun, OnlineIdentifier, OnlineSettings
from clid_ros.core.switches import StampWindow, switch_fields

from .test_online import CTRL, DATA, Message, T, u_msg, y_msg

CFG = EstimatorConfig("cloe", 2, 2, 0)


def ident(start: int | None = None, samples: int = 0) -> OnlineIdentifier:
    return OnlineIdentifier(OnlineSettings(config=CFG, controller=CTRL, sample_time=T / 1e9,
                                           samples=samples, window=StampWindow(start)))  # fmt: skip


def messages(lo: int, hi: int) -> list[Message]:
    out: list[Message] = []
    for k in range(lo, hi):
        out += [y_msg(k), u_msg(k)]
    return out


def bare_theta(lo: int, hi: int) -> np.ndarray:
    """The estimator core on exactly the samples lo … hi - 1 (an independent feed)."""
    est = Estimator(CFG, CTRL)
    for k in range(lo, hi):
        est.update(float(DATA.y[k]), float(DATA.r[k]), float(DATA.u[k]))
    return est.theta


SWITCH = 150  # the sample of the switch
END = 300


@pytest.mark.parametrize("arrived", [0, 1, 40, 149, 150, 151, 200])
def test_the_new_law_gets_exactly_its_samples_whenever_its_description_comes(
    arrived: int,
) -> None:
    """The description of the switch at sample 150 arrives after ``arrived`` samples (before
    the switch: a stamp in the future; after it: the ring replays the new law's samples)."""
    router = LawRouter()
    first = LawRun(ident())
    router.start(first)
    stream = messages(0, END)
    for kind, stamp, vals in stream[: 2 * arrived]:
        router.add(kind, stamp, vals)
    new = LawRun(ident(SWITCH * T), index=1, stamp=SWITCH * T)
    router.switch(new)
    for kind, stamp, vals in stream[2 * arrived :]:
        router.add(kind, stamp, vals)
    assert new.ident.samples == END - SWITCH
    assert np.array_equal(new.ident.estimator.theta, bare_theta(SWITCH, END))
    assert new.ident.alignment()["lost"] == 0 and new.ident.alignment()["gap_samples"] == 0
    # the first law's identification: abandoned (never finishes); it got samples of the new
    # law only when the description came after them
    assert router.abandoned == 1 and router.previous is None
    got = first.ident.samples
    assert got == max(SWITCH, arrived)


def test_a_description_after_a_sample_straddling_the_switch_is_replayed_in_arrival_order() -> None:
    """y of the switch sample before the description, its u after: paired in the new law."""
    router = LawRouter()
    router.start(LawRun(ident()))
    stream = messages(0, 200)
    cut = 2 * SWITCH + 1  # y(150) in, u(150) not yet
    for m in stream[:cut]:
        router.add(*m)
    new = LawRun(ident(SWITCH * T), index=1, stamp=SWITCH * T)
    router.switch(new)
    for m in stream[cut:]:
        router.add(*m)
    assert new.ident.samples == 50
    assert np.array_equal(new.ident.estimator.theta, bare_theta(SWITCH, 200))


def test_a_finished_identification_is_not_abandoned_and_late_stragglers_are_dropped() -> None:
    router = LawRouter()
    first = LawRun(ident(samples=100))
    router.start(first)
    stream = messages(0, END)
    for m in stream[: 2 * 120]:
        router.add(*m)
    assert first.ident.finished
    new = LawRun(ident(SWITCH * T, samples=100), index=1, stamp=SWITCH * T)
    router.switch(new)
    for m in stream[2 * 120 :]:
        router.add(*m)
    assert router.abandoned == 0 and router.mixed_results == 0
    assert new.ident.finished and new.ident.samples == 100
    assert np.array_equal(new.ident.estimator.theta, bare_theta(SWITCH, SWITCH + 100))
    assert np.array_equal(first.ident.estimator.theta, bare_theta(0, 100))
    # a message stamped before the switch, once the new law has samples: counted, not fed
    new.ident.add(*y_msg(10))
    assert new.ident.outside_window == 1


def test_a_result_that_took_samples_of_the_next_law_is_counted() -> None:
    notes: list[str] = []
    router = LawRouter(notify=lambda what, old, new: notes.append(what))
    first = LawRun(ident(samples=100))
    router.start(first)
    for m in messages(0, 120):
        router.add(*m)
    router.switch(LawRun(ident(90 * T), index=1, stamp=90 * T))
    assert router.mixed_results == 1 and notes == ["mixed"]


def test_the_ring_is_bounded_and_a_switch_beyond_it_is_counted_short() -> None:
    notes: list[str] = []
    router = LawRouter(capacity=64, notify=lambda what, old, new: notes.append(what))
    router.start(LawRun(ident()))
    for m in messages(0, 200):
        router.add(*m)
    assert len(router.ring) == 64
    new = LawRun(ident(100 * T), index=1, stamp=100 * T)
    router.switch(new)
    assert router.replay_short == 1 and "short" in notes
    assert new.ident.samples == 32  # what the ring still held: samples 168 … 199


def test_a_window_equals_feeding_only_its_messages_per_message_and_in_batches() -> None:
    from .test_online import batch_of

    stream = messages(0, END)
    a = ident(SWITCH * T)
    for m in stream:
        a.add(*m)
    b = ident(SWITCH * T)
    b.add_batch(batch_of(stream))
    c = ident()
    for m in messages(SWITCH, END):
        c.add(*m)
    for x in (a, b):
        assert np.array_equal(x.estimator.theta, c.estimator.theta)
        assert x.outside_window == 2 * SWITCH
    d = ident(0)
    d.limit(37)
    d.add_batch(batch_of(stream))
    assert d.finished and d.samples == 37
    assert np.array_equal(d.estimator.theta, bare_theta(0, 37))


# -- the switch fields of a description ----------------------------------------------------------


def test_switch_fields_of_good_descriptions() -> None:
    assert switch_fields({}) == (0, None)
    assert switch_fields({"switch_index": 0, "switch_stamp": None}) == (0, None)
    assert switch_fields({"switch_index": 3, "switch_stamp": 12}) == (3, 12)


BAD_VALUES = st.one_of(
    st.none(), st.booleans(), st.floats(allow_nan=True), st.text(max_size=5),
    st.integers(min_value=-(2**70), max_value=2**70), st.lists(st.integers(), max_size=2),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
)  # fmt: skip


@pytest.mark.property
@given(index=BAD_VALUES, stamp=BAD_VALUES)
def test_switch_fields_refuse_in_one_line_or_give_a_consistent_pair(index: Any, stamp: Any) -> None:
    desc = {"switch_index": index, "switch_stamp": stamp}
    try:
        got = switch_fields(json.loads(json.dumps(desc)))
    except DataError as exc:
        text = str(exc)
        assert "\n" not in text and text.startswith("controller description: switch_")
        return
    i, s = got
    assert isinstance(i, int) and not isinstance(i, bool) and i >= 0
    assert (s is None) == (i == 0)
    assert s is None or 0 <= s < 2**63
