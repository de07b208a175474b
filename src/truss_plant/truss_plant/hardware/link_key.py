"""The shared key of a keyed UDP link, and the rule that an unkeyed link stays on loopback.

No rclpy. The key authenticates every packet of protocol version 2
(:mod:`truss_plant.hardware.protocol`): the driver (``key_file``) and the device
(``truss_device --key-file``) read the same file.

A key file holds the key as hexadecimal text on one line (surrounding whitespace is
ignored), at least ``MIN_KEY_BYTES`` bytes (64 hex digits), readable and writable by its
owner alone (mode 600 or 400)::

    (umask 077; openssl rand -hex 32 > truss.key)
"""

import ipaddress
import os
import socket
import stat

MIN_KEY_BYTES = 32


class KeyFileError(ValueError):
    """A key file that cannot be used; the message names the file and what is wrong."""


def load_key(path: str) -> bytes:
    """Return the key (bytes) in the key file ``path``.

    Raises
    ------
    KeyFileError
        The file is missing or unreadable, group or others may read or write it, it is not
        one line of hex digits, or the key is shorter than ``MIN_KEY_BYTES`` bytes.
    """
    try:
        with open(path, 'rb') as f:
            mode = os.fstat(f.fileno()).st_mode
            if mode & 0o077:
                raise KeyFileError(f'key file {path} is open to group or others (mode '
                                   f'{stat.S_IMODE(mode):04o}): chmod 600 {path}')
            text = f.read(4096)
    except IsADirectoryError:
        raise KeyFileError(f'key file {path} is not a regular file') from None
    except OSError as exc:
        raise KeyFileError(f'key file {path}: cannot read it: {exc.strerror}') from None
    try:
        digits = text.decode('ascii').strip()
        if any(c.isspace() for c in digits):
            raise ValueError(digits)
        key = bytes.fromhex(digits)
    except ValueError:               # UnicodeDecodeError too
        raise KeyFileError(f'key file {path} does not hold a key as hex digits on one line '
                           '(e.g. from: openssl rand -hex 32)') from None
    if len(key) < MIN_KEY_BYTES:
        raise KeyFileError(f'key file {path} holds a {len(key)}-byte key; at least '
                           f'{MIN_KEY_BYTES} bytes ({2 * MIN_KEY_BYTES} hex digits) are needed')
    return key


def is_loopback(host: str) -> bool:
    """Return True if ``host`` (a name or an address) resolves to a loopback address only."""
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0]).is_loopback
                               for info in infos)


def check_bind(host: str, keyed: bool, allow_remote: bool, what: str, override: str) -> None:
    """Refuse to bind an unkeyed link's socket to a non-loopback ``host``.

    ``what`` names the setting that gave the address and ``override`` the one that allows
    it anyway, for the message. A keyed link may bind any address.

    Raises
    ------
    ValueError
        ``host`` is not loopback, the link has no key and ``allow_remote`` is false.
    """
    if keyed or allow_remote or is_loopback(host):
        return
    raise ValueError(f'{what} {host} is not a loopback address and the link has no key: '
                     f'anyone who can reach it could command the truss; give the link a key '
                     f'file, or {override} to bind it unkeyed')
