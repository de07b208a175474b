"""ROS processes and probes for scripts/bench sections 1-3 (middleware, lockstep, realtime).

* :func:`start_echo` starts ``python -m truss_bench.ros_loop echo`` in its own
  process: a node that answers every ``truss_msgs/TrussState`` with ``command_requested``
  by a ``truss_msgs/ForceCommand`` of the same step (its ``force`` is the number of states
  received so far), spun by the chosen executor.
* :func:`measure_round_trips` (the pinging side, in the calling process): each answer's
  callback sends the next state, so exactly one message is in flight.
* :func:`measure_throughput`: pushes states as fast as a reliable KEEP_ALL publisher takes
  them, then asks the echo process how many it received.
* :class:`TopicRecorder`: arrival times and steps of the truss topics at a subscriber in
  the calling process (section 3).
* :func:`measure_lockstep_replica` (section 2's floor, run before and after the loop:
  :func:`bracket_replica`): the lockstep message pattern of
  plant, controller and recorder and nothing else, each its own process
  (``bench_ros replica-plant|replica-controller|replica-recorder``):
  :class:`ReplicaPlant` publishes ``decimation`` TrussStates and a /clock per control step
  and waits for the command, :class:`ReplicaController` answers with a ForceCommand and a
  ControllerStatus, :class:`ReplicaRecorder` takes all four topics raw. Same message types,
  QoS objects and runtime (``spin_node`` and its default executor) as the nodes, imported
  from them, so that the replica stays their floor when those change.

All topics use the project's QoS (``truss_runtime.contract``); the benchmark topics are
``/bench/state`` and ``/bench/command``, and the replica's the loop's names under
``/bench_replica``, away from the loop's own.
"""

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from typing import Callable, Dict, List, Optional, Sequence

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState

from truss_runtime.processes import die_with_parent
from truss_plant.parameters import ACK_TIMEOUT_DEFAULT
from truss_runtime.spin import spin_node
from truss_runtime.clocks import steady_clock
from truss_runtime.contract import (CLOCK, COMMAND, LATEST_QOS, LOOP_QOS, STATE, STATUS,
                                    FlowControlledPublisher)

BENCH_STATE_TOPIC = '/bench/state'
BENCH_COMMAND_TOPIC = '/bench/command'

EXECUTORS: Dict[str, Callable] = {
    'SingleThreadedExecutor': SingleThreadedExecutor,
    'EventsExecutor': EventsExecutor,
}


class PrivateContext:
    """An rclpy context of its own (no signal handlers), one node and one executor in it."""

    def __init__(self, node_name: str, executor: str = 'SingleThreadedExecutor'):
        self.context = rclpy.Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(node_name, context=self.context)
        self.executor = EXECUTORS[executor](context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, future: Future, timeout: float) -> bool:
        """Spin until ``future`` is done or ``timeout`` seconds passed; True if done."""
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        return future.done()

    def spin_for(self, seconds: float, predicate: Callable[[], bool] = lambda: False) -> bool:
        """Spin for ``seconds`` or until ``predicate()``; its final value."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not predicate():
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self) -> None:
        """Shut the executor, node and context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# ----------------------------------------------------------------- the echo process (B)


class EchoNode(Node):
    """Answers each state that has ``command_requested`` with a command of the same step."""

    def __init__(self, state_topic: str = BENCH_STATE_TOPIC,
                 command_topic: str = BENCH_COMMAND_TOPIC):
        super().__init__('bench_echo')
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
        """Report the counters as one JSON line on stdout, then destroy."""
        print(json.dumps({'received': self.received, 'answered': self.answered}), flush=True)
        super().destroy_node()


class RoleProcess:
    """``bench_ros ROLE ARGS...`` as a child process (stopped with SIGINT, as the nodes are).

    Its counters are the JSON line it prints on stdout when its node is destroyed. A context
    manager: leaving the ``with`` block stops the process in any case.
    """

    def __init__(self, role: str, args: Sequence[str] = (), **labels):
        self.role = role
        self.labels = labels
        self.stderr = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(
            [sys.executable, '-m', 'truss_bench.ros_loop', role, *args],
            stdout=subprocess.PIPE, stderr=self.stderr, stdin=subprocess.DEVNULL, text=True,
            preexec_fn=die_with_parent)
        self.result: Optional[dict] = None

    def __enter__(self) -> 'RoleProcess':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def wait(self, timeout: float) -> bool:
        """Wait at most ``timeout`` seconds for the process to end by itself; True if it did."""
        try:
            self.process.wait(timeout)
            return True
        except subprocess.TimeoutExpired:
            return False

    def stop(self, timeout: float = 10.0) -> dict:
        """Stop the process (SIGINT if still running, SIGKILL after ``timeout``); its labels,
        exit code, counters and the end of its stderr."""
        if self.result is not None:
            return self.result
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            out, _ = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            out, _ = self.process.communicate()
        counters = {}
        for line in out.splitlines():
            if line.startswith('{'):
                counters = json.loads(line)
        self.stderr.seek(0)
        self.result = {**self.labels, 'exit_code': self.process.returncode, **counters,
                       'stderr_tail': self.stderr.read().strip().splitlines()[-3:]}
        self.stderr.close()
        return self.result


def start_echo(executor: str) -> RoleProcess:
    """Start the echo process spun by ``executor`` (a key of ``EXECUTORS``) as the project's
    nodes spin (``spin_node``: ``spin_once(timeout_sec=0.1)`` in a loop that polls the stop
    flag). Not ``executor.spin()``: with rclpy 7.1.5's EventsExecutor that received nothing
    here, used a full core and ignored SIGINT."""
    return RoleProcess('echo', ['--executor', executor], executor=executor)


# ----------------------------------------------------------------- the pinging process (A)


class _Pinger:
    """Publisher of states and subscriber of the echo's commands in a private context."""

    def __init__(self, executor: str):
        self.ros = PrivateContext('bench_ping', executor)
        self.state_pub = self.ros.node.create_publisher(TrussState, BENCH_STATE_TOPIC,
                                                        LOOP_QOS)
        self.ros.node.create_subscription(ForceCommand, BENCH_COMMAND_TOPIC, self._on_answer,
                                          LOOP_QOS)
        self.step = 0
        self.on_answer: Callable[[ForceCommand, int], None] = lambda msg, now: None

    def _on_answer(self, msg: ForceCommand) -> None:
        now = time.perf_counter_ns()
        if msg.step == self.step:           # late answers to earlier handshake pings: ignored
            self.on_answer(msg, now)

    def send(self, request: bool = True) -> None:
        """Publish the state of the next step."""
        self.step += 1
        self.state_pub.publish(TrussState(step=self.step, command_requested=request))

    def handshake(self, timeout: float = 20.0) -> ForceCommand:
        """Ping until the echo answers (both directions matched); the answer."""
        answered = Future()
        self.on_answer = lambda msg, now: answered.done() or answered.set_result(msg)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.state_pub.get_subscription_count() > 0:
                self.send()
                if self.ros.spin_until(answered, 0.25):
                    return answered.result()
            else:
                self.ros.spin_for(0.05)
        raise RuntimeError(f'no answer from the echo process within {timeout:g} s')

    def close(self) -> None:
        self.ros.close()


def measure_round_trips(executor: str, count: int, warmup: int = 50,
                        timeout: float = 60.0) -> List[int]:
    """``count`` round trips (ns) to the running echo process, the pinging side spun by
    ``executor``; each answer's callback sends the next state (one message in flight)."""
    pinger = _Pinger(executor)
    try:
        pinger.handshake()
        round_trips: List[int] = []
        done = Future()
        sent_at = [0]

        def next_ping():
            sent_at[0] = time.perf_counter_ns()
            pinger.send()

        def on_answer(msg, now):
            round_trips.append(now - sent_at[0])
            if len(round_trips) < warmup + count:
                next_ping()
            elif not done.done():
                done.set_result(True)

        pinger.on_answer = on_answer
        next_ping()
        if not pinger.ros.spin_until(done, timeout):
            raise RuntimeError(f'{executor}: answer to step {pinger.step} lost after '
                               f'{len(round_trips)} round trips')
        return round_trips[warmup:]
    finally:
        pinger.close()


def measure_throughput(messages: int, timeout: float = 120.0) -> dict:
    """Publish ``messages`` states as fast as a reliable KEEP_ALL publisher accepts them
    (backpressure: a full history is offered again), then a marker the echo answers with the
    count it received; messages/s from the first publish to that answer."""
    pinger = _Pinger('SingleThreadedExecutor')
    try:
        before = int(pinger.handshake().force)
        publisher = FlowControlledPublisher(pinger.state_pub, wait=True)
        answer = Future()
        pinger.on_answer = lambda msg, now: answer.done() or answer.set_result((msg, now))
        t0 = time.perf_counter_ns()
        for _ in range(messages):
            pinger.step += 1
            publisher.publish(TrussState(step=pinger.step, command_requested=False))
        t_published = time.perf_counter_ns()
        pinger.send(request=True)
        if not pinger.ros.spin_until(answer, timeout):
            return {'sent': messages, 'received': None, 'lost': None,
                    'error': f'no answer to the end marker within {timeout:g} s'}
        msg, t_answer = answer.result()
        received = int(msg.force) - before - 1        # without the marker itself
        seconds = (t_answer - t0) * 1e-9
        return {'sent': messages, 'received': received, 'lost': messages - received,
                'seconds': seconds, 'messages_per_second': received / seconds,
                'publish_seconds': (t_published - t0) * 1e-9,
                'publish_retries': publisher.retries}
    finally:
        pinger.close()


# ----------------------------------------------------------------- the loop's topics (section 3)


class TopicRecorder:
    """Per message of /truss/state and /truss/force_command: (perf_counter ns at the
    callback, step, source timestamp, received timestamp).

    The middleware's timestamps (system clock, ns) say when the publishing node wrote the
    message and when it arrived here, free of this process's own executor delays.
    """

    def __init__(self):
        self.ros = PrivateContext('bench_probe')
        self.states: List[tuple] = []
        self.commands: List[tuple] = []
        for msg_type, topic, rows in ((TrussState, STATE.name, self.states),
                                      (ForceCommand, COMMAND.name, self.commands)):
            self.ros.node.create_subscription(msg_type, topic, self._recorder(rows), LOOP_QOS)

    @staticmethod
    def _recorder(rows: List[tuple]) -> Callable:
        def on_message(msg, info) -> None:
            rows.append((time.perf_counter_ns(), msg.step, info.get('source_timestamp', 0),
                         info.get('received_timestamp', 0)))
        return on_message

    def close(self) -> None:
        self.ros.close()


def rss_mib(pid: int) -> Optional[float]:
    """Resident set size of process ``pid`` in MiB (VmRSS), None once it has ended."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def shutdown_counters(line: str) -> Dict[str, int]:
    """``{'late_cycles': 3, ...}`` from the text after a node's 'shutting down; '."""
    return {k: int(v) for k, v in re.findall(r'(\w+) (-?\d+)', line)}


# ----------------------------------------------------------------- lockstep replica (section 2)
#
# The lockstep message pattern of plant, controller and recorder, and nothing else: no model,
# no control law, no MCAP. Same message types, QoS objects (imported from truss_runtime.contract, as
# the nodes do) and runtime (spin_node with its default executor), on topics of their own.

REPLICA_NAMESPACE = '/bench_replica'
REPLICA_FIXED_STATUS_RULES = 6      # activations and rule outputs: the paper's six rules


def replica_topic(topic: str) -> str:
    """The replica's name for one of the loop's topics: ``/bench_replica/truss/state``, ..."""
    return f"{REPLICA_NAMESPACE}/{topic.lstrip('/')}"


def lockstep_requests(states: int, decimation: int) -> int:
    """Control steps (answered requests) of a lockstep run of ``states`` plant steps: the
    plant requests a command at steps 0, d, 2d, ... below ``states``."""
    return -(-states // decimation)


class ReplicaPlant(Node):
    """Plant-shaped: per control step ``decimation`` TrussStates (the last with
    ``command_requested``) and a /clock, then it waits for the ForceCommand of that step.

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
        self.total_states = states
        self.decimation = decimation
        self.expected_subscribers = expected_subscribers
        self.state_pub = FlowControlledPublisher(
            self.create_publisher(TrussState, replica_topic(STATE.name), LOOP_QOS), wait=True)
        self.clock_pub = self.create_publisher(ClockMsg, replica_topic(CLOCK.name), CLOCK.qos)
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
        """Report the counters as one JSON line on stdout, then destroy; after a finished
        run once the readers acknowledged every state (as the plant's ``ack_timeout``)."""
        print(json.dumps({**self.counters, 'publish_retries': self.state_pub.retries}),
              flush=True)
        if self.done:
            self.state_pub.wait_for_all_acked(ACK_TIMEOUT_DEFAULT)
        super().destroy_node()


class ReplicaController(Node):
    """Controller-shaped: answers each requesting TrussState (read keep-last-1, as the
    controller does) with a ForceCommand and a ControllerStatus of that step and stamp.

    As ``fuzzy_fl_controller`` in lockstep: the first request waits (a 10 ms steady timer)
    until ``expected_subscribers`` command readers and one status reader fewer are matched;
    a repeated request gets the same command again. No control law: the force is 0.
    """

    def __init__(self, expected_subscribers: int = 2):
        super().__init__('replica_controller')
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
        """Report the counters as one JSON line on stdout, then destroy."""
        print(json.dumps(self.counters), flush=True)
        super().destroy_node()


class ReplicaRecorder(Node):
    """Recorder-shaped: raw (serialized) subscriptions to the four loop topics with the
    recorder's QoS; counts them and notes when the first and the last state arrived
    (``time.perf_counter_ns``). Ends the spin (``done``) once ``states`` states and
    ``commands`` commands and statuses arrived."""

    def __init__(self, states: int, commands: int):
        super().__init__('replica_recorder')
        self.expected = {'state': states, 'command': commands, 'status': commands}
        self.counts = {'state': 0, 'command': 0, 'status': 0, 'clock': 0}
        self.first_state_ns: Optional[int] = None
        self.last_state_ns: Optional[int] = None
        self.done = False
        for key, msg_type, topic, qos in (
                ('command', ForceCommand, COMMAND.name, LOOP_QOS),
                ('status', ControllerStatus, STATUS.name, STATUS.qos),
                ('clock', ClockMsg, CLOCK.name, CLOCK.qos)):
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
        """Called when one count reaches its expected number: done once all have."""
        self.done = all(self.counts[k] >= n for k, n in self.expected.items())

    def destroy_node(self) -> None:
        """Report the counts and the loop time as one JSON line on stdout, then destroy."""
        loop_ns = (None if self.first_state_ns is None
                   else self.last_state_ns - self.first_state_ns)
        print(json.dumps({'received': self.counts, 'loop_ns': loop_ns}), flush=True)
        super().destroy_node()


def measure_lockstep_replica(states: int, decimation: int, timeout: float = 600.0,
                             recorder_timeout: float = 10.0) -> dict:
    """One run of the replica, in the processes and start order of ``run_experiment``
    (recorder, controller, plant): ``states`` plant steps, a request every ``decimation``.

    The plant has ``timeout`` seconds, the recorder ``recorder_timeout`` more to take the
    rest (it ends when it has every message; one it lost is an ``error``).
    ``loop_seconds`` is measured as section 2 measures the loop: from the first to the last
    state received by the recorder; ``us_per_step`` is that over the control steps.
    """
    size = ['--states', str(states), '--decimation', str(decimation)]
    requests = lockstep_requests(states, decimation)
    processes = {'recorder': RoleProcess('replica-recorder', size),
                 'controller': RoleProcess('replica-controller'),
                 'plant': RoleProcess('replica-plant', size)}
    load_before = list(os.getloadavg())
    finished = {}
    try:
        finished['plant'] = processes['plant'].wait(timeout)
        finished['recorder'] = processes['recorder'].wait(recorder_timeout)
    finally:
        ended = {name: p.stop() for name, p in processes.items()}
    recorder = ended['recorder']
    received = recorder.get('received', {})
    loop_ns = recorder.get('loop_ns')
    result = {'states_expected': states, 'control_steps': requests,
              'received': received, 'load_average_before': load_before,
              'exit_codes': {k: e['exit_code'] for k, e in ended.items()},
              'plant_counters': {k: v for k, v in ended['plant'].items()
                                 if k not in ('exit_code', 'stderr_tail')},
              'controller_counters': {k: v for k, v in ended['controller'].items()
                                      if k not in ('exit_code', 'stderr_tail')},
              'loop_seconds': None if loop_ns is None else loop_ns * 1e-9,
              'us_per_step': None if not loop_ns else loop_ns * 1e-3 / requests}
    if not finished.get('plant'):
        result['error'] = f'the plant did not finish within {timeout:g} s'
    elif not finished.get('recorder'):
        result['error'] = (f'the recorder did not get every message within '
                           f'{recorder_timeout:g} s of the plant\'s end')
    if 'error' in result:
        result['error'] += (f' (recorder received {received}; expected {states} states, '
                            f'{requests} commands and statuses)')
    failed = {k: e['stderr_tail'] for k, e in ended.items() if e['exit_code'] != 0}
    if failed:
        result['stderr_tails'] = failed
        result.setdefault('error', f'exit codes {result["exit_codes"]}')
    return result


def bracket_replica(runs: List[dict]) -> dict:
    """The replica's number for a loop run between ``runs`` (one before it, one after):
    the mean of their ``us_per_step``, which follows a load that drifts during the loop
    (the machine is shared); None if any run failed."""
    errors = [r.get('error') or 'no loop time' for r in runs
              if r.get('error') or not r.get('us_per_step')]
    mean = None if errors else sum(r['us_per_step'] for r in runs) / len(runs)
    return {'runs': runs, 'us_per_step': mean, 'error': '; '.join(errors) or None}


# ----------------------------------------------------------------- command line


def main(argv: Optional[List[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog='bench_ros', description=__doc__.split('\n')[0])
    parser.add_argument('role', choices=['echo', 'replica-plant', 'replica-controller',
                                         'replica-recorder'])
    parser.add_argument('--executor', choices=sorted(EXECUTORS),
                        default='SingleThreadedExecutor', help='echo: its executor')
    parser.add_argument('--states', type=int, default=1000,
                        help='replica: plant steps (state messages) of the run')
    parser.add_argument('--decimation', type=int, default=5,
                        help='replica: plant steps per control step')
    opts = parser.parse_args(argv)
    if opts.states < 1 or opts.decimation < 1:
        parser.error(f'--states {opts.states} and --decimation {opts.decimation} must be >= 1')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if opts.role == 'echo':
        return spin_node(EchoNode, 'bench_echo', ['bench_ros'],
                         executor_class=EXECUTORS[opts.executor])
    nodes = {'replica-plant': lambda: ReplicaPlant(opts.states, opts.decimation),
             'replica-controller': ReplicaController,
             'replica-recorder': lambda: ReplicaRecorder(
                 opts.states, lockstep_requests(opts.states, opts.decimation))}
    # the nodes' runtime and its default executor, so that the replica follows them
    return spin_node(nodes[opts.role], opts.role, ['bench_ros'])


if __name__ == '__main__':
    sys.exit(main())
