"""Fickian particle shifting (Lind, Xu, Stansby & Rogers 2012, JCP 231:1499), Numba.

dr_i = -D grad C_i with D = A l0 |u_i| dt and the particle concentration C_i = sum_j V_j W_ij
(V_j = l0^2). Lind et al.'s tensile term is inside the gradient:

    grad C_i = sum_j V_j (1 + TENSILE_R (W_ij / W(l0))^TENSILE_N) grad_i W_ij,

which pushes close pairs apart harder and stops pairing. Each |dr_i| is clipped to
max_fraction * l0. The kernel W is the 2-D Wendland C2 kernel with smoothing length
h = SHIFT_H_OVER_L0 * l0 (support 2h = 2.6 l0, inside the 4.0 l0 neighbour lists):

    W(q) = 7 / (4 pi h^2) (1 - q/2)^4 (2q + 1),  q = r/h < 2,
    dW/dr = -35 / (4 pi h^3) q (1 - q/2)^3.

Rows 0..n_rows-1 (fluid) move; every listed neighbour, ghost or not, counts in C_i.
The caller Taylor-corrects fields after the shift (phi_i += dr_i . grad phi_i).

Measured 2026-12-14 (tests/verification/test_mps_variant_operators.py; 1/l0 = 40, fluid
jittered by 0.3 l0 inside an exact ghost lattice, |u| dt = 0.1 l0, clip 0.2 l0): the shift is
explicit diffusion of C and depends on A |u| dt / l0 only. A = 2 halves std(n)/n0 in one
shift (0.162 -> 0.079) and reaches 0.019 in 20 (the floor of a disordered isotropic packing,
0.016, for every A in 1-6); A |u| dt / l0 = 0.6 overshoots once, 0.8 oscillates at the clip.
Hence the suggested A = 2, stable up to a particle CFL |u| dt / l0 of about 0.3.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mps.kernels import PARALLEL

SHIFT_H_OVER_L0 = 1.3  # h / l0 of the shifting kernel (a usual SPH h; not tuned)
TENSILE_R = 0.2  # Lind et al. 2012's R and n of the tensile term (MPS_VARIANTS.md)
TENSILE_N = 4


@nb.njit(cache=True, inline="always")
def shift_kernel(r, h):
    """Wendland C2 kernel in 2-D, normalised to unit integral; zero for r >= 2h."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return 7.0 / (4.0 * np.pi * h * h) * t * t * t * t * (2.0 * q + 1.0)


@nb.njit(cache=True, inline="always")
def shift_kernel_slope(r, h):
    """-dW/dr of shift_kernel (non-negative)."""
    q = r / h
    if q >= 2.0:
        return 0.0
    t = 1.0 - 0.5 * q
    return 35.0 / (4.0 * np.pi * h * h * h) * q * t * t * t


@nb.njit(cache=True, parallel=PARALLEL)
def fickian_shift(
    x, y, speed, offsets, indices, distances, l0, coefficient, dt, n_rows, max_fraction
):
    """Shift (dx, dy) of rows 0..n_rows-1: -A l0 |u_i| dt grad C_i, |dr| <= max_fraction l0."""
    dx = np.zeros(n_rows, dtype=np.float64)
    dy = np.zeros(n_rows, dtype=np.float64)
    h = SHIFT_H_OVER_L0 * l0
    volume = l0 * l0
    w_l0 = shift_kernel(l0, h)
    limit = max_fraction * l0
    for i in nb.prange(n_rows):
        gx = 0.0
        gy = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < 2.0 * h:
                j = indices[k]
                ratio = shift_kernel(r, h) / w_l0
                f = volume * (1.0 + TENSILE_R * ratio**TENSILE_N) * shift_kernel_slope(r, h) / r
                # grad_i W_ij = -dW/dr (r_j - r_i) / r: towards the denser side.
                gx += f * (x[j] - x[i])
                gy += f * (y[j] - y[i])
        diffusion = coefficient * l0 * speed[i] * dt
        sx = -diffusion * gx
        sy = -diffusion * gy
        norm = np.sqrt(sx * sx + sy * sy)
        if norm > limit:
            sx *= limit / norm
            sy *= limit / norm
        dx[i] = sx
        dy[i] = sy
    return dx, dy
