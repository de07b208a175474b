"""The keyed protocol (version 2): HMAC-SHA256 tags, packets addressed by session, RELEASE."""

import hashlib
import hmac
import struct

from hypothesis import given
from hypothesis import strategies as st
import pytest

from truss_plant.hardware import protocol
from truss_plant.hardware.protocol import (
    ACTUATOR,
    RELEASE,
    SENSOR,
    AuthenticationError,
    ProtocolError,
    SensorSample,
    decode,
    encode_actuator,
    encode_release,
    encode_sensor,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
finite = st.floats(allow_nan=False, allow_infinity=False)
sessions = st.integers(0, protocol.MAX_SESSION)
sequences = st.integers(0, protocol.MAX_SEQUENCE)
SAMPLE = SensorSample(0.5, -0.25, 0.125, 0.01, 1000000, 1)


@given(sessions, sessions, sequences, sequences, finite)
def test_keyed_packets_round_trip_exactly_with_the_session_they_are_for(
        session, peer_session, sequence, time_ns, force):
    sensor = encode_sensor(session, sequence, time_ns, SAMPLE, KEY, peer_session)
    actuator = encode_actuator(session, sequence, time_ns, force, KEY, peer_session)
    release = encode_release(session, sequence, time_ns, KEY, peer_session)
    assert (len(sensor), len(actuator), len(release)) == (105, 72, 64)
    for data, kind, payload in ((sensor, SENSOR, SAMPLE),
                                (actuator, ACTUATOR, protocol.ActuatorCommand(force)),
                                (release, RELEASE, None)):
        assert decode(data, KEY) == protocol.Packet(kind, session, sequence, time_ns, payload,
                                                    peer_session, protocol.KEYED_VERSION)


def test_the_keyed_wire_format_is_the_documented_one():
    data = encode_actuator(0x01020304, 5, 6, 0.5, KEY, 0x0A0B0C0D)
    assert data[:4] == b'TRUS' and data[4] == 2 and data[5] == ACTUATOR
    assert data[6:8] == b'\x00\x08' and data[8:12] == b'\x01\x02\x03\x04'
    assert data[12:16] == b'\x0a\x0b\x0c\x0d'
    assert data[16:24] == (5).to_bytes(8, 'big') and data[24:32] == (6).to_bytes(8, 'big')
    assert data[32:40] == struct.pack('!d', 0.5)
    assert data[40:] == hmac.new(KEY, data[:40], hashlib.sha256).digest()
    release = encode_release(1, 2, 3)                 # unkeyed RELEASE: no payload, a CRC
    assert len(release) == 32 and release[5] == RELEASE and release[6:8] == b'\x00\x00'
    assert decode(release).kind == RELEASE


GOOD = encode_actuator(7, 8, 9, 0.5, KEY, 11)


@pytest.mark.parametrize('data, key, error, reason', [
    (GOOD, OTHER_KEY, AuthenticationError, 'HMAC mismatch'),
    (GOOD, None, AuthenticationError, 'a keyed packet (version 2) and this end has no key'),
    (encode_actuator(7, 8, 9, 0.5), KEY, AuthenticationError,
     'an unkeyed packet (version 1) on a keyed link'),
    (GOOD[:-1], KEY, ProtocolError, '71 bytes for a 8-byte payload (expected 72)'),
    (GOOD[:40], KEY, ProtocolError, 'too short: 40 bytes (a version 2 packet has at least 64)'),
    (GOOD[:32] + struct.pack('!d', 0.75) + GOOD[40:], KEY, AuthenticationError,
     'HMAC mismatch'),
])
def test_keyed_decoding_rejects_what_the_key_does_not_vouch_for(data, key, error, reason):
    with pytest.raises(error) as info:
        decode(data, key)
    assert reason in str(info.value)


@given(st.integers(0, len(GOOD) - 1), st.integers(0, 7))
def test_any_flipped_bit_of_a_keyed_packet_is_rejected(position, bit):
    data = bytearray(GOOD)
    data[position] ^= 1 << bit
    with pytest.raises(ProtocolError):
        decode(bytes(data), KEY)


@given(st.binary(max_size=200))
def test_random_bytes_never_decode_on_a_keyed_link(data):
    with pytest.raises(ProtocolError):
        decode(data, KEY)


def test_an_unkeyed_packet_has_no_peer_session():
    with pytest.raises(ProtocolError, match='peer_session is a field of version 2'):
        encode_actuator(1, 2, 3, 0.0, None, 5)
