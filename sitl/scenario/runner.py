"""`ScenarioRun`: one scenario with one seed, stepped in process on sim time only.

Each step, in order (the standalone vehicle's order, `sitl.standalone`):

1. the controller turns the current estimate (built-in stack) or observation (harness) into
   actuator commands — PX4 instead answers the lockstep server's sensors over TCP;
2. the world steps (command filters → physics → sensors → reading filters → observers);
3. the estimator reads the new readings;
4. the run *ticks* at the new time t: a `Snapshot` of truth, mode and estimate; metrics and
   checks observe it; conditions are evaluated (an event fires at t + delay); then every event
   due at t fires, so a command `at = 12.0` acts on the step that starts at exactly 12.000000 s.

Nothing here reads a wall clock: the same scenario and seed give the same bits.
"""

from __future__ import annotations

import contextlib
import heapq
import math
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from sitl.config import ConfigError
from sitl.control.interface import Battery, Setpoint, Sticks
from sitl.env.geodesy import geodetic_to_ned
from sitl.model import layout as L
from sitl.model.quaternion import yaw_of

from . import faults
from .checks import Metrics, make_check
from .conditions import Snapshot
from .result import CheckFailure, ScenarioResult
from .schema import EventSpec, Parsed

if TYPE_CHECKING:
    from .pilots import Pilot

Progress = Callable[[float], None]


@dataclass
class LogEntry:
    """One line of the run's log: an event fired or cleared, a command's outcome, a stack event."""

    time_s: float
    kind: str  # "event", "clear", "command", "stack", "error"
    text: str


class ScenarioRun:
    """A scenario being run: step it, inspect it, resume it, finish it.

    >>> run = scenario.start(seed=1)          # doctest: +SKIP
    >>> run.run_until(12.0)                   # sim seconds
    >>> run.world.state.position, run.stack.mode
    >>> run.step(250)                         # one more second at 250 Hz
    >>> result = run.finish()

    `pause()` (from a progress callback, a condition event `command = "pause"`, or another
    thread) makes `resume()`/`run_until()` stop at the next step boundary; `resume()` continues
    to the end or the next pause; `finish()` always runs to the end and judges the checks.
    """

    def __init__(
        self,
        parsed: Parsed,
        *,
        seed: int | None = None,
        record: str | Path | None = None,
        progress: Progress | None = None,
        overrides: dict[str, Any] | None = None,
        source_data: dict[str, Any] | None = None,
    ) -> None:
        from sitl.world import World

        self.spec = parsed
        self.seed = parsed.seed if seed is None else int(seed)
        self.overrides = dict(overrides or {})
        self.progress = progress
        self.log: list[LogEntry] = []
        self._paused = False
        self._finished: ScenarioResult | None = None
        self.error: str | None = None
        self.dt_us = parsed.dt_us
        self.end_us = parsed.duration_us
        self.world = World(
            parsed.vehicle,
            1,
            seed=self.seed,
            environment=parsed.environment,
            dt_us=parsed.dt_us,
            overrides=parsed.vehicle_overrides or None,
        )
        self.world.reset(**parsed.initial)
        self.vehicle = self.world.vehicle
        self._has_battery = self.vehicle.battery is not None
        self._charge_column = L.charge_index(self.vehicle.rotor_count)  # of the state row
        start = np.array(parsed.initial.get("position", [0.0, 0.0, 0.0]), dtype=float)
        ground = float(self.world.last_truth.ground_down[0])
        self.home_ned = np.array([start[0], start[1], ground])
        freeze = any(e.name == "sensor" and e.args.get("mode") == "freeze" for e in parsed.events)
        self.sensor_layer = faults.SensorLayer(self.world, remember=freeze)  # `last` only for a freeze
        self.battery_shared: dict[str, float] = {"voltage_drop": 0.0}
        self.metrics = Metrics()
        self.checks = [make_check(c) for c in parsed.checks]
        self._pending_at: list[tuple[int, int, int, EventSpec]] = []  # (time, order, kind 0 fire/1 clear, spec)
        self._order = 0
        self._waiting: list[EventSpec] = [e for e in parsed.events if e.when is not None]
        self._active: dict[int, faults.Active] = {}
        self._until: list[tuple[EventSpec, faults.Active]] = []
        self._streams: list[tuple[int, Setpoint | Sticks]] = []  # offboard setpoints / sticks streamed until t
        for e in parsed.events:
            if e.at_us is not None:
                self._push(e.at_us, 0, e)
        self.recorder: Any = None
        self.recording_handle: Any = None
        self.recording_path: Path | None = Path(record) if record is not None else None
        self.pilot = self._make_pilot()
        if self.recording_path is not None:
            self._open_recording(self.recording_path)
        self.snapshot = Snapshot()
        self._tick()

    # --- public -----------------------------------------------------------------------------
    @property
    def time_us(self) -> int:
        return int(self.world.sim.time_us)

    @property
    def time_s(self) -> float:
        return self.world.time_us / 1e6

    @property
    def stack(self) -> Any:
        """The built-in flight stack (None for a harness or PX4 controller)."""
        return getattr(self.pilot, "stack", None)

    @property
    def estimate(self) -> Any:
        return getattr(self.pilot, "estimate", None)

    @property
    def done(self) -> bool:
        return self.time_us >= self.end_us or self.error is not None

    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self) -> None:
        """Stop `resume`/`run_until` at the next step boundary (callable from a callback)."""
        self._paused = True

    def step(self, n: int = 1) -> ScenarioRun:
        """Exactly `n` steps (fewer at the end of the scenario); ignores pauses."""
        for _ in range(int(n)):
            if self.done:
                break
            self._step_once()
        return self

    def run_until(self, t_s: float) -> ScenarioRun:
        """Step until sim time t_s (on a step), the end, or a pause."""
        target = min(round(t_s * 1e6 / self.dt_us) * self.dt_us, self.end_us)
        self._paused = False
        while self.time_us < target and not self.done and not self._paused:
            self._step_once()
        return self

    def resume(self) -> ScenarioRun:
        """Continue to the end of the scenario or the next pause."""
        return self.run_until(self.end_us * 1e-6)

    def finish(self) -> ScenarioResult:
        """Run to the end (whatever pauses), judge the checks, close the recording."""
        if self._finished is not None:
            return self._finished
        try:
            sim, end = self.world.sim, self.end_us
            while sim.time_us < end and self.error is None:  # `not self.done`, inline: every step
                self._step_once()
        except Exception as e:  # a crash in a harness, a bad fault argument: a result, not a traceback
            self._fail(e)
        result = self._result()
        self._finished = result
        self._close()
        return result

    def close(self) -> None:
        """Release sockets, threads and the recording without judging (an abandoned run)."""
        self._close()

    # --- the step ---------------------------------------------------------------------------
    def _step_once(self) -> None:
        try:
            self.pilot.step(self)
        except Exception as e:
            self._fail(e)
            return
        self._tick()

    def _fail(self, e: BaseException) -> None:
        if self.error is None:
            kind = "ConfigError" if isinstance(e, ConfigError) else type(e).__name__
            self.error = f"{kind}: {e} (at t = {self.time_s:.3f} s)"
            self.log.append(LogEntry(self.time_s, "error", self.error))

    def battery(self) -> Battery:
        sim = self.world.sim
        out = sim.outputs
        return Battery(  # `.item`: Python floats without numpy scalars
            out.battery_voltage.item(0) - self.battery_shared["voltage_drop"],
            out.battery_current.item(0),
            sim.state.array.item(0, self._charge_column) if self._has_battery else math.nan,
        )

    def _tick(self) -> None:
        """After a step (and once at t = 0): observe, evaluate conditions, fire due events."""
        t = int(self.world.sim.time_us)  # `self.time_us`
        snap = self.snapshot = self._snapshot(t)
        metrics = self.metrics
        metrics.observe(snap, t)
        for c in self.checks:
            c.observe(snap, t, metrics)
        if self._waiting:
            for e in list(self._waiting):
                try:
                    hit = e.when(snap) if e.when is not None else False
                except Exception as err:
                    raise RuntimeError(f"events.{e.index}.when {e.when.text if e.when else ''!r}: {err}") from err
                if hit:
                    self._waiting.remove(e)
                    self._push(t + e.delay_us, 0, e)
        if self._until:
            for e, active in list(self._until):
                if e.until is not None and e.until(snap):
                    self._until.remove((e, active))
                    self._clear(e)
        pending = self._pending_at
        while pending and pending[0][0] <= t:
            _, _, kind, e = heapq.heappop(pending)
            if kind == 0:
                self._fire(e)
            else:
                self._clear(e)
        if self._streams:
            for until, sp in list(self._streams):
                if t > until:
                    self._streams.remove((until, sp))
                else:
                    self.pilot.stream_setpoint(self, sp)
        if self.progress is not None:
            self.progress(min(1.0, t / self.end_us))

    def _push(self, time_us: int, kind: int, e: EventSpec) -> None:
        heapq.heappush(self._pending_at, (time_us, self._order, kind, e))
        self._order += 1

    def _describe(self, e: EventSpec) -> str:
        if e.label:
            return e.label
        args = ", ".join(f"{k}={v}" for k, v in e.args.items() if v is not None)
        return f"{e.action} {e.name}" + (f" ({args})" if args else "")

    def _fire(self, e: EventSpec) -> None:
        text = self._describe(e)
        self.note("event", f"events.{e.index}: {text}")
        if e.action == "command":
            if e.name == "pause":
                self.pause()
                return
            if e.name in ("land", "rtl"):
                self.metrics.landing_started(self.time_us)
            outcome = self.pilot.command(self, e.name, e.args)
            self.note("command", f"{e.name}: {outcome}")
            return
        active = self._apply(e, text)
        self._active[e.index] = active
        if e.duration_us is not None:
            self._push(self.time_us + e.duration_us, 1, e)
        if e.until is not None:
            self._until.append((e, active))

    def _apply(self, e: EventSpec, text: str) -> faults.Active:
        w, a = self.world, e.args
        if e.action == "environment":
            return faults.WindChange(text, w, e.name, a, e.index)
        if e.name == "motor":
            return faults.MotorFault(text, w, a["rotor"], a["efficiency"])
        if e.name == "actuator":
            return faults.StuckActuator(text, w, a["channel"], a["value"])
        if e.name == "sensor":
            return faults.SensorFault(text, self.sensor_layer, a["sensor"], a["mode"], a["instance"], a, e.index)
        if e.name == "gps":
            return faults.GpsFault(text, w, self.sensor_layer, a, e.index)
        if e.name == "mag_disturbance":
            return faults.SensorFault(text, self.sensor_layer, "mag", "disturbance", None, a, e.index)
        if e.name == "battery":
            return faults.BatteryFault(text, w, a, self.battery_shared)
        raise ValueError(f"unknown fault {e.name!r}")

    def _clear(self, e: EventSpec) -> None:
        active = self._active.pop(e.index, None)
        if active is None:
            return
        active.clear()
        self._until = [(x, a) for x, a in self._until if x.index != e.index]
        self.note("clear", f"events.{e.index}: cleared {active.text}")

    def note(self, kind: str, text: str) -> None:
        """Add a line to the run's log (and to its recording's events): what pilots tell."""
        self.log.append(LogEntry(self.time_s, kind, text))
        if self.recorder is not None:
            level = "WARN" if kind in ("event", "clear") else "ERROR" if kind == "error" else "INFO"
            self.recorder.event(text, level)

    # --- what checks and conditions see -----------------------------------------------------
    def _snapshot(self, time_us: int) -> Snapshot:
        """The snapshot at `time_us` from Python floats: the state row is read once (`tolist`), so
        no numpy scalar is built or converted (this ran every step at 20 µs; the same IEEE
        operations in the same order, so the same bits)."""
        world = self.world
        sim = world.sim
        row = sim.state.array.tolist()[0]  # the run's one vehicle
        pn, pe, pd, vn, ve, vd, w, x, y, z = row[0:10]
        cos_tilt = 1.0 - 2.0 * (x * x + y * y)
        c = cos_tilt if cos_tilt < 1.0 else 1.0  # min(1.0, cos_tilt), as `min` compares
        tilt = math.degrees(math.acos(c if c > -1.0 else -1.0))  # max(-1.0, c)
        yaw = math.degrees(yaw_of(w, x, y, z))
        hn, he, hd = self.home_ned.tolist()
        ground = world.last_truth.ground_down.item(0)
        wind = world.wind
        winds = cast("list[Any]", wind.tolist())
        wn, we, wd = winds[0] if wind.ndim == 2 else winds
        est = getattr(self.pilot, "estimate", None)  # `self.estimate`, inline
        err = 0.0
        valid = True
        if est is not None:
            valid = bool(est.valid)
            ep = est.position
            en, ee, ed = (ep if type(ep) is np.ndarray else np.asarray(ep, dtype=float)).tolist()
            dn, de, dd = en - pn, ee - pe, ed - pd
            finite = math.isfinite(dn) and math.isfinite(de) and math.isfinite(dd)
            err = math.sqrt(dn * dn + de * de + dd * dd) if finite else math.inf
        gps = world.readings.gps
        fix = self._gps_fix if gps is None else int(gps.fix_type[0])
        self._gps_fix = fix
        pilot = self.pilot
        # positional, in the field order (`conditions.Snapshot`; a test holds the two together):
        # keywords cost 1 µs more per step
        return Snapshot(
            time_us / 1e6,  # t
            -(pd - hd),  # altitude
            ground - pd,  # agl
            pn,  # north
            pe,  # east
            pd,  # down
            math.sqrt(vn * vn + ve * ve + vd * vd),  # speed
            math.hypot(vn, ve),  # ground_speed
            -vd,  # climb_rate
            tilt,
            yaw,
            math.hypot(pn - hn, pe - he),  # home_distance
            bool(pilot.armed),
            bool(sim.state.landed.item(0)),  # landed
            str(pilot.mode),
            row[self._charge_column] if self._has_battery else math.nan,  # battery
            sim.outputs.battery_voltage.item(0) - self.battery_shared["voltage_drop"],  # voltage
            math.sqrt(wn * wn + we * we + wd * wd),  # wind_speed
            valid,  # estimate_valid
            err,  # estimate_error
            fix,  # gps_fix
        )

    _gps_fix = 3

    def ned_of(self, point: dict[str, Any]) -> np.ndarray:
        """A command's position: [n, e, d] NED m as given, or {lat, lon, alt (m above home)}."""
        if "ned" in point:
            return np.asarray(point["ned"], dtype=float)
        home = self.world.environment.home
        ned = geodetic_to_ned(
            np.array(point["lat"]), np.array(point["lon"]), np.array(home.altitude_m + point["alt"]), home
        )
        return np.asarray(ned, dtype=float).reshape(3)

    def stream(self, until_us: int, sp: Setpoint | Sticks) -> None:
        """Keep sending offboard setpoint (or MANUAL_CONTROL sticks) `sp` to the autopilot until sim
        time `until_us`."""
        self._streams.append((until_us, sp))

    def clear_streams(self, kind: type | None = None) -> None:
        """Stop the streams of `kind` (Setpoint or Sticks; None: all): a new one replaces them."""
        self._streams[:] = [(u, sp) for u, sp in self._streams if kind is not None and not isinstance(sp, kind)]

    # --- controller, recording, result ------------------------------------------------------
    def _make_pilot(self) -> Pilot:
        from .pilots import make_pilot

        return make_pilot(self)

    def _open_recording(self, path: Path) -> None:
        from sitl.viz.recorder import FlightRecorder
        from sitl.viz.sinks import Recording

        self.recording_handle = Recording([f"save:{path}"], name=f"scenario {self.spec.name} (seed {self.seed})")

        def armed() -> bool:
            return bool(self.pilot.armed)

        self.recorder = FlightRecorder(self.world, self.recording_handle, armed=armed, attach=True)
        self.recorder.event(f"scenario {self.spec.name}, seed {self.seed}")
        def setpoint(world: Any) -> None:
            target = self.pilot.setpoint_ned()
            if target is not None:
                self.recorder.set_setpoint(target)

        self.world.add_observer(setpoint)

    def _close(self) -> None:
        with contextlib.suppress(Exception):  # a pilot that cannot close must not hide the result
            self.pilot.close()
        if self.recorder is not None:
            for f in self._result_failures_for_log():
                self.recorder.event(f"FAILED {f.message}", "ERROR")
            self.recorder.close()
            self.recording_handle.close()
            self.recorder = None

    def _result_failures_for_log(self) -> list[CheckFailure]:
        return list(self._finished.failures) if self._finished is not None else []

    def failures(self) -> list[CheckFailure]:
        """The checks judged as if the run ended now."""
        out = []
        for c in self.checks:
            f = c.verdict(self.time_us, self.metrics)
            if f is not None:
                out.append(f)
        return out

    def _result(self) -> ScenarioResult:
        failures = self.failures()
        metrics = self.metrics.as_dict()
        return ScenarioResult(
            name=self.spec.name,
            seed=self.seed,
            passed=self.error is None and not failures,
            failures=failures,
            metrics=metrics,
            overrides=dict(self.overrides),
            sim_time_s=self.time_s,
            recording=self.recording_path,
            error=self.error,
        )


def keep_recording_on_failure(result: ScenarioResult, temporary: Path, directory: Path) -> ScenarioResult:
    """Move a temporary recording into `directory` when the run failed, else delete it."""
    if result.passed:
        temporary.unlink(missing_ok=True)
        result.recording = None
        return result
    directory.mkdir(parents=True, exist_ok=True)
    target = directory / f"{_safe(result.name)}-seed{result.seed}.rrd"
    shutil.move(str(temporary), target)
    result.recording = target
    return result


def temporary_recording() -> Path:
    fd, name = tempfile.mkstemp(prefix="sitl-scenario-", suffix=".rrd")
    os.close(fd)
    return Path(name)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "scenario"
