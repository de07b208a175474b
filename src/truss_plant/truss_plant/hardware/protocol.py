"""The truss device's UDP protocol: small, versioned, binary (no rclpy).

One datagram is one packet, all fields in network byte order (``struct``). Version 1 is the
unkeyed link, version 2 the keyed one (a shared key; :mod:`truss_plant.hardware.link_key`)::

    header (version 1: 28 bytes, version 2: 32 bytes)
      magic        4s  b'TRUS'
      version      B   1 (CRC) or 2 (HMAC-SHA256); a receiver takes only the one it speaks
      kind         B   SENSOR (1, device -> driver), ACTUATOR (2, driver -> device) or
                       RELEASE (3, driver -> device: it leaves the link)
      payload_len  H   bytes of the payload: 41 for SENSOR, 8 for ACTUATOR, 0 for RELEASE
      session      I   the sender's session, random at its start (a restart changes it)
      peer_session I   version 2 only: the session of the receiver this packet is for (0:
                       not known yet, a driver's hello)
      sequence     Q   0, 1, 2, ... per session; a SENSOR packet's sequence is its step k
      time_ns      Q   the sender's own clock: monotonic ns since its session began
    payload
      SENSOR       x d, x_dot d, force d, step_size d, period_ns Q, flags B
      ACTUATOR     force d
    trailer
      version 1    crc32 I      zlib.crc32 of header and payload
      version 2    tag 32s      HMAC-SHA256 (key, header and payload)

SENSOR: the sample k of the truss (x = X/L0 and dx/dtau at tau = k h), the force applied
over the step that ended at it (u, nondimensional), the device's step h (tau) and its wall
period (ns), and ``flags`` (``FLAG_COMMAND_STALE``: no actuator packet came within the
device's command timeout, so it applies zero force). ACTUATOR: the force u to hold until the
next one. :func:`decode` rejects a datagram it cannot trust (:class:`ProtocolError`, with the
reason; :class:`AuthenticationError` for one that the key does not vouch for); it never
guesses.
"""

from dataclasses import dataclass
import hashlib
import hmac
import math
import struct
from typing import Optional, Union
import zlib

MAGIC = b'TRUS'
PROTOCOL_VERSION = 1        # the unkeyed link
KEYED_VERSION = 2           # the keyed link: HMAC-SHA256 tags, packets addressed by session
SENSOR = 1
ACTUATOR = 2
RELEASE = 3
KIND_NAMES = {SENSOR: 'sensor', ACTUATOR: 'actuator', RELEASE: 'release'}
FLAG_COMMAND_STALE = 0x01

HEADER = struct.Struct('!4sBBHIQQ')
HEADER_V2 = struct.Struct('!4sBBHIIQQ')
SENSOR_PAYLOAD = struct.Struct('!ddddQB')
ACTUATOR_PAYLOAD = struct.Struct('!d')
RELEASE_PAYLOAD = struct.Struct('!')
CRC = struct.Struct('!I')
TAG_SIZE = hashlib.sha256().digest_size
HEADERS = {PROTOCOL_VERSION: HEADER, KEYED_VERSION: HEADER_V2}
TRAILERS = {PROTOCOL_VERSION: CRC.size, KEYED_VERSION: TAG_SIZE}
PAYLOADS = {SENSOR: SENSOR_PAYLOAD, ACTUATOR: ACTUATOR_PAYLOAD, RELEASE: RELEASE_PAYLOAD}
MAX_PACKET_SIZE = HEADER_V2.size + max(p.size for p in PAYLOADS.values()) + TAG_SIZE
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


class AuthenticationError(ProtocolError):
    """A packet that the link's key does not vouch for: a bad tag, or a version it rules out.

    On a keyed link an unkeyed (version 1) packet; without a key a keyed one.
    """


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
    """A decoded packet: header fields and payload (None for RELEASE).

    ``peer_session`` is the receiver's session it is addressed to (version 2; 0 in version 1).
    """

    kind: int
    session: int
    sequence: int
    time_ns: int
    payload: Union[SensorSample, ActuatorCommand, None]
    peer_session: int = 0
    version: int = PROTOCOL_VERSION


def _check_header_fields(session: int, peer_session: int, sequence: int,
                         time_ns: int) -> None:
    for name, value, top in (('session', session, MAX_SESSION),
                             ('peer_session', peer_session, MAX_SESSION),
                             ('sequence', sequence, MAX_SEQUENCE),
                             ('time_ns', time_ns, MAX_SEQUENCE)):
        if not 0 <= value <= top:
            raise ProtocolError(f'{name} {value} is outside 0..{top}')


def _tag(key: bytes, body: bytes) -> bytes:
    """HMAC-SHA256 of ``body`` (header and payload) under ``key``: the version 2 trailer."""
    return hmac.new(key, body, hashlib.sha256).digest()


def _frame(kind: int, session: int, sequence: int, time_ns: int, payload: bytes,
           key: Optional[bytes], peer_session: int) -> bytes:
    _check_header_fields(session, peer_session, sequence, time_ns)
    if key is None:
        if peer_session:
            raise ProtocolError('peer_session is a field of version 2 (a keyed link) only')
        body = HEADER.pack(MAGIC, PROTOCOL_VERSION, kind, len(payload), session, sequence,
                           time_ns) + payload
        return body + CRC.pack(zlib.crc32(body))
    body = HEADER_V2.pack(MAGIC, KEYED_VERSION, kind, len(payload), session, peer_session,
                          sequence, time_ns) + payload
    return body + _tag(key, body)


def _check_finite(**values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise ProtocolError(f'{name} = {value!r} is not finite')


def encode_sensor(session: int, sequence: int, time_ns: int, sample: SensorSample,
                  key: Optional[bytes] = None, peer_session: int = 0) -> bytes:
    """Encode the SENSOR datagram of ``sample`` (step ``sequence``).

    ``time_ns`` is the device time of the sample. With ``key``, a version 2 packet for the
    driver session ``peer_session``, else version 1. ProtocolError on a bad field.
    """
    _check_finite(x=sample.x, x_dot=sample.x_dot, force=sample.force,
                  step_size=sample.step_size)
    if not (sample.step_size > 0 and 0 < sample.period_ns <= MAX_SEQUENCE
            and 0 <= sample.flags <= 255):
        raise ProtocolError(f'step_size {sample.step_size!r}, period_ns {sample.period_ns!r} '
                            f'must be positive and flags {sample.flags!r} a byte')
    return _frame(SENSOR, session, sequence, time_ns, SENSOR_PAYLOAD.pack(
        sample.x, sample.x_dot, sample.force, sample.step_size, sample.period_ns,
        sample.flags), key, peer_session)


def encode_actuator(session: int, sequence: int, time_ns: int, force: float,
                    key: Optional[bytes] = None, peer_session: int = 0) -> bytes:
    """Encode the ACTUATOR datagram commanding ``force``; ProtocolError on a bad field.

    With ``key``, a version 2 packet for the device session ``peer_session`` (0: a hello,
    the driver does not know it yet), else version 1.
    """
    _check_finite(force=force)
    return _frame(ACTUATOR, session, sequence, time_ns, ACTUATOR_PAYLOAD.pack(force), key,
                  peer_session)


def encode_release(session: int, sequence: int, time_ns: int, key: Optional[bytes] = None,
                   peer_session: int = 0) -> bytes:
    """Encode the RELEASE datagram: the driver (``session``) leaves the link to the device.

    The device's peer lock is then free at once, instead of after its peer timeout.
    """
    return _frame(RELEASE, session, sequence, time_ns, b'', key, peer_session)


def decode(data: bytes, key: Optional[bytes] = None) -> Packet:
    """Decode the packet in datagram ``data``; ProtocolError names the first thing wrong.

    Without ``key`` only version 1 packets decode, with it only version 2 ones whose tag
    is the HMAC-SHA256 of the rest under ``key`` (else :class:`AuthenticationError`).
    """
    size = len(data)
    if size < HEADER.size + CRC.size:
        raise ProtocolError(f'too short: {size} bytes (a packet has at least '
                            f'{HEADER.size + CRC.size})')
    if size > MAX_PACKET_SIZE:
        raise ProtocolError(f'too long: {size} bytes (a packet has at most {MAX_PACKET_SIZE})')
    magic, version = data[:4], data[4]
    if magic != MAGIC:
        raise ProtocolError(f'wrong magic {magic!r} (expected {MAGIC!r})')
    speaks = PROTOCOL_VERSION if key is None else KEYED_VERSION
    if version != speaks:
        if version == KEYED_VERSION:
            raise AuthenticationError('a keyed packet (version 2) and this end has no key')
        if version == PROTOCOL_VERSION:
            raise AuthenticationError('an unkeyed packet (version 1) on a keyed link')
        raise ProtocolError(f'protocol version {version} (this end speaks {speaks})')
    header, trailer = HEADERS[version], TRAILERS[version]
    if size < header.size + trailer:
        raise ProtocolError(f'too short: {size} bytes (a version {version} packet has at '
                            f'least {header.size + trailer})')
    fields = header.unpack_from(data)
    kind, payload_len, session, sequence, time_ns = fields[2:5] + fields[-2:]
    peer_session = fields[5] if version == KEYED_VERSION else 0
    if kind not in PAYLOADS:
        raise ProtocolError(f'unknown kind {kind}')
    layout = PAYLOADS[kind]
    if payload_len != layout.size:
        raise ProtocolError(f'{KIND_NAMES[kind]} payload length {payload_len} '
                            f'(expected {layout.size})')
    body_end = header.size + payload_len
    if size != body_end + trailer:
        raise ProtocolError(f'{size} bytes for a {payload_len}-byte payload (expected '
                            f'{body_end + trailer})')
    if key is None:
        (crc,) = CRC.unpack_from(data, body_end)
        if crc != zlib.crc32(data[:body_end]):
            raise ProtocolError('CRC mismatch')
    elif not hmac.compare_digest(data[body_end:], _tag(key, data[:body_end])):
        raise AuthenticationError('HMAC mismatch (another key, or the packet was altered)')
    values = layout.unpack_from(data, header.size)
    if kind == SENSOR:
        payload = SensorSample(*values)
        _check_finite(x=payload.x, x_dot=payload.x_dot, force=payload.force,
                      step_size=payload.step_size)
        if not (payload.step_size > 0 and payload.period_ns > 0):
            raise ProtocolError(f'step_size {payload.step_size!r} and period_ns '
                                f'{payload.period_ns} must be positive')
    elif kind == ACTUATOR:
        payload = ActuatorCommand(*values)
        _check_finite(force=payload.force)
    else:
        payload = None
    return Packet(kind, session, sequence, time_ns, payload, peer_session, version)
