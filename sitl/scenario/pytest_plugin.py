"""pytest plugin for mavsitl: fixtures that fly the built-in controller, with a Rerun recording of
every failing test, so a red test can be *looked at* (`sitl view PATH`) instead of re-run under a
debugger.

Registered through the `pytest11` entry point (installing mavsitl is enough):

    def test_hover(sitl_vehicle):                   # a started, step-controllable ScenarioRun
        sitl_vehicle.stack.arm()
        sitl_vehicle.stack.takeoff(5.0)
        sitl_vehicle.run_until(10.0)
        assert ...

    def test_wind(sitl_scenario):                   # run a scenario file or a Scenario object
        result = sitl_scenario("tests/scenarios/hover_wind.toml")
        assert result.passed, result.summary()      # or sitl_scenario.assert_passes(...)

    @pytest.mark.sitl(vehicle="x500", seed=7, record="always")
    def test_x500(sitl_vehicle): ...

Options: `--sitl-seed N` (default 0: the seed of every fixture's run unless the marker names one;
printed in the header so a failure can be reproduced), `--sitl-record {never,failure,always}`
(default failure) and `--sitl-record-dir DIR` (default `<rootdir>/.sitl-recordings`).

A test that used a fixture and failed (in setup, call or teardown) keeps its `.rrd`; its report
ends with `sitl recording: PATH (open with `sitl view PATH`)`, and the path is the
`sitl_recording` user property (a `<property>` in `--junit-xml`). A passing test's recording is
deleted (unless `always`), so the directory holds exactly the failures of the last runs.

Heavy imports (the scenario runner, numba, rerun) happen inside the fixtures: this module is
imported by every pytest session in an environment where mavsitl is installed.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    from sitl.scenario.result import ScenarioResult

RECORD_MODES = ("never", "failure", "always")
DEFAULT_RECORD_DIR = ".sitl-recordings"
PROPERTY = "sitl_recording"  # the user property / JUnit <property> naming a kept recording
SEED_PROPERTY = "sitl_seed"


# ------------------------------------------------------------------------------------ options


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("sitl", "mavsitl scenarios (sitl_vehicle / sitl_scenario fixtures)")
    group.addoption(
        "--sitl-seed",
        type=int,
        default=None,
        metavar="N",
        help="seed of every sitl fixture's run unless its marker names one (default 0, or the sitl_seed ini value)",
    )
    group.addoption(
        "--sitl-record",
        choices=RECORD_MODES,
        default=None,
        help="keep a Rerun recording (.rrd) of tests that fail (default), of every test, or of none",
    )
    group.addoption(
        "--sitl-record-dir",
        default=None,
        metavar="DIR",
        help=f"where recordings go (default <rootdir>/{DEFAULT_RECORD_DIR})",
    )
    parser.addini("sitl_seed", "default for --sitl-seed", default="0")
    parser.addini("sitl_record", "default for --sitl-record", default="failure")
    parser.addini("sitl_record_dir", "default for --sitl-record-dir", default="")


@dataclass(frozen=True)
class Settings:
    """The session's sitl settings, resolved once from options, ini and defaults."""

    seed: int
    record: str
    record_dir: Path


SETTINGS = pytest.StashKey[Settings]()
TEST_STATE = pytest.StashKey["TestRecordings"]()


def _settings(config: pytest.Config) -> Settings:
    seed = config.getoption("sitl_seed")
    if seed is None:
        try:
            seed = int(str(config.getini("sitl_seed")) or 0)
        except ValueError:
            bad = config.getini("sitl_seed")
            raise pytest.UsageError(f"sitl_seed ini value must be an integer, got {bad!r}") from None
    record = config.getoption("sitl_record") or str(config.getini("sitl_record")) or "failure"
    if record not in RECORD_MODES:
        raise pytest.UsageError(f"sitl_record must be one of {', '.join(RECORD_MODES)}, got {record!r}")
    where = config.getoption("sitl_record_dir") or str(config.getini("sitl_record_dir"))
    if where:
        record_dir = Path(where)
        if not record_dir.is_absolute():
            record_dir = Path(config.invocation_params.dir) / record_dir
    else:
        record_dir = config.rootpath / DEFAULT_RECORD_DIR
    return Settings(seed=int(seed), record=record, record_dir=record_dir)


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "sitl(vehicle='iris', seed=None, record=None, **scenario): settings of the sitl_vehicle / "
        "sitl_scenario fixtures for this test (vehicle name or path, seed instead of --sitl-seed, "
        "record never|failure|always instead of --sitl-record; other keywords go to the Scenario)",
    )
    config.stash[SETTINGS] = _settings(config)


def pytest_report_header(config: pytest.Config) -> str:
    s = config.stash[SETTINGS]
    return f"sitl: seed {s.seed} (--sitl-seed), recordings: {s.record} -> {_shown(s.record_dir)}"


# ------------------------------------------------------------------------------------ per-test state


@dataclass
class TestRecordings:
    """What the sitl fixtures of one test wrote, and whether the test failed: decided at teardown."""

    __test__ = False  # not a test class, whatever pytest's collection thinks of the name

    nodeid: str
    record: str
    seed: int
    paths: list[Path] = field(default_factory=list)
    failed: bool = False
    runs: list[Any] = field(default_factory=list)  # open ScenarioRuns (sitl_vehicle), to note a failure in

    def new_path(self, record_dir: Path) -> Path:
        """A fresh .rrd path for this test: the node id made filesystem-safe, numbered from the second."""
        stem = re.sub(r"[^A-Za-z0-9_.\-\[\]]+", "_", self.nodeid.replace("::", "__")).strip("._") or "test"
        stem = stem[-150:]  # file names have limits; the end (test name, params) tells tests apart
        n = len(self.paths)
        path = record_dir / (f"{stem}.rrd" if n == 0 else f"{stem}-{n + 1}.rrd")
        self.paths.append(path)
        return path


def _state(request: pytest.FixtureRequest) -> TestRecordings:
    """This test's TestRecordings, created on first use with the marker's seed/record applied."""
    item: pytest.Item = request.node
    if TEST_STATE not in item.stash:
        settings = request.config.stash[SETTINGS]
        mark = _mark_kwargs(item)
        record = mark.get("record", None) or settings.record
        if record not in RECORD_MODES:
            raise pytest.UsageError(f"{item.nodeid}: sitl marker record={record!r}: expected one of {RECORD_MODES}")
        seed = mark.get("seed", None)
        item.stash[TEST_STATE] = TestRecordings(
            nodeid=item.nodeid, record=record, seed=settings.seed if seed is None else int(seed)
        )
        item.user_properties.append((SEED_PROPERTY, item.stash[TEST_STATE].seed))
    return item.stash[TEST_STATE]


def _mark_kwargs(item: pytest.Item) -> dict[str, Any]:
    """The closest `sitl` marker's keywords merged over the outer ones (class, module)."""
    merged: dict[str, Any] = {}
    for mark in reversed(list(item.iter_markers("sitl"))):
        if mark.args:
            merged["vehicle"] = mark.args[0]
        merged.update(mark.kwargs)
    return merged


def _shown(path: Path) -> str:
    """A path as a user would type it: relative to the current directory when under it."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _footer(paths: list[Path]) -> str:
    return "\n".join(f"sitl recording: {_shown(p)} (open with `sitl view {_shown(p)}`)" for p in paths)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """Learn pass/fail per phase; on a failing phase name the recording(s) in the report; after the
    teardown phase (every fixture closed, so every file is complete) keep or delete the files."""
    outcome = yield
    report: pytest.TestReport = outcome.get_result()  # type: ignore[attr-defined]
    state = item.stash.get(TEST_STATE, None)
    if state is None:
        return
    if report.failed:
        state.failed = True
        _note_failure(state, report)
        written = [p for p in state.paths if p.is_file()]  # a run that failed to start left no file
        if written and state.record != "never":
            footer = _footer(written)
            longrepr = report.longrepr
            if hasattr(longrepr, "addsection"):
                longrepr.addsection("sitl", footer)  # type: ignore[union-attr]
            else:
                report.sections.append(("sitl", footer))
    if report.when != "teardown":
        return
    keep = state.record == "always" or (state.record == "failure" and state.failed)
    for path in state.paths:
        if keep and path.is_file():
            entry = (PROPERTY, str(path))
            report.user_properties.append(entry)
        elif not keep:
            with contextlib.suppress(OSError):
                path.unlink()
    kept = [p for p in state.paths if keep and p.is_file()]
    if kept:
        item.config.stash.setdefault(_KEPT, []).extend(kept)
    if keep and state.failed and not kept and state.paths:
        report.sections.append(("sitl", "sitl recording: none was written (the run did not start or its file failed)"))


_KEPT = pytest.StashKey[list[Path]]()


def _note_failure(state: TestRecordings, report: pytest.TestReport) -> None:
    """Put the failure into the event log of every recording still open (sitl_vehicle's), so the
    viewer shows when — in sim time — the test gave up, next to what the vehicle was doing."""
    crash = getattr(getattr(report.longrepr, "reprcrash", None), "message", None)
    lines = (crash or report.longreprtext).strip().splitlines()
    last = " ".join(lines[:2]) if lines else "failed"
    for run in state.runs:
        recorder = getattr(run, "recorder", None)
        if recorder is None:
            continue
        with contextlib.suppress(Exception):  # a note must never turn a failure into an internal error
            recorder.event(f"pytest: {state.nodeid} FAILED in {report.when}: {last[:300]}", "ERROR")


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    """One closing line with the recordings kept, so they are found without scrolling the failures."""
    kept = config.stash.get(_KEPT, [])
    if not kept:
        return
    terminalreporter.section("sitl recordings", sep="-")
    for path in kept:
        terminalreporter.write_line(f"{_shown(path)}  (sitl view {_shown(path)})")


# ------------------------------------------------------------------------------------ fixtures


_CREATED_DIR = pytest.StashKey[Path]()


def pytest_sessionfinish(session: pytest.Session) -> None:
    """A record directory this session created and left empty (every test passed) is removed, so
    a green run leaves nothing behind."""
    created = session.config.stash.get(_CREATED_DIR, None)
    if created is not None:
        with contextlib.suppress(OSError):
            created.rmdir()  # only succeeds when empty


def _record_path(request: pytest.FixtureRequest) -> Path | None:
    """A fresh recording path for one run of this test, or None when this test records nothing."""
    state = _state(request)
    if state.record == "never":
        return None
    record_dir = request.config.stash[SETTINGS].record_dir
    if not record_dir.exists():
        record_dir.mkdir(parents=True, exist_ok=True)
        request.config.stash[_CREATED_DIR] = record_dir
    path = state.new_path(record_dir)
    with contextlib.suppress(OSError):
        path.unlink()  # a stale file from an earlier session must not pass for this run's
    return path


@pytest.fixture
def sitl_seed(request: pytest.FixtureRequest) -> int:
    """The seed this test's sitl runs use: the marker's `seed=`, else `--sitl-seed` (default 0)."""
    return _state(request).seed


VEHICLE_DURATION_S = 3600.0  # an empty scenario's end: far beyond any test, so run_until never stops short


def _empty_scenario(vehicle: str, name: str, **kwargs: Any) -> Any:
    """A scenario with no timeline and no checks: the test script is the timeline. The marker's
    other keywords (`duration`, `estimator`, `wind`, `home`, `initial`…) are its fields."""
    from sitl.scenario import Scenario

    kwargs.setdefault("duration", VEHICLE_DURATION_S)
    return Scenario(name=name, vehicle=vehicle, **kwargs)


def _close_run(run: Any) -> None:
    """End a ScenarioRun so its recording is complete (footer written) before it is kept or deleted."""
    for name in ("close", "finish", "stop"):
        fn = getattr(run, name, None)
        if callable(fn):
            fn()
            return


READY_WITHIN_S = 10.0


def _until_ready(run: Any) -> None:
    """Step until the stack would arm (its estimator has an estimate: one step on truth, ≈ 0.4 s
    on the sensor filter), so a test's first `stack.arm()` is not refused for a reason the test
    did not choose; bounded, and a stack that never gets ready is handed over as it is."""
    stack = run.stack
    if stack is None:
        return
    limit_us = run.time_us + int(READY_WITHIN_S * 1e6)
    while stack.prearm_failures() and not run.done and run.time_us < limit_us:
        run.step(1)


@pytest.fixture
def sitl_vehicle(request: pytest.FixtureRequest) -> Iterator[Any]:
    """A started, step-controllable run (`ScenarioRun`) of the built-in flight stack on the
    marker's vehicle (iris by default), in an empty scenario 3600 s long: the test is the timeline.
    `sitl_vehicle.stack.arm()`, `.stack.takeoff(5.0)`, `.run_until(12.0)`, `.step(250)`,
    `.world.state`, `.time_s`… Handed over ready to arm (stepped until the pre-arm checks pass;
    `@pytest.mark.sitl(ready=False)` hands it over at t = 0). Other marker keywords are scenario
    fields (`estimator="filter"`, `wind={...}`, `duration=…`). Recorded per `--sitl-record`;
    closed after the test, so the recording is whole when it is kept."""
    state = _state(request)
    mark = _mark_kwargs(request.node)
    vehicle = mark.pop("vehicle", "iris")
    mark.pop("seed", None)
    mark.pop("record", None)
    ready = bool(mark.pop("ready", True))
    scenario = _empty_scenario(vehicle, name=request.node.name, **mark)
    path = _record_path(request)
    run = scenario.start(seed=state.seed, record=path)
    state.runs.append(run)
    if ready:
        _until_ready(run)
    try:
        yield run
    finally:
        _close_run(run)


class ScenarioRunner:
    """The `sitl_scenario` fixture: run a scenario (file path or Scenario) with the test's seed and
    recording settings, and get its ScenarioResult.

        result = sitl_scenario("tests/scenarios/hover.toml")
        result = sitl_scenario(scenario.with_overrides({"wind.speed": 5.0}), seed=3)
        sitl_scenario.assert_passes("tests/scenarios/hover.toml")     # fails with result.summary()
    """

    def __init__(self, request: pytest.FixtureRequest) -> None:
        self._request = request
        self.results: list[ScenarioResult] = []

    @property
    def seed(self) -> int:
        return _state(self._request).seed

    def load(self, source: Any) -> Any:
        """A Scenario from a path (relative: to the current directory, the rootdir, or the test's
        own directory, in that order) or a Scenario as it is."""
        if not isinstance(source, str | os.PathLike):
            return source
        from sitl.scenario import load

        path = Path(source)
        if not path.is_absolute():
            for base in (Path.cwd(), self._request.config.rootpath, Path(self._request.node.path).parent):
                if (base / path).is_file():
                    path = base / path
                    break
        return load(path)

    def __call__(
        self,
        source: Any,
        *,
        seed: int | None = None,
        overrides: dict[str, Any] | None = None,
        progress: Callable[..., Any] | None = None,
    ) -> ScenarioResult:
        scenario = self.load(source)
        if overrides:
            scenario = scenario.with_overrides(overrides)
        state = _state(self._request)
        result: ScenarioResult = scenario.run(
            seed=state.seed if seed is None else seed, record=_record_path(self._request), progress=progress
        )
        self.results.append(result)
        return result

    def assert_passes(self, source: Any, **kwargs: Any) -> ScenarioResult:
        """Run and fail the test with the result's summary (every failed check, when, expected,
        actual) unless it passed."""
        __tracebackhide__ = True
        result = self(source, **kwargs)
        assert_passed(result)
        return result


def assert_passed(result: ScenarioResult) -> None:
    """`assert result.passed, result.summary()`, without pytest's rewrite noise: the summary is the message."""
    __tracebackhide__ = True
    if result.error or not result.passed:
        pytest.fail(result.summary(), pytrace=False)


@pytest.fixture
def sitl_scenario(request: pytest.FixtureRequest) -> ScenarioRunner:
    """Run scenarios in a test: `sitl_scenario(path_or_scenario, seed=None, overrides=None)` →
    ScenarioResult (recorded; kept if the test fails). See ScenarioRunner."""
    return ScenarioRunner(request)
