"""The fence and rally points acting in flight, with the real MAVSDK: a goto across an uploaded
fence stops short (GF_ACTION 2, hold) or returns (3, RTL); GF_PREDICT with the home circle stops
before the boundary; RTL lands at the rally point RTL_TYPE chose. `sitl.control.engine` checks the
fence at 5 Hz (`geofence.check`), holds at `geofence.hold_target`, and returns to
`rally.destination`."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from mavsdk_session import mavsdk_system, take_off, until
from standalone_helpers import altitude, horizontal_distance, sim_sleep, standalone, truth_ned

from sitl.env.geodesy import ned_to_geodetic

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.geofence import GeofenceAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem as RawItem  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402

HALF_M = 30.0  # the fence: a square ±30 m about home
TAKEOFF_M = 10.0


def _square(home) -> GeofenceData:
    corners = [(-HALF_M, -HALF_M), (-HALF_M, HALF_M), (HALF_M, HALF_M), (HALF_M, -HALF_M)]
    points = []
    for north, east in corners:
        lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), home)
        points.append(Point(float(lat), float(lon)))
    return GeofenceData(polygons=[Polygon(points, FenceType.INCLUSION)])


async def _airborne(system, vehicle) -> tuple[ActionAsync, TelemetryAsync]:
    await take_off(system, vehicle, TAKEOFF_M, 3.0)
    return ActionAsync(system), TelemetryAsync(system)


async def _goto(action: ActionAsync, home, north: float, east: float) -> None:
    lat, lon, alt = ned_to_geodetic(np.array([north, east, -TAKEOFF_M]), home)
    await action.goto_location(float(lat), float(lon), float(alt), 0.0)


@pytest.mark.parametrize(("action", "mode"), [(2, FlightMode.HOLD), (3, FlightMode.RETURN_TO_LAUNCH)])
def test_goto_across_the_fence_stops_or_returns_per_gf_action(action: int, mode: FlightMode) -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):
        home = vehicle.environment.home
        track: list[np.ndarray] = []
        vehicle.observers.append(lambda v: track.append(truth_ned(v)) if v.time_us % 40000 == 0 else None)

        async def fly() -> list[str]:
            async with mavsdk_system(port) as system:
                texts: list[str] = []

                async def collect() -> None:
                    async for t in TelemetryAsync(system).subscribe_status_text():
                        texts.append(t.text)

                collector = asyncio.ensure_future(collect())
                await ParamAsync(system).set_param_int("GF_ACTION", action)
                await GeofenceAsync(system).upload_geofence(_square(home))
                act, telemetry = await _airborne(system, vehicle)
                await _goto(act, home, 2 * HALF_M, 0.0)
                await until(telemetry.subscribe_flight_mode(), lambda m: m == mode, 60, f"flight mode {mode}")
                if mode == FlightMode.HOLD:
                    await sim_sleep(vehicle, 10.0)
                else:
                    await until(
                        telemetry.subscribe_landed_state(),
                        lambda s: s == LandedState.ON_GROUND,
                        120,
                        "landed after the fence RTL",
                    )
                collector.cancel()
                return texts

        texts = asyncio.run(asyncio.wait_for(fly(), 300))
        north = max(float(p[0]) for p in track)
        # PX4 triggers at the fence, checked at 5 Hz, then brakes at MPC_ACC_HOR from the goto's
        # MPC_XY_CRUISE: at most 0.2 s · 5 m/s + (5 m/s)² / (2 · 3 m/s²) = 5.2 m, and the jerk-limited
        # start of the braking; flown through, it would reach 30 m past it
        assert north < HALF_M + 6.0, f"crossed the fence by {north - HALF_M:.1f} m"
        assert "Geofence: approaching or outside geofence" in texts and "Failsafe activated" in texts
        if mode == FlightMode.RETURN_TO_LAUNCH:
            assert horizontal_distance(truth_ned(vehicle), np.zeros(3)) < 1.0
        else:
            assert horizontal_distance(truth_ned(vehicle), track[-1]) < 0.5 and altitude(vehicle) > TAKEOFF_M - 1


def test_predict_stops_inside_the_home_circle() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):
        home = vehicle.environment.home

        async def fly() -> None:
            async with mavsdk_system(port) as system:
                param = ParamAsync(system)
                await param.set_param_float("GF_MAX_HOR_DIST", 25.0)
                await param.set_param_int("GF_PREDICT", 1)
                act, telemetry = await _airborne(system, vehicle)
                await _goto(act, home, 60.0, 0.0)
                await until(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 60, "hold")
                await sim_sleep(vehicle, 10.0)

        asyncio.run(asyncio.wait_for(fly(), 300))
        assert horizontal_distance(truth_ned(vehicle), np.zeros(3)) < 25.0, "stopped before GF_MAX_HOR_DIST"


def test_rtl_lands_at_the_closest_rally_point() -> None:
    with standalone(("iris",), speed=4.0) as (vehicle, port):
        home = vehicle.environment.home
        rally_ned = np.array([0.0, 45.0, 0.0])

        async def fly() -> None:
            async with mavsdk_system(port) as system:
                lat, lon, _ = ned_to_geodetic(rally_ned, home)
                item = RawItem(
                    0, 6, 5100, 1, 0, 0.0, 0.0, 0.0, 0.0, round(float(lat) * 1e7), round(float(lon) * 1e7), 15.0, 2
                )  # RALLY_POINT, GLOBAL_RELATIVE_ALT_INT
                await MissionRawAsync(system).upload_rally_points([item])
                act, telemetry = await _airborne(system, vehicle)
                await _goto(act, home, 0.0, 40.0)
                await sim_sleep(vehicle, 20.0)
                await act.return_to_launch()
                await until(
                    telemetry.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 120, "landed after RTL"
                )

        asyncio.run(asyncio.wait_for(fly(), 300))
        assert horizontal_distance(truth_ned(vehicle), rally_ned) < 1.0, "landed at the rally point, not home"
