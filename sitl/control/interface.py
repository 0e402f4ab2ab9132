"""The contract between the built-in flight stack (`sitl.control`) and what drives it.

The ground-station services (`sitl.link.gcs`), the standalone runner, the scenarios and the tests
talk to one vehicle's flight stack only through `Autopilot` below. Requests return an `Outcome`
at once (the caller turns it into a COMMAND_ACK / STATUSTEXT); what happens later (a waypoint
reached, a failsafe, auto-disarm) comes out as `Event`s. No I/O, no clock: time is passed in as
integer µs of sim time by whoever steps the world.

Frames: local NED about home (metres), yaw in radians from north, clockwise positive. Geodetic
mission items are converted with `sitl.env.geodesy` and the `Home` the stack was given.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from sitl.control.geofence import Fence


class Mode(StrEnum):
    """Flight modes of the built-in stack. The link maps them to PX4 or ArduPilot identities."""

    POSITION = "position"  # hold position/altitude where it is (PX4 POSCTL, ArduCopter POSHOLD)
    HOLD = "hold"  # loiter at a target; goto/reposition moves the target (PX4 AUTO.LOITER)
    TAKEOFF = "takeoff"  # climb to the takeoff altitude above the takeoff point, then HOLD
    MISSION = "mission"  # fly the uploaded mission items (PX4 AUTO.MISSION, ArduCopter AUTO)
    RTL = "rtl"  # climb to the return altitude, fly home, land
    LAND = "land"  # descend where it is and disarm on touchdown
    OFFBOARD = "offboard"  # follow external setpoints (PX4 OFFBOARD, ArduCopter GUIDED)
    # manual modes flown from MANUAL_CONTROL sticks (issue 15; `sitl.control.manual_input`)
    ALTITUDE = "altitude"  # sticks: tilt in xy, climb rate in z, altitude held (PX4 ALTCTL, ArduCopter ALT_HOLD)
    STABILIZED = "stabilized"  # sticks: attitude + throttle curve (PX4 STABILIZED, ArduCopter STABILIZE)
    ACRO = "acro"  # sticks: body rates + raw throttle (PX4 ACRO, ArduCopter ACRO)


class LandedState(IntEnum):
    """Mirrors MAV_LANDED_STATE so EXTENDED_SYS_STATE can report it as is."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class Result(IntEnum):
    """Mirrors MAV_RESULT so COMMAND_ACK can report it as is."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """Mirrors MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


class MissionState(IntEnum):
    """Mirrors MISSION_STATE (MISSION_CURRENT.mission_state)."""

    UNKNOWN = 0
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


@dataclass(frozen=True)
class Outcome:
    """The answer to a request: `result` for COMMAND_ACK, `reason` (human, ≤ 50 chars) for STATUSTEXT."""

    result: Result
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == Result.ACCEPTED


ACCEPTED = Outcome(Result.ACCEPTED)


@dataclass(frozen=True)
class Event:
    """Something that happened inside the stack, for the link to announce.

    kind: "text" (a STATUSTEXT only), "mission_item_reached" (seq set), "mode" (mode changed),
    "armed", "disarmed", "landed_state". Every event has a human `text` as well.
    """

    time_us: int
    kind: str
    text: str
    severity: Severity = Severity.INFO
    seq: int | None = None


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, as uploaded (x, y already scaled: degrees for global frames, metres
    for local ones; z in metres in the item's frame). Interpreting it is the stack's job."""

    seq: int
    frame: int  # MAV_FRAME
    command: int  # MAV_CMD
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    autocontinue: bool = True
    current: bool = False
    mission_type: int = 0  # MAV_MISSION_TYPE: 0 mission, 1 fence, 2 rally


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint: any field None is not controlled (NaN in MAVLink = None here).

    Position takes precedence over velocity, velocity over acceleration, per axis group as
    SET_POSITION_TARGET_LOCAL_NED's type_mask says."""

    position: np.ndarray | None = None  # NED m
    velocity: np.ndarray | None = None  # NED m/s
    acceleration: np.ndarray | None = None  # NED m/s²
    yaw: float | None = None  # rad
    yaw_rate: float | None = None  # rad/s
    # issue 15 (additive): a vector's axis may be NaN = that axis is not controlled (PX4's
    # trajectory_setpoint), e.g. velocity [vx, vy, NaN] + position [NaN, NaN, z] holds altitude.
    # SET_ATTITUDE_TARGET (`sitl.control.offboard.attitude_target`): attitude and/or body rates +
    # PX4's normalised collective thrust 0…1 (None: keep the last one). `yaw_rate` with an
    # attitude is the yaw-rate feed-forward about world z (PX4 yaw_sp_move_rate); `body_rate`
    # with an attitude is a body-rate feed-forward (ArduPilot style).
    attitude: np.ndarray | None = None  # quaternion wxyz, body FRD → NED
    body_rate: np.ndarray | None = None  # rad/s FRD (NaN axis: 0 rate)
    thrust: float | None = None  # normalised collective, 0…1 (the actuator command of every rotor)


@dataclass(frozen=True)
class Estimate:
    """What the stack believes (truth or a filter over the sensors): the one input it flies on."""

    time_us: int
    position: np.ndarray  # NED m
    velocity: np.ndarray  # NED m/s
    attitude: np.ndarray  # quaternion wxyz, body FRD → NED
    body_rate: np.ndarray  # rad/s FRD
    valid: bool = True  # the estimate is good enough to fly (GPS fix, converged)
    landed: bool = True  # the ground contact the stack detects (it may lag truth)


@dataclass(frozen=True)
class Battery:
    voltage_v: float
    current_a: float
    remaining: float  # 0..1 state of charge; NaN when unknown


@dataclass
class Parameter:
    """A real parameter of the stack: setting it changes behaviour at once."""

    name: str  # ≤ 16 characters, MAVLink param_id
    value: float
    kind: str = "float"  # "float" (MAV_PARAM_TYPE_REAL32) or "int32" (MAV_PARAM_TYPE_INT32)
    minimum: float = -np.inf
    maximum: float = np.inf
    description: str = ""
    unit: str = ""
    extra: dict[str, str] = field(default_factory=dict)


class Parameters(Protocol):
    """An ordered, fixed set of parameters: index i is the same name for the whole run."""

    def __len__(self) -> int: ...

    def names(self) -> list[str]: ...

    def get(self, name: str) -> Parameter | None: ...

    def by_index(self, index: int) -> Parameter | None: ...

    def index_of(self, name: str) -> int: ...  # -1 when unknown

    def set(self, name: str, value: float) -> Outcome: ...  # range/type checked; NaN refused


class Autopilot(Protocol):
    """One vehicle's flight stack. The link calls the requests; the runner calls `update` once per
    step with the current estimate and gets the actuator commands (channel order of the mixer)."""

    # --- state the link reports --------------------------------------------------------------
    @property
    def armed(self) -> bool: ...

    @property
    def mode(self) -> Mode: ...

    @property
    def landed_state(self) -> LandedState: ...

    @property
    def home(self) -> np.ndarray: ...  # NED of the home position (where RTL returns to)

    @property
    def parameters(self) -> Parameters: ...

    @property
    def mission(self) -> list[MissionItem]: ...  # mission_type 0 as uploaded

    @property
    def mission_current(self) -> int: ...  # seq of the active (or next) mission item

    @property
    def mission_state(self) -> MissionState: ...

    def prearm_failures(self) -> list[str]: ...  # empty when it would arm; the reasons otherwise

    def setpoint(self) -> Setpoint: ...  # what the position loop is tracking now (for display)

    # --- requests ----------------------------------------------------------------------------
    def arm(self, force: bool = False) -> Outcome: ...

    def disarm(self, force: bool = False) -> Outcome: ...

    def set_mode(self, mode: Mode) -> Outcome: ...

    def takeoff(self, altitude_m: float | None = None) -> Outcome: ...  # None: MIS_TAKEOFF_ALT

    def land(self) -> Outcome: ...

    def return_to_launch(self) -> Outcome: ...

    def hold(self) -> Outcome: ...

    def goto(self, position: np.ndarray, yaw: float | None = None, speed: float | None = None) -> Outcome: ...

    def set_home(self, position: np.ndarray | None = None) -> Outcome: ...  # None: here

    def upload_mission(self, items: list[MissionItem]) -> Outcome: ...

    def clear_mission(self) -> Outcome: ...

    def start_mission(self, first: int | None = None) -> Outcome: ...

    def set_mission_current(self, seq: int) -> Outcome: ...

    def set_offboard_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome: ...

    def gcs_heartbeat(self, time_us: int) -> None: ...  # a ground station spoke: link-loss failsafe timer

    # --- the step ----------------------------------------------------------------------------
    def update(
        self, time_us: int, estimate: Estimate, battery: Battery, motor_speeds: np.ndarray | None = None
    ) -> np.ndarray: ...  # actuators (mixer channel order, [0, 1]); motor_speeds: ESC telemetry (rad/s) or None

    def drain_events(self) -> list[Event]: ...  # everything since the last call, oldest first


# --- manual control and attitude offboard (issue 15): optional extensions of `Autopilot` ---------


@dataclass(frozen=True)
class Sticks:
    """One MANUAL_CONTROL, in PX4's manual_control_setpoint ranges after mavlink_receiver's mapping:
    x pitch stick (forward +), y roll stick (right +), r yaw stick (right +) in −1…1; z throttle
    0…1 (MANUAL_CONTROL z 0…1000; PX4 keeps it internally as 2z − 1). `buttons` is buttons |
    buttons2 << 16. An axis sent as INT16_MAX (MAVLink: "invalid") arrives centred (z = 0.5).
    `source` is the sending system id (COM_RC_IN_MODE's "first kept": `manual_input.StickSelector`)."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.5
    r: float = 0.0
    buttons: int = 0
    source: int = 0


@runtime_checkable
class SticksInput(Protocol):
    """An autopilot that flies MANUAL_CONTROL (Position, Altitude, Stabilized, Acro; the arm gesture;
    stick-loss failsafe). The link calls it only when the autopilot has it; otherwise the message
    is a counted rejection."""

    def manual_control(self, sticks: Sticks, time_us: int) -> Outcome: ...


@runtime_checkable
class AttitudeOffboard(Protocol):
    """An autopilot that flies SET_ATTITUDE_TARGET in OFFBOARD (a `Setpoint` with `attitude` and/or
    `body_rate` and `thrust`). The link calls it only when the autopilot has it."""

    def set_attitude_setpoint(self, setpoint: Setpoint, time_us: int) -> Outcome: ...


# --- geofence and rally points (issue 15) -----------------------------------------------------
# Optional: an `Autopilot` that also has these is handed the parsed fence and rally points by the
# link (which calls them only when present, `getattr(autopilot, "upload_fence", None)`), so an
# autopilot without them keeps working. `sitl.control.geofence` parses, checks and describes them.


class FenceAutopilot(Protocol):
    """The fence/rally side of an `Autopilot` (PX4 navigator geofence and RTL safe points)."""

    def upload_fence(self, fence: Fence) -> Outcome: ...  # replaces the fence; an empty Fence() clears it

    def upload_rally(self, points: np.ndarray) -> Outcome: ...  # (M, 3) NED rally points; (0, 3) clears

    @property
    def fence_breached(self) -> bool: ...  # a fence rule is broken now (SYS_STATUS GEOFENCE health)
