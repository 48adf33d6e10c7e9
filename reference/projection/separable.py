"""Solves of the separable implicit operators on a rectangle, in place.

(I - c L) x = r and the pure-Neumann Poisson equation L x = r, L = Lxx + Lyy with the
walls' conditions: each 1-D factor is diagonalised by a discrete sine or cosine
transform (scipy.fft); the other axis is transformed too ("transform") or swept as
one tridiagonal system per mode ("tridiagonal", Thomas algorithm in Numba, the LU
factors cached per c).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
import scipy.fft as sfft


def _direct_transforms() -> dict[str, Callable[..., np.ndarray]] | None:
    """scipy's pocketfft r2r entry points, called without scipy.fft's dispatch layers.

    Eight transforms a step make the dispatch (about 13 us a call) a few per cent of a
    200 x 200 step. The entry points are private, so they are used only if they give,
    on a probe, exactly what the public scipy.fft functions give; otherwise None.
    """
    try:
        from scipy.fft._pocketfft import pypocketfft
    except ImportError:
        return None
    transforms = {"dst": pypocketfft.dst, "dct": pypocketfft.dct}
    probe = np.random.default_rng(0).standard_normal((3, 8))
    try:
        for kind, transform in transforms.items():
            for kind_type in (1, 2, 4):
                forward = transform(probe.copy(), kind_type, (1,), 0, None, 1, False)
                inverse_type = {2: 3, 3: 2}.get(kind_type, kind_type)
                inverse = transform(probe.copy(), inverse_type, (1,), 2, None, 1, False)
                public = getattr(sfft, kind)(probe, type=kind_type, axis=1)
                public_inverse = getattr(sfft, "i" + kind)(probe, type=kind_type, axis=1)
                if not (
                    np.array_equal(forward, public) and np.array_equal(inverse, public_inverse)
                ):
                    return None
    except (TypeError, ValueError):
        return None
    return transforms


_DIRECT_TRANSFORMS = _direct_transforms()


@dataclass(frozen=True)
class Axis:
    """One 1-D factor of a separable Laplacian: its transform pair and eigenvalues."""

    kind: str  # "dst" or "dct"
    kind_type: int
    eigenvalues: np.ndarray  # of the 3-point second difference, divided by h^2
    h: float
    # The ghost value beyond each end is ghost * (end value): -1 Dirichlet on a cell
    # grid, +1 Neumann, 0 for face unknowns whose wall value is zero.
    lo_ghost: float
    hi_ghost: float

    def forward(self, a: np.ndarray, axis: int) -> np.ndarray:
        """Unnormalised transform, in place (`a`: float64, may be a strided view)."""
        if _DIRECT_TRANSFORMS is not None:
            return _DIRECT_TRANSFORMS[self.kind](a, self.kind_type, (axis,), 0, a, 1, False)
        return getattr(sfft, self.kind)(a, type=self.kind_type, axis=axis, overwrite_x=True)

    def inverse(self, a: np.ndarray, axis: int) -> np.ndarray:
        """The inverse of `forward` (scipy's "backward" normalisation), in place."""
        if _DIRECT_TRANSFORMS is not None:
            inverse_type = {2: 3, 3: 2}.get(self.kind_type, self.kind_type)
            return _DIRECT_TRANSFORMS[self.kind](a, inverse_type, (axis,), 2, a, 1, False)
        return getattr(sfft, "i" + self.kind)(a, type=self.kind_type, axis=axis, overwrite_x=True)


def cell_axis(n: int, h: float, lo_dirichlet: bool, hi_dirichlet: bool) -> Axis:
    """Cell-centred unknowns; ghost = -value (Dirichlet) or +value (Neumann) at each end."""
    k = np.arange(n, dtype=np.float64)
    if lo_dirichlet and hi_dirichlet:
        kind, kind_type, theta = "dst", 2, np.pi * (k + 1) / (2 * n)
    elif not lo_dirichlet and not hi_dirichlet:
        kind, kind_type, theta = "dct", 2, np.pi * k / (2 * n)
    elif lo_dirichlet:
        kind, kind_type, theta = "dst", 4, np.pi * (2 * k + 1) / (4 * n)
    else:
        kind, kind_type, theta = "dct", 4, np.pi * (2 * k + 1) / (4 * n)
    ghosts = (-1.0 if lo_dirichlet else 1.0, -1.0 if hi_dirichlet else 1.0)
    return Axis(kind, kind_type, -4.0 * np.sin(theta) ** 2 / h**2, h, *ghosts)


def face_axis(n_cells: int, h: float) -> Axis:
    """Face-centred normal velocity: n_cells - 1 interior unknowns, zero on both walls."""
    m = n_cells - 1
    k = np.arange(m, dtype=np.float64)
    eigenvalues = -4.0 * np.sin(np.pi * (k + 1) / (2 * (m + 1))) ** 2 / h**2
    return Axis("dst", 1, eigenvalues, h, 0.0, 0.0)


FACTOR_CACHE_SIZE = 4  # Helmholtz factorisations kept per solver (dt takes few values)


class SeparableSolver:
    """Solves (I - c L) x = r, or L x = r, for L = Lxx + Lyy on a (ny, nx) array, in place.

    "transform": sine/cosine transforms along both axes, a division, and back.
    "tridiagonal": transforms along one axis only (`transform_axis`: 1 = x, the
    default, 0 = y); each mode is then a tridiagonal system along the other axis.
    Its LU factors depend only on c, so they are computed once per value of c and
    reused (dt between events takes few values); the solve is then two sweeps
    (same solution to round-off, fewer transforms).
    """

    def __init__(
        self, x_axis: Axis, y_axis: Axis, method: str = "tridiagonal", transform_axis: int = 1
    ) -> None:
        self.x_axis = x_axis
        self.y_axis = y_axis
        self.method = method
        self.eigenvalues = y_axis.eigenvalues[:, None] + x_axis.eigenvalues[None, :]
        # The transformed axis and the axis of the tridiagonal sweeps.
        self.transform_axis = transform_axis
        self._transformed = x_axis if transform_axis == 1 else y_axis
        self._swept = y_axis if transform_axis == 1 else x_axis
        self._factors: dict[float, np.ndarray] = {}
        self._poisson_factor: np.ndarray | None = None
        self._symbols: dict[float, np.ndarray] = {}

    def _tridiagonal_factor(self, alpha: np.ndarray, offdiag: float, pin: bool) -> np.ndarray:
        swept = self._swept
        inverse_pivot = np.empty_like(self.eigenvalues)
        # The kernel factorises down columns; for sweeps along x it gets the transpose.
        target = inverse_pivot if self.transform_axis == 1 else inverse_pivot.T
        _thomas_factor_kernel(alpha, offdiag, swept.lo_ghost, swept.hi_ghost, pin, target)
        return inverse_pivot

    def _helmholtz_factor(self, c: float) -> np.ndarray:
        factor = self._factors.get(c)
        if factor is None:
            if len(self._factors) >= FACTOR_CACHE_SIZE:
                self._factors.pop(next(iter(self._factors)))
            factor = self._tridiagonal_factor(
                1.0 - c * self._transformed.eigenvalues, -c / self._swept.h**2, False
            )
            self._factors[c] = factor
        return factor

    def _tridiagonal_solve(
        self, a: np.ndarray, factor: np.ndarray, offdiag: float, pin: bool
    ) -> np.ndarray:
        axis = self.transform_axis
        modes = self._transformed.forward(a, axis)
        if axis == 1:
            _thomas_solve_kernel(modes, factor, offdiag, pin)
        else:
            _thomas_rows_solve_kernel(modes, factor, offdiag)
        return self._transformed.inverse(modes, axis)

    def _transform_solve(self, a: np.ndarray, symbol: np.ndarray) -> np.ndarray:
        self.y_axis.forward(self.x_axis.forward(a, 1), 0)
        np.multiply(a, symbol, out=a)
        return self.x_axis.inverse(self.y_axis.inverse(a, 0), 1)

    def helmholtz(self, a: np.ndarray, c: float) -> np.ndarray:
        """Overwrite `a` (the right-hand side) with the solution of (I - c L) x = a."""
        if self.method == "tridiagonal":
            return self._tridiagonal_solve(
                a, self._helmholtz_factor(c), -c / self._swept.h**2, False
            )
        symbol = self._symbols.get(c)
        if symbol is None:  # dt changed: only the diagonal changes
            if len(self._symbols) >= FACTOR_CACHE_SIZE:
                self._symbols.pop(next(iter(self._symbols)))
            symbol = self._symbols[c] = 1.0 / (1.0 - c * self.eigenvalues)
        return self._transform_solve(a, symbol)

    def poisson(self, a: np.ndarray) -> np.ndarray:
        """Pure-Neumann Poisson solve in place; the constant mode (eigenvalue 0) is set to 0."""
        if self.method == "tridiagonal":
            if self.transform_axis != 1:
                raise NotImplementedError("the pinned Poisson sweep runs along y only")
            offdiag = 1.0 / self._swept.h**2
            if self._poisson_factor is None:
                self._poisson_factor = self._tridiagonal_factor(
                    self._transformed.eigenvalues, offdiag, True
                )
            return self._tridiagonal_solve(a, self._poisson_factor, offdiag, True)
        if self._poisson_factor is None:
            symbol = self.eigenvalues.copy()
            symbol[0, 0] = 1.0
            self._poisson_factor = 1.0 / symbol
            self._poisson_factor[0, 0] = 0.0
        return self._transform_solve(a, self._poisson_factor)


@numba.njit(cache=True)
def _thomas_factor_kernel(alpha, offdiag, lo_ghost, hi_ghost, pin_zero_mode, inverse_pivot):
    """LU factors of the tridiagonal systems down each column k of a (ny, nk) array:

    alpha[k] x_j + offdiag (x_{j-1} - 2 x_j + x_{j+1}) = r_j, with x_{-1} = lo_ghost x_0
    and x_ny = hi_ghost x_{ny-1}. inverse_pivot[j, k] is 1 / (pivot of row j); the
    eliminated super-diagonal is offdiag * inverse_pivot. With pin_zero_mode, column 0
    is the singular pure-Neumann system: x_0 is pinned to 0 (inverse pivot 0).
    """
    ny, nk = inverse_pivot.shape
    for k in range(nk):
        inverse_pivot[0, k] = 1.0 / (alpha[k] + offdiag * (lo_ghost - 2.0))
    if pin_zero_mode:
        inverse_pivot[0, 0] = 0.0
    off2 = offdiag * offdiag
    for j in range(1, ny):
        end = offdiag * (hi_ghost if j == ny - 1 else 0.0)
        for k in range(nk):
            inverse_pivot[j, k] = 1.0 / (
                alpha[k] - 2.0 * offdiag + end - off2 * inverse_pivot[j - 1, k]
            )


@numba.njit(cache=True)
def _thomas_solve_kernel(x, inverse_pivot, offdiag, pin_zero_mode):
    """Solve in place, down each column of x, the systems factorised by _thomas_factor_kernel.

    The sweeps run row by row over whole (contiguous) rows, which vectorises. With
    pin_zero_mode the mean of column 0 is removed (the constant pressure mode is zero).
    """
    ny, nk = x.shape
    row = x[0]
    pivot = inverse_pivot[0]
    for k in range(nk):
        row[k] *= pivot[k]
    for j in range(1, ny):
        row = x[j]
        previous = x[j - 1]
        pivot = inverse_pivot[j]
        for k in range(nk):
            row[k] = (row[k] - offdiag * previous[k]) * pivot[k]
    for j in range(ny - 2, -1, -1):
        row = x[j]
        following = x[j + 1]
        pivot = inverse_pivot[j]
        for k in range(nk):
            row[k] -= offdiag * pivot[k] * following[k]
    if pin_zero_mode:
        mean = 0.0
        for j in range(ny):
            mean += x[j, 0]
        mean /= ny
        for j in range(ny):
            x[j, 0] -= mean


@numba.njit(cache=True)
def _thomas_rows_solve_kernel(x, inverse_pivot, offdiag):
    """As _thomas_solve_kernel, but the systems run along each row of x (sweeps along x).

    A row's recurrence is serial, so four rows are swept side by side with their
    running values in registers: four independent chains overlap.
    """
    ny, m = x.shape
    r = 0
    while r + 4 <= ny:
        a, b, c, d = x[r], x[r + 1], x[r + 2], x[r + 3]
        pa, pb, pc, pd = (
            inverse_pivot[r],
            inverse_pivot[r + 1],
            inverse_pivot[r + 2],
            inverse_pivot[r + 3],
        )
        va, vb, vc, vd = a[0] * pa[0], b[0] * pb[0], c[0] * pc[0], d[0] * pd[0]
        a[0], b[0], c[0], d[0] = va, vb, vc, vd
        for i in range(1, m):
            va = (a[i] - offdiag * va) * pa[i]
            vb = (b[i] - offdiag * vb) * pb[i]
            vc = (c[i] - offdiag * vc) * pc[i]
            vd = (d[i] - offdiag * vd) * pd[i]
            a[i], b[i], c[i], d[i] = va, vb, vc, vd
        for i in range(m - 2, -1, -1):
            va = a[i] - offdiag * pa[i] * va
            vb = b[i] - offdiag * pb[i] * vb
            vc = c[i] - offdiag * pc[i] * vc
            vd = d[i] - offdiag * pd[i] * vd
            a[i], b[i], c[i], d[i] = va, vb, vc, vd
        r += 4
    for row in range(r, ny):
        a, pa = x[row], inverse_pivot[row]
        va = a[0] * pa[0]
        a[0] = va
        for i in range(1, m):
            va = (a[i] - offdiag * va) * pa[i]
            a[i] = va
        for i in range(m - 2, -1, -1):
            va = a[i] - offdiag * pa[i] * va
            a[i] = va
