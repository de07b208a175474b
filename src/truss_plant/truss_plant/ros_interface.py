"""The ROS side of the plant/controller boundary: topic names, QoS, parameter plumbing.

Shared by every node of the stack (plant, controller, recorder, tools) so that the contract
is written once.

QoS, and why (see the README's topic contract):

* ``/truss/state``, ``/truss/force_command``, ``/truss/controller_status``: RELIABLE,
  KEEP_ALL, VOLATILE (``LOOP_QOS``): in lockstep a lost sample stalls the handshake and a
  recorder must see every step; :class:`FlowControlledPublisher` turns a full history into
  backpressure (lockstep) or a counted drop (realtime). Volatile: a late joiner must never
  act on an old state or force.
* the controller's state subscription: RELIABLE, KEEP_LAST 1 (``LATEST_QOS``).
* ``/clock``: RELIABLE, KEEP_LAST 1; only the newest time matters.
* ``/diagnostics``: the default depth 10, as diagnostic_aggregator and rqt expect.
"""

import math
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)
import rclpy
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from truss_plant.parameters import (BOOL, DOUBLE, DOUBLE_ARRAY, INTEGER, STRING, STRING_ARRAY,
                                    ParamSpec, validate)

# relative, as in ros2/demos: `--ros-args -r __ns:=/rig_a` moves a plant-controller pair to
# /rig_a/truss/...; /truss/... in the default namespace. /clock and /diagnostics stay
# absolute, as the ROS conventions (sim time, diagnostic_aggregator) want.
STATE_TOPIC = 'truss/state'
COMMAND_TOPIC = 'truss/force_command'
STATUS_TOPIC = 'truss/controller_status'
CLOCK_TOPIC = '/clock'
DIAGNOSTICS_TOPIC = '/diagnostics'

LOOP_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
STATUS_QOS = LOOP_QOS
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

_ROS_TYPES = {DOUBLE: ParameterType.PARAMETER_DOUBLE,
              DOUBLE_ARRAY: ParameterType.PARAMETER_DOUBLE_ARRAY,
              INTEGER: ParameterType.PARAMETER_INTEGER,
              STRING: ParameterType.PARAMETER_STRING,
              STRING_ARRAY: ParameterType.PARAMETER_STRING_ARRAY,
              BOOL: ParameterType.PARAMETER_BOOL}

# parameters every rclpy node has, or that rclpy reads itself
_ROS_OWN_PARAMETERS = ('use_sim_time', 'start_type_description_service')


class StartupError(RuntimeError):
    """Raised by a node constructor when it cannot start; main() exits non-zero."""


def descriptor(spec: ParamSpec, read_only: Optional[bool] = None) -> ParameterDescriptor:
    """ParameterDescriptor for ``spec``: description, accepted values, range, read-only.

    Parameters are declared with ``dynamic_typing`` so that ``1000`` in a YAML file is
    accepted for a double; the type and every bound are then enforced by the spec.
    ``read_only`` overrides the spec's (a lifecycle node refuses such a change itself while
    it is configured, and accepts it while unconfigured).
    """
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[spec.type],
                            description=spec.description,
                            additional_constraints=spec.accepted(),
                            read_only=spec.read_only if read_only is None else read_only,
                            dynamic_typing=True)
    if spec.type == INTEGER and spec.minimum is not None and spec.maximum is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.minimum),
                                        to_value=int(spec.maximum), step=1)]
    return d


def declare_validated(node: Node, specs: Sequence[ParamSpec],
                      check: Optional[Callable[[dict], Any]] = None,
                      start_only: Optional[Sequence[str]] = None) -> dict:
    """Declare ``specs`` on ``node`` from its overrides and return the validated values.

    Unknown parameters in the node's parameter file or ``-p`` overrides, invalid values, and
    a failing ``check(values)`` raise :class:`StartupError` naming parameter, value and the
    accepted range: the node stops before it publishes anything. With ``start_only`` (a
    lifecycle node) only those names are declared read-only; the spec's other read-only
    parameters are declared writable, for the node to refuse while configured.
    """
    known = {spec.name for spec in specs}
    unknown = sorted(name for name in node._parameter_overrides  # the node's --params-file
                     if name not in known and name not in _ROS_OWN_PARAMETERS
                     and not name.startswith('qos_overrides.'))
    if unknown:
        raise StartupError(f"unknown parameter '{unknown[0]}' for node {node.get_name()}; "
                           'known: ' + ', '.join(sorted(known)))
    for spec in specs:
        node.declare_parameter(spec.name, spec.default, descriptor(
            spec, None if start_only is None else spec.name in start_only))
    return validated_values(node, specs, check)


def validated_values(node: Node, specs: Sequence[ParamSpec],
                     check: Optional[Callable[[dict], Any]] = None) -> dict:
    """The current values of ``specs`` on ``node``, validated (StartupError if not)."""
    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    try:
        result = validate(specs, values, owner=node.get_name())
        if check is not None:
            check(result)
    except ValueError as exc:
        raise StartupError(str(exc)) from None
    return result


def on_parameter_change(node: Node, specs: Sequence[ParamSpec], current: Callable[[], dict],
                        check: Callable[[dict], Any], apply: Callable[[dict], None]) -> None:
    """Validate run-time parameter changes with ``check`` and ``apply`` them once set.

    ``check(values)`` receives the merged parameter dict and raises ValueError to reject the
    change (the reason is returned to the caller of set_parameters); ``apply(changes)`` is
    called after rclpy has stored the new values.
    """
    by_name = {spec.name: spec for spec in specs}

    def validate_change(parameters) -> SetParametersResult:
        merged = dict(current())
        try:
            for p in parameters:
                if p.name in by_name:
                    merged[p.name] = by_name[p.name].coerce(p.value)
            check(merged)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply_change(parameters) -> None:
        changes = {p.name: by_name[p.name].coerce(p.value)
                   for p in parameters if p.name in by_name}
        if changes:
            apply(changes)
            node.get_logger().info('parameters changed: ' + ', '.join(
                f'{k}={v!r}' for k, v in changes.items()))

    node.add_on_set_parameters_callback(validate_change)
    node.add_post_set_parameters_callback(apply_change)


class FlowControlledPublisher:
    """A publisher on a reliable KEEP_ALL topic that survives a slow subscriber.

    When a subscriber (a recorder, say) lags so far that the writer's history is full, the
    middleware's publish fails after its blocking time. With ``wait`` (lockstep) the sample
    is offered again until it goes out: the loop runs at the pace of its slowest reader and
    loses nothing. Without (realtime) the sample is dropped and counted in ``dropped``.
    """

    def __init__(self, publisher, wait: bool, give_up_after: float = 60.0):
        self.publisher = publisher
        self.wait = wait
        self.give_up_after = give_up_after
        self.dropped = 0
        self.retries = 0

    def publish(self, msg) -> bool:
        """Publish ``msg``; False if it was dropped."""
        deadline = None
        while True:
            try:
                self.publisher.publish(msg)
                return True
            except _rclpy.RCLError:
                if not self.wait:
                    self.dropped += 1
                    return False
                now = time.monotonic()
                deadline = deadline or now + self.give_up_after
                if now > deadline:
                    raise
                self.retries += 1

    def get_subscription_count(self) -> int:
        """Matched subscriptions of the underlying publisher."""
        return self.publisher.get_subscription_count()


class CounterDiagnostics:
    """Publishes a node's counters on ``/diagnostics`` once per wall second.

    One DiagnosticStatus named after the node, a KeyValue per counter (and per entry of
    ``live()``, values read at each publication, e.g. the realtime publishers' drop counts,
    and the lifecycle state). The level is ERROR while ``fault`` is set (its reason is the
    message), else WARN while any of ``fault_keys`` is non-zero (bad input was counted), else
    OK. :meth:`publish` may be called at once when a fault happens.
    """

    def __init__(self, node: Node, counters: dict, fault_keys: Sequence[str],
                 hardware_id: str = '', period: float = 1.0,
                 live: Callable[[], dict] = dict):
        self.node = node
        self.counters = counters
        self.fault_keys = tuple(fault_keys)
        self.hardware_id = hardware_id
        self.live = live
        self.fault: Optional[str] = None
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        node.create_timer(period, self.publish, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish(self) -> None:
        """Send the counters now."""
        values = dict(self.counters)
        values.update(self.live())
        faults = {k: values.get(k, 0) for k in self.fault_keys if values.get(k, 0)}
        if self.fault is not None:
            level, message = DiagnosticStatus.ERROR, self.fault
        elif faults:
            level = DiagnosticStatus.WARN
            message = ', '.join(f'{k} {v}' for k, v in faults.items())
        else:
            level, message = DiagnosticStatus.OK, 'ok'
        status = DiagnosticStatus(
            level=level, name=self.node.get_fully_qualified_name(),
            hardware_id=self.hardware_id, message=message,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)


def set_thread_priority(priority: int) -> Optional[str]:
    """Run the calling thread under SCHED_FIFO at ``priority`` (1-99; 0: leave it alone).

    Returns None on success, else why the OS refused (no CAP_SYS_NICE and no rtprio limit,
    or not Linux): the caller warns and goes on at normal priority, as ros2_control does.
    """
    if priority == 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f'{type(exc).__name__}: {exc}'
    return None


# GIL hand-over bound while a RateLoop runs: the loop thread waits at most this long for the
# executor thread to release the interpreter (Python's default is 5 ms, five plant periods)
RATE_LOOP_SWITCH_INTERVAL = 0.0002


class RateLoop:
    """Calls ``tick(due)`` once per ``period_ns`` of ``clock``, on a thread of its own.

    The schedule is absolute (start + k period), so the average rate never drifts; a tick that
    comes late is passed the number of periods due by then (``due`` > 1: a late cycle), and
    the schedule goes on from the next one. ``tick`` returning False ends the loop. As
    ros2_control's control loop, the thread runs apart from the executor, which serves
    subscriptions, parameters and diagnostics, so their callbacks do not delay the rate; with
    ``priority`` > 0 it runs under SCHED_FIFO (see :func:`set_thread_priority`). Both threads
    share Python's interpreter lock, so a tick also waits while the executor thread holds it:
    :meth:`start` puts the calling thread (the executor's; threads it starts later inherit
    this) under SCHED_FIFO one priority lower, so that other load cannot preempt it while it
    holds the lock (priority inversion), and shortens the interpreter's switch interval to
    ``RATE_LOOP_SWITCH_INTERVAL``.

    ``clock`` may be steady, system or ROS time; under ROS (simulation) time the loop wakes on
    every ``/clock`` update and starts its schedule again after a backward jump.
    """

    def __init__(self, clock: Clock, period_ns: int, tick: Callable[[int], Any],
                 name: str, priority: int = 0,
                 on_priority_refused: Callable[[str], None] = lambda reason: None):
        if period_ns <= 0:
            raise ValueError(f'RateLoop period {period_ns} ns must be positive')
        self.clock = clock
        self.period_ns = period_ns
        self.tick = tick
        self.name = name
        self.priority = priority
        self.on_priority_refused = on_priority_refused
        self._stop = threading.Event()
        self._woken = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.ended = False                 # tick returned False: the loop's work is done
        self.error: Optional[BaseException] = None    # what ended the thread otherwise

    @property
    def failed(self) -> bool:
        """True once the thread has stopped neither by :meth:`stop` nor by its tick's False:
        an exception (in ``error``) or anything else that killed it (the heartbeat's test)."""
        return (self._thread.ident is not None and not self._thread.is_alive()
                and not self.ended and not self._stop.is_set())

    def start(self) -> None:
        """Start the thread (the first tick comes one period from now); call it from the
        executor's thread, which gets SCHED_FIFO at ``priority`` - 1 (if refused, the loop
        thread reports it)."""
        sys.setswitchinterval(min(sys.getswitchinterval(), RATE_LOOP_SWITCH_INTERVAL))
        if self.priority > 1:
            set_thread_priority(self.priority - 1)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and wait for the thread (a tick in progress completes)."""
        self._stop.set()
        self._woken.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """True while the thread runs."""
        return self._thread.is_alive()

    def _now(self) -> int:
        return self.clock.now().nanoseconds

    def _sleep_until(self, target_ns: int) -> None:
        """Return at ``target_ns`` of the clock, after a backward jump, or when stopped."""
        last = self._now()
        while not self._stop.is_set() and last < target_ns:
            if getattr(self.clock, 'ros_time_is_active', False):
                self._woken.wait(0.1)      # set by the jump callback on each /clock update
                self._woken.clear()
            else:
                time.sleep(min((target_ns - last) * 1e-9, 0.1))
            now = self._now()
            if now < last:
                return                     # jumped back
            last = now

    def _on_jump(self, jump) -> None:
        self._woken.set()

    def _run(self) -> None:
        try:
            self._run_ticks()
        except Exception as exc:           # the executor's heartbeat reports it (fault path)
            self.error = exc

    def _run_ticks(self) -> None:
        refused = set_thread_priority(self.priority)
        if refused:
            self.on_priority_refused(refused)
        if self.clock.clock_type == ClockType.ROS_TIME:
            threshold = JumpThreshold(min_forward=Duration(nanoseconds=1),
                                      min_backward=Duration(nanoseconds=-1),
                                      on_clock_change=True)
            with self.clock.create_jump_callback(threshold, post_callback=self._on_jump):
                self._loop()
        else:
            self._loop()

    def _loop(self) -> None:
        next_ns = self._now() + self.period_ns
        while not self._stop.is_set():
            self._sleep_until(next_ns)
            if self._stop.is_set():
                return
            now = self._now()
            if now < next_ns:                      # woke early: the clock jumped back
                next_ns = now + self.period_ns
                continue
            due = 1 + (now - next_ns) // self.period_ns
            next_ns += due * self.period_ns
            if self.tick(due) is False:
                self.ended = True
                return


def stamp_from_tau(tau: float, seconds_per_tau: float) -> Time:
    """builtin_interfaces/Time of simulation time tau * seconds_per_tau (from t = 0)."""
    t = tau * seconds_per_tau
    sec = math.floor(t)
    nanosec = int(round((t - sec) * 1e9))
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return Time(sec=int(sec), nanosec=nanosec)


def stamp_to_ns(stamp: Time) -> int:
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def finite(*values: float) -> bool:
    """True if every value is a finite number."""
    return all(math.isfinite(v) for v in values)


def raise_keyboard_interrupt(signum, frame):
    """Signal handler: end the process's main loop as Ctrl-C does (tools without a node)."""
    raise KeyboardInterrupt


class StopRequest:
    """SIGINT/SIGTERM recorded as a flag that a node's main loop polls.

    A handler that raised ``KeyboardInterrupt`` could fire while rclpy's C code runs Python
    (the generated message conversion calls the field setters) and surface there as
    ``RuntimeError: Unable to convert call argument '0'``, a crash with exit code 1. The
    flag ends the loop between callbacks instead; the loop wakes at least every 0.1 s.
    (A guard condition would wake it at once, but rclpy's EventsExecutor rejects them.)
    """

    def __init__(self) -> None:
        self.signum: Optional[int] = None

    def __bool__(self) -> bool:
        return self.signum is not None

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        self.signum = signum


def spin_node(node_class: Callable[[], Node], name: str, args: Optional[list] = None,
              executor_class: Callable = EventsExecutor) -> int:
    """``main()`` body of every node: init, spin, clean exit on SIGINT/SIGTERM.

    SIGINT and SIGTERM both end the spin as Ctrl-C does (also when the process was started
    with SIGINT ignored, as background jobs are), between two callbacks (:class:`StopRequest`),
    within 0.1 s; the node is destroyed while its context is still valid, so its last log lines
    reach /rosout, and the exit code is the node's ``exit_code`` (0 if it has none; a lifecycle
    node of this project: 1 after a fault it did not recover from). The optional protocol of a
    node: ``done`` True ends the spin; ``drain(executor)`` spins it once more before the node
    is destroyed. A node that cannot start (a parameter file rcl
    cannot read, bad parameters) exits with code 2.

    The executor is rclpy's EventsExecutor (C++; experimental in Jazzy): against the
    SingleThreadedExecutor it took the lockstep loop from 7.8 to 5.5 s per 10 periods and,
    with the nodes' RateLoop threads, the realtime p99 period jitter under two CPU hogs from
    968/1943 to 194/506 us (state/command; scripts/bench). Its timers do not follow
    simulation time (ros2/rclcpp#2457), so no node here times anything on an executor timer
    in ROS time: the realtime loops are RateLoops, the other timers steady. Its ``spin()``
    was seen to ignore signals; the ``spin_once`` loop here does not.
    """
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:      # e.g. a --params-file that is missing or not YAML
        print(f'[FATAL] [{name}]: cannot start: {exc}', file=sys.stderr)
        return 2
    stop = StopRequest()
    stop.install()
    node = None
    executor = executor_class()
    try:
        node = node_class()
        executor.add_node(node)
        while rclpy.ok() and not stop and not getattr(node, 'done', False):
            executor.spin_once(timeout_sec=0.1)
        drain = getattr(node, 'drain', None)      # a recorder takes what is already on its way
        if drain is not None and rclpy.ok():
            drain(executor)
    except ExternalShutdownException:
        pass
    except StartupError as exc:
        rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
        return 2
    finally:
        # while cleaning up, a second Ctrl-C is ignored and SIGTERM ends the process at once
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, 'exit_code', 0)
