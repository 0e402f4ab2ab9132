"""PX4's simulator contract, played by the simulator for one vehicle and one connected peer.

The contract (docs/px4-simulator-contract.md; PX4 `SimulatorMavlink.cpp`): PX4 has no clock of its own in lockstep;
each HIL_SENSOR (id 0) sets it to that message's `time_usec`, and PX4 answers each control cycle
with one HIL_ACTUATOR_CONTROLS. So:

1. boot: until the peer's first HIL_ACTUATOR_CONTROLS, step and send sensors paced to the wall
   clock (unpaced, sim time would race ahead while PX4 boots);
2. lockstep: send HIL_SENSOR(t), wait for controls with `time_usec ≥ t`, apply them, step once,
   send HIL_SENSOR(t + dt). At `--speed N` a step also waits until wall time has caught up with
   sim time / N; at `max` it never waits for the wall clock. Like the standalone loop, a server
   that falls behind by more than `MAX_LAG_S` (a stall of the peer or the machine) does not try
   to catch up in a burst PX4 does not expect: it counts it (`lagged`), says so and re-bases.

When the peer goes quiet, nothing is silent: after `stall_timeout_s` the session logs who waits
for what, since when (sim and wall time) and the last message each way, repeats the report
with growing intervals, and keeps waiting. A peer that disconnects ends the session; the server
accepts the next one (a new PX4 boot) and resets the vehicle or keeps it, as configured.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.link import wire
from sitl.link.hil import HilEncoder
from sitl.link.mavlink import Decoder, Encoder
from sitl.link.transport import Peer, PeerGoneError
from sitl.model import params as P
from sitl.model.integrators import all_finite
from sitl.pacing import MAX_LAG_S, note_lag
from sitl.rejections import Rejections
from sitl.world import World

log = logging.getLogger("sitl.link")

ARMED = 128  # HIL_ACTUATOR_CONTROLS.mode bit (MAV_MODE_FLAG_SAFETY_ARMED)
HEARTBEAT_PERIOD_US = 1_000_000
SIMULATOR_COMPONENT = 51  # what jMAVSim and Gazebo use as the simulator's component id


@dataclass
class LinkEnd:
    """The last message one way: what, at which sim time, at which wall time."""

    name: str = "nothing yet"
    sim_us: int | None = None
    wall: float | None = None

    def update(self, name: str, sim_us: int | None, wall: float) -> None:
        self.name, self.sim_us, self.wall = name, sim_us, wall

    def describe(self, now: float) -> str:
        if self.wall is None:
            return self.name
        return f"{self.name} (t={self.sim_us} µs sim, {now - self.wall:.2f} s ago)"


@dataclass
class SessionStats:
    steps: int = 0
    sent: Counter[str] = field(default_factory=Counter)
    received: Counter[str] = field(default_factory=Counter)
    stalls: int = 0
    sessions: int = 0
    rejected: Counter[str] = field(default_factory=Counter)


@dataclass(frozen=True)
class LockstepConfig:
    speed: float | None = 1.0  # real-time factor; None = as fast as lockstep allows
    stall_timeout_s: float = 1.0  # wall seconds without a reply before the first diagnosis
    on_reconnect: str = "reset"  # "reset" the vehicle to its initial state, or "keep" it
    truth_interval_us: int | None = None  # HIL_STATE_QUATERNION period until the peer asks; None = off
    system_id: int = 1


class VehicleServer:
    """Serves one vehicle of a `World` to one peer at a time under the lockstep contract."""

    def __init__(self, world: World, config: LockstepConfig, label: str, initial: dict | None = None) -> None:
        self.world = world
        self.config = config
        self.label = label
        self.initial = dict(initial or {})
        self.rejections = Rejections(f"{label}: input")
        self.stats = SessionStats(rejected=self.rejections.counts)
        self.encoder = Encoder(config.system_id, SIMULATOR_COMPONENT)
        self.hil = HilEncoder(0)
        self._heartbeat_frame = wire.HeartbeatFrame()
        self.last_sent = LinkEnd()
        self.last_received = LinkEnd()
        self._truth_interval = config.truth_interval_us
        self._next_truth_us = 0
        self._next_heartbeat_us = 0
        self._controls = np.zeros(world.vehicle.channel_count)
        self._frame_controls = np.zeros(16)  # all of a HIL_ACTUATOR_CONTROLS' controls, as read
        # one vehicle: (1, C), the core's own layout, nothing to reshape per step; else (C,) for all
        one = world.count == 1
        self._controls_row = self._controls[None, :] if one else self._controls
        self._zero_speeds = np.zeros((1, world.vehicle.rotor_count) if one else world.vehicle.rotor_count)
        self._gravity = float(world.sim.params.vehicle[0, P.GRAVITY])
        self._controls_time_us = -1  # time_usec of the last controls taken
        self._armed = False
        self.lockstep = False
        self.waiting_since: tuple[int, float] | None = None
        self.lagged = 0  # times the server fell behind `speed` × real time and re-based (all sessions)
        self._preempt: Callable[[], bool] | None = None
        self._wait = min(0.25, config.stall_timeout_s)  # each read's wait: constant (re-arming a socket timeout costs)

    @property
    def armed(self) -> bool:
        """Whether the peer's last controls said armed (HIL_ACTUATOR_CONTROLS mode bit 128);
        False between sessions. Read-only: only the peer's messages arm the vehicle."""
        return self._armed

    # --- one connected peer -------------------------------------------------------------
    def serve(self, peer: Peer, stop: threading.Event, preempt: Callable[[], bool] | None = None) -> None:
        """Run the contract with `peer` until it goes away or `stop` is set; a stalled session
        also ends when `preempt()` says a new peer is waiting (a PX4 rebooted without closing)."""
        self._preempt = preempt
        self.stats.sessions += 1
        if self.stats.sessions > 1 and self.config.on_reconnect == "reset":
            self.world.reset(**self.initial)
            log.info("%s: new peer %s: vehicle reset to its initial state", self.label, peer.label)
        else:
            log.info("%s: peer %s connected", self.label, peer.label)
        decoder = Decoder(rejections=self.rejections)
        self.hil = HilEncoder(0)
        self.hil.warm(self.world.truth())
        self._next_truth_us = self._next_heartbeat_us = self.world.time_us
        self.lockstep = False
        self.waiting_since = None  # a stall of the previous session is not this one's to resume
        self._armed = False
        self._controls[:] = 0.0
        self._controls_time_us = -1
        self._truth_interval = self.config.truth_interval_us
        wall0 = time.monotonic()
        sim0 = self.world.time_us
        paced = self.config.speed is not None
        try:
            self._step_and_send(peer)
            while not stop.is_set():
                if self.lockstep:
                    if not self._await_controls(peer, decoder, stop):
                        return
                    if paced:
                        wall0, sim0 = self._pace(wall0, sim0)
                else:
                    wait, wall0, sim0 = self._boot_wait(wall0, sim0)
                    self._poll(peer, decoder, wait)
                    if self.lockstep:  # the first reply: from now on one step per reply
                        wall0, sim0 = time.monotonic(), self.world.time_us
                        continue
                self._step_and_send(peer)
        except PeerGoneError as e:
            log.warning("%s: %s at sim t=%d µs; waiting for the next connection", self.label, e, self.world.time_us)

    def _boot_wait(self, wall0: float, sim0: int) -> tuple[float, float, int]:
        """Before lockstep, sensors flow at wall-clock pace (at least real time while PX4 boots):
        (seconds to wait, base), the base re-based as `_pace` does when far behind."""
        speed = self.config.speed or 1.0
        due = wall0 + (self.world.time_us - sim0) * 1e-6 / speed
        delay = due - time.monotonic()
        if -delay > MAX_LAG_S:
            self.lagged += 1
            note_lag(log, self.lagged, -delay, speed, self.label)
            return 0.0, time.monotonic(), self.world.time_us
        return max(0.0, delay), wall0, sim0

    def _pace(self, wall0: float, sim0: int) -> tuple[float, int]:
        """Wait until wall time is at sim time / speed from the (wall0, sim0) base; returns the base,
        a new one when more than MAX_LAG_S behind (counted, told at the 1st, 10th, 100th, 1000th)."""
        speed = self.config.speed
        if speed is None:  # `serve` does not call it then
            return wall0, sim0
        due = wall0 + (self.world.time_us - sim0) * 1e-6 / speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif -delay > MAX_LAG_S:
            self.lagged += 1
            note_lag(log, self.lagged, -delay, speed, self.label)
            return time.monotonic(), self.world.time_us
        return wall0, sim0

    def _poll(self, peer: Peer, decoder: Decoder, timeout: float) -> None:
        """Take whatever arrives within `timeout` (at least one non-blocking read)."""
        end = time.monotonic() + timeout
        while True:
            data = peer.recv(max(0.0, end - time.monotonic()) if timeout > 0 else 0.0)
            if data:
                self._feed(data, decoder)
            if time.monotonic() >= end:
                return

    def _await_controls(self, peer: Peer, decoder: Decoder, stop: threading.Event) -> bool:
        """Block until controls for the current sim time arrive; diagnose stalls on the way."""
        t = self.world.time_us
        if self._controls_time_us >= t:  # already here (e.g. taken while still pacing the boot)
            return True
        started = time.monotonic()
        data = peer.recv(self._wait)  # the usual case: the reply is there, or comes within the wait
        if data:
            self._feed(data, decoder)
            if self._controls_time_us >= t and self.waiting_since is None:
                return True
        return self._await_longer(peer, decoder, stop, t, started)

    def _await_longer(self, peer: Peer, decoder: Decoder, stop: threading.Event, t: int, started: float) -> bool:
        """`_await_controls` after its first read brought no controls for `t` (waiting since `started`)."""
        next_report = started + self.config.stall_timeout_s
        interval = self.config.stall_timeout_s
        while True:
            if self._controls_time_us >= t:
                if self.waiting_since is not None:
                    log.warning(
                        "%s: lockstep resumed after %.2f s: HIL_ACTUATOR_CONTROLS for t=%d µs",
                        self.label,
                        time.monotonic() - started,
                        self._controls_time_us,
                    )
                    self.waiting_since = None
                return True
            now = time.monotonic()
            # a waiting peer is looked for at every wait once the stall is due, not only at the
            # (doubling) reports: a PX4 rebooted a minute into a hang is served at once, not in 30 s
            stalled = now - started >= self.config.stall_timeout_s
            if stalled and self._preempt is not None and self._preempt():
                log.warning(
                    "%s: a new peer is waiting while %s is silent: ending the stalled session", self.label, peer.label
                )
                return False
            if now >= next_report:
                self.waiting_since = (t, started)
                self.stats.stalls += 1
                log.warning(
                    "%s: lockstep stalled: the simulator waits for HIL_ACTUATOR_CONTROLS with time_usec ≥ %d µs "
                    "from %s, for %.1f s of wall time (sim time frozen at %d µs). Last sent: %s. "
                    "Last received: %s. Still serving; PX4 logs 'poll timeout' on its side if it waits too.",
                    self.label, t, peer.label, now - started, t, self.last_sent.describe(now),
                    self.last_received.describe(now),
                )  # fmt: skip
                interval = min(interval * 2, 30.0)
                next_report = now + interval
            if stop.is_set():
                return False
            data = peer.recv(self._wait)
            if data:
                self._feed(data, decoder)

    def exchange(self, peer: Peer, messages: Iterable[mavlink.MAVLink_message]) -> None:
        """One lockstep exchange without a socket or a clock: take the peer's messages, then step
        and send, as `serve` does per reply (the benchmarks measure the emulator's own cost so)."""
        for msg in messages:
            self._handle(msg)
        self._step_and_send(peer)

    # --- messages -------------------------------------------------------------------------
    def _feed(self, data: bytes, decoder: Decoder) -> None:
        """Handle every message of one read, none dropped. The usual read, one whole
        HIL_ACTUATOR_CONTROLS frame, takes one compiled call (`wire.take_hil_actuator_controls`)
        with the same effects as the splitter and `_handle`; anything else goes through both."""
        if decoder.verify is None and not decoder.buffered:
            status, time_usec, mode = wire.take_hil_actuator_controls(
                data, wire.HIL_ACTUATOR_CONTROLS_TABLE, self._frame_controls, self._controls, self.world.sim.time_us
            )
            if status != wire.NOT_ONE_FRAME:
                decoder.received += 1
                self.stats.received["HIL_ACTUATOR_CONTROLS"] += 1
                self.last_received.update("HIL_ACTUATOR_CONTROLS", time_usec, time.monotonic())
                if status == wire.TAKEN:
                    self._take(time_usec, mode)
                elif status == wire.FUTURE:
                    self.rejections.reject("HIL_ACTUATOR_CONTROLS from the future", f"t={time_usec} µs")
                else:
                    controls = list(self._frame_controls[: len(self._controls)])
                    self.rejections.reject("non-finite HIL_ACTUATOR_CONTROLS", f"{controls}; holding the last")
                return
        for msg in decoder.feed_fast(data, wire.UNPACKERS):
            self._handle(msg)

    def _take(self, time_usec: int, mode: int) -> None:
        """Controls for `time_usec` are in `_controls`: the peer is in lockstep, armed as it says."""
        self._controls_time_us = int(time_usec)
        self._armed = bool(mode & ARMED)
        self.lockstep = True

    def _handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Apply one message from the peer; True when it was a (valid) HIL_ACTUATOR_CONTROLS."""
        name = msg.get_type()
        self.stats.received[name] += 1
        self.last_received.update(name, getattr(msg, "time_usec", None), time.monotonic())
        if name == "HIL_ACTUATOR_CONTROLS":
            if msg.time_usec > self.world.time_us:  # PX4 answers sensors it has seen, never later ones
                self.rejections.reject("HIL_ACTUATOR_CONTROLS from the future", f"t={msg.time_usec} µs")
                return False
            controls = msg.controls[: len(self._controls)]
            if not all_finite(np.asarray(controls, dtype=float)):
                self.rejections.reject("non-finite HIL_ACTUATOR_CONTROLS", f"{list(controls)}; holding the last")
                return False
            self._controls[:] = controls
            self._take(msg.time_usec, msg.mode)
            return True
        if name == "COMMAND_LONG" and int(msg.command) == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            if not (math.isfinite(msg.param1) and math.isfinite(msg.param2)):  # int(NaN) would end the session
                self.rejections.reject("malformed message interval", f"{msg.param1}, {msg.param2}")
                return False
            if int(msg.param1) != mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION:
                return False
            self._truth_interval = None if msg.param2 < 0 else max(int(msg.param2), self.world.sim.dt_us)
            log.info("%s: HIL_STATE_QUATERNION every %s µs, as asked", self.label, self._truth_interval)
        return False

    def _send(self, peer: Peer, msg: mavlink.MAVLink_message, time_us: int) -> bytes:
        """A pymavlink message as a frame (the rare ones: rangefinder, optical flow), counted."""
        self._sent(msg.get_type(), time_us)
        return self.encoder.pack(msg)

    def _sent(self, name: str, time_us: int) -> None:
        self.stats.sent[name] += 1
        self.last_sent.update(name, time_us, time.monotonic())

    def _step_and_send(self, peer: Peer) -> None:
        """Step the physics with the latest controls until the IMU samples (once per step at the
        default 250 Hz), then send everything sampled meanwhile, HIL_SENSOR last."""
        world, hil, stats = self.world, self.hil, self.stats
        for _ in range(1000):
            if self._armed:
                world.advance(actuators=self._controls_row)
            else:
                world.advance(rotor_speeds=self._zero_speeds)  # disarmed: motors spin down
            stats.steps += 1
            samples = world.sample_arrays  # a compiled step's arrays (no Readings built), else None
            imu_sampled = hil.absorb(world.readings) if samples is None else hil.absorb_arrays(samples)
            if imu_sampled:
                break
        t = world.sim.time_us
        link = self.encoder.mav
        frames = []
        if t >= self._next_heartbeat_us:
            self._next_heartbeat_us = t + HEARTBEAT_PERIOD_US
            frames.append(
                self._heartbeat_frame.pack(
                    link, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE, 3
                )
            )
            self._sent("HEARTBEAT", t)
        if hil.others_pending:  # a GPS sample (10 Hz), a rangefinder or optical flow (when fitted)
            gps = hil.hil_gps(link)
            if gps is not None:
                frames.append(gps)
                self._sent("HIL_GPS", t)
            for msg in (hil.distance_sensor(t), hil.hil_optical_flow()):
                if msg is not None:
                    frames.append(self._send(peer, msg, t))
        truth_due = False
        interval = self._truth_interval
        if interval is not None and t >= self._next_truth_us:
            truth_due = True
            self._next_truth_us += interval  # on average exactly the asked rate
            if self._next_truth_us <= t:
                self._next_truth_us = t + interval
        sensor = hil.sensor_pending
        if truth_due or sensor:  # HIL_SENSOR last: PX4 advances its clock on it, the rest is there
            pair = hil.truth_and_sensor(link, world.last_truth, self._gravity, truth_due)  # one compiled call
            sent = stats.sent
            if truth_due:
                sent["HIL_STATE_QUATERNION"] += 1
            if sensor:
                sent["HIL_SENSOR"] += 1
            self.last_sent.update("HIL_SENSOR" if sensor else "HIL_STATE_QUATERNION", t, time.monotonic())
            if not frames:  # the usual step: the pair alone
                peer.send(pair)
                return
            frames.append(pair)
        peer.send(b"".join(frames))
