"""docs/nodes.md is what scripts/node_reference.py writes from the nodes' declared parameters: a parameter
added, removed or described anew without regenerating the reference fails here."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest

pytestmark = pytest.mark.unit  # imports the nodes' modules, starts nothing (tests/conftest.py)

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "node_reference.py"


def load_script() -> ModuleType:
    spec = importlib.util.spec_from_file_location("node_reference", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_node_reference_is_generated_from_the_declared_parameters() -> None:
    script = load_script()
    assert script.main(["--check"]) == 0, "docs/nodes.md is out of date: run scripts/node_reference.py"


def test_every_declared_parameter_of_every_node_is_in_the_reference() -> None:
    script = load_script()
    text = script.OUTPUT.read_text()
    for _, _, specs, _, _ in script.NODES:
        for spec in specs:
            assert f"| `{spec.name}` |" in text, spec.name
    for spec in (*script.LOOP_SPECS, *script.EXPERIMENT_SPECS):
        assert f"| `{spec.name}` |" in text, spec.name
