"""Every DOF of an n-DOF numerical substructure from a bag: its motion, and its steady amplitudes against the theory.

Input: the ``numerical_state`` topic (sensor_msgs/JointState, published by msd_node with a ``numerical.*`` model;
layout in rtds_msd_model.msd_node's doc): joints ``dof_0`` .. ``dof_<n-1>`` in the order of the model's matrices,
position = displacement (m), velocity (m/s), one message every few samples (``state_rate_hz``).

Output (``numerical_state_outputs``, called by rtds_analyze when the bag has such messages):

* ``numerical_state.png``: the displacement of every DOF (mm) over the run;
* with the run's n-DOF parameters, over the spectrum window of the interface's analysis (its second half), the
  steady forced amplitude of every DOF (``rtds_analysis.signals.forced_component``, as the interface's) next to
  the theory's at the run's loop delay (``rtds_core.linear_loop.forced_response_m``): ``dof_amplitudes.png`` and
  ``steady_amplitudes_m`` / ``theory_steady_amplitudes_m`` (m, one per DOF) in the JSON. Only for a run that is
  not growing and a loop the theory finds stable: a growing run has no steady amplitude (both are then null).

``{"numerical_state": {"samples", "dofs", "interface_dof", "steady_amplitudes_m", "theory_steady_amplitudes_m"}}``
goes into rtds_analyze's JSON. No ROS import here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from rtds_analysis.bag import BagError
from rtds_analysis.joint_states import JointStates, read_joint_states
from rtds_analysis.signals import forced_component
from rtds_common.topics import NUMERICAL_STATE, dof_joint_names
from rtds_core.linear_loop import LinearLoop, forced_response_m
from rtds_core.parameters import AnyParameters, LinearExperiment

#: at most this many DOFs get a legend entry of their own in numerical_state.png (more: a colour bar)
LEGEND_DOFS = 10


class NumericalStateError(BagError):
    """A numerical_state topic whose messages do not have the documented layout (one-line reason)."""


def read_numerical_state(path: Path | str) -> JointStates | None:
    """The numerical_state messages of a bag (rtds_analysis.joint_states); None when there are none.
    NumericalStateError when the joints are not ``dof_0`` .. ``dof_<n-1>`` or a message has no velocities."""
    states = read_joint_states(path, NUMERICAL_STATE, NumericalStateError)
    if states is None:
        return None
    if list(states.names) != dof_joint_names(len(states.names)) or not states.names:
        raise NumericalStateError(f"{path}: {NUMERICAL_STATE}: joints {list(states.names)[:3]}... are not "
                                  "dof_0 .. dof_<n-1>")
    if states.velocity is None:
        raise NumericalStateError(f"{path}: {NUMERICAL_STATE}: messages without velocities")
    return states


def steady_amplitudes(states: JointStates, window: tuple[float, float],
                      forcing_frequency_hz: float) -> np.ndarray:
    """The amplitude (m) of every DOF's forced sinusoid over ``window`` (s from sample 0), shape (n,)."""
    inside = (states.time >= window[0]) & (states.time <= window[1])
    t = states.time[inside]
    return np.array([forced_component(t, states.position[inside, j], forcing_frequency_hz)[0]
                     for j in range(states.position.shape[1])])


def compare_with_theory(states: JointStates, params: AnyParameters | None,
                        result: dict[str, Any]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(measured, theory) steady amplitudes of every DOF (m) as the module doc says, or (None, None).
    NumericalStateError when the bag's DOFs are not the parameters' model's."""
    if not isinstance(params, LinearExperiment):
        return None, None
    if len(states.names) != params.model.size:
        raise NumericalStateError(f"{NUMERICAL_STATE} has {len(states.names)} DOFs, the run's model "
                                  f"{params.model.size}")
    if result.get("regime") == "growing" or not result.get("theory_stable"):
        return None, None
    start, end = result["windows"]["spectrum"]
    measured = steady_amplitudes(states, (start, end), params.forcing_frequency_hz)
    loop = LinearLoop.from_experiment(params.model, params.beam, result.get("_tip"))  # the run's beam (run_analysis)
    theory = np.abs(forced_response_m(loop, params.forcing_frequency_hz, float(result["loop_delay"]),
                                      params.forcing_amplitude_n))
    return measured, theory


def write_state_figures(states: JointStates, measured: np.ndarray | None, theory: np.ndarray | None,
                        interface_dof: int | None, out: Path, run: str, delay: float | None, mode: str | None,
                        forcing_frequency_hz: float | None) -> list[Path]:
    """numerical_state.png and, with both amplitude sets, dof_amplitudes.png in ``out`` (SI: s, mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    from rtds_core.plots import SI_UNITS, legend_outside, run_title, save_figure

    n = states.position.shape[1]
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, n))
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for j in range(n):
        interface = j == interface_dof
        ax.plot(states.time, 1e3 * states.position[:, j], color="k" if interface else colours[j],
                lw=1.4 if interface else 0.8, zorder=3 if interface else 2,
                label=f"DOF {j}" + (" (interface)" if interface else ""))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("displacement x (mm)")
    ax.set_title(run_title(f"every DOF of the {n}-DOF numerical substructure", run, delay, SI_UNITS, mode))
    if n <= LEGEND_DOFS:
        legend_outside(ax)
    else:
        fig.colorbar(ScalarMappable(Normalize(0, n - 1), plt.get_cmap("viridis")), ax=ax,
                     label="DOF index, the interface in black (dimensionless)")
    paths = [save_figure(fig, out / "numerical_state.png", dpi=110)]
    if measured is None or theory is None:
        return paths
    fig, ax = plt.subplots(figsize=(8, 4.2))
    dofs = np.arange(n)
    ax.plot(dofs, 1e3 * theory, "-", color="C0", lw=1.2, label="theory at the loop delay")
    ax.plot(dofs, 1e3 * measured, "o", color="C1", ms=5, label="measured (forced sinusoid)")
    ax.set_xlabel("DOF index (dimensionless)")
    ax.set_ylabel("steady amplitude (mm)")
    ax.set_xticks(dofs if n <= 20 else dofs[:: -(-n // 20)])
    frequency = f" at {forcing_frequency_hz:g} Hz" if forcing_frequency_hz else ""
    ax.set_title(run_title(f"steady forced amplitude of every DOF{frequency}", run, delay, SI_UNITS, mode))
    legend_outside(ax)
    paths.append(save_figure(fig, out / "dof_amplitudes.png", dpi=110))
    return paths


def numerical_state_outputs(bag: Path, out: Path, result: dict[str, Any], params: AnyParameters | None,
                            run: str) -> tuple[list[Path], dict[str, Any]]:
    """rtds_analyze's hook: (figures, {"numerical_state": {...}}) as the module doc says; ([], {}) without
    numerical_state messages."""
    states = read_numerical_state(bag)
    if states is None:
        return [], {}
    measured, theory = compare_with_theory(states, params, result)
    interface = params.model.interface_dof if isinstance(params, LinearExperiment) else None
    figures = write_state_figures(states, measured, theory, interface, out, run, result.get("loop_delay"),
                                  result.get("mode"), result.get("forcing_frequency"))
    summary = {"samples": int(states.time.size), "dofs": len(states.names), "interface_dof": interface,
               "steady_amplitudes_m": None if measured is None else measured.tolist(),
               "theory_steady_amplitudes_m": None if theory is None else theory.tolist()}
    return figures, {"numerical_state": summary}


def report_rows(summary: dict[str, Any]) -> list[tuple[str, Any]]:
    """report.md's rows of ``numerical_state_outputs``'s summary (empty without one)."""
    state = summary.get("numerical_state")
    if state is None:
        return []

    def millimetres(values: list[float] | None) -> str:
        return "-" if values is None else ", ".join(f"{1e3 * v:.4g}" for v in values)

    return [("numerical_state: messages, DOFs, interface DOF", f"{state['samples']}, {state['dofs']}, "
             f"{state['interface_dof']}"),
            ("steady amplitude of every DOF (mm)", millimetres(state["steady_amplitudes_m"])),
            ("theory: steady amplitude of every DOF (mm)", millimetres(state["theory_steady_amplitudes_m"]))]
