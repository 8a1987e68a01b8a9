#!/usr/bin/env bash
# All tests (README command 2), run after scripts/setup.sh by `make test` (and by .ci/run).
# Fails when any test fails, and when lint or type checks fail.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
venv="$repo/.venv"
echo "[test] ruff"
"$venv/bin/ruff" check .
echo "[test] mypy --strict (rtds_core; the ROS packages with rclpy's untyped calls allowed)"
(cd ros2_ws/src/rtds_core && MYPYPATH=. "$venv/bin/mypy" --strict -p rtds_core)
(cd ros2_ws/src && MYPYPATH=rtds_core:rtds_common:rtds_msd_model:rtds_transfer:rtds_beam_emulator:rtds_bringup:rtds_analysis \
  "$venv/bin/mypy" --strict -p rtds_common -p rtds_msd_model -p rtds_transfer -p rtds_beam_emulator -p rtds_bringup -p rtds_analysis)
echo "[test] pytest"
"$venv/bin/python" -m pytest tests "$@"
