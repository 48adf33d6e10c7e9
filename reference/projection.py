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
  "tridiagonal") only x is transformed and each x-mode is a tridiagonal
  system in y (Thomas algorithm, no set-up): a change of dt costs nothing, so
  the step adapts freely. "transform" transforms both axes (same result to
  round-off, measured 1e-14).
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
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import scipy.fft as sfft
import xarray as xr
from tqdm.auto import tqdm

from mps.io import grid_dataset
from mps.scene import Scene
from reference.grid import GridProblem, grid_diagnostics, grid_problem, require

SOLVER_NAME = "projection"
# Advection by Adams-Bashforth of this order; diffusion and buoyancy by Crank-Nicolson.
ADAMS_BASHFORTH_ORDER = {"ab2cn": 2, "ab3cn": 3}
SCHEMES = tuple(ADAMS_BASHFORTH_ORDER)
START_FRACTION = 0.01  # first step from rest, relative to the advective estimate
DEFAULT_OPTIONS: dict[str, Any] = {
    "cfl": 0.5,  # Courant number of the advective step limit
    "scheme": "ab2cn",  # AB2 advection + Crank-Nicolson diffusion, incremental projection
    "dt_max": None,  # optional cap on dt (needed only when nothing moves, e.g. Ra = 0)
    "dt_growth": 1.1,  # largest ratio of consecutive steps (keeps variable-step AB2 stable)
    "solve": "tridiagonal",  # implicit solves: x transform + y Thomas, or transforms both ways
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


@dataclass(frozen=True)
class _Axis:
    """One 1-D factor of a separable Laplacian: its transform pair and eigenvalues."""

    forward: Callable[[np.ndarray, int], np.ndarray]
    inverse: Callable[[np.ndarray, int], np.ndarray]
    eigenvalues: np.ndarray  # of the 3-point second difference, divided by h^2
    h: float
    # The ghost value beyond each end is ghost * (end value): -1 Dirichlet on a cell
    # grid, +1 Neumann, 0 for face unknowns whose wall value is zero.
    lo_ghost: float
    hi_ghost: float


def _transform_pair(kind: str, kind_type: int):
    fwd = getattr(sfft, kind)
    inv = getattr(sfft, "i" + kind)

    def forward(a: np.ndarray, axis: int) -> np.ndarray:
        return fwd(a, type=kind_type, axis=axis, norm="ortho", overwrite_x=True)

    def inverse(a: np.ndarray, axis: int) -> np.ndarray:
        return inv(a, type=kind_type, axis=axis, norm="ortho", overwrite_x=True)

    return forward, inverse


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
    forward, inverse = _transform_pair(kind, kind_type)
    ghosts = (-1.0 if lo_dirichlet else 1.0, -1.0 if hi_dirichlet else 1.0)
    return _Axis(forward, inverse, -4.0 * np.sin(theta) ** 2 / h**2, h, *ghosts)


def _face_axis(n_cells: int, h: float) -> _Axis:
    """Face-centred normal velocity: n_cells - 1 interior unknowns, zero on both walls."""
    m = n_cells - 1
    k = np.arange(m, dtype=np.float64)
    forward, inverse = _transform_pair("dst", 1)
    eigenvalues = -4.0 * np.sin(np.pi * (k + 1) / (2 * (m + 1))) ** 2 / h**2
    return _Axis(forward, inverse, eigenvalues, h, 0.0, 0.0)


class _SeparableSolver:
    """Solves (I - c L) x = r, or L x = r, for L = Lxx + Lyy on a (ny, nx) array.

    "transform": sine/cosine transforms along both axes, a division, and back.
    "tridiagonal": transforms along x only; each x-mode is then a tridiagonal
    system in y, solved by the Thomas algorithm (same solution to round-off,
    fewer transforms: measured about 2x cheaper than a transform pair along y
    at 800 x 800).
    """

    def __init__(self, x_axis: _Axis, y_axis: _Axis, method: str = "tridiagonal") -> None:
        self.x_axis = x_axis
        self.y_axis = y_axis
        self.method = method
        self.eigenvalues = y_axis.eigenvalues[:, None] + x_axis.eigenvalues[None, :]
        self._c: float | None = None
        self._inverse_symbol: np.ndarray | None = None
        self._work: np.ndarray | None = None

    def _transform(self, a: np.ndarray) -> np.ndarray:
        return self.y_axis.forward(self.x_axis.forward(a, 1), 0)

    def _untransform(self, a: np.ndarray) -> np.ndarray:
        return self.x_axis.inverse(self.y_axis.inverse(a, 0), 1)

    def _tridiagonal(self, rhs: np.ndarray, alpha: np.ndarray, beta: float, pin: bool):
        modes = self.x_axis.forward(rhs, 1)
        if self._work is None:
            self._work = np.empty_like(modes)
        out = np.empty_like(modes)
        y = self.y_axis
        _tridiagonal_y_kernel(
            modes, alpha, beta / y.h**2, y.lo_ghost, y.hi_ghost, pin, self._work, out
        )
        return self.x_axis.inverse(out, 1)

    def helmholtz(self, rhs: np.ndarray, c: float) -> np.ndarray:
        if self.method == "tridiagonal":
            return self._tridiagonal(rhs, 1.0 - c * self.x_axis.eigenvalues, -c, False)
        if c != self._c:  # dt changed: only the diagonal changes
            self._inverse_symbol = 1.0 / (1.0 - c * self.eigenvalues)
            self._c = c
        return self._untransform(self._transform(rhs) * self._inverse_symbol)

    def poisson(self, rhs: np.ndarray) -> np.ndarray:
        """Pure-Neumann Poisson solve; the constant mode (eigenvalue 0) is set to 0."""
        if self.method == "tridiagonal":
            return self._tridiagonal(rhs, self.x_axis.eigenvalues, 1.0, True)
        if self._inverse_symbol is None:
            symbol = self.eigenvalues.copy()
            symbol[0, 0] = 1.0
            self._inverse_symbol = 1.0 / symbol
            self._inverse_symbol[0, 0] = 0.0
        return self._untransform(self._transform(rhs) * self._inverse_symbol)


@numba.njit(cache=True)
def _tridiagonal_y_kernel(rhs, alpha, offdiag, lo_ghost, hi_ghost, pin_zero_mode, work, out):
    """Thomas algorithm down each column k of rhs (ny, nk):

    alpha[k] x_j + offdiag (x_{j-1} - 2 x_j + x_{j+1}) = rhs_j, with x_{-1} = lo_ghost x_0
    and x_ny = hi_ghost x_{ny-1}. With pin_zero_mode, column 0 is the singular pure
    Neumann system: x_0 is pinned to 0 and the column mean removed afterwards.
    Loops run along rows (contiguous); `work` holds the eliminated super-diagonal.
    """
    ny, nk = rhs.shape
    for k in range(nk):
        diag = alpha[k] + offdiag * (lo_ghost - 2.0)
        work[0, k] = offdiag / diag
        out[0, k] = rhs[0, k] / diag
    if pin_zero_mode:
        work[0, 0] = 0.0
        out[0, 0] = 0.0
    for j in range(1, ny):
        end = offdiag * (hi_ghost if j == ny - 1 else 0.0)
        for k in range(nk):
            inverse = 1.0 / (alpha[k] - 2.0 * offdiag + end - offdiag * work[j - 1, k])
            work[j, k] = offdiag * inverse
            out[j, k] = (rhs[j, k] - offdiag * out[j - 1, k]) * inverse
    for j in range(ny - 2, -1, -1):
        for k in range(nk):
            out[j, k] -= work[j, k] * out[j + 1, k]
    if pin_zero_mode:
        mean = 0.0
        for j in range(ny):
            mean += out[j, 0]
        mean /= ny
        for j in range(ny):
            out[j, 0] -= mean


# --------------------------------------------------------------------------- kernels
# Interior unknowns only: U[j, i - 1] is u on the vertical face x = i hx (i = 1..nx-1),
# V[j - 1, i] is v on the horizontal face y = j hy (j = 1..ny-1); wall faces are 0.


@numba.njit(cache=True)
def _advection_kernel(U, V, T, hx, hy, corner_uv, adv_T, adv_u, adv_v):
    """Centred conservative advection div(u T), div(u u), div(u v) on their own grids."""
    ny, nx = T.shape
    # u v at the interior corners (x = i hx, y = j hy); zero on the walls (normal velocity 0).
    for j in range(1, ny):
        for i in range(1, nx):
            corner_uv[j, i] = (
                0.25 * (U[j - 1, i - 1] + U[j, i - 1]) * (V[j - 1, i - 1] + V[j - 1, i])
            )
    for j in range(ny):
        for i in range(nx):
            fw = U[j, i - 1] * 0.5 * (T[j, i - 1] + T[j, i]) if i > 0 else 0.0
            fe = U[j, i] * 0.5 * (T[j, i] + T[j, i + 1]) if i < nx - 1 else 0.0
            fs = V[j - 1, i] * 0.5 * (T[j - 1, i] + T[j, i]) if j > 0 else 0.0
            fn = V[j, i] * 0.5 * (T[j, i] + T[j + 1, i]) if j < ny - 1 else 0.0
            adv_T[j, i] = (fe - fw) / hx + (fn - fs) / hy
    for j in range(ny):
        for i in range(1, nx):
            uw = 0.5 * ((U[j, i - 2] if i > 1 else 0.0) + U[j, i - 1])
            ue = 0.5 * (U[j, i - 1] + (U[j, i] if i < nx - 1 else 0.0))
            adv_u[j, i - 1] = (ue * ue - uw * uw) / hx + (
                corner_uv[j + 1, i] - corner_uv[j, i]
            ) / hy
    for j in range(1, ny):
        for i in range(nx):
            vs = 0.5 * ((V[j - 2, i] if j > 1 else 0.0) + V[j - 1, i])
            vn = 0.5 * (V[j - 1, i] + (V[j, i] if j < ny - 1 else 0.0))
            adv_v[j - 1, i] = (vn * vn - vs * vs) / hy + (
                corner_uv[j, i + 1] - corner_uv[j, i]
            ) / hx


@numba.njit(cache=True)
def _rhs_T_kernel(T, adv, adv_old, adv_old2, ab, boundary, ghost, hx, hy, dt, out):
    """T + dt (-AB advection + Lap T / 2 + wall term); ghost = (left, right, bottom, top)."""
    ny, nx = T.shape
    ihx2 = 1.0 / (hx * hx)
    ihy2 = 1.0 / (hy * hy)
    for j in range(ny):
        for i in range(nx):
            c = T[j, i]
            w = T[j, i - 1] if i > 0 else ghost[0] * c
            e = T[j, i + 1] if i < nx - 1 else ghost[1] * c
            s = T[j - 1, i] if j > 0 else ghost[2] * c
            n = T[j + 1, i] if j < ny - 1 else ghost[3] * c
            lap = (w - 2.0 * c + e) * ihx2 + (s - 2.0 * c + n) * ihy2
            out[j, i] = c + dt * (
                -(ab[0] * adv[j, i] + ab[1] * adv_old[j, i] + ab[2] * adv_old2[j, i])
                + 0.5 * lap
                + boundary[j, i]
            )


@numba.njit(cache=True)
def _rhs_u_kernel(U, P, adv, adv_old, adv_old2, ab, ghost_bottom, ghost_top, hx, hy, dt, Pr, out):
    """u + dt (-AB advection - dp/dx + Pr Lap u / 2) at the interior vertical faces."""
    ny, m = U.shape
    ihx2 = 1.0 / (hx * hx)
    ihy2 = 1.0 / (hy * hy)
    for j in range(ny):
        for k in range(m):
            c = U[j, k]
            w = U[j, k - 1] if k > 0 else 0.0
            e = U[j, k + 1] if k < m - 1 else 0.0
            s = U[j - 1, k] if j > 0 else ghost_bottom * c
            n = U[j + 1, k] if j < ny - 1 else ghost_top * c
            lap = (w - 2.0 * c + e) * ihx2 + (s - 2.0 * c + n) * ihy2
            out[j, k] = c + dt * (
                -(ab[0] * adv[j, k] + ab[1] * adv_old[j, k] + ab[2] * adv_old2[j, k])
                - (P[j, k + 1] - P[j, k]) / hx
                + 0.5 * Pr * lap
            )


@numba.njit(cache=True)
def _rhs_v_kernel(
    V, P, T0, T1, adv, adv_old, adv_old2, ab, ghost_left, ghost_right, hx, hy, dt, Pr, buoyancy, out
):
    """v + dt (-AB advection - dp/dy + Pr Lap v / 2 + Pr Ra T(t + dt/2)) on interior faces."""
    m, nx = V.shape
    ihx2 = 1.0 / (hx * hx)
    ihy2 = 1.0 / (hy * hy)
    for k in range(m):
        for i in range(nx):
            c = V[k, i]
            s = V[k - 1, i] if k > 0 else 0.0
            n = V[k + 1, i] if k < m - 1 else 0.0
            w = V[k, i - 1] if i > 0 else ghost_left * c
            e = V[k, i + 1] if i < nx - 1 else ghost_right * c
            lap = (w - 2.0 * c + e) * ihx2 + (s - 2.0 * c + n) * ihy2
            force = buoyancy * 0.25 * (T0[k, i] + T0[k + 1, i] + T1[k, i] + T1[k + 1, i])
            out[k, i] = c + dt * (
                -(ab[0] * adv[k, i] + ab[1] * adv_old[k, i] + ab[2] * adv_old2[k, i])
                - (P[k + 1, i] - P[k, i]) / hy
                + 0.5 * Pr * lap
                + force
            )


@numba.njit(cache=True)
def _divergence_kernel(U, V, hx, hy, out):
    ny, nx = out.shape
    for j in range(ny):
        for i in range(nx):
            ue = U[j, i] if i < nx - 1 else 0.0
            uw = U[j, i - 1] if i > 0 else 0.0
            vn = V[j, i] if j < ny - 1 else 0.0
            vs = V[j - 1, i] if j > 0 else 0.0
            out[j, i] = (ue - uw) / hx + (vn - vs) / hy


@numba.njit(cache=True)
def _project_kernel(U, V, P, phi, div_star, dt, hx, hy, Pr):
    """u -= dt grad phi; rotational pressure update p += phi - (Pr / 2) div u*.

    Returns max |u|, max |v| of the projected velocity (inf if any is not finite).
    """
    ny, nx = P.shape
    u_max = 0.0
    v_max = 0.0
    finite = True
    for j in range(ny):
        for k in range(nx - 1):
            value = U[j, k] - dt * (phi[j, k + 1] - phi[j, k]) / hx
            U[j, k] = value
            u_max = max(u_max, abs(value))
            finite &= value == value
    for k in range(ny - 1):
        for i in range(nx):
            value = V[k, i] - dt * (phi[k + 1, i] - phi[k, i]) / hy
            V[k, i] = value
            v_max = max(v_max, abs(value))
            finite &= value == value
    for j in range(ny):
        for i in range(nx):
            P[j, i] += phi[j, i] - 0.5 * Pr * div_star[j, i]
    if not finite:
        return np.inf, np.inf
    return u_max, v_max


# --------------------------------------------------------------------------- the solver


class ProjectionSolver:
    """The MAC projection method on one grid problem.

    State: T and P at cell centres, shape (ny, nx); U on the interior vertical
    faces, shape (ny, nx - 1); V on the interior horizontal faces, shape
    (ny - 1, nx). The wall faces carry zero normal velocity and are not stored.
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
        fixed = {name: w.fixed_temperature for name, w in walls.items()}
        self.T_ghost = np.array(
            [-1.0 if fixed[name] else 1.0 for name in ("left", "right", "bottom", "top")]
        )

        method = self.options["solve"]
        self.u_solver = _SeparableSolver(
            _face_axis(nx, self.hx),
            _cell_axis(ny, self.hy, self.u_ghost_bottom < 0, self.u_ghost_top < 0),
            method,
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

        # Lap T = Lap_homogeneous T + T_boundary (the wall values through the ghost cells).
        self.T_boundary = np.zeros((ny, nx))
        for name, index in (("left", (slice(None), 0)), ("right", (slice(None), -1))):
            if fixed[name]:
                self.T_boundary[index] += 2.0 * float(walls[name].temperature) / self.hx**2
        for name, index in (("bottom", (0, slice(None))), ("top", (-1, slice(None)))):
            if fixed[name]:
                self.T_boundary[index] += 2.0 * float(walls[name].temperature) / self.hy**2

        self.t = 0.0
        self.steps = 0
        self.dt_previous: float | None = None
        self.first_dt: float | None = None
        # The step limit before shortening to hit an event; dt_growth applies to it.
        self._dt_target: float | None = None
        self.T = np.array(problem.initial_T(), dtype=np.float64)
        self.U = np.zeros((ny, nx - 1))
        self.V = np.zeros((ny - 1, nx))
        self._speed = (0.0, 0.0)  # max |u|, max |v| of the current velocity
        # Advection terms of the two previous steps and their step sizes, newest first
        # (zero before the first step: u = 0 there).
        zero_terms = (np.zeros((ny, nx)), np.zeros((ny, nx - 1)), np.zeros((ny - 1, nx)))
        self._adv_history = [zero_terms, zero_terms]
        self._dt_history: list[float] = []
        self._ab_order = ADAMS_BASHFORTH_ORDER[self.options["scheme"]]
        self._corner_uv = np.zeros((ny + 1, nx + 1))  # zero on the walls, written inside
        # Initial pressure: the projection of the initial buoyancy (u = 0 at t = 0), so
        # that the incremental projection starts from a consistent pressure.
        force = np.zeros((ny + 1, nx))
        force[1:-1] = self.buoyancy * 0.5 * (self.T[:-1] + self.T[1:])
        self.P = self.p_solver.poisson((force[1:] - force[:-1]) / self.hy)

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

    def _adams_bashforth(self, dt: float) -> np.ndarray:
        """Variable-step Adams-Bashforth weights of the advection terms, newest first.

        The weights integrate exactly, over [t, t + dt] / dt, the polynomial through
        the last `order` terms (at s = 0, -dt_1/dt, ...); the first steps use the
        history there is.
        """
        order = min(self._ab_order, 1 + len(self._dt_history))
        nodes = -np.concatenate([[0.0], np.cumsum(self._dt_history[: order - 1])]) / dt
        powers = np.arange(order)
        vandermonde = nodes[None, :] ** powers[:, None]
        weights = np.zeros(3)
        weights[:order] = np.linalg.solve(vandermonde, 1.0 / (powers + 1.0))
        return weights

    def step(self, dt: float) -> None:
        """Advance by dt (AB advection, CN diffusion and buoyancy, incremental projection)."""
        hx, hy, Pr = self.hx, self.hy, self.Pr
        ab = self._adams_bashforth(dt)
        adv_T = np.empty_like(self.T)
        adv_u = np.empty_like(self.U)
        adv_v = np.empty_like(self.V)
        _advection_kernel(self.U, self.V, self.T, hx, hy, self._corner_uv, adv_T, adv_u, adv_v)
        (T_adv1, u_adv1, v_adv1), (T_adv2, u_adv2, v_adv2) = self._adv_history

        # Temperature: (I - dt/2 L) T1 = T0 + dt (-AB adv + L T0 / 2 + wall term).
        rhs_T = np.empty_like(self.T)
        _rhs_T_kernel(
            self.T,
            adv_T,
            T_adv1,
            T_adv2,
            ab,
            self.T_boundary,
            self.T_ghost,
            hx,
            hy,
            dt,
            rhs_T,
        )
        T_new = self.T_solver.helmholtz(rhs_T, 0.5 * dt)

        # Momentum, with the buoyancy at t + dt/2 (mean of T0 and T1 on the v faces).
        rhs_u = np.empty_like(self.U)
        _rhs_u_kernel(
            self.U,
            self.P,
            adv_u,
            u_adv1,
            u_adv2,
            ab,
            self.u_ghost_bottom,
            self.u_ghost_top,
            hx,
            hy,
            dt,
            Pr,
            rhs_u,
        )
        rhs_v = np.empty_like(self.V)
        _rhs_v_kernel(
            self.V,
            self.P,
            self.T,
            T_new,
            adv_v,
            v_adv1,
            v_adv2,
            ab,
            self.v_ghost_left,
            self.v_ghost_right,
            hx,
            hy,
            dt,
            Pr,
            self.buoyancy,
            rhs_v,
        )
        U_star = self.u_solver.helmholtz(rhs_u, 0.5 * Pr * dt)
        V_star = self.v_solver.helmholtz(rhs_v, 0.5 * Pr * dt)

        # Projection: L phi = div u* / dt; u = u* - dt grad phi (div u = 0 to round-off);
        # rotational pressure update p^{n+1/2} = p^{n-1/2} + phi - (Pr / 2) div u*.
        div_star = self.divergence(U_star, V_star)
        phi = self.p_solver.poisson(div_star * (1.0 / dt))
        self._speed = _project_kernel(U_star, V_star, self.P, phi, div_star, dt, hx, hy, Pr)

        self.U, self.V, self.T = U_star, V_star, T_new
        self._adv_history = [(adv_T, adv_u, adv_v), self._adv_history[0]]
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
        U = self.U if U is None else U
        V = self.V if V is None else V
        out = np.empty_like(self.T)
        _divergence_kernel(U, V, self.hx, self.hy, out)
        return out

    def face_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """u on all vertical faces (ny, nx + 1) and v on all horizontal faces (ny + 1, nx)."""
        U = np.pad(self.U, ((0, 0), (1, 1)))
        V = np.pad(self.V, ((1, 1), (0, 0)))
        return U, V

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
        u, v = solver.cell_velocity()
        if t in out_set:
            fields["u"].append(u)
            fields["v"].append(v)
            fields["p"].append(solver.P.copy())
            fields["T"].append(solver.T.copy())
        if t in diag_set:
            values = grid_diagnostics(problem, u, v, solver.T)
            values["dt"] = last_dt
            values["divergence_rms"] = float(np.sqrt(np.mean(solver.divergence() ** 2)))
            for name, value in values.items():
                diagnostics.setdefault(name, []).append(value)

    start = wallclock.perf_counter()
    bar = tqdm(
        total=scene.end_time,
        disable=not progress,
        desc=f"projection {scene.name} {problem.nx}x{problem.ny}",
        unit="t",
        bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}]",
    )
    with bar:

        def on_step(dt: float) -> None:
            bar.update(dt)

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
