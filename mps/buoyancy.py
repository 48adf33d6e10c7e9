"""The form in which buoyancy enters the MPS momentum equation.

In a box with vertical side walls, any body force that depends on height alone,
f(y) e_y, is the gradient of F(y) = int f dy: it changes the pressure and nothing
else. So the buoyancy and its horizontal mean at each height drive the same flow,
and their difference, the horizontal anomaly, drives it too; the hydrostatic part
the mean carries (Pr Ra <T>(y), plus the compositional layering) need not be
balanced by the particle pressure gradient, whose error on irregular particles
is what lets a stratified fluid at rest start moving. "full" is the seed's form.
"wall-reference" removes only a uniform part, Pr Ra T_w (`wall_reference_temperature`):
a uniform force is the gradient of a linear pressure, so it too changes nothing but the
pressure, and the load left is Pr Ra (T - T_w), half of it or less where the walls span
the temperature range.
"""

from __future__ import annotations

import numpy as np

from mps.scene_model import Scene


def horizontal_mean_profile(values: np.ndarray, y: np.ndarray, Ly: float, slabs: int) -> np.ndarray:
    """The horizontal mean of `values` at each particle's height, a function of y alone.

    Particles are binned into `slabs` horizontal slabs of equal height; each slab's mean
    value sits at its particles' mean height, and the profile is linear between those
    points and extrapolated linearly beyond the first and last, so that a field linear
    in y is its own profile exactly (to round-off) on any arrangement.
    """
    slab = np.minimum((np.clip(y, 0.0, Ly) / Ly * slabs).astype(np.int64), slabs - 1)
    counts = np.bincount(slab, minlength=slabs).astype(np.float64)
    filled = counts > 0
    heights = np.bincount(slab, weights=y, minlength=slabs)[filled] / counts[filled]
    means = np.bincount(slab, weights=values, minlength=slabs)[filled] / counts[filled]
    if heights.size == 1:
        return np.full(y.shape, means[0])
    profile = np.interp(y, heights, means)
    below, above = y < heights[0], y > heights[-1]
    low_slope = (means[1] - means[0]) / (heights[1] - heights[0])
    high_slope = (means[-1] - means[-2]) / (heights[-1] - heights[-2])
    profile[below] = means[0] + low_slope * (y[below] - heights[0])
    profile[above] = means[-1] + high_slope * (y[above] - heights[-1])
    return profile


def horizontal_anomaly(values: np.ndarray, y: np.ndarray, Ly: float, slabs: int) -> np.ndarray:
    """`values` less their horizontal mean profile (`horizontal_mean_profile`)."""
    return values - horizontal_mean_profile(values, y, Ly, slabs)


def wall_reference_temperature(scene: Scene) -> float:
    """The mean of the fixed wall temperatures of `scene` (each wall once); 0 when no wall
    has a fixed temperature, so that the buoyancy is the seed's."""
    fixed = [float(w.temperature) for _, w in scene.walls if w.fixed_temperature]
    return float(np.mean(fixed)) if fixed else 0.0
