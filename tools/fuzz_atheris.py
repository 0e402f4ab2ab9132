"""Coverage-guided fuzzing (atheris) of the MAVLink inputs, by hand: the Decoder over both
dialects, then every decoded message through GcsVehicle.handle and one Standalone step.

    pip install atheris
    python3 tools/fuzz_atheris.py -atheris_runs=200000            # libFuzzer flags after the script
    python3 tools/fuzz_atheris.py corpus_dir/ -max_total_time=600  # keep a corpus between runs

An exception or a non-finite simulation state is a crash (libFuzzer writes crash-<hash>); replay
one with `python3 tools/fuzz_atheris.py crash-<hash>`.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> None:
    import atheris

    import sitl.control
    import sitl.world  # the compiled core first, uninstrumented (numba cannot type instrumented code)

    _ = sitl.control, sitl.world
    with atheris.instrument_imports(include=["sitl", "pymavlink", "tools"]):
        from pymavlink.dialects.v20 import common, development

        from sitl.link.mavlink import Decoder
        from tools.fuzz_mavlink import StandaloneRig

    logging.getLogger("sitl").setLevel(logging.CRITICAL)
    rig = StandaloneRig()

    def one(data: bytes) -> None:
        Decoder(dialect=common).feed(data)
        for msg in Decoder(dialect=development).feed(data):
            for link_id, reply in rig.gcs.handle(msg, 0, rig.pilot.world.time_us):
                assert link_id == 0 and reply is not None
        rig.step(1)
        rig.check()

    atheris.Setup(sys.argv, one)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
