"""core.blas.one_thread: every loaded BLAS at one thread inside, the previous limits after;
nested blocks in one thread, blocks in two threads one at a time."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from threadpoolctl import threadpool_info

from clid_ros.core import pem
from clid_ros.core.blas import one_thread


def blas_threads() -> list[int]:
    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]


def test_one_thread_inside_and_restored_after() -> None:
    before = blas_threads()
    assert before, "numpy's BLAS is visible to threadpoolctl"
    with one_thread():
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_restored_after_an_exception() -> None:
    before = blas_threads()
    with pytest.raises(RuntimeError), one_thread():
        raise RuntimeError("inside")
    assert blas_threads() == before


def test_nested_blocks_restore_at_the_outermost() -> None:
    before = blas_threads()
    with one_thread():
        with one_thread():
            pass
        assert blas_threads() == [1] * len(before)
    assert blas_threads() == before


def test_blocks_in_two_threads_run_one_at_a_time() -> None:
    """B asks for a block while A holds one: B enters after A has left (each thread sets and
    lifts its own limit), and the limits of before are back after both."""
    before = blas_threads()
    log: list[str] = []
    b_asking, b_inside = threading.Event(), threading.Event()
    seen: dict[str, list[int]] = {}

    def b() -> None:
        b_asking.set()
        with one_thread():
            log.append("B in")
            seen["B"] = blas_threads()
            b_inside.set()
        log.append("B out")

    tb = threading.Thread(target=b)
    with one_thread():
        log.append("A in")
        tb.start()
        assert b_asking.wait(10)
        assert not b_inside.wait(0.2), "B entered while A held the limit"
        log.append("A out")
    tb.join(10)
    assert log == ["A in", "A out", "B in", "B out"]
    assert seen["B"] == [1] * len(before)
    assert blas_threads() == before


def test_fits_leave_the_limits_as_they_were() -> None:
    before = blas_threads()
    rng = np.random.default_rng(3)
    u = rng.standard_normal(300)
    y = np.convolve(u, [0.0, 1.0, 0.5])[:300] + 0.1 * rng.standard_normal(300)
    pem.arx(y, u, 1, 2)
    pem.armax(y, u, 1, 2, 1)
    assert blas_threads() == before
