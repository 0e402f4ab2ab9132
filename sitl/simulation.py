"""The simulation shell: one clock (integer µs of sim time), the state, the commands.

`Simulation` is what the links, the scenarios and the tests drive. It validates every command
before the core sees it: a non-finite value is refused with a counted, logged reason and the
vehicle keeps its last valid command, so the state can never become NaN.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sitl.model import ACTUATORS, ROTOR_SPEEDS, Outputs, State, StateError, outputs_view
from sitl.model.batch import run_batch
from sitl.model.integrators import METHODS, WORK_ROWS, accept_commands, all_finite
from sitl.model.layout import row_size
from sitl.model.params import DENSITY_REFERENCE, GRAVITY, GROUND_DOWN, ModelParams
from sitl.rejections import Rejections
from sitl.vehicle import Vehicle, load_vehicle

DEFAULT_STEP_US = 4000  # 250 Hz, PX4's lockstep sensor rate
ACTUATOR_LIMITS = (0.0, 1.0)  # normalized
ROTOR_SPEED_LIMITS = (0.0, 1e9)  # rad/s: only negative speeds are clipped


class CommandError(ValueError):
    """A command of the wrong shape or kind (a programming error, raised, not counted)."""


class Simulation:
    """N copies of one vehicle, stepped together in fixed steps of sim time.

    >>> sim = Simulation("iris")
    >>> sim.step(actuators=sim.vehicle.hover_commands())
    >>> sim.time_us
    4000
    """

    def __init__(
        self,
        vehicle: str | dict[str, Any] | Vehicle = "iris",
        count: int = 1,
        *,
        dt_us: int = DEFAULT_STEP_US,
        substeps: int | None = None,
        integrator: str | None = None,
        params: ModelParams | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> None:
        self.vehicle = load_vehicle(vehicle, overrides)
        if not isinstance(dt_us, (int, np.integer)) or isinstance(dt_us, bool) or dt_us <= 0:
            raise ValueError(f"dt_us must be a positive integer number of microseconds, got {dt_us!r}")
        self.dt_us = int(dt_us)
        self.substeps = int(substeps if substeps is not None else self.vehicle.substeps)
        if self.substeps < 1:
            raise ValueError(f"substeps must be ≥ 1, got {self.substeps}")
        method = integrator or self.vehicle.integrator
        if method not in METHODS:
            raise ValueError(f"integrator must be one of {', '.join(METHODS)}, got {method!r}")
        self.integrator = method
        self._method = METHODS[method]
        self._dt = self.dt_us * 1e-6
        self.params = params if params is not None else self.vehicle.params()
        rows = self.params.rows
        if rows not in (1, count):
            raise ValueError(f"params have {rows} rows; expected 1 or count={count}")
        self.count = count
        self.rejections = Rejections(f"{self.vehicle.name} command")
        self.time_us = 0
        self._reset_buffers()
        self.reset()

    def _reset_buffers(self) -> None:
        n, r, c = self.count, self.vehicle.rotor_count, self.vehicle.channel_count
        self._work = np.zeros((n, WORK_ROWS, row_size(r)))
        self._out = np.zeros((n, 5))
        self.outputs: Outputs = outputs_view(self._out)
        self._actuators = np.zeros((n, c))
        self._speeds = np.zeros((n, r))
        self._zero_wind = np.zeros((1, 3))
        self._reference_density = np.ascontiguousarray(self.params.column(DENSITY_REFERENCE))

    @property
    def actuators(self) -> np.ndarray:
        """The actuator commands held now, (N, C) normalized: the last valid ones accepted.

        A read-only view of the live buffer (no copy, so an observer reading it every step pays
        nothing): it changes with the next `step`; copy it to keep it."""
        view = self._actuators.view()
        view.flags.writeable = False
        return view

    @property
    def output_array(self) -> np.ndarray:
        """The kernel outputs of the last step as one (N, 5) array, read-only, no copy: specific
        force x, y, z (m/s², FRD), battery voltage (V), current (A) — what `outputs` names.
        For recorders that copy all of them per step in one go."""
        view = self._out.view()
        view.flags.writeable = False
        return view

    def reset(self, **initial: Any) -> None:
        """Restart at t = 0 from an initial state (see `State.initial` for the fields).

        Defaults: at rest on the ground at the origin, level, rotors stopped, battery at its
        configured initial charge.
        """
        if "state_of_charge" not in initial and self.vehicle.battery is not None:
            initial["state_of_charge"] = self.vehicle.battery.initial_charge
        ground = float(self.params.column(GROUND_DOWN)[0])
        try:
            self.state = State.initial(self.count, self.vehicle.rotor_count, ground_down=ground, **initial)
        except TypeError as e:
            raise StateError(f"unknown initial state field: {e}") from None
        self.time_us = 0
        self._actuators[:] = 0.0
        self._speeds[:] = 0.0
        self._out[:] = 0.0
        self._out[:, 2] = -self.params.column(GRAVITY) * self.state.landed  # at rest: (0, 0, −g)

    def step(
        self,
        actuators: Any = None,
        *,
        rotor_speeds: Any = None,
        wind: Any = None,
        air_density: Any = None,
    ) -> Outputs:
        """Advance every vehicle by one step of `dt_us`.

        Give exactly one of `actuators` (normalized [0, 1] per channel, (C,) or (N, C)) or
        `rotor_speeds` (rad/s per rotor, (R,) or (N, R)). `wind` is NED m/s, (3,) or (N, 3);
        `air_density` kg/m³ (default: the vehicle's reference density).
        """
        if (actuators is None) == (rotor_speeds is None):
            raise CommandError("give exactly one of actuators= or rotor_speeds=")
        if actuators is not None:
            kind, held = ACTUATORS, self._actuators
            self._accept(actuators, held, "actuator", ACTUATOR_LIMITS[0], ACTUATOR_LIMITS[1])
        else:
            kind, held = ROTOR_SPEEDS, self._speeds
            self._accept(rotor_speeds, held, "rotor speed", ROTOR_SPEED_LIMITS[0], ROTOR_SPEED_LIMITS[1])
        if wind is None and air_density is None:
            wind_arr, rho = self._zero_wind, self._reference_density
        else:
            wind_arr, rho = self.environment_arrays(wind, air_density)
        run_batch(
            self.state.array,
            self.state.landed,
            held,
            kind,
            wind_arr,
            rho,
            self.params,
            self._dt,
            self.substeps,
            self._method,
            self._work,
            self._out,
        )
        self.time_us += self.dt_us
        return self.outputs

    # --- the step inside a caller's kernel (`sitl.world_kernel`) -------------------------------
    def environment_arrays(self, wind: Any = None, air_density: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """The wind and density arrays the compiled step is given for `step`'s `wind` and
        `air_density` (validated: a non-finite value is refused and counted, calm air or the
        reference density used instead)."""
        wind_arr = self._zero_wind if wind is None else self._environment(wind, (self.count, 3), "wind")
        rho = (
            self._reference_density
            if air_density is None
            else self._environment(air_density, (self.count,), "air_density")
        )
        return wind_arr, rho

    def kernel_arguments(self, kind: int) -> tuple[Any, ...]:
        """`integrators.step_batch`'s arguments but the command, wind, density and row bounds, with
        the held commands of `kind` (ACTUATORS or ROTOR_SPEEDS) first: for a caller that runs the
        step inside its own kernel, validating the commands into the held row there
        (`accept_commands`) and calling `commit` after. Views of live arrays: valid until a reset."""
        held = self._actuators if kind == ACTUATORS else self._speeds
        s, p = self.state, self.params
        return (held, s.array, s.landed, kind, p.vehicle, p.rotors, self._dt, self.substeps, self._method, self._work,
                self._out)  # fmt: skip

    def command_limits(self, kind: int) -> tuple[float, float]:
        """The [low, high] commands of `kind` are clipped to (actuators normalized, rotor speeds rad/s)."""
        return ACTUATOR_LIMITS if kind == ACTUATORS else ROTOR_SPEED_LIMITS

    def commit(self, commands: np.ndarray, kind: int, refused: int) -> None:
        """After a step run by a caller's kernel from `kernel_arguments`: the clock moves on one
        step, and the `refused` rows of `commands` are counted as `step` counts them."""
        if refused:
            self._report_refused(commands, "actuator" if kind == ACTUATORS else "rotor speed")
        self.time_us += self.dt_us

    def _accept(self, value: Any, held: np.ndarray, what: str, lo: float, hi: float) -> None:
        """Copy valid rows of `value` into `held`; refuse (count, keep last) non-finite rows."""
        if type(value) is np.ndarray and value.dtype == np.float64:
            array = value  # the usual case, without a conversion
        else:
            try:
                array = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise CommandError(f"{what} commands must be numbers, got {value!r}") from None
        width = held.shape[1]
        if array.shape == (width,):
            # one command for every vehicle: copied out to (N, C) so the compiled kernel sees the
            # same C-contiguous float64 layout as an (N, C) command (no second specialisation)
            array = array[None, :] if held.shape[0] == 1 else np.ascontiguousarray(np.broadcast_to(array, held.shape))
        if array.shape != held.shape:
            raise CommandError(
                f"expected {width} {what} values per vehicle for {self.vehicle.name!r} "
                f"(shape ({width},) or {held.shape}), got shape {array.shape}"
            )
        if accept_commands(array, held, lo, hi):
            self._report_refused(array, what)

    def _report_refused(self, array: np.ndarray, what: str) -> None:
        for i in np.flatnonzero(~np.isfinite(array).all(axis=1)):
            self.rejections.reject(
                f"non-finite {what} command",
                f"vehicle {i} at t={self.time_us} µs: {array[i].tolist()}; holding the last valid command",
            )

    def _environment(self, value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
        array = value if type(value) is np.ndarray and value.dtype == np.float64 else np.asarray(value, dtype=float)
        if array.shape != shape or not array.flags.c_contiguous:
            try:
                array = np.ascontiguousarray(np.broadcast_to(array, shape))
            except ValueError:
                raise CommandError(f"{what} must broadcast to {shape}, got shape {array.shape}") from None
        if not all_finite(array):
            self.rejections.reject(f"non-finite {what}", "using calm air at the reference density")
            return self._zero_wind if what == "wind" else self._reference_density
        if what == "air_density" and np.any(array <= 0):
            self.rejections.reject("non-positive air_density", "using the reference density")
            return self._reference_density
        return array
