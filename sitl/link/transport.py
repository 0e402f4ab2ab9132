"""Byte transports for the links: a connected TCP peer and a UDP peer, behind one small interface.

`send` always writes whole frames (pymavlink's own TCP writer ignores short writes and loses
frames under load); `recv` waits at most `timeout` seconds and returns b"" on timeout, raising
`PeerGoneError` when the other side has closed or vanished.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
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

    The socket blocks, with the kernel's own timeouts (SO_RCVTIMEO, SO_SNDTIMEO): a lockstep step
    is then one `recv` and one `send` system call, where a non-blocking socket needs a `poll`
    before its `recv` (Python's own socket timeouts poll too). The receive timeout is set again
    only when a caller asks for a different one; a zero timeout reads without waiting."""

    def __init__(self, sock: socket.socket, label: str) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(True)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, _timeval(SEND_TIMEOUT_S))
        self.sock = sock
        self.label = label
        self._timeout: float | None = None  # SO_RCVTIMEO as last set (None: not yet)

    def send(self, data: bytes) -> None:
        """All of `data`, or PeerGoneError when the peer takes none of it for SEND_TIMEOUT_S."""
        try:
            self.sock.sendall(data)
        except BlockingIOError:  # SO_SNDTIMEO: a reader that stopped reading
            raise PeerGoneError(f"{self.label}: send failed (timed out)") from None
        except OSError as e:
            raise PeerGoneError(f"{self.label}: send failed ({e})") from None

    def recv(self, timeout: float) -> bytes:
        flags = 0
        if timeout > 0:
            if timeout != self._timeout:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _timeval(timeout))
                self._timeout = timeout
        else:
            flags = socket.MSG_DONTWAIT
        try:
            data = self.sock.recv(65536, flags)
        except BlockingIOError:  # nothing within the timeout
            return b""
        except OSError as e:
            raise PeerGoneError(f"{self.label}: receive failed ({e})") from None
        if not data:
            raise PeerGoneError(f"{self.label}: closed by the peer")
        return data

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.close()


def _timeval(seconds: float) -> bytes:
    """A `struct timeval` for SO_RCVTIMEO / SO_SNDTIMEO (whole µs, at least 1: 0 would mean never)."""
    whole = max(1, math.ceil(seconds * 1e6))
    return struct.pack("@ll", whole // 1_000_000, whole % 1_000_000)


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
