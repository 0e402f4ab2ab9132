"""Lockstep link benchmark: harness steps/s against a bare pymavlink ping-pong, and the
emulator's own cost per step. Prints a markdown table (not a test).

    python tools/bench_link.py            # UDP and TCP, 3 repeats of 5,000 steps
    python tools/bench_link.py --quick

- ceiling: two processes play the same messages with nothing else to do — pymavlink packs
  HIL_SENSOR + HIL_STATE_QUATERNION, the other side parses them (pymavlink `parse_buffer`) and
  answers HIL_ACTUATOR_CONTROLS, which the first parses. This is the most the design can do.
- harness: the same client process against `sitl run --harness … --speed max`.
- own cost: physics + environment + sensors + encode + decode per step, in process, no sockets
  (CPU time of the serving thread, against a bare `Simulation.step`'s, measured right after).

Nothing waits for a server by sleeping: the ceiling server says when it listens, `sitl run` is
awaited by its "serves a harness on" line, the UDP client repeats its hello until the first
HIL_SENSOR, and every wait has a deadline that ends in an error saying what did not come.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import queue
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pymavlink.dialects.v20 import common as mavlink

from sitl.link.mavlink import Encoder

HOST = "127.0.0.1"
READY_S = 120.0  # deadline for a server to listen / answer first (imports and numba cache on a slow machine)
SILENCE_S = 30.0  # deadline for any one message once the exchange runs
HELLO_EVERY_S = 0.2  # the UDP client repeats its hello until the first HIL_SENSOR: a datagram sent early is lost


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _open(
    scheme: str, port: int, serve: bool, ready: Callable[[], None] | None = None
) -> tuple[socket.socket, tuple[str, int] | None]:
    """The socket of one side; a server calls `ready()` once it listens (before waiting for the peer)."""
    if scheme == "udp":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if serve:
            s.bind((HOST, port))
            if ready:
                ready()
            return s, None
        s.bind((HOST, 0))
        return s, (HOST, port)
    if serve:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((HOST, port))
        listener.listen(1)
        if ready:
            ready()
        listener.settimeout(READY_S)
        try:
            conn, _ = listener.accept()
        except TimeoutError:
            raise TimeoutError(f"no client connected to tcp:{HOST}:{port} within {READY_S:g} s") from None
        finally:
            listener.close()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return conn, None
    deadline = time.monotonic() + READY_S
    while True:
        try:
            s = socket.create_connection((HOST, port), timeout=SILENCE_S)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return s, None
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise ConnectionRefusedError(f"nothing listened on tcp:{HOST}:{port} within {READY_S:g} s") from None
            time.sleep(0.05)


def _send(sock: socket.socket, data: bytes, to: tuple[str, int] | None) -> None:
    if to is None:
        sock.sendall(data)
    else:
        sock.sendto(data, to)


def _recv(sock: socket.socket, what: str, timeout: float = SILENCE_S) -> tuple[bytes, tuple[str, int] | None]:
    """One read, or TimeoutError naming `what` did not come within `timeout` s (never waits forever)."""
    sock.settimeout(timeout)
    try:
        if sock.type == socket.SOCK_DGRAM:
            data, address = sock.recvfrom(65536)
            return data, address
        data = sock.recv(65536)
    except TimeoutError:
        raise TimeoutError(f"no {what} within {timeout:g} s") from None
    if not data:
        raise ConnectionError(f"the peer closed the connection while we waited for {what}")
    return data, None


def _reporting(body: Callable[..., None], scheme: str, port: int, steps: int, result: mp.Queue, *rest: object) -> None:
    """Run a process body; its failure reaches the parent as ("error", text) on its result queue."""
    try:
        body(scheme, port, steps, result, *rest)
    except Exception as e:
        result.put(("error", f"{body.__name__.strip('_')} ({scheme}:{HOST}:{port}): {type(e).__name__}: {e}"))
        raise SystemExit(1) from None


def _ceiling_server(scheme: str, port: int, steps: int, result: mp.Queue, ready: object) -> None:
    """Plays the simulator with nothing but pymavlink: pack sensors, wait for controls, parse."""
    sock, _ = _open(scheme, port, serve=True, ready=ready.set)  # type: ignore[attr-defined]
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    peer = None
    if scheme == "udp":
        _, peer = _recv(sock, "hello from the client", READY_S)  # the client says hello first
    t = 0
    start = None
    for k in range(steps + 100):
        if k == 100:
            start = time.perf_counter()
        t += 4000
        truth = mavlink.MAVLink_hil_state_quaternion_message(
            t, [1.0, 0, 0, 0], 0, 0, 0, 473977420, 85455940, 488000, 0, 0, 0, 0, 0, 0, 0, 1000
        )
        sensor = mavlink.MAVLink_hil_sensor_message(
            t, 0.01, -0.02, -9.81, 0.001, 0.002, 0.003, 0.21, 0.01, 0.43, 955.9, 0.0, 488.0, 11.8, 0x1BFF, 0
        )
        _send(sock, truth.pack(mav) + sensor.pack(mav), peer)
        got = False
        while not got:
            data, _ = _recv(sock, f"HIL_ACTUATOR_CONTROLS for step {k}")
            for msg in mav.parse_buffer(data) or []:
                got |= msg.get_type() == "HIL_ACTUATOR_CONTROLS"
    result.put(("ok", (time.perf_counter() - start) / steps))
    sock.close()


def _client(scheme: str, port: int, steps: int, result: mp.Queue) -> None:
    """Plays PX4/the harness: parse until a HIL_SENSOR, answer HIL_ACTUATOR_CONTROLS."""
    sock, to = _open(scheme, port, serve=False)
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    hello = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav)
    _send(sock, hello, to)
    controls = [0.0] * 16
    start = None
    first = True
    deadline = time.monotonic() + READY_S
    for k in range(steps + 100):
        if k == 100:
            start = time.perf_counter()
        sensor_time = None
        while sensor_time is None:
            if first and to is not None:  # UDP: until the server answers, our hello may have been lost
                try:
                    data, _ = _recv(sock, "the first HIL_SENSOR", HELLO_EVERY_S)
                except TimeoutError:
                    if time.monotonic() > deadline:
                        raise TimeoutError(
                            f"no HIL_SENSOR from udp:{HOST}:{port} within {READY_S:g} s of hellos"
                        ) from None
                    _send(sock, hello, to)
                    continue
            else:
                data, _ = _recv(sock, "the first HIL_SENSOR" if first else f"HIL_SENSOR for step {k}",
                                READY_S if first else SILENCE_S)  # fmt: skip
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR":
                    sensor_time = msg.time_usec
        first = False
        reply = mavlink.MAVLink_hil_actuator_controls_message(sensor_time, controls, 129, 1)
        _send(sock, reply.pack(mav), to)
    result.put(("ok", (time.perf_counter() - start) / steps))
    sock.close()


def ceiling_server(scheme: str, port: int, steps: int, result: mp.Queue, ready: object) -> None:
    _reporting(_ceiling_server, scheme, port, steps, result, ready)


def client(scheme: str, port: int, steps: int, result: mp.Queue) -> None:
    _reporting(_client, scheme, port, steps, result)


def _result(results: mp.Queue, timeout: float, what: str, alive: Callable[[], str | None]) -> float:
    """The per-step time a process put on `results`, or RuntimeError: its error, a death, the deadline."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            kind, value = results.get(timeout=0.5)
        except queue.Empty:
            dead = alive()
            if dead is not None:
                try:  # its error may have landed just now
                    kind, value = results.get(timeout=1.0)
                except queue.Empty:
                    raise RuntimeError(f"{what}: {dead}") from None
            elif time.monotonic() > deadline:
                raise RuntimeError(f"{what}: no result within {timeout:g} s") from None
            else:
                continue
        if kind == "error":
            raise RuntimeError(f"{what}: {value}")
        return float(value)


def _exited(*procs: mp.Process) -> str | None:
    for p in procs:
        if p.exitcode not in (None, 0):
            return f"{p.name} exited with {p.exitcode}"
    return None


def run_ceiling(scheme: str, steps: int) -> float:
    port = free_port(socket.SOCK_DGRAM if scheme == "udp" else socket.SOCK_STREAM)
    q: mp.Queue = mp.Queue()
    ready = mp.Event()
    server = mp.Process(target=ceiling_server, args=(scheme, port, steps, q, ready), name="ceiling server")
    server.start()
    c = None
    try:
        deadline = time.monotonic() + READY_S
        while not ready.wait(0.1):
            if server.exitcode is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"ceiling server on {scheme}:{HOST}:{port} did not listen"
                    + (f" (exited with {server.exitcode})" if server.exitcode is not None else f" in {READY_S:g} s")
                )
        client_q: mp.Queue = mp.Queue()
        c = mp.Process(target=client, args=(scheme, port, steps + 5, client_q), name="ceiling client")
        c.start()

        def alive() -> str | None:
            gone = _exited(server, c)
            if gone is None:
                return None
            try:  # the client's error says more than the server's death
                kind, value = client_q.get_nowait()
                return value if kind == "error" else gone
            except queue.Empty:
                return gone

        return _result(q, READY_S + SILENCE_S, f"ceiling ({scheme})", alive)
    finally:
        server.join(10)
        for p in (server, c):
            if p is not None and p.is_alive():
                p.terminate()
                p.join(10)


class _Drain:
    """A child's stdout or stderr read on a thread (a full pipe must never block the server)."""

    def __init__(self, stream: object) -> None:
        self.lines: list[str] = []
        self._cv = threading.Condition()
        threading.Thread(target=self._read, args=(stream,), daemon=True).start()

    def _read(self, stream: object) -> None:
        for line in stream:  # type: ignore[attr-defined]
            with self._cv:
                self.lines.append(line.rstrip("\n"))
                self._cv.notify_all()

    def wait_for(self, text: str, timeout: float, proc: subprocess.Popen[str]) -> bool:
        deadline = time.monotonic() + timeout
        with self._cv:
            while not any(text in line for line in self.lines):
                if proc.poll() is not None or time.monotonic() > deadline:
                    return False
                self._cv.wait(0.1)
        return True


def run_harness(scheme: str, steps: int) -> float:
    port = free_port(socket.SOCK_DGRAM if scheme == "udp" else socket.SOCK_STREAM)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    server = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sitl.cli",
            "run",
            "--harness",
            f"{scheme}:{HOST}:{port}",
            "--speed",
            "max",
            "--log-level",
            "warning",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    out, err = _Drain(server.stdout), _Drain(server.stderr)
    c = None
    try:
        # `sitl run` prints this once its socket is bound (imports and the numba cache take seconds)
        if not out.wait_for("serves a harness on", READY_S, server):
            state = f"exited with {server.returncode}" if server.poll() is not None else f"silent for {READY_S:g} s"
            tail = "\n".join(err.lines[-10:])
            raise RuntimeError(f"`sitl run --harness {scheme}:{HOST}:{port}` did not come up ({state}):\n{tail}")
        q: mp.Queue = mp.Queue()
        c = mp.Process(target=client, args=(scheme, port, steps, q), name="harness client")
        c.start()

        def alive() -> str | None:
            if server.poll() is not None:
                return f"`sitl run` exited with {server.returncode}:\n" + "\n".join(err.lines[-10:])
            return _exited(c)

        return _result(q, READY_S + SILENCE_S + steps * 0.01, f"harness ({scheme})", alive)
    finally:
        if c is not None:
            c.join(10)
            if c.is_alive():
                c.terminate()
                c.join(10)
        server.terminate()
        server.wait(10)


class InstantPeer:
    """A peer that answers every HIL_SENSOR at once with a HIL_ACTUATOR_CONTROLS for its time,
    packed before the clock starts (PX4's own cost is not the emulator's), for `steps` steps."""

    label = "in-process"

    def __init__(self, world, steps: int, stop) -> None:
        encoder = Encoder(1, 1)
        hover = [float(x) for x in world.vehicle.hover_commands()] + [0.0] * 12
        t0, dt = world.time_us, world.sim.dt_us
        self.replies = {
            t0 + k * dt: encoder.pack(mavlink.MAVLink_hil_actuator_controls_message(t0 + k * dt, hover, 129, 1))
            for k in range(steps + 2)
        }
        self.world, self.stop, self.left, self.pending = world, stop, steps, b""

    def send(self, data: bytes) -> None:
        self.pending = self.replies.get(self.world.time_us, b"")
        self.left -= 1
        if self.left <= 0:
            self.stop.set()

    def recv(self, timeout: float) -> bytes:
        data, self.pending = self.pending, b""
        return data


def own_cost(steps: int) -> tuple[float, float]:
    """(µs per lockstep step of `VehicleServer.serve` against an instant in-process peer: physics,
    environment, sensors, encode, decode, the contract's bookkeeping; µs per bare `Simulation.step`
    measured in the same process right after; both CPU time of this thread)."""
    from sitl.link.lockstep import LockstepConfig, VehicleServer
    from sitl.simulation import Simulation
    from sitl.warmup import warm_up
    from sitl.world import World

    warm_up()
    world = World("iris")
    config = LockstepConfig(speed=None, truth_interval_us=1, on_reconnect="keep")
    server = VehicleServer(world, config, "bench")
    world.reset(position=[0, 0, -20], rotor_speed=world.vehicle.hover_speeds())
    stop = threading.Event()
    peer = InstantPeer(world, 200, stop)
    server.serve(peer, stop)  # warm: first session, boot handshake
    stop.clear()
    peer = InstantPeer(world, steps, stop)
    start = time.thread_time()  # CPU time: a machine shared with other jobs inflates wall time, not this
    server.serve(peer, stop)
    lockstep = (time.thread_time() - start) / steps
    sim = Simulation(world.vehicle)
    sim.reset(position=[0, 0, -20], rotor_speed=world.vehicle.hover_speeds())
    hover = world.vehicle.hover_commands()
    for _ in range(200):
        sim.step(hover)
    start = time.thread_time()
    for _ in range(steps):
        sim.step(hover)
    return lockstep * 1e6, (time.thread_time() - start) / steps * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    steps = 1000 if args.quick else args.steps
    repeats = 1 if args.quick else args.repeats
    print(
        f"# link benchmark — {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, {steps} steps, best of {repeats}\n"
    )
    print("| case | transport | steps/s | µs per step | of the ceiling |")
    print("|---|---|---:|---:|---:|")
    for scheme in ("udp", "tcp"):
        ceiling = min(run_ceiling(scheme, steps) for _ in range(repeats))
        harness = min(run_harness(scheme, steps) for _ in range(repeats))
        print(f"| bare pymavlink ping-pong (ceiling) | {scheme} | {1 / ceiling:,.0f} | {ceiling * 1e6:.0f} | 100 % |")
        print(
            f"| sitl harness lockstep | {scheme} | {1 / harness:,.0f} | {harness * 1e6:.0f} | {ceiling / harness:.0%} |"
        )
    own, sim = min(own_cost(steps) for _ in range(repeats))
    print(
        f"\nemulator's own cost per lockstep step (physics + environment + sensors + encode + decode, "
        f"HIL_STATE_QUATERNION every step): **{own:.1f} µs** = {own / sim:.1f}× a bare `Simulation.step` "
        f"({sim:.1f} µs, same run)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
