"""The whole cascade for N vehicles in one compiled pass: position → velocity → acceleration →
thrust vector + yaw → attitude → body rate → angular acceleration → torque → rotors → commands.

Data are plain float64 arrays with named columns (the core's layout idea, `sitl.model.params`),
one row per vehicle, so a batch of N vehicles (a Monte-Carlo sweep) is the same call as one:

    estimate  (N, E_SIZE)  position, velocity, attitude wxyz, body rate
    setpoint  (N, S_SIZE)  target position (NaN = velocity-controlled), velocity (feed-forward or
                           setpoint), acceleration feed-forward, yaw, yaw rate, speed limits, flags;
                           then attitude wxyz, body rate, collective thrust for the rows whose
                           flags skip the outer loops (below)
    gains     (N, G_SIZE)  the parameters in the cascade's units (`sitl.control.parameters`)
    vehicle   (N, V_SIZE)  mass, inertia, rotor and command-curve constants (`vehicle_row`)
    rotors    (N, R, 7)    B⁺ rows (6) and channel per rotor
    state     (N, X_SIZE)  integrators and derivative filters (zeros to start)
    → actuators (N, C) in [0, 1], diagnostics (N, D_SIZE)

Where the loop is entered is a row's flags, as PX4's vehicle_control_mode picks which of
mc_pos_control / mc_att_control / mc_rate_control run (issue 15):

    no flag        position/velocity/acceleration → attitude → rate (Position, Hold, Mission, …)
    FLAG_ATTITUDE  attitude S_ATTITUDE + collective S_THRUST → rate (PX4 Stabilized; offboard
                   SET_ATTITUDE_TARGET with an attitude); S_YAW_RATE is the yaw-rate feed-forward
                   about world z (PX4 yaw_sp_move_rate); with FLAG_RATE_FF S_BODY_RATE is added to
                   the attitude loop's rate setpoint
    FLAG_RATES     body rate S_BODY_RATE + collective S_THRUST (PX4 Acro; SET_ATTITUDE_TARGET with
                   rates only)
    FLAG_ACC_XY    the full cascade, but horizontally S_ACCEL x, y is the acceleration itself (no
                   velocity P/I/D): PX4 Altitude mode's stick tilt (FlightTaskManualAltitude sets
                   only the acceleration in xy); the vertical axis is flown as usual

S_THRUST is PX4's normalised collective (vehicle_attitude_setpoint.thrust_body z, sign dropped,
0…1): like PX4's control allocation with THR_MDL_FAC = 0 it is the actuator command every rotor
would get, so the vehicle's hover command (MPC_THR_HOVER, 0.707 for iris) hovers; the cascade turns
it into newtons through the vehicle's own command curve. In these rows the velocity integrator is
held at zero (a later position-mode row starts clean) and the velocity/acceleration diagnostics are
NaN (not controlled, as PX4's vehicle_local_position_setpoint).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.control.allocation import (
    SAT_ROLL_PITCH,
    SAT_THRUST_DOWN,
    SAT_THRUST_UP,
    SAT_YAW,
    allocate,
    rotor_thrust_range,
    thrust_to_command,
)
from sitl.control.attitude import attitude_to_rate, body_z, thrust_to_attitude
from sitl.control.position import acceleration_to_specific_force, position_to_velocity, velocity_to_acceleration
from sitl.control.rate import acceleration_to_torque, rate_to_acceleration
from sitl.model.jit import njit
from sitl.model.quaternion import yaw_of
from sitl.model.rotor import CURVES, command_to_speed
from sitl.vehicle import Vehicle

# estimate columns
E_POSITION, E_VELOCITY, E_ATTITUDE, E_RATE, E_SIZE = 0, 3, 6, 10, 13

# setpoint columns
S_POSITION, S_VELOCITY, S_ACCEL = 0, 3, 6
S_YAW, S_YAW_RATE, S_SPEED_XY, S_SPEED_UP, S_SPEED_DOWN, S_FLAGS = 9, 10, 11, 12, 13, 14
FLAG_IDLE = 1  # armed on the ground: rotors at idle, loops reset
FLAG_GROUNDED = 2  # commanding but still in ground contact: integrators held at zero
# manual and attitude offboard (issue 15): appended columns, flags that skip the outer loops
S_ATTITUDE, S_BODY_RATE, S_THRUST = 15, 19, 22  # wxyz body → NED; rad/s FRD; normalised collective 0…1
S_SIZE = 23
FLAG_ATTITUDE = 4  # track S_ATTITUDE with collective S_THRUST (no position/velocity loops)
FLAG_RATES = 8  # track S_BODY_RATE with collective S_THRUST (no attitude loop either)
FLAG_RATE_FF = 16  # with FLAG_ATTITUDE: S_BODY_RATE is a body-rate feed-forward
FLAG_ACC_XY = 32  # horizontal velocity loop off: S_ACCEL x, y is the acceleration (PX4 Altitude mode)

# gain columns (units: see sitl.control.parameters)
G_RATE = 0  # 3 × 4 block: roll, pitch, yaw × P, I, D, FF
G_ROLL_P, G_PITCH_P, G_YAW_P, G_YAW_WEIGHT = 12, 13, 14, 15
G_RATE_MAX_RP, G_RATE_MAX_YAW, G_RATE_INT_LIM, G_DTERM_CUTOFF = 16, 17, 18, 19
G_XY_P, G_Z_P = 20, 21
G_XY_VEL_P, G_XY_VEL_I, G_XY_VEL_D, G_Z_VEL_P, G_Z_VEL_I, G_Z_VEL_D = 22, 23, 24, 25, 26, 27
G_VEL_INT_LIM, G_ACC_XY, G_ACC_Z, G_TILT_MAX, G_THR_MIN, G_THR_MAX, G_VEL_D_CUTOFF = 28, 29, 30, 31, 32, 33, 34
G_MOTOR_LEAD, G_DRAG_FF = 35, 36
G_SIZE = 37

# vehicle columns
V_MASS, V_GRAVITY, V_INERTIA, V_KF = 0, 1, 2, 11
V_CURVE, V_SCALE, V_OFFSET, V_EXPO, V_SPEED_MIN, V_SPEED_MAX = 12, 13, 14, 15, 16, 17
V_THRUST_MIN, V_THRUST_MAX, V_FORCE_MAX, V_TAU, V_DRAG_XY, V_DRAG_Z = 18, 19, 20, 21, 22, 23
V_SIZE = 24
R_ALLOC, R_CHANNEL, R_SIZE = 0, 6, 7

# controller state columns
X_VEL_I, X_VEL_PREV, X_VEL_DOT = 0, 3, 6
X_RATE_I, X_RATE_PREV, X_RATE_DOT = 9, 12, 15
X_SAT, X_STARTED = 18, 19
X_OMEGA_PREV = 20  # up to 12 rotors: last rotor-speed demand (motor-lag lead)
MAX_ROTORS = 12
X_SIZE = X_OMEGA_PREV + MAX_ROTORS

# diagnostics columns
D_VEL_SP, D_ACC_SP, D_ATTITUDE_SP, D_RATE_SP, D_THRUST, D_ALPHA_SP, D_SAT = 0, 3, 6, 10, 13, 14, 17
D_SIZE = 18


def vehicle_row(vehicle: Vehicle) -> tuple[np.ndarray, np.ndarray]:
    """The (V_SIZE,) constants and (R, R_SIZE) rotor rows of one vehicle for `cascade`."""
    if vehicle.rotor_count > MAX_ROTORS:
        raise ValueError(f"the controller flies ≤ {MAX_ROTORS} rotors; {vehicle.name} has {vehicle.rotor_count}")
    v = np.zeros(V_SIZE)
    v[V_MASS] = vehicle.mass
    v[V_GRAVITY] = vehicle.gravity
    v[V_INERTIA : V_INERTIA + 9] = vehicle.inertia.ravel()
    v[V_KF] = vehicle.rotor.thrust_coefficient
    c = vehicle.command
    v[V_CURVE] = CURVES[c.curve]
    v[V_SCALE], v[V_OFFSET], v[V_EXPO] = c.scale, c.offset, c.expo
    v[V_SPEED_MIN], v[V_SPEED_MAX] = vehicle.rotor.speed_min, vehicle.rotor.speed_max
    t_min, t_max = rotor_thrust_range(vehicle)
    v[V_THRUST_MIN], v[V_THRUST_MAX] = t_min, t_max
    alloc = vehicle.allocation()
    v[V_FORCE_MAX] = vehicle.max_thrust()
    v[V_TAU] = vehicle.rotor.time_constant_up
    # linear rotor drag at hover speed, m/s² per m/s (the aero model's −Ω diag(k_d, k_d, k_z) v per rotor)
    omega = float(np.sum(vehicle.hover_speeds()))
    v[V_DRAG_XY] = omega * vehicle.aero.rotor_drag / vehicle.mass
    v[V_DRAG_Z] = omega * vehicle.aero.inflow_drag / vehicle.mass
    rotors = np.zeros((vehicle.rotor_count, R_SIZE))
    rotors[:, R_ALLOC : R_ALLOC + 6] = alloc
    rotors[:, R_CHANNEL] = [r.channel for r in vehicle.mixer.rotors]
    return v, rotors


@njit
def _lowpass(previous: float, value: float, dt: float, cutoff_hz: float) -> float:
    if cutoff_hz <= 0.0:
        return value
    k = dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
    return previous + k * (value - previous)


@njit
def collective_thrust(command: float, vehicle: np.ndarray, rotor_count: int) -> float:
    """Newtons along body z for PX4's normalised collective `command` (0…1, clipped): every rotor at
    that actuator command through the vehicle's command curve (PX4's allocation with THR_MDL_FAC
    = 0). A non-finite command asks for the assumed weight, m·g."""
    if not math.isfinite(command):
        return vehicle[V_MASS] * vehicle[V_GRAVITY]
    omega = command_to_speed(
        min(max(command, 0.0), 1.0),
        vehicle[V_CURVE],
        vehicle[V_SCALE],
        vehicle[V_OFFSET],
        vehicle[V_EXPO],
        vehicle[V_SPEED_MIN],
        vehicle[V_SPEED_MAX],
    )
    return rotor_count * vehicle[V_KF] * omega * omega


@njit
def _attitude_setpoint(sp: np.ndarray, q: np.ndarray) -> tuple[float, float, float, float]:
    """S_ATTITUDE normalised; a non-finite or zero quaternion levels the vehicle at its heading."""
    w, x, y, z = sp[S_ATTITUDE], sp[S_ATTITUDE + 1], sp[S_ATTITUDE + 2], sp[S_ATTITUDE + 3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n < 1e-6:
        return thrust_to_attitude(0.0, 0.0, -1.0, yaw_of(q[0], q[1], q[2], q[3]))
    return w / n, x / n, y / n, z / n


@njit
def cascade(
    estimate: np.ndarray,
    setpoint: np.ndarray,
    gains: np.ndarray,
    vehicle: np.ndarray,
    rotors: np.ndarray,
    state: np.ndarray,
    dt: float,
    actuators: np.ndarray,
    diag: np.ndarray,
) -> None:
    """One control step for each of N vehicles (rows); writes `actuators`, `state`, `diag`."""
    n = estimate.shape[0]
    nr = rotors.shape[1]
    vel_sp = np.empty(3)
    acc_sp = np.empty(3)
    force = np.empty(3)
    rate_sp = np.empty(3)
    alpha = np.empty(3)
    torque = np.empty(3)
    thrusts = np.empty(nr)
    for j in range(n):
        est, sp, g, v, x = estimate[j], setpoint[j], gains[j], vehicle[j], state[j]
        flags = int(sp[S_FLAGS])
        pos = est[E_POSITION : E_POSITION + 3]
        vel = est[E_VELOCITY : E_VELOCITY + 3]
        q = est[E_ATTITUDE : E_ATTITUDE + 4]
        rate = est[E_RATE : E_RATE + 3]
        ok = True
        for k in range(E_SIZE):
            if not math.isfinite(est[k]):
                ok = False
        if (flags & FLAG_IDLE) or not ok:
            for k in range(X_SIZE):
                x[k] = 0.0
            for k in range(D_SIZE):
                diag[j, k] = 0.0
            for r in range(nr):
                actuators[j, int(rotors[j, r, R_CHANNEL])] = 0.0
            continue
        if x[X_STARTED] == 0.0:
            for k in range(3):
                x[X_VEL_PREV + k] = vel[k]
                x[X_RATE_PREV + k] = rate[k]
            x[X_STARTED] = 1.0
        grounded = (flags & FLAG_GROUNDED) != 0
        sat = int(x[X_SAT])
        # derivative estimates (filtered differences of the measurement)
        for k in range(3):
            x[X_VEL_DOT + k] = _lowpass(x[X_VEL_DOT + k], (vel[k] - x[X_VEL_PREV + k]) / dt, dt, g[G_VEL_D_CUTOFF])
            x[X_VEL_PREV + k] = vel[k]
            x[X_RATE_DOT + k] = _lowpass(x[X_RATE_DOT + k], (rate[k] - x[X_RATE_PREV + k]) / dt, dt, g[G_DTERM_CUTOFF])
            x[X_RATE_PREV + k] = rate[k]
        if grounded:
            for k in range(3):
                x[X_VEL_I + k] = 0.0
                x[X_RATE_I + k] = 0.0
        attitude_mode = (flags & FLAG_ATTITUDE) != 0
        rates_mode = (flags & FLAG_RATES) != 0
        force_flags = 0
        if rates_mode or attitude_mode:
            # PX4 Stabilized / Acro / attitude offboard: the outer loops do not run
            for k in range(3):
                x[X_VEL_I + k] = 0.0
                vel_sp[k] = math.nan
                acc_sp[k] = math.nan
            collective = collective_thrust(sp[S_THRUST], v, nr)
            if rates_mode:
                qd = (q[0], q[1], q[2], q[3])
                for k in range(3):
                    r_k = sp[S_BODY_RATE + k]
                    rate_sp[k] = r_k if math.isfinite(r_k) else 0.0
            else:
                qd = _attitude_setpoint(sp, q)
        else:
            # position → velocity → acceleration → specific force
            position_to_velocity(
                sp[S_POSITION : S_POSITION + 3],
                sp[S_VELOCITY : S_VELOCITY + 3],
                pos,
                g[G_XY_P],
                g[G_Z_P],
                g[G_ACC_XY],
                g[G_ACC_Z],
                sp[S_SPEED_XY],
                sp[S_SPEED_UP],
                sp[S_SPEED_DOWN],
                vel_sp,
            )
            freeze_xy = grounded or (sat & 16) != 0
            freeze_z = grounded or (sat & 32) != 0
            velocity_to_acceleration(
                vel_sp,
                vel,
                sp[S_ACCEL : S_ACCEL + 3],
                x[X_VEL_I : X_VEL_I + 3],
                x[X_VEL_DOT : X_VEL_DOT + 3],
                g[G_XY_VEL_P],
                g[G_XY_VEL_I],
                g[G_XY_VEL_D],
                g[G_Z_VEL_P],
                g[G_Z_VEL_I],
                g[G_Z_VEL_D],
                g[G_VEL_INT_LIM],
                dt,
                freeze_xy,
                freeze_z,
                acc_sp,
            )
            if flags & FLAG_ACC_XY:
                for k in range(2):
                    a_k = sp[S_ACCEL + k]
                    acc_sp[k] = a_k if math.isfinite(a_k) else 0.0
                    x[X_VEL_I + k] = 0.0
                    vel_sp[k] = 0.0  # no horizontal velocity setpoint (no drag feed-forward for it either)
            # rotor-drag feed-forward at the velocity setpoint (Faessler, Franchi & Scaramuzza, RA-L 2018):
            # without it the integrator has to learn the drag of every cruise speed and unlearn it on arrival
            # The drag acts in the rotor plane (body x–y, k_d) and along the axis (k_z), so it is formed in
            # the body frame at the current attitude: tilted forward, part of it lifts.
            drag = g[G_DRAG_FF]
            if drag > 0.0:
                w_, x_, y_, z_ = q[0], q[1], q[2], q[3]
                r00, r01, r02 = 1 - 2 * (y_ * y_ + z_ * z_), 2 * (x_ * y_ - w_ * z_), 2 * (x_ * z_ + w_ * y_)
                r10, r11, r12 = 2 * (x_ * y_ + w_ * z_), 1 - 2 * (x_ * x_ + z_ * z_), 2 * (y_ * z_ - w_ * x_)
                r20, r21, r22 = 2 * (x_ * z_ - w_ * y_), 2 * (y_ * z_ + w_ * x_), 1 - 2 * (x_ * x_ + y_ * y_)
                bx_ = drag * v[V_DRAG_XY] * (r00 * vel_sp[0] + r10 * vel_sp[1] + r20 * vel_sp[2])
                by_ = drag * v[V_DRAG_XY] * (r01 * vel_sp[0] + r11 * vel_sp[1] + r21 * vel_sp[2])
                bz_ = drag * v[V_DRAG_Z] * (r02 * vel_sp[0] + r12 * vel_sp[1] + r22 * vel_sp[2])
                acc_sp[0] += r00 * bx_ + r01 * by_ + r02 * bz_
                acc_sp[1] += r10 * bx_ + r11 * by_ + r12 * bz_
                acc_sp[2] += r20 * bx_ + r21 * by_ + r22 * bz_
            if flags & FLAG_ACC_XY:
                vel_sp[0] = math.nan  # reported as not controlled
                vel_sp[1] = math.nan
            mass = v[V_MASS]
            f_max = v[V_FORCE_MAX] / mass
            force_flags = acceleration_to_specific_force(
                acc_sp, v[V_GRAVITY], g[G_TILT_MAX], g[G_THR_MIN] * f_max, g[G_THR_MAX] * f_max, force
            )
            # thrust vector + yaw → attitude
            yaw = sp[S_YAW]
            if not math.isfinite(yaw):
                yaw = yaw_of(q[0], q[1], q[2], q[3])
            qd = thrust_to_attitude(force[0], force[1], force[2], yaw)
            # collective: the specific force projected on the current thrust axis (Lee et al. 2010)
            bx, by, bz = body_z(q[0], q[1], q[2], q[3])
            collective = mass * max(-(force[0] * bx + force[1] * by + force[2] * bz), 0.0)
        if not rates_mode:
            # attitude → rate (the position path's thrust vector + yaw, or the attitude row's own)
            attitude_to_rate(
                q,
                qd,
                sp[S_YAW_RATE],
                g[G_ROLL_P],
                g[G_PITCH_P],
                g[G_YAW_P],
                g[G_YAW_WEIGHT],
                g[G_RATE_MAX_RP],
                g[G_RATE_MAX_YAW],
                rate_sp,
            )
            if attitude_mode and flags & FLAG_RATE_FF:
                for k in range(3):
                    r_k = sp[S_BODY_RATE + k]
                    if math.isfinite(r_k):
                        rate_sp[k] += r_k
        rate_gains = g[G_RATE : G_RATE + 12].reshape((3, 4))
        rate_to_acceleration(
            rate_sp,
            rate,
            x[X_RATE_I : X_RATE_I + 3],
            x[X_RATE_DOT : X_RATE_DOT + 3],
            rate_gains,
            g[G_RATE_INT_LIM],
            dt,
            grounded or (sat & SAT_ROLL_PITCH) != 0,
            grounded or (sat & SAT_YAW) != 0,
            alpha,
        )
        inertia = v[V_INERTIA : V_INERTIA + 9].reshape((3, 3))
        acceleration_to_torque(alpha, rate, inertia, torque)
        alloc_flags = allocate(
            collective,
            torque[0],
            torque[1],
            torque[2],
            rotors[j, :, R_ALLOC : R_ALLOC + 6],
            v[V_THRUST_MIN],
            v[V_THRUST_MAX],
            thrusts,
        )
        lead = g[G_MOTOR_LEAD] * v[V_TAU]
        for r in range(nr):
            omega = math.sqrt(thrusts[r] / v[V_KF])
            demand = omega
            if lead > 0.0 and x[X_STARTED] > 1.0:
                # first-order motor-lag inversion: ask ahead by τ·Ω̇ (bounded by the curve's range)
                demand = omega + lead * (omega - x[X_OMEGA_PREV + r]) / dt
            x[X_OMEGA_PREV + r] = omega
            demand = min(max(demand, 0.0), v[V_SPEED_MAX])
            u = thrust_to_command(
                v[V_KF] * demand * demand,
                v[V_KF],
                v[V_CURVE],
                v[V_SCALE],
                v[V_OFFSET],
                v[V_EXPO],
                v[V_SPEED_MIN],
                v[V_SPEED_MAX],
            )
            actuators[j, int(rotors[j, r, R_CHANNEL])] = u
        x[X_STARTED] = 2.0
        # saturation memory for next step's anti-windup: 16 horizontal, 32 vertical
        sat_next = alloc_flags & (SAT_ROLL_PITCH | SAT_YAW)
        if force_flags & 1:
            sat_next |= 16
        if (force_flags & 2) or (alloc_flags & (SAT_THRUST_UP | SAT_THRUST_DOWN)):
            sat_next |= 32
        x[X_SAT] = float(sat_next)
        d = diag[j]
        for k in range(3):
            d[D_VEL_SP + k] = vel_sp[k]
            d[D_ACC_SP + k] = acc_sp[k]
            d[D_RATE_SP + k] = rate_sp[k]
            d[D_ALPHA_SP + k] = alpha[k]
        d[D_ATTITUDE_SP], d[D_ATTITUDE_SP + 1], d[D_ATTITUDE_SP + 2], d[D_ATTITUDE_SP + 3] = qd
        d[D_THRUST] = collective
        d[D_SAT] = float(sat_next)
