"""Fixtures for multi-host ROS graph tests (one network namespace per "machine").

* ``virtual_hosts``: factory, ``vh = virtual_hosts(3)`` (keyword arguments as for
  ``netns.VirtualHosts``; ``domain_id`` defaults to the test's ``ros_domain_id``).  Skips the
  test with the reason when network namespaces cannot be created here; every harness made
  by the factory is closed after the test, whatever happened.
* ``ros_domain_id``: a test-only ROS_DOMAIN_ID, random in 150..200.
* ``ping_peer``: argv prefix that runs ``ping_peer.py`` with the venv's Python.
* ``skip_under_load(reason)``: a real-time test whose run this machine could not keep in real time skips, with
  the figures; the session counts those skips in its summary and fails when there are more than
  ``MAX_LOAD_SKIPS`` (a suite must not pass by skipping).
"""

from __future__ import annotations

import functools
import os
import random
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from netns import VirtualHosts, cleanup_stale, namespaces_available

HERE = Path(__file__).resolve().parent
#: every node a graph test starts (through rtds_experiment or directly) uses the rtds Fast DDS profile, as
#: rtds_experiment gives it to the nodes it starts (rtds_bringup/config/fastdds_profile.xml: 100 ms heartbeat)
FASTDDS_PROFILE = HERE.parents[1] / "ros2_ws" / "install" / "rtds_bringup" / "share" / "rtds_bringup" / "config" / \
    "fastdds_profile.xml"
os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(FASTDDS_PROFILE))
def _domain_id_range() -> tuple[int, int]:
    """150..200, split between two pytest-xdist workers (150..174 and 175..200): two tests that share the machine
    never share a ROS domain."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    if worker in ("gw0", "gw1"):
        return (150, 174) if worker == "gw0" else (175, 200)
    return 150, 200


DOMAIN_ID_RANGE = _domain_id_range()
#: the real-time watchdog of the graph tests (and the demo) on this VM: its own cyclic floor (bench/cyclic_floor.c,
#: BENCHMARKS 6d) shows every process stalled for up to 100 ms at times, and the default (10 sample periods)
#: stopped a separate-hosts run here once without any fault; on a real-time host the default is the right one
TEST_WATCHDOG_TIMEOUT_S = 0.25


#: how many real-time tests may skip for a loaded machine in one session before the session fails
MAX_LOAD_SKIPS = 1
LOAD_SKIP_PREFIX = "machine too loaded for real time: "
_load_skips: list[str] = []


def skip_under_load(reason: str) -> None:
    """Skip this real-time test: this machine did not keep the run in real time (``reason``: the figures)."""
    pytest.skip(LOAD_SKIP_PREFIX + reason)


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.skipped and LOAD_SKIP_PREFIX in str(report.longrepr):
        _load_skips.append(report.nodeid)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _load_skips:
        terminalreporter.write_line(f"real-time tests skipped for a loaded machine: {len(_load_skips)} (at most "
                                    f"{MAX_LOAD_SKIPS} allowed): {', '.join(_load_skips)}")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if len(_load_skips) > MAX_LOAD_SKIPS and session.exitstatus == 0:
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@functools.cache
def _availability() -> tuple[bool, str]:
    ok, reason = namespaces_available()
    if ok:
        cleanup_stale()  # namespaces of earlier, killed runs of this harness
    return ok, reason


@pytest.fixture
def ros_domain_id() -> int:
    """A ROS_DOMAIN_ID for this test only (random in 150..200)."""
    return random.randint(*DOMAIN_ID_RANGE)


@pytest.fixture
def virtual_hosts(ros_domain_id: int) -> Iterator[Callable[..., VirtualHosts]]:
    ok, reason = _availability()
    if not ok:
        pytest.skip(f"network namespaces unavailable: {reason}")
    made: list[VirtualHosts] = []

    def make(n: int, **kwargs: Any) -> VirtualHosts:
        kwargs.setdefault("domain_id", ros_domain_id)
        vh = VirtualHosts(n, **kwargs)
        made.append(vh)
        return vh.open()

    try:
        yield make
    finally:
        errors: list[BaseException] = []
        for vh in reversed(made):
            try:
                vh.close()
            except Exception as exc:  # close every harness even when one fails
                errors.append(exc)
        if errors:
            raise errors[0]


@pytest.fixture
def ping_peer() -> list[str]:
    """argv prefix running tests/graph/ping_peer.py with this interpreter (the venv's)."""
    return [sys.executable, str(HERE / "ping_peer.py")]
