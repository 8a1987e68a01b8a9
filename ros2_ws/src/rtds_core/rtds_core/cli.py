"""``rtds_theory``: stability and forced-response theory of the substructured loop from the command line.

Subcommands: ``crossings``, ``roots``, ``chart``, ``response`` (and ``report``, the main job's stability
report). Parameters come from options in the equation's own time unit (``--zeta --kappa --mu-star
[--v]``) or from a ROS 2 parameter YAML file (``--params FILE.yaml``, the file the nodes load). With a
physical experiment file the answers are in seconds and rad/s and carry ``frequency_hz``. A preset with an n-DOF
numerical substructure (``numerical.*``, rtds_core.linear_model) is analysed by ``crossings``, ``roots`` and
``response`` (every DOF's steady amplitude; rtds_core.linear_loop) with the single-mode beam, ``--modes N``
analytic modes or the FE beam (``--fe-elements N [--fe-damping Z]``, beam_node's ``fe``), and by ``chart`` over
(delay, ``--parameter NAME``: a number of the preset, or a numerical.* matrix scaled); ``report`` refuses it in one
line.
Bad arguments print one line ``rtds_theory: error: ...`` and exit with status 2.

``roots`` and ``chart`` also take the transfer system's compensation (``--compensation-order N
[--compensation-horizon H] [--compensation-spacing-samples M] [--actuator-lag T] [--sample-period h]``, the
same chain as transfer_node's parameters): they then analyse ``CompensatedLoop`` (characteristic.py).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from rtds_core.arguments import parse_range
from rtds_core.characteristic import BETA_1_POW4, CompensatedLoop, Loop, MultiModeLoop, SingleModeLoop
from rtds_core.compensation import TransferDynamics
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.parameters import (
    BeamProperties,
    EquationParameters,
    ExperimentParameters,
    LinearExperiment,
    ParameterError,
    experiment_from_mapping,
    load_experiment,
    read_ros_parameter_file,
)
from rtds_core.response import exact_steady_response, multiple_scales_response
from rtds_core.stability import crossings, rightmost_roots, stability_chart
from rtds_core.tip_substructure import TipSubstructure

PROGRAM = "rtds_theory"


class UsageError(Exception):
    """A bad command line: reported as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


@dataclass(frozen=True)
class Problem:
    """The loop to analyse and how to present its numbers.

    ``time_unit_s`` is None for the equation's own unit, else seconds per equation time unit (1/omega_0).
    """

    equation: EquationParameters | None  # None: an n-DOF numerical substructure (``numerical.*``)
    loop: Loop | LinearLoop
    time_unit_s: float | None
    delay: float  # the preset's delay (equation units)

    def single_mode(self, command: str) -> EquationParameters:
        """The eq. (2.6) parameters, or a UsageError for an n-DOF preset (``command`` does not support it)."""
        if self.equation is None:
            raise UsageError(f"{command} supports msd.* presets and the equation options; for a numerical.* (n-DOF) "
                             "preset use crossings, roots, chart and response")
        return self.equation

    def delay_out(self, delay: float) -> float:
        return delay if self.time_unit_s is None else delay * self.time_unit_s

    def delay_in(self, delay: float) -> float:
        return delay if self.time_unit_s is None else delay / self.time_unit_s

    def rate_out(self, rate: float) -> float:
        """A real part (1/time) or angular frequency (rad/time) in output units."""
        return rate if self.time_unit_s is None else rate / self.time_unit_s

    def with_frequency(self, record: dict[str, Any], angular_frequency: float) -> dict[str, Any]:
        if self.time_unit_s is not None:
            record["frequency_hz"] = angular_frequency / (2.0 * math.pi)
        return record


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def _add_loop_options(parser: argparse.ArgumentParser, need_mu: bool = True) -> None:
    parser.add_argument("--params", type=Path, help="ROS 2 parameter YAML (preset); physical files answer in seconds")
    parser.add_argument("--zeta", type=_finite, help="damping ratio of the MSD (equation units)")
    parser.add_argument("--kappa", type=_finite, help="MSD stiffness parameter kappa (equation units)")
    if need_mu:
        parser.add_argument("--mu-star", type=_finite, help="rescaled mass ratio mu* (|mu*| < 1)")
        parser.add_argument("--v", type=_finite, help="delayed stiffness v (default mu* beta_1^4)")
        parser.add_argument("--modes", type=int, default=1, help="beam modes (1: eq. 2.6; >1: well-posed eq. 2.4)")
        parser.add_argument("--fe-elements", type=int,
                            help="numerical.* preset: the FE beam of this many elements (beam_node's fe) instead")
        parser.add_argument("--fe-damping", type=_finite, default=0.0,
                            help="with --fe-elements: damping ratio of every tip-held mode (fe.modal_damping_ratio)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _problem(args: argparse.Namespace) -> Problem:
    if args.params is not None:
        explicit = [name for name in ("zeta", "kappa", "mu_star", "v") if getattr(args, name, None) is not None]
        if explicit:
            raise UsageError(f"--params cannot be combined with --{explicit[0].replace('_', '-')}")
        loaded = load_experiment(args.params)
        if isinstance(loaded, LinearExperiment):
            linear = LinearLoop.from_experiment(loaded.model, loaded.beam, _physical_tip(args, loaded.beam))
            return Problem(None, linear, linear.time_unit_s, loaded.delay_s / linear.time_unit_s)
        if isinstance(loaded, ExperimentParameters):
            equation, time_unit = loaded.to_equation(), loaded.time_unit_s
        else:
            equation, time_unit = loaded, None
    else:
        missing = [name for name in ("zeta", "kappa", "mu_star") if getattr(args, name, 0.0) is None]
        if missing:
            raise UsageError(f"--{missing[0].replace('_', '-')} is required (or give --params FILE.yaml)")
        kwargs: dict[str, float] = {"zeta": args.zeta, "kappa": args.kappa, "mu_star": getattr(args, "mu_star", 0.0)}
        if getattr(args, "v", None) is not None:
            kwargs["v"] = args.v
        equation, time_unit = EquationParameters(**kwargs), None
    modes = getattr(args, "modes", 1)
    if modes < 1:
        raise UsageError(f"--modes must be >= 1, got {modes}")
    if getattr(args, "fe_elements", None) is not None:
        raise UsageError("--fe-elements is modelled for numerical.* presets; an MSD is their 1-DOF case "
                         "(numerical.mass_matrix_kg: [M], damping_matrix_n_s_per_m: [C], "
                         "stiffness_matrix_n_per_m: [K], interface_dof: 0, load_vector: [1.0])")
    loop: Loop
    if modes == 1:
        loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    else:
        if not equation.has_physical_beam:
            raise UsageError("--modes > 1 needs the physical beam (v = mu* beta_1^4); drop --v")
        loop = MultiModeLoop(equation.zeta, equation.kappa, equation.mu, modes)
    return Problem(equation, loop, time_unit, equation.delay)


def _physical_tip(args: argparse.Namespace, beam: BeamProperties) -> TipSubstructure | None:
    """The physical substructure of an n-DOF preset's loop: ``--modes`` analytic modes or the FE beam of
    ``--fe-elements`` (None: the single mode)."""
    modes, elements = getattr(args, "modes", 1), getattr(args, "fe_elements", None)
    damping = getattr(args, "fe_damping", 0.0)
    if modes < 1:
        raise UsageError(f"--modes must be >= 1, got {modes}")
    if elements is None:
        if damping:
            raise UsageError("--fe-damping needs --fe-elements")
        return TipSubstructure.modal(beam, modes) if modes > 1 else None
    if modes != 1:
        raise UsageError("give --modes or --fe-elements, not both")
    if not 1 <= elements <= 200:
        raise UsageError(f"--fe-elements must be 1..200 (as beam_node's fe.element_count), got {elements}")
    if damping < 0:
        raise UsageError("--fe-damping must be >= 0")
    return TipSubstructure.finite_element(beam, elements, damping)


def _add_compensation_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--compensation-order", type=int, choices=(0, 1, 2, 3),
                        help="analyse the loop with polynomial forward prediction of this order")
    parser.add_argument("--compensation-horizon", type=_finite,
                        help="prediction horizon (unit of --delay; default: delay + actuator lag)")
    parser.add_argument("--compensation-spacing-samples", type=int, default=1,
                        help="samples between the prediction's fit points (default 1)")
    parser.add_argument("--actuator-lag", type=_finite, default=0.0,
                        help="first-order actuator time constant (unit of --delay; default 0: none)")
    parser.add_argument("--servo-frequency", type=_finite, default=0.0,
                        help="second-order servo instead of the lag: natural frequency (rad per unit of --delay)")
    parser.add_argument("--servo-damping", type=_finite, default=0.7, help="damping ratio of the servo (default 0.7)")
    parser.add_argument("--sample-period", type=_finite,
                        help="sample period (unit of --delay; default: the preset's sample_period_s, else 0.001)")


def _transfer_dynamics(args: argparse.Namespace) -> TransferDynamics | None:
    """The compensation options as the transfer chain (None: the plain delay), times in the unit of --delay."""
    if args.compensation_order is None:
        if args.compensation_horizon is not None or args.actuator_lag or args.servo_frequency:
            raise UsageError("--compensation-horizon, --actuator-lag and --servo-frequency need --compensation-order "
                             "(0 = no prediction)")
        return None
    if args.compensation_horizon is not None and args.compensation_horizon < 0:
        raise UsageError("--compensation-horizon must be >= 0")
    if args.compensation_spacing_samples < 1:
        raise UsageError("--compensation-spacing-samples must be >= 1")
    if args.actuator_lag < 0:
        raise UsageError("--actuator-lag must be >= 0")
    if args.servo_frequency < 0 or args.servo_damping < 0:
        raise UsageError("--servo-frequency and --servo-damping must be >= 0")
    horizon = -1.0 if args.compensation_horizon is None else args.compensation_horizon
    try:
        return TransferDynamics(args.compensation_order, horizon, args.compensation_spacing_samples, args.actuator_lag,
                                servo_natural_frequency_rad_per_s=args.servo_frequency,
                                servo_damping_ratio=args.servo_damping)
    except ValueError as error:
        raise UsageError(str(error)) from None


def _sample_period(args: argparse.Namespace) -> float:
    if args.sample_period is not None:
        if not args.sample_period > 0:
            raise UsageError("--sample-period must be > 0")
        return float(args.sample_period)
    if args.params is not None:
        return float(read_ros_parameter_file(args.params).get("sample_period_s", 1e-3))
    return 1e-3


def _analysed_loop(problem: Problem, args: argparse.Namespace, delay: float,
                   base: SingleModeLoop | MultiModeLoop | LinearLoop | None = None,
                   ) -> Loop | CompensatedLoop | LinearLoop:
    """The problem's loop (or ``base``) at ``delay`` (equation units), compensated if the options ask for it."""
    dynamics = _transfer_dynamics(args)
    loop = base if base is not None else problem.loop
    if dynamics is None:
        return loop
    if isinstance(loop, LinearLoop) and args.servo_frequency:
        raise UsageError("--servo-frequency is modelled for msd.* presets, not yet for a numerical.* (n-DOF) preset "
                         "(forward prediction and --actuator-lag are)")
    assert isinstance(loop, (SingleModeLoop, MultiModeLoop, LinearLoop))
    unit = loop.time_unit_s if isinstance(loop, LinearLoop) else (problem.time_unit_s or 1.0)
    return dynamics.theory(loop, delay, _sample_period(args), unit)


def _compensation_record(problem: Problem, loop: Loop | CompensatedLoop | LinearLoop) -> dict[str, Any] | None:
    if not isinstance(loop, CompensatedLoop):
        return None
    return {"prediction_weights": list(loop.prediction_weights),
            "point_spacing": problem.delay_out(loop.point_spacing),
            "actuator_time_constant": problem.delay_out(loop.actuator_time_constant),
            "servo_natural_frequency": problem.rate_out(loop.servo_natural_frequency),
            "neutral_gain": loop.neutral_coefficient}


def _delay_argument(args: argparse.Namespace, problem: Problem) -> float:
    if args.delay is not None:
        return problem.delay_in(args.delay)
    if args.params is not None:
        return problem.delay
    raise UsageError("--delay is required")


# --- subcommands -----------------------------------------------------------------------------


def _cmd_crossings(args: argparse.Namespace) -> dict[str, Any]:
    problem = _problem(args)
    if args.max_delay is not None and args.max_delay <= 0:
        raise UsageError("--max-delay must be > 0")
    max_delay = problem.delay_in(args.max_delay) if args.max_delay is not None else 10.0
    records = []
    for c in crossings(problem.loop, max_delay):
        record = {
            "delay": problem.delay_out(c.delay),
            "angular_frequency": problem.rate_out(c.angular_frequency),
            "direction": c.direction,
            "branch": c.branch,
        }
        records.append(problem.with_frequency(record, problem.rate_out(c.angular_frequency)))
    return {"crossings": records, "units": _units(problem)}


def _cmd_roots(args: argparse.Namespace) -> dict[str, Any]:
    problem = _problem(args)
    delay = _delay_argument(args, problem)
    if not delay > 0:
        raise UsageError("--delay must be > 0")
    if args.count < 1:
        raise UsageError("--count must be >= 1")
    loop = _analysed_loop(problem, args, delay)
    report = rightmost_roots(loop, delay, args.count)
    roots = []
    for root in report.roots:
        record = {"real": problem.rate_out(root.real), "imag": problem.rate_out(root.imag)}
        roots.append(problem.with_frequency(record, problem.rate_out(root.imag)))
    return {
        "delay": problem.delay_out(delay),
        "roots": roots,
        "unstable_count": report.unstable_count,
        "stable": report.unstable_count == 0,
        "all_unstable_roots_resolved": report.resolved,
        "neutral_asymptote_real": problem.rate_out(report.neutral_asymptote) if math.isfinite(
            report.neutral_asymptote) else None,
        "compensation": _compensation_record(problem, loop),
        "units": _units(problem),
    }


def _units(problem: Problem) -> dict[str, str]:
    if problem.time_unit_s is None:
        return {"delay": "equation time unit", "real": "1/time unit", "imag": "rad/time unit"}
    return {"delay": "s", "real": "1/s", "imag": "rad/s", "frequency_hz": "Hz"}


def _run_name(args: argparse.Namespace) -> str:
    """The run a figure's title names: the parameter file's stem (the preset), else the options' equation."""
    return Path(args.params).stem if args.params else "eq. (2.6) from options"


def _cmd_chart(args: argparse.Namespace) -> dict[str, Any]:
    from rtds_core.plots import plot_stability_chart, plot_units, run_title

    problem = _problem(args)
    d0, d1, nd = args.delay_range
    if d0 <= 0:
        raise UsageError("--delay-range must start above 0")
    if isinstance(problem.loop, LinearLoop):
        return _linear_chart(problem, args)
    if args.parameter is not None:
        raise UsageError("--parameter is for numerical.* (n-DOF) presets; an msd.* chart is over --mu-star-range")
    equation = problem.single_mode("chart")
    m0, m1, nm = args.mu_star_range
    delays_out = np.linspace(d0, d1, nd)
    delays = np.array([problem.delay_in(d) for d in delays_out])
    mus = np.linspace(m0, m1, nm)
    v_ratio = equation.v / equation.mu_star if equation.mu_star > 0 else BETA_1_POW4
    if _transfer_dynamics(args) is None:
        stable = stability_chart(equation.zeta, equation.kappa, delays, mus, v_ratio).stable
        subject = f"Stability chart, zeta = {equation.zeta:g}, kappa = {equation.kappa:g}"
    else:
        stable = _compensated_chart(problem, args, delays, mus, v_ratio)
        subject = (f"Compensated stability chart (order {args.compensation_order}), "
                   f"zeta = {equation.zeta:g}, kappa = {equation.kappa:g}")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    unit = "s" if problem.time_unit_s is not None else "equation time unit"
    units = plot_units(problem.time_unit_s is not None)
    title = run_title(subject, _run_name(args), problem.delay_out(equation.delay) if args.params else None,
                      units, "theory")
    png = plot_stability_chart(
        delays_out, mus, stable, out / "stability_chart.png", title,
        delay_label=f"delay tau ({units.time})",
        marker=(problem.delay_out(equation.delay), equation.mu_star) if args.params else None,
    )
    # Boundaries: for each mu*, the delay intervals where the loop is stable.
    intervals = []
    for i, mu in enumerate(mus):
        row = stable[i]
        edges = np.flatnonzero(np.diff(row.astype(int)))
        intervals.append({"mu_star": float(mu), "stable_fraction": float(row.mean()),
                          "switch_delays": [float(delays_out[e + 1]) for e in edges]})
    result = {"png": str(png), "grid": [nd, nm], "stable_fraction": float(stable.mean()),
              "delay_unit": unit, "rows": intervals if args.rows else None}
    (out / "stability_chart.json").write_text(json.dumps(result, indent=1))
    return result


MAX_POINTWISE_CHART_POINTS = 4000


def _compensated_chart(problem: Problem, args: argparse.Namespace, delays: np.ndarray, mus: np.ndarray,
                       v_ratio: float) -> np.ndarray:
    """stable[i, j] of the compensated single-mode loop at mu_star[i], delay[j] (``_pointwise_chart``)."""
    if getattr(args, "modes", 1) != 1:
        raise UsageError("a compensated chart supports the single-mode equation (--modes 1)")
    equation = problem.single_mode("chart")
    rows = [SingleModeLoop(equation.zeta, equation.kappa, float(mu), float(mu) * v_ratio) for mu in mus]
    return _pointwise_chart(problem, args, [delays] * len(rows), rows, "compensated chart")


def _pointwise_chart(problem: Problem, args: argparse.Namespace, delays: Sequence[np.ndarray],
                     rows: Sequence[SingleModeLoop | LinearLoop], what: str) -> np.ndarray:
    """stable[i, j] of the loop ``rows[i]`` (with the options' compensation) at ``delays[i][j]`` (its equation
    units): the rightmost roots at every grid point (no closed form; ~10-100 ms a point), with a progress bar on
    stderr."""
    from tqdm import tqdm

    if delays[0].size * len(rows) > MAX_POINTWISE_CHART_POINTS:
        raise UsageError(f"a {what} computes roots point by point: use at most {MAX_POINTWISE_CHART_POINTS} grid "
                         "points (e.g. --delay-range A:B:60 and 60 rows)")
    stable = np.zeros((len(rows), delays[0].size), dtype=bool)
    with tqdm(total=stable.size, desc=what, unit="point", file=sys.stderr) as bar:
        for i, base in enumerate(rows):
            for j, delay in enumerate(delays[i]):
                try:
                    loop = _analysed_loop(problem, args, float(delay), base)
                    stable[i, j] = rightmost_roots(loop, float(delay), 1).unstable_count == 0
                except ValueError:  # neutral gain >= 1 without a lag: not strongly stable
                    stable[i, j] = False
                bar.update(1)
    return stable


def _linear_chart(problem: Problem, args: argparse.Namespace) -> dict[str, Any]:
    """``chart`` of an n-DOF preset over (delay, ``--parameter``): a scalar of the preset set to each value of
    ``--parameter-range``, or a numerical.* matrix scaled by it (dimensionless); stability point by point."""
    from rtds_core.plots import plot_stability_chart, plot_units, run_title

    name = args.parameter
    if name is None or args.parameter_range is None:
        raise UsageError("chart of a numerical.* preset needs --parameter NAME (a number of the preset, e.g. "
                         "beam.thickness_m, or a numerical.* matrix, scaled) and --parameter-range START:STOP:COUNT")
    flat = read_ros_parameter_file(args.params)
    if name not in flat or isinstance(flat[name], bool) or not isinstance(flat[name], (int, float, list)):
        raise UsageError(f"--parameter {name}: not a number or a matrix of {args.params}")
    if name in ("numerical.interface_dof", "numerical.load_vector"):
        raise UsageError(f"--parameter {name}: the loop's stability does not depend on it continuously")
    scaled = isinstance(flat[name], list)
    p0, p1, count = args.parameter_range
    values = np.linspace(p0, p1, count)
    rows = []
    for value in values:
        changed = dict(flat)
        changed[name] = [float(v) * value for v in flat[name]] if scaled else float(value)
        try:
            params = experiment_from_mapping(changed, source=f"{args.params} with {name} = {value:g}")
        except ParameterError as error:
            raise UsageError(str(error)) from None
        assert isinstance(params, LinearExperiment)
        rows.append(LinearLoop.from_experiment(params.model, params.beam, _physical_tip(args, params.beam)))
    d0, d1, nd = args.delay_range
    delays_out = np.linspace(d0, d1, nd)
    # each row in its own equation units (a beam parameter changes omega_0)
    stable = _pointwise_chart(problem, args, [delays_out / loop.time_unit_s for loop in rows], rows, "n-DOF chart")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    units = plot_units(True)
    matrix = {"numerical.mass_matrix_kg": "M", "numerical.damping_matrix_n_s_per_m": "C",
              "numerical.stiffness_matrix_n_per_m": "K"}.get(name, name)
    label = f"scale of {matrix} (dimensionless)" if scaled else _parameter_label(name)
    preset_value = 1.0 if scaled else float(flat[name])
    compensated = f", order-{args.compensation_order} prediction" if args.compensation_order is not None else ""
    title = run_title(f"Stability chart of the {rows[0].size}-DOF model{compensated}", _run_name(args),
                      problem.delay_out(problem.delay), units, "theory")
    png = plot_stability_chart(delays_out, values, stable, out / "stability_chart.png", title,
                               delay_label=f"delay tau ({units.time})", marker=(problem.delay_out(problem.delay),
                                                                               preset_value), value_label=label)
    intervals = []
    for i, value in enumerate(values):
        edges = np.flatnonzero(np.diff(stable[i].astype(int)))
        intervals.append({"value": float(value), "stable_fraction": float(stable[i].mean()),
                          "switch_delays": [float(delays_out[e + 1]) for e in edges]})
    result = {"png": str(png), "grid": [nd, count], "parameter": name, "parameter_scaled": scaled,
              "stable_fraction": float(stable.mean()), "delay_unit": "s", "rows": intervals if args.rows else None}
    (out / "stability_chart.json").write_text(json.dumps(result, indent=1))
    return result


def _parameter_label(name: str) -> str:
    """An axis label for a preset parameter, its unit from its name's suffix (``beam.thickness_m``: m)."""
    for suffix, unit in (("_n_s_per_m", "N s/m"), ("_n_per_m", "N/m"), ("_kg_per_m3", "kg/m^3"), ("_pa", "Pa"),
                         ("_kg", "kg"), ("_hz", "Hz"), ("_s", "s"), ("_m", "m")):
        if name.endswith(suffix):
            return f"{name} ({unit})"
    return f"{name} (dimensionless)"


def _cmd_response(args: argparse.Namespace) -> dict[str, Any]:
    from rtds_core.parameters import TIP_VALUE_1
    from rtds_core.plots import plot_amplitude_response, plot_units, run_title

    problem = _problem(args)
    if isinstance(problem.loop, LinearLoop):
        return _linear_response(problem, problem.loop, args)
    equation = problem.single_mode("response")
    loop = problem.loop
    if not isinstance(loop, SingleModeLoop):
        raise UsageError("response supports the single-mode equation (--modes 1)")
    if args.omega_range:
        omega_out = np.linspace(*args.omega_range)
    else:
        omega_out = problem.rate_out(1.0) * np.linspace(0.5 * loop.kappa, 1.5 * loop.kappa, 400)
    omega = omega_out / problem.rate_out(1.0)
    delays_out = args.delays if args.delays else [problem.delay_out(equation.delay)]
    alpha = equation.alpha_star if args.alpha_star is None else args.alpha_star
    units = plot_units(problem.time_unit_s is not None)
    length = TIP_VALUE_1 * units.length_per_unit if units.si else 1.0  # plotted: the tip u = u_1(1) q in mm
    curves = []
    series = []
    for delay_out in delays_out:
        delay = problem.delay_in(delay_out)
        stable = rightmost_roots(loop, delay, 1).unstable_count == 0
        exact = exact_steady_response(loop, alpha, omega, delay).amplitude
        ms = multiple_scales_response(loop, alpha, omega, delay).amplitude
        tag = f"delay {delay_out:g} {units.time}" + ("" if stable else " (UNSTABLE: no steady state)")
        curves.append((f"exact, {tag}", length * exact, "-"))
        curves.append((f"multiple scales, {tag}", length * ms, "--"))
        series.append({"delay": delay_out, "stable": stable, "exact_amplitude": exact.tolist(),
                       "multiple_scales_amplitude": ms.tolist()})
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    x_label = (f"forcing frequency ({units.frequency})" if units.si
               else f"forcing angular frequency omega ({units.angular_frequency})")
    name = f"u ({units.length})" if units.si else f"q ({units.length})"
    png = plot_amplitude_response(omega_out / (2 * math.pi) if units.si else omega_out, curves,
                                  out / "amplitude_response.png",
                                  run_title(f"Amplitude response of {name.split()[0]} (exact linear vs corrected "
                                            "multiple scales)", _run_name(args), None, units, "theory"),
                                  x_label, f"amplitude of {name}")
    result = {"png": str(png), "angular_frequency": omega_out.tolist(), "series": series,
              "amplitude_unit": "m (modal coordinate q; tip = u_1(1) q)" if problem.time_unit_s else "q units"}
    (out / "amplitude_response.json").write_text(json.dumps(result))
    return result


#: line styles of the non-interface DOFs in an n-DOF response figure (the JSON has every DOF)
LINEAR_RESPONSE_STYLES = (":", "--", "-.")


def _linear_response(problem: Problem, loop: LinearLoop, args: argparse.Namespace) -> dict[str, Any]:
    """``response`` of an n-DOF preset: the steady amplitude of every DOF under the preset's forcing amplitude
    (``forced_response_m``), per delay, over the forcing frequency (Hz); PNG (every DOF, the interface bold) + JSON."""
    from rtds_core.plots import plot_amplitude_response, plot_units, run_title

    if args.alpha_star is not None:
        raise UsageError("--alpha-star is the equation's amplitude: an n-DOF preset's is forcing.amplitude_n")
    loaded = load_experiment(args.params)
    assert isinstance(loaded, LinearExperiment)
    amplitude_n = loaded.forcing_amplitude_n
    if args.omega_range:
        omega_out = np.linspace(*args.omega_range)
    else:
        top = float(np.max(loop.feature_frequencies(), initial=1.0)) / loop.time_unit_s
        omega_out = np.linspace(0.02 * top, 1.3 * top, 600)
    if np.any(omega_out <= 0):
        raise UsageError("--omega-range must be > 0 (rad/s)")
    frequency_hz = omega_out / (2.0 * math.pi)
    delays_out = args.delays if args.delays else [problem.delay_out(problem.delay)]
    units = plot_units(True)
    curves: list[tuple[str, np.ndarray, str]] = []
    series = []
    for delay_out in delays_out:
        if not delay_out > 0:
            raise UsageError("--delays must be > 0")
        stable = rightmost_roots(loop, problem.delay_in(delay_out), 1).unstable_count == 0
        amplitudes = np.abs(np.array([forced_response_m(loop, float(f), delay_out, amplitude_n)
                                      for f in frequency_hz]))  # (frequencies, n), m
        tag = f"delay {delay_out * 1e3:g} ms" + ("" if stable else " (UNSTABLE: no steady state)")
        others = iter(LINEAR_RESPONSE_STYLES)
        for dof in range(loop.size):  # the interface solid; up to len(LINEAR_RESPONSE_STYLES) others, each its style
            interface = dof == loop.interface
            style = "-" if interface else next(others, None)
            if style is not None:
                name = f"DOF {dof}" + (" (interface)" if interface else "")
                curves.append((f"{name}, {tag}", 1e3 * amplitudes[:, dof], style))
        series.append({"delay": delay_out, "stable": stable,
                       "amplitude_m": {str(dof): amplitudes[:, dof].tolist() for dof in range(loop.size)}})
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    png = plot_amplitude_response(frequency_hz, curves, out / "amplitude_response.png",
                                  run_title(f"Steady amplitudes, {loop.size}-DOF numerical substructure",
                                            _run_name(args), None, units, "theory"),
                                  f"forcing frequency ({units.frequency})", "amplitude (mm)")
    result = {"png": str(png), "frequency_hz": frequency_hz.tolist(), "series": series,
              "interface_dof": loop.interface, "amplitude_unit": "m (every DOF of the numerical substructure)"}
    (out / "amplitude_response.json").write_text(json.dumps(result))
    return result


def _cmd_report(args: argparse.Namespace) -> dict[str, Any]:
    from rtds_core.report import write_stability_report

    problem = _problem(args)
    if args.delays and min(args.delays) <= 0:
        raise UsageError("--delays must be > 0")
    if args.max_delay is not None and args.max_delay <= 0:
        raise UsageError("--max-delay must be > 0")
    summary: dict[str, Any] = write_stability_report(
        problem.single_mode("report"), problem.time_unit_s, args.out, source=str(args.params) if args.params else "",
        delays=args.delays,
        max_delay=args.max_delay)
    return summary


# --- entry point -----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROGRAM, description=__doc__.splitlines()[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("crossings", help="critical delays where roots cross the imaginary axis")
    _add_loop_options(p)
    p.add_argument("--max-delay", type=_finite, help="largest delay to list (default 10 equation time units)")
    p.set_defaults(handler=_cmd_crossings)

    p = sub.add_parser("roots", help="rightmost characteristic roots at one delay")
    _add_loop_options(p)
    p.add_argument("--delay", type=_finite, help="delay (equation units, or s with a physical --params)")
    p.add_argument("--count", type=int, default=6, help="number of roots (Im >= 0) to print")
    _add_compensation_options(p)
    p.set_defaults(handler=_cmd_roots)

    p = sub.add_parser("chart", help="stability chart over a (delay, mu*) grid, PNG + JSON")
    _add_loop_options(p)
    p.add_argument("--delay-range", type=parse_range, default=(0.01, 3.0, 500), help="START:STOP:COUNT")
    p.add_argument("--mu-star-range", type=parse_range, default=(0.0, 0.99, 500), help="START:STOP:COUNT")
    p.add_argument("--parameter", help="numerical.* preset: the chart's other axis, a number of the preset (e.g. "
                   "beam.thickness_m) or a numerical.* matrix (then scaled by --parameter-range)")
    p.add_argument("--parameter-range", type=parse_range, help="START:STOP:COUNT of --parameter")
    p.add_argument("--rows", action="store_true", help="include the switch delays of every mu* row in the JSON")
    _add_compensation_options(p)
    p.add_argument("--out", type=Path, default=Path("out/theory"), help="output folder")
    p.set_defaults(handler=_cmd_chart)

    p = sub.add_parser("response", help="amplitude response (exact and multiple scales), PNG + JSON")
    _add_loop_options(p)
    p.add_argument("--alpha-star", type=_finite, help="forcing amplitude alpha* (default from --params, else 1)")
    p.add_argument("--omega-range", type=parse_range, help="START:STOP:COUNT of forcing angular frequency")
    p.add_argument("--delays", type=_finite, nargs="+", help="delays to plot (default: the preset's)")
    p.add_argument("--out", type=Path, default=Path("out/theory"), help="output folder")
    p.set_defaults(handler=_cmd_response)

    p = sub.add_parser("report", help="the full stability report for a preset: Markdown + PNG + JSON")
    p.add_argument("--params", type=Path, required=True, help="ROS 2 parameter YAML (preset)")
    p.add_argument("--delays", type=_finite, nargs="+", help="delays to analyse and simulate besides the preset's")
    p.add_argument("--max-delay", type=_finite, help="delay range of crossings, sweep and chart")
    p.add_argument("--out", type=Path, default=Path("out/report"), help="output folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_cmd_report)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if args.command == "response" and args.alpha_star is None and args.params is None:
            args.alpha_star = 1.0
        result = args.handler(args)
    except (UsageError, ParameterError, ValueError) as error:
        message = str(error).splitlines()[0] if str(error) else type(error).__name__
        print(f"{PROGRAM}: error: {message}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        _print_human(args.command, result)
    return 0


def _print_human(command: str, result: dict[str, Any]) -> None:
    if command == "crossings":
        for c in result["crossings"]:
            extra = f"  ({c['frequency_hz']:.4f} Hz)" if "frequency_hz" in c else ""
            print(f"delay {c['delay']:.6g}  psi {c['angular_frequency']:.6g}{extra}  {c['direction']}")
    elif command == "roots":
        print(f"delay {result['delay']:.6g}: {result['unstable_count']} roots in the right half-plane")
        if not result["all_unstable_roots_resolved"]:
            print("  (counted by the argument principle: the collocation does not resolve every right-half-plane "
                  "root of this loop, so the list may miss some of high frequency)")
        for r in result["roots"]:
            print(f"  {r['real']:+.10f} {r['imag']:+.10f}i")
    else:
        for key in ("png", "report", "summary"):
            if key in result:
                print(f"{key}: {result[key]}")


if __name__ == "__main__":
    sys.exit(main())
