"""Stability stress tests of MPS.

Sweeps, each one change from the default MPS run on `hot_blob`: the Courant
number, Ra, Pr, the initial disorder (jitter amplitude), the MPS method variants
(those mps.options accepts; comparisons.studies.method_variants), and in the full
set a long `benard` run to t = 1. Each run's outcome is one of

- "within tolerance": ran to its end, no drift, RMS error of T at most the tolerance;
- "completed, outside tolerance": ran to its end, no drift, error above the tolerance;
- "drifting": ran to its end, but the number-density deviation (or, for a run
  expected to settle, the kinetic energy) grows (DRIFT rules below);
- "stopped: <cause>": a solver's safety checks stopped it (`mps.driver.RunStopped`:
  non_finite, left_box, dt_collapse, ...), with reason, step, time
  (`comparisons.studies.failures`);
- "failed": any other error (its text is reported).

The tolerance is absolute, the same number for every run: the RMS error of T of the
coarsest grid reference a user would accept (TOLERANCE_SOLVER at TOLERANCE_GRID cells on
the unit square) on hot_blob at its end time against the converged reference, measured in
the same study run.

Every run file (and every last-good state a stopped run left) is checked for
non-finite values and fluid particles outside the box (`file_problems`; the
step quantities dt, ppe_residual, ppe_iterations of the t = 0 sample, which
precedes any step, are NaN by construction and not counted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.lines import Line2D

from comparisons.plots import new_figure, save_figure
from comparisons.studies.common import (
    FULL_LEVELS,
    OUTPUT_STEP,
    QUICK_LEVELS,
    StudyResult,
    StudyRun,
    StudySettings,
    figures_and_tables,
    format_number,
    grid_run,
    mps_run,
    read_results,
    run_wall_time,
    study_scene,
    study_start,
    unique_runs,
    write_csv,
)
from comparisons.studies.failures import failure_details, failure_record
from comparisons.studies.measures import ERROR_TIMES, METHOD, grid_error, particle_errors
from comparisons.studies.method_variants import variants_named
from mps.io import KIND_FLUID, read_run, scene_of
from mps.scene import Scene, load_scene
from reference.converged import load_converged_reference

WITHIN = "within tolerance"
OUTSIDE = "completed, outside tolerance"
DRIFTING = "drifting"
STOPPED = "stopped"  # its outcome reads "stopped: <cause>"
FAILED = "failed"
OUTCOMES = (WITHIN, OUTSIDE, DRIFTING, STOPPED, FAILED)
OUTCOME_COLOURS = dict(zip(OUTCOMES, ("tab:green", "tab:olive", "tab:orange", "tab:red", "k")))
# The tolerance of "within tolerance": the RMS error of T at t = 0.005 of FiPy at 50 x 50 on
# hot_blob against the converged reference (2.5e-3 in the Pareto study before this rule):
# the coarsest grid a user would accept for this flow, and a cost (2 s) that makes it a
# fair bar for a particle run. Absolute, so a run with several per cent error in T is
# never called within tolerance because another MPS run was as bad.
TOLERANCE_SOLVER = "fipy"
TOLERANCE_GRID = 50
# Drift, number density: mean density_deviation_rms over the last quarter of the run more
# than DRIFT_FACTOR times its mean over the second quarter (the first quarter is start-up).
DRIFT_FACTOR = 2.0
# Drift, energy (runs expected to settle only, e.g. benard): mean kinetic energy over the
# last ENERGY_WINDOW (a fraction of the run's duration) above that of the window before by
# more than ENERGY_GROWTH.
ENERGY_WINDOW = 0.1
ENERGY_GROWTH = 0.05
# A fluid particle is outside when beyond a wall by more than this fraction of the box (round-off).
BOX_SLACK = 1e-12
# Step quantities of the initial state (before any step) are NaN by construction in every
# MPS run file (mps.stepper.State defaults): not defined, not a blow-up, so not counted.
UNDEFINED_AT_START = ("dt", "ppe_residual", "ppe_iterations")


@dataclass(frozen=True)
class StressRun:
    run: StudyRun
    sweep: str  # "courant", "Ra", "Pr", "jitter", "variant", "long"
    value: float
    reference: StudyRun | None  # a grid run of the same scene; None: the converged one
    settles: bool = False  # kinetic energy expected to settle (energy-drift rule applies)


@dataclass(frozen=True)
class StabilityPlan:
    counts: tuple[int, ...]
    courant: tuple[float, ...]
    ra: tuple[float, ...]
    pr: tuple[float, ...]
    jitter: tuple[float, ...]
    ra_end_time: float
    reference_grid: int
    long_run: bool
    # MPS method variants by name, run as their own sweep; None: every available one.
    method_variants: tuple[str, ...] | None = None


def plan(quick: bool) -> StabilityPlan:
    if quick:
        return StabilityPlan(
            counts=(625,),
            courant=(0.05, 0.2, 0.5, 1.0),
            ra=(1e3, 1e6),
            pr=(0.71, 1e4),
            jitter=(0.0, 0.1, 0.3),
            ra_end_time=0.0025,
            reference_grid=100,
            long_run=False,
            method_variants=("ppe hs-ecs", "gradient corrected", "shifting fickian"),
        )
    return StabilityPlan(
        counts=(625, 2500),
        courant=(0.05, 0.1, 0.2, 0.4, 0.7, 1.0),
        ra=(1e3, 1e4, 1e5, 1e6),
        pr=(0.71, 7.0, 100.0, 1e3, 1e4),
        jitter=(0.0, 0.1, 0.2, 0.3),
        ra_end_time=0.0025,
        reference_grid=200,
        long_run=True,
    )


def variant_scene(base: Scene, *, end_time: float | None = None, **physics: float) -> Scene:
    """hot_blob with other Ra/Pr and end time; outputs at 0, end/2 and end."""
    overrides = [f"physics.{k}={float(v)!r}" for k, v in physics.items()]
    scene = load_scene(base.name, overrides) if overrides else base
    end = end_time if end_time is not None else base.end_time
    return scene.replace(end_time=end, output_times=(0.0, end / 2.0, end))


def benard_long() -> Scene:
    scene = load_scene("benard")
    return scene.replace(end_time=1.0, output_times=(0.0, 0.25, 0.5, 0.75, 1.0))


def stress_runs(p: StabilityPlan) -> list[StressRun]:
    base = study_scene(OUTPUT_STEP)  # shares its default runs with convergence
    out: list[StressRun] = []
    # Only the variants mps.options accepts; the value is the variant's place in this list.
    method = variants_named(p.method_variants)
    for n in p.counts:
        for i, v in enumerate(method):
            run = _mps(base, n, "lattice", v.name, dict(v.changes))
            out.append(StressRun(run, "variant", float(i), None))
        for c in p.courant:
            changes = {} if c == 0.2 else {"courant": c}
            out.append(
                StressRun(_mps(base, n, "lattice", f"courant {c:g}", changes), "courant", c, None)
            )
        for a in p.jitter:
            arrangement = "lattice" if a == 0.0 else "jitter"
            changes = {"jitter_amplitude": a} if a not in (0.0, 0.1) else {}
            run = _mps(base, n, arrangement, f"jitter {a:g}", changes)
            out.append(StressRun(run, "jitter", a, None))
        for ra in p.ra:
            scene = variant_scene(base, end_time=p.ra_end_time, Ra=ra)
            ref = _reference(scene, p.reference_grid, f"Ra {ra:g}")
            out.append(StressRun(_mps(scene, n, "lattice", f"Ra {ra:g}", {}), "Ra", ra, ref))
        for pr in p.pr:
            scene = variant_scene(base, Pr=pr)
            ref = _reference(scene, p.reference_grid, f"Pr {pr:g}")
            out.append(StressRun(_mps(scene, n, "lattice", f"Pr {pr:g}", {}), "Pr", pr, ref))
    if p.long_run:
        scene = benard_long()
        ref = _reference(scene, 100, "benard t=1")
        run = _mps(scene, 2500, "lattice", "benard t=1", {})
        out.append(StressRun(run, "long", 1.0, ref, settles=True))
    return out


def _reference(scene: Scene, n: int, tag: str) -> StudyRun:
    """A projection run of a sweep's scene, labelled by the sweep value (labels are unique)."""
    run = grid_run(scene, "projection", n)
    return StudyRun(f"projection {n} {scene.name} {tag}", run.spec, "projection", grid=n)


def _mps(scene: Scene, n: int, arrangement: str, tag: str, changes: dict) -> StudyRun:
    run = mps_run(scene, n, arrangement, **changes)
    label = f"MPS {scene.name} N={n} {tag}"
    return StudyRun(label, run.spec, "mps", arrangement, n, variant=tag)


# --------------------------------------------------------------------------- checks


def file_problems(ds: xr.Dataset) -> list[str]:
    """What is wrong with a particle run file: non-finite values, fluid particles outside."""
    problems = []
    for name, var in ds.data_vars.items():
        if np.issubdtype(var.dtype, np.floating):
            values = var.values
            if name in UNDEFINED_AT_START and var.dims == ("t_diag",):
                values = values[1:]  # the sample at t = 0 precedes the first step
            bad = int(np.count_nonzero(~np.isfinite(values)))
            if bad:
                problems.append(f"{name}: {bad} non-finite values")
    if ds.attrs.get("layout") == "particles" and "x" in ds and "kind" in ds:
        scene = scene_of(ds)
        fluid = ds["kind"].values == KIND_FLUID
        x, y = ds["x"].values[:, fluid], ds["y"].values[:, fluid]
        sx, sy = BOX_SLACK * scene.Lx, BOX_SLACK * scene.Ly
        outside = (x < -sx) | (x > scene.Lx + sx) | (y < -sy) | (y > scene.Ly + sy)
        if outside.any():
            k, i = np.argwhere(outside)[0]
            problems.append(
                f"{int(outside.sum())} fluid particle positions outside the box (first: "
                f"particle {int(i)} at output {int(k)}, x = {x[k, i]:.6g}, y = {y[k, i]:.6g})"
            )
    return problems


def density_drift(ds: xr.Dataset) -> float | None:
    """Mean density_deviation_rms over the last quarter / over the second quarter (None: n/a)."""
    if "density_deviation_rms" not in ds or "t_diag" not in ds.dims:
        return None
    t = ds["t_diag"].values
    d = ds["density_deviation_rms"].values
    if t.size < 8:
        return None
    span = t[-1] - t[0]
    second = (t >= t[0] + 0.25 * span) & (t < t[0] + 0.5 * span)
    last = t >= t[0] + 0.75 * span
    early = float(np.mean(d[second]))
    return float(np.mean(d[last]) / early) if early > 0.0 else math.inf


def energy_growth(ds: xr.Dataset, window: float = ENERGY_WINDOW) -> float | None:
    """Relative growth of mean kinetic energy, last `window` (of the run) vs the one before."""
    if "kinetic_energy" not in ds or "t_diag" not in ds.dims:
        return None
    t = ds["t_diag"].values
    ke = ds["kinetic_energy"].values
    end = t[-1]
    span = window * (t[-1] - t[0])
    last = t >= end - span
    before = (t >= end - 2 * span) & (t < end - span)
    if not last.any() or not before.any():
        return None
    prior = float(np.mean(ke[before]))
    return float(np.mean(ke[last]) / prior - 1.0) if prior > 0.0 else math.inf


def classify(
    error: float | None, tolerance: float, drift: float | None, growth: float | None, settles: bool
) -> str:
    """The outcome of a run that ran to its end (see the module docstring for the rules)."""
    if drift is not None and drift > DRIFT_FACTOR:
        return DRIFTING
    if settles and growth is not None and growth > ENERGY_GROWTH:
        return DRIFTING
    if error is not None and math.isfinite(error) and error <= tolerance:
        return WITHIN
    return OUTSIDE


def outcome_category(outcome: str) -> str:
    """The OUTCOMES entry of an outcome ("stopped: left_box" -> "stopped")."""
    return STOPPED if outcome.startswith(STOPPED + ":") else outcome


def failed_outcome(details: dict[str, Any]) -> str:
    """The outcome of a run that did not finish, from failure_details."""
    if details["outcome"] != "stopped by safety checks":
        return FAILED
    return f"{STOPPED}: {details.get('cause') or 'safety check'}"


# --------------------------------------------------------------------------- the study


def _end_error(run: xr.Dataset, reference: xr.Dataset, converged: bool) -> tuple[float, str]:
    """RMS error of T at the run's end time against its reference."""
    end = float(run["time"].values[-1])
    if converged:
        mm = particle_errors(run, reference)  # at the error times; end = 0.005
        return float(mm["rms_T"].values[-1]), "converged reference"
    mm = particle_errors(run, reference, times=[end])
    return float(mm["rms_T"].values[-1]), f"projection {reference['x'].size}"


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start("mpsbench study stability", settings)
    command, out_dir = study.command, settings.out_dir
    p = plan(settings.quick)
    stress = stress_runs(p)
    grid_refs = {s.reference.label: s.reference for s in stress if s.reference}
    tolerance_run = grid_run(study_scene(OUTPUT_STEP), TOLERANCE_SOLVER, TOLERANCE_GRID)
    all_runs = [s.run for s in stress] + list(grid_refs.values()) + [tolerance_run]
    paths = study.execute(unique_runs(all_runs))
    levels = QUICK_LEVELS if settings.quick else FULL_LEVELS
    converged = load_converged_reference(study.converged_reference(levels))

    datasets, failed = read_results(paths)
    rows = []
    for s in stress:
        path = paths[s.run.label]
        row: dict[str, Any] = {
            "run": s.run.label,
            "sweep": s.sweep,
            "value": s.value,
            "particles": s.run.particles,
            "scene": s.run.spec.scene_name,
            "tag": s.run.variant,
        }
        if s.run.label in failed:
            record = failure_record(path)
            row.update(failure_details(record))
            row["outcome"] = failed_outcome(row)
            row["wall_time"] = record.get("wall_time")
            last_good = record.get("last_good_state")
            row["last_good_state"] = last_good or ""
            if last_good and Path(last_good).exists():
                row["file_problems"] = "; ".join(file_problems(read_run(last_good))) or "none"
            rows.append(row)
            continue
        ds = datasets[s.run.label]
        row["file_problems"] = "; ".join(file_problems(ds)) or "none"
        row["wall_time"] = run_wall_time(ds)
        row["steps"] = int(ds.attrs.get("steps", 0))
        reference = converged if s.reference is None else datasets.get(s.reference.label)
        if reference is None:
            row["error"], row["error_against"] = math.nan, "reference run failed"
        else:
            row["error"], row["error_against"] = _end_error(ds, reference, s.reference is None)
        row["density_drift"] = density_drift(ds)
        row["energy_growth"] = energy_growth(ds)
        row["settles"] = s.settles
        row["end_time"] = float(ds["time"].values[-1])
        rows.append(row)
    tolerance_ds = datasets.get(tolerance_run.label)
    tolerance = (
        float(grid_error(tolerance_ds, converged, ERROR_TIMES[-1])["rms_T"])
        if tolerance_ds is not None
        else math.nan
    )
    for row in rows:
        if "outcome" not in row:
            row["tolerance"] = tolerance
            row["outcome"] = classify(
                row["error"],
                row["tolerance"],
                row["density_drift"],
                row["energy_growth"],
                row["settles"],
            )
    figure = figure_maps(rows, out_dir / "fig_stability_maps.png", command)
    table = write_csv(out_dir / "stability_runs.csv", rows)
    run_seconds = sum(
        float(r["wall_time"]) for r in rows if isinstance(r.get("wall_time"), (int, float))
    )
    markdown = _markdown(rows, tolerance_run.label, tolerance, p, command)
    markdown += study.timing_note(run_seconds)
    numbers = {
        "tolerance": tolerance,
        "tolerance_run": tolerance_run.label,
        "outcomes": {r["run"]: r["outcome"] for r in rows},
        "file_problems": {
            r["run"]: r["file_problems"] for r in rows if r.get("file_problems", "none") != "none"
        },
    }
    return StudyResult("stability", markdown, [figure], [table], numbers)


def figure_maps(rows: list[dict[str, Any]], out: Path, command: str) -> Path:
    sweeps = [
        s
        for s in ("courant", "Ra", "Pr", "jitter", "variant", "long")
        if any(r["sweep"] == s for r in rows)
    ]
    counts = sorted({r["particles"] for r in rows})
    fig, axes = new_figure(
        1,
        len(sweeps),
        figsize=(3.2 * len(sweeps) + 1.5, 1.2 + 0.9 * len(counts)),
        constrained_layout=True,
        squeeze=False,
    )
    labels = {
        "courant": "Courant number (nondimensional)",
        "Ra": "Ra (nondimensional)",
        "Pr": "Pr (nondimensional)",
        "jitter": "jitter amplitude / l0 (nondimensional)",
        "variant": "MPS method variant",
        "long": "benard end time (nondimensional)",
    }
    for ax, sweep in zip(axes[0], sweeps):
        chosen = [r for r in rows if r["sweep"] == sweep]
        for r in chosen:
            ax.scatter(
                r["value"],
                counts.index(r["particles"]),
                s=120,
                marker="s",
                color=OUTCOME_COLOURS[outcome_category(r["outcome"])],
                edgecolors="k",
            )
            text = format_number(r.get("error"), ".1e", missing="")
            if outcome_category(r["outcome"]) == STOPPED:
                text = f"t={r['stop_time']:.2g}"
            if text:
                ax.annotate(
                    text,
                    (r["value"], counts.index(r["particles"])),
                    fontsize=6,
                    xytext=(0, 9),
                    textcoords="offset points",
                    ha="center",
                )
        if sweep in ("Ra", "Pr", "courant"):
            ax.set_xscale("log")
        if sweep == "variant":
            names = {r["value"]: r["tag"] for r in chosen}
            ax.set_xticks(
                sorted(names),
                [names[v] for v in sorted(names)],
                rotation=30,
                ha="right",
                fontsize=7,
            )
            ax.set_xlim(min(names) - 0.5, max(names) + 0.5)
        ax.set_yticks(range(len(counts)))
        ax.set_yticklabels([f"N={n}" for n in counts])
        ax.set_ylim(-0.7, len(counts) - 0.3)
        ax.set_xlabel(labels[sweep], fontsize=8)
        ax.set_title(sweep, fontsize=9)
    handles = [
        Line2D([], [], marker="s", ls="", color=c, markeredgecolor="k", label=o)
        for o, c in OUTCOME_COLOURS.items()
    ]
    fig.legend(handles=handles, loc="outside lower center", ncol=len(OUTCOMES), fontsize=7)
    caption = (
        "Stability maps: outcome of each run (RMS error of T at its end, or the time it was "
        "stopped, above)."
    )
    return save_figure(fig, out, caption, command)


def _markdown(
    rows: list[dict[str, Any]],
    tolerance_label: str,
    tolerance: float,
    p: StabilityPlan,
    command: str,
) -> str:
    bar = (
        f"{tolerance:.2e}, the RMS error of T of {tolerance_label} at t = {ERROR_TIMES[-1]:g} "
        "against the converged reference (the coarsest grid a user would accept)"
        if math.isfinite(tolerance)
        else f"not available: {tolerance_label} did not finish, so no run is within tolerance"
    )
    lines = [
        "## Stability stress tests",
        "",
        "Each run is the default MPS run on hot_blob (lattice, Courant 0.2) with one change. "
        f"Ra runs end at t = {p.ra_end_time:g}; the references of Ra and Pr runs are projection "
        f"runs of the same scene on {p.reference_grid} x {p.reference_grid} cells, the others "
        "use the grid-converged reference. Rules:",
        "",
        f"- within tolerance: RMS error of T at the run's end ({METHOD} interpolation) at most "
        f"the tolerance {bar}; completed, outside tolerance: above it;",
        f"- drifting: mean density_deviation_rms over the last quarter of the run above "
        f"{DRIFT_FACTOR:g}x its mean over the second quarter; for runs expected to settle "
        f"(benard), also mean kinetic energy over the last {ENERGY_WINDOW:.0%} of the run above "
        f"that of the {ENERGY_WINDOW:.0%} before by more than {ENERGY_GROWTH:.0%};",
        "- stopped: the run's safety checks (non-finite value, particle through a wall, "
        "collapsed time step) stopped it; reason, step and time below.",
        "",
        "Density drift is the last-quarter / second-quarter ratio ('-': fewer than 8 "
        "diagnostic samples).",
        "",
        "| run | outcome | RMS error | against | density drift | wall s | stopped: reason, step, t"
        " |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        err_s = format_number(r.get("error"))
        drift = r.get("density_drift")
        drift_s = f"{drift:.2f}" if isinstance(drift, float) else "-"
        wall = r.get("wall_time")
        wall_s = f"{wall:.1f}" if isinstance(wall, (int, float)) else "-"
        stop = ""
        if outcome_category(r["outcome"]) in (STOPPED, FAILED):
            stop = f"{r['reason']}, step {r.get('step')}, t = {r.get('stop_time')}"
        lines.append(
            f"| {r['run']} | {r['outcome']} | {err_s} | {r.get('error_against', '-')} | "
            f"{drift_s} | {wall_s} | {stop} |"
        )
    bad = [r for r in rows if r.get("file_problems", "none") != "none"]
    checked = sum(1 for r in rows if "file_problems" in r)
    lines += [""]
    if bad:
        lines += ["**Files with problems** (non-finite values or particles outside the box):", ""]
        lines += [f"- {r['run']}: {r['file_problems']}" for r in bad]
    else:
        lines.append(
            f"All {checked} files checked (run files and last-good states of stopped runs) have "
            "no non-finite value and no fluid particle outside the box."
        )
    counts = {o: sum(1 for r in rows if outcome_category(r["outcome"]) == o) for o in OUTCOMES}
    lines += [
        "",
        "Outcomes: " + ", ".join(f"{o}: {c}" for o, c in counts.items()) + ".",
    ]
    lines += figures_and_tables(
        {"Stability maps": "fig_stability_maps.png"}, ["stability_runs.csv"], command
    )
    return "\n".join(lines)
