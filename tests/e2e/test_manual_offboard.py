"""Issue 15 with the real MAVSDK (PyPI `mavsdk` 4.x): the Offboard setpoints the built-in stack flies
today through `sitl.control.offboard` — `set_velocity_body` (MAV_FRAME_BODY_NED, rotated by the
heading, with a yaw rate) and `set_acceleration_ned` — checked against truth.

The flights that need the engine wiring of issue 15 (ManualControl in Position/Altitude mode,
Offboard `set_attitude` / `set_attitude_rate`) are in `tests/e2e/pending_manual_offboard.py`, not
collected, to be moved here once the stack flies `SticksInput` / `AttitudeOffboard`.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk_session import connect, first, until
from standalone_helpers import sim_sleep, standalone

from sitl.model.quaternion import yaw_of

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, VelocityBodyYawspeed, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.telemetry import LandedState  # noqa: E402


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
                await until(telemetry.subscribe_health(), lambda h: h.is_armable, 15, "is_armable")
                await action.set_takeoff_altitude(6.0)
                await action.arm()
                await action.takeoff()
                await until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 5.7, 30, "6 m")
                await sim_sleep(vehicle, 2.0)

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
