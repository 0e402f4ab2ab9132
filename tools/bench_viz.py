#!/usr/bin/env python
"""The flight recorder's cost per step, recording off vs on (a benchmark script, not a test).

    python tools/bench_viz.py                  # 24 blocks of one 8 s batch per case
    python tools/bench_viz.py --blocks 8       # quicker, noisier

See `sitl/viz/bench.py` for what is measured and how.
"""

from __future__ import annotations

import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(REPO))

from sitl.viz.bench import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
