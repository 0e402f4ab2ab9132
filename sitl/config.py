"""Reading TOML data files with one clear message per mistake.

A user's typo must produce `file: key: expected …, got …` — never a traceback. `Section` wraps
one TOML table, remembers where it came from, hands out typed values, and rejects unknown keys
(with a did-you-mean) so that a misspelt setting is never silently ignored.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


class ConfigError(ValueError):
    """A data file (vehicle, mixer, …) is malformed; the message names file, key, expectation."""

    def __init__(self, source: str, key: str, expected: str, actual: Any = None, *, detail: str = "") -> None:
        self.source = source
        self.key = key
        self.expected = expected
        self.actual = actual
        where = f"{source}: {key}" if key else source
        got = "" if actual is None else f", got {_show(actual)}"
        more = f" ({detail})" if detail else ""
        super().__init__(f"{where}: expected {expected}{got}{more}")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


_REQUIRED = object()


def read_toml(path: Path) -> dict[str, Any]:
    """Parse a TOML file; syntax errors become a ConfigError naming the file and line."""
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(str(path), "", "an existing TOML file", detail="file not found") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), "", "valid TOML", detail=str(e)) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), "", "a readable UTF-8 TOML file", detail=str(e)) from None


class Section:
    """One table of a data file, with typed getters that report mistakes precisely."""

    def __init__(self, data: Any, source: str, prefix: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(source, prefix or "(top level)", "a table", data)
        self.data: Mapping[str, Any] = data
        self.source = source
        self.prefix = prefix
        self._used: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.prefix}.{name}" if self.prefix else name

    def error(self, name: str, expected: str, actual: Any = None, detail: str = "") -> ConfigError:
        return ConfigError(self.source, self.key(name), expected, actual, detail=detail)

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name: str, default: Any) -> Any:
        self._used.add(name)
        if name in self.data:
            return self.data[name]
        if default is _REQUIRED:
            raise self.error(name, "a value", detail="missing required key")
        return default

    def number(
        self,
        name: str,
        default: Any = _REQUIRED,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self._get(name, default)
        what = _range_text(min, max, positive)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(name, f"a number{what}", value)
        value = float(value)
        if not math.isfinite(value):
            raise self.error(name, f"a finite number{what}", value)
        if (positive and value <= 0) or (min is not None and value < min) or (max is not None and value > max):
            raise self.error(name, f"a number{what}", value)
        return value

    def integer(self, name: str, default: Any = _REQUIRED, *, min: int | None = None, max: int | None = None) -> int:
        value = self._get(name, default)
        what = _range_text(min, max, False)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"an integer{what}", value)
        if (min is not None and value < min) or (max is not None and value > max):
            raise self.error(name, f"an integer{what}", value)
        return int(value)

    def boolean(self, name: str, default: Any = _REQUIRED) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, "true or false", value)
        return value

    def string(self, name: str, default: Any = _REQUIRED, *, choices: tuple[str, ...] | None = None) -> str:
        value = self._get(name, default)
        if not isinstance(value, str):
            raise self.error(name, "a string", value)
        if choices is not None and value not in choices:
            raise self.error(name, "one of " + ", ".join(repr(c) for c in choices), value)
        return value

    def vector(self, name: str, size: int, default: Any = _REQUIRED, *, unit: bool = False) -> np.ndarray:
        value = self._get(name, default)
        expected = f"a list of {size} numbers" + (" (non-zero)" if unit else "")
        if not isinstance(value, (list, tuple)) or len(value) != size:
            raise self.error(name, expected, value)
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in value):
            raise self.error(name, expected, value)
        array = np.array(value, dtype=float)
        if unit:
            norm = float(np.linalg.norm(array))
            if norm == 0.0:
                raise self.error(name, expected, value)
            array = array / norm
        return array

    def matrix3(self, name: str, default: Any = _REQUIRED) -> np.ndarray:
        value = self._get(name, default)
        expected = "a 3×3 list of lists of numbers"
        if not isinstance(value, (list, tuple)) or len(value) != 3:
            raise self.error(name, expected, value)
        rows = []
        for row in value:
            if not isinstance(row, (list, tuple)) or len(row) != 3:
                raise self.error(name, expected, value)
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) for v in row):
                raise self.error(name, expected, value)
            rows.append([float(v) for v in row])
        return np.array(rows)

    def table(self, name: str, default: Any = _REQUIRED) -> Section:
        value = self._get(name, default)
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise self.error(name, "a table", value)
        return Section(value, self.source, self.key(name))

    def tables(self, name: str) -> list[Section]:
        value = self._get(name, _REQUIRED)
        if not isinstance(value, list) or not value:
            raise self.error(name, "a non-empty array of tables ([[...]])", value)
        out = []
        for index, item in enumerate(value):
            out.append(Section(item, self.source, f"{self.key(name)}[{index}]"))
        return out

    def raw(self, name: str, default: Any = _REQUIRED) -> Any:
        return self._get(name, default)

    def finish(self) -> None:
        """Reject keys nobody read: a misspelt setting must not pass silently."""
        for name in self.data:
            if name not in self._used:
                close = difflib.get_close_matches(name, sorted(self._used), n=1)
                hint = f"did you mean {close[0]!r}?" if close else "known keys: " + ", ".join(sorted(self._used))
                raise ConfigError(self.source, self.key(name), "a known key", detail=f"unknown key; {hint}")


def _range_text(lo: float | None, hi: float | None, positive: bool) -> str:
    if positive:
        return " > 0" if hi is None else f" in (0, {hi:g}]"
    if lo is not None and hi is not None:
        return f" in [{lo:g}, {hi:g}]"
    if lo is not None:
        return f" ≥ {lo:g}"
    if hi is not None:
        return f" ≤ {hi:g}"
    return ""


def merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge `overrides` into a copy of `base`; dotted keys ("body.mass") reach into tables."""
    out: dict[str, Any] = {k: (merge(v, {}) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        if rest:
            inner = out.get(head)
            out[head] = merge(inner if isinstance(inner, Mapping) else {}, {rest: value})
        elif isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = value
    return out
