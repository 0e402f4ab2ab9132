"""Sweeps over real scenarios: the batch-vectorized path against the per-run path (the same
seeds must give the same results), its refusals and fallbacks, the local process pool, and
`python -m sitl.cli sweep` end to end on a short TOML scenario."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from paths import SCENARIOS

from sitl.scenario import Scenario, sweep
from sitl.scenario.batch import BatchRun, BatchUnsupportedError, check_batchable, run_batch
from sitl.scenario.core import load

# exact: arithmetic only (no acos/atan2/hypot between the state and the number) — bit-identical
EXACT_METRICS = ("max_tilt_deg", "max_altitude_m", "min_agl_m", "final_altitude_m", "max_speed_mps",
                 "max_estimate_error_m", "takeoff_time_s", "landing_time_s", "touchdown_speed_mps",
                 "disarm_time_s")  # fmt: skip
HYPOT_RTOL = 1e-12  # distances: numpy's SIMD hypot against CPython's math.hypot (≤ 1 ulp apart)

SHORT: dict[str, Any] = {
    "name": "short_flight",
    "vehicle": "iris",
    "duration": 13.0,
    "wind": {"speed": 2.0, "direction_deg": 200.0, "turbulence": "light"},
    "events": [
        {"at": 0.1, "command": "arm"},
        {"at": 0.2, "command": "takeoff", "altitude": 3.0},
        {"at": 2.5, "environment": "gust", "velocity": [1.0, 2.0, 0.0], "length_s": 1.0},
        {"at": 3.0, "fault": "motor", "rotor": 1, "efficiency": 0.85, "duration": 1.0},
        {"at": 3.2, "command": "goto", "position": [1.0, 1.0, -3.0], "speed": 2.0},
        {"at": 3.5, "fault": "sensor", "sensor": "baro", "mode": "noise", "factor": 3.0, "duration": 1.0},
        {"at": 4.0, "environment": "wind", "speed": 3.0, "direction_deg": 90.0},
        {"at": 5.0, "command": "land"},
    ],
    "checks": [
        {"kind": "altitude", "target": 3.0, "tolerance": 0.2, "from": 2.8, "to": 5.0},  # tight: some fail
        {"kind": "max_tilt", "limit_deg": 25.0},
        {"kind": "min_agl", "limit_m": 0.2},
        {"kind": "position", "position": [1.0, 1.0, -3.0], "radius_m": 0.5, "horizontal": True, "from": 4.8, "to": 5.0},
        {"kind": "mode", "mode": "hold", "from": 3.3, "to": 4.9},
        {"kind": "lands_near_home", "radius_m": 1.0},  # lands at (1, 1): fails with its distance
        {"kind": "touchdown_speed", "max_mps": 1.5},
        {"kind": "value", "of": "ground_speed", "max": 2.5, "mode": "always"},
        {"kind": "metric", "metric": "max_speed_mps", "max": 4.0},
        {"kind": "disarmed", "by": 13.0},
    ],
}


def _rows(results: list) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.to_row().items() if k != "wall_s"} for r in results]


def _same(per_run: list, batch: list) -> None:
    """The batch rows equal the per-run rows: exact where the numbers are arithmetic, ≤ 1e-12 for
    the hypot/acos-derived ones; pass/fail and every failure message identical."""
    for a, b in zip(per_run, batch, strict=True):
        assert (a.seed, a.passed, a.error) == (b.seed, b.passed, b.error)
        assert [f.message for f in a.failures] == [f.message for f in b.failures]
        assert a.metrics.keys() == b.metrics.keys()
        for k, va in a.metrics.items():
            vb = b.metrics[k]
            if math.isnan(va):
                assert math.isnan(vb), k
            elif k in EXACT_METRICS:
                assert va == vb, (k, va, vb)
            else:
                assert vb == pytest.approx(va, rel=HYPOT_RTOL, abs=1e-12), k
        assert a.sim_time_s == b.sim_time_s




def test_batch_equals_per_run_for_the_same_seeds() -> None:
    """SHORT has a weak motor for a second (the failure detector watches every row, FD_ACT_EN = 1)."""
    sc = Scenario(SHORT)
    seeds = [0, 1, 2, 3, 4, 5]
    batch = run_batch(sc, seeds, {"wind.speed": 3.0})
    per_run = [sweep.run_one(sc, s, {"wind.speed": 3.0}) for s in seeds]
    assert all(r.error is None for r in per_run)
    assert {r.passed for r in per_run} == {True, False}  # some fail (position, lands_near_home): messages compared
    _same(per_run, batch)
    # in practice every field is bit-identical on this machine (stated tolerance above is the bound)
    assert _rows(per_run) == _rows(batch)
    # a batch of one is the same as a row of a batch of six
    assert _rows(run_batch(sc, [3], {"wind.speed": 3.0})) == _rows(batch[3:4])


def test_battery_failsafe_rtl_batches_bit_identical_to_per_run() -> None:
    """tests/scenarios/low_battery_rtl.toml: a battery cell loss in flight triggers the stack's
    critical-battery RTL (climb, return, land at home, auto-disarm) — on every batch row, no row
    re-run per run — and the rows equal the per-run flights field for field."""
    sc = load(SCENARIOS / "low_battery_rtl.toml")
    seeds = [0, 1]
    run = BatchRun(sc, seeds, {})
    run.run()
    assert run.stack.rows.rtl_phase.tolist() == [3, 3] and not run.stack.rows.armed.any()  # landed at home, disarmed
    batch = run.results(0.0)
    per_run = [sweep.run_one(sc, s, {}) for s in seeds]
    assert all(r.passed for r in per_run)  # it did return (mode rtl) and landed near home
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)


def test_rtl_command_batches_bit_identical_to_per_run() -> None:
    data = {**SHORT, "duration": 16.0, "params": {"RTL_RETURN_ALT": 4.0},
            "events": [*SHORT["events"][:5], {"at": 5.0, "command": "rtl"}]}  # fmt: skip
    sc = Scenario(data)
    batch = run_batch(sc, [0, 1], {})
    per_run = [sweep.run_one(sc, s, {}) for s in [0, 1]]
    assert {r.metrics["landing_time_s"] > 5.0 for r in per_run} == {True}
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)


def test_batch_refuses_what_it_does_not_vectorize() -> None:
    base = SHORT
    when = Scenario({**base, "events": [*base["events"], {"when": "altitude > 2.5", "command": "hold"}]})
    with pytest.raises(BatchUnsupportedError, match=r"events\.\d+ \(command 'hold'\): a condition"):
        check_batchable(when)
    pause = {"at": 6.0, "command": "pause"}
    with pytest.raises(BatchUnsupportedError, match=r"events\.\d+ \(command 'pause'\) is not vectorized"):
        run_batch(Scenario({**base, "events": [*base["events"], pause]}), [0], {})
    expect = Scenario({**base, "checks": [{"kind": "expect", "condition": "speed < 9"}]})
    with pytest.raises(BatchUnsupportedError, match=r"checks\.0 \('expect'\)"):
        check_batchable(expect)
    with pytest.raises(BatchUnsupportedError, match="estimator 'filter'"):
        check_batchable(Scenario({**SHORT, "estimator": "filter"}))


def test_process_pool_sweep_equals_inline_and_batch(tmp_path: Path) -> None:
    sc = Scenario({**SHORT, "duration": 4.0, "checks": SHORT["checks"][:3]})
    points = sweep.grid([("wind.speed", [0.0, 4.0])])
    sweep.sweep(sc, [0, 1], points, tmp_path / "inline.csv", progress=False)
    sweep.sweep(sc, [0, 1], points, tmp_path / "proc.csv", executor=sweep.ProcessExecutor(2), progress=False)
    sweep.sweep(sc, [0, 1], points, tmp_path / "batch.csv", batch=True, chunk=2, progress=False)
    strip = [{k: v for k, v in r.items() if k != "wall_s"} for r in sweep.read_table(tmp_path / "inline.csv")]
    for other in ("proc.csv", "batch.csv"):
        assert [{k: v for k, v in r.items() if k != "wall_s"} for r in sweep.read_table(tmp_path / other)] == strip


TOML = """
name = "cli_hover"
vehicle = "iris"
duration = 3.0

[wind]
speed = 1.0
direction_deg = 0.0

[[events]]
at = 0.1
command = "arm"

[[events]]
at = 0.2
command = "takeoff"
altitude = 2.0

[[checks]]
kind = "altitude"
target = 2.0
tolerance = 0.3
from = 2.5
to = 3.0

[[checks]]
kind = "max_tilt"
limit_deg = 15.0
"""


def _sitl(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sitl.cli", "sweep", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=240)  # fmt: skip


def test_cli_sweep_end_to_end_resumes(tmp_path: Path) -> None:
    path = tmp_path / "hover.toml"
    path.write_text(TOML)
    out = tmp_path / "r.csv"
    args = (str(path), "--seeds", "3", "--param", "wind.speed=0:4:2", "--workers", "1", "-o", str(out), "--batch")
    first = _sitl(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    rows = sweep.read_table(out)
    assert [(r["param.wind.speed"], r["seed"]) for r in rows] == [(w, s) for w in ("0.0", "4.0") for s in "012"]
    assert "wind.speed=0.0" in first.stdout and "wind.speed=4.0" in first.stdout and "pass rate" in first.stdout
    assert "6 runs planned, 0 already in" in first.stdout
    # a rerun skips everything; a wider one (more seeds, per-run path) runs only the new seeds
    again = _sitl(*args, cwd=tmp_path)
    assert again.returncode == 0 and "6 already in" in again.stdout and ", 0 run (" in again.stdout
    wider = _sitl(str(path), "--seeds", "4", "--param", "wind.speed=0:4:2", "--workers", "1", "-o", str(out),
                  cwd=tmp_path)  # fmt: skip
    assert wider.returncode == 0 and "8 runs planned, 6 already in" in wider.stdout
    assert len(sweep.read_table(out)) == 8


def test_cli_sweep_errors_are_one_line(tmp_path: Path) -> None:
    path = tmp_path / "hover.toml"
    path.write_text(TOML)
    for args, words in [
        (("--param", "wind.sped=1,2"), "wind.sped"),
        (("--param", "wind.speed=0:10"), "a:b:n"),
        (("--seeds", "x"), "--seeds"),
        (("--workers", "0"), "--workers"),
    ]:
        p = _sitl(str(path), *args, "-o", str(tmp_path / "e.csv"), "--no-progress", cwd=tmp_path)
        assert p.returncode == 2, p
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("sitl: error:") and words in lines[0], p.stderr
    missing = _sitl(str(tmp_path / "nope.toml"), cwd=tmp_path)
    assert missing.returncode == 2 and "no such scenario file" in missing.stderr


def test_cli_batch_falls_back_with_a_note(tmp_path: Path) -> None:
    path = tmp_path / "hover.toml"
    path.write_text(TOML + '\n[[events]]\nwhen = "altitude > 1.5"\ncommand = "hold"\n')
    p = _sitl(str(path), "--seeds", "1", "--workers", "1", "--batch", "-o", str(tmp_path / "r.csv"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "--batch: events.2 (command 'hold'): a condition" in p.stderr and "one seed per run" in p.stderr
    assert len(sweep.read_table(tmp_path / "r.csv")) == 1


def test_a_motor_failure_batches_bit_identical_to_per_run() -> None:
    """tests/scenarios/motor_failure_hexa.toml, shortened: rotor 0 dies at 12 s, every row's
    failure detector flags it and re-allocates without yaw (the hexa spins), and lands; the batch
    rows equal the per-run flights field for field, and the rows really re-allocated."""
    sc = load(SCENARIOS / "motor_failure_hexa.toml").replace(duration=17.0)
    seeds = [0, 1]
    check_batchable(sc)
    run = BatchRun(sc, seeds, {})
    run.run()
    assert all(a is not None for a in run.stack.motors.reallocations) and run.stack.rows.no_yaw.all()
    assert run.stack.motors.failed == [[0], [0]]
    batch = run.results(0.0)
    per_run = [sweep.run_one(sc, s, {}) for s in seeds]
    assert all(r.error is None for r in per_run)
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)
    # without detection (FD_ACT_EN = 0) the flights differ: the comparison above sees the re-allocation
    off = run_batch(sc, seeds[:1], {"params.FD_ACT_EN": 0})
    assert _rows(off) != _rows(batch[:1])


MISSION: dict[str, Any] = {
    "name": "box_mission",
    "vehicle": "iris",
    "duration": 40.0,
    "wind": {"speed": 2.0, "direction_deg": 120.0, "turbulence": "light"},
    "params": {"RTL_RETURN_ALT": 6.0},
    "events": [
        {"at": 0.5, "command": "arm"},
        {"at": 0.6, "command": "mission", "waypoints": [[0.0, 0.0, -4.0], [8.0, 0.0, -4.0], [8.0, 6.0, -5.0]],
         "hold_s": 1.0, "speed": 3.0, "end": "rtl"},
        {"at": 3.0, "fault": "motor", "rotor": 2, "efficiency": 0.9, "duration": 1.0},
    ],
    "checks": [
        {"kind": "mode", "mode": "mission", "from": 0.7, "to": 9.0},
        {"kind": "mode", "mode": "rtl", "from": 12.0},
        {"kind": "lands_near_home", "radius_m": 1.0},
        {"kind": "disarmed", "by": 30.0},
    ],
}


def test_a_mission_batches_bit_identical_to_per_run() -> None:
    """A mission (speed item, takeoff, three waypoints with a hold, RTL at the end) in wind, with a
    weak motor on the way, flies on every batch row and each row equals its per-run flight field
    for field; the rows really flew it (every waypoint reached, RTL landed them at home)."""
    sc = Scenario(MISSION)
    seeds = [0, 1, 2]
    check_batchable(sc)
    run = BatchRun(sc, seeds, {})
    run.run()
    assert [m.index for m in run.stack.missions] == [5, 5, 5]  # the RTL item (0 speed, 1 takeoff, 2-4 waypoints)
    assert run.stack.rows.rtl_phase.tolist() == [3, 3, 3] and not run.stack.rows.armed.any()
    batch = run.results(0.0)
    per_run = [sweep.run_one(sc, s, {}) for s in seeds]
    assert all(r.passed for r in per_run), [r.failures for r in per_run]
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)


def test_an_offboard_stream_batches_bit_identical_to_per_run() -> None:
    """An offboard position setpoint streamed for 4 s (OFFBOARD, then the setpoint-loss failsafe
    holds), then a velocity setpoint: batch rows equal the per-run flights."""
    data = {
        "name": "offboard", "vehicle": "iris", "duration": 16.0,
        "events": [
            {"at": 0.5, "command": "arm"},
            {"at": 0.6, "command": "takeoff", "altitude": 3.0},
            {"at": 5.0, "command": "setpoint", "position": [3.0, -2.0, -4.0], "yaw_deg": 45.0, "stream_s": 4.0},
            {"at": 11.0, "command": "setpoint", "velocity": [1.0, 0.0, 0.0], "stream_s": 2.0},
        ],
        "checks": [
            {"kind": "mode", "mode": "offboard", "from": 5.1, "to": 9.0},
            {"kind": "position", "position": [3.0, -2.0, -4.0], "radius_m": 0.5, "from": 8.5, "to": 9.0},
            {"kind": "mode", "mode": "hold", "from": 10.3, "to": 10.9},
        ],
    }  # fmt: skip
    sc = Scenario(data)
    check_batchable(sc)
    batch = run_batch(sc, [0, 1], {})
    per_run = [sweep.run_one(sc, s, {}) for s in [0, 1]]
    assert all(r.passed for r in per_run), [r.failures for r in per_run]
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)


TESTED_ABOVE = ("low_battery_rtl", "motor_failure_hexa")


@pytest.mark.parametrize("path", [p for p in sorted(SCENARIOS.glob("*.toml")) if p.stem not in TESTED_ABOVE],
                         ids=lambda p: p.stem)  # fmt: skip
def test_every_example_scenario_batches_bit_identical_or_says_why_not(path: Path) -> None:
    """The other shipped scenarios (a PX4-style mission, gusts, a degraded motor): each either
    batches with every row equal to its per-run flight, or is refused with the reason (the filter
    estimator's)."""
    sc = load(path)
    if sc.spec.estimator != "truth":
        with pytest.raises(BatchUnsupportedError, match="estimator"):
            check_batchable(sc)
        return
    seeds = [0, 1]
    batch = run_batch(sc, seeds, {})
    per_run = [sweep.run_one(sc, s, {}) for s in seeds]
    assert all(r.error is None and r.passed for r in per_run), [r.failures for r in per_run]
    _same(per_run, batch)
    assert _rows(per_run) == _rows(batch)
