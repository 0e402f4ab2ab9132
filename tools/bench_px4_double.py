"""How busy the emulator's serving thread is in lockstep with the PX4-contract double at
`--speed max` (issue 13: "idle most of each step"). Prints one line per run (not a test).

    python3 tools/bench_px4_double.py                      # 10 s window, after 1,500 steps
    python3 tools/bench_px4_double.py --profile x.txt      # and a py-spy raw profile (--gil) of the window

`sitl run --autopilot px4 --speed max` runs as its own process; the double
(`tests/support/px4_double.py`, pymavlink only: PX4's side as SimulatorMavlink.cpp plays it)
connects from this one, so the pace is the double's. Over the window: steps/s, and each busy
thread's CPU time (utime + stime from /proc/PID/task/TID/stat) as a share of wall time and per
step. The share scales with the pace the double sets; the CPU per step is what the emulator
costs.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "support"))

from px4_double import Px4Double  # noqa: E402 (the support directory goes on the path first)

TICK = os.sysconf("SC_CLK_TCK")


def threads(pid: int) -> dict[str, tuple[float, float]]:
    """Thread id → (user + system, user) CPU seconds so far."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            fields = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the thread ended
        user, system = int(fields[11]) / TICK, int(fields[12]) / TICK
        out[tid] = (user + system, user)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instance", type=int, default=7, help="PX4 instance (port 4560 + instance)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measured window, wall s")
    parser.add_argument("--warm", type=int, default=1500, help="steps before the window")
    parser.add_argument("--profile", type=Path, help="also record the window with py-spy (raw, --gil) here")
    args = parser.parse_args()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    command = [sys.executable, "-m", "sitl.cli", "run", "--autopilot", "px4", "--speed", "max"]
    command += ["--instance", str(args.instance), "--log-level", "warning"]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        double = Px4Double(4560 + args.instance, system_id=args.instance + 1, connect_timeout_s=120.0).start()
        double.wait_sensors(args.warm, timeout=180.0)
        before, wall0, steps0 = threads(proc.pid), time.monotonic(), len(double.sensors)
        spy = None
        if args.profile:
            spy = subprocess.Popen(
                ["py-spy", "record", "-r", "200", "--format", "raw", "--threads", "--gil", "-d",
                 str(round(args.seconds)), "-p", str(proc.pid), "-o", str(args.profile)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
        time.sleep(args.seconds)
        after, wall1, steps1 = threads(proc.pid), time.monotonic(), len(double.sensors)
        wall, steps = wall1 - wall0, steps1 - steps0
        print(f"{steps / wall:,.0f} steps/s ({steps * 0.004 / wall:.1f}× real time) over {wall:.1f} s")
        for tid, (cpu, user) in after.items():
            used, user_used = cpu - before.get(tid, (0.0, 0.0))[0], user - before.get(tid, (0.0, 0.0))[1]
            if used > 0.01 * wall:
                print(
                    f"  thread {tid}: busy {used / wall:.1%} of wall time, {used / steps * 1e6:.0f} µs CPU per step "
                    f"(user {user_used / steps * 1e6:.0f}, system {(used - user_used) / steps * 1e6:.0f})"
                )
        if spy is not None:
            spy.wait(60)
        double.stop()
    finally:
        proc.terminate()
        proc.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
