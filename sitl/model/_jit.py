"""The one compilation policy of the core.

Every kernel is compiled by numba with an on-disk cache (compiled once per machine, then
loaded in milliseconds) and strict IEEE arithmetic: no fastmath, so results are bit-identical
between runs, between one vehicle and a batch, and with and without threads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS: dict[str, Any] = {"cache": True, "fastmath": False, "error_model": "numpy", "nogil": True}


def njit(fn: F) -> F:
    """Compile a scalar helper or kernel with the core's options."""
    return numba.njit(**_OPTIONS)(fn)  # type: ignore[no-any-return]
