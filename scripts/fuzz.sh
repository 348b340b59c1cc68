#!/usr/bin/env bash
# The property-based tests (pytest -m property) with many more examples than CI runs
# (hypothesis profile "long": HYPOTHESIS_MAX_EXAMPLES per property, default 3000), then the
# number of generated cases per test and in total (hypothesis' own statistics).
#   bash scripts/fuzz.sh [pytest args, e.g. test/test_csvio.py]
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
log=$(mktemp)
trap 'rm -f "$log"' EXIT
set +e
HYPOTHESIS_PROFILE=long .venv/bin/python -m pytest -q -m property --hypothesis-show-statistics \
  "$@" >"$log" 2>&1
rc=$?
set -e
grep -E "passed|failed|error" "$log" | tail -n 1
awk '
  /^test.*::.*:$/ { name = $0; sub(/:$/, "", name) }
  /passing, [0-9]+ failing/ {
    n = $2 + $4; total += n; fails += $4; printf "%8d cases  %s\n", n, name
  }
  END { printf "%8d cases in total, %d failing\n", total, fails }
' "$log"
if [ "$rc" -ne 0 ]; then
  grep -v "^  " "$log" | tail -n 40
fi
exit "$rc"
