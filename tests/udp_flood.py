"""A stranger on the host flooding one end of a UDP link, for tests/test_udp_flood.py.

    python tests/udp_flood.py --to driver|device --address HOST:PORT --rate HZ --duration S
                              [--keyed]

It sends ``--rate`` datagrams per second to the end at ``--address`` for ``--duration``
seconds, on an absolute schedule (a burst every millisecond, catching up if it fell
behind), cycling through what that end must reject: random bytes, truncated packets, a
wrong magic, a wrong version, well-formed packets of its own (a session of its own, a valid
CRC: the driver gets sensor packets, the device actuator packets of force
``STRANGER_FORCE``, a RELEASE and a sensor packet in the wrong direction) and, with
``--keyed``, version 2 packets under another key. It listens on its socket meanwhile. At
the end it prints one JSON line: ``start`` and ``end`` (wall time, ``time.time()``: the
first and the last burst), ``sent`` and ``received`` (datagrams that came back to it).
One process per end: on a loaded machine each gets its own share of the CPU.
"""

import argparse
import json
import os
import socket
import struct
import time
import zlib

from truss_plant.hardware import protocol

STRANGER_FORCE = 7.25
SESSION = 0x5EED


def _address(text):
    host, _, port = text.rpartition(':')
    return host, int(port)


def _wrong_version(packet):
    body = packet[:4] + b'\x09' + packet[5:-4]
    return body + struct.pack('!I', zlib.crc32(body))


def junk(kind, keyed):
    """Return the datagrams of one round at an end that takes ``kind`` packets."""
    sample = protocol.SensorSample(0.68, 0.0, STRANGER_FORCE, 0.01, 1000000)
    if kind == protocol.SENSOR:
        own = protocol.encode_sensor(SESSION, 1, 0, sample)
        other_key = protocol.encode_sensor(SESSION, 1, 0, sample, os.urandom(32), 1)
        extra = []
    else:
        own = protocol.encode_actuator(SESSION, 1, 0, STRANGER_FORCE)
        other_key = protocol.encode_actuator(SESSION, 1, 0, STRANGER_FORCE, os.urandom(32), 1)
        extra = [protocol.encode_release(SESSION, 2, 0),
                 protocol.encode_sensor(SESSION, 1, 0, sample)]
    datagrams = [os.urandom(73), own[:40], b'XXXX' + own[4:], _wrong_version(own), own]
    return datagrams + extra + ([other_key] if keyed else [])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--to', choices=('driver', 'device'), required=True)
    parser.add_argument('--address', type=_address, required=True)
    parser.add_argument('--rate', type=float, required=True)
    parser.add_argument('--duration', type=float, required=True)
    parser.add_argument('--keyed', action='store_true')
    args = parser.parse_args()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    sock.setblocking(False)
    datagrams = junk(protocol.SENSOR if args.to == 'driver' else protocol.ACTUATOR,
                     args.keyed)
    send, address, sent, received = sock.sendto, args.address, 0, 0
    total = int(args.rate * args.duration)
    start = time.monotonic()
    start_wall = time.time()
    while sent < total:
        due = min(int((time.monotonic() - start) * args.rate) + 1, total)
        while sent < due:
            try:
                send(datagrams[sent % len(datagrams)], address)
            except OSError:
                pass
            sent += 1
        end_wall = time.time()
        received += _drain(sock)
        time.sleep(0.001)
    time.sleep(0.2)                     # what the end might still answer
    received += _drain(sock)
    print(json.dumps(dict(start=start_wall, end=end_wall, sent=sent, received=received)))


def _drain(sock):
    """Return the number of datagrams waiting at ``sock``, taking them."""
    count = 0
    while True:
        try:
            sock.recv(2048)
            count += 1
        except (BlockingIOError, ConnectionRefusedError):
            return count


if __name__ == '__main__':
    main()
