"""A process's machine-readable status: what other processes learn from it, never its log.

A node given a path in its ``status_file`` parameter keeps one JSON object there, rewritten
whole at each event (written to a temporary file beside it, then renamed over it), so a
reader sees the previous status or the new one, never half of one. Logs are for people and
may be reworded freely; runners, benchmarks and tests read this file instead.

The fields (each present once the event that sets it happened; ``docs/interface.md``):

``node``, ``pid``
    the node's fully qualified name and the process id (from the start);
``lifecycle_state``
    a managed node's state label after each transition (``unconfigured``, ``active``, ...);
``fault``
    the reason of the fault the node took its fault path for (``null`` after a successful
    configure);
``progress``
    the plant's simulated time ``{"tau": ..., "tau_end": ...}`` (nondimensional time τ),
    at least every 5 % of a run of known length;
``acknowledged``
    the plant after a run it ended itself: ``true`` if every subscriber acknowledged its
    last states within ``ack_timeout``;
``address``
    the live view's WebSocket URL once it serves (``truss_device``: its UDP address, and
    beside it ``session``, ``driver``, ``driver_session`` and ``command_stale``);
``parameter_writes``, ``subscribers``, ``unsubscriptions``, ``watched``
    whether the live view's clients may set parameters, its client ids per topic, its
    unsubscriptions per topic so far, and the parameters its clients watch;
``counters``
    the node's counters (those of ``/diagnostics``), at each publication and at shutdown;
``final``
    ``true`` once the node is destroyed: ``counters`` are then the last ones.

No rclpy: :func:`read_status` serves runners that are not ROS nodes.
"""

import json
import os
import tempfile
import threading
from typing import Any, Optional

from truss_runtime.params import STRING, ParamSpec

STATUS_FILE = ParamSpec(
    'status_file', STRING, '', "Path of a JSON file the node rewrites at each event (state, "
    'fault, progress, counters; docs/interface.md) for other processes to read; empty: none.',
    read_only=True)


class StatusFile:
    """The status of one node at ``path`` (nothing is written when ``path`` is empty).

    :meth:`update` may be called from any thread (a node's executor and its own threads).
    The status starts with ``node`` and ``pid`` and is written at once.

    Parameters
    ----------
    path : str
        The file; empty for none.
    node : str
        The node's fully qualified name (or the process's name).
    """

    def __init__(self, path: str, node: str):
        self.path = path
        self.fields: dict = {'node': node, 'pid': os.getpid()}
        self._lock = threading.Lock()
        self.update()

    def update(self, **fields: Any) -> None:
        """Merge ``fields`` into the status and rewrite the file atomically.

        Thread-safe: the executor and other threads of a node may both call it.

        Parameters
        ----------
        **fields
            Status fields (JSON-serializable; anything else is written as its ``str``).
        """
        with self._lock:
            self._write(fields)

    def _write(self, fields: dict) -> None:
        self.fields.update(fields)
        if not self.path:
            return
        directory = os.path.dirname(os.path.abspath(self.path))
        fd, tmp = tempfile.mkstemp(prefix='.status-', dir=directory)
        try:
            os.fchmod(fd, 0o644)        # as the other files of a run, not mkstemp's 0600
            with os.fdopen(fd, 'w', encoding='utf-8') as f:
                json.dump(self.fields, f, default=str)
            os.replace(tmp, self.path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise


def read_status(path: Optional[str]) -> dict:
    """Return the status a node last wrote at ``path``.

    Parameters
    ----------
    path : str or None
        The node's ``status_file``.

    Returns
    -------
    dict
        The status fields; ``{}`` before the first write, or for an empty path.
    """
    if not path:
        return {}
    try:
        with open(path, encoding='utf-8') as f:
            return json.load(f)
    except (OSError, ValueError):
        return {}
