"""The stack's parameters: PX4 names where PX4 has one, an ordered fixed table, live effect.

Units differ from PX4 where the cascade does (documented per parameter): the rate and attitude
gains command angular *acceleration* (rad/s² per rad/s, per rad), so they mean a bandwidth and
are vehicle independent; PX4's MC_*RATE_* are normalised torques that depend on the airframe.
The velocity gains (MPC_*_VEL_*_ACC) already are accelerations in PX4 and keep PX4's defaults.
Angles are in degrees as in PX4 and converted once when set.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sitl.control import cascade
from sitl.control.interface import ACCEPTED, Outcome, Parameter, Result

Apply = Callable[[str, float], None]


@dataclass(frozen=True)
class Spec:
    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str
    kind: str = "float"
    column: int = -1  # cascade gain column (−1: read by the stack's logic)
    scale: float = 1.0  # gain = value × scale (degrees → radians)


DEG = math.pi / 180.0


def _rate(axis: str, base: int, p: float, i: float, d: float) -> list[Spec]:
    a = axis.upper()
    return [
        Spec(f"MC_{a}RATE_P", p, 0.0, 500.0, "1/s", f"{axis} rate P: rad/s² per rad/s (≈ rate-loop bandwidth)",
             column=cascade.G_RATE + base * 4 + 0),
        Spec(f"MC_{a}RATE_I", i, 0.0, 1000.0, "1/s²", f"{axis} rate I: rad/s² per rad of integrated error",
             column=cascade.G_RATE + base * 4 + 1),
        Spec(f"MC_{a}RATE_D", d, 0.0, 5.0, "", f"{axis} rate D: rad/s² per rad/s² (on the measured rate)",
             column=cascade.G_RATE + base * 4 + 2),
        Spec(f"MC_{a}RATE_FF", 0.0, 0.0, 100.0, "1/s", f"{axis} rate feed-forward: rad/s² per rad/s of setpoint",
             column=cascade.G_RATE + base * 4 + 3),
    ]


SPECS: tuple[Spec, ...] = (
    # body-rate loop (angular-acceleration units; the torque is J α + ω × J ω)
    *_rate("roll", 0, 18.0, 12.0, 0.08),
    *_rate("pitch", 1, 18.0, 12.0, 0.08),
    *_rate("yaw", 2, 8.0, 4.0, 0.0),
    Spec("MC_RATE_I_LIM", 20.0, 0.0, 500.0, "rad/s²", "bound of each rate integral's contribution (own)",
         column=cascade.G_RATE_INT_LIM),
    Spec("IMU_DGYRO_CUTOFF", 30.0, 0.0, 1000.0, "Hz", "low-pass of the rate derivative for D (0: none)",
         column=cascade.G_DTERM_CUTOFF),
    Spec("MC_MOTOR_LEAD", 1.0, 0.0, 1.5, "", "motor-lag inversion: ask τ·Ω̇ ahead, τ = vehicle's time constant (own)",
         column=cascade.G_MOTOR_LEAD),
    Spec("MPC_DRAG_FF", 1.0, 0.0, 2.0, "", "rotor-drag feed-forward, fraction of the vehicle model's drag (own)",
         column=cascade.G_DRAG_FF),
    # attitude loop
    Spec("MC_ROLL_P", 6.0, 0.0, 30.0, "1/s", "roll attitude P: rad/s per rad", column=cascade.G_ROLL_P),
    Spec("MC_PITCH_P", 6.0, 0.0, 30.0, "1/s", "pitch attitude P: rad/s per rad", column=cascade.G_PITCH_P),
    Spec("MC_YAW_P", 2.8, 0.0, 10.0, "1/s", "yaw attitude P: rad/s per rad", column=cascade.G_YAW_P),
    Spec("MC_YAW_WEIGHT", 0.4, 0.0, 1.0, "", "yaw weight of the attitude error (tilt first)",
         column=cascade.G_YAW_WEIGHT),
    Spec("MC_ROLLRATE_MAX", 220.0, 0.0, 1800.0, "deg/s", "roll and pitch rate limit", column=cascade.G_RATE_MAX_RP,
         scale=DEG),
    Spec("MC_YAWRATE_MAX", 200.0, 0.0, 1800.0, "deg/s", "yaw rate limit", column=cascade.G_RATE_MAX_YAW, scale=DEG),
    # position and velocity loops
    Spec("MPC_XY_P", 0.95, 0.0, 5.0, "1/s", "horizontal position P", column=cascade.G_XY_P),
    Spec("MPC_Z_P", 1.0, 0.0, 5.0, "1/s", "vertical position P", column=cascade.G_Z_P),
    Spec("MPC_XY_VEL_P_ACC", 1.8, 0.0, 20.0, "1/s", "horizontal velocity P: m/s² per m/s", column=cascade.G_XY_VEL_P),
    Spec("MPC_XY_VEL_I_ACC", 0.4, 0.0, 60.0, "1/s²", "horizontal velocity I", column=cascade.G_XY_VEL_I),
    Spec("MPC_XY_VEL_D_ACC", 0.2, 0.0, 2.0, "", "horizontal velocity D", column=cascade.G_XY_VEL_D),
    Spec("MPC_Z_VEL_P_ACC", 4.0, 0.0, 20.0, "1/s", "vertical velocity P", column=cascade.G_Z_VEL_P),
    Spec("MPC_Z_VEL_I_ACC", 2.0, 0.0, 60.0, "1/s²", "vertical velocity I", column=cascade.G_Z_VEL_I),
    Spec("MPC_Z_VEL_D_ACC", 0.0, 0.0, 2.0, "", "vertical velocity D", column=cascade.G_Z_VEL_D),
    Spec("MPC_VEL_I_LIM", 4.0, 0.0, 20.0, "m/s²", "bound of the velocity integral's contribution (own)",
         column=cascade.G_VEL_INT_LIM),
    Spec("MPC_VELD_LP", 5.0, 0.0, 100.0, "Hz", "low-pass of the velocity derivative for D",
         column=cascade.G_VEL_D_CUTOFF),
    Spec("MPC_ACC_HOR", 3.0, 0.5, 15.0, "m/s²", "horizontal braking acceleration toward a target",
         column=cascade.G_ACC_XY),
    Spec("MPC_ACC_DOWN_MAX", 3.0, 0.5, 15.0, "m/s²", "vertical braking acceleration toward a target",
         column=cascade.G_ACC_Z),
    Spec("MPC_TILTMAX_AIR", 45.0, 20.0, 89.0, "deg", "maximum tilt", column=cascade.G_TILT_MAX, scale=DEG),
    Spec("MPC_THR_MIN", 0.05, 0.02, 0.5, "", "minimum collective, fraction of the maximum (PX4 0.12 is of its "
         "normalised thrust; 0.05 keeps a T/W 5.7 hexarotor able to descend)", column=cascade.G_THR_MIN),
    Spec("MPC_THR_MAX", 1.0, 0.5, 1.0, "", "maximum collective, fraction of the maximum", column=cascade.G_THR_MAX),
    Spec("MPC_THR_HOVER", 0.5, 0.05, 0.95, "", "hover command (derived from the vehicle; setting it scales the "
         "mass the controller assumes, as a mis-set PX4 hover thrust would)"),
    # speeds and modes
    Spec("MPC_XY_CRUISE", 5.0, 0.5, 20.0, "m/s", "horizontal speed in missions, goto and RTL"),
    Spec("MPC_XY_VEL_MAX", 12.0, 0.5, 20.0, "m/s", "horizontal speed limit (offboard)"),
    Spec("MPC_Z_VEL_MAX_UP", 3.0, 0.5, 8.0, "m/s", "climb speed limit"),
    Spec("MPC_Z_VEL_MAX_DN", 1.5, 0.5, 4.0, "m/s", "descent speed limit"),
    Spec("MPC_TKO_SPEED", 1.5, 0.5, 5.0, "m/s", "takeoff climb speed"),
    Spec("MPC_LAND_SPEED", 0.7, 0.2, 3.0, "m/s", "landing descent speed below MPC_LAND_ALT2"),
    Spec("MPC_LAND_ALT1", 10.0, 0.0, 122.0, "m", "above this, descend at MPC_Z_VEL_MAX_DN"),
    Spec("MPC_LAND_ALT2", 5.0, 0.0, 122.0, "m", "below this, descend at MPC_LAND_SPEED"),
    Spec("MIS_TAKEOFF_ALT", 2.5, 0.5, 100.0, "m", "takeoff altitude above the takeoff point"),
    Spec("RTL_RETURN_ALT", 60.0, 0.0, 500.0, "m", "RTL climbs to this altitude above home first"),
    Spec("NAV_ACC_RAD", 2.0, 0.05, 200.0, "m", "default waypoint acceptance radius (horizontal)"),
    Spec("NAV_MC_ALT_RAD", 0.8, 0.05, 10.0, "m", "waypoint acceptance (vertical)"),
    Spec("COM_DISARM_LAND", 2.0, -1.0, 20.0, "s", "disarm this long after landing (< 0: never)"),
    Spec("COM_DISARM_PRFLT", 10.0, -1.0, 60.0, "s", "disarm if no takeoff this long after arming (< 0: never)"),
    Spec("COM_DL_LOSS_T", 10.0, 1.0, 300.0, "s", "ground-station link loss timeout"),
    Spec("NAV_DLL_ACT", 2.0, 0.0, 3.0, "", "link-loss action: 0 none, 1 hold, 2 RTL, 3 land", kind="int32"),
    Spec("COM_OF_LOSS_T", 1.0, 0.0, 60.0, "s", "offboard setpoint loss timeout"),
    Spec("COM_ARM_WO_GPS", 0.0, 0.0, 1.0, "", "1: allow arming without a valid position estimate", kind="int32"),
    Spec("BAT_LOW_THR", 0.15, 0.12, 0.5, "", "low battery warning (state of charge)"),
    Spec("BAT_CRIT_THR", 0.07, 0.05, 0.25, "", "critical battery: RTL"),
    Spec("BAT_EMERGEN_THR", 0.05, 0.03, 0.1, "", "emergency battery: land"),
    # motor failure (PX4 FailureDetector + ControlAllocator; sitl.control.failure). Appended at the
    # end so that every earlier parameter keeps its index.
    Spec("FD_ACT_EN", 1.0, 0.0, 1.0, "", "1: detect motor failures from ESC telemetry (rotor speed)", kind="int32"),
    Spec("FD_ACT_MOT_THR", 0.2, 0.0, 1.0, "", "motor failure check only above this actuator command"),
    Spec("FD_ACT_MOT_TOUT", 100.0, 10.0, 10000.0, "ms", "under-speed this long flags the motor failed",
         kind="int32"),
    Spec("FD_ACT_MOT_SPD", 0.5, 0.05, 0.95, "", "under-speed: measured below this fraction of the speed the "
         "command asks for, lagged by the rotor time constant (own; PX4 compares current, FD_ACT_MOT_C2T)"),
    Spec("CA_FAILURE_MODE", 1.0, 0.0, 1.0, "", "0: ignore motor failures, 1: remove the failed motor from the "
         "allocation and re-invert (PX4's default is 0)", kind="int32"),
    # the filter estimator's height fusion (EKF2's names; read when the estimator starts, as PX4 reads
    # them at boot). The built-in default is the baro; PX4's EKF2_HGT_REF default is 1 (GNSS).
    Spec("EKF2_HGT_REF", 0.0, 0.0, 1.0, "", "filter estimator height reference: 0 baro, 1 GNSS (PX4's default)",
         kind="int32"),
    Spec("EKF2_BARO_NOISE", 3.5, 0.01, 15.0, "m", "baro height σ the filter weighs GNSS height against"),
    Spec("EKF2_GPS_P_NOISE", 0.5, 0.01, 10.0, "m", "minimum GNSS position σ (height: 1.5 ×)"),
    # manual control (issue 15): stick shaping, arm gesture and stick loss (sitl.control.manual_input),
    # PX4's names and defaults (mc_pos_control / mc_att_control / mc_rate_control / commander params).
    Spec("MPC_MAN_TILT_MAX", 35.0, 1.0, 90.0, "deg", "maximum tilt from the sticks (Altitude, Stabilized)"),
    Spec("MPC_MAN_Y_MAX", 150.0, 0.0, 400.0, "deg/s", "yaw rate at full yaw stick (Position, Altitude, Stabilized)"),
    Spec("MPC_VEL_MANUAL", 10.0, 3.0, 20.0, "m/s", "horizontal speed at full stick in Position mode"),
    Spec("MPC_HOLD_DZ", 0.1, 0.0, 1.0, "", "stick deadzone of Position and Altitude modes"),
    Spec("MPC_XY_MAN_EXPO", 0.6, 0.0, 1.0, "", "horizontal stick expo (Position mode)"),
    Spec("MPC_Z_MAN_EXPO", 0.6, 0.0, 1.0, "", "throttle stick expo (Position and Altitude modes)"),
    Spec("MPC_YAW_EXPO", 0.6, 0.0, 1.0, "", "yaw stick expo (Position and Altitude modes)"),
    Spec("MPC_HOLD_MAX_XY", 0.8, 0.0, 3.0, "m/s", "sticks centred: lock the position below this speed"),
    Spec("MPC_HOLD_MAX_Z", 0.6, 0.0, 3.0, "m/s", "throttle centred: lock the altitude below this climb rate"),
    Spec("MPC_MANTHR_MIN", 0.08, 0.0, 1.0, "", "minimum collective in Stabilized mode (in the air)"),
    Spec("MPC_THR_CURVE", 0.0, 0.0, 1.0, "", "Stabilized throttle: 0 hover at mid stick, 1 linear", kind="int32"),
    Spec("MC_ACRO_R_MAX", 720.0, 0.0, 1800.0, "deg/s", "Acro roll rate at full stick"),
    Spec("MC_ACRO_P_MAX", 720.0, 0.0, 1800.0, "deg/s", "Acro pitch rate at full stick"),
    Spec("MC_ACRO_Y_MAX", 540.0, 0.0, 1800.0, "deg/s", "Acro yaw rate at full stick"),
    Spec("MC_ACRO_EXPO", 0.69, 0.0, 1.0, "", "Acro roll/pitch expo"),
    Spec("MC_ACRO_EXPO_Y", 0.69, 0.0, 1.0, "", "Acro yaw expo"),
    Spec("MC_ACRO_SUPEXPO", 0.7, 0.0, 0.95, "", "Acro roll/pitch super-expo"),
    Spec("MC_ACRO_SUPEXPOY", 0.7, 0.0, 0.95, "", "Acro yaw super-expo"),
    Spec("MAN_ARM_GESTURE", 1.0, 0.0, 1.0, "", "1: arm/disarm by throttle low + yaw right/left", kind="int32"),
    Spec("COM_RC_ARM_HYST", 1000.0, 100.0, 1500.0, "ms", "hold the arm/disarm gesture this long", kind="int32"),
    Spec("COM_RC_LOSS_T", 0.5, 0.0, 35.0, "s", "manual control loss timeout"),
    Spec("NAV_RCL_ACT", 2.0, 0.0, 6.0, "", "manual control loss action: 0 none, 1 hold, 2 RTL, 3 land, 5 terminate, "
         "6 disarm", kind="int32"),
    Spec("COM_RCL_EXCEPT", 0.0, 0.0, 7.0, "", "no stick-loss failsafe in: bit 0 mission, 1 hold, 2 offboard",
         kind="int32"),
    Spec("COM_RC_IN_MODE", 3.0, 0.0, 4.0, "", "stick source: 0 RC only, 1 MAVLink only, 2 RC + MAVLink fallback, "
         "3 first kept, 4 none", kind="int32"),
    Spec("COM_OBL_RC_ACT", 0.0, 0.0, 7.0, "", "offboard loss with sticks: 0 position, 1 altitude, 2 manual (as "
         "stabilized), 3 RTL, 4 land, 5 hold, 6 terminate, 7 disarm", kind="int32"),
    # missions as PX4 flies them (issue 15; PX4 navigator's mission_params.c)
    Spec("MIS_YAWMODE", 1.0, 0.0, 3.0, "", "mission heading: 0 as set by the waypoint, 1 towards the waypoint, "
         "2 towards home, 3 away from home", kind="int32"),
    # geofence and rally (issue 15): PX4 navigator geofence_params.c and rtl_params.yaml, PX4's
    # defaults; read by sitl.control.geofence and sitl.control.rally
    Spec("GF_ACTION", 2.0, 0.0, 5.0, "", "fence breach: 0 none, 1 warning, 2 hold, 3 return, 4 terminate (here: "
         "disarm), 5 land", kind="int32"),
    Spec("GF_MAX_HOR_DIST", 0.0, 0.0, 10000.0, "m", "max horizontal distance from home (0: no limit)"),
    Spec("GF_MAX_VER_DIST", 0.0, 0.0, 10000.0, "m", "max height above home (0: no limit)"),
    Spec("GF_PREDICT", 0.0, 0.0, 1.0, "", "1: check the braking point ahead, not the position (PX4 1.14/1.15)",
         kind="int32"),
    Spec("GF_SOURCE", 0.0, 0.0, 1.0, "", "fence position source: 0 the estimate, 1 GNSS", kind="int32"),
    Spec("RTL_TYPE", 0.0, 0.0, 6.0, "", "return destination: 0 home or rally point, 1 mission landing or rally, "
         "3 closest, 5 rally only (2, 4: home; 6: as 0)", kind="int32"),
)


class ParameterTable:
    """Implements `interface.Parameters`: fixed order, range/kind checked, applied at once."""

    def __init__(self, overrides: dict[str, float] | None = None, apply: Apply | None = None) -> None:
        self._params = [
            Parameter(s.name, float(s.default), s.kind, s.minimum, s.maximum, s.description, s.unit) for s in SPECS
        ]
        self._specs = {s.name: s for s in SPECS}
        self._index = {p.name: i for i, p in enumerate(self._params)}
        self._apply = apply
        self.values: dict[str, float] = {p.name: p.value for p in self._params}
        for name, value in (overrides or {}).items():
            outcome = self.set(name, value)
            if not outcome.accepted:
                raise ValueError(outcome.reason)

    def bind(self, apply: Apply) -> None:
        """Route every (current and future) value to `apply(name, value)`."""
        self._apply = apply
        for p in self._params:
            apply(p.name, p.value)

    def spec(self, name: str) -> Spec:
        return self._specs[name]

    def __len__(self) -> int:
        return len(self._params)

    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def get(self, name: str) -> Parameter | None:
        i = self._index.get(name, -1)
        return self._params[i] if i >= 0 else None

    def by_index(self, index: int) -> Parameter | None:
        return self._params[index] if 0 <= index < len(self._params) else None

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def set(self, name: str, value: float) -> Outcome:
        """Range- and kind-checked; NaN/inf refused; int32 values must be whole numbers."""
        i = self._index.get(name, -1)
        if i < 0:
            return Outcome(Result.DENIED, f"Unknown parameter {name}"[:50])
        p = self._params[i]
        try:
            v = float(value)
        except (TypeError, ValueError):
            return Outcome(Result.DENIED, f"{name}: not a number")
        if not math.isfinite(v):
            return Outcome(Result.DENIED, f"{name}: value must be finite")
        if p.kind == "int32" and v != round(v):
            return Outcome(Result.DENIED, f"{name}: integer expected")
        if not p.minimum <= v <= p.maximum:
            return Outcome(Result.DENIED, f"{name}: {v:g} outside [{p.minimum:g}, {p.maximum:g}]"[:50])
        p.value = v
        self.values[name] = v
        if self._apply is not None:
            self._apply(name, v)
        return ACCEPTED
