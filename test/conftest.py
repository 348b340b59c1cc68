"""Test-wide settings: hypothesis profiles (bounded in CI, long in scripts/fuzz.sh)."""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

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
