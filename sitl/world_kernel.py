"""A world's step as one compiled call: the command check, the core, then the IMU, barometer and
magnetometer samples that are due, over N vehicles' arrays.

`World.step` decides in Python what is due (the sensors' schedules, a magnetic-field refresh, the
wind) and, for the usual world (one IMU without a vibration term, one barometer, one
magnetometer, fewer vehicles than the core splits over threads), hands the arithmetic to
`world_step`; anything else takes the Python route, sensor by sensor. Both routes call the same
row kernels in the same order, and each sensor draws only from its own streams, so they give the
same bits (tests compare them).

At N = 1 the calls, not the arithmetic, were the step's cost: each interpreted kernel call costs
about a microsecond, and every array argument is unboxed again on every call. So the long-lived
arrays (state, parameters, work rows, each sensor's bias, coefficients and noise streams) reach
the kernel as one `ArrayTable` built once (`table`); only what changes per call (the command, the
air, the new samples' arrays) is passed as itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import boolean, float64, uint64

from sitl.model.array_table import ArrayTable, view
from sitl.model.integrators import accept_commands, step_batch
from sitl.model.jit import njit
from sitl.sensors import barometer, imu, magnetometer

IMU = 1
BARO = 2
MAG = 4

# the table's rows, in `table`'s order, with the dtype and dimensions the kernel reads them as
LAYOUT: tuple[tuple[type, int], ...] = (
    (np.float64, 2), (np.float64, 2), (np.bool_, 1), (np.float64, 2), (np.float64, 3), (np.float64, 3),
    (np.float64, 2),  # the core: held commands, state, landed, vehicle and rotor params, work, outputs
    (np.float64, 2), (np.float64, 2), (np.float64, 2), (np.float64, 3), (np.float64, 3), (np.float64, 2),
    (np.float64, 4), (np.uint64, 3),  # the IMU: specific force, body rate, vibration, turn-on, bias, coef,
    # matrix, noise
    (np.float64, 2), (np.float64, 2), (np.float64, 1), (np.float64, 2), (np.float64, 1),
    (np.uint64, 3),  # the baro: position, rotor speed, ground, drift, coef, noise
    (np.float64, 2), (np.float64, 2), (np.float64, 2), (np.float64, 1),
    (np.uint64, 3),  # the magnetometer: attitude, field, bias, coef, noise
)  # fmt: skip
MAG_FIELD = 22  # the row a magnetic-field lookup replaces


def table(
    core: tuple[Any, ...], imu_in: tuple[Any, ...], baro_in: tuple[Any, ...], mag_in: tuple[Any, ...]
) -> ArrayTable:
    """The table of `world_step` from `Simulation.kernel_arguments` and the three sensors'
    `kernel_arguments` (their scalars, the baro's home altitude and the core's, are passed apart)."""
    held, state, landed, _kind, vehicle, rotors, _dt, _substeps, _method, work, outputs = core
    position, rotor_speed, ground, _home, drift, baro_coef, baro_noise = baro_in
    arrays = [held, state, landed, vehicle, rotors, work, outputs, *imu_in,
              position, rotor_speed, ground, drift, baro_coef, baro_noise, *mag_in]  # fmt: skip
    return ArrayTable(arrays, LAYOUT)


@njit
def world_step(commands, wind, density, imu_out, baro_out, mag_out, rows, due, low, high, kind, dt, substeps, method,
               time_s, home_altitude):  # fmt: skip
    """Accept `commands` into the held row (`accept_commands`: a non-finite row keeps the last),
    advance the core (`step_batch`), then take the samples whose bit is set in `due` (IMU, BARO,
    MAG) into their `*_out` arrays; `rows` is `table`'s. Returns how many command rows were refused."""
    held, state = view(rows, 0, float64, 2), view(rows, 1, float64, 2)
    refused = accept_commands(commands, held, low, high)
    n = state.shape[0]
    step_batch(state, view(rows, 2, boolean, 1), held, kind, wind, density, view(rows, 3, float64, 2),
               view(rows, 4, float64, 3), dt, substeps, method, view(rows, 5, float64, 3), view(rows, 6, float64, 2),
               0, n)  # fmt: skip
    if due & IMU:
        imu.measure_rows(view(rows, 7, float64, 2), view(rows, 8, float64, 2), view(rows, 9, float64, 2),
                         view(rows, 10, float64, 3), view(rows, 11, float64, 3), view(rows, 12, float64, 2),
                         view(rows, 13, float64, 4), view(rows, 14, uint64, 3), imu_out, 0, n)  # fmt: skip
    if due & BARO:
        barometer.measure_rows(view(rows, 15, float64, 2), view(rows, 16, float64, 2), view(rows, 17, float64, 1),
                               home_altitude, time_s, view(rows, 18, float64, 2), view(rows, 19, float64, 1),
                               view(rows, 20, uint64, 3), baro_out, 0, n)  # fmt: skip
    if due & MAG:
        magnetometer.measure_rows(view(rows, 21, float64, 2), view(rows, MAG_FIELD, float64, 2),
                                  view(rows, 23, float64, 2), view(rows, 24, float64, 1), view(rows, 25, uint64, 3),
                                  mag_out, 0, n)  # fmt: skip
    return refused
