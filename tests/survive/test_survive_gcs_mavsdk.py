"""Faults survived on the ground-station link of the standalone vehicle under a real client: MAVSDK
over 10 % packet loss with reordering, both directions, seeded (tests/support/lossy_proxy.py),
downloads the parameters, uploads a mission and flies it. Its own file so that the other
ground-station survival tests (tests/survive/test_survive_gcs.py) never skip with MAVSDK absent."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import pytest
from lossy_proxy import LossyProxy
from mavsdk_session import until
from ports import free_udp_port
from pymavlink.dialects.v20 import development as mavlink
from standalone_helpers import horizontal_distance, sim_sleep, standalone, truth_ned

from sitl.env.geodesy import ned_to_geodetic

# --- 10 % loss and reordering under MAVSDK ----------------------------------------------------------
mavsdk = pytest.importorskip("mavsdk")  # a test extra: without it this file skips, nothing else
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission import MissionItem, MissionPlan  # noqa: E402

SQUARE_NED = [(10.0, 0.0), (10.0, 10.0), (0.0, 10.0), (0.0, 0.0)]
ACCEPTANCE_M = 2.0
TAKEOFF_M = 5.0


RETRIES: dict[str, int] = {}  # what needed a user-level retry (reported, not failed on)


async def _retry(what: str, call: Any, attempts: int = 3) -> Any:
    """A user's retry around one MAVSDK call (MAVSDK itself retries each message a few times)."""
    for attempt in range(attempts):
        try:
            result = await call()
            if attempt:
                RETRIES[what] = attempt
            return result
        except Exception as e:  # MAVSDK's errors have no common base worth naming
            if attempt == attempts - 1:
                raise AssertionError(f"MAVSDK: {what} failed {attempts} times: {e!r}") from e
            await asyncio.sleep(0.5)
    return None


def test_mavsdk_over_10_percent_loss_and_reordering_downloads_params_uploads_and_flies_a_mission() -> None:
    client_port = free_udp_port()
    # besides the dice: the first MISSION_ITEM_INT up and the first MISSION_REQUEST_INT down are lost
    drop_first = {"up": {mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT}, "down": {mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT}}
    with LossyProxy(client_port, drop=0.10, reorder=0.10, seed=8, drop_first=drop_first) as proxy:
        links = (f"udpout:127.0.0.1:{proxy.vehicle_port}",)
        with standalone(("iris",), speed=4.0, links=links) as (vehicle, _):
            track: list[np.ndarray] = []
            vehicle.observers.append(lambda v: track.append(truth_ned(v)) if v.time_us % 40000 == 0 else None)
            home = vehicle.environment.home
            n_params = len(vehicle.vehicles[0].services.params.parameters)
            got: dict[str, Any] = {}

            async def fly() -> None:
                m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
                await m.__aenter__()
                try:
                    await m.add_any_connection(f"udpin://127.0.0.1:{client_port}")
                    system = await m.first_autopilot(timeout_s=60)  # mavsdk_server starts, kernels load
                    assert system is not None
                    telemetry, action = TelemetryAsync(system), ActionAsync(system)
                    mission, param = MissionAsync(system), ParamAsync(system)
                    await until(telemetry.subscribe_health(), lambda h: h.is_armable, 30, "is_armable")

                    params = await _retry("get_all_params", param.get_all_params)
                    got["params"] = len(params.int_params) + len(params.float_params) + len(params.custom_params)

                    items = []
                    for north, east in SQUARE_NED:
                        lat, lon, _ = ned_to_geodetic(np.array([north, east, -TAKEOFF_M]), home)
                        items.append(MissionItem(
                            latitude_deg=float(lat), longitude_deg=float(lon), relative_altitude_m=TAKEOFF_M,
                            speed_m_s=5.0, is_fly_through=False, acceptance_radius_m=ACCEPTANCE_M,
                            vehicle_action=MissionItem.VehicleAction.NONE,
                            camera_action=MissionItem.CameraAction.NONE,
                        ))  # fmt: skip
                    await _retry("upload_mission", lambda: mission.upload_mission(MissionPlan(items)))

                    await _retry("set_takeoff_altitude", lambda: action.set_takeoff_altitude(TAKEOFF_M))
                    await _retry("arm", action.arm)
                    await until(telemetry.subscribe_armed(), bool, 10, "armed")
                    await _retry("takeoff", action.takeoff)
                    await until(telemetry.subscribe_in_air(), bool, 20, "in air")
                    await sim_sleep(vehicle, 8.0 + 2.0 * 4.0)  # climb: sim seconds, whatever the machine
                    await _retry("start_mission", mission.start_mission)
                    await until(
                        mission.subscribe_mission_progress(),
                        lambda p: p.current == p.total and p.total == len(items),
                        90,
                        "mission progress to the last item",
                    )
                finally:
                    await m.__aexit__(None, None, None)

            try:
                asyncio.run(asyncio.wait_for(fly(), 240))
            finally:
                t0 = proxy.trace[0][0] if proxy.trace else 0.0
                mission_ids = {39, 40, 44, 47, 51, 73}
                for wall, direction, msgid, what in proxy.trace:
                    if msgid in mission_ids:
                        print(f"{wall - t0:8.3f} {direction:4} {msgid:3} {what}")
                print("user-level retries:", RETRIES or "none")
            assert got["params"] == n_params, f"{got['params']} of {n_params} parameters downloaded"
            path = np.array(track)
            for north, east in SQUARE_NED:
                closest = min(horizontal_distance(p, np.array([north, east, 0.0])) for p in path)
                assert closest < ACCEPTANCE_M, f"waypoint ({north}, {east}) missed by {closest:.2f} m"
            assert float(np.max(-path[:, 2])) == pytest.approx(TAKEOFF_M, abs=1.0), "flown at the take-off height"
            assert vehicle.error is None
        for direction in ("down", "up"):
            st = proxy.stats[direction]
            total = st.taken  # forwarded, dropped, unreachable or still held back at the end
            assert total > 30, (direction, st)
            # one drop in every block of 10 (at a seeded place, so a partial last block may hold none
            # yet) plus the targeted first mission item/request
            assert total // 10 <= st.dropped <= total // 10 + 2, (direction, st.dropped, total)
            assert st.overtaken > 0, f"{direction}: nothing was reordered"
