"""Who can reach the live view and what they may do: its access parameters, the bind rule.

The live view binds a loopback address unless ``allow_remote`` is true (:func:`check_bind`);
its log says who can reach it and what they can do (:func:`reach`); its clients set
parameters only with ``allow_parameter_writes`` (docs/security.md). No rclpy: the runner
checks the same parameters and rule before it starts anything (``truss_bringup.experiment``).
"""

import fcntl
import ipaddress
import socket
import struct
from typing import List, Sequence

from truss_runtime.params import BOOL, STRING, ParamSpec

SIOCGIFADDR = 0x8915          # Linux ioctl: the IPv4 address of an interface

ACCESS_PARAMS = [
    ParamSpec('address', STRING, '127.0.0.1', 'Address the WebSocket server binds '
              '(0.0.0.0: every interface); one other hosts can reach needs allow_remote.',
              check=lambda a: len(a) > 0, check_text='non-empty', read_only=True),
    ParamSpec('allow_remote', BOOL, False, 'Bind an address that is not loopback: every host '
              'that can route to it connects without authentication (the log says at which '
              'addresses; docs/security.md).', read_only=True),
    ParamSpec('allow_parameter_writes', BOOL, False, 'Let the clients set the parameters of '
              'parameter_nodes (false: they read them, and a set is refused with the reason; '
              'docs/security.md).', read_only=True),
]


def resolved(address: str) -> List[str]:
    """Return the IP addresses ``address`` (an IP address or a host name) stands for.

    ValueError naming the address if it resolves to none.
    """
    try:
        return [str(ipaddress.ip_address(address))]
    except ValueError:
        pass
    try:
        infos = socket.getaddrinfo(address, None, proto=socket.IPPROTO_TCP)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"address '{address}' is neither an IP address nor a host name that "
                         f'resolves ({exc})') from None
    return sorted({info[4][0] for info in infos})


def is_loopback(address: str) -> bool:
    """Return whether every address ``address`` resolves to is loopback (127/8, ::1)."""
    return all(ipaddress.ip_address(a.split('%')[0]).is_loopback for a in resolved(address))


def check_bind(address: str, allow_remote: bool) -> None:
    """Refuse a bind address other hosts can reach unless ``allow_remote``.

    Raises ValueError saying what to do, for an address that is not loopback (``0.0.0.0``,
    ``::``, an interface's address, a host name of one) without ``allow_remote``, and for one
    that does not resolve.
    """
    if not is_loopback(address) and not allow_remote:
        raise ValueError(
            f"address '{address}' is not a loopback address: other hosts could connect, read "
            'every relayed topic and the parameters of the parameter nodes; set allow_remote '
            'true (run_experiment --allow-remote) to bind it, or bind 127.0.0.1')


def interface_addresses() -> List[str]:
    """Return the IPv4 addresses of this machine's interfaces other than loopback (Linux)."""
    found = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        for _, name in socket.if_nameindex():
            try:
                answer = fcntl.ioctl(probe.fileno(), SIOCGIFADDR,
                                     struct.pack('256s', name[:15].encode()))
            except OSError:                  # the interface has no IPv4 address
                continue
            address = socket.inet_ntoa(answer[20:24])
            if not ipaddress.ip_address(address).is_loopback:
                found.append(address)
    return found


def reach(address: str, port: int, writes: bool, nodes: Sequence[str],
          interfaces: Sequence[str] = ()) -> str:
    """Say who can reach a live view bound to ``address``:``port`` and what they can do.

    ``nodes`` are the parameter nodes and ``writes`` whether clients may set their
    parameters; ``interfaces`` are the machine's addresses (:func:`interface_addresses`),
    for a bind to every interface (``0.0.0.0``, ``::``).
    """
    params = ', '.join(nodes)
    can = ('read every relayed topic' + (f' and the parameters of {params}' if params else '')
           + (', and set those parameters' if writes and params else ''))
    if is_loopback(address):
        return ('reachable from this machine only, by its programs and by the web pages open '
                f'in its browsers (the SDK does not check their Origin): they can {can}')
    if ipaddress.ip_address(resolved(address)[0].split('%')[0]).is_unspecified:
        urls = ', '.join(f'ws://{a}:{port}' for a in interfaces) or 'none found'
        where = f'every interface of this machine (IPv4: {urls})'
    else:
        where = ', '.join(f'ws://{a}:{port}' for a in resolved(address))
    return (f'REMOTE ACCESS (allow_remote): bound to {where}; every host that can route to '
            'it, and every web page open in a browser on such a host, can connect without '
            f'authentication and {can}')
