"""One vehicle's state derivative, in the stages of PX4 SIH: read actuators, forces and
torques, equations of motion (sensors are `sitl.sensors`, fed by this module's outputs).

Equations of motion (Newton–Euler, NED world, FRD body):

    ṗ = v
    v̇ = R(q) F_b / m + g e_down
    q̇ = ½ q ⊗ [0, ω]
    I ω̇ = M − ω × (I ω + h_r) − ḣ_r,   h_r = Σ I_r s_i Ω_i a_i          (seed 001, rotor terms)
    Ω̇_i = (Ω_target,i − Ω_i) / τ_up|down
    dSoC/dt = −I / C

where F_b and M sum thrust, H-force, body drag, drag torque and flapping (see `aero`, `rotor`).
"""

from __future__ import annotations

from sitl.model import layout as L
from sitl.model import params as P
from sitl.model.aero import body_drag, rotor_aero
from sitl.model.battery import rotor_power, terminal_state
from sitl.model.jit import njit, njit_inlined
from sitl.model.rigid_body import angular_acceleration, quaternion_rate, rotate_body_to_ned, rotate_ned_to_body
from sitl.model.rotor import motor_acceleration, speed_reference

ACTUATORS = 0  # commands are normalized actuator channels in [0, 1]
ROTOR_SPEEDS = 1  # commands are rotor speed references in rad/s


@njit
def read_actuators(commands, kind, vp, rp, j, omega_ref):
    """Stage 1: commands → per-rotor speed references (rad/s), through channel map and curve."""
    for i in range(omega_ref.shape[0]):
        if kind == ACTUATORS:
            omega_ref[i] = speed_reference(commands[int(rp[j, i, P.CHANNEL])], vp, rp, j, i)
        else:
            omega_ref[i] = min(max(commands[i], rp[j, i, P.SPEED_MIN]), rp[j, i, P.SPEED_MAX])


@njit_inlined
def derivative(y, omega_ref, wind_n, wind_e, wind_d, density, vp, rp, j, out):
    """Stages 2–3: write ẏ into `out`; return (specific force FRD, battery V, battery A).

    Inlined into its three callers in the integrators: as a call it took ~50 arguments (each
    array is passed as its fields), 5 times a vehicle-step; inlined the core step is ~7 % faster
    at N = 10,000 (pinned A/B; the same bits)."""
    n_rotors = omega_ref.shape[0]
    qw, qx, qy, qz = y[L.ATTITUDE], y[L.ATTITUDE + 1], y[L.ATTITUDE + 2], y[L.ATTITUDE + 3]
    p, q, r = y[L.BODY_RATE], y[L.BODY_RATE + 1], y[L.BODY_RATE + 2]
    soc = y[L.ROTOR_SPEED + n_rotors]
    has_battery = vp[j, P.BATTERY_ENABLED] != 0.0

    # --- stage 2: forces and torques (body frame) ---
    ux, uy, uz = rotate_ned_to_body(
        qw, qx, qy, qz, y[L.VELOCITY] - wind_n, y[L.VELOCITY + 1] - wind_e, y[L.VELOCITY + 2] - wind_d
    )
    rho_ratio = density / vp[j, P.DENSITY_REFERENCE] if vp[j, P.DENSITY_SCALING] != 0.0 else 1.0
    fx, fy, fz = body_drag(ux, uy, uz, vp, j)
    mx = my = mz = 0.0
    hx = hy = hz = 0.0
    shaft_power = 0.0
    for i in range(n_rotors):
        w = abs(y[L.ROTOR_SPEED + i])
        rx, ry, rz = rp[j, i, P.POSITION], rp[j, i, P.POSITION + 1], rp[j, i, P.POSITION + 2]
        ex, ey, ez = rp[j, i, P.AXIS], rp[j, i, P.AXIS + 1], rp[j, i, P.AXIS + 2]
        spin = rp[j, i, P.SPIN]
        # rotor-local air velocity v_loc = Rᵀ(v − wind) + ω × r
        lx = ux + (q * rz - r * ry)
        ly = uy + (r * rx - p * rz)
        lz = uz + (p * ry - q * rx)
        f_x, f_y, f_z, flap_x, flap_y, flap_z, static_thrust = rotor_aero(lx, ly, lz, w, rho_ratio, rp, j, i)
        fx += f_x
        fy += f_y
        fz += f_z
        # r × F, the drag torque −s k_m Ω² a opposing the spin, and blade flapping
        drag_torque = -spin * rp[j, i, P.EFFICIENCY] * rp[j, i, P.TORQUE_COEFFICIENT] * rho_ratio * w * w
        mx += (ry * f_z - rz * f_y) + drag_torque * ex + flap_x
        my += (rz * f_x - rx * f_z) + drag_torque * ey + flap_y
        mz += (rx * f_y - ry * f_x) + drag_torque * ez + flap_z
        spin_momentum = rp[j, i, P.ROTOR_INERTIA] * spin * y[L.ROTOR_SPEED + i]
        hx += spin_momentum * ex
        hy += spin_momentum * ey
        hz += spin_momentum * ez
        if has_battery:
            shaft_power += rotor_power(static_thrust, density, vp, rp, j, i)

    # --- motors: battery-limited speed targets, lag, and the reaction torque −ḣ_r ---
    volts, amps, speed_limit = 0.0, 0.0, 1.0
    out[L.ROTOR_SPEED + n_rotors] = 0.0
    if has_battery:
        volts, amps = terminal_state(soc, shaft_power, vp, j)
        speed_limit = volts / vp[j, P.BATTERY_FULL_VOLTAGE]
        out[L.ROTOR_SPEED + n_rotors] = -amps / vp[j, P.BATTERY_CAPACITY]
    for i in range(n_rotors):
        target = min(omega_ref[i], rp[j, i, P.SPEED_MAX] * speed_limit)
        w_dot = motor_acceleration(y[L.ROTOR_SPEED + i], target, rp, j, i)
        out[L.ROTOR_SPEED + i] = w_dot
        reaction = -rp[j, i, P.ROTOR_INERTIA] * rp[j, i, P.SPIN] * w_dot
        mx += reaction * rp[j, i, P.AXIS]
        my += reaction * rp[j, i, P.AXIS + 1]
        mz += reaction * rp[j, i, P.AXIS + 2]

    # --- stage 3: equations of motion ---
    m = vp[j, P.MASS]
    an, ae, ad = rotate_body_to_ned(qw, qx, qy, qz, fx / m, fy / m, fz / m)
    out[L.POSITION] = y[L.VELOCITY]
    out[L.POSITION + 1] = y[L.VELOCITY + 1]
    out[L.POSITION + 2] = y[L.VELOCITY + 2]
    out[L.VELOCITY] = an
    out[L.VELOCITY + 1] = ae
    out[L.VELOCITY + 2] = ad + vp[j, P.GRAVITY]
    dw, dx, dy, dz = quaternion_rate(qw, qx, qy, qz, p, q, r)
    out[L.ATTITUDE] = dw
    out[L.ATTITUDE + 1] = dx
    out[L.ATTITUDE + 2] = dy
    out[L.ATTITUDE + 3] = dz
    wx, wy, wz = angular_acceleration(vp, j, p, q, r, mx, my, mz, hx, hy, hz)
    out[L.BODY_RATE] = wx
    out[L.BODY_RATE + 1] = wy
    out[L.BODY_RATE + 2] = wz
    return fx / m, fy / m, fz / m, volts, amps
