"""Metrics of one run's fields, each defined once and used by every study.

Positions-and-values metrics take either particles or a grid:
- particles: ``x``, ``y``, ``values`` 1-d arrays of one length, optional
  ``weights`` (area per particle; default equal);
- grid: ``x`` (nx,), ``y`` (ny,) cell centres and ``values`` (ny, nx); cells
  of a uniform grid have equal area, so a grid metric is a plain cell mean.

How far a run is from a reference is measured by `comparisons.mismatch` (on cells) and
`comparisons.at_particles` (the reference sampled at the particles).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import xarray as xr

from comparisons.interpolate import time_index
from mps.io import KIND_FLUID, scene_of
from reference.grid import grid_diagnostics, grid_problem

HOT_THRESHOLD = 0.5


class MetricError(ValueError):
    """Bad input to a metric: the message names the argument and what is allowed."""


def uniform_cells(x: np.ndarray) -> tuple[float, float]:
    """Origin and spacing of uniform cell centres x (assumed to tile [x0 - d/2, ...])."""
    if x.size < 2:
        raise MetricError(f"grid coordinate of size {x.size}: at least 2 cells needed")
    d = float(x[1] - x[0])
    if not np.allclose(np.diff(x), d, rtol=1e-9, atol=0.0):
        raise MetricError("grid coordinates must be uniformly spaced cell centres")
    return float(x[0]) - 0.5 * d, d


def cell_field(values: Any, x: Any, y: Any, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A cell-centred field (ny, nx) and its cell centres x, y, as float64 arrays; a
    MetricError naming the field `name` when its shape is not (ny, nx)."""
    values = np.asarray(values, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if values.shape != (y.size, x.size):
        raise MetricError(f"{name}: shape {values.shape}; must be (ny, nx) = ({y.size}, {x.size})")
    return values, x, y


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
    _, dx = uniform_cells(np.asarray(x, dtype=np.float64))
    _, dy = uniform_cells(np.asarray(y, dtype=np.float64))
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
