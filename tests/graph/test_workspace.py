"""The set-up leaves what a ROS 2 user expects: ``source ros2_ws/install/setup.bash`` works, and the ROS
packages are the Jazzy distribution's, pinned by its meta-packages (no Kilted wheel can slip in)."""

from __future__ import annotations

import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from harness import INSTALL
from packaging.requirements import Requirement

META_PACKAGES = {"ros-jazzy-rclpy": "7.1.6", "ros-jazzy-common-interfaces": "5.3.6"}


def test_sourcing_install_setup_bash_finds_the_packages() -> None:
    """In a clean environment, after ``source install/setup.bash`` the ament index knows the rtds packages
    (what ``ros2 run`` and launch files look up) and their Python modules import."""
    setup = INSTALL / "setup.bash"
    assert setup.is_file(), f"{setup} missing: colcon's bash shell extension is not installed"
    script = (f"source {setup} && {sys.executable} -c "
              "'from ament_index_python.packages import get_package_share_directory as share; "
              "import rtds_bringup; print(share(\"rtds_bringup\"))'")
    done = subprocess.run(["bash", "-c", script], env={"PATH": os.environ["PATH"], "HOME": "/root"},
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert Path(done.stdout.strip()) == INSTALL / "rtds_bringup" / "share" / "rtds_bringup"


def _requirements(distribution: str) -> list[Requirement]:
    """What ``distribution`` requires (its ``fastrtps`` extra included: the set-up installs it)."""
    found = []
    for text in metadata.requires(distribution) or []:
        requirement = Requirement(text)
        if requirement.marker is None or requirement.marker.evaluate({"extra": "fastrtps"}):
            found.append(requirement)
    return found


def test_ros_packages_are_the_jazzy_meta_packages_pins() -> None:
    """The Jazzy meta-packages are installed at the versions the design names, and every package they pin
    (recursively: ros-common-interfaces pins each message package) is installed at exactly that version."""
    for name, version in META_PACKAGES.items():
        assert metadata.version(name) == version, name
    pending, seen = list(META_PACKAGES), set()
    while pending:
        name = pending.pop()
        if name in seen:
            continue
        seen.add(name)
        for requirement in _requirements(name):
            installed = metadata.version(requirement.name)
            assert requirement.specifier.contains(installed), f"{installed} installed, {name} needs {requirement}"
            if requirement.name.startswith("ros-"):
                pending.append(requirement.name)
    assert {"ros-rclpy", "ros-common-interfaces", "ros-trajectory-msgs", "ros-rmw-fastrtps-cpp"} <= seen
