#!/usr/bin/env bash
# The main job (README command 1), run after scripts/setup.sh by `make demo`.
# Until the node graph exists (issue 3), the main job is the stability report of the paper's
# section-5 case (plus the section-6 rig), computed by the installed rtds_theory executable.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:-$repo/out/demo}"
theory="$repo/ros2_ws/install/rtds_core/lib/rtds_core/rtds_theory"
presets="$repo/ros2_ws/install/rtds_bringup/share/rtds_bringup/config"
mkdir -p "$out"
echo "[demo] section 5 (eq. 2.6, equation units): delays 0.2 (preset), 0.9, 1.2"
"$theory" report --params "$presets/paper_section5.yaml" --delays 0.9 1.2 --out "$out/section5"
echo "[demo] section 6 rig (SI units): delays 17 ms (preset), 67, 72, 95, 112 ms"
"$theory" report --params "$presets/paper_experiment.yaml" --delays 0.067 0.072 0.095 0.112 --max-delay 0.3 \
  --out "$out/section6"
echo "[demo] critical delays of section 5:"
"$theory" crossings --params "$presets/paper_section5.yaml" --max-delay 3
echo "[demo] rightmost roots of section 5 at delay 0.9:"
"$theory" roots --params "$presets/paper_section5.yaml" --delay 0.9 --count 3
experiment="$repo/ros2_ws/install/rtds_bringup/lib/rtds_bringup/rtds_experiment"
echo "[demo] node graph, stepped (three processes): section 5 at delay 0.9, 20 time units"
"$experiment" --preset paper_section5 --delay 0.9 --mode stepped --duration 20 --out "$out/graph_stepped"
echo "[demo] node graph, real time at 1 kHz: section-6 rig at 17 ms, 10 s"
"$experiment" --preset paper_experiment --mode realtime --duration 10 --out "$out/graph_realtime"
echo "[demo] reports: $out/section5/report.md and $out/section6/report.md; graph runs: $out/graph_*/summary.json"
