"""Running the compiled step over a batch, split across CPU threads when it is large.

The kernel releases the GIL, so threads run vehicles truly in parallel; every vehicle's result
is independent of how the batch is split, so threading never changes a single bit.
"""

from __future__ import annotations

import os
import threading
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
    else every CPU thread, the calling one included, claims slices until none are left (`Claims`).
    Every row's result is its own, however the rows are split: the core's step and the sensors'
    kernels share this. Returns each call's result, in row order.

    Slices are claimed, not dealt out: with one slice per thread the step took as long as its
    slowest thread, and on a shared host one vCPU often runs ~1.5× slower than the other while
    both are busy (measured on the project's 2-vCPU guest at N = 10,000: 6.3 ms against 9.9 ms
    for the same 5,000 vehicles), besides the pool thread waking late."""
    if n < PARALLEL_THRESHOLD or _CPUS == 1:
        return [kernel(*args, 0, n)]
    claims = Claims(n, _CPUS)
    pool = _executor()
    futures = [pool.submit(_drain, kernel, args, claims) for _ in range(_CPUS - 1)]
    done: list[tuple[int, Any]] = []
    try:
        done = _drain(kernel, args, claims)
    finally:
        for f in futures:
            if not f.cancel():  # a worker that has not woken yet has nothing left to do: no wait for it
                done += f.result()
    done.sort(key=lambda item: item[0])
    return [result for _, result in done]


class Claims:
    """Guided self-scheduling of rows 0…n−1 among `threads`: each claim takes the larger of
    `MIN_CLAIM` rows and 1/(2·threads) of the rows still unclaimed, so the first claims are large
    (few calls) and the last small (a thread that finishes early waits at most one small claim)."""

    def __init__(self, n: int, threads: int) -> None:
        self.n = n
        self.claimed = 0  # rows 0…claimed−1 are taken
        self.divisor = 2 * threads
        self.lock = threading.Lock()

    def claim(self) -> tuple[int, int] | None:
        """The next (start, stop), or None once every row is claimed."""
        with self.lock:
            start = self.claimed
            if start >= self.n:
                return None
            stop = min(self.n, start + max(MIN_CLAIM, (self.n - start) // self.divisor))
            self.claimed = stop
            return start, stop


MIN_CLAIM = 128  # rows: ~0.15 ms of a full world step, ~40× the Python cost of one more call


def _drain(kernel: Callable[..., Any], args: tuple[Any, ...], claims: Claims) -> list[tuple[int, Any]]:
    """Run `kernel` over claimed slices until none are left; (start, result) of each."""
    done: list[tuple[int, Any]] = []
    while (rows := claims.claim()) is not None:
        done.append((rows[0], kernel(*args, *rows)))
    return done
