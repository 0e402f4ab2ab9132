"""`controller = "px4"`: PX4 SITL flies the scenario through the simulator bridge.

    [controller]
    kind = "px4"
    instance = 0             # PX4 -i N: it connects to the simulator port 4560 + N (TCP)
    command_port = 18570     # PX4's GCS MAVLink link (UDP, local port 18570 + N): commands go here
    connect_timeout_s = 60   # wall seconds to wait for PX4 to connect (boot), then an error

Start PX4 SITL without its own simulator (`PX4_SIM_MODEL=none_iris make px4_sitl` or
`build/px4_sitl_default/bin/px4 -i 0` with `PX4_SIMULATOR=none`) before or after `sitl test`.
The world is served by `sitl.link.lockstep.VehicleServer` (the same bridge as `sitl run`), and
the scenario stays in charge of the rest:

- **time**: PX4 drives lockstep; after each physics step the server thread hands the step to the
  scenario (which observes, evaluates conditions, fires events) and waits for it, so faults land
  on exactly the step they are scheduled on and pausing the scenario pauses PX4's clock too;
- **faults and environment** act in the simulator (rotor efficiency, sensor layer, GPS, wind),
  so PX4 sees them in HIL_SENSOR / HIL_GPS as it would on a real vehicle;
- **checks** are judged on simulator truth; `armed` is PX4's (HIL_ACTUATOR_CONTROLS mode bit)
  and `mode` the one PX4's HEARTBEAT reports (decoded to the built-in names: hold, mission, …);
- **commands** go to PX4 as MAVLink over UDP (COMMAND_LONG arm/takeoff/land/RTL/DO_SET_MODE,
  COMMAND_INT DO_REPOSITION, the mission upload protocol, SET_POSITION_TARGET_LOCAL_NED, PARAM_SET),
  sent at their sim time; PX4's COMMAND_ACKs come back into the run's log. A GCS heartbeat goes
  out every sim second. A battery `voltage_drop` does not reach PX4 (it simulates its own battery
  from its parameters; `remaining` drops the simulator's state of charge only).
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.control.interface import Setpoint
from sitl.env.geodesy import ned_to_geodetic
from sitl.link.gcs.identity import (
    PX4_MAIN_ALTCTL,
    PX4_MAIN_AUTO,
    PX4_MAIN_MANUAL,
    PX4_MAIN_OFFBOARD,
    PX4_MAIN_POSCTL,
    PX4_MAIN_STABILIZED,
    PX4_SUB_AUTO_LAND,
    PX4_SUB_AUTO_LOITER,
    PX4_SUB_AUTO_MISSION,
    PX4_SUB_AUTO_READY,
    PX4_SUB_AUTO_RTL,
    PX4_SUB_AUTO_TAKEOFF,
)

log = logging.getLogger("sitl.scenario")

CUSTOM_MODE = float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)  # DO_SET_MODE param 1: param 2/3 are PX4's modes
FORCE = 21196.0  # ARM_DISARM param 2: arm/disarm whatever the checks say (MAVLink's magic number)
PX4_SIMULATOR_PORT = 4560
PX4_GCS_PORT = 18570
_MODES = {  # (PX4 main mode, sub mode) → the scenario's mode name
    (PX4_MAIN_POSCTL, 0): "position",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER): "hold",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF): "takeoff",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION): "mission",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL): "rtl",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND): "land",
    (PX4_MAIN_OFFBOARD, 0): "offboard",
    (PX4_MAIN_ALTCTL, 0): "altitude",
    (PX4_MAIN_MANUAL, 0): "manual",
    (PX4_MAIN_STABILIZED, 0): "stabilized",
    (PX4_MAIN_AUTO, PX4_SUB_AUTO_READY): "ready",
}
# POSITION_TARGET_TYPEMASK bits: what a SET_POSITION_TARGET_LOCAL_NED leaves out
IGNORE_POSITION = (
    mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE
)
IGNORE_VELOCITY = (
    mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE
)
IGNORE_ACCELERATION = (
    mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
)
IGNORE_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
IGNORE_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
SETPOINT_PERIOD_US = 50_000  # offboard setpoints at 20 Hz of sim time (PX4 needs > 2 Hz)


class Px4Pilot:
    """The bridge to PX4: a VehicleServer on the simulator port, a MAVLink command link."""

    def __init__(self, run: Any) -> None:
        from pymavlink import mavutil

        from sitl.link.lockstep import LockstepConfig, VehicleServer
        from sitl.link.server import Endpoint

        o = run.spec.controller.options
        self.instance = int(o.get("instance", 0))
        host = str(o.get("host", "127.0.0.1"))
        self.connect_timeout_s = float(o.get("connect_timeout_s", 60.0))
        self.step_timeout_s = float(o.get("step_timeout_s", 10.0))
        speed = o.get("lockstep_speed")
        port = int(o.get("listen_port", PX4_SIMULATOR_PORT + self.instance))
        self.server = VehicleServer(
            run.world,
            LockstepConfig(speed=speed, system_id=self.instance + 1),
            f"scenario {run.spec.name} (PX4 instance {self.instance})",
            dict(run.spec.initial),
        )
        self.endpoint = Endpoint(self.server, "tcp", host, port)
        self.port = self.endpoint.port
        self._stepped = threading.Semaphore(0)
        self._permit = threading.Semaphore(0)
        self._holding = False
        self._closed = threading.Event()
        self._first = True
        run.world.add_observer(self._gate)
        self._home = run.world.environment.home
        self._mode = "unknown"
        self._acks: list[str] = []
        self._lock = threading.Lock()
        self._next_heartbeat_us = 0
        self._next_setpoint_us = 0
        self._mission: list[Any] = []
        command_port = int(o.get("command_port", PX4_GCS_PORT + self.instance))
        self.mav = mavutil.mavlink_connection(
            f"udpout:{host}:{command_port}", source_system=255, source_component=190, dialect="common"
        )
        self._reader = threading.Thread(target=self._read, name="sitl-scenario-px4-mavlink", daemon=True)
        self._reader.start()
        self.endpoint.start()

    # --- the lockstep hand-off --------------------------------------------------------------
    def _gate(self, world: Any) -> None:
        """In the server thread after each physics step: hand the step over, wait for the next."""
        if self._closed.is_set():
            return
        self._stepped.release()
        while not self._permit.acquire(timeout=0.5):
            if self._closed.is_set():
                return

    def step(self, run: Any) -> None:
        if self._holding:
            self._permit.release()
            self._holding = False
        timeout = self.connect_timeout_s if self._first else self.step_timeout_s
        if not self._stepped.acquire(timeout=timeout):
            what = (
                (
                    f"PX4 did not connect to tcp:{self.endpoint.host}:{self.port} within {timeout:g} s "
                    "(start PX4 SITL with PX4_SIMULATOR=none)"
                )
                if self._first
                else (f"PX4 stopped stepping for {timeout:g} s")
            )
            raise RuntimeError(what)
        self._first = False
        self._holding = True
        self._drain(run)
        t = run.time_us
        if t >= self._next_heartbeat_us:
            self._next_heartbeat_us = t + 1_000_000
            self.mav.mav.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active

    @property
    def armed(self) -> bool:
        return bool(self.server.armed)

    @property
    def mode(self) -> str:
        return self._mode

    def close(self) -> None:
        self._closed.set()
        self._permit.release()
        try:
            self.endpoint.stop()
        finally:
            self.mav.close()

    # --- MAVLink ----------------------------------------------------------------------------
    def _read(self) -> None:
        while not self._closed.is_set():
            try:
                msg = self.mav.recv_match(blocking=True, timeout=0.2)
            except Exception:  # a closed socket at shutdown
                return
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.autopilot == 12:
                main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
                self._mode = _MODES.get((main, sub if main == 4 else 0), f"px4 {main}.{sub}")
            elif kind == "COMMAND_ACK":
                with self._lock:
                    self._acks.append(f"PX4 COMMAND_ACK {msg.command}: result {msg.result}")
            elif kind == "STATUSTEXT":
                with self._lock:
                    self._acks.append(f"PX4: {msg.text}")
            elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.seq < len(self._mission):
                self._send_item(msg.seq)
            elif kind == "MISSION_ACK":
                with self._lock:
                    self._acks.append(f"PX4 MISSION_ACK: type {msg.type}")

    def _drain(self, run: Any) -> None:
        with self._lock:
            acks, self._acks = self._acks, []
        for text in acks:
            run.note("stack", text)

    def _long(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.mav.mav.command_long_send(self.instance + 1, 1, command, 0, *p)

    def _global(self, run: Any, ned: np.ndarray) -> tuple[float, float, float]:
        lat, lon, alt = ned_to_geodetic(np.asarray(ned, dtype=float), self._home)
        return float(lat), float(lon), float(alt)

    def command(self, run: Any, name: str, a: dict[str, Any]) -> str:
        nan = math.nan
        if name in ("arm", "disarm"):
            arm = 1.0 if name == "arm" else 0.0
            self._long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, arm, FORCE if a.get("force") else 0.0)
        elif name == "takeoff":
            alt = a.get("altitude")
            altitude = nan if alt is None else self._home.altitude_m + alt
            self._long(mavlink.MAV_CMD_NAV_TAKEOFF, -1.0, 0.0, 0.0, nan, nan, nan, altitude)
        elif name == "land":
            self._long(mavlink.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, nan, nan, nan, nan)
        elif name == "rtl":
            self._long(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        elif name == "hold":
            self._long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM_MODE, PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)
        elif name == "goto":
            lat, lon, alt = self._global(run, run.ned_of(a["position"]))
            yaw = a.get("yaw_deg")
            self.mav.mav.command_int_send(
                self.instance + 1,
                1,
                mavlink.MAV_FRAME_GLOBAL,
                mavlink.MAV_CMD_DO_REPOSITION,
                0,
                0,
                a.get("speed") or -1.0,
                mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE,
                0.0,
                nan if yaw is None else math.radians(yaw),
                round(lat * 1e7),
                round(lon * 1e7),
                alt,
            )
        elif name == "mission":
            from .pilots import mission_items

            self._mission = mission_items(run, a)
            self.mav.mav.mission_count_send(self.instance + 1, 1, len(self._mission), 0)
            if a.get("start", True):
                self._long(mavlink.MAV_CMD_MISSION_START, 0.0, float(len(self._mission) - 1))
        elif name == "setpoint":
            from .pilots import offboard_setpoint

            sp = offboard_setpoint(a)
            run.clear_streams(Setpoint)
            stream_s = float(a.get("stream_s", 0.0))
            run.stream(run.time_us + round(stream_s * 1e6) if stream_s > 0 else run.end_us + 1, sp)
            self._next_setpoint_us = 0
            self.stream_setpoint(run, sp)
            self._long(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM_MODE, PX4_MAIN_OFFBOARD)
        elif name == "set_param":
            self.mav.mav.param_set_send(
                self.instance + 1, 1, a["param"].encode(), float(a["value"]), mavlink.MAV_PARAM_TYPE_REAL32
            )
        else:
            return f"unsupported command {name!r}"
        return "sent to PX4"

    def _send_item(self, seq: int) -> None:
        item = self._mission[seq]
        local = item.frame == mavlink.MAV_FRAME_LOCAL_NED
        if local:
            lat, lon, alt = self._global(None, np.array([item.x, item.y, item.z]))
            # PX4 refuses LOCAL_NED items
            frame, x, y, z = mavlink.MAV_FRAME_GLOBAL, round(lat * 1e7), round(lon * 1e7), alt
        else:
            frame, x, y, z = item.frame, round(item.x * 1e7), round(item.y * 1e7), item.z
        self.mav.mav.mission_item_int_send(
            self.instance + 1,
            1,
            seq,
            frame,
            item.command,
            0,
            1,
            item.param1,
            item.param2,
            item.param3,
            item.param4,
            x,
            y,
            z,
            0,
        )

    def setpoint_ned(self) -> None:
        """PX4's own setpoint is not on the simulator link: nothing to draw."""
        return None

    def stream_setpoint(self, run: Any, sp: Any) -> None:
        t = run.time_us
        if t < self._next_setpoint_us:
            return
        self._next_setpoint_us = t + SETPOINT_PERIOD_US
        nan = math.nan
        p = sp.position if sp.position is not None else [nan] * 3
        v = sp.velocity if sp.velocity is not None else [nan] * 3
        mask = (IGNORE_POSITION if sp.position is None else 0) | (IGNORE_VELOCITY if sp.velocity is None else 0)
        mask |= IGNORE_ACCELERATION | IGNORE_YAW_RATE | (0 if sp.yaw is not None else IGNORE_YAW)
        self.mav.mav.set_position_target_local_ned_send(
            t // 1000 & 0xFFFFFFFF,
            self.instance + 1,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            mask,
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(v[0]),
            float(v[1]),
            float(v[2]),
            0.0,
            0.0,
            0.0,
            sp.yaw if sp.yaw is not None else 0.0,
            0.0,
        )
