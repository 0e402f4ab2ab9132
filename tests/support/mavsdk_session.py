"""A MAVSDK (PyPI `mavsdk` 4.x) ground-station session against a vehicle on a loopback port, and
waiting on its subscriptions with a message that says what was awaited."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import Any


@contextlib.asynccontextmanager
async def mavsdk_system(port: int) -> AsyncIterator[Any]:
    """The first autopilot MAVSDK finds listening on udpin://127.0.0.1:`port`."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as m:
        await m.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await m.first_autopilot(timeout_s=60)  # mavsdk_server starts, the vehicle loads its kernels
        assert system is not None, "MAVSDK found no autopilot within 60 s"
        yield system


async def until(generator: Any, predicate: Callable[[Any], bool], timeout: float, what: str) -> Any:
    """The first value of a MAVSDK subscription for which `predicate` holds (wall-time `timeout`)."""

    async def take() -> Any:
        async for value in generator:
            if predicate(value):
                return value
        return None

    try:
        return await asyncio.wait_for(take(), timeout)
    except TimeoutError:
        raise AssertionError(f"MAVSDK: timed out after {timeout:g} s waiting for {what}") from None
