"""How far a run's field is from a grid reference's, compared on cells.

Comparisons against a reference grid run (`field_mismatch`) put both fields on
one grid first: the reference is block-averaged when it is finer by an integer
factor (its cells tile the coarser cells exactly), and interpolated bilinearly
otherwise; the result says which ("comparison"). `mismatch_over_time` brings a particle
run onto cells by one of `comparisons.interpolate`'s methods first, and records that
method's own error (its interpolation floor). The opposite direction, sampling the
reference at the particles, is `comparisons.at_particles`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import xarray as xr
from scipy.interpolate import RegularGridInterpolator

from comparisons.interpolate import (
    ARRANGEMENTS,
    interpolation_floor,
    particle_run_to_grid,
    particle_spacing,
    time_index,
)
from comparisons.metrics import MetricError, cell_field, uniform_cells
from mps.io import KIND_FLUID, options_of, scene_of

# --------------------------------------------------------------------------- differences


def _same_shape(a: Any, b: Any) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise MetricError(f"a, b: shapes {a.shape} and {b.shape}; must be equal (same grid)")
    if a.size == 0:
        raise MetricError("a, b: empty arrays")
    return a, b


def rms_difference(a: Any, b: Any) -> float:
    """sqrt(mean((a - b)^2)) over all cells of two fields on the same grid."""
    a, b = _same_shape(a, b)
    d = a - b
    return float(np.sqrt(np.mean(d * d)))


def max_difference(a: Any, b: Any) -> float:
    """max |a - b| over all cells of two fields on the same grid."""
    a, b = _same_shape(a, b)
    return float(np.max(np.abs(a - b)))


# --------------------------------------------------------------------------- grid matching


def _integer_factor(fine: int, coarse: int) -> int | None:
    return fine // coarse if fine % coarse == 0 and fine > coarse else None


def reference_on_grid(
    reference: np.ndarray, ref_x: np.ndarray, ref_y: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, str]:
    """A reference field (ny_ref, nx_ref) on the cell centres x, y, and how it was put there.

    Same grid: as is. Finer by integer factors kx, ky over the same box: the
    mean of each kx x ky block (exact cell averages of the fine field).
    Otherwise: bilinear interpolation between reference cell centres (linear
    extrapolation in the half cell next to each wall).
    """
    reference, ref_x, ref_y = cell_field(reference, ref_x, ref_y, "reference")
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if (
        ref_x.size == x.size
        and ref_y.size == y.size
        and np.allclose(ref_x, x)
        and np.allclose(ref_y, y)
    ):
        return reference, "same grid"
    kx, ky = _integer_factor(ref_x.size, x.size), _integer_factor(ref_y.size, y.size)
    if kx and ky:
        x0, dx = uniform_cells(x)
        y0, dy = uniform_cells(y)
        rx0, rdx = uniform_cells(ref_x)
        ry0, rdy = uniform_cells(ref_y)
        same_box = np.isclose(x0, rx0, atol=1e-9 * dx) and np.isclose(y0, ry0, atol=1e-9 * dy)
        if same_box and np.isclose(dx, kx * rdx) and np.isclose(dy, ky * rdy):
            blocks = reference.reshape(y.size, ky, x.size, kx)
            return blocks.mean(axis=(1, 3)), f"block average {kx} x {ky}"
    interpolator = RegularGridInterpolator(
        (ref_y, ref_x), reference, method="linear", bounds_error=False, fill_value=None
    )
    gy, gx = np.meshgrid(y, x, indexing="ij")
    return interpolator(np.column_stack((gy.ravel(), gx.ravel()))).reshape(y.size, x.size), (
        "bilinear"
    )


def _reference_fields(reference_ds: xr.Dataset, time: float) -> dict[str, np.ndarray]:
    if reference_ds.attrs.get("layout") != "grid":
        raise MetricError(
            f"reference_ds: layout = {reference_ds.attrs.get('layout')!r}; must be a grid run"
        )
    index = time_index(reference_ds["time"].values, float(time), "time")
    out = {"T": reference_ds["T"].values[index]}
    if "u" in reference_ds and "v" in reference_ds:
        out["speed"] = np.hypot(reference_ds["u"].values[index], reference_ds["v"].values[index])
    return out


def field_mismatch(
    run_grid_T: xr.DataArray,
    reference_ds: xr.Dataset,
    time: float,
    *,
    run_grid_speed: xr.DataArray | None = None,
) -> dict[str, Any]:
    """RMS and max difference of T (and of speed |u|) of a gridded run against a reference.

    `run_grid_T` (and `run_grid_speed`) have dims (y, x) or (time, y, x) with
    coordinates; with a time dimension the entry at `time` is used. The
    reference grid run is put on the run's grid by `reference_on_grid`.
    Returns rms_T, max_T (and rms_speed, max_speed) and "comparison".
    """
    ref = _reference_fields(reference_ds, time)
    out: dict[str, Any] = {"time": float(time)}
    pairs = [("T", run_grid_T)]
    if run_grid_speed is not None:
        if "speed" not in ref:
            raise MetricError("reference_ds: has no u, v, so speed cannot be compared")
        pairs.append(("speed", run_grid_speed))
    for name, run_field in pairs:
        if "time" in run_field.dims:
            run_field = run_field.isel(
                time=time_index(run_field["time"].values, float(time), f"{name} time")
            )
        if run_field.dims != ("y", "x"):
            raise MetricError(f"run grid {name}: dims {run_field.dims}; must be (y, x)")
        ref_values, how = reference_on_grid(
            ref[name],
            reference_ds["x"].values,
            reference_ds["y"].values,
            run_field["x"].values,
            run_field["y"].values,
        )
        out[f"rms_{name}"] = rms_difference(run_field.values, ref_values)
        out[f"max_{name}"] = max_difference(run_field.values, ref_values)
        out["comparison"] = how
    return out


# --------------------------------------------------------------------------- over time


def common_times(a: xr.Dataset, b: xr.Dataset) -> np.ndarray:
    """Output times stored in both runs (to 1e-9 relative)."""
    ta, tb = a["time"].values, b["time"].values
    keep = [t for t in ta if np.min(np.abs(tb - t)) <= 1e-9 * max(1.0, abs(t))]
    return np.asarray(keep, dtype=np.float64)


def comparison_times(
    run: xr.Dataset, reference: xr.Dataset, times: Sequence[float] | None, names: str
) -> np.ndarray:
    """The times to compare two runs at: `times`, by default the output times both have; a
    MetricError naming the two runs (`names`) when there are none."""
    times = common_times(run, reference) if times is None else times
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        raise MetricError(f"{names}: no common output times")
    return times


def mismatch_over_time(
    particle_ds: xr.Dataset,
    reference_ds: xr.Dataset,
    method: str,
    *,
    grid_n: int | tuple[int, int] | None = None,
    floor_field: str = "hot_blob",
    times: Sequence[float] | None = None,
) -> xr.Dataset:
    """RMS and max mismatch of T and speed of a particle run against a grid reference.

    The particles (fluid only) are interpolated by `method` onto the reference's
    own cell centres (default) or onto a `grid_n` grid, at each common output
    time. Attributes record the interpolation floor (`interpolation_floor` of
    `method` at this run's fluid particle count on the `floor_field` analytic
    field, RMS and max): a mismatch below it is not resolved by this measurement,
    and ``rms_T_resolved`` / ``max_T_resolved`` say, per time, whether it is above.
    The floor is that of T fields; for speed no analytic floor is measured.
    """
    times = comparison_times(particle_ds, reference_ds, times, "particle_ds, reference_ds")
    scene = scene_of(reference_ds)
    if grid_n is None:
        gx, gy = reference_ds["x"].values, reference_ds["y"].values
    else:
        nx, ny = (grid_n, grid_n) if isinstance(grid_n, int) else grid_n
        gx = (np.arange(round(nx * scene.Lx)) + 0.5) * scene.Lx / round(nx * scene.Lx)
        gy = (np.arange(round(ny * scene.Ly)) + 0.5) * scene.Ly / round(ny * scene.Ly)
    T = particle_run_to_grid(particle_ds, gx, gy, method, "T", times)
    has_velocity = "u" in particle_ds and "u" in reference_ds
    speed = (
        particle_run_to_grid(particle_ds, gx, gy, method, "speed", times) if has_velocity else None
    )
    rows = [field_mismatch(T, reference_ds, t, run_grid_speed=speed) for t in times]
    names = [k for k in rows[0] if k not in ("time", "comparison")]
    n_fluid = int(np.count_nonzero(particle_ds["kind"].values == KIND_FLUID))
    # The floor is measured on the unit square: use the particle count and grid
    # size there that give this run's spacing l0 and grid spacing.
    n_unit_square = round(1.0 / particle_spacing(particle_ds) ** 2)
    grid_side = round(gx.size / scene.Lx)
    # The floor of this run's own arrangement where one is measured (lattice, jitter); the
    # largest of those for any other (hex, relaxed), said in the attributes.
    arrangement = options_of(particle_ds).get("arrangement")
    floor_arrangements = (arrangement,) if arrangement in ARRANGEMENTS else ARRANGEMENTS
    floor_rms, floor_max = (
        interpolation_floor(
            method,
            n_unit_square,
            floor_field,
            statistic=statistic,
            arrangements=floor_arrangements,
            grid_n=grid_side,
        )
        for statistic in ("rms", "max")
    )
    attrs = {
        "interpolation": method,
        "comparison": rows[0]["comparison"],
        "grid": f"{gx.size} x {gy.size}",
        "n_fluid": n_fluid,
        "floor_field": floor_field,
        "interpolation_floor_rms": floor_rms,
        "interpolation_floor_max": floor_max,
        "interpolation_floor_of": (
            f"{method} on {floor_field}, {' / '.join(floor_arrangements)} at N = "
            f"{n_unit_square} on the unit square, targets shifted off the particle lattice"
        ),
        "units": "nondimensional",
    }
    data = {name: ("time", np.array([r[name] for r in rows])) for name in names}
    # A T mismatch at or below the interpolation floor is not resolved by this measurement.
    data["rms_T_resolved"] = ("time", data["rms_T"][1] > floor_rms)
    data["max_T_resolved"] = ("time", data["max_T"][1] > floor_max)
    return xr.Dataset(
        data,
        coords={"time": times},
        attrs=attrs,
    )
