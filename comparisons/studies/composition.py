"""The composition study: chemical mixing scored on the van Keken et al. (1997) Rayleigh-Taylor
benchmark (`rayleigh_taylor`, case 1a) against a grid-converged composition reference.

Every solver runs the same scene: the projection solver and FiPy on a ladder of grids, MPS
with the seed's method, the best preset (`--method best`) and the Stokes-limit preset
(`--method stokes`, mps.presets) on a ladder of particle counts. Each run is scored from its
run file alone by
`reference.composition_measures`: vrms(t) and its first maximum, the early growth rate, and
at fixed times the L1 difference of C from the converged reference's C (every run's C put on
the reference's points by a method whose own error on the exact initial field is stated beside
it), the mixed area (0.05 < C < 0.95), the light volume and the interface length. The
Pareto puts each measure's error against the run's wall time. After the first overturn
(composition_after_overturn): the second vrms maximum and the mean vrms over a late window,
from the sharp and the smoothed interface, for the reference's levels, FiPy and the stokes
preset run from both interfaces to t = 1000 (SECOND_OVERTURN_PARTICLES).

MPS runs from the hexagonal lattice: a square lattice of whole rows and columns cannot fill
the 0.9142 x 1 box (mps.arrangements.square_counts), so the seed's lattice (b) and the
jittered lattice are not available here.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons.plots import (
    field_panels,
    grid_field_image,
    new_figure,
    save_figure,
    style_unit_panel,
)
from comparisons.store import RunSpec
from comparisons.studies import composition_after_overturn as after_overturn
from comparisons.studies.common import (
    StartedStudy,
    StudyResult,
    StudySettings,
    figures_and_tables,
    format_counts,
    format_number,
    mps_spec,
    read_results,
    run_wall_time,
    study_start,
    write_csv,
)
from comparisons.studies.composition_numbers import (
    PUBLISHED_FIRST_PEAK,
    PUBLISHED_FIRST_PEAK_TIME,
    PUBLISHED_GROWTH_RATE,
    first_peak_agreement,
    is_particles,
    reference_value,
    run_errors,
    run_measures,
    snapshot_index,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.heavy_layer_numbers import particle_composition_check
from comparisons.studies.method_variants import BEST, STOKES
from mps.io import KIND_FLUID
from mps.provenance import code_hash
from mps.scene import Scene, load_scene
from reference.converged_composition import (
    load_converged_rayleigh_taylor,
    make_converged_rayleigh_taylor,
)

SCENE = "rayleigh_taylor"
STUDY_COMMAND = "mpsbench study composition"
MPS_ARRANGEMENT = "hex"
# The MPS methods of the study: the seed's (today's defaults), the best preset, and the
# preset for the Stokes limit, whose provisional step feels the pressure (mps.presets).
MPS_METHODS = {
    "seed's method": {},
    BEST.name: BEST.changes,
    STOKES.name: STOKES.changes,
}
# Where the grids' snapshots are taken (the scene's own output times, up to the end used).
SNAPSHOT_TIMES = (0.0, 100.0, 200.0, 300.0, 500.0, 1000.0, 2000.0)
# MPS runs end after the first overturn: its step from rest is sqrt(C l0 / (Pr Ra |B|)),
# 0.062 at N = 2,500 (about 4,800 steps to t = 300, 4 minutes on this machine), so t = 2000
# would take half an hour at 2,500 and hours at 10,000. The grids run to the scene's end.
MPS_END_TIME = 300.0
MPS_END_TIME_REASON = (
    "the MPS step from rest is sqrt(C l0 / (Pr Ra |B|)) (0.062 at N = 2,500): t = 300, after "
    "the first overturn (t ~ 209), costs about 4,800 steps there; the scene's t = 2000 would "
    "take hours at N = 10,000"
)


@dataclass(frozen=True)
class CompositionPlan:
    particles: tuple[int, ...]
    projection_grids: tuple[int, ...]
    fipy_grids: tuple[int, ...]
    reference_levels: tuple[int, int, int]
    end_time: float
    mps_end_time: float
    # Further particle counts for one MPS method only (method name -> counts).
    extra_particles: tuple[tuple[str, tuple[int, ...]], ...] = ()
    # The second-overturn runs: the stokes preset from the sharp and the smoothed interface
    # at these counts, to SECOND_OVERTURN_END_TIME; and from the smoothed one only at these.
    second_overturn_particles: tuple[int, ...] = ()
    second_overturn_smoothed_particles: tuple[int, ...] = ()

    def particles_of(self, method: str) -> tuple[int, ...]:
        extra = dict(self.extra_particles).get(method, ())
        return tuple(sorted(set(self.particles) | set(extra)))


# The default set runs the stokes preset at N = 10,000 as well: it is the one MPS method
# whose first maximum is near the reference (+12 % at 2,500), so whether it converges needs
# a third count (about 30 min on one core); the other two are off by twice at every count.
STOKES_EXTRA_PARTICLES = ((STOKES.name, (10000,)),)
# ASPECT's cookbook finds the second vrms maximum converging from a smoothed initial interface
# and not from a sharp one; the study measures that with a second reference and with MPS runs
# of this half-width.
SMOOTHING = 0.02

# Does the second vrms maximum converge from a smoothed initial interface and not from a sharp
# one (ASPECT's cookbook), for particles too? The stokes preset (the one MPS method near the
# reference's first maximum) from both interfaces, at two counts, past the reference's second
# maxima: t = 432-924 sharp and 874-913 smoothed on 64 / 128 / 256 cells per unit. The four
# runs cost about 40 min on one core (N = 2,500 to t = 1000: about 16 min each).
SECOND_OVERTURN_PARTICLES = (625, 2500)
# From the smoothed interface, the one the reference converges from, a third count: whether the
# later flow's mean vrms converges needs it (-14.7 % at 625, -3.9 % at 2,500). 96 min on one
# core (5765 s, 32,317 steps, 2026-12-17).
SECOND_OVERTURN_SMOOTHED_PARTICLES = (10000,)
SECOND_OVERTURN_END_TIME = 1000.0


def plan(quick: bool) -> CompositionPlan:
    if quick:
        return CompositionPlan(
            (625, 2500),
            # The projection solver at 128 too (about 10 s): with the stokes preset at
            # N = 10,000 in the set, the equal-time answer must see the grid that a user
            # would run for that accuracy, not stop at 64.
            (32, 64, 128),
            (32, 64),
            (64, 128, 256),
            2000.0,
            300.0,
            STOKES_EXTRA_PARTICLES,
            SECOND_OVERTURN_PARTICLES,
            SECOND_OVERTURN_SMOOTHED_PARTICLES,
        )
    return CompositionPlan(
        (625, 2500, 10000),
        (32, 64, 128),
        (32, 64, 128),
        (64, 128, 256),
        2000.0,
        MPS_END_TIME,
        second_overturn_particles=SECOND_OVERTURN_PARTICLES,
        second_overturn_smoothed_particles=SECOND_OVERTURN_SMOOTHED_PARTICLES,
    )


def study_scene(end_time: float, smoothing: float = 0.0) -> Scene:
    """`rayleigh_taylor` ending at `end_time`, with its snapshots up to there; its interface
    smoothed over the half-width `smoothing` if > 0."""
    overrides = [f"composition.0.region.smoothing={smoothing!r}"] if smoothing > 0.0 else []
    scene = load_scene(SCENE, overrides)
    outputs = tuple(t for t in SNAPSHOT_TIMES if t <= end_time)
    return scene.replace(end_time=float(end_time), output_times=outputs)


def mps_label(method: str, particles: int) -> str:
    return f"MPS {method} N={particles}"


def second_overturn_label(smoothing: float, particles: int) -> str:
    interface = "smoothed" if smoothing > 0.0 else "sharp"
    return f"MPS {STOKES.name} {interface} N={particles} to t={SECOND_OVERTURN_END_TIME:g}"


def grid_label(solver: str, n: int) -> str:
    return f"{solver} {n}"


def study_specs(p: CompositionPlan) -> dict[str, RunSpec]:
    """Every run of the study, by label."""
    specs: dict[str, RunSpec] = {}
    mps_scene = study_scene(p.mps_end_time)
    for method, changes in MPS_METHODS.items():
        for n in p.particles_of(method):
            label = mps_label(method, n)
            specs[label] = mps_spec(mps_scene, n, MPS_ARRANGEMENT, label, **changes)
    grid_scene = study_scene(p.end_time)
    for solver, grids in (("projection", p.projection_grids), ("fipy", p.fipy_grids)):
        for n in grids:
            label = grid_label(solver, n)
            specs[label] = RunSpec(solver, grid_scene, {"grid": n}, label=label)
    return specs


def second_overturn_specs(p: CompositionPlan) -> dict[str, RunSpec]:
    """The second-overturn runs (CompositionPlan.second_overturn_particles from both
    interfaces, second_overturn_smoothed_particles from the smoothed one), by label."""
    specs: dict[str, RunSpec] = {}
    for smoothing in (0.0, SMOOTHING):
        scene = study_scene(SECOND_OVERTURN_END_TIME, smoothing)
        extra = p.second_overturn_smoothed_particles if smoothing > 0.0 else ()
        for n in sorted(set(p.second_overturn_particles) | set(extra)):
            label = second_overturn_label(smoothing, n)
            specs[label] = mps_spec(scene, n, MPS_ARRANGEMENT, label, **STOKES.changes)
    return specs


# --------------------------------------------------------------------------- the reference


def converged_reference(study: StartedStudy, p: CompositionPlan, smoothing: float = 0.0) -> Path:
    """The grid-converged composition reference, made once per levels, end time, smoothing
    and content of the code that makes it, kept under the run store's root."""
    smooth = f"-smooth{smoothing:g}" if smoothing > 0.0 else ""
    path = (
        study.store.root
        / "converged"
        / f"{SCENE}-{'-'.join(map(str, p.reference_levels))}-t{p.end_time:g}{smooth}-"
        f"{code_hash(('reference.converged_composition',))}.nc"
    )
    return study.kept(
        path,
        lambda: make_converged_rayleigh_taylor(
            path,
            levels=p.reference_levels,
            end_time=p.end_time,
            smoothing=smoothing,
            progress=study.settings.progress,
        ),
    )


# --------------------------------------------------------------------------- series


def series_of(label: str) -> str:
    """The solver series a run belongs to: its label without the resolution."""
    return label.rsplit(" ", 1)[0] if not label.startswith("MPS") else label.split(" N=")[0]


def resolution_of(label: str) -> float:
    """Points per unit length: sqrt(N) for MPS, cells per unit for a grid."""
    if label.startswith("MPS"):
        return math.sqrt(int(label.split("N=")[1]))
    return float(label.rsplit(" ", 1)[1])


# --------------------------------------------------------------------------- figures


def figure_vrms(runs: dict[str, xr.Dataset], ref: xr.Dataset, out: Path, command: str) -> Path:
    """vrms(t) of every run and of the reference's finest level, the published first peak
    marked; the whole run and the first overturn."""
    fig, axes = new_figure(1, 2, figsize=(12, 4.4), constrained_layout=True)
    finest = ref["vrms_levels"].isel(level=-1)
    for ax, (t_lo, t_hi) in zip(axes, ((0.0, 2000.0), (0.0, 400.0))):
        ax.plot(ref["t_diag"].values, finest.values, "k-", lw=2.0, label="reference (finest)")
        for label, ds in sorted(runs.items()):
            style = "--" if label.startswith("MPS") else "-"
            ax.plot(ds["t_diag"].values, ds["vrms"].values, style, lw=1.0, label=label)
        ax.plot([PUBLISHED_FIRST_PEAK_TIME], [PUBLISHED_FIRST_PEAK], "r*", ms=12, label="published")
        ax.set_xlim(t_lo, t_hi)
        ax.set_xlabel("t (thermal-diffusion times)")
        ax.set_ylabel("vrms")
    axes[1].legend(fontsize=6, ncol=2)
    return save_figure(fig, out, "rayleigh_taylor: vrms(t) of every run.", command)


def figure_snapshots(
    panels: list[tuple[str, xr.Dataset]], times: list[float], Lx: float, out: Path, command: str
) -> Path:
    """C at the snapshot times: rows are runs, columns times (particles as dots)."""
    fig, axes = field_panels(len(panels), len(times), 2.1, 1.0)
    image = None
    for row, (title, ds) in enumerate(panels):
        for col, t in enumerate(times):
            ax = axes[row, col]
            k = snapshot_index(ds, t)
            if k is None:
                ax.set_axis_off()
                continue
            if is_particles(ds):
                fluid = ds["kind"].values == KIND_FLUID
                image = ax.scatter(
                    ds["x"].values[k, fluid],
                    ds["y"].values[k, fluid],
                    c=ds["C"].values[k, fluid],
                    s=0.8,
                    cmap="viridis",
                    vmin=0.0,
                    vmax=1.0,
                )
            else:
                image = grid_field_image(ax, ds, "C", k, "viridis")
            style_unit_panel(axes, row, col, f"{title}, t = {t:g}", size=7)
            ax.set_xlim(0.0, Lx)
    if image is not None:
        fig.colorbar(image, ax=axes, shrink=0.5, label="C (light fraction)")
    return save_figure(fig, out, "rayleigh_taylor: C at the snapshot times.", command, dpi=110)


def figure_pareto(rows: list[dict[str, Any]], measures: list[str], out: Path, command: str):
    """Each measure's error against wall time, one line per solver series."""
    fig, axes = new_figure(1, len(measures), figsize=(5.2 * len(measures), 4.2))
    axes = np.atleast_1d(axes)
    for ax, measure in zip(axes, measures):
        for series in sorted({r["series"] for r in rows}):
            pts = sorted(
                (r["wall_time"], r[measure], r["label"])
                for r in rows
                if r["series"] == series and math.isfinite(r.get(measure, math.nan))
            )
            if not pts:
                continue
            ax.loglog([q[0] for q in pts], [q[1] for q in pts], "o-", label=series)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(MEASURE_NAMES[measure])
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout(rect=(0, 0, 1, 0.9))
    return save_figure(fig, out, "rayleigh_taylor: error against wall time.", command)


MEASURE_NAMES = {
    "first_peak": "first vrms maximum, relative error",
    "first_peak_time": "time of the first maximum, relative error",
    "growth_rate": "early growth rate, relative error",
    "C_l1@100": "L1 difference of C at t = 100",
    "C_l1@300": "L1 difference of C at t = 300",
}
PARETO_MEASURES = ["first_peak", "C_l1@300"]


# --------------------------------------------------------------------------- the study


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start(STUDY_COMMAND, settings)
    command, out_dir = study.command, settings.out_dir
    p = plan(settings.quick)
    ref_path = converged_reference(study, p)
    late_specs = second_overturn_specs(p)
    paths = study.execute_specs(study_specs(p) | late_specs)
    runs, failed_paths = read_results({k: v for k, v in paths.items() if k not in late_specs})
    late_runs, late_failed = read_results({k: paths[k] for k in late_specs})
    failed_paths |= late_failed
    ref = load_converged_rayleigh_taylor(ref_path)
    smoothed = load_converged_rayleigh_taylor(converged_reference(study, p, SMOOTHING))
    scene = load_scene(SCENE)

    rows: list[dict[str, Any]] = []
    for label, ds in runs.items():
        measures = run_measures(ds, ref, scene)
        errors = run_errors(measures, ref)
        rows.append(
            {
                "label": label,
                "series": series_of(label),
                "resolution": resolution_of(label),
                "wall_time": run_wall_time(ds),
                **measures,
                **{f"error {k}": v for k, v in errors.items()},
                **({"light_count": particle_composition_check(ds)} if is_particles(ds) else {}),
            }
        )
    rows.sort(key=lambda r: (r["series"], r["resolution"]))
    pareto_rows = [
        {"label": r["label"], "series": r["series"], "wall_time": r["wall_time"]}
        | {m: r.get(f"error {m}", math.nan) for m in PARETO_MEASURES}
        for r in rows
    ]
    series_labels = {
        s: convergence_text([r for r in rows if r["series"] == s])
        for s in dict.fromkeys(r["series"] for r in rows)
    }
    snapshot_times = [t for t in (100.0, 200.0, 300.0) if t <= p.mps_end_time]
    panels = [(f"reference {p.reference_levels[-1]}", ref)] + [
        (label, runs[label]) for label in _largest_of_each_series(runs)
    ]
    figures = [
        figure_vrms(runs, ref, out_dir / "fig_composition_vrms.png", command),
        figure_snapshots(
            panels, snapshot_times, scene.Lx, out_dir / "fig_composition_snapshots.png", command
        ),
        figure_pareto(
            pareto_rows, PARETO_MEASURES, out_dir / "fig_composition_pareto.png", command
        ),
    ]
    late_rows, late_agreement = _after_overturn_rows(runs, late_runs, late_specs, ref, smoothed)
    figures.append(
        after_overturn.figure(
            {"sharp": ref, "smoothed": smoothed},
            {label: (_interface_of(late_specs[label]), ds) for label, ds in late_runs.items()},
            out_dir / "fig_composition_after_overturn.png",
            command,
        )
    )
    table_rows = [{k: v for k, v in r.items() if k != "light_count"} for r in rows]
    tables = [
        write_csv(out_dir / "composition_runs.csv", table_rows),
        write_csv(out_dir / "composition_reference.csv", reference_rows(ref)),
        write_csv(out_dir / "composition_reference_smoothed.csv", reference_rows(smoothed)),
        write_csv(out_dir / "composition_after_overturn.csv", late_rows),
    ]
    numbers: dict[str, Any] = {
        "plan": p,
        "rows": rows,
        "series_labels": series_labels,
        "reference": reference_summary(ref),
        "smoothed_reference": reference_summary(smoothed),
        "failed": {label: str(path) for label, path in failed_paths.items()},
        "answer": equal_time_answer(pareto_rows),
        "after_overturn": late_rows,
        "after_overturn_agreement": late_agreement,
        "after_overturn_answer": after_overturn.answer(late_rows, late_agreement),
    }
    markdown = _markdown(numbers, command, study)
    return StudyResult("composition", markdown, figures, tables, numbers)


def _interface_of(spec: RunSpec) -> str:
    """ "sharp" or "smoothed": the interface a second-overturn run starts from (its scene)."""
    return "smoothed" if spec.scene_object().composition[0].smoothing > 0.0 else "sharp"


def _after_overturn_rows(
    runs: dict[str, xr.Dataset],
    late_runs: dict[str, xr.Dataset],
    late_specs: dict[str, RunSpec],
    ref: xr.Dataset,
    smoothed: xr.Dataset,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, str]]]:
    """The rows of the after-the-first-overturn section (composition_after_overturn): the
    reference's levels from both interfaces, the FiPy runs (sharp, to the scene's end) and the
    second-overturn MPS runs (count and interface from their specs); and each series'
    agreement between its two finest."""
    rows = after_overturn.reference_rows(ref, "sharp")
    rows += after_overturn.reference_rows(smoothed, "smoothed")
    for label, ds in sorted(runs.items(), key=lambda kv: resolution_of(kv[0])):
        if label.startswith("fipy"):
            rows.append(after_overturn.run_row(label, "fipy", resolution_of(label), "sharp", ds))
    counts = {label: int(late_specs[label].options["particles"]) for label in late_runs}
    for label in sorted(late_runs, key=counts.__getitem__):
        spec = late_specs[label]
        rows.append(
            after_overturn.run_row(
                label,
                f"MPS {STOKES.name}",
                math.sqrt(counts[label]),
                _interface_of(spec),
                late_runs[label],
            )
        )
    rows = after_overturn.with_reference_differences(rows)
    return rows, after_overturn.series_agreement(rows)


def error_trend(values: list[float], spec: str) -> str:
    """How a series' error moves between its two finest runs."""
    finite = [v for v in values if math.isfinite(v)]
    if len(finite) < 2:
        return "one resolution only"
    a, b = finite[-2], finite[-1]
    verdict = "falls" if b < a else "does not fall"
    return f"{format(a, spec)} -> {format(b, spec)} ({verdict})"


def convergence_text(series_rows: list[dict[str, Any]]) -> str:
    """One line per solver series: agreement of the first maximum between its two finest
    runs (composition_numbers.first_peak_agreement), and its errors' trend."""
    first = first_peak_agreement(series_rows, series_rows[0]["series"])
    peak_errors = [r.get("error first_peak", math.nan) for r in series_rows]
    c_errors = [r.get("C_l1@300", math.nan) for r in series_rows]
    return (
        f"first maximum {first}; its error {error_trend(peak_errors, '.1%')}; "
        f"C L1 at t = 300 {error_trend(c_errors, '.2e')}"
    )


# The reference's scalars the page shows (every one is in composition_reference.csv): the
# vrms series' scalars, and per snapshot measure the times that show its trend. The light
# volume is the same at every time (conservative advection): shown once.
PAGE_TIMES = (100.0, 300.0, 1000.0, 2000.0)


def _shown_on_page(name: str) -> bool:
    """Whether the reference's scalar `name` (reference.converged_composition's names: a
    snapshot measure ends in _t<time>) is on the page."""
    match = re.fullmatch(r"(.+)_t([0-9.]+)", name)
    if match is None:
        return True
    measure, time = match.group(1), float(match.group(2))
    if measure == "light_volume":
        return time == PAGE_TIMES[0]
    return time in PAGE_TIMES


def _largest_of_each_series(runs: dict[str, xr.Dataset]) -> list[str]:
    """The finest run of each solver series, for the snapshot figure."""
    best: dict[str, str] = {}
    for label in runs:
        s = series_of(label)
        if s not in best or resolution_of(label) > resolution_of(best[s]):
            best[s] = label
    return [best[s] for s in sorted(best)]


def equal_time_answer(pareto_rows: list[dict[str, Any]]) -> dict[str, str]:
    """Per Pareto measure, one line: the most accurate MPS run against the most accurate grid
    run that took no longer, and the coarsest grid run at least as accurate as any MPS run."""
    answers: dict[str, str] = {}
    for measure in PARETO_MEASURES:
        scored = [r for r in pareto_rows if math.isfinite(r.get(measure, math.nan))]
        mps = [r for r in scored if r["label"].startswith("MPS")]
        grids = [r for r in scored if not r["label"].startswith("MPS")]
        if not mps or not grids:
            answers[measure] = "not enough runs to compare"
            continue
        best_mps = min(mps, key=lambda r: r[measure])
        no_slower = [r for r in grids if r["wall_time"] <= best_mps["wall_time"]]
        text = (
            f"best MPS run {best_mps['label']}: {best_mps[measure]:.2e} in "
            f"{best_mps['wall_time']:.0f} s"
        )
        if no_slower:
            g = min(no_slower, key=lambda r: r[measure])
            ratio = best_mps[measure] / g[measure] if g[measure] > 0 else math.inf
            closer = "grid" if ratio > 1.0 else "MPS"
            text += (
                f"; the most accurate grid run no slower, {g['label']}: {g[measure]:.2e} in "
                f"{g['wall_time']:.1f} s ({closer} closer by {max(ratio, 1 / ratio):.1f}x)"
            )
        as_good = [r for r in grids if r[measure] <= best_mps[measure]]
        if as_good:
            cheapest = min(as_good, key=lambda r: r["wall_time"])
            text += (
                f"; the cheapest grid run at least as accurate: {cheapest['label']} "
                f"({cheapest['wall_time']:.1f} s)"
            )
        else:
            text += "; no grid run is as accurate"
        answers[measure] = text
    return answers


# --------------------------------------------------------------------------- text


def _cell(value: Any, spec: str = ".3g") -> str:
    return format_number(value, spec)


def _markdown(n: dict[str, Any], command: str, study: StartedStudy) -> str:
    p: CompositionPlan = n["plan"]
    rows = n["rows"]
    ref = n["reference"]
    lines = [
        "## Composition: the Rayleigh-Taylor benchmark (van Keken et al. 1997, case 1a)",
        "",
        "A light layer (C = 1) below y = 0.2 + 0.02 cos(pi x / 0.9142) in a 0.9142 x 1 box, "
        "isoviscous, |Ra B| = 1, Pr = 1 (infinite-Prandtl to 0.1 %: the scene's description "
        "gives the measurement). Every run is scored from its run file against the "
        f"grid-converged composition reference (projection on {format_counts(p.reference_levels)} "
        "cells per unit length). Published, as a cross-check only: first vrms maximum "
        f"{PUBLISHED_FIRST_PEAK} at t = {PUBLISHED_FIRST_PEAK_TIME}, growth rate "
        f"{PUBLISHED_GROWTH_RATE}.",
        "",
        f"MPS runs from the hexagonal lattice ({MPS_ARRANGEMENT}: a square lattice of whole rows "
        "and columns cannot fill the 0.9142 x 1 box) with the seed's method, with the "
        f"best preset ({BEST.changes_text}) and with the Stokes-limit preset "
        f"({STOKES.changes_text}: the best preset's non-incremental splitting leaves its "
        "no-slip walls slipping by dt |grad p|, O(1) at this scene's dt Pr / l0^2 of 42-119; "
        f"mps.presets), to t = {p.mps_end_time:g} ({MPS_END_TIME_REASON}"
        f"). The grids run to t = {p.end_time:g}.",
        "",
        "### The reference",
        "",
        "| scalar | " + " | ".join(f"level {lv}" for lv in ref["levels"]) + " | observed order "
        "| Richardson | status |",
        "|---|" + "---|" * (len(ref["levels"]) + 3),
    ]
    for name, s in ref["scalars"].items():
        if not _shown_on_page(name):
            continue
        lines.append(
            f"| {name} | "
            + " | ".join(_cell(v, ".5g") for v in s["values"])
            + f" | {_cell(s['order'], '.2f')} | {_cell(s['richardson'], '.5g')} | {s['status']} |"
        )
    smooth = n["smoothed_reference"]["scalars"]
    lines += [
        "",
        f"The second maximum, sharp against smoothed initial interface (half-width {SMOOTHING:g}"
        "; ASPECT's cookbook finds it converging only from the smoothed one):",
        "",
        "| scalar | interface | "
        + " | ".join(f"level {lv}" for lv in ref["levels"])
        + " | observed order | status |",
        "|---|---|" + "---|" * (len(ref["levels"]) + 2),
    ]
    for name in ("second_max_vrms", "second_max_time"):
        for kind, scalars in (("sharp", ref["scalars"]), ("smoothed", smooth)):
            sc = scalars[name]
            lines.append(
                f"| {name} | {kind} | "
                + " | ".join(_cell(v, ".5g") for v in sc["values"])
                + f" | {_cell(sc['order'], '.2f')} | {sc['status']} |"
            )
    lines += [""] + after_overturn.markdown(n["after_overturn"], n["after_overturn_agreement"])
    lines += [
        "",
        "### Every run",
        "",
        "Errors of the first maximum and the growth rate are relative, against the reference "
        "value (Richardson estimate where the levels converge, else the finest level). C L1 "
        "is the L1 difference (area) of C from the reference's finest level on its points; "
        "its floor is the same run's L1 difference from the exact initial C at t = 0 (the cost "
        "of its way onto the points). Light volume drift and mixed area (0.05 < C < 0.95) are "
        "on the run's own cells or particles.",
        "",
        "| run | wall time (s) | first max (t, vrms) | error | growth rate | error | "
        "C L1 t=100 | C L1 t=300 | C floor | light volume drift t=300 | mixed area t=300 | "
        "interface length t=300 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {_cell(r['wall_time'], '.1f')} | "
            f"{_cell(r['first_peak_time'], '.1f')}, {_cell(r['first_peak'], '.4g')} | "
            f"{_cell(r.get('error first_peak'), '.1%')} | {_cell(r['growth_rate'], '.4g')} | "
            f"{_cell(r.get('error growth_rate'), '.1%')} | {_cell(r.get('C_l1@100'), '.2e')} | "
            f"{_cell(r.get('C_l1@300'), '.2e')} | {_cell(r['C_floor'], '.2e')} | "
            f"{_cell(r.get('light_volume_drift@300'), '.1e')} | "
            f"{_cell(r.get('mixed_area@300'), '.2e')} | "
            f"{_cell(r.get('interface_length@300'), '.3f')} |"
        )
    lines += [
        "",
        "Does each solver converge? Its two finest runs: whether they agree on the first "
        "maximum, and whether their errors against the reference fall:",
        "",
    ]
    lines += [f"- {s}: {label}" for s, label in n["series_labels"].items()]
    checks = [r for r in rows if "light_count" in r]
    if checks:
        lines += ["", "MPS carries C unchanged:", ""]
        for r in checks:
            c = r["light_count"]
            lines.append(
                f"- {r['label']}: light particles {c['heavy_count_first']} at t = 0, between "
                f"{c['heavy_count_min']} and {c['heavy_count_max']} at every snapshot; C values "
                f"{c['C_values']}."
            )
    lines += ["", "### At equal run time", ""]
    lines += [f"- {MEASURE_NAMES[m]}: {text}." for m, text in n["answer"].items()]
    lines += figures_and_tables(
        {
            "vrms of every run": "fig_composition_vrms.png",
            "C snapshots": "fig_composition_snapshots.png",
            "error against wall time": "fig_composition_pareto.png",
            "after the first overturn": "fig_composition_after_overturn.png",
        },
        [
            "composition_runs.csv",
            "composition_reference.csv",
            "composition_reference_smoothed.csv",
            "composition_after_overturn.csv",
        ],
        command,
    )
    lines += failed_runs_block(n["failed"])
    # The study's runs: the main set and the second-overturn MPS runs (the other rows of the
    # after-the-first-overturn section are the reference's levels and the main set's FiPy runs).
    late_mps = [r for r in n["after_overturn"] if r["label"].startswith("MPS")]
    seconds = [r["wall_time"] for r in rows + late_mps if math.isfinite(r["wall_time"])]
    lines.append(study.timing_note(sum(seconds)))
    return "\n".join(lines)


# --------------------------------------------------------------------------- the reference's rows


def reference_rows(ref: xr.Dataset) -> list[dict[str, Any]]:
    """One row per scalar of the reference: its value at each level, order, Richardson, status."""
    levels = [int(n) for n in ref["level"].values]
    rows = []
    for k, name in enumerate(ref["scalar"].values):
        row: dict[str, Any] = {"scalar": str(name)}
        row |= {f"level {n}": float(v) for n, v in zip(levels, ref["scalar_levels"].values[k])}
        row["observed_order"] = float(ref["scalar_observed_order"].values[k])
        row["richardson"] = float(ref["scalar_richardson"].values[k])
        row["error_estimate"] = float(ref["scalar_error_estimate"].values[k])
        row["status"] = str(ref["scalar_status"].values[k])
        rows.append(row)
    return rows


def reference_summary(ref: xr.Dataset) -> dict[str, Any]:
    """The reference's levels and scalars as the page and the verdict show them."""
    levels = [int(n) for n in ref["level"].values]
    scalars = {
        r["scalar"]: {
            "values": [r[f"level {n}"] for n in levels],
            "order": r["observed_order"],
            "richardson": r["richardson"],
            "status": r["status"],
        }
        for r in reference_rows(ref)
    }
    first, what = reference_value(ref, "first_peak")
    first_time, _ = reference_value(ref, "first_peak_time")
    return {
        "levels": levels,
        "scalars": scalars,
        "first_peak": first,
        "first_peak_time": first_time,
        "first_peak_is": what,
        "wall_times": [float(w) for w in ref["wall_time"].values],
    }
