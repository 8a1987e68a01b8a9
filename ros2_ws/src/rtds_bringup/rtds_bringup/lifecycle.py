"""A small lifecycle manager: drives managed loop nodes through lifecycle_msgs/srv/ChangeState and GetState.

What ``ros2 lifecycle set NODE TRANSITION`` / ``ros2 lifecycle get NODE`` do on a full ROS 2 install, for
rtds_experiment --managed (and the tests). Transitions go by label: ``configure``, ``activate``,
``deactivate``, ``cleanup``, ``shutdown``. Each call waits for the node's answer (the node runs the transition's
callback before it answers: after ``activate`` the node has built its run and is starting it).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

#: a transition's answer can wait for a run's entities to be rebuilt; a stalled host answers late
CALL_TIMEOUT_S = 20.0


class LifecycleManager:
    """Clients of ``/<node>/change_state`` and ``/<node>/get_state`` on their own rclpy node (spun only while a
    call waits: the caller's own loop, e.g. a recorder, is not an executor)."""

    def __init__(self, node_names: Sequence[str], node_name: str = "rtds_experiment_lifecycle") -> None:
        import rclpy
        from lifecycle_msgs.srv import ChangeState, GetState

        self._rclpy = rclpy
        self._change_state, self._get_state = ChangeState, GetState
        self.node = rclpy.create_node(node_name)
        self.names = list(node_names)
        self._change = {name: self.node.create_client(ChangeState, f"/{name}/change_state") for name in self.names}
        self._state = {name: self.node.create_client(GetState, f"/{name}/get_state") for name in self.names}
        self._reset: Any = None  # the transfer node's safety_reset client (made at the first reset)
        self.log: list[tuple[str, str, bool]] = []  # (node, transition, success) in call order

    def wait_for_services(self, timeout_s: float) -> list[str]:
        """Wait until every node's lifecycle services are there; returns the nodes still missing."""
        return [name for name in self.names if not (self._change[name].wait_for_service(timeout_sec=timeout_s)
                                                    and self._state[name].wait_for_service(timeout_sec=timeout_s))]

    def _call(self, client: Any, request: Any, timeout_s: float, stop: Callable[[], bool] | None = None) -> Any:
        """The service's response, or None after ``timeout_s`` (or once ``stop()`` is true)."""
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done() and (remaining := deadline - time.monotonic()) > 0:
            self._rclpy.spin_until_future_complete(self.node, future, timeout_sec=min(remaining, 0.05))
            if stop is not None and stop():
                break
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def change(self, name: str, transition: str, timeout_s: float = CALL_TIMEOUT_S,
               exited_cleanly: Callable[[], bool] | None = None) -> bool:
        """Request ``transition`` (a label) of node ``name``; True when the node reports success. For ``shutdown``,
        ``exited_cleanly`` (its process ended with status 0) also counts as success: a node finalized by it ends
        its process, and the answer may go down with its participant before it reached this client."""
        request = self._change_state.Request()
        request.transition.label = transition
        ended = exited_cleanly if transition == "shutdown" else None
        response = self._call(self._change[name], request, timeout_s, ended)
        success = bool(response is not None and response.success) or (response is None and ended is not None
                                                                         and ended())
        self.log.append((name, transition, success))
        return success

    def change_all(self, names: Sequence[str], transition: str) -> list[str]:
        """``change`` each of ``names`` in that order; returns the nodes that refused."""
        return [name for name in names if not self.change(name, transition)]

    def state(self, name: str, timeout_s: float = CALL_TIMEOUT_S) -> str:
        """The node's state label (``unconfigured``, ``inactive``, ``active``, ...; ``?`` without an answer)."""
        response = self._call(self._state[name], self._get_state.Request(), timeout_s)
        return str(response.current_state.label) if response is not None else "?"

    def safety_reset(self, timeout_s: float = CALL_TIMEOUT_S) -> tuple[bool, str]:
        """Call the transfer node's ``safety_reset`` (std_srvs/Trigger): (accepted, its message)."""
        from std_srvs.srv import Trigger

        from rtds_common.topics import SAFETY_RESET

        if self._reset is None:
            self._reset = self.node.create_client(Trigger, SAFETY_RESET)
            if not self._reset.wait_for_service(timeout_sec=timeout_s):
                return False, f"no {SAFETY_RESET} service"
        response = self._call(self._reset, Trigger.Request(), timeout_s)
        if response is None:
            return False, "no answer"
        self.log.append(("transfer_node", "safety_reset", bool(response.success)))
        return bool(response.success), str(response.message)

    def close(self) -> None:
        self.node.destroy_node()
