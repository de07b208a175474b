"""UdpTruss over real loopback sockets (ephemeral ports), against a scripted device.

The device sends exactly the packets a case needs; test_udp_emulator.py runs UdpTruss
against the truss_device emulator itself.
"""

import math
import os
import socket
import threading
import time

import pytest

from truss_plant.hardware import protocol
from truss_plant.hardware.adapter import AdapterError
from truss_plant.hardware.protocol import SensorSample
from truss_plant.hardware.udp import UdpTruss

H = math.pi / 500.0
PERIOD_NS = 1_000_000
SECONDS_PER_TAU_1KHZ = 1e-3 / H
PAPER_YAML = os.path.join(os.path.dirname(__file__), '..', '..', '..', 'config', 'paper.yaml')


class ScriptedDevice:
    """A UDP socket on 127.0.0.1 that sends the sensor packets a test tells it to."""

    def __init__(self, session=0x1234):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(5.0)
        self.address = '%s:%d' % self.sock.getsockname()
        self.session = session
        self.driver = None

    def packet(self, sequence, x=None, session=None, flags=0, period_ns=PERIOD_NS):
        return protocol.encode_sensor(
            self.session if session is None else session, sequence, sequence * PERIOD_NS,
            SensorSample(sequence / 1000.0 if x is None else x, 0.0, 0.0, H, period_ns,
                         flags))

    def send(self, *sequences, **fields):
        for k in sequences:
            self.sock.sendto(self.packet(k, **fields), self.driver)

    def commands(self):
        """Return (address, packet) of the next ACTUATOR packet the driver sends."""
        data, sender = self.sock.recvfrom(2048)
        return sender, protocol.decode(data)

    def answer_hello(self, first=0, **fields):
        """Wait for the driver's first packet, then send it sample ``first``."""
        self.driver, packet = self.commands()
        assert packet.kind == protocol.ACTUATOR and packet.payload.force == 0.0
        self.send(first, **fields)
        return packet

    def close(self):
        self.sock.close()


@pytest.fixture
def device():
    d = ScriptedDevice()
    yield d
    d.close()


def _adapter(device, **kwargs):
    kwargs.setdefault('read_timeout', 1.0)
    return UdpTruss(H, PERIOD_NS, device.address, **kwargs)


def _connect(device, first=0, **kwargs):
    """Return an open adapter that has read sample ``first`` (its first read)."""
    adapter = _adapter(device, **kwargs)
    t = threading.Thread(target=device.answer_hello, args=(first,))
    t.start()
    adapter.open()
    t.join()
    assert adapter.read().x == first / 1000.0
    return adapter


def test_open_fails_with_the_reason_when_no_device_answers():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(('127.0.0.1', 0))
    address = '%s:%d' % silent.getsockname()
    adapter = UdpTruss(H, PERIOD_NS, address, connect_timeout=0.3)
    start = time.monotonic()
    with pytest.raises(AdapterError, match=f'no sample from the device at {address} within '
                       r'0.3 s \(is truss_device running there\?\)'):
        adapter.open()
    assert 0.3 <= time.monotonic() - start < 2.0
    hellos = []
    silent.setblocking(False)
    while True:
        try:
            hellos.append(protocol.decode(silent.recv(2048)))
        except BlockingIOError:
            break
    assert len(hellos) >= 3 and [p.sequence for p in hellos] == list(range(len(hellos)))
    silent.close()
    with pytest.raises(AdapterError, match='not open'):
        adapter.read()


def test_open_refuses_a_device_stepping_at_another_rate(device):
    adapter = _adapter(device)
    t = threading.Thread(target=device.answer_hello, kwargs=dict(period_ns=2 * PERIOD_NS))
    t.start()
    with pytest.raises(AdapterError, match='the device steps h = 0.00628318531 tau every '
                       '2000000 ns, the driver h = 0.00628318531 tau every 1000000 ns'):
        adapter.open()
    t.join()


def test_open_names_a_port_it_cannot_bind(device):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(('127.0.0.1', 0))
    local = '%s:%d' % taken.getsockname()
    with pytest.raises(AdapterError, match=f'cannot bind {local}: Address already in use'):
        _adapter(device, local_address=local).open()
    taken.close()


def test_lost_duplicated_and_reordered_packets_are_counted_and_ignored(device):
    adapter = _connect(device)
    device.send(1, 2, 4, 3, 4, 6, 2)         # 5 never comes
    assert adapter.read().x == 0.006          # the newest; 1, 2, 4 superseded before a read
    c = adapter.counters
    assert (c['lost'], c['reordered'], c['duplicates'], c['samples_skipped']) == (1, 1, 2, 3)
    device.send(5, 7)                          # 5 at last: reordered, no longer lost
    assert adapter.read().x == 0.007
    assert (c['lost'], c['reordered'], c['duplicates'], c['samples_skipped']) == (0, 2, 2, 3)
    device.send(8)
    assert adapter.read().x == 0.008
    assert c['received'] == 11 and c['malformed'] == 0 and c['foreign'] == 0


def test_what_queued_before_the_first_read_is_not_counted(device):
    adapter = _adapter(device)
    t = threading.Thread(target=device.answer_hello)
    t.start()
    adapter.open()
    t.join()
    device.send(1, 2, 5, 4, 9)                 # the node was not reading yet
    assert adapter.read().x == 0.009
    device.send(10, 8)                         # 8: from before the first read
    assert adapter.read().x == 0.010
    assert adapter.counters['lost'] == adapter.counters['samples_skipped'] == 0
    assert adapter.counters['reordered'] == 0


def test_malformed_and_foreign_datagrams_are_counted_and_ignored(device):
    adapter = _connect(device)
    port = adapter.local_address
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(('127.0.0.1', 0))
    junk = [b'XXXX' + device.packet(1)[4:], b'TR', b'\xff' * 60000, os.urandom(73),
            device.packet(1)[:-1] + b'\x00']
    for data in junk:
        device.sock.sendto(data, port)
    stranger.sendto(junk[0], port)                         # malformed from anyone
    stranger.sendto(device.packet(1, x=0.9), port)         # valid, not from the device
    device.sock.sendto(protocol.encode_actuator(1, 1, 1, 0.5), port)   # wrong direction
    device.send(1)
    m = adapter.read()
    assert m.x == 0.001
    c = adapter.counters
    assert (c['malformed'], c['foreign'], c['received']) == (6, 2, 2)
    assert 'CRC mismatch' in adapter.last_malformed or 'wrong magic' in adapter.last_malformed
    stranger.close()


def test_a_read_samples_at_once_and_fails_after_read_timeout_without_news(device):
    adapter = _connect(device, read_timeout=0.05)
    start = time.monotonic()
    assert adapter.read().x == 0.0                         # nothing new: the same sample
    assert time.monotonic() - start < 0.01 and adapter.counters['samples_repeated'] == 1
    with pytest.raises(AdapterError, match=f'no sample from the device at {device.address} '
                       'for ') as info:
        while time.monotonic() - start < 2.0:
            adapter.read()
            time.sleep(0.001)
    assert '(device_read_timeout 0.05 s; the last: sequence 0)' in str(info.value)
    assert time.monotonic() - start < 0.5
    assert adapter.counters['read_timeouts'] == 1
    device.send(1)
    assert adapter.read().x == 0.001                       # the link itself is fine


def test_a_stall_of_the_driver_itself_is_not_a_silent_device(device):
    """A stall of the driver itself does not fail the next read.

    The driver did not read for 4 read timeouts (the machine stalled, and the device with
    it: nothing was sent meanwhile): the first read after it finds nothing new and does not
    fail, since the driver was not listening; the device's next sample is taken.
    """
    adapter = _connect(device, read_timeout=0.05)
    time.sleep(0.2)                                        # the stall: no read, no sample
    assert adapter.read().x == 0.0 and adapter.counters['read_timeouts'] == 0
    device.send(1)
    assert adapter.read().x == 0.001 and adapter.counters['read_timeouts'] == 0


def test_a_device_restart_faults_until_opened_again(device):
    adapter = _connect(device)
    device.send(1)
    assert adapter.read().x == 0.001
    device.session = 0x5678                                # the device restarted
    device.send(0, 1)
    with pytest.raises(AdapterError, match=r'restarted \(session 0x00001234 -> 0x00005678\); '
                       'device_restart is fault'):
        adapter.read()
    with pytest.raises(AdapterError, match='restarted'):
        adapter.read()                                     # until configured again
    assert adapter.counters['device_restarts'] >= 1
    adapter.close()
    adapter.close()                                        # idempotent
    assert device.commands()[1].payload.force == 0.0       # close left zero force, once
    assert device.commands()[1].kind == protocol.RELEASE   # then left the link
    t = threading.Thread(target=device.answer_hello, args=(2,))
    t.start()
    adapter.open()
    t.join()
    assert adapter.read().x == 0.002


def test_a_sequence_reset_in_the_same_session_is_a_restart_too(device):
    adapter = _connect(device, first=500, device_restart='resync')
    device.send(501, 3, 4)                                 # far behind the reorder window
    assert adapter.read().x == 0.004
    assert adapter.counters['device_restarts'] == 1


def test_resync_takes_the_new_session_at_once(device):
    adapter = _connect(device, device_restart='resync')
    device.send(1, 2)
    assert adapter.read().x == 0.002
    device.session = 0x9999
    device.send(0)
    assert adapter.read().x == 0.0
    device.send(1)
    assert adapter.read().x == 0.001
    assert adapter.counters['device_restarts'] == 1 and adapter.counters['lost'] == 0


def test_writes_are_sequenced_actuator_packets_and_close_leaves_zero_force(device):
    adapter = _connect(device)
    for u in (0.1, -0.2, 0.3):
        adapter.write(u)
    got = [device.commands()[1] for _ in range(3)]
    assert [p.payload.force for p in got] == [0.1, -0.2, 0.3]
    assert [p.sequence for p in got] == [1, 2, 3]          # 0 was the hello
    assert len({p.session for p in got}) == 1
    with pytest.raises(AdapterError, match='force = nan is not finite'):
        adapter.write(float('nan'))
    adapter.close()
    assert device.commands()[1].payload.force == 0.0
    with pytest.raises(AdapterError, match='not open'):
        adapter.write(0.1)


def test_a_device_command_lapse_is_counted_from_the_flags(device):
    adapter = _connect(device)
    stale = protocol.FLAG_COMMAND_STALE
    device.send(1)
    device.send(2, flags=stale)
    device.send(3)
    device.send(4, flags=stale)
    adapter.read()
    assert adapter.counters['device_command_lapses'] == 2
