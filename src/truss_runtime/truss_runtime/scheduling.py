"""Real-time scheduling of the calling thread (no rclpy).

For the nodes' own timing threads (:mod:`truss_runtime.rate_loop`) and for the rig emulator
(:mod:`truss_plant.hardware.device`).
"""

import os
from typing import Optional


def set_thread_priority(priority: int) -> Optional[str]:
    """Run the calling thread under SCHED_FIFO at ``priority``.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority 1-99; 0 leaves the thread's scheduling alone.

    Returns
    -------
    str or None
        None on success, else why the OS refused (no CAP_SYS_NICE and no rtprio limit, or
        not Linux): the caller warns and goes on at normal priority, as ros2_control does.
    """
    if priority == 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        return f'{type(exc).__name__}: {exc}'
    return None
