"""Geofence: the fence as arrays, the per-step breach check over N rows, the hold point on a breach,
and the conversion of uploaded fence/rally items (PX4 `src/modules/navigator/geofence.cpp`,
`navigator_main.cpp` `Navigator::geofence_breach_check`, `GeofenceBreachAvoidance/
geofence_breach_avoidance.cpp`, `geofence_params.c`; the upload checks of `mavlink/mavlink_mission.cpp`).

**What is checked** (`check`, PX4 `Geofence::isCloserThanMaxDistToHome`, `isBelowMaxAltitude`,
`isInsidePolygonOrCircle`), each rule a bit of the row's answer:

- `MAX_DISTANCE`: GF_MAX_HOR_DIST > 0 and the horizontal distance to home ≥ it (PX4: inside is `<`);
- `MAX_ALTITUDE`: GF_MAX_VER_DIST > 0 and the height above home ≥ it;
- `OUTSIDE_INCLUSION`: outside an inclusion polygon or circle;
- `INSIDE_EXCLUSION`: inside an exclusion polygon or circle.

Zones combine as PX4 since 1.14 does (`isInsidePolygonOrCircle` ANDs `checkPointAgainstPolygonCircle`
over every zone): the vehicle must be inside *every* inclusion zone and outside every exclusion
zone (before 1.14 it was "inside at least one inclusion zone"). Polygons are tested with PNPOLY
(PX4 `Geofence::insidePolygon`, W. R. Franklin) on the local tangent plane (north, east about the
stack's NED origin) instead of raw latitude/longitude; circles as PX4's `insideCircle` (d² < r²).

**GF_PREDICT** (PX4 1.14/1.15; PX4 main has since dropped the prediction and always checks the
current position): the horizontal rules are checked at the test point one braking distance ahead
along the velocity, the altitude rule at the current altitude plus the vertical braking distance.
PX4's braking distance is not `sitl.control.flight_tasks.braking_point`'s constant-deceleration
v²/2a: `GeofenceBreachAvoidance::computeBrakingDistanceMultirotor` runs a jerk-limited
`VelocitySmoothing` stop (MPC_JERK_AUTO) from the speed with the acceleration still at its worst,
max(MPC_ACC_HOR, MPC_ACC_HOR_MAX), braking at MPC_ACC_HOR, and adds one check interval (0.2 s) of
travel; `stop_distance` ports it. It is deliberately longer than the stack's own stop, so the
breach is declared before the vehicle can cross.

**GF_ACTION** (PX4 `geofence_params.c`, `commander/failsafe/failsafe.cpp` `fromGfActParam`):
0 none, 1 warning, 2 hold, 3 return, 4 terminate — here the vehicle is disarmed instead (there is
no flight termination in the built-in stack; a disarmed multicopter falls as a terminated one
does), 5 land. PX4's default is 2. The hold point (`hold_target`) is PX4's loiter reposition on
a breach (`generateLoiterPointForMultirotor` / `generateLoiterAltitudeForMulticopter`). PX4 sends
it once per breach and, while loitering after it, only ORs new rules into the old ones (never
clears them: `_time_loitering_after_gf_breach`), so a vehicle hovering on the boundary does not
re-trigger or walk the hold point outward; the engine keeps that latch (per row) until the mode
changes. PX4 checks at 5 Hz (`CHECK_INTERVAL_US`; the prediction adds that interval's travel).

**Uploads** (`parse_fence`, `parse_rally`): MISSION_ITEMs of mission_type 1 and 2 into a `Fence`
and an (M, 3) array of rally points, or a `Refusal` carrying the MAV_MISSION_RESULT PX4 would send
(frames other than GLOBAL/GLOBAL_RELATIVE_ALT: UNSUPPORTED_FRAME; a polygon of fewer than 3
vertices: ERROR) plus what PX4 does not check and we refuse too, each with its reason: a command
that is no fence (rally) item, a polygon whose vertex counts disagree or that is cut short, a
polygon crossing itself, a circle radius that is not positive, a rally point at 0°/0°.
`screen` then drops the zones PX4's navigator discards when it loads a fence (a zone that does not
hold home; in flight with an action set, one that does not hold the vehicle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from sitl.control import mission
from sitl.control.interface import MissionItem, Severity
from sitl.env.geodesy import Home, geodetic_to_ned
from sitl.model.jit import njit

# MAV_CMD of the fence and rally items (MAVLink common.xml)
FENCE_RETURN_POINT = 5000
FENCE_POLYGON_VERTEX_INCLUSION = 5001
FENCE_POLYGON_VERTEX_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

# zone kinds (Fence.kind): bit 0 exclusion, bit 1 circle
POLYGON_INCLUSION, POLYGON_EXCLUSION, CIRCLE_INCLUSION, CIRCLE_EXCLUSION = 0, 1, 2, 3
EXCLUSION_BIT, CIRCLE_BIT = 1, 2
ZONE_KINDS = {
    FENCE_POLYGON_VERTEX_INCLUSION: POLYGON_INCLUSION,
    FENCE_POLYGON_VERTEX_EXCLUSION: POLYGON_EXCLUSION,
    FENCE_CIRCLE_INCLUSION: CIRCLE_INCLUSION,
    FENCE_CIRCLE_EXCLUSION: CIRCLE_EXCLUSION,
}

# the rules a row breaks (bits of `check`'s answer; PX4 geofence_result_s: max_dist, max_alt, custom fence)
MAX_DISTANCE, MAX_ALTITUDE, OUTSIDE_INCLUSION, INSIDE_EXCLUSION = 1, 2, 4, 8
ZONE_RULES = OUTSIDE_INCLUSION | INSIDE_EXCLUSION

# GF_ACTION (PX4 geofence_params.c)
ACTION_NONE, ACTION_WARN, ACTION_HOLD, ACTION_RTL, ACTION_TERMINATE, ACTION_LAND = 0, 1, 2, 3, 4, 5
ACTION_NAMES = {0: "none", 1: "warning", 2: "hold", 3: "return", 4: "terminate (disarm)", 5: "land"}

# GF_SOURCE: which position the engine passes to `check` (PX4: the global position estimate or raw GNSS)
SOURCE_ESTIMATE, SOURCE_GPS = 0, 1

# PX4's defaults of the parameters GF_PREDICT's stop distance reads that this stack's cascade has no
# use for (mc_pos_control's MPC_ACC_HOR_MAX, MPC_ACC_UP_MAX, MPC_JERK_AUTO)
PX4_ACC_HOR_MAX, PX4_ACC_UP_MAX, PX4_JERK_AUTO = 5.0, 4.0, 4.0
CHECK_INTERVAL_US = 200_000  # PX4 GEOFENCE_CHECK_INTERVAL_US: the navigator checks at 5 Hz
CHECK_INTERVAL_S = CHECK_INTERVAL_US / 1e6

# the frames PX4's parse_mavlink_mission_item takes for fence and rally items
GLOBAL_FRAMES = frozenset({0, 5})  # GLOBAL, GLOBAL_INT: altitude above mean sea level
RELATIVE_FRAMES = frozenset({3, 6})  # GLOBAL_RELATIVE_ALT(_INT): altitude above home


class MissionResult(IntEnum):
    """The MAV_MISSION_RESULT values the converters answer with (mirrored, as interface.Result mirrors MAV_RESULT)."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    INVALID_PARAM1 = 6
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13


@dataclass(frozen=True)
class Refusal:
    """Why an upload is refused: the MISSION_ACK `result` and a STATUSTEXT `reason` (≤ 50 chars)."""

    result: MissionResult
    reason: str


def _no_point() -> np.ndarray:
    return np.full(3, np.nan)


@dataclass(frozen=True)
class Fence:
    """An uploaded fence as arrays (what `check` and `hold_target` take), in metres about the NED
    origin. Zone z is `kind[z]`; its points are `points[start[z] : start[z] + count[z]]` (a polygon's
    vertices in order, or a circle's one centre) and a circle's radius is `radius[z]` (NaN for a
    polygon). `return_point` is the FENCE_RETURN_POINT (NED; NaN when none) — PX4 stores and ignores
    it ("TODO: do we need to store this?"), ArduPilot flies to it on a breach."""

    kind: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (Z,)
    start: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (Z,)
    count: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # (Z,)
    radius: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (Z,) m
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (P, 2) north, east m
    return_point: np.ndarray = field(default_factory=_no_point)  # (3,) NED m

    @property
    def zones(self) -> int:
        return int(self.kind.shape[0])

    def zone(self, z: int) -> np.ndarray:
        """The points of zone z ((count, 2) north, east)."""
        s = int(self.start[z])
        return self.points[s : s + int(self.count[z])]

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(kind, start, count, radius, points): the fence arguments of `check` and `hold_target`."""
        return self.kind, self.start, self.count, self.radius, self.points

    def select(self, keep: np.ndarray) -> Fence:
        """The fence with only the zones where `keep` is true (points renumbered)."""
        idx = np.flatnonzero(keep)
        pieces = [self.zone(int(z)) for z in idx]
        counts = np.array([len(p) for p in pieces], np.int64)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64) if len(idx) else counts
        pts = np.concatenate(pieces) if pieces else np.zeros((0, 2))
        return Fence(self.kind[idx].copy(), starts, counts, self.radius[idx].copy(), pts, self.return_point.copy())


# ---- geometry (compiled; one row or N rows) ---------------------------------------------------


@njit
def inside_polygon(north: float, east: float, points: np.ndarray, start: int, count: int) -> bool:
    """PNPOLY (PX4 `Geofence::insidePolygon`): a ray from the point toward +north crosses the edges
    an odd number of times. PX4 tests latitude against longitude the same way; here north/east."""
    inside = False
    j = start + count - 1
    for i in range(start, start + count):
        ni, ei = points[i, 0], points[i, 1]
        nj, ej = points[j, 0], points[j, 1]
        if (ei >= east) != (ej >= east) and north <= (nj - ni) * (east - ei) / (ej - ei) + ni:
            inside = not inside
        j = i
    return inside


@njit
def inside_circle(north: float, east: float, centre_n: float, centre_e: float, radius: float) -> bool:
    """PX4 `Geofence::insideCircle`: strictly inside, d² < r²."""
    dn = north - centre_n
    de = east - centre_e
    return dn * dn + de * de < radius * radius


@njit
def zone_rules(
    north: float,
    east: float,
    kind: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    radius: np.ndarray,
    points: np.ndarray,
) -> int:
    """The zone bits (`OUTSIDE_INCLUSION`, `INSIDE_EXCLUSION`) a horizontal point breaks."""
    rules = 0
    for z in range(kind.shape[0]):
        k = kind[z]
        if k & CIRCLE_BIT:
            s = start[z]
            inside = inside_circle(north, east, points[s, 0], points[s, 1], radius[z])
        else:
            inside = inside_polygon(north, east, points, start[z], count[z])
        if k & EXCLUSION_BIT:
            if inside:
                rules |= INSIDE_EXCLUSION
        elif not inside:
            rules |= OUTSIDE_INCLUSION
    return rules


@njit
def _poly(jerk: float, a0: float, v0: float, x0: float, t: float) -> tuple[float, float, float]:
    """VelocitySmoothing::evaluatePoly: (a, v, x) after t s at constant jerk."""
    return a0 + jerk * t, v0 + a0 * t + 0.5 * jerk * t * t, x0 + v0 * t + 0.5 * a0 * t * t + jerk * t * t * t / 6.0


@njit
def stop_distance(speed: float, accel_initial: float, accel_max: float, jerk_max: float) -> float:
    """How far PX4's `VelocitySmoothing` travels from `speed` (≥ 0) with the acceleration at
    `accel_initial` until it stands still, braking at most `accel_max` with jerk `jerk_max`
    (`updateDurations(0)` then `updateTraj(getTotalTime())`: computeDirection, computeT1/T2/T3,
    saturateT1ForAccel). A non-positive `accel_max` or `jerk_max` gives v²/(2·accel_max) or 0."""
    if not (jerk_max > 0.0 and accel_max > 0.0):
        return speed * speed / (2.0 * accel_max) if accel_max > 0.0 else 0.0
    a0, v0 = accel_initial, speed
    vel_zero_acc = v0
    if abs(a0) > 1.1920929e-07:  # FLT_EPSILON
        j_zero = -math.copysign(jerk_max, a0)
        t_zero = -a0 / j_zero
        vel_zero_acc = v0 + a0 * t_zero + 0.5 * j_zero * t_zero * t_zero
    direction = 0.0
    if vel_zero_acc != 0.0:
        direction = -math.copysign(1.0, vel_zero_acc)
    elif a0 != 0.0:
        direction = math.copysign(1.0, a0)
    if direction == 0.0:
        return 0.0
    j = direction * jerk_max
    v3 = -v0
    # computeT1(a0, v3, j, a_max)
    t1 = 0.0
    delta = 2.0 * a0 * a0 + 4.0 * j * v3
    if delta >= 0.0:
        root = math.sqrt(delta)
        t1_plus = (-a0 + 0.5 * root) / j
        t1_minus = (-a0 - 0.5 * root) / j
        if t1_plus >= 0.0 and a0 / j + t1_plus >= 0.0:
            t1 = t1_plus
        elif t1_minus >= 0.0 and a0 / j + t1_minus >= 0.0:
            t1 = t1_minus
    accel_t1 = a0 + j * t1
    if accel_t1 > accel_max:
        t1 = (accel_max - a0) / j
    elif accel_t1 < -accel_max:
        t1 = (-accel_max - a0) / j
    t1 = max(t1, 0.0)
    t3 = max(a0 / j + t1, 0.0)
    t2 = 0.0
    den = a0 + j * t1
    if abs(den) > 1.1920929e-07:
        t2 = (-0.5 * t1 * t1 * j - t1 * t3 * j - t1 * a0 + 0.5 * t3 * t3 * j - t3 * a0 + v3) / den
    t2 = max(t2, 0.0)
    a, v, x = _poly(j, a0, v0, 0.0, t1)
    a, v, x = _poly(0.0, a, v, x, t2)
    a, v, x = _poly(-j, a, v, x, t3)
    return x


@njit
def braking_distances(
    velocity: np.ndarray,
    acc_hor: float,
    acc_hor_max: float,
    acc_up: float,
    acc_down: float,
    jerk: float,
) -> tuple[float, float]:
    """PX4's (horizontal, vertical-up) test-point distances for one velocity (NED):
    `computeBrakingDistanceMultirotor` and `computeVerticalBrakingDistanceMultirotor`, each one
    check interval of travel longer than the stop; the vertical one signed (+ climbing)."""
    speed = math.hypot(velocity[0], velocity[1])
    hor = stop_distance(speed, max(acc_hor, acc_hor_max), acc_hor, jerk) + CHECK_INTERVAL_S * speed
    climb = -velocity[2]
    up_speed = abs(climb)
    ver = stop_distance(up_speed, max(acc_up, acc_down), acc_down if climb > 0.0 else acc_up, jerk)
    ver += CHECK_INTERVAL_S * up_speed
    if climb < 0.0:
        ver = -ver
    elif climb == 0.0:
        ver = 0.0
    return hor, ver


@njit
def check(
    position: np.ndarray,
    velocity: np.ndarray,
    home: np.ndarray,
    kind: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    radius: np.ndarray,
    points: np.ndarray,
    max_hor_dist: float,
    max_ver_dist: float,
    predict: bool,
    acc_hor: float,
    acc_hor_max: float,
    acc_up: float,
    acc_down: float,
    jerk: float,
    rules: np.ndarray,
    test_point: np.ndarray,
) -> bool:
    """The fence check of every row (PX4 `Navigator::geofence_breach_check`): `rules[i]` the bits
    row i breaks (0: inside), `test_point[i]` the NED point checked (the position, or with
    `predict` the braking point). A row whose position or velocity is not finite is not checked
    (rules 0, test point NaN), as PX4 skips the check without a valid position. `home` is (N, 3).
    Returns whether any row breaks a rule."""
    any_breach = False
    for i in range(position.shape[0]):
        rules[i] = 0
        n, e, d = position[i, 0], position[i, 1], position[i, 2]
        vn, ve, vd = velocity[i, 0], velocity[i, 1], velocity[i, 2]
        if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
            test_point[i, :] = np.nan
            continue
        if predict:
            if not (math.isfinite(vn) and math.isfinite(ve) and math.isfinite(vd)):
                test_point[i, :] = np.nan
                continue
            hor, ver = braking_distances(velocity[i], acc_hor, acc_hor_max, acc_up, acc_down, jerk)
            bearing = math.atan2(ve, vn)
            n += hor * math.cos(bearing)
            e += hor * math.sin(bearing)
            d -= ver
        test_point[i, 0], test_point[i, 1], test_point[i, 2] = n, e, d
        r = 0
        hn, he, hd = home[i, 0], home[i, 1], home[i, 2]
        if max_hor_dist > 0.0 and math.isfinite(hn + he) and not math.hypot(n - hn, e - he) < max_hor_dist:
            r |= MAX_DISTANCE
        if max_ver_dist > 0.0 and math.isfinite(hd) and not hd - d < max_ver_dist:
            r |= MAX_ALTITUDE
        r |= zone_rules(n, e, kind, start, count, radius, points)
        rules[i] = r
        if r != 0:
            any_breach = True
    return any_breach


@njit
def hold_target(
    position: np.ndarray,
    velocity: np.ndarray,
    home: np.ndarray,
    rules: np.ndarray,
    test_point: np.ndarray,
    kind: np.ndarray,
    start: np.ndarray,
    count: np.ndarray,
    radius: np.ndarray,
    points: np.ndarray,
    max_hor_dist: float,
    predict: bool,
    acc_hor: float,
    acc_hor_max: float,
    acc_up: float,
    acc_down: float,
    jerk: float,
    target: np.ndarray,
) -> None:
    """Where each breached row loiters (GF_ACTION hold; PX4 `generateLoiterPointForMultirotor`,
    `generateLoiterAltitudeForMulticopter`), NED into `target` (rows with `rules` 0 untouched):

    - a zone rule: with `predict`, the fence boundary along the velocity (searched to 0.5 m between
      the position, inside, and the test point, outside) less PX4's minimum distance to the fence
      (twice the stop from standstill at the worst acceleration); without it, or when the position
      itself is outside already, the position (PX4 main loiters there). PX4 1.14's search loop
      never runs (it starts with min = max = 0) and so takes half the braking distance as the
      boundary; this searches as the code means to;
    - the distance rule: on the line from home to the test point, that minimum distance inside
      GF_MAX_HOR_DIST;
    - else (altitude only): the braking point when faster than 0.5 m/s, else the position;
    - altitude: with the altitude rule, the current altitude plus the vertical braking distance
      less PX4's minimum vertical distance; else the current altitude."""
    min_hor = 2.0 * stop_distance(0.0, max(acc_hor, acc_hor_max), acc_hor, jerk)
    min_ver = 2.0 * stop_distance(0.0, max(acc_up, acc_down), acc_down, jerk)
    for i in range(position.shape[0]):
        r = rules[i]
        if r == 0:
            continue
        n, e, d = position[i, 0], position[i, 1], position[i, 2]
        hor, ver = braking_distances(velocity[i], acc_hor, acc_hor_max, acc_up, acc_down, jerk)
        speed = math.hypot(velocity[i, 0], velocity[i, 1])
        bearing = math.atan2(velocity[i, 1], velocity[i, 0])
        if not (math.isfinite(hor) and math.isfinite(ver) and math.isfinite(bearing)):
            hor, ver, speed, bearing = 0.0, 0.0, 0.0, 0.0  # no velocity: hold where it is
        cb, sb = math.cos(bearing), math.sin(bearing)
        tn, te = n, e
        if r & ZONE_RULES:
            if predict and zone_rules(n, e, kind, start, count, radius, points) == 0:
                lo, hi = 0.0, hor
                while hi - lo > 0.5:
                    mid = 0.5 * (lo + hi)
                    if zone_rules(n + mid * cb, e + mid * sb, kind, start, count, radius, points) == 0:
                        lo = mid
                    else:
                        hi = mid
                back = max(lo - min_hor, 0.0)
                tn, te = n + back * cb, e + back * sb
        elif r & MAX_DISTANCE:
            dn, de = test_point[i, 0] - home[i, 0], test_point[i, 1] - home[i, 1]
            dist = math.hypot(dn, de)
            keep = max(max_hor_dist - min_hor, 0.0)
            if dist > 0.0:
                tn, te = home[i, 0] + dn / dist * keep, home[i, 1] + de / dist * keep
        elif speed > 0.5:
            tn, te = n + hor * cb, e + hor * sb
        td = d
        if r & MAX_ALTITUDE:
            td = d - ver + min_ver
        target[i, 0], target[i, 1], target[i, 2] = tn, te, td


# ---- what a breach does and says --------------------------------------------------------------


def action_of(value: float) -> int:
    """GF_ACTION as PX4's `fromGfActParam` reads it: an unknown value is a warning."""
    v = int(value)
    return v if v in ACTION_NAMES else ACTION_WARN


BREACH_TEXTS = {  # PX4 commander HealthAndArmingChecks/checks/geofenceCheck.cpp (mavlink_log_critical)
    MAX_DISTANCE: "Geofence: exceeding maximum distance to Home",
    MAX_ALTITUDE: "Geofence: exceeding maximum altitude above Home",
    ZONE_RULES: "Geofence: approaching or outside geofence",
}
FAILSAFE_TEXT = "Failsafe activated"  # commander/failsafe/framework.cpp FailsafeBase::notifyUser


def breach_messages(rules: int, action: int) -> list[tuple[Severity, str]]:
    """The STATUSTEXTs PX4 sends when a fence breach begins: one CRITICAL line per broken rule
    (geofenceCheck.cpp), then, for an action beyond a warning, the failsafe's "Failsafe activated"
    (its event text, "… switching to Hold", goes out as an event that QGC shows, not as
    STATUSTEXT). Nothing for GF_ACTION 0 or no broken rule (PX4 reports no breach then)."""
    if rules == 0 or action == ACTION_NONE:
        return []
    out = [(Severity.CRITICAL, text) for bits, text in BREACH_TEXTS.items() if rules & bits]
    if action != ACTION_WARN:
        out.append((Severity.CRITICAL, FAILSAFE_TEXT))
    return out


def fence_enabled(has_zones: bool, max_hor_dist: float, max_ver_dist: float, action: int) -> bool:
    """Whether a fence is being enforced: SYS_STATUS's GEOFENCE *enabled* bit (MAVProxy shows
    "fence enabled"; present is always set, health is cleared on a breach, "fence breach")."""
    return action != ACTION_NONE and (has_zones or max_hor_dist > 0.0 or max_ver_dist > 0.0)


# ---- uploads: items → Fence / rally points ----------------------------------------------------


def _vertex_count(param1: float) -> int:
    """PX4 `(uint16_t)(param1 + 0.5f)`; −1 when that is no count (NaN, negative, huge)."""
    if not (math.isfinite(param1) and -0.5 < param1 < 65535.5):
        return -1
    return int(param1 + 0.5)


def _segments_cross(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> bool:
    """Whether segments ab and cd share a point (touching counts)."""

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> bool:
        return bool(min(p[0], q[0]) <= r[0] <= max(p[0], q[0]) and min(p[1], q[1]) <= r[1] <= max(p[1], q[1]))

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if ((o1 > 0 > o2) or (o1 < 0 < o2)) and ((o3 > 0 > o4) or (o3 < 0 < o4)):
        return True
    return (
        (o1 == 0 and on(a, b, c)) or (o2 == 0 and on(a, b, d)) or (o3 == 0 and on(c, d, a)) or (o4 == 0 and on(c, d, b))
    )


def polygon_problem(vertices: np.ndarray) -> str | None:
    """Why a polygon (n, 2) cannot be a fence zone, or None: fewer than 3 distinct vertices, a
    non-finite vertex, no area, or two edges that cross (PNPOLY — and PX4 — assume a simple
    polygon; a bow tie has no well-defined inside)."""
    if vertices.shape[0] < 3:
        return f"{vertices.shape[0]} vertices (3 needed)"
    if not np.all(np.isfinite(vertices)):
        return "a vertex is not finite"
    n = vertices.shape[0]
    for i in range(n):
        if np.array_equal(vertices[i], vertices[(i + 1) % n]):
            return f"vertex {i} repeated"
    x, y = vertices[:, 0], vertices[:, 1]
    if abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) < 1e-6:
        return "no area"
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue  # neighbouring edges share a vertex
            if _segments_cross(vertices[i], vertices[(i + 1) % n], vertices[j], vertices[(j + 1) % n]):
                return f"edges {i} and {j} cross"
    return None


def _frame_refusal(item: MissionItem) -> Refusal | None:
    if item.frame not in GLOBAL_FRAMES | RELATIVE_FRAMES:
        return Refusal(MissionResult.UNSUPPORTED_FRAME, f"Fence item {item.seq}: frame {item.frame} unsupported")
    if not (math.isfinite(item.x) and -90.0 <= item.x <= 90.0):
        return Refusal(MissionResult.INVALID_PARAM5_X, f"Fence item {item.seq}: latitude invalid")
    if not (math.isfinite(item.y) and -180.0 <= item.y <= 180.0):
        return Refusal(MissionResult.INVALID_PARAM6_Y, f"Fence item {item.seq}: longitude invalid")
    return None


def _north_east(items: list[MissionItem], origin: Home) -> np.ndarray:
    lat = np.array([it.x for it in items], float)
    lon = np.array([it.y for it in items], float)
    return geodetic_to_ned(lat, lon, np.full(lat.shape, origin.altitude_m), origin)[:, 0:2].reshape(-1, 2)


def parse_fence(items: list[MissionItem], origin: Home, home_ned: np.ndarray) -> Fence | Refusal:
    """The fence of an uploaded mission_type 1 list (items in seq order), or why it is refused.

    Polygons: consecutive POLYGON_VERTEX items, each with param1 = the vertex count (as MAVSDK's
    `Geofence.upload_geofence`, QGC and MAVProxy's `fence addpoly` send them); circles: one item,
    param1 = radius; a RETURN_POINT kept in `Fence.return_point`. Vertex altitudes are ignored (as
    PX4 does); relative altitudes are above `home_ned`."""
    kinds: list[int] = []
    starts: list[int] = []
    counts: list[int] = []
    radii: list[float] = []
    pieces: list[np.ndarray] = []
    total = 0
    return_point = _no_point()
    i = 0
    while i < len(items):
        item = items[i]
        if item.seq != i:
            return Refusal(MissionResult.INVALID_SEQUENCE, f"Fence item {i} has seq {item.seq}")
        refusal = _frame_refusal(item)
        if refusal is not None:
            return refusal
        if item.command == FENCE_RETURN_POINT:
            if not math.isfinite(item.z):
                return Refusal(MissionResult.INVALID_PARAM7, f"Fence item {i}: altitude invalid")
            return_point = np.array(mission.target(item, origin, home_ned), float)
            i += 1
        elif item.command in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            if not (math.isfinite(item.param1) and item.param1 > 0.0):
                return Refusal(MissionResult.INVALID_PARAM1, f"Fence item {i}: radius {item.param1:g} not > 0")
            kinds.append(ZONE_KINDS[item.command])
            starts.append(total)
            counts.append(1)
            radii.append(float(item.param1))
            pieces.append(_north_east([item], origin))
            total += 1
            i += 1
        elif item.command in (FENCE_POLYGON_VERTEX_INCLUSION, FENCE_POLYGON_VERTEX_EXCLUSION):
            n = _vertex_count(item.param1)
            if n < 0:
                return Refusal(MissionResult.INVALID_PARAM1, f"Fence item {i}: vertex count {item.param1:g}")
            if n < 3:  # mavlink_mission.cpp: "Fence: too few vertices" → MAV_MISSION_ERROR
                return Refusal(MissionResult.ERROR, f"Fence polygon at item {i}: too few vertices")
            group = items[i : i + n]
            if len(group) < n:
                return Refusal(MissionResult.ERROR, f"Fence polygon at item {i}: {len(group)} of {n} vertices")
            for k, vertex in enumerate(group):
                if vertex.seq != i + k:
                    return Refusal(MissionResult.INVALID_SEQUENCE, f"Fence item {i + k} has seq {vertex.seq}")
                if vertex.command != item.command or _vertex_count(vertex.param1) != n:
                    return Refusal(MissionResult.INVALID_PARAM1, f"Fence item {i + k}: vertex count differs")
                refusal = _frame_refusal(vertex)
                if refusal is not None:
                    return refusal
            vertices = _north_east(group, origin)
            problem = polygon_problem(vertices)
            if problem is not None:
                return Refusal(MissionResult.ERROR, f"Fence polygon at item {i}: {problem}"[:50])
            kinds.append(ZONE_KINDS[item.command])
            starts.append(total)
            counts.append(n)
            radii.append(math.nan)
            pieces.append(vertices)
            total += n
            i += n
        else:
            return Refusal(MissionResult.UNSUPPORTED, f"Fence item {i}: command {item.command} is no fence item")
    return Fence(
        np.array(kinds, np.int64),
        np.array(starts, np.int64),
        np.array(counts, np.int64),
        np.array(radii, float),
        np.concatenate(pieces) if pieces else np.zeros((0, 2)),
        return_point,
    )


def parse_rally(items: list[MissionItem], origin: Home, home_ned: np.ndarray) -> np.ndarray | Refusal:
    """The rally points (M, 3) NED of an uploaded mission_type 2 list, or why it is refused:
    RALLY_POINT items in a global frame (PX4 `RTL::extractValidSafePointPosition`: GLOBAL is above
    mean sea level, GLOBAL_RELATIVE_ALT above home; PX4 skips a point at 0°/0°, refused here)."""
    out = np.zeros((len(items), 3))
    for i, item in enumerate(items):
        if item.seq != i:
            return Refusal(MissionResult.INVALID_SEQUENCE, f"Rally item {i} has seq {item.seq}")
        if item.command != RALLY_POINT:
            return Refusal(MissionResult.UNSUPPORTED, f"Rally item {i}: command {item.command} is no rally point")
        refusal = _frame_refusal(item)
        if refusal is not None:
            return Refusal(refusal.result, refusal.reason.replace("Fence", "Rally"))
        if not math.isfinite(item.z):
            return Refusal(MissionResult.INVALID_PARAM7, f"Rally item {i}: altitude invalid")
        if item.x == 0.0 and item.y == 0.0:
            return Refusal(MissionResult.INVALID_PARAM5_X, f"Rally item {i}: at 0/0")
        out[i] = mission.target(item, origin, home_ned)
    return out


def screen(fence: Fence, home: np.ndarray, position: np.ndarray | None = None) -> tuple[Fence, list[str]]:
    """The zones PX4's navigator keeps when it loads a fence (`Geofence::_updateFence`), and the
    CRITICAL texts it sends for the others: a zone that does not hold `home` (NED; an inclusion
    zone must contain it, an exclusion zone must not), and — pass `position` when flying with a
    GF_ACTION other than none — one that does not hold the vehicle."""
    keep = np.ones(fence.zones, bool)
    texts: list[str] = []
    checks = [(home, "Geofence invalid, doesn't contain Home position")]
    if position is not None:
        checks.append((position, "Geofence invalid, doesn't contain current vehicle position"))
    for z in range(fence.zones):
        one = fence.select(np.arange(fence.zones) == z)
        for point, text in checks:
            if np.all(np.isfinite(point[0:2])):
                r = zone_rules(float(point[0]), float(point[1]), one.kind, one.start, one.count, one.radius, one.points)
                if r and keep[z]:
                    keep[z] = False
                    texts.append(text)
    return (fence if keep.all() else fence.select(keep)), texts
