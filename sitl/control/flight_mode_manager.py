"""Flight mode manager: each row's mode picks its flight task and writes the row's setpoint (PX4
`src/modules/flight_mode_manager`: FlightModeManager runs the task of the active mode —
hold/loiter, takeoff, land, RTL, offboard — and publishes one trajectory setpoint).

`guide_rows` is that, compiled, for every armed row of `sitl.control.rows.StackRows` in one pass:
the tasks themselves are `flight_tasks` (hold, takeoff, land, Descend without a position) and
`navigator` (RTL, offboard); rows flown from the sticks or by a mission have their setpoints
written before (`manual_input`, `mission.Mission`) and keep them. It then writes each row's setpoint
scalars (yaw, yaw rate, speed limits, the cascade's mode flags), decides whether a landed row wants
to be airborne, and says its landed state (MAV_LANDED_STATE).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control import cascade, navigator
from sitl.control.flight_tasks import (
    descend_blind_row,
    descend_row,
    descent_speed,
    hold_at_row,
    hold_row,
    takeoff_done,
)
from sitl.control.rows import (
    HOLD,
    IN_AIR,
    LAND,
    LANDING,
    MISSION,
    OFFBOARD,
    ON_GROUND,
    POSITION,
    RTL,
    TAKEOFF,
    TAKING_OFF,
)
from sitl.model.jit import njit

CLIMB_MARGIN = 0.3  # m: a target this far above a landed vehicle means "take off"
LIFT_THRUST = 0.1  # a directly flown collective above this wants the air (PX4's land detector: low thrust)

# the parameters `guide_rows` reads, as one vector in this order (`StackEngine.task_params`)
TASK_PARAMS = ("MPC_XY_CRUISE", "MPC_TKO_SPEED", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_LAND_ALT1",
               "MPC_LAND_ALT2", "MPC_LAND_SPEED", "RTL_RETURN_ALT", "NAV_MC_ALT_RAD", "NAV_ACC_RAD",
               "MPC_XY_VEL_MAX")  # fmt: skip
(T_CRUISE, T_TKO_SPEED, T_UP, T_DOWN, T_LAND_ALT1, T_LAND_ALT2, T_LAND_SPEED, T_RTL_ALT, T_ALT_RAD, T_ACC_RAD,
 T_VEL_MAX) = range(len(TASK_PARAMS))  # fmt: skip

# what `guide_rows` reports per row (bits)
TAKEOFF_DONE, RTL_LANDING = 1, 2

_S_YAW, _S_YAW_RATE, _S_SPEED_XY = cascade.S_YAW, cascade.S_YAW_RATE, cascade.S_SPEED_XY
_S_SPEED_UP, _S_SPEED_DOWN, _S_FLAGS = cascade.S_SPEED_UP, cascade.S_SPEED_DOWN, cascade.S_FLAGS
_FLAG_IDLE, _FLAG_GROUNDED = cascade.FLAG_IDLE, cascade.FLAG_GROUNDED
_FLAG_ATTITUDE, _FLAG_RATES, _S_THRUST = cascade.FLAG_ATTITUDE, cascade.FLAG_RATES, cascade.S_THRUST


@njit
def guide_rows(
    mode: np.ndarray,
    armed: np.ndarray,
    valid: np.ndarray,
    finite: np.ndarray,
    on_ground: np.ndarray,
    est: np.ndarray,
    sp: np.ndarray,
    home: np.ndarray,
    takeoff_target: np.ndarray,
    yaw: np.ndarray,
    yaw_rate: np.ndarray,
    speed_xy: np.ndarray,
    goto_speed: np.ndarray,
    landing: np.ndarray,
    rtl_phase: np.ndarray,
    rtl_destination: np.ndarray,
    offboard: np.ndarray,
    manual: np.ndarray,
    task_flags: np.ndarray,
    mission_active: np.ndarray,
    mission_takeoff: np.ndarray,
    no_yaw: np.ndarray,
    tp: np.ndarray,
    events: np.ndarray,
    landed_state: np.ndarray,
) -> bool:
    """Every armed row's guidance for its mode (MISSION rows are written by their `Mission`
    before), then its setpoint scalars (yaw, yaw rate, speed limits, flags) and the landed state
    it is in (`landed_state`, MAV_LANDED_STATE); `events[i]` gets `TAKEOFF_DONE` (the row
    switched to HOLD) and `RTL_LANDING` bits. Disarmed rows: flag IDLE only. Returns whether any
    row has an event."""
    cruise = tp[T_CRUISE]
    any_event = False
    for i in range(mode.shape[0]):
        events[i] = 0
        s = sp[i]
        if not armed[i]:
            s[_S_FLAGS] = _FLAG_IDLE
            continue
        e = est[i]
        m = mode[i]
        mode_flags = 0
        if manual[i]:  # the sticks wrote this row's setpoint (`StackEngine._fly_sticks`)
            mode_flags = task_flags[i]
        elif m in (POSITION, HOLD):
            hold_row(s)
            yaw_rate[i] = 0.0
            speed_xy[i] = cruise if math.isnan(goto_speed[i]) else goto_speed[i]
        elif m == TAKEOFF:
            tz = takeoff_target[i, 2]
            hold_at_row(s, takeoff_target[i, 0], takeoff_target[i, 1], tz)
            yaw_rate[i] = 0.0
            speed_xy[i] = cruise
            if takeoff_done(e[2], tz):
                events[i] |= TAKEOFF_DONE
                mode[i] = m = HOLD
                landing[i] = False
        elif m == LAND:
            landing[i] = True
            down = descent_speed(home[i, 2] - e[2], tp[T_LAND_ALT1], tp[T_LAND_ALT2], tp[T_DOWN], tp[T_LAND_SPEED])
            if not valid[i]:
                descend_blind_row(s, e, down)
            else:
                descend_row(s, s[0], s[1], down)
            yaw_rate[i] = 0.0
            speed_xy[i] = cruise
        elif m == RTL:
            before = rtl_phase[i]
            if before != navigator.NONE:
                phase = navigator.rtl_row(before, e, rtl_destination[i], s, tp[T_RTL_ALT], tp[T_ALT_RAD],
                                          tp[T_ACC_RAD], tp[T_LAND_ALT1], tp[T_LAND_ALT2], tp[T_DOWN],
                                          tp[T_LAND_SPEED])  # fmt: skip
                rtl_phase[i] = phase
                yaw_rate[i] = 0.0
                speed_xy[i] = cruise
                if phase == navigator.LAND:
                    if before != navigator.LAND:
                        events[i] |= RTL_LANDING
                    landing[i] = True
        elif m == OFFBOARD:
            speed_xy[i] = tp[T_VEL_MAX]
            yaw[i], yaw_rate[i], mode_flags = navigator.offboard_row(offboard[i], e, s, yaw[i], yaw_rate[i])
        if events[i] != 0:
            any_event = True
        # does the row want to be airborne? (else a landed row idles on the ground)
        tz = s[2]
        if landing[i]:
            wants_air = False
        elif mode_flags & (_FLAG_ATTITUDE | _FLAG_RATES):  # a collective flown directly: up once it lifts
            wants_air = s[_S_THRUST] > LIFT_THRUST
        elif m == TAKEOFF:
            wants_air = True
        elif m == MISSION:
            wants_air = mission_active[i]
        elif math.isfinite(tz):
            wants_air = tz < e[2] - CLIMB_MARGIN
        else:
            wants_air = s[5] < -0.1
        flags = mode_flags
        if on_ground[i]:
            flags |= _FLAG_GROUNDED if wants_air else _FLAG_IDLE
        if not finite[i]:
            flags = _FLAG_IDLE
        s[_S_FLAGS] = flags
        if not manual[i]:  # (the sticks set a manual row's heading and speed limits themselves)
            if no_yaw[i]:  # re-allocated without yaw (it spins): no heading to chase, no yaw error to wrap
                s[_S_YAW] = math.nan
                s[_S_YAW_RATE] = 0.0
            else:
                s[_S_YAW] = yaw[i]
                s[_S_YAW_RATE] = yaw_rate[i]
            s[_S_SPEED_XY] = speed_xy[i]
            s[_S_SPEED_UP] = tp[T_TKO_SPEED] if m == TAKEOFF else tp[T_UP]
            s[_S_SPEED_DOWN] = tp[T_DOWN]
        if on_ground[i]:
            landed_state[i] = TAKING_OFF if wants_air else ON_GROUND
        elif m == TAKEOFF or (m == MISSION and mission_takeoff[i]):
            landed_state[i] = TAKING_OFF
        elif landing[i]:
            landed_state[i] = LANDING
        else:
            landed_state[i] = IN_AIR
    return any_event
