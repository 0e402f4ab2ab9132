"""`sitl.control.offboard`: every type_mask MAVSDK's Offboard plugin sends (offboard_impl.cpp), the
rest of PX4's matrix from pymavlink-built messages, and each refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import development as M

from sitl.control import offboard
from sitl.control.interface import Setpoint
from sitl.env.geodesy import Home, ned_to_geodetic

NAN = math.nan
HERE = np.array([1.0, 2.0, -5.0])
ORIGIN = Home()

# MAVSDK offboard_impl.cpp, send_* (bit numbers as written there)
MAVSDK_POSITION_NED = (1 << 3) | (1 << 4) | (1 << 5) | (1 << 6) | (1 << 7) | (1 << 8) | (1 << 11)
MAVSDK_VELOCITY_NED = 0b111 | (1 << 6) | (1 << 7) | (1 << 8) | (1 << 11)
MAVSDK_POSITION_VELOCITY_NED = (1 << 6) | (1 << 7) | (1 << 8) | (1 << 11)
MAVSDK_POSITION_VELOCITY_ACCELERATION_NED = 1 << 11
MAVSDK_POSITION_GLOBAL = MAVSDK_POSITION_NED  # send_position_global: the same bits, GLOBAL_* frames
MAVSDK_ACCELERATION_NED = 0b111111 | (1 << 10) | (1 << 11)
MAVSDK_VELOCITY_BODY = 0b111 | (1 << 6) | (1 << 7) | (1 << 8) | (1 << 10)
MAVSDK_ATTITUDE = 0b111
MAVSDK_ATTITUDE_RATE = 1 << 7


def local(
    mask: int, frame: int = M.MAV_FRAME_LOCAL_NED, **kw: float
) -> M.MAVLink_set_position_target_local_ned_message:
    v = dict.fromkeys(("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"), 0.0)
    v.update(kw)
    return M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, v["x"], v["y"], v["z"], v["vx"], v["vy"], v["vz"], v["afx"], v["afy"], v["afz"],
        v["yaw"], v["yaw_rate"],
    )  # fmt: skip


def glob(mask: int, frame: int, lat: float, lon: float, alt: float, **kw: float):
    v = dict.fromkeys(("vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"), 0.0)
    v.update(kw)
    return M.MAVLink_set_position_target_global_int_message(
        0, 1, 1, frame, mask, round(lat * 1e7), round(lon * 1e7), alt, v["vx"], v["vy"], v["vz"], v["afx"],
        v["afy"], v["afz"], v["yaw"], v["yaw_rate"],
    )  # fmt: skip


def attitude(mask: int, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust: float = 0.5):
    return M.MAVLink_set_attitude_target_message(0, 1, 1, mask, list(q), *rates, thrust)


def ok(result: Setpoint | offboard.Refusal) -> Setpoint:
    assert isinstance(result, Setpoint), result
    return result


def refused(result: Setpoint | offboard.Refusal) -> str:
    assert isinstance(result, offboard.Refusal), result
    return result.reason


def same(a: np.ndarray | None, b: list[float] | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return bool(np.allclose(a, b, equal_nan=True, atol=1e-9))


# --- what MAVSDK sends ------------------------------------------------------------------------------


def test_mavsdk_set_position_ned() -> None:
    sp = ok(offboard.position_target_local(local(MAVSDK_POSITION_NED, x=5, y=-3, z=-10, yaw=0.7), HERE, 0.0))
    assert same(sp.position, [5, -3, -10]) and sp.velocity is None and sp.acceleration is None
    assert sp.yaw == pytest.approx(0.7) and sp.yaw_rate is None


def test_mavsdk_set_velocity_ned() -> None:
    sp = ok(offboard.position_target_local(local(MAVSDK_VELOCITY_NED, vx=1, vy=2, vz=-0.5, yaw=1.0), HERE, 0.0))
    assert sp.position is None and same(sp.velocity, [1, 2, -0.5]) and sp.acceleration is None
    assert sp.yaw == pytest.approx(1.0) and sp.yaw_rate is None


def test_mavsdk_set_position_velocity_ned() -> None:
    msg = local(MAVSDK_POSITION_VELOCITY_NED, x=5, y=0, z=-10, vx=1, vy=0, vz=0, yaw=0.2)
    sp = ok(offboard.position_target_local(msg, HERE, 0.0))
    assert same(sp.position, [5, 0, -10]) and same(sp.velocity, [1, 0, 0]) and sp.acceleration is None


def test_mavsdk_set_position_velocity_acceleration_ned() -> None:
    msg = local(MAVSDK_POSITION_VELOCITY_ACCELERATION_NED, x=1, y=2, z=-3, vx=0.5, afx=0.1, afz=-0.2, yaw=0.3)
    sp = ok(offboard.position_target_local(msg, HERE, 0.0))
    assert same(sp.position, [1, 2, -3]) and same(sp.velocity, [0.5, 0, 0]) and same(sp.acceleration, [0.1, 0, -0.2])
    assert sp.yaw == pytest.approx(0.3) and sp.yaw_rate is None


@pytest.mark.parametrize(
    "frame", [M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT]
)  # MAVSDK's AltitudeType Amsl, RelHome, Agl
def test_mavsdk_set_position_global(frame: int) -> None:
    lat, lon, _ = ned_to_geodetic(np.array([-12.0, 7.0, 0.0]), ORIGIN)
    sp = ok(offboard.position_target_global(glob(MAVSDK_POSITION_GLOBAL, frame, float(lat), float(lon), 20.0, yaw=1.2),
                                            ORIGIN, 0.0))  # fmt: skip
    assert sp.position[:2] == pytest.approx([-12.0, 7.0], abs=0.02) and sp.yaw == pytest.approx(1.2)
    assert sp.velocity is None and sp.acceleration is None


def test_mavsdk_set_acceleration_ned() -> None:
    msg = local(MAVSDK_ACCELERATION_NED, afx=0.5, afy=-0.5, afz=0.1, yaw=3.0, yaw_rate=3.0)
    sp = ok(offboard.position_target_local(msg, HERE, 0.0))
    assert sp.position is None and sp.velocity is None and same(sp.acceleration, [0.5, -0.5, 0.1])
    assert sp.yaw is None and sp.yaw_rate is None


def test_mavsdk_set_velocity_body_rotates_by_the_heading() -> None:
    msg = local(MAVSDK_VELOCITY_BODY, M.MAV_FRAME_BODY_NED, vx=2, vy=1, vz=-0.5, yaw_rate=0.3)
    sp = ok(offboard.position_target_local(msg, HERE, math.pi / 2))  # facing east
    assert sp.position is None and same(sp.velocity, [-1, 2, -0.5]) and sp.yaw is None
    assert sp.yaw_rate == pytest.approx(0.3)


def test_mavsdk_set_attitude() -> None:
    q = (math.cos(0.1), math.sin(0.1), 0.0, 0.0)  # 0.2 rad roll
    sp = ok(offboard.attitude_target(attitude(MAVSDK_ATTITUDE, q, thrust=0.6)))
    assert same(sp.attitude, list(q)) and sp.thrust == pytest.approx(0.6)
    assert sp.body_rate is None and sp.yaw_rate is None and sp.position is None


def test_mavsdk_set_attitude_rate() -> None:
    sp = ok(offboard.attitude_target(attitude(MAVSDK_ATTITUDE_RATE, (0, 0, 0, 0), (0.1, -0.2, 0.3), 0.55)))
    assert sp.attitude is None and same(sp.body_rate, [0.1, -0.2, 0.3]) and sp.thrust == pytest.approx(0.55)


# --- the rest of the matrix ------------------------------------------------------------------------


def test_per_axis_velocity_xy_with_altitude_hold() -> None:
    """Position z only + velocity x, y only: PX4's per-axis trajectory setpoint (NaN = free)."""
    mask = 0b011 | 0b100000 | offboard.ACCELERATION_IGNORE | offboard.YAW_IGNORE | offboard.YAW_RATE_IGNORE
    sp = ok(offboard.position_target_local(local(mask, z=-7, vx=1, vy=-1), HERE, 0.0))
    assert same(sp.position, [NAN, NAN, -7]) and same(sp.velocity, [1, -1, NAN])


def test_nan_is_unset_and_all_nan_is_nothing() -> None:
    msg = local(offboard.ACCELERATION_IGNORE, x=NAN, y=NAN, z=NAN, vx=2, vy=0, vz=0, yaw=NAN, yaw_rate=NAN)
    sp = ok(offboard.position_target_local(msg, HERE, 0.0))
    assert sp.position is None and same(sp.velocity, [2, 0, 0]) and sp.yaw is None and sp.yaw_rate is None
    nothing = local(0b110111111111, **dict.fromkeys(("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz"), NAN))
    assert refused(offboard.position_target_local(nothing, HERE, 0.0)) == "setpoint with nothing to control"


def test_yaw_alone_is_no_setpoint_as_px4() -> None:
    mask = offboard.POSITION_IGNORE | offboard.VELOCITY_IGNORE | offboard.ACCELERATION_IGNORE
    assert (
        refused(offboard.position_target_local(local(mask, yaw=1.0), HERE, 0.0)) == "setpoint with nothing to control"
    )


def test_local_offset_and_body_offset_frames_are_relative_to_here() -> None:
    mask = offboard.VELOCITY_IGNORE | offboard.ACCELERATION_IGNORE | offboard.YAW_RATE_IGNORE
    sp = ok(offboard.position_target_local(local(mask, M.MAV_FRAME_LOCAL_OFFSET_NED, x=2, y=1, z=0), HERE, 1.0))
    assert same(sp.position, [3, 3, -5])
    sp = ok(offboard.position_target_local(local(mask, M.MAV_FRAME_BODY_OFFSET_NED, x=2, y=0, z=-1), HERE, math.pi))
    assert same(sp.position, [-1, 2, -6])
    assert refused(offboard.position_target_local(local(mask, M.MAV_FRAME_LOCAL_OFFSET_NED, x=1), None, 0.0)) == (
        "relative setpoint before any position"
    )


def test_body_frame_acceleration_rotated_and_single_horizontal_axis_refused() -> None:
    mask = offboard.POSITION_IGNORE | offboard.VELOCITY_IGNORE | offboard.YAW_IGNORE | offboard.YAW_RATE_IGNORE
    sp = ok(offboard.position_target_local(local(mask, M.MAV_FRAME_BODY_NED, afx=1, afy=0, afz=0), HERE, math.pi))
    assert same(sp.acceleration, [-1, 0, 0])
    one = offboard.POSITION_IGNORE | offboard.ACCELERATION_IGNORE | offboard.VY_IGNORE
    assert refused(offboard.position_target_local(local(one, M.MAV_FRAME_BODY_NED, vx=1), HERE, 0.0)) == (
        "body-frame setpoint with one horizontal axis"
    )


def test_force_bit_refused_only_with_an_acceleration() -> None:
    accel = offboard.POSITION_IGNORE | offboard.VELOCITY_IGNORE | offboard.FORCE_SET
    assert refused(offboard.position_target_local(local(accel, afz=-3.0), HERE, 0.0)) == "force setpoint unsupported"
    harmless = MAVSDK_VELOCITY_NED | offboard.FORCE_SET
    assert ok(offboard.position_target_local(local(harmless, vx=1.0), HERE, 0.0)).acceleration is None


@pytest.mark.parametrize("frame", [M.MAV_FRAME_GLOBAL, M.MAV_FRAME_LOCAL_FRD, 99, M.MAV_FRAME_GLOBAL_INT])
def test_local_message_unknown_frames_refused(frame: int) -> None:
    assert refused(offboard.position_target_local(local(0, frame), HERE, 0.0)) == "setpoint frame unsupported"


def test_infinite_values_refused() -> None:
    assert refused(offboard.position_target_local(local(MAVSDK_VELOCITY_NED, vx=math.inf), HERE, 0.0)) == (
        "setpoint value infinite"
    )
    assert refused(offboard.position_target_local(local(MAVSDK_POSITION_NED, yaw=-math.inf), HERE, 0.0)) == (
        "setpoint value infinite"
    )


@pytest.mark.parametrize(
    "frame,down",
    [
        (M.MAV_FRAME_GLOBAL_INT, ORIGIN.altitude_m - 500.0),  # AMSL 500 m
        (M.MAV_FRAME_GLOBAL, ORIGIN.altitude_m - 500.0),
        (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -2.0 - 500.0),  # home at down −2
        (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, -2.0 - 500.0),
        (M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, -500.0),  # flat ground at down 0
        (M.MAV_FRAME_GLOBAL_TERRAIN_ALT, -500.0),
    ],
)
def test_global_frames_altitude_references(frame: int, down: float) -> None:
    lat, lon, _ = ned_to_geodetic(np.array([30.0, -20.0, 0.0]), ORIGIN)
    mask = offboard.VELOCITY_IGNORE | offboard.ACCELERATION_IGNORE | offboard.YAW_RATE_IGNORE
    sp = ok(offboard.position_target_global(glob(mask, frame, float(lat), float(lon), 500.0), ORIGIN, -2.0))
    assert sp.position == pytest.approx([30.0, -20.0, down], abs=0.05)


def test_global_velocity_only_and_refusals() -> None:
    mask = offboard.POSITION_IGNORE | offboard.ACCELERATION_IGNORE
    sp = ok(offboard.position_target_global(glob(mask, M.MAV_FRAME_GLOBAL_INT, 0, 0, 0, vx=1, vz=-1), ORIGIN, 0.0))
    assert sp.position is None and same(sp.velocity, [1, 0, -1])
    pos = offboard.VELOCITY_IGNORE | offboard.ACCELERATION_IGNORE
    bad = glob(pos, M.MAV_FRAME_GLOBAL_INT, 0, 0, 0)
    bad.lat_int = 950_000_000
    assert refused(offboard.position_target_global(bad, ORIGIN, 0.0)) == "setpoint latitude/longitude out of range"
    assert refused(offboard.position_target_global(glob(pos, M.MAV_FRAME_LOCAL_NED, 47, 8, 1), ORIGIN, 0.0)) == (
        "setpoint frame unsupported"
    )
    half = glob(pos | offboard.Y_IGNORE, M.MAV_FRAME_GLOBAL_INT, 47.4, 8.5, 500)
    assert refused(offboard.position_target_global(half, ORIGIN, 0.0)) == "setpoint with one of latitude/longitude"
    alt_only = glob(pos | offboard.X_IGNORE | offboard.Y_IGNORE, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 10)
    assert same(ok(offboard.position_target_global(alt_only, ORIGIN, 0.0)).position, [NAN, NAN, -10])


def test_attitude_with_yaw_rate_feed_forward_and_body_style() -> None:
    msg = attitude(0b011, (1, 0, 0, 0), (0.5, 0.5, 0.25), 0.4)  # roll/pitch rates ignored, yaw rate used
    sp = ok(offboard.attitude_target(msg))
    assert sp.yaw_rate == pytest.approx(0.25) and sp.body_rate is None
    body = ok(offboard.attitude_target(attitude(0, (1, 0, 0, 0), (0.5, 0.5, 0.25), 0.4), rate_feedforward="body"))
    assert same(body.body_rate, [0.5, 0.5, 0.25]) and body.yaw_rate is None


def test_attitude_thrust_ignored_and_normalised_quaternion() -> None:
    sp = ok(offboard.attitude_target(attitude(MAVSDK_ATTITUDE | offboard.THROTTLE_IGNORE, (1.05, 0, 0, 0), thrust=NAN)))
    assert sp.thrust is None and same(sp.attitude, [1, 0, 0, 0])


def test_rates_need_roll_and_pitch_yaw_may_be_ignored() -> None:
    sp = ok(offboard.attitude_target(attitude(offboard.ATTITUDE_IGNORE | offboard.YAW_RATE_IGNORE_ATT,
                                              rates=(0.1, 0.2, NAN))))  # fmt: skip
    assert same(sp.body_rate, [0.1, 0.2, NAN])
    only_yaw = offboard.ATTITUDE_IGNORE | offboard.ROLL_RATE_IGNORE | offboard.PITCH_RATE_IGNORE
    assert refused(offboard.attitude_target(attitude(only_yaw))) == "attitude target with thrust only"
    everything = 0xFF & ~offboard.THRUST_BODY_SET
    assert refused(offboard.attitude_target(attitude(everything))) == "attitude target with nothing to control"


@pytest.mark.parametrize(
    "mask,q,rates,thrust,reason",
    [
        (MAVSDK_ATTITUDE, (NAN, 0, 0, 0), (0, 0, 0), 0.5, "attitude target quaternion invalid"),
        (MAVSDK_ATTITUDE, (0, 0, 0, 0), (0, 0, 0), 0.5, "attitude target quaternion invalid"),
        (MAVSDK_ATTITUDE, (2, 0, 0, 0), (0, 0, 0), 0.5, "attitude target quaternion invalid"),
        (MAVSDK_ATTITUDE, (1, 0, 0, 0), (0, 0, 0), 1.5, "attitude target thrust outside 0…1"),
        (MAVSDK_ATTITUDE, (1, 0, 0, 0), (0, 0, 0), NAN, "attitude target thrust outside 0…1"),
        (MAVSDK_ATTITUDE_RATE, (0, 0, 0, 0), (NAN, 0, 0), 0.5, "attitude target rate not finite"),
        (MAVSDK_ATTITUDE | offboard.THRUST_BODY_SET, (1, 0, 0, 0), (0, 0, 0), 0.5,
         "attitude target thrust_body missing"),
    ],
)  # fmt: skip
def test_attitude_refusals(mask: int, q: tuple, rates: tuple, thrust: float, reason: str) -> None:
    assert refused(offboard.attitude_target(attitude(mask, q, rates, thrust))) == reason


def test_thrust_body_extension_when_present() -> None:
    msg = attitude(MAVSDK_ATTITUDE | offboard.THRUST_BODY_SET, thrust=0.9)
    msg.thrust_body = [0.0, 0.0, -0.3]  # what a MAVLink 2 dialect with the extension decodes
    assert ok(offboard.attitude_target(msg)).thrust == pytest.approx(0.3)


def test_decode_dispatches_by_type() -> None:
    assert ok(offboard.decode(local(MAVSDK_VELOCITY_NED, vx=1), HERE, 0.0, ORIGIN, 0.0)).velocity is not None
    assert ok(offboard.decode(attitude(MAVSDK_ATTITUDE), HERE, 0.0, ORIGIN, 0.0)).attitude is not None
    heartbeat = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    assert refused(offboard.decode(heartbeat, HERE, 0.0, ORIGIN, 0.0)) == "not a setpoint message"


def test_offboard_loss_action() -> None:
    assert offboard.offboard_loss_action(False, 0.0) == "hold"
    assert [offboard.offboard_loss_action(True, float(i)) for i in (0, 1, 2, 3, 4, 5)] == [
        "position", "altitude", "stabilized", "rtl", "land", "hold"
    ]  # fmt: skip
    assert offboard.offboard_loss_action(True, 9.0) == "hold"
