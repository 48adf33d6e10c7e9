"""The composition C of the FiPy reference, carried by FiPy's own convection terms.

dC/dt + div(u C) = 0 with no diffusion, posed as the FiPy equation
`TransientTerm() + <convection term>(coeff=face velocity) == 0` on a `CellVariable` C,
the face velocity a rank-1 `FaceVariable` holding the solver's divergence-free face
velocities. C has no constraint: its walls carry FiPy's natural zero flux (the face
velocity vanishes there too). FiPy builds and solves the equation at every step; this
module only fills the face velocity and reads C back.

The terms (the option composition_limiter names one):
- van_leer: `fipy.VanLeerConvectionTerm`, explicit (FiPy has no implicit TVD term). Its
  face value is the upwind cell value plus half the limited slope times (h - |u| dt), a
  one-step limited Lax-Wendroff form whose own time correction needs the velocity at the
  step's middle; its limiter is min(2|a|, 2|b|, (|a| + |b|)/2) on one-sided slopes of the
  same sign (the monotonised-central form), zero otherwise. Forward Euler in FiPy's sense:
  the transient term's diagonal system is solved once.
- upwind: `fipy.UpwindConvectionTerm`, implicit first-order upwind (backward Euler),
  bounded at any step size: an M-matrix with a conservative flux form.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from reference.fipy_solver.fipy_import import import_fipy

# The option value, the FiPy term it names, and whether FiPy treats that term explicitly.
COMPOSITION_TERMS: dict[str, tuple[str, bool]] = {
    "van_leer": ("VanLeerConvectionTerm", True),
    "upwind": ("UpwindConvectionTerm", False),
}


def composition_method(limiter: str) -> str:
    """The recorded description of the composition transport with `limiter`'s FiPy term."""
    term, explicit = COMPOSITION_TERMS[limiter]
    timing = "explicit, one step" if explicit else "implicit (backward Euler)"
    return (
        f"non-diffusing C at cell centres: fipy.TransientTerm() + fipy.{term}(coeff=face "
        f"velocity) == 0, {timing}, solved by FiPy's LinearLUSolver; face velocity: the "
        "divergence-free face velocities extrapolated (AB2) to t + dt/2; FiPy's natural "
        "zero wall flux"
    )


class FipyComposition:
    """C as a fipy.CellVariable, advanced by FiPy's convection term `limiter` names."""

    def __init__(self, mesh: Any, C0: np.ndarray, limiter: str) -> None:
        fipy = import_fipy()
        self.shape = C0.shape
        ny, nx = self.shape
        # fipy.Grid2D numbers the faces normal to y first ((ny + 1) x nx, x fastest), then
        # those normal to x (ny x (nx + 1), x fastest): the ravelled (ny + 1, nx) and
        # (ny, nx + 1) face arrays of the solver, in that order.
        self._normal_to_y = (ny + 1) * nx
        if mesh.numberOfFaces != self._normal_to_y + ny * (nx + 1):
            raise AssertionError("fipy.Grid2D face count differs from the (ny, nx) layout")
        self._velocity_value = np.zeros((2, mesh.numberOfFaces))
        self.velocity = fipy.FaceVariable(mesh=mesh, rank=1, value=self._velocity_value)
        self.variable = fipy.CellVariable(mesh=mesh, name="C", value=C0.ravel(), hasOld=True)
        term_name, _ = COMPOSITION_TERMS[limiter]
        term = getattr(fipy, term_name)(coeff=self.velocity)
        self.equation = fipy.TransientTerm() + term == 0
        # One LU correction from C^n is the exact solve (to round-off) of either term's
        # system; a zero tolerance keeps FiPy from skipping it when C barely changes.
        self.linear_solver = fipy.LinearLUSolver(tolerance=0.0, iterations=1)

    @property
    def C(self) -> np.ndarray:
        """A copy of C on the (ny, nx) cells."""
        return np.array(self.variable.value, dtype=np.float64).reshape(self.shape)

    def step(self, fx: np.ndarray, fy: np.ndarray, dt: float) -> np.ndarray:
        """Advance C by dt with the face velocities fx (ny, nx + 1), fy (ny + 1, nx)."""
        self._velocity_value[0, self._normal_to_y :] = fx.ravel()
        self._velocity_value[1, : self._normal_to_y] = fy.ravel()
        self.velocity.setValue(self._velocity_value)
        self.variable.updateOld()
        self.equation.solve(var=self.variable, dt=dt, solver=self.linear_solver)
        return self.C
