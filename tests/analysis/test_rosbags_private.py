"""rtds_analysis.rosbags_private, the one module that reaches into rosbags' internals, refuses a rosbags it was
not tested with, in one line naming both versions. (That its message records make the file rosbags writes is
tests/analysis/test_bag.py's byte-for-byte test.)"""

from __future__ import annotations

import importlib
from importlib import metadata
from pathlib import Path

import pytest

from rtds_analysis import rosbags_private


def test_an_untested_rosbags_is_refused_at_import(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(metadata, "version", lambda name: "9.9.9")
    try:
        refusal = (r"^rtds_analysis\.rosbags_private: rosbags 9\.9\.9 is installed, but the private rosbags paths of "
                   r"rtds were tested with 0\.11\.9 only")
        with pytest.raises(ImportError, match=refusal) as error:
            importlib.reload(rosbags_private)
        assert "\n" not in str(error.value)
    finally:
        monkeypatch.undo()
        importlib.reload(rosbags_private)
    assert metadata.version("rosbags") in rosbags_private.TESTED_ROSBAGS


def test_the_pinned_rosbags_is_the_tested_one() -> None:
    pins = (Path(__file__).parents[2] / "requirements" / "python.txt").read_text().splitlines()
    assert [f"rosbags=={version}" for version in rosbags_private.TESTED_ROSBAGS] == [
        line for line in pins if line.startswith("rosbags==")]
