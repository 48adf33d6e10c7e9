"""The implicit operators of the FiPy reference.

FiPy's part: the mesh, the variables with their wall conditions, and the matrices
and boundary vectors of each field's Laplacian and of the pinned pressure-correction
Laplacian, assembled by FiPy once. This project's part: the Crank-Nicolson systems
formed from them and their splu factorisations, cached per dt.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from reference.fipy_solver.fipy_import import import_fipy
from reference.grid import GridProblem

_FACTOR_CACHE_SIZE = 4


def _fipy_system(term: Any, var: Any, dt: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """The matrix and right-hand side FiPy assembles for `term` (M x = rhs)."""
    solver = term._prepareLinearSystem(var, None, (), dt)
    matrix = solver.matrix.matrix.tocsr().astype(np.float64)
    rhs = np.array(solver.RHSvector, dtype=np.float64)
    return matrix, rhs


class Operators:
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


def same_operator(a: tuple[sp.csr_matrix, np.ndarray], b: tuple[sp.csr_matrix, np.ndarray]) -> bool:
    return (a[0] != b[0]).nnz == 0 and np.array_equal(a[1], b[1])


def factorise(matrix: sp.spmatrix):
    # All matrices here are symmetric: a symmetric ordering halves the fill of COLAMD.
    return splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})


class CrankNicolson:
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
        factor = factorise(sp.identity(n, format="csr") / key - 0.5 * self.D * self.L)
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
