#!/usr/bin/env bash
# Lint (ruff), type-check the whole package (mypy) and run the whole test suite (pytest).
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
.venv/bin/ruff check clid_ros test benchmarks
.venv/bin/ruff format --check clid_ros test benchmarks
.venv/bin/mypy clid_ros
# pytest exits 5 when it collected nothing: with set -e that fails the check, as it should
.venv/bin/python -m pytest -q "$@"
