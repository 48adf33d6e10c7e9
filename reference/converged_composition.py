"""The grid-converged reference for `rayleigh_taylor`: projection runs on a ladder of grids,
the composition measures of each level and how they converge.

`make_converged_rayleigh_taylor` runs the projection solver at three levels (default 64,
128, 256 cells per unit length, each twice the last: 59 x 64, 117 x 128, 234 x 256 cells,
so the x spacing halves to within 0.9 %), measures every level with
`reference.composition_measures`, and writes one grid run file on the coarsest level's grid:

- `vrms_levels(level, t_diag)`: every level's vrms; the file's own diagnostics (`vrms`, ...)
  are the finest level's.
- `C`: the finest level's C at the snapshot times on the comparison points (the coarsest
  level's cell centres, bilinear); `C_levels(level, time, y, x)` every level's there, and
  `C_initial_floor(level)` each level's own L1 error on the exact initial field there.
- Scalars, over the dimension `scalar` (names such as `first_max_vrms`, `light_volume_t500`;
  coordinates `scalar_measure` and `scalar_time`, NaN for those of the whole series):
  `scalar_levels(scalar, level)` the value at each level, `scalar_observed_order`,
  `scalar_richardson`, `scalar_error_estimate` (of the finest level) and
  `scalar_relative_error_estimate` (that over |f3|), `scalar_finest_relative_difference`
  (|f2 - f3| / |f3|: how far the two finest levels agree, whatever the order), and
  `scalar_status`.
  Vrms maxima, growth rate, light volume, mixed area and interface length are measured on
  each level's own grid; `l1_from_finest_t*` is each level's L1 difference from the finest
  level on the comparison points (the finest's own is 0).

For a scalar with values f1, f2, f3 (coarse to fine):

    p = log2(|f1 - f2| / |f2 - f3|);  f_richardson = f3 - (f2 - f3) / (2^p - 1),
    error estimate of f3 = |f2 - f3| / (2^p - 1),

given when p is finite and > 0: status "converging", or STATUS_OSCILLATING when f1 - f2
and f2 - f3 differ in sign (the estimate then assumes more than the levels show). Otherwise
the status says "not converged" and why (differences that do not shrink, a value missing at
a level). With three levels the order says whether the differences shrink, not that they
are in the asymptotic range: a large relative error estimate says they are not (the sharp
interface's second vrms maximum: p = 0.84, error estimate 72 % of the value). For
`l1_from_finest_*`, f3 = 0 by construction: p is that of the level differences and the
error estimate that of the finest level's C in L1; no extrapolated value is given.
"""

from __future__ import annotations

import json
import math
import time as wallclock
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import xarray as xr

from mps.io import grid_dataset, read_run, write_run
from mps.scene import load_scene
from reference import composition_measures as measures
from reference.converged import ConvergedReferenceError, _check_levels
from reference.projection import run_projection

SCENE_NAME = "rayleigh_taylor"
DEFAULT_LEVELS = (64, 128, 256)
DEFAULT_SNAPSHOT_TIMES = (100.0, 200.0, 300.0, 500.0, 1000.0, 2000.0)
# Where the CLI keeps the reference (a cache: runs/ is not committed).
DEFAULT_RAYLEIGH_TAYLOR_PATH = Path("runs") / "reference" / "converged_rayleigh_taylor.nc"
REFERENCE_KIND = "grid-converged composition"

SERIES_SCALARS = (
    "first_max_vrms",
    "first_max_time",
    "second_max_vrms",
    "second_max_time",
    "growth_rate",
)
SNAPSHOT_MEASURES = ("light_volume", "mixed_area", "interface_length", "l1_from_finest")
STATUS_CONVERGING = "converging"
STATUS_OSCILLATING = "converging, oscillating: the level differences change sign"


def snapshot_scalar_name(measure: str, time: float) -> str:
    """The scalar's name of `measure` at snapshot `time`, e.g. light_volume_t500."""
    return f"{measure}_t{time:g}"


def _snapshot_times(snapshot_times: Sequence[float], end_time: float) -> list[float]:
    if not (math.isfinite(end_time) and end_time > 0.0):
        raise ConvergedReferenceError(f"end_time = {end_time}: must be a finite time > 0")
    if end_time < measures.GROWTH_WINDOW[1]:
        raise ConvergedReferenceError(
            f"end_time = {end_time}: must reach the end of the growth-rate window, "
            f"t = {measures.GROWTH_WINDOW[1]:g}"
        )
    times = sorted(float(t) for t in snapshot_times if float(t) <= end_time)
    if not times or times[0] <= 0.0:
        raise ConvergedReferenceError(
            f"snapshot_times = {tuple(snapshot_times)} with end_time = {end_time}: need at "
            "least one snapshot time in (0, end_time]"
        )
    return times


def _series_scalars(t: np.ndarray, vrms: np.ndarray) -> dict[str, float]:
    maxima = measures.vrms_maxima(t, vrms)
    out = {}
    for k, label in enumerate(("first", "second")):
        peak = maxima[k] if len(maxima) > k else None
        out[f"{label}_max_vrms"] = peak.value if peak else math.nan
        out[f"{label}_max_time"] = peak.time if peak else math.nan
    out["growth_rate"] = measures.growth_rate(t, vrms)
    return out


def convergence_of(values: Sequence[float], extrapolate: bool = True) -> dict[str, object]:
    """Observed order, Richardson value, error estimate of the finest and status of a
    scalar from its values on three levels (coarse to fine, each twice the last)."""
    f1, f2, f3 = (float(v) for v in values)
    out: dict[str, object] = {
        "order": math.nan,
        "richardson": math.nan,
        "error": math.nan,
        "relative_error": math.nan,
        "finest_relative_difference": math.nan,
    }
    if not all(math.isfinite(v) for v in (f1, f2, f3)):
        out["status"] = "not converged: missing at a level"
        return out
    d_coarse, d_fine = f1 - f2, f2 - f3
    if f3 != 0.0:
        out["finest_relative_difference"] = abs(d_fine) / abs(f3)
    if d_fine == 0.0:
        out["status"] = "not converged: the finer levels agree exactly (no order)"
        return out
    if d_coarse == 0.0:
        out["status"] = "not converged: the coarser levels agree exactly (no order)"
        return out
    order = math.log2(abs(d_coarse) / abs(d_fine))
    out["order"] = order
    if order <= 0.0:
        out["status"] = "not converged: the level differences do not shrink (p <= 0)"
        return out
    factor = 2.0**order - 1.0
    out["error"] = abs(d_fine) / factor
    if f3 != 0.0:
        out["relative_error"] = out["error"] / abs(f3)
    if extrapolate:
        out["richardson"] = f3 - d_fine / factor
    same_sign = (d_coarse > 0.0) == (d_fine > 0.0)
    out["status"] = STATUS_CONVERGING if same_sign else STATUS_OSCILLATING
    return out


def make_converged_rayleigh_taylor(
    path: Path,
    levels: Sequence[int] = DEFAULT_LEVELS,
    end_time: float = 2000.0,
    snapshot_times: Sequence[float] = DEFAULT_SNAPSHOT_TIMES,
    smoothing: float = 0.0,
    progress: bool = False,
) -> Path:
    """Run the ladder to `end_time`, measure every level, write one grid run file at `path`.

    `smoothing` is the half-width of the initial interface's smoothing band (the scene's
    composition region key; 0: sharp). Snapshot times after `end_time` are dropped.
    """
    levels = _check_levels(levels)
    if not (math.isfinite(smoothing) and smoothing >= 0.0):
        raise ConvergedReferenceError(f"smoothing = {smoothing}: must be >= 0 (0: sharp)")
    times = _snapshot_times(snapshot_times, float(end_time))
    overrides = [f"time.end={float(end_time)!r}", f"time.outputs={[0.0, *times]!r}"]
    if smoothing > 0.0:
        overrides.append(f"composition.0.region.smoothing={float(smoothing)!r}")
    scene = load_scene(SCENE_NAME, overrides)

    runs, wall_times = [], []
    for n in levels:
        start = wallclock.perf_counter()
        runs.append(run_projection(scene, n, progress=progress))
        wall_times.append(wallclock.perf_counter() - start)
    coarse, finest = runs[0], runs[-1]
    for n, run in zip(levels, runs):
        if not np.array_equal(run.t_diag.values, coarse.t_diag.values):
            raise ConvergedReferenceError(
                f"level {n}: diagnostics at other times than level {levels[0]}'s "
                "(the scene's diagnostics_interval should fix them)"
            )
    x, y = coarse.x.values, coarse.y.values
    area = measures.points_cell_area(x, y)

    C_levels, floors = [], []
    series: dict[str, list[float]] = {name: [] for name in SERIES_SCALARS}
    snapshot: dict[str, list[float]] = {}
    for run in runs:
        C0 = measures.grid_to_points(run.C.sel(time=0.0).values, run.x, run.y, x, y)
        floors.append(measures.initial_floor(C0, x, y, scene))
        C = run.C.sel(time=times).values
        C_levels.append(measures.grid_to_points(C, run.x, run.y, x, y))
        for name, value in _series_scalars(run.t_diag.values, run.vrms.values).items():
            series[name].append(value)
        own_area = measures.points_cell_area(run.x.values, run.y.values)
        for k, t in enumerate(times):
            values = {
                "light_volume": measures.light_volume(C[k], own_area),
                "mixed_area": measures.mixed_area(C[k], own_area),
                "interface_length": measures.interface_length(C[k], run.x.values, run.y.values),
            }
            for measure, value in values.items():
                snapshot.setdefault(snapshot_scalar_name(measure, t), []).append(value)
    for k, t in enumerate(times):
        snapshot[snapshot_scalar_name("l1_from_finest", t)] = [
            measures.l1_difference(level_C[k], C_levels[-1][k], area) for level_C in C_levels
        ]

    names, measure_of, time_of = [], [], []
    for name in SERIES_SCALARS:
        names.append(name)
        measure_of.append(name)
        time_of.append(math.nan)
    for measure in SNAPSHOT_MEASURES:
        for t in times:
            names.append(snapshot_scalar_name(measure, t))
            measure_of.append(measure)
            time_of.append(t)
    table = {**series, **snapshot}
    values = np.array([table[name] for name in names], dtype=np.float64)
    convergence = [
        convergence_of(row, extrapolate=measure != "l1_from_finest")
        for row, measure in zip(values, measure_of)
    ]

    ds = grid_dataset(
        scene=scene,
        solver="projection",
        options={
            **json.loads(finest.attrs["options"]),
            "levels": levels,
            "smoothing": float(smoothing),
            "snapshot_times": times,
            "growth_window": list(measures.GROWTH_WINDOW),
            "vrms_peak_prominence": measures.VRMS_PEAK_PROMINENCE,
        },
        times=np.asarray(times),
        x=x,
        y=y,
        fields={"C": C_levels[-1]},
        t_diag=finest.t_diag.values,
        diagnostics={
            name: finest[name].values
            for name in finest.data_vars
            if finest[name].dims == ("t_diag",)
        },
        timings={f"level_{n}": seconds for n, seconds in zip(levels, wall_times)},
        extra_attrs={
            "reference": REFERENCE_KIND,
            "levels": json.dumps(levels),
            "smoothing": float(smoothing),
            "comparison_points": f"cell centres of the coarsest level ({levels[0]}), finer "
            "levels bilinear there (reference.composition_measures.grid_to_points)",
            "fields": f"C: finest level ({levels[-1]}) on the comparison points",
            "convergence": "p = log2(|f1 - f2| / |f2 - f3|); Richardson and error estimate "
            "where p is finite and > 0",
            **{f"steps_level_{n}": int(r.attrs["steps"]) for n, r in zip(levels, runs)},
        },
    )
    ds = ds.assign_coords(
        level=("level", np.asarray(levels)),
        scalar=("scalar", np.array(names, dtype=object)),
        scalar_measure=("scalar", np.array(measure_of, dtype=object)),
        scalar_time=("scalar", np.asarray(time_of)),
    )
    ds["vrms_levels"] = xr.Variable(
        ("level", "t_diag"),
        np.stack([r.vrms.values for r in runs]),
        {"long_name": "vrms of each level"},
    )
    ds["C_levels"] = xr.Variable(
        ("level", "time", "y", "x"),
        np.stack(C_levels),
        {"long_name": "C of each level on the comparison points"},
    )
    ds["C_initial_floor"] = xr.Variable(
        ("level",),
        np.asarray(floors),
        {"long_name": "L1 of each level's initial C on the comparison points - exact C0"},
    )
    ds["wall_time"] = xr.Variable(
        ("level",), np.asarray(wall_times), {"long_name": "wall time of each level's run (s)"}
    )
    ds["scalar_levels"] = xr.Variable(("scalar", "level"), values)
    for name, key, long_name in (
        ("scalar_observed_order", "order", "observed order p"),
        ("scalar_richardson", "richardson", "Richardson-extrapolated value"),
        ("scalar_error_estimate", "error", "estimated |error| of the finest level"),
        ("scalar_relative_error_estimate", "relative_error", "scalar_error_estimate / |f3|"),
        (
            "scalar_finest_relative_difference",
            "finest_relative_difference",
            "|f2 - f3| / |f3| of the two finest levels",
        ),
    ):
        ds[name] = xr.Variable(
            ("scalar",), np.array([c[key] for c in convergence]), {"long_name": long_name}
        )
    ds["scalar_status"] = xr.Variable(
        ("scalar",), np.array([c["status"] for c in convergence], dtype=object)
    )
    return write_run(ds, Path(path))


def load_converged_rayleigh_taylor(path: Path) -> xr.Dataset:
    """Read a reference written by `make_converged_rayleigh_taylor` (checks that it is one)."""
    ds = read_run(path)
    if ds.attrs.get("reference") != REFERENCE_KIND or "scalar_levels" not in ds:
        raise ConvergedReferenceError(
            f"{str(path)!r} is a run file but not a grid-converged rayleigh_taylor reference "
            "(make one with reference.converged_composition.make_converged_rayleigh_taylor)"
        )
    return ds


def _cell(value: float, width: int, spec: str) -> str:
    """One number of the table, right-aligned; "-" where there is none (NaN)."""
    value = float(value)
    return f"{'-':>{width}s}" if math.isnan(value) else f"{value:{width}{spec}}"


def scalar_table(ds: xr.Dataset) -> str:
    """The scalars of a reference as a text table: per-level values, p, Richardson value,
    error estimate of the finest level (absolute and relative), the two finest levels'
    relative difference, and the status."""
    levels = [int(n) for n in ds.level.values]
    head = (
        f"{'scalar':23s}"
        + "".join(f"{n:>12d}" for n in levels)
        + f"{'p':>7s}{'Richardson':>12s}{'est. error':>11s}{'rel.':>8s}{'f2~f3':>8s}  status"
    )
    rows = [head]
    for k, name in enumerate(ds.scalar.values):
        row = ds.scalar_levels.values[k]
        rows.append(
            f"{str(name):23s}"
            + "".join(f"{v:12.6g}" for v in row)
            + _cell(ds.scalar_observed_order.values[k], 7, ".2f")
            + _cell(ds.scalar_richardson.values[k], 12, ".6g")
            + _cell(ds.scalar_error_estimate.values[k], 11, ".3g")
            + _cell(ds.scalar_relative_error_estimate.values[k], 8, ".1%")
            + _cell(ds.scalar_finest_relative_difference.values[k], 8, ".2%")
            + f"  {ds.scalar_status.values[k]}"
        )
    rows.append(
        "wall time (s): "
        + ", ".join(f"{n}: {s:.1f}" for n, s in zip(levels, ds.wall_time.values))
        + "; initial C floor (L1): "
        + ", ".join(f"{n}: {f:.3g}" for n, f in zip(levels, ds.C_initial_floor.values))
    )
    return "\n".join(rows)
