"""The theory a recorded run is compared with: rtds_core's rightmost roots and forced amplitudes at the run's
loop delay, the run's parameters, and the identified roots matched to the theory's (JSON forms).

Used by the offline analysis (run_analysis, sweep) and by the online analysis_node.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.signals import FIT_POLE_SHIFT_MAX, FIT_RESIDUAL_MAX, RootFit, match_roots
from rtds_core.characteristic import SingleModeLoop
from rtds_core.closed_loop import FE_ELEMENT_COUNT, FE_MODAL_DAMPING_RATIO
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.parameters import AnyParameters, ExperimentParameters, LinearExperiment, equation_form
from rtds_core.response import exact_steady_response, multiple_scales_response
from rtds_core.stability import rightmost_roots
from rtds_core.tip_substructure import TipSubstructure

FloatArray = npt.NDArray[np.float64]


def theory_amplitudes(params: AnyParameters, frequencies: npt.ArrayLike,
                      delays: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(exact linear, corrected multiple-scales (3.9)) steady forced amplitudes in the run's displacement
    unit, broadcast over ``frequencies`` (cycles per time unit, Hz for SI runs) and ``delays`` (time units).
    Meaningful where the loop is stable. An n-DOF model: the interface's exact amplitude (m); no multiple-scales
    form (NaN)."""
    f = np.asarray(frequencies, dtype=np.float64)
    d = np.asarray(delays, dtype=np.float64)
    if isinstance(params, LinearExperiment):
        linear = LinearLoop.from_experiment(params.model, params.beam)
        i = params.model.interface_dof
        frequency, delay = np.broadcast_arrays(f, d)
        exact = np.array([abs(complex(forced_response_m(linear, float(fi), float(di), params.forcing_amplitude_n)[i]))
                          for fi, di in zip(frequency.ravel(), delay.ravel(), strict=True)]).reshape(frequency.shape)
        return exact, np.full_like(exact, np.nan)
    equation, time_unit, length = equation_form(params, 0.0)
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    omega, tau = 2.0 * math.pi * f * time_unit, d / time_unit
    exact = exact_steady_response(loop, equation.alpha_star, omega, tau).amplitude
    scales = multiple_scales_response(loop, equation.alpha_star, omega, tau).amplitude
    return length * np.asarray(exact), length * np.asarray(scales)


#: how many rightmost theory roots the identified roots are matched against
THEORY_ROOT_COUNT = 6


def run_tip(params: AnyParameters | None, beam_model: str | None,
            parameters: Mapping[str, Any]) -> TipSubstructure | None:
    """The physical beam the theory of a run takes: beam_node's FE beam (the run's ``fe.element_count`` and
    ``fe.modal_damping_ratio``, default rtds_core.closed_loop's) for an n-DOF model run with ``beam_model`` fe;
    None (the single mode) otherwise. (An MSD run is compared with the single-mode theory whatever its beam: as a
    1-DOF numerical.* preset it gets the FE theory.)"""
    if not isinstance(params, LinearExperiment) or beam_model != "fe":
        return None
    return TipSubstructure.finite_element(params.beam, int(parameters.get("fe.element_count", FE_ELEMENT_COUNT)),
                                          float(parameters.get("fe.modal_damping_ratio", FE_MODAL_DAMPING_RATIO)))


def theory(params: AnyParameters, delay: float, tip: TipSubstructure | None = None) -> dict[str, Any]:
    """The THEORY_ROOT_COUNT rightmost roots (rightmost first, Im >= 0; 1/time unit, rad/time unit), the
    rightmost one, exact forced amplitude (displacement unit) and the forcing frequency at ``delay`` (time
    units), from the single-mode model of rtds_core (an n-DOF model: rtds_core.linear_loop, its interface, with the
    physical beam ``tip``: default the single mode)."""
    if isinstance(params, LinearExperiment):
        return _linear_theory(params, delay, tip)
    equation, time_unit, length = equation_form(params, delay)
    loop = SingleModeLoop(equation.zeta, equation.kappa, equation.mu_star, equation.v)
    roots = [complex(r) / time_unit for r in rightmost_roots(loop, equation.delay, count=THEORY_ROOT_COUNT).roots]
    root = roots[0]
    amplitude = float(exact_steady_response(loop, equation.alpha_star, equation.omega, equation.delay).amplitude)
    return {"root": root, "roots": roots, "stable": root.real < 0.0, "steady_amplitude": length * amplitude,
            "forcing_frequency": equation.omega / (2.0 * math.pi) / time_unit}


def _linear_theory(params: LinearExperiment, delay_s: float, tip: TipSubstructure | None) -> dict[str, Any]:
    """``theory`` of an n-DOF model (SI)."""
    loop = LinearLoop.from_experiment(params.model, params.beam, tip)
    unit = loop.time_unit_s
    roots = [complex(r) / unit for r in rightmost_roots(loop, delay_s / unit, count=THEORY_ROOT_COUNT).roots]
    response = forced_response_m(loop, params.forcing_frequency_hz, delay_s, params.forcing_amplitude_n)
    return {"root": roots[0], "roots": roots, "stable": roots[0].real < 0.0,
            "steady_amplitude": abs(complex(response[params.model.interface_dof])),
            "forcing_frequency": params.forcing_frequency_hz}


def theory_at_loop_delay(params: AnyParameters, delay: float,
                         tip: TipSubstructure | None = None) -> tuple[dict[str, Any] | None, str | None]:
    """``(theory(params, delay), None)``, or ``(None, why)`` for a loop delay the theory refuses (not finite, or
    not > 0: a tracking delay J1 of zero samples, say), so that an analysis reports it instead of ending."""
    try:
        return theory(params, delay, tip), None
    except ValueError as error:
        return None, f"no theory at the loop delay {delay:g}: {str(error).splitlines()[0]}"


def forcing_frequency(params: AnyParameters | None) -> float | None:
    """Cycles per time unit (Hz for SI runs); None without parameters."""
    if params is None:
        return None
    if isinstance(params, (ExperimentParameters, LinearExperiment)):
        return params.forcing_frequency_hz
    return params.omega / (2.0 * math.pi)


def root_json(value: complex | None) -> dict[str, float] | None:
    """A root as JSON: {"real", "imag"} (None stays None)."""
    return None if value is None else {"real": float(value.real), "imag": float(value.imag)}


def identified_roots(fit: RootFit | None, theory_roots: list[complex]) -> list[dict[str, Any]] | None:
    """The JSON list of a trustworthy fit's roots, strongest first: real (1/time unit), imag (rad/time unit),
    amplitude (displacement unit), the nearest theory root and |s - s_theory| / |s_theory|; None when there
    is no fit or it is not trustworthy (``fit_quality`` says why)."""
    if fit is None or not fit.trustworthy:
        return None
    roots = [r.root for r in fit.roots]
    return [{"real": float(s.real), "imag": float(s.imag), "amplitude": r.amplitude, "theory_match": root_json(match),
             "relative_error": error}
            for s, r, (match, error) in zip(roots, fit.roots, match_roots(roots, theory_roots), strict=True)]


def fit_quality(fit: RootFit | None) -> dict[str, Any]:
    """The JSON form of a RootFit's quality, with the thresholds it is judged by."""
    if fit is None:
        return {"trustworthy": False, "reason": "no free response: the response is its forced part (or too short)"}
    return {"trustworthy": fit.trustworthy, "reason": fit.reason, "model_order": fit.order,
            "residual_ratio": fit.residual_ratio, "residual_ratio_max": FIT_RESIDUAL_MAX,
            "pole_shift": float(fit.pole_shift), "pole_shift_max": FIT_POLE_SHIFT_MAX, "fit_window": fit.span}
