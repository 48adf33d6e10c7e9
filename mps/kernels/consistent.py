"""Consistent MPS operators on CSR neighbour lists (Numba): corrected gradient, the
linear-corrected Laplacian and LSMPS.

Both return per-pair coefficient arrays (length offsets[n_rows], zero for pairs at or
beyond the operator's radius) applied with `pair_operator`: sum_k coef[k] (phi_j - phi_i).
The pair weight is the seed's w = re/r - 1 (mps.kernels.operators.weight).

- Corrected gradient (Khayyer & Gotoh 2011; Duan et al. 2018): c_k = C_i (d/n0) r_ij w / r^2,
  C_i = [(d/n0) sum w r_ij (x) r_ij / r^2]^-1; exact for linear fields. The moment matrix
  sum w r_hat (x) r_hat is symmetric positive semi-definite; a row falls back to the standard
  MPS coefficients (d/n0) r_ij w / r^2 where lambda_min / lambda_max of it is below
  CORRECTED_MIN_EIGEN_RATIO (a neighbourhood close to a line: the inverse would amplify
  noise by more than 1 / ratio).
- Linear-corrected Laplacian: the standard Laplacian less the term it gives a linear field,
  b_i . grad phi_i with b_i = sum w r_ij (`linear_corrected_laplacian`); exact for linear
  fields, equal to the standard one where the neighbourhood is point-symmetric.
- LSMPS (Tamai & Koshizuka 2014), quadratic basis p = [x/s, y/s, x^2/s^2, xy/s^2, y^2/s^2]
  of r_ij: D_i = M_i^-1 sum w p (phi_j - phi_i), M_i = sum w p p^T; exact for quadratics.
  The coefficients do not depend on the scale s except through rounding; s only conditions
  M_i (and so the meaning of the fallback threshold). A row falls back where the 1-norm
  condition number of M_i exceeds LSMPS_MAX_CONDITION (or its elimination meets a zero
  pivot): gradient (d/n_i) r_ij w / r^2 and Laplacian 2d w / sum(w r^2), i.e. the standard
  MPS operators normalised by the row's own n_i and lambda_i n_i (no n0 is passed here; on
  a full lattice these equal the standard ones).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mps.kernels import PARALLEL
from mps.kernels.operators import pairs_within

DIMENSION = 2

# Rows whose moment matrix has lambda_min / lambda_max below this use the standard gradient.
# Measured 2026-12-14 (jittered square lattice, 1/l0 = 16, seed 5, every 3rd row): full
# neighbourhoods 0.39-0.97 (jitter 0.3 l0, r_e = 2.1 l0) and 0.66-0.995 (4.0 l0); half discs
# (a free-surface-like edge) 0.16-0.96; quarter discs (a corner) 0.06-0.50 at 4.0 l0, and at
# 2.1 l0 down to 0 (one to three neighbours, often collinear: 11 % of them below 0.02).
# 0.02 keeps every full and half neighbourhood corrected.
CORRECTED_MIN_EIGEN_RATIO = 0.02

# Rows whose scaled LSMPS moment matrix has ||M||_1 ||M^-1||_1 above this fall back. Meant
# for scale = l0 (the recommended scale: it gave the lower condition numbers). Measured
# 2026-12-14 as above with scale = l0 (scale = r_e in brackets): full neighbourhoods 4.2-10.5
# (9.7-29); half discs 100-195 at r_e = 4.0 l0 (82-196), quarter discs 190-4.9e3 (134-2.2e3);
# at r_e = 2.1 l0 a half disc holds about 4-6 neighbours, so 4-17 % of those rows are
# singular (> 1e16) and about 5 % lie between 1e4 and 1e10.
LSMPS_MAX_CONDITION = 1.0e4

# Rows per block of the LSMPS loop: each block owns its 5 x 5 scratch matrices, so no
# allocation happens per row or per pair.
_BLOCK = 256


@nb.njit(cache=True, parallel=PARALLEL)
def pair_operator(phi, coef, offsets, indices, n_rows):
    """out_i = sum over k in row i of coef[k] (phi[indices[k]] - phi[i])."""
    out = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        pi = phi[i]
        for k in range(offsets[i], offsets[i + 1]):
            s += coef[k] * (phi[indices[k]] - pi)
        out[i] = s
    return out


@nb.njit(cache=True, parallel=PARALLEL)
def pair_gradient(phi, cx, cy, offsets, indices, n_rows):
    """pair_operator of phi with cx and with cy in one pass over the pairs: the two sums of
    each row are accumulated in pair_operator's order, so (gx, gy) equal its two calls bit
    for bit, with the neighbour list and phi read once instead of twice (the pressure
    gradient and each field's shifting correction take both components)."""
    gx = np.empty(n_rows, dtype=np.float64)
    gy = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        sx = 0.0
        sy = 0.0
        pi = phi[i]
        for k in range(offsets[i], offsets[i + 1]):
            d = phi[indices[k]] - pi
            sx += cx[k] * d
            sy += cy[k] * d
        gx[i] = sx
        gy[i] = sy
    return gx, gy


@nb.njit(cache=True)
def _well_conditioned(mxx, mxy, myy):
    """Whether the symmetric 2 x 2 moment matrix [[mxx, mxy], [mxy, myy]] has lambda_min /
    lambda_max above CORRECTED_MIN_EIGEN_RATIO (see the module doc)."""
    half_trace = 0.5 * (mxx + myy)
    spread = np.sqrt(0.25 * (mxx - myy) ** 2 + mxy * mxy)
    lam_max = half_trace + spread
    return lam_max > 0.0 and half_trace - spread > CORRECTED_MIN_EIGEN_RATIO * lam_max


@nb.njit(cache=True, parallel=PARALLEL)
def corrected_gradient_coefficients(x, y, offsets, indices, distances, re, n0, n_rows):
    """Per-pair coefficients (cx, cy) of the corrected gradient, radius re (see module doc)."""
    total = offsets[n_rows]
    # np.empty and an explicit 0 for pairs beyond re: each entry is written once (with
    # np.zeros, lsmps_coefficients with no pair inside re took 34 ms against 25 ms,
    # N = 40,000, 1.8e6 pairs, CPU time on the loaded machine, 2026-12-14).
    cx = np.empty(total, dtype=np.float64)
    cy = np.empty(total, dtype=np.float64)
    d_over_n0 = DIMENSION / n0
    for i in nb.prange(n_rows):
        a = offsets[i]
        b = offsets[i + 1]
        mxx = 0.0
        mxy = 0.0
        myy = 0.0
        for k in range(a, b):
            r = distances[k]
            if r < re:
                j = indices[k]
                f = (re / r - 1.0) / (r * r)
                ex = x[j] - x[i]
                ey = y[j] - y[i]
                mxx += f * ex * ex
                mxy += f * ex * ey
                myy += f * ey * ey
        if _well_conditioned(mxx, mxy, myy):
            det = mxx * myy - mxy * mxy
            ixx = myy / det
            ixy = -mxy / det
            iyy = mxx / det
        else:
            ixx = d_over_n0
            ixy = 0.0
            iyy = d_over_n0
        for k in range(a, b):
            r = distances[k]
            if r < re:
                j = indices[k]
                f = (re / r - 1.0) / (r * r)
                ex = f * (x[j] - x[i])
                ey = f * (y[j] - y[i])
                cx[k] = ixx * ex + ixy * ey
                cy[k] = ixy * ex + iyy * ey
            else:
                cx[k] = 0.0
                cy[k] = 0.0
    return cx, cy


def corrected_gradient_on_its_pairs(x, y, offsets, indices, distances, re, n0, n_rows):
    """The corrected gradient's coefficients on the pairs within its radius `re` (the step's
    lists reach the Laplacian's, about four times as many pairs): (offsets, indices, cx,
    cy) of that sub-list, for pair_gradient. The same gradient as on the full lists to the
    bit (operators.pairs_within); the pressure gradient and the shift both take it."""
    off, idx, near = pairs_within(offsets, indices, distances, re, n_rows)
    cx, cy = corrected_gradient_coefficients(x, y, off, idx, near, re, n0, n_rows)
    return off, idx, cx, cy


@nb.njit(cache=True, parallel=PARALLEL)
def linear_corrected_laplacian(x, y, offsets, indices, distances, re, coef, n_rows, normalise):
    """Per-pair coefficients of the standard Laplacian made exact for linear fields.

    a_k = coef w_k (1 - b_i^T M_i^-1 r_ij), b_i = sum w r_ij, M_i = sum w r_ij (x) r_ij:
    the standard coef sum w (phi_j - phi_i) less coef b_i . grad phi_i, with grad phi_i the
    weighted least-squares gradient of the same pairs, so sum_k a_k (g . r_ij) = 0 for any
    g. Where the pairs are point-symmetric about i (a full lattice, ghosts included)
    b_i = 0 and it is the standard Laplacian. A row whose M_i has lambda_min / lambda_max
    below CORRECTED_MIN_EIGEN_RATIO keeps the standard coefficients.

    `normalise`: divide each row by its own second moment, a_k = 2 d w_k (1 - g . r_ij) / S'_i
    with S'_i = sum_k w_k (1 - g . r_ij) |r_ij|^2, in place of coef = 2 d / (lambda n0), so
    that the row is exact for |r|^2 too (the standard normalisation is off by about +0.9 %
    on shifted particles at every N; see locally_normalised_laplacian).
    """
    total = offsets[n_rows]
    out = np.empty(total, dtype=np.float64)
    for i in nb.prange(n_rows):
        a = offsets[i]
        b = offsets[i + 1]
        mxx = mxy = myy = 0.0
        bx = by = 0.0
        for k in range(a, b):
            r = distances[k]
            if r < re:
                j = indices[k]
                w = re / r - 1.0
                ex = x[j] - x[i]
                ey = y[j] - y[i]
                bx += w * ex
                by += w * ey
                mxx += w * ex * ex
                mxy += w * ex * ey
                myy += w * ey * ey
        # g = M^-1 b, so that a_k = coef w_k (1 - g . r_ij)
        gx = gy = 0.0
        if _well_conditioned(mxx, mxy, myy):
            det = mxx * myy - mxy * mxy
            gx = (myy * bx - mxy * by) / det
            gy = (mxx * by - mxy * bx) / det
        scale = coef
        if normalise:
            second = 0.0
            for k in range(a, b):
                r = distances[k]
                if r < re:
                    j = indices[k]
                    f = 1.0 - gx * (x[j] - x[i]) - gy * (y[j] - y[i])
                    second += (re / r - 1.0) * f * r * r
            if second > 0.0:
                scale = 4.0 / second  # 2 d, d = 2
        for k in range(a, b):
            r = distances[k]
            if r < re:
                j = indices[k]
                w = re / r - 1.0
                out[k] = scale * w * (1.0 - gx * (x[j] - x[i]) - gy * (y[j] - y[i]))
            else:
                out[k] = 0.0
    return out


@nb.njit(cache=True, parallel=PARALLEL)
def locally_normalised_laplacian(x, y, offsets, indices, distances, re, coef, n_rows):
    """Per-pair coefficients of the standard Laplacian with the pair's own normalisation.

    a_k = 2 d w_k / S_ij, S_ij = (S_i + S_j) / 2, S_i = sum_k w_k |r_ij|^2 over row i's
    pairs (a ghost j, whose row is not listed, takes the lattice's lambda n0 = 2 d / coef),
    where the standard Laplacian divides by lambda n0 for every pair. The Laplacian of |r|^2
    is then exact to first order in the spread of S on any arrangement, where the standard
    one is off by S_i / (lambda n0) - 1: about +0.9 % on average on hot_blob's shifted
    particles at t = 0.005 at every N (2,500 to 40,000, best preset), which makes viscosity
    and heat diffusion that much stronger whatever l0 is. The pair mean keeps a_ij = a_ji
    between fluid particles, so heat moves between them conservatively. On the lattice,
    ghosts included, S_i = lambda n0 and it is the standard Laplacian.
    """
    second = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        total_i = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < re:
                total_i += (re / r - 1.0) * r * r
        second[i] = total_i
    lattice = 4.0 / coef  # lambda n0 = 2 d / coef, d = 2
    out = np.empty(offsets[n_rows], dtype=np.float64)
    for i in nb.prange(n_rows):
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < re:
                j = indices[k]
                s_j = second[j] if j < n_rows else lattice
                out[k] = 8.0 * (re / r - 1.0) / (second[i] + s_j)  # 2 d / ((S_i + S_j) / 2)
            else:
                out[k] = 0.0
    return out


@nb.njit(cache=True)
def _invert_in_place(m, inv, n):
    """Gauss-Jordan with partial pivoting: inv = m^-1 (m is overwritten). False if singular."""
    norm = 0.0
    for c in range(n):
        s = 0.0
        for r in range(n):
            s += abs(m[r, c])
        norm = max(norm, s)
    for r in range(n):
        for c in range(n):
            inv[r, c] = 1.0 if r == c else 0.0
    if norm == 0.0:
        return False
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(m[r, c]) > abs(m[p, c]):
                p = r
        if abs(m[p, c]) <= 1e-300 + 1e-15 * norm:
            return False
        if p != c:
            for q in range(n):
                t = m[c, q]
                m[c, q] = m[p, q]
                m[p, q] = t
                t = inv[c, q]
                inv[c, q] = inv[p, q]
                inv[p, q] = t
        d = 1.0 / m[c, c]
        for q in range(n):
            m[c, q] *= d
            inv[c, q] *= d
        for r in range(n):
            if r != c:
                f = m[r, c]
                if f != 0.0:
                    for q in range(n):
                        m[r, q] -= f * m[c, q]
                        inv[r, q] -= f * inv[c, q]
    return True


@nb.njit(cache=True, parallel=PARALLEL)
def lsmps_coefficients(x, y, offsets, indices, distances, re, scale, n_rows):
    """Per-pair coefficients (cx, cy, cl) of the quadratic LSMPS gradient and Laplacian.

    cl is the coefficient of d2/dx2 + d2/dy2. Pairs at or beyond re get zero; see the
    module doc for the basis, the scale and the fallback.
    """
    total = offsets[n_rows]
    cx = np.empty(total, dtype=np.float64)  # every entry is written below (0 beyond re)
    cy = np.empty(total, dtype=np.float64)
    cl = np.empty(total, dtype=np.float64)
    inv_s = 1.0 / scale
    n_blocks = (n_rows + _BLOCK - 1) // _BLOCK
    for blk in nb.prange(n_blocks):
        m = np.empty((5, 5), dtype=np.float64)
        inv = np.empty((5, 5), dtype=np.float64)
        for i in range(blk * _BLOCK, min((blk + 1) * _BLOCK, n_rows)):
            a = offsets[i]
            b = offsets[i + 1]
            # The 15 distinct moments as scalars (registers), copied to m once per row.
            s00 = s01 = s02 = s03 = s04 = 0.0
            s11 = s12 = s13 = s14 = 0.0
            s22 = s23 = s24 = s33 = s34 = s44 = 0.0
            wsum = 0.0
            wr2 = 0.0
            for k in range(a, b):
                r = distances[k]
                if r < re:
                    j = indices[k]
                    w = re / r - 1.0
                    wsum += w
                    wr2 += w * r * r
                    p0 = (x[j] - x[i]) * inv_s
                    p1 = (y[j] - y[i]) * inv_s
                    p2 = p0 * p0
                    p3 = p0 * p1
                    p4 = p1 * p1
                    w0 = w * p0
                    w1 = w * p1
                    w2 = w * p2
                    s00 += w0 * p0
                    s01 += w0 * p1
                    s02 += w0 * p2
                    s03 += w0 * p3
                    s04 += w0 * p4
                    s11 += w1 * p1
                    s12 += w1 * p2
                    s13 += w1 * p3
                    s14 += w1 * p4
                    s22 += w2 * p2
                    s23 += w2 * p3
                    s24 += w2 * p4
                    s33 += w * p3 * p3
                    s34 += w * p3 * p4
                    s44 += w * p4 * p4
            m[0, 0] = s00
            m[0, 1] = m[1, 0] = s01
            m[0, 2] = m[2, 0] = s02
            m[0, 3] = m[3, 0] = s03
            m[0, 4] = m[4, 0] = s04
            m[1, 1] = s11
            m[1, 2] = m[2, 1] = s12
            m[1, 3] = m[3, 1] = s13
            m[1, 4] = m[4, 1] = s14
            m[2, 2] = s22
            m[2, 3] = m[3, 2] = s23
            m[2, 4] = m[4, 2] = s24
            m[3, 3] = s33
            m[3, 4] = m[4, 3] = s34
            m[4, 4] = s44
            norm_m = 0.0
            for c_ in range(5):
                s = 0.0
                for r_ in range(5):
                    s += abs(m[r_, c_])
                norm_m = max(norm_m, s)
            ok = _invert_in_place(m, inv, 5)
            if ok:
                norm_inv = 0.0
                for c_ in range(5):
                    s = 0.0
                    for r_ in range(5):
                        s += abs(inv[r_, c_])
                    norm_inv = max(norm_inv, s)
                ok = norm_m * norm_inv <= LSMPS_MAX_CONDITION
            if ok:
                # D = M^-1 sum w p dphi = (s phi_x, s phi_y, s^2 phi_xx/2, s^2 phi_xy, s^2 phi_yy/2)
                gx0, gx1, gx2, gx3, gx4 = inv[0, 0], inv[0, 1], inv[0, 2], inv[0, 3], inv[0, 4]
                gy0, gy1, gy2, gy3, gy4 = inv[1, 0], inv[1, 1], inv[1, 2], inv[1, 3], inv[1, 4]
                la0 = inv[2, 0] + inv[4, 0]
                la1 = inv[2, 1] + inv[4, 1]
                la2 = inv[2, 2] + inv[4, 2]
                la3 = inv[2, 3] + inv[4, 3]
                la4 = inv[2, 4] + inv[4, 4]
                for k in range(a, b):
                    r = distances[k]
                    if r < re:
                        j = indices[k]
                        w = re / r - 1.0
                        p0 = (x[j] - x[i]) * inv_s
                        p1 = (y[j] - y[i]) * inv_s
                        p2 = p0 * p0
                        p3 = p0 * p1
                        p4 = p1 * p1
                        cx[k] = w * inv_s * (gx0 * p0 + gx1 * p1 + gx2 * p2 + gx3 * p3 + gx4 * p4)
                        cy[k] = w * inv_s * (gy0 * p0 + gy1 * p1 + gy2 * p2 + gy3 * p3 + gy4 * p4)
                        cl[k] = (
                            2.0
                            * w
                            * inv_s
                            * inv_s
                            * (la0 * p0 + la1 * p1 + la2 * p2 + la3 * p3 + la4 * p4)
                        )
                    else:
                        cx[k] = 0.0
                        cy[k] = 0.0
                        cl[k] = 0.0
            else:
                # wsum = 0 only for a row with no pair inside re: all its coefficients are 0.
                g = DIMENSION / wsum if wsum > 0.0 else 0.0
                lc = 2.0 * DIMENSION / wr2 if wsum > 0.0 else 0.0
                for k in range(a, b):
                    r = distances[k]
                    if r < re:
                        j = indices[k]
                        w = re / r - 1.0
                        f = g * w / (r * r)
                        cx[k] = f * (x[j] - x[i])
                        cy[k] = f * (y[j] - y[i])
                        cl[k] = lc * w
                    else:
                        cx[k] = 0.0
                        cy[k] = 0.0
                        cl[k] = 0.0
    return cx, cy, cl
