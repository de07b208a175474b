"""The steady clock every node times its waits and watchdogs on (never ROS time).

rclpy's EventsExecutor timers do not follow simulation time (ros2/rclcpp#2457), so every
executor timer, watchdog and rate loop of the project runs on the steady clock.
"""

from rclpy.clock import Clock, ClockType


def steady_clock() -> Clock:
    """Return a new rclpy clock on steady (monotonic) time, for ``create_timer(clock=...)``.

    Returns
    -------
    rclpy.clock.Clock
        A clock of type STEADY_TIME.
    """
    return Clock(clock_type=ClockType.STEADY_TIME)
