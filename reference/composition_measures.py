"""What is measured on a composition run (the `rayleigh_taylor` scene): plain functions on
arrays, used by the grid-converged reference (`reference.converged_composition`) and by the
comparison studies alike, so that both measure the same thing.

- vrms series: its local maxima (`vrms_maxima`) and its early exponential growth rate
  (`growth_rate`).
- C on a set of points (the comparison points: a reference's cell centres, a uniform
  tensor grid): the light volume (integral of C), the mixed area (where C is neither 0 nor
  1), the length of the C = 1/2 contour, and the L1 difference of two fields.
- Putting another run's C on the comparison points: bilinear from a grid
  (`grid_to_points`), nearest particle from MPS particles (`particles_to_points`), and each
  method's own error on the exact initial field (`initial_floor`), the floor below which a
  C difference measured through that method says nothing.

Fields are arrays (..., ny, nx) over the tensor grid of cell centres (x, y); every cell has
the area `points_cell_area(x, y)`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import contourpy
import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.signal import find_peaks
from scipy.spatial import cKDTree

from mps.scene import Scene

# A vrms maximum counts when its prominence (scipy.signal.find_peaks) is at least this
# fraction of the series' largest value. The projection solver's vrms has no spurious local
# maximum at all (find_peaks with prominence > 0 finds only the overturns), and the smallest
# overturn of its ladder stands 4.1e-3 of the maximum proud (sharp interface, 128 cells per
# unit, t = 727.5; measured to t = 2000 at 16, 32, 64, 128, 256 cells, sharp and smoothed
# over 0.02): 1e-3 keeps every one of them. A noisy series (MPS) has wiggles of 1e-3 to a
# few 1e-2 of its maximum (hot_blob MPS runs in the store): pass a larger prominence there.
VRMS_PEAK_PROMINENCE = 1e-3

# The growth rate is the least-squares slope of log vrms over this window of time. Measured
# on the projection runs (sharp interface, 64 / 128 / 256 cells per unit): before t = 8 the
# local slope d log(vrms) / dt swings by up to 30 % (the start from rest); from t = 10 to 20
# it varies by 1.0 % at 128 and 256 cells; later it rises as the amplitude grows (by 2.5 %
# over 10 to 30, 9 % over 20 to 60). The slope over (10, 20) is 0.01205 / 0.01125 / 0.01126,
# against the published 0.0112 (van Keken et al. 1997; the window was not tuned to it).
GROWTH_WINDOW = (10.0, 20.0)

# Values of C strictly between these count as mixed (neither light nor heavy).
MIXED_LOW, MIXED_HIGH = 0.05, 0.95


class CompositionMeasureError(ValueError):
    """Bad input to a composition measure: the message names the argument and what is allowed."""


class VrmsMaximum(NamedTuple):
    time: float
    value: float


def _series(t: np.ndarray, values: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(t, values) as float64 1-D arrays of one length, without non-finite samples."""
    t = np.asarray(t, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if t.ndim != 1 or values.shape != t.shape:
        raise CompositionMeasureError(
            f"{name}: shape {values.shape} against t {t.shape}; must be 1-D of the same length"
        )
    keep = np.isfinite(t) & np.isfinite(values)
    return t[keep], values[keep]


def vrms_maxima(
    t: np.ndarray, vrms: np.ndarray, prominence: float = VRMS_PEAK_PROMINENCE
) -> list[VrmsMaximum]:
    """The local maxima of vrms(t) in time order, each refined by the parabola through its
    sample and the two beside it; the first and second maxima are items 0 and 1.

    A maximum counts when its prominence is >= `prominence` x max(vrms) (see
    VRMS_PEAK_PROMINENCE). Non-finite samples are dropped first.
    """
    if not (math.isfinite(prominence) and prominence >= 0.0):
        raise CompositionMeasureError(f"prominence = {prominence}: must be a number >= 0")
    t, vrms = _series(t, vrms, "vrms")
    if vrms.size < 3:
        return []
    peaks, _ = find_peaks(vrms, prominence=prominence * float(np.max(vrms)))
    maxima = []
    for k in peaks:  # find_peaks never reports an end sample, so k - 1 and k + 1 exist
        a, b, c = np.polyfit(t[k - 1 : k + 2] - t[k], vrms[k - 1 : k + 2], 2)
        if a >= 0.0:  # a flat top (equal samples): the sample itself
            maxima.append(VrmsMaximum(float(t[k]), float(vrms[k])))
            continue
        shift = -b / (2.0 * a)
        maxima.append(VrmsMaximum(float(t[k] + shift), float(c - b * b / (4.0 * a))))
    return maxima


def growth_rate(
    t: np.ndarray, vrms: np.ndarray, window: tuple[float, float] = GROWTH_WINDOW
) -> float:
    """Least-squares slope of log(vrms) over the samples with window[0] <= t <= window[1]."""
    start, end = (float(w) for w in window)
    if not (math.isfinite(start) and math.isfinite(end) and start < end):
        raise CompositionMeasureError(f"window = {window}: must be two finite times, start < end")
    t, vrms = _series(t, vrms, "vrms")
    inside = (t >= start) & (t <= end)
    if np.count_nonzero(inside) < 3:
        raise CompositionMeasureError(
            f"window = {window}: {np.count_nonzero(inside)} samples of the series "
            f"(t from {t.min() if t.size else 'none'} to {t.max() if t.size else 'none'}); "
            "need >= 3"
        )
    if np.any(vrms[inside] <= 0.0):
        raise CompositionMeasureError(f"vrms: must be > 0 in the window {window} (log of it)")
    slope, _ = np.polyfit(t[inside], np.log(vrms[inside]), 1)
    return float(slope)


# --------------------------------------------------------------------------- fields on points


def _uniform_spacing(coord: np.ndarray, name: str) -> float:
    coord = np.asarray(coord, dtype=np.float64)
    if coord.ndim != 1 or coord.size < 2:
        raise CompositionMeasureError(f"{name}: must be 1-D with >= 2 cell centres")
    steps = np.diff(coord)
    h = float(steps.mean())
    if h <= 0.0 or np.max(np.abs(steps - h)) > 1e-9 * h:
        raise CompositionMeasureError(f"{name}: cell centres must be increasing and uniform")
    return h


def points_cell_area(x: np.ndarray, y: np.ndarray) -> float:
    """The area of one cell of the tensor grid of uniform cell centres (x, y)."""
    return _uniform_spacing(x, "x") * _uniform_spacing(y, "y")


def _field(C: np.ndarray, name: str = "C") -> np.ndarray:
    C = np.asarray(C, dtype=np.float64)
    if C.ndim < 2:
        raise CompositionMeasureError(f"{name}: shape {C.shape}; must be (..., ny, nx)")
    return C


def light_volume(C: np.ndarray, cell_area: float) -> np.ndarray | float:
    """Integral of C (the light material's volume) over the cells, per leading index."""
    total = _field(C).sum(axis=(-2, -1)) * float(cell_area)
    return float(total) if np.ndim(total) == 0 else total


def mixed_area(
    C: np.ndarray, cell_area: float, low: float = MIXED_LOW, high: float = MIXED_HIGH
) -> np.ndarray | float:
    """Area of the cells with low < C < high, per leading index."""
    if not low < high:
        raise CompositionMeasureError(f"low = {low}, high = {high}: must be low < high")
    C = _field(C)
    area = np.count_nonzero((C > low) & (C < high), axis=(-2, -1)) * float(cell_area)
    return float(area) if np.ndim(area) == 0 else area


def l1_difference(C_a: np.ndarray, C_b: np.ndarray, cell_area: float) -> np.ndarray | float:
    """Integral of |C_a - C_b| over the cells, per leading index."""
    C_a, C_b = _field(C_a, "C_a"), _field(C_b, "C_b")
    if C_a.shape != C_b.shape:
        raise CompositionMeasureError(f"C_a {C_a.shape} and C_b {C_b.shape}: must match")
    total = np.abs(C_a - C_b).sum(axis=(-2, -1)) * float(cell_area)
    return float(total) if np.ndim(total) == 0 else total


def interface_length(C: np.ndarray, x: np.ndarray, y: np.ndarray, level: float = 0.5) -> float:
    """Length of the C = `level` contour of one field C (ny, nx) on the cell centres (x, y).

    The field is extended to the walls by its edge values (as `grid_to_points` does), so a
    contour meeting a wall runs to it: a flat interface across the box has the box's width.
    The contour is that of the bilinear field (contourpy), a polyline through the crossings
    of the cell edges: second order on a field that varies across the interface (measured
    1.6e-6 at 128 cells per unit on a cosine of amplitude 0.1). On a field of 0 and 1 only
    (a sharp initial C, MPS particles' C on points) it is the midline of a staircase and
    stays longer than the curve it samples: 5.4 to 6.1 % on that cosine at 32 to 256 cells.
    """
    C = _field(C)
    if C.ndim != 2 or C.shape != (np.size(y), np.size(x)):
        raise CompositionMeasureError(
            f"C: shape {C.shape}; must be one field (ny, nx) = ({np.size(y)}, {np.size(x)})"
        )
    hx, hy = _uniform_spacing(x, "x"), _uniform_spacing(y, "y")
    xw = np.concatenate(([x[0] - 0.5 * hx], x, [x[-1] + 0.5 * hx]))
    yw = np.concatenate(([y[0] - 0.5 * hy], y, [y[-1] + 0.5 * hy]))
    padded = np.pad(C, 1, mode="edge")
    lines = contourpy.contour_generator(xw, yw, padded).lines(float(level))
    return float(sum(np.hypot(*np.diff(line, axis=0).T).sum() for line in lines))


def grid_to_points(
    C: np.ndarray,
    x_from: np.ndarray,
    y_from: np.ndarray,
    x_to: np.ndarray,
    y_to: np.ndarray,
) -> np.ndarray:
    """A grid run's C (..., ny, nx) on cell centres (x_from, y_from), bilinear at the
    points (y_to, x_to); between the outermost cell centres and the walls each point takes
    the value on the nearest edge of the centres (zero normal gradient, as C's ghosts)."""
    C = _field(C)
    x_from, y_from = np.asarray(x_from, np.float64), np.asarray(y_from, np.float64)
    if C.shape[-2:] != (y_from.size, x_from.size):
        raise CompositionMeasureError(
            f"C: shape {C.shape}; its last two must be (ny, nx) = ({y_from.size}, {x_from.size})"
        )
    gx = np.clip(np.asarray(x_to, np.float64), x_from[0], x_from[-1])
    gy = np.clip(np.asarray(y_to, np.float64), y_from[0], y_from[-1])
    lead = C.shape[:-2]
    values = np.moveaxis(C.reshape(-1, y_from.size, x_from.size), 0, -1)
    interpolator = RegularGridInterpolator((y_from, x_from), values, method="linear")
    Y, X = np.meshgrid(gy, gx, indexing="ij")
    out = interpolator(np.column_stack((Y.ravel(), X.ravel())))  # (points, frames)
    return np.moveaxis(out, -1, 0).reshape(*lead, gy.size, gx.size)


def particles_to_points(
    xp: np.ndarray, yp: np.ndarray, Cp: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """C (ny, nx) at the points (y, x) from the nearest of the particles (xp, yp, Cp).

    MPS particles carry C = 0 or 1; the nearest particle keeps it so (any average would
    smear the interface over the averaging radius). Pass the fluid particles only.
    """
    xp, yp, Cp = (np.asarray(a, dtype=np.float64).ravel() for a in (xp, yp, Cp))
    if not (xp.size == yp.size == Cp.size) or xp.size == 0:
        raise CompositionMeasureError(
            f"xp, yp, Cp: sizes {xp.size}, {yp.size}, {Cp.size}; must be equal and > 0"
        )
    Y, X = np.meshgrid(np.asarray(y, np.float64), np.asarray(x, np.float64), indexing="ij")
    _, nearest = cKDTree(np.column_stack((xp, yp))).query(np.column_stack((X.ravel(), Y.ravel())))
    return Cp[nearest].reshape(X.shape)


def exact_initial_composition(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The scene's initial C (ny, nx) at the points (y, x), from its own definition (for
    rayleigh_taylor: 1 below y = 0.2 + 0.02 cos(pi x / 0.9142), 0 above)."""
    if not scene.composition:
        raise CompositionMeasureError(f"scene {scene.name!r}: has no [[composition]]")
    X, Y = np.meshgrid(np.asarray(x, np.float64), np.asarray(y, np.float64))
    return np.asarray(scene.initial_C(X, Y), dtype=np.float64)


def initial_floor(C0_on_points: np.ndarray, x: np.ndarray, y: np.ndarray, scene: Scene) -> float:
    """A method's own L1 error on the initial field: its initial C, put on the points (y, x)
    by the same transfer its later C will be (`grid_to_points`, `particles_to_points`),
    against the exact initial C at those points. No C difference through that method is
    resolved below this."""
    exact = exact_initial_composition(scene, x, y)
    return float(l1_difference(C0_on_points, exact, points_cell_area(x, y)))
