"""The compiled MAVLink fast path (sitl.link.wire) against pymavlink, byte for byte.

pymavlink is the reference: every fast frame must equal `msg.pack(mav)` of the same values from
the same (system, component, seq, signing) — or both must refuse the values with the same error.
"""

from __future__ import annotations

import random
import struct
from collections.abc import Callable
from typing import Any

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import given, settings
from pymavlink.dialects.v20 import common, development

from sitl.link import wire
from sitl.link.mavlink import Decoder
from sitl.link.signing import Verifier, key_from_passphrase, now_timestamp, sign_outgoing

M = common
F32_MAX = float(np.finfo(np.float32).max)
F32_TINY = float(np.finfo(np.float32).tiny)
F32_DENORM = float(np.float32(1.4e-45))
ULP_AT_MAX = 2.0**104
INT_RANGES = {
    wire.U8: (0, 255),
    wire.I8: (-128, 127),
    wire.U16: (0, 65535),
    wire.I16: (-32768, 32767),
    wire.U32: (0, 2**32 - 1),
    wire.I32: (-(2**31), 2**31 - 1),
    wire.U64: (0, 2**63 - 1),  # the fast path's documented limit (int64 at the kernel's boundary)
    wire.I64: (-(2**63), 2**63 - 1),
}
LINKS = [(1, 1), (0, 0), (255, 255), (1, 51), (42, 190), (1, 1)]


def nan_with(bits: int) -> float:
    return struct.unpack("<d", struct.pack("<Q", 0x7FF0000000000000 | bits))[0]


FLOAT_SPECIALS = [
    0.0, -0.0, float("nan"), -float("nan"), nan_with(1), nan_with(0x8000000000001 | (1 << 63)),
    nan_with(0x0123456789ABC), float("inf"), -float("inf"), F32_MAX, -F32_MAX, F32_TINY, -F32_TINY, F32_DENORM,
    F32_DENORM / 2, F32_DENORM * 0.51, 1e-50, F32_MAX + ULP_AT_MAX / 2 - 2.0**80,  # rounds down to FLT_MAX
    F32_MAX + ULP_AT_MAX / 2,  # halfway to 2**128: rounds to even, i.e. overflows (struct raises)
    1e39, -1e300, 1.0 + 2.0**-24, 1.0 + 3 * 2.0**-24, 16777217.0, 0.1, -9.80665, 1013.25,
]  # fmt: skip


def random_float(rng: np.random.Generator) -> float:
    r = rng.random()
    if r < 0.3:
        return FLOAT_SPECIALS[rng.integers(len(FLOAT_SPECIALS))]
    if r < 0.5:
        return 0.0  # zeros, so trailing fields truncate
    if r < 0.53:  # any double bit pattern (finite ones mostly overflow float32: both sides refuse them)
        return struct.unpack("<d", rng.bytes(8))[0]
    return float(rng.normal() * 10.0 ** rng.integers(-8, 9))


def random_int(rng: np.random.Generator, kind: int) -> int:
    lo, hi = INT_RANGES[kind]
    r = rng.random()
    if r < 0.3:
        return [lo, hi, 0, 1, max(lo, -1), hi - 1][rng.integers(6)]
    if r < 0.5:
        return 0
    return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if kind != wire.U64 else np.uint64))


def random_values(rng: np.random.Generator, layout: wire.Layout, zeros_from: int | None = None) -> list[Any]:
    """Constructor-order values of one message (arrays as float64 arrays); every slot from
    `zeros_from` on is zero (so the payload's tail truncates)."""
    values: list[Any] = []
    s = 0
    for _, count in layout.fields:
        items = []
        for _ in range(count):
            kind = int(layout.table[s + 1, 0])
            zero = zeros_from is not None and s >= zeros_from
            if kind in (wire.F32, wire.F64):
                items.append(0.0 if zero else random_float(rng))
            else:
                items.append(0 if zero else random_int(rng, kind))
            s += 1
        values.append(items[0] if count == 1 else np.array(items))
    return values


def fast_args(packer: wire.FramePacker, values: list[Any]) -> list[Any]:
    """The typed `pack`'s arguments for constructor-order values (HIL_SENSOR takes 3-vectors)."""
    if isinstance(packer, wire.HilSensorFrame):
        return [values[0], np.array(values[1:4]), np.array(values[4:7]), np.array(values[7:10]), *values[10:]]
    return values


def outcome(fn: Callable[[], bytes]) -> bytes | type[BaseException]:
    try:
        return fn()
    except (struct.error, OverflowError, ValueError) as e:
        return type(e)


def links(system: int, component: int, dialect: Any = common) -> tuple[Any, Any]:
    return (
        dialect.MAVLink(None, srcSystem=system, srcComponent=component),
        dialect.MAVLink(None, srcSystem=system, srcComponent=component),
    )


def reference(ref: Any, cls: type, values: list[Any]) -> bytes:
    """pymavlink's frame, with the sequence advanced as every link of ours advances it."""
    args = [v.tolist() if isinstance(v, np.ndarray) else v for v in values]
    frame = bytes(cls(*args).pack(ref))
    ref.seq = (ref.seq + 1) % 256
    return frame


PACKERS = {cls: cls() for cls in wire.PACKERS}


@pytest.mark.parametrize("packer_class", wire.PACKERS, ids=lambda c: c.__name__)
def test_every_frame_is_pymavlinks(packer_class: type[wire.FramePacker]) -> None:
    packer = PACKERS[packer_class]
    lay = packer.layout
    cls = lay.message_class
    rng = np.random.default_rng(lay.msg_id)
    ref, fast = links(1, 1)
    ref.seq = fast.seq = int(rng.integers(256))
    n_slots = len(lay.slot_names)
    has_floats = any(int(kind) in (wire.F32, wire.F64) for kind in lay.table[1:, 0])
    packed = refused = 0
    seqs = set()
    for k in range(5000):  # every sequence number, wrapping, on several (system, component)
        if packed == 400:
            break
        system, component = LINKS[packed * len(LINKS) // 400]
        ref.srcSystem = fast.srcSystem = system
        ref.srcComponent = fast.srcComponent = component
        values = random_values(rng, lay, zeros_from=int(rng.integers(n_slots + 1)) if k % 3 == 0 else None)
        seq = fast.seq
        expected = outcome(lambda v=values: reference(ref, cls, v))
        got = outcome(lambda v=values: packer.pack(fast, *fast_args(packer, v)))  # type: ignore[attr-defined]
        assert got == expected, (k, values)
        if isinstance(got, bytes):
            packed += 1
            seqs.add(seq)
            assert fast.seq == (seq + 1) % 256
            generic = links(system, component)[1]
            generic.seq = seq
            assert packer.pack_fields(generic, *values) == got
        else:
            refused += 1
            assert fast.seq == seq  # a refused frame takes no sequence number
        assert fast.seq == ref.seq
    assert packed == 400 and len(seqs) == 256
    assert (refused > 0) == has_floats  # FLOAT_SPECIALS' overflowing floats: refused by both


def test_truncation_keeps_one_byte_and_matches_pymavlink() -> None:
    ref, fast = links(1, 1)
    packer = PACKERS[wire.LocalPositionNedFrame]
    frame = packer.pack(fast, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert frame == reference(ref, M.MAVLink_local_position_ned_message, [0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert frame[1] == 1  # an all-zero payload still carries one byte (the spec and pymavlink)
    frame = packer.pack(fast, 0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0)  # −0.0 is not zero bytes: nothing truncates
    assert frame[1] == 28
    assert frame == reference(ref, M.MAVLink_local_position_ned_message, [0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0])


def test_the_same_packers_serve_the_development_dialect() -> None:
    """Ground-station links pack with pymavlink's `development` dialect: same layouts there."""
    for packer_class in wire.PACKERS:
        lay = PACKERS[packer_class].layout
        other = wire.layout(development.mavlink_map[lay.msg_id])
        assert (other.crc_extra, other.fields, other.size) == (lay.crc_extra, lay.fields, lay.size)
        assert np.array_equal(other.table, lay.table)
    ref, fast = links(3, 1, development)
    frame = PACKERS[wire.AttitudeFrame].pack(fast, 123, 0.1, -0.2, 3.0, 0.0, 0.5, 0.0)
    assert frame == reference(ref, development.MAVLink_attitude_message, [123, 0.1, -0.2, 3.0, 0.0, 0.5, 0.0])


def test_out_of_range_values_are_refused_as_pymavlink_refuses_them() -> None:
    """Integers beyond their field raise struct.error (pymavlink: struct.error), floats for an
    integer field too, finite floats beyond float32 raise OverflowError (pymavlink: the same);
    an int beyond int64 raises OverflowError where pymavlink still packs a uint64 up to 2**64 − 1."""
    ref, fast = links(1, 1)
    gpi = PACKERS[wire.GlobalPositionIntFrame]
    good = [1000, 473977418, 85455939, 488000, 10000, -1, 2, 3, 35999]
    cls = M.MAVLink_global_position_int_message
    for slot, (lo, hi) in enumerate(INT_RANGES[int(gpi.layout.table[s + 1, 0])] for s in range(9)):
        for bad in (lo - 1, hi + 1):
            values = list(good)
            values[slot] = bad
            with pytest.raises(struct.error):
                cls(*values).pack(ref)
            with pytest.raises(struct.error, match=gpi.layout.slot_names[slot]):
                gpi.pack(fast, *values)
    values = list(good)
    values[5] = 1.0  # a float in an int16 field
    with pytest.raises(struct.error):
        cls(*values).pack(ref)
    with pytest.raises(struct.error, match="not an integer"):
        gpi.pack(fast, *values)
    with pytest.raises(OverflowError):
        M.MAVLink_attitude_message(0, 1e39, 0, 0, 0, 0, 0).pack(ref)
    with pytest.raises(OverflowError):
        PACKERS[wire.AttitudeFrame].pack(fast, 0, 1e39, 0.0, 0.0, 0.0, 0.0, 0.0)
    fast.srcSystem = 256
    with pytest.raises(struct.error, match="header"):
        PACKERS[wire.AttitudeFrame].pack(fast, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    fast.srcSystem = 1
    assert fast.seq == 0  # nothing refused took a sequence number
    big = 2**63
    M.MAVLink_hil_gps_message(big, *[0] * 12).pack(ref)  # pymavlink takes a uint64 this large
    with pytest.raises(OverflowError):
        PACKERS[wire.HilGpsFrame].pack(fast, big, *[0] * 12)
    with pytest.raises(ValueError, match="fewer elements"):
        PACKERS[wire.HilSensorFrame].pack(fast, 0, np.zeros(2), np.zeros(3), np.zeros(3), 0.0, 0.0, 0.0, 0.0, 0, 0)


def test_ints_in_float_fields_pack_as_struct_packs_them() -> None:
    ref, fast = links(1, 1)
    frame = PACKERS[wire.AttitudeFrame].pack(fast, 5, 1, -2, 0, 3, 0, 16777217)
    assert frame == reference(ref, M.MAVLink_attitude_message, [5, 1, -2, 0, 3, 0, 16777217])


def test_numpy_scalars_and_row_views_pack_as_their_python_values() -> None:
    """What the simulator hands over: numpy scalars, and rows of (n, 3) arrays."""
    ref, fast = links(1, 1)
    frame = PACKERS[wire.AttitudeFrame].pack(
        fast, np.uint32(7), np.float32(0.1), np.float64(-0.2), np.float32(np.nan), np.int64(2), 0.0, True
    )
    expected = [7, float(np.float32(0.1)), -0.2, float(np.float32(np.nan)), 2, 0.0, 1]
    assert frame == reference(ref, M.MAVLink_attitude_message, expected)
    rows = np.random.default_rng(3).normal(size=(5, 3))
    frame = PACKERS[wire.HilSensorFrame].pack(fast, 99, rows[1], rows[2], rows[4], 1013.25, 0.0, 12.0, 15.0, 0x1BFF)
    values = [99, *rows[1].tolist(), *rows[2].tolist(), *rows[4].tolist(), 1013.25, 0.0, 12.0, 15.0, 0x1BFF, 0]
    assert frame == reference(ref, M.MAVLink_hil_sensor_message, values)


@pytest.mark.parametrize("packer_class", wire.PACKERS, ids=lambda c: c.__name__)
def test_signed_frames_are_pymavlinks(packer_class: type[wire.FramePacker]) -> None:
    packer = PACKERS[packer_class]
    lay = packer.layout
    rng = np.random.default_rng(1000 + lay.msg_id)
    key = key_from_passphrase("wire")
    ref, fast = links(7, 1)
    stamp = now_timestamp()
    for mav in (ref, fast):
        sign_outgoing(mav, key, 3)
        mav.signing.timestamp = stamp
    verifier = Verifier(key)
    frames = 0
    while frames < 20:
        values = random_values(rng, lay, zeros_from=len(lay.slot_names) // 2 if frames % 2 else None)
        expected = outcome(lambda v=values: reference(ref, lay.message_class, v))
        got = outcome(lambda v=values: packer.pack(fast, *fast_args(packer, v)))  # type: ignore[attr-defined]
        assert got == expected
        assert fast.signing.timestamp == ref.signing.timestamp
        if isinstance(got, bytes):
            assert got[2] == 0x01 and verifier.check(got) is None
            frames += 1
    assert fast.signing.timestamp == stamp + 20


def test_crc_is_pymavlinks_x25() -> None:
    """Every start and lengths around the eight-byte slices, and a CRC continued from another."""
    rng = random.Random(5)
    for n in (0, 1, 2, 3, 7, 8, 9, 15, 16, 17, 64, 300):
        data = bytes(rng.randrange(256) for _ in range(n + 3))
        array = np.frombuffer(data, np.uint8)
        for start in range(4):
            stop = min(start + n, len(data))
            assert wire.x25crc(array, start, stop) == M.x25crc(data[start:stop]).crc
        head = M.x25crc(data[:2]).crc
        assert wire.x25crc(array, 2, len(data), head) == M.x25crc(data).crc


# ---- HIL_ACTUATOR_CONTROLS in ---------------------------------------------------------------


def controls_frame(rng: np.random.Generator, kind: str, seq: int = 0) -> bytes:
    """A HIL_ACTUATOR_CONTROLS frame by pymavlink: kind "v2", "v1", "signed" or "cut" (a MAVLink
    2 payload cut anywhere, header length and CRC redone: the receiver must zero-extend it)."""
    with np.errstate(over="ignore"):  # beyond float32: inf, as a float32 sender would have it
        controls = [float(np.float32(random_float(rng))) if rng.random() < 0.7 else 0.0 for _ in range(16)]
    if rng.random() < 0.3:
        controls[8:] = [0.0] * 8
    time_usec = int(rng.integers(0, 2**64, dtype=np.uint64)) if rng.random() < 0.5 else int(rng.integers(0, 2**40))
    flags = int(rng.integers(0, 2**64, dtype=np.uint64)) if rng.random() < 0.5 else 0
    mode = int(rng.integers(256)) if rng.random() < 0.7 else 0
    mav = M.MAVLink(None, srcSystem=int(rng.integers(256)), srcComponent=int(rng.integers(256)))
    mav.seq = seq
    if kind == "signed":
        sign_outgoing(mav, key_from_passphrase("px4"), 1)
    msg = M.MAVLink_hil_actuator_controls_message(time_usec, controls, mode, flags)
    frame = bytes(msg.pack(mav, force_mavlink1=kind == "v1"))
    if kind == "cut":
        n = int(rng.integers(1, frame[1] + 1))
        head = bytearray(frame[:10])
        head[1] = n
        body = bytes(head) + frame[10 : 10 + n]
        crc = M.x25crc(body[1:])
        crc.accumulate(bytes([M.MAVLink_hil_actuator_controls_message.crc_extra]))
        frame = body + struct.pack("<H", crc.crc)
    return frame


def bits(x: float) -> int:
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def same_controls(fast: wire.HilActuatorControls, msg: Any) -> bool:
    return (
        fast.time_usec == msg.time_usec
        and fast.mode == msg.mode
        and fast.flags == msg.flags
        and fast.controls.dtype == np.float64
        and [bits(c) for c in fast.controls.tolist()] == [bits(c) for c in msg.controls]
    )


@pytest.mark.parametrize("kind", ["v2", "v1", "signed", "cut"])
def test_the_unpacker_reads_what_pymavlink_reads(kind: str) -> None:
    rng = np.random.default_rng({"v2": 1, "v1": 2, "signed": 3, "cut": 4}[kind])
    parser = M.MAVLink(None)
    lengths = set()
    for k in range(400):
        frame = controls_frame(rng, kind, seq=k % 256)
        lengths.add(frame[1])
        msg = parser.decode(bytearray(frame))
        for as_bytes in (bytearray(frame), frame):
            assert same_controls(wire.unpack_hil_actuator_controls(as_bytes), msg), (kind, frame.hex())
    assert (kind == "v1") == (lengths == {81})  # MAVLink 1 never truncates; the others do, to various lengths


def test_the_unpacker_refuses_what_pymavlink_refuses() -> None:
    rng = np.random.default_rng(9)
    frame = bytearray(controls_frame(rng, "v2"))
    frame[12] ^= 0x01
    with pytest.raises(Exception, match="CRC"):
        M.MAVLink(None).decode(bytearray(frame))
    with pytest.raises(wire.FrameError, match="CRC"):
        wire.unpack_hil_actuator_controls(frame)
    other = bytes(M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(M.MAVLink(None)))
    for bad in (other, bytes(frame[:-1]), b"", b"\xfd\x01"):
        with pytest.raises(wire.FrameError, match="not a whole"):
            wire.unpack_hil_actuator_controls(bad)


def stream_piece(rng: np.random.Generator, k: int) -> bytes:
    r = rng.random()
    if r < 0.45:
        return controls_frame(rng, ["v2", "v1", "signed", "cut"][int(rng.integers(4))], seq=k % 256)
    if r < 0.55:  # a controls frame with a bad CRC, or a bit flipped anywhere
        frame = bytearray(controls_frame(rng, "v2"))
        frame[int(rng.integers(len(frame)))] ^= 1 << int(rng.integers(8))
        return bytes(frame)
    if r < 0.7:
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        msg = M.MAVLink_command_long_message(1, 51, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, 4000, 0, 0, 0, 0, 0)
        if rng.random() < 0.5:
            msg = M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)
        return bytes(msg.pack(mav, force_mavlink1=bool(rng.random() < 0.3)))
    if r < 0.8:  # a header announcing more than comes
        return bytes(controls_frame(rng, "v2")[: int(rng.integers(1, 30))])
    return rng.bytes(int(rng.integers(1, 40)))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.booleans(), st.booleans())
def test_feed_fast_refuses_and_keeps_exactly_what_feed_does(seed: int, accept_v1: bool, signed: bool) -> None:
    """Two decoders on one stream (good, corrupted, truncated, cut-off, MAVLink 1 and signed
    frames among garbage, in random chunks): the fast one counts every refusal as the other,
    and yields the same frames, HIL_ACTUATOR_CONTROLS as records with the same values."""
    rng = np.random.default_rng(seed)
    stream = b"".join(stream_piece(rng, k) for k in range(40))
    key = key_from_passphrase("px4")
    verifiers = Verifier(key), Verifier(key)
    slow = Decoder(accept_v1=accept_v1, verify=verifiers[0].check if signed else None)
    fast = Decoder(accept_v1=accept_v1, verify=verifiers[1].check if signed else None)
    got_slow: list[Any] = []
    got_fast: list[Any] = []
    i = 0
    while i < len(stream):
        n = int(rng.integers(1, 200))  # chunks of any size, as sockets deliver
        got_slow += slow.feed(stream[i : i + n])
        got_fast += fast.feed_fast(stream[i : i + n], wire.UNPACKERS)
        i += n
    assert fast.rejected == slow.rejected
    assert verifiers[1].rejections.counts == verifiers[0].rejections.counts  # the signature check runs as before
    assert (fast.received, fast.buffered) == (slow.received, slow.buffered)
    assert len(got_fast) == len(got_slow)
    for f, s in zip(got_fast, got_slow, strict=True):
        assert f.get_type() == s.get_type()
        if isinstance(f, wire.HilActuatorControls):
            assert same_controls(f, s)
        else:
            assert f.get_msgbuf() == s.get_msgbuf()


def with_incompat_flags(frame: bytes, flags: int) -> bytes:
    """A MAVLink 2 frame with other incompat flags and its CRC made right again (a well-formed
    frame the splitter must still drop: it implements no flag but "signed")."""
    body = bytearray(frame[:-2])
    body[2] = flags
    crc = M.x25crc(bytes(body[1:]))
    crc.accumulate(bytes([M.MAVLink_hil_actuator_controls_message.crc_extra]))
    return bytes(body) + struct.pack("<H", crc.crc)


def test_take_hil_actuator_controls_takes_exactly_the_one_frame_reads_the_splitter_passes() -> None:
    """`take_hil_actuator_controls` against the splitter: it takes a read (TAKEN, FUTURE or
    NON_FINITE, with pymavlink's values) exactly when a fresh Decoder frames it as one unsigned
    MAVLink 2 HIL_ACTUATOR_CONTROLS with nothing refused or left over; any other read (signed,
    MAVLink 1, corrupted, cut off, two frames, garbage, other messages) is NOT_ONE_FRAME and
    leaves the held controls as they were, for the splitter to count."""
    rng = np.random.default_rng(13)
    parser = M.MAVLink(None)
    statuses: dict[int, int] = {}
    for k in range(3000):
        piece = stream_piece(rng, k)
        if rng.random() < 0.1:
            piece += stream_piece(rng, k + 1)  # two pieces in one read
        elif rng.random() < 0.05:
            piece = with_incompat_flags(controls_frame(rng, "v2"), int(rng.integers(2, 256)))
        now_us = int(rng.integers(0, 2**40)) if rng.random() < 0.5 else 2**62
        decoder = Decoder()
        msgs = decoder.feed(piece)
        one = (
            len(msgs) == 1 and msgs[0].get_type() == "HIL_ACTUATOR_CONTROLS" and not decoder.rejected
            and not decoder.buffered and piece[0] == 0xFD and piece[2] == 0
        )  # fmt: skip
        controls, held = np.full(16, -1.0), np.full(4, -2.0)
        status, time_usec, mode = wire.take_hil_actuator_controls(
            piece, wire.HIL_ACTUATOR_CONTROLS_TABLE, controls, held, now_us
        )
        statuses[status] = statuses.get(status, 0) + 1
        if not one:
            assert status == wire.NOT_ONE_FRAME, piece.hex()
            assert held.tolist() == [-2.0] * 4
            continue
        msg = parser.decode(bytearray(piece))
        assert (time_usec, mode) == (msg.time_usec, msg.mode)
        assert [bits(c) for c in controls.tolist()] == [bits(c) for c in msg.controls]
        if msg.time_usec > now_us:
            assert status == wire.FUTURE
        elif not all(np.isfinite(msg.controls[:4])):
            assert status == wire.NON_FINITE
        else:
            assert status == wire.TAKEN
            assert [bits(c) for c in held.tolist()] == [bits(c) for c in msg.controls[:4]]
            continue
        assert held.tolist() == [-2.0] * 4
    assert min(statuses.get(s, 0) for s in (wire.TAKEN, wire.FUTURE, wire.NON_FINITE, wire.NOT_ONE_FRAME)) >= 20
