"""Missions: items as uploaded (MISSION_ITEM_INT) → what the stack flies (commands, frames,
targets), and `Mission`, one vehicle's mission as PX4's navigator flies it (`src/modules/
navigator/mission.cpp`, `mission_block.cpp`): takeoff, waypoints with acceptance radius and hold
time, loiter, land, RTL, DO_JUMP, DO_CHANGE_SPEED, DO_SET_HOME; the heading of MIS_YAWMODE
(`Mission::heading_sp_update`); corners cut at the speed PX4's trajectory allows in a turn
(`math::computeMaxSpeedInWaypoint`, FlightTaskAuto) when the next item is a waypoint flown
through; a finished mission loiters at its last item in MISSION (PX4 stays in AUTO.MISSION).

Frames (MAV_FRAME): GLOBAL 0 and GLOBAL_INT 5 carry MSL altitude; GLOBAL_RELATIVE_ALT 3 and 6
(and the terrain frames 10/11, flown as relative: there is no terrain model) carry altitude
above home; LOCAL_NED 1 is metres about the NED origin; MISSION 2 has no position. Latitude and
longitude both 0 mean "here" (PX4 takes NaN, ArduPilot 0, for items like takeoff and land).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sitl.control import cascade
from sitl.control.interface import MissionItem, MissionState, Severity
from sitl.control.rows import MISSION
from sitl.env.geodesy import Home, geodetic_to_ned

if TYPE_CHECKING:
    from sitl.control.engine import StackEngine

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND, NAV_TAKEOFF})
POSITION_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_LAND, NAV_TAKEOFF})

FRAME_GLOBAL = frozenset({0, 5})
FRAME_RELATIVE = frozenset({3, 6, 10, 11})
FRAME_LOCAL = frozenset({1})
FRAME_MISSION = frozenset({2})
FRAMES = FRAME_GLOBAL | FRAME_RELATIVE | FRAME_LOCAL | FRAME_MISSION

HOME_PLACEHOLDER_RADIUS_M = 50.0


def is_nav(command: int) -> bool:
    """MAV_CMD_NAV_* occupy 16…95 (anything there that we do not fly is refused at upload)."""
    return 16 <= command <= 95


def validate(items: list[MissionItem]) -> str | None:
    """The reason a mission cannot be flown, or None. Unknown DO/condition/camera commands are
    accepted and skipped in flight (ground stations add them freely); unknown NAV commands are
    refused, as PX4 refuses them at upload."""
    for i, item in enumerate(items):
        if item.seq != i:
            return f"Mission rejected: item {i} has seq {item.seq}"
        if is_nav(item.command) and item.command not in NAV_COMMANDS:
            return f"Mission rejected: unsupported command {item.command}"
        if item.command in POSITION_COMMANDS:
            if item.frame not in FRAMES:
                return f"Mission rejected: item {i} frame {item.frame}"
            if not (math.isfinite(item.x) and math.isfinite(item.y) and math.isfinite(item.z)):
                return f"Mission rejected: item {i} position not finite"
            if item.frame in FRAME_GLOBAL | FRAME_RELATIVE and not (-90 <= item.x <= 90 and -180 <= item.y <= 180):
                return f"Mission rejected: item {i} latitude/longitude"
        if item.command == DO_JUMP and not (0 <= item.param1 < len(items) and math.isfinite(item.param2)):
            return f"Mission rejected: item {i} jumps to {item.param1:g}"
    return None


def is_home_placeholder(items: list[MissionItem], origin: Home, home_ned: np.ndarray) -> bool:
    """ArduPilot-style uploads (MAVProxy, Mission Planner) put home at seq 0 as a NAV_WAYPOINT in
    frame GLOBAL; ArduPilot never flies it. Recognised when it is at (or 0/0 for) home."""
    if not items:
        return False
    first = items[0]
    if first.seq != 0 or first.command != NAV_WAYPOINT or first.frame != 0:
        return False
    if first.x == 0.0 and first.y == 0.0:
        return True
    p = geodetic_to_ned(np.array(first.x), np.array(first.y), np.array(origin.altitude_m), origin)
    return bool(math.hypot(float(p[0]) - home_ned[0], float(p[1]) - home_ned[1]) <= HOME_PLACEHOLDER_RADIUS_M)


def target(item: MissionItem, origin: Home, home_ned: np.ndarray) -> tuple[float, float, float]:
    """NED target of a position item: (north, east, down); NaN north/east where the item gives
    no horizontal position (frame MISSION, or latitude/longitude 0/0), NaN down for frame
    MISSION. Relative altitudes are above the home position (which `set_home` may move)."""
    nan = math.nan
    if item.frame in FRAME_LOCAL:
        return float(item.x), float(item.y), float(item.z)
    if item.frame in FRAME_MISSION:
        return nan, nan, nan
    home_msl = origin.altitude_m - float(home_ned[2])
    alt = float(item.z) if item.frame in FRAME_GLOBAL else home_msl + float(item.z)
    down = origin.altitude_m - alt  # NED down of that altitude about the origin (exact to < 1 mm near home)
    if item.x == 0.0 and item.y == 0.0:
        return nan, nan, down
    p = geodetic_to_ned(np.array(item.x), np.array(item.y), np.array(alt), origin)
    return float(p[0]), float(p[1]), float(p[2])


_ACTIVE, _COMPLETE = MissionState.ACTIVE, MissionState.COMPLETE


class Mission:
    """One row's mission (row `row` of the engine `host`): the items, where it is in them, and
    each step's guidance of the current item, written into the row's setpoint through the
    engine's flight-task helpers (`hold_at`, `descend_at`). Requests answer with a denial text
    ("" = accepted)."""

    def __init__(self, host: StackEngine, row: int) -> None:
        self.host = host
        self.row = row
        self.items: list[MissionItem] = []
        self.first = 0  # 1 when seq 0 is an ArduPilot-style home placeholder
        self.index = 0
        self._state = MissionState.NO_MISSION
        self.item_started = False
        self.reached_at: int | None = None
        self.item_target = np.zeros(3)
        self.climb_origin = np.zeros(2)
        self.speed: float | None = None  # DO_CHANGE_SPEED (None: cruise)
        self.jumps: dict[int, int] = {}  # DO_JUMP seq → repeats left
        self._phase = ""  # of the current item: takeoff, climb, approach, descend, landed

    # the row's flags the per-step kernel reads follow the state and the phase
    @property
    def state(self) -> MissionState:
        return self._state

    @state.setter
    def state(self, value: MissionState) -> None:
        self._state = value
        self.host.rows.mission_active[self.row] = value == _ACTIVE

    @property
    def phase(self) -> str:
        return self._phase

    @phase.setter
    def phase(self, value: str) -> None:
        self._phase = value
        self.host.rows.mission_takeoff[self.row] = value == "takeoff"

    @property
    def flyable(self) -> bool:
        return len(self.items) > self.first

    @property
    def state_is_active(self) -> bool:
        return self._state == _ACTIVE

    def pause(self) -> None:
        self.state = MissionState.PAUSED

    # --- requests ----------------------------------------------------------------------------
    def upload(self, items: list[MissionItem]) -> str:
        host, row = self.host, self.row
        items = [i for i in items if i.mission_type == 0]
        reason = validate(items)
        if reason is not None:
            return reason
        self.items = list(items)
        self.first = 1 if is_home_placeholder(self.items, host.origin, host.rows.home[row]) else 0
        self.index = self.first
        self.state = MissionState.NOT_STARTED if self.flyable else MissionState.NO_MISSION
        self.jumps = {}
        self.item_started = False
        if host.rows.mode[row] == MISSION and host.rows.armed[row]:
            if self.flyable:
                self.state = _ACTIVE
                self.start_item()
            else:
                host.enter_hold(row, "Mission cleared: hold")
        return ""

    def clear(self) -> None:
        self.items = []
        self.first = self.index = 0
        self.state = MissionState.NO_MISSION
        if self.host.rows.mode[self.row] == MISSION:
            self.host.enter_hold(self.row, "Mission cleared: hold")

    def start(self, first: int | None = None) -> str:
        host, row = self.host, self.row
        if not self.flyable:
            return "Mission denied: no valid mission"
        if not host.position_ok(row):
            return "Mission denied: no valid position estimate"
        if first is not None:
            if not 0 <= first < len(self.items):
                return f"Mission denied: no item {first}"
            self.index = max(first, self.first)
        elif self.state == _COMPLETE:
            self.index = self.first
        self.speed = None
        self.jumps = {}
        host.switch(row, MISSION)
        if host.rows.armed[row]:
            self.state = _ACTIVE
            self.start_item()
        else:
            self.state = MissionState.NOT_STARTED
            self.item_started = False
        return ""

    def set_current(self, seq: int) -> str:
        host, row = self.host, self.row
        if not 0 <= seq < len(self.items):
            return f"No mission item {seq}"
        self.index = max(int(seq), self.first)
        if host.rows.mode[row] == MISSION and host.rows.armed[row]:
            if self.state == _COMPLETE:
                self.state = _ACTIVE
            self.start_item()
        else:
            self.item_started = False
        return ""

    def begin(self) -> None:
        """Armed in MISSION: fly from the current item."""
        self.start_item()
        self.state = _ACTIVE

    def landed(self) -> None:
        """Auto-disarmed after landing: a mission that was flying is finished."""
        if self.host.rows.mode[self.row] == MISSION and self.state == _ACTIVE:
            self.complete()

    # --- the items ---------------------------------------------------------------------------
    def start_item(self) -> None:
        """Begin the current item: resolve its target (here where it gives none)."""
        host, row = self.host, self.row
        self.item_started = True
        self.reached_at = None
        self.phase = ""
        if self.index >= len(self.items):
            return
        item = self.items[self.index]
        here = host.est[row, 0:3].copy()
        if item.command in POSITION_COMMANDS:
            n, east, d = target(item, host.origin, host.rows.home[row])
            self.item_target[:] = (
                n if math.isfinite(n) else here[0],
                east if math.isfinite(east) else here[1],
                d if math.isfinite(d) else here[2],
            )
            if item.command == NAV_TAKEOFF:
                self.phase = "takeoff"
                self.item_target[0:2] = here[0:2]
            elif host.rows.on_ground[row] and item.command != NAV_LAND:
                self.phase = "climb"  # PX4 climbs vertically before the first waypoint
                self.climb_origin[:] = here[0:2]
            if item.command == NAV_LAND:
                self.phase = "approach"
            yaw = item.param4
            if item.command in (NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF) and math.isfinite(yaw):
                host.rows.yaw[row] = math.radians(yaw)

    def _reached(self) -> None:
        item = self.items[self.index]
        self.host.emit(self.row, "mission_item_reached", f"Reached mission item {item.seq}", seq=item.seq)

    def _advance(self) -> None:
        if self.index + 1 >= len(self.items):
            self.complete()
            return
        self.index += 1
        self.start_item()

    def complete(self) -> None:
        """The last item is done: the vehicle loiters at it, still in MISSION (as PX4's mission
        does: `mission_result.finished`, mode unchanged), unless it landed."""
        self.state = _COMPLETE
        self.host.emit(self.row, "text", "Mission finished")

    # --- the step ----------------------------------------------------------------------------
    def guide(self) -> None:
        """This step's setpoint for the row in MISSION (a mode it switches to — HOLD at the end,
        RTL — is guided by the engine's kernel in the same step)."""
        host, row = self.host, self.row
        if self.state != _ACTIVE:
            host.hold_at(row, self.item_target.copy() if self.state == _COMPLETE else host.target(row).copy())
            return
        if not self.item_started:
            self.start_item()
        for _ in range(len(self.items) + 1):  # DO items complete at once, several per step
            item = self.items[self.index]
            cmd = item.command
            if cmd in POSITION_COMMANDS:
                self._fly_item(item)
                return
            if cmd == NAV_RETURN_TO_LAUNCH:
                self._reached()
                self.state = _COMPLETE
                host.emit(row, "text", "Mission finished: returning")
                host.return_to_launch(row)
                return
            # airspeed (0) or ground speed (1): a multicopter flies ground speed either way
            speed = item.param2
            kind = item.param1 if math.isfinite(item.param1) else 1.0
            if cmd == DO_CHANGE_SPEED and math.isfinite(speed) and speed > 0 and int(kind) in (0, 1):
                self.speed = float(item.param2)
            if cmd == DO_SET_HOME:  # param1 1: here; else the item's position (PX4 commander's DO_SET_HOME)
                here = item.param1 == 1.0 or (item.x == 0.0 and item.y == 0.0)
                home = host.est[row, 0:3].copy() if here else np.array(target(item, host.origin, host.rows.home[row]))
                host.set_home(home, row)
            self._reached()
            if cmd == DO_JUMP:
                left = self.jumps.get(item.seq, int(item.param2))
                if left != 0:
                    self.jumps[item.seq] = left - 1 if left > 0 else left
                    self.index = max(int(item.param1), self.first)
                    self.start_item()
                    continue
            before = self.state
            self._advance()
            if self.state != before:
                if host.rows.mode[row] == MISSION:
                    self.guide()
                return
        host.hold_at(row, host.target(row).copy())

    def _fly_item(self, item: MissionItem) -> None:
        host, row = self.host, self.row
        p = host.p
        pos = host.est[row, 0:3]
        tgt = self.item_target
        speed = self.speed or p["MPC_XY_CRUISE"]
        if self.phase in ("takeoff", "climb"):
            takeoff = self.phase == "takeoff"
            host.hold_at(row, (float(tgt[0] if takeoff else pos[0]), float(tgt[1] if takeoff else pos[1]),
                               float(tgt[2])), speed)  # fmt: skip
            if not takeoff:
                host.target(row)[0:2] = self.climb_origin
            if float(pos[2]) <= tgt[2] + p["NAV_MC_ALT_RAD"]:
                if takeoff:
                    self._reached()
                    self.phase = ""
                    self._advance()
                    return
                self.phase = ""
            return
        if item.command == NAV_LAND:
            if self.phase == "approach":
                host.hold_at(row, (float(tgt[0]), float(tgt[1]), float(pos[2])), speed)
                if math.hypot(float(pos[0]) - tgt[0], float(pos[1]) - tgt[1]) < p["NAV_ACC_RAD"]:
                    self.phase = "descend"
            if self.phase == "descend":
                host.rows.landing[row] = True
                host.descend_at(row, float(tgt[0]), float(tgt[1]), float(pos[2]))
                if host.rows.on_ground[row]:
                    self.phase = "landed"
                    self._reached()
                    self.state = _COMPLETE
                    host.emit(row, "text", "Mission finished: landed", Severity.INFO)
            return
        host.hold_at(row, tgt.copy(), speed)
        radius = item.param2 if item.command == NAV_WAYPOINT and item.param2 > 0 else p["NAV_ACC_RAD"]
        self._heading(pos, tgt, p)
        if self.reached_at is None:
            self._cut_corner(pos, tgt, item, radius, speed)
        if self.reached_at is None:
            horizontal = math.hypot(float(pos[0]) - tgt[0], float(pos[1]) - tgt[1])
            if horizontal <= radius and abs(float(pos[2]) - tgt[2]) <= p["NAV_MC_ALT_RAD"]:
                self.reached_at = host.now
                self._reached()
            return
        if item.command == NAV_LOITER_UNLIM:
            return
        hold = item.param1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
        if not math.isfinite(hold) or hold < 0:
            hold = 0.0
        if host.now - self.reached_at >= hold * 1e6:
            self._advance()

    def _heading(self, pos: np.ndarray, tgt: np.ndarray, p: dict[str, float]) -> None:
        """PX4 `Mission::heading_sp_update` for a waypoint (MIS_YAWMODE 1, 2, 3): the nose
        towards the waypoint, towards home or away from it — updated only while farther than
        NAV_ACC_RAD from where it points (close in, the bearing swings)."""
        mode = int(p["MIS_YAWMODE"])
        if mode == 0:
            return  # the waypoint's own yaw (param4), set when the item started
        host, row = self.host, self.row
        point = tgt if mode == 1 else host.rows.home[row]
        dn, de = float(point[0]) - float(pos[0]), float(point[1]) - float(pos[1])
        if math.hypot(dn, de) > p["NAV_ACC_RAD"]:
            yaw = math.atan2(de, dn) + (math.pi if mode == 3 else 0.0)
            host.rows.yaw[row] = math.atan2(math.sin(yaw), math.cos(yaw))

    def _cut_corner(self, pos: np.ndarray, tgt: np.ndarray, item: MissionItem, radius: float, speed: float) -> None:
        """Fly through a waypoint the next item continues from (no hold time, the next item a
        waypoint): arrive at the speed PX4's trajectory allows in the turn,
        √(MPC_ACC_HOR · r · tan(α/2)) for the angle α between the legs and the acceptance radius r
        (`math::computeMaxSpeedInWaypoint`), as a velocity feed-forward towards the waypoint, so
        the vehicle does not stop there; it turns for the next leg inside the radius."""
        if item.command != NAV_WAYPOINT or (math.isfinite(item.param1) and item.param1 > 0.0):
            return
        nxt = self.items[self.index + 1] if self.index + 1 < len(self.items) else None
        if nxt is None or nxt.command != NAV_WAYPOINT:
            return
        host, row = self.host, self.row
        n, e, _ = target(nxt, host.origin, host.rows.home[row])
        if not (math.isfinite(n) and math.isfinite(e)):
            return
        inn, ine = float(tgt[0]) - float(pos[0]), float(tgt[1]) - float(pos[1])
        outn, oute = n - float(tgt[0]), e - float(tgt[1])
        d_in, d_out = math.hypot(inn, ine), math.hypot(outn, oute)
        if d_in < 1e-3 or d_out < 1e-3:
            return
        cos_turn = (inn * outn + ine * oute) / (d_in * d_out)  # 1: straight on
        alpha = math.pi - math.acos(max(-1.0, min(1.0, cos_turn)))  # the angle between the legs
        if alpha <= 1e-3:
            return  # a U-turn: stop at the waypoint
        v = min(speed, math.sqrt(host.p["MPC_ACC_HOR"] * radius * math.tan(0.5 * alpha)))
        sp = host.sp[row]
        sp[cascade.S_VELOCITY] = v * inn / d_in
        sp[cascade.S_VELOCITY + 1] = v * ine / d_in
