"""One semi-implicit MPS time step (Koshizuka & Oka 1996, as the seed used it).

Step n -> n+1 with time step dt:
1. one cell-list search at r_e(Laplacian) on r^n; every smaller radius is a
   filter of it. The Laplacian pairs used at the provisional positions r*
   are the pairs found at r^n (a pair that moves inside r_e during the step
   enters next step; its weight there is below 0.1).
2. provisional velocity: viscosity (implicit: (I - dt Pr L) u* = u^n +
   dt Pr Ra (T - B C) e_y, BiCGSTAB per component) and buoyancy; r* = r^n + dt u*.
3. pressure: -L p = gamma (n* - n0)/(n0 dt^2) over fluid and wall particles
   (gamma = ppe_relaxation, 0.2 by default as in MPS-Basic), a
   graph Laplacian (singular: constants). The right-hand side and every
   preconditioner output are projected to zero mean, which makes the system
   consistent and CG well defined; the mean of p is zero. The AMG
   preconditioner is built on the matrix without its weakest couplings
   (pairs beyond PRECONDITIONER_RADIUS l0); CG iterates on the full matrix.
4. u^{n+1} = u* - dt grad p (minimum-pressure reference), r^{n+1} = r* + dt (u^{n+1} - u*).
5. temperature diffusion with L at r^n, implicit or explicit.
Ghost (wall and dummy) values are mirror reflections of the fluid
(mps.boundaries), interpolated with weights built at r^n and taken at the
same time level as the fluid: implicitly in the implicit solves (the operator
I - dt D (L_ff + L_fg S A) is then not symmetric, so BiCGSTAB with Jacobi),
explicitly in the explicit ones. The pressure matrix is symmetric (CG).
"""

from __future__ import annotations

import math
import time
from collections import defaultdict
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.kernels import neighbours as nbr
from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.particles import ParticleSystem
from mps.scheme import Scheme

# Explicit stability numbers: dt <= DIFFUSION_NUMBER l0^2 / diffusivity.
DIFFUSION_NUMBER = 0.125
# AMG hierarchies are reused while CG needs at most this many times the
# iterations it needed right after the last rebuild (plus a small slack).
AMG_GROWTH = 1.5
AMG_SLACK = 3
IMPLICIT_MAXITER = 1000
# The AMG preconditioner of the pressure equation is built on the pressure matrix
# restricted to pairs closer than this many l0 (CG iterates on the full matrix, to the
# same tolerance). Measured on hot_blob (CPU time, 2026-12-14): at N = 2500 the full
# 4.0 l0 matrix (44 entries per row) needed 13 CG iterations and 11.0 ms per solve,
# 2.5 l0 (20 per row) 11 and 8.0 ms; at N = 40,000 19 and 230 ms against 14 and 138 ms,
# AMG set-up 276 against 147 ms (3.0 l0 and 2.1 l0 were no better).
PRECONDITIONER_RADIUS = 2.5


class ImplicitSolveError(RuntimeError):
    """An implicit viscosity or diffusion solve did not converge."""


class Timer:
    """Wall time, process (CPU) time and call count per phase.

    CPU seconds are kept beside the wall seconds because on a shared machine wall time
    mostly measures the other jobs; the run file records the wall seconds.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.cpu_seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)

    def phase(self, name: str):
        return _Phase(self, name)


class _Phase:
    def __init__(self, timer: Timer, name: str) -> None:
        self.timer, self.name = timer, name

    def __enter__(self):
        self.t0 = time.perf_counter()
        self.c0 = time.process_time()
        return self

    def __exit__(self, *exc):
        self.timer.seconds[self.name] += time.perf_counter() - self.t0
        self.timer.cpu_seconds[self.name] += time.process_time() - self.c0
        self.timer.calls[self.name] += 1
        return False


@dataclass
class State:
    """Everything that evolves. x, y, p over all particles; u, v, T, C over fluid particles."""

    t: float
    step: int
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    p: np.ndarray
    T: np.ndarray
    C: np.ndarray | None
    q: np.ndarray  # dt^2 p over the pressure-equation particles (the warm start)
    ppe_iterations: int = 0
    ppe_residual: float = math.nan
    dt: float = math.nan

    def copy(self) -> State:
        return replace(
            self,
            x=self.x.copy(),
            y=self.y.copy(),
            u=self.u.copy(),
            v=self.v.copy(),
            p=self.p.copy(),
            T=self.T.copy(),
            C=None if self.C is None else self.C.copy(),
            q=self.q.copy(),
        )


@dataclass
class Neighbourhood:
    """The step's neighbour lists at r^n and the mirror interpolation built from the same cells."""

    offsets: np.ndarray
    indices: np.ndarray
    distances: np.ndarray
    mirror: sp.csr_matrix  # (ghost x fluid) interpolation at mirror points
    laplacian: sp.csr_matrix | None = None  # fluid rows at r^n, diagonal over all neighbours
    laplacian_diagonal: np.ndarray | None = None
    ghost_coupling: sp.csr_matrix | None = None  # fluid rows x ghost columns


def _project(v: np.ndarray) -> np.ndarray:
    return v - v.mean()


class _VCycle:
    """One V-cycle from a zero initial guess: the same operation as pyamg's
    ``aspreconditioner(cycle="V")`` without its two residual norms per application
    (two extra fine-level matvecs, a third of the preconditioner's cost).

    Written for PressureSolver's smoothers: one forward Gauss-Seidel sweep before and
    one backward sweep after the coarse correction (called directly on CSR levels).
    """

    def __init__(self, ml) -> None:
        from pyamg import amg_core

        self.levels = ml.levels
        self.coarse_solver = ml.coarse_solver
        self._gauss_seidel = amg_core.gauss_seidel

    def __call__(self, b: np.ndarray) -> np.ndarray:
        if len(self.levels) == 1:
            return self.coarse_solver(self.levels[0].A, b)
        return self._descend(0, np.ravel(b))

    def _descend(self, lvl: int, b: np.ndarray) -> np.ndarray:
        level = self.levels[lvl]
        A = level.A
        x = np.zeros_like(b)
        direct = sp.issparse(A) and A.format == "csr" and A.dtype == b.dtype == np.float64
        if direct:
            # The forward sweep pyamg's presmoother runs, without its per-call checks
            # (a sixth of the cycle's time at N = 2500).
            self._gauss_seidel(A.indptr, A.indices, A.data, x, b, 0, b.size, 1)
        else:
            level.presmoother(A, x, b)
        coarse_b = level.R @ (b - A @ x)
        if lvl == len(self.levels) - 2:
            coarse_x = self.coarse_solver(self.levels[-1].A, coarse_b)
        else:
            coarse_x = self._descend(lvl + 1, coarse_b)
        x += level.P @ coarse_x
        if direct:
            self._gauss_seidel(A.indptr, A.indices, A.data, x, b, b.size - 1, -1, -1)
        else:
            level.postsmoother(A, x, b)
        return x


class PressureSolver:
    """-L q = b on the singular Neumann-like pressure matrix, projected onto zero mean."""

    def __init__(
        self, method: str, tolerance: float, timer: Timer, weak_coupling: float = 0.0
    ) -> None:
        self.method = method
        self.weak_coupling = weak_coupling  # |a_ij| at or below this is left out of the AMG
        self.tolerance = tolerance
        self.timer = timer
        self._ml = None
        self._baseline: int | None = None
        self._last_iterations = 0
        self.force_rebuild = True
        self.rebuilds = 0

    def _preconditioner(self, A: sp.csr_matrix) -> spla.LinearOperator:
        n = A.shape[0]
        if self.method == "cg-amg":
            import pyamg

            stale = self._baseline is not None and self._last_iterations > max(
                AMG_GROWTH * self._baseline, self._baseline + AMG_SLACK
            )
            if self._ml is None or self.force_rebuild or stale:
                with self.timer.phase("ppe_setup"):
                    # One forward and one backward Gauss-Seidel sweep keep the V-cycle
                    # symmetric; measured 15 % faster per solve than pyamg's default
                    # symmetric sweeps (13 vs 9 iterations at half the smoothing cost).
                    indptr, cols, data = ops.drop_weak_couplings(
                        A.indptr, A.indices, A.data, self.weak_coupling
                    )
                    sparse = sp.csr_matrix((data, cols, indptr), shape=A.shape)
                    self._ml = pyamg.smoothed_aggregation_solver(
                        sparse,
                        symmetry="hermitian",
                        max_coarse=500,
                        presmoother=("gauss_seidel", {"sweep": "forward"}),
                        postsmoother=("gauss_seidel", {"sweep": "backward"}),
                    )
                self.rebuilds += 1
                self._baseline = None
                self.force_rebuild = False
            cycle = _VCycle(self._ml)  # assumes the smoothers configured above
            return spla.LinearOperator(
                (n, n), matvec=lambda r: _project(cycle(r)), dtype=np.float64
            )
        # cg-ilu: a tiny diagonal shift makes the incomplete factors of the singular matrix exist.
        with self.timer.phase("ppe_setup"):
            shift = 1e-10 * float(A.diagonal().mean())
            ilu = spla.spilu((A + shift * sp.identity(n, format="csr")).tocsc(), drop_tol=1e-4)
        return spla.LinearOperator((n, n), matvec=lambda r: _project(ilu.solve(r)))

    def solve(self, A: sp.csr_matrix, b: np.ndarray, x0: np.ndarray):
        """(solution with zero mean, iterations, relative residual)."""
        b = _project(b)
        norm_b = float(np.linalg.norm(b))
        if norm_b == 0.0:
            return np.zeros_like(b), 0, 0.0
        if self.method == "direct":
            with self.timer.phase("ppe_solve"):
                # Pinning q_0 = 0 keeps a consistent system exact (row 0 is minus the sum
                # of the others); the zero-mean projection then picks the same representative.
                q = np.zeros_like(b)
                q[1:] = spla.spsolve(A[1:, 1:].tocsc(), b[1:])
                q = _project(q)
            iterations = 1
        else:
            M = self._preconditioner(A)
            count = [0]

            def tick(_):
                count[0] += 1

            with self.timer.phase("ppe_solve"):
                q, info = spla.cg(
                    A,
                    b,
                    x0=_project(x0),
                    rtol=self.tolerance,
                    atol=0.0,
                    M=M,
                    callback=tick,
                    maxiter=max(200, A.shape[0] // 10),
                )
                q = _project(q)
            iterations = count[0]
            self._last_iterations = iterations
            if self._baseline is None:
                self._baseline = iterations
        residual = float(np.linalg.norm(b - A @ q)) / norm_b
        return q, iterations, residual


class Stepper:
    def __init__(self, system: ParticleSystem, scheme: Scheme, options: MPSOptions) -> None:
        self.system = system
        self.scheme = scheme
        self.options = options
        self.timer = Timer()
        c = system.constants
        # |a_ij| of a pair at PRECONDITIONER_RADIUS l0: the AMG keeps the stronger couplings.
        weak = abs(c.laplacian_coef) * (c.re_laplacian / (PRECONDITIONER_RADIUS * system.l0) - 1.0)
        self.pressure = PressureSolver(
            options.linear_solver, options.tolerance, self.timer, max(weak, 0.0)
        )
        lo_x, lo_y, hi_x, hi_y = system.bounds()
        self.grid = nbr.CellGrid.covering(
            lo_x - system.l0,
            lo_y - system.l0,
            hi_x + system.l0,
            hi_y + system.l0,
            system.constants.re_laplacian,
        )
        self.last_pressure_matrix: sp.csr_matrix | None = None  # for the benchmark
        self.implicit_iterations: dict[str, int] = {}  # last BiCGSTAB count per phase
        self.ppe_totals = [0, 0, 0.0]  # solves, iterations, largest residual (every step)
        self._static: Neighbourhood | None = None  # reused when nothing moves
        self.neighbourhood: Neighbourhood | None = None

    # ------------------------------------------------------------------ state
    def initial_state(self) -> State:
        s = self.system
        nf = s.n_fluid
        xf, yf = s.x0[:nf], s.y0[:nf]
        T = s.scene.initial_T(xf, yf)
        C = s.scene.initial_C(xf, yf) if self.scheme.composition else None
        return State(
            t=0.0,
            step=0,
            x=s.x0.copy(),
            y=s.y0.copy(),
            u=np.zeros(nf),
            v=np.zeros(nf),
            p=np.zeros(s.n_total),
            T=np.ascontiguousarray(T, dtype=np.float64),
            C=C,
            q=np.zeros(s.n_ppe),
        )

    # ------------------------------------------------------------------ neighbours
    def find_neighbours(self, state: State) -> Neighbourhood:
        if not self.scheme.flow and self._static is not None:
            return self._static
        s = self.system
        with self.timer.phase("neighbours"):
            bins = nbr.bin_into(self.grid, state.x, state.y)
            offsets, indices, distances = nbr.neighbour_lists(
                state.x, state.y, s.constants.re_laplacian, self.grid, bins
            )
            g = s.ghosts
            m_off, m_idx, m_dist = nbr.points_near(
                g.mirror_x,
                g.mirror_y,
                state.x,
                state.y,
                s.constants.re_gradient,
                self.grid,
                s.n_fluid,
                bins,
            )
            coef = ops.mirror_interpolation(
                g.mirror_x,
                g.mirror_y,
                state.x,
                state.y,
                m_off,
                m_idx,
                m_dist,
                s.constants.re_gradient,
                s.l0,
            )
            mirror = sp.csr_matrix((coef, m_idx, m_off), shape=(s.n_ghost, s.n_fluid))
        hood = Neighbourhood(offsets, indices, distances, mirror)
        if not self.scheme.flow:
            self._static = hood
        return hood

    def _fluid_laplacian(self, hood: Neighbourhood) -> tuple[sp.csr_matrix, np.ndarray]:
        if hood.laplacian is None:
            s = self.system
            c = s.constants
            with self.timer.phase("assembly"):
                indptr, cols, data, diag = ops.laplacian_matrix(
                    hood.offsets,
                    hood.indices,
                    hood.distances,
                    c.re_laplacian,
                    c.laplacian_coef,
                    s.n_fluid,
                    s.n_total,
                )
                hood.laplacian = sp.csr_matrix((data, cols, indptr), shape=(s.n_fluid, s.n_fluid))
                hood.laplacian_diagonal = diag
        return hood.laplacian, hood.laplacian_diagonal

    # ------------------------------------------------------------------ ghost values
    def ghost_velocity(self, hood: Neighbourhood, u: np.ndarray, v: np.ndarray):
        g = self.system.ghosts
        return g.sign_u * (hood.mirror @ u), g.sign_v * (hood.mirror @ v)

    def ghost_temperature(self, hood: Neighbourhood, T: np.ndarray) -> np.ndarray:
        g = self.system.ghosts
        return g.sign_T * (hood.mirror @ T) + g.offset_T

    # ------------------------------------------------------------------ diffusion
    def diffuse(
        self,
        hood: Neighbourhood,
        phi: np.ndarray,
        ghost_sign: np.ndarray,
        ghost_offset: np.ndarray,
        diffusivity: float,
        dt: float,
        method: str,
        source: np.ndarray | None,
        phase: str,
    ) -> np.ndarray:
        """phi + dt (diffusivity lap phi + source), implicit or explicit.

        Ghost values are ghost_sign * (mirror @ phi) + ghost_offset, of the same time
        level as the fluid values they reflect.
        """
        s = self.system
        c = s.constants
        if method == "explicit":
            phi_all = np.concatenate([phi, ghost_sign * (hood.mirror @ phi) + ghost_offset])
            with self.timer.phase(phase):
                lap = ops.laplacian(
                    phi_all,
                    hood.offsets,
                    hood.indices,
                    hood.distances,
                    c.re_laplacian,
                    c.laplacian_coef,
                    s.n_fluid,
                )
                out = phi + dt * diffusivity * lap
                if source is not None:
                    out += dt * source
            return out
        L, diag = self._fluid_laplacian(hood)
        G = self._ghost_coupling(hood)
        with self.timer.phase(phase):
            alpha = dt * diffusivity
            # Ghost values are sign * (mirror @ phi) + offset, taken implicitly: the matrix
            # gains alpha * G diag(sign) mirror; the offsets go to the right-hand side.
            rhs = phi.copy()
            if np.any(ghost_offset):
                rhs += alpha * (G @ ghost_offset)
            if source is not None:
                rhs += dt * source
            # M x = x - alpha (L x + G (sign * (mirror @ x))), applied without assembling the
            # sum: assembling L + G diag(sign) mirror in Numba each step cost 0.39 s of CPU
            # over the hot_blob N = 2500 run and saved 0.1 s in the solves (2026-12-14).
            mirror = hood.mirror

            def apply(x, L=L, G=G, sign=ghost_sign, alpha=alpha):
                return x - alpha * (L @ x + G @ (sign * (mirror @ x)))

            M = spla.LinearOperator(L.shape, matvec=apply, dtype=np.float64)
            # Jacobi on I - alpha L. (An AMG V-cycle of I - alpha L as the preconditioner
            # stalled BiCGSTAB: 231 and 1000+ iterations at N = 40,000, 2026-12-14.)
            inv_diag = 1.0 / (1.0 - alpha * L.data[diag])
            precondition = spla.LinearOperator(
                L.shape, matvec=lambda r: inv_diag * r, dtype=np.float64
            )
            count = [0]

            def tick(_):
                count[0] += 1

            out, info = spla.bicgstab(
                M,
                rhs,
                # The right-hand side (old value plus the sources) is closer to the answer than
                # the old value: viscosity at N = 40,000 took 7 iterations from it, 8 from u^n
                # (4 and 3 at N = 2500; 2026-12-14).
                x0=rhs,
                rtol=self.options.tolerance,
                atol=0.0,
                M=precondition,
                callback=tick,
                maxiter=IMPLICIT_MAXITER,
            )
            self.implicit_iterations[phase] = count[0]
            if info != 0:
                raise ImplicitSolveError(
                    f"{phase}: BiCGSTAB did not reach the relative residual "
                    f"{self.options.tolerance} in {count[0]} iterations (info {info})"
                )
        return out

    def reset_preconditioners(self) -> None:
        """Rebuild every reusable preconditioner at the next solve (after a checkpoint)."""
        self.pressure.force_rebuild = True

    def _ghost_coupling(self, hood: Neighbourhood) -> sp.csr_matrix:
        """coef w_ig over fluid rows and ghost columns (the ghost part of the Laplacian)."""
        if hood.ghost_coupling is None:
            s = self.system
            c = s.constants
            with self.timer.phase("assembly"):
                indptr, cols, data = ops.ghost_block(
                    hood.offsets,
                    hood.indices,
                    hood.distances,
                    c.re_laplacian,
                    c.laplacian_coef,
                    s.n_fluid,
                    s.n_fluid,
                    s.n_ghost,
                )
                hood.ghost_coupling = sp.csr_matrix(
                    (data, cols, indptr), shape=(s.n_fluid, s.n_ghost)
                )
        return hood.ghost_coupling

    # ------------------------------------------------------------------ the step
    def step(self, state: State, dt: float) -> State:
        s = self.system
        sc = self.scheme
        c = s.constants
        nf, nppe = s.n_fluid, s.n_ppe
        hood = self.find_neighbours(state)
        self.neighbourhood = hood
        new = state.copy()
        new.dt = dt
        if sc.flow:
            force = None
            if sc.buoyancy:
                buoy = state.T if sc.thermal_buoyancy else np.zeros(nf)
                if sc.compositional_buoyancy:
                    buoy = buoy - sc.buoyancy_ratio * state.C
                force = sc.Pr * sc.Ra * buoy
            g = s.ghosts
            zero = np.zeros(s.n_ghost)
            u_star = self.diffuse(
                hood, state.u, g.sign_u, zero, sc.Pr, dt, sc.viscosity, None, "viscosity_solve"
            )
            v_star = self.diffuse(
                hood, state.v, g.sign_v, zero, sc.Pr, dt, sc.viscosity, force, "viscosity_solve"
            )
            x = state.x.copy()
            y = state.y.copy()
            x[:nf] += dt * u_star
            y[:nf] += dt * v_star
            with self.timer.phase("assembly"):
                dist, n_star, indptr, cols, data = ops.pressure_system(
                    x,
                    y,
                    hood.offsets,
                    hood.indices,
                    c.re_laplacian,
                    c.re_gradient,
                    -c.laplacian_coef,
                    nppe,
                )
                A = sp.csr_matrix((data, cols, indptr), shape=(nppe, nppe))
                self.last_pressure_matrix = A
                b = self.options.ppe_relaxation * (n_star - c.n0_gradient) / c.n0_gradient
            q, its, res = self.pressure.solve(A, b, state.q)
            p = np.empty(s.n_total)
            p[:nppe] = q / (dt * dt)
            p[nppe:] = p[s.ghosts.dummy_owner]
            with self.timer.phase("correction"):
                gx, gy = ops.gradient_min_reference(
                    p, x, y, hood.offsets, hood.indices, dist, c.re_gradient, c.gradient_coef, nf
                )
                x[:nf] -= dt * dt * gx
                y[:nf] -= dt * dt * gy
                new.u = u_star - dt * gx
                new.v = v_star - dt * gy
            new.x, new.y, new.p, new.q = x, y, p, q
            new.ppe_iterations, new.ppe_residual = its, res
            self.ppe_totals[0] += 1
            self.ppe_totals[1] += its
            self.ppe_totals[2] = max(self.ppe_totals[2], res)
        if sc.energy:
            g = s.ghosts
            new.T = self.diffuse(
                hood,
                state.T,
                g.sign_T,
                g.offset_T,
                1.0,
                dt,
                sc.diffusion,
                None,
                "diffusion_solve",
            )
        new.t = state.t + dt
        new.step = state.step + 1
        return new

    # ------------------------------------------------------------------ time step size
    def stable_dt(self, state: State) -> float:
        """The largest dt the Courant number and explicit diffusion numbers allow (inf if none)."""
        s = self.system
        sc = self.scheme
        l0 = s.l0
        limits = [math.inf]
        if sc.flow:
            speed = float(np.sqrt(np.max(state.u * state.u + state.v * state.v)))
            if speed > 0.0:
                limits.append(self.options.courant * l0 / speed)
            if sc.buoyancy:
                # From rest a particle must not move more than C l0 in one step: dt^2 a <= C l0.
                buoy = np.abs(state.T) if sc.thermal_buoyancy else np.zeros(1)
                if sc.compositional_buoyancy:
                    buoy = np.abs(state.T - sc.buoyancy_ratio * state.C)
                accel = sc.Pr * sc.Ra * float(np.max(buoy))
                if accel > 0.0:
                    limits.append(math.sqrt(self.options.courant * l0 / accel))
            if sc.viscosity == "explicit":
                limits.append(DIFFUSION_NUMBER * l0 * l0 / sc.Pr)
        if sc.energy and sc.diffusion == "explicit":
            limits.append(DIFFUSION_NUMBER * l0 * l0)
        return min(limits)

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self, state: State, names: tuple[str, ...]) -> dict[str, float]:
        """The named diagnostics of `state` (each computed only if named)."""
        with self.timer.phase("diagnostics"):
            return self._diagnostics(state, names)

    def _diagnostics(self, state: State, names: tuple[str, ...]) -> dict[str, float]:
        s = self.system
        c = s.constants
        nf = s.n_fluid
        area = s.particle_area
        out: dict[str, float] = {}
        speed2 = state.u * state.u + state.v * state.v
        if "kinetic_energy" in names:
            out["kinetic_energy"] = float(0.5 * speed2.sum() * area)
        if "vrms" in names:
            out["vrms"] = float(np.sqrt(speed2.mean()))
        if "max_speed" in names:
            out["max_speed"] = float(np.sqrt(speed2.max()))
        if "heat_content" in names:
            out["heat_content"] = float(state.T.sum() * area)
        for name in names:
            if name.startswith("nusselt_"):
                out[name] = self.wall_nusselt(state, name[len("nusselt_") :])
        if "dt" in names:
            out["dt"] = float(state.dt)
        if "ppe_iterations" in names:
            out["ppe_iterations"] = float(state.ppe_iterations)
        if "ppe_residual" in names:
            out["ppe_residual"] = float(state.ppe_residual)
        wants_density = "density_deviation_max" in names or "density_deviation_rms" in names
        if wants_density or "divergence_rms" in names:
            hood = self.neighbourhood
            if hood is None:
                hood = self.find_neighbours(state)
            dist = ops.pair_distances(state.x, state.y, hood.offsets, hood.indices, nf)
            if wants_density:
                n = ops.number_density(hood.offsets, hood.indices, dist, c.re_gradient, nf)
                dev = (n - c.n0_gradient) / c.n0_gradient
                out["density_deviation_max"] = float(np.max(np.abs(dev)))
                out["density_deviation_rms"] = float(np.sqrt(np.mean(dev * dev)))
            if "divergence_rms" in names:
                ug, vg = self.ghost_velocity(hood, state.u, state.v)
                div = ops.divergence(
                    np.concatenate([state.u, ug]),
                    np.concatenate([state.v, vg]),
                    state.x,
                    state.y,
                    hood.offsets,
                    hood.indices,
                    dist,
                    c.re_gradient,
                    c.gradient_coef,
                    nf,
                )
                out["divergence_rms"] = float(np.sqrt(np.mean(div * div)))
        return out

    def wall_nusselt(self, state: State, wall: str) -> float:
        """Wall-mean heat flux into the fluid, -dT/dn (inward normal n), positive where heat enters.

        A least-squares fit T - T_w = a d + b d^2 over the fluid particles within 2 l0 of
        the wall (d = distance to the wall) gives the wall gradient a; first order or
        better, as particle wall fluxes are (../shared/REFERENCE_VALUES.md section 1).
        """
        s = self.system
        scene = s.scene
        tw = float(scene.wall(wall).temperature)
        nf = s.n_fluid
        x, y = state.x[:nf], state.y[:nf]
        d = {"left": x, "right": scene.Lx - x, "bottom": y, "top": scene.Ly - y}[wall]
        near = d < 2.0 * s.l0
        dn = d[near]
        theta = state.T[near] - tw
        basis = np.stack([dn, dn * dn], axis=1)
        coef, *_ = np.linalg.lstsq(basis, theta, rcond=None)
        return float(-coef[0])
