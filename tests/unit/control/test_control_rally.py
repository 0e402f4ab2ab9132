"""RTL destinations by RTL_TYPE (sitl.control.rally, PX4 rtl.cpp findRtlDestination): the closest of
home and rally points, PX4's 10 m and 2 m rules, rally-only with its fallback, the types mapped to
home, and N rows answering as one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.control import rally

HOME = np.array([0.0, 0.0, 0.0])
RALLY = np.array([[100.0, 0.0, -20.0], [0.0, -60.0, -5.0], [5.0, 5.0, 0.0]])  # the last within 10 m of home


def where(position: list[float], rtl_type: int, points: np.ndarray = RALLY, land: list[float] | None = None):
    return rally.destination(np.array(position), HOME, points, rtl_type, None if land is None else np.array(land))


def test_type_0_returns_to_the_closest_of_home_and_rally_points() -> None:
    dest, index = where([90.0, 0.0, -30.0], 0)
    assert index == 0 and list(dest) == [100.0, 0.0, -20.0]
    dest, index = where([10.0, -10.0, -30.0], 0)
    assert index == rally.HOME and list(dest) == list(HOME)
    assert where([0.0, -55.0, -30.0], 0)[1] == 1


def test_a_rally_point_next_to_home_is_ignored_and_must_be_2_m_closer() -> None:
    assert where([6.0, 6.0, -10.0], 0)[1] == rally.HOME, "the point 7 m from home is no destination"
    assert where([6.0, 6.0, -10.0], 5)[1] == 2, "RTL_TYPE 5 takes it"
    near_tie = np.array([[0.0, 59.0, -10.0]])  # home 30 m, rally 29 m from the vehicle: not 2 m closer
    assert where([0.0, 30.0, -10.0], 0, near_tie)[1] == rally.HOME
    assert where([0.0, 31.0, -10.0], 0, near_tie)[1] == 0  # home 31 m, rally 28 m


def test_type_1_prefers_rally_points_and_mission_landing_over_home() -> None:
    assert where([1.0, 1.0, -10.0], 1)[1] == 1, "home is 1.4 m away, the rally point 61 m: still the rally point"
    assert where([1.0, 1.0, -10.0], 1, np.zeros((0, 3)))[1] == rally.HOME, "none: home"
    dest, index = where([1.0, 1.0, -10.0], 1, np.zeros((0, 3)), land=[40.0, 0.0, 0.0])
    assert index == rally.MISSION_LAND and list(dest) == [40.0, 0.0, 0.0]


def test_type_3_takes_the_closest_of_all_and_0_never_the_mission_landing() -> None:
    land = [70.0, 0.0, 0.0]
    assert where([65.0, 0.0, -10.0], 3, land=land)[1] == rally.MISSION_LAND
    assert where([65.0, 0.0, -10.0], 0, land=land)[1] == 0


def test_type_5_rally_only_else_stays() -> None:
    dest, index = where([3.0, 3.0, -10.0], 5)
    assert index == 2
    dest, index = where([3.0, 4.0, -10.0], 5, np.zeros((0, 3)))
    assert index == rally.HERE and list(dest) == [3.0, 4.0, -10.0]


@pytest.mark.parametrize("rtl_type", [2, 4])
def test_mission_path_types_return_home_directly(rtl_type: int) -> None:
    assert where([95.0, 0.0, -10.0], rtl_type, land=[96.0, 0.0, 0.0])[1] == rally.HOME


def test_type_6_is_type_0_without_a_flight_time_estimate() -> None:
    for p in ([90.0, 0.0, -30.0], [10.0, -10.0, -30.0], [0.0, -55.0, -30.0]):
        (d6, k6), (d0, k0) = where(p, 6), where(p, 0)
        assert k6 == k0 and np.array_equal(d6, d0)


def test_non_finite_rally_points_are_skipped_and_rows_answer_alone() -> None:
    points = np.array([[math.nan, 0.0, 0.0], [100.0, 0.0, -20.0]])
    assert where([95.0, 0.0, -10.0], 0, points)[1] == 1
    rng = np.random.default_rng(3)
    pos = rng.uniform(-120, 120, (64, 3))
    homes = rng.uniform(-5, 5, (64, 3))
    out = np.zeros((64, 3))
    index = np.zeros(64, np.int64)
    rally.destinations(pos, homes, RALLY, np.full((64, 3), np.nan), 0, out, index)
    for i in range(0, 64, 7):
        dest, k = rally.destination(pos[i], homes[i], RALLY, 0)
        assert k == index[i] and np.array_equal(dest, out[i])
    assert {int(k) for k in index} >= {rally.HOME, 0, 1}
