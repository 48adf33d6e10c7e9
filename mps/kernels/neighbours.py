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
def _count_row(px, py, self_index, x, y, r2max, start, order, x0, y0, cell, ncx, ncy, jmax, reach):
    cx, cy = _cell_index(px, py, x0, y0, cell, ncx, ncy)
    count = 0
    for gy in range(max(cy - reach, 0), min(cy + reach + 1, ncy)):
        for gx in range(max(cx - reach, 0), min(cx + reach + 1, ncx)):
            c = gy * ncx + gx
            for k in range(start[c], start[c + 1]):
                dx = x[k] - px
                dy = y[k] - py
                if dx * dx + dy * dy < r2max:
                    j = order[k]
                    if j != self_index and j < jmax:
                        count += 1
    return count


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


@nb.njit(cache=True, parallel=PARALLEL)
def _search(qx, qy, self_offset, x, y, radius, start, order, x0, y0, cell, ncx, ncy, jmax):
    nq = qx.size
    r2 = radius * radius
    reach = int(np.ceil(radius / cell - 1e-12))  # cells to visit on each side
    # Coordinates in cell order, so the candidate loops read memory contiguously.
    xs = x[order]
    ys = y[order]
    counts = np.empty(nq, dtype=np.int64)
    for i in nb.prange(nq):
        counts[i] = _count_row(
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
        )
    offsets = np.zeros(nq + 1, dtype=np.int32)
    total = 0
    for i in range(nq):
        total += counts[i]
        offsets[i + 1] = total
    indices = np.empty(total, dtype=np.int32)
    distances = np.empty(total, dtype=np.float64)
    for i in nb.prange(nq):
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
            indices,
            distances,
            offsets[i],
        )
    return offsets, indices, distances


def bin_into(grid: CellGrid, x: np.ndarray, y: np.ndarray):
    """Particles sorted into the grid's cells: (cell_start, cell_particles)."""
    return bin_particles(x, y, grid.x0, grid.y0, grid.cell, grid.ncx, grid.ncy)


def neighbour_lists(x: np.ndarray, y: np.ndarray, radius: float, grid: CellGrid, bins=None):
    """All pairs closer than `radius`: CSR (offsets, indices, distances) over every particle."""
    start, order = bins if bins is not None else bin_into(grid, x, y)
    g = grid
    return _search(x, y, 0, x, y, radius, start, order, g.x0, g.y0, g.cell, g.ncx, g.ncy, x.size)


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
