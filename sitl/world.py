"""A world: vehicles, their environment and their sensors, on the simulation's one clock.

Each step: the wind model gives the air each vehicle flies in; the ISA density feeds the rotor
model of vehicles that enable density scaling; the core advances; then every sensor sees the
new truth and the ones that are due produce samples. Time is the `Simulation`'s (integer µs);
nothing here keeps another clock.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any, NamedTuple

import numpy as np

from sitl import world_kernel
from sitl.env import EnvironmentConfig, MagneticField, Wind, atmosphere, wgs84_gravity
from sitl.model import ACTUATORS, ROTOR_SPEEDS
from sitl.model import params as P
from sitl.model.array_table import ArrayTable
from sitl.model.batch import PARALLEL_THRESHOLD, over_rows
from sitl.model.state import State
from sitl.sensors.base import Streams, Truth
from sitl.sensors.suite import Readings, SensorSuite
from sitl.simulation import Simulation
from sitl.vehicle import Vehicle, load_vehicle

FLOAT64 = np.dtype(np.float64)  # NumPy's usual instance of it: an identity test first
Observer = Callable[["World"], None]
CommandFilter = Callable[["World", Any], Any]  # (world, actuators) -> actuators the physics gets
ReadingFilter = Callable[["World", Readings], Readings]  # (world, readings) -> what the autopilot gets


NOTHING_ELSE = (None, None, None, None)  # `SensorSuite.update_others` when no other sensor sampled


class SampleArrays(NamedTuple):
    """One compiled step's samples as their kernels wrote them, for a caller that packs arrays
    (the lockstep's HIL_SENSOR) without `Readings` being built: None where nothing was sampled.
    The arrays are the world's and are overwritten by a later sample unless `readings` was read
    (then its samples keep them): read them before the next step."""

    imu: np.ndarray | None  # (2, N, 3): specific force m/s², body rate rad/s (FRD)
    baro: np.ndarray | None  # (3, N): pressure Pa, pressure altitude m, temperature °C
    mag: np.ndarray | None  # (N, 3) gauss, FRD
    gps: Any  # the other sensors' samples as in Readings
    rangefinder: Any
    optical_flow: Any
    airspeed: Any


class World:
    """N vehicles of one kind with environment and sensors; `step` returns the due samples.

    `readings` is built when first read after a compiled step (nothing builds it for a loop that
    reads `sample_arrays` instead); `advance` is `step` without handing them back.

    Observers (`observers=[fn]` or `add_observer(fn)`) are called as `fn(world)` after every step,
    once the new truth and readings are in place (a flight recorder, a checker). They must not
    raise; they run in the stepping thread, in the order they were added.

    Each step is one compiled call (`sitl.world_kernel`) when the world allows it; `compiled =
    False` makes every step take the Python route, sensor by sensor (the same bits: tests compare).
    """

    compiled = True

    def __init__(
        self,
        vehicle: str | dict[str, Any] | Vehicle = "iris",
        count: int = 1,
        *,
        seed: int | list[int] = 0,
        environment: EnvironmentConfig | None = None,
        dt_us: int = 4000,
        overrides: dict[str, Any] | None = None,
        observers: Iterable[Observer] = (),
        **simulation: Any,
    ) -> None:
        self._observers: list[Observer] = list(observers)
        self._readings: Readings | None = None
        self.sample_arrays: SampleArrays | None = None
        # fault layers (scenarios): empty lists cost nothing; see add_command_filter/add_reading_filter
        self._command_filters: list[CommandFilter] = []
        self._reading_filters: list[ReadingFilter] = []
        self.vehicle = load_vehicle(vehicle, overrides)
        self.environment = environment or EnvironmentConfig()
        params = self.vehicle.params()
        home = self.environment.home
        if self.environment.gravity == "wgs84":
            params.vehicle[:, P.GRAVITY] = float(wgs84_gravity(home.latitude_deg, home.altitude_m))
        self.sim = Simulation(self.vehicle, count, dt_us=dt_us, params=params, **simulation)
        self.count = count
        self.seed = seed
        self._ground_down = np.broadcast_to(self.sim.params.vehicle[:, P.GROUND_DOWN], (count,))
        self.magnetic = MagneticField(self.environment.date_decimal_year)
        self._density_scaling = bool(self.vehicle.aero.density_scaling)
        self._start_sensors()

    def _start_sensors(self) -> None:
        self.streams = Streams(self.seed, self.count)
        self.wind_model = Wind(self.environment.wind, self.streams, self.count)
        # a wind that never changes is looked up once: the model that gave it (a scenario may swap
        # the model for its own), the array, and what the core is handed (None when calm: the
        # core's own still air, with no per-step check of an array that cannot change)
        self.wind = np.zeros((self.count, 3))
        steady = self.wind_model.steady()
        self._steady_model = self.wind_model if steady is not None else None
        self._steady_wind: np.ndarray = self.wind if steady is None else steady  # (unused unless steady)
        self._core_wind = None if steady is None or not steady.any() else steady
        hover = float(np.sqrt(np.mean(self.vehicle.hover_speeds() ** 2)))  # thrust ∝ Ω²
        self.sensors = SensorSuite(
            self.vehicle.sensors, self.streams, self.count, self.magnetic, hover, step_us=self.sim.dt_us
        )
        self.last_truth = self._new_truth()
        self.readings = self.sensors.update(self.last_truth)
        self._plan = CompiledStep.of(self)

    @property
    def readings(self) -> Readings:
        """The samples that came due at the last step (None where a sensor had nothing new)."""
        readings = self._readings
        if readings is None:
            assert self._plan is not None  # only a compiled step leaves them to be built
            readings = self._readings = self._plan.readings()
        return readings

    @readings.setter
    def readings(self, readings: Readings) -> None:
        self._readings = readings
        self.sample_arrays = None  # the Python route: read `readings`

    def reset(self, **initial: Any) -> None:
        """Back to t = 0 from a new initial state (see `State.initial`), sensors and wind restarted
        from the same seeds: a reset world replays bit for bit."""
        self.sim.reset(**initial)
        self._start_sensors()

    def add_observer(self, fn: Observer) -> Observer:
        """Call `fn(world)` after every step from now on; returns `fn`."""
        self._observers.append(fn)
        return fn

    def remove_observer(self, fn: Observer) -> None:
        """Stop calling `fn` (no error when it is not attached)."""
        if fn in self._observers:
            self._observers.remove(fn)

    def add_command_filter(self, fn: CommandFilter) -> CommandFilter:
        """Pass every step's actuator commands through `fn(world, actuators)` before the physics
        (a stuck actuator); whoever commands (built-in stack, harness, PX4) is unaware of it."""
        self._command_filters.append(fn)
        return fn

    def add_reading_filter(self, fn: ReadingFilter) -> ReadingFilter:
        """Pass every step's readings through `fn(world, readings)` before observers, links and
        estimators see them (sensor faults: failure, freeze, bias, extra noise)."""
        self._reading_filters.append(fn)
        return fn

    def remove_filter(self, fn: Any) -> None:
        """Stop applying a command or reading filter (no error when it is not attached)."""
        for filters in (self._command_filters, self._reading_filters):
            if fn in filters:
                filters.remove(fn)

    @property
    def time_us(self) -> int:
        return self.sim.time_us

    @property
    def compiled_steps(self) -> int:
        """Steps since the plan was made (a reset) that took the one compiled call (`sitl.world_kernel`)."""
        return 0 if self._plan is None else self._plan.steps

    @property
    def state(self) -> State:
        return self.sim.state

    def truth(self) -> Truth:
        """The live truth: views of the state, moved on by every step (copy what you keep)."""
        truth = self.last_truth
        if self.sim.state is not self._truth_state:  # a reset replaced the state arrays
            truth = self.last_truth = self._new_truth()
        truth.time_us = self.sim.time_us
        truth.wind = self.wind
        return truth

    def _new_truth(self) -> Truth:
        s = self._truth_state = self.sim.state
        return Truth(
            time_us=self.sim.time_us,
            position=s.position,
            velocity=s.velocity,
            attitude=s.attitude,
            body_rate=s.body_rate,
            specific_force=self.sim.outputs.specific_force,
            rotor_speed=s.rotor_speed,
            wind=self.wind,
            home=self.environment.home,
            ground_down=self._ground_down,
        )

    def step(self, actuators: Any = None, *, rotor_speeds: Any = None) -> Readings:
        """One step of the simulation with the environment's wind and air; then the sensors."""
        self.advance(actuators, rotor_speeds=rotor_speeds)
        return self.readings

    def advance(self, actuators: Any = None, *, rotor_speeds: Any = None) -> None:
        """`step` without building its `Readings` (built when `readings` is first read)."""
        s = self.sim.state
        if self.wind_model is self._steady_model:
            self.wind, core_wind = self._steady_wind, self._core_wind
        else:
            self.wind = core_wind = self.wind_model.sample(
                self.sim.time_us, self.sim.dt_us * 1e-6, s.position, s.velocity, self._ground_down
            )
        if self._command_filters and actuators is not None:
            for f in self._command_filters:
                actuators = f(self, actuators)
        density = None
        if self._density_scaling:
            density = atmosphere.density(self.environment.home.altitude_m - s.position[:, 2])
        plan = self._plan
        if plan is not None and plan.state is not self.sim.state:  # reset from outside the world: new arrays
            plan = self._plan = CompiledStep.of(self)
        samples = None
        if plan is not None and self.compiled:
            samples = plan.step(self, actuators, rotor_speeds, core_wind, density)
        if samples is None:
            self.sim.step(actuators, rotor_speeds=rotor_speeds, wind=core_wind, air_density=density)
            self.last_truth = self.truth()
            self.readings = self.sensors.update(self.last_truth)
        else:
            self._readings = None  # built from the plan's arrays when read
            self.sample_arrays = samples
        for rf in self._reading_filters:
            self.readings = rf(self, self.readings)
        for fn in self._observers:
            fn(self)


class CompiledStep:
    """`World.step` as one `world_kernel.world_step` call: the kernel's argument groups, built
    once for the world's arrays (again after a reset), and the Python decisions around the call."""

    @classmethod
    def of(cls, world: World) -> CompiledStep | None:
        """The plan for `world`, or None when its sensors need the Python route every step (more
        than one IMU, baro or magnetometer, one not fitted, an IMU vibration term)."""
        suite = world.sensors
        if not (len(suite.imus) == len(suite.baros) == len(suite.mags) == 1):
            return None
        if suite.imus[0].kernel_arguments(world.truth()) is None:
            return None
        return cls(world)

    def __init__(self, world: World) -> None:
        sim, suite, truth = world.sim, world.sensors, world.truth()  # the truth of the current state arrays
        self.state = sim.state
        self.imu, self.baro, self.mag = suite.imus[0], suite.baros[0], suite.mags[0]
        imu_in = self.imu.kernel_arguments(truth)
        baro_in = self.baro.kernel_arguments(truth)
        mag_in = self.mag.kernel_arguments(truth)
        assert imu_in is not None and mag_in is not None  # `of` builds no plan otherwise
        # per command kind: (the held commands' shape, the kernel's table)
        self.kinds: dict[int, tuple[tuple[int, ...], ArrayTable]] = {}
        for kind in (ACTUATORS, ROTOR_SPEEDS):
            core = sim.kernel_arguments(kind)
            table = world_kernel.table(core, imu_in, baro_in, mag_in, sim.command_limits(kind))
            self.kinds[kind] = (core[0].shape, table)
        self.calm = sim.environment_arrays(None, None)  # still air at the reference density
        self.threaded = world.count >= PARALLEL_THRESHOLD
        self.steps = 0  # steps taken by the kernel
        self.suite = suite
        # each sensor's output array, written when it is due and reused by its next sample unless
        # Readings were built on it (`handed`: its samples keep it, the next sample gets a new one)
        self.buffers = [self.imu.output(), self.baro.output(), self.mag.output()]
        self.handed = [False, False, False]
        # the samples of a step that sampled nothing beyond the three, by the sampled bits, for the
        # current buffers (the usual step: no tuple built); emptied when a buffer is replaced
        self.plain: list[SampleArrays | None] = [None] * 8
        self.last: SampleArrays | None = None  # the last step's samples, `readings`' input
        self.last_us = 0  # the last step's time

    def step(self, world: World, actuators: Any, rotor_speeds: Any, wind: Any, density: Any) -> SampleArrays | None:
        """Take `World.step`'s step in one kernel call and return its samples; None (nothing done)
        when this step needs the Python route: a command that is not a float64 array of the held
        shape, or (C,) for one vehicle (the route that converts it or says what is wrong). A
        magnetometer sample whose field lookup is due is taken after the kernel (the lookup is at
        the stepped position). The plan is for the simulation's current state arrays (`World.step`
        makes a new one after a reset from outside the world)."""
        sim = world.sim
        if rotor_speeds is None:
            kind, commands = ACTUATORS, actuators
        elif actuators is None:
            kind, commands = ROTOR_SPEEDS, rotor_speeds
        else:
            return None
        shape, table = self.kinds[kind]
        if type(commands) is not np.ndarray:
            return None
        dtype = commands.dtype
        if dtype is not FLOAT64 and dtype != FLOAT64:  # an unpickled array's is equal, not the same
            return None
        if commands.shape != shape:
            if not (shape[0] == 1 and commands.shape == shape[1:]):
                return None
            commands = commands[None, :]  # one vehicle's (C,) command: as `Simulation.step` takes it
        t = sim.time_us + sim.dt_us
        mag = self.mag
        field = mag.wmm_ned
        if field is None:  # no field looked up yet (a plan is made after the first lookup)
            return None
        if table.arrays[world_kernel.MAG_FIELD] is not field:  # a new field was looked up
            table.replace(world_kernel.MAG_FIELD, field)
        imu, baro = self.imu, self.baro
        buffers, handed = self.buffers, self.handed
        due = 0
        if t >= imu.schedule.next_us and imu.schedule.due(t):
            due |= world_kernel.IMU
            if handed[0]:
                buffers[0], handed[0], self.plain = imu.output(), False, [None] * 8
        if t >= baro.schedule.next_us and baro.schedule.due(t):
            due |= world_kernel.BARO
            if handed[1]:
                buffers[1], handed[1], self.plain = baro.output(), False, [None] * 8
        mag_late = False  # a field lookup due: the sample after the step, at the new position
        if t >= mag.schedule.next_us and mag.schedule.due(t):
            if mag.field_current(t):
                due |= world_kernel.MAG
            else:
                mag_late = True
            if handed[2]:
                buffers[2], handed[2], self.plain = mag.output(), False, [None] * 8
        imu_out, baro_out, mag_out = buffers  # a sensor not due is handed its array unwritten
        wind_array, rho = self.calm if wind is None and density is None else sim.environment_arrays(wind, density)
        args = (commands, wind_array, rho, imu_out, baro_out, mag_out, table.table, due, t * 1e-6)
        if self.threaded:  # one pool task per CPU thread for the whole step
            refused = sum(over_rows(world_kernel.world_rows, world.count, *args))
        else:
            refused = world_kernel.world_step(*args)
        sim.commit(commands, kind, refused)
        self.steps += 1
        truth = world.last_truth = world.truth()
        if mag_late:  # the lookup's new field reaches the table at the next step
            mag.measure(truth, mag_out)
            due |= world_kernel.MAG
        self.last_us = t
        others = self.suite.update_others(truth)
        nothing_else = others == NOTHING_ELSE
        samples = self.plain[due] if nothing_else else None
        if samples is None:
            sampled = (
                imu_out if due & world_kernel.IMU else None,
                baro_out if due & world_kernel.BARO else None,
                mag_out if due & world_kernel.MAG else None,
                *others,
            )
            samples = tuple.__new__(SampleArrays, sampled)  # NamedTuple's own __new__ costs twice this
            if nothing_else:
                self.plain[due] = samples
        self.last = samples
        return samples

    def readings(self) -> Readings:
        """The last step's `Readings`, built on its arrays (which its samples keep from now on)."""
        last, t, handed = self.last, self.last_us, self.handed
        assert last is not None
        imu_sample = baro_sample = mag_sample = None
        if last.imu is not None:
            imu_sample, handed[0] = self.imu.sample(t, last.imu), True
        if last.baro is not None:
            baro_sample, handed[1] = self.baro.sample(t, last.baro), True
        if last.mag is not None:
            mag_sample, handed[2] = self.mag.sample(t, last.mag), True
        return self.suite.collect(imu_sample, baro_sample, mag_sample, last[3:])
