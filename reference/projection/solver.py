"""ProjectionSolver: the MAC projection method on one grid problem.

Its state, one step (Adams-Bashforth advection, Crank-Nicolson diffusion and
buoyancy, incremental projection; the composition's SSP Runge-Kutta step when the
scene has one), the step size and the diagnostics. What a scene does not need is not
computed: no composition without [[composition]], no energy equation when the
temperature cannot change.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from reference.grid import GridProblem, composition_diagnostics, require
from reference.projection.composition import CompositionTransport, composition_step_limit
from reference.projection.mac_kernels import (
    buoyancy_field_kernel,
    divergence_kernel,
    fill_temperature_ghosts,
    fill_velocity_ghosts,
    max_abs,
    max_abs_difference,
    momentum_rhs_kernel,
    padded_divergence_kernel,
    project_kernel,
    state_diagnostics_kernel,
    temperature_rhs_kernel,
)
from reference.projection.options import ADAMS_BASHFORTH_ORDER, SOLVER_NAME, check_options
from reference.projection.separable import SeparableSolver, cell_axis, face_axis

START_FRACTION = 0.01  # first step from rest, relative to the advective estimate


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
    faces, shape (ny - 1, nx); C at cell centres when the scene has composition
    (None otherwise). The wall faces carry zero normal velocity. Inside,
    the fields are stored padded with their wall and ghost values (see
    mac_kernels), double-buffered, so that a step allocates nothing: T, U, V and C are
    views into the current buffer, which the step after next overwrites (copy to keep).
    """

    def __init__(self, problem: GridProblem, options: Mapping[str, Any] | None = None) -> None:
        require(problem.scene, SOLVER_NAME)
        self.problem = problem
        self.options = check_options(options)
        scene = problem.scene
        needs = scene.needs()
        # A uniform temperature between insulated walls (or walls at that temperature)
        # cannot change: no energy equation, T stays its initial value exactly.
        self.with_temperature = needs.temperature
        self.with_composition = needs.composition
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
        self.u_solver = SeparableSolver(
            face_axis(nx, self.hx),
            cell_axis(ny, self.hy, self.u_ghost_bottom < 0, self.u_ghost_top < 0),
            method,
            transform_axis=0,
        )
        self.v_solver = SeparableSolver(
            cell_axis(nx, self.hx, self.v_ghost_left < 0, self.v_ghost_right < 0),
            face_axis(ny, self.hy),
            method,
        )
        self.T_solver = (
            SeparableSolver(
                cell_axis(nx, self.hx, fixed["left"], fixed["right"]),
                cell_axis(ny, self.hy, fixed["bottom"], fixed["top"]),
                method,
            )
            if self.with_temperature
            else None
        )
        self.p_solver = SeparableSolver(
            cell_axis(nx, self.hx, False, False), cell_axis(ny, self.hy, False, False), method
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
        fill_temperature_ghosts(self._Tg[0], self.T_ghost, self._T_ghost_value)
        # Composition: C and the buoyancy field T - B C (padded like T, double-buffered),
        # which then takes T's place in the momentum step; and how fast the Courant
        # number of the velocity grew over the last step (the composition's step rule).
        self.composition: CompositionTransport | None = None
        self.buoyancy_ratio = float(scene.buoyancy_ratio)
        self._rate_growth = 0.0
        if self.with_composition:
            self.composition = CompositionTransport(problem.initial_C(), self.hx, self.hy)
            self._Bg = [np.zeros((ny + 2, nx + 2)) for _ in range(2)]
            buoyancy_field_kernel(
                self._Tg[0], self.composition.padded, self.buoyancy_ratio, self._Bg[0]
            )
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
        b = self._buoyancy_field()
        force = np.zeros((ny + 1, nx))
        force[1:-1] = self.buoyancy * 0.5 * (b[:-1] + b[1:])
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

    @property
    def C(self) -> np.ndarray | None:
        return None if self.composition is None else self.composition.C

    def _buoyancy_field(self) -> np.ndarray:
        """What Pr Ra multiplies on the cells now: T - B C with composition, else T."""
        return self.T if self.composition is None else self._Bg[0][1:-1, 1:-1]

    # -- time step
    def advective_rate(self) -> float:
        """max|u| / dx + max|v| / dy of the current state: dt times this is the Courant number."""
        return self._speed[0] / self.hx + self._speed[1] / self.hy

    def stable_dt(self) -> float:
        """The advective step limit; before anything moves, a limit from the buoyancy.

        With composition also the bound of its limited scheme (composition_step_limit):
        the cfl option (0.6 by default) exceeds that scheme's TVD limit of 1/2.
        """
        cfl = self.options["cfl"]
        rate = self.advective_rate()
        if not math.isfinite(rate):
            raise FloatingPointError(
                f"projection solver: non-finite velocity at step {self.steps}, t = {self.t:.6g}"
                f" (last dt = {self.dt_previous}); lower the cfl option"
            )
        if rate > 0.0:
            dt = cfl / rate
            if self.composition is not None:
                dt = min(dt, composition_step_limit(rate, self._rate_growth))
        else:
            # From rest u grows as f t; cfl sqrt(2 h / f) is the step in which it would
            # cross cfl cells. The start-up is resolved with a 100 times smaller first
            # step, grown by dt_growth per step (measured on hot_blob at 100 x 100: a full
            # first step makes the T error at t = 0.005 four times larger).
            force = self.buoyancy * float(np.ptp(self._buoyancy_field()))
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

        if self.with_temperature:
            # Temperature: (I - dt/2 L) T1 = T0 + dt (-AB adv + L T0 / 2 + wall term).
            temperature_rhs_kernel(
                T_old, U_old, V_old, old[0], old2[0], ab, dt * self._T_wall_rate, hx, hy, dt,
                adv_T, T_new,
            )  # fmt: skip
            self.T_solver.helmholtz(T_new[1:-1, 1:-1], 0.5 * dt)
            fill_temperature_ghosts(T_new, self.T_ghost, self._T_ghost_value)
        else:
            T_new = T_old  # T cannot change

        # The buoyancy field at the step's ends: T, or T - B C once C has been advanced
        # over the step (its stage velocities extrapolated from u^n and u^(n-1), which the
        # momentum step below has not yet overwritten).
        b_old, b_new = T_old, T_new
        if self.composition is not None:
            extrapolation = 0.0 if self.dt_previous is None else dt / self.dt_previous
            self.composition.step(dt, U_old, V_old, U_new, V_new, extrapolation)
            b_old, b_new = self._Bg
            buoyancy_field_kernel(T_new, self.composition.padded, self.buoyancy_ratio, b_new)

        # Momentum, with the buoyancy at t + dt/2 (mean of the old and new field on the v faces).
        momentum_rhs_kernel(
            U_old, V_old, self.P, b_old, b_new, old[1], old2[1], old[2], old2[2], ab, hx, hy,
            dt, Pr, self.buoyancy, adv_u, adv_v, U_new, V_new,
        )  # fmt: skip
        self.u_solver.helmholtz(U_new[1:-1, 1:-1], 0.5 * Pr * dt)
        self.v_solver.helmholtz(V_new[1:-1, 1:-1], 0.5 * Pr * dt)

        # Projection: L phi = div u* / dt; u = u* - dt grad phi (div u = 0 to round-off);
        # rotational pressure update p^{n+1/2} = p^{n-1/2} + phi - (Pr / 2) div u*.
        padded_divergence_kernel(U_new, V_new, hx, hy, 1.0 / dt, self._div, self._phi)
        self.p_solver.poisson(self._phi)
        project_kernel(U_new, V_new, self.P, self._phi, self._div, dt, hx, hy, Pr)
        fill_velocity_ghosts(
            U_new, V_new, self.u_ghost_bottom, self.u_ghost_top, self.v_ghost_left,
            self.v_ghost_right,
        )  # fmt: skip

        # The ghosts are +-(interior values) and the walls zero: the max is the interior's.
        self._speed = (max_abs(U_new), max_abs(V_new))
        if self.composition is not None:
            change = max_abs_difference(U_new, U_old) / hx + max_abs_difference(V_new, V_old) / hy
            self._rate_growth = change / dt
            self._Bg.reverse()
        if self.with_temperature:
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
            padded_divergence_kernel(self._Uf[0], self._Vf[0], self.hx, self.hy, 1.0, out, scaled)
            return out
        U = self.U if U is None else U
        V = self.V if V is None else V
        divergence_kernel(U, V, self.hx, self.hy, out)
        return out

    def diagnostics(self) -> dict[str, float]:
        """The DESIGN section 7 diagnostics of the current state, and divergence_rms.

        The same quantities as reference.grid.grid_diagnostics of the cell-centred
        velocity (tested to round-off), summed in one pass over the faces.
        """
        problem = self.problem
        speed2_sum, speed2_max, T_sum, div2_sum, wall_sums = state_diagnostics_kernel(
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
        if self.composition is not None:
            out.update(composition_diagnostics(problem, self.composition.C))
        return out

    def face_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """u on all vertical faces (ny, nx + 1) and v on all horizontal faces (ny + 1, nx)."""
        return self._Uf[0][1:-1].copy(), self._Vf[0][:, 1:-1].copy()

    def cell_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """u and v averaged from the faces to the cell centres (second order)."""
        U, V = self.face_velocity()
        return 0.5 * (U[:, :-1] + U[:, 1:]), 0.5 * (V[:-1] + V[1:])
