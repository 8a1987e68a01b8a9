"""The lifecycle of a loop node: configure/activate/deactivate/cleanup/shutdown, and the runs they start and stop.

A loop node is a managed (lifecycle) node: each configure builds one run from the parameters (its publishers,
subscriptions and services, which a cleanup destroys again), each activate starts that run, a deactivate during it
is a deliberate safe stop. With ``autostart`` (the default) ``rtds_common.runtime.run_node`` drives the transitions
itself for one run; else a lifecycle manager does and the process serves runs until shutdown (``serve_managed``).
"""

from __future__ import annotations

import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from rtds_common.runtime import DiagnosticsPublisher, LeanLoop, ParameterSpec, declare_parameters
from rtds_core.validation import ParameterError

#: after the shutdown transition: how long the node still serves (its answer reaches the caller) before it ends
SHUTDOWN_ANSWER_LINGER_S = 0.25

AUTOSTART_SPEC = ParameterSpec(
    "autostart", True, "configure and activate at start-up, run once and exit (false: a managed lifecycle node that "
    "waits for configure/activate/deactivate/cleanup/shutdown and serves runs until shutdown)")


class RunLifecycle(LifecycleNode):
    """The lifecycle transitions of a loop node; subclasses implement ``configure_run()`` and ``run()``.

    Lifecycle (``lifecycle_msgs`` services ``~/change_state``, ``~/get_state``, ...):
    * configure: ``configure_run()`` declares and validates the parameters (a bad one fails the transition with a
      one-line reason, logged and on /diagnostics; the node stays unconfigured) and builds the run: steppers,
      publishers, subscriptions, services.
    * activate: start the run (``run()``: wait for the peers, start handshake, loop). A second activate rebuilds
      the run from the parameters first (a run starts from rest); ``activation_refusal()`` may refuse it (the
      transfer node while its emergency stop is latched).
    * deactivate during a run: a safe stop (``on_stop_request()``: the transfer node ramps the actuator to
      safety.safe_position, the others end their run); after a run: nothing to stop.
    * cleanup: destroy the run's entities; shutdown: end the process.
    With ``autostart`` (the default: ``ros2 run`` alone runs a test) the node configures and activates itself,
    runs once and exits (exit status 2 on a bad parameter). With ``autostart:=false`` a lifecycle manager
    (rtds_experiment --managed, or ``ros2 lifecycle set``) drives it, and the process serves runs until shutdown.
    """

    loop: LeanLoop  # the run's receive loop (built by ``configure_run``)

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.autostart = bool(declare_parameters(self, (AUTOSTART_SPEC,))["autostart"])
        self.diagnostics = DiagnosticsPublisher(self, name)
        #: the lifecycle services: answered in the run's loop too (a deactivate during a run is a safe stop)
        self.lifecycle_services = [s for s in self.services if "/" + name + "/" in s.srv_name
                                   and s.srv_type.__module__.startswith("lifecycle_msgs")]
        #: the parameter services (ros2 param get/list/describe on a running node): answered by every loop of
        #: the node, the run's too; a value set during a run takes effect at the next configure
        self.parameter_services = [s for s in self.services if s.srv_type.__module__.startswith("rcl_interfaces")]
        self.configure_error: str | None = None  # the last configure's one-line refusal
        self.configure_exception: Exception | None = None  # ... or the unexpected error (autostart re-raises it)
        self.stop_requested: str | None = None  # a deactivate (or shutdown) during the run: why it stopped
        self.running = False
        self.runs = 0  # runs started by this process
        self._fresh = False  # built and not yet run
        self._built: tuple[set[Any], set[Any], set[Any]] | None = None  # entities before the build (kept)
        self._activation_pending = False
        self._shutdown_requested = False
        self.entities_version = 0  # changes whenever the run's entities are built or destroyed
        #: managed: answers the lifecycle services while the node waits for its peers (without taking messages)
        self.service_loop = LeanLoop(self)
        self.service_loop.adopt(self.parameter_services + self.lifecycle_services)

    def build_run(self) -> None:
        """Build everything one run needs (``configure_run()``), noting the entities that were there before so that
        ``destroy_run`` removes only the run's own."""
        self._built = (set(self.publishers), set(self.subscriptions), set(self.services))
        self.entities_version += 1
        self.configure_run()
        self._fresh = True

    def configure_run(self) -> None:
        """Read and validate the parameters and build the run's entities (raises ParameterError or ValueError with
        a one-line reason on a bad parameter)."""
        raise NotImplementedError

    def destroy_run(self) -> None:
        """Destroy what ``build_run`` made (the lifecycle services, parameters and /diagnostics stay)."""
        if self._built is None:
            return
        publishers, subscriptions, services = self._built
        self._built = None
        self.entities_version += 1
        if hasattr(self, "loop"):
            self.loop.close()
        for publisher in [p for p in self.publishers if p not in publishers]:
            self.destroy_publisher(publisher)
        for subscription in [s for s in self.subscriptions if s not in subscriptions]:
            self.destroy_subscription(subscription)
        for service in [s for s in self.services if s not in services]:
            self.destroy_service(service)
        self._fresh = False

    # --- lifecycle transitions (called by rclpy's state machine, from a served change_state or trigger_*)
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.configure_error = self.configure_exception = None
        try:
            self.build_run()
        except Exception as error:  # a refusal, never an exception into rclpy's state machine (it hides it)
            if isinstance(error, (ParameterError, ValueError)):
                self.configure_error = str(error).splitlines()[0]
            else:
                self.configure_exception = error
                self.configure_error = f"{type(error).__name__}: {error}".splitlines()[0]
            if not self.autostart:  # (autostart: main() prints it, as the one line of a refusal to start)
                self.get_logger().error(f"configure refused: {self.configure_error}")
            self.diagnostics.publish(DiagnosticStatus.ERROR, f"configure refused: {self.configure_error}", {})
            self.diagnostics.wait_for_all_acked(2.0)  # before the manager hears of the refusal
            self.destroy_run()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        refusal = self.activation_refusal()
        if refusal is None and not self._fresh:  # a run was made since the configure: a new one from rest
            self.destroy_run()
            if self.on_configure(state) != TransitionCallbackReturn.SUCCESS:
                refusal = f"rebuilding the run failed: {self.configure_error}"
        if refusal is not None:
            self.get_logger().error(f"activate refused: {refusal}")
            self.diagnostics.publish(DiagnosticStatus.ERROR, f"activate refused: {refusal}", {})
            self.diagnostics.wait_for_all_acked(2.0)
            return TransitionCallbackReturn.FAILURE
        self._fresh = False
        self._activation_pending = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.running and self.stop_requested is None:
            self.stop_requested = "deactivated"
            self.get_logger().warning("deactivated during the run: safe stop")
            self.on_stop_request()
        self._activation_pending = False
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.destroy_run()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._shutdown_requested = True
        if self.running and self.stop_requested is None:
            self.stop_requested = "deactivated (shutdown)"
            self.on_stop_request()
        return TransitionCallbackReturn.SUCCESS

    def activation_refusal(self) -> str | None:
        """Why the node cannot start a run now (None: it can)."""
        return None

    def on_stop_request(self) -> None:
        """A deactivate during the run (``stop_requested`` is set): the run loops check it; the transfer node
        also starts its safe ramp here."""

    def serve_managed(self) -> int:
        """Managed (``autostart:=false``): answer lifecycle (and parameter, and the run's) services, start a run
        at each activate, until shutdown (exit 0) or SIGINT."""
        self.get_logger().info("unconfigured: waiting for lifecycle transitions (configure, activate)")
        idle: LeanLoop | None = None
        version = -1
        try:
            while not self._shutdown_requested:
                if idle is None or version != self.entities_version:  # served: every service the node has now
                    if idle is not None:
                        idle.close()
                    idle, version = LeanLoop(self), self.entities_version
                    idle.adopt(list(self.services))
                if not idle.spin_once(0.1):
                    break
                if self._activation_pending:
                    self.start_run()
            if idle is not None and self._shutdown_requested:
                # the shutdown's answer is sent, not yet taken: a participant deleted now takes it along, and the
                # caller (rtds_experiment, ros2 lifecycle set) waits for it until its timeout
                linger_until = time.monotonic() + SHUTDOWN_ANSWER_LINGER_S
                while time.monotonic() < linger_until and idle.spin_once(0.02):
                    pass
        finally:
            if idle is not None:
                idle.close()
        return 0

    def start_run(self) -> int:
        """One run of the activated node (its exit status: 0 finished or deliberately stopped, 1 failed)."""
        self._activation_pending = False
        self.running, self.runs = True, self.runs + 1
        try:
            return self.run()
        finally:
            self.running = False

    def run(self) -> int:
        raise NotImplementedError
