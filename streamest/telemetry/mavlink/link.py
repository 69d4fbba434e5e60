"""Link transports (pymavlink's mavutil: udpin:, udpout:, tcp:, tcpin:, serial) and MAVLink 2 signing.

Only mavutil's transport is used; packets are parsed by the generated MSS dialect's own parser with
robust parsing on, so CRC-bad, truncated, forged and unknown packets come back as counted
BAD_DATA/UNKNOWN instead of exceptions. A UDP datagram holds whole packets: what is left of one
after parsing is a truncated packet, dropped and counted, so it cannot swallow the next datagram's
good packets.
"""

from __future__ import annotations

import hashlib
import os
import errno
import select
import socket
import time
from functools import lru_cache
from pathlib import Path

from . import dialect

os.environ.setdefault("MAVLINK20", "1")  # before mavutil is imported: its wire protocol comes from here

SIGNING_EPOCH_S = 1420070400  # 2015-01-01 UTC: MAVLink 2 signing timestamps count 10 us from here
SCHEMES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "serial:")


def signing_timestamp() -> int:
    """The current MAVLink 2 signing timestamp (10 us units since 2015-01-01)."""
    return int((time.time() - SIGNING_EPOCH_S) * 1e5)


def load_signing_key(path: str | Path) -> bytes:
    """A 32-byte signing key from a file: 32 raw bytes, 64 hex digits, or a passphrase (its sha256, as MAVProxy does)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise FileNotFoundError(f"{p}: cannot read the signing key ({exc.strerror})") from None
    text = data.strip()
    if len(data) == 32 and not all(32 <= c < 127 for c in data):
        return data
    try:
        s = text.decode()
    except UnicodeDecodeError:
        raise ValueError(f"{p}: a signing key file holds 32 raw bytes, 64 hex digits or a passphrase") from None
    if len(s) == 64 and all(c in "0123456789abcdefABCDEF" for c in s):
        return bytes.fromhex(s)
    if not s:
        raise ValueError(f"{p}: the signing key file is empty")
    return hashlib.sha256(s.encode()).digest()


@lru_cache(maxsize=1)
def _parser_class() -> type:
    mod = dialect.module()

    class Parser(mod.MAVLink):
        """The generated parser, with the signature checked before the replay timestamp is taken.

        pymavlink records a stream's timestamp before comparing the signature, so one forged
        packet with a late timestamp would make every genuine packet after it look replayed.
        """

        def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:
            h = hashlib.sha256(self.signing.secret_key)
            h.update(msgbuf[:-6])
            if h.digest()[:6] != bytes(msgbuf[-6:]):
                return False
            return super().check_signature(msgbuf, srcSystem, srcComponent)

    return Parser


def parser(src_system: int = 1, src_component: int = 1, key: bytes | None = None, sign_outgoing: bool = False):
    """A MAVLink 2 parser/packer of the MSS dialect; with a key it checks (and optionally adds) signatures."""
    mav = _parser_class()(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = sign_outgoing
        mav.signing.timestamp = signing_timestamp()
        mav.signing.link_id = 0
    return mav


LISTENING = ("udpin:", "udp:", "tcpin:")  # mavutil's schemes that bind a local port and wait


def check_port(port: int, what: str = "port") -> int:
    """A TCP/UDP port number in 0-65535 (0: any free port), or a one-line ValueError."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ValueError(f"{what} {port}: out of range (0-65535; 0 picks a free port)")
    return port


def check_link(address: str, *, sending: bool = False) -> str:
    """Refuse a malformed link, a port out of range, a host that does not resolve and (sending) a listening scheme."""
    if not address.startswith(SCHEMES):
        raise ValueError(f"link {address!r}: expected one of {', '.join(s + 'HOST:PORT' for s in SCHEMES[:5])} "
                         "or serial:DEVICE")
    if address.startswith("serial:"):
        return address
    scheme, rest = address.split(":", 1)
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"link {address!r}: expected {scheme}:HOST:PORT with a numeric port")
    p = int(port)
    if not 0 <= p <= 65535 or (sending and p == 0):
        raise ValueError(f"link {address!r}: port {p} out of range (1-65535)")
    if sending and address.startswith(LISTENING):
        raise ValueError(f"link {address!r}: {scheme}: listens for packets; to send, give udpout:HOST:PORT or "
                         "tcp:HOST:PORT")
    try:
        socket.getaddrinfo(host or None, p)
    except (socket.gaierror, UnicodeError) as exc:
        raise ValueError(f"link {address!r}: host {host!r} does not resolve ({getattr(exc, 'strerror', exc)})") from None
    return address


def _refuse_held_port(address: str) -> None:
    """Refuse a UDP port another process listens on: pymavlink binds with SO_REUSEADDR, so a second
    listener would be bound beside the first and take its datagrams; a bind without it fails instead."""
    host, _, port = address.split(":", 1)[1].rpartition(":")
    if int(port) == 0:
        return
    probe = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", int(port)))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise ValueError(f"link {address!r}: UDP port {port} is already in use (another monitor listens on it?); "
                             "stop it or give another port") from None
        raise
    finally:
        probe.close()


class Link:
    """One end of a link: raw bytes in and out over a mavutil transport."""

    def __init__(self, address: str, *, receive_buffer_bytes: int = 32 << 20) -> None:
        check_link(address)
        from pymavlink import mavutil

        self.address = address
        dev = address[len("serial:"):] if address.startswith("serial:") else address
        if address.startswith(("udpin:", "udp:")):
            _refuse_held_port(address)
        try:
            self.conn = mavutil.mavlink_connection(dev, autoreconnect=True, source_system=255)
        except (OSError, ValueError) as exc:
            raise ValueError(f"link {address!r}: {exc}") from None
        self.datagrams = address.startswith(("udpin:", "udpout:", "udp:"))
        sock = getattr(self.conn, "port", None)
        self.receive_buffer_bytes = 0
        if isinstance(sock, socket.socket) and self.datagrams:
            try:  # 32 MB: about a second of datagrams at 2000x real time (8 MB lost 5 % at 1000x)
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
                if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) < receive_buffer_bytes:
                    # capped by net.core.rmem_max: as root, Linux's SO_RCVBUFFORCE (33) goes past it
                    sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), receive_buffer_bytes)
            except OSError:
                pass
            self.receive_buffer_bytes = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.bytes_in = 0
        self.disconnects = 0  # TCP peers that closed (a new one is accepted)

    def fileno(self) -> int:
        """The descriptor to wait on."""
        sock = getattr(self.conn, "port", None)
        return sock.fileno() if isinstance(sock, socket.socket) else self.conn.fd

    def wait(self, timeout_s: float) -> bool:
        """Wait until bytes are ready or timeout_s passes; True if ready."""
        try:
            r, _, _ = select.select([self.fileno()], [], [], max(timeout_s, 0.0))
        except (OSError, ValueError):  # a TCP link being re-established
            time.sleep(min(timeout_s, 0.05))
            return False
        return bool(r)

    def read(self, limit: int = 4096) -> list[bytes]:
        """What is waiting (each UDP datagram its own item), without blocking; at most `limit` reads."""
        out = []
        for _ in range(limit):
            try:
                data = self.conn.recv(65536)
            except (OSError, ConnectionError):
                break
            if isinstance(data, bytes) and not data and self.address.startswith("tcpin:") and self.conn.port is not None:
                # the peer closed: listen for the next connection (mavutil would read EOF forever)
                self.conn.port.close()
                self.conn.port = None
                self.conn.fd = self.conn.listen.fileno()
                self.disconnects += 1
                break
            if not data:
                break
            data = bytes(data, "latin-1") if isinstance(data, str) else bytes(data)
            self.bytes_in += len(data)
            out.append(data)
        return out

    def write(self, data: bytes) -> None:
        """Send bytes (a datagram on UDP)."""
        self.conn.write(data)

    def close(self) -> None:
        """Close the transport."""
        try:
            self.conn.close()
        except OSError:
            pass


def reset(mav) -> int:
    """Drop a partial packet left in the parser (a stream that broke off); 1 if there was one."""
    left = int(mav.buf_len() > 0)
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = 8  # HEADER_LEN_V1 + 2: the parser's initial expectation
    return left


def parse(mav, data: bytes, datagram: bool) -> tuple[list, int]:
    """Parse bytes into messages; (messages, truncated leftovers dropped) — on datagram links the
    parser starts each datagram afresh."""
    msgs = mav.parse_buffer(data) or []
    return msgs, reset(mav) if datagram else 0
