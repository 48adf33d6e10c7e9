"""Convergence of MPS over particle counts on `hot_blob` (issue 7, must 1).

MPS runs at several particle counts N (spacing l0 = 1/sqrt(N) on the unit
square) for arrangements (a) relaxed, (b) lattice and a jittered lattice, and
the grid references at several cells per side, all measured against the
grid-converged reference (`reference.converged`, shared with the arrangement
study) at t = 0.0025 and 0.005. The observed order is the least-squares slope
of log(error) against log(l0) (and against log N), with its standard error.

Errors of particle runs: `comparisons.metrics.mismatch_over_time` with the
"linear" interpolation (Delaunay, piecewise linear) onto the reference's own
cell centres: its floor (own error on the analytic hot_blob field) is 1.5 to
7 times lower than that of "shepard-mps" at N = 2,500 to 40,000, so more of
the MPS error is resolved; the shepard-mps value is in the table as well.
Points within FLOOR_MARGIN of the floor are left out of the fit.

Every MPS run is also measured the opposite way, "at-particles"
(`comparisons.metrics.error_at_particles`): the converged reference sampled at the fluid
particles (bicubic spline, walls by mirrored ghost cells), RMS over the particles of
T_particle - T_ref(x_p, y_p). Nothing is interpolated from the scattered particles, so its
floor (the reference's level difference at the particles and the spline's own error on the
reference's cells) does not grow as N falls: against the 200-cell reference it was 5e-5 to
8e-5 at N = 625 and 2,500, where the "linear" floor is 3.2e-2 and 9.2e-3 (stored hot_blob
runs, 2026-12-15; against the quick 50-cell reference it is about 2.3e-3, the spline's
error on 50 cells). It gets its own order fit, with the same FLOOR_MARGIN rule against its
own floor. The "linear" columns stay (the seed's comparison is on grids).
Errors of grid runs: the run's T, brought to the reference's cells by the
same cubic restriction the reference uses for its own levels when the run is
finer, then `comparisons.metrics.field_mismatch`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from comparisons import metrics
from comparisons.executor import is_failure, run_specs
from comparisons.store import RunSpec, RunStore
from comparisons.studies.arrangement import (
    FIGURE_TIMES,
    StudyResult,
    _write_csv,
    converged_reference,
    study_scene,
    study_start,
)
from mps.io import read_run
from mps.scene import Scene

METHOD = "linear"  # the interpolation of every error of this study (lowest floor, see above)
OTHER_METHOD = "shepard-mps"  # also tabulated
OUTPUT_STEP = 0.0005  # the arrangement study's snapshots: its runs are reused here
QUICK_LEVELS = (50, 100, 200)
FULL_LEVELS = (200, 400, 800)
# A point whose error is below FLOOR_MARGIN times the interpolation floor is not resolved
# by the measurement (the floor is the interpolator's own error), so it is left out of a fit.
FLOOR_MARGIN = 2.0
ERROR_TIMES = FIGURE_TIMES  # (0.0025, 0.005)
AT_PARTICLES = metrics.AT_PARTICLES  # "at-particles": the reference sampled at the particles


class StudyError(ValueError):
    """Bad input to a study helper: the message names the argument and what is allowed."""


@dataclass(frozen=True)
class StudyRun:
    """One run of a study with what the figures need to place it."""

    label: str
    spec: RunSpec
    solver: str
    arrangement: str = ""  # MPS only
    particles: int = 0  # MPS only
    grid: int = 0  # grid solvers only
    variant: str = ""  # an option variant (Pareto), "" for the default options

    @property
    def resolution(self) -> float:
        """Points per unit length: 1/l0 = sqrt(N) for MPS, cells per side for a grid."""
        return math.sqrt(self.particles) if self.solver == "mps" else float(self.grid)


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
# so the variants study's best variant, the corrected gradient with Fickian shifting
# (issue 8), runs as a series of its own: lattice and jittered lattice at every count but
# 160,000 (the seed's 160,000 runs took 25-30 min to t = 0.0015-0.0022 before they stopped,
# measured 2026-12-15; one to t = 0.005 with shifting would take about two hours).
SERIES_VARIANT = "corrected+fickian"
SERIES_VARIANT_OPTIONS = {"gradient": "corrected", "shifting": "fickian"}
SERIES_VARIANT_ARRANGEMENTS = ("lattice", "jitter")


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


ARRANGEMENT_NAMES = {"relaxed": "(a) relaxed", "lattice": "(b) lattice", "jitter": "jitter 0.1"}


def mps_options(particles: int, arrangement: str, **changes: Any) -> dict[str, Any]:
    from mps.options import MPSOptions

    return MPSOptions.from_dict(
        {"particles": particles, "arrangement": arrangement, **changes}
    ).to_dict()


def mps_run(
    scene: Scene, particles: int, arrangement: str, variant: str = "", **changes: Any
) -> StudyRun:
    name = ARRANGEMENT_NAMES.get(arrangement, arrangement)
    label = f"MPS {name} N={particles}" + (f" {variant}" if variant else "")
    spec = RunSpec("mps", scene, mps_options(particles, arrangement, **changes), label=label)
    return StudyRun(label, spec, "mps", arrangement, particles, variant=variant)


def grid_run(scene: Scene, solver: str, n: int) -> StudyRun:
    label = f"{solver} {n}"
    return StudyRun(label, RunSpec(solver, scene, {"grid": n}, label=solver), solver, grid=n)


def relaxed_missing(counts: tuple[int, ...]) -> list[int]:
    """Counts for which the relaxed arrangement (a) is not available (not made here)."""
    from mps.relaxed import relaxed_available

    return [n for n in counts if not relaxed_available(n)]


def convergence_runs(p: ConvergencePlan, scene: Scene) -> list[StudyRun]:
    missing = set(relaxed_missing(p.counts))
    runs = []
    for n in p.counts:
        for arrangement in p.arrangements:
            if arrangement == "relaxed" and n in missing:
                continue  # the jittered lattice stands in for it (said in the markdown)
            runs.append(mps_run(scene, n, arrangement))
    for n in p.series_variant_counts:
        for arrangement in SERIES_VARIANT_ARRANGEMENTS:
            runs.append(
                mps_run(scene, n, arrangement, variant=SERIES_VARIANT, **SERIES_VARIANT_OPTIONS)
            )
    runs += [grid_run(scene, solver, n) for solver, n in p.references]
    return runs


def execute(
    runs: list[StudyRun], store: RunStore, scheduler: str | None, progress: bool
) -> dict[str, Path]:
    paths = run_specs([r.spec for r in runs], store=store, scheduler=scheduler, progress=progress)
    return {r.label: Path(p) for r, p in zip(runs, paths)}


# --------------------------------------------------------------------------- errors


def grid_error(run: xr.Dataset, reference: xr.Dataset, time: float) -> dict[str, Any]:
    """RMS/max error of T of a grid run against the converged reference at `time`."""
    from comparisons.interpolate import time_index
    from reference.converged import restrict

    k = time_index(run["time"].values, float(time), "time")
    T = run["T"].isel(time=k)
    if run["x"].size > reference["x"].size:
        # Finer than the reference's cells: the reference's own cubic restriction, so the
        # comparison does not add the error of interpolating the (coarser) reference.
        values = restrict(
            T.values,
            run["x"].values,
            run["y"].values,
            reference["x"].values,
            reference["y"].values,
        )
        T = xr.DataArray(values, dims=("y", "x"), coords={"x": reference["x"], "y": reference["y"]})
    return metrics.field_mismatch(T, reference, time)


def particle_errors(run: xr.Dataset, reference: xr.Dataset, method: str = METHOD) -> xr.Dataset:
    """mismatch_over_time at the error times, on the reference's own cells."""
    return metrics.mismatch_over_time(run, reference, method, times=ERROR_TIMES)


def at_particle_errors(run: xr.Dataset, reference: xr.Dataset) -> xr.Dataset:
    """error_at_particles at the error times: the reference sampled at the fluid particles."""
    return metrics.error_at_particles(run, reference, ERROR_TIMES)


def resolved_at_particles(rms: float, floor: float) -> bool:
    """The FLOOR_MARGIN rule against the at-particles floor (which already holds the
    reference's own uncertainty at the particles, so no second test against it is needed)."""
    return bool(math.isfinite(rms) and rms > FLOOR_MARGIN * floor)


def error_rows(
    runs: list[StudyRun], datasets: dict[str, xr.Dataset], reference: xr.Dataset
) -> list[dict[str, Any]]:
    """One row per run and error time: error (METHOD), floor, other-method error, the
    at-particles error and its floor (MPS; NaN for grid runs), wall time."""
    rows = []
    reference_error = {
        float(t): float(e)
        for t, e in zip(reference["time"].values, reference["T_error_rms"].values)
    }
    for r in runs:
        ds = datasets.get(r.label)
        if ds is None:
            continue
        wall = float(ds.attrs.get("run_wall_time", math.nan))
        if r.solver == "mps":
            main = particle_errors(ds, reference, METHOD)
            other = particle_errors(ds, reference, OTHER_METHOD)
            at = at_particle_errors(ds, reference)
            floor = float(main.attrs["interpolation_floor_rms"])
            for t in ERROR_TIMES:
                rows.append(
                    _row(
                        r,
                        t,
                        float(main["rms_T"].sel(time=t)),
                        float(main["max_T"].sel(time=t)),
                        floor,
                        wall,
                        ds,
                        reference_error,
                        other=float(other["rms_T"].sel(time=t)),
                        at_particles=at.sel(time=t),
                    )
                )
        else:
            for t in ERROR_TIMES:
                e = grid_error(ds, reference, t)
                rows.append(_row(r, t, e["rms_T"], e["max_T"], 0.0, wall, ds, reference_error))
    return rows


def _row(
    r: StudyRun,
    t: float,
    rms: float,
    max_: float,
    floor: float,
    wall: float,
    ds: xr.Dataset,
    reference_error: dict[float, float],
    other: float = math.nan,
    at_particles: xr.Dataset | None = None,
) -> dict[str, Any]:
    ref_err = min(reference_error.items(), key=lambda kv: abs(kv[0] - t))[1]
    at_rms = at_max = at_floor = math.nan
    if at_particles is not None:
        at_rms = float(at_particles["rms_T"])
        at_max = float(at_particles["max_T"])
        at_floor = float(at_particles["at_particles_floor_rms"])
    return {
        "run": r.label,
        "solver": r.solver,
        "arrangement": r.arrangement,
        "variant": r.variant,
        "particles": r.particles,
        "grid": r.grid,
        "l0": 1.0 / r.resolution,
        "time": float(t),
        "rms_T": rms,
        "max_T": max_,
        f"rms_T_{OTHER_METHOD}": other,
        "interpolation_floor_rms": floor,
        "resolved": bool(rms > FLOOR_MARGIN * floor and rms > FLOOR_MARGIN * ref_err),
        "reference_error_rms": ref_err,
        "rms_T_at_particles": at_rms,
        "max_T_at_particles": at_max,
        "at_particles_floor_rms": at_floor,
        "resolved_at_particles": resolved_at_particles(at_rms, at_floor),
        "wall_time": wall,
        "steps": int(ds.attrs.get("steps", 0) or 0),
        "wall_time_solve": float(ds.attrs.get("wall_time_solve", math.nan)),
    }


# --------------------------------------------------------------------------- order fit


@dataclass(frozen=True)
class OrderFit:
    """log(error) = intercept + slope log(x) by least squares; stderr of the slope."""

    slope: float
    stderr: float
    intercept: float
    points: int
    x: tuple[float, ...] = field(default_factory=tuple)

    def predict(self, x: float) -> float:
        return math.exp(self.intercept + self.slope * math.log(x))

    def solve(self, error: float) -> float:
        """The x at which the fitted error equals `error`."""
        if self.slope == 0.0 or not math.isfinite(self.slope):
            return math.nan
        return math.exp((math.log(error) - self.intercept) / self.slope)


def fit_order(x: Any, error: Any) -> OrderFit:
    """Least-squares fit of log(error) against log(x).

    With x = l0 the slope is the observed order p (error ~ l0^p); with x = N it
    is -p/2 in 2-D. The standard error needs at least three points (nan with two).
    """
    from scipy.stats import linregress

    x = np.asarray(x, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    if x.shape != error.shape or x.ndim != 1:
        raise StudyError(f"x, error: shapes {x.shape}, {error.shape}; must be equal 1-d")
    if x.size < 2:
        raise StudyError(f"x: {x.size} points; a fit needs at least 2")
    if np.any(x <= 0.0) or np.any(error <= 0.0):
        raise StudyError("x, error: must be > 0 (a log-log fit)")
    if np.unique(x).size < 2:
        raise StudyError("x: needs at least two distinct values")
    lx, le = np.log(x), np.log(error)
    if x.size == 2:
        slope = float((le[1] - le[0]) / (lx[1] - lx[0]))
        return OrderFit(slope, math.nan, float(le[0] - slope * lx[0]), 2, tuple(x))
    fit = linregress(lx, le)
    return OrderFit(float(fit.slope), float(fit.stderr), float(fit.intercept), x.size, tuple(x))


# The error measures an order is fitted on: (error column, its "resolved" column, suffix of
# the fit's keys). Shared with the variants study.
ORDER_MEASURES = (
    ("rms_T", "resolved", ""),
    ("rms_T_at_particles", "resolved_at_particles", f"_{AT_PARTICLES.replace('-', '_')}"),
)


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
        for error, resolved, suffix in ORDER_MEASURES if mps else ORDER_MEASURES[:1]:
            used = [g for g in group if g.get(resolved, False)]
            entry[f"used{suffix}"] = [g["run"] for g in used]
            entry[f"left_out{suffix}"] = [g["run"] for g in group if not g.get(resolved, False)]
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


def _plot_at_particles_floor(ax: Any, series: dict[str, list[dict[str, Any]]], x: str) -> None:
    """The at-particles floor: per abscissa the largest over the MPS runs (it depends a
    little on where the particles are)."""
    floors: dict[float, float] = {}
    for name, group in series.items():
        for g in group:
            f = g.get("at_particles_floor_rms", math.nan)
            if name.startswith("MPS") and math.isfinite(f):
                floors[g[x]] = max(f, floors.get(g[x], 0.0))
    if floors:
        xs = sorted(floors)
        ax.plot(
            xs,
            [floors[v] for v in xs],
            "k--",  # dashed like the at-particles errors; the linear floor is dotted
            lw=0.8,
            label=f"{AT_PARTICLES} floor",
        )


def figure_error_vs_n(rows: list[dict[str, Any]], out: Path, command: str) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ERROR_TIMES), figsize=(11, 4.4), constrained_layout=True)
    for ax, t in zip(np.atleast_1d(axes), ERROR_TIMES):
        series = _series(rows, t)
        floor_pts: dict[int, float] = {}
        for name, group in series.items():
            if not name.startswith("MPS"):
                continue
            n = [g["particles"] for g in group]
            (line,) = ax.plot(
                n, [g["rms_T"] for g in group], marker="o", label=f"{name} ({METHOD})"
            )
            _plot_at_particles(ax, group, "particles", line.get_color(), name)
            floor_pts.update({g["particles"]: g["interpolation_floor_rms"] for g in group})
        if floor_pts:
            ns = sorted(floor_pts)
            ax.plot(
                ns, [floor_pts[n] for n in ns], "k:", lw=1, label=f"interpolation floor ({METHOD})"
            )
        _plot_at_particles_floor(ax, series, "particles")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("fluid particles N")
        ax.set_ylabel("RMS error of T vs converged reference (nondimensional)")
        ax.set_title(f"t = {t:g}", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"MPS error against particle count; solid: {METHOD} onto the reference's cells, dashed: "
        f"{AT_PARTICLES} (reference sampled at the particles). Regenerate: {command}",
        fontsize=8,
    )
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def figure_error_vs_spacing(
    rows: list[dict[str, Any]], reference_error: dict[float, float], out: Path, command: str
) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(ERROR_TIMES), figsize=(11, 4.6), constrained_layout=True)
    for ax, t in zip(np.atleast_1d(axes), ERROR_TIMES):
        series = _series(rows, t)
        floor_pts: dict[float, float] = {}
        for name, group in series.items():
            h = [g["l0"] for g in group]
            mps = name.startswith("MPS")
            style = "-o" if mps else "-s"
            label = f"{name} ({METHOD})" if mps else name
            (line,) = ax.plot(h, [g["rms_T"] for g in group], style, ms=4, label=label)
            if mps:
                _plot_at_particles(ax, group, "l0", line.get_color(), name)
                floor_pts.update({g["l0"]: g["interpolation_floor_rms"] for g in group})
        if floor_pts:
            hs = sorted(floor_pts)
            ax.plot(
                hs, [floor_pts[h] for h in hs], "k:", lw=1, label=f"interpolation floor ({METHOD})"
            )
        _plot_at_particles_floor(ax, series, "l0")
        ref = min(reference_error.items(), key=lambda kv: abs(kv[0] - t))[1]
        if ref > 0.0:
            ax.axhline(ref, color="0.6", lw=1, ls="-.", label="converged reference's own error")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.invert_xaxis()
        ax.set_xlabel("l0 (MPS) or cell size 1/(cells per side) (grids) (nondimensional)")
        ax.set_ylabel("RMS error of T vs converged reference (nondimensional)")
        ax.set_title(f"t = {t:g}", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(
        f"Error against spacing, MPS and grid references; MPS solid: {METHOD}, dashed: "
        f"{AT_PARTICLES}. Regenerate: {command}",
        fontsize=8,
    )
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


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
    relaxed_missing: list[int]

    @property
    def reference_error(self) -> dict[float, float]:
        return {
            float(t): float(e)
            for t, e in zip(self.reference["time"].values, self.reference["T_error_rms"].values)
        }


def collect(
    runs: list[StudyRun],
    p: ConvergencePlan,
    store: RunStore,
    scheduler: str | None,
    progress: bool,
) -> ConvergenceData:
    from reference.converged import load_converged_reference

    paths = execute(runs, store, scheduler, progress)
    failed = {label: path for label, path in paths.items() if is_failure(path)}
    datasets = {label: read_run(path) for label, path in paths.items() if label not in failed}
    reference_path = converged_reference(p.converged_levels, store.root, progress)
    if reference_path is None:
        raise StudyError("the grid-converged reference (reference.converged) is not available")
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
        relaxed_missing(p.counts),
    )


def run_study(
    *,
    quick: bool = False,
    scheduler: str | None = None,
    progress: bool = True,
    out_dir: Path = Path("reports"),
    store: RunStore | None = None,
) -> StudyResult:
    started = time.perf_counter()
    p = plan(quick)
    store, command = study_start("mpsbench study convergence", quick, out_dir, store)
    scene = study_scene(p.output_step)
    data = collect(convergence_runs(p, scene), p, store, scheduler, progress)
    figures = [
        figure_error_vs_n(data.rows, out_dir / "fig_convergence_error_vs_n.png", command),
        figure_error_vs_spacing(
            data.rows,
            data.reference_error,
            out_dir / "fig_convergence_error_vs_spacing.png",
            command,
        ),
    ]
    table = out_dir / "convergence_errors.csv"
    _write_csv(table, data.rows)
    order_table = out_dir / "convergence_orders.csv"
    _write_csv(order_table, order_rows(data.orders))
    run_seconds = sum(r["wall_time"] for r in data.rows if r["time"] == ERROR_TIMES[0])
    markdown = _markdown(data, command) + timing_note(started, run_seconds)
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
        "total_wall_time": sum(r["wall_time"] for r in data.rows if r["time"] == ERROR_TIMES[0]),
    }
    return StudyResult("convergence", markdown, figures, [table, order_table], numbers)


def timing_note(started: float, run_seconds: float) -> str:
    """How long the study took here, and the sum of its runs' own wall times."""
    return (
        f"This study took {time.perf_counter() - started:.0f} s on this machine (stored runs "
        f"reused); its runs' own wall times sum to {run_seconds:.0f} s.\n"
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


def failure_lines(failed: dict[str, Path]) -> list[str]:
    import json

    lines = []
    for label, path in failed.items():
        try:
            error = json.loads(Path(path).read_text()).get("error", "")
        except (OSError, ValueError):
            error = "(record unreadable)"
        lines.append(f"- {label}: {error} (record `{path}`)")
    return lines


def _fmt_fit(fit: OrderFit | None) -> str:
    if fit is None:
        return "not enough resolved points"
    se = "n/a (2 points)" if math.isnan(fit.stderr) else f"{fit.stderr:.2f}"
    return f"{fit.slope:.2f} ± {se}"


def _markdown(data: ConvergenceData, command: str) -> str:
    p = data.plan
    levels = " / ".join(map(str, p.converged_levels))
    ref_err = data.reference_error
    lines = [
        "## Convergence over particle counts (hot_blob)",
        "",
        f"MPS at N = {', '.join(f'{n:,}' for n in p.counts)} against the grid-converged "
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
            f"The {SERIES_VARIANT} series (gradient corrected, Fickian shifting: the variants "
            "study's best) runs from the lattice and the jittered lattice at N = "
            + ", ".join(f"{n:,}" for n in p.series_variant_counts)
            + "; every other MPS series uses the seed's options. Runs that stopped (a particle "
            "through a wall) are listed below and are not in the fits.",
            "",
        ]
    if data.relaxed_missing:
        missing = ", ".join(f"{n:,}" for n in data.relaxed_missing)
        lines += [
            f"Note: the relaxed arrangement (a) is not available for N = {missing}; those "
            "counts have only the lattice (b) and the jittered lattice (0.1 l0), which stands "
            "in for a disordered start.",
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
            at_cells = (
                f"{_fmt_fit(at)} | {at.points if at else 0} | {len(entry['left_out_at_particles'])}"
            )
        lines.append(
            f"| {name} | {t:g} | {_fmt_fit(fit)} | {slope_n} | {fit.points if fit else 0} | "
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
            f"{'yes' if r['resolved_at_particles'] else 'no'}"
            if mps
            else "- | - | -"
        )
        lines.append(
            f"| {r['run']} | {r['time']:g} | {r['rms_T']:.2e} | {other} | {floor} | "
            f"{'yes' if r['resolved'] else 'no'} | {at} | {r['wall_time']:.1f} |"
        )
    lines += [""]
    if data.failed:
        lines += ["Runs that failed:", "", *failure_lines(data.failed), ""]
    lines += [
        "![Error against N](fig_convergence_error_vs_n.png)",
        "",
        "![Error against spacing](fig_convergence_error_vs_spacing.png)",
        "",
        f"Tables: `convergence_errors.csv`, `convergence_orders.csv`. Regenerate: `{command}`.",
        "",
    ]
    return "\n".join(lines)
