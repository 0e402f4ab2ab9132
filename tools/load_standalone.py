"""Load: how many standalone vehicles (built-in flight stack, hovering at 5 m, telemetry out to a
ground station that keeps up) one process steps at real time or faster. Reuses
tools/bench_standalone.py's measurement (`--speed max`, so a real-time factor ≥ 1 means that many
vehicles hold 1×); increases N until the factor drops below 1. Prints a markdown table.

    python tools/load_standalone.py                   # truth estimator, N = 1, 2, 4, 6, 8, 12, 16
    python tools/load_standalone.py --estimator filter --counts 1,2,4
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_standalone import measure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--counts", default="1,2,4,6,8,12,16")
    parser.add_argument("--estimator", default="truth", choices=("truth", "filter"))
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    print(f"# standalone load, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, estimator {args.estimator}, {args.steps} steps\n")  # fmt: skip
    print("| N | loop steps/s | sim steps/s per vehicle at 1× | real-time factor | holds 1× |")
    print("|---:|---:|---:|---:|---|")
    for count in (int(c) for c in args.counts.split(",")):
        rate, factor, _ = measure(count, args.steps, args.estimator)
        print(f"| {count} | {rate:,.0f} | {min(250.0, 250.0 * factor):.0f} | {factor:.2f}× | "
              f"{'yes' if factor >= 1 else 'no'} |", flush=True)  # fmt: skip
        if factor < 1:
            break


if __name__ == "__main__":
    main()
