#!/usr/bin/env bash
# The main job (README command 1), run after scripts/setup.sh by `make demo`.
# The stability reports of the paper's section-5 case and the section-6 rig (rtds_theory), a stepped
# graph run, and the emulated experiment: real time, recorded to a bag, analysed by rtds_analyze.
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
analyze="$repo/ros2_ws/install/rtds_analysis/lib/rtds_analysis/rtds_analyze"
echo "[demo] node graph, stepped (three processes): section 5 at delay 0.9, 20 time units"
"$experiment" --preset paper_section5 --delay 0.9 --mode stepped --duration 20 --no-safety --out "$out/graph_stepped"
# 500 Hz, not the preset's 1 kHz: on this 2-core machine, on a slow day, the recorder of a 1 kHz run lost
# 5-37 % of the samples (the run then fails, as it must); 1 kHz is measured by `make bench`. The watchdog:
# 0.25 s, not the default 10 sample periods: this VM stalls every process for up to 100 ms at times (BENCHMARKS 6d).
echo "[demo] the emulated experiment: section-6 rig in real time at 500 Hz (17 ms), 20 s, recorded to a bag"
"$experiment" --preset paper_experiment --mode realtime --duration 20 --sample-period 0.002 \
  --ros-param watchdog_timeout_s:=0.25 --out "$out/experiment" --json > "$out/experiment.json"
bag="$("$repo/.venv/bin/python" -c 'import json, sys; print(json.load(open(sys.argv[1]))["bag"])' "$out/experiment.json")"
echo "[demo] bag: $bag"
echo "[demo] analysis of the bag (rtds_analyze):"
"$analyze" "$bag" --out "$out/experiment/analysis"
echo "[demo] reports: $out/section5/report.md, $out/section6/report.md, $out/experiment/analysis/report.md"
