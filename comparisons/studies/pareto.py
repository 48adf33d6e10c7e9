"""Run time against error on `hot_blob`.

Every run of the convergence study plus MPS option variants (Courant number,
explicit viscosity and diffusion, r_e), each as (wall time, RMS error of T at
t = 0.005 against the grid-converged reference). The Pareto front is the set
of runs no other run beats on both time and error. The study answers: what N
and how much time does MPS need to match the error of FiPy at 200 x 200, and
how does that compare with FiPy's own time? Where no MPS run reaches it, the
answer is extrapolated from the fitted order and a fitted wall-time law
(labelled as an extrapolation). It also prices the best preset's MPS runs (every
arrangement together) against FiPy's and the projection solver's at equal error: the
wall-time ratio along the two families' fronts, at the errors both reach, interpolated and
never extrapolated (`equal_error_ratio`). The convergence study's runs and errors are its own
(`comparisons.studies.convergence`), measured the same way.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from comparisons.plots import PointLabel, new_figure, save_figure
from comparisons.studies import convergence as conv
from comparisons.studies.common import (
    StudyError,
    StudyResult,
    StudySettings,
    figures_and_tables,
    format_counts,
    grid_run,
    mps_run,
    study_scene,
    study_start,
    write_csv,
)
from comparisons.studies.failures import failed_runs_block
from comparisons.studies.measures import FLOOR_MARGIN, METHOD, fit_order, reference_error_at
from comparisons.studies.method_variants import variants_named
from mps.options import PPE_SOURCES

ANSWER_TIME = 0.005  # the seed's end time: the error the Pareto chart uses
FIPY_GRID = 200
VARIANT_N = 2500


@dataclass(frozen=True)
class Variant:
    name: str
    changes: dict[str, Any]


# MPS method variants in the quick set; the full set has every available one.
QUICK_METHOD_VARIANTS = ("gradient corrected", "shifting fickian")


def variants(quick: bool) -> list[Variant]:
    """MPS option variants, each one change from the defaults (at N = VARIANT_N, lattice)."""
    out = [
        Variant("courant 0.1", {"courant": 0.1}),
        Variant("courant 0.4", {"courant": 0.4}),
        Variant("viscosity explicit", {"viscosity": "explicit"}),
        Variant("re_laplacian 3.1", {"re_laplacian": 3.1}),
    ]
    if not quick:
        out += [
            Variant("courant 0.05", {"courant": 0.05}),
            Variant("courant 0.8", {"courant": 0.8}),
            Variant("diffusion explicit", {"diffusion": "explicit"}),
            Variant("re_laplacian 2.1", {"re_laplacian": 2.1}),
            Variant("re_gradient 3.1", {"re_gradient": 3.1}),
            Variant("linear_solver direct", {"linear_solver": "direct"}),
        ]
    # Only the variants mps.options accepts (the others are listed by the variants study).
    method = variants_named(QUICK_METHOD_VARIANTS if quick else None)
    return out + [Variant(v.name, dict(v.changes)) for v in method]


def variant_counts(quick: bool) -> tuple[int, ...]:
    return (VARIANT_N,) if quick else (VARIANT_N, 10000)


def pareto_front(times: Any, errors: Any) -> list[int]:
    """Indices of the points no other point beats on both (lower time and lower error).

    A point is dominated when another is no worse on both and better on one.
    Non-finite points are never on the front. Returned in order of increasing time.
    """
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(errors, dtype=np.float64)
    if t.shape != e.shape or t.ndim != 1:
        raise StudyError(f"times, errors: shapes {t.shape}, {e.shape}; must be equal 1-d")
    finite = np.flatnonzero(np.isfinite(t) & np.isfinite(e))
    order = finite[np.lexsort((e[finite], t[finite]))]  # by time, ties by error
    front: list[int] = []
    best = math.inf
    for i in order:
        if e[i] < best:
            front.append(int(i))
            best = e[i]
    return front


def mps_error(row: dict[str, Any]) -> float:
    """An MPS row's error for the answer: at the particles (the lower-floor measure of the
    same RMS of T) where the row has it, else the METHOD error on the reference's cells (a
    grid run's only error: it has none at the particles)."""
    at = row.get("rms_T_at_particles", math.nan)
    return float(at) if at is not None and math.isfinite(at) else float(row["rms_T"])


def error_time_front(
    rows: list[dict[str, Any]], error_of: Callable[[dict[str, Any]], float]
) -> tuple[np.ndarray, np.ndarray]:
    """A family's lower envelope: (errors, wall times) of its Pareto front (the fastest run
    for each error level), in order of increasing time and so of decreasing error. Runs
    without a finite, positive time and error are left out (they have no place on log axes)."""
    t = np.array([r["wall_time"] for r in rows], dtype=np.float64)
    e = np.array([error_of(r) for r in rows], dtype=np.float64)
    usable = np.isfinite(t) & np.isfinite(e) & (t > 0.0) & (e > 0.0)
    t, e = t[usable], e[usable]
    front = pareto_front(t, e)
    return e[front], t[front]


def equal_error_ratio(
    rows_a: list[dict[str, Any]],
    rows_b: list[dict[str, Any]],
    error_of: Callable[[dict[str, Any]], float],
    error_floor: float = 0.0,
) -> dict[str, Any]:
    """Wall time of family a over family b at equal error, along each family's front.

    Each front (`error_time_front`) is a curve of log(wall time) piecewise linear in
    log(error) between its runs; the ratio is read at the low and high end of the errors
    both fronts span, and at their geometric middle, never outside a front (no
    extrapolation). Errors below `error_floor` are not resolved by the reference, so the
    common range starts no lower. The result's "kind" is "measured" (with "errors",
    "time_a", "time_b" and "ratio", one each per error), "no curve" (a front of fewer than
    two runs: "no_curve" names "a" and/or "b") or "no overlap"; every result has each
    front's error range ("range_a", "range_b": [lowest, highest], None without a run), its
    number of runs ("front_a", "front_b") and the floor.
    """
    if not (math.isfinite(error_floor) and error_floor >= 0.0):
        raise StudyError(f"error_floor: {error_floor!r}; must be a finite number >= 0")
    fronts = {"a": error_time_front(rows_a, error_of), "b": error_time_front(rows_b, error_of)}
    out: dict[str, Any] = {"error_floor": error_floor}
    for key, (e, _) in fronts.items():
        out[f"range_{key}"] = [float(e.min()), float(e.max())] if e.size else None
        out[f"front_{key}"] = int(e.size)
    short = [key for key, (e, _) in fronts.items() if e.size < 2]
    if short:
        return {"kind": "no curve", "no_curve": short, **out}
    low = max(out["range_a"][0], out["range_b"][0], error_floor)
    high = min(out["range_a"][1], out["range_b"][1])
    if low > high:
        return {"kind": "no overlap", **out}
    errors = [low] if low == high else [low, math.sqrt(low * high), high]
    log_e = np.log(errors)
    times = {}
    for key, (e, t) in fronts.items():
        # np.interp wants increasing abscissae: the front's errors decrease along it.
        times[key] = np.exp(np.interp(log_e, np.log(e[::-1]), np.log(t[::-1])))
    return {
        "kind": "measured",
        "errors": errors,
        "time_a": times["a"].tolist(),
        "time_b": times["b"].tolist(),
        "ratio": (times["a"] / times["b"]).tolist(),
        **out,
    }


BEST_FAMILY = f"MPS ({conv.SERIES_VARIANT})"
# The grid families the best MPS family is priced against at equal error, with their names.
EQUAL_ERROR_SOLVERS = {"fipy": "FiPy", "projection": "projection"}


def best_family(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The best preset's MPS runs of every arrangement together (one error-time family)."""
    return [r for r in rows if r["solver"] == "mps" and r["variant"] == conv.SERIES_VARIANT]


def equal_error(rows: list[dict[str, Any]], error_floor: float = 0.0) -> dict[str, Any]:
    """`equal_error_ratio` of BEST_FAMILY against each of EQUAL_ERROR_SOLVERS (all its runs),
    MPS errors at the particles where a run has them (`mps_error`), keyed by solver."""
    best = best_family(rows)
    out = {}
    for solver, name in EQUAL_ERROR_SOLVERS.items():
        grid = [r for r in rows if r["solver"] == solver and not r["variant"]]
        ratio = equal_error_ratio(best, grid, mps_error, error_floor)
        out[solver] = {"a": BEST_FAMILY, "b": name, **ratio}
    return out


def _counts(entry: dict[str, Any]) -> str:
    return " / ".join(f"{n:,}" for n in entry.get("time_fit_counts", []))


def equal_error_text(entry: dict[str, Any]) -> str:
    """One `equal_error` entry in words: "<a> / <b> <ratios at errors>" or why there is none."""
    head = f"{entry['a']} / {entry['b']}"

    def span(key: str) -> str:
        r = entry[f"range_{key}"]
        return "no run" if r is None else f"{r[0]:.2e} to {r[1]:.2e}"

    if entry["kind"] == "measured":
        at = ", ".join(f"{q:.3g}x at {e:.2e}" for q, e in zip(entry["ratio"], entry["errors"]))
        return f"{head} {at}"
    if entry["kind"] == "no curve":
        counts = ", ".join(
            f"{entry[key]} has {entry[f'front_{key}']} run(s) on its front"
            for key in entry["no_curve"]
        )
        return f"{head}: no error-time curve ({counts}; a curve needs two)"
    # The floor is named only where it is what leaves no common error.
    ranges = [entry["range_a"], entry["range_b"]]
    below_floor = entry["error_floor"] > min(r[1] for r in ranges) >= max(r[0] for r in ranges)
    floor = f" above the resolved floor {entry['error_floor']:.1e}" if below_floor else ""
    return f"{head}: no common error{floor} ({entry['a']} {span('a')}, {entry['b']} {span('b')})"


COST_FIT_COUNTS = 2  # the largest particle counts the extrapolated wall time is fitted to


def answer(rows: list[dict[str, Any]], fits: dict, target_row: dict[str, Any] | None) -> dict:
    """The N and wall time MPS needs to match `target_row`'s error, per MPS series
    (each arrangement with the seed's options, and the convergence study's series variant)."""
    out: dict[str, Any] = {"target": target_row, "arrangements": {}}
    if target_row is None:
        return out
    # Below the converged reference's own error the measured error is not resolved: the
    # target is then that error estimate (a bound, stated in the markdown), never less.
    target = max(target_row["rms_T"], target_row["reference_error_rms"])
    out["target_error"] = target
    out["target_resolved"] = target_row["resolved"]
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        if r["solver"] == "mps" and r["variant"] in ("", conv.SERIES_VARIANT):
            key = r["arrangement"] + (f" {r['variant']}" if r["variant"] else "")
            groups.setdefault(key, []).append(r)
    for arrangement, group in groups.items():
        name = conv.series_name(group[0])
        reached = sorted((r for r in group if mps_error(r) <= target), key=lambda r: r["wall_time"])
        entry: dict[str, Any] = {"name": name}
        if reached:
            entry.update(kind="measured", particles=reached[0]["particles"])
            entry["wall_time"] = reached[0]["wall_time"]
        else:
            series_fits = fits.get((name, ANSWER_TIME), {})
            fit = series_fits.get("N_at_particles") or series_fits.get("N")
            good = [r for r in group if math.isfinite(r["wall_time"]) and r["wall_time"] > 0]
            # The wall time is extrapolated from the two largest counts only: at small N a
            # run's fixed costs flatten the slope (hot_blob best from (a), one fit over
            # N = 625 / 2,500 / 10,000: N^1.23 in one rerun, N^0.97 in the next, with the
            # same code; the steps alone grow as N^0.5 at a fixed Courant number), and a
            # slope too low makes MPS look cheaper beyond the runs.
            largest = sorted(good, key=lambda r: r["particles"])[-COST_FIT_COUNTS:]
            if fit is not None and fit.slope < 0.0 and len(largest) >= 2:
                n_needed = fit.solve(target)
                cost = fit_order(
                    [r["particles"] for r in largest], [r["wall_time"] for r in largest]
                )
                entry.update(
                    kind="extrapolated",
                    particles=n_needed,
                    wall_time=cost.predict(n_needed),
                    error_slope=fit.slope,
                    time_slope=cost.slope,
                    time_fit_counts=[r["particles"] for r in largest],
                    largest_n=max(r["particles"] for r in group),
                    best_error=min(mps_error(r) for r in group),
                )
            else:
                entry.update(
                    kind="none",
                    best_error=min(mps_error(r) for r in group),
                    reason="the error does not decrease with N in these runs (no order to "
                    "extrapolate from)",
                )
        out["arrangements"][arrangement] = entry
    return out


OPTION_VARIANTS = "MPS option variants (lattice)"


def family(row: dict[str, Any]) -> str:
    """The series a row is drawn in: each MPS series of the convergence study (its
    arrangement with the seed's options or with SERIES_VARIANT's), the option variants
    together (one point each, one change each from the defaults), each grid solver."""
    if row["solver"] == "mps" and row["variant"] not in ("", conv.SERIES_VARIANT):
        return OPTION_VARIANTS
    return conv.series_name(row)


def point_name(row: dict[str, Any]) -> str:
    """A figure label that names a run on its own: the grid solver and its grid, or the MPS
    series (with its option variant) and N."""
    if row["solver"] == "mps":
        return f"{conv.series_name(row)}, N = {row['particles']:,}"
    return f"{row['solver']} {row['grid']} x {row['grid']}"


def labelled_points(times: Any, errors: Any, families: list[str]) -> list[int]:
    """Indices of the points the figure names, in increasing order: the Pareto front and
    each family's lowest-error point (of equal errors the faster, then the first); the
    others are told apart by marker and legend only, so that no label covers another.
    Points with a non-finite time or error are never named."""
    t = np.asarray(times, dtype=np.float64)
    e = np.asarray(errors, dtype=np.float64)
    if len(families) != t.size:
        raise StudyError(f"families: {len(families)} names for {t.size} points; must be equal")
    chosen = set(pareto_front(t, e))
    best: dict[str, int] = {}
    for i in np.flatnonzero(np.isfinite(t) & np.isfinite(e)):
        j = best.get(families[i])
        if j is None or (e[i], t[i]) < (e[j], t[j]):
            best[families[i]] = int(i)
    return sorted(chosen | set(best.values()))


def figure_pareto(
    rows: list[dict[str, Any]],
    front: list[int],
    out: Path,
    command: str,
    target: float | None,
    reference_error: float,
) -> Path:
    """Wall time against the RMS error of T, one marker per family, the Pareto front, the
    named points of `labelled_points`, the FiPy target and the converged reference's own
    error at ANSWER_TIME (`reference_error`) with the band below which no error is resolved."""
    fig, ax = new_figure(figsize=(10.0, 7.5), constrained_layout=True)
    times = np.array([r["wall_time"] for r in rows], dtype=np.float64)
    errors = np.array([r["rms_T"] for r in rows], dtype=np.float64)
    families = [family(r) for r in rows]
    ok = np.isfinite(times) & np.isfinite(errors) & (times > 0) & (errors > 0)
    if not ok.any():
        raise StudyError("rows: no run has a finite, positive wall time and error to plot")
    # Limits first (a margin of a factor around the points on each log axis): the unresolved
    # band spans the axis' full height, and the labels are placed on the final limits.
    low = min(errors[ok].min(), reference_error if reference_error > 0 else math.inf)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(times[ok].min() / 1.6, times[ok].max() * 1.6)
    ax.set_ylim(low / 2.5, errors[ok].max() * 2.5)
    target_is_reference = (
        target is not None
        and reference_error > 0.0
        and math.isclose(target, reference_error, rel_tol=1e-9)
    )
    if reference_error > 0.0:
        _reference_band(ax, reference_error, target_is_reference)
    if target is not None and not target_is_reference:
        ax.axhline(
            target,
            color="0.3",
            ls=":",
            lw=1,
            label=f"target: FiPy {FIPY_GRID} x {FIPY_GRID} error, {target:.1e}",
        )
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(families):
        groups.setdefault(name, []).append(i)
    markers = iter("osD^v<>phX*P8")
    colours: dict[str, Any] = {}
    for name, idx in groups.items():
        points = ax.scatter(
            times[idx], errors[idx], marker=next(markers, "o"), s=30, label=name, zorder=3
        )
        colours[name] = points.get_facecolor()[0]
    if front:
        steps_t, steps_e = _staircase(times[front], errors[front], ax.get_xlim()[1])
        ax.plot(steps_t, steps_e, color="k", lw=1.1, zorder=2)
        ax.scatter(
            times[front],
            errors[front],
            facecolors="none",
            edgecolors="k",
            s=90,
            lw=1.1,
            zorder=4,
            label="Pareto front (no run is both faster and more accurate)",
        )
    ax.set_xlabel("wall time of the run (s)")
    ax.set_ylabel(
        f"RMS error of T at t = {ANSWER_TIME:g} on the reference's cells (nondimensional)"
    )
    ax.grid(True, which="major", color="0.92", lw=0.6, zorder=0)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncols=3)
    named = labelled_points(times, errors, families)
    labels = [
        PointLabel(times[i], errors[i], point_name(rows[i]), colours[families[i]])
        for i in named
        if ok[i]
    ]
    caption = (
        "Run time against error, hot_blob (named: the Pareto front and each series' most "
        "accurate run)."
    )
    return save_figure(fig, out, caption, command, axis=ax, point_labels=labels)


def _reference_band(ax: Any, reference_error: float, is_target: bool) -> None:
    """The converged reference's own RMS error as a line, and the band below FLOOR_MARGIN
    times it, where the `resolved` rule counts no error as measured; each named on the axis
    and in the legend."""
    ax.axhspan(
        ax.get_ylim()[0],
        FLOOR_MARGIN * reference_error,
        color="0.9",
        zorder=0,
        label=f"not resolved: below {FLOOR_MARGIN:g}x the reference's own error",
    )
    ax.axhline(
        reference_error,
        color="0.45",
        ls="-.",
        lw=1,
        label=f"converged reference's own RMS error, {reference_error:.1e}",
    )
    words = dict(fontsize=7, color="0.3", ha="left", va="bottom")
    ax.text(
        0.01,
        0.02,
        f"below {FLOOR_MARGIN:g}x the converged reference's own error: not resolved",
        transform=ax.transAxes,
        **words,
    )
    ax.text(
        0.01,
        reference_error * 1.08,  # just above the line
        f"converged reference's own RMS error at t = {ANSWER_TIME:g}: {reference_error:.1e}"
        + (f" (the target: FiPy {FIPY_GRID} x {FIPY_GRID} is below it)" if is_target else ""),
        transform=ax.get_yaxis_transform(),  # x in axis fraction, y in data
        **words,
    )


def _staircase(times: Any, errors: Any, right: float) -> tuple[list[float], list[float]]:
    """The front as the edge of what it attains: from each front point right to the next
    one's time, then down to its error; after the last, right to `right`."""
    xs: list[float] = []
    ys: list[float] = []
    for k, (t, e) in enumerate(zip(times, errors)):
        xs += [float(t), float(times[k + 1]) if k + 1 < len(times) else right]
        ys += [float(e), float(e)]
    return xs, ys


def run_study(settings: StudySettings) -> StudyResult:
    study = study_start("mpsbench study pareto", settings)
    command, out_dir, quick = study.command, settings.out_dir, settings.quick
    p = conv.plan(quick)
    scene = study_scene(p.output_step)
    runs = conv.convergence_runs(p, scene)
    if not any(r.solver == "fipy" and r.grid == FIPY_GRID for r in runs):
        runs.append(grid_run(scene, "fipy", FIPY_GRID))
    for n in variant_counts(quick):
        for v in variants(quick):
            runs.append(mps_run(scene, n, "lattice", v.name, **v.changes))
    data = conv.collect(runs, p, study)
    rows = [r for r in data.rows if abs(r["time"] - ANSWER_TIME) < 1e-12]
    front = pareto_front([r["wall_time"] for r in rows], [r["rms_T"] for r in rows])
    target_row = next(
        (r for r in rows if r["solver"] == "fipy" and r["grid"] == FIPY_GRID and not r["variant"]),
        None,
    )
    result = answer(rows, data.orders, target_row)
    reference_error = reference_error_at(data.reference_error, ANSWER_TIME)
    # Below FLOOR_MARGIN x the converged reference's own error no error is resolved, so the
    # equal-error comparison starts no lower.
    resolvable = reference_error if math.isfinite(reference_error) else 0.0
    equal = equal_error(rows, FLOOR_MARGIN * max(resolvable, 0.0))
    figure = figure_pareto(
        rows,
        front,
        out_dir / "fig_pareto.png",
        command,
        result.get("target_error"),
        reference_error,
    )
    table = write_csv(
        out_dir / "pareto_runs.csv", [{**r, "on_front": i in front} for i, r in enumerate(rows)]
    )
    front_table = write_csv(out_dir / "pareto_front.csv", [rows[i] for i in front])
    run_seconds = sum(r["wall_time"] for r in rows if math.isfinite(r["wall_time"]))
    markdown = _markdown(rows, front, result, equal, data, command, quick)
    markdown += study.timing_note(run_seconds)
    numbers = {"front": [rows[i]["run"] for i in front], "answer": result, "equal_error": equal}
    # The grid runs' times and errors, so that the report can set the MPS answer against
    # the cheapest run of each grid solver at the same error.
    numbers["grid_runs"] = [
        {k: r[k] for k in ("run", "solver", "grid", "wall_time", "rms_T")}
        for r in rows
        if r["solver"] != "mps"
    ]
    return StudyResult("pareto", markdown, [figure], [table, front_table], numbers)


def _equal_error_line(equal: dict[str, Any]) -> str:
    """The answer's line on the wall-time ratio at equal error (`equal_error`)."""
    return (
        "- Wall time at equal error, measured here (each family's Pareto front, log time "
        "piecewise linear in log error between its runs, read at the low and high end and the "
        f"geometric middle of the errors both fronts span, never beyond a front; {BEST_FAMILY}: "
        "its runs of every arrangement, errors at the particles; a grid solver: all its "
        "grids, errors on the reference's cells): "
        + "; ".join(equal_error_text(e) for e in equal.values())
        + "."
    )


def _answer_lines(result: dict, equal: dict[str, Any]) -> list[str]:
    target = result["target"]
    if target is None:
        return [
            f"- FiPy {FIPY_GRID} x {FIPY_GRID} did not finish: no target error to match.",
            _equal_error_line(equal),
        ]
    lines = [
        f"- Target: FiPy at {FIPY_GRID} x {FIPY_GRID} has RMS error {target['rms_T']:.2e} at "
        f"t = {ANSWER_TIME:g} against the converged reference and took "
        f"{target['wall_time']:.1f} s. MPS errors here are taken at the particles (the "
        "reference sampled at each fluid particle; the lower-floor measure, see the "
        "convergence study), and each fit is that series' at-particles order in N."
    ]
    if not result["target_resolved"]:
        lines.append(
            f"  That is not above {FLOOR_MARGIN:g}x the converged reference's own "
            f"estimated error ({target['reference_error_rms']:.1e}), so FiPy's error is not "
            f"resolved by this reference; the target used is {result['target_error']:.1e} "
            "(the larger of the two), a bound that favours MPS."
        )
    fipy_time = target["wall_time"]
    for entry in result["arrangements"].values():
        if entry["kind"] == "measured":
            lines.append(
                f"- {entry['name']}: matched at N = {entry['particles']:,} in "
                f"{entry['wall_time']:.1f} s ({entry['wall_time'] / fipy_time:.2f}x FiPy's time)."
            )
        elif entry["kind"] == "extrapolated":
            lines.append(
                f"- {entry['name']}: not reached up to N = {entry['largest_n']:,} (best "
                f"{entry['best_error']:.2e}). **Extrapolation** from the fitted error slope "
                f"{entry['error_slope']:.2f} in N and wall time ~ N^{entry['time_slope']:.2f} "
                f"(fitted to N = {_counts(entry)}): "
                f"N ~ {entry['particles']:.3g}, about {entry['wall_time']:.3g} s "
                f"({entry['wall_time'] / fipy_time:.3g}x FiPy's time)."
            )
        else:
            lines.append(
                f"- {entry['name']}: not reached (best {entry['best_error']:.2e}); "
                f"{entry['reason']}."
            )
    lines.append(_equal_error_line(equal))
    return lines


def _markdown(
    rows: list[dict[str, Any]],
    front: list[int],
    result: dict,
    equal: dict[str, Any],
    data: conv.ConvergenceData,
    command: str,
    quick: bool,
) -> str:
    names = ", ".join(v.name for v in variants(quick))
    lines = [
        "## Run time against error (hot_blob)",
        "",
        f"Every run of the convergence study, FiPy at {FIPY_GRID} x {FIPY_GRID}, and MPS option "
        f"variants at N = {format_counts(variant_counts(quick))} (lattice; one "
        f"change each from the defaults: {names}), as wall time against the RMS error of T at "
        f"t = {ANSWER_TIME:g} against the grid-converged reference ({METHOD} interpolation "
        "for MPS). Wall times are of this loaded 2-core machine, two runs at a time; Numba "
        "compilation is not in them (each pool worker compiles before its first run).",
        "",
    ]
    if len(PPE_SOURCES) == 1:
        lines += [
            f"Note: only one PPE source is implemented ({next(iter(PPE_SOURCES))}), so the "
            "PPE source option has no variant to compare.",
            "",
        ]
    lines += ["**How much MPS to match FiPy at 200 x 200?**", "", *_answer_lines(result, equal), ""]
    lines += [
        "Pareto front (no other run is both faster and more accurate):",
        "",
        "| run | wall s | RMS error | steps |",
        "|---|---|---|---|",
    ]
    for i in front:
        r = rows[i]
        lines.append(f"| {r['run']} | {r['wall_time']:.1f} | {r['rms_T']:.2e} | {r['steps']} |")
    lines += ["", "All runs:", "", "| run | wall s | RMS error | on front |", "|---|---|---|---|"]
    for i, r in enumerate(rows):
        lines.append(
            f"| {r['run']} | {r['wall_time']:.1f} | {r['rms_T']:.2e} | "
            f"{'yes' if i in front else ''} |"
        )
    lines += failed_runs_block(data.failed)
    lines += figures_and_tables(
        {"Run time against error": "fig_pareto.png"},
        ["pareto_runs.csv", "pareto_front.csv"],
        command,
    )
    return "\n".join(lines)
