"""Fence and rally uploads through the link (sitl.link.gcs.missions → sitl.control.geofence): a valid
fence is stored, parsed and handed to an autopilot that takes one (and not to one that does not),
an invalid one is ACKed with PX4's MAV_MISSION_RESULT and a STATUSTEXT, clear hands over nothing;
SYS_STATUS's GEOFENCE bits follow GF_* and the autopilot's `fence_breached`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gcs_bench import (
    HOME_LAT_E7,
    HOME_LON_E7,
    Bench,
    FakeFenceAutopilot,
    FakeParameters,
    fence_item,
    of_type,
    upload_items,
)
from pymavlink.dialects.v20 import development as mavlink

from sitl.control import geofence
from sitl.control.interface import Parameter

M = mavlink
D = 1000  # 1e-4 degrees: about 11 m north, 7.5 m east here


def square(command: int = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, first: int = 0, size: int = 10) -> list:
    corners = [(-size, -size), (-size, size), (size, size), (size, -size)]
    return [fence_item(first + k, command, HOME_LAT_E7 + n * D, HOME_LON_E7 + e * D, 4.0)
            for k, (n, e) in enumerate(corners)]  # fmt: skip


def test_a_fence_is_parsed_and_handed_to_an_autopilot_that_takes_one() -> None:
    b = Bench(autopilot=FakeFenceAutopilot())
    items = [*square(), fence_item(4, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, HOME_LAT_E7 + 5 * D, HOME_LON_E7, 20.0)]
    (ack,) = upload_items(b, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == M.MAV_MISSION_TYPE_FENCE
    ((fence,),) = b.ap.called("upload_fence")
    assert isinstance(fence, geofence.Fence) and fence.zones == 2
    assert list(fence.kind) == [geofence.POLYGON_INCLUSION, geofence.CIRCLE_EXCLUSION] and fence.radius[1] == 20.0
    assert fence.zone(0)[:, 0].min() == pytest.approx(-111.2, abs=0.5), "10e-3 degrees south, in metres"
    assert b.v.missions.fence is fence and len(b.v.missions.stored[M.MAV_MISSION_TYPE_FENCE]) == 5
    (count,) = b.send(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert count.count == 5, "downloaded as uploaded"
    (ack,) = b.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_FENCE))
    assert ack.type == M.MAV_MISSION_ACCEPTED
    cleared = b.ap.called("upload_fence")[-1][0]
    assert cleared.zones == 0 and b.v.missions.fence.zones == 0


def test_rally_points_reach_the_autopilot_in_ned() -> None:
    b = Bench(autopilot=FakeFenceAutopilot())
    items = [
        fence_item(0, M.MAV_CMD_NAV_RALLY_POINT, HOME_LAT_E7 + 9 * D, HOME_LON_E7, frame=6, z=15.0,
                   mission_type=M.MAV_MISSION_TYPE_RALLY),
        fence_item(1, M.MAV_CMD_NAV_RALLY_POINT, HOME_LAT_E7, HOME_LON_E7 - 9 * D, frame=6, z=25.0,
                   mission_type=M.MAV_MISSION_TYPE_RALLY),
    ]  # fmt: skip
    (ack,) = upload_items(b, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    ((points,),) = b.ap.called("upload_rally")
    assert points.shape == (2, 3) and points[0, 0] == pytest.approx(100.1, abs=0.5) and points[1, 1] < -60
    np.testing.assert_allclose(points[:, 2], [-15.0, -25.0], atol=0.01)
    b.send(M.MAVLink_mission_clear_all_message(1, 1, M.MAV_MISSION_TYPE_ALL))
    assert b.ap.called("upload_rally")[-1][0].shape == (0, 3) and b.ap.called("upload_fence")[-1][0].zones == 0


@pytest.mark.parametrize(
    ("items", "result"),
    [
        (square()[:2], M.MAV_MISSION_ERROR),  # 2 of 4 vertices
        ([fence_item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, HOME_LAT_E7 + k * D, HOME_LON_E7, 2.0)
          for k in range(2)], M.MAV_MISSION_ERROR),  # PX4: "Fence: too few vertices"
        ([fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME_LAT_E7, HOME_LON_E7, 10.0, frame=1)],
         M.MAV_MISSION_UNSUPPORTED_FRAME),
        ([fence_item(0, M.MAV_CMD_NAV_WAYPOINT, HOME_LAT_E7, HOME_LON_E7)], M.MAV_MISSION_UNSUPPORTED),
        ([fence_item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, HOME_LAT_E7, HOME_LON_E7, -5.0)],
         M.MAV_MISSION_INVALID_PARAM1),
    ],
)  # fmt: skip
def test_an_invalid_fence_is_refused_and_the_old_one_kept(items: list, result: int) -> None:
    b = Bench(autopilot=FakeFenceAutopilot())
    assert upload_items(b, square())[0].type == M.MAV_MISSION_ACCEPTED
    replies = upload_items(b, items)
    (ack,) = of_type(replies, "MISSION_ACK")
    assert ack.type == result
    text = [m.text for m in of_type(replies, "STATUSTEXT")]
    assert len(text) == 1 and text[0].startswith("Fence"), text
    assert len(b.ap.called("upload_fence")) == 1 and len(b.v.missions.stored[M.MAV_MISSION_TYPE_FENCE]) == 4
    assert b.v.rejections.counts["fence or rally refused"] == 1


def test_a_bow_tie_is_refused() -> None:
    b = Bench(autopilot=FakeFenceAutopilot())
    corners = [(-10, -10), (-10, 10), (10, -10), (10, 10)]
    items = [fence_item(k, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, HOME_LAT_E7 + n * D, HOME_LON_E7 + e * D,
                        4.0) for k, (n, e) in enumerate(corners)]  # fmt: skip
    (ack,) = of_type(upload_items(b, items), "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ERROR and not b.ap.called("upload_fence")


def test_an_autopilot_refusing_the_fence_gets_an_error_ack() -> None:
    b = Bench(autopilot=FakeFenceAutopilot(refuse={"upload_fence": "Geofence refused in flight"}))
    (ack,) = of_type(upload_items(b, square()), "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ERROR and b.v.missions.stored[M.MAV_MISSION_TYPE_FENCE] == []


def test_an_autopilot_without_fences_still_stores_them() -> None:
    b = Bench()
    (ack,) = upload_items(b, square())
    assert ack.type == M.MAV_MISSION_ACCEPTED and b.v.missions.fence.zones == 1


def sys_status(b: Bench):
    return of_type([m for _, m in b.run(1.0)], "SYS_STATUS")[-1]


def test_sys_status_geofence_enabled_by_a_fence_or_a_home_circle_and_unhealthy_on_a_breach() -> None:
    fence_bit = M.MAV_SYS_STATUS_GEOFENCE
    params = FakeParameters(
        [Parameter("GF_ACTION", 2.0, "int32", 0, 5), Parameter("GF_MAX_HOR_DIST", 0.0, maximum=1e4)]
    )
    b = Bench(autopilot=FakeFenceAutopilot(parameters=params))
    s = sys_status(b)
    assert s.onboard_control_sensors_present & fence_bit and not s.onboard_control_sensors_enabled & fence_bit
    assert params.set("GF_MAX_HOR_DIST", 100.0).accepted
    s = sys_status(b)
    assert s.onboard_control_sensors_enabled & fence_bit and s.onboard_control_sensors_health & fence_bit
    b.ap.fence_breached = True
    assert not sys_status(b).onboard_control_sensors_health & fence_bit, "MAVProxy: 'fence breach'"
    b.ap.fence_breached = False
    assert params.set("GF_ACTION", 0.0).accepted
    upload_items(b, square())
    assert not sys_status(b).onboard_control_sensors_enabled & fence_bit, "GF_ACTION 0 enforces nothing"
    assert math.isfinite(sys_status(b).voltage_battery)
