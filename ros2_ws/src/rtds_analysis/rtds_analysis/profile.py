"""The beam's deflection profile from a bag: arrays w[t, x] and the space-time figure (the paper's figure 7).

Input: the ``beam_profile`` topic (sensor_msgs/JointState, published by beam_node with the FE beam): one
message per profile sample, header.stamp = its sample time (ns, the time base of the loop topics), one joint
per point along the beam named ``x=<position>m`` (m from the clamp; ``x=<position>`` without a unit in
equation units: beam lengths), ``position`` = deflection (m, or equation length units), ``velocity`` = the
transverse velocity or empty. Every message must have the same names; positions must increase.

Output (``profile_outputs``, called by rtds_analyze when the bag has profile messages): ``space_time.png``
(colour map of the deflection over time (horizontal) and position along the beam (vertical), mm for SI
runs, diverging colour map centred on 0, colour bar, titled with the loop delay) and
``profile_snapshots.png`` (profiles at 8 instants over the last forcing period), plus
``{"profile_samples": count}`` for the JSON result. Times are relative to the run's sample 0 (the first
interface_command sample; the first profile when the bag has no interface_command), like rtds_analyze's.
No ROS import here.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from rtds_analysis.bag import BagError
from rtds_analysis.joint_states import read_joint_states

FloatArray = npt.NDArray[np.float64]
TOPIC = "beam_profile"
#: at most this many profiles (columns) in the space-time figure: a longer run shows its last part
MAX_COLUMNS = 4000
SNAPSHOTS = 8
_NAME = re.compile(r"^x=([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)(m?)$")


class ProfileError(BagError):
    """A beam_profile topic whose messages do not have the documented layout (one-line reason)."""


@dataclasses.dataclass(frozen=True)
class ProfileData:
    """Profiles of a run: ``time`` (m,) in time units from the run's sample 0, ``stamps_ns`` (m,),
    ``positions`` (n,) along the beam (m, or beam lengths when ``si_units`` is False), ``deflection`` (m, n)
    and ``velocity`` (m, n) or None."""

    time: FloatArray
    stamps_ns: npt.NDArray[np.int64]
    positions: FloatArray
    deflection: FloatArray
    velocity: FloatArray | None
    si_units: bool
    names: tuple[str, ...]


def parse_names(names: list[str] | tuple[str, ...]) -> tuple[FloatArray, bool]:
    """Joint names ``x=<position>m`` (or all without the unit) -> (positions, si_units); ProfileError otherwise."""
    if not names:
        raise ProfileError(f"{TOPIC}: a message has no joints")
    matches = [_NAME.match(name) for name in names]
    bad = [name for name, match in zip(names, matches, strict=True) if match is None]
    if bad:
        raise ProfileError(f"{TOPIC}: joint name {bad[0]!r} is not 'x=<position>m'")
    units = {match.group(2) for match in matches if match is not None}
    if len(units) != 1:
        raise ProfileError(f"{TOPIC}: joint names mix positions with and without the unit 'm'")
    positions = np.array([float(match.group(1)) for match in matches if match is not None])
    if np.any(np.diff(positions) <= 0.0):
        raise ProfileError(f"{TOPIC}: joint positions do not increase along the beam: {list(names)}")
    return positions, units == {"m"}


def read_profile(path: Path | str) -> ProfileData | None:
    """The beam_profile messages of a bag as arrays; None when the bag has no (or an empty) beam_profile topic.

    BagError/ProfileError with a one-line reason for unreadable bags and messages that break the layout
    (rtds_analysis.joint_states; joint names that do not parse)."""
    states = read_joint_states(path, TOPIC, ProfileError)
    if states is None:
        return None
    positions, si_units = parse_names(states.names)
    return ProfileData(states.time, states.stamps_ns, positions, states.position, states.velocity, si_units,
                       states.names)


def write_profile_figures(data: ProfileData, out: Path, delay: float | None, time_unit: str,
                          forcing_frequency: float | None = None, run: str = "", mode: str | None = None) -> list[Path]:
    """space_time.png and profile_snapshots.png in ``out`` (module doc); returns their paths. Units: s and mm
    for an SI run (``time_unit`` "s"), the equation's units otherwise; titles name ``run`` (the bag), the loop
    delay and ``mode``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from rtds_core.plots import legend_outside, plot_units, run_title, save_figure

    units = plot_units(time_unit == "s")
    scale, unit = (1e3, "mm") if data.si_units else (1.0, "equation units")
    where = "position along the beam x (m)" if data.si_units else "position along the beam x/L (dimensionless)"
    shown = slice(max(0, data.time.size - MAX_COLUMNS), data.time.size)
    t, w = data.time[shown], data.deflection[shown] * scale
    limit = float(np.max(np.abs(w))) or 1.0
    part = "" if shown.start == 0 else f" (last {t.size} of {data.time.size} profiles)"
    paths = []
    fig, ax = plt.subplots(figsize=(9, 4.2))
    mesh = ax.pcolormesh(t, data.positions, w.T, shading="nearest", cmap="RdBu_r", vmin=-limit, vmax=limit,
                         rasterized=True)
    fig.colorbar(mesh, ax=ax, label=f"deflection w ({unit})")
    ax.set_xlabel(f"time t ({units.time})")
    ax.set_ylabel(where)
    ax.set_title(run_title(f"spatio-temporal dynamics of the beam w(x, t){part}", run, delay, units, mode))
    paths.append(save_figure(fig, out / "space_time.png", dpi=110))

    span = 1.0 / forcing_frequency if forcing_frequency else 0.1 * (t[-1] - t[0])
    picks = np.unique(np.searchsorted(t, np.linspace(max(t[0], t[-1] - span), t[-1], SNAPSHOTS)).clip(0, t.size - 1))
    fig, ax = plt.subplots(figsize=(8, 4.2))
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 1.0, picks.size))
    for index, colour in zip(picks.tolist(), colours, strict=True):
        ax.plot(data.positions, w[index], marker=".", lw=1.0, color=colour, label=f"t = {t[index]:.4g} {units.time}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel(where)
    ax.set_ylabel(f"deflection w ({unit})")
    ax.set_title(run_title(f"deflection profiles over the last {'forcing period' if forcing_frequency else 'tenth'}",
                           run, delay, units, mode))
    legend_outside(ax)
    paths.append(save_figure(fig, out / "profile_snapshots.png", dpi=110))
    return paths


def profile_outputs(bag: Path, out: Path, result: dict[str, Any], time_unit: str) -> tuple[list[Path], dict[str, Any]]:
    """rtds_analyze's hook: (figures, {"profile_samples": count}); ([], {}) without profile messages."""
    data = read_profile(bag)
    if data is None:
        return [], {}
    figures = write_profile_figures(data, out, result.get("loop_delay"), time_unit, result.get("forcing_frequency"),
                                    run=bag.name, mode=result.get("mode"))
    return figures, {"profile_samples": int(data.time.size)}
