"""``fuzzy_fl_controller`` node: (fuzzy) feedback linearization of the truss over ROS.

Subscribes ``truss/state``, publishes ``truss/force_command`` and
``truss/controller_status`` (relative to the node's namespace) at the control rate
200 Omega/pi per unit tau:

* lockstep: answers every state that has ``command_requested`` set, with the command for
  that step index (stamped with the state's stamp). A repeated request for a step already
  answered gets the same command again, without a second control (or adaptation) step.
* realtime: a control loop on a thread of its own (:class:`RateLoop`, as ros2_control's;
  SCHED_FIFO at ``thread_priority``) runs at the control period of ROS time, so it follows
  ``/clock`` under ``use_sim_time``, and computes the force from the newest state received
  (latest-state semantics); a late tick takes the samples it missed (at most
  ``control_timing.MAX_CATCH_UP``), so the average rate holds, and counts a late cycle. A
  sample on the state already controlled (with no parameter changed since) publishes that
  control step's output again, without a second control (or adaptation) step. The executor
  thread receives the states and serves parameters and diagnostics.

The two timings are :mod:`fuzzy_fl_controller.control_timing`.

Safety (:mod:`fuzzy_fl_controller.core.safety`): a non-finite state or one outside
``state_bounds`` is rejected; a lockstep request carrying it is answered with the safe command
(zero force, the reason in the status's ``fault``), and in realtime it does not count as a
fresh state. In realtime, while no valid state came for ``state_timeout`` wall seconds the
controller publishes the safe command every control period; it resumes with the next valid
state. A state whose step index is older than the newest one is out of order and ignored,
unless the states had lapsed (a restarted plant starts again at step 0). Every rejected
input is counted; the counters go to ``/diagnostics`` every second and to the log at
shutdown.

A lifecycle node (:mod:`truss_runtime.managed_node`): configure builds the control law and
the topics, activate starts answering (lockstep) or the control loop (realtime). Deactivate
and a stop (SIGINT, SIGTERM, the shutdown transition) from active publish one safe command
(zero force, fault ``controller_stopped``) for the step it was controlling (realtime: the
newest state's; lockstep: an open request's, if any), and an inactive controller publishes
no commands (the plant's watchdog then applies ``safe_force``). A fault (an exception in a
tick or a callback, a control thread that died) publishes one safe command (zero force, fault
``controller_fault``) where it can, reports ERROR on ``/diagnostics`` and ends the node
``unconfigured`` (on_error).

``mode``, ``lambda``, ``fuzzy_outputs``, ``state_bounds`` (and the adaptation and
saturation parameters) can be changed while running; invalid values are rejected with the
reason. Every registered law's parameters are declared at start (``LAW.PARAM``); a control-law
plugin that cannot be loaded ends the node there, exit code 2, with one line naming the
plugin, its entry point and the reason (:class:`~fuzzy_fl_controller.core.laws.PluginError`).
"""

import threading
import time

from fuzzy_fl_controller.control_timing import TIMING
from fuzzy_fl_controller.core.controller import (
    Controller,
    ControllerConfig,
    ControlOutput,
    controller_params,
)
from fuzzy_fl_controller.core.laws import PluginError
from fuzzy_fl_controller.core.safety import SafeController
from fuzzy_fl_controller.parameters import controller_node_params
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
from truss_runtime.contract import (
    COMMAND,
    LATEST_QOS,
    STATE,
    STATUS,
    FlowControlledPublisher,
    stamp_to_ns,
    wait_for_all_acked,
)
from truss_runtime.managed_node import ManagedNode
from truss_runtime.params import pick
from truss_runtime.spin import StartupError, spin_node
from truss_runtime.watchdog import Watchdog

SAFE_COMMAND_ACK_TIMEOUT = 0.25  # s: the fault path's safe command waits for its readers
FAULT_COUNTERS = ('states_non_finite', 'states_out_of_bounds', 'states_out_of_order',
                  'safe_commands', 'state_lapses', 'late_cycles')


def _check_controller(values: dict) -> None:
    ControllerConfig.from_dict(pick(controller_params(), values))




class FuzzyFLControllerNode(ManagedNode):
    """The controller, a lifecycle node; see the module docstring for the two time modes."""

    def __init__(self):
        try:
            specs = controller_node_params()          # loads the plugins
        except PluginError as exc:
            raise StartupError(str(exc)) from None
        super().__init__('fuzzy_fl_controller', specs, _check_controller)
        # realtime: held by the control thread for a sample, by the executor thread for a state
        # or a parameter change
        self.lock = threading.Lock()
        self.counters = dict(commands=0, repeated_requests=0, saturated=0,
                             **{k: 0 for k in FAULT_COUNTERS})
        self.timing = None
        self.command_pub = self.status_pub = self.state_sub = None
        self.controller = self.safe = None
        self.parameter_generation = 0     # counts run-time parameter changes
        self.start_managed(self.counters, FAULT_COUNTERS, live=self._publisher_counters)

    def _publisher_counters(self) -> dict:
        return {'commands_dropped': self.command_pub.dropped if self.command_pub else 0,
                'statuses_dropped': self.status_pub.dropped if self.status_pub else 0}

    # --- lifecycle ----------------------------------------------------------------------
    def configure(self, p: dict) -> None:
        """Build the control law, its safety wrapper and the topics."""
        self.controller = Controller.from_dict(pick(controller_params(), p))
        self.safe = SafeController(self.controller, p['state_bounds'])
        self.state_watchdog = Watchdog(p['state_timeout'])
        self.newest_step = -1
        self.newest_stamp_ns = -1
        self.last_command = None
        lockstep = p['time_mode'] == 'lockstep'
        self.timing = TIMING[p['time_mode']](self)
        self.command_pub = FlowControlledPublisher(
            self.create_publisher(ForceCommand, COMMAND.name, COMMAND.qos), wait=lockstep)
        self.status_pub = FlowControlledPublisher(
            self.create_publisher(ControllerStatus, STATUS.name, STATUS.qos), wait=lockstep)
        # newest state only: lockstep's request is the last state before the plant waits
        self.state_sub = self.create_subscription(TrussState, STATE.name,
                                                  self.guarded(self._on_state), LATEST_QOS)
        self.get_logger().info(
            f"{p['time_mode']}: mode {self.controller.config.mode}, control period "
            f'{self.controller.config.control_period:.6g} tau')

    def activate(self) -> None:
        self.timing.start()

    def deactivate(self) -> None:
        """Stop controlling, with one safe command where it can be published.

        When the node was controlling (the step of the open request in lockstep, of the
        newest state in realtime): fault ``controller_fault`` after a fault,
        ``controller_stopped`` on a deactivate or a stop (the latter not counted in
        ``safe_commands``: no fault). Then it waits for the subscribers' acknowledgment of
        it, at most SAFE_COMMAND_ACK_TIMEOUT seconds in all: release (cleanup, on_error, the
        shutdown) destroys the publishers, and a reliable writer destroyed at once takes the
        samples not yet delivered with it, so the plant would not get the safe command
        (tests/test_fault_path.py, tests/test_stops.py). Readers acknowledge on the writer's
        heartbeat (every 50 ms with config/fastdds_profiles.xml; Fast DDS's default 3 s would
        make the wait run out).
        """
        if self.timing is None:
            return
        step = self.timing.safe_command_step()
        self.timing.stop()
        if step is not None and self.command_pub:
            faulted = self.fault_reason is not None
            try:
                self.publish_output(
                    self.safe.safe('controller_fault' if faulted else 'controller_stopped'),
                    step, self.get_clock().now().to_msg(), count_fault=faulted)
                wait_for_all_acked((self.command_pub, self.status_pub),
                                   SAFE_COMMAND_ACK_TIMEOUT)
            except Exception as exc:
                self.get_logger().error(f'the safe command could not be published: '
                                        f'{type(exc).__name__}: {exc}')

    def release(self) -> None:
        for pub in (self.command_pub, self.status_pub):
            if pub is not None:
                self.destroy_publisher(pub.publisher)
        if self.state_sub is not None:
            self.destroy_subscription(self.state_sub)
        self.command_pub = self.status_pub = self.state_sub = None
        self.timing = None

    def loops(self) -> list:
        return self.timing.loops() if self.timing is not None else []

    def apply_changes(self, changes: dict) -> None:
        with self.lock:
            self.parameter_generation += 1
            self.params.update(changes)
            if self.controller is not None:
                self.controller.reconfigure(**pick(controller_params(), changes))
                self.safe.state_bounds = tuple(self.params['state_bounds'])
                self.state_watchdog.timeout = self.params['state_timeout']

    # --- states -------------------------------------------------------------------------
    def _on_state(self, msg: TrussState) -> None:
        if self.active and self.timing is not None:
            self.timing.on_state(msg)

    def take_state(self, msg: TrussState) -> None:
        """Check a state (bounds, order) and hand it to the time mode."""
        now = time.monotonic()
        fault = self.safe.state_fault(msg.x, msg.x_dot)
        if fault is not None:
            key = 'states_non_finite' if fault == 'state_non_finite' else 'states_out_of_bounds'
            self.counters[key] += 1
            self.get_logger().warn(
                f'rejected the state of step {msg.step} (x = {msg.x}, x_dot = {msg.x_dot}): '
                f"{fault.replace('_', ' ')}; {self.counters[key]} so far",
                throttle_duration_sec=1.0)
            self.timing.on_rejected(msg)
            return
        stamp_ns = stamp_to_ns(msg.header.stamp)
        older = msg.step < self.newest_step or stamp_ns < self.newest_stamp_ns
        if older and not self.state_watchdog.expired(now):
            self.counters['states_out_of_order'] += 1
            self.get_logger().warn(
                f'ignored the state of step {msg.step}: older (step or stamp) than that of '
                f'step {self.newest_step}', throttle_duration_sec=1.0)
            return
        if older:
            self.get_logger().info(f'states restart at step {msg.step} after a lapse: '
                                   'a new plant')
            self.last_command = None
        if self.state_watchdog.feed(now):
            self.get_logger().info('fresh states are back: controlling again')
        self.newest_step = msg.step
        self.newest_stamp_ns = stamp_ns
        self.timing.on_accepted(msg)

    # --- commands -----------------------------------------------------------------------
    def control(self, state: TrussState, stamp) -> ControlOutput:
        """One control step for ``state``: publish its command and status; the output."""
        out = self.safe.compute(state.x, state.x_dot)
        self.publish_output(out, state.step, stamp)
        return out

    def publish_output(self, out: ControlOutput, step: int, stamp,
                       count_fault: bool = True) -> None:
        """Publish the command and the status of one control sample.

        A safe command (``out.fault`` set) counts in ``safe_commands`` unless
        ``count_fault`` is false (the stop's, which is no fault).
        """
        if out.fault and count_fault:
            self.counters['safe_commands'] += 1
        if out.saturated:
            self.counters['saturated'] += 1
        cmd = ForceCommand()
        cmd.header.stamp = stamp
        cmd.step = step
        cmd.force = out.force
        self.command_pub.publish(cmd)
        self.status_pub.publish(self._status(out, step, stamp))
        self.last_command = cmd
        self.counters['commands'] += 1

    def _status(self, out: ControlOutput, step: int, stamp) -> ControllerStatus:
        msg = ControllerStatus()
        msg.header.stamp = stamp
        msg.step = step
        msg.mode = self.controller.config.mode
        msg.error = out.error
        msg.error_dot = out.error_dot
        msg.s = out.s
        msg.disturbance_estimate = out.disturbance_estimate
        msg.activations = out.activations
        msg.rule_outputs = out.rule_outputs
        msg.force_unsaturated = out.force_unsaturated
        msg.force = out.force
        msg.saturated = out.saturated
        msg.fault = out.fault
        msg.term_names = list(out.term_names)
        msg.terms = list(out.terms)
        return msg


def main(args=None) -> int:
    """Entry point of ``ros2 run fuzzy_fl_controller controller_node``."""
    return spin_node(FuzzyFLControllerNode, 'fuzzy_fl_controller', args)


if __name__ == '__main__':
    raise SystemExit(main())
