"""MPS variants on `hot_blob`: which fix the seed's method, at what cost.

For the seed's method ("seed default") and each MPS variant of mps/options.py (one change
each: PPE source, gradient, Laplacian, shifting; `comparisons.studies.method_variants`),
plus one combination picked from the single-variant results (`pick_combination`),
hot_blob runs from

- arrangement (a) relaxed and (b) lattice at N = PAIR_PARTICLES, and
- a jittered lattice (0.1 l0) at several N, for the observed order,

and the study measures, per variant (`comparisons.studies.variant_rows`): the RMS error of
T against the grid-converged reference at the error times (the "linear" interpolation
onto the reference's cells and its floor rule, `comparisons.studies.measures`), the
at-particles error (the reference sampled at the fluid particles,
`comparisons.at_particles.error_at_particles`, judged against its own, much lower floor),
the RMS difference of T between (a) and (b) (both interpolated the same way onto the same
cells), the observed order in l0 from the jitter counts on both errors, the cost per step
(wall and CPU seconds, PPE iterations) and the outcome (completed, or stopped with its
reason). Variants the options module does not accept yet are listed with its error text
and not run. The section leads with `comparisons.studies.variant_answers`; its figure is
`comparisons.studies.variant_figure`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import xarray as xr

from comparisons.executor import is_failure
from comparisons.studies.common import (
    FULL_LEVELS,
    OUTPUT_STEP,
    QUICK_LEVELS,
    StartedStudy,
    StudyResult,
    StudySettings,
    figures_and_tables,
    format_counts,
    format_number,
    format_order,
    mps_run,
    read_results,
    study_scene,
    study_start,
    unique_runs,
    write_csv,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.measures import (
    AT_PARTICLES,
    ERROR_TIMES,
    FLOOR_MARGIN,
    METHOD,
    format_fit,
    reference_errors,
)
from comparisons.studies.method_variants import (
    COMBINED_VARIANTS,
    SEED,
    SINGLE_VARIANTS,
    MethodVariant,
    available_variants,
)
from comparisons.studies.variant_answers import answer_lines
from comparisons.studies.variant_figure import figure_variants
from comparisons.studies.variant_rows import (
    VariantRun,
    pair_differences,
    pick_combination,
    run_rows,
    summary_rows,
    variant_orders,
)
from mps.relaxed import relaxed_available
from mps.scene import Scene
from reference.converged import load_converged_reference

PAIR_PARTICLES = 2500
# N = 10000 is left out of the quick set: a hot_blob run there takes ~50 s per variant and
# there are ~10 variants, far more than the quick set's budget.
QUICK_JITTER_COUNTS = (625, 2500)
FULL_JITTER_COUNTS = (625, 2500, 10000)


@dataclass(frozen=True)
class VariantsPlan:
    pair_particles: int
    jitter_counts: tuple[int, ...]
    converged_levels: tuple[int, int, int]
    error_times: tuple[float, ...] = ERROR_TIMES
    output_step: float = OUTPUT_STEP
    scene: Scene | None = None  # None: hot_blob with the arrangement study's snapshots
    reference_path: Path | None = None  # None: the shared grid-converged reference
    variants: tuple[MethodVariant, ...] | None = None  # None: every available single variant
    combine: bool = True
    max_steps: int | None = None


def plan(quick: bool) -> VariantsPlan:
    if quick:
        return VariantsPlan(PAIR_PARTICLES, QUICK_JITTER_COUNTS, QUICK_LEVELS)
    return VariantsPlan(PAIR_PARTICLES, FULL_JITTER_COUNTS, FULL_LEVELS)


def arrangement_of_a(particles: int) -> tuple[str, str]:
    """The arrangement standing for (a) at this count, and a note for the report."""
    if relaxed_available(particles):
        return "relaxed", "arrangement (a) is the relaxed Benard arrangement"
    return (
        "jitter",
        f"no relaxed arrangement exists for N = {particles:,}: a jittered lattice (0.1 l0) "
        "stands in for (a)",
    )


def variant_runs(p: VariantsPlan, scene: Scene, variants: list[MethodVariant]) -> list[VariantRun]:
    a_name, _ = arrangement_of_a(p.pair_particles)
    extra = {} if p.max_steps is None else {"max_steps": p.max_steps}
    out = []
    for v in variants:
        tag = "" if v is SEED or not v.changes else v.name
        changes = {**v.changes, **extra}
        for role, arrangement in (("a", a_name), ("b", "lattice")):
            run = mps_run(scene, p.pair_particles, arrangement, tag, **changes)
            out.append(VariantRun(v, role, run))
        for n in p.jitter_counts:
            out.append(VariantRun(v, "jitter", mps_run(scene, n, "jitter", tag, **changes)))
    return out


# --------------------------------------------------------------------------- the study


@dataclass
class VariantsData:
    plan: VariantsPlan
    variants: list[MethodVariant]
    unavailable: dict[str, str]
    combination_note: str
    vruns: list[VariantRun]
    rows: list[dict[str, Any]]
    differences: dict[str, dict[float, float]]
    orders: dict[tuple[str, float], dict[str, Any]]
    summary: list[dict[str, Any]]
    failed: dict[str, Path]
    reference_error: dict[float, float]


def _reference(p: VariantsPlan, study: StartedStudy) -> xr.Dataset:
    path = p.reference_path or study.converged_reference(p.converged_levels)
    return load_converged_reference(path)


def _measure(
    p: VariantsPlan,
    scene: Scene,
    variants: list[MethodVariant],
    reference: xr.Dataset,
    study: StartedStudy,
) -> tuple[list[VariantRun], dict[str, Path], dict[str, xr.Dataset], list[dict[str, Any]]]:
    vruns = variant_runs(p, scene, variants)
    paths = study.execute(unique_runs(vr.run for vr in vruns))
    datasets, _ = read_results(paths)
    return vruns, paths, datasets, run_rows(vruns, paths, datasets, reference, p.error_times)


def collect(p: VariantsPlan, study: StartedStudy) -> VariantsData:
    scene = p.scene or study_scene(p.output_step)
    reference = _reference(p, study)
    times = p.error_times
    if p.variants is None:
        singles, unavailable = available_variants(SINGLE_VARIANTS + COMBINED_VARIANTS)
    else:
        singles, unavailable = available_variants(p.variants)
    variants = [SEED, *singles]
    vruns, paths, datasets, rows = _measure(p, scene, variants, reference, study)
    orders = variant_orders(rows, times)
    differences = pair_differences(vruns, datasets, reference, times)
    summary = summary_rows(variants, rows, differences, orders, times)
    note = "not asked for (plan.combine = False)"
    if p.combine:
        combo, note = pick_combination(summary, variants, times[-1])
        if combo is not None and any(v.changes == combo.changes for v in variants):
            note += " (already run as a fixed combination)"
            combo = None
        if combo is not None:
            more, more_paths, more_data, more_rows = _measure(p, scene, [combo], reference, study)
            variants.append(combo)
            vruns += more
            paths.update(more_paths)
            datasets.update(more_data)
            rows += more_rows
            orders = variant_orders(rows, times)
            differences = pair_differences(vruns, datasets, reference, times)
            summary = summary_rows(variants, rows, differences, orders, times)
    failed = {label: path for label, path in paths.items() if is_failure(path)}
    reference_error = reference_errors(reference)
    return VariantsData(
        p,
        variants,
        unavailable,
        note,
        vruns,
        rows,
        differences,
        orders,
        summary,
        failed,
        reference_error,
    )


def run_study(settings: StudySettings, plan_override: VariantsPlan | None = None) -> StudyResult:
    """The variants study (see the module docstring); `plan_override` is for tests."""
    study = study_start("mpsbench study variants", settings)
    command, out_dir = study.command, settings.out_dir
    p = plan_override or plan(settings.quick)
    data = collect(p, study)
    a_name, a_note = arrangement_of_a(p.pair_particles)
    figure = figure_variants(
        data.rows,
        data.variants,
        p.error_times,
        out_dir / "fig_variants.png",
        command,
        a_name,
        p.pair_particles,
    )
    runs_table = write_csv(out_dir / "variants_runs.csv", data.rows)
    summary_table = write_csv(out_dir / "variants_summary.csv", data.summary)
    # One entry per run ((a) and a jitter count can be the same run).
    unique = {r["run"]: r for r in data.rows if r["time"] == p.error_times[0]}
    seen = {k: r["wall_time"] for k, r in unique.items() if math.isfinite(r["wall_time"])}
    cpu = sum(
        r["cpu_per_step"] * r["steps"]
        for r in unique.values()
        if r["completed"] and math.isfinite(r["cpu_per_step"])
    )
    elapsed = time.perf_counter() - study.started
    markdown = _markdown(data, a_name, a_note, command, len(p.jitter_counts) == 2)
    markdown += study.timing_note(sum(seen.values()))
    markdown += (
        f"The completed runs' stepping took {cpu:.0f} CPU seconds in all (phase process "
        "times), a measure of the set's cost that does not depend on the machine's load.\n"
    )
    numbers = {
        "summary": data.summary,
        "rows": data.rows,
        "unavailable": data.unavailable,
        "combination": data.combination_note,
        "failed": {k: str(v) for k, v in data.failed.items()},
        "elapsed": elapsed,
        "run_seconds": sum(seen.values()),
        "answers": answer_lines(
            data.summary, data.orders, p.error_times, len(p.jitter_counts) == 2
        ),
    }
    return StudyResult("variants", markdown, [figure], [runs_table, summary_table], numbers)


def _markdown(data: VariantsData, a_name: str, a_note: str, command: str, two_point: bool) -> str:
    p = data.plan
    times = p.error_times
    t_last = times[-1]
    counts = format_counts(p.jitter_counts)
    levels = " / ".join(map(str, p.converged_levels))
    lines = [
        "## MPS variants (hot_blob)",
        "",
        *answer_lines(data.summary, data.orders, times, two_point),
        "",
        f"Each variant is one change from the seed's MPS options (a combination: several), run "
        f"on hot_blob from (a) {a_name} and (b) lattice at N = {p.pair_particles:,} and from a "
        f"jittered lattice (0.1 l0) at N = {counts} for the observed order"
        + (" (two counts: a two-point fit, no standard error)" if two_point else "")
        + f". Errors: RMS of T against the grid-converged reference (projection {levels}), "
        f"{METHOD} interpolation onto its cells; the (a)-(b) difference interpolates both "
        f"runs the same way onto the same cells. Points within {FLOOR_MARGIN:g}x the "
        "interpolation floor or the reference's own error are left out of the order fits. "
        f"The {AT_PARTICLES} error samples the reference at the fluid particles instead "
        "(bicubic spline; RMS over the particles of T_particle - T_ref(x_p, y_p)); its floor is "
        "the reference's level difference at the particles and the spline's own error, and its "
        f"order fit leaves out the points within {FLOOR_MARGIN:g}x that floor. Cost: "
        "seconds per step on this shared 2-core machine, two runs at a time (see below the "
        f"table). Note: {a_note}.",
        "",
        f"Combination: {data.combination_note}.",
        "",
    ]
    if data.unavailable:
        lines += ["Variants not run (the options module does not accept them yet):", ""]
        lines += [f"- {name}: {reason}" for name, reason in data.unavailable.items()]
        lines += [""]
    head = [f"err (a) t={t:g}" for t in times] + [f"err (b) t={t:g}" for t in times]
    head += [f"(a)-(b) t={t:g}" for t in times]
    lines += [
        "| variant | outcome (a) / (b) | "
        + " | ".join(head)
        + f" | order t={t_last:g} | order {AT_PARTICLES} t={t_last:g} | CPU s/step | "
        "CPU vs seed | stepping wall s/step | run wall s/step | PPE it/step |",
        "|---|---|" + "---|" * (len(head) + 7),
    ]
    for r in data.summary:
        cells = [format_number(r[f"error_a_t{t:g}"]) for t in times]
        cells += [format_number(r[f"error_b_t{t:g}"]) for t in times]
        cells += [format_number(r[f"difference_ab_t{t:g}"]) for t in times]
        order = format_order(r[f"order_t{t_last:g}"], r[f"order_stderr_t{t_last:g}"])
        order_at = format_order(
            r[f"order_at_particles_t{t_last:g}"], r[f"order_at_particles_stderr_t{t_last:g}"]
        )
        outcome = " / ".join(
            _short(r[f"outcome_{role}"], r[f"stop_time_{role}"]) for role in ("a", "b")
        )
        lines.append(
            f"| {r['variant']} | {outcome} | "
            + " | ".join(cells)
            + f" | {order} | {order_at} | {format_number(r['cpu_per_step_pair_mean'], '.3g')} | "
            f"{format_number(r['cpu_per_step_ratio'], '.2f')} | "
            f"{format_number(r['stepping_wall_per_step_pair_mean'], '.3g')} | "
            f"{format_number(r['wall_per_step_pair_mean'], '.3g')} | "
            f"{format_number(r['ppe_iterations_per_step_pair_mean'], '.1f')} |"
        )
    lines += [
        "",
        "Per-step costs are means over the (a) and (b) runs: CPU (the stepper's phase process "
        "times), stepping wall (the stepper's own wall time) and run wall (the whole solver call "
        "from set-up to its result; Numba compilation is not in it: each pool worker compiles "
        "before its first run). CPU vs seed is the geometric mean over every run (same "
        "arrangement and N) completed by both; it is the cost figure to quote, as wall times "
        "on this shared machine mostly measure the other jobs.",
        "",
        f"Jittered-lattice errors (RMS of T against the converged reference) by N, {METHOD} "
        f'and {AT_PARTICLES} (its floor in brackets; "(floor)": within '
        f"{FLOOR_MARGIN:g}x the floor, left out of the fit):",
        "",
        "| variant | t | "
        + " | ".join(f"N={n:,} ({METHOD})" for n in p.jitter_counts)
        + f" | order ({METHOD}) | "
        + " | ".join(f"N={n:,} ({AT_PARTICLES})" for n in p.jitter_counts)
        + f" | order ({AT_PARTICLES}) |",
        "|---|---|" + "---|" * (2 * len(p.jitter_counts) + 2),
    ]
    for v in data.variants:
        for t in times:
            at = {
                r["particles"]: r
                for r in data.rows
                if r["variant"] == v.name and r["role"] == "jitter" and r["time"] == t
            }
            cells, cells_at = [], []
            for n in p.jitter_counts:
                r = at.get(n)
                if r is None or not r["completed"]:
                    cells.append("stopped" if r is not None else "-")
                    cells_at.append(cells[-1])
                else:
                    cells.append(format_number(r["rms_T"]) + ("" if r["resolved"] else " (floor)"))
                    at_floor = format_number(r["at_particles_floor"], ".1e")
                    cells_at.append(
                        f"{format_number(r['rms_T_at_particles'])} [{at_floor}]"
                        + ("" if r["resolved_at_particles"] else " (floor)")
                    )
            entry = data.orders.get((v.name, t), {})
            lines.append(
                f"| {v.name} | {t:g} | "
                + " | ".join(cells)
                + f" | {format_fit(entry.get('fit'))} | "
                + " | ".join(cells_at)
                + f" | {format_fit(entry.get('fit_at_particles'))} |"
            )
    lines += failed_runs_block(data.failed, "Runs that did not complete:")
    lines += figures_and_tables(
        {"MPS variants": "fig_variants.png"},
        ["variants_runs.csv", "variants_summary.csv"],
        command,
        {"variants_runs.csv": "(one row per run and time, with per-phase wall seconds per step)"},
    )
    return "\n".join(lines)


def _short(outcome: str, stop_time: float) -> str:
    if outcome in ("completed", "not run"):
        return outcome
    word = outcome.split(":")[0]
    return f"{word} at t = {stop_time:.2g}" if math.isfinite(stop_time) else word
