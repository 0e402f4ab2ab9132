"""A PX4-contract test double: PX4's side of the simulator link, as `SimulatorMavlink.cpp` plays it.

What PX4 (src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp, main, 2025) does, and what
this double therefore does:

- `run()`: a TCP *client*. It loops `socket()`, `setsockopt(TCP_NODELAY)`, `connect()`; on failure
  it closes the socket and retries after `system_usleep(500)` (500 µs), forever. Here: the same,
  until `connect_timeout_s`.
- On connect the sender thread (`send()`) first calls `send_heartbeat()` (HEARTBEAT, type 0,
  autopilot 12 = MAV_AUTOPILOT_PX4, base_mode 128 only if armed), then `run()` calls
  `request_hil_state_quaternion()`: COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL (511), target 0/0,
  param1 = 115 (HIL_STATE_QUATERNION), param2 = 5e3 µs. Both from (MAV_SYS_ID, MAV_COMP_ID), i.e.
  (instance + 1, 1).
- `simulator_mavlink_main("start")` blocks the boot until `has_initialized()`, which
  `handle_message_hil_sensor()` sets on the first HIL_SENSOR with `id == 0`; that message's
  `time_usec` becomes PX4's clock (`px4_clock_settime`), so every later `hrt_absolute_time()` is
  sim time. HIL_SENSOR with another id does not move the clock.
- `update_sensors()` takes a group only when its bits are all set,
  `(fields_updated & X) == X` with SensorSource (SimulatorMavlink.hpp) ACCEL 0x7, GYRO 0x38, MAG
  0x1C0, BARO 0x1A00, DIFF_PRESS 0x400; accel/gyro id 0 is a FIFO with a ±16 g / ±2000 °/s range;
  pressure is hPa (×100 to Pa), diff pressure hPa; an id ≥ 3 (accel/gyro) or ≥ 2 (mag/baro) is an
  error.
- `handle_message_hil_gps()`: lat/lon ÷ 1e7, alt ÷ 1e3 (mm), eph/epv × 1e-2 (cm → m), vel/vn/ve/vd
  ÷ 100 (cm/s), cog cdeg with 65535 = unknown, satellites_used = satellites_visible.
  `handle_message_hil_state_quaternion()`: ground truth only, lat/lon degE7, alt mm, v cm/s.
  `publish_distance_topic()`: distances cm, covariance cm². `handle_message_optical_flow()`:
  integrated rad, distance < 0 = unknown.
- `send()` → `send_controls()` → `actuator_controls_from_outputs()`: one HIL_ACTUATOR_CONTROLS per
  control cycle once outputs exist (`_actuator_outputs.timestamp > 0`, i.e. after boot): it is
  memset to zero, `time_usec = hrt_absolute_time()` (the last HIL_SENSOR's time), `controls[i]`
  = the outputs only when armed, `mode = 1 | 128·armed`, `flags = 1` (ENABLE_LOCKSTEP_SCHEDULER).
- `send_mavlink_message()` writes one whole frame per `send()`; the receive loop polls with a
  1000 ms timeout and logs `poll timeout` when the simulator is silent.

The double answers each HIL_SENSOR (id 0) with exactly one HIL_ACTUATOR_CONTROLS, optionally only
after a wall-clock boot delay (PX4 takes ≈ 1.2 s to publish its first outputs), records everything
it receives with the wall time of arrival, and offers the contract checks as methods that raise
`ContractError` with the evidence. It decodes with pymavlink's own parser, never `sitl.link`'s, so
a bug in the code under test cannot hide itself.
"""

from __future__ import annotations

import contextlib
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink
from threaded_double import ThreadedDouble

DT_US = 4000  # PX4 SITL lockstep period (250 Hz HIL_SENSOR)
PX4_HOME = (47.397742, 8.545594, 488.0)  # PX4's default SITL home: lat °, lon °, alt m MSL
MAG_FIELD_GAUSS = 0.48  # |B| at PX4's home (WMM), gauss
PRESSURE_AT_HOME_HPA = 1013.25 * (1.0 - 2.25577e-5 * PX4_HOME[2]) ** 5.25588  # ISA, ≈ 955 hPa

ACCEL, GYRO, MAG, BARO, DIFF_PRESS = 0x7, 0x38, 0x1C0, 0x1A00, 0x400  # SensorSource
GROUPS = {"accel": ACCEL, "gyro": GYRO, "mag": MAG, "baro": BARO, "diff_pressure": DIFF_PRESS}
KNOWN_FIELDS = ACCEL | GYRO | MAG | BARO | DIFF_PRESS

MODE_FLAG_CUSTOM = 1  # mode_flag_custom in SimulatorMavlink.cpp
MODE_FLAG_ARMED = 128  # mode_flag_armed (MAV_MODE_FLAG_SAFETY_ARMED)
LOCKSTEP_FLAG = 1
MAV_AUTOPILOT_PX4 = 12
EARTH_RADIUS_M = 6_378_137.0
G = 9.80665

MotorCommand = Callable[[int, Any], Sequence[float]]


class ContractError(AssertionError):
    """The simulator broke PX4's contract; the message says where and with which values."""


@dataclass
class Received:
    msg: Any  # a pymavlink message
    wall: float  # time.monotonic() at arrival

    @property
    def name(self) -> str:
        return self.msg.get_type()


@dataclass
class Reply:
    time_usec: int
    controls: list[float]
    mode: int
    wall: float


def frame(msg: Any, system: int = 1, component: int = 1, seq: int = 0) -> bytes:
    """One whole MAVLink 2 frame of `msg` (for injecting hand-made input)."""
    mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.seq = seq
    return bytes(msg.pack(mav))


def actuator_controls(time_usec: int, controls: Sequence[float], armed: bool = True) -> Any:
    values = [float(c) for c in controls][:16]
    values += [0.0] * (16 - len(values))
    return mavlink.MAVLink_hil_actuator_controls_message(
        time_usec, values, MODE_FLAG_CUSTOM | (MODE_FLAG_ARMED if armed else 0), LOCKSTEP_FLAG
    )


def _materialize(data: bytes | Callable[[int], bytes], time_us: int) -> bytes:
    return bytes(data(time_us)) if callable(data) else bytes(data)


def ned_offset_m(lat_deg: float, lon_deg: float, ref: tuple[float, float] = PX4_HOME[:2]) -> tuple[float, float]:
    """North and east metres of (lat, lon) from `ref`, flat-earth (good to mm over tens of metres)."""
    north = math.radians(lat_deg - ref[0]) * EARTH_RADIUS_M
    east = math.radians(lon_deg - ref[1]) * EARTH_RADIUS_M * math.cos(math.radians(ref[0]))
    return north, east


class Px4Double(ThreadedDouble):
    """PX4 SITL's simulator link (`SimulatorMavlink`) as a test double, on its own thread.

    `armed_after_us` / `disarm_after_us`: sim times (µs) from which it reports armed / disarmed
    (None = never); `arm()` / `disarm()` override them. `motor_command(time_us, hil_sensor)` gives
    the motor outputs while armed (clipped to [0, 1] as PX4's motor outputs are). `boot_delay_s`:
    wall seconds after the first HIL_SENSOR before the first reply. `zero_when_disarmed=False`
    sends the commanded motors even while disarmed (unlike PX4), to test the simulator's mode bit.
    """

    def __init__(
        self,
        port: int,
        host: str = "127.0.0.1",
        *,
        armed_after_us: int | None = None,
        disarm_after_us: int | None = None,
        motor_command: MotorCommand | None = None,
        boot_delay_s: float = 0.0,
        system_id: int = 1,
        component_id: int = 1,
        truth_interval_us: float | None = 5e3,
        connect_timeout_s: float = 60.0,
        zero_when_disarmed: bool = True,
        name: str | None = None,
    ) -> None:
        super().__init__()
        self.host, self.port = host, port
        self.name = name or f"px4 double → {host}:{port}"
        self.armed_after_us = armed_after_us
        self.disarm_after_us = disarm_after_us
        self.motor_command = motor_command or (lambda _t, _s: [0.0, 0.0, 0.0, 0.0])
        self.boot_delay_s = boot_delay_s
        self.system_id, self.component_id = system_id, component_id
        self.truth_interval_us = truth_interval_us
        self.connect_timeout_s = connect_timeout_s
        self.zero_when_disarmed = zero_when_disarmed

        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.sock: socket.socket | None = None
        self._send_lock = threading.Lock()
        self._cv = threading.Condition()
        self._paused = threading.Event()
        self._injections: list[bytes | Callable[[int], bytes]] = []
        self._after: list[bytes | Callable[[int], bytes]] = []
        self._arm_override: bool | None = None

        self.connected = threading.Event()
        self.initialized = threading.Event()  # the first HIL_SENSOR id 0 has set the clock
        self.clock_us: int | None = None
        self.received: list[Received] = []
        self.sensors: list[Received] = []  # HIL_SENSOR id 0, in arrival order
        self.replies: list[Reply] = []
        self.first_sensor_wall: float | None = None
        self.first_reply_sensor_index: int | None = None  # index in `sensors` of the first one answered
        self.bad_frames = 0  # frames pymavlink refused (bad CRC, ...)
        self.not_mavlink2 = 0  # frames that were not MAVLink 2 (HIL_SENSOR.id needs v2)
        self.closed_by_peer = False
        self.error: BaseException | None = None
        self._answered_index = -1

    # --- lifecycle ---------------------------------------------------------------------------
    def _after_stop(self) -> None:
        """Close the connection cleanly (FIN), as a PX4 that shuts down."""
        self._close(abort=False)

    def vanish(self) -> None:
        """Disappear mid-run: reset the connection (RST, no goodbye), as a killed PX4."""
        self._stop.set()
        self._close(abort=True)
        if self._thread is not None:
            self._thread.join(3.0)

    def _close(self, abort: bool) -> None:
        sock, self.sock = self.sock, None
        if sock is None:
            return
        with contextlib.suppress(OSError):
            if abort:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            else:
                sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            sock.close()

    # --- control from the test -----------------------------------------------------------------
    def pause(self) -> None:
        """Stop answering (PX4 hung); messages are still received and recorded."""
        self._paused.set()

    def resume(self) -> None:
        """Answer again, starting with the newest unanswered HIL_SENSOR."""
        self._paused.clear()

    def arm(self) -> None:
        self._arm_override = True

    def disarm(self) -> None:
        self._arm_override = False

    def inject(self, data: bytes | Callable[[int], bytes], *, after: bool = False) -> None:
        """Send `data` in the same write as the next reply, just before it (or just after it).

        `data` may be a function of the sim time the reply answers (to forge frames for that step)."""
        with self._cv:
            (self._after if after else self._injections).append(data)

    def send_raw(self, data: bytes) -> None:
        """Send `data` now, whole."""
        sock = self.sock
        if sock is None:
            raise ConnectionError(f"{self.name}: not connected")
        with self._send_lock:
            sock.sendall(data)

    def armed_at(self, time_us: int) -> bool:
        if self._arm_override is not None:
            return self._arm_override
        if self.armed_after_us is None or time_us < self.armed_after_us:
            return False
        return self.disarm_after_us is None or time_us < self.disarm_after_us

    # --- waiting ------------------------------------------------------------------------------
    def wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        with self._cv:
            while not predicate():
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self._thread is not None and not self._thread.is_alive()):
                    return predicate()
                self._cv.wait(min(remaining, 0.05))
        return True

    def wait_sensors(self, n: int, timeout: float = 30.0) -> list[Received]:
        """Block until `n` HIL_SENSOR (id 0) have arrived in total; ContractError if they do not."""
        if not self.wait_until(lambda: len(self.sensors) >= n, timeout):
            raise ContractError(
                f"{self.name}: {len(self.sensors)} HIL_SENSOR after {timeout} s, expected {n} "
                f"(replies sent {len(self.replies)}, last sensor t={self.clock_us}, error={self.error!r})"
            )
        return self.sensors[:n]

    def wait_quiet(self, quiet_s: float = 0.3, timeout: float = 10.0) -> int:
        """After `pause`: block until no HIL_SENSOR has arrived for `quiet_s` of wall time (the one
        a reply already on its way released is in, however loaded the machine), and return how
        many there are; ContractError if they keep coming for `timeout`."""
        deadline = time.monotonic() + timeout
        n, since = len(self.sensors), time.monotonic()
        while time.monotonic() < deadline:
            time.sleep(0.02)
            if len(self.sensors) != n:
                n, since = len(self.sensors), time.monotonic()
            elif time.monotonic() - since >= quiet_s:
                return n
        raise ContractError(f"{self.name}: HIL_SENSOR still arriving {timeout} s after the pause ({n} so far)")

    def wait_more_sensors(self, n: int, timeout: float = 30.0) -> list[Received]:
        start = len(self.sensors)
        self.wait_sensors(start + n, timeout)
        return self.sensors[start : start + n]

    # --- the PX4 side ---------------------------------------------------------------------------
    def _connect(self) -> socket.socket:
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            try:
                sock.connect((self.host, self.port))
                return sock
            except OSError:
                sock.close()
                if time.monotonic() > deadline or self._stop.is_set():
                    raise
                time.sleep(500e-6)  # PX4: system_usleep(500)

    def _run(self) -> None:
        try:
            self.sock = self._connect()
            self.sock.settimeout(0.02)
            self.connected.set()
            hb = mavlink.MAVLink_heartbeat_message(0, MAV_AUTOPILOT_PX4, 0, 0, 0, 3)
            self._send_msg(hb)
            if self.truth_interval_us is not None:
                self._send_msg(
                    mavlink.MAVLink_command_long_message(
                        0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, self.truth_interval_us, 0, 0, 0, 0, 0,
                    )
                )  # fmt: skip
            while not self._stop.is_set():
                sock = self.sock
                if sock is None:
                    return
                try:
                    data = sock.recv(65536)
                except TimeoutError:
                    data = None
                if data == b"":
                    self.closed_by_peer = True
                    return
                now = time.monotonic()
                if data:
                    self._feed(data, now)
                self._maybe_reply(now)
        except OSError as e:
            if not self._stop.is_set():
                self.error = e
        except BaseException as e:  # a bug in the double or a callback: keep it for the test to see
            self.error = e
        finally:
            with self._cv:
                self._cv.notify_all()

    def _feed(self, data: bytes, now: float) -> None:
        msgs = self._parser.parse_buffer(data) or []
        with self._cv:
            for msg in msgs:
                if msg.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                    continue
                if msg.get_msgbuf()[0] != 0xFD:
                    self.not_mavlink2 += 1
                r = Received(msg, now)
                self.received.append(r)
                if msg.get_type() == "HIL_SENSOR" and msg.id == 0:
                    self.clock_us = int(msg.time_usec)  # px4_clock_settime
                    if self.first_sensor_wall is None:
                        self.first_sensor_wall = now
                    self.sensors.append(r)
                    self.initialized.set()
                    # one control cycle per clock step; a burst of sensors (boot) each gets one
                    self._reply_due(now)
            self._cv.notify_all()

    def _maybe_reply(self, now: float) -> None:
        with self._cv:
            if self._answered_index < len(self.sensors) - 1:
                self._reply_due(now)

    def _reply_due(self, now: float) -> None:
        """Answer the newest HIL_SENSOR (PX4's clock) unless it is answered, or PX4 is booting/hung."""
        if self._paused.is_set() or self.first_sensor_wall is None:
            return
        if now - self.first_sensor_wall < self.boot_delay_s:
            return  # PX4 is still booting: no actuator outputs yet
        index = len(self.sensors) - 1
        if index <= self._answered_index:
            return
        self._answered_index = index
        sensor = self.sensors[index].msg
        t = int(sensor.time_usec)
        armed = self.armed_at(t)
        controls = [0.0] * 16  # memset(msg, 0, ...)
        if armed or not self.zero_when_disarmed:
            for i, c in enumerate(self.motor_command(t, sensor)):
                controls[i] = min(max(float(c), 0.0), 1.0)
        msg = actuator_controls(t, controls, armed)
        before, self._injections = self._injections, []
        after, self._after = self._after, []
        payload = b"".join(
            [_materialize(d, t) for d in before] + [bytes(msg.pack(self._mav))] + [_materialize(d, t) for d in after]
        )
        sock = self.sock
        if sock is None:
            return
        with self._send_lock:
            sock.settimeout(10.0)
            try:
                sock.sendall(payload)
            finally:
                sock.settimeout(0.02)
        if self.first_reply_sensor_index is None:
            self.first_reply_sensor_index = index
        self.replies.append(Reply(t, controls, int(msg.mode), time.monotonic()))

    def _send_msg(self, msg: Any) -> None:
        sock = self.sock
        if sock is None:
            raise ConnectionError(f"{self.name}: not connected")
        with self._send_lock:
            sock.sendall(bytes(msg.pack(self._mav)))

    # --- records --------------------------------------------------------------------------------
    def messages(self, name: str) -> list[Received]:
        with self._cv:
            return [r for r in self.received if r.name == name]

    def lockstep_sensors(self) -> list[Received]:
        """HIL_SENSOR from the first one answered on (the lockstep part of the session)."""
        with self._cv:
            if self.first_reply_sensor_index is None:
                return []
            return self.sensors[self.first_reply_sensor_index :]

    def boot_sensors(self) -> list[Received]:
        """HIL_SENSOR that arrived before the first reply (the simulator paces these)."""
        with self._cv:
            end = self.first_reply_sensor_index if self.first_reply_sensor_index is not None else len(self.sensors)
            return self.sensors[:end]

    # --- the contract checks ----------------------------------------------------------------------
    def check_timestamps(self, dt_us: int = DT_US, sensors: list[Received] | None = None) -> int:
        """HIL_SENSOR time_usec strictly increases by exactly `dt_us`; returns how many were checked."""
        sensors = self.sensors if sensors is None else sensors
        if len(sensors) < 2:
            raise ContractError(f"{self.name}: only {len(sensors)} HIL_SENSOR to check")
        for k in range(1, len(sensors)):
            a, b = sensors[k - 1].msg.time_usec, sensors[k].msg.time_usec
            if b - a != dt_us:
                raise ContractError(
                    f"{self.name}: HIL_SENSOR #{k} time_usec {b} follows {a}: step {b - a} µs, expected {dt_us}"
                )
        return len(sensors)

    def check_field_groups(self, sensors: list[Received] | None = None) -> dict[str, int]:
        """Every group in fields_updated is whole; IMU in every message; mag and baro come regularly.

        Returns how many messages carried each group."""
        sensors = self.sensors if sensors is None else sensors
        counts = dict.fromkeys(GROUPS, 0)
        for k, r in enumerate(sensors):
            f = int(r.msg.fields_updated)
            if f & ~KNOWN_FIELDS:
                raise ContractError(f"{self.name}: HIL_SENSOR #{k} fields_updated {f:#x} has unknown bits")
            for group, mask in GROUPS.items():
                if f & mask not in (0, mask):
                    raise ContractError(
                        f"{self.name}: HIL_SENSOR #{k} fields_updated {f:#x}: {group} group partial "
                        f"({f & mask:#x} of {mask:#x}); PX4 ignores it ((fields & X) == X)"
                    )
                if f & mask:
                    counts[group] += 1
            if f & (ACCEL | GYRO) != ACCEL | GYRO:
                raise ContractError(f"{self.name}: HIL_SENSOR #{k} fields_updated {f:#x} without the IMU")
        span_s = (sensors[-1].msg.time_usec - sensors[0].msg.time_usec) * 1e-6 if sensors else 0.0
        for group in ("mag", "baro"):
            if span_s >= 0.1 and counts[group] < 10 * span_s:  # PX4 marks a sensor stale after ~100 ms
                raise ContractError(f"{self.name}: {group} group in {counts[group]} HIL_SENSOR over {span_s:.2f} s")
        return counts

    def check_imu_varies(self, sensors: list[Received] | None = None) -> None:
        """No two consecutive bit-identical IMU (or magnetometer) samples; no barometer stuck.

        Frozen values are what make PX4 call a sensor STALE. The barometer is held to PX4's own
        rule rather than to "never equal": its float32 hPa on the wire has a 6e-5 hPa step at
        955 hPa, so with 1 Pa noise two consecutive samples coincide by chance about once in 300;
        three in a row (≈ 1e-5) means it is stuck."""
        sensors = self.sensors if sensors is None else sensors

        def consecutive(mask: int, attrs: tuple[str, ...], what: str, allowed_repeats: int) -> None:
            last, repeats = None, 0
            for k, r in enumerate(sensors):
                if int(r.msg.fields_updated) & mask != mask:
                    continue
                values = struct.pack(f"{len(attrs)}f", *(getattr(r.msg, a) for a in attrs))
                repeats = repeats + 1 if values == last else 0
                if repeats >= allowed_repeats:
                    raise ContractError(
                        f"{self.name}: HIL_SENSOR #{k}: {what} bit-identical to the previous "
                        f"{repeats} sample(s): {struct.unpack(f'{len(attrs)}f', values)}"
                    )
                last = values

        consecutive(ACCEL | GYRO, ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro"), "IMU", 1)
        consecutive(MAG, ("xmag", "ymag", "zmag"), "magnetometer", 1)
        consecutive(BARO, ("abs_pressure",), "barometer", 2)

    def check_sensor_units(
        self,
        sensors: list[Received] | None = None,
        *,
        at_rest: bool = True,
        mag_gauss: float = MAG_FIELD_GAUSS,
        pressure_hpa: float = PRESSURE_AT_HOME_HPA,
        altitude_m: float = PX4_HOME[2],
    ) -> None:
        """Units PX4 reads: m/s² FRD, rad/s, gauss, hPa, m, °C; at rest also the values at home.

        At rest the accelerometer may be off by its turn-on bias (iris: σ 0.196 m/s² per axis),
        hence 1 m/s²: still far from a unit or sign mistake (g instead of m/s², z up)."""
        sensors = self.sensors if sensors is None else sensors
        for k, r in enumerate(sensors):
            m = r.msg
            f = int(m.fields_updated)
            where = f"{self.name}: HIL_SENSOR #{k} (t={m.time_usec})"
            values = [m.xacc, m.yacc, m.zacc, m.xgyro, m.ygyro, m.zgyro]
            if not all(math.isfinite(v) for v in values):
                raise ContractError(f"{where}: non-finite IMU {values}")
            acc = math.sqrt(m.xacc**2 + m.yacc**2 + m.zacc**2)
            gyro = math.sqrt(m.xgyro**2 + m.ygyro**2 + m.zgyro**2)
            if acc > 16 * G * 1.8 or gyro > math.radians(2000) * 1.8:
                raise ContractError(f"{where}: |accel| {acc:.1f} m/s², |gyro| {gyro:.1f} rad/s beyond sensor 0's range")
            if at_rest and (abs(m.zacc + G) > 1.0 or math.hypot(m.xacc, m.yacc) > 1.0 or gyro > 0.1):
                raise ContractError(
                    f"{where}: at rest expected accel ≈ (0, 0, −9.81) FRD and gyro ≈ 0, got "
                    f"({m.xacc:.3f}, {m.yacc:.3f}, {m.zacc:.3f}) m/s², |gyro| {gyro:.3f} rad/s"
                )
            if f & MAG:
                b = math.sqrt(m.xmag**2 + m.ymag**2 + m.zmag**2)
                if abs(b - mag_gauss) > 0.05:
                    raise ContractError(f"{where}: |mag| = {b:.4g}, expected ≈ {mag_gauss} gauss")
            if f & BARO:
                if not 300.0 < m.abs_pressure < 1100.0:
                    raise ContractError(f"{where}: abs_pressure {m.abs_pressure:.6g} is not hPa")
                if not -60.0 < m.temperature < 70.0:
                    raise ContractError(f"{where}: temperature {m.temperature:.6g} is not °C")
                if at_rest and (abs(m.abs_pressure - pressure_hpa) > 3.0 or abs(m.pressure_alt - altitude_m) > 25.0):
                    raise ContractError(
                        f"{where}: at home expected ≈ {pressure_hpa:.1f} hPa and pressure_alt ≈ {altitude_m} m, "
                        f"got {m.abs_pressure:.2f} hPa, {m.pressure_alt:.2f} m"
                    )
            if f & DIFF_PRESS and not (math.isfinite(m.diff_pressure) and abs(m.diff_pressure) < 50.0):
                raise ContractError(f"{where}: diff_pressure {m.diff_pressure:.6g} is not hPa")

    def check_gps(
        self,
        *,
        home: tuple[float, float, float] = PX4_HOME,
        offset_ne_m: tuple[float, float] = (0.0, 0.0),
        tolerance_m: float = 5.0,
        at_rest: bool = True,
    ) -> list[Received]:
        """HIL_GPS as PX4's EKF needs it: 3D fix, ≥ 6 satellites, eph ≤ 3 m, units degE7/mm/cm/cm/s."""
        gps = self.messages("HIL_GPS")
        if not gps:
            raise ContractError(f"{self.name}: no HIL_GPS")
        for k, r in enumerate(gps):
            m = r.msg
            where = f"{self.name}: HIL_GPS #{k} (t={m.time_usec})"
            if m.fix_type != 3 or m.satellites_visible < 6:
                raise ContractError(f"{where}: fix_type {m.fix_type}, {m.satellites_visible} satellites")
            if not (0 < m.eph <= 300 and 0 < m.epv <= 300):
                raise ContractError(f"{where}: eph {m.eph}, epv {m.epv} (cm) outside (0, 300]")
            north, east = ned_offset_m(m.lat * 1e-7, m.lon * 1e-7, home[:2])
            dn, de = north - offset_ne_m[0], east - offset_ne_m[1]
            if at_rest and math.hypot(dn, de) > tolerance_m:
                raise ContractError(f"{where}: {dn:.2f} m N, {de:.2f} m E from the expected spot (degE7?)")
            if at_rest and abs(m.alt - home[2] * 1000.0) > tolerance_m * 1000.0:
                raise ContractError(f"{where}: alt {m.alt}, expected ≈ {home[2] * 1000:.0f} mm")
            if m.vel != 65535 and abs(m.vel - math.hypot(m.vn, m.ve)) > 2.0:
                raise ContractError(f"{where}: vel {m.vel} ≠ |(vn, ve)| = {math.hypot(m.vn, m.ve):.1f} cm/s")
            if at_rest and max(abs(m.vn), abs(m.ve), abs(m.vd)) > 50:
                raise ContractError(f"{where}: at rest but v = ({m.vn}, {m.ve}, {m.vd}) cm/s")
            if not (m.cog == 65535 or 0 <= m.cog < 36000):
                raise ContractError(f"{where}: cog {m.cog} is not cdeg")
        return gps

    def check_truth(
        self,
        *,
        home: tuple[float, float, float] = PX4_HOME,
        offset_ne_m: tuple[float, float] = (0.0, 0.0),
        at_rest: bool = True,
    ) -> list[Received]:
        """HIL_STATE_QUATERNION: unit quaternion, degE7, mm; at rest exactly where it was spawned."""
        truth = self.messages("HIL_STATE_QUATERNION")
        if not truth:
            raise ContractError(f"{self.name}: no HIL_STATE_QUATERNION")
        for k, r in enumerate(truth):
            m = r.msg
            where = f"{self.name}: HIL_STATE_QUATERNION #{k} (t={m.time_usec})"
            norm = math.sqrt(sum(q * q for q in m.attitude_quaternion))
            if abs(norm - 1.0) > 1e-3:
                raise ContractError(f"{where}: |q| = {norm}")
            if at_rest:
                north, east = ned_offset_m(m.lat * 1e-7, m.lon * 1e-7, home[:2])
                if math.hypot(north - offset_ne_m[0], east - offset_ne_m[1]) > 0.05:
                    raise ContractError(f"{where}: ({north:.3f}, {east:.3f}) m N/E, expected {offset_ne_m}")
                if abs(m.alt - home[2] * 1000.0) > 50:
                    raise ContractError(f"{where}: alt {m.alt} mm, expected ≈ {home[2] * 1000:.0f}")
        return truth

    def check_sim_time(self) -> None:
        """Every time_usec is sim time: never ahead of the HIL_SENSOR that follows, never wall time."""
        with self._cv:
            received = list(self.received)
        pending: list[Received] = []
        for r in received:
            t = getattr(r.msg, "time_usec", None)
            if t is None:
                continue
            if t > 10**11:
                raise ContractError(f"{self.name}: {r.name} time_usec {t} looks like wall-clock time")
            if r.name == "HIL_SENSOR":
                for p in pending:
                    if p.msg.time_usec > r.msg.time_usec:
                        raise ContractError(
                            f"{self.name}: {p.name} t={p.msg.time_usec} ahead of the next "
                            f"HIL_SENSOR t={r.msg.time_usec}"
                        )
                pending = []
            else:
                pending.append(r)

    def check_all(self, *, at_rest: bool = True) -> None:
        sensors = self.sensors
        self.check_timestamps(sensors=sensors)
        self.check_field_groups(sensors)
        self.check_imu_varies(sensors)
        self.check_sensor_units(sensors, at_rest=at_rest)
        self.check_sim_time()
        if self.bad_frames or self.not_mavlink2:
            raise ContractError(f"{self.name}: {self.bad_frames} bad frames, {self.not_mavlink2} not MAVLink 2")

    # --- rates ------------------------------------------------------------------------------------
    @staticmethod
    def rate_hz(records: list[Received]) -> float:
        """Messages per second of sim time (by their time_usec)."""
        if len(records) < 2:
            return 0.0
        span = (records[-1].msg.time_usec - records[0].msg.time_usec) * 1e-6
        return (len(records) - 1) / span if span > 0 else math.inf

    @staticmethod
    def speed_factor(sensors: list[Received]) -> float:
        """Sim seconds per wall second over these HIL_SENSOR (by their arrival times)."""
        if len(sensors) < 2:
            raise ContractError("need two HIL_SENSOR for a speed factor")
        sim = (sensors[-1].msg.time_usec - sensors[0].msg.time_usec) * 1e-6
        wall = sensors[-1].wall - sensors[0].wall
        return sim / wall if wall > 0 else math.inf
