"""The pure dynamics core: state, parameters and one fixed step. No I/O, no clocks.

`step(state, params, commands, dt_us=…)` returns the next state and the step's outputs without
touching its inputs. `sitl.Simulation` is the stateful shell that owns time and reuses buffers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from sitl.model import dynamics
from sitl.model.batch import run_batch
from sitl.model.dynamics import ACTUATORS, ROTOR_SPEEDS
from sitl.model.integrators import METHODS, WORK_ROWS
from sitl.model.params import DENSITY_REFERENCE, ModelParams
from sitl.model.state import State, StateError

__all__ = [
    "ACTUATORS",
    "ROTOR_SPEEDS",
    "ModelParams",
    "Outputs",
    "State",
    "StateError",
    "derivative_of",
    "step",
]


class Outputs(NamedTuple):
    """What a step yields besides the state: the truth the sensors are built on."""

    specific_force: np.ndarray  # (N, 3) m/s², FRD: what an ideal accelerometer reads
    battery_voltage: np.ndarray  # (N,) V at the terminals (0 without a battery)
    battery_current: np.ndarray  # (N,) A


def outputs_view(buffer: np.ndarray) -> Outputs:
    """Named views of the kernel's (N, 5) output buffer."""
    return Outputs(buffer[:, 0:3], buffer[:, 3], buffer[:, 4])


def derivative_of(
    state: State,
    params: ModelParams,
    rotor_speed_reference: np.ndarray,
    *,
    wind: np.ndarray | None = None,
    air_density: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The free-flight state derivative ẏ (N, row) and specific force (N, 3) at `state`.

    For analysis and cross-checks (the seeds' equations, `tools/lagrange_check.py`): ground
    contact is not applied. Row layout: `sitl.model.layout`; the rotor-speed rows of ẏ are Ω̇.
    """
    n = state.count
    refs = np.ascontiguousarray(np.broadcast_to(rotor_speed_reference, (n, state.rotor_count)), float)
    winds = np.zeros((n, 3)) if wind is None else np.broadcast_to(wind, (n, 3)).astype(float)
    out = np.zeros_like(state.array)
    force = np.zeros((n, 3))
    for i in range(n):
        j = 0 if params.rows == 1 else i
        rho = float(params.vehicle[j, DENSITY_REFERENCE]) if air_density is None else float(air_density)
        sf = dynamics.derivative(
            state.array[i],
            refs[i],
            winds[i, 0],
            winds[i, 1],
            winds[i, 2],
            rho,
            params.vehicle,
            params.rotors,
            j,
            out[i],
        )
        force[i] = sf[:3]
    return out, force


def step(
    state: State,
    params: ModelParams,
    commands: np.ndarray,
    *,
    dt_us: int,
    kind: int = ACTUATORS,
    substeps: int = 1,
    method: str = "rk4",
    wind: np.ndarray | None = None,
    air_density: np.ndarray | None = None,
) -> tuple[State, Outputs]:
    """Advance `state` by `dt_us` µs under `commands` (N, C) held constant; pure.

    Commands must already be finite (`sitl.Simulation` validates and counts bad ones).
    """
    n = state.count
    new = state.copy()
    wind_arr = np.zeros((1, 3)) if wind is None else np.ascontiguousarray(np.broadcast_to(wind, (n, 3)), float)
    rho = (
        params.column(DENSITY_REFERENCE).copy()
        if air_density is None
        else np.ascontiguousarray(np.broadcast_to(air_density, (n,)), float)
    )
    work = np.zeros((n, WORK_ROWS, new.array.shape[1]))
    out = np.zeros((n, 5))
    run_batch(
        new.array,
        new.landed,
        np.ascontiguousarray(commands, float),
        kind,
        wind_arr,
        rho,
        params,
        dt_us * 1e-6,
        substeps,
        METHODS[method],
        work,
        out,
    )
    return new, outputs_view(out)
