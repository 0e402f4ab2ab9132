"""Shared fixtures, and the one place the test helpers (tests/support) are put on the import path:
a test imports them by module name (`from px4_double import Px4Double`, `from ports import free_port`)."""

from __future__ import annotations

import signal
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


@pytest.fixture(scope="session", autouse=True)
def ctrl_c_reaches_children() -> None:
    """The tests stop `sitl run` as a user does, with Ctrl-C (SIGINT). A suite started in the
    background by a non-interactive shell inherits SIGINT ignored, and so would every child,
    whose Python then installs no KeyboardInterrupt (it keeps an inherited ignore): the child
    would never stop. Python's own handler here becomes the default disposition in a child."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def iris() -> sitl.Vehicle:
    return sitl.load_vehicle("iris")
