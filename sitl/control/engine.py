"""`StackEngine`: the built-in flight stack for N vehicles, one row each — the one implementation
of the stack's step and requests. `FlightStack` (sitl.control.stack) is its one-vehicle facade
(`Autopilot`: outcomes, events, estimates); the batch path (`sitl.scenario.batch`) flies N seeds
on it directly.

Each `update` (every sim step), over all rows (`sitl.control.rows.StackRows`):
1. failure detector (PX4 FailureDetector: ESC telemetry) → re-allocation (`failure.reallocate`);
2. the estimate into the rows and the land detector (`land_detector.detect_landing`);
3. failsafe triggers (`commander.failsafe_triggers`) → their actions (Python, rows that fired);
4. the mission rows (`mission.Mission`, Python per row: item lists);
5. `guide_rows`: each armed row's mode writes its setpoint row — hold, takeoff, land
   (`flight_tasks`), RTL and offboard (`navigator`) — and its yaw/speed/flag columns, and says
   whether it wants to be airborne and what its landed state is (`flight_mode_manager`);
6. `cascade.cascade` once for all rows;
7. landed-state events and auto-disarm (`commander.auto_disarm`).
Python decides what happens to the few rows where something happened; the kernels do the
arithmetic for all. Requests take a row mask and answer per row with a denial text ("" =
accepted). Time is only ever the sim time passed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sitl.control import cascade, commander, failure, geofence, manual_input, navigator, offboard, rally
from sitl.control.commander import KEEP, LANDED, arming_failures, arming_reasons, auto_disarm, failsafe_triggers
from sitl.control.flight_mode_manager import (
    RTL_LANDING,
    T_DOWN,
    T_LAND_ALT1,
    T_LAND_ALT2,
    T_LAND_SPEED,
    TAKEOFF_DONE,
    TASK_PARAMS,
    guide_rows,
)
from sitl.control.flight_tasks import braking_point, descend_row, descent_speed, hold_at_row
from sitl.control.interface import Event, LandedState, MissionItem, Mode, Setpoint, Severity, Sticks
from sitl.control.land_detector import detect_landing, detect_row
from sitl.control.mission import Mission
from sitl.control.parameters import ParameterTable
from sitl.control.rows import (
    ACRO,
    ALTITUDE,
    HOLD,
    IN_AIR,
    LAND,
    MISSION,
    MODES,
    O_ACCEL,
    O_ATTITUDE,
    O_BODY_RATE,
    O_POSITION,
    O_THRUST,
    O_VELOCITY,
    O_YAW,
    O_YAW_RATE,
    OFFBOARD,
    ON_GROUND,
    POSITION,
    RTL,
    STABILIZED,
    STICK_MODES,
    TAKEOFF,
    StackRows,
)
from sitl.env.geodesy import Home
from sitl.model.jit import njit
from sitl.model.quaternion import yaw_of
from sitl.model.rotor import command_to_speed
from sitl.vehicle import Vehicle

_TASK_INDEX = {name: i for i, name in enumerate(TASK_PARAMS)}
_FAILSAFE_INDEX = {name: i for i, name in enumerate(commander.FAILSAFE_PARAMS)}

# NAV_RCL_ACT's actions by name (`StackEngine._fail_to`)
_RCL_ACTIONS = {manual_input.RCL_HOLD: "hold", manual_input.RCL_RTL: "rtl", manual_input.RCL_LAND: "land",
                manual_input.RCL_TERMINATE: "terminate", manual_input.RCL_DISARM: "disarm"}  # fmt: skip
_SHAPE3, _SHAPE4, _FLOAT = (3,), (4,), np.dtype(np.float64)


@njit
def load_row(
    est: np.ndarray, position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, rate: np.ndarray
) -> bool:
    """One estimate into a cascade estimate row (columns `cascade.E_*`); whether it is all finite."""
    for k in range(3):
        est[k] = position[k]
        est[3 + k] = velocity[k]
        est[10 + k] = rate[k]
    for k in range(4):
        est[6 + k] = attitude[k]
    for k in range(est.shape[0]):  # noqa: SIM110 (compiled: no generator expressions)
        if not math.isfinite(est[k]):
            return False
    return True


@njit
def load_estimates(
    est: np.ndarray, position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, rate: np.ndarray,
    finite: np.ndarray,
) -> None:  # fmt: skip
    """`load_row` for every row ((N, 3) and (N, 4) inputs)."""
    for i in range(est.shape[0]):
        finite[i] = load_row(est[i], position[i], velocity[i], attitude[i], rate[i])


@njit
def load_estimate_row(
    est: np.ndarray, finite: np.ndarray, valid: np.ndarray, landed: np.ndarray, remaining: np.ndarray,
    armed: np.ndarray, on_ground: np.ndarray, ground_since: np.ndarray, taken_off: np.ndarray,
    position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, rate: np.ndarray,
    is_valid: bool, is_landed: bool, soc: float, now: int,
) -> None:  # fmt: skip
    """Row 0 of a one-row engine: `load_row` and `land_detector.detect_row` from (3,) and (4,)
    arrays, and this step's `valid`/`landed`/`remaining` (one call, not four copies and two)."""
    ok = load_row(est[0], position, velocity, attitude, rate)
    finite[0] = ok
    valid[0] = is_valid
    landed[0] = is_landed
    remaining[0] = soc
    on_ground[0], ground_since[0], taken_off[0] = detect_row(
        est[0, 3], est[0, 4], est[0, 5], is_valid, is_landed, ok, armed[0], on_ground[0], ground_since[0],
        taken_off[0], now,
    )  # fmt: skip


def hover_command_thrust(vehicle: Vehicle, u: float) -> float:
    """Rotor thrust (N) at command u through the vehicle's command curve."""
    omega = command_to_speed(u, *vehicle.curve)
    return vehicle.rotor.thrust_coefficient * omega * omega


def _finite_vector(v: object, n: int = 3) -> bool:
    a = np.asarray(v, dtype=float)
    return a.shape == (n,) and bool(np.all(np.isfinite(a)))


def _vector(v: object, n: int = 3) -> bool:
    """An (n,) vector whose axes are finite or NaN (an axis not given); never infinite."""
    a = np.asarray(v, dtype=float)
    return a.shape == (n,) and not bool(np.any(np.isinf(a)))


Rows = np.ndarray | slice | Sequence[int] | int


def _indices(mask: np.ndarray) -> list[int]:
    """The rows where `mask` is set, as Python ints."""
    return [int(i) for i in np.flatnonzero(mask)]


class StackEngine:
    """N built-in flight stacks of one vehicle and one parameter set, one row each.

    `StackEngine(vehicle, home, count, params={"MIS_TAKEOFF_ALT": 5.0})`: `home` is the NED origin
    (geodetic items convert about it) and every row's initial home position (NED 0)."""

    def __init__(self, vehicle: Vehicle, home: Home, count: int = 1, *, params: dict[str, float] | None = None) -> None:
        n = self.count = int(count)
        self.vehicle = vehicle
        self.origin = home
        self.rows = rows = StackRows.for_vehicle(vehicle, n)
        self.est, self.sp = rows.estimate, rows.setpoint
        self._hover_u = float(np.mean(vehicle.hover_commands()))
        self.task_params = np.zeros(len(TASK_PARAMS))
        self.failsafe_params = np.zeros(len(commander.FAILSAFE_PARAMS))
        self.params = ParameterTable()
        self.params.set("MPC_THR_HOVER", round(self._hover_u, 4))
        for name, value in (params or {}).items():
            outcome = self.params.set(name, value)
            if not outcome.accepted:
                raise ValueError(outcome.reason)
        self.params.bind(self._apply)
        self.p = self.params.values  # name → value, read by the Python decisions
        rows.speed_xy[:] = self.p["MPC_XY_CRUISE"]
        self.now = 0
        self.last_update: int | None = None
        self.have_estimate = False
        self.events: list[tuple[int, Event]] = []  # (row, event), oldest first
        self.entered_landing = np.zeros(n, bool)  # switched to LAND or RTL since the caller last cleared it
        self.missions = [Mission(self, i) for i in range(n)]
        # sticks (MANUAL_CONTROL; sitl.control.manual_input): the last sample, its source, the gesture
        self.sticks: list[Sticks | None] = [None] * n
        self.selectors = [manual_input.StickSelector() for _ in range(n)]
        self.gestures = [manual_input.ArmGesture() for _ in range(n)]
        self._sticks_used = False  # any row ever had sticks: the per-step stick work is skipped until then
        # geofence and rally points (PX4 navigator; sitl.control.geofence, sitl.control.rally): one
        # fence and one set of rally points for every row, as one ground station uploads them
        self.fence = geofence.Fence()
        self.rally_points = np.zeros((0, 3))
        self._fence_arrays = self.fence.arrays()
        self._fence_watch = True  # a fence or a GF_MAX_* limit may be set: check (False once found disabled)
        self._next_fence_check = 0
        self._fence_rules_now = np.zeros(n, np.int64)
        self._fence_test_point = np.zeros((n, 3))
        self._fence_target = np.zeros((n, 3))
        # motor failure (ESC telemetry → detector → re-allocation; sitl.control.failure)
        self.motors = failure.MotorFailures(vehicle, rows)
        self.sent = np.zeros((n, vehicle.channel_count))  # the commands last returned
        self._zeros = np.zeros((n, vehicle.channel_count))
        self._codes = np.zeros(n, np.int64)
        self._triggers = np.zeros(n, np.int64)
        self._task_events = np.zeros(n, np.int64)
        self._landed_next = np.full(n, ON_GROUND, np.int64)
        self._all = np.ones(n, bool)

    # --- parameters --------------------------------------------------------------------------
    def _apply(self, name: str, value: float) -> None:
        spec = self.params.spec(name)
        if spec.column >= 0:
            self.rows.gains[:, spec.column] = value * spec.scale
        elif name == "MPC_THR_HOVER":
            # a hover command other than the vehicle's own means the controller assumes another
            # mass (as a mis-set PX4 MPC_THR_HOVER would); the Z integrator then makes up for it
            scale = hover_command_thrust(self.vehicle, value) / hover_command_thrust(self.vehicle, self._hover_u)
            self.rows.vehicle[:, cascade.V_MASS] = self.vehicle.mass * scale
        k = _TASK_INDEX.get(name, -1)
        if k >= 0:
            self.task_params[k] = value
        k = _FAILSAFE_INDEX.get(name, -1)
        if k >= 0:
            self.failsafe_params[k] = value
        if name.startswith("GF_"):
            self._fence_watch = True

    def set_param(self, name: str, value: float) -> str:
        outcome = self.params.set(name, value)
        return "" if outcome.accepted else outcome.reason

    # --- small helpers -------------------------------------------------------------------------
    def mask(self, rows: Rows | None) -> np.ndarray:
        """A bool mask of `rows` (None: all; a mask, indices or a slice)."""
        if rows is None:
            return self._all.copy()
        m = np.zeros(self.count, bool)
        m[rows] = True
        return m

    def emit(self, row: int, kind: str, text: str, severity: Severity = Severity.INFO, seq: int | None = None) -> None:
        self.events.append((row, Event(self.now, kind, text, severity, seq)))

    def mode_of(self, row: int) -> Mode:
        return MODES[self.rows.mode[row]]

    def mode_names(self) -> list[str]:
        return [MODES[m].value for m in self.rows.mode]

    def position_ok(self, row: int) -> bool:
        """The row's estimate is valid with a finite position and velocity."""
        r = self.rows
        return self.have_estimate and bool(r.valid[row]) and bool(np.isfinite(self.est[row, 0:6]).all())

    def offboard_fresh(self, row: int) -> bool:
        return commander.offboard_fresh(int(self.rows.offboard_at[row]), self.now, self.p["COM_OF_LOSS_T"] * 1e6)

    def current_yaw(self, row: int) -> float:
        w, x, y, z = (float(a) for a in self.est[row, 6:10])
        return yaw_of(w, x, y, z)

    def target(self, row: int) -> np.ndarray:
        """The row's position target (a view of its setpoint row)."""
        return self.sp[row, cascade.S_POSITION : cascade.S_POSITION + 3]

    def braking_point(self, row: int) -> np.ndarray:
        """`flight_tasks.braking_point` of the row's estimate (its target as it is without one)."""
        if not self.have_estimate:
            return self.target(row).copy()
        e = self.est[row]
        point = braking_point(e[0:3], e[3:6], self.p["MPC_ACC_HOR"], self.p["MPC_ACC_DOWN_MAX"])
        return self.target(row).copy() if point is None else point

    def descent_speed(self, row: int, down: float) -> float:
        """The land speed profile at NED `down`, relative to the row's home."""
        tp = self.task_params
        return descent_speed(float(self.rows.home[row, 2]) - down, tp[T_LAND_ALT1], tp[T_LAND_ALT2], tp[T_DOWN],
                             tp[T_LAND_SPEED])  # fmt: skip

    def hold_at(self, row: int, target: Sequence[float] | np.ndarray, speed: float | None = None) -> None:
        """Hold at `target` (NED) with the horizontal speed limit `speed` (None: cruise)."""
        hold_at_row(self.sp[row], float(target[0]), float(target[1]), float(target[2]))
        self.rows.yaw_rate[row] = 0.0
        self.rows.speed_xy[row] = speed if speed is not None else self.p["MPC_XY_CRUISE"]

    def descend_at(self, row: int, north: float, east: float, down: float) -> None:
        """Land at (north, east) on the land speed profile from the height `down`."""
        descend_row(self.sp[row], north, east, self.descent_speed(row, down))
        self.rows.yaw_rate[row] = 0.0
        self.rows.speed_xy[row] = self.p["MPC_XY_CRUISE"]

    def rtl_destination(self, row: int) -> np.ndarray:
        """Where RTL takes the row: home or a rally point, as RTL_TYPE picks (`rally.destination`,
        PX4 RTL's safe-point choice)."""
        r = self.rows
        point, _ = rally.destination(self.est[row, 0:3], r.home[row], self.rally_points, int(self.p["RTL_TYPE"]))
        return np.asarray(point, dtype=float).copy() if np.isfinite(point).all() else r.home[row].copy()

    # --- fence and rally points ----------------------------------------------------------------
    def upload_fence(self, fence: geofence.Fence) -> list[str]:
        """A new fence for every row (an empty `Fence()` clears it), screened as PX4's navigator
        loads it (`geofence.screen`: zones that would trap home or the flying vehicle dropped)."""
        kept, notes = geofence.screen(fence, self.rows.home[0],
                                      self.est[0, 0:3] if self.have_estimate and not self.rows.on_ground[0] else None)
        self.fence = kept
        self._fence_arrays = kept.arrays()
        self.rows.fence_rules[:] = 0
        self._fence_watch = True
        for text in notes:
            for i in range(self.count):
                self.emit(i, "text", text, Severity.WARNING)
        return [""] * self.count

    def upload_rally(self, points: np.ndarray) -> list[str]:
        """Rally points (M, 3) NED for every row ((0, 3) clears them): RTL_TYPE chooses among them."""
        a = np.asarray(points, dtype=float).reshape(-1, 3)
        if not np.isfinite(a).all():
            return ["Rally points refused: not finite"] * self.count
        self.rally_points = a.copy()
        return [""] * self.count

    def fence_enabled(self) -> bool:
        p = self.p
        return geofence.fence_enabled(self.fence.zones > 0, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"],
                                      geofence.action_of(p["GF_ACTION"]))  # fmt: skip

    def _check_fence(self) -> None:
        """PX4 `Navigator::geofence_breach_check` at 5 Hz (geofence.CHECK_INTERVAL_US): a breach
        that begins says so (PX4's texts) and takes GF_ACTION — warning, hold (short of the fence
        with GF_PREDICT), RTL, land, or terminate (here: disarm). The rules a breach broke stay
        latched while its hold lasts (PX4 keeps `_geofence_breach`): a vehicle held on the boundary
        does not trigger again; they clear once the vehicle is back inside."""
        r, p = self.rows, self.p
        if self.now < self._next_fence_check:
            return
        self._next_fence_check = self.now + geofence.CHECK_INTERVAL_US
        if not self.fence_enabled():
            r.fence_rules[:] = 0
            self._fence_watch = False
            return
        kind, start, count, radius, points = self._fence_arrays
        predict = p["GF_PREDICT"] >= 1
        accel = (p["MPC_ACC_HOR"], geofence.PX4_ACC_HOR_MAX, geofence.PX4_ACC_UP_MAX, p["MPC_ACC_DOWN_MAX"],
                 geofence.PX4_JERK_AUTO)  # fmt: skip
        now_rules = self._fence_rules_now
        geofence.check(self.est[:, 0:3], self.est[:, 3:6], r.home, kind, start, count, radius, points,
                       p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"], predict, *accel, now_rules,
                       self._fence_test_point)  # fmt: skip
        flying = r.armed & ~r.on_ground
        fresh = np.where(flying, now_rules & ~r.fence_rules, 0)
        # the latch: rules no longer broken clear, except while the breach's hold lasts; a row on the
        # ground has none (its breach begins when it flies)
        r.fence_rules[:] = np.where(r.fence_hold, r.fence_rules | now_rules, np.where(flying, now_rules, 0))
        if not fresh.any():
            return
        action = geofence.action_of(p["GF_ACTION"])
        rows = np.flatnonzero(fresh)
        if action == geofence.ACTION_HOLD:
            geofence.hold_target(self.est[:, 0:3], self.est[:, 3:6], r.home, now_rules, self._fence_test_point,
                                 kind, start, count, radius, points, p["GF_MAX_HOR_DIST"], predict, *accel,
                                 self._fence_target)  # fmt: skip
        for i in (int(k) for k in rows):
            for severity, text in geofence.breach_messages(int(fresh[i]), action):
                self.emit(i, "text", text, severity)
            if action == geofence.ACTION_HOLD:
                target = self._fence_target[i]
                self.target(i)[:] = target if np.isfinite(target).all() else self.braking_point(i)
                r.goto_speed[i] = math.nan
                self.switch(i, HOLD)
                r.fence_hold[i] = True
            elif action == geofence.ACTION_RTL and r.mode[i] not in (RTL, LAND):
                self.return_to_launch(i)
            elif action == geofence.ACTION_LAND and r.mode[i] != LAND:
                self.land(i)
            elif action == geofence.ACTION_TERMINATE:
                self.disarm_row(i, "Geofence: terminated (disarmed)")

    def switch(self, row: int, mode: int, guided: bool = False) -> None:
        """Enter `mode` (a `MODES` index): a running mission pauses, landing stops outside
        LAND/RTL/MISSION; a change is an event. `guided`: the mode flies a target a request gave
        (takeoff, goto), which ArduCopter names GUIDED whatever follows (a takeoff's hold)."""
        r = self.rows
        r.guided[row] = guided
        r.fence_hold[row] = False
        mission = self.missions[row]
        if mode != MISSION and mission.state_is_active:
            mission.pause()
        if mode not in (LAND, RTL, MISSION):
            r.landing[row] = False
        if mode != r.mode[row]:
            r.mode[row] = mode
            if mode in (LAND, RTL):
                self.entered_landing[row] = True
            self.emit(row, "mode", f"Mode: {MODES[mode].value}")

    def enter_hold(self, row: int, text: str, severity: Severity = Severity.INFO) -> None:
        self.target(row)[:] = self.braking_point(row)
        self.rows.goto_speed[row] = math.nan
        self.emit(row, "text", text, severity)
        self.switch(row, HOLD)

    def set_landed_state(self, row: int, state: int) -> None:
        if state != self.rows.landed_state[row]:
            self.rows.landed_state[row] = state
            self.emit(row, "landed_state", f"Landed state: {LandedState(state).name.lower()}")

    # --- requests: a row mask in, a denial text per row out ("" = accepted) ---------------------
    def prearm_failures(self, row: int) -> list[str]:
        if not self.have_estimate:
            return ["Arming denied: no estimate yet"]
        r = self.rows
        arming_failures(r.estimate[row : row + 1], r.valid[row : row + 1], r.landed[row : row + 1],
                        r.remaining[row : row + 1], self.p["COM_ARM_WO_GPS"] >= 1, self.p["BAT_CRIT_THR"],
                        self._codes[row : row + 1])  # fmt: skip
        failures = arming_reasons(int(self._codes[row]))
        mode = r.mode[row]
        if mode == MISSION and not self.missions[row].flyable:
            failures.append("Arming denied: no valid mission")
        if mode == OFFBOARD and not self.offboard_fresh(row):
            failures.append("Arming denied: no offboard setpoints")
        return failures

    def arm(self, rows: Rows | None = None, force: bool = False) -> list[str]:
        out = [""] * self.count
        r = self.rows
        for i in _indices(self.mask(rows) & ~r.armed):
            if not force:
                failures = self.prearm_failures(i)
                if failures:
                    out[i] = failures[0]
                    continue
            r.armed[i] = True
            r.armed_at[i] = self.now
            r.taken_off[i] = False
            r.landing[i] = False
            r.state[i] = 0.0
            r.battery_level[i] = 0
            self.motors.restore(i)
            if self.have_estimate:
                r.yaw[i] = self.current_yaw(i)
                if r.mode[i] in (POSITION, HOLD):
                    self.target(i)[:] = self.est[i, 0:3]
            if r.mode[i] == MISSION:
                self.missions[i].begin()
            self.emit(i, "armed", "Armed by " + ("force" if force else "request"))
        return out

    def disarm(self, rows: Rows | None = None, force: bool = False) -> list[str]:
        out = [""] * self.count
        r = self.rows
        for i in _indices(self.mask(rows) & r.armed):
            if not force and not r.on_ground[i]:
                out[i] = "Disarming denied: not landed"
                continue
            self.disarm_row(i, "Disarmed by request")
        return out

    def disarm_row(self, row: int, text: str) -> None:
        r = self.rows
        r.armed[row] = False
        r.landing[row] = False
        r.state[row] = 0.0
        self.emit(row, "disarmed", text)
        self.set_landed_state(row, ON_GROUND if r.on_ground[row] else IN_AIR)

    def set_mode(self, mode: Mode, rows: Rows | None = None) -> list[str]:
        mode = Mode(mode)
        if mode == Mode.TAKEOFF:
            return self.takeoff(rows)
        if mode == Mode.MISSION:
            return self.start_mission(rows)
        if mode == Mode.RTL:
            return self.return_to_launch(rows)
        if mode == Mode.LAND:
            return self.land(rows)
        out = [""] * self.count
        code = MODES.index(mode)
        for i in _indices(self.mask(rows)):
            if mode == Mode.OFFBOARD:
                if not self.offboard_fresh(i):
                    out[i] = "Offboard denied: no setpoints streaming"
                    continue
                self.switch(i, OFFBOARD)
                continue
            if code in STICK_MODES:  # PX4: no manual mode without manual control input
                if not self.sticks_fresh(i):
                    out[i] = f"{mode.value} denied: no manual control input"
                    continue
                self._enter_stick_mode(i, code)
                continue
            if not self.position_ok(i):
                out[i] = f"{mode.value} denied: no valid position estimate"
                continue
            self.target(i)[:] = self.braking_point(i)
            self.rows.goto_speed[i] = math.nan
            self.switch(i, code)
        return out

    def _enter_stick_mode(self, row: int, code: int) -> None:
        """Altitude: the height held where it stops, xy free; Stabilized and Acro: the heading
        from where it points (PX4 resets the manual locks on entering a mode)."""
        s = self.sp[row]
        if code == ALTITUDE:
            point = self.braking_point(row)
            s[cascade.S_POSITION : cascade.S_POSITION + 3] = (math.nan, math.nan, point[2])
        else:
            s[cascade.S_YAW] = math.nan
        self.switch(row, code)

    def hold(self, rows: Rows | None = None) -> list[str]:
        return self.set_mode(Mode.HOLD, rows)

    def takeoff(self, rows: Rows | None = None, altitude_m: float | None = None) -> list[str]:
        if altitude_m is not None and not (math.isfinite(altitude_m) and altitude_m > 0.0):
            return ["Takeoff denied: altitude must be positive"] * self.count
        out = [""] * self.count
        r = self.rows
        alt = self.p["MIS_TAKEOFF_ALT"] if altitude_m is None else float(altitude_m)
        for i in _indices(self.mask(rows)):
            if not r.armed[i]:
                out[i] = "Takeoff denied: vehicle not armed"
                continue
            if not self.position_ok(i):
                out[i] = "Takeoff denied: no valid position estimate"
                continue
            p = self.est[i, 0:3]
            ground = float(p[2]) if r.on_ground[i] else float(r.home[i, 2])
            r.takeoff_target[i] = (float(p[0]), float(p[1]), ground - alt)
            self.target(i)[:] = r.takeoff_target[i]
            self.switch(i, TAKEOFF, guided=True)
        return out

    def land(self, rows: Rows | None = None) -> list[str]:
        if not self.have_estimate:
            return ["Land denied: no estimate"] * self.count
        for i in _indices(self.mask(rows)):
            self.target(i)[:] = self.braking_point(i)
            self.rows.landing[i] = True
            self.switch(i, LAND)
        return [""] * self.count

    def return_to_launch(self, rows: Rows | None = None) -> list[str]:
        out = [""] * self.count
        r = self.rows
        for i in _indices(self.mask(rows)):
            if not self.position_ok(i):
                out[i] = "RTL denied: no valid position estimate"
                continue
            r.rtl_phase[i] = navigator.CLIMB
            r.rtl_destination[i] = self.rtl_destination(i)
            r.landing[i] = False
            self.target(i)[:] = self.braking_point(i)
            self.switch(i, RTL)
        return out

    def goto(
        self, position: np.ndarray, yaw: float | None = None, speed: float | None = None, rows: Rows | None = None
    ) -> list[str]:
        """Fly to `position` ((3,) for every row or (N, 3)) and hold there."""
        pos = np.asarray(position, dtype=float)
        if pos.shape != (3,) and pos.shape != (self.count, 3):
            return ["Goto denied: position not finite"] * self.count
        pos = np.broadcast_to(pos, (self.count, 3))
        if yaw is not None and not math.isfinite(yaw):
            return ["Goto denied: yaw not finite"] * self.count
        if speed is not None and not math.isfinite(speed):
            return ["Goto denied: speed not finite"] * self.count
        out = [""] * self.count
        r = self.rows
        for i in _indices(self.mask(rows)):
            if not np.isfinite(pos[i]).all():
                out[i] = "Goto denied: position not finite"
            elif not r.armed[i]:
                out[i] = "Goto denied: vehicle not armed"
            elif not self.position_ok(i):
                out[i] = "Goto denied: no valid position estimate"
            else:
                self.target(i)[:] = pos[i]
                if yaw is not None:
                    r.yaw[i] = float(yaw)
                r.goto_speed[i] = float(speed) if speed is not None and speed > 0.0 else math.nan
                self.switch(i, HOLD, guided=True)
        return out

    def set_home(self, position: np.ndarray | None = None, rows: Rows | None = None) -> list[str]:
        out = [""] * self.count
        for i in _indices(self.mask(rows)):
            if position is None:
                if not self.have_estimate:
                    out[i] = "Set home denied: no estimate"
                    continue
                point = self.est[i, 0:3].copy()
            else:
                point = np.asarray(position, dtype=float)
            if not _finite_vector(point):
                out[i] = "Set home denied: position not finite"
                continue
            self.rows.home[i] = point
            self.emit(i, "text", "Home position set")
        return out

    def upload_mission(self, items: list[MissionItem], rows: Rows | None = None) -> list[str]:
        return [self.missions[i].upload(items) if m else "" for i, m in enumerate(self.mask(rows))]

    def clear_mission(self, rows: Rows | None = None) -> list[str]:
        for i in np.flatnonzero(self.mask(rows)):
            self.missions[int(i)].clear()
        return [""] * self.count

    def start_mission(self, rows: Rows | None = None, first: int | None = None) -> list[str]:
        return [self.missions[i].start(first) if m else "" for i, m in enumerate(self.mask(rows))]

    def set_mission_current(self, seq: int, rows: Rows | None = None) -> list[str]:
        return [self.missions[i].set_current(seq) if m else "" for i, m in enumerate(self.mask(rows))]

    def set_offboard_setpoint(self, setpoint: Setpoint, time_us: int, rows: Rows | None = None) -> list[str]:
        """The offboard setpoint OFFBOARD flies (and the stream COM_OF_LOSS_T watches): a
        SET_POSITION_TARGET's position/velocity/acceleration (a NaN axis: not given on that axis)
        and yaw or yaw rate, or a SET_ATTITUDE_TARGET's attitude and/or body rates and collective
        thrust (None: the last one; at first the hover command)."""
        for name in ("position", "velocity", "acceleration", "body_rate"):
            v = getattr(setpoint, name)
            if v is not None and not _vector(v, 3):
                return [f"Setpoint refused: {name} not a finite vector"] * self.count
        given = [np.asarray(v, dtype=float) for v in (setpoint.position, setpoint.velocity, setpoint.acceleration)
                 if v is not None]  # fmt: skip
        if given and not np.isfinite(np.array(given)).any(axis=0).all():
            return ["Setpoint refused: an axis with no finite value"] * self.count  # NaN only where another covers it
        if setpoint.attitude is not None and not _finite_vector(setpoint.attitude, 4):
            return ["Setpoint refused: attitude not finite"] * self.count
        for name in ("yaw", "yaw_rate"):
            v = getattr(setpoint, name)
            if v is not None and not math.isfinite(v):
                return [f"Setpoint refused: {name} not finite"] * self.count
        thrust = setpoint.thrust
        if thrust is not None and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            return ["Setpoint refused: thrust outside 0..1"] * self.count
        o = np.full(self.rows.offboard.shape[1], math.nan)
        for column, value in ((O_POSITION, setpoint.position), (O_VELOCITY, setpoint.velocity),
                              (O_ACCEL, setpoint.acceleration), (O_BODY_RATE, setpoint.body_rate)):  # fmt: skip
            if value is not None:
                o[column : column + 3] = np.asarray(value, dtype=float)
        if setpoint.attitude is not None:
            o[O_ATTITUDE : O_ATTITUDE + 4] = np.asarray(setpoint.attitude, dtype=float)
        if setpoint.yaw is not None:
            o[O_YAW] = setpoint.yaw
        if setpoint.yaw_rate is not None:
            o[O_YAW_RATE] = setpoint.yaw_rate
        m = self.mask(rows)
        r = self.rows
        if thrust is None:  # keep the last collective (a rate-only stream may send it once)
            last = r.offboard[:, O_THRUST]
            thrust_rows = np.where(np.isnan(last), self.p["MPC_THR_HOVER"], last)[m]
        else:
            thrust_rows = np.full(int(m.sum()), thrust)
        r.offboard[m] = o
        r.offboard[m, O_THRUST] = thrust_rows
        r.offboard_at[m] = int(time_us)
        return [""] * self.count

    def manual_control(self, sticks: Sticks, time_us: int, rows: Rows | None = None) -> list[str]:
        """A MANUAL_CONTROL sample (PX4 ManualControl / ManualControlSelector): kept if
        COM_RC_IN_MODE takes MAVLink sticks and it comes from the source in use; it flies the
        stick modes (and Position), and the arm gesture (MAN_ARM_GESTURE) arms or disarms."""
        refusal = manual_input.in_mode_refusal(self.p)
        if refusal is not None:
            return [refusal] * self.count
        out = [""] * self.count
        r = self.rows
        t = int(time_us)
        for i in _indices(self.mask(rows)):
            if not self.selectors[i].accept(sticks.source, t, self.p):
                out[i] = f"Sticks of system {sticks.source} ignored: another source in use"
                continue
            self.sticks[i] = sticks
            self._sticks_used = True
            r.sticks_at[i] = t
            if r.sticks_lost[i]:
                r.sticks_lost[i] = False
                self.emit(i, "text", "Manual control regained", Severity.INFO)
            gesture = self.gestures[i].update(sticks, t, self.p)
            if gesture == manual_input.NO_GESTURE:
                continue
            # the sample is taken either way; what the gesture asked for is granted or said why not
            refusal = manual_input.gesture_refusal(gesture, self.mode_of(i).value, bool(r.on_ground[i]))
            if refusal is None and gesture == manual_input.ARM and not r.armed[i]:
                refusal = self.arm(i)[i] or None
            elif refusal is None and gesture == manual_input.DISARM and r.armed[i]:
                refusal = self.disarm(i, force=True)[i] or None
            if refusal is not None:
                self.emit(i, "text", refusal, Severity.CRITICAL)
        return out

    def sticks_fresh(self, row: int) -> bool:
        """Sticks are in use on the row (a sample within COM_RC_LOSS_T)."""
        at = int(self.rows.sticks_at[row])
        return at >= 0 and not manual_input.sticks_lost(at, self.now, self.p)

    def gcs_heartbeat(self, time_us: int, rows: Rows | None = None) -> None:
        r = self.rows
        m = self.mask(rows)
        r.gcs_at[m] = int(time_us)
        for i in np.flatnonzero(m & r.gcs_lost):
            r.gcs_lost[i] = False
            self.emit(int(i), "text", "Connection to ground station regained", Severity.INFO)

    # --- the step ----------------------------------------------------------------------------
    def update(
        self,
        time_us: int,
        position: np.ndarray,
        velocity: np.ndarray,
        attitude: np.ndarray,
        body_rate: np.ndarray,
        valid: np.ndarray | bool,
        landed: np.ndarray | bool,
        remaining: np.ndarray | float,
        motor_speeds: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actuator commands (N, channels) in [0, 1] for this step, from each row's estimate
        ((N, 3) position, velocity, body rate; (N, 4) attitude; `valid`: position aiding;
        `landed`: ground contact), battery state of charge (NaN: none) and ESC telemetry (N, rotors)
        rad/s measured now, after the world ran the last commands (None: no motor failure
        detection)."""
        dt = self._begin(time_us, motor_speeds)
        r = self.rows
        r.valid[:] = valid
        r.landed[:] = landed
        r.remaining[:] = remaining
        load_estimates(self.est, position, velocity, attitude, body_rate, r.finite)
        detect_landing(self.est, r.valid, r.landed, r.finite, r.armed, r.on_ground, r.ground_since, r.taken_off,
                       self.now)  # fmt: skip
        out = self._step(dt)
        self.sent[:] = out
        return out

    def update_row(
        self,
        time_us: int,
        position: np.ndarray,
        velocity: np.ndarray,
        attitude: np.ndarray,
        body_rate: np.ndarray,
        valid: bool,
        landed: bool,
        remaining: float,
        motor_speeds: np.ndarray | None = None,
    ) -> np.ndarray:
        """`update` of a one-row engine from one estimate ((3,) and (4,) arrays; `motor_speeds`
        (1, rotors)): the one-vehicle facade's step, with one kernel call for the estimate and
        the land detector instead of (1, k) reshapes and two calls."""
        dt = self._begin(time_us, motor_speeds)
        r = self.rows
        if not (type(position) is type(velocity) is type(attitude) is type(body_rate) is np.ndarray
                and position.shape == velocity.shape == body_rate.shape == _SHAPE3 and attitude.shape == _SHAPE4
                and position.dtype == velocity.dtype == attitude.dtype == body_rate.dtype == _FLOAT):  # fmt: skip
            # lists, float32, …: numpy's way (a wrong size raises here, never reaches the kernel)
            position, velocity, body_rate = (np.asarray(a, dtype=float).reshape(3) for a in
                                             (position, velocity, body_rate))  # fmt: skip
            attitude = np.asarray(attitude, dtype=float).reshape(4)
        load_estimate_row(self.est, r.finite, r.valid, r.landed, r.remaining, r.armed, r.on_ground, r.ground_since,
                          r.taken_off, position, velocity, attitude, body_rate, bool(valid), bool(landed),
                          float(remaining), self.now)  # fmt: skip
        out = self._step(dt)
        self.sent[:] = out
        return out

    def _begin(self, time_us: int, motor_speeds: np.ndarray | None) -> float:
        """The step's time and dt; the failure detector on the ESC telemetry."""
        dt = 0.004 if self.last_update is None else (time_us - self.last_update) * 1e-6
        if dt < 1e-4:  # min(max(dt, 1e-4), 0.05) without the calls
            dt = 1e-4
        if dt > 0.05:
            dt = 0.05
        self.last_update = self.now = int(time_us)
        self.have_estimate = True
        if motor_speeds is not None:
            for row, text, severity in self.motors.check(self.now, dt, self.sent, motor_speeds, self.p):
                self.emit(row, "text", text, severity)
        return dt

    def _step(self, dt: float) -> np.ndarray:
        """Steps 3-7 of the module docstring, on the estimate rows as loaded."""
        r, p, now = self.rows, self.p, self.now
        single = self.count == 1
        if failsafe_triggers(r.armed, r.on_ground, r.valid, r.finite, r.mode, LAND, OFFBOARD, r.remaining,
                             r.battery_level, r.gcs_at, r.gcs_lost, r.offboard_at, r.sticks_at, r.sticks_lost,
                             self.failsafe_params, now, self._triggers):  # fmt: skip
            for i in np.flatnonzero(self._triggers):
                self._failsafe(int(i), int(self._triggers[i]))
        if self._fence_watch:
            self._check_fence()
        if self._sticks_used:  # (until the first sample no row is manual: `rows.manual` stays clear)
            self._fly_sticks(dt)
        armed = r.armed
        if single:
            if not armed[0]:
                self.set_landed_state(0, ON_GROUND if r.on_ground[0] else IN_AIR)
                r.state.fill(0.0)
                return self._zeros.copy()
            if r.mode[0] == MISSION:
                self.missions[0].guide()
        else:
            for i in np.flatnonzero(~armed & (r.landed_state != np.where(r.on_ground, ON_GROUND, IN_AIR))):
                self.set_landed_state(int(i), ON_GROUND if r.on_ground[i] else IN_AIR)
            if not armed.any():
                r.state.fill(0.0)
                return self._zeros.copy()
            for i in np.flatnonzero(armed & (r.mode == MISSION)):
                self.missions[int(i)].guide()
        if guide_rows(r.mode, armed, r.valid, r.finite, r.on_ground, self.est, self.sp, r.home, r.takeoff_target,
                      r.yaw, r.yaw_rate, r.speed_xy, r.goto_speed, r.landing, r.rtl_phase, r.rtl_destination,
                      r.offboard, r.manual, r.task_flags, r.mission_active, r.mission_takeoff, r.no_yaw,
                      self.task_params, self._task_events, self._landed_next):  # fmt: skip
            for i in np.flatnonzero(self._task_events):
                self._task_event(int(i), int(self._task_events[i]))
        cascade.cascade(self.est, self.sp, r.gains, r.vehicle, r.rotors, r.state, dt, r.actuators, r.diagnostics)
        if self.motors.any_reallocated:
            r.actuators[r.removed] = 0.0
        if single:
            if self._landed_next[0] != r.landed_state[0]:
                self.set_landed_state(0, int(self._landed_next[0]))
            grounded = r.on_ground[0]
        else:
            for i in np.flatnonzero(armed & (self._landed_next != r.landed_state)):
                self.set_landed_state(int(i), int(self._landed_next[i]))
            grounded = r.on_ground.any()
        if grounded and auto_disarm(r.armed, r.on_ground, r.taken_off, r.ground_since, r.armed_at, now,
                                    p["COM_DISARM_LAND"], p["COM_DISARM_PRFLT"], self._codes):  # fmt: skip
            for i in np.flatnonzero(self._codes != KEEP):
                self._auto_disarm(int(i), int(self._codes[i]))
        if single:
            return r.actuators.copy() if armed[0] else self._zeros.copy()
        out = r.actuators.copy()
        out[~armed] = 0.0
        return out

    def _fly_sticks(self, dt: float) -> None:
        """The rows the sticks fly this step (a stick mode, or Position with sticks in use) get
        their setpoint rows from `manual_input` (PX4's manual flight tasks / mc_att_control /
        mc_rate_control); `guide_rows` leaves those rows' setpoints alone."""
        r, p = self.rows, self.p
        r.manual[:] = False
        for i in _indices(r.armed & ((r.mode == POSITION) | (r.mode == ALTITUDE) | (r.mode == STABILIZED)
                                     | (r.mode == ACRO))):  # fmt: skip
            sticks = self.sticks[i]
            mode = int(r.mode[i])
            if sticks is None or (mode == POSITION and not self.sticks_fresh(i)):
                continue  # Position without sticks holds; a stick mode without them is the failsafe's
            e = self.est[i]
            yaw = self.current_yaw(i)
            row = self.sp[i]
            if mode == POSITION:
                flags = manual_input.position_mode(sticks, e[0:3], e[3:6], yaw, row, p)
            elif mode == ALTITUDE:
                flags = manual_input.altitude_mode(sticks, e[0:3], e[3:6], yaw, row, p)
            elif mode == STABILIZED:
                flags = manual_input.stabilized_mode(sticks, yaw, bool(r.on_ground[i]), dt, row, p)
            else:
                flags = manual_input.acro_mode(sticks, row, p)
            r.manual[i] = True
            r.task_flags[i] = flags
            held = float(row[cascade.S_YAW])
            r.yaw[i] = held if math.isfinite(held) else yaw  # the heading kept when the sticks let go

    # --- what Python decides for the rows where something happened ------------------------------
    def _failsafe(self, row: int, bits: int) -> None:
        """PX4 commander's failsafe actions for the triggers of one row (`commander.failsafe_triggers`)."""
        r, p = self.rows, self.p
        flying = not r.on_ground[row]
        if bits & commander.ESTIMATE_LOST:
            self.emit(row, "text", "Failsafe: position estimate lost, landing", Severity.CRITICAL)
            self.land(row)
        if bits & commander.BATTERY_ROSE:
            level, soc = int(r.battery_level[row]), float(r.remaining[row])
            if level == 1:
                self.emit(row, "text", f"Low battery level ({soc:.0%}): return advised", Severity.WARNING)
            elif level == 2:
                self.emit(row, "text", f"Critical battery level ({soc:.0%}): returning", Severity.CRITICAL)
                if flying and r.mode[row] not in (RTL, LAND):
                    self.return_to_launch(row)
            else:
                self.emit(row, "text", f"Emergency battery level ({soc:.0%}): landing", Severity.EMERGENCY)
                if flying and r.mode[row] != LAND:
                    self.land(row)
        if bits & commander.LINK_LOST:
            r.gcs_lost[row] = True
            action = int(p["NAV_DLL_ACT"])
            self.emit(row, "text", "Connection to ground station lost", Severity.CRITICAL)
            if flying and action > 0 and r.mode[row] not in (RTL, LAND):
                if action == 1:
                    self.enter_hold(row, "Failsafe: link lost, holding")
                elif action == 2:
                    self.emit(row, "text", "Failsafe: link lost, returning", Severity.CRITICAL)
                    self.return_to_launch(row)
                else:
                    self.emit(row, "text", "Failsafe: link lost, landing", Severity.CRITICAL)
                    self.land(row)
        if bits & commander.OFFBOARD_LOST and r.mode[row] == OFFBOARD:
            # PX4 COM_OBL_RC_ACT with sticks in use, else hold (`offboard.offboard_loss_action`)
            then = offboard.offboard_loss_action(self.sticks_fresh(row), p["COM_OBL_RC_ACT"])
            self._fail_to(row, then, "Offboard setpoints lost", Severity.WARNING)
        if bits & commander.STICKS_LOST:
            r.sticks_lost[row] = True
            self.emit(row, "text", "Manual control lost", Severity.CRITICAL)
            rcl = manual_input.stick_loss_action(self.mode_of(row).value, p)
            if rcl != manual_input.RCL_NONE and flying and r.mode[row] not in (RTL, LAND):
                self._fail_to(row, _RCL_ACTIONS[rcl], "Failsafe: manual control lost", Severity.CRITICAL)
            elif r.mode[row] in STICK_MODES:  # a stick mode cannot fly on: hold (land without a position)
                self._fail_to(row, "hold" if self.position_ok(row) else "land", "Failsafe: manual control lost",
                              Severity.CRITICAL)  # fmt: skip

    def _fail_to(self, row: int, action: str, why: str, severity: Severity) -> None:
        """A failsafe's action by name (a `Mode` value, "terminate" or "disarm": here both disarm)."""
        if action == "hold":
            self.enter_hold(row, f"{why}: hold", severity)
            return
        self.emit(row, "text", f"{why}: {action}", severity)
        if action in ("terminate", "disarm"):
            self.disarm_row(row, f"{why}: disarmed")
        elif action == "rtl":
            self.return_to_launch(row)
        elif action == "land":
            self.land(row)
        else:
            reasons = self.set_mode(Mode(action), row)
            if reasons[row]:
                self.enter_hold(row, f"{why}: hold", severity)

    def _task_event(self, row: int, bits: int) -> None:
        if bits & TAKEOFF_DONE:  # `guide_rows` switched the row to HOLD already
            self.emit(row, "text", "Takeoff complete")
            self.emit(row, "mode", f"Mode: {Mode.HOLD.value}")
        if bits & RTL_LANDING:
            self.emit(row, "text", "RTL: landing at home")

    def _auto_disarm(self, row: int, reason: int) -> None:
        if reason == LANDED:
            self.disarm_row(row, "Landed: auto-disarmed")
            self.missions[row].landed()
        else:
            self.disarm_row(row, "No takeoff: auto-disarmed")
