"""``fuzzy_fl_controller`` node: (fuzzy) feedback linearization of the truss over ROS.

Subscribes ``/truss/state``, publishes ``/truss/force_command`` and
``/truss/controller_status`` at the control rate 200 Omega/pi per unit tau:

* lockstep: answers every state that has ``command_requested`` set, with the command for
  that step index (stamped with the state's stamp). A repeated request for a step already
  answered gets the same command again, without a second control (or adaptation) step.
* realtime: a control loop on a thread of its own (:class:`RateLoop`, as ros2_control's;
  SCHED_FIFO at ``thread_priority``) runs at the control period of ROS time, so it follows
  ``/clock`` under ``use_sim_time``, and computes the force from the newest state received
  (latest-state semantics); a late tick takes the samples it missed (at most
  MAX_CATCH_UP), so the average rate holds, and counts a late cycle. The executor thread
  receives the states and serves parameters and diagnostics.

Safety (:mod:`fuzzy_fl_controller.safety`): a non-finite state or one outside
``state_bounds`` is rejected; a lockstep request carrying it is answered with the safe command
(zero force, the reason in the status's ``fault``), and in realtime it does not count as a
fresh state. In realtime, while no valid state came for ``state_timeout`` wall seconds the
controller publishes the safe command every control period; it resumes with the next valid
state. A state whose step index is older than the newest one is out of order and ignored,
unless the states had lapsed (a restarted plant starts again at step 0). Every rejected
input is counted; the counters go to ``/diagnostics`` every second and to the log at
shutdown.

``mode``, ``lambda``, ``fuzzy_outputs``, ``state_bounds`` (and the adaptation and
saturation parameters) can be changed while running; invalid values are rejected with the
reason.
"""

import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState

from fuzzy_fl_controller.control_law import (CONTROLLER_PARAMS, ControlOutput,
                                             ControllerConfig, FuzzyFeedbackLinearization)
from fuzzy_fl_controller.node_parameters import CONTROLLER_NODE_PARAMS
from fuzzy_fl_controller.safety import SafeController
from truss_plant.parameters import pick
from truss_plant.ros_interface import (COMMAND_TOPIC, LATEST_QOS, LOOP_QOS, STATE_TOPIC,
                                       STATUS_QOS, STATUS_TOPIC, CounterDiagnostics,
                                       FlowControlledPublisher, RateLoop, declare_validated,
                                       on_parameter_change, spin_node, stamp_to_ns)
from truss_plant.watchdog import Watchdog

MAX_CATCH_UP = 5                # realtime: control samples taken at most in one late tick
FAULT_COUNTERS = ('states_non_finite', 'states_out_of_bounds', 'states_out_of_order',
                  'safe_commands', 'state_lapses', 'late_cycles')


def _check_controller(values: dict) -> None:
    ControllerConfig.from_dict(pick(CONTROLLER_PARAMS, values))


class FuzzyFLControllerNode(Node):
    """The controller; see the module docstring for the two time modes."""

    def __init__(self):
        super().__init__('fuzzy_fl_controller')
        self.params = declare_validated(self, CONTROLLER_NODE_PARAMS, _check_controller)
        # realtime: held by the control thread for a sample, by the executor thread for a state
        # or a parameter change
        self.lock = threading.Lock()
        self.controller = FuzzyFeedbackLinearization.from_dict(
            pick(CONTROLLER_PARAMS, self.params))
        self.safe = SafeController(self.controller, self.params['state_bounds'])
        on_parameter_change(self, CONTROLLER_NODE_PARAMS, lambda: self.params,
                            _check_controller, self._apply_changes)
        self.counters = dict(commands=0, repeated_requests=0, saturated=0,
                             **{k: 0 for k in FAULT_COUNTERS})
        self.state_watchdog = Watchdog(self.params['state_timeout'])
        self.newest_step = -1
        self.newest_stamp_ns = -1
        self.diagnostics = CounterDiagnostics(self, self.counters, FAULT_COUNTERS)
        self.lockstep = lockstep = self.params['time_mode'] == 'lockstep'
        self.command_pub = FlowControlledPublisher(
            self.create_publisher(ForceCommand, COMMAND_TOPIC, LOOP_QOS), wait=lockstep)
        self.status_pub = FlowControlledPublisher(
            self.create_publisher(ControllerStatus, STATUS_TOPIC, STATUS_QOS), wait=lockstep)
        # newest state only: lockstep's request is the last state before the plant waits
        self.create_subscription(TrussState, STATE_TOPIC, self._on_state, LATEST_QOS)
        self.last_command = None
        self.latest_state = None
        self.pending_request = None
        self.matched = False
        if self.lockstep:
            self.create_timer(0.01, self._answer_pending,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.control_loop = None
        if not self.lockstep:
            period = self.controller.config.control_period * self.params['seconds_per_tau']
            self.control_loop = RateLoop(
                self.get_clock(), int(round(period * 1e9)), self._on_period, 'control',
                self.params['thread_priority'],
                lambda reason: self.get_logger().warn(
                    f"thread_priority {self.params['thread_priority']}: SCHED_FIFO refused "
                    f'({reason}); controlling at normal priority'))
            self.control_loop.start()
        self.get_logger().info(
            f"{self.params['time_mode']}: mode {self.controller.config.mode}, control period "
            f'{self.controller.config.control_period:.6g} tau')

    def destroy_node(self) -> None:
        """Stop the control loop, log the counters once, then destroy."""
        if self.control_loop is not None:
            self.control_loop.stop()
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()))
        super().destroy_node()

    def _apply_changes(self, changes: dict) -> None:
        with self.lock:
            self.params.update(changes)
            self.controller.reconfigure(**pick(CONTROLLER_PARAMS, changes))
            self.safe.state_bounds = tuple(self.params['state_bounds'])
            self.state_watchdog.timeout = self.params['state_timeout']

    def _on_state(self, msg: TrussState) -> None:
        if self.lockstep:
            self._take_state(msg)
        else:
            with self.lock:
                self._take_state(msg)

    def _take_state(self, msg: TrussState) -> None:
        now = time.monotonic()
        fault = self.safe.state_fault(msg.x, msg.x_dot)
        if fault is not None:
            key = 'states_non_finite' if fault == 'state_non_finite' else 'states_out_of_bounds'
            self.counters[key] += 1
            self.get_logger().warn(
                f'rejected the state of step {msg.step} (x = {msg.x}, x_dot = {msg.x_dot}): '
                f"{fault.replace('_', ' ')}; {self.counters[key]} so far",
                throttle_duration_sec=1.0)
            if self.lockstep and msg.command_requested:
                self._request(msg)      # answered with the safe command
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
        if not self.lockstep:
            self.latest_state = msg
            return
        if msg.command_requested:
            self._request(msg)

    def _request(self, msg: TrussState) -> None:
        """Lockstep: answer (or re-answer) the plant's request for step ``msg.step``."""
        if self.last_command is not None and self.last_command.step == msg.step:
            self.counters['repeated_requests'] += 1
            self.command_pub.publish(self.last_command)
            return
        self.pending_request = msg
        self._answer_pending()

    def _subscribers_matched(self) -> bool:
        n = self.params['expected_subscribers']
        return (self.command_pub.get_subscription_count() >= n
                and self.status_pub.get_subscription_count() >= n - 1)

    def _answer_pending(self) -> None:
        """Lockstep: answer the open request once every expected subscriber is matched."""
        if self.pending_request is None:
            return
        if not self.matched:
            self.matched = self._subscribers_matched()
            if not self.matched:
                return
        msg, self.pending_request = self.pending_request, None
        self._control(msg, msg.header.stamp)

    def _on_period(self, due: int) -> None:
        """Realtime, control thread: the ``due`` control samples of this tick.

        More than one is due when the tick came late (a late cycle): it takes the missed
        samples too (at most MAX_CATCH_UP, the rest of a long stall is dropped), so the rate
        never drifts.
        """
        if due > 1:
            self.counters['late_cycles'] += 1
        for _ in range(min(due, MAX_CATCH_UP)):
            with self.lock:
                self._sample()

    def _sample(self) -> None:
        """Realtime: one control sample from the newest valid state (or the safe command)."""
        if self.latest_state is None:
            return                      # no plant seen yet: nothing to command
        now = time.monotonic()
        stamp = self.get_clock().now().to_msg()
        lapses = self.state_watchdog.lapses
        if self.state_watchdog.expired(now):
            if self.state_watchdog.lapses > lapses:
                self.counters['state_lapses'] += 1
                self.get_logger().warn(
                    f"no valid state for {self.params['state_timeout']:g} s: publishing the "
                    'safe command (zero force) until fresh states return')
            self._publish(self.safe.safe('state_stale'), self.latest_state.step, stamp)
        else:
            self._control(self.latest_state, stamp)

    def _control(self, state: TrussState, stamp) -> None:
        self._publish(self.safe.compute(state.x, state.x_dot), state.step, stamp)

    def _publish(self, out: ControlOutput, step: int, stamp) -> None:
        """Publish the command and the status of one control sample."""
        if out.fault:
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
        return msg


def main(args=None) -> int:
    """Entry point of ``ros2 run fuzzy_fl_controller controller_node``."""
    return spin_node(FuzzyFLControllerNode, 'fuzzy_fl_controller', args)


if __name__ == '__main__':
    raise SystemExit(main())
