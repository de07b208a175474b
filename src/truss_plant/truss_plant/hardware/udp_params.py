"""The parameters of the UDP adapter (:class:`truss_plant.hardware.udp.UdpTruss`); no rclpy."""

from typing import Tuple

from truss_runtime.params import BOOL, DOUBLE, STRING, ParamSpec

DEVICE_RESTART_POLICIES = ('fault', 'resync')


def _is_address(text: str) -> bool:
    host, sep, port = text.rpartition(':')
    return bool(sep and host and port.isdigit() and 0 <= int(port) <= 65535)


UDP_PARAMS = [
    ParamSpec('device_address', STRING, '127.0.0.1:9870', "UDP adapter: the device's "
              'host:port (truss_device --port).', check=_is_address,
              check_text="'host:port'", read_only=True),
    ParamSpec('device_local_address', STRING, '127.0.0.1:0', 'UDP adapter: host:port the '
              'driver binds (port 0: any free one); 0.0.0.0 only if the device is on another '
              'machine.', check=_is_address, check_text="'host:port'", read_only=True),
    ParamSpec('device_connect_timeout', DOUBLE, 2.0, 'UDP adapter: wall seconds that '
              'configuring waits for the first sample of the device.', minimum=0.0,
              exclusive_minimum=True, read_only=True),
    ParamSpec('device_read_timeout', DOUBLE, 0.05, 'UDP adapter: wall seconds without a new '
              'sample of the device after which a read fails (the fault path), counted while '
              'the driver reads: its reads without news must span half of it (a stall of the '
              'driver itself is not a silent device).', minimum=0.0,
              exclusive_minimum=True, read_only=True),
    ParamSpec('device_restart', STRING, 'fault', "UDP adapter: on a device restart (new "
              "session): 'fault' (the read fails; configure again to connect to it) or "
              "'resync' (take the new session's samples at once).",
              choices=DEVICE_RESTART_POLICIES, read_only=True),
    ParamSpec('key_file', STRING, '', 'UDP adapter: the key file of a keyed link (protocol '
              'version 2, HMAC-SHA256; truss_device --key-file, docs/security.md); empty: '
              'unkeyed.', read_only=True),
    ParamSpec('allow_remote', BOOL, False, 'UDP adapter: let an unkeyed link bind a '
              'device_local_address that is not loopback (anyone who reaches the device then '
              'can command the truss).', read_only=True),
]


def split_address(text: str) -> Tuple[str, int]:
    """Return 'host:port' as (host, port); brackets around an IPv6 host are removed."""
    host, _, port = text.rpartition(':')
    return host.strip('[]'), int(port)
