"""NumPy's PCG64 and its ziggurat standard normal, compiled: every vehicle's block in one call.

Why a copy of NumPy's job: each noise channel of each vehicle has its own `numpy.random.Generator`
(`Streams`), and refilling N of them is N Python calls of ~1-2 µs whatever the block size: at
N = 10,000 that was 39 % of the batch step. Here the same generator runs inside one kernel over all
N vehicles. NumPy stays the definition: `streams_state` takes each generator's state as NumPy seeded
it, the kernels below reproduce `Generator.standard_normal` bit for bit (the tests compare them over
every branch of the ziggurat), so the bits of every run are what they were with NumPy drawing.

PCG64 (O'Neill 2014; numpy/random/src/pcg64/pcg64.h): a 128-bit LCG, state ← state·M + inc, whose
output is the XSL-RR permutation rotr64(hi ⊕ lo, hi >> 58) of the new state. The state is kept as
(hi, lo) uint64 pairs; the step is LLVM's 128-bit arithmetic (`_lcg_128`). The draws are inlined
into the kernels that take them (a call per draw, with the state through memory, was half its cost).
The normal is NumPy's 256-layer ziggurat (`random_standard_normal` in
numpy/random/src/distributions/distributions.c, Marsaglia & Tsang 2000), tables in
`sitl.sensors.ziggurat_tables`.

A state row is (state hi, state lo, inc hi, inc lo), uint64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from sitl.model.batch import over_rows
from sitl.model.jit import njit, njit_inlined
from sitl.sensors.ziggurat_tables import FI_DOUBLE, KI_DOUBLE, WI_DOUBLE, ZIGGURAT_NOR_INV_R, ZIGGURAT_NOR_R

MULTIPLIER_HI = np.uint64(0x2360ED051FC65DA4)  # PCG_DEFAULT_MULTIPLIER_128
MULTIPLIER_LO = np.uint64(0x4385DF649FCCF645)
MASK64 = (1 << 64) - 1
U58 = np.uint64(58)
U63 = np.uint64(63)
U11 = np.uint64(11)
U8 = np.uint64(8)
U1 = np.uint64(1)
U255 = np.uint64(0xFF)
MANTISSA52 = np.uint64(0x000FFFFFFFFFFFFF)
TO_DOUBLE = 1.0 / 9007199254740992.0  # 2⁻⁵³


def streams_state(generators: Sequence[np.random.Generator]) -> np.ndarray:
    """(N, 4) uint64 state rows of N PCG64 generators, as NumPy seeded (or last left) them."""
    rows = np.empty((len(generators), 4), dtype=np.uint64)
    for i, g in enumerate(generators):
        state = g.bit_generator.state
        if state["bit_generator"] != "PCG64":
            raise ValueError(f"a PCG64 generator is needed, got {state['bit_generator']}")
        s, inc = int(state["state"]["state"]), int(state["state"]["inc"])
        rows[i] = (s >> 64, s & MASK64, inc >> 64, inc & MASK64)
    return rows


@intrinsic
def _lcg_128(typingctx, hi, lo, multiplier_hi, multiplier_lo, increment_hi, increment_lo):  # type: ignore[no-untyped-def]
    """(hi, lo) of (hi, lo)·(multiplier) + (increment) mod 2¹²⁸, as LLVM's own 128-bit integers: one
    64×64→128 multiply and two 64-bit ones (what NumPy's `pcg64.h` does with `__uint128_t`)."""
    u64 = types.uint64
    signature = types.UniTuple(u64, 2)(u64, u64, u64, u64, u64, u64)

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        i128, i64 = ir.IntType(128), ir.IntType(64)
        shift = ir.Constant(i128, 64)

        def join(high, low):  # type: ignore[no-untyped-def]
            return builder.or_(builder.shl(builder.zext(high, i128), shift), builder.zext(low, i128))

        state = builder.add(builder.mul(join(args[0], args[1]), join(args[2], args[3])), join(args[4], args[5]))
        new_hi = builder.trunc(builder.lshr(state, shift), i64)
        return context.make_tuple(builder, sig.return_type, (new_hi, builder.trunc(state, i64)))

    return signature, codegen


@njit_inlined
def next_uint64(row):
    """Step the LCG (mod 2¹²⁸) and return the XSL-RR output of the new state (pcg64_next64)."""
    new_hi, new_lo = _lcg_128(row[0], row[1], MULTIPLIER_HI, MULTIPLIER_LO, row[2], row[3])
    row[0], row[1] = new_hi, new_lo
    value = new_hi ^ new_lo
    rotation = new_hi >> U58
    return (value >> rotation) | (value << ((U63 + U1 - rotation) & U63))


@njit_inlined
def next_double(row):
    """A uniform on [0, 1) from the top 53 bits (pcg64_next_double)."""
    return float(next_uint64(row) >> U11) * TO_DOUBLE


@njit_inlined
def _candidate(row):
    """One ziggurat candidate from the next draw: (its layer, its magnitude bits, x)."""
    r = next_uint64(row)
    idx = r & U255
    r = r >> U8
    rabs = (r >> U1) & MANTISSA52
    x = float(rabs) * WI_DOUBLE[idx]
    if r & U1:
        x = -x
    return idx, rabs, x


@njit_inlined
def standard_normal(row):
    """One N(0, 1) draw, NumPy's ziggurat (`random_standard_normal`) step for step: the usual
    case (the candidate inside its layer's box, 98.8 %) here, inlined into the caller; the rest in
    `_ziggurat_rest`, compiled once."""
    idx, rabs, x = _candidate(row)
    if rabs < KI_DOUBLE[idx]:
        return x
    return _ziggurat_rest(row, idx, rabs, x)


@njit
def _ziggurat_rest(row, idx, rabs, x):
    """`standard_normal` after a candidate x (layer idx, magnitude bits rabs) fell outside its
    box: the tail or wedge test, then new candidates until one is taken, as NumPy's loop goes on."""
    while True:
        if idx == 0:
            while True:
                xx = -ZIGGURAT_NOR_INV_R * np.log1p(-next_double(row))
                yy = -np.log1p(-next_double(row))
                if yy + yy > xx * xx:
                    if (rabs >> U8) & U1:
                        return -(ZIGGURAT_NOR_R + xx)
                    return ZIGGURAT_NOR_R + xx
        elif (FI_DOUBLE[idx - U1] - FI_DOUBLE[idx]) * next_double(row) + FI_DOUBLE[idx] < np.exp(-0.5 * x * x):
            return x
        idx, rabs, x = _candidate(row)
        if rabs < KI_DOUBLE[idx]:
            return x


def fill_standard_normal(rows: np.ndarray, out: np.ndarray) -> None:
    """out[i] ← the next out[i].size draws of generator i, in C order (what
    `Generator.standard_normal(out=out[i])` writes): rows (M, 4), out (M, K); split across the
    core's threads when M is large (each generator's draws are its own, however split)."""
    over_rows(_fill, rows.shape[0], rows, out)


@njit
def _fill(rows, out, start, stop):
    """`fill_standard_normal` for generators start…stop−1."""
    for i in range(start, stop):
        row = rows[i]
        target = out[i]
        for k in range(target.shape[0]):
            target[k] = standard_normal(row)
