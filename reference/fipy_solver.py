"""FiPy finite-volume reference: Boussinesq convection in primitive variables.

The scene is read through `reference.grid.grid_problem`; this module builds the
mesh (`fipy.Grid2D`), the variables with their wall conditions
(`CellVariable.constrain`; insulated and free-slip walls are FiPy's natural
zero-flux condition) and every implicit operator from FiPy terms: the Laplacian
of T, u, v with their walls (`DiffusionTerm`) and the pinned pressure-correction
Laplacian (`DiffusionTerm` plus an `ImplicitSourceTerm` pin). Their matrices and
boundary vectors are taken from FiPy once; the Crank-Nicolson matrices
I/dt - D/2 L formed from them are factorised once per distinct dt with
`scipy.sparse.linalg.splu` (FiPy's own LU solver refactorises at every solve:
234 s at 200 x 200). The explicit parts (advection, gradients, divergence) are
vectorised numpy on the (ny, nx) cell arrays, which are FiPy's cell order.

Method (collocated cell-centred finite volume, second order in space and time):
- temperature and momentum: Crank-Nicolson diffusion, second-order Adams-Bashforth
  (AB2, variable step) for advection, which is central and in flux form with the
  divergence-free face velocities; buoyancy Pr Ra (T - B C) e_y at t + dt/2 from
  the new temperature and composition;
- incremental pressure-correction projection: a provisional velocity with the old
  pressure gradient, Rhie-Chow face velocities, a pinned Neumann Poisson equation
  for the correction (its compact operator makes the face velocities divergence
  free to round-off), then cell velocities and pressure corrected. The cell
  pressure gradient is central inside and second-order one-sided in the wall
  cells, so a hydrostatic pressure (quadratic for T = y) is balanced exactly;
- composition C: no diffusion; a TVD scheme (van Leer limiter, or first-order
  upwind on request) in flux form with two-stage SSP Runge-Kutta, advected by the
  divergence-free face velocities at t + dt/2. It conserves the integral of C to
  round-off and keeps 0 <= C <= 1; its numerical diffusion is what comparisons see.
- time step: dt = (event interval) / k, k from the ladder 1, 2, 3, 4, 6, 8, 12, ...,
  the smallest that keeps the advective Courant number max(|u|/dx + |v|/dy) dt,
  extrapolated to the end of the step, <= cfl. Every output and diagnostics time
  is hit exactly and the matrices are refactorised only when k changes (a few
  times while a flow spins up; hot_blob at 200 x 200 keeps k = 1 throughout).

Measured on 2026-12-14 (2 cores shared with other jobs, load 2-4): hot_blob to
t = 0.005 at 200 x 200 in 20-41 s (500 steps, 3 factorisations); RMS difference
of T from reference.projection at 200 x 200: 2.4e-5.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from reference.grid import GridProblem, grid_diagnostics, grid_problem, require

if TYPE_CHECKING:
    import xarray as xr

SOLVER_NAME = "fipy"
COMPOSITION_LIMITERS = ("van_leer", "upwind")
DEFAULT_OPTIONS: dict[str, Any] = {
    "cfl": 0.5,
    "dt_max": None,
    "composition_limiter": "van_leer",
}
SCHEME_DESCRIPTION = (
    "collocated FV on fipy.Grid2D; Crank-Nicolson diffusion + AB2 central advection; "
    "incremental pressure-correction projection with Rhie-Chow face velocities; "
    "composition: TVD flux form + SSP-RK2, no diffusion"
)
# Composition diagnostics: the mixed area counts cells with C strictly in this band.
SPREAD_BAND = (0.05, 0.95)
_FACTOR_CACHE_SIZE = 4
# A step whose Courant number exceeds this has blown up (the step rule aims at cfl <= 1).
UNSTABLE_COURANT = 2.0


class FipyOptionError(ValueError):
    """An option of the FiPy reference is unknown or out of range."""


# --------------------------------------------------------------------------- FiPy import


@contextlib.contextmanager
def _bare_argv() -> Iterator[None]:
    """FiPy parses sys.argv on import (--petsc, --cache, ...): hide the caller's arguments."""
    saved = sys.argv
    sys.argv = saved[:1]
    try:
        yield
    finally:
        sys.argv = saved


def import_fipy():
    """Import FiPy lazily with the scipy back-end and without the caller's command line."""
    if "fipy" in sys.modules:
        return sys.modules["fipy"]
    os.environ.setdefault("FIPY_SOLVERS", "scipy")
    with _bare_argv():
        import fipy
    return fipy


# --------------------------------------------------------------------------- options


def resolve_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """Defaults merged with `options`; unknown keys and bad values raise FipyOptionError."""
    merged = dict(DEFAULT_OPTIONS)
    for key, value in (options or {}).items():
        if key not in DEFAULT_OPTIONS:
            raise FipyOptionError(
                f"fipy option {key!r} = {value!r}: unknown; allowed: {', '.join(DEFAULT_OPTIONS)}"
            )
        merged[key] = value
    cfl = merged["cfl"]
    if isinstance(cfl, bool) or not isinstance(cfl, (int, float)) or not 0.0 < cfl <= 1.0:
        raise FipyOptionError(f"fipy option cfl = {cfl!r}: must be a number in (0, 1]")
    merged["cfl"] = float(cfl)
    dt_max = merged["dt_max"]
    if dt_max is not None:
        if isinstance(dt_max, bool) or not isinstance(dt_max, (int, float)) or not dt_max > 0.0:
            raise FipyOptionError(f"fipy option dt_max = {dt_max!r}: must be a number > 0 or None")
        merged["dt_max"] = float(dt_max)
    if merged["composition_limiter"] not in COMPOSITION_LIMITERS:
        raise FipyOptionError(
            f"fipy option composition_limiter = {merged['composition_limiter']!r}: "
            f"allowed: {', '.join(COMPOSITION_LIMITERS)}"
        )
    return merged


# --------------------------------------------------------------------------- operators


def _fipy_system(term: Any, var: Any, dt: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """The matrix and right-hand side FiPy assembles for `term` (M x = rhs)."""
    solver = term._prepareLinearSystem(var, None, (), dt)
    matrix = solver.matrix.matrix.tocsr().astype(np.float64)
    rhs = np.array(solver.RHSvector, dtype=np.float64)
    return matrix, rhs


class _Operators:
    """FiPy mesh, variables and the affine Laplacians  lap(q) ~ L q + g  of each field."""

    def __init__(self, problem: GridProblem, with_flow: bool, with_temperature: bool) -> None:
        fipy = import_fipy()
        self.problem = problem
        nx, ny, dx, dy = problem.nx, problem.ny, problem.dx, problem.dy
        self.mesh = fipy.Grid2D(dx=dx, dy=dy, nx=nx, ny=ny)
        # Grid2D numbers cells x fastest, so a flat cell vector reshapes to (ny, nx).
        centres = np.asarray(self.mesh.cellCenters.value)
        X, Y = problem.mesh()
        if not (np.allclose(centres[0], X.ravel()) and np.allclose(centres[1], Y.ravel())):
            raise AssertionError("fipy.Grid2D cell order differs from the (ny, nx) layout")
        self.volume = dx * dy
        faces = {
            "left": self.mesh.facesLeft,
            "right": self.mesh.facesRight,
            "bottom": self.mesh.facesBottom,
            "top": self.mesh.facesTop,
        }
        self.laplacians: dict[str, tuple[sp.csr_matrix, np.ndarray]] = {}
        if with_temperature:
            T = fipy.CellVariable(mesh=self.mesh, name="T", value=0.0)
            for name, wall_faces in faces.items():
                wall = problem.wall(name)
                if wall.fixed_temperature:
                    T.constrain(float(wall.temperature), wall_faces)
                # insulated: FiPy's natural zero-flux condition
            self.laplacians["T"] = self._laplacian(fipy, T)
        if with_flow:
            u = fipy.CellVariable(mesh=self.mesh, name="u", value=0.0)
            v = fipy.CellVariable(mesh=self.mesh, name="v", value=0.0)
            for name, wall_faces in faces.items():
                normal, tangential = (u, v) if name in ("left", "right") else (v, u)
                normal.constrain(0.0, wall_faces)  # impermeable wall
                if not problem.wall(name).free_slip:
                    tangential.constrain(0.0, wall_faces)  # no slip
                # free slip: zero tangential stress, FiPy's natural condition
            self.laplacians["u"] = self._laplacian(fipy, u)
            self.laplacians["v"] = self._laplacian(fipy, v)
            self.pressure_matrix = self._pressure_matrix(fipy)

    def _laplacian(self, fipy: Any, var: Any) -> tuple[sp.csr_matrix, np.ndarray]:
        # FiPy assembles DiffusionTerm(1) as A q = b with  integral of lap(q) = A q - b.
        A, b = _fipy_system(fipy.DiffusionTerm(coeff=1.0), var, 1.0)
        return (A / self.volume).tocsr(), -b / self.volume

    def _pressure_matrix(self, fipy: Any) -> sp.csc_matrix:
        """Neumann Laplacian of the pressure correction, pinned in cell 0.

        An implicit source -c phi in one cell (c the size of a diagonal entry)
        makes the matrix regular. The Neumann
        system is compatible (walls carry no flux), so summing its rows forces
        phi_0 = 0 and every other equation holds exactly.
        """
        phi = fipy.CellVariable(mesh=self.mesh, name="phi", value=0.0)
        scale = 2.0 / self.problem.dx**2 + 2.0 / self.problem.dy**2
        pin = fipy.CellVariable(mesh=self.mesh, value=0.0)
        pin.setValue(scale, where=np.arange(self.mesh.numberOfCells) == 0)
        A, _ = _fipy_system(fipy.DiffusionTerm(coeff=1.0) - fipy.ImplicitSourceTerm(pin), phi, 1.0)
        return (A / self.volume).tocsc()


def _same_operator(
    a: tuple[sp.csr_matrix, np.ndarray], b: tuple[sp.csr_matrix, np.ndarray]
) -> bool:
    return (a[0] != b[0]).nnz == 0 and np.array_equal(a[1], b[1])


def _factorise(matrix: sp.spmatrix):
    # All matrices here are symmetric: a symmetric ordering halves the fill of COLAMD.
    return splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})


class _CrankNicolson:
    """(I/dt - D/2 L) q_new = q/dt + D/2 L q + D g + S, factorised once per dt."""

    def __init__(self, laplacian: tuple[sp.csr_matrix, np.ndarray], diffusivity: float) -> None:
        self.L, self.g = laplacian
        self.D = diffusivity
        self._factors: OrderedDict[float, Any] = OrderedDict()
        self.factorisations = 0
        self.factorisation_seconds = 0.0

    def _factor(self, dt: float):
        # Event intervals differ from the nominal step in the last bits: key by 10 digits.
        key = float(f"{dt:.10e}")
        if key in self._factors:
            self._factors.move_to_end(key)
            return self._factors[key]
        n = self.L.shape[0]
        start = time.perf_counter()
        factor = _factorise(sp.identity(n, format="csr") / key - 0.5 * self.D * self.L)
        self.factorisation_seconds += time.perf_counter() - start
        self.factorisations += 1
        self._factors[key] = factor
        if len(self._factors) > _FACTOR_CACHE_SIZE:
            self._factors.popitem(last=False)
        return factor

    def step(self, q: np.ndarray, source: np.ndarray, dt: float) -> np.ndarray:
        return self.step_many([q], [source], dt)[0]

    def step_many(
        self, qs: list[np.ndarray], sources: list[np.ndarray], dt: float
    ) -> list[np.ndarray]:
        """Several fields with this operator in one triangular solve (columns)."""
        flat = np.stack([q.ravel() for q in qs], axis=1)
        rhs = flat / dt + 0.5 * self.D * (self.L @ flat) + self.D * self.g[:, None]
        rhs += np.stack([s.ravel() for s in sources], axis=1)
        new = self._factor(dt).solve(rhs)
        return [new[:, k].reshape(q.shape) for k, q in enumerate(qs)]


# --------------------------------------------------------------------------- explicit parts


def _advection(q: np.ndarray, fx: np.ndarray, fy: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """div(F q_f), central face values; fx (ny, nx+1), fy (ny+1, nx) vanish on walls."""
    flux_x = np.zeros_like(fx)
    flux_y = np.zeros_like(fy)
    flux_x[:, 1:-1] = fx[:, 1:-1] * 0.5 * (q[:, :-1] + q[:, 1:])
    flux_y[1:-1, :] = fy[1:-1, :] * 0.5 * (q[:-1, :] + q[1:, :])
    return np.diff(flux_x, axis=1) / dx + np.diff(flux_y, axis=0) / dy


def _limited_faces(c: np.ndarray, flux: np.ndarray, axis: int, limiter: str) -> np.ndarray:
    """TVD face values of c on the interior faces normal to `axis`, upwinded by `flux`."""
    # Zero-gradient ghost cells: the limiter falls back to upwind next to walls.
    padded = np.pad(c, [(1, 1) if a == axis else (0, 0) for a in range(2)], mode="edge")
    take = lambda start, stop: np.take(padded, np.arange(start, stop), axis=axis)
    n = c.shape[axis]
    upwind_far, left, right, downwind_far = (
        take(0, n - 1),
        take(1, n),
        take(2, n + 1),
        take(3, n + 2),
    )
    positive = flux > 0.0
    donor = np.where(positive, left, right)
    if limiter == "upwind":
        return donor
    acceptor = np.where(positive, right, left)
    behind = np.where(positive, upwind_far, downwind_far)
    jump = acceptor - donor
    back = donor - behind
    # van Leer: psi(r) jump = 2 max(0, back jump) / (back + jump), written without dividing by 0.
    product = back * jump
    denom = back + jump
    safe = np.where(product > 0.0, denom, 1.0)
    correction = np.where(product > 0.0, product / safe, 0.0)
    return donor + correction


def _composition_rate(
    c: np.ndarray, fx: np.ndarray, fy: np.ndarray, dx: float, dy: float, limiter: str
) -> np.ndarray:
    flux_x = np.zeros_like(fx)
    flux_y = np.zeros_like(fy)
    interior_x, interior_y = fx[:, 1:-1], fy[1:-1, :]
    flux_x[:, 1:-1] = interior_x * _limited_faces(c, interior_x, 1, limiter)
    flux_y[1:-1, :] = interior_y * _limited_faces(c, interior_y, 0, limiter)
    return -(np.diff(flux_x, axis=1) / dx + np.diff(flux_y, axis=0) / dy)


def _advect_composition(
    c: np.ndarray,
    fx: np.ndarray,
    fy: np.ndarray,
    dt: float,
    grid: tuple[float, float],
    limiter: str,
) -> np.ndarray:
    """Two-stage SSP Runge-Kutta (Heun): a convex combination of TVD Euler steps."""
    dx, dy = grid
    stage = c + dt * _composition_rate(c, fx, fy, dx, dy, limiter)
    return 0.5 * c + 0.5 * (stage + dt * _composition_rate(stage, fx, fy, dx, dy, limiter))


def _cell_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Central inside, second-order one-sided in wall cells (exact for quadratic p)."""
    return _derivative(p, dx, axis=1), _derivative(p, dy, axis=0)


def _derivative(p: np.ndarray, h: float, axis: int) -> np.ndarray:
    q = p if axis == 0 else p.T
    out = np.empty_like(q)
    out[1:-1] = (q[2:] - q[:-2]) / (2.0 * h)
    out[0] = (-3.0 * q[0] + 4.0 * q[1] - q[2]) / (2.0 * h)
    out[-1] = (3.0 * q[-1] - 4.0 * q[-2] + q[-3]) / (2.0 * h)
    return out if axis == 0 else out.T


def _face_gradient(p: np.ndarray, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
    """Compact normal gradients on the interior faces."""
    return np.diff(p, axis=1) / dx, np.diff(p, axis=0) / dy


def _divergence(fx: np.ndarray, fy: np.ndarray, dx: float, dy: float) -> np.ndarray:
    return np.diff(fx, axis=1) / dx + np.diff(fy, axis=0) / dy


# --------------------------------------------------------------------------- time plan


def _event_times(scene) -> tuple[np.ndarray, np.ndarray]:
    """Diagnostics times (every diagnostics_interval, plus the end) and all stopping times."""
    end, interval = scene.end_time, scene.diagnostics_interval
    count = int(math.floor(end / interval + 1e-9))
    t_diag = interval * np.arange(count + 1)
    if end - t_diag[-1] > 1e-9 * interval:
        t_diag = np.append(t_diag, end)
    else:
        t_diag[-1] = end
    outputs = np.asarray(scene.output_times, dtype=np.float64)
    events = np.union1d(t_diag, outputs)
    # Merge times closer than round-off so no step is vanishingly short.
    keep = np.concatenate([[True], np.diff(events) > 1e-9 * interval])
    return t_diag, events[keep]


# --------------------------------------------------------------------------- solver


class _FipyBoussinesq:
    def __init__(self, problem: GridProblem, opts: dict[str, Any]) -> None:
        scene = problem.scene
        needs = scene.needs()
        self.problem = problem
        self.opts = opts
        self.dx, self.dy = problem.dx, problem.dy
        self.Pr, self.Ra = scene.Pr, scene.Ra
        self.buoyancy_ratio = scene.buoyancy_ratio
        self.with_temperature = needs.temperature
        self.with_composition = needs.composition
        composition_buoyancy = needs.composition and self.buoyancy_ratio != 0.0
        # Without buoyancy the fluid starts and stays at rest: no momentum solve at all.
        self.with_flow = scene.Ra > 0.0 and (needs.thermal_buoyancy or composition_buoyancy)
        self.ops = _Operators(problem, self.with_flow, self.with_temperature)
        ny, nx = problem.ny, problem.nx
        self.T = problem.initial_T()
        self.C = problem.initial_C() if self.with_composition else None
        self.u = np.zeros((ny, nx))
        self.v = np.zeros((ny, nx))
        self.p = np.zeros((ny, nx))
        self.fx = np.zeros((ny, nx + 1))
        self.fy = np.zeros((ny + 1, nx))
        self.pressure_seconds = 0.0
        self.previous: dict[str, Any] | None = None  # advection terms and fluxes of step n-1
        self.dt_previous: float | None = None
        if self.with_temperature:
            self.heat = _CrankNicolson(self.ops.laplacians["T"], 1.0)
        if self.with_flow:
            self.momentum_u = _CrankNicolson(self.ops.laplacians["u"], self.Pr)
            self.momentum_v = (
                self.momentum_u  # same walls for u and v (e.g. all no-slip): one factorisation
                if _same_operator(self.ops.laplacians["u"], self.ops.laplacians["v"])
                else _CrankNicolson(self.ops.laplacians["v"], self.Pr)
            )
            start = time.perf_counter()
            self.pressure = _factorise(self.ops.pressure_matrix)
            self.pressure_seconds = time.perf_counter() - start
            self.p = self._hydrostatic_pressure()

    # -- pieces
    def _buoyancy(self, T: np.ndarray, C: np.ndarray | None) -> np.ndarray:
        b = T if C is None else T - self.buoyancy_ratio * C
        return self.Pr * self.Ra * b

    def _solve_pressure(self, rhs: np.ndarray) -> np.ndarray:
        return self.pressure.solve(rhs.ravel()).reshape(rhs.shape)

    def _hydrostatic_pressure(self) -> np.ndarray:
        """Initial pressure whose face gradient balances the initial buoyancy's face values."""
        b = self._buoyancy(self.T, self.C)
        fy = np.zeros_like(self.fy)
        fy[1:-1, :] = 0.5 * (b[:-1, :] + b[1:, :])
        return self._solve_pressure(_divergence(np.zeros_like(self.fx), fy, self.dx, self.dy))

    def advective_rate(self) -> float:
        """max(|u|/dx + |v|/dy): dt times this is the Courant number."""
        if not self.with_flow:
            return 0.0
        return float(np.max(np.abs(self.u) / self.dx + np.abs(self.v) / self.dy))

    def initial_rate_growth(self) -> float:
        """Bound on d/dt max(|u|/dx + |v|/dy) from rest: the buoyancy range accelerates it."""
        if not self.with_flow:
            return 0.0
        b = self._buoyancy(self.T, self.C)
        return float(np.ptp(b)) * (1.0 / self.dx + 1.0 / self.dy)

    def _ab2(self, name: str, current: np.ndarray, weight: float) -> np.ndarray:
        if self.previous is None:
            return current
        return (1.0 + 0.5 * weight) * current - 0.5 * weight * self.previous[name]

    # -- one step
    def step(self, dt: float) -> None:
        dx, dy = self.dx, self.dy
        weight = 0.0 if self.dt_previous is None else dt / self.dt_previous
        saved: dict[str, Any] = {"fx": self.fx, "fy": self.fy}
        T_old, C_old = self.T, self.C
        if self.with_temperature:
            adv_T = _advection(self.T, self.fx, self.fy, dx, dy) if self.with_flow else None
            source = -self._ab2("adv_T", adv_T, weight) if adv_T is not None else 0.0 * self.T
            saved["adv_T"] = adv_T
            self.T = self.heat.step(self.T, source, dt)
        if self.with_composition and self.with_flow:
            fx_half = self._ab2("fx", self.fx, weight)
            fy_half = self._ab2("fy", self.fy, weight)
            self.C = _advect_composition(
                self.C, fx_half, fy_half, dt, (dx, dy), self.opts["composition_limiter"]
            )
        if self.with_flow:
            self._momentum_and_projection(dt, weight, saved, T_old, C_old)
        self.previous = saved
        self.dt_previous = dt

    def _momentum_and_projection(self, dt, weight, saved, T_old, C_old) -> None:
        dx, dy = self.dx, self.dy
        adv_u = _advection(self.u, self.fx, self.fy, dx, dy)
        adv_v = _advection(self.v, self.fx, self.fy, dx, dy)
        saved["adv_u"], saved["adv_v"] = adv_u, adv_v
        C_mid = None if self.C is None else 0.5 * (C_old + self.C)
        buoyancy = self._buoyancy(0.5 * (T_old + self.T), C_mid)
        gpx, gpy = _cell_gradient(self.p, dx, dy)
        source_u = -self._ab2("adv_u", adv_u, weight) - gpx
        source_v = -self._ab2("adv_v", adv_v, weight) - gpy + buoyancy
        if self.momentum_v is self.momentum_u:
            u_star, v_star = self.momentum_u.step_many([self.u, self.v], [source_u, source_v], dt)
        else:
            u_star = self.momentum_u.step(self.u, source_u, dt)
            v_star = self.momentum_v.step(self.v, source_v, dt)
        # Rhie-Chow: interpolate the velocity without its pressure gradient, then
        # apply the compact face gradient, so no checkerboard pressure survives.
        fgx, fgy = _face_gradient(self.p, dx, dy)
        fx = np.zeros_like(self.fx)
        fy = np.zeros_like(self.fy)
        bare_u = u_star + dt * gpx
        bare_v = v_star + dt * gpy
        fx[:, 1:-1] = 0.5 * (bare_u[:, :-1] + bare_u[:, 1:]) - dt * fgx
        fy[1:-1, :] = 0.5 * (bare_v[:-1, :] + bare_v[1:, :]) - dt * fgy
        phi = self._solve_pressure(_divergence(fx, fy, dx, dy) / dt)
        cgx, cgy = _cell_gradient(phi, dx, dy)
        fgx, fgy = _face_gradient(phi, dx, dy)
        fx[:, 1:-1] -= dt * fgx
        fy[1:-1, :] -= dt * fgy
        self.u = u_star - dt * cgx
        self.v = v_star - dt * cgy
        self.p = self.p + phi
        self.fx, self.fy = fx, fy

    def _implicit_solvers(self) -> list[_CrankNicolson]:
        solvers = [self.heat] if self.with_temperature else []
        if self.with_flow:
            solvers += [self.momentum_u] + (
                [self.momentum_v] * (self.momentum_v is not self.momentum_u)
            )
        return solvers

    def factorisations(self) -> int:
        return sum(s.factorisations for s in self._implicit_solvers()) + int(self.with_flow)

    def factorisation_seconds(self) -> float:
        return (
            sum(s.factorisation_seconds for s in self._implicit_solvers()) + self.pressure_seconds
        )

    def divergence_max(self) -> float:
        return float(np.max(np.abs(_divergence(self.fx, self.fy, self.dx, self.dy))))


def _step_ladder(needed: int) -> int:
    """The smallest of 1, 2, 3, 4, 6, 8, 12, 16, ... that is >= needed.

    Step counts from this ladder (ratios 4/3 and 3/2) change rarely while the flow
    speeds up, so each matrix is refactorised a few times per run, not at every
    diagnostics interval.
    """
    power = 1
    while True:
        for k in (power, 3 * power // 2) if power >= 2 else (1,):
            if k >= needed:
                return k
        power *= 2


def _courant_step(rate: float, growth: float, cfl: float) -> float:
    """Largest dt with (rate + growth dt) dt <= cfl: the Courant number at the step's end."""
    if growth <= 0.0:
        return math.inf if rate <= 0.0 else cfl / rate
    return 2.0 * cfl / (rate + math.sqrt(rate * rate + 4.0 * growth * cfl))


def _choose_steps(
    interval: float, rate: float, growth: float, opts: dict[str, Any], current: int | None
) -> int:
    """Number of equal steps across `interval`; keeps the last count while it is safe.

    `rate` is max(|u|/dx + |v|/dy) now and `growth` its expected rate of increase,
    so a flow that starts from rest and accelerates does not outrun the step.
    """
    limit = interval if opts["dt_max"] is None else min(interval, opts["dt_max"])
    limit = min(limit, _courant_step(rate, growth, opts["cfl"]))
    needed = max(1, math.ceil(interval / limit - 1e-9))
    k = _step_ladder(needed)
    if current is None or k >= current:
        return k
    # Fewer steps only when clearly safe, so the matrices are not refactorised back and forth.
    relaxed_limit = min(limit, _courant_step(rate, growth, 0.7 * opts["cfl"]))
    relaxed = _step_ladder(max(1, math.ceil(interval / relaxed_limit - 1e-9)))
    return relaxed if relaxed < current else current


def run_fipy(
    scene,
    grid,
    *,
    progress: bool = True,
    options: Mapping[str, Any] | None = None,
) -> xr.Dataset:
    """Run `scene` with the FiPy finite-volume reference on `grid` (see `grid_problem`)."""
    from mps.io import grid_dataset  # xarray is loaded only when a run is made
    from mps.progress import advance_to, run_bar

    opts = resolve_options(options)
    require(scene, SOLVER_NAME)  # every wall type and composition are supported
    problem = grid_problem(scene, grid)
    build_start = time.perf_counter()
    solver = _FipyBoussinesq(problem, opts)
    build_seconds = time.perf_counter() - build_start

    solve_start = time.perf_counter()
    t_diag, events = _event_times(scene)
    output_times = np.asarray(scene.output_times, dtype=np.float64)
    names = ["u", "v", "p", "T"] + (["C"] if solver.with_composition else [])
    snapshots: dict[str, list[np.ndarray]] = {name: [] for name in names}
    diag_rows: list[dict[str, float]] = []
    dt_used: list[float] = []
    spacing = 1e-9 * scene.diagnostics_interval

    def record(t: float, last_dt: float) -> None:
        if np.any(np.abs(t_diag - t) <= spacing):
            row = grid_diagnostics(problem, solver.u, solver.v, solver.T)
            if solver.with_composition:
                C = solver.C
                mixed = (C > SPREAD_BAND[0]) & (C < SPREAD_BAND[1])
                row["composition_spread_area"] = float(np.count_nonzero(mixed)) * (
                    problem.dx * problem.dy
                )
                row["composition_max"] = float(np.max(C))
            diag_rows.append(row)
            dt_used.append(last_dt)
        if np.any(np.abs(output_times - t) <= spacing):
            state = {"u": solver.u, "v": solver.v, "p": solver.p - solver.p.mean(), "T": solver.T}
            if solver.with_composition:
                state["C"] = solver.C
            for name in names:
                snapshots[name].append(np.array(state[name], dtype=np.float64))

    t = 0.0
    steps_per_interval: int | None = None
    steps_total = 0
    max_courant = 0.0
    record(0.0, math.nan)
    bar = run_bar(scene.end_time, f"fipy {scene.name} {problem.nx}x{problem.ny}", enabled=progress)
    # Limited composition fluxes of nearly pure cells underflow harmlessly to zero.
    with np.errstate(under="ignore"), bar:
        rate_before = solver.advective_rate()
        growth = solver.initial_rate_growth()
        previous_interval = math.inf
        for target in events[1:]:
            interval = float(target - t)
            rate = solver.advective_rate()
            if t > 0.0:
                growth = max(0.0, (rate - rate_before) / previous_interval)
            steps_per_interval = _choose_steps(interval, rate, growth, opts, steps_per_interval)
            rate_before, previous_interval = rate, interval
            dt = interval / steps_per_interval
            for k in range(steps_per_interval):
                solver.step(dt)
                rate = solver.advective_rate()
                max_courant = max(max_courant, rate * dt)
                if not np.isfinite(rate) or rate * dt > UNSTABLE_COURANT:
                    raise FloatingPointError(
                        f"fipy run of {scene.name} unstable at t = {t + (k + 1) * dt:.6g}: "
                        f"Courant number {rate * dt:.3g} (cfl option {opts['cfl']}; try less)"
                    )
            steps_total += steps_per_interval
            t = float(target)
            advance_to(bar, t)
            record(t, dt)
    if len(dt_used) > 1:
        dt_used[0] = dt_used[1]  # t = 0 gets the first step's dt, not NaN
    # Factorisations (once per distinct dt, mostly at the first step) count as building.
    factor_seconds = solver.factorisation_seconds()
    build_seconds += factor_seconds - solver.pressure_seconds
    solve_seconds = time.perf_counter() - solve_start - (factor_seconds - solver.pressure_seconds)

    diagnostics = {key: np.array([row[key] for row in diag_rows]) for key in diag_rows[0]}
    diagnostics["dt"] = np.array(dt_used)
    fields = {name: np.stack(snapshots[name]) for name in names}
    recorded_options = dict(opts)
    recorded_options.update(
        {
            "nx": problem.nx,
            "ny": problem.ny,
            "scheme": SCHEME_DESCRIPTION,
            "dt_rule": (
                "dt = event interval / k, k from 1, 2, 3, 4, 6, 8, 12, ..., the smallest with "
                "(rate + growth dt) dt <= cfl, rate = max(|u|/dx + |v|/dy), growth its rate of "
                "change over the last interval (from rest: Pr Ra range(T - B C) (1/dx + 1/dy))"
            ),
            "pressure_time": "p is the incremental-projection pressure at t - dt/2, mean zero",
        }
    )
    return grid_dataset(
        scene=scene,
        solver=SOLVER_NAME,
        options=recorded_options,
        times=output_times,
        x=problem.x,
        y=problem.y,
        fields=fields,
        t_diag=t_diag,
        diagnostics=diagnostics,
        timings={"build": build_seconds, "solve": solve_seconds},
        extra_attrs={
            "steps": steps_total,
            "factorisations": solver.factorisations(),
            "factorisation_seconds": factor_seconds,
            "max_courant": max_courant,
            "final_divergence_max": solver.divergence_max() if solver.with_flow else 0.0,
        },
    )
