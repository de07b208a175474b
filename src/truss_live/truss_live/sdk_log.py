"""What the Foxglove SDK's server refuses, drops and closes, counted from its log records.

foxglove-sdk 0.30.3 handles the WebSocket connections in Rust and tells the Python side
nothing of what a client sent wrong or of the messages it dropped; it only logs them, through
Python's :mod:`logging` (pyo3-log: the Rust module ``foxglove::websocket::server`` logs as the
logger ``foxglove.websocket.server``). :class:`SdkLogCounter` is a handler on those loggers
that counts, per kind, the records of :data:`COUNTED` (the SDK's own wording) and passes
those and the SDK's warnings and errors on to the node's log, each kind at most once per
:data:`LOG_PERIOD` seconds with the number of like ones left out.

pyo3-log reads a logger's level when the SDK first logs through it, so :func:`install` must
run before the server starts. ``FOXGLOVE_LOG_LEVEL`` in the environment overrides these levels
(the SDK reads it first): the counts are then incomplete.
"""

import logging
import threading
import time
from typing import Callable, Dict, Tuple

SDK_LOGGER = 'foxglove.websocket'
# the records that only the debug level carries: the error or warning status the SDK sends a
# client for a message it refuses or ignores
DEBUG_LOGGER = 'foxglove.websocket.connected_client'
LOG_PERIOD = 5.0            # wall seconds between two log lines of one kind

# counter -> what its records begin with (foxglove-sdk 0.30.3, rust/foxglove/src/websocket/)
COUNTED: Dict[str, Tuple[str, ...]] = {
    # a message refused with an error status sent back: text that is not JSON, an unknown
    # "op", a binary message of an unknown opcode, a subscription of an unknown channel or of a
    # used subscription id, a request of a capability the server does not offer
    'client_messages_refused': ('Sending error to client',),
    # a message ignored: with a warning status sent back (a second subscription of a channel,
    # the unadvertisement of a channel the client never advertised), or an empty binary one
    'client_messages_ignored': ('Sending warning to client', 'Received empty binary message'),
    # a frame that breaks the WebSocket protocol (an opcode RFC 6455 does not define, a frame
    # over 16 MiB, a message over 64 MiB, an unmasked frame): the SDK closes the connection
    'client_protocol_errors': ('Error receiving from client',),
    # an HTTP request the SDK does not upgrade (not a WebSocket handshake, or without the
    # subprotocol foxglove.sdk.v1): answered 400 and closed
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
    go to ``log(text)`` (the node's warning log), each kind at most once per ``period``
    seconds, saying how many like records were left out since.
    """

    def __init__(self, counters: dict, lock: threading.Lock, log: Callable[[str], None],
                 period: float = LOG_PERIOD):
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
            self._pass_on(key or record.name, message)

    def _pass_on(self, kind: str, message: str) -> None:
        now = time.monotonic()
        last = self.last_logged.get(kind)
        if last is not None and now - last < self.period:
            self.left_out[kind] = self.left_out.get(kind, 0) + 1
            return
        self.last_logged[kind] = now
        left_out = self.left_out.pop(kind, 0)
        more = f' ({left_out} more like it since the last one logged)' if left_out else ''
        self.log(f'foxglove-sdk: {message}{more}')


def install(handler: SdkLogCounter) -> None:
    """Attach ``handler`` to the SDK's WebSocket loggers; before the server starts.

    The records stop there (they are not propagated to the root logger, whose last-resort
    handler would print every one on stderr); the handler passes on what people should read.
    """
    logger = logging.getLogger(SDK_LOGGER)
    logger.setLevel(logging.INFO)
    logging.getLogger(DEBUG_LOGGER).setLevel(logging.DEBUG)
    logger.addHandler(handler)
    logger.propagate = False
