"""What a scenario run returns: pass/fail, every failed check with when/expected/actual, metrics.

This is the contract between the scenario runner (`sitl.scenario.Scenario.run` / `.start`), the
pytest plugin, `sitl test` and the sweeps: they read results only through these types.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class CheckFailure:
    """One check that did not hold: what, when (sim s; None for whole-run checks), expected, actual."""

    check: str  # the check as written, e.g. "altitude 10 ± 0.5 m from t = 8 s to 20 s"
    expected: str
    actual: str
    time_s: float | None = None

    @property
    def message(self) -> str:
        when = "" if self.time_s is None else f" at t = {self.time_s:.3f} s"
        return f"{self.check}: expected {self.expected}, got {self.actual}{when}"


@dataclass
class ScenarioResult:
    """The outcome of one run of one scenario with one seed (and its overrides)."""

    name: str
    seed: int
    passed: bool
    failures: list[CheckFailure] = field(default_factory=list)
    metrics: dict[str, float] = field(default_factory=dict)  # e.g. max_tilt_deg, min_agl_m, home_distance_m
    overrides: dict[str, Any] = field(default_factory=dict)  # the dotted-key parameters of a sweep point
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    recording: Path | None = None  # the .rrd written for this run, if any
    error: str | None = None  # a run that could not complete (bad scenario, crash): never silent

    def summary(self) -> str:
        if self.error:
            return f"{self.name} (seed {self.seed}): ERROR {self.error}"
        if self.passed:
            return f"{self.name} (seed {self.seed}): passed"
        return f"{self.name} (seed {self.seed}): FAILED\n" + "\n".join(f"  - {f.message}" for f in self.failures)

    def to_row(self) -> dict[str, Any]:
        """A flat row for a results table (CSV/Parquet): overrides and metrics as their own columns."""
        row: dict[str, Any] = {"name": self.name, "seed": self.seed, "passed": self.passed}
        row.update({f"param.{k}": v for k, v in self.overrides.items()})
        row.update({f"metric.{k}": (v if math.isfinite(v) else None) for k, v in self.metrics.items()})
        row["failures"] = "; ".join(f.message for f in self.failures)
        row["error"] = self.error or ""
        row["sim_time_s"] = self.sim_time_s
        row["wall_s"] = self.wall_s
        row["recording"] = str(self.recording) if self.recording else ""
        return row
