"""A self-contained demonstration flight of the core: take off, hold an altitude, land.

Only collective thrust is controlled (a PD loop on altitude through the vehicle's own command
curve); with equal commands on a symmetric vehicle the attitude stays level by itself. The
full cascaded flight controller is `sitl.control` (standalone vehicle); this exists so that
`sitl run` with no autopilot attached shows the physics working out of the box.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sitl.world import World


@dataclass(frozen=True)
class Sample:
    time_s: float
    altitude_m: float
    climb_rate_ms: float
    rotor_speed: float
    battery_voltage: float
    battery_current: float
    state_of_charge: float
    landed: bool
    baro_altitude_m: float  # what the barometer says, above home
    gps_altitude_m: float  # what the GPS says, above home


def altitude_profile(t: float, hold_m: float, duration_s: float) -> float:
    """Target altitude: climb at 1 m/s to `hold_m`, hold, descend at 0.7 m/s near the end."""
    descend_at = duration_s - hold_m / 0.7 - 2.0
    if t < descend_at:
        return min(hold_m, max(0.0, t - 1.0))
    return max(-0.5, hold_m - 0.7 * (t - descend_at))


def fly(world: World, duration_s: float = 20.0, hold_m: float = 5.0, every_s: float = 1.0) -> Iterator[Sample]:
    """Fly vehicle 0 of `world` through `altitude_profile`, yielding a sample every `every_s`.

    The altitude loop closes on truth; the sensors run alongside and are reported."""
    sim = world.sim
    home = world.environment.home.altitude_m
    baro = gps = float("nan")
    vehicle = sim.vehicle
    n = vehicle.rotor_count
    weight = vehicle.mass * vehicle.gravity
    up = -np.array([r.axis[2] for r in vehicle.mixer.rotors])
    steps = round(duration_s * 1e6 / sim.dt_us)
    report = max(1, round(every_s * 1e6 / sim.dt_us))
    for k in range(1, steps + 1):
        t = sim.time_us * 1e-6
        altitude = -float(sim.state.position[0, 2])
        climb = -float(sim.state.velocity[0, 2])
        accel = 4.0 * (altitude_profile(t, hold_m, duration_s) - altitude) - 4.0 * climb
        thrust = max(0.0, weight + vehicle.mass * accel) / float(np.sum(up))
        omega = np.sqrt(thrust / vehicle.rotor.thrust_coefficient)
        command = np.clip(vehicle.command_for_speed(np.full(n, omega)), 0.0, 1.0)
        actuators = np.zeros(vehicle.channel_count)
        actuators[[r.channel for r in vehicle.mixer.rotors]] = command
        readings = world.step(actuators=actuators)
        if readings.baro and readings.baro[0] is not None:
            baro = float(readings.baro[0].pressure_altitude_m[0]) - home
        if readings.gps is not None:
            gps = float(readings.gps.alt_msl_m[0]) - home
        if k % report == 0 or k == steps:
            yield Sample(
                time_s=sim.time_us * 1e-6,
                altitude_m=-float(sim.state.position[0, 2]) + 0.0,
                climb_rate_ms=-float(sim.state.velocity[0, 2]) + 0.0,
                rotor_speed=float(np.mean(sim.state.rotor_speed[0])),
                battery_voltage=float(sim.outputs.battery_voltage[0]),
                battery_current=float(sim.outputs.battery_current[0]),
                state_of_charge=float(sim.state.state_of_charge[0]),
                landed=bool(sim.state.landed[0]),
                baro_altitude_m=baro,
                gps_altitude_m=gps,
            )
