"""The node runtime: ``spin_node`` (init, spin, signals, drain, exit code), ``StopRequest``,
``StartupError``.

The optional protocol of a node that ``spin_node`` runs, explicit in :class:`SpunNode`:
``done`` (True ends the spin), ``drain(executor)`` (spins the executor once more before the
node is destroyed, e.g. a recorder taking what is on its way) and ``exit_code`` (the
process's exit status; 0 if the node has none).
"""

import signal
import sys
from typing import Callable, Optional, Protocol

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


class SpunNode(Protocol):
    """What :func:`spin_node` uses of a node beyond rclpy's ``Node``; each one optional."""

    done: bool                   # True: the node's work is done, end the spin
    exit_code: int               # the process's exit status after the spin (default 0)

    def drain(self, executor) -> None:
        """Spin ``executor`` once more before the node is destroyed."""


class StartupError(RuntimeError):
    """Raised by a node constructor when it cannot start; main() exits non-zero."""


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
