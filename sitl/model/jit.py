"""The one compilation policy of the core, and where its compiled kernels are cached.

Every kernel is compiled by numba with strict IEEE arithmetic: no fastmath, so results are
bit-identical between runs, between one vehicle and a batch, and with and without threads.

Compiled kernels are cached on disk (compiled once per machine, then loaded in milliseconds) in a
per-user directory, never inside the installed package: numba's default writes `__pycache__/*.nbi`
next to the source, and a wheel's leftover cache files then survive `pip install -e` and turn
`site-packages/sitl/` into a namespace package that shadows the checkout. The directory is

    $NUMBA_CACHE_DIR/mavsitl/<key>            when NUMBA_CACHE_DIR is set,
    $XDG_CACHE_HOME/mavsitl/numba/<key>       else (~/.cache when XDG_CACHE_HOME is unset),

with `<key>` a digest of the package version, Python, numba and the text of every module that
defines a kernel. numba's own staleness check looks at one source file; a kernel that inlines a
helper from another file would otherwise load stale after an upgrade. When no directory can be
written (a read-only home), kernels compile in memory every run and nothing is written anywhere.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import sys
import tempfile
import warnings
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

import numba
from numba.core.caching import CacheImpl, UserProvidedCacheLocator

F = TypeVar("F", bound=Callable[..., Any])

PACKAGE_DIR = Path(__file__).resolve().parent.parent
_KERNEL_MARKERS = (b"sitl.model.jit import", b"import numba", b"from numba")


def cache_key(root: Path = PACKAGE_DIR) -> str:
    """Digest of what the kernels of the package at `root` depend on (see the module docstring)."""
    try:
        version = importlib.metadata.version("mavsitl")
    except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
        version = "source"
    digest = hashlib.sha256(f"{version}|{sys.version}|{numba.__version__}".encode())
    for path in sorted(root.rglob("*.py")):
        text = path.read_bytes()
        if any(marker in text for marker in _KERNEL_MARKERS):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + text)
    return digest.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return False
    return True


@cache
def cache_dir() -> Path | None:
    """The directory this installation's kernels are cached in, or None when none is writable."""
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        root = Path(base).expanduser() / "mavsitl"
    else:
        root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache").expanduser() / "mavsitl" / "numba"
    path = root / cache_key()
    if _writable(path):
        return path
    warnings.warn(
        f"mavsitl: cannot write the compiled-kernel cache at {path}; kernels compile every run "
        "(set NUMBA_CACHE_DIR to a writable directory)",
        RuntimeWarning,
        stacklevel=2,
    )
    return None


WARM_MARKER = "warm"  # written once every kernel a run uses has been compiled into cache_dir()


def cache_is_warm() -> bool:
    """True when this installation's kernels were all compiled and cached on this machine before."""
    path = cache_dir()
    return path is not None and (path / WARM_MARKER).is_file()


def mark_warm() -> None:
    """Record that every kernel is in the cache (`sitl.warmup` calls it after compiling them)."""
    path = cache_dir()
    if path is not None:
        (path / WARM_MARKER).touch()


class PackageCacheLocator(UserProvidedCacheLocator):
    """numba cache locator for the package's own kernels: `cache_dir()`, never the source tree.

    Placed first in numba's locator list; it answers only for files inside this package, so any
    other library's kernels keep numba's usual locations."""

    def __init__(self, py_func: Any, py_file: str) -> None:
        super().__init__(py_func, py_file)
        root = cache_dir()
        assert root is not None  # from_function answers only when there is one
        self._cache_path = str(root / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if cache_dir() is None or not Path(py_file).resolve().is_relative_to(PACKAGE_DIR):
            return None
        return super(UserProvidedCacheLocator, cls).from_function(py_func, py_file)


if PackageCacheLocator not in CacheImpl._locator_classes:
    CacheImpl._locator_classes.insert(0, PackageCacheLocator)

_OPTIONS: dict[str, Any] = {"cache": cache_dir() is not None, "fastmath": False, "error_model": "numpy", "nogil": True}


def njit(fn: F) -> F:
    """Compile a scalar helper or kernel with the core's options."""
    return numba.njit(**_OPTIONS)(fn)  # type: ignore[no-any-return]


def njit_inlined(fn: F) -> F:
    """`njit` for a small helper that numba inlines into every kernel calling it (`inline="always"`):
    for the few called so often per vehicle that the call, and the state it forces through memory,
    cost more than the work (a noise draw). Each caller compiles it again: keep such helpers few."""
    return numba.njit(inline="always", **_OPTIONS)(fn)  # type: ignore[no-any-return]
