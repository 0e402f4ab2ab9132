"""The scenario data model: one validated form for Python construction and TOML/YAML files.

A `Scenario` keeps the *file data* (the nested dict a TOML file parses to) as its single source
of truth, plus where it came from. Everything else — the vehicle, the environment, the timed
events and the checks — is derived from that dict by `parse`, which rejects every mistake with
one `ConfigError` line naming file, key, expectation and value (the vehicle files' `Section`
rules: unknown keys fail with a did-you-mean). Sweeps therefore override exactly what a user
writes in a file (`wind.speed`, `vehicle.mass`, `events.3.at`) and get the same validation.

Python-only values may sit in the same dict where a file would put a string: a `when`/`expect`
predicate may be a callable, a harness controller may be a callable instead of `"module:fn"`.
"""

from __future__ import annotations

import copy
import difflib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sitl.config import ConfigError, Section, read_toml
from sitl.env import EnvironmentConfig
from sitl.env.geodesy import Home
from sitl.env.wind import WindConfig

from .conditions import Condition, parse_condition

CONTROLLERS = ("builtin", "harness", "px4")
ESTIMATORS = ("truth", "filter")
COMMANDS = ("arm", "disarm", "takeoff", "goto", "mission", "land", "rtl", "hold", "setpoint", "set_param", "pause",
            "mode", "sticks", "fence", "rally")  # fmt: skip
MODES = ("position", "hold", "altitude", "stabilized", "acro", "offboard", "mission", "rtl", "land", "takeoff")
FENCE_KINDS = ("inclusion", "exclusion")
FAULTS = ("motor", "actuator", "sensor", "gps", "mag_disturbance", "battery")
ENVIRONMENT = ("wind", "gust", "turbulence")
SENSOR_KINDS = ("imu", "accel", "gyro", "baro", "mag", "gps")
SENSOR_MODES = ("failure", "freeze", "bias", "noise")
GPS_MODES = ("loss", "degrade", "jump")
TOP_KEYS = (
    "name",
    "description",
    "vehicle",
    "seed",
    "duration",
    "rate_hz",
    "estimator",
    "controller",
    "home",
    "wind",
    "params",
    "events",
    "checks",
    "initial",
)
CHECK_KINDS = (
    "altitude",
    "value",
    "max_tilt",
    "min_agl",
    "lands_near_home",
    "position",
    "mode",
    "disarmed",
    "armed",
    "expect",
    "metric",
    "touchdown_speed",
)


# --------------------------------------------------------------------------- parsed forms


@dataclass(frozen=True)
class EventSpec:
    """One timeline entry: *when* (`at_us` exactly on a step, or a condition plus a delay) and
    *what* (a command, a fault or an environment change), and for faults/environment how long
    (a duration, a clearing condition, or for the rest of the run)."""

    index: int
    action: str  # "command" | "fault" | "environment"
    name: str  # e.g. "takeoff", "motor", "gust"
    args: dict[str, Any]
    at_us: int | None = None
    when: Condition | None = None
    delay_us: int = 0
    duration_us: int | None = None
    until: Condition | None = None
    label: str = ""


@dataclass(frozen=True)
class CheckSpec:
    """One check: its kind, its arguments, its window in sim µs, and the text failures quote."""

    index: int
    kind: str
    args: dict[str, Any]
    start_us: int | None  # None: from the start (or the kind's own default window)
    end_us: int | None  # None: to the end
    text: str


@dataclass(frozen=True)
class ControllerSpec:
    kind: str = "builtin"
    function: Any = None  # harness: "module:function", "path.py:function" or a callable
    options: dict[str, Any] = field(default_factory=dict)  # harness factory kwargs, px4 ports


@dataclass(frozen=True)
class Parsed:
    """Everything the runner needs, validated."""

    name: str
    description: str
    vehicle: Any  # what `load_vehicle` takes (name or path)
    vehicle_overrides: dict[str, Any]
    seed: int
    duration_us: int
    dt_us: int
    estimator: str
    controller: ControllerSpec
    environment: EnvironmentConfig
    params: dict[str, float]
    initial: dict[str, Any]
    events: tuple[EventSpec, ...]
    checks: tuple[CheckSpec, ...]


# --------------------------------------------------------------------------- helpers


def _steps_us(seconds: float, dt_us: int) -> int:
    """Sim seconds → integer µs on the nearest step (events fire exactly on a step)."""
    return round(seconds * 1e6 / dt_us) * dt_us


def normalise(data: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy in canonical shape: `vehicle` and `controller` always tables, so dotted
    overrides (`vehicle.mass`, `controller.function`) have somewhere to go."""
    out: dict[str, Any] = {k: copy_tree(v) for k, v in data.items()}
    if isinstance(out.get("vehicle"), (str, Path)):
        out["vehicle"] = {"name": str(out["vehicle"])}
    if isinstance(out.get("controller"), str):
        out["controller"] = {"kind": out["controller"]}
    return out


def copy_tree(value: Any) -> Any:
    """A deep copy of a scenario's nested tables and lists (callables shared, not copied)."""
    if isinstance(value, Mapping):
        return {k: copy_tree(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [copy_tree(v) for v in value]
    if callable(value):
        return value
    return copy.deepcopy(value)


def set_dotted(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    """Set `a.b.3.c` in nested dicts/lists: integers index lists (0-based); a missing table is
    created (an override may add `wind.speed` to a file without `[wind]`), a missing list item
    or a key unknown to the schema is a ConfigError (with a did-you-mean)."""
    parts = key.split(".")
    if not all(parts):
        raise ConfigError(source, key, "a dotted key like wind.speed or events.0.at")
    node: Any = data
    path: list[str] = []
    if parts[0] not in TOP_KEYS:
        close = difflib.get_close_matches(parts[0], TOP_KEYS, n=1)
        hint = f"did you mean {close[0]!r}?" if close else "known keys: " + ", ".join(TOP_KEYS)
        raise ConfigError(source, key, "a known scenario key", detail=f"unknown key; {hint}")
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        path.append(part)
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(
                    source, ".".join(path), f"an index in 0…{len(node) - 1}", part, detail=f"in override {key!r}"
                )
            if last:
                node[int(part)] = value
                return
            node = node[int(part)]
            continue
        if not isinstance(node, dict):
            raise ConfigError(source, ".".join(path[:-1]), "a table to override into", node, detail=f"override {key!r}")
        if last:
            node[part] = value
            return
        child = node.get(part)
        if child is None:
            if parts[i + 1].isdigit():
                raise ConfigError(source, ".".join(path), "an existing list", None, detail=f"override {key!r}")
            child = node[part] = {}
        elif part == "vehicle" and isinstance(child, str):
            child = node[part] = {"name": child}
        node = child


# --------------------------------------------------------------------------- parsing


def parse(data: Mapping[str, Any], source: str, base_dir: Path | None = None) -> Parsed:
    """Validate the scenario data model; every mistake is one ConfigError line."""
    top = Section(data, source)
    name = top.string("name", Path(source).stem if source not in ("", "<python>") else "scenario")
    description = top.string("description", "")
    seed = top.integer("seed", 0, min=0)
    rate = top.number("rate_hz", 250.0, positive=True, max=10_000.0)
    dt_us = round(1e6 / rate)
    if abs(dt_us * rate - 1e6) > 1e-6 * 1e6:
        raise top.error("rate_hz", "a rate whose period is a whole number of µs (e.g. 250, 500, 1000)", rate)
    duration_us = _steps_us(top.number("duration", 30.0, positive=True, max=86_400.0), dt_us)
    estimator = top.string("estimator", "truth", choices=ESTIMATORS)

    # vehicle
    vtable = top.table("vehicle", {"name": "iris"})
    vname = vtable.string("name", "iris")
    voverrides: dict[str, Any] = {}
    for key in list(vtable.data):
        if key == "name":
            continue
        value = vtable.raw(key)
        if key == "mass":
            voverrides["body.mass"] = vtable.number("mass", positive=True)
        elif key == "overrides":
            if not isinstance(value, Mapping):
                raise vtable.error("overrides", "a table of vehicle-file keys (body.mass = 1.6)", value)
            voverrides.update(value)
        else:
            voverrides[key] = value
    vtable.finish()
    vehicle: Any = vname
    if (vname.endswith(".toml") or "/" in vname) and base_dir is not None and not Path(vname).is_absolute():
        vehicle = str((base_dir / vname).resolve())
    _check_vehicle(vehicle, voverrides, source)

    # controller
    ctable = top.table("controller", {"kind": "builtin"})
    ckind = ctable.string("kind", "builtin", choices=CONTROLLERS)
    function = ctable.raw("function", None)
    if ckind == "harness":
        if function is None:
            function = "sitl.scenario.harness:reference_pid"
        if not (callable(function) or (isinstance(function, str) and ":" in function)):
            raise ctable.error("function", "'module:function', 'path.py:function' or a Python callable", function)
    elif function is not None:
        raise ctable.error("function", f"no function for the {ckind!r} controller (only 'harness' takes one)", function)
    options = {k: ctable.raw(k) for k in ctable.data if k not in ("kind", "function")}
    if ckind == "px4":
        _px4_options(ctable, options)
    elif ckind == "harness":
        if "options" in options and not isinstance(options["options"], Mapping):
            raise ctable.error("options", "a table of keyword arguments for the harness factory", options["options"])
        options = dict(options.get("options") or {})
        ctable.raw("options", None)
    ctable.finish()
    controller = ControllerSpec(ckind, function, options)

    # environment
    env_data: dict[str, Any] = {}
    if top.has("home"):
        env_data["home"] = top.raw("home")
    if top.has("wind"):
        env_data["wind"] = top.raw("wind")
    environment = EnvironmentConfig.from_section(Section(env_data, source))
    params_table = top.table("params", {})
    params: dict[str, float] = {}
    for key in params_table.data:
        params[key] = params_table.number(key)
    initial_table = top.table("initial", {})
    initial: dict[str, Any] = {}
    if initial_table.has("position"):
        initial["position"] = initial_table.vector("position", 3).tolist()
    if initial_table.has("yaw_deg"):
        yaw = math.radians(initial_table.number("yaw_deg", min=-360.0, max=360.0))
        initial["attitude"] = [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]
    if initial_table.has("state_of_charge"):
        initial["state_of_charge"] = initial_table.number("state_of_charge", min=0.0, max=1.0)
    initial_table.finish()

    events = tuple(
        _event(Section(e, source, f"events.{i}"), i, dt_us, duration_us) for i, e in enumerate(_list(top, "events"))
    )
    checks = tuple(_check(Section(c, source, f"checks.{i}"), i, dt_us) for i, c in enumerate(_list(top, "checks")))
    top.finish()
    return Parsed(
        name,
        description,
        vehicle,
        voverrides,
        seed,
        duration_us,
        dt_us,
        estimator,
        controller,
        environment,
        params,
        initial,
        events,
        checks,
    )


def _list(top: Section, key: str) -> list[Any]:
    value = top.raw(key, [])
    if value is None:
        return []
    if not isinstance(value, (list, tuple)):
        raise top.error(key, f"an array of tables ([[{key}]])", value)
    return list(value)


def _check_vehicle(vehicle: Any, overrides: dict[str, Any], source: str) -> None:
    from sitl.vehicle import load_vehicle

    try:
        load_vehicle(vehicle, overrides or None)
    except ConfigError as e:
        key = f"vehicle.{e.key}" if e.key and overrides else "vehicle"
        raise ConfigError(source, key, e.expected, e.actual, detail=str(e)) from None


def _px4_options(ctable: Section, options: dict[str, Any]) -> None:
    """`[controller] kind = "px4"`: the simulator port PX4 connects to (4560 + instance) and
    the MAVLink UDP port the scenario's commands go to (PX4's GCS link listens on 18570; its
    API/offboard link sends to 14540), how long to wait for PX4 to connect (wall s)."""
    allowed = {"instance": (0, 200), "command_port": (1, 65535), "listen_port": (0, 65535)}
    for key in list(options):
        if key in allowed:
            lo, hi = allowed[key]
            options[key] = ctable.integer(key, min=lo, max=hi)
        elif key in ("connect_timeout_s", "step_timeout_s"):
            options[key] = ctable.number(key, positive=True)
        elif key == "host":
            options[key] = ctable.string(key)
        elif key == "lockstep_speed":
            options[key] = ctable.number(key, positive=True)


def _window(s: Section, dt_us: int) -> tuple[int | None, int | None]:
    start = end = None
    if s.has("at"):
        t = _steps_us(s.number("at", min=0.0), dt_us)
        return t, t
    if s.has("from"):
        start = _steps_us(s.number("from", min=0.0), dt_us)
    if s.has("to"):
        end = _steps_us(s.number("to", min=0.0), dt_us)
    if s.has("by"):
        end = _steps_us(s.number("by", min=0.0), dt_us)
    if start is not None and end is not None and end < start:
        raise s.error("to", f"a time ≥ from ({start * 1e-6:g} s)", end * 1e-6)
    return start, end


def _when(s: Section, key: str) -> Condition | None:
    if not s.has(key):
        return None
    value = s.raw(key)
    try:
        return parse_condition(value)
    except ValueError as e:
        raise s.error(key, "a condition like 'altitude > 9.5' or a Python predicate", value, detail=str(e)) from None


def _event(s: Section, index: int, dt_us: int, duration_us: int) -> EventSpec:
    kinds = [k for k in ("command", "fault", "environment") if s.has(k)]
    if len(kinds) != 1:
        raise s.error("command", "exactly one of command, fault, environment", {k: s.data[k] for k in kinds} or None)
    action = kinds[0]
    choices = {"command": COMMANDS, "fault": FAULTS, "environment": ENVIRONMENT}[action]
    name = s.string(action, choices=choices)
    at_us = None
    when = _when(s, "when")
    if s.has("at"):
        if when is not None:
            raise s.error("at", "either at or when, not both", s.raw("at"))
        at_us = _steps_us(s.number("at", min=0.0), dt_us)
    elif when is None:
        raise s.error("at", "a time (at = 12.0) or a condition (when = 'altitude > 9.5')")
    delay_us = _steps_us(s.number("delay", 0.0, min=0.0), dt_us)
    duration = None
    if s.has("duration"):
        if action == "command":
            raise s.error(
                "duration", "no duration for a command (faults and environment changes only)", s.raw("duration")
            )
        duration = _steps_us(s.number("duration", positive=True), dt_us)
    until = _when(s, "until")
    if until is not None and action == "command":
        raise s.error("until", "no until for a command (faults and environment changes only)", s.raw("until"))
    label = s.string("label", "")
    args = _action_args(s, action, name)
    s.finish()
    return EventSpec(index, action, name, args, at_us, when, delay_us, duration, until, label)


def _point(s: Section, key: str) -> dict[str, Any]:
    """A position as [n, e, d] (NED m about home) or a table {lat, lon, alt} (alt m above home)."""
    value = s.raw(key)
    if isinstance(value, Mapping):
        t = Section(value, s.source, s.key(key))
        out = {
            "lat": t.number("lat", min=-90.0, max=90.0),
            "lon": t.number("lon", min=-180.0, max=180.0),
            "alt": t.number("alt"),
        }
        t.finish()
        return out
    return {"ned": s.vector(key, 3).tolist()}


def _action_args(s: Section, action: str, name: str) -> dict[str, Any]:
    a: dict[str, Any] = {}
    if action == "command":
        if name in ("arm", "disarm"):
            a["force"] = s.boolean("force", False)
        elif name == "takeoff":
            a["altitude"] = s.number("altitude", None, positive=True) if s.has("altitude") else None
        elif name == "goto":
            a["position"] = _point(s, "position")
            a["speed"] = s.number("speed", positive=True) if s.has("speed") else None
            a["yaw_deg"] = s.number("yaw_deg") if s.has("yaw_deg") else None
        elif name == "mission":
            raw = s.raw("waypoints")
            if not isinstance(raw, (list, tuple)) or not raw:
                raise s.error("waypoints", "a non-empty list of [n, e, d] or {lat, lon, alt} waypoints", raw)
            points = []
            for j, w in enumerate(raw):
                points.append(_point(Section({"w": w}, s.source, s.key(f"waypoints.{j}")), "w"))
            a["waypoints"] = points
            a["takeoff"] = s.boolean("takeoff", True)
            a["end"] = s.string("end", "land", choices=("land", "rtl", "hold"))
            a["hold_s"] = s.number("hold_s", 0.0, min=0.0)
            a["speed"] = s.number("speed", positive=True) if s.has("speed") else None
            a["start"] = s.boolean("start", True)
        elif name == "setpoint":
            if s.has("position"):
                a["position"] = s.vector("position", 3).tolist()
            if s.has("velocity"):
                a["velocity"] = s.vector("velocity", 3).tolist()
            if s.has("attitude_deg"):  # SET_ATTITUDE_TARGET: roll, pitch, yaw (deg) and a collective
                a["attitude_deg"] = s.vector("attitude_deg", 3).tolist()
            if s.has("body_rate_dps"):
                a["body_rate_dps"] = s.vector("body_rate_dps", 3).tolist()
            if not a:
                raise s.error("position", "a position and/or a velocity [n, e, d], or attitude_deg / body_rate_dps")
            if ("attitude_deg" in a or "body_rate_dps" in a) and ("position" in a or "velocity" in a):
                raise s.error("attitude_deg", "an attitude target without position or velocity", s.raw("attitude_deg",
                                                                                                      None))
            a["thrust"] = s.number("thrust", min=0.0, max=1.0) if s.has("thrust") else None
            if ("attitude_deg" in a or "body_rate_dps" in a) and a["thrust"] is None:
                raise s.error("thrust", "a collective thrust 0…1 with an attitude target")
            a["yaw_deg"] = s.number("yaw_deg") if s.has("yaw_deg") else None
            a["stream_s"] = s.number("stream_s", 0.0, min=0.0)  # keep sending it (offboard needs a stream)
        elif name == "mode":
            a["mode"] = s.string("mode", choices=MODES)
        elif name == "sticks":  # MANUAL_CONTROL as PX4 takes it: x pitch, y roll, r yaw in −1…1, z throttle 0…1
            a["x"] = s.number("x", 0.0, min=-1.0, max=1.0)
            a["y"] = s.number("y", 0.0, min=-1.0, max=1.0)
            a["z"] = s.number("z", 0.5, min=0.0, max=1.0)
            a["r"] = s.number("r", 0.0, min=-1.0, max=1.0)
            a["stream_s"] = s.number("stream_s", 0.0, min=0.0)  # 0: until the next sticks command or the end
        elif name == "fence":  # zones, each {polygon = [[n, e], …]} or {circle = [n, e], radius_m}, kind
            raw = s.raw("zones")
            if not isinstance(raw, (list, tuple)) or not raw:
                raise s.error("zones", "a non-empty list of {polygon = [[n, e], …]} or {circle = [n, e], radius_m}",
                              raw)  # fmt: skip
            zones = []
            for j, z in enumerate(raw):
                t = Section(z if isinstance(z, Mapping) else {}, s.source, s.key(f"zones.{j}"))
                zone: dict[str, Any] = {"kind": t.string("kind", "inclusion", choices=FENCE_KINDS)}
                if t.has("polygon"):
                    points = t.raw("polygon")
                    if not isinstance(points, (list, tuple)) or len(points) < 3:
                        raise t.error("polygon", "3 or more [n, e] vertices", points)
                    zone["polygon"] = [Section({"v": v}, t.source, t.key(f"polygon.{k}")).vector("v", 2).tolist()
                                       for k, v in enumerate(points)]  # fmt: skip
                else:
                    zone["circle"] = t.vector("circle", 2).tolist()
                    zone["radius_m"] = t.number("radius_m", positive=True)
                t.finish()
                zones.append(zone)
            a["zones"] = zones
        elif name == "rally":
            raw = s.raw("points")
            if not isinstance(raw, (list, tuple)) or not raw:
                raise s.error("points", "a non-empty list of [n, e, d] or {lat, lon, alt} rally points", raw)
            a["points"] = [_point(Section({"w": w}, s.source, s.key(f"points.{j}")), "w") for j, w in enumerate(raw)]
        elif name == "set_param":
            a["param"] = s.string("param")
            a["value"] = s.number("value")
    elif action == "fault":
        if name == "motor":
            a["rotor"] = s.integer("rotor", min=0)
            a["efficiency"] = s.number("efficiency", 0.0, min=0.0, max=1.0)
        elif name == "actuator":
            a["channel"] = s.integer("channel", min=0)
            a["value"] = s.number("value", min=0.0, max=1.0)
        elif name == "sensor":
            a["sensor"] = s.string("sensor", choices=SENSOR_KINDS)
            a["mode"] = s.string("mode", choices=SENSOR_MODES)
            a["instance"] = s.integer("instance", 0, min=0) if s.has("instance") else None
            if a["mode"] == "bias":
                value = s.raw("bias")
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    a["bias"] = s.number("bias")
                else:
                    a["bias"] = s.vector("bias", 3).tolist()
            if a["mode"] == "noise":
                a["factor"] = s.number("factor", min=1.0)
        elif name == "gps":
            a["mode"] = s.string("mode", choices=GPS_MODES)
            if a["mode"] == "degrade":
                a["satellites"] = s.integer("satellites", min=0, max=254) if s.has("satellites") else None
                a["eph"] = s.number("eph", positive=True) if s.has("eph") else None
                a["fix_type"] = s.integer("fix_type", min=0, max=6) if s.has("fix_type") else None
            if a["mode"] == "jump":
                a["offset"] = s.vector("offset", 3).tolist()
        elif name == "mag_disturbance":
            a["field"] = s.vector("field", 3).tolist()
            a["frame"] = s.string("frame", "body", choices=("body", "ned"))
        elif name == "battery":
            if s.has("remaining"):
                a["remaining"] = s.number("remaining", min=0.0, max=1.0)
            if s.has("voltage_drop"):
                a["voltage_drop"] = s.number("voltage_drop", min=0.0)
            if not a:
                raise s.error("remaining", "remaining (state of charge 0…1) and/or voltage_drop (V)")
    else:  # environment
        if name == "wind":
            table = {k: s.raw(k) for k in ("velocity", "speed", "direction_deg") if s.has(k)}
            if not table:
                raise s.error("speed", "speed + direction_deg or velocity [n, e, d]")
            config = WindConfig.from_section(Section(table, s.source, s.prefix))
            a["velocity"] = list(config.velocity)
        elif name == "gust":
            a["velocity"] = s.vector("velocity", 3).tolist()
            a["length_s"] = s.number("length_s", 2.0, positive=True)
            a["shape"] = s.string("shape", "bump", choices=("bump", "ramp"))
        elif name == "turbulence":
            from sitl.env.wind import TURBULENCE_W20

            if s.has("w20"):
                a["w20"] = s.number("w20", min=0.0)
            else:
                a["w20"] = TURBULENCE_W20[s.string("level", choices=tuple(TURBULENCE_W20))]
    return a


def _check(s: Section, index: int, dt_us: int) -> CheckSpec:
    kind = s.string("kind", choices=CHECK_KINDS)
    start, end = _window(s, dt_us)
    a: dict[str, Any] = {}
    if kind in ("altitude", "value"):
        a["of"] = "altitude" if kind == "altitude" else s.string("of")
        if s.has("target"):
            a["target"] = s.number("target")
            a["tolerance"] = s.number("tolerance", positive=True)
        else:
            a["min"] = s.number("min") if s.has("min") else -math.inf
            a["max"] = s.number("max") if s.has("max") else math.inf
            if not (s.has("min") or s.has("max")):
                raise s.error("target", "target + tolerance, or min and/or max")
        a["mode"] = s.string("mode", "always", choices=("always", "eventually"))
    elif kind == "max_tilt":
        a["limit_deg"] = s.number("limit_deg", positive=True)
    elif kind == "min_agl":
        a["limit_m"] = s.number("limit_m")
    elif kind == "lands_near_home":
        a["radius_m"] = s.number("radius_m", positive=True)
    elif kind == "position":
        a["position"] = s.vector("position", 3).tolist()
        a["radius_m"] = s.number("radius_m", positive=True)
        a["horizontal"] = s.boolean("horizontal", False)
    elif kind == "mode":
        a["mode"] = s.string("mode")
    elif kind == "expect":
        a["condition"] = _when(s, "condition")
        if a["condition"] is None:
            raise s.error("condition", "a condition like 'speed < 1' or a Python predicate")
        a["mode"] = s.string("mode", "always", choices=("always", "eventually"))
    elif kind == "metric":
        a["metric"] = s.string("metric")
        a["min"] = s.number("min") if s.has("min") else -math.inf
        a["max"] = s.number("max") if s.has("max") else math.inf
    elif kind == "touchdown_speed":
        a["max_mps"] = s.number("max_mps", positive=True)
    text = s.string("name", "") or describe_check(kind, a, start, end)
    s.finish()
    return CheckSpec(index, kind, a, start, end, text)


def _t(us: int | None) -> str:
    return "?" if us is None else f"{us * 1e-6:g}"


def describe_check(kind: str, a: dict[str, Any], start: int | None, end: int | None) -> str:
    """The check as a person would write it: what failure messages quote."""
    if start is not None and start == end:
        window = f" at t = {_t(start)} s"
    elif start is not None and end is not None:
        window = f" from t = {_t(start)} s to {_t(end)} s"
    elif start is not None:
        window = f" from t = {_t(start)} s"
    elif end is not None:
        window = f" by t = {_t(end)} s"
    else:
        window = ""
    if kind in ("altitude", "value"):
        what = a["of"]
        unit = " m" if what in ("altitude", "agl") else ""
        if "target" in a:
            body = f"{what} {a['target']:g} ± {a['tolerance']:g}{unit}"
        else:
            lo, hi = a["min"], a["max"]
            body = (
                f"{what} in [{lo:g}, {hi:g}]{unit}"
                if math.isfinite(lo) and math.isfinite(hi)
                else (f"{what} ≥ {lo:g}{unit}" if math.isfinite(lo) else f"{what} ≤ {hi:g}{unit}")
            )
        if a.get("mode") == "eventually":
            body = "eventually " + body
        return body + window
    if kind == "max_tilt":
        return f"max tilt < {a['limit_deg']:g}°" + window
    if kind == "min_agl":
        return f"never below {a['limit_m']:g} m AGL " + ("before landing" if not window else window.strip())
    if kind == "lands_near_home":
        return f"lands within {a['radius_m']:g} m of home" + window
    if kind == "position":
        p = ", ".join(f"{v:g}" for v in a["position"])
        return f"position within {a['radius_m']:g} m of ({p})" + window
    if kind == "mode":
        return f"mode is {a['mode']}" + window
    if kind == "disarmed":
        return "disarmed" + window
    if kind == "armed":
        return "armed" + window
    if kind == "expect":
        return f"expect {'eventually ' if a['mode'] == 'eventually' else ''}{a['condition'].text}" + window
    if kind == "metric":
        return f"metric {a['metric']} in [{a['min']:g}, {a['max']:g}]"
    if kind == "touchdown_speed":
        return f"touchdown slower than {a['max_mps']:g} m/s" + window
    return kind


# --------------------------------------------------------------------------- files


def read_file(path: str | Path) -> dict[str, Any]:
    """A scenario file's data: TOML (.toml) or YAML (.yaml/.yml, when PyYAML is installed)."""
    p = Path(path)
    if p.suffix in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise ConfigError(str(p), "", "a TOML scenario (PyYAML is not installed for .yaml files)") from None
        try:
            text = p.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(str(p), "", "an existing YAML file", detail="file not found") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(str(p), "", "a readable UTF-8 YAML file", detail=str(e)) from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(str(p), "", "valid YAML", detail=str(e).replace("\n", " ")) from None
        if not isinstance(data, dict):
            raise ConfigError(str(p), "(top level)", "a mapping", data)
        return data
    return read_toml(p)


def as_array(values: Any) -> np.ndarray:
    return np.asarray(values, dtype=float)


def home_of(parsed: Parsed) -> Home:
    return parsed.environment.home


Predicate = Callable[[Any], bool]
