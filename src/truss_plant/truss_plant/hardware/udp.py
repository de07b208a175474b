"""``UdpTruss``: the adapter of a truss rig on UDP (no rclpy).

The driver's side of the link to ``truss_device`` (or real firmware speaking the protocol of
:mod:`truss_plant.hardware.protocol`):

* :meth:`UdpTruss.open` binds ``device_local_address`` (127.0.0.1, any free port, unless the
  parameter says otherwise), sends a zero-force ACTUATOR packet (the device then sends its
  samples here) and waits ``device_connect_timeout`` for the first SENSOR packet; it checks
  that the device steps with the driver's h and wall period. Any failure: AdapterError.
* :meth:`read` samples the device as a sensor read does: it returns the newest sample at
  once, the same one again if none came since the last read (``samples_repeated``), and
  fails (AdapterError: the node's fault path) once none came for ``device_read_timeout``
  while the driver was reading: the reads without news must span half of it, so a pause of
  the driver's own (the whole machine stalled, say: the device's samples of that time are
  still on their way) is not taken for a silent device. It never waits, so the node's
  schedule and catch-up stay its own and the two clocks never pile up latency. The first
  read after open counts nothing that queued before it. Samples that a newer one superseded
  before a read are ``samples_skipped``; on the wire, sequence numbers that never arrived are
  ``lost``, those arriving after a newer one ``reordered``, those arriving twice
  ``duplicates`` (all three ignored), datagrams that do not decode ``malformed`` and valid
  ones from another address ``foreign`` (ignored).
* with a key (``key_file``, :mod:`truss_plant.hardware.link_key`) the link is keyed
  (protocol version 2): a packet the key does not vouch for is ``unauthenticated``, one
  addressed to another session of the driver, from a device session it left, or from
  behind the reorder window is ``replayed`` (all ignored). Without a key it binds loopback
  only, unless ``allow_remote``.
* :meth:`write` sends one ACTUATOR packet per call (sequence +1, the driver's session).
* a device restart (a new session, or its sequence going back further than the reorder
  window) is ``device_restarts``; ``device_restart`` chooses what follows: ``fault`` (read
  raises AdapterError; the node's fault path, and configuring again connects to the new
  session) or ``resync`` (the new session's samples are taken from then on).
* :meth:`close` sends zero force and RELEASE (the device's peer lock is free at once), and
  releases the socket; it can be called more than once.

``counters`` is the live dict of these counts (keys fixed from the start), for the node's
``/diagnostics``; ``FAULT_COUNTERS`` are those that mean something went wrong.
"""

import math
import secrets
import select
import socket
import time
from typing import Optional, Set, Tuple

from truss_plant.hardware import protocol
from truss_plant.hardware.adapter import AdapterError, Measurement, TrussAdapter
from truss_plant.hardware.link_key import KeyFileError, check_bind, load_key
from truss_plant.hardware.udp_params import DEVICE_RESTART_POLICIES, split_address

REORDER_WINDOW = 64         # sequences behind the newest still told apart (lost/reordered)
HELLO_INTERVAL = 0.1        # s between zero-force packets while open() waits for the device
FAULT_COUNTERS = ('lost', 'duplicates', 'reordered', 'malformed', 'foreign',
                  'unauthenticated', 'replayed', 'read_timeouts', 'device_restarts',
                  'send_errors')


class UdpTruss(TrussAdapter):
    """The truss behind a UDP link; see the module docstring."""

    fault_counters = FAULT_COUNTERS

    def __init__(self, step_size: float, period_ns: int,
                 device_address: str = '127.0.0.1:9870',
                 local_address: str = '127.0.0.1:0', connect_timeout: float = 2.0,
                 read_timeout: float = 0.05, device_restart: str = 'fault',
                 key: Optional[bytes] = None, allow_remote: bool = False):
        if device_restart not in DEVICE_RESTART_POLICIES:
            raise ValueError(f'device_restart {device_restart!r}: one of '
                             f'{DEVICE_RESTART_POLICIES}')
        self._step_size = step_size
        self.period_ns = period_ns
        self.device_address = device_address
        self.device = split_address(device_address)
        self.local = split_address(local_address)
        self.connect_timeout = connect_timeout
        self.read_timeout = read_timeout
        self.device_restart = device_restart
        self.key = key
        self.allow_remote = allow_remote
        self.sock: Optional[socket.socket] = None
        self.session = 0                  # ours, for ACTUATOR packets
        self.sequence = 0
        self.opened_ns = 0
        self.device_session: Optional[int] = None
        self.retired: Set[int] = set()     # keyed: device sessions left behind
        self.newest: Optional[protocol.Packet] = None   # newest sample received
        self.returned = -1                # sequence of the last sample read() returned
        self._seen = 0                    # bit i: sequence newest - i received
        self._command_stale = True
        self._priming = True              # from open to the first read: nothing counted
        self._fault: Optional[str] = None
        self._newest_arrival = 0.0        # monotonic s
        self._first_repeat: Optional[float] = None    # monotonic s of the first read in a
        #                                               row that found nothing new
        self._held: Optional[Measurement] = None
        self.counters = dict(received=0, samples_skipped=0, samples_repeated=0, lost=0,
                             duplicates=0, reordered=0, malformed=0, foreign=0,
                             unauthenticated=0, replayed=0, read_timeouts=0,
                             device_restarts=0, device_command_lapses=0, sent=0,
                             send_errors=0)
        self.last_malformed = ''

    @classmethod
    def from_params(cls, step_size: float, seconds_per_tau: float,
                    params: dict) -> 'UdpTruss':
        """From validated ``UDP_PARAMS`` values and the plant's h and seconds_per_tau.

        AdapterError if ``key_file`` is given and cannot be used (it names why).
        """
        try:
            key = load_key(params['key_file']) if params['key_file'] else None
        except KeyFileError as exc:
            raise AdapterError(f'key_file: {exc}') from None
        return cls(step_size, protocol.wall_period_ns(step_size, seconds_per_tau),
                   params['device_address'], params['device_local_address'],
                   params['device_connect_timeout'], params['device_read_timeout'],
                   params['device_restart'], key, params['allow_remote'])

    @property
    def step_size(self) -> float:
        return self._step_size

    @property
    def local_address(self) -> Tuple[str, int]:
        """The (host, port) the adapter is bound to (after open)."""
        return self.sock.getsockname() if self.sock else self.local

    # --- connection ---------------------------------------------------------------------
    def open(self) -> None:
        """Connect to the device (nothing if already open); AdapterError with the reason."""
        if self.sock is not None:
            return
        try:
            check_bind(self.local[0], self.key is not None, self.allow_remote,
                       'device_local_address', 'set allow_remote')
        except ValueError as exc:
            raise AdapterError(str(exc)) from None
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as exc:
            raise AdapterError(f'cannot create a UDP socket: {exc}') from None
        try:
            sock.bind(self.local)
        except OSError as exc:
            sock.close()
            raise AdapterError(f'cannot bind {self.local[0]}:{self.local[1]}: '
                               f'{exc.strerror}') from None
        sock.setblocking(False)
        self.sock = sock
        self.session = secrets.randbits(32) or 1
        self.sequence = 0
        self.opened_ns = time.monotonic_ns()
        self.device_session = None
        self.retired = set()
        self.newest = None
        self.returned = -1
        self._seen = 0
        self._fault = None
        self._priming = True
        try:
            self.device = (socket.gethostbyname(self.device[0]), self.device[1])
        except OSError as exc:
            self._release()
            raise AdapterError(f'device_address {self.device_address}: {exc}') from None
        try:
            self._connect()
        except AdapterError:
            self._release()
            raise

    def _connect(self) -> None:
        deadline = time.monotonic() + self.connect_timeout
        next_hello = 0.0
        while self.newest is None:
            now = time.monotonic()
            if now >= deadline:
                raise AdapterError(
                    f'no sample from the device at {self.device_address} within '
                    f'{self.connect_timeout:g} s (is truss_device running there?)')
            if now >= next_hello:
                self.write(0.0)
                next_hello = now + HELLO_INTERVAL
            self._wait(min(deadline, next_hello) - now)
            self._receive()
        if self.key is not None:
            self.write(0.0)       # addressed to the device's session: it takes this driver
        sample = self.newest.payload
        if not (math.isclose(sample.step_size, self._step_size, rel_tol=1e-12)
                and sample.period_ns == self.period_ns):
            raise AdapterError(
                f'the device steps h = {sample.step_size:.9g} tau every '
                f'{sample.period_ns} ns, the driver h = {self._step_size:.9g} tau every '
                f'{self.period_ns} ns: give both the same omega, plant_rate_factor and '
                'seconds_per_tau')

    def _release(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def close(self) -> None:
        """Command zero force (best effort) and release the socket; idempotent."""
        if self.sock is None:
            return
        try:
            self.write(0.0)
            self._send(protocol.encode_release, self.session, self.sequence,
                       time.monotonic_ns() - self.opened_ns, self.key, self._peer_session())
        except (AdapterError, protocol.ProtocolError):
            pass
        self._release()

    # --- receiving ----------------------------------------------------------------------
    def _wait(self, seconds: float) -> None:
        if seconds > 0:
            select.select([self.sock], [], [], seconds)

    def _receive(self) -> None:
        """Take the datagrams waiting and keep the device's newest in-order sample.

        At most MAX_DATAGRAMS_PER_RECEIVE are taken per call, so that a flood at any rate
        cannot hold the node's step.
        """
        c = self.counters
        for _ in range(protocol.MAX_DATAGRAMS_PER_RECEIVE):
            try:
                data, sender = self.sock.recvfrom(protocol.MAX_PACKET_SIZE + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue            # an ICMP error of an earlier send (device port closed)
            try:
                packet = protocol.decode(data, self.key)
            except protocol.AuthenticationError:
                c['unauthenticated'] += 1
                continue
            except protocol.ProtocolError as exc:
                c['malformed'] += 1
                self.last_malformed = f'{sender[0]}:{sender[1]}: {exc}'
                continue
            if packet.kind != protocol.SENSOR or sender[:2] != self.device:
                c['foreign'] += 1
            elif self.key is not None and (packet.peer_session != self.session
                                           or packet.session in self.retired):
                c['replayed'] += 1
            else:
                self._take(packet)

    def _take(self, packet: protocol.Packet) -> None:
        c = self.counters
        if self.device_session is None:
            c['received'] += 1
            self._start_session(packet)
            return
        newest = self.newest.sequence
        if packet.session == self.device_session and newest - packet.sequence >= \
                REORDER_WINDOW and self.key is not None:
            c['replayed'] += 1             # a keyed device's sequence never goes back
            return
        c['received'] += 1
        if packet.session != self.device_session:
            self._restart(f'session {self.device_session:#010x} -> {packet.session:#010x}',
                          packet)
        elif packet.sequence > newest:
            gap = packet.sequence - newest
            self._seen = ((self._seen << gap) | 1) & ((1 << REORDER_WINDOW) - 1)
            if not self._priming:
                c['lost'] += gap - 1
                if self.returned < newest:
                    c['samples_skipped'] += 1      # received, superseded before a read
            self._accept(packet)
        elif newest - packet.sequence >= REORDER_WINDOW:
            self._restart(f'sequence {packet.sequence} after {newest}', packet)
        elif self._seen >> (newest - packet.sequence) & 1:
            c['duplicates'] += 1
        else:
            self._seen |= 1 << (newest - packet.sequence)
            if not self._priming:          # its gap was counted lost: it is not
                c['lost'] -= 1
                c['reordered'] += 1

    def _start_session(self, packet: protocol.Packet) -> None:
        self.device_session = packet.session
        self._seen = 1
        self.returned = packet.sequence - 1
        self._accept(packet)

    def _accept(self, packet: protocol.Packet) -> None:
        self.newest = packet
        self._newest_arrival = time.monotonic()
        stale = packet.payload.command_stale
        if stale and not self._command_stale:
            self.counters['device_command_lapses'] += 1
        self._command_stale = stale

    def _restart(self, what: str, packet: protocol.Packet) -> None:
        self.counters['device_restarts'] += 1
        if self.device_restart == 'resync':
            if self.key is not None:
                self.retired.add(self.device_session)
            self._start_session(packet)
        elif self._fault is None:
            self._fault = (f'the device at {self.device_address} restarted ({what}); '
                           'device_restart is fault: configure again to connect to it')

    # --- TrussAdapter -------------------------------------------------------------------
    def read(self) -> Measurement:
        """Return the device's newest sample now, as a sensor read does, without waiting.

        With nothing new since the last read it returns that one again
        (``samples_repeated``: the two clocks' phases crossed, or the node catches up steps),
        until no new sample came for ``read_timeout`` wall seconds: then AdapterError, as on a
        device restart (``device_restart`` fault) or when not open.
        """
        if self.sock is None:
            raise AdapterError('read: the UDP adapter is not open')
        self._receive()
        if self._priming:      # what queued up before the node reads is not the link's fault
            self._priming = False
            self._seen = (1 << REORDER_WINDOW) - 1
        if self._fault:
            raise AdapterError(self._fault)
        if self.newest.sequence > self.returned:
            self.returned = self.newest.sequence
            self._first_repeat = None
            s = self.newest.payload
            self._held = Measurement(s.x, s.x_dot, s.force)
            return self._held
        now = time.monotonic()
        if self._first_repeat is None:
            self._first_repeat = now
        silent = now - self._newest_arrival
        if silent > self.read_timeout and now - self._first_repeat >= self.read_timeout / 2:
            self.counters['read_timeouts'] += 1
            raise AdapterError(
                f'no sample from the device at {self.device_address} for {silent:.3g} s '
                f'(device_read_timeout {self.read_timeout:g} s; the last: sequence '
                f'{self.newest.sequence})')
        self.counters['samples_repeated'] += 1
        return self._held

    def write(self, force: float) -> None:
        """Send the ACTUATOR packet of ``force``; AdapterError if it cannot be sent."""
        if self.sock is None:
            raise AdapterError('write: the UDP adapter is not open')
        try:
            self._send(protocol.encode_actuator, self.session, self.sequence,
                       time.monotonic_ns() - self.opened_ns, force, self.key,
                       self._peer_session())
        except protocol.ProtocolError as exc:
            raise AdapterError(f'write: {exc}') from None

    def _peer_session(self) -> int:
        """Return the device session a keyed packet is for (0: before the first sample)."""
        if self.key is None or self.device_session is None:
            return 0
        return self.device_session

    def _send(self, encode, *fields) -> None:
        """Send the packet ``encode(*fields)``; count it, next sequence; AdapterError."""
        data = encode(*fields)
        try:
            self.sock.sendto(data, self.device)
        except OSError as exc:
            self.counters['send_errors'] += 1
            raise AdapterError(f'cannot send to the device at {self.device_address}: '
                               f'{exc}') from None
        self.sequence += 1
        self.counters['sent'] += 1
