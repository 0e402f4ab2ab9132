"""Load every compiled kernel before a clock starts.

numba compiles a kernel on its first call. On a machine that never ran this version that takes
tens of seconds (then the on-disk cache, `sitl.model.jit.cache_dir()`, makes it a fraction of a
second), and a clock already running would fall that far behind real time. Everything that paces
to a wall clock (`sitl run`, the PX4 and harness servers, sweeps timing their runs) calls
`warm_up()` first: a throwaway vehicle flies a few steps through every stage a run uses — the
flight stack on the filter estimator, the world with its full sensor suite — and the PX4 path's
HIL encoder and MAVLink packers (`sitl.link.wire`) pack a frame each.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from sitl.model.jit import cache_dir, cache_is_warm, mark_warm

if TYPE_CHECKING:
    from sitl.world import World

_done = False

FIRST_RUN_NOTE = (
    "compiling the simulation kernels for this machine; this happens once per installed version "
    "(cached in {where})"
)


def warm_up(announce: Callable[[str], None] | None = None) -> float:
    """Run every kernel once (compiling those not cached yet); wall seconds it took.

    `announce` is told, once and before the work starts, when the kernels are not cached yet
    (the slow case). Only the first call in a process does anything."""
    global _done
    if _done:
        return 0.0
    if announce is not None and not cache_is_warm():
        where = cache_dir()
        announce(FIRST_RUN_NOTE.format(where=where if where is not None else "memory only: nothing is writable"))
    _done = True  # before the work: the throwaway vehicle's own run() must not warm up again
    start = time.perf_counter()
    _exercise()
    mark_warm()
    return time.perf_counter() - start


def _exercise() -> None:
    from sitl.standalone import Standalone, StandaloneConfig

    quiet = logging.getLogger("sitl")
    level, quiet.level = quiet.level, logging.CRITICAL
    try:
        vehicle = Standalone(["iris"], config=StandaloneConfig(links=(), speed=None, estimator="filter"))
        try:
            pilot = vehicle.vehicles[0]
            pilot.stack.arm(force=True)
            pilot.stack.takeoff(2.0)
            vehicle.run(0.3)
            _exercise_hil(pilot.world)
            _exercise_fence()
        finally:
            vehicle.close()
    finally:
        quiet.level = level


def _exercise_fence() -> None:
    """The geofence check, its hold point and the rally choice: compiled before a breach needs them."""
    import numpy as np

    from sitl.control import geofence, rally

    square = np.array([[-10.0, -10.0], [-10.0, 10.0], [10.0, 10.0], [10.0, -10.0]])
    kind, start, count, radius = (np.zeros(1, np.int64), np.zeros(1, np.int64), np.full(1, 4, np.int64),
                                  np.full(1, np.nan))  # fmt: skip
    position, velocity, home = np.array([[12.0, 0.0, -5.0]]), np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3))
    rules, point, target = np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3))
    accel = (3.0, geofence.PX4_ACC_HOR_MAX, geofence.PX4_ACC_UP_MAX, 3.0, geofence.PX4_JERK_AUTO)
    geofence.check(position, velocity, home, kind, start, count, radius, square, 50.0, 50.0, True, *accel, rules,
                   point)  # fmt: skip
    geofence.hold_target(position, velocity, home, rules, point, kind, start, count, radius, square, 50.0, True,
                         *accel, target)  # fmt: skip
    rally.destination(position[0], home[0], np.array([[30.0, 0.0, 0.0]]), 0)


def _exercise_hil(world: World) -> None:
    """The PX4/harness path: the wire packers and unpacker, and the HIL encoder's kernels."""
    from sitl.link import wire
    from sitl.link.hil import HilEncoder
    from sitl.link.mavlink import Encoder
    from sitl.sensors.suite import Readings

    wire.warm_up()
    link = Encoder(1, 51).mav
    hil = HilEncoder(0)
    hil.absorb(world.readings)
    hil.hil_state_quaternion(link, world.last_truth, 9.80665)
    hil.hil_sensor(link, world.time_us)
    hil.warm(world.last_truth)  # the lockstep loop's HIL_STATE_QUATERNION + HIL_SENSOR pair kernel
    gps = world.sensors.gps
    if gps is not None and gps.last_sample is not None:  # HIL_GPS's one-call path
        hil.absorb(Readings([None], [None], [None], gps=gps.last_sample))
        hil.hil_gps(link)
