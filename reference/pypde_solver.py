"""py-pde reference: Boussinesq convection in vorticity-streamfunction form.

An independent formulation of the same scene (../shared/DESIGN.md section 5):
vorticity omega = dv/dx - du/dy and temperature T live at the cell centres of
py-pde's `CartesianGrid`; the streamfunction psi (u = dpsi/dy, v = -dpsi/dx)
solves lap psi = -omega with psi = 0 on every wall.

    d omega/dt = -u.grad omega + Pr lap omega + Pr Ra dT/dx
    dT/dt      = -u.grad T     + lap T

py-pde does the time loop: one `solve()` per run with its explicit stepper
(forward Euler by default, or classical RK4), a callback tracker collecting
diagnostics and snapshots at the scene's times (hit exactly: dt divides them)
and moving the run bar (mps.progress.run_bar). The right-hand side is Numba. With option
backend = "numba" py-pde compiles the whole stepper at every run (10-50 s) and
its steps were slower too (hot_blob at 200, RK4: 219 s against 131 s, measured
2026-12-14 under the same load); the default "numpy" backend drives the same
compiled right-hand side from py-pde's Python loop. The
streamfunction solve inside it is a fast sine transform along y (scipy.fft
DST-II) with tridiagonal solves along x factorised once, reached from compiled
code through `numba.objmode`.

Walls (cell-centred: each wall lies half a cell from the first centre):
- psi = 0 on every wall.
- no-slip: the wall vorticity is Thom's formula for a wall half a cell away,
  omega_w = -8 psi_1 / h^2 (from psi(h/2) = psi_nn(0) h^2/8 when psi = psi_n = 0).
  The streamfunction solve must then see the wall's curvature: psi_nn = -omega_w
  at a no-slip wall, so the Dirichlet ghost is -psi_1 - omega_w h^2/4, with
  omega_w extrapolated (quadratically) from the interior vorticity. The plain
  ghost -psi_1 assumes psi_nn = 0 there; its O(h^2) error in psi_1, divided by
  h^2 in the wall formula, is what made the Thom scheme only first order.
  Tangential velocity in the first cell uses the cubic ghost 2 psi_1 - psi_2/9
  (psi = psi_n = 0 at the wall).
- free-slip: omega = 0 on the wall, psi odd about it (ghost -psi_1, omega ghost -omega_1).
- fixed temperature: ghost 2 T_w - T_1 for diffusion, a one-sided second-order
  gradient (T_2 + 3 T_1 - 4 T_w)/(3h) in the first cell for advection and buoyancy.
- insulated: ghost T_1 (dT/dn = 0 at the wall).

Pressure is not computed: `p` is NaN and the run says so in its attributes.

Measured (2026-12-14, tests/verification/test_pypde.py): RMS error of T on
hot_blob at t = 0.005 against the projection solver at 400: 5.23e-3 (50),
1.27e-3 (100), 3.07e-4 (200), order 2.05; with the plain ghost
("thom-first-order", the prototype's treatment) 8.4e-3 (32), 3.4e-3 (64), order 1.3,
and unstable at 128 at the default dt.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from fractions import Fraction
from typing import Any

import numba
import numpy as np
import scipy.fft
import xarray as xr

from mps.io import grid_dataset
from mps.progress import advance_to, run_bar
from mps.scene import Scene
from reference.grid import GridProblem, grid_diagnostics, grid_problem, require

SOLVER_NAME = "pypde"
PRESSURE_NOTE = "not computed (vorticity-streamfunction)"
WALL_ORDER = ("left", "right", "bottom", "top")
NO_SLIP, FREE_SLIP = 0, 1
FIXED, INSULATED = 0, 1
SCHEMES = ("euler", "runge-kutta")
WALL_VORTICITY = ("thom", "thom-first-order")

# Largest stable step as a fraction of h^2 / max(Pr, 1): the explicit limit of
# 5-point diffusion (forward Euler 2/8, classical RK4 2.785/8). Measured on
# hot_blob (2026-12-14): Euler stable at 0.26, blows up at 0.3 (64 cells) and
# 0.28 (128); RK4 stable at 0.34, blows up at 0.37 (64): the wall coupling does
# not lower the interior limit. The run uses dt_safety times this.
# Euler is the default: at this dt (proportional to h^2) its O(dt) error is
# far below the O(h^2) space error. Against the projection solver at 400 on
# hot_blob (t = 0.005) Euler and RK4 gave 5.23e-3 / 5.13e-3 (50),
# 1.273e-3 / 1.284e-3 (100), 3.074e-4 / 3.087e-4 (200), at a third of the cost.
_STABILITY_LIMIT = {"euler": 0.25, "runge-kutta": 0.348}

OPTION_DEFAULTS: dict[str, Any] = {
    "scheme": "euler",
    "dt": None,
    "dt_safety": 0.9,
    "wall_vorticity": "thom",
    "backend": "numpy",
}


class PypdeOptionError(ValueError):
    """An option of the py-pde reference is unknown or has a bad value."""


def check_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults filled in; an unknown key or bad value raises PypdeOptionError by name."""
    merged = dict(OPTION_DEFAULTS)
    for key, value in (options or {}).items():
        if key not in OPTION_DEFAULTS:
            raise PypdeOptionError(
                f"pypde option {key!r} = {value!r}: unknown; allowed: {', '.join(OPTION_DEFAULTS)}"
            )
        merged[key] = value
    if merged["scheme"] not in SCHEMES:
        raise PypdeOptionError(
            f"pypde option scheme = {merged['scheme']!r}: allowed: {', '.join(SCHEMES)}"
        )
    if merged["wall_vorticity"] not in WALL_VORTICITY:
        raise PypdeOptionError(
            f"pypde option wall_vorticity = {merged['wall_vorticity']!r}: "
            f"allowed: {', '.join(WALL_VORTICITY)}"
        )
    if merged["backend"] not in ("numba", "numpy"):
        raise PypdeOptionError(
            f"pypde option backend = {merged['backend']!r}: allowed: numba, numpy"
        )
    dt = merged["dt"]
    if dt is not None and (
        isinstance(dt, bool) or not isinstance(dt, (int, float)) or not 0.0 < dt < math.inf
    ):
        raise PypdeOptionError(f"pypde option dt = {dt!r}: must be a number > 0 (or None: auto)")
    safety = merged["dt_safety"]
    if isinstance(safety, bool) or not isinstance(safety, (int, float)) or not 0.0 < safety <= 1.0:
        raise PypdeOptionError(f"pypde option dt_safety = {safety!r}: must lie in (0, 1]")
    return merged


# --------------------------------------------------------------------------- kernels
# Arrays are in py-pde's layout: index [i, j] with i along x, j along y.


@numba.njit(cache=True)
def _poisson_source(omega, velocity_kind, curvature_correction, out):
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
def _velocity(psi, velocity_kind, dx, dy, u, v):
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
def _rates(
    omega, T, psi, velocity_kind, temperature_kind, wall_T, Pr, Ra, dx, dy, rate_omega, rate_T
):
    """Evolution rates of omega and T at every cell centre."""
    nx, ny = omega.shape
    u = np.empty((nx, ny))
    v = np.empty((nx, ny))
    _velocity(psi, velocity_kind, dx, dy, u, v)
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


# --------------------------------------------------------------------------- streamfunction


@numba.njit(cache=True)
def _tridiagonal_x(d, c_prime, inv_denominator, off_diagonal):
    """Solve, in place, one tridiagonal system along x for every y-mode (Thomas, factors given)."""
    nx, ny = d.shape
    for j in range(ny):
        d[0, j] *= inv_denominator[0, j]
    for i in range(1, nx):
        for j in range(ny):
            d[i, j] = (d[i, j] - off_diagonal * d[i - 1, j]) * inv_denominator[i, j]
    for i in range(nx - 2, -1, -1):
        for j in range(ny):
            d[i, j] -= c_prime[i, j] * d[i + 1, j]


class StreamfunctionSolver:
    """-lap_D psi = s with psi = 0 on all walls: DST-II along y, tridiagonal solves along x.

    The 5-point Laplacian with ghost -psi_1 (zero half a cell outside the last
    centre) is diagonal in the DST-II basis along y, eigenvalues
    (4/dy^2) sin^2(pi k / (2 ny)); each mode leaves a tridiagonal system along
    x, factorised once here. (Measured 1.2-1.8x faster than a 2-D DST.)
    """

    def __init__(self, nx: int, ny: int, dx: float, dy: float) -> None:
        ky = np.arange(1, ny + 1)
        lam_y = 4.0 / dy**2 * np.sin(np.pi * ky / (2 * ny)) ** 2
        diagonal = np.full(nx, 2.0 / dx**2)
        diagonal[0] = diagonal[-1] = 3.0 / dx**2  # ghost -psi_1 at both x walls
        self.off_diagonal = -1.0 / dx**2
        b = diagonal[:, None] + lam_y[None, :]
        self.c_prime = np.empty((nx, ny))
        self.inv_denominator = np.empty((nx, ny))
        self.inv_denominator[0] = 1.0 / b[0]
        self.c_prime[0] = self.off_diagonal * self.inv_denominator[0]
        for i in range(1, nx):  # once per run, nx rows: the factorisation
            self.inv_denominator[i] = 1.0 / (b[i] - self.off_diagonal * self.c_prime[i - 1])
            self.c_prime[i] = self.off_diagonal * self.inv_denominator[i]

    def __call__(self, source: np.ndarray) -> np.ndarray:
        hat = scipy.fft.dst(source, type=2, axis=1, workers=1)
        _tridiagonal_x(hat, self.c_prime, self.inv_denominator, self.off_diagonal)
        return scipy.fft.idst(hat, type=2, axis=1, workers=1)


# --------------------------------------------------------------------------- the PDE


def _wall_codes(problem: GridProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    velocity = np.array(
        [FREE_SLIP if problem.wall(w).free_slip else NO_SLIP for w in WALL_ORDER], dtype=np.int64
    )
    temperature = np.array(
        [FIXED if problem.wall(w).fixed_temperature else INSULATED for w in WALL_ORDER],
        dtype=np.int64,
    )
    values = np.array(
        [
            float(problem.wall(w).temperature) if problem.wall(w).fixed_temperature else 0.0
            for w in WALL_ORDER
        ]
    )
    return velocity, temperature, values


def _make_pde_class():
    """The PDEBase subclass, made lazily so that importing this module does not import py-pde."""
    from pde import PDEBase

    class BoussinesqVorticityPDE(PDEBase):
        """Vorticity-streamfunction Boussinesq equations; state = FieldCollection [omega, T]."""

        explicit_time_dependence = False

        def __init__(self, problem: GridProblem, *, first_order_walls: bool = False) -> None:
            super().__init__()
            self.problem = problem
            self.velocity_kind, self.temperature_kind, self.wall_T = _wall_codes(problem)
            self.first_order_walls = bool(first_order_walls)
            self.streamfunction = StreamfunctionSolver(
                problem.nx, problem.ny, problem.dx, problem.dy
            )

        # -- plain (numpy-backend) path, also used by the trackers
        def psi(self, omega: np.ndarray) -> np.ndarray:
            source = np.empty_like(omega)
            _poisson_source(omega, self.velocity_kind, not self.first_order_walls, source)
            return self.streamfunction(source)

        def velocity(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            psi = self.psi(omega)
            u = np.empty_like(psi)
            v = np.empty_like(psi)
            _velocity(psi, self.velocity_kind, self.problem.dx, self.problem.dy, u, v)
            return u, v

        def _rate_data(self, data: np.ndarray) -> np.ndarray:
            omega, T = data[0], data[1]
            psi = self.psi(np.ascontiguousarray(omega))
            out = np.empty_like(data)
            p = self.problem
            _rates(
                omega,
                T,
                psi,
                self.velocity_kind,
                self.temperature_kind,
                self.wall_T,
                p.scene.Pr,
                p.scene.Ra,
                p.dx,
                p.dy,
                out[0],
                out[1],
            )
            return out

        def evolution_rate(self, state, t: float = 0):
            rate = state.copy()
            rate.data[...] = self._rate_data(state.data)
            return rate

        # -- compiled path for py-pde's numba backend
        def make_evolution_rate(self, state, backend):
            if getattr(backend, "name", "") != "numba":
                raise NotImplementedError(f"backend {getattr(backend, 'name', backend)}")
            streamfunction = self.streamfunction
            velocity_kind = self.velocity_kind
            temperature_kind = self.temperature_kind
            wall_T = self.wall_T
            correction = not self.first_order_walls
            Pr, Ra = float(self.problem.scene.Pr), float(self.problem.scene.Ra)
            dx, dy = float(self.problem.dx), float(self.problem.dy)

            def pde_rhs(state_data, t=0.0):
                omega = state_data[0]
                T = state_data[1]
                source = np.empty_like(omega)
                _poisson_source(omega, velocity_kind, correction, source)
                # The fast sine transform has no Numba version: call scipy from compiled code.
                with numba.objmode(psi="float64[:, :]"):
                    psi = streamfunction(source)
                out = np.empty_like(state_data)
                _rates(
                    omega,
                    T,
                    psi,
                    velocity_kind,
                    temperature_kind,
                    wall_T,
                    Pr,
                    Ra,
                    dx,
                    dy,
                    out[0],
                    out[1],
                )
                return out

            return pde_rhs

    return BoussinesqVorticityPDE


# --------------------------------------------------------------------------- time step


def _as_fraction(value: float) -> Fraction:
    return Fraction(value).limit_denominator(10**12)


def _event_times(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """Diagnostic times (every diagnostics_interval, and the end) and output times."""
    n = int(math.floor(scene.end_time / scene.diagnostics_interval + 1e-9))
    t_diag = [k * scene.diagnostics_interval for k in range(n + 1)]
    if scene.end_time - t_diag[-1] > 1e-9 * scene.end_time:
        t_diag.append(scene.end_time)
    outputs = list(scene.output_times) or [0.0, scene.end_time]
    return np.array(t_diag), np.array(outputs, dtype=np.float64)


def _stable_dt(problem: GridProblem, scheme: str, safety: float) -> float:
    """Explicit diffusion limit: fraction of h^2/max(Pr, 1) (vorticity diffuses at Pr, T at 1)."""
    h2 = min(problem.dx, problem.dy) ** 2
    return safety * _STABILITY_LIMIT[scheme] * h2 / max(problem.scene.Pr, 1.0)


def _lattice_dt(scene: Scene, dt_max: float) -> float:
    """The largest dt <= dt_max that lands exactly on every diagnostic and output time."""
    times = [scene.diagnostics_interval, scene.end_time, *scene.output_times]
    base = Fraction(0)
    for t in times:
        f = _as_fraction(t)
        base = (
            Fraction(
                math.gcd(base.numerator * f.denominator, f.numerator * base.denominator),
                base.denominator * f.denominator,
            )
            if base
            else f
        )
    base_float = float(base)
    if base_float < 1e-6 * scene.end_time:
        raise PypdeOptionError(
            f"time.outputs = {list(scene.output_times)}, time.diagnostics_interval = "
            f"{scene.diagnostics_interval}: no common step divides them (pypde steps with a "
            "fixed dt that must land on every one); use round numbers"
        )
    steps = max(1, math.ceil(base_float / dt_max - 1e-9))
    return base_float / steps


# --------------------------------------------------------------------------- run


def run_pypde(
    scene: Scene,
    grid: str | int | tuple[int, int],
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` on py-pde at `grid`; a grid run (mps.io.grid_dataset) with solver "pypde"."""
    t_build = time.perf_counter()
    require(scene, SOLVER_NAME, composition=False)
    opts = check_options(options)
    problem = grid_problem(scene, grid)
    if problem.nx < 4 or problem.ny < 4:
        raise PypdeOptionError(f"grid = {grid!r}: pypde needs at least 4 cells on each axis")

    import pde

    pde_class = _make_pde_class()
    equation = pde_class(problem, first_order_walls=opts["wall_vorticity"] == "thom-first-order")
    cartesian = pde.CartesianGrid(
        [[0.0, scene.Lx], [0.0, scene.Ly]], [problem.nx, problem.ny], periodic=False
    )
    omega0 = pde.ScalarField(cartesian, 0.0, label="vorticity")
    T0 = pde.ScalarField(cartesian, problem.initial_T().T.copy(), label="temperature")
    state = pde.FieldCollection([omega0, T0])

    dt_limit = (
        opts["dt"]
        if opts["dt"] is not None
        else _stable_dt(problem, opts["scheme"], opts["dt_safety"])
    )
    dt = _lattice_dt(scene, dt_limit)
    t_diag, t_out = _event_times(scene)

    diag_rows: list[dict[str, float]] = []
    snapshots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def nearest(times: np.ndarray, t: float) -> int | None:
        """Index of the event within half a step of t (the stepper lands on the lattice)."""
        k = int(np.argmin(np.abs(times - t)))
        return k if abs(times[k] - t) <= 0.5 * dt else None

    def record(field, t: float) -> None:
        data = field.data
        try:
            with np.errstate(over="raise", invalid="raise"):
                if not np.all(np.isfinite(data)):
                    raise FloatingPointError("non-finite state")
                u, v = equation.velocity(np.ascontiguousarray(data[0]))
                T = data[1]
                row = grid_diagnostics(problem, u.T, v.T, T.T)
        except FloatingPointError:
            raise FloatingPointError(
                f"pypde: the run blew up by t = {t:.6g} (dt = {dt:.3g}); "
                f"try a smaller option dt_safety (now {opts['dt_safety']}) or option dt"
            ) from None
        if nearest(t_diag, t) is not None:
            row["dt"] = dt
            diag_rows.append(row)
        k = nearest(t_out, t)
        if k is not None:
            snapshots[k] = (u.T.copy(), v.T.copy(), T.T.copy())

    events = np.unique(np.concatenate([t_diag, t_out]))

    # Our run bar, not py-pde's ProgressTracker (which knows no pool worker's line),
    # moved at the event times where the solver stops anyway: no extra interrupts.
    def record_and_show(field, t: float) -> None:
        record(field, t)
        advance_to(bar, t)

    trackers: list[Any] = [pde.trackers.CallbackTracker(record_and_show, interrupts=events)]
    backend = opts["backend"]
    # Load (or compile, on a cold cache) the Numba kernels now, so "solve" times the loop only.
    equation._rate_data(state.data)
    build_seconds = time.perf_counter() - t_build

    bar = run_bar(scene.end_time, f"pypde {scene.name} {problem.nx}x{problem.ny}", enabled=progress)
    t_solve = time.perf_counter()
    with bar:
        _, info = equation.solve(
            state,
            t_range=scene.end_time,
            dt=dt,
            tracker=trackers,
            solver=opts["scheme"],
            backend=backend,
            ret_info=True,
        )
    solve_total = time.perf_counter() - t_solve
    compile_seconds = float(info["controller"]["profiler"].get("compilation", 0.0))

    if len(snapshots) != len(t_out) or len(diag_rows) != len(t_diag):
        raise RuntimeError(
            f"pypde: collected {len(snapshots)}/{len(t_out)} snapshots and "
            f"{len(diag_rows)}/{len(t_diag)} diagnostics; the step dt = {dt} missed an event time"
        )
    shape = (len(t_out), problem.ny, problem.nx)
    fields = {name: np.empty(shape) for name in ("u", "v", "T")}
    for k in range(len(t_out)):
        fields["u"][k], fields["v"][k], fields["T"][k] = snapshots[k]
    fields["p"] = np.full(shape, np.nan)
    names = sorted({name for row in diag_rows for name in row})
    diagnostics = {name: np.array([row.get(name, np.nan) for row in diag_rows]) for name in names}

    recorded_options = dict(opts)
    recorded_options["dt"] = dt
    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=recorded_options,
        times=t_out,
        x=problem.x,
        y=problem.y,
        fields=fields,
        t_diag=t_diag,
        diagnostics=diagnostics,
        timings={
            "build": build_seconds + compile_seconds,
            "solve": solve_total - compile_seconds,
        },
        extra_attrs={
            "pressure": PRESSURE_NOTE,
            "formulation": "vorticity-streamfunction, cell-centred, py-pde CartesianGrid",
            "time_step": dt,
            "steps": int(info.get("solver", {}).get("steps", 0)),
            "pypde_backend": backend,
        },
    )
