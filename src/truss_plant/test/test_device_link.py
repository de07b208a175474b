"""No stranger at the actuator: the device's peer lock, sessions and replays (DriverLink).

The lock's clock is given by hand (arrival times in ns); the device itself is driven by
hand too (``receive``, ``tick``) over loopback sockets: no waiting, no timing.
"""

import math
import socket

import pytest

from truss_plant.core.model import PlantConfig
from truss_plant.hardware import protocol
from truss_plant.hardware.device import TrussDevice
from truss_plant.hardware.device_link import (
    FOREIGN,
    HELLO,
    OUT_OF_ORDER,
    REPLAYED,
    TAKE,
    DriverLink,
)

DRIVER, STRANGER = ('127.0.0.1', 40001), ('127.0.0.1', 40002)
S = 1_000_000_000            # ns per s
KEY = bytes(range(32))


def _command(session, sequence, peer_session=0, kind=protocol.ACTUATOR):
    payload = protocol.ActuatorCommand(0.5) if kind == protocol.ACTUATOR else None
    version = protocol.KEYED_VERSION if peer_session else protocol.PROTOCOL_VERSION
    return protocol.Packet(kind, session, sequence, 0, payload, peer_session, version)


def _offer(link, packet, sender, t_ns):
    """Return the verdict on ``packet``; a packet judged TAKE is taken."""
    verdict = link.judge(packet, sender, t_ns)
    if verdict == TAKE:
        link.take(packet, sender, t_ns)
    return verdict


def test_the_first_to_send_holds_the_device_until_silent_for_the_peer_timeout():
    """A driver's stall of 100 ms, or of anything under the 2 s peer timeout, keeps it."""
    link = DriverLink(session=5)
    assert _offer(link, _command(7, 0), DRIVER, 0) == TAKE
    assert link.driver == DRIVER and link.driver_session == 7
    assert _offer(link, _command(99, 0), STRANGER, S // 10) == FOREIGN      # a 100 ms stall
    assert _offer(link, _command(7, 1), DRIVER, S // 10) == TAKE
    for t in (S // 10 + 1, 2 * S - 1 + S // 10):
        assert _offer(link, _command(99, 1), STRANGER, t) == FOREIGN
    assert link.driver == DRIVER
    assert _offer(link, _command(99, 2), STRANGER, 2 * S + S // 10) == TAKE  # silent 2 s
    assert (link.driver, link.driver_session) == (STRANGER, 99)
    assert _offer(link, _command(7, 2), DRIVER, 2 * S + S // 10) == FOREIGN


def test_a_release_frees_the_device_at_once_and_only_its_driver_can_release_it():
    link = DriverLink(session=5)
    _offer(link, _command(7, 0), DRIVER, 0)
    release = _command(7, 1, kind=protocol.RELEASE)
    assert _offer(link, _command(99, 0, kind=protocol.RELEASE), STRANGER, 1) == FOREIGN
    assert _offer(link, _command(99, 0, kind=protocol.RELEASE), DRIVER, 1) == FOREIGN
    assert _offer(link, release, DRIVER, 2) == TAKE and link.driver is None
    assert _offer(link, _command(99, 0), STRANGER, 3) == TAKE and link.driver == STRANGER


def test_older_and_repeated_sequences_of_the_driver_are_out_of_order():
    link = DriverLink(session=5)
    for sequence in (0, 3):
        assert _offer(link, _command(7, sequence), DRIVER, sequence) == TAKE
    for sequence in (3, 2, 0):
        assert _offer(link, _command(7, sequence), DRIVER, 4) == OUT_OF_ORDER
    assert link.sequence == 3
    assert _offer(link, _command(8, 0), DRIVER, 5) == TAKE      # a new session: at once


def test_a_given_peer_is_the_only_one_ever_taken():
    link = DriverLink(session=5, peer=DRIVER)
    assert _offer(link, _command(99, 0), STRANGER, 0) == FOREIGN
    assert _offer(link, _command(7, 0), DRIVER, 1) == TAKE
    assert _offer(link, _command(99, 1), STRANGER, 100 * S) == FOREIGN
    _offer(link, _command(7, 1, kind=protocol.RELEASE), DRIVER, 100 * S)
    assert _offer(link, _command(99, 2), STRANGER, 100 * S) == FOREIGN


def test_a_keyed_link_takes_packets_for_its_session_and_no_session_it_left():
    """Replays across restarts: hellos are answered, never applied; left sessions never return.

    The device's session is new at each start, so what was recorded from an earlier run of
    the device is addressed to another session: a hello. Within a run, a driver session that
    a newer one replaced, or that released the link, is replayed.
    """
    link = DriverLink(session=5, keyed=True)
    assert _offer(link, _command(7, 0, peer_session=0), DRIVER, 0) == HELLO
    assert link.hello == (DRIVER, 7) and link.driver is None
    assert _offer(link, _command(7, 1, peer_session=4), DRIVER, 1) == HELLO  # an earlier run
    assert _offer(link, _command(7, 2, peer_session=5), DRIVER, 2) == TAKE
    assert _offer(link, _command(8, 0, peer_session=5), DRIVER, 3) == TAKE   # driver restart
    assert _offer(link, _command(7, 3, peer_session=5), DRIVER, 4) == REPLAYED
    assert _offer(link, _command(8, 1, kind=protocol.RELEASE, peer_session=5), DRIVER,
                  5) == TAKE
    assert _offer(link, _command(8, 2, peer_session=5), DRIVER, 6) == REPLAYED
    assert _offer(link, _command(9, 0, peer_session=5), STRANGER, 7) == TAKE
    assert link.retired == {7, 8}


@pytest.fixture
def rig():
    """Yield ``make(key)``: a TrussDevice (10 ms steps), a driver socket, a stranger socket."""
    made = []

    def make(key=None):
        device = TrussDevice(PlantConfig.from_dict({}), 0.01 / (math.pi / 500),
                             ('127.0.0.1', 0), log=lambda line: None, key=key)
        socks = []
        for _ in range(2):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(('127.0.0.1', 0))
            sock.setblocking(False)
            socks.append(sock)
        made.append((device, socks))
        return (device, *socks)
    yield make
    for device, socks in made:
        device.close()
        for sock in socks:
            sock.close()


def _deliver(device, *sends):
    """Send each (socket, datagram) to the device, then let it take them all."""
    for sock, data in sends:
        sock.sendto(data, device.address)
    expected = sum(device.counters.values()) - device.counters['steps'] + len(sends)
    while sum(device.counters.values()) - device.counters['steps'] < expected:
        device.receive()


def _received(sock, key=None):
    packets = []
    while True:
        try:
            packets.append(protocol.decode(sock.recv(2048), key))
        except BlockingIOError:
            return packets


def test_the_device_obeys_and_answers_its_driver_only(rig):
    """The observed fault: a stranger's well-formed commands (force 9) reached the truss.

    The device takes its driver's commands; the stranger's (a session of its own, a valid
    CRC), and its RELEASE, are counted ``foreign`` and change nothing; the samples go to the
    driver alone. After the driver's RELEASE the stranger may take the device.
    """
    device, driver, stranger = rig()
    _deliver(device, (driver, protocol.encode_actuator(7, 0, 0, 0.25)),
             (stranger, protocol.encode_actuator(99, 0, 0, 9.0)),
             (stranger, protocol.encode_actuator(99, 1, 0, 9.0)),
             (stranger, protocol.encode_release(99, 2, 0)))
    for _ in range(3):
        device.tick()
    assert [p.payload.force for p in _received(driver)] == [0.0, 0.25, 0.25]
    assert _received(stranger) == []
    c = device.counters
    assert (c['commands'], c['foreign'], c['driver_sessions']) == (1, 3, 1)
    _deliver(device, (driver, protocol.encode_release(7, 1, 0)),
             (stranger, protocol.encode_actuator(99, 3, 0, 0.5)))
    device.tick()
    device.tick()
    assert _received(driver) == []
    assert [p.payload.force for p in _received(stranger)] == [0.25, 0.5]
    assert (c['releases'], c['driver_sessions'], c['foreign']) == (1, 2, 3)


def test_a_keyed_device_takes_only_what_its_key_vouches_for(rig):
    device, driver, stranger = rig(KEY)
    other = protocol.encode_actuator(99, 0, 0, 9.0, bytes(32), device.session)  # another key
    _deliver(device, (stranger, protocol.encode_actuator(99, 0, 0, 9.0)),        # unkeyed
             (stranger, other), (driver, protocol.encode_actuator(7, 0, 0, 9.0, KEY, 0)))
    device.tick()
    hello_answer, = _received(driver, KEY)             # the hello: one sample, for session 7
    assert (hello_answer.session, hello_answer.peer_session) == (device.session, 7)
    assert device.command_force == 0.0 and device.link.driver is None
    _deliver(device, (driver, protocol.encode_actuator(7, 1, 0, 0.25, KEY, device.session)),
             (driver, protocol.encode_actuator(7, 1, 0, 0.5, KEY, device.session)))  # again
    device.tick()
    device.tick()
    samples = _received(driver, KEY)
    assert [(p.peer_session, p.payload.force) for p in samples] == [(7, 0.0), (7, 0.25)]
    assert _received(stranger) == []
    c = device.counters
    assert (c['unauthenticated'], c['hellos'], c['commands'], c['commands_out_of_order']) == (
        2, 1, 1, 1)
