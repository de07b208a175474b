"""The stop signals of every long-running process: the first stops it, a second ends it now.

:class:`StopRequest` is what ``spin_node`` (every node) and ``truss_device`` install for
SIGINT and SIGTERM (no rclpy, so the device, a plain Python process, shares it):

* the first SIGINT or SIGTERM is a request to stop: it is recorded (a flag the main loop
  polls) and the process stops cleanly (output made safe, counters logged, final status,
  exit code 0; 1 after a fault it did not recover from);
* any second SIGINT or SIGTERM while it stops (also while a node that ended by itself is
  still shutting down) ends the process at once: one line on stderr says so, and the exit
  code is 128 + the signal's number: 130 for SIGINT, 143 for SIGTERM, as a shell reports a
  process killed by it. The rest of the shutdown is skipped: no final status record, a
  recording left unfinished (``scripts/recover``), the actuator left to its own watchdog
  (``truss_device`` applies zero force once commands stop).

The tools without a node (``run_experiment``, ``replay``) take SIGINT and SIGTERM as Ctrl-C
instead: :func:`raise_keyboard_interrupt`.

Python runs a signal handler in the main thread between two bytecodes: the second signal
takes effect as soon as that thread is back in Python (at once while it sleeps or waits on
a lock or a socket; a call into C such as a wait for acknowledgments returns first).
"""

import os
import signal
from typing import Callable, Optional

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def forced_exit_code(signum: int) -> int:
    """Return the exit code of a process ended at once by a second ``signum``: 128 + signum.

    Parameters
    ----------
    signum : int
        The signal.

    Returns
    -------
    int
        130 for SIGINT, 143 for SIGTERM.
    """
    return 128 + signum


def raise_keyboard_interrupt(signum, frame):
    """Signal handler: end the process's main loop as Ctrl-C does (tools without a node).

    Parameters
    ----------
    signum : int
        The signal.
    frame : frame or None
        The interrupted frame (unused).

    Raises
    ------
    KeyboardInterrupt
        Always.
    """
    raise KeyboardInterrupt


class StopRequest:
    """SIGINT/SIGTERM as a stop request the main loop polls; a second one exits at once.

    A handler that raised ``KeyboardInterrupt`` could fire while rclpy's C code runs Python
    (the generated message conversion calls the field setters) and surface there as
    ``RuntimeError: Unable to convert call argument '0'``, a crash with exit code 1. The
    flag ends the loop between callbacks instead; the loop wakes at least every 0.1 s.
    (A guard condition would wake it at once, but rclpy's EventsExecutor rejects them.)

    Parameters
    ----------
    name : str
        The process's name in the line of a forced exit (the node's name).
    on_stop : callable, optional
        Called (in the handler) at the first signal, e.g. to end a loop that does not poll.
    """

    def __init__(self, name: str, on_stop: Optional[Callable[[], None]] = None) -> None:
        self.name = name
        self.on_stop = on_stop
        self.signum: Optional[int] = None

    def __bool__(self) -> bool:
        return self.signum is not None

    def install(self) -> None:
        """Make SIGINT and SIGTERM requests to stop (in place of their handlers)."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._handle)

    def _handle(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
            if self.on_stop is not None:
                self.on_stop()
            return
        code = forced_exit_code(signum)
        # os.write, not print: the main thread may be inside a print to stderr right now
        os.write(2, (f'[{self.name}]: {signal.Signals(signum).name} again while stopping: '
                     f'exiting at once with code {code}, the shutdown not completed\n')
                 .encode())
        os._exit(code)
