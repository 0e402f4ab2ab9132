"""`ArrayTable` and `view`: a kernel reads and writes the described arrays themselves."""

from __future__ import annotations

import numpy as np
import pytest
from numba import float64, njit, uint64

from sitl.model.array_table import ArrayTable, contiguous_view, view


@njit(cache=False)
def _touch(rows):
    a = view(rows, 0, float64, 2)
    b = view(rows, 1, uint64, 1)
    c = contiguous_view(rows, 2, float64, 4)
    g = view(rows, 3, float64, 2)
    a[1, 2] += 1.0
    b[3] += np.uint64(5)
    c[1, 0, 2, 1] = -2.0
    return g[4, 1] + g[0, 2], a.shape[0], a.shape[1], c.shape[3]


def test_a_kernel_sees_strided_broadcast_and_4d_arrays_in_place() -> None:
    state = np.arange(24.0).reshape(4, 6)
    strided = state[:, 1:4]  # a view, not contiguous
    counters = np.zeros(6, dtype=np.uint64)
    matrix = np.zeros((2, 3, 3, 3))
    shared = np.broadcast_to(np.array([1.0, 10.0, 100.0]), (5, 3))  # stride 0
    table = ArrayTable([strided, counters, matrix, shared], [(np.float64, 2), (np.uint64, 1), (np.float64, 4, "C"),
                                                             (np.float64, 2)])  # fmt: skip
    total, rows, columns, last = _touch(table.table)
    assert (total, rows, columns, last) == (110.0, 4, 3, 3)
    assert state[1, 3] == 10.0  # strided[1, 2] is state[1, 3] = 9, plus 1
    assert counters[3] == 5 and matrix[1, 0, 2, 1] == -2.0
    assert table.holds(0, strided) and not table.holds(0, state)


def test_a_row_of_the_wrong_dtype_or_dimensions_is_refused() -> None:
    with pytest.raises(TypeError, match="row 1: expected a 1-d uint64 array, got a 1-d float64 one"):
        ArrayTable([np.zeros((2, 2)), np.zeros(3)], [(np.float64, 2), (np.uint64, 1)])
    with pytest.raises(TypeError, match="row 0: expected a 3-d float64"):
        ArrayTable([np.zeros((2, 2))], [(np.float64, 3)])
    with pytest.raises(TypeError, match="row 0: expected a 2-d float64 C-contiguous array, got a 2-d float64 strided"):
        ArrayTable([np.zeros((3, 4))[:, 1:]], [(np.float64, 2, "C")])
    with pytest.raises(ValueError, match="2 arrays for a layout of 1"):
        ArrayTable([np.zeros(1), np.zeros(1)], [(np.float64, 1)])
