"""Running the compiled step over a batch, split across CPU threads when it is large.

The kernel releases the GIL, so threads run vehicles truly in parallel; every vehicle's result
is independent of how the batch is split, so threading never changes a single bit.
"""

from __future__ import annotations

import functools
import itertools
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from sitl.model.integrators import step_batch
from sitl.model.params import ModelParams

PARALLEL_THRESHOLD = 256  # below this many vehicles one thread is faster than handing out work
_pool: ThreadPoolExecutor | None = None


def cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _executor() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=_CPUS, thread_name_prefix="sitl-core")
    return _pool


_CPUS = cpu_count()


def run_batch(
    state: np.ndarray,
    landed: np.ndarray,
    commands: np.ndarray,
    kind: int,
    wind: np.ndarray,
    density: np.ndarray,
    params: ModelParams,
    dt: float,
    substeps: int,
    method: int,
    work: np.ndarray,
    outputs: np.ndarray,
) -> None:
    """Advance all N vehicles by dt in place (see `integrators.step_batch` for the shapes)."""
    n = state.shape[0]
    if n < PARALLEL_THRESHOLD or _CPUS == 1:  # `over_rows`' one-call case, without its argument tuple
        step_batch(state, landed, commands, kind, wind, density, params.vehicle, params.rotors, dt, substeps, method,
                   work, outputs, 0, n)  # fmt: skip
        return
    over_rows(
        step_batch, n,
        state, landed, commands, kind, wind, density, params.vehicle, params.rotors, dt, substeps, method, work,
        outputs,
    )  # fmt: skip


def over_rows(kernel: Callable[..., Any], n: int, *args: Any) -> list[Any]:
    """`kernel(*args, start, stop)` over the rows 0…n−1: one call below PARALLEL_THRESHOLD rows,
    else one slice per CPU thread (the kernels release the GIL), the calling thread taking the
    last slice itself rather than waiting idle for the pool. Every row's result is its own,
    however the rows are split: the core's step and the sensors' kernels share this. Returns
    each call's result, in row order."""
    if n < PARALLEL_THRESHOLD or _CPUS == 1:
        return [kernel(*args, 0, n)]
    bounds = _slices(n)
    pool = _executor()
    futures = [pool.submit(kernel, *args, a, b) for a, b in bounds[:-1]]
    try:
        last = kernel(*args, *bounds[-1])
    finally:
        results = [f.result() for f in futures]
    return [*results, last]


@functools.cache
def _slices(n: int) -> tuple[tuple[int, int], ...]:
    """(start, stop) of each CPU thread's rows out of n: as even as whole rows allow."""
    edges = np.linspace(0, n, _CPUS + 1).astype(int).tolist()
    return tuple(itertools.pairwise(edges))
