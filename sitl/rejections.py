"""Counted rejections: bad input is refused with a specific reason, counted, and logged without
flooding (the first of each reason, then at 10, 100, 1000, …), never raised into a run loop."""

from __future__ import annotations

import logging
from collections import Counter

log = logging.getLogger("sitl")


class Rejections:
    """Counts of refused inputs by reason, with the latest message kept for diagnostics."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.counts: Counter[str] = Counter()
        self.last: str = ""

    def reject(self, reason: str, detail: str = "", count: int = 1) -> None:
        """Count `count` refusals for `reason`; log when the total first reaches 1, 10, 100, …"""
        before = self.counts[reason]
        n = before + count
        self.counts[reason] = n
        self.last = f"{self.what}: {reason}" + (f" ({detail})" if detail else "")
        if before == 0 or len(str(n)) > len(str(before)):
            log.warning("%s [rejected %d× so far]", self.last, n)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def __repr__(self) -> str:
        return f"Rejections({self.what!r}, {dict(self.counts)})"
