"""Wall and dummy particles and the values they carry.

Geometry: the fluid lattice is continued outside the box in a band as deep
as the Laplacian radius, corners included, so every fluid particle has a full
neighbourhood. Ghosts closer than l0 to the box are wall particles (in the
pressure equation, Neumann-like as in the classic MPS: rows of the pressure
matrix sum to zero over fluid and wall particles); the rest are dummy
particles, which count in number density and carry the pressure of their
nearest wall particle for the gradient.

Values: each ghost g has a mirror point m_g, its reflection into the box
across every wall it lies beyond (twice at corners). Ghost values are odd or
even reflections of the fluid field interpolated at m_g (weighted linear
least squares, exact for linear fields):
- velocity: no-slip reflects both components oddly (u = 0 on the wall);
  free-slip reflects the tangential component evenly, the normal one oddly
  (no normal flow, no shear stress);
- temperature: a fixed wall T_w gives T_g = 2 T_w - T(m_g) (T = T_w on the
  wall itself, second order); an insulated wall gives T_g = T(m_g) (zero
  normal gradient). At a corner the reflections compose.
The alternative "wall_value" rule (T_g = T_w on every ghost beyond a fixed
wall) is kept for the measured comparison in the verification tests; the
mirror rule decays sin(pi x) sin(pi y) at the exact rate to O(l0^2)
while wall_value is O(l0) (see tests/verification/test_mps_conduction.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from mps.arrangements import Arrangement, lattice_points
from mps.io import KIND_DUMMY, KIND_FLUID, KIND_WALL
from mps.scene import Scene

TEMPERATURE_RULES = ("mirror", "wall_value")


def _distance_outside(scene: Scene, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    ox = np.maximum(np.maximum(-x, x - scene.Lx), 0.0)
    oy = np.maximum(np.maximum(-y, y - scene.Ly), 0.0)
    return np.hypot(ox, oy)


def ghost_lattice(
    scene: Scene, arrangement: Arrangement, depth: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ghost positions and kinds (walls first, then dummies) within `depth` outside the box."""
    if arrangement.ghost_x is not None:
        order = np.argsort(arrangement.ghost_kind, kind="stable")
        return (
            arrangement.ghost_x[order].copy(),
            arrangement.ghost_y[order].copy(),
            arrangement.ghost_kind[order].copy(),
        )
    dx, dy = arrangement.dx, arrangement.dy
    mx = int(np.ceil(depth / dx)) + 1
    my = int(np.ceil(depth / dy)) + 1
    nx = int(round(scene.Lx / dx))
    ny = int(round(scene.Ly / dy))
    j, i = np.meshgrid(np.arange(-my, ny + my), np.arange(-mx, nx + mx), indexing="ij")
    x, y = lattice_points(arrangement.lattice, dx, dy, i.ravel(), j.ravel())
    out = _distance_outside(scene, x, y)
    keep = (out > 0.0) & (out < depth)
    x, y, out = x[keep], y[keep], out[keep]
    kind = np.where(out < arrangement.l0 * 0.999, KIND_WALL, KIND_DUMMY).astype(np.int8)
    order = np.lexsort((x, y, kind))  # walls first; row-major inside each kind for locality
    return x[order], y[order], kind[order]


@dataclass(frozen=True)
class GhostRules:
    """Per-ghost reflection data: value_g = sign_g * field(m_g) + offset_g."""

    mirror_x: np.ndarray
    mirror_y: np.ndarray
    sign_u: np.ndarray
    sign_v: np.ndarray
    sign_T: np.ndarray
    offset_T: np.ndarray
    dummy_owner: np.ndarray  # for each dummy particle, the index (among all) of its wall particle


def ghost_rules(
    scene: Scene,
    gx: np.ndarray,
    gy: np.ndarray,
    kind: np.ndarray,
    first_ghost: int,
    temperature_rule: str = "mirror",
) -> GhostRules:
    if temperature_rule not in TEMPERATURE_RULES:
        raise ValueError(f"temperature_rule = {temperature_rule!r}: allowed {TEMPERATURE_RULES}")
    beyond = {
        "left": gx < 0.0,
        "right": gx > scene.Lx,
        "bottom": gy < 0.0,
        "top": gy > scene.Ly,
    }
    mirror_x = np.where(beyond["left"], -gx, np.where(beyond["right"], 2 * scene.Lx - gx, gx))
    mirror_y = np.where(beyond["bottom"], -gy, np.where(beyond["top"], 2 * scene.Ly - gy, gy))
    n = gx.size
    sign_u = np.ones(n)
    sign_v = np.ones(n)
    sign_T = np.ones(n)
    fixed_sum = np.zeros(n)
    fixed_count = np.zeros(n)
    for name, mask in beyond.items():
        wall = scene.wall(name)
        normal_is_x = name in ("left", "right")
        tangential_sign = 1.0 if wall.free_slip else -1.0
        if normal_is_x:
            sign_u[mask] *= -1.0
            sign_v[mask] *= tangential_sign
        else:
            sign_v[mask] *= -1.0
            sign_u[mask] *= tangential_sign
        if wall.fixed_temperature:
            sign_T[mask] *= -1.0
            fixed_sum[mask] += float(wall.temperature)
            fixed_count[mask] += 1.0
    has_fixed = fixed_count > 0
    wall_T = np.where(has_fixed, fixed_sum / np.maximum(fixed_count, 1.0), 0.0)
    if temperature_rule == "wall_value":
        sign_T = np.where(has_fixed, 0.0, sign_T)
        offset_T = np.where(has_fixed, wall_T, 0.0)
    else:
        # T_g - T_w = sign (T(m) - T_w): odd about each fixed wall, even about insulated ones.
        offset_T = np.where(has_fixed, (1.0 - sign_T) * wall_T, 0.0)
    walls = np.flatnonzero(kind == KIND_WALL)
    dummies = np.flatnonzero(kind == KIND_DUMMY)
    owner = np.empty(0, dtype=np.int64)
    if dummies.size:
        tree = cKDTree(np.stack([gx[walls], gy[walls]], axis=1))
        _, nearest = tree.query(np.stack([gx[dummies], gy[dummies]], axis=1))
        owner = first_ghost + walls[nearest]
    return GhostRules(mirror_x, mirror_y, sign_u, sign_v, sign_T, offset_T, owner)


def mirror_matrix(offsets, indices, coefficients, n_ghost: int, n_fluid: int) -> sp.csr_matrix:
    """Sparse (ghost x fluid) matrix of the mirror-point interpolation weights."""
    return sp.csr_matrix((coefficients, indices, offsets), shape=(n_ghost, n_fluid))


def kinds(n_fluid: int, ghost_kind: np.ndarray) -> np.ndarray:
    return np.concatenate([np.full(n_fluid, KIND_FLUID, dtype=np.int8), ghost_kind])
