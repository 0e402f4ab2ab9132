"""The test-harness link's client: drive a vehicle like PX4 does, from any Python process.

    with HarnessClient("udp:127.0.0.1:14600") as link:
        obs = link.start()                      # the first sensors (the server paces until we answer)
        while obs.time_us < 10_000_000:
            obs = link.step([0.7] * 4)          # controls for this step → sensors of the next
        obs.sensor.zacc, obs.truth.alt          # HIL_SENSOR and HIL_STATE_QUATERNION as pymavlink gives them

The same lockstep rules as PX4: one HIL_ACTUATOR_CONTROLS per HIL_SENSOR, time_usec = the sensor
time it answers, mode bit 128 = armed (disarmed, the motors spin down whatever the controls say).
"""

from __future__ import annotations

import socket
import time
from dataclasses import dataclass, field
from types import TracebackType

from pymavlink.dialects.v20 import common as mavlink

from sitl.link.lockstep import ARMED
from sitl.link.mavlink import Decoder, Encoder
from sitl.link.transport import Peer, PeerGoneError, TcpPeer, UdpPeer, parse_endpoint

HARNESS_SYSTEM = 250
HARNESS_COMPONENT = 190  # MAV_COMP_ID_MISSIONPLANNER: a ground-side client


@dataclass
class Observation:
    """What arrived up to and including one HIL_SENSOR."""

    time_us: int
    sensor: mavlink.MAVLink_hil_sensor_message
    truth: mavlink.MAVLink_hil_state_quaternion_message | None = None
    gps: mavlink.MAVLink_hil_gps_message | None = None
    others: list[mavlink.MAVLink_message] = field(default_factory=list)


class HarnessClient:
    """One harness connection (UDP or TCP) to one simulated vehicle."""

    def __init__(self, url: str, timeout_s: float = 10.0) -> None:
        scheme, host, port = parse_endpoint(url)
        self.timeout_s = timeout_s
        self.peer: Peer
        if scheme == "tcp":
            sock = socket.create_connection((host, port), timeout=timeout_s)
            self.peer = TcpPeer(sock, f"tcp:{host}:{port}")
        else:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.bind(("127.0.0.1", 0))
            self.peer = UdpPeer(sock, f"udp:{host}:{port}", remote=(host, port))
        self.decoder = Decoder()
        self.encoder = Encoder(HARNESS_SYSTEM, HARNESS_COMPONENT)
        self.last: Observation | None = None
        self._truth: mavlink.MAVLink_hil_state_quaternion_message | None = None
        self._gps: mavlink.MAVLink_hil_gps_message | None = None
        self._pending: list[mavlink.MAVLink_message] = []

    def __enter__(self) -> HarnessClient:
        return self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        self.peer.close()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.peer.send(self.encoder.pack(msg))

    def start(self) -> Observation:
        """Say hello (a HEARTBEAT) and return the first sensors."""
        self.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        return self.receive()

    def request_truth(self, interval_us: int) -> None:
        """Ask for HIL_STATE_QUATERNION every `interval_us` of sim time (−1 stops it), as PX4 does."""
        self.send(
            mavlink.MAVLink_command_long_message(
                1,
                0,
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                0,
                mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
                interval_us,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def step(self, controls: list[float] | tuple[float, ...], armed: bool = True) -> Observation:
        """Answer the last HIL_SENSOR with these controls; return the next observation."""
        if self.last is None:
            raise RuntimeError("call start() first: the controls answer a HIL_SENSOR")
        values = [float(c) for c in controls][:16]
        values += [0.0] * (16 - len(values))
        mode = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (ARMED if armed else 0)
        self.send(mavlink.MAVLink_hil_actuator_controls_message(self.last.time_us, values, mode, 1))
        return self.receive()

    def receive(self) -> Observation:
        """Messages until the next HIL_SENSOR with id 0."""
        deadline = time.monotonic() + self.timeout_s
        while True:
            while self._pending:
                msg = self._pending.pop(0)
                name = msg.get_type()
                if name == "HIL_STATE_QUATERNION":
                    self._truth = msg
                elif name == "HIL_GPS":
                    self._gps = msg
                elif name == "HIL_SENSOR" and msg.id == 0:
                    self.last = Observation(msg.time_usec, msg, self._truth, self._gps)
                    self._gps = None
                    return self.last
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no HIL_SENSOR from {self.peer.label} within {self.timeout_s} s")
            try:
                data = self.peer.recv(remaining)
            except PeerGoneError as e:
                raise ConnectionError(str(e)) from None
            self._pending.extend(self.decoder.feed(data))
