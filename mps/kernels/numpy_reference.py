"""Plain NumPy versions of the MPS kernels, O(N^2), for the tests only.

Written from the formulas (../shared/MPS_VARIANTS.md, "Original MPS") without
sharing code with the Numba kernels, so agreement is a real check.
"""

from __future__ import annotations

import numpy as np


def pair_matrix(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """dx[i, j] = x_j - x_i, dy, and r = |r_ij| for all pairs (diagonal set to inf)."""
    dx = x[None, :] - x[:, None]
    dy = y[None, :] - y[:, None]
    r = np.hypot(dx, dy)
    np.fill_diagonal(r, np.inf)
    return dx, dy, r


def weights(r: np.ndarray, re: float) -> np.ndarray:
    w = np.zeros_like(r)
    inside = r < re
    w[inside] = re / r[inside] - 1.0
    return w


def brute_force_neighbours(x: np.ndarray, y: np.ndarray, radius: float) -> list[np.ndarray]:
    _, _, r = pair_matrix(x, y)
    return [np.flatnonzero(row < radius) for row in r]


def number_density(x: np.ndarray, y: np.ndarray, re: float) -> np.ndarray:
    _, _, r = pair_matrix(x, y)
    return weights(r, re).sum(axis=1)


def laplacian(phi: np.ndarray, x: np.ndarray, y: np.ndarray, re: float, coef: float) -> np.ndarray:
    _, _, r = pair_matrix(x, y)
    w = weights(r, re)
    return coef * (w * (phi[None, :] - phi[:, None])).sum(axis=1)


def gradient_min_reference(
    p: np.ndarray, x: np.ndarray, y: np.ndarray, re: float, d_over_n0: float
) -> tuple[np.ndarray, np.ndarray]:
    dx, dy, r = pair_matrix(x, y)
    w = weights(r, re)
    neighbour_p = np.where(r < re, p[None, :], np.inf)
    p_hat = np.minimum(p, neighbour_p.min(axis=1))
    f = np.where(r < re, (p[None, :] - p_hat[:, None]) * w / np.where(r < re, r * r, 1.0), 0.0)
    return d_over_n0 * (f * dx).sum(axis=1), d_over_n0 * (f * dy).sum(axis=1)


def divergence(
    u: np.ndarray, v: np.ndarray, x: np.ndarray, y: np.ndarray, re: float, d_over_n0: float
) -> np.ndarray:
    dx, dy, r = pair_matrix(x, y)
    w = weights(r, re)
    du = u[None, :] - u[:, None]
    dv = v[None, :] - v[:, None]
    inside = r < re
    f = np.where(inside, w / np.where(inside, r * r, 1.0), 0.0)
    return d_over_n0 * (f * (du * dx + dv * dy)).sum(axis=1)


def laplacian_matrix_dense(
    x: np.ndarray, y: np.ndarray, re: float, coef: float, n_rows: int, n_diag: int
) -> np.ndarray:
    _, _, r = pair_matrix(x, y)
    w = weights(r, re)
    A = coef * w[:n_rows, :n_rows].copy()
    np.fill_diagonal(A, -coef * w[:n_rows, :n_diag].sum(axis=1))
    return A
