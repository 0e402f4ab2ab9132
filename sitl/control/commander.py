"""Commander: arming checks, auto-disarm and the battery failsafe levels, per row (PX4
`src/modules/commander`: the pre-arm checks of HealthAndArmingChecks, the auto-disarm of
Commander::checkForAutoDisarm (COM_DISARM_LAND / COM_DISARM_PRFLT), the battery warning levels
of the battery failsafe (BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR)).

Each part is one compiled kernel over the rows of `sitl.control.rows.StackRows` and answers with
per-row codes or masks; the one-vehicle facade (`FlightStack`) turns them into events and mode
changes, the batch path into masks over N vehicles.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.model.jit import njit

MAX_ARM_TILT = math.radians(30.0)  # PX4 COM_ARM_IMU/level check analogue

# arming check failures (bits of `arming_failures`), in the order the denial reports them
NO_POSITION, TILTED, NOT_LANDED, BATTERY_CRITICAL = 1, 2, 4, 8
ARMING_REASONS = {
    NO_POSITION: "Arming denied: no valid position estimate",
    TILTED: "Arming denied: vehicle tilted over 30 deg",
    NOT_LANDED: "Arming denied: vehicle not landed",
    BATTERY_CRITICAL: "Arming denied: battery critically low",
}

# auto-disarm reasons (`auto_disarm`)
KEEP, LANDED, NO_TAKEOFF = 0, 1, 2

# battery levels
BATTERY_OK, BATTERY_LOW, BATTERY_CRITICAL_LEVEL, BATTERY_EMERGENCY = 0, 1, 2, 3


@njit
def arming_failures(
    estimate: np.ndarray,
    valid: np.ndarray,
    landed: np.ndarray,
    remaining: np.ndarray,
    allow_without_position: bool,
    battery_critical: float,
    out: np.ndarray,
) -> None:
    """Per row, the bits of the pre-arm checks that fail (0: may arm) from this step's estimate."""
    cos_max = math.cos(MAX_ARM_TILT)
    for i in range(out.shape[0]):
        bits = 0
        finite = True
        for k in range(estimate.shape[1]):
            if not math.isfinite(estimate[i, k]):
                finite = False
        if (not valid[i] or not finite) and not allow_without_position:
            bits |= NO_POSITION
        if finite:
            x, y = estimate[i, 7], estimate[i, 8]
            if 1.0 - 2.0 * (x**2 + y**2) < cos_max:
                bits |= TILTED
        if not landed[i]:
            bits |= NOT_LANDED
        r = remaining[i]
        if math.isfinite(r) and r < battery_critical:
            bits |= BATTERY_CRITICAL
        out[i] = bits


def arming_reasons(bits: int) -> list[str]:
    """The denial texts of `arming_failures` bits, in check order."""
    return [text for bit, text in ARMING_REASONS.items() if bits & bit]


@njit
def battery_level(remaining: float, level: int, low: float, critical: float, emergency: float) -> int:
    """One vehicle's battery level now: `level` (the highest seen this flight; levels only rise,
    as PX4's warning does; arming resets them) raised to what the state of charge says (NaN: no
    battery, no change)."""
    if not math.isfinite(remaining):
        return level
    now = 3 if remaining < emergency else 2 if remaining < critical else 1 if remaining < low else 0
    return now if now > level else level


@njit
def disarm_reason(
    armed: bool,
    on_ground: bool,
    taken_off: bool,
    ground_since: int,
    armed_at: int,
    now: int,
    wait_landed_s: float,
    wait_preflight_s: float,
) -> int:
    """Why one vehicle disarms now: `LANDED` (on the ground COM_DISARM_LAND after a flight),
    `NO_TAKEOFF` (armed COM_DISARM_PRFLT without taking off; a negative wait disables either) or
    `KEEP`."""
    if not (armed and on_ground):
        return KEEP
    if taken_off:
        if wait_landed_s >= 0 and ground_since >= 0 and now - ground_since >= wait_landed_s * 1e6:
            return LANDED
        return KEEP
    if wait_preflight_s >= 0 and now - armed_at >= wait_preflight_s * 1e6:
        return NO_TAKEOFF
    return KEEP


@njit
def auto_disarm(
    armed: np.ndarray,
    on_ground: np.ndarray,
    taken_off: np.ndarray,
    ground_since: np.ndarray,
    armed_at: np.ndarray,
    now: int,
    wait_landed_s: float,
    wait_preflight_s: float,
    reason: np.ndarray,
) -> bool:
    """`disarm_reason` of every row into `reason`; whether any row disarms."""
    any_row = False
    for i in range(reason.shape[0]):
        reason[i] = disarm_reason(armed[i], on_ground[i], taken_off[i], ground_since[i], armed_at[i], now,
                                  wait_landed_s, wait_preflight_s)  # fmt: skip
        if reason[i] != KEEP:
            any_row = True
    return any_row


# failsafe triggers (bits of `failsafe_triggers`), handled in this order (PX4 commander's
# failsafe state machine: each trigger's action, unless a stronger one already runs)
ESTIMATE_LOST, BATTERY_ROSE, LINK_LOST, OFFBOARD_LOST, STICKS_LOST = 1, 2, 4, 8, 16
# the parameters `failsafe_triggers` reads, as one vector in this order
FAILSAFE_PARAMS = ("BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR", "COM_DL_LOSS_T", "COM_OF_LOSS_T", "COM_RC_LOSS_T")


@njit
def failsafe_triggers(
    armed: np.ndarray,
    on_ground: np.ndarray,
    valid: np.ndarray,
    finite: np.ndarray,
    mode: np.ndarray,
    land_mode: int,
    offboard_mode: int,
    remaining: np.ndarray,
    level: np.ndarray,
    gcs_at: np.ndarray,
    gcs_lost: np.ndarray,
    offboard_at: np.ndarray,
    sticks_at: np.ndarray,
    sticks_lost: np.ndarray,
    params: np.ndarray,
    now: int,
    out: np.ndarray,
) -> bool:
    """Per armed row, the failsafe triggers of this step (bits into `out`; whether any fired):
    the position estimate lost in flight (not already landing: PX4's Descend), a battery level
    that rose (`battery_level`, raised in place), the ground-station link silent for
    COM_DL_LOSS_T (only once heard; NAV_DLL_ACT), offboard setpoints older than COM_OF_LOSS_T in
    OFFBOARD, sticks silent for COM_RC_LOSS_T (only once in use; NAV_RCL_ACT).
    `params`: the values of `FAILSAFE_PARAMS`. The caller takes the actions, in bit
    order, with the mode as each leaves it."""
    low, critical, emergency = params[0], params[1], params[2]
    link_loss_us, offboard_loss_us, sticks_loss_us = params[3] * 1e6, params[4] * 1e6, params[5] * 1e6
    fired = False
    for i in range(out.shape[0]):
        bits = 0
        if armed[i]:
            if not on_ground[i] and (not valid[i] or not finite[i]) and mode[i] != land_mode:
                bits |= ESTIMATE_LOST
            now_level = battery_level(remaining[i], level[i], low, critical, emergency)
            if now_level > level[i]:
                level[i] = now_level
                bits |= BATTERY_ROSE
            if gcs_at[i] >= 0 and not gcs_lost[i] and now - gcs_at[i] > link_loss_us:
                bits |= LINK_LOST
            if mode[i] == offboard_mode and not offboard_fresh(offboard_at[i], now, offboard_loss_us):
                bits |= OFFBOARD_LOST
            if sticks_at[i] >= 0 and not sticks_lost[i] and now - sticks_at[i] > sticks_loss_us:
                bits |= STICKS_LOST
        out[i] = bits
        fired = fired or bits != 0
    return fired


@njit
def offboard_fresh(offboard_at: int, now: int, offboard_loss_us: float) -> bool:
    """An offboard setpoint came within COM_OF_LOSS_T (`offboard_at` < 0: none ever came)."""
    return offboard_at >= 0 and now - offboard_at <= offboard_loss_us
