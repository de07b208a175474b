"""A WebSocket client of hand-built frames (RFC 6455), for the live view's hostile-client tests.

Built on the standard library's sockets, so that a test can send what no well-behaved client
library would: any Origin or subprotocol in the handshake, text that is not JSON, binary
messages of unknown opcodes, WebSocket opcodes that do not exist and frame headers announcing
more than the server accepts. It reads the server's frames too (serverInfo, advertise,
status), unmasked as a server sends them.
"""

import base64
import json
import os
import socket
import struct
import time
from typing import Callable, List, Optional, Sequence, Tuple
from urllib.parse import urlparse

TEXT, BINARY, CLOSE, PING = 0x1, 0x2, 0x8, 0x9
SDK_SUBPROTOCOL = 'foxglove.sdk.v1'


def frame(opcode: int, payload: bytes = b'', length: Optional[int] = None,
          fin: bool = True) -> bytes:
    """Return one masked client frame; ``length`` announces another payload length."""
    n = len(payload) if length is None else length
    header = bytes([(0x80 if fin else 0) | opcode])
    if n < 126:
        header += bytes([0x80 | n])
    elif n < 1 << 16:
        header += bytes([0x80 | 126]) + struct.pack('>H', n)
    else:
        header += bytes([0x80 | 127]) + struct.pack('>Q', n)
    mask = os.urandom(4)
    return header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def text(message) -> bytes:
    """Return a text frame of ``message`` (a str as it is, anything else as JSON)."""
    return frame(TEXT, (message if isinstance(message, str) else json.dumps(message)).encode())


class RawWebSocket:
    """One connection to ``url`` (``ws://host:port``), handshake done in the constructor.

    ``status`` is the HTTP status line's code (101: upgraded); ``origin`` and ``protocols``
    go in the request as given (None: no such header).
    """

    def __init__(self, url: str, origin: Optional[str] = None,
                 protocols: Optional[Sequence[str]] = (SDK_SUBPROTOCOL,),
                 timeout: float = 10.0, request: Optional[bytes] = None):
        parsed = urlparse(url)
        self.sock = socket.create_connection((parsed.hostname, parsed.port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        lines = ['GET / HTTP/1.1', f'Host: {parsed.hostname}:{parsed.port}',
                 'Upgrade: websocket', 'Connection: Upgrade', f'Sec-WebSocket-Key: {key}',
                 'Sec-WebSocket-Version: 13']
        if protocols is not None:
            lines.append('Sec-WebSocket-Protocol: ' + ', '.join(protocols))
        if origin is not None:
            lines.append(f'Origin: {origin}')
        self.sock.sendall(request if request is not None
                          else ('\r\n'.join(lines) + '\r\n\r\n').encode())
        self.buffer = b''
        while b'\r\n\r\n' not in self.buffer:
            chunk = self.sock.recv(4096)
            if not chunk:
                break
            self.buffer += chunk
        head, _, self.buffer = self.buffer.partition(b'\r\n\r\n')
        status_line = head.split(b'\r\n', 1)[0].split()
        self.status = int(status_line[1]) if len(status_line) > 1 else 0
        self.messages: List[dict] = []       # the server's JSON messages, in order

    def send(self, data: bytes) -> None:
        """Send raw bytes (frames)."""
        self.sock.sendall(data)

    def _read(self, n: int) -> bytes:
        while len(self.buffer) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError('the server closed the connection')
            self.buffer += chunk
        data, self.buffer = self.buffer[:n], self.buffer[n:]
        return data

    def receive(self) -> Tuple[int, bytes]:
        """Return the next frame from the server: (opcode, payload)."""
        first, second = self._read(2)
        n = second & 0x7F
        if n == 126:
            n = struct.unpack('>H', self._read(2))[0]
        elif n == 127:
            n = struct.unpack('>Q', self._read(8))[0]
        return first & 0x0F, self._read(n)

    def wait_for(self, predicate: Callable[[dict], bool], what: str,
                 timeout: float = 10.0) -> dict:
        """Read frames until a JSON message of the server satisfies ``predicate``; return it."""
        for message in self.messages:
            if predicate(message):
                return message
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                opcode, payload = self.receive()
            except socket.timeout:
                break
            if opcode == TEXT:
                message = json.loads(payload)
                self.messages.append(message)
                if predicate(message):
                    return message
            elif opcode == CLOSE:
                raise ConnectionError(f'the server closed the connection waiting for {what}')
        raise AssertionError(f'no {what} from the server within {timeout} s: {self.messages}')

    def closed_by_server(self, timeout: float = 10.0) -> bool:
        """Read all until the server closes the connection; whether it did within ``timeout``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            try:
                if not self.sock.recv(65536):
                    return True
            except socket.timeout:
                return False
            except ConnectionError:
                return True
        return False

    def close(self) -> None:
        """Close the TCP connection (without a closing handshake)."""
        self.sock.close()
