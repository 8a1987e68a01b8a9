#!/usr/bin/env bash
# One-command setup on a fresh machine (Python 3.11, no ROS install):
#   creates .venv, installs the pinned ROS 2 Jazzy wheels and the numeric stack from PyPI,
#   builds ros2_ws with colcon, and makes the installed packages importable from .venv.
# Idempotent and fast on re-runs: pip is skipped when the requirement files are unchanged,
# colcon is skipped when no source file changed.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
python="${PYTHON:-python3.11}"
command -v "$python" >/dev/null 2>&1 || python=python3
venv="$repo/.venv"
with_bench=0
[ "${1:-}" = "--bench" ] && with_bench=1

if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating $venv"
  "$python" -m venv "$venv"
fi
req_files=(requirements/runtime.txt requirements/python.txt requirements/dev.txt requirements/constraints.txt)
[ "$with_bench" = 1 ] && req_files+=(requirements/bench.txt)
stamp="$venv/.rtds-requirements.sha256"
want="$(cat "${req_files[@]}" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing pinned requirements"
  extra=()
  [ "$with_bench" = 1 ] && extra=(-r requirements/bench.txt)
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check \
    -r requirements/runtime.txt -r requirements/dev.txt "${extra[@]}" -c requirements/constraints.txt \
    2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
  echo "$want" > "$stamp"
fi

# colcon build of the workspace, skipped when nothing under ros2_ws/src and no requirement changed (a new
# colcon extension, such as the bash one that writes install/setup.bash, needs a build to take effect).
build_stamp="$repo/ros2_ws/install/.rtds-src.sha256"
src_hash="$( (cd ros2_ws/src && find . -type f ! -path '*/__pycache__/*' ! -name '*.pyc' -print0 | sort -z | xargs -0 sha256sum; cat "$repo/requirements/runtime.txt" "$repo/requirements/python.txt" "$repo/requirements/constraints.txt") | sha256sum | cut -d' ' -f1)"
if [ ! -f "$build_stamp" ] || [ "$(cat "$build_stamp")" != "$src_hash" ]; then
  echo "[setup] colcon build of ros2_ws"
  (cd ros2_ws && PATH="$venv/bin:$PATH" "$venv/bin/colcon" build \
      --event-handlers console_direct- >/dev/null) || {
    echo "[setup] colcon build failed; re-run: cd ros2_ws && ../.venv/bin/colcon build" >&2; exit 1; }
  echo "$src_hash" > "$build_stamp"
fi

# Make the colcon-installed Python packages importable from the venv (this replaces
# 'source install/setup.bash' for the executables in ros2_ws/install/<pkg>/lib/<pkg>/).
site="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
: > "$site/rtds_workspace.pth"
for pkg_site in "$repo"/ros2_ws/install/*/lib/python3*/site-packages; do
  [ -d "$pkg_site" ] && echo "$pkg_site" >> "$site/rtds_workspace.pth"
done
echo "[setup] ready: $venv, ros2_ws/install"
