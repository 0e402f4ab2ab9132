"""Issue 15 with the real MAVSDK (PyPI `mavsdk` 4.x), checked against truth: Offboard
`set_velocity_body` (MAV_FRAME_BODY_NED, rotated by the heading, with a yaw rate),
`set_acceleration_ned`, `set_attitude` and `set_attitude_rate` (SET_ATTITUDE_TARGET: the cascade's
attitude and rate rows); ManualControl (MANUAL_CONTROL sticks) in Position and Altitude modes.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import AccelerationNed, Attitude, AttitudeRate, VelocityBodyYawspeed, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, LandedState
from mavsdk_session import connect, first, take_off, until
from standalone_helpers import horizontal_distance, sim_sleep, standalone, truth_ned

from sitl.model.quaternion import to_euler, yaw_of


def _velocity(vehicle) -> np.ndarray:
    return np.array(vehicle.vehicles[0].world.state.velocity[0], dtype=float)


def _yaw(vehicle) -> float:
    return float(yaw_of(*(float(c) for c in vehicle.vehicles[0].world.state.attitude[0])))


def test_mavsdk_offboard_velocity_body_then_acceleration_ned() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):

        async def fly() -> None:
            m, system = await connect(port)
            try:
                telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
                await take_off(system, vehicle, 6.0)

                await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
                await offboard.start()
                start = _yaw(vehicle)
                await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0))  # yaw right 30°/s
                await sim_sleep(vehicle, 3.0)
                turned = math.degrees(math.remainder(_yaw(vehicle) - start, 2 * math.pi))
                assert turned == pytest.approx(90.0, abs=25.0)

                await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
                await sim_sleep(vehicle, 1.0)
                heading = _yaw(vehicle)  # ≈ east now: "forward" is not north
                await offboard.set_velocity_body(VelocityBodyYawspeed(2.0, 0.0, 0.0, 0.0))
                await sim_sleep(vehicle, 4.0)
                v = _velocity(vehicle)
                along = v[0] * math.cos(heading) + v[1] * math.sin(heading)
                across = -v[0] * math.sin(heading) + v[1] * math.cos(heading)
                assert along == pytest.approx(2.0, abs=0.4) and abs(across) < 0.4 and abs(v[2]) < 0.4, v

                await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, math.degrees(_yaw(vehicle))))
                await sim_sleep(vehicle, 3.0)
                before = _velocity(vehicle)
                await offboard.set_acceleration_ned(AccelerationNed(0.8, 0.0, 0.0))  # no velocity feedback
                await sim_sleep(vehicle, 2.0)
                gained = _velocity(vehicle) - before
                assert 0.8 < gained[0] < 2.4 and abs(gained[1]) < 0.5, gained

                await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
                await sim_sleep(vehicle, 3.0)
                await offboard.stop()
                await action.land()
                await until(telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
                await until(telemetry.subscribe_armed(), lambda a: not a, 30, "disarmed")
                assert await first(telemetry.subscribe_armed()) is False
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 300))
        assert vehicle.vehicles[0].services.rejections.counts["setpoint refused"] == 0


def _euler_deg(vehicle) -> np.ndarray:
    q = [float(c) for c in vehicle.vehicles[0].world.state.attitude[0]]
    return np.degrees(np.array(to_euler(*q)))


class _Sticks:
    """MANUAL_CONTROL as a ground station sends it (x, y, z 0…1 MAVSDK's throttle, r): the current
    sticks every 20 ms of wall time from a background task, so the stream has no gap while the test
    switches modes or waits on telemetry (COM_RC_LOSS_T is 0.5 s of sim time: 125 ms at 4×)."""

    def __init__(self, manual: ManualControlAsync, sticks: tuple[float, float, float, float]) -> None:
        self.manual, self.sticks = manual, sticks
        self.task = asyncio.ensure_future(self._run())

    async def _run(self) -> None:
        while True:
            await self.manual.set_manual_control_input(*self.sticks)
            await asyncio.sleep(0.02)

    async def hold(self, sticks: tuple[float, float, float, float], seconds: float, vehicle) -> None:
        """These sticks for `seconds` of sim time."""
        self.sticks = sticks
        await sim_sleep(vehicle, seconds)

    def stop(self) -> None:
        self.task.cancel()


async def _airborne(vehicle, port, altitude: float = 8.0):
    m, system = await connect(port)
    await take_off(system, vehicle, altitude)
    return m, system


def test_mavsdk_manual_control_position_hold_move_yaw_land() -> None:
    """PX4 Position mode from scripted sticks: centred holds, forward moves at ≈ stick·MPC_VEL_MANUAL,
    yaw stick turns at MPC_MAN_Y_MAX, centred again brakes and holds, throttle low lands."""
    with standalone(("iris",), speed=4.0) as (vehicle, port):

        async def fly() -> None:
            m, system = await _airborne(vehicle, port)
            try:
                manual, telemetry, action = ManualControlAsync(system), TelemetryAsync(system), ActionAsync(system)
                sticks = _Sticks(manual, (0.0, 0.0, 0.5, 0.0))  # flowing before the switch, and throughout
                try:
                    await sim_sleep(vehicle, 1.0)
                    await manual.start_position_control()
                    await until(telemetry.subscribe_flight_mode(), lambda f: f == FlightMode.POSCTL, 10, "POSCTL")
                    here = truth_ned(vehicle)
                    await sticks.hold((0.0, 0.0, 0.5, 0.0), 5.0, vehicle)
                    assert np.linalg.norm(truth_ned(vehicle) - here) < 0.5  # hold
                    await sticks.hold((0.5, 0.0, 0.5, 0.0), 5.0, vehicle)  # half forward: ≈ 2.5 m/s
                    moved = truth_ned(vehicle) - here
                    assert moved[0] > 8.0 and abs(moved[2]) < 1.0
                    start_yaw = _euler_deg(vehicle)[2]
                    await sticks.hold((0.0, 0.0, 0.5, 1.0), 1.0, vehicle)  # full right yaw: 150°/s
                    assert abs(_euler_deg(vehicle)[2] - start_yaw) > 60.0
                    await sticks.hold((0.0, 0.0, 0.5, 0.0), 4.0, vehicle)  # brake, then lock
                    stop = truth_ned(vehicle)
                    await sticks.hold((0.0, 0.0, 0.5, 0.0), 3.0, vehicle)
                    assert horizontal_distance(truth_ned(vehicle), stop) < 0.5
                    sticks.sticks = (0.0, 0.0, 0.0, 0.0)  # throttle low: descend 1.5 m/s, land
                    await until(telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
                    await action.disarm()
                finally:
                    sticks.stop()
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 300))


def test_mavsdk_manual_control_altitude_mode_holds_altitude_and_tilts() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):

        async def fly() -> None:
            m, system = await _airborne(vehicle, port)
            try:
                manual, telemetry = ManualControlAsync(system), TelemetryAsync(system)
                sticks = _Sticks(manual, (0.0, 0.0, 0.5, 0.0))
                try:
                    await sim_sleep(vehicle, 1.0)
                    await manual.start_altitude_control()
                    await until(telemetry.subscribe_flight_mode(), lambda f: f == FlightMode.ALTCTL, 10, "ALTCTL")
                    z0 = truth_ned(vehicle)[2]
                    await sticks.hold((0.3, 0.0, 0.5, 0.0), 3.0, vehicle)  # forward stick: nose down, speeds up
                    assert _euler_deg(vehicle)[1] < -3.0 and abs(truth_ned(vehicle)[2] - z0) < 0.6
                    await sticks.hold((0.0, 0.0, 1.0, 0.0), 2.0, vehicle)  # full throttle: 3 m/s up
                    assert truth_ned(vehicle)[2] < z0 - 3.0
                finally:
                    sticks.stop()
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 300))


def test_mavsdk_offboard_set_attitude_and_set_attitude_rate() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):

        async def fly() -> None:
            m, system = await _airborne(vehicle, port, 15.0)
            try:
                offboard = OffboardAsync(system)
                hover = vehicle.vehicles[0].stack.parameters.get("MPC_THR_HOVER").value
                await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
                await offboard.start()
                await offboard.set_attitude(Attitude(10.0, -5.0, 30.0, hover))
                await sim_sleep(vehicle, 2.0)
                roll, pitch, yaw = _euler_deg(vehicle)
                assert (roll, pitch) == pytest.approx((10.0, -5.0), abs=1.5) and yaw == pytest.approx(30.0, abs=4.0)
                await offboard.set_attitude(Attitude(0.0, 0.0, 30.0, hover))
                await sim_sleep(vehicle, 1.0)
                await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 45.0, hover))  # yaw at 45°/s
                await sim_sleep(vehicle, 1.0)
                rate = np.degrees(np.array(vehicle.vehicles[0].world.state.body_rate[0], dtype=float))
                assert rate[2] == pytest.approx(45.0, abs=5.0) and abs(rate[0]) < 5.0
                await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
                await sim_sleep(vehicle, 1.0)
                await offboard.stop()
                assert math.isfinite(truth_ned(vehicle)[2])
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 300))
