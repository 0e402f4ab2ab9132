"""Who the vehicle says it is: HEARTBEAT, flight-mode identities in PX4 or ArduPilot style, and the
Standard Modes protocol (AVAILABLE_MODES, CURRENT_MODE, MAV_CMD_DO_SET_STANDARD_MODE).

Clients decode `custom_mode` by the heartbeat's `autopilot` field (docs/ground-station-checklist.md, "Identity"):
- "px4": MAV_AUTOPILOT_PX4, custom_mode = main_mode << 16 | sub_mode << 24, the `px4_custom_mode`
  union of PX4's src/modules/commander/px4_custom_mode.h (uint16 reserved, uint8 main, uint8 sub).
  pymavlink's `interpret_px4_mode` and MAVSDK's `to_flight_mode_from_px4_mode` read it that way.
  DO_SET_MODE from MAVSDK (SystemImpl::make_command_px4_mode): param1 = base mode flags with
  CUSTOM_MODE_ENABLED, param2 = main mode, param3 = sub mode.
- "ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = the ArduCopter mode number. DO_SET_MODE
  from MAVSDK (make_command_ardupilot_mode) and MAVProxy `mode NAME` (pymavlink
  mavutil.set_mode_apm): param1 = CUSTOM_MODE_ENABLED, param2 = mode number. ArduCopter has no
  takeoff or offboard mode: both report GUIDED, and GUIDED requested means OFFBOARD here.

The manual modes (issue 15) — PX4 ALTCTL, STABILIZED, ACRO; ArduCopter ALT_HOLD, STABILIZE, ACRO —
are always encoded and decoded, but listed in AVAILABLE_MODES only by a codec made with
`manual=True` (an autopilot that flies sticks, `interface.SticksInput`).
"""

from __future__ import annotations

from dataclasses import dataclass

from sitl.control.interface import Mode

from .common import STYLES, Message, mavlink

# px4_custom_mode.h
PX4_MAIN_MANUAL = 1
PX4_MAIN_ALTCTL = 2
PX4_MAIN_POSCTL = 3
PX4_MAIN_AUTO = 4
PX4_MAIN_ACRO = 5
PX4_MAIN_OFFBOARD = 6
PX4_MAIN_STABILIZED = 7
PX4_SUB_AUTO_READY = 1
PX4_SUB_AUTO_TAKEOFF = 2
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_MISSION = 4
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6

# ArduCopter mode numbers (ArduCopter/mode.h; pymavlink mode_mapping_acm)
COPTER_STABILIZE = 0
COPTER_ACRO = 1
COPTER_ALT_HOLD = 2
COPTER_AUTO = 3
COPTER_GUIDED = 4
COPTER_LOITER = 5
COPTER_RTL = 6
COPTER_LAND = 9
COPTER_POSHOLD = 16

_PX4_MODES: dict[Mode, tuple[int, int]] = {
    Mode.POSITION: (PX4_MAIN_POSCTL, 0),
    Mode.HOLD: (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER),
    Mode.TAKEOFF: (PX4_MAIN_AUTO, PX4_SUB_AUTO_TAKEOFF),
    Mode.MISSION: (PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION),
    Mode.RTL: (PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL),
    Mode.LAND: (PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND),
    Mode.OFFBOARD: (PX4_MAIN_OFFBOARD, 0),
    Mode.ALTITUDE: (PX4_MAIN_ALTCTL, 0),
    Mode.STABILIZED: (PX4_MAIN_STABILIZED, 0),
    Mode.ACRO: (PX4_MAIN_ACRO, 0),
}
_PX4_DECODE = {v: k for k, v in _PX4_MODES.items()}

_COPTER_MODES: dict[Mode, int] = {
    Mode.POSITION: COPTER_POSHOLD,
    Mode.HOLD: COPTER_LOITER,
    Mode.TAKEOFF: COPTER_GUIDED,
    Mode.MISSION: COPTER_AUTO,
    Mode.RTL: COPTER_RTL,
    Mode.LAND: COPTER_LAND,
    Mode.OFFBOARD: COPTER_GUIDED,
    Mode.ALTITUDE: COPTER_ALT_HOLD,
    Mode.STABILIZED: COPTER_STABILIZE,
    Mode.ACRO: COPTER_ACRO,
}
_COPTER_DECODE: dict[int, Mode] = {
    COPTER_POSHOLD: Mode.POSITION,
    COPTER_LOITER: Mode.HOLD,
    COPTER_GUIDED: Mode.OFFBOARD,
    COPTER_AUTO: Mode.MISSION,
    COPTER_RTL: Mode.RTL,
    COPTER_LAND: Mode.LAND,
    COPTER_ALT_HOLD: Mode.ALTITUDE,
    COPTER_STABILIZE: Mode.STABILIZED,
    COPTER_ACRO: Mode.ACRO,
}

# MAV_STANDARD_MODE of each of our modes (PX4's standard_modes.hpp maps AUTO_LOITER to none)
_STANDARD: dict[Mode, int] = {
    Mode.POSITION: mavlink.MAV_STANDARD_MODE_POSITION_HOLD,
    Mode.HOLD: mavlink.MAV_STANDARD_MODE_NON_STANDARD,
    Mode.TAKEOFF: mavlink.MAV_STANDARD_MODE_TAKEOFF,
    Mode.MISSION: mavlink.MAV_STANDARD_MODE_MISSION,
    Mode.RTL: mavlink.MAV_STANDARD_MODE_SAFE_RECOVERY,
    Mode.LAND: mavlink.MAV_STANDARD_MODE_LAND,
    Mode.OFFBOARD: mavlink.MAV_STANDARD_MODE_NON_STANDARD,
    Mode.ALTITUDE: mavlink.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    Mode.STABILIZED: mavlink.MAV_STANDARD_MODE_NON_STANDARD,
    Mode.ACRO: mavlink.MAV_STANDARD_MODE_NON_STANDARD,
}
_FROM_STANDARD = {v: k for k, v in _STANDARD.items() if v != mavlink.MAV_STANDARD_MODE_NON_STANDARD}

_NAMES = {
    "px4": {
        Mode.POSITION: "Position",
        Mode.HOLD: "Hold",
        Mode.TAKEOFF: "Takeoff",
        Mode.MISSION: "Mission",
        Mode.RTL: "Return",
        Mode.LAND: "Land",
        Mode.OFFBOARD: "Offboard",
        Mode.ALTITUDE: "Altitude",
        Mode.STABILIZED: "Stabilized",
        Mode.ACRO: "Acro",
    },
    "ardupilot": {
        Mode.POSITION: "POSHOLD",
        Mode.HOLD: "LOITER",
        Mode.MISSION: "AUTO",
        Mode.RTL: "RTL",
        Mode.LAND: "LAND",
        Mode.OFFBOARD: "GUIDED",
        Mode.ALTITUDE: "ALT_HOLD",
        Mode.STABILIZED: "STABILIZE",
        Mode.ACRO: "ACRO",
    },
}
_MANUAL = (Mode.ALTITUDE, Mode.STABILIZED, Mode.ACRO)

ROTOR_TYPES = {
    3: mavlink.MAV_TYPE_TRICOPTER,
    4: mavlink.MAV_TYPE_QUADROTOR,
    6: mavlink.MAV_TYPE_HEXAROTOR,
    8: mavlink.MAV_TYPE_OCTOROTOR,
    10: mavlink.MAV_TYPE_DECAROTOR,
    12: mavlink.MAV_TYPE_DODECAROTOR,
}


def vehicle_type(rotor_count: int) -> int:
    """MAV_TYPE by rotor count (GENERIC_MULTIROTOR for counts without their own type)."""
    return ROTOR_TYPES.get(rotor_count, mavlink.MAV_TYPE_GENERIC_MULTIROTOR)


@dataclass(frozen=True)
class AvailableMode:
    mode: Mode
    standard_mode: int
    custom_mode: int
    name: str


class ModeCodec:
    """Our `Mode` ↔ custom_mode / DO_SET_MODE / SET_MODE / standard mode, in one style."""

    def __init__(self, style: str = "px4", *, manual: bool = False) -> None:
        if style not in STYLES:
            raise ValueError(f"style must be one of {STYLES}, got {style!r}")
        self.style = style
        self.manual = manual  # list the manual modes in AVAILABLE_MODES (the autopilot flies sticks)
        self.autopilot = mavlink.MAV_AUTOPILOT_PX4 if style == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def custom_mode(self, mode: Mode) -> int:
        if self.style == "px4":
            main, sub = _PX4_MODES[mode]
            return (main << 16) | (sub << 24)
        return _COPTER_MODES[mode]

    def decode_custom(self, custom_mode: int) -> Mode | None:
        """HEARTBEAT/SET_MODE custom_mode → our mode; None for a mode we do not fly."""
        custom_mode = int(custom_mode) & 0xFFFFFFFF
        if self.style == "px4":
            return self.decode_px4(custom_mode >> 16 & 0xFF, custom_mode >> 24 & 0xFF)
        return _COPTER_DECODE.get(custom_mode)

    @staticmethod
    def decode_px4(main: int, sub: int) -> Mode | None:
        if main != PX4_MAIN_AUTO:
            sub = 0  # PX4 ignores the sub mode outside AUTO
        return _PX4_DECODE.get((main, sub))

    def decode_do_set_mode(self, p1: float, p2: float, p3: float) -> Mode | None:
        """MAV_CMD_DO_SET_MODE params → our mode (None: not a mode we fly, or not a custom mode)."""
        values = (p1, p2, p3)
        if any(v != v or v in (float("inf"), float("-inf")) for v in values):
            return None
        if not int(p1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.style == "px4":
            return self.decode_px4(int(p2), int(p3))
        return _COPTER_DECODE.get(int(p2))

    def standard_mode(self, mode: Mode) -> int:
        return _STANDARD[mode]

    @staticmethod
    def from_standard(standard_mode: int) -> Mode | None:
        return _FROM_STANDARD.get(standard_mode)

    def name(self, mode: Mode) -> str:
        return _NAMES[self.style].get(mode, _NAMES["ardupilot"].get(mode, mode.value))

    def available(self) -> list[AvailableMode]:
        """The modes a GCS may select, one per distinct custom mode (ArduCopter has no TAKEOFF)."""
        return [
            AvailableMode(mode, self.standard_mode(mode), self.custom_mode(mode), name)
            for mode, name in _NAMES[self.style].items()
            if self.manual or mode not in _MANUAL
        ]

    def base_mode(self, mode: Mode, armed: bool) -> int:
        """CUSTOM_MODE_ENABLED always, SAFETY_ARMED when armed, and PX4's flags for the mode kind."""
        f = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if mode == Mode.ACRO:  # PX4 commander: manual input, no self-levelling
            f = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif mode in (Mode.POSITION, Mode.ALTITUDE, Mode.STABILIZED):
            f |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        elif mode == Mode.OFFBOARD:
            f |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            f |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        if armed:
            f |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        return f


def heartbeat(
    codec: ModeCodec, mav_type: int, mode: Mode, armed: bool, *, critical: bool = False, custom_mode: int | None = None
) -> Message:
    """HEARTBEAT: STANDBY disarmed, ACTIVE armed, CRITICAL when the caller says so (battery)."""
    return mavlink.MAVLink_heartbeat_message(
        *heartbeat_fields(codec, mav_type, mode, armed, critical=critical, custom_mode=custom_mode)
    )


def heartbeat_fields(
    codec: ModeCodec, mav_type: int, mode: Mode, armed: bool, *, critical: bool = False, custom_mode: int | None = None
) -> tuple[int, int, int, int, int, int]:
    """`heartbeat`'s values in field order, as plain ints (what `sitl.link.wire.HeartbeatFrame` packs)."""
    if critical:
        status = mavlink.MAV_STATE_CRITICAL
    elif armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    custom = codec.custom_mode(mode) if custom_mode is None else custom_mode
    return int(mav_type), int(codec.autopilot), int(codec.base_mode(mode, armed)), int(custom), int(status), 3


def available_modes(codec: ModeCodec, index: int = 0) -> list[Message]:
    """AVAILABLE_MODES for all modes (index 0) or the one with 1-based `index` (empty if none)."""
    modes = codec.available()
    out = []
    for i, m in enumerate(modes, start=1):
        if index in (0, i):
            out.append(
                mavlink.MAVLink_available_modes_message(
                    len(modes), i, m.standard_mode, m.custom_mode, 0, m.name.encode("ascii")
                )
            )
    return out


def current_mode(codec: ModeCodec, mode: Mode, intended: Mode | None = None) -> Message:
    intended = mode if intended is None else intended
    return mavlink.MAVLink_current_mode_message(
        codec.standard_mode(mode), codec.custom_mode(mode), codec.custom_mode(intended)
    )
