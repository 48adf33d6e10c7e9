"""The pressure Poisson solve of the MPS step: CG on the singular closed-box matrix.

The pressure matrix is a graph Laplacian (singular: constants). The right-hand side
and every preconditioner output are projected to zero mean, which makes the system
consistent and CG well defined; the mean of the solution is zero. The AMG
preconditioner is built on the matrix without its weakest couplings (see
PRECONDITIONER_RADIUS); CG iterates on the full matrix.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from mps.kernels import operators as ops
from mps.timing import Timer

# AMG hierarchies are reused while CG needs at most this many times the
# iterations it needed right after the last rebuild (plus a small slack).
AMG_GROWTH = 1.5
AMG_SLACK = 3
# The AMG preconditioner of the pressure equation is built on the pressure matrix
# restricted to pairs closer than this many l0 (CG iterates on the full matrix, to the
# same tolerance). Measured on hot_blob (CPU time, 2026-12-14): at N = 2500 the full
# 4.0 l0 matrix (44 entries per row) needed 13 CG iterations and 11.0 ms per solve,
# 2.5 l0 (20 per row) 11 and 8.0 ms; at N = 40,000 19 and 230 ms against 14 and 138 ms,
# AMG set-up 276 against 147 ms (3.0 l0 and 2.1 l0 were no better).
PRECONDITIONER_RADIUS = 2.5


def _project(v: np.ndarray) -> np.ndarray:
    return v - v.mean()


class _VCycle:
    """One V-cycle from a zero initial guess: the same operation as pyamg's
    ``aspreconditioner(cycle="V")`` without its two residual norms per application
    (two extra fine-level matvecs, a third of the preconditioner's cost).

    Written for PressureSolver's smoothers: one forward Gauss-Seidel sweep before and
    one backward sweep after the coarse correction (called directly on CSR levels).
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


class PressureSolver:
    """-L q = b on the singular Neumann-like pressure matrix, projected onto zero mean."""

    def __init__(
        self, method: str, tolerance: float, timer: Timer, weak_coupling: float = 0.0
    ) -> None:
        self.method = method
        self.weak_coupling = weak_coupling  # |a_ij| at or below this is left out of the AMG
        self.tolerance = tolerance
        self.timer = timer
        self._ml = None
        self._baseline: int | None = None
        self._last_iterations = 0
        self.force_rebuild = True
        self.rebuilds = 0

    def _preconditioner(self, A: sp.csr_matrix) -> spla.LinearOperator:
        n = A.shape[0]
        if self.method == "cg-amg":
            import pyamg

            stale = self._baseline is not None and self._last_iterations > max(
                AMG_GROWTH * self._baseline, self._baseline + AMG_SLACK
            )
            if self._ml is None or self.force_rebuild or stale:
                with self.timer.phase("ppe_setup"):
                    # One forward and one backward Gauss-Seidel sweep keep the V-cycle
                    # symmetric; measured 15 % faster per solve than pyamg's default
                    # symmetric sweeps (13 vs 9 iterations at half the smoothing cost).
                    indptr, cols, data = ops.drop_weak_couplings(
                        A.indptr, A.indices, A.data, self.weak_coupling
                    )
                    sparse = sp.csr_matrix((data, cols, indptr), shape=A.shape)
                    self._ml = pyamg.smoothed_aggregation_solver(
                        sparse,
                        symmetry="hermitian",
                        max_coarse=500,
                        presmoother=("gauss_seidel", {"sweep": "forward"}),
                        postsmoother=("gauss_seidel", {"sweep": "backward"}),
                    )
                self.rebuilds += 1
                self._baseline = None
                self.force_rebuild = False
            cycle = _VCycle(self._ml)  # assumes the smoothers configured above
            return spla.LinearOperator(
                (n, n), matvec=lambda r: _project(cycle(r)), dtype=np.float64
            )
        # cg-ilu: a tiny diagonal shift makes the incomplete factors of the singular matrix exist.
        with self.timer.phase("ppe_setup"):
            shift = 1e-10 * float(A.diagonal().mean())
            ilu = spla.spilu((A + shift * sp.identity(n, format="csr")).tocsc(), drop_tol=1e-4)
        return spla.LinearOperator((n, n), matvec=lambda r: _project(ilu.solve(r)))

    def solve(self, A: sp.csr_matrix, b: np.ndarray, x0: np.ndarray):
        """(solution with zero mean, iterations, relative residual)."""
        b = _project(b)
        norm_b = float(np.linalg.norm(b))
        if norm_b == 0.0:
            return np.zeros_like(b), 0, 0.0
        if self.method == "direct":
            with self.timer.phase("ppe_solve"):
                # Pinning q_0 = 0 keeps a consistent system exact (row 0 is minus the sum
                # of the others); the zero-mean projection then picks the same representative.
                q = np.zeros_like(b)
                q[1:] = spla.spsolve(A[1:, 1:].tocsc(), b[1:])
                q = _project(q)
            iterations = 1
        else:
            M = self._preconditioner(A)
            count = [0]

            def tick(_):
                count[0] += 1

            with self.timer.phase("ppe_solve"):
                q, info = spla.cg(
                    A,
                    b,
                    x0=_project(x0),
                    rtol=self.tolerance,
                    atol=0.0,
                    M=M,
                    callback=tick,
                    maxiter=max(200, A.shape[0] // 10),
                )
                q = _project(q)
            iterations = count[0]
            self._last_iterations = iterations
            if self._baseline is None:
                self._baseline = iterations
        residual = float(np.linalg.norm(b - A @ q)) / norm_b
        return q, iterations, residual
