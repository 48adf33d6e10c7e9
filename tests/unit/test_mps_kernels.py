"""Numba kernels against brute-force NumPy versions (mps.kernels.numpy_reference)."""

import numpy as np
import pytest
import scipy.sparse as sp

from mps.kernels import numpy_reference as ref
from mps.kernels import operators as ops
from mps.options import MPSOptions
from mps.run import prepare
from mps.scene import load_scene

# Agreement bound for the same sums taken in another order: 1e-12 relative (rounding only).
RTOL = 1e-12


@pytest.fixture(scope="module")
def jittered():
    stepper = prepare(
        load_scene("hot_blob"),
        MPSOptions(particles=400, arrangement="jitter", jitter_amplitude=0.3, arrangement_seed=7),
    )
    state = stepper.initial_state()
    return stepper, state, stepper.find_neighbours(state)


def _close(a, b):
    scale = max(np.abs(b).max(), 1.0)
    assert np.abs(a - b).max() <= RTOL * scale


def test_neighbour_lists_equal_brute_force(jittered):
    stepper, state, hood = jittered
    radius = stepper.system.constants.re_laplacian
    brute = ref.brute_force_neighbours(state.x, state.y, radius)
    for i, expected in enumerate(brute):
        row = np.sort(hood.indices[hood.offsets[i] : hood.offsets[i + 1]])
        assert np.array_equal(row, expected), i
    r = np.hypot(
        state.x[hood.indices] - np.repeat(state.x, np.diff(hood.offsets)),
        state.y[hood.indices] - np.repeat(state.y, np.diff(hood.offsets)),
    )
    _close(hood.distances, r)


def test_operators_equal_numpy(jittered, rng):
    stepper, state, hood = jittered
    c = stepper.system.constants
    x, y = state.x, state.y
    n = x.size
    args = (hood.offsets, hood.indices, hood.distances)
    _close(ops.number_density(*args, c.re_gradient, n), ref.number_density(x, y, c.re_gradient))
    phi = rng.standard_normal(n)
    _close(
        ops.laplacian(phi, *args, c.re_laplacian, c.laplacian_coef, n),
        ref.laplacian(phi, x, y, c.re_laplacian, c.laplacian_coef),
    )
    gx, gy = ops.gradient_min_reference(phi, x, y, *args, c.re_gradient, c.gradient_coef, n)
    rx, ry = ref.gradient_min_reference(phi, x, y, c.re_gradient, c.gradient_coef)
    _close(gx, rx)
    _close(gy, ry)
    u, v = rng.standard_normal(n), rng.standard_normal(n)
    _close(
        ops.divergence(u, v, x, y, *args, c.re_gradient, c.gradient_coef, n),
        ref.divergence(u, v, x, y, c.re_gradient, c.gradient_coef),
    )


def test_pressure_matrix_equals_numpy_and_is_symmetric(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    indptr, cols, data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, hood.distances, c.re_laplacian, c.laplacian_coef, m, m
    )
    A = sp.csr_matrix((data, cols, indptr), shape=(m, m)).toarray()
    dense = ref.laplacian_matrix_dense(
        state.x[:m], state.y[:m], c.re_laplacian, c.laplacian_coef, m, m
    )
    _close(A, dense)
    assert np.array_equal(A, A.T)
    _close(A.sum(axis=1), np.zeros(m))  # graph Laplacian: constants are its null space


def test_mirror_interpolation_is_exact_for_linear_fields(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    f = 0.3 + 1.7 * state.x[: s.n_fluid] - 0.4 * state.y[: s.n_fluid]
    g = s.ghosts
    _close(hood.mirror @ f, 0.3 + 1.7 * g.mirror_x - 0.4 * g.mirror_y)


def test_fused_pressure_system_equals_separate_kernels(jittered, rng):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    x = state.x + 0.05 * s.l0 * rng.standard_normal(state.x.size)
    y = state.y + 0.05 * s.l0 * rng.standard_normal(state.y.size)
    dist, density, indptr, cols, data = ops.pressure_system(
        x, y, hood.offsets, hood.indices, c.re_laplacian, c.re_gradient, -c.laplacian_coef, m
    )
    expected_dist = ops.pair_distances(x, y, hood.offsets, hood.indices, m)
    assert np.array_equal(dist, expected_dist)
    _close(density, ops.number_density(hood.offsets, hood.indices, dist, c.re_gradient, m))
    e_ptr, e_cols, e_data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, dist, c.re_laplacian, -c.laplacian_coef, m, m
    )
    assert np.array_equal(indptr, e_ptr) and np.array_equal(cols, e_cols)
    _close(data, e_data)


def test_drop_weak_couplings_keeps_a_symmetric_graph_laplacian(jittered):
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    m = s.n_ppe
    indptr, cols, data, _ = ops.laplacian_matrix(
        hood.offsets, hood.indices, hood.distances, c.re_laplacian, -c.laplacian_coef, m, m
    )
    threshold = c.laplacian_coef * (c.re_laplacian / (2.5 * s.l0) - 1.0)
    p, k, d = ops.drop_weak_couplings(indptr, cols, data, threshold)
    B = sp.csr_matrix((d, k, p), shape=(m, m)).toarray()
    A = sp.csr_matrix((data, cols, indptr), shape=(m, m)).toarray()
    off = ~np.eye(m, dtype=bool)
    kept = off & (np.abs(A) > threshold)
    assert np.array_equal(B[kept], A[kept]) and not np.any(B[off & ~kept])
    assert np.array_equal(B, B.T)
    _close(B.sum(axis=1), np.zeros(m))
    assert 0 < kept.sum() < (off & (A != 0)).sum()  # something dropped, something kept


def test_laplacian_rows_join_the_fluid_and_ghost_blocks(jittered):
    """[L_ff | L_fg] of the implicit solves from one pass equals laplacian_matrix and
    ghost_block side by side (the same sums in the same order: equal bit for bit), and
    join_ghost_columns builds the same matrix from the two blocks."""
    stepper, state, hood = jittered
    s = stepper.system
    c = s.constants
    args = (hood.offsets, hood.indices, hood.distances, c.re_laplacian, c.laplacian_coef)
    indptr, cols, data, diag = ops.laplacian_rows(*args, s.n_fluid)
    joined = sp.csr_matrix((data, cols, indptr), shape=(s.n_fluid, s.n_total)).toarray()
    l_ptr, l_cols, l_data, l_diag = ops.laplacian_matrix(*args, s.n_fluid, s.n_total)
    g_ptr, g_cols, g_data = ops.ghost_block(*args, s.n_fluid, s.n_fluid, s.n_ghost)
    L = sp.csr_matrix((l_data, l_cols, l_ptr), shape=(s.n_fluid, s.n_fluid)).toarray()
    G = sp.csr_matrix((g_data, g_cols, g_ptr), shape=(s.n_fluid, s.n_ghost)).toarray()
    assert np.array_equal(joined, np.hstack([L, G]))
    assert np.array_equal(data[diag], l_data[l_diag]) and np.any(G)
    j_ptr, j_cols, j_data = ops.join_ghost_columns(
        l_ptr, l_cols, l_data, g_ptr, g_cols, g_data, s.n_fluid
    )
    again = sp.csr_matrix((j_data, j_cols, j_ptr), shape=(s.n_fluid, s.n_total)).toarray()
    assert np.array_equal(again, joined)


def test_fused_bicgstab_matches_scipy_on_the_viscous_operator(jittered, rng):
    """jacobi_bicgstab is scipy's BiCGSTAB with fused vector passes: on the implicit viscous
    operator of the jittered N = 400 box, the same iteration count and the same solution
    to rounding (measured max relative difference 2e-16 at N = 2500, 6e-16 at 40,000)."""
    import scipy.sparse.linalg as spla

    from mps.stepper import jacobi_bicgstab

    stepper, state, hood = jittered
    s = stepper.system
    nf = s.n_fluid
    L, diag = stepper._fluid_laplacian(hood, "standard")
    alpha = 7.0 * 2e-5
    sign = s.ghosts.sign_u

    def product(x):
        return L @ np.concatenate([x, sign * (hood.mirror @ x)])

    rhs = rng.standard_normal(nf)
    inv_diag = 1.0 / (1.0 - alpha * L.data[diag])
    count = [0]
    expected, info = spla.bicgstab(
        spla.LinearOperator((nf, nf), matvec=lambda x: x - alpha * product(x)),
        rhs,
        x0=rhs,
        rtol=1e-8,
        atol=0.0,
        M=spla.LinearOperator((nf, nf), matvec=lambda r: inv_diag * r),
        callback=lambda _: count.__setitem__(0, count[0] + 1),
    )
    got, iterations, code = jacobi_bicgstab(product, alpha, rhs, rhs, inv_diag, 1e-8, 0.0, 1000)
    assert (code, info) == (0, 0) and iterations == count[0] > 1
    assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()
    residual = rhs - (got - alpha * product(got))
    assert np.linalg.norm(residual) < 1e-8 * np.linalg.norm(rhs)
