"""The pressure Poisson solve of the MPS step: CG on the singular closed-box matrix.

The pressure matrix is a graph Laplacian (singular: constants). The right-hand side
and every preconditioner output are projected to zero mean, which makes the system
consistent and CG well defined; the mean of the solution is zero. The AMG
preconditioner is built on the matrix without its weakest couplings (see
PRECONDITIONER_RADIUS and AMG_OPTIONS) and reused while it stays good; CG iterates on
the full matrix from an extrapolated start (see EXTRAPOLATE).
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
from mps.kernels import operators as ops
from mps.timing import Timer

# Smoothed aggregation on the PRECONDITIONER_RADIUS matrix. theta = 0.05 of sqrt(a_ii a_jj)
# makes only pairs closer than about 1.6 l0 (lattice neighbours and diagonals) strong, so
# aggregates are about 3 x 3 particles; pyamg's default (theta = 0, every kept pair strong)
# built aggregates of about 25 and a weaker coarse correction. Measured on hot_blob
# (2026-12-14, bench steps, CPU time, old and new in one process; with csr_hierarchy and
# the extrapolated start): PPE iterations 11.9 -> 9.8, 10.2 -> 7.8, 13.7 -> 8.3 and PPE CPU
# per step 8.1 -> 7.5, 22.0 -> 18.7, 141 -> 83 ms at N = 2500, 10,000, 40,000; at 160,000
# 14 -> 9 iterations, 46 -> 29 fine-matrix products per solve. The constant vector is the exact
# null space of the matrix (rows sum to zero), so pyamg's candidate improvement (Gauss-Seidel
# sweeps on it) only costs set-up time. max_coarse = 200 keeps the dense pseudo-inverse of
# the coarsest level small (at N = 2500: 280 unknowns with 500, a third level with 200).
AMG_OPTIONS = {
    "symmetry": "hermitian",
    "strength": ("symmetric", {"theta": 0.05}),
    "improve_candidates": None,
    "max_coarse": 200,
    # One forward and one backward Gauss-Seidel sweep keep the V-cycle symmetric; measured
    # 15 % faster per solve than pyamg's default symmetric sweeps (13 vs 9 iterations at
    # half the smoothing cost).
    "presmoother": ("gauss_seidel", {"sweep": "forward"}),
    "postsmoother": ("gauss_seidel", {"sweep": "backward"}),
}
# The AMG preconditioner of the pressure equation is built on the pressure matrix
# restricted to pairs closer than this many l0 (CG iterates on the full matrix, to the
# same tolerance). Measured on hot_blob (CPU time, 2026-12-14): at N = 2500 the full
# 4.0 l0 matrix (44 entries per row) needed 13 CG iterations and 11.0 ms per solve,
# 2.5 l0 (20 per row) 11 and 8.0 ms; at N = 40,000 19 and 230 ms against 14 and 138 ms,
# AMG set-up 276 against 147 ms (3.0 l0 and 2.1 l0 were no better).
PRECONDITIONER_RADIUS = 2.5
# Start CG from the linear extrapolation of the last two solutions (see initial_guess).
# Measured on hot_blob N = 2500 to t = 0.005 (2026-12-14): 12.39 -> 11.87 iterations per
# step; 7.92 -> 7.67 over 12 steps at N = 40,000. After the start-up steps the solution
# changes mostly at the particle scale from step to step: at N = 2500 (steps 20-50) the
# previous solution leaves 10 % of the residual, the extrapolation 8 %, a Galerkin fit over
# the last 2-8 solutions 6-8 %; at N = 40,000 (steps 80-90) 15 %, 12 % and 11 %. Not
# worth the fit's products with the new matrix (it helps only while the flow starts:
# 2 % -> 1e-4 at N = 40,000, steps 10-22).
EXTRAPOLATE = True


def _project(v: np.ndarray) -> np.ndarray:
    return v - v.mean()


class PressureSolver:
    """The pressure equation A q = b by CG (or a direct solve).

    singular (the default): A is the closed box's graph Laplacian (-L, constants in its
    null space); b, every preconditioner output and the solution are projected onto zero
    mean, which makes the system consistent and CG well defined.
    singular = False: A is that Laplacian plus a positive diagonal (the quasi-compressible
    mixed source), with one solution whose mean is not zero: nothing is projected, and
    the AMG hierarchy is built on the weak-dropped Laplacian plus the same diagonal.
    """

    def __init__(
        self,
        method: str,
        tolerance: float,
        timer: Timer,
        weak_coupling: float = 0.0,
        singular: bool = True,
    ) -> None:
        self.method = method
        self.weak_coupling = weak_coupling  # |a_ij| at or below this is left out of the AMG
        self.tolerance = tolerance
        self.timer = timer
        self.singular = singular
        self._ml = None
        self._amg_matrix: sp.csr_matrix | None = None  # the matrix _ml was built on
        self._baseline: int | None = None
        self._last_iterations = 0
        self._history: list[np.ndarray] = []  # the last two solutions, oldest first
        self.force_rebuild = True
        self.rebuilds = 0
        self.extrapolate = EXTRAPOLATE

    @property
    def force_rebuild(self) -> bool:
        """Rebuild the hierarchy at the next solve; setting it also forgets the solution
        history (the solver then starts as a new one does)."""
        return self._force_rebuild

    @force_rebuild.setter
    def force_rebuild(self, value: bool) -> None:
        self._force_rebuild = bool(value)
        if value:
            self._history = []

    def _project(self, v: np.ndarray) -> np.ndarray:
        return _project(v) if self.singular else v

    def initial_guess(self, x0: np.ndarray) -> np.ndarray:
        """x0, or 2 q_n - q_(n-1) when x0 is this solver's last solution q_n.

        The extrapolation is in q = dt^2 p, the unknown of the equation; any other x0
        (a new run, a state from a file) starts the history again.
        """
        history = self._history
        if (
            self.extrapolate
            and len(history) == 2
            and history[1].shape == x0.shape
            and np.array_equal(history[1], x0)
        ):
            return 2.0 * history[1] - history[0]
        if not (history and history[-1].shape == x0.shape and np.array_equal(history[-1], x0)):
            self._history = []
        return x0

    def _preconditioner(self, A: sp.csr_matrix) -> spla.LinearOperator:
        n = A.shape[0]
        if self.method == "cg-amg":
            stale = hierarchy_is_stale(self._baseline, self._last_iterations)
            if self._ml is None or self.force_rebuild or stale:
                with self.timer.phase("ppe_setup"):
                    indptr, cols, data = ops.drop_weak_couplings(
                        A.indptr, A.indices, A.data, self.weak_coupling
                    )
                    if not self.singular:
                        # drop_weak_couplings rebuilds a graph Laplacian (rows sum to zero):
                        # give it back A's diagonal excess, which it writes first in each row.
                        data[indptr[:-1]] += np.asarray(A.sum(axis=1)).ravel()
                    self._build_hierarchy(sp.csr_matrix((data, cols, indptr), shape=A.shape))
                self.rebuilds += 1
                self._baseline = None
                self.force_rebuild = False
            cycle = VCycle(self._ml)  # assumes the smoothers configured above
            return spla.LinearOperator(
                (n, n), matvec=lambda r: self._project(cycle(r)), dtype=np.float64
            )
        # cg-ilu: a tiny diagonal shift makes the incomplete factors of the singular matrix exist.
        with self.timer.phase("ppe_setup"):
            shift = 1e-10 * float(A.diagonal().mean()) if self.singular else 0.0
            ilu = spla.spilu((A + shift * sp.identity(n, format="csr")).tocsc(), drop_tol=1e-4)
        return spla.LinearOperator((n, n), matvec=lambda r: self._project(ilu.solve(r)))

    def _build_hierarchy(self, matrix: sp.csr_matrix) -> None:
        # A copy as given: pyamg sorts the column indices of its input in place, and a
        # hierarchy built on the sorted matrix differs at rounding level.
        self._amg_matrix = matrix.copy()
        self._ml = seeded_aggregation_solver(matrix, **AMG_OPTIONS)
        coarsest = self._ml.levels[-1].A
        # pyamg factorises the coarsest level at its first use: do it here so the cost is
        # counted as set-up.
        self._ml.coarse_solver(coarsest, np.zeros(coarsest.shape[0]))

    # ------------------------------------------------------------------ checkpoints
    def carried_state(self) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        """What the next solve depends on besides its matrix, right-hand side and x0: the
        last two solutions (the extrapolated start), the matrix the AMG hierarchy was
        built on (the hierarchy is a function of it, see seeded_aggregation_solver) and
        the rebuild schedule. `restore_carried_state` of these continues bit for bit."""
        arrays = {f"history_{k}": q for k, q in enumerate(self._history)}
        attrs = {
            "history": len(self._history),
            "baseline": -1 if self._baseline is None else self._baseline,
            "last_iterations": self._last_iterations,
            "rebuilds": self.rebuilds,
            "force_rebuild": int(self._force_rebuild),
        }
        matrix_data, matrix_attrs = matrix_arrays(self._amg_matrix)
        return {**arrays, **matrix_data}, {**attrs, **matrix_attrs}

    def restore_carried_state(self, arrays, attrs) -> None:
        """Continue from `carried_state()` (the hierarchy is rebuilt from its matrix)."""
        self._history = [np.asarray(arrays[f"history_{k}"]) for k in range(int(attrs["history"]))]
        baseline = int(attrs["baseline"])
        self._baseline = None if baseline < 0 else baseline
        self._last_iterations = int(attrs["last_iterations"])
        self.rebuilds = int(attrs["rebuilds"])
        self._force_rebuild = bool(int(attrs["force_rebuild"]))
        self._ml = self._amg_matrix = None
        matrix = matrix_from_arrays(arrays, attrs)
        if matrix is not None:
            with self.timer.phase("ppe_setup"):
                self._build_hierarchy(matrix)

    def solve(self, A: sp.csr_matrix, b: np.ndarray, x0: np.ndarray):
        """(solution, iterations, relative residual); the solution has zero mean when
        the matrix is singular."""
        b = self._project(b)
        norm_b = float(np.linalg.norm(b))
        if norm_b == 0.0:
            return np.zeros_like(b), 0, 0.0
        if self.method == "direct":
            with self.timer.phase("ppe_solve"):
                if self.singular:
                    # Pinning q_0 = 0 keeps a consistent system exact (row 0 is minus the
                    # sum of the others); the zero-mean projection then picks the same
                    # representative.
                    q = np.zeros_like(b)
                    q[1:] = spla.spsolve(A[1:, 1:].tocsc(), b[1:])
                    q = _project(q)
                else:
                    q = spla.spsolve(A.tocsc(), b)
            iterations = 1
        else:
            M = self._preconditioner(A)
            count = [0]

            def tick(_):
                count[0] += 1

            with self.timer.phase("ppe_solve"):
                guess = self.initial_guess(x0)
                q, info = spla.cg(
                    A,
                    b,
                    x0=self._project(guess),
                    rtol=self.tolerance,
                    atol=0.0,
                    M=M,
                    callback=tick,
                    maxiter=max(200, A.shape[0] // 10),
                )
                q = self._project(q)
            iterations = count[0]
            self._last_iterations = iterations
            self._history = [*self._history[-1:], q]
            if self._baseline is None:
                self._baseline = iterations
        residual = float(np.linalg.norm(b - A @ q)) / norm_b
        return q, iterations, residual
