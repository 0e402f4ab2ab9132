"""Fuzzing the MAVLink inputs: message and byte generators, in-process drivers, invariants.

Shared by the fuzz tests (`tests/fuzz/test_fuzz_mavlink.py`: a bounded run in the default suite, the
long run behind `-m fuzz`), the report (`tools/fuzz_report.py`) and the coverage-guided harness
(`tools/fuzz_atheris.py`). Everything is generic over pymavlink's message classes: a field's
type, array length and name come from the class (`fieldnames`, `fieldtypes`,
`ordered_fieldnames`/`array_lengths`), so a message added to the dialect is fuzzed without a
change here.

Inputs and their drivers:

- `Decoder` (every socket): bytes in, verified messages out, refusals counted — with an exact byte
  accounting invariant (`check_decoder_accounting`);
- the standalone vehicle (`Standalone` + `GcsVehicle`): `StandaloneRig` owns one on a udpin link on
  a free loopback port, sends datagrams from a client socket and steps it unpaced (`speed=None`);
- the PX4 bridge and harness link (`VehicleServer` lockstep): `LockstepRig` drives `serve()` through
  a scripted in-process peer that answers each HIL_SENSOR with fuzz bytes and then valid controls;
- signed links: `StandaloneRig(signing_key=...)` with a signing client.

Invariants after each case: nothing raises, the vehicle keeps stepping, no NaN/inf in the state,
actuators, kernel outputs or the stack's controller state, every reply packs, and the refusals
are counted.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common, development

from sitl.link.frame import MAGIC_V1, MAGIC_V2
from sitl.link.mavlink import Decoder

Message = Any  # a pymavlink MAVLink_message (the dialects are untyped)

FLT_MAX = 3.4028234663852886e38
FLT_MIN_NORMAL = 1.1754943508222875e-38
FLT_SUBNORMAL = 1.401298464324817e-45
SPECIAL_FLOATS: tuple[float, ...] = (
    math.nan,
    math.inf,
    -math.inf,
    FLT_MAX,
    -FLT_MAX,
    1e30,
    -1e30,
    FLT_SUBNORMAL,
    -FLT_SUBNORMAL,
    FLT_MIN_NORMAL,
    -0.0,
)
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
FLOAT_TYPES = ("float", "double")
VEHICLE_SYSID = 1
GCS_SYSID, GCS_COMPID = 255, 190

# field-name biases: values that reach the interesting branches (and their edges)
COMMANDS = (
    0, 11, 20, 21, 22, 17, 176, 179, 192, 193, 224, 262, 300, 400, 410, 510, 511, 512, 520, 2500, 65535,
)  # fmt: skip
FRAMES = (*range(22), 99, 255)
NAME_BIASES: dict[str, tuple[int, ...]] = {
    "target_system": (0, VEHICLE_SYSID, VEHICLE_SYSID, 2, 255),
    "target_component": (0, 1, 1, 190, 255),
    "command": COMMANDS,
    "mission_type": (0, 1, 2, 7, 255),
    "frame": FRAMES,
    "coordinate_frame": FRAMES,
    "param_index": (-32768, -2, -1, 0, 1, 5, 32767),
    "seq": (0, 1, 2, 999, 65535),
    "count": (0, 1, 2, 3, 1000, 1001, 65535),
    "current": (0, 1, 2, 255),
    "param_type": (0, 1, 2, 5, 6, 9, 10, 11, 255),
    "req_stream_id": (0, 1, 2, 3, 6, 10, 11, 12, 255),
    "base_mode": (0, 1, 128, 129, 255),
    "type": (0, 6, 255),
}
INTERESTING_PARAMS = (b"MIS_TAKEOFF_ALT", b"MPC_XY_VEL_MAX", b"COM_DISARM_LAND", b"NAV_RCL_ACT", b"", b"\xff" * 16)


# ---- message layout -------------------------------------------------------------------------


@dataclass(frozen=True)
class Field:
    name: str
    type: str  # pymavlink's C type name: "float", "uint8_t", "char", …
    length: int  # 0 for a scalar, else the array (or char string) length


def layout(cls: type) -> list[Field]:
    """The fields of a pymavlink message class in constructor order."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # type: ignore[attr-defined]
    return [Field(n, t, lengths[n]) for n, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]  # type: ignore[attr-defined]


def message_classes(dialect: ModuleType = development) -> list[type]:
    """Every message class of the dialect, by id (deterministic order)."""
    return [dialect.mavlink_map[k] for k in sorted(dialect.mavlink_map)]


def float_fields(cls: type) -> list[Field]:
    return [f for f in layout(cls) if f.type in FLOAT_TYPES]


def default_value(f: Field) -> Any:
    if f.type == "char":
        return b""
    zero: Any = 0.0 if f.type in FLOAT_TYPES else 0
    if f.name == "target_system":
        zero = VEHICLE_SYSID
    elif f.name == "target_component":
        zero = 1
    return [zero] * f.length if f.length else zero


def build(cls: type, **values: Any) -> Message:
    """A message of `cls` with defaults (addressed to our vehicle) and `values` overriding them."""
    args = [values.get(f.name, default_value(f)) for f in layout(cls)]
    return cls(*args)


def with_special(cls: type, f: Field, value: float, *, element: int | None = None, **others: Any) -> Message:
    """`cls` with float field `f` (all of an array, or one `element`) set to `value`."""
    for name in list(others):  # an override meant for a scalar field that is an array in this message
        if name in cls.fieldnames and next(g for g in layout(cls) if g.name == name).length:
            del others[name]
    if f.length:
        v: Any = [0.0] * f.length
        if element is None:
            v = [value] * f.length
        else:
            v[element] = value
    else:
        v = value
    return build(cls, **{**others, f.name: v})


def special_cases(classes: Iterable[type]) -> Iterable[tuple[type, Field, float, int | None]]:
    """Every (class, float field, special value, array element or None) to try."""
    for cls in classes:
        for f in float_fields(cls):
            for value in SPECIAL_FLOATS:
                yield cls, f, value, None
                if f.length:
                    yield cls, f, value, 0


# ---- packing --------------------------------------------------------------------------------


def encoder(dialect: ModuleType = development, system: int = GCS_SYSID, component: int = GCS_COMPID) -> Any:
    mav = dialect.MAVLink(None, srcSystem=system, srcComponent=component)
    mav.WIRE_PROTOCOL_VERSION = "2.0"
    return mav


def pack(msg: Message, mav: Any, *, v1: bool = False) -> bytes | None:
    """The frame of `msg`, or None when pymavlink cannot pack it (a value out of its type)."""
    try:
        return bytes(msg.pack(mav, force_mavlink1=v1))
    except Exception:  # struct.error, ValueError, TypeError: an unpackable combination
        return None


def frame_length(frame: bytes | bytearray, i: int = 0) -> int:
    if frame[i] == MAGIC_V2:
        return 12 + frame[i + 1] + 13 * (frame[i + 2] & 1)
    return 8 + frame[i + 1]


# ---- hypothesis strategies ------------------------------------------------------------------


def float_values(double: bool = False) -> st.SearchStrategy[float]:
    return st.one_of(
        st.sampled_from(SPECIAL_FLOATS),
        st.floats(width=64 if double else 32),
        st.floats(min_value=-1000, max_value=1000, width=32),
        st.sampled_from((0.0, 1.0, -1.0, 0.5, 21196.0, 115.0, 5000.0, 488.0, 47.3977, 8.5456)),
    )


def int_values(f: Field) -> st.SearchStrategy[int]:
    lo, hi = INT_RANGES[f.type]
    edges = [v for v in (lo, hi, 0, 1, -1, lo + 1, hi - 1) if lo <= v <= hi]
    biased = [v for v in NAME_BIASES.get(f.name, ()) if lo <= v <= hi]
    options = [st.sampled_from(edges), st.integers(lo, hi), st.integers(max(lo, -3), min(hi, 30))]
    if biased:
        options = [st.sampled_from(biased), st.sampled_from(biased), *options]
    return st.one_of(options)


def field_values(f: Field) -> st.SearchStrategy[Any]:
    if f.type == "char":
        if f.name == "param_id":
            return st.one_of(st.sampled_from(INTERESTING_PARAMS), st.binary(max_size=f.length))
        return st.binary(max_size=f.length)
    one = float_values(f.type == "double") if f.type in FLOAT_TYPES else int_values(f)
    if f.length:
        return st.one_of(st.lists(one, min_size=f.length, max_size=f.length), one.map(lambda v: [v] * f.length))
    return one


@st.composite
def messages(draw: st.DrawFn, classes: Sequence[type]) -> Message:
    """A message of one of `classes`, every field drawn from its type (biased by name)."""
    cls = draw(st.sampled_from(classes))
    values = {f.name: draw(field_values(f)) for f in layout(cls)}
    return cls(*[values[f.name] for f in layout(cls)])


MUTATIONS = ("flip", "insert", "delete", "truncate", "length", "crc", "msgid", "incompat", "duplicate", "splice")


@st.composite
def mutated(draw: st.DrawFn, frame: bytes) -> tuple[str, bytes]:
    """One mutation of a valid frame: (what, the bytes)."""
    b = bytearray(frame)
    kind = draw(st.sampled_from(MUTATIONS))
    if kind == "flip":
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << draw(st.integers(0, 7))
    elif kind == "insert":
        i = draw(st.integers(0, len(b)))
        b[i:i] = draw(st.binary(min_size=1, max_size=8))
    elif kind == "delete":
        i = draw(st.integers(0, len(b) - 1))
        del b[i : i + draw(st.integers(1, 8))]
    elif kind == "truncate":
        del b[draw(st.integers(0, len(b) - 1)) :]
    elif kind == "length":
        b[1] = draw(st.one_of(st.sampled_from((0, 1, 255, 254)), st.integers(0, 255)))
    elif kind == "crc":
        i = draw(st.sampled_from((-1, -2))) if b[0] == MAGIC_V1 or not b[2] & 1 else draw(st.sampled_from((-14, -15)))
        b[i] ^= draw(st.integers(1, 255))
    elif kind == "msgid" and b[0] == MAGIC_V2:
        b[7:10] = draw(st.sampled_from((b"\xee\xee\x00", b"\xff\xff\xff", b"\x00\x00\x01", b"\x99\x99\x00")))
    elif kind == "msgid":
        b[5] = draw(st.integers(0, 255))
    elif kind == "incompat" and b[0] == MAGIC_V2:
        b[2] = draw(st.sampled_from((1, 2, 0xFE, 0xFF)))
    elif kind == "duplicate":
        b += bytes(b)
    else:  # splice: the head of this frame onto random bytes
        b = b[: draw(st.integers(1, len(b)))] + bytearray(draw(st.binary(max_size=40)))
    return kind, bytes(b)


def garbage(max_size: int = 300) -> st.SearchStrategy[bytes]:
    """Bytes that are not frames: random, runs of start bytes, lone headers."""
    return st.one_of(
        st.binary(max_size=max_size),
        st.binary(max_size=max_size).map(lambda x: bytes(MAGIC_V2 if c & 1 else MAGIC_V1 for c in x)),
        st.sampled_from((bytes([MAGIC_V2]), bytes([MAGIC_V1]), bytes([MAGIC_V2, 255, 0]), bytes([MAGIC_V1, 255]))),
        st.binary(max_size=12).map(lambda x: bytes([MAGIC_V2]) + x),
    )


def decodes_nothing(data: bytes, dialect: ModuleType = development) -> bool:
    """Garbage that holds no verifiable frame of its own (so it cannot add a message)."""
    d = Decoder(dialect=dialect)
    return not d.feed(data) and not d.feed(b"\x00" * 300)


# ---- decoder accounting ---------------------------------------------------------------------


@dataclass
class Accounting:
    """Bytes a decoder consumed, by fate: accepted frames, refused whole frames (verifier), and
    one refusal count per byte otherwise (garbage runs are counted per byte, bad starts per start byte)."""

    fed: int = 0
    accepted: int = 0
    verifier_refused: int = 0
    verifier_refusals: int = 0


class CountingVerifier:
    """Wraps a decoder's `verify` to learn how many bytes its refused frames held."""

    def __init__(self, decoder: Decoder, acc: Accounting) -> None:
        self.inner = decoder.verify
        self.acc = acc
        decoder.verify = self

    def __call__(self, frame: bytearray) -> str | None:
        reason = None if self.inner is None else self.inner(frame)
        if reason is not None:
            self.acc.verifier_refused += len(frame)
            self.acc.verifier_refusals += 1
        return reason


def feed_counted(decoder: Decoder, acc: Accounting, data: bytes) -> list[Message]:
    out = decoder.feed(data)
    acc.fed += len(data)
    acc.accepted += sum(len(m.get_msgbuf()) for m in out)
    return out


def check_decoder_accounting(decoder: Decoder, acc: Accounting, after_decoding: int = 0) -> None:
    """Every byte fed is in an accepted frame, in a whole frame the verifier refused, counted as a
    refusal, or still buffered (an incomplete tail): nothing vanishes uncounted. `after_decoding`:
    refusals of whole decoded frames counted in the same `Rejections` by their consumer."""
    counted = decoder.rejections.total - acc.verifier_refusals - after_decoding
    buffered = len(decoder._buffer)
    total = acc.accepted + acc.verifier_refused + counted + buffered
    assert total == acc.fed, (
        f"byte accounting: fed {acc.fed} = accepted {acc.accepted} + verifier-refused {acc.verifier_refused} "
        f"+ counted {counted} ({dict(decoder.rejected)}) + buffered {buffered} = {total}"
    )
    assert buffered <= 12 + 255 + 13, f"{buffered} bytes buffered: more than one frame's worth"


# ---- invariants on a vehicle ----------------------------------------------------------------


def nonfinite(arrays: dict[str, Any]) -> list[str]:
    bad = []
    for name, a in arrays.items():
        if a is None:
            continue
        arr = np.asarray(a, dtype=float)
        if not np.all(np.isfinite(arr)):
            bad.append(f"{name}={arr.tolist()}")
    return bad


def world_arrays(world: Any, prefix: str = "") -> dict[str, Any]:
    return {
        f"{prefix}state": world.state.array,
        f"{prefix}actuators": world.sim.actuators,
        f"{prefix}outputs": world.sim.output_array,
    }


def stack_arrays(stack: Any, prefix: str = "") -> dict[str, Any]:
    rows = stack.rows
    return {f"{prefix}stack.out": rows.actuators, f"{prefix}stack.state": rows.state, f"{prefix}stack.home": stack.home}


class PackCheck(logging.Handler):
    """Collects the runner's 'cannot pack' errors (a reply we built that the wire refuses)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.errors: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.errors.append(record.getMessage())


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


MAX_DATAGRAM = 65000


class StandaloneRig:
    """One standalone iris on a udpin loopback link, unpaced, and a client socket that talks to it.

    `send(data)` delivers bytes (split into datagrams), `step(n)` steps the vehicle, `replies()`
    drains what it answered (decoded with a fresh `Decoder`), `check()` asserts the invariants.
    `handled` counts the messages that reached the services (after framing and signing)."""

    def __init__(self, *, signing_key: bytes | None = None, setup_links: tuple[int, ...] = ()) -> None:
        from sitl.standalone import Standalone, StandaloneConfig

        port = free_udp_port()
        config = StandaloneConfig(
            links=(f"udpin:127.0.0.1:{port}",), speed=None, signing_key=signing_key, signing_setup_links=setup_links
        )
        self.vehicle = Standalone(("iris",), config=config)
        self.address = ("127.0.0.1", port)
        self.link = self.vehicle.links[0]
        self.pilot = self.vehicle.vehicles[0]
        self.gcs = self.pilot.services
        self.client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client.bind(("127.0.0.1", 0))
        self.client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.client.setblocking(False)
        self.handled: Counter[str] = Counter()
        inner = self.gcs.handle

        def handle(msg: Message, link_id: int, time_us: int) -> list[Any]:
            self.handled[msg.get_type()] += 1
            return inner(msg, link_id, time_us)

        self.gcs.handle = handle
        self.pack_check = PackCheck()
        logging.getLogger("sitl.standalone").addHandler(self.pack_check)
        self._reply_decoder = Decoder(dialect=development)
        self.steps = 0

    def send(self, data: bytes) -> None:
        for i in range(0, len(data), MAX_DATAGRAM):
            self.client.sendto(data[i : i + MAX_DATAGRAM], self.address)

    def send_datagrams(self, datagrams: Iterable[bytes]) -> None:
        for d in datagrams:
            self.client.sendto(d, self.address)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.vehicle.step()
            self.steps += 1

    def replies(self) -> list[Message]:
        out: list[Message] = []
        while True:
            try:
                data = self.client.recv(65536)
            except (BlockingIOError, InterruptedError):
                return out
            out += self._reply_decoder.feed(data)

    def check(self) -> None:
        bad = nonfinite({**world_arrays(self.pilot.world), **stack_arrays(self.pilot.stack)})
        assert not bad, f"non-finite simulation state after {self.steps} steps: {bad}"
        assert not self.pack_check.errors, f"replies that do not pack: {self.pack_check.errors}"
        assert self._reply_decoder.rejections.total == 0, f"we sent bad frames: {self._reply_decoder.rejected}"

    @property
    def rejections(self) -> Counter[str]:
        """Everything refused on this vehicle: framing and signing (the link) and the services."""
        return self.link.rejections.counts + self.gcs.rejections.counts

    def close(self) -> None:
        logging.getLogger("sitl.standalone").removeHandler(self.pack_check)
        self.client.close()
        self.vehicle.close()

    def __enter__(self) -> StandaloneRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---- the lockstep bridge ---------------------------------------------------------------------


class ScriptedPeer:
    """PX4's side of the lockstep link, in process: each `recv` returns the next script entry
    (bytes, or a function of the sim time it answers), each followed — if `answer` — by valid
    controls for the current sim time so lockstep goes on; after the script, the peer is gone."""

    label = "scripted peer"

    def __init__(self, server: Any, script: Sequence[bytes | Callable[[int], bytes]], *, answer: bool = True) -> None:
        from sitl.link.mavlink import Encoder

        self.server = server
        self.script = list(script)
        self.answer = answer
        self.encoder = Encoder(1, 1)
        self.sent = 0
        self.recvs = 0
        self._pending = b""

    def controls(self, time_us: int, values: Sequence[float] | None = None, armed: bool = True) -> bytes:
        c = list(values) if values is not None else [0.6] * 4
        c = (c + [0.0] * 16)[:16]
        msg = common.MAVLink_hil_actuator_controls_message(time_us, c, 129 if armed else 1, 1)
        return self.encoder.pack(msg)

    def send(self, data: bytes) -> None:
        self.sent += len(data)

    def recv(self, timeout: float) -> bytes:
        from sitl.link.transport import PeerGoneError

        t = self.server.world.time_us
        if not self.server.lockstep:  # booting: the first controls start lockstep, the script comes after
            return self.controls(t)
        if self.server._controls_time_us >= t:  # answered already: PX4 waits for the next HIL_SENSOR
            return b""
        self.recvs += 1
        if not self.script:
            raise PeerGoneError("scripted peer: script done")
        entry = self.script.pop(0)
        data = entry(t) if callable(entry) else entry
        if self.answer:
            data += self.controls(t)
        return data

    def close(self) -> None:
        pass


class LockstepRig:
    """A `VehicleServer` (iris) served to a `ScriptedPeer` until the script runs out."""

    def __init__(self, world: Any = None) -> None:
        from sitl.link.lockstep import LockstepConfig, VehicleServer
        from sitl.world import World

        self.world = world or World("iris", 1)
        self.server = VehicleServer(self.world, LockstepConfig(speed=None, stall_timeout_s=0.05), "fuzz")
        self.stop = threading.Event()

    def run(self, script: Sequence[bytes | Callable[[int], bytes]], *, answer: bool = True) -> ScriptedPeer:
        peer = ScriptedPeer(self.server, script, answer=answer)
        self.server.serve(peer, self.stop)
        return peer

    def check(self) -> None:
        bad = nonfinite(world_arrays(self.world))
        assert not bad, f"non-finite simulation state after {self.server.stats.steps} steps: {bad}"

    @property
    def rejections(self) -> Counter[str]:
        return self.server.rejections.counts + self.world.sim.rejections.counts


def timed(fn: Callable[[], Any], limit_s: float, what: str) -> Any:
    """Run `fn`; fail when it took longer than `limit_s` of wall time (a hang caught late is still caught)."""
    t0 = time.monotonic()
    out = fn()
    took = time.monotonic() - t0
    assert took < limit_s, f"{what} took {took:.2f} s (limit {limit_s} s)"
    return out


@dataclass
class Tally:
    """What a fuzz run tried and what happened, for the report table."""

    cases: int = 0
    frames: int = 0
    refused: Counter[str] = field(default_factory=Counter)
    crashes: int = 0
    nans: int = 0
    seconds: float = 0.0


def f32(x: float) -> float:
    """x as the wire's float32 carries it."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])
