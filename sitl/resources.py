"""Finding the shipped data files (`configs/`, `mixers/`) by name, or any file by path.

The wheel installs `configs/` and `mixers/` as the packages `sitl.configs` and `sitl.mixers`,
so `--vehicle iris` works from any directory; a name containing a path separator or ending in
`.toml` is a path instead.
"""

from __future__ import annotations

import importlib.resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import Any

from sitl.config import ConfigError, read_toml

_KINDS = {"configs": "sitl.configs", "mixers": "sitl.mixers"}
_LABELS = {"configs": "vehicle", "mixers": "mixer"}


def _folder(kind: str) -> Traversable:
    try:
        return importlib.resources.files(_KINDS[kind])
    except ModuleNotFoundError:  # running from a source tree that was never installed
        return Path(__file__).resolve().parent.parent / kind


def shipped_names(kind: str) -> list[str]:
    """Names of the data files shipped in `kind` ("configs" or "mixers")."""
    return sorted(p.name[:-5] for p in _folder(kind).iterdir() if p.name.endswith(".toml"))


def is_path(spec: str) -> bool:
    return spec.endswith(".toml") or "/" in spec or "\\" in spec


def load_named(kind: str, spec: str) -> tuple[dict[str, Any], str]:
    """(parsed TOML, source label) for a shipped name or a path."""
    if is_path(spec):
        path = Path(spec).expanduser()
        return read_toml(path), str(path)
    entry = _folder(kind) / f"{spec}.toml"
    if not entry.is_file():
        names = ", ".join(shipped_names(kind))
        raise ConfigError(
            spec, "", f"a shipped {_LABELS[kind]} name ({names}) or a path to a .toml file", detail="no such name"
        )
    with importlib.resources.as_file(entry) as path:
        return read_toml(Path(path)), f"{kind}/{spec}.toml"
