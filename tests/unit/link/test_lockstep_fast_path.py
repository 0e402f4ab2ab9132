"""The lockstep loop's compiled paths change nothing a peer or the world can see.

`VehicleServer` takes the usual read (one whole HIL_ACTUATOR_CONTROLS frame) with one compiled
call (`sitl.link.wire.take_hil_actuator_controls`) and packs HIL_STATE_QUATERNION + HIL_SENSOR
with another (`HilEncoder.truth_and_sensor`). The reference is the general path — the hardened
splitter, `_handle`, and the frames packed one by one — forced here by replacing both fast calls.
A scripted PX4 answers every HIL_SENSOR at once, now and then with a reply from the future,
non-finite controls, a signed or MAVLink 1 frame, garbage, a SET_MESSAGE_INTERVAL or two frames
in one read, so every branch runs: the bytes sent, the world's state bits, the counts of what
was sent, received and refused must all be the same.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import pytest
from px4_double import actuator_controls, frame
from pymavlink.dialects.v20 import common as mavlink

from sitl.link import wire
from sitl.link.hil import HilEncoder
from sitl.link.lockstep import LockstepConfig, VehicleServer
from sitl.link.signing import key_from_passphrase, sign_outgoing
from sitl.world import World

STEPS = 600


class ScriptedPx4:
    """Answers each HIL_SENSOR at once with controls for its time (rarely something else too)."""

    label = "scripted px4"

    def __init__(self, stop: threading.Event, seed: int) -> None:
        self.stop = stop
        self.rng = np.random.default_rng(seed)
        self.parser = mavlink.MAVLink(None)
        self.signer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        sign_outgoing(self.signer, key_from_passphrase("px4"), 1)
        self.signer.signing.timestamp = 1
        self.sent: list[bytes] = []
        self.replies: list[bytes] = []  # one per read

    def send(self, data: bytes) -> None:
        self.sent.append(data)
        sensors = [m.time_usec for m in self.parser.parse_buffer(data) or [] if m.get_type() == "HIL_SENSOR"]
        if len(self.sent) >= STEPS:
            self.stop.set()
        if not sensors:
            return
        rng, t = self.rng, sensors[-1]
        controls = rng.uniform(0.4, 0.8, 4).tolist()
        r = rng.random()
        if r < 0.04:
            controls[int(rng.integers(4))] = float("nan")
        armed = len(self.sent) > 20
        msg = actuator_controls(t + 4000 if 0.04 <= r < 0.08 else t, controls, armed=armed)
        reply = frame(msg, seq=len(self.sent) % 256)
        if 0.08 <= r < 0.11:
            reply = bytes(msg.pack(self.signer))
        elif 0.11 <= r < 0.14:
            reply = bytes(msg.pack(mavlink.MAVLink(None), force_mavlink1=True))
        elif 0.14 <= r < 0.17:
            reply = rng.bytes(int(rng.integers(1, 20))) + reply
        elif 0.17 <= r < 0.2:
            interval = mavlink.MAVLink_command_long_message(
                1, 0, 511, 0, 115, float(rng.choice([4000, 8000])), 0, 0, 0, 0, 0
            )
            reply += frame(interval)
        elif 0.2 <= r < 0.22:
            reply += frame(actuator_controls(t, controls))  # two controls in one read
        self.replies.append(reply)
        if r < 0.08:  # refused: good controls follow in the next read, as PX4's next cycle would send
            self.replies.append(frame(actuator_controls(t, [0.6] * 4, armed=armed)))

    def recv(self, timeout: float) -> bytes:
        return self.replies.pop(0) if self.replies else b""

    def close(self) -> None:
        pass


def run(seed: int, fast: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[VehicleServer, ScriptedPx4]:
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(wire, "take_hil_actuator_controls", lambda *a: (wire.NOT_ONE_FRAME, 0, 0))

            def one_by_one(self: HilEncoder, link: Any, truth: Any, gravity: float, truth_due: bool) -> bytes:
                return self._one_by_one(link, truth, gravity, truth_due)

            m.setattr(HilEncoder, "truth_and_sensor", one_by_one)
        world = World("iris", seed=seed)
        world.reset(position=[0.0, 0.0, -10.0], rotor_speed=world.vehicle.hover_speeds())
        server = VehicleServer(world, LockstepConfig(speed=None, truth_interval_us=8000, on_reconnect="keep"), "v0")
        stop = threading.Event()
        peer = ScriptedPx4(stop, seed)
        server.serve(peer, stop)
    return server, peer


@pytest.mark.parametrize("seed", [0, 1])
def test_the_compiled_paths_are_the_general_ones(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    fast, fast_peer = run(seed, True, monkeypatch)
    slow, slow_peer = run(seed, False, monkeypatch)
    assert fast_peer.sent == slow_peer.sent
    assert fast.world.state.array.tobytes() == slow.world.state.array.tobytes()
    assert fast.world.time_us == slow.world.time_us
    assert fast.stats.sent == slow.stats.sent and fast.stats.received == slow.stats.received
    assert fast.rejections.counts == slow.rejections.counts
    assert (fast.last_sent.name, fast.last_received.name) == (slow.last_sent.name, slow.last_received.name)
    # every branch ran: refusals of both kinds, the splitter's, truth at two rates, an armed flight
    refused = fast.rejections.counts
    assert refused["HIL_ACTUATOR_CONTROLS from the future"] and refused["non-finite HIL_ACTUATOR_CONTROLS"]
    assert refused["garbage bytes"] and fast.stats.received["COMMAND_LONG"]
    assert fast.stats.sent["HIL_STATE_QUATERNION"] and fast.armed
