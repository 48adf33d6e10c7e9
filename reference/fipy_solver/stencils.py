"""The explicit parts of the FiPy reference: vectorised numpy on the (ny, nx) cell arrays.

Central flux-form advection of T, u and v, cell and face gradients and the
face-velocity divergence. These stencils are this project's, not FiPy's (the
composition is FiPy's: `composition`).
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


def cell_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Central inside, second-order one-sided in wall cells (exact for quadratic p)."""
    return _derivative(p, dx, axis=1), _derivative(p, dy, axis=0)


def _derivative(p: np.ndarray, h: float, axis: int) -> np.ndarray:
    q = p if axis == 0 else p.T
    out = np.empty_like(q)
    out[1:-1] = (q[2:] - q[:-2]) / (2.0 * h)
    out[0] = (-3.0 * q[0] + 4.0 * q[1] - q[2]) / (2.0 * h)
    out[-1] = (3.0 * q[-1] - 4.0 * q[-2] + q[-3]) / (2.0 * h)
    return out if axis == 0 else out.T


def face_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Compact normal gradients on the interior faces."""
    return np.diff(p, axis=1) / dx, np.diff(p, axis=0) / dy


def divergence(fx: np.ndarray, fy: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return np.diff(fx, axis=1) / dx + np.diff(fy, axis=0) / dy
