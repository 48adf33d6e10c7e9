"""One semi-implicit MPS time step (Koshizuka & Oka 1996, as the seed used it).

Step n -> n+1 with time step dt:
1. one cell-list search at r_e(Laplacian) on r^n; every smaller radius is a
   filter of it. The Laplacian pairs used at the provisional positions r*
   are the pairs found at r^n (a pair that moves inside r_e during the step
   enters next step; its weight there is below 0.1).
2. provisional velocity: viscosity (implicit: (I - dt Pr L) u* = u^n +
   dt Pr Ra (T - B C) e_y, BiCGSTAB per component) and buoyancy; r* = r^n + dt u*.
3. pressure: -L p = source over fluid and wall particles, solved by mps.pressure (CG on
   the singular matrix, projected to zero mean). L is the standard Laplacian at r_e(Laplacian)
   for the density source and the matched one (pair weight w / r^3 at r_e(gradient), see
   MATCHED_POWER) for the velocity sources. Sources (option ppe_source, see
   PPE_RIGHT_HAND_SIDES): the seed's gamma (n* - n0)/(n0 dt^2) (gamma = ppe_relaxation,
   0.2 as in MPS-Basic), HS, HS + ECS, or the mixed source, whose quasi-compressible
   diagonal makes the matrix non-singular (PressureSolver with singular = False: no projection).
4. u^{n+1} = u* - dt grad p (option gradient: the seed's minimum-pressure reference, or the
   corrected / LSMPS gradient of p_j - p_i), r^{n+1} = r* + dt (u^{n+1} - u*).
5. temperature diffusion with L at r^n, implicit or explicit (option laplacian: standard or
   LSMPS, for viscosity as well).
6. option shifting = fickian: particles move by the Lind et al. (2012) shift; T, u and v
   are Taylor-corrected with the corrected gradient at r^{n+1}; C is carried unchanged.
Ghost (wall and dummy) values are mirror reflections of the fluid
(mps.boundaries), interpolated with weights built at r^n and taken at the
same time level as the fluid: implicitly in the implicit solves (the operator
I - dt D (L_ff + L_fg S A) is then not symmetric, so BiCGSTAB with Jacobi),
explicitly in the explicit ones. The pressure matrix is symmetric (CG). The velocity PPE
sources (hs, hs-ecs, mixed) take the ghosts at rest, as they are: the rate of the number
density, and so the pressure correction, sees them so (Stepper._velocities_walls_at_rest).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from mps.arrangements import lattice_neighbourhood
from mps.kernels import consistent as cons
from mps.kernels import neighbours as nbr
from mps.kernels import operators as ops
from mps.kernels import shifting as shf
from mps.options import MPSOptions
from mps.particles import DIMENSION, ParticleSystem
from mps.pressure import (
    PRECONDITIONER_RADIUS,
    PressureSolver,
)
from mps.scheme import Scheme
from mps.timing import Timer

# Explicit stability numbers: dt <= DIFFUSION_NUMBER l0^2 / diffusivity.
DIFFUSION_NUMBER = 0.125
IMPLICIT_MAXITER = 1000
# The implicit solves' absolute floor, as a fraction of tolerance x the field's scale (diffuse).
IMPLICIT_FLOOR = 1e-3
# The velocity PPE sources' matrix: pair weight w(r) / r^MATCHED_POWER at r_e(gradient), the
# growth of the applied coupling (1/n0) Dn/Dt(grad p) of a close pair (w r_e / r^3 ~ r^-4),
# scaled so that long waves see -Laplacian. With the standard 4.0 l0 matrix (weight ~ r^-1)
# pairs closing up in a converging flow drove the largest eigenvalue of the projection
# K A^+ from 1.42 to 2.15, 3.08, 3.75 (steps 10, 20, 24 of hs on hot_blob N = 2500, min
# pair distance 0.78, 0.66, 0.61 l0): beyond 2 the correction over-shoots and the run blew
# up; with this matrix on the same states 1.40, 1.54, 1.59, 1.60 (2026-12-14).
MATCHED_POWER = 3
VELOCITY_SOURCES = ("hs", "hs-ecs", "mixed")
# Fickian shifting: no particle moves more than this fraction of l0 in one shift
# (a guard for the first steps of a disordered start; Lind et al. 2012 need none).
SHIFT_MAX_FRACTION = 0.2
# Start each implicit solve from phi^n + (dt / dt_prev) x the last step's increment of that
# field (u* - u^n, T^{n+1} - T^n) instead of the right-hand side. Measured on hot_blob
# (2026-12-14): viscosity 3.54 -> 3.00 BiCGSTAB iterations per solve, diffusion 2 -> 1 at
# N = 2500 (steps 3-40); viscosity 7.0 -> 6.3 at N = 40,000 (steps 3-10). Saved in a
# checkpoint (carried_state), so a resumed run continues the same way.
IMPLICIT_EXTRAPOLATE = True


def _solution_scale(
    phi: np.ndarray,
    ghost_offset: np.ndarray,
    source: np.ndarray | None,
    dt: float,
    scale: float,
    n: int,
) -> float:
    """sqrt(n) x the largest of |phi|, |ghost_offset|, dt |source| and `scale` (the 2-norm
    of an n-vector of that size), at least 1e-300: the implicit solves' absolute floor."""
    size = max(scale, float(np.max(np.abs(phi), initial=0.0)))
    size = max(size, float(np.max(np.abs(ghost_offset), initial=0.0)))
    if source is not None:
        size = max(size, dt * float(np.max(np.abs(source), initial=0.0)))
    return max(size * math.sqrt(n), 1e-300)


def matched_coefficient(system: ParticleSystem) -> float:
    """2d / sum_j w(r_j) r_j^2 / r_j^MATCHED_POWER over an interior lattice particle's
    neighbours within r_e(gradient): the matched PPE matrix is then -Laplacian on long waves
    (sum_j c_j (p_j - p_i) -> (sum_j c_j r_j^2 / (2d)) lap p on an isotropic lattice)."""
    a = system.arrangement
    re = system.constants.re_gradient
    offsets = lattice_neighbourhood(a.lattice, a.dx, a.dy, re)
    r = np.hypot(offsets[:, 0], offsets[:, 1])
    r = r[(r > 0.0) & (r < re)]
    return 2.0 * DIMENSION / float(np.sum((re / r - 1.0) * r**2 / r**MATCHED_POWER))


def jacobi_bicgstab(
    product: Callable[[np.ndarray], np.ndarray],
    alpha: float,
    b: np.ndarray,
    x0: np.ndarray,
    inv_diag: np.ndarray,
    rtol: float,
    atol: float,
    maxiter: int,
) -> tuple[np.ndarray, int, int]:
    """Jacobi-preconditioned BiCGSTAB on M x = x - alpha product(x): (x, iterations, info).

    The iteration, stopping tests and return codes of scipy.sparse.linalg.bicgstab (scipy
    1.17: 0, -10 rho breakdown, -11 omega breakdown, maxiter), with its vector work in five
    fused passes per iteration (mps.kernels.operators bicgstab_*) instead of about twenty;
    dots are summed in order (scipy's BLAS dots differ at rounding level). iterations
    counts full iterations, as scipy's callback does.
    """
    bnorm = float(np.linalg.norm(b))
    if bnorm == 0.0:
        return b.copy(), 0, 0
    stop = max(float(atol), rtol * bnorm)
    x = np.array(x0, dtype=np.float64, copy=True)
    r = b - (x - alpha * product(x)) if x.any() else b.copy()
    rtilde = r.copy()
    p, v, phat, shat, t = (np.empty_like(r) for _ in range(5))
    rr = float(r @ r)
    rho = rr
    rhotol = np.finfo(np.float64).eps ** 2
    rho_prev = omega = step = 0.0
    for iteration in range(maxiter):
        if math.sqrt(rr) < stop:
            return x, iteration, 0
        if abs(rho) < rhotol:
            return x, iteration, -10
        beta = 0.0
        if iteration > 0:
            if abs(omega) < rhotol:
                return x, iteration, -11
            beta = (rho / rho_prev) * (step / omega)
        ops.bicgstab_direction(p, r, v, beta, omega, inv_diag, phat, iteration == 0)
        rv, _ = ops.bicgstab_operator(phat, product(phat), alpha, rtilde, v)
        if rv == 0.0:
            return x, iteration, -11
        step = rho / rv
        ss = ops.bicgstab_half_step(r, v, step, inv_diag, shat)
        if math.sqrt(ss) < stop:
            x += step * phat
            return x, iteration, 0
        ts, tt = ops.bicgstab_operator(shat, product(shat), alpha, r, t)
        omega = ts / tt
        rho_prev = rho
        rr, rho = ops.bicgstab_update(x, phat, shat, step, omega, r, t, rtilde)
    return x, maxiter, maxiter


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
    laplacian: sp.csr_matrix | None = None  # fluid rows x all particles at r^n ([L_ff | L_fg])
    laplacian_diagonal: np.ndarray | None = None
    lsmps_laplacian: np.ndarray | None = None  # per-pair LSMPS Laplacian coefficients at r^n


class Stepper:
    def __init__(self, system: ParticleSystem, scheme: Scheme, options: MPSOptions) -> None:
        self.system = system
        self.scheme = scheme
        self.options = options
        self.timer = Timer()
        c = system.constants
        # The PPE matrix: -coef sum w(r)/r^power (p_j - p_i) within radius (see MATCHED_POWER).
        self.matrix_radius, self.matrix_coef, self.matrix_power = (
            c.re_laplacian,
            c.laplacian_coef,
            0,
        )
        if options.ppe_source in VELOCITY_SOURCES:
            self.matrix_radius = c.re_gradient
            self.matrix_coef = matched_coefficient(system)
            self.matrix_power = MATCHED_POWER
        # |a_ij| of a pair at PRECONDITIONER_RADIUS l0: the AMG keeps the stronger couplings.
        r_weak = PRECONDITIONER_RADIUS * system.l0
        weak = (
            abs(self.matrix_coef) * (self.matrix_radius / r_weak - 1.0) / r_weak**self.matrix_power
        )
        # The quasi-compressible diagonal of the mixed source, alpha/l0^2 in q = dt^2 p units:
        # alpha = (l0/(c dt))^2 for an artificial sound speed c (Tanaka & Masunaga 2010 write
        # the term as (alpha rho / dt^2) p with a dimensional alpha).
        self.pressure_shift = 0.0
        if options.ppe_source == "mixed" and options.ppe_compressibility > 0.0:
            self.pressure_shift = options.ppe_compressibility / system.l0**2
        self.pressure = PressureSolver(
            options.linear_solver,
            options.tolerance,
            self.timer,
            max(weak, 0.0),
            singular=self.pressure_shift == 0.0,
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
        # field -> (step, dt, phi^{n+1} - phi^n of the implicit solve): see _implicit_guess
        self._increments: dict[str, tuple[int, float, np.ndarray]] = {}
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
        if self.options.laplacian == "lsmps":
            self._lsmps_laplacian(hood, state.x, state.y)
        if not self.scheme.flow:
            self._static = hood
        return hood

    def _lsmps_laplacian(self, hood: Neighbourhood, state_x, state_y) -> np.ndarray:
        """Per-pair LSMPS Laplacian coefficients over fluid rows at r^n (radius r_e(Laplacian):
        the quadratic fit needs the larger neighbourhood; computed once per neighbourhood)."""
        if hood.lsmps_laplacian is None:
            s = self.system
            with self.timer.phase("assembly"):
                _, _, hood.lsmps_laplacian = cons.lsmps_coefficients(
                    state_x,
                    state_y,
                    hood.offsets,
                    hood.indices,
                    hood.distances,
                    s.constants.re_laplacian,
                    s.l0,
                    s.n_fluid,
                )
        return hood.lsmps_laplacian

    def _fluid_laplacian(self, hood: Neighbourhood) -> tuple[sp.csr_matrix, np.ndarray]:
        """The Laplacian at r^n over fluid rows and every particle's column, [L_ff | L_fg]
        (ghost column j is particle j), and the position of each row's diagonal in its data."""
        if hood.laplacian is None:
            s = self.system
            c = s.constants
            with self.timer.phase("assembly"):
                if self.options.laplacian == "lsmps":
                    l_ptr, l_cols, l_data, diag = ops.pair_matrix(
                        hood.lsmps_laplacian, hood.offsets, hood.indices, s.n_fluid, s.n_total
                    )
                    g_ptr, g_cols, g_data = ops.pair_ghost_block(
                        hood.lsmps_laplacian, hood.offsets, hood.indices, s.n_fluid, s.n_fluid
                    )
                    indptr, cols, data = ops.join_ghost_columns(
                        l_ptr, l_cols, l_data, g_ptr, g_cols, g_data, s.n_fluid
                    )
                    diag = diag - l_ptr[:-1] + indptr[:-1]  # where each row starts now
                else:
                    indptr, cols, data, diag = ops.laplacian_rows(
                        hood.offsets,
                        hood.indices,
                        hood.distances,
                        c.re_laplacian,
                        c.laplacian_coef,
                        s.n_fluid,
                    )
                hood.laplacian = sp.csr_matrix((data, cols, indptr), shape=(s.n_fluid, s.n_total))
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
        scale: float = 0.0,
        guess: np.ndarray | None = None,
    ) -> np.ndarray:
        """phi + dt (diffusivity lap phi + source), implicit or explicit.

        Ghost values are ghost_sign * (mirror @ phi) + ghost_offset, of the same time
        level as the fluid values they reflect. `scale`: the size of the field phi is a part
        of (the speed, for a velocity component), for the implicit solve's absolute floor.
        `guess`: the implicit solve's start (default: the right-hand side).
        """
        s = self.system
        c = s.constants
        if method == "explicit":
            phi_all = np.concatenate([phi, ghost_sign * (hood.mirror @ phi) + ghost_offset])
            with self.timer.phase(phase):
                if self.options.laplacian == "lsmps":
                    lap = cons.pair_operator(
                        phi_all, hood.lsmps_laplacian, hood.offsets, hood.indices, s.n_fluid
                    )
                else:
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
        alpha = dt * diffusivity
        with self.timer.phase(phase):
            nf = L.shape[0]
            # Ghost values are sign * (mirror @ phi) + offset, taken implicitly: the matrix
            # gains alpha * L_fg diag(sign) mirror; the offsets go to the right-hand side.
            rhs = phi.copy()
            if np.any(ghost_offset):
                offsets = np.zeros(L.shape[1])
                offsets[nf:] = ghost_offset
                rhs += alpha * (L @ offsets)
            if source is not None:
                rhs += dt * source
            # M x = x - alpha [L_ff | L_fg] [x; sign * (mirror @ x)], applied without
            # assembling the product: assembling L + G diag(sign) mirror in Numba each step
            # cost 0.39 s of CPU over the hot_blob N = 2500 run and saved 0.1 s in the solves
            # (2026-12-14). One product with the joined matrix instead of L x + G g saves
            # G's pass over the fluid rows and a sum. (Scaling the matrix to I - alpha L
            # once per solve cost 2.4-3.0 ms at N = 40,000, about what it saved: 0.1 ms per
            # product over the step's 25-30 products, 2026-12-14.)
            mirror = hood.mirror
            joined = np.empty(L.shape[1])

            def product(x, L=L, sign=ghost_sign, joined=joined):
                joined[:nf] = x
                np.multiply(sign, mirror @ x, out=joined[nf:])
                return L @ joined

            # Jacobi on I - alpha L. (An AMG V-cycle of I - alpha L as the preconditioner
            # stalled BiCGSTAB: 231 and 1000+ iterations at N = 40,000, 2026-12-14.)
            inv_diag = 1.0 / (1.0 - alpha * L.data[diag])
            out, iterations, info = jacobi_bicgstab(
                product,
                alpha,
                rhs,
                # The right-hand side (old value plus the sources) is closer to the answer than
                # the old value: viscosity at N = 40,000 took 7 iterations from it, 8 from u^n
                # (4 and 3 at N = 2500; 2026-12-14). The step passes a better one (see
                # IMPLICIT_EXTRAPOLATE).
                rhs if guess is None else guess,
                inv_diag,
                self.options.tolerance,
                # An absolute floor at the solution's scale: a component that is only
                # round-off (|rhs| ~ 1e-13 beside a speed of 100) cannot reach rtol relative
                # to itself, and BiCGSTAB broke down there (info -10: scipy's breakdown tests
                # are absolute, eps^2, 2026-12-14). IMPLICIT_FLOOR keeps the floor below
                # rtol |rhs| unless the component is under 1e-3 of the field's scale, so
                # ordinary solves stop where they did.
                IMPLICIT_FLOOR
                * self.options.tolerance
                * _solution_scale(phi, ghost_offset, source, dt, scale, nf),
                IMPLICIT_MAXITER,
            )
            self.implicit_iterations[phase] = iterations
            if info != 0:
                raise ImplicitSolveError(
                    f"{phase}: BiCGSTAB did not reach the relative residual "
                    f"{self.options.tolerance} in {iterations} iterations (info {info})"
                )
        return out

    def carried_state(self) -> tuple[dict[str, np.ndarray], dict[str, float | int]]:
        """What the next step depends on besides the State: the pressure solver's history
        and AMG hierarchy, the implicit solves' last increments (their extrapolated
        start) and the run's PPE totals. A checkpoint saves it so that a resumed run
        continues bit for bit (and a checkpoint changes nothing)."""
        arrays, pressure_attrs = self.pressure.carried_state()
        arrays = {f"pressure_{k}": v for k, v in arrays.items()}
        attrs: dict[str, float | int] = {f"pressure_{k}": v for k, v in pressure_attrs.items()}
        attrs["increments"] = ",".join(self._increments)
        for name, (step, dt, increment) in self._increments.items():
            arrays[f"increment_{name}"] = increment
            attrs[f"increment_{name}_step"] = step
            attrs[f"increment_{name}_dt"] = dt
        attrs["ppe_solves"], attrs["ppe_iterations"], attrs["ppe_residual_max"] = self.ppe_totals
        return arrays, attrs

    def restore_carried_state(self, arrays, attrs) -> None:
        """Continue from `carried_state()`."""
        prefix = "pressure_"
        self.pressure.restore_carried_state(
            {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)},
            {k[len(prefix) :]: v for k, v in attrs.items() if k.startswith(prefix)},
        )
        names = [n for n in str(attrs["increments"]).split(",") if n]
        self._increments = {
            n: (
                int(attrs[f"increment_{n}_step"]),
                float(attrs[f"increment_{n}_dt"]),
                np.asarray(arrays[f"increment_{n}"], dtype=np.float64),
            )
            for n in names
        }
        self.ppe_totals = [
            int(attrs["ppe_solves"]),
            int(attrs["ppe_iterations"]),
            float(attrs["ppe_residual_max"]),
        ]

    def _implicit_guess(self, name: str, state: State, phi: np.ndarray, dt: float):
        """Start of the implicit solve of field `name`: phi^n + (dt/dt_prev) (the last step's
        increment of the solve), when the last step was state.step - 1; else None (the
        right-hand side). See IMPLICIT_EXTRAPOLATE."""
        last = self._increments.get(name)
        if not IMPLICIT_EXTRAPOLATE or last is None:
            return None
        step, dt_prev, increment = last
        if step != state.step - 1 or increment.shape != phi.shape:
            return None
        return phi + (dt / dt_prev) * increment

    def _remember_increment(self, name: str, state: State, old: np.ndarray, new, dt: float):
        self._increments[name] = (state.step, dt, new - old)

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
            # Each component's solve floor is at the speed: a component that is round-off
            # (u ~ 1e-13 when the flow is vertical) must not be solved to rtol of itself.
            speed = float(np.sqrt(np.max(state.u * state.u + state.v * state.v, initial=0.0)))
            if force is not None:
                speed = max(speed, dt * float(np.max(np.abs(force))))
            u_star = self.diffuse(
                hood,
                state.u,
                g.sign_u,
                zero,
                sc.Pr,
                dt,
                sc.viscosity,
                None,
                "viscosity_solve",
                scale=speed,
                guess=self._implicit_guess("u", state, state.u, dt),
            )
            v_star = self.diffuse(
                hood,
                state.v,
                g.sign_v,
                zero,
                sc.Pr,
                dt,
                sc.viscosity,
                force,
                "viscosity_solve",
                scale=speed,
                guess=self._implicit_guess("v", state, state.v, dt),
            )
            self._remember_increment("u", state, state.u, u_star, dt)
            self._remember_increment("v", state, state.v, v_star, dt)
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
                    self.matrix_radius,
                    c.re_gradient,
                    -self.matrix_coef,
                    nppe,
                    self.matrix_power,
                )
                A = sp.csr_matrix((data, cols, indptr), shape=(nppe, nppe))
                self.last_pressure_matrix = A
                source = PPE_RIGHT_HAND_SIDES[self.options.ppe_source]
                b = source(self, state, hood, x, y, dist, n_star, u_star, v_star, dt)
                if self.pressure_shift > 0.0:
                    # In place on the diagonal, which pressure_system writes first in each row:
                    # A + s I from scipy re-sorts the columns, and the solver's
                    # drop_weak_couplings (diagonal first) then built the AMG on a wrong
                    # matrix (mixed with the matched matrix: 111 CG iterations per solve,
                    # some at maxiter, hot_blob N = 2500, 2026-12-14).
                    shifted = data.copy()
                    shifted[indptr[:-1]] += self.pressure_shift
                    A = sp.csr_matrix((shifted, cols, indptr), shape=(nppe, nppe))
            q, its, res = self.pressure.solve(A, b, state.q)
            p = np.empty(s.n_total)
            p[:nppe] = q / (dt * dt)
            p[nppe:] = p[s.ghosts.dummy_owner]
            with self.timer.phase("correction"):
                gx, gy = self.pressure_gradient(p, x, y, hood, dist)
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
                guess=self._implicit_guess("T", state, state.T, dt),
            )
            self._remember_increment("T", state, state.T, new.T, dt)
        if sc.flow and self.options.shifting == "fickian":
            with self.timer.phase("shifting"):
                self.shift(new, hood, dt)
        new.t = state.t + dt
        new.step = state.step + 1
        return new

    # ------------------------------------------------------------------ pressure
    def pressure_gradient(
        self, p: np.ndarray, x: np.ndarray, y: np.ndarray, hood: Neighbourhood, dist: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """grad p over fluid rows at (x, y) (the provisional positions), option `gradient`."""
        s = self.system
        c = s.constants
        nf = s.n_fluid
        method = self.options.gradient
        if method == "min-reference":
            return ops.gradient_min_reference(
                p, x, y, hood.offsets, hood.indices, dist, c.re_gradient, c.gradient_coef, nf
            )
        # The consistent gradients act on p_j - p_i, without the seed's p-hat: p-hat makes
        # the force repulsive but is an artificial stabilisation term, and with corrected
        # operators that stabilisation error dominates the total (Duan et al. 2019).
        if method == "corrected":
            cx, cy = cons.corrected_gradient_coefficients(
                x, y, hood.offsets, hood.indices, dist, c.re_gradient, c.n0_gradient, nf
            )
        else:
            cx, cy, _ = cons.lsmps_coefficients(
                x, y, hood.offsets, hood.indices, dist, c.re_gradient, s.l0, nf
            )
        return (
            cons.pair_operator(p, cx, hood.offsets, hood.indices, nf),
            cons.pair_operator(p, cy, hood.offsets, hood.indices, nf),
        )

    def _velocities_everywhere(self, hood: Neighbourhood, u: np.ndarray, v: np.ndarray):
        ug, vg = self.ghost_velocity(hood, u, v)
        return np.concatenate([u, ug]), np.concatenate([v, vg])

    def _velocities_walls_at_rest(self, u: np.ndarray, v: np.ndarray):
        """Fluid velocities, zero on every wall and dummy particle (for the PPE sources).

        The ghosts never move (every wall is at rest), so the number density changes at the
        rate with ghost velocity zero, and that is the rate the pressure correction changes:
        the velocity sources must see the same ghosts as the projection. With the mirror
        (no-slip) ghost velocities of the viscous step, the HS projection K A^+ (K = the
        applied (1/n0) Dn/Dt of the correction, A the PPE matrix) had eigenvalues up to 2.36
        on the wall rows of hot_blob N = 400 (over-correction > 2: the step-to-step pressure
        oscillation grows), 1.85 for the divergence of "mixed"; with the ghosts at rest both
        fall to the bulk values, 1.42 and 1.06 (lattice, 2026-12-14).
        """
        rest = np.zeros(self.system.n_ghost)
        return np.concatenate([u, rest]), np.concatenate([v, rest])

    def _rhs_density(self, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
        """gamma (n* - n0)/n0 (the seed's source; independent of dt, so a short step gets the
        same q = dt^2 p and the correction grad q / dt grows as 1/dt)."""
        n0 = self.system.constants.n0_gradient
        return self.options.ppe_relaxation * (n_star - n0) / n0

    def _hs_rate(self, hood, x, y, dist, u, v) -> np.ndarray:
        """Dn/Dt over the pressure rows at positions (x, y), velocities u, v over the fluid
        (ghosts at rest, as they are)."""
        s = self.system
        u_all, v_all = self._velocities_walls_at_rest(u, v)
        return ops.number_density_rate(
            u_all, v_all, x, y, hood.offsets, hood.indices, dist, s.constants.re_gradient, s.n_ppe
        )

    def _rhs_hs(self, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
        """(dt/n0) Dn/Dt with u* at r* (Khayyer & Gotoh 2009): -L q = b with q = dt^2 p is
        L p = -(1/(n0 dt)) Dn/Dt. r* is where the matrix and the correction gradient are."""
        n0 = self.system.constants.n0_gradient
        return (dt / n0) * self._hs_rate(hood, x, y, dist, u_star, v_star)

    def _rhs_hs_ecs(self, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
        """HS plus the error-compensating source of Khayyer & Gotoh (2011), dynamic coefficients:
        (dt/n0) [Dn*/Dt + |e| (Dn/Dt)^k + |(dt/n0) (Dn/Dt)^k| (n0/dt) e], e = (n^k - n0)/n0,
        with n^k and (Dn/Dt)^k (from u^n) at r^n."""
        s = self.system
        n0 = s.constants.n0_gradient
        b = self._rhs_hs(state, hood, x, y, dist, n_star, u_star, v_star, dt)
        n_k = ops.number_density(
            hood.offsets, hood.indices, hood.distances, s.constants.re_gradient, s.n_ppe
        )
        error = (n_k - n0) / n0
        rate_k = self._hs_rate(hood, state.x, state.y, hood.distances, state.u, state.v)
        return b + (dt / n0) * np.abs(error) * rate_k + np.abs(dt * rate_k / n0) * error

    def _rhs_mixed(self, state, hood, x, y, dist, n_star, u_star, v_star, dt) -> np.ndarray:
        """-(1 - gamma) dt div u* + gamma (n^k - n0)/n0 (Tanaka & Masunaga 2010, times dt^2),
        div u* at r* with the standard MPS divergence (ghosts at rest), n^k at r^n; the
        quasi-compressible diagonal is added to the matrix in step()."""
        s = self.system
        c = s.constants
        weight = self.options.ppe_mixed_weight
        u_all, v_all = self._velocities_walls_at_rest(u_star, v_star)
        div = ops.divergence(
            u_all,
            v_all,
            x,
            y,
            hood.offsets,
            hood.indices,
            dist,
            c.re_gradient,
            c.gradient_coef,
            s.n_ppe,
        )
        n_k = ops.number_density(hood.offsets, hood.indices, hood.distances, c.re_gradient, s.n_ppe)
        return -(1.0 - weight) * dt * div + weight * (n_k - c.n0_gradient) / c.n0_gradient

    # ------------------------------------------------------------------ shifting
    def shift(self, new: State, hood: Neighbourhood, dt: float) -> None:
        """Fickian shift of the fluid particles of `new` (Lind et al. 2012), in place.

        Each moved particle's T, u and v are Taylor-corrected, phi += dr . grad phi, with the
        corrected gradient at the unshifted r^{n+1} (without the correction the shift acts as
        numerical diffusion); ghost values come from the step's mirror interpolation.
        C is a particle label and moves unchanged.
        """
        s = self.system
        c = s.constants
        nf = s.n_fluid
        dist = ops.pair_distances(new.x, new.y, hood.offsets, hood.indices, nf)
        speed = np.sqrt(new.u * new.u + new.v * new.v)
        dx, dy = shf.fickian_shift(
            new.x,
            new.y,
            speed,
            hood.offsets,
            hood.indices,
            dist,
            s.l0,
            self.options.shifting_coefficient,
            dt,
            nf,
            SHIFT_MAX_FRACTION,
        )
        cx, cy = cons.corrected_gradient_coefficients(
            new.x, new.y, hood.offsets, hood.indices, dist, c.re_gradient, c.n0_gradient, nf
        )

        def taylor(field_all: np.ndarray) -> np.ndarray:
            gx = cons.pair_operator(field_all, cx, hood.offsets, hood.indices, nf)
            gy = cons.pair_operator(field_all, cy, hood.offsets, hood.indices, nf)
            return dx * gx + dy * gy

        u_all, v_all = self._velocities_everywhere(hood, new.u, new.v)
        if self.scheme.energy:
            new.T = new.T + taylor(np.concatenate([new.T, self.ghost_temperature(hood, new.T)]))
        new.u = new.u + taylor(u_all)
        new.v = new.v + taylor(v_all)
        new.x = new.x.copy()
        new.y = new.y.copy()
        new.x[:nf] += dx
        new.y[:nf] += dy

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


# ppe_source name -> the Stepper method building b of -L q = b (q = dt^2 p over the
# pressure rows). Add a source here and in mps.options.PPE_SOURCES.
PPE_RIGHT_HAND_SIDES = {
    "density": Stepper._rhs_density,
    "hs": Stepper._rhs_hs,
    "hs-ecs": Stepper._rhs_hs_ecs,
    "mixed": Stepper._rhs_mixed,
}
