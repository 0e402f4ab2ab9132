"""Lockstep link benchmark: harness steps/s against a bare pymavlink ping-pong, and the
emulator's own cost per step. Prints a markdown table (not a test).

    python tools/bench_link.py            # UDP and TCP, 3 repeats of 5,000 steps
    python tools/bench_link.py --quick

- ceiling: two processes play the same messages with nothing else to do — pymavlink packs
  HIL_SENSOR + HIL_STATE_QUATERNION, the other side parses them (pymavlink `parse_buffer`) and
  answers HIL_ACTUATOR_CONTROLS, which the first parses. This is the most the design can do.
- harness: the same client process against `sitl run --harness … --speed max`.
- own cost: physics + environment + sensors + encode + decode per step, in process, no sockets.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pymavlink.dialects.v20 import common as mavlink

HOST = "127.0.0.1"


def free_port(kind: int) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def _open(scheme: str, port: int, serve: bool) -> tuple[socket.socket, tuple[str, int] | None]:
    if scheme == "udp":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if serve:
            s.bind((HOST, port))
            return s, None
        s.bind((HOST, 0))
        return s, (HOST, port)
    if serve:
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        listener.bind((HOST, port))
        listener.listen(1)
        conn, _ = listener.accept()
        listener.close()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        return conn, None
    for _ in range(200):
        try:
            s = socket.create_connection((HOST, port))
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return s, None
        except ConnectionRefusedError:
            time.sleep(0.05)
    raise ConnectionRefusedError(f"nothing listens on {HOST}:{port}")


def _send(sock: socket.socket, data: bytes, to: tuple[str, int] | None) -> None:
    if to is None:
        sock.sendall(data)
    else:
        sock.sendto(data, to)


def _recv(sock: socket.socket) -> tuple[bytes, tuple[str, int] | None]:
    if sock.type == socket.SOCK_DGRAM:
        data, address = sock.recvfrom(65536)
        return data, address
    return sock.recv(65536), None


def ceiling_server(scheme: str, port: int, steps: int, result: mp.Queue) -> None:
    """Plays the simulator with nothing but pymavlink: pack sensors, wait for controls, parse."""
    sock, _ = _open(scheme, port, serve=True)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    peer = None
    if scheme == "udp":
        _, peer = _recv(sock)  # the client says hello first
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
            data, _ = _recv(sock)
            for msg in mav.parse_buffer(data) or []:
                got |= msg.get_type() == "HIL_ACTUATOR_CONTROLS"
    result.put((time.perf_counter() - start) / steps)
    sock.close()


def client(scheme: str, port: int, steps: int, result: mp.Queue) -> None:
    """Plays PX4/the harness: parse until a HIL_SENSOR, answer HIL_ACTUATOR_CONTROLS."""
    sock, to = _open(scheme, port, serve=False)
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    _send(sock, mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mav), to)
    controls = [0.0] * 16
    start = None
    for k in range(steps + 100):
        if k == 100:
            start = time.perf_counter()
        sensor_time = None
        while sensor_time is None:
            data, _ = _recv(sock)
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR":
                    sensor_time = msg.time_usec
        reply = mavlink.MAVLink_hil_actuator_controls_message(sensor_time, controls, 129, 1)
        _send(sock, reply.pack(mav), to)
    result.put((time.perf_counter() - start) / steps)
    sock.close()


def run_ceiling(scheme: str, steps: int) -> float:
    port = free_port(socket.SOCK_DGRAM if scheme == "udp" else socket.SOCK_STREAM)
    q: mp.Queue = mp.Queue()
    server = mp.Process(target=ceiling_server, args=(scheme, port, steps, q))
    server.start()
    time.sleep(0.3)
    c = mp.Process(target=client, args=(scheme, port, steps + 5, mp.Queue()))
    c.start()
    per_step = q.get(timeout=120)
    server.join(10)
    c.terminate()
    return per_step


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
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(2.0)  # import, numba cache load
        q: mp.Queue = mp.Queue()
        c = mp.Process(target=client, args=(scheme, port, steps, q))
        c.start()
        per_step = q.get(timeout=300)
        c.join(10)
        return per_step
    finally:
        server.terminate()
        server.wait(10)


def own_cost(steps: int) -> float:
    """Physics + environment + sensors + encode + decode, per step, in process."""
    from sitl.link.lockstep import LockstepConfig, VehicleServer
    from sitl.link.mavlink import Decoder, Encoder
    from sitl.world import World

    class NullPeer:
        label = "in-process"
        frames = b""

        def send(self, data: bytes) -> None:
            self.frames = data

    world = World("iris")
    server = VehicleServer(world, LockstepConfig(truth_interval_us=1), "bench")
    peer = NullPeer()
    decoder = Decoder()
    encoder = Encoder(250, 190)
    hover = [float(x) for x in world.vehicle.hover_commands()] + [0.0] * 12
    world.reset(position=[0, 0, -20], rotor_speed=world.vehicle.hover_speeds())
    for _ in range(200):
        server._step_and_send(peer)
    start = time.perf_counter()
    for _ in range(steps):
        reply = encoder.pack(mavlink.MAVLink_hil_actuator_controls_message(world.time_us, hover, 129, 1))
        for msg in decoder.feed(reply):
            server._handle(msg)
        server._step_and_send(peer)
    return (time.perf_counter() - start) / steps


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
    own = min(own_cost(steps) for _ in range(repeats))
    print(
        f"\nemulator's own cost per step (physics + environment + sensors + encode + decode, HIL_STATE_QUATERNION "
        f"every step): **{own * 1e6:.0f} µs**"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
