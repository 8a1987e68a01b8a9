"""The private rclpy paths rtds uses, in one place, for the rclpy versions they were tested with.

* ``WaitSet`` and ``RCLError`` (what the bindings raise): rclpy's wait-set binding
  (``rclpy.impl.implementation_singleton.rclpy_implementation``). The lean receive loop
  (``rtds_common.runtime.LeanLoop``) waits on raw subscriptions with it, which rclpy's public executors cost
  several times more per message (docs/performance.md).
* ``parameter_overrides(node)``: the values a node was started with (``--ros-args -p``, ``--params-file``),
  before or without a declaration. rclpy keeps them in ``Node._parameter_overrides`` and has no public
  accessor. Used to name the refused value of a parameter out of its range, and for beam_node's
  ``driver_parameters.*``, whose names only the lab driver knows.

Importing this module checks the installed rclpy against ``TESTED_RCLPY`` and raises ImportError with one line
naming both on any other: an rclpy upgrade must be tested here before it runs the nodes.
"""

from __future__ import annotations

from importlib import metadata
from typing import Any

#: the rclpy wheels (distribution ``ros-rclpy``) these paths were tested with
TESTED_RCLPY = ("7.1.6",)


def _installed_rclpy() -> str:
    try:
        return metadata.version("ros-rclpy")
    except metadata.PackageNotFoundError:  # an apt/source ROS install: rclpy's own distribution name
        return metadata.version("rclpy")


_INSTALLED = _installed_rclpy()
if _INSTALLED not in TESTED_RCLPY:
    raise ImportError(f"rtds_common.rclpy_private: rclpy {_INSTALLED} is installed, but the private rclpy paths of "
                      f"rtds were tested with {', '.join(TESTED_RCLPY)} only: test them with it and add it to "
                      "TESTED_RCLPY")

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # noqa: E402

WaitSet = _rclpy.WaitSet
#: what the bindings raise, e.g. for a call on a context shut down meanwhile
RCLError = _rclpy.RCLError


def parameter_overrides(node: Any) -> dict[str, Any]:
    """{name: value} of every parameter override the node was started with (declared or not)."""
    return {name: parameter.value for name, parameter in node._parameter_overrides.items()}
