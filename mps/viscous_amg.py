"""The AMG preconditioner of the implicit viscous solve (option viscosity_preconditioner =
"amg"): one V-cycle of a smoothed-aggregation hierarchy, reused from step to step.

In the Stokes limit the viscous matrix M = I - dt Pr L (the mirror ghosts folded in) is
dominated by dt Pr L, and Jacobi-preconditioned BiCGSTAB needs more iterations as the particles
get finer: 57 at N = 2,500, 82 at 10,000 on rayleigh_taylor with the stokes preset, where the
viscous solve is 60-80 % of the step (reports/bench/mps.md). A V-cycle needs 4 at both
(comparisons.bench_viscous). The hierarchy is built on a sparsified M (pairs within
SPARSE_RADIUS l0 of the standard Laplacian, each row scaled to keep its second moment and row
sum, then folded like M): a cheaper hierarchy of the same operator. BiCGSTAB iterates on the
full M, to the same tolerance, so the preconditioner changes how fast the solve gets there,
not where.

The hierarchy is reused while the solve needs at most mps.amg's growth rule times the
iterations it needed right after the last rebuild (the particles move little per step: a
hierarchy 20 steps old needs the same 4 iterations at N = 10,000). A checkpoint carries the
matrix it was built on (the hierarchy is a function of it), so a resumed run continues bit for
bit.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.amg import (
    VCycle,
    hierarchy_is_stale,
    matrix_arrays,
    matrix_from_arrays,
    seeded_aggregation_solver,
)

SPARSE_RADIUS = 3.0  # in l0; measured 1.5 / 2.1 / 3.0: 10 / 7 / 4-5 iterations at N = 10,000
# Smoothed aggregation of the non-symmetric M (the folded ghosts), with VCycle's smoothers.
VISCOUS_AMG_OPTIONS = {
    "symmetry": "nonsymmetric",
    "max_coarse": 200,
    "presmoother": ("gauss_seidel", {"sweep": "forward"}),
    "postsmoother": ("gauss_seidel", {"sweep": "backward"}),
}


def sparsified_laplacian(
    L: sp.csr_matrix, diagonal: np.ndarray, re: float, coef: float, radius: float
) -> sp.csr_matrix:
    """The standard Laplacian [L_ff | L_fg] (mps.kernels.operators.laplacian_rows: entry
    coef (re / r - 1), diagonal first in each row) with only its pairs closer than `radius`,
    each row's kept pairs scaled to keep its second moment sum_j L_ij r_ij^2, and the
    diagonal minus their sum (rows sum to zero, as L's do)."""
    n = L.shape[0]
    rows = np.repeat(np.arange(n), np.diff(L.indptr))
    off = np.ones(L.nnz, dtype=bool)
    off[diagonal] = False
    r = np.zeros(L.nnz)
    r[off] = re / (1.0 + L.data[off] / coef)
    r2 = r * r
    keep = off & (r < radius)
    moment_all = np.bincount(rows[off], L.data[off] * r2[off], n)
    moment_kept = np.bincount(rows[keep], L.data[keep] * r2[keep], n)
    scale = np.ones(n)
    has = moment_kept != 0.0
    scale[has] = moment_all[has] / moment_kept[has]
    data = L.data[keep] * scale[rows[keep]]
    kept = sp.csr_matrix((data, (rows[keep], L.indices[keep])), shape=L.shape)
    row_sum = np.asarray(kept.sum(axis=1)).ravel()
    return (kept - sp.csr_matrix((row_sum, (np.arange(n), np.arange(n))), shape=L.shape)).tocsr()


def folded_matrix(
    L: sp.csr_matrix, mirror: sp.csr_matrix, sign: np.ndarray, alpha: float
) -> sp.csr_matrix:
    """I - alpha (L_ff + L_fg diag(sign) mirror): the implicit step's matrix, assembled."""
    nf = L.shape[0]
    folded = L[:, :nf] + L[:, nf:] @ (sp.diags(sign) @ mirror)
    return (sp.identity(nf, format="csr") - alpha * folded).tocsr()


class ViscousPreconditioner:
    """One velocity component's reused AMG hierarchy (module docstring)."""

    def __init__(self) -> None:
        self._ml = None
        self._matrix: sp.csr_matrix | None = None  # the matrix _ml was built on
        self._baseline: int | None = None
        self._last_iterations = 0
        self.rebuilds = 0
        self.reused = False  # whether the last operator's hierarchy was built before it

    def operator(self, build_matrix) -> spla.LinearOperator:
        """The preconditioner as an operator; `build_matrix()` gives the sparsified folded
        matrix when the hierarchy is missing or stale."""
        self.reused = True
        if self._ml is None or hierarchy_is_stale(self._baseline, self._last_iterations):
            # Timed as part of the viscous solve (diffuse's phase, which encloses this call).
            self._build(build_matrix())
            self.rebuilds += 1
            self._baseline = None
            self.reused = False
        cycle = VCycle(self._ml)
        n = self._matrix.shape[0]
        return spla.LinearOperator((n, n), matvec=cycle, dtype=np.float64)

    def invalidate(self) -> None:
        """Build the hierarchy anew at the next `operator` call."""
        self._ml = None

    def record(self, iterations: int) -> None:
        """The iterations of the solve the last operator preconditioned."""
        self._last_iterations = iterations
        if self._baseline is None:
            self._baseline = iterations

    def _build(self, matrix: sp.csr_matrix) -> None:
        self._matrix = matrix.copy()  # pyamg sorts its input's columns in place
        self._ml = seeded_aggregation_solver(matrix, **VISCOUS_AMG_OPTIONS)
        coarsest = self._ml.levels[-1].A
        self._ml.coarse_solver(coarsest, np.zeros(coarsest.shape[0]))

    # ------------------------------------------------------------------ checkpoints
    def carried_state(self) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        attrs = {
            "baseline": -1 if self._baseline is None else self._baseline,
            "last_iterations": self._last_iterations,
            "rebuilds": self.rebuilds,
        }
        arrays, matrix_attrs = matrix_arrays(self._matrix)
        return arrays, {**attrs, **matrix_attrs}

    def restore_carried_state(self, arrays, attrs) -> None:
        baseline = int(attrs["baseline"])
        self._baseline = None if baseline < 0 else baseline
        self._last_iterations = int(attrs["last_iterations"])
        self.rebuilds = int(attrs["rebuilds"])
        self._ml = self._matrix = None
        matrix = matrix_from_arrays(arrays, attrs)
        if matrix is not None:
            self._build(matrix)
