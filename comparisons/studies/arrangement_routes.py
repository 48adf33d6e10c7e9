"""Is the split route's arrangement (a) the full route's? The check the arrangement study runs.

The full route makes (a) as a steady Benard run from the lattice (comparisons.relaxation);
the split route splits the stored (a) of N/4 in four and relaxes it briefly. The check
compares, at N = 2,500 and 10,000, the shipped full-route arrangement with the split-route
file kept for this check (mps/data/route_check/), by their statistics
(comparisons.arrangement_statistics) and by the hot_blob error of MPS started from each
(the seed's method and the best preset), against the grid-converged reference. The
yardstick is how far two realizations of the full route itself differ: at N = 2,500 the
arrangement shipped before this one (a full-route build of older code) is kept too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import xarray as xr

from comparisons.arrangement_statistics import ArrangementStatistics, measure_arrangement
from comparisons.store import RunSpec
from comparisons.studies.common import format_number, mps_spec, run_wall_time
from comparisons.studies.measures import ERROR_TIMES, at_particle_errors
from comparisons.studies.method_variants import BEST
from mps.io import read_run
from mps.relaxed import PACKAGE_DATA, relaxed_path
from mps.scene import Scene

ROUTE_CHECK_DIR = PACKAGE_DATA / "route_check"
# label -> (count, file): the full route's shipped file is found by arrangement "relaxed".
ROUTE_FILES = {
    "split route N=2500": (2500, ROUTE_CHECK_DIR / "split_1x1_N2500.nc"),
    "split route N=10000": (10000, ROUTE_CHECK_DIR / "split_1x1_N10000.nc"),
    "full route, previous build N=2500": (2500, ROUTE_CHECK_DIR / "full_previous_1x1_N2500.nc"),
}
FULL_COUNTS = (2500, 10000)
METHODS = {"seed's method": {}, BEST.name: BEST.changes}


def route_sources() -> dict[str, tuple[int, str]]:
    """Every arrangement of the check: label -> (count, arrangement option)."""
    out = {f"full route N={n}": (n, "relaxed") for n in FULL_COUNTS}
    out.update({k: (n, str(p)) for k, (n, p) in ROUTE_FILES.items() if p.is_file()})
    return out


def route_specs(scene: Scene) -> dict[str, RunSpec]:
    """The hot_blob runs of the check, by label "<method>: <arrangement label>"."""
    specs = {}
    for method, changes in METHODS.items():
        for source, (n, arrangement) in route_sources().items():
            label = f"{method}: {source}"
            specs[label] = mps_spec(scene, n, arrangement, label, **changes)
    return specs


def route_statistics() -> list[ArrangementStatistics]:
    """The statistics of the check's own files (the split route's and the previous full
    build), labelled as in `route_sources`; the shipped full-route files are measured with
    the other arrangements the studies use."""
    return [
        measure_arrangement(str(p), n, label=k) for k, (n, p) in ROUTE_FILES.items() if p.is_file()
    ]


def build_wall_time(source: str) -> float:
    """The wall time of the run that made an arrangement of the check (its file's record)."""
    n, arrangement = route_sources()[source]
    path = relaxed_path(1.0, 1.0, n) if arrangement == "relaxed" else Path(arrangement)
    return float(read_run(path).attrs.get("wall_time_total", math.nan))


def route_rows(runs: dict[str, xr.Dataset], converged: xr.Dataset) -> list[dict[str, Any]]:
    """At-particles RMS error of T of each run of the check at the seed's times, with the
    wall time of the run and of the arrangement's own making."""
    rows = []
    for label, ds in runs.items():
        method, source = label.split(": ", 1)
        errors = at_particle_errors(ds, converged)
        row: dict[str, Any] = {"method": method, "arrangement": source}
        for t in ERROR_TIMES:
            row[f"error_t{t:g}"] = float(errors["rms_T"].sel(time=t))
        row["wall_time"] = run_wall_time(ds)
        row["arrangement_wall_time"] = build_wall_time(source)
        rows.append(row)
    return rows


def _by(rows: list[dict[str, Any]], method: str, source: str) -> dict[str, Any] | None:
    return next((r for r in rows if r["method"] == method and r["arrangement"] == source), None)


def route_answer(rows: list[dict[str, Any]]) -> str:
    """Per method and count: the split route's error against the full route's, beside the
    spread of two full-route realizations at N = 2,500."""
    t = ERROR_TIMES[-1]
    key = f"error_t{t:g}"
    parts = []
    for method in METHODS:
        realizations = [
            _by(rows, method, "full route N=2500"),
            _by(rows, method, "full route, previous build N=2500"),
        ]
        spread = abs(realizations[0][key] - realizations[1][key]) if all(realizations) else math.nan
        for n in FULL_COUNTS:
            full, split = (
                _by(rows, method, f"full route N={n}"),
                _by(rows, method, f"split route N={n}"),
            )
            if full is None or split is None:
                parts.append(f"{method} N = {n:,}: not measured (a run did not complete)")
                continue
            gap = abs(split[key] - full[key])
            verdict = (
                "within the two full-route builds' spread"
                if math.isfinite(spread) and gap <= spread
                else "outside the two full-route builds' spread"
                if math.isfinite(spread)
                else "no second full-route build to judge against"
            )
            parts.append(
                f"{method} N = {n:,}: split {format_number(split[key])} against full "
                f"{format_number(full[key])} (gap {format_number(gap)}; {verdict})"
            )
        parts.append(
            f"{method}: the two full-route builds at N = 2,500 differ by {format_number(spread)}"
        )
    return f"At t = {t:g}, at-particles RMS error of T: " + "; ".join(parts) + "."


def route_markdown(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "### The split route against the full route",
        "",
        route_answer(rows),
        "",
        "| method | arrangement | "
        + " | ".join(f"error t = {t:g}" for t in ERROR_TIMES)
        + " | run wall s | arrangement made in (wall s) |",
        "|---|---|" + "---|" * (len(ERROR_TIMES) + 2),
    ]
    for r in rows:
        errors = " | ".join(format_number(r[f"error_t{t:g}"]) for t in ERROR_TIMES)
        lines.append(
            f"| {r['method']} | {r['arrangement']} | {errors} "
            f"| {format_number(r['wall_time'], '.1f')} "
            f"| {format_number(r['arrangement_wall_time'], '.0f')} |"
        )
    lines += [
        "",
        "Their statistics are the rows of the same names in the table above. The making's "
        "wall time is the file's own record (on this shared machine, under other jobs' load).",
    ]
    return lines
