"""Arrays handed to a kernel as one table of their addresses, shapes and strides.

numba unboxes every array argument of every call from Python (about 40–60 ns each, more for a
tuple of them), so a kernel that takes forty long-lived arrays costs microseconds before it does
anything: at N = 1 that was most of a world step. An `ArrayTable` describes such arrays once, one
int64 row each (address, shape, strides in bytes, up to four dimensions); the kernel is handed
the one table and rebuilds each array with `view(table, row, dtype, ndim)`, which is a few loads,
not an unboxing. The table keeps its arrays alive; a caller rebuilds it whenever one of them is
replaced (a reset), and `check` guards the dtype and dimensions each row is read as.

Only long-lived arrays belong here: arrays that change with every call (a command, a new sample's
output) stay ordinary arguments.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

MAX_DIMS = 4
COLUMNS = 1 + 2 * MAX_DIMS  # address, shape…, strides…


class ArrayTable:
    """The rows `view` reads, for `arrays` in order, each checked against `layout`: (dtype, ndim)
    or (dtype, ndim, "C") for a row read by `contiguous_view`, which must be C-contiguous."""

    def __init__(self, arrays: Sequence[np.ndarray], layout: Sequence[tuple[Any, ...]]) -> None:
        if len(arrays) != len(layout):
            raise ValueError(f"{len(arrays)} arrays for a layout of {len(layout)}")
        self.arrays = list(arrays)  # kept alive as long as the table is
        self.layout = tuple(layout)
        self.table = np.zeros((len(arrays), COLUMNS), dtype=np.int64)
        for k, array in enumerate(arrays):
            self.replace(k, array)

    def replace(self, k: int, array: np.ndarray) -> None:
        """Row k describes `array` from now on (a replaced array: the old one may be freed)."""
        dtype, ndim, *contiguous = self.layout[k]
        if array.dtype != dtype or array.ndim != ndim or (contiguous and not array.flags.c_contiguous):
            want = f"a {ndim}-d {np.dtype(dtype)}{' C-contiguous' if contiguous else ''} array"
            got = f"{array.ndim}-d {array.dtype}{'' if array.flags.c_contiguous else ' strided'}"
            raise TypeError(f"row {k}: expected {want}, got a {got} one")
        row = self.table[k]
        row[:] = 0
        row[0] = array.__array_interface__["data"][0]
        row[1 : 1 + ndim] = array.shape
        row[1 + MAX_DIMS : 1 + MAX_DIMS + ndim] = array.strides
        self.arrays[k] = array

    def holds(self, k: int, array: np.ndarray) -> bool:
        """Whether row k is `array` (the same object: a replaced array needs a new table)."""
        return self.arrays[k] is array


def _viewer(layout: str, doc: str):  # type: ignore[no-untyped-def]
    def typer(typingctx, table, row, dtype, ndim):  # type: ignore[no-untyped-def]
        if not isinstance(ndim, types.IntegerLiteral):
            return None  # numba retries with the literal
        element = dtype.instance_type if isinstance(dtype, types.NumberClass) else dtype.dtype
        dims = ndim.literal_value
        array_type = types.Array(element, dims, layout)

        def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
            rows = make_array(signature.args[0])(context, builder, args[0])
            first = builder.mul(args[1], context.get_constant(types.intp, COLUMNS))

            def column(j: int):  # type: ignore[no-untyped-def]
                return builder.load(builder.gep(rows.data, [builder.add(first, context.get_constant(types.intp, j))]))

            out = make_array(array_type)(context, builder)
            data = builder.inttoptr(column(0), context.get_value_type(types.CPointer(element)))
            itemsize = context.get_constant(types.intp, context.get_abi_sizeof(context.get_data_type(element)))
            populate_array(
                out,
                data=data,
                shape=cgutils.pack_array(builder, [column(1 + d) for d in range(dims)]),
                strides=cgutils.pack_array(builder, [column(1 + MAX_DIMS + d) for d in range(dims)]),
                itemsize=itemsize,
                meminfo=None,
            )
            return out._getvalue()

        return array_type(table, row, dtype, ndim), codegen

    typer.__name__ = typer.__qualname__ = "view" if layout == "A" else "contiguous_view"
    typer.__doc__ = doc
    return intrinsic(typer)


view = _viewer(
    "A",
    """The array of `table`'s row `row` as a `ndim`-d array of `dtype` (a numba type, e.g.
    `numba.float64`; `ndim` a literal int), any strides. No ownership: the table's arrays must
    outlive it.""",
)
contiguous_view = _viewer(
    "C",
    """`view` of a row whose layout says C-contiguous (`ArrayTable` checked it): typed so, the
    kernel indexes it as NumPy's own C arrays, without a stride per axis.""",
)
