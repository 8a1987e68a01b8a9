"""rtds_common.rclpy_private, the one module that reaches into rclpy's internals, refuses an rclpy it was not tested
with, in one line naming both versions, and gives the overrides a node was started with."""

from __future__ import annotations

import importlib
from importlib import metadata

import pytest
import rclpy
from rclpy.parameter import Parameter

from rtds_common import rclpy_private

pytestmark = pytest.mark.unit  # an rclpy node in this process, no graph (tests/conftest.py)


def test_an_untested_rclpy_is_refused_at_import(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(metadata, "version", lambda name: "9.9.9")
    try:
        with pytest.raises(ImportError, match=r"rclpy 9\.9\.9 is installed, but the private rclpy paths of rtds "
                                              r"were tested with 7\.1\.6 only"):
            importlib.reload(rclpy_private)
    finally:
        monkeypatch.undo()
        importlib.reload(rclpy_private)
    assert rclpy_private.WaitSet is not None


def test_parameter_overrides_are_the_values_the_node_was_started_with() -> None:
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("overrides", context=context, parameter_overrides=[
            Parameter("driver_parameters.gain", value=2.5), Parameter("duration_s", value=3.0)])
        try:
            assert rclpy_private.parameter_overrides(node) == {"driver_parameters.gain": 2.5, "duration_s": 3.0}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
