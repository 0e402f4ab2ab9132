"""Figures of the built-in flight stack on every shipped vehicle (one default gain set).

    python3 tools/tune_control.py [--vehicle iris ...] [--estimator truth|filter] [--set NAME=VALUE ...]

Per vehicle: takeoff to 10 m (overshoot, time to within ±0.2 m for good, hold std), a 20 m
square mission at MPC_XY_CRUISE (worst horizontal overshoot past a waypoint, worst altitude
deviation in cruise), RTL landing error, and the cost of `FlightStack.update` (µs per call,
measured here: the stack itself never reads a clock).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sitl.control.estimator import make_estimator
from sitl.control.interface import Battery, MissionItem, MissionState, Mode
from sitl.control.stack import FlightStack
from sitl.world import World


def fly(vehicle: str, estimator: str, params: dict[str, float]) -> dict[str, float]:
    world = World(vehicle)
    stack = FlightStack(world.vehicle, world.environment.home, params={"RTL_RETURN_ALT": 10.0, **params})
    est = make_estimator(estimator, world, 0)
    log: list[np.ndarray] = []
    cost = [0.0, 0]
    e = est.update(world)

    def step() -> None:
        nonlocal e
        battery = Battery(12.0, 5.0, float(world.sim.state.state_of_charge[0]))
        t0 = time.perf_counter()
        u = stack.update(world.time_us, e, battery)
        cost[0] += time.perf_counter() - t0
        cost[1] += 1
        world.step(actuators=u)
        e = est.update(world)
        stack.drain_events()
        log.append(world.last_truth.position[0].copy())

    def run(seconds: float, until=None) -> float:  # type: ignore[no-untyped-def]
        end = world.time_us + round(seconds * 1e6)
        while world.time_us < end:
            step()
            if until is not None and until():
                break
        return world.time_us * 1e-6

    run(2.0, lambda: e.valid)
    step()  # the stack sees an estimate at its next update
    assert stack.arm().accepted, stack.prearm_failures()
    armed_at = len(log)
    stack.takeoff(10.0)
    run(25.0, lambda: stack.mode == Mode.HOLD)
    run(6.0)
    z = -np.array(log[armed_at:])[:, 2]
    outside = np.nonzero(np.abs(z - 10.0) > 0.2)[0]
    settle = (outside[-1] + 1) * 0.004 if len(outside) else 0.0  # s after the takeoff command
    out = {
        "overshoot_m": float(z.max() - 10.0),
        "settle_s": float(settle),
        "hold_std_m": float(z[-750:].std()),
    }
    square = [(20.0, 0.0), (20.0, 20.0), (0.0, 20.0), (0.0, 0.0)]
    items = [MissionItem(seq=i, frame=1, command=16, x=n, y=east, z=-10.0) for i, (n, east) in enumerate(square)]
    stack.upload_mission(items)
    stack.start_mission()
    start = len(log)
    run(80.0, lambda: stack.mission_state == MissionState.COMPLETE)
    track = np.array(log[start:])
    out["mission_s"] = len(track) * 0.004
    out["mission_alt_dev_m"] = float(np.abs(track[:, 2] + 10.0).max())
    out["wp1_overshoot_m"] = float(track[:, 0].max() - 20.0)
    stack.return_to_launch()
    run(90.0, lambda: not stack.armed)
    p = world.last_truth.position[0]
    out["rtl_error_m"] = float(math.hypot(p[0], p[1]))
    out["landed"] = float(world.sim.state.landed[0])
    out["update_us"] = cost[0] / max(cost[1], 1) * 1e6
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--vehicle", nargs="*", default=["iris", "x500", "crazyflie", "hexa_x"])
    ap.add_argument("--estimator", default="truth", choices=["truth", "filter"])
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    params = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    rows = {v: fly(v, args.estimator, params) for v in args.vehicle}
    keys = list(next(iter(rows.values())))
    print(f"{'vehicle':<10}" + "".join(f"{k:>18}" for k in keys))
    for v, r in rows.items():
        print(f"{v:<10}" + "".join(f"{r[k]:>18.3f}" for k in keys))


if __name__ == "__main__":
    main()
