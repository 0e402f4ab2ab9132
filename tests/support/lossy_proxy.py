"""Fault helpers for the survival tests (tests/survive/test_survive_*.py): a lossy, reordering UDP proxy, and
a PX4-contract double run as its own process (so a test can SIGKILL or SIGSTOP "the autopilot").

`LossyProxy` sits between a ground station and the standalone vehicle:

    vehicle --udpout--> proxy.vehicle_port ==(drop/delay)==> client (udpin 127.0.0.1:client_port)
    client  --reply---> proxy's client-side socket ==(drop/delay)==> the vehicle's source address

Each direction drops exactly round(`drop` · 10) of every 10 consecutive datagrams, at seeded
random places within the block; of those kept, a share
`reorder` is held back for a random 5…`max_delay_s` (so later datagrams overtake it), the rest go
at once. One `random.Random(seed)` per direction: the same seed drops the same datagrams of the
same sequence. `drop_first` also drops, per direction, the first datagram carrying each listed
MAVLink message id (so a retry path is exercised whatever the dice say). Counters say what was
done, per direction; `trace` lists every datagram taken (wall time, direction, id, kept/dropped).

    python tests/support/lossy_proxy.py px4 PORT [--climb-after-us T] [--system-id N]

runs one `Px4Double` against tcp:127.0.0.1:PORT and prints a status line every 50 HIL_SENSOR
(`sensors N t=µs alt_mm=A replies R`), so the test sees where the flight is before it kills it.
"""

from __future__ import annotations

import argparse
import heapq
import itertools
import random
import select
import socket
import sys
import threading
import time
from dataclasses import dataclass, field

BLOCK = 10


@dataclass
class DirectionStats:
    taken: int = 0  # every datagram that reached the proxy (what the drop dice are thrown for)
    forwarded: int = 0
    dropped: int = 0
    delayed: int = 0
    overtaken: int = 0  # datagrams that left before an earlier one still held back
    unreachable: int = 0  # kept, but the other side was not listening (yet): lost as on a real network
    dropped_ids: list[int] = field(default_factory=list)  # MAVLink message id of each dropped datagram
    sequence: list[int] = field(default_factory=list, repr=False)  # arrival numbers in the order sent


def message_id(data: bytes) -> int:
    """The message id of a datagram's first MAVLink frame (−1 if it does not start with one)."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return -1


class LossyProxy:
    """Two-way UDP proxy on loopback that drops, delays and reorders, seeded."""

    def __init__(
        self,
        client_port: int,
        *,
        drop: float = 0.10,
        reorder: float = 0.10,
        max_delay_s: float = 0.08,
        seed: int = 0,
        drop_first: dict[str, set[int]] | None = None,
        host: str = "127.0.0.1",
    ) -> None:
        self.client = (host, client_port)
        self.drop, self.reorder, self.max_delay_s = drop, reorder, max_delay_s
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind((host, 0))
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind((host, 0))
        for s in (self.vehicle_side, self.client_side):
            s.setblocking(False)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.vehicle_port = int(self.vehicle_side.getsockname()[1])
        self.vehicle_address: tuple[str, int] | None = None  # learnt from the vehicle's first datagram
        self.drop_first = {d: set(ids) for d, ids in (drop_first or {}).items()}  # first of each id: dropped
        self.trace: list[tuple[float, str, int, str]] = []  # (wall, direction, msgid, "sent"|"dropped")
        self.rng = {"down": random.Random(f"{seed}-down"), "up": random.Random(f"{seed}-up")}
        self.stats = {"down": DirectionStats(), "up": DirectionStats()}  # down: vehicle → client
        self._held: list[tuple[float, int, str, bytes, int]] = []  # (due, tiebreak, direction, data, number)
        self._counter = itertools.count()
        self._numbers = {"down": itertools.count(), "up": itertools.count()}
        self._latest_sent = {"down": -1, "up": -1}
        self._block_drops: dict[str, set[int]] = {"down": set(), "up": set()}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-proxy", daemon=True)

    def start(self) -> LossyProxy:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.vehicle_side.close()
        self.client_side.close()

    def __enter__(self) -> LossyProxy:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _out(self, direction: str, data: bytes, number: int) -> None:
        stats = self.stats[direction]
        try:
            if direction == "down":
                self.client_side.sendto(data, self.client)
            elif self.vehicle_address is not None:
                self.vehicle_side.sendto(data, self.vehicle_address)
        except OSError:  # nobody listening (yet): lost, as on a real network
            stats.unreachable += 1
            return
        stats.forwarded += 1
        stats.sequence.append(number)
        if number < self._latest_sent[direction]:
            stats.overtaken += 1
        self._latest_sent[direction] = max(self._latest_sent[direction], number)

    def _dice(self, direction: str, number: int) -> bool:
        """Exactly round(drop · 10) of every 10 consecutive datagrams, at seeded random places
        (a rate that holds over the few dozen datagrams a ground station sends, unlike coin flips)."""
        k = number % BLOCK
        if k == 0:
            self._block_drops[direction] = set(self.rng[direction].sample(range(BLOCK), round(self.drop * BLOCK)))
        return k in self._block_drops[direction]

    def _take(self, direction: str, data: bytes) -> None:
        rng, stats = self.rng[direction], self.stats[direction]
        number = next(self._numbers[direction])
        stats.taken += 1
        msgid = message_id(data)
        targeted = msgid in self.drop_first.get(direction, set())
        if targeted:
            self.drop_first[direction].discard(msgid)
        if self._dice(direction, number) or targeted:
            stats.dropped += 1
            stats.dropped_ids.append(msgid)
            self.trace.append((time.monotonic(), direction, msgid, "dropped"))
            return
        self.trace.append((time.monotonic(), direction, msgid, "kept"))
        if rng.random() < self.reorder:
            stats.delayed += 1
            due = time.monotonic() + rng.uniform(0.005, self.max_delay_s)
            heapq.heappush(self._held, (due, next(self._counter), direction, data, number))
            return
        self._out(direction, data, number)

    def _run(self) -> None:
        socks = [self.vehicle_side, self.client_side]
        while not self._stop.is_set():
            now = time.monotonic()
            while self._held and self._held[0][0] <= now:
                _, _, direction, data, number = heapq.heappop(self._held)
                self._out(direction, data, number)
            timeout = 0.05 if not self._held else max(0.0, min(0.05, self._held[0][0] - now))
            ready, _, _ = select.select(socks, [], [], timeout)
            for s in ready:
                for _ in range(256):
                    try:
                        data, address = s.recvfrom(65536)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP unreachable from an earlier send
                        continue
                    if s is self.vehicle_side:
                        self.vehicle_address = address
                        self._take("down", data)
                    else:
                        self._take("up", data)


# --- a PX4-contract double as its own process -------------------------------------------------------
def _px4_main(argv: list[str]) -> int:
    from px4_double import Px4Double  # beside this file: on sys.path when run as a script or from the tests

    parser = argparse.ArgumentParser(prog="lossy_proxy.py px4")
    parser.add_argument("port", type=int)
    parser.add_argument("--climb-after-us", type=int, default=None)
    parser.add_argument("--system-id", type=int, default=1)
    parser.add_argument("--throttle", type=float, default=0.85)
    args = parser.parse_args(argv)
    throttle = args.throttle
    double = Px4Double(
        args.port,
        armed_after_us=args.climb_after_us,
        motor_command=lambda _t, _s: [throttle] * 4,
        system_id=args.system_id,
        connect_timeout_s=30.0,
        name=f"px4 process → {args.port}",
    )
    double.start()
    printed = 0
    while True:
        due = printed + 50
        double.wait_until(lambda due=due: len(double.sensors) >= due or double.error is not None, 5.0)
        if double.error is not None or double.closed_by_peer:
            print(f"error {double.error!r} closed_by_peer={double.closed_by_peer}", flush=True)
            return 1
        n = len(double.sensors)
        if n >= printed + 50:
            printed = n
            truth = double.messages("HIL_STATE_QUATERNION")
            alt = truth[-1].msg.alt if truth else -1
            first = double.sensors[0].msg.time_usec
            print(
                f"sensors {n} t={double.sensors[-1].msg.time_usec} first={first} alt_mm={alt} "
                f"replies {len(double.replies)}",
                flush=True,
            )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "px4":
        sys.exit(_px4_main(sys.argv[2:]))
    print(__doc__)
