"""The truss device's UDP protocol: small, versioned, binary (no rclpy).

One datagram is one packet, all fields in network byte order (``struct``)::

    header (28 bytes)
      magic        4s  b'TRUS'
      version      B   PROTOCOL_VERSION (1); a receiver rejects any other
      kind         B   SENSOR (1, device -> driver) or ACTUATOR (2, driver -> device)
      payload_len  H   bytes of the payload: 41 for SENSOR, 8 for ACTUATOR
      session      I   the sender's session, random at its start (a restart changes it)
      sequence     Q   0, 1, 2, ... per session; a SENSOR packet's sequence is its step k
      time_ns      Q   the sender's own clock: monotonic ns since its session began
    payload
      SENSOR       x d, x_dot d, force d, step_size d, period_ns Q, flags B
      ACTUATOR     force d
    crc32          I   zlib.crc32 of header and payload

SENSOR: the sample k of the truss (x = X/L0 and dx/dtau at tau = k h), the force applied
over the step that ended at it (u, nondimensional), the device's step h (tau) and its wall
period (ns), and ``flags`` (``FLAG_COMMAND_STALE``: no actuator packet came within the
device's command timeout, so it applies zero force). ACTUATOR: the force u to hold until the
next one. :func:`decode` rejects a datagram it cannot trust (:class:`ProtocolError`, with the
reason); it never guesses.
"""

from dataclasses import dataclass
import math
import struct
from typing import Union
import zlib

MAGIC = b'TRUS'
PROTOCOL_VERSION = 1
SENSOR = 1
ACTUATOR = 2
KIND_NAMES = {SENSOR: 'sensor', ACTUATOR: 'actuator'}
FLAG_COMMAND_STALE = 0x01

HEADER = struct.Struct('!4sBBHIQQ')
SENSOR_PAYLOAD = struct.Struct('!ddddQB')
ACTUATOR_PAYLOAD = struct.Struct('!d')
CRC = struct.Struct('!I')
PAYLOADS = {SENSOR: SENSOR_PAYLOAD, ACTUATOR: ACTUATOR_PAYLOAD}
MAX_PACKET_SIZE = HEADER.size + max(p.size for p in PAYLOADS.values()) + CRC.size
# datagrams one receive takes at most, at either end: a flood of any rate leaves the rest
# in the socket (or to the kernel's drops) instead of holding the loop that receives
MAX_DATAGRAMS_PER_RECEIVE = 256
MAX_SESSION = 2**32 - 1
MAX_SEQUENCE = 2**64 - 1


def wall_period_ns(step_size: float, seconds_per_tau: float) -> int:
    """Return the ``period_ns`` of a SENSOR packet: one step h of wall time, in whole ns.

    That is round(h * seconds_per_tau * 1e9), as both ends compute it (the nodes' realtime
    period too).
    """
    return int(round(step_size * seconds_per_tau * 1e9))


class ProtocolError(ValueError):
    """A datagram that is not a valid packet; the message says what is wrong with it."""


@dataclass(frozen=True)
class SensorSample:
    """SENSOR payload: sample k of the truss as the device measured it."""

    x: float
    x_dot: float
    force: float          # u applied over the step that ended at this sample
    step_size: float      # h in tau
    period_ns: int        # wall time per step on the device's clock
    flags: int = 0

    @property
    def command_stale(self) -> bool:
        """True if the device zeroed its force because commands stopped."""
        return bool(self.flags & FLAG_COMMAND_STALE)


@dataclass(frozen=True)
class ActuatorCommand:
    """ACTUATOR payload: the force u to hold (zero-order hold) until the next command."""

    force: float


@dataclass(frozen=True)
class Packet:
    """A decoded packet: header fields and payload."""

    kind: int
    session: int
    sequence: int
    time_ns: int
    payload: Union[SensorSample, ActuatorCommand]


def _check_header_fields(session: int, sequence: int, time_ns: int) -> None:
    for name, value, top in (('session', session, MAX_SESSION),
                             ('sequence', sequence, MAX_SEQUENCE),
                             ('time_ns', time_ns, MAX_SEQUENCE)):
        if not 0 <= value <= top:
            raise ProtocolError(f'{name} {value} is outside 0..{top}')


def _frame(kind: int, session: int, sequence: int, time_ns: int, payload: bytes) -> bytes:
    _check_header_fields(session, sequence, time_ns)
    body = HEADER.pack(MAGIC, PROTOCOL_VERSION, kind, len(payload), session, sequence,
                       time_ns) + payload
    return body + CRC.pack(zlib.crc32(body))


def _check_finite(**values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ProtocolError(f'{name} = {value!r} is not finite')


def encode_sensor(session: int, sequence: int, time_ns: int, sample: SensorSample) -> bytes:
    """Encode the SENSOR datagram of ``sample`` (step ``sequence``).

    ``time_ns`` is the device time of the sample; ProtocolError on a bad field.
    """
    _check_finite(x=sample.x, x_dot=sample.x_dot, force=sample.force,
                  step_size=sample.step_size)
    if not (sample.step_size > 0 and 0 < sample.period_ns <= MAX_SEQUENCE
            and 0 <= sample.flags <= 255):
        raise ProtocolError(f'step_size {sample.step_size!r}, period_ns {sample.period_ns!r} '
                            f'must be positive and flags {sample.flags!r} a byte')
    return _frame(SENSOR, session, sequence, time_ns, SENSOR_PAYLOAD.pack(
        sample.x, sample.x_dot, sample.force, sample.step_size, sample.period_ns,
        sample.flags))


def encode_actuator(session: int, sequence: int, time_ns: int, force: float) -> bytes:
    """Encode the ACTUATOR datagram commanding ``force``; ProtocolError on a bad field."""
    _check_finite(force=force)
    return _frame(ACTUATOR, session, sequence, time_ns, ACTUATOR_PAYLOAD.pack(force))


def decode(data: bytes) -> Packet:
    """Decode the packet in datagram ``data``; ProtocolError names the first thing wrong."""
    size = len(data)
    if size < HEADER.size + CRC.size:
        raise ProtocolError(f'too short: {size} bytes (a packet has at least '
                            f'{HEADER.size + CRC.size})')
    if size > MAX_PACKET_SIZE:
        raise ProtocolError(f'too long: {size} bytes (a packet has at most {MAX_PACKET_SIZE})')
    magic, version, kind, payload_len, session, sequence, time_ns = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f'wrong magic {magic!r} (expected {MAGIC!r})')
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f'protocol version {version} (this end speaks {PROTOCOL_VERSION})')
    if kind not in PAYLOADS:
        raise ProtocolError(f'unknown kind {kind}')
    layout = PAYLOADS[kind]
    if payload_len != layout.size:
        raise ProtocolError(f'{KIND_NAMES[kind]} payload length {payload_len} '
                            f'(expected {layout.size})')
    if size != HEADER.size + payload_len + CRC.size:
        raise ProtocolError(f'{size} bytes for a {payload_len}-byte payload (expected '
                            f'{HEADER.size + payload_len + CRC.size})')
    body_end = HEADER.size + payload_len
    (crc,) = CRC.unpack_from(data, body_end)
    if crc != zlib.crc32(data[:body_end]):
        raise ProtocolError('CRC mismatch')
    fields = layout.unpack_from(data, HEADER.size)
    if kind == SENSOR:
        payload = SensorSample(*fields)
        _check_finite(x=payload.x, x_dot=payload.x_dot, force=payload.force,
                      step_size=payload.step_size)
        if not (payload.step_size > 0 and payload.period_ns > 0):
            raise ProtocolError(f'step_size {payload.step_size!r} and period_ns '
                                f'{payload.period_ns} must be positive')
    else:
        payload = ActuatorCommand(*fields)
        _check_finite(force=payload.force)
    return Packet(kind, session, sequence, time_ns, payload)
