"""Stability stress tests of MPS.

Sweeps, each one change from the default MPS run on `hot_blob`: the Courant
number, Ra, Pr, the initial disorder (jitter amplitude), the MPS method variants
(those mps.options accepts; comparisons.studies.method_variants), and in the full
set a long `benard` run to t = 1 and a Courant sweep of the best preset (mps.presets)
from the lattice and the jittered lattice. Every sweep runs at two particle counts, and
each sweep value's outcome is compared between them: where the outcomes differ the value
is labelled "not converged" (`resolution_agreement`). Each run's outcome is one of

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
from matplotlib.ticker import NullFormatter

from comparisons.plots import new_figure, save_figure
from comparisons.studies.common import (
    ARRANGEMENT_NAMES,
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
from comparisons.studies.failures import failure_details, failure_record, last_good_state
from comparisons.studies.measures import ERROR_TIMES, METHOD, grid_error, particle_errors
from comparisons.studies.method_variants import BEST, variants_named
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


# The sweeps in the order the report shows them.
COURANT_BEST = "courant best"
SWEEPS = ("courant", COURANT_BEST, "Ra", "Pr", "jitter", "variant", "long")
# The best preset's Courant sweep starts from these arrangements (the convergence study's
# best-preset series runs from both, so their Courant 0.2 runs are shared with it).
COURANT_BEST_ARRANGEMENTS = ("lattice", "jitter")
NOT_CONVERGED = "not converged"
# "The same error" when choosing a Courant number: at most this fraction above the error at the
# sweep's smallest Courant number (one-sided: a lower error passes, since a larger step's time
# error can cancel part of the space error, as it does for the best preset at N = 10,000:
# 1.95e-3 at Courant 0.2 against 2.39e-3 at 0.05, 2026-12-17). A stated criterion of the
# Courant sweep, not a measurement; the same band (both ways) says when the error "stays flat"
# from the largest Courant number to the smallest.
SAME_ERROR = 0.10


@dataclass(frozen=True)
class StressRun:
    run: StudyRun
    sweep: str  # one of SWEEPS
    value: float
    reference: StudyRun | None  # a grid run of the same scene; None: the converged one
    settles: bool = False  # kinetic energy expected to settle (energy-drift rule applies)
    series: str = ""  # the arrangement within a sweep that runs from several ("courant best")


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
    # The best preset's Courant sweep and the counts it runs at; (): not run.
    courant_best: tuple[float, ...] = ()
    courant_best_counts: tuple[int, ...] = ()


def plan(quick: bool) -> StabilityPlan:
    if quick:
        # Pr 1e4 at N = 2,500 took 158 s, longer than the rest of the quick runs at that
        # count together (about 110 s; Pr 100: 12.9 s; reports/full/stability.md), so the
        # quick Pr sweep ends at Pr 100; the full set runs up to 1e4.
        return StabilityPlan(
            counts=(625, 2500),
            courant=(0.05, 0.2, 0.5, 1.0),
            ra=(1e3, 1e6),
            pr=(0.71, 100.0),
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
        courant_best=(0.05, 0.1, 0.2, 0.4, 0.8),
        courant_best_counts=(2500, 10000),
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
            run = _mps(base, n, "lattice", f"courant {c:g}", {"courant": c})
            out.append(StressRun(run, "courant", c, None))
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
            run = _mps(scene, n, "lattice", "benard t=1", {})
            out.append(StressRun(run, "long", 1.0, ref, settles=True))
    for n in p.courant_best_counts:
        for arrangement in COURANT_BEST_ARRANGEMENTS:
            series = ARRANGEMENT_NAMES[arrangement]
            for c in p.courant_best:
                changes = {**BEST.changes, "courant": c}
                run = _mps(base, n, arrangement, f"{BEST.name} {series} courant {c:g}", changes)
                out.append(StressRun(run, COURANT_BEST, c, None, series=series))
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


# --------------------------------------------------------------------------- resolution


def counts_text(counts: list[int]) -> str:
    """Particle counts as "625 and 2,500" (or "625, 2,500 and 10,000")."""
    names = [f"{n:,}" for n in counts]
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def resolution_agreement(outcomes: dict[int, str]) -> str:
    """Whether one sweep value has the same outcome at every count it ran at."""
    counts = sorted(outcomes)
    if len(counts) < 2:
        return f"one count only (N = {counts_text(counts)}): resolution not checked"
    if len({outcomes[n] for n in counts}) == 1:
        return f"same outcome at N = {counts_text(counts)}"
    return f"{NOT_CONVERGED}: " + ", ".join(f"{outcomes[n]} at N = {n:,}" for n in counts)


def sweep_value_key(row: dict[str, Any]) -> tuple[str, str, float]:
    """The sweep value a run belongs to: its runs at different counts share it."""
    return (row["sweep"], row.get("series", ""), float(row["value"]))


def sweep_value_label(row: dict[str, Any]) -> str:
    """A sweep value by name ("courant 0.05", "variant shifting fickian")."""
    value = row["tag"] if row["sweep"] == "variant" else f"{row['value']:g}"
    series = row.get("series", "")
    return f"{row['sweep']} {value}" + (f" from {series}" if series else "")


def add_agreement(rows: list[dict[str, Any]]) -> dict[str, str]:
    """Each row's `resolution_agreement` (that of its sweep value, in every row of the value);
    returns the agreement by sweep value label, in the order the values first appear."""
    groups: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(sweep_value_key(row), []).append(row)
    agreement = {}
    for group in groups.values():
        text = resolution_agreement({r["particles"]: r["outcome"] for r in group})
        for row in group:
            row["resolution_agreement"] = text
        agreement[sweep_value_label(group[0])] = text
    return agreement


def _finished(row: dict[str, Any]) -> bool:
    return outcome_category(row["outcome"]) in (WITHIN, OUTSIDE, DRIFTING)


def stability_answer(rows: list[dict[str, Any]]) -> str:
    """The study's answer in one line: per count, how many runs did not finish and how many
    of the others are within tolerance; the sweep values whose outcome differs between the
    counts (not converged); the files with problems; and the best preset's Courant limit."""
    one_change = [r for r in rows if r["sweep"] != COURANT_BEST]
    counts = sorted({r["particles"] for r in one_change})
    parts = []
    for n in counts:
        at = [r for r in one_change if r["particles"] == n]
        finished = [r for r in at if _finished(r)]
        within = sum(1 for r in finished if r["outcome"] == WITHIN)
        parts.append(
            f"at N = {n:,}, {len(at) - len(finished)} of {len(at)} runs did not finish and "
            f"{within} of the {len(finished)} that did are within tolerance"
        )
    by_value: dict[tuple[str, str, float], dict[int, str]] = {}
    labels: dict[tuple[str, str, float], str] = {}
    for r in one_change:
        by_value.setdefault(sweep_value_key(r), {})[r["particles"]] = r["outcome"]
        labels[sweep_value_key(r)] = sweep_value_label(r)
    checked = [k for k, outcomes in by_value.items() if len(outcomes) > 1]
    differ = [labels[k] for k in checked if len(set(by_value[k].values())) > 1]
    if differ:
        parts.append(
            f"{NOT_CONVERGED} (outcome differs between N = {counts_text(counts)}) for "
            f"{len(differ)} of {len(checked)} sweep values: " + ", ".join(differ)
        )
    elif checked:
        parts.append(
            f"all {len(checked)} sweep values have the same outcome at N = {counts_text(counts)}"
        )
    problems = sum(1 for r in rows if r.get("file_problems", "none") != "none")
    parts.append(
        "no run file holds a NaN or a particle outside the box"
        if not problems
        else f"{problems} run files hold a NaN or a particle outside the box"
    )
    best = [r for r in rows if r["sweep"] == COURANT_BEST]
    if best:
        parts.append(same_error_courant_text(best))
    return "; ".join(parts)


# --------------------------------------------------------------------------- Courant sweep


def completed_errors(rows: list[dict[str, Any]]) -> dict[float, float]:
    """The end error by Courant number of the runs that ran to their end."""
    return {
        float(r["value"]): float(r["error"])
        for r in rows
        if _finished(r) and isinstance(r.get("error"), (int, float)) and math.isfinite(r["error"])
    }


def courant_trend(errors: dict[float, float]) -> str | None:
    """How the error goes from the largest Courant number to the smallest (of the runs
    that completed): "falls", "stays flat" (within SAME_ERROR) or "rises"; None with fewer
    than two completed runs."""
    if len(errors) < 2:
        return None
    ratio = errors[min(errors)] / errors[max(errors)]
    if abs(ratio - 1.0) <= SAME_ERROR:
        return "stays flat"
    return "falls" if ratio < 1.0 else "rises"


def same_error_courant(by_count: dict[int, list[dict[str, Any]]]) -> float | None:
    """The largest Courant number whose error is at most SAME_ERROR above the smallest
    Courant number's at every count; None when the smallest did not complete at some count."""
    smallest = min(float(r["value"]) for rows in by_count.values() for r in rows)
    errors = [completed_errors(rows) for rows in by_count.values()]
    if any(smallest not in e for e in errors):
        return None
    values = sorted({c for e in errors for c in e}, reverse=True)
    for c in values:
        if all(c in e and e[c] / e[smallest] - 1.0 <= SAME_ERROR for e in errors):
            return c
    return smallest


def _series_rows(rows: list[dict[str, Any]]) -> dict[str, dict[int, list[dict[str, Any]]]]:
    """Rows of the Courant sweep by arrangement, then count."""
    out: dict[str, dict[int, list[dict[str, Any]]]] = {}
    for r in rows:
        out.setdefault(r["series"], {}).setdefault(r["particles"], []).append(r)
    return out


def courant_trend_text(rows: list[dict[str, Any]]) -> str:
    """For each arrangement of the Courant sweep: whether the error falls, stays flat or
    rises from the largest Courant number to the smallest at each count, with the errors;
    "not converged" where the counts disagree."""
    values = sorted({float(r["value"]) for r in rows})
    parts = []
    for series, by_count in _series_rows(rows).items():
        words, details = {}, []
        for n, runs in sorted(by_count.items()):
            errors = completed_errors(runs)
            words[n] = courant_trend(errors) or "not measured (fewer than two completed runs)"
            detail = f"N = {n:,}: " + (
                f"{errors[max(errors)]:.2e} at {max(errors):g} -> "
                f"{errors[min(errors)]:.2e} at {min(errors):g}"
                if len(errors) >= 2
                else "-"
            )
            unfinished = [r for r in runs if not _finished(r)]
            if unfinished:
                detail += ", not finished: " + ", ".join(
                    f"{r['value']:g} ({r['outcome']})" for r in unfinished
                )
            details.append(detail)
        counts = sorted(words)
        if len(set(words.values())) == 1:
            said = f"{words[counts[0]]} at N = {counts_text(counts)}"
        else:
            said = f"{NOT_CONVERGED}: " + ", ".join(f"{words[n]} at N = {n:,}" for n in counts)
        parts.append(f"{series}: {said} ({'; '.join(details)})")
    return (
        f"Error of the {BEST.name} preset as the Courant number goes from {max(values):g} to "
        f"{min(values):g}: " + "; ".join(parts) + "."
    )


def same_error_courant_text(rows: list[dict[str, Any]]) -> str:
    """The largest Courant number of the best preset whose error is at most SAME_ERROR above
    the smallest Courant number's at every count, for each arrangement."""
    smallest = min(float(r["value"]) for r in rows)
    counts = sorted({r["particles"] for r in rows})
    cells = []
    for series, by_count in _series_rows(rows).items():
        c = same_error_courant(by_count)
        cells.append(
            f"{c:g} from {series}"
            if c is not None
            else f"not measured from {series} (Courant {smallest:g} did not finish at every count)"
        )
    return (
        f"largest Courant number of the {BEST.name} preset whose error is at most "
        f"{SAME_ERROR:.0%} above Courant {smallest:g}'s at N = {counts_text(counts)}: "
        + ", ".join(cells)
    )


# --------------------------------------------------------------------------- the study


def _end_error(run: xr.Dataset, reference: xr.Dataset, converged: bool) -> tuple[float, str]:
    """RMS error of T at the run's end time against its reference."""
    end = float(run["time"].values[-1])
    if converged:
        mm = particle_errors(run, reference)  # at the error times; end = 0.005
        return float(mm["rms_T"].values[-1]), "converged reference"
    mm = particle_errors(run, reference, times=[end])
    return float(mm["rms_T"].values[-1]), f"projection {reference['x'].size}"


def failed_run_cells(path: Path) -> dict[str, Any]:
    """The table cells of a run that failed, from its failure record at `path` (what the
    store gave for it in place of a run file): no error to measure, the stop's details
    and outcome, its wall time, and its last good state (failures.last_good_state, so a
    moved store keeps it) with what is wrong in it. Both of its cells are always set,
    blank without one, so that the table's columns keep one order."""
    record = failure_record(path)
    cells: dict[str, Any] = {"error": math.nan, **failure_details(record, path)}
    cells["outcome"] = failed_outcome(cells)
    cells["wall_time"] = record.get("wall_time")
    last_good = last_good_state(path)
    cells["last_good_state"] = last_good if last_good.exists() else ""
    cells["file_problems"] = ""
    if last_good.exists():
        cells["file_problems"] = "; ".join(file_problems(read_run(last_good))) or "none"
    return cells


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
            "series": s.series,
        }
        if s.run.label in failed:
            row.update(failed_run_cells(path))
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
    agreement = add_agreement(rows)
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
        "agreement": agreement,
        "answer": stability_answer(rows),
        "file_problems": {
            r["run"]: r["file_problems"] for r in rows if r.get("file_problems", "none") != "none"
        },
    }
    best = [r for r in rows if r["sweep"] == COURANT_BEST]
    if best:
        numbers["courant_best"] = courant_trend_text(best)
    return StudyResult("stability", markdown, [figure], [table], numbers)


def figure_maps(rows: list[dict[str, Any]], out: Path, command: str) -> Path:
    """One panel per sweep, one row of squares per count (and arrangement, where a sweep runs
    from several); a dotted red line joins a value's counts where their outcomes differ."""
    sweeps = [s for s in SWEEPS if any(r["sweep"] == s for r in rows)]
    panel_rows = {
        sweep: sorted(
            {(r.get("series", ""), r["particles"]) for r in rows if r["sweep"] == sweep},
            key=lambda key: (key[0], key[1]),
        )
        for sweep in sweeps
    }
    most = max((len(v) for v in panel_rows.values()), default=1)
    fig, axes = new_figure(
        1,
        len(sweeps),
        figsize=(3.2 * len(sweeps) + 1.5, 1.4 + 0.9 * most),
        constrained_layout=True,
        squeeze=False,
    )
    labels = {
        "courant": "Courant number (nondimensional)",
        COURANT_BEST: f"Courant number, {BEST.name} preset (nondimensional)",
        "Ra": "Ra (nondimensional)",
        "Pr": "Pr (nondimensional)",
        "jitter": "jitter amplitude / l0 (nondimensional)",
        "variant": "MPS method variant",
        "long": "benard end time (nondimensional)",
    }
    for ax, sweep in zip(axes[0], sweeps):
        chosen = [r for r in rows if r["sweep"] == sweep]
        place = {key: i for i, key in enumerate(panel_rows[sweep])}

        def y_of(r: dict[str, Any], place: dict = place) -> int:
            return place[(r.get("series", ""), r["particles"])]

        groups: dict[tuple[str, str, float], list[dict[str, Any]]] = {}
        for r in chosen:
            groups.setdefault(sweep_value_key(r), []).append(r)
        for group in groups.values():
            if len({r["outcome"] for r in group}) > 1:
                ys = [y_of(r) for r in group]
                ax.plot(
                    [group[0]["value"]] * 2, [min(ys), max(ys)], ls=":", color="tab:red", zorder=0
                )
        for r in chosen:
            ax.scatter(
                r["value"],
                y_of(r),
                s=120,
                marker="s",
                color=OUTCOME_COLOURS[outcome_category(r["outcome"])],
                edgecolors="k",
                zorder=2,
            )
            text = format_number(r.get("error"), ".1e", missing="")
            if outcome_category(r["outcome"]) == STOPPED:
                text = f"t={r['stop_time']:.2g}"
            if text:
                ax.annotate(
                    text,
                    (r["value"], y_of(r)),
                    fontsize=6,
                    xytext=(0, 9),
                    textcoords="offset points",
                    ha="center",
                )
        if sweep in ("Ra", "Pr", "courant", COURANT_BEST):
            ax.set_xscale("log")
        if sweep in ("courant", COURANT_BEST):  # values within about a decade: name each
            values = sorted({r["value"] for r in chosen})
            ax.set_xticks(values, [f"{v:g}" for v in values], fontsize=7)
            ax.xaxis.set_minor_formatter(NullFormatter())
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
        ax.set_yticks(range(len(place)))
        ax.set_yticklabels(
            [f"{series} N={n}" if series else f"N={n}" for series, n in panel_rows[sweep]],
            fontsize=7,
        )
        ax.set_ylim(-0.7, len(place) - 0.3)
        ax.set_xlabel(labels[sweep], fontsize=8)
        ax.set_title(sweep, fontsize=9)
    handles = [
        Line2D([], [], marker="s", ls="", color=c, markeredgecolor="k", label=o)
        for o, c in OUTCOME_COLOURS.items()
    ]
    handles.append(
        Line2D([], [], ls=":", color="tab:red", label=f"outcome differs: {NOT_CONVERGED}")
    )
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7)
    caption = (
        "Stability maps: outcome of each run at each particle count (RMS error of T at its "
        "end, or the time it was stopped, above); a dotted red line joins the counts of a "
        "sweep value whose outcomes differ (not converged)."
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
        "Each run is the default MPS run on hot_blob (lattice, Courant 0.2) with one change, "
        f"at N = {counts_text(list(p.counts))}. "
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
        "diagnostic samples). Resolution agreement: whether the sweep value has the same "
        f"outcome at every count it ran at ('{NOT_CONVERGED}' where the outcomes differ).",
        "",
        f"**Answer:** {stability_answer(rows)}.",
        "",
        "| run | outcome | resolution agreement | RMS error | against | density drift | wall s "
        "| stopped: reason, step, t |",
        "|---|---|---|---|---|---|---|---|",
    ]
    first = {}
    for i, r in enumerate(rows):
        first.setdefault(sweep_value_key(r), i)
    in_pairs = sorted(rows, key=lambda r: (first[sweep_value_key(r)], r["particles"]))
    for r in in_pairs:
        err_s = format_number(r.get("error"))
        drift = r.get("density_drift")
        drift_s = f"{drift:.2f}" if isinstance(drift, float) else "-"
        wall = r.get("wall_time")
        wall_s = f"{wall:.1f}" if isinstance(wall, (int, float)) else "-"
        stop = ""
        if outcome_category(r["outcome"]) in (STOPPED, FAILED):
            stop = f"{r['reason']}, step {r.get('step')}, t = {r.get('stop_time')}"
        lines.append(
            f"| {r['run']} | {r['outcome']} | {r.get('resolution_agreement', '-')} | {err_s} | "
            f"{r.get('error_against', '-')} | {drift_s} | {wall_s} | {stop} |"
        )
    best = [r for r in rows if r["sweep"] == COURANT_BEST]
    if best:
        lines += ["", *_courant_best_lines(best)]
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


def _courant_best_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The best preset's Courant sweep: error and wall time of each run by Courant number,
    count and arrangement, and what the errors say."""
    columns = sorted({(r["particles"], r["series"]) for r in rows})
    cell = {(r["particles"], r["series"], float(r["value"])): r for r in rows}
    lines = [
        f"**Courant sweep of the {BEST.name} preset** ({BEST.changes_text}), RMS error of T "
        f"at t = {ERROR_TIMES[-1]:g} against the converged reference, and wall time:",
        "",
        "| Courant | " + " | ".join(f"N = {n:,} {series}" for n, series in columns) + " |",
        "|---" * (len(columns) + 1) + "|",
    ]
    for c in sorted({float(r["value"]) for r in rows}, reverse=True):
        cells = []
        for n, series in columns:
            r = cell.get((n, series, c))
            if r is None:
                cells.append("-")
                continue
            wall = r.get("wall_time")
            wall_s = f"{wall:.1f} s" if isinstance(wall, (int, float)) else "- s"
            shown = format_number(r.get("error")) if _finished(r) else r["outcome"]
            cells.append(f"{shown}, {wall_s}")
        lines.append(f"| {c:g} | " + " | ".join(cells) + " |")
    limit = same_error_courant_text(rows)
    lines += ["", courant_trend_text(rows), "", limit[0].upper() + limit[1:] + "."]
    return lines
