"""The grid-converged reference for `hot_blob`: projection runs on a ladder of grids.

`make_converged_reference` runs the projection solver at each level (default
200, 400, 800 cells per unit length, each twice the last), brings every level
to the coarsest level's cell centres, and estimates the error of the finest
level by Richardson extrapolation at every output time:

    d_coarse = f_1 - f_2,  d_fine = f_2 - f_3 (levels 1 < 2 < 3, on the coarse grid)
    observed order p = log2(rms(d_coarse) / rms(d_fine))
    error of f_3 ~ |d_fine| / (2^p - 1);   extrapolated f = f_3 - d_fine / (2^p - 1).

Finer levels are brought to the coarse cell centres by 4-point (cubic)
Lagrange interpolation in each direction (error O(h_fine^4), negligible
next to the O(h^2) differences it measures). Block means (2 x 2, 4 x 4) are
available as `restriction="block_mean"`, but a block mean is a cell average,
not a point value: it differs from the coarse cell-centre value by
O(H_coarse^2) with a constant that depends on the block size, which pollutes
the observed order (measured: see `comparisons/bench_reference.py` output and the report).

The file is a grid run on the coarsest level's grid: `T`, `u`, `v`, `p` are
the finest level's fields there, `T_richardson` the extrapolated temperature,
`T_error_estimate` the pointwise estimate of the error of `T`, and
`T_levels(level, time, y, x)` every level's temperature; per output time
`T_observed_order`, `T_error_rms`, `T_error_max`.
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
from mps.scene import Scene, load_scene
from reference.projection import run_projection

RESTRICTIONS = ("cubic", "block_mean")
# Where the CLI and the benchmark keep the reference (a cache: runs/ is not committed).
DEFAULT_REFERENCE_PATH = Path("runs") / "reference" / "converged_hot_blob.nc"
QUICK_REFERENCE_PATH = Path("runs") / "reference" / "converged_hot_blob_quick.nc"


class ConvergedReferenceError(ValueError):
    """Bad levels or restriction for the converged reference."""


def interpolation_matrix(x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
    """Matrix of 4-point Lagrange interpolation from points x_from to x_to (1-D).

    The four nearest source points are used, shifted inwards at the ends, so
    the interpolation is exact for cubics everywhere.
    """
    x_from = np.asarray(x_from, dtype=np.float64)
    x_to = np.asarray(x_to, dtype=np.float64)
    n = x_from.size
    if n < 4:
        raise ConvergedReferenceError(f"interpolation needs >= 4 source points, got {n}")
    right = np.searchsorted(x_from, x_to)  # first source point >= target
    first = np.clip(right - 2, 0, n - 4)
    matrix = np.zeros((x_to.size, n))
    for row, (start, target) in enumerate(zip(first, x_to)):
        nodes = x_from[start : start + 4]
        for k in range(4):
            others = np.delete(nodes, k)
            matrix[row, start + k] = np.prod((target - others) / (nodes[k] - others))
    return matrix


def restrict(
    field: np.ndarray,
    x_from: np.ndarray,
    y_from: np.ndarray,
    x_to: np.ndarray,
    y_to: np.ndarray,
    restriction: str = "cubic",
) -> np.ndarray:
    """Bring a cell-centred field (..., ny, nx) onto the cell centres (y_to, x_to)."""
    if restriction not in RESTRICTIONS:
        raise ConvergedReferenceError(
            f"restriction = {restriction!r}: allowed: {', '.join(RESTRICTIONS)}"
        )
    field = np.asarray(field, dtype=np.float64)
    if restriction == "block_mean":
        fx, fy = x_from.size // x_to.size, y_from.size // y_to.size
        if fx * x_to.size != x_from.size or fy * y_to.size != y_from.size:
            raise ConvergedReferenceError(
                f"restriction = 'block_mean' needs whole blocks: {x_from.size} x {y_from.size}"
                f" cells onto {x_to.size} x {y_to.size}"
            )
        shape = field.shape[:-2] + (y_to.size, fy, x_to.size, fx)
        return field.reshape(shape).mean(axis=(-3, -1))
    rx = interpolation_matrix(x_from, x_to)
    ry = interpolation_matrix(y_from, y_to)
    return np.einsum("ij,...jk,lk->...il", ry, field, rx, optimize=True)


def restrict_run(ds: xr.Dataset, to: xr.Dataset, name: str = "T", restriction: str = "cubic"):
    """Field `name` of grid run `ds` on the cell centres of grid run (or dataset) `to`."""
    return restrict(
        ds[name].values, ds.x.values, ds.y.values, to.x.values, to.y.values, restriction
    )


def difference_on_coarser(
    run: xr.Dataset,
    reference: xr.Dataset,
    time: float,
    name: str = "T",
    restriction: str = "cubic",
    reference_name: str | None = None,
) -> np.ndarray:
    """run[name] - reference[reference_name or name] at `time`, on the coarser grid."""
    a = run[name].sel(time=time, method="nearest")
    b = reference[reference_name or name].sel(time=time, method="nearest")
    for ds, picked in ((run, a), (reference, b)):
        if abs(float(picked.time) - time) > 1e-9 * max(1.0, abs(time)):
            raise ConvergedReferenceError(
                f"time = {time}: not an output time of {ds.attrs.get('solver', 'the run')} "
                f"(outputs {ds.time.values.tolist()})"
            )
    if a.x.size <= b.x.size:
        coarse_a = a.values
        coarse_b = restrict(b.values, b.x.values, b.y.values, a.x.values, a.y.values, restriction)
    else:
        coarse_a = restrict(a.values, a.x.values, a.y.values, b.x.values, b.y.values, restriction)
        coarse_b = b.values
    return coarse_a - coarse_b


def error_against_reference(
    run: xr.Dataset,
    reference: xr.Dataset,
    time: float,
    name: str = "T",
    reference_name: str | None = None,
) -> dict[str, float]:
    """RMS and max of run - reference at `time`, on the coarser of the two grids.

    `reference_name` picks the reference field, e.g. "T_richardson" (default: `name`).
    """
    diff = difference_on_coarser(run, reference, time, name, reference_name=reference_name)
    return {"rms": float(np.sqrt(np.mean(diff**2))), "max": float(np.max(np.abs(diff)))}


def _check_levels(levels: Sequence[int]) -> list[int]:
    levels = [int(n) for n in levels]
    if len(levels) != 3 or any(b != 2 * a for a, b in zip(levels, levels[1:])):
        raise ConvergedReferenceError(
            f"levels = {tuple(levels)}: need three grids, each twice the last, e.g. (200, 400, 800)"
        )
    if levels[0] < 8:
        raise ConvergedReferenceError(f"levels = {tuple(levels)}: the coarsest must be >= 8")
    return levels


def make_converged_reference(
    out_path: Path,
    levels: Sequence[int] = (200, 400, 800),
    progress: bool = True,
    *,
    scene: Scene | None = None,
    restriction: str = "cubic",
    options: dict | None = None,
) -> Path:
    """Run the ladder, estimate the finest level's error, write one grid run file."""
    levels = _check_levels(levels)
    if restriction not in RESTRICTIONS:
        raise ConvergedReferenceError(
            f"restriction = {restriction!r}: allowed: {', '.join(RESTRICTIONS)}"
        )
    scene = scene if scene is not None else load_scene("hot_blob")
    runs = []
    wall_times = {}
    for n in levels:
        start = wallclock.perf_counter()
        runs.append(run_projection(scene, n, progress=progress, options=options))
        wall_times[n] = wallclock.perf_counter() - start
    coarse, finest = runs[0], runs[-1]
    on_coarse = {
        name: [restrict_run(r, coarse, name, restriction) for r in runs]
        for name in ("T", "u", "v", "p")
    }
    T1, T2, T3 = on_coarse["T"]
    d_coarse, d_fine = T1 - T2, T2 - T3
    ntime = coarse.time.size
    order = np.full(ntime, np.nan)
    error_rms = np.zeros(ntime)
    error_max = np.zeros(ntime)
    estimate = np.zeros_like(T3)
    extrapolated = T3.copy()
    for k in range(ntime):
        rms_coarse = float(np.sqrt(np.mean(d_coarse[k] ** 2)))
        rms_fine = float(np.sqrt(np.mean(d_fine[k] ** 2)))
        if float(coarse.time[k]) == 0.0 or rms_fine == 0.0:
            # The initial condition is exact on every level: no solver error to estimate
            # (the level differences there are the restriction's own error).
            continue
        order[k] = math.log2(rms_coarse / rms_fine)
        factor = 2.0 ** order[k] - 1.0
        estimate[k] = np.abs(d_fine[k]) / factor
        extrapolated[k] = T3[k] - d_fine[k] / factor
        error_rms[k] = float(np.sqrt(np.mean(estimate[k] ** 2)))
        error_max[k] = float(np.max(estimate[k]))

    ds = grid_dataset(
        scene=scene,
        solver="projection",
        options={
            **json.loads(finest.attrs["options"]),
            "levels": levels,
            "restriction": restriction,
        },
        times=coarse.time.values,
        x=coarse.x.values,
        y=coarse.y.values,
        fields={name: values[-1] for name, values in on_coarse.items()},
        t_diag=finest.t_diag.values,
        diagnostics={
            name: finest[name].values
            for name in finest.data_vars
            if finest[name].dims == ("t_diag",)
        },
        timings={f"level_{n}": wall_times[n] for n in levels},
        extra_attrs={
            "reference": "grid-converged",
            "levels": json.dumps(levels),
            "restriction": restriction,
            "fields": f"finest level ({levels[-1]}) restricted to the {levels[0]} grid; "
            "T_richardson is the Richardson-extrapolated temperature",
            **{
                f"wall_time_solve_level_{n}": float(r.attrs["wall_time_solve"])
                for n, r in zip(levels, runs)
            },
            **{f"steps_level_{n}": int(r.attrs["steps"]) for n, r in zip(levels, runs)},
        },
    )
    dims = ("time", "y", "x")
    ds["T_richardson"] = xr.Variable(dims, extrapolated, {"long_name": "Richardson-extrapolated T"})
    ds["T_error_estimate"] = xr.Variable(
        dims, estimate, {"long_name": f"estimated |error| of T (level {levels[-1]})"}
    )
    ds["T_levels"] = xr.Variable(
        ("level",) + dims,
        np.stack(on_coarse["T"]),
        {"long_name": "T of each level on the coarsest grid"},
    )
    ds = ds.assign_coords(level=("level", np.asarray(levels)))
    ds["T_observed_order"] = xr.Variable(("time",), order)
    ds["T_error_rms"] = xr.Variable(("time",), error_rms)
    ds["T_error_max"] = xr.Variable(("time",), error_max)
    ds["T_level_difference_rms"] = xr.Variable(
        ("time", "pair"),
        np.stack(
            [np.sqrt(np.mean(d_coarse**2, axis=(1, 2))), np.sqrt(np.mean(d_fine**2, axis=(1, 2)))],
            axis=1,
        ),
        {"long_name": "rms of T(level k) - T(level k+1) on the coarsest grid"},
    )
    ds = ds.assign_coords(pair=("pair", [f"{levels[0]}-{levels[1]}", f"{levels[1]}-{levels[2]}"]))
    return write_run(ds, Path(out_path))


def load_converged_reference(path: Path) -> xr.Dataset:
    """Read a reference written by `make_converged_reference` (checks that it is one)."""
    ds = read_run(path)
    if ds.attrs.get("reference") != "grid-converged" or "T_richardson" not in ds:
        raise ConvergedReferenceError(
            f"{str(path)!r} is a run file but not a grid-converged reference "
            "(make one with reference.converged.make_converged_reference)"
        )
    return ds
