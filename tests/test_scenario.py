"""The scenario core: model, files, overrides, runner, determinism, failure messages."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl.config import ConfigError
from sitl.scenario import Scenario, ScenarioResult, load

SCENARIOS = Path(__file__).parent / "scenarios"


def hover(**extra: object) -> Scenario:
    data: dict[str, object] = dict(
        name="hover",
        vehicle="iris",
        duration=16.0,
        events=[
            {"at": 1.0, "command": "arm"},
            {"at": 1.5, "command": "takeoff", "altitude": 5.0},
            {"at": 10.0, "command": "land"},
        ],
        checks=[
            {"kind": "altitude", "target": 5.0, "tolerance": 0.3, "from": 7.0, "to": 10.0},
            {"kind": "max_tilt", "limit_deg": 10.0},
        ],
    )
    data.update(extra)
    return Scenario(data)


def test_python_scenario_runs_and_passes() -> None:
    result = hover().run(seed=1)
    assert isinstance(result, ScenarioResult)
    assert result.passed, result.summary()
    assert result.sim_time_s == pytest.approx(16.0)
    assert result.metrics["max_altitude_m"] == pytest.approx(5.0, abs=0.3)


def test_load_toml_and_overrides(tmp_path: Path) -> None:
    s = load(SCENARIOS / "hover_gusts.toml")
    assert s.name == "hover_gusts"
    t = s.with_overrides({"wind.speed": 6.0, "vehicle.mass": 1.6, "events.2.at": 15.0})
    assert t.spec.events[2].at_us == 15_000_000
    assert t.spec.vehicle_overrides == {"body.mass": 1.6}
    assert t.overrides == {"wind.speed": 6.0, "vehicle.mass": 1.6, "events.2.at": 15.0}
    assert s.spec.events[2].at_us == 14_000_000  # the original is untouched
    assert s.replace(seed=3).seed == 3
    with pytest.raises(ConfigError, match="did you mean 'speed'"):
        s.with_overrides({"wind.sped": 1.0})
    with pytest.raises(ConfigError, match="did you mean 'vehicle'"):
        s.with_overrides({"vehicl.mass": 1.0})
    with pytest.raises(ConfigError, match=r"events\.9"):
        s.with_overrides({"events.9.at": 1.0})


def test_step_control() -> None:
    run = hover().start(seed=2)
    run.run_until(3.0)
    assert run.time_us == 3_000_000
    assert run.stack.armed
    run.step(250)
    assert run.time_us == 4_000_000
    result = run.finish()
    assert result.passed, result.summary()
