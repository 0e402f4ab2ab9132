"""The HIL encoder's fast frames equal pymavlink's messages built from the same readings and truth.

`sitl.link.hil.HilEncoder` packs HIL_SENSOR, HIL_GPS and HIL_STATE_QUATERNION through
`sitl.link.wire` and computes truth's wire fields in a kernel. The reference here is the
definition: pymavlink message objects filled with the formulas in units PX4 reads (m/s², rad/s,
gauss, hPa, °C; degE7, mm, cm/s, mG), packed by pymavlink on a twin link with the same sequence.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sitl.env.geodesy import ned_to_geodetic
from sitl.link.hil import G_TO_MILLI_G, HilEncoder
from sitl.link.mavlink import Encoder
from sitl.link.signing import key_from_passphrase, sign_outgoing
from sitl.model.rigid_body import rotate_body_to_ned
from sitl.sensors import gps as gps_module
from sitl.sensors.suite import Readings
from sitl.world import World

UINT16_MAX = 65535  # the wire's "unknown" for eph, epv, vel and cog


def _int16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


def reference_truth(truth, gravity: float) -> mavlink.MAVLink_hil_state_quaternion_message:
    """HIL_STATE_QUATERNION of vehicle 0 by the formulas, in Python and pymavlink (PROJ geodesy)."""
    q = truth.attitude[0].tolist()
    w = truth.body_rate[0].tolist()
    v = truth.velocity[0].tolist()
    f = truth.specific_force[0].tolist()
    an, ae, ad = rotate_body_to_ned(q[0], q[1], q[2], q[3], f[0], f[1], f[2])
    lat, lon, alt = (float(x) for x in ned_to_geodetic(truth.position[0], truth.home))
    air_n, air_e = v[0] - float(truth.wind[0, 0]), v[1] - float(truth.wind[0, 1])
    speed_cm = min(round(math.hypot(air_n, air_e) * 100.0), 65535)
    return mavlink.MAVLink_hil_state_quaternion_message(
        truth.time_us, q, w[0], w[1], w[2], round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
        _int16(v[0] * 100.0), _int16(v[1] * 100.0), _int16(v[2] * 100.0), speed_cm, speed_cm,
        _int16(an * G_TO_MILLI_G), _int16(ae * G_TO_MILLI_G), _int16((ad + gravity) * G_TO_MILLI_G),
    )  # fmt: skip


@pytest.mark.parametrize("seed, arrays", [(0, False), (1, False), (2, False), (0, True), (1, True)])
def test_hil_frames_equal_pymavlink_over_a_flight(seed: int, arrays: bool) -> None:
    """Every HIL frame of 4 s of a tumbling, climbing, windy flight equals pymavlink's bytes, the
    encoder fed the readings or (`arrays`, as the lockstep loop does) the compiled step's output
    arrays, no Readings built; the expected values come from a twin world on the Python route."""
    world, twin = World("iris", seed=seed, environment=None), World("iris", seed=seed, environment=None)
    twin.compiled = False
    rng = np.random.default_rng(seed)
    initial = {"position": [3.0, -2.0, -40.0], "velocity": rng.normal(0, 3, 3).tolist(), "rotor_speed": [500.0] * 4}
    world.reset(**initial)
    twin.reset(**initial)
    fast, reference = Encoder(1, 51).mav, Encoder(1, 51)
    hil, gravity = HilEncoder(0), 9.80665
    sensors = truths = gps_frames = from_arrays = 0
    last_baro, last_mag = (0.0, 0.0, 0.0), [0.0, 0.0, 0.0]
    for step in range(1000):
        commands = rng.uniform(0.3, 0.9, 4)
        world.advance(actuators=commands)
        twin.step(actuators=commands)
        samples = world.sample_arrays
        if arrays and samples is not None:
            hil.absorb_arrays(samples)
            from_arrays += 1
        else:
            hil.absorb(world.readings)
        gps = twin.readings.gps
        frame = hil.hil_gps(fast)
        if gps is not None:
            assert frame == reference.pack(mavlink.MAVLink_hil_gps_message(**reference_gps_fields(gps, 0)))
            gps_frames += 1
        if step % 3 == 0:
            truth = world.last_truth
            assert hil.hil_state_quaternion(fast, truth, gravity) == reference.pack(reference_truth(truth, gravity))
            truths += 1
        imu, baro, mag = twin.readings.imu[0], twin.readings.baro[0], twin.readings.mag[0]
        if baro is not None:
            last_baro = (
                float(baro.pressure_pa[0]) / 100.0, float(baro.pressure_altitude_m[0]), float(baro.temperature_c[0])
            )
        if mag is not None:
            last_mag = mag.field[0].tolist()
        expected = hil.imu_pending
        frame = hil.hil_sensor(fast, world.time_us)
        assert (frame is not None) == expected
        if frame is not None:
            assert imu is not None
            pressure, altitude, temperature = last_baro
            fields = 0x3F | (0x1C0 if mag is not None else 0) | (0x1A00 if baro is not None else 0)
            msg = mavlink.MAVLink_hil_sensor_message(
                world.time_us, *imu.accel[0].tolist(), *imu.gyro[0].tolist(), *last_mag, pressure, 0.0,
                altitude, temperature, fields, 0,
            )  # fmt: skip
            assert frame == reference.pack(msg)
            sensors += 1
    assert sensors == 1000 and truths == 334 and gps_frames == 40
    assert from_arrays == (1000 if arrays else 0)  # every step, the field lookups' too (1 s)


@pytest.mark.parametrize("signed", [False, True])
def test_truth_and_sensor_is_the_two_frames_one_by_one(signed: bool) -> None:
    """The lockstep step's one-call pair equals HIL_STATE_QUATERNION then HIL_SENSOR packed one by
    one on a twin link (same bytes, same sequence across the 255 → 0 wrap, signed or not), with
    truth due or not, with and without a HIL_SENSOR pending, over a tumbling, windy flight."""
    world = World("iris", seed=7)
    rng = np.random.default_rng(7)
    world.reset(position=[3.0, -2.0, -40.0], velocity=rng.normal(0, 3, 3).tolist(), rotor_speed=[500.0] * 4)
    fast, twin = Encoder(1, 51).mav, Encoder(1, 51).mav
    if signed:
        for link in (fast, twin):
            sign_outgoing(link, key_from_passphrase("px4"), 3)
        twin.signing.timestamp = fast.signing.timestamp
    hil, reference = HilEncoder(0), HilEncoder(0)
    hil.warm(world.last_truth)
    kinds = set()
    for step in range(600):
        world.step(actuators=rng.uniform(0.3, 0.9, 4))
        for encoder in (hil, reference):
            encoder.absorb(world.readings)
        if step % 4 == 1:
            hil.hil_sensor(fast, world.time_us)  # nothing pending at the pair's turn: truth alone, or nothing
            reference.hil_sensor(twin, world.time_us)
        truth_due = step % 3 == 0
        pending = hil.sensor_pending
        kinds.add((truth_due, pending))
        frames = hil.truth_and_sensor(fast, world.last_truth, 9.80665, truth_due)
        expected = reference.hil_state_quaternion(twin, world.last_truth, 9.80665) if truth_due else b""
        expected += reference.hil_sensor(twin, world.time_us) or b""
        assert frames == expected
        assert fast.seq == twin.seq and not hil.sensor_pending
    assert kinds == {(True, True), (True, False), (False, True), (False, False)}


def _random_gps_sample(rng: np.random.Generator, n: int) -> gps_module.Sample:
    """A GPS sample of n vehicles with values at and past every wire limit (NaN course, inf eph,
    speeds past UINT16_MAX cm/s, velocities past INT16 cm/s, satellites past 254, .5 roundings)."""
    pick = rng.integers(0, 4, n)
    big = np.where(pick == 0, np.inf, np.where(pick == 1, 700.0, rng.uniform(0, 5, n)))
    return gps_module.Sample(
        time_us=int(rng.integers(0, 2**40)),
        measured_at_us=0,
        instance=int(rng.integers(0, 3)),
        lat_deg=rng.uniform(-90, 90, n),
        lon_deg=rng.uniform(-180, 180, n),
        alt_msl_m=rng.choice([0.0005, -0.0015, 1e3], n) + rng.uniform(-500, 9000, n) * (pick > 1),
        position_ned=rng.normal(0, 10, (n, 3)),
        velocity_ned=rng.choice([0.005, -0.015, 400.0, -400.0], (n, 3)) * rng.integers(0, 2, (n, 3)),
        ground_speed=np.where(pick == 3, 655.5, big),
        course_deg=np.where(pick == 0, np.nan, rng.uniform(-10, 370, n)),
        eph_m=big,
        epv_m=np.where(pick == 2, np.inf, rng.uniform(0, 20, n)),
        satellites=rng.integers(0, 300, n),
        fix_type=rng.integers(0, 7, n),
    )


def _uint16(value: float, scale: float) -> int:
    return UINT16_MAX if not math.isfinite(value) else int(min(round(value * scale), UINT16_MAX - 1))


def reference_gps_fields(sample: gps_module.Sample, i: int) -> dict[str, Any]:
    """HIL_GPS's fields of vehicle i in Python arithmetic (Python's round, pymavlink's names): the
    definition the compiled `gps.wire_fields` is checked against. Raises on a non-finite position
    or velocity (`round(nan)`), as nothing can be sent for it."""
    course = float(sample.course_deg[i])
    return {
        "time_usec": int(sample.time_us),
        "fix_type": int(sample.fix_type[i]),
        "lat": round(float(sample.lat_deg[i]) * 1e7),
        "lon": round(float(sample.lon_deg[i]) * 1e7),
        "alt": round(float(sample.alt_msl_m[i]) * 1e3),
        "eph": _uint16(float(sample.eph_m[i]), 100.0),
        "epv": _uint16(float(sample.epv_m[i]), 100.0),
        "vel": _uint16(float(sample.ground_speed[i]), 100.0),
        "vn": _int16(float(sample.velocity_ned[i, 0]) * 100.0),
        "ve": _int16(float(sample.velocity_ned[i, 1]) * 100.0),
        "vd": _int16(float(sample.velocity_ned[i, 2]) * 100.0),
        "cog": UINT16_MAX if not math.isfinite(course) else round(course * 100.0) % 36000,
        "satellites_visible": int(min(sample.satellites[i], 254)),
        "id": int(sample.instance),
        "yaw": 0,
    }


def test_the_compiled_hil_gps_equals_pymavlink_for_values_at_every_limit() -> None:
    rng = np.random.default_rng(5)
    fast, reference = Encoder(1, 51).mav, Encoder(1, 51)
    for _ in range(300):
        sample = _random_gps_sample(rng, 3)
        for i in range(3):
            hil = HilEncoder(i)
            hil.absorb(Readings([None], [None], [None], gps=sample))
            fields = reference_gps_fields(sample, i)
            assert gps_module.to_mavlink_fields(sample, i) == fields
            expected = reference.pack(mavlink.MAVLink_hil_gps_message(**fields))
            assert hil.hil_gps(fast) == expected
    assert fast.seq == reference.mav.seq
    sample = _random_gps_sample(rng, 1)
    sample.velocity_ned[0, 1] = np.nan  # the kernel declines; the conversion refuses, clearly
    with pytest.raises(ValueError, match="NaN"):
        reference_gps_fields(sample, 0)
    with pytest.raises(ValueError, match="non-finite"):
        gps_module.to_mavlink_fields(sample, 0)
    hil = HilEncoder(0)
    hil.absorb(Readings([None], [None], [None], gps=sample))
    with pytest.raises(ValueError, match="NaN"):
        hil.hil_gps(fast)
    assert fast.seq == reference.mav.seq  # nothing was taken as sent
