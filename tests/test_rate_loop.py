"""RateLoop (truss_runtime.rate_loop): the realtime nodes' timing thread, in-process."""

import os
import threading
import time

import numpy as np
import pytest

from conftest import wait_for


def _steady():
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


class Ticks:
    """Records the ``due`` of each tick; optional stall (seconds) in the third tick."""

    def __init__(self, stall: float = 0.0, stop_after: int = 0):
        self.dues = []
        self.times = []                 # time.monotonic() at each tick
        self.stall = stall
        self.stop_after = stop_after
        self.thread_names = set()

    def __call__(self, due):
        self.times.append(time.monotonic())
        self.dues.append(due)
        self.thread_names.add(threading.current_thread().name)
        if self.stall and len(self.dues) == 3:
            time.sleep(self.stall)
        return not (self.stop_after and len(self.dues) >= self.stop_after)


def test_ticks_at_the_period_on_its_own_thread_and_stops():
    from truss_runtime.rate_loop import RateLoop
    ticks = Ticks()
    loop = RateLoop(_steady(), 2_000_000, ticks, 'test_loop')
    start = time.monotonic()
    loop.start()
    wait_for(lambda: sum(ticks.dues) >= 200, 20.0, '200 periods of 2 ms ticked')
    loop.stop()
    stopped = time.monotonic()
    assert not loop.running                       # the thread ended: no tick after stop()
    assert ticks.thread_names == {'test_loop'}
    periods = np.cumsum(ticks.dues)               # absolute schedule: never ahead of time
    assert np.all(np.array(ticks.times) - start >= periods * 0.002), 'a tick came early'
    assert periods[-1] <= (stopped - start) / 0.002


def test_a_late_tick_gets_the_periods_it_missed_and_the_schedule_holds():
    """Check that a late tick gets the periods it missed and the schedule holds.

    A 21 ms stall in the third tick: the next tick is passed the 10 or more periods due,
    and the schedule stays origin + k period: the ticks' lag behind it does not grow (a
    schedule restarted after a late tick would lag by that tick's lateness from then on).
    """
    from truss_runtime.rate_loop import RateLoop
    ticks = Ticks(stall=0.021)
    loop = RateLoop(_steady(), 2_000_000, ticks, 'test_loop')
    start = time.monotonic()
    loop.start()
    wait_for(lambda: len(ticks.dues) >= 100, 20.0, '100 ticks of a 2 ms loop')
    loop.stop()
    assert max(ticks.dues) >= 10                  # the 21 ms stall: 10 or more at once
    periods = np.cumsum(ticks.dues)
    behind = (np.array(ticks.times) - start) / 0.002 - periods   # periods the tick is late
    assert np.all(behind >= 0), 'a tick came early'
    # lag past the loop's own origin (its thread starts after ``start``: the least lag)
    assert np.median(behind[-50:]) - behind.min() < 2.0, behind


def test_tick_returning_false_ends_the_loop():
    from truss_runtime.rate_loop import RateLoop
    ticks = Ticks(stop_after=5)
    loop = RateLoop(_steady(), 1_000_000, ticks, 'test_loop')
    loop.start()
    wait_for(lambda: not loop.running, 10.0, 'the loop ended after tick returned False')
    assert len(ticks.dues) == 5
    loop.stop()                                   # stopping an ended loop is fine


def test_refused_priority_is_reported_and_the_loop_runs_anyway(monkeypatch):
    from truss_runtime import rate_loop

    def refuse(pid, policy, param):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    reasons = []
    ticks = Ticks(stop_after=3)
    loop = rate_loop.RateLoop(_steady(), 1_000_000, ticks, 'test_loop', priority=50,
                              on_priority_refused=reasons.append)
    loop.start()
    wait_for(lambda: not loop.running, 10.0, 'the loop ended after its third tick')
    assert len(ticks.dues) == 3
    assert len(reasons) == 1 and 'Operation not permitted' in reasons[0]
    assert rate_loop.set_thread_priority(0) is None      # 0: nothing asked, nothing refused


def test_bad_period_is_rejected():
    from truss_runtime.rate_loop import RateLoop
    with pytest.raises(ValueError, match='period 0 ns'):
        RateLoop(_steady(), 0, Ticks(), 'test_loop')


def test_follows_simulation_time_and_restarts_after_a_backward_jump():
    """Check that the loop follows simulation time and survives a backward jump.

    Under ROS time with /clock active the loop ticks per simulated period, whatever the
    wall time, and a clock that jumps back (a restarted simulation) does not stall it.
    """
    from builtin_interfaces.msg import Time
    from rclpy.clock import ROSClock
    from rclpy.time_source import TimeSource
    from rosgraph_msgs.msg import Clock as ClockMsg

    from truss_runtime.rate_loop import RateLoop
    clock = ROSClock()
    source = TimeSource()
    source.attach_clock(clock)
    source.ros_time_is_active = True

    def set_time(ms):
        source.clock_callback(ClockMsg(clock=Time(sec=ms // 1000,
                                                  nanosec=(ms % 1000) * 1_000_000)))
    set_time(10_000)
    ticks = Ticks()
    loop = RateLoop(clock, 5_000_000, ticks, 'test_loop')      # 5 ms of simulated time
    loop.start()
    time.sleep(0.05)
    assert ticks.dues == []                       # simulated time stands still: no tick
    for ms in range(10_001, 10_101):              # 100 ms simulated, 1 ms per update
        set_time(ms)
        time.sleep(0.0005)
    wait_for(lambda: sum(ticks.dues) >= 19, 10.0, '19 periods ticked after 100 ms of /clock')
    assert sum(ticks.dues) <= 20
    before = sum(ticks.dues)
    set_time(0)                                   # jumped back
    for ms in range(1, 51):
        set_time(ms)
        time.sleep(0.0005)
    wait_for(lambda: sum(ticks.dues) - before >= 9, 10.0,
             '9 periods ticked after the backward jump and 50 ms of /clock')
    loop.stop()
    assert sum(ticks.dues) - before <= 10


def test_a_tick_that_raises_ends_the_thread_as_failed_with_the_exception():
    """What the nodes' heartbeat looks for: failed only for a thread that died by itself."""
    from truss_runtime.rate_loop import RateLoop

    def broken(due):
        raise OSError('sensor bus: no answer')
    loop = RateLoop(_steady(), 1_000_000, broken, 'test_loop')
    assert not loop.failed                        # not started
    loop.start()
    wait_for(lambda: not loop.running, 10.0, 'the raising tick ended the thread')
    assert loop.failed and isinstance(loop.error, OSError) and not loop.ended
    ended = RateLoop(_steady(), 1_000_000, Ticks(stop_after=2), 'test_loop')
    ended.start()
    wait_for(lambda: not ended.running, 10.0, 'the loop ended after its second tick')
    assert ended.ended and not ended.failed and ended.error is None
    stopped = RateLoop(_steady(), 1_000_000, Ticks(), 'test_loop')
    stopped.start()
    stopped.stop()
    assert not stopped.running and not stopped.failed
