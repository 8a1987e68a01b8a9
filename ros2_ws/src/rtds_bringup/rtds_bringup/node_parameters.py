"""The parameters running nodes hold, over the standard parameter services (what ``ros2 param dump`` reads):
``rtds_experiment --attach`` records those, not its own preset's, for a graph started elsewhere."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any


def running_parameters(nodes: Sequence[str], names: Iterable[str], timeout_s: float = 4.0) -> dict[str, Any]:
    """{name: value} of ``names`` as the running ``nodes`` (node names, e.g. "msd_node") hold them: each name
    from the first node that has it; names no node answered for are left out ({} when no node answers).
    Uses a node of its own in the current rclpy context (no executor touches the caller's nodes)."""
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.parameter import parameter_value_to_python

    wanted = set(names)
    found: dict[str, Any] = {}
    helper = rclpy.create_node("rtds_experiment_parameters")
    try:
        for node in nodes:
            missing = sorted(wanted - set(found))
            if not missing:
                break
            lister = helper.create_client(ListParameters, f"/{node}/list_parameters")
            getter = helper.create_client(GetParameters, f"/{node}/get_parameters")
            try:
                if not (lister.wait_for_service(timeout_sec=timeout_s) and getter.wait_for_service(timeout_sec=0.5)):
                    continue
                listed = lister.call_async(ListParameters.Request())
                rclpy.spin_until_future_complete(helper, listed, timeout_sec=timeout_s)
                if not listed.done() or listed.result() is None:
                    continue
                held = [name for name in missing if name in set(listed.result().result.names)]
                if not held:
                    continue
                values = getter.call_async(GetParameters.Request(names=held))
                rclpy.spin_until_future_complete(helper, values, timeout_sec=timeout_s)
                if values.done() and values.result() is not None:
                    for name, value in zip(held, values.result().values, strict=False):
                        found[name] = parameter_value_to_python(value)
            finally:
                helper.destroy_client(lister)
                helper.destroy_client(getter)
    finally:
        helper.destroy_node()
    return found
