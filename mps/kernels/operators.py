"""MPS operators and matrix assembly on CSR neighbour lists (Numba).

Conventions: neighbour lists hold every pair closer than the largest radius;
each operator takes its own radius `re` and ignores pairs at or beyond it, so
the 2.1 l0 operators are filters of the 4.0 l0 search. Rows are the first
`n_rows` particles (fluid first, then wall, then dummy particles).
Plain NumPy versions of each operator live in `mps.kernels.numpy_reference`
(tests only).

UNSIGNED: gathers x[j] index with np.uint64(j). Numba tests every signed index for
wraparound (x[-1]); an unsigned one skips the test: pressure_system 20 -> 15 ms at
N = 40,000, same results bit for bit (2026-12-14).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from mps.kernels import PARALLEL


@nb.njit(cache=True, inline="always")
def weight(r, re):
    """w(r) = re/r - 1 for r < re, else 0 (the seed's kernel)."""
    if r >= re:
        return 0.0
    return re / r - 1.0


@nb.njit(cache=True, parallel=PARALLEL)
def pair_distances(x, y, offsets, indices, n_rows):
    """Distances of the listed pairs at new positions (the lists themselves are kept)."""
    out = np.empty(offsets[n_rows], dtype=np.float64)
    for i in nb.prange(n_rows):
        for k in range(offsets[i], offsets[i + 1]):
            j = np.uint64(indices[k])
            dx = x[j] - x[i]
            dy = y[j] - y[i]
            out[k] = np.sqrt(dx * dx + dy * dy)
    return out


@nb.njit(cache=True)
def row_starts_within(offsets, distances, radius, n_rows, extra):
    """CSR row starts (int32) of rows 0..n_rows-1 holding their listed pairs closer than
    `radius` plus `extra` entries each (1: a diagonal first)."""
    starts = np.zeros(n_rows + 1, dtype=np.int32)
    for i in range(n_rows):
        c = extra
        for k in range(offsets[i], offsets[i + 1]):
            if distances[k] < radius:
                c += 1
        starts[i + 1] = starts[i] + c
    return starts


@nb.njit(cache=True)
def pairs_within(offsets, indices, distances, radius, n_rows):
    """The listed pairs of rows 0..n_rows-1 closer than `radius`, in their listed order, as
    (offsets, indices, distances). The step's lists reach the Laplacian's r_e = 4.0 l0, so a
    gradient at r_e = 2.1 l0 has nonzero coefficients on about a quarter of them; on the
    sub-list its sums skip only zero terms and so are the same to the bit."""
    counts = row_starts_within(offsets, distances, radius, n_rows, 0)
    sub_indices = np.empty(counts[n_rows], dtype=indices.dtype)
    sub_distances = np.empty(counts[n_rows], dtype=np.float64)
    for i in range(n_rows):
        m = counts[i]
        for k in range(offsets[i], offsets[i + 1]):
            if distances[k] < radius:
                sub_indices[m] = indices[k]
                sub_distances[m] = distances[k]
                m += 1
    return counts, sub_indices, sub_distances


@nb.njit(cache=True, parallel=PARALLEL)
def number_density(offsets, indices, distances, re, n_rows):
    """n_i = sum_j w(r_ij) over every listed neighbour."""
    n = np.zeros(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            s += weight(distances[k], re)
        n[i] = s
    return n


@nb.njit(cache=True, parallel=PARALLEL)
def laplacian(phi, offsets, indices, distances, re, coef, n_rows):
    """coef * sum_j (phi_j - phi_i) w_ij, with coef = 2d/(lambda n0)."""
    out = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        pi = phi[i]
        for k in range(offsets[i], offsets[i + 1]):
            s += (phi[indices[k]] - pi) * weight(distances[k], re)
        out[i] = coef * s
    return out


@nb.njit(cache=True, parallel=PARALLEL)
def ghost_laplacian_term(phi, offsets, indices, distances, re, coef, n_rows, first_ghost):
    """coef * sum over ghost neighbours j >= first_ghost of w_ij phi_j (the implicit RHS part)."""
    out = np.zeros(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j >= first_ghost:
                s += phi[j] * weight(distances[k], re)
        out[i] = coef * s
    return out


@nb.njit(cache=True, parallel=PARALLEL)
def gradient_min_reference(p, x, y, offsets, indices, distances, re, d_over_n0, n_rows):
    """(d/n0) sum_j (p_j - p_hat_i) r_ij w / r^2, p_hat_i = min(p_i, min_j p_j) within re."""
    gx = np.empty(n_rows, dtype=np.float64)
    gy = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        p_hat = p[i]
        for k in range(offsets[i], offsets[i + 1]):
            pj = p[np.uint64(indices[k])]
            if distances[k] < re and pj < p_hat:
                p_hat = pj
        sx = 0.0
        sy = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < re:
                j = np.uint64(indices[k])
                f = (p[j] - p_hat) * (re / r - 1.0) / (r * r)
                sx += f * (x[j] - x[i])
                sy += f * (y[j] - y[i])
        gx[i] = d_over_n0 * sx
        gy[i] = d_over_n0 * sy
    return gx, gy


@nb.njit(cache=True, parallel=PARALLEL)
def divergence(u, v, x, y, offsets, indices, distances, re, d_over_n0, n_rows):
    """(d/n0) sum_j (u_j - u_i) . r_ij w / r^2."""
    out = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < re:
                j = indices[k]
                s += ((u[j] - u[i]) * (x[j] - x[i]) + (v[j] - v[i]) * (y[j] - y[i])) * (
                    (re / r - 1.0) / (r * r)
                )
        out[i] = d_over_n0 * s
    return out


@nb.njit(cache=True, parallel=PARALLEL)
def laplacian_matrix(offsets, indices, distances, re, coef, n_rows, n_diag):
    """The Laplacian as CSR (indptr, indices, data) over the first n_rows particles.

    Off-diagonal entries coef w_ij for neighbours j < n_rows; the diagonal is
    -coef sum w_ij over neighbours j < n_diag. With n_diag = n_rows the matrix
    is a graph Laplacian (rows sum to zero: the Neumann-like wall treatment of
    the classic MPS, whose dummy particles are not in the pressure equation);
    with n_diag > n_rows the other neighbours carry known (ghost) values whose
    part goes to the right-hand side. Columns in neighbour-list order (not
    sorted), diagonal first; symmetric when the pair list is. Also returns the
    position of each row's diagonal entry in `data`.
    """
    counts = np.empty(n_rows, dtype=np.int64)
    for i in nb.prange(n_rows):
        c = 1
        for k in range(offsets[i], offsets[i + 1]):
            if indices[k] < n_rows and distances[k] < re:
                c += 1
        counts[i] = c
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    total = 0
    for i in range(n_rows):
        total += counts[i]
        indptr[i + 1] = total
    cols = np.empty(total, dtype=np.int32)
    data = np.empty(total, dtype=np.float64)
    diagonal = np.empty(n_rows, dtype=np.int32)
    for i in nb.prange(n_rows):
        # The diagonal leads each row; the other columns follow the neighbour list's order.
        m = indptr[i] + 1
        diag = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            r = distances[k]
            if r >= re:
                continue
            w = re / r - 1.0
            if j < n_diag:
                diag -= w
            if j < n_rows:
                cols[m] = j
                data[m] = coef * w
                m += 1
        cols[indptr[i]] = i
        data[indptr[i]] = coef * diag
        diagonal[i] = indptr[i]
    return indptr, cols, data, diagonal


@nb.njit(cache=True)
def mirror_interpolation(qx, qy, x, y, offsets, indices, distances, radius, l0):
    """Weights of a weighted linear least-squares fit at each query point (CSR rows).

    phi(q) ~ sum_k a_k phi_k is exact for linear fields; the MPS weight
    radius/r - 1 makes it interpolate a particle that sits on the point.
    Falls back to the weighted mean where fewer than three points or a
    degenerate cloud make the fit ill-posed.
    """
    nq = qx.size
    coef = np.zeros(offsets[nq], dtype=np.float64)
    for q in range(nq):
        a = offsets[q]
        b = offsets[q + 1]
        hit = -1
        for k in range(a, b):
            if distances[k] < 1e-9 * l0:
                hit = k
                break
        if hit >= 0:
            coef[hit] = 1.0
            continue
        # Normal equations M c = e1 for the basis (1, dx/l0, dy/l0).
        m00 = m01 = m02 = m11 = m12 = m22 = 0.0
        wsum = 0.0
        for k in range(a, b):
            r = distances[k]
            w = radius / r - 1.0
            j = indices[k]
            ex = (x[j] - qx[q]) / l0
            ey = (y[j] - qy[q]) / l0
            m00 += w
            m01 += w * ex
            m02 += w * ey
            m11 += w * ex * ex
            m12 += w * ex * ey
            m22 += w * ey * ey
            wsum += w
        if wsum <= 0.0:
            continue
        # First row of the inverse of the symmetric 3 x 3 matrix (cofactors).
        c0 = m11 * m22 - m12 * m12
        c1 = -(m01 * m22 - m12 * m02)
        c2 = m01 * m12 - m11 * m02
        det = m00 * c0 + m01 * c1 + m02 * c2
        if b - a >= 3 and abs(det) > 1e-10 * wsum * wsum * wsum:
            for k in range(a, b):
                r = distances[k]
                w = radius / r - 1.0
                j = indices[k]
                ex = (x[j] - qx[q]) / l0
                ey = (y[j] - qy[q]) / l0
                coef[k] = w * (c0 + c1 * ex + c2 * ey) / det
        else:
            for k in range(a, b):
                coef[k] = (radius / distances[k] - 1.0) / wsum
    return coef


@nb.njit(cache=True)
def ghost_block(offsets, indices, distances, re, coef, n_rows, first_ghost, n_ghost):
    """CSR (indptr, indices, data) of coef w_ij: rows < n_rows, ghost columns j - first_ghost."""
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    for i in range(n_rows):
        c = 0
        for k in range(offsets[i], offsets[i + 1]):
            if indices[k] >= first_ghost and distances[k] < re:
                c += 1
        indptr[i + 1] = indptr[i] + c
    cols = np.empty(indptr[n_rows], dtype=np.int32)
    data = np.empty(indptr[n_rows], dtype=np.float64)
    for i in range(n_rows):
        m = indptr[i]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            r = distances[k]
            if j >= first_ghost and r < re:
                cols[m] = j - first_ghost
                data[m] = coef * (re / r - 1.0)
                m += 1
    return indptr, cols, data


@nb.njit(cache=True)
def laplacian_rows(offsets, indices, distances, re, coef, n_rows):
    """The Laplacian's rows < n_rows over every listed particle as CSR (indptr, cols, data,
    diagonal): laplacian_matrix(..., n_rows, n_diag = all) with the ghost columns kept
    (column j is particle j), i.e. [L_ff | L_fg] of the implicit solves in one matrix
    and one pass. Diagonal first in each row; its position in data is returned."""
    indptr = row_starts_within(offsets, distances, re, n_rows, 1)
    cols = np.empty(indptr[n_rows], dtype=np.int32)
    data = np.empty(indptr[n_rows], dtype=np.float64)
    diagonal = np.empty(n_rows, dtype=np.int32)
    for i in range(n_rows):
        m = indptr[i] + 1
        diag = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r >= re:
                continue
            w = re / r - 1.0
            diag -= w
            cols[m] = indices[k]
            data[m] = coef * w
            m += 1
        cols[indptr[i]] = i
        data[indptr[i]] = coef * diag
        diagonal[i] = indptr[i]
    return indptr, cols, data, diagonal


@nb.njit(cache=True)
def join_ghost_columns(l_ptr, l_cols, l_data, g_ptr, g_cols, g_data, first_ghost):
    """[L | G] as one CSR (indptr, cols, data): row i is L's row then G's row, G's columns
    shifted by first_ghost (so column j is particle j), for the pair-matrix (LSMPS) path."""
    n = l_ptr.size - 1
    indptr = np.zeros(n + 1, dtype=np.int32)
    for i in range(n):
        indptr[i + 1] = indptr[i] + (l_ptr[i + 1] - l_ptr[i]) + (g_ptr[i + 1] - g_ptr[i])
    cols = np.empty(indptr[n], dtype=np.int32)
    data = np.empty(indptr[n], dtype=np.float64)
    for i in range(n):
        m = indptr[i]
        for q in range(l_ptr[i], l_ptr[i + 1]):
            cols[m] = l_cols[q]
            data[m] = l_data[q]
            m += 1
        for q in range(g_ptr[i], g_ptr[i + 1]):
            cols[m] = g_cols[q] + first_ghost
            data[m] = g_data[q]
            m += 1
    return indptr, cols, data


@nb.njit(cache=True)
def drop_weak_couplings(indptr, cols, data, threshold):
    """The graph Laplacian keeping only off-diagonal entries with |a_ij| > threshold (CSR).

    The diagonal (first in each row, as laplacian_matrix writes it) is reset to minus
    the sum of the kept entries, so rows still sum to zero. Used as a cheaper matrix
    for the pressure preconditioner; the Krylov method still iterates on the full one.
    Symmetric input gives symmetric output (the test is on |a_ij| alone).
    """
    n = indptr.size - 1
    out_ptr = np.zeros(n + 1, dtype=np.int32)
    for i in range(n):
        c = 1
        for k in range(indptr[i] + 1, indptr[i + 1]):
            if abs(data[k]) > threshold:
                c += 1
        out_ptr[i + 1] = out_ptr[i] + c
    out_cols = np.empty(out_ptr[n], dtype=np.int32)
    out_data = np.empty(out_ptr[n], dtype=np.float64)
    for i in range(n):
        m = out_ptr[i] + 1
        diag = 0.0
        for k in range(indptr[i] + 1, indptr[i + 1]):
            if abs(data[k]) > threshold:
                out_cols[m] = cols[k]
                out_data[m] = data[k]
                diag -= data[k]
                m += 1
        out_cols[out_ptr[i]] = i
        out_data[out_ptr[i]] = diag
    return out_ptr, out_cols, out_data


@nb.njit(cache=True)
def pressure_system(x, y, offsets, indices, re_laplacian, re_density, coef, n_rows, power=0):
    """The pressure step's pair work in one pass over the lists at positions (x, y).

    Returns (distances, number density at re_density over rows < n_rows, and the
    CSR (indptr, cols, data) of laplacian_matrix(..., re_laplacian, coef, n_rows,
    n_rows)): the same values as pair_distances, number_density and laplacian_matrix
    called one after the other, with each distance computed and read once.
    power > 0: the pair weight is w(r) / r^power instead of w(r) (the matrix matched to
    the velocity sources, see mps.ppe_sources.MATCHED_POWER); power 0 is the standard matrix.
    """
    dist = np.empty(offsets[n_rows], dtype=np.float64)
    density = np.empty(n_rows, dtype=np.float64)
    counts = np.empty(n_rows, dtype=np.int64)
    for i in range(n_rows):
        s = 0.0
        c = 1
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            ju = np.uint64(j)  # unsigned: no negative-index wraparound test (see UNSIGNED)
            dx = x[ju] - x[i]
            dy = y[ju] - y[i]
            r = np.sqrt(dx * dx + dy * dy)
            dist[k] = r
            s += weight(r, re_density)
            if j < n_rows and r < re_laplacian:
                c += 1
        density[i] = s
        counts[i] = c
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    for i in range(n_rows):
        indptr[i + 1] = indptr[i] + counts[i]
    cols = np.empty(indptr[n_rows], dtype=np.int32)
    data = np.empty(indptr[n_rows], dtype=np.float64)
    for i in range(n_rows):
        m = indptr[i] + 1
        diag = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = dist[k]
            j = indices[k]
            if r >= re_laplacian or j >= n_rows:
                continue
            w = re_laplacian / r - 1.0
            if power > 0:
                w /= r**power
            diag -= w
            cols[m] = j
            data[m] = coef * w
            m += 1
        cols[indptr[i]] = i
        data[indptr[i]] = coef * diag
    return dist, density, indptr, cols, data


@nb.njit(cache=True, parallel=PARALLEL)
def number_density_rate(u, v, x, y, offsets, indices, distances, re, n_rows):
    """Dn_i/Dt = -sum_j (re/r^3) (r_ij . u_ij) for r < re: the time derivative of the
    number density with w = re/r - 1 (dw/dr = -re/r^2), exact for the given velocities
    (Khayyer & Gotoh 2009). u, v over every listed particle."""
    out = np.empty(n_rows, dtype=np.float64)
    for i in nb.prange(n_rows):
        s = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            r = distances[k]
            if r < re:
                j = indices[k]
                s += ((u[j] - u[i]) * (x[j] - x[i]) + (v[j] - v[i]) * (y[j] - y[i])) * (
                    re / (r * r * r)
                )
        out[i] = -s
    return out


@nb.njit(cache=True)
def pair_matrix(coef, offsets, indices, n_rows, n_diag):
    """The pair operator sum_k coef[k] (phi_j - phi_i) as CSR (indptr, cols, data, diagonal).

    The pair_operator counterpart of laplacian_matrix: off-diagonal coef[k] for columns
    j < n_rows, diagonal -sum coef[k] over columns j < n_diag (n_diag = every particle when
    the ghost columns go in a ghost block). Pairs with coef[k] == 0 (outside the operator's
    radius) are left out. Diagonal first in each row; its position in data is returned.
    """
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    for i in range(n_rows):
        c = 1
        for k in range(offsets[i], offsets[i + 1]):
            if indices[k] < n_rows and coef[k] != 0.0:
                c += 1
        indptr[i + 1] = indptr[i] + c
    cols = np.empty(indptr[n_rows], dtype=np.int32)
    data = np.empty(indptr[n_rows], dtype=np.float64)
    diagonal = np.empty(n_rows, dtype=np.int32)
    for i in range(n_rows):
        m = indptr[i] + 1
        diag = 0.0
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            a = coef[k]
            if a == 0.0:
                continue
            if j < n_diag:
                diag -= a
            if j < n_rows:
                cols[m] = j
                data[m] = a
                m += 1
        cols[indptr[i]] = i
        data[indptr[i]] = diag
        diagonal[i] = indptr[i]
    return indptr, cols, data, diagonal


@nb.njit(cache=True)
def pair_ghost_block(coef, offsets, indices, n_rows, first_ghost):
    """CSR (indptr, cols, data) of coef[k] over rows < n_rows and ghost columns j - first_ghost
    (the ghost part of pair_matrix, as ghost_block is of laplacian_matrix)."""
    indptr = np.zeros(n_rows + 1, dtype=np.int32)
    for i in range(n_rows):
        c = 0
        for k in range(offsets[i], offsets[i + 1]):
            if indices[k] >= first_ghost and coef[k] != 0.0:
                c += 1
        indptr[i + 1] = indptr[i] + c
    cols = np.empty(indptr[n_rows], dtype=np.int32)
    data = np.empty(indptr[n_rows], dtype=np.float64)
    for i in range(n_rows):
        m = indptr[i]
        for k in range(offsets[i], offsets[i + 1]):
            j = indices[k]
            if j >= first_ghost and coef[k] != 0.0:
                cols[m] = j - first_ghost
                data[m] = coef[k]
                m += 1
    return indptr, cols, data


# ---------------------------------------------------------------- BiCGSTAB vector updates
# The implicit solves' BiCGSTAB (mps.diffusion.jacobi_bicgstab) in a few fused passes over
# its vectors: scipy's loop makes about twenty (temporaries, copies, separate norms and
# dots). The operator is M x = x - alpha y with y a product the caller makes; the Jacobi
# preconditioner is inv_diag.


@nb.njit(cache=True)
def bicgstab_direction(p, r, v, beta, omega, inv_diag, phat, first):
    """p = r (first) or (p - omega v) beta + r; phat = inv_diag p (in place)."""
    for i in range(p.size):
        if first:
            p[i] = r[i]
        else:
            p[i] = (p[i] - omega * v[i]) * beta + r[i]
        phat[i] = inv_diag[i] * p[i]


@nb.njit(cache=True)
def bicgstab_operator(x, y, alpha, rtilde, out):
    """out = x - alpha y (the operator applied to x, given y); returns (rtilde . out, out . out)
    (with rtilde = s: the two dots of omega = t . s / t . t)."""
    dot = 0.0
    sq = 0.0
    for i in range(x.size):
        o = x[i] - alpha * y[i]
        out[i] = o
        dot += rtilde[i] * o
        sq += o * o
    return dot, sq


@nb.njit(cache=True)
def bicgstab_half_step(r, v, step, inv_diag, shat):
    """r -= step v (r becomes s); shat = inv_diag s; returns s . s."""
    sq = 0.0
    for i in range(r.size):
        s = r[i] - step * v[i]
        r[i] = s
        shat[i] = inv_diag[i] * s
        sq += s * s
    return sq


@nb.njit(cache=True)
def bicgstab_update(x, phat, shat, step, omega, r, t, rtilde):
    """x += step phat; x += omega shat; r -= omega t; returns (r . r, rtilde . r)."""
    sq = 0.0
    dot = 0.0
    for i in range(x.size):
        x[i] = (x[i] + step * phat[i]) + omega * shat[i]
        ri = r[i] - omega * t[i]
        r[i] = ri
        sq += ri * ri
        dot += rtilde[i] * ri
    return sq, dot
