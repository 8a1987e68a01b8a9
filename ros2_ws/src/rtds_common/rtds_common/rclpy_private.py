"""The private rclpy paths rtds uses, in one place, for the rclpy versions they were tested with.

* ``new_wait_set``, ``fill_wait_set``, ``take_raw``, ``take_request`` and ``RCLError`` (what the bindings
  raise): rclpy's wait-set binding (``rclpy.impl.implementation_singleton.rclpy_implementation``) and the
  binding objects behind a subscription, service, guard condition and context (their ``handle``). The lean
  receive loop (``rtds_common.runtime.LeanLoop``) waits on raw subscriptions with them and takes each message
  with its message info. Of rclpy's public executors, SingleThreadedExecutor costs 2.7x the round trip, and the
  experimental EventsExecutor, as fast, raises SystemError for a raw subscription whose callback takes the message
  info (BENCHMARKS.md row 6p, bench/message_info_probe.py, docs/performance.md).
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

#: what the bindings raise, e.g. for a call on a context shut down meanwhile
RCLError = _rclpy.RCLError


def new_wait_set(context: Any, subscriptions: int, guard_conditions: int, services: int) -> Any:
    """A wait set of the context (an rclpy ``Context``) with room for that many entities of each kind."""
    return _rclpy.WaitSet(subscriptions, guard_conditions, 0, 0, services, 0, context.handle)


def fill_wait_set(wait_set: Any, subscriptions: list[Any], services: list[Any], guard_condition: Any) -> None:
    """The wait set's entities, in order (entity i of a kind is the i-th one given: ``wait_set.is_ready(kind, i)``
    asks by that index)."""
    wait_set.clear_entities()
    for subscription in subscriptions:
        wait_set.add_subscription(subscription.handle)
    for service in services:
        wait_set.add_service(service.handle)
    wait_set.add_guard_condition(guard_condition.handle)


def take_raw(subscription: Any) -> tuple[bytes, Any] | None:
    """The next message of a raw subscription (its serialized bytes and message info), or None."""
    taken: tuple[bytes, Any] | None = subscription.handle.take_message(subscription.msg_type, True)
    return taken


def take_request(service: Any) -> tuple[Any, Any] | None:
    """The next request of a service (the request and its header), or None."""
    taken: tuple[Any, Any] | None = service.handle.service_take_request(service.srv_type.Request)
    return taken


def parameter_overrides(node: Any) -> dict[str, Any]:
    """{name: value} of every parameter override the node was started with (declared or not)."""
    return {name: parameter.value for name, parameter in node._parameter_overrides.items()}
