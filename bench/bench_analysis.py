"""Recording and offline-analysis benchmarks (issue 4): recorder_node throughput with zero loss, and
rtds_analyze on a 1-hour, 1 kHz, three-topic bag (wall time and peak RSS).

    .venv/bin/python bench/bench_analysis.py [--quick] [--json FILE] [--markdown FILE]

* **recorder**: ``tests/graph/sample_publisher.py`` publishes interface_command, load_cell and encoder (one
  message each per tick) at increasing tick rates for a fixed time while the installed recorder_node
  records them into an MCAP bag; per rate: messages/s actually published (the Python publisher has its
  own ceiling), messages recorded (from the bag's metadata.yaml), lost = published - recorded. The figure
  is the highest published rate with nothing lost.
* **offline**: a synthetic bag of 3 600 000 samples (1 h at 1 kHz) on interface_command, interface_force
  and encoder (the messages the nodes publish, our codec) is written once, then the installed
  ``rtds_analyze BAG --json`` runs on it in a child process: wall time, and its peak RSS (getrusage of
  that child) next to the size of the arrays it needs (two float64 + int64 columns of the run's length
  and the sample grid).
Every ROS process has a hard timeout, its own ROS_DOMAIN_ID, discovery limited to this host; Fast DDS
files left in /dev/shm are removed (bench_graph's helpers). ``render`` gives the rows and the section
that bench/run_benchmarks.py puts into BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml
from bench_graph import INSTALL, PYTHON, REPO, Processes, next_domain, ros_env, shm_cleanup

RECORDER = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "recorder_node"
ANALYZE = INSTALL / "rtds_analysis" / "lib" / "rtds_analysis" / "rtds_analyze"
PUBLISHER = REPO / "tests" / "graph" / "sample_publisher.py"
RECORDER_GOAL = 30000.0  # messages/s with zero loss
OFFLINE_GOAL_S = 30.0

GENERATE = textwrap.dedent("""
    import sys, numpy as np
    from rtds_analysis.bag import BagWriter
    from rtds_common.sensor_codec import JointStateEncoder
    from rtds_common.trajectory_codec import encode_trajectory
    n = int(sys.argv[2])
    bag = BagWriter(sys.argv[1])
    topics = (("/interface_command", "trajectory_msgs/msg/JointTrajectory"),
              ("/interface_force", "trajectory_msgs/msg/JointTrajectory"), ("/encoder", "sensor_msgs/msg/JointState"))
    for topic, msgtype in topics:
        bag.add_topic(topic, msgtype)
    encoder = JointStateEncoder("interface")
    one, delayed = np.zeros(1, np.int64), np.full(1, 17_000_000, np.int64)
    k = np.arange(n)
    x = 2e-3 * np.sin(2 * np.pi * 2.0 * k * 1e-3) + 2e-4 * np.exp(-0.1 * k * 1e-3) * np.sin(26.4 * k * 1e-3)
    y = np.r_[np.zeros(17), x[:-17]]
    for i in range(n):
        s = i * 1_000_000
        xi, yi = x[i:i + 1], y[i:i + 1]
        bag.write("/interface_command", s, encode_trajectory(s, one, "interface", positions=xi, velocities=xi,
                                                             accelerations=xi))
        bag.write("/interface_force", s, encode_trajectory(s - 17_000_000, delayed, "interface", positions=yi,
                                                           effort=yi))
        bag.write("/encoder", s, encoder.encode(s, float(yi[0]), 0.0))
    bag.close()
""")

MEASURE = textwrap.dedent("""
    import json, resource, subprocess, sys, time
    started = time.perf_counter()
    done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
    wall = time.perf_counter() - started
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    print(json.dumps({"wall_s": wall, "peak_rss_bytes": rss, "exit": done.returncode,
                      "stdout": done.stdout[-4000:], "stderr": done.stderr[-2000:]}))
""")


def recorded_counts(bag: Path) -> dict[str, int]:
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}


def run_recorder(rate_hz: float, duration_s: float, work: Path) -> dict[str, Any]:
    domain = next_domain()
    env = ros_env(domain)
    bag = work / f"recorder_{rate_hz:g}"
    with shm_cleanup(), Processes() as procs:
        recorder = procs.start("recorder", [str(RECORDER), "--ros-args", "-p", f"bag_path:={bag}", "-p",
                                            "topics:=['interface_command', 'load_cell', 'encoder']"], env)
        publisher = procs.start("publisher", [PYTHON, str(PUBLISHER), "--rate-hz", repr(rate_hz), "--duration-s",
                                              repr(duration_s)], env, stdout_pipe=True)
        try:
            out, _ = publisher.communicate(timeout=duration_s * 3 + 90.0)
            recorder.wait(timeout=60.0)
        except subprocess.TimeoutExpired:
            return {"rate_hz": rate_hz, "error": "timed out"}
    lines = [line for line in out.decode(errors="replace").splitlines() if line.startswith("{")]
    if not lines or recorder.returncode != 0 or not (bag / "metadata.yaml").exists():
        return {"rate_hz": rate_hz, "error": f"publisher/recorder failed (recorder exit {recorder.returncode})"}
    report = json.loads(lines[-1])
    if "error" in report:
        return {"rate_hz": rate_hz, "error": report["error"]}
    published = sum(report["published"].values())
    counts = recorded_counts(bag)
    recorded = sum(counts.values()) - 1  # minus the end marker on interface_command
    return {"rate_hz": rate_hz, "published": published, "recorded": recorded, "lost": published - recorded,
            "published_per_s": published / report["elapsed_s"], "elapsed_s": report["elapsed_s"]}


def part_recorder(quick: bool, work: Path) -> dict[str, Any]:
    duration = 3.0 if quick else 10.0
    runs = []
    for rate in ((2000.0, 8000.0) if quick else (2000.0, 5000.0, 8000.0, 11000.0, 14000.0)):
        runs.append(run_recorder(rate, duration, work))
        print(f"[bench_analysis] recorder at {rate:g} ticks/s: {runs[-1]}", file=sys.stderr, flush=True)
    clean = [r["published_per_s"] for r in runs if r.get("lost") == 0]
    return {"duration_s": duration, "runs": runs, "best_zero_loss_per_s": max(clean) if clean else math.nan}


def part_offline(quick: bool, work: Path) -> dict[str, Any]:
    samples = 360_000 if quick else 3_600_000
    bag = work / "offline_bag"
    started = time.perf_counter()
    generated = subprocess.run([PYTHON, "-c", GENERATE, str(bag), str(samples)], capture_output=True, text=True,
                               timeout=3600)
    if generated.returncode != 0:
        return {"error": "bag generation failed: " + generated.stderr[-500:]}
    generation_s = time.perf_counter() - started
    size = sum(p.stat().st_size for p in bag.iterdir())
    measured = subprocess.run([PYTHON, "-c", MEASURE, str(ANALYZE), str(bag), "--json", "--out",
                               str(work / "offline_analysis")], capture_output=True, text=True, timeout=3600)
    result = json.loads(measured.stdout.strip().splitlines()[-1])
    if result["exit"] != 0:
        return {"error": "rtds_analyze failed: " + result["stderr"][-500:]}
    summary = json.loads(result["stdout"].strip().splitlines()[-1])
    arrays = samples * (8 + 8) * 2 + samples * 8 * 3  # two (time, value) columns, time + two grid columns
    return {"samples": samples, "messages": 3 * samples, "bag_bytes": size, "generation_s": generation_s,
            "wall_s": result["wall_s"], "peak_rss_bytes": result["peak_rss_bytes"], "array_bytes": arrays,
            "regime": summary["regime"], "identified_root": summary["identified_root"]}


def render(result: dict[str, Any], number: str = "7") -> tuple[list[tuple[str, str, str, str, str]], str]:
    rows: list[tuple[str, str, str, str, str]] = []
    lines = ["### 7. Recording and offline analysis (bench/bench_analysis.py)", ""]
    recorder = result.get("recorder")
    if recorder:
        lines += [f"**recorder_node** (MCAP, raw CDR), three topics, {recorder['duration_s']:g} s per rate; "
                  "published = what `sample_publisher.py` managed to send, recorded = metadata.yaml counts.", "",
                  "| tick rate asked | published msg/s | published | recorded | lost |", "|---|---|---|---|---|"]
        for run in recorder["runs"]:
            if "error" in run:
                lines.append(f"| {run['rate_hz']:g}/s | {run['error']} | | | |")
            else:
                lines.append(f"| {run['rate_hz']:g}/s | {run['published_per_s']:.0f} | {run['published']} | "
                             f"{run['recorded']} | {run['lost']} |")
        best = recorder["best_zero_loss_per_s"]
        lines.append("")
        rows.append((number, "recorder_node: messages/s recorded with zero loss (highest rate tried)",
                     f"{best:.0f} msg/s", f">= {RECORDER_GOAL:.0f} msg/s",
                     "PASS" if best >= RECORDER_GOAL else "MISS"))
    offline = result.get("offline")
    if offline:
        if "error" in offline:
            lines.append(f"Offline analysis: {offline['error']}")
            rows.append((number + "b", "rtds_analyze, 1 h at 1 kHz, 3 topics", "failed", f"<= {OFFLINE_GOAL_S:g} s",
                         "MISS"))
        else:
            hours = offline["samples"] / 3.6e6
            lines += [f"**rtds_analyze** on a synthetic bag of {offline['samples']} samples ({hours:g} h at 1 kHz, "
                      f"{offline['messages']} messages, {offline['bag_bytes'] / 1e6:.0f} MB; written in "
                      f"{offline['generation_s']:.0f} s): wall time {offline['wall_s']:.1f} s, peak RSS "
                      f"{offline['peak_rss_bytes'] / 1e6:.0f} MB (the arrays it needs: "
                      f"{offline['array_bytes'] / 1e6:.0f} MB; the rest is the interpreter, numpy/scipy/matplotlib "
                      f"and rosbags). Result: {offline['regime']}, identified root {offline['identified_root']}.",
                      ""]
            rows.append((number + "b", f"rtds_analyze, {hours:g} h at 1 kHz, 3 topics: wall time (peak RSS)",
                         f"{offline['wall_s']:.1f} s ({offline['peak_rss_bytes'] / 1e6:.0f} MB)",
                         f"<= {OFFLINE_GOAL_S:g} s", "PASS" if offline["wall_s"] <= OFFLINE_GOAL_S and hours >= 1
                         else "MISS"))
    return rows, "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--markdown", type=Path)
    parser.add_argument("--parts", default="recorder,offline")
    args = parser.parse_args(argv)
    result: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="rtds_bench_analysis_") as folder:
        work = Path(folder)
        if "recorder" in args.parts:
            print("[bench_analysis] recorder ...", file=sys.stderr, flush=True)
            result["recorder"] = part_recorder(args.quick, work)
        if "offline" in args.parts:
            print("[bench_analysis] offline ...", file=sys.stderr, flush=True)
            result["offline"] = part_offline(args.quick, work)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1))
    rows, section = render(result)
    if args.markdown is not None:
        args.markdown.write_text(section + "\n")
    print("\n".join(" | ".join(r) for r in rows))
    print(section)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
