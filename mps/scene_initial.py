"""The initial temperature of a scene: its profile, plus the seeded smooth perturbation."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mps.scene_schema import CALLABLE_PROFILE

if TYPE_CHECKING:
    from mps.scene_model import Scene


def profile_values(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    it = scene.initial_temperature
    shape = np.broadcast(x, y).shape
    if it.profile == CALLABLE_PROFILE:
        assert it.function is not None
        return np.broadcast_to(np.asarray(it.function(x, y), dtype=np.float64), shape).copy()
    p = dict(it.params)
    if it.profile == "uniform":
        return np.full(shape, float(p["value"]))
    if it.profile == "linear":
        gx, gy = p["gradient"]
        return p["value"] + gx * x + gy * y
    if it.profile == "sin_sin":
        m, n = p["modes"]
        return p["amplitude"] * np.sin(m * np.pi * x / scene.Lx) * np.sin(n * np.pi * y / scene.Ly)
    if it.profile == "hot_blob":
        # Seed eq. (4): 1 inside r_inner, a cosine ramp to 0 at r_outer.
        cx, cy = p["center"]
        r_in, r_out = p["r_inner"], p["r_outer"]
        r = np.hypot(x - cx, y - cy)
        ramp = 0.5 * (np.cos((r - r_in) * np.pi / (r_out - r_in)) + 1.0)
        return p["value"] * np.where(r < r_in, 1.0, np.where(r < r_out, ramp, 0.0))
    if it.profile == "conductive":
        lo, hi = scene.conductive_walls()
        t_lo = float(scene.wall(lo).temperature)
        t_hi = float(scene.wall(hi).temperature)
        s = y / scene.Ly if lo == "bottom" else x / scene.Lx
        return t_lo + (t_hi - t_lo) * s
    raise AssertionError(it.profile)  # validate() rejects unknown profiles


def perturbation_values(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    pert = scene.perturbation
    assert pert is not None
    sx, sy = np.pi * x / scene.Lx, np.pi * y / scene.Ly
    if pert.mode is not None:
        m, n = pert.mode
        return pert.amplitude * np.cos(m * sx) * np.sin(n * sy)
    rng = np.random.default_rng(pert.seed)
    coeffs = rng.uniform(-1.0, 1.0, size=(4, 4))
    noise = np.zeros(np.broadcast(x, y).shape)
    for m in range(4):
        for n in range(4):
            noise += coeffs[m, n] * np.sin((m + 1) * sx) * np.sin((n + 1) * sy)
    # Normalise by the sum of |coefficients| so |noise| <= amplitude everywhere.
    return pert.amplitude * noise / np.abs(coeffs).sum()
