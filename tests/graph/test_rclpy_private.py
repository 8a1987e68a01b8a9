"""rtds_common.rclpy_private, the one module that reaches into rclpy's internals, refuses an rclpy it was not tested
with, in one line naming both versions, gives the overrides a node was started with, and waits and takes as the
lean loop does."""

from __future__ import annotations

import importlib
import time
from importlib import metadata

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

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
    assert rclpy_private.RCLError is not None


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


def test_the_wait_set_and_the_takes_deliver_a_raw_message_and_a_request() -> None:
    """What LeanLoop does with them: a wait set over a raw subscription, a service and a guard condition wakes for a
    message and a request, by index, and the takes return the message's bytes and the request."""
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("private_paths", context=context)
        try:
            subscription = node.create_subscription(String, "private_paths_topic", lambda _: None, 10, raw=True)
            publisher = node.create_publisher(String, "private_paths_topic", 10)
            service = node.create_service(Trigger, "private_paths_service", lambda request, response: response)
            client = node.create_client(Trigger, "private_paths_service")
            guard = node.create_guard_condition(lambda: None)
            assert client.wait_for_service(timeout_sec=5.0)
            deadline = time.monotonic() + 5.0
            while subscription.get_publisher_count() < 1 and time.monotonic() < deadline:
                time.sleep(0.01)
            publisher.publish(String(data="bytes through the private path"))
            client.call_async(Trigger.Request())
            wait_set = rclpy_private.new_wait_set(context, 1, 1, 1)
            message = request = None
            while (message is None or request is None) and time.monotonic() < deadline:
                rclpy_private.fill_wait_set(wait_set, [subscription], [service], guard)
                wait_set.wait(100_000_000)
                assert not wait_set.is_ready("guard_condition", 0)
                if message is None and wait_set.is_ready("subscription", 0):
                    message = rclpy_private.take_raw(subscription)
                if request is None and wait_set.is_ready("service", 0):
                    request = rclpy_private.take_request(service)
            assert message is not None and request is not None
            assert deserialize_message(message[0], String).data == "bytes through the private path"
            assert isinstance(request[0], Trigger.Request)
            assert rclpy_private.take_raw(subscription) is None  # drained
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
