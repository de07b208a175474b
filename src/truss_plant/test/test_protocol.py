"""The truss device protocol: round trip and every way a datagram can be malformed."""

import math
import struct
import zlib

from hypothesis import given
from hypothesis import strategies as st
import pytest

from truss_plant.hardware import protocol
from truss_plant.hardware.protocol import (
    ACTUATOR,
    FLAG_COMMAND_STALE,
    SENSOR,
    ProtocolError,
    SensorSample,
    decode,
    encode_actuator,
    encode_sensor,
)

finite = st.floats(allow_nan=False, allow_infinity=False)
sessions = st.integers(0, protocol.MAX_SESSION)
sequences = st.integers(0, protocol.MAX_SEQUENCE)


@given(sessions, sequences, sequences, finite, finite, finite,
       st.floats(min_value=1e-300, max_value=1e300), st.integers(1, protocol.MAX_SEQUENCE),
       st.integers(0, 255))
def test_sensor_packets_round_trip_exactly(session, sequence, time_ns, x, x_dot, force, h,
                                           period_ns, flags):
    sample = SensorSample(x, x_dot, force, h, period_ns, flags)
    data = encode_sensor(session, sequence, time_ns, sample)
    assert len(data) == protocol.HEADER.size + protocol.SENSOR_PAYLOAD.size + 4 == 73
    packet = decode(data)
    assert (packet.kind, packet.session, packet.sequence, packet.time_ns) == (
        SENSOR, session, sequence, time_ns)
    assert packet.payload == sample
    assert packet.payload.command_stale == bool(flags & FLAG_COMMAND_STALE)


@given(sessions, sequences, sequences, finite)
def test_actuator_packets_round_trip_exactly(session, sequence, time_ns, force):
    data = encode_actuator(session, sequence, time_ns, force)
    assert len(data) == protocol.HEADER.size + protocol.ACTUATOR_PAYLOAD.size + 4 == 40
    packet = decode(data)
    assert (packet.kind, packet.session, packet.sequence, packet.time_ns) == (
        ACTUATOR, session, sequence, time_ns)
    assert packet.payload.force == force


def test_the_wire_format_is_the_documented_one():
    data = encode_actuator(0x01020304, 5, 6, 0.5)
    assert data[:4] == b'TRUS' and data[4] == 1 and data[5] == ACTUATOR
    assert data[6:8] == b'\x00\x08' and data[8:12] == b'\x01\x02\x03\x04'
    assert data[12:20] == (5).to_bytes(8, 'big') and data[20:28] == (6).to_bytes(8, 'big')
    assert data[28:36] == struct.pack('!d', 0.5)
    assert data[36:] == zlib.crc32(data[:36]).to_bytes(4, 'big')


def _refit(body: bytes) -> bytes:
    """Return ``body`` (header and payload) with a correct CRC: malformed inside only."""
    return body + struct.pack('!I', zlib.crc32(body))


GOOD = encode_sensor(7, 8, 9, SensorSample(0.5, 0.0, 0.0, 0.01, 1000000))


@pytest.mark.parametrize('data, reason', [
    (b'', 'too short: 0 bytes'),
    (GOOD[:31], 'too short: 31 bytes'),
    (b'\x00' * 65507, 'too long: 65507 bytes'),
    (b'XXXX' + GOOD[4:], "wrong magic b'XXXX'"),
    (_refit(GOOD[:4] + b'\x03' + GOOD[5:-4]), 'protocol version 3 (this end speaks 1)'),
    (_refit(GOOD[:4] + b'\x02' + GOOD[5:-4]), 'a keyed packet (version 2) and this end has no '
     'key'),
    (_refit(GOOD[:5] + b'\x09' + GOOD[6:-4]), 'unknown kind 9'),
    (_refit(GOOD[:6] + b'\x00\x08' + GOOD[8:-4]), 'sensor payload length 8 (expected 41)'),
    (GOOD[:-5] + GOOD[-4:], '72 bytes for a 41-byte payload (expected 73)'),
    (GOOD[:-1] + bytes([GOOD[-1] ^ 1]), 'CRC mismatch'),
    (GOOD[:30] + bytes([GOOD[30] ^ 0x40]) + GOOD[31:], 'CRC mismatch'),
    (_refit(GOOD[:28] + struct.pack('!ddddQB', math.nan, 0, 0, 0.01, 1000000, 0)),
     'x = nan is not finite'),
    (_refit(GOOD[:28] + struct.pack('!ddddQB', 0, 0, math.inf, 0.01, 1000000, 0)),
     'force = inf is not finite'),
    (_refit(GOOD[:28] + struct.pack('!ddddQB', 0, 0, 0, 0.0, 1000000, 0)),
     'step_size 0.0 and period_ns 1000000 must be positive'),
    (_refit(encode_actuator(1, 2, 3, 0.0)[:28] + struct.pack('!d', -math.inf)),
     'force = -inf is not finite'),
])
def test_malformed_datagrams_are_rejected_with_the_reason(data, reason):
    with pytest.raises(ProtocolError) as info:
        decode(data)
    assert reason in str(info.value)


@given(st.binary(max_size=200))
def test_random_bytes_never_decode_and_never_raise_anything_else(data):
    try:
        decode(data)
    except ProtocolError:
        return
    raise AssertionError(f'{data!r} decoded')


@pytest.mark.parametrize('call, reason', [
    (lambda: encode_actuator(1, 2, 3, math.nan), 'force = nan is not finite'),
    (lambda: encode_actuator(-1, 2, 3, 0.0), 'session -1 is outside 0..4294967295'),
    (lambda: encode_actuator(1, 2**64, 3, 0.0), 'sequence 18446744073709551616 is outside'),
    (lambda: encode_sensor(1, 2, 3, SensorSample(0, 0, 0, 0.01, 0)),
     'period_ns 0 must be positive'),
    (lambda: encode_sensor(1, 2, 3, SensorSample(math.inf, 0, 0, 0.01, 1)),
     'x = inf is not finite'),
])
def test_encoding_refuses_what_decoding_would_reject(call, reason):
    with pytest.raises(ProtocolError) as info:
        call()
    assert reason in str(info.value)
