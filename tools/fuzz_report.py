"""The fuzz table: per MAVLink input, cases tried, frames refused by reason, crashes, NaNs.

    python3 tools/fuzz_report.py                 # 2 000 cases per input (≈ 1–2 min here)
    python3 tools/fuzz_report.py --cases 10000 --seed 1

Seeded random generation (no hypothesis shrinking): random bytes, mutated valid frames of every
message type, special floats in every field; a crash or a non-finite state is counted, not raised.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hypothesis import strategies as st
from pymavlink.dialects.v20 import common, development

from sitl.link.mavlink import Decoder
from sitl.link.signing import Verifier, key_from_passphrase, sign_outgoing
from tools.fuzz_mavlink import (
    LockstepRig,
    StandaloneRig,
    Tally,
    encoder,
    garbage,
    message_classes,
    messages,
    mutated,
    pack,
)

KEY = key_from_passphrase("fuzz")


def frame_lists(dialect: object, mav: object, n: int) -> st.SearchStrategy[list[bytes]]:
    classes = message_classes(dialect)  # type: ignore[arg-type]

    @st.composite
    def one(d: st.DrawFn) -> bytes:
        kind = d(st.sampled_from(("garbage", "frame", "mutated")))
        if kind == "garbage":
            return d(garbage())
        f = pack(d(messages(classes)), mav) or b""
        return d(mutated(f))[1] if kind == "mutated" and f else f

    return st.lists(one(), min_size=n, max_size=n)


def run(name: str, cases: int, seed: int, strategy: st.SearchStrategy, fn, tally: Tally) -> None:  # type: ignore[no-untyped-def]
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    @hseed(seed)
    @settings(max_examples=cases, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(strategy)
    def case(fs: list[bytes]) -> None:
        tally.cases += 1
        tally.frames += len(fs)
        try:
            fn(fs, tally)
        except AssertionError:
            tally.nans += 1
            logging.getLogger("fuzz").exception("%s", name)
        except Exception:
            tally.crashes += 1
            logging.getLogger("fuzz").exception("%s", name)

    t0 = time.monotonic()
    case()
    tally.seconds = time.monotonic() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.getLogger("sitl").setLevel(logging.CRITICAL)
    tallies: dict[str, Tally] = {}

    def decoder_case(dialect: object, signed: bool):  # type: ignore[no-untyped-def]
        def case(fs: list[bytes], t: Tally) -> None:
            d = Decoder(dialect=dialect)  # type: ignore[arg-type]
            if signed:
                d.verify = Verifier(KEY, rejections=d.rejections).check
                d.accept_v1 = False
            d.feed(b"".join(fs))
            t.refused += d.rejected

        return case

    def gcs_case(fs: list[bytes], t: Tally) -> None:
        with StandaloneRig() as rig:
            for f in fs:
                rig.send(f)
                rig.step(1)
            rig.step(5)
            rig.check()
            t.refused += rig.link.rejections.counts + rig.gcs.rejections.counts

    def bridge_case(fs: list[bytes], t: Tally) -> None:
        rig = LockstepRig()
        rig.run(fs)
        rig.check()
        t.refused += rig.rejections

    signed_mav = encoder(development)
    sign_outgoing(signed_mav, KEY, 0)
    n = args.cases
    targets = [
        ("Decoder (common: PX4 bridge, harness)", frame_lists(common, encoder(common), 6), decoder_case(common, False), n),  # noqa: E501
        ("Decoder (development: GCS links)", frame_lists(development, encoder(), 6), decoder_case(development, False), n),  # noqa: E501
        ("Decoder + Verifier (signed GCS links)", frame_lists(development, signed_mav, 6), decoder_case(development, True), n),  # noqa: E501
        ("Standalone + GcsVehicle (udpin)", frame_lists(development, encoder(), 6), gcs_case, max(1, n // 10)),
        ("VehicleServer lockstep (scripted PX4)", frame_lists(common, encoder(common, 1, 1), 6), bridge_case, max(1, n // 10)),  # noqa: E501
    ]  # fmt: skip
    for name, strategy, fn, count in targets:
        tallies[name] = Tally()
        run(name, count, args.seed, strategy, fn, tallies[name])
    print(f"| input | cases | frames | refused (top reasons) | crashes | NaNs | s |  (seed {args.seed})")
    print("|---|---|---|---|---|---|---|")
    for name, t in tallies.items():
        top = ", ".join(f"{r} {n}" for r, n in Counter(t.refused).most_common(4))
        print(
            f"| {name} | {t.cases} | {t.frames} | {sum(t.refused.values())}: {top} | {t.crashes} | {t.nans} | "
            f"{t.seconds:.0f} |"
        )
    if any(t.crashes or t.nans for t in tallies.values()):
        sys.exit(1)


if __name__ == "__main__":
    main()
