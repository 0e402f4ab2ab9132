"""PING, TIMESYNC, MAVFTP NAK bytes, STATUSTEXT (events, chunks), GCS heartbeats, offboard
setpoints (type_mask, NaN, frames), and garbage fields refused and counted."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from gcs_bench import HOME, Bench, wire
from pymavlink.dialects.v20 import development as mavlink

from sitl.control.interface import Event, Severity
from sitl.link.gcs.services import StatusText

M = mavlink
NAN = float("nan")
IGNORE_POS = 0b111
IGNORE_VEL = 0b111000
IGNORE_ACC = 0b111000000
IGNORE_YAW, IGNORE_YAW_RATE = 1024, 2048


def test_ping_request_answered_reply_ignored() -> None:
    b = Bench()
    (reply,) = b.send(M.MAVLink_ping_message(123456, 7, 0, 0))
    assert reply.get_type() == "PING" and (reply.time_usec, reply.seq) == (123456, 7)
    assert (reply.target_system, reply.target_component) == (255, 190)
    assert b.send(M.MAVLink_ping_message(123456, 7, 1, 1)) == []  # a reply to our ping


def test_timesync_request_answered_with_our_time_in_ns() -> None:
    b = Bench()
    b.t = 2_500_000
    (reply,) = b.send(M.MAVLink_timesync_message(0, 987654321))
    assert reply.tc1 == 2_500_000_000 and reply.ts1 == 987654321
    assert b.send(M.MAVLink_timesync_message(5, 987654321)) == []


def _ftp(seq: int, session: int, opcode: int, data: bytes = b"", target: tuple[int, int] = (1, 1)):
    header = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, 0)
    payload = (header + data).ljust(251, b"\x00")
    return M.MAVLink_file_transfer_protocol_message(0, target[0], target[1], list(payload))


def test_ftp_open_gets_a_file_not_found_nak_with_the_exact_layout() -> None:
    b = Bench()
    (reply,) = b.send(_ftp(41, 3, 4, b"@PARAM/param.pck?withdefaults=1"))  # OpenFileRO, as MAVProxy does
    assert reply.get_type() == "FILE_TRANSFER_PROTOCOL"
    assert (reply.target_network, reply.target_system, reply.target_component) == (0, 255, 190)
    payload = bytes(reply.payload)
    seq, session, opcode, size, req_opcode, burst, _pad, offset = struct.unpack_from("<HBBBBBBI", payload)
    assert (seq, session, opcode, size, req_opcode, burst, offset) == (42, 3, 129, 1, 4, 0, 0)
    assert payload[12] == 10  # FileNotFound
    assert payload[13:] == b"\x00" * (251 - 13)


def test_ftp_other_opcodes() -> None:
    b = Bench()
    (reset,) = b.send(_ftp(65535, 0, 2))  # ResetSessions: ACK, seq wraps
    payload = bytes(reset.payload)
    assert struct.unpack_from("<HBB", payload) == (0, 0, 128)
    (read,) = b.send(_ftp(5, 1, 5))  # ReadFile without a session
    assert bytes(read.payload)[3] == 129 and bytes(read.payload)[12] == 4  # InvalidSession
    (odd,) = b.send(_ftp(5, 1, 99))
    assert bytes(odd.payload)[12] == 7  # UnknownCommand
    assert b.send(_ftp(5, 1, 4, target=(9, 1))) == []


def test_statustext_chunks_long_texts() -> None:
    st = StatusText()
    (one,) = st.messages("x" * 50, Severity.INFO)
    assert one.id == 0 and one.chunk_seq == 0
    chunks = st.messages("Arming denied: " + "y" * 90, Severity.WARNING)
    assert len(chunks) == 3 and {c.id for c in chunks} == {1} and [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert "".join(c.text for c in chunks) == "Arming denied: " + "y" * 90
    exact = st.messages("z" * 100, Severity.INFO)
    assert [len(c.text) for c in exact] == [50, 50, 0], "a text of a multiple of 50 ends with an empty chunk"
    assert st.messages("tilt ≤ 30°", Severity.INFO)[0].text == "tilt <= 30deg"


def test_events_become_statustext_on_every_link_and_mode_changes_beat_at_once() -> None:
    b = Bench()
    b.v.add_link(2)
    b.tick()
    b.ap.events += [Event(b.t, "armed", "Armed by request"), Event(b.t, "text", "Low battery", Severity.CRITICAL)]
    out = b.tick()
    texts = [(link, m.text, m.severity) for link, m in out if m.get_type() == "STATUSTEXT"]
    assert sorted(texts) == [
        (0, "Armed by request", 6), (0, "Low battery", 2), (2, "Armed by request", 6), (2, "Low battery", 2),
    ]  # fmt: skip
    assert sorted(link for link, m in out if m.get_type() == "HEARTBEAT") == [0, 2]


def test_gcs_heartbeat_feeds_the_link_loss_timer_other_heartbeats_do_not() -> None:
    b = Bench()
    b.t = 1234
    b.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    b.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3), src=2, comp=1)
    assert b.ap.heartbeats == [1234]


def _local(mask: int, frame: int = M.MAV_FRAME_LOCAL_NED, **kw: float):
    v = {"x": 0.0, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0, "ax": 0.0, "ay": 0.0, "az": 0.0}
    v.update(kw)
    return M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, v["x"], v["y"], v["z"], v["vx"], v["vy"], v["vz"], v["ax"], v["ay"], v["az"],
        kw.get("yaw", 0.0), kw.get("yaw_rate", 0.0),
    )  # fmt: skip


def test_offboard_position_and_velocity_setpoints_honour_type_mask() -> None:
    b = Bench()
    b.send(_local(IGNORE_VEL | IGNORE_ACC | IGNORE_YAW_RATE, x=1.0, y=2.0, z=-3.0, yaw=0.5))
    sp, _ = b.ap.setpoints[-1]
    assert np.array_equal(sp.position, [1.0, 2.0, -3.0]) and sp.velocity is None and sp.acceleration is None
    assert sp.yaw == 0.5 and sp.yaw_rate is None
    b.send(_local(IGNORE_POS | IGNORE_ACC | IGNORE_YAW, vx=1.0, vy=0.0, vz=-0.5, yaw_rate=0.2))
    sp, _ = b.ap.setpoints[-1]
    assert sp.position is None and np.array_equal(sp.velocity, [1.0, 0.0, -0.5]) and sp.yaw is None
    assert sp.yaw_rate == pytest.approx(0.2)


def test_offboard_nan_is_unset_body_frame_is_rotated() -> None:
    b = Bench()
    b.tick(yaw=math.pi / 2)
    b.send(_local(IGNORE_ACC, x=NAN, y=NAN, z=NAN, vx=2.0, vy=0.0, vz=0.0, yaw=NAN, yaw_rate=NAN))
    sp, _ = b.ap.setpoints[-1]
    assert sp.position is None and sp.yaw is None and sp.yaw_rate is None
    b.send(_local(IGNORE_POS | IGNORE_ACC | IGNORE_YAW, M.MAV_FRAME_BODY_NED, vx=2.0, vy=0.0, vz=0.0))
    sp, _ = b.ap.setpoints[-1]
    assert sp.velocity == pytest.approx([0.0, 2.0, 0.0], abs=1e-9)  # forward while facing east


def test_offboard_global_int() -> None:
    b = Bench()
    msg = M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE,
        round(HOME.latitude_deg * 1e7) + 900, round(HOME.longitude_deg * 1e7), 12.0, 0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    b.send(msg)
    sp, _ = b.ap.setpoints[-1]
    assert sp.position[0] == pytest.approx(10.0, abs=0.1) and sp.position[2] == pytest.approx(-12.0)


def test_offboard_refusals_are_counted_not_raised() -> None:
    b = Bench()
    b.send(_local(IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE | 0b100, x=1.0, y=1.0))  # z masked only
    sp, _ = b.ap.setpoints[-1]
    assert np.array_equal(sp.position, [1.0, 1.0, NAN], equal_nan=True)  # per axis, as PX4 (z free)
    b.send(_local(IGNORE_POS | IGNORE_VEL | IGNORE_ACC | IGNORE_YAW | IGNORE_YAW_RATE))  # nothing
    b.send(_local(IGNORE_POS | IGNORE_VEL | IGNORE_ACC))  # yaw alone: nothing for PX4 either
    b.send(_local(IGNORE_VEL, M.MAV_FRAME_LOCAL_FRD))
    b.send(M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5))
    b.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    c = b.v.rejections.counts
    assert c["setpoint with nothing to control"] == 2
    assert c["setpoint frame unsupported"] == 1
    assert c["SET_ATTITUDE_TARGET unsupported by the autopilot"] == 1
    assert c["MANUAL_CONTROL unsupported by the autopilot"] == 1


def test_garbage_messages_never_raise_and_are_counted() -> None:
    """Random field values in every message type we handle: refused and counted, never raised."""
    b = Bench()
    b.tick()
    rng = np.random.default_rng(11)
    floats = [NAN, math.inf, -math.inf, 0.0, -1.0, 1e38, -1e38, 3.0]
    for _ in range(200):
        f = lambda: float(rng.choice(floats))  # noqa: E731
        i = lambda lo, hi: int(rng.integers(lo, hi))  # noqa: E731
        msgs = [
            M.MAVLink_mission_count_message(1, 1, i(0, 65535), i(0, 256)),
            M.MAVLink_mission_item_int_message(
                1, 1, i(0, 5), i(0, 40), i(0, 65535), i(0, 3), i(0, 2), f(), f(), f(), f(),
                i(-(2**31), 2**31), i(-(2**31), 2**31), f(), i(0, 3),
            ),
            M.MAVLink_mission_request_int_message(1, 1, i(0, 65535), i(0, 256)),
            M.MAVLink_param_set_message(1, 1, b"MPC_XY_CRUISE", f(), i(0, 11)),
            M.MAVLink_param_request_read_message(1, 1, b"X", i(-32768, 32767)),
            M.MAVLink_set_mode_message(1, i(0, 256), i(0, 2**32)),
            M.MAVLink_request_data_stream_message(1, 1, i(0, 256), i(0, 65535), i(0, 2)),
            _local(i(0, 4096), i(0, 25), x=f(), y=f(), z=f(), vx=f(), vy=f(), vz=f(), yaw=f()),
        ]  # fmt: skip
        for m in msgs:
            b.send(m)
        b.t += 100_000
        b.tick()
    assert b.v.rejections.total > 0
    assert b.v.heartbeat() is not None
    assert math.isfinite(b.ap.parameters.get("MPC_XY_CRUISE").value)


def test_messages_for_another_system_are_ignored_not_answered() -> None:
    b = Bench()
    for m in (
        M.MAVLink_param_request_list_message(2, 1),
        M.MAVLink_mission_request_list_message(2, 1, 0),
        M.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        M.MAVLink_ping_message(1, 1, 2, 0),
    ):
        assert b.v.handle(wire(m), 0, 0) == []
    assert not b.ap.calls and not b.v.rejections.total


def test_decoder_and_encoder_take_the_development_dialect() -> None:
    """GCS links decode AVAILABLE_MODES & co.: sitl.link.mavlink's additive `dialect` parameter."""
    from sitl.link.mavlink import Decoder, Encoder

    frame = Encoder(1, 1, dialect=M).pack(M.MAVLink_current_mode_message(1, 3 << 16, 3 << 16))
    assert [m.get_type() for m in Decoder(dialect=M).feed(frame)] == ["CURRENT_MODE"]
    common = Decoder()
    assert common.feed(frame) == [] and common.rejected["unknown message id"] == 1
