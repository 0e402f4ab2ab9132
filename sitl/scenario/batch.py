"""The batch-vectorized path: N seeds of one scenario point flown as N vehicles in ONE process.

`run_batch(scenario, seeds, overrides) -> list[ScenarioResult]` builds one
`World(vehicle, count=N, seed=[…])` (the core's batch path: vehicle i draws exactly the noise a
single run with seed s_i draws), flies all N on the flight stack's engine
(`sitl.control.engine.StackEngine`, of which `FlightStack` is one row; one `cascade` call per step
for all rows), applies the scenario's timed events to the whole batch with the scenario runner's
own fault classes (`sitl.scenario.faults`: they act on every row of the world), and observes
every step with numpy instead of N Python snapshots. The verdicts and messages come from the
runner's own check and metric classes (`sitl.scenario.checks`), filled from the vectorized
evidence, so a batch row's failure reads exactly as the per-run result's.

What is vectorized (anything else is refused by `check_batchable` with the event or check named;
`sitl sweep --batch` then runs one seed per run):
- controller "builtin", estimator "truth";
- commands arm, disarm, takeoff, goto, hold, land, rtl, mode, mission, setpoint (offboard,
  position/velocity or attitude, streamed as the runner streams it), sticks (streamed), fence,
  rally, set_param at fixed times (`at`); the stack's failsafes as it flies them;
- faults motor, actuator, sensor, gps, mag_disturbance, battery; environment wind, gust,
  turbulence — at fixed times, for a duration or the rest of the run (no `when`/`until`); the
  stack's motor failure detection and re-allocation run on every row
  (`sitl.control.failure_detector` over N rows);
- checks altitude/value (any snapshot field), max_tilt, min_agl, lands_near_home, position,
  mode, armed, disarmed, metric, touchdown_speed (not `expect`, whose predicate is per-run Python).

A batch that hits an error (e.g. a fault naming a rotor the vehicle does not have) is re-run on
the per-run path, which words the error.

Equivalence (tests/e2e/test_sweep_scenarios.py): physics, sensors and control are bit-identical to
the per-run path (the same compiled kernels, row-independent; `final_altitude_m`, `min_agl_m`,
the take-off / touchdown / disarm times and pass/fail are compared with ==). Quantities the runner
computes with Python's `math.acos`/`atan2`/`hypot` are computed here with numpy's vectorized
versions, which on SIMD builds differ in the last bit or so; they agree to ≤ 1e-12 relative. The
exception is `max_tilt_deg`, kept exact: the batch tracks the smallest cos(tilt) and applies the
runner's `math` formula once at the end (acos is monotonic).
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from sitl.control.interface import Mode, Setpoint, Sticks
from sitl.control.rows import OFFBOARD
from sitl.model.quaternion import quaternion_to_yaw
from sitl.scenario.pilots import mission_items, offboard_setpoint, scenario_fence, scenario_sticks
from sitl.scenario.result import ScenarioResult

SUPPORTED_COMMANDS = ("arm", "disarm", "takeoff", "goto", "hold", "land", "rtl", "mission", "setpoint", "set_param",
                      "mode", "sticks", "fence", "rally")  # fmt: skip
SUPPORTED_FAULTS = ("motor", "actuator", "sensor", "gps", "mag_disturbance", "battery")
SUPPORTED_ENVIRONMENT = ("wind", "gust", "turbulence")
SUPPORTED_CHECKS = ("altitude", "value", "max_tilt", "min_agl", "lands_near_home", "position", "mode", "armed",
                    "disarmed", "metric", "touchdown_speed")  # fmt: skip
SNAPSHOT_FIELDS = ("t", "altitude", "agl", "north", "east", "down", "speed", "ground_speed", "climb_rate", "tilt",
                   "yaw", "home_distance", "armed", "landed", "battery", "voltage", "wind_speed", "estimate_valid",
                   "estimate_error", "gps_fix")  # fmt: skip


class BatchUnsupportedError(ValueError):
    """The scenario uses something the batch path does not vectorize (named in the message)."""


def check_batchable(scenario: Any) -> None:
    """Raise `BatchUnsupportedError` naming the first event or check the batch path cannot run."""
    spec = scenario.spec
    if spec.controller.kind != "builtin":
        raise BatchUnsupportedError(f"controller {spec.controller.kind!r} (the batch path flies the built-in stack)")
    if spec.estimator != "truth":
        raise BatchUnsupportedError(f"estimator {spec.estimator!r} (the batch path flies on the truth estimate)")
    for e in spec.events:
        where = f"events.{e.index} ({e.action} {e.name!r})"
        allowed = {"command": SUPPORTED_COMMANDS, "fault": SUPPORTED_FAULTS, "environment": SUPPORTED_ENVIRONMENT}
        if e.name not in allowed[e.action]:
            raise BatchUnsupportedError(f"{where} is not vectorized")
        if e.at_us is None or e.when is not None:
            raise BatchUnsupportedError(f"{where}: a condition (when) is evaluated per run")
        if e.until is not None:
            raise BatchUnsupportedError(f"{where}: a clearing condition (until) is evaluated per run")
    for c in spec.checks:
        if c.kind not in SUPPORTED_CHECKS:
            raise BatchUnsupportedError(f"checks.{c.index} ({c.kind!r}) is not vectorized")
        if c.kind in ("altitude", "value") and c.args["of"] not in SNAPSHOT_FIELDS:
            raise BatchUnsupportedError(f"checks.{c.index}: value of {c.args['of']!r} is not vectorized")


# ----------------------------------------------------------------------------- vectorized observation


class _Snap:
    """The runner's `Snapshot` for N rows: one (N,) array per field (and cos_tilt, for the exact
    max tilt)."""

    t: np.ndarray
    altitude: np.ndarray
    agl: np.ndarray
    north: np.ndarray
    east: np.ndarray
    down: np.ndarray
    speed: np.ndarray
    ground_speed: np.ndarray
    climb_rate: np.ndarray
    cos_tilt: np.ndarray
    tilt: np.ndarray
    yaw: np.ndarray
    home_distance: np.ndarray
    armed: np.ndarray
    landed: np.ndarray
    battery: np.ndarray
    voltage: np.ndarray
    wind_speed: np.ndarray
    estimate_valid: np.ndarray
    estimate_error: np.ndarray
    gps_fix: np.ndarray

    def __init__(self, **fields: np.ndarray) -> None:
        self.__dict__.update(fields)


class _Metrics:
    """`sitl.scenario.checks.Metrics.observe` for N rows."""

    AIRBORNE_M = 0.5

    def __init__(self, n: int) -> None:
        self.min_cos = np.full(n, math.inf)  # exact max tilt: acos is monotonic (see module doc)
        self.max_tilt_deg = np.zeros(n)
        self.max_altitude_m = np.full(n, -math.inf)
        self.min_agl_m = np.full(n, math.inf)
        self.max_home_distance_m = np.zeros(n)
        self.max_speed_mps = np.zeros(n)
        self.airborne_us = np.full(n, -1, np.int64)
        self.landing_started_us = np.full(n, -1, np.int64)
        self.touchdown_us = np.full(n, -1, np.int64)
        self.touchdown_speed_mps = np.full(n, math.nan)
        self.touchdown_home_distance_m = np.full(n, math.nan)
        self.disarm_us = np.full(n, -1, np.int64)
        self.was_armed = np.zeros(n, bool)
        self.descent = np.zeros(n)

    def in_flight(self) -> np.ndarray:
        return (self.airborne_us >= 0) & (self.landing_started_us < 0) & (self.touchdown_us < 0)

    def landing_started(self, rows: np.ndarray, t: int) -> None:
        hit = rows & (self.airborne_us >= 0) & (self.landing_started_us < 0)
        self.landing_started_us[hit] = t

    def observe(self, s: _Snap, t: int) -> None:
        np.minimum(self.min_cos, s.cos_tilt, out=self.min_cos)
        np.maximum(self.max_tilt_deg, s.tilt, out=self.max_tilt_deg)
        np.maximum(self.max_altitude_m, s.altitude, out=self.max_altitude_m)
        np.maximum(self.max_home_distance_m, s.home_distance, out=self.max_home_distance_m)
        np.maximum(self.max_speed_mps, s.speed, out=self.max_speed_mps)
        up = (self.airborne_us < 0) & (s.agl > self.AIRBORNE_M) & ~s.landed
        self.airborne_us[up] = t
        fl = self.in_flight()
        self.min_agl_m[fl] = np.minimum(self.min_agl_m[fl], s.agl[fl])
        open_ = (self.airborne_us >= 0) & (self.touchdown_us < 0)
        down = open_ & s.landed
        self.touchdown_us[down] = t
        self.touchdown_speed_mps[down] = self.descent[down]
        self.touchdown_home_distance_m[down] = s.home_distance[down]
        flying = open_ & ~s.landed
        self.descent[flying] = np.maximum(-s.climb_rate[flying], 0.0)
        self.was_armed |= s.armed
        self.disarm_us[s.armed] = -1
        gone = ~s.armed & self.was_armed & (self.disarm_us < 0)
        self.disarm_us[gone] = t

    def row(self, i: int, last: Any) -> Any:
        """Row i as the runner's `Metrics` (for its `as_dict` and the checks' verdicts)."""
        from sitl.scenario.checks import Metrics

        m = Metrics()

        def opt(a: np.ndarray) -> int | None:
            return None if a[i] < 0 else int(a[i])

        c = float(self.min_cos[i])
        m.max_tilt_deg = max(0.0, math.degrees(math.acos(max(-1.0, min(1.0, c))))) if math.isfinite(c) else 0.0
        m.max_altitude_m = float(self.max_altitude_m[i])
        m.min_agl_m = float(self.min_agl_m[i])
        m.max_home_distance_m = float(self.max_home_distance_m[i])
        m.max_speed_mps = float(self.max_speed_mps[i])
        m.max_estimate_error_m = 0.0
        m.airborne_us = opt(self.airborne_us)
        m.landing_started_us = opt(self.landing_started_us)
        m.touchdown_us = opt(self.touchdown_us)
        m.touchdown_speed_mps = float(self.touchdown_speed_mps[i])
        m.touchdown_home_distance_m = float(self.touchdown_home_distance_m[i])
        m.disarm_us = opt(self.disarm_us)
        m.last = last
        return m


class _Check:
    """A runner check's per-step evidence for N rows; `fill(check, i)` copies row i into the
    runner's own check object, whose `verdict` then words the failure."""

    def __init__(self, spec: Any, n: int) -> None:
        from sitl.scenario.checks import Bounded, Disarmed, ModeCheck, Position, make_check

        self.spec = spec
        self.proto = make_check(spec)
        self.n = n
        self.seen = np.zeros(n, np.int64)
        self.kind = type(self.proto)
        if isinstance(self.proto, Bounded):
            self.first_t = np.full(n, -1, np.int64)
            self.first_v = np.zeros(n)
            self.worst_t = np.full(n, -1, np.int64)
            self.worst_v = np.zeros(n)
            self.worst_x = np.zeros(n)
            self.met_at = np.full(n, -1, np.int64)
        elif isinstance(self.proto, ModeCheck):
            self.first_t = np.full(n, -1, np.int64)
            self.first_mode = [""] * n
        elif isinstance(self.proto, Disarmed):
            self.state_t = np.full(n, -1, np.int64)
            self.state_armed = np.zeros(n, bool)
        elif isinstance(self.proto, Position):
            self.first_t = np.full(n, -1, np.int64)
            self.first_d = np.zeros(n)
            self.first_p = np.zeros((n, 3))

    def inside(self, t: int) -> bool:
        s, e = self.spec.start_us, self.spec.end_us
        return (s is None or t >= s) and (e is None or t <= e)

    def observe(self, snap: _Snap, t: int, metrics: _Metrics, modes: list[str]) -> None:
        from sitl.scenario.checks import Bounded, Disarmed, ModeCheck, Position

        if not self.inside(t):
            return
        p = self.proto
        if isinstance(p, Bounded):
            rows = metrics.in_flight() if p.gate is not None else np.ones(self.n, bool)
            self.seen += rows
            v = np.asarray(getattr(snap, p.of), dtype=float)
            finite = np.isfinite(v)
            if finite.all():
                excess = np.maximum(np.maximum(p.lo - v, v - p.hi), 0.0)
            else:
                with np.errstate(invalid="ignore"):
                    excess = np.where(finite, np.maximum(np.maximum(p.lo - v, v - p.hi), 0.0), math.inf)
            if p.mode == "always":
                bad = rows & (excess > 0)
                new = bad & (self.first_t < 0)
                self.first_t[new] = t
                self.first_v[new] = v[new]
                worse = bad & ((self.worst_t < 0) | (excess > self.worst_x))
            else:
                met = rows & (excess == 0) & (self.met_at < 0)
                self.met_at[met] = t
                worse = rows & ((self.worst_t < 0) | (excess < self.worst_x))
            self.worst_t[worse] = t
            self.worst_v[worse] = v[worse]
            self.worst_x[worse] = excess[worse]
            return
        self.seen += 1
        if isinstance(p, ModeCheck):
            for i in np.flatnonzero(self.first_t < 0):
                if modes[i] != p.want:
                    self.first_t[i] = t
                    self.first_mode[i] = modes[i]
        elif isinstance(p, Disarmed):
            self.state_t[:] = t
            self.state_armed[:] = snap.armed
        elif isinstance(p, Position):
            dn, de, dd = snap.north - p.p[0], snap.east - p.p[1], snap.down - p.p[2]
            d = np.hypot(dn, de) if p.horizontal else np.sqrt(dn * dn + de * de + dd * dd)
            new = (d > p.radius) & (self.first_t < 0)
            self.first_t[new] = t
            self.first_d[new] = d[new]
            self.first_p[new, 0] = snap.north[new]
            self.first_p[new, 1] = snap.east[new]
            self.first_p[new, 2] = snap.down[new]

    def verdict(self, i: int, end_us: int, metrics: Any) -> Any:
        from sitl.scenario.checks import Bounded, Disarmed, ModeCheck, Position, make_check

        c = make_check(self.spec)
        c.seen = int(self.seen[i])
        if isinstance(c, Bounded):
            c.first = None if self.first_t[i] < 0 else (int(self.first_t[i]), float(self.first_v[i]))
            c.worst = None if self.worst_t[i] < 0 else (int(self.worst_t[i]), float(self.worst_v[i]),
                                                        float(self.worst_x[i]))  # fmt: skip
            c.met_at = None if self.met_at[i] < 0 else int(self.met_at[i])
        elif isinstance(c, ModeCheck):
            c.first = None if self.first_t[i] < 0 else (int(self.first_t[i]), self.first_mode[i])
        elif isinstance(c, Disarmed):
            c.state = None if self.state_t[i] < 0 else (int(self.state_t[i]), bool(self.state_armed[i]))
        elif isinstance(c, Position):
            c.first = (
                None
                if self.first_t[i] < 0
                else (
                    int(self.first_t[i]),
                    float(self.first_d[i]),
                    (float(self.first_p[i, 0]), float(self.first_p[i, 1]), float(self.first_p[i, 2])),
                )
            )
        return c.verdict(end_us, metrics)


# ----------------------------------------------------------------------------- the batch run


class BatchRun:
    """One scenario point, N seeds, stepped together (the runner's step order, `ScenarioRun`)."""

    def __init__(self, scenario: Any, seeds: Sequence[int], overrides: dict[str, Any]) -> None:
        from sitl.control.engine import StackEngine
        from sitl.scenario import faults
        from sitl.world import World

        check_batchable(scenario)
        spec = self.spec = scenario.spec
        self.name = spec.name
        self.seeds = [int(s) for s in seeds]
        self.overrides = dict(overrides)
        n = self.n = len(self.seeds)
        self.end_us = spec.duration_us
        self.world = World(spec.vehicle, n, seed=self.seeds, environment=spec.environment, dt_us=spec.dt_us,
                           overrides=spec.vehicle_overrides or None)  # fmt: skip
        self.world.reset(**spec.initial)
        w = self.world
        start = np.array(spec.initial.get("position", [0.0, 0.0, 0.0]), dtype=float)
        self.home_ned = np.array([start[0], start[1], float(w.last_truth.ground_down[0])])
        self.sensor_layer = faults.SensorLayer(w)
        self.battery_shared: dict[str, float] = {"voltage_drop": 0.0}
        self.stack = StackEngine(w.vehicle, w.environment.home, n, params=spec.params)
        if np.any(self.home_ned[:2]):
            self.stack.set_home(np.array([self.home_ned[0], self.home_ned[1], float(w.state.position[0, 2])]))
        self.streams: list[tuple[int, Setpoint | Sticks]] = []  # streamed (until µs), as the runner's
        self.has_battery = w.vehicle.battery is not None
        self.metrics = _Metrics(n)
        self.checks = [_Check(c, n) for c in spec.checks]
        self.pending: list[tuple[int, int, int, Any]] = []
        self._order = 0
        self.active: dict[int, Any] = {}
        self.gps_fix = np.full(n, 3, np.int64)
        for e in spec.events:
            self._push(e.at_us, 0, e)
        self._tick()

    def _push(self, t: int, kind: int, e: Any) -> None:
        heapq.heappush(self.pending, (t, self._order, kind, e))
        self._order += 1

    def soc(self) -> np.ndarray:
        s = self.world.sim.state.state_of_charge
        return np.array(s, dtype=float) if self.has_battery else np.full(self.n, math.nan)

    def snapshot(self) -> _Snap:
        w = self.world
        s = w.state
        p, v, q = s.position, s.velocity, s.attitude
        x, y = q[:, 1], q[:, 2]
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)
        pn, pe, pd = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
        vn, ve, vd = v[:, 0], v[:, 1], v[:, 2]
        ground = w.last_truth.ground_down
        wind = np.broadcast_to(w.wind, (self.n, 3))
        gps = w.readings.gps
        if gps is not None:
            self.gps_fix = np.asarray(gps.fix_type, dtype=np.int64).reshape(self.n).copy()
        out = w.sim.outputs
        return _Snap(
            t=np.full(self.n, w.time_us * 1e-6),
            altitude=-(pd - float(self.home_ned[2])),
            agl=ground - pd,
            north=pn, east=pe, down=pd,
            speed=np.sqrt(vn * vn + ve * ve + vd * vd),
            ground_speed=np.hypot(vn, ve),
            climb_rate=-vd,
            cos_tilt=cos_tilt,
            tilt=np.degrees(np.arccos(np.clip(cos_tilt, -1.0, 1.0))),
            yaw=np.degrees(quaternion_to_yaw(q)),
            home_distance=np.hypot(pn - self.home_ned[0], pe - self.home_ned[1]),
            armed=self.stack.rows.armed.copy(),
            landed=np.asarray(s.landed, dtype=bool).copy(),
            battery=self.soc(),
            voltage=np.asarray(out.battery_voltage, dtype=float) - self.battery_shared["voltage_drop"],
            wind_speed=np.sqrt((wind * wind).sum(axis=1)),
            estimate_valid=np.ones(self.n, bool),
            estimate_error=np.zeros(self.n),
            gps_fix=self.gps_fix.copy(),
        )  # fmt: skip

    def _tick(self) -> None:
        t = int(self.world.time_us)
        snap = self.last = self.snapshot()
        self.metrics.observe(snap, t)
        modes = self.stack.mode_names()
        for c in self.checks:
            c.observe(snap, t, self.metrics, modes)
        while self.pending and self.pending[0][0] <= t:
            _, _, kind, e = heapq.heappop(self.pending)
            if kind == 0:
                self._fire(e)
            else:
                self._clear(e)
        for until, sp in list(self.streams):  # the runner's order: after the events
            if t > until:
                self.streams.remove((until, sp))
            elif isinstance(sp, Sticks):
                self.stack.manual_control(sp, t)
            else:
                self.stack.set_offboard_setpoint(sp, t)

    def _fire(self, e: Any) -> None:
        from sitl.scenario import faults

        w, a, st = self.world, e.args, self.stack
        if e.action == "command":
            if e.name in ("land", "rtl"):  # the runner's order: the metric first, then the command
                self.metrics.landing_started(np.ones(self.n, bool), w.time_us)
            if e.name == "land":
                st.land()
            elif e.name == "rtl":
                st.return_to_launch()
            elif e.name == "arm":
                st.arm(None, a.get("force", False))
            elif e.name == "disarm":
                st.disarm(None, a.get("force", False))
            elif e.name == "takeoff":
                st.takeoff(None, a.get("altitude"))
            elif e.name == "hold":
                st.hold()
            elif e.name == "goto":
                yaw = a.get("yaw_deg")
                st.goto(self._ned_of(a["position"]), math.radians(yaw) if yaw is not None else None, a.get("speed"))
            elif e.name == "mission":
                accepted = np.array([not r for r in st.upload_mission(mission_items(self, a))])
                if accepted.any() and a.get("start", True):
                    st.start_mission(accepted)
            elif e.name == "setpoint":
                sp = offboard_setpoint(a)
                self.streams[:] = [(u, x) for u, x in self.streams if not isinstance(x, Setpoint)]
                if not st.set_offboard_setpoint(sp, w.time_us)[0]:
                    self.streams.append((self._stream_end(a), sp))
                    st.set_mode(Mode.OFFBOARD, st.rows.mode != OFFBOARD)
            elif e.name == "sticks":
                sticks = scenario_sticks(a)
                self.streams[:] = [(u, x) for u, x in self.streams if not isinstance(x, Sticks)]
                st.manual_control(sticks, w.time_us)
                self.streams.append((self._stream_end(a), sticks))
            elif e.name == "mode":
                st.set_mode(Mode(a["mode"]))
            elif e.name == "fence":
                fence = scenario_fence(a["zones"])
                if isinstance(fence, str):
                    raise BatchUnsupportedError(fence)  # the per-run path words the refusal
                st.upload_fence(fence)
            elif e.name == "rally":
                st.upload_rally(np.array([self._ned_of(p) for p in a["points"]]))
            elif e.name == "set_param":
                st.set_param(a["param"], a["value"])
            return
        text = e.label or f"{e.action} {e.name}"
        if e.action == "environment":
            active: Any = faults.WindChange(text, w, e.name, a, e.index)
        elif e.name == "motor":
            active = faults.MotorFault(text, w, a["rotor"], a["efficiency"])
        elif e.name == "actuator":
            active = faults.StuckActuator(text, w, a["channel"], a["value"])
        elif e.name == "sensor":
            active = faults.SensorFault(text, self.sensor_layer, a["sensor"], a["mode"], a["instance"], a, e.index)
        elif e.name == "gps":
            active = faults.GpsFault(text, w, self.sensor_layer, a, e.index)
        elif e.name == "mag_disturbance":
            active = faults.SensorFault(text, self.sensor_layer, "mag", "disturbance", None, a, e.index)
        else:
            active = faults.BatteryFault(text, w, a, self.battery_shared)
        self.active[e.index] = active
        if e.duration_us is not None:
            self._push(w.time_us + e.duration_us, 1, e)

    def _stream_end(self, a: dict[str, Any]) -> int:
        """Until when a streamed setpoint or stick command is sent (0 s: to the end), as the runner's."""
        stream_s = float(a.get("stream_s", 0.0))
        return self.world.time_us + round(stream_s * 1e6) if stream_s > 0 else self.end_us + 1

    def _clear(self, e: Any) -> None:
        active = self.active.pop(e.index, None)
        if active is not None:
            active.clear()

    def _ned_of(self, point: dict[str, Any]) -> np.ndarray:
        from sitl.env.geodesy import geodetic_to_ned

        if "ned" in point:
            return np.asarray(point["ned"], dtype=float)
        home = self.world.environment.home
        ned = geodetic_to_ned(np.array(point["lat"]), np.array(point["lon"]),
                              np.array(home.altitude_m + point["alt"]), home)  # fmt: skip
        return np.asarray(ned, dtype=float).reshape(3)

    def run(self) -> None:
        w, st = self.world, self.stack
        while w.time_us < self.end_us:
            truth = w.last_truth  # a truth estimate: always valid
            actuators = st.update(w.time_us, truth.position, truth.velocity, truth.attitude, truth.body_rate, True,
                                  w.sim.state.landed, self.soc(), w.sim.state.rotor_speed)  # fmt: skip
            w.step(actuators=actuators)
            if st.events:  # the per-run path notes them; the batch's evidence is its own
                st.events.clear()
            if st.entered_landing.any():  # the runner notes the stack's LAND/RTL mode event after the step
                self.metrics.landing_started(st.entered_landing, w.time_us)
                st.entered_landing[:] = False
            self._tick()

    def results(self, wall_s: float) -> list[ScenarioResult]:
        from sitl.scenario.conditions import Snapshot

        end = int(self.world.time_us)
        out = []
        s = self.last
        for i, seed in enumerate(self.seeds):
            last = Snapshot(altitude=float(s.altitude[i]), home_distance=float(s.home_distance[i]))
            m = self.metrics.row(i, last)
            failures = [f for c in self.checks if (f := c.verdict(i, end, m)) is not None]
            out.append(ScenarioResult(
                name=self.name, seed=seed, passed=not failures, failures=failures, metrics=m.as_dict(),
                overrides=dict(self.overrides), sim_time_s=end * 1e-6, wall_s=wall_s / self.n,
            ))  # fmt: skip
        return out


def run_batch(scenario: Any, seeds: Sequence[int], overrides: dict[str, Any] | None = None) -> list[ScenarioResult]:
    """N seeds of `scenario` (with `overrides`) as one vectorized batch; results in seed order.

    Raises `BatchUnsupportedError` when the scenario is outside the vectorized subset. The whole
    batch is re-run one seed per run if it hits an error."""
    from sitl.scenario.sweep import run_one

    overrides = dict(overrides or {})
    point = scenario.with_overrides(overrides) if overrides else scenario
    check_batchable(point)
    seeds = [int(s) for s in seeds]
    if not seeds:
        return []
    t0 = time.perf_counter()
    try:
        run = BatchRun(point, seeds, overrides)
        run.run()
    except Exception:
        return [run_one(scenario, s, overrides) for s in seeds]  # the per-run path words the error
    return run.results(time.perf_counter() - t0)
