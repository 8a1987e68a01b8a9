"""The discrete closed loop: convergence to the continuous neutral DDE, compiled kernel == stepper loop."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from rtds_core.closed_loop import (
    LoopComponents,
    LoopTrajectory,
    loop_from_equation,
    loop_from_experiment,
    run_closed_loop,
    run_single_mode_loop_compiled,
)
from rtds_core.parameters import TIP_VALUE_1, EquationParameters
from rtds_core.steppers import DelayLine, MsdStepper, SingleModeBeamStepper

FloatArray = npt.NDArray[np.float64]
FIELDS = (
    "time_s",
    "displacement_m",
    "velocity_m_per_s",
    "acceleration_m_per_s2",
    "delayed_displacement_m",
    "delayed_velocity_m_per_s",
    "delayed_acceleration_m_per_s2",
    "force_n",
)


def paper_parameters(delay: float) -> EquationParameters:
    """Section 5 of the paper: zeta = 0.003, kappa = 5.4, mu* = 0.6, alpha* = 1, omega = 5."""
    return EquationParameters(zeta=0.003, kappa=5.4, mu_star=0.6, alpha_star=1.0, omega=5.0, delay=delay)


def _max_relative_difference(a: LoopTrajectory, b: LoopTrajectory) -> float:
    worst = 0.0
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape
        scale = max(float(np.max(np.abs(x))), 1e-300)
        worst = max(worst, float(np.max(np.abs(x - y))) / scale)
    return worst


# --- convergence to the continuous neutral DDE ----------------------------------------------------


@pytest.mark.parametrize("delay", [0.2, 0.9])
def test_loop_converges_to_the_neutral_dde_at_second_order(delay: float) -> None:
    """Sampled loop (fractional tau / h = n + 1/2) vs the method-of-steps DDE solution on [0, 12 tau].

    Displacement and velocity: O(h^2) in the max norm. Acceleration: O(h^2) away from the breakpoints
    t = j tau, but O(h) in the few samples next to them: q''' jumps at t = 0 (rest history, sin forcing)
    and the neutral term carries the kink on to t = j tau, where the delayed samples' quintic Hermite
    interpolant straddles it.
    """
    dde = pytest.importorskip("rtds_core.dde")
    from rtds_core.characteristic import SingleModeLoop

    params = paper_parameters(delay)
    loop = SingleModeLoop(params.zeta, params.kappa, params.mu_star)
    duration = 12.0 * delay
    refine = 2  # DDE grid: tau / ((2 n + 1) refine), so every loop sample is a DDE grid point
    errors, steps = [], []
    for n in (40, 80, 160, 320):
        h = delay / (n + 0.5)
        m = (2 * n + 1) * refine
        reference = dde.simulate_neutral_dde(
            loop, delay, params.alpha_star, params.omega, duration, max_step=delay / m * (1.0 + 1e-13)
        )
        assert reference.step == pytest.approx(delay / m, rel=1e-14)
        sample_count = round(duration / h)
        parts = loop_from_equation(params, h)
        assert not parts.delay_line.on_grid
        trajectory = run_closed_loop(parts.msd, parts.delay_line, parts.beam, sample_count)
        index = np.arange(sample_count + 1) * 2 * refine
        np.testing.assert_allclose(trajectory.time_s, reference.time[index], rtol=0, atol=1e-12)
        t = trajectory.time_s
        breakpoint_index = np.round(t / delay)
        away = np.abs(t - breakpoint_index * delay) > (breakpoint_index + 1) * h
        row = []
        for name, exact in (
            ("displacement_m", reference.displacement),
            ("velocity_m_per_s", reference.velocity),
            ("acceleration_m_per_s2", reference.acceleration),
        ):
            error = np.abs(getattr(trajectory, name) - exact[index]) / np.max(np.abs(exact))
            row.append(float(np.max(error)))
            if name == "acceleration_m_per_s2":
                row.append(float(np.max(error[away])))
        errors.append(row)
        steps.append(h)
    orders = np.diff(np.log(np.array(errors)), axis=0).T / np.diff(np.log(steps))
    displacement, velocity, acceleration, acceleration_away = orders
    assert np.all(np.abs(displacement - 2.0) < 0.05), orders
    assert np.all(np.abs(velocity - 2.0) < 0.05), orders
    assert np.all(np.abs(acceleration_away[1:] - 2.0) < 0.05), orders
    assert np.all(acceleration > 0.95), orders
    finest = errors[-1]
    assert finest[0] < (5e-7 if delay == 0.2 else 5e-4), finest


# --- compiled kernel == stepper loop --------------------------------------------------------------


@pytest.mark.parametrize("delay", [0.0012, 0.0157, 0.2037, 0.9, 0.9004321])
def test_compiled_kernel_equals_the_stepper_loop(delay: float) -> None:
    parts = loop_from_equation(paper_parameters(delay), 1e-3)
    sample_count = 20000
    reference = run_closed_loop(parts.msd, parts.delay_line, parts.beam, sample_count)
    assert isinstance(parts.beam, SingleModeBeamStepper)
    compiled = run_single_mode_loop_compiled(parts.msd, parts.delay_line, parts.beam, sample_count)
    assert np.all(np.isfinite(reference.displacement_m))
    assert np.max(np.abs(reference.displacement_m)) > 1e-2
    assert _max_relative_difference(reference, compiled) <= 1e-12


def test_compiled_kernel_equals_the_stepper_loop_in_si_units_with_damping() -> None:
    params = paper_parameters(0.2037).to_experiment()
    parts = loop_from_experiment(params, 1e-3)
    beam = SingleModeBeamStepper(params.beam.tip_mass_kg, params.beam.tip_stiffness_n_per_m, 0.02)
    reference = run_closed_loop(parts.msd, parts.delay_line, beam, 20000)
    compiled = run_single_mode_loop_compiled(parts.msd, parts.delay_line, beam, 20000)
    assert _max_relative_difference(reference, compiled) <= 1e-12


# --- the loop's definition ------------------------------------------------------------------------


def test_loop_is_eq_2_6_sample_by_sample() -> None:
    """The recorded arrays satisfy the loop's defining relations at every sample."""
    params = paper_parameters(0.2037)
    parts = loop_from_equation(params, 1e-3)
    tr = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 3000)
    t = tr.time_s
    # Beam: F = mu* a(t - tau) + v x(t - tau), from the delayed command.
    np.testing.assert_allclose(
        tr.force_n,
        params.mu_star * tr.delayed_acceleration_m_per_s2 + params.v * tr.delayed_displacement_m,
        rtol=0,
        atol=1e-13,
    )
    # MSD: a = alpha* sin(omega t) - F - 2 zeta v - kappa^2 x.
    np.testing.assert_allclose(
        tr.acceleration_m_per_s2,
        params.alpha_star * np.sin(params.omega * t)
        - tr.force_n
        - 2 * params.zeta * tr.velocity_m_per_s
        - params.kappa**2 * tr.displacement_m,
        rtol=0,
        atol=1e-12,
    )
    # Rest history: nothing reaches the beam before t = tau.
    before = t < params.delay
    assert np.all(tr.force_n[before] == 0.0)
    assert np.all(tr.delayed_displacement_m[before] == 0.0)
    assert tr.displacement_m[0] == 0.0 and tr.acceleration_m_per_s2[0] == 0.0


def test_on_grid_delay_reads_the_stored_commands() -> None:
    parts = loop_from_equation(paper_parameters(0.2), 1e-3)  # 200 samples exactly
    assert parts.delay_line.on_grid and parts.delay_line.whole_samples == 200
    tr = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 1000)
    assert np.array_equal(tr.delayed_displacement_m[200:], tr.displacement_m[:-200])
    assert np.array_equal(tr.delayed_acceleration_m_per_s2[200:], tr.acceleration_m_per_s2[:-200])


def test_node_graph_style_stepping_reproduces_the_reference() -> None:
    """What the ROS nodes do: beam asks delayed(t) by time stamp, MSD advances, delay line stores."""
    parts = loop_from_equation(paper_parameters(0.9004321), 1e-3)
    reference = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 2000)
    msd = MsdStepper(1.0, 2 * 0.003, 5.4**2, 1.0, 5.0 / (2 * math.pi), 1e-3)
    line = DelayLine(0.9004321, 1e-3)
    beam = SingleModeBeamStepper(0.6, paper_parameters(0.9).v)
    command = msd.start(0.0)
    line.push(command)
    displacement = [command.displacement_m]
    for k in range(1, 2001):
        tip = line.delayed(k * 1e-3)
        command = msd.advance(beam.step(tip.displacement_m, tip.velocity_m_per_s, tip.acceleration_m_per_s2))
        line.push(command)
        displacement.append(command.displacement_m)
    assert np.array_equal(np.array(displacement), reference.displacement_m)


def test_repeated_runs_are_identical() -> None:
    parts = loop_from_equation(paper_parameters(0.2037), 1e-3)
    first = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 500)
    second = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 500)
    assert _max_relative_difference(first, second) == 0.0


def test_si_loop_is_the_equation_loop_rescaled() -> None:
    """x_SI(t) = u_1(1) q(omega_0 t): the physical and the nondimensional builders describe one loop."""
    equation = paper_parameters(0.2037)
    experiment = equation.to_experiment()
    omega0 = experiment.beam.reference_angular_frequency_rad_per_s
    h = 1e-3
    si = loop_from_experiment(experiment, h)
    nd = loop_from_equation(equation, h * omega0)
    assert si.delay_line.delay_samples == pytest.approx(nd.delay_line.delay_samples, rel=1e-12)
    a = run_closed_loop(si.msd, si.delay_line, si.beam, 5000)
    b = run_closed_loop(nd.msd, nd.delay_line, nd.beam, 5000)
    scale = TIP_VALUE_1 * np.max(np.abs(b.displacement_m))
    assert np.max(np.abs(a.displacement_m - TIP_VALUE_1 * b.displacement_m)) < 1e-9 * scale
    force_scale = experiment.msd_mass_kg * omega0**2 * TIP_VALUE_1
    np.testing.assert_allclose(a.force_n, force_scale * b.force_n, rtol=0, atol=1e-9 * np.max(np.abs(a.force_n)))


def test_fe_beam_loop_runs() -> None:
    pytest.importorskip("rtds_core.fe_beam")
    experiment = paper_parameters(0.2037).to_experiment()
    parts = loop_from_experiment(experiment, 1e-3, beam="fe", fe_element_count=4)
    tr = run_closed_loop(parts.msd, parts.delay_line, parts.beam, 400)
    assert np.all(np.isfinite(tr.force_n))
    assert np.any(tr.force_n != 0.0)
    assert getattr(parts.beam, "time_s", 400e-3) == pytest.approx(400e-3)
    with pytest.raises(TypeError, match="SingleModeBeamStepper"):
        run_single_mode_loop_compiled(parts.msd, parts.delay_line, parts.beam, 10)  # type: ignore[arg-type]


def test_builders_and_loops_reject_bad_input() -> None:
    with pytest.raises(ValueError, match="delay"):
        loop_from_equation(paper_parameters(0.0), 1e-3)
    with pytest.raises(ValueError, match="delay"):
        loop_from_equation(paper_parameters(5e-4), 1e-3)
    experiment = paper_parameters(0.2).to_experiment()
    with pytest.raises(ValueError, match="beam"):
        loop_from_experiment(experiment, 1e-3, beam="modal")  # type: ignore[arg-type]
    parts: LoopComponents = loop_from_equation(paper_parameters(0.2), 1e-3)
    with pytest.raises(ValueError, match="shorter than one sample"):
        run_closed_loop(parts.msd, DelayLine(5e-4, 1e-3), parts.beam, 10)
    with pytest.raises(ValueError, match="sample periods differ"):
        run_closed_loop(parts.msd, DelayLine(0.2, 2e-3), parts.beam, 10)
    with pytest.raises(ValueError, match="sample_count"):
        run_closed_loop(parts.msd, parts.delay_line, parts.beam, -1)
