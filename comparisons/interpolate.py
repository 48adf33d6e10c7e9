"""Particle values onto a grid of cell centres, and each method's own error.

Three methods:
- ``"shepard-mps"``: Shepard average with the MPS weight w(r) = r_e/r - 1 (r < r_e,
  r_e = 2.1 l0 by default), sum w f / sum w. A grid point that coincides with a
  particle takes that particle's value (the weight is infinite there).
- ``"sph-wendland"``: Shepard-normalised Wendland C2 kernel average,
  W(q) ~ (1 - q/2)^4 (2q + 1) for q = r/h < 2, h = 1.3 l0 by default.
- ``"linear"``: piecewise-linear on the Delaunay triangulation of the particles
  (scipy LinearNDInterpolator).
Where a method has nothing to average (no particle within the support, or,
for ``"linear"``, outside the particles' convex hull, e.g. the half spacing
next to each wall) the grid point takes the value of its nearest particle.
`interpolate_with_fill_count` says how many points were filled that way.

Each method's own error on analytic fields (`interpolation_error_table`) is the
"interpolation floor": no mismatch is claimed below the error of the tool that
measured it (`interpolation_floor`).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import xarray as xr
from scipy.interpolate import LinearNDInterpolator
from scipy.spatial import cKDTree

from mps.io import KIND_FLUID, scene_of
from mps.scene import load_scene

METHODS = ("shepard-mps", "sph-wendland", "linear")
DEFAULT_RE = 2.1  # MPS weight radius for everything but the Laplacian, in units of l0
DEFAULT_H = 1.3  # Wendland smoothing length in units of l0 (support 2h = 2.6 l0)
FIELDS = ("hot_blob", "sin_sin")
ARRANGEMENTS = ("lattice", "jitter")
JITTER_AMPLITUDE = 0.1  # in units of l0: each coordinate displaced uniformly in [-a, a]
JITTER_SEED = 0
# The floor's target points: the comparison grid's cell centres shifted by these fractions
# of a cell in (x, y). Irrational, so no target ever sits on a particle of a lattice whose
# spacing is a rational multiple of the cell's (every lattice here: l0 = 1 / side, cell =
# 1 / grid_n). On the unshifted centres a lattice at N = 40,000 on 200 x 200 cells read a
# floor of 0 and the jittered lattice 1.8e-4 against 2.6e-3 at N = 10,000: the alignment of
# particles with targets, which a run's moving particles lose, not the interpolator's
# error. The floor is the largest error over the shifts and the centres themselves (the
# comparisons' own targets), so no placement of the targets reads below it.
FLOOR_SHIFTS = (
    (0.0, 0.0),
    (0.5 * (math.sqrt(2.0) - 1.0), 0.5 * (math.sqrt(3.0) - 1.0)),
    (-(math.sqrt(5.0) - 2.0), 0.5 * (math.sqrt(2.0) - 1.0) - 0.5),
    (0.5 * (math.sqrt(3.0) - 1.0) - 0.5, math.sqrt(5.0) - 2.0),
)


class InterpolationError(ValueError):
    """Bad input to an interpolation: the message names the argument and what is allowed."""


# --------------------------------------------------------------------------- core


def _check_inputs(
    x: np.ndarray, y: np.ndarray, values: np.ndarray, grid_x: np.ndarray, grid_y: np.ndarray
) -> None:
    if x.ndim != 1 or x.shape != y.shape:
        raise InterpolationError(
            f"x, y: shapes {x.shape} and {y.shape}; must be equal 1-d particle arrays"
        )
    if values.shape[-1] != x.shape[0] or values.ndim not in (1, 2):
        raise InterpolationError(
            f"values: shape {values.shape}; must be ({x.shape[0]},) or (fields, {x.shape[0]})"
        )
    if x.size < 3:
        raise InterpolationError(f"x: {x.size} particles; at least 3 are needed")
    for name, g in (("grid_x", grid_x), ("grid_y", grid_y)):
        if g.ndim != 1 or g.size < 1:
            raise InterpolationError(f"{name}: shape {g.shape}; must be a non-empty 1-d array")
    for name, a in (("x", x), ("y", y), ("values", values), ("grid_x", grid_x), ("grid_y", grid_y)):
        if not np.all(np.isfinite(a)):
            raise InterpolationError(f"{name}: contains non-finite values")


def _check_domain(
    domain: tuple[float, float], x: np.ndarray, y: np.ndarray, gx: np.ndarray, gy: np.ndarray
) -> None:
    Lx, Ly = (float(v) for v in domain)
    if not (Lx > 0.0 and Ly > 0.0):
        raise InterpolationError(f"domain = {domain!r}: must be (Lx, Ly) with both > 0")
    slack = 1e-12 * max(Lx, Ly)
    for name, a, hi in (("x", x, Lx), ("y", y, Ly), ("grid_x", gx, Lx), ("grid_y", gy, Ly)):
        if a.min() < -slack or a.max() > hi + slack:
            raise InterpolationError(
                f"{name}: values span [{a.min():.6g}, {a.max():.6g}]; must lie in the domain "
                f"[0, {hi}]"
            )


def _kernel_pairs(
    points: np.ndarray, grid_points: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (grid point, particle, distance) pairs closer than `radius`."""
    pairs = cKDTree(grid_points).sparse_distance_matrix(
        cKDTree(points), radius, output_type="ndarray"
    )
    return pairs["i"].astype(np.intp), pairs["j"].astype(np.intp), pairs["v"]


def _kernel_average(
    points: np.ndarray,
    values: np.ndarray,
    grid_points: np.ndarray,
    radius: float,
    weight: Callable[[np.ndarray], np.ndarray],
    singular_at_zero: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Shepard average sum w f / sum w; returns (values (fields, n_grid), empty mask)."""
    n_grid = grid_points.shape[0]
    gi, pj, r = _kernel_pairs(points, grid_points, radius)
    # r < radius strictly (the weights vanish at the support edge anyway).
    keep = r < radius
    gi, pj, r = gi[keep], pj[keep], r[keep]
    coincident = np.zeros(n_grid, dtype=bool)
    if singular_at_zero:
        at_zero = r <= 1e-12 * radius
        coincident[gi[at_zero]] = True
        # A point on top of a particle takes the particle's value (w = inf there):
        # give coincident pairs weight 1 and every other pair of that point weight 0.
        w = np.zeros_like(r)
        regular = ~at_zero
        w[regular] = weight(r[regular])
        w[coincident[gi] & regular] = 0.0
        w[at_zero] = 1.0
    else:
        w = weight(r)
    wsum = np.bincount(gi, weights=w, minlength=n_grid)
    out = np.empty((values.shape[0], n_grid))
    empty = wsum <= 0.0
    safe = np.where(empty, 1.0, wsum)
    for k in range(values.shape[0]):  # loop over fields (a handful), not points
        out[k] = np.bincount(gi, weights=w * values[k, pj], minlength=n_grid) / safe
    return out, empty


def _mps_weight(re: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda r: re / r - 1.0


def _wendland_c2(h: float) -> Callable[[np.ndarray], np.ndarray]:
    # 2-D Wendland C2 without its normalisation constant (Shepard normalisation cancels it).
    def weight(r: np.ndarray) -> np.ndarray:
        q = r / h
        return (1.0 - 0.5 * q) ** 4 * (2.0 * q + 1.0)

    return weight


def interpolate_with_fill_count(
    x: np.ndarray,
    y: np.ndarray,
    values: np.ndarray,
    grid_x: np.ndarray,
    grid_y: np.ndarray,
    method: str,
    *,
    l0: float,
    domain: tuple[float, float] | None = None,
    re: float | None = None,
    h: float | None = None,
) -> tuple[np.ndarray, int]:
    """As `interpolate`, and the number of grid points filled from their nearest particle."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    grid_x = np.asarray(grid_x, dtype=np.float64)
    grid_y = np.asarray(grid_y, dtype=np.float64)
    if method not in METHODS:
        raise InterpolationError(f"method = {method!r}: allowed: {', '.join(METHODS)}")
    if not (isinstance(l0, (int, float)) and math.isfinite(l0) and l0 > 0.0):
        raise InterpolationError(f"l0 = {l0!r}: must be a finite number > 0 (particle spacing)")
    _check_inputs(x, y, values, grid_x, grid_y)
    if domain is not None:
        _check_domain(domain, x, y, grid_x, grid_y)
    single = values.ndim == 1
    fields = values[None, :] if single else values
    points = np.column_stack((x, y))
    gx, gy = np.meshgrid(grid_x, grid_y, indexing="xy")
    grid_points = np.column_stack((gx.ravel(), gy.ravel()))

    if method == "shepard-mps":
        re_abs = (DEFAULT_RE if re is None else float(re)) * l0
        if not re_abs > 0.0:
            raise InterpolationError(f"re = {re!r}: must be > 0 (in units of l0)")
        out, empty = _kernel_average(
            points, fields, grid_points, re_abs, _mps_weight(re_abs), singular_at_zero=True
        )
    elif method == "sph-wendland":
        h_abs = (DEFAULT_H if h is None else float(h)) * l0
        if not h_abs > 0.0:
            raise InterpolationError(f"h = {h!r}: must be > 0 (in units of l0)")
        out, empty = _kernel_average(
            points, fields, grid_points, 2.0 * h_abs, _wendland_c2(h_abs), singular_at_zero=False
        )
    else:
        linear = LinearNDInterpolator(points, fields.T, fill_value=np.nan)(grid_points)
        out = np.asarray(linear).reshape(grid_points.shape[0], fields.shape[0]).T
        empty = np.isnan(out[0])
    n_filled = int(np.count_nonzero(empty))
    if n_filled:
        _, nearest = cKDTree(points).query(grid_points[empty])
        out[:, empty] = fields[:, nearest]
    out = out.reshape(fields.shape[0], grid_y.size, grid_x.size)
    return (out[0] if single else out), n_filled


def interpolate(
    x: np.ndarray,
    y: np.ndarray,
    values: np.ndarray,
    grid_x: np.ndarray,
    grid_y: np.ndarray,
    method: str,
    *,
    l0: float,
    domain: tuple[float, float] | None = None,
    re: float | None = None,
    h: float | None = None,
) -> np.ndarray:
    """Scattered particle values onto the cell centres grid_x (nx,), grid_y (ny,).

    `values` has shape (N,) -> result (ny, nx), or (fields, N) -> (fields, ny, nx).
    `l0` is the particle spacing; `re` (shepard-mps, default 2.1) and `h`
    (sph-wendland, default 1.3) are in units of l0. With `domain = (Lx, Ly)`
    particles and grid points are checked to lie in [0, Lx] x [0, Ly].
    Grid points with no particle in the support (or outside the convex hull for
    "linear") take their nearest particle's value.
    """
    out, _ = interpolate_with_fill_count(
        x, y, values, grid_x, grid_y, method, l0=l0, domain=domain, re=re, h=h
    )
    return out


# --------------------------------------------------------------------------- run files


def particle_spacing(ds: xr.Dataset) -> float:
    """l0 of a particle run: ``attrs["l0"]``, else sqrt(area / fluid particle count)."""
    if "l0" in ds.attrs:
        return float(ds.attrs["l0"])
    scene = scene_of(ds)
    n_fluid = int(np.count_nonzero(ds["kind"].values == KIND_FLUID))
    return math.sqrt(scene.Lx * scene.Ly / n_fluid)


def particle_run_to_grid(
    ds_particles: xr.Dataset,
    grid_x: np.ndarray,
    grid_y: np.ndarray,
    method: str,
    field: str = "T",
    times: Sequence[float] | None = None,
    **method_options: Any,
) -> xr.DataArray:
    """One field of a particle run on a grid, at each output time: DataArray (time, y, x).

    Only fluid particles (kind == 0) are used. `field` is a particle variable
    (``T``, ``u``, ``v``, ``p``, ``C``) or ``"speed"`` (|u| of the interpolated
    u and v). `times` picks output times (nearest stored time, which must agree
    to 1e-9); default all. The attribute ``nearest_filled`` lists, per time,
    how many grid points took their nearest particle's value.
    """
    if ds_particles.attrs.get("layout") != "particles":
        raise InterpolationError(
            f"ds_particles: layout = {ds_particles.attrs.get('layout')!r}; must be a particle run"
        )
    names = ("u", "v") if field == "speed" else (field,)
    for name in names:
        if name not in ds_particles:
            available = [v for v in ds_particles.data_vars if "particle" in ds_particles[v].dims]
            raise InterpolationError(
                f"field = {field!r}: the run has no variable {name!r}; available: "
                f"{', '.join(available)}, speed"
            )
    scene = scene_of(ds_particles)
    l0 = particle_spacing(ds_particles)
    fluid = ds_particles["kind"].values == KIND_FLUID
    all_times = ds_particles["time"].values
    picked = all_times if times is None else np.asarray(times, dtype=np.float64)
    grid_x = np.asarray(grid_x, dtype=np.float64)
    grid_y = np.asarray(grid_y, dtype=np.float64)
    out = np.empty((picked.size, grid_y.size, grid_x.size))
    filled = []
    for k, t in enumerate(picked):  # a loop over output times only
        index = time_index(all_times, float(t), "times")
        px = ds_particles["x"].values[index, fluid]
        py = ds_particles["y"].values[index, fluid]
        values = np.stack([ds_particles[n].values[index, fluid] for n in names])
        grid_values, n_filled = interpolate_with_fill_count(
            px,
            py,
            values,
            grid_x,
            grid_y,
            method,
            l0=l0,
            domain=(scene.Lx, scene.Ly),
            **method_options,
        )
        out[k] = np.hypot(grid_values[0], grid_values[1]) if field == "speed" else grid_values[0]
        filled.append(n_filled)
    return xr.DataArray(
        out,
        dims=("time", "y", "x"),
        coords={"time": picked, "y": grid_y, "x": grid_x},
        name=field,
        attrs={
            "units": "nondimensional",
            "interpolation": method,
            "l0": l0,
            "nearest_filled": np.asarray(filled, dtype=np.int64),
        },
    )


def time_index(times: np.ndarray, t: float, name: str = "time") -> int:
    """Index of stored time `t` (to 1e-9 relative); a clear error if it is not stored."""
    times = np.asarray(times, dtype=np.float64)
    if times.size == 0:
        raise InterpolationError(f"{name}: the run has no output times")
    index = int(np.argmin(np.abs(times - t)))
    if abs(times[index] - t) > 1e-9 * max(1.0, abs(t)):
        raise InterpolationError(
            f"{name} = {t!r}: not an output time of the run; stored: "
            f"{', '.join(f'{v:g}' for v in times)}"
        )
    return index


# --------------------------------------------------------------------------- own error


def analytic_field(name: str) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """The analytic test fields on the unit square: the seed's hot_blob initial T, sin.sin."""
    if name == "hot_blob":
        scene = load_scene("hot_blob")
        return scene.initial_T
    if name == "sin_sin":
        return lambda x, y: np.sin(np.pi * x) * np.sin(np.pi * y)
    raise InterpolationError(f"field = {name!r}: allowed: {', '.join(FIELDS)} or a callable")


def lattice_positions(n_particles: int) -> np.ndarray:
    """A cell-centred square lattice of n_particles (a square number) in the unit square."""
    side = math.isqrt(int(n_particles))
    if side * side != n_particles or side < 2:
        raise InterpolationError(
            f"n_particles = {n_particles!r}: a lattice needs a square number >= 4"
        )
    c = (np.arange(side) + 0.5) / side
    px, py = np.meshgrid(c, c, indexing="xy")
    return np.column_stack((px.ravel(), py.ravel()))


def jittered_positions(
    n_particles: int, amplitude: float = JITTER_AMPLITUDE, seed: int = JITTER_SEED
) -> np.ndarray:
    """The lattice with each coordinate moved uniformly in [-amplitude l0, amplitude l0]."""
    points = lattice_positions(n_particles)
    l0 = 1.0 / math.isqrt(int(n_particles))
    rng = np.random.default_rng(seed)
    return np.clip(points + rng.uniform(-amplitude * l0, amplitude * l0, points.shape), 0.0, 1.0)


def arrangement_positions(
    arrangement: str | np.ndarray | Callable[[int], np.ndarray], n_particles: int
) -> np.ndarray:
    """Positions (N, 2) in the unit square: "lattice", "jitter", a callable N -> (N, 2), array."""
    if isinstance(arrangement, str):
        if arrangement == "lattice":
            return lattice_positions(n_particles)
        if arrangement == "jitter":
            return jittered_positions(n_particles)
        raise InterpolationError(
            f"arrangement = {arrangement!r}: allowed: {', '.join(ARRANGEMENTS)}, "
            "a callable N -> (N, 2) positions, or an (N, 2) array"
        )
    points = arrangement(n_particles) if callable(arrangement) else arrangement
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 2:
        raise InterpolationError(f"arrangement: positions of shape {points.shape}; need (N, 2)")
    return points


def interpolation_error(
    method: str,
    n_particles: int,
    field: str | Callable[[np.ndarray, np.ndarray], np.ndarray],
    arrangement: str | np.ndarray | Callable[[int], np.ndarray] = "lattice",
    grid_n: int = 200,
    shift: tuple[float, float] = (0.0, 0.0),
) -> dict[str, float]:
    """RMS and max error of `method` when `field` is sampled at particles and put on a grid
    of grid_n x grid_n cell centres on the unit square, moved by `shift` (fractions of a
    cell, each in (-0.5, 0.5); see FLOOR_SHIFTS)."""
    if not all(-0.5 < s < 0.5 for s in shift):
        raise InterpolationError(f"shift = {shift!r}: each must lie in (-0.5, 0.5) of a cell")
    points = arrangement_positions(arrangement, n_particles)
    f = analytic_field(field) if isinstance(field, str) else field
    grid_x = (np.arange(grid_n) + 0.5 + shift[0]) / grid_n
    grid_y = (np.arange(grid_n) + 0.5 + shift[1]) / grid_n
    gx, gy = np.meshgrid(grid_x, grid_y, indexing="xy")
    exact = f(gx, gy)
    l0 = 1.0 / math.sqrt(points.shape[0])
    values = f(points[:, 0], points[:, 1])
    approx = interpolate(
        points[:, 0], points[:, 1], values, grid_x, grid_y, method, l0=l0, domain=(1.0, 1.0)
    )
    diff = approx - exact
    return {"rms": float(np.sqrt(np.mean(diff * diff))), "max": float(np.max(np.abs(diff)))}


def interpolation_error_table(
    arrangements: Sequence[str | np.ndarray | Callable[[int], np.ndarray]] = ARRANGEMENTS,
    counts: Sequence[int] = (625, 2500, 10000, 40000),
    fields: Sequence[str] = FIELDS,
    methods: Sequence[str] = METHODS,
    grid_n: int = 200,
) -> list[dict[str, Any]]:
    """Each method's own error on analytic fields, one row per combination.

    Rows: arrangement, n_particles, l0, field, method, grid_n, rms_error, max_error (the
    floor: the largest over the targets FLOOR_SHIFTS), aligned_rms_error (on the unshifted
    cell centres alone, for comparison). A non-string arrangement is labelled
    "custom-<k>" (k its position in the list).
    """
    rows = []
    for a_index, arrangement in enumerate(arrangements):
        label = arrangement if isinstance(arrangement, str) else f"custom-{a_index}"
        for n in counts:
            for field in fields:
                for method in methods:
                    shifted = [
                        interpolation_error(method, n, field, arrangement, grid_n, shift)
                        for shift in FLOOR_SHIFTS
                    ]
                    aligned = interpolation_error(method, n, field, arrangement, grid_n)
                    rows.append(
                        {
                            "arrangement": label,
                            "n_particles": int(n),
                            "l0": 1.0 / math.sqrt(n),
                            "field": field,
                            "method": method,
                            "grid_n": int(grid_n),
                            "rms_error": max(e["rms"] for e in shifted),
                            "max_error": max(e["max"] for e in shifted),
                            "aligned_rms_error": aligned["rms"],
                        }
                    )
    return rows


@functools.cache
def _cached_error(
    method: str, n: int, field: str, arrangement: str, grid_n: int, shift: tuple[float, float]
) -> tuple:
    err = interpolation_error(method, n, field, arrangement, grid_n, shift)
    return err["rms"], err["max"]


def interpolation_floor(
    method: str,
    n_particles: int,
    field: str = "hot_blob",
    *,
    statistic: str = "rms",
    arrangements: Sequence[str] = ARRANGEMENTS,
    grid_n: int = 200,
) -> float:
    """The interpolation floor: the largest own error of `method` over `arrangements` and
    over the shifted targets FLOOR_SHIFTS (never aligned with a lattice's particles).

    Measured (and cached per process) on the unit square with `n_particles`
    (rounded to the nearest square number for the lattice) sampling `field`.
    """
    if statistic not in ("rms", "max"):
        raise InterpolationError(f"statistic = {statistic!r}: allowed: rms, max")
    side = max(2, round(math.sqrt(n_particles)))
    column = 0 if statistic == "rms" else 1
    return max(
        _cached_error(method, side * side, field, a, int(grid_n), shift)[column]
        for a in arrangements
        for shift in FLOOR_SHIFTS
    )
