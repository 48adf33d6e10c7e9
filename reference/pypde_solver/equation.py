"""The py-pde PDE class of the Boussinesq equations in vorticity-streamfunction form."""

from __future__ import annotations

import numba
import numpy as np

from reference.grid import GridProblem
from reference.pypde_solver.kernels import (
    FIXED,
    FREE_SLIP,
    INSULATED,
    NO_SLIP,
    poisson_source_kernel,
    rates_kernel,
    velocity_kernel,
)
from reference.pypde_solver.streamfunction import StreamfunctionSolver

WALL_ORDER = ("left", "right", "bottom", "top")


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


def make_pde_class():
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
            poisson_source_kernel(omega, self.velocity_kind, not self.first_order_walls, source)
            return self.streamfunction(source)

        def velocity(self, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            psi = self.psi(omega)
            u = np.empty_like(psi)
            v = np.empty_like(psi)
            velocity_kernel(psi, self.velocity_kind, self.problem.dx, self.problem.dy, u, v)
            return u, v

        def _rate_data(self, data: np.ndarray) -> np.ndarray:
            omega, T = data[0], data[1]
            psi = self.psi(np.ascontiguousarray(omega))
            out = np.empty_like(data)
            p = self.problem
            rates_kernel(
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
                poisson_source_kernel(omega, velocity_kind, correction, source)
                # The fast sine transform has no Numba version: call scipy from compiled code.
                with numba.objmode(psi="float64[:, :]"):
                    psi = streamfunction(source)
                out = np.empty_like(state_data)
                rates_kernel(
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
