"""The timing parameters every loop node shares (pure data, no rclpy).

``TIMING_PARAMS`` belong in the ``/**`` section of a parameter file: plant and controller
must agree on them. ``THREAD_PRIORITY`` and ``AUTOSTART`` are declared by each managed node.
"""

from truss_runtime.params import BOOL, DOUBLE, INTEGER, STRING, ParamSpec

CONTROL_RATE_FACTOR = ParamSpec(
    'control_rate_factor', DOUBLE, 200.0, 'Control samples per unit tau are '
    'control_rate_factor*Omega/pi; a whole fraction of plant_rate_factor.',
    minimum=0.0, exclusive_minimum=True, read_only=True)

TIME_MODES = ('lockstep', 'realtime')

TIMING_PARAMS = [
    ParamSpec('time_mode', STRING, 'lockstep', "'lockstep': the plant waits at each control "
              "instant for the command answering that step (deterministic, as fast as the "
              "machine allows); 'realtime': both nodes run at their own rates, nobody waits.",
              choices=TIME_MODES, read_only=True),
    ParamSpec('seconds_per_tau', DOUBLE, 1.0, 'Seconds of ROS time per unit of '
              'nondimensional time tau (the time scale of stamps, /clock and the realtime loops).',
              minimum=0.0, exclusive_minimum=True, read_only=True),
    CONTROL_RATE_FACTOR,
]

THREAD_PRIORITY = ParamSpec(
    'thread_priority', INTEGER, 50, "Realtime: SCHED_FIFO priority (1-99) of the node's own "
    'timing thread (plant stepping, control loop), its executor one lower; 0: the normal '
    'scheduler. If the OS refuses (it needs CAP_SYS_NICE or an rtprio limit), the node warns '
    'and runs at normal priority.',
    minimum=0, maximum=99, read_only=True)

AUTOSTART = ParamSpec(
    'autostart', BOOL, True, 'Lifecycle: configure and activate the node at start (false: '
    'it waits unconfigured for ~/change_state, e.g. ros2 lifecycle set). Parameters marked '
    'read-only need a reconfiguration: refused while the node is configured.', read_only=True)

