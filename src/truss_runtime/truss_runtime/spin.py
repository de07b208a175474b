"""The node runtime: ``spin_node`` and ``StartupError``.

:func:`spin_node` is the ``main()`` of every node: init, spin, signals (the stop request of
:mod:`truss_runtime.signals`), drain, exit code.
The optional protocol of a node that ``spin_node`` runs, explicit in :class:`SpunNode`:
``done`` (True ends the spin), ``drain(executor)`` (spins the executor once more before the
node is destroyed, e.g. a recorder taking what is on its way) and ``exit_code`` (the
process's exit status; 0 if the node has none).
"""

import sys
from typing import Callable, Optional, Protocol

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from truss_runtime.signals import StopRequest


class SpunNode(Protocol):
    """What :func:`spin_node` uses of a node beyond rclpy's ``Node``; each one optional."""

    done: bool                   # True: the node's work is done, end the spin
    exit_code: int               # the process's exit status after the spin (default 0)

    def drain(self, executor) -> None:
        """Spin ``executor`` once more before the node is destroyed.

        Parameters
        ----------
        executor : rclpy.executors.Executor
            The executor that spun the node.
        """


class StartupError(RuntimeError):
    """Raised by a node constructor when it cannot start; main() exits non-zero."""


def spin_node(node_class: Callable[[], Node], name: str, args: Optional[list] = None,
              executor_class: Callable = EventsExecutor) -> int:
    """Run a node as the ``main()`` body of every node: init, spin, clean exit on a signal.

    SIGINT and SIGTERM both end the spin as Ctrl-C does (also when the process was started
    with SIGINT ignored, as background jobs are), between two callbacks
    (:class:`~truss_runtime.signals.StopRequest`), within 0.1 s: the loop is ``spin_once``
    with a timeout, which sees the request. The node is destroyed while its context is still
    valid, so its last log lines reach /rosout. A second SIGINT or SIGTERM at any time after
    the first (the drain and the node's shutdown included) ends the process at once with
    exit code 130 or 143 and one line on stderr. The optional protocol of a node
    (:class:`SpunNode`): ``done`` True ends the spin; ``drain(executor)`` spins it once more
    before the node is destroyed.

    The default executor is rclpy's EventsExecutor (C++; experimental in Jazzy); scripts/bench
    compares it with the SingleThreadedExecutor. Its timers do not follow simulation time
    (ros2/rclcpp#2457), so no node here times anything on an executor timer in ROS time: the
    realtime loops are RateLoops, the other timers steady.

    Parameters
    ----------
    node_class : callable
        Builds the node (called after ``rclpy.init``); raises :class:`StartupError` if the
        node cannot start.
    name : str
        The node's name, for the messages of a failed start.
    args : list, optional
        Command-line arguments for ``rclpy.init`` (default: ``sys.argv``).
    executor_class : callable
        Builds the executor.

    Returns
    -------
    int
        The process's exit code: the node's ``exit_code`` (0 if it has none; a lifecycle node
        of this project: 1 after a fault it did not recover from), or 2 if the node cannot
        start (a parameter file rcl cannot read, bad parameters). (A second stop signal
        exits at once, with 130 or 143, and does not return.)
    """
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except _rclpy.RCLError as exc:      # e.g. a --params-file that is missing or not YAML
        print(f'[FATAL] [{name}]: cannot start: {exc}', file=sys.stderr)
        return 2
    stop = StopRequest(name)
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
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return getattr(node, 'exit_code', 0)
