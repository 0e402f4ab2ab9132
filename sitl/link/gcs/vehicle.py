"""One standalone vehicle as ground stations see it: every micro-service behind two calls.

`handle(msg, link_id, time_us)` answers one received message; `tick(time_us, snapshot)` produces
what is due (telemetry, heartbeats, announcements of the stack's events, parameter-list and
mission-request continuations). Both return `(link_id, message)` pairs of the `development`
dialect, unpacked: the runner packs them with one `MAVLink(srcSystem=sysid, srcComponent=1)` per
(vehicle, link) — `sitl.link.mavlink.Encoder(sysid, 1, dialect=development)` does that. With
`frames=True` the hottest telemetry (HEARTBEAT, ATTITUDE, ATTITUDE_QUATERNION,
GLOBAL_POSITION_INT, LOCAL_POSITION_NED) comes as `Frame`s instead, which the runner packs with
`sitl.link.wire` (the same bytes; `Frame.pack(mav)` also packs them as a message would).
Messages for another system or component are ignored (counted in `ignored`); bad input is
refused and counted in `rejections`, never raised. All timing is sim µs as passed in.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np

from sitl.control import manual_input, offboard
from sitl.control.interface import AttitudeOffboard, Autopilot, Mode, Outcome, Result, SticksInput
from sitl.env.geodesy import Home, geodetic_to_ned, ned_to_geodetic

from .commands import CommandService, autopilot_version
from .common import (
    AUTOPILOT_COMPONENT,
    STYLES,
    Context,
    Frame,
    Ignored,
    Message,
    Outgoing,
    Reply,
    mavlink,
    new_rejections,
    targets_us,
)
from .identity import ModeCodec, heartbeat_fields, vehicle_type
from .missions import MissionService
from .parameters import ParameterService
from .services import StatusText, ftp_reply, ping_reply, timesync_reply
from .snapshot import PendingSnapshot, VehicleSnapshot
from .telemetry import (
    DATA_STREAMS,
    MAX_RATE_HZ,
    LinkStreams,
    TelemetryBuilder,
    TelemetryFrames,
    home_position_message,
)

M = mavlink
DEFAULT_EPOCH_UNIX_US = 1_767_225_600 * 1_000_000  # 2026-01-01T00:00:00Z: SYSTEM_TIME = this + sim time
UID_BASE = 0x4D41_5653_0000  # "MAVS" << 16: AUTOPILOT_VERSION.uid = base + sysid, stable across runs
MANUAL_MODES = (Mode.ALTITUDE, Mode.STABILIZED, Mode.ACRO)  # need an autopilot that flies sticks

log = logging.getLogger("sitl.link")


class GcsVehicle:
    """The ground-station protocol layer of one vehicle (system id `sysid`, component 1)."""

    def __init__(
        self,
        sysid: int,
        autopilot: Autopilot,
        *,
        style: str = "px4",
        rotor_count: int | None = None,
        vehicle: Any = None,
        vehicle_type: int | None = None,
        origin: Home | None = None,
        epoch_unix_us: int = DEFAULT_EPOCH_UNIX_US,
        uid: int | None = None,
        param_rate_hz: float = 1000.0,
        param_burst: int = 40,
        mission_timeout_us: int = 500_000,
        mission_retries: int = 5,
        frames: bool = False,
    ) -> None:
        if not 1 <= sysid <= 254:
            raise ValueError(f"sysid must be in [1, 254] (0 is broadcast, 255 a GCS), got {sysid}")
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        self.sysid = sysid
        self.autopilot = autopilot
        self.style = style
        self.codec = ModeCodec(style, manual=isinstance(autopilot, SticksInput))
        if rotor_count is None:
            rotor_count = int(getattr(vehicle, "rotor_count", 4))
        self.rotor_count = rotor_count
        self.mav_type = _vehicle_type(rotor_count) if vehicle_type is None else vehicle_type
        self.origin = origin or Home()
        self.uid = UID_BASE + sysid if uid is None else uid
        self.rejections = new_rejections(sysid)
        self.ignored = Ignored()
        self._snapshot: VehicleSnapshot | None = None
        self._pending: PendingSnapshot | None = None  # the last tick's, not built yet
        self.intended_mode: Mode | None = None
        encoding = "bytewise" if style == "px4" else "c_cast"
        self.encoding_bit = (
            M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            if encoding == "bytewise"
            else M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
        )
        self.frames = TelemetryFrames() if frames else None
        self.telemetry = TelemetryBuilder(autopilot, self.codec, self.mav_type, epoch_unix_us, self.origin, self.frames)
        self.params = ParameterService(
            autopilot.parameters, self.rejections, encoding=encoding, rate_hz=param_rate_hz, burst=param_burst
        )
        self.missions = MissionService(
            autopilot, self.rejections, timeout_us=mission_timeout_us, retries=mission_retries, origin=self.origin
        )
        self.telemetry.fence_enabled = lambda: bool(self.missions.stored[M.MAV_MISSION_TYPE_FENCE])
        self.commands = CommandService(self)
        self.statustext = StatusText()
        self._links: dict[int, LinkStreams] = {}
        self._last_mission_current: int | None = None
        self._guided = False  # ArduPilot style: GUIDED asked for and granted as HOLD (see request_mode)

    # ---- links ------------------------------------------------------------------------------

    def add_link(self, link_id: int) -> None:
        """Start serving a link (a GCS socket/peer); its streams start at their default rates."""
        if link_id not in self._links:
            self._links[link_id] = LinkStreams()

    def remove_link(self, link_id: int) -> None:
        self._links.pop(link_id, None)
        self.params.drop_link(link_id)

    @property
    def links(self) -> list[int]:
        return list(self._links)

    def streams(self, link_id: int) -> LinkStreams:
        self.add_link(link_id)
        return self._links[link_id]

    def _all(self, msgs: list[Message]) -> list[Reply]:
        return [(link, m) for link in self._links for m in msgs]

    # ---- state helpers (used by the services) -----------------------------------------------

    @property
    def snapshot(self) -> VehicleSnapshot | None:
        """The last tick's snapshot (None before the first); a pending one is built here, on first use."""
        pending = self._pending
        if pending is not None:
            self._snapshot = pending()
            self._pending = None
        return self._snapshot

    @snapshot.setter
    def snapshot(self, value: VehicleSnapshot | None) -> None:
        self._snapshot = value
        self._pending = None

    def home_alt_msl(self) -> float:
        return self.origin.altitude_m - float(self.autopilot.home[2])

    def geodetic(self, ned: Any) -> tuple[float, float, float]:
        lat, lon, alt = ned_to_geodetic(np.asarray(ned, dtype=float), self.origin)
        return float(lat), float(lon), float(alt)

    def position(self) -> np.ndarray | None:
        """Where the vehicle is now (last snapshot), for commands relative to it."""
        return None if self.snapshot is None else np.array(self.snapshot.position_ned, dtype=float)

    def autopilot_version(self) -> Message:
        return autopilot_version(self.style, self.uid, self.encoding_bit)

    def home_position(self) -> Message:
        return home_position_message(self.autopilot, self.origin, 0 if self.snapshot is None else self.snapshot.time_us)

    def custom_mode(self) -> int:
        """The custom_mode we report: the autopilot's mode, or GUIDED while the ArduPilot-style
        GUIDED latch holds (see `request_mode`) or, ArduPilot style, while the autopilot holds a
        target a request gave (its `guided`: a takeoff's hold, a goto) — ArduCopter stays in
        GUIDED after a GUIDED takeoff, it does not switch to LOITER."""
        mode = self.autopilot.mode
        if self._guided and mode not in (Mode.HOLD, Mode.TAKEOFF):
            self._guided = False
        held = self.style == "ardupilot" and mode == Mode.HOLD and getattr(self.autopilot, "guided", False)
        if self._guided or held:
            return self.codec.custom_mode(Mode.OFFBOARD)
        return self.codec.custom_mode(mode)

    def heartbeat(self) -> Message:
        return M.MAVLink_heartbeat_message(*self._heartbeat_fields())

    def _heartbeat_fields(self) -> tuple[int, int, int, int, int, int]:
        snap = self.snapshot
        armed = self.autopilot.armed
        critical = bool(armed and snap is not None and snap.has_battery and snap.battery_remaining < 0.05)
        return heartbeat_fields(
            self.codec, self.mav_type, self.autopilot.mode, armed, critical=critical, custom_mode=self.custom_mode()
        )

    def _beat(self) -> Outgoing:
        """The streamed HEARTBEAT: a `Frame` when the fast path is on."""
        if self.frames is not None:
            return Frame(self.frames.heartbeat, self._heartbeat_fields())
        return self.heartbeat()

    def request_mode(self, mode: Mode) -> Outcome:
        """A mode a GCS asked for.

        ArduPilot style, GUIDED (= OFFBOARD here): ArduCopter's GUIDED holds position until given a
        target (MAVProxy: `mode GUIDED`, `takeoff 10`, `guided LAT LON ALT`); our OFFBOARD needs a
        setpoint stream first. So when OFFBOARD is refused, GUIDED is granted as HOLD (which flies
        to goto targets) and reported as GUIDED until the stack leaves HOLD/TAKEOFF."""
        self.intended_mode = mode
        ap = self.autopilot
        if mode in MANUAL_MODES and not isinstance(ap, SticksInput):
            return Outcome(Result.DENIED, f"{self.codec.name(mode)} mode not supported")
        if self.style != "ardupilot":
            return ap.set_mode(mode)
        if self.custom_mode() == self.codec.custom_mode(mode):
            return Outcome(Result.ACCEPTED)
        self._guided = False
        outcome = ap.set_mode(mode)
        if mode == Mode.OFFBOARD and not outcome.accepted:
            held = ap.hold()
            if held.accepted:
                self._guided = True
                return held
        return outcome

    def _text(self, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> list[Message]:
        return self.statustext.messages(text, severity)

    # ---- input ------------------------------------------------------------------------------

    def handle(self, msg: Message, link_id: int, time_us: int) -> list[Reply]:
        """Answer one message received on `link_id` at sim time `time_us`."""
        self.add_link(link_id)
        try:
            return self._handle(msg, link_id, time_us)
        except (ValueError, OverflowError) as e:  # a field no conversion can take: the sender's mistake
            self.rejections.reject("malformed message", f"{msg.get_type()}: {e}")
            return []
        except Exception as e:  # our own bug: said loudly, with its traceback, yet the vehicle flies on
            log.exception("vehicle %d: internal error handling %s", self.sysid, msg.get_type())
            self.rejections.reject("internal error (see the log)", f"{msg.get_type()}: {type(e).__name__}")
            return []

    def _handle(self, msg: Message, link_id: int, time_us: int) -> list[Reply]:
        kind = msg.get_type()
        ctx = Context.of(msg, link_id, time_us)

        def to_sender(msgs: list[Message]) -> list[Reply]:
            return [(link_id, m) for m in msgs]

        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                self.autopilot.gcs_heartbeat(time_us)
            return []
        if kind in ("BAD_DATA", "UNKNOWN"):
            self.rejections.reject("undecodable message", kind)
            return []
        if kind == "PING":
            if msg.target_system not in (0, self.sysid):
                self.ignored.add("for another system")
                return []
            reply = ping_reply(msg, ctx)
            return to_sender([reply]) if reply is not None else []
        if kind == "TIMESYNC":
            if getattr(msg, "target_system", 0) not in (0, self.sysid):
                return []
            reply = timesync_reply(msg, time_us)
            return to_sender([reply]) if reply is not None else []
        if kind == "SET_MODE":
            if msg.target_system not in (0, self.sysid):
                self.ignored.add("for another system")
                return []
            return to_sender(self._set_mode_message(msg, ctx))
        if not targets_us(msg, self.sysid):
            self.ignored.add("for another system or component")
            return []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            replies, outcome = self.commands.handle(msg, ctx)
            if not outcome.accepted and outcome.reason:
                replies += self._text(outcome.reason)
            return to_sender(replies)
        if kind == "PARAM_REQUEST_LIST":
            self.params.request_list(ctx)
            return []
        if kind == "PARAM_REQUEST_READ":
            return to_sender(self.params.request_read(msg, ctx))
        if kind == "PARAM_SET":
            sender, everyone, refused = self.params.set(msg, ctx)
            out = to_sender(sender) + self._all(everyone)
            if refused is not None and refused.reason:
                out += to_sender(self._text(refused.reason))
            return out
        if kind.startswith("MISSION_"):
            return to_sender(self._mission(kind, msg, ctx))
        if kind == "FILE_TRANSFER_PROTOCOL":
            if msg.target_network != 0:
                self.ignored.add("FTP for another network")
                return []
            reply = ftp_reply(msg, ctx)
            return to_sender([reply]) if reply is not None else []
        if kind == "REQUEST_DATA_STREAM":
            self._request_data_stream(msg, link_id)
            return []
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET"):
            self._offboard(msg, time_us)
            return []
        if kind == "MANUAL_CONTROL":
            self._manual_control(msg, time_us)
            return []
        self.ignored.add(f"unhandled {kind}")
        return []

    def _set_mode_message(self, msg: Message, ctx: Context) -> list[Message]:
        """SET_MODE (11): ArduPilot acks it as command 11, PX4 turns it into DO_SET_MODE (176)."""
        command = M.MAV_CMD_DO_SET_MODE if self.style == "px4" else M.MAVLINK_MSG_ID_SET_MODE
        mode = None
        if int(msg.base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            mode = self.codec.decode_custom(int(msg.custom_mode))
        if mode is None:
            self.rejections.reject("SET_MODE to a mode we do not fly", f"{msg.base_mode}/{msg.custom_mode}")
            outcome = Outcome(Result.DENIED, "Mode not supported")
        else:
            outcome = self.request_mode(mode)
        out = [M.MAVLink_command_ack_message(command, int(outcome.result), 0, 0, ctx.system, ctx.component)]
        if not outcome.accepted and outcome.reason:
            out += self._text(outcome.reason)
        return out

    def _mission(self, kind: str, msg: Message, ctx: Context) -> list[Message]:
        ms = self.missions
        out: list[Message]
        if kind == "MISSION_COUNT":
            out = ms.count(msg, ctx)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            legacy = kind == "MISSION_ITEM"
            if int(msg.current) == 2 and not ms.uploading:
                return self._guided_item(msg, ctx, legacy)
            out = ms.item(msg, ctx, legacy=legacy)
        elif kind == "MISSION_REQUEST_LIST":
            out = ms.request_list(msg, ctx)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            out = ms.request_item(msg, ctx, legacy=kind == "MISSION_REQUEST")
        elif kind == "MISSION_CLEAR_ALL":
            out = ms.clear(msg, ctx)
        elif kind == "MISSION_SET_CURRENT":
            outcome = self.autopilot.set_mission_current(int(msg.seq))
            out = [self.telemetry.mission_current()]
            if not outcome.accepted:
                self.rejections.reject("mission set current refused", outcome.reason)
                out += self._text(outcome.reason or "Mission current refused")
        elif kind == "MISSION_ACK":
            ms.ack(msg, ctx)
            out = []
        else:
            self.ignored.add(f"unhandled {kind}")
            out = []
        for reason in ms.refusals:
            out += self._text(reason)
        ms.refusals.clear()
        return out

    def _guided_item(self, msg: Message, ctx: Context, legacy: bool) -> list[Message]:
        """MAVProxy `guided LAT LON ALT` (ArduPilot's guided-mode waypoint: an item with current = 2)."""
        frame = int(msg.frame)
        scale = 1.0 if legacy else 1e-7
        lat, lon, alt = float(msg.x) * scale, float(msg.y) * scale, float(msg.z)
        result = M.MAV_MISSION_ACCEPTED
        if frame not in (0, 3, 5, 6) or not all(math.isfinite(v) for v in (lat, lon, alt)) or abs(lat) > 90:
            self.rejections.reject("guided waypoint invalid", f"frame {frame}")
            result = M.MAV_MISSION_INVALID
        else:
            down = -alt + (float(self.autopilot.home[2]) if frame in (3, 6) else self.origin.altitude_m)
            ned = geodetic_to_ned(lat, lon, self.origin.altitude_m, self.origin)
            outcome = self.autopilot.goto(np.array([float(ned[0]), float(ned[1]), down]))
            if not outcome.accepted:
                result = M.MAV_MISSION_DENIED
                ack = M.MAVLink_mission_ack_message(ctx.system, ctx.component, result, 0)
                return [ack, *self._text(outcome.reason or "Guided waypoint refused")]
        return [M.MAVLink_mission_ack_message(ctx.system, ctx.component, result, 0)]

    def _request_data_stream(self, msg: Message, link_id: int) -> None:
        """MAVProxy's legacy stream rates: a group of messages at `req_message_rate` Hz, or off."""
        ids = DATA_STREAMS.get(int(msg.req_stream_id))
        if ids is None:
            self.rejections.reject("unknown data stream", str(msg.req_stream_id))
            return
        rate = float(msg.req_message_rate)
        streams = self.streams(link_id)
        for mid in ids:
            if msg.start_stop and rate > 0:
                streams.set_interval(mid, round(1e6 / min(rate, MAX_RATE_HZ)))
            else:
                streams.set_interval(mid, -1)

    def _offboard(self, msg: Message, time_us: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT / SET_ATTITUDE_TARGET, decoded by
        `sitl.control.offboard` (PX4's type_mask matrix); every refusal counted with its reason.
        Attitude targets go to `AttitudeOffboard.set_attitude_setpoint` when the autopilot has it."""
        snap = self.snapshot
        decoded = offboard.decode(
            msg,
            self.position(),
            0.0 if snap is None else float(snap.euler[2]),
            self.origin,
            float(self.autopilot.home[2]),
            rate_feedforward="body" if self.style == "ardupilot" else "yaw",
        )
        if isinstance(decoded, offboard.Refusal):
            self.rejections.reject(decoded.reason, decoded.detail)
            return
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            if not isinstance(self.autopilot, AttitudeOffboard):
                self.rejections.reject("SET_ATTITUDE_TARGET unsupported by the autopilot")
                return
            outcome = self.autopilot.set_attitude_setpoint(decoded, time_us)
        else:
            outcome = self.autopilot.set_offboard_setpoint(decoded, time_us)
        if not outcome.accepted:
            self.rejections.reject("setpoint refused", outcome.reason)

    def _manual_control(self, msg: Message, time_us: int) -> None:
        """MANUAL_CONTROL → `Sticks` (`manual_input.sticks_from_message`, PX4's scaling) →
        `SticksInput.manual_control` when the autopilot has it. PX4 takes it only when `target` is
        its own system id (no broadcast)."""
        if int(msg.target) != self.sysid:
            self.ignored.add("MANUAL_CONTROL for another system")
            return
        sticks = manual_input.sticks_from_message(msg, int(msg.get_srcSystem()))
        if isinstance(sticks, offboard.Refusal):
            self.rejections.reject(sticks.reason, sticks.detail)
            return
        if not isinstance(self.autopilot, SticksInput):
            self.rejections.reject("MANUAL_CONTROL unsupported by the autopilot")
            return
        outcome = self.autopilot.manual_control(sticks, time_us)
        if not outcome.accepted:
            self.rejections.reject("manual control refused", outcome.reason)

    # ---- output -----------------------------------------------------------------------------

    def tick(self, time_us: int, snapshot: VehicleSnapshot | PendingSnapshot) -> list[Reply]:
        """Everything due at `time_us`: the runner calls it at least at the fastest stream rate.

        `snapshot` may be a `PendingSnapshot` (`SnapshotReader.capture`): it is built only if
        something is due now or a later message needs it, which most ticks do not."""
        if isinstance(snapshot, VehicleSnapshot):
            self.snapshot = snapshot
        else:
            self._pending = snapshot
        self.origin = snapshot.origin
        self.telemetry.origin = snapshot.origin
        out: list[Reply] = []
        beat = False
        for event in self.autopilot.drain_events():
            if event.kind == "mission_item_reached" and event.seq is not None:
                out += self._all([M.MAVLink_mission_item_reached_message(int(event.seq))])
            if event.kind in ("mode", "armed", "disarmed"):
                beat = True
            if event.text:
                out += self._all(self.statustext.messages(event.text, int(event.severity)))
        current = int(self.autopilot.mission_current)
        if self._last_mission_current is not None and current != self._last_mission_current:
            out += self._all([self.telemetry.mission_current()])
        self._last_mission_current = current
        cache: dict[int, Outgoing | None] = {}
        for link_id, streams in self._links.items():
            due = streams.due(time_us)
            if beat and M.MAVLINK_MSG_ID_HEARTBEAT not in due:
                due.insert(0, M.MAVLINK_MSG_ID_HEARTBEAT)
            for mid in due:
                if mid not in cache:
                    if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                        cache[mid] = self._beat()
                    else:
                        snap = self.snapshot
                        assert snap is not None  # set above
                        cache[mid] = self.telemetry.build(mid, snap)
                m = cache[mid]
                if m is not None:
                    out.append((link_id, m))
        out += self.params.tick(time_us)
        for ctx, m in self.missions.tick(time_us):
            if ctx.link_id in self._links:
                out.append((ctx.link_id, m))
        return out


def _vehicle_type(rotor_count: int) -> int:
    return vehicle_type(rotor_count)


__all__ = ["AUTOPILOT_COMPONENT", "DEFAULT_EPOCH_UNIX_US", "GcsVehicle"]
