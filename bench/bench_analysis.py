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
import os
import select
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
MEMORY_SLACK = 1.25  # peak RSS may grow by the needed arrays + 25 % per sample (transients)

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


def process_cpu_s(pid: int) -> float | None:
    """CPU seconds (user + system, all threads) of a live process so far, from /proc; None if it is gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime (fields 14, 15)


def wait_with_cpu_s(process: subprocess.Popen[bytes], timeout_s: float) -> float:
    """Wait for ``process`` to end (it is reaped here, its returncode set): its total CPU seconds."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid, status, usage = os.wait4(process.pid, os.WNOHANG)
        if pid:
            process.returncode = os.waitstatus_to_exitcode(status)
            return float(usage.ru_utime + usage.ru_stime)
        if time.monotonic() > deadline:
            raise subprocess.TimeoutExpired(str(process.args), timeout_s)
        time.sleep(0.02)


def run_recorder(rate_hz: float, duration_s: float, work: Path) -> dict[str, Any]:
    """One rate: messages published and recorded, and the CPU time per message of the publisher (while it
    published) and of the recorder (from the publisher's first tick to the recorder's exit: the messages,
    the drain and closing the bag)."""
    domain = next_domain()
    env = ros_env(domain)
    bag = work / f"recorder_{rate_hz:g}"
    with shm_cleanup(), Processes() as procs:
        recorder = procs.start("recorder", [str(RECORDER), "--ros-args", "-p", f"bag_path:={bag}", "-p",
                                            "topics:=['interface_command', 'load_cell', 'encoder']"], env)
        publisher = procs.start("publisher", [PYTHON, str(PUBLISHER), "--rate-hz", repr(rate_hz), "--duration-s",
                                              repr(duration_s)], env, stdout_pipe=True)
        assert publisher.stdout is not None
        try:
            ready, _, _ = select.select([publisher.stdout], [], [], 90.0)
            started = publisher.stdout.readline() if ready else b""
            recorder_cpu_at_start = process_cpu_s(recorder.pid)
            out, _ = publisher.communicate(timeout=duration_s * 3 + 90.0)
            recorder_cpu = wait_with_cpu_s(recorder, 60.0)
        except subprocess.TimeoutExpired:
            return {"rate_hz": rate_hz, "error": "timed out"}
    lines = [line for line in out.decode(errors="replace").splitlines() if line.startswith("{")]
    if not started.startswith(b"{") or not lines or recorder.returncode != 0 or not (bag / "metadata.yaml").exists():
        return {"rate_hz": rate_hz, "error": f"publisher/recorder failed (recorder exit {recorder.returncode})"}
    report = json.loads(lines[-1])
    if "error" in report:
        return {"rate_hz": rate_hz, "error": report["error"]}
    published = sum(report["published"].values())
    counts = recorded_counts(bag)
    recorded = sum(counts.values()) - 1  # minus the end marker on interface_command
    recorder_s = recorder_cpu - recorder_cpu_at_start if recorder_cpu_at_start is not None else math.nan
    return {"rate_hz": rate_hz, "published": published, "recorded": recorded, "lost": published - recorded,
            "published_per_s": published / report["elapsed_s"], "elapsed_s": report["elapsed_s"],
            "publisher_cpu_us_per_message": 1e6 * report["cpu_s"] / published,
            "recorder_cpu_us_per_message": 1e6 * recorder_s / max(recorded, 1)}


def part_recorder(quick: bool, work: Path) -> dict[str, Any]:
    duration = 3.0 if quick else 10.0
    runs = []
    for rate in ((2000.0, 8000.0) if quick else (2000.0, 5000.0, 8000.0, 9000.0, 10000.0, 11000.0, 14000.0)):
        runs.append(run_recorder(rate, duration, work))
        print(f"[bench_analysis] recorder at {rate:g} ticks/s: {runs[-1]}", file=sys.stderr, flush=True)
    clean = [r for r in runs if r.get("lost") == 0]
    best = max(clean, key=lambda r: r["published_per_s"]) if clean else None
    return {"duration_s": duration, "runs": runs, "cpus": len(os.sched_getaffinity(0)),
            "best_zero_loss_per_s": best["published_per_s"] if best else math.nan, "best_run": best}


ARRAY_BYTES_PER_SAMPLE = (8 + 8) * 2 + 8 * 3  # two (time, value) columns as read, then time + two grid columns


def offline_run(samples: int, work: Path) -> dict[str, Any]:
    """Write a synthetic bag of ``samples`` samples, run the installed rtds_analyze on it in a child process:
    wall time and peak RSS (getrusage of that child)."""
    bag = work / f"offline_bag_{samples}"
    started = time.perf_counter()
    generated = subprocess.run([PYTHON, "-c", GENERATE, str(bag), str(samples)], capture_output=True, text=True,
                               timeout=3600)
    if generated.returncode != 0:
        return {"error": "bag generation failed: " + generated.stderr[-500:]}
    generation_s = time.perf_counter() - started
    size = sum(p.stat().st_size for p in bag.iterdir())
    measured = subprocess.run([PYTHON, "-c", MEASURE, str(ANALYZE), str(bag), "--json", "--out",
                               str(work / f"offline_analysis_{samples}")], capture_output=True, text=True, timeout=3600)
    result = json.loads(measured.stdout.strip().splitlines()[-1])
    for path in bag.iterdir():  # the bags are large: keep one at a time on disk
        path.unlink()
    bag.rmdir()
    if result["exit"] != 0:
        return {"error": "rtds_analyze failed: " + result["stderr"][-500:]}
    summary = json.loads(result["stdout"].strip().splitlines()[-1])
    return {"samples": samples, "messages": 3 * samples, "bag_bytes": size, "generation_s": generation_s,
            "wall_s": result["wall_s"], "peak_rss_bytes": result["peak_rss_bytes"],
            "array_bytes": samples * ARRAY_BYTES_PER_SAMPLE, "regime": summary["regime"],
            "identified_root": summary["identified_root"]}


def part_offline(quick: bool, work: Path) -> dict[str, Any]:
    """The 1-hour bag (quick: 0.1 h) for the time goal, and a bag a quarter as long: how peak RSS grows with
    the length (bytes per sample) next to the arrays rtds_analyze needs (ARRAY_BYTES_PER_SAMPLE)."""
    full = 360_000 if quick else 3_600_000
    runs = [offline_run(full // 4, work), offline_run(full, work)]
    for run in runs:
        print(f"[bench_analysis] offline {run}", file=sys.stderr, flush=True)
    if any("error" in run for run in runs):
        return {"error": next(run["error"] for run in runs if "error" in run)}
    short, long = runs
    growth = (long["peak_rss_bytes"] - short["peak_rss_bytes"]) / (long["samples"] - short["samples"])
    return {**long, "short": short, "rss_bytes_per_sample": growth}


def pair_cpus(run: dict[str, Any]) -> float:
    """CPUs that publisher and recorder used together at one rate (CPU per message x messages per second)."""
    return (run["publisher_cpu_us_per_message"] + run["recorder_cpu_us_per_message"]) * 1e-6 * run["published_per_s"]


def render(result: dict[str, Any], number: str = "7") -> tuple[list[tuple[str, str, str, str, str]], str]:
    rows: list[tuple[str, str, str, str, str]] = []
    lines = ["### 7. Recording and offline analysis (bench/bench_analysis.py)", ""]
    recorder = result.get("recorder")
    if recorder:
        lines += [f"**recorder_node** (MCAP, raw CDR), three topics, {recorder['duration_s']:g} s per rate; "
                  "published = what `sample_publisher.py` managed to send, recorded = metadata.yaml counts.", "",
                  "CPU per message: the publisher's while it published (all its threads), the recorder's from the "
                  "publisher's first tick to its own exit (all its threads: Fast DDS receive, take, MCAP write, "
                  "the drain and closing the bag); both fall as the rate rises (more messages per wake-up). "
                  f"CPUs used: what the two together used of this machine's {recorder['cpus']} while it ran.", "",
                  "| tick rate asked | published msg/s | published | recorded | lost | publisher CPU per message "
                  "| recorder CPU per message | CPUs used |", "|---|---|---|---|---|---|---|---|"]
        for run in recorder["runs"]:
            if "error" in run:
                lines.append(f"| {run['rate_hz']:g}/s | {run['error']} | | | | | | |")
            else:
                lines.append(f"| {run['rate_hz']:g}/s | {run['published_per_s']:.0f} | {run['published']} | "
                             f"{run['recorded']} | {run['lost']} | {run['publisher_cpu_us_per_message']:.1f} us | "
                             f"{run['recorder_cpu_us_per_message']:.1f} us | {pair_cpus(run):.2f} |")
        best = recorder["best_zero_loss_per_s"]
        lines.append("")
        lossy = [run for run in recorder["runs"] if run.get("lost")]
        if lossy:
            first = min(lossy, key=lambda run: run["published_per_s"])
            lines += [f"The first losses ({first['lost']} of {first['published']}) came at "
                      f"{first['published_per_s']:.0f} msg/s, with publisher and recorder using "
                      f"{pair_cpus(first):.2f} of the {recorder['cpus']} CPUs: the test publisher shares the "
                      "machine with the recorder, so this figure is the pair's, not the recorder's alone.", ""]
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
            short = offline["short"]
            growth, needed = offline["rss_bytes_per_sample"], ARRAY_BYTES_PER_SAMPLE
            lines += [f"**rtds_analyze** on a synthetic bag of {offline['samples']} samples ({hours:g} h at 1 kHz, "
                      f"{offline['messages']} messages, {offline['bag_bytes'] / 1e6:.0f} MB; written in "
                      f"{offline['generation_s']:.0f} s): wall time {offline['wall_s']:.1f} s, peak RSS "
                      f"{offline['peak_rss_bytes'] / 1e6:.0f} MB. Result: {offline['regime']}, identified root "
                      f"{offline['identified_root']}.", "",
                      "Memory against the length of the bag (the arrays it needs: the two (time, value) columns "
                      f"read, then the time and the two columns on the sample grid, {needed} bytes per sample):", "",
                      "| samples | peak RSS | arrays it needs | the rest (interpreter, numpy/scipy/matplotlib, "
                      "rosbags, bounded work buffers) |", "|---|---|---|---|"]
            for run in (short, offline):
                lines.append(f"| {run['samples']} | {run['peak_rss_bytes'] / 1e6:.0f} MB | "
                             f"{run['array_bytes'] / 1e6:.0f} MB | "
                             f"{(run['peak_rss_bytes'] - run['array_bytes']) / 1e6:.0f} MB |")
            lines += ["", f"Peak RSS grows by {growth:.1f} bytes per sample of the bag (the arrays: {needed}).", ""]
            rows.append((number + "b", f"rtds_analyze, {hours:g} h at 1 kHz, 3 topics: wall time (peak RSS)",
                         f"{offline['wall_s']:.1f} s ({offline['peak_rss_bytes'] / 1e6:.0f} MB)",
                         f"<= {OFFLINE_GOAL_S:g} s", "PASS" if offline["wall_s"] <= OFFLINE_GOAL_S and hours >= 1
                         else "MISS"))
            rows.append((number + "c", "rtds_analyze: peak RSS growth per sample of the bag (arrays it needs: "
                         f"{needed} B)", f"{growth:.1f} B/sample", f"<= {needed * MEMORY_SLACK:g} B/sample",
                         "PASS" if growth <= needed * MEMORY_SLACK and hours >= 1 else "MISS"))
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
