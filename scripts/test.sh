#!/usr/bin/env bash
# All tests (README command 2), run after scripts/setup.sh by `make test` (and by .ci/run): lint and type checks
# (scripts/lint.sh), then every tier of tests (tests/conftest.py: unit and graph). Fails when any of them fails.
# Arguments go to pytest (e.g. -m unit: what `make test-unit` runs, without the lint).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
bash scripts/lint.sh
echo "[test] pytest"
"$repo/.venv/bin/python" -m pytest tests "$@"
