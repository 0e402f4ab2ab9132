"""`sitl sweep`: (being built for issue 7)."""

from __future__ import annotations

import argparse
import sys


def add_sweep_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="(issue 7, not built yet)")
    p.set_defaults(func=_not_yet)


def _not_yet(_: argparse.Namespace) -> int:
    print("sitl: error: `sitl sweep` is not built yet", file=sys.stderr)
    return 2
