"""The explicit parts of the FiPy reference: vectorised numpy on the (ny, nx) cell arrays.

Central flux-form advection, the TVD composition advection (van Leer or upwind, SSP
Runge-Kutta), cell and face gradients and the face-velocity divergence. These
stencils are this project's, not FiPy's.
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


def _limited_faces(c: np.ndarray, flux: np.ndarray, axis: int, limiter: str) -> np.ndarray:
    """TVD face values of c on the interior faces normal to `axis`, upwinded by `flux`."""
    # Zero-gradient ghost cells: the limiter falls back to upwind next to walls.
    padded = np.pad(c, [(1, 1) if a == axis else (0, 0) for a in range(2)], mode="edge")
    take = lambda start, stop: np.take(padded, np.arange(start, stop), axis=axis)
    n = c.shape[axis]
    upwind_far, left, right, downwind_far = (
        take(0, n - 1),
        take(1, n),
        take(2, n + 1),
        take(3, n + 2),
    )
    positive = flux > 0.0
    donor = np.where(positive, left, right)
    if limiter == "upwind":
        return donor
    acceptor = np.where(positive, right, left)
    behind = np.where(positive, upwind_far, downwind_far)
    jump = acceptor - donor
    back = donor - behind
    # van Leer: psi(r) jump = 2 max(0, back jump) / (back + jump), written without dividing by 0.
    product = back * jump
    denom = back + jump
    safe = np.where(product > 0.0, denom, 1.0)
    correction = np.where(product > 0.0, product / safe, 0.0)
    return donor + correction


def _composition_rate(
    c: np.ndarray, fx: np.ndarray, fy: np.ndarray, dx: float, dy: float, limiter: str
) -> np.ndarray:
    flux_x = np.zeros_like(fx)
    flux_y = np.zeros_like(fy)
    interior_x, interior_y = fx[:, 1:-1], fy[1:-1, :]
    flux_x[:, 1:-1] = interior_x * _limited_faces(c, interior_x, 1, limiter)
    flux_y[1:-1, :] = interior_y * _limited_faces(c, interior_y, 0, limiter)
    return -(np.diff(flux_x, axis=1) / dx + np.diff(flux_y, axis=0) / dy)


def advect_composition(
    c: np.ndarray,
    fx: np.ndarray,
    fy: np.ndarray,
    dt: float,
    grid: tuple[float, float],
    limiter: str,
) -> np.ndarray:
    """Two-stage SSP Runge-Kutta (Heun): a convex combination of TVD Euler steps."""
    dx, dy = grid
    stage = c + dt * _composition_rate(c, fx, fy, dx, dy, limiter)
    return 0.5 * c + 0.5 * (stage + dt * _composition_rate(stage, fx, fy, dx, dy, limiter))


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
