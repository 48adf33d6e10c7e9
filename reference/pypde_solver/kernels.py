"""Numba kernels of the py-pde reference: the right-hand side and the walls.

The streamfunction solve's source with the no-slip curvature correction, the
cell-centred velocity from psi, the wall vorticity, and the evolution rates of omega
and T with their ghost layers.
"""

from __future__ import annotations

import numba
import numpy as np

# Wall codes the kernels branch on, one per wall in the order left, right, bottom, top.
NO_SLIP, FREE_SLIP = 0, 1
FIXED, INSULATED = 0, 1

# Arrays are in py-pde's layout: index [i, j] with i along x, j along y.


@numba.njit(cache=True)
def poisson_source_kernel(omega, velocity_kind, curvature_correction, out):
    """Source s of -lap_D psi = s, lap_D the 5-point Laplacian with ghost -psi_1 at walls.

    At a no-slip wall the true ghost is -psi_1 + psi_nn(0) h^2/4 = -psi_1 - omega_w h^2/4,
    so s = omega - omega_w/4 in the first cells, omega_w extrapolated from the interior.
    """
    nx, ny = omega.shape
    out[:, :] = omega
    if not curvature_correction:
        return
    if velocity_kind[0] == NO_SLIP:
        for j in range(ny):
            out[0, j] -= 0.25 * (15.0 * omega[0, j] - 10.0 * omega[1, j] + 3.0 * omega[2, j]) / 8.0
    if velocity_kind[1] == NO_SLIP:
        for j in range(ny):
            out[nx - 1, j] -= (
                0.25
                * (15.0 * omega[nx - 1, j] - 10.0 * omega[nx - 2, j] + 3.0 * omega[nx - 3, j])
                / 8.0
            )
    if velocity_kind[2] == NO_SLIP:
        for i in range(nx):
            out[i, 0] -= 0.25 * (15.0 * omega[i, 0] - 10.0 * omega[i, 1] + 3.0 * omega[i, 2]) / 8.0
    if velocity_kind[3] == NO_SLIP:
        for i in range(nx):
            out[i, ny - 1] -= (
                0.25
                * (15.0 * omega[i, ny - 1] - 10.0 * omega[i, ny - 2] + 3.0 * omega[i, ny - 3])
                / 8.0
            )


@numba.njit(cache=True)
def _padded_psi(psi, velocity_kind, out):
    """psi with one ghost layer for velocities: cubic no-slip ghost, odd free-slip ghost."""
    nx, ny = psi.shape
    out[1 : nx + 1, 1 : ny + 1] = psi
    for j in range(ny):
        a, b = psi[0, j], psi[1, j]
        out[0, j + 1] = 2.0 * a - b / 9.0 if velocity_kind[0] == NO_SLIP else -a
        a, b = psi[nx - 1, j], psi[nx - 2, j]
        out[nx + 1, j + 1] = 2.0 * a - b / 9.0 if velocity_kind[1] == NO_SLIP else -a
    for i in range(nx):
        a, b = psi[i, 0], psi[i, 1]
        out[i + 1, 0] = 2.0 * a - b / 9.0 if velocity_kind[2] == NO_SLIP else -a
        a, b = psi[i, ny - 1], psi[i, ny - 2]
        out[i + 1, ny + 1] = 2.0 * a - b / 9.0 if velocity_kind[3] == NO_SLIP else -a


@numba.njit(cache=True)
def velocity_kernel(psi, velocity_kind, dx, dy, u, v):
    """Cell-centred u = dpsi/dy, v = -dpsi/dx (centred differences with wall ghosts)."""
    nx, ny = psi.shape
    pad = np.empty((nx + 2, ny + 2))
    _padded_psi(psi, velocity_kind, pad)
    for i in range(nx):
        for j in range(ny):
            u[i, j] = (pad[i + 1, j + 2] - pad[i + 1, j]) / (2.0 * dy)
            v[i, j] = -(pad[i + 2, j + 1] - pad[i, j + 1]) / (2.0 * dx)


@numba.njit(cache=True)
def _wall_vorticity(psi, velocity_kind, dx, dy, wl, wr, wb, wt):
    """Vorticity on each wall: Thom's formula half a cell from the wall; 0 on free-slip walls."""
    nx, ny = psi.shape
    cx = -8.0 / (dx * dx)
    cy = -8.0 / (dy * dy)
    for j in range(ny):
        wl[j] = cx * psi[0, j] if velocity_kind[0] == NO_SLIP else 0.0
        wr[j] = cx * psi[nx - 1, j] if velocity_kind[1] == NO_SLIP else 0.0
    for i in range(nx):
        wb[i] = cy * psi[i, 0] if velocity_kind[2] == NO_SLIP else 0.0
        wt[i] = cy * psi[i, ny - 1] if velocity_kind[3] == NO_SLIP else 0.0


@numba.njit(cache=True)
def rates_kernel(
    omega, T, psi, velocity_kind, temperature_kind, wall_T, Pr, Ra, dx, dy, rate_omega, rate_T
):
    """Evolution rates of omega and T at every cell centre."""
    nx, ny = omega.shape
    u = np.empty((nx, ny))
    v = np.empty((nx, ny))
    velocity_kernel(psi, velocity_kind, dx, dy, u, v)
    wl = np.empty(ny)
    wr = np.empty(ny)
    wb = np.empty(nx)
    wt = np.empty(nx)
    _wall_vorticity(psi, velocity_kind, dx, dy, wl, wr, wb, wt)

    # Ghost layers: omega Dirichlet (linear, through the wall value), T by wall type.
    W = np.empty((nx + 2, ny + 2))
    Q = np.empty((nx + 2, ny + 2))
    W[1 : nx + 1, 1 : ny + 1] = omega
    Q[1 : nx + 1, 1 : ny + 1] = T
    for j in range(ny):
        W[0, j + 1] = 2.0 * wl[j] - omega[0, j]
        W[nx + 1, j + 1] = 2.0 * wr[j] - omega[nx - 1, j]
        Q[0, j + 1] = 2.0 * wall_T[0] - T[0, j] if temperature_kind[0] == FIXED else T[0, j]
        Q[nx + 1, j + 1] = (
            2.0 * wall_T[1] - T[nx - 1, j] if temperature_kind[1] == FIXED else T[nx - 1, j]
        )
    for i in range(nx):
        W[i + 1, 0] = 2.0 * wb[i] - omega[i, 0]
        W[i + 1, ny + 1] = 2.0 * wt[i] - omega[i, ny - 1]
        Q[i + 1, 0] = 2.0 * wall_T[2] - T[i, 0] if temperature_kind[2] == FIXED else T[i, 0]
        Q[i + 1, ny + 1] = (
            2.0 * wall_T[3] - T[i, ny - 1] if temperature_kind[3] == FIXED else T[i, ny - 1]
        )

    idx2 = 1.0 / (dx * dx)
    idy2 = 1.0 / (dy * dy)
    hx = 0.5 / dx
    hy = 0.5 / dy
    buoyancy = Pr * Ra
    for i in range(nx):  # branch-free interior loop: centred differences everywhere
        I = i + 1
        for j in range(ny):
            J = j + 1
            w_c = W[I, J]
            wx = (W[I + 1, J] - W[I - 1, J]) * hx
            wy = (W[I, J + 1] - W[I, J - 1]) * hy
            lap_w = (W[I + 1, J] - 2.0 * w_c + W[I - 1, J]) * idx2 + (
                W[I, J + 1] - 2.0 * w_c + W[I, J - 1]
            ) * idy2
            t_c = Q[I, J]
            tx = (Q[I + 1, J] - Q[I - 1, J]) * hx
            ty = (Q[I, J + 1] - Q[I, J - 1]) * hy
            lap_t = (Q[I + 1, J] - 2.0 * t_c + Q[I - 1, J]) * idx2 + (
                Q[I, J + 1] - 2.0 * t_c + Q[I, J - 1]
            ) * idy2
            rate_omega[i, j] = -(u[i, j] * wx + v[i, j] * wy) + Pr * lap_w + buoyancy * tx
            rate_T[i, j] = -(u[i, j] * tx + v[i, j] * ty) + lap_t

    # Next to a fixed-T wall the centred gradient through the linear ghost is only
    # first order: replace it by the one-sided (T_2 + 3 T_1 - 4 T_w) / (3h).
    for side in range(4):
        if temperature_kind[side] != FIXED:
            continue
        tw = wall_T[side]
        if side < 2:
            i = 0 if side == 0 else nx - 1
            inward = 1 if side == 0 else -1
            for j in range(ny):
                centred = (Q[i + 2, j + 1] - Q[i, j + 1]) * hx
                one_sided = inward * (T[i + inward, j] + 3.0 * T[i, j] - 4.0 * tw) / (3.0 * dx)
                delta = one_sided - centred
                rate_omega[i, j] += buoyancy * delta
                rate_T[i, j] -= u[i, j] * delta
        else:
            j = 0 if side == 2 else ny - 1
            inward = 1 if side == 2 else -1
            for i in range(nx):
                centred = (Q[i + 1, j + 2] - Q[i + 1, j]) * hy
                one_sided = inward * (T[i, j + inward] + 3.0 * T[i, j] - 4.0 * tw) / (3.0 * dy)
                rate_T[i, j] -= v[i, j] * (one_sided - centred)
