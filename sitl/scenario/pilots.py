"""Who flies a scenario: the built-in stack, a harness controller in process, or PX4.

A pilot owns the control half of a step and the scenario's commands:
`step(run)` advances the world by exactly one step, `command(run, name, args) -> str` carries out
arm/takeoff/goto/… and says what came of it, `armed` and `mode` are what checks see.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from sitl.control import geofence, mission
from sitl.control.interface import MissionItem, Mode, Setpoint, Sticks
from sitl.model.quaternion import from_euler

FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
_MODE_NAMES = {m: m.value for m in Mode}


class Pilot(Protocol):
    """What flies a scenario for the runner (`ScenarioRun`): the built-in stack (`BuiltinPilot`),
    a harness controller (`harness.HarnessPilot`) or real PX4 (`px4.Px4Pilot`). Each `step` runs
    the autopilot for one world step and steps the world; `command` answers a scenario command
    with "accepted" or why not."""

    @property
    def armed(self) -> bool: ...

    @property
    def mode(self) -> str: ...

    def step(self, run: Any) -> None: ...

    def command(self, run: Any, name: str, a: dict[str, Any]) -> str: ...

    def setpoint_ned(self) -> Any: ...  # the position target to draw (None: none)

    def stream_setpoint(self, run: Any, sp: Setpoint | Sticks) -> None: ...  # a stream's next sample

    def close(self) -> None: ...


def make_pilot(run: Any) -> Pilot:
    kind = run.spec.controller.kind
    if kind == "builtin":
        return BuiltinPilot(run)
    if kind == "harness":
        from .harness import HarnessPilot

        return HarnessPilot(run)
    if kind == "px4":
        from .px4 import Px4Pilot

        return Px4Pilot(run)
    raise ValueError(f"unknown controller {kind!r}")


def mission_items(run: Any, args: dict[str, Any]) -> list[MissionItem]:
    """A scenario `mission` command as MISSION_ITEM_INTs: [speed], [takeoff], waypoints, end."""
    items: list[MissionItem] = []

    def add(**kw: Any) -> None:
        items.append(MissionItem(seq=len(items), **kw))

    if args.get("speed"):
        add(frame=FRAME_MISSION, command=mission.DO_CHANGE_SPEED, param1=1.0, param2=float(args["speed"]), param3=-1.0)
    points = args["waypoints"]

    def item_at(point: dict[str, Any], command: int, hold: float = 0.0) -> None:
        if "ned" in point:
            n, e, d = point["ned"]
            add(
                frame=FRAME_LOCAL_NED, command=command, param1=hold, x=float(n), y=float(e), z=float(d), param4=math.nan
            )
        else:
            add(
                frame=FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=command,
                param1=hold,
                x=point["lat"],
                y=point["lon"],
                z=point["alt"],
                param4=math.nan,
            )

    if args.get("takeoff", True):
        item_at(points[0], mission.NAV_TAKEOFF)
    for p in points:
        item_at(p, mission.NAV_WAYPOINT, float(args.get("hold_s", 0.0)))
    end = args.get("end", "land")
    if end == "land":
        item_at(points[-1], mission.NAV_LAND)
    elif end == "rtl":
        add(frame=FRAME_MISSION, command=mission.NAV_RETURN_TO_LAUNCH)
    return items


def offboard_setpoint(args: dict[str, Any]) -> Setpoint:
    """A scenario `setpoint`: a position/velocity target (SET_POSITION_TARGET) or an attitude /
    body-rate target with a collective (SET_ATTITUDE_TARGET)."""
    yaw = args.get("yaw_deg")
    if args.get("attitude_deg") is not None or args.get("body_rate_dps") is not None:
        attitude = args.get("attitude_deg")
        rates = args.get("body_rate_dps")
        return Setpoint(
            attitude=np.array(from_euler(*np.radians(attitude))) if attitude is not None else None,
            body_rate=np.radians(np.asarray(rates, dtype=float)) if rates is not None else None,
            thrust=float(args["thrust"]),
        )
    return Setpoint(
        position=np.asarray(args["position"], dtype=float) if "position" in args else None,
        velocity=np.asarray(args["velocity"], dtype=float) if "velocity" in args and "position" not in args else None,
        yaw=math.radians(yaw) if yaw is not None else None,
    )


def scenario_sticks(args: dict[str, Any]) -> Sticks:
    """A scenario `sticks` command as one MANUAL_CONTROL sample (PX4's ranges)."""
    return Sticks(x=float(args["x"]), y=float(args["y"]), z=float(args["z"]), r=float(args["r"]), source=255)


def scenario_fence(zones: list[dict[str, Any]]) -> geofence.Fence | str:
    """A scenario `fence` (NED zones about the origin) as the `geofence.Fence` an upload gives, or
    why it is refused (`geofence.polygon_problem`)."""
    kinds: list[int] = []
    starts: list[int] = []
    counts: list[int] = []
    radii: list[float] = []
    points: list[list[float]] = []
    for j, z in enumerate(zones):
        exclusion = z["kind"] == "exclusion"
        vertices = np.asarray(z["polygon"] if "polygon" in z else [z["circle"]], dtype=float)
        if "polygon" in z:
            problem = geofence.polygon_problem(vertices)
            if problem is not None:
                return f"fence zone {j}: {problem}"
        circle = "circle" in z
        kinds.append((geofence.CIRCLE_BIT if circle else 0) | (geofence.EXCLUSION_BIT if exclusion else 0))
        starts.append(sum(counts))
        counts.append(vertices.shape[0])
        radii.append(float(z["radius_m"]) if circle else math.nan)
        points.extend(vertices.tolist())
    return geofence.Fence(kind=np.array(kinds, np.int64), start=np.array(starts, np.int64),
                          count=np.array(counts, np.int64), radius=np.array(radii),
                          points=np.array(points))  # fmt: skip


def command_outcome(reasons: list[str]) -> str:
    """A scenario command's answer from an engine request's denial texts ("" = accepted)."""
    denied = next((r for r in reasons if r), "")
    return "accepted" if not denied else f"denied: {denied}"


class BuiltinPilot:
    """The built-in flight stack on the scenario's estimator ("truth" or "filter"), as the
    standalone vehicle runs it, with the scenario's commands as its API calls."""

    def __init__(self, run: Any) -> None:
        from sitl.control import FlightStack, make_estimator

        world = run.world
        self.stack = FlightStack(world.vehicle, world.environment.home, params=run.spec.params)
        if np.any(run.home_ned[:2]):
            self.stack.set_home(np.array([run.home_ned[0], run.home_ned[1], float(world.state.position[0, 2])]))
        self.estimator = make_estimator(run.spec.estimator, world, 0, self.stack.p)
        self.estimate = self.estimator.update(world)
        self.stack.drain_events()
        self._state_array: np.ndarray | None = None  # the state rows `_rotor_speed` is a view of
        self._rotor_speed = np.zeros(0)

    @property
    def armed(self) -> bool:
        return self.stack.armed  # a bool

    @property
    def mode(self) -> str:
        return _MODE_NAMES[self.stack.mode]  # `.value`, without the enum's property (every step)

    def setpoint_ned(self) -> Any:
        sp = self.stack.setpoint()
        return None if sp.position is None else sp.position

    def step(self, run: Any) -> None:
        world = run.world
        t = world.time_us
        state = world.sim.state
        if state.array is not self._state_array:  # a view of vehicle 0's rotor speeds, made once per state
            self._state_array = state.array
            self._rotor_speed = state.rotor_speed[0]
        actuators = self.stack.update(t, self.estimate, run.battery(), motor_speeds=self._rotor_speed)
        world.step(actuators=actuators)
        self.estimate = self.estimator.update(world)
        for event in self.stack.drain_events():
            run.note("stack", event.text)
            if event.kind == "mode" and self.stack.mode in (Mode.LAND, Mode.RTL):
                run.metrics.landing_started(world.time_us)

    def command(self, run: Any, name: str, a: dict[str, Any]) -> str:
        s = self.stack
        if name == "arm":
            o = s.arm(a.get("force", False))
        elif name == "disarm":
            o = s.disarm(a.get("force", False))
        elif name == "takeoff":
            o = s.takeoff(a.get("altitude"))
        elif name == "land":
            o = s.land()
        elif name == "rtl":
            o = s.return_to_launch()
        elif name == "hold":
            o = s.hold()
        elif name == "goto":
            yaw = a.get("yaw_deg")
            o = s.goto(run.ned_of(a["position"]), math.radians(yaw) if yaw is not None else None, a.get("speed"))
        elif name == "mission":
            o = s.upload_mission(mission_items(run, a))
            if o.accepted and a.get("start", True):
                o = s.start_mission()
        elif name == "setpoint":
            sp = offboard_setpoint(a)
            run.clear_streams(Setpoint)
            o = s.set_offboard_setpoint(sp, run.time_us)
            if o.accepted:
                stream_s = float(a.get("stream_s", 0.0))
                run.stream(run.time_us + round(stream_s * 1e6) if stream_s > 0 else run.end_us + 1, sp)
                if s.mode != Mode.OFFBOARD:
                    o = s.set_mode(Mode.OFFBOARD)
        elif name == "set_param":
            o = s.parameters.set(a["param"], a["value"])
        elif name == "mode":
            o = s.set_mode(Mode(a["mode"]))
        elif name == "sticks":
            sticks = scenario_sticks(a)
            run.clear_streams(Sticks)
            o = s.manual_control(sticks, run.time_us)
            stream_s = float(a.get("stream_s", 0.0))
            run.stream(run.time_us + round(stream_s * 1e6) if stream_s > 0 else run.end_us + 1, sticks)
        elif name == "fence":
            fence = scenario_fence(a["zones"])
            if isinstance(fence, str):
                return f"denied: {fence}"
            o = s.upload_fence(fence)
        elif name == "rally":
            o = s.upload_rally(np.array([run.ned_of(p) for p in a["points"]]))
        else:
            return f"unsupported command {name!r}"
        return "accepted" if o.accepted else f"{o.result.name.lower()}: {o.reason}"

    def stream_setpoint(self, run: Any, sp: Setpoint | Sticks) -> None:
        if isinstance(sp, Sticks):
            self.stack.manual_control(sp, run.time_us)
        else:
            self.stack.set_offboard_setpoint(sp, run.time_us)

    def close(self) -> None:
        """Nothing to release."""
