"""Motor failure: detection from ESC speed telemetry (PX4 FailureDetector) and re-allocation on the
rotors left (PX4 ControlAllocator, CA_FAILURE_MODE = 1); `sitl.control.failure`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from paths import SCENARIOS

from sitl.control import FlightStack
from sitl.control.allocation import allocate, rotor_thrust_range
from sitl.control.failure import MotorFailureDetector, command_speed, reallocate
from sitl.control.interface import Severity
from sitl.control.parameters import SPECS, ParameterTable
from sitl.scenario import Scenario, load
from sitl.vehicle import load_vehicle

VEHICLES = ("iris", "x500", "crazyflie", "hexa_x")


def _dead_motor(rotor: int = 0, *, stop_esc: bool = True, at: float = 12.0) -> list[dict[str, Any]]:
    """A dead motor: no thrust; with `stop_esc` its ESC stops driving it too (what telemetry sees)."""
    events: list[dict[str, Any]] = [{"at": at, "fault": "motor", "rotor": rotor, "efficiency": 0.0}]
    if stop_esc:
        events.append({"at": at, "fault": "actuator", "channel": rotor, "value": 0.0})
    return events


def _failure_flight(vehicle: str, faults: list[dict[str, Any]], params: dict[str, float] | None = None,
                    duration: float = 32.0) -> tuple[Any, Any]:
    """Hover at 10 m, the faults at 12 s, land at 14 s; (finished result, run) for its stack and log."""
    s = Scenario(dict(
        name=f"{vehicle}_motor_failure",
        vehicle=vehicle,
        duration=duration,
        params=params or {},
        events=[
            {"at": 1.0, "command": "arm"},
            {"at": 1.5, "command": "takeoff", "altitude": 10.0},
            *faults,
            {"at": 14.0, "command": "land"},
        ],
    ))
    run = s.start(seed=0)
    run.run_until(duration)
    return run.finish(), run


def _stack_texts(run: Any) -> list[tuple[float, str]]:
    return [(e.time_s, e.text) for e in run.log if e.kind == "stack"]


# --- the hexacopter survives -----------------------------------------------------------------


def test_hexa_dead_motor_detected_reallocated_and_lands_near_home() -> None:
    result, run = _failure_flight("hexa_x", _dead_motor(0))
    texts = _stack_texts(run)
    detected = [t for t, text in texts if text == "Motor 1 failure detected, reallocating"]
    assert len(detected) == 1
    # the rotor falls under half its expected speed within ~2 τ_down, then FD_ACT_MOT_TOUT = 100 ms
    assert 12.1 < detected[0] < 12.2
    assert ("Allocation on motors 2,3,4,5,6, yaw uncontrolled") in [text for _, text in texts]
    stack = run.stack
    assert stack.failed_motors == (0,)
    r = stack.reallocation
    assert r is not None and r.controllable and not r.yaw and r.removed == (0,)
    m = result.metrics
    assert m["max_tilt_deg"] < 35.0  # ≈ 30° in the 0.2 s transient
    assert m["touchdown_speed_mps"] < 1.0  # lands at MPC_LAND_SPEED (0.7 m/s)
    assert m["touchdown_home_distance_m"] < 1.0  # within 5 m asked; ≈ 0.1 m
    assert math.isfinite(m["disarm_time_s"])


def test_hexa_reallocation_levels_quickly_and_holds_altitude() -> None:
    s = load(SCENARIOS / "motor_failure_hexa.toml")
    run = s.start(seed=0)
    run.run_until(12.5)
    q = run.world.state.attitude[0]
    tilt = math.degrees(math.acos(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)))
    assert tilt < 15.0  # ~0.4 s after the failure it is level again
    run.run_until(13.9)
    assert -run.world.state.position[0, 2] == pytest.approx(10.0, abs=0.5)
    assert abs(run.world.state.body_rate[0, 2]) > 1.0  # and spins: yaw is not allocated any more


def test_ca_failure_mode_0_detects_but_does_not_reallocate() -> None:
    result, run = _failure_flight("hexa_x", _dead_motor(0), params={"CA_FAILURE_MODE": 0.0}, duration=20.0)
    texts = [text for _, text in _stack_texts(run)]
    assert "Motor 1 failure detected" in texts
    assert not any("reallocating" in t for t in texts)
    assert run.stack.reallocation is None
    assert result.metrics["max_tilt_deg"] > 60.0  # the full B⁺: it rolls over, as before this change


def test_fd_act_en_0_no_detection() -> None:
    result, run = _failure_flight("hexa_x", _dead_motor(0), params={"FD_ACT_EN": 0.0}, duration=16.0)
    assert not any("failure" in text for _, text in _stack_texts(run))
    assert run.stack.failed_motors == ()
    assert result.metrics["max_tilt_deg"] > 60.0


def test_prop_loss_is_invisible_to_speed_telemetry() -> None:
    """Efficiency 0 alone (a lost propeller): the rotor keeps its commanded speed, so ESC speed
    telemetry shows nothing; PX4 sees it in the ESC current, which the simulator does not report.
    Honest limitation: undetected, the hexa rolls over and crashes as before."""
    result, run = _failure_flight("hexa_x", _dead_motor(0, stop_esc=False), duration=20.0)
    assert run.stack.failed_motors == ()
    assert not any("failure" in text for _, text in _stack_texts(run))
    assert result.metrics["max_tilt_deg"] > 60.0
    assert result.metrics["touchdown_speed_mps"] > 3.0


# --- a quadrotor does not ----------------------------------------------------------------------


def test_quad_dead_motor_is_detected_but_not_controllable() -> None:
    """An iris losing motor 1: roll/pitch balance needs the opposite rotor at zero thrust, which
    leaves two rotors on one diagonal — no allocation holds attitude (PX4 cannot either, short of
    spinning-quad modes). The stack says so and flies best effort; the vehicle flips and falls."""
    result, run = _failure_flight("iris", _dead_motor(0), duration=20.0)
    texts = _stack_texts(run)
    assert [text for _, text in texts if "Motor 1" in text] == ["Motor 1 failure: 3 rotors cannot hold attitude"]
    r = run.stack.reallocation
    assert r is not None and not r.controllable
    assert result.metrics["max_tilt_deg"] > 60.0
    assert result.metrics["touchdown_speed_mps"] > 3.0


# --- no false positives ----------------------------------------------------------------------


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_no_false_positive_in_healthy_flight(vehicle: str) -> None:
    """Take-off, hover in gusty turbulent wind, two fast repositions (12 m/s, hard braking), a
    climb and a land: the detector must stay quiet on every shipped vehicle."""
    s = Scenario(dict(
        name=f"{vehicle}_healthy",
        vehicle=vehicle,
        duration=40.0,
        wind={"speed": 5.0, "direction_deg": 250.0, "turbulence": "moderate"},
        events=[
            {"at": 1.0, "command": "arm"},
            {"at": 1.5, "command": "takeoff", "altitude": 8.0},
            {"at": 8.0, "environment": "gust", "velocity": [0.0, 5.0, -1.0], "length_s": 1.5},
            {"at": 10.0, "command": "goto", "position": [40.0, 0.0, -15.0], "speed": 12.0},
            {"at": 18.0, "command": "goto", "position": [0.0, 10.0, -4.0], "speed": 12.0},
            {"at": 26.0, "command": "land"},
        ],
    ))
    run = s.start(seed=3)
    run.run_until(40.0)
    result = run.finish()
    assert result.error is None, result.error
    assert run.stack.failed_motors == ()
    assert run.stack.reallocation is None
    assert not any("failure" in text.lower() for _, text in _stack_texts(run))
    assert math.isfinite(result.metrics["touchdown_speed_mps"])  # it really flew and landed
    assert result.metrics["max_speed_mps"] > 5.0  # and really flew fast


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_motor_speeds_none_or_healthy_changes_nothing(vehicle: str) -> None:
    """Keep behaviour: a stack fed healthy ESC telemetry commands bit for bit what one without it does."""
    from sitl.control import make_estimator
    from sitl.control.interface import Battery
    from sitl.world import World

    world = World(vehicle)
    home = world.environment.home
    a, b = FlightStack(world.vehicle, home), FlightStack(world.vehicle, home)
    est = make_estimator("truth", world, 0)
    e = est.update(world)
    battery = Battery(math.nan, math.nan, math.nan)
    for k in range(2500):  # 10 s: arm, take off to 5 m, hold
        t = world.time_us
        if k == 10:
            assert a.arm().accepted and b.arm().accepted
        if k == 20:
            assert a.takeoff(5.0).accepted and b.takeoff(5.0).accepted
        ua = a.update(t, e, battery, motor_speeds=world.state.rotor_speed[0])
        ub = b.update(t, e, battery)
        np.testing.assert_array_equal(ua, ub)
        world.step(actuators=ua)
        e = est.update(world)
    assert -world.state.position[0, 2] == pytest.approx(5.0, abs=0.3)
    assert a.failed_motors == ()


# --- the pieces ----------------------------------------------------------------------------------


def test_detector_follows_command_steps_and_flags_a_stuck_rotor() -> None:
    v = load_vehicle("hexa_x")
    det = MotorFailureDetector(v)
    dt, n = 0.004, v.rotor_count
    speeds = np.zeros(n)
    det.sync(speeds)
    kw: dict[str, float] = dict(throttle_min=0.2, speed_ratio=0.5, timeout_s=0.1)
    t = 0
    # healthy: commands stepping 0 → 1 → 0.3 → 0.9, the true first-order rotor (τ_up / τ_down)
    for k in range(1000):
        u = np.full(n, [0.0, 1.0, 0.3, 0.9][k // 250])
        ref = command_speed(v, u)
        tau = np.where(ref > speeds, v.rotor.time_constant_up, v.rotor.time_constant_down)
        speeds = speeds + (1.0 - np.exp(-dt / tau)) * (ref - speeds)
        t += 4000
        assert det.update(t, dt, u, speeds, **kw) == []
    # rotor 2 stops (stays at idle), the rest follow
    u = np.full(n, 0.5)
    flagged_at = None
    for _ in range(100):
        speeds = command_speed(v, u).copy()
        speeds[2] = 100.0
        t += 4000
        new = det.update(t, dt, u, speeds, **kw)
        if new:
            assert new == [2] and flagged_at is None
            flagged_at = t
    assert flagged_at is not None and det.failed.tolist() == [False, False, True, False, False, False]
    # below FD_ACT_MOT_THR nothing is checked
    det.reset()
    det.sync(speeds)
    for _ in range(100):
        t += 4000
        assert det.update(t, dt, np.full(n, 0.1), np.zeros(n), **kw) == []


@pytest.mark.parametrize("rotor", range(6))
def test_hexa_reallocation_without_any_rotor(rotor: int) -> None:
    v = load_vehicle("hexa_x")
    r = reallocate(v, [rotor])
    assert r.controllable and not r.yaw
    assert r.removed == (rotor,) and len(r.used) == 5
    assert np.all(r.allocation[rotor] == 0.0)
    assert r.hover_share < 0.5
    # B (without the failed column) · B⁺ reproduces thrust, roll and pitch
    B = v.effectiveness()
    np.testing.assert_allclose((B @ r.allocation)[2:5, 2:5], np.eye(3), atol=1e-9)


@pytest.mark.parametrize("vehicle", ("iris", "x500", "crazyflie"))
def test_quad_reallocation_is_not_controllable(vehicle: str) -> None:
    v = load_vehicle(vehicle)
    for rotor in range(4):
        r = reallocate(v, [rotor])
        assert not r.controllable
        assert np.all(r.allocation[rotor] == 0.0)


def test_allocate_leaves_a_removed_rotor_at_zero() -> None:
    v = load_vehicle("hexa_x")
    r = reallocate(v, [0])
    t_min, t_max = rotor_thrust_range(v)
    out = np.empty(6)
    allocate(22.0, 0.2, -0.1, 0.0, r.allocation, t_min, t_max, out)
    assert out[0] == 0.0 and np.all(out[1:] > t_min)
    wrench = v.effectiveness() @ out
    np.testing.assert_allclose(wrench[2:5], [-22.0, 0.2, -0.1], atol=1e-9)


def test_parameters_appended_at_the_end() -> None:
    names = [s.name for s in SPECS]
    first = names.index("BAT_EMERGEN_THR") + 1  # every earlier parameter keeps its index
    assert names[first : first + 5] == [
        "FD_ACT_EN", "FD_ACT_MOT_THR", "FD_ACT_MOT_TOUT", "FD_ACT_MOT_SPD", "CA_FAILURE_MODE"
    ]  # fmt: skip
    assert names[first + 5 : first + 8] == ["EKF2_HGT_REF", "EKF2_BARO_NOISE", "EKF2_GPS_P_NOISE"]  # appended later
    assert names[first + 8] == "MPC_MAN_TILT_MAX"  # and then the manual-control block (issue 15)
    table = ParameterTable()
    assert table.index_of("BAT_EMERGEN_THR") == first - 1 == 58
    assert table["CA_FAILURE_MODE"] == 1.0 and table["FD_ACT_MOT_TOUT"] == 100.0
    assert not table.set("CA_FAILURE_MODE", 2.0).accepted


def test_failure_event_is_critical_and_rearming_restores_the_allocation() -> None:
    """Driven by hand: the stack's own Events (the link turns them into STATUSTEXT), severity
    CRITICAL; a new flight (arming) starts with the vehicle's own B⁺ and a fresh detector."""
    from sitl.control import make_estimator
    from sitl.control.interface import Battery
    from sitl.model import params as P
    from sitl.world import World

    world = World("hexa_x")
    stack = FlightStack(world.vehicle, world.environment.home)
    est = make_estimator("truth", world, 0)
    e = est.update(world)
    battery = Battery(math.nan, math.nan, math.nan)
    events = []
    for k in range(2000):  # 8 s
        t = world.time_us
        if k == 10:
            assert stack.arm().accepted and stack.takeoff(5.0).accepted
        if k == 1500:
            world.sim.params.rotors[:, 3, P.EFFICIENCY] = 0.0
        u = stack.update(t, e, battery, motor_speeds=world.state.rotor_speed[0])
        if k >= 1500:
            u = u.copy()
            u[3] = 0.0  # its ESC stopped
        world.step(actuators=u)
        e = est.update(world)
        events += stack.drain_events()
    failures = [ev for ev in events if "failure" in ev.text]
    expected = [("Motor 4 failure detected, reallocating", Severity.CRITICAL)]
    assert [(ev.text, ev.severity) for ev in failures] == expected
    assert 6.1 < failures[0].time_us * 1e-6 < 6.2
    assert stack.failed_motors == (3,)
    assert -world.state.position[0, 2] == pytest.approx(5.0, abs=1.0)
    q = world.state.attitude[0]
    assert math.degrees(math.acos(1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2))) < 10.0
    assert stack.disarm(force=True).accepted
    assert stack.reallocation is not None  # kept until the next flight
    assert stack.arm(force=True).accepted
    assert stack.reallocation is None and stack.failed_motors == ()
