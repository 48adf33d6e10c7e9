"""Second-order staggered-grid (MAC) projection solver for 2-D Boussinesq convection.

Equations (nondimensional, ../shared/REFERENCE_VALUES.md):
    du/dt + u.grad u = -grad p + Pr lap u + Pr Ra T e_y,   dT/dt + u.grad T = lap T,
    div u = 0.

Discretisation
- MAC grid: T and p at cell centres, u on vertical faces, v on horizontal
  faces. Normal velocity is zero on every wall; the tangential velocity and a
  fixed wall temperature enter through ghost cells (antisymmetric ghost for a
  Dirichlet value, symmetric ghost for free slip or an insulated wall).
- Advection: centred, conservative (divergence form), second order; on the
  MAC grid it conserves kinetic energy for divergence-free velocity.
- Time (scheme "ab2cn", the default): variable-step Adams-Bashforth 2 for
  advection, Crank-Nicolson for viscosity, conduction and buoyancy (T at
  t + dt/2 from the new and old temperatures); incremental pressure projection
  with the rotational update (Brown, Cortez & Minion 2001). "ab3cn" uses
  Adams-Bashforth 3 for advection (still second order overall; measured no
  more accurate on hot_blob, where the time error is not advective).
- Solves: every implicit operator on a rectangle is separable and each 1-D
  factor, with these boundary conditions, is diagonalised by one of the
  discrete sine/cosine transforms (scipy.fft):
    cell-centred, Dirichlet/Dirichlet  -> DST-II   Neumann/Neumann -> DCT-II
    cell-centred, Dirichlet/Neumann    -> DST-IV   Neumann/Dirichlet -> DCT-IV
    face-centred normal velocity (zero at both walls) -> DST-I.
  So every wall combination (no-slip/free-slip, fixed/insulated) is solved
  exactly and no sparse factorisation is needed. By default ("solve" =
  "tridiagonal") one axis is transformed and each mode is a tridiagonal system
  along the other (Thomas algorithm): x is transformed for T, v and p, y for u
  (a cell transform instead of u's DST-I, which costs about 1.5 times as much).
  The LU factors depend only on dt, which between events takes few values, so
  they are cached per dt. "transform" transforms both axes (same result to
  round-off, measured 1e-14).
- Cost: a step is 8 in-place 1-D transforms (about 60 % of its time at
  200 x 200, profiled 2026-12-14), 4
  tridiagonal sweeps and 4 fused Numba passes over the grid (advection with
  the right-hand sides, divergence, correction); the fields are stored padded
  with their ghost and wall values, double-buffered, so that no loop branches
  and no step allocates. Diagnostics are one pass, at the diagnostics times.
- The pressure is pure Neumann: the zero (constant) mode is set to zero, so
  the mean pressure is zero. The initial pressure is the projection of the
  initial buoyancy (u = 0 at t = 0).
- Step size: dt = cfl / (max|u|/dx + max|v|/dy), at most `dt_growth` times
  the previous limit, shrunk so that output and diagnostics times are hit
  exactly (equal steps between events). From rest the first step is 1 % of
  the advective estimate, so the start-up acceleration is resolved.

The reported pressure is the projection's p^{n-1/2} (half a step behind the
fields it is stored with). Composition is not computed: such scenes are
refused (reference.grid.UnsupportedScene).
"""

from __future__ import annotations

import math
import time as wallclock
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import scipy.fft as sfft
import xarray as xr

from mps.io import grid_dataset
from mps.progress import advance_to, run_bar
from mps.scene import Scene
from reference.grid import GridProblem, grid_problem, require

SOLVER_NAME = "projection"
# Advection by Adams-Bashforth of this order; diffusion and buoyancy by Crank-Nicolson.
ADAMS_BASHFORTH_ORDER = {"ab2cn": 2, "ab3cn": 3}
SCHEMES = tuple(ADAMS_BASHFORTH_ORDER)
START_FRACTION = 0.01  # first step from rest, relative to the advective estimate
DEFAULT_OPTIONS: dict[str, Any] = {
    # Courant number of the advective step limit. On hot_blob (T error at t = 0.005
    # against an 800 x 800 run at cfl 0.5, 2026-12-14) 0.6 takes 518 steps at 200
    # and 951 at 400 (0.5: 739 and 1188) with errors 1.290e-4 and 2.630e-5 (0.5:
    # 1.327e-4, 2.666e-5; 0.7: 1.290e-4, 2.660e-5; 0.9: 1.290e-4, 2.691e-5). AB2
    # amplifies undamped centred-advection modes (by up to 2.7 % a step at 0.5,
    # 6.8 % at 0.6); diffusion damps them, so much larger values need care.
    "cfl": 0.6,
    "scheme": "ab2cn",  # AB2 advection + Crank-Nicolson diffusion, incremental projection
    "dt_max": None,  # optional cap on dt (needed only when nothing moves, e.g. Ra = 0)
    "dt_growth": 1.1,  # largest ratio of consecutive steps (keeps variable-step AB2 stable)
    "solve": "tridiagonal",  # implicit solves: one-axis transform + Thomas, or both axes
}
SOLVE_METHODS = ("tridiagonal", "transform")


class ProjectionOptionError(ValueError):
    """An option of the projection solver has a bad value."""


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in; every key and value checked, errors name the option."""
    merged = dict(DEFAULT_OPTIONS)
    for key, value in (options or {}).items():
        if key not in DEFAULT_OPTIONS:
            raise ProjectionOptionError(
                f"projection option {key!r} = {value!r}: unknown; allowed: "
                f"{', '.join(DEFAULT_OPTIONS)}"
            )
        merged[key] = value
    cfl = merged["cfl"]
    if isinstance(cfl, bool) or not isinstance(cfl, (int, float)) or not 0.0 < cfl <= 1.0:
        raise ProjectionOptionError(f"projection option cfl = {cfl!r}: must be a number in (0, 1]")
    merged["cfl"] = float(cfl)
    if merged["scheme"] not in SCHEMES:
        raise ProjectionOptionError(
            f"projection option scheme = {merged['scheme']!r}: allowed: {', '.join(SCHEMES)}"
        )
    if merged["solve"] not in SOLVE_METHODS:
        raise ProjectionOptionError(
            f"projection option solve = {merged['solve']!r}: allowed: {', '.join(SOLVE_METHODS)}"
        )
    dt_max = merged["dt_max"]
    if dt_max is not None:
        if isinstance(dt_max, bool) or not isinstance(dt_max, (int, float)) or not dt_max > 0:
            raise ProjectionOptionError(
                f"projection option dt_max = {dt_max!r}: must be a number > 0 (or None)"
            )
        merged["dt_max"] = float(dt_max)
    growth = merged["dt_growth"]
    if isinstance(growth, bool) or not isinstance(growth, (int, float)) or not 1.0 <= growth <= 2:
        raise ProjectionOptionError(
            f"projection option dt_growth = {growth!r}: must be a number in [1, 2]"
        )
    merged["dt_growth"] = float(growth)
    return merged


# --------------------------------------------------------------------------- transforms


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
class _Axis:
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


def _cell_axis(n: int, h: float, lo_dirichlet: bool, hi_dirichlet: bool) -> _Axis:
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
    return _Axis(kind, kind_type, -4.0 * np.sin(theta) ** 2 / h**2, h, *ghosts)


def _face_axis(n_cells: int, h: float) -> _Axis:
    """Face-centred normal velocity: n_cells - 1 interior unknowns, zero on both walls."""
    m = n_cells - 1
    k = np.arange(m, dtype=np.float64)
    eigenvalues = -4.0 * np.sin(np.pi * (k + 1) / (2 * (m + 1))) ** 2 / h**2
    return _Axis("dst", 1, eigenvalues, h, 0.0, 0.0)


FACTOR_CACHE_SIZE = 4  # Helmholtz factorisations kept per solver (dt takes few values)


class _SeparableSolver:
    """Solves (I - c L) x = r, or L x = r, for L = Lxx + Lyy on a (ny, nx) array, in place.

    "transform": sine/cosine transforms along both axes, a division, and back.
    "tridiagonal": transforms along one axis only (`transform_axis`: 1 = x, the
    default, 0 = y); each mode is then a tridiagonal system along the other axis.
    Its LU factors depend only on c, so they are computed once per value of c and
    reused (dt between events takes few values); the solve is then two sweeps
    (same solution to round-off, fewer transforms).
    """

    def __init__(
        self, x_axis: _Axis, y_axis: _Axis, method: str = "tridiagonal", transform_axis: int = 1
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


# --------------------------------------------------------------------------- kernels
# Padded storage, so that every stencil loop runs without branches:
#   Tg (ny + 2, nx + 2): T at the cell centres, Tg[1:-1, 1:-1], with one ghost cell all
#       round (value 2 T_wall - T at a fixed-temperature wall, T at an insulated one);
#   Uf (ny + 2, nx + 1): u on every vertical face x = i hx (columns 0 and nx are the
#       walls, zero), rows 1..ny; rows 0 and ny + 1 are ghosts (-u no-slip, +u free slip);
#   Vf (ny + 1, nx + 2): v on every horizontal face y = k hy (rows 0 and ny are the
#       walls, zero), columns 1..nx; columns 0 and nx + 1 are ghosts.
# P, phi and the divergence are plain (ny, nx) cell arrays.


@numba.njit(cache=True)
def _temperature_rhs_kernel(Tg, Uf, Vf, adv_old, adv_old2, ab, wall_term, hx, hy, dt, adv, out):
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
def _momentum_rhs_kernel(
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
def _padded_divergence_kernel(Uf, Vf, hx, hy, scale, div, scaled):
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
def _fill_velocity_ghosts(Uf, Vf, ghost_bottom, ghost_top, ghost_left, ghost_right):
    ny = Uf.shape[0] - 2
    nx = Vf.shape[1] - 2
    for i in range(Uf.shape[1]):
        Uf[0, i] = ghost_bottom * Uf[1, i]
        Uf[ny + 1, i] = ghost_top * Uf[ny, i]
    for k in range(Vf.shape[0]):
        Vf[k, 0] = ghost_left * Vf[k, 1]
        Vf[k, nx + 1] = ghost_right * Vf[k, nx]


@numba.njit(cache=True)
def _fill_temperature_ghosts(Tg, ghost, wall_value):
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
def _project_kernel(Uf, Vf, P, phi, div_star, dt, hx, hy, Pr):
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


def _max_abs(a: np.ndarray) -> float:
    """max |a|, NaN if a holds a NaN (numpy's max and min propagate it; vectorised)."""
    return float(max(a.max(), -a.min()))


@numba.njit(cache=True, fastmath=True)
def _state_diagnostics_kernel(Uf, Vf, Tg, hx, hy):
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
def _divergence_kernel(U, V, hx, hy, out):
    """Divergence of interior-face arrays U (ny, nx - 1), V (ny - 1, nx); walls zero."""
    ny, nx = out.shape
    for j in range(ny):
        for i in range(nx):
            ue = U[j, i] if i < nx - 1 else 0.0
            uw = U[j, i - 1] if i > 0 else 0.0
            vn = V[j, i] if j < ny - 1 else 0.0
            vs = V[j - 1, i] if j > 0 else 0.0
            out[j, i] = (ue - uw) / hx + (vn - vs) / hy


# --------------------------------------------------------------------------- the solver


def adams_bashforth_weights(dt: float, previous_dts: Sequence[float], order: int) -> np.ndarray:
    """Variable-step Adams-Bashforth weights of the last `order` terms, newest first.

    The weights integrate exactly, over [t, t + dt] / dt, the polynomial through
    the terms at s = 0, -dt_1/dt, -(dt_1 + dt_2)/dt, ... (dt_1 the last step); the
    first steps use the history there is. Three entries (zero beyond `order`).
    """
    order = min(order, 1 + len(previous_dts))
    if order == 1:
        return np.array([1.0, 0.0, 0.0])
    if order == 2:  # the closed form of the general case below
        ratio = dt / previous_dts[0]
        return np.array([1.0 + 0.5 * ratio, -0.5 * ratio, 0.0])
    nodes = [0.0]
    for previous in previous_dts[: order - 1]:
        nodes.append(nodes[-1] - previous / dt)
    weights = np.zeros(3)
    for i, node in enumerate(nodes):
        # The Lagrange basis polynomial of node i, as coefficients (lowest power first).
        coefficients = [1.0]
        for j, other in enumerate(nodes):
            if j == i:
                continue
            scale = 1.0 / (node - other)
            shifted = [0.0] * (len(coefficients) + 1)
            for power, value in enumerate(coefficients):
                shifted[power + 1] += value * scale
                shifted[power] -= value * other * scale
            coefficients = shifted
        weights[i] = sum(value / (power + 1) for power, value in enumerate(coefficients))
    return weights


class ProjectionSolver:
    """The MAC projection method on one grid problem.

    State (read-only views): T and P at cell centres, shape (ny, nx); U on the
    interior vertical faces, shape (ny, nx - 1); V on the interior horizontal
    faces, shape (ny - 1, nx). The wall faces carry zero normal velocity. Inside,
    the fields are stored padded with their wall and ghost values (see the
    kernels), double-buffered, so that a step allocates nothing: T, U and V are
    views into the current buffer, which the step after next overwrites (copy to keep).
    """

    def __init__(self, problem: GridProblem, options: Mapping[str, Any] | None = None) -> None:
        require(problem.scene, SOLVER_NAME, composition=False)
        self.problem = problem
        self.options = check_options(options)
        scene = problem.scene
        nx, ny = problem.nx, problem.ny
        self.hx, self.hy = problem.dx, problem.dy
        self.Pr = float(scene.Pr)
        self.buoyancy = float(scene.Pr * scene.Ra)
        walls = {name: problem.wall(name) for name in ("left", "right", "bottom", "top")}

        # Ghost signs: -1 antisymmetric (Dirichlet), +1 symmetric (Neumann).
        self.u_ghost_bottom = 1.0 if walls["bottom"].free_slip else -1.0
        self.u_ghost_top = 1.0 if walls["top"].free_slip else -1.0
        self.v_ghost_left = 1.0 if walls["left"].free_slip else -1.0
        self.v_ghost_right = 1.0 if walls["right"].free_slip else -1.0
        sides = ("left", "right", "bottom", "top")
        fixed = {name: w.fixed_temperature for name, w in walls.items()}
        wall_T = {name: float(walls[name].temperature) if fixed[name] else 0.0 for name in sides}
        self.T_ghost = np.array([-1.0 if fixed[name] else 1.0 for name in sides])
        self._T_ghost_value = np.array([2.0 * wall_T[name] for name in sides])
        # dt * this: the implicit half of a fixed wall value's part of Lap T.
        h2 = {"left": self.hx**2, "right": self.hx**2, "bottom": self.hy**2, "top": self.hy**2}
        self._T_wall_rate = np.array([wall_T[name] / h2[name] for name in sides])
        # (name or None if insulated, spacing normal to the wall, cells along it).
        along = {"left": ny, "right": ny, "bottom": nx, "top": nx}
        self._nusselt_walls = [
            (name if fixed[name] else None, math.sqrt(h2[name]), along[name]) for name in sides
        ]

        method = self.options["solve"]
        # u: transformed along y, swept along x (the face axis's DST-I costs about
        # 1.5 times a cell transform; measured 2026-12-14).
        self.u_solver = _SeparableSolver(
            _face_axis(nx, self.hx),
            _cell_axis(ny, self.hy, self.u_ghost_bottom < 0, self.u_ghost_top < 0),
            method,
            transform_axis=0,
        )
        self.v_solver = _SeparableSolver(
            _cell_axis(nx, self.hx, self.v_ghost_left < 0, self.v_ghost_right < 0),
            _face_axis(ny, self.hy),
            method,
        )
        self.T_solver = _SeparableSolver(
            _cell_axis(nx, self.hx, fixed["left"], fixed["right"]),
            _cell_axis(ny, self.hy, fixed["bottom"], fixed["top"]),
            method,
        )
        self.p_solver = _SeparableSolver(
            _cell_axis(nx, self.hx, False, False), _cell_axis(ny, self.hy, False, False), method
        )

        self.t = 0.0
        self.steps = 0
        self.dt_previous: float | None = None
        self.first_dt: float | None = None
        # The step limit before shortening to hit an event; dt_growth applies to it.
        self._dt_target: float | None = None
        # Two buffers of each padded field: the current state and the one being built.
        self._Tg = [np.zeros((ny + 2, nx + 2)) for _ in range(2)]
        self._Uf = [np.zeros((ny + 2, nx + 1)) for _ in range(2)]
        self._Vf = [np.zeros((ny + 1, nx + 2)) for _ in range(2)]
        self._Tg[0][1:-1, 1:-1] = problem.initial_T()
        _fill_temperature_ghosts(self._Tg[0], self.T_ghost, self._T_ghost_value)
        self._div = np.zeros((ny, nx))
        self._phi = np.zeros((ny, nx))
        self._speed = (0.0, 0.0)  # max |u|, max |v| of the current velocity
        # Advection terms of the previous steps, newest first (zero before the first
        # step: u = 0 there); each step writes its terms into the oldest buffer.
        self._ab_order = ADAMS_BASHFORTH_ORDER[self.options["scheme"]]
        shapes = ((ny, nx), (ny, nx - 1), (ny - 1, nx))
        self._adv_history = [
            tuple(np.zeros(shape) for shape in shapes) for _ in range(self._ab_order)
        ]
        self._dt_history: list[float] = []
        # Initial pressure: the projection of the initial buoyancy (u = 0 at t = 0), so
        # that the incremental projection starts from a consistent pressure.
        T = self.T
        force = np.zeros((ny + 1, nx))
        force[1:-1] = self.buoyancy * 0.5 * (T[:-1] + T[1:])
        self.P = self.p_solver.poisson(np.ascontiguousarray((force[1:] - force[:-1]) / self.hy))

    # -- state views
    @property
    def T(self) -> np.ndarray:
        return self._Tg[0][1:-1, 1:-1]

    @property
    def U(self) -> np.ndarray:
        return self._Uf[0][1:-1, 1:-1]

    @property
    def V(self) -> np.ndarray:
        return self._Vf[0][1:-1, 1:-1]

    # -- time step
    def stable_dt(self) -> float:
        """The advective step limit; before anything moves, a limit from the buoyancy."""
        cfl = self.options["cfl"]
        rate = self._speed[0] / self.hx + self._speed[1] / self.hy
        if not math.isfinite(rate):
            raise FloatingPointError(
                f"projection solver: non-finite velocity at step {self.steps}, t = {self.t:.6g}"
                f" (last dt = {self.dt_previous}); lower the cfl option"
            )
        if rate > 0.0:
            dt = cfl / rate
        else:
            # From rest u grows as f t; cfl sqrt(2 h / f) is the step in which it would
            # cross cfl cells. The start-up is resolved with a 100 times smaller first
            # step, grown by dt_growth per step (measured on hot_blob at 100 x 100: a full
            # first step makes the T error at t = 0.005 four times larger).
            force = self.buoyancy * float(np.ptp(self.T))
            h = min(self.hx, self.hy)
            dt = START_FRACTION * cfl * math.sqrt(2.0 * h / force) if force > 0.0 else math.inf
        if self._dt_target is not None:
            dt = min(dt, self.options["dt_growth"] * self._dt_target)
        if self.options["dt_max"] is not None:
            dt = min(dt, self.options["dt_max"])
        return dt

    def step(self, dt: float) -> None:
        """Advance by dt (AB advection, CN diffusion and buoyancy, incremental projection)."""
        hx, hy, Pr = self.hx, self.hy, self.Pr
        ab = adams_bashforth_weights(dt, self._dt_history, self._ab_order)
        T_old, T_new = self._Tg
        U_old, U_new = self._Uf
        V_old, V_new = self._Vf
        history = self._adv_history
        adv_T, adv_u, adv_v = history[-1]  # the oldest terms: overwritten by this step's
        old, old2 = history[0], history[1 if self._ab_order > 2 else 0]

        # Temperature: (I - dt/2 L) T1 = T0 + dt (-AB adv + L T0 / 2 + wall term).
        _temperature_rhs_kernel(
            T_old, U_old, V_old, old[0], old2[0], ab, dt * self._T_wall_rate, hx, hy, dt,
            adv_T, T_new,
        )  # fmt: skip
        self.T_solver.helmholtz(T_new[1:-1, 1:-1], 0.5 * dt)
        _fill_temperature_ghosts(T_new, self.T_ghost, self._T_ghost_value)

        # Momentum, with the buoyancy at t + dt/2 (mean of T0 and T1 on the v faces).
        _momentum_rhs_kernel(
            U_old, V_old, self.P, T_old, T_new, old[1], old2[1], old[2], old2[2], ab, hx, hy,
            dt, Pr, self.buoyancy, adv_u, adv_v, U_new, V_new,
        )  # fmt: skip
        self.u_solver.helmholtz(U_new[1:-1, 1:-1], 0.5 * Pr * dt)
        self.v_solver.helmholtz(V_new[1:-1, 1:-1], 0.5 * Pr * dt)

        # Projection: L phi = div u* / dt; u = u* - dt grad phi (div u = 0 to round-off);
        # rotational pressure update p^{n+1/2} = p^{n-1/2} + phi - (Pr / 2) div u*.
        _padded_divergence_kernel(U_new, V_new, hx, hy, 1.0 / dt, self._div, self._phi)
        self.p_solver.poisson(self._phi)
        _project_kernel(U_new, V_new, self.P, self._phi, self._div, dt, hx, hy, Pr)
        _fill_velocity_ghosts(
            U_new, V_new, self.u_ghost_bottom, self.u_ghost_top, self.v_ghost_left,
            self.v_ghost_right,
        )  # fmt: skip

        # The ghosts are +-(interior values) and the walls zero: the max is the interior's.
        self._speed = (_max_abs(U_new), _max_abs(V_new))
        self._Tg.reverse()
        self._Uf.reverse()
        self._Vf.reverse()
        self._adv_history = [history[-1], *history[:-1]]
        self._dt_history = [dt, *self._dt_history[:1]]
        if self.first_dt is None:
            self.first_dt = dt
        self.dt_previous = dt
        self.t += dt
        self.steps += 1

    def advance_to(self, t_end: float, on_step: Callable[[float], None] | None = None) -> None:
        """Step until t_end exactly, in equal steps no larger than `stable_dt`."""
        while self.t < t_end:
            remaining = t_end - self.t
            dt = self._dt_target = self.stable_dt()
            if dt >= remaining * (1.0 - 1e-9):
                dt = remaining
            else:
                dt = remaining / math.ceil(remaining / dt)
            self.step(dt)
            if dt == remaining or abs(self.t - t_end) <= 1e-12 * max(1.0, abs(t_end)):
                self.t = t_end
            if on_step is not None:
                on_step(dt)

    # -- derived fields
    def divergence(self, U: np.ndarray | None = None, V: np.ndarray | None = None) -> np.ndarray:
        """Discrete divergence at cell centres (of the current velocity by default)."""
        out = np.empty_like(self.T)
        if U is None and V is None:
            scaled = np.empty_like(out)
            _padded_divergence_kernel(self._Uf[0], self._Vf[0], self.hx, self.hy, 1.0, out, scaled)
            return out
        U = self.U if U is None else U
        V = self.V if V is None else V
        _divergence_kernel(U, V, self.hx, self.hy, out)
        return out

    def diagnostics(self) -> dict[str, float]:
        """The DESIGN section 7 diagnostics of the current state, and divergence_rms.

        The same quantities as reference.grid.grid_diagnostics of the cell-centred
        velocity (tested to round-off), summed in one pass over the faces.
        """
        problem = self.problem
        speed2_sum, speed2_max, T_sum, div2_sum, wall_sums = _state_diagnostics_kernel(
            self._Uf[0], self._Vf[0], self._Tg[0], self.hx, self.hy
        )
        cell_area = self.hx * self.hy
        ke = 0.5 * speed2_sum * cell_area
        out = {
            "kinetic_energy": ke,
            "vrms": math.sqrt(2.0 * ke / (problem.scene.Lx * problem.scene.Ly)),
            "max_speed": math.sqrt(speed2_max),
            "heat_content": T_sum * cell_area,
        }
        # reference.grid.wall_nusselt: -mean((-8 T_wall + 9 T_1 - T_2) / (3 h)).
        for k, (name, h, n) in enumerate(self._nusselt_walls):
            if name is not None:
                tw = float(problem.wall(name).temperature)
                out[f"nusselt_{name}"] = -(wall_sums[k] / n - 8.0 * tw) / (3.0 * h)
        out["divergence_rms"] = math.sqrt(div2_sum / (problem.nx * problem.ny))
        return out

    def face_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """u on all vertical faces (ny, nx + 1) and v on all horizontal faces (ny + 1, nx)."""
        return self._Uf[0][1:-1].copy(), self._Vf[0][:, 1:-1].copy()

    def cell_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """u and v averaged from the faces to the cell centres (second order)."""
        U, V = self.face_velocity()
        return 0.5 * (U[:, :-1] + U[:, 1:]), 0.5 * (V[:-1] + V[1:])


def _event_times(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Output times and diagnostics times (multiples of the interval, plus the end)."""
    end = scene.end_time
    interval = scene.diagnostics_interval
    count = int(math.floor(end / interval + 1e-9))
    t_diag = interval * np.arange(count + 1)
    if end - t_diag[-1] > 1e-9 * end:
        t_diag = np.append(t_diag, end)
    outputs = np.asarray(scene.output_times, dtype=np.float64)
    if outputs.size == 0:
        outputs = np.array([0.0, end])
    # A diagnostics time within round-off of an output time becomes that time, so no
    # step of round-off size is ever taken between them.
    nearest = np.abs(t_diag[:, None] - outputs[None, :])
    close = nearest.min(axis=1) <= 1e-9 * end
    t_diag[close] = outputs[nearest.argmin(axis=1)[close]]
    return outputs, t_diag


def run_projection(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on `grid` with the MAC projection method; return a grid run dataset."""
    problem = grid_problem(scene, grid)
    start = wallclock.perf_counter()
    solver = ProjectionSolver(problem, options)
    build = wallclock.perf_counter() - start

    outputs, t_diag = _event_times(scene)
    events = np.unique(np.concatenate([outputs, t_diag]))
    out_set = {float(t) for t in outputs}
    diag_set = {float(t) for t in t_diag}
    fields: dict[str, list[np.ndarray]] = {"u": [], "v": [], "p": [], "T": []}
    diagnostics: dict[str, list[float]] = {}
    last_dt = math.nan

    def record(t: float) -> None:
        if t in out_set:
            u, v = solver.cell_velocity()
            fields["u"].append(u)
            fields["v"].append(v)
            fields["p"].append(solver.P.copy())
            fields["T"].append(solver.T.copy())
        if t in diag_set:
            values = solver.diagnostics()
            values["dt"] = last_dt
            for name, value in values.items():
                diagnostics.setdefault(name, []).append(value)

    start = wallclock.perf_counter()
    bar = run_bar(
        scene.end_time, f"projection {scene.name} {problem.nx}x{problem.ny}", enabled=progress
    )
    with bar:

        def on_step(dt: float) -> None:
            advance_to(bar, solver.t)  # solver.t is set before on_step is called

        for t_event in events:
            t_event = float(t_event)
            if t_event > solver.t:
                solver.advance_to(t_event, on_step)
                last_dt = float(solver.dt_previous)
            record(t_event)
    solve = wallclock.perf_counter() - start
    if diagnostics and solver.first_dt is not None:
        diagnostics["dt"][0] = solver.first_dt  # t = 0: the step about to be taken

    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=solver.options,
        times=outputs,
        x=problem.x,
        y=problem.y,
        fields={name: np.stack(values) for name, values in fields.items()},
        t_diag=t_diag,
        diagnostics={name: np.asarray(v, dtype=np.float64) for name, v in diagnostics.items()},
        timings={"build": build, "solve": solve},
        extra_attrs={
            "nx": problem.nx,
            "ny": problem.ny,
            "steps": solver.steps,
            "method": "MAC grid; Adams-Bashforth advection (centred, conservative), "
            "Crank-Nicolson diffusion and buoyancy, incremental projection with rotational "
            "pressure update; DST/DCT (+ tridiagonal) solves",
            "dt_note": "dt: the last step ending at t_diag (at t = 0: the first step)",
            "pressure_time": "p is p^{n-1/2}, half a step behind u, v, T",
        },
    )
