"""One semi-implicit MPS time step (Koshizuka & Oka 1996, as the seed used it).

Step n -> n+1 with time step dt:
1. one cell-list search at r_e(Laplacian) on r^n; every smaller radius is a
   filter of it. The Laplacian pairs used at the provisional positions r*
   are the pairs found at r^n (a pair that moves inside r_e during the step
   enters next step; its weight there is below 0.1).
2. provisional velocity: viscosity (implicit: (I - dt Pr L) u* = u^n +
   dt Pr Ra (T - B C) e_y, BiCGSTAB per component) and buoyancy; r* = r^n + dt u*.
3. pressure: -L p = gamma (n* - n0)/(n0 dt^2) over fluid and wall particles
   (gamma = ppe_relaxation, 0.2 by default as in MPS-Basic), solved by
   mps.pressure (CG on the singular matrix, projected to zero mean).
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
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.kernels import neighbours as nbr
from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.particles import ParticleSystem
from mps.pressure import PRECONDITIONER_RADIUS, PressureSolver
from mps.scheme import Scheme
from mps.timing import Timer

# Explicit stability numbers: dt <= DIFFUSION_NUMBER l0^2 / diffusivity.
DIFFUSION_NUMBER = 0.125
IMPLICIT_MAXITER = 1000


class ImplicitSolveError(RuntimeError):
    """An implicit viscosity or diffusion solve did not converge."""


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
