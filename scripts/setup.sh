#!/usr/bin/env bash
# Create .venv with everything clid_ros needs (ROS 2 Jazzy rclpy from PyPI wheels, numpy, scipy,
# mcap, numba, test tools) and install clid_ros into it in editable mode. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --upgrade pip
.venv/bin/python -m pip install --quiet -r requirements-dev.txt
.venv/bin/python -m pip install --quiet --no-deps -e .
echo "clid_ros installed in $(pwd)/.venv"
