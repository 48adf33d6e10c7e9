"""Wall and CPU time per named phase of a run (recorded in the run file)."""

from __future__ import annotations

import time
from collections import defaultdict


class Timer:
    """Wall time, process (CPU) time and call count per phase.

    CPU seconds are kept beside the wall seconds because on a shared machine wall time
    mostly measures the other jobs; the run file records the wall seconds.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.cpu_seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def phase(self, name: str):
        return _Phase(self, name)


class _Phase:
    def __init__(self, timer: Timer, name: str) -> None:
        self.timer, self.name = timer, name

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.c0 = time.process_time()
        return self

    def __exit__(self, *exc):
        self.timer.seconds[self.name] += time.perf_counter() - self.t0
        self.timer.cpu_seconds[self.name] += time.process_time() - self.c0
        self.timer.calls[self.name] += 1
        return False
