"""Benchmark of the Eulerian references on hot_blob: wall time and error by grid (`make bench`).

For each solver and grid (50, 100, 200, 400 cells per unit length; quick: 50
and 100) the table holds the build and solve wall times, the CPU time of the
whole run (this process's, so other jobs on a shared machine inflate it less
than the wall time), and the RMS and max
error of T at t = 0.005 against the grid-converged reference
(`reference.converged`), on the coarser of the two grids, with the observed
order between successive grids. The solvers are the grid solvers of the
registry (comparisons.solvers). A solver that cannot be imported is noted and
skipped; a grid whose estimated run time (the previous grid's time x 8: twice
the cells per direction and twice the steps) exceeds the budget is skipped
and noted.
"""

from __future__ import annotations

import csv
import datetime
import io
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from comparisons import solvers as registry
from mps.atomic_files import atomic_write_text
from mps.provenance import machine
from mps.scene import load_scene
from reference.converged import (
    DEFAULT_REFERENCE_PATH,
    QUICK_REFERENCE_PATH,
    error_against_reference,
    load_converged_reference,
    make_converged_reference,
)

GRIDS = (50, 100, 200, 400)
QUICK_GRIDS = (50, 100)
REFERENCE_LEVELS = (200, 400, 800)
QUICK_REFERENCE_LEVELS = (50, 100, 200)
ERROR_TIME = 0.005
REFINEMENT_COST = 8.0  # 2x cells per direction and 2x steps
COLUMNS = (
    "solver",
    "grid",
    "nx",
    "ny",
    "build_s",
    "solve_s",
    "cpu_s",
    "steps",
    "T_rms_error",
    "T_max_error",
    "T_rms_vs_finest",
    "observed_order",
    "note",
)


class BenchError(ValueError):
    """Bad benchmark input (unknown solver)."""


def _solver_function(name: str) -> tuple[Callable[..., Any] | None, str]:
    try:
        return registry.run_function(name), ""
    except registry.SolverUnavailableError as exc:
        return None, exc.reason


def run_reference_bench(
    out_dir: Path,
    quick: bool = False,
    solvers: Sequence[str] | None = None,
    *,
    reference_path: Path | None = None,
    time_budget_s: float = 600.0,
    progress: bool = True,
    grids: Sequence[int] | None = None,
) -> Path:
    """Run the benchmark; write out_dir/references.md and references.csv; return the .md path.

    `solvers`: grid solver names (default: every grid solver of comparisons.solvers).
    `reference_path`: a grid-converged reference file; by default
    runs/reference/converged_hot_blob[_quick].nc, made there (levels 200, 400,
    800; quick: 50, 100, 200) if missing.
    `grids` overrides the grid list (tests use small grids).
    """
    allowed = registry.grid_solver_names()
    solvers = allowed if solvers is None else tuple(solvers)
    unknown = [s for s in solvers if s not in allowed]
    if unknown:
        raise BenchError(f"solvers = {unknown}: allowed: {', '.join(allowed)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    levels = QUICK_REFERENCE_LEVELS if quick else REFERENCE_LEVELS
    if reference_path is None:
        reference_path = QUICK_REFERENCE_PATH if quick else DEFAULT_REFERENCE_PATH
        if not reference_path.exists():
            make_converged_reference(reference_path, levels=levels, progress=progress)
    reference = load_converged_reference(reference_path)
    scene = load_scene("hot_blob")
    if grids is None:
        grids = QUICK_GRIDS if quick else GRIDS

    rows: list[dict[str, Any]] = []
    for name in solvers:
        run, note = _solver_function(name)
        previous: dict[str, Any] | None = None
        for n in grids:
            row: dict[str, Any] = {key: "" for key in COLUMNS}
            row.update(solver=name, grid=n)
            if run is None:
                row["note"] = note
                rows.append(row)
                continue
            if previous is not None and previous["build_s"] != "":
                estimate = REFINEMENT_COST * (previous["build_s"] + previous["solve_s"])
                if estimate > time_budget_s:
                    row["note"] = f"skipped: estimated {estimate / 60:.0f} min > budget"
                    rows.append(row)
                    previous = row
                    continue
            elif previous is not None:  # the previous grid was skipped or failed
                row["note"] = "skipped (coarser grid skipped)"
                rows.append(row)
                continue
            try:
                cpu_start = time.process_time()
                ds = run(scene, n, progress=progress)
                cpu = time.process_time() - cpu_start
            except Exception as exc:  # a failing solver is reported in the table, not fatal
                row["note"] = f"failed: {type(exc).__name__}: {exc}"
                rows.append(row)
                previous = row
                continue
            error = error_against_reference(ds, reference, ERROR_TIME, "T", "T_richardson")
            error_finest = error_against_reference(ds, reference, ERROR_TIME)
            row.update(
                nx=ds.sizes["x"],
                ny=ds.sizes["y"],
                build_s=float(ds.attrs.get("wall_time_build", math.nan)),
                solve_s=float(ds.attrs.get("wall_time_solve", math.nan)),
                cpu_s=cpu,
                steps=ds.attrs.get("steps", ""),
                T_rms_error=error["rms"],
                T_max_error=error["max"],
                T_rms_vs_finest=error_finest["rms"],
            )
            if previous is not None and previous.get("T_rms_error") not in ("", None):
                ratio = previous["T_rms_error"] / error["rms"]
                row["observed_order"] = math.log(ratio) / math.log(n / previous["grid"])
            rows.append(row)
            previous = row

    csv_path = out_dir / "references.csv"
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(csv_path, buffer.getvalue())
    md_path = out_dir / "references.md"
    atomic_write_text(md_path, _markdown(rows, reference, reference_path, quick))
    return md_path


def _fmt(value: Any, spec: str) -> str:
    if value == "" or value is None:
        return ""
    if isinstance(value, float) and math.isnan(value):
        return "n/a"
    return format(value, spec)


def _markdown(rows, reference, reference_path: Path, quick: bool) -> str:
    t = ERROR_TIME
    ref_rms = float(reference.T_error_rms.sel(time=t))
    ref_order = float(reference.T_observed_order.sel(time=t))
    levels = reference.attrs.get("levels", "")
    lines = [
        "# Eulerian references on hot_blob: time and error by grid",
        "",
        f"Generated {datetime.datetime.now(datetime.UTC):%Y-%m-%d %H:%M} UTC on {machine()}"
        + (" (quick mode: indicative only)" if quick else "")
        + ".",
        "",
        f"Error: T at t = {t} against the grid-converged reference `{reference_path.name}` "
        f"(projection levels {levels}, Richardson-extrapolated `T_richardson` on the coarsest "
        "level's grid), RMS and max over cells, on the coarser of the run's and the "
        "reference's grids; 'RMS vs finest' compares with the finest level's T instead.",
        f"The finest level's own Richardson error estimate at t = {t}: RMS {ref_rms:.2e} "
        f"(observed order {ref_order:.2f}).",
        "Wall times are split into build (set-up, factorisations, compilation) and solve "
        "(time loop); other jobs shared the machine, so they are indicative. CPU is this "
        "process's CPU time for the whole run (less sensitive to other jobs).",
        "The order is log(error ratio) / log(grid ratio) between successive grids.",
        "",
        "| solver | grid | build (s) | solve (s) | CPU (s) | steps | RMS error T | max error T "
        "| RMS vs finest | order | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        grid = f"{r['nx']}x{r['ny']}" if r["nx"] != "" else str(r["grid"])
        lines.append(
            f"| {r['solver']} | {grid} | {_fmt(r['build_s'], '.2f')} | "
            f"{_fmt(r['solve_s'], '.1f')} | {_fmt(r['cpu_s'], '.1f')} | {r['steps']} | "
            f"{_fmt(r['T_rms_error'], '.2e')} | "
            f"{_fmt(r['T_max_error'], '.2e')} | {_fmt(r['T_rms_vs_finest'], '.2e')} | "
            f"{_fmt(r['observed_order'], '.2f')} | "
            f"{r['note']} |"
        )
    lines.append("")
    return "\n".join(lines)
