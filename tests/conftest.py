"""Test tiers, and the figure checks shared by the tests of every package.

Tiers (markers): ``unit`` runs no process, no network namespace and no ROS graph (core, analysis, codecs;
``make test-unit``); ``graph`` starts nodes, processes or namespaces (``make test`` runs both). A test without
either marker is ``graph`` under tests/graph and ``unit`` elsewhere; a module or test says otherwise with the
marker.

Figures: the figures a lab engineer reads must have units on every axis, a legend that covers no data and tick
labels that do not overlap.

``saved_figures`` records every matplotlib Figure saved during a test (the code under test saves and closes
them; an Agg figure can still be drawn after that); ``readability_problems`` lists what is wrong with one.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

TIERS = ("unit", "graph")
GRAPH_FOLDER = Path(__file__).resolve().parent / "graph"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Give every test its tier (module doc)."""
    for item in items:
        if not any(item.get_closest_marker(tier) for tier in TIERS):
            tier = "graph" if GRAPH_FOLDER in Path(str(item.path)).resolve().parents else "unit"
            item.add_marker(getattr(pytest.mark, tier))


#: the last parenthesised group of an axis label names its unit with one of these words
UNIT_WORDS = {"s", "ms", "mm", "m", "N", "Hz", "kg", "%", "rad/s", "1/s", "dimensionless", "equation", "samples"}


def _has_unit(label: str) -> bool:
    match = re.search(r"\(([^()]*)\)\s*$", label)
    return bool(match) and any(word in UNIT_WORDS for word in re.split(r"[\s,]+", match.group(1)))


def _drawn_points(ax: Any) -> np.ndarray:
    """Display coordinates of every line vertex and collection vertex inside the axes."""
    chunks = [line.get_transform().transform(line.get_xydata()) for line in ax.lines if len(line.get_xydata())]
    for collection in ax.collections:
        transform = collection.get_transform()
        chunks += [transform.transform(path.vertices) for path in collection.get_paths() if len(path.vertices)]
        offsets = collection.get_offsets()
        if len(offsets) and not len(collection.get_paths()):
            chunks.append(collection.get_offset_transform().transform(offsets))
    if not chunks:
        return np.zeros((0, 2))
    points = np.concatenate(chunks)
    box = ax.get_window_extent()
    inside = (np.isfinite(points).all(axis=1) & (points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
              & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1))
    return points[inside]


def _visible_tick_labels(axis: Any) -> list[Any]:
    low, high = sorted(axis.get_view_interval())
    span = high - low
    labels = []
    for locations, texts in ((axis.get_majorticklocs(), axis.get_majorticklabels()),
                             (axis.get_minorticklocs(), axis.get_minorticklabels())):
        labels += [text for location, text in zip(locations, texts, strict=False)
                   if text.get_visible() and text.get_text() and low - 1e-9 * span <= location <= high + 1e-9 * span]
    return labels


def readability_problems(fig: Figure) -> list[str]:
    """What a reader would trip over, one line each: an axis label without a unit, a figure without a title,
    a title or label cut off at the figure's edge, a legend over data points, overlapping tick labels."""
    canvas = FigureCanvasAgg(fig)  # a closed figure has lost its pyplot canvas
    canvas.draw()
    renderer = canvas.get_renderer()
    suptitle = fig._suptitle.get_text() if fig._suptitle is not None else ""  # type: ignore[attr-defined]
    problems = []
    page = fig.bbox
    texts = [fig._suptitle] if fig._suptitle is not None else []  # type: ignore[attr-defined]
    for ax in fig.axes:
        texts += [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
    for text in texts:
        box = text.get_window_extent(renderer)
        if text.get_text() and (box.x0 < page.x0 - 1 or box.x1 > page.x1 + 1 or box.y0 < page.y0 - 1
                                or box.y1 > page.y1 + 1):
            problems.append(f"text {text.get_text()[:40]!r} runs off the figure")
    for k, ax in enumerate(fig.axes):
        if not (ax.lines or ax.collections or ax.images):
            continue
        name = f"axes {k} ({ax.get_title()[:40]!r})"
        if getattr(ax, "_colorbar", None) is not None:  # a colour bar: its label names the unit
            if not _has_unit(ax.get_ylabel() or ax.get_xlabel()):
                problems.append(f"{name}: colour bar label {ax.get_ylabel() or ax.get_xlabel()!r} names no unit")
            continue
        if not (ax.get_title() or suptitle):
            problems.append(f"{name}: no title")
        for which, siblings in (("x", ax.get_shared_x_axes().get_siblings(ax)),
                                ("y", ax.get_shared_y_axes().get_siblings(ax))):
            # panels sharing an axis: one of them carries the label
            labels = [(other.get_xlabel() if which == "x" else other.get_ylabel()) for other in siblings]
            label = ax.get_xlabel() if which == "x" else ax.get_ylabel()
            if not any(_has_unit(text) for text in labels):
                problems.append(f"{name}: {which} label {label!r} names no unit")
        legend = ax.get_legend()
        if legend is not None:
            box = legend.get_window_extent(renderer)
            points = _drawn_points(ax)
            covered = int(np.sum((points[:, 0] >= box.x0) & (points[:, 0] <= box.x1)
                                 & (points[:, 1] >= box.y0) & (points[:, 1] <= box.y1)))
            if covered:
                problems.append(f"{name}: the legend covers {covered} of {len(points)} data points")
        for which, axis in (("x", ax.xaxis), ("y", ax.yaxis)):
            boxes = sorted((text.get_window_extent(renderer) for text in _visible_tick_labels(axis)),
                           key=lambda b: (b.x0, b.y0))
            for i, a in enumerate(boxes):
                for b in boxes[i + 1:]:
                    if min(a.x1, b.x1) - max(a.x0, b.x0) > 0.5 and min(a.y1, b.y1) - max(a.y0, b.y0) > 0.5:
                        problems.append(f"{name}: {which} tick labels overlap")
                        break
                else:
                    continue
                break
    return problems


def figure_titles(fig: Figure) -> str:
    """The figure's suptitle and every axes title, joined: where a test looks for the run's name."""
    suptitle = fig._suptitle.get_text() if fig._suptitle is not None else ""  # type: ignore[attr-defined]
    return " | ".join([suptitle] + [ax.get_title() for ax in fig.axes])


@pytest.fixture
def saved_figures(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """Every Figure saved during the test, by file stem."""
    saved: dict[str, Figure] = {}
    original = Figure.savefig

    def record(self: Figure, fname: Any, *args: Any, **kwargs: Any) -> None:
        saved[Path(fname).stem] = self
        original(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return saved


class FigureCheck:
    """readability_problems and figure_titles, handed to tests by the ``figure_check`` fixture."""

    problems = staticmethod(readability_problems)
    titles = staticmethod(figure_titles)


@pytest.fixture
def figure_check() -> type[FigureCheck]:
    """The figure checks (a conftest is not importable by name)."""
    return FigureCheck
