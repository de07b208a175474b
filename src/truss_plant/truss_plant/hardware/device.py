"""``truss_device``: an emulator of the truss rig's firmware on UDP (plain Python, no rclpy).

It runs the truss in real time with the core model (:class:`TrussSimulator`, RK4 with the
force held over each step) and speaks :mod:`truss_plant.hardware.protocol`:

* every plant step h (wall period h * seconds_per_tau on its own monotonic clock, an
  absolute schedule) it sends the SENSOR packet of sample k (sequence k) to its driver;
* its driver is one peer (``--peer``, or the first to send until silent for
  ``--peer-timeout``); with ``--key-file`` the link is keyed (protocol version 2): the rules
  are :mod:`truss_plant.hardware.device_link`'s. Before its first driver it sends nothing;
* it holds the force of the newest ACTUATOR packet (older or repeated sequences are counted
  and ignored) over each step, but only while that packet is at most ``--command-timeout``
  wall seconds old, measured from its arrival (the kernel's receive timestamp): when commands
  stop, the device applies zero force itself, as an amplifier does, flags the samples
  (``FLAG_COMMAND_STALE``) and says so once per outage;
* when it falls behind (the process was stopped, the machine busy) it catches up whole steps
  first, with the command it held, its age judged at each step's own time (so the force of a
  command from before a stall ends one timeout into it, as an amplifier's watchdog would
  end it), and only then takes the commands that queued meanwhile; more than
  ``MAX_CATCH_UP`` behind, it starts its schedule again;
* a datagram that is not a valid packet, or a command above ``--command-limit``, is counted
  and ignored.

Each start is a new session (a random 32-bit id), sequence from 0, which a driver recognises
as a restart. The parameters of the truss come from ``--params-file`` (a ROS parameter file:
``/**`` then ``truss_plant``, as the plant node reads it) and the options named after them.
It binds 127.0.0.1 unless ``--bind`` says otherwise (another address needs a key, or
``--allow-remote``). SIGINT/SIGTERM: exit 0 with a summary; a second one while it stops ends
it at once (:mod:`truss_runtime.signals`: exit 130 or 143).

With ``--status-file PATH`` it keeps a status file there (:mod:`truss_runtime.status`, as
the nodes do) for other processes to read instead of its log: ``address`` and ``session``
once it listens, ``driver`` and ``driver_session`` at each new driver session,
``command_stale`` and ``counters`` when commands stop and return (with ``command_force``, the
force of the newest command, held until the outage, when they stop), and the last
``counters`` and ``command_force`` with ``final`` when it stops.

The command (its options, the parameter file) is :mod:`truss_plant.tools.truss_device`.
"""

import secrets
import select
import socket
import struct
import sys
import time
from typing import Callable, Optional, Tuple

from truss_plant.core.integrator import TrussSimulator
from truss_plant.core.model import PLANT_PARAMS, PlantConfig
from truss_plant.hardware import device_link, protocol
from truss_runtime.status import StatusFile
from truss_runtime.timing import TIMING_PARAMS

DEFAULT_PORT = 9870
SECONDS_PER_TAU = next(s for s in TIMING_PARAMS if s.name == 'seconds_per_tau')
DEVICE_PARAMS = PLANT_PARAMS + [SECONDS_PER_TAU]
MAX_CATCH_UP = 1.0          # wall seconds behind after which the schedule starts again
# Linux: SO_TIMESTAMPNS puts each datagram's receive time (CLOCK_REALTIME) beside it
SO_TIMESTAMPNS = getattr(socket, 'SO_TIMESTAMPNS', 35)
TIMESPEC = struct.Struct('@qq')


class TrussDevice:
    """The emulated rig: the truss model stepped in real time behind a UDP socket.

    ``run()`` loops until ``stop()``; :meth:`tick` is one scheduled instant (the loop's body),
    so the schedule can also be driven by hand. ``counters`` counts what happened; the events
    go to ``status`` (nothing is written without one).
    """

    def __init__(self, config: PlantConfig, seconds_per_tau: float,
                 address: Tuple[str, int] = ('127.0.0.1', DEFAULT_PORT),
                 command_timeout: float = 0.1, command_limit: float = 100.0,
                 log: Callable[[str], None] = print, status: Optional[StatusFile] = None,
                 key: Optional[bytes] = None, peer_timeout: float = 2.0,
                 peer: Optional[Tuple[str, int]] = None):
        if not command_timeout > 0:
            raise ValueError(f'command timeout {command_timeout!r} must be positive')
        if not command_limit > 0:
            raise ValueError(f'command limit {command_limit!r} must be positive')
        self.command_limit = command_limit
        self.sim = TrussSimulator(config)
        self.period_ns = protocol.wall_period_ns(self.sim.h, seconds_per_tau)
        self.command_timeout_ns = int(command_timeout * 1e9)
        self.log = log
        self.status = status if status is not None else StatusFile('', 'truss_device')
        self.session = secrets.randbits(32) or 1
        self.key = key
        self.link = device_link.DriverLink(self.session, key is not None, peer_timeout, peer)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(address)
        except OSError as exc:
            self.sock.close()
            raise OSError(f'cannot bind {address[0]}:{address[1]}: {exc.strerror}') from None
        self.sock.setblocking(False)
        self.timestamps = sys.platform.startswith('linux')
        if self.timestamps:
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self.address = self.sock.getsockname()
        self.command_force = 0.0
        self.command_arrival_ns: Optional[int] = None     # monotonic ns
        self.stale = True
        self.started_ns = time.monotonic_ns()
        self.next_ns = self.started_ns
        self.counters = dict(steps=0, sent=0, send_errors=0, commands=0,
                             commands_out_of_order=0, commands_invalid=0, malformed=0,
                             unauthenticated=0, foreign=0, hellos=0, replayed=0,
                             driver_sessions=0, releases=0, command_lapses=0,
                             schedule_restarts=0)
        self._stop = False

    def stop(self) -> None:
        """End :meth:`run` at its next wake-up (from a signal handler or another thread)."""
        self._stop = True

    def close(self) -> None:
        """Release the socket."""
        self.sock.close()

    # --- receiving ----------------------------------------------------------------------
    def _arrival_ns(self, ancdata) -> int:
        """Monotonic ns at which the datagram arrived (kernel timestamp where available)."""
        now = time.monotonic_ns()
        for level, kind, data in ancdata:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and \
                    len(data) >= TIMESPEC.size:
                sec, nsec = TIMESPEC.unpack_from(data)
                age = time.time_ns() - (sec * 1_000_000_000 + nsec)
                return now - max(age, 0)
        return now

    def receive(self) -> None:
        """Take the datagrams waiting: keep the newest command of the driver, count the rest.

        At most MAX_DATAGRAMS_PER_RECEIVE are taken per call, so that a flood at any rate
        cannot hold the schedule.
        """
        for _ in range(protocol.MAX_DATAGRAMS_PER_RECEIVE):
            try:
                data, ancdata, _, sender = self.sock.recvmsg(
                    protocol.MAX_PACKET_SIZE + 1, socket.CMSG_SPACE(TIMESPEC.size))
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue          # an ICMP error of an earlier send; nothing to read
            try:
                packet = protocol.decode(data, self.key)
                if packet.kind == protocol.SENSOR:
                    raise protocol.ProtocolError('a sensor packet sent to the device')
            except protocol.ProtocolError as exc:
                what = ('unauthenticated' if isinstance(exc, protocol.AuthenticationError)
                        else 'malformed')
                self.counters[what] += 1
                if self.counters[what] == 1:
                    self.log(f'ignored {"an" if what[0] == "u" else "a"} {what} packet from '
                             f'{sender[0]}:{sender[1]}: {exc} (counting the rest)')
                continue
            self._take_command(packet, sender[:2], self._arrival_ns(ancdata))

    def _take_command(self, packet: protocol.Packet, sender, arrival_ns: int) -> None:
        verdict = self.link.judge(packet, sender, arrival_ns)
        if verdict != device_link.TAKE:
            self.counters[verdict] += 1
            if verdict == device_link.FOREIGN and self.counters[verdict] == 1:
                self.log(f'ignored {sender[0]}:{sender[1]}: not the driver (counting the rest)')
            return
        if packet.kind == protocol.RELEASE:
            self.link.take(packet, sender, arrival_ns)
            self.counters['releases'] += 1
            self.command_force = 0.0
            self.log(f'driver {sender[0]}:{sender[1]} released the link')
            self.status.update(driver=None, counters=dict(self.counters))
            return
        if abs(packet.payload.force) > self.command_limit:
            self.counters['commands_invalid'] += 1
            if self.counters['commands_invalid'] == 1:
                self.log(f'ignored a force of {packet.payload.force:g} from {sender[0]}:'
                         f'{sender[1]} (|u| > {self.command_limit:g}; counting the rest)')
            return
        if self.link.take(packet, sender, arrival_ns):
            self.counters['driver_sessions'] += 1
            self.log(f'driver {sender[0]}:{sender[1]} (session {packet.session:#010x})')
            self.status.update(driver=f'{sender[0]}:{sender[1]}', driver_session=packet.session,
                               counters=dict(self.counters))
        self.command_force = packet.payload.force
        self.command_arrival_ns = arrival_ns
        self.counters['commands'] += 1

    # --- stepping -----------------------------------------------------------------------
    def _force_at(self, t_ns: int) -> float:
        """Return the force to hold over the step starting at ``t_ns`` (monotonic ns).

        It is the newest command while that is at most the command timeout old at ``t_ns``,
        else zero; the start and the end of each outage are logged once.
        """
        fresh = (self.command_arrival_ns is not None
                 and t_ns - self.command_arrival_ns <= self.command_timeout_ns)
        if fresh and self.stale:
            self.log('commands arrive: applying them')
            self.status.update(command_stale=False, counters=dict(self.counters))
        elif not fresh and not self.stale and self.command_arrival_ns is not None:
            self.counters['command_lapses'] += 1
            self.log(f'no command for {self.command_timeout_ns / 1e9:g} s: zero force until '
                     f"commands return ({self.counters['command_lapses']} outages)")
            self.status.update(command_stale=True, command_force=self.command_force,
                               counters=dict(self.counters))
        self.stale = not fresh
        return self.command_force if fresh else 0.0

    def _send_sample(self) -> None:
        sim = self.sim
        sample = protocol.SensorSample(sim.x, sim.x_dot, sim.last_step_force, sim.h,
                                       self.period_ns,
                                       protocol.FLAG_COMMAND_STALE if self.stale else 0)
        self.counters['steps'] = sim.step_index + 1
        link = self.link
        targets = [] if link.driver is None else [(link.driver, link.driver_session)]
        if link.hello is not None:        # keyed: one hello answered per step, the newest
            targets.append(link.hello)
            link.hello = None
        for address, session in targets:
            data = protocol.encode_sensor(self.session, sim.step_index,
                                          self.next_ns - self.started_ns, sample, self.key,
                                          session if self.key is not None else 0)
            try:
                self.sock.sendto(data, address)
                self.counters['sent'] += 1
            except OSError:
                self.counters['send_errors'] += 1

    def tick(self) -> None:
        """Do the work of the scheduled instant ``next_ns`` = t_k.

        Integrate step k-1 -> k with the force held since t_(k-1) (none before sample 0),
        send sample k, then choose the force to hold over step k -> k+1 (a command arriving
        in (t_(k-1), t_k] shows in sample k+1).
        """
        if self.next_ns > self.started_ns:
            self.sim.step()
        self._send_sample()
        self.sim.apply_force(self._force_at(self.next_ns))
        self.next_ns += self.period_ns

    def run(self) -> None:
        """Step in real time until :meth:`stop`."""
        while not self._stop:
            if time.monotonic_ns() < self.next_ns:
                try:
                    select.select([self.sock], [], [],
                                  (self.next_ns - time.monotonic_ns()) * 1e-9)
                except (InterruptedError, ValueError):
                    pass
            now = time.monotonic_ns()
            if now - self.next_ns < self.period_ns:
                self.receive()
            # else: behind, the steps due are caught up first, with the command the device
            # held then; those queued meanwhile apply from now on, not to the past steps
            if now < self.next_ns:
                continue
            if now - self.next_ns > MAX_CATCH_UP * 1e9:
                skipped = (now - self.next_ns) // self.period_ns
                self.started_ns += skipped * self.period_ns   # device time stays k * period
                self.next_ns += skipped * self.period_ns
                self.counters['schedule_restarts'] += 1
                self.log(f'{skipped} steps behind: schedule started again')
                self.status.update(counters=dict(self.counters))
            self.tick()

    def summary(self) -> str:
        """Return the counters as one line."""
        return ', '.join(f'{k} {v}' for k, v in self.counters.items())
