"""Convergence of MPS over particle counts on `hot_blob`.

MPS runs at several particle counts N (spacing l0 = 1/sqrt(N) on the unit
square) for arrangements (a) relaxed, (b) lattice and a jittered lattice, and
the grid references at several cells per side, all measured against the
grid-converged reference (`reference.converged`, shared with the arrangement
study) at t = 0.0025 and 0.005. The errors, the floor rule that leaves points out of
a fit and the order fit itself are in `comparisons.studies.measures`: the "linear"
interpolation onto the reference's cells (the shepard-mps value is in the table as
well) and the at-particles error, each with its own order fit. The observed order is
the least-squares slope of log(error) against log(l0) (and against log N), with its
standard error. The "linear" columns stay (the seed's comparison is on grids).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons.plots import new_figure, save_figure
from comparisons.studies.arrangement_effect import (
    answer_line,
    effect_rows,
    figure_arrangement_effect,
    markdown_block,
)
from comparisons.studies.common import (
    ARRANGEMENT_NAMES,
    FULL_LEVELS,
    OUTPUT_STEP,
    QUICK_LEVELS,
    StartedStudy,
    StudyResult,
    StudyRun,
    StudySettings,
    figures_and_tables,
    format_counts,
    grid_run,
    mps_run,
    read_results,
    study_scene,
    study_start,
    write_csv,
    yes_no,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.measures import (
    AT_PARTICLES,
    ERROR_TIMES,
    FLOOR_MARGIN,
    METHOD,
    ORDER_MEASURES,
    OTHER_METHOD,
    error_rows,
    fit_order,
    format_fit,
    reference_error_at,
    reference_errors,
    split_resolved,
)
from comparisons.studies.method_variants import BEST
from mps.scene import Scene
from reference.converged import load_converged_reference


@dataclass(frozen=True)
class ConvergencePlan:
    counts: tuple[int, ...]
    arrangements: tuple[str, ...]  # requested; (a) relaxed only where available
    references: tuple[tuple[str, int], ...]
    converged_levels: tuple[int, int, int]
    output_step: float = OUTPUT_STEP
    series_variant_counts: tuple[int, ...] = ()  # SERIES_VARIANT's own series (none: empty)


# The seed's method does not converge on hot_blob (order ~0 at the particles, and it loses
# particles from a lattice at N = 625 to 40,000 and from the jittered lattice at 160,000),
# so the best preset (mps.presets: the corrected gradient with Fickian shifting and the
# horizontal-anomaly buoyancy) runs as a series of its own: lattice and jittered lattice
# at every count but 160,000 (the seed's 160,000 runs took 25-30 min to t = 0.0015-0.0022
# before they stopped, measured 2026-12-15; one to t = 0.005 with shifting would take about
# two hours).
SERIES_VARIANT = BEST.name
SERIES_VARIANT_OPTIONS = BEST.changes
SERIES_VARIANT_ARRANGEMENTS = ("relaxed", "lattice", "jitter")
EFFECT_TABLE = "convergence_arrangement_effect.csv"
EFFECT_FIGURE = "fig_arrangement_effect.png"


def plan(quick: bool) -> ConvergencePlan:
    if quick:
        # projection at 200 is the quick reference's finest level itself, so it is not a
        # reference run here; fipy/pypde 100 are shared with the quick arrangement study.
        return ConvergencePlan(
            counts=(625, 2500, 10000),
            arrangements=("relaxed", "lattice", "jitter"),
            references=(("projection", 50), ("projection", 100), ("fipy", 100), ("pypde", 100)),
            converged_levels=QUICK_LEVELS,
            series_variant_counts=(625, 2500, 10000),
        )
    return ConvergencePlan(
        counts=(625, 2500, 10000, 40000, 160000),
        arrangements=("relaxed", "lattice", "jitter"),
        references=tuple(
            [("projection", n) for n in (50, 100, 200, 400)]
            + [(s, n) for s in ("fipy", "pypde") for n in (50, 100, 200)]
        ),
        converged_levels=FULL_LEVELS,
        series_variant_counts=(625, 2500, 10000, 40000),
    )


def convergence_runs(p: ConvergencePlan, scene: Scene) -> list[StudyRun]:
    # (a) relaxed at every count: a count whose arrangement is not shipped is made by the
    # executor first (comparisons.relaxation), and one that cannot be made fails its runs,
    # which the page lists; no other arrangement stands in for it.
    runs = []
    for n in p.counts:
        for arrangement in p.arrangements:
            runs.append(mps_run(scene, n, arrangement))
    for n in p.series_variant_counts:
        for arrangement in SERIES_VARIANT_ARRANGEMENTS:
            runs.append(
                mps_run(scene, n, arrangement, variant=SERIES_VARIANT, **SERIES_VARIANT_OPTIONS)
            )
    runs += [grid_run(scene, solver, n) for solver, n in p.references]
    return runs


# --------------------------------------------------------------------------- order fit


def orders(rows: list[dict[str, Any]]) -> dict[tuple[str, float], dict[str, Any]]:
    """Observed order per MPS arrangement (default options, and SERIES_VARIANT's series) and
    per grid solver, per time.

    Each entry: "l0" (and "N" for MPS) fitted on the METHOD error of the resolved points,
    "used" / "left_out" (run labels); for MPS also "l0_at_particles", "N_at_particles",
    "used_at_particles", "left_out_at_particles" on the at-particles error, whose points
    are judged against its own floor (row "resolved_at_particles").
    """
    out: dict[tuple[str, float], dict[str, Any]] = {}
    groups: dict[tuple[str, float], list[dict[str, Any]]] = {}
    for row in rows:
        if row["variant"] not in ("", SERIES_VARIANT):
            continue
        key = (series_name(row), row["time"])
        groups.setdefault(key, []).append(row)
    for key, group in groups.items():
        mps = group[0]["solver"] == "mps"
        entry: dict[str, Any] = {}
        # Grid runs have the METHOD error only; MPS runs also the at-particles error.
        for error, resolved_key, suffix in ORDER_MEASURES if mps else ORDER_MEASURES[:1]:
            used, left_out = split_resolved(group, resolved_key)
            entry[f"used{suffix}"] = [g["run"] for g in used]
            entry[f"left_out{suffix}"] = [g["run"] for g in left_out]
            if len({g["l0"] for g in used}) >= 2:
                errors = [g[error] for g in used]
                entry[f"l0{suffix}"] = fit_order([g["l0"] for g in used], errors)
                if mps:
                    entry[f"N{suffix}"] = fit_order([g["particles"] for g in used], errors)
        out[key] = entry
    return out


# --------------------------------------------------------------------------- figures


def series_name(row: dict[str, Any]) -> str:
    """'MPS <arrangement>[ <series variant>]' for an MPS row, the solver's name otherwise."""
    if row["solver"] != "mps":
        return row["solver"]
    name = f"MPS {ARRANGEMENT_NAMES.get(row['arrangement'], row['arrangement'])}"
    return f"{name} {row['variant']}" if row["variant"] else name


def _series(rows: list[dict[str, Any]], t: float) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        if row["variant"] not in ("", SERIES_VARIANT) or abs(row["time"] - t) > 1e-12:
            continue
        out.setdefault(series_name(row), []).append(row)
    for group in out.values():
        group.sort(key=lambda g: g["l0"], reverse=True)
    return out


def _plot_at_particles(
    ax: Any, group: list[dict[str, Any]], x: str, colour: str, name: str
) -> None:
    """The at-particles error of one MPS series, dashed in the series' colour."""
    points = [g for g in group if math.isfinite(g.get("rms_T_at_particles", math.nan))]
    if points:
        ax.plot(
            [g[x] for g in points],
            [g["rms_T_at_particles"] for g in points],
            "--x",
            color=colour,
            ms=5,
            label=f"{name} ({AT_PARTICLES})",
        )


def _plot_floors(ax: Any, series: dict[str, list[dict[str, Any]]], x: str) -> None:
    """The MPS series' floors against abscissa `x`: the interpolation floor (dotted) and the
    at-particles floor (dashed like the at-particles errors), each per abscissa the largest
    over the MPS runs (the at-particles one depends a little on where the particles are)."""
    interpolation: dict[float, float] = {}
    at_particles: dict[float, float] = {}
    for name, group in series.items():
        if not name.startswith("MPS"):
            continue
        interpolation.update({g[x]: g["interpolation_floor_rms"] for g in group})
        for g in group:
            f = g.get("at_particles_floor_rms", math.nan)
            if math.isfinite(f):
                at_particles[g[x]] = max(f, at_particles.get(g[x], 0.0))
    for floors, style, lw, label in (
        (interpolation, "k:", 1, f"interpolation floor ({METHOD})"),
        (at_particles, "k--", 0.8, f"{AT_PARTICLES} floor"),
    ):
        if floors:
            xs = sorted(floors)
            ax.plot(xs, [floors[v] for v in xs], style, lw=lw, label=label)


def _style_error_axes(ax: Any, t: float, xlabel: str) -> None:
    """Log-log axes of the error against the converged reference at time `t`."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS error of T vs converged reference (nondimensional)")
    ax.set_title(f"t = {t:g}", fontsize=9)
    ax.legend(fontsize=7)


def figure_error_vs_n(rows: list[dict[str, Any]], out: Path, command: str) -> Path:
    fig, axes = new_figure(1, len(ERROR_TIMES), figsize=(11, 4.4), constrained_layout=True)
    for ax, t in zip(np.atleast_1d(axes), ERROR_TIMES):
        series = _series(rows, t)
        for name, group in series.items():
            if not name.startswith("MPS"):
                continue
            n = [g["particles"] for g in group]
            (line,) = ax.plot(
                n, [g["rms_T"] for g in group], marker="o", label=f"{name} ({METHOD})"
            )
            _plot_at_particles(ax, group, "particles", line.get_color(), name)
        _plot_floors(ax, series, "particles")
        _style_error_axes(ax, t, "fluid particles N")
    caption = (
        f"MPS error against particle count; solid: {METHOD} onto the reference's cells, dashed: "
        f"{AT_PARTICLES} (reference sampled at the particles)."
    )
    return save_figure(fig, out, caption, command)


def figure_error_vs_spacing(
    rows: list[dict[str, Any]], reference_error: dict[float, float], out: Path, command: str
) -> Path:
    fig, axes = new_figure(1, len(ERROR_TIMES), figsize=(11, 4.6), constrained_layout=True)
    for ax, t in zip(np.atleast_1d(axes), ERROR_TIMES):
        series = _series(rows, t)
        for name, group in series.items():
            h = [g["l0"] for g in group]
            mps = name.startswith("MPS")
            style = "-o" if mps else "-s"
            label = f"{name} ({METHOD})" if mps else name
            (line,) = ax.plot(h, [g["rms_T"] for g in group], style, ms=4, label=label)
            if mps:
                _plot_at_particles(ax, group, "l0", line.get_color(), name)
        _plot_floors(ax, series, "l0")
        ref = reference_error_at(reference_error, t)
        if ref > 0.0:
            ax.axhline(ref, color="0.6", lw=1, ls="-.", label="converged reference's own error")
        _style_error_axes(
            ax, t, "l0 (MPS) or cell size 1/(cells per side) (grids) (nondimensional)"
        )
        ax.invert_xaxis()
    caption = (
        f"Error against spacing, MPS and grid references; MPS solid: {METHOD}, dashed: "
        f"{AT_PARTICLES}."
    )
    return save_figure(fig, out, caption, command)


# --------------------------------------------------------------------------- the study


@dataclass
class ConvergenceData:
    """The runs, their errors and fits, shared with the Pareto study."""

    plan: ConvergencePlan
    runs: list[StudyRun]
    paths: dict[str, Path]
    datasets: dict[str, xr.Dataset]
    failed: dict[str, Path]
    reference_path: Path
    reference: xr.Dataset
    rows: list[dict[str, Any]]
    orders: dict[tuple[str, float], dict[str, Any]]

    @property
    def reference_error(self) -> dict[float, float]:
        return reference_errors(self.reference)


def collect(runs: list[StudyRun], p: ConvergencePlan, study: StartedStudy) -> ConvergenceData:
    """Run (or reuse) `runs`, and measure each against the grid-converged reference."""
    paths = study.execute(runs)
    datasets, failed = read_results(paths)
    reference_path = study.converged_reference(p.converged_levels)
    reference = load_converged_reference(reference_path)
    rows = error_rows(runs, datasets, reference)
    return ConvergenceData(
        p,
        runs,
        paths,
        datasets,
        failed,
        reference_path,
        reference,
        rows,
        orders(rows),
    )


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start("mpsbench study convergence", settings)
    command, out_dir = study.command, settings.out_dir
    p = plan(settings.quick)
    data = collect(convergence_runs(p, study_scene(p.output_step)), p, study)
    figures = [
        figure_error_vs_n(data.rows, out_dir / "fig_convergence_error_vs_n.png", command),
        figure_error_vs_spacing(
            data.rows,
            data.reference_error,
            out_dir / "fig_convergence_error_vs_spacing.png",
            command,
        ),
    ]
    table = write_csv(out_dir / "convergence_errors.csv", data.rows)
    order_table = write_csv(out_dir / "convergence_orders.csv", order_rows(data.orders))
    effect = effect_rows(data.runs, data.rows, data.datasets, data.reference, ("", SERIES_VARIANT))
    effect_table = write_csv(out_dir / EFFECT_TABLE, effect)
    figures.append(figure_arrangement_effect(effect, out_dir / EFFECT_FIGURE, command))
    run_seconds = sum(r["wall_time"] for r in data.rows if r["time"] == ERROR_TIMES[0])
    markdown = (
        _markdown(data, command)
        + "\n".join(markdown_block(effect, EFFECT_FIGURE, EFFECT_TABLE))
        + "\n\n"
        + study.timing_note(run_seconds)
    )
    numbers = {
        "orders": {
            f"{k[0]} t={k[1]:g}": (v["l0"].slope, v["l0"].stderr)
            for k, v in data.orders.items()
            if "l0" in v
        },
        "orders_at_particles": {
            f"{k[0]} t={k[1]:g}": (v["l0_at_particles"].slope, v["l0_at_particles"].stderr)
            for k, v in data.orders.items()
            if "l0_at_particles" in v
        },
        "failed": {k: str(v) for k, v in data.failed.items()},
        "arrangement_effect": effect,
        "arrangement_answer": answer_line(effect),
        "total_wall_time": sum(r["wall_time"] for r in data.rows if r["time"] == ERROR_TIMES[0]),
    }
    # The at-particles fits with their series' arrangement and options and the counts they
    # used, so that the report can set the seed's options against the series variant.
    mps_series = {series_name(r): r for r in data.rows if r["solver"] == "mps"}
    numbers["at_particles_fits"] = [
        {
            "series": name,
            "time": t,
            "arrangement": mps_series[name]["arrangement"],
            "variant": mps_series[name]["variant"],
            "slope": v["l0_at_particles"].slope,
            "stderr": v["l0_at_particles"].stderr,
            "particles": sorted(int(n) for n in v["N_at_particles"].x),
        }
        for (name, t), v in data.orders.items()
        if "l0_at_particles" in v
    ]
    return StudyResult(
        "convergence", markdown, figures, [table, order_table, effect_table], numbers
    )


def order_rows(fits: dict[tuple[str, float], dict[str, Any]]) -> list[dict[str, Any]]:
    """convergence_orders.csv: the METHOD fit and (MPS) the at-particles fit per series, time."""
    rows = []
    for (name, t), entry in sorted(fits.items()):
        fit = entry.get("l0")
        at = entry.get("l0_at_particles")
        rows.append(
            {
                "series": name,
                "time": t,
                "order_in_l0": fit.slope if fit else math.nan,
                "order_stderr": fit.stderr if fit else math.nan,
                "slope_in_N": entry["N"].slope if "N" in entry else math.nan,
                "points": fit.points if fit else 0,
                "left_out": "; ".join(entry["left_out"]),
                "order_in_l0_at_particles": at.slope if at else math.nan,
                "order_stderr_at_particles": at.stderr if at else math.nan,
                "slope_in_N_at_particles": (
                    entry["N_at_particles"].slope if "N_at_particles" in entry else math.nan
                ),
                "points_at_particles": at.points if at else 0,
                "left_out_at_particles": "; ".join(entry.get("left_out_at_particles", [])),
            }
        )
    return rows


def _markdown(data: ConvergenceData, command: str) -> str:
    p = data.plan
    levels = " / ".join(map(str, p.converged_levels))
    ref_err = data.reference_error
    lines = [
        "## Convergence over particle counts (hot_blob)",
        "",
        f"MPS at N = {format_counts(p.counts)} against the grid-converged "
        f"reference (projection on {levels} cells per side, finest level on the "
        f"{p.converged_levels[0]} x {p.converged_levels[0]} cells; its own estimated RMS error "
        + ", ".join(f"{ref_err.get(t, math.nan):.1e} at t = {t:g}" for t in ERROR_TIMES)
        + f"). Particle values are interpolated ({METHOD}) onto the reference's cells; the "
        f"interpolation floor is that method's own error on the initial field at each N. "
        f"Points within {FLOOR_MARGIN:g}x the floor or the reference's own error are not "
        "resolved and are left out of the fits. "
        f"The {AT_PARTICLES} error samples the reference at the fluid particles instead (bicubic "
        "spline, walls by mirrored ghost cells) and takes the RMS over the particles of "
        "T_particle - T_ref(x_p, y_p); its floor is the reference's level difference "
        f"({p.converged_levels[2]} - {p.converged_levels[1]}) sampled at the particles and the "
        "spline's own error on the analytic initial T, and its fit leaves out the points within "
        f"{FLOOR_MARGIN:g}x that floor.",
        "",
    ]
    if p.series_variant_counts:
        lines += [
            f"The {SERIES_VARIANT} series (the best preset, `--method best`: "
            f"{BEST.changes_text}) runs from (a) relaxed, the lattice and the jittered "
            "lattice at N = "
            + format_counts(p.series_variant_counts)
            + "; every other MPS series uses the seed's options. Runs that stopped (a particle "
            "through a wall) are listed below and are not in the fits.",
            "",
        ]
    if any(r.grid == p.converged_levels[1] and r.solver == "projection" for r in data.runs):
        lines += [
            "Note: projection runs on the reference's own levels differ from it by the level "
            "differences only (the reference is their finest level), an underestimate of their "
            "error by a factor of about 1 - 2^-p.",
            "",
        ]
    lines += [
        "Observed order p (error ~ l0^p, least squares on log-log, ± standard error of the slope):",
        "",
        f"| series | t | order in l0 ({METHOD}) | slope in N | points | left out | "
        f"order in l0 ({AT_PARTICLES}) | points | left out |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (name, t), entry in sorted(data.orders.items()):
        slope_n = f"{entry['N'].slope:.2f}" if "N" in entry else "-"
        fit = entry.get("l0")
        at_cells = "- | - | -"
        if "used_at_particles" in entry:  # MPS series
            at = entry.get("l0_at_particles")
            points = at.points if at else 0
            at_cells = f"{format_fit(at)} | {points} | {len(entry['left_out_at_particles'])}"
        lines.append(
            f"| {name} | {t:g} | {format_fit(fit)} | {slope_n} | {fit.points if fit else 0} | "
            f"{len(entry['left_out'])} | {at_cells} |"
        )
    lines += [
        "",
        f"Errors (RMS of T; {METHOD} and {OTHER_METHOD} interpolation and {AT_PARTICLES} for "
        "MPS) and wall times:",
        "",
        f"| run | t | RMS error ({METHOD}) | RMS ({OTHER_METHOD}) | floor | resolved | "
        f"RMS ({AT_PARTICLES}) | its floor | resolved | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data.rows:
        mps = r["solver"] == "mps"
        other = f"{r[f'rms_T_{OTHER_METHOD}']:.2e}" if mps else "-"
        floor = f"{r['interpolation_floor_rms']:.1e}" if mps else "-"
        at = (
            f"{r['rms_T_at_particles']:.2e} | {r['at_particles_floor_rms']:.1e} | "
            f"{yes_no(r['resolved_at_particles'])}"
            if mps
            else "- | - | -"
        )
        lines.append(
            f"| {r['run']} | {r['time']:g} | {r['rms_T']:.2e} | {other} | {floor} | "
            f"{yes_no(r['resolved'])} | {at} | {r['wall_time']:.1f} |"
        )
    lines += failed_runs_block(data.failed)
    lines += figures_and_tables(
        {
            "Error against N": "fig_convergence_error_vs_n.png",
            "Error against spacing": "fig_convergence_error_vs_spacing.png",
        },
        ["convergence_errors.csv", "convergence_orders.csv"],
        command,
    )
    return "\n".join(lines)
