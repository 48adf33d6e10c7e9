"""The form in which buoyancy enters the MPS momentum equation.

In a box with vertical side walls, any body force that depends on height alone,
f(y) e_y, is the gradient of F(y) = int f dy: it changes the pressure and nothing
else. So the buoyancy and its horizontal mean at each height drive the same flow,
and their difference, the horizontal anomaly, drives it too; the hydrostatic part
the mean carries (Pr Ra <T>(y), plus the compositional layering) need not be
balanced by the particle pressure gradient, whose error on irregular particles
is what lets a stratified fluid at rest start moving. "full" is the seed's form.
"""

from __future__ import annotations

import numpy as np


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
