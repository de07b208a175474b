"""What the Foxglove SDK's server refuses, drops and closes, counted from its log records.

foxglove-sdk 0.30.3 handles the WebSocket connections in Rust and tells the Python side
nothing of what a client sent wrong or of the messages it dropped; it only logs them, through
Python's :mod:`logging` (pyo3-log: the Rust module ``foxglove::websocket::server`` logs as the
logger ``foxglove.websocket.server``). :class:`SdkLogCounter` is a handler on those loggers
that counts, per kind, the records of :data:`COUNTED` (the SDK's own wording) and passes
those and the SDK's warnings and errors on to the node's log, each kind at most once per
:data:`LOG_PERIOD` seconds with the number of like ones left out.

Only the records of the modules :data:`SDK_LOG_FILTER` lets through reach Python. The SDK
logs some records while it holds a lock of a client: its channels (the refusal of a
subscription of an unknown channel) or its subscriptions (a second subscription of a
channel). pyo3-log takes the GIL to hand a record to Python, while the bridge's executor holds
the GIL in ``Channel.log``, ``Channel()`` or ``close()``, which wait for those locks: the
process deadlocks (a client that subscribes unknown channels while a channel comes or goes is
enough, with the SDK's default logging too). So the records of ``connected_client``, the
module that logs under those locks (the messages it refuses among them), are dropped in
Rust, where no GIL is needed: the filter is the SDK's ``FOXGLOVE_LOG_LEVEL``, which
:func:`install` sets before the server starts (the SDK reads it once per process, when its
first server starts).
"""

import logging
import os
import threading
import time
from typing import Callable, Dict, Tuple

SDK_LOGGER = 'foxglove.websocket'
# FOXGLOVE_LOG_LEVEL directives: the SDK's WebSocket modules that log under no lock of a
# client at INFO, the others off (connected_client logs under a client's locks)
SDK_LOG_FILTER = ('foxglove::websocket=off', 'foxglove::websocket::connected_client=off',
                  'foxglove::websocket::server=info',
                  'foxglove::websocket::connected_client::poller=info',
                  'foxglove::websocket::connected_client::send_lossy=info')
LOG_PERIOD = 5.0            # wall seconds between two log lines of one kind

# counter -> what its records begin with (foxglove-sdk 0.30.3, rust/foxglove/src/websocket/)
COUNTED: Dict[str, Tuple[str, ...]] = {
    # a connection that completed its handshake (the record names the client's address)
    'client_connections': ('Registered client',),
    # a frame that breaks the WebSocket protocol (an opcode RFC 6455 does not define, a frame
    # over 16 MiB, a message over 64 MiB, an unmasked frame): the SDK closes the connection
    'client_protocol_errors': ('Error receiving from client',),
    # an HTTP request the SDK does not upgrade: a WebSocket handshake without the subprotocol
    # foxglove.sdk.v1 (answered 400), or not a WebSocket handshake (closed)
    'handshakes_refused': ('Dropping client',),
    # a client's outbox was full and its oldest messages were dropped; the SDK reports it at
    # most once per 30 s per process, so this counts reports, not messages
    'client_outbox_full_reports': ('outbox for client',),
}
DROPS_FLAG = 'client_outbox_drops_happened'
DROPS_KEY = 'client_outbox_full_reports'


class SdkLogCounter(logging.Handler):
    """Count the SDK's records of :data:`COUNTED` into ``counters`` (guarded by ``lock``).

    ``counters`` gets each key of :data:`COUNTED` at 0 and :data:`DROPS_FLAG` False; the flag
    turns True at the first outbox report. The counted records and those at WARNING and above
    go to ``log(warn, text)`` (the node's log; ``warn`` for the records at WARNING and above
    and the outbox reports, else info), each kind at most once per ``period`` seconds, saying
    how many like records were left out since.
    """

    def __init__(self, counters: dict, lock: threading.Lock,
                 log: Callable[[bool, str], None], period: float = LOG_PERIOD):
        super().__init__(logging.DEBUG)
        self.counters = counters
        self.counter_lock = lock
        self.log = log
        self.period = period
        self.last_logged: Dict[str, float] = {}
        self.left_out: Dict[str, int] = {}
        with lock:
            counters.update({key: 0 for key in COUNTED})
            counters[DROPS_FLAG] = False

    @staticmethod
    def kind(message: str):
        """Return the counter of a record's message, or None if it is not counted."""
        for key, prefixes in COUNTED.items():
            if message.startswith(prefixes):
                return key
        return None

    def emit(self, record: logging.LogRecord) -> None:
        """Count the record and pass it on, as the class says (on the SDK's threads)."""
        message = record.getMessage()
        key = self.kind(message)
        if key is not None:
            with self.counter_lock:
                self.counters[key] += 1
                if key == DROPS_KEY:
                    self.counters[DROPS_FLAG] = True
        if key is not None or record.levelno >= logging.WARNING:
            self._pass_on(key or record.name, message,
                          record.levelno >= logging.WARNING or key == DROPS_KEY)

    def _pass_on(self, kind: str, message: str, warn: bool) -> None:
        now = time.monotonic()
        last = self.last_logged.get(kind)
        if last is not None and now - last < self.period:
            self.left_out[kind] = self.left_out.get(kind, 0) + 1
            return
        self.last_logged[kind] = now
        left_out = self.left_out.pop(kind, 0)
        more = f' ({left_out} more like it since the last one logged)' if left_out else ''
        self.log(warn, f'foxglove-sdk: {message}{more}')


def install(handler: SdkLogCounter) -> None:
    """Attach ``handler`` to the SDK's WebSocket loggers and set the SDK's filter.

    Before the process's first server starts. :data:`SDK_LOG_FILTER` goes after the
    directives ``FOXGLOVE_LOG_LEVEL`` has already (or ``warn``), so it wins for its modules.
    The records stop at the handler (they are not propagated to the root logger, whose handler
    would print every one on stderr); the handler passes on what people should read.
    """
    given = os.environ.get('FOXGLOVE_LOG_LEVEL', '').strip()
    os.environ['FOXGLOVE_LOG_LEVEL'] = ','.join([given or 'warn', *SDK_LOG_FILTER])
    logger = logging.getLogger(SDK_LOGGER)
    logger.setLevel(logging.INFO)
    logger.addHandler(handler)
    logger.propagate = False
