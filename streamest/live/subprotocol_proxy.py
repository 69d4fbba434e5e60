"""A byte-level TCP proxy in front of foxglove-sdk's WebSocket server that accepts both names of the
Foxglove WebSocket protocol.

foxglove-sdk accepts only the subprotocol `foxglove.sdk.v1`; older Foxglove apps and Lichtblick
ask for `foxglove.websocket.v1`, the same protocol under its first name, and get HTTP 400. The
proxy renames the subprotocol in the opening handshake (the request's offer, and the answer back
to the client's name) and then copies bytes both ways: WebSocket frames never name the subprotocol,
and Sec-WebSocket-Accept depends on the key only, so nothing else changes.
"""

from __future__ import annotations

import re
import socket
import threading

SDK = b"foxglove.sdk.v1"
LEGACY = b"foxglove.websocket.v1"
_PROTOCOL = re.compile(rb"^(sec-websocket-protocol:[ \t]*)(.*?)\r$", re.I | re.M)
MAX_HEADER_BYTES = 64 * 1024


def _read_header(sock: socket.socket) -> tuple[bytes, bytes]:
    """The HTTP header up to its blank line, and what came after it in the same reads."""
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = sock.recv(4096)
        if not chunk or len(buf) > MAX_HEADER_BYTES:
            raise ConnectionError("the handshake ended early or was too long")
        buf += chunk
    head, _, rest = buf.partition(b"\r\n\r\n")
    return head + b"\r\n\r\n", rest


def _renamed(header: bytes, old: bytes, new: bytes) -> tuple[bytes, bool]:
    """The header with the subprotocol `old` renamed `new` where it is offered (and `new` is not)."""
    hit = False

    def swap(m: re.Match) -> bytes:
        nonlocal hit
        names = [n.strip() for n in m.group(2).split(b",")]
        if old in names and new not in names:
            hit = True
            names = [new if n == old else n for n in names]
        return m.group(1) + b", ".join(names) + b"\r"

    return _PROTOCOL.sub(swap, header), hit


def _pump(src: socket.socket, dst: socket.socket) -> None:
    try:
        while True:
            data = src.recv(65536)
            if not data:
                break
            dst.sendall(data)
    except OSError:
        pass
    finally:
        for s in (dst, src):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class SubprotocolProxy:
    """Listens on host:port and forwards each connection to the SDK's server at host:upstream_port."""

    def __init__(self, host: str, port: int, upstream_port: int) -> None:
        self.upstream = (host, upstream_port)
        self.sock = socket.create_server((host, port))
        self.port = self.sock.getsockname()[1]
        self._stop = False
        self._thread = threading.Thread(target=self._accept, name="streamest-foxglove-proxy", daemon=True)
        self._thread.start()

    def _accept(self) -> None:
        while not self._stop:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        try:
            head, rest = _read_header(client)
            head, legacy = _renamed(head, LEGACY, SDK)
            up = socket.create_connection(self.upstream, timeout=10)
            up.settimeout(None)
            up.sendall(head + rest)
            answer, more = _read_header(up)
            if legacy:
                answer, _ = _renamed(answer, SDK, LEGACY)
            client.sendall(answer + more)
        except (OSError, ConnectionError):
            client.close()
            return
        threading.Thread(target=_pump, args=(up, client), daemon=True).start()
        _pump(client, up)

    def close(self) -> None:
        """Stop accepting (open connections end with the SDK's server)."""
        self._stop = True
        try:
            self.sock.close()
        except OSError:
            pass
