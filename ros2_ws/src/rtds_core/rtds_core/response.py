"""Forced response of eq. (2.6): exact linear steady state and the corrected multiple-scales result.

Exact: for a stable loop, q(t) -> |alpha* / h(i omega)| sin(omega t - arg h(i omega)), with h the
characteristic function (characteristic.py). In q-units; the tip displacement is u_1(1) q.

Multiple scales (section 3, corrected; derivation in docs/theory.md). With sigma = omega - kappa
(detuning, epsilon absorbed) and c = v - mu* kappa^2 (the delayed stiffness at resonance),
q ~ a cos(omega t - phi) where the slow flow is

    a'   = [(c sin(kappa tau) - 2 kappa zeta) a - alpha* cos(phi)] / (2 kappa),
    a phi' = sigma a - [c a cos(kappa tau) - alpha* sin(phi)] / (2 kappa),

and its fixed point gives

    a = alpha* / sqrt((c sin(kappa tau) - 2 kappa zeta)^2 + (2 kappa sigma - c cos(kappa tau))^2),
    q ~ a sin(omega t - theta),  theta = atan2(2 kappa zeta - c sin(kappa tau), c cos(kappa tau) - 2 kappa sigma).

The paper's (3.8)-(3.9) print sigma kappa^2 + c cos(kappa tau) where 2 kappa sigma - c cos(kappa tau)
belongs (wrong factor and sign); its extreme values (3.10) follow from the corrected form as
a_extr = alpha* / | |c| -+ 2 kappa sqrt(sigma^2 + zeta^2) | at kappa tau = atan2(zeta, sigma) + m pi.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from rtds_core.characteristic import SingleModeLoop

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SteadyResponse:
    """Amplitude (same unit as alpha*) and phase lag theta (rad) of q(t) = a sin(omega t - theta)."""

    amplitude: FloatArray
    phase_lag_rad: FloatArray


def exact_steady_response(
    loop: SingleModeLoop, forcing_amplitude: float, forcing_angular_frequency: npt.ArrayLike, delay: npt.ArrayLike
) -> SteadyResponse:
    """alpha* / |h(i omega)| and arg h(i omega), broadcast over omega and tau (meaningful when stable)."""
    omega = np.asarray(forcing_angular_frequency, dtype=np.float64)
    tau = np.asarray(delay, dtype=np.float64)
    h = loop.characteristic(1j * omega, tau)  # type: ignore[arg-type]
    return SteadyResponse(np.abs(forcing_amplitude / h), np.angle(h))


def exact_steady_state(
    loop: SingleModeLoop, forcing_amplitude: float, forcing_angular_frequency: float, delay: float, time: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The exact periodic solution q_p(t) = Im(alpha* exp(i omega t) / h(i omega)) and its two derivatives."""
    t = np.asarray(time, dtype=np.float64)
    gain = forcing_amplitude / complex(loop.characteristic(1j * forcing_angular_frequency, delay))
    phasor = gain * np.exp(1j * forcing_angular_frequency * t)
    iw = 1j * forcing_angular_frequency
    return np.imag(phasor), np.imag(iw * phasor), np.imag(iw * iw * phasor)


def _resonant_terms(loop: SingleModeLoop, omega: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
    kappa = loop.kappa
    c = loop.v - loop.mu_star * kappa**2
    sigma = omega - kappa
    in_phase = c * np.sin(kappa * tau) - 2.0 * kappa * loop.zeta
    quadrature = 2.0 * kappa * sigma - c * np.cos(kappa * tau)
    return in_phase, quadrature


def multiple_scales_response(
    loop: SingleModeLoop, forcing_amplitude: float, forcing_angular_frequency: npt.ArrayLike, delay: npt.ArrayLike
) -> SteadyResponse:
    """Corrected (3.9): primary-resonance amplitude and phase lag, broadcast over omega and tau."""
    omega = np.asarray(forcing_angular_frequency, dtype=np.float64)
    tau = np.asarray(delay, dtype=np.float64)
    in_phase, quadrature = _resonant_terms(loop, omega, tau)
    amplitude = np.abs(forcing_amplitude) / np.hypot(in_phase, quadrature)
    phase = np.arctan2(-in_phase, -quadrature)
    if forcing_amplitude < 0.0:
        phase = np.angle(np.exp(1j * (phase + np.pi)))
    return SteadyResponse(np.asarray(amplitude), np.asarray(phase))


def multiple_scales_slow_flow(
    loop: SingleModeLoop, forcing_amplitude: float, forcing_angular_frequency: float, delay: float,
    amplitude: float, phase: float,
) -> tuple[float, float]:
    """Corrected (3.8): (da/dt, dphi/dt) of q ~ a cos(omega t - phi) (needs amplitude > 0)."""
    kappa = loop.kappa
    c = loop.v - loop.mu_star * kappa**2
    sigma = forcing_angular_frequency - kappa
    growth = c * np.sin(kappa * delay) - 2.0 * kappa * loop.zeta
    da = (growth * amplitude - forcing_amplitude * np.cos(phase)) / (2.0 * kappa)
    restoring = c * amplitude * np.cos(kappa * delay) - forcing_amplitude * np.sin(phase)
    dphi = sigma - restoring / (2.0 * kappa * amplitude)
    return float(da), float(dphi)


def multiple_scales_growth_rate(loop: SingleModeLoop, delay: npt.ArrayLike) -> FloatArray:
    """Free-oscillation growth rate near s = i kappa: (c sin(kappa tau) - 2 kappa zeta) / (2 kappa)."""
    tau = np.asarray(delay, dtype=np.float64)
    c = loop.v - loop.mu_star * loop.kappa**2
    return np.asarray((c * np.sin(loop.kappa * tau) - 2.0 * loop.kappa * loop.zeta) / (2.0 * loop.kappa))


def multiple_scales_extreme_amplitudes(
    loop: SingleModeLoop, forcing_amplitude: float, forcing_angular_frequency: float
) -> tuple[float, float, FloatArray]:
    """Corrected (3.10): (largest, smallest) amplitude over tau and the first delays where the largest occurs."""
    kappa = loop.kappa
    c = loop.v - loop.mu_star * kappa**2
    sigma = forcing_angular_frequency - kappa
    radius = 2.0 * kappa * float(np.hypot(sigma, loop.zeta))
    near = abs(abs(c) - radius)
    far = abs(c) + radius
    largest = np.inf if near == 0.0 else abs(forcing_amplitude) / near
    smallest = abs(forcing_amplitude) / far
    chi = float(np.arctan2(loop.zeta, sigma))
    # D^2 = c^2 - 4 kappa c r cos(kappa tau - chi) + (2 kappa r)^2 is smallest where c cos(kappa tau - chi) = |c|.
    offset = 0.0 if c >= 0.0 else np.pi
    m = np.arange(0, 6)
    taus = (np.mod(chi + offset, 2.0 * np.pi) + 2.0 * np.pi * m) / kappa
    return float(largest), float(smallest), taus
