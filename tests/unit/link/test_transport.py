"""The TCP peer on its non-blocking socket: whole frames out whatever the socket buffer takes at
once, a bounded wait for a reader that stopped reading, and recv's timeout and end of stream."""

from __future__ import annotations

import socket
import threading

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
