"""Fences and rally points from the real clients against the standalone vehicle: MAVSDK's
`Geofence.upload_geofence` (polygons and circles) and MAVProxy's `fence` and `rally` modules, each
stored, parsed into NED geometry and handed to an autopilot that takes fences
(`sitl.control.interface.FenceAutopilot`; here the flight stack with a recording `upload_fence`
attached, until the engine takes them itself), and the SYS_STATUS GEOFENCE bits as MAVProxy reads
them ("fence enabled", "fence breach").

The flights that need the engine to act on the fence (a goto across it stopped or returned per
GF_ACTION, RTL to a rally point) are in `test_geofence_flights.py.in`, to be renamed once wired.
"""

from __future__ import annotations

import asyncio
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavproxy_console import Console
from standalone_helpers import standalone
from waits import wait_for

from sitl.control import geofence
from sitl.control.interface import ACCEPTED, Outcome
from sitl.env import EnvironmentConfig
from sitl.env.geodesy import Home, ned_to_geodetic
from sitl.standalone import Standalone, StandaloneConfig

SQUARE_NED = [(-40.0, -40.0), (-40.0, 40.0), (40.0, 40.0), (40.0, -40.0)]


class Receiver:
    """What an autopilot that takes fences and rally points was handed."""

    def __init__(self) -> None:
        self.fences: list[geofence.Fence] = []
        self.rally: list[np.ndarray] = []

    def fence(self, fence: geofence.Fence) -> Outcome:
        self.fences.append(fence)
        return ACCEPTED

    def points(self, points: np.ndarray) -> Outcome:
        self.rally.append(points)
        return ACCEPTED

    def attach(self, stack: Any) -> None:
        stack.upload_fence = self.fence
        stack.upload_rally = self.points


def test_mavsdk_upload_geofence_reaches_the_autopilot_as_ned_zones() -> None:
    pytest.importorskip("mavsdk")
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync
    from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    from mavsdk_session import mavsdk_system

    with standalone(("iris",), speed=4.0) as (vehicle, port):
        home = vehicle.environment.home
        receiver = Receiver()
        receiver.attach(vehicle.vehicles[0].stack)

        def point(north: float, east: float) -> Point:
            lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), home)
            return Point(float(lat), float(lon))

        data = GeofenceData(
            polygons=[Polygon([point(n, e) for n, e in SQUARE_NED], FenceType.INCLUSION)],
            circles=[Circle(point(20.0, 0.0), 8.0, FenceType.EXCLUSION)],
        )

        async def session() -> Any:
            async with mavsdk_system(port) as system:
                fence = GeofenceAsync(system)
                await fence.upload_geofence(data)
                back = await fence.download_geofence()
                await fence.clear_geofence()
                return back

        back = asyncio.run(asyncio.wait_for(session(), 180))
        services = vehicle.vehicles[0].services
        assert services.missions.stored[1] == [], "cleared"

    first = receiver.fences[0]
    assert list(first.kind) == [geofence.POLYGON_INCLUSION, geofence.CIRCLE_EXCLUSION]
    np.testing.assert_allclose(first.zone(0), np.array(SQUARE_NED), atol=0.05)
    np.testing.assert_allclose(first.zone(1), [[20.0, 0.0]], atol=0.05)
    assert first.radius[1] == pytest.approx(8.0)
    assert receiver.fences[-1].zones == 0, "clear_geofence hands over an empty fence"
    assert len(back.polygons) == 1 and len(back.polygons[0].points) == 4 and len(back.circles) == 1
    assert back.circles[0].radius == pytest.approx(8.0) and back.circles[0].fence_type == FenceType.EXCLUSION


def test_mavproxy_fence_and_rally_modules(tmp_path: Path) -> None:
    pytest.importorskip("MAVProxy")
    with standalone(("iris",), speed=2.0) as (vehicle, port):
        home = vehicle.environment.home
        stack = vehicle.vehicles[0].stack
        receiver = Receiver()
        receiver.attach(stack)
        console = Console(port, tmp_path)
        try:
            console.expect(r"Detected vehicle 1:1|online system 1", 30)

            def click(north: float, east: float) -> None:
                lat, lon, _ = ned_to_geodetic(np.array([north, east, 0.0]), home)
                console.type(f"click {float(lat):.8f} {float(lon):.8f}")

            mark = len(console.output)
            console.type("fence list")
            console.expect(r"Requesting 0 fence items", 20, mark)
            click(0.0, 0.0)
            console.type("fence addpoly inc 60 6")  # 6 vertices on a 60 m circle about the click
            wait_for(lambda: len(receiver.fences) == 1, 30, "MAVProxy's polygon at the autopilot")
            click(25.0, 0.0)
            console.type("fence addcircle exc 10")
            wait_for(lambda: len(receiver.fences) == 2, 30, "MAVProxy's polygon and circle at the autopilot")
            console.expect(r"fence enabled", 20)  # SYS_STATUS: a fence and GF_ACTION 2 (hold)

            mark = len(console.output)
            console.type("rally list")
            console.expect(r"Requesting 0 rally items", 20, mark)
            click(0.0, 50.0)
            console.type("rally add 25")
            wait_for(lambda: len(receiver.rally) == 1, 30, "MAVProxy's rally point at the autopilot")

            # the breach the stack reports (its fence here is the receiver's, so the stack does not
            # re-check it): SYS_STATUS GEOFENCE unhealthy
            stack.rows.fence_rules[0] = geofence.INSIDE_EXCLUSION
            assert stack.fence_breached
            console.expect(r"fence breach", 20)
        finally:
            console.close()

    fence = receiver.fences[-1]
    assert list(fence.kind) == [geofence.POLYGON_INCLUSION, geofence.CIRCLE_EXCLUSION]
    assert list(fence.count) == [6, 1] and fence.radius[1] == pytest.approx(10.0)
    radii = np.hypot(fence.zone(0)[:, 0], fence.zone(0)[:, 1])
    np.testing.assert_allclose(radii, 60.0, atol=0.1)  # MAVProxy's gps_newpos, 1e-7 degree items
    np.testing.assert_allclose(fence.zone(1), [[25.0, 0.0]], atol=0.05)
    (points,) = receiver.rally
    assert points.shape == (1, 3)
    np.testing.assert_allclose(points[0], [0.0, 50.0, -25.0], atol=0.05)  # MAVProxy: GLOBAL_RELATIVE_ALT


def test_the_link_converts_about_the_stacks_origin_also_away_from_px4s_home() -> None:
    env = dataclasses.replace(EnvironmentConfig(), home=Home(-33.86, 151.21, 40.0))
    vehicle = Standalone(["iris"], config=StandaloneConfig(links=()), environment=env)
    try:
        services = vehicle.vehicles[0].services
        assert services.origin == env.home and services.missions.origin == env.home
        assert vehicle.vehicles[0].stack.origin == env.home
    finally:
        vehicle.close()
