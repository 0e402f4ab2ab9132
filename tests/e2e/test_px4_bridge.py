"""The PX4 SITL bridge (`sitl.link`) against a PX4-contract test double (tests/support/px4_double.py).

Each test runs a `Fleet` on a free block of PX4 simulator ports (4560 + instance) and one
`Px4Double` per vehicle playing PX4's side of `SimulatorMavlink.cpp`. Unpaced (`speed=None`)
unless pacing is what is tested.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import math
import statistics
import time
from collections.abc import Callable, Iterator
from types import SimpleNamespace

import numpy as np
import pytest
from ports import free_px4_instance
from px4_double import (
    BARO,
    DIFF_PRESS,
    DT_US,
    MAG,
    PX4_HOME,
    ContractError,
    Px4Double,
    actuator_controls,
    frame,
    ned_offset_m,
)
from px4_rig import Rig, last_truth_alt
from pymavlink.dialects.v20 import common as mavlink
from waits import wait_for

import sitl
from sitl.link.fleet import PX4_SIMULATOR_PORT, Fleet
from sitl.link.lockstep import LockstepConfig

HOME_ALT_MM = PX4_HOME[2] * 1000.0
CLIMB = 0.85  # iris hovers at ≈ 0.71 (806 rad/s); 0.85 climbs


# --- infrastructure ----------------------------------------------------------------------------
@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


@contextlib.contextmanager
def frozen(double: Px4Double) -> Iterator[None]:
    """Hold lockstep (the double stops answering) so the test can read the world consistently."""
    double.pause()
    n = len(double.sensors)
    time.sleep(0.05)
    assert len(double.sensors) <= n + 1, "the simulator kept stepping without a reply"
    try:
        yield
    finally:
        double.resume()


def climb(t: int, sensor: object) -> list[float]:
    return [CLIMB] * 4


# --- the double's own checks can fail ------------------------------------------------------------
def _fake_sensor(t: int, fields: int, acc: float = -9.80665) -> SimpleNamespace:
    msg = mavlink.MAVLink_hil_sensor_message(
        t, 0.01 * t % 0.1, 0.0, acc, 0.001, 0.0, 0.0, 0.2, 0.0, 0.43, 955.0, 0.0, 488.0, 15.0, fields, 0
    )
    return SimpleNamespace(msg=msg, wall=t * 1e-6, name="HIL_SENSOR")


def test_double_checks_catch_contract_violations() -> None:
    d = Px4Double(1)
    good = [_fake_sensor(4000 * (k + 1), 0x3F | (MAG if k % 2 else 0) | (BARO if k % 5 == 0 else 0)) for k in range(30)]
    d.check_field_groups(good)
    d.check_timestamps(sensors=good)
    with pytest.raises(ContractError, match="step 8000"):
        d.check_timestamps(sensors=[good[0], good[2]])
    with pytest.raises(ContractError, match="baro group partial"):
        d.check_field_groups([_fake_sensor(4000, 0x3F | 0x200)])  # abs_pressure alone: PX4 drops it
    with pytest.raises(ContractError, match="bit-identical"):
        d.check_imu_varies([_fake_sensor(4000, 0x3F), _fake_sensor(4000, 0x3F)])
    bad_mag = _fake_sensor(4000, 0x3F | MAG)
    bad_mag.msg.xmag, bad_mag.msg.zmag = 2e-5, 4.3e-5  # tesla instead of gauss
    with pytest.raises(ContractError, match="gauss"):
        d.check_sensor_units([bad_mag])
    bad_baro = _fake_sensor(4000, 0x3F | BARO)
    bad_baro.msg.abs_pressure = 95500.0  # Pa instead of hPa
    with pytest.raises(ContractError, match="not hPa"):
        d.check_sensor_units([bad_baro])
    assert d.speed_factor([good[0], good[-1]]) == pytest.approx(1.0)


# --- the contract ------------------------------------------------------------------------------------
def test_px4_contract_for_a_few_hundred_steps(rig: Rig) -> None:
    fleet = rig.fleet()
    d = rig.double(fleet)
    assert d.initialized.wait(5.0), "no HIL_SENSOR with id 0: PX4's boot would block forever"
    d.wait_sensors(400)
    sensors = d.sensors[:400]
    assert d.check_timestamps(sensors=sensors) == 400
    assert sensors[0].msg.time_usec % DT_US == 0
    counts = d.check_field_groups(sensors)
    assert counts["mag"] >= 0.2 * 400 and counts["baro"] >= 0.1 * 400, counts
    d.check_imu_varies(sensors)
    d.check_sensor_units(sensors, at_rest=True)
    d.check_sim_time()
    assert d.bad_frames == 0 and d.not_mavlink2 == 0
    assert {r.msg.get_srcSystem() for r in sensors} == {fleet.servers[0].config.system_id}

    gps = d.check_gps()
    assert 5.0 <= Px4Double.rate_hz(gps) <= 10.5, Px4Double.rate_hz(gps)
    assert gps[0].msg.time_usec >= 0
    d.check_truth(at_rest=True)
    heartbeats = d.messages("HEARTBEAT")
    assert heartbeats, "the simulator sends HEARTBEAT"

    # every HIL_SENSOR answered once, in order, with PX4's fields
    wait_for(lambda: len(d.replies) >= 400, 30.0, "replies")
    replies = d.replies[:400]
    assert [r.time_usec for r in replies] == [s.msg.time_usec for s in sensors]
    assert all(r.mode == 1 and r.controls == [0.0] * 16 for r in replies)  # disarmed: zeros, mode 1
    stats = fleet.servers[0].stats
    assert stats.received["HEARTBEAT"] == 1 and stats.received["COMMAND_LONG"] == 1
    assert stats.stalls == 0 and stats.sessions == 1
    assert np.isfinite(fleet.worlds[0].sim.state.array).all()


def test_truth_at_the_interval_asked_for(rig: Rig) -> None:
    fleet = rig.fleet()
    d = rig.double(fleet, truth_interval_us=20_000)  # a multiple of the step: 50 Hz exactly
    d.wait_sensors(300)
    truth = d.messages("HIL_STATE_QUATERNION")
    assert Px4Double.rate_hz(truth[2:]) == pytest.approx(50.0, rel=0.02)


def test_no_truth_until_asked(rig: Rig) -> None:
    fleet = rig.fleet()
    d = rig.double(fleet, truth_interval_us=None)
    d.wait_sensors(200)
    assert d.messages("HIL_STATE_QUATERNION") == []


def test_truth_at_200_hz_as_px4_asks(rig: Rig) -> None:
    fleet = rig.fleet()
    d = rig.double(fleet)  # SET_MESSAGE_INTERVAL(115, 5000), as request_hil_state_quaternion()
    d.wait_sensors(500)
    truth = d.messages("HIL_STATE_QUATERNION")
    assert Px4Double.rate_hz(truth[2:]) == pytest.approx(200.0, rel=0.05)


def test_rangefinder_flow_and_airspeed_messages(rig: Rig) -> None:
    vehicle = sitl.load_vehicle(
        "iris",
        {"sensors.rangefinder.enabled": True, "sensors.optical_flow.enabled": True, "sensors.airspeed.enabled": True},
    )
    fleet = rig.fleet(vehicle=vehicle)
    d = rig.double(fleet)
    d.wait_sensors(300)
    counts = d.check_field_groups(d.sensors[:300])
    assert counts["diff_pressure"] > 0
    assert all(abs(s.msg.diff_pressure) < 1.0 for s in d.sensors if s.msg.fields_updated & DIFF_PRESS)  # hPa
    ranges = d.messages("DISTANCE_SENSOR")
    assert ranges, "a vehicle with a rangefinder sends DISTANCE_SENSOR"
    for r in ranges:
        m = r.msg
        assert m.orientation == mavlink.MAV_SENSOR_ROTATION_PITCH_270  # PX4: downward facing
        assert 0 < m.min_distance < m.max_distance <= 10_000  # cm
        assert 0 <= m.current_distance <= 50  # cm: on the ground
        assert m.time_boot_ms <= d.sensors[-1].msg.time_usec // 1000
    flows = d.messages("HIL_OPTICAL_FLOW")
    assert flows, "a vehicle with optical flow sends HIL_OPTICAL_FLOW"
    for r in flows:
        m = r.msg
        assert m.integration_time_us > 0
        assert all(math.isfinite(v) for v in (m.integrated_x, m.integrated_y, m.integrated_xgyro))
        assert abs(m.integrated_xgyro) < 0.05  # rad over the interval, at rest
    d.check_sim_time()


# --- flight: arming, motors, spin-down ----------------------------------------------------------------
def test_armed_double_takes_off_and_disarm_spins_motors_down(rig: Rig) -> None:
    fleet = rig.fleet()
    world = fleet.worlds[0]
    d = rig.double(fleet, armed_after_us=200_000, motor_command=climb)
    wait_for(lambda: last_truth_alt(d) > HOME_ALT_MM + 2000, 30.0, "a 2 m climb")
    truth = d.messages("HIL_STATE_QUATERNION")
    before = [r.msg.alt for r in truth if r.msg.time_usec < 200_000]
    assert before and all(abs(a - HOME_ALT_MM) <= 5 for a in before), "it must not move before arming"
    assert truth[-1].msg.alt > max(before) + 2000
    replies = list(d.replies)
    assert all(r.mode == 1 and not any(r.controls) for r in replies if r.time_usec < 200_000)
    armed = [r for r in replies if r.time_usec >= 200_000]
    assert armed and all(r.mode == 129 and r.controls[:4] == [CLIMB] * 4 for r in armed)
    with frozen(d):
        spinning = world.sim.state.rotor_speed.copy()
    assert (spinning > 700).all(), spinning

    d.disarm()
    n = len(d.sensors)
    d.wait_sensors(n + 20)
    with frozen(d):
        slowing = world.sim.state.rotor_speed.copy()
    d.wait_sensors(len(d.sensors) + 150)
    with frozen(d):
        stopped = world.sim.state.rotor_speed.copy()
        state = world.sim.state.array.copy()
    assert (slowing < spinning).all() and (stopped < slowing).all()
    assert (stopped < 1.0).all(), f"rotors still at {stopped} rad/s 0.7 s after disarming"
    assert all(r.mode == 1 and not any(r.controls) for r in d.replies[len(replies) + 25 :])
    assert np.isfinite(state).all()


def test_disarmed_mode_bit_stops_motors_whatever_the_controls(rig: Rig) -> None:
    fleet = rig.fleet()
    d = rig.double(fleet, motor_command=climb, zero_when_disarmed=False)  # never armed, motors 0.85
    d.wait_sensors(300)
    assert all(r.mode == 1 and r.controls[0] == CLIMB for r in d.replies[:300])
    with frozen(d):
        assert (fleet.worlds[0].sim.state.rotor_speed == 0.0).all()
    assert all(abs(r.msg.alt - HOME_ALT_MM) <= 5 for r in d.messages("HIL_STATE_QUATERNION"))


# --- pacing -------------------------------------------------------------------------------------------
# Pacing is asserted against what this machine can do, not against absolute speeds: CI machines
# have 2 cores 3–4× slower than a developer's, and are shared. At PX4's 4 ms step such a machine
# runs unpaced lockstep at ≈ 1× real time (with this process on a quarter of a core: 1.0–2.3×), so
# "unpaced is faster than real time" is shown on a world stepping 20 ms (pacing is by sim time,
# whatever the step): there real time costs the machine 5× less, unpaced runs ≥ 4× real time on
# that machine and ≥ 50× here, paced it would be ≤ 1×.
COARSE_DT_US = 20_000
UNPACED = 2.0  # speed factor that unpaced coarse-step lockstep beats on any machine; paced it is ≤ 1.0


class CoarseVehicle:
    """One vehicle served as a Fleet serves it, but stepping `dt_us` (Fleet has PX4's 4 ms)."""

    def __init__(self, dt_us: int, **lockstep: object) -> None:
        from sitl.link.lockstep import VehicleServer
        from sitl.link.server import Endpoint
        from sitl.world import World

        world = World("iris", 1, dt_us=dt_us)
        server = VehicleServer(world, LockstepConfig(**lockstep), "vehicle 0 (coarse)")  # type: ignore[arg-type]
        self.worlds, self.servers = [world], [server]
        self.endpoints = [Endpoint(server, "tcp", "127.0.0.1", 0)]

    def start(self) -> CoarseVehicle:
        for e in self.endpoints:
            e.start()
        return self

    def stop(self) -> None:
        for e in self.endpoints:
            e.stop()


def coarse_fleet(rig: Rig, **lockstep: object) -> CoarseVehicle:
    lockstep.setdefault("stall_timeout_s", 5.0)
    fleet = CoarseVehicle(COARSE_DT_US, **lockstep).start()
    rig.fleets.append(fleet)  # type: ignore[arg-type]
    return fleet


def lockstep_window(rig: Rig, speed: float | None, steps: int = 250) -> list:
    """`steps` + 1 HIL_SENSOR of one lockstep session at `speed` (after 5 to settle); the session is
    ended before returning, so it does not compete with what the test measures next."""
    fleet = rig.fleet(speed=speed)
    d = rig.double(fleet)
    assert d.wait_until(lambda: d.first_reply_sensor_index is not None, 30.0), "no lockstep"
    start = d.first_reply_sensor_index + 5
    d.wait_sensors(start + steps + 1, timeout=60.0)
    window = d.sensors[start : start + steps + 1]
    d.check_timestamps()
    d.stop()
    fleet.stop()
    return window


def wall_s(window: list) -> float:
    return window[-1].wall - window[0].wall


def median_step_s(window: list) -> float:
    """The median wall interval between consecutive HIL_SENSOR: the sustained pace, which one
    scheduler stall (a catch-up burst follows it) does not move."""
    return statistics.median(b.wall - a.wall for a, b in itertools.pairwise(window))


@pytest.mark.parametrize("speed", [1.0, 5.0])
def test_speed_factor_is_honoured(rig: Rig, speed: float) -> None:
    """Never faster than asked; slower only where the machine cannot go faster: than its unpaced
    pace, measured on the same rig just before and just after (on a slow busy machine 5× is out of
    reach). The upper bound is on the median step, not the window's total: a CI neighbour that
    stalls this process for 0.2 s near the window's end leaves no time to catch up, and would fail
    a correct pacer; an over-sleeping one (sleep dt/speed after each step) moves the median."""
    steps = 500  # 2 s of sim time
    sim_s = steps * DT_US * 1e-6
    unpaced_window = lockstep_window(rig, None, steps)
    window = lockstep_window(rig, speed, steps)
    unpaced_step = max(median_step_s(unpaced_window), median_step_s(lockstep_window(rig, None, steps)))
    wall = wall_s(window)
    assert wall >= 0.9 * sim_s / speed, f"{sim_s:g} s of sim took {wall:.3f} s of wall at speed {speed}: too fast"
    assert Px4Double.speed_factor(window) <= 1.1 * speed
    # pacing adds nothing where the machine keeps up, and costs little over its own pace where it does not
    step = median_step_s(window)
    target = DT_US * 1e-6 / speed
    allowed = max(1.15 * target, 1.6 * unpaced_step)
    assert step <= allowed, (
        f"the median step took {step * 1e3:.3f} ms of wall at speed {speed} (target {target * 1e3:.3f} ms); "
        f"unpaced it took {unpaced_step * 1e3:.3f} ms here, so at most {allowed * 1e3:.3f} ms was expected"
    )


def test_max_speed_is_not_paced(rig: Rig) -> None:
    fleet = coarse_fleet(rig, speed=None)
    d = rig.double(fleet, truth_interval_us=None)
    d.wait_sensors(100, timeout=60.0)
    d.check_timestamps(COARSE_DT_US)
    factor = Px4Double.speed_factor(d.lockstep_sensors()[10:])
    assert factor > UNPACED, f"unpaced lockstep ran at {factor:.2f}× real time"


def test_sensors_paced_to_real_time_while_px4_boots(rig: Rig) -> None:
    fleet = coarse_fleet(rig, speed=None)  # even unpaced, boot runs at real time
    d = rig.double(fleet, truth_interval_us=None, boot_delay_s=1.0)
    assert d.wait_until(lambda: d.first_reply_sensor_index is not None, 30.0), "no reply after the boot"
    boot = d.boot_sensors()
    assert d.replies[0].wall - d.first_sensor_wall >= 1.0
    # real time, never faster (unpaced it would be ≥ 4×); slower only by what a busy machine costs
    factor = Px4Double.speed_factor(boot[2:])
    assert 0.7 <= factor <= 1.15, f"{factor:.2f}× real time during the boot"
    assert len(boot) >= 0.7 * 1.0 * 1e6 / COARSE_DT_US, f"only {len(boot)} sensors during a 1 s boot"
    d.wait_more_sensors(100, timeout=60.0)
    d.check_timestamps(COARSE_DT_US)  # one HIL_SENSOR per step across boot and lockstep
    factor = Px4Double.speed_factor(d.lockstep_sensors()[10:])
    assert factor > UNPACED, f"lockstep after the boot ran at {factor:.2f}× real time: still paced"


def test_first_reply_inside_the_boot_pacing_window_starts_lockstep(rig: Rig) -> None:
    """PX4 answers the newest HIL_SENSOR within a fraction of the 4 ms boot pacing window, once.

    The server must take that reply as the one for the current step (regression: it used to wait
    for a second reply to the same step, which PX4 never sends, and deadlocked)."""
    for _ in range(3):
        fleet = rig.fleet()
        d = rig.double(fleet, boot_delay_s=0.1)
        assert d.wait_until(lambda d=d: bool(d.replies), 30.0)
        d.wait_more_sensors(50, timeout=30.0)  # the deadlock it guards against waits forever
        d.check_timestamps()
        assert fleet.servers[0].stats.stalls == 0


# --- stalls -------------------------------------------------------------------------------------------
def test_stall_is_diagnosed_and_lockstep_resumes(rig: Rig, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="sitl.link")
    fleet = rig.fleet(stall_timeout_s=0.2)
    d = rig.double(fleet)
    d.wait_sensors(100)
    paused_at = len(d.sensors)
    d.pause()
    n = d.wait_quiet()  # a reply already sent releases one more, on a loaded machine maybe late
    assert n <= paused_at + 1, "the simulator kept stepping without a reply"
    waited_for = d.sensors[-1].msg.time_usec
    stats = fleet.servers[0].stats
    wait_for(lambda: stats.stalls >= 2, 30.0, "the stall reported after 0.2 s and again, at growing intervals")
    assert len(d.sensors) == n, "no HIL_SENSOR may go out while the reply is missing"
    stalls = [r for r in caplog.records if r.name == "sitl.link" and "stalled" in r.getMessage()]
    assert stalls and all(r.levelno == logging.WARNING for r in stalls)
    text = stalls[0].getMessage()
    assert "simulator waits for HIL_ACTUATOR_CONTROLS" in text  # who waits, for what
    assert f"≥ {waited_for} µs" in text and f"frozen at {waited_for} µs" in text  # since when: sim time
    assert "of wall time" in text  # since when: wall time
    assert f"Last sent: HIL_SENSOR (t={waited_for} µs sim" in text
    assert "Last received: HIL_ACTUATOR_CONTROLS (t=" in text and "s ago" in text
    assert "tcp peer 127.0.0.1:" in text  # from whom

    d.resume()
    d.wait_more_sensors(200)
    d.check_timestamps()
    assert any("resumed" in r.getMessage() for r in caplog.records if r.name == "sitl.link")
    assert np.isfinite(fleet.worlds[0].sim.state.array).all()


# --- reconnection and vanishing peers -----------------------------------------------------------------
@pytest.mark.parametrize("on_reconnect", ["reset", "keep"])
def test_reconnect_is_accepted_and_resets_or_keeps(rig: Rig, on_reconnect: str) -> None:
    fleet = rig.fleet(on_reconnect=on_reconnect)
    first = rig.double(fleet, armed_after_us=0, motor_command=climb, name="first boot")
    wait_for(lambda: last_truth_alt(first) > HOME_ALT_MM + 1000, 30.0, "a 1 m climb")
    first.pause()
    time.sleep(0.05)
    first_alt = last_truth_alt(first)
    first_t = first.sensors[-1].msg.time_usec
    first.stop()
    endpoint_thread = fleet.endpoints[0]._thread

    second = rig.double(fleet, name="second boot")
    second.wait_sensors(100)
    assert fleet.endpoints[0]._thread is endpoint_thread and endpoint_thread.is_alive()  # no restart
    stats = fleet.servers[0].stats
    assert stats.sessions == 2
    second.check_timestamps()
    truth = second.messages("HIL_STATE_QUATERNION")
    if on_reconnect == "reset":
        assert second.sensors[0].msg.time_usec == DT_US, "a reset world starts again at t = dt"
        assert abs(truth[0].msg.alt - HOME_ALT_MM) <= 5, "back on the ground at the spawn point"
        second.check_truth(at_rest=True)
        second.check_sensor_units(second.sensors[:100], at_rest=True)
    else:
        assert second.sensors[0].msg.time_usec > first_t, "kept: sim time goes on"
        assert truth[0].msg.alt == pytest.approx(first_alt, abs=300), "kept: still up there"
        assert truth[0].msg.alt > HOME_ALT_MM + 700


@pytest.mark.parametrize("when", ["booting", "in lockstep", "mid-frame"])
def test_vanished_peer_then_the_next_is_accepted(rig: Rig, caplog: pytest.LogCaptureFixture, when: str) -> None:
    caplog.set_level(logging.INFO, logger="sitl.link")
    fleet = rig.fleet()
    gone = rig.double(fleet, boot_delay_s=10.0 if when == "booting" else 0.0, name="vanishing")
    gone.wait_sensors(50 if when != "booting" else 5)
    if when == "mid-frame":
        gone.pause()
        time.sleep(0.02)
        gone.send_raw(frame(actuator_controls(gone.sensors[-1].msg.time_usec, [CLIMB] * 4))[:30])
    gone.vanish()
    nxt = rig.double(fleet, name="next")
    nxt.wait_sensors(100)
    wait_for(lambda: len(nxt.replies) >= 100, 30.0, "replies")
    nxt.check_timestamps()
    assert nxt.sensors[0].msg.time_usec == DT_US  # reset by default
    assert fleet.servers[0].stats.sessions == 2
    assert any("waiting for the next connection" in r.getMessage() for r in caplog.records)
    assert np.isfinite(fleet.worlds[0].sim.state.array).all()


# --- several vehicles -----------------------------------------------------------------------------
def test_three_vehicles_are_independent(rig: Rig) -> None:
    fleet = rig.fleet(count=3)
    ports = [e.port for e in fleet.endpoints]
    base = PX4_SIMULATOR_PORT + fleet.instance  # type: ignore[attr-defined]
    assert ports == [base, base + 1, base + 2]
    doubles = [rig.double(fleet, i) for i in range(3)]
    for d in doubles:
        d.wait_sensors(300)
    for i, d in enumerate(doubles):
        d.check_all()
        d.check_truth(offset_ne_m=(0.0, 3.0 * i))
        gps = d.check_gps(offset_ne_m=(0.0, 3.0 * i))
        east = np.mean([ned_offset_m(g.msg.lat * 1e-7, g.msg.lon * 1e-7)[1] for g in gps])
        assert east == pytest.approx(3.0 * i, abs=1.5), f"vehicle {i} GPS at {east:.2f} m east"
        assert {r.msg.get_srcSystem() for r in d.sensors} == {fleet.instance + i + 1}  # type: ignore[attr-defined]
    imu = [[(s.msg.xacc, s.msg.yacc, s.msg.xgyro) for s in d.sensors[:50]] for d in doubles]
    assert imu[0] != imu[1] and imu[1] != imu[2] and imu[0] != imu[2], "each vehicle has its own noise"

    doubles[1].pause()  # one hung autopilot never holds the others
    held = doubles[1].wait_quiet()
    counts = [len(d.sensors) for d in doubles]
    doubles[0].wait_sensors(counts[0] + 200)
    doubles[2].wait_sensors(counts[2] + 200)
    assert len(doubles[1].sensors) == held
    doubles[1].resume()
    doubles[1].wait_sensors(held + 50)
    for d in doubles:
        d.check_timestamps()


# --- bad input on the socket ------------------------------------------------------------------------
def _garbage(t: int) -> bytes:
    return bytes(b for b in (b"not MAVLink at all \x00\x01\x02\xff" * 100) if b not in (0xFD, 0xFE))


def _bad_crc(t: int) -> bytes:
    f = bytearray(frame(actuator_controls(t, [1.0] * 4), seq=7))
    f[-1] ^= 0xFF
    return bytes(f)


def _length(value: int) -> Callable[[int], bytes]:
    def build(t: int) -> bytes:
        f = bytearray(frame(mavlink.MAVLink_heartbeat_message(0, 12, 0, 0, 0, 3)))
        f[1] = value  # the true payload is 9 bytes
        return bytes(f)

    return build


def _oversize(t: int) -> bytes:
    """A v2 header announcing the largest frame there is (255 bytes, signed: 280), then 20 bytes."""
    return bytes([0xFD, 255, 0x01, 0, 9, 1, 1, 93, 0, 0]) + bytes(range(20, 40))


def _unknown_id(t: int) -> bytes:
    payload = bytes(range(16, 48))  # no start bytes inside
    header = bytes([0xFD, len(payload), 0, 0, 3, 1, 1, 0xDE, 0xBC, 0x0A])  # msgid 0x0ABCDE
    return header + payload + b"\x12\x34"


def _controls(values: list[float]) -> Callable[[int], bytes]:
    return lambda t: frame(actuator_controls(t, values))


def _flood(no_start_bytes: bool) -> Callable[[int], bytes]:
    def build(t: int) -> bytes:
        data = np.random.default_rng(1234).integers(0, 256, 1 << 20, dtype=np.uint8)
        if no_start_bytes:
            data[(data == 0xFD) | (data == 0xFE)] = 0x00
        return data.tobytes()

    return build


# (bytes for the awaited step, the rejection it must be counted under ("any": some reason),
#  how many valid HIL_ACTUATOR_CONTROLS it contains)
BAD_INPUT = [
    pytest.param(_garbage, "garbage bytes", 0, id="garbage"),
    pytest.param(lambda t: frame(actuator_controls(t, [1.0] * 4))[:40], "any", 0, id="truncated frame"),
    pytest.param(_bad_crc, "bad CRC", 0, id="bad CRC"),
    pytest.param(_length(3), "any", 0, id="length byte lowered"),
    pytest.param(_length(200), "any", 0, id="length byte raised"),  # announces bytes that never come
    pytest.param(lambda t: b"\xfd", "any", 0, id="lone start byte"),
    pytest.param(_oversize, "any", 0, id="oversize signed frame header"),
    pytest.param(_unknown_id, "unknown message id", 0, id="unknown message id"),
    pytest.param(_controls([math.nan] * 4), "non-finite HIL_ACTUATOR_CONTROLS", 1, id="NaN controls"),
    pytest.param(_controls([math.inf, -math.inf, 0.5, 0.5]), "non-finite HIL_ACTUATOR_CONTROLS", 1, id="inf controls"),
    pytest.param(_controls([5.0, -3.0, 1e30, 0.5]), None, 1, id="out-of-range controls"),
    pytest.param(
        lambda t: frame(actuator_controls(t + 10**9, [1.0] * 4)),
        "HIL_ACTUATOR_CONTROLS from the future",
        1,
        id="controls stamped in the future",
    ),
    pytest.param(_flood(no_start_bytes=True), "garbage bytes", 0, id="1 MB flood without start bytes"),
    pytest.param(_flood(no_start_bytes=False), "garbage bytes", 0, id="1 MB random flood"),
]


@pytest.mark.parametrize(("payload", "reason", "valid_controls"), BAD_INPUT)
def test_bad_input_is_refused_and_the_session_goes_on(
    rig: Rig, payload: Callable[[int], bytes], reason: str | None, valid_controls: int
) -> None:
    fleet = rig.fleet()
    server, world = fleet.servers[0], fleet.worlds[0]
    d = rig.double(fleet)
    d.wait_sensors(50)
    d.inject(payload)  # right before the next good reply, in the same write
    d.wait_more_sensors(100, timeout=30.0)  # the good reply behind the bad input was taken
    d.check_timestamps()
    assert np.isfinite(world.sim.state.array).all()
    assert (world.sim.state.rotor_speed < 2000).all()
    assert fleet.endpoints[0]._thread.is_alive()
    assert d.error is None and not d.closed_by_peer
    d.stop()  # the server folds the session's decoder counts into stats.rejected when it ends
    if reason is not None:
        wait_for(lambda: sum(server.stats.rejected.values()) > 0, 30.0, "rejection counts")
        if reason != "any":
            assert server.stats.rejected[reason] >= 1, dict(server.stats.rejected)
    else:
        time.sleep(0.2)
        assert sum(server.stats.rejected.values()) == 0, dict(server.stats.rejected)
    # nothing but the good replies and the valid forged frames was taken as HIL_ACTUATOR_CONTROLS
    wait_for(lambda: server.stats.received["HIL_ACTUATOR_CONTROLS"] >= len(d.replies), 30.0, "all replies counted")
    assert server.stats.received["HIL_ACTUATOR_CONTROLS"] <= len(d.replies) + valid_controls


def test_bad_input_is_logged_and_counted_while_the_session_runs(rig: Rig, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO, logger="sitl.link")
    fleet = rig.fleet()
    d = rig.double(fleet)
    d.wait_sensors(50)
    d.inject(_bad_crc)
    d.wait_more_sensors(50)
    assert fleet.servers[0].stats.rejected["bad CRC"] >= 1
    assert any("CRC" in r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING)


def test_messages_behind_the_reply_in_one_read_are_not_lost(rig: Rig) -> None:
    """Regression: the server used to return at the matching reply and drop the rest of the read."""
    fleet = rig.fleet()
    d = rig.double(fleet)
    d.wait_sensors(50)
    request = mavlink.MAVLink_command_long_message(
        0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, 20_000,
        0, 0, 0, 0, 0,
    )  # fmt: skip
    d.inject(frame(request), after=True)  # the reply and then the request, in one write
    d.wait_more_sensors(200)
    assert fleet.servers[0].stats.received["COMMAND_LONG"] == 2
    truth = [r for r in d.messages("HIL_STATE_QUATERNION") if r.msg.time_usec > d.sensors[-150].msg.time_usec]
    assert Px4Double.rate_hz(truth) == pytest.approx(50.0, rel=0.05)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the thread that dies
def test_a_high_instance_is_refused_or_served(rig: Rig) -> None:
    instance = free_px4_instance(1, low=300, high=900)
    try:
        fleet = Fleet("iris", 1, instance=instance, lockstep=LockstepConfig(speed=None))
    except ValueError:
        return  # refusing it up front is fine
    rig.fleets.append(fleet.start())
    d = rig.double(fleet, system_id=1)
    d.wait_sensors(20, timeout=30.0)
