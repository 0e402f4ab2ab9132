"""The mission protocol (mavlink.io/en/services/mission.html) for mission_type 0, 1 and 2.

Upload: MISSION_COUNT → we request each item with MISSION_REQUEST_INT (MAVSDK answers the legacy
MISSION_REQUEST with UNSUPPORTED and fails) → MISSION_ITEM_INT (or a legacy MISSION_ITEM, taken
as is) → after the last, MISSION_ACK. A request that gets no answer is repeated after
`timeout_us`; after `retries` repeats the transfer ends with MISSION_ACK OPERATION_CANCELLED. Type 0
goes to `Autopilot.upload_mission` (its Outcome decides the ACK); fence (1) and rally (2) items are
stored here, after `sitl.control.geofence.parse_fence` / `parse_rally` accepted them (a refusal is
ACKed with the MAV_MISSION_RESULT it names, as PX4 would answer), and handed to the autopilot's
`upload_fence` / `upload_rally` (`sitl.control.interface.FenceAutopilot`) when it has them.
Download: REQUEST_LIST → COUNT → items on MISSION_REQUEST_INT / MISSION_REQUEST, stateless, so a
client that never sends the final ACK (MAVProxy) leaves nothing hanging.
CLEAR_ALL → ACK; SET_CURRENT → MISSION_CURRENT.

MISSION_ITEM_INT coordinates: global frames carry degrees × 1e7, local frames metres × 1e4,
MAV_FRAME_MISSION the raw param5/6 (MAVLink spec, MISSION_ITEM_INT.x). `MissionItem` gets degrees
or metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.control.geofence import Fence, Refusal, parse_fence, parse_rally
from sitl.control.interface import ACCEPTED, Autopilot, MissionItem, Outcome
from sitl.env.geodesy import Home
from sitl.rejections import Rejections

from .common import Context, Message, mavlink

M = mavlink
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}  # GLOBAL, GLOBAL_RELATIVE_ALT, their _INT forms, TERRAIN_ALT
LOCAL_FRAMES = {1, 4, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21}
KNOWN_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES | {2}
MISSION_TYPES = (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY)
MAX_ITEMS = 1000


@dataclass
class _Upload:
    ctx: Context
    mission_type: int
    count: int
    items: list[MissionItem]
    requested_us: int
    retries: int = 0


class MissionService:
    """Mission, fence and rally transfers of one vehicle."""

    def __init__(
        self,
        autopilot: Autopilot,
        rejections: Rejections,
        *,
        timeout_us: int = 500_000,
        retries: int = 5,
        origin: Home | None = None,
    ) -> None:
        self.autopilot = autopilot
        self.origin = origin or Home()  # the NED origin fence and rally items are converted about
        self.rejections = rejections
        self.timeout_us = timeout_us
        self.retries = retries
        self.stored: dict[int, list[MissionItem]] = {M.MAV_MISSION_TYPE_FENCE: [], M.MAV_MISSION_TYPE_RALLY: []}
        self.fence = Fence()  # the stored fence items, parsed
        self.rally = np.zeros((0, 3))  # the stored rally points, NED
        self._upload: _Upload | None = None
        # the upload just finished: (partner, mission_type, last seq, result), to ACK a repeated last item
        self._finished: tuple[tuple[int, int], int, int, int] | None = None
        self.refusals: list[str] = []  # reasons to announce (STATUSTEXT), drained by the vehicle

    # ---- helpers ----------------------------------------------------------------------------

    def items(self, mission_type: int) -> list[MissionItem]:
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            return list(self.autopilot.mission)
        return self.stored.get(mission_type, [])

    @staticmethod
    def _ack(ctx: Context, result: int, mission_type: int) -> Message:
        return M.MAVLink_mission_ack_message(ctx.system, ctx.component, result, mission_type)

    def _request(self, up: _Upload, seq: int) -> Message:
        return M.MAVLink_mission_request_int_message(up.ctx.system, up.ctx.component, seq, up.mission_type)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # ---- upload -----------------------------------------------------------------------------

    def count(self, msg: Message, ctx: Context) -> list[Message]:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in MISSION_TYPES:
            self.rejections.reject("unsupported mission type", str(mission_type))
            return [self._ack(ctx, M.MAV_MISSION_UNSUPPORTED, mission_type)]
        n = int(msg.count)
        if n > MAX_ITEMS:
            self.rejections.reject("mission too long", str(n))
            return [self._ack(ctx, M.MAV_MISSION_NO_SPACE, mission_type)]
        self._upload = None  # a new upload replaces an unfinished one
        self._finished = None
        if n == 0:
            return [self._ack(ctx, self._store(mission_type, []), mission_type)]
        up = _Upload(ctx, mission_type, n, [], ctx.time_us)
        self._upload = up
        return [self._request(up, 0)]

    def item(self, msg: Message, ctx: Context, *, legacy: bool) -> list[Message]:
        up = self._upload
        mission_type = int(getattr(msg, "mission_type", 0))
        partner = None if up is None else (up.ctx.system, up.ctx.component)
        done = self._finished
        if up is None and done is not None and done[:3] == ((ctx.system, ctx.component), mission_type, int(msg.seq)):
            # the client never got our final ACK (lost) and repeats the last item: ACK it again
            # (as PX4 does), without storing the mission twice; else MAVSDK fails the upload
            return [self._ack(ctx, done[3], mission_type)]
        if up is None or mission_type != up.mission_type or (ctx.system, ctx.component) != partner:
            self.rejections.reject("mission item outside an upload", f"seq {msg.seq}")
            return []
        expected = len(up.items)
        if int(msg.seq) != expected:
            self.rejections.reject("mission item out of sequence", f"got {msg.seq}, want {expected}")
            up.requested_us = ctx.time_us
            return [self._request(up, expected)]
        item, error = self._convert(msg, legacy)
        if item is None:
            self.rejections.reject("invalid mission item", f"seq {msg.seq}: {error}")
            self._upload = None
            self.refusals.append(f"Mission item {msg.seq} invalid")
            return [self._ack(ctx, error, mission_type)]
        up.items.append(item)
        up.retries = 0
        up.requested_us = ctx.time_us
        if len(up.items) < up.count:
            return [self._request(up, len(up.items))]
        self._upload = None
        result = self._store(mission_type, up.items)
        self._finished = ((ctx.system, ctx.component), mission_type, up.count - 1, result)
        return [self._ack(ctx, result, mission_type)]

    def _store(self, mission_type: int, items: list[MissionItem]) -> int:
        if mission_type == M.MAV_MISSION_TYPE_MISSION:
            outcome = self.autopilot.upload_mission(items) if items else self.autopilot.clear_mission()
            if not outcome.accepted:
                self.refusals.append(outcome.reason or "Mission refused")
                self.rejections.reject("mission refused by the autopilot", outcome.reason)
                return M.MAV_MISSION_ERROR
            return M.MAV_MISSION_ACCEPTED
        home = np.asarray(self.autopilot.home, dtype=float)
        parsed = (parse_fence if mission_type == M.MAV_MISSION_TYPE_FENCE else parse_rally)(items, self.origin, home)
        if isinstance(parsed, Refusal):
            self.refusals.append(parsed.reason)
            self.rejections.reject("fence or rally refused", parsed.reason)
            return int(parsed.result)
        outcome = self._hand_over(mission_type, parsed)
        if not outcome.accepted:
            self.refusals.append(outcome.reason or "Fence refused")
            self.rejections.reject("fence or rally refused by the autopilot", outcome.reason)
            return M.MAV_MISSION_ERROR
        self.stored[mission_type] = list(items)
        return M.MAV_MISSION_ACCEPTED

    def _hand_over(self, mission_type: int, parsed: Fence | np.ndarray) -> Outcome:
        """Keep the parsed fence (rally points) and give it to the autopilot if it takes one."""
        if isinstance(parsed, Fence):
            self.fence = parsed
            upload = getattr(self.autopilot, "upload_fence", None)
        else:
            self.rally = parsed
            upload = getattr(self.autopilot, "upload_rally", None)
        return ACCEPTED if upload is None else upload(parsed)

    def _convert(self, msg: Message, legacy: bool) -> tuple[MissionItem | None, int]:
        """The item in SI units, or (None, the MAV_MISSION_RESULT that says why not)."""
        frame = int(msg.frame)
        if frame not in KNOWN_FRAMES:
            return None, M.MAV_MISSION_UNSUPPORTED_FRAME
        params = (msg.param1, msg.param2, msg.param3, msg.param4)
        # NaN in param1-4 means "default/unchanged" for many commands (e.g. yaw): allowed; inf is not
        for k, p in enumerate(params):
            if math.isinf(p):
                return None, M.MAV_MISSION_INVALID_PARAM1 + k
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        if not legacy:
            if frame in GLOBAL_FRAMES:
                x, y = x * 1e-7, y * 1e-7
            elif frame in LOCAL_FRAMES:
                x, y = x * 1e-4, y * 1e-4
        if math.isinf(z) or (math.isnan(z) and frame != M.MAV_FRAME_MISSION):
            return None, M.MAV_MISSION_INVALID_PARAM7  # MAV_FRAME_MISSION: NaN = unused (MAVSDK's DO_CHANGE_SPEED)
        if frame in GLOBAL_FRAMES:
            if not (math.isfinite(x) and -90.0 <= x <= 90.0):
                return None, M.MAV_MISSION_INVALID_PARAM5_X
            if not (math.isfinite(y) and -180.0 <= y <= 180.0):
                return None, M.MAV_MISSION_INVALID_PARAM6_Y
        elif not (math.isfinite(x) or frame == 2):
            return None, M.MAV_MISSION_INVALID_PARAM5_X
        return (
            MissionItem(
                seq=int(msg.seq),
                frame=frame,
                command=int(msg.command),
                param1=float(params[0]),
                param2=float(params[1]),
                param3=float(params[2]),
                param4=float(params[3]),
                x=x,
                y=y,
                z=z,
                autocontinue=bool(msg.autocontinue),
                current=bool(msg.current),
                mission_type=int(getattr(msg, "mission_type", 0)),
            ),
            M.MAV_MISSION_ACCEPTED,
        )

    def tick(self, time_us: int) -> list[tuple[Context, Message]]:
        """Repeat an unanswered request; give up after `retries` repeats."""
        up = self._upload
        if up is None or time_us - up.requested_us < self.timeout_us:
            return []
        if up.retries >= self.retries:
            self._upload = None
            self.rejections.reject("mission upload timed out", f"at item {len(up.items)} of {up.count}")
            return [(up.ctx, self._ack(up.ctx, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type))]
        up.retries += 1
        up.requested_us = time_us
        return [(up.ctx, self._request(up, len(up.items)))]

    # ---- download, clear, current -----------------------------------------------------------

    def request_list(self, msg: Message, ctx: Context) -> list[Message]:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in MISSION_TYPES:
            self.rejections.reject("unsupported mission type", str(mission_type))
            return [self._ack(ctx, M.MAV_MISSION_UNSUPPORTED, mission_type)]
        return [M.MAVLink_mission_count_message(ctx.system, ctx.component, len(self.items(mission_type)), mission_type)]

    def request_item(self, msg: Message, ctx: Context, *, legacy: bool) -> list[Message]:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in MISSION_TYPES:
            return [self._ack(ctx, M.MAV_MISSION_UNSUPPORTED, mission_type)]
        items = self.items(mission_type)
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            self.rejections.reject("mission request out of range", f"{seq} of {len(items)}")
            return [self._ack(ctx, M.MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        it = items[seq]
        current = int(mission_type == 0 and seq == self.autopilot.mission_current)
        x, y = it.x, it.y
        if legacy:
            return [
                M.MAVLink_mission_item_message(
                    ctx.system, ctx.component, seq, it.frame, it.command, current, int(it.autocontinue),
                    it.param1, it.param2, it.param3, it.param4, x, y, it.z, mission_type,
                )
            ]  # fmt: skip
        if it.frame in GLOBAL_FRAMES:
            xi, yi = round(x * 1e7), round(y * 1e7)
        elif it.frame in LOCAL_FRAMES:
            xi, yi = round(x * 1e4), round(y * 1e4)
        else:
            xi = round(x) if math.isfinite(x) else 0
            yi = round(y) if math.isfinite(y) else 0
        return [
            M.MAVLink_mission_item_int_message(
                ctx.system, ctx.component, seq, it.frame, it.command, current, int(it.autocontinue),
                it.param1, it.param2, it.param3, it.param4, xi, yi, it.z, mission_type,
            )
        ]  # fmt: skip

    def clear(self, msg: Message, ctx: Context) -> list[Message]:
        mission_type = int(getattr(msg, "mission_type", 0))
        if mission_type not in (*MISSION_TYPES, M.MAV_MISSION_TYPE_ALL):
            return [self._ack(ctx, M.MAV_MISSION_UNSUPPORTED, mission_type)]
        result = M.MAV_MISSION_ACCEPTED
        if mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            outcome = self.autopilot.clear_mission()
            if not outcome.accepted:
                self.refusals.append(outcome.reason or "Mission clear refused")
                result = M.MAV_MISSION_ERROR
        for t in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            if mission_type in (t, M.MAV_MISSION_TYPE_ALL):
                self.stored[t] = []
                self._hand_over(t, Fence() if t == M.MAV_MISSION_TYPE_FENCE else np.zeros((0, 3)))
        return [self._ack(ctx, result, mission_type)]

    def ack(self, msg: Message, ctx: Context) -> None:
        """A client's ACK: only an error from the uploading client matters (it cancels)."""
        up = self._upload
        same = up is not None and (ctx.system, ctx.component) == (up.ctx.system, up.ctx.component)
        if same and int(msg.type) != M.MAV_MISSION_ACCEPTED:
            self._upload = None
