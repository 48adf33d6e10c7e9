"""One progress bar per run, made the same way by every solver and placed for its process.

Every solver makes its bar with `run_bar` (simulated time t out of the end
time). In a process-pool worker of comparisons.executor (`init_pool_worker`)
the bar sits on the worker's own line below the study's overall bar, is
cleared when the run ends (the next run of that worker reuses the line), and
takes one write lock shared by all processes so lines never interleave. While
the executor runs a spec (`executing`), the bar is named by the spec's label.

The bars are plain tqdm: on a non-terminal stream they print as tqdm always
does, and a stream that fails or is closed turns the bar off (tqdm's own
handling), never the run. tqdm redraws at most every `MIN_INTERVAL` seconds;
between redraws an update costs about a microsecond.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import IO, Any

from tqdm import tqdm

MIN_INTERVAL = 0.1  # seconds of wall time between two redraws of a bar
BAR_FORMAT = "{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}]"

# This process's line below the overall bar (1, 2, ...); None outside an executor pool.
_worker_slot: int | None = None
# The run the executor is executing in this process: its label and whether to show a bar.
_run_label: str | None = None
_run_progress: bool = False


def init_pool_worker(lock: Any, slot_counter: Any, workers: int) -> None:
    """Pool initializer: share the bars' write lock and take this worker's line (1..workers).

    `lock` is a multiprocessing RLock made by the parent (which sets it for its
    own bars too, as tqdm documents for multiprocessing); `slot_counter` a
    multiprocessing Value("i", 0) counting the workers started.
    """
    global _worker_slot
    tqdm.set_lock(lock)
    with slot_counter.get_lock():
        slot_counter.value += 1
        _worker_slot = (slot_counter.value - 1) % workers + 1


def worker_slot() -> int | None:
    """This pool worker's bar line (1 = just below the overall bar), or None if not a worker."""
    return _worker_slot


@contextmanager
def executing(label: str | None, *, progress: bool) -> Iterator[None]:
    """While a spec runs: name its bar `label` and say whether it shows one (`run_progress`)."""
    global _run_label, _run_progress
    before = _run_label, _run_progress
    _run_label, _run_progress = (label or None), bool(progress)
    try:
        yield
    finally:
        _run_label, _run_progress = before


def run_progress() -> bool:
    """Whether the run being executed should show its bar (False outside `executing`)."""
    return _run_progress


def advance_to(bar: tqdm, t: float) -> None:
    """Move `bar` to simulated time `t`, clamped to its total (round-off never overshoots it)."""
    bar.update(min(float(t), bar.total) - bar.n)


def bar_name(desc: str) -> str:
    """`desc` named by the executed run's label: "label: desc", or `desc` if it holds the label."""
    if not _run_label or _run_label in desc:
        return desc
    return f"{_run_label}: {desc}"


def run_bar(
    total: float,
    desc: str,
    initial: float = 0.0,
    *,
    enabled: bool = True,
    file: IO[str] | None = None,
) -> tqdm:
    """A bar of simulated time (t = `initial` .. `total`), named `bar_name(desc)`.

    Disabled (no output at all, updates free) unless `enabled`. In an executor
    pool worker it is drawn on the worker's line and cleared at the end; in
    any other process it behaves as a plain tqdm bar left on screen.
    """
    in_worker = _worker_slot is not None
    return tqdm(
        total=float(total),
        initial=float(initial),
        desc=bar_name(desc),
        unit="t",
        bar_format=BAR_FORMAT,
        mininterval=MIN_INTERVAL,
        position=_worker_slot,
        leave=not in_worker,
        disable=not enabled,
        file=file if file is not None else sys.stderr,
    )
