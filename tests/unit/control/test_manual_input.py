"""`sitl.control.manual_input` against PX4's formulas worked by hand at a few points and at the limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import development as M

from sitl.control import cascade, manual_input
from sitl.control.attitude import body_z
from sitl.control.interface import Sticks
from sitl.control.offboard import Refusal
from sitl.control.parameters import SPECS
from sitl.model.quaternion import to_euler

P = {s.name: s.default for s in SPECS}
TAN35G = math.tan(math.radians(35.0)) * 9.80665


def row() -> np.ndarray:
    r = np.zeros(cascade.S_SIZE)
    r[cascade.S_POSITION : cascade.S_POSITION + 3] = math.nan
    r[cascade.S_YAW] = math.nan
    return r


def test_functions_hpp_expo_deadzone_superexpo() -> None:
    assert manual_input.expo(0.5, 0.6) == pytest.approx(0.4 * 0.5 + 0.6 * 0.125)  # 0.275
    assert manual_input.expo(-2.0, 0.6) == -1.0 and manual_input.expo(0.5, 3.0) == pytest.approx(0.125)
    assert manual_input.deadzone(0.55, 0.1) == pytest.approx(0.5)
    assert manual_input.deadzone(0.1, 0.1) == 0.0 and manual_input.deadzone(-0.05, 0.1) == 0.0
    assert manual_input.deadzone(-1.0, 0.1) == pytest.approx(-1.0)
    assert manual_input.expo_deadzone(0.55, 0.6, 0.1) == pytest.approx(0.275)
    assert manual_input.superexpo(0.5, 0.69, 0.7) == pytest.approx((0.31 * 0.5 + 0.69 * 0.125) * 0.3 / 0.65)
    assert manual_input.superexpo(1.0, 0.69, 0.7) == pytest.approx(1.0)
    assert manual_input.superexpo(-1.0, 0.69, 2.0) == pytest.approx(-1.0)  # g clipped to 0.99


def test_manual_control_message_scaling_and_refusals() -> None:
    s = manual_input.sticks_from_message(M.MAVLink_manual_control_message(1, 500, -250, 1000, -1000, 0b101, 1), 7)
    assert s == Sticks(x=0.5, y=-0.25, z=1.0, r=-1.0, buttons=0b101 | 1 << 16, source=7)
    invalid = manual_input.sticks_from_message(M.MAVLink_manual_control_message(1, 32767, 0, 32767, 32767, 0))
    assert invalid == Sticks(x=0.0, y=0.0, z=0.5, r=0.0)
    for fields, detail in (((1001, 0, 500, 0), "x = 1001"), ((0, 0, -1, 0), "z = -1"), ((0, -1001, 0, 0), "y")):
        out = manual_input.sticks_from_message(M.MAVLink_manual_control_message(1, *fields, 0))
        assert isinstance(out, Refusal) and out.reason == "manual control axis out of range" and detail in out.detail


def test_stick_positions_z_is_down_and_expo() -> None:
    assert manual_input.stick_positions(Sticks(z=1.0)) == (0.0, 0.0, -1.0, 0.0)  # full throttle: up
    assert manual_input.stick_positions(Sticks(z=0.0))[2] == 1.0
    assert manual_input.stick_positions_expo(Sticks(x=0.55, z=0.225), P)[0] == pytest.approx(0.275)
    assert manual_input.stick_positions_expo(Sticks(z=0.225), P)[2] == pytest.approx(0.275)  # 1 − 2·0.225 = 0.55


def test_position_mode_full_stick_is_mpc_vel_manual_in_the_heading_frame() -> None:
    r = row()
    assert manual_input.position_mode(Sticks(x=1.0), np.zeros(3), np.zeros(3), math.pi / 2, r, P) == 0
    assert r[cascade.S_VELOCITY : cascade.S_VELOCITY + 2] == pytest.approx([0.0, 10.0], abs=1e-9)
    assert math.isnan(r[cascade.S_POSITION]) and r[cascade.S_SPEED_XY] == 10.0
    assert r[cascade.S_YAW] == pytest.approx(math.pi / 2) and r[cascade.S_YAW_RATE] == 0.0  # heading locked
    diagonal = row()
    manual_input.position_mode(Sticks(x=1.0, y=1.0), np.zeros(3), np.zeros(3), 0.0, diagonal, P)
    assert math.hypot(*diagonal[cascade.S_VELOCITY : cascade.S_VELOCITY + 2]) == pytest.approx(10.0)


def test_position_mode_centred_brakes_then_locks_like_px4() -> None:
    r = row()
    here = np.array([4.0, 5.0, -10.0])
    manual_input.position_mode(Sticks(), here, np.array([3.0, 0.0, 0.0]), 0.0, r, P)
    assert math.isnan(r[cascade.S_POSITION]) and r[cascade.S_VELOCITY] == 0.0  # braking (above MPC_HOLD_MAX_XY)
    manual_input.position_mode(Sticks(), here, np.array([0.5, 0.0, 0.0]), 0.0, r, P)
    assert r[cascade.S_POSITION : cascade.S_POSITION + 2] == pytest.approx([4.0, 5.0])  # locked
    manual_input.position_mode(Sticks(), here + 1.0, np.array([2.0, 0.0, 0.0]), 0.0, r, P)
    assert r[cascade.S_POSITION : cascade.S_POSITION + 2] == pytest.approx([4.0, 5.0])  # stays locked (a gust)
    manual_input.position_mode(Sticks(y=0.5), here, np.zeros(3), 0.0, r, P)
    assert math.isnan(r[cascade.S_POSITION]) and math.isnan(r[cascade.S_POSITION + 1])  # stick: unlocked


def test_throttle_stick_climb_rates_and_altitude_lock() -> None:
    r = row()
    here = np.array([0.0, 0.0, -10.0])
    manual_input.position_mode(Sticks(z=1.0), here, np.zeros(3), 0.0, r, P)
    assert r[cascade.S_VELOCITY + 2] == pytest.approx(-3.0) and math.isnan(r[cascade.S_POSITION + 2])
    manual_input.position_mode(Sticks(z=0.0), here, np.zeros(3), 0.0, r, P)
    assert r[cascade.S_VELOCITY + 2] == pytest.approx(1.5)
    manual_input.position_mode(Sticks(z=0.5), here, np.array([0.0, 0.0, 1.0]), 0.0, r, P)
    assert math.isnan(r[cascade.S_POSITION + 2])  # still descending at 1 m/s > MPC_HOLD_MAX_Z
    manual_input.position_mode(Sticks(z=0.52), here, np.array([0.0, 0.0, 0.3]), 0.0, r, P)  # inside the deadzone
    assert r[cascade.S_POSITION + 2] == -10.0 and r[cascade.S_VELOCITY + 2] == 0.0


def test_yaw_stick_rate_and_heading_lock() -> None:
    r = row()
    manual_input.position_mode(Sticks(r=1.0), np.zeros(3), np.zeros(3), 0.3, r, P)
    assert math.isnan(r[cascade.S_YAW]) and r[cascade.S_YAW_RATE] == pytest.approx(math.radians(150.0))
    manual_input.position_mode(Sticks(r=0.05), np.zeros(3), np.zeros(3), 0.7, r, P)
    assert r[cascade.S_YAW] == pytest.approx(0.7) and r[cascade.S_YAW_RATE] == 0.0


def test_altitude_mode_tilt_is_an_acceleration() -> None:
    r = row()
    flags = manual_input.altitude_mode(Sticks(x=0.5), np.zeros(3), np.zeros(3), 0.0, r, P)
    assert flags == cascade.FLAG_ACC_XY
    assert r[cascade.S_ACCEL] == pytest.approx(0.5 * TAN35G) and r[cascade.S_ACCEL + 1] == pytest.approx(0.0)
    assert math.isnan(r[cascade.S_VELOCITY]) and math.isnan(r[cascade.S_POSITION])
    manual_input.altitude_mode(Sticks(x=1.0, y=1.0), np.zeros(3), np.zeros(3), 0.0, r, P)
    assert math.hypot(r[cascade.S_ACCEL], r[cascade.S_ACCEL + 1]) == pytest.approx(TAN35G)  # stick norm ≤ 1


def test_throttle_curve_px4() -> None:
    p = dict(P, MPC_THR_HOVER=0.6)
    assert manual_input.throttle_curve(0.25, False, p) == pytest.approx(0.08 + 0.52 * 0.5)
    assert manual_input.throttle_curve(0.5, False, p) == pytest.approx(0.6)
    assert manual_input.throttle_curve(0.75, False, p) == pytest.approx(0.8)
    assert manual_input.throttle_curve(0.0, True, p) == 0.0 and manual_input.throttle_curve(0.0, False, p) == 0.08
    linear = dict(p, MPC_THR_CURVE=1.0)
    assert manual_input.throttle_curve(0.5, False, linear) == pytest.approx(0.08 + 0.5 * 0.92)


def test_stabilized_attitude_tilt_and_integrated_heading() -> None:
    roll, pitch, yaw = to_euler(*manual_input.stabilized_attitude(Sticks(x=1.0), 0.4, P))
    assert (roll, pitch, yaw) == pytest.approx((0.0, -math.radians(35.0), 0.4), abs=1e-9)  # forward: nose down
    roll, pitch, _ = to_euler(*manual_input.stabilized_attitude(Sticks(y=1.0), 0.0, P))
    assert roll == pytest.approx(math.radians(35.0)) and pitch == pytest.approx(0.0, abs=1e-12)
    _, _, down = body_z(*manual_input.stabilized_attitude(Sticks(x=1.0, y=1.0), 0.0, P))
    assert math.acos(down) == pytest.approx(math.radians(35.0))  # the tilt is limited as a vector
    r = row()
    assert manual_input.stabilized_mode(Sticks(r=1.0, z=0.5), 0.2, False, 0.1, r, P) == cascade.FLAG_ATTITUDE
    assert r[cascade.S_YAW] == pytest.approx(0.2 + math.radians(150.0) * 0.1)
    assert r[cascade.S_THRUST] == pytest.approx(P["MPC_THR_HOVER"])
    manual_input.stabilized_mode(Sticks(r=1.0, z=0.5), 0.2, False, 0.1, r, P)
    assert r[cascade.S_YAW] == pytest.approx(0.2 + math.radians(150.0) * 0.2)  # integrates, not reset
    manual_input.stabilized_mode(Sticks(z=0.0), -1.0, True, 0.1, r, P)
    assert r[cascade.S_YAW] == pytest.approx(-1.0) and r[cascade.S_THRUST] == 0.0  # landed: reset, no minimum


def test_acro_rates_superexpo_and_raw_throttle() -> None:
    r = row()
    assert manual_input.acro_mode(Sticks(x=1.0, y=1.0, r=-1.0, z=0.3), r, P) == cascade.FLAG_RATES
    assert r[cascade.S_BODY_RATE : cascade.S_BODY_RATE + 3] == pytest.approx(
        [math.radians(720.0), -math.radians(720.0), -math.radians(540.0)]
    )
    assert r[cascade.S_THRUST] == pytest.approx(0.3)
    half = manual_input.acro_rates(Sticks(y=0.5), P)[0]
    assert half == pytest.approx((0.31 * 0.5 + 0.69 * 0.125) * 0.3 / 0.65 * math.radians(720.0))


def test_arm_gesture_held_for_com_rc_arm_hyst() -> None:
    g = manual_input.ArmGesture()
    arm = Sticks(z=0.0, r=1.0)
    assert g.update(arm, 0, P) == manual_input.NO_GESTURE
    assert g.update(arm, 999_999, P) == manual_input.NO_GESTURE
    assert g.update(arm, 1_000_000, P) == manual_input.ARM
    assert g.update(arm, 2_000_000, P) == manual_input.NO_GESTURE  # once per gesture
    assert g.update(Sticks(z=0.0, r=1.0, x=0.3), 2_100_000, P) == manual_input.NO_GESTURE  # right stick moved
    disarm = Sticks(z=0.0, r=-1.0)
    assert g.update(disarm, 3_000_000, P) == manual_input.NO_GESTURE
    assert g.update(disarm, 4_000_000, P) == manual_input.DISARM
    off = manual_input.ArmGesture()
    assert all(off.update(arm, t, dict(P, MAN_ARM_GESTURE=0.0)) == 0 for t in (0, 2_000_000))
    assert manual_input.ArmGesture().update(Sticks(z=0.2, r=1.0), 0, P) == 0  # throttle not low enough


def test_gesture_refusals_as_commander() -> None:
    assert manual_input.gesture_refusal(manual_input.ARM, "hold", True) is not None
    assert manual_input.gesture_refusal(manual_input.ARM, "position", True) is None
    assert manual_input.gesture_refusal(manual_input.DISARM, "position", False) == "Disarming denied: not landed"
    assert manual_input.gesture_refusal(manual_input.DISARM, "acro", False) is None


def test_stick_loss_timeout_action_and_exceptions() -> None:
    assert not manual_input.sticks_lost(None, 10_000_000, P)  # never in use: no failsafe
    assert not manual_input.sticks_lost(0, 500_000, P) and manual_input.sticks_lost(0, 500_001, P)
    assert manual_input.stick_loss_action("position", P) == manual_input.RCL_RTL
    assert manual_input.stick_loss_action("mission", dict(P, COM_RCL_EXCEPT=1.0)) == manual_input.RCL_NONE
    assert manual_input.stick_loss_action("offboard", dict(P, COM_RCL_EXCEPT=3.0)) == manual_input.RCL_RTL
    assert manual_input.stick_loss_action("altitude", dict(P, NAV_RCL_ACT=3.0)) == manual_input.RCL_LAND
    assert manual_input.stick_loss_action("altitude", dict(P, NAV_RCL_ACT=4.0)) == manual_input.RCL_NONE


def test_stick_source_first_kept_until_lost_and_com_rc_in_mode() -> None:
    sel = manual_input.StickSelector()
    assert sel.accept(255, 0, P) and not sel.accept(254, 100_000, P) and sel.accept(255, 200_000, P)
    assert sel.accept(254, 800_000, P) and sel.source == 254  # 255 lost for > COM_RC_LOSS_T
    for mode, text in ((0.0, "RC only"), (4.0, "disabled")):
        p = dict(P, COM_RC_IN_MODE=mode)
        assert not manual_input.StickSelector().accept(255, 0, p)
        assert text in (manual_input.in_mode_refusal(p) or "")
    assert manual_input.in_mode_refusal(P) is None


def test_manual_parameters_are_one_appended_block_with_px4_defaults() -> None:
    names = [s.name for s in SPECS]
    start = names.index("MPC_MAN_TILT_MAX")
    end = names.index("COM_OBL_RC_ACT")
    assert names[start - 1] == "EKF2_GPS_P_NOISE" and end - start == 24  # one block, after the earlier ones
    assert names[end + 1 :] == ["MIS_YAWMODE", "GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST", "GF_PREDICT",
                                "GF_SOURCE", "RTL_TYPE"]  # only later blocks after it  # fmt: skip
    assert (P["MPC_MAN_TILT_MAX"], P["MPC_MAN_Y_MAX"], P["MPC_VEL_MANUAL"], P["MPC_HOLD_DZ"]) == (35, 150, 10, 0.1)
    assert (P["MC_ACRO_R_MAX"], P["MC_ACRO_Y_MAX"], P["MC_ACRO_EXPO"], P["MC_ACRO_SUPEXPO"]) == (720, 540, 0.69, 0.7)
    assert (P["MPC_MANTHR_MIN"], P["COM_RC_LOSS_T"], P["NAV_RCL_ACT"], P["COM_RC_ARM_HYST"]) == (0.08, 0.5, 2, 1000)
    assert P["COM_RC_IN_MODE"] == 3 and P["MAN_ARM_GESTURE"] == 1
