"""Shared by the MAVSDK tests (tests/e2e): connect the real MAVSDK (PyPI `mavsdk` 4.x) to a
vehicle on a loopback port and wait on its telemetry streams with a timeout that names what it
waited for."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any

import numpy as np
from standalone_helpers import truth_ned

from sitl.standalone import Standalone


async def first(generator: AsyncIterator[Any], timeout: float = 10.0) -> Any:
    """The next value of a MAVSDK stream."""

    async def take() -> Any:
        async for value in generator:
            return value

    return await asyncio.wait_for(take(), timeout)


async def until(generator: AsyncIterator[Any], predicate: Callable[[Any], bool], timeout: float, what: str) -> Any:
    """The first value of a stream for which `predicate` holds; an AssertionError naming `what` after `timeout` s."""

    async def take() -> Any:
        async for value in generator:
            if predicate(value):
                return value
        return None

    try:
        return await asyncio.wait_for(take(), timeout)
    except TimeoutError:
        raise AssertionError(f"MAVSDK: timed out after {timeout:g} s waiting for {what}") from None


async def connect(port: int) -> tuple[Any, Any]:
    """(Mavsdk, System) of a ground-station MAVSDK listening on loopback `port`; exit with `__aexit__`."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    m = Mavsdk(config)
    await m.__aenter__()
    await m.add_any_connection(f"udpin://127.0.0.1:{port}")
    system = await m.first_autopilot(timeout_s=60)  # mavsdk_server starts, the vehicle loads its kernels
    assert system is not None, "MAVSDK found no autopilot within 60 s"
    return m, system


@contextlib.asynccontextmanager
async def mavsdk_system(port: int) -> AsyncIterator[Any]:
    """`connect` as a context: the first autopilot MAVSDK finds on udpin://127.0.0.1:`port`."""
    m, system = await connect(port)
    try:
        yield system
    finally:
        await m.__aexit__(None, None, None)


async def wait_truth(vehicle: Standalone, target: np.ndarray, within_m: float, timeout: float) -> None:
    """Until the vehicle's true position is within `within_m` of `target` (NED), `timeout` s of wall time."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if np.linalg.norm(truth_ned(vehicle) - target) < within_m:
            return
        await asyncio.sleep(0.1)
    raise AssertionError(f"truth {truth_ned(vehicle).round(2)} never came within {within_m} m of {target}")


async def take_off(system: Any, vehicle: Standalone, altitude: float, settle_s: float = 2.0) -> None:
    """MAVSDK's arm + takeoff to `altitude` (m above home), once the vehicle is armable; then
    `settle_s` of sim time for the hold to settle."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from standalone_helpers import sim_sleep

    telemetry, action = TelemetryAsync(system), ActionAsync(system)
    await until(telemetry.subscribe_health(), lambda h: h.is_armable, 15, "is_armable")
    await action.set_takeoff_altitude(altitude)
    await action.arm()
    await action.takeoff()
    await until(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > altitude - 0.4, 40, "takeoff")
    await sim_sleep(vehicle, settle_s)
