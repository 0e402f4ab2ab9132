"""The world's step as one compiled call (`sitl.world_kernel`) gives the Python route's bits."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sitl.env import EnvironmentConfig
from sitl.env.wind import WindConfig
from sitl.world import World


def _arrays_of(sample: Any) -> list[np.ndarray]:
    """A sensor sample's arrays (its slots that hold one), in slot order."""
    return [getattr(sample, f) for f in sample.__slots__ if isinstance(getattr(sample, f), np.ndarray)]


def _values(world: World) -> list[np.ndarray]:
    """Every number a step leaves: the state, the core's outputs, every sample's arrays."""
    r = world.readings
    out = [world.state.array.copy(), world.sim.output_array.copy(), np.array([world.time_us])]
    for group in (r.imu, r.baro, r.mag):
        for s in group:
            if s is not None:
                out += [np.ravel(a) for a in _arrays_of(s)]
                out.append(np.array([s.time_us]))
    if r.gps is not None:
        out += [np.ravel(r.gps.lat_deg), np.ravel(r.gps.position_ned), np.ravel(r.gps.velocity_ned)]
    return out


def _fly(compiled: bool, count: int, steps: int, **world: Any) -> tuple[list[np.ndarray], dict[str, int], int]:
    w = World("iris", count, seed=list(range(7, 7 + count)), **world)
    w.compiled = compiled
    w.reset(position=[0.0, 0.0, -10.0], rotor_speed=w.vehicle.hover_speeds())
    hover = np.tile(w.vehicle.hover_commands(), (count, 1))
    values: list[np.ndarray] = []
    for k in range(steps):
        commands = hover * (1.0 + 0.05 * np.sin(k / 15.0))
        if k == 300:
            commands[count - 1, 2] = np.nan  # a refused row: held, counted, on both routes
        if k % 11 == 0:
            w.step(actuators=commands.tolist())  # not a float64 array: the converting route
        elif 400 <= k < 450:
            w.step(rotor_speeds=np.tile(w.vehicle.hover_speeds(), (count, 1)) * 0.99)
        elif k % 5 == 0:
            w.step(actuators=commands[0] if count == 1 else np.asfortranarray(commands))  # (C,) for one; F order
        else:
            w.step(actuators=commands)
        if k == 250:  # new state arrays behind the world's back (and the clock at 0: the sensors
            w.sim.reset(position=[1.0, 2.0, -5.0])  # sample again 1 s later, from k = 500)
        values += _values(w)
    return values, dict(w.sim.rejections.counts), w.compiled_steps


@pytest.mark.parametrize("count", [1, 3, 300])  # 300: the batch split over the CPU threads
def test_the_compiled_step_gives_the_python_routes_bits(count: int) -> None:
    env = EnvironmentConfig(wind=WindConfig(velocity=(3.0, -1.0, 0.0), turbulence_w20=4.0))
    steps = 1200 if count < 300 else 800
    compiled, refused, taken = _fly(True, count, steps, environment=env)
    python, refused_python, none = _fly(False, count, steps, environment=env)
    assert none == 0
    # most steps take the kernel (the field lookups' too): not the converted commands (1 in 11);
    # counted since the outside reset, which made a new plan
    assert taken >= (steps - 251) * 0.85
    assert refused == refused_python and sum(refused.values()) == 1
    assert len(compiled) == len(python)
    for a, b in zip(compiled, python, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_world_the_kernel_cannot_take_uses_the_python_route() -> None:
    two_imus = World("iris", overrides={"sensors": {"imu": {"instances": 2}}})
    vibrating = World("iris", overrides={"sensors": {"imu": {"vibration_accel": 0.5}}})
    no_mag = World("iris", overrides={"sensors": {"mag": {"enabled": False}}})
    for w in (two_imus, vibrating, no_mag):
        for _ in range(5):
            w.step(actuators=w.vehicle.hover_commands()[None, :])
        assert w.time_us == 5 * w.sim.dt_us and w.compiled_steps == 0
    assert len(two_imus.readings.imu) == 2 and two_imus.readings.imu[1] is not None


def test_readings_built_late_or_never_are_the_samples_of_their_step() -> None:
    """`advance` builds no Readings; read later (or at some steps only) they are the Python
    route's of that step, and samples kept from an earlier step are not overwritten by the
    output arrays' reuse (a sample nobody read is the one whose array a later sample reuses)."""
    lazy, eager = World("iris", seed=3), World("iris", seed=3)
    eager.compiled = False
    for w in (lazy, eager):
        w.reset(position=[0.0, 0.0, -10.0], rotor_speed=w.vehicle.hover_speeds())
    hover = lazy.vehicle.hover_commands()[None, :]
    kept: list[tuple[Any, list[np.ndarray]]] = []  # (a sample kept from an early step, its values then)
    for k in range(600):
        taken = lazy.compiled_steps
        lazy.advance(actuators=hover)
        eager.step(actuators=hover)
        arrays = lazy.sample_arrays  # None at a Python-route step
        assert eager.sample_arrays is None and (arrays is None) == (lazy.compiled_steps == taken)
        if arrays is not None and arrays.imu is not None:  # the arrays the kernel wrote are this step's samples' values
            np.testing.assert_array_equal(arrays.imu[0], eager.readings.imu[0].accel)
            np.testing.assert_array_equal(arrays.imu[1], eager.readings.imu[0].gyro)
        if arrays is not None and arrays.baro is not None:
            np.testing.assert_array_equal(arrays.baro[0], eager.readings.baro[0].pressure_pa)
        if k % 7 == 0 or k % 50 == 13:
            for a, b in zip(_values(lazy), _values(eager), strict=True):
                np.testing.assert_array_equal(a, b)
            for group in (lazy.readings.baro, lazy.readings.mag):
                if group[0] is not None and len(kept) < 8:
                    kept.append((group[0], [np.copy(v) for v in _arrays_of(group[0])]))
    assert lazy.compiled_steps > 500
    assert kept
    for sample, values in kept:  # 600 steps later: the arrays they were handed are unchanged
        for a, b in zip(_arrays_of(sample), values, strict=True):
            np.testing.assert_array_equal(a, b)
