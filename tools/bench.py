#!/usr/bin/env python
"""Benchmark the SITL dynamics core (a benchmark script, not a test).

Measures, in one run on one machine:

* single-vehicle steps/s for the iris at dt = 4000 µs: RK4, semi-implicit Euler, RK4 with 4 substeps;
* batch vehicle-steps/s at N = 1, 100, 1,000 and 10,000 (RK4, one (N, C) command array per step);
* RotorPy's `Multirotor.step` (crazyflie params, aero on, scipy RK45) against our crazyflie config
  on the same hover scenario at the same step (0.004 s), and the ratio ours / RotorPy;
* the first-call time of `Simulation(...).step(...)` in a fresh interpreter, with the numba
  on-disk cache warm (and, unless --quick, with an empty cache, i.e. the real compile time).

Every case flies airborne near hover with a small time-varying command perturbation. The
commands are generated before the timed loop; the vehicles are reset (outside the timer) every
10 s of sim time so they stay near hover. Each case is warmed up first, each timed loop runs for
at least `--seconds` of wall time, and the best of `--repeats` repeats is reported.

    python tools/bench.py                  # full run, markdown table on stdout
    python tools/bench.py --quick          # CI smoke run (short loops, no empty-cache compile)
    python tools/bench.py --json out.json  # also write the results as JSON
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from sitl.simulation import Simulation  # noqa: E402
from sitl.world import World  # noqa: E402

DT_US = 4000
DT = DT_US * 1e-6
ALTITUDE = 100.0  # m above the ground (NED down = −100) so nothing ever touches down
PERIOD = 50  # command frames per perturbation cycle (0.2 s at 250 Hz)
SEGMENT = 2500  # steps between (untimed) resets: 10 s of sim time
AMPLITUDE = 0.02  # relative command perturbation around hover
BATCH_SIZES = (1, 100, 1_000, 10_000)
ROTORPY_MISSING = "rotorpy not installed (pip install .[bench])"


@dataclass
class Row:
    case: str
    count: int  # vehicles per step call
    calls_per_s: float | None = None  # sim.step calls per second
    vehicle_steps_per_s: float | None = None
    us_per_call: float | None = None
    steps_timed: int = 0
    repeats_s: list[float] = field(default_factory=list)  # wall time of each repeat
    airborne: bool = True
    ours: bool = True
    same_scenario_as_rotorpy: bool = False
    note: str = ""
    vs_rotorpy: float | None = None


# --- machine ---------------------------------------------------------------------------------
def machine_info() -> dict[str, Any]:
    import numba

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 1
    info: dict[str, Any] = {
        "cpu": cpu,
        "cores_logical": os.cpu_count(),
        "cores_usable": usable,
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threading_layer_env": os.environ.get("NUMBA_THREADING_LAYER", ""),
    }
    try:
        import scipy

        info["scipy"] = scipy.__version__
    except ImportError:
        info["scipy"] = None
    try:
        from importlib.metadata import version

        info["rotorpy"] = version("rotorpy")
    except Exception:
        info["rotorpy"] = None
    return info


# --- commands --------------------------------------------------------------------------------
def perturbed(center: np.ndarray, count: int | None, seed: int = 0) -> np.ndarray:
    """PERIOD frames of `center` × (1 + a·sin(2π k/PERIOD + φ)), φ per rotor (and per vehicle).

    Shape (PERIOD, C) if `count` is None, else (PERIOD, count, C). The sines are zero-mean over
    a cycle, so the vehicle wobbles around hover instead of flying off.
    """
    center = np.asarray(center, dtype=float)
    c = center.shape[-1]
    rng = np.random.default_rng(seed)
    k = np.arange(PERIOD)[:, None, None]
    phase = rng.uniform(0.0, 2 * np.pi, size=(1, count or 1, c))
    frames = center * (1.0 + AMPLITUDE * np.sin(2 * np.pi * k / PERIOD + phase))
    frames = np.ascontiguousarray(frames)
    return frames[:, 0, :].copy() if count is None else frames


# --- timing ----------------------------------------------------------------------------------
def timed(
    run: Callable[[int], tuple[float, bool]], seconds: float, repeats: int, min_steps: int = 20
) -> tuple[float, int, list[float], bool]:
    """Best seconds per step of `run(n) -> (elapsed, airborne)` over `repeats` loops of ≥ `seconds`.

    `run(n)` must do n steps and return only the time spent stepping. A short calibration
    (untimed for the result) picks n so each repeat lasts at least `seconds`.
    """
    n, elapsed = 4, 0.0
    while True:  # calibrate: grow n until a loop takes ≥ 5 % of the target
        elapsed, _ = run(n)
        if elapsed >= 0.05 * seconds or n >= 1 << 24:
            break
        n *= 4
    steps = max(min_steps, int(np.ceil(n * seconds / max(elapsed, 1e-9) * 1.05)))
    walls, airborne = [], True
    for _ in range(repeats):
        wall, ok = run(steps)
        walls.append(wall)
        airborne &= ok
    return min(walls) / steps, steps, walls, airborne


def ours_runner(
    sim: Simulation, frames: np.ndarray, reset: dict[str, Any], kind: str
) -> Callable[[int], tuple[float, bool]]:
    """A `run(n)` stepping `sim` n times through `frames`, reset (untimed) every SEGMENT steps."""
    sequences: dict[int, list[np.ndarray]] = {}

    def run(n: int) -> tuple[float, bool]:
        total, done, airborne = 0.0, 0, True
        while done < n:
            seg = min(SEGMENT, n - done)
            seq = sequences.get(seg)
            if seq is None:
                seq = sequences[seg] = [frames[i % PERIOD] for i in range(seg)]
            sim.reset(**reset)
            step = sim.step
            if kind == "actuators":
                t0 = time.perf_counter()
                for cmd in seq:
                    step(actuators=cmd)
                total += time.perf_counter() - t0
            else:
                t0 = time.perf_counter()
                for cmd in seq:
                    step(rotor_speeds=cmd)
                total += time.perf_counter() - t0
            airborne &= bool(not sim.state.landed.any() and np.isfinite(sim.state.array).all())
            done += seg
        return total, airborne

    return run


def make_sim(vehicle: str, count: int, *, world: bool = False, **kw: Any) -> Simulation | World:
    """The physics alone (`Simulation`), or physics + environment + sensors (`World`)."""
    return World(vehicle, count, seed=1, **kw) if world else Simulation(vehicle, count=count, **kw)


def bench_ours(
    case: str,
    vehicle: str,
    count: int,
    *,
    integrator: str = "rk4",
    substeps: int = 1,
    kind: str = "actuators",
    seconds: float,
    repeats: int,
    batch: bool,
    world: bool = False,
) -> Row:
    sim = make_sim(vehicle, count, world=world, dt_us=DT_US, substeps=substeps, integrator=integrator)
    hover_speed = sim.vehicle.hover_speeds()
    center = sim.vehicle.hover_commands() if kind == "actuators" else hover_speed
    frames = perturbed(center, count if batch else None)
    reset = {"position": (0.0, 0.0, -ALTITUDE), "rotor_speed": hover_speed}
    run = ours_runner(sim, frames, reset, kind)
    run(PERIOD)  # warm-up: numba cache load (or compile), thread pool start, caches
    per_call, steps, walls, airborne = timed(run, seconds, repeats)
    row = Row(
        case=case,
        count=count,
        calls_per_s=1.0 / per_call,
        vehicle_steps_per_s=count / per_call,
        us_per_call=per_call * 1e6,
        steps_timed=steps,
        repeats_s=walls,
        airborne=airborne,
    )
    notes = []
    if not airborne:
        notes.append("vehicle left hover (landed or non-finite) during the run")
    row.note = "; ".join(notes)
    return row


# --- RotorPy ---------------------------------------------------------------------------------
def bench_rotorpy(seconds: float, repeats: int) -> Row:
    row = Row(
        case="RotorPy Multirotor.step (crazyflie, aero, RK45)", count=1, ours=False, same_scenario_as_rotorpy=True
    )
    try:
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        row.note = ROTORPY_MISSING
        return row
    try:
        # RotorPy hovers on k_eta Ω² = m g / 4 (g = 9.81 there).
        hover = np.full(
            quad_params["num_rotors"],
            np.sqrt(quad_params["mass"] * 9.81 / quad_params["num_rotors"] / quad_params["k_eta"]),
        )
        initial = {
            "x": np.array([0.0, 0.0, ALTITUDE]),
            "v": np.zeros(3),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": hover.copy(),
        }
        vehicle = Multirotor(quad_params, initial_state=initial, control_abstraction="cmd_motor_speeds", aero=True)
        frames = perturbed(hover, None)
        controls = [{"cmd_motor_speeds": frames[k]} for k in range(PERIOD)]
        sequences: dict[int, list[dict[str, np.ndarray]]] = {}

        def run(n: int) -> tuple[float, bool]:
            total, done, ok = 0.0, 0, True
            while done < n:
                seg = min(SEGMENT, n - done)
                seq = sequences.get(seg)
                if seq is None:
                    seq = sequences[seg] = [controls[i % PERIOD] for i in range(seg)]
                state = {key: np.array(value, dtype=float) for key, value in initial.items()}
                step = vehicle.step
                t0 = time.perf_counter()
                for control in seq:
                    state = step(state, control, DT)
                total += time.perf_counter() - t0
                ok &= bool(all(np.isfinite(v).all() for v in state.values()))
                done += seg
            return total, ok

        run(PERIOD)
        per_call, steps, walls, ok = timed(run, seconds, repeats, min_steps=10)
    except Exception as e:  # report, don't crash the rest of the benchmark
        row.note = f"RotorPy failed: {type(e).__name__}: {e}"
        return row
    row.calls_per_s = row.vehicle_steps_per_s = 1.0 / per_call
    row.us_per_call = per_call * 1e6
    row.steps_timed, row.repeats_s, row.airborne = steps, walls, ok
    if not ok:
        row.note = "RotorPy state became non-finite"
    return row


# --- cold start ------------------------------------------------------------------------------
COLD_SCRIPT = textwrap.dedent("""
    import json, time
    t0 = time.perf_counter()
    from sitl.simulation import Simulation
    from sitl.model.integrators import step_batch
    t1 = time.perf_counter()
    sim = Simulation("iris")
    t2 = time.perf_counter()
    sim.step(actuators=sim.vehicle.hover_commands())
    t3 = time.perf_counter()
    sim.step(actuators=sim.vehicle.hover_commands())
    t4 = time.perf_counter()
    stats = step_batch.stats
    print(json.dumps({"import_s": t1 - t0, "construct_s": t2 - t1, "first_step_s": t3 - t2,
                      "second_step_s": t4 - t3, "cache_hits": sum(stats.cache_hits.values()),
                      "cache_misses": sum(stats.cache_misses.values())}))
""")


def cold_start(label: str, env_extra: dict[str, str]) -> dict[str, Any]:
    env = dict(os.environ)
    env.update(env_extra)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", COLD_SCRIPT], capture_output=True, text=True, env=env, cwd=str(REPO), timeout=900
    )
    wall = time.perf_counter() - t0
    result: dict[str, Any] = {"label": label, "process_wall_s": wall, "returncode": proc.returncode}
    if proc.returncode == 0:
        try:
            result.update(json.loads(proc.stdout.strip().splitlines()[-1]))
        except (ValueError, IndexError):
            result["error"] = f"unparsable output: {proc.stdout[-500:]!r}"
    else:
        result["error"] = proc.stderr.strip()[-1000:]
    return result


# --- report ----------------------------------------------------------------------------------
def fmt_rate(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}"


def fmt_us(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x:,.2f}" if x < 100 else f"{x:,.0f}"


def markdown(rows: Sequence[Row], cold: Sequence[dict[str, Any]], info: dict[str, Any], args: Any) -> str:
    out = ["## Machine", ""]
    out.append(f"- CPU: {info['cpu']} ({info['cores_logical']} logical cores, {info['cores_usable']} usable)")
    out.append(
        f"- Python {info['python']} ({info['implementation']}), numpy {info['numpy']}, numba {info['numba']}, "
        f"scipy {info['scipy']}, rotorpy {info['rotorpy'] or 'not installed'}"
    )
    out.append(f"- {info['platform']}")
    out.append(
        f"- dt {DT_US} µs; best of {args.repeats} repeats of ≥ {args.seconds:g} s each"
        + (" (--quick)" if args.quick else "")
    )
    out += [
        "",
        "## Step throughput",
        "",
        "| case | N | steps/s (vehicle-steps/s) | µs per step | vs RotorPy |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        if r.vehicle_steps_per_s is None:
            out.append(f"| {r.case}: {r.note} | {r.count:,} | — | — | — |")
            continue
        vs = "—" if r.vs_rotorpy is None else f"{r.vs_rotorpy:,.1f}×"
        if r.same_scenario_as_rotorpy and r.ours:
            vs = f"**{vs}**"
        elif not r.ours:
            vs = "1.0×"
        case = r.case + (f" ⚠ {r.note}" if r.note else "")
        out.append(f"| {case} | {r.count:,} | {fmt_rate(r.vehicle_steps_per_s)} | {fmt_us(r.us_per_call)} | {vs} |")
    out += [
        "",
        "µs per step is the wall time of one `sim.step` call (all N vehicles); steps/s counts "
        'vehicle-steps (N × calls/s). "vs RotorPy" is vehicle-steps/s over RotorPy\'s '
        "steps/s; only the bold crazyflie row flies the same vehicle and scenario "
        "(RotorPy's mass, rotor and aero constants; our config's inertia; the same commanded "
        "rotor speeds, hover, step and RK order 4 vs RotorPy's adaptive RK45), the others are for scale.",
        "",
        "## First call in a fresh interpreter (`python -c ...`)",
        "",
        "| numba cache | import (s) | Simulation() (s) | first step (s) | second step (µs) | cache hits/misses |"
        " process wall (s) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for c in cold:
        if "error" in c:
            out.append(
                f"| {c['label']} | failed: {c['error'].splitlines()[-1] if c['error'] else '?'} "
                f"| | | | | {c['process_wall_s']:.2f} |"
            )
            continue
        out.append(
            f"| {c['label']} | {c['import_s']:.3f} | {c['construct_s']:.3f} | {c['first_step_s']:.3f} | "
            f"{c['second_step_s'] * 1e6:,.1f} | {c['cache_hits']}/{c['cache_misses']} | "
            f"{c['process_wall_s']:.2f} |"
        )
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="short loops for a CI smoke run")
    parser.add_argument("--json", metavar="PATH", help="also write the results to PATH as JSON")
    parser.add_argument(
        "--seconds", type=float, default=None, help="minimum wall time per repeat (default 1, quick 0.1)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per case; the best is reported")
    args = parser.parse_args(argv)
    if args.seconds is None:
        args.seconds = 0.1 if args.quick else 1.0
    seconds, repeats = args.seconds, args.repeats

    info = machine_info()
    print(f"# sitl benchmark — {info['cpu']}", file=sys.stderr)

    # Warm the numba on-disk cache (and compile, if it is stale) before anything is timed.
    t0 = time.perf_counter()
    for method in ("rk4", "semi-implicit-euler"):
        warm = Simulation("iris", dt_us=DT_US, integrator=method)
        warm.step(actuators=warm.vehicle.hover_commands())
        warm.step(rotor_speeds=warm.vehicle.hover_speeds())
    warm_s = time.perf_counter() - t0
    print(f"warm-up (cache load / compile) {warm_s:.2f} s", file=sys.stderr)

    cases: list[tuple[str, dict[str, Any]]] = [
        ("iris RK4", {"vehicle": "iris", "count": 1, "batch": False}),
        (
            "iris semi-implicit Euler",
            {"vehicle": "iris", "count": 1, "batch": False, "integrator": "semi-implicit-euler"},
        ),
        ("iris RK4, 4 substeps", {"vehicle": "iris", "count": 1, "batch": False, "substeps": 4}),
    ]
    cases += [("iris RK4 batch, (N, C) commands", {"vehicle": "iris", "count": n, "batch": True}) for n in BATCH_SIZES]
    cases += [
        ("iris RK4 + environment + sensors (World)", {"vehicle": "iris", "count": n, "batch": True, "world": True})
        for n in BATCH_SIZES
    ]
    cases.append(
        (
            "crazyflie RK4, rotor-speed commands (ours)",
            {"vehicle": "crazyflie", "count": 1, "batch": False, "kind": "rotor_speeds"},
        )
    )

    rows: list[Row] = []
    for case, kw in cases:
        print(f"  {case} N={kw['count']} …", file=sys.stderr, flush=True)
        row = bench_ours(case, seconds=seconds, repeats=repeats, **kw)
        row.same_scenario_as_rotorpy = kw["vehicle"] == "crazyflie"
        rows.append(row)
    print("  RotorPy …", file=sys.stderr, flush=True)
    rotorpy = bench_rotorpy(seconds, repeats)
    rows.append(rotorpy)
    if rotorpy.vehicle_steps_per_s:
        for r in rows:
            if r.ours and r.vehicle_steps_per_s:
                r.vs_rotorpy = r.vehicle_steps_per_s / rotorpy.vehicle_steps_per_s

    print("  cold start …", file=sys.stderr, flush=True)
    cold = [cold_start("warm (on-disk cache present)", {})]
    if not args.quick:
        with tempfile.TemporaryDirectory(prefix="sitl-bench-numba-") as cache_dir:
            cold.append(cold_start("empty (fresh NUMBA_CACHE_DIR: full compile)", {"NUMBA_CACHE_DIR": cache_dir}))
            cold.append(cold_start("warm again (cache just written)", {"NUMBA_CACHE_DIR": cache_dir}))

    print(markdown(rows, cold, info, args))

    if args.json:
        payload = {
            "machine": info,
            "settings": {
                "dt_us": DT_US,
                "seconds": seconds,
                "repeats": repeats,
                "quick": args.quick,
                "perturbation": AMPLITUDE,
                "period_steps": PERIOD,
                "reset_every_steps": SEGMENT,
                "altitude_m": ALTITUDE,
            },
            "warmup_s": warm_s,
            "rows": [asdict(r) for r in rows],
            "cold_start": cold,
        }
        Path(args.json).write_text(json.dumps(payload, indent=2) + "\n")
        print(f"\nwrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
