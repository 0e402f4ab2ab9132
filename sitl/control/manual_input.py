"""Sticks → setpoint rows, as PX4 flies MANUAL_CONTROL; the arm gesture and stick-loss detection.

PX4 sources, each cited at its function:
- `src/lib/mathlib/math/Functions.hpp`: `expo`, `deadzone`, `expo_deadzone`, `superexpo`;
- `src/modules/mavlink/mavlink_receiver.cpp` `handle_message_manual_control`: x → pitch, y → roll,
  r → yaw as value/1000, z → throttle = 2·z/1000 − 1 (here kept 0…1, `interface.Sticks`);
- `src/modules/flight_mode_manager/tasks/Utility/Sticks.cpp`: stick positions (pitch, roll,
  −throttle, yaw), throttle in −1…1 so that z is positive *down* (NED), expo + deadzone with
  MPC_XY_MAN_EXPO / MPC_Z_MAN_EXPO / MPC_YAW_EXPO and MPC_HOLD_DZ;
- `FlightTaskManualAltitude` (climb rate MPC_Z_VEL_MAX_UP/DN at full stick, altitude lock once the
  stick is centred and |v_z| < MPC_HOLD_MAX_Z, xy acceleration = stick · tan(MPC_MAN_TILT_MAX) · g
  rotated into the heading, yaw rate MPC_MAN_Y_MAX with heading lock when the yaw stick is centred);
- `FlightTaskManualPosition` (MPC_POS_MODE 0, "direct velocity": xy velocity = expo stick ·
  MPC_VEL_MANUAL in the heading frame; sticks centred ⇒ brake to zero velocity, then lock the
  position once the speed is below MPC_HOLD_MAX_XY — PX4's `_updateXYlock`);
- `src/modules/mc_att_control/mc_att_control_main.cpp` `generate_attitude_setpoint` (Stabilized:
  tilt = stick · MPC_MAN_TILT_MAX as an axis-angle, yaw integrated from the yaw stick at
  MPC_MAN_Y_MAX, thrust from `throttle_curve`: MPC_THR_CURVE 0 is piecewise linear through
  (0, MPC_MANTHR_MIN), (½, MPC_THR_HOVER), (1, MPC_THR_MAX), 1 is linear; the minimum is 0 landed);
- `src/modules/mc_rate_control/MulticopterRateControl.cpp` (Acro: rates = superexpo(stick) ·
  MC_ACRO_R/P/Y_MAX, pitch rate = −pitch stick, thrust = the raw throttle 0…1);
- `src/modules/manual_control/ManualControl.cpp` (the arm gesture: right stick centred
  |pitch|, |roll| < 0.1, throttle < −0.8 with yaw > 0.8 arms, yaw < −0.8 disarms, held
  COM_RC_ARM_HYST; MAN_ARM_GESTURE enables it) and `ManualControlSelector.cpp` (input valid for
  COM_RC_LOSS_T after its last sample; COM_RC_IN_MODE picks the source);
- `src/modules/commander/` failsafe: stick loss (once sticks were in use) → NAV_RCL_ACT, except in
  the modes COM_RCL_EXCEPT lists (bit 0 mission, 1 hold, 2 offboard).

COM_RC_IN_MODE here (no RC receiver exists in the simulation; MAVLink is the only source): 0 (RC
only) and 4 (stick input disabled) refuse MANUAL_CONTROL; 1 (MAVLink only), 2 (RC and MAVLink with
fallback) and 3 (RC or MAVLink, first kept — PX4's default) accept it; with 2 and 3 the first
sending system is kept until it is lost, then another may take over (`StickSelector`).

The mode functions write one vehicle's cascade setpoint row (`sitl.control.cascade` S_* columns, a
view: in place), as `navigator.guide_rtl` does, and return the mode bits to OR into S_FLAGS (the
caller keeps FLAG_IDLE / FLAG_GROUNDED). The lock state lives in the row itself, as in PX4: a NaN
target axis is unlocked, S_YAW NaN is a free heading (and in Stabilized, S_YAW carries PX4's
integrated `_man_yaw_sp`). Python on purpose (scalar, per row), like the navigator. `p` is the
parameter table's values (degrees as PX4 stores them). No I/O, no clock: `dt` is passed in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from sitl.control import cascade
from sitl.control.interface import Sticks
from sitl.control.offboard import Refusal
from sitl.model.quaternion import from_euler, to_euler

G = 9.80665  # PX4 CONSTANTS_ONE_G
INVALID_AXIS = 32767  # MAVLink MANUAL_CONTROL: INT16_MAX marks an axis invalid
NO_YAW = math.nan


# --- PX4 src/lib/mathlib/math/Functions.hpp -------------------------------------------------------


def _clamp(value: float, low: float, high: float) -> float:
    return min(max(value, low), high)


def expo(value: float, e: float) -> float:
    """(1 − e)·x + e·x³ with x and e clipped to [−1, 1] and [0, 1]."""
    x = _clamp(value, -1.0, 1.0)
    ec = _clamp(e, 0.0, 1.0)
    return (1.0 - ec) * x + ec * x * x * x


def deadzone(value: float, dz: float) -> float:
    """0 inside ±dz, rescaled linearly to reach ±1 at ±1 outside (dz clipped to [0, 0.99])."""
    x = _clamp(value, -1.0, 1.0)
    dzc = _clamp(dz, 0.0, 0.99)
    if abs(x) <= dzc:
        return 0.0
    return (x - math.copysign(dzc, x)) / (1.0 - dzc)


def expo_deadzone(value: float, e: float, dz: float) -> float:
    """`expo(deadzone(value, dz), e)`."""
    return expo(deadzone(value, dz), e)


def superexpo(value: float, e: float, g: float) -> float:
    """expo(x, e)·(1 − g)/(1 − |x|·g), g clipped to [0, 0.99]: sharper near full stick."""
    x = _clamp(value, -1.0, 1.0)
    gc = _clamp(g, 0.0, 0.99)
    return expo(x, e) * (1.0 - gc) / (1.0 - abs(x) * gc)


# --- MANUAL_CONTROL --------------------------------------------------------------------------------


def sticks_from_message(msg: object, source: int = 0) -> Sticks | Refusal:
    """MANUAL_CONTROL → `Sticks` (PX4 mavlink_receiver's scaling) from system `source`. x, y, r must
    be in ±1000 and z in 0…1000 (PX4's throttle convention); INT16_MAX marks an axis invalid: centred."""
    raw: dict[str, int | None] = {}
    for name, low in (("x", -1000), ("y", -1000), ("z", 0), ("r", -1000)):
        v = int(getattr(msg, name))
        if v == INVALID_AXIS:
            raw[name] = None
            continue
        if not low <= v <= 1000:
            return Refusal("manual control axis out of range", f"{name} = {v}")
        raw[name] = v
    buttons = int(getattr(msg, "buttons", 0)) & 0xFFFF | (int(getattr(msg, "buttons2", 0)) & 0xFFFF) << 16

    def axis(name: str, centre: float) -> float:
        v = raw[name]
        return centre if v is None else v / 1000.0

    return Sticks(x=axis("x", 0.0), y=axis("y", 0.0), z=axis("z", 0.5), r=axis("r", 0.0), buttons=buttons,
                  source=source)  # fmt: skip


def stick_positions(sticks: Sticks) -> tuple[float, float, float, float]:
    """PX4 Sticks: (pitch, roll, z down, yaw) in −1…1; z = −throttle, throttle = 2·z_stick − 1."""
    return sticks.x, sticks.y, -(2.0 * sticks.z - 1.0), sticks.r


def stick_positions_expo(sticks: Sticks, p: Mapping[str, float]) -> tuple[float, float, float, float]:
    """PX4 Sticks::getPositionExpo: expo + deadzone per axis (MPC_*_EXPO, MPC_HOLD_DZ)."""
    x, y, z, r = stick_positions(sticks)
    dz = p["MPC_HOLD_DZ"]
    return (
        expo_deadzone(x, p["MPC_XY_MAN_EXPO"], dz),
        expo_deadzone(y, p["MPC_XY_MAN_EXPO"], dz),
        expo_deadzone(z, p["MPC_Z_MAN_EXPO"], dz),
        expo_deadzone(r, p["MPC_YAW_EXPO"], dz),
    )


def _heading(row: np.ndarray, yaw: float) -> float:
    """PX4 `_rotateIntoHeadingFrame`: the yaw setpoint if there is one, else the current yaw."""
    y = float(row[cascade.S_YAW])
    return y if math.isfinite(y) else yaw


# --- the modes (one row, in place) ------------------------------------------------------------------


def _yaw_stick(row: np.ndarray, yaw_stick: float, yaw: float, p: Mapping[str, float]) -> None:
    """FlightTaskManualAltitude::_updateHeadingSetpoints: yaw rate from the stick; centred, the
    heading is locked where it is (once), as PX4's StickYaw."""
    rate = yaw_stick * math.radians(p["MPC_MAN_Y_MAX"])
    if abs(rate) > 0.0:
        row[cascade.S_YAW] = NO_YAW
        row[cascade.S_YAW_RATE] = rate
    else:
        if not math.isfinite(float(row[cascade.S_YAW])):
            row[cascade.S_YAW] = yaw
        row[cascade.S_YAW_RATE] = 0.0


def _altitude_stick(row: np.ndarray, z_stick: float, position: np.ndarray, velocity: np.ndarray,
                    p: Mapping[str, float]) -> None:  # fmt: skip
    """FlightTaskManualAltitude::_scaleSticks + _updateAltitudeLock (MPC_ALT_MODE 0)."""
    speed = p["MPC_Z_VEL_MAX_DN"] if z_stick > 0.0 else p["MPC_Z_VEL_MAX_UP"]
    row[cascade.S_VELOCITY + 2] = z_stick * speed
    hold = p["MPC_HOLD_MAX_Z"]
    stopped = hold <= 0.0 or abs(float(velocity[2])) < hold
    if z_stick == 0.0:
        if stopped and not math.isfinite(float(row[cascade.S_POSITION + 2])):
            row[cascade.S_POSITION + 2] = float(position[2])
    else:
        row[cascade.S_POSITION + 2] = math.nan
    row[cascade.S_ACCEL + 2] = 0.0
    row[cascade.S_SPEED_UP] = p["MPC_Z_VEL_MAX_UP"]
    row[cascade.S_SPEED_DOWN] = p["MPC_Z_VEL_MAX_DN"]


def position_mode(sticks: Sticks, position: np.ndarray, velocity: np.ndarray, yaw: float, row: np.ndarray,
                  p: Mapping[str, float]) -> int:  # fmt: skip
    """PX4 Position mode (FlightTaskManualPosition, MPC_POS_MODE 0): xy velocity from the sticks in
    the heading frame; centred ⇒ brake, then hold the position. Returns the mode bits (none)."""
    sx, sy, sz, sr = stick_positions_expo(sticks, p)
    _yaw_stick(row, sr, yaw, p)
    n = math.hypot(sx, sy)
    if n > 1.0:
        sx, sy = sx / n, sy / n
    heading = _heading(row, yaw)
    c, s = math.cos(heading), math.sin(heading)
    vx, vy = (c * sx - s * sy) * p["MPC_VEL_MANUAL"], (s * sx + c * sy) * p["MPC_VEL_MANUAL"]
    row[cascade.S_VELOCITY] = vx
    row[cascade.S_VELOCITY + 1] = vy
    row[cascade.S_ACCEL] = 0.0
    row[cascade.S_ACCEL + 1] = 0.0
    hold = p["MPC_HOLD_MAX_XY"]
    stopped = hold <= 0.0 or math.hypot(float(velocity[0]), float(velocity[1])) < hold
    locked = math.isfinite(float(row[cascade.S_POSITION]))
    if vx == 0.0 and vy == 0.0:
        if stopped and not locked:
            row[cascade.S_POSITION] = float(position[0])
            row[cascade.S_POSITION + 1] = float(position[1])
    else:
        row[cascade.S_POSITION] = math.nan
        row[cascade.S_POSITION + 1] = math.nan
    _altitude_stick(row, sz, position, velocity, p)
    row[cascade.S_SPEED_XY] = p["MPC_VEL_MANUAL"]
    return 0


def altitude_mode(sticks: Sticks, position: np.ndarray, velocity: np.ndarray, yaw: float, row: np.ndarray,
                  p: Mapping[str, float]) -> int:  # fmt: skip
    """PX4 Altitude mode (FlightTaskManualAltitude): the raw xy sticks are a horizontal
    acceleration stick · tan(MPC_MAN_TILT_MAX) · g in the heading frame (no position or velocity
    loop in xy: `cascade.FLAG_ACC_XY`), z and yaw as in Position mode. Returns FLAG_ACC_XY."""
    _, _, sz, sr = stick_positions_expo(sticks, p)
    _yaw_stick(row, sr, yaw, p)
    sx, sy = sticks.x, sticks.y
    n = math.hypot(sx, sy)
    if n > 1.0:
        sx, sy = sx / n, sy / n
    heading = _heading(row, yaw)
    c, s = math.cos(heading), math.sin(heading)
    k = math.tan(math.radians(p["MPC_MAN_TILT_MAX"])) * G
    row[cascade.S_POSITION] = math.nan
    row[cascade.S_POSITION + 1] = math.nan
    row[cascade.S_VELOCITY] = math.nan
    row[cascade.S_VELOCITY + 1] = math.nan
    row[cascade.S_ACCEL] = (c * sx - s * sy) * k
    row[cascade.S_ACCEL + 1] = (s * sx + c * sy) * k
    _altitude_stick(row, sz, position, velocity, p)
    row[cascade.S_SPEED_XY] = p["MPC_VEL_MANUAL"]
    return cascade.FLAG_ACC_XY


def throttle_curve(throttle: float, landed: bool, p: Mapping[str, float]) -> float:
    """mc_att_control `throttle_curve`: normalised collective for the throttle stick 0…1."""
    t = _clamp(throttle, 0.0, 1.0)
    low = 0.0 if landed else p["MPC_MANTHR_MIN"]
    high = p["MPC_THR_MAX"]
    if int(p["MPC_THR_CURVE"]) == 1:
        return low + t * (high - low)
    hover = p["MPC_THR_HOVER"]
    if t <= 0.5:
        return low + (hover - low) * (t / 0.5)
    return hover + (high - hover) * ((t - 0.5) / 0.5)


def stabilized_attitude(sticks: Sticks, yaw_sp: float, p: Mapping[str, float]) -> tuple[float, float, float, float]:
    """mc_att_control `generate_attitude_setpoint`'s attitude: the tilt stick · MPC_MAN_TILT_MAX as
    an axis-angle about (roll stick, −pitch stick), then the integrated heading `yaw_sp` plus the
    yaw that axis-angle implies."""
    tilt_max = math.radians(p["MPC_MAN_TILT_MAX"])
    ax, ay = sticks.y * tilt_max, -sticks.x * tilt_max
    angle = math.hypot(ax, ay)
    if angle > tilt_max:
        ax, ay = ax * tilt_max / angle, ay * tilt_max / angle
        angle = tilt_max
    if angle > 0.0:
        s = math.sin(angle / 2.0) / angle
        q = (math.cos(angle / 2.0), ax * s, ay * s, 0.0)
    else:
        q = (1.0, 0.0, 0.0, 0.0)
    roll, pitch, extra_yaw = to_euler(*q)
    return from_euler(roll, pitch, yaw_sp + extra_yaw)


def stabilized_mode(sticks: Sticks, yaw: float, landed: bool, dt: float, row: np.ndarray,
                    p: Mapping[str, float]) -> int:  # fmt: skip
    """PX4 Stabilized: attitude from the sticks (`stabilized_attitude`), the heading integrated at
    yaw stick · MPC_MAN_Y_MAX (held in S_YAW; NaN or landed: reset to the current yaw, as PX4),
    thrust from `throttle_curve`. Returns FLAG_ATTITUDE."""
    rate = sticks.r * math.radians(p["MPC_MAN_Y_MAX"])
    yaw_sp = float(row[cascade.S_YAW])
    if landed or not math.isfinite(yaw_sp):
        yaw_sp = yaw
    yaw_sp = math.remainder(yaw_sp + rate * dt, 2.0 * math.pi)
    row[cascade.S_YAW] = yaw_sp
    row[cascade.S_YAW_RATE] = rate
    row[cascade.S_ATTITUDE : cascade.S_ATTITUDE + 4] = stabilized_attitude(sticks, yaw_sp, p)
    row[cascade.S_THRUST] = throttle_curve(sticks.z, landed, p)
    return cascade.FLAG_ATTITUDE


def acro_rates(sticks: Sticks, p: Mapping[str, float]) -> tuple[float, float, float]:
    """MulticopterRateControl's Acro rates (rad/s FRD): superexpo stick · MC_ACRO_*_MAX."""
    e, g = p["MC_ACRO_EXPO"], p["MC_ACRO_SUPEXPO"]
    return (
        superexpo(sticks.y, e, g) * math.radians(p["MC_ACRO_R_MAX"]),
        superexpo(-sticks.x, e, g) * math.radians(p["MC_ACRO_P_MAX"]),
        superexpo(sticks.r, p["MC_ACRO_EXPO_Y"], p["MC_ACRO_SUPEXPOY"]) * math.radians(p["MC_ACRO_Y_MAX"]),
    )


def acro_mode(sticks: Sticks, row: np.ndarray, p: Mapping[str, float]) -> int:
    """PX4 Acro: body rates from the sticks, thrust = the raw throttle. Returns FLAG_RATES."""
    row[cascade.S_BODY_RATE : cascade.S_BODY_RATE + 3] = acro_rates(sticks, p)
    row[cascade.S_THRUST] = _clamp(sticks.z, 0.0, 1.0)
    row[cascade.S_YAW] = NO_YAW
    row[cascade.S_YAW_RATE] = 0.0
    return cascade.FLAG_RATES


# --- arming gesture, stick loss, source -----------------------------------------------------------

NO_GESTURE, ARM, DISARM = 0, 1, 2


@dataclass
class ArmGesture:
    """PX4 ManualControl's stick gesture with its hysteresis (COM_RC_ARM_HYST): `update` returns
    ARM or DISARM once, on the step the gesture has been held long enough, else NO_GESTURE.
    Whether the commander grants it is `gesture_refusal`'s."""

    arm_since: int | None = None
    disarm_since: int | None = None
    arm_fired: bool = False
    disarm_fired: bool = False

    def update(self, sticks: Sticks, time_us: int, p: Mapping[str, float]) -> int:
        if not int(p["MAN_ARM_GESTURE"]):
            self.arm_since = self.disarm_since = None
            self.arm_fired = self.disarm_fired = False
            return NO_GESTURE
        pitch, roll, _, yaw = stick_positions(sticks)
        throttle = 2.0 * sticks.z - 1.0
        centred = abs(pitch) < 0.1 and abs(roll) < 0.1
        low = throttle < -0.8
        hold_us = int(p["COM_RC_ARM_HYST"]) * 1000
        self.arm_since, self.arm_fired, arm = _held(centred and low and yaw > 0.8, self.arm_since, self.arm_fired,
                                                    time_us, hold_us)  # fmt: skip
        self.disarm_since, self.disarm_fired, disarm = _held(centred and low and yaw < -0.8, self.disarm_since,
                                                             self.disarm_fired, time_us, hold_us)  # fmt: skip
        return ARM if arm else DISARM if disarm else NO_GESTURE


def _held(active: bool, since: int | None, fired: bool, time_us: int, hold_us: int) -> tuple[int | None, bool, bool]:
    """PX4's systemlib::Hysteresis (false → true after `hold_us`), firing once per hold:
    (since, fired, fires now)."""
    if not active:
        return None, False, False
    since = time_us if since is None else since
    if not fired and time_us - since >= hold_us:
        return since, True, True
    return since, fired, False


MANUAL_MODES = ("position", "altitude", "stabilized", "acro")  # `interface.Mode` values flown from sticks


def gesture_refusal(action: int, mode: str, landed: bool) -> str | None:
    """PX4 commander on a stick gesture: arming only in a manual mode ("Not arming: switch to a
    manual mode first"), disarming only landed — or in Stabilized/Acro, where PX4 lets the pilot
    cut the motors. None when granted."""
    if action == ARM and mode not in MANUAL_MODES:
        return "Arming denied: switch to a manual mode first"
    if action == DISARM and not landed and mode not in ("stabilized", "acro"):
        return "Disarming denied: not landed"
    return None


def sticks_lost(last_us: int | None, time_us: int, p: Mapping[str, float]) -> bool:
    """ManualControlSelector: an input is valid for COM_RC_LOSS_T after its last sample. False when
    sticks were never in use (PX4 raises no stick-loss failsafe before the first input)."""
    if last_us is None:
        return False
    return time_us - last_us > round(p["COM_RC_LOSS_T"] * 1e6)


RCL_NONE, RCL_HOLD, RCL_RTL, RCL_LAND, RCL_TERMINATE, RCL_DISARM = 0, 1, 2, 3, 5, 6
_EXCEPT_BITS = {"mission": 1, "hold": 2, "offboard": 4}


def stick_loss_action(mode: str, p: Mapping[str, float]) -> int:
    """What PX4's commander does on stick loss in `mode`: NAV_RCL_ACT (RCL_* above), or RCL_NONE in a
    mode COM_RCL_EXCEPT excepts. Values PX4 does not define (4) act as RCL_NONE."""
    if int(p["COM_RCL_EXCEPT"]) & _EXCEPT_BITS.get(mode, 0):
        return RCL_NONE
    action = int(p["NAV_RCL_ACT"])
    return action if action in (RCL_HOLD, RCL_RTL, RCL_LAND, RCL_TERMINATE, RCL_DISARM) else RCL_NONE


@dataclass
class StickSelector:
    """ManualControlSelector for MAVLink-only sources (COM_RC_IN_MODE, module docstring): which
    sending system's MANUAL_CONTROL is used. `accept` says whether this sample is taken."""

    source: int | None = None
    last_us: int | None = None

    def accept(self, sender: int, time_us: int, p: Mapping[str, float]) -> bool:
        mode = int(p["COM_RC_IN_MODE"])
        if mode in (0, 4):
            return False
        if self.source is not None and self.source != sender and not sticks_lost(self.last_us, time_us, p):
            return False
        self.source, self.last_us = sender, time_us
        return True


def in_mode_refusal(p: Mapping[str, float]) -> str | None:
    """The text for a MANUAL_CONTROL that COM_RC_IN_MODE refuses outright (None: accepted)."""
    mode = int(p["COM_RC_IN_MODE"])
    if mode == 0:
        return "COM_RC_IN_MODE 0: RC only, MAVLink sticks ignored"
    if mode == 4:
        return "COM_RC_IN_MODE 4: stick input disabled"
    return None
