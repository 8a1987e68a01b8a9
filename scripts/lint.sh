#!/usr/bin/env bash
# Lint and type checks (make lint; scripts/test.sh runs them first): ruff, then mypy --strict on rtds_core and on
# the ROS packages (rclpy's own API is partly untyped: those calls are allowed, pyproject.toml).
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
venv="$repo/.venv"
echo "[lint] ruff"
"$venv/bin/ruff" check .
echo "[lint] mypy --strict (rtds_core; the ROS packages with rclpy's untyped calls allowed)"
(cd ros2_ws/src/rtds_core && MYPYPATH=. "$venv/bin/mypy" --strict -p rtds_core)
(cd ros2_ws/src && MYPYPATH=rtds_core:rtds_common:rtds_msd_model:rtds_transfer:rtds_beam_emulator:rtds_bringup:rtds_analysis \
  "$venv/bin/mypy" --strict -p rtds_common -p rtds_msd_model -p rtds_transfer -p rtds_beam_emulator -p rtds_bringup -p rtds_analysis)
