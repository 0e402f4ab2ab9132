"""Splitting a batch over CPU threads (`sitl.model.batch`): claimed slices cover every row once."""

from __future__ import annotations

import itertools
import threading
import time

import pytest

from sitl.model import batch
from sitl.model.batch import MIN_CLAIM, Claims, over_rows


def _all_claims(claims: Claims) -> list[tuple[int, int]]:
    out = []
    while (rows := claims.claim()) is not None:
        out.append(rows)
    return out


@pytest.mark.parametrize("n", [1, MIN_CLAIM - 1, MIN_CLAIM, MIN_CLAIM + 1, 300, 10_000, 10_007])
@pytest.mark.parametrize("threads", [2, 3, 8])
def test_claims_tile_the_rows_largest_first(n: int, threads: int) -> None:
    got = _all_claims(Claims(n, threads))
    assert got[0][0] == 0 and got[-1][1] == n
    assert all(a[1] == b[0] for a, b in itertools.pairwise(got))  # contiguous, in order, no overlap
    sizes = [b - a for a, b in got]
    largest = min(n, max(MIN_CLAIM, n // (2 * threads)))
    assert sizes[0] == largest and all(0 < size <= largest for size in sizes)
    assert all(x >= y for x, y in itertools.pairwise(sizes))  # shrinking: the last claims are the small ones
    assert all(size >= MIN_CLAIM for size in sizes[:-1])


def test_over_rows_gives_every_row_once_and_results_in_row_order(monkeypatch: pytest.MonkeyPatch) -> None:
    """With one thread much slower than the other, the fast one claims most of the rows (one slice
    per thread made the step as slow as its slowest thread), and the results still come back in
    row order."""
    monkeypatch.setattr(batch, "_CPUS", 2)
    seen: list[tuple[int, int, str]] = []
    lock = threading.Lock()
    main = threading.current_thread()

    def kernel(tag: str, start: int, stop: int) -> tuple[int, int]:
        if threading.current_thread() is not main:
            time.sleep(0.002 * (stop - start) / MIN_CLAIM)  # the slow CPU
        with lock:
            seen.append((start, stop, threading.current_thread().name))
        return start, stop

    n = 64 * MIN_CLAIM
    results = over_rows(kernel, n, "x")
    assert results == sorted(results)
    assert results[0][0] == 0 and results[-1][1] == n
    assert all(a[1] == b[0] for a, b in itertools.pairwise(results))
    by_main = sum(stop - start for start, stop, name in seen if name == main.name)
    assert by_main > n // 2, f"the calling thread ran {by_main} of {n} rows"


def test_over_rows_raises_a_kernel_error_from_either_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(batch, "_CPUS", 2)

    def kernel(start: int, stop: int) -> None:
        if start > 0:
            raise ValueError("row trouble")

    with pytest.raises(ValueError, match="row trouble"):
        over_rows(kernel, 8 * MIN_CLAIM)


def test_below_the_threshold_one_call(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(batch, "_CPUS", 2)
    calls: list[tuple[int, int]] = []
    assert over_rows(lambda a, b: calls.append((a, b)) or "r", batch.PARALLEL_THRESHOLD - 1) == ["r"]
    assert calls == [(0, batch.PARALLEL_THRESHOLD - 1)]
