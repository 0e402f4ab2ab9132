"""Motor failure: detection from ESC speed telemetry and re-allocation on the rotors left.

Two halves, as in PX4:

- `MotorFailureDetector` (`sitl.control.failure_detector`, re-exported here) follows PX4's
  FailureDetector: a motor whose ESC speed telemetry stays below what its command asks for is
  flagged (see that module).
- `reallocate` follows PX4's ControlAllocator with CA_FAILURE_MODE = 1 ("remove first failed
  motor", `ControlAllocator::check_for_motor_failures` → the effectiveness matrix without that
  motor's column, pseudo-inverted again). What the pseudo-inverse of the rest asks of each rotor
  at hover is then checked, see `reallocate`.

What speed telemetry cannot see: a rotor that spins at its commanded speed but makes no thrust (a
lost propeller; the core's motor EFFICIENCY = 0 fault keeps Ω on its reference). PX4 catches that
by the ESC current dropping; the simulator reports no per-ESC current, so this detector does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.control import cascade
from sitl.control.allocation import rotor_thrust_range
from sitl.control.failure_detector import MotorFailureDetector
from sitl.control.interface import Severity
from sitl.control.rows import StackRows
from sitl.vehicle import Vehicle

AXES_FULL = (2, 3, 4, 5)  # wrench rows F_z, M_x, M_y, M_z
AXES_NO_YAW = (2, 3, 4)  # F_z, M_x, M_y: yaw left to spin (PX4 gives yaw the lowest priority)
SHARE_MIN = 0.1  # a rotor asked for less than this fraction of the largest hover share is dropped too
HOVER_MARGIN = 0.9  # hover must leave each rotor ≥ 10 % of its top thrust for control

__all__ = ["MotorFailureDetector", "MotorFailures", "Reallocation", "command_speed", "reallocate"]


def command_speed(vehicle: Vehicle, u: np.ndarray) -> np.ndarray:
    """Rotor speed reference (rad/s) of actuator commands u through the vehicle's command curve
    (`sitl.model.rotor.command_to_speed`), clipped to [Ω_min, Ω_max]."""
    return vehicle.speed_for_command(u)


@dataclass(frozen=True)
class Reallocation:
    """B⁺ (R×6) for the rotors kept, and what it can do.

    `used`: rotors the allocation drives; `removed`: failed rotors and those dropped with them
    (row of zeros: the allocator leaves them at zero thrust, the stack commands them 0);
    `yaw`: whether yaw is still allocated; `controllable`: whether the rotors kept can hold
    attitude and hover at all (False: best effort, the failed rotor's row zeroed, nothing else)."""

    allocation: np.ndarray
    used: tuple[int, ...]
    removed: tuple[int, ...]
    yaw: bool
    controllable: bool
    hover_share: float  # largest hover thrust of a kept rotor, fraction of its top thrust
    max_collective: float  # N: largest collective with no torque before the busiest rotor saturates


def reallocate(vehicle: Vehicle, failed: set[int] | list[int] | tuple[int, ...]) -> Reallocation:
    """B⁺ without the failed rotors (PX4 ControlAllocator, CA_FAILURE_MODE = 1: the effectiveness
    matrix without their columns, pseudo-inverted again).

    The pseudo-inverse of what is left is checked at hover (wrench [0, 0, −m g, 0, 0, 0]):

    - a kept rotor the pseudo-inverse asks for (almost) no hover thrust can only push one way
      around hover, and the allocator (`allocate`, which measures every rotor by its share of the
      collective) cannot use it: it is dropped as well and the rest inverted again. On a hexa X
      that is the rotor opposite the failed one (the minimum-norm solution balances yaw by
      unloading it), leaving a quad X of the other four with full yaw authority;
    - if F_z, M_x, M_y, M_z cannot all be met (too few rotors, rank, a negative or too large hover
      thrust), yaw is given up: F_z, M_x, M_y only, yaw left to spin (PX4's allocator, too, gives
      yaw the lowest priority and lets it saturate first);
    - if even that fails (a quad X losing a rotor: its opposite must carry nothing to balance
      roll/pitch, which leaves two rotors on one diagonal), there is no allocation that holds
      attitude: `controllable` False, and the returned B⁺ is the full one with the failed rows
      zeroed (best effort, as PX4 without special modes).
    """
    failed_set = {int(i) for i in failed}
    n = vehicle.rotor_count
    B = vehicle.effectiveness()
    weight = vehicle.mass * vehicle.gravity
    _, t_max = rotor_thrust_range(vehicle)
    kept = [r for r in range(n) if r not in failed_set]
    for axes in (AXES_FULL, AXES_NO_YAW):
        use = list(kept)
        while len(use) >= len(axes):
            sub = B[np.ix_(axes, use)]
            if np.linalg.matrix_rank(sub, tol=1e-9) < len(axes):
                break
            pinv = np.linalg.pinv(sub)
            share = -pinv[:, 0]  # thrust per newton of collective (F_z is up-negative)
            top = float(np.max(share))
            if top <= 0.0:
                break
            weak = [use[k] for k in range(len(use)) if share[k] < SHARE_MIN * top]
            if weak:
                use = [r for r in use if r not in weak]
                continue
            if weight * top > HOVER_MARGIN * t_max:
                break
            alloc = np.zeros((n, 6))
            for k, r in enumerate(use):
                alloc[r, list(axes)] = pinv[k]
            return Reallocation(
                alloc,
                tuple(use),
                tuple(r for r in range(n) if r not in use),
                len(axes) == 4,
                True,
                weight * top / t_max,
                t_max / top,
            )
    alloc = vehicle.allocation().copy()
    for r in failed_set:
        alloc[r, :] = 0.0
    top = float(np.max(-alloc[:, 2])) if n else 0.0
    return Reallocation(
        alloc,
        tuple(kept),
        tuple(sorted(failed_set)),
        True,
        False,
        weight * top / t_max if top > 0.0 else math.inf,
        t_max / top if top > 0.0 else 0.0,
    )


class MotorFailures:
    """The two halves over the N rows of a stack (`sitl.control.rows.StackRows`): each step the
    detector watches every armed row (FD_ACT_EN); a flagged motor is removed from that row's
    allocation (CA_FAILURE_MODE 1: the first one only, as PX4) and its channel zeroed after the
    cascade (`rows.removed`); arming restores the vehicle's own B⁺. `check` answers with the
    STATUSTEXTs the stack announces, (row, text, severity)."""

    def __init__(self, vehicle: Vehicle, rows: StackRows) -> None:
        n = rows.count
        self.vehicle, self.rows = vehicle, rows
        self.detector = MotorFailureDetector(vehicle, n)
        self.channels = [r.channel for r in vehicle.mixer.rotors]
        self.failed: list[list[int]] = [[] for _ in range(n)]  # rotors flagged per row this flight
        self.reallocations: list[Reallocation | None] = [None] * n
        self.any_reallocated = False
        self.base_rotors = rows.rotors.copy()
        self.base_force_max = float(rows.vehicle[0, cascade.V_FORCE_MAX])
        self._not_watching = np.zeros(n, bool)  # the detector's rows when FD_ACT_EN is off: none

    def check(
        self, now: int, dt: float, sent: np.ndarray, speeds: np.ndarray, p: dict[str, float]
    ) -> list[tuple[int, str, Severity]]:
        """One detector step on the ESC telemetry `speeds` (N, rotors) rad/s against the commands
        last `sent` (N, channels); the texts of the motors flagged now (a wrong shape: nothing)."""
        speeds = speeds if speeds.dtype == np.float64 else speeds.astype(float)
        if speeds.shape != (self.rows.count, self.vehicle.rotor_count):
            return []
        watching = self.rows.armed if p["FD_ACT_EN"] >= 1 else self._not_watching
        limits = (p["FD_ACT_MOT_THR"], p["FD_ACT_MOT_SPD"], p["FD_ACT_MOT_TOUT"] * 1e-3)
        if not self.detector.step_rows(now, dt, sent, speeds, limits, watching):
            return []
        texts: list[tuple[int, str, Severity]] = []
        for row, rotor in zip(*np.nonzero(self.detector.flagged), strict=True):
            texts.extend(self._failed(int(row), int(rotor), p))
        return texts

    def _failed(self, row: int, rotor: int, p: dict[str, float]) -> list[tuple[int, str, Severity]]:
        """PX4 ControlAllocator::check_for_motor_failures with CA_FAILURE_MODE = 1: the first
        failed motor is removed from the effectiveness matrix and B⁺ recomputed (`reallocate`);
        later failures are reported, not handled (PX4 handles only the first)."""
        r = self.rows
        self.failed[row].append(rotor)
        motor = self.channels[rotor] + 1
        if p["CA_FAILURE_MODE"] < 1:
            return [(row, f"Motor {motor} failure detected", Severity.CRITICAL)]
        if self.reallocations[row] is not None:
            return [(row, f"Motor {motor} failure detected: not handled", Severity.CRITICAL)]
        a = reallocate(self.vehicle, [rotor])
        self.reallocations[row] = a
        self.any_reallocated = True
        r.no_yaw[row] = not a.yaw
        r.rotors[row, :, cascade.R_ALLOC : cascade.R_ALLOC + 6] = a.allocation
        r.vehicle[row, cascade.V_FORCE_MAX] = min(self.base_force_max, a.max_collective)
        for k in a.removed:
            r.removed[row, self.channels[k]] = True
        if not a.controllable:
            left = self.vehicle.rotor_count - 1
            return [(row, f"Motor {motor} failure: {left} rotors cannot hold attitude", Severity.CRITICAL)]
        motors = ",".join(str(self.channels[i] + 1) for i in a.used)
        return [(row, f"Motor {motor} failure detected, reallocating", Severity.CRITICAL),
                (row, f"Allocation on motors {motors}" + ("" if a.yaw else ", yaw uncontrolled"),
                 Severity.WARNING if a.yaw else Severity.CRITICAL)]  # fmt: skip

    def restore(self, row: int) -> None:
        """A new flight (arming): the vehicle's own B⁺ and a fresh detector."""
        r = self.rows
        r.rotors[row] = self.base_rotors[row]
        r.vehicle[row, cascade.V_FORCE_MAX] = self.base_force_max
        r.no_yaw[row] = False
        r.removed[row] = False
        self.reallocations[row] = None
        self.failed[row] = []
        mask = np.zeros(r.count, bool)
        mask[row] = True
        self.detector.reset(mask)
        self.any_reallocated = any(a is not None for a in self.reallocations)
