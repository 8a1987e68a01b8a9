"""rtds_analysis.profile and rtds_analyze's space-time figure, on synthetic bags whose profile is known exactly.

The bags are written with rtds_analysis.bag.BagWriter: loop messages with our codec (as the nodes publish
them) and beam_profile messages as sensor_msgs/JointState CDR serialised by rosbags' typestore (an encoder
independent of beam_node's), one joint ``x=<position>m`` per FE node. The deflection is a chosen function
w(x, t) = A sin(omega t) s(x) + B cos(3 omega t) x, sampled at known times. No ROS.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from synthetic import EVERY, H_NS, NODES, ORIGIN_NS, names_of, write_bag

from rtds_analysis.analyze import main
from rtds_analysis.profile import ProfileError, parse_names, read_profile


def test_profile_arrays_equal_the_written_messages(tmp_path: Path) -> None:
    expected = write_bag(tmp_path / "bag", seconds=3.0)
    data = read_profile(tmp_path / "bag")
    assert data is not None
    assert data.si_units and data.names == tuple(names_of(NODES))
    np.testing.assert_array_equal(data.positions, NODES)
    # time from the run's sample 0 (the first interface_command sample, not the start probe)
    np.testing.assert_allclose(data.time, expected["time"], rtol=0, atol=1e-12)
    assert data.stamps_ns[0] == ORIGIN_NS + EVERY * H_NS
    assert data.deflection.shape == (expected["time"].size, NODES.size)
    np.testing.assert_array_equal(data.deflection, expected["w"])
    assert data.velocity is not None
    np.testing.assert_array_equal(data.velocity, expected["v"])


def test_rtds_analyze_writes_the_space_time_figure_and_counts_the_profiles(tmp_path: Path,
                                                                          capsys: pytest.CaptureFixture[str]) -> None:
    expected = write_bag(tmp_path / "bag")
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["profile_samples"] == expected["time"].size == 599
    figures = [Path(p).name for p in summary["figures"]]
    assert figures[-2:] == ["space_time.png", "profile_snapshots.png"]
    assert "![space_time](space_time.png)" in (tmp_path / "out" / "report.md").read_text()
    import matplotlib.image

    image = matplotlib.image.imread(tmp_path / "out" / "space_time.png")[..., :3]
    assert image.shape[1] > 600
    # the diverging map shows both signs of the deflection: strongly red and strongly blue pixels
    red = np.sum((image[..., 0] > 0.6) & (image[..., 2] < 0.35))
    blue = np.sum((image[..., 2] > 0.6) & (image[..., 0] < 0.35))
    assert red > 1000 and blue > 1000, (red, blue)
    assert (tmp_path / "out" / "profile_snapshots.png").stat().st_size > 10_000


@pytest.mark.parametrize("register", [False, True])
def test_without_profile_messages_nothing_changes(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                  register: bool) -> None:
    """No beam_profile topic, or one without messages (a single-mode run recorded by rtds_experiment)."""
    write_bag(tmp_path / "bag", profile=False, register_profile=register)
    assert read_profile(tmp_path / "bag") is None
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert "profile_samples" not in summary
    assert [Path(p).name for p in summary["figures"]] == ["time_series.png", "phase_portrait.png", "spectrum.png",
                                                          "synchronisation.png"]
    assert not (tmp_path / "out" / "space_time.png").exists()


def fewer_positions(row: int, names: list[str], w: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray,
                                                                                       np.ndarray]:
    return names, (w[:-1] if row == 7 else w), v


def renamed(row: int, names: list[str], w: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray, np.ndarray]:
    return (names_of(NODES * 0.5) if row == 3 else names), w, v


def bad_velocity(row: int, names: list[str], w: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray,
                                                                                    np.ndarray]:
    return names, w, np.concatenate([v, [0.0]])


def unparsable(row: int, names: list[str], w: np.ndarray, v: np.ndarray) -> tuple[list[str], np.ndarray,
                                                                                  np.ndarray]:
    return ["node_1", *names[1:]], w, v


@pytest.mark.parametrize(("mutate", "reason"), [
    (fewer_positions, "message 7: 9 positions for 10 names"),
    (renamed, "message 3: joint names differ"),
    (bad_velocity, "message 0: 11 velocities for 10 names"),
    (unparsable, "joint name 'node_1' is not 'x=<position>m'"),
])
def test_bad_layout_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], mutate: Any,
                                     reason: str) -> None:
    write_bag(tmp_path / "bag", seconds=3.0, mutate=mutate)
    with pytest.raises(ProfileError, match=reason):
        read_profile(tmp_path / "bag")
    assert main([str(tmp_path / "bag"), "--json", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rtds_analyze: error:") and reason in err[0]


def test_joint_names_with_and_without_unit() -> None:
    positions, si = parse_names(["x=0.1000m", "x=0.2000m", "x=1.0000m"])
    np.testing.assert_array_equal(positions, [0.1, 0.2, 1.0])
    assert si
    positions, si = parse_names(["x=0.5000", "x=1.0000"])  # equation units: beam lengths
    assert not si and positions.tolist() == [0.5, 1.0]
    with pytest.raises(ProfileError, match="mix positions"):
        parse_names(["x=0.5000m", "x=1.0000"])
    with pytest.raises(ProfileError, match="do not increase"):
        parse_names(["x=0.5000m", "x=0.5000m"])
