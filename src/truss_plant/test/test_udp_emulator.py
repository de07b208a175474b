"""UdpTruss against the truss_device emulator over real loopback sockets (ephemeral ports).

The emulator is a process of its own; what it tells the test (its address, its counters)
comes from its status file.
"""

import math
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from truss_plant.core.integrator import rk4_step
from truss_plant.core.model import PlantConfig
from truss_plant.hardware import protocol
from truss_plant.hardware.adapter import AdapterError
from truss_plant.hardware.udp import UdpTruss
from truss_runtime.status import read_status

H = math.pi / 500.0
PERIOD_NS = 1_000_000
SECONDS_PER_TAU_1KHZ = 1e-3 / H
PAPER_YAML = os.path.join(os.path.dirname(__file__), '..', '..', '..', 'config', 'paper.yaml')


@pytest.fixture
def truss_device(tmp_path):
    """Yield ``start(*args)``, which runs ``truss_device`` (1 kHz, any free port).

    ``start`` returns (process, address, status), ``status()`` reading the device's status
    file; the devices are stopped at the end.
    """
    procs = []

    def start(*args):
        path = str(tmp_path / f'truss_device_{len(procs)}.status.json')
        proc = subprocess.Popen(
            [sys.executable, '-m', 'truss_plant.tools.truss_device', '--port', '0',
             '--params-file', PAPER_YAML, '--seconds-per-tau', repr(SECONDS_PER_TAU_1KHZ),
             '--status-file', path, *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        deadline = time.monotonic() + 15.0
        while not read_status(path).get('address'):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
            time.sleep(0.02)
        return proc, read_status(path)['address'], lambda: read_status(path)

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        proc.wait(10)


def test_the_emulator_runs_the_core_model_and_applies_the_newest_command(truss_device):
    """Each sample the device sends is the core's RK4 step from the one before.

    Under the force that sample reports, and that force is one the driver commanded (here
    the test is the driver, on a plain socket, answering every sample).
    """
    proc, address, status = truss_device()
    host, port = address.split(':')
    driver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    driver.bind(('127.0.0.1', 0))
    driver.settimeout(2.0)
    driver.sendto(protocol.encode_actuator(1, 0, 0, 0.0), (host, int(port)))
    packets, commanded = [], {0.0}
    for k in range(1, 800):
        packets.append(protocol.decode(driver.recv(2048)))
        u = round(0.05 * math.sin(0.02 * k), 6)
        commanded.add(u)
        driver.sendto(protocol.encode_actuator(1, k, 0, u), (host, int(port)))
    driver.close()
    truss = PlantConfig.from_dict({}).truss
    pairs = [(a, b) for a, b in zip(packets, packets[1:]) if b.sequence == a.sequence + 1]
    assert len(pairs) > 0.95 * len(packets)
    for a, b in pairs:
        assert b.payload.force in commanded
        assert (b.payload.x, b.payload.x_dot) == rk4_step(
            a.sequence * H, a.payload.x, a.payload.x_dot, b.payload.force, H, truss)
    assert len({p.payload.force for p in packets}) > 50         # the commands were applied
    assert [p.time_ns for p in packets[:3]] == [p.sequence * PERIOD_NS for p in packets[:3]]


def test_the_emulator_zeroes_its_force_when_commands_stop(truss_device):
    proc, address, status = truss_device('--command-timeout', '0.05')
    adapter = UdpTruss(H, PERIOD_NS, address, read_timeout=0.5)
    adapter.open()
    for _ in range(100):
        adapter.write(0.2)
        last_write = time.monotonic()      # the device times out from this command's arrival
        m = adapter.read()
        time.sleep(0.001)
    assert m.force == 0.2
    while m.force != 0.0:                  # no more writes: the device's own timeout
        m = adapter.read()
        time.sleep(0.0005)
        assert time.monotonic() - last_write < 1.0, 'the device kept the stale force'
    assert 0.05 <= time.monotonic() - last_write < 0.5
    assert adapter.counters['device_command_lapses'] == 1
    adapter.write(0.3)
    start = time.monotonic()
    while m.force != 0.3:
        m = adapter.read()
        time.sleep(0.0005)
        assert time.monotonic() - start < 2.0, 'the command did not apply again'
    adapter.close()


def test_a_killed_emulator_is_a_read_timeout(truss_device):
    proc, address, status = truss_device()
    adapter = UdpTruss(H, PERIOD_NS, address, read_timeout=0.05)
    adapter.open()
    for _ in range(50):
        adapter.write(0.0)
        adapter.read()
        time.sleep(0.001)
    proc.kill()
    proc.wait(10)
    start = time.monotonic()
    with pytest.raises(AdapterError, match='no sample from the device'):
        for _ in range(1000):
            adapter.write(0.0)     # to a closed port: no error on an unconnected socket
            adapter.read()
            time.sleep(0.001)
    assert time.monotonic() - start < 0.5
    adapter.close()


def test_the_emulator_counts_and_ignores_a_flood_of_malformed_datagrams(truss_device):
    proc, address, status = truss_device()
    adapter = UdpTruss(H, PERIOD_NS, address, read_timeout=0.5)
    adapter.open()
    host, port = address.split(':')
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    for k in range(20):
        for data in (b'XXXX' + bytes(69), b'TRUS', b'\x00' * 1000, os.urandom(40)):
            flood.sendto(data, (host, int(port)))   # at the device
            flood.sendto(data, adapter.local_address)   # and at the driver
            sent += 1
        adapter.write(0.1)
        assert adapter.read().force in (0.0, 0.1)
        time.sleep(0.001)
    flood.close()
    for _ in range(20):
        adapter.write(0.1)
        m = adapter.read()
        time.sleep(0.002)
    assert m.force == 0.1 and math.isfinite(m.x)
    assert adapter.counters['malformed'] == sent
    adapter.close()
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=10)[0]
    assert proc.returncode == 0, out
    final = status()
    assert final['final'] and final['counters']['malformed'] == sent, (final, out)


def test_the_emulator_serves_one_driver_and_is_free_at_once_when_it_closes(truss_device):
    """The peer lock on the emulator; the observed fault was a stranger's push on the truss.

    A stranger's well-formed commands (force 7.25, a session of its own, a valid CRC), sent
    while the driver owns the link, never reach the truss and get no sample back; the
    driver's close() releases the device, so a new driver (another port) connects at once,
    well before the 2 s peer timeout.
    """
    proc, address, status = truss_device()
    host, port = address.split(':')
    adapter = UdpTruss(H, PERIOD_NS, address, read_timeout=0.5)
    adapter.open()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(('127.0.0.1', 0))
    stranger.setblocking(False)
    forces = []
    for k in range(200):
        stranger.sendto(protocol.encode_actuator(99, k, 0, 7.25), (host, int(port)))
        adapter.write(0.1)
        forces.append(adapter.read().force)
        time.sleep(0.001)
    assert 7.25 not in forces and forces[-1] == 0.1
    with pytest.raises(BlockingIOError):
        stranger.recv(2048)
    stranger.close()
    adapter.close()
    second = UdpTruss(H, PERIOD_NS, address, read_timeout=0.5, connect_timeout=0.5)
    second.open()
    second.close()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(10) == 0
    final = status()['counters']
    assert (final['foreign'], final['releases'], final['driver_sessions']) == (200, 2, 2), final


def test_a_keyed_link_resyncs_to_a_restarted_device_and_refuses_an_unkeyed_driver(
        truss_device, tmp_path):
    """A restarted keyed device answers the driver's packets for its old session as hellos.

    So a driver with ``device_restart`` resync goes on with the new session; a driver
    without the key gets no sample (the device counts its packets unauthenticated).
    """
    key = bytes(range(32))
    key_file = tmp_path / 'truss.key'
    key_file.write_text(key.hex())
    os.chmod(key_file, 0o600)
    proc, address, status = truss_device('--key-file', str(key_file))
    adapter = UdpTruss(H, PERIOD_NS, address, read_timeout=5.0, device_restart='resync',
                       key=key)
    adapter.open()
    assert status()['keyed'] and adapter.device_session == status()['session']

    def drive(force, until, what):
        deadline = time.monotonic() + 3.0
        while not until(adapter.read()):
            adapter.write(force)
            time.sleep(0.001)
            assert time.monotonic() < deadline, what
    drive(0.1, lambda m: m.force == 0.1, 'the keyed device did not apply the command')
    proc.kill()
    proc.wait(10)
    proc, _, status = truss_device('--key-file', str(key_file), '--port', address.split(':')[1])
    drive(0.2, lambda m: m.force == 0.2, 'the driver did not go on with the restarted device')
    assert adapter.device_session == status()['session']
    assert adapter.counters['device_restarts'] == 1
    with pytest.raises(AdapterError, match='no sample from the device'):
        UdpTruss(H, PERIOD_NS, address, connect_timeout=0.3).open()
    adapter.close()
    proc.send_signal(signal.SIGINT)
    assert proc.wait(10) == 0
    final = status()['counters']
    assert final['unauthenticated'] >= 3 and final['hellos'] >= 1, final
