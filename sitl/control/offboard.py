"""Offboard setpoint decoding: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT and SET_ATTITUDE_TARGET
→ `sitl.control.interface.Setpoint`, with the type_mask matrix as PX4 accepts it. The one home of
that decoding (the ground-station link calls it; the flight stack flies the result).

PX4 reference: `src/modules/mavlink/mavlink_receiver.cpp` (v1.14)
`handle_message_set_position_target_local_ned`, `_global_int` and `handle_message_set_attitude_target`:

- Position, velocity and acceleration are set *per axis*: an ignore bit (or NaN, PX4's "unset")
  leaves that axis NaN in the trajectory setpoint, so e.g. velocity xy with position z is altitude
  hold at a commanded horizontal velocity. A vector with no axis set is None.
- The force bit (POSITION_TARGET_TYPEMASK_FORCE_SET, 512) with an acceleration in use is refused
  ("force not supported"); unused, it is harmless.
- yaw / yaw_rate: their ignore bit or NaN leaves them None.
- A setpoint without any position, velocity or acceleration axis is not published by PX4 (yaw alone
  does not make an offboard setpoint): refused here ("nothing to control").
- Frames, local: LOCAL_NED as is; LOCAL_OFFSET_NED positions relative to the current position;
  BODY_NED / BODY_OFFSET_NED velocity and acceleration (and a position, as an offset from the
  current position) rotated by the current yaw (PX4 rotates BODY_NED velocity/acceleration by the
  heading; it ignores a BODY_NED position, which this superset takes as ArduPilot does). Global:
  GLOBAL / GLOBAL_INT altitude AMSL, GLOBAL_RELATIVE_ALT(_INT) above home, GLOBAL_TERRAIN_ALT(_INT)
  above the ground (the world's ground is flat at the local origin: down = −alt); anything else is
  refused. Global velocities and accelerations are NED.
- SET_ATTITUDE_TARGET: attitude unless ATTITUDE_IGNORE (128); body rates only when the attitude is
  ignored and roll and pitch rates are used (yaw rate may be ignored: 0); thrust unless
  THROTTLE_IGNORE (64), or from `thrust_body` (MAVLink 2 extension) when THRUST_BODY_SET (32):
  a multicopter takes −thrust_body[2]. With an attitude PX4 uses only the yaw rate, as the yaw-rate
  feed-forward (`yaw_sp_move_rate`); `rate_feedforward="body"` keeps all three rates as a body-rate
  feed-forward instead (ArduCopter's guided attitude target). PX4 publishes zero thrust when the
  thrust is ignored; here it is None ("keep the last thrust"), the stack's choice.

Every refusal is a `Refusal` whose `reason` is the counted key (stable) and `detail` the value;
nothing here raises on any field values. Pure: no I/O, no clock; the current position and yaw
come in as arguments.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.control.interface import Setpoint
from sitl.env.geodesy import Home, geodetic_to_ned

# MAVLink common.xml: POSITION_TARGET_TYPEMASK
X_IGNORE, Y_IGNORE, Z_IGNORE = 1, 2, 4
VX_IGNORE, VY_IGNORE, VZ_IGNORE = 8, 16, 32
AX_IGNORE, AY_IGNORE, AZ_IGNORE = 64, 128, 256
FORCE_SET, YAW_IGNORE, YAW_RATE_IGNORE = 512, 1024, 2048
POSITION_IGNORE = X_IGNORE | Y_IGNORE | Z_IGNORE
VELOCITY_IGNORE = VX_IGNORE | VY_IGNORE | VZ_IGNORE
ACCELERATION_IGNORE = AX_IGNORE | AY_IGNORE | AZ_IGNORE
# MAVLink common.xml: ATTITUDE_TARGET_TYPEMASK
ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE_ATT = 1, 2, 4
THRUST_BODY_SET, THROTTLE_IGNORE, ATTITUDE_IGNORE = 32, 64, 128
# MAV_FRAME
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 3
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 7, 8, 9
FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT = 10, 11
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
BODY_FRAMES = (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)
GLOBAL_AMSL = (FRAME_GLOBAL, FRAME_GLOBAL_INT)
GLOBAL_RELATIVE = (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)
GLOBAL_TERRAIN = (FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT)
GLOBAL_FRAMES = GLOBAL_AMSL + GLOBAL_RELATIVE + GLOBAL_TERRAIN
QUATERNION_NORM_TOLERANCE = 0.1  # |q| outside 1 ± this is not a rotation someone meant


@dataclass(frozen=True)
class Refusal:
    """A setpoint message refused: `reason` is the rejection counter's key, `detail` what was wrong."""

    reason: str
    detail: str = ""


def _axes(mask: int, bits: tuple[int, int, int], values: tuple[float, float, float]) -> np.ndarray | Refusal | None:
    """One vector, per axis: ignored or NaN → NaN; ±inf refused; None when no axis is set."""
    out = np.full(3, math.nan)
    for k in range(3):
        if mask & bits[k]:
            continue
        v = float(values[k])
        if math.isinf(v):
            return Refusal("setpoint value infinite", f"axis {k}: {v}")
        out[k] = v
    return None if bool(np.all(np.isnan(out))) else out


def _scalar(mask: int, bit: int, value: float) -> float | Refusal | None:
    if mask & bit:
        return None
    v = float(value)
    if math.isinf(v):
        return Refusal("setpoint value infinite", str(v))
    return None if math.isnan(v) else v


def _rotate_yaw(v: np.ndarray | None, yaw: float) -> np.ndarray | Refusal | None:
    """A body-frame vector into NED about the heading only (x, y as a pair, z as is)."""
    if v is None:
        return None
    if math.isnan(v[0]) != math.isnan(v[1]):
        return Refusal("body-frame setpoint with one horizontal axis", "x and y must be set together")
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def _finish(
    mask: int, position: Any, velocity: Any, acceleration: Any, yaw_value: float, yaw_rate_value: float
) -> Setpoint | Refusal:
    for part in (position, velocity, acceleration):
        if isinstance(part, Refusal):
            return part
    if acceleration is not None and mask & FORCE_SET:
        return Refusal("force setpoint unsupported", f"type_mask {mask}")
    yaw = _scalar(mask, YAW_IGNORE, yaw_value)
    yaw_rate = _scalar(mask, YAW_RATE_IGNORE, yaw_rate_value)
    if isinstance(yaw, Refusal):
        return yaw
    if isinstance(yaw_rate, Refusal):
        return yaw_rate
    if position is None and velocity is None and acceleration is None:
        return Refusal("setpoint with nothing to control", f"type_mask {mask}")
    return Setpoint(position=position, velocity=velocity, acceleration=acceleration, yaw=yaw, yaw_rate=yaw_rate)


def position_target_local(msg: Any, position: np.ndarray | None, yaw: float) -> Setpoint | Refusal:
    """SET_POSITION_TARGET_LOCAL_NED → Setpoint (NED about the local origin). `position` is where
    the vehicle is now (None: not known yet; refuses relative positions), `yaw` its heading (rad)."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in LOCAL_FRAMES:
        return Refusal("setpoint frame unsupported", str(frame))
    pos = _axes(mask, (X_IGNORE, Y_IGNORE, Z_IGNORE), (msg.x, msg.y, msg.z))
    vel = _axes(mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), (msg.vx, msg.vy, msg.vz))
    acc = _axes(mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), (msg.afx, msg.afy, msg.afz))
    body = frame in BODY_FRAMES
    if body:
        pos = pos if isinstance(pos, Refusal) else _rotate_yaw(pos, yaw)
        vel = vel if isinstance(vel, Refusal) else _rotate_yaw(vel, yaw)
        acc = acc if isinstance(acc, Refusal) else _rotate_yaw(acc, yaw)
    if isinstance(pos, np.ndarray) and frame != FRAME_LOCAL_NED:
        if position is None or not bool(np.all(np.isfinite(position))):
            return Refusal("relative setpoint before any position", str(frame))
        pos = np.asarray(position, dtype=float) + pos  # NaN axes stay NaN
    return _finish(mask, pos, vel, acc, msg.yaw, msg.yaw_rate)


def position_target_global(msg: Any, origin: Home, home_down: float) -> Setpoint | Refusal:
    """SET_POSITION_TARGET_GLOBAL_INT → Setpoint: lat/lon degE7 about `origin`, `alt` per frame
    (AMSL, above home — whose NED down is `home_down` — or above the flat ground at down 0)."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in GLOBAL_FRAMES:
        return Refusal("setpoint frame unsupported", str(frame))
    lat, lon = int(msg.lat_int) * 1e-7, int(msg.lon_int) * 1e-7
    horizontal = not mask & (X_IGNORE | Y_IGNORE)
    if horizontal and (abs(lat) > 90.0 or abs(lon) > 180.0):
        return Refusal("setpoint latitude/longitude out of range", f"{lat:.7f}, {lon:.7f}")
    pos = _axes(mask, (X_IGNORE, Y_IGNORE, Z_IGNORE), (lat, lon, msg.alt))
    if isinstance(pos, np.ndarray):
        if not np.isnan(pos[0]) or not np.isnan(pos[1]):
            if np.isnan(pos[0]) or np.isnan(pos[1]):
                return Refusal("setpoint with one of latitude/longitude", f"type_mask {mask}")
            ned = geodetic_to_ned(float(pos[0]), float(pos[1]), origin.altitude_m, origin)
            pos[0], pos[1] = float(ned[0]), float(ned[1])
        if not np.isnan(pos[2]):
            if frame in GLOBAL_AMSL:
                pos[2] = origin.altitude_m - pos[2]
            elif frame in GLOBAL_RELATIVE:
                pos[2] = home_down - pos[2]
            else:
                pos[2] = -pos[2]
    vel = _axes(mask, (VX_IGNORE, VY_IGNORE, VZ_IGNORE), (msg.vx, msg.vy, msg.vz))
    acc = _axes(mask, (AX_IGNORE, AY_IGNORE, AZ_IGNORE), (msg.afx, msg.afy, msg.afz))
    return _finish(mask, pos, vel, acc, msg.yaw, msg.yaw_rate)


def attitude_target(msg: Any, rate_feedforward: str = "yaw") -> Setpoint | Refusal:
    """SET_ATTITUDE_TARGET → Setpoint with `attitude` (+ yaw-rate or body-rate feed-forward) or
    `body_rate`, and `thrust` (module docstring). `rate_feedforward`: "yaw" (PX4) or "body"."""
    mask = int(msg.type_mask)
    rates_used = [not mask & b for b in (ROLL_RATE_IGNORE, PITCH_RATE_IGNORE, YAW_RATE_IGNORE_ATT)]
    rates = np.full(3, math.nan)
    for k, (used, value) in enumerate(zip(rates_used, (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
                                          strict=True)):  # fmt: skip
        if used:
            if not math.isfinite(float(value)):
                return Refusal("attitude target rate not finite", f"axis {k}: {value}")
            rates[k] = float(value)
    thrust: float | None = None
    if mask & THRUST_BODY_SET:
        body = getattr(msg, "thrust_body", None)
        if body is None:
            return Refusal("attitude target thrust_body missing", "THRUST_BODY_SET without the MAVLink 2 extension")
        t = -float(body[2])
        if not (math.isfinite(t) and 0.0 <= t <= 1.0):
            return Refusal("attitude target thrust outside 0…1", f"thrust_body z {body[2]}")
        thrust = t
    elif not mask & THROTTLE_IGNORE:
        t = float(msg.thrust)
        if not (math.isfinite(t) and 0.0 <= t <= 1.0):
            return Refusal("attitude target thrust outside 0…1", str(t))
        thrust = t
    if not mask & ATTITUDE_IGNORE:
        q = np.array([float(c) for c in msg.q], dtype=float)
        n = float(np.sqrt(np.sum(q * q))) if bool(np.all(np.isfinite(q))) else math.nan
        if not (math.isfinite(n) and abs(n - 1.0) <= QUATERNION_NORM_TOLERANCE):
            return Refusal("attitude target quaternion invalid", f"|q| = {n:g}")
        q /= n
        if rate_feedforward == "body":
            return Setpoint(attitude=q, body_rate=None if bool(np.all(np.isnan(rates))) else rates, thrust=thrust)
        yaw_rate = None if math.isnan(rates[2]) else float(rates[2])
        return Setpoint(attitude=q, yaw_rate=yaw_rate, thrust=thrust)
    if rates_used[0] and rates_used[1]:
        return Setpoint(body_rate=rates, thrust=thrust)
    if thrust is not None:
        return Refusal("attitude target with thrust only", "PX4 needs an attitude or roll and pitch rates with it")
    return Refusal("attitude target with nothing to control", f"type_mask {mask}")


def decode(
    msg: Any, position: np.ndarray | None, yaw: float, origin: Home, home_down: float, rate_feedforward: str = "yaw"
) -> Setpoint | Refusal:
    """Any of the three setpoint messages by type (the link's one call)."""
    kind = msg.get_type()
    if kind == "SET_POSITION_TARGET_LOCAL_NED":
        return position_target_local(msg, position, yaw)
    if kind == "SET_POSITION_TARGET_GLOBAL_INT":
        return position_target_global(msg, origin, home_down)
    if kind == "SET_ATTITUDE_TARGET":
        return attitude_target(msg, rate_feedforward)
    return Refusal("not a setpoint message", kind)


# PX4 commander COM_OBL_RC_ACT (v1.14 failsafe framework, `Failsafe::fromOfflossActParam`): what
# offboard setpoint loss (COM_OF_LOSS_T) switches to while manual control is available.
OFFBOARD_LOSS_MODES = ("position", "altitude", "stabilized", "rtl", "land", "hold", "terminate", "disarm")


def offboard_loss_action(sticks_available: bool, com_obl_rc_act: float) -> str:
    """The mode (an `interface.Mode` value) or "terminate"/"disarm" to take on offboard loss: with
    sticks in use, COM_OBL_RC_ACT's (2, PX4's Manual, flown as Stabilized); without, "hold" — what the
    stack has done since before issue 15 (PX4 falls back through the modes it can still run)."""
    if not sticks_available:
        return "hold"
    i = int(com_obl_rc_act)
    return OFFBOARD_LOSS_MODES[i] if 0 <= i < len(OFFBOARD_LOSS_MODES) else "hold"
