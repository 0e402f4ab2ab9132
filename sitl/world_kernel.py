"""A world's step as one compiled call: the command check, the core, then the IMU, barometer and
magnetometer samples that are due, over N vehicles' arrays.

`World.step` decides in Python what is due (the sensors' schedules, a magnetic-field refresh, the
wind) and, for the usual world (one IMU without a vibration term, one barometer, one
magnetometer), hands the arithmetic to `world_step` (`world_rows` once per claimed slice of a
batch split over the CPU threads, so the pool is handed one task per step, not one per kernel); anything
else takes the Python route, sensor by sensor. Both routes call the same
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

from sitl.model.array_table import ArrayTable, contiguous_view, view
from sitl.model.integrators import accept_rows, step_batch
from sitl.model.jit import njit
from sitl.sensors import barometer, imu, magnetometer

IMU = 1
BARO = 2
MAG = 4

# the table's rows, in `table`'s order, with the dtype and dimensions the kernel reads them as
LAYOUT: tuple[tuple[Any, ...], ...] = (
    (np.float64, 2, "C"), (np.float64, 2, "C"), (np.bool_, 1, "C"), (np.float64, 2, "C"), (np.float64, 3, "C"),
    (np.float64, 3, "C"), (np.float64, 2, "C"),  # the core: held commands, state, landed, params, work, outputs
    (np.float64, 2), (np.float64, 2), (np.float64, 2, "C"), (np.float64, 3, "C"), (np.float64, 3, "C"),
    (np.float64, 2, "C"), (np.float64, 4, "C"), (np.uint64, 3, "C"),  # the IMU: specific force, body rate,
    # vibration, turn-on bias, bias, coefficients, matrix, noise
    (np.float64, 2), (np.float64, 2), (np.float64, 1), (np.float64, 2, "C"), (np.float64, 1, "C"),
    (np.uint64, 3, "C"),  # the baro: position, rotor speed, ground, drift, coefficients, noise
    (np.float64, 2), (np.float64, 2), (np.float64, 2, "C"), (np.float64, 1, "C"),
    (np.uint64, 3, "C"),  # the magnetometer: attitude, field, bias, coefficients, noise
    (np.float64, 1, "C"),  # the settings: `SETTINGS`
)  # fmt: skip
MAG_FIELD = 22  # the row a magnetic-field lookup replaces
# the last row's values, the call's constants (a scalar argument costs its unboxing every call)
SETTINGS = ("low", "high", "kind", "dt", "substeps", "method", "home_altitude")


def table(
    core: tuple[Any, ...],
    imu_in: tuple[Any, ...],
    baro_in: tuple[Any, ...],
    mag_in: tuple[Any, ...],
    limits: tuple[float, float],
) -> ArrayTable:
    """The table of `world_step` from `Simulation.kernel_arguments`, the three sensors'
    `kernel_arguments` and the command's clip limits (`Simulation.command_limits`); the core's
    and the baro's scalars go to the settings row."""
    held, state, landed, kind, vehicle, rotors, dt, substeps, method, work, outputs = core
    position, rotor_speed, ground, home_altitude, drift, baro_coef, baro_noise = baro_in
    settings = np.array([*limits, kind, dt, substeps, method, home_altitude], dtype=np.float64)
    arrays = [held, state, landed, vehicle, rotors, work, outputs, *imu_in,
              position, rotor_speed, ground, drift, baro_coef, baro_noise, *mag_in, settings]  # fmt: skip
    return ArrayTable(arrays, LAYOUT)


@njit
def world_rows(commands, wind, density, imu_out, baro_out, mag_out, rows, due, time_s, start, stop):
    """For vehicles start…stop−1: accept `commands` into the held rows (`accept_rows`: a
    non-finite row keeps the last), advance the core (`step_batch`), then take the samples whose
    bit is set in `due` (IMU, BARO, MAG) into their `*_out` arrays; `rows` is `table`'s (`LAYOUT`:
    its C-contiguous rows are read as such). Returns how many of the command rows were refused."""
    c, a = contiguous_view, view
    settings = c(rows, 26, float64, 1)
    low, high, kind, dt = settings[0], settings[1], np.int64(settings[2]), settings[3]
    substeps, method, home_altitude = np.int64(settings[4]), np.int64(settings[5]), settings[6]
    held = c(rows, 0, float64, 2)
    refused = accept_rows(commands, held, low, high, start, stop)
    step_batch(
        c(rows, 1, float64, 2), c(rows, 2, boolean, 1), held, kind, wind, density, c(rows, 3, float64, 2),
        c(rows, 4, float64, 3), dt, substeps, method, c(rows, 5, float64, 3), c(rows, 6, float64, 2), start, stop,
    )  # fmt: skip
    if due & IMU:
        imu.measure_rows(
            a(rows, 7, float64, 2), a(rows, 8, float64, 2), c(rows, 9, float64, 2), c(rows, 10, float64, 3),
            c(rows, 11, float64, 3), c(rows, 12, float64, 2), c(rows, 13, float64, 4), c(rows, 14, uint64, 3), imu_out,
            start, stop,
        )  # fmt: skip
    if due & BARO:
        barometer.measure_rows(
            a(rows, 15, float64, 2), a(rows, 16, float64, 2), a(rows, 17, float64, 1), home_altitude, time_s,
            c(rows, 18, float64, 2), c(rows, 19, float64, 1), c(rows, 20, uint64, 3), baro_out, start, stop,
        )  # fmt: skip
    if due & MAG:
        magnetometer.measure_rows(
            a(rows, 21, float64, 2), a(rows, MAG_FIELD, float64, 2), c(rows, 23, float64, 2), c(rows, 24, float64, 1),
            c(rows, 25, uint64, 3), mag_out, start, stop,
        )  # fmt: skip
    return refused


@njit
def world_step(commands, wind, density, imu_out, baro_out, mag_out, rows, due, time_s):
    """`world_rows` over every vehicle, in one call (the few-vehicle path, without row bounds)."""
    return world_rows(commands, wind, density, imu_out, baro_out, mag_out, rows, due, time_s, 0, commands.shape[0])
