"""Repeated wall-clock timing: best and median of several runs."""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field

__all__ = ["Timing", "repeat"]


@dataclass
class Timing:
    """Wall times in seconds of ``len(runs)`` runs of the same work."""

    runs: list = field(default_factory=list)

    @property
    def best(self) -> float:
        return min(self.runs)

    @property
    def median(self) -> float:
        return statistics.median(self.runs)


def repeat(fn, repeats: int):
    """Call ``fn()`` ``repeats`` times; return ``(last result, Timing)``.

    The machine is shared, so the best run is the least disturbed one and the
    median shows how much the others were disturbed.
    """
    timing = Timing()
    result = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn()
        timing.runs.append(time.perf_counter() - t0)
    return result, timing
