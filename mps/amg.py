"""pyamg's smoothed aggregation as the MPS solves use it: a reproducible hierarchy with CSR
levels, one lean V-cycle, and the rule for reusing a hierarchy from step to step (the pressure
solve, mps.pressure, and the implicit viscous solve, mps.viscous_amg)."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

AMG_SEED = 20261214  # for pyamg's random Lanczos start vectors (see seeded_aggregation_solver)
# AMG hierarchies are reused while the Krylov solve needs at most this many times the
# iterations it needed right after the last rebuild (plus a small slack).
AMG_GROWTH = 1.5
AMG_SLACK = 3


def hierarchy_is_stale(baseline: int | None, last_iterations: int) -> bool:
    """Whether a reused hierarchy should be rebuilt: the last solve needed more than
    max(AMG_GROWTH x, AMG_SLACK +) the iterations of the first solve after its build
    (`baseline`, None before that solve)."""
    return baseline is not None and last_iterations > max(
        AMG_GROWTH * baseline, baseline + AMG_SLACK
    )


def matrix_arrays(matrix: sp.csr_matrix | None) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """A hierarchy's matrix as checkpoint arrays and attributes (a hierarchy is a function
    of its matrix, see seeded_aggregation_solver); `matrix_from_arrays` reads them back."""
    if matrix is None:
        return {}, {"amg": 0}
    arrays = {"amg_indptr": matrix.indptr, "amg_indices": matrix.indices, "amg_data": matrix.data}
    return arrays, {"amg": 1, "amg_size": matrix.shape[0]}


def matrix_from_arrays(arrays, attrs) -> sp.csr_matrix | None:
    """The matrix `matrix_arrays` wrote, None if there was none."""
    if not int(attrs["amg"]):
        return None
    n = int(attrs["amg_size"])
    return sp.csr_matrix(
        (arrays["amg_data"], arrays["amg_indices"], arrays["amg_indptr"]), shape=(n, n)
    )


def seeded_aggregation_solver(matrix: sp.csr_matrix, **options):
    """pyamg's smoothed-aggregation hierarchy of `matrix`, reproducibly, with CSR levels.

    pyamg estimates spectral radii (for the smoothing of P) by Lanczos from
    np.random.rand: a fixed seed makes the hierarchy a function of the matrix alone (a
    resumed run builds the same one as an uninterrupted run); the caller's global random
    state is restored.
    """
    import pyamg

    saved = np.random.get_state()  # noqa: NPY002 (pyamg draws from the global state)
    np.random.seed(AMG_SEED)  # noqa: NPY002
    try:
        ml = pyamg.smoothed_aggregation_solver(matrix, **options)
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    csr_hierarchy(ml)
    return ml


def csr_hierarchy(ml) -> None:
    """Store every level's A, P and R of a pyamg hierarchy as float64 CSR, in place.

    pyamg keeps the coarse levels of smoothed aggregation as 1 x 1 block BSR, whose
    Gauss-Seidel kernel is ten times slower per nonzero than the CSR one: at N = 40,000
    the 33,000 nonzeros of level 1 cost 0.7 fine-matrix products per V-cycle (measured
    2026-12-14), a quarter of the cycle. Same operator; the Gauss-Seidel update divides by
    the diagonal instead of multiplying by its inverse (rounding-level differences).
    """
    for level in ml.levels:
        level.A = sp.csr_matrix(level.A, dtype=np.float64)
        if hasattr(level, "P"):
            level.P = sp.csr_matrix(level.P, dtype=np.float64)
            level.R = sp.csr_matrix(level.R, dtype=np.float64)


class VCycle:
    """One V-cycle from a zero initial guess: the same operation as pyamg's
    ``aspreconditioner(cycle="V")`` without its two residual norms per application
    (two extra fine-level matvecs, a third of the preconditioner's cost).

    Written for the smoothers of mps.pressure and mps.viscous_amg: one forward Gauss-Seidel
    sweep before and one backward sweep after the coarse correction (called directly on CSR
    levels).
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
