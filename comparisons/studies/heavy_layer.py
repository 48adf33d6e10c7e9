"""The heavy-layer study: seed problem 3.2 (Fig. 3) answered in numbers.

Benard convection against convection with a heavy, non-diffusing layer
(`heavy_layer`), with MPS from the seed's arrangement (a) (the relaxed Benard
arrangement, `mps.relaxed`) and with the FiPy reference side by side:

- kinetic energy over time, with its maxima found by one stated rule
  (`scipy.signal.find_peaks` with a prominence threshold, PEAK_PROMINENCE);
- the heavy fluid's mean height and the fraction of it above its initial
  height over time (MPS: C of the fluid particles; FiPy: the C field);
- how far FiPy's composition field spreads (area with 0.05 < C < 0.95, max C),
  against MPS, whose C can only be 0 or 1;
- snapshots of T and C;
- benard at steady state: Nu and vrms from MPS (the seed's method and the
  best preset) against every reference that supports free-slip walls
  (projection, fipy, pypde), with the differences from their mean.

Each quantity is measured by `comparisons.studies.heavy_layer_numbers`; every number comes
from stored run files.
"""

from __future__ import annotations

import math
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
from comparisons.studies.common import (
    ARRANGEMENT_NAMES,
    StudyResult,
    StudySettings,
    format_counts,
    format_number,
    format_order,
    format_percent,
    mps_spec,
    read_results,
    study_scene,
    study_start,
    tables_line,
    write_csv,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.heavy_layer_numbers import (
    BENARD_REFERENCES,
    CHAOTIC_WINDOW,
    EARLY_TIMES,
    HEAVY_HEIGHT,
    MEAN_MOTION_MEASURES,
    PEAK_PROMINENCE,
    STEADY_WINDOW,
    converged_measures,
    fipy_spread,
    heavy_series,
    kinetic_energy_maxima,
    kinetic_energy_series,
    particle_composition_check,
    steady_differences,
    steady_values,
    wall_time,
)
from comparisons.studies.measures import AGREEMENT, agreement_label, fit_order
from comparisons.studies.method_variants import BEST
from mps.io import KIND_FLUID, read_run
from mps.relaxed import relaxed_available, relaxed_path

ARRANGEMENT = "relaxed"  # the seed's arrangement (a), for every MPS run of the study
# Beside the seed's method, the heavy layer with the best preset (mps.presets, `--method
# best`): the corrected gradient with Fickian shifting and the horizontal-anomaly buoyancy.
VARIANT_OPTIONS = BEST.changes
VARIANT_NAME = "the best preset"
VARIANT_SOLVER = "mps best"  # its name in the steady table
VARIANT_LABEL = f"{VARIANT_SOLVER} heavy_layer"
# The same variant's benard run: its steady Nu and vrms beside the seed's method's.
VARIANT_BENARD_LABEL = f"{VARIANT_SOLVER} benard"
# The best preset's heavy layer also from the jittered lattice, at the heavy layer's counts:
# how much of its answer is the start, not the method (ARRANGEMENT_CHECK_REASON).
ARRANGEMENT_CHECK = "jitter"
VARIANT_CHECK_SOLVER = f"{VARIANT_SOLVER} {ARRANGEMENT_CHECK}"
ARRANGEMENT_CHECK_REASON = (
    "from arrangement (a) at N = 10,000 the best preset's first maximum came at t = 0.235 "
    "where FiPy's is at 0.118 (2026-12-18): that start seeds a two-roll flow (v on "
    "cos(2 pi x) sin(pi y) 7.1e-2 at t = 0.02, against 1.2e-3 from the lattice) that "
    "grows by about 3.5x per 0.02 and holds back the one-roll mode, which from the lattice "
    "or the jittered lattice grows as FiPy's does (kinetic energy 0.10 -> 5.5 from t = 0.06 "
    "to 0.08 from the lattice, FiPy at 64 x 64 0.070 -> 3.7)"
)
# End time of both scenes in this study (the seed gives none); chosen from the runs, see
# END_TIME_REASON, which the report prints.
END_TIME = 0.6
END_TIME_REASON = (
    "FiPy at 64 x 64 (2026-12-14) has its first kinetic-energy maximum at t = 0.12 and its "
    "later sudden maxima between t = 0.30 and 0.55, by when the heavy fluid is lifted and "
    "stirred through the roll; after that the maxima decay. t = 0.6 shows them all and keeps "
    "each 2,500-particle MPS run near 15 minutes on this machine"
)


@dataclass(frozen=True)
class HeavyPlan:
    particles: int
    grid: int  # the grid of the figures and of the steady table's differences
    end_time: float
    output_step: float
    # Every grid FiPy runs the heavy layer on, and the Benard references run on: each
    # finding is shown at two or more resolutions, and labelled where they disagree.
    ladder: tuple[int, ...] = ()
    # The particle counts both MPS methods run Benard at, from arrangement (a) (shipped at
    # these counts, mps.relaxed), for the steady values at two resolutions and more: the
    # fluid's mean velocity (issue 18 must 6) is read at three, for its order in l0.
    benard_counts: tuple[int, ...] = ()
    # ... and the heavy layer, for its converged measures at two resolutions.
    heavy_counts: tuple[int, ...] = ()
    # The counts the best preset's heavy layer also runs at from ARRANGEMENT_CHECK.
    check_counts: tuple[int, ...] = ()


def plan(quick: bool) -> HeavyPlan:
    counts = {
        "benard_counts": (625, 2500, 10000),
        "heavy_counts": (2500, 10000),
        "check_counts": (2500, 10000),
    }
    if quick:
        return HeavyPlan(2500, 64, END_TIME, 0.02, ladder=(64, 128), **counts)
    return HeavyPlan(2500, 128, END_TIME, 0.02, ladder=(64, 128, 256), **counts)


def ladder_label(solver: str, scene: str, n: int, p: HeavyPlan) -> str:
    """The label of a grid run on level n: the plan's own grid keeps the plain label."""
    return f"{solver} {scene}" if n == p.grid else f"{solver} {scene} {n}"


def particle_ladder_label(solver: str, n: int, p: HeavyPlan, scene: str = "benard") -> str:
    """The label of an MPS run of `scene` at n particles: the plan's own count keeps the
    plain label."""
    return f"{solver} {scene}" if n == p.particles else f"{solver} {scene} N={n}"


def check_label(n: int) -> str:
    """The label of the best preset's heavy-layer run at n particles from ARRANGEMENT_CHECK."""
    return f"{VARIANT_CHECK_SOLVER} heavy_layer N={n}"


# The Benard references are the costliest runs of the ladder (py-pde at 128 x 128: 264 s);
# their steady values are compared at the two coarsest levels.
BENARD_LADDER_LEVELS = 2
BENARD_LADDER_MEASURES = ("nusselt_bottom", "nusselt_volume", "vrms")


def study_specs(p: HeavyPlan) -> dict[str, RunSpec]:
    """Every run of the study, by label: MPS and FiPy for both scenes; the other
    free-slip references for benard."""
    scenes = {
        name: study_scene(p.output_step, name, p.end_time) for name in ("benard", "heavy_layer")
    }
    specs: dict[str, RunSpec] = {}
    for name, scene in scenes.items():
        specs[f"mps {name}"] = mps_spec(scene, p.particles, ARRANGEMENT, f"mps {name}")
        specs[f"fipy {name}"] = RunSpec("fipy", scene, {"grid": p.grid}, label=f"fipy {name}")
    for name, label in (("heavy_layer", VARIANT_LABEL), ("benard", VARIANT_BENARD_LABEL)):
        specs[label] = mps_spec(scenes[name], p.particles, ARRANGEMENT, label, **VARIANT_OPTIONS)
    for solver in BENARD_REFERENCES:
        if solver != "fipy":
            specs[f"{solver} benard"] = RunSpec(
                solver, scenes["benard"], {"grid": p.grid}, label=f"{solver} benard"
            )
    # Both MPS methods at the plan's other particle counts (its own count is above).
    methods = (("mps", {}), (VARIANT_SOLVER, VARIANT_OPTIONS))
    for name, counts in (("benard", p.benard_counts), ("heavy_layer", p.heavy_counts)):
        for n in counts:
            if n == p.particles:
                continue
            for solver, options in methods:
                label = particle_ladder_label(solver, n, p, name)
                specs[label] = mps_spec(scenes[name], n, ARRANGEMENT, label, **options)
    for n in p.check_counts:
        label = check_label(n)
        specs[label] = mps_spec(
            scenes["heavy_layer"], n, ARRANGEMENT_CHECK, label, **VARIANT_OPTIONS
        )
    for n in p.ladder:
        if n == p.grid:
            continue
        label = ladder_label("fipy", "heavy_layer", n, p)
        specs[label] = RunSpec("fipy", scenes["heavy_layer"], {"grid": n}, label=label)
        if n in p.ladder[:BENARD_LADDER_LEVELS]:
            for solver in BENARD_REFERENCES:
                label = ladder_label(solver, "benard", n, p)
                specs[label] = RunSpec(solver, scenes["benard"], {"grid": n}, label=label)
    return specs


# --------------------------------------------------------------------------- figures


def figure_kinetic_energy(
    series: dict[str, tuple[np.ndarray, np.ndarray]],
    maxima: dict[str, list],
    out: Path,
    command: str,
) -> Path:
    """Seed Fig. 3: kinetic energy over time, Benard against heavy layer, MPS | FiPy."""
    fig, axes = new_figure(1, 2, figsize=(11, 4.2), sharey=True, constrained_layout=True)
    for ax, solver in zip(axes, ("mps", "fipy")):
        curves = [(f"{solver} benard", "--"), (f"{solver} heavy_layer", "-")]
        if solver == "mps":
            curves += [(VARIANT_BENARD_LABEL, "--"), (VARIANT_LABEL, "-")]
        for label, style in curves:
            if label not in series:
                continue
            ax.plot(*series[label], style, lw=1.2, label=label)
            if maxima.get(label):
                tm, km, _ = zip(*maxima[label])
                ax.plot(tm, km, "v", ms=6, label=f"maxima of {label}")
        ax.set_xlabel("t (nondimensional)")
        ax.set_title("MPS, arrangement (a)" if solver == "mps" else "FiPy finite volume")
        ax.legend(fontsize=7)
    axes[0].set_ylabel("kinetic energy (nondimensional)")
    return save_figure(fig, out, "Fig. 3: kinetic energy, Benard vs heavy layer.", command)


def figure_heavy(series: dict[str, dict], fipy: xr.Dataset | None, out: Path, command: str) -> Path:
    n = 3 if fipy is not None else 2
    fig, axes = new_figure(1, n, figsize=(4.2 * n, 3.8), constrained_layout=True)
    for label, s in series.items():
        axes[0].plot(s["time"], s["mean_height"], marker="o", ms=2, label=label)
        axes[1].plot(s["time"], s["fraction_above"], marker="o", ms=2, label=label)
    axes[0].set_ylabel("heavy fluid mean height (nondimensional)")
    axes[1].set_ylabel(f"heavy fraction above y = {HEAVY_HEIGHT:g}")
    if fipy is not None:
        ax = axes[2]
        ax.plot(fipy["t_diag"].values, fipy["composition_spread_area"].values, label="area")
        ax.set_ylabel("area with 0.05 < C < 0.95 (nondimensional)")
        twin = ax.twinx()
        twin.plot(fipy["t_diag"].values, fipy["composition_max"].values, "r--", label="max C")
        twin.set_ylabel("max C (FiPy)")
        ax.set_title("FiPy: composition spread", fontsize=9)
    for ax in axes:
        ax.set_xlabel("t (nondimensional)")
    axes[0].legend(fontsize=7)
    return save_figure(fig, out, "Heavy fluid over time.", command)


def figure_snapshots(
    mps: xr.Dataset | None, fipy: xr.Dataset | None, times: list[float], out: Path, command: str
) -> Path:
    """T and C of the heavy layer: rows are times; MPS particles and FiPy grid side by side."""
    columns = []
    if mps is not None:
        columns += [("MPS T", mps, "T"), ("MPS C", mps, "C")]
    if fipy is not None:
        columns += [("FiPy T", fipy, "T"), ("FiPy C", fipy, "C")]
    fig, axes = field_panels(len(times), len(columns), 2.4, 1.2)
    images = {}
    for row, t in enumerate(times):
        for col, (title, ds, name) in enumerate(columns):
            ax = axes[row, col]
            k = int(np.argmin(np.abs(ds["time"].values - t)))  # nearest snapshot
            cmap = "inferno" if name == "T" else "viridis"
            if ds.attrs.get("layout") == "particles":
                fluid = ds["kind"].values == KIND_FLUID
                images[name] = ax.scatter(
                    ds["x"].values[k, fluid],
                    ds["y"].values[k, fluid],
                    c=ds[name].values[k, fluid],
                    s=1.5,
                    cmap=cmap,
                    vmin=0.0,
                    vmax=1.0,
                )
            else:
                images[name] = grid_field_image(ax, ds, name, k, cmap)
            style_unit_panel(axes, row, col, f"{title}, t = {ds['time'].values[k]:.3g}", size=8)
    for name, label in (("T", "T (nondimensional)"), ("C", "C (heavy fraction)")):
        if name in images:
            fig.colorbar(images[name], ax=axes, shrink=0.5, label=label)
    return save_figure(fig, out, "heavy_layer snapshots of T and C.", command, dpi=110)


# --------------------------------------------------------------------------- the study


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start("mpsbench study heavy_layer", settings)
    command, out_dir = study.command, settings.out_dir
    p = plan(settings.quick)
    runs, failed_paths = read_results(study.execute_specs(study_specs(p)))
    failed = {label: str(path) for label, path in failed_paths.items()}

    series = {
        label: kinetic_energy_series(ds)
        for label, ds in runs.items()
        if label.startswith(("mps", "fipy"))
    }
    maxima = {label: kinetic_energy_maxima(*s) for label, s in series.items()}
    figures = [figure_kinetic_energy(series, maxima, out_dir / "fig3_kinetic_energy.png", command)]
    heavy = {
        label: heavy_series(runs[label])
        for label in ("mps heavy_layer", VARIANT_LABEL, "fipy heavy_layer")
        if label in runs
    }
    fipy_heavy = runs.get("fipy heavy_layer")
    mps_heavy = runs.get("mps heavy_layer")
    if heavy:
        figures.append(figure_heavy(heavy, fipy_heavy, out_dir / "fig_heavy_fluid.png", command))
    snapshot_times = _snapshot_times(maxima.get("mps heavy_layer", []), p.end_time)
    if mps_heavy is not None or fipy_heavy is not None:
        figures.append(
            figure_snapshots(
                mps_heavy, fipy_heavy, snapshot_times, out_dir / "fig_heavy_snapshots.png", command
            )
        )

    maxima_rows = [
        {"run": label, "index": i + 1, "time": t, "kinetic_energy": v, "prominence": pr}
        for label, found in maxima.items()
        for i, (t, v, pr) in enumerate(found)
    ]
    steady_rows = []
    for solver in ("mps", VARIANT_SOLVER) + BENARD_REFERENCES:
        ds = runs.get(f"{solver} benard")
        if ds is not None:
            steady_rows.append({"solver": solver, **steady_values(ds), "wall_time": wall_time(ds)})
    heavy_rows = [
        {"run": label, "time": float(t), "mean_height": float(h), "fraction_above": float(f)}
        for label, s in heavy.items()
        for t, h, f in zip(s["time"], s["mean_height"], s["fraction_above"])
    ]
    tables = [
        write_csv(out_dir / "heavy_layer_maxima.csv", maxima_rows),
        write_csv(out_dir / "benard_steady.csv", steady_rows),
        write_csv(out_dir / "heavy_layer_heavy_fluid.csv", heavy_rows),
    ]

    numbers: dict[str, Any] = {
        "plan": p,
        "maxima": maxima,
        "steady": steady_rows,
        "failed": failed,
        "wall_times": {label: wall_time(ds) for label, ds in runs.items()},
        "composition_check": particle_composition_check(mps_heavy) if mps_heavy else None,
        "variant_composition_check": (
            particle_composition_check(runs[VARIANT_LABEL]) if VARIANT_LABEL in runs else None
        ),
        "fipy_spread": fipy_spread(fipy_heavy) if fipy_heavy is not None else None,
        "heavy_final": {
            label: {
                "mean_height": float(s["mean_height"][-1]),
                "fraction_above": float(s["fraction_above"][-1]),
                "fraction_above_max": float(np.nanmax(s["fraction_above"])),
            }
            for label, s in heavy.items()
        },
    }
    numbers["arrangement_note"] = _arrangement_note()
    numbers["converged"] = ladder_numbers(runs, p)
    tables.append(write_csv(out_dir / "heavy_layer_converged.csv", numbers["converged"]["rows"]))
    tables.append(
        write_csv(out_dir / "benard_steady_ladder.csv", numbers["converged"]["benard_rows"])
    )
    markdown = _markdown(numbers, command)
    return StudyResult("heavy_layer", markdown, figures, tables, numbers)


CONVERGED_MEASURES = (
    "first_max_time",
    "first_max_kinetic_energy",
    *(f"{name}@{t:g}" for t in EARLY_TIMES for name in ("fraction_above", "mean_height")),
    "kinetic_energy_mean",
    "kinetic_energy_std",
    "fraction_above_mean",
    "fraction_above_std",
)


def _count_label(counts: list[float]) -> str:
    if len(counts) < 2:
        return "one resolution only"
    if counts[-1] == counts[-2]:
        return f"same count at the two finest ({counts[-1]:.0f})"
    return "not converged (" + " / ".join(f"{c:.0f}" for c in counts) + " by level)"


def ladder_numbers(runs: dict[str, xr.Dataset], p: HeavyPlan) -> dict[str, Any]:
    """The converged measures of FiPy's heavy layer on every level of the ladder and of the
    MPS runs (one count), each labelled by whether FiPy's two finest levels agree
    (comparisons.studies.measures.agreement_label); the Benard references' steady Nu and
    vrms on the ladder's first levels, labelled the same way."""
    fipy = [
        (n, runs[label])
        for n in p.ladder
        if (label := ladder_label("fipy", "heavy_layer", n, p)) in runs
    ]
    rows = [
        {"run": f"fipy {n} x {n}", **converged_measures(ds), "wall_time": wall_time(ds)}
        for n, ds in fipy
    ]
    fipy_rows = list(rows)
    mps_labels: dict[str, dict[str, str]] = {}
    methods = (
        ("mps", p.heavy_counts, lambda n: particle_ladder_label("mps", n, p, "heavy_layer")),
        (
            VARIANT_SOLVER,
            p.heavy_counts,
            lambda n: particle_ladder_label(VARIANT_SOLVER, n, p, "heavy_layer"),
        ),
        (VARIANT_CHECK_SOLVER, p.check_counts, check_label),
    )
    for solver, counts, label_of in methods:
        method_rows = []
        for n in counts:
            label = label_of(n)
            if label in runs:
                method_rows.append(
                    {
                        "run": f"{solver} heavy_layer N={n}",
                        **converged_measures(runs[label]),
                        "wall_time": wall_time(runs[label]),
                    }
                )
        rows += method_rows
        mps_labels[solver] = {
            m: agreement_label([r[m] for r in method_rows]) for m in CONVERGED_MEASURES
        }
        mps_labels[solver]["maxima_after_first"] = _count_label(
            [r["maxima_after_first"] for r in method_rows]
        )
    labels = {m: agreement_label([r[m] for r in fipy_rows]) for m in CONVERGED_MEASURES}
    labels["maxima_after_first"] = _count_label([r["maxima_after_first"] for r in fipy_rows])
    benard_rows, benard_labels = [], {}
    ladders = {
        solver: [(f"N = {n}", particle_ladder_label(solver, n, p)) for n in p.benard_counts]
        for solver in ("mps", VARIANT_SOLVER)
    }
    for solver in BENARD_REFERENCES:
        ladders[solver] = [
            (f"{n} x {n}", ladder_label(solver, "benard", n, p))
            for n in p.ladder[:BENARD_LADDER_LEVELS]
        ]
    steady = {
        label: steady_values(runs[label])
        for ladder in ladders.values()
        for _, label in ladder
        if label in runs
    }
    for solver, ladder in ladders.items():
        values = [
            (resolution, steady[label], wall_time(runs[label]))
            for resolution, label in ladder
            if label in steady
        ]
        for resolution, v, w in values:
            benard_rows.append(
                {"solver": solver, "resolution": resolution}
                | {name: v[name] for name in BENARD_LADDER_MEASURES + MEAN_MOTION_MEASURES}
                | {"wall_time": w}
            )
        benard_labels[solver] = {
            name: agreement_label([v[name] for _, v, _ in values])
            for name in BENARD_LADDER_MEASURES
        }
    return {
        "rows": rows,
        "labels": labels,
        "mps_labels": mps_labels,
        "benard_rows": benard_rows,
        "benard_labels": benard_labels,
        "mean_motion": {
            solver: mean_motion_ladder(
                [
                    (n, steady[label])
                    for n in p.benard_counts
                    if (label := particle_ladder_label(solver, n, p)) in steady
                ]
            )
            for solver in ("mps", VARIANT_SOLVER)
        },
    }


# Issue 18 must 6: the fluid's mean velocity below this fraction of vrms at every sample.
MEAN_MOTION_TARGET = 0.005
# Where the mean velocity comes from, measured on restarts of these runs' last states
# (2026-12-18); the report prints it under the measured lines.
MEAN_MOTION_CAUSE = (
    "Where it comes from (restarts of the best preset's steady states, 2026-12-18): each "
    "step's change of <v> is the net force of the pressure gradient over the fluid "
    "(correlation 0.999 over 300 steps at N = 625), 96 % of it (rms) from fluid-fluid "
    "pairs, not from the walls: the difference-form gradient sum_j (p_j - p_i) a_ij does "
    "not sum to zero over the fluid on irregular particles. Its size is set by l0 and by the "
    "gradient's radius: the gradient's form (corrected, lsmps, the seed's), the PPE, "
    "viscosity and heat tolerances, the Courant number (0.05-0.2), the density source, the "
    "pressure increment, the Laplacian, the viscosity scheme and the shifting coefficient "
    "leave the mean at N = 625 within 0.86-1.19 % (1.06 % as the preset is; a weaker "
    "density relaxation, 0.05, doubles it), while re_gradient = 3.1 l0 (2.1 in the preset) "
    "halves it at N = 625, 2,500 and 10,000 (10,000: max 0.46 %, mean 0.13 % over 850 "
    "steps, against 1.04 % and 0.26 %). The pairwise-conservative form "
    "sum_j (a_ij p_j - a_ji p_i), whose fluid-fluid net is zero, is not consistent and blew "
    "up at N = 625. On hot_blob (jittered lattice, at-particles RMS error of T at "
    "t = 0.005) re_gradient = 3.1 raises the error at N = 2,500 and is within the seeds' "
    "spread at 10,000 (three seeds), but lowers it at 40,000 (three seeds: 6.2e-4 against "
    "1.02e-3) and 160,000 (one seed: 4.2e-4 against 7.8e-4), so the radius is to be chosen "
    "per count; the preset keeps 2.1 until it is"
)


def mean_motion_ladder(ladder: list[tuple[int, dict[str, float]]]) -> dict[str, Any]:
    """One MPS method's Benard mean motion (heavy_layer_numbers.mean_motion, in each count's
    steady_values) at each count, and each measure's order in l0 (l0 ~ N^-1/2), fitted over
    the counts (nan with fewer than two)."""
    counts = [n for n, _ in ladder]
    values = {name: [v[name] for _, v in ladder] for name in MEAN_MOTION_MEASURES}
    orders = {}
    for name, series in values.items():
        finite = [(n, v) for n, v in zip(counts, series) if math.isfinite(v) and v > 0.0]
        if len(finite) < 2:
            orders[name] = (math.nan, math.nan)
            continue
        fit = fit_order([n**-0.5 for n, _ in finite], [v for _, v in finite])
        orders[name] = (fit.slope, fit.stderr)
    return {"counts": counts, "values": values, "orders": orders}


def _arrangement_note() -> str:
    """How the relaxed arrangement was made: command, steadiness, wall time."""
    if not relaxed_available(2500):
        return "Arrangement (a) for 2,500 particles is not available (it is made on first use)."
    ds = read_run(relaxed_path(1.0, 1.0, 2500))
    a = ds.attrs
    seconds = float(a.get("wall_time_total", math.nan))
    return (
        f"Arrangement (a): benard from a square lattice to t = {a.get('relaxed_end_time')} "
        f"(`{a.get('relaxed_command')}`), {seconds:.0f} s of wall time; "
        f"largest relative change over the last {a.get('relaxed_steady_window')} "
        f"(allowed {a.get('relaxed_steady_tolerance')}): {a.get('relaxed_steadiness')}."
    )


def _snapshot_times(mps_maxima: list[tuple[float, float, float]], end_time: float) -> list[float]:
    """t = 0, each MPS kinetic-energy maximum (at most three) and the end."""
    times = [0.0] + [m[0] for m in mps_maxima[:3]] + [end_time]
    return sorted(set(round(t, 9) for t in times))


def _maxima_text(found: list[tuple[float, float, float]]) -> str:
    if not found:
        return "none"
    return ", ".join(f"t = {t:.3f} (KE {v:.4g})" for t, v, _ in found)


def steady_table_rows(rows: list[dict[str, Any]]) -> list[str]:
    """The steady Benard table's rows, with `steady_differences`."""
    differences = steady_differences(rows)
    return [
        f"| {r['solver']} | {r['nusselt_bottom']:.4g} | {r['nusselt_top']:.4g} "
        f"| {r['nusselt_volume']:.4g} | {r['nusselt_volume'] / r['nusselt_bottom'] - 1.0:+.1%} "
        f"| {r['vrms']:.4g} | {r['nusselt_bottom_spread']:.1e} / {r['vrms_spread']:.1e} "
        f"| {differences[r['solver']][0]:+.1%} | {differences[r['solver']][1]:+.1%} "
        f"| {r['wall_time']:.1f} | {_one_fit_text(r)} |"
        for r in rows
    ]


def _one_fit_text(row: dict[str, Any]) -> str:
    value = row.get("nusselt_bottom_diagnostic")
    return "" if value is None or not math.isfinite(value) else f"{value:.4g}"


def _markdown(numbers: dict[str, Any], command: str) -> str:
    p = numbers["plan"]
    mx = numbers["maxima"]
    lines = [
        "## Seed problem 3.2: Benard convection with a heavy, non-diffusing layer (Fig. 3)",
        "",
        f"MPS: {p.particles} particles from arrangement (a) (the relaxed Benard arrangement); "
        f"FiPy: {p.grid} x {p.grid} cells, composition advected by a TVD scheme with no "
        f"diffusion. Both run to t = {p.end_time:g}: {END_TIME_REASON}. Beside the seed's "
        f"method, the heavy layer also runs with the MPS variant {VARIANT_NAME} "
        f"(`{BEST.changes_text}`, same arrangement (a)).",
        "",
        numbers["arrangement_note"],
        "",
        "![Fig. 3](fig3_kinetic_energy.png)",
        "",
        f"Maxima of the kinetic energy (rule: `scipy.signal.find_peaks` with prominence >= "
        f"{PEAK_PROMINENCE:g} x the series' largest value):",
        "",
        "| run | number of maxima | after the first | (time, kinetic energy) |",
        "|---|---|---|---|",
    ]
    for label in (
        "mps benard",
        "mps heavy_layer",
        VARIANT_BENARD_LABEL,
        VARIANT_LABEL,
        "fipy benard",
        "fipy heavy_layer",
    ):
        if label in mx:
            found = mx[label]
            lines.append(
                f"| {label} | {len(found)} | {max(0, len(found) - 1)} | {_maxima_text(found)} |"
            )
    for name, check in (
        ("MPS", numbers["composition_check"]),
        (f"MPS with {VARIANT_NAME}", numbers["variant_composition_check"]),
    ):
        if check is not None:
            lines += [
                "",
                f"{name} heavy particles: {check['heavy_count_first']} at t = 0, between "
                f"{check['heavy_count_min']} and {check['heavy_count_max']} at every snapshot; "
                f"the values C takes on fluid particles: {check['C_values']}.",
            ]
    spread = numbers["fipy_spread"]
    if spread is not None:
        lines += [
            "",
            f"FiPy composition: area with 0.05 < C < 0.95 grows from {spread['area_start']:.4f} "
            f"to {spread['area_end']:.4f} (largest {spread['area_max']:.4f}; the layer's area is "
            f"{HEAVY_HEIGHT:g}); max C falls to {spread['max_C_min']:.4f} "
            f"(end {spread['max_C_end']:.4f}).",
        ]
    for label, h in numbers["heavy_final"].items():
        lines.append(
            f"- {label}: at t = {p.end_time:g} the heavy fluid's mean height is "
            f"{h['mean_height']:.4f} (initially {HEAVY_HEIGHT / 2:g}) and "
            f"{100 * h['fraction_above']:.1f} % of it is above y = {HEAVY_HEIGHT:g} "
            f"(largest {100 * h['fraction_above_max']:.1f} %)."
        )
    lines += [
        "",
        "![Heavy fluid](fig_heavy_fluid.png)",
        "",
        "![Snapshots](fig_heavy_snapshots.png)",
        "",
        f"Benard at steady state (means over the last {STEADY_WINDOW:g} of the run; spread = "
        "(max - min) / mean over that window; differences relative to the mean of the "
        f"references ({', '.join(BENARD_REFERENCES)}) at {p.grid} x {p.grid}). MPS Nu is "
        "fitted at each snapshot in the window to the particles within 2 l0 of the wall with "
        "modes along it (`mps.wall_flux.wall_nusselt_fit`); the run's own diagnostic is "
        "the same fit at its diagnostics' samples (last column; the grid references' Nu is "
        "their one-sided wall gradient). Nu volume is the box-mean heat flux 1 + "
        "<v (T - <T>)> at the same snapshots (`mps.diagnostics.volume_nusselt`, in every MPS "
        "run file as `nusselt_volume`): centring T keeps out the bias <v> <T> of a velocity "
        "field whose mean <v> is not the exact flow's zero; at steady state it equals the wall "
        "value, so volume - wall measures how far a solver's two fluxes disagree:",
        "",
        "| solver | Nu bottom | Nu top | Nu volume | volume - wall | vrms | spread Nu / vrms "
        "| Nu bottom diff | vrms diff | wall s | MPS one-fit Nu bottom |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += steady_table_rows(numbers["steady"])
    lines += converged_section(numbers["converged"], p)
    lines += ["", "Wall time of every run (s):", ""]
    lines += [f"- {label}: {w:.1f}" for label, w in numbers["wall_times"].items()]
    lines += failed_runs_block(numbers["failed"])
    tables = [
        "heavy_layer_maxima.csv",
        "benard_steady.csv",
        "heavy_layer_heavy_fluid.csv",
        "heavy_layer_converged.csv",
        "benard_steady_ladder.csv",
    ]
    lines += ["", tables_line(tables, command), ""]
    return "\n".join(lines)


def converged_section(c: dict[str, Any], p: HeavyPlan) -> list[str]:
    """The measures that can converge, per FiPy level and MPS run, with their labels; the
    Benard references' steady values on two levels."""
    runs = [r["run"] for r in c["rows"]]
    mps_methods = list(c.get("mps_labels", {}))
    lines = [
        "",
        "### Measures that can converge",
        "",
        f"FiPy on {', '.join(f'{n} x {n}' for n in p.ladder)}; MPS (both methods, from "
        f"arrangement (a)) at N = {', '.join(f'{n:,}' for n in p.heavy_counts)}"
        + (
            ", and the best preset from the jittered lattice "
            f"({ARRANGEMENT_NAMES[ARRANGEMENT_CHECK]}) at N = "
            f"{format_counts(p.check_counts)} ({VARIANT_CHECK_SOLVER}), because "
            f"{ARRANGEMENT_CHECK_REASON}"
            if p.check_counts
            else ""
        )
        + ". "
        "Heavy fraction above y = "
        f"{HEAVY_HEIGHT:g} and mean height at t = {', '.join(f'{t:g}' for t in EARLY_TIMES)}; "
        f"statistics over the chaotic window t = {CHAOTIC_WINDOW[0]:g} to "
        f"{CHAOTIC_WINDOW[1]:g}. Last columns: whether FiPy's two finest levels, and each MPS "
        f"method's two largest counts, agree within {AGREEMENT:.0%} (the maxima count: "
        "whether they find the same count). This, not the maxima count, is the primary "
        "composition answer of this scene.",
        "",
        "| measure | " + " | ".join(runs) + " | FiPy levels | " + " | ".join(mps_methods) + " |",
        "|---|" + "---|" * (len(runs) + 1 + len(mps_methods)),
    ]
    for m in (*CONVERGED_MEASURES, "maxima_after_first"):
        cells = [format_number(r[m], ".4g") for r in c["rows"]]
        agreement = [c["mps_labels"][solver][m] for solver in mps_methods]
        lines.append(
            f"| {m} | "
            + " | ".join(cells)
            + f" | {c['labels'][m]} | "
            + " | ".join(agreement)
            + " |"
        )
    lines.append(
        "| wall time (s) | "
        + " | ".join(format_number(r["wall_time"], ".0f") for r in c["rows"])
        + " | |"
        + " |" * len(mps_methods)
    )
    if c["benard_rows"]:
        lines += [
            "",
            "Benard's steady Nu (bottom wall and volume) and vrms of each solver at two "
            "resolutions or more (MPS from arrangement (a); labels compare the two finest within "
            f"{AGREEMENT:.0%}). The last columns are the MPS fluid's mean velocity over the "
            "same window, at every diagnostics sample in it: the exact flow's is zero in a "
            "closed box:",
            "",
            "| solver | resolution | Nu bottom | Nu volume | vrms | wall s "
            "| max abs <v> / vrms | mean abs <v> / vrms | max abs <u> / vrms |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [
            f"| {r['solver']} | {r['resolution']} | {r['nusselt_bottom']:.5g} "
            f"| {r['nusselt_volume']:.5g} | {r['vrms']:.5g} | {r['wall_time']:.0f} "
            + "".join(f"| {format_percent(r[name])} " for name in MEAN_MOTION_MEASURES)
            + "|"
            for r in c["benard_rows"]
        ]
        lines += [""] + [
            f"- {solver}: Nu bottom {labels['nusselt_bottom']}; Nu volume "
            f"{labels['nusselt_volume']}; vrms {labels['vrms']}."
            for solver, labels in c["benard_labels"].items()
        ]
        lines += [_mean_motion_line(solver, m) for solver, m in c["mean_motion"].items()]
        lines += [f"- {MEAN_MOTION_CAUSE}."]
        lines += [
            _flux_line(solver, [r for r in c["benard_rows"] if r["solver"] == solver])
            for solver in c["mean_motion"]
        ]
    return lines


def _flux_line(solver: str, rows: list[dict[str, Any]]) -> str:
    """Whether one MPS method's volume Nu agrees with its wall Nu within the wall fit's own
    error, taken as the fit's change to the next finer count (issue 18 must 6)."""
    if len(rows) < 2:
        return f"- {solver} heat flux: one count only, no estimate of the wall fit's error."
    parts = []
    for coarse, fine in zip(rows, rows[1:]):
        gap = coarse["nusselt_volume"] - coarse["nusselt_bottom"]
        change = fine["nusselt_bottom"] - coarse["nusselt_bottom"]
        within = "within" if abs(gap) <= abs(change) else "outside"
        parts.append(
            f"{coarse['resolution']}: volume - wall {gap:+.3f}, the wall fit's change to "
            f"{fine['resolution']} {change:+.3f} ({within})"
        )
    last = rows[-1]
    return (
        f"- {solver} heat flux, Nu volume against the wall fit: "
        + "; ".join(parts)
        + f"; {last['resolution']}: volume - wall "
        f"{last['nusselt_volume'] - last['nusselt_bottom']:+.3f} (no finer count)."
    )


def _mean_motion_line(solver: str, m: dict[str, Any]) -> str:
    """One MPS method's mean motion against MEAN_MOTION_TARGET, with its order in l0."""
    if not m["counts"]:
        return f"- {solver}: mean velocity not measured (no Benard run)."
    counts = " / ".join(f"{n:,}" for n in m["counts"])

    def series(name: str) -> str:
        return " / ".join(format_percent(v) for v in m["values"][name])

    order = format_order(*m["orders"]["mean_v_max"])
    order_mean = format_order(*m["orders"]["mean_v_mean"])
    met = [n for n, v in zip(m["counts"], m["values"]["mean_v_max"]) if v < MEAN_MOTION_TARGET]
    verdict = f"below it at N = {format_counts(met)}" if met else "above it at every count"
    return (
        f"- {solver} mean velocity (issue 18 must 6, target: max abs <v> / vrms below "
        f"{MEAN_MOTION_TARGET:.1%} at every sample): max {series('mean_v_max')}, mean "
        f"{series('mean_v_mean')} at N = {counts}; order in l0 {order} (max), {order_mean} "
        f"(mean); {verdict}."
    )
