"""FipyBoussinesq: the state of the FiPy reference and its time step.

Crank-Nicolson diffusion with AB2 advection for T, u and v, the composition step with
FiPy's convection term (`composition`), and the incremental pressure-correction
projection in rotational form with balanced-force Rhie-Chow face velocities.

Three choices keep the collocated coupling right when the step is far longer than the
viscous time of a cell (rayleigh_taylor: dt Pr / dy^2 = 2048 at 64 cells per unit);
measured on rayleigh_taylor at 32 cells per unit unless named:
- balanced force for the composition: its buoyancy is taken on the faces normal to y
  and reconstructed in the cells as the pressure gradient is
  (`stencils.cell_from_faces`), so a hydrostatic pressure cancels it in the cells too.
  With the cell value a flat sharp C step left Pr Ra |B| / 4 unbalanced in the cells
  beside it, which drove a cell vrms of 1.1e-2 after one step of 0.5 (face velocities
  at rest to 1e-15). The smooth temperature keeps its cell value, exact there: the
  reconstruction of its face values too raised the RMS error of T on hot_blob at
  t = 0.005 (against reference.projection at 400 x 400) from 2.375e-3 to 2.573e-3 at
  50 x 50;
- the Rhie-Chow coefficient is `rhie_chow_coefficient`, which tends to dt for short
  steps and to dy^2 / (4 Pr) (square cells) for long ones, not dt itself: the face
  velocity differs from the mean of its cells' by this coefficient times the second
  difference of the net force. With dt (and the balanced force) the face vrms at
  t = 20 was 3.43e-3, 3.14e-4 and 2.51e-4 at dt = 0.5, 0.05 and 0.01
  (reference.projection: 2.53e-4);
- the pressure update is rotational, p + phi - (Pr / 2) div(u*) (Brown, Cortez and
  Minion 2001, as reference.projection does): the plain incremental update leaves the
  viscous part of the Crank-Nicolson step out of p, the known numerical boundary layer
  of width sqrt(Pr dt), here wider than the box; with the plain update (and the other
  two choices) the first vrms maximum came 2.9 % higher and 6.5 % earlier than
  reference.projection's.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from reference.fipy_solver.composition import FipyComposition
from reference.fipy_solver.operators import CrankNicolson, Operators, factorise, same_operator
from reference.fipy_solver.stencils import (
    advection,
    cell_from_faces,
    cell_gradient,
    divergence,
    face_gradient,
    face_mean,
)
from reference.grid import GridProblem


def rhie_chow_coefficient(dt: float, Pr: float, dx: float, dy: float) -> float:
    """1 / (1/dt + 2 Pr (1/dx^2 + 1/dy^2)): the diagonal of I/dt - Pr lap, inverted.

    The face velocity is the mean of its cells' velocities without pressure gradient and
    buoyancy, plus this coefficient times the compact face force. With the rotational
    pressure update a pressure checkerboard e changes in one step by
    -e d (1/dt + 2 Pr (1/dx^2 + 1/dy^2)), so this d removes it in one step, as d = dt does
    for the plain incremental update (the inverse diagonal 1/(1/dt + Pr (...)) of the
    Crank-Nicolson matrix, the classic Rhie-Chow choice, leaves it alternating in sign).
    """
    return 1.0 / (1.0 / dt + 2.0 * Pr * (1.0 / dx**2 + 1.0 / dy**2))


class FipyBoussinesq:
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
        self.ops = Operators(problem, self.with_flow, self.with_temperature)
        ny, nx = problem.ny, problem.nx
        self.T = problem.initial_T()
        self.C = problem.initial_C() if self.with_composition else None
        self.u = np.zeros((ny, nx))
        self.v = np.zeros((ny, nx))
        self.p = np.zeros((ny, nx))
        self.fx = np.zeros((ny, nx + 1))
        self.fy = np.zeros((ny + 1, nx))
        self.pressure_seconds = 0.0
        # C moves only with the flow; without flow it keeps its initial value.
        self.composition = (
            FipyComposition(self.ops.mesh, self.C, opts["composition_limiter"])
            if self.with_composition and self.with_flow
            else None
        )
        self.composition_seconds = 0.0
        self.previous: dict[str, Any] | None = None  # advection terms and fluxes of step n-1
        self.dt_previous: float | None = None
        if self.with_temperature:
            self.heat = CrankNicolson(self.ops.laplacians["T"], 1.0)
        if self.with_flow:
            self.momentum_u = CrankNicolson(self.ops.laplacians["u"], self.Pr)
            self.momentum_v = (
                self.momentum_u  # same walls for u and v (e.g. all no-slip): one factorisation
                if same_operator(self.ops.laplacians["u"], self.ops.laplacians["v"])
                else CrankNicolson(self.ops.laplacians["v"], self.Pr)
            )
            start = time.perf_counter()
            self.pressure = factorise(self.ops.pressure_matrix)
            self.pressure_seconds = time.perf_counter() - start
            self.p = self._hydrostatic_pressure()

    # -- pieces
    def _buoyancy(self, T: np.ndarray, C: np.ndarray | None) -> np.ndarray:
        b = T if C is None else T - self.buoyancy_ratio * C
        return self.Pr * self.Ra * b

    def _momentum_buoyancy(
        self, T: np.ndarray, C: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The buoyancy in the cells and on the interior faces normal to y.

        On the faces, the mean of the two cells. In the cells, the part of C (a step) is
        the reconstruction of its face values (`cell_from_faces`), as the cell pressure
        gradient is that of its compact face gradients, so a pressure that balances it on
        the faces balances it in the cells too; the part of T (smooth) is its cell value.
        """
        thermal = self.Pr * self.Ra * T
        cell, face = thermal, face_mean(thermal, axis=0)
        if C is not None:
            compositional = face_mean(-self.Pr * self.Ra * self.buoyancy_ratio * C, axis=0)
            cell = cell + cell_from_faces(compositional, axis=0)
            face = face + compositional
        return cell, face

    def _solve_pressure(self, rhs: np.ndarray) -> np.ndarray:
        return self.pressure.solve(rhs.ravel()).reshape(rhs.shape)

    def _hydrostatic_pressure(self) -> np.ndarray:
        """Initial pressure whose face gradient balances the initial buoyancy's face values."""
        fy = np.zeros_like(self.fy)
        fy[1:-1, :] = face_mean(self._buoyancy(self.T, self.C), axis=0)
        return self._solve_pressure(divergence(np.zeros_like(self.fx), fy, self.dx, self.dy))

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
            adv_T = advection(self.T, self.fx, self.fy, dx, dy) if self.with_flow else None
            source = -self._ab2("adv_T", adv_T, weight) if adv_T is not None else 0.0 * self.T
            saved["adv_T"] = adv_T
            self.T = self.heat.step(self.T, source, dt)
        if self.composition is not None:
            start = time.perf_counter()
            # The face velocity at t + dt/2, extrapolated from the last two projections.
            fx_half = self._ab2("fx", self.fx, weight)
            fy_half = self._ab2("fy", self.fy, weight)
            self.C = self.composition.step(fx_half, fy_half, dt)
            self.composition_seconds += time.perf_counter() - start
        if self.with_flow:
            self._momentum_and_projection(dt, weight, saved, T_old, C_old)
        self.previous = saved
        self.dt_previous = dt

    def _momentum_and_projection(self, dt, weight, saved, T_old, C_old) -> None:
        dx, dy = self.dx, self.dy
        adv_u = advection(self.u, self.fx, self.fy, dx, dy)
        adv_v = advection(self.v, self.fx, self.fy, dx, dy)
        saved["adv_u"], saved["adv_v"] = adv_u, adv_v
        C_mid = None if self.C is None else 0.5 * (C_old + self.C)
        buoyancy, face_buoyancy = self._momentum_buoyancy(0.5 * (T_old + self.T), C_mid)
        gpx, gpy = cell_gradient(self.p, dx, dy)
        source_u = -self._ab2("adv_u", adv_u, weight) - gpx
        source_v = -self._ab2("adv_v", adv_v, weight) - gpy + buoyancy
        if self.momentum_v is self.momentum_u:
            u_star, v_star = self.momentum_u.step_many([self.u, self.v], [source_u, source_v], dt)
        else:
            u_star = self.momentum_u.step(self.u, source_u, dt)
            v_star = self.momentum_v.step(self.v, source_v, dt)
        # Rhie-Chow: interpolate the velocity without its pressure gradient and buoyancy,
        # then apply both on the face (compact), so no checkerboard pressure survives and
        # a hydrostatic pressure leaves the faces at rest.
        d = rhie_chow_coefficient(dt, self.Pr, dx, dy)
        fgx, fgy = face_gradient(self.p, dx, dy)
        fx = np.zeros_like(self.fx)
        fy = np.zeros_like(self.fy)
        fx[:, 1:-1] = face_mean(u_star + d * gpx, axis=1) - d * fgx
        fy[1:-1, :] = face_mean(v_star + d * (gpy - buoyancy), axis=0) - d * (fgy - face_buoyancy)
        divergence_star = divergence(fx, fy, dx, dy)
        phi = self._solve_pressure(divergence_star / dt)
        cgx, cgy = cell_gradient(phi, dx, dy)
        fgx, fgy = face_gradient(phi, dx, dy)
        fx[:, 1:-1] -= dt * fgx
        fy[1:-1, :] -= dt * fgy
        self.u = u_star - dt * cgx
        self.v = v_star - dt * cgy
        # Rotational update: the Crank-Nicolson viscous term of u* differs from that of
        # the projected u by a gradient, (Pr dt / 2) grad lap(phi), kept in the pressure.
        self.p = self.p + phi - 0.5 * self.Pr * divergence_star
        self.fx, self.fy = fx, fy

    def _implicit_solvers(self) -> list[CrankNicolson]:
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
        return float(np.max(np.abs(divergence(self.fx, self.fy, self.dx, self.dy))))
