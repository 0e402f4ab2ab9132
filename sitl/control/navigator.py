"""Navigator: return to launch and offboard (PX4 `src/modules/navigator/rtl.cpp`, RTL_RETURN_ALT /
NAV_ACC_RAD / NAV_MC_ALT_RAD; the offboard setpoint handling of `mc_pos_control` /
`FlightTaskOffboard`), one row's step, compiled: `flight_mode_manager.guide_rows` calls them for the rows
in RTL or OFFBOARD. The mission items are `sitl.control.mission_runner.Mission`'s (per vehicle,
Python: item lists).

RTL: climb to the return altitude if lower, fly to the destination (home, or the rally point
`engine.StackEngine.rtl_destination` chose) at it, descend and land on the land speed profile.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control import cascade
from sitl.control.flight_tasks import descent_speed
from sitl.control.rows import O_ACCEL, O_ATTITUDE, O_BODY_RATE, O_POSITION, O_THRUST, O_VELOCITY, O_YAW, O_YAW_RATE
from sitl.model.jit import njit
from sitl.model.quaternion import yaw_of

NONE, CLIMB, RETURN, LAND = 0, 1, 2, 3  # RTL phases
OFFBOARD_YAW_STEP_S = 0.004  # a yaw-rate setpoint's heading leads by one 250 Hz step
_SP, _SV, _SA = cascade.S_POSITION, cascade.S_VELOCITY, cascade.S_ACCEL


@njit
def rtl_row(
    phase: int,
    est: np.ndarray,
    destination: np.ndarray,
    sp: np.ndarray,
    return_alt: float,
    alt_radius: float,
    acceptance_radius: float,
    land_alt1: float,
    land_alt2: float,
    fast: float,
    slow: float,
) -> int:
    """One RTL step of one row: writes the row's target, velocity and acceleration setpoints
    (`sp`, the cascade's setpoint row) from its estimate row and its destination (home or a rally
    point; RTL_RETURN_ALT is above it), and returns the phase it is in now (`NONE` in, nothing
    written). The caller sets the yaw rate 0 and the cruise speed, and
    lands (`landing`) once the phase is `LAND`."""
    if phase == NONE:
        return phase
    down = est[2]
    safe = destination[2] - return_alt
    if phase == CLIMB:
        sp[_SP + 2] = min(sp[_SP + 2], safe)
        for k in range(3):
            sp[_SV + k] = 0.0
            sp[_SA + k] = 0.0
        if down <= safe + alt_radius or sp[_SP + 2] >= down - 0.5:
            phase = RETURN
            sp[_SP] = destination[0]
            sp[_SP + 1] = destination[1]
            sp[_SP + 2] = min(down, safe)
    if phase == RETURN:
        sp[_SP] = destination[0]
        sp[_SP + 1] = destination[1]
        for k in range(3):
            sp[_SV + k] = 0.0
            sp[_SA + k] = 0.0
        near = math.hypot(est[0] - destination[0], est[1] - destination[1]) < acceptance_radius
        if near and math.hypot(est[3], est[4]) < 1.0:
            phase = LAND
    if phase == LAND:
        sp[_SP] = destination[0]
        sp[_SP + 1] = destination[1]
        sp[_SP + 2] = math.nan
        sp[_SV] = 0.0
        sp[_SV + 1] = 0.0
        sp[_SV + 2] = descent_speed(destination[2] - down, land_alt1, land_alt2, fast, slow)
        for k in range(3):
            sp[_SA + k] = 0.0
    return phase


@njit
def offboard_row(
    o: np.ndarray, est: np.ndarray, sp: np.ndarray, yaw: float, yaw_rate: float
) -> tuple[float, float, int]:
    """One offboard step of one row: the external setpoint `o` (columns `rows.O_*`, NaN: not
    given) into the cascade's setpoint row; returns the row's (yaw, yaw rate) setpoints and the
    cascade mode flags.

    SET_ATTITUDE_TARGET (an attitude or body rates, with PX4's normalised collective): the
    cascade's attitude or rate rows (`cascade.FLAG_ATTITUDE`, `FLAG_RATES`; body rates with an
    attitude are its feed-forward, `FLAG_RATE_FF`; a yaw rate with it the world-z feed-forward).
    SET_POSITION_TARGET (PX4's trajectory_setpoint, per axis): position takes precedence over
    velocity, velocity over acceleration; an axis with acceleration alone flies without velocity
    feedback (its velocity setpoint follows the estimate); an axis with nothing keeps its setpoint."""
    if not math.isnan(o[O_ATTITUDE]) or not math.isnan(o[O_BODY_RATE]):
        sp[cascade.S_THRUST] = o[O_THRUST]
        for k in range(3):
            rate = o[O_BODY_RATE + k]
            sp[cascade.S_BODY_RATE + k] = 0.0 if math.isnan(rate) else rate
        if math.isnan(o[O_ATTITUDE]):
            return yaw, 0.0, cascade.FLAG_RATES
        for k in range(4):
            sp[cascade.S_ATTITUDE + k] = o[O_ATTITUDE + k]
        flags = cascade.FLAG_ATTITUDE
        if not math.isnan(o[O_BODY_RATE]):
            flags |= cascade.FLAG_RATE_FF
        return yaw, 0.0 if math.isnan(o[O_YAW_RATE]) else o[O_YAW_RATE], flags
    for k in range(3):
        p, v, a = o[O_POSITION + k], o[O_VELOCITY + k], o[O_ACCEL + k]
        sp[_SA + k] = 0.0 if math.isnan(a) else a
        if not math.isnan(p):
            sp[_SP + k] = p
            sp[_SV + k] = 0.0 if math.isnan(v) else v
        elif not math.isnan(v):
            sp[_SP + k] = math.nan
            sp[_SV + k] = v
        elif not math.isnan(a):
            sp[_SP + k] = math.nan
            sp[_SV + k] = est[3 + k]
    if not math.isnan(o[O_YAW]):
        return o[O_YAW], 0.0, 0
    if not math.isnan(o[O_YAW_RATE]):
        heading = yaw_of(est[6], est[7], est[8], est[9])
        return heading + o[O_YAW_RATE] * OFFBOARD_YAW_STEP_S, o[O_YAW_RATE], 0
    return yaw, yaw_rate, 0
