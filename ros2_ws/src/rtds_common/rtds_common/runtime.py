"""Node runtime shared by the rtds nodes: declared parameters, the lean receive loop, main().

* ``ParameterSpec`` / ``declare_parameters``: every tunable is a declared ROS parameter with a
  description and a range; a value out of range or of the wrong type makes the node refuse to start
  with one line naming the parameter (exit status 2).
* ``LeanLoop``: waits on the node's raw (serialized) subscriptions and the SIGINT/SIGTERM guard condition
  with one rcl wait set and drains every ready subscription before waiting again. rclpy's
  SingleThreadedExecutor costs ~0.8 ms per 3-hop round trip here against ~0.35-0.45 ms for this loop
  (BENCHMARKS.md, bare ring), which is why the loop topics use it. Parameters are read at start-up. The
  node's services (parameters, lifecycle) are answered by the same loop, which waits on them at least every
  ``SERVICE_WAIT_PERIOD_S``, not at every wait: each entity in a wait set costs every wait.
* ``enter_fifo_scheduling``: SCHED_FIFO for every thread of the process (the real-time nodes, the recorder).
* ``run_node``: rclpy init, construction, then either (``autostart``, the default) configure, one run and a clean
  exit (refusal on bad parameters: exit 2), or (managed) the node waits for lifecycle transitions
  (``rtds_common.run_lifecycle.RunLifecycle.serve_managed``).
"""

from __future__ import annotations

import faulthandler
import gc
import math
import os
import sys
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerGuardCondition
from rclpy.utilities import try_shutdown

from rtds_common.qos import DIAGNOSTICS_QOS, LOOP_QOS
from rtds_common.rclpy_private import (
    RCLError,
    fill_wait_set,
    new_wait_set,
    parameter_overrides,
    take_raw,
    take_request,
)
from rtds_common.topics import DIAGNOSTICS
from rtds_core.parameters import read_ros_parameter_file
from rtds_core.validation import ParameterError

RawHandler = Callable[[bytes], None]
#: a handler that also gets the middleware's message info (a dict: ``source_timestamp`` and
#: ``received_timestamp``, ns of the system clock, the latter taken when the DDS layer received the message)
RawInfoHandler = Callable[[bytes, dict[str, Any]], None]


def enter_fifo_scheduling(priority: int) -> str:
    """Give every thread of this process (its own and the DDS threads it waits on) SCHED_FIFO at
    ``priority`` (1-98; 0 = normal scheduling, SCHED_OTHER); threads and processes made later inherit it.
    Returns the policy in effect ("fifo N" or "other"); raises OSError (e.g. PermissionError without
    CAP_SYS_NICE)."""
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    for tid in os.listdir("/proc/self/task"):
        os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
    return f"fifo {priority}" if priority else "other"


@dataclass(frozen=True)
class ParameterSpec:
    """A declared ROS parameter: name (dotted), default, description, optional [low, high] range.

    ``default`` None: not set unless given, of any type (a list, say: the consumer validates it)."""

    name: str
    default: float | int | str | bool | None
    description: str
    low: float | None = None
    high: float | None = None

    def check(self, value: object) -> None:
        """ParameterError, one line naming the parameter, for a number that is not finite or outside [low, high]
        (what a declare or set_parameters refuses; the node refuses the same values its callers check here)."""
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return
        if not math.isfinite(value):
            raise ParameterError(f"parameter {self.name} must be finite, got {value!r}")
        if self.low is not None and self.high is not None and not self.low <= value <= self.high:
            raise ParameterError(f"parameter {self.name} = {value!r} is outside [{self.low:g}, {self.high:g}]")


def declare_parameters(node: Node, specs: Sequence[ParameterSpec]) -> dict[str, Any]:
    """Declare all ``specs`` (with ranges) and return their values; ParameterError names a bad one."""
    values: dict[str, Any] = {}
    for spec in specs:
        descriptor = ParameterDescriptor(description=spec.description)
        if spec.default is None:
            descriptor.dynamic_typing = True
        elif isinstance(spec.default, (bool, str)):
            pass
        elif isinstance(spec.default, int):
            if spec.low is not None and spec.high is not None:
                descriptor.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
        elif spec.low is not None and spec.high is not None:
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
        try:
            if node.has_parameter(spec.name):  # a managed node's next configure: the value in effect (set_parameters
                value = node.get_parameter(spec.name).value  # checked it against the same range)
            else:
                value = node.declare_parameter(spec.name, spec.default, descriptor).value
        except InvalidParameterValueException:
            spec.check(parameter_overrides(node).get(spec.name))
            raise ParameterError(f"parameter {spec.name} is outside [{spec.low:g}, {spec.high:g}]") from None
        except (InvalidParameterTypeException, ParameterUninitializedException) as error:
            raise ParameterError(f"parameter {spec.name} has the wrong type: {error}") from None
        if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        spec.check(value)
        values[spec.name] = value
    return values


#: the longest a service request waits for the loop (s): the loop's waits include its services this often
SERVICE_WAIT_PERIOD_S = 0.01


class LeanLoop:
    """Receive loop over raw subscriptions: wait once, drain all ready subscriptions, repeat."""

    def __init__(self, node: Node) -> None:
        self._node = node
        # (subscription, handler, whether the handler also takes the message info)
        self._subscriptions: list[tuple[Any, Callable[..., None], bool]] = []
        self._polled: list[tuple[Any, Callable[..., None], bool]] = []  # subscriptions that do not wake the loop
        self._guard = SignalHandlerGuardCondition(context=node.context)
        self._wait_set: Any = None  # subscriptions and the guard
        self._service_wait_set: Any = None  # the same and the services
        self._services_due = 0.0  # monotonic time from which the next wait includes the services
        self._services: list[tuple[Any, Callable[[Any, Any], Any]]] = []  # (rclpy Service, handler)
        self._closed = False
        # pin_writers: subscription -> (writers matched then, their GIDs); inputs refused since a writer was added
        self._pinned: dict[Any, tuple[int, set[str]]] | None = None
        self._on_new_writer: Callable[[str, str], None] | None = None
        self._refused: set[Any] = set()
        self._intruders: dict[tuple[str, str], str] = {}  # (topic, GID) -> who, of the writers added since
        self._named_at = 0.0  # when the graph was last asked for the intruders' node names
        self.discarded = 0  # messages taken on a refused input and not handled
        self._unpinned: set[Any] = set()  # subscriptions that are not loop inputs (subscribe_raw_with_info)

    def subscribe_raw(self, msg_type: Any, topic: str, handler: RawHandler, qos: QoSProfile = LOOP_QOS,
                      wake: bool = True) -> None:
        """Subscribe (loop QoS unless given); ``handler`` gets the CDR bytes of each message. ``wake=False``: its
        messages do not wake the loop; they are taken at every wake-up (a message of another subscription, a
        service request or the timeout), before anything else is handled."""
        self._subscribe(msg_type, topic, handler, False, qos, wake)

    def subscribe_raw_with_info(self, msg_type: Any, topic: str, handler: RawInfoHandler,
                                qos: QoSProfile = LOOP_QOS, pinned: bool = True) -> None:
        """Like ``subscribe_raw``; ``handler`` also gets the message info (its reception time stamp does not
        include how long the message then waited for this process to take it). ``pinned=False``: a topic with
        many writers by design (clock_sync), left out of ``pin_writers`` and ``inputs_matched``."""
        self._subscribe(msg_type, topic, handler, True, qos)
        if not pinned:
            self._unpinned.add(self._subscriptions[-1][0])

    def _subscribe(self, msg_type: Any, topic: str, handler: Callable[..., None], with_info: bool,
                   qos: QoSProfile, wake: bool = True) -> None:
        subscription = self._node.create_subscription(msg_type, topic, lambda _msg: None, qos, raw=True)
        (self._subscriptions if wake else self._polled).append((subscription, handler, with_info))
        self._wait_set = self._service_wait_set = None

    def serve(self, srv_type: Any, name: str, handler: Callable[[Any, Any], Any]) -> None:
        """A service answered from this loop (rclpy's executor does not run here): ``handler(request,
        response)`` fills and returns the response."""
        service = self._node.create_service(srv_type, name, handler)
        self._services.append((service, handler))
        self._wait_set = self._service_wait_set = None

    def adopt(self, services: Sequence[Any]) -> None:
        """Also answer these existing rclpy services (e.g. a managed node's lifecycle services) with their own
        callbacks."""
        self._services.extend((service, service.callback) for service in services)
        self._wait_set = self._service_wait_set = None

    def _writers(self, subscription: Any) -> dict[str, str]:
        """{GID: "node NAMESPACE/NAME (DDS gid GID)"} of the writers the graph knows on the subscription's topic."""
        writers = {}
        for info in self._node.get_publishers_info_by_topic(subscription.topic_name):
            gid = ".".join(f"{byte:02x}" for byte in info.endpoint_gid)
            if info.node_name.startswith("_NODE_NAME_UNKNOWN"):  # its node's announcement has not arrived yet
                writers[gid] = f"a writer of an unnamed node (DDS gid {gid})"
            else:
                writers[gid] = f"node {info.node_namespace.rstrip('/')}/{info.node_name} (DDS gid {gid})"
        return writers

    def _name_intruders(self, subscription: Any) -> None:
        """Note the writers added since pin_writers on a refused input, with their node names once the graph has
        them (a writer's node announcement can come after the writer): asked at most every 0.1 s, until named."""
        now, topic = time.monotonic(), subscription.topic_name
        known = [who for (on, _), who in self._intruders.items() if on == topic]
        if now - self._named_at < 0.1 or (known and not any("unnamed" in who for who in known)):
            return
        self._named_at = now
        assert self._pinned is not None
        for gid, who in self._writers(subscription).items():
            if gid not in self._pinned[subscription][1]:
                self._intruders[(topic, gid)] = who

    def refused_writers(self) -> list[str]:
        """The writers added since pin_writers on the refused inputs, as last named: for the final report."""
        return [f"{topic}: {who}" for (topic, _), who in sorted(self._intruders.items())]

    def pin_writers(self, on_new_writer: Callable[[str, str], None]) -> None:
        """From now on each input obeys the writers it has at its first take (called once the peers are matched,
        before the run: the first message then is the upstream peer's start probe, from the writer the run uses;
        a peer that rebuilt its writers for a new run has announced the old one's end before the new one's start).

        Rclpy's message info does not say which writer sent a message, but a reader only receives from the
        writers it has matched, and it counts them: more than one at the first take, or a count above the pinned
        one at a later take, means another writer (an intruder on a shared network) may have sent what is queued.
        ``on_new_writer(topic, who)`` is then called once, before any of that input's messages is handled, and
        from then on the input's messages are taken and discarded (``discarded``)."""
        self._pinned, self._on_new_writer, self._refused = {}, on_new_writer, set()

    def _admit(self, subscription: Any) -> bool:
        """False when ``subscription`` is refused (more than one writer, or another writer since its first take)."""
        if subscription in self._unpinned:
            return True
        if subscription in self._refused:
            return False
        assert self._pinned is not None and self._on_new_writer is not None
        count = int(subscription.get_publisher_count())
        pinned = self._pinned.get(subscription)
        if pinned is None:  # the first take: its writers are the run's
            self._pinned[subscription] = (1, set(self._writers(subscription)) if count <= 1 else set())
            if count <= 1:
                return True
        elif count <= pinned[0]:
            return True
        self._refused.add(subscription)
        self._named_at = 0.0
        self._name_intruders(subscription)
        added = [who for (topic, _), who in self._intruders.items() if topic == subscription.topic_name]
        self._on_new_writer(subscription.topic_name, "; ".join(added) or "a writer not yet in the graph")
        return False

    def inputs_matched(self) -> bool:
        """Every subscription has matched at least one writer (DDS reader-side match, not the graph cache)."""
        return all(subscription.get_publisher_count() >= 1
                   for subscription, _, _ in self._subscriptions + self._polled if subscription not in self._unpinned)

    def spin_once(self, timeout_s: float) -> bool:
        """Wait up to timeout_s; handle every available message (and, at least every SERVICE_WAIT_PERIOD_S,
        every service request). False once shutdown was requested."""
        if not self._node.context.ok():
            return False
        now = time.monotonic()
        with_services = bool(self._services) and now >= self._services_due
        if with_services:
            self._services_due = now + SERVICE_WAIT_PERIOD_S
            if self._service_wait_set is None:
                self._service_wait_set = new_wait_set(self._node.context, len(self._subscriptions), 1,
                                                      len(self._services))
            wait_set = self._service_wait_set
        else:
            if self._wait_set is None:
                self._wait_set = new_wait_set(self._node.context, len(self._subscriptions), 1, 0)
            wait_set = self._wait_set
            if self._services:  # a wait without them ends by the time they are due
                timeout_s = min(timeout_s, self._services_due - now)
        # entity i of a kind is the i-th one added: readiness is asked by index (no lists of pointers per wait)
        fill_wait_set(wait_set, [subscription for subscription, _, _ in self._subscriptions],
                      [service for service, _ in self._services] if with_services else [], self._guard)
        wait_set.wait(max(0, int(timeout_s * 1e9)))
        if wait_set.is_ready("guard_condition", 0):
            return False
        for subscription, handler, with_info in self._polled:
            self._take_all(subscription, handler, with_info)
        if with_services:
            ready = [i for i in range(len(self._services)) if wait_set.is_ready("service", i)]
            if ready:
                self._answer(ready)
        for index, (subscription, handler, with_info) in enumerate(self._subscriptions):
            if wait_set.is_ready("subscription", index):
                self._take_all(subscription, handler, with_info)
        return True  # a shutdown meanwhile: the guard condition woke this wait, or the next call's check sees it

    def _take_all(self, subscription: Any, handler: Callable[..., None], with_info: bool) -> None:
        checked = self._pinned is None
        while True:
            taken = take_raw(subscription)
            if taken is None:
                return
            if not checked:  # once per take with something to take: the writers it may come from
                checked = True
                if not self._admit(subscription):
                    self._name_intruders(subscription)
                    self.discarded += 1
                    while take_raw(subscription) is not None:
                        self.discarded += 1
                    return
            if with_info:
                handler(taken[0], taken[1])
            else:
                handler(taken[0])

    def _answer(self, ready: list[int]) -> None:
        """Answer the requests of the services with these indices in ``_services``."""
        services = self._services
        for index in ready:
            service, handler = services[index]
            if not any(alive is service for alive in self._node.services):
                continue  # destroyed by an earlier handler (a lifecycle transition rebuilds a run's entities)
            while True:
                taken = take_request(service)
                if taken is None or taken[1] is None:
                    break
                request, header = taken
                service.send_response(handler(request, service.srv_type.Response()), header)

    def context_ok(self) -> bool:
        """False once shutdown was requested (SIGINT/SIGTERM)."""
        return bool(self._node.context.ok())

    def spin_until(self, done: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
        """Spin until ``done()`` (True) or timeout/shutdown (False)."""
        deadline = time.monotonic() + timeout_s
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0 or not self.spin_once(min(poll_s, remaining)):
                return done()
        return True

    def close(self) -> None:
        """Release the wait sets (they hold every subscription and service they waited on) before the node
        destroys them: left to the interpreter's exit, after the node and the context, a node with a service
        could hang at exit."""
        self._wait_set = self._service_wait_set = None
        if not self._closed:  # once (a managed node closes a run's loop when it destroys the run)
            self._closed = True
            self._guard.destroy()


def key_values(values: dict[str, Any]) -> list[KeyValue]:
    return [KeyValue(key=str(k), value=(f"{v:.9g}" if isinstance(v, float) else str(v))) for k, v in values.items()]


class DiagnosticsPublisher:
    """Publishes one DiagnosticStatus of this node on /diagnostics."""

    def __init__(self, node: Node, hardware_id: str) -> None:
        self._node = node
        self._hardware_id = hardware_id
        self._publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS, DIAGNOSTICS_QOS)

    def publish(self, level: bytes, message: str, values: dict[str, Any]) -> bool:
        """Publish; False (nothing sent) once SIGINT/SIGTERM has shut the context down: a final report
        must not turn a clean stop into a crash (the node's log line still carries it)."""
        status = DiagnosticStatus(level=level, name=self._node.get_fully_qualified_name(), message=message,
                                  hardware_id=self._hardware_id, values=key_values(values))
        array = DiagnosticArray(status=[status])
        array.header.stamp = self._node.get_clock().now().to_msg()
        if not self._node.context.ok():
            return False
        try:
            self._publisher.publish(array)
        except RCLError:  # the context was shut down between the check and the call
            return False
        return True

    def subscription_count(self) -> int:
        return int(self._publisher.get_subscription_count())

    def wait_for_all_acked(self, timeout_s: float) -> bool:
        if not self._node.context.ok():
            return False
        try:
            return bool(self._publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * 1e9))))
        except RCLError:
            return False


def _parameter_file_problem(arguments: Sequence[str]) -> str | None:
    """A --params-file that is missing or not a ROS 2 parameter file, as one line; None if all are fine."""
    for index, argument in enumerate(arguments[:-1]):
        if argument == "--params-file":
            try:
                read_ros_parameter_file(arguments[index + 1])
            except ParameterError as error:
                return str(error).splitlines()[0]
    return None


def node_help(program: str, doc: str | None) -> str:
    """What ``<node> --help`` prints: the usage, the node's module docstring (what it does, its topics), and
    where its parameters are set and described."""
    usage = (f"usage: {program} [-h] [--ros-args --params-file PRESET.yaml [-p NAME:=VALUE ...] "
             "[-r __ns:=/NAMESPACE]]")
    return "\n\n".join([usage, (doc or "").strip(),
                         "Parameters are ROS parameters: a preset (rtds_bringup/config/*.yaml) with --params-file, "
                         "single values with -p NAME:=VALUE. Each is declared with its description and range "
                         "(ros2 param describe on a running node; docs/ in the repository). A bad value is refused "
                         "with one line naming it (exit 2)."]) + "\n"


def _asks_for_help(arguments: Sequence[str]) -> bool:
    """-h/--help among the program's own arguments (before --ros-args; what follows it is ROS's)."""
    own = list(arguments[1:])
    if "--ros-args" in own:
        own = own[:own.index("--ros-args")]
    return "-h" in own or "--help" in own


def run_node(program: str, factory: Callable[[], Any], argv: Sequence[str] | None = None) -> int:
    """main() of an rtds node: ``--help`` (the usage and the node's module docstring, nothing started), refuse
    bad parameters in one line (exit 2), run, shut down cleanly."""
    arguments = list(argv) if argv is not None else sys.argv
    if _asks_for_help(arguments):
        print(node_help(program, sys.modules[factory.__module__].__doc__), end="", flush=True)
        return 0
    problem = _parameter_file_problem(arguments)
    if problem is not None:  # before rclpy.init, which would print rcl's own multi-line error
        print(f"{program}: error: {problem}", file=sys.stderr, flush=True)
        return 2
    faulthandler.enable(all_threads=True)  # a crash in the middleware still leaves the Python stacks in the log
    rclpy.init(args=arguments)
    node = None
    released: weakref.ref[Any] | None = None
    try:
        try:
            node = factory()
        except (ParameterError, ValueError) as error:
            print(f"{program}: error: {str(error).splitlines()[0]}", file=sys.stderr, flush=True)
            return 2
        status = _serve(program, node)
    except KeyboardInterrupt:
        status = 0
    finally:
        if node is not None:
            node.close()
            node.destroy_node()
            released = weakref.ref(node)
        node = None  # the last reference to the node: its handles, and with them the context's, go below
        try_shutdown()
        # the DDS participant and its threads end here, while the interpreter is whole, not in its teardown
        gc.collect()
    if released is not None and released() is not None:
        # A node the collector cannot free keeps its rcl node, so its participant is deleted by Fast DDS's static
        # destructors at exit, while rmw_fastrtps's graph thread still waits on it: a crash after a good run.
        print(f"{program}: error: the node was not freed after its shutdown (a reference the collector cannot "
              "reach), so its DDS participant would outlive the interpreter", file=sys.stderr, flush=True)
        return 1
    return status


def _serve(program: str, node: Any) -> int:
    """Run a made node as it asks: managed (it waits for its lifecycle transitions), a lifecycle loop node
    configured and activated here, or a plain node; its exit status."""
    if not getattr(node, "autostart", True):
        return int(node.serve_managed())
    if hasattr(node, "trigger_configure"):  # a lifecycle loop node: configure and activate it itself
        node.trigger_configure()
        if node.configure_exception is not None:
            raise node.configure_exception
        if node.configure_error is not None:
            print(f"{program}: error: {node.configure_error}", file=sys.stderr, flush=True)
            return 2
        node.trigger_activate()
        result = node.start_run()
    else:
        result = node.run()
    return int(result) if result is not None else 0
