"""Shared by the real-client tests: a standalone vehicle on a free loopback port, run on a thread."""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np

from sitl.standalone import Standalone, StandaloneConfig

HOME_TOLERANCE_M = 1.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def standalone(
    vehicles: tuple[str, ...] = ("iris",), *, speed: float | None = 4.0, links: tuple[str, ...] | None = None, **kw
) -> Iterator[tuple[Standalone, int]]:
    """A running standalone vehicle sending to a fresh loopback port (the client listens there)."""
    port = free_udp_port()
    config = StandaloneConfig(links=links or (f"udpout:127.0.0.1:{port}",), speed=speed, **kw)
    vehicle = Standalone(vehicles, config=config)
    vehicle.start()
    try:
        yield vehicle, port
    finally:
        vehicle.stop()
        vehicle.close()


def altitude(vehicle: Standalone, index: int = 0) -> float:
    """Truth height above home, m."""
    return -float(vehicle.pilots[index].world.state.position[0, 2])


def truth_ned(vehicle: Standalone, index: int = 0) -> np.ndarray:
    return np.array(vehicle.pilots[index].world.state.position[0], dtype=float)


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.05) -> None:
    """Wait (wall time) until `predicate()`; fail with `what` on timeout."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


def horizontal_distance(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(float(a[0] - b[0]), float(a[1] - b[1]))


def mavlink2_gcs(port: int, system: int = 255, component: int = 190):
    """A pymavlink ground station on udpin 127.0.0.1:`port` that speaks MAVLink 2 (development
    dialect). mavutil picks MAVLink 1 unless MAVLINK20 is in the environment, and MAVLink 1 drops
    extension fields (mission_type…), so the encoder is replaced rather than the process environment."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import development

    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=system, source_component=component, dialect="development"
    )
    conn.mav = development.MAVLink(conn, srcSystem=system, srcComponent=component)
    conn.mav.WIRE_PROTOCOL_VERSION = "2.0"
    conn.WIRE_PROTOCOL_VERSION = "2.0"  # else mavutil swaps in a fresh encoder on the first v2 frame
    return conn
