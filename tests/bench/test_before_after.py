"""bench/before_after.py's pure parts: where its section goes in BENCHMARKS.md, and how a figure the before tree
cannot produce is shown (n/a with the reason) and judged (the MISS rule)."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

import before_after  # noqa: E402  (bench/, on the path: tests/bench/conftest.py)

DOCUMENT = "# Benchmarks\n\n## Summary\n\n| a |\n\n## Details\n\n### 1\n\ntext\n"


def test_section_goes_before_the_details_and_is_replaced(tmp_path: Path) -> None:
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(DOCUMENT)
    before_after.write_section(path, f"{before_after.SECTION}\n\nfirst\n")
    text = path.read_text()
    assert text.index("first") < text.index("## Details") and text.count(before_after.SECTION) == 1
    before_after.write_section(path, f"{before_after.SECTION}\n\nsecond\n")
    text = path.read_text()
    assert "first" not in text and "second" in text and text.count(before_after.SECTION) == 1
    assert text.replace(f"{before_after.SECTION}\n\nsecond\n\n", "") == DOCUMENT  # the rest as it was


def test_missing_figure_is_na_with_reason_and_incomplete_after_is_miss() -> None:
    ok = {"value": 1.1, "runs": [{"ok": True}]}
    missing = {"error": "bench/bench_graph.py exit 2: unknown parts ['executors']"}
    stopped = {"value": 1.1, "runs": [{"ok": True}, {"ok": False, "error": "watchdog"}]}
    text = before_after.render({"ratio": {"before": [missing], "after": [ok]}}, "abc (x)", "def (y)", 1, 1, False,
                               60.0, (1.0, 1.0), "now")
    row = next(line for line in text.splitlines() if line.startswith("| stepped d = 1"))
    assert "n/a: bench/bench_graph.py exit 2: unknown parts" in row and row.endswith("| PASS |")
    text = before_after.render({"ratio": {"before": [ok], "after": [stopped]}}, "abc (x)", "def (y)", 1, 1, False,
                               60.0, (1.0, 1.0), "now")
    row = next(line for line in text.splitlines() if line.startswith("| stepped d = 1"))
    assert row.endswith("| MISS |") and "| 1.000 |" in row
