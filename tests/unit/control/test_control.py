"""The built-in flight stack (`sitl.control`) flown in-process on `sitl.world.World` at 250 Hz."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from sitl.control import cascade
from sitl.control.estimator import make_estimator
from sitl.control.interface import (
    Battery,
    Event,
    LandedState,
    MissionItem,
    MissionState,
    Mode,
    Result,
    Setpoint,
    Sticks,
)
from sitl.control.stack import FlightStack
from sitl.env.geodesy import ned_to_geodetic
from sitl.model.quaternion import to_euler
from sitl.world import World

VEHICLES = ["iris", "x500", "crazyflie", "hexa_x"]


class Flight:
    """World + FlightStack + estimator, stepped together (the real runner is elsewhere)."""

    def __init__(
        self, vehicle: str = "iris", *, estimator: str = "truth", params: dict[str, float] | None = None, seed: int = 0
    ) -> None:
        self.world = World(vehicle, seed=seed)
        self.home = self.world.environment.home
        self.stack = FlightStack(self.world.vehicle, self.home, params=params)
        self.estimator = make_estimator(estimator, self.world, 0)
        self.battery: Battery | None = None
        self.events: list[Event] = []
        self.reached: dict[int, np.ndarray] = {}  # truth position when each item was reported reached
        self.times: list[float] = []
        self.landed_states: set[LandedState] = set()
        self.positions: list[np.ndarray] = []
        self.on_step: Callable[[Flight], None] | None = None
        self.estimate = self.estimator.update(self.world)
        self.outputs = self.stack.update(self.world.time_us, self.estimate, self._battery())

    def _battery(self) -> Battery:
        if self.battery is not None:
            return self.battery
        return Battery(12.0, 5.0, float(self.world.sim.state.state_of_charge[0]))

    @property
    def t(self) -> float:
        return self.world.time_us * 1e-6

    @property
    def position(self) -> np.ndarray:
        return self.world.last_truth.position[0].copy()

    def step(self) -> None:
        self.world.step(actuators=self.outputs)
        self.estimate = self.estimator.update(self.world)
        if self.on_step is not None:
            self.on_step(self)
        self.outputs = self.stack.update(self.world.time_us, self.estimate, self._battery())
        assert self.outputs.shape == (self.world.vehicle.channel_count,)
        assert np.all(np.isfinite(self.outputs)) and np.all((self.outputs >= 0) & (self.outputs <= 1))
        for e in self.stack.drain_events():
            self.events.append(e)
            if e.kind == "mission_item_reached" and e.seq is not None:
                self.reached.setdefault(e.seq, self.position)
        self.times.append(self.t)
        self.landed_states.add(self.stack.landed_state)
        self.positions.append(self.position)

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> bool:
        """Step for up to `seconds`; True as soon as `until()` holds (None: run it all)."""
        end = self.world.time_us + round(seconds * 1e6)
        while self.world.time_us < end:
            self.step()
            if until is not None and until():
                return True
        return until is None

    def settle(self, seconds: float = 1.0) -> None:
        """Let the estimate become valid on the ground before arming."""
        self.run(seconds, lambda: self.estimate.valid)

    def track(self, since: float) -> np.ndarray:
        t = np.array(self.times)
        return np.array(self.positions)[t >= since]

    def kinds(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    def texts(self) -> str:
        return "\n".join(e.text for e in self.events)

    def takeoff(self, altitude: float | None = None, timeout: float = 20.0) -> None:
        self.settle()
        assert self.stack.arm().accepted, self.stack.prearm_failures()
        assert self.stack.takeoff(altitude).accepted
        assert self.run(timeout, lambda: self.stack.mode == Mode.HOLD), self.texts()


def global_item(seq: int, flight: Flight, ned: tuple[float, float, float], frame: int = 6, **kw: float) -> MissionItem:
    lat, lon, alt = ned_to_geodetic(np.array(ned, dtype=float), flight.home)
    z = float(alt) if frame in (0, 5) else float(alt) - flight.home.altitude_m
    return MissionItem(seq=seq, frame=frame, command=16, x=float(lat), y=float(lon), z=z, **kw)


# --- the whole flight, every vehicle ---------------------------------------------------------


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_takeoff_mission_rtl(vehicle: str) -> None:
    f = Flight(vehicle, params={"RTL_RETURN_ALT": 10.0})
    f.takeoff(10.0)
    start = f.t
    f.run(5.0)
    climb = f.track(0.0)
    altitude = -climb[:, 2]
    assert abs(altitude[-1] - 10.0) < 0.5
    assert altitude.max() < 11.0, f"overshoot {altitude.max() - 10:.2f} m"
    hold = -f.track(start + 2.0)[:, 2]
    assert hold.std() < 0.05 and abs(hold.mean() - 10.0) < 0.2
    assert np.abs(f.track(start)[:, :2]).max() < 0.2
    assert f.stack.landed_state == LandedState.IN_AIR

    # four waypoints: local, global relative, global MSL (ArduPilot home placeholder first), MAVSDK speed item
    wps = [(15.0, 0.0, -10.0), (15.0, 15.0, -12.0), (0.0, 15.0, -10.0), (5.0, 5.0, -8.0)]
    items = [
        MissionItem(seq=0, frame=0, command=16, x=f.home.latitude_deg, y=f.home.longitude_deg, z=f.home.altitude_m),
        MissionItem(seq=1, frame=1, command=16, x=wps[0][0], y=wps[0][1], z=wps[0][2], param2=1.0),
        MissionItem(seq=2, frame=2, command=178, param1=math.nan, param2=4.0, param3=-1.0, param4=math.nan),
        global_item(3, f, wps[1], frame=6, param2=1.0),
        global_item(4, f, wps[2], frame=0, param2=1.0, param1=1.0),
        global_item(5, f, wps[3], frame=3, param2=1.0),
    ]
    assert f.stack.upload_mission(items).accepted
    assert f.stack.mission_current == 1  # the home placeholder is skipped
    assert f.stack.start_mission().accepted
    reached = f.reached
    assert f.run(60.0, lambda: f.stack.mission_state == MissionState.COMPLETE), f.texts()
    assert sorted(reached) == [1, 2, 3, 4, 5]
    for seq, wp in zip([1, 3, 4, 5], wps, strict=True):
        p = reached[seq]
        assert math.hypot(p[0] - wp[0], p[1] - wp[1]) <= 1.0, (seq, p, wp)
        assert abs(p[2] - wp[2]) <= 0.8, (seq, p, wp)
    assert f.stack.mode == Mode.MISSION  # a finished mission loiters at its last item, in MISSION (PX4)
    f.run(3.0)
    assert np.linalg.norm(f.position - np.array(wps[3])) < 0.3

    assert f.stack.return_to_launch().accepted
    assert f.run(60.0, lambda: not f.stack.armed), f.texts()
    assert math.hypot(*f.position[:2]) < 1.0
    assert f.stack.landed_state == LandedState.ON_GROUND
    assert f.world.sim.state.landed[0]
    assert "disarmed" in [e.kind for e in f.events]


# --- arming, takeoff, parameters -------------------------------------------------------------


def test_setpoint_row_is_what_the_cascade_flies() -> None:
    """The flight tasks write the cascade's setpoint row in place (the target is a view of it, no
    copies per step), and what the stack reports as its setpoint is that row."""
    from sitl.control import cascade

    assert cascade.S_VELOCITY == cascade.S_POSITION + 3 and cascade.S_ACCEL == cascade.S_VELOCITY + 3
    f = Flight()
    st = f.stack
    assert np.shares_memory(st.engine.target(0), st.rows.setpoint)
    f.run(0.5)
    assert st.arm().accepted and st.takeoff(3.0).accepted
    f.run(2.0)
    sp = st.rows.setpoint[0]
    assert np.array_equal(sp[cascade.S_POSITION : cascade.S_POSITION + 3], st.setpoint().position)
    assert sp[cascade.S_SPEED_UP] == st.p["MPC_TKO_SPEED"] and sp[cascade.S_SPEED_DOWN] == st.p["MPC_Z_VEL_MAX_DN"]


def test_estimate_of_lists_and_non_finite_values_takes_numpy_way() -> None:
    """An estimate of lists, tuples or float32 flies as the same estimate of float64 vectors (the
    compiled load takes only arrays; the rest goes the numpy way, as before); a non-finite one
    idles the rotors; a wrong shape is still an error."""
    from sitl.control.interface import Estimate

    f = Flight()
    f.run(0.5)
    e = f.estimator.update(f.world)
    b = Battery(16.0, 0.0, 1.0)
    listed = Estimate(e.time_us, list(e.position), tuple(e.velocity), list(e.attitude), e.body_rate, e.valid, e.landed)
    narrow = Estimate(e.time_us, e.position.astype(np.float32), e.velocity.astype(np.float32),
                      e.attitude.astype(np.float32), e.body_rate.astype(np.float32), e.valid, e.landed)  # fmt: skip
    stacks = [FlightStack(f.world.vehicle, f.home) for _ in range(3)]
    out = []
    for st, est in zip(stacks, (e, listed, narrow), strict=True):
        st.update(e.time_us, est, b)
        assert st.arm(force=True).accepted and st.takeoff(3.0).accepted
        out.append(st.update(e.time_us + 4000, est, b))
    assert np.any(out[0] > 0.0)
    assert np.array_equal(out[0], out[1])
    assert np.allclose(out[0], out[2], atol=1e-5)
    st = stacks[0]
    bad = Estimate(e.time_us, np.array([0.0, math.nan, 0.0]), e.velocity, e.attitude, e.body_rate)
    assert np.all(st.update(e.time_us + 8000, bad, b) == 0.0)
    with pytest.raises(ValueError):
        st.update(e.time_us + 12000, Estimate(e.time_us, np.zeros(4), e.velocity, e.attitude, e.body_rate), b)


def test_arming_refused_with_reason_when_the_estimate_is_invalid() -> None:
    f = Flight()
    e = f.estimate
    bad = type(e)(e.time_us, e.position, e.velocity, e.attitude, e.body_rate, valid=False, landed=True)
    f.stack.update(f.world.time_us, bad, f._battery())
    out = f.stack.arm()
    assert out.result == Result.DENIED and "position estimate" in out.reason
    assert any("position estimate" in r for r in f.stack.prearm_failures())
    assert not f.stack.armed
    nan = type(e)(e.time_us, e.position * np.nan, e.velocity, e.attitude, e.body_rate, valid=True, landed=True)
    assert np.all(f.stack.update(f.world.time_us, nan, f._battery()) == 0.0)
    assert not f.stack.arm().accepted
    assert f.stack.arm(force=True).accepted  # force skips the checks
    assert np.all(np.isfinite(f.stack.update(f.world.time_us, nan, f._battery())))


def test_arming_refused_on_critical_battery_and_takeoff_refused_disarmed() -> None:
    f = Flight()
    f.settle()
    out = f.stack.takeoff(5.0)
    assert out.result == Result.DENIED and "not armed" in out.reason
    f.battery = Battery(10.0, 1.0, 0.03)
    f.step()
    assert "battery" in f.stack.arm().reason
    f.battery = None
    f.step()
    assert f.stack.arm().accepted
    assert np.all(f.outputs == 0.0)  # armed, no takeoff: idle on the ground
    assert f.stack.landed_state == LandedState.ON_GROUND


def test_auto_disarm_without_takeoff() -> None:
    f = Flight(params={"COM_DISARM_PRFLT": 2.0})
    f.settle()
    assert f.stack.arm().accepted
    assert f.run(3.0, lambda: not f.stack.armed)
    assert 1.9 < f.t - 0.0 < 3.5
    assert f.kinds("disarmed")


def test_takeoff_altitude_parameter_takes_effect() -> None:
    f = Flight()
    assert f.stack.parameters.set("MIS_TAKEOFF_ALT", 4.0).accepted
    f.takeoff(None)
    f.run(3.0)
    assert abs(-f.position[2] - 4.0) < 0.3
    assert f.stack.landed_state == LandedState.IN_AIR


def test_parameters_table() -> None:
    f = Flight()
    params = f.stack.parameters
    names = params.names()
    assert len(names) == len(params) == len(set(names))
    assert all(len(n) <= 16 for n in names)
    for name in ("MC_ROLLRATE_P", "MPC_XY_CRUISE", "NAV_DLL_ACT", "MPC_THR_HOVER", "BAT_CRIT_THR"):
        assert params.index_of(name) >= 0
        assert params.by_index(params.index_of(name)).name == name  # type: ignore[union-attr]
    assert params.get("NAV_DLL_ACT").kind == "int32"  # type: ignore[union-attr]
    assert params.index_of("NO_SUCH_PARAM") == -1 and params.get("NO_SUCH_PARAM") is None
    assert params.by_index(len(params)) is None
    for bad in (math.nan, math.inf, -math.inf):
        out = params.set("MPC_XY_P", bad)
        assert out.result == Result.DENIED and "finite" in out.reason
    assert not params.set("MPC_XY_P", 100.0).accepted  # out of range
    assert not params.set("NAV_DLL_ACT", 1.5).accepted  # int32 must be whole
    assert not params.set("NO_SUCH_PARAM", 1.0).accepted
    assert params.get("MPC_XY_P").value == pytest.approx(0.95)  # type: ignore[union-attr]
    assert 0.6 < params.get("MPC_THR_HOVER").value < 0.8  # type: ignore[union-attr]  # iris hovers at 0.707


def test_cruise_speed_parameter_changes_mission_speed() -> None:
    speeds = []
    for cruise in (2.0, 6.0):
        f = Flight(params={"MPC_XY_CRUISE": cruise})
        f.takeoff(5.0)
        item = MissionItem(seq=0, frame=1, command=16, x=60.0, y=0.0, z=-5.0)
        assert f.stack.upload_mission([item]).accepted and f.stack.start_mission().accepted
        f.run(6.0)
        v = np.diff(f.track(f.t - 1.0)[:, 0]) / 0.004
        speeds.append(float(np.mean(v)))
    assert speeds[0] == pytest.approx(2.0, abs=0.15)
    assert speeds[1] == pytest.approx(6.0, abs=0.3)


# --- offboard --------------------------------------------------------------------------------


def test_offboard_refused_without_setpoints() -> None:
    f = Flight()
    f.takeoff(5.0)
    out = f.stack.set_mode(Mode.OFFBOARD)
    assert out.result == Result.DENIED and "setpoint" in out.reason
    assert f.stack.mode == Mode.HOLD
    # a setpoint that stopped long ago does not count as streaming
    f.stack.set_offboard_setpoint(Setpoint(position=np.array([0.0, 0.0, -5.0])), f.world.time_us)
    f.run(2.0)
    assert not f.stack.set_mode(Mode.OFFBOARD).accepted


def test_offboard_position_velocity_and_setpoint_loss() -> None:
    f = Flight()
    f.takeoff(5.0)
    target = Setpoint(position=np.array([4.0, -3.0, -7.0]), yaw=1.0)
    f.stack.set_offboard_setpoint(target, f.world.time_us)
    assert f.stack.set_mode(Mode.OFFBOARD).accepted
    f.on_step = lambda fl: fl.stack.set_offboard_setpoint(target, fl.world.time_us)
    f.run(8.0)
    assert np.linalg.norm(f.position - target.position) < 0.15  # type: ignore[operator]
    q = f.world.last_truth.attitude[0]
    yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    assert yaw == pytest.approx(1.0, abs=0.05)
    velocity = Setpoint(velocity=np.array([1.0, 0.5, -0.2]))
    f.on_step = lambda fl: fl.stack.set_offboard_setpoint(velocity, fl.world.time_us)
    f.run(4.0)
    assert np.linalg.norm(f.world.last_truth.velocity[0] - velocity.velocity) < 0.1  # type: ignore[operator]
    # NaN anywhere in a setpoint is refused and the last good one stays in force
    bad = Setpoint(velocity=np.array([np.nan, 0.0, 0.0]))
    assert f.stack.set_offboard_setpoint(bad, f.world.time_us).result == Result.DENIED
    assert f.stack.set_offboard_setpoint(Setpoint(yaw=math.inf), f.world.time_us).result == Result.DENIED
    # the stream stops: HOLD after COM_OF_LOSS_T with an event
    f.on_step = None
    stop = f.t
    assert f.run(3.0, lambda: f.stack.mode == Mode.HOLD)
    assert 0.9 < f.t - stop < 1.3
    assert "Offboard" in f.texts()
    here = f.position
    f.run(3.0)
    assert np.linalg.norm(f.position - here) < 1.0  # braked and holding


def test_goto_and_nan_refused() -> None:
    f = Flight()
    f.takeoff(5.0)
    assert f.stack.goto(np.array([np.nan, 0.0, -5.0])).result == Result.DENIED
    assert f.stack.goto(np.array([1.0, 0.0, -5.0]), yaw=math.nan).result == Result.DENIED
    assert f.stack.goto(np.array([1.0, 0.0]), yaw=0.0).result == Result.DENIED
    assert f.stack.goto(np.array([6.0, 2.0, -6.0]), speed=2.0).accepted
    assert f.stack.mode == Mode.HOLD
    f.run(8.0)
    assert np.linalg.norm(f.position - [6.0, 2.0, -6.0]) < 0.15


# --- failsafes -------------------------------------------------------------------------------


def _wait_for_rtl(f: Flight, seconds: float) -> bool:
    return f.run(seconds, lambda: f.stack.mode == Mode.RTL)


def test_gcs_link_loss_triggers_rtl() -> None:
    f = Flight(params={"COM_DL_LOSS_T": 2.0, "RTL_RETURN_ALT": 5.0})
    f.stack.gcs_heartbeat(f.world.time_us)
    f.on_step = lambda fl: fl.stack.gcs_heartbeat(fl.world.time_us)
    f.takeoff(5.0)
    assert f.stack.goto(np.array([8.0, 0.0, -5.0])).accepted
    f.run(2.0)
    f.on_step = None  # the ground station falls silent
    silent = f.t
    assert _wait_for_rtl(f, 4.0)
    assert 1.9 < f.t - silent < 2.2
    assert "ground station lost" in f.texts()
    assert f.run(40.0, lambda: not f.stack.armed), f.texts()
    assert math.hypot(*f.position[:2]) < 1.0


def test_no_link_failsafe_before_a_gcs_was_heard() -> None:
    f = Flight(params={"COM_DL_LOSS_T": 1.0})
    f.takeoff(3.0)
    f.run(2.0)
    assert f.stack.mode == Mode.HOLD


def test_low_battery_warns_then_returns_then_lands() -> None:
    f = Flight(params={"RTL_RETURN_ALT": 5.0})
    f.takeoff(5.0)
    f.stack.goto(np.array([5.0, 0.0, -5.0]))
    f.battery = Battery(11.0, 10.0, 0.12)
    f.run(0.1)
    assert f.stack.mode == Mode.HOLD and "Low battery" in f.texts()
    f.battery = Battery(10.5, 10.0, 0.06)
    assert _wait_for_rtl(f, 0.1)
    assert any(e.severity <= 2 and "Critical battery" in e.text for e in f.events)
    f.run(1.0)
    f.battery = Battery(10.0, 10.0, 0.04)
    assert f.run(0.1, lambda: f.stack.mode == Mode.LAND)
    assert f.run(30.0, lambda: not f.stack.armed)


# --- the filter estimator ------------------------------------------------------------------


def test_filter_estimator_flies_iris() -> None:
    f = Flight("iris", estimator="filter")
    f.settle(2.0)
    assert f.estimate.valid
    f.takeoff(10.0)
    start = f.t
    f.run(6.0)
    altitude = -f.track(start + 2.0)[:, 2]
    assert abs(altitude.mean() - 10.0) < 1.0
    assert altitude.std() < 0.3
    assert np.abs(f.track(0.0)[:, :2]).max() < 1.5
    assert -f.track(0.0)[:, 2].max() < 11.5


def test_estimator_kinds() -> None:
    w = World("iris")
    assert make_estimator("truth", w).update(w).valid
    with pytest.raises(ValueError, match="kind"):
        make_estimator("magic", w)


def test_mission_from_the_ground_takeoff_jump_land() -> None:
    f = Flight(params={"COM_DISARM_LAND": 1.0})
    f.settle()
    items = [
        MissionItem(seq=0, frame=3, command=22, z=4.0),  # NAV_TAKEOFF at 4 m, here
        MissionItem(seq=1, frame=1, command=16, x=6.0, y=0.0, z=-4.0),
        MissionItem(seq=2, frame=1, command=19, x=6.0, y=4.0, z=-5.0, param1=0.5),  # loiter 0.5 s
        MissionItem(seq=3, frame=2, command=177, param1=1.0, param2=1.0),  # DO_JUMP to 1, once
        MissionItem(seq=4, frame=1, command=21, x=2.0, y=2.0, z=0.0),  # NAV_LAND there
    ]
    assert not f.stack.start_mission().accepted  # nothing uploaded yet
    assert f.stack.upload_mission(items).accepted
    assert f.stack.mission_state == MissionState.NOT_STARTED
    assert f.stack.set_mode(Mode.MISSION).accepted
    assert f.stack.arm().accepted  # arming in mission mode starts it
    assert f.run(2.0, lambda: f.stack.landed_state == LandedState.TAKEOFF)
    assert f.run(60.0, lambda: not f.stack.armed), f.texts()
    seqs = [e.seq for e in f.kinds("mission_item_reached")]
    assert seqs == [0, 1, 2, 3, 1, 2, 3, 4]
    assert f.stack.mission_state == MissionState.COMPLETE
    assert math.hypot(f.position[0] - 2.0, f.position[1] - 2.0) < 0.5
    assert {LandedState.TAKEOFF, LandedState.IN_AIR, LandedState.LANDING, LandedState.ON_GROUND} <= f.landed_states
    assert f.world.sim.state.landed[0]


def test_mission_ending_in_rtl_and_bad_uploads() -> None:
    f = Flight(params={"RTL_RETURN_ALT": 6.0})
    bad = [MissionItem(seq=0, frame=1, command=16, x=math.nan, y=0.0, z=-5.0)]
    assert f.stack.upload_mission(bad).result == Result.DENIED
    assert f.stack.upload_mission([MissionItem(seq=0, frame=1, command=31)]).result == Result.DENIED  # unknown NAV
    assert f.stack.upload_mission([MissionItem(seq=3, frame=1, command=16)]).result == Result.DENIED  # seq gap
    f.takeoff(5.0)
    items = [
        MissionItem(seq=0, frame=1, command=16, x=8.0, y=-3.0, z=-6.0),
        MissionItem(seq=1, frame=2, command=2000),  # a camera item: accepted, skipped
        MissionItem(seq=2, frame=2, command=20),
    ]
    assert f.stack.upload_mission(items).accepted and f.stack.start_mission().accepted
    assert f.run(15.0, lambda: f.stack.mode == Mode.RTL), f.texts()
    assert f.stack.mission_state == MissionState.COMPLETE
    assert f.run(40.0, lambda: not f.stack.armed), f.texts()
    assert math.hypot(*f.position[:2]) < 1.0


# --- missions as PX4 flies them ----------------------------------------------------------------


def _box(f: Flight, hold: float = 0.0, yaw_deg: float = math.nan) -> list[MissionItem]:
    """Out 12 m north, then 12 m east: a 90° corner at (12, 0)."""
    return [
        MissionItem(seq=0, frame=1, command=16, x=12.0, y=0.0, z=-5.0, param1=hold, param4=yaw_deg),
        MissionItem(seq=1, frame=1, command=16, x=12.0, y=12.0, z=-5.0, param4=yaw_deg),
    ]


def _speed_near(f: Flight, point: tuple[float, float], radius: float) -> float:
    """The lowest ground speed while within `radius` of `point` (the vehicle's truth)."""
    p = np.array(f.positions)
    v = np.diff(p, axis=0) / 0.004
    near = np.hypot(p[1:, 0] - point[0], p[1:, 1] - point[1]) < radius
    return float(np.hypot(v[near, 0], v[near, 1]).min())


def test_mission_cuts_a_corner_it_flies_through_and_stops_where_it_holds() -> None:
    """A waypoint with no hold time and a waypoint after it is flown through: the vehicle arrives
    at PX4's turn speed √(MPC_ACC_HOR · NAV_ACC_RAD · tan 45°) ≈ 2.4 m/s and turns inside the
    acceptance radius; with a hold time (3 s) it stops there."""
    through = Flight()
    through.takeoff(5.0)
    assert through.stack.upload_mission(_box(through)).accepted and through.stack.start_mission().accepted
    assert through.run(30.0, lambda: through.stack.mission_state == MissionState.COMPLETE), through.texts()
    stopping = Flight()
    stopping.takeoff(5.0)
    assert stopping.stack.upload_mission(_box(stopping, hold=3.0)).accepted and stopping.stack.start_mission().accepted
    assert stopping.run(30.0, lambda: stopping.stack.mission_state == MissionState.COMPLETE), stopping.texts()
    assert _speed_near(through, (12.0, 0.0), 2.0) > 1.0
    assert _speed_near(stopping, (12.0, 0.0), 2.0) < 0.3
    assert through.t < stopping.t - 1.0  # and it is there sooner
    corner = np.array(through.positions)
    assert np.hypot(corner[:, 0] - 12.0, corner[:, 1]).min() < 2.0  # it did pass by the corner


@pytest.mark.parametrize(("mode", "expected_deg"), [(0, 30.0), (1, 90.0), (3, 90.0 + 180.0 - 45.0)])
def test_mission_heading_follows_mis_yawmode(mode: int, expected_deg: float) -> None:
    """MIS_YAWMODE (PX4 Mission::heading_sp_update): 0 the waypoint's own yaw (param4), 1 the nose
    towards the waypoint (east of the first one: 90°), 3 the tail towards home (at (12, 12):
    home bears 225°, so the nose 45°)."""
    f = Flight(params={"MIS_YAWMODE": float(mode)})
    f.takeoff(5.0)
    items = [MissionItem(seq=0, frame=1, command=16, x=0.0, y=12.0, z=-5.0, param4=30.0),
             MissionItem(seq=1, frame=1, command=16, x=12.0, y=12.0, z=-5.0, param4=30.0)]  # fmt: skip
    assert f.stack.upload_mission(items).accepted and f.stack.start_mission().accepted
    f.run(2.5)  # on the first leg, far from the waypoint
    yaw = math.degrees(float(f.stack.setpoint().yaw or 0.0))
    if mode == 3:
        expected_deg = math.degrees(math.atan2(-f.position[1], -f.position[0])) + 180.0
    assert abs((yaw - expected_deg + 180.0) % 360.0 - 180.0) < 3.0, (yaw, expected_deg)


def test_mission_do_set_home_moves_home_and_rtl_returns_there() -> None:
    """A DO_SET_HOME item (param1 1: here) in a mission sets home where the vehicle is; the RTL
    that ends the mission lands there, not at the takeoff point."""
    f = Flight(params={"RTL_RETURN_ALT": 6.0})
    f.takeoff(5.0)
    items = [
        MissionItem(seq=0, frame=1, command=16, x=10.0, y=-4.0, z=-5.0, param1=1.0),
        MissionItem(seq=1, frame=2, command=179, param1=1.0),  # DO_SET_HOME: here
        MissionItem(seq=2, frame=1, command=16, x=0.0, y=0.0, z=-5.0),
        MissionItem(seq=3, frame=2, command=20),  # RTL
    ]
    assert f.stack.upload_mission(items).accepted and f.stack.start_mission().accepted
    assert f.run(60.0, lambda: not f.stack.armed), f.texts()
    assert "Home position set" in f.texts()
    assert math.hypot(f.stack.home[0] - 10.0, f.stack.home[1] + 4.0) < 1.0
    assert math.hypot(f.position[0] - 10.0, f.position[1] + 4.0) < 1.0


# --- sticks (MANUAL_CONTROL) --------------------------------------------------------------------


def _sticks_for(f: Flight, sticks: Sticks, seconds: float) -> None:
    """MANUAL_CONTROL at 50 Hz for `seconds` of sim time (as a ground station streams it)."""
    end = f.world.time_us + round(seconds * 1e6)
    while f.world.time_us < end:
        assert f.stack.manual_control(sticks, f.world.time_us).accepted
        f.run(0.02)


def test_arm_gesture_arms_and_disarms_in_a_manual_mode_only() -> None:
    """PX4 ManualControl: throttle low + yaw right held COM_RC_ARM_HYST (1 s) arms in a manual mode,
    yaw left disarms on the ground; outside a manual mode the gesture is refused."""
    f = Flight()
    f.settle()
    low_right, low_left, centre = Sticks(z=0.0, r=1.0), Sticks(z=0.0, r=-1.0), Sticks(z=0.0)
    assert f.stack.set_mode(Mode.HOLD).accepted
    _sticks_for(f, low_right, 1.2)
    assert not f.stack.armed and "switch to a manual mode" in f.texts()
    assert f.stack.set_mode(Mode.POSITION).accepted
    _sticks_for(f, centre, 0.2)
    _sticks_for(f, low_right, 0.5)
    assert not f.stack.armed  # not held long enough yet
    _sticks_for(f, low_right, 0.7)
    assert f.stack.armed
    _sticks_for(f, centre, 0.5)
    _sticks_for(f, low_left, 1.2)
    assert not f.stack.armed


def test_stabilized_and_acro_fly_the_sticks_and_losing_them_returns() -> None:
    """Stabilized: roll stick ½ → roll ½ · MPC_MAN_TILT_MAX; Acro: yaw stick → a yaw rate; the sticks
    stop → after COM_RC_LOSS_T "Manual control lost" and NAV_RCL_ACT 2 (RTL)."""
    f = Flight(params={"RTL_RETURN_ALT": 8.0})
    f.takeoff(8.0)
    hover = f.stack.parameters["MPC_THR_HOVER"]
    _sticks_for(f, Sticks(z=0.5), 0.2)
    assert f.stack.set_mode(Mode.STABILIZED).accepted
    _sticks_for(f, Sticks(y=0.5, z=0.5), 1.0)
    roll = math.degrees(to_euler(*(float(c) for c in f.estimate.attitude))[0])
    assert roll == pytest.approx(0.5 * f.stack.parameters["MPC_MAN_TILT_MAX"], abs=1.5)
    _sticks_for(f, Sticks(z=0.5), 1.0)  # level again, thrust at mid stick = MPC_THR_HOVER
    assert f.stack.rows.setpoint[0, cascade.S_THRUST] == pytest.approx(hover)
    assert f.stack.set_mode(Mode.ACRO).accepted
    _sticks_for(f, Sticks(r=0.5, z=hover), 1.0)
    rate = float(f.world.state.body_rate[0, 2])
    expected = f.stack.rows.setpoint[0, cascade.S_BODY_RATE + 2]
    assert expected > 0.3 and rate == pytest.approx(expected, rel=0.15)
    assert f.stack.set_mode(Mode.POSITION).accepted
    _sticks_for(f, Sticks(z=0.5), 2.0)
    f.run(1.0)  # no more sticks
    assert "Manual control lost" in f.texts()
    assert f.stack.mode == Mode.RTL
    assert not f.stack.set_mode(Mode.STABILIZED).accepted  # no manual mode without stick input
