"""``fuzzy_fl_controller`` node: (fuzzy) feedback linearization of the truss over ROS.

Subscribes ``/truss/state``, publishes ``/truss/force_command`` and
``/truss/controller_status`` at the control rate 200 Omega/pi per unit tau:

* lockstep: answers every state that has ``command_requested`` set, with the command for
  that step index (stamped with the state's stamp). A repeated request for a step already
  answered gets the same command again, without a second control (or adaptation) step.
* realtime: a timer at the control period (ROS time, so it follows ``/clock`` under
  ``use_sim_time``) computes the force from the newest state received (latest-state
  semantics); late timer cycles are counted.

``mode``, ``lambda``, ``fuzzy_outputs`` (and the adaptation and saturation parameters) can
be changed while running; invalid values are rejected with the reason.
"""

import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState

from fuzzy_fl_controller.control_law import (CONTROLLER_PARAMS, ControlOutput,
                                             ControllerConfig, FuzzyFeedbackLinearization)
from fuzzy_fl_controller.node_parameters import CONTROLLER_NODE_PARAMS
from truss_plant.parameters import pick
from truss_plant.ros_interface import (COMMAND_TOPIC, LATEST_QOS, LOOP_QOS, STATE_TOPIC,
                                       STATUS_QOS, STATUS_TOPIC, FlowControlledPublisher,
                                       declare_validated, finite, on_parameter_change,
                                       spin_node)


def _check_controller(values: dict) -> None:
    ControllerConfig.from_dict(pick(CONTROLLER_PARAMS, values))


class FuzzyFLControllerNode(Node):
    """The controller; see the module docstring for the two time modes."""

    def __init__(self):
        super().__init__('fuzzy_fl_controller')
        self.params = declare_validated(self, CONTROLLER_NODE_PARAMS, _check_controller)
        self.controller = FuzzyFeedbackLinearization.from_dict(
            pick(CONTROLLER_PARAMS, self.params))
        on_parameter_change(self, CONTROLLER_NODE_PARAMS, lambda: self.params,
                            _check_controller, self._apply_changes)
        self.counters = dict(commands=0, repeated_requests=0, states_invalid=0,
                             late_cycles=0)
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
        if not self.lockstep:
            period = self.controller.config.control_period * self.params['seconds_per_tau']
            self.period = period
            self.last_tick = None
            self.create_timer(period, self._on_timer)
        self.get_logger().info(
            f"{self.params['time_mode']}: mode {self.controller.config.mode}, control period "
            f'{self.controller.config.control_period:.6g} tau')

    def destroy_node(self) -> None:
        """Log the counters once, then destroy."""
        self.get_logger().info('shutting down; ' + ', '.join(
            f'{k} {v}' for k, v in self.counters.items()))
        super().destroy_node()

    def _apply_changes(self, changes: dict) -> None:
        self.params.update(changes)
        self.controller.reconfigure(**pick(CONTROLLER_PARAMS, changes))

    def _on_state(self, msg: TrussState) -> None:
        if not finite(msg.x, msg.x_dot, msg.tau):
            self.counters['states_invalid'] += 1
            self.get_logger().warn('ignored a non-finite state', throttle_duration_sec=1.0)
            return
        if not self.lockstep:
            self.latest_state = msg
            return
        if not msg.command_requested:
            return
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

    def _on_timer(self) -> None:
        now = time.monotonic()
        if self.last_tick is not None and now - self.last_tick > 1.5 * self.period:
            self.counters['late_cycles'] += 1
        self.last_tick = now
        if self.latest_state is not None:
            self._control(self.latest_state, self.get_clock().now().to_msg())

    def _control(self, state: TrussState, stamp) -> None:
        out = self.controller.compute(state.x, state.x_dot)
        cmd = ForceCommand()
        cmd.header.stamp = stamp
        cmd.step = state.step
        cmd.force = out.force
        self.command_pub.publish(cmd)
        self.status_pub.publish(self._status(out, state.step, stamp))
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
        return msg


def main(args=None) -> int:
    """Entry point of ``ros2 run fuzzy_fl_controller controller_node``."""
    return spin_node(FuzzyFLControllerNode, 'fuzzy_fl_controller', args)


if __name__ == '__main__':
    raise SystemExit(main())
