"""Metrics over time, each defined once and used by every study (issue 6, must 2).

Positions-and-values metrics take either particles or a grid:
- particles: ``x``, ``y``, ``values`` 1-d arrays of one length, optional
  ``weights`` (area per particle; default equal);
- grid: ``x`` (nx,), ``y`` (ny,) cell centres and ``values`` (ny, nx); cells
  of a uniform grid have equal area, so a grid metric is a plain cell mean.

Comparisons against a reference grid run (`field_mismatch`) put both fields on
one grid first: the reference is block-averaged when it is finer by an integer
factor (its cells tile the coarser cells exactly), and interpolated bilinearly
otherwise; the result says which ("comparison"). The opposite direction,
`error_at_particles` ("at-particles"), samples the smooth reference at the fluid particles
(bicubic spline, walls by mirrored ghost cells) and so interpolates nothing from the
scattered particles.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import xarray as xr
from scipy.interpolate import RegularGridInterpolator

from comparisons.interpolate import (
    interpolation_floor,
    particle_run_to_grid,
    particle_spacing,
    time_index,
)
from mps.io import KIND_FLUID, scene_of

HOT_THRESHOLD = 0.5


class MetricError(ValueError):
    """Bad input to a metric: the message names the argument and what is allowed."""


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


def _coarse_grid_of(x: np.ndarray) -> tuple[float, float]:
    """Origin and spacing of uniform cell centres x (assumed to tile [x0 - d/2, ...])."""
    if x.size < 2:
        raise MetricError(f"grid coordinate of size {x.size}: at least 2 cells needed")
    d = float(x[1] - x[0])
    if not np.allclose(np.diff(x), d, rtol=1e-9, atol=0.0):
        raise MetricError("grid coordinates must be uniformly spaced cell centres")
    return float(x[0]) - 0.5 * d, d


def reference_on_grid(
    reference: np.ndarray, ref_x: np.ndarray, ref_y: np.ndarray, x: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, str]:
    """A reference field (ny_ref, nx_ref) on the cell centres x, y, and how it was put there.

    Same grid: as is. Finer by integer factors kx, ky over the same box: the
    mean of each kx x ky block (exact cell averages of the fine field).
    Otherwise: bilinear interpolation between reference cell centres (linear
    extrapolation in the half cell next to each wall).
    """
    ref_x = np.asarray(ref_x, dtype=np.float64)
    ref_y = np.asarray(ref_y, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    if reference.shape != (ref_y.size, ref_x.size):
        raise MetricError(
            f"reference: shape {reference.shape}; must be (ny, nx) = ({ref_y.size}, {ref_x.size})"
        )
    if (
        ref_x.size == x.size
        and ref_y.size == y.size
        and np.allclose(ref_x, x)
        and np.allclose(ref_y, y)
    ):
        return reference, "same grid"
    kx, ky = _integer_factor(ref_x.size, x.size), _integer_factor(ref_y.size, y.size)
    if kx and ky:
        x0, dx = _coarse_grid_of(x)
        y0, dy = _coarse_grid_of(y)
        rx0, rdx = _coarse_grid_of(ref_x)
        ry0, rdy = _coarse_grid_of(ref_y)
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


# --------------------------------------------------------------------------- point sets


def _points(
    x: Any, y: Any, values: Any, weights: Any = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Flatten particle or grid input to (x, y, values, weights) 1-d arrays."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 2 and x.ndim == 1 and y.ndim == 1:
        if values.shape != (y.size, x.size):
            raise MetricError(
                f"values: shape {values.shape}; a grid field must be (ny, nx) = "
                f"({y.size}, {x.size})"
            )
        x, y = np.meshgrid(x, y, indexing="xy")
    elif not (values.ndim == 1 and values.shape == x.shape == y.shape):
        raise MetricError(
            f"x, y, values: shapes {x.shape}, {y.shape}, {values.shape}; give particles "
            "(three 1-d arrays of one length) or a grid (x (nx,), y (ny,), values (ny, nx))"
        )
    if weights is None:
        w = np.ones(values.size)
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), values.shape).ravel()
        if np.any(w < 0.0):
            raise MetricError("weights: must be >= 0 (areas)")
    return x.ravel(), y.ravel(), values.ravel(), w


def hot_centroid_height(
    x: Any, y: Any, T: Any, threshold: float = HOT_THRESHOLD, weights: Any = None
) -> float:
    """Mean y of the hot region T >= threshold (area-weighted); nan if nothing is that hot."""
    _, py, pT, w = _points(x, y, T, weights)
    hot = pT >= threshold
    total = float(np.sum(w[hot]))
    return float(np.sum(w[hot] * py[hot]) / total) if total > 0.0 else math.nan


def temperature_centroid_height(x: Any, y: Any, T: Any, weights: Any = None) -> float:
    """Temperature-weighted mean height sum T y / sum T (area-weighted); nan if sum T = 0."""
    _, py, pT, w = _points(x, y, T, weights)
    total = float(np.sum(w * pT))
    return float(np.sum(w * pT * py) / total) if total != 0.0 else math.nan


def plume_top(x: Any, y: Any, T: Any, threshold: float = HOT_THRESHOLD) -> float:
    """The highest y where T >= threshold; nan if nowhere.

    Grid: in each column, the topmost cell with T >= threshold, refined by
    linear interpolation to the crossing with the cell above (the top cell
    row is taken as is); the maximum over columns. Particles: the largest y
    among particles with T >= threshold (resolution one spacing).
    """
    xs = np.asarray(x, dtype=np.float64)
    ys = np.asarray(y, dtype=np.float64)
    values = np.asarray(T, dtype=np.float64)
    if not (values.ndim == 2 and xs.ndim == 1 and ys.ndim == 1):
        _, py, pT, _ = _points(xs, ys, values)
        hot = pT >= threshold
        return float(np.max(py[hot])) if np.any(hot) else math.nan
    _points(xs, ys, values)  # shape check
    hot = values >= threshold
    has_hot = hot.any(axis=0)
    if not has_hot.any():
        return math.nan
    ny = ys.size
    top = ny - 1 - np.argmax(hot[::-1, :], axis=0)  # topmost hot row per column
    columns = np.nonzero(has_hot)[0]
    top = top[columns]
    heights = ys[top].copy()
    below_lid = top < ny - 1
    c, j = columns[below_lid], top[below_lid]
    t_lo, t_hi = values[j, c], values[j + 1, c]
    # T(j) >= threshold > T(j+1): the crossing lies between the two cell centres.
    fraction = (t_lo - threshold) / (t_lo - t_hi)
    heights[below_lid] = ys[j] + fraction * (ys[j + 1] - ys[j])
    return float(np.max(heights))


# --------------------------------------------------------------------------- composition


def _heavy(y: Any, C: Any, weights: Any) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(y, dtype=np.float64)
    C = np.asarray(C, dtype=np.float64)
    if C.ndim == 2 and y.ndim == 1:
        if C.shape[0] != y.size:
            raise MetricError(f"C: shape {C.shape}; a grid field must have ny = {y.size} rows")
        y = np.broadcast_to(y[:, None], C.shape)
    elif C.shape != y.shape:
        raise MetricError(f"y, C: shapes {y.shape} and {C.shape}; must match")
    mass = C if weights is None else C * np.broadcast_to(np.asarray(weights, float), C.shape)
    return y.ravel(), mass.ravel()


def heavy_fraction_above(y: Any, C: Any, height: float, weights: Any = None) -> float:
    """Fraction of the heavy material (C-weighted area) above `height`; nan if none."""
    py, mass = _heavy(y, C, weights)
    total = float(np.sum(mass))
    return float(np.sum(mass[py > height]) / total) if total > 0.0 else math.nan


def heavy_mean_height(y: Any, C: Any, weights: Any = None) -> float:
    """Mean height of the heavy material, sum C y / sum C (area-weighted); nan if none."""
    py, mass = _heavy(y, C, weights)
    total = float(np.sum(mass))
    return float(np.sum(mass * py) / total) if total > 0.0 else math.nan


# Particles per along-wall mode of `particle_wall_nusselt`: modes = wall length / (this x l0),
# 8 at N = 2,500 and 16 at 10,000 on the unit square. Measured 2026-12-15 on the projection
# reference's steady benard T (128 x 128) sampled at particle positions, bottom wall, against
# its own Nu 4.869: on a 50 x 50 lattice 4.897 for every mode count 0-16; at the positions
# of a corrected+fickian MPS run (N = 2,500, t = 0.5) 5.328 with no modes (one fit over the
# wall) and 4.920 / 4.918 / 4.917 / 4.916 with 4 / 8 / 12 / 16.
WALL_FIT_SPACING = 6.0


def particle_wall_nusselt(
    x: Any, y: Any, T: Any, scene: Any, wall: str, l0: float, modes: int | None = None
) -> float:
    """Wall-mean inward heat flux -dT/dn at a fixed-temperature wall, from particles.

    Least squares over the particles within 2 l0 of the wall (d = distance to it, s =
    position along it, length Lw): T - T_w = sum_k (a_k d + b_k d^2) cos(k pi s / Lw),
    k = 0..modes; the wall mean of -dT/dn is -a_0, since the k >= 1 modes average to zero
    along the wall. Without the along-wall modes (one fit T - T_w = a d + b d^2 over the
    whole wall, as mps.stepper's nusselt diagnostic) the fit weights each part of the wall
    by how many particles lie near it and how close: exact on a lattice, but on a shifted
    arrangement it gave 5.33 for a field whose wall Nu is 4.87 (see WALL_FIT_SPACING).
    """
    x, y, T = (np.asarray(a, dtype=np.float64).ravel() for a in (x, y, T))
    walls = dict(scene.walls)
    if wall not in walls or not walls[wall].fixed_temperature:
        fixed = [w for w, spec in walls.items() if spec.fixed_temperature]
        raise MetricError(f"wall = {wall!r}: not a fixed-temperature wall; allowed {fixed}")
    Lx, Ly = float(scene.Lx), float(scene.Ly)
    d, s, length = {
        "left": (x, y, Ly),
        "right": (Lx - x, y, Ly),
        "bottom": (y, x, Lx),
        "top": (Ly - y, x, Lx),
    }[wall]
    if modes is None:
        modes = int(length / (WALL_FIT_SPACING * l0))
    near = d < 2.0 * l0
    dn, sn = d[near], s[near]
    theta = T[near] - float(walls[wall].temperature)
    columns = []
    for k in range(modes + 1):
        phase = np.cos(k * np.pi * sn / length)
        columns += [dn * phase, dn * dn * phase]
    basis = np.stack(columns, axis=1)
    if basis.shape[0] < basis.shape[1]:
        raise MetricError(
            f"{basis.shape[0]} particles within 2 l0 of the {wall} wall for "
            f"{basis.shape[1]} unknowns (modes = {modes}); use fewer modes"
        )
    coef, *_ = np.linalg.lstsq(basis, theta, rcond=None)
    return float(-coef[0])


def composition_spread_area(
    C: Any, x: Any = None, y: Any = None, *, low: float = 0.05, high: float = 0.95
) -> float:
    """Area of a grid field where low < C < high (mixed or smeared material).

    `C` is a DataArray with coordinates x, y, or an (ny, nx) array with x, y given.
    """
    if isinstance(C, xr.DataArray) and x is None and y is None:
        x, y, C = C["x"].values, C["y"].values, C.values
    if x is None or y is None:
        raise MetricError("x, y: the cell centres are needed for an array C")
    xs, ys, values, _ = _points(x, y, C)
    nx, ny = np.asarray(x).size, np.asarray(y).size
    _, dx = _coarse_grid_of(np.asarray(x, dtype=np.float64))
    _, dy = _coarse_grid_of(np.asarray(y, dtype=np.float64))
    if values.size != nx * ny:
        raise MetricError("C: must be a grid field (ny, nx)")
    return float(np.count_nonzero((values > low) & (values < high)) * dx * dy)


# --------------------------------------------------------------------------- diagnostics

ENERGY_METRICS = ("kinetic_energy", "vrms", "max_speed")


def diagnostic(ds: xr.Dataset, name: str) -> xr.DataArray:
    """A run's own diagnostic time series (dim t_diag), by its DESIGN section 7 name."""
    if name not in ds or "t_diag" not in ds[name].dims:
        available = [v for v in ds.data_vars if "t_diag" in ds[v].dims]
        raise MetricError(
            f"diagnostic = {name!r}: not in this run; available: {', '.join(available) or 'none'}"
        )
    return ds[name]


def energy_metrics_from_fields(ds: xr.Dataset, time: float) -> dict[str, float]:
    """kinetic_energy, vrms and max_speed of a run's stored fields at an output time.

    Grid: by the cell-centred definitions of reference.grid. Particles: fluid
    particles, each carrying the area Lx Ly / N_fluid.
    """
    scene = scene_of(ds)
    index = time_index(ds["time"].values, float(time), "time")
    u = ds["u"].values[index]
    v = ds["v"].values[index]
    area = scene.Lx * scene.Ly
    if ds.attrs.get("layout") == "grid":
        from reference.grid import grid_diagnostics, grid_problem

        problem = grid_problem(scene, (ds["x"].size, ds["y"].size))
        d = grid_diagnostics(problem, u, v, None)
        return {k: d[k] for k in ENERGY_METRICS}
    fluid = ds["kind"].values == KIND_FLUID
    u, v = u[fluid], v[fluid]
    ke = float(0.5 * np.sum(u * u + v * v) * area / u.size)
    return {
        "kinetic_energy": ke,
        "vrms": math.sqrt(2.0 * ke / area),
        "max_speed": float(np.sqrt(np.max(u * u + v * v))),
    }


# --------------------------------------------------------------------------- over time


def common_times(a: xr.Dataset, b: xr.Dataset) -> np.ndarray:
    """Output times stored in both runs (to 1e-9 relative)."""
    ta, tb = a["time"].values, b["time"].values
    keep = [t for t in ta if np.min(np.abs(tb - t)) <= 1e-9 * max(1.0, abs(t))]
    return np.asarray(keep, dtype=np.float64)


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
    if times is None:
        times = common_times(particle_ds, reference_ds)
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        raise MetricError("particle_ds, reference_ds: no common output times")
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
    floor_rms = interpolation_floor(
        method, n_unit_square, floor_field, statistic="rms", grid_n=grid_side
    )
    floor_max = interpolation_floor(
        method, n_unit_square, floor_field, statistic="max", grid_n=grid_side
    )
    attrs = {
        "interpolation": method,
        "comparison": rows[0]["comparison"],
        "grid": f"{gx.size} x {gy.size}",
        "n_fluid": n_fluid,
        "floor_field": floor_field,
        "interpolation_floor_rms": floor_rms,
        "interpolation_floor_max": floor_max,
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


# --------------------------------------------------------------------------- at the particles

# Ghost cells added beyond each wall before the cubic spline is fitted. The spline's end
# conditions (FITPACK, s = 0) bend it within a few cells of the ends of its data; three
# reflected layers put that zone outside the box, so the interpolant in the half cell next
# to a wall is as accurate as in the interior (measured in tests/unit/test_error_at_particles.py).
GHOST_LAYERS = 3
AT_PARTICLES = "at-particles"  # the name of this measure in tables and figures


def _wall_ghosts(values: np.ndarray, axis: int, low: Any, high: Any, layers: int) -> np.ndarray:
    """`values` with `layers` ghost cells before and after along `axis`, mirrored about the walls.

    A fixed-temperature wall (a number Tw) gives the odd reflection 2 Tw - T: the interpolant
    passes through Tw at the wall, and with T_t = 0 and no flow there the field's second
    normal derivative vanishes at the wall, so the odd extension is smooth to second order.
    An insulated wall ("insulated") gives the even reflection T (zero normal gradient).
    """
    from mps.scene import INSULATED

    n = values.shape[axis]
    if layers > n:
        raise MetricError(f"reference: {n} cells along an axis; need >= {layers} for the ghosts")
    first = np.take(values, np.arange(layers)[::-1], axis=axis)  # cells layers-1 .. 0
    last = np.take(values, np.arange(n - 1, n - 1 - layers, -1), axis=axis)  # n-1 .. n-layers
    before = first if low == INSULATED else 2.0 * float(low) - first
    after = last if high == INSULATED else 2.0 * float(high) - last
    return np.concatenate((before, values, after), axis=axis)


def _ghost_coordinates(centres: np.ndarray, length: float, name: str, layers: int) -> np.ndarray:
    """Cell centres extended by `layers` ghost centres past each wall; checks they tile [0, L]."""
    start, d = _coarse_grid_of(centres)
    end = start + d * centres.size
    if not (abs(start) <= 1e-9 * length and abs(end - length) <= 1e-9 * length):
        raise MetricError(
            f"reference {name}: cell centres tile [{start:g}, {end:g}]; the ghost reflection "
            f"needs cells that tile the box [0, {length:g}]"
        )
    k = np.arange(1, layers + 1, dtype=np.float64)
    return np.concatenate((centres[0] - d * k[::-1], centres, centres[-1] + d * k))


def wall_aware_sampler(
    values: np.ndarray, x: np.ndarray, y: np.ndarray, scene: Any, layers: int = GHOST_LAYERS
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A bicubic interpolating spline of a cell-centred field (ny, nx), valid up to the walls.

    The field is padded with ghost cells mirrored about each wall of `scene` (its walls'
    temperature conditions, `_wall_ghosts`), so points between the last cell centre and a
    wall are interpolated, not clipped to the last centre (clipping would cost about
    |grad T| h / 2 there) nor extrapolated. Returns f(px, py) -> values at the points.
    """
    from scipy.interpolate import RectBivariateSpline

    values = np.asarray(values, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if values.shape != (y.size, x.size):
        raise MetricError(
            f"reference: shape {values.shape}; must be (ny, nx) = ({y.size}, {x.size})"
        )
    walls = dict(scene.walls)
    padded = _wall_ghosts(values, 1, walls["left"].temperature, walls["right"].temperature, layers)
    padded = _wall_ghosts(padded, 0, walls["bottom"].temperature, walls["top"].temperature, layers)
    spline = RectBivariateSpline(
        _ghost_coordinates(y, scene.Ly, "y", layers),
        _ghost_coordinates(x, scene.Lx, "x", layers),
        padded,
        kx=3,
        ky=3,
        s=0.0,
    )
    return lambda px, py: spline.ev(np.asarray(py, np.float64), np.asarray(px, np.float64))


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d)))


def error_at_particles(
    run: xr.Dataset,
    reference: xr.Dataset,
    times: Sequence[float] | None = None,
    *,
    floor_field: str | None = "initial",
) -> xr.Dataset:
    """RMS and max of T_particle - T_ref(x_p, y_p) over the fluid particles, per time.

    The opposite direction to `mismatch_over_time`: the smooth grid reference is sampled AT
    the fluid particles (kind KIND_FLUID) by `wall_aware_sampler` (bicubic spline of its
    cell-centred T, ghost cells mirrored about the walls), and nothing is interpolated from
    the particles. Each fluid particle stands for the same area l0^2, so the plain mean over
    particles is an area mean: rms_T is an area RMS.

    The floor ``at_particles_floor_rms`` (per time) is what this measurement cannot resolve:
    - ``reference_uncertainty_rms``: the reference's own uncertainty at the particles, the
      RMS over the same particles of (finest level - next-coarser level), both taken from
      the reference's ``T_levels`` and sampled the same way. This is the Richardson level
      difference, (2^p - 1) times the reference's estimated error (T_error_rms is that
      estimate on its cells), so it is a conservative bound on the reference's error;
      where the reference has no ``T_levels``, its ``T_error_rms`` is used instead.
    - ``sampling_floor_rms``: the spline's own error, measured on the scene's analytic
      initial T (exact on the reference's cells, sampled at the fluid particles' positions
      at each time, against the exact value there; `floor_field` = None leaves it out).
    and at_particles_floor_rms = sqrt(reference_uncertainty^2 + sampling_floor^2).
    """
    if run.attrs.get("layout") != "particles":
        raise MetricError(f"run: layout = {run.attrs.get('layout')!r}; must be a particle run")
    if reference.attrs.get("layout") != "grid":
        raise MetricError(
            f"reference: layout = {reference.attrs.get('layout')!r}; must be a grid run"
        )
    if times is None:
        times = common_times(run, reference)
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        raise MetricError("run, reference: no common output times")
    scene = scene_of(reference)
    rx, ry = reference["x"].values, reference["y"].values
    fluid = run["kind"].values == KIND_FLUID
    run_times, ref_times = run["time"].values, reference["time"].values
    has_levels = "T_levels" in reference and reference["T_levels"].sizes.get("level", 0) >= 2
    if floor_field not in ("initial", None):
        raise MetricError(f"floor_field = {floor_field!r}: allowed: 'initial' or None")
    if floor_field == "initial":
        # The spline's own error on a field known exactly everywhere: the analytic initial T,
        # exact on the reference's cells, sampled at each time's particle positions (the
        # positions matter: a lattice that coincides with the cell centres has no error at
        # t = 0 but does once it has moved). The initial T is the sharpest T of a diffusing
        # run, so this is an upper estimate of the sampling error at later times.
        gx, gy = np.meshgrid(rx, ry, indexing="xy")
        initial_sampler = wall_aware_sampler(scene.initial_T(gx, gy), rx, ry, scene)
    rms, mx, uncertainty, sampling = [], [], [], []
    for t in times:  # a loop over output times only; each is vectorised over particles
        k = time_index(run_times, float(t), "times (run)")
        j = time_index(ref_times, float(t), "times (reference)")
        px, py = run["x"].values[k, fluid], run["y"].values[k, fluid]
        T_ref = wall_aware_sampler(reference["T"].values[j], rx, ry, scene)(px, py)
        d = run["T"].values[k, fluid] - T_ref
        rms.append(_rms(d))
        mx.append(float(np.max(np.abs(d))))
        if has_levels:
            levels = reference["T_levels"].values[:, j]
            finest = wall_aware_sampler(levels[-1], rx, ry, scene)(px, py)
            coarser = wall_aware_sampler(levels[-2], rx, ry, scene)(px, py)
            uncertainty.append(_rms(finest - coarser))
        elif "T_error_rms" in reference:
            uncertainty.append(float(reference["T_error_rms"].values[j]))
        else:
            uncertainty.append(0.0)
        if floor_field == "initial":
            sampling.append(_rms(initial_sampler(px, py) - scene.initial_T(px, py)))
        else:
            sampling.append(0.0)
    uncertainty_arr = np.asarray(uncertainty)
    sampling_arr = np.asarray(sampling)
    floor = np.hypot(uncertainty_arr, sampling_arr)
    rms_arr = np.asarray(rms)
    return xr.Dataset(
        {
            "rms_T": ("time", rms_arr),
            "max_T": ("time", np.asarray(mx)),
            "at_particles_floor_rms": ("time", floor),
            "reference_uncertainty_rms": ("time", uncertainty_arr),
            "sampling_floor_rms": ("time", sampling_arr),
            # An error at or below the floor is not resolved by this measurement.
            "rms_T_resolved": ("time", rms_arr > floor),
        },
        coords={"time": times},
        attrs={
            "measure": AT_PARTICLES,
            "sampling": f"bicubic spline of the reference's cells, {GHOST_LAYERS} ghost "
            "layers mirrored about the walls",
            "floor": "hypot(reference level difference at the particles, spline's own error "
            "on the analytic initial T)"
            if has_levels
            else "hypot(reference T_error_rms, spline's own error on the analytic initial T)",
            "n_fluid": int(np.count_nonzero(fluid)),
            "units": "nondimensional",
        },
    )
