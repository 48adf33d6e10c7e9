"""The closed box's pressure equation is singular (constants); the solver fixes that explicitly.

The right-hand side and every preconditioner output are projected onto zero
mean, which makes the system consistent and CG well defined. A prototype
without the projection stalled and returned NaN with an AMG preconditioner.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.pressure import PressureSolver
from mps.run import prepare
from mps.scene import load_scene
from mps.timing import Timer


@pytest.fixture(scope="module")
def pressure_system():
    stepper = prepare(load_scene("hot_blob"), MPSOptions(particles=900, arrangement="jitter"))
    s = stepper.system
    c = s.constants
    state = stepper.initial_state()
    hood = stepper.find_neighbours(state)
    m = s.n_ppe
    indptr, cols, data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, hood.distances, c.re_laplacian, -c.laplacian_coef, m, m
    )
    A = sp.csr_matrix((data, cols, indptr), shape=(m, m))
    n = ops.number_density(hood.offsets, hood.indices, hood.distances, c.re_gradient, m)
    b = (n - c.n0_gradient) / c.n0_gradient  # does not sum to zero: inconsistent as it stands
    return A, b


def test_matrix_is_singular_and_rhs_inconsistent(pressure_system):
    A, b = pressure_system
    assert np.abs(A @ np.ones(A.shape[0])).max() < 1e-9 * np.abs(A.data).max()
    assert abs(b.mean()) > 1e-6 * np.abs(b).max()


@pytest.mark.parametrize("method", ["cg-amg", "cg-ilu", "direct"])
def test_projected_solve_converges(pressure_system, method):
    A, b = pressure_system
    solver = PressureSolver(method, 1e-8, Timer())
    q, iterations, residual = solver.solve(A, b, np.zeros_like(b))
    assert np.isfinite(q).all()
    assert abs(q.mean()) < 1e-12 * np.abs(q).max()
    assert residual < 1e-8 if method != "direct" else residual < 1e-10
    reference, _, _ = PressureSolver("direct", 1e-8, Timer()).solve(A, b, np.zeros_like(b))
    # CG stops at 1e-8 relative residual; the error in q is at most cond(A) times that.
    # Measured agreement with the direct solve (N = 900 jittered, 2026-12-14): 9.4e-10
    # (cg-amg, 6 iterations; 1.45e-8 in 13 with the AMG options before), 1.14e-8 (cg-ilu,
    # 4 iterations).
    difference = np.abs(q - reference).max() / np.abs(reference).max()
    print(f"{method}: {iterations} iterations, residual {residual:.2e}, vs direct {difference:.2e}")
    assert difference < 1e-6


def test_v_cycle_equals_pyamg_preconditioner():
    """VCycle skips pyamg's residual norms and smoother checks but must give the same vector."""
    import pyamg

    from mps.amg import VCycle, csr_hierarchy
    from mps.pressure import AMG_OPTIONS

    A = sp.csr_matrix(pyamg.gallery.poisson((70, 70), format="csr"))
    ml = pyamg.smoothed_aggregation_solver(A, **AMG_OPTIONS)
    assert len(ml.levels) >= 3  # a coarse level that is smoothed, not only solved
    b = np.random.default_rng(3).standard_normal(A.shape[0])
    block_sparse = ml.aspreconditioner(cycle="V") @ b  # pyamg's own coarse levels are BSR
    csr_hierarchy(ml)
    assert all(lvl.A.format == "csr" for lvl in ml.levels)
    expected = ml.aspreconditioner(cycle="V") @ b
    assert np.array_equal(VCycle(ml)(b), expected)  # same operations in the same order
    # BSR Gauss-Seidel multiplies by the inverse diagonal, CSR divides by it: rounding only.
    # Measured 5.0e-16 relative (2026-12-14); bound = a few hundred ulps.
    difference = np.abs(expected - block_sparse).max() / np.abs(block_sparse).max()
    assert difference < 1e-13


def test_hierarchy_is_csr_and_coarsens_by_about_nine(pressure_system):
    """Strength theta = 0.05 aggregates lattice neighbours and diagonals (about 3 x 3)."""
    A, b = pressure_system
    solver = PressureSolver("cg-amg", 1e-8, Timer(), _weak_coupling())
    solver.solve(A, b, np.zeros_like(b))
    levels = solver._ml.levels
    assert all(lvl.A.format == "csr" for lvl in levels)
    assert all(lvl.P.format == "csr" and lvl.R.format == "csr" for lvl in levels[:-1])
    ratio = levels[0].A.shape[0] / levels[1].A.shape[0]
    # Measured 9.1 at N = 900 jittered (1024 -> 113) and at N = 40,000 on the lattice
    # (40,804 -> 4,489) on 2026-12-14; pyamg's default theta = 0 gave 23 and 24.
    assert 5.0 < ratio < 12.0


def test_amg_iterations(pressure_system):
    """The preconditioner's strength: CG iterations from a zero guess to 1e-8."""
    A, b = pressure_system
    solver = PressureSolver("cg-amg", 1e-8, Timer(), _weak_coupling())
    _, iterations, residual = solver.solve(A, b, np.zeros_like(b))
    # Measured 9 at N = 900 jittered (2026-12-14); 11 with pyamg's default strength,
    # max_coarse 500 and candidate improvement (the options before). Bound = measured + 1.
    assert residual < 1e-8
    assert iterations <= 10


def test_hierarchy_does_not_depend_on_the_global_random_state(pressure_system):
    """pyamg starts its spectral-radius estimates from np.random.rand; a resumed run
    rebuilds the hierarchy from the checkpoint's matrix and must get the one the
    uninterrupted run had, and the caller's stream is left as is."""
    A, b = pressure_system
    solutions = []
    for seed in (1, 2):
        np.random.seed(seed)  # noqa: NPY002 (the legacy global stream pyamg uses)
        before = np.random.get_state()[1].copy()  # noqa: NPY002
        solver = PressureSolver("cg-amg", 1e-8, Timer(), _weak_coupling())
        solutions.append(solver.solve(A, b, np.zeros_like(b))[0])
        assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert np.array_equal(solutions[0], solutions[1])


def _weak_coupling() -> float:
    from mps.pressure import PRECONDITIONER_RADIUS

    stepper = prepare(load_scene("hot_blob"), MPSOptions(particles=900, arrangement="jitter"))
    c = stepper.system.constants
    ratio = c.re_laplacian / (PRECONDITIONER_RADIUS * stepper.system.l0)
    return abs(c.laplacian_coef) * (ratio - 1.0)


def test_extrapolated_guess_and_when_it_is_forgotten(pressure_system):
    """Right-hand sides linear in the step give solutions linear in it: 2 q_n - q_(n-1) is
    then the answer, up to the two previous solves' errors."""
    A, b0 = pressure_system
    db = np.random.default_rng(5).standard_normal(b0.size)
    solver = PressureSolver("cg-amg", 1e-8, Timer(), 0.0)
    q0, _, _ = solver.solve(A, b0, np.zeros_like(b0))
    q1, _, _ = solver.solve(A, b0 + 1e-3 * db, q0)
    guess = solver.initial_guess(q1)
    exact, _, _ = PressureSolver("direct", 1e-8, Timer()).solve(A, b0 + 2e-3 * db, q1)
    # Measured 2.2e-9 relative to the solution (each previous solve is good to ~1e-9), and
    # 0 CG iterations from it against 5 from q_n (2026-12-14). Bound = 1e-7.
    assert np.abs(_project(guess) - exact).max() < 1e-7 * np.abs(exact).max()
    _, extrapolated_its, _ = solver.solve(A, b0 + 2e-3 * db, q1)
    plain = PressureSolver("cg-amg", 1e-8, Timer(), 0.0)
    plain.extrapolate = False
    _, plain_its, _ = plain.solve(A, b0 + 2e-3 * db, q1)
    assert extrapolated_its < plain_its
    # Only this solver's own last solution is extrapolated from; anything else is taken as is.
    other = q1 + 1.0
    assert solver.initial_guess(other) is other
    assert solver._history == []
    solver.solve(A, b0, q0)
    solver.solve(A, b0, solver._history[-1])
    assert len(solver._history) == 2
    solver.force_rebuild = True  # a forced rebuild starts afresh, as a new solver does
    assert solver._history == []


def test_carried_state_continues_bit_for_bit(pressure_system):
    """A solver restored from another's carried_state (the checkpoint's part) solves the
    next systems exactly as the original: same start, same hierarchy, same schedule."""
    A, b0 = pressure_system
    db = np.random.default_rng(7).standard_normal(b0.size)
    original = PressureSolver("cg-amg", 1e-8, Timer(), _weak_coupling())
    q, _, _ = original.solve(A, b0, np.zeros_like(b0))
    q, _, _ = original.solve(A, b0 + 1e-3 * db, q)
    arrays, attrs = original.carried_state()
    restored = PressureSolver("cg-amg", 1e-8, Timer(), _weak_coupling())
    restored.restore_carried_state({k: v.copy() for k, v in arrays.items()}, dict(attrs))
    assert restored.rebuilds == original.rebuilds == 1
    for k in (2, 3):
        a = original.solve(A, b0 + k * 1e-3 * db, q)
        b = restored.solve(A, b0 + k * 1e-3 * db, q)
        assert np.array_equal(a[0], b[0]) and a[1:] == b[1:]
        q = a[0]


def _project(v: np.ndarray) -> np.ndarray:
    return v - v.mean()
