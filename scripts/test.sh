#!/usr/bin/env bash
# All tests (README command 2), run after scripts/setup.sh by `make test` (and by .ci/run): lint and type checks
# (scripts/lint.sh), then the two tiers of tests (tests/conftest.py): the unit tier on two workers (pytest-xdist:
# no test of it starts a process, a namespace or a ROS graph), then the graph tier: its deadline_free modules
# (every run stepped: no deadline to miss) two at a time, each worker in its own half of the ROS domains
# (tests/graph/conftest.py), then the rest alone, one test at a time (real-time runs need the machine to
# themselves). Fails when any of them fails; every pass always runs. Arguments go to every pytest run (e.g. -x).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash scripts/lint.sh
status=0
run_pass() {  # one pytest run; "no test selected" (exit 5) fails only without arguments (a filter may select none)
    local rc=0
    "$repo/.venv/bin/python" -m pytest tests "$@" || rc=$?
    if [ "$rc" -ne 0 ] && { [ "$rc" -ne 5 ] || [ "$filtered" -eq 0 ]; }; then
        status=$rc
    fi
}
filtered=$#
echo "[test] pytest: unit tier (2 workers)"
run_pass -m unit -n 2 "$@"
echo "[test] pytest: graph tier, stepped modules (2 workers)"
run_pass -m "graph and deadline_free" -n 2 --dist loadfile --durations=10 "$@"
echo "[test] pytest: graph tier, the rest (one at a time)"
run_pass -m "graph and not deadline_free" --durations=15 "$@"
if [ "$status" -ne 0 ]; then
    echo "[test] FAILED: see the pytest summaries above" >&2
fi
exit "$status"
