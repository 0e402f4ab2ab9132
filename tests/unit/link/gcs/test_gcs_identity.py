"""Identity: HEARTBEAT in PX4 and ArduPilot style, mode encodings both ways, Standard Modes."""

from __future__ import annotations

import pytest
from gcs_bench import Bench, of_type
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from sitl.control.interface import Mode
from sitl.link.gcs.identity import ModeCodec, vehicle_type

M = mavlink
ALL_MODES = list(Mode)


def _heartbeat(b: Bench):
    beats = [m for _, m in b.tick() if m.get_type() == "HEARTBEAT"]
    assert len(beats) == 1
    return beats[0]


@pytest.mark.parametrize(
    ("style", "autopilot"), [("px4", M.MAV_AUTOPILOT_PX4), ("ardupilot", M.MAV_AUTOPILOT_ARDUPILOTMEGA)]
)
def test_heartbeat_identity(style: str, autopilot: int) -> None:
    b = Bench(style)
    hb = _heartbeat(b)
    assert hb.get_srcComponent() == 1
    assert hb.autopilot == autopilot and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    b.ap.armed = True
    hb = [m for _, m in b.run(1.0) if m.get_type() == "HEARTBEAT"][-1]
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE


def test_vehicle_type_by_rotor_count() -> None:
    assert vehicle_type(4) == M.MAV_TYPE_QUADROTOR
    assert vehicle_type(6) == M.MAV_TYPE_HEXAROTOR
    assert vehicle_type(8) == M.MAV_TYPE_OCTOROTOR
    assert Bench(rotor_count=6).v.heartbeat().type == M.MAV_TYPE_HEXAROTOR


def test_px4_custom_mode_encoding_matches_px4_and_pymavlink() -> None:
    """px4_custom_mode.h: main << 16 | sub << 24; pymavlink's own decoder names them."""
    c = ModeCodec("px4")
    assert c.custom_mode(Mode.POSITION) == 3 << 16
    assert c.custom_mode(Mode.HOLD) == 4 << 16 | 3 << 24
    assert c.custom_mode(Mode.MISSION) == 4 << 16 | 4 << 24
    assert c.custom_mode(Mode.RTL) == 4 << 16 | 5 << 24
    assert c.custom_mode(Mode.LAND) == 4 << 16 | 6 << 24
    assert c.custom_mode(Mode.TAKEOFF) == 4 << 16 | 2 << 24
    assert c.custom_mode(Mode.OFFBOARD) == 6 << 16
    names = {
        Mode.POSITION: "POSCTL", Mode.HOLD: "LOITER", Mode.MISSION: "MISSION", Mode.RTL: "RTL",
        Mode.LAND: "LAND", Mode.TAKEOFF: "TAKEOFF", Mode.OFFBOARD: "OFFBOARD",
    }  # fmt: skip
    for mode, name in names.items():
        assert mavutil.interpret_px4_mode(0, c.custom_mode(mode)) == name


def test_ardupilot_mode_numbers_match_pymavlink_copter_table() -> None:
    c = ModeCodec("ardupilot")
    acm = mavutil.mode_mapping_acm
    expected = {
        Mode.POSITION: "POSHOLD", Mode.HOLD: "LOITER", Mode.MISSION: "AUTO", Mode.RTL: "RTL",
        Mode.LAND: "LAND", Mode.TAKEOFF: "GUIDED", Mode.OFFBOARD: "GUIDED",
    }  # fmt: skip
    for mode, name in expected.items():
        assert acm[c.custom_mode(mode)] == name


@pytest.mark.parametrize("style", ["px4", "ardupilot"])
@pytest.mark.parametrize("mode", ALL_MODES)
def test_mode_round_trip(style: str, mode: Mode) -> None:
    """our mode → custom_mode → our mode; in ArduPilot style TAKEOFF reports GUIDED = OFFBOARD."""
    c = ModeCodec(style)
    expect = Mode.OFFBOARD if (style, mode) == ("ardupilot", Mode.TAKEOFF) else mode
    assert c.decode_custom(c.custom_mode(mode)) == expect
    if style == "px4":
        main, sub = c.custom_mode(mode) >> 16 & 0xFF, c.custom_mode(mode) >> 24
        assert c.decode_do_set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub) == expect
    else:
        assert c.decode_do_set_mode(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, c.custom_mode(mode), 0) == expect
    std = c.standard_mode(mode)
    if std != M.MAV_STANDARD_MODE_NON_STANDARD:
        assert c.from_standard(std) == mode


def test_do_set_mode_as_mavsdk_sends_it_px4() -> None:
    """MAVSDK make_command_px4_mode: param1 flags (custom | armed), param2 main, param3 sub."""
    b = Bench("px4")
    b.ap.armed = True
    flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    replies = b.command(M.MAV_CMD_DO_SET_MODE, flags, 4, 4)
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and b.ap.called("set_mode") == [(Mode.MISSION,)]
    hb = b.v.heartbeat()
    assert mavutil.interpret_px4_mode(hb.base_mode, hb.custom_mode) == "MISSION"


def test_do_set_mode_as_mavproxy_sends_it_ardupilot() -> None:
    """pymavlink set_mode_apm: DO_SET_MODE param1 = CUSTOM_MODE_ENABLED, param2 = mode number."""
    b = Bench("ardupilot")
    (ack,) = of_type(b.command(M.MAV_CMD_DO_SET_MODE, 1, 6), "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and b.ap.called("set_mode") == [(Mode.RTL,)]
    replies = b.command(M.MAV_CMD_DO_SET_MODE, 1, 0)  # STABILIZE: we do not fly it
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_DENIED
    assert of_type(replies, "STATUSTEXT"), "a refusal says why"


def test_guided_without_setpoints_is_granted_as_hold_and_reported_guided() -> None:
    """MAVProxy `mode GUIDED` on a vehicle without an offboard stream: ArduCopter GUIDED holds."""
    b = Bench("ardupilot")
    b.ap.mode = Mode.POSITION
    b.ap.refuse["set_mode"] = "Offboard denied: no setpoints streaming"
    (ack,) = of_type(b.command(M.MAV_CMD_DO_SET_MODE, 1, 4), "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert b.ap.mode == Mode.HOLD and mavutil.mode_mapping_acm[b.v.heartbeat().custom_mode] == "GUIDED"
    b.ap.mode = Mode.TAKEOFF  # takeoff 10 in GUIDED stays GUIDED, and so does the hold after it
    b.ap.mode = Mode.HOLD
    assert b.v.heartbeat().custom_mode == 4
    b.ap.mode = Mode.RTL
    assert b.v.heartbeat().custom_mode == 6
    b.ap.mode = Mode.HOLD
    assert b.v.heartbeat().custom_mode == 5, "the GUIDED latch ends when the stack leaves hold"


@pytest.mark.parametrize("style", ["px4", "ardupilot"])
def test_set_mode_message(style: str) -> None:
    b = Bench(style)
    c = b.v.codec
    replies = b.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, c.custom_mode(Mode.LAND)))
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and b.ap.called("set_mode") == [(Mode.LAND,)]
    assert ack.command == (M.MAV_CMD_DO_SET_MODE if style == "px4" else M.MAVLINK_MSG_ID_SET_MODE)
    assert ack.target_system == 255 and ack.target_component == 190
    assert b.send(M.MAVLink_set_mode_message(7, 1, c.custom_mode(Mode.RTL))) == []  # another system
    assert b.ap.called("set_mode") == [(Mode.LAND,)]


@pytest.mark.parametrize("style", ["px4", "ardupilot"])
def test_available_modes_all_and_by_index(style: str) -> None:
    b = Bench(style)
    replies = b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
    assert replies[0].get_type() == "COMMAND_ACK" and replies[0].result == M.MAV_RESULT_ACCEPTED
    modes = of_type(replies, "AVAILABLE_MODES")
    n = modes[0].number_modes
    assert n >= 6 and [m.mode_index for m in modes] == list(range(1, n + 1))
    assert len({m.custom_mode for m in modes}) == n, "one AVAILABLE_MODES per distinct custom mode"
    (third,) = of_type(b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 3), "AVAILABLE_MODES")
    assert third.mode_index == 3 and third.custom_mode == modes[2].custom_mode
    for m in modes:  # each entry's custom mode decodes to a mode we fly
        assert b.v.codec.decode_custom(m.custom_mode) is not None


def test_set_standard_mode_and_current_mode() -> None:
    b = Bench()
    (ack,) = of_type(b.command(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_SAFE_RECOVERY), "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_ACCEPTED and b.ap.called("set_mode") == [(Mode.RTL,)]
    (ack,) = of_type(b.command(M.MAV_CMD_DO_SET_STANDARD_MODE, M.MAV_STANDARD_MODE_CRUISE), "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_FAILED  # the spec: FAILED for a standard mode we lack
    b.ap.mode = Mode.MISSION
    (cur,) = of_type(b.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_CURRENT_MODE), "CURRENT_MODE")
    assert cur.standard_mode == M.MAV_STANDARD_MODE_MISSION and cur.custom_mode == b.v.codec.custom_mode(Mode.MISSION)


def test_a_takeoffs_hold_is_reported_guided_as_arducopter_does() -> None:
    """ArduCopter stays in GUIDED after a GUIDED takeoff (and a goto), it does not report LOITER: the
    built-in stack's `guided` says its hold flies a target a request gave. PX4 style: AUTO.LOITER."""
    from sitl.control import make_estimator
    from sitl.control.interface import Battery
    from sitl.control.stack import FlightStack
    from sitl.world import World

    world = World("iris")
    stack = FlightStack(world.vehicle, world.environment.home)
    estimator = make_estimator("truth", world, 0)
    battery = Battery(16.0, 0.0, 1.0)
    out = stack.update(world.time_us, estimator.update(world), battery)
    assert stack.arm().accepted and stack.takeoff(2.0).accepted and stack.guided
    while stack.mode != Mode.HOLD and world.time_us < 20_000_000:
        world.step(actuators=out)
        out = stack.update(world.time_us, estimator.update(world), battery)
    assert stack.mode == Mode.HOLD and stack.guided
    ardupilot, px4 = Bench("ardupilot"), Bench("px4")
    for bench in (ardupilot, px4):
        bench.v.autopilot = stack
    assert mavutil.mode_mapping_acm[ardupilot.v.heartbeat().custom_mode] == "GUIDED"
    assert px4.v.heartbeat().custom_mode == px4.v.codec.custom_mode(Mode.HOLD)
    assert stack.set_mode(Mode.HOLD).accepted and not stack.guided  # LOITER asked for: LOITER reported
    assert mavutil.mode_mapping_acm[ardupilot.v.heartbeat().custom_mode] == "LOITER"
