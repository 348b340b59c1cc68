#!/usr/bin/env bash
# The property-based tests with many more examples than CI runs (hypothesis profile "long").
set -euo pipefail
cd "$(dirname "$0")/.."
HYPOTHESIS_PROFILE=long .venv/bin/python -m pytest -q -m property "$@"
