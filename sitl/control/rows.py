"""`StackRows`: N vehicles' flight-stack state as (N, …) arrays, the one structure the stack's
parts (`land_detector`, `commander`, `flight_tasks`, `navigator`, `failure_detector`, the
`cascade`) read and write in place.

Why: the same compiled parts serve one vehicle (`FlightStack`, one row) and N (the batch path):
`sitl.control.engine.StackEngine` steps them over these rows, so the two cannot drift. A row is a
vehicle; the columns of `estimate`/`setpoint`/`gains`/`vehicle`/`rotors`/`state`/`diagnostics` are
`sitl.control.cascade`'s (the setpoint row's target, velocity and acceleration are what the flight
tasks write); `offboard` holds the last external setpoint (NaN: that part not given).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from sitl.control import cascade
from sitl.control.interface import LandedState, Mode
from sitl.vehicle import Vehicle

NO_TIME = -1  # `ground_since` of a row that is not on the ground; a link never heard (`gcs_at`, `offboard_at`)

# a row's mode as an integer (the kernels compare these): the position of the `Mode` member
MODES: tuple[Mode, ...] = tuple(Mode)
POSITION, HOLD, TAKEOFF, MISSION, RTL, LAND, OFFBOARD, ALTITUDE, STABILIZED, ACRO = (MODES.index(m) for m in (
    Mode.POSITION, Mode.HOLD, Mode.TAKEOFF, Mode.MISSION, Mode.RTL, Mode.LAND, Mode.OFFBOARD, Mode.ALTITUDE,
    Mode.STABILIZED, Mode.ACRO))  # fmt: skip
STICK_MODES = (ALTITUDE, STABILIZED, ACRO)  # flown from sticks only (POSITION: from sticks when they come)
ON_GROUND, IN_AIR, TAKING_OFF, LANDING = (int(s) for s in (
    LandedState.ON_GROUND, LandedState.IN_AIR, LandedState.TAKEOFF, LandedState.LANDING))  # fmt: skip

# offboard columns: position, velocity, acceleration (per axis), yaw, yaw rate; SET_ATTITUDE_TARGET's
# attitude wxyz, body rates and collective thrust (NaN: not given)
O_POSITION, O_VELOCITY, O_ACCEL, O_YAW, O_YAW_RATE = 0, 3, 6, 9, 10
O_ATTITUDE, O_BODY_RATE, O_THRUST, O_SIZE = 11, 15, 18, 19


@dataclass
class StackRows:
    """One row per vehicle. Commander and land detector state, then the cascade's rows."""

    armed: np.ndarray  # (N,) bool
    armed_at: np.ndarray  # (N,) int64 µs: when the row armed (auto-disarm without takeoff)
    on_ground: np.ndarray  # (N,) bool: the land detector's verdict (PX4 vehicle_land_detected.landed)
    ground_since: np.ndarray  # (N,) int64 µs: when it last touched down (NO_TIME while flying)
    taken_off: np.ndarray  # (N,) bool: left the ground since arming
    battery_level: np.ndarray  # (N,) int64: 0 ok, 1 low, 2 critical, 3 emergency (the highest seen)
    valid: np.ndarray  # (N,) bool: this step's estimate has position aiding
    landed: np.ndarray  # (N,) bool: this step's estimate says ground contact
    finite: np.ndarray  # (N,) bool: this step's estimate row is all finite
    remaining: np.ndarray  # (N,) float: this step's battery state of charge (NaN: none)
    mode: np.ndarray  # (N,) int64: `MODES` index
    landed_state: np.ndarray  # (N,) int64: MAV_LANDED_STATE
    home: np.ndarray  # (N, 3) NED
    yaw: np.ndarray  # (N,) rad: the heading setpoint (NaN: none)
    yaw_rate: np.ndarray  # (N,) rad/s
    speed_xy: np.ndarray  # (N,) m/s: the horizontal speed limit of the setpoint
    goto_speed: np.ndarray  # (N,) m/s: a goto's requested speed (NaN: cruise)
    takeoff_target: np.ndarray  # (N, 3) NED
    landing: np.ndarray  # (N,) bool: descending to land (LAND, RTL's or a mission's landing)
    rtl_phase: np.ndarray  # (N,) int64: `navigator` RTL phase
    rtl_destination: np.ndarray  # (N, 3) NED: where RTL returns to and lands (home, or a rally point)
    guided: np.ndarray  # (N,) bool: flying a target a request gave (takeoff, goto): ArduCopter's GUIDED
    mission_active: np.ndarray  # (N,) bool: MISSION with an active mission (it wants to fly)
    mission_takeoff: np.ndarray  # (N,) bool: the mission flies its takeoff item
    offboard: np.ndarray  # (N, O_SIZE)
    offboard_at: np.ndarray  # (N,) int64 µs: when the last offboard setpoint came (NO_TIME: never)
    gcs_at: np.ndarray  # (N,) int64 µs: the last ground-station heartbeat (NO_TIME: never)
    gcs_lost: np.ndarray  # (N,) bool
    sticks_at: np.ndarray  # (N,) int64 µs: the last MANUAL_CONTROL taken (NO_TIME: never)
    sticks_lost: np.ndarray  # (N,) bool: sticks were in use and stopped (COM_RC_LOSS_T)
    manual: np.ndarray  # (N,) bool: the sticks fly the row this step (its setpoint row is theirs)
    task_flags: np.ndarray  # (N,) int64: the cascade mode flags the row's sticks asked for
    fence_rules: np.ndarray  # (N,) int64: the fence rules broken now, latched while the breach's hold lasts
    fence_hold: np.ndarray  # (N,) bool: holding because of a fence breach (GF_ACTION 2)
    no_yaw: np.ndarray  # (N,) bool: re-allocated without yaw authority (it spins)
    removed: np.ndarray  # (N, channels) bool: channels of motors taken out of the allocation
    estimate: np.ndarray  # (N, cascade.E_SIZE)
    setpoint: np.ndarray  # (N, cascade.S_SIZE)
    gains: np.ndarray  # (N, cascade.G_SIZE)
    vehicle: np.ndarray  # (N, cascade.V_SIZE): the vehicle as the controller assumes it
    rotors: np.ndarray  # (N, rotors, cascade.R_SIZE): geometry and allocation rows
    state: np.ndarray  # (N, cascade.X_SIZE): integrators, filters
    diagnostics: np.ndarray  # (N, cascade.D_SIZE)
    actuators: np.ndarray  # (N, channels): the cascade's output

    @classmethod
    def for_vehicle(cls, vehicle: Vehicle, count: int = 1) -> StackRows:
        """`count` rows of one vehicle, disarmed on the ground, gains zero (the parameter table
        writes them)."""
        row, rotors = cascade.vehicle_row(vehicle)
        n = int(count)
        return cls(
            armed=np.zeros(n, bool),
            armed_at=np.zeros(n, np.int64),
            on_ground=np.ones(n, bool),
            ground_since=np.zeros(n, np.int64),
            taken_off=np.zeros(n, bool),
            battery_level=np.zeros(n, np.int64),
            valid=np.ones(n, bool),
            landed=np.ones(n, bool),
            finite=np.ones(n, bool),
            remaining=np.full(n, np.nan),
            mode=np.full(n, POSITION, np.int64),
            landed_state=np.full(n, ON_GROUND, np.int64),
            home=np.zeros((n, 3)),
            yaw=np.full(n, np.nan),
            yaw_rate=np.zeros(n),
            speed_xy=np.zeros(n),
            goto_speed=np.full(n, np.nan),
            takeoff_target=np.zeros((n, 3)),
            landing=np.zeros(n, bool),
            rtl_phase=np.zeros(n, np.int64),
            rtl_destination=np.zeros((n, 3)),
            guided=np.zeros(n, bool),
            mission_active=np.zeros(n, bool),
            mission_takeoff=np.zeros(n, bool),
            offboard=np.full((n, O_SIZE), np.nan),
            offboard_at=np.full(n, NO_TIME, np.int64),
            gcs_at=np.full(n, NO_TIME, np.int64),
            gcs_lost=np.zeros(n, bool),
            sticks_at=np.full(n, NO_TIME, np.int64),
            sticks_lost=np.zeros(n, bool),
            manual=np.zeros(n, bool),
            task_flags=np.zeros(n, np.int64),
            fence_rules=np.zeros(n, np.int64),
            fence_hold=np.zeros(n, bool),
            no_yaw=np.zeros(n, bool),
            removed=np.zeros((n, vehicle.channel_count), bool),
            estimate=np.zeros((n, cascade.E_SIZE)),
            setpoint=np.zeros((n, cascade.S_SIZE)),
            gains=np.zeros((n, cascade.G_SIZE)),
            vehicle=np.ascontiguousarray(np.repeat(row[None, :], n, axis=0)),
            rotors=np.ascontiguousarray(np.repeat(rotors[None, :, :], n, axis=0)),
            state=np.zeros((n, cascade.X_SIZE)),
            diagnostics=np.zeros((n, cascade.D_SIZE)),
            actuators=np.zeros((n, vehicle.channel_count)),
        )

    @property
    def count(self) -> int:
        return int(self.armed.shape[0])

    def repeated(self, count: int) -> StackRows:
        """`count` copies of row 0 (a batch of vehicles configured as this one)."""
        return StackRows(**{f.name: np.ascontiguousarray(np.repeat(getattr(self, f.name)[:1], count, axis=0))
                            for f in fields(self)})  # fmt: skip
