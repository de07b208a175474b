"""``RateLoop``: a node's own timing thread (plant stepping, control loop).

As ros2_control's control loop, under SCHED_FIFO where allowed
(:func:`truss_runtime.scheduling.set_thread_priority`).
"""

import sys
import threading
import time
from typing import Any, Callable, Optional

from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration

from truss_runtime.scheduling import set_thread_priority

# GIL hand-over bound while a RateLoop runs: the loop thread waits at most this long for the
# executor thread to release the interpreter (Python's default is 5 ms, five plant periods)
RATE_LOOP_SWITCH_INTERVAL = 0.0002


class RateLoop:
    """A thread of its own that calls ``tick(due)`` once per ``period_ns`` of ``clock``.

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

    Parameters
    ----------
    clock : rclpy.clock.Clock
        The clock of the schedule.
    period_ns : int
        Period in nanoseconds of ``clock``; positive.
    tick : callable
        Called as ``tick(due)`` on the loop's thread, ``due`` >= 1 the number of periods due;
        returning False ends the loop.
    name : str
        The thread's name.
    priority : int
        SCHED_FIFO priority of the loop's thread (1-99); 0: the normal scheduler.
    on_priority_refused : callable
        Called with the reason, on the loop's thread, if the OS refuses ``priority``.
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
        """Whether the thread has stopped neither by :meth:`stop` nor by its tick's False.

        True after an exception (in ``error``) or anything else that killed the thread: what
        the node's heartbeat tests.
        """
        return (self._thread.ident is not None and not self._thread.is_alive()
                and not self.ended and not self._stop.is_set())

    def start(self) -> None:
        """Start the thread; the first tick comes one period from now.

        Call it from the executor's thread, which gets SCHED_FIFO at ``priority`` - 1 (if
        refused, the loop thread reports it).
        """
        sys.setswitchinterval(min(sys.getswitchinterval(), RATE_LOOP_SWITCH_INTERVAL))
        if self.priority > 1:
            set_thread_priority(self.priority - 1)
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop and wait for the thread (a tick in progress completes).

        Parameters
        ----------
        timeout : float
            Wall seconds to wait for the thread; called from the loop's own thread (a
            tick), it does not wait.
        """
        self._stop.set()
        self._woken.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        """Whether the thread runs."""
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
