"""The nodes the bench runs as child processes: ``python -m truss_bench.roles ROLE``.

* ``echo`` (:class:`EchoNode`, section 1): answers every ``truss_msgs/TrussState`` with
  ``command_requested`` by a ``truss_msgs/ForceCommand`` of the same step (its ``force`` is
  the number of states received so far), spun by the chosen executor.
* ``replica-plant``, ``replica-controller``, ``replica-recorder`` (section 2's floor): the
  lockstep message pattern of plant, controller and recorder and nothing else, each its own
  process: :class:`ReplicaPlant` publishes ``decimation`` TrussStates and a /clock per control
  step and waits for the command, :class:`ReplicaController` answers with a ForceCommand and
  a ControllerStatus, :class:`ReplicaRecorder` takes all four topics raw. Same message types,
  QoS objects and runtime (``spin_node`` and its default executor) as the nodes, imported
  from them, so that the replica stays their floor when those change.

Each node writes its counters to the status file of its ``status_file`` parameter
(:mod:`truss_runtime.status`) when it is destroyed. The replica's topics are the loop's
names under ``/bench_replica``, away from the loop's own.
"""

import argparse
import os
import sys
import time
from typing import Callable, List, Optional

from rclpy.node import Node
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock as ClockMsg

from truss_bench.probes import BENCH_COMMAND_TOPIC, BENCH_STATE_TOPIC, EXECUTORS
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
from truss_plant.parameters import ACK_TIMEOUT_DEFAULT
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import (
    CLOCK,
    CLOCK_QOS,
    COMMAND,
    LATEST_QOS,
    LOOP_QOS,
    STATE,
    STATUS,
    FlowControlledPublisher,
)
from truss_runtime.ros_params import declare_validated
from truss_runtime.spin import spin_node
from truss_runtime.status import STATUS_FILE, StatusFile

ROLES = ('echo', 'replica-plant', 'replica-controller', 'replica-recorder')


def role_status(node: Node) -> StatusFile:
    """Declare the ``status_file`` parameter of ``node`` and return its status file."""
    path = declare_validated(node, [STATUS_FILE])['status_file']
    return StatusFile(path, node.get_fully_qualified_name())


class EchoNode(Node):
    """Answers each state that has ``command_requested`` with a command of the same step."""

    def __init__(self, state_topic: str = BENCH_STATE_TOPIC,
                 command_topic: str = BENCH_COMMAND_TOPIC):
        super().__init__('bench_echo')
        self.status_file = role_status(self)
        self.received = 0
        self.answered = 0
        self.command_pub = self.create_publisher(ForceCommand, command_topic, LOOP_QOS)
        self.create_subscription(TrussState, state_topic, self._on_state, LOOP_QOS)

    def _on_state(self, msg: TrussState) -> None:
        self.received += 1
        if msg.command_requested:
            answer = ForceCommand(step=msg.step, force=float(self.received))
            answer.header.stamp = msg.header.stamp
            self.command_pub.publish(answer)
            self.answered += 1

    def destroy_node(self) -> None:
        """Write the counters to the status file, then destroy."""
        self.status_file.update(
            counters={'received': self.received, 'answered': self.answered}, final=True)
        super().destroy_node()




# ----------------------------------------------------------------- lockstep replica (section 2)
#
# The lockstep message pattern of plant, controller and recorder, and nothing else: no model,
# no control law, no MCAP. Same message types, QoS objects (imported from
# truss_runtime.contract, as the nodes do) and runtime (spin_node with its default executor),
# on topics of their own.

REPLICA_NAMESPACE = '/bench_replica'
REPLICA_FIXED_STATUS_RULES = 6      # activations and rule outputs: the paper's six rules


def replica_topic(topic: str) -> str:
    """Return the replica's name of one of the loop's topics: ``/bench_replica/truss/state``."""
    return f"{REPLICA_NAMESPACE}/{topic.lstrip('/')}"


def lockstep_requests(states: int, decimation: int) -> int:
    """Return the control steps (answered requests) of a lockstep run of ``states`` steps.

    The plant requests a command at steps 0, d, 2d, ... below ``states``.
    """
    return -(-states // decimation)


class ReplicaPlant(Node):
    """Plant-shaped: per control step ``decimation`` TrussStates and a /clock, then a wait.

    The last state of each control step has ``command_requested``; the plant then waits for
    the ForceCommand of that step.

    As ``truss_plant`` in lockstep: it starts once ``expected_subscribers`` state readers and
    a command writer are matched (plus 0.2 s for discovery to settle in both directions),
    re-sends the first request every ``resend_period`` s until it is answered (the peers may
    still be starting), publishes the next states from the command's callback, counts
    commands of another step as ignored, and ends the spin (``done``) after ``states``
    states. One message object per topic, reused: only step, stamp, tau and the request
    flag change (the nodes build a new one per sample).
    """

    def __init__(self, states: int, decimation: int, expected_subscribers: int = 2,
                 resend_period: float = 0.5):
        super().__init__('replica_plant')
        self.status_file = role_status(self)
        self.total_states = states
        self.decimation = decimation
        self.expected_subscribers = expected_subscribers
        self.state_pub = FlowControlledPublisher(
            self.create_publisher(TrussState, replica_topic(STATE.name), LOOP_QOS), wait=True)
        self.clock_pub = self.create_publisher(ClockMsg, replica_topic(CLOCK.name), CLOCK_QOS)
        self.create_subscription(ForceCommand, replica_topic(COMMAND.name), self._on_command,
                                 LOOP_QOS)
        self.state = TrussState(x=0.3, x_dot=0.0, force=0.0)
        self.clock_msg = ClockMsg()
        self.step = -1
        self.waiting_step: Optional[int] = None
        self.counters = dict(published=0, commands_applied=0, commands_ignored=0, resent=0)
        self.done = False
        self.ready_since: Optional[float] = None
        self.resend_period = resend_period
        self.resend_timer = None
        self.gate = self.create_timer(0.01, self._wait_for_peers, clock=steady_clock())

    def _wait_for_peers(self) -> None:
        ready = (self.state_pub.get_subscription_count() >= self.expected_subscribers
                 and self.count_publishers(replica_topic(COMMAND.name)) > 0)
        now = time.monotonic()
        if not ready:
            self.ready_since = None
            return
        if self.ready_since is None:
            self.ready_since = now
        if now - self.ready_since < 0.2:
            return
        self.gate.cancel()
        self._publish_next(request=True)
        self.resend_timer = self.create_timer(self.resend_period, self._resend,
                                              clock=steady_clock())

    def _resend(self) -> None:
        self.counters['resent'] += 1
        self.state_pub.publish(self.state)

    def _publish_next(self, request: bool) -> None:
        self.step += 1
        msg = self.state
        msg.step = self.step
        msg.tau = float(self.step)
        msg.header.stamp.sec = self.step // 1000
        msg.header.stamp.nanosec = (self.step % 1000) * 1_000_000
        msg.command_requested = request
        self.state_pub.publish(msg)
        if self.step % self.decimation == 0:
            self.clock_msg.clock.sec = msg.header.stamp.sec
            self.clock_msg.clock.nanosec = msg.header.stamp.nanosec
            self.clock_pub.publish(self.clock_msg)
        self.counters['published'] += 1
        if request:
            self.waiting_step = self.step

    def _on_command(self, msg: ForceCommand) -> None:
        if self.waiting_step is None or msg.step != self.waiting_step:
            self.counters['commands_ignored'] += 1
            return
        if self.resend_timer is not None:
            self.resend_timer.cancel()
            self.resend_timer = None
        self.counters['commands_applied'] += 1
        self.waiting_step = None
        for i in range(self.decimation):
            if self.step + 1 >= self.total_states:
                self.done = True
                return
            self._publish_next(request=(i == self.decimation - 1))

    def destroy_node(self) -> None:
        """Write the counters to the status file, then destroy.

        After a finished run, the node is destroyed once the readers acknowledged every state
        (at most the plant's default ``ack_timeout``).
        """
        self.status_file.update(
            counters={**self.counters, 'publish_retries': self.state_pub.retries}, final=True)
        if self.done:
            self.state_pub.wait_for_all_acked(ACK_TIMEOUT_DEFAULT)
        super().destroy_node()


class ReplicaController(Node):
    """Controller-shaped: a ForceCommand and a ControllerStatus for each requesting state.

    The states are read keep-last-1, as the controller does; command and status carry the
    step and stamp of the request.

    As ``fuzzy_fl_controller`` in lockstep: the first request waits (a 10 ms steady timer)
    until ``expected_subscribers`` command readers and one status reader fewer are matched;
    a repeated request gets the same command again. No control law: the force is 0.
    """

    def __init__(self, expected_subscribers: int = 2):
        super().__init__('replica_controller')
        self.status_file = role_status(self)
        self.expected_subscribers = expected_subscribers
        self.command_pub = FlowControlledPublisher(
            self.create_publisher(ForceCommand, replica_topic(COMMAND.name), LOOP_QOS),
            wait=True)
        self.status_pub = FlowControlledPublisher(
            self.create_publisher(ControllerStatus, replica_topic(STATUS.name), STATUS.qos),
            wait=True)
        self.create_subscription(TrussState, replica_topic(STATE.name), self._on_state,
                                 LATEST_QOS)
        self.command = ForceCommand(force=0.0)
        rules = [0.0] * REPLICA_FIXED_STATUS_RULES
        self.status = ControllerStatus(mode='fuzzy', activations=rules, rule_outputs=rules)
        self.answered_step: Optional[int] = None
        self.pending: Optional[TrussState] = None
        self.counters = dict(commands=0, repeated_requests=0)
        self.gate = self.create_timer(0.01, self._answer_pending, clock=steady_clock())

    def _matched(self) -> bool:
        n = self.expected_subscribers
        return (self.command_pub.get_subscription_count() >= n
                and self.status_pub.get_subscription_count() >= n - 1)

    def _on_state(self, msg: TrussState) -> None:
        if not msg.command_requested:
            return
        if msg.step == self.answered_step:
            self.counters['repeated_requests'] += 1
            self.command_pub.publish(self.command)
        elif self.gate is not None:
            self.pending = msg
            self._answer_pending()
        else:
            self._answer(msg)

    def _answer_pending(self) -> None:
        if self.pending is None or not self._matched():
            return
        self.gate.cancel()
        self.gate = None
        msg, self.pending = self.pending, None
        self._answer(msg)

    def _answer(self, msg: TrussState) -> None:
        self.command.header.stamp = msg.header.stamp
        self.command.step = msg.step
        self.command_pub.publish(self.command)
        self.status.header.stamp = msg.header.stamp
        self.status.step = msg.step
        self.status_pub.publish(self.status)
        self.answered_step = msg.step
        self.counters['commands'] += 1

    def destroy_node(self) -> None:
        """Write the counters to the status file, then destroy."""
        self.status_file.update(counters=self.counters, final=True)
        super().destroy_node()


class ReplicaRecorder(Node):
    """Recorder-shaped: raw (serialized) subscriptions to the four loop topics.

    With the recorder's QoS; counts the messages and notes when the first and the last state
    arrived (``time.perf_counter_ns``). Ends the spin (``done``) once ``states`` states and
    ``commands`` commands and statuses arrived.
    """

    def __init__(self, states: int, commands: int):
        super().__init__('replica_recorder')
        self.status_file = role_status(self)
        self.expected = {'state': states, 'command': commands, 'status': commands}
        self.counts = {'state': 0, 'command': 0, 'status': 0, 'clock': 0}
        self.first_state_ns: Optional[int] = None
        self.last_state_ns: Optional[int] = None
        self.done = False
        for key, msg_type, topic, qos in (
                ('command', ForceCommand, COMMAND.name, LOOP_QOS),
                ('status', ControllerStatus, STATUS.name, STATUS.qos),
                ('clock', ClockMsg, CLOCK.name, CLOCK_QOS)):
            self.create_subscription(msg_type, replica_topic(topic), self._counter(key), qos,
                                     raw=True)
        self.create_subscription(TrussState, replica_topic(STATE.name), self._on_state,
                                 LOOP_QOS, raw=True)

    def _counter(self, key: str) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            self.counts[key] += 1
            if self.counts[key] == self.expected.get(key):
                self._check_done()
        return on_message

    def _on_state(self, data: bytes) -> None:
        now = time.perf_counter_ns()
        if self.first_state_ns is None:
            self.first_state_ns = now
        self.last_state_ns = now
        self.counts['state'] += 1
        if self.counts['state'] == self.expected['state']:
            self._check_done()

    def _check_done(self) -> None:
        """Note ``done`` once every count reached its number (called as one reaches it)."""
        self.done = all(self.counts[k] >= n for k, n in self.expected.items())

    def destroy_node(self) -> None:
        """Write the counts (``counters``) and the loop time (``loop_ns``) to the status file."""
        loop_ns = (None if self.first_state_ns is None
                   else self.last_state_ns - self.first_state_ns)
        self.status_file.update(counters=self.counts, loop_ns=loop_ns, final=True)
        super().destroy_node()

def main(argv: Optional[List[str]] = None) -> int:
    """Run the node of one role until SIGINT (the replica's plant and recorder: until done)."""
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog='python -m truss_bench.roles',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('role', choices=ROLES)
    parser.add_argument('--executor', choices=sorted(EXECUTORS),
                        default='SingleThreadedExecutor', help='echo: its executor')
    parser.add_argument('--states', type=int, default=1000,
                        help='replica: plant steps (state messages) of the run')
    parser.add_argument('--decimation', type=int, default=5,
                        help='replica: plant steps per control step')
    opts = parser.parse_args(remove_ros_args(argv)[1:])
    if opts.states < 1 or opts.decimation < 1:
        parser.error(f'--states {opts.states} and --decimation {opts.decimation} must be >= 1')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if opts.role == 'echo':
        return spin_node(EchoNode, 'bench_echo', argv, executor_class=EXECUTORS[opts.executor])
    nodes = {'replica-plant': lambda: ReplicaPlant(opts.states, opts.decimation),
             'replica-controller': ReplicaController,
             'replica-recorder': lambda: ReplicaRecorder(
                 opts.states, lockstep_requests(opts.states, opts.decimation))}
    # the nodes' runtime and its default executor, so that the replica follows them
    return spin_node(nodes[opts.role], opts.role, argv)


if __name__ == '__main__':
    sys.exit(main())
