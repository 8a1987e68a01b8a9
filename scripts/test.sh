#!/usr/bin/env bash
# All tests (README command 2), run after scripts/setup.sh by `make test` (and by .ci/run): lint and type checks
# (scripts/lint.sh), then the two tiers of tests (tests/conftest.py): the unit tier on two workers (pytest-xdist:
# no test of it starts a process, a namespace or a ROS graph), then the graph tier alone, one test at a time
# (real-time runs need the machine to themselves). Fails when any of them fails; both tiers always run.
# Arguments go to both pytest runs (e.g. -x, -k NAME).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash scripts/lint.sh
status=0
echo "[test] pytest: unit tier (2 workers)"
"$repo/.venv/bin/python" -m pytest tests -m unit -n 2 "$@" || status=$?
echo "[test] pytest: graph tier"
"$repo/.venv/bin/python" -m pytest tests -m graph --durations=15 "$@" || status=$?
if [ "$status" -ne 0 ]; then
    echo "[test] FAILED: see the pytest summaries above" >&2
fi
exit "$status"
