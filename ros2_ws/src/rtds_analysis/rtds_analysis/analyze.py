"""rtds_analyze: offline analysis of a recorded run (a rosbag2 bag, MCAP or sqlite3).

    rtds_analyze BAG [--json] [--out DIR] [--params FILE] [--start T] [--end T]

Reads ``interface_command`` (commanded interface displacement, the MSD's output) and the measured tip
displacement (``interface_force`` positions, else ``encoder``) from the bag (topics found by name, any
namespace), plus /diagnostics (the nodes' final figures: injected delay, execution lag) and the run's
parameters (stored by rtds_experiment in the bag's custom data, or ``--params`` for other bags).

Quantities (frequencies in cycles per time unit, Hz for SI runs; roots: real part 1/time unit, imaginary
part rad/time unit):
* over the *spectrum window* (the second half of [start, end] unless --start is given): amplitude spectrum
  and peaks, forcing frequency (from the parameters), Hopf frequency (strongest non-harmonic peak, null if
  none), envelope growth rate, regime (periodic / quasi-periodic / growing), steady forced amplitude (null
  when growing);
* over [start, end]: the identified dominant root (matrix pencil of the response minus its forced part)
  and the RTHS-benchmark tracking criteria J1 (ms), J2 (%), J3 (%) of measured against commanded;
* loop delay: injected delay + the beam's median execution lag (from /diagnostics; J1 if absent), and the
  theory (rtds_core rightmost root and exact forced amplitude) at that delay.
Writes report.md and PNG figures (time series, phase portrait (u(t), u(t - tau)), spectrum with the peaks
labelled, synchronisation subspace) into --out (default: BAG_analysis next to the bag).
Bad input (not a bag, missing topics, empty or truncated bag) is one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.bag import BagError, custom_data, open_reader
from rtds_analysis.signals import (
    AnalysisError,
    amplitude_spectrum,
    classify_regime,
    dominant_root,
    envelope_growth_rate,
    forced_component,
    hopf_peak,
    spectral_peaks,
    tracking_criteria,
)
from rtds_core.characteristic import SingleModeLoop
from rtds_core.parameters import (
    TIP_VALUE_1,
    EquationParameters,
    ExperimentParameters,
    load_parameters,
    parameters_from_mapping,
)
from rtds_core.response import exact_steady_response
from rtds_core.stability import rightmost_roots
from rtds_core.validation import ParameterError

PROGRAM = "rtds_analyze"
FloatArray = npt.NDArray[np.float64]


class UsageError(Exception):
    pass


@dataclasses.dataclass
class RunData:
    """The run on its sample grid: time (time units from sample 0), commanded and measured displacement."""

    time: FloatArray
    commanded: FloatArray
    measured: FloatArray
    sample_period: float
    statuses: dict[str, dict[str, str]]
    custom: dict[str, str]
    messages: int
    messages_by_topic: dict[str, int]


class _Column:
    """(time ns, value) samples in preallocated numpy buffers that double when full: memory is two arrays
    of the run's length, not one Python object per message."""

    def __init__(self, capacity: int) -> None:
        self.times = np.empty(max(capacity, 16), dtype=np.int64)
        self.values = np.empty(max(capacity, 16), dtype=np.float64)
        self.size = 0

    def extend(self, times: npt.ArrayLike, values: npt.ArrayLike) -> None:
        t, v = np.atleast_1d(times), np.atleast_1d(values)
        end = self.size + t.size
        if end > self.times.size:
            grown = max(end, 2 * self.times.size)
            self.times = np.resize(self.times, grown)
            self.values = np.resize(self.values, grown)
        self.times[self.size:end] = t
        self.values[self.size:end] = v
        self.size = end

    def append(self, time_ns: int, value: float) -> None:
        if self.size == self.times.size:
            self.times = np.resize(self.times, 2 * self.size)
            self.values = np.resize(self.values, 2 * self.size)
        self.times[self.size] = time_ns
        self.values[self.size] = value
        self.size += 1

    def arrays(self) -> tuple[npt.NDArray[np.int64], FloatArray]:
        return self.times[:self.size], self.values[:self.size]


def _topic(connections: list[Any], suffix: str) -> Any | None:
    matches = [c for c in connections if c.topic.rstrip("/").split("/")[-1] == suffix]
    return matches[0] if matches else None


def read_run(path: Path, progress: bool = True) -> RunData:
    """Decode the loop topics and final statuses of a bag; BagError/AnalysisError with the reason."""
    from rosbags.typesys import Stores, get_typestore

    from rtds_common.trajectory_codec import TrajectoryFormatError, decode_trajectory

    reader = open_reader(path)
    try:
        connections = list(reader.connections)
        command = _topic(connections, "interface_command")
        force = _topic(connections, "interface_force")
        encoder = _topic(connections, "encoder")
        diagnostics = _topic(connections, "diagnostics")
        if command is None:
            raise BagError(f"{path}: topic interface_command missing (topics: "
                           f"{', '.join(sorted(c.topic for c in connections)) or 'none'})")
        if force is None and encoder is None:
            raise BagError(f"{path}: no measured displacement: topics interface_force and encoder both missing")
        wanted = [c for c in (command, force if force is not None else encoder, diagnostics) if c is not None]
        types = get_typestore(Stores.ROS2_JAZZY)
        measured_source: Any = force if force is not None else encoder
        columns = {"commanded": _Column(command.msgcount), "measured": _Column(measured_source.msgcount)}
        statuses: dict[str, dict[str, str]] = {}
        total = sum(c.msgcount for c in wanted)
        bar = None
        if progress and total > 200_000:
            from tqdm import tqdm

            bar = tqdm(total=total, desc="reading bag", unit="msg", file=sys.stderr)
        count = 0
        by_topic: dict[str, int] = {}
        try:
            for connection, _, data in reader.messages(connections=wanted):
                count += 1
                by_topic[connection.topic] = by_topic.get(connection.topic, 0) + 1
                if bar is not None and count % 10000 == 0:
                    bar.update(10000)
                if diagnostics is not None and connection.id == diagnostics.id:
                    message: Any = types.deserialize_cdr(bytes(data), connection.msgtype)
                    for status in message.status:
                        if status.message == "finished" or status.level >= 2:
                            statuses[status.name.rsplit("/", 1)[-1]] = {
                                "message": status.message, **{kv.key: kv.value for kv in status.values}}
                    continue
                if force is None and connection.id != command.id:  # measured: encoder (JointState)
                    state: Any = types.deserialize_cdr(bytes(data), connection.msgtype)
                    stamp = state.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec
                    columns["measured"].append(stamp, float(state.position[0]))
                    continue
                batch = decode_trajectory(bytes(data))
                if batch.size == 0 or batch.positions is None:
                    continue  # start probes and end markers
                key = "commanded" if connection.id == command.id else "measured"
                if batch.size == 1:
                    columns[key].append(int(batch.stamp_ns) + int(batch.offsets_ns[0]), float(batch.positions[0]))
                else:
                    columns[key].extend(batch.sample_times_ns(), batch.positions)
        except TrajectoryFormatError as error:
            raise BagError(f"{path}: malformed loop message: {error}") from None
        except (ValueError, KeyError, OSError) as error:  # truncated / corrupt storage
            raise BagError(f"{path}: cannot read messages: {str(error).splitlines()[0]}") from None
        finally:
            if bar is not None:
                bar.close()
        custom = custom_data(path)
    finally:
        reader.close()
    if columns["commanded"].size < 16:
        raise BagError(f"{path}: only {columns['commanded'].size} interface_command samples (empty run?)")
    command_ns, _ = columns["commanded"].arrays()
    period_ns = int(np.median(np.diff(np.sort(command_ns))))
    if period_ns <= 0:
        raise BagError(f"{path}: interface_command stamps do not advance")
    t0 = int(command_ns.min())
    n = round((int(command_ns.max()) - t0) / period_ns) + 1
    grid = {k: np.full(n, np.nan) for k in columns}
    for key, column in columns.items():
        stamps, values = column.arrays()
        index = np.rint((stamps - t0) / period_ns).astype(np.int64)
        keep = (index >= 0) & (index < n)
        grid[key][index[keep]] = values[keep]
    scale = 1e-9  # stamps are ns of the run's time unit (s, or one equation time unit)
    return RunData(np.arange(n, dtype=np.float64) * (period_ns * scale), grid["commanded"], grid["measured"],
                   period_ns * scale, statuses, custom, count, by_topic)


def run_parameters(data: RunData, params_file: Path | None) -> ExperimentParameters | EquationParameters | None:
    if params_file is not None:
        return load_parameters(params_file)
    text = data.custom.get("rtds.parameters")
    return parameters_from_mapping(json.loads(text), source="bag custom data") if text else None


def theory(params: ExperimentParameters | EquationParameters, delay: float) -> dict[str, Any]:
    """Rightmost root (1/time unit, rad/time unit), exact forced amplitude (displacement unit) and the
    forcing frequency at ``delay`` (time units), from the single-mode model of rtds_core."""
    if isinstance(params, ExperimentParameters):
        equation = dataclasses.replace(params, delay_s=delay).to_equation()
        time_unit, length = params.time_unit_s, TIP_VALUE_1
    else:
        equation, time_unit, length = dataclasses.replace(params, delay=delay), 1.0, 1.0
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    root = complex(rightmost_roots(loop, equation.delay, count=1).roots[0]) / time_unit
    amplitude = float(exact_steady_response(loop, equation.alpha_star, equation.omega, equation.delay).amplitude)
    return {"root": root, "stable": root.real < 0.0, "steady_amplitude": length * amplitude,
            "forcing_frequency": equation.omega / (2.0 * math.pi) / time_unit}


def _finite_span(data: RunData, start: float | None, end: float | None) -> slice:
    finite = np.isfinite(data.commanded) & np.isfinite(data.measured)
    first = int(np.argmax(finite)) if finite.any() else 0
    last = int(data.time.size - np.argmax(finite[::-1])) if finite.any() else 0
    lo = max(first, int(np.searchsorted(data.time, start)) if start is not None else 0)
    hi = min(last, int(np.searchsorted(data.time, end)) if end is not None else data.time.size)
    if hi - lo < 64:
        raise AnalysisError(f"the selected time slice has only {max(hi - lo, 0)} samples")
    return slice(lo, hi)


def forcing_frequency(params: ExperimentParameters | EquationParameters | None) -> float | None:
    """Cycles per time unit (Hz for SI runs); None without parameters."""
    if params is None:
        return None
    if isinstance(params, ExperimentParameters):
        return params.forcing_frequency_hz
    return params.omega / (2.0 * math.pi)


def spectral_summary(t: FloatArray, x: FloatArray, rate: float, forcing: float | None,
                     window: str = "hann", relative_threshold: float = 0.02, count: int = 8) -> dict[str, Any]:
    """The window quantities shared by rtds_analyze and analysis_node: spectrum and peaks, forcing (the
    strongest peak when not given), Hopf peak, envelope growth, free growth, regime, steady amplitude.
    AnalysisError when the window cannot resolve the forcing frequency."""
    frequencies, amplitudes = amplitude_spectrum(x, rate, window)
    resolution = float(frequencies[1])
    peaks = spectral_peaks(frequencies, amplitudes, relative_threshold, count)
    if forcing is None and peaks:
        forcing = peaks[0].frequency
    if forcing is not None and forcing < 2.0 * resolution:
        raise AnalysisError(f"spectrum window {t[-1] - t[0]:.3g} too short to resolve the forcing frequency "
                            f"{forcing:.3g} (resolution {resolution:.3g})")
    tolerance = resolution  # peaks are refined to a fraction of a bin; a Hann main lobe is +-2 bins
    hopf = hopf_peak(peaks, forcing or 0.0, tolerance)
    candidates = [p.frequency for p in peaks if p.frequency > resolution] + ([forcing] if forcing else [])
    slowest = min(candidates, default=0.0)
    growth = envelope_growth_rate(x, rate, 1.0 / slowest if slowest > 0 else None)
    free_growth = None
    if forcing is not None and hopf is not None:
        free_growth = envelope_growth_rate(x - forced_component(t, x, forcing)[1], rate, 1.0 / hopf.frequency)
    regime = classify_regime(growth, t[-1] - t[0], hopf, free_growth)
    steady = forced_component(t, x, forcing)[0] if (forcing is not None and regime != "growing") else None
    return {"frequencies": frequencies, "amplitudes": amplitudes, "peaks_list": peaks, "forcing_frequency": forcing,
            "hopf": hopf, "growth_rate": growth, "free_growth_rate": free_growth, "regime": regime,
            "steady_amplitude": steady, "resolution": resolution}


def analyse(data: RunData, params: ExperimentParameters | EquationParameters | None, start: float | None = None,
            end: float | None = None) -> dict[str, Any]:
    """Every quantity of the module doc, as one JSON-ready dict (plus arrays under "_arrays")."""
    span = _finite_span(data, start, end)
    t, u, y = data.time[span], data.commanded[span], data.measured[span]
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        gaps = int(np.sum(~np.isfinite(u)) + np.sum(~np.isfinite(y)))
        raise AnalysisError(f"{gaps} samples missing inside the selected slice")
    rate = 1.0 / data.sample_period
    half = slice(t.size // 2 if start is None else 0, t.size)
    ts, us = t[half], u[half]
    window = spectral_summary(ts, us, rate, forcing_frequency(params))
    forcing, peaks, hopf = window["forcing_frequency"], window["peaks_list"], window["hopf"]
    frequencies, amplitudes = window["frequencies"], window["amplitudes"]
    growth, free_growth, regime, steady = (window["growth_rate"], window["free_growth_rate"], window["regime"],
                                           window["steady_amplitude"])
    tracking = tracking_criteria(u, y, rate, max_lag_s=min(0.5 * (t[-1] - t[0]), 1.0))
    injected = _float(data.statuses.get("transfer_node", {}).get("injected_delay_s"))
    lag = _float(data.statuses.get("beam_node", {}).get("execution_lag_s.p50"))
    mode = data.custom.get("rtds.mode") or data.statuses.get("msd_node", {}).get("mode")
    if injected is not None:
        loop_delay, delay_source = injected + (lag if (mode == "realtime" and lag is not None) else 0.0), \
            "diagnostics (injected delay + median execution lag)"
    else:
        loop_delay, delay_source = tracking.delay, "J1 (no diagnostics in the bag)"
    # the highest frequency in the whole slice (a transient may be gone from the spectrum window)
    whole = spectral_peaks(*amplitude_spectrum(u, rate), relative_threshold=1e-3)
    highest = max([p.frequency for p in whole] + ([forcing] if forcing else []), default=None)
    identified = (dominant_root(t, u, forcing, rate, max_frequency=1.5 * highest if highest else None)
                  if forcing is not None else None)
    predicted = theory(params, loop_delay) if params is not None else None
    return {
        "regime": regime,
        "forcing_frequency": forcing,
        "hopf_frequency": hopf.frequency if hopf is not None else None,
        "growth_rate": growth,
        "free_growth_rate": free_growth,
        "steady_amplitude": steady,
        "loop_delay": loop_delay,
        "loop_delay_source": delay_source,
        "identified_root": _root(identified),
        "theory_root": _root(predicted["root"]) if predicted else None,
        "theory_stable": predicted["stable"] if predicted else None,
        "theory_steady_amplitude": predicted["steady_amplitude"] if predicted else None,
        "tracking": {"J1_ms": tracking.delay * 1e3, "J2_percent": tracking.rms_error_percent,
                     "J3_percent": tracking.peak_error_percent},
        "peaks": [{"frequency": p.frequency, "amplitude": p.amplitude} for p in peaks],
        "samples": int(t.size),
        "windows": {"analysis": [float(t[0]), float(t[-1])], "spectrum": [float(ts[0]), float(ts[-1])]},
        "mode": mode,
        "_arrays": {"t": t, "u": u, "y": y, "frequencies": frequencies, "amplitudes": amplitudes},
    }


def _float(value: str | None) -> float | None:
    try:
        result = float(value) if value is not None else None
    except ValueError:
        return None
    return result if result is not None and math.isfinite(result) else None


def _root(value: complex | None) -> dict[str, float] | None:
    return None if value is None else {"real": float(value.real), "imag": float(value.imag)}


def write_figures(result: dict[str, Any], out: Path, time_unit: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arrays = result["_arrays"]
    t, u, y = arrays["t"], arrays["u"], arrays["y"]
    paths = []
    fig, ax = plt.subplots(figsize=(9, 3.5))
    ax.plot(t, u, lw=0.8, label="commanded (interface_command)")
    ax.plot(t, y, lw=0.8, ls="--", label="measured (tip)")
    ax.set_xlabel(f"time ({time_unit})")
    ax.set_ylabel("displacement")
    ax.set_title(f"time series: {result['regime']}")
    ax.legend(loc="upper right")
    paths.append(out / "time_series.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    lag = max(1, round(result["loop_delay"] / (t[1] - t[0])))
    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot(u[lag:], u[:-lag], lw=0.5)
    ax.set_xlabel("u(t)")
    ax.set_ylabel(f"u(t - tau), tau = {result['loop_delay']:.4g} {time_unit}")
    ax.set_title("phase portrait")
    paths.append(out / "phase_portrait.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.5))
    f, a = arrays["frequencies"], arrays["amplitudes"]
    top = 4.0 * max([p["frequency"] for p in result["peaks"]] + [result["forcing_frequency"] or 0.0, f[1] * 10])
    keep = f <= top
    ax.semilogy(f[keep], np.maximum(a[keep], 1e-16), lw=0.8)
    for peak in result["peaks"][:5]:
        ax.annotate(f"{peak['frequency']:.3g}", (peak["frequency"], peak["amplitude"]), textcoords="offset points",
                    xytext=(3, 3), fontsize=8)
    ax.set_xlabel(f"frequency (1/{time_unit})")
    ax.set_ylabel("amplitude")
    ax.set_title("amplitude spectrum (spectrum window)")
    paths.append(out / "spectrum.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot(u, y, lw=0.5)
    lim = float(np.max(np.abs(u))) or 1.0
    ax.plot([-lim, lim], [-lim, lim], "k:", lw=0.8, label="perfect tracking")
    ax.set_xlabel("commanded")
    ax.set_ylabel("measured")
    ax.set_title("synchronisation subspace")
    ax.legend(loc="upper left")
    paths.append(out / "synchronisation.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def public(result: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in result.items() if not k.startswith("_")}


def write_report(result: dict[str, Any], bag: Path, out: Path, figures: list[Path], time_unit: str) -> Path:
    def fmt(value: Any) -> str:
        if value is None:
            return "-"
        if isinstance(value, dict):
            return ", ".join(f"{k} {fmt(v)}" for k, v in value.items())
        return f"{value:.6g}" if isinstance(value, float) else str(value)

    rows = [("regime", result["regime"]), (f"forcing frequency (1/{time_unit})", result["forcing_frequency"]),
            (f"Hopf frequency (1/{time_unit})", result["hopf_frequency"]),
            (f"envelope growth rate (1/{time_unit})", result["growth_rate"]),
            ("steady forced amplitude", result["steady_amplitude"]),
            ("theory: steady forced amplitude", result["theory_steady_amplitude"]),
            (f"loop delay ({time_unit})", result["loop_delay"]), ("loop delay from", result["loop_delay_source"]),
            ("identified dominant root", result["identified_root"]), ("theory rightmost root", result["theory_root"]),
            ("tracking J1 (ms) / J2 (%) / J3 (%)", result["tracking"])]
    lines = [f"# Analysis of `{bag}`", "", "| quantity | value |", "|---|---|"]
    lines += [f"| {name} | {fmt(value)} |" for name, value in rows]
    lines += ["", "Roots: real part 1/time unit, imaginary part rad/time unit.", ""]
    lines += [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("bag", type=Path)
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", type=Path, help="folder for report.md and the figures (default BAG_analysis)")
    parser.add_argument("--params", type=Path, help="parameter file of the run (bags without rtds custom data)")
    parser.add_argument("--start", type=float, help="slice start (time units from sample 0)")
    parser.add_argument("--end", type=float, help="slice end (time units from sample 0)")
    args = parser.parse_args(argv)
    try:
        data = read_run(args.bag, progress=not args.json)
        params = run_parameters(data, args.params)
        result = analyse(data, params, args.start, args.end)
        out = args.out if args.out is not None else args.bag.with_name(args.bag.name + "_analysis")
        out.mkdir(parents=True, exist_ok=True)
        unit = "s" if params is None or isinstance(params, ExperimentParameters) else "time unit"
        figures = write_figures(result, out, unit)
        report = write_report(result, args.bag, out, figures, unit)
    except (BagError, AnalysisError, ParameterError, UsageError) as error:
        print(f"{PROGRAM}: error: {str(error).splitlines()[0]}", file=sys.stderr)
        return 2
    summary = {**public(result), "report": str(report), "figures": [str(p) for p in figures]}
    (out / "analysis.json").write_text(json.dumps(summary, indent=1))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{result['regime']}; forcing {result['forcing_frequency']}, Hopf {result['hopf_frequency']}, "
              f"growth {result['growth_rate']:.4g}, loop delay {result['loop_delay']:.5g}; report {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
