"""Byte transports for the links: a connected TCP peer and a UDP peer, behind one small interface.

`send` always writes whole frames (pymavlink's own TCP writer ignores short writes and loses
frames under load); `recv` waits at most `timeout` seconds and returns b"" on timeout, raising
`PeerGoneError` when the other side has closed or vanished.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import time
from typing import Protocol

from sitl.address import LOCALHOST, host_port

SEND_TIMEOUT_S = 5.0  # a frame not taken by then: the peer is gone (or hung)


class PeerGoneError(ConnectionError):
    """The other side closed the connection or can no longer be reached."""


class Peer(Protocol):
    label: str

    def send(self, data: bytes) -> None: ...

    def recv(self, timeout: float) -> bytes: ...

    def close(self) -> None: ...


class TcpPeer:
    """An accepted (or connected) TCP stream.

    The socket stays non-blocking and every wait is a `poll` with its own timeout: a socket
    timeout would cost an ioctl per change (send's 5 s, recv's own) and a poll before every send.
    Per lockstep step that is one send, one poll and one recv."""

    def __init__(self, sock: socket.socket, label: str) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.sock = sock
        self.label = label
        self._readable = select.poll()
        self._readable.register(sock, select.POLLIN)

    def send(self, data: bytes) -> None:
        try:
            sent = self.sock.send(data)
        except BlockingIOError:
            sent = 0
        except OSError as e:
            raise PeerGoneError(f"{self.label}: send failed ({e})") from None
        if sent < len(data):
            self._send_rest(memoryview(data)[sent:])

    def _send_rest(self, rest: memoryview) -> None:
        """The rest of a frame the socket's buffer did not take at once, within SEND_TIMEOUT_S."""
        deadline = time.monotonic() + SEND_TIMEOUT_S
        writable = select.poll()
        writable.register(self.sock, select.POLLOUT)
        while rest:
            left = deadline - time.monotonic()
            if left <= 0 or not writable.poll(math.ceil(left * 1000)):
                raise PeerGoneError(f"{self.label}: send failed (timed out)")
            try:
                rest = rest[self.sock.send(rest) :]
            except BlockingIOError:
                continue
            except OSError as e:
                raise PeerGoneError(f"{self.label}: send failed ({e})") from None

    def recv(self, timeout: float) -> bytes:
        if not self._readable.poll(math.ceil(max(0.0, timeout) * 1000)):
            return b""
        try:
            data = self.sock.recv(65536)
        except BlockingIOError:
            return b""
        except OSError as e:
            raise PeerGoneError(f"{self.label}: receive failed ({e})") from None
        if not data:
            raise PeerGoneError(f"{self.label}: closed by the peer")
        return data

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


class UdpPeer:
    """A UDP socket bound locally; the peer is whoever sent the last datagram (as MAVLink does)."""

    def __init__(self, sock: socket.socket, label: str, remote: tuple[str, int] | None = None) -> None:
        self.sock = sock
        self.label = label
        self.remote = remote
        self._timeout: float | None = -1.0

    def send(self, data: bytes) -> None:
        if self.remote is None:
            return  # nobody to talk to yet
        try:
            self.sock.sendto(data, self.remote)
        except OSError as e:
            raise PeerGoneError(f"{self.label}: send failed ({e})") from None

    def recv(self, timeout: float) -> bytes:
        if timeout != self._timeout:
            self.sock.settimeout(timeout)
            self._timeout = timeout
        try:
            data, address = self.sock.recvfrom(65536)
        except (TimeoutError, BlockingIOError):
            return b""
        except ConnectionRefusedError:  # ICMP port unreachable from an earlier send
            return b""
        except OSError as e:
            raise PeerGoneError(f"{self.label}: receive failed ({e})") from None
        self.remote = address
        return data

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


def parse_endpoint(text: str, default_host: str = LOCALHOST) -> tuple[str, str, int]:
    """'udp:HOST:PORT', 'tcp:HOST:PORT' or 'tcp:PORT' → (scheme, host, port); ValueError if malformed."""
    scheme, sep, address = text.partition(":")
    if scheme not in ("udp", "tcp") or not sep:
        raise ValueError(f"expected udp:HOST:PORT or tcp:HOST:PORT, got {text!r}")
    try:
        host, port = host_port(address, default_host)
    except ValueError as e:
        raise ValueError(f"{e} in {text!r}") from None
    return scheme, host, port
