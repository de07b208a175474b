"""Probes of the bench in its own process.

The pinging side of section 1, the topic probe of section 3, the memory of a process:

* :func:`measure_round_trips` (the pinging side): each answer's callback sends the next
  state, so exactly one message is in flight to the echo process
  (:class:`truss_bench.roles.EchoNode`).
* :func:`measure_throughput`: pushes states as fast as a reliable KEEP_ALL publisher takes
  them, then asks the echo process how many it received.
* :class:`TopicRecorder`: arrival times and steps of the truss topics at a subscriber in
  this process (section 3).

All topics use the project's QoS (``truss_runtime.contract``); the benchmark topics are
``/bench/state`` and ``/bench/command``.
"""

import time
from typing import Callable, Dict, List, Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from truss_msgs.msg import ForceCommand, TrussState
from truss_runtime.contract import COMMAND, LOOP_QOS, STATE, FlowControlledPublisher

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
    """Return ``count`` round trips (ns) to the running echo process.

    The pinging side is spun by ``executor``; each answer's callback sends the next state
    (one message in flight).
    """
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
    """Publish ``messages`` states as fast as a reliable KEEP_ALL publisher accepts them.

    Backpressure: a full history is offered again. Then a marker, which the echo answers with
    the count it received; messages/s from the first publish to that answer.
    """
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
    """Per message of /truss/state and /truss/force_command, its arrival here.

    Rows (perf_counter ns at the callback, step, source timestamp, received timestamp). The
    middleware's timestamps (system clock, ns) say when the publishing node wrote the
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
    """Return the resident set size of process ``pid`` in MiB (VmRSS), None once it ended."""
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None

