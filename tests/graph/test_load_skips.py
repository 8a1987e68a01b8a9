"""A session cannot pass by skipping: real-time tests that skip for a loaded machine (``skip_under_load``) are
counted, and more than ``MAX_LOAD_SKIPS`` of them fail the session (tests/graph/conftest.py)."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace

import conftest
import pytest

pytestmark = pytest.mark.unit  # the hooks are called directly (tests/conftest.py)


@pytest.fixture
def no_skips_yet() -> Iterator[None]:
    saved = list(conftest._load_skips)
    conftest._load_skips.clear()
    try:
        yield
    finally:
        conftest._load_skips[:] = saved


def report(nodeid: str, skipped: bool, reason: str) -> SimpleNamespace:
    return SimpleNamespace(nodeid=nodeid, skipped=skipped, longrepr=("file.py", 1, f"Skipped: {reason}"))


def test_skip_under_load_skips_with_the_counted_prefix() -> None:
    with pytest.raises(pytest.skip.Exception, match="machine too loaded for real time: stalled 300 ms"):
        conftest.skip_under_load("stalled 300 ms")


def test_more_load_skips_than_allowed_fail_the_session(no_skips_yet: None) -> None:
    session = SimpleNamespace(exitstatus=pytest.ExitCode.OK)
    conftest.pytest_runtest_logreport(report("a", True, "network namespaces unavailable"))  # not a load skip
    for index in range(conftest.MAX_LOAD_SKIPS):
        conftest.pytest_runtest_logreport(report(f"rt{index}", True, conftest.LOAD_SKIP_PREFIX + "stalled"))
    conftest.pytest_sessionfinish(session, 0)  # type: ignore[arg-type]
    assert session.exitstatus == pytest.ExitCode.OK  # at the limit
    conftest.pytest_runtest_logreport(report("one_more", True, conftest.LOAD_SKIP_PREFIX + "stalled"))
    conftest.pytest_sessionfinish(session, 0)  # type: ignore[arg-type]
    assert session.exitstatus == pytest.ExitCode.TESTS_FAILED
    lines: list[str] = []
    conftest.pytest_terminal_summary(SimpleNamespace(write_line=lines.append))
    assert lines == [f"real-time tests skipped for a loaded machine: {conftest.MAX_LOAD_SKIPS + 1} (at most "
                     f"{conftest.MAX_LOAD_SKIPS} allowed): "
                     + ", ".join([f"rt{i}" for i in range(conftest.MAX_LOAD_SKIPS)] + ["one_more"])]
