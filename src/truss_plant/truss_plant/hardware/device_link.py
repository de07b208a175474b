"""Whom ``truss_device`` serves: its one driver, that driver's session, the replays it refuses.

No rclpy. :class:`DriverLink` judges each valid ACTUATOR or RELEASE packet that reached the
device (:mod:`truss_plant.hardware.device`):

* the peer lock: the device takes packets from one peer (IP and port) only. It is the one
  given (``--peer``), or else the first to send a packet the device takes, until that peer
  has been silent for ``peer_timeout`` or has released the link (RELEASE); anyone else is
  ``foreign``. A stall of the driver shorter than ``peer_timeout`` keeps it the peer;
* the driver's session and sequence: a new session of the peer is taken at once, an older
  or repeated sequence is out of order;
* on a keyed link (protocol version 2) also: a packet addressed to another device session
  (``peer_session``, 0 from a driver that does not know it yet) is a ``hello``, answered with
  a sample addressed to the hello's session and never applied; a session the device has
  left (a driver before the current one) is ``replayed``. The device's own session is random
  at each start, so a packet recorded from an earlier run is a hello at best.
"""

import socket
from typing import Optional, Set, Tuple

from truss_plant.hardware import protocol

Address = Tuple[str, int]
TAKE = 'take'                          # the verdict of a packet the device takes
FOREIGN = 'foreign'                    # the other verdicts are the device's counters
HELLO = 'hellos'
REPLAYED = 'replayed'
OUT_OF_ORDER = 'commands_out_of_order'
COUNTERS = (FOREIGN, HELLO, REPLAYED, OUT_OF_ORDER)


def parse_peer(text: str) -> Address:
    """Return the (IP, port) of ``--peer`` 'host:port', the host resolved; ValueError if not."""
    host, sep, port = text.rpartition(':')
    if not (sep and host and port.isdigit() and 0 < int(port) <= 65535):
        raise ValueError(f"--peer {text!r} is not 'host:port'")
    try:
        return socket.gethostbyname(host.strip('[]')), int(port)
    except OSError as exc:
        raise ValueError(f'--peer {text}: {exc}') from None


class DriverLink:
    """The device's side of the link: see the module docstring.

    Parameters
    ----------
    session : int
        The device's session (random at its start).
    keyed : bool
        True on a keyed link (version 2 packets, addressed by session).
    peer_timeout : float
        Wall seconds of silence after which the peer lock is free (no effect with ``peer``).
    peer : (host, port), optional
        The one peer the device takes packets from; None: the first to send.
    """

    def __init__(self, session: int, keyed: bool = False, peer_timeout: float = 2.0,
                 peer: Optional[Address] = None):
        if not peer_timeout > 0:
            raise ValueError(f'peer timeout {peer_timeout!r} must be positive')
        self.session = session
        self.keyed = keyed
        self.peer_timeout_ns = int(peer_timeout * 1e9)
        self.fixed_peer = peer
        self.driver: Optional[Address] = None       # where the samples go
        self.driver_session: Optional[int] = None
        self.sequence = -1                          # of the driver's newest packet taken
        self.heard_ns: Optional[int] = None         # arrival of the peer's newest packet
        self.retired: Set[int] = set()              # keyed: driver sessions left behind
        self.hello: Optional[Tuple[Address, int]] = None   # the newest hello to answer

    def locked_to_another(self, sender: Address, arrival_ns: int) -> bool:
        """Return True if the peer lock keeps ``sender`` out at ``arrival_ns`` (monotonic ns)."""
        if self.fixed_peer is not None:
            return sender != self.fixed_peer
        return (self.driver is not None and sender != self.driver
                and self.heard_ns is not None
                and arrival_ns - self.heard_ns < self.peer_timeout_ns)

    def judge(self, packet: protocol.Packet, sender: Address, arrival_ns: int) -> str:
        """Return what ``packet`` from ``sender`` is: TAKE or the counter it goes to.

        A hello is kept (:attr:`hello`) for the device to answer. Nothing else changes:
        :meth:`take` takes a packet judged TAKE.
        """
        if self.locked_to_another(sender, arrival_ns):
            return FOREIGN
        if sender == self.driver:
            self.heard_ns = arrival_ns                # the peer is not silent
        if self.keyed:
            if packet.peer_session != self.session:
                if packet.kind == protocol.ACTUATOR:
                    self.hello = (sender, packet.session)
                return HELLO
            if packet.session in self.retired:
                return REPLAYED
        if packet.session == self.driver_session and packet.sequence <= self.sequence:
            return OUT_OF_ORDER
        if packet.kind == protocol.RELEASE and (packet.session != self.driver_session
                                                or sender != self.driver):
            return FOREIGN                          # nothing of its to release
        return TAKE

    def take(self, packet: protocol.Packet, sender: Address, arrival_ns: int) -> bool:
        """Take a packet judged TAKE; return True if it starts a new driver session.

        A RELEASE frees the peer lock (the samples stop until the next driver); on a keyed
        link its session is then left behind, as is a session that a new one replaces.
        """
        new = packet.session != self.driver_session or sender != self.driver
        if new and self.keyed and self.driver_session is not None:
            self.retired.add(self.driver_session)
        self.driver, self.driver_session = sender, packet.session
        self.sequence = packet.sequence
        self.heard_ns = arrival_ns
        if packet.kind == protocol.RELEASE:
            self.driver = self.heard_ns = None
            if self.keyed:
                self.retired.add(packet.session)
        return new
