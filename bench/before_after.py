"""Before / after: the benchmark figures of an earlier revision and of this tree side by side, from ONE run.

    .venv/bin/python bench/before_after.py --before REV [--rounds 2] [--budget-min 25] [--quick]
                                           [--figures ratio,throughput,realtime,recorder,analyze] [--write FILE]

REV (any git revision) is checked out into a git worktree in a temporary folder and set up there with that
tree's own ``scripts/setup.sh`` (its own .venv and colcon workspace); this tree is set up with its own too. Each
figure is then measured by the tree's own benchmark script (``bench/bench_graph.py`` or
``bench/bench_analysis.py``, with ``--json`` and reduced settings, ``FIGURES``), before and after alternately:
per round A B, the next B A (so neither tree always runs first on this shared, drifting machine), for
``--rounds`` rounds while the time budget allows another. Each figure is the median over the rounds; ratio =
after / before. A figure the before tree cannot produce (no such part, a failed or unclean run) is n/a with
the reason. The verdict is the after figure against the goal the current bench scripts state, under the MISS
rule (bench/verdicts.py): every after run of the figure must be complete.

The result is a "Before / after" section written into ``--write`` (default BENCHMARKS.md): the section is
replaced if present, else put before "## Details"; the rest of the file is left as it is. The worktree and
everything in the temporary folder are removed at the end, also on failure, Ctrl-C or SIGTERM.

``--quick``: one round, every script with ``--quick`` (a smoke test; its figures are indicative only).
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import json
import math
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import bench_analysis
import bench_graph
import verdicts

REPO = Path(__file__).resolve().parent.parent
SECTION = "## Before / after"


@dataclass(frozen=True)
class Figure:
    """One before/after figure: what it is, how a tree's bench script measures it, how to read it from the JSON."""

    key: str
    label: str
    script: str  # bench/<script>
    args: tuple[str, ...]  # the script's arguments (reduced settings), without --json
    quick_args: tuple[str, ...]  # the same for --quick
    read: Callable[[dict[str, Any]], tuple[float, list[dict[str, Any]]]]  # JSON -> (value, runs for the MISS rule)
    goal: str
    meets: Callable[[float], bool]
    unit: str
    digits: str


def _median(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return statistics.median(finite) if finite else math.nan


def read_ratio(result: dict[str, Any]) -> tuple[float, list[dict[str, Any]]]:
    """Stepped d = 1: median graph sample period (sensors off, complete runs) / median bare-ring round trip."""
    ratio = result["ratio"]
    periods = ratio["graph_sensors_off_period_us"]
    oks = ratio.get("graph_sensors_off_ok", [True] * len(periods))
    runs = [{"ok": bool(ok), "error": None if ok else "a sensors-off graph run did not finish cleanly"} for ok in oks]
    runs += [{"ok": "error" not in r and "mean_round_trip_us" in r, "error": r.get("error")}
             for r in ratio.get("ring_runs", [])]
    complete = [p for p, ok in zip(periods, oks, strict=True) if ok]
    return _median(complete) / _median(ratio["ring_mean_round_trip_us"]), runs


def read_throughput(result: dict[str, Any]) -> tuple[float, list[dict[str, Any]]]:
    """Stepped samples/s of the nodes alone, sensors off: the worst median over d >= 100."""
    table = result["throughput"]["samples_per_s"]["nodes_sensors_off"]
    cells = {int(d): values for d, values in table.items() if int(d) >= 100}
    runs = [{"ok": math.isfinite(v), "error": None if math.isfinite(v) else f"d = {d}: a run did not finish cleanly"}
            for d, values in cells.items() for v in values]
    return min((_median(values) for values in cells.values()), default=math.nan), runs


def read_realtime(result: dict[str, Any]) -> tuple[float, list[dict[str, Any]]]:
    """Real time at 1 kHz through the runner (SCHED_FIFO 20): on time, worst of msd_node and transfer_node (%);
    every run the set-up tried (a tree from before they were kept: its last run)."""
    runner = result["realtime"]["runner"]
    runs = runner.get("runs") or [{"ok": runner.get("ok"), "error": runner.get("error")}]
    if not runner.get("ok"):
        return math.nan, runs
    on_time = min(runner.get("msd_node", {}).get("on_time_fraction", math.nan),
                  runner.get("transfer_node", {}).get("on_time_fraction", math.nan))
    return on_time * 100.0, runs


def read_recorder(result: dict[str, Any]) -> tuple[float, list[dict[str, Any]]]:
    """recorder_node: the highest published rate recorded with zero loss (msg/s)."""
    recorder = result["recorder"]
    runs = [{"ok": "error" not in r, "error": r.get("error")} for r in recorder.get("runs", [])]
    return float(recorder["best_zero_loss_per_s"]), runs


def read_analyze(result: dict[str, Any]) -> tuple[float, list[dict[str, Any]]]:
    """rtds_analyze wall time on the longer bag of the offline part (s)."""
    offline = result["offline"]
    if "error" in offline:
        return math.nan, [{"ok": False, "error": offline["error"]}]
    return float(offline["wall_s"]), [{"ok": True}]


FIGURES: dict[str, Figure] = {figure.key: figure for figure in (
    Figure("ratio", "stepped d = 1: sample period / bare-ring round trip (nodes alone, sensors off)",
           "bench_graph.py", ("--quick", "--parts", "ratio"), ("--quick", "--parts", "ratio"), read_ratio,
           f"<= {bench_graph.RATIO_GOAL:g}", lambda v: v <= bench_graph.RATIO_GOAL, "", ".2f"),
    Figure("throughput", "stepped samples/s, d >= 100 (worst median; nodes alone, sensors off)",
           "bench_graph.py", ("--quick", "--parts", "throughput"), ("--quick", "--parts", "throughput"),
           read_throughput, f">= {bench_graph.THROUGHPUT_GOAL:.0f} samples/s",
           lambda v: v >= bench_graph.THROUGHPUT_GOAL, " samples/s", ".0f"),
    Figure("realtime", "real time 1 kHz, short run (runner, SCHED_FIFO 20): samples on time",
           "bench_graph.py", ("--quick", "--parts", "realtime"), ("--quick", "--parts", "realtime"), read_realtime,
           f">= {bench_graph.ON_TIME_GOAL * 100:g} %", lambda v: v >= bench_graph.ON_TIME_GOAL * 100, " %", ".3f"),
    Figure("recorder", "recorder_node: msg/s recorded with zero loss (highest rate tried)",
           "bench_analysis.py", ("--parts", "recorder"), ("--quick", "--parts", "recorder"), read_recorder,
           f">= {bench_analysis.RECORDER_GOAL:.0f} msg/s", lambda v: v >= bench_analysis.RECORDER_GOAL, " msg/s",
           ".0f"),
    Figure("analyze", "rtds_analyze wall time on the longer bag (0.1 h at 1 kHz, 3 topics: the --quick offline part)",
           "bench_analysis.py", ("--quick", "--parts", "offline"), ("--quick", "--parts", "offline"), read_analyze,
           f"<= {bench_analysis.OFFLINE_GOAL_S:g} s (on 1 h)", lambda v: v <= bench_analysis.OFFLINE_GOAL_S, " s",
           ".2f"),
)}


def git(*args: str, cwd: Path = REPO) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def describe(rev: str) -> str:
    """``<short sha> (<commit date>: <subject, cut at 60 characters>)`` of a revision."""
    sha, date, subject = git("log", "-1", "--format=%h%n%cs%n%s", rev).splitlines()
    return f"{sha} ({date}: {subject if len(subject) <= 60 else subject[:57] + '...'})"


@contextlib.contextmanager
def before_tree(rev: str) -> Iterator[Path]:
    """A git worktree of ``rev`` in a temporary folder; removed with everything in the folder on any exit."""
    folder = Path(tempfile.mkdtemp(prefix="rtds_before_after_"))
    tree = folder / "tree"
    try:
        git("worktree", "add", "--detach", str(tree), rev)
        yield tree
    finally:
        with contextlib.suppress(subprocess.CalledProcessError):
            git("worktree", "remove", "--force", str(tree))
        shutil.rmtree(folder, ignore_errors=True)
        with contextlib.suppress(subprocess.CalledProcessError):
            git("worktree", "prune")


def clean_env() -> dict[str, str]:
    """This environment without what would point a tree's processes at another tree's files."""
    env = dict(os.environ)
    for name in ("PYTHONPATH", "VIRTUAL_ENV", "FASTRTPS_DEFAULT_PROFILES_FILE", "PYTHONHOME"):
        env.pop(name, None)
    return env


def run_child(argv: list[str], cwd: Path, timeout_s: float, log: Path) -> int:
    """Run a child with its output in ``log``; on timeout or an exception here (Ctrl-C) it gets SIGINT (its own
    clean-up: bench_graph stops its processes), then SIGKILL after 15 s."""
    with log.open("wb") as out:
        child = subprocess.Popen(argv, cwd=cwd, env=clean_env(), stdout=out, stderr=subprocess.STDOUT)
        try:
            return child.wait(timeout=timeout_s)
        except BaseException:
            if child.poll() is None:
                child.send_signal(signal.SIGINT)
                try:
                    child.wait(timeout=15.0)
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
            raise


def set_up(tree: Path, log: Path) -> str | None:
    """The tree's own scripts/setup.sh; None when it worked, else why not."""
    try:
        code = run_child(["bash", str(tree / "scripts" / "setup.sh")], tree, 1800.0, log)
    except subprocess.TimeoutExpired:
        return "scripts/setup.sh timed out"
    return None if code == 0 else f"scripts/setup.sh failed (exit {code}): {tail(log)}"


def tail(log: Path, lines: int = 3) -> str:
    with contextlib.suppress(OSError):
        return " / ".join(log.read_text(errors="replace").strip().splitlines()[-lines:])
    return ""


def measure(tree: Path, figure: Figure, quick: bool, work: Path, tag: str) -> dict[str, Any]:
    """One measurement of ``figure`` by ``tree``'s own bench script: {"value", "runs"} or {"error"}."""
    script = tree / "bench" / figure.script
    if not script.exists():
        return {"error": f"no bench/{figure.script}"}
    out, log = work / f"{tag}.json", work / f"{tag}.log"
    argv = [str(tree / ".venv" / "bin" / "python"), str(script), *(figure.quick_args if quick else figure.args),
            "--json", str(out)]
    started = time.monotonic()
    try:
        code = run_child(argv, tree, 3600.0, log)
    except subprocess.TimeoutExpired:
        return {"error": f"bench/{figure.script} timed out"}
    if code != 0 or not out.exists():
        return {"error": f"bench/{figure.script} exit {code}: {tail(log, 2)}"}
    try:
        value, runs = figure.read(json.loads(out.read_text()))
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as error:
        return {"error": f"its JSON has no such figure ({type(error).__name__}: {error})"}
    result: dict[str, Any] = {"value": value, "runs": runs, "wall_s": time.monotonic() - started}
    if not math.isfinite(value):
        result["error"] = next((verdicts.incomplete_reason(r) for r in runs if verdicts.incomplete_reason(r)),
                               "no figure (NaN)")
    return result


def cell(figure: Figure, measurements: list[dict[str, Any]]) -> tuple[str, float]:
    """(table cell: median and the rounds' values, or n/a with the reason; the median)."""
    values = [m.get("value", math.nan) for m in measurements]
    med = _median(values)
    if not math.isfinite(med):
        reasons = sorted({str(m.get("error")) for m in measurements if m.get("error")})
        return "n/a: " + ("; ".join(reasons) or "not measured"), math.nan
    shown = ", ".join(format(v, figure.digits) if math.isfinite(v) else "n/a" for v in values)
    runs = [run for m in measurements for run in m.get("runs", [])]
    return verdicts.with_reasons(f"{format(med, figure.digits)}{figure.unit} ({shown})", runs), med


def render(results: dict[str, dict[str, list[dict[str, Any]]]], before: str, after: str, rounds_done: int,
           rounds_asked: int, quick: bool, elapsed_s: float, load: tuple[float, float], started: str) -> str:
    """The "Before / after" section (Markdown, ending with a newline)."""
    lines = [SECTION, "",
             f"Generated by `bench/before_after.py --before {before.split()[0]}` (do not edit by hand): before = "
             f"`{before}`, after = `{after}`; run {started}, {rounds_done} of {rounds_asked} rounds"
             f"{' (--quick: indicative only)' if quick else ''}, {elapsed_s / 60:.1f} min; 1-min load average "
             f"{load[0]:.2f} -> {load[1]:.2f} (the machine is shared: the ratios, from runs alternating A B / B A "
             "in this one run, are what carries over). Each tree measured each figure with its own bench script "
             "and reduced settings (`--quick` parts); medians over the rounds, each round's value in brackets. "
             "Verdict: the after figure against the goal, a PASS only if every after run was complete "
             "(bench/verdicts.py).", "",
             "| figure | before (median) | after (median) | after / before | goal | verdict |",
             "|---|---|---|---|---|---|"]
    for key, sides in results.items():
        figure = FIGURES[key]
        before_cell, before_med = cell(figure, sides["before"])
        after_cell, after_med = cell(figure, sides["after"])
        ratio = after_med / before_med if math.isfinite(after_med) and math.isfinite(before_med) and before_med else \
            math.nan
        runs = [run for m in sides["after"] for run in m.get("runs", [{"ok": False, "error": m.get("error")}])]
        verdict = verdicts.status(math.isfinite(after_med) and figure.meets(after_med), runs) if sides["after"] \
            else "-"
        if quick:
            verdict = f"({verdict}, quick)"
        lines.append(f"| {figure.label} | {before_cell} | {after_cell} | "
                     f"{format(ratio, '.3f') if math.isfinite(ratio) else 'n/a'} | {figure.goal} | {verdict} |")
    lines.append("")
    return "\n".join(lines) + "\n"


def write_section(path: Path, section: str) -> None:
    """Replace the "Before / after" section of ``path`` (up to the next "## " heading), or put it before
    "## Details" (else at the end); the rest of the file is left as it is."""
    text = path.read_text() if path.exists() else ""
    start = text.find(SECTION + "\n")
    if start >= 0:
        end = text.find("\n## ", start + len(SECTION))
        text = text[:start] + section + ("\n" + text[end + 1:] if end >= 0 else "")
    elif "\n## Details" in text:
        at = text.index("\n## Details") + 1
        text = text[:at] + section + "\n" + text[at:]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text)


def _interrupted(signum: int, _frame: Any) -> None:
    """SIGTERM as Ctrl-C: the same clean-up (the running child stopped, the worktree removed)."""
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--before", required=True, metavar="REV", help="the git revision to compare with")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of A B / B A (default 2)")
    parser.add_argument("--budget-min", type=float, default=25.0,
                        help="no new round starts once it would likely end after this many minutes (default 25)")
    parser.add_argument("--figures", default=",".join(FIGURES), help=f"comma-separated subset of {','.join(FIGURES)}")
    parser.add_argument("--quick", action="store_true", help="one round, every script with --quick (smoke test)")
    parser.add_argument("--write", type=Path, default=REPO / "BENCHMARKS.md", help="the file to put the section in")
    args = parser.parse_args(argv)
    keys = [key for key in args.figures.split(",") if key]
    unknown = [key for key in keys if key not in FIGURES]
    if unknown:
        parser.error(f"unknown figures {unknown}")
    rounds = 1 if args.quick else args.rounds
    signal.signal(signal.SIGTERM, _interrupted)
    try:
        before = describe(args.before + "^{commit}")
    except subprocess.CalledProcessError:
        parser.error(f"not a git revision: {args.before}")
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    after = describe("HEAD") + (" + uncommitted changes" if dirty else "")
    started_at = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    started = time.monotonic()
    load_start = os.getloadavg()[0]
    with before_tree(args.before) as tree, tempfile.TemporaryDirectory(prefix="rtds_before_after_work_") as folder:
        work = Path(folder)
        print(f"[before_after] before = {before} in {tree}; after = {after}", file=sys.stderr, flush=True)
        for name, path in (("after", REPO), ("before", tree)):
            print(f"[before_after] setting up the {name} tree ...", file=sys.stderr, flush=True)
            problem = set_up(path, work / f"setup_{name}.log")
            if problem is not None:
                print(f"[before_after] error: the {name} tree: {problem}", file=sys.stderr)
                return 1
        trees = {"before": tree, "after": REPO}
        results: dict[str, dict[str, list[dict[str, Any]]]] = {key: {"before": [], "after": []} for key in keys}
        done, round_s = 0, 0.0  # rounds done, and the longest of them (s)
        for round_index in range(rounds):
            spent = time.monotonic() - started
            if done and spent + round_s > args.budget_min * 60.0:
                print(f"[before_after] budget: {done} rounds in {spent / 60:.1f} min, no round {round_index + 1}",
                      file=sys.stderr, flush=True)
                break
            round_started = time.monotonic()
            order = ("before", "after") if round_index % 2 == 0 else ("after", "before")
            for key in keys:
                for side in order:
                    measured = measure(trees[side], FIGURES[key], args.quick, work, f"{key}_{side}_{round_index}")
                    results[key][side].append(measured)
                    print(f"[before_after] round {round_index + 1} {key} {side}: "
                          f"{measured.get('value', math.nan):.4g} {measured.get('error', '')}", file=sys.stderr,
                          flush=True)
            done += 1
            round_s = max(round_s, time.monotonic() - round_started)
        section = render(results, before, after, done, rounds, args.quick, time.monotonic() - started,
                         (load_start, os.getloadavg()[0]), started_at)
    write_section(args.write, section)
    print(section, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
