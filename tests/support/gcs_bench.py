"""A fake `Autopilot` that records calls, a snapshot factory and wire helpers for the GCS-service
tests (tests/unit/link/gcs/). The fake implements only our own interface (sitl.control.interface);
the real clients come in the standalone tests. Every reply is packed and decoded again, so a field
out of range fails here, not in the runner."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import development as mavlink

from sitl.control.interface import (
    ACCEPTED,
    Estimate,
    Event,
    LandedState,
    MissionItem,
    MissionState,
    Mode,
    Outcome,
    Parameter,
    Result,
    Setpoint,
    Sticks,
)
from sitl.env.geodesy import Home
from sitl.link.gcs import GcsVehicle, VehicleSnapshot
from sitl.link.gcs.snapshot import GpsSolution
from sitl.model.quaternion import to_euler

GCS_SYS, GCS_COMP = 255, 190
LINK = 0


class FakeParameters:
    """An ordered fixed set, with range checks like the real one."""

    def __init__(self, params: list[Parameter]) -> None:
        self._list = params
        self._index = {p.name: i for i, p in enumerate(params)}

    def __len__(self) -> int:
        return len(self._list)

    def names(self) -> list[str]:
        return [p.name for p in self._list]

    def get(self, name: str) -> Parameter | None:
        i = self._index.get(name)
        return None if i is None else self._list[i]

    def by_index(self, index: int) -> Parameter | None:
        return self._list[index] if 0 <= index < len(self._list) else None

    def index_of(self, name: str) -> int:
        return self._index.get(name, -1)

    def set(self, name: str, value: float) -> Outcome:
        p = self.get(name)
        if p is None:
            return Outcome(Result.DENIED, f"{name}: unknown")
        if not math.isfinite(value):
            return Outcome(Result.DENIED, f"{name}: not a number")
        if not p.minimum <= value <= p.maximum:
            return Outcome(Result.DENIED, f"{name}: out of range")
        if p.kind == "int32" and value != int(value):
            return Outcome(Result.DENIED, f"{name}: must be an integer")
        p.value = float(value)
        return ACCEPTED


def default_parameters(n_extra: int = 60) -> FakeParameters:
    params = [
        Parameter("MIS_TAKEOFF_ALT", 2.5, minimum=0.0, maximum=80.0),
        Parameter("MPC_XY_CRUISE", 5.0, minimum=1.0, maximum=20.0),
        Parameter("COM_DISARM_LAND", 2.0, minimum=-1.0, maximum=20.0),
        Parameter("NAV_DLL_ACT", 0, kind="int32", minimum=0, maximum=5),
        Parameter("SYS_AUTOSTART", 10016, kind="int32", minimum=0, maximum=99999),
    ]
    params += [Parameter(f"TEST_P{i:03d}", float(i)) for i in range(n_extra)]
    return FakeParameters(params)


@dataclass
class FakeAutopilot:
    """Records every request; answers as configured (`refuse[name] = reason`)."""

    parameters: FakeParameters = field(default_factory=default_parameters)
    armed: bool = False
    mode: Mode = Mode.HOLD
    landed_state: LandedState = LandedState.ON_GROUND
    home: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mission: list[MissionItem] = field(default_factory=list)
    mission_current: int = 0
    mission_state: MissionState = MissionState.NO_MISSION
    failures: list[str] = field(default_factory=list)
    refuse: dict[str, str] = field(default_factory=dict)
    calls: list[tuple[str, tuple[Any, ...]]] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    heartbeats: list[int] = field(default_factory=list)
    setpoints: list[tuple[Setpoint, int]] = field(default_factory=list)

    def _do(self, name: str, *args: Any) -> Outcome:
        self.calls.append((name, args))
        if name in self.refuse:
            return Outcome(Result.DENIED, self.refuse[name])
        return ACCEPTED

    def called(self, name: str) -> list[tuple[Any, ...]]:
        return [a for n, a in self.calls if n == name]

    def prearm_failures(self) -> list[str]:
        return list(self.failures)

    def setpoint(self) -> Setpoint:
        return Setpoint(position=np.array([0.0, 0.0, -5.0]), yaw=0.0)

    def arm(self, force: bool = False) -> Outcome:
        o = self._do("arm", force)
        if o.accepted:
            self.armed = True
        return o

    def disarm(self, force: bool = False) -> Outcome:
        o = self._do("disarm", force)
        if o.accepted:
            self.armed = False
        return o

    def set_mode(self, mode: Mode) -> Outcome:
        o = self._do("set_mode", mode)
        if o.accepted:
            self.mode = mode
        return o

    def takeoff(self, altitude_m: float | None = None) -> Outcome:
        o = self._do("takeoff", altitude_m)
        if o.accepted:
            self.mode = Mode.TAKEOFF
        return o

    def land(self) -> Outcome:
        return self._do("land")

    def return_to_launch(self) -> Outcome:
        return self._do("return_to_launch")

    def hold(self) -> Outcome:
        o = self._do("hold")
        if o.accepted:
            self.mode = Mode.HOLD
        return o

    def goto(self, position: np.ndarray, yaw: float | None = None, speed: float | None = None) -> Outcome:
        return self._do("goto", np.array(position), yaw, speed)

    def set_home(self, position: np.ndarray | None = None) -> Outcome:
        return self._do("set_home", None if position is None else np.array(position))

    def upload_mission(self, items: list[MissionItem]) -> Outcome:
        o = self._do("upload_mission", list(items))
        if o.accepted:
            self.mission = list(items)
            self.mission_state = MissionState.NOT_STARTED
        return o

    def clear_mission(self) -> Outcome:
        o = self._do("clear_mission")
        if o.accepted:
            self.mission = []
            self.mission_state = MissionState.NO_MISSION
        return o

    def start_mission(self, first: int | None = None) -> Outcome:
        return self._do("start_mission", first)

    def set_mission_current(self, seq: int) -> Outcome:
        o = self._do("set_mission_current", seq)
        if o.accepted:
            self.mission_current = seq
        return o

    def set_offboard_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome:
        self.setpoints.append((setpoint, time_us))
        return self._do("set_offboard_setpoint")

    def gcs_heartbeat(self, time_us: int) -> None:
        self.heartbeats.append(time_us)

    def update(self, time_us: int, estimate: Estimate, battery: Any) -> np.ndarray:
        return np.zeros(4)

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out


class SticksAutopilot(FakeAutopilot):
    """A fake that also flies sticks and attitude targets (interface.SticksInput, AttitudeOffboard)."""

    def __init__(self) -> None:
        super().__init__()
        self.sticks: list[tuple[Sticks, int]] = []
        self.attitudes: list[tuple[Setpoint, int]] = []

    def manual_control(self, sticks: Sticks, time_us: int) -> Outcome:
        self.sticks.append((sticks, time_us))
        return self._do("manual_control")

    def set_attitude_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome:
        self.attitudes.append((setpoint, time_us))
        return self._do("set_attitude_setpoint")


@dataclass
class FakeFenceAutopilot(FakeAutopilot):
    """A FakeAutopilot that also takes fences and rally points (`interface.FenceAutopilot`)."""

    fence_breached: bool = False

    def upload_fence(self, fence: Any) -> Outcome:
        return self._do("upload_fence", fence)

    def upload_rally(self, points: np.ndarray) -> Outcome:
        return self._do("upload_rally", points)


HOME = Home()


def snapshot(
    time_us: int = 0,
    *,
    position: tuple[float, float, float] = (0.0, 0.0, 0.0),
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    yaw: float = 0.0,
    voltage: float = 12.4,
    remaining: float = 0.9,
    fix: int = 3,
    sensors: frozenset[str] = frozenset({"imu", "baro", "mag", "gps"}),
) -> VehicleSnapshot:
    """A snapshot without a world (the from_world path has its own test)."""
    from sitl.env.geodesy import ned_to_geodetic

    q = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    lat, lon, alt = ned_to_geodetic(np.array(position), HOME)
    gps = GpsSolution(time_us, fix, 10, 0.5, 1.0, float(lat), float(lon), float(alt), velocity, 0.0, float("nan"))
    return VehicleSnapshot(
        time_us=time_us,
        estimate=None,
        position_ned=position,
        velocity_ned=velocity,
        attitude=q,
        euler=to_euler(*(float(c) for c in q)),
        body_rate=(0.0, 0.0, 0.0),
        lat_deg=float(lat),
        lon_deg=float(lon),
        alt_msl_m=float(alt),
        relative_alt_m=-position[2],
        home_ned=(0.0, 0.0, 0.0),
        home_lat_deg=HOME.latitude_deg,
        home_lon_deg=HOME.longitude_deg,
        home_alt_msl_m=HOME.altitude_m,
        origin=HOME,
        battery_voltage_v=voltage,
        battery_current_a=1.5,
        battery_remaining=remaining,
        gps=gps,
        sensors=sensors,
        rotor_count=4,
    )


_GCS = mavlink.MAVLink(None, srcSystem=GCS_SYS, srcComponent=GCS_COMP)
_GCS.WIRE_PROTOCOL_VERSION = "2.0"


def wire(msg: Any, src: int = GCS_SYS, comp: int = GCS_COMP) -> Any:
    """`msg` as the vehicle receives it: packed by a GCS (sysid/compid in the header), decoded."""
    mav = mavlink.MAVLink(None, srcSystem=src, srcComponent=comp)
    mav.WIRE_PROTOCOL_VERSION = "2.0"
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


_VEHICLE_MAVS: dict[int, Any] = {}


def on_wire(replies: list[tuple[int, Any]], sysid: int = 1) -> list[tuple[int, Any]]:
    """Replies packed as the runner packs them and decoded again (a bad field fails here)."""
    mav = _VEHICLE_MAVS.setdefault(sysid, mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1))
    mav.WIRE_PROTOCOL_VERSION = "2.0"
    out = []
    for link, m in replies:
        decoded = mavlink.MAVLink(None).decode(bytearray(m.pack(mav)))
        assert decoded.get_srcSystem() == sysid and decoded.get_srcComponent() == 1
        out.append((link, decoded))
    return out


class Bench:
    """A GcsVehicle over a FakeAutopilot on link 0, with send/tick helpers that go over the wire."""

    def __init__(
        self, style: str = "px4", sysid: int = 1, autopilot: FakeAutopilot | None = None, *, sticks: bool = False,
        **kw: Any,
    ) -> None:  # fmt: skip
        if autopilot is None:
            autopilot = SticksAutopilot() if sticks else FakeAutopilot()
        self.ap = autopilot
        self.v = GcsVehicle(sysid, self.ap, style=style, **kw)
        self.v.add_link(LINK)
        self.sysid = sysid
        self.t = 0

    def send(self, msg: Any, link: int = LINK, src: int = GCS_SYS, comp: int = GCS_COMP) -> list[Any]:
        return [m for _, m in on_wire(self.v.handle(wire(msg, src, comp), link, self.t), self.sysid)]

    def tick(self, dt_us: int = 20_000, **snap: Any) -> list[tuple[int, Any]]:
        self.t += dt_us
        return on_wire(self.v.tick(self.t, snapshot(self.t, **snap)), self.sysid)

    def run(self, seconds: float, dt_us: int = 20_000, **snap: Any) -> list[tuple[int, Any]]:
        out = []
        for _ in range(round(seconds * 1e6 / dt_us)):
            out += self.tick(dt_us, **snap)
        return out

    def command(self, command: int, *params: float, target: tuple[int, int] = (1, 1)) -> list[Any]:
        p = [*params, *([0.0] * (7 - len(params)))]
        return self.send(mavlink.MAVLink_command_long_message(target[0], target[1], command, 0, *p))


def of_type(msgs: list[Any], kind: str) -> list[Any]:
    return [m for m in msgs if m.get_type() == kind]


HOME_LAT_E7, HOME_LON_E7 = round(HOME.latitude_deg * 1e7), round(HOME.longitude_deg * 1e7)


def mission_item(
    seq: int, mission_type: int = 0, *, frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, lat: int = HOME_LAT_E7
) -> Any:
    """Waypoint `seq` of a mission (1000e-7 ° north of the last), as MAVSDK and QGC send it."""
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 2.0, 0, float("nan"), lat + 1000 * seq,
        HOME_LON_E7, 10.0, mission_type,
    )  # fmt: skip


def upload_mission(b: Bench, n: int, mission_type: int = 0) -> list:
    """The upload handshake for `n` items, every request checked; the vehicle's last replies."""
    replies = b.send(mavlink.MAVLink_mission_count_message(1, 1, n, mission_type))
    for seq in range(n):
        (req,) = replies
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == seq and req.mission_type == mission_type
        assert (req.target_system, req.target_component) == (255, 190)
        b.t += 10_000
        replies = b.send(mission_item(seq, mission_type))
    return replies


def fence_item(
    seq: int,
    command: int,
    lat_e7: int,
    lon_e7: int,
    param1: float = 0.0,
    *,
    frame: int = mavlink.MAV_FRAME_GLOBAL_INT,
    z: float = 0.0,
    mission_type: int = mavlink.MAV_MISSION_TYPE_FENCE,
) -> Any:
    """A fence or rally MISSION_ITEM_INT as MAVSDK's geofence_impl builds it (current = 1 on seq 0,
    autocontinue 0, param1 the vertex count or radius, z 0)."""
    return mavlink.MAVLink_mission_item_int_message(
        1, 1, seq, frame, command, int(seq == 0), 0, param1, 0, 0, 0, lat_e7, lon_e7, z, mission_type
    )


def upload_items(b: Bench, items: list[Any]) -> list:
    """The upload handshake for these items (one mission_type), every request checked; the last replies."""
    mission_type = items[0].mission_type
    replies = b.send(mavlink.MAVLink_mission_count_message(1, 1, len(items), mission_type))
    for item in items:
        (req,) = replies
        assert req.get_type() == "MISSION_REQUEST_INT" and req.seq == item.seq
        b.t += 10_000
        replies = b.send(item)
    return replies
