"""The explicit parts of the FiPy reference: vectorised numpy on the (ny, nx) cell arrays.

Central flux-form advection of T, u and v, face values of a cell field, the
reconstruction of a cell value from the interior face values, cell and face
gradients and the face-velocity divergence. These stencils are this project's, not
FiPy's (the composition is FiPy's: `composition`).

The cell gradient of the pressure is the reconstruction of its compact face
gradients, and the momentum equation's cell buoyancy is the same reconstruction of
the buoyancy's face values: a pressure whose face gradient balances the face
buoyancy then balances the cell buoyancy too, to round-off, however sharp the
buoyancy is (the balanced-force form of a collocated scheme).
"""

from __future__ import annotations

import numpy as np


def advection(q: np.ndarray, fx: np.ndarray, fy: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """div(F q_f), central face values; fx (ny, nx+1), fy (ny+1, nx) vanish on walls."""
    flux_x = np.zeros_like(fx)
    flux_y = np.zeros_like(fy)
    flux_x[:, 1:-1] = fx[:, 1:-1] * 0.5 * (q[:, :-1] + q[:, 1:])
    flux_y[1:-1, :] = fy[1:-1, :] * 0.5 * (q[:-1, :] + q[1:, :])
    return np.diff(flux_x, axis=1) / dx + np.diff(flux_y, axis=0) / dy


def face_mean(q: np.ndarray, axis: int) -> np.ndarray:
    """The mean of the two cells either side of each interior face normal to `axis`."""
    q = np.moveaxis(q, axis, 0)
    return np.moveaxis(0.5 * (q[:-1] + q[1:]), 0, axis)


def cell_from_faces(f: np.ndarray, axis: int) -> np.ndarray:
    """Cell values from the interior face values f normal to `axis` (one fewer along it).

    Inside, the mean of a cell's two faces; in a wall cell, the linear extrapolation
    3/2 f_1 - 1/2 f_2 of its two nearest interior faces (the wall face carries no
    value: the normal velocity is zero there). Exact for f linear along `axis`.
    """
    g = np.moveaxis(f, axis, 0)
    out = np.empty((g.shape[0] + 1,) + g.shape[1:])
    out[1:-1] = 0.5 * (g[:-1] + g[1:])
    out[0] = 1.5 * g[0] - 0.5 * g[1]
    out[-1] = 1.5 * g[-1] - 0.5 * g[-2]
    return np.moveaxis(out, 0, axis)


def cell_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """The cell values of the compact face gradients (`cell_from_faces`): central inside,
    second-order one-sided in the wall cells, exact for a quadratic p."""
    gx, gy = face_gradient(p, dx, dy)
    return cell_from_faces(gx, axis=1), cell_from_faces(gy, axis=0)


def face_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Compact normal gradients on the interior faces."""
    return np.diff(p, axis=1) / dx, np.diff(p, axis=0) / dy


def divergence(fx: np.ndarray, fy: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return np.diff(fx, axis=1) / dx + np.diff(fy, axis=0) / dy
