"""The standalone vehicle: the emulator *is* the MAVLink vehicle, flown by its built-in stack.

Each step, in order (one clock: the worlds' sim time, integer µs):

1. **link in** — datagrams that arrived on the ground-station links are decoded and handed to
   every vehicle's services (each keeps what is addressed to its system id); replies go out at once;
2. **control** — each vehicle's estimator reads its world, the flight stack turns the estimate
   into actuator commands;
3. **physics and sensors** — each world steps;
4. **link out** — at the telemetry rate, each vehicle's services see a snapshot and send what is
   due (heartbeats, streams, events as STATUSTEXT, parameter and mission transfers).

Telemetry is cheap per tick: each vehicle's `SnapshotReader` captures the tick's state and builds
the snapshot only when something is due, and the hottest messages are packed per link by
`sitl.link.wire` (`fast_telemetry`; off, every frame goes through pymavlink from a snapshot built
at every tick, the reference the fast path is tested against, byte for byte).

At `speed` 1 (the default: ground stations expect real time) the loop waits for the wall clock
between steps, serving the sockets while it waits; at N it runs N× faster, so every timeout and
heartbeat that the services keep in sim time scales with it; `None` runs as fast as it can. A
loop that falls behind real time does not try to catch up in a burst: it says so once and re-bases.
"""

from __future__ import annotations

import logging
import math
import select
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sitl.control.interface import Battery, Event
from sitl.env import EnvironmentConfig
from sitl.link.datagram import DatagramLink, LinkSpec
from sitl.link.gcs.common import Frame
from sitl.link.signing import SETUP_SIGNING, now_timestamp, sign_outgoing
from sitl.pacing import MAX_LAG_S, note_lag
from sitl.world import World

log = logging.getLogger("sitl.standalone")

HEARTBEAT = 0  # MAVLink message id

DEFAULT_LINKS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")  # QGC / MAVProxy, MAVSDK apps


@dataclass(frozen=True)
class StandaloneConfig:
    """How the standalone vehicles run and talk."""

    links: tuple[str, ...] = DEFAULT_LINKS
    speed: float | None = 1.0  # × real time; None = as fast as possible
    style: str = "px4"  # mode identity on the wire: "px4" or "ardupilot"
    estimator: str = "truth"  # "truth" or "filter" (over the simulated sensors)
    telemetry_hz: float = 50.0  # how often the services see a snapshot (the fastest stream's rate)
    first_system_id: int = 1
    spacing_m: float = 3.0  # vehicles side by side, east of each other
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing on every link; never shown
    signing_setup_links: tuple[int, ...] = ()  # links trusted to change the key with SETUP_SIGNING
    fast_telemetry: bool = True  # lazy snapshots and sitl.link.wire frames; False: pymavlink only (same bytes)


@dataclass
class EmulatedVehicle:
    """One emulated vehicle: its world, estimator, flight stack and MAVLink services (not a
    scenario's vehicle: nothing here decides what the vehicle does)."""

    system_id: int
    world: World
    estimator: Any
    stack: Any
    services: Any
    estimate: Any = None  # the estimator's view of `world` now (after the last step)
    events: list[Event] = field(default_factory=list)  # drained from the stack, not yet sent by the services
    event_sinks: list[Callable[[Event], None]] = field(default_factory=list)  # e.g. a flight recorder's log
    reader: Any = None  # sitl.link.gcs.SnapshotReader of `world`'s vehicle (the fast telemetry path)
    views: _Views | None = field(default=None, repr=False)


@dataclass(frozen=True)
class _Views:
    """Vehicle 0's state row, rotor speeds and outputs, looked up once per state: building the
    views at every step cost ~1 µs (a reset replaces the state, and with it these)."""

    state: Any
    outputs: Any
    row: np.ndarray
    rotors: np.ndarray
    charge: int  # index of the state of charge in `row`; −1 without a battery

    @classmethod
    def of(cls, world: World) -> _Views:
        from sitl.model import layout

        state = world.sim.state
        charge = layout.charge_index(state.rotor_count) if world.vehicle.battery is not None else -1
        return cls(state, world.sim.outputs, state.array[0], state.rotor_speed[0], charge)


class _EventTap:
    """The stack as the services see it, except that its events were drained by the runner (so a
    recorder and the services both get every one): `drain_events` hands over the runner's copy."""

    def __init__(self, stack: Any, vehicle_events: list[Event]) -> None:
        self._stack = stack
        self._events = vehicle_events

    def drain_events(self) -> list[Event]:
        out = list(self._events)
        self._events.clear()
        return out

    @property
    def mission_current(self) -> int:
        return int(self._stack.mission_current)  # read at every telemetry tick: no __getattr__ detour

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stack, name)


class Standalone:
    """N standalone vehicles on shared ground-station links, stepped together.

    `step()` advances every vehicle by one step (no waiting); `run()` paces steps against the wall
    clock until `duration_s` of sim time, `stop()` or Ctrl-C; `start()` runs it on a thread."""

    def __init__(
        self,
        vehicles: Sequence[Any] = ("iris",),
        *,
        config: StandaloneConfig | None = None,
        environment: EnvironmentConfig | None = None,
        seed: int = 0,
        positions: Sequence[Sequence[float]] | None = None,
        seeds: Sequence[int] | None = None,
    ) -> None:
        from sitl.control import FlightStack, make_estimator
        from sitl.link.gcs import GcsVehicle, SnapshotReader

        self.config = config or StandaloneConfig()
        if self.config.style not in ("px4", "ardupilot"):
            raise ValueError(f"style must be 'px4' or 'ardupilot', got {self.config.style!r}")
        if self.config.speed is not None and not (self.config.speed > 0 and math.isfinite(self.config.speed)):
            raise ValueError(f"speed must be a positive real-time factor or None, got {self.config.speed!r}")
        if not vehicles:
            raise ValueError("at least one vehicle")
        first = self.config.first_system_id
        if not 1 <= first <= 255 - len(vehicles) or first + len(vehicles) - 1 > 254:
            raise ValueError(f"system ids {first}…{first + len(vehicles) - 1} must lie in 1…254")
        self.environment = environment or EnvironmentConfig()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.links: list[DatagramLink] = []
        try:
            for i, spec in enumerate(self.config.links):
                self.links.append(DatagramLink(LinkSpec.parse(spec), i, self.config.signing_key))
        except BaseException:
            self.close()
            raise
        self.vehicles: list[EmulatedVehicle] = []
        for i, vehicle in enumerate(vehicles):
            world = World(vehicle, 1, seed=seeds[i] if seeds else seed + i, environment=self.environment)
            start = list(positions[i]) if positions else [0.0, self.config.spacing_m * i, 0.0]
            world.reset(position=start)
            stack = FlightStack(world.vehicle, self.environment.home)
            if any(start):
                stack.set_home(np.array(start, dtype=float))  # home is where it stands, not the NED origin
            events: list[Event] = []
            fast = self.config.fast_telemetry
            services = GcsVehicle(
                first + i,
                _EventTap(stack, events),
                style=self.config.style,
                vehicle=world.vehicle,
                frames=fast,
                origin=self.environment.home,  # positions, fences and rally points about the stack's own origin
            )
            for link in self.links:
                services.add_link(link.id)
            estimator = make_estimator(self.config.estimator, world, 0, stack.p)
            reader = SnapshotReader(world, 0) if fast else None
            estimate = estimator.update(world)
            self.vehicles.append(
                EmulatedVehicle(first + i, world, estimator, stack, services, estimate, events, reader=reader)
            )
        self.dt_us = self.vehicles[0].world.sim.dt_us
        if any(p.world.sim.dt_us != self.dt_us for p in self.vehicles):
            raise ValueError("every vehicle must step at the same rate")
        self._tick_every = max(1, round(1e6 / self.config.telemetry_hz / self.dt_us))
        self._steps = 0
        self._packers = self._make_packers()
        self._link_ids = tuple(link.id for link in self.links)
        self._arrivals = select.poll()  # one syscall tells whether any link has input
        for link in self.links:
            self._arrivals.register(link.sock, select.POLLIN)
        self._lock = threading.RLock()  # step() vs. inspection from another thread
        self.observers: list[Callable[[Standalone], None]] = []
        self.lagged = 0  # times the loop fell behind real time and re-based
        self.error: BaseException | None = None

    # --- wire ---------------------------------------------------------------------------
    def _make_packers(self) -> dict[tuple[int, int], Any]:
        """One MAVLink encoder per (vehicle, link): each link sees its own gap-free sequence."""
        from pymavlink.dialects.v20 import development as mavlink

        packers = {}
        for p in self.vehicles:
            for link in self.links:
                mav = mavlink.MAVLink(None, srcSystem=p.system_id, srcComponent=1)
                mav.WIRE_PROTOCOL_VERSION = "2.0"
                if link.verifier is not None:
                    sign_outgoing(mav, link.verifier.key, link.id)
                packers[(p.system_id, link.id)] = mav
        return packers

    def _send(self, vehicle: EmulatedVehicle, out: list[tuple[int | None, Any]]) -> None:
        """Pack each reply with the (vehicle, link) encoder: a `Frame` by `sitl.link.wire`
        (which advances the sequence itself), anything else by pymavlink."""
        if not out:
            return
        frames: dict[int, list[bytes]] = {}
        packers = self._packers
        sysid = vehicle.system_id
        for link_id, msg in out:
            for lid in self._link_ids if link_id is None else (link_id,):
                mav = packers[(sysid, lid)]
                if mav.signing.sign_outgoing:  # pymavlink adds 10 µs a frame: keep it on the wall clock
                    mav.signing.timestamp = max(mav.signing.timestamp, now_timestamp())
                try:
                    if type(msg) is Frame:
                        data = msg.packer.pack(mav, *msg.args)  # type: ignore[attr-defined]
                    else:
                        data = bytes(msg.pack(mav))
                        mav.seq = (mav.seq + 1) % 256
                except Exception as e:  # a field out of range is our bug: say which, keep flying
                    log.error("vehicle %d: cannot pack %s: %s", sysid, msg.get_type(), e)
                    continue
                batch = frames.get(lid)
                if batch is None:
                    frames[lid] = [data]
                else:
                    batch.append(data)
        for lid, batch in frames.items():
            self.links[lid].send(batch)

    def _link_in(self) -> None:
        if not self._arrivals.poll(0):  # nothing arrived: no link is read (a failed recvfrom a step each)
            return
        for link in self.links:
            messages = link.poll()
            if not messages:
                continue
            for msg in messages:
                if msg.get_msgId() == HEARTBEAT and msg.get_srcSystem() not in link.stats.systems:
                    link.stats.systems.add(msg.get_srcSystem())
                    log.info(
                        "%s: system %d (component %d) is talking to us", link.label, msg.get_srcSystem(),
                        msg.get_srcComponent(),
                    )
                if msg.get_msgId() == SETUP_SIGNING:
                    self._setup_signing(link, msg)
                    continue
                for vehicle in self.vehicles:
                    self._send(vehicle, vehicle.services.handle(msg, link.id, vehicle.world.time_us))

    def _setup_signing(self, link: DatagramLink, msg: Any) -> None:
        """SETUP_SIGNING carries a key in clear: accepted only from a link the user trusts for it
        (`signing_setup_links`), then every link signs and verifies with the new key."""
        targeted = msg.target_system in (0, *[p.system_id for p in self.vehicles])
        if link.id not in self.config.signing_setup_links or not targeted:
            link.rejections.reject("SETUP_SIGNING from an untrusted link")
            return
        key = bytes(msg.secret_key)
        if not any(key):  # an all-zero key means "stop signing" in the spec: refused, never silently off
            link.rejections.reject("SETUP_SIGNING with an all-zero key (disabling signing is not allowed)")
            return
        for each in self.links:
            each.require_signing(key)
            for p in self.vehicles:
                sign_outgoing(self._packers[(p.system_id, each.id)], key, each.id)
        log.warning("%s: signing key changed by SETUP_SIGNING; every link now signs", link.label)

    # --- the step -----------------------------------------------------------------------
    @property
    def time_us(self) -> int:
        return self.vehicles[0].world.time_us

    def step(self) -> None:
        """One step of every vehicle: link in, control, physics and sensors, link out."""
        with self._lock:
            self._link_in()
            for vehicle in self.vehicles:
                world = vehicle.world
                sim = world.sim
                views = vehicle.views
                if views is None or views.state is not sim.state or views.outputs is not sim.outputs:
                    views = vehicle.views = _Views.of(world)
                outputs = views.outputs
                battery = Battery(
                    float(outputs.battery_voltage[0]),
                    float(outputs.battery_current[0]),
                    float(views.row[views.charge]) if views.charge >= 0 else math.nan,
                )
                actuators = vehicle.stack.update(world.time_us, vehicle.estimate, battery, motor_speeds=views.rotors)
                world.step(actuators=actuators)
                vehicle.estimate = vehicle.estimator.update(world)
                events = vehicle.stack.drain_events()
                if events:
                    vehicle.events.extend(events)
                    for sink in vehicle.event_sinks:
                        for event in events:
                            sink(event)
            self._steps += 1
            if self._steps % self._tick_every == 0:
                self._link_out()
            for fn in self.observers:
                fn(self)

    def _link_out(self) -> None:
        from sitl.link.gcs import VehicleSnapshot

        for vehicle in self.vehicles:
            world = vehicle.world
            if vehicle.reader is not None:
                snapshot = vehicle.reader.capture(vehicle.estimate, vehicle.stack.home)
            else:
                snapshot = VehicleSnapshot.from_world(world, 0, vehicle.estimate, vehicle.stack.home)
            self._send(vehicle, vehicle.services.tick(world.time_us, snapshot))

    # --- pacing -------------------------------------------------------------------------
    def run(self, duration_s: float | None = None) -> None:
        """Step until `duration_s` of sim time has passed (None: until `stop()`), paced by `speed`."""
        from sitl.warmup import warm_up

        warm_up()  # compiling on the first step would put the clock seconds behind
        speed = self.config.speed
        end_us = None if duration_s is None else self.time_us + round(duration_s * 1e6)
        fds = [link.sock for link in self.links]
        wall0, sim0 = time.monotonic(), self.time_us
        while not self._stop.is_set() and (end_us is None or self.time_us < end_us):
            if speed is not None:
                due = wall0 + (self.time_us + self.dt_us - sim0) * 1e-6 / speed
                while True:
                    wait = due - time.monotonic()
                    if wait <= 0:
                        break
                    ready, _, _ = select.select(fds, [], [], wait)
                    if ready:
                        with self._lock:
                            self._link_in()
                if -wait > MAX_LAG_S:
                    self.lagged += 1
                    note_lag(log, self.lagged, -wait, speed)
                    wall0, sim0 = time.monotonic(), self.time_us
            self.step()

    def start(self, duration_s: float | None = None) -> Standalone:
        """Run on a background thread (tests, notebooks); `stop()` ends it."""

        def target() -> None:
            try:
                self.run(duration_s)
            except BaseException as e:  # surfaced by stop()/join()
                self.error = e
                log.exception("standalone loop failed")

        self._stop.clear()
        self._thread = threading.Thread(target=target, name="sitl-standalone", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self.error is not None:
            error, self.error = self.error, None
            raise RuntimeError("the standalone loop failed") from error

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            self._thread = None
        for link in self.links:
            link.close()

    def __enter__(self) -> Standalone:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
