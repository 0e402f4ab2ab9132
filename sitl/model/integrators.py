"""Fixed-step integration of a batch of vehicles: the compiled core's one entry point.

One step of dt holds the commands (zero-order hold, as an autopilot's output between two
control cycles), splits dt into `substeps` physics steps of classic RK4 (default) or
semi-implicit Euler, renormalises the quaternion and resolves ground contact after each, then
evaluates the outputs (specific force, battery) at the final state. Each vehicle's arithmetic
is the same sequence whether it is alone or one of 10,000, so a batch is bit-identical to
single runs; `sitl.model.run_batch` splits large batches across threads.
"""

from __future__ import annotations

import numpy as np

from sitl.model import layout as L
from sitl.model import params as P
from sitl.model.dynamics import derivative, read_actuators
from sitl.model.ground import impact_specific_force, resting_specific_force, touch_down
from sitl.model.jit import njit
from sitl.model.rigid_body import quaternion_rate

RK4 = 0
SEMI_IMPLICIT_EULER = 1
METHODS = {"rk4": RK4, "semi-implicit-euler": SEMI_IMPLICIT_EULER}

# Work rows per vehicle: k1..k4, the RK4 stage point, and the rotor speed references.
WORK_ROWS = 6


@njit
def _hold_rigid(k):
    for m in range(L.RIGID):
        k[m] = 0.0


@njit
def _normalize_quaternion(y):
    a = L.ATTITUDE
    n = np.sqrt(y[a] * y[a] + y[a + 1] * y[a + 1] + y[a + 2] * y[a + 2] + y[a + 3] * y[a + 3])
    for m in range(4):
        y[a + m] /= n


@njit
def _rk4(y, landed, omega_ref, wn, we, wd, rho, vp, rp, j, h, work):
    """One RK4 physics step in place; returns whether the vehicle is held by the ground.

    The four stages are one loop, so the (inlined) derivative is compiled once here, not four
    times; k_s is evaluated at y + c_s h k_(s−1), c = (½, ½, 1)."""
    mid = work[4]
    n = y.shape[0]
    held = False
    for s in range(4):
        k = work[s]
        derivative(y if s == 0 else mid, omega_ref, wn, we, wd, rho, vp, rp, j, k)
        if s == 0:
            held = landed and k[L.VELOCITY + 2] >= 0.0  # lift off once the free acceleration points up
        if held:
            _hold_rigid(k)
        if s < 3:
            c = 1.0 if s == 2 else 0.5
            for m in range(n):
                mid[m] = y[m] + c * h * k[m]
    k1, k2, k3, k4 = work[0], work[1], work[2], work[3]
    for m in range(n):
        y[m] += h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
    return held


@njit
def _semi_implicit_euler(y, landed, omega_ref, wn, we, wd, rho, vp, rp, j, h, work):
    """Velocities first, then positions and attitude from the new velocities."""
    k = work[0]
    derivative(y, omega_ref, wn, we, wd, rho, vp, rp, j, k)
    held = landed and k[L.VELOCITY + 2] >= 0.0
    if held:
        _hold_rigid(k)
    for m in range(L.VELOCITY, L.VELOCITY + 3):
        y[m] += h * k[m]
    for m in range(L.BODY_RATE, y.shape[0]):
        y[m] += h * k[m]
    for m in range(3):
        y[L.POSITION + m] += h * y[L.VELOCITY + m]
    a = L.ATTITUDE
    b = L.BODY_RATE
    dw, dx, dy, dz = quaternion_rate(y[a], y[a + 1], y[a + 2], y[a + 3], y[b], y[b + 1], y[b + 2])
    y[a] += h * dw
    y[a + 1] += h * dx
    y[a + 2] += h * dy
    y[a + 3] += h * dz
    return held


@njit
def step_vehicle(y, landed, commands, kind, wn, we, wd, rho, vp, rp, j, dt, substeps, method, work, outputs):
    """Advance one vehicle by dt; write (specific force xyz, volts, amps) into `outputs`."""
    n_rotors = rp.shape[1]
    omega_ref = work[5, :n_rotors]
    read_actuators(commands, kind, vp, rp, j, omega_ref)
    was_landed = landed
    vn0, ve0, vd0 = y[L.VELOCITY], y[L.VELOCITY + 1], y[L.VELOCITY + 2]
    h = dt / substeps
    for _ in range(substeps):
        if method == RK4:
            held = _rk4(y, landed, omega_ref, wn, we, wd, rho, vp, rp, j, h, work)
        else:
            held = _semi_implicit_euler(y, landed, omega_ref, wn, we, wd, rho, vp, rp, j, h, work)
        _normalize_quaternion(y)
        soc = L.ROTOR_SPEED + n_rotors
        y[soc] = min(max(y[soc], 0.0), 1.0)
        landed = held or touch_down(y, vp, j)
    sfx, sfy, sfz, volts, amps = derivative(y, omega_ref, wn, we, wd, rho, vp, rp, j, work[0])
    if landed and not was_landed:
        # the touchdown stopped the vehicle within this step: report the step's mean specific
        # force, (Δv/dt − g) in the body, so an autopilot integrating the IMU sees the impulse
        # (with the resting value its velocity estimate kept descending into the ground)
        sfx, sfy, sfz = impact_specific_force(y, vn0, ve0, vd0, dt, vp[j, P.GRAVITY])
    elif landed and work[0][L.VELOCITY + 2] >= 0.0:
        sfx, sfy, sfz = resting_specific_force(y, vp[j, P.GRAVITY])
    outputs[0] = sfx
    outputs[1] = sfy
    outputs[2] = sfz
    outputs[3] = volts
    outputs[4] = amps
    return landed


@njit
def step_batch(state, landed, commands, kind, wind, density, vp, rp, dt, substeps, method, work, outputs, start, stop):
    """Advance vehicles start…stop−1 of the batch by dt in place (the GIL is released).

    state (N, row), landed (N,) bool, commands (N, C), wind (N|1, 3) NED m/s, density (N|1,)
    kg/m³, vp/rp (`sitl.model.params`) with leading axis N or 1, work (N, WORK_ROWS, row), outputs (N, 5).
    """
    # row strides: 0 where one row is shared by every vehicle
    sj = 0 if vp.shape[0] == 1 else 1
    sw = 0 if wind.shape[0] == 1 else 1
    sd = 0 if density.shape[0] == 1 else 1
    for i in range(start, stop):
        j = i * sj
        w = i * sw
        d = i * sd
        landed[i] = step_vehicle(
            state[i],
            landed[i],
            commands[i],
            kind,
            wind[w, 0],
            wind[w, 1],
            wind[w, 2],
            density[d],
            vp,
            rp,
            j,
            dt,
            substeps,
            method,
            work[i],
            outputs[i],
        )


@njit
def accept_commands(new, held, lo, hi):
    """Copy each all-finite row of `new` into `held`, clipped to [lo, hi]; leave the others.

    Returns how many rows were refused (a NaN or inf anywhere in the row).
    """
    return accept_rows(new, held, lo, hi, 0, new.shape[0])


@njit
def accept_rows(new, held, lo, hi, start, stop):
    """`accept_commands` for rows start…stop−1 (a batch split over threads)."""
    refused = 0
    for i in range(start, stop):
        finite = True
        for c in range(new.shape[1]):
            if not np.isfinite(new[i, c]):
                finite = False
        if not finite:
            refused += 1
            continue
        for c in range(new.shape[1]):
            held[i, c] = min(max(new[i, c], lo), hi)
    return refused


@njit
def all_finite(values):
    """True when no element of `values` is NaN or ±inf (the shell's check of inputs it passes on)."""
    for x in values.flat:  # noqa: SIM110 (numba compiles no generator expressions)
        if not np.isfinite(x):
            return False
    return True

