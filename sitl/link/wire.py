"""MAVLink frames packed from and unpacked to arrays by compiled code, byte for byte pymavlink's.

Why: pymavlink builds a message object, a header object and several bytearrays for every frame
(≈ 5.5 µs to pack one HIL_SENSOR, ≈ 6.5 µs to decode one HIL_ACTUATOR_CONTROLS), and the PX4
lockstep loop does that 250+ times per sim second per vehicle. Here a numba kernel writes a frame
into a preallocated buffer, or reads one, with no message object: ≈ 3× faster, and what is left is
mostly numba's per-call argument dispatch (`tools/bench_wire.py` measures both, and the split).

    sensor = wire.HilSensorFrame()                  # once: preallocates, compiles or loads its kernel
    frame = sensor.pack(encoder.mav, t, accel, gyro, mag, hpa, diff_hpa, alt_m, temp_c, fields)
    for msg in decoder.feed_fast(data, wire.UNPACKERS):   # HIL_ACTUATOR_CONTROLS → HilActuatorControls
        ...

Nothing of a message's layout is typed in by hand: `layout(cls)` derives it at import from the
pymavlink message class — the struct format of its payload (wire order, `ordered_fieldnames`),
`fieldnames` (the constructor's order: values are given in that order here too), `crc_extra` and
id. The layout is a kernel *argument*, never a compile-time constant, so a kernel loaded from the
on-disk cache cannot keep the layout of an older pymavlink.

Values are converted as pymavlink's `struct.pack` converts them:

- float fields: rounded to float32 (round to nearest); NaN and ±inf pass through; a finite value
  that overflows float32 raises OverflowError, as struct does; ints are accepted as struct takes them;
- integer fields: ints within the field's type pack exactly; out of range (a negative unsigned, a
  uint8 of 256, …) raises struct.error, as pymavlink does — the callers clamp and round before, so
  a range error is a bug to hear about, never a value to wrap; a float (even 3.0) raises struct.error;
- 64-bit fields take 0 … 2**63 − 1 (int64 at the kernel's boundary): a larger int raises
  OverflowError from numba's argument conversion (pymavlink would take up to 2**64 − 1; a µs sim
  clock needs 292,000 years to get there). An error never advances the link's sequence.

Frames are MAVLink 2 only, with trailing-zero truncation of the payload: the links send nothing
else (the v20 dialects pack MAVLink 2 unless `force_mavlink1`, which no link passes). The decoder
accepts MAVLink 1 input, so `unpack_hil_actuator_controls` reads both; a truncated MAVLink 2
payload is zero-extended, as the spec (and pymavlink) do.

A packer's `pack(link, …)` takes the pymavlink `MAVLink` object the link already packs its other
messages with (`sitl.link.mavlink.Encoder.mav`, or the standalone runner's per-link packers): it
reads `srcSystem`, `srcComponent`, `seq` and `signing` from it and advances `seq` (as
`Encoder.pack` does), so fast and pymavlink frames share one gap-free sequence; when the link
signs (`sitl.link.signing.sign_outgoing`), the frame is signed as pymavlink signs it and the
signing timestamp advances by one.
"""

from __future__ import annotations

import inspect
import re
import struct
from collections.abc import Callable
from functools import cache
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import common as mavlink

from sitl.link.frame import CRC_LEN, HEADER_V1, HEADER_V2, MAGIC_V1, MAGIC_V2, SIGNATURE_LEN, SIGNED
from sitl.link.signing import sign_frame
from sitl.model.jit import njit

Array = npt.NDArray[np.float64]


# field kinds (a column of the layout table): the struct format codes MAVLink payloads use
U8, I8, U16, I16, U32, I32, U64, I64, F32, F64 = range(10)
_KINDS = {"B": U8, "b": I8, "H": U16, "h": I16, "I": U32, "i": I32, "Q": U64, "q": I64, "f": F32, "d": F64}

# reasons a kernel refuses a value; a kernel returns −((slot + 1) · 8 + reason), slot −1 the header
ERR_RANGE, ERR_OVERFLOW, ERR_NOT_INT, ERR_SHORT = 1, 2, 3, 4
# what the unpacker says of a frame
OK, BAD_CRC, BAD_FRAME = 0, 1, 2


# ---- layouts, from pymavlink ---------------------------------------------------------------


class Layout(NamedTuple):
    """Where every value of one message goes on the wire, derived from its pymavlink class.

    `table` (int64) row 0 is (message id, crc_extra, payload size); row 1 + s is
    (kind, payload offset, size) of slot s, slots in constructor order with arrays flattened."""

    message_class: type
    name: str
    msg_id: int
    crc_extra: int
    size: int
    fields: tuple[tuple[str, int], ...]  # (name, element count), constructor order
    defaults: tuple[Any, ...]  # the constructor's defaults of the trailing fields
    slot_names: tuple[str, ...]
    table: npt.NDArray[np.int64]


@cache
def layout(message_class: type) -> Layout:
    """The layout of a pymavlink message class (its struct format is the definition)."""
    fmt = message_class.unpacker.format  # type: ignore[attr-defined]
    if not fmt.startswith("<"):
        raise ValueError(f"{message_class.__name__}: not a little-endian struct format: {fmt!r}")
    tokens = re.findall(r"(\d*)([a-zA-Z])", fmt[1:])
    ordered = message_class.ordered_fieldnames  # type: ignore[attr-defined]
    if len(tokens) != len(ordered):
        raise ValueError(f"{message_class.__name__}: {len(tokens)} struct fields for {len(ordered)} names")
    wire: dict[str, tuple[int, int, int, int]] = {}  # name → kind, count, offset, element size
    offset = 0
    for name, (count, code) in zip(ordered, tokens, strict=True):
        if code not in _KINDS:
            raise ValueError(f"{message_class.__name__}.{name}: struct code {code!r} (strings are not packed here)")
        n = int(count or 1)
        size = struct.calcsize("<" + code)
        wire[name] = (_KINDS[code], n, offset, size)
        offset += n * size
    if offset != message_class.unpacker.size:  # type: ignore[attr-defined]
        raise ValueError(f"{message_class.__name__}: fields cover {offset} of {message_class.unpacker.size} bytes")  # type: ignore[attr-defined]
    rows = [(message_class.id, message_class.crc_extra, offset)]  # type: ignore[attr-defined]
    fields, names = [], []
    for name in message_class.fieldnames:  # type: ignore[attr-defined]
        kind, n, off, size = wire[name]
        fields.append((name, n))
        for j in range(n):
            rows.append((kind, off + j * size, size))
            names.append(f"{name}[{j}]" if n > 1 else name)
    params = inspect.signature(message_class).parameters.values()
    defaults = tuple(p.default for p in params if p.default is not inspect.Parameter.empty)
    return Layout(
        message_class,
        message_class.msgname,  # type: ignore[attr-defined]
        message_class.id,  # type: ignore[attr-defined]
        message_class.crc_extra,  # type: ignore[attr-defined]
        offset,
        tuple(fields),
        defaults,
        tuple(names),
        np.array(rows, dtype=np.int64),
    )


# ---- compiled pieces -----------------------------------------------------------------------


def _crc_update(crc: int, byte: int) -> int:
    """MAVLink's X.25 byte update as its reference code writes it (`crc_accumulate`)."""
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


# the update is linear: crc' = (crc >> 8) ^ T[(crc ^ byte) & 0xFF], T[x] the update of 0 by x
CRC_TABLE = np.array([_crc_update(0, x) for x in range(256)], dtype=np.int32)


def _crc_slices(count: int) -> npt.NDArray[np.int32]:
    """Row k: the CRC, from 0, of byte x followed by k zero bytes (row 0 is `CRC_TABLE`)."""
    rows = [CRC_TABLE]
    for _ in range(count - 1):
        rows.append((rows[-1] >> 8) ^ CRC_TABLE[rows[-1] & 0xFF])
    return np.array(rows, dtype=np.int32)  # signed, as the CRC: no unsigned promotion; 8 KiB


# eight bytes at a time ("slicing-by-8"): by linearity, the CRC after bytes b0…b7 is the XOR of
# each byte's row for the bytes after it, the CRC's own two bytes folded into b0 and b1
CRC_SLICES = _crc_slices(8)


@njit
def _crc_byte(crc: Any, byte: Any) -> Any:
    """`_crc_update` by one table lookup (`CRC_TABLE`) instead of its five shifts."""
    return (crc >> 8) ^ CRC_TABLE[(crc ^ byte) & 0xFF]


@njit
def x25crc(data: Any, start: Any, stop: Any, crc: Any = 0xFFFF) -> Any:
    """CRC-16/MCRF4XX ("X.25" in MAVLink) of data[start:stop], continued from `crc`: eight
    independent lookups per eight bytes (`CRC_SLICES`) instead of a chain of eight, then byte by byte."""
    t = CRC_SLICES
    k = start
    while k + 8 <= stop:
        x = crc ^ (np.int64(data[k]) | (np.int64(data[k + 1]) << 8))
        crc = (t[7, x & 0xFF] ^ t[6, x >> 8] ^ t[5, np.int64(data[k + 2])] ^ t[4, np.int64(data[k + 3])]
               ^ t[3, np.int64(data[k + 4])] ^ t[2, np.int64(data[k + 5])] ^ t[1, np.int64(data[k + 6])]
               ^ t[0, np.int64(data[k + 7])])  # fmt: skip
        k += 8
    for j in range(k, stop):
        crc = _crc_byte(crc, np.int64(data[j]))
    return crc


@njit
def _write(out: Any, p: Any, bits: Any, size: Any) -> None:
    """The low `size` bytes of `bits` at out[p:], little-endian; unrolled per size (the compiler
    does not unroll a loop whose length is only known at run time)."""
    out[p] = bits & 0xFF
    if size >= 2:
        out[p + 1] = (bits >> 8) & 0xFF
        if size >= 4:
            out[p + 2] = (bits >> 16) & 0xFF
            out[p + 3] = (bits >> 24) & 0xFF
            if size == 8:
                out[p + 4] = (bits >> 32) & 0xFF
                out[p + 5] = (bits >> 40) & 0xFF
                out[p + 6] = (bits >> 48) & 0xFF
                out[p + 7] = (bits >> 56) & 0xFF


@njit
def _in_range(kind: int, x: Any) -> bool:
    if kind == U8:
        return 0 <= x <= 255
    if kind == I8:
        return -128 <= x <= 127
    if kind == U16:
        return 0 <= x <= 65535
    if kind == I16:
        return -32768 <= x <= 32767
    if kind == U32:
        return 0 <= x <= 4294967295
    if kind == I32:
        return -2147483648 <= x <= 2147483647
    if kind == U64:
        return x >= 0
    return not (x > 0 and np.int64(x) < 0)  # I64: a uint64 beyond int64 does not fit


@njit
def _put(out: Any, base: int, table: Any, s: int, x: Any) -> int:
    """Write value x into slot s of the payload at out[base:]; 0, or the refusal's code."""
    kind = table[s + 1, 0]
    p = base + table[s + 1, 1]
    if kind == F32:
        v = np.float64(x)
        y = np.float32(v)
        if np.isinf(y) and not np.isinf(v):
            return (s + 1) * 8 + ERR_OVERFLOW
        _write(out, p, np.int64(y.view(np.uint32)), 4)
        return 0
    if kind == F64:
        _write(out, p, np.float64(x).view(np.int64), 8)
        return 0
    if isinstance(x, (float, np.float32, np.float64)):
        return (s + 1) * 8 + ERR_NOT_INT
    if not _in_range(kind, x):
        return (s + 1) * 8 + ERR_RANGE
    _write(out, p, np.int64(x), table[s + 1, 2])
    return 0


@njit
def _first(e: int, code: int) -> int:
    return e if e else code


@njit
def _finish(out: Any, table: Any, seq: int, system: int, component: int, signed: bool) -> int:
    """Header, trailing-zero truncation and CRC of the payload written at out[10:]; the frame's
    length, or −code."""
    if not (0 <= seq <= 255 and 0 <= system <= 255 and 0 <= component <= 255):
        return -ERR_RANGE
    base = HEADER_V2
    n = table[0, 2]
    while n > 1 and out[base + n - 1] == 0:
        n -= 1
    msg_id = table[0, 0]
    out[0] = MAGIC_V2
    out[1] = n
    out[2] = SIGNED if signed else 0
    out[3] = 0
    out[4] = seq
    out[5] = system
    out[6] = component
    out[7] = msg_id & 0xFF
    out[8] = (msg_id >> 8) & 0xFF
    out[9] = (msg_id >> 16) & 0xFF
    crc = _crc_byte(x25crc(out, 1, base + n, 0xFFFF), table[0, 1])
    out[base + n] = crc & 0xFF
    out[base + n + 1] = crc >> 8
    return base + n + CRC_LEN


@njit
def _pack_slots(out: Any, table: Any, fv: Any, iv: Any, is_float: Any, seq: int, system: int,
                component: int, signed: bool) -> int:  # fmt: skip
    """Any message: slot s takes fv[s] if is_float[s], else iv[s]."""
    base = HEADER_V2
    e = 0
    for s in range(table.shape[0] - 1):
        e = _first(e, _put(out, base, table, s, fv[s]) if is_float[s] else _put(out, base, table, s, iv[s]))
    if e:
        return -e
    return _finish(out, table, seq, system, component, signed)


@njit
def _put_array(out: Any, base: int, table: Any, s: int, values: Any, n: int) -> int:
    if values.shape[0] < n:
        return (s + 1) * 8 + ERR_SHORT
    e = 0
    for j in range(n):
        e = _first(e, _put(out, base, table, s + j, values[j]))
    return e


@njit
def hil_sensor_kernel(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                time_usec: int, accel: Any, gyro: Any, mag: Any, abs_pressure: float, diff_pressure: float,
                pressure_alt: float, temperature: float, fields_updated: int, id_: int) -> int:  # fmt: skip
    """HIL_SENSOR into out[0:], as `HilSensorFrame.pack`; public so that a kernel packing several
    frames in one call (`sitl.link.hil`) uses this one definition. The frame's length, or −code."""
    b = HEADER_V2
    e = _put(out, b, table, 0, time_usec)
    e = _first(e, _put_array(out, b, table, 1, accel, 3))
    e = _first(e, _put_array(out, b, table, 4, gyro, 3))
    e = _first(e, _put_array(out, b, table, 7, mag, 3))
    e = _first(e, _put(out, b, table, 10, abs_pressure))
    e = _first(e, _put(out, b, table, 11, diff_pressure))
    e = _first(e, _put(out, b, table, 12, pressure_alt))
    e = _first(e, _put(out, b, table, 13, temperature))
    e = _first(e, _put(out, b, table, 14, fields_updated))
    e = _first(e, _put(out, b, table, 15, id_))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def hil_gps_kernel(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                   time_usec: int, fix_type: int, lat: int, lon: int, alt: int, eph: int, epv: int, vel: int,
                   vn: int, ve: int, vd: int, cog: int, satellites_visible: int, id_: int,
                   yaw: int) -> int:  # fmt: skip
    b = HEADER_V2
    e = _put(out, b, table, 0, time_usec)
    e = _first(e, _put(out, b, table, 1, fix_type))
    e = _first(e, _put(out, b, table, 2, lat))
    e = _first(e, _put(out, b, table, 3, lon))
    e = _first(e, _put(out, b, table, 4, alt))
    e = _first(e, _put(out, b, table, 5, eph))
    e = _first(e, _put(out, b, table, 6, epv))
    e = _first(e, _put(out, b, table, 7, vel))
    e = _first(e, _put(out, b, table, 8, vn))
    e = _first(e, _put(out, b, table, 9, ve))
    e = _first(e, _put(out, b, table, 10, vd))
    e = _first(e, _put(out, b, table, 11, cog))
    e = _first(e, _put(out, b, table, 12, satellites_visible))
    e = _first(e, _put(out, b, table, 13, id_))
    e = _first(e, _put(out, b, table, 14, yaw))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def hil_state_quaternion_kernel(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                          time_usec: int, attitude_quaternion: Any, rollspeed: float, pitchspeed: float,
                          yawspeed: float, lat: int, lon: int, alt: int, vx: int, vy: int, vz: int, ind_airspeed: int,
                          true_airspeed: int, xacc: int, yacc: int, zacc: int) -> int:  # fmt: skip
    """HIL_STATE_QUATERNION into out[0:], as `HilStateQuaternionFrame.pack` (public as
    `hil_sensor_kernel` is). The frame's length, or −code."""
    b = HEADER_V2
    e = _put(out, b, table, 0, time_usec)
    e = _first(e, _put_array(out, b, table, 1, attitude_quaternion, 4))
    e = _first(e, _put(out, b, table, 5, rollspeed))
    e = _first(e, _put(out, b, table, 6, pitchspeed))
    e = _first(e, _put(out, b, table, 7, yawspeed))
    e = _first(e, _put(out, b, table, 8, lat))
    e = _first(e, _put(out, b, table, 9, lon))
    e = _first(e, _put(out, b, table, 10, alt))
    e = _first(e, _put(out, b, table, 11, vx))
    e = _first(e, _put(out, b, table, 12, vy))
    e = _first(e, _put(out, b, table, 13, vz))
    e = _first(e, _put(out, b, table, 14, ind_airspeed))
    e = _first(e, _put(out, b, table, 15, true_airspeed))
    e = _first(e, _put(out, b, table, 16, xacc))
    e = _first(e, _put(out, b, table, 17, yacc))
    e = _first(e, _put(out, b, table, 18, zacc))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def _heartbeat(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
               type_: int, autopilot: int, base_mode: int, custom_mode: int, system_status: int,
               mavlink_version: int) -> int:  # fmt: skip
    b = HEADER_V2
    e = _put(out, b, table, 0, type_)
    e = _first(e, _put(out, b, table, 1, autopilot))
    e = _first(e, _put(out, b, table, 2, base_mode))
    e = _first(e, _put(out, b, table, 3, custom_mode))
    e = _first(e, _put(out, b, table, 4, system_status))
    e = _first(e, _put(out, b, table, 5, mavlink_version))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def _time_and_six(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                  time_boot_ms: int, a: float, b_: float, c: float, d: float, e_: float, f: float) -> int:  # fmt: skip
    """ATTITUDE and LOCAL_POSITION_NED: a uint32 time and six floats."""
    b = HEADER_V2
    e = _put(out, b, table, 0, time_boot_ms)
    e = _first(e, _put(out, b, table, 1, a))
    e = _first(e, _put(out, b, table, 2, b_))
    e = _first(e, _put(out, b, table, 3, c))
    e = _first(e, _put(out, b, table, 4, d))
    e = _first(e, _put(out, b, table, 5, e_))
    e = _first(e, _put(out, b, table, 6, f))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def _attitude_quaternion(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                         time_boot_ms: int, q1: float, q2: float, q3: float, q4: float, rollspeed: float,
                         pitchspeed: float, yawspeed: float, repr_offset_q: Any) -> int:  # fmt: skip
    b = HEADER_V2
    e = _put(out, b, table, 0, time_boot_ms)
    e = _first(e, _put(out, b, table, 1, q1))
    e = _first(e, _put(out, b, table, 2, q2))
    e = _first(e, _put(out, b, table, 3, q3))
    e = _first(e, _put(out, b, table, 4, q4))
    e = _first(e, _put(out, b, table, 5, rollspeed))
    e = _first(e, _put(out, b, table, 6, pitchspeed))
    e = _first(e, _put(out, b, table, 7, yawspeed))
    e = _first(e, _put_array(out, b, table, 8, repr_offset_q, 4))
    return -e if e else _finish(out, table, seq, system, component, signed)


@njit
def _global_position_int(out: Any, table: Any, seq: int, system: int, component: int, signed: bool,
                         time_boot_ms: int, lat: int, lon: int, alt: int, relative_alt: int, vx: int, vy: int,
                         vz: int, hdg: int) -> int:  # fmt: skip
    b = HEADER_V2
    e = _put(out, b, table, 0, time_boot_ms)
    e = _first(e, _put(out, b, table, 1, lat))
    e = _first(e, _put(out, b, table, 2, lon))
    e = _first(e, _put(out, b, table, 3, alt))
    e = _first(e, _put(out, b, table, 4, relative_alt))
    e = _first(e, _put(out, b, table, 5, vx))
    e = _first(e, _put(out, b, table, 6, vy))
    e = _first(e, _put(out, b, table, 7, vz))
    e = _first(e, _put(out, b, table, 8, hdg))
    return -e if e else _finish(out, table, seq, system, component, signed)


# ---- packers -------------------------------------------------------------------------------


class FramePacker:
    """MAVLink 2 frames of one message type, for any link: the link's state is an argument of
    every call, so one packer serves every link and vehicle of a thread (its buffer is reused:
    one packer per thread). `pack_fields` takes any message's values in the constructor's order;
    the subclasses' `pack` take one message's values straight into a compiled kernel of its own,
    since per-call overhead (numba's argument dispatch, Python) is most of a frame's cost."""

    def __init__(self, message_class: type) -> None:
        self.layout = layout(message_class)
        self._table = self.layout.table
        self._buf = np.zeros(HEADER_V2 + self.layout.size + CRC_LEN, dtype=np.uint8)
        n = len(self.layout.slot_names)
        self._fv = np.zeros(n)
        self._iv = np.zeros(n, dtype=np.int64)
        self._is_float = np.zeros(n, dtype=np.bool_)

    def pack_fields(self, link: mavlink.MAVLink, *values: Any) -> bytes:
        """Values as pymavlink's constructor takes them (sequences for array fields, trailing
        defaults may be left out); slower than a typed `pack`, for any message without strings."""
        fields, defaults = self.layout.fields, self.layout.defaults
        missing = len(fields) - len(values)
        if not 0 <= missing <= len(defaults):
            raise TypeError(f"{self.layout.name}: {len(values)} values for {len(fields)} fields")
        if missing:
            values += defaults[len(defaults) - missing :]
        s = 0
        for (name, count), value in zip(fields, values, strict=True):
            items = [value] if count == 1 else list(value)
            if len(items) != count:
                raise struct.error(f"{self.layout.name}.{name}: {len(items)} values for {count} elements")
            for item in items:
                is_float = isinstance(item, float | np.floating)
                self._is_float[s] = is_float
                if is_float:
                    self._fv[s] = item
                else:
                    self._iv[s] = item  # an int beyond int64 raises OverflowError here
                s += 1
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _pack_slots(self._buf, self._table, self._fv, self._iv, self._is_float, seq, link.srcSystem,
                        link.srcComponent, signed)  # fmt: skip
        return self._frame(link, seq, signed, n)

    def _frame(self, link: mavlink.MAVLink, seq: int, signed: bool, n: int) -> bytes:
        """The packed frame (signed when the link signs), the link's sequence advanced; or the
        refusal raised, the sequence left as it was."""
        if n < 0:
            raise self._error(-n)
        link.seq = (seq + 1) & 0xFF
        frame = self._buf[:n].tobytes()
        if signed:
            signing = link.signing
            stamp = signing.timestamp
            signing.timestamp = stamp + 1
            return sign_frame(frame, signing.secret_key, signing.link_id, stamp)
        return frame

    def _error(self, code: int) -> Exception:
        slot, reason = divmod(code, 8)
        name = self.layout.name
        what = "header: seq, system and component ids" if slot == 0 else self.layout.slot_names[slot - 1]
        if reason == ERR_OVERFLOW:
            return OverflowError(f"{name}.{what}: float too large to pack with f format")
        if reason == ERR_NOT_INT:
            return struct.error(f"{name}.{what}: required argument is not an integer")
        if reason == ERR_SHORT:
            return ValueError(f"{name}.{what}: the array has fewer elements than the field")
        kind = int(self._table[slot, 0]) if slot else U8
        return struct.error(f"{name}.{what}: value out of range for {_KIND_NAMES[kind]}")

    def _warm(self, kernel: Callable[..., int], *args: Any) -> None:
        """Compile (or load from the cache) this packer's kernel now, not inside a running clock."""
        if kernel(self._buf, self._table, 0, 1, 1, False, *args) < 0:
            raise RuntimeError(f"{self.layout.name}: the warm-up frame did not pack")


_KIND_NAMES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64", "float", "double")
_ZERO3 = np.zeros(3)
_ZERO4 = np.zeros(4)


class HilSensorFrame(FramePacker):
    """HIL_SENSOR (107): PX4's clock and IMU, the lockstep loop's every-step frame."""

    def __init__(self, message_class: type = mavlink.MAVLink_hil_sensor_message) -> None:
        super().__init__(message_class)
        self._warm(hil_sensor_kernel, 0, _ZERO3, _ZERO3, _ZERO3, 0.0, 0.0, 0.0, 0.0, 0, 0)

    def pack(self, link: mavlink.MAVLink, time_usec: int, accel: Array, gyro: Array, mag: Array,
             abs_pressure: float, diff_pressure: float, pressure_alt: float, temperature: float,
             fields_updated: int, id: int = 0) -> bytes:  # fmt: skip
        """accel, gyro, mag: 1-D float64 arrays of 3 (m/s², rad/s, gauss)."""
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = hil_sensor_kernel(self._buf, self._table, seq, link.srcSystem, link.srcComponent, signed,
                        time_usec, accel, gyro, mag, abs_pressure, diff_pressure, pressure_alt, temperature,
                        fields_updated, id)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class HilGpsFrame(FramePacker):
    """HIL_GPS (113), fields as `sitl.sensors.gps.to_mavlink_fields` gives them."""

    def __init__(self, message_class: type = mavlink.MAVLink_hil_gps_message) -> None:
        super().__init__(message_class)
        self._warm(hil_gps_kernel, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def pack(self, link: mavlink.MAVLink, time_usec: int, fix_type: int, lat: int, lon: int, alt: int, eph: int,
             epv: int, vel: int, vn: int, ve: int, vd: int, cog: int, satellites_visible: int, id: int = 0,
             yaw: int = 0) -> bytes:  # fmt: skip
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = hil_gps_kernel(self._buf, self._table, seq, link.srcSystem, link.srcComponent, signed,
                           time_usec, fix_type, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, satellites_visible,
                           id, yaw)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class HilStateQuaternionFrame(FramePacker):
    """HIL_STATE_QUATERNION (115): ground truth for PX4."""

    def __init__(self, message_class: type = mavlink.MAVLink_hil_state_quaternion_message) -> None:
        super().__init__(message_class)
        self._warm(hil_state_quaternion_kernel, 0, _ZERO4, 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def pack(self, link: mavlink.MAVLink, time_usec: int, attitude_quaternion: Array, rollspeed: float,
             pitchspeed: float, yawspeed: float, lat: int, lon: int, alt: int, vx: int, vy: int, vz: int,
             ind_airspeed: int, true_airspeed: int, xacc: int, yacc: int, zacc: int) -> bytes:  # fmt: skip
        """attitude_quaternion: a 1-D float64 array of 4 (w, x, y, z)."""
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = hil_state_quaternion_kernel(self._buf, self._table, seq, link.srcSystem, link.srcComponent,
                                  signed, time_usec, attitude_quaternion, rollspeed, pitchspeed,
                                  yawspeed, lat, lon, alt, vx, vy, vz, ind_airspeed, true_airspeed, xacc, yacc,
                                  zacc)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class HeartbeatFrame(FramePacker):
    """HEARTBEAT (0)."""

    def __init__(self, message_class: type = mavlink.MAVLink_heartbeat_message) -> None:
        super().__init__(message_class)
        self._warm(_heartbeat, 0, 0, 0, 0, 0, 3)

    def pack(self, link: mavlink.MAVLink, type: int, autopilot: int, base_mode: int, custom_mode: int,
             system_status: int, mavlink_version: int = 3) -> bytes:  # fmt: skip
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _heartbeat(self._buf, self._table, seq, link.srcSystem, link.srcComponent, signed,
                       type, autopilot, base_mode, custom_mode, system_status, mavlink_version)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class AttitudeFrame(FramePacker):
    """ATTITUDE (30)."""

    def __init__(self, message_class: type = mavlink.MAVLink_attitude_message) -> None:
        super().__init__(message_class)
        self._warm(_time_and_six, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def pack(self, link: mavlink.MAVLink, time_boot_ms: int, roll: float, pitch: float, yaw: float,
             rollspeed: float, pitchspeed: float, yawspeed: float) -> bytes:  # fmt: skip
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _time_and_six(self._buf, self._table, seq, link.srcSystem, link.srcComponent, signed,
                          time_boot_ms, roll, pitch, yaw, rollspeed, pitchspeed, yawspeed)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class LocalPositionNedFrame(FramePacker):
    """LOCAL_POSITION_NED (32)."""

    def __init__(self, message_class: type = mavlink.MAVLink_local_position_ned_message) -> None:
        super().__init__(message_class)
        self._warm(_time_and_six, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def pack(self, link: mavlink.MAVLink, time_boot_ms: int, x: float, y: float, z: float, vx: float, vy: float,
             vz: float) -> bytes:  # fmt: skip
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _time_and_six(self._buf, self._table, seq, link.srcSystem, link.srcComponent, signed,
                          time_boot_ms, x, y, z, vx, vy, vz)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class AttitudeQuaternionFrame(FramePacker):
    """ATTITUDE_QUATERNION (31)."""

    def __init__(self, message_class: type = mavlink.MAVLink_attitude_quaternion_message) -> None:
        super().__init__(message_class)
        self._warm(_attitude_quaternion, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _ZERO4)

    def pack(self, link: mavlink.MAVLink, time_boot_ms: int, q1: float, q2: float, q3: float, q4: float,
             rollspeed: float, pitchspeed: float, yawspeed: float, repr_offset_q: Array = _ZERO4) -> bytes:  # fmt: skip
        """repr_offset_q: a 1-D float64 array of 4 (zeros, the default, truncate away)."""
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _attitude_quaternion(self._buf, self._table, seq, link.srcSystem, link.srcComponent,
                                 signed, time_boot_ms, q1, q2, q3, q4, rollspeed, pitchspeed, yawspeed,
                                 repr_offset_q)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


class GlobalPositionIntFrame(FramePacker):
    """GLOBAL_POSITION_INT (33)."""

    def __init__(self, message_class: type = mavlink.MAVLink_global_position_int_message) -> None:
        super().__init__(message_class)
        self._warm(_global_position_int, 0, 0, 0, 0, 0, 0, 0, 0, 0)

    def pack(self, link: mavlink.MAVLink, time_boot_ms: int, lat: int, lon: int, alt: int, relative_alt: int,
             vx: int, vy: int, vz: int, hdg: int) -> bytes:  # fmt: skip
        seq = link.seq
        signed = link.signing.sign_outgoing
        n = _global_position_int(self._buf, self._table, seq, link.srcSystem, link.srcComponent,
                                 signed, time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz,
                                 hdg)  # fmt: skip
        if n < 0 or signed:
            return self._frame(link, seq, signed, n)
        link.seq = (seq + 1) & 0xFF  # the common case inline: a call less per frame (≈ 0.2 µs)
        return self._buf[:n].tobytes()


# ---- HIL_ACTUATOR_CONTROLS in --------------------------------------------------------------


@njit
def _check_frame(frame: Any, msg_id: Any, crc_extra: Any) -> tuple[Any, Any, Any]:
    """(status, header length, payload length) of one whole MAVLink 1 or 2 frame: the header as
    `sitl.link.frame.header` reads it, in compiled form for the unpackers."""
    n = len(frame)
    if n < HEADER_V1 + CRC_LEN:
        return BAD_FRAME, 0, 0
    magic = frame[0]
    if magic == MAGIC_V2:
        if n < HEADER_V2 + CRC_LEN:
            return BAD_FRAME, 0, 0
        h = HEADER_V2
        mid = np.int64(frame[7]) | (np.int64(frame[8]) << 8) | (np.int64(frame[9]) << 16)
        tail = SIGNATURE_LEN if frame[2] & SIGNED else 0
    elif magic == MAGIC_V1:
        h = HEADER_V1
        mid = np.int64(frame[5])
        tail = 0
    else:
        return BAD_FRAME, 0, 0
    mlen = np.int64(frame[1])
    if n != h + mlen + CRC_LEN + tail or mid != msg_id:
        return BAD_FRAME, 0, 0
    crc = _crc_byte(x25crc(frame, 1, h + mlen, 0xFFFF), crc_extra)
    if crc != (np.int64(frame[h + mlen]) | (np.int64(frame[h + mlen + 1]) << 8)):
        return BAD_CRC, 0, 0
    return OK, h, mlen


@njit
def _get_bits(frame: Any, base: Any, mlen: Any, table: Any, s: Any) -> Any:
    """Slot s's bytes, little-endian; bytes past a truncated payload read as zero."""
    off, size = table[s + 1, 1], table[s + 1, 2]
    v = np.int64(0)
    for j in range(size - 1, -1, -1):
        k = off + j
        v = (v << 8) | (np.int64(frame[base + k]) if k < mlen else np.int64(0))
    return v


@njit
def _get_float(frame: Any, base: int, mlen: int, table: Any, s: int) -> float:
    bits = _get_bits(frame, base, mlen, table, s)
    if table[s + 1, 0] == F32:
        return np.float64(np.uint32(bits).view(np.float32))
    return np.int64(bits).view(np.float64)


@njit
def _hil_actuator_controls(frame: Any, table: Any, controls: Any) -> tuple[int, Any, int, Any]:
    status, h, mlen = _check_frame(frame, table[0, 0], table[0, 1])
    if status != OK:
        return status, np.uint64(0), 0, np.uint64(0)
    time_usec = np.uint64(_get_bits(frame, h, mlen, table, 0))
    for j in range(controls.shape[0]):
        controls[j] = _get_float(frame, h, mlen, table, 1 + j)
    mode = _get_bits(frame, h, mlen, table, 17)
    flags = np.uint64(_get_bits(frame, h, mlen, table, 18))
    return OK, time_usec, mode, flags


# what `take_hil_actuator_controls` says of one read
TAKEN, FUTURE, NON_FINITE, NOT_ONE_FRAME = 0, 1, 2, 3


@njit
def take_hil_actuator_controls(data: Any, table: Any, controls: Any, held: Any, now_us: int) -> tuple[int, Any, int]:
    """The lockstep loop's usual read in one call: when `data` is exactly one whole unsigned
    MAVLink 2 HIL_ACTUATOR_CONTROLS frame whose CRC holds — what the hardened splitter
    (`sitl.link.mavlink.Decoder`), starting empty and with no verifier, would frame and pass as
    that one message — its 16 controls go to `controls` and, unless its `time_usec` is after
    `now_us` (FUTURE) or one of the first len(held) controls is not finite (NON_FINITE), to `held`
    too (TAKEN). `table` is `HIL_ACTUATOR_CONTROLS_TABLE`. Returns (status, time_usec as a
    uint64, mode); NOT_ONE_FRAME (nothing written to `held`) for any other bytes, which the caller
    gives to the splitter, so every refusal is still counted there (and, whatever the bytes, when
    `held` is longer than the message's 16 controls). A kernel the caller calls itself: a Python
    wrapper would cost as much as the work."""
    n = len(data)
    if n < HEADER_V2 + CRC_LEN or data[0] != MAGIC_V2 or data[2] != 0 or held.shape[0] > controls.shape[0]:
        return NOT_ONE_FRAME, np.uint64(0), 0
    mlen = np.int64(data[1])
    if not 0 < mlen <= table[0, 2] or n != HEADER_V2 + mlen + CRC_LEN:
        return NOT_ONE_FRAME, np.uint64(0), 0
    status, time_usec, mode, _ = _hil_actuator_controls(data, table, controls)
    if status != OK:
        return NOT_ONE_FRAME, np.uint64(0), 0
    if time_usec >> np.uint64(63) or np.int64(time_usec) > now_us:
        return FUTURE, time_usec, mode
    for j in range(held.shape[0]):
        if not np.isfinite(controls[j]):
            return NON_FINITE, time_usec, mode
    for j in range(held.shape[0]):
        held[j] = controls[j]
    return TAKEN, time_usec, mode


class FrameError(ValueError):
    """A frame the fast unpacker refuses; the text says "CRC" for a bad CRC, as pymavlink's does."""


class HilActuatorControls(NamedTuple):
    """HIL_ACTUATOR_CONTROLS (93) as the lockstep loop uses it; answers `get_type()` and
    `get_msgId()` like a pymavlink message, so a handler can take both."""

    time_usec: int
    controls: Array  # 16, float32 values widened to float64
    mode: int
    flags: int

    def get_type(self) -> str:
        return "HIL_ACTUATOR_CONTROLS"

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's name)
        return HIL_ACTUATOR_CONTROLS


HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_HAC = layout(mavlink.MAVLink_hil_actuator_controls_message)
_HAC_CONTROLS = dict(_HAC.fields)["controls"]
HIL_ACTUATOR_CONTROLS_TABLE = _HAC.table  # its fields' layout, `take_hil_actuator_controls`' `table`
if [name for name, _ in _HAC.fields] != ["time_usec", "controls", "mode", "flags"]:  # the kernel's slot order
    raise ImportError(f"pymavlink's HIL_ACTUATOR_CONTROLS fields changed: {_HAC.fields}")


_new_tuple = tuple.__new__


def unpack_hil_actuator_controls(frame: bytes | bytearray) -> HilActuatorControls:
    """One whole HIL_ACTUATOR_CONTROLS frame (MAVLink 1 or 2, signed or not; the signature is the
    caller's to verify) → its values, without a pymavlink object; FrameError if the CRC fails or
    the bytes are not such a frame."""
    controls = np.empty(_HAC_CONTROLS)
    status, time_usec, mode, flags = _hil_actuator_controls(frame, _HAC.table, controls)
    if status != OK:
        raise FrameError("invalid MAVLink CRC in HIL_ACTUATOR_CONTROLS" if status == BAD_CRC else
                         "not a whole HIL_ACTUATOR_CONTROLS frame")  # fmt: skip
    return _new_tuple(HilActuatorControls, (time_usec, controls, mode, flags))  # NamedTuple's __new__ costs 0.4 µs


# message id → fast unpacker: what `sitl.link.mavlink.Decoder.feed_fast` takes
UNPACKERS: dict[int, Callable[[bytearray], HilActuatorControls]] = {HIL_ACTUATOR_CONTROLS: unpack_hil_actuator_controls}

PACKERS: tuple[Callable[[], FramePacker], ...] = (
    HilSensorFrame, HilGpsFrame, HilStateQuaternionFrame, HeartbeatFrame, AttitudeFrame, AttitudeQuaternionFrame,
    GlobalPositionIntFrame, LocalPositionNedFrame,
)  # fmt: skip


def warm_up() -> None:
    """Compile (or load) every kernel of this module now: before a clock starts."""
    for packer in PACKERS:
        packer()
    frame = mavlink.MAVLink_hil_actuator_controls_message(0, [0.0] * 16, 0, 0).pack(mavlink.MAVLink(None))
    unpack_hil_actuator_controls(bytearray(frame))
    unpack_hil_actuator_controls(bytes(frame))
    take_hil_actuator_controls(bytes(frame), _HAC.table, np.zeros(_HAC_CONTROLS), np.zeros(4), 0)
    FramePacker(mavlink.MAVLink_attitude_message).pack_fields(mavlink.MAVLink(None), 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


__all__ = [
    "PACKERS",
    "UNPACKERS",
    "AttitudeFrame",
    "AttitudeQuaternionFrame",
    "FrameError",
    "FramePacker",
    "GlobalPositionIntFrame",
    "HeartbeatFrame",
    "HilActuatorControls",
    "HilGpsFrame",
    "HilSensorFrame",
    "HilStateQuaternionFrame",
    "Layout",
    "LocalPositionNedFrame",
    "hil_gps_kernel",
    "hil_sensor_kernel",
    "hil_state_quaternion_kernel",
    "layout",
    "take_hil_actuator_controls",
    "unpack_hil_actuator_controls",
    "warm_up",
    "x25crc",
]
