"""The simulator's side of PX4's HIL messages: sensor readings and truth → MAVLink messages.

Units at the wire only (docs/conventions.md, "Units"): HIL_SENSOR m/s², rad/s, gauss, hPa, °C; HIL_GPS degE7,
mm, cm, cm/s, cdeg; HIL_STATE_QUATERNION degE7, mm, cm/s, mG. Every `time_usec` is sim time.

HIL_SENSOR's `fields_updated` names the groups sampled at this instant, always whole (accel
0x7, gyro 0x38, mag 0x1C0, baro 0x1A00, diff pressure 0x400): PX4 publishes exactly those, so a
50 Hz barometer is not re-published 250 times a second with a stale value.
"""

from __future__ import annotations

import numpy as np
from numba import float64, int64, uint8
from pymavlink.dialects.v20 import common as mavlink

from sitl.env.geodesy import ned_point_to_geodetic
from sitl.link import wire
from sitl.model.array_table import ArrayTable, view
from sitl.model.jit import njit
from sitl.model.rigid_body import rotate_body_to_ned
from sitl.sensors import airspeed as airspeed_module
from sitl.sensors import gps as gps_module
from sitl.sensors import optical_flow as flow_module
from sitl.sensors import rangefinder as range_module
from sitl.sensors.base import Truth
from sitl.sensors.suite import Readings
from sitl.world import SampleArrays

ACCEL = 0x7
GYRO = 0x38
MAG = 0x1C0
BARO = 0x1A00  # abs_pressure 0x200, pressure_alt 0x800, temperature 0x1000
DIFF_PRESSURE = 0x400
ALL_GROUPS = ACCEL | GYRO | MAG | BARO  # 0x1BFF, what jMAVSim always sends

G_TO_MILLI_G = 1000.0 / 9.80665


class HilEncoder:
    """Builds the HIL frames of one vehicle (index `i` of a World's batch).

    `absorb` (or `absorb_arrays`, for a compiled step's arrays) takes every step's samples; the
    `hil_*` methods pack what is pending into MAVLink 2 frames on `link` (the pymavlink `MAVLink`
    whose system, component, sequence and signing they use: `sitl.link.wire`'s compiled packers,
    byte-identical to pymavlink's) and clear it, so a sensor sampled between two HIL_SENSOR
    messages is never lost or sent twice.
    """

    def __init__(self, i: int = 0) -> None:
        self.i = i
        # the last sample of each group, as the sensors' output arrays hold it (row i): the world's
        # own arrays after a compiled step (`absorb_arrays`), else a copy into these (`absorb`)
        self._own_imu = np.zeros((2, i + 1, 3))  # specific force m/s², body rate rad/s
        self._own_baro = np.zeros((3, i + 1))  # pressure Pa, pressure altitude m, temperature °C
        self._own_mag = np.zeros((i + 1, 3))  # gauss
        self._imu, self._baro, self._mag = self._own_imu, self._own_baro, self._own_mag
        self._settings = np.array([i, 0.0])  # vehicle index, last differential pressure hPa (the pair's constants)
        self._fields = 0
        self._gps: gps_module.Sample | None = None
        self._range: range_module.Sample | None = None
        self._flow: flow_module.Sample | None = None
        self._sensor_frame = wire.HilSensorFrame()
        self._gps_frame = wire.HilGpsFrame()
        self._truth_frame = wire.HilStateQuaternionFrame()
        self._pair_buf = np.zeros(2 * 280, dtype=np.uint8)  # two MAVLink 2 frames at most
        self._pair_bytes = self._pair_buf.data  # its frames copied out without an array slice
        self._truth_floats = np.zeros(3)  # rollspeed, pitchspeed, yawspeed
        self._truth_ints = np.zeros(11, dtype=np.int64)  # lat … zacc, in HIL_STATE_QUATERNION's order
        self._gps_fields = np.zeros(13, dtype=np.int64)  # HIL_GPS's values, `gps.wire_fields`' order
        self._gps_buf = np.zeros(280, dtype=np.uint8)  # one MAVLink 2 frame at most
        self._gps_bytes = self._gps_buf.data
        self._pair_rows: ArrayTable | None = None  # the pair packer's arrays, for the truth's arrays

    @property
    def sensor_pending(self) -> bool:
        """Whether `hil_sensor` / `truth_and_sensor` would send a HIL_SENSOR now."""
        return self._fields != 0

    @property
    def others_pending(self) -> bool:
        """Whether a GPS, rangefinder or optical-flow sample waits (`hil_gps`, `distance_sensor`,
        `hil_optical_flow`): one step in 25 by default (GPS 10 Hz), so the lockstep checks once."""
        return self._gps is not None or self._range is not None or self._flow is not None

    @property
    def imu_pending(self) -> bool:
        """Whether an IMU sample waits to be sent (the lockstep cadence: one HIL_SENSOR per IMU sample)."""
        return bool(self._fields & ACCEL)

    def absorb(self, readings: Readings) -> bool:
        """Take one step's readings (the Python route, or readings a filter changed); returns
        `imu_pending`, the lockstep's cue to send."""
        i = self.i
        imu, mag, baro = readings.imu, readings.mag, readings.baro
        if imu and imu[0] is not None:
            self._own_imu[0, i], self._own_imu[1, i] = imu[0].accel[i], imu[0].gyro[i]
            self._imu = self._own_imu
            self._fields |= ACCEL | GYRO
        if mag and mag[0] is not None:
            self._own_mag[i] = mag[0].field[i]
            self._mag = self._own_mag
            self._fields |= MAG
        if baro and baro[0] is not None:
            b = baro[0]
            self._own_baro[:, i] = b.pressure_pa[i], b.pressure_altitude_m[i], b.temperature_c[i]
            self._baro = self._own_baro
            self._fields |= BARO
        self._absorb_others(readings.gps, readings.rangefinder, readings.optical_flow, readings.airspeed)
        return bool(self._fields & ACCEL)

    def absorb_arrays(self, samples: SampleArrays) -> bool:
        """`absorb` of a compiled step's samples as the world's arrays hold them (no Readings built):
        kept by reference, read when the next frame is packed, before the world steps again."""
        imu, baro, mag, gps, rangefinder, optical_flow, airspeed = samples
        fields = self._fields
        if imu is not None:
            self._imu = imu
            fields |= ACCEL | GYRO
        if mag is not None:
            self._mag = mag
            fields |= MAG
        if baro is not None:
            self._baro = baro
            fields |= BARO
        self._fields = fields
        if gps is not None or rangefinder is not None or optical_flow is not None or airspeed is not None:
            self._absorb_others(gps, rangefinder, optical_flow, airspeed)
        return bool(fields & ACCEL)

    def _absorb_others(
        self,
        gps: gps_module.Sample | None,
        rangefinder: range_module.Sample | None,
        optical_flow: flow_module.Sample | None,
        airspeed: airspeed_module.Sample | None,
    ) -> None:
        if airspeed is not None:
            self._settings[1] = airspeed.differential_pressure_hpa[self.i]
            self._fields |= DIFF_PRESSURE
        if gps is not None:
            self._gps = gps
        if rangefinder is not None:
            self._range = rangefinder
        if optical_flow is not None:
            self._flow = optical_flow

    def hil_sensor(self, link: mavlink.MAVLink, time_us: int) -> bytes | None:
        """HIL_SENSOR (id 0) with the groups sampled since the last one; None if none was."""
        fields, self._fields = self._fields, 0
        if fields == 0:
            return None
        i, imu, baro = self.i, self._imu, self._baro
        return self._sensor_frame.pack(
            link, time_us, imu[0, i], imu[1, i], self._mag[i], float(baro[0, i]) / 100.0, float(self._settings[1]),
            float(baro[1, i]), float(baro[2, i]), fields, 0,
        )  # fmt: skip

    def hil_gps(self, link: mavlink.MAVLink) -> bytes | None:
        """HIL_GPS of the GPS sample taken since the last one; None if none was. One kernel call
        (`_hil_gps_frame`) unless the link signs (then pymavlink's packer, with the same field
        values, `gps.to_mavlink_fields`) or a value is not finite (its clear refusal raises)."""
        sample, self._gps = self._gps, None
        if sample is None:
            return None
        if not link.signing.sign_outgoing:
            seq = link.seq
            n = _hil_gps_frame(
                self._gps_buf, self._gps_frame.layout.table, seq, link.srcSystem, link.srcComponent, sample.time_us,
                sample.instance, self.i, sample.fix_type, sample.lat_deg, sample.lon_deg, sample.alt_msl_m,
                sample.eph_m, sample.epv_m, sample.ground_speed, sample.velocity_ned, sample.course_deg,
                sample.satellites, self._gps_fields,
            )  # fmt: skip
            if n > 0:
                link.seq = (seq + 1) & 0xFF
                return self._gps_bytes[:n].tobytes()
        return self._gps_frame.pack(link, **gps_module.to_mavlink_fields(sample, self.i))

    def distance_sensor(self, time_us: int) -> mavlink.MAVLink_distance_sensor_message | None:
        """DISTANCE_SENSOR as a pymavlink message (off by default: not on the fast path)."""
        sample, self._range = self._range, None
        if sample is None:
            return None
        fields = range_module.to_mavlink_fields(sample, self.i)
        fields["time_boot_ms"] = time_us // 1000
        return mavlink.MAVLink_distance_sensor_message(**fields)

    def hil_optical_flow(self) -> mavlink.MAVLink_hil_optical_flow_message | None:
        """HIL_OPTICAL_FLOW as a pymavlink message (off by default: not on the fast path)."""
        sample, self._flow = self._flow, None
        if sample is None:
            return None
        return mavlink.MAVLink_hil_optical_flow_message(**flow_module.to_mavlink_fields(sample, self.i))

    def hil_state_quaternion(self, link: mavlink.MAVLink, truth: Truth, gravity: float) -> bytes:
        """Ground truth: attitude, body rates, geodetic position, NED velocity, and the NED
        acceleration a = R f + g e_down in mG (f the body specific force)."""
        i = self.i
        home = truth.home
        _truth_fields(
            i, truth.attitude, truth.body_rate, truth.position, truth.velocity, truth.specific_force, truth.wind,
            home.ecef, home.ned_from_ecef, gravity, self._truth_floats, self._truth_ints,
        )  # fmt: skip
        p, q, r = self._truth_floats.tolist()
        lat, lon, alt, vx, vy, vz, ias, tas, ax, ay, az = self._truth_ints.tolist()
        return self._truth_frame.pack(
            link, truth.time_us, truth.attitude[i], p, q, r, lat, lon, alt, vx, vy, vz, ias, tas, ax, ay, az
        )

    def truth_and_sensor(self, link: mavlink.MAVLink, truth: Truth, gravity: float, truth_due: bool) -> bytes:
        """HIL_STATE_QUATERNION of `truth` (when due) then HIL_SENSOR at `truth.time_us` as
        `hil_sensor` makes it, in one kernel call: the lockstep loop's every step. The same bytes,
        sequence numbers and clearing as `hil_state_quaternion` followed by `hil_sensor`, which it
        falls back to when the link signs or a value is refused (a refusal raises as theirs do).
        The truth is passed even when not due: one compiled specialisation for the world's arrays."""
        fields = self._fields
        if link.signing.sign_outgoing or not (fields or truth_due):
            return self._one_by_one(link, truth, gravity, truth_due)
        seq = link.seq
        n = self._pack_pair(link, truth, gravity, truth_due, fields)
        if n < 0:
            return self._one_by_one(link, truth, gravity, truth_due)
        self._fields = 0
        link.seq = (seq + truth_due + (fields != 0)) & 0xFF
        return self._pair_bytes[:n].tobytes()

    def warm(self, truth: Truth) -> None:
        """Compile (or load) `truth_and_sensor`'s kernel for this truth's arrays now, before a clock
        runs; nothing is packed or cleared."""
        self._pack_pair(mavlink.MAVLink(None), truth, 0.0, False, 0)

    def _pack_pair(self, link: mavlink.MAVLink, truth: Truth, gravity: float, truth_due: bool, fields: int) -> int:
        rows = self._pair_rows
        if rows is None or rows.arrays[3] is not truth.attitude:  # new truth arrays
            home = truth.home
            rows = self._pair_rows = ArrayTable(
                [self._pair_buf, self._truth_frame.layout.table, self._sensor_frame.layout.table, truth.attitude,
                 truth.body_rate, truth.position, truth.velocity, truth.specific_force, home.ecef, home.ned_from_ecef,
                 truth.wind, self._imu, self._baro, self._mag, self._settings, self._truth_floats, self._truth_ints],
                PAIR_LAYOUT,
            )  # fmt: skip
        arrays = rows.arrays  # the samples' arrays change rarely (a Python-route step), the wind with its model
        if arrays[10] is not truth.wind:
            rows.replace(10, truth.wind)
        if arrays[11] is not self._imu:
            rows.replace(11, self._imu)
        if arrays[12] is not self._baro:
            rows.replace(12, self._baro)
        if arrays[13] is not self._mag:
            rows.replace(13, self._mag)
        return _truth_and_sensor(rows.table, link.seq, link.srcSystem, link.srcComponent, truth_due, gravity,
                                 truth.time_us, fields)  # fmt: skip

    def _one_by_one(self, link: mavlink.MAVLink, truth: Truth, gravity: float, truth_due: bool) -> bytes:
        truth_frame = self.hil_state_quaternion(link, truth, gravity) if truth_due else b""
        return truth_frame + (self.hil_sensor(link, truth.time_us) or b"")


# `_truth_and_sensor`'s arrays (`ArrayTable` rows): the frame buffer, the two frames' layouts, the
# truth's attitude, body rate, position, velocity and specific force, home (ECEF, rotation), the
# wind, the last IMU, baro and magnetometer samples' arrays, the constants (vehicle index, differential
# pressure), the truth's wire values (rates, then the integers: scratch, not allocated per call)
PAIR_LAYOUT: tuple[tuple[type, int], ...] = (
    (np.uint8, 1), (np.int64, 2), (np.int64, 2), (np.float64, 2), (np.float64, 2), (np.float64, 2), (np.float64, 2),
    (np.float64, 2), (np.float64, 1), (np.float64, 2), (np.float64, 2), (np.float64, 3), (np.float64, 2),
    (np.float64, 2), (np.float64, 1), (np.float64, 1), (np.int64, 1),
)  # fmt: skip


@njit
def _truth_and_sensor(rows, seq, system, component, truth_due, gravity, time_us, fields):
    """`HilEncoder.truth_and_sensor`'s frames into the buffer of `rows` (`PAIR_LAYOUT`):
    HIL_STATE_QUATERNION (when due) with sequence `seq`, then HIL_SENSOR (when `fields`) with the
    next, vehicle i's row of the sensors' output arrays (`HilEncoder.absorb`); their total length,
    or −1 when either refused a value (nothing is taken as sent then)."""
    out = view(rows, 0, uint8, 1)
    settings = view(rows, 14, float64, 1)
    i, diff = np.int64(settings[0]), settings[1]
    wind, imu = view(rows, 10, float64, 2), view(rows, 11, float64, 3)
    baro, mag = view(rows, 12, float64, 2), view(rows, 13, float64, 2)
    n = 0
    if truth_due:
        floats, ints = view(rows, 15, float64, 1), view(rows, 16, int64, 1)
        attitude = view(rows, 3, float64, 2)
        _truth_fields(i, attitude, view(rows, 4, float64, 2), view(rows, 5, float64, 2), view(rows, 6, float64, 2),
                      view(rows, 7, float64, 2), wind, view(rows, 8, float64, 1), view(rows, 9, float64, 2), gravity,
                      floats, ints)  # fmt: skip
        n = wire.hil_state_quaternion_kernel(
            out, view(rows, 1, int64, 2), seq, system, component, False, time_us, attitude[i], floats[0], floats[1],
            floats[2], ints[0], ints[1], ints[2], ints[3], ints[4], ints[5], ints[6], ints[7], ints[8], ints[9],
            ints[10],
        )  # fmt: skip
        if n < 0:
            return -1
        seq = (seq + 1) & 0xFF
    if fields != 0:
        m = wire.hil_sensor_kernel(
            out[n:], view(rows, 2, int64, 2), seq, system, component, False, time_us, imu[0, i], imu[1, i], mag[i],
            baro[0, i] / 100.0, diff, baro[1, i], baro[2, i], fields, 0,
        )  # fmt: skip
        if m < 0:
            return -1
        n += m
    return n


@njit
def _hil_gps_frame(out, table, seq, system, component, time_us, instance, i, fix_type, lat, lon, alt, eph, epv, speed,
                   velocity, course, satellites, fields):  # fmt: skip
    """HIL_GPS of vehicle i of a GPS sample into `out` (unsigned): its length, or 0 when a value
    is not finite and −1 when the packer refused one (the caller takes the Python path then)."""
    if not gps_module.wire_fields(fix_type, lat, lon, alt, eph, epv, speed, velocity, course, satellites, i, fields):
        return 0
    f = fields
    n = wire.hil_gps_kernel(out, table, seq, system, component, False, time_us, f[0], f[1], f[2], f[3], f[4], f[5],
                            f[6], f[7], f[8], f[9], f[10], f[11], instance, f[12])  # fmt: skip
    return n if n > 0 else -1


@njit
def _int16(x: float) -> int:
    return max(-32768, min(32767, round(x)))


@njit
def _truth_fields(i, attitude, body_rate, position, velocity, specific_force, wind, home_ecef, ned_from_ecef,
                  gravity, floats, ints):  # fmt: skip
    """HIL_STATE_QUATERNION's values of vehicle i in wire units: rates rad/s; lat/lon degE7, alt mm
    MSL, velocity cm/s, horizontal airspeed cm/s (indicated = true), acceleration mG."""
    qw, qx, qy, qz = attitude[i, 0], attitude[i, 1], attitude[i, 2], attitude[i, 3]
    an, ae, ad = rotate_body_to_ned(qw, qx, qy, qz, specific_force[i, 0], specific_force[i, 1], specific_force[i, 2])
    lat, lon, alt = ned_point_to_geodetic(position[i, 0], position[i, 1], position[i, 2], home_ecef, ned_from_ecef)
    air_n, air_e = velocity[i, 0] - wind[i, 0], velocity[i, 1] - wind[i, 1]
    speed_cm = min(round(np.hypot(air_n, air_e) * 100.0), 65535)
    floats[0], floats[1], floats[2] = body_rate[i, 0], body_rate[i, 1], body_rate[i, 2]
    ints[0], ints[1], ints[2] = round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0)
    for k in range(3):
        ints[3 + k] = _int16(velocity[i, k] * 100.0)
    ints[6] = ints[7] = speed_cm
    ints[8], ints[9] = _int16(an * G_TO_MILLI_G), _int16(ae * G_TO_MILLI_G)
    ints[10] = _int16((ad + gravity) * G_TO_MILLI_G)
