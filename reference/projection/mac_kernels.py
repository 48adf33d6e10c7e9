"""Numba passes over the padded MAC grid of the projection solver.

The advection and right-hand sides of the temperature and momentum steps, the
divergence, the projection's correction, the ghost fills and the diagnostics sums;
the composition's limited flux-form stage and the buoyancy field T - B C.
"""

from __future__ import annotations

import numba
import numpy as np

# Padded storage, so that every stencil loop runs without branches:
#   Tg (ny + 2, nx + 2): T at the cell centres, Tg[1:-1, 1:-1], with one ghost cell all
#       round (value 2 T_wall - T at a fixed-temperature wall, T at an insulated one);
#   Uf (ny + 2, nx + 1): u on every vertical face x = i hx (columns 0 and nx are the
#       walls, zero), rows 1..ny; rows 0 and ny + 1 are ghosts (-u no-slip, +u free slip);
#   Vf (ny + 1, nx + 2): v on every horizontal face y = k hy (rows 0 and ny are the
#       walls, zero), columns 1..nx; columns 0 and nx + 1 are ghosts;
#   Cg (ny + 2, nx + 2): the composition C like T, with zero-gradient ghosts (C has no
#       wall condition; the ghost only makes the limited slope of a wall cell zero).
# P, phi and the divergence are plain (ny, nx) cell arrays.


@numba.njit(cache=True)
def temperature_rhs_kernel(Tg, Uf, Vf, adv_old, adv_old2, ab, wall_term, hx, hy, dt, adv, out):
    """Advection div(u T) into `adv`; T + dt (-AB advection + Lap T / 2) + wall term into out.

    Centred conservative fluxes on the faces; the wall faces carry zero flux (u.n = 0).
    wall_term = (left, right, bottom, top): dt T_wall / h^2 at a fixed wall (the implicit
    half of the wall value's contribution to Lap T; the explicit half is in the ghost).
    """
    ny = Tg.shape[0] - 2
    nx = Tg.shape[1] - 2
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    half_ihx2 = 0.5 / (hx * hx)
    half_ihy2 = 0.5 / (hy * hy)
    for j in range(1, ny + 1):
        for i in range(1, nx + 1):
            c = Tg[j, i]
            w = Tg[j, i - 1]
            e = Tg[j, i + 1]
            s = Tg[j - 1, i]
            n = Tg[j + 1, i]
            flux_x = Uf[j, i] * (c + e) - Uf[j, i - 1] * (w + c)
            flux_y = Vf[j, i] * (c + n) - Vf[j - 1, i] * (s + c)
            a = 0.5 * (flux_x * ihx + flux_y * ihy)
            adv[j - 1, i - 1] = a
            out[j, i] = c + dt * (
                (w - 2.0 * c + e) * half_ihx2
                + (s - 2.0 * c + n) * half_ihy2
                - (ab[0] * a + ab[1] * adv_old[j - 1, i - 1] + ab[2] * adv_old2[j - 1, i - 1])
            )
    for j in range(1, ny + 1):
        out[j, 1] += wall_term[0]
        out[j, nx] += wall_term[1]
    for i in range(1, nx + 1):
        out[1, i] += wall_term[2]
        out[ny, i] += wall_term[3]


@numba.njit(cache=True)
def momentum_rhs_kernel(
    Uf, Vf, P, Tg, T_new, adv_u_old, adv_u_old2, adv_v_old, adv_v_old2, ab, hx, hy, dt, Pr,
    buoyancy, adv_u, adv_v, out_u, out_v,
):  # fmt: skip
    """Advection div(u u), div(u v) into adv_u, adv_v; the momentum right-hand sides:

    u + dt (-AB advection - dp/dx + Pr Lap u / 2) into the interior of out_u, and the
    same for v plus the buoyancy Pr Ra T(t + dt/2) (mean of old and new T on the face).
    The product u v lives at the cell corners, zero on the walls (v = 0 on the bottom and
    top wall faces, u = 0 on the left and right ones).
    """
    ny = P.shape[0]
    nx = P.shape[1]
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    ihx2 = 1.0 / (hx * hx)
    ihy2 = 1.0 / (hy * hy)
    half_Pr = 0.5 * Pr
    for j in range(1, ny + 1):
        for i in range(1, nx):
            c = Uf[j, i]
            w = Uf[j, i - 1]
            e = Uf[j, i + 1]
            s = Uf[j - 1, i]
            n = Uf[j + 1, i]
            uv_top = (c + n) * (Vf[j, i] + Vf[j, i + 1])
            uv_bottom = (s + c) * (Vf[j - 1, i] + Vf[j - 1, i + 1])
            a = 0.25 * (((c + e) ** 2 - (w + c) ** 2) * ihx + (uv_top - uv_bottom) * ihy)
            adv_u[j - 1, i - 1] = a
            out_u[j, i] = c + dt * (
                half_Pr * ((w - 2.0 * c + e) * ihx2 + (s - 2.0 * c + n) * ihy2)
                - (P[j - 1, i] - P[j - 1, i - 1]) * ihx
                - (ab[0] * a + ab[1] * adv_u_old[j - 1, i - 1] + ab[2] * adv_u_old2[j - 1, i - 1])
            )
    quarter_buoyancy = 0.25 * buoyancy
    for k in range(1, ny):
        for i in range(1, nx + 1):
            c = Vf[k, i]
            w = Vf[k, i - 1]
            e = Vf[k, i + 1]
            s = Vf[k - 1, i]
            n = Vf[k + 1, i]
            uv_right = (Uf[k, i] + Uf[k + 1, i]) * (c + e)
            uv_left = (Uf[k, i - 1] + Uf[k + 1, i - 1]) * (w + c)
            a = 0.25 * (((c + n) ** 2 - (s + c) ** 2) * ihy + (uv_right - uv_left) * ihx)
            adv_v[k - 1, i - 1] = a
            force = quarter_buoyancy * (Tg[k, i] + Tg[k + 1, i] + T_new[k, i] + T_new[k + 1, i])
            out_v[k, i] = c + dt * (
                half_Pr * ((w - 2.0 * c + e) * ihx2 + (s - 2.0 * c + n) * ihy2)
                - (P[k, i - 1] - P[k - 1, i - 1]) * ihy
                - (ab[0] * a + ab[1] * adv_v_old[k - 1, i - 1] + ab[2] * adv_v_old2[k - 1, i - 1])
                + force
            )


@numba.njit(cache=True)
def padded_divergence_kernel(Uf, Vf, hx, hy, scale, div, scaled):
    """Divergence of the padded face velocity at the cell centres; `scaled` = scale * div."""
    ny, nx = div.shape
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    for j in range(ny):
        for i in range(nx):
            d = (Uf[j + 1, i + 1] - Uf[j + 1, i]) * ihx + (Vf[j + 1, i + 1] - Vf[j, i + 1]) * ihy
            div[j, i] = d
            scaled[j, i] = scale * d


@numba.njit(cache=True)
def fill_velocity_ghosts(Uf, Vf, ghost_bottom, ghost_top, ghost_left, ghost_right):
    ny = Uf.shape[0] - 2
    nx = Vf.shape[1] - 2
    for i in range(Uf.shape[1]):
        Uf[0, i] = ghost_bottom * Uf[1, i]
        Uf[ny + 1, i] = ghost_top * Uf[ny, i]
    for k in range(Vf.shape[0]):
        Vf[k, 0] = ghost_left * Vf[k, 1]
        Vf[k, nx + 1] = ghost_right * Vf[k, nx]


@numba.njit(cache=True)
def fill_temperature_ghosts(Tg, ghost, wall_value):
    """Ghost = ghost * T + wall_value: (-1, 2 T_wall) fixed, (+1, 0) insulated."""
    ny = Tg.shape[0] - 2
    nx = Tg.shape[1] - 2
    for j in range(1, ny + 1):
        Tg[j, 0] = ghost[0] * Tg[j, 1] + wall_value[0]
        Tg[j, nx + 1] = ghost[1] * Tg[j, nx] + wall_value[1]
    for i in range(1, nx + 1):
        Tg[0, i] = ghost[2] * Tg[1, i] + wall_value[2]
        Tg[ny + 1, i] = ghost[3] * Tg[ny, i] + wall_value[3]


@numba.njit(cache=True)
def project_kernel(Uf, Vf, P, phi, div_star, dt, hx, hy, Pr):
    """u -= dt grad phi on the interior faces; rotational update p += phi - (Pr / 2) div u*."""
    ny, nx = P.shape
    dt_hx = dt / hx
    dt_hy = dt / hy
    for j in range(ny):
        for i in range(1, nx):
            Uf[j + 1, i] -= dt_hx * (phi[j, i] - phi[j, i - 1])
    for k in range(1, ny):
        for i in range(nx):
            Vf[k, i + 1] -= dt_hy * (phi[k, i] - phi[k - 1, i])
    half_Pr = 0.5 * Pr
    for j in range(ny):
        for i in range(nx):
            P[j, i] += phi[j, i] - half_Pr * div_star[j, i]


def max_abs(a: np.ndarray) -> float:
    """max |a|, NaN if a holds a NaN (numpy's max and min propagate it; vectorised)."""
    return float(max(a.max(), -a.min()))


@numba.njit(cache=True, fastmath=True)
def state_diagnostics_kernel(Uf, Vf, Tg, hx, hy):
    """Sums over the cells: |u_c|^2 (face averages to the centres), max |u_c|^2, T, div^2;
    and the wall sums of the Nusselt stencil.

    fastmath lets the sums vectorise (a diagnostic, not the state: summation order only).
    """
    ny = Tg.shape[0] - 2
    nx = Tg.shape[1] - 2
    ihx = 1.0 / hx
    ihy = 1.0 / hy
    speed2_sum = 0.0
    speed2_max = 0.0
    T_sum = 0.0
    div2_sum = 0.0
    for j in range(ny):
        for i in range(nx):
            u = 0.5 * (Uf[j + 1, i] + Uf[j + 1, i + 1])
            v = 0.5 * (Vf[j, i + 1] + Vf[j + 1, i + 1])
            s2 = u * u + v * v
            speed2_sum += s2
            speed2_max = max(speed2_max, s2)
            T_sum += Tg[j + 1, i + 1]
            d = (Uf[j + 1, i + 1] - Uf[j + 1, i]) * ihx + (Vf[j + 1, i + 1] - Vf[j, i + 1]) * ihy
            div2_sum += d * d
    # The wall-gradient stencil 9 T_1 - T_2 (first and second cell from each wall),
    # summed along the left, right, bottom and top walls.
    walls = np.zeros(4)
    for j in range(1, ny + 1):
        walls[0] += 9.0 * Tg[j, 1] - Tg[j, 2]
        walls[1] += 9.0 * Tg[j, nx] - Tg[j, nx - 1]
    for i in range(1, nx + 1):
        walls[2] += 9.0 * Tg[1, i] - Tg[2, i]
        walls[3] += 9.0 * Tg[ny, i] - Tg[ny - 1, i]
    return speed2_sum, speed2_max, T_sum, div2_sum, walls


@numba.njit(cache=True)
def divergence_kernel(U, V, hx, hy, out):
    """Divergence of interior-face arrays U (ny, nx - 1), V (ny - 1, nx); walls zero."""
    ny, nx = out.shape
    for j in range(ny):
        for i in range(nx):
            ue = U[j, i] if i < nx - 1 else 0.0
            uw = U[j, i - 1] if i > 0 else 0.0
            vn = V[j, i] if j < ny - 1 else 0.0
            vs = V[j - 1, i] if j > 0 else 0.0
            out[j, i] = (ue - uw) / hx + (vn - vs) / hy


# --------------------------------------------------------------------------- composition


@numba.njit(cache=True)
def limited_slope(behind, centre, ahead):
    """Monotonised-central slope of a cell: minmod(2 a, (a + b) / 2, 2 b), a and b its
    one-sided differences; zero at an extremum (signs compared, so no product underflows)."""
    a = centre - behind
    b = ahead - centre
    if a > 0.0 and b > 0.0:
        return min(2.0 * a, 0.5 * (a + b), 2.0 * b)
    if a < 0.0 and b < 0.0:
        return max(2.0 * a, 0.5 * (a + b), 2.0 * b)
    return 0.0


@numba.njit(cache=True)
def composition_stage_kernel(
    Cg, base, Uf, Uf_prev, Vf, Vf_prev, theta, dt, hx, hy, keep, weight, flux_south, out
):  # fmt: skip
    """One SSP Runge-Kutta stage: out = keep base + weight (C - dt div(u C_face)).

    The face velocity is u + theta (u - u_prev) (theta = 0: u itself, bit for bit); C_face
    is the upwind cell's MUSCL value C +- slope / 2. The wall faces carry zero velocity,
    so their flux is zero without a branch (their upwind side is then the inner cell).
    flux_south (nx + 2) holds the fluxes through the row's south faces. Ghosts filled.
    """
    ny = Cg.shape[0] - 2
    nx = Cg.shape[1] - 2
    rx = dt / hx
    ry = dt / hy
    for i in range(nx + 2):
        flux_south[i] = 0.0
    for j in range(1, ny + 1):
        flux_west = 0.0
        for i in range(1, nx + 1):
            c = Cg[j, i]
            u = Uf[j, i] + theta * (Uf[j, i] - Uf_prev[j, i])
            if u >= 0.0:
                face = c + 0.5 * limited_slope(Cg[j, i - 1], c, Cg[j, i + 1])
            else:
                face = Cg[j, i + 1] - 0.5 * limited_slope(c, Cg[j, i + 1], Cg[j, i + 2])
            flux_east = u * face
            v = Vf[j, i] + theta * (Vf[j, i] - Vf_prev[j, i])
            if v >= 0.0:
                face = c + 0.5 * limited_slope(Cg[j - 1, i], c, Cg[j + 1, i])
            else:
                face = Cg[j + 1, i] - 0.5 * limited_slope(c, Cg[j + 1, i], Cg[j + 2, i])
            flux_north = v * face
            out[j, i] = keep * base[j, i] + weight * (
                c - rx * (flux_east - flux_west) - ry * (flux_north - flux_south[i])
            )
            flux_west = flux_east
            flux_south[i] = flux_north
    fill_composition_ghosts(out)


@numba.njit(cache=True)
def fill_composition_ghosts(Cg):
    """Zero-gradient ghosts: the ghost repeats the wall cell."""
    ny = Cg.shape[0] - 2
    nx = Cg.shape[1] - 2
    for j in range(1, ny + 1):
        Cg[j, 0] = Cg[j, 1]
        Cg[j, nx + 1] = Cg[j, nx]
    for i in range(1, nx + 1):
        Cg[0, i] = Cg[1, i]
        Cg[ny + 1, i] = Cg[ny, i]


@numba.njit(cache=True)
def buoyancy_field_kernel(Tg, Cg, ratio, out):
    """out = T - B C on the padded cells: what Pr Ra multiplies in the momentum equation."""
    for j in range(Tg.shape[0]):
        for i in range(Tg.shape[1]):
            out[j, i] = Tg[j, i] - ratio * Cg[j, i]


@numba.njit(cache=True)
def max_abs_difference(a, b):
    """max |a - b| (NaN if either holds one) over two arrays of one shape."""
    largest = 0.0
    for j in range(a.shape[0]):
        for i in range(a.shape[1]):
            d = abs(a[j, i] - b[j, i])
            if d > largest or d != d:  # a NaN, once in, stays (nothing compares above it)
                largest = d
    return largest
