"""The link's MANUAL_CONTROL / SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* handlers: decoded by
`sitl.control.manual_input` / `offboard`, handed to the optional autopilot methods when it has them,
every bad message a counted rejection; the manual modes in both identities."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gcs_bench import Bench, of_type
from pymavlink.dialects.v20 import development as mavlink

from sitl.control.interface import Mode, Sticks
from sitl.link.gcs.identity import ModeCodec, available_modes

M = mavlink
NAN = math.nan
ATTITUDE = 0b111  # MAVSDK set_attitude
RATES = 0b1000_0000  # MAVSDK set_attitude_rate


def attitude(mask: int, q=(1.0, 0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), thrust: float = 0.5, target: int = 1):
    return M.MAVLink_set_attitude_target_message(0, target, 1, mask, list(q), *rates, thrust)


def test_manual_control_reaches_an_autopilot_that_flies_sticks() -> None:
    b = Bench(sticks=True)
    b.t = 1_000
    b.send(M.MAVLink_manual_control_message(1, 250, -500, 750, 1000, 3))
    assert b.ap.sticks == [(Sticks(x=0.25, y=-0.5, z=0.75, r=1.0, buttons=3, source=255), 1_000)]  # type: ignore[attr-defined]
    assert not b.v.rejections.counts


def test_manual_control_refusals_are_counted() -> None:
    b = Bench(sticks=True)
    b.send(M.MAVLink_manual_control_message(1, 2000, 0, 500, 0, 0))
    b.send(M.MAVLink_manual_control_message(1, 0, 0, -300, 0, 0))
    b.send(M.MAVLink_manual_control_message(2, 0, 0, 500, 0, 0))  # another vehicle's sticks
    c = b.v.rejections.counts
    assert c["manual control axis out of range"] == 2 and b.ap.sticks == []  # type: ignore[attr-defined]
    assert b.v.ignored.counts["MANUAL_CONTROL for another system"] == 1
    b.ap.refuse["manual_control"] = "COM_RC_IN_MODE 0: RC only, MAVLink sticks ignored"
    b.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert c["manual control refused"] == 1


def test_manual_control_without_the_method_is_counted_unsupported() -> None:
    b = Bench()
    b.send(M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0))
    assert b.v.rejections.counts["MANUAL_CONTROL unsupported by the autopilot"] == 1


def test_attitude_targets_reach_set_attitude_setpoint() -> None:
    b = Bench(sticks=True)
    q = (math.cos(0.1), 0.0, math.sin(0.1), 0.0)
    b.send(attitude(ATTITUDE, q, thrust=0.62))
    sp, _ = b.ap.attitudes[-1]  # type: ignore[attr-defined]
    assert np.allclose(sp.attitude, q) and sp.thrust == pytest.approx(0.62) and sp.yaw_rate is None
    b.send(attitude(RATES, (0, 0, 0, 0), (0.1, 0.2, -0.3), 0.4))
    sp, _ = b.ap.attitudes[-1]  # type: ignore[attr-defined]
    assert np.allclose(sp.body_rate, [0.1, 0.2, -0.3]) and sp.attitude is None
    assert b.ap.setpoints == []  # never through set_offboard_setpoint


def test_attitude_target_body_rate_feed_forward_in_ardupilot_style() -> None:
    b = Bench("ardupilot", sticks=True)
    b.send(attitude(0, (1, 0, 0, 0), (0.1, 0.2, 0.3), 0.5))
    sp, _ = b.ap.attitudes[-1]  # type: ignore[attr-defined]
    assert np.allclose(sp.body_rate, [0.1, 0.2, 0.3]) and sp.yaw_rate is None


@pytest.mark.parametrize(
    "msg,reason",
    [
        (attitude(ATTITUDE, (NAN, 0, 0, 0)), "attitude target quaternion invalid"),
        (attitude(ATTITUDE, thrust=1.5), "attitude target thrust outside 0…1"),
        (attitude(RATES, rates=(NAN, 0, 0)), "attitude target rate not finite"),
        (attitude(0xFF & ~0b10_0000), "attitude target with nothing to control"),
    ],
)
def test_attitude_target_refusals_are_counted(msg, reason: str) -> None:
    b = Bench(sticks=True)
    b.send(msg)
    assert b.v.rejections.counts[reason] == 1 and b.ap.attitudes == []  # type: ignore[attr-defined]


def test_attitude_target_for_another_system_is_ignored_and_refused_outcome_counted() -> None:
    b = Bench(sticks=True)
    b.send(attitude(ATTITUDE, target=7))
    assert b.ap.attitudes == [] and b.v.ignored.counts["for another system or component"] == 1  # type: ignore[attr-defined]
    b.ap.refuse["set_attitude_setpoint"] = "Attitude setpoint refused: not in offboard"
    b.send(attitude(ATTITUDE))
    assert b.v.rejections.counts["setpoint refused"] == 1


def test_attitude_target_without_the_method_is_counted_unsupported() -> None:
    b = Bench()
    b.send(attitude(ATTITUDE))
    assert b.v.rejections.counts["SET_ATTITUDE_TARGET unsupported by the autopilot"] == 1


def test_position_target_refusals_from_the_decoder_are_counted() -> None:
    b = Bench()
    b.tick()
    force = M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b1000111111, 0, 0, 0, 0, 0, 0, 0, 0, -3, 0, 0
    )  # fmt: skip
    inf = M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0, math.inf, 0, 0, 0, 0, 0, 0, 0
    )  # fmt: skip
    b.send(force)
    b.send(inf)
    c = b.v.rejections.counts
    assert c["force setpoint unsupported"] == 1 and c["setpoint value infinite"] == 1 and b.ap.setpoints == []


@pytest.mark.parametrize("style", ["px4", "ardupilot"])
def test_manual_modes_denied_unless_the_autopilot_flies_sticks(style: str) -> None:
    plain, manual = Bench(style), Bench(style, sticks=True)
    for mode in (Mode.ALTITUDE, Mode.STABILIZED, Mode.ACRO):
        outcome = plain.v.request_mode(mode)
        assert not outcome.accepted and "not supported" in outcome.reason
        assert manual.v.request_mode(mode).accepted
    assert plain.ap.called("set_mode") == []
    names = [m.name for m in manual.v.codec.available()]
    assert ("Altitude" in names) == (style == "px4") and ("ALT_HOLD" in names) == (style == "ardupilot")
    assert len(plain.v.codec.available()) + 3 == len(names)


def test_px4_and_ardupilot_mode_numbers_of_the_manual_modes() -> None:
    px4, copter = ModeCodec("px4", manual=True), ModeCodec("ardupilot", manual=True)
    assert [px4.custom_mode(m) >> 16 for m in (Mode.ALTITUDE, Mode.STABILIZED, Mode.ACRO)] == [2, 7, 5]
    assert [copter.custom_mode(m) for m in (Mode.ALTITUDE, Mode.STABILIZED, Mode.ACRO)] == [2, 0, 1]
    assert px4.decode_custom(7 << 16) == Mode.STABILIZED and copter.decode_custom(1) == Mode.ACRO
    assert px4.from_standard(M.MAV_STANDARD_MODE_ALTITUDE_HOLD) == Mode.ALTITUDE
    acro = px4.base_mode(Mode.ACRO, False)
    assert acro & M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED and not acro & M.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert px4.base_mode(Mode.ALTITUDE, True) & M.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert len(available_modes(px4)) == len(px4.available()) == 10


def test_set_mode_message_to_a_manual_mode_answers_denied_with_a_reason() -> None:
    b = Bench()
    replies = b.send(M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2 << 16))  # ALTCTL
    (ack,) = of_type(replies, "COMMAND_ACK")
    assert ack.result == M.MAV_RESULT_DENIED
    assert any("Altitude mode not supported" in m.text for m in of_type(replies, "STATUSTEXT"))
