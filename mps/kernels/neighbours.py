"""Cell-list neighbour search, O(N) to build and to query.

One search per step at the largest radius (the Laplacian's r_e); smaller radii
are filters of the same lists. Lists are CSR: row i's neighbours are
``indices[offsets[i]:offsets[i + 1]]`` (in cell order, self excluded) with their
distances in ``distances``; the relation is symmetric.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from mps.kernels import PARALLEL

INDEX = np.int32


@dataclass(frozen=True)
class CellGrid:
    """A uniform grid of square cells over a rectangle; searches visit ceil(radius/cell) cells
    on each side (cells of half the radius: a 5 x 5 block of area 6.25 r^2 instead of 3 x 3
    cells of area 9 r^2 holds the candidates)."""

    x0: float
    y0: float
    cell: float
    ncx: int
    ncy: int

    @staticmethod
    def covering(x_min: float, y_min: float, x_max: float, y_max: float, radius: float):
        half = 0.5 * radius
        ncx = max(1, int(np.floor((x_max - x_min) / half)))
        ncy = max(1, int(np.floor((y_max - y_min) / half)))
        cell = max((x_max - x_min) / ncx, (y_max - y_min) / ncy)
        return CellGrid(float(x_min), float(y_min), float(cell), ncx, ncy)


@nb.njit(cache=True)
def _cell_index(xi, yi, x0, y0, cell, ncx, ncy):
    cx = int(np.floor((xi - x0) / cell))
    cy = int(np.floor((yi - y0) / cell))
    cx = min(max(cx, 0), ncx - 1)
    cy = min(max(cy, 0), ncy - 1)
    return cx, cy


@nb.njit(cache=True)
def bin_particles(x, y, x0, y0, cell, ncx, ncy):
    """Counting sort of particles into cells: (cell_start, cell_particles), each cell ascending."""
    n = x.size
    start = np.zeros(ncx * ncy + 1, dtype=np.int64)
    cell_of = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx, cy = _cell_index(x[i], y[i], x0, y0, cell, ncx, ncy)
        c = cy * ncx + cx
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(ncx * ncy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    return start, order


@nb.njit(cache=True)
def _fill_row(
    px,
    py,
    self_index,
    x,
    y,
    r2max,
    start,
    order,
    x0,
    y0,
    cell,
    ncx,
    ncy,
    jmax,
    reach,
    out_j,
    out_d,
    a,
):
    cx, cy = _cell_index(px, py, x0, y0, cell, ncx, ncy)
    m = a
    for gy in range(max(cy - reach, 0), min(cy + reach + 1, ncy)):
        for gx in range(max(cx - reach, 0), min(cx + reach + 1, ncx)):
            c = gy * ncx + gx
            for k in range(start[c], start[c + 1]):
                dx = x[k] - px
                dy = y[k] - py
                d2 = dx * dx + dy * dy
                if d2 < r2max:
                    j = order[k]
                    if j != self_index and j < jmax:
                        out_j[m] = j
                        out_d[m] = np.sqrt(d2)
                        m += 1
    return m


@nb.njit(cache=True)
def _candidates(px, py, start, x0, y0, cell, ncx, ncy, reach):
    """How many particles the cells around (px, py) hold: a bound on its neighbour count."""
    cx, cy = _cell_index(px, py, x0, y0, cell, ncx, ncy)
    count = 0
    for gy in range(max(cy - reach, 0), min(cy + reach + 1, ncy)):
        lo = gy * ncx + max(cx - reach, 0)
        hi = gy * ncx + min(cx + reach + 1, ncx)
        count += start[hi] - start[lo]
    return count


@nb.njit(cache=True, parallel=PARALLEL)
def _search(qx, qy, self_offset, x, y, radius, start, order, x0, y0, cell, ncx, ncy, jmax):
    nq = qx.size
    r2 = radius * radius
    reach = int(np.ceil(radius / cell - 1e-12))  # cells to visit on each side
    # Coordinates in cell order, so the candidate loops read memory contiguously.
    xs = x[order]
    ys = y[order]
    # One distance pass: each row fills a slot as long as its candidate count (a cheap
    # bound from the cell starts), then the rows are packed. (Counting first and filling
    # second computed every distance twice: 1.3x slower for all pairs, 1.7x for the
    # mirror points, hot_blob N = 2500, 2026-12-14.)
    slot = np.empty(nq + 1, dtype=np.int64)
    slot[0] = 0
    for i in range(nq):
        slot[i + 1] = slot[i] + _candidates(qx[i], qy[i], start, x0, y0, cell, ncx, ncy, reach)
    scratch_j = np.empty(slot[nq], dtype=np.int32)
    scratch_d = np.empty(slot[nq], dtype=np.float64)
    counts = np.empty(nq, dtype=np.int64)
    for i in nb.prange(nq):
        counts[i] = (
            _fill_row(
                qx[i],
                qy[i],
                i + self_offset,
                xs,
                ys,
                r2,
                start,
                order,
                x0,
                y0,
                cell,
                ncx,
                ncy,
                jmax,
                reach,
                scratch_j,
                scratch_d,
                slot[i],
            )
            - slot[i]
        )
    offsets = np.zeros(nq + 1, dtype=np.int32)
    total = 0
    for i in range(nq):
        total += counts[i]
        offsets[i + 1] = total
    indices = np.empty(total, dtype=np.int32)
    distances = np.empty(total, dtype=np.float64)
    for i in nb.prange(nq):
        a = slot[i]
        m = offsets[i]
        for k in range(counts[i]):
            indices[m + k] = scratch_j[a + k]
            distances[m + k] = scratch_d[a + k]
    return offsets, indices, distances


@nb.njit(cache=True)
def _symmetric_search(x, y, radius, start, order, x0, y0, cell, ncx, ncy):
    """All pairs closer than radius, each distance computed once (half the cell stencil).

    Particle a (in cell order) meets the later particles of its own cell and every
    particle of the cells after it in the stencil (the row above and the cells to its
    right); each pair found is written to both rows. Measured 1.6x faster than visiting
    the whole stencil from both ends (hot_blob N = 2500, 2026-12-14). Pairs are stored
    as particle indices and counted as they are found (not in a separate pass over the
    pairs through the cell order), and gathers and scatters index with unsigned integers
    (no wraparound test, see mps.kernels.operators UNSIGNED): the same lists in 0.75-0.85
    of the CPU time at N = 40,000 (CPU medians 40-48 -> 34-38 ms on a loaded machine,
    2026-12-14).
    """
    n = x.size
    r2 = radius * radius
    reach = int(np.ceil(radius / cell - 1e-12))
    xs = x[order]
    ys = y[order]
    ncell = ncx * ncy
    # A bound on each cell's pair count: its particles times those of its half stencil.
    slot = np.zeros(ncell + 1, dtype=np.int64)
    for c in range(ncell):
        cy = c // ncx
        cx = c - cy * ncx
        inside = start[c + 1] - start[c]
        later = 0
        for gy in range(cy, min(cy + reach + 1, ncy)):
            lo = gy * ncx + (cx + 1 if gy == cy else max(cx - reach, 0))
            hi = gy * ncx + min(cx + reach + 1, ncx)
            if hi > lo:
                later += start[hi] - start[lo]
        slot[c + 1] = slot[c] + inside * later + inside * (inside - 1) // 2
    pair_a = np.empty(slot[ncell], dtype=np.int32)
    pair_b = np.empty(slot[ncell], dtype=np.int32)
    pair_d = np.empty(slot[ncell], dtype=np.float64)
    counts = np.zeros(n, dtype=np.int64)
    m = 0
    for c in range(ncell):
        cy = c // ncx
        cx = c - cy * ncx
        for a in range(start[c], start[c + 1]):
            px = xs[a]
            py = ys[a]
            pi = order[a]
            first = m
            for b in range(a + 1, start[c + 1]):
                dx = xs[np.uint64(b)] - px
                dy = ys[np.uint64(b)] - py
                d2 = dx * dx + dy * dy
                if d2 < r2:
                    j = order[np.uint64(b)]
                    pair_a[m] = pi
                    pair_b[m] = j
                    pair_d[m] = np.sqrt(d2)
                    counts[np.uint64(j)] += 1
                    m += 1
            for gy in range(cy, min(cy + reach + 1, ncy)):
                lo = gy * ncx + (cx + 1 if gy == cy else max(cx - reach, 0))
                hi = gy * ncx + min(cx + reach + 1, ncx)
                if hi <= lo:
                    continue
                for b in range(start[lo], start[hi]):
                    dx = xs[np.uint64(b)] - px
                    dy = ys[np.uint64(b)] - py
                    d2 = dx * dx + dy * dy
                    if d2 < r2:
                        j = order[np.uint64(b)]
                        pair_a[m] = pi
                        pair_b[m] = j
                        pair_d[m] = np.sqrt(d2)
                        counts[np.uint64(j)] += 1
                        m += 1
            counts[pi] += m - first
    offsets = np.zeros(n + 1, dtype=np.int32)
    for i in range(n):
        offsets[i + 1] = offsets[i] + counts[i]
    fill = offsets[:-1].astype(np.int64)
    indices = np.empty(offsets[n], dtype=np.int32)
    distances = np.empty(offsets[n], dtype=np.float64)
    for k in range(m):
        i = np.uint64(pair_a[k])
        j = np.uint64(pair_b[k])
        fi = np.uint64(fill[i])
        fj = np.uint64(fill[j])
        indices[fi] = j
        distances[fi] = pair_d[k]
        fill[i] += 1
        indices[fj] = i
        distances[fj] = pair_d[k]
        fill[j] += 1
    return offsets, indices, distances


def bin_into(grid: CellGrid, x: np.ndarray, y: np.ndarray):
    """Particles sorted into the grid's cells: (cell_start, cell_particles)."""
    return bin_particles(x, y, grid.x0, grid.y0, grid.cell, grid.ncx, grid.ncy)


def neighbour_lists(x: np.ndarray, y: np.ndarray, radius: float, grid: CellGrid, bins=None):
    """All pairs closer than `radius`: CSR (offsets, indices, distances) over every particle."""
    start, order = bins if bins is not None else bin_into(grid, x, y)
    g = grid
    return _symmetric_search(x, y, radius, start, order, g.x0, g.y0, g.cell, g.ncx, g.ncy)


def points_near(
    qx: np.ndarray,
    qy: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    radius: float,
    grid: CellGrid,
    n_candidates: int,
    bins=None,
):
    """For each query point, the particles j < n_candidates closer than `radius` (CSR)."""
    start, order = bins if bins is not None else bin_into(grid, x, y)
    g = grid
    # A self index below zero never matches, so no candidate is excluded as "self".
    no_self = -x.size - qx.size - 1
    return _search(
        qx, qy, no_self, x, y, radius, start, order, g.x0, g.y0, g.cell, g.ncx, g.ncy, n_candidates
    )
