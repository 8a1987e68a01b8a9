"""Independent checks of the per-sample components: MSD discretisation, delay line, single-mode beam."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

from rtds_core.steppers import (
    BeamStepper,
    Command,
    DelayLine,
    MsdStepper,
    SingleModeBeamStepper,
)

FloatArray = npt.NDArray[np.floating[Any]]


# --- closed-form response of M x'' + C x' + K x = g(t) -------------------------------------------


def _homogeneous(
    mass: float, damping: float, stiffness: float, x0: float, v0: float, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x_h with x_h(0) = x0, x_h'(0) = v0 from the two (distinct) characteristic roots."""
    disc = complex(damping * damping - 4.0 * mass * stiffness)
    s1 = (-damping + np.sqrt(disc)) / (2.0 * mass)
    s2 = (-damping - np.sqrt(disc)) / (2.0 * mass)
    c1 = (v0 - s2 * x0) / (s1 - s2)
    c2 = x0 - c1
    e1, e2 = np.exp(s1 * t), np.exp(s2 * t)
    x = c1 * e1 + c2 * e2
    v = c1 * s1 * e1 + c2 * s2 * e2
    a = c1 * s1 * s1 * e1 + c2 * s2 * s2 * e2
    return x.real, v.real, a.real


def _harmonic(
    mass: float, damping: float, stiffness: float, amplitude: complex, omega: float, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Particular response to Re(amplitude exp(i omega t)) (complex amplitude picks sin or cos)."""
    gain = amplitude / (stiffness - mass * omega * omega + 1j * damping * omega)
    e = gain * np.exp(1j * omega * t)
    return e.real, (1j * omega * e).real, (-(omega**2) * e).real


def _response(
    mass: float,
    damping: float,
    stiffness: float,
    t: FloatArray,
    *,
    x0: float = 0.0,
    v0: float = 0.0,
    sine_amplitude: float = 0.0,
    sine_omega: float = 0.0,
    ramp: tuple[float, float] = (0.0, 0.0),
    cosine_force: tuple[float, float] = (0.0, 0.0),
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Exact response to A sin(w t) - (F0 + F1 t) - B cos(w2 t) from (x0, v0)."""
    f0, f1 = ramp
    b, w2 = cosine_force

    def particular(times: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        # A sin(w t) = Re(-i A exp(i w t)); the ramp's particular solution is -(F0 + F1 t)/K + C F1/K^2.
        sine = _harmonic(mass, damping, stiffness, -1j * sine_amplitude, sine_omega, times)
        cosine = _harmonic(mass, damping, stiffness, -b, w2, times)
        ramp_x = -(f0 + f1 * times) / stiffness + damping * f1 / stiffness**2
        ramp_v = np.full_like(times, -f1 / stiffness)
        return sine[0] + cosine[0] + ramp_x, sine[1] + cosine[1] + ramp_v, sine[2] + cosine[2]

    xp, vp, ap = particular(t)
    xp0, vp0, _ = particular(np.zeros(1))
    xh, vh, ah = _homogeneous(mass, damping, stiffness, x0 - float(xp0[0]), v0 - float(vp0[0]), t)
    return xp + xh, vp + vh, ap + ah


def _run_msd(stepper: MsdStepper, forces: FloatArray, x0: float = 0.0, v0: float = 0.0) -> FloatArray:
    """Commands (rows: t, x, v, a) for the force samples F_0 .. F_N."""
    out = np.empty((forces.size, 4))
    out[0] = stepper.start(float(forces[0]), x0, v0)
    for k in range(1, forces.size):
        out[k] = stepper.advance(float(forces[k]))
    return out


def _relative_error(numeric: FloatArray, exact: FloatArray) -> float:
    return float(np.max(np.abs(numeric - exact)) / np.max(np.abs(exact)))


# --- MsdStepper -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mass", "damping", "stiffness"),
    [(2.0, 0.8, 300.0), (1.0, 2.0 * 0.003 * 5.4, 5.4**2), (0.5, 40.0, 200.0)],  # light, paper, overdamped
)
def test_msd_free_response_is_exact(mass: float, damping: float, stiffness: float) -> None:
    h, n = 1e-3, 5000
    stepper = MsdStepper(mass, damping, stiffness, 0.0, 0.0, h)
    commands = _run_msd(stepper, np.zeros(n + 1), x0=0.03, v0=-0.4)
    t = np.arange(n + 1) * h
    x, v, a = _response(mass, damping, stiffness, t, x0=0.03, v0=-0.4)
    assert np.array_equal(commands[:, 0], t)
    assert _relative_error(commands[:, 1], x) < 1e-12
    assert _relative_error(commands[:, 2], v) < 1e-12
    assert _relative_error(commands[:, 3], a) < 1e-12


@pytest.mark.parametrize("frequency_hz", [1.7, 12.0, 0.0])
def test_msd_forced_response_from_rest_is_exact(frequency_hz: float) -> None:
    mass, damping, stiffness, amplitude, h, n = 2.0, 0.8, 300.0, 5.0, 1e-3, 5000
    stepper = MsdStepper(mass, damping, stiffness, amplitude, frequency_hz, h)
    commands = _run_msd(stepper, np.zeros(n + 1))
    t = np.arange(n + 1) * h
    omega = 2.0 * math.pi * frequency_hz
    x, v, a = _response(mass, damping, stiffness, t, sine_amplitude=amplitude, sine_omega=omega)
    if frequency_hz == 0.0:
        assert np.all(commands[:, 1:] == 0.0)
        return
    assert _relative_error(commands[:, 1], x) < 1e-12
    assert _relative_error(commands[:, 2], v) < 1e-12
    assert _relative_error(commands[:, 3], a) < 1e-12


def test_msd_resonant_undamped_forcing_is_exact() -> None:
    """zeta = 0 at resonance: secular growth x = A/(2 M w) (sin(w t)/w - t cos(w t))."""
    mass, stiffness, amplitude, h, n = 1.5, 60.0, 2.0, 2e-3, 4000
    omega = math.sqrt(stiffness / mass)
    stepper = MsdStepper(mass, 0.0, stiffness, amplitude, omega / (2.0 * math.pi), h)
    commands = _run_msd(stepper, np.zeros(n + 1))
    t = np.arange(n + 1) * h
    x = amplitude / (2.0 * mass * omega) * (np.sin(omega * t) / omega - t * np.cos(omega * t))
    assert _relative_error(commands[:, 1], x) < 1e-12


def test_msd_is_exact_for_a_force_linear_in_time() -> None:
    mass, damping, stiffness, amplitude, frequency, h, n = 2.0, 0.8, 300.0, 5.0, 1.7, 1e-3, 5000
    f0, f1 = 3.0, -2.5
    t = np.arange(n + 1) * h
    stepper = MsdStepper(mass, damping, stiffness, amplitude, frequency, h)
    commands = _run_msd(stepper, f0 + f1 * t, x0=0.01, v0=0.2)
    x, v, a = _response(
        mass,
        damping,
        stiffness,
        t,
        x0=0.01,
        v0=0.2,
        sine_amplitude=amplitude,
        sine_omega=2.0 * math.pi * frequency,
        ramp=(f0, f1),
    )
    assert _relative_error(commands[:, 1], x) < 1e-12
    assert _relative_error(commands[:, 2], v) < 1e-12
    assert _relative_error(commands[:, 3], a) < 1e-12


def test_msd_first_order_hold_is_second_order_for_a_smooth_force() -> None:
    mass, damping, stiffness, duration = 2.0, 0.8, 300.0, 4.0
    force_amplitude, force_omega = 7.0, 31.0
    errors, steps = [], []
    for h in (4e-3, 2e-3, 1e-3, 5e-4):
        n = round(duration / h)
        t = np.arange(n + 1) * h
        stepper = MsdStepper(mass, damping, stiffness, 0.0, 0.0, h)
        commands = _run_msd(stepper, force_amplitude * np.cos(force_omega * t))
        x, v, _ = _response(mass, damping, stiffness, t, cosine_force=(force_amplitude, force_omega))
        errors.append(max(_relative_error(commands[:, 1], x), _relative_error(commands[:, 2], v)))
        steps.append(h)
    orders = np.diff(np.log(errors)) / np.diff(np.log(steps))
    assert np.all(np.abs(orders - 2.0) < 0.05), orders
    assert errors[-1] < 5e-5  # 2.0e-5 measured at h = 0.5 ms (force period 0.2 s)


@pytest.mark.parametrize(
    ("arguments", "name"),
    [
        ((0.0, 1.0, 1.0, 1.0, 1.0, 1e-3), "mass_kg"),
        ((1.0, -1.0, 1.0, 1.0, 1.0, 1e-3), "damping_n_s_per_m"),
        ((1.0, 1.0, 0.0, 1.0, 1.0, 1e-3), "stiffness_n_per_m"),
        ((1.0, 1.0, 1.0, math.nan, 1.0, 1e-3), "forcing_amplitude_n"),
        ((1.0, 1.0, 1.0, 1.0, math.inf, 1e-3), "forcing_frequency_hz"),
        ((1.0, 1.0, 1.0, 1.0, 1.0, 0.0), "sample_period_s"),
    ],
)
def test_msd_rejects_bad_parameters(arguments: tuple[float, ...], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        MsdStepper(*arguments)


def test_msd_advance_before_start_raises() -> None:
    with pytest.raises(RuntimeError, match="start"):
        MsdStepper(1.0, 0.1, 1.0, 0.0, 0.0, 1e-3).advance(0.0)


def test_msd_coefficients_are_read_only() -> None:
    stepper = MsdStepper(1.0, 0.1, 1.0, 0.0, 0.0, 1e-3)
    with pytest.raises(ValueError, match="read-only"):
        stepper.coefficients[0] = 0.0


# --- DelayLine ------------------------------------------------------------------------------------


def _quintic(coefficients: FloatArray, t: FloatArray | float) -> tuple[FloatArray, FloatArray, FloatArray]:
    p = np.polynomial.Polynomial(coefficients)
    return p(t), p.deriv(1)(t), p.deriv(2)(t)


def _filled_line(delay: float, h: float, count: int, coefficients: FloatArray, extra: int = 0) -> DelayLine:
    line = DelayLine(delay, h, extra_history_samples=extra)
    t = np.arange(count) * h
    x, v, a = _quintic(coefficients, t)
    for k in range(count):
        line.push(Command(k * h, float(x[k]), float(v[k]), float(a[k])))
    return line


@pytest.mark.parametrize("delay_in_samples", [1.37, 2.5, 1.0001, 5.9999, 17.81])
def test_delay_line_is_exact_on_quintics_for_fractional_delays(delay_in_samples: float) -> None:
    h = 1e-3
    rng = np.random.default_rng(7)
    coefficients = rng.normal(size=6) * np.array([1.0, 30.0, 300.0, 3e3, 3e4, 3e5])
    delay = delay_in_samples * h
    count = 60
    line = _filled_line(delay, h, count, coefficients, extra=count)
    assert not line.on_grid
    times = np.arange(math.ceil(delay_in_samples) + 1, count) * h
    x, v, a = _quintic(coefficients, times - delay)
    got = np.array([line.delayed_at(k)[1:] for k in range(math.ceil(delay_in_samples) + 1, count)])
    scale = np.max(np.abs([x, v, a]), axis=1)
    assert np.max(np.abs(got[:, 0] - x)) < 1e-12 * scale[0]
    assert np.max(np.abs(got[:, 1] - v)) < 1e-12 * scale[1]
    assert np.max(np.abs(got[:, 2] - a)) < 1e-12 * scale[2]
    # Off-grid query times (any fraction) through delayed(time_s).
    query = (np.arange(30, 59) + 0.3141) * h
    x, v, a = _quintic(coefficients, query - delay)
    got = np.array([line.delayed(float(t))[1:] for t in query])
    assert np.max(np.abs(got[:, 0] - x)) < 1e-12 * scale[0]
    assert np.max(np.abs(got[:, 1] - v)) < 1e-12 * scale[1]
    assert np.max(np.abs(got[:, 2] - a)) < 1e-12 * scale[2]


def test_delay_line_is_not_exact_beyond_degree_five() -> None:
    h, delay = 1e-3, 2.5e-3
    coefficients = np.zeros(7)
    coefficients[6] = 1e15
    line = _filled_line(delay, h, 20, coefficients)
    x, _, _ = _quintic(coefficients, 19 * h - delay)
    error = abs(line.delayed_at(19).displacement_m - float(x))
    # Quintic Hermite remainder at the midpoint: f^(6)/6! * (h/2)^6 = coefficient * (h/2)^6.
    assert error == pytest.approx(1e15 * (h / 2) ** 6, rel=1e-6)


@pytest.mark.parametrize("delay_in_samples", [1, 3, 40])
def test_delay_line_integer_delays_return_the_stored_samples(delay_in_samples: int) -> None:
    h = 1e-3
    line = DelayLine(delay_in_samples * h, h)
    assert line.on_grid and line.whole_samples == delay_in_samples
    rng = np.random.default_rng(3)
    stored = rng.normal(size=(100, 3))
    for k in range(100):
        line.push(Command(k * h, *stored[k]))
        later = k + delay_in_samples
        expected = stored[k]
        assert line.delayed_at(later)[1:] == tuple(expected)
        assert line.delayed(later * h)[1:] == tuple(expected)


def test_delay_line_is_at_rest_before_time_zero() -> None:
    h = 1e-3
    line = _filled_line(3.7 * h, h, 10, np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), extra=10)
    for k in range(4):
        assert line.delayed_at(k)[1:] == (0.0, 0.0, 0.0)
    assert line.delayed(3.69e-3)[1:] == (0.0, 0.0, 0.0)
    assert line.delayed_at(4).displacement_m != 0.0


def test_delay_line_rejects_a_delay_shorter_than_one_sample() -> None:
    h = 1e-3
    line = DelayLine(0.4 * h, h)
    line.push(Command(0.0, 1.0, 0.0, 0.0))
    with pytest.raises(LookupError, match="at least one sample period"):
        line.delayed_at(1)
    with pytest.raises(LookupError, match="at least one sample period"):
        DelayLine(0.0, h).delayed_at(0)


def test_delay_line_reports_discarded_samples_and_bad_pushes() -> None:
    h = 1e-3
    line = DelayLine(2.5 * h, h)
    for k in range(50):
        line.push(Command(k * h, float(k), 0.0, 0.0))
    assert line.delayed_at(50)[1] == pytest.approx(47.5)
    with pytest.raises(LookupError, match="discarded"):
        line.delayed_at(20)
    with pytest.raises(ValueError, match="sample 50"):
        line.push(Command(60 * h, 0.0, 0.0, 0.0))
    line.reset()
    assert line.count == 0
    line.push(Command(0.0, 0.0, 0.0, 0.0))


def test_delay_line_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="delay_s"):
        DelayLine(-1.0, 1e-3)
    with pytest.raises(ValueError, match="sample_period_s"):
        DelayLine(1.0, 0.0)


# --- SingleModeBeamStepper ------------------------------------------------------------------------


def test_single_mode_beam_force() -> None:
    beam = SingleModeBeamStepper(0.6, 7.4, 0.05)
    assert beam.step(0.5, -2.0, 3.0) == pytest.approx(0.6 * 3.0 + 0.05 * -2.0 + 7.4 * 0.5, rel=1e-15)
    beam.reset()
    checked: BeamStepper = beam
    assert checked.step(0.0, 0.0, 0.0) == 0.0
    with pytest.raises(ValueError, match="tip_mass_kg"):
        SingleModeBeamStepper(-1.0, 1.0)
    with pytest.raises(ValueError, match="tip_stiffness_n_per_m"):
        SingleModeBeamStepper(1.0, math.nan)


def test_delayed_by_a_per_sample_delay_equals_the_fixed_delay_reads() -> None:
    """DelayLine.delayed_by(k, tau) is the read of a line built for tau: bit for bit on the grid, to rounding
    off it (the fraction of a sample is computed in another order)."""
    h = 1e-3
    line = DelayLine(0.0125, h, extra_history_samples=64)
    signal = np.sin(0.01 * np.arange(200))
    for k in range(200):
        line.push(Command(k * h, float(signal[k]), 0.01 * math.cos(0.01 * k) / h, -1e-4 * float(signal[k]) / h**2))
    for tau in (0.0125, 0.017, 0.0203):
        fixed = DelayLine(tau, h, extra_history_samples=64)
        for k in range(200):
            fixed.push(Command(k * h, float(signal[k]), 0.01 * math.cos(0.01 * k) / h, -1e-4 * float(signal[k]) / h**2))
        for k in (150, 177, 199):  # both rings still hold what these reads need
            if fixed.on_grid:
                assert line.delayed_by(k, tau) == fixed.delayed_at(k)
            else:
                np.testing.assert_allclose(line.delayed_by(k, tau), fixed.delayed_at(k), rtol=1e-12, atol=1e-12)


# --- state hand-over to a compiled caller (rtds_common.compiled_hop) ----------------------------------------


def test_msd_state_export_and_import_continue_the_run_exactly() -> None:
    reference, handed = MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, 1e-3), MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, 1e-3)
    with pytest.raises(RuntimeError):
        handed.export_state(np.zeros(6))
    reference.start(0.0)
    handed.start(0.0)
    for k in range(1, 50):
        reference.advance(0.01 * k)
        handed.advance(0.01 * k)
    state = np.zeros(6)
    handed.export_state(state)
    assert state[0] == 49 and state[5] == 0.49
    other = MsdStepper(5.0, 1.0, 3500.0, 6.0, 2.0, 1e-3)
    other.start(0.0)
    other.import_state(state)  # another stepper continues from the state
    assert other.index == 49
    for k in range(50, 80):
        assert other.advance(0.01 * k) == reference.advance(0.01 * k)


def test_delay_line_buffer_and_count_for_a_compiled_caller() -> None:
    line = DelayLine(0.003, 1e-3)
    line.push_values(1.0, 2.0, 3.0)
    assert line.buffer.shape == (line.capacity, 3) and line.buffer[0].tolist() == [1.0, 2.0, 3.0]
    line.buffer[1] = (4.0, 5.0, 6.0)  # pushed by the caller itself
    line.set_count(2)
    assert line.count == 2 and line.delayed_at(4) == Command(0.004, 4.0, 5.0, 6.0)
