"""The at-particles error: the grid reference sampled at a run's fluid particles.

`error_at_particles` ("at-particles") samples the smooth reference at the fluid particles
(bicubic spline, walls by mirrored ghost cells, `wall_aware_sampler`) and so interpolates
nothing from the scattered particles; its floor is the reference's own uncertainty at the
particles and the spline's own error. The opposite direction, particles brought onto the
reference's cells, is `comparisons.mismatch`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import xarray as xr
from scipy.interpolate import RectBivariateSpline

from comparisons.interpolate import time_index
from comparisons.metrics import MetricError, cell_field, uniform_cells
from comparisons.mismatch import comparison_times
from mps.io import KIND_FLUID, scene_of
from mps.scene import INSULATED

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
    start, d = uniform_cells(centres)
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
    values, x, y = cell_field(values, x, y, "reference")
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
    times = comparison_times(run, reference, times, "run, reference")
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
