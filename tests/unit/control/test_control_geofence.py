"""The geofence part (sitl.control.geofence): point in polygon (concave, near an edge), circles, the
home circle and altitude, PX4's zone semantics, GF_PREDICT's braking distance, the hold point, the
upload converter (MAVSDK and MAVProxy item shapes, PX4's refusals), screening and the breach texts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.control import geofence as gf
from sitl.control.interface import MissionItem, Severity
from sitl.env.geodesy import Home, geodetic_to_ned, ned_to_geodetic

ORIGIN = Home()
HOME_NED = np.zeros(3)
# PX4 defaults: MPC_ACC_HOR 3, MPC_ACC_HOR_MAX 5, MPC_ACC_UP_MAX 4, MPC_ACC_DOWN_MAX 3, MPC_JERK_AUTO 4
BRAKE = (3.0, 5.0, 4.0, 3.0, 4.0)


def fence_of(*zones: tuple[int, list[tuple[float, float]], float]) -> gf.Fence:
    """A Fence from (kind, points north/east, radius) zones."""
    kinds, starts, counts, radii, pts = [], [], [], [], []
    for kind, points, radius in zones:
        kinds.append(kind)
        starts.append(len(pts))
        counts.append(len(points))
        radii.append(radius)
        pts += points
    return gf.Fence(
        np.array(kinds, np.int64), np.array(starts, np.int64), np.array(counts, np.int64),
        np.array(radii, float), np.array(pts, float).reshape(-1, 2),
    )  # fmt: skip


SQUARE = [(0.0, 0.0), (0.0, 100.0), (100.0, 100.0), (100.0, 0.0)]  # north, east
U_SHAPE = [(0.0, 0.0), (0.0, 90.0), (90.0, 90.0), (90.0, 60.0), (30.0, 60.0), (30.0, 30.0), (90.0, 30.0), (90.0, 0.0)]


def run_check(
    fence: gf.Fence,
    position: np.ndarray,
    velocity: np.ndarray | None = None,
    *,
    max_hor: float = 0.0,
    max_ver: float = 0.0,
    predict: bool = False,
    home: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    position = np.atleast_2d(np.asarray(position, float))
    n = position.shape[0]
    velocity = np.zeros((n, 3)) if velocity is None else np.atleast_2d(np.asarray(velocity, float))
    home = np.zeros((n, 3)) if home is None else np.atleast_2d(home)
    rules = np.zeros(n, np.int64)
    test = np.zeros((n, 3))
    gf.check(position, velocity, home, *fence.arrays(), max_hor, max_ver, predict, *BRAKE, rules, test)
    return rules, test


def rules_at(fence: gf.Fence, north: float, east: float) -> int:
    return int(run_check(fence, [north, east, -10.0])[0][0])


# ---- geometry ---------------------------------------------------------------------------------


def test_point_in_convex_and_concave_polygons() -> None:
    square = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan))
    assert rules_at(square, 50, 50) == 0
    assert rules_at(square, 150, 50) == gf.OUTSIDE_INCLUSION and rules_at(square, 50, -1) == gf.OUTSIDE_INCLUSION
    u = fence_of((gf.POLYGON_INCLUSION, U_SHAPE, math.nan))
    assert rules_at(u, 10, 45) == 0, "the base of the U"
    assert rules_at(u, 60, 15) == 0 and rules_at(u, 60, 75) == 0, "both arms"
    assert rules_at(u, 60, 45) == gf.OUTSIDE_INCLUSION, "the notch between the arms is outside"
    assert rules_at(u, 89.9, 45) == gf.OUTSIDE_INCLUSION and rules_at(u, 29.9, 45) == 0


def test_points_a_centimetre_either_side_of_an_edge() -> None:
    square = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan))
    for north, east in [(99.99, 50), (50, 99.99), (0.01, 50), (50, 0.01)]:
        assert rules_at(square, north, east) == 0, (north, east)
    for north, east in [(100.01, 50), (50, 100.01), (-0.01, 50), (50, -0.01)]:
        assert rules_at(square, north, east) == gf.OUTSIDE_INCLUSION, (north, east)
    tilted = fence_of((gf.POLYGON_INCLUSION, [(0.0, 0.0), (50.0, 50.0), (0.0, 100.0), (-50.0, 50.0)], math.nan))
    assert rules_at(tilted, 24.99, 25) == 0 and rules_at(tilted, 25.01, 25) == gf.OUTSIDE_INCLUSION


def test_circles_are_strict_and_exclusions_forbid_their_inside() -> None:
    inc = fence_of((gf.CIRCLE_INCLUSION, [(10.0, 20.0)], 30.0))
    assert rules_at(inc, 10 + 29.99, 20) == 0 and rules_at(inc, 10 + 30.0, 20) == gf.OUTSIDE_INCLUSION
    exc = fence_of((gf.CIRCLE_EXCLUSION, [(10.0, 20.0)], 30.0))
    assert rules_at(exc, 10, 20) == gf.INSIDE_EXCLUSION and rules_at(exc, 10, 50.01) == 0
    hole = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan), (gf.POLYGON_EXCLUSION, U_SHAPE, math.nan))
    assert rules_at(hole, 10, 45) == gf.INSIDE_EXCLUSION and rules_at(hole, 60, 45) == 0
    assert rules_at(hole, 120, 45) == gf.OUTSIDE_INCLUSION


def test_every_inclusion_zone_must_hold_the_vehicle_as_in_px4_since_1_14() -> None:
    two = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan), (gf.CIRCLE_INCLUSION, [(100.0, 100.0)], 40.0))
    assert rules_at(two, 90, 90) == 0, "in both"
    assert rules_at(two, 20, 20) == gf.OUTSIDE_INCLUSION, "in the square only"
    assert rules_at(two, 120, 120) == gf.OUTSIDE_INCLUSION, "in the circle only"
    assert rules_at(gf.Fence(), 1e6, 1e6) == 0, "no zones: no zone rule"


def test_home_circle_and_altitude_limits() -> None:
    empty = gf.Fence()
    home = np.array([[5.0, 5.0, 2.0]])
    inside = run_check(empty, [5 + 99.9, 5, -50], max_hor=100, home=home)[0][0]
    at_edge = run_check(empty, [5 + 100.0, 5, -50], max_hor=100, home=home)[0][0]
    assert inside == 0 and at_edge == gf.MAX_DISTANCE, "PX4: inside is strictly closer than GF_MAX_HOR_DIST"
    assert run_check(empty, [0, 0, 2 - 29.9], max_ver=30, home=home)[0][0] == 0
    assert run_check(empty, [0, 0, 2 - 30.0], max_ver=30, home=home)[0][0] == gf.MAX_ALTITUDE
    both = run_check(empty, [300, 0, -100], max_hor=100, max_ver=30, home=home)[0][0]
    assert both == gf.MAX_DISTANCE | gf.MAX_ALTITUDE
    assert run_check(empty, [1e5, 0, -1e4], home=home)[0][0] == 0, "0 disables both"


def test_rows_without_a_finite_position_are_not_checked() -> None:
    rules, test = run_check(gf.Fence(), [[math.nan, 0, 0], [500, 0, 0]], max_hor=100)
    assert list(rules) == [0, gf.MAX_DISTANCE] and np.isnan(test[0]).all() and test[1, 0] == 500


# ---- GF_PREDICT ---------------------------------------------------------------------------------


def test_stop_distance_is_px4s_jerk_limited_stop() -> None:
    a, j = 3.0, 4.0
    for v in (5.0, 10.0):  # v ≥ a²/j: a constant-deceleration phase
        assert gf.stop_distance(v, 0.0, a, j) == pytest.approx(v * v / (2 * a) + v * a / (2 * j))
    v = 1.0  # v < a²/j: the deceleration never reaches a
    assert gf.stop_distance(v, 0.0, a, j) == pytest.approx(v * math.sqrt(v / j))
    assert gf.stop_distance(0.0, 0.0, a, j) == 0.0
    worst = gf.stop_distance(5.0, 5.0, a, j)
    assert worst > gf.stop_distance(5.0, 0.0, a, j), "still accelerating forward: it takes longer"
    hor, ver = gf.braking_distances(np.array([3.0, 4.0, 0.0]), *BRAKE)
    assert hor == pytest.approx(gf.stop_distance(5.0, 5.0, 3.0, 4.0) + 0.2 * 5.0) and ver == 0.0
    _, up = gf.braking_distances(np.array([0.0, 0.0, -2.0]), *BRAKE)
    _, down = gf.braking_distances(np.array([0.0, 0.0, 2.0]), *BRAKE)
    assert up > 0 > down


def test_predict_breaches_before_the_fence_is_reached() -> None:
    square = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan))
    hor, _ = gf.braking_distances(np.array([5.0, 0.0, 0.0]), *BRAKE)
    ahead = 100.0 - hor  # the test point 1 m beyond the north edge …
    pos = np.array([[ahead + 1.0, 50, -10], [ahead - 1.0, 50, -10], [ahead + 1.0, 50, -10]])
    vel = np.array([[5.0, 0, 0], [5.0, 0, 0], [-5.0, 0, 0]])
    rules, test = run_check(square, pos, vel, predict=True)
    assert list(rules) == [gf.OUTSIDE_INCLUSION, 0, 0], "… breaches; 2 m further back or flying away does not"
    assert test[0, 0] == pytest.approx(101.0) and test[0, 1] == pytest.approx(50)
    assert list(run_check(square, pos, vel, predict=False)[0]) == [0, 0, 0]
    climbing = run_check(gf.Fence(), [0, 0, -28], [0, 0, -2.0], max_ver=30, predict=True)[0][0]
    assert climbing == gf.MAX_ALTITUDE


def test_n_rows_give_the_bits_of_each_row_alone() -> None:
    rng = np.random.default_rng(7)
    fence = fence_of((gf.POLYGON_INCLUSION, U_SHAPE, math.nan), (gf.CIRCLE_EXCLUSION, [(10.0, 10.0)], 5.0))
    pos = np.column_stack([rng.uniform(-20, 110, 200), rng.uniform(-20, 110, 200), rng.uniform(-40, 0, 200)])
    vel = rng.normal(0, 4, (200, 3))
    rules, test = run_check(fence, pos, vel, max_hor=90, max_ver=30, predict=True)
    for i in range(0, 200, 17):
        r1, t1 = run_check(fence, pos[i], vel[i], max_hor=90, max_ver=30, predict=True)
        assert r1[0] == rules[i] and np.array_equal(t1[0], test[i])
    assert len(set(rules.tolist())) > 3, "the sample exercises several rules"


# ---- the hold point -----------------------------------------------------------------------------


def hold(fence: gf.Fence, position: list[float], velocity: list[float], *, max_hor: float = 0.0,
         max_ver: float = 0.0, predict: bool = False) -> tuple[int, np.ndarray]:  # fmt: skip
    pos, vel = np.array([position], float), np.array([velocity], float)
    rules, test = run_check(fence, pos, vel, max_hor=max_hor, max_ver=max_ver, predict=predict)
    target = np.full((1, 3), -1.0)
    gf.hold_target(pos, vel, np.zeros((1, 3)), rules, test, fence.kind, fence.start, fence.count, fence.radius,
                   fence.points, max_hor, predict, *BRAKE, target)  # fmt: skip
    return int(rules[0]), target[0]


def test_hold_inside_the_home_circle_on_the_line_to_the_test_point() -> None:
    rules, target = hold(gf.Fence(), [60.0, 80.0, -10], [0, 0, 0], max_hor=100)
    min_hor = 2 * gf.stop_distance(0.0, 5.0, 3.0, 4.0)
    assert rules == gf.MAX_DISTANCE
    assert math.hypot(target[0], target[1]) == pytest.approx(100 - min_hor)
    assert math.atan2(target[1], target[0]) == pytest.approx(math.atan2(80, 60)) and target[2] == -10


def test_hold_short_of_the_fence_when_predicting_and_in_place_when_not() -> None:
    square = fence_of((gf.POLYGON_INCLUSION, SQUARE, math.nan))
    hor, _ = gf.braking_distances(np.array([5.0, 0.0, 0.0]), *BRAKE)
    start = 100.0 - hor + 3.0
    rules, target = hold(square, [start, 50, -10], [5, 0, 0], predict=True)
    min_hor = 2 * gf.stop_distance(0.0, 5.0, 3.0, 4.0)
    assert rules == gf.OUTSIDE_INCLUSION
    assert target[0] == pytest.approx(100 - min_hor, abs=0.5) and target[1] == pytest.approx(50)
    assert rules_at(square, target[0], target[1]) == 0, "the hold point is inside"
    rules, target = hold(square, [101.0, 50, -10], [5, 0, 0], predict=False)
    assert rules == gf.OUTSIDE_INCLUSION and list(target) == [101.0, 50.0, -10.0], "already out: hold there"


def test_a_row_without_a_velocity_holds_where_it_is() -> None:
    rules, target = hold(gf.Fence(), [0.0, 0.0, -31.0], [math.nan, 0, 0], max_hor=20, max_ver=30)
    assert rules == gf.MAX_ALTITUDE and np.isfinite(target).all() and list(target[0:2]) == [0.0, 0.0]


def test_hold_below_the_ceiling() -> None:
    rules, target = hold(gf.Fence(), [0.0, 0.0, -31.0], [0, 0, 0], max_ver=30)
    min_ver = 2 * gf.stop_distance(0.0, 4.0, 3.0, 4.0)
    assert rules == gf.MAX_ALTITUDE and target[2] == pytest.approx(-31.0 + min_ver) and target[2] > -31.0


# ---- uploads ------------------------------------------------------------------------------------


def item(seq: int, command: int, north: float, east: float, param1: float = 0.0, *, frame: int = 5,
         z: float = 0.0) -> MissionItem:  # fmt: skip
    lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), ORIGIN)
    return MissionItem(seq, frame, command, param1, x=float(lat), y=float(lon), z=z, mission_type=1)


def polygon_items(first: int, command: int, points: list[tuple[float, float]], **kw: int) -> list[MissionItem]:
    return [item(first + k, command, n, e, float(len(points)), **kw) for k, (n, e) in enumerate(points)]


def test_mavsdk_polygons_and_circles_become_zones() -> None:
    # MAVSDK geofence_impl.cpp: every vertex GLOBAL_INT with param1 = the polygon's vertex count; circles
    # one item with param1 = radius
    items = polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, SQUARE)
    items += polygon_items(4, gf.FENCE_POLYGON_VERTEX_EXCLUSION, [(10.0, 10.0), (10.0, 20.0), (20.0, 15.0)])
    items.append(item(7, gf.FENCE_CIRCLE_EXCLUSION, 70.0, 70.0, 12.5))
    items.append(item(8, gf.FENCE_RETURN_POINT, 50.0, 50.0, frame=6, z=15.0))
    fence = gf.parse_fence(items, ORIGIN, HOME_NED)
    assert isinstance(fence, gf.Fence) and fence.zones == 3
    assert list(fence.kind) == [gf.POLYGON_INCLUSION, gf.POLYGON_EXCLUSION, gf.CIRCLE_EXCLUSION]
    assert list(fence.count) == [4, 3, 1] and list(fence.start) == [0, 4, 7]
    np.testing.assert_allclose(fence.zone(0), np.array(SQUARE), atol=1e-6)
    assert fence.radius[2] == 12.5 and math.isnan(fence.radius[0])
    np.testing.assert_allclose(fence.return_point, [50.0, 50.0, -15.0], atol=1e-3)
    assert rules_at(fence, 50, 50) == 0 and rules_at(fence, 15, 14) == gf.INSIDE_EXCLUSION


def test_mavproxy_addpoly_items_in_frame_global() -> None:
    # MAVProxy mavproxy_fence.py cmd_addpoly: MAV_FRAME_GLOBAL, `count` points on a circle around the click
    centre = geodetic_to_ned(np.array(47.3985), np.array(8.5460), np.array(488.0), ORIGIN)
    points = [(float(centre[0]) + 20 * math.cos(a), float(centre[1]) + 20 * math.sin(a))
              for a in np.radians([0, 90, 180, 270])]  # fmt: skip
    fence = gf.parse_fence(polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, points, frame=0), ORIGIN, HOME_NED)
    assert isinstance(fence, gf.Fence) and list(fence.count) == [4]
    assert rules_at(fence, float(centre[0]), float(centre[1])) == 0
    assert rules_at(fence, float(centre[0]) + 19, float(centre[1]) + 19) == gf.OUTSIDE_INCLUSION


@pytest.mark.parametrize(
    ("items", "result", "reason"),
    [
        (polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, SQUARE[:2]), gf.MissionResult.ERROR, "too few vertices"),
        (polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, SQUARE)[:3], gf.MissionResult.ERROR, "3 of 4 vertices"),
        (polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, [(0.0, 0.0), (0.0, 100.0), (100.0, 0.0), (100.0, 100.0)]),
         gf.MissionResult.ERROR, "edges 1 and 3 cross"),
        (polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, SQUARE, frame=1), gf.MissionResult.UNSUPPORTED_FRAME,
         "frame 1"),
        ([item(0, 16, 1.0, 1.0)], gf.MissionResult.UNSUPPORTED, "no fence item"),
        ([item(0, gf.FENCE_CIRCLE_INCLUSION, 0.0, 0.0, 0.0)], gf.MissionResult.INVALID_PARAM1, "radius 0"),
        ([item(0, gf.FENCE_CIRCLE_INCLUSION, 0.0, 0.0, math.nan)], gf.MissionResult.INVALID_PARAM1, "radius nan"),
        ([item(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, 0.0, 0.0, math.nan)], gf.MissionResult.INVALID_PARAM1, "count"),
    ],
)  # fmt: skip
def test_invalid_fences_are_refused_with_px4s_result(items: list[MissionItem], result: int, reason: str) -> None:
    refusal = gf.parse_fence(items, ORIGIN, HOME_NED)
    assert isinstance(refusal, gf.Refusal) and refusal.result == result and reason in refusal.reason
    assert len(refusal.reason) <= 50


def test_vertex_counts_that_disagree_are_refused() -> None:
    items = polygon_items(0, gf.FENCE_POLYGON_VERTEX_INCLUSION, SQUARE)
    items[2] = MissionItem(2, 5, gf.FENCE_POLYGON_VERTEX_INCLUSION, 5.0, x=items[2].x, y=items[2].y, mission_type=1)
    refusal = gf.parse_fence(items, ORIGIN, HOME_NED)
    assert isinstance(refusal, gf.Refusal) and refusal.result == gf.MissionResult.INVALID_PARAM1


def test_polygon_problems() -> None:
    assert gf.polygon_problem(np.array(SQUARE)) is None and gf.polygon_problem(np.array(U_SHAPE)) is None
    assert gf.polygon_problem(np.array([(0.0, 0.0), (0.0, 1.0), (0.0, 1.0), (1.0, 0.0)])) == "vertex 1 repeated"
    assert gf.polygon_problem(np.array([(0.0, 0.0), (0.0, 1.0), (0.0, 2.0)])) == "no area"
    assert gf.polygon_problem(np.array([(0.0, 0.0), (0.0, math.inf), (1.0, 0.0)])) == "a vertex is not finite"
    touching = np.array([(0.0, 0.0), (0.0, 10.0), (10.0, 10.0), (0.0, 5.0), (10.0, 0.0)])  # vertex 3 on edge 0
    assert gf.polygon_problem(touching) is not None


def test_rally_points_in_msl_and_relative_frames() -> None:
    home = np.array([0.0, 0.0, -2.0])  # home 2 m above the origin
    rel = item(0, gf.RALLY_POINT, 30.0, 40.0, frame=6, z=20.0)
    msl = item(1, gf.RALLY_POINT, -30.0, 0.0, frame=0, z=ORIGIN.altitude_m + 5.0)
    points = gf.parse_rally([rel, msl], ORIGIN, home)
    assert isinstance(points, np.ndarray) and points.shape == (2, 3)
    np.testing.assert_allclose(points, [[30.0, 40.0, -22.0], [-30.0, 0.0, -5.0]], atol=1e-3)
    zero = MissionItem(0, 6, gf.RALLY_POINT, x=0.0, y=0.0, z=10.0, mission_type=2)
    for bad, result in [
        ([zero], gf.MissionResult.INVALID_PARAM5_X),
        ([item(0, 16, 1.0, 1.0, frame=6)], gf.MissionResult.UNSUPPORTED),
        ([item(0, gf.RALLY_POINT, 1.0, 1.0, frame=1)], gf.MissionResult.UNSUPPORTED_FRAME),
    ]:
        refusal = gf.parse_rally(bad, ORIGIN, home)
        assert isinstance(refusal, gf.Refusal) and refusal.result == result, refusal


def test_screen_drops_zones_px4_discards() -> None:
    fence = fence_of(
        (gf.POLYGON_INCLUSION, [(-10.0, -10.0), (-10.0, 10.0), (10.0, 10.0), (10.0, -10.0)], math.nan),
        (gf.CIRCLE_INCLUSION, [(500.0, 500.0)], 10.0),  # does not hold home
        (gf.CIRCLE_EXCLUSION, [(0.0, 0.0)], 2.0),  # home inside an exclusion zone
        (gf.CIRCLE_EXCLUSION, [(5.0, 5.0)], 1.0),
    )
    kept, texts = gf.screen(fence, np.zeros(3))
    assert list(kept.kind) == [gf.POLYGON_INCLUSION, gf.CIRCLE_EXCLUSION] and kept.radius[1] == 1.0
    assert texts == ["Geofence invalid, doesn't contain Home position"] * 2
    kept, texts = gf.screen(fence, np.zeros(3), position=np.array([5.0, 5.0, -10.0]))
    assert list(kept.kind) == [gf.POLYGON_INCLUSION] and texts[-1].endswith("current vehicle position")
    same, none = gf.screen(kept, np.zeros(3))
    assert same is kept and none == []


# ---- what a breach says -------------------------------------------------------------------------


def test_breach_messages_are_px4s() -> None:
    crit = Severity.CRITICAL
    assert gf.breach_messages(gf.MAX_DISTANCE, gf.ACTION_WARN) == [
        (crit, "Geofence: exceeding maximum distance to Home")
    ]
    assert gf.breach_messages(gf.MAX_ALTITUDE | gf.INSIDE_EXCLUSION, gf.ACTION_HOLD) == [
        (crit, "Geofence: exceeding maximum altitude above Home"),
        (crit, "Geofence: approaching or outside geofence"),
        (crit, "Failsafe activated"),
    ]
    assert gf.breach_messages(gf.OUTSIDE_INCLUSION, gf.ACTION_NONE) == [] and gf.breach_messages(0, 3) == []
    assert [gf.action_of(v) for v in (0, 2, 4, 5, 9)] == [0, 2, 4, 5, gf.ACTION_WARN]
    assert gf.fence_enabled(True, 0, 0, gf.ACTION_HOLD) and gf.fence_enabled(False, 50, 0, gf.ACTION_RTL)
    assert not gf.fence_enabled(True, 50, 0, gf.ACTION_NONE) and not gf.fence_enabled(False, 0, 0, gf.ACTION_HOLD)


def test_the_parameters_have_px4s_defaults_and_ranges() -> None:
    from sitl.control.parameters import SPECS, ParameterTable

    table = ParameterTable()
    names = [s.name for s in SPECS]
    block = ["GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "GF_PREDICT", "GF_SOURCE", "RTL_TYPE"]
    assert names[-len(block) :] == block, "appended at the end: every earlier index is kept"
    assert [table[n] for n in block] == [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    assert all(table.get(n).kind == "int32" for n in ("GF_ACTION", "GF_PREDICT", "GF_SOURCE", "RTL_TYPE"))
    assert table.set("GF_ACTION", 5).accepted and not table.set("GF_ACTION", 6).accepted
    assert not table.set("RTL_TYPE", 1.5).accepted and table.set("RTL_TYPE", 6).accepted
    assert not table.set("GF_MAX_HOR_DIST", -1).accepted


def test_random_uploads_are_parsed_or_refused_never_raised() -> None:
    rng = np.random.default_rng(11)
    commands = [*gf.ZONE_KINDS, gf.FENCE_RETURN_POINT, gf.RALLY_POINT, 16]
    params = [0.0, 1.0, 3.0, 4.0, 10.0, -2.0, math.nan, math.inf, 1e9]
    accepted = 0
    for _ in range(400):
        n = int(rng.integers(1, 9))
        items = [
            MissionItem(
                seq,
                int(rng.choice([0, 1, 3, 5, 6, 2])),
                int(rng.choice(commands)),
                float(rng.choice(params)),
                x=float(rng.uniform(47.39, 47.41)),
                y=float(rng.uniform(8.54, 8.55)),
                z=float(rng.choice(params)),
                mission_type=1,
            )
            for seq in range(n)
        ]
        for parse in (gf.parse_fence, gf.parse_rally):
            out = parse(items, ORIGIN, HOME_NED)
            if isinstance(out, gf.Refusal):
                assert out.reason and len(out.reason) <= 50 and out.result != gf.MissionResult.ACCEPTED
            elif isinstance(out, gf.Fence):
                accepted += 1
                assert np.isfinite(out.points).all() and (np.nan_to_num(out.radius, nan=1.0) > 0).all()
            else:
                assert np.isfinite(out).all()
    assert accepted > 0
