"""Mission items as uploaded (MISSION_ITEM_INT) → what the stack flies: commands, frames, targets.

Frames (MAV_FRAME): GLOBAL 0 and GLOBAL_INT 5 carry MSL altitude; GLOBAL_RELATIVE_ALT 3 and 6
(and the terrain frames 10/11, flown as relative: there is no terrain model) carry altitude
above home; LOCAL_NED 1 is metres about the NED origin; MISSION 2 has no position. Latitude and
longitude both 0 mean "here" (PX4 takes NaN, ArduPilot 0, for items like takeoff and land).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control.interface import MissionItem
from sitl.env.geodesy import Home, geodetic_to_ned

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
DO_JUMP = 177
DO_CHANGE_SPEED = 178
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
