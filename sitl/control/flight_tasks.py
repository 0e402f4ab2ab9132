"""Flight tasks: the setpoints of the hold, takeoff and land tasks (PX4 `src/modules/
flight_mode_manager/tasks`: FlightTaskAuto's braking point on loiter entry, the land speed
profile of FlightTaskAuto/Descend, Descend without a position estimate).

Compiled functions of one row (`hold_row`, `descend_row`, …) that `flight_mode_manager.guide_rows` calls for
every row in the mode that uses them, and the mission (`mission_runner`) for its items, so one
vehicle and N vehicles compute the same bits. They write the cascade's setpoint row in place (its
target, velocity and acceleration columns); the caller keeps the scalars (yaw rate, speed limit).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control import cascade
from sitl.model.jit import njit

_SP, _SV, _SA = cascade.S_POSITION, cascade.S_VELOCITY, cascade.S_ACCEL


@njit
def descent_speed(altitude: float, alt_high: float, alt_low: float, fast: float, slow: float) -> float:
    """PX4's land speed profile at `altitude` above home (there is no terrain model):
    `fast` (MPC_Z_VEL_MAX_DN) above `alt_high` (MPC_LAND_ALT1), `slow` (MPC_LAND_SPEED) below
    `alt_low` (MPC_LAND_ALT2), linear between."""
    if altitude <= alt_low or alt_high <= alt_low:
        return slow if altitude <= alt_low else fast
    if altitude >= alt_high:
        return fast
    return slow + (fast - slow) * (altitude - alt_low) / (alt_high - alt_low)


def braking_point(
    position: np.ndarray, velocity: np.ndarray, acc_horizontal: float, acc_down: float
) -> np.ndarray | None:
    """Where a vehicle can stop at `acc_horizontal` (MPC_ACC_HOR) / `acc_down` (MPC_ACC_DOWN_MAX)
    from its velocity (PX4's loiter entry): holding the current position instead would pull a
    moving vehicle back. None when position or velocity is not finite (keep the old target).
    Python's `math.hypot` on purpose: the same bits for one vehicle and for each of N rows."""
    p = np.asarray(position, dtype=float)
    v = np.asarray(velocity, dtype=float)
    if not (p.shape == (3,) and v.shape == (3,) and bool(np.all(np.isfinite(p))) and bool(np.all(np.isfinite(v)))):
        return None
    out = p.copy()
    out[0:2] += v[0:2] * (math.hypot(v[0], v[1]) / (2.0 * acc_horizontal))
    out[2] += v[2] * abs(v[2]) / (2.0 * acc_down)
    return out


@njit
def hold_row(sp: np.ndarray) -> None:
    """Hold the row's target as it is: no velocity or acceleration feed-forward."""
    for k in range(3):
        sp[_SV + k] = 0.0
        sp[_SA + k] = 0.0


@njit
def hold_at_row(sp: np.ndarray, north: float, east: float, down: float) -> None:
    """Hold at (north, east, down): a takeoff target, a mission item."""
    sp[_SP] = north
    sp[_SP + 1] = east
    sp[_SP + 2] = down
    hold_row(sp)


@njit
def descend_row(sp: np.ndarray, north: float, east: float, speed_down: float) -> None:
    """Land at (north, east): horizontal position held, the height velocity-controlled at the
    land speed profile's `speed_down` (`descent_speed`)."""
    sp[_SP] = north
    sp[_SP + 1] = east
    sp[_SP + 2] = math.nan
    sp[_SV] = 0.0
    sp[_SV + 1] = 0.0
    sp[_SV + 2] = speed_down
    for k in range(3):
        sp[_SA + k] = 0.0


@njit
def descend_blind_row(sp: np.ndarray, est: np.ndarray, speed_down: float) -> None:
    """Land without a position estimate (PX4's Descend): no horizontal position or velocity
    feedback — a dead-reckoned position runs away within seconds and chasing it (or its drifting
    velocity) flies the vehicle off — so the horizontal velocity setpoint follows the estimate:
    the vehicle levels and drifts with its momentum and the wind; the land speed profile runs on
    the baro-aided height. Position control resumes where it is once the estimate is valid again."""
    for k in range(3):
        sp[_SP + k] = math.nan
        sp[_SA + k] = 0.0
    sp[_SV] = est[3]
    sp[_SV + 1] = est[4]
    sp[_SV + 2] = speed_down


@njit
def takeoff_done(down: float, target_down: float) -> bool:
    """The takeoff reached its altitude: within 10 % of the climb (at least 0.1 m)."""
    return abs(down - target_down) < 0.1 * max(1.0, -target_down)
