"""UdpTruss on a keyed link (protocol version 2) and the loopback rule, against a scripted device.

The scripted device speaks version 2 with the key; what the driver must ignore (another key,
unkeyed packets, replays) is sent from the device's own address, where only the key and the
sessions tell it apart.
"""

import os
import threading

import pytest
from test_udp_adapter import PERIOD_NS, ScriptedDevice

from truss_plant.hardware import protocol
from truss_plant.hardware.adapter import AdapterError
from truss_plant.hardware.protocol import SensorSample
from truss_plant.hardware.udp import UdpTruss
from truss_plant.hardware.udp_params import UDP_PARAMS
from truss_runtime.params import validate

H = 3.141592653589793 / 500.0
KEY = bytes(range(32))


class KeyedDevice(ScriptedDevice):
    """The scripted device on a keyed link: its packets are for the driver's session."""

    def __init__(self, session=0x1234):
        super().__init__(session)
        self.driver_session = 0

    def packet(self, sequence, x=None, session=None, flags=0, period_ns=PERIOD_NS, key=KEY,
               for_session=None):
        return protocol.encode_sensor(
            self.session if session is None else session, sequence, sequence * PERIOD_NS,
            SensorSample(sequence / 1000.0 if x is None else x, 0.0, 0.0, H, period_ns, flags),
            key, (self.driver_session if for_session is None else for_session) if key else 0)

    def commands(self):
        data, sender = self.sock.recvfrom(2048)
        return sender, protocol.decode(data, KEY)

    def answer_hello(self, first=0, **fields):
        self.driver, hello = self.commands()
        assert (hello.kind, hello.peer_session, hello.payload.force) == (protocol.ACTUATOR, 0,
                                                                         0.0)
        self.driver_session = hello.session
        self.send(first, **fields)
        return hello


@pytest.fixture
def device():
    d = KeyedDevice()
    yield d
    d.close()


def _connect(device, **kwargs):
    adapter = UdpTruss(H, PERIOD_NS, device.address, read_timeout=1.0, key=KEY, **kwargs)
    t = threading.Thread(target=device.answer_hello)
    t.start()
    adapter.open()
    t.join()
    assert adapter.read().x == 0.0
    return adapter


def test_a_keyed_driver_says_hello_then_addresses_the_device_session(device):
    adapter = _connect(device)
    _, taken = device.commands()            # sent by open(): the device takes this driver
    assert (taken.session, taken.peer_session) == (adapter.session, device.session)
    adapter.write(0.25)
    assert device.commands()[1].peer_session == device.session
    adapter.close()
    assert [device.commands()[1].kind for _ in range(2)] == [protocol.ACTUATOR,
                                                              protocol.RELEASE]


def test_a_keyed_driver_ignores_what_the_key_does_not_vouch_for_and_replays(device):
    """Unkeyed or other-key packets, and replays: for another driver session, behind the window.

    With ``device_restart`` fault, a sequence far behind is not taken for a restart (a keyed
    device's sequence never goes back): the read does not fail.
    """
    adapter = _connect(device)
    device.send(1)
    for data in (device.packet(2, x=0.9, key=None), device.packet(2, x=0.9, key=os.urandom(32)),
                 device.packet(2, x=0.9, for_session=adapter.session ^ 1)):
        device.sock.sendto(data, adapter.local_address)
    assert adapter.read().x == 0.001
    device.send(*range(2, 80))
    device.send(3, x=0.9)                                    # replayed from long ago
    assert adapter.read().x == 0.079
    c = adapter.counters
    assert (c['unauthenticated'], c['replayed'], c['device_restarts']) == (2, 2, 0)
    assert c['received'] == 80 and c['malformed'] == c['foreign'] == 0


def test_a_resynced_keyed_driver_never_goes_back_to_a_device_session_it_left(device):
    adapter = _connect(device, device_restart='resync')
    device.send(1, 2)
    old_session, device.session = device.session, 0x5678     # the device restarted
    device.send(0)
    assert adapter.read().x == 0.0 and adapter.counters['device_restarts'] == 1
    device.send(3, 4, session=old_session, x=0.9)            # the old run's, replayed
    device.send(1)
    assert adapter.read().x == 0.001
    assert adapter.counters['replayed'] == 2 and adapter.counters['device_restarts'] == 1


def test_an_unkeyed_driver_binds_loopback_only_unless_allowed(device):
    with pytest.raises(AdapterError, match='device_local_address 0.0.0.0 is not a loopback '
                       'address and the link has no key: .* or set allow_remote'):
        UdpTruss(H, PERIOD_NS, device.address, '0.0.0.0:0').open()
    for allowed in (dict(allow_remote=True), dict(key=KEY)):
        with pytest.raises(AdapterError, match='no sample from the device'):
            UdpTruss(H, PERIOD_NS, device.address, '0.0.0.0:0', connect_timeout=0.05,
                     **allowed).open()


def test_the_key_file_parameter_is_read_at_configure(tmp_path):
    path = tmp_path / 'truss.key'
    path.write_text(KEY.hex() + '\n')
    os.chmod(path, 0o644)
    params = validate(UDP_PARAMS, {'key_file': str(path)})
    with pytest.raises(AdapterError, match=f'key_file: key file {path} is open to group or '
                       'others'):
        UdpTruss.from_params(H, 1.0, params)
    os.chmod(path, 0o600)
    assert UdpTruss.from_params(H, 1.0, params).key == KEY
    assert UdpTruss.from_params(H, 1.0, validate(UDP_PARAMS, {})).key is None
