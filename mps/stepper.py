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
   mps.ppe_sources.MATCHED_POWER) for the velocity sources. Sources (option ppe_source, see
   mps.ppe_sources): the seed's gamma (n* - n0)/(n0 dt^2) (gamma = ppe_relaxation,
   0.2 as in MPS-Basic), HS, HS + ECS, or the mixed source, whose quasi-compressible
   diagonal makes the matrix non-singular (PressureSolver with singular = False: no projection).
4. u^{n+1} = u* - dt grad p (option gradient: the seed's minimum-pressure reference, or the
   corrected / LSMPS gradient of p_j - p_i), r^{n+1} = r* + dt (u^{n+1} - u*).
   With option pressure_increment = beta > 0 the provisional step of 2. also takes
   -beta grad p^n (at r^n), the pressure solved in 3. is the increment, and p^{n+1} =
   beta p^n + increment (beta = 1: the incremental splitting of Goda 1979).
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
density, and so the pressure correction, sees them so (mps.ppe_sources.velocities_walls_at_rest).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.sparse as sp

from mps import diagnostics as diag
from mps import diffusion, shifting
from mps.buoyancy import horizontal_anomaly, wall_reference_temperature
from mps.diffusion import (  # noqa: F401 (ImplicitSolveError, jacobi_bicgstab: used from here)
    IMPLICIT_EXTRAPOLATE,
    ImplicitSolveError,
    jacobi_bicgstab,
)
from mps.kernels import consistent as cons
from mps.kernels import neighbours as nbr
from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.particles import ParticleSystem
from mps.ppe_sources import (  # noqa: F401 (MATCHED_POWER: named from here in docs and tests)
    MATCHED_POWER,
    PPE_RIGHT_HAND_SIDES,
    VELOCITY_SOURCES,
    hs_rate,
    matched_coefficient,
)
from mps.pressure import (
    PRECONDITIONER_RADIUS,
    PressureSolver,
)
from mps.scheme import Scheme
from mps.timing import Timer
from mps.viscous_amg import ViscousPreconditioner

# Explicit stability numbers: dt <= DIFFUSION_NUMBER l0^2 / diffusivity.
DIFFUSION_NUMBER = 0.125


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
    # Per Laplacian (mps.options.LAPLACIANS): fluid rows x all particles at r^n ([L_ff | L_fg])
    # and the position of each row's diagonal in its data.
    laplacians: dict[str, tuple[sp.csr_matrix, np.ndarray]] = field(default_factory=dict)
    # Per pair Laplacian (every one of mps.options.LAPLACIANS but "standard"): per-pair
    # coefficients over fluid rows at r^n.
    pair_laplacians: dict[str, np.ndarray] = field(default_factory=dict)


class Stepper:
    def __init__(self, system: ParticleSystem, scheme: Scheme, options: MPSOptions) -> None:
        self.system = system
        self.scheme = scheme
        self.options = options
        self.timer = Timer()
        self.wall_reference = wall_reference_temperature(system.scene)
        c = system.constants
        # The PPE matrix: -coef sum w(r)/r^power (p_j - p_i) within radius (see MATCHED_POWER).
        self.matrix_radius, self.matrix_coef, self.matrix_power = (
            c.re_laplacian,
            c.laplacian_coef,
            0,
        )
        if scheme.ppe_source in VELOCITY_SOURCES:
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
        if scheme.ppe_source == "mixed" and options.ppe_compressibility > 0.0:
            self.pressure_shift = options.ppe_compressibility / system.l0**2
        self.pressure = PressureSolver(
            options.linear_solver,
            options.solve_tolerance("ppe"),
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
        # The viscous solves' reused AMG, one per velocity component (mps.viscous_amg).
        self.viscous_preconditioners: dict[str, ViscousPreconditioner] = {}
        if options.viscosity_preconditioner == "amg" and scheme.viscosity != "explicit":
            self.viscous_preconditioners = {c: ViscousPreconditioner() for c in "uv"}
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
        for kind in {self.scheme.laplacian, self.scheme.heat_laplacian} - {"standard"}:
            self._pair_laplacian(hood, kind, state.x, state.y)
        if not self.scheme.flow:
            self._static = hood
        return hood

    def _pair_laplacian(self, hood: Neighbourhood, kind: str, state_x, state_y) -> np.ndarray:
        """Per-pair coefficients of Laplacian `kind` over fluid rows at r^n, radius
        r_e(Laplacian), computed once per neighbourhood: "lsmps" (the quadratic fit needs the
        larger neighbourhood), "corrected" (the standard one made exact for linear fields,
        mps.kernels.consistent.linear_corrected_laplacian, also with each row's own second
        moment: "corrected-normalised") or "normalised" (the standard one with each pair's own
        second moment, locally_normalised_laplacian)."""
        if kind not in hood.pair_laplacians:
            s = self.system
            c = s.constants
            args = (state_x, state_y, hood.offsets, hood.indices, hood.distances, c.re_laplacian)
            with self.timer.phase("assembly"):
                if kind == "lsmps":
                    coef = cons.lsmps_coefficients(*args, s.l0, s.n_fluid)[2]
                elif kind == "normalised":
                    coef = cons.locally_normalised_laplacian(*args, c.laplacian_coef, s.n_fluid)
                else:
                    coef = cons.linear_corrected_laplacian(
                        *args, c.laplacian_coef, s.n_fluid, kind == "corrected-normalised"
                    )
                hood.pair_laplacians[kind] = coef
        return hood.pair_laplacians[kind]

    def _fluid_laplacian(self, hood: Neighbourhood, kind: str) -> tuple[sp.csr_matrix, np.ndarray]:
        """The Laplacian `kind` (one of mps.options.LAPLACIANS) at r^n over fluid rows and every
        particle's column, [L_ff | L_fg] (ghost column j is particle j), and the position of
        each row's diagonal in its data; built once per neighbourhood and kind."""
        if kind not in hood.laplacians:
            s = self.system
            c = s.constants
            with self.timer.phase("assembly"):
                if kind != "standard":
                    pairs = hood.pair_laplacians[kind]
                    l_ptr, l_cols, l_data, diag = ops.pair_matrix(
                        pairs, hood.offsets, hood.indices, s.n_fluid, s.n_total
                    )
                    g_ptr, g_cols, g_data = ops.pair_ghost_block(
                        pairs, hood.offsets, hood.indices, s.n_fluid, s.n_fluid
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
                matrix = sp.csr_matrix((data, cols, indptr), shape=(s.n_fluid, s.n_total))
                hood.laplacians[kind] = (matrix, diag)
        return hood.laplacians[kind]

    # ------------------------------------------------------------------ ghost values
    def ghost_velocity(self, hood: Neighbourhood, u: np.ndarray, v: np.ndarray):
        g = self.system.ghosts
        return g.sign_u * (hood.mirror @ u), g.sign_v * (hood.mirror @ v)

    def ghost_temperature(self, hood: Neighbourhood, T: np.ndarray) -> np.ndarray:
        g = self.system.ghosts
        return g.sign_T * (hood.mirror @ T) + g.offset_T

    # ------------------------------------------------------------------ diffusion
    # The diffusion step (mps.diffusion.diffuse) as a method: the stepper is its first
    # argument, so that it reads the stepper's options, timer and Laplacian from there.
    diffuse = diffusion.diffuse

    def carried_state(self) -> tuple[dict[str, np.ndarray], dict[str, float | int]]:
        """What the next step depends on besides the State: the pressure solver's history
        and AMG hierarchy, the implicit solves' last increments (their extrapolated
        start), the viscous solves' AMG (if any) and the run's PPE totals. A checkpoint
        saves it so that a resumed run continues bit for bit (and a checkpoint changes
        nothing)."""
        arrays, pressure_attrs = self.pressure.carried_state()
        arrays = {f"pressure_{k}": v for k, v in arrays.items()}
        attrs: dict[str, float | int] = {f"pressure_{k}": v for k, v in pressure_attrs.items()}
        attrs["increments"] = ",".join(self._increments)
        for name, (step, dt, increment) in self._increments.items():
            arrays[f"increment_{name}"] = increment
            attrs[f"increment_{name}_step"] = step
            attrs[f"increment_{name}_dt"] = dt
        attrs["ppe_solves"], attrs["ppe_iterations"], attrs["ppe_residual_max"] = self.ppe_totals
        for name, preconditioner in self.viscous_preconditioners.items():
            v_arrays, v_attrs = preconditioner.carried_state()
            arrays.update({f"viscous_{name}_{k}": v for k, v in v_arrays.items()})
            attrs.update({f"viscous_{name}_{k}": v for k, v in v_attrs.items()})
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
        for name, preconditioner in self.viscous_preconditioners.items():
            prefix = f"viscous_{name}_"
            preconditioner.restore_carried_state(
                {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)},
                {k[len(prefix) :]: v for k, v in attrs.items() if k.startswith(prefix)},
            )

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
                if sc.thermal_buoyancy and self.options.buoyancy == "wall-reference":
                    buoy = buoy - self.wall_reference
                if sc.compositional_buoyancy:
                    buoy = buoy - sc.buoyancy_ratio * state.C
                force = sc.Pr * sc.Ra * buoy
            # The solves' floor is set by the full buoyancy even when only its anomaly
            # drives: at hydrostatic rest the anomaly is round-off, not a velocity scale.
            full_force = force
            if force is not None and self.options.buoyancy == "horizontal-anomaly":
                slabs = max(1, round(s.scene.Ly / s.l0))  # one slab per particle row
                force = horizontal_anomaly(force, state.y[:nf], s.scene.Ly, slabs)
            beta = self.options.pressure_increment
            force_u = None
            if beta > 0.0:
                # The provisional step feels beta grad p^n (at r^n), so that a no-slip wall
                # sees the pressure in the viscous solve; the projection below adds only the
                # increment, whose tangential part is the wall slip the step leaves.
                px, py = self.pressure_gradient(state.p, state.x, state.y, hood, hood.distances)
                force_u = -beta * px
                force = -beta * py if force is None else force - beta * py
            g = s.ghosts
            zero = np.zeros(s.n_ghost)
            # Each component's solve floor is at the speed: a component that is round-off
            # (u ~ 1e-13 when the flow is vertical) must not be solved to rtol of itself.
            speed = float(np.sqrt(np.max(state.u * state.u + state.v * state.v, initial=0.0)))
            if full_force is not None:
                speed = max(speed, dt * float(np.max(np.abs(full_force))))
            u_star = self.diffuse(
                hood,
                state.u,
                g.sign_u,
                zero,
                sc.Pr,
                dt,
                sc.viscosity,
                force_u,
                "viscosity_solve",
                sc.laplacian,
                tolerance=self.options.solve_tolerance("viscosity"),
                scale=speed,
                guess=self._implicit_guess("u", state, state.u, dt),
                preconditioner=self.viscous_preconditioners.get("u"),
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
                sc.laplacian,
                tolerance=self.options.solve_tolerance("viscosity"),
                scale=speed,
                guess=self._implicit_guess("v", state, state.v, dt),
                preconditioner=self.viscous_preconditioners.get("v"),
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
                source = PPE_RIGHT_HAND_SIDES[sc.ppe_source]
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
                if self.options.position_update == "trapezoidal":
                    # r^{n+1} = r^n + dt (u^n + u^{n+1}) / 2 (mps.options POSITION_UPDATES).
                    x[:nf] += 0.5 * dt * (state.u - new.u)
                    y[:nf] += 0.5 * dt * (state.v - new.v)
            if beta > 0.0:
                p = beta * state.p + p  # q / dt^2 was the increment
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
                sc.heat_laplacian,
                tolerance=self.options.solve_tolerance("diffusion"),
                guess=self._implicit_guess("T", state, state.T, dt),
            )
            self._remember_increment("T", state, state.T, new.T, dt)
        removes_mean = sc.flow and self.options.mean_velocity == "zero"
        if removes_mean:
            # The step's advection moved the fluid by dt times the velocity of its position
            # update (the corrected one, or the trapezoidal mean with u^n); the shift that
            # follows re-samples the fields where it moves the particles, so it carries no
            # fluid and its mean displacement is not the fluid's.
            moved_u, moved_v = new.u, new.v
            if self.options.position_update == "trapezoidal":
                moved_u, moved_v = 0.5 * (state.u + new.u), 0.5 * (state.v + new.v)
            advected = (float(moved_u.mean()), float(moved_v.mean()))
        if sc.shifts:
            with self.timer.phase("shifting"):
                shifting.shift(self, new, hood, dt)
        if removes_mean:
            self.remove_mean_motion(new, dt, advected)
        new.t = state.t + dt
        new.step = state.step + 1
        return new

    def remove_mean_motion(self, new: State, dt: float, advected: tuple[float, float]) -> None:
        """Option mean_velocity = "zero" (mps.options MEAN_VELOCITIES), in place on `new`: the
        fluid's mean velocity is removed, and so is the step's mean advection dt `advected`
        (the mean velocity the step moved the fluid by, before any shift), so that the fluid,
        not the particles, keeps its centroid, as the exact flow in a closed box does. The
        shift's own mean displacement stays: it moved particles through the fields (each one's
        values re-sampled where it went), not fluid, and moving them back without that
        re-sampling would displace T."""
        nf = self.system.n_fluid
        new.u = new.u - new.u.mean()
        new.v = new.v - new.v.mean()
        new.x[:nf] -= dt * advected[0]
        new.y[:nf] -= dt * advected[1]

    # ------------------------------------------------------------------ pressure
    def pressure_gradient(
        self, p: np.ndarray, x: np.ndarray, y: np.ndarray, hood: Neighbourhood, dist: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """grad p over fluid rows at (x, y) (the provisional positions), option `gradient`."""
        s = self.system
        c = s.constants
        nf = s.n_fluid
        method = self.scheme.gradient
        if method == "min-reference":
            return ops.gradient_min_reference(
                p, x, y, hood.offsets, hood.indices, dist, c.re_gradient, c.gradient_coef, nf
            )
        # The consistent gradients act on p_j - p_i, without the seed's p-hat: p-hat makes
        # the force repulsive but is an artificial stabilisation term, and with corrected
        # operators that stabilisation error dominates the total (Duan et al. 2019).
        if method == "corrected":
            off, idx, cx, cy = cons.corrected_gradient_on_its_pairs(
                x, y, hood.offsets, hood.indices, dist, c.re_gradient, c.n0_gradient, nf
            )
            return cons.pair_gradient(p, cx, cy, off, idx, nf)
        cx, cy, _ = cons.lsmps_coefficients(
            x, y, hood.offsets, hood.indices, dist, c.re_gradient, s.l0, nf
        )
        return cons.pair_gradient(p, cx, cy, hood.offsets, hood.indices, nf)

    def _hs_rate(self, hood, x, y, dist, u, v) -> np.ndarray:
        """Dn/Dt over the pressure rows (mps.ppe_sources.hs_rate)."""
        return hs_rate(self, hood, x, y, dist, u, v)

    # ------------------------------------------------------------------ time step size
    def stable_dt(self, state: State, courant: float | None = None) -> float:
        """The largest dt the Courant number (default the option's) and the explicit
        diffusion numbers allow (inf if none)."""
        s = self.system
        sc = self.scheme
        l0 = s.l0
        courant = self.options.courant if courant is None else courant
        limits = [math.inf]
        if sc.flow:
            speed = float(np.sqrt(np.max(state.u * state.u + state.v * state.v)))
            if speed > 0.0:
                limits.append(courant * l0 / speed)
            if sc.buoyancy:
                # From rest a particle must not move more than C l0 in one step: dt^2 a <= C l0.
                buoy = np.abs(state.T) if sc.thermal_buoyancy else np.zeros(1)
                if sc.compositional_buoyancy:
                    buoy = np.abs(state.T - sc.buoyancy_ratio * state.C)
                accel = sc.Pr * sc.Ra * float(np.max(buoy))
                if accel > 0.0:
                    limits.append(math.sqrt(courant * l0 / accel))
            if sc.viscosity == "explicit":
                limits.append(DIFFUSION_NUMBER * l0 * l0 / sc.Pr)
        if sc.energy and sc.diffusion == "explicit":
            limits.append(DIFFUSION_NUMBER * l0 * l0)
        return min(limits)

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self, state: State, names: tuple[str, ...]) -> dict[str, float]:
        """The named diagnostics of `state` (each computed only if named)."""
        with self.timer.phase("diagnostics"):
            return diag.state_diagnostics(self, state, names)
