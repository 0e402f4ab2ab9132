"""`FlightStack`: the built-in autopilot for one vehicle — the `Autopilot` facade over one row of
`sitl.control.engine.StackEngine`, which steps the stack's parts (PX4 modules over N rows):

- `land_detector` (PX4 land_detector): on the ground or flying;
- `commander` (PX4 commander): arming checks, battery levels, failsafe triggers, auto-disarm;
- `flight_mode_manager` and `flight_tasks` (PX4 flight_mode_manager): the mode's task per row —
  hold, takeoff, land, braking point;
- `navigator` (PX4 navigator): RTL, offboard; `mission.Mission`: the mission items;
  `geofence`, `rally`: the fence and the RTL destination;
- `manual_input` (PX4 manual flight tasks, mc_att_control, mc_rate_control): the sticks;
- `failure.MotorFailures` (PX4 FailureDetector and ControlAllocator): motor failures;
- `cascade`: position → velocity → attitude → rate → allocation, compiled.

What this facade adds is the contract's shape: an `Estimate` and a `Battery` in, an `Outcome`
per request, `Event`s out. The batch path flies N rows on the same engine, so a vehicle of a
batch flies the bits this one flies.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control import cascade, failure, geofence
from sitl.control.engine import StackEngine, hover_command_thrust
from sitl.control.interface import (
    ACCEPTED,
    Battery,
    Estimate,
    Event,
    LandedState,
    MissionItem,
    MissionState,
    Mode,
    Outcome,
    Result,
    Setpoint,
    Sticks,
)
from sitl.control.parameters import ParameterTable
from sitl.control.rows import MODES
from sitl.env.geodesy import Home
from sitl.vehicle import Vehicle

__all__ = ["FlightStack", "hover_command_thrust"]

_LANDED_STATES = {int(s): s for s in LandedState}


def _outcome(reasons: list[str]) -> Outcome:
    reason = reasons[0]
    return ACCEPTED if not reason else Outcome(Result.DENIED, reason[:50])


class FlightStack:
    """One vehicle's flight stack (implements `sitl.control.interface.Autopilot`).

    `FlightStack(vehicle, home, params={"MIS_TAKEOFF_ALT": 5.0})`: `home` is the NED origin
    (geodetic items convert about it) and the initial home position (NED 0)."""

    def __init__(self, vehicle: Vehicle, home: Home, *, params: dict[str, float] | None = None) -> None:
        self.engine = engine = StackEngine(vehicle, home, 1, params=params)
        self.vehicle = vehicle
        self.origin = home
        self.rows = engine.rows
        self.p = engine.p  # name → value, read by the estimators
        self._mission = engine.missions[0]
        r = engine.rows
        # (1, k) views of this vehicle's row, for the engine's (N, k) inputs
        self._valid, self._landed, self._remaining = r.valid, r.landed, r.remaining
        self._speeds_from: object = None  # the telemetry array `_speeds_row` is a (1, R) view of
        self._speeds_row = np.zeros((1, vehicle.rotor_count))
        self.cost_us = 0.0  # not measured here: no wall clock in the stack

    # --- state the link reports --------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return bool(self.rows.armed[0])

    @property
    def mode(self) -> Mode:
        return MODES[self.rows.mode[0]]

    @property
    def guided(self) -> bool:
        """The mode flies a target a request gave (takeoff, goto): ArduCopter reports GUIDED."""
        return bool(self.rows.guided[0])

    @property
    def landed_state(self) -> LandedState:
        return _LANDED_STATES[int(self.rows.landed_state[0])]

    @property
    def home(self) -> np.ndarray:
        return self.rows.home[0].copy()

    @property
    def parameters(self) -> ParameterTable:
        return self.engine.params

    @property
    def mission(self) -> list[MissionItem]:
        return list(self._mission.items)

    @property
    def mission_current(self) -> int:
        return self._mission.index

    @property
    def mission_state(self) -> MissionState:
        return self._mission.state

    @property
    def failed_motors(self) -> tuple[int, ...]:
        """Rotors (mixer order, PX4 motor = channel + 1) the failure detector flagged this flight."""
        return tuple(self.engine.motors.failed[0])

    @property
    def reallocation(self) -> failure.Reallocation | None:
        """The allocation in use after a motor failure (None: the vehicle's own B⁺)."""
        return self.engine.motors.reallocations[0]

    @property
    def diagnostics(self) -> np.ndarray:
        """The cascade's last internal setpoints (columns `cascade.D_*`)."""
        return self.rows.diagnostics[0].copy()

    def setpoint(self) -> Setpoint:
        target = self.engine.target(0)
        diag = self.rows.diagnostics[0]
        yaw = float(self.rows.yaw[0])
        return Setpoint(
            position=target.copy() if bool(np.all(np.isfinite(target))) else None,
            velocity=diag[cascade.D_VEL_SP : cascade.D_VEL_SP + 3].copy(),
            acceleration=diag[cascade.D_ACC_SP : cascade.D_ACC_SP + 3].copy(),
            yaw=None if math.isnan(yaw) else yaw,
            yaw_rate=float(self.rows.yaw_rate[0]),
        )

    def prearm_failures(self) -> list[str]:
        return self.engine.prearm_failures(0)

    # --- requests ----------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Outcome:
        return _outcome(self.engine.arm(None, force))

    def disarm(self, force: bool = False) -> Outcome:
        return _outcome(self.engine.disarm(None, force))

    def set_mode(self, mode: Mode) -> Outcome:
        return _outcome(self.engine.set_mode(mode))

    def takeoff(self, altitude_m: float | None = None) -> Outcome:
        return _outcome(self.engine.takeoff(None, altitude_m))

    def land(self) -> Outcome:
        return _outcome(self.engine.land())

    def return_to_launch(self) -> Outcome:
        return _outcome(self.engine.return_to_launch())

    def hold(self) -> Outcome:
        return self.set_mode(Mode.HOLD)

    def goto(self, position: np.ndarray, yaw: float | None = None, speed: float | None = None) -> Outcome:
        return _outcome(self.engine.goto(position, yaw, speed))

    def set_home(self, position: np.ndarray | None = None) -> Outcome:
        return _outcome(self.engine.set_home(position))

    def upload_mission(self, items: list[MissionItem]) -> Outcome:
        return _outcome(self.engine.upload_mission(items))

    def clear_mission(self) -> Outcome:
        return _outcome(self.engine.clear_mission())

    def start_mission(self, first: int | None = None) -> Outcome:
        return _outcome(self.engine.start_mission(None, first))

    def set_mission_current(self, seq: int) -> Outcome:
        return _outcome(self.engine.set_mission_current(seq))

    def set_offboard_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome:
        return _outcome(self.engine.set_offboard_setpoint(setpoint, time_us))

    def set_attitude_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome:
        """SET_ATTITUDE_TARGET in OFFBOARD (`interface.AttitudeOffboard`)."""
        return _outcome(self.engine.set_offboard_setpoint(setpoint, time_us))

    def manual_control(self, sticks: Sticks, time_us: int) -> Outcome:
        """MANUAL_CONTROL (`interface.SticksInput`): Position, Altitude, Stabilized, Acro; the arm
        gesture; the stick-loss failsafe."""
        return _outcome(self.engine.manual_control(sticks, time_us))

    def upload_fence(self, fence: geofence.Fence) -> Outcome:
        """The uploaded geofence (`interface.FenceAutopilot`); an empty `Fence()` clears it."""
        return _outcome(self.engine.upload_fence(fence))

    def upload_rally(self, points: np.ndarray) -> Outcome:
        """The uploaded rally points, (M, 3) NED (`interface.FenceAutopilot`)."""
        return _outcome(self.engine.upload_rally(points))

    @property
    def fence_breached(self) -> bool:
        """A fence rule is broken now (SYS_STATUS's GEOFENCE health)."""
        return bool(self.rows.fence_rules[0])

    def gcs_heartbeat(self, time_us: int) -> None:
        self.engine.gcs_heartbeat(time_us)

    def drain_events(self) -> list[Event]:
        events = self.engine.events
        if not events:
            return []
        self.engine.events = []
        return [e for _, e in events]

    # --- the step ----------------------------------------------------------------------------
    def update(
        self, time_us: int, estimate: Estimate, battery: Battery, motor_speeds: np.ndarray | None = None
    ) -> np.ndarray:
        """Actuator commands (channel order of the mixer, [0, 1]) for this step.

        `motor_speeds`: the ESC telemetry, rotor speeds (rad/s, mixer rotor order) measured now,
        after the world ran the commands of the last step; given, it feeds the motor failure
        detector (FD_ACT_*) and a flagged motor is removed from the allocation (CA_FAILURE_MODE);
        None: no detection."""
        speeds = None
        if motor_speeds is not None:
            if motor_speeds is not self._speeds_from:  # the caller's array: its (1, R) view, kept while it is the same
                a = np.asarray(motor_speeds, dtype=float).reshape(1, -1)
                same = isinstance(motor_speeds, np.ndarray) and np.shares_memory(a, motor_speeds)
                self._speeds_from, self._speeds_row = (motor_speeds if same else None), a
            speeds = self._speeds_row
        e = estimate
        return self.engine.update_row(time_us, e.position, e.velocity, e.attitude, e.body_rate, e.valid, e.landed,
                                      battery.remaining, speeds)[0]  # fmt: skip
