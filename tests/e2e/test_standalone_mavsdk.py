"""The standalone vehicle flown by the real MAVSDK (PyPI `mavsdk` 4.x), checked against truth.

Connects, reads position / attitude / health / landed state / battery, sets and reads back
parameters, arms, takes off to 10 m, uploads and flies a 4-waypoint mission, returns to launch
and lands — the sequence a MAVSDK user writes first. The vehicle runs at 4× real time (its
timeouts and heartbeats scale with it); MAVSDK's own timeouts stay in wall time.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from mavsdk_session import connect as _connect
from mavsdk_session import first as _first
from mavsdk_session import take_off
from mavsdk_session import until as _until
from mavsdk_session import wait_truth as _wait_truth
from standalone_helpers import altitude, horizontal_distance, sim_sleep, standalone, truth_ned

from sitl.env.geodesy import ned_to_geodetic

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.telemetry import LandedState  # noqa: E402

SQUARE_NED = [(15.0, 0.0), (15.0, 15.0), (0.0, 15.0), (0.0, 0.0)]
ACCEPTANCE_M = 2.0
TAKEOFF_M = 10.0


def test_mavsdk_flies_takeoff_mission_rtl_land() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):
        track: list[np.ndarray] = []
        vehicle.observers.append(lambda v: track.append(truth_ned(v)) if v.time_us % 40000 == 0 else None)
        home = vehicle.environment.home

        async def fly() -> None:
            m, system = await _connect(port)
            try:
                telemetry, action = TelemetryAsync(system), ActionAsync(system)
                mission, param = MissionAsync(system), ParamAsync(system)

                position = await _first(telemetry.subscribe_position())
                assert abs(position.latitude_deg - home.latitude_deg) < 1e-5
                assert abs(position.longitude_deg - home.longitude_deg) < 1e-5
                assert abs(position.relative_altitude_m) < 0.5
                euler = await _first(telemetry.subscribe_attitude_euler())
                assert abs(euler.roll_deg) < 2 and abs(euler.pitch_deg) < 2
                battery = await _first(telemetry.subscribe_battery())
                assert battery.voltage_v > 10 and 0.9 < battery.remaining_percent <= 100.0
                assert await _first(telemetry.subscribe_landed_state()) == LandedState.ON_GROUND
                health = await _until(
                    telemetry.subscribe_health(), lambda h: h.is_armable, 15, "health: is_armable"
                )
                assert health.is_global_position_ok and health.is_home_position_ok

                # parameters: a float round trip, and one that changes what the vehicle does
                await param.set_param_float("MPC_XY_CRUISE", 4.0)
                assert math.isclose(await param.get_param_float("MPC_XY_CRUISE"), 4.0, rel_tol=1e-6)
                await action.set_takeoff_altitude(TAKEOFF_M)
                assert math.isclose(await action.get_takeoff_altitude(), TAKEOFF_M, rel_tol=1e-6)
                await action.set_return_to_launch_altitude(TAKEOFF_M)

                await action.arm()
                await _until(telemetry.subscribe_armed(), bool, 5, "armed")
                await action.takeoff()
                await _until(telemetry.subscribe_in_air(), bool, 15, "in air")
                await sim_sleep(vehicle, 12.0 + 4.0 * 4.0)  # climb and settle: sim seconds, whatever the machine
                assert abs(altitude(vehicle) - TAKEOFF_M) < 0.5, f"truth altitude {altitude(vehicle):.2f} m"

                items = []
                for north, east in SQUARE_NED:
                    lat, lon, _ = ned_to_geodetic(np.array([north, east, -TAKEOFF_M]), home)
                    items.append(
                        MissionItem(
                            latitude_deg=float(lat),
                            longitude_deg=float(lon),
                            relative_altitude_m=TAKEOFF_M,
                            speed_m_s=4.0,
                            is_fly_through=False,
                            acceptance_radius_m=ACCEPTANCE_M,
                            vehicle_action=MissionItem.VehicleAction.NONE,
                            camera_action=MissionItem.CameraAction.NONE,
                        )
                    )
                await mission.upload_mission(MissionPlan(items))
                await mission.start_mission()
                await _until(
                    mission.subscribe_mission_progress(),
                    lambda p: p.current == p.total and p.total == len(items),
                    90,
                    "mission progress to the last item",
                )
                await _until_finished(mission, 30)

                await action.return_to_launch()
                await _until(
                    telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 90, "landed after RTL"
                )
                await _until(telemetry.subscribe_armed(), lambda a: not a, 30, "disarmed after landing")
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 300))
        # truth: every waypoint was passed within its acceptance radius, and it is home, landed
        path = np.array(track)
        for north, east in SQUARE_NED:
            closest = min(horizontal_distance(p, np.array([north, east, 0.0])) for p in path)
            assert closest < ACCEPTANCE_M, f"waypoint ({north}, {east}) missed by {closest:.2f} m"
        final = truth_ned(vehicle)
        assert horizontal_distance(final, np.zeros(3)) < 1.0, f"landed {final[:2]} from home"
        assert bool(vehicle.vehicles[0].world.state.landed[0])


async def _until_finished(mission: MissionAsync, timeout: float) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if await mission.is_mission_finished():
            return
        await asyncio.sleep(0.2)
    raise AssertionError("MAVSDK never reported the mission finished (MISSION_CURRENT.mission_state)")


def test_mavsdk_goto_offboard_and_land() -> None:
    """DO_REPOSITION (goto_location), then offboard position setpoints (SET_POSITION_TARGET_LOCAL_NED
    streamed by MAVSDK before and after `offboard.start()`), then land: truth follows each."""
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.plugins.offboard import PositionNedYaw

    with standalone(("iris",), speed=4.0) as (vehicle, port):
        home = vehicle.environment.home

        async def fly() -> None:
            m, system = await _connect(port)
            try:
                telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
                await take_off(system, vehicle, 6.0, 0.0)

                lat, lon, _ = ned_to_geodetic(np.array([8.0, -6.0, -6.0]), home)
                await action.goto_location(float(lat), float(lon), home.altitude_m + 8.0, 90.0)
                target = np.array([8.0, -6.0, -8.0])
                await _wait_truth(vehicle, target, 1.0, 40)

                setpoint = PositionNedYaw(north_m=-4.0, east_m=3.0, down_m=-5.0, yaw_deg=0.0)
                await offboard.set_position_ned(setpoint)  # PX4 needs setpoints flowing before the switch
                await offboard.start()
                for _ in range(80):  # MAVSDK repeats the last setpoint itself; keep it fresh anyway
                    await offboard.set_position_ned(setpoint)
                    if np.linalg.norm(truth_ned(vehicle) - np.array([-4.0, 3.0, -5.0])) < 0.5:
                        break
                    await asyncio.sleep(0.25)
                assert np.linalg.norm(truth_ned(vehicle) - np.array([-4.0, 3.0, -5.0])) < 0.5
                await offboard.stop()

                await action.land()
                await _until(telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60, "landed")
                await _until(telemetry.subscribe_armed(), lambda a: not a, 30, "disarmed")
            finally:
                await m.__aexit__(None, None, None)

        asyncio.run(asyncio.wait_for(fly(), 240))
        assert horizontal_distance(truth_ned(vehicle), np.array([-4.0, 3.0, 0.0])) < 1.0
