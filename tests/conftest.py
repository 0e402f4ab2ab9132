"""Shared fixtures, and the one place the test helpers (tests/support) are put on the import path:
a test imports them by module name (`from px4_double import Px4Double`, `from ports import free_port`)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

SUPPORT = str(Path(__file__).resolve().parent / "support")
if SUPPORT not in sys.path:
    sys.path.insert(0, SUPPORT)

import sitl  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels() -> None:
    """Every kernel compiled (or loaded) once before the first test, as `sitl run` does before
    its clock starts (`sitl.warmup`): a test that serves a vehicle in-process against a timeout
    must not spend it compiling, which takes tens of seconds on a machine that never ran this
    version (a CI machine's cold cache)."""
    from sitl.warmup import warm_up

    warm_up()


@pytest.fixture(scope="session")
def iris() -> sitl.Vehicle:
    return sitl.load_vehicle("iris")
