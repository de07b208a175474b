"""RateLoop (truss_plant.rate_loop): the realtime nodes' timing thread, in-process."""

import os
import threading
import time

import pytest


def _steady():
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


class Ticks:
    """Records the ``due`` of each tick; optional stall (seconds) in the third tick."""

    def __init__(self, stall: float = 0.0, stop_after: int = 0):
        self.dues = []
        self.stall = stall
        self.stop_after = stop_after
        self.thread_names = set()

    def __call__(self, due):
        self.dues.append(due)
        self.thread_names.add(threading.current_thread().name)
        if self.stall and len(self.dues) == 3:
            time.sleep(self.stall)
        return not (self.stop_after and len(self.dues) >= self.stop_after)


def test_ticks_at_the_period_on_its_own_thread_and_stops():
    from truss_plant.rate_loop import RateLoop
    ticks = Ticks()
    loop = RateLoop(_steady(), 2_000_000, ticks, 'test_loop')
    loop.start()
    time.sleep(0.4)
    loop.stop()
    assert not loop.running
    assert ticks.thread_names == {'test_loop'}
    assert 180 <= sum(ticks.dues) <= 201          # 0.4 s / 2 ms, absolute schedule
    n = len(ticks.dues)
    time.sleep(0.02)
    assert len(ticks.dues) == n                   # stopped means no more ticks


def test_a_late_tick_gets_the_periods_it_missed_and_the_schedule_holds():
    from truss_plant.rate_loop import RateLoop
    ticks = Ticks(stall=0.021)
    loop = RateLoop(_steady(), 2_000_000, ticks, 'test_loop')
    start = time.monotonic()
    loop.start()
    time.sleep(0.3)
    loop.stop()
    elapsed = time.monotonic() - start
    assert max(ticks.dues) >= 10                  # the 21 ms stall: 10 or 11 periods at once
    assert abs(sum(ticks.dues) - elapsed / 0.002) <= 2


def test_tick_returning_false_ends_the_loop():
    from truss_plant.rate_loop import RateLoop
    ticks = Ticks(stop_after=5)
    loop = RateLoop(_steady(), 1_000_000, ticks, 'test_loop')
    loop.start()
    time.sleep(0.1)
    assert not loop.running
    assert len(ticks.dues) == 5
    loop.stop()                                   # stopping an ended loop is fine


def test_refused_priority_is_reported_and_the_loop_runs_anyway(monkeypatch):
    from truss_plant import rate_loop

    def refuse(pid, policy, param):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    reasons = []
    ticks = Ticks(stop_after=3)
    loop = rate_loop.RateLoop(_steady(), 1_000_000, ticks, 'test_loop', priority=50,
                              on_priority_refused=reasons.append)
    loop.start()
    time.sleep(0.1)
    loop.stop()
    assert len(ticks.dues) == 3
    assert len(reasons) == 1 and 'Operation not permitted' in reasons[0]
    assert rate_loop.set_thread_priority(0) is None      # 0: nothing asked, nothing refused


def test_bad_period_is_rejected():
    from truss_plant.rate_loop import RateLoop
    with pytest.raises(ValueError, match='period 0 ns'):
        RateLoop(_steady(), 0, Ticks(), 'test_loop')


def test_follows_simulation_time_and_restarts_after_a_backward_jump():
    """Under ROS time with /clock active the loop ticks per simulated period, whatever the
    wall time, and a clock that jumps back (a restarted simulation) does not stall it."""
    from builtin_interfaces.msg import Time
    from rclpy.clock import ROSClock
    from rclpy.time_source import TimeSource
    from rosgraph_msgs.msg import Clock as ClockMsg
    from truss_plant.rate_loop import RateLoop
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
    time.sleep(0.05)
    assert 19 <= sum(ticks.dues) <= 20
    before = sum(ticks.dues)
    set_time(0)                                   # jumped back
    time.sleep(0.05)
    for ms in range(1, 51):
        set_time(ms)
        time.sleep(0.0005)
    time.sleep(0.05)
    loop.stop()
    assert 9 <= sum(ticks.dues) - before <= 10


def test_a_tick_that_raises_ends_the_thread_as_failed_with_the_exception():
    """What the nodes' heartbeat looks for: failed only for a thread that died by itself."""
    from truss_plant.rate_loop import RateLoop

    def broken(due):
        raise OSError('sensor bus: no answer')
    loop = RateLoop(_steady(), 1_000_000, broken, 'test_loop')
    assert not loop.failed                        # not started
    loop.start()
    deadline = time.monotonic() + 5.0
    while loop.running and time.monotonic() < deadline:
        time.sleep(0.01)
    assert loop.failed and isinstance(loop.error, OSError) and not loop.ended
    ended = RateLoop(_steady(), 1_000_000, Ticks(stop_after=2), 'test_loop')
    ended.start()
    while ended.running and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ended.ended and not ended.failed and ended.error is None
    stopped = RateLoop(_steady(), 1_000_000, Ticks(), 'test_loop')
    stopped.start()
    stopped.stop()
    assert not stopped.running and not stopped.failed
