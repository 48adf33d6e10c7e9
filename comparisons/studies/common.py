"""What every study shares: its result, start, scenes and runs, tables and number formats.

Every study is `run_study(settings: StudySettings) -> StudyResult`. It starts with
`study_start` (its run store, output folder and the command that regenerates it: a
`StartedStudy`), describes its runs as `StudyRun`s (`mps_run`, `grid_run`) on a scene from
`study_scene`, runs them through the executor (`StartedStudy.execute`, `.execute_specs`),
reads them back (`read_results`), writes its tables with `write_csv` and formats its numbers
with the `format_*` helpers, so that one number reads the same in every section of the report.
Figures are drawn with `comparisons.plots`; failed runs are described by
`comparisons.studies.failures`; errors against the converged reference and observed orders
come from `comparisons.studies.measures`.
"""

from __future__ import annotations

import csv
import io
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons.executor import is_failure, run_specs
from comparisons.store import RunSpec, RunStore, checkout_relative
from mps.io import atomic_write_text, read_run
from mps.options import MPSOptions
from mps.provenance import code_hash
from mps.scene import Scene, load_scene
from reference.converged import make_converged_reference

# The seed's two times (its Fig. 2): the figures show them and the errors are taken there.
FIGURE_TIMES = (0.0025, 0.005)
# Snapshot spacing of the hot_blob studies; one spacing lets them reuse each other's runs.
OUTPUT_STEP = 0.0005
# Levels (cells per side) of the grid-converged hot_blob reference of the quick and full sets.
QUICK_LEVELS = (50, 100, 200)
FULL_LEVELS = (200, 400, 800)
ARRANGEMENT_NAMES = {"relaxed": "(a) relaxed", "lattice": "(b) lattice", "jitter": "jitter 0.1"}


class StudyError(ValueError):
    """Bad input to a study helper: the message names the argument and what is allowed."""


@dataclass
class StudyResult:
    """What a study hands to the report: markdown, figures, tables and headline numbers."""

    name: str
    markdown: str
    figures: list[Path] = field(default_factory=list)
    tables: list[Path] = field(default_factory=list)
    numbers: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class StudySettings:
    """How a study is run, the same for every study (the command line, the report and the
    tests each build one): the quick or the full set, the dask scheduler's address (None: a
    local pool), whether to show progress, the folder its figures and tables go to, the
    run store (None: a new one at the default root), the command that regenerates it
    (None: the study's own command; the report names its `make compare` line, so that every
    figure and table says what made it), and whether it is rendered from the store alone
    (`from_store`: no run is made; a missing one reads "not made", see
    comparisons.executor.run_specs)."""

    quick: bool = False
    scheduler: str | None = None
    progress: bool = True
    out_dir: Path = Path("reports")
    store: RunStore | None = None
    command: str | None = None
    from_store: bool = False


@dataclass(frozen=True)
class StartedStudy:
    """A study under way (from `study_start`): its settings, the run store it uses, the
    command that regenerates it and when it started. Its runs go through it, so that every
    study runs them with the same store, scheduler and progress setting."""

    settings: StudySettings
    store: RunStore
    command: str
    started: float

    def execute(self, runs: Iterable[StudyRun]) -> dict[str, Path]:
        """Run what the store lacks; the run file (or failure record) of each run, by label."""
        runs = list(runs)
        paths = self._run_specs([r.spec for r in runs])
        return {r.label: Path(p) for r, p in zip(runs, paths)}

    def execute_specs(self, specs: dict[str, RunSpec]) -> dict[str, Path]:
        """`execute` for run specs given by label."""
        return dict(zip(specs, self._run_specs(list(specs.values()))))

    def _run_specs(self, specs: list[RunSpec]) -> list[Path]:
        s = self.settings
        return run_specs(
            specs,
            store=self.store,
            scheduler=s.scheduler,
            progress=s.progress,
            make_missing=not s.from_store,
        )

    def converged_reference(self, levels: tuple[int, int, int]) -> Path:
        """The grid-converged hot_blob reference, made once per levels and per content of the
        code that makes it (reference.converged and the projection solver it runs), kept
        under the run store's root."""
        path = (
            self.store.root / "converged" / f"hot_blob-{'-'.join(map(str, levels))}-"
            f"{code_hash(('reference.converged',))}.nc"
        )
        return self.kept(
            path,
            lambda: make_converged_reference(path, levels=levels, progress=self.settings.progress),
        )

    def kept(self, path: Path, make: Callable[[], object]) -> Path:
        """`path` under the run store's root, made by `make` if it is not there; a render
        from the store alone (`from_store`) makes nothing and refuses instead."""
        if not path.exists():
            if self.settings.from_store:
                raise StudyError(
                    f"{path} is not in the run store, and a render from the store alone "
                    "(--from-store) makes nothing: render without --from-store to make it"
                )
            make()
        return path

    def timing_note(self, run_seconds: float) -> str:
        """How long the study took here, and the sum of its runs' own wall times."""
        return (
            f"This study took {time.perf_counter() - self.started:.0f} s on this machine "
            f"(stored runs reused); its runs' own wall times sum to {run_seconds:.0f} s.\n"
        )


def study_start(command: str, settings: StudySettings) -> StartedStudy:
    """Every study's start: the run store (a new one unless given), the output folder made,
    and the command that regenerates the study (the settings' command if given, else
    `command` plus its --quick flag)."""
    settings.out_dir.mkdir(parents=True, exist_ok=True)
    if settings.command is not None:
        regenerate = settings.command
    else:
        regenerate = command + (" --quick" if settings.quick else "")
    return StartedStudy(settings, settings.store or RunStore(), regenerate, time.perf_counter())


def study_scene(step: float, name: str = "hot_blob", end_time: float | None = None) -> Scene:
    """Scene `name` with snapshots every `step` up to `end_time` (default: the scene's own),
    so that a mismatch can be followed over time."""
    scene = load_scene(name)
    end = scene.end_time if end_time is None else float(end_time)
    n = round(end / step)
    outputs = tuple(float(round(k * step, 12)) for k in range(n + 1))
    if end_time is None:
        return scene.replace(output_times=outputs)
    return scene.replace(end_time=end, output_times=outputs)


# --------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class StudyRun:
    """One run of a study with what the figures need to place it."""

    label: str
    spec: RunSpec
    solver: str
    arrangement: str = ""  # MPS only
    particles: int = 0  # MPS only
    grid: int = 0  # grid solvers only
    variant: str = ""  # an option variant, "" for the default options

    @property
    def resolution(self) -> float:
        """Points per unit length: 1/l0 = sqrt(N) for MPS, cells per side for a grid."""
        return math.sqrt(self.particles) if self.solver == "mps" else float(self.grid)


def mps_options(particles: int, arrangement: str, **changes: Any) -> dict[str, Any]:
    """The full MPS options (mps.options defaults with these changes), as stored in a spec."""
    return MPSOptions.from_dict(
        {"particles": particles, "arrangement": arrangement, **changes}
    ).to_dict()


def mps_spec(scene: Scene, particles: int, arrangement: str, label: str, **changes: Any) -> RunSpec:
    """The run spec of an MPS run of `scene`."""
    return RunSpec("mps", scene, mps_options(particles, arrangement, **changes), label=label)


def mps_run(
    scene: Scene, particles: int, arrangement: str, variant: str = "", **changes: Any
) -> StudyRun:
    """An MPS run labelled by its arrangement, count and (if any) variant name."""
    name = ARRANGEMENT_NAMES.get(arrangement, arrangement)
    label = f"MPS {name} N={particles}" + (f" {variant}" if variant else "")
    spec = mps_spec(scene, particles, arrangement, label, **changes)
    return StudyRun(label, spec, "mps", arrangement, particles, variant=variant)


def grid_run(scene: Scene, solver: str, n: int) -> StudyRun:
    """A grid solver's run on n cells per side."""
    label = f"{solver} {n}"
    return StudyRun(label, RunSpec(solver, scene, {"grid": n}, label=solver), solver, grid=n)


def unique_runs(runs: Iterable[StudyRun]) -> list[StudyRun]:
    """Each label once: studies share runs (one run can serve two roles or sweeps)."""
    return list({r.label: r for r in runs}.values())


def read_results(paths: dict[str, Path]) -> tuple[dict[str, xr.Dataset], dict[str, Path]]:
    """The run files read back by label, and the failure records of the runs that failed."""
    failed = {label: path for label, path in paths.items() if is_failure(path)}
    datasets = {label: read_run(path) for label, path in paths.items() if label not in failed}
    return datasets, failed


def snapshot_at(times: Any, t: float) -> int | None:
    """The index of the snapshot at time t among `times` (to round-off), or None: a study
    takes its fixed-time measures only where a run wrote that time."""
    times = np.asarray(times, dtype=np.float64)
    k = int(np.argmin(np.abs(times - t)))
    return k if abs(times[k] - t) <= 1e-9 * max(1.0, abs(t)) else None


def run_wall_time(ds: xr.Dataset) -> float:
    """The whole solver call's wall time of a run file (s), NaN if not recorded."""
    return float(ds.attrs.get("run_wall_time", math.nan))


# --------------------------------------------------------------------------- tables


def csv_value(value: Any) -> Any:
    """A table cell: floats to six significant digits, paths relative to the checkout
    (store.checkout_relative), everything else as it is."""
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, str | Path):
        return checkout_relative(str(value))
    return value


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """The rows as a CSV table (columns: every key of any row, in order of first use)."""
    if not rows:
        atomic_write_text(path, "")
        return path
    buffer = io.StringIO()
    fieldnames = list(dict.fromkeys(k for row in rows for k in row))
    writer = csv.DictWriter(buffer, fieldnames=fieldnames)
    writer.writeheader()
    for row in rows:
        writer.writerow({k: csv_value(v) for k, v in row.items()})
    atomic_write_text(path, buffer.getvalue())
    return path


# --------------------------------------------------------------------------- text


def format_number(value: Any, spec: str = ".2e", missing: str = "-") -> str:
    """`value` in format `spec`; `missing` for a value that is not a finite number."""
    if isinstance(value, (int, float)) and math.isfinite(value):
        return format(value, spec)
    return missing


def format_percent(fraction: Any, missing: str = "") -> str:
    """A fraction as a percentage to two decimals; `missing` when it was not measured."""
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction)):
        return missing
    return f"{100.0 * fraction:.2f} %"


def format_order(slope: float, stderr: float, plus_minus: str = "±") -> str:
    """An observed order with its standard error when there is one ("-" if not measured)."""
    order = format_number(slope, ".2f")
    if order != "-" and math.isfinite(stderr):
        order += f" {plus_minus} {stderr:.2f}"
    return order


def format_counts(counts: Iterable[int]) -> str:
    """Particle counts with thousands separators, in the order given."""
    return ", ".join(f"{n:,}" for n in counts)


def yes_no(flag: Any) -> str:
    return "yes" if flag else "no"


def tables_line(names: list[str], command: str, notes: dict[str, str] | None = None) -> str:
    """The closing line of a section: its table files (with a note each, if given) and the
    command that regenerates them."""
    notes = notes or {}
    listed = ", ".join(f"`{n}`" + (f" {notes[n]}" if n in notes else "") for n in names)
    return f"{'Table' if len(names) == 1 else 'Tables'}: {listed}. Regenerate: `{command}`."


def figures_and_tables(
    figures: dict[str, str], tables: list[str], command: str, notes: dict[str, str] | None = None
) -> list[str]:
    """A section's closing lines: its figures (alt text: file name) and its `tables_line`."""
    lines = []
    for alt, name in figures.items():
        lines += ["", f"![{alt}]({name})"]
    return lines + ["", tables_line(tables, command, notes), ""]
