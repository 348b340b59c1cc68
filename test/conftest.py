"""Test-wide settings: hypothesis profiles (bounded in CI, long in scripts/fuzz.sh)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

from clid_ros.core.closedloop import LoopData, simulate
from clid_ros.core.poly import RST
from clid_ros.core.scenarios import build

# CI: a bounded number of examples per property, no per-example deadline (a loaded 2-core
# machine makes timings meaningless); `HYPOTHESIS_PROFILE=long` (scripts/fuzz.sh) runs many more
settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "long",
    max_examples=int(os.environ.get("HYPOTHESIS_MAX_EXAMPLES", "3000")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="module")
def simubf() -> LoopData:
    """The SIMUBF loop, seed 0, 1024 samples (validation tests)."""
    return simulate(build("simubf", seed=0, samples=1024))


@pytest.fixture(scope="module")
def simubf_ctrl() -> RST:
    """SIMUBF's controller as the predictor sees it."""
    return build("simubf", seed=0, samples=1024).predictor_controller


@pytest.fixture
def context() -> Iterator[Any]:
    """An rclpy context for nodes built in the test process (:func:`test.rosutil.rclpy_context`)."""
    from .rosutil import rclpy_context

    with rclpy_context() as ctx:
        yield ctx
