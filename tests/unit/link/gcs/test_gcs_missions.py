"""Missions: upload with MISSION_REQUEST_INT (a lost item re-requested, a silent client given up
on), download INT and legacy, clear, fence/rally, MISSION_CURRENT with mission_state, reached."""

from __future__ import annotations

import pytest
from gcs_bench import (
    HOME,
    HOME_LAT_E7,
    HOME_LON_E7,
    Bench,
    fence_item,
    mission_item,
    of_type,
    upload_items,
    upload_mission,
)
from pymavlink.dialects.v20 import development as mavlink

from sitl.control.interface import Event, MissionState

M = mavlink
LAT, LON = HOME_LAT_E7, HOME_LON_E7


def test_upload_requests_each_item_with_request_int_and_hands_the_mission_over() -> None:
    b = Bench()
    (ack,) = upload_mission(b, 4)
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == 0
    ((items,),) = b.ap.called("upload_mission")
    assert [i.seq for i in items] == [0, 1, 2, 3]
    assert items[1].x == pytest.approx(HOME.latitude_deg + 1e-4) and items[1].y == pytest.approx(HOME.longitude_deg)
    assert items[1].z == 10.0 and items[1].frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def test_a_lost_item_is_re_requested_on_timeout() -> None:
    b = Bench(mission_timeout_us=300_000)
    b.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    b.send(mission_item(0))  # → request for 1, which we "lose"
    requests = [m for _, m in b.run(0.4) if m.get_type() == "MISSION_REQUEST_INT"]
    assert [r.seq for r in requests] == [1], "one re-request after the timeout"
    (ack,) = b.send(mission_item(1))
    assert ack.type == M.MAV_MISSION_ACCEPTED and len(b.ap.called("upload_mission")) == 1


def test_a_silent_client_is_given_up_on_with_an_error_ack() -> None:
    b = Bench(mission_timeout_us=200_000, mission_retries=3)
    b.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    out = [m for _, m in b.run(2.0)]
    assert len(of_type(out, "MISSION_REQUEST_INT")) == 3
    (ack,) = of_type(out, "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_OPERATION_CANCELLED
    assert not b.ap.called("upload_mission") and b.v.rejections.counts["mission upload timed out"] == 1


def test_out_of_sequence_item_re_requests_the_expected_one() -> None:
    b = Bench()
    b.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    (req,) = b.send(mission_item(2))
    assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == 0


def test_invalid_item_ends_the_upload_with_a_specific_ack() -> None:
    b = Bench()
    b.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    replies = b.send(mission_item(0, lat=95 * 10**7))
    (ack,) = of_type(replies, "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X and of_type(replies, "STATUSTEXT")
    assert not b.ap.called("upload_mission") and b.v.rejections.counts["invalid mission item"] == 1


def test_refused_mission_acks_error_with_reason() -> None:
    b = Bench()
    b.ap.refuse["upload_mission"] = "Mission rejected: too far from home"
    replies = upload_mission(b, 1)
    (ack,) = of_type(replies, "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ERROR
    assert of_type(replies, "STATUSTEXT")[0].text == "Mission rejected: too far from home"


def test_legacy_mission_item_taken_as_is() -> None:
    b = Bench()
    b.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
    item = M.MAVLink_mission_item_message(1, 1, 0, 3, 16, 0, 1, 0, 2, 0, 0, 47.4, 8.5, 10.0, 0)
    (ack,) = b.send(item)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    ((items,),) = b.ap.called("upload_mission")
    assert items[0].x == pytest.approx(47.4) and items[0].y == pytest.approx(8.5)


def test_download_int_and_legacy_without_a_final_ack() -> None:
    b = Bench()
    upload_mission(b, 3)
    (count,) = b.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert count.get_type() == "MISSION_COUNT" and count.count == 3 and count.target_system == 255
    for seq in range(3):
        (it,) = b.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
        assert it.get_type() == "MISSION_ITEM_INT" and it.seq == seq and it.x == LAT + 1000 * seq and it.y == LON
    (it,) = b.send(M.MAVLink_mission_request_message(1, 1, 1, 0))
    assert it.get_type() == "MISSION_ITEM" and it.x == pytest.approx((LAT + 1000) * 1e-7)
    (bad,) = b.send(M.MAVLink_mission_request_int_message(1, 1, 7, 0))
    assert bad.get_type() == "MISSION_ACK" and bad.type == M.MAV_MISSION_INVALID_SEQUENCE
    # no MISSION_ACK from the client (MAVProxy): nothing is pending, a new upload works
    assert not b.v.missions.uploading
    assert upload_mission(b, 1)[0].type == M.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("mission_type", [M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_stored_here_and_empty_by_default(mission_type: int) -> None:
    b = Bench()
    (count,) = b.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert count.count == 0 and count.mission_type == mission_type
    fence = mission_type == M.MAV_MISSION_TYPE_FENCE
    command = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if fence else M.MAV_CMD_NAV_RALLY_POINT
    items = [fence_item(seq, command, LAT + 1000 * seq, LON, 50.0, frame=6, z=10.0, mission_type=mission_type)
             for seq in range(2)]  # fmt: skip
    (ack,) = upload_items(b, items)
    assert ack.type == M.MAV_MISSION_ACCEPTED and ack.mission_type == mission_type
    assert not b.ap.called("upload_mission"), "fence/rally do not replace the mission"
    (count,) = b.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert count.count == 2
    (ack,) = b.send(M.MAVLink_mission_clear_all_message(1, 1, mission_type))
    assert ack.type == M.MAV_MISSION_ACCEPTED
    (count,) = b.send(M.MAVLink_mission_request_list_message(1, 1, mission_type))
    assert count.count == 0


def test_clear_all_and_unsupported_type() -> None:
    b = Bench()
    upload_mission(b, 2)
    (ack,) = b.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert ack.type == M.MAV_MISSION_ACCEPTED and b.ap.called("clear_mission") and b.ap.mission == []
    (ack,) = b.send(M.MAVLink_mission_request_list_message(1, 1, 7))
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_UNSUPPORTED


def test_count_zero_clears() -> None:
    b = Bench()
    (ack,) = b.send(M.MAVLink_mission_count_message(1, 1, 0, 0))
    assert ack.type == M.MAV_MISSION_ACCEPTED and b.ap.called("clear_mission")


def test_mission_current_streams_with_total_and_state_and_set_current_answers() -> None:
    b = Bench()
    cur = [m for _, m in b.run(1.0) if m.get_type() == "MISSION_CURRENT"]
    assert len(cur) == 1 and cur[0].total == 65535 and cur[0].mission_state == MissionState.NO_MISSION
    upload_mission(b, 3)
    b.ap.mission_state = MissionState.COMPLETE
    cur = [m for _, m in b.run(1.0) if m.get_type() == "MISSION_CURRENT"]
    assert cur and cur[-1].total == 3 and cur[-1].mission_state == M.MISSION_STATE_COMPLETE
    (mc,) = b.send(M.MAVLink_mission_set_current_message(1, 1, 2))
    assert mc.get_type() == "MISSION_CURRENT" and mc.seq == 2 and b.ap.called("set_mission_current") == [(2,)]


def test_item_reached_events_go_to_every_link_and_current_changes_are_pushed() -> None:
    b = Bench()
    b.v.add_link(5)
    b.tick()
    b.ap.events.append(Event(b.t, "mission_item_reached", "Reached waypoint 1", seq=1))
    b.ap.mission_current = 2
    out = b.tick()
    reached = [(link, m.seq) for link, m in out if m.get_type() == "MISSION_ITEM_REACHED"]
    assert sorted(reached) == [(0, 1), (5, 1)]
    assert sorted(link for link, m in out if m.get_type() == "MISSION_CURRENT" and m.seq == 2) == [0, 5]


def test_guided_waypoint_from_mavproxy_is_a_goto() -> None:
    """MAVProxy `guided LAT LON ALT`: a MISSION_ITEM_INT with current = 2 outside an upload."""
    b = Bench("ardupilot")
    item = M.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 2, 1, 0, 0, 0, 0, LAT + 10000, LON, 15.0, 0)
    (ack,) = b.send(item)
    assert ack.get_type() == "MISSION_ACK" and ack.type == M.MAV_MISSION_ACCEPTED
    ((pos, _, _),) = b.ap.called("goto")
    assert pos[0] == pytest.approx(111.2, abs=0.5) and pos[2] == pytest.approx(-15.0)


def test_mission_frame_items_may_leave_params_unused_as_nan() -> None:
    """MAVSDK adds a DO_CHANGE_SPEED after each waypoint: frame MISSION, x/y 0, z NaN."""
    b = Bench()
    b.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    b.send(mission_item(0))
    speed = M.MAVLink_mission_item_int_message(
        1, 1, 1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 4.0, -1, 0, 0, 0, float("nan"), 0
    )
    (ack,) = b.send(speed)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    ((items,),) = b.ap.called("upload_mission")
    assert items[1].command == M.MAV_CMD_DO_CHANGE_SPEED and items[1].param2 == 4.0
    b.send(M.MAVLink_mission_count_message(1, 1, 1, 0))
    (ack,) = of_type(b.send(_nan_alt_item()), "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_INVALID_PARAM7, "a waypoint needs its altitude"


def _nan_alt_item():
    return M.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, LAT, LON, float("nan"), 0)
