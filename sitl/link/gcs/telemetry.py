"""Telemetry streams: which messages each link gets and how often, and how each one is built.

Rates are per link (a GCS changing them must not change another's), in sim µs; the defaults are
what MAVSDK, MAVProxy and QGC need (docs/ground-station-checklist.md, "Telemetry"). Rates change with
MAV_CMD_SET_MESSAGE_INTERVAL (interval µs; −1 off, 0 default) as PX4 does, and with the legacy
REQUEST_DATA_STREAM that MAVProxy sends (ArduPilot's stream groups, GCS_MAVLink's
`STREAM_*` lists, reduced to the messages we have). A message that falls behind is sent once
and rescheduled from now, never in a burst.

Given `TelemetryFrames`, the builder hands ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT and
LOCAL_POSITION_NED (and the vehicle its HEARTBEAT) as `Frame`s: the same values, packed per link by
`sitl.link.wire` instead of pymavlink (most of a pymavlink frame's cost is its objects).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from sitl.control import geofence
from sitl.control.interface import Autopilot, Mode
from sitl.env.geodesy import Home, ned_to_geodetic
from sitl.link import wire

from .common import INT16_MAX, UINT16_MAX, Frame, Message, Outgoing, clamp_int, mavlink
from .identity import ModeCodec, current_mode
from .snapshot import VehicleSnapshot

M = mavlink
INT32_MIN = -(2**31)
INT32_MAX = 2**31 - 1

# message id → default rate Hz (0 = off until asked for)
DEFAULT_RATES: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_CURRENT_MODE: 0.5,
    M.MAVLINK_MSG_ID_ALTITUDE: 0.0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0.0,
}
MAX_RATE_HZ = 100.0  # SET_MESSAGE_INTERVAL below 10 ms is clamped: the runner ticks at most this fast

# REQUEST_DATA_STREAM groups (ArduPilot GCS_Common.cpp STREAM_* message lists, what we have of them)
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_RAW_SENSORS: (M.MAVLINK_MSG_ID_GPS_RAW_INT,),
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_MISSION_CURRENT,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    ),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_EXTRA3: (
        M.MAVLINK_MSG_ID_SYSTEM_TIME,
        M.MAVLINK_MSG_ID_BATTERY_STATUS,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
        M.MAVLINK_MSG_ID_HOME_POSITION,
    ),
}
DATA_STREAMS[M.MAV_DATA_STREAM_ALL] = tuple(dict.fromkeys(m for ids in DATA_STREAMS.values() for m in ids))


def interval_us(rate_hz: float) -> int:
    """Interval of a rate; −1 (off) for 0."""
    return -1 if rate_hz <= 0 else round(1e6 / rate_hz)


@dataclass
class _Stream:
    interval_us: int  # −1 off
    next_us: int | None = None  # None: due at the next tick


class LinkStreams:
    """The schedule of one link: message id → interval and next due time."""

    def __init__(self) -> None:
        self.streams = {mid: _Stream(interval_us(hz)) for mid, hz in DEFAULT_RATES.items()}
        self._earliest: int | None = None  # no stream is due before this (None: look at each)

    def set_interval(self, message_id: int, interval: int) -> bool:
        """SET_MESSAGE_INTERVAL semantics: −1 off, 0 default, else µs (≥ 1/MAX_RATE_HZ). False if
        we do not stream that message."""
        if message_id not in self.streams:
            return False
        if interval == 0:
            value = interval_us(DEFAULT_RATES[message_id])
        elif interval < 0:
            value = -1
        else:
            value = max(int(interval), round(1e6 / MAX_RATE_HZ))
        s = self.streams[message_id]
        s.interval_us = value
        s.next_us = None
        self._earliest = None
        return True

    def interval(self, message_id: int) -> int:
        """MESSAGE_INTERVAL semantics: µs, −1 off, 0 not available."""
        s = self.streams.get(message_id)
        return 0 if s is None else s.interval_us

    def due(self, time_us: int) -> list[int]:
        """Message ids due now, in the fixed order of DEFAULT_RATES (deterministic output). Most
        ticks have nothing due (the runner ticks at 50 Hz, the streams run at 10 Hz or less):
        those return at once, before any stream is looked at."""
        earliest = self._earliest
        if earliest is not None and time_us < earliest:
            return []
        out = []
        earliest = None
        for mid, s in self.streams.items():
            if s.interval_us <= 0:
                continue
            if s.next_us is None or time_us >= s.next_us:
                out.append(mid)
                base = time_us if s.next_us is None or time_us - s.next_us >= s.interval_us else s.next_us
                s.next_us = base + s.interval_us
            if earliest is None or s.next_us < earliest:
                earliest = s.next_us
        self._earliest = earliest
        return out


class TelemetryFrames:
    """The `sitl.link.wire` packers of one vehicle's hottest telemetry. A packer reuses its buffer,
    so a set serves one vehicle on the thread that packs its replies (the runner's)."""

    def __init__(self) -> None:
        self.heartbeat = wire.HeartbeatFrame()
        self.attitude = wire.AttitudeFrame()
        self.attitude_quaternion = wire.AttitudeQuaternionFrame()
        self.global_position_int = wire.GlobalPositionIntFrame()
        self.local_position_ned = wire.LocalPositionNedFrame()


class TelemetryBuilder:
    """Builds each telemetry message from a snapshot and the autopilot's state; with `frames`,
    the hottest ones as `Frame`s (same values, packed by `sitl.link.wire`)."""

    def __init__(
        self,
        autopilot: Autopilot,
        codec: ModeCodec,
        mav_type: int,
        epoch_unix_us: int,
        origin: Home,
        frames: TelemetryFrames | None = None,
    ) -> None:
        self.autopilot = autopilot
        self.frames = frames
        self.origin = origin
        self.codec = codec
        self.mav_type = mav_type
        self.epoch_unix_us = epoch_unix_us
        self.fence_enabled: Callable[[], bool] = lambda: False
        self.intended_mode: Mode | None = None
        self._builders: dict[int, Callable[[VehicleSnapshot], Outgoing | None]] = {
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            M.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.mission_current,
            M.MAVLINK_MSG_ID_CURRENT_MODE: self.current_mode,
            M.MAVLINK_MSG_ID_ALTITUDE: self.altitude,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
        }

    def can_build(self, message_id: int) -> bool:
        return message_id in self._builders

    def build(self, message_id: int, snap: VehicleSnapshot) -> Outgoing | None:
        """The message (None: nothing to report, e.g. GPS_RAW_INT without a receiver)."""
        b = self._builders.get(message_id)
        return None if b is None else b(snap)

    # ---- builders ---------------------------------------------------------------------------

    @staticmethod
    def _boot_ms(snap: VehicleSnapshot) -> int:
        return (snap.time_us // 1000) & 0xFFFFFFFF

    def sys_status(self, snap: VehicleSnapshot) -> Message:
        """Present/enabled/health bits: MAVSDK health and is_armable (PREARM_CHECK), MAVProxy's
        'fence breach' (GEOFENCE present and enabled but not healthy)."""
        present = M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_GEOFENCE
        control = (
            M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        )
        present |= control
        sensor_bits = {
            "imu": M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
            "mag": M.MAV_SYS_STATUS_SENSOR_3D_MAG,
            "baro": M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
            "gps": M.MAV_SYS_STATUS_SENSOR_GPS,
            "optical_flow": M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW,
            "rangefinder": M.MAV_SYS_STATUS_SENSOR_LASER_POSITION,
            "airspeed": M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE,
        }
        for name, bits in sensor_bits.items():
            if name in snap.sensors:
                present |= bits
        if snap.has_battery:
            present |= M.MAV_SYS_STATUS_SENSOR_BATTERY
        enabled = present
        if not self.autopilot.armed:
            enabled &= ~(control & ~M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION)
        if not self._fence_enforced():
            enabled &= ~M.MAV_SYS_STATUS_GEOFENCE
        health = present
        if snap.gps is None or snap.gps.fix_type < M.GPS_FIX_TYPE_3D_FIX:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if not snap.estimate_valid:
            health &= ~M.MAV_SYS_STATUS_AHRS
        if snap.has_battery and snap.battery_remaining < 0.05:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        if self.autopilot.prearm_failures():
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        if getattr(self.autopilot, "fence_breached", None):  # an autopilot that enforces the fence says so
            health &= ~M.MAV_SYS_STATUS_GEOFENCE
        voltage, current, remaining = self._battery_fields(snap)
        return M.MAVLink_sys_status_message(present, enabled, health, 0, voltage, current, remaining, 0, 0, 0, 0, 0, 0)

    def _fence_enforced(self) -> bool:
        """GEOFENCE enabled: a fence uploaded or a home circle set (GF_MAX_HOR/VER_DIST), GF_ACTION not 0."""

        def value(name: str, default: float) -> float:
            p = self.autopilot.parameters.get(name)
            return default if p is None else p.value

        return geofence.fence_enabled(
            self.fence_enabled(), value("GF_MAX_HOR_DIST", 0.0), value("GF_MAX_VER_DIST", 0.0),
            geofence.action_of(value("GF_ACTION", geofence.ACTION_HOLD)),
        )  # fmt: skip

    @staticmethod
    def _battery_fields(snap: VehicleSnapshot) -> tuple[int, int, int]:
        if not snap.has_battery:
            return UINT16_MAX, -1, -1
        voltage = clamp_int(snap.battery_voltage_v * 1000.0, 0, UINT16_MAX - 1)
        current = clamp_int(snap.battery_current_a * 100.0, -1, INT16_MAX)
        r = snap.battery_remaining
        remaining = -1 if not math.isfinite(r) else clamp_int(r * 100.0, 0, 100)
        return voltage, current, remaining

    def system_time(self, snap: VehicleSnapshot) -> Message:
        """Unix time = a fixed epoch + sim time: deterministic, and plausible to a GCS's log."""
        return M.MAVLink_system_time_message(self.epoch_unix_us + snap.time_us, self._boot_ms(snap))

    def attitude(self, snap: VehicleSnapshot) -> Outgoing:
        r, p, y = snap.euler
        args = (self._boot_ms(snap), r, p, y, *snap.body_rate)
        if self.frames is not None:
            return Frame(self.frames.attitude, args)
        return M.MAVLink_attitude_message(*args)

    def attitude_quaternion(self, snap: VehicleSnapshot) -> Outgoing:
        args = (self._boot_ms(snap), *snap.attitude, *snap.body_rate)
        if self.frames is not None:
            return Frame(self.frames.attitude_quaternion, args)  # repr_offset_q: the packer's zeros
        return M.MAVLink_attitude_quaternion_message(*args, [0.0] * 4)

    def global_position_int(self, snap: VehicleSnapshot) -> Outgoing:
        vn, ve, vd = snap.velocity_ned
        args = (
            self._boot_ms(snap),
            clamp_int(snap.lat_deg * 1e7, INT32_MIN, INT32_MAX),
            clamp_int(snap.lon_deg * 1e7, INT32_MIN, INT32_MAX),
            clamp_int(snap.alt_msl_m * 1000.0, INT32_MIN, INT32_MAX),
            clamp_int(snap.relative_alt_m * 1000.0, INT32_MIN, INT32_MAX),
            clamp_int(vn * 100.0, -INT16_MAX, INT16_MAX),
            clamp_int(ve * 100.0, -INT16_MAX, INT16_MAX),
            clamp_int(vd * 100.0, -INT16_MAX, INT16_MAX),
            clamp_int(snap.heading_deg * 100.0, 0, 35999),
        )
        if self.frames is not None:
            return Frame(self.frames.global_position_int, args)
        return M.MAVLink_global_position_int_message(*args)

    def local_position_ned(self, snap: VehicleSnapshot) -> Outgoing:
        args = (self._boot_ms(snap), *snap.position_ned, *snap.velocity_ned)
        if self.frames is not None:
            return Frame(self.frames.local_position_ned, args)
        return M.MAVLink_local_position_ned_message(*args)

    def vfr_hud(self, snap: VehicleSnapshot) -> Message:
        speed = snap.ground_speed
        return M.MAVLink_vfr_hud_message(
            speed,  # no airspeed sensor model here: ground speed, as PX4 does without one
            speed,
            clamp_int(snap.heading_deg, 0, 359),
            clamp_int(snap.throttle * 100.0, 0, 100),
            snap.alt_msl_m,
            -snap.velocity_ned[2],
        )

    def gps_raw_int(self, snap: VehicleSnapshot) -> Message | None:
        if "gps" not in snap.sensors:
            return None
        g = snap.gps
        if g is None:
            return M.MAVLink_gps_raw_int_message(
                snap.time_us, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX, UINT16_MAX, UINT16_MAX, UINT16_MAX, 0
            )

        def u16(value: float, scale: float) -> int:
            return clamp_int(value * scale, 0, UINT16_MAX - 1) if math.isfinite(value) else UINT16_MAX

        def acc(value: float) -> int:
            return clamp_int(value * 1000.0, 0, 2**32 - 1) if math.isfinite(value) else 0

        alt = clamp_int(g.alt_msl_m * 1000.0, INT32_MIN, INT32_MAX)
        return M.MAVLink_gps_raw_int_message(
            g.time_us,
            g.fix_type,
            clamp_int(g.lat_deg * 1e7, INT32_MIN, INT32_MAX),
            clamp_int(g.lon_deg * 1e7, INT32_MIN, INT32_MAX),
            alt,
            u16(g.eph_m, 100.0),  # cm, as PX4 SITL reports its eph
            u16(g.epv_m, 100.0),
            u16(g.ground_speed, 100.0),
            u16(g.course_deg, 100.0) if math.isfinite(g.course_deg) else UINT16_MAX,
            min(g.satellites, 254),
            alt,  # geoid separation 0 (sitl.env.geodesy)
            acc(g.eph_m),
            acc(g.epv_m),
            0,
            0,
            0,
        )

    def battery_status(self, snap: VehicleSnapshot) -> Message | None:
        if not snap.has_battery:
            return None
        voltage, current, remaining = self._battery_fields(snap)
        cells = [voltage] + [UINT16_MAX] * 9  # total in cell 0 when cells are not measured (spec)
        r = snap.battery_remaining
        if not math.isfinite(r):
            state = M.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        elif r < 0.05:
            state = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        elif r < 0.10:
            state = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif r < 0.20:
            state = M.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            state = M.MAV_BATTERY_CHARGE_STATE_OK
        return M.MAVLink_battery_status_message(
            0,
            M.MAV_BATTERY_FUNCTION_ALL,
            M.MAV_BATTERY_TYPE_LIPO,
            INT16_MAX,
            cells,
            current,
            -1,
            -1,
            remaining,
            0,
            state,
            [0, 0, 0, 0],
            0,
            0,
        )

    def extended_sys_state(self, snap: VehicleSnapshot) -> Message:
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, int(self.autopilot.landed_state))

    def home_position(self, snap: VehicleSnapshot | None) -> Message:
        """From the autopilot's home (it can move with DO_SET_HOME) about the snapshot's origin."""
        return home_position_message(self.autopilot, self.origin, 0 if snap is None else snap.time_us)

    def mission_current(self, snap: VehicleSnapshot | None = None) -> Message:
        return mission_current_message(self.autopilot)

    def current_mode(self, snap: VehicleSnapshot | None = None) -> Message:
        return current_mode(self.codec, self.autopilot.mode, self.intended_mode)

    def altitude(self, snap: VehicleSnapshot) -> Message:
        nan = float("nan")
        return M.MAVLink_altitude_message(
            snap.time_us, snap.alt_msl_m, snap.alt_msl_m, -snap.position_ned[2], snap.relative_alt_m, nan, -1.0
        )

    def position_target_local_ned(self, snap: VehicleSnapshot) -> Message:
        sp = self.autopilot.setpoint()
        mask = 0
        nan = float("nan")

        def vec(v: object, bits: int) -> list[float]:
            nonlocal mask
            if v is None:
                mask |= bits
                return [nan, nan, nan]
            return [float(c) for c in v]  # type: ignore[attr-defined]

        p = vec(sp.position, 0b111)
        v = vec(sp.velocity, 0b111000)
        a = vec(sp.acceleration, 0b111000000)
        yaw = nan if sp.yaw is None else float(sp.yaw)
        yaw_rate = nan if sp.yaw_rate is None else float(sp.yaw_rate)
        if sp.yaw is None:
            mask |= 1024
        if sp.yaw_rate is None:
            mask |= 2048
        return M.MAVLink_position_target_local_ned_message(
            self._boot_ms(snap), M.MAV_FRAME_LOCAL_NED, mask, *p, *v, *a, yaw, yaw_rate
        )


def home_position_message(autopilot: Autopilot, origin: Home, time_us: int = 0) -> Message:
    """HOME_POSITION of the autopilot's home (NED), geodetic about the world's origin."""
    home = [float(c) for c in autopilot.home]
    lat, lon, alt = ned_to_geodetic(home, origin)
    return M.MAVLink_home_position_message(
        clamp_int(float(lat) * 1e7, INT32_MIN, INT32_MAX),
        clamp_int(float(lon) * 1e7, INT32_MIN, INT32_MAX),
        clamp_int(float(alt) * 1000.0, INT32_MIN, INT32_MAX),
        home[0],
        home[1],
        home[2],
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        time_us,
    )


def mission_current_message(autopilot: Autopilot) -> Message:
    """MISSION_CURRENT with total (UINT16_MAX when no mission, per the spec) and mission_state:
    MAVSDK reports a mission finished only on MISSION_STATE_COMPLETE."""
    n = len(autopilot.mission)
    mode = 1 if autopilot.mode == Mode.MISSION else 2
    return M.MAVLink_mission_current_message(
        clamp_int(autopilot.mission_current, 0, UINT16_MAX - 1),
        n if n > 0 else UINT16_MAX,
        int(autopilot.mission_state),
        mode if n > 0 else 0,
    )
