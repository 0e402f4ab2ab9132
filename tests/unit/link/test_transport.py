"""The TCP peer on its blocking socket with the kernel's timeouts: whole frames out whatever the
socket buffer takes at once, a bounded wait for a reader that stopped reading, and recv's timeout
(kept while it does not change, none for zero) and end of stream."""

from __future__ import annotations

import socket
import threading
import time

import pytest

from sitl.link import transport
from sitl.link.transport import PeerGoneError, TcpPeer


def connected_pair() -> tuple[TcpPeer, socket.socket]:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen(1)
        client = socket.create_connection(listener.getsockname())
        conn, _ = listener.accept()
    return TcpPeer(conn, "tcp test peer"), client


def test_a_send_larger_than_the_socket_buffer_arrives_whole() -> None:
    peer, client = connected_pair()
    data = bytes(range(256)) * 40_000  # 10 MB: many times what loopback's buffers take at once
    got = bytearray()

    def read() -> None:
        while len(got) < len(data):
            chunk = client.recv(1 << 16)
            if not chunk:
                return
            got.extend(chunk)

    reader = threading.Thread(target=read)
    reader.start()
    peer.send(data)
    reader.join(30)
    assert bytes(got) == data
    peer.close()
    client.close()


def test_a_reader_that_stopped_reading_ends_the_send_after_the_timeout(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "SEND_TIMEOUT_S", 0.3)
    peer, client = connected_pair()
    with pytest.raises(PeerGoneError, match="send failed"):
        peer.send(b"x" * (64 << 20))  # nobody reads: the buffers fill, the wait is bounded
    peer.close()
    client.close()


def test_recv_waits_at_most_its_timeout_and_tells_a_closed_peer() -> None:
    peer, client = connected_pair()
    assert peer.recv(0.05) == b""
    assert peer.recv(0.0) == b""
    client.sendall(b"frame")
    assert peer.recv(5.0) == b"frame"
    client.close()
    with pytest.raises(PeerGoneError, match="closed by the peer"):
        peer.recv(5.0)
    peer.close()


def test_a_changed_timeout_holds_and_zero_never_waits() -> None:
    """After a read under a 30 s timeout (the kernel's, kept while it does not change), a 0.2 s read
    waits 0.2 s, not 30, and a zero-timeout read returns at once (SO_RCVTIMEO 0 means forever)."""
    peer, client = connected_pair()
    client.sendall(b"a")
    assert peer.recv(30.0) == b"a"  # there already: no wait, and the socket's timeout is now 30 s
    started = time.monotonic()
    assert peer.recv(0.2) == b""
    assert 0.15 <= time.monotonic() - started < 10.0  # the kernel counts in clock ticks (HZ): a tick early at most
    client.sendall(b"b")
    assert peer.recv(30.0) == b"b"
    started = time.monotonic()
    assert peer.recv(0.0) == b""
    assert time.monotonic() - started < 10.0
    peer.close()
    client.close()
