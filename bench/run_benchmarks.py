"""Performance benchmarks of rtds_core against the goals of the issue; regenerates BENCHMARKS.md.

Usage (from the repository root)::

    .venv/bin/python bench/run_benchmarks.py [--write BENCHMARKS.md] [--quick]

Figures (goals from the issue):

1. rightmost characteristic roots at one delay, refined to <= 1e-12: <= 1 ms per call;
2. stability chart on a 500 x 500 (delay, mu*) grid: <= 0.5 s;
3. reference integrator of eq. (2.6): >= 1e7 samples/s at error <= 1e-9 (compiled), plain Python for scale;
4. JiTCDDE on the same neutral problem at the same accuracy, and the time ratio JiTCDDE / rtds;
5. the discrete-time single-mode closed loop: compiled kernel vs the plain-Python steppers (>= 1e7 samples/s);
6. the node graph (three processes on this host, ``bench/bench_graph.py`` in a subprocess; ``--no-graph`` skips
   it): stepped sample period at a one-sample delay against a bare three-process ring (<= 1.25x), samples/s
   against the delay (>= 20000/s for d >= 100), equality with the reference loop, real time at 1 kHz for 60 s
   (on time >= 99.9 %, jitter, added loop delay p50 <= 1 ms), the one-point codec, and real-time runs with an
   observer beside them (a full-rate subscriber, the monitor topics, parameter queries) against runs without;
7. recording and offline analysis (``bench/bench_analysis.py``, also skipped by ``--no-graph``): recorder_node
   messages/s with zero loss (>= 30000/s), rtds_analyze on a 1-hour 1 kHz three-topic bag (<= 30 s, peak RSS).

The machine is assumed noisy: every time is a median of repeated runs, and every ratio comes from runs
interleaved in the same process. The workspace sources (ros2_ws/src/rtds_core) are imported, not the
colcon-installed copy. ``--quick`` cuts repeat counts and run lengths for a smoke test (figures are then
indicative only). BLAS runs single-threaded unless OPENBLAS_NUM_THREADS is set by the caller; the effect
of the default threading is measured in subprocesses and reported.
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.metadata
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
SOURCE = REPO / "ros2_ws" / "src" / "rtds_core"
sys.path.insert(0, str(SOURCE))
# One BLAS thread unless the caller chose otherwise (must precede the numpy import). On this 2-core shared
# machine OpenBLAS worker threads compete with the main thread; see the probe in section 3.
BLAS_THREADS_FROM_CALLER = "OPENBLAS_NUM_THREADS" in os.environ
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from rtds_core import dde as dde_module  # noqa: E402
from rtds_core.characteristic import SingleModeLoop  # noqa: E402
from rtds_core.dde import DdeSolution, simulate_neutral_dde  # noqa: E402
from rtds_core.linear_loop import LinearLoop  # noqa: E402
from rtds_core.linear_model import shear_frame  # noqa: E402
from rtds_core.parameters import BeamProperties  # noqa: E402
from rtds_core.response import exact_steady_state  # noqa: E402
from rtds_core.stability import argument_principle_count, crossings, rightmost_roots, stability_chart  # noqa: E402

FloatArray = npt.NDArray[np.float64]
History = Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]]

# Section 5 of the paper.
ZETA = 0.003
KAPPA = 5.4
MU_STAR = 0.6
ALPHA = 1.0
OMEGA = 5.0
DDE_DELAY = 0.2
T_END = 100.0
ERROR_GOAL = 1e-9
OUTPUT_SPACING_DIVISOR = 8  # JiTCDDE output every tau / 8 (4001 samples on [0, 100])
REFERENCE_STEPS_PER_DELAY = 200  # rtds reference for the from-rest JiTCDDE error (h = 1e-3)


@dataclass
class Row:
    """One line of the summary table."""

    number: str
    figure: str
    measured: str
    goal: str
    status: str


@dataclass
class Report:
    """Summary rows and free-text detail sections of the run."""

    rows: list[Row] = field(default_factory=list)
    details: list[str] = field(default_factory=list)
    unavailable: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Settings:
    """Repeat counts and run lengths (full run or --quick)."""

    quick: bool
    root_calls: int
    root_warmup: int
    chart_repeats: int
    dde_samples: int
    dde_repeats: int
    python_dde_samples: int
    python_repeats: int
    pair_repeats: int
    loop_samples: int
    loop_repeats: int
    python_loop_samples: int

    @classmethod
    def make(cls, quick: bool) -> Settings:
        if quick:
            return cls(True, 30, 5, 2, 500_000, 3, 5_000, 2, 3, 500_000, 3, 5_000)
        return cls(False, 300, 30, 5, 5_000_000, 5, 50_000, 3, 7, 5_000_000, 5, 50_000)


def status(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def timed(function: Callable[[], object]) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def median_time(function: Callable[[], object], repeats: int) -> float:
    return statistics.median(timed(function) for _ in range(repeats))


def first_call_kind(dispatcher: Any) -> str:
    """Whether the first call of a numba dispatcher loaded its cache or compiled (from its stats)."""
    stats = getattr(dispatcher, "stats", None)
    if stats is None:
        return "compile or cache load"
    hits = sum(stats.cache_hits.values())
    misses = sum(stats.cache_misses.values())
    return "numba cache load" if hits and not misses else "numba compilation" if misses else "compile or cache load"


def fmt_time(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.3g} ms"
    return f"{seconds:.3g} s"


# --- machine --------------------------------------------------------------------------------------


def package_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def machine_facts() -> list[tuple[str, str]]:
    cpu = platform.processor() or "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    try:
        gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True, check=False).stdout.splitlines()[0]
    except (OSError, IndexError):
        gcc = "not found"
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return [
        ("CPU", cpu),
        ("cores", f"{os.cpu_count()} logical ({affinity} usable by this process)"),
        ("OS", f"{platform.system()} {platform.release()} ({platform.machine()})"),
        ("Python", platform.python_version()),
        ("numpy", np.__version__),
        ("numba", package_version("numba")),
        ("scipy", package_version("scipy")),
        ("jitcdde", package_version("jitcdde")),
        ("symengine", package_version("symengine")),
        ("gcc", gcc),
        (
            "BLAS threads",
            f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}"
            + (" (set by the caller)" if BLAS_THREADS_FROM_CALLER else " (set by this script)"),
        ),
    ]


# --- 1. rightmost roots ---------------------------------------------------------------------------


def bench_roots(settings: Settings, report: Report) -> None:
    loop = SingleModeLoop(ZETA, KAPPA, MU_STAR)
    lines = [
        "### 1. Rightmost roots at one delay",
        "",
        f"`rightmost_roots(SingleModeLoop({ZETA}, {KAPPA}, {MU_STAR}), tau, 6)`: median wall time of "
        f"{settings.root_calls} single calls after {settings.root_warmup} warm-up calls. Residual: "
        "max |h(s)| / (1 + |s|^2) over the 6 roots; refinement: max |ds| / |s| of one extra Newton step "
        "ds = h(s) / h'(s).",
        "",
        "| tau | median per call | max residual | max extra Newton step (rel.) | unstable count | rightmost root |",
        "|---|---|---|---|---|---|",
    ]
    worst_time = 0.0
    worst_step = 0.0
    for delay in (0.2, 0.9, 1.2):
        for _ in range(settings.root_warmup):
            rightmost_roots(loop, delay, 6)
        times = []
        for _ in range(settings.root_calls):
            start = time.perf_counter()
            result = rightmost_roots(loop, delay, 6)
            times.append(time.perf_counter() - start)
        per_call = statistics.median(times)
        roots = result.roots
        residual = float(np.max(np.abs(loop.characteristic(roots, delay)) / (1.0 + np.abs(roots) ** 2)))
        step = loop.characteristic(roots, delay) / loop.characteristic_derivative(roots, delay)
        step_rel = float(np.max(np.abs(step) / np.maximum(np.abs(roots), 1e-300)))
        worst_time = max(worst_time, per_call)
        worst_step = max(worst_step, step_rel)
        lines.append(
            f"| {delay} | {fmt_time(per_call)} | {residual:.1e} | {step_rel:.1e} | {result.unstable_count} | "
            f"{roots[0].real:.6f} + {roots[0].imag:.6f}i |"
        )
    lines += [
        "",
        "External reference (quoted from the issue, not measured here): DDE-BIFTOOL (Octave, 'cheb') needs "
        "8-40 ms for the same computation.",
        "",
    ]
    report.details.append("\n".join(lines))
    ok = worst_time <= 1e-3 and worst_step <= 1e-12
    report.rows.append(
        Row(
            "1",
            "rightmost 6 roots at one delay (tau = 0.2, 0.9, 1.2), refined",
            f"{fmt_time(worst_time)} per call (worst tau); extra Newton step <= {worst_step:.1e}",
            "<= 1 ms, refined to <= 1e-12",
            status(ok),
        )
    )


# --- 1n. the theory of an n-DOF numerical substructure ---------------------------------------------


def bench_linear_theory(settings: Settings, report: Report) -> None:
    floors = 10
    loop = LinearLoop.from_experiment(shear_frame(floors), BeamProperties())
    unit = loop.time_unit_s
    calls = max(5, settings.root_calls // 10)
    lines = [
        "### 1n. The theory of an n-DOF numerical substructure",
        "",
        f"A {floors}-storey shear frame (2 kg floors, 4 kN/m storeys, 1 % Rayleigh damping at modes 1-2, the rig's "
        "beam on the top floor; `LinearLoop`, rtds_core/linear_loop.py). Medians of "
        f"{calls} calls after 3 warm-up calls; each loop is built anew for the crossings (nothing cached).",
        "",
        "| computation | median per call | check |",
        "|---|---|---|",
    ]
    worst_roots = 0.0
    for delay_s in (0.005, 0.017, 0.040):
        delay = delay_s / unit
        for _ in range(3):
            rightmost_roots(loop, delay, 6)
        times = []
        for _ in range(calls):
            start = time.perf_counter()
            result = rightmost_roots(loop, delay, 6)
            times.append(time.perf_counter() - start)
        per_call = statistics.median(times)
        worst_roots = max(worst_roots, per_call)
        counted = argument_principle_count(loop, delay)
        lines.append(f"| rightmost 6 roots at {delay_s * 1e3:g} ms | {fmt_time(per_call)} | "
                     f"{result.unstable_count} unstable (argument principle: {counted}); rightmost "
                     f"{result.roots[0].real / unit:+.4f} /s at {result.roots[0].imag / unit / (2 * math.pi):.3f} Hz |")
    first_calls = []
    for _ in range(calls):
        start = time.perf_counter()
        fresh = LinearLoop.from_experiment(shear_frame(floors), BeamProperties())
        rightmost_roots(fresh, 0.017 / unit, 6)
        first_calls.append(time.perf_counter() - start)
    lines.append(f"| a new loop and its first rightmost 6 roots at 17 ms (the root bound is computed once per loop) | "
                 f"{fmt_time(statistics.median(first_calls))} | (for scale) |")
    max_delay_s = 0.0
    found: list[Any] = []
    while len(found) < 10:  # the delay bound with at least 10 critical delays
        max_delay_s += 0.02
        found = crossings(loop, max_delay_s / unit)
    times = []
    for repeat in range(calls + 3):
        fresh = LinearLoop.from_experiment(shear_frame(floors), BeamProperties())
        start = time.perf_counter()
        found = crossings(fresh, max_delay_s / unit)
        if repeat >= 3:
            times.append(time.perf_counter() - start)
    per_crossings = statistics.median(times)
    first = next(c for c in found if c.direction == "destabilising")
    lines += [f"| all crossings up to {max_delay_s * 1e3:g} ms ({len(found)} critical delays) | "
              f"{fmt_time(per_crossings)} | first destabilising at {first.delay * unit * 1e3:.3f} ms "
              f"({first.angular_frequency / unit / (2 * math.pi):.3f} Hz) |", ""]
    report.details.append("\n".join(lines))
    report.rows.append(Row(
        "1n", f"n-DOF theory, {floors}-storey frame: rightmost 6 roots (worst of 3 delays); all crossings up to "
        f"{len(found)} critical delays",
        f"{fmt_time(worst_roots)}; {fmt_time(per_crossings)}", "<= 5 ms; <= 50 ms",
        status(worst_roots <= 5e-3 and per_crossings <= 50e-3)))


# --- 2. stability chart ---------------------------------------------------------------------------


def bench_chart(settings: Settings, report: Report) -> None:
    delays = np.linspace(0.01, 3.0, 500)
    mu_stars = np.linspace(0.0, 0.99, 500)

    def run() -> Any:
        return stability_chart(ZETA, KAPPA, delays, mu_stars)

    chart = run()  # warm-up
    seconds = median_time(run, settings.chart_repeats)
    # Spot check against the root finder (independent method) at random grid points.
    rng = np.random.default_rng(12345)
    picks = rng.integers(0, 500, size=(24, 2))
    agree = 0
    for i, j in picks:
        loop = SingleModeLoop(ZETA, KAPPA, float(mu_stars[i]))
        agree += int(rightmost_roots(loop, float(delays[j]), 6).unstable_count == int(chart.unstable_count[i, j]))
    report.details.append(
        "\n".join(
            [
                "### 2. Stability chart",
                "",
                f"`stability_chart({ZETA}, {KAPPA}, linspace(0.01, 3, 500), linspace(0, 0.99, 500))`: median of "
                f"{settings.chart_repeats} runs after one warm-up: {fmt_time(seconds)}. Stable fraction of the grid: "
                f"{float(np.mean(chart.stable)):.3f}. Unstable-root count equal to "
                f"`rightmost_roots(...).unstable_count` at {agree} of {len(picks)} random grid points.",
                "",
            ]
        )
    )
    report.rows.append(
        Row("2", "stability chart, 500 x 500 (delay, mu*) grid", fmt_time(seconds), "<= 0.5 s", status(seconds <= 0.5))
    )


# --- 3. reference integrator ----------------------------------------------------------------------


def periodic_history(loop: SingleModeLoop, delay: float) -> History:
    def history(t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        return exact_steady_state(loop, ALPHA, OMEGA, delay, t)

    return history


def periodic_error(loop: SingleModeLoop, solution: DdeSolution) -> float:
    exact = exact_steady_state(loop, ALPHA, OMEGA, DDE_DELAY, solution.time)[0]
    return float(np.max(np.abs(solution.displacement - exact)) / np.max(np.abs(exact)))


def rest_error(loop: SingleModeLoop, steps_per_delay: int) -> float:
    """From rest: max |q_h - q_{h/4}| / max |q_{h/4}| on the coarse grid."""
    coarse = simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, DDE_DELAY / steps_per_delay)
    fine = simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, DDE_DELAY / (4 * steps_per_delay))
    reference = fine.displacement[::4]
    return float(np.max(np.abs(coarse.displacement - reference)) / np.max(np.abs(reference)))


_BLAS_PROBE = """
import statistics, sys, time
sys.path.insert(0, {source!r})
from rtds_core.characteristic import SingleModeLoop
from rtds_core.dde import simulate_neutral_dde
from rtds_core.stability import rightmost_roots
loop = SingleModeLoop({zeta!r}, {kappa!r}, {mu!r})
for _ in range(20):
    rightmost_roots(loop, 0.9, 6)  # the root finder's eigvals is where BLAS threads start
def run(duration):
    start = time.perf_counter()
    simulate_neutral_dde(loop, {delay!r}, {alpha!r}, {omega!r}, duration, {step!r})
    return time.perf_counter() - start
run(1.0)
short = statistics.median(run({t_end!r}) for _ in range(21))
long = statistics.median(run({samples!r} * {step!r}) for _ in range(3))
print(short, {samples!r} / long)
"""


def probe_blas_threading(step: float, processes: int) -> dict[str, list[tuple[float, float]]]:
    """(t = 0..100 call seconds, samples/s of a 1e6-sample run) in fresh processes, default vs 1 BLAS thread.

    The two kinds of process alternate, so machine noise hits both alike.
    """
    code = _BLAS_PROBE.format(
        source=str(SOURCE), zeta=ZETA, kappa=KAPPA, mu=MU_STAR, delay=DDE_DELAY, alpha=ALPHA, omega=OMEGA,
        step=step, t_end=T_END, samples=1_000_000,
    )
    results: dict[str, list[tuple[float, float]]] = {"default": [], "1": []}
    for _ in range(processes):
        for kind in ("default", "1"):
            env = {key: value for key, value in os.environ.items() if key != "OPENBLAS_NUM_THREADS"}
            if kind == "1":
                env["OPENBLAS_NUM_THREADS"] = "1"
            done = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False, timeout=300
            )
            if done.returncode != 0:
                continue
            short, rate = (float(word) for word in done.stdout.split())
            results[kind].append((short, rate))
    return results


@dataclass(frozen=True)
class RtdsChoice:
    steps_per_delay: int
    step: float
    periodic_error: float
    rest_error: float


def bench_reference_integrator(settings: Settings, report: Report) -> RtdsChoice:
    loop = SingleModeLoop(ZETA, KAPPA, MU_STAR)
    history = periodic_history(loop, DDE_DELAY)
    first_call = timed(lambda: simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, 1.0, 0.01))
    first_kind = first_call_kind(dde_module._march_steps_compiled)

    # Largest step h = tau / m (m integer, m >= 6) with both errors <= 1e-9.
    scan: list[RtdsChoice] = []
    choice: RtdsChoice | None = None
    for m in range(6, 41):
        step = DDE_DELAY / m
        error_a = periodic_error(loop, simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, step, history))
        error_b = rest_error(loop, m)
        scan.append(RtdsChoice(m, step, error_a, error_b))
        if error_a <= ERROR_GOAL and error_b <= ERROR_GOAL:
            choice = scan[-1]
            break
    if choice is None:
        choice = scan[-1]
    step = choice.step

    # Throughput, compiled: a long run (>= dde_samples samples), median of repeats; samples = time points.
    duration = settings.dde_samples * step
    samples = math.ceil(duration / step - 1e-9) + 1

    def compiled_run() -> DdeSolution:
        return simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, duration, step)

    compiled_seconds = median_time(compiled_run, settings.dde_repeats)
    compiled_rate = samples / compiled_seconds

    # Plain Python: the same kernel's py_func, shorter run; agreement with the compiled run.
    py_duration = settings.python_dde_samples * step
    py_samples = math.ceil(py_duration / step - 1e-9) + 1
    py_solution = simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, py_duration, step, compiled=False)
    py_seconds = median_time(
        lambda: simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, py_duration, step, compiled=False),
        settings.python_repeats,
    )
    py_rate = py_samples / py_seconds
    same = simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, py_duration, step)
    py_diff = float(np.max(np.abs(py_solution.displacement - same.displacement)) / np.max(np.abs(same.displacement)))

    probe = probe_blas_threading(step, 1 if settings.quick else 3)
    probe_lines = [
        f"| {'default (unset)' if kind == 'default' else '1'} | {len(values)} | "
        + ", ".join(fmt_time(short) for short, _ in values)
        + " | "
        + ", ".join(f"{rate:.3g}" for _, rate in values)
        + " |"
        for kind, values in probe.items()
    ]

    scan_lines = [f"| {c.steps_per_delay} | {c.step:.5g} | {c.periodic_error:.2e} | {c.rest_error:.2e} |" for c in scan]
    report.details.append(
        "\n".join(
            [
                "### 3. Reference integrator of eq. (2.6) (`simulate_neutral_dde`, order 5)",
                "",
                f"Problem: zeta = {ZETA}, kappa = {KAPPA}, mu* = {MU_STAR}, v = mu* beta_1^4, alpha* = {ALPHA}, "
                f"omega = {OMEGA}, tau = {DDE_DELAY}, t in [0, {T_END:g}]. Errors: (a) history = exact periodic "
                "solution, max |q - q_p| / max |q_p| over all grid points; (b) from rest, max difference to a run "
                "with a 4x smaller step, relative to its maximum. Step scan (h = tau / m), stopping at the first "
                "(largest) step with both errors <= 1e-9:",
                "",
                "| m | h | error (a) periodic | error (b) from rest |",
                "|---|---|---|---|",
                *scan_lines,
                "",
                f"Chosen max_step = tau / {choice.steps_per_delay} = {step:.5g}. Compiled: {samples:,} samples "
                f"(t = 0..{duration:g}), median of {settings.dde_repeats} runs: {fmt_time(compiled_seconds)} = "
                f"{compiled_rate:.3g} samples/s (whole `simulate_neutral_dde` call: set-up, allocation, march). "
                f"First call in this process ({first_kind}): {fmt_time(first_call)}, excluded. Plain Python "
                f"(`compiled=False`, same kernel as Python): {py_samples:,} samples, median of "
                f"{settings.python_repeats}: {fmt_time(py_seconds)} = {py_rate:.3g} samples/s; speed-up "
                f"{compiled_rate / py_rate:.0f}x; max |q_python - q_compiled| / max |q| = {py_diff:.1e}.",
                "",
                "BLAS threading probe (fresh processes, alternating; each after 20 `rightmost_roots` calls): median "
                f"time of the t = 0..{T_END:g} call at this step (21 calls), and samples/s of a 1e6-sample run "
                "(median of 3), per process. The integrator uses BLAS only for tiny set-up matrices; differences "
                "between the rows come from the default OpenBLAS threading on this 2-core shared machine (likely "
                "worker threads competing with the main thread), which is why the figures above use 1 thread:",
                "",
                "| OPENBLAS_NUM_THREADS | processes | t = 0..100 call | samples/s (1e6 samples) |",
                "|---|---|---|---|",
                *probe_lines,
                "",
            ]
        )
    )
    ok = compiled_rate >= 1e7 and choice.periodic_error <= ERROR_GOAL and choice.rest_error <= ERROR_GOAL
    report.rows.append(
        Row(
            "3",
            f"reference integrator eq. 2.6, compiled (h = tau/{choice.steps_per_delay})",
            f"{compiled_rate:.3g} samples/s at error {max(choice.periodic_error, choice.rest_error):.1e}",
            ">= 1e7 samples/s at error <= 1e-9",
            status(ok),
        )
    )
    report.rows.append(
        Row(
            "3b",
            "same, plain Python (`compiled=False`)",
            f"{py_rate:.3g} samples/s ({compiled_rate / py_rate:.0f}x slower)",
            "(for scale)",
            "-",
        )
    )
    return choice


# --- 4. JiTCDDE -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class JitcSetting:
    """One JiTCDDE configuration: fixed steps (``blind_steps_per_delay``) or adaptive (``tolerance``)."""

    blind_steps_per_delay: int | None = None
    tolerance: float | None = None

    def describe(self) -> str:
        if self.blind_steps_per_delay is not None:
            h = DDE_DELAY / self.blind_steps_per_delay
            return f"`integrate_blindly`, fixed step tau/{self.blind_steps_per_delay} = {h:.3g}"
        return f"adaptive `integrate`, atol = rtol = {self.tolerance:g}"


class JitcProblem:
    """Eq. (2.6) for JiTCDDE as a neutral first-order system y = (q, q'), with ``dy`` for q''(t - tau)."""

    def __init__(self, loop: SingleModeLoop) -> None:
        import symengine
        from jitcdde import dy, jitcdde, t, y

        self.loop = loop
        f = [
            y(1),
            -2.0 * loop.zeta * y(1)
            - loop.kappa**2 * y(0)
            - loop.mu_star * dy(1, t - DDE_DELAY)
            - loop.v * y(0, t - DDE_DELAY)
            + ALPHA * symengine.sin(OMEGA * t),
        ]
        self.dde: Any = jitcdde(f, verbose=False, max_delay=DDE_DELAY)
        # simplify=False: simplification needs SymPy, and the expression is already minimal.
        self.compile_seconds = timed(lambda: self.dde.compile_C(simplify=False))
        self.times = np.arange(round(T_END / DDE_DELAY) * OUTPUT_SPACING_DIVISOR + 1) * (
            DDE_DELAY / OUTPUT_SPACING_DIVISOR
        )
        self.exact = exact_steady_state(loop, ALPHA, OMEGA, DDE_DELAY, self.times)[0]
        reference = simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, DDE_DELAY / REFERENCE_STEPS_PER_DELAY)
        self.reference = reference.displacement[:: REFERENCE_STEPS_PER_DELAY // OUTPUT_SPACING_DIVISOR]
        anchors = np.linspace(-DDE_DELAY, 0.0, 401)
        q, qd, qdd = exact_steady_state(loop, ALPHA, OMEGA, DDE_DELAY, anchors)
        self.periodic_anchors = [
            (float(a), np.array([b, c]), np.array([c, d])) for a, b, c, d in zip(anchors, q, qd, qdd, strict=True)
        ]

    def run(self, setting: JitcSetting, periodic: bool) -> FloatArray:
        """q at ``self.times`` (past set-up included in the work; compilation is not)."""
        dde = self.dde
        out = np.empty(self.times.size)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            dde.purge_past()
            if periodic:
                dde.add_past_points(self.periodic_anchors)
                out[0] = self.exact[0]
            else:
                dde.constant_past([0.0, 0.0], 0.0)
                out[0] = 0.0
            # Both pasts are consistent with the equation at t = 0 (the periodic one everywhere; from rest
            # y'(0-) = y'(0+) = 0), so there is no initial discontinuity in y' to address.
            dde.initial_discontinuities_handled = True
            if setting.blind_steps_per_delay is not None:
                h = DDE_DELAY / setting.blind_steps_per_delay
                for k in range(1, self.times.size):
                    out[k] = dde.integrate_blindly(self.times[k], h)[0]
            else:
                tol = setting.tolerance
                dde.set_integration_parameters(atol=tol, rtol=tol, first_step=1e-3, max_step=0.05, min_step=1e-12)
                for k in range(1, self.times.size):
                    out[k] = dde.integrate(self.times[k])[0]
        return out

    def errors(self, setting: JitcSetting) -> tuple[float, float, float]:
        """(periodic error, from-rest error, seconds of the from-rest run)."""
        periodic = self.run(setting, True)
        start = time.perf_counter()
        rest = self.run(setting, False)
        seconds = time.perf_counter() - start
        error_a = float(np.max(np.abs(periodic - self.exact)) / np.max(np.abs(self.exact)))
        error_b = float(np.max(np.abs(rest - self.reference)) / np.max(np.abs(self.reference)))
        return error_a, error_b, seconds


def bench_jitcdde(settings: Settings, report: Report, choice: RtdsChoice) -> None:
    try:
        import jitcdde  # noqa: F401
    except ImportError as error:
        report.unavailable.append(f"JiTCDDE: not available ({error}); install requirements/bench.txt")
        report.rows.append(Row("4", "JiTCDDE, same problem and accuracy", "not available", "(ratio)", "-"))
        return
    loop = SingleModeLoop(ZETA, KAPPA, MU_STAR)
    problem = JitcProblem(loop)
    if settings.quick:
        candidates = [JitcSetting(blind_steps_per_delay=800), JitcSetting(tolerance=1e-11)]
    else:
        candidates = [JitcSetting(blind_steps_per_delay=m) for m in (480, 640, 720, 800, 960)]
        candidates += [JitcSetting(tolerance=tol) for tol in (3e-11, 2e-11, 1e-11, 5e-12)]
    scan = [(setting, *problem.errors(setting)) for setting in candidates]
    passing = [row for row in scan if row[1] <= ERROR_GOAL and row[2] <= ERROR_GOAL]
    # Fastest passing setting of each kind (fixed step, adaptive), by the single scan timing.
    best: list[tuple[JitcSetting, float, float, float]] = []
    for blind in (True, False):
        kind = [row for row in passing if (row[0].blind_steps_per_delay is not None) == blind]
        if kind:
            best.append(min(kind, key=lambda row: row[3]))

    # Side by side, interleaved: rtds (whole call, t = 0..100, chosen step) and each best JiTCDDE setting.
    history = periodic_history(loop, DDE_DELAY)

    def rtds_rest() -> None:
        for _ in range(5):
            simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, choice.step)

    def rtds_periodic() -> None:
        for _ in range(5):
            simulate_neutral_dde(loop, DDE_DELAY, ALPHA, OMEGA, T_END, choice.step, history)

    rtds_times: dict[str, list[float]] = {"rest": [], "periodic": []}
    jitc_times: dict[tuple[int, str], list[float]] = {}
    for _ in range(settings.pair_repeats):
        # rtds takes ~1 ms: average 5 calls per repeat to beat timer noise.
        rtds_times["rest"].append(timed(rtds_rest) / 5)
        rtds_times["periodic"].append(timed(rtds_periodic) / 5)
        for index, (setting, *_rest) in enumerate(best):
            for case, periodic in (("rest", False), ("periodic", True)):
                start = time.perf_counter()
                problem.run(setting, periodic)
                jitc_times.setdefault((index, case), []).append(time.perf_counter() - start)
    rtds_median = {case: statistics.median(values) for case, values in rtds_times.items()}

    scan_lines = [
        f"| {setting.describe()} | {error_a:.2e} | {error_b:.2e} | {fmt_time(seconds)} | "
        f"{'yes' if error_a <= ERROR_GOAL and error_b <= ERROR_GOAL else 'no'} |"
        for setting, error_a, error_b, seconds in scan
    ]
    result_lines: list[str] = []
    headline: tuple[str, float, float] | None = None
    for index, (setting, error_a, error_b, _seconds) in enumerate(best):
        rest_time = statistics.median(jitc_times[(index, "rest")])
        periodic_time = statistics.median(jitc_times[(index, "periodic")])
        ratio_rest = rest_time / rtds_median["rest"]
        ratio_periodic = periodic_time / rtds_median["periodic"]
        result_lines.append(
            f"| {setting.describe()} | {max(error_a, error_b):.1e} | {fmt_time(rest_time)} | {ratio_rest:.0f} | "
            f"{fmt_time(periodic_time)} | {ratio_periodic:.0f} |"
        )
        if headline is None or rest_time < headline[1]:
            headline = (setting.describe(), rest_time, ratio_rest)
    report.details.append(
        "\n".join(
            [
                "### 4. JiTCDDE on the same problem",
                "",
                "JiTCDDE (Bogacki-Shampine 3(2) Runge-Kutta with cubic Hermite interpolation of the past) "
                "accepts neutral DDEs: `jitcdde.dy(index, time)` is the derivative of the past (documented as "
                "experimental), so eq. (2.6) is given directly as y = (q, q'), "
                "y1' = -2 zeta y1 - kappa^2 y0 - mu* dy(1, t - tau) - v y0(t - tau) + alpha* sin(omega t); no "
                "retarded rewrite is needed. Compiled with `compile_C(simplify=False)` (simplification needs "
                f"SymPy); C code generation + gcc: {fmt_time(problem.compile_seconds)}, excluded from all times. "
                "Both pasts are consistent with the equation at t = 0 (exact periodic solution as 401 Hermite "
                "anchors on [-tau, 0]; or rest, where y'(0-) = y'(0+) = 0), so `initial_discontinuities_handled` "
                "is set and neither `step_on_discontinuities` nor `adjust_diff` is used; fixed steps divide tau, "
                "so the propagated jumps of q''' at t = k tau fall on step boundaries. Output every tau/8 "
                f"({problem.times.size} samples on [0, {T_END:g}]). Errors: (a) periodic history vs the exact "
                "solution; (b) from rest vs the rtds integrator at h = tau/200 (its own error about 1e-13, see "
                "3). Scan (time = one from-rest run, past set-up included):",
                "",
                "| JiTCDDE setting | error (a) | error (b) | time | <= 1e-9 |",
                "|---|---|---|---|---|",
                *scan_lines,
                "",
                f"Fastest passing setting of each kind, timed interleaved with rtds (h = tau/{choice.steps_per_delay}, "
                f"whole `simulate_neutral_dde` call), medians of {settings.pair_repeats} pairs; rtds t = 0..{T_END:g}: "
                f"{fmt_time(rtds_median['rest'])} from rest, {fmt_time(rtds_median['periodic'])} with the periodic "
                "history. Issue reference (quoted, not measured here): JiTCDDE needs 0.3-0.4 s.",
                "",
                "| JiTCDDE setting | error reached | time, from rest | ratio JiTCDDE / rtds | time, periodic history "
                "| ratio JiTCDDE / rtds |",
                "|---|---|---|---|---|---|",
                *result_lines,
                "",
            ]
        )
    )
    if headline is None:
        report.rows.append(
            Row("4", "JiTCDDE, same problem and accuracy", "no scanned setting reached 1e-9", "(ratio)", "MISS")
        )
        return
    report.rows.append(
        Row(
            "4",
            f"JiTCDDE, t = 0..100 from rest at error <= 1e-9 ({headline[0]})",
            f"{fmt_time(headline[1])}; JiTCDDE / rtds = {headline[2]:.0f}x",
            "(ratio; issue quotes 0.3-0.4 s for JiTCDDE)",
            "-",
        )
    )


# --- 5. closed loop -------------------------------------------------------------------------------


def bench_closed_loop(settings: Settings, report: Report) -> None:
    try:
        from rtds_core.closed_loop import loop_from_equation, run_closed_loop, run_single_mode_loop_compiled
        from rtds_core.parameters import EquationParameters
        from rtds_core.steppers import SingleModeBeamStepper
    except ImportError as error:
        report.unavailable.append(f"closed loop (rtds_core.closed_loop / steppers): not available ({error})")
        report.rows.append(Row("5", "single-mode closed loop", "not available", ">= 1e7 samples/s", "-"))
        return
    sample_period = 1e-3
    params = EquationParameters(
        zeta=ZETA, kappa=KAPPA, mu_star=MU_STAR, alpha_star=ALPHA, omega=OMEGA, delay=DDE_DELAY
    )
    parts = loop_from_equation(params, sample_period)
    msd, delay_line, beam = parts.msd, parts.delay_line, parts.beam
    if not isinstance(beam, SingleModeBeamStepper):
        raise TypeError(f"loop_from_equation returned a {type(beam).__name__}, expected a SingleModeBeamStepper")
    first = timed(lambda: run_single_mode_loop_compiled(msd, delay_line, beam, 100))
    from rtds_core import closed_loop

    first_kind = first_call_kind(getattr(closed_loop, "_single_mode_loop_kernel", None))
    n_compiled = settings.loop_samples
    n_python = settings.python_loop_samples
    compiled_times: list[float] = []
    python_times: list[float] = []
    python_runs = max(1, settings.python_repeats)
    for repeat in range(settings.loop_repeats):  # interleaved
        compiled_times.append(
            timed(lambda: run_single_mode_loop_compiled(msd, delay_line, beam, n_compiled))
        )
        if repeat < python_runs:
            python_times.append(timed(lambda: run_closed_loop(msd, delay_line, beam, n_python)))
    compiled_rate = (n_compiled + 1) / statistics.median(compiled_times)
    python_rate = (n_python + 1) / statistics.median(python_times)
    python_run = run_closed_loop(msd, delay_line, beam, n_python)
    compiled_run = run_single_mode_loop_compiled(msd, delay_line, beam, n_python)
    amplitude = float(np.max(np.abs(python_run.displacement_m)))
    diff = float(np.max(np.abs(python_run.displacement_m - compiled_run.displacement_m))) / amplitude
    force_diff = float(np.max(np.abs(python_run.force_n - compiled_run.force_n)))
    report.details.append(
        "\n".join(
            [
                "### 5. Single-mode closed loop (the discrete-time loop the ROS nodes run)",
                "",
                f"`loop_from_equation(EquationParameters(zeta={ZETA}, kappa={KAPPA}, mu_star={MU_STAR}, "
                f"alpha_star={ALPHA}, omega={OMEGA}, delay={DDE_DELAY}), sample_period={sample_period:g})`. "
                f"Compiled `run_single_mode_loop_compiled`: {n_compiled:,} steps, median of "
                f"{settings.loop_repeats} runs: {compiled_rate:.3g} samples/s (first call, {first_kind}: "
                f"{fmt_time(first)}, excluded). Plain-Python `run_closed_loop` over the steppers: {n_python:,} steps, "
                f"median of {len(python_times)} runs (interleaved with the compiled runs): {python_rate:.3g} "
                f"samples/s; speed-up {compiled_rate / python_rate:.0f}x. Agreement over the first {n_python:,} "
                f"steps: max |x_python - x_compiled| / max |x| = {diff:.1e}, max |F_python - F_compiled| = "
                f"{force_diff:.1e}.",
                "",
            ]
        )
    )
    report.rows.append(
        Row(
            "5",
            "single-mode closed loop, compiled kernel (tau = 0.2, h = 1e-3)",
            f"{compiled_rate:.3g} samples/s",
            ">= 1e7 samples/s",
            status(compiled_rate >= 1e7),
        )
    )
    report.rows.append(
        Row(
            "5b",
            "same, plain-Python steppers (`run_closed_loop`)",
            f"{python_rate:.3g} samples/s ({compiled_rate / python_rate:.0f}x slower); agreement {diff:.1e}",
            "(for scale)",
            "-",
        )
    )


# --- 6. node graph -------------------------------------------------------------------------------


def bench_node_graph(settings: Settings, report: Report) -> None:
    """Run bench/bench_graph.py in a subprocess (it starts ROS processes) and add its rows and section."""
    here = Path(__file__).resolve().parent
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    import bench_graph

    timeout = 1800.0 if settings.quick else 3600.0
    with tempfile.TemporaryDirectory(prefix="rtds_bench_graph_") as folder:
        result_file = Path(folder) / "graph.json"
        argv = [sys.executable, str(here / "bench_graph.py"), "--json", str(result_file)]
        if settings.quick:
            argv.append("--quick")
        try:
            # stdout (the rendered section) is not needed; progress goes to stderr. Every ROS process that
            # bench_graph starts has its own timeout too, so nothing outlives a kill of it by long.
            done = subprocess.run(argv, stdout=subprocess.DEVNULL, timeout=timeout, check=False, cwd=REPO)
            failure = None if done.returncode == 0 and result_file.exists() else f"exit status {done.returncode}"
        except subprocess.TimeoutExpired:
            failure = f"timed out after {timeout:.0f} s"
        if failure is not None:
            report.unavailable.append(f"node graph: bench/bench_graph.py failed ({failure})")
            report.rows.append(Row("6", "node graph (bench/bench_graph.py)", "not available", "(see issue)", "-"))
            return
        result = json.loads(result_file.read_text())
    rows, section = bench_graph.render(result, number="6")
    report.rows += [Row(*row) for row in rows]
    report.details.append(section)


# --- 7. recording and offline analysis ----------------------------------------------------------------


def bench_analysis(settings: Settings, report: Report) -> None:
    """Run bench/bench_analysis.py in a subprocess (recorder_node, rtds_analyze) and add its rows and section."""
    here = Path(__file__).resolve().parent
    if str(here) not in sys.path:
        sys.path.insert(0, str(here))
    import bench_analysis

    with tempfile.TemporaryDirectory(prefix="rtds_bench_analysis_") as folder:
        result_file = Path(folder) / "analysis.json"
        argv = [sys.executable, str(here / "bench_analysis.py"), "--json", str(result_file)]
        if settings.quick:
            argv.append("--quick")
        try:
            done = subprocess.run(argv, stdout=subprocess.DEVNULL, timeout=3600.0, check=False, cwd=REPO)
            failure = None if done.returncode == 0 and result_file.exists() else f"exit status {done.returncode}"
        except subprocess.TimeoutExpired:
            failure = "timed out after 3600 s"
        if failure is not None:
            report.unavailable.append(f"recording/analysis: bench/bench_analysis.py failed ({failure})")
            return
        result = json.loads(result_file.read_text())
    rows, section = bench_analysis.render(result, number="7")
    report.rows += [Row(*row) for row in rows]
    report.details.append(section)


# --- output ---------------------------------------------------------------------------------------


def table(rows: Sequence[Row]) -> str:
    lines = ["| # | figure | measured | goal | status |", "|---|---|---|---|---|"]
    lines += [f"| {r.number} | {r.figure} | {r.measured} | {r.goal} | {r.status} |" for r in rows]
    return "\n".join(lines)


def render(report: Report, settings: Settings, facts: list[tuple[str, str]], elapsed: float) -> str:
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "# Benchmarks",
        "",
        "Generated by `bench/run_benchmarks.py` (do not edit by hand). How to regenerate: `make bench`.",
        "",
        f"Run: {now}{' (--quick: shortened runs, indicative only)' if settings.quick else ''}; total "
        f"{elapsed:.0f} s. Times are medians of repeated runs; ratios come from runs interleaved in the same "
        "process (the machine is shared and noisy).",
        "",
        "Machine: " + "; ".join(f"{key}: {value}" for key, value in facts) + ".",
        "",
        "## Summary",
        "",
        table(report.rows),
        "",
    ]
    if report.unavailable:
        parts += ["Not available in this run:", "", *[f"* {line}" for line in report.unavailable], ""]
    parts += ["## Details", "", *report.details]
    return "\n".join(parts).rstrip() + "\n"


def before_after_section(path: Path) -> str:
    """The "Before / after" section of an existing BENCHMARKS.md (bench/before_after.py's), "" if none."""
    text = path.read_text() if path.exists() else ""
    start = text.find("## Before / after\n")
    if start < 0:
        return ""
    end = text.find("\n## ", start + 1)
    return (text[start:end] if end >= 0 else text[start:]).rstrip("\n") + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--write", type=Path, metavar="FILE", help="regenerate this markdown file (BENCHMARKS.md)")
    parser.add_argument("--quick", action="store_true", help="short smoke-test run")
    parser.add_argument("--graph", action=argparse.BooleanOptionalAction, default=True,
                        help="include the node-graph benchmarks (section 6; several minutes, starts ROS processes)")
    args = parser.parse_args(argv)
    settings = Settings.make(args.quick)
    report = Report()
    start = time.perf_counter()
    steps: list[tuple[str, Callable[[], object]]] = [
        ("1 roots", lambda: bench_roots(settings, report)),
        ("1n n-DOF theory", lambda: bench_linear_theory(settings, report)),
        ("2 chart", lambda: bench_chart(settings, report)),
    ]
    for name, step in steps:
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        step()
    print("[bench] 3 reference integrator ...", file=sys.stderr, flush=True)
    choice = bench_reference_integrator(settings, report)
    print("[bench] 4 JiTCDDE ...", file=sys.stderr, flush=True)
    bench_jitcdde(settings, report, choice)
    print("[bench] 5 closed loop ...", file=sys.stderr, flush=True)
    bench_closed_loop(settings, report)
    if args.graph:
        print("[bench] 6 node graph (bench/bench_graph.py) ...", file=sys.stderr, flush=True)
        bench_node_graph(settings, report)
        print("[bench] 7 recording and offline analysis (bench/bench_analysis.py) ...", file=sys.stderr, flush=True)
        bench_analysis(settings, report)
    elapsed = time.perf_counter() - start
    text = render(report, settings, machine_facts(), elapsed)
    print(text)
    for line in report.unavailable:
        print(f"[bench] {line}", file=sys.stderr)
    if args.write is not None:
        path = args.write if args.write.is_absolute() else Path.cwd() / args.write
        kept = before_after_section(path)
        path.write_text(text)
        if kept:  # bench/before_after.py's section names its own revisions and date: it stays until rewritten
            from before_after import write_section
            write_section(path, kept)
        print(f"[bench] wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
