"""The arrangement study: seed problem 3.1 (Fig. 1 and Fig. 2) answered in numbers.

`hot_blob` with MPS from arrangement (a) (relaxed; the jittered lattice stands
in while the relaxed arrangement is unavailable, and the report says so) and
(b) (square lattice), against the three references on one grid and against the
grid-converged reference. Every number comes from stored run files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons import metrics
from comparisons.arrangement_statistics import (
    arrangement_table,
    figure_arrangement_statistics,
    measure_arrangement,
    statistics_markdown,
)
from comparisons.interpolate import time_index
from comparisons.mismatch import field_mismatch, mismatch_over_time
from comparisons.plots import (
    field_panels,
    grid_field_image,
    new_figure,
    save_figure,
    style_unit_panel,
)
from comparisons.store import RunSpec
from comparisons.studies.arrangement_routes import (
    route_markdown,
    route_rows,
    route_specs,
    route_statistics,
)
from comparisons.studies.common import (
    ARRANGEMENT_NAMES,
    FIGURE_TIMES,
    FULL_LEVELS,
    OUTPUT_STEP,
    QUICK_LEVELS,
    StudyResult,
    StudySettings,
    mps_spec,
    read_results,
    run_wall_time,
    study_scene,
    study_start,
    tables_line,
    write_csv,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.measures import METHOD
from mps.io import KIND_FLUID, read_run
from mps.relaxed import relaxed_available

REFERENCE_SOLVERS = ("projection", "fipy", "pypde")


@dataclass(frozen=True)
class ArrangementPlan:
    particles: int
    grid: int
    converged_levels: tuple[int, int, int]
    output_step: float = OUTPUT_STEP


def plan(quick: bool) -> ArrangementPlan:
    if quick:
        return ArrangementPlan(particles=2500, grid=100, converged_levels=QUICK_LEVELS)
    return ArrangementPlan(particles=2500, grid=200, converged_levels=FULL_LEVELS)


def arrangement_a() -> tuple[str, str]:
    """The name used for the seed's arrangement (a), and a note for the report."""
    if relaxed_available(2500):
        return "relaxed", "arrangement (a) is the relaxed Benard arrangement"
    return (
        "jitter",
        "arrangement (a) is stood in for by a jittered lattice (0.1 l0, seed 0): the relaxed "
        "Benard arrangement is not available in this build",
    )


# --------------------------------------------------------------------------- figures


def _particles_at(ds: xr.Dataset, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    k = time_index(ds["time"].values, t)
    fluid = ds["kind"].values == KIND_FLUID
    return ds["x"].values[k, fluid], ds["y"].values[k, fluid], ds["T"].values[k, fluid]


def figure_arrangements(runs: dict[str, xr.Dataset], out: Path, command: str) -> Path:
    fig, axes = new_figure(1, 2, figsize=(9, 4.6), constrained_layout=True)
    for ax, (label, ds) in zip(axes, runs.items()):
        x, y, T = _particles_at(ds, 0.0)
        hot = T >= 0.5
        size = 4000.0 / x.size  # marker area shrinks with the particle count
        ax.scatter(x[~hot], y[~hot], s=size, c="white", edgecolors="0.25", linewidths=0.4)
        ax.scatter(x[hot], y[hot], s=size, c="0.5", edgecolors="0.15", linewidths=0.4)
        ax.set_title(f"{label}: {hot.sum()} of {x.size} with T >= 0.5 (grey)", fontsize=10)
        ax.set_aspect("equal")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_xlabel("x (nondimensional)")
        ax.set_ylabel("y (nondimensional)")
    return save_figure(fig, out, "Fig. 1: initial particle arrangements.", command)


def figure_temperature(
    mps_runs: dict[str, xr.Dataset], grid_runs: dict[str, xr.Dataset], out: Path, command: str
) -> Path:
    columns = list(mps_runs) + list(grid_runs)
    fig, axes = field_panels(len(FIGURE_TIMES), len(columns), 2.6, 1.0)
    image = None
    for row, t in enumerate(FIGURE_TIMES):
        for col, label in enumerate(columns):
            ax = axes[row, col]
            if label in mps_runs:
                x, y, T = _particles_at(mps_runs[label], t)
                image = ax.scatter(x, y, c=T, s=3.0, cmap="inferno", vmin=0.0, vmax=1.0)
            else:
                ds = grid_runs[label]
                image = grid_field_image(ax, ds, "T", time_index(ds["time"].values, t), "inferno")
            style_unit_panel(axes, row, col, f"{label}, t = {t:g}", size=9)
    cbar = fig.colorbar(image, ax=axes, shrink=0.8)
    cbar.set_label("T (nondimensional)")
    return save_figure(fig, out, "Fig. 2: temperature.", command)


def figure_mismatch(series: dict[str, xr.Dataset], floor: float, out: Path, command: str) -> Path:
    fig, ax = new_figure(figsize=(7, 4.2), constrained_layout=True)
    for label, ds in series.items():
        style = "-" if label.startswith("(a)") else "--"
        ax.plot(ds["time"].values, ds["rms_T"].values, style, marker="o", ms=3, label=label)
    ax.axhline(floor, color="0.5", lw=1, ls=":", label=f"interpolation floor ({METHOD})")
    ax.set_yscale("log")
    ax.set_xlabel("t (nondimensional)")
    ax.set_ylabel("RMS difference of T (nondimensional)")
    ax.legend(fontsize=7)
    return save_figure(fig, out, "MPS against the references over time.", command, axis=ax)


# --------------------------------------------------------------------------- numbers


def _grid_fields(ds: xr.Dataset, t: float) -> dict[str, Any]:
    k = time_index(ds["time"].values, t)
    T = ds["T"].values[k]
    x, y = ds["x"].values, ds["y"].values
    return {
        "centroid_height": metrics.hot_centroid_height(x, y, T),
        "plume_top": metrics.plume_top(x, y, T),
        **metrics.energy_metrics_from_fields(ds, t),
    }


def _particle_fields(ds: xr.Dataset, t: float) -> dict[str, Any]:
    x, y, T = _particles_at(ds, t)
    return {
        "centroid_height": metrics.hot_centroid_height(x, y, T),
        "plume_top": metrics.plume_top(x, y, T),
        **metrics.energy_metrics_from_fields(ds, t),
    }


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start("mpsbench study arrangement", settings)
    command, out_dir = study.command, settings.out_dir
    p = plan(settings.quick)
    scene = study_scene(p.output_step)
    a_name, a_note = arrangement_a()
    labels = {"(a)": f"(a) {a_name}", "(b)": "(b) lattice"}
    specs = {
        labels["(a)"]: mps_spec(scene, p.particles, a_name, labels["(a)"]),
        labels["(b)"]: mps_spec(scene, p.particles, "lattice", labels["(b)"]),
    }
    for solver in REFERENCE_SOLVERS:
        specs[f"{solver} {p.grid}"] = RunSpec(solver, scene, {"grid": p.grid}, label=solver)
    runs, failed = read_results(study.execute_specs(specs))
    mps_runs = {k: v for k, v in runs.items() if v.attrs["layout"] == "particles"}
    grid_runs = {k: v for k, v in runs.items() if v.attrs["layout"] == "grid"}
    converged = read_run(study.converged_reference(p.converged_levels))
    references = {**grid_runs, "converged": converged}

    figures = []
    if len(mps_runs) == 2:
        figures.append(figure_arrangements(mps_runs, out_dir / "fig1_arrangements.png", command))
    figures.append(
        figure_temperature(mps_runs, grid_runs, out_dir / "fig2_temperature.png", command)
    )

    # Mismatch of each MPS run against each reference over time, on the study grid.
    series: dict[str, xr.Dataset] = {}
    rows: list[dict[str, Any]] = []
    for m_label, m_ds in mps_runs.items():
        for r_label, r_ds in references.items():
            mm = mismatch_over_time(m_ds, r_ds, METHOD, grid_n=p.grid)
            series[f"{m_label.split()[0]} vs {r_label}"] = mm
            for t in mm["time"].values:
                rows.append(
                    {
                        "run": m_label,
                        "reference": r_label,
                        "time": float(t),
                        "rms_T": float(mm["rms_T"].sel(time=t)),
                        "max_T": float(mm["max_T"].sel(time=t)),
                        "rms_speed": float(mm["rms_speed"].sel(time=t))
                        if "rms_speed" in mm
                        else "",
                    }
                )
    floor = float(next(iter(series.values())).attrs["interpolation_floor_rms"]) if series else 0.0
    if series:
        figures.append(
            figure_mismatch(series, floor, out_dir / "fig_mismatch_over_time.png", command)
        )
    mismatch_csv = write_csv(out_dir / "arrangement_mismatch.csv", rows)

    metric_rows = []
    for label, ds in runs.items():
        for t in FIGURE_TIMES:
            values = (_particle_fields if label in mps_runs else _grid_fields)(ds, t)
            values.update(run=label, time=t, wall_time=run_wall_time(ds))
            metric_rows.append(values)
    for t in FIGURE_TIMES:
        values = _grid_fields(converged, t)
        values.update(run="converged", time=t, wall_time=math.nan)
        metric_rows.append(values)
    metrics_csv = write_csv(out_dir / "arrangement_metrics.csv", metric_rows)

    route_runs, route_failed = read_results(study.execute_specs(route_specs(scene)))
    failed.update(route_failed)
    routes = route_rows(route_runs, converged)
    routes_csv = write_csv(out_dir / "arrangement_routes.csv", routes)
    stats = arrangement_statistics(p.particles) + route_statistics()
    stats_csv = write_csv(out_dir / "arrangement_statistics.csv", arrangement_table(stats))
    figures.append(
        figure_arrangement_statistics(
            {
                s.label: s
                for s in stats
                if s.numbers["n_fluid"] == p.particles or "relaxed" in s.label
            },
            out_dir / "fig_arrangement_statistics.png",
            command,
        )
    )
    pairs = reference_pairs(grid_runs)
    numbers = _headline(rows, labels, floor)
    numbers["reference_pairs"] = pairs
    numbers.update(
        a_note=a_note,
        failed={k: str(v) for k, v in failed.items()},
        floor=floor,
        plan=p,
        metric_rows=metric_rows,
        statistics=arrangement_table(stats),
        routes=routes,
        wall_times={label: run_wall_time(ds) for label, ds in runs.items()},
    )
    markdown = _markdown(numbers, labels, metric_rows, command)
    return StudyResult(
        "arrangement",
        markdown,
        figures,
        [mismatch_csv, metrics_csv, stats_csv, routes_csv],
        numbers,
    )


def statistics_answer(rows: list[dict[str, Any]], particles: int) -> str:
    """One sentence on what sets (a) apart from (b) and the jittered lattice at `particles`."""
    by = {r["arrangement"]: r for r in rows}
    a = by.get(f"(a) relaxed N={particles}")
    jitter = by.get(ARRANGEMENT_NAMES["jitter"])
    if a is None or jitter is None:
        return "(a) relaxed is not stored at this count: no statistics to set against (b)."

    def spread(r: dict[str, Any]) -> float:
        mean, rms = r["nd_dev_gradient_interior_mean"], r["nd_dev_gradient_interior_rms"]
        return math.sqrt(max(rms * rms - mean * mean, 0.0))

    return (
        f"At N = {particles:,}, (a) relaxed is denser than the lattice's n0 by "
        f"{100 * a['nd_dev_gradient_interior_mean']:+.1f} % on average at 2.1 l0 (spread "
        f"{100 * spread(a):.1f} %), has no lattice orientation (psi4 {a['psi4']:.2f}, psi6 "
        f"{a['psi6']:.2f}) and puts the standard Laplacian's second moment "
        f"{100 * a['laplacian_moment_interior_mean']:+.1f} % off on average; the jittered "
        f"lattice is {100 * jitter['nd_dev_gradient_interior_mean']:+.1f} % (spread "
        f"{100 * spread(jitter):.1f} %) and keeps the square orientation (psi4 "
        f"{jitter['psi4']:.2f}). The lattice (b) is exact: deviation and moment errors at "
        "round-off. (a)'s mean deviation by count: "
        + ", ".join(
            f"{100 * r['nd_dev_gradient_interior_mean']:+.1f} % at N = {int(r['n_fluid']):,}"
            for r in rows
            if r["arrangement"].startswith("(a) relaxed")
        )
        + "."
    )


# The counts at which the relaxed arrangement's statistics are shown beside the regular
# ones: every shipped count.
STATISTICS_COUNTS = (625, 2500, 10000, 40000)


def arrangement_statistics(particles: int) -> list[Any]:
    """The statistics of every arrangement the studies use: the lattice, hex and jittered
    lattice at `particles`, and (a) relaxed at each STATISTICS_COUNTS count it is stored for."""
    out = [
        measure_arrangement(name, particles, label=f"{ARRANGEMENT_NAMES.get(name, name)}")
        for name in ("lattice", "hex", "jitter")
    ]
    for n in STATISTICS_COUNTS:
        if relaxed_available(n):
            out.append(measure_arrangement("relaxed", n, label=f"(a) relaxed N={n}"))
    return out


def reference_pairs(grid_runs: dict[str, xr.Dataset]) -> list[dict[str, Any]]:
    """RMS and max difference of T between each pair of references at the figure times."""
    labels = sorted(grid_runs)
    rows = []
    for i, first in enumerate(labels):
        for second in labels[i + 1 :]:
            a = grid_runs[first]
            for t in FIGURE_TIMES:
                k = time_index(a["time"].values, t)
                T = xr.DataArray(
                    a["T"].values[k], dims=("y", "x"), coords={"y": a["y"], "x": a["x"]}
                )
                mm = field_mismatch(T, grid_runs[second], t)
                rows.append(
                    {
                        "pair": f"{first} - {second}",
                        "time": t,
                        "rms_T": mm["rms_T"],
                        "max_T": mm["max_T"],
                    }
                )
    return rows


def _headline(rows: list[dict[str, Any]], labels: dict[str, str], floor: float) -> dict:
    """RMS mismatch of (a) and (b) at each figure time against each reference."""
    out: dict[str, Any] = {"mismatch": {}}
    for row in rows:
        if any(abs(row["time"] - t) < 1e-12 for t in FIGURE_TIMES):
            out["mismatch"][(row["run"], row["reference"], row["time"])] = row["rms_T"]
    return out


def _markdown(numbers: dict, labels: dict[str, str], metric_rows: list[dict], command: str) -> str:
    mm = numbers["mismatch"]
    refs = sorted({k[1] for k in mm})
    lines = [
        "## Seed problem 3.1: does the initial arrangement matter?",
        "",
        f"Note: {numbers['a_note']}.",
        "",
        f"RMS difference of T between MPS ({numbers['plan'].particles} particles) and each "
        f"reference, interpolated ({METHOD}) onto a {numbers['plan'].grid} x "
        f"{numbers['plan'].grid} grid. The interpolation floor (the interpolator's own RMS "
        f"error on the initial field at this particle count) is {numbers['floor']:.2e}; a "
        "mismatch near it is not resolved.",
        "",
        "| reference | t | " + " | ".join(labels.values()) + " | (a) / (b) |",
        "|---|---|" + "---|" * (len(labels) + 1),
    ]
    for ref in refs:
        for t in FIGURE_TIMES:
            a = mm.get((labels["(a)"], ref, t), math.nan)
            b = mm.get((labels["(b)"], ref, t), math.nan)
            lines.append(f"| {ref} | {t:g} | {a:.3e} | {b:.3e} | {a / b:.2f} |")
    if numbers["reference_pairs"]:
        lines += [
            "",
            "The references against each other (same grid), so the MPS mismatch above can be "
            "read against the Eulerian methods' own disagreement:",
            "",
            "| pair | t | RMS difference of T | max difference of T |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {r['pair']} | {r['time']:g} | {r['rms_T']:.2e} | {r['max_T']:.2e} |"
            for r in numbers["reference_pairs"]
        ]
    lines += [
        "",
        "### What makes (a) behave differently from (b)?",
        "",
        "The statistics of each arrangement as MPS builds it (`comparisons.arrangement_statistics`"
        "; t = 0, before any step):",
        "",
        statistics_answer(numbers["statistics"], numbers["plan"].particles),
        "",
        *statistics_markdown(numbers["statistics"]),
        "",
        "![Arrangement statistics](fig_arrangement_statistics.png)",
        "",
        *route_markdown(numbers["routes"]),
    ]
    lines += failed_runs_block(numbers["failed"])
    lines += [
        "",
        "![Fig. 1](fig1_arrangements.png)",
        "",
        "![Fig. 2](fig2_temperature.png)",
        "",
        "![Mismatch over time](fig_mismatch_over_time.png)",
        "",
        "Metrics at the seed's two times (hot region T >= 0.5; wall time of each run in s):",
        "",
        "| run | t | centroid height | plume top | kinetic energy | vrms | max speed | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in metric_rows:
        lines.append(
            f"| {r['run']} | {r['time']:g} | {r['centroid_height']:.4f} | {r['plume_top']:.4f} "
            f"| {r['kinetic_energy']:.4g} | {r['vrms']:.4g} | {r['max_speed']:.4g} "
            f"| {r['wall_time']:.1f} |"
        )
    lines += [
        "",
        tables_line(["arrangement_mismatch.csv", "arrangement_metrics.csv"], command),
        "",
    ]
    return "\n".join(lines)
