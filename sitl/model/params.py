"""The vehicle's constants as the compiled core reads them: two float64 arrays with named columns.

Why not a tuple of named arrays: every array a compiled function touches through a tuple costs
an atomic reference-count increment and decrement per call, which measured ~0.3 µs per state
derivative (80 % of it). Two arrays cost nothing. The column names below are the only way the
core indexes them, and `ModelParams` gives the same numbers back by name.

- `vehicle` (P, VEHICLE_SIZE): one row per parameter set, the per-vehicle scalars;
- `rotors` (P, R, ROTOR_SIZE): one row per rotor.

P is 1 (every vehicle of a batch shares it) or N (one row per vehicle, e.g. Monte Carlo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# --- per-vehicle columns ---
MASS = 0  # kg
GRAVITY = 1  # m/s², along NED down
INERTIA = 2  # 9: row-major 3×3 inertia tensor, kg m², FRD about the centre of mass
INERTIA_INV = 11  # 9: its inverse
CURVE = 20  # command curve: rotor.LINEAR or rotor.THRUST
CURVE_SCALE = 21  # rad/s per unit command (LINEAR)
CURVE_OFFSET = 22  # rad/s at zero command (LINEAR)
CURVE_EXPO = 23  # e of the THRUST curve
BODY_DRAG = 24  # 3: parasitic drag c_D, N/(m/s)², FRD diagonal
DENSITY_REFERENCE = 27  # kg/m³ at which k_f, k_m hold
DENSITY_SCALING = 28  # 1.0: scale k_f, k_m with ρ/ρ_ref
BATTERY_ENABLED = 29  # 1.0 with a battery
BATTERY_CAPACITY = 30  # A s
BATTERY_RESISTANCE = 31  # ohm, pack
BATTERY_FULL_VOLTAGE = 32  # V_oc at SoC = 1, where Ω_max holds
BATTERY_IDLE_CURRENT = 33  # A
FIGURE_OF_MERIT = 34  # rotor FoM
DRIVE_EFFICIENCY = 35  # motor + ESC
GROUND_DOWN = 36  # NED down of the ground surface, m
BATTERY_TABLE_LENGTH = 37  # K: breakpoints used in the table below
BATTERY_TABLE = 38  # MAX_TABLE state-of-charge breakpoints, then MAX_TABLE pack voltages
MAX_TABLE = 32
VEHICLE_SIZE = BATTERY_TABLE + 2 * MAX_TABLE

# --- per-rotor columns ---
POSITION = 0  # 3: m, FRD, from the centre of mass
AXIS = 3  # 3: unit thrust direction, FRD
SPIN = 6  # +1 right-handed about the thrust axis (CCW from above), −1 CW
THRUST_COEFFICIENT = 7  # k_f, N/(rad/s)²
TORQUE_COEFFICIENT = 8  # k_m, N m/(rad/s)²
ROTOR_INERTIA = 9  # I_r about the spin axis, kg m² (0 switches the gyroscopic terms off)
TIME_CONSTANT_UP = 10  # s
TIME_CONSTANT_DOWN = 11  # s
SPEED_MIN = 12  # rad/s
SPEED_MAX = 13  # rad/s
CHANNEL = 14  # actuator channel driving this rotor (an integer stored as float)
ROTOR_DRAG = 15  # k_d, N/(rad/s · m/s)
INFLOW_DRAG = 16  # k_z, N/(rad/s · m/s)
TRANSLATIONAL_LIFT = 17  # k_h, N/(m/s)²
FLAPPING = 18  # k_flap, N m/(rad/s · m/s)
DISC_AREA = 19  # m², for the battery's momentum-theory power
EFFICIENCY = 20  # thrust and torque multiplier, 1.0 healthy (motor faults scale it)
ROTOR_SIZE = 21


@dataclass
class ModelParams:
    """A vehicle's constants for the core: `vehicle` (P, VEHICLE_SIZE), `rotors` (P, R, ROTOR_SIZE)."""

    vehicle: np.ndarray
    rotors: np.ndarray

    @property
    def rows(self) -> int:
        return int(self.vehicle.shape[0])

    @property
    def rotor_count(self) -> int:
        return int(self.rotors.shape[1])

    def column(self, index: int) -> np.ndarray:
        """One per-vehicle column, (P,) — e.g. `params.column(MASS)`."""
        return self.vehicle[:, index]

    def rotor_column(self, index: int) -> np.ndarray:
        """One per-rotor column, (P, R) — e.g. `params.rotor_column(THRUST_COEFFICIENT)`."""
        return self.rotors[:, :, index]

    def copy(self) -> ModelParams:
        return ModelParams(self.vehicle.copy(), self.rotors.copy())

    def repeat(self, count: int) -> ModelParams:
        """One row per vehicle (to vary some of them, e.g. a Monte Carlo mass spread)."""
        return ModelParams(np.repeat(self.vehicle[:1], count, axis=0), np.repeat(self.rotors[:1], count, axis=0))

    @staticmethod
    def stack(sets: list[ModelParams]) -> ModelParams:
        """Rows of several parameter sets (same rotor count) for one heterogeneous batch."""
        return ModelParams(np.concatenate([s.vehicle for s in sets]), np.concatenate([s.rotors for s in sets]))


def empty(rotor_count: int) -> ModelParams:
    """Zeroed single-row parameters with healthy rotors, to be filled by `sitl.vehicle`."""
    rotors = np.zeros((1, rotor_count, ROTOR_SIZE))
    rotors[:, :, EFFICIENCY] = 1.0
    return ModelParams(np.zeros((1, VEHICLE_SIZE)), rotors)
