"""Plain NumPy versions of the consistent operators and of shifting, O(N^2), tests only.

Written from the formulas (mps.kernels.consistent, mps.kernels.shifting module docs)
with dense pair matrices and numpy.linalg, sharing only the threshold constants with
the Numba kernels. Coefficients come back dense, shape (n_rows, n_particles).
"""

from __future__ import annotations

import numpy as np

from mps.kernels.consistent import CORRECTED_MIN_EIGEN_RATIO, DIMENSION, LSMPS_MAX_CONDITION
from mps.kernels.numpy_reference import pair_matrix, weights
from mps.kernels.shifting import SHIFT_H_OVER_L0, TENSILE_N, TENSILE_R


def _rows(x: np.ndarray, y: np.ndarray, re: float, n_rows: int):
    dx, dy, r = pair_matrix(x, y)
    dx, dy, r = dx[:n_rows], dy[:n_rows], r[:n_rows]
    return dx, dy, r, weights(r, re)


def corrected_gradient(
    x: np.ndarray, y: np.ndarray, re: float, n0: float, n_rows: int
) -> tuple[np.ndarray, np.ndarray]:
    """Dense (Cx, Cy): grad phi_i = sum_j C[i, j] (phi_j - phi_i)."""
    dx, dy, r, w = _rows(x, y, re, n_rows)
    f = np.where(r < re, w / np.where(r < re, r * r, 1.0), 0.0)
    vx, vy = f * dx, f * dy  # (d/n0) cancels between C_i and the sum
    cx = np.zeros_like(vx)
    cy = np.zeros_like(vy)
    for i in range(n_rows):
        m = np.array([[(vx[i] * dx[i]).sum(), (vx[i] * dy[i]).sum()], [0.0, (vy[i] * dy[i]).sum()]])
        m[1, 0] = m[0, 1]
        lam = np.linalg.eigvalsh(m)
        if lam[1] > 0.0 and lam[0] > CORRECTED_MIN_EIGEN_RATIO * lam[1]:
            c = np.linalg.solve(m, np.stack([vx[i], vy[i]]))
            cx[i], cy[i] = c[0], c[1]
        else:
            cx[i], cy[i] = DIMENSION / n0 * vx[i], DIMENSION / n0 * vy[i]
    return cx, cy


def linear_corrected_laplacian(
    x: np.ndarray, y: np.ndarray, re: float, coef: float, n_rows: int
) -> np.ndarray:
    """Dense coefficients of the standard Laplacian coef sum w (phi_j - phi_i) less coef
    b_i . grad phi_i, grad phi_i the least-squares gradient with the same weights and
    b_i = sum w r_ij (the standard coefficients where that moment matrix is degenerate)."""
    dx, dy, r, w = _rows(x, y, re, n_rows)
    w = np.where(r < re, w, 0.0)
    out = coef * w
    for i in range(n_rows):
        m = np.array(
            [
                [(w[i] * dx[i] * dx[i]).sum(), (w[i] * dx[i] * dy[i]).sum()],
                [(w[i] * dx[i] * dy[i]).sum(), (w[i] * dy[i] * dy[i]).sum()],
            ]
        )
        lam = np.linalg.eigvalsh(m)
        if lam[1] > 0.0 and lam[0] > CORRECTED_MIN_EIGEN_RATIO * lam[1]:
            b = np.array([(w[i] * dx[i]).sum(), (w[i] * dy[i]).sum()])
            grad = np.linalg.solve(m, np.stack([w[i] * dx[i], w[i] * dy[i]]))
            out[i] -= coef * (b @ grad)
    return out


def locally_normalised_laplacian(
    x: np.ndarray, y: np.ndarray, re: float, coef: float, n_rows: int
) -> np.ndarray:
    """Dense coefficients 2 d w_ij / ((S_i + S_j) / 2), S_i = sum_j w_ij r_ij^2 over row i
    (a column beyond the rows, a ghost, takes the lattice's 2 d / coef)."""
    _, _, r, w = _rows(x, y, re, n_rows)
    w = np.where((r > 0.0) & (r < re), w, 0.0)
    second = (w * np.where(w > 0.0, r * r, 0.0)).sum(axis=1)
    columns = np.full(x.size, 4.0 / coef)
    columns[:n_rows] = second
    return 8.0 * w / (second[:, None] + columns[None, :])


def lsmps(
    x: np.ndarray, y: np.ndarray, re: float, scale: float, n_rows: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dense (Cx, Cy, Cl) of the quadratic weighted least-squares gradient and Laplacian."""
    dx, dy, r, w = _rows(x, y, re, n_rows)
    shape = dx.shape
    cx, cy, cl = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    for i in range(n_rows):
        nb_ = np.flatnonzero(r[i] < re)
        ex, ey = dx[i, nb_] / scale, dy[i, nb_] / scale
        basis = np.stack([ex, ey, ex * ex, ex * ey, ey * ey], axis=1)
        wi = w[i, nb_]
        m = basis.T @ (wi[:, None] * basis)
        ok = nb_.size > 0 and np.linalg.matrix_rank(m) == 5
        if ok:
            ok = np.linalg.cond(m, 1) <= LSMPS_MAX_CONDITION
        if ok:
            d = np.linalg.solve(m, (wi[:, None] * basis).T)  # row q: coefficient of D_q
            cx[i, nb_] = d[0] / scale
            cy[i, nb_] = d[1] / scale
            cl[i, nb_] = 2.0 * (d[2] + d[4]) / scale**2
        elif nb_.size > 0:
            ri = r[i, nb_]
            cx[i, nb_] = DIMENSION / wi.sum() * wi * dx[i, nb_] / ri**2
            cy[i, nb_] = DIMENSION / wi.sum() * wi * dy[i, nb_] / ri**2
            cl[i, nb_] = 2.0 * DIMENSION * wi / (wi * ri**2).sum()
    return cx, cy, cl


def apply(coef: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """sum_j coef[i, j] (phi_j - phi_i) for the rows of a dense coefficient matrix."""
    n_rows = coef.shape[0]
    return (coef * (phi[None, :] - phi[:n_rows, None])).sum(axis=1)


def fickian_shift(
    x: np.ndarray,
    y: np.ndarray,
    speed: np.ndarray,
    l0: float,
    coefficient: float,
    dt: float,
    n_rows: int,
    max_fraction: float,
) -> tuple[np.ndarray, np.ndarray]:
    dx, dy, r = pair_matrix(x, y)
    dx, dy, r = dx[:n_rows], dy[:n_rows], r[:n_rows]
    h = SHIFT_H_OVER_L0 * l0
    inside = r < 2.0 * h
    q = np.where(inside, r / h, 0.0)
    t = np.where(inside, 1.0 - 0.5 * q, 0.0)
    kernel = 7.0 / (4.0 * np.pi * h**2) * t**4 * (2.0 * q + 1.0)
    slope = 35.0 / (4.0 * np.pi * h**3) * q * t**3
    q0 = l0 / h
    kernel_l0 = 7.0 / (4.0 * np.pi * h**2) * (1.0 - 0.5 * q0) ** 4 * (2.0 * q0 + 1.0)
    f = np.where(
        inside,
        l0**2
        * (1.0 + TENSILE_R * (kernel / kernel_l0) ** TENSILE_N)
        * slope
        / np.where(inside, r, 1.0),
        0.0,
    )
    gx, gy = (f * dx).sum(axis=1), (f * dy).sum(axis=1)
    diffusion = coefficient * l0 * speed[:n_rows] * dt
    sx, sy = -diffusion * gx, -diffusion * gy
    norm = np.hypot(sx, sy)
    factor = np.minimum(1.0, max_fraction * l0 / np.where(norm > 0.0, norm, 1.0))
    return sx * factor, sy * factor
