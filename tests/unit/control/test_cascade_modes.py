"""The cascade's manual/attitude-offboard entry points (`FLAG_ATTITUDE`, `FLAG_RATES`, `FLAG_RATE_FF`,
`FLAG_ACC_XY`) flown closed-loop on the model, and the rows without them left bit-identical."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.control import cascade
from sitl.control.estimator import make_estimator
from sitl.control.stack import FlightStack
from sitl.model.quaternion import from_euler, to_euler
from sitl.world import World

DT = 0.004


class Loop:
    """The model hovering at 30 m, flown by `cascade.cascade` on one row with the stack's gains."""

    def __init__(self, vehicle: str = "iris") -> None:
        self.world = World(vehicle)
        self.world.reset(position=(0.0, 0.0, -30.0), rotor_speed=self.world.vehicle.hover_speeds())
        self.stack = FlightStack(self.world.vehicle, self.world.environment.home)
        self.rows = self.stack.rows
        self.estimator = make_estimator("truth", self.world, 0)
        self.hover = self.stack.parameters.get("MPC_THR_HOVER").value  # type: ignore[union-attr]
        sp = self.rows.setpoint[0]
        sp[:] = 0.0
        sp[cascade.S_YAW] = math.nan
        sp[cascade.S_SPEED_XY], sp[cascade.S_SPEED_UP], sp[cascade.S_SPEED_DOWN] = 5.0, 3.0, 1.5

    @property
    def setpoint(self) -> np.ndarray:
        return self.rows.setpoint[0]

    def run(self, seconds: float) -> None:
        r = self.rows
        for _ in range(round(seconds / DT)):
            e = self.estimator.update(self.world)
            r.estimate[0, 0:3], r.estimate[0, 3:6] = e.position, e.velocity
            r.estimate[0, 6:10], r.estimate[0, 10:13] = e.attitude, e.body_rate
            cascade.cascade(r.estimate, r.setpoint, r.gains, r.vehicle, r.rotors, r.state, DT, r.actuators,
                            r.diagnostics)  # fmt: skip
            assert np.all(np.isfinite(r.actuators)) and np.all((r.actuators >= 0) & (r.actuators <= 1))
            self.world.step(actuators=r.actuators[0])

    @property
    def truth(self):
        return self.world.last_truth


@pytest.mark.parametrize("vehicle", ["iris", "hexa_x"])
def test_attitude_rows_converge_to_the_commanded_attitude(vehicle: str) -> None:
    loop = Loop(vehicle)
    target = (math.radians(12.0), math.radians(-8.0), math.radians(40.0))
    sp = loop.setpoint
    sp[cascade.S_FLAGS] = cascade.FLAG_ATTITUDE
    sp[cascade.S_ATTITUDE : cascade.S_ATTITUDE + 4] = from_euler(*target)
    sp[cascade.S_THRUST] = loop.hover
    loop.run(3.0)
    roll, pitch, yaw = to_euler(*loop.truth.attitude[0])
    assert (roll, pitch) == pytest.approx(target[:2], abs=math.radians(1.0))  # the thrust axis first
    assert yaw == pytest.approx(target[2], abs=math.radians(3.5))  # yaw weighs 0.4: slower, a little overshoot
    assert np.all(np.isnan(loop.rows.diagnostics[0, cascade.D_VEL_SP : cascade.D_VEL_SP + 3]))  # not controlled
    assert np.all(loop.rows.state[0, cascade.X_VEL_I : cascade.X_VEL_I + 3] == 0.0)


def test_attitude_thrust_is_the_normalised_collective() -> None:
    """Level at the hover command hovers; 20 % more climbs; 20 % less sinks (PX4 thrust semantics)."""
    climbs = []
    for scale in (1.0, 1.2, 0.8):
        loop = Loop()
        sp = loop.setpoint
        sp[cascade.S_FLAGS] = cascade.FLAG_ATTITUDE
        sp[cascade.S_ATTITUDE : cascade.S_ATTITUDE + 4] = (1.0, 0.0, 0.0, 0.0)
        sp[cascade.S_THRUST] = loop.hover * scale
        loop.run(1.5)
        climbs.append(-float(loop.truth.velocity[0, 2]))
    assert abs(climbs[0]) < 0.3 and climbs[1] > 1.0 and climbs[2] < -1.0


def test_yaw_rate_feed_forward_and_rate_feed_forward_in_attitude_rows() -> None:
    loop = Loop()
    sp = loop.setpoint
    sp[cascade.S_FLAGS] = cascade.FLAG_ATTITUDE | cascade.FLAG_RATE_FF
    sp[cascade.S_ATTITUDE : cascade.S_ATTITUDE + 4] = (1.0, 0.0, 0.0, 0.0)
    sp[cascade.S_THRUST] = loop.hover
    sp[cascade.S_BODY_RATE : cascade.S_BODY_RATE + 3] = (0.3, 0.0, 0.0)
    loop.run(0.02)
    rate_sp = loop.rows.diagnostics[0, cascade.D_RATE_SP]
    sp[cascade.S_FLAGS] = cascade.FLAG_ATTITUDE
    loop.run(0.004)
    assert rate_sp - loop.rows.diagnostics[0, cascade.D_RATE_SP] == pytest.approx(0.3, abs=0.02)


@pytest.mark.parametrize("rates", [(0.0, 0.0, 1.0), (0.6, 0.0, 0.0), (0.0, -0.6, 0.0)])
def test_rate_rows_track_the_commanded_body_rates(rates: tuple[float, float, float]) -> None:
    loop = Loop()
    sp = loop.setpoint
    sp[cascade.S_FLAGS] = cascade.FLAG_RATES
    sp[cascade.S_BODY_RATE : cascade.S_BODY_RATE + 3] = rates
    sp[cascade.S_THRUST] = loop.hover
    loop.run(0.6)
    assert loop.truth.body_rate[0] == pytest.approx(rates, abs=0.05)


def test_rate_rows_nan_axis_is_zero_rate_and_nan_attitude_levels() -> None:
    loop = Loop()
    sp = loop.setpoint
    sp[cascade.S_FLAGS] = cascade.FLAG_RATES
    sp[cascade.S_BODY_RATE : cascade.S_BODY_RATE + 3] = (math.nan, math.nan, math.nan)
    sp[cascade.S_THRUST] = loop.hover
    loop.run(0.5)
    assert loop.truth.body_rate[0] == pytest.approx([0, 0, 0], abs=0.02)
    sp[cascade.S_FLAGS] = cascade.FLAG_ATTITUDE
    sp[cascade.S_ATTITUDE : cascade.S_ATTITUDE + 4] = math.nan
    sp[cascade.S_THRUST] = math.nan  # hovers on the assumed weight
    loop.run(1.0)
    roll, pitch, _ = to_euler(*loop.truth.attitude[0])
    assert abs(roll) < 0.02 and abs(pitch) < 0.02 and abs(loop.truth.velocity[0, 2]) < 0.5


def test_acceleration_xy_rows_fly_the_acceleration_and_hold_altitude() -> None:
    loop = Loop()
    sp = loop.setpoint
    sp[cascade.S_FLAGS] = cascade.FLAG_ACC_XY
    sp[cascade.S_POSITION : cascade.S_POSITION + 3] = (math.nan, math.nan, -30.0)
    sp[cascade.S_VELOCITY : cascade.S_VELOCITY + 3] = (math.nan, math.nan, 0.0)
    sp[cascade.S_ACCEL : cascade.S_ACCEL + 3] = (1.0, 0.0, 0.0)
    loop.run(2.0)
    v = loop.truth.velocity[0]
    assert 1.1 < v[0] < 2.1 and abs(v[1]) < 0.2  # 2 m/s less the rotor drag
    assert abs(loop.truth.position[0, 2] + 30.0) < 0.3


def test_rows_without_the_new_flags_ignore_the_new_columns_bit_for_bit() -> None:
    """Two identical rows, the second with garbage in S_ATTITUDE/S_BODY_RATE/S_THRUST and no new flag:
    every output bit equal, step after step, over a take-off-like climb and a lateral move."""
    loop = Loop()
    r = loop.rows.repeated(2)
    sp = r.setpoint
    sp[:, cascade.S_POSITION : cascade.S_POSITION + 3] = (3.0, -2.0, -32.0)
    sp[1, cascade.S_ATTITUDE :] = (math.nan, 2.0, -3.0, 4.0, 1e9, -1e9, math.inf, 0.9)
    e = loop.estimator.update(loop.world)
    for k in range(2):
        r.estimate[k, 0:3], r.estimate[k, 3:6] = e.position, e.velocity
        r.estimate[k, 6:10], r.estimate[k, 10:13] = e.attitude, e.body_rate
    for _ in range(500):
        cascade.cascade(r.estimate, r.setpoint, r.gains, r.vehicle, r.rotors, r.state, DT, r.actuators,
                        r.diagnostics)  # fmt: skip
        assert r.actuators[0].tobytes() == r.actuators[1].tobytes()
        assert r.state[0].tobytes() == r.state[1].tobytes()
        assert r.diagnostics[0].tobytes() == r.diagnostics[1].tobytes()
        loop.world.step(actuators=r.actuators[0])
        e = loop.estimator.update(loop.world)
        for k in range(2):
            r.estimate[k, 0:3], r.estimate[k, 3:6] = e.position, e.velocity
            r.estimate[k, 6:10], r.estimate[k, 10:13] = e.attitude, e.body_rate


def test_setpoint_layout_appended_at_the_end() -> None:
    assert cascade.S_FLAGS == 14 and cascade.S_ATTITUDE == cascade.S_FLAGS + 1
    assert cascade.S_BODY_RATE == cascade.S_ATTITUDE + 4 and cascade.S_THRUST == cascade.S_BODY_RATE + 3
    assert cascade.S_SIZE == cascade.S_THRUST + 1
    bits = [cascade.FLAG_IDLE, cascade.FLAG_GROUNDED, cascade.FLAG_ATTITUDE, cascade.FLAG_RATES,
            cascade.FLAG_RATE_FF, cascade.FLAG_ACC_XY]  # fmt: skip
    assert sum(bits) == 63 and len(set(bits)) == 6


def test_collective_thrust_through_the_command_curve(iris) -> None:
    row, _ = cascade.vehicle_row(iris)
    hover_u = float(FlightStack(iris, World("iris").environment.home).parameters.get("MPC_THR_HOVER").value)  # type: ignore[union-attr]
    assert cascade.collective_thrust(hover_u, row, 4) == pytest.approx(iris.mass * iris.gravity, rel=2e-3)
    assert cascade.collective_thrust(1.0, row, 4) == pytest.approx(iris.max_thrust(), rel=1e-9)
    assert cascade.collective_thrust(7.0, row, 4) == cascade.collective_thrust(1.0, row, 4)
    assert cascade.collective_thrust(math.nan, row, 4) == pytest.approx(iris.mass * iris.gravity)
